//! The 3D scene, in Foxglove's well-known schemas (SceneUpdate, FrameTransforms,
//! PosesInFrame), so the stock 3D panel shows it without plugins. Built from what the bus
//! carries: poses and flags from `world/state`, the sensing graph from which neighbours each
//! agent's measurements list, commands from `cmd_vel`, and the desired formation (from the
//! scenario) ghosted at its best-fit placement.

use std::collections::BTreeMap;

use foxglove::messages::{
    line_primitive, ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Point3, Pose, PosesInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    TextPrimitive, Timestamp, Vector3,
};
use skein_protocol::{cmd_flags, vehicle_flags, CmdVel, Sensing, VehicleState, WorldState};

use crate::record::MissionInfo;
use skein_config::geometry::Placement;

/// The frame everything is drawn in (world frame, z up).
pub const WORLD_FRAME: &str = "world";
/// A sensing edge or command older than this (wall clock) is no longer drawn.
const FRESH_NS: u64 = 1_000_000_000;
/// Commanded velocity arrows are drawn `ARROW_SECONDS` long: where the command would take
/// the vehicle in that time.
const ARROW_SECONDS: f64 = 1.0;

/// What a vehicle is doing, for its label and colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleMode {
    Flying,
    /// Collision avoidance stopped it (command flag BLOCKED).
    Blocked,
    /// Collision avoidance is rotating its command (command flag AVOIDING).
    Avoiding,
    /// Its agent had no fresh measurement (command flag STALE).
    Stale,
    /// No recent command: the vehicle hovers on its watchdog.
    NoCommand,
    Landed,
    EmergencyStop,
}

impl VehicleMode {
    pub fn of(v: &VehicleState) -> VehicleMode {
        if v.flags & vehicle_flags::ESTOP != 0 {
            VehicleMode::EmergencyStop
        } else if v.flags & vehicle_flags::LANDED != 0 {
            VehicleMode::Landed
        } else if v.cmd_flags & cmd_flags::STALE != 0 {
            VehicleMode::Stale
        } else if v.flags & vehicle_flags::NO_COMMAND != 0 {
            VehicleMode::NoCommand
        } else if v.cmd_flags & cmd_flags::BLOCKED != 0 {
            VehicleMode::Blocked
        } else if v.cmd_flags & cmd_flags::AVOIDING != 0 {
            VehicleMode::Avoiding
        } else {
            VehicleMode::Flying
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            VehicleMode::Flying => "flying",
            VehicleMode::Blocked => "stopped by avoidance",
            VehicleMode::Avoiding => "avoiding",
            VehicleMode::Stale => "stale",
            VehicleMode::NoCommand => "no command (hover)",
            VehicleMode::Landed => "landed",
            VehicleMode::EmergencyStop => "emergency stop",
        }
    }

    fn color(self) -> Color {
        match self {
            VehicleMode::Flying => rgba(0.20, 0.55, 0.95, 1.0),
            VehicleMode::Avoiding => rgba(0.95, 0.75, 0.10, 1.0),
            VehicleMode::Blocked => rgba(1.00, 0.50, 0.00, 1.0),
            VehicleMode::Stale => rgba(0.65, 0.35, 0.85, 1.0),
            VehicleMode::NoCommand => rgba(0.95, 0.90, 0.30, 1.0),
            VehicleMode::Landed => rgba(0.55, 0.55, 0.55, 1.0),
            VehicleMode::EmergencyStop => rgba(0.90, 0.10, 0.10, 1.0),
        }
    }
}

/// One frame of the live view.
pub struct Frame {
    pub vehicles: SceneUpdate,
    pub graph: SceneUpdate,
    pub commands: SceneUpdate,
    pub ghost: SceneUpdate,
    pub tf: FrameTransforms,
    pub poses: PosesInFrame,
}

/// The latest of everything the scene needs besides the world state.
pub struct SceneState {
    mission: MissionInfo,
    /// Agent -> (neighbours its latest measurement listed, wall time it arrived).
    sensed: BTreeMap<u32, (Vec<u32>, u64)>,
    /// Agent -> (latest command, wall time it arrived).
    commands: BTreeMap<u32, (CmdVel, u64)>,
    /// The commanded formation's centroid so far (maneuvers): the path the operator asked for.
    commanded_path: Vec<[f64; 3]>,
}

/// Longest commanded path kept for the view (points 1 cm apart or more).
const MAX_PATH: usize = 20_000;

