//! The control law, in the agent's own frame:
//!
//! ```text
//! u_i = sum_j A_ij q_j + k_d atan(|q_j| - s d*_ij) q_j            (paper, law (2))
//!     + e_z k_v sum_j atan(q_j,z - s dz*_ij)                      (Skein, optional)
//!     + k_g g_i + v_g                                             (Skein: leaders in a maneuver)
//! ```
//!
//! `A_ij`, `d*` and `dz*` come from the gains row of the formation the operator's
//! directive names (`formation`, one row per formation, all distributed before the
//! flight); `s` is the directive's scale (1 unless the operator scales the formation). A
//! leader's measurement may carry its goal point `g_i` (relative, in its own frame) and the
//! goal's velocity `v_g`; nobody else's does. Without maneuvers the directive is
//! `formation = 0, s = 1`, no goal: law (2) exactly as before.
//!
//! then saturated to `max_speed` and passed through collision avoidance
//! ([`crate::avoid`]), which may turn it or stop it. `A_ij = [[a,-b,0],[b,a,0],[0,0,c]]` commutes with any
//! rotation about z, so the result does not depend on the agent's (unknown) yaw.
//!
//! Why the vertical term: the linear part's kernel contains a vertical scaling of either
//! sign, and distances cannot tell a formation from its mirror image in z, so from a flat
//! or random start about half of the runs would settle upside down. Every agent knows
//! which way is up, so a bounded term on the measured vertical offsets fixes the sign
//! without any communication. It vanishes at the desired formation, is odd in each pair
//! (so the centroid still does not drift), and can be switched off to run the paper's law
//! exactly.

use skein_config::{AgentGains, NeighborGain};
use skein_protocol::{Directive, Measurement};

use crate::avoid::{avoid, AvoidOptions};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOptions {
    pub k_d: f64,
    pub k_v: f64,
    pub vertical_term: bool,
    pub max_speed: f64,
    /// Gain on a leader's goal point (1/s).
    pub goal_gain: f64,
}

#[derive(Debug, Clone)]
pub struct Controller {
    /// Neighbour gains of each formation (index = the directive's `formation`), each
    /// sorted by neighbour id (binary search, no allocation per step), and that
    /// formation's scale-term and vertical-term gains (`opts.k_d`/`k_v` for the first).
    sets: Vec<Vec<NeighborGain>>,
    scalars: Vec<(f64, f64)>,
    opts: LawOptions,
    avoidance: AvoidOptions,
    /// This agent's id and the swarm size: any other id below it is a vehicle the sensor
    /// may report (for avoidance only) even if it is not a neighbour in the graph.
    me: u32,
    swarm_size: u32,
}

/// Result of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The command to send: the law's output after saturation and avoidance.
    pub vel: [f64; 3],
    /// The law's output after saturation, before avoidance.
    pub law: [f64; 3],
    /// [`skein_protocol::cmd_flags`] set by avoidance (AVOIDING, BLOCKED).
    pub flags: u8,
    /// Neighbours that were measured and used.
    pub used: usize,
    /// Whether the speed limit cut the command.
    pub saturated: bool,
}

impl Controller {
    /// A controller without collision avoidance that knows only its graph neighbours.
    pub fn new(row: &AgentGains, opts: LawOptions) -> Controller {
        Controller::with_formations(&[(row, opts.k_d, opts.k_v)], opts)
    }

    /// A controller for several formations: `rows[k]` is this agent's gains row for
    /// formation k (k = 0 the mission's first) with that formation's `k_d` and `k_v`.
    pub fn with_formations(rows: &[(&AgentGains, f64, f64)], opts: LawOptions) -> Controller {
        let scalars = rows.iter().map(|(_, kd, kv)| (*kd, *kv)).collect();
        let rows: Vec<&AgentGains> = rows.iter().map(|(r, _, _)| *r).collect();
        let sets: Vec<Vec<NeighborGain>> = rows
            .iter()
            .map(|r| {
                let mut g = r.neighbors.clone();
                g.sort_by_key(|g| g.id);
                g
            })
            .collect();
        let me = rows.first().map_or(0, |r| r.id);
        let swarm_size = sets
            .iter()
            .flatten()
            .map(|g| g.id + 1)
            .max()
            .unwrap_or(0)
            .max(me + 1);
        Controller {
            sets,
            scalars,
            opts,
            avoidance: AvoidOptions {
                enabled: false,
                ..AvoidOptions::paper()
            },
            me,
            swarm_size,
        }
    }

