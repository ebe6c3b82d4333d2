//! Other vehicles near an agent, added to its measurement so that its collision avoidance
//! sees every vehicle it could hit, not only its neighbours in the sensing graph (a motion
//! capture system or an onboard range sensor sees them all). The agent uses them for
//! avoidance only; the control law still uses only its graph neighbours.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use skein_config::scenario::Avoidance;
use skein_protocol::{Measurement, Sensing};

use crate::vehicle::Vehicle;

/// The region in which other vehicles are reported: a superset of every avoidance mode's
/// active region, with a margin for motion between two measurements.
#[derive(Debug, Clone, Copy)]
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

/// Append to `s` every vehicle within `range` of agent `i` that `s` does not already list,
/// in id order, with the same noise model as the graph measurements (drawn after them, so
/// a seeded run repeats exactly).
pub fn add_nearby<R: Rng>(
    s: &mut Sensing,
    i: usize,
    vehicles: &[Vehicle],
    range: NearbyRange,
    noise_std: f64,
    rng: &mut R,
) {
    let me = &vehicles[i];
    let noise = (noise_std > 0.0).then(|| Normal::new(0.0, noise_std).expect("finite std"));
    let listed = s.neighbors.len();
    for (j, other) in vehicles.iter().enumerate() {
        if j == i || s.neighbors[..listed].iter().any(|m| m.id as usize == j) {
            continue;
        }
        let w = [
            other.pos[0] - me.pos[0],
            other.pos[1] - me.pos[1],
            other.pos[2] - me.pos[2],
        ];
        if w[0].hypot(w[1]) >= range.horizontal || w[2].abs() >= range.vertical {
            continue;
        }
        let mut rel = me.world_to_local(w);
        if let Some(n) = &noise {
            for r in &mut rel {
                *r += n.sample(rng);
            }
        }
        s.neighbors.push(Measurement { id: j as u32, rel });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use skein_config::scenario::VehicleModel;

    #[test]
    fn adds_close_vehicles_once_in_own_frame() {
        let v = |id, p| Vehicle::new(id, VehicleModel::Kinematic, p, std::f64::consts::FRAC_PI_2, 1.0);
        let vehicles = vec![
            v(0, [0.0, 0.0, 1.0]),
            v(1, [0.5, 0.0, 1.0]), // graph neighbour, already listed
            v(2, [0.0, 0.6, 1.2]), // close: added
            v(3, [3.0, 0.0, 1.0]), // far
            v(4, [0.1, 0.0, 3.0]), // far above
        ];
        let mut s = Sensing {
            agent: 0,
            seq: 0,
            stamp_ns: 0,
            neighbors: vec![Measurement {
                id: 1,
                rel: [0.0, -0.5, 0.0],
            }],
        };
        let range = NearbyRange {
            horizontal: 0.825,
            vertical: 1.05,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        add_nearby(&mut s, 0, &vehicles, range, 0.0, &mut rng);
        assert_eq!(s.neighbors.len(), 2);
        let m = s.neighbors[1];
        assert_eq!(m.id, 2);
        // Agent 0 faces +y: vehicle 2, 0.6 m along +y, is straight ahead.
        assert!((m.rel[0] - 0.6).abs() < 1e-12 && m.rel[1].abs() < 1e-12 && (m.rel[2] - 0.2).abs() < 1e-12);
    }
}
