//! Collision avoidance from the agent's own measurements (the paper's scheme).
//!
//! Every other vehicle the agent can see is wrapped in a safety region. If the commanded
//! velocity points into the region of a nearby vehicle (one within the activation
//! distance), the command is turned to the *nearest* direction that clears every nearby
//! region; if that needs more than 90 degrees, the vehicle stops until a direction frees up.
//! A rotation of less than 90 degrees keeps `u · u_law > 0`, which is what the paper's
//! robustness to rotated commands relies on.
//!
//! Three modes ([`Mode`]):
//!
//! - [`Mode::Cylinder`] (default): vertical cylinders of radius `radius` and height
//!   `height` centred on each neighbour. The command is rotated about the local z axis
//!   (which is true vertical, so the unknown yaw does not matter); its horizontal speed and
//!   its vertical component are kept. The blocked headings of one neighbour at horizontal
//!   distance `rho` and bearing `beta` form the open interval `beta ± asin(radius / rho)`
//!   (the tangent directions are free: they graze the cylinder), or the open half-plane
//!   `beta ± 90°` once inside it. The nearest free heading is therefore an interval end
//!   point, computed exactly.
//! - [`Mode::Grid`]: the authors' flown version: the same cylinders, but only `headings`
//!   (50, i.e. 7.2 degrees) equally spaced candidate headings are tried, with their test
//!   ("blocked if the ray passes within `radius`", rotation strictly below 90 degrees,
//!   ties to the lower heading index).
//! - [`Mode::Sphere`]: spheres of radius `radius` and a full 3D rotation of the command
//!   (speed kept): blocked directions form an open cone around each nearby neighbour, and
//!   the nearest free direction lies on a cone boundary or where two boundaries cross.
//!
//! Cylinders have a finite height, so a vehicle could also enter one through its top or
//! bottom, which no rotation about z can prevent. The cylinder modes therefore also drop
//! the vertical component of the command while it would take the vehicle vertically
//! towards a neighbour that overlaps it horizontally (Skein's addition; the authors'
//! cylinders were infinitely tall).
//!
//! Everything here is pure, deterministic and allocation-free: candidates are generated
//! and checked on the fly from the measurement slice (O(m^2) for cylinders, O(m^3) for
//! spheres, with m the few vehicles inside the activation distance).

use std::f64::consts::{FRAC_PI_2, PI};

use skein_config::scenario::Escape;
use skein_protocol::{cmd_flags, Measurement};

/// Angular tolerance (radians) for "on the boundary" and for ties.
const EPS: f64 = 1e-9;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Exact boundary direction, rotation about local z.
    Cylinder,
    /// The authors' heading grid, rotation about local z.
    Grid { headings: u32 },
    /// Exact boundary direction in 3D, against spheres.
    Sphere,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidOptions {
    pub enabled: bool,
    pub mode: Mode,
    /// Keep-out distance between vehicle centres (horizontal for cylinders), metres.
    pub radius: f64,
    /// Full height of a neighbour's safety cylinder (it reaches `height / 2` above and
    /// below the neighbour's centre), metres. Unused by [`Mode::Sphere`].
    pub height: f64,
    /// Neighbours farther than this (horizontally for cylinders, in 3D for spheres) are
    /// ignored. Must be at least `radius`.
    pub activation: f64,
    /// What a stopped vehicle does (cylinder modes; see [`climb_out`]).
    pub escape: Escape,
}

impl AvoidOptions {
    /// The scheme as the authors flew it with the pyramid (radius 0.45 m, activation
    /// 0.55 m), with the exact boundary direction.
    pub fn paper() -> AvoidOptions {
        AvoidOptions {
            enabled: true,
            mode: Mode::Cylinder,
            radius: 0.45,
            height: 1.0,
            activation: 0.55,
            escape: Escape::None,
        }
    }

    /// How far outside the cylinder's top or bottom a neighbour still counts (the same
    /// margin the activation distance leaves horizontally).
    fn vertical_reach(&self) -> f64 {
        self.height / 2.0 + (self.activation - self.radius)
    }
}

/// The command after avoidance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Avoided {
    pub vel: [f64; 3],
    /// [`cmd_flags::AVOIDING`] if the command was changed, [`cmd_flags::BLOCKED`] if the
    /// vehicle was stopped (horizontally for cylinders, entirely for spheres).
    pub flags: u8,
    /// Rotation applied (radians, positive counter-clockwise about z for cylinders).
    pub rotation: f64,
}

