//! The operator's side of a maneuver (`[[maneuvers]]`, docs/MANEUVERS.md): where the
//! commanded formation is at each instant, and what each agent is told of it.
//!
//! Agents do not know their yaw, so no world-frame velocity can be handed to them. What
//! *can* be handed to every agent without breaking the no-communication rule is what the
//! operator broadcasts to all alike, and a measurement:
//! - **to every agent**, the same [`Directive`] fields: which of the pre-designed
//!   formations to hold (its gains row for it was distributed before the flight) and a
//!   scale factor on the desired distances;
//! - **to the leaders only** (`[steering] leaders`), the position of their own point of the
//!   commanded formation, measured in their own frame the way a neighbour is measured: a
//!   virtual neighbour. Two leaders at different horizontal positions pin the translation
//!   and the rotation about z; every other agent follows through the formation law alone.
//!
//! The reference is a closed-form function of the time since each maneuver started, so the
//! sensing service and the world (which judges the result) compute the same commanded
//! formation whatever their update rates. It starts where the formation is: the first
//! maneuver places the reference at the best fit of the current positions.

use skein_config::geometry::{centroid, dist, formation_error, Placement};
use skein_config::scenario::{Feedforward, Maneuver, ManeuverKind, Path3, Steering as SteeringCfg, Trigger};
use skein_config::Scenario;
use skein_protocol::{Directive, LiveManeuver};

/// A placement of the commanded formation: its centroid and its rotation about z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefPose {
    pub centroid: [f64; 3],
    pub yaw: f64,
}

#[derive(Debug, Clone)]
enum Motion {
    /// The centroid along `path` (starting at the start centroid) at `speed`.
    Translate { path: Vec<[f64; 3]>, speed: f64 },
    /// `angle` (rad, signed) at `rate` (rad/s).
    Rotate { angle: f64, rate: f64 },
    /// From the start scale to `target` at `rate` (scale units per second).
    Scale { target: f64, rate: f64 },
    /// Instantaneous.
    Reshape,
}

#[derive(Debug, Clone)]
struct Active {
    index: usize,
    t0: f64,
    start: RefPose,
    start_scale: f64,
    motion: Motion,
}

/// What happened to one maneuver, for the summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ManeuverLog {
    pub kind: &'static str,
    pub started_s: Option<f64>,
    /// When the commanded formation stopped moving.
    pub reference_done_s: Option<f64>,
    /// First time after that when the formation error was below the threshold.
    pub settled_s: Option<f64>,
    /// Formation error at each update while the reference moved.
    pub moving_error: Vec<f64>,
    /// Distance from the vehicles' centroid to the commanded path (translations) at each
    /// update while the reference moved.
    pub path_distance: Vec<f64>,
    /// Distance from the vehicles' centroid to the commanded centroid at that instant.
    pub lag: Vec<f64>,
}

/// One sample of the reference against the vehicles, for `maneuvers.csv` and plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub maneuver: Option<usize>,
    pub reference: Option<RefPose>,
    pub scale: f64,
    pub formation: usize,
    pub centroid: [f64; 3],
    pub error: f64,
}

#[derive(Debug, Clone)]
pub struct Steering {
    plan: Vec<Maneuver>,
    /// Desired points of each formation (0 = the scenario's).
    shapes: Vec<Vec<[f64; 3]>>,
    shape_centroids: Vec<[f64; 3]>,
    leaders: Vec<u32>,
    feedforward: Feedforward,
    threshold: f64,
    next: usize,
    active: Option<Active>,
    pose: Option<RefPose>,
    formation: usize,
    scale: f64,
    /// The points the formation error is judged against now (formation x scale).
    target: Vec<[f64; 3]>,
    /// When the last maneuver's reference finished.
    done_at: Option<f64>,
    /// Start of the current stretch with the error below the threshold.
    below_since: Option<f64>,
    last_error: f64,
    /// The commanded centroid's velocity during a translation (world frame).
    translate_vel: [f64; 3],
    log: Vec<ManeuverLog>,
}

