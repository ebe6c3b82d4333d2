//! The pure part of the bridge: NatNet datagrams in, Skein [`MocapFrame`]s out. No socket,
//! no clock, no Zenoh: every rule here is tested on exact values.
//!
//! - **Axes.** Motive streams in its own world frame, **Y up** by default (its streaming
//!   pane can switch to Z up). Skein's mocap world is **Z up**. With [`UpAxis::Y`] a pose is
//!   turned by +90 degrees about x: `(x, y, z)` becomes `(x, -z, y)`, and a quaternion
//!   `(qx, qy, qz, qw)` becomes `(qx, -qz, qy, qw)` (the same rotation applied to its vector
//!   part), so a body yawing about Motive's up axis yaws about Skein's z by the same angle
//!   and the frame stays right-handed. With [`UpAxis::Z`] poses pass through unchanged.
//! - **Quaternion order.** NatNet and Skein both put the scalar last: `(x, y, z, w)`.
//! - **Occlusion.** A body whose tracking-valid bit (params bit 0) is clear is published
//!   `occluded` with a zero position and the identity orientation (its numbers mean nothing).
//! - **Names.** NatNet frames carry streaming ids only; names come from Motive's MODELDEF
//!   (and `--body ID=NAME` overrides). A body whose id has no name is left out and counted.
//! - **Bad input.** A datagram that does not decode, a frame with a non-finite timestamp, a
//!   body with a non-finite pose or a quaternion whose norm is not about 1, a body listed
//!   twice: each is left out and counted ([`Counters`]); nothing panics.
//! - **Metadata.** Frame number: NatNet's wrapping `i32` read as `u32`. Timestamp: Motive's
//!   software timestamp (seconds since it started) in microseconds. Latency: camera
//!   mid-exposure to transmit, in the SERVERINFO clock's ticks, in microseconds (0 when the
//!   clock frequency is unknown or the ticks are absent).

use std::collections::BTreeMap;

use natnet::{Decoder, FrameOfData, Message, ModelDef, ParsePolicy, RigidBody, ServerInfo, Version};
use serde::Serialize;
use skein_protocol::codec::{MAX_BODIES, MAX_BODY_NAME};
use skein_protocol::{MocapBody, MocapFrame};

/// Which axis is up in the stream as Motive sends it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
pub enum UpAxis {
    /// Motive's default: Y up. Converted to Skein's Z up.
    #[default]
    Y,
    /// Motive's streaming set to Z up: passed through.
    Z,
}

/// A NatNet position (metres, Motive's frame) in Skein's Z-up mocap world.
pub fn position(up: UpAxis, p: [f32; 3]) -> [f64; 3] {
    let [x, y, z] = p.map(f64::from);
    match up {
        UpAxis::Y => [x, -z, y],
        UpAxis::Z => [x, y, z],
    }
}

/// A NatNet `(x, y, z, w)` quaternion in Skein's Z-up mocap world, still `(x, y, z, w)`.
pub fn quaternion(up: UpAxis, q: [f32; 4]) -> [f64; 4] {
    let [x, y, z, w] = q.map(f64::from);
    match up {
        UpAxis::Y => [x, -z, y, w],
        UpAxis::Z => [x, y, z, w],
    }
}

/// The inverse of [`position`]: a Skein Z-up position as Motive would stream it (f32, as
/// NatNet carries it). Test support: the fake Motive that follows simulated vehicles.
pub fn to_motive_position(up: UpAxis, p: [f64; 3]) -> [f32; 3] {
    let [x, y, z] = p;
    match up {
        UpAxis::Y => [x as f32, z as f32, -y as f32],
        UpAxis::Z => [x as f32, y as f32, z as f32],
    }
}

/// The inverse of [`quaternion`], as [`to_motive_position`] is of [`position`].
pub fn to_motive_quaternion(up: UpAxis, q: [f64; 4]) -> [f32; 4] {
    let [x, y, z, w] = q;
    match up {
        UpAxis::Y => [x as f32, z as f32, -y as f32, w as f32],
        UpAxis::Z => [x as f32, y as f32, z as f32, w as f32],
    }
}

/// Why a body sample was left out of a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum BadBody {
    Unknown(i32),
    NonFinite(i32),
    Norm(i32, f64),
    Duplicate(String),
}

