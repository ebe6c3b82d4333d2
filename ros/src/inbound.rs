//! The way back in: a few ROS topics that become Skein operator commands, and nothing else.
//!
//! | ROS topic | type | operator action |
//! |---|---|---|
//! | `/skein/land` | `std_msgs/msg/Empty` | `Land` |
//! | `/skein/estop` | `std_msgs/msg/Empty` | `EmergencyStop` |
//! | `/skein/move` | `geometry_msgs/msg/Vector3` | `Translate { by, speed: --move-speed }` |
//! | `/skein/turn` | `std_msgs/msg/Float64` (degrees) | `Rotate { angle_deg, rate_deg_s: --turn-rate }` |
//! | `/skein/scale` | `std_msgs/msg/Float64` (factor) | `Scale { factor, rate: --scale-rate }` |
//! | `/skein/reshape` | `std_msgs/msg/UInt32` | `Reshape { formation }` |
//!
//! Sensing and agent commands have no topic here, so no ROS node can inject them. Every
//! payload is checked before it is believed: the CDR encapsulation header, a body that
//! decodes as the topic's type and is used up (but for zero padding; a payload of another type is
//! refused, not half-read), then the same value checks the world and the sensing service
//! make (`skein_protocol::Validate`). A refusal is counted by reason; nothing here panics.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::de::DeserializeOwned;
use skein_protocol::{LiveManeuver, OperatorAction, OperatorCmd, Validate};

/// The operator topics, by ROS name.
pub const LAND: &str = "/skein/land";
pub const ESTOP: &str = "/skein/estop";
pub const MOVE: &str = "/skein/move";
pub const TURN: &str = "/skein/turn";
pub const SCALE: &str = "/skein/scale";
pub const RESHAPE: &str = "/skein/reshape";
pub const TOPICS: [&str; 6] = [LAND, ESTOP, MOVE, TURN, SCALE, RESHAPE];

/// Speeds and rates for the maneuvers a single ROS value cannot carry (the `skein move`,
/// `skein turn` and `skein scale` defaults unless set on the command line).
#[derive(Debug, Clone, Copy)]
pub struct Rates {
    pub move_speed: f64,
    pub turn_rate_deg_s: f64,
    pub scale_rate: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            move_speed: 0.2,
            turn_rate_deg_s: 10.0,
            scale_rate: 0.1,
        }
    }
}

/// Why a ROS message on an operator topic was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Not CDR little/big endian, truncated, or bytes left over.
    Malformed(String),
    /// Published with another type (another type name or hash in the key).
    WrongType(String),
    /// Decoded, but a value the world would refuse (NaN, out of range).
    Invalid(String),
}

impl Refusal {
    pub fn kind(&self) -> &'static str {
        match self {
            Refusal::Malformed(_) => "malformed",
            Refusal::WrongType(_) => "wrong_type",
            Refusal::Invalid(_) => "invalid",
        }
    }
}

/// Decode one CDR payload (4-byte encapsulation header, then the body) as `T`, insisting
/// that the body is used up: only zero padding to a 4-byte boundary may follow.
pub fn decode_exact<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, Refusal> {
    if bytes.len() < 4 {
        return Err(Refusal::Malformed(format!(
            "{} bytes: shorter than the CDR header",
            bytes.len()
        )));
    }
    let body = &bytes[4..];
    let (msg, used) = match [bytes[0], bytes[1]] {
        [0, 1] => hiroz_cdr::from_bytes::<T, byteorder::LittleEndian>(body),
        [0, 0] => hiroz_cdr::from_bytes::<T, byteorder::BigEndian>(body),
        other => {
            return Err(Refusal::Malformed(format!(
                "encapsulation {other:02x?} is not plain CDR"
            )))
        }
    }
    .map_err(|e| Refusal::Malformed(e.to_string()))?;
    // What a ROS serializer may add: the placeholder byte of an empty message
    // (`structure_needs_at_least_one_member`), then zeros up to a 4-byte boundary.
    let end = used.max(1).next_multiple_of(4);
    let rest = body.get(used..).unwrap_or(&[]);
    if body.len() > end || rest.iter().any(|&b| b != 0) {
        return Err(Refusal::Malformed(format!(
            "{} bytes left after the message: not this topic's type",
            rest.len()
        )));
    }
    Ok(msg)
}

/// The operator command one ROS payload on `topic` asks for (seq still 0).
pub fn action_of(topic: &str, payload: &[u8], rates: &Rates) -> Result<OperatorAction, Refusal> {
    use hiroz_msgs::geometry_msgs::Vector3;
    use hiroz_msgs::std_msgs::{Empty, Float64, UInt32};
    let action = match topic {
        LAND => decode_exact::<Empty>(payload).map(|_| OperatorAction::Land)?,
        ESTOP => decode_exact::<Empty>(payload).map(|_| OperatorAction::EmergencyStop)?,
        MOVE => {
            let v: Vector3 = decode_exact(payload)?;
            OperatorAction::Maneuver(LiveManeuver::Translate {
                by: [v.x, v.y, v.z],
                speed: rates.move_speed,
            })
        }
        TURN => {
            let a: Float64 = decode_exact(payload)?;
            OperatorAction::Maneuver(LiveManeuver::Rotate {
                angle_deg: a.data,
                rate_deg_s: rates.turn_rate_deg_s,
            })
        }
        SCALE => {
            let f: Float64 = decode_exact(payload)?;
            OperatorAction::Maneuver(LiveManeuver::Scale {
                factor: f.data,
                rate: rates.scale_rate,
            })
        }
        RESHAPE => {
            let f: UInt32 = decode_exact(payload)?;
            OperatorAction::Maneuver(LiveManeuver::Reshape { formation: f.data })
        }
        other => return Err(Refusal::WrongType(format!("{other} is not an operator topic"))),
    };
    // The receivers' own checks, so a refused value never reaches the bus.
    OperatorCmd { seq: 1, action }
        .validate()
        .map_err(Refusal::Invalid)?;
    Ok(action)
}