impl Steering {
    /// The scenario's plan (empty plan: a steering that never says anything).
    pub fn new(sc: &Scenario) -> Steering {
        let shapes: Vec<Vec<[f64; 3]>> = sc.all_formations().map(|f| f.points.clone()).collect();
        Steering::from_parts(sc.maneuvers.clone(), shapes, &sc.steering, sc.converged_threshold)
    }

    pub fn from_parts(
        plan: Vec<Maneuver>,
        shapes: Vec<Vec<[f64; 3]>>,
        cfg: &SteeringCfg,
        threshold: f64,
    ) -> Steering {
        let shape_centroids = shapes.iter().map(|s| centroid(s)).collect();
        // Assembling wide is a scale maneuver the plan starts with: the swarm holds the
        // formation at `scale` until it has converged there, then the broadcast scale
        // closes in to 1 (rate: scale units per second; a maneuver's rate is relative to
        // its starting size). The scripted maneuvers follow at the formation's own size.
        let mut plan = plan;
        let scale = match cfg.assemble {
            Some(a) => {
                plan.insert(
                    0,
                    Maneuver {
                        trigger: Trigger::Converged { delay_s: 0.0 },
                        kind: ManeuverKind::Scale {
                            factor: 1.0 / a.scale,
                            rate: a.rate / a.scale,
                        },
                    },
                );
                a.scale
            }
            None => 1.0,
        };
        let log = plan
            .iter()
            .map(|m| ManeuverLog {
                kind: m.kind.name(),
                ..Default::default()
            })
            .collect();
        let target = shapes
            .first()
            .map(|f| {
                f.iter()
                    .map(|p| [p[0] * scale, p[1] * scale, p[2] * scale])
                    .collect()
            })
            .unwrap_or_default();
        Steering {
            plan,
            shapes,
            shape_centroids,
            leaders: cfg.leaders.clone(),
            feedforward: cfg.feedforward,
            threshold,
            next: 0,
            active: None,
            pose: None,
            formation: 0,
            scale,
            target,
            done_at: None,
            below_since: None,
            last_error: f64::INFINITY,
            translate_vel: [0.0; 3],
            log,
        }
    }

    pub fn has_plan(&self) -> bool {
        !self.plan.is_empty()
    }

    /// Maneuvers started so far (scripted and live).
    pub fn started(&self) -> usize {
        self.next
    }

    /// Maneuvers whose commanded motion has ended.
    pub fn done(&self) -> usize {
        self.log.iter().filter(|l| l.reference_done_s.is_some()).count()
    }

    /// A maneuver commanded live (`skein move`, ...): it joins the plan and starts at time
    /// `t_s`, or when the maneuvers before it are done. A reshape must name a formation
    /// whose gains the agents have (the scenario's own, or one of its reshape targets).
    pub fn push_live(&mut self, m: &LiveManeuver, t_s: f64) -> Result<(), String> {
        let kind = match *m {
            LiveManeuver::Translate { by, speed } => ManeuverKind::Translate {
                path: Path3::By(by),
                speed,
            },
            LiveManeuver::Rotate {
                angle_deg,
                rate_deg_s,
            } => ManeuverKind::Rotate {
                angle_deg,
                rate_deg_s,
            },
            LiveManeuver::Scale { factor, rate } => ManeuverKind::Scale { factor, rate },
            LiveManeuver::Reshape { formation } => {
                let f = formation as usize;
                if f >= self.shapes.len() {
                    return Err(format!(
                        "reshape to formation {f}: this mission has formations 0..{} (the scenario's and its reshape targets)",
                        self.shapes.len() - 1
                    ));
                }
                ManeuverKind::Reshape { formation: f }
            }
        };
        self.log.push(ManeuverLog {
            kind: kind.name(),
            ..Default::default()
        });
        self.plan.push(Maneuver {
            trigger: Trigger::At(t_s),
            kind,
        });
        Ok(())
    }

    /// Every maneuver has run to the end of its reference.
    pub fn finished(&self) -> bool {
        self.next >= self.plan.len() && self.active.is_none()
    }

    /// The commanded formation is moving (a translation, rotation or scaling in progress).
    pub fn moving(&self) -> bool {
        self.active.is_some()
    }

    pub fn formation(&self) -> usize {
        self.formation
    }