impl std::fmt::Display for BadBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BadBody::Unknown(id) => write!(f, "rigid body id {id} has no name (not in MODELDEF, no --body)"),
            BadBody::NonFinite(id) => write!(f, "rigid body id {id}: non-finite pose"),
            BadBody::Norm(id, n) => write!(f, "rigid body id {id}: quaternion norm {n:.3}, not ~1"),
            BadBody::Duplicate(name) => write!(f, "body {name:?} twice in one frame"),
        }
    }
}

/// One NatNet rigid body as a Skein mocap body, or why not.
pub fn body(up: UpAxis, name: &str, rb: &RigidBody) -> Result<MocapBody, BadBody> {
    if !rb.tracking_valid() {
        return Ok(MocapBody {
            name: name.to_owned(),
            position: [0.0; 3],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            occluded: true,
        });
    }
    let p = position(up, rb.position);
    let q = quaternion(up, rb.orientation);
    if !p.iter().chain(q.iter()).all(|x| x.is_finite()) {
        return Err(BadBody::NonFinite(rb.id));
    }
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    // The sensing service refuses a whole frame with a quaternion outside 0.9..1.1; a
    // body that far off is left out here instead, and the rest is normalised (f32 noise).
    if !(0.95..=1.05).contains(&norm) {
        return Err(BadBody::Norm(rb.id, norm));
    }
    Ok(MocapBody {
        name: name.to_owned(),
        position: p,
        quaternion: q.map(|x| x / norm),
        occluded: false,
    })
}

/// What the bridge counted. Published as JSON on `mocap/status` and logged at exit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Datagrams received from the server.
    pub datagrams: u64,
    /// Datagrams from another host than the server (ignored).
    pub foreign: u64,
    /// Datagrams that did not decode as NatNet (truncated, garbage, unknown layout).
    pub malformed: u64,
    /// Well-formed NatNet messages that are neither frames nor model definitions.
    pub other_messages: u64,
    /// Frames of data decoded.
    pub frames: u64,
    /// Decoded frames refused whole (non-finite timestamp).
    pub bad_frames: u64,
    /// `MocapFrame`s published.
    pub published: u64,
    /// Body samples without a name (left out).
    pub unknown_bodies: u64,
    /// Body samples with a non-finite pose or a non-unit quaternion (left out).
    pub bad_poses: u64,
    /// Body samples listed twice in one frame, or past the frame's body limit (left out).
    pub duplicate_bodies: u64,
    /// Body samples not tracked (published occluded).
    pub occluded: u64,
    /// Model definitions received (names).
    pub model_defs: u64,
    /// Successful handshakes with the server.
    pub connects: u64,
}

/// What one datagram was.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A frame to publish, and the bodies left out of it.
    Frame(MocapFrame, Vec<BadBody>),
    /// A frame refused whole.
    BadFrame(String),
    /// New names from a model definition.
    Names(usize),
    /// Not a frame (SERVERINFO, a response, a message string): ignored.
    Other(u16),
    /// Did not decode.
    Malformed(String),
}

/// Datagrams to frames, for one server session: its protocol version, clock and names.
#[derive(Debug, Clone)]
pub struct Mapper {
    up: UpAxis,
    decoder: Decoder,
    clock_hz: u64,
    /// Names from the MODELDEF.
    model: BTreeMap<i32, String>,
    /// `--body ID=NAME`: wins over the MODELDEF.
    overrides: BTreeMap<i32, String>,
    pub counters: Counters,
}

impl Mapper {
    /// `overrides` must hold valid names ([`check_name`]).
    pub fn new(
        up: UpAxis,
        version: Version,
        clock_hz: u64,
        overrides: BTreeMap<i32, String>,
    ) -> Result<Mapper, String> {
        let decoder = Decoder::new(version)
            .map_err(|e| format!("NatNet {version}: {e}"))?
            // Motive may append fields this decoder does not know; keep what it does know.
            .with_policy(ParsePolicy::Compatible);
        Ok(Mapper {
            up,
            decoder,
            clock_hz,
            model: BTreeMap::new(),
            overrides,
            counters: Counters::default(),
        })
    }

    /// A mapper for the server that answered the handshake.
    pub fn for_server(
        up: UpAxis,
        info: &ServerInfo,
        overrides: BTreeMap<i32, String>,
    ) -> Result<Mapper, String> {
        Mapper::new(
            up,
            info.protocol_version,
            info.high_res_clock_frequency,
            overrides,
        )
    }

