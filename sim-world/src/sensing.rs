//! The world's own sensing (`sensing.source = "direct"`): every agent's measurement computed
//! from the simulated vehicles, with the one definition of a measurement
//! ([`skein_sensing::measure::measure_neighbors`]) that the sensing service also uses.

use std::cell::RefCell;
use std::collections::VecDeque;

use nalgebra::Rotation3;
use rand::Rng;
use skein_config::scenario::Sensing as SensingCfg;
use skein_protocol::{Sensing, SensingStatus};
use skein_sensing::frames::frame_rotation;
use skein_sensing::measure::{measure_neighbors, MeasureOpts, Pose, RateGate};
use skein_sensing::nearby::{add_nearby, NearbyRange};
use skein_sensing::steering::{into_frame, Steering};

use crate::vehicle::Vehicle;

/// A frame and the attitude's bits it was computed from.
type CachedFrame = ([u64; 4], Rotation3<f64>);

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
    /// Each agent's gravity-estimate error now (`[sensing.imu]`), a world-frame rotation
    /// of its whole level frame; set by the world before every step.
    gravity_errors: Vec<Rotation3<f64>>,
    /// Other vehicles close enough to matter for collision avoidance are reported too
    /// (`None`: avoidance off). See [`skein_sensing::nearby`].
    pub nearby: Option<NearbyRange>,
    pub counters: SensingStatus,
    /// Each agent's last frame, with the attitude (bit for bit) it was computed from: a
    /// vehicle whose attitude did not change (every kinematic one) gets the very same
    /// rotation again without its heading's trigonometry, twice a step. `tilts` is set
    /// before the first step and never changes after.
    frames: RefCell<Vec<Option<CachedFrame>>>,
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
            gravity_errors: Vec::new(),
            nearby: None,
            frames: RefCell::new(Vec::new()),
        }
    }

    /// Agent `i`'s frame (frame-to-world): level or body, then its misalignment.
    pub fn frame_of(&self, i: usize, v: &Vehicle) -> Rotation3<f64> {
        let q = &v.att;
        let key = [q.i.to_bits(), q.j.to_bits(), q.k.to_bits(), q.w.to_bits()];
        let mut frames = self.frames.borrow_mut();
        if let Some(Some((k, r))) = frames.get(i) {
            if *k == key {
                return *r;
            }
        }
        let r = self.compute_frame(i, v);
        if frames.len() <= i {
            frames.resize(i + 1, None);
        }
        frames[i] = Some((key, r));
        r
    }

    /// Set every agent's gravity-estimate error (see [`crate::imu`]). The cached frames
    /// were built on the old ones, so they go.
    pub fn set_gravity_errors(&mut self, errors: Vec<Rotation3<f64>>) {
        self.gravity_errors = errors;
        self.frames.borrow_mut().clear();
    }

    fn compute_frame(&self, i: usize, v: &Vehicle) -> Rotation3<f64> {
        let mut r = frame_rotation(&v.att, self.opts.frame);
        if let Some(e) = self.gravity_errors.get(i) {
            r = e * r;
        }
        match self.tilts.get(i) {
            Some(t) => r * t,
            None => r,
        }
    }

    /// The measurements to deliver at `step` (time `t_s`): taken now if the rate says so,
    /// delivered now or after the latency. Each carries `seq = step` (the world waits for
    /// the answers to this step) and the time it was taken as its stamp.
    pub fn step<R: Rng>(
        &mut self,
        step: u64,
        t_s: f64,
        vehicles: &[Vehicle],
        steering: &Steering,
        rng: &mut R,
    ) -> Vec<Sensing> {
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
                let directive = if steering.has_plan() {
                    steering.directive(i, poses[i].pos, into_frame(&frame))
                } else {
                    Default::default()
                };
                taken.push(Sensing {
                    directive,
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
    use skein_config::scenario::{SensingFrame, VehicleModel, Yaw};

    fn no_plan() -> Steering {
        let cfg = skein_config::scenario::Steering {
            leaders: vec![0],
            gain: 0.6,
            feedforward: skein_config::scenario::Feedforward::All,
            assemble: None,
        };
        Steering::from_parts(Vec::new(), vec![vec![[0.0; 3]; 2]], &cfg, 0.01)
    }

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
            imu: None,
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
        let s = m.step(3, 0.06, &v, &no_plan(), &mut rng);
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
            let out = m.step(k, k as f64 * 0.02, &v, &no_plan(), &mut rng);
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