    pub fn scale(&self) -> f64 {
        self.scale
    }

    pub fn pose(&self) -> Option<RefPose> {
        self.pose
    }

    /// The points the formation error is judged against now: the current formation's,
    /// times the current scale.
    pub fn target(&self) -> &[[f64; 3]] {
        &self.target
    }

    pub fn log(&self) -> &[ManeuverLog] {
        &self.log
    }

    /// The commanded point of agent `i` in the world frame (once a maneuver has placed the
    /// reference).
    pub fn goal_of(&self, i: usize) -> Option<[f64; 3]> {
        let pose = self.pose?;
        let d = self.shapes[self.formation].get(i)?;
        let c = self.shape_centroids[self.formation];
        let (s, co) = pose.yaw.sin_cos();
        let (x, y, z) = (
            (d[0] - c[0]) * self.scale,
            (d[1] - c[1]) * self.scale,
            (d[2] - c[2]) * self.scale,
        );
        Some([
            pose.centroid[0] + co * x - s * y,
            pose.centroid[1] + s * x + co * y,
            pose.centroid[2] + z,
        ])
    }

    /// The commanded formation, placed (empty before the first maneuver).
    pub fn placed(&self) -> Vec<[f64; 3]> {
        (0..self.shapes[self.formation].len())
            .filter_map(|i| self.goal_of(i))
            .collect()
    }

    /// The velocity of agent `i`'s commanded point now (world frame; zero at rest).
    pub fn goal_velocity(&self, i: usize) -> [f64; 3] {
        let (Some(a), Some(pose), Some(g)) = (&self.active, self.pose, self.goal_of(i)) else {
            return [0.0; 3];
        };
        let r = [
            g[0] - pose.centroid[0],
            g[1] - pose.centroid[1],
            g[2] - pose.centroid[2],
        ];
        match &a.motion {
            Motion::Translate { .. } => self.translate_vel,
            Motion::Rotate { angle, rate } => {
                let w = rate * angle.signum();
                [-w * r[1], w * r[0], 0.0]
            }
            Motion::Scale { target, rate } => {
                let ds = rate * (target - a.start_scale).signum();
                let k = if self.scale > 0.0 { ds / self.scale } else { 0.0 };
                [r[0] * k, r[1] * k, r[2] * k]
            }
            Motion::Reshape => [0.0; 3],
        }
    }

    /// What agent `i` is told with its measurement: the broadcast fields, and its goal
    /// point relative to itself in its own frame if it leads. `to_agent` turns a world
    /// vector into the agent's frame (the transpose of its frame rotation).
    pub fn directive(&self, i: usize, pos: [f64; 3], to_agent: impl Fn([f64; 3]) -> [f64; 3]) -> Directive {
        let leads = self.leaders.contains(&(i as u32));
        let goal = if leads {
            self.goal_of(i)
                .map(|g| to_agent([g[0] - pos[0], g[1] - pos[1], g[2] - pos[2]]))
        } else {
            None
        };
        let velocity = match (self.feedforward, leads) {
            (Feedforward::None, _) => [0.0; 3],
            (_, true) => to_agent(self.goal_velocity(i)),
            (Feedforward::Leaders, false) => [0.0; 3],
            (Feedforward::All, false) => match self.active.as_ref().map(|a| &a.motion) {
                Some(Motion::Translate { .. }) => to_agent(self.translate_vel),
                _ => [0.0; 3],
            },
        };
        Directive {
            formation: self.formation as u32,
            scale: self.scale,
            goal,
            velocity,
        }
    }

