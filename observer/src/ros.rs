//! The swarm in standard ROS 2 messages, so a ROS user's tools read Skein's recordings with
//! no Skein code: CDR payloads (via the maintained `cdr-encoding` crate, with the 4-byte
//! encapsulation header ROS puts in front) and `ros2msg` schemas (the message definition,
//! then every type it uses, each after a `====` line and `MSG: pkg/Name`, as rosbag2 writes
//! them).
//!
//! The layouts are those of ROS 2 Jazzy (also Kilted and Rolling). Every type here is the
//! same in Humble except `visualization_msgs/Marker`, which gained texture and mesh fields in
//! Iron; see docs/ROS2.md.
//!
//! | ROS topic | type | from |
//! |---|---|---|
//! | `/tf` | `tf2_msgs/msg/TFMessage` | `world/state`: world -> vehicle_<i> |
//! | `/skein/vehicle_<i>/pose` | `geometry_msgs/msg/PoseStamped` | `world/state` |
//! | `/skein/agent_<i>/cmd_vel` | `geometry_msgs/msg/TwistStamped` | `agent/<i>/cmd_vel` (frame vehicle_<i>) |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | `agent/<i>/status`, one status per message |
//! | `/skein/sensing_graph`, `/skein/formation` | `visualization_msgs/msg/MarkerArray` | the 3D scene |
//!
//! In `recording.mcap` these topics carry the prefix [`RECORDING_PREFIX`] (the Foxglove `/tf`
//! is already there). rosbag2 refuses to play a file whose topics differ in serialization
//! format, so the same topics, unprefixed and alone, also go to a ROS 2 bag directory,
//! `DIR/ros2/` ([`RosBag`]), which `ros2 bag play` reads.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use skein_protocol::{AgentStatus, CmdVel, VehicleState, WorldState};

use crate::scene::{Frame, WORLD_FRAME};

/// Prefix of the ROS topics inside `recording.mcap`.
pub const RECORDING_PREFIX: &str = "/ros";
/// The bag directory inside a run directory, and its one data file.
pub const BAG_DIR: &str = "ros2";
pub const BAG_FILE: &str = "ros2.mcap";
/// CDR, little endian: the encapsulation header in front of every ROS 2 payload.
const CDR_LE: [u8; 4] = [0, 1, 0, 0];

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// ns since the epoch; past i32 seconds (2038) it saturates rather than wraps.
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from(p: [f64; 3]) -> Vector3 {
        Vector3 {
            x: p[0],
            y: p[1],
            z: p[2],
        }
    }
}