impl SceneState {
    pub fn new(mission: MissionInfo) -> SceneState {
        SceneState {
            mission,
            sensed: BTreeMap::new(),
            commands: BTreeMap::new(),
            commanded_path: Vec::new(),
        }
    }

    pub fn on_sensing(&mut self, s: &Sensing, recv_ns: u64) {
        self.sensed
            .insert(s.agent, (s.neighbors.iter().map(|m| m.id).collect(), recv_ns));
    }

    pub fn on_command(&mut self, c: &CmdVel, recv_ns: u64) {
        self.commands.insert(c.agent, (*c, recv_ns));
    }

    /// The scene for world state `ws`, received at `now_ns` (wall clock, also the stamp).
    pub fn frame(&mut self, ws: &WorldState, now_ns: u64) -> Frame {
        let stamp = Some(timestamp(now_ns));
        let by_id: BTreeMap<u32, &VehicleState> = ws.vehicles.iter().map(|v| (v.id, v)).collect();
        let r = self.mission.vehicle_radius_m;
        let entity = |id: &str| SceneEntity {
            timestamp: stamp,
            frame_id: WORLD_FRAME.to_owned(),
            id: id.to_owned(),
            ..Default::default()
        };

        // Vehicles: body (oriented by the agent's own, unknown-to-it yaw), the safety
        // cylinder (radius = vehicle radius: two cylinders overlap exactly when the pair
        // is closer than the collision threshold 2r; drawn red then), heading, label.
        let mut vehicles = Vec::with_capacity(ws.vehicles.len() + 1);
        for v in &ws.vehicles {
            let mode = VehicleMode::of(v);
            let touching = ws
                .vehicles
                .iter()
                .any(|o| o.id != v.id && dist(&o.pos, &v.pos) < 2.0 * r);
            let mut e = entity(&format!("vehicle/{}", v.id));
            let body = pose(v.pos, yaw_quat(v.yaw));
            e.cubes.push(CubePrimitive {
                pose: Some(body),
                size: Some(Vector3 {
                    x: 1.2 * r,
                    y: 1.2 * r,
                    z: 0.3 * r,
                }),
                color: Some(mode.color()),
            });
            e.cylinders.push(CylinderPrimitive {
                pose: Some(pose(v.pos, yaw_quat(0.0))),
                size: Some(Vector3 {
                    x: 2.0 * r,
                    y: 2.0 * r,
                    z: 2.0 * r,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(if touching {
                    rgba(1.0, 0.1, 0.1, 0.45)
                } else {
                    let c = mode.color();
                    rgba(c.r, c.g, c.b, 0.18)
                }),
            });
            e.arrows.push(ArrowPrimitive {
                pose: Some(body),
                shaft_length: 0.9 * r,
                shaft_diameter: 0.12 * r,
                head_length: 0.4 * r,
                head_diameter: 0.3 * r,
                color: Some(rgba(0.9, 0.2, 0.2, 1.0)),
            });
            e.texts.push(TextPrimitive {
                pose: Some(pose([v.pos[0], v.pos[1], v.pos[2] + 2.0 * r], yaw_quat(0.0))),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(rgba(1.0, 1.0, 1.0, 1.0)),
                text: format!("{} {}", v.id, mode.label()),
            });
            vehicles.push(e);
        }
        let positions: Vec<[f64; 3]> = ws.vehicles.iter().map(|v| v.pos).collect();
        let mut info = entity("mission");
        let top = positions.iter().map(|p| p[2]).fold(0.0f64, f64::max);
        let (cx, cy) = centroid_xy(&positions);
        info.texts.push(TextPrimitive {
            pose: Some(pose([cx, cy, top + 0.6], yaw_quat(0.0))),
            billboard: true,
            font_size: 16.0,
            scale_invariant: true,
            color: Some(rgba(1.0, 1.0, 0.6, 1.0)),
            text: format!(
                "t = {:.1} s  {}  formation error {:.2}%",
                ws.t_ns as f64 * 1e-9,
                ws.phase.name(),
                ws.formation_error * 100.0
            ),
        });
        vehicles.push(info);

        // Sensing graph: one segment per pair that at least one side measured recently.
        let mut pairs = std::collections::BTreeSet::new();
        for (&i, (nbrs, at)) in &self.sensed {
            if now_ns.saturating_sub(*at) > FRESH_NS {
                continue;
            }
            for &j in nbrs {
                pairs.insert((i.min(j), i.max(j)));
            }
        }
        let mut segs = Vec::with_capacity(2 * pairs.len());
        for (i, j) in pairs {
            if let (Some(a), Some(b)) = (by_id.get(&i), by_id.get(&j)) {
                segs.push(point(a.pos));
                segs.push(point(b.pos));
            }
        }
        let mut graph = entity("sensing-graph");
        graph.lines.push(line_list(segs, 0.01, rgba(0.6, 0.8, 1.0, 0.5)));

        // Commands, turned from each agent's own frame into the world frame with the
        // vehicle's true yaw.
        let mut commands = entity("commands");
        for (id, (c, at)) in &self.commands {
            let Some(v) = by_id.get(id) else { continue };
            if now_ns.saturating_sub(*at) > FRESH_NS {
                continue;
            }
            let (s, co) = v.yaw.sin_cos();
            let w = [
                co * c.vel[0] - s * c.vel[1],
                s * c.vel[0] + co * c.vel[1],
                c.vel[2],
            ];
            let len = norm(&w) * ARROW_SECONDS;
            if len < 1e-4 {
                continue;
            }
            let head = (0.4 * len).min(0.08);
            commands.arrows.push(ArrowPrimitive {
                pose: Some(pose(v.pos, quat_from_x_to(&w))),
                shaft_length: (len - head).max(0.0),
                shaft_diameter: 0.015,
                head_length: head,
                head_diameter: 0.045,
                color: Some(rgba(0.2, 0.9, 0.3, 0.9)),
            });
        }

        // The desired formation at its best-fit placement, with the residual of each vehicle.
        let mut ghost = entity("ghost");
        let desired = &self.mission.points;
        if let Some(fit) = Placement::fit(&positions, desired) {
            let placed: Vec<[f64; 3]> = desired.iter().map(|d| fit.apply(d)).collect();
            for g in &placed {
                ghost.spheres.push(SpherePrimitive {
                    pose: Some(pose(*g, yaw_quat(0.0))),
                    size: Some(Vector3 {
                        x: 2.0 * r,
                        y: 2.0 * r,
                        z: 2.0 * r,
                    }),
                    color: Some(rgba(0.3, 1.0, 0.5, 0.30)),
                });
            }
            let mut edges = Vec::new();
            for &(i, j) in &self.mission.edges {
                if let (Some(a), Some(b)) = (placed.get(i), placed.get(j)) {
                    edges.push(point(*a));
                    edges.push(point(*b));
                }
            }
            ghost
                .lines
                .push(line_list(edges, 0.006, rgba(0.3, 1.0, 0.5, 0.35)));
            let mut residuals = Vec::new();
            for (p, g) in positions.iter().zip(&placed) {
                residuals.push(point(*p));
                residuals.push(point(*g));
            }
            ghost
                .lines
                .push(line_list(residuals, 0.004, rgba(1.0, 1.0, 1.0, 0.5)));
        }

        let tf = FrameTransforms {
            transforms: ws
                .vehicles
                .iter()
                .map(|v| FrameTransform {
                    timestamp: stamp,
                    parent_frame_id: WORLD_FRAME.to_owned(),
                    child_frame_id: format!("vehicle_{}", v.id),
                    translation: Some(vec3(v.pos)),
                    rotation: Some(yaw_quat(v.yaw)),
                })
                .collect(),
        };
        let poses = PosesInFrame {
            timestamp: stamp,
            frame_id: WORLD_FRAME.to_owned(),
            poses: ws.vehicles.iter().map(|v| pose(v.pos, yaw_quat(v.yaw))).collect(),
        };
        // Maneuvers: the commanded formation where the operator wants it now (orange), and
        // the path its centroid has been commanded along.
        let mut targets = vec![ghost];
        if !ws.commanded.is_empty() {
            let n = ws.commanded.len() as f64;
            let c = ws.commanded.iter().fold([0.0; 3], |a, p| {
                [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]
            });
            if self.commanded_path.last().is_none_or(|l| dist(l, &c) >= 0.01)
                && self.commanded_path.len() < MAX_PATH
            {
                self.commanded_path.push(c);
            }
            let mut commanded = entity("commanded");
            let orange = rgba(1.0, 0.55, 0.1, 0.45);
            for p in &ws.commanded {
                commanded.spheres.push(SpherePrimitive {
                    pose: Some(pose(*p, yaw_quat(0.0))),
                    size: Some(Vector3 {
                        x: 2.0 * r,
                        y: 2.0 * r,
                        z: 2.0 * r,
                    }),
                    color: Some(orange),
                });
            }
            let mut segments = Vec::new();
            for w in self.commanded_path.windows(2) {
                segments.push(point(w[0]));
                segments.push(point(w[1]));
            }
            commanded
                .lines
                .push(line_list(segments, 0.008, rgba(1.0, 0.55, 0.1, 0.8)));
            targets.push(commanded);
        }
        let update = |e: Vec<SceneEntity>| SceneUpdate {
            deletions: vec![],
            entities: e,
        };
        Frame {
            vehicles: update(vehicles),
            graph: update(vec![graph]),
            commands: update(vec![commands]),
            ghost: update(targets),
            tf,
            poses,
        }
    }
}

pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn vec3(p: [f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn point(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn pose(p: [f64; 3], q: Quaternion) -> Pose {
    Pose {
        position: Some(vec3(p)),
        orientation: Some(q),
    }
}

fn line_list(points: Vec<Point3>, thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: Some(pose([0.0; 3], yaw_quat(0.0))),
        thickness,
        scale_invariant: false,
        points,
        color: Some(color),
        colors: vec![],
        indices: vec![],
    }
}

pub fn yaw_quat(yaw: f64) -> Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

/// The rotation taking the +x axis onto direction `d` (arrows point along their +x).
fn quat_from_x_to(d: &[f64; 3]) -> Quaternion {
    let n = norm(d);
    let u = [d[0] / n, d[1] / n, d[2] / n];
    // q = (1 + x.u, x cross u), normalised; x cross u = (0, -u_z, u_y).
    let (w, x, y, z) = (1.0 + u[0], 0.0, -u[2], u[1]);
    let m = (w * w + x * x + y * y + z * z).sqrt();
    if m < 1e-9 {
        // u = -x: half a turn about z.
        return Quaternion {
            x: 0.0,
            y: 0.0,
            z: 1.0,
            w: 0.0,
        };
    }
    Quaternion {
        x: x / m,
        y: y / m,
        z: z / m,
        w: w / m,
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    norm(&[a[0] - b[0], a[1] - b[1], a[2] - b[2]])
}

fn centroid_xy(p: &[[f64; 3]]) -> (f64, f64) {
    if p.is_empty() {
        return (0.0, 0.0);
    }
    let n = p.len() as f64;
    (
        p.iter().map(|q| q[0]).sum::<f64>() / n,
        p.iter().map(|q| q[1]).sum::<f64>() / n,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::Measurement;
    use skein_protocol::Phase;

    fn rotate(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
        // v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)
        let u = [q.x, q.y, q.z];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v);
        let t2 = cross(u, t);
        [0, 1, 2].map(|k| v[k] + 2.0 * q.w * t[k] + 2.0 * t2[k])
    }

    #[test]
    fn arrows_point_along_the_command() {
        for d in [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 0.3, 0.0],
            [0.2, -0.1, 0.4],
            [0.0, 0.0, -2.0],
        ] {
            let q = quat_from_x_to(&d);
            let x = rotate(&q, [1.0, 0.0, 0.0]);
            let n = norm(&d);
            for k in 0..3 {
                assert!((x[k] - d[k] / n).abs() < 1e-9, "{d:?} -> {x:?}");
            }
        }
    }

    fn vehicle(id: u32, pos: [f64; 3], yaw: f64, flags: u8, cmd_flags: u8) -> VehicleState {
        VehicleState {
            id,
            pos,
            vel: [0.0; 3],
            yaw,
            flags,
            cmd_flags,
        }
    }

    #[test]
    fn frame_shows_graph_commands_ghost_and_states() {
        let mission = MissionInfo::example();
        let mut st = SceneState::new(mission.clone());
        let now = 5_000_000_000;
        let yaw = std::f64::consts::FRAC_PI_2;
        let ws = WorldState {
            step: 10,
            t_ns: 200_000_000,
            phase: Phase::Formation,
            formation_error: 0.5,
            vehicles: vec![
                vehicle(0, [0.0, 0.0, 1.0], yaw, 0, 0),
                vehicle(1, [1.0, 0.0, 1.0], 0.0, 0, cmd_flags::BLOCKED),
                vehicle(2, [0.0, 1.0, 1.0], 0.0, 0, cmd_flags::STALE),
                vehicle(3, [1.0, 1.0, 0.0], 0.0, vehicle_flags::LANDED, 0),
                vehicle(4, [1.0, 1.05, 0.0], 0.0, vehicle_flags::LANDED, 0),
            ],
            operator_seq: 0,
            operator_refused: 0,
            maneuvers_done: 0,
            commanded: vec![],
            maneuvers_started: 0,
        };
        st.on_sensing(
            &Sensing {
                directive: Default::default(),
                agent: 0,
                seq: 10,
                stamp_ns: 0,
                neighbors: vec![
                    Measurement { id: 1, rel: [0.0; 3] },
                    Measurement { id: 2, rel: [0.0; 3] },
                ],
            },
            now,
        );
        // Agent 1 also sees 0: still one segment for the pair.
        st.on_sensing(
            &Sensing {
                directive: Default::default(),
                agent: 1,
                seq: 10,
                stamp_ns: 0,
                neighbors: vec![Measurement { id: 0, rel: [0.0; 3] }],
            },
            now,
        );
        // An old measurement is not drawn.
        st.on_sensing(
            &Sensing {
                directive: Default::default(),
                agent: 3,
                seq: 1,
                stamp_ns: 0,
                neighbors: vec![Measurement { id: 4, rel: [0.0; 3] }],
            },
            now - 2 * FRESH_NS,
        );
        st.on_command(
            &CmdVel {
                agent: 0,
                seq: 10,
                stamp_ns: 0,
                vel: [0.5, 0.0, 0.0],
                flags: 0,
            },
            now,
        );
        let f = st.frame(&ws, now);
        assert_eq!(
            f.graph.entities[0].lines[0].points.len(),
            4,
            "pairs (0,1) and (0,2)"
        );
        // Agent 0's +x command, with the vehicle yawed by 90 degrees, points along world +y.
        let arrow = &f.commands.entities[0].arrows[0];
        let q = arrow.pose.unwrap().orientation.unwrap();
        let dir = rotate(&q, [1.0, 0.0, 0.0]);
        assert!((dir[1] - 1.0).abs() < 1e-9, "{dir:?}");
        assert!((arrow.shaft_length + arrow.head_length - 0.5 * ARROW_SECONDS).abs() < 1e-9);
        let labels: Vec<&str> = f
            .vehicles
            .entities
            .iter()
            .flat_map(|e| e.texts.iter().map(|t| t.text.as_str()))
            .collect();
        assert!(labels.contains(&"0 flying"), "{labels:?}");
        assert!(labels.contains(&"1 stopped by avoidance"));
        assert!(labels.contains(&"2 stale"));
        assert!(labels.contains(&"3 landed"));
        // Vehicles 3 and 4 are 5 cm apart, closer than 2 x 0.1 m: their cylinders are red.
        let cyl = |id: usize| f.vehicles.entities[id].cylinders[0].color.unwrap();
        assert!(cyl(3).r > 0.9 && cyl(3).g < 0.2);
        assert!(cyl(0).r < 0.5);
        // Five ghost points for five vehicles; the formation's edges are drawn between them.
        assert_eq!(f.ghost.entities[0].spheres.len(), 5);
        assert_eq!(f.ghost.entities[0].lines[0].points.len(), 2 * mission.edges.len());
        assert_eq!(f.poses.poses.len(), 5);
        assert_eq!(f.tf.transforms[4].child_frame_id, "vehicle_4");
        // No maneuver: no commanded formation.
        assert_eq!(f.ghost.entities.len(), 1);

        // A maneuver moves the commanded formation along x: it is drawn where commanded,
        // and its centroid's path grows as it moves (by 1 cm steps or more).
        let mut ws = ws;
        for k in 0..5 {
            let dx = 0.1 * k as f64;
            ws.commanded = mission.points.iter().map(|p| [p[0] + dx, p[1], p[2]]).collect();
            let f = st.frame(&ws, now);
            let c = &f.ghost.entities[1];
            assert_eq!(c.id, "commanded");
            assert_eq!(c.spheres.len(), 5);
            let x = c.spheres[0].pose.as_ref().unwrap().position.as_ref().unwrap().x;
            assert!((x - (mission.points[0][0] + dx)).abs() < 1e-12);
            assert_eq!(c.lines[0].points.len(), 2 * k, "{k}: one segment per step moved");
        }
        // Again at the same place: the path does not grow.
        let f = st.frame(&ws, now);
        assert_eq!(f.ghost.entities[1].lines[0].points.len(), 8);
        // RViz gets it under its own namespace, next to the desired formation.
        let (_, formation) = crate::ros::markers_of(&f, now);
        let ns: std::collections::BTreeSet<&str> = formation.markers.iter().map(|m| m.ns.as_str()).collect();
        assert_eq!(ns, ["commanded", "formation"].into_iter().collect());
    }
}