    /// Advance to time `t_s` (mission time) given the vehicles' positions (world frame, by
    /// agent id). Returns a sample for the record.
    pub fn update(&mut self, t_s: f64, positions: &[[f64; 3]]) -> Sample {
        let error = formation_error(positions, &self.target);
        self.last_error = error;
        if error < self.threshold {
            self.below_since.get_or_insert(t_s);
        } else {
            self.below_since = None;
        }
        let c = centroid(positions);
        if let Some(a) = self.active.clone() {
            let done = self.advance(&a, t_s);
            let log = &mut self.log[a.index];
            log.moving_error.push(error);
            if let Some(p) = self.pose {
                log.lag.push(dist(&c, &p.centroid));
            }
            if let Motion::Translate { path, .. } = &a.motion {
                log.path_distance
                    .push(distance_to_path(&c, a.start.centroid, path));
            }
            if done {
                self.finish(a.index, t_s);
            }
        }
        // Settling of finished maneuvers.
        if let Some(b) = self.below_since {
            for log in &mut self.log {
                if let (Some(done), None) = (log.reference_done_s, log.settled_s) {
                    if t_s >= done && b <= t_s {
                        log.settled_s = Some(t_s);
                    }
                }
            }
        }
        if self.active.is_none() && self.next < self.plan.len() && self.triggered(t_s) {
            self.start(self.next, t_s, positions);
            self.next += 1;
        }
        Sample {
            t_s,
            maneuver: self.active.as_ref().map(|a| a.index),
            reference: self.pose,
            scale: self.scale,
            formation: self.formation,
            centroid: c,
            error,
        }
    }

    fn triggered(&self, t_s: f64) -> bool {
        match self.plan[self.next].trigger {
            Trigger::At(at) => t_s >= at - 1e-9,
            Trigger::Converged { delay_s } => match self.below_since {
                Some(b) => {
                    let from = self.done_at.map_or(b, |d| b.max(d));
                    t_s >= from + delay_s - 1e-9
                }
                None => false,
            },
        }
    }

    fn start(&mut self, index: usize, t_s: f64, positions: &[[f64; 3]]) {
        let kind = self.plan[index].kind.clone();
        let pose = match self.pose {
            Some(p) => p,
            None => fit(positions, &self.target),
        };
        self.log[index].started_s = Some(t_s);
        let motion = match kind {
            ManeuverKind::Translate { path, speed } => {
                let pts = match path {
                    Path3::Waypoints(w) => w,
                    Path3::By(d) => vec![[
                        pose.centroid[0] + d[0],
                        pose.centroid[1] + d[1],
                        pose.centroid[2] + d[2],
                    ]],
                };
                Motion::Translate { path: pts, speed }
            }
            ManeuverKind::Rotate {
                angle_deg,
                rate_deg_s,
            } => Motion::Rotate {
                angle: angle_deg.to_radians(),
                rate: rate_deg_s.to_radians(),
            },
            ManeuverKind::Scale { factor, rate } => Motion::Scale {
                target: self.scale * factor,
                rate: rate * self.scale,
            },
            ManeuverKind::Reshape { formation } => {
                self.formation = formation.min(self.shapes.len() - 1);
                self.refresh_target();
                // Keep the commanded centroid (so a path stays continuous); turn the new
                // shape to where the vehicles are, so nobody flies further than needed.
                let turned = fit(positions, &self.target);
                self.pose = Some(RefPose {
                    centroid: pose.centroid,
                    yaw: turned.yaw,
                });
                // The error is now judged against the new shape.
                self.below_since = None;
                Motion::Reshape
            }
        };
        if self.pose.is_none() {
            self.pose = Some(pose);
        }
        let a = Active {
            index,
            t0: t_s,
            start: self.pose.unwrap_or(pose),
            start_scale: self.scale,
            motion,
        };
        if matches!(a.motion, Motion::Reshape) {
            self.finish(index, t_s);
        } else {
            // The reference at its start (sets the translation's velocity at once).
            self.advance(&a, t_s);
            self.active = Some(a);
        }
    }

    /// Move the reference to its state at `t_s`; true once it has reached its end.
    fn advance(&mut self, a: &Active, t_s: f64) -> bool {
        let dt = (t_s - a.t0).max(0.0);
        let mut pose = a.start;
        let done = match &a.motion {
            Motion::Translate { path, speed } => {
                let (p, done, dir) = along(a.start.centroid, path, speed * dt);
                pose.centroid = p;
                self.translate_vel = if done { [0.0; 3] } else { dir.map(|d| d * speed) };
                done
            }
            Motion::Rotate { angle, rate } => {
                let turned = (rate * dt).min(angle.abs());
                pose.yaw = a.start.yaw + turned * angle.signum();
                turned >= angle.abs() - 1e-12
            }
            Motion::Scale { target, rate } => {
                let span = target - a.start_scale;
                let moved = (rate * dt).min(span.abs());
                self.scale = a.start_scale + moved * span.signum();
                self.refresh_target();
                moved >= span.abs() - 1e-12
            }
            Motion::Reshape => true,
        };
        self.pose = Some(pose);
        done
    }