/// `geometry_msgs/Point` has the same layout as `Vector3`.
pub type Point = Vector3;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    /// Rotation by `yaw` about z (the world frame is z up).
    pub fn yaw(yaw: f64) -> Quaternion {
        let h = 0.5 * yaw;
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/Marker`, Jazzy layout (fields in declaration order: CDR has no names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    #[serde(rename = "type")]
    pub kind: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Time,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

/// Marker types and actions used here (values from Marker.msg).
pub mod marker {
    pub const LINE_LIST: i32 = 5;
    pub const SPHERE_LIST: i32 = 7;
    pub const ADD: i32 = 0;
}

impl Marker {
    /// A marker of `kind` in the world frame, identity pose, drawn until replaced.
    pub fn new(stamp: Time, ns: &str, id: i32, kind: i32, scale: f64, color: ColorRgba) -> Marker {
        Marker {
            header: Header {
                stamp,
                frame_id: WORLD_FRAME.to_owned(),
            },
            ns: ns.to_owned(),
            id,
            kind,
            action: marker::ADD,
            pose: Pose {
                position: Point::default(),
                orientation: Quaternion::IDENTITY,
            },
            scale: Vector3 {
                x: scale,
                y: scale,
                z: scale,
            },
            color,
            lifetime: Time::default(),
            frame_locked: false,
            points: vec![],
            colors: vec![],
            texture_resource: String::new(),
            texture: CompressedImage::default(),
            uv_coordinates: vec![],
            text: String::new(),
            mesh_resource: String::new(),
            mesh_file: MeshFile::default(),
            mesh_use_embedded_materials: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// Levels of DiagnosticStatus.msg.
pub mod level {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// The top-level ROS types Skein publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RosType {
    TfMessage,
    PoseStamped,
    TwistStamped,
    MarkerArray,
    DiagnosticArray,
}

impl RosType {
    pub const ALL: [RosType; 5] = [
        RosType::TfMessage,
        RosType::PoseStamped,
        RosType::TwistStamped,
        RosType::MarkerArray,
        RosType::DiagnosticArray,
    ];

    /// The type's name as ROS 2 bags spell it (`pkg/msg/Name`).
    pub fn name(self) -> &'static str {
        match self {
            RosType::TfMessage => "tf2_msgs/msg/TFMessage",
            RosType::PoseStamped => "geometry_msgs/msg/PoseStamped",
            RosType::TwistStamped => "geometry_msgs/msg/TwistStamped",
            RosType::MarkerArray => "visualization_msgs/msg/MarkerArray",
            RosType::DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
        }
    }

    /// The `ros2msg` schema: this type's definition, then those of every type it uses.
    pub fn schema(self) -> String {
        let top = match self {
            RosType::TfMessage => "tf2_msgs/TFMessage",
            RosType::PoseStamped => "geometry_msgs/PoseStamped",
            RosType::TwistStamped => "geometry_msgs/TwistStamped",
            RosType::MarkerArray => "visualization_msgs/MarkerArray",
            RosType::DiagnosticArray => "diagnostic_msgs/DiagnosticArray",
        };
        let mut order = vec![];
        collect(top, &mut order);
        let mut out = definition(top).0.to_owned();
        for dep in order.iter().skip(1) {
            out.push_str(
                "\n================================================================================\n",
            );
            out.push_str(&format!("MSG: {dep}\n"));
            out.push_str(definition(dep).0);
        }
        out
    }
}

/// Depth-first, each type once, the top type first.
fn collect(name: &'static str, order: &mut Vec<&'static str>) {
    if order.contains(&name) {
        return;
    }
    order.push(name);
    for dep in definition(name).1 {
        collect(dep, order);
    }
}

/// (definition text, the message types it uses). The texts are the .msg files' fields and
/// constants, comments left out.
fn definition(name: &str) -> (&'static str, &'static [&'static str]) {
    match name {
        "builtin_interfaces/Time" => ("int32 sec\nuint32 nanosec\n", &[]),
        "builtin_interfaces/Duration" => ("int32 sec\nuint32 nanosec\n", &[]),
        "std_msgs/Header" => (
            "builtin_interfaces/Time stamp\nstring frame_id\n",
            &["builtin_interfaces/Time"],
        ),
        "std_msgs/ColorRGBA" => ("float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n", &[]),
        "geometry_msgs/Vector3" => ("float64 x\nfloat64 y\nfloat64 z\n", &[]),
        "geometry_msgs/Point" => ("float64 x\nfloat64 y\nfloat64 z\n", &[]),
        "geometry_msgs/Quaternion" => ("float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n", &[]),
        "geometry_msgs/Pose" => (
            "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
            &["geometry_msgs/Point", "geometry_msgs/Quaternion"],
        ),
        "geometry_msgs/PoseStamped" => (
            "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
            &["std_msgs/Header", "geometry_msgs/Pose"],
        ),
        "geometry_msgs/Twist" => (
            "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
            &["geometry_msgs/Vector3"],
        ),
        "geometry_msgs/TwistStamped" => (
            "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
            &["std_msgs/Header", "geometry_msgs/Twist"],
        ),
        "geometry_msgs/Transform" => (
            "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            &["geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
        ),
        "geometry_msgs/TransformStamped" => (
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            &["std_msgs/Header", "geometry_msgs/Transform"],
        ),
        "tf2_msgs/TFMessage" => (
            "geometry_msgs/TransformStamped[] transforms\n",
            &["geometry_msgs/TransformStamped"],
        ),
        "sensor_msgs/CompressedImage" => (
            "std_msgs/Header header\nstring format\nuint8[] data\n",
            &["std_msgs/Header"],
        ),
        "visualization_msgs/UVCoordinate" => ("float32 u\nfloat32 v\n", &[]),
        "visualization_msgs/MeshFile" => ("string filename\nuint8[] data\n", &[]),
        "visualization_msgs/Marker" => (
            "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\n\
int32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\n\
int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n\
std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n\
visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n\
visualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials\n",
            &[
                "std_msgs/Header",
                "geometry_msgs/Pose",
                "geometry_msgs/Vector3",
                "std_msgs/ColorRGBA",
                "builtin_interfaces/Duration",
                "geometry_msgs/Point",
                "sensor_msgs/CompressedImage",
                "visualization_msgs/UVCoordinate",
                "visualization_msgs/MeshFile",
            ],
        ),
        "visualization_msgs/MarkerArray" => (
            "visualization_msgs/Marker[] markers\n",
            &["visualization_msgs/Marker"],
        ),
        "diagnostic_msgs/KeyValue" => ("string key\nstring value\n", &[]),
        "diagnostic_msgs/DiagnosticStatus" => (
            "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\
byte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
            &["diagnostic_msgs/KeyValue"],
        ),
        "diagnostic_msgs/DiagnosticArray" => (
            "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
            &["std_msgs/Header", "diagnostic_msgs/DiagnosticStatus"],
        ),
        // Only names listed above are ever asked for (a unit test walks them all).
        _ => ("", &[]),
    }
}

fn header(frame: &str, at_ns: u64) -> Header {
    Header {
        stamp: Time::from_ns(at_ns),
        frame_id: frame.to_owned(),
    }
}

/// The frame a vehicle's body and its agent's commands are expressed in.
pub fn vehicle_frame(id: u32) -> String {
    format!("vehicle_{id}")
}

/// world -> vehicle_<i> for every vehicle (position, and the yaw the agent itself never knows).
pub fn tf_of(ws: &WorldState, at_ns: u64) -> TfMessage {
    TfMessage {
        transforms: ws
            .vehicles
            .iter()
            .map(|v| TransformStamped {
                header: header(WORLD_FRAME, at_ns),
                child_frame_id: vehicle_frame(v.id),
                transform: Transform {
                    translation: v.pos.into(),
                    rotation: Quaternion::yaw(v.yaw),
                },
            })
            .collect(),
    }
}

pub fn pose_of(v: &VehicleState, at_ns: u64) -> PoseStamped {
    PoseStamped {
        header: header(WORLD_FRAME, at_ns),
        pose: Pose {
            position: v.pos.into(),
            orientation: Quaternion::yaw(v.yaw),
        },
    }
}

/// An agent's command: a velocity in its own frame (vehicle_<i>), no rotation.
pub fn twist_of(c: &CmdVel, at_ns: u64) -> TwistStamped {
    TwistStamped {
        header: header(&vehicle_frame(c.agent), at_ns),
        twist: Twist {
            linear: c.vel.into(),
            angular: Vector3::default(),
        },
    }
}

/// One agent's counters as a diagnostic status: every field of the protocol message, by
/// name, as text (what `serde_json` writes for it); WARN while the agent is gridlocked.
pub fn diagnostics_of(s: &AgentStatus, at_ns: u64) -> DiagnosticArray {
    let values = match serde_json::to_value(s) {
        Ok(serde_json::Value::Object(m)) => m
            .into_iter()
            .map(|(key, v)| KeyValue {
                key,
                value: v.to_string(),
            })
            .collect(),
        _ => vec![],
    };
    let (lvl, message) = if s.gridlocked {
        (level::WARN, "gridlocked")
    } else {
        (level::OK, "ok")
    };
    DiagnosticArray {
        header: header("", at_ns),
        status: vec![DiagnosticStatus {
            level: lvl,
            name: format!("skein/agent_{}", s.agent),
            message: message.to_owned(),
            hardware_id: vehicle_frame(s.agent),
            values,
        }],
    }
}

fn color(c: Option<&foxglove::messages::Color>) -> ColorRgba {
    c.map(|c| ColorRgba {
        r: c.r as f32,
        g: c.g as f32,
        b: c.b as f32,
        a: c.a as f32,
    })
    .unwrap_or_default()
}

fn line_marker(stamp: Time, ns: &str, id: i32, l: &foxglove::messages::LinePrimitive) -> Marker {
    let mut m = Marker::new(
        stamp,
        ns,
        id,
        marker::LINE_LIST,
        l.thickness,
        color(l.color.as_ref()),
    );
    m.points = l.points.iter().map(|p| Vector3::from([p.x, p.y, p.z])).collect();
    m
}

/// The sensing graph and the desired formation of a scene frame, as RViz markers: the
/// same segments and spheres the Foxglove scene draws (LINE_LIST per line primitive,
/// one SPHERE_LIST for the ghost's points).
pub fn markers_of(f: &Frame, at_ns: u64) -> (MarkerArray, MarkerArray) {
    let stamp = Time::from_ns(at_ns);
    let mut graph = vec![];
    for e in &f.graph.entities {
        for (i, l) in e.lines.iter().enumerate() {
            graph.push(line_marker(stamp, "sensing_graph", i as i32, l));
        }
    }
    let mut formation = vec![];
    for e in &f.ghost.entities {
        // The desired formation's ghost keeps its name; the commanded one has its own.
        let ns = if e.id == "commanded" {
            "commanded"
        } else {
            "formation"
        };
        if !e.spheres.is_empty() {
            let d = e.spheres[0].size.as_ref().map(|s| s.x).unwrap_or(0.1);
            let mut m = Marker::new(
                stamp,
                ns,
                0,
                marker::SPHERE_LIST,
                d,
                color(e.spheres[0].color.as_ref()),
            );
            m.points = e
                .spheres
                .iter()
                .filter_map(|s| s.pose.as_ref()?.position.as_ref())
                .map(|p| Vector3::from([p.x, p.y, p.z]))
                .collect();
            formation.push(m);
        }
        for (i, l) in e.lines.iter().enumerate() {
            formation.push(line_marker(stamp, ns, i as i32 + 1, l));
        }
    }
    (MarkerArray { markers: graph }, MarkerArray { markers: formation })
}

/// A message as ROS 2 puts it on the wire and in bags: encapsulation header, then CDR.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, cdr_encoding::Error> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// The inverse of [`encode`] (tests, and the mirror's way back in): refuses other
/// encapsulations and short input instead of guessing.
pub fn decode<'de, T: Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, String> {
    match bytes {
        [0, 1, _, _, body @ ..] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)
            .map(|(m, _)| m)
            .map_err(|e| e.to_string()),
        _ => Err("not little-endian CDR (encapsulation header 00 01)".into()),
    }
}

/// A ROS 2 bag directory (rosbag2's layout: `metadata.yaml` and one MCAP file with profile
/// `ros2`), holding only ROS topics so that `ros2 bag play` accepts it.
pub struct RosBag {
    dir: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<RosType, u16>,
    /// topic -> (channel id, type, messages)
    channels: BTreeMap<String, (u16, RosType, u64)>,
    first_ns: Option<u64>,
    last_ns: u64,
    messages: u64,
}

impl RosBag {
    pub fn create(run_dir: &Path) -> anyhow::Result<RosBag> {
        let dir = run_dir.join(BAG_DIR);
        std::fs::create_dir_all(&dir)?;
        let file = File::create(dir.join(BAG_FILE))?;
        let w = mcap::WriteOptions::new()
            .profile("ros2")
            .library("skein-observer")
            .compression(Some(mcap::Compression::Lz4))
            .create(BufWriter::new(file))?;
        Ok(RosBag {
            dir,
            w,
            schemas: HashMap::new(),
            channels: BTreeMap::new(),
            first_ns: None,
            last_ns: 0,
            messages: 0,
        })
    }

    pub fn write(&mut self, topic: &str, ty: RosType, data: &[u8], at_ns: u64) -> anyhow::Result<()> {
        let channel = match self.channels.get_mut(topic) {
            Some(c) => {
                c.2 += 1;
                c.0
            }
            None => {
                let schema = match self.schemas.get(&ty) {
                    Some(&s) => s,
                    None => {
                        let s = self.w.add_schema(ty.name(), "ros2msg", ty.schema().as_bytes())?;
                        self.schemas.insert(ty, s);
                        s
                    }
                };
                // rosbag2 reads the publisher's QoS from here; none given means the defaults.
                let meta = BTreeMap::from([("offered_qos_profiles".to_owned(), String::new())]);
                let c = self.w.add_channel(schema, topic, "cdr", &meta)?;
                self.channels.insert(topic.to_owned(), (c, ty, 1));
                c
            }
        };
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.messages as u32,
                log_time: at_ns,
                publish_time: at_ns,
            },
            data,
        )?;
        self.first_ns.get_or_insert(at_ns);
        self.last_ns = self.last_ns.max(at_ns);
        self.messages += 1;
        Ok(())
    }

    /// Finish the MCAP file and write `metadata.yaml` (rosbag2 version 5, which Humble
    /// writes and every later distribution reads).
    pub fn finish(mut self) -> anyhow::Result<PathBuf> {
        self.w.finish()?;
        let start = self.first_ns.unwrap_or(0);
        let duration = self.last_ns.saturating_sub(start);
        let mut topics = String::new();
        for (name, (_, ty, n)) in &self.channels {
            topics.push_str(&format!(
                "    - topic_metadata:\n        name: {name}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles: \"\"\n      message_count: {n}\n",
                ty.name()
            ));
        }
        if topics.is_empty() {
            topics.push_str("    []\n");
        }
        let yaml = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  duration:\n    nanoseconds: {duration}\n  starting_time:\n    nanoseconds_since_epoch: {start}\n  message_count: {n}\n  topics_with_message_count:\n{topics}  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {BAG_FILE}\n  files:\n    - path: {BAG_FILE}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {duration}\n      message_count: {n}\n",
            n = self.messages
        );
        std::fs::write(self.dir.join("metadata.yaml"), yaml)?;
        Ok(self.dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_used_type_is_defined() {
        for ty in RosType::ALL {
            let s = ty.schema();
            let mut order = vec![];
            let top = s.lines().count();
            assert!(top > 0, "{ty:?}");
            for name in s.lines().filter_map(|l| l.strip_prefix("MSG: ")) {
                order.push(name.to_owned());
                assert!(!definition(name).0.is_empty(), "{ty:?} uses undefined {name}");
            }
            // Every field type that names a message is among the appended definitions.
            for line in s.lines() {
                let t = line.split(' ').next().unwrap_or("").trim_end_matches("[]");
                if t.contains('/') && !line.starts_with("MSG: ") {
                    assert!(order.iter().any(|o| o == t), "{ty:?}: {t} not appended");
                }
            }
        }
    }

    #[test]
    fn twist_stamped_bytes() {
        let m = TwistStamped {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "a".into(),
            },
            twist: Twist {
                linear: Vector3 {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                angular: Vector3::default(),
            },
        };
        let b = encode(&m).unwrap();
        // header 4, stamp 8, string len 4 + "a\0" 2, pad to 8 (2), 6 doubles 48.
        assert_eq!(b.len(), 4 + 8 + 6 + 2 + 48);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(decode::<TwistStamped>(&b).unwrap(), m);
        assert!(decode::<TwistStamped>(&b[..20]).is_err());
        assert!(decode::<TwistStamped>(&[1, 0, 0, 0]).is_err());
    }

    #[test]
    fn marker_round_trips() {
        let mut m = Marker::new(
            Time::from_ns(5),
            "x",
            1,
            marker::LINE_LIST,
            0.01,
            ColorRgba::default(),
        );
        m.points.push(Vector3::from([1.0, 2.0, 3.0]));
        let a = MarkerArray { markers: vec![m] };
        assert_eq!(decode::<MarkerArray>(&encode(&a).unwrap()).unwrap(), a);
    }
}