    /// Keep the counters of an earlier session (a reconnect).
    pub fn with_counters(mut self, c: Counters) -> Mapper {
        self.counters = c;
        self
    }

    pub fn version(&self) -> Version {
        self.decoder.version()
    }

    /// The names in use: id -> name.
    pub fn names(&self) -> BTreeMap<i32, String> {
        let mut n = self.model.clone();
        n.extend(self.overrides.iter().map(|(k, v)| (*k, v.clone())));
        n
    }

    pub fn name_of(&self, id: i32) -> Option<&str> {
        self.overrides
            .get(&id)
            .or_else(|| self.model.get(&id))
            .map(String::as_str)
    }

    /// Take the rigid-body names of a model definition (names Skein cannot carry are
    /// skipped). Returns how many were taken.
    pub fn set_model(&mut self, model: &ModelDef) -> usize {
        self.counters.model_defs += 1;
        self.model = model
            .rigid_bodies()
            .filter(|(name, _)| check_name(name).is_ok())
            .map(|(name, id)| (id, name.to_owned()))
            .collect();
        self.model.len()
    }

    /// One datagram from the server.
    pub fn datagram(&mut self, bytes: &[u8]) -> Outcome {
        self.counters.datagrams += 1;
        let decoded = match self.decoder.parse(bytes) {
            Ok(d) => d,
            Err(e) => {
                self.counters.malformed += 1;
                return Outcome::Malformed(e.to_string());
            }
        };
        match decoded.message() {
            Message::FrameOfData(f) => {
                self.counters.frames += 1;
                match self.frame(f) {
                    Ok((frame, bad)) => Outcome::Frame(frame, bad),
                    Err(e) => {
                        self.counters.bad_frames += 1;
                        Outcome::BadFrame(e)
                    }
                }
            }
            Message::ModelDef(m) => Outcome::Names(self.set_model(m)),
            Message::ServerInfo(_) => {
                self.counters.other_messages += 1;
                Outcome::Other(natnet::NAT_SERVERINFO)
            }
            Message::Other { id, .. } => {
                self.counters.other_messages += 1;
                Outcome::Other(*id)
            }
            _ => {
                self.counters.other_messages += 1;
                Outcome::Other(u16::MAX)
            }
        }
    }

    /// One decoded frame as a `MocapFrame`, and the bodies left out of it.
    pub fn frame(&mut self, f: &FrameOfData) -> Result<(MocapFrame, Vec<BadBody>), String> {
        let t = f.timing.timestamp;
        if !(0.0..=1e12).contains(&t) {
            return Err(format!("frame {}: timestamp {t}", f.frame_number));
        }
        let mut bodies: Vec<MocapBody> = Vec::with_capacity(f.rigid_bodies.len());
        let mut bad = Vec::new();
        for rb in &f.rigid_bodies {
            let Some(name) = self.name_of(rb.id).map(str::to_owned) else {
                self.counters.unknown_bodies += 1;
                bad.push(BadBody::Unknown(rb.id));
                continue;
            };
            if bodies.len() >= MAX_BODIES || bodies.iter().any(|b| b.name == name) {
                self.counters.duplicate_bodies += 1;
                bad.push(BadBody::Duplicate(name));
                continue;
            }
            match body(self.up, &name, rb) {
                Ok(b) => {
                    if b.occluded {
                        self.counters.occluded += 1;
                    }
                    bodies.push(b);
                }
                Err(e) => {
                    self.counters.bad_poses += 1;
                    bad.push(e);
                }
            }
        }
        let timing = &f.timing;
        let latency_us = if self.clock_hz > 0 && timing.camera_mid_exposure > 0 {
            let ticks = timing.transmit.saturating_sub(timing.camera_mid_exposure);
            let us = ticks as f64 * 1e6 / self.clock_hz as f64;
            us.min(f64::from(u32::MAX)) as u32
        } else {
            0
        };
        Ok((
            MocapFrame {
                frame_number: u64::from(f.frame_number as u32),
                timestamp_us: (t * 1e6).round() as u64,
                latency_us,
                bodies,
            },
            bad,
        ))
    }
}