    fn finish(&mut self, index: usize, t_s: f64) {
        self.log[index].reference_done_s = Some(t_s);
        self.done_at = Some(t_s);
        self.active = None;
    }

    fn refresh_target(&mut self) {
        let s = self.scale;
        self.target = self.shapes[self.formation]
            .iter()
            .map(|p| [p[0] * s, p[1] * s, p[2] * s])
            .collect();
    }
}

/// World vectors into a measuring frame (`frame` is frame-to-world), for
/// [`Steering::directive`].
pub fn into_frame(frame: &nalgebra::Rotation3<f64>) -> impl Fn([f64; 3]) -> [f64; 3] + '_ {
    move |v| {
        let r = frame.inverse_transform_vector(&nalgebra::Vector3::new(v[0], v[1], v[2]));
        [r.x, r.y, r.z]
    }
}

/// The best placement of `target` over `positions`, as a reference pose.
fn fit(positions: &[[f64; 3]], target: &[[f64; 3]]) -> RefPose {
    match Placement::fit(positions, target) {
        Some(p) => RefPose {
            centroid: p.centroid,
            yaw: p.yaw,
        },
        None => RefPose {
            centroid: centroid(positions),
            yaw: 0.0,
        },
    }
}

/// The point `s` metres along the polyline `start -> path[0] -> path[1] ...`, whether
/// that is its end, and the unit direction of the segment it is on.
fn along(start: [f64; 3], path: &[[f64; 3]], s: f64) -> ([f64; 3], bool, [f64; 3]) {
    let mut from = start;
    let mut left = s;
    let mut dir = [0.0; 3];
    for (k, to) in path.iter().enumerate() {
        let len = dist(&from, to);
        if len > 0.0 {
            dir = [
                (to[0] - from[0]) / len,
                (to[1] - from[1]) / len,
                (to[2] - from[2]) / len,
            ];
            if left < len {
                return (
                    [
                        from[0] + dir[0] * left,
                        from[1] + dir[1] * left,
                        from[2] + dir[2] * left,
                    ],
                    false,
                    dir,
                );
            }
        }
        left -= len;
        from = *to;
        if k + 1 == path.len() {
            break;
        }
    }
    (from, true, dir)
}