impl Avoided {
    fn unchanged(u: [f64; 3]) -> Avoided {
        Avoided {
            vel: u,
            flags: 0,
            rotation: 0.0,
        }
    }
}

/// Apply avoidance to command `u` given what the agent sees (relative positions of other
/// vehicles in its own frame; neighbours in the graph or not).
pub fn avoid(u: [f64; 3], seen: &[Measurement], o: &AvoidOptions) -> Avoided {
    if !o.enabled {
        return Avoided::unchanged(u);
    }
    match o.mode {
        Mode::Cylinder | Mode::Grid { .. } => {
            let mut out = match o.mode {
                Mode::Grid { headings } => horizontal_grid(u, seen, o, headings.max(1)),
                _ => horizontal_exact(u, seen, o),
            };
            if vertical_guard(out.vel[2], seen, o) {
                out.vel[2] = 0.0;
                out.flags |= cmd_flags::AVOIDING;
            }
            out
        }
        Mode::Sphere => sphere_exact(u, seen, o),
    }
}

/// Two vehicles closer than this in height count as level: the higher id is the upper one.
/// Larger than the measurement noise (1 cm at most in Skein's studies), so both see the
/// same order.
const LEVEL_BAND_M: f64 = 0.1;

/// After being stopped this long (s), a vehicle no longer waits for level neighbours of
/// higher id: they may not be stopped themselves, so they would never climb.
pub const CLIMB_PATIENCE_S: f64 = 2.0;

/// `escape = "climb"`: a vehicle that cylinder avoidance has stopped (`flags` has BLOCKED)
/// climbs over what stops it, when no vehicle whose cylinder reaches it is above it within
/// the keep-out radius horizontally, and,
/// of level ones (within 0.1 m), none has a higher id unless it has been stopped for
/// [`CLIMB_PATIENCE_S`] already (`stopped_s`, the agent's own count; `me`, its own id). It
/// climbs at the horizontal speed its law asked for (`law`), so it stops when the law
/// does. Once above their cylinders they no longer block it, it flies on over them, and
/// the vertical guard keeps it from descending onto one. Each vehicle decides from its own
/// measurements and the ids it measures, and nothing above it is climbed into. Sphere
/// mode already turns commands in 3D: unchanged there, as with `Escape::None`.
#[allow(clippy::too_many_arguments)]
pub fn climb_out(
    vel: [f64; 3],
    flags: u8,
    law: [f64; 3],
    seen: &[Measurement],
    o: &AvoidOptions,
    me: u32,
    stopped_s: f64,
) -> ([f64; 3], u8) {
    if o.escape != Escape::Climb
        || flags & cmd_flags::BLOCKED == 0
        || !matches!(o.mode, Mode::Cylinder | Mode::Grid { .. })
    {
        return (vel, flags);
    }
    let reach = o.vertical_reach();
    let patient = stopped_s >= CLIMB_PATIENCE_S;
    let mut pressed = false;
    for m in seen {
        let [x, y, z] = m.rel;
        if planar(x, y) >= o.activation || z.abs() >= reach {
            continue;
        }
        pressed = true;
        // Above and overlapping horizontally: climbing would enter its cylinder from
        // below. Above but off to the side, it is passed at a safe horizontal distance.
        let above = z > LEVEL_BAND_M && planar(x, y) < o.radius;
        let level_first = z.abs() <= LEVEL_BAND_M && m.id > me && !patient;
        if above || level_first {
            return (vel, flags);
        }
    }
    let climb = planar(law[0], law[1]);
    if !pressed || climb <= vel[2] {
        return (vel, flags);
    }
    ([vel[0], vel[1], climb], flags | cmd_flags::AVOIDING)
}

/// Wrap an angle to (-pi, pi].
fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

