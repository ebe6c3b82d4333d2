//! Turning what the tap heard into Foxglove channels: every payload raw, per key (exact, for
//! analysis and for `skein plot`), the protocol messages decoded to JSON with a JSON Schema,
//! and the 3D scene. The same channels feed the MCAP file and the live WebSocket view (one
//! Foxglove context, two sinks); the raw channels go to the file only.
//!
//! | topic | encoding | what |
//! |---|---|---|
//! | `skein/v1/<swarm>/...` (the Zenoh key) | `postcard` (raw), `json` for the summary | every payload as published, no schema |
//! | `/world/state` | JSON | ground truth: poses, flags, phase, formation error |
//! | `/agent/<i>/sensing`, `/agent/<i>/cmd_vel`, `/agent/<i>/status` | JSON | measurements, commands, counters |
//! | `/operator`, `/world/summary`, `/alive` | JSON | operator commands, end of mission, liveliness |
//! | `/mocap/frame`, `/sensing/status` | JSON | motion-capture frames, the sensing service's counters (`source = "vicon"`) |
//! | `/world/tick`, `/sensing/tick` | JSON | lock-step hand-off between the world and the sensing service |
//! | `/mission` | JSON | formation, graph and radii the observer was given (first message) |
//! | `/events` | `foxglove.Log` | phases, operator commands, agents appearing and lost |
//! | `/scene/vehicles`, `/scene/sensing_graph`, `/scene/commands`, `/scene/ghost` | `foxglove.SceneUpdate` | the 3D view |
//! | `/tf` | `foxglove.FrameTransforms` | world -> vehicle_<i> |
//! | `/poses` | `foxglove.PosesInFrame` | every vehicle's pose in `world` |
//! | `/ros/tf`, `/ros/skein/...`, `/ros/diagnostics` | `cdr` (`ros2msg` schemas) | standard ROS 2 messages (see [`crate::ros`]); also alone in `DIR/ros2/` |

use std::collections::HashMap;
use std::sync::Arc;

use foxglove::messages::{log, FrameTransforms, Log, PosesInFrame, SceneUpdate};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use serde::Serialize;
use skein_config::Scenario;
use skein_protocol::{
    decode, AgentStatus, CmdVel, Keys, MocapFrame, OperatorCmd, Phase, Sensing, SensingStatus, SensingTick,
    SimTick, WorldState,
};

use crate::ros::{self, RosBag, RosType};
use crate::scene::{timestamp, SceneState};
use crate::schemas::{schema, Kind};
use crate::tap::Heard;

/// Raw channels carry this metadata key, so the live view can leave them out.
pub const RAW_METADATA: &str = "skein_raw";
/// The scene is redrawn at most this often in mission time (25 Hz); every message is still
/// recorded on its own channel.
const SCENE_PERIOD_NS: u64 = 40_000_000;

/// What the observer knows about the mission besides the bus: from `--scenario`.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct MissionInfo {
    pub swarm: String,
    pub scenario: Option<String>,
    pub formation: Option<String>,
    /// Desired points by agent id (empty without a scenario: no ghost).
    pub points: Vec<[f64; 3]>,
    /// Sensing graph edges of the formation file.
    pub edges: Vec<(usize, usize)>,
    pub vehicle_radius_m: f64,
    /// Centres closer than this are a collision (2 x vehicle radius).
    pub collision_threshold_m: f64,
    pub converged_threshold: f64,
}

impl MissionInfo {
    /// Without a scenario: the defaults of Skein's examples (radius 0.1 m, 1% converged).
    pub fn bare(swarm: &str) -> MissionInfo {
        MissionInfo {
            swarm: swarm.to_owned(),
            scenario: None,
            formation: None,
            points: vec![],
            edges: vec![],
            vehicle_radius_m: 0.1,
            collision_threshold_m: 0.2,
            converged_threshold: 0.01,
        }
    }

