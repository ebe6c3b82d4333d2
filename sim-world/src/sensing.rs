//! What each agent's sensor reports: its neighbours' relative positions in its own frame.
//!
//! [`measure_neighbors`] is the one definition of a measurement, used by the world's
//! direct sensing ([`DirectSensing`]) and by the sensing service (from mocap poses): range
//! limit, per-neighbour dropout, level or body frame, optional noise.

use std::collections::VecDeque;

use nalgebra::{Rotation3, UnitQuaternion};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use skein_config::scenario::{Sensing as SensingCfg, SensingFrame};
use skein_protocol::{Measurement, Sensing, SensingStatus};

use crate::frames::{frame_rotation, to_frame};
use crate::nearby::{add_nearby, NearbyRange};
use crate::vehicle::Vehicle;

/// Where a body is: position (world, m) and body-to-world attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub pos: [f64; 3],
    pub att: UnitQuaternion<f64>,
}

/// The knobs a measurement depends on.
#[derive(Debug, Clone, Copy)]
pub struct MeasureOpts {
    pub frame: SensingFrame,
    pub range_m: Option<f64>,
    pub dropout: f64,
    /// Gaussian noise per axis (direct sensing only: the mocap has its own).
    pub noise: Option<Normal<f64>>,
}

impl MeasureOpts {
    pub fn from_config(s: &SensingCfg) -> MeasureOpts {
        MeasureOpts {
            frame: s.frame,
            range_m: s.range_m,
            dropout: s.dropout,
            noise: (s.noise_std > 0.0).then(|| Normal::new(0.0, s.noise_std).expect("finite positive std")),
        }
    }
}