/// Horizontal distance. Not `f64::hypot`: it guards against overflow that cannot happen
/// here (measurements are bounded by `skein_protocol::codec::MAX_MAGNITUDE`, 1e4 m) and costs
/// several times a square root, once per neighbour per step: 4.6% of an agent's CPU with
/// 99 neighbours (`perf`, BENCHMARKS.md).
#[inline]
fn planar(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

/// A neighbour's blocked heading interval `(bearing - half, bearing + half)` (open), if it
/// is close enough to matter.
fn blocked_interval(m: &Measurement, o: &AvoidOptions) -> Option<(f64, f64)> {
    let [x, y, z] = m.rel;
    // Far above/below, far away, or exactly above/below: every horizontal direction
    // moves away from it. (The height first: it needs no square root.)
    if z.abs() >= o.vertical_reach() {
        return None;
    }
    let rho = planar(x, y);
    if rho >= o.activation || rho < 1e-9 {
        return None;
    }
    let half = if rho > o.radius {
        (o.radius / rho).asin()
    } else {
        FRAC_PI_2
    };
    Some((y.atan2(x), half))
}

/// Whether heading `theta` is outside every blocked interval.
fn heading_free(theta: f64, intervals: &[(f64, f64)]) -> bool {
    intervals
        .iter()
        .all(|&(beta, half)| wrap(theta - beta).abs() >= half - EPS)
}

/// Most blocked intervals kept on the stack; more (a crowd of over 32 vehicles inside the
/// activation distance) are computed into a heap buffer instead, with the same result.
const STACK_INTERVALS: usize = 32;

fn horizontal_exact(u: [f64; 3], seen: &[Measurement], o: &AvoidOptions) -> Avoided {
    let speed = u[0].hypot(u[1]);
    if speed < 1e-12 {
        return Avoided::unchanged(u);
    }
    // Each active neighbour's interval once (its atan2 and asin), in measurement order,
    // then every check against the list: the same numbers as computing them per check.
    let active = seen.iter().filter_map(|m| blocked_interval(m, o));
    let mut stack = [(0.0, 0.0); STACK_INTERVALS];
    let mut heap = Vec::new();
    let mut count = 0;
    for iv in active {
        if count < STACK_INTERVALS {
            stack[count] = iv;
        } else {
            if heap.is_empty() {
                heap.extend_from_slice(&stack);
            }
            heap.push(iv);
        }
        count += 1;
    }
    let intervals: &[(f64, f64)] = if count <= STACK_INTERVALS {
        &stack[..count]
    } else {
        &heap
    };
    horizontal_exact_with(u, speed, intervals)
}

fn horizontal_exact_with(u: [f64; 3], speed: f64, intervals: &[(f64, f64)]) -> Avoided {
    let theta = u[1].atan2(u[0]);
    if heading_free(theta, intervals) {
        return Avoided::unchanged(u);
    }
    // The nearest free heading is an end point of some blocked interval.
    let mut best: Option<f64> = None; // signed rotation
    for &(beta, half) in intervals {
        for cand in [beta - half, beta + half] {
            if !heading_free(cand, intervals) {
                continue;
            }
            let rot = wrap(cand - theta);
            best = Some(match best {
                None => rot,
                // Smaller rotation wins; on a tie turn right (clockwise), so two vehicles
                // meeting head-on both turn right and pass each other.
                Some(b) if rot.abs() < b.abs() - EPS || (rot.abs() <= b.abs() + EPS && rot < b) => rot,
                Some(b) => b,
            });
        }
    }
    match best {
        Some(rot) if rot.abs() <= FRAC_PI_2 + EPS => {
            let h = theta + rot;
            Avoided {
                vel: [speed * h.cos(), speed * h.sin(), u[2]],
                flags: cmd_flags::AVOIDING,
                rotation: rot,
            }
        }
        _ => Avoided {
            vel: [0.0, 0.0, u[2]],
            flags: cmd_flags::BLOCKED,
            rotation: 0.0,
        },
    }
}

/// The authors' test: the horizontal ray along `h` (unit) from the agent passes within
/// `radius` of an active neighbour in front of it.
fn grid_blocked(h: [f64; 2], seen: &[Measurement], o: &AvoidOptions) -> bool {
    seen.iter().any(|m| {
        let [x, y, z] = m.rel;
        let rho = planar(x, y);
        if rho >= o.activation || z.abs() >= o.vertical_reach() {
            return false;
        }
        let along = h[0] * x + h[1] * y;
        if along <= 0.0 {
            return false;
        }
        let (mx, my) = (along * h[0] - x, along * h[1] - y);
        planar(mx, my) <= o.radius
    })
}

fn horizontal_grid(u: [f64; 3], seen: &[Measurement], o: &AvoidOptions, headings: u32) -> Avoided {
    let speed = u[0].hypot(u[1]);
    if speed < 1e-12 {
        return Avoided::unchanged(u);
    }
    let dir = [u[0] / speed, u[1] / speed];
    if !grid_blocked(dir, seen, o) {
        return Avoided::unchanged(u);
    }
    let mut best: Option<(f64, [f64; 2])> = None;
    for k in 0..headings {
        let a = 2.0 * PI * k as f64 / headings as f64;
        let h = [a.cos(), a.sin()];
        let dot = h[0] * dir[0] + h[1] * dir[1];
        // Strictly less than 90 degrees; the largest dot product wins, ties to lower k.
        if dot <= 0.0 || grid_blocked(h, seen, o) {
            continue;
        }
        if best.is_none_or(|(b, _)| dot > b) {
            best = Some((dot, h));
        }
    }
    match best {
        Some((_, h)) => {
            let rot = wrap(h[1].atan2(h[0]) - dir[1].atan2(dir[0]));
            Avoided {
                vel: [speed * h[0], speed * h[1], u[2]],
                flags: cmd_flags::AVOIDING,
                rotation: rot,
            }
        }
        None => Avoided {
            vel: [0.0, 0.0, u[2]],
            flags: cmd_flags::BLOCKED,
            rotation: 0.0,
        },
    }
}

/// Whether the vertical command `vz` takes the vehicle towards a neighbour that overlaps it
/// horizontally and is within the cylinder's vertical reach.
fn vertical_guard(vz: f64, seen: &[Measurement], o: &AvoidOptions) -> bool {
    if vz == 0.0 {
        return false;
    }
    seen.iter().any(|m| {
        let [x, y, z] = m.rel;
        planar(x, y) < o.radius && z.abs() < o.vertical_reach() && vz * z > 0.0
    })
}

// ---- spheres -----------------------------------------------------------------------------

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A nearby neighbour's blocked cone: unit axis and half-angle (open cone).
fn cone(m: &Measurement, o: &AvoidOptions) -> Option<([f64; 3], f64)> {
    let d = norm(m.rel);
    if d >= o.activation || d < 1e-9 {
        return None;
    }
    let half = if d > o.radius {
        (o.radius / d).asin()
    } else {
        FRAC_PI_2
    };
    Some((scale(m.rel, 1.0 / d), half))
}

fn direction_free(d: [f64; 3], seen: &[Measurement], o: &AvoidOptions) -> bool {
    seen.iter()
        .filter_map(|m| cone(m, o))
        .all(|(axis, half)| dot(d, axis).clamp(-1.0, 1.0).acos() >= half - EPS)
}

/// The point of cone `(axis, half)`'s boundary nearest to unit vector `d`.
fn nearest_on_cone(d: [f64; 3], axis: [f64; 3], half: f64) -> [f64; 3] {
    let c = dot(d, axis);
    let mut w = [d[0] - c * axis[0], d[1] - c * axis[1], d[2] - c * axis[2]];
    let n = norm(w);
    if n < 1e-12 {
        // `d` is the axis: every boundary point is as near; pick the one to the right.
        w = cross(axis, [0.0, 0.0, 1.0]);
        if norm(w) < 1e-12 {
            w = [1.0, 0.0, 0.0];
        }
    }
    let w = scale(w, 1.0 / norm(w));
    let (s, c) = half.sin_cos();
    [
        c * axis[0] + s * w[0],
        c * axis[1] + s * w[1],
        c * axis[2] + s * w[2],
    ]
}

/// The (up to two) unit vectors on both cones' boundaries.
fn cone_crossings(a: ([f64; 3], f64), b: ([f64; 3], f64)) -> Option<[[f64; 3]; 2]> {
    let c = dot(a.0, b.0);
    let s2 = 1.0 - c * c;
    if s2 < 1e-12 {
        return None;
    }
    let (ca, cb) = (a.1.cos(), b.1.cos());
    let x = (ca - c * cb) / s2;
    let y = (cb - c * ca) / s2;
    let in_plane = x * x + y * y + 2.0 * x * y * c;
    let z2 = (1.0 - in_plane) / s2;
    if z2 < 0.0 {
        return None;
    }
    let z = z2.sqrt();
    let n = cross(a.0, b.0);
    let p = [
        x * a.0[0] + y * b.0[0],
        x * a.0[1] + y * b.0[1],
        x * a.0[2] + y * b.0[2],
    ];
    Some([
        [p[0] + z * n[0], p[1] + z * n[1], p[2] + z * n[2]],
        [p[0] - z * n[0], p[1] - z * n[1], p[2] - z * n[2]],
    ])
}

fn sphere_exact(u: [f64; 3], seen: &[Measurement], o: &AvoidOptions) -> Avoided {
    let speed = norm(u);
    if speed < 1e-12 {
        return Avoided::unchanged(u);
    }
    let d0 = scale(u, 1.0 / speed);
    if direction_free(d0, seen, o) {
        return Avoided::unchanged(u);
    }
    let mut best: Option<([f64; 3], f64)> = None; // (direction, angle from d0)
    let mut consider = |d: [f64; 3]| {
        let n = norm(d);
        // Also refuses NaN (a comparison with NaN is false).
        if n.is_nan() || n <= 0.5 {
            return;
        }
        let d = scale(d, 1.0 / n);
        if !direction_free(d, seen, o) {
            return;
        }
        let ang = dot(d, d0).clamp(-1.0, 1.0).acos();
        let better = match best {
            None => true,
            Some((b, bang)) => {
                // Smaller angle wins; on a tie prefer turning right about z.
                ang < bang - EPS || (ang <= bang + EPS && cross(d0, d)[2] < cross(d0, b)[2])
            }
        };
        if better {
            best = Some((d, ang));
        }
    };
    for (i, mi) in seen.iter().enumerate() {
        let Some(ci) = cone(mi, o) else { continue };
        consider(nearest_on_cone(d0, ci.0, ci.1));
        for mj in &seen[i + 1..] {
            let Some(cj) = cone(mj, o) else { continue };
            if let Some(pts) = cone_crossings(ci, cj) {
                consider(pts[0]);
                consider(pts[1]);
            }
        }
    }
    match best {
        Some((d, ang)) if ang <= FRAC_PI_2 + EPS => Avoided {
            vel: scale(d, speed),
            flags: cmd_flags::AVOIDING,
            rotation: ang,
        },
        _ => Avoided {
            vel: [0.0; 3],
            flags: cmd_flags::BLOCKED,
            rotation: 0.0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(id: u32, rel: [f64; 3]) -> Measurement {
        Measurement { id, rel }
    }

    fn opts(mode: Mode) -> AvoidOptions {
        AvoidOptions {
            mode,
            ..AvoidOptions::paper()
        }
    }

    fn heading(v: [f64; 3]) -> f64 {
        v[1].atan2(v[0])
    }

    /// The ray from the origin along `v`'s horizontal part never comes closer than
    /// `radius` (minus a tolerance) to the neighbour at `q`.
    fn clears(v: [f64; 3], q: [f64; 3], radius: f64) -> bool {
        let s = v[0].hypot(v[1]);
        let along = (v[0] * q[0] + v[1] * q[1]) / s;
        if q[0].hypot(q[1]) <= radius {
            // Inside: only directions that do not approach it.
            return along <= 1e-9;
        }
        if along <= 0.0 {
            return true;
        }
        let miss = (q[0] - along * v[0] / s).hypot(q[1] - along * v[1] / s);
        miss >= radius - 1e-9
    }

    #[test]
    fn a_stopped_vehicle_climbs_over_only_when_nothing_is_above_it() {
        let climb = AvoidOptions {
            escape: Escape::Climb,
            ..opts(Mode::Cylinder)
        };
        let out = |seen: &[Measurement], o: &AvoidOptions, me: u32, stopped_s: f64| {
            let u = [0.3, 0.0, 0.0];
            let a = avoid(u, seen, o);
            assert!(a.flags & cmd_flags::BLOCKED != 0, "{a:?}");
            (
                climb_out(a.vel, a.flags, u, seen, o, me, stopped_s),
                (a.vel, a.flags),
            )
        };
        // Inside three neighbours' cylinders (ahead, left, right), level with them: only
        // going back (180 degrees) is clear, so avoidance stops it.
        let seen = [
            m(1, [0.4, 0.0, 0.02]),
            m(2, [0.0, 0.4, -0.03]),
            m(3, [0.0, -0.4, 0.0]),
        ];
        // Agent 5 is the upper one of all (level, higher id): it climbs at 0.3 m/s.
        let ((v, f), _) = out(&seen, &climb, 5, 0.0);
        assert_eq!(v, [0.0, 0.0, 0.3]);
        assert!(f & cmd_flags::AVOIDING != 0 && f & cmd_flags::BLOCKED != 0);
        // Agent 0 (lower id than all three) waits at first, as with no escape...
        let (climbed, stopped) = out(&seen, &climb, 0, 1.0);
        assert_eq!(climbed, stopped);
        // ...and climbs once it has been stopped for the patience time.
        assert_eq!(out(&seen, &climb, 0, CLIMB_PATIENCE_S).0 .0[2], 0.3);
        // One neighbour 0.2 m above: never climbs into it, however long it waited.
        let above = [
            m(1, [0.4, 0.0, 0.02]),
            m(2, [0.0, 0.4, 0.2]),
            m(3, [0.0, -0.4, 0.0]),
        ];
        let (climbed, stopped) = out(&above, &climb, 5, 10.0);
        assert_eq!(climbed, stopped);
        // All below it by more than the level band: climbs whatever the ids.
        let below = [
            m(7, [0.4, 0.0, -0.15]),
            m(8, [0.0, 0.4, -0.2]),
            m(9, [0.0, -0.4, -0.3]),
        ];
        assert_eq!(out(&below, &climb, 5, 0.0).0 .0[2], 0.3);
        // The paper's avoidance (no escape) never climbs.
        let (climbed, stopped) = out(&seen, &opts(Mode::Cylinder), 5, 10.0);
        assert_eq!(climbed, stopped);
        // A command avoidance only turned is left alone.
        let near = [m(1, [0.5, 0.3, 0.0])];
        let turned = avoid([0.3, 0.0, 0.0], &near, &climb);
        assert!(turned.flags & cmd_flags::BLOCKED == 0);
        assert_eq!(
            climb_out(turned.vel, turned.flags, [0.3, 0.0, 0.0], &near, &climb, 5, 10.0),
            (turned.vel, turned.flags)
        );
    }

    #[test]
    fn far_neighbours_and_clear_commands_are_untouched() {
        let u = [0.3, 0.1, 0.05];
        let o = opts(Mode::Cylinder);
        // Outside the activation distance, straight ahead.
        assert_eq!(avoid(u, &[m(1, [0.6, 0.2, 0.0])], &o), Avoided::unchanged(u));
        // Close, but behind.
        assert_eq!(avoid(u, &[m(1, [-0.5, 0.0, 0.0])], &o), Avoided::unchanged(u));
        // Close and ahead, but far above the cylinder.
        assert_eq!(avoid(u, &[m(1, [0.5, 0.1, 0.8])], &o), Avoided::unchanged(u));
        // Disabled.
        let off = AvoidOptions { enabled: false, ..o };
        assert_eq!(avoid(u, &[m(1, [0.5, 0.17, 0.0])], &off), Avoided::unchanged(u));
    }

    #[test]
    fn head_on_turns_right_to_the_exact_tangent() {
        let o = opts(Mode::Cylinder);
        let q = [0.5, 0.0, 0.0];
        let u = [0.4, 0.0, 0.1];
        let a = avoid(u, &[m(1, q)], &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        let want = -(0.45f64 / 0.5).asin();
        assert!((a.rotation - want).abs() < 1e-12, "{}", a.rotation);
        assert!((heading(a.vel) - want).abs() < 1e-12);
        // Horizontal speed and vertical component kept.
        assert!((a.vel[0].hypot(a.vel[1]) - 0.4).abs() < 1e-12);
        assert_eq!(a.vel[2], 0.1);
        // Exactly tangent: the ray grazes the cylinder.
        assert!(clears(a.vel, q, 0.45));
        // The other vehicle sees us at -q with command -u: it turns right too, so the
        // two pass each other on opposite sides.
        let b = avoid([-0.4, 0.0, 0.1], &[m(0, [-0.5, 0.0, 0.0])], &o);
        assert!((b.rotation - want).abs() < 1e-12);
        assert!(a.vel[1] < 0.0 && b.vel[1] > 0.0);
    }

    #[test]
    fn rotates_towards_the_nearer_side() {
        let o = opts(Mode::Cylinder);
        // Neighbour slightly to the left of the command: turn right, by less than the
        // full half-angle.
        let q = [0.5 * 0.3f64.cos(), 0.5 * 0.3f64.sin(), 0.0];
        let u = [0.5, 0.0, 0.0];
        let a = avoid(u, &[m(1, q)], &o);
        let half = (0.45f64 / 0.5).asin();
        assert!((a.rotation - (0.3 - half)).abs() < 1e-12);
        assert!(clears(a.vel, q, 0.45));
    }

    #[test]
    fn several_neighbours_clear_all_of_them() {
        let o = opts(Mode::Cylinder);
        // Two neighbours whose intervals overlap: the first end point found free of both.
        let q1 = [0.5, 0.0, 0.0];
        let q2 = [0.5 * (-0.6f64).cos(), 0.5 * (-0.6f64).sin(), 0.0];
        let seen = [m(1, q1), m(2, q2)];
        let a = avoid([0.3, 0.0, 0.0], &seen, &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        assert!(clears(a.vel, q1, 0.45) && clears(a.vel, q2, 0.45));
        // The right side is blocked further out by q2, so turning left is nearer.
        let half = (0.45f64 / 0.5).asin();
        assert!((a.rotation - half).abs() < 1e-12, "{}", a.rotation);
        // The grid version agrees to within one grid step and also clears both.
        let g = avoid([0.3, 0.0, 0.0], &seen, &opts(Mode::Grid { headings: 50 }));
        assert_eq!(g.flags, cmd_flags::AVOIDING);
        assert!(g.rotation >= a.rotation - 1e-12 && g.rotation < a.rotation + 2.0 * PI / 50.0 + 1e-12);
        assert!(clears(g.vel, q1, 0.45) && clears(g.vel, q2, 0.45));
    }

    #[test]
    fn blocked_on_all_sides_stops_horizontally() {
        let o = opts(Mode::Cylinder);
        let ring: Vec<Measurement> = (0..6)
            .map(|k| {
                let a = k as f64 * PI / 3.0;
                m(k, [0.5 * a.cos(), 0.5 * a.sin(), 0.0])
            })
            .collect();
        for mode in [Mode::Cylinder, Mode::Grid { headings: 50 }] {
            let a = avoid([0.2, 0.3, -0.1], &ring, &opts(mode));
            assert_eq!(a.flags, cmd_flags::BLOCKED, "{mode:?}");
            assert_eq!(a.vel, [0.0, 0.0, -0.1]);
        }
        // Two neighbours in front and beside: the only free headings are behind,
        // more than 90 degrees away.
        let seen = [
            m(1, [0.5, 0.0, 0.0]),
            m(2, [0.0, 0.5, 0.0]),
            m(3, [0.0, -0.5, 0.0]),
        ];
        assert_eq!(avoid([0.4, 0.0, 0.0], &seen, &o).flags, cmd_flags::BLOCKED);
        // A direction frees up once a neighbour has moved away.
        let a = avoid([0.4, 0.0, 0.0], &seen[..2], &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
    }

    #[test]
    fn inside_a_cylinder_only_moves_away_or_along() {
        let o = opts(Mode::Cylinder);
        let q = [0.3, 0.0, 0.1];
        // Pointing away: free.
        assert_eq!(avoid([-0.2, 0.1, 0.0], &[m(1, q)], &o).flags, 0);
        // Pointing partly towards it: turned to the tangent (exactly 90 degrees from the
        // neighbour), never closer.
        let a = avoid([0.2, -0.2, 0.0], &[m(1, q)], &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        assert!((heading(a.vel) + FRAC_PI_2).abs() < 1e-12);
        // Straight at it: exactly 90 degrees is still allowed (the tangent moves away to
        // second order), more is not.
        let a = avoid([0.2, 0.0, 0.0], &[m(1, q)], &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        assert!((a.rotation + FRAC_PI_2).abs() < 1e-12);
        // The grid version requires strictly less than 90 degrees: it stops.
        let g = avoid([0.2, 0.0, 0.0], &[m(1, q)], &opts(Mode::Grid { headings: 50 }));
        assert_eq!(g.flags, cmd_flags::BLOCKED);
    }

    #[test]
    fn vertical_entry_into_a_cylinder_is_stopped() {
        let o = opts(Mode::Cylinder);
        // Neighbour 0.55 m below, horizontally overlapping: descending is cut, climbing
        // is not, and horizontal motion is untouched.
        let below = [m(1, [0.1, 0.0, -0.55])];
        let a = avoid([0.0, 0.2, -0.3], &below, &o);
        assert_eq!(a.vel, [0.0, 0.2, 0.0]);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        assert_eq!(avoid([0.0, 0.2, 0.3], &below, &o).flags, 0);
    }

    #[test]
    fn yaw_invariant() {
        // Rotating the scene and the command about z rotates the result.
        let seen = [m(1, [0.5, 0.05, 0.0]), m(2, [0.2, -0.45, 0.2])];
        let u = [0.4, -0.1, 0.05];
        let psi = 2.3f64;
        let rot = |v: [f64; 3]| {
            [
                psi.cos() * v[0] - psi.sin() * v[1],
                psi.sin() * v[0] + psi.cos() * v[1],
                v[2],
            ]
        };
        let seen_r = [m(1, rot(seen[0].rel)), m(2, rot(seen[1].rel))];
        for mode in [Mode::Cylinder, Mode::Sphere] {
            let a = avoid(u, &seen, &opts(mode));
            let b = avoid(rot(u), &seen_r, &opts(mode));
            assert_eq!(a.flags, b.flags, "{mode:?}");
            let want = rot(a.vel);
            for (got, want) in b.vel.iter().zip(want) {
                assert!((got - want).abs() < 1e-9, "{mode:?}");
            }
        }
    }

    #[test]
    fn sphere_mode_rotates_in_3d_keeping_speed() {
        let o = opts(Mode::Sphere);
        let q = [0.5, 0.0, 0.0];
        let u = [0.4, 0.0, 0.0];
        let a = avoid(u, &[m(1, q)], &o);
        assert_eq!(a.flags, cmd_flags::AVOIDING);
        assert!((norm(a.vel) - 0.4).abs() < 1e-12);
        let half = (0.45f64 / 0.5).asin();
        assert!((a.rotation - half).abs() < 1e-9);
        // Head-on in 3D: the tie is broken to the right, in the horizontal plane.
        assert!(a.vel[1] < 0.0 && a.vel[2].abs() < 1e-12);
        // Inside a neighbour's sphere, heading straight at it: turned by exactly 90 degrees.
        let q2 = [0.4, 0.0, 0.2];
        let b = avoid([0.3, 0.0, 0.15], &[m(1, q2)], &o);
        assert_eq!(b.flags, cmd_flags::AVOIDING);
        let angle = (dot(b.vel, q2) / (norm(b.vel) * norm(q2))).acos();
        assert!(angle >= (0.45 / norm(q2)).min(1.0).asin() - 1e-9);
        // Two neighbours: the answer clears both cones and is no farther than the
        // single-cone answer of either.
        let seen = [m(1, [0.5, 0.0, 0.0]), m(2, [0.45, -0.15, 0.1])];
        let c = avoid(u, &seen, &o);
        assert_eq!(c.flags, cmd_flags::AVOIDING);
        for s in &seen {
            let ang = (dot(c.vel, s.rel) / (norm(c.vel) * norm(s.rel))).acos();
            assert!(ang >= (0.45 / norm(s.rel)).asin() - 1e-9);
        }
        // Surrounded in 3D: stop entirely.
        let mut cage = Vec::new();
        for (k, d) in [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ]
        .iter()
        .enumerate()
        {
            cage.push(m(k as u32, scale(*d, 0.46)));
        }
        let d = avoid([0.1, 0.2, 0.3], &cage, &o);
        assert_eq!((d.flags, d.vel), (cmd_flags::BLOCKED, [0.0; 3]));
    }

    #[test]
    fn exact_is_never_worse_than_the_grid() {
        // On many random scenes, whenever the grid finds a heading, the exact version finds
        // one that turns no more, and both clear every active neighbour.
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let (ex, gr) = (opts(Mode::Cylinder), opts(Mode::Grid { headings: 50 }));
        let mut compared = 0;
        for _ in 0..2000 {
            let k = 1 + ((rnd() + 1.0) * 2.0) as usize;
            let seen: Vec<Measurement> = (0..k)
                .map(|j| m(j as u32, [rnd() * 0.6, rnd() * 0.6, rnd() * 0.3]))
                .collect();
            let u = [rnd(), rnd(), rnd() * 0.2];
            let e = avoid(u, &seen, &ex);
            let g = avoid(u, &seen, &gr);
            if e.flags & cmd_flags::AVOIDING != 0 && e.vel[0].hypot(e.vel[1]) > 0.0 {
                for s in seen.iter().filter(|s| blocked_interval(s, &ex).is_some()) {
                    assert!(clears(e.vel, s.rel, 0.45), "{seen:?} {u:?} -> {e:?}");
                }
            }
            if g.flags & cmd_flags::AVOIDING != 0 && g.flags & cmd_flags::BLOCKED == 0 {
                assert!(e.rotation.abs() <= g.rotation.abs() + 1e-9, "{seen:?} {u:?}");
                compared += 1;
            }
        }
        assert!(compared > 100, "{compared}");
    }
}