    pub fn from_scenario(swarm: &str, s: &Scenario) -> MissionInfo {
        MissionInfo {
            swarm: swarm.to_owned(),
            scenario: Some(s.path.display().to_string()),
            formation: Some(s.formation.name.clone()),
            points: s.formation.points.clone(),
            edges: s.formation.edges.clone(),
            vehicle_radius_m: s.vehicle.radius,
            collision_threshold_m: 2.0 * s.vehicle.radius,
            converged_threshold: s.converged_threshold,
        }
    }

    /// The square pyramid, complete graph (tests).
    pub fn example() -> MissionInfo {
        let mut m = MissionInfo::bare("test");
        m.formation = Some("square-pyramid".into());
        m.points = vec![
            [-0.5, 0.0, 0.0],
            [-0.5, -1.0, 0.0],
            [0.5, -1.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, -0.5, 1.0],
        ];
        for i in 0..5 {
            for j in i + 1..5 {
                m.edges.push((i, j));
            }
        }
        m
    }
}

/// Where a key's payload goes after its raw copy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    WorldState,
    Summary,
    Operator,
    Sensing(u32),
    CmdVel(u32),
    Status(u32),
    MocapFrame,
    SensingStatus,
    SimTick,
    SensingTick,
    /// Recorded raw only (keys of newer tools).
    Other,
}

pub fn route(keys: &Keys, key: &str) -> Route {
    let Some(rest) = key.strip_prefix(keys.prefix()).and_then(|r| r.strip_prefix('/')) else {
        return Route::Other;
    };
    match rest {
        "world/state" => return Route::WorldState,
        "world/summary" => return Route::Summary,
        "operator" => return Route::Operator,
        "mocap/frame" => return Route::MocapFrame,
        "sensing/status" => return Route::SensingStatus,
        "world/tick" => return Route::SimTick,
        "sensing/tick" => return Route::SensingTick,
        _ => {}
    }
    let parts: Vec<&str> = rest.split('/').collect();
    match (parts.as_slice(), keys.agent_id_of(key)) {
        (["agent", _, "sensing"], Some(id)) => Route::Sensing(id),
        (["agent", _, "cmd_vel"], Some(id)) => Route::CmdVel(id),
        (["agent", _, "status"], Some(id)) => Route::Status(id),
        _ => Route::Other,
    }
}

/// Counters, written into the recording's metadata at the end.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Stats {
    pub samples: u64,
    pub payload_bytes: u64,
    pub world_states: u64,
    pub scene_frames: u64,
    /// Payloads on known keys that did not decode (still recorded raw).
    pub decode_errors: u64,
    /// Payloads on keys the observer does not decode (recorded raw only).
    pub raw_only: u64,
    pub summary_seen: bool,
    /// ROS 2 messages written (each counted once, however many files it went to).
    pub ros_messages: u64,
    /// ROS 2 messages that could not be encoded or written.
    pub ros_errors: u64,
}

struct Scene {
    vehicles: Channel<SceneUpdate>,
    graph: Channel<SceneUpdate>,
    commands: Channel<SceneUpdate>,
    ghost: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    poses: Channel<PosesInFrame>,
}

pub struct Recorder {
    ctx: Arc<Context>,
    keys: Keys,
    raw: HashMap<String, Arc<RawChannel>>,
    json: HashMap<String, Arc<RawChannel>>,
    ros_channels: HashMap<String, Arc<RawChannel>>,
    ros_bag: Option<RosBag>,
    scene_state: SceneState,
    scene: Scene,
    events: Channel<Log>,
    last_scene_t: Option<u64>,
    last_phase: Option<Phase>,
    pub stats: Stats,
}

impl Recorder {
    /// Declares the fixed channels on `ctx` and logs the mission description first.
    pub fn new(ctx: Arc<Context>, keys: Keys, mission: MissionInfo, now_ns: u64) -> Recorder {
        let scene = Scene {
            vehicles: ctx.channel_builder("/scene/vehicles").build(),
            graph: ctx.channel_builder("/scene/sensing_graph").build(),
            commands: ctx.channel_builder("/scene/commands").build(),
            ghost: ctx.channel_builder("/scene/ghost").build(),
            tf: ctx.channel_builder("/tf").build(),
            poses: ctx.channel_builder("/poses").build(),
        };
        let mut r = Recorder {
            events: ctx.channel_builder("/events").build(),
            ctx,
            keys,
            raw: HashMap::new(),
            json: HashMap::new(),
            ros_channels: HashMap::new(),
            ros_bag: None,
            scene_state: SceneState::new(mission.clone()),
            scene,
            last_scene_t: None,
            last_phase: None,
            stats: Stats::default(),
        };
        r.log_json("/mission", Kind::Mission, &mission, now_ns);
        r
    }

