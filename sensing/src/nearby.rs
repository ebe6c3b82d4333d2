//! Other vehicles near an agent, added to its measurement so that its collision avoidance
//! sees every vehicle it could hit, not only its neighbours in the sensing graph (a motion
//! capture system or an onboard range sensor sees them all). The agent uses them for
//! avoidance only; the control law still uses only its graph neighbours.

use nalgebra::Rotation3;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use skein_config::scenario::Avoidance;
use skein_protocol::Measurement;

use crate::frames::to_frame;
use crate::measure::Pose;

/// The region in which other vehicles are reported: a superset of every avoidance mode's
/// active region, with a margin for motion between two measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearbyRange {
    pub horizontal: f64,
    pub vertical: f64,
}

impl NearbyRange {
    /// `None` when avoidance is off (nothing extra is measured then).
    pub fn for_avoidance(a: &Avoidance) -> Option<NearbyRange> {
        a.enabled.then(|| NearbyRange {
            horizontal: 1.5 * a.activation,
            vertical: a.height / 2.0 + a.activation,
        })
    }
}

/// Append to `out` every vehicle `j < n` within `range` of `me` (agent `i`) that is not
/// one of its sensing-graph `neighbors` (those are measured, or deliberately not: dropout,
/// range or staleness must not be undone here, since the agent's law would use them), in
/// id order, in the same frame and with the same noise as the
/// graph measurements (drawn after them, so a seeded run repeats exactly). `pose_of(j)` is
/// `None` for a vehicle that cannot be seen now (stale or occluded in the mocap): it is
/// not reported, as a real sensor would not report it.
#[allow(clippy::too_many_arguments)]
pub fn add_nearby<R: Rng>(
    out: &mut Vec<Measurement>,
    i: usize,
    neighbors: &[u32],
    me: &Pose,
    frame: &Rotation3<f64>,
    n: usize,
    mut pose_of: impl FnMut(u32) -> Option<Pose>,
    range: NearbyRange,
    noise: Option<&Normal<f64>>,
    rng: &mut R,
) {
    for j in 0..n {
        if j == i || neighbors.contains(&(j as u32)) {
            continue;
        }
        let Some(other) = pose_of(j as u32) else { continue };
        let w = [
            other.pos[0] - me.pos[0],
            other.pos[1] - me.pos[1],
            other.pos[2] - me.pos[2],
        ];
        if w[2].abs() >= range.vertical || beyond_horizontal(w[0], w[1], range.horizontal) {
            continue;
        }
        let mut rel = to_frame(frame, w);
        if let Some(n) = noise {
            for r in &mut rel {
                *r += n.sample(rng);
            }
        }
        out.push(Measurement { id: j as u32, rel });
    }
}

/// `x.hypot(y) >= h`, exactly as `hypot` answers it, without calling it unless the
/// answer is close: `hypot` is several times the cost of a square root, and this runs
/// for every pair of vehicles every step. Outside a band of one part in 10^6 around `h`
/// (far wider than the few ulps of error in `x*x + y*y` and in `hypot`), the squared
/// distance decides the same way; inside it, and for anything unusual (non-finite or
/// extreme values), `hypot` decides.
#[inline]
fn beyond_horizontal(x: f64, y: f64, h: f64) -> bool {
    let s = x * x + y * y;
    let h2 = h * h;
    if (1e-100..1e100).contains(&h2) && s.is_finite() {
        if s < h2 * (1.0 - 1e-6) {
            return false;
        }
        if s > h2 * (1.0 + 1e-6) {
            return true;
        }
    }
    x.hypot(y) >= h
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_squared_shortcut_answers_as_hypot_does() {
        let mut state = 99u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let h = 0.825;
        for k in 0..200_000 {
            // Mostly right at the boundary, some anywhere.
            let (a, r) = (
                rnd() * 3.2,
                if k % 4 == 0 {
                    rnd() * 2.0
                } else {
                    h * (1.0 + rnd() * 1e-5)
                },
            );
            let (x, y) = (r * a.cos(), r * a.sin());
            assert_eq!(beyond_horizontal(x, y, h), x.hypot(y) >= h, "{x} {y}");
        }
        for (x, y) in [
            (f64::NAN, 0.0),
            (f64::INFINITY, 0.0),
            (0.0, f64::NEG_INFINITY),
            (1e300, 1e300),
            (0.0, 0.0),
            (h, 0.0),
            (0.0, -h),
        ] {
            assert_eq!(beyond_horizontal(x, y, h), x.hypot(y) >= h, "{x} {y}");
        }
    }

    #[test]
    fn adds_close_vehicles_once_in_own_frame() {
        use nalgebra::{UnitQuaternion, Vector3};
        let yaw = std::f64::consts::FRAC_PI_2;
        let pose = |p| Pose {
            pos: p,
            att: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        };
        let poses = [
            pose([0.0, 0.0, 1.0]),
            pose([0.5, 0.0, 1.0]),  // graph neighbour, already listed
            pose([0.0, 0.6, 1.2]),  // close: added
            pose([3.0, 0.0, 1.0]),  // far
            pose([0.1, 0.0, 3.0]),  // far above
            pose([0.0, -0.3, 1.0]), // close but not seen now (occluded): left out
        ];
        // Vehicle 1 is a graph neighbour (measured already, or dropped out on purpose);
        // vehicle 3 a graph neighbour that is not listed now: neither is added.
        let mut out = vec![Measurement {
            id: 1,
            rel: [0.0, -0.5, 0.0],
        }];
        let range = NearbyRange {
            horizontal: 0.825,
            vertical: 1.05,
        };
        let frame = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let seen = |j: u32| (j != 5).then(|| poses[j as usize]);
        add_nearby(
            &mut out,
            0,
            &[1, 3],
            &poses[0],
            &frame,
            poses.len(),
            seen,
            range,
            None,
            &mut rng,
        );
        assert_eq!(out.len(), 2);
        let m = out[1];
        assert_eq!(m.id, 2);
        // Agent 0 faces +y: vehicle 2, 0.6 m along +y, is straight ahead.
        assert!((m.rel[0] - 0.6).abs() < 1e-12 && m.rel[1].abs() < 1e-12 && (m.rel[2] - 0.2).abs() < 1e-12);
    }
}
