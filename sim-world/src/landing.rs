//! The ground station's landing order (`mission.landing = "ordered"`, the default).
//!
//! Landing every vehicle straight down at once puts a vehicle of a stacked formation (an
//! octahedron's top over its bottom, a two-layer lattice) onto the one below it. Landing is
//! the operator's business, after the formation phase, so it may be planned centrally
//! from ground truth (the mocap, on hardware) without breaking the agents' promise: no
//! agent learns anything of another.
//!
//! The plan, made once when landing begins:
//! - **Order**: lowest first (ties by id). Vehicles already down come first and keep their
//!   place on the ground.
//! - **Spots**: each vehicle lands under itself if that spot is at least `gap` from every
//!   spot planned before it; otherwise at the nearest point of rings around it (radius
//!   `gap`, `2 gap`, ...; 16 points each) that is. So no two vehicles ever rest closer than
//!   `gap`, and no vehicle's final column holds another's spot.
//!
//! Every vehicle holds its position until released. Each step, in order, a waiting vehicle
//! is released (fly level to above its spot, then straight down) when nothing airborne is
//! in its way:
//! - no waiting vehicle would come closer than `gap` on that path, unless it is that close
//!   already and the path brings it no closer (neighbours of a tight formation may land
//!   side by side; what hovers under a column blocks it);
//! - no released vehicle's remaining path (level leg, then column) comes within `gap` of
//!   its own, seen from above (released vehicles descend in columns `gap` apart by
//!   construction).
//!
//! If nothing is moving and no vehicle can be released, the first waiting one goes anyway
//! and the plan counts it (`forced`); a test would see it.

/// What a vehicle is doing in the landing plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Holding its position until released.
    Waiting,
    /// On its way to its spot, or descending onto it.
    Released,
    /// On the ground.
    Down,
}

#[derive(Debug, Clone)]
pub struct LandingPlan {
    gap: f64,
    /// Landing order (vehicle ids).
    order: Vec<usize>,
    /// Ground spot (x, y) of each vehicle, by id.
    spots: Vec<[f64; 2]>,
    stage: Vec<Stage>,
    /// Releases made with something still in the way (nothing else could move).
    pub forced: u64,
}

/// Points per ring when a vehicle's own spot is taken.
const RING_POINTS: usize = 16;
/// Rings tried before giving up on a clear spot (then the farthest ring's first point).
const RINGS: usize = 64;

impl LandingPlan {
    /// Plan for vehicles at `pos`; `down[i]`: vehicle i is already on the ground.
    pub fn new(pos: &[[f64; 3]], down: &[bool], gap: f64) -> LandingPlan {
        let n = pos.len();
        let mut order: Vec<usize> = (0..n).collect();
        // Down first, then by height; the sort is stable, so ties keep id order.
        order.sort_by(|&a, &b| down[b].cmp(&down[a]).then(pos[a][2].total_cmp(&pos[b][2])));
        let mut spots = vec![[0.0; 2]; n];
        let mut planned: Vec<[f64; 2]> = Vec::with_capacity(n);
        for &i in &order {
            let own = [pos[i][0], pos[i][1]];
            let spot = if down[i] {
                own
            } else {
                clear_spot(own, &planned, gap)
            };
            spots[i] = spot;
            planned.push(spot);
        }
        let stage = down
            .iter()
            .map(|&d| if d { Stage::Down } else { Stage::Waiting })
            .collect();
        LandingPlan {
            gap,
            order,
            spots,
            stage,
            forced: 0,
        }
    }

    pub fn spot(&self, i: usize) -> [f64; 2] {
        self.spots[i]
    }

    pub fn stage(&self, i: usize) -> Stage {
        self.stage[i]
    }

    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// One step: mark vehicles that are down, then return the vehicles released now (in
    /// order), each to fly to its `spot` and land there.
    pub fn release(&mut self, pos: &[[f64; 3]], down: &[bool]) -> Vec<usize> {
        for (s, &d) in self.stage.iter_mut().zip(down) {
            if d {
                *s = Stage::Down;
            }
        }
        let mut out = Vec::new();
        for k in 0..self.order.len() {
            let i = self.order[k];
            if self.stage[i] == Stage::Waiting && self.clear(i, pos) {
                self.stage[i] = Stage::Released;
                out.push(i);
            }
        }
        let moving = self.stage.contains(&Stage::Released);
        if !moving {
            if let Some(&i) = self.order.iter().find(|&&i| self.stage[i] == Stage::Waiting) {
                self.stage[i] = Stage::Released;
                self.forced += 1;
                out.push(i);
            }
        }
        out
    }