/// A body name Skein can carry (the protocol's limits).
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_BODY_NAME {
        return Err(format!("body name {name:?}: 1..={MAX_BODY_NAME} bytes"));
    }
    Ok(())
}

/// `ID=NAME` (a `--body` flag).
pub fn parse_body(s: &str) -> Result<(i32, String), String> {
    let (id, name) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected ID=NAME, e.g. 1=cf1"))?;
    let id: i32 = id
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: the id must be an integer (Motive's streaming id)"))?;
    let name = name.trim().to_owned();
    check_name(&name)?;
    Ok((id, name))
}

/// Logs the first few, then every 1000th: garbage must not flood the log.
#[derive(Debug, Default)]
pub struct LogGate(u64);

impl LogGate {
    pub fn should_log(&mut self) -> bool {
        self.0 += 1;
        self.0 <= 5 || self.0.is_multiple_of(1000)
    }
    pub fn count(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use natnet::{DataSet, PlannedBody, RigidBodyDef, SyntheticServer};

    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        // v' = v + 2 w (u x v) + 2 u x (u x v), q = (u, w)
        let [x, y, z, w] = q;
        let u = [x, y, z];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v).map(|c| 2.0 * c);
        let ut = cross(u, t);
        [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    /// Motive Y up -> Skein Z up as a matrix: columns are where x, y, z go.
    fn y_to_z(v: [f64; 3]) -> [f64; 3] {
        [v[0], -v[2], v[1]]
    }

    #[test]
    fn to_motive_undoes_the_conversion() {
        for up in [UpAxis::Y, UpAxis::Z] {
            let p = [0.5f32, -1.25, 2.0];
            let q = [0.1f32, -0.7, 0.7, 0.1];
            let skein_p = position(up, p);
            let skein_q = quaternion(up, q);
            assert_eq!(to_motive_position(up, skein_p), p, "{up:?}");
            assert_eq!(to_motive_quaternion(up, skein_q), q, "{up:?}");
        }
    }

    #[test]
    fn y_up_positions_turn_about_x_and_z_up_passes_through() {
        // A body 1.2 m above Motive's floor, 0.5 m along Motive's +x and 0.3 m along +z.
        assert_eq!(
            position(UpAxis::Y, [0.5, 1.2, 0.3]),
            [0.5, -0.3, 1.2].map(|x: f64| x as f32 as f64)
        );
        assert_eq!(
            position(UpAxis::Z, [0.5, 1.2, 0.3]),
            [0.5f32 as f64, 1.2f32 as f64, 0.3f32 as f64]
        );
        // Right-handed: x cross y = z survives the turn.
        let (x, y, z) = (
            y_to_z([1.0, 0.0, 0.0]),
            y_to_z([0.0, 1.0, 0.0]),
            y_to_z([0.0, 0.0, 1.0]),
        );
        assert_eq!(x, [1.0, 0.0, 0.0]);
        assert_eq!(y, [0.0, 0.0, 1.0], "Motive's up is Skein's up");
        assert_eq!(z, [0.0, -1.0, 0.0]);
    }

    #[test]
    fn a_yaw_about_motives_up_axis_is_the_same_yaw_about_z() {
        let th = 0.7f64;
        // Yaw th about Motive's Y (up) axis, scalar last.
        let q_motive = [0.0, (th / 2.0).sin(), 0.0, (th / 2.0).cos()].map(|x| x as f32);
        let q = quaternion(UpAxis::Y, q_motive);
        assert!(
            close(&q, &[0.0, 0.0, (th / 2.0).sin(), (th / 2.0).cos()]),
            "{q:?}"
        );
        let yaw = (2.0 * (q[3] * q[2] + q[0] * q[1])).atan2(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]));
        assert!((yaw - th).abs() < 1e-6, "yaw {yaw}");
    }

    #[test]
    fn converting_then_rotating_equals_rotating_then_converting() {
        // An arbitrary attitude (roll, pitch and yaw mixed), normalised.
        let raw = [0.3f64, -0.5, 0.2, 0.78];
        let n = raw.iter().map(|x| x * x).sum::<f64>().sqrt();
        let qm = raw.map(|x| (x / n) as f32);
        let qm64 = qm.map(f64::from);
        let qz = quaternion(UpAxis::Y, qm);
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, -0.4, 0.9]] {
            let motive_then_convert = y_to_z(rotate(qm64, v));
            let convert_then_rotate = rotate(qz, y_to_z(v));
            assert!(close(&motive_then_convert, &convert_then_rotate), "{v:?}");
        }
        assert_eq!(
            quaternion(UpAxis::Z, qm),
            qm64,
            "z up: untouched, (x, y, z, w) kept"
        );
    }

    #[test]
    fn quaternion_order_is_scalar_last_on_both_sides() {
        // 90 degrees about Motive's x axis: (sin 45, 0, 0, cos 45) in (x, y, z, w).
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let rb = RigidBody {
            id: 1,
            position: [0.0; 3],
            orientation: [s, 0.0, 0.0, s],
            mean_marker_error: 0.0,
            params: 1,
        };
        let b = body(UpAxis::Z, "cf1", &rb).unwrap();
        assert!(
            close(&b.quaternion, &[s as f64, 0.0, 0.0, s as f64]),
            "{:?}",
            b.quaternion
        );
        // x stays x under the Y-up turn.
        let b = body(UpAxis::Y, "cf1", &rb).unwrap();
        assert!(
            close(&b.quaternion, &[s as f64, 0.0, 0.0, s as f64]),
            "{:?}",
            b.quaternion
        );
    }

    #[test]
    fn an_untracked_body_is_occluded_and_bad_poses_are_refused() {
        let mut rb = RigidBody {
            id: 4,
            position: [9.0, 9.0, 9.0],
            orientation: [0.5, 0.5, 0.5, 0.5],
            mean_marker_error: 0.0,
            params: 0,
        };
        let b = body(UpAxis::Y, "cf4", &rb).unwrap();
        assert!(b.occluded);
        assert_eq!((b.position, b.quaternion), ([0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        rb.params = 1;
        assert!(!body(UpAxis::Y, "cf4", &rb).unwrap().occluded);
        rb.position[1] = f32::NAN;
        assert_eq!(body(UpAxis::Y, "cf4", &rb), Err(BadBody::NonFinite(4)));
        rb.position[1] = 1.0;
        rb.orientation = [0.0, 0.0, 0.0, f32::INFINITY];
        assert_eq!(body(UpAxis::Y, "cf4", &rb), Err(BadBody::NonFinite(4)));
        rb.orientation = [0.0, 0.0, 0.0, 0.5];
        assert!(matches!(body(UpAxis::Y, "cf4", &rb), Err(BadBody::Norm(4, _))));
        // An untracked body's NaNs mean nothing: still just occluded.
        rb.params = 0;
        rb.position = [f32::NAN; 3];
        assert!(body(UpAxis::Y, "cf4", &rb).unwrap().occluded);
    }

    fn model(names: &[(i32, &str)]) -> ModelDef {
        ModelDef {
            datasets: names
                .iter()
                .map(|&(id, name)| {
                    DataSet::RigidBody(RigidBodyDef {
                        name: name.into(),
                        id,
                        parent_id: -1,
                        offset: [0.0; 3],
                        tail: vec![0, 0, 0, 0],
                    })
                })
                .collect(),
        }
    }

    #[test]
    fn real_datagrams_map_to_a_frame_with_names_metadata_and_counters() {
        let server = SyntheticServer::new(Version::V4_1, 10_000_000);
        let mut m = Mapper::new(
            UpAxis::Y,
            Version::V4_1,
            10_000_000,
            BTreeMap::from([(3, "wand".into())]),
        )
        .unwrap();
        let md = server
            .model_def_datagram(&model(&[(1, "cf1"), (2, "cf2")]))
            .unwrap();
        assert_eq!(m.datagram(&md), Outcome::Names(2));
        let mut f = server.frame(
            41,
            12.5,
            &[
                PlannedBody::tracked(1, [0.5, 1.2, 0.3], [0.0, 0.0, 0.0, 1.0]),
                PlannedBody::dropout(2),
                PlannedBody::tracked(3, [0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 1.0]),
                PlannedBody::tracked(9, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
                PlannedBody::tracked(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
            ],
        );
        // 4.5 ms from mid-exposure to transmit.
        f.timing.transmit = f.timing.camera_mid_exposure + 45_000;
        let Outcome::Frame(frame, bad) = m.datagram(&f.to_datagram(Version::V4_1).unwrap()) else {
            panic!("a frame")
        };
        assert_eq!(frame.frame_number, 41);
        assert_eq!(frame.timestamp_us, 12_500_000);
        assert_eq!(frame.latency_us, 4500);
        let names: Vec<&str> = frame.bodies.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["cf1", "cf2", "wand"]);
        assert_eq!(frame.bodies[0].position, position(UpAxis::Y, [0.5, 1.2, 0.3]));
        assert!(frame.bodies[1].occluded);
        assert_eq!(bad, [BadBody::Unknown(9), BadBody::Duplicate("cf1".into())]);
        let c = m.counters;
        assert_eq!((c.datagrams, c.frames, c.model_defs), (2, 1, 1));
        assert_eq!(
            (c.unknown_bodies, c.duplicate_bodies, c.occluded, c.bad_poses),
            (1, 1, 1, 0)
        );
        // What the bridge publishes passes the sensing service's own checks.
        let bytes = skein_protocol::encode(&frame);
        assert_eq!(skein_protocol::decode::<MocapFrame>(&bytes).unwrap(), frame);
    }

    #[test]
    fn garbage_truncation_and_a_nan_timestamp_are_counted_never_a_panic() {
        let server = SyntheticServer::new(Version::V4_1, 10_000_000);
        let mut m = Mapper::new(UpAxis::Y, Version::V4_1, 0, BTreeMap::from([(1, "cf1".into())])).unwrap();
        let good = server
            .datagram(7, 1.0, &[PlannedBody::tracked(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0])])
            .unwrap();
        for cut in 0..good.len() {
            let o = m.datagram(&good[..cut]);
            assert!(
                matches!(
                    o,
                    Outcome::Malformed(_) | Outcome::Frame(..) | Outcome::BadFrame(_)
                ),
                "cut {cut}: {o:?}"
            );
        }
        assert!(matches!(m.datagram(&[0xff; 3]), Outcome::Malformed(_)));
        // Frame-of-data id, then nonsense.
        let mut junk = vec![7u8, 0, 200, 0];
        junk.extend((0..200u32).map(|i| (i.wrapping_mul(151) % 251) as u8));
        let o = m.datagram(&junk);
        assert!(
            matches!(
                o,
                Outcome::Malformed(_) | Outcome::Frame(..) | Outcome::BadFrame(_)
            ),
            "{o:?}"
        );
        let before = m.counters;
        let mut f = server.frame(8, 1.0, &[PlannedBody::tracked(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0])]);
        f.timing.timestamp = f64::NAN;
        assert!(matches!(
            m.datagram(&f.to_datagram(Version::V4_1).unwrap()),
            Outcome::BadFrame(_)
        ));
        let nan = server
            .datagram(
                9,
                1.0,
                &[PlannedBody::tracked(
                    1,
                    [f32::NAN, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                )],
            )
            .unwrap();
        let Outcome::Frame(frame, bad) = m.datagram(&nan) else {
            panic!()
        };
        assert!(frame.bodies.is_empty());
        assert_eq!(bad, [BadBody::NonFinite(1)]);
        assert!(m.counters.malformed >= 2);
        assert_eq!(m.counters.bad_frames - before.bad_frames, 1);
        assert_eq!(m.counters.bad_poses - before.bad_poses, 1);
        // Without a clock frequency there is no latency.
        let Outcome::Frame(frame, _) = m.datagram(&good) else {
            panic!()
        };
        assert_eq!((frame.frame_number, frame.latency_us), (7, 0));
    }

    #[test]
    fn body_flags_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_body("1=cf1"), Ok((1, "cf1".into())));
        assert_eq!(parse_body(" 12 = cf12 "), Ok((12, "cf12".into())));
        assert!(parse_body("cf1").is_err());
        assert!(parse_body("x=cf1").is_err());
        assert!(parse_body("1=").is_err());
        assert!(parse_body(&format!("1={}", "a".repeat(65))).is_err());
    }

    #[test]
    fn negative_frame_numbers_wrap_as_u32() {
        let server = SyntheticServer::new(Version::V4_1, 0);
        let mut m = Mapper::new(UpAxis::Z, Version::V4_1, 0, BTreeMap::new()).unwrap();
        let f = server.frame(-1, 0.0, &[]);
        let (frame, _) = m.frame(&f).unwrap();
        assert_eq!(frame.frame_number, u64::from(u32::MAX));
    }
}