    /// How many formations this agent has gains for.
    pub fn formations(&self) -> usize {
        self.sets.len()
    }

    /// Turn collision avoidance on (or off) with these options.
    pub fn with_avoidance(mut self, avoidance: AvoidOptions) -> Controller {
        self.avoidance = avoidance;
        self
    }

    /// The number of vehicles in the swarm (ids `0..n`), from the gains file.
    pub fn with_swarm_size(mut self, n: u32) -> Controller {
        self.swarm_size = self.swarm_size.max(n);
        self
    }

    pub fn avoidance(&self) -> &AvoidOptions {
        &self.avoidance
    }

    /// A neighbour in the first formation's graph.
    pub fn is_neighbor(&self, id: u32) -> bool {
        self.gain(0, id).is_some()
    }

    /// Whether the sensor may report vehicle `id`: another vehicle of this swarm.
    pub fn is_vehicle(&self, id: u32) -> bool {
        id < self.swarm_size && id != self.me
    }

    pub fn neighbor_count(&self) -> usize {
        self.sets.first().map_or(0, Vec::len)
    }

    fn gain(&self, set: usize, id: u32) -> Option<&NeighborGain> {
        let gains = self.sets.get(set)?;
        gains.binary_search_by_key(&id, |g| g.id).ok().map(|i| &gains[i])
    }

    /// One step of the law, then avoidance. Neighbours not in `measurements` (out of
    /// sensing range, lost this step) simply contribute nothing to the law; vehicles that
    /// are not graph neighbours take part in avoidance only. Ids that are not vehicles of
    /// the swarm are rejected earlier by [`crate::intake`].
    pub fn step(&self, measurements: &[Measurement]) -> Command {
        self.step_directed(measurements, &Directive::default())
    }

    /// [`Controller::step`] under the operator's directive (which the intake checked names
    /// a formation this agent has gains for).
    pub fn step_directed(&self, measurements: &[Measurement], directive: &Directive) -> Command {
        let o = &self.opts;
        let set = directive.formation as usize;
        let s = directive.scale;
        let (k_d, k_v) = self.scalars.get(set).copied().unwrap_or((o.k_d, o.k_v));
        let mut u = [0.0f64; 3];
        let mut used = 0;
        for m in measurements {
            let Some(g) = self.gain(set, m.id) else { continue };
            let [x, y, z] = m.rel;
            // Linear term A_ij q_j.
            u[0] += g.a * x - g.b * y;
            u[1] += g.b * x + g.a * y;
            u[2] += g.c * z;
            // Scale term: pull together when too far, push apart when too close.
            let d = (x * x + y * y + z * z).sqrt();
            let f = k_d * (d - s * g.distance).atan();
            u[0] += f * x;
            u[1] += f * y;
            u[2] += f * z;
            if o.vertical_term {
                u[2] += k_v * (z - s * g.dz).atan();
            }
            used += 1;
        }
        for (uk, vk) in u.iter_mut().zip(directive.velocity) {
            *uk += vk;
        }
        if let Some(goal) = &directive.goal {
            for (uk, gk) in u.iter_mut().zip(goal) {
                *uk += o.goal_gain * gk;
            }
        }
        let (law, saturated) = saturate(u, o.max_speed);
        let a = avoid(law, measurements, &self.avoidance);
        Command {
            vel: a.vel,
            law,
            flags: a.flags,
            used,
            saturated,
        }
    }
}