    /// Whether waiting vehicle `i` may go now (see the module comment).
    fn clear(&self, i: usize, pos: &[[f64; 3]]) -> bool {
        let g = self.gap;
        let leg_i = ([pos[i][0], pos[i][1]], self.spots[i]);
        (0..pos.len()).filter(|&j| j != i).all(|j| {
            let xy = [pos[j][0], pos[j][1]];
            match self.stage[j] {
                Stage::Down => true,
                Stage::Waiting => {
                    let closest = closest_approach(pos[i], self.spots[i], pos[j]);
                    closest >= g || closest >= dist3(pos[i], pos[j]) - 1e-9
                }
                Stage::Released => segment_segment(leg_i, (xy, self.spots[j])) >= g,
            }
        })
    }
}

/// How close a vehicle at `from` comes to a point `other` that holds still, flying level to
/// above `spot` and then straight down to the ground.
fn closest_approach(from: [f64; 3], spot: [f64; 2], other: [f64; 3]) -> f64 {
    let xy = [other[0], other[1]];
    let dz = other[2] - from[2];
    let leg = point_segment(xy, ([from[0], from[1]], spot)).hypot(dz);
    let h = dist(xy, spot);
    // The descent passes the other's height if it is lower; otherwise it is closest at
    // the top of the column.
    let column = if other[2] < from[2] { h } else { h.hypot(dz) };
    leg.min(column)
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The nearest point to `own` (itself, then rings of `gap` steps) at least `gap` from every
/// point of `taken`.
fn clear_spot(own: [f64; 2], taken: &[[f64; 2]], gap: f64) -> [f64; 2] {
    let free = |p: [f64; 2]| taken.iter().all(|&t| dist(p, t) >= gap);
    if free(own) {
        return own;
    }
    let mut last = own;
    for ring in 1..=RINGS {
        let r = ring as f64 * gap;
        for k in 0..RING_POINTS {
            let a = k as f64 * std::f64::consts::TAU / RING_POINTS as f64;
            let p = [own[0] + r * a.cos(), own[1] + r * a.sin()];
            if free(p) {
                return p;
            }
            last = p;
        }
    }
    last
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Distance from point `p` to the segment `s`.
fn point_segment(p: [f64; 2], s: ([f64; 2], [f64; 2])) -> f64 {
    let (a, b) = s;
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * d[0], a[1] + t * d[1]])
}