    /// Also write the ROS topics, alone, to this ROS 2 bag.
    pub fn set_ros_bag(&mut self, bag: RosBag) {
        self.ros_bag = Some(bag);
    }

    /// Finish the ROS 2 bag, if there is one; returns its directory.
    pub fn finish_ros_bag(&mut self) -> Option<anyhow::Result<std::path::PathBuf>> {
        self.ros_bag.take().map(RosBag::finish)
    }

    /// One ROS 2 message on `topic` (a ROS name): to `recording.mcap` (prefixed) and the bag.
    fn log_ros<T: Serialize>(&mut self, topic: &str, ty: RosType, msg: &T, at_ns: u64) {
        let bytes = match ros::encode(msg) {
            Ok(b) => b,
            Err(e) => {
                self.stats.ros_errors += 1;
                tracing::warn!(topic, "cannot encode as CDR: {e}");
                return;
            }
        };
        let ch = match self.ros_channels.get(topic) {
            Some(c) => Some(c.clone()),
            None => {
                let built = self
                    .ctx
                    .channel_builder(format!("{}{topic}", ros::RECORDING_PREFIX))
                    .message_encoding("cdr")
                    .schema(Schema::new(ty.name(), "ros2msg", ty.schema().into_bytes()))
                    .build_raw();
                match built {
                    Ok(c) => {
                        self.ros_channels.insert(topic.to_owned(), c.clone());
                        Some(c)
                    }
                    Err(e) => {
                        tracing::warn!(topic, "cannot record: {e}");
                        None
                    }
                }
            }
        };
        if let Some(c) = ch {
            c.log_with_meta(&bytes, PartialMetadata::with_log_time(at_ns));
        }
        if let Some(bag) = &mut self.ros_bag {
            if let Err(e) = bag.write(topic, ty, &bytes, at_ns) {
                self.stats.ros_errors += 1;
                tracing::warn!(topic, "cannot write to the ROS 2 bag: {e}");
            }
        }
        self.stats.ros_messages += 1;
    }

    fn raw_channel(&mut self, key: &str, encoding: &str) -> Option<Arc<RawChannel>> {
        if let Some(c) = self.raw.get(key) {
            return Some(c.clone());
        }
        let c = self
            .ctx
            .channel_builder(key)
            .message_encoding(encoding)
            .add_metadata(RAW_METADATA, "true")
            .build_raw()
            .map_err(|e| tracing::warn!(key, "cannot record: {e}"))
            .ok()?;
        self.raw.insert(key.to_owned(), c.clone());
        Some(c)
    }

    fn log_json<T: Serialize>(&mut self, topic: &str, kind: Kind, msg: &T, at_ns: u64) {
        let ch = match self.json.get(topic) {
            Some(c) => c.clone(),
            None => {
                let (name, text) = schema(kind);
                let built = self
                    .ctx
                    .channel_builder(topic)
                    .message_encoding("json")
                    .schema(Schema::new(name, "jsonschema", text.into_bytes()))
                    .build_raw();
                match built {
                    Ok(c) => {
                        self.json.insert(topic.to_owned(), c.clone());
                        c
                    }
                    Err(e) => {
                        tracing::warn!(topic, "cannot record: {e}");
                        return;
                    }
                }
            }
        };
        match serde_json::to_vec(msg) {
            Ok(bytes) => ch.log_with_meta(&bytes, PartialMetadata::with_log_time(at_ns)),
            Err(e) => tracing::warn!(topic, "cannot encode: {e}"),
        }
    }

