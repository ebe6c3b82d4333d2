//! Encoding and checked decoding. `decode` never panics, whatever the bytes.

use std::collections::BTreeSet;
use std::fmt;

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::msg::*;
use crate::PROTOCOL_VERSION;

/// No Skein message is anywhere near this; larger payloads are refused before decoding.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;
/// Most neighbours a single measurement may list.
pub const MAX_NEIGHBORS: usize = 1024;
/// Largest coordinate magnitude accepted (metres, m/s): anything beyond is a fault.
pub const MAX_MAGNITUDE: f64 = 1.0e4;

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    TooLarge(usize),
    Malformed(String),
    WrongVersion(u16),
    TrailingBytes(usize),
    Invalid(String),
}

impl DecodeError {
    /// Short stable name, for counters and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            DecodeError::TooLarge(_) | DecodeError::Malformed(_) | DecodeError::TrailingBytes(_) => {
                "malformed"
            }
            DecodeError::WrongVersion(_) => "version",
            DecodeError::Invalid(_) => "invalid",
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::TooLarge(n) => {
                write!(f, "payload of {n} bytes exceeds {MAX_MESSAGE_BYTES}")
            }
            DecodeError::Malformed(e) => write!(f, "malformed payload: {e}"),
            DecodeError::WrongVersion(v) => {
                write!(f, "protocol version {v}, expected {PROTOCOL_VERSION}")
            }
            DecodeError::TrailingBytes(n) => write!(f, "{n} unexpected trailing bytes"),
            DecodeError::Invalid(e) => write!(f, "invalid message: {e}"),
        }
    }
}

impl std::error::Error for DecodeError {}

/// Semantic checks a message must pass after it decoded.
pub trait Validate {
    fn validate(&self) -> Result<(), String>;
}

pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // Serialise into this thread's scratch buffer, then copy out once, exactly sized:
    // growing a fresh Vec byte by byte cost a reallocation every few fields (about a
    // seventh of an in-process mission's time).
    thread_local! {
        static SCRATCH: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    SCRATCH.with(|b| {
        let mut buf = b.take();
        encode_into(msg, &mut buf);
        let out = buf.clone();
        b.replace(buf);
        out
    })
}

/// Encode into a reusable buffer (no allocation once the buffer has grown).
pub fn encode_into<T: Serialize>(msg: &T, buf: &mut Vec<u8>) {
    buf.clear();
    // Serialising our own plain structs into a Vec cannot fail.
    let out = postcard::to_extend(&(PROTOCOL_VERSION, msg), std::mem::take(buf))
        .expect("postcard encoding of a Skein message");
    *buf = out;
}

pub fn decode<T: DeserializeOwned + Validate>(bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let (version, rest): (u16, &[u8]) =
        postcard::take_from_bytes(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::WrongVersion(version));
    }
    let (msg, rest): (T, &[u8]) =
        postcard::take_from_bytes(rest).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes(rest.len()));
    }
    msg.validate().map_err(DecodeError::Invalid)?;
    Ok(msg)
}

fn check_vec(name: &str, v: &[f64; 3]) -> Result<(), String> {
    for x in v {
        if !x.is_finite() {
            return Err(format!("{name} has a non-finite component"));
        }
        if x.abs() > MAX_MAGNITUDE {
            return Err(format!("{name} component {x} exceeds {MAX_MAGNITUDE}"));
        }
    }
    Ok(())
}

