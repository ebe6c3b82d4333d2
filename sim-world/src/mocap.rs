//! The fake Vicon: turns the simulated vehicles into motion-capture frames like a real
//! system outputs them ([`MocapFrame`]: body names, metres, (x, y, z, w) quaternions,
//! frame numbers, vendor timestamps, latency), with the faults real systems have: latency
//! and jitter, lost frames, occlusions, outliers, stalls and restarts.
//!
//! It is driven by mission time only (the world calls [`FakeVicon::capture`] after every
//! integration substep and [`FakeVicon::due`] once per world step), and all randomness
//! comes from its own seeded stream, so lock-step runs repeat exactly.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, UnitSphere};
use skein_config::scenario::{Mocap, OcclusionStyle, Window};
use skein_protocol::{MocapBody, MocapCounters, MocapFrame};

use crate::frames::xyzw;
use crate::vehicle::Vehicle;

#[derive(Debug, Clone)]
struct Pending {
    deliver_s: f64,
    capture_s: f64,
    frame: MocapFrame,
}

#[derive(Debug, Clone)]
pub struct FakeVicon {
    cfg: Mocap,
    names: Vec<String>,
    rng: ChaCha8Rng,
    period_s: f64,
    /// Camera frames since the mission started (capture time = index * period).
    capture_index: u64,
    /// The vendor's frame number of the next frame.
    frame_number: u64,
    /// Mission time at which the vendor clock reads zero.
    epoch_s: f64,
    /// Restart windows already applied.
    restarted: Vec<bool>,
    random_occluded_until: Vec<f64>,
    pos_noise: Option<Normal<f64>>,
    rot_noise: Option<Normal<f64>>,
    pending: VecDeque<Pending>,
    last_deliver_s: f64,
    pub counters: MocapCounters,
}

fn inside(w: &Window, t: f64) -> bool {
    t >= w.start_s - 1e-12 && t < w.start_s + w.duration_s - 1e-12
}