    fn event(&self, level: log::Level, message: String, at_ns: u64) {
        self.events.log_with_time(
            &Log {
                timestamp: Some(timestamp(at_ns)),
                level: level as i32,
                message,
                name: "skein".into(),
                file: String::new(),
                line: 0,
            },
            at_ns,
        );
    }

    /// Record one thing heard. Returns true once the world's end-of-mission summary arrived.
    pub fn handle(&mut self, h: Heard) -> bool {
        match h {
            Heard::Alive { key, alive, recv_ns } => {
                let what = if alive { "alive" } else { "lost" };
                let level = if alive {
                    log::Level::Info
                } else {
                    log::Level::Warning
                };
                self.event(level, format!("{key}: {what}"), recv_ns);
                self.log_json(
                    "/alive",
                    Kind::Alive,
                    &serde_json::json!({"key": key, "alive": alive}),
                    recv_ns,
                );
                false
            }
            Heard::Put {
                key,
                payload,
                recv_ns,
            } => {
                self.stats.samples += 1;
                self.stats.payload_bytes += payload.len() as u64;
                let r = route(&self.keys, &key);
                let encoding = if r == Route::Summary { "json" } else { "postcard" };
                if let Some(c) = self.raw_channel(&key, encoding) {
                    c.log_with_meta(&payload, PartialMetadata::with_log_time(recv_ns));
                }
                self.decoded(r, &payload, recv_ns)
            }
        }
    }

    fn decoded(&mut self, r: Route, payload: &[u8], at: u64) -> bool {
        let ok = match r {
            Route::WorldState => match decode::<WorldState>(payload) {
                Ok(ws) => {
                    self.on_world(&ws, at);
                    true
                }
                Err(_) => false,
            },
            Route::Sensing(id) => match decode::<Sensing>(payload) {
                Ok(s) => {
                    self.scene_state.on_sensing(&s, at);
                    self.log_json(&format!("/agent/{id}/sensing"), Kind::Sensing, &s, at);
                    true
                }
                Err(_) => false,
            },
            Route::CmdVel(id) => match decode::<CmdVel>(payload) {
                Ok(c) => {
                    self.scene_state.on_command(&c, at);
                    self.log_json(&format!("/agent/{id}/cmd_vel"), Kind::CmdVel, &c, at);
                    let twist = ros::twist_of(&c, at);
                    self.log_ros(
                        &format!("/skein/agent_{id}/cmd_vel"),
                        RosType::TwistStamped,
                        &twist,
                        at,
                    );
                    true
                }
                Err(_) => false,
            },
            Route::Status(id) => match decode::<AgentStatus>(payload) {
                Ok(s) => {
                    self.log_json(&format!("/agent/{id}/status"), Kind::Status, &s, at);
                    let d = ros::diagnostics_of(&s, at);
                    self.log_ros("/diagnostics", RosType::DiagnosticArray, &d, at);
                    true
                }
                Err(_) => false,
            },
            Route::Operator => match decode::<OperatorCmd>(payload) {
                Ok(c) => {
                    self.event(log::Level::Warning, format!("operator: {:?}", c.action), at);
                    self.log_json("/operator", Kind::Operator, &c, at);
                    true
                }
                Err(_) => false,
            },
            Route::Summary => match serde_json::from_slice::<serde_json::Value>(payload) {
                Ok(v) => {
                    self.event(
                        log::Level::Info,
                        format!(
                            "mission over: converged={} end={}",
                            v["converged"], v["end_reason"]
                        ),
                        at,
                    );
                    self.log_json("/world/summary", Kind::Summary, &v, at);
                    self.stats.summary_seen = true;
                    return true;
                }
                Err(_) => false,
            },
            Route::MocapFrame => self.json_of::<MocapFrame>("/mocap/frame", Kind::MocapFrame, payload, at),
            Route::SensingStatus => {
                self.json_of::<SensingStatus>("/sensing/status", Kind::SensingStatus, payload, at)
            }
            Route::SimTick => self.json_of::<SimTick>("/world/tick", Kind::SimTick, payload, at),
            Route::SensingTick => {
                self.json_of::<SensingTick>("/sensing/tick", Kind::SensingTick, payload, at)
            }
            Route::Other => {
                self.stats.raw_only += 1;
                true
            }
        };
        if !ok {
            self.stats.decode_errors += 1;
        }
        false
    }