/// Counters of the way back in.
#[derive(Debug, Default)]
pub struct InCounters {
    pub accepted: AtomicU64,
    pub malformed: AtomicU64,
    pub wrong_type: AtomicU64,
    pub invalid: AtomicU64,
    /// Operator commands put on the Skein bus.
    pub sent: AtomicU64,
    pub send_failed: AtomicU64,
}

impl InCounters {
    pub fn refuse(&self, r: &Refusal) {
        let c = match r {
            Refusal::Malformed(_) => &self.malformed,
            Refusal::WrongType(_) => &self.wrong_type,
            Refusal::Invalid(_) => &self.invalid,
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    pub fn json(&self) -> serde_json::Value {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        serde_json::json!({
            "accepted": g(&self.accepted),
            "refused_malformed": g(&self.malformed),
            "refused_wrong_type": g(&self.wrong_type),
            "refused_invalid": g(&self.invalid),
            "operator_sent": g(&self.sent),
            "operator_send_failed": g(&self.send_failed),
        })
    }
}

/// Sequence numbers for operator commands: milliseconds since the epoch, as `skein land`
/// and `skein move` use, and strictly increasing (the world takes a maneuver only once).
#[derive(Debug, Default)]
pub struct Seq(AtomicU64);

impl Seq {
    pub fn next(&self) -> u64 {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis() as u64)
            .unwrap_or(1);
        let mut cur = self.0.load(Ordering::Relaxed);
        loop {
            let next = now.max(cur + 1);
            match self
                .0
                .compare_exchange(cur, next, Ordering::Relaxed, Ordering::Relaxed)
            {
                Ok(_) => return next,
                Err(seen) => cur = seen,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cdr(body: &[u8]) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(body);
        v
    }

    fn f64s(xs: &[f64]) -> Vec<u8> {
        cdr(&xs.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<_>>())
    }

    #[test]
    fn the_stock_payloads_become_operator_actions() {
        let r = Rates::default();
        // std_msgs/Empty is one placeholder byte in CDR.
        assert_eq!(action_of(LAND, &cdr(&[0]), &r), Ok(OperatorAction::Land));
        assert_eq!(
            action_of(ESTOP, &cdr(&[0, 0, 0, 0]), &r),
            Ok(OperatorAction::EmergencyStop),
            "CDR end padding is allowed"
        );
        assert_eq!(
            action_of(MOVE, &f64s(&[1.0, -2.0, 0.5]), &r),
            Ok(OperatorAction::Maneuver(LiveManeuver::Translate {
                by: [1.0, -2.0, 0.5],
                speed: 0.2
            }))
        );
        assert_eq!(
            action_of(TURN, &f64s(&[90.0]), &r),
            Ok(OperatorAction::Maneuver(LiveManeuver::Rotate {
                angle_deg: 90.0,
                rate_deg_s: 10.0
            }))
        );
        assert_eq!(
            action_of(SCALE, &f64s(&[1.5]), &r),
            Ok(OperatorAction::Maneuver(LiveManeuver::Scale {
                factor: 1.5,
                rate: 0.1
            }))
        );
        assert_eq!(
            action_of(RESHAPE, &cdr(&2u32.to_le_bytes()), &r),
            Ok(OperatorAction::Maneuver(LiveManeuver::Reshape { formation: 2 }))
        );
        // Big-endian CDR is CDR too.
        let mut be = vec![0, 0, 0, 0];
        for x in [1.0f64, 0.0, 0.0] {
            be.extend_from_slice(&x.to_be_bytes());
        }
        assert!(matches!(
            action_of(MOVE, &be, &r),
            Ok(OperatorAction::Maneuver(LiveManeuver::Translate {
                by: [1.0, 0.0, 0.0],
                ..
            }))
        ));
    }

    #[test]
    fn bad_payloads_are_refused_by_reason_and_nothing_panics() {
        let r = Rates::default();
        let kind = |t: &str, p: &[u8]| action_of(t, p, &r).unwrap_err().kind();
        assert_eq!(kind(MOVE, &[]), "malformed");
        assert_eq!(kind(MOVE, &[0, 1]), "malformed");
        assert_eq!(kind(MOVE, &[7, 7, 0, 0, 1, 2, 3]), "malformed");
        assert_eq!(kind(MOVE, &f64s(&[1.0, 2.0])), "malformed", "truncated");
        assert_eq!(
            kind(MOVE, &f64s(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])),
            "malformed",
            "a Twist's bytes are not a Vector3"
        );
        assert_eq!(kind(LAND, &cdr(&[0, 0, 0, 0, 9])), "malformed");
        assert_eq!(kind(MOVE, &f64s(&[f64::NAN, 0.0, 0.0])), "invalid");
        assert_eq!(kind(SCALE, &f64s(&[1e9])), "invalid");
        assert_eq!(kind(TURN, &f64s(&[f64::INFINITY])), "invalid");
        assert_eq!(kind("/skein/agent_0/cmd_vel", &cdr(&[0])), "wrong_type");
        // Any bytes at all: refused or accepted, never a panic.
        let mut x = 0x1234_5678u32;
        for len in 0..64 {
            let bytes: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                })
                .collect();
            for t in TOPICS {
                let _ = action_of(t, &bytes, &r);
            }
        }
    }

    #[test]
    fn sequence_numbers_only_grow() {
        let s = Seq::default();
        let a = s.next();
        let b = s.next();
        assert!(b > a && a > 1_600_000_000_000);
    }
}