impl Validate for Sensing {
    fn validate(&self) -> Result<(), String> {
        if self.neighbors.len() > MAX_NEIGHBORS {
            return Err(format!(
                "{} neighbours exceeds {MAX_NEIGHBORS}",
                self.neighbors.len()
            ));
        }
        let d = &self.directive;
        if !(d.scale.is_finite() && (0.01..=100.0).contains(&d.scale)) {
            return Err(format!("directive scale {} is not in [0.01, 100]", d.scale));
        }
        if let Some(g) = &d.goal {
            check_vec("goal", g)?;
        }
        check_vec("directive velocity", &d.velocity)?;
        for m in &self.neighbors {
            if m.id == self.agent {
                return Err(format!("agent {} listed as its own neighbour", m.id));
            }
            check_vec("relative position", &m.rel)?;
        }
        // Duplicates. This runs on every measurement, in the control step. The world
        // lists graph neighbours in increasing id order, which proves there are none
        // without allocating; any other order (vehicles added for avoidance come after the
        // graph's neighbours) is sorted first.
        // Up to 64 ids are sorted on the stack (no allocation in the control step).
        if !self.neighbors.windows(2).all(|w| w[0].id < w[1].id) {
            let mut stack = [0u32; 64];
            let mut heap = Vec::new();
            let ids: &mut [u32] = if self.neighbors.len() <= stack.len() {
                let ids = &mut stack[..self.neighbors.len()];
                for (id, m) in ids.iter_mut().zip(&self.neighbors) {
                    *id = m.id;
                }
                ids
            } else {
                heap.extend(self.neighbors.iter().map(|m| m.id));
                &mut heap
            };
            ids.sort_unstable();
            if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
                return Err(format!("neighbour {} listed twice", w[0]));
            }
        }
        Ok(())
    }
}

impl Validate for CmdVel {
    fn validate(&self) -> Result<(), String> {
        check_vec("velocity", &self.vel)
    }
}

impl Validate for OperatorCmd {
    fn validate(&self) -> Result<(), String> {
        let OperatorAction::Maneuver(m) = &self.action else {
            return Ok(());
        };
        let within = |name: &str, v: f64, lo: f64, hi: f64| -> Result<(), String> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!("{} {name} {v} is not in [{lo}, {hi}]", m.name()))
            }
        };
        match *m {
            LiveManeuver::Translate { by, speed } => {
                check_vec("translate by", &by)?;
                let d = (by[0] * by[0] + by[1] * by[1] + by[2] * by[2]).sqrt();
                within("distance", d, 0.0, 100.0)?;
                within("speed", speed, 1e-3, 5.0)
            }
            LiveManeuver::Rotate {
                angle_deg,
                rate_deg_s,
            } => {
                within("angle_deg", angle_deg, -3600.0, 3600.0)?;
                within("rate_deg_s", rate_deg_s, 1e-3, 360.0)
            }
            LiveManeuver::Scale { factor, rate } => {
                within("factor", factor, 0.1, 10.0)?;
                within("rate", rate, 1e-3, 10.0)
            }
            LiveManeuver::Reshape { formation } => within("formation", formation as f64, 0.0, 1023.0),
        }
    }
}

impl Validate for WorldState {
    fn validate(&self) -> Result<(), String> {
        if self.formation_error.is_nan() || self.formation_error < 0.0 {
            return Err(format!(
                "formation error {} is not a distance ratio",
                self.formation_error
            ));
        }
        for v in &self.vehicles {
            if !v.yaw.is_finite() {
                return Err(format!("vehicle {} has a non-finite yaw", v.id));
            }
            check_vec("position", &v.pos)?;
            check_vec("velocity", &v.vel)?;
        }
        for p in &self.commanded {
            check_vec("commanded point", p)?;
        }
        Ok(())
    }
}

/// Most bodies one mocap frame may carry, and the longest body name.
pub const MAX_BODIES: usize = 1024;
pub const MAX_BODY_NAME: usize = 64;

impl Validate for MocapFrame {
    fn validate(&self) -> Result<(), String> {
        if self.bodies.len() > MAX_BODIES {
            return Err(format!("{} bodies exceeds {MAX_BODIES}", self.bodies.len()));
        }
        let mut names = BTreeSet::new();
        for b in &self.bodies {
            if b.name.is_empty() || b.name.len() > MAX_BODY_NAME {
                return Err(format!(
                    "body name of {} bytes (1..={MAX_BODY_NAME})",
                    b.name.len()
                ));
            }
            if !names.insert(b.name.as_str()) {
                return Err(format!("body {:?} listed twice", b.name));
            }
            // An occluded body's numbers mean nothing (Vicon sends zeros); don't judge them.
            if b.occluded {
                continue;
            }
            check_vec("body position", &b.position)?;
            let q = &b.quaternion;
            if !q.iter().all(|x| x.is_finite()) {
                return Err(format!("body {:?} quaternion has a non-finite component", b.name));
            }
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(0.9..=1.1).contains(&norm) {
                return Err(format!("body {:?} quaternion has norm {norm:.3}, not ~1", b.name));
            }
        }
        Ok(())
    }
}