impl FakeVicon {
    /// `seed` should be a stream of its own (not shared with other noise), so that turning
    /// a fault on does not change the vehicles' other random draws.
    pub fn new(cfg: &Mocap, n: usize, seed: u64) -> FakeVicon {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);
        FakeVicon {
            names: (0..n as u32).map(|i| cfg.body_name(i)).collect(),
            period_s: 1.0 / cfg.rate_hz,
            capture_index: 0,
            frame_number: 0,
            epoch_s: 0.0,
            restarted: vec![false; cfg.restarts.len()],
            random_occluded_until: vec![f64::NEG_INFINITY; n],
            pos_noise: (cfg.noise_std > 0.0).then(|| Normal::new(0.0, cfg.noise_std).expect("std > 0")),
            rot_noise: (cfg.rotation_noise_deg > 0.0)
                .then(|| Normal::new(0.0, cfg.rotation_noise_deg.to_radians()).expect("std > 0")),
            pending: VecDeque::new(),
            last_deliver_s: f64::NEG_INFINITY,
            counters: MocapCounters::default(),
            cfg: cfg.clone(),
            rng,
        }
    }

    /// Take every camera frame whose capture time is at or before `t_s`, from the
    /// vehicles' state now (call after each substep, so captures are at most one substep
    /// late).
    pub fn capture(&mut self, t_s: f64, vehicles: &[Vehicle]) {
        while self.capture_index as f64 * self.period_s <= t_s + 1e-12 {
            let tc = self.capture_index as f64 * self.period_s;
            self.capture_index += 1;
            self.capture_at(tc, vehicles);
        }
    }

    fn capture_at(&mut self, tc: f64, vehicles: &[Vehicle]) {
        // A restart: down for the window, then frame numbers and vendor clock from zero.
        for (i, w) in self.cfg.restarts.iter().enumerate() {
            if inside(w, tc) {
                self.counters.frames_stalled += 1;
                return;
            }
            if !self.restarted[i] && tc >= w.start_s + w.duration_s - 1e-12 {
                self.restarted[i] = true;
                self.frame_number = 0;
                self.epoch_s = tc;
                self.counters.restarts += 1;
            }
        }
        let number = self.frame_number;
        self.frame_number += 1;
        // A stall: the cameras keep counting, nothing comes out (a gap afterwards).
        if self.cfg.stalls.iter().any(|w| inside(w, tc)) {
            self.counters.frames_stalled += 1;
            return;
        }
        self.counters.frames_captured += 1;
        if self.cfg.drop_prob > 0.0 && self.rng.gen::<f64>() < self.cfg.drop_prob {
            self.counters.frames_dropped += 1;
            return;
        }
        let mut bodies = Vec::with_capacity(vehicles.len());
        for (i, v) in vehicles.iter().enumerate() {
            if self.cfg.occlusion_rate_hz > 0.0
                && tc >= self.random_occluded_until[i]
                && self.rng.gen::<f64>() < self.cfg.occlusion_rate_hz * self.period_s
            {
                self.random_occluded_until[i] = tc + self.cfg.occlusion_duration_s;
            }
            let scripted = self
                .cfg
                .occlusions
                .iter()
                .any(|o| o.agent as usize == i && tc >= o.start_s && tc < o.start_s + o.duration_s);
            if scripted || tc < self.random_occluded_until[i] {
                self.counters.occluded += 1;
                if self.cfg.occlusion_style == OcclusionStyle::Flag {
                    bodies.push(MocapBody {
                        name: self.names[i].clone(),
                        position: [0.0; 3],
                        quaternion: [0.0, 0.0, 0.0, 1.0],
                        occluded: true,
                    });
                }
                continue;
            }
            let mut p = v.pos;
            if let Some(n) = &self.pos_noise {
                for x in &mut p {
                    *x += n.sample(&mut self.rng);
                }
            }
            if self.cfg.outlier_prob > 0.0 && self.rng.gen::<f64>() < self.cfg.outlier_prob {
                // A marker mix-up: the body seems to jump.
                let d: [f64; 3] = UnitSphere.sample(&mut self.rng);
                for k in 0..3 {
                    p[k] += self.cfg.outlier_m * d[k];
                }
                self.counters.outliers += 1;
            }
            let mut att = v.att;
            if let Some(n) = &self.rot_noise {
                let e = Vector3::new(
                    n.sample(&mut self.rng),
                    n.sample(&mut self.rng),
                    n.sample(&mut self.rng),
                );
                att *= UnitQuaternion::from_scaled_axis(e);
            }
            bodies.push(MocapBody {
                name: self.names[i].clone(),
                position: p,
                quaternion: xyzw(&att),
                occluded: false,
            });
        }
        let latency = self.cfg.latency_s
            + if self.cfg.jitter_s > 0.0 {
                self.rng.gen::<f64>() * self.cfg.jitter_s
            } else {
                0.0
            };
        // A stream keeps its order: a late frame holds back the ones behind it (bursts).
        let deliver_s = (tc + latency).max(self.last_deliver_s);
        self.last_deliver_s = deliver_s;
        self.pending.push_back(Pending {
            deliver_s,
            capture_s: tc,
            frame: MocapFrame {
                frame_number: number,
                timestamp_us: ((tc - self.epoch_s) * 1e6).round() as u64,
                latency_us: 0,
                bodies,
            },
        });
    }

    /// The frames that come out by mission time `t_s`, in order. Their latency is what
    /// it really was from capture to now.
    pub fn due(&mut self, t_s: f64) -> Vec<MocapFrame> {
        let mut out = Vec::new();
        while self.pending.front().is_some_and(|p| p.deliver_s <= t_s + 1e-12) {
            let mut p = self.pending.pop_front().expect("front exists");
            p.frame.latency_us = ((t_s - p.capture_s).max(0.0) * 1e6).round().min(u32::MAX as f64) as u32;
            out.push(p.frame);
        }
        self.counters.frames_published += out.len() as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_config::scenario::{Occlusion, VehicleModel};

    fn vehicles(n: usize) -> Vec<Vehicle> {
        let vc = crate::vehicle::tests::cfg(VehicleModel::Kinematic, 1.0);
        (0..n)
            .map(|i| Vehicle::new(i as u32, &vc, [i as f64, 0.0, 1.0], 0.3))
            .collect()
    }

    fn run(cfg: &Mocap, secs: f64) -> (Vec<MocapFrame>, MocapCounters) {
        let v = vehicles(3);
        let mut m = FakeVicon::new(cfg, 3, 9);
        let mut frames = Vec::new();
        let steps = (secs * 50.0) as usize;
        for k in 0..steps {
            let t = k as f64 * 0.02;
            frames.extend(m.due(t));
            for s in 1..=20 {
                m.capture(t + s as f64 * 0.001, &v);
            }
        }
        (frames, m.counters)
    }

    #[test]
    fn clean_stream_is_a_real_looking_feed() {
        let cfg = Mocap {
            noise_std: 0.0,
            rotation_noise_deg: 0.0,
            jitter_s: 0.0,
            ..Mocap::default()
        };
        let (frames, c) = run(&cfg, 1.0);
        assert_eq!(c.frames_captured, 101);
        let numbers: Vec<u64> = frames.iter().map(|f| f.frame_number).collect();
        assert_eq!(numbers, (0..numbers.len() as u64).collect::<Vec<_>>());
        let f = &frames[10];
        assert_eq!(f.timestamp_us, 100_000);
        assert_eq!(f.bodies[1].name, "cf2");
        assert_eq!(f.bodies[1].position, [1.0, 0.0, 1.0]);
        let q = f.bodies[1].quaternion;
        assert!(
            (q[2] - 0.15f64.sin()).abs() < 1e-12 && (q[3] - 0.15f64.cos()).abs() < 1e-12,
            "(x,y,z,w)"
        );
        // Published at the next 50 Hz step, at least the 4 ms latency after capture.
        assert!(frames
            .iter()
            .all(|f| f.latency_us >= 4000 && f.latency_us <= 24_000));
    }

    #[test]
    fn faults_show_in_frame_numbers_and_bodies() {
        let cfg = Mocap {
            drop_prob: 0.1,
            outlier_prob: 0.05,
            occlusions: vec![Occlusion {
                agent: 2,
                start_s: 0.2,
                duration_s: 0.1,
            }],
            stalls: vec![Window {
                start_s: 0.5,
                duration_s: 0.2,
            }],
            restarts: vec![Window {
                start_s: 1.0,
                duration_s: 0.3,
            }],
            ..Mocap::default()
        };
        let (frames, c) = run(&cfg, 2.0);
        assert!(c.frames_dropped > 5 && c.outliers > 5, "{c:?}");
        assert_eq!(c.restarts, 1);
        assert_eq!(c.frames_stalled, 20 + 30);
        assert!(c.occluded >= 5, "{c:?}");
        // Frame numbers: gaps for the drops and the stall, then a reset.
        let resets = frames
            .windows(2)
            .filter(|w| w[1].frame_number < w[0].frame_number)
            .count();
        assert_eq!(resets, 1);
        let gap_over_stall = frames
            .windows(2)
            .any(|w| w[1].frame_number >= w[0].frame_number + 20 && w[1].frame_number > w[0].frame_number);
        assert!(gap_over_stall);
        let occluded = frames
            .iter()
            .filter(|f| f.bodies.iter().any(|b| b.name == "cf3" && b.occluded))
            .count();
        assert!(occluded >= 5, "{occluded}");
        // Same seed, same stream.
        let (again, _) = run(&cfg, 2.0);
        assert_eq!(frames, again);
    }
}