/// The relative positions `R^T (p_j - p_i)` of `me`'s neighbours, in `me`'s frame `R`
/// (frame-to-world, see [`crate::frames::frame_rotation`]).
/// `pose_of(j)` is `None` for a neighbour that cannot be seen now (stale or occluded);
/// such neighbours, those out of range, and those lost to dropout are left out and
/// counted in `counters`. Random draws happen in a fixed order (neighbour by neighbour:
/// dropout, then noise per axis), so a seeded run repeats exactly.
pub fn measure_neighbors<R: Rng>(
    me: &Pose,
    frame: &Rotation3<f64>,
    neighbors: &[u32],
    mut pose_of: impl FnMut(u32) -> Option<Pose>,
    opts: &MeasureOpts,
    rng: &mut R,
    counters: &mut SensingStatus,
) -> Vec<Measurement> {
    let mut out = Vec::with_capacity(neighbors.len());
    for &j in neighbors {
        let Some(other) = pose_of(j) else {
            counters.stale_neighbors += 1;
            continue;
        };
        let w = [
            other.pos[0] - me.pos[0],
            other.pos[1] - me.pos[1],
            other.pos[2] - me.pos[2],
        ];
        if let Some(range) = opts.range_m {
            if (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt() > range {
                counters.out_of_range += 1;
                continue;
            }
        }
        if opts.dropout > 0.0 && rng.gen::<f64>() < opts.dropout {
            counters.dropped_out += 1;
            continue;
        }
        let mut rel = to_frame(frame, w);
        if let Some(n) = &opts.noise {
            for x in &mut rel {
                *x += n.sample(rng);
            }
        }
        out.push(Measurement { id: j, rel });
    }
    out
}

/// Fires at a fixed rate on the world's step clock: at most once per step, never drifting.
#[derive(Debug, Clone, PartialEq)]
pub struct RateGate {
    period_s: Option<f64>,
    next_s: f64,
}

impl RateGate {
    /// `None`: every step.
    pub fn new(rate_hz: Option<f64>) -> RateGate {
        RateGate {
            period_s: rate_hz.map(|r| 1.0 / r),
            next_s: 0.0,
        }
    }

    pub fn due(&mut self, t_s: f64) -> bool {
        let Some(p) = self.period_s else { return true };
        if t_s + 1e-9 < self.next_s {
            return false;
        }
        while self.next_s <= t_s + 1e-9 {
            self.next_s += p;
        }
        true
    }
}

/// The world computes every agent's measurement itself (`sensing.source = "direct"`),
/// at `rate_hz`, delivered `latency_s` later (whole world steps).
#[derive(Debug, Clone)]
pub struct DirectSensing {
    /// `neighbors[i]`: who agent `i` measures (its sensing-graph neighbours).
    pub neighbors: Vec<Vec<u32>>,
    opts: MeasureOpts,
    gate: RateGate,
    latency_steps: u64,
    /// Measurements taken, waiting for their delivery step.
    queue: VecDeque<(u64, Vec<Sensing>)>,
    /// Each agent's fixed frame misalignment (`disturbance.frame_tilt_deg`).
    pub tilts: Vec<Rotation3<f64>>,
    /// Other vehicles close enough to matter for collision avoidance are reported too
    /// (`None`: avoidance off). See [`crate::nearby`].
    pub nearby: Option<NearbyRange>,
    pub counters: SensingStatus,
}

impl DirectSensing {
    pub fn new(neighbors: Vec<Vec<u32>>, cfg: &SensingCfg, dt: f64) -> DirectSensing {
        DirectSensing {
            neighbors,
            opts: MeasureOpts::from_config(cfg),
            gate: RateGate::new(cfg.rate_hz),
            latency_steps: (cfg.latency_s / dt).round() as u64,
            queue: VecDeque::new(),
            counters: SensingStatus::default(),
            tilts: Vec::new(),
            nearby: None,
        }
    }

    /// Agent `i`'s frame (frame-to-world): level or body, then its misalignment.
    pub fn frame_of(&self, i: usize, v: &Vehicle) -> Rotation3<f64> {
        let r = frame_rotation(&v.att, self.opts.frame);
        match self.tilts.get(i) {
            Some(t) => r * t,
            None => r,
        }
    }

    /// The measurements to deliver at `step` (time `t_s`): taken now if the rate says so,
    /// delivered now or after the latency. Each carries `seq = step` (the world waits for
    /// the answers to this step) and the time it was taken as its stamp.
    pub fn step<R: Rng>(&mut self, step: u64, t_s: f64, vehicles: &[Vehicle], rng: &mut R) -> Vec<Sensing> {
        if self.gate.due(t_s) {
            let stamp_ns = (t_s * 1e9).round() as u64;
            let poses: Vec<Pose> = vehicles
                .iter()
                .map(|v| Pose {
                    pos: v.pos,
                    att: v.att,
                })
                .collect();
            let mut taken: Vec<Sensing> = Vec::with_capacity(vehicles.len());
            for (i, v) in vehicles.iter().enumerate() {
                let frame = self.frame_of(i, v);
                let mut neighbors = measure_neighbors(
                    &poses[i],
                    &frame,
                    &self.neighbors[i],
                    |j| poses.get(j as usize).copied(),
                    &self.opts,
                    rng,
                    &mut self.counters,
                );
                if let Some(range) = self.nearby {
                    let pose_of = |j: u32| poses.get(j as usize).copied();
                    let noise = self.opts.noise.as_ref();
                    add_nearby(
                        &mut neighbors,
                        i,
                        &self.neighbors[i],
                        &poses[i],
                        &frame,
                        poses.len(),
                        pose_of,
                        range,
                        noise,
                        rng,
                    );
                }
                taken.push(Sensing {
                    agent: v.id,
                    seq: 0,
                    stamp_ns,
                    neighbors,
                });
            }
            self.queue.push_back((step + self.latency_steps, taken));
        }
        let mut out = Vec::new();
        while self.queue.front().is_some_and(|(due, _)| *due <= step) {
            let (_, batch) = self.queue.pop_front().expect("front exists");
            // A later batch for the same agent supersedes an earlier one (only possible
            // if the queue ever holds two due batches at once).
            out.retain(|s: &Sensing| !batch.iter().any(|b| b.agent == s.agent));
            out.extend(batch);
        }
        for s in &mut out {
            s.seq = step;
        }
        self.counters.measurements += out.len() as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use skein_config::scenario::{VehicleModel, Yaw};

    fn cfg() -> SensingCfg {
        SensingCfg {
            noise_std: 0.0,
            yaw: Yaw::Random,
            source: skein_config::scenario::SensingSource::Direct,
            frame: SensingFrame::Level,
            latency_s: 0.0,
            rate_hz: None,
            dropout: 0.0,
            range_m: None,
            stale_after_s: 0.1,
            max_jump_speed: 5.0,
        }
    }

    fn vehicles() -> Vec<Vehicle> {
        let vc = crate::vehicle::tests::cfg(VehicleModel::Kinematic, 1.0);
        let half_pi = std::f64::consts::FRAC_PI_2;
        vec![
            Vehicle::new(0, &vc, [1.0, 1.0, 1.0], half_pi),
            Vehicle::new(1, &vc, [2.0, 1.0, 1.5], 0.0),
            Vehicle::new(2, &vc, [9.0, 1.0, 1.0], 0.0),
        ]
    }

    #[test]
    fn relative_positions_in_own_frame() {
        let v = vehicles();
        let mut m = DirectSensing::new(vec![vec![1], vec![0], vec![]], &cfg(), 0.02);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let s = m.step(3, 0.06, &v, &mut rng);
        // Agent 0 faces +y; its neighbour is 1 m along world +x, i.e. on its right (-y).
        let q = s[0].neighbors[0].rel;
        assert!((q[0] - 0.0).abs() < 1e-12 && (q[1] + 1.0).abs() < 1e-12 && (q[2] - 0.5).abs() < 1e-12);
        assert_eq!((s[0].agent, s[0].seq), (0, 3));
    }

    #[test]
    fn range_rate_and_latency() {
        let v = vehicles();
        let mut c = cfg();
        c.range_m = Some(3.0);
        c.rate_hz = Some(10.0);
        c.latency_s = 0.04;
        let mut m = DirectSensing::new(vec![vec![1, 2], vec![0], vec![0]], &c, 0.02);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut delivered = Vec::new();
        for k in 0..20u64 {
            let out = m.step(k, k as f64 * 0.02, &v, &mut rng);
            if !out.is_empty() {
                delivered.push(k);
                // Agent 2 is 8 m from agent 0: out of range both ways.
                assert_eq!(out[0].neighbors.len(), 1);
                assert!(out[2].neighbors.is_empty());
                assert_eq!(out[0].seq, k);
                assert_eq!(out[0].stamp_ns, (k - 2) * 20_000_000, "taken 2 steps earlier");
            }
        }
        assert_eq!(delivered, vec![2, 7, 12, 17], "10 Hz, 40 ms late");
        assert!(m.counters.out_of_range >= 8);
    }
}