/// Distance between two segments in the plane (zero if they cross).
fn segment_segment(s: ([f64; 2], [f64; 2]), r: ([f64; 2], [f64; 2])) -> f64 {
    let cross =
        |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let (d1, d2) = (cross(r.0, r.1, s.0), cross(r.0, r.1, s.1));
    let (d3, d4) = (cross(s.0, s.1, r.0), cross(s.0, s.1, r.1));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    point_segment(s.0, r)
        .min(point_segment(s.1, r))
        .min(point_segment(r.0, s))
        .min(point_segment(r.1, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GAP: f64 = 0.45;

    #[test]
    fn a_stacked_pair_lands_bottom_first_and_the_top_one_beside_it() {
        // The top of an octahedron right over its bottom.
        let pos = [[0.0, 0.0, 0.2], [0.0, 0.0, 1.6]];
        let mut p = LandingPlan::new(&pos, &[false, false], GAP);
        assert_eq!(p.order(), &[0, 1]);
        assert_eq!(p.spot(0), [0.0, 0.0], "the lower one lands under itself");
        assert!(dist(p.spot(1), p.spot(0)) >= GAP - 1e-12, "{:?}", p.spot(1));
        assert!(
            dist(p.spot(1), [0.0, 0.0]) <= GAP + 1e-12,
            "the nearest clear spot"
        );
        assert_eq!(p.release(&pos, &[false, false]), vec![0]);
        // The upper one stays until the lower one is down.
        let half = [[0.0, 0.0, 0.1], [0.0, 0.0, 1.6]];
        assert!(p.release(&half, &[false, false]).is_empty());
        assert_eq!(p.stage(1), Stage::Waiting);
        let landed = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.6]];
        assert_eq!(p.release(&landed, &[true, false]), vec![1]);
        assert_eq!(p.forced, 0);
    }

    #[test]
    fn vehicles_far_apart_all_go_at_once() {
        let pos = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.7], [0.0, 1.0, 1.3]];
        let mut p = LandingPlan::new(&pos, &[false; 3], GAP);
        assert_eq!(p.order(), &[1, 0, 2]);
        for (i, q) in pos.iter().enumerate() {
            assert_eq!(p.spot(i), [q[0], q[1]], "each lands under itself");
        }
        assert_eq!(p.release(&pos, &[false; 3]), vec![1, 0, 2]);
    }

    #[test]
    fn a_vehicle_already_down_keeps_its_place_and_blocks_that_spot() {
        // Vehicle 1 was landed by the watchdog right under vehicle 0.
        let pos = [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0]];
        let p = LandingPlan::new(&pos, &[false, true], GAP);
        assert_eq!(p.order(), &[1, 0]);
        assert_eq!(p.spot(1), [0.0, 0.0]);
        assert!(dist(p.spot(0), [0.0, 0.0]) >= GAP);
        assert_eq!(p.stage(1), Stage::Down);
    }

    #[test]
    fn no_two_spots_closer_than_the_gap_for_a_dense_stack() {
        // A 3 x 3 x 3 lattice at 0.3 m spacing: most columns hold three vehicles.
        let mut pos = Vec::new();
        for i in 0..27 {
            pos.push([
                (i % 3) as f64 * 0.3,
                ((i / 3) % 3) as f64 * 0.3,
                0.5 + (i / 9) as f64 * 0.3,
            ]);
        }
        let p = LandingPlan::new(&pos, &[false; 27], GAP);
        for a in 0..27 {
            for b in 0..a {
                assert!(dist(p.spot(a), p.spot(b)) >= GAP - 1e-9, "{a} {b}");
            }
        }
    }

    #[test]
    fn a_level_leg_waits_for_a_waiting_vehicle_near_its_height() {
        // Vehicle 0 is down under vehicle 1, which must move aside to (0.45, 0); vehicle 2
        // hovers 0.3 m off that leg, 5 cm higher.
        let mut pos = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.2], [0.1, 0.3, 1.25]];
        let p = LandingPlan::new(&pos, &[true, false, false], GAP);
        assert_eq!(p.spot(1), [0.45, 0.0]);
        assert!(dist([0.1, 0.3], p.spot(1)) >= GAP, "not under 1's column");
        assert!(!p.clear(1, &pos), "2 is beside the leg at its height");
        pos[2][2] = 1.2 + GAP + 0.01;
        assert!(p.clear(1, &pos), "2 is above the leg by more than the gap");
        pos[2][2] = 1.2 - GAP - 0.01;
        assert!(p.clear(1, &pos), "2 is below the leg and off the column");
    }

    #[test]
    fn a_column_waits_for_anything_below_it() {
        // Vehicle 1's spot (set by hand) is 0.2 m from where vehicle 0 hovers, 0.6 m lower:
        // the level leg is clear, the descent is not.
        let pos = [[0.0, 0.0, 0.6], [0.6, 0.0, 1.2]];
        let mut p = LandingPlan::new(&pos, &[false, false], GAP);
        p.spots[1] = [0.2, 0.0];
        assert!(!p.clear(1, &pos), "0 hovers under 1's column");
        p.spots[1] = [0.2 + GAP, 0.0];
        assert!(p.clear(1, &pos));
    }

    #[test]
    fn crossing_legs_never_fly_together() {
        let s = ([0.0, 0.0], [1.0, 1.0]);
        let r = ([0.0, 1.0], [1.0, 0.0]);
        assert_eq!(segment_segment(s, r), 0.0);
        let parallel = ([0.0, 0.5], [1.0, 0.5]);
        let below = ([0.0, 0.0], [1.0, 0.0]);
        assert!((segment_segment(parallel, below) - 0.5).abs() < 1e-12);
        assert!((point_segment([0.5, 1.0], below) - 1.0).abs() < 1e-12);
        assert!((point_segment([2.0, 0.0], below) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn neighbours_at_one_height_land_side_by_side() {
        // 0.3 m apart at one height: the second's spot is offset, and its leg waits for the
        // first to be down; descending never brings them closer than they hover.
        let pos = [[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]];
        let mut p = LandingPlan::new(&pos, &[false; 2], GAP);
        assert_eq!(p.release(&pos, &[false; 2]), vec![0]);
        assert_eq!(p.forced, 0);
        assert_eq!(p.stage(1), Stage::Waiting);
    }

    #[test]
    fn when_nothing_can_move_the_first_waiting_one_is_forced_and_counted() {
        // Each one's leg (spots set by hand) runs through the other.
        let pos = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]];
        let mut p = LandingPlan::new(&pos, &[false; 2], GAP);
        p.spots = vec![[2.0, 0.0], [-1.0, 0.0]];
        assert_eq!(p.release(&pos, &[false; 2]), vec![0]);
        assert_eq!(p.forced, 1);
    }
}