impl Validate for SimTick {
    fn validate(&self) -> Result<(), String> {
        if self.resend.len() > MAX_NEIGHBORS {
            return Err(format!(
                "{} agents to resend exceeds {MAX_NEIGHBORS}",
                self.resend.len()
            ));
        }
        Ok(())
    }
}

impl Validate for SensingTick {
    fn validate(&self) -> Result<(), String> {
        if self.measured.len() > MAX_NEIGHBORS {
            return Err(format!("{} agents exceeds {MAX_NEIGHBORS}", self.measured.len()));
        }
        Ok(())
    }
}

impl Validate for SensingStatus {
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

impl Validate for AgentStatus {
    fn validate(&self) -> Result<(), String> {
        // Found by the decode_agent_status fuzz target: a NaN here used to pass.
        let b = self.blocked_for_s;
        if !(b.is_finite() && (0.0..=MAX_MAGNITUDE * 1e3).contains(&b)) {
            return Err(format!("blocked_for_s {b} is not a duration"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-process mode hands a measurement over in memory and checks it with
    /// `Validate` alone (skein_agent's `Intake::accept_sensing`). That is the same test
    /// as decoding its bytes only if no valid measurement can exceed the size limit, nor
    /// change on the way: the largest valid one (most neighbours, the widest ids and
    /// sequence numbers, every optional field present) fits, and comes back equal.
    #[test]
    fn every_valid_measurement_fits_the_size_limit_and_comes_back_unchanged() {
        let s = Sensing {
            agent: u32::MAX,
            seq: u64::MAX,
            stamp_ns: u64::MAX,
            neighbors: (0..MAX_NEIGHBORS as u32)
                .map(|i| Measurement {
                    id: u32::MAX - 1 - i,
                    rel: [-MAX_MAGNITUDE, f64::MIN_POSITIVE / 3.0, -0.0],
                })
                .collect(),
            directive: Directive {
                formation: u32::MAX,
                scale: 100.0,
                goal: Some([MAX_MAGNITUDE, -1e-300, 0.1]),
                velocity: [0.3, -0.0, 1e-310],
            },
        };
        s.validate().unwrap();
        let bytes = encode(&s);
        assert!(bytes.len() <= MAX_MESSAGE_BYTES, "{} bytes", bytes.len());
        let back: Sensing = decode(&bytes).unwrap();
        assert_eq!(back, s);
        // Bit for bit, -0.0 and subnormals included (PartialEq alone would call -0.0 = 0.0).
        for (a, b) in back.neighbors.iter().zip(&s.neighbors) {
            assert_eq!(a.rel.map(f64::to_bits), b.rel.map(f64::to_bits));
        }
        assert_eq!(
            back.directive.velocity.map(f64::to_bits),
            s.directive.velocity.map(f64::to_bits)
        );
    }

    fn sensing() -> Sensing {
        Sensing {
            directive: Default::default(),
            agent: 2,
            seq: 10,
            stamp_ns: 5,
            neighbors: vec![
                Measurement {
                    id: 0,
                    rel: [1.0, 2.0, 3.0],
                },
                Measurement { id: 1, rel: [0.0; 3] },
            ],
        }
    }

    #[test]
    fn live_maneuvers_round_trip_and_bad_values_are_refused() {
        let cmd = |m: LiveManeuver| OperatorCmd {
            seq: 9,
            action: OperatorAction::Maneuver(m),
        };
        for m in [
            LiveManeuver::Translate {
                by: [1.0, -2.0, 0.5],
                speed: 0.3,
            },
            LiveManeuver::Rotate {
                angle_deg: -90.0,
                rate_deg_s: 10.0,
            },
            LiveManeuver::Scale {
                factor: 1.5,
                rate: 0.1,
            },
            LiveManeuver::Reshape { formation: 2 },
        ] {
            let c = cmd(m);
            assert_eq!(decode::<OperatorCmd>(&encode(&c)).unwrap(), c);
        }
        for (m, why) in [
            (
                LiveManeuver::Translate {
                    by: [f64::NAN, 0.0, 0.0],
                    speed: 0.3,
                },
                "non-finite",
            ),
            (
                LiveManeuver::Translate {
                    by: [1.0, 0.0, 0.0],
                    speed: 50.0,
                },
                "translate speed 50 is not in [0.001, 5]",
            ),
            (
                LiveManeuver::Translate {
                    by: [1000.0, 0.0, 0.0],
                    speed: 0.3,
                },
                "translate distance 1000 is not in [0, 100]",
            ),
            (
                LiveManeuver::Rotate {
                    angle_deg: 10.0,
                    rate_deg_s: 0.0,
                },
                "rotate rate_deg_s 0 is not in",
            ),
            (
                LiveManeuver::Scale {
                    factor: 0.0,
                    rate: 0.1,
                },
                "scale factor 0 is not in [0.1, 10]",
            ),
            (
                LiveManeuver::Scale {
                    factor: 2.0,
                    rate: f64::INFINITY,
                },
                "scale rate inf is not in",
            ),
            (
                LiveManeuver::Reshape { formation: 5000 },
                "reshape formation 5000",
            ),
        ] {
            match decode::<OperatorCmd>(&encode(&cmd(m))) {
                Err(DecodeError::Invalid(e)) => assert!(e.contains(why), "{e} (expected {why})"),
                other => panic!("{m:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_grounded_vehicle_round_trips_and_a_huge_reason_is_refused() {
        let g = crate::RadioGrounded {
            origin: u64::MAX,
            agent: 4,
            reason: "agent-silent".into(),
        };
        assert_eq!(decode::<crate::RadioGrounded>(&encode(&g)).unwrap(), g);
        let long = crate::RadioGrounded {
            reason: "x".repeat(crate::MAX_REASON + 1),
            ..g.clone()
        };
        assert!(matches!(
            decode::<crate::RadioGrounded>(&encode(&long)),
            Err(DecodeError::Invalid(_))
        ));
        let bytes = encode(&g);
        for cut in 0..bytes.len() {
            assert!(
                decode::<crate::RadioGrounded>(&bytes[..cut]).is_err(),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn round_trip() {
        let s = sensing();
        assert_eq!(decode::<Sensing>(&encode(&s)).unwrap(), s);
        let mut buf = Vec::new();
        encode_into(&s, &mut buf);
        assert_eq!(buf, encode(&s));
    }

    #[test]
    fn duplicate_neighbours_are_invalid_in_any_order() {
        let with_ids = |ids: &[u32]| Sensing {
            directive: Default::default(),
            neighbors: ids.iter().map(|&id| Measurement { id, rel: [1.0; 3] }).collect(),
            ..sensing()
        };
        for ids in [&[0u32, 1, 3][..], &[3, 0, 1], &[5, 1, 4, 0]] {
            assert!(decode::<Sensing>(&encode(&with_ids(ids))).is_ok(), "{ids:?}");
        }
        for ids in [&[0u32, 1, 1][..], &[3, 1, 3], &[4, 0, 1, 5, 0]] {
            match decode::<Sensing>(&encode(&with_ids(ids))) {
                Err(DecodeError::Invalid(e)) => assert!(e.contains("listed twice"), "{ids:?}: {e}"),
                other => panic!("{ids:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn rejects_bad_bytes() {
        let good = encode(&sensing());
        assert!(matches!(decode::<Sensing>(&[]), Err(DecodeError::Malformed(_))));
        assert!(matches!(
            decode::<Sensing>(&good[..good.len() - 3]),
            Err(DecodeError::Malformed(_))
        ));
        let mut trailing = good.clone();
        trailing.push(0);
        assert_eq!(decode::<Sensing>(&trailing), Err(DecodeError::TrailingBytes(1)));
        let other = postcard::to_allocvec(&(PROTOCOL_VERSION + 1, sensing())).unwrap();
        assert_eq!(
            decode::<Sensing>(&other),
            Err(DecodeError::WrongVersion(PROTOCOL_VERSION + 1))
        );
        assert!(matches!(
            decode::<Sensing>(&vec![0u8; MAX_MESSAGE_BYTES + 1]),
            Err(DecodeError::TooLarge(_))
        ));
        // Every single-byte garbage payload and every truncation decodes to an error, not a panic.
        for b in 0..=255u8 {
            assert!(decode::<Sensing>(&[b; 7]).is_err(), "[{b}; 7] decoded");
        }
        for cut in 0..good.len() {
            assert!(decode::<Sensing>(&good[..cut]).is_err());
        }
    }

    #[test]
    fn rejects_bad_values() {
        for bad in [f64::NAN, f64::INFINITY, 1e9] {
            let mut s = sensing();
            s.neighbors[0].rel[1] = bad;
            assert!(
                matches!(decode::<Sensing>(&encode(&s)), Err(DecodeError::Invalid(_))),
                "{bad}"
            );
        }
        let mut s = sensing();
        s.neighbors[1].id = 0;
        assert!(matches!(
            decode::<Sensing>(&encode(&s)),
            Err(DecodeError::Invalid(_))
        ));
        let mut s = sensing();
        s.neighbors[1].id = 2;
        assert!(matches!(
            decode::<Sensing>(&encode(&s)),
            Err(DecodeError::Invalid(_))
        ));
        let c = CmdVel {
            agent: 1,
            seq: 1,
            stamp_ns: 0,
            vel: [0.0, f64::NAN, 0.0],
            flags: 0,
        };
        assert!(decode::<CmdVel>(&encode(&c)).is_err());
        let st = AgentStatus {
            blocked_for_s: f64::NAN,
            ..Default::default()
        };
        assert!(decode::<AgentStatus>(&encode(&st)).is_err());
    }

    fn frame() -> MocapFrame {
        MocapFrame {
            frame_number: 7,
            timestamp_us: 70_000,
            latency_us: 4000,
            bodies: vec![
                MocapBody {
                    name: "cf1".into(),
                    position: [0.1, 0.2, 0.7],
                    quaternion: [0.0, 0.0, 0.0, 1.0],
                    occluded: false,
                },
                MocapBody {
                    name: "cf2".into(),
                    position: [0.0; 3],
                    quaternion: [0.0; 4],
                    occluded: true,
                },
            ],
        }
    }

    #[test]
    fn mocap_frames_round_trip_and_are_checked() {
        let f = frame();
        assert_eq!(
            decode::<MocapFrame>(&encode(&f)).unwrap(),
            f,
            "occluded zeros are fine"
        );
        let mut bad = frame();
        bad.bodies[0].quaternion = [0.0, 0.0, 0.0, 2.0];
        assert!(matches!(
            decode::<MocapFrame>(&encode(&bad)),
            Err(DecodeError::Invalid(_))
        ));
        let mut bad = frame();
        bad.bodies[0].position[2] = f64::NAN;
        assert!(matches!(
            decode::<MocapFrame>(&encode(&bad)),
            Err(DecodeError::Invalid(_))
        ));
        let mut bad = frame();
        bad.bodies[1].name = "cf1".into();
        assert!(matches!(
            decode::<MocapFrame>(&encode(&bad)),
            Err(DecodeError::Invalid(_))
        ));
        let mut bad = frame();
        bad.bodies[1].name = String::new();
        assert!(matches!(
            decode::<MocapFrame>(&encode(&bad)),
            Err(DecodeError::Invalid(_))
        ));
        let good = encode(&f);
        for cut in 0..good.len() {
            assert!(decode::<MocapFrame>(&good[..cut]).is_err());
        }
    }
}