    /// Decode a protocol message and log it as JSON on `topic`; false if it did not decode.
    fn json_of<T: serde::de::DeserializeOwned + skein_protocol::Validate + Serialize>(
        &mut self,
        topic: &str,
        kind: Kind,
        payload: &[u8],
        at: u64,
    ) -> bool {
        match decode::<T>(payload) {
            Ok(m) => {
                self.log_json(topic, kind, &m, at);
                true
            }
            Err(_) => false,
        }
    }

    fn on_world(&mut self, ws: &WorldState, at: u64) {
        self.stats.world_states += 1;
        self.log_json("/world/state", Kind::WorldState, ws, at);
        let tf = ros::tf_of(ws, at);
        self.log_ros("/tf", RosType::TfMessage, &tf, at);
        for v in &ws.vehicles {
            let p = ros::pose_of(v, at);
            self.log_ros(
                &format!("/skein/vehicle_{}/pose", v.id),
                RosType::PoseStamped,
                &p,
                at,
            );
        }
        let phase_changed = self.last_phase != Some(ws.phase);
        if phase_changed {
            self.last_phase = Some(ws.phase);
            self.event(
                log::Level::Info,
                format!(
                    "phase {} at t = {:.2} s (formation error {:.3}%)",
                    ws.phase.name(),
                    ws.t_ns as f64 * 1e-9,
                    ws.formation_error * 100.0
                ),
                at,
            );
        }
        let due = self
            .last_scene_t
            .is_none_or(|t| ws.t_ns < t || ws.t_ns - t >= SCENE_PERIOD_NS);
        if due || phase_changed || ws.phase == Phase::Done {
            self.last_scene_t = Some(ws.t_ns);
            self.stats.scene_frames += 1;
            let f = self.scene_state.frame(ws, at);
            self.scene.vehicles.log_with_time(&f.vehicles, at);
            self.scene.graph.log_with_time(&f.graph, at);
            self.scene.commands.log_with_time(&f.commands, at);
            self.scene.ghost.log_with_time(&f.ghost, at);
            self.scene.tf.log_with_time(&f.tf, at);
            self.scene.poses.log_with_time(&f.poses, at);
            let (graph, formation) = ros::markers_of(&f, at);
            self.log_ros("/skein/sensing_graph", RosType::MarkerArray, &graph, at);
            self.log_ros("/skein/formation", RosType::MarkerArray, &formation, at);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes() {
        let k = Keys::new("demo").unwrap();
        assert_eq!(route(&k, "skein/v1/demo/world/state"), Route::WorldState);
        assert_eq!(route(&k, "skein/v1/demo/world/summary"), Route::Summary);
        assert_eq!(route(&k, "skein/v1/demo/operator"), Route::Operator);
        assert_eq!(route(&k, "skein/v1/demo/agent/3/sensing"), Route::Sensing(3));
        assert_eq!(route(&k, "skein/v1/demo/agent/12/cmd_vel"), Route::CmdVel(12));
        assert_eq!(route(&k, "skein/v1/demo/agent/0/status"), Route::Status(0));
        assert_eq!(route(&k, "skein/v1/demo/agent/03/status"), Route::Other);
        assert_eq!(route(&k, "skein/v1/demo/agent/3/sensing/x"), Route::Other);
        assert_eq!(route(&k, "skein/v1/demo/mocap/frame"), Route::MocapFrame);
        assert_eq!(route(&k, "skein/v1/demo/sensing/status"), Route::SensingStatus);
        assert_eq!(route(&k, "skein/v1/demo/world/tick"), Route::SimTick);
        assert_eq!(route(&k, "skein/v1/demo/sensing/tick"), Route::SensingTick);
        assert_eq!(route(&k, "skein/v1/demo/mocap/other"), Route::Other);
        assert_eq!(route(&k, "skein/v1/other/world/state"), Route::Other);
    }
}