/// Distance from `p` to the polyline `start -> path[0] -> ...`.
pub fn distance_to_path(p: &[f64; 3], start: [f64; 3], path: &[[f64; 3]]) -> f64 {
    let mut best = dist(p, &start);
    let mut from = start;
    for to in path {
        let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
        let len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let t = if len2 > 0.0 {
            (((p[0] - from[0]) * d[0] + (p[1] - from[1]) * d[1] + (p[2] - from[2]) * d[2]) / len2)
                .clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = [from[0] + d[0] * t, from[1] + d[1] * t, from[2] + d[2] * t];
        best = best.min(dist(p, &q));
        from = *to;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: [[f64; 3]; 4] = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]];

    fn cfg() -> SteeringCfg {
        SteeringCfg {
            leaders: vec![0, 2],
            gain: 0.6,
            feedforward: Feedforward::All,
            assemble: None,
        }
    }

    fn steer(plan: Vec<Maneuver>, shapes: Vec<Vec<[f64; 3]>>) -> Steering {
        Steering::from_parts(plan, shapes, &cfg(), 0.01)
    }

    fn at(t: f64, kind: ManeuverKind) -> Maneuver {
        Maneuver {
            trigger: Trigger::At(t),
            kind,
        }
    }

    #[test]
    fn no_plan_tells_nothing_but_the_defaults() {
        let mut s = steer(vec![], vec![SQUARE.to_vec()]);
        s.update(1.0, &SQUARE);
        let d = s.directive(0, SQUARE[0], |v| v);
        assert_eq!(d, Directive::default());
        assert!(s.finished() && !s.moving());
    }

    #[test]
    fn a_translation_moves_the_leaders_goals_at_speed_and_stops_at_the_end() {
        let plan = vec![at(
            2.0,
            ManeuverKind::Translate {
                path: Path3::By([2.0, 0.0, 0.0]),
                speed: 0.5,
            },
        )];
        let mut s = steer(plan, vec![SQUARE.to_vec()]);
        s.update(1.0, &SQUARE);
        assert!(s.pose().is_none(), "no reference before the first maneuver");
        assert_eq!(s.directive(0, SQUARE[0], |v| v).goal, None);
        s.update(2.0, &SQUARE);
        assert!(s.moving());
        // Placed where the vehicles are: each leader's goal is its own position.
        let g = s.directive(2, SQUARE[2], |v| v).goal.unwrap();
        assert!(g.iter().all(|x| x.abs() < 1e-12), "{g:?}");
        assert_eq!(s.directive(1, SQUARE[1], |v| v).goal, None, "not a leader");
        s.update(3.0, &SQUARE);
        let d = s.directive(0, SQUARE[0], |v| v);
        let g = d.goal.unwrap();
        assert!((g[0] - 0.5).abs() < 1e-12 && g[1].abs() < 1e-12, "{g:?}");
        assert_eq!(d.velocity, [0.5, 0.0, 0.0], "feedforward: the path's velocity");
        // A follower: no goal, but the translation's velocity (feedforward = "all").
        let f = s.directive(1, SQUARE[1], |v| v);
        assert_eq!((f.goal, f.velocity), (None, [0.5, 0.0, 0.0]));
        // In the agent's own frame (turned 90 degrees): the same vector, turned back.
        let g = s.directive(0, SQUARE[0], |v| [v[1], -v[0], v[2]]).goal.unwrap();
        assert!((g[1] + 0.5).abs() < 1e-12, "{g:?}");
        s.update(6.0, &SQUARE);
        assert!(!s.moving() && s.finished());
        let c = s.pose().unwrap().centroid;
        assert!((c[0] - 2.5).abs() < 1e-12, "{c:?}");
        let log = &s.log()[0];
        assert_eq!((log.started_s, log.reference_done_s), (Some(2.0), Some(6.0)));
        // The vehicles never moved: 0.5 m off the path's start... they sat at its start.
        assert!(log.path_distance.iter().all(|d| *d < 1e-12));
        assert!(log.lag.last().unwrap() > &1.9);
    }

    #[test]
    fn a_rotation_turns_the_goal_about_the_centroid() {
        let plan = vec![at(
            0.0,
            ManeuverKind::Rotate {
                angle_deg: 90.0,
                rate_deg_s: 45.0,
            },
        )];
        let mut s = steer(plan, vec![SQUARE.to_vec()]);
        s.update(0.0, &SQUARE);
        s.update(2.0, &SQUARE);
        assert!(!s.moving(), "90 degrees at 45 deg/s takes 2 s");
        // Corner 0 at (0,0) turned 90 degrees about (0.5,0.5) lands on (1,0).
        let g = s.goal_of(0).unwrap();
        assert!(
            (g[0] - 1.0).abs() < 1e-12 && g[1].abs() < 1e-12 && (g[2] - 1.0).abs() < 1e-12,
            "{g:?}"
        );
    }

    #[test]
    fn scaling_changes_the_broadcast_factor_and_the_judged_shape() {
        let plan = vec![at(
            0.0,
            ManeuverKind::Scale {
                factor: 2.0,
                rate: 0.5,
            },
        )];
        let mut s = steer(plan, vec![SQUARE.to_vec()]);
        s.update(0.0, &SQUARE);
        s.update(1.0, &SQUARE);
        assert!((s.scale() - 1.5).abs() < 1e-12);
        s.update(5.0, &SQUARE);
        assert_eq!(s.scale(), 2.0);
        assert_eq!(s.directive(1, SQUARE[1], |v| v).scale, 2.0);
        assert_eq!(s.target()[2], [2.0, 2.0, 2.0]);
        // The unchanged square is now 50% off the commanded size.
        let e = s.update(6.0, &SQUARE).error;
        assert!(e > 0.3, "{e}");
    }

    #[test]
    fn converged_triggers_wait_for_the_formation_and_a_reshape_switches_at_once() {
        let line: Vec<[f64; 3]> = (0..4).map(|i| [i as f64, 0.0, 1.0]).collect();
        let plan = vec![
            Maneuver {
                trigger: Trigger::Converged { delay_s: 1.0 },
                kind: ManeuverKind::Reshape { formation: 1 },
            },
            Maneuver {
                trigger: Trigger::Converged { delay_s: 0.0 },
                kind: ManeuverKind::Reshape { formation: 0 },
            },
        ];
        let mut s = steer(plan, vec![SQUARE.to_vec(), line.clone()]);
        let far: Vec<[f64; 3]> = SQUARE.iter().map(|p| [p[0] * 3.0, p[1], p[2]]).collect();
        s.update(0.0, &far);
        s.update(5.0, &far);
        assert_eq!(s.formation(), 0, "not converged: no reshape");
        s.update(6.0, &SQUARE);
        s.update(6.5, &SQUARE);
        assert_eq!(s.formation(), 0, "converged 0.5 s ago, the delay is 1 s");
        s.update(7.0, &SQUARE);
        assert_eq!(s.formation(), 1);
        assert_eq!(s.directive(3, SQUARE[3], |v| v).formation, 1);
        // Still the square: not converged to the line, so the second waits.
        s.update(8.0, &SQUARE);
        assert_eq!(s.formation(), 1);
        s.update(9.0, &line);
        assert_eq!(s.formation(), 0);
        let log = s.log();
        assert_eq!(log[0].started_s, Some(7.0));
        assert_eq!(log[0].settled_s, Some(9.0), "the line was reached at 9 s");
    }

    #[test]
    fn assembling_wide_holds_the_larger_formation_until_converged_then_closes_in() {
        let mut c = cfg();
        c.assemble = Some(skein_config::scenario::Assemble {
            scale: 1.5,
            rate: 0.25,
        });
        let mut s = Steering::from_parts(vec![], vec![SQUARE.to_vec()], &c, 0.01);
        assert!(s.has_plan(), "assembling is a maneuver: directives go out");
        let wide: Vec<[f64; 3]> = SQUARE
            .iter()
            .map(|p| [p[0] * 1.5, p[1] * 1.5, p[2] * 1.5])
            .collect();
        // Before convergence: every agent is told 1.5, and the wide square is judged.
        s.update(0.0, &SQUARE);
        assert_eq!(s.directive(1, SQUARE[1], |v| v).scale, 1.5);
        assert!(s.last_error > 0.1, "the own-size square is off the wide one");
        s.update(1.0, &SQUARE);
        assert!(
            !s.moving() && s.scale() == 1.5,
            "not converged at 1.5: no closing in"
        );
        // Converged wide: closing in starts and runs at 0.25 scale units per second.
        s.update(2.0, &wide);
        assert!(s.moving());
        s.update(3.0, &wide);
        assert!((s.scale() - 1.25).abs() < 1e-12, "{}", s.scale());
        assert!(!s.finished());
        s.update(4.0, &wide);
        s.update(5.0, &SQUARE);
        assert!((s.scale() - 1.0).abs() < 1e-12 && s.finished());
        // At the end the formation's own size is what is judged.
        let e = s.update(6.0, &SQUARE).error;
        assert!(e < 1e-9, "{e}");
        assert_eq!(s.directive(0, SQUARE[0], |v| v).formation, 0);
    }

    #[test]
    fn distance_to_a_polyline() {
        let path = [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]];
        assert!((distance_to_path(&[0.5, 0.2, 0.0], [0.0; 3], &path) - 0.2).abs() < 1e-12);
        assert!((distance_to_path(&[2.0, 0.5, 0.0], [0.0; 3], &path) - 1.0).abs() < 1e-12);
        assert!((distance_to_path(&[-1.0, 0.0, 0.0], [0.0; 3], &path) - 1.0).abs() < 1e-12);
    }
}