/// Scale `u` down to norm `max` if it is longer (direction kept: a positive scaling,
/// which the paper shows does not affect convergence).
pub fn saturate(u: [f64; 3], max: f64) -> ([f64; 3], bool) {
    let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    if n > max && n > 0.0 {
        let s = max / n;
        ([u[0] * s, u[1] * s, u[2] * s], true)
    } else {
        (u, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> AgentGains {
        AgentGains {
            id: 0,
            neighbors: vec![
                NeighborGain {
                    id: 2,
                    a: 0.5,
                    b: 0.25,
                    c: 0.3,
                    distance: 1.0,
                    dz: 0.5,
                },
                NeighborGain {
                    id: 1,
                    a: 0.2,
                    b: -0.1,
                    c: 0.1,
                    distance: 2.0,
                    dz: 0.0,
                },
            ],
        }
    }

    fn opts(vertical: bool) -> LawOptions {
        LawOptions {
            k_d: 0.2,
            k_v: 0.3,
            vertical_term: vertical,
            max_speed: 100.0,
            goal_gain: 0.5,
        }
    }

    #[test]
    fn matches_law_by_hand() {
        let c = Controller::new(&row(), opts(false));
        let q = [1.0, 0.5, 0.25];
        let cmd = c.step(&[Measurement { id: 2, rel: q }]);
        let d = (1.0f64 + 0.25 + 0.0625).sqrt();
        let f = 0.2 * (d - 1.0).atan();
        let want = [
            0.5 * 1.0 - 0.25 * 0.5 + f * 1.0,
            0.25 * 1.0 + 0.5 * 0.5 + f * 0.5,
            0.3 * 0.25 + f * 0.25,
        ];
        for (got, want) in cmd.vel.iter().zip(want) {
            assert!((got - want).abs() < 1e-12);
        }
        assert_eq!(cmd.used, 1);
        let cv = Controller::new(&row(), opts(true)).step(&[Measurement { id: 2, rel: q }]);
        assert!((cv.vel[2] - want[2] - 0.3 * (0.25f64 - 0.5).atan()).abs() < 1e-12);
    }

    #[test]
    fn independent_of_yaw() {
        // Rotating every measurement by psi rotates the command by psi.
        let c = Controller::new(&row(), opts(true));
        let m = [
            Measurement {
                id: 1,
                rel: [0.3, -1.2, 0.4],
            },
            Measurement {
                id: 2,
                rel: [1.5, 0.2, -0.3],
            },
        ];
        let u = c.step(&m).vel;
        let psi = 1.1f64;
        let rot = |v: [f64; 3]| {
            [
                psi.cos() * v[0] - psi.sin() * v[1],
                psi.sin() * v[0] + psi.cos() * v[1],
                v[2],
            ]
        };
        let mr: Vec<Measurement> = m
            .iter()
            .map(|x| Measurement {
                id: x.id,
                rel: rot(x.rel),
            })
            .collect();
        let ur = c.step(&mr).vel;
        let want = rot(u);
        for k in 0..3 {
            assert!((ur[k] - want[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn a_directive_picks_the_formation_scales_the_distances_and_adds_the_goal() {
        let other = AgentGains {
            id: 0,
            neighbors: vec![NeighborGain {
                id: 1,
                a: 0.0,
                b: 0.0,
                c: 0.0,
                distance: 3.0,
                dz: 0.0,
            }],
        };
        let c = Controller::with_formations(&[(&row(), 0.2, 0.3), (&other, 0.2, 0.3)], opts(false));
        assert_eq!(c.formations(), 2);
        let q = [2.0, 0.0, 0.0];
        let m = [Measurement { id: 1, rel: q }];
        // Formation 1, scale 0.5: only the scale term, toward a desired 1.5 m.
        let d = Directive {
            formation: 1,
            scale: 0.5,
            goal: None,
            velocity: [0.0; 3],
        };
        let u = c.step_directed(&m, &d).vel;
        let want = 0.2 * (2.0f64 - 1.5).atan() * 2.0;
        assert!((u[0] - want).abs() < 1e-12 && u[1] == 0.0 && u[2] == 0.0, "{u:?}");
        // The same measurement under the default directive is formation 0's law.
        assert_eq!(c.step_directed(&m, &Directive::default()), c.step(&m));
        // A goal adds gain x offset + the goal's velocity.
        let g = Directive {
            goal: Some([0.0, 1.0, 0.0]),
            velocity: [0.0, 0.0, 0.25],
            ..d
        };
        let ug = c.step_directed(&m, &g).vel;
        assert!((ug[0] - want).abs() < 1e-12 && (ug[1] - 0.5).abs() < 1e-12 && (ug[2] - 0.25).abs() < 1e-12);
    }

    #[test]
    fn saturates_keeping_direction() {
        let (v, s) = saturate([3.0, 4.0, 0.0], 0.5);
        assert!(s);
        assert!((v[0] - 0.3).abs() < 1e-12 && (v[1] - 0.4).abs() < 1e-12);
        let (v, s) = saturate([0.1, 0.0, 0.0], 0.5);
        assert!(!s);
        assert_eq!(v, [0.1, 0.0, 0.0]);
    }

    #[test]
    fn unknown_and_missing_neighbours_contribute_nothing() {
        let c = Controller::new(&row(), opts(true));
        let cmd = c.step(&[Measurement {
            id: 9,
            rel: [5.0, 5.0, 5.0],
        }]);
        assert_eq!(cmd.vel, [0.0; 3]);
        assert_eq!(cmd.used, 0);
    }
}
