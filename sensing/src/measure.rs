//! What a sensor reports: a neighbour's relative position in the measuring agent's own
//! frame. [`measure_neighbors`] is the one definition of a measurement, used by the
//! simulator's direct sensing and by the sensing service (from mocap poses): range limit,
//! per-neighbour dropout, level or body frame, optional noise.

use nalgebra::{Rotation3, UnitQuaternion};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use skein_config::scenario::{Sensing as SensingCfg, SensingFrame};
use skein_protocol::{Measurement, SensingStatus};

use crate::frames::to_frame;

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
