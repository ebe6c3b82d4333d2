//! The world's intake of commands and operator messages: what a payload must pass before
//! it moves a vehicle, with counters for everything dropped (reported in the summary).

use std::sync::atomic::{AtomicU64, Ordering};

use skein_protocol::{decode, CmdVel, DecodeError, Keys, OperatorCmd};

/// Drop counters, shared between the subscriber callbacks and the world loop.
#[derive(Debug, Default)]
pub struct IntakeCounters {
    pub malformed: AtomicU64,
    pub version: AtomicU64,
    pub invalid: AtomicU64,
    pub wrong_agent: AtomicU64,
    pub operator_dropped: AtomicU64,
}

impl IntakeCounters {
    pub fn snapshot(&self) -> skein_protocol::DropCounts {
        skein_protocol::DropCounts {
            malformed: self.malformed.load(Ordering::Relaxed),
            version: self.version.load(Ordering::Relaxed),
            invalid: self.invalid.load(Ordering::Relaxed),
            wrong_agent: self.wrong_agent.load(Ordering::Relaxed),
            operator: self.operator_dropped.load(Ordering::Relaxed),
        }
    }

    fn count(&self, e: &DecodeError) {
        let c = match e {
            DecodeError::WrongVersion(_) => &self.version,
            DecodeError::Invalid(_) => &self.invalid,
            _ => &self.malformed,
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    fn total(&self) -> u64 {
        let s = self.snapshot();
        s.malformed + s.version + s.invalid + s.wrong_agent + s.operator
    }
}

/// Check one command published on `key`: it must decode, pass validation, and come from
/// the agent its key names, which must be a vehicle of this world (`n` vehicles).
pub fn check_command(
    keys: &Keys,
    key: &str,
    bytes: &[u8],
    n: usize,
    counters: &IntakeCounters,
) -> Result<CmdVel, String> {
    let key_id = keys.agent_id_of(key);
    match decode::<CmdVel>(bytes) {
        Ok(c) if Some(c.agent) == key_id && (c.agent as usize) < n => Ok(c),
        Ok(c) => {
            counters.wrong_agent.fetch_add(1, Ordering::Relaxed);
            Err(format!(
                "command for agent {} on key {key}: wrong or unknown agent",
                c.agent
            ))
        }
        Err(e) => {
            counters.count(&e);
            Err(format!("command on key {key}: {e}"))
        }
    }
}

pub fn check_operator(bytes: &[u8], counters: &IntakeCounters) -> Result<OperatorCmd, String> {
    decode::<OperatorCmd>(bytes).map_err(|e| {
        counters.operator_dropped.fetch_add(1, Ordering::Relaxed);
        format!("operator command: {e}")
    })
}

/// Log the first few drops, then one in a thousand, so garbage cannot flood the log.
pub fn log_drop(counters: &IntakeCounters, what: &str) {
    let n = counters.total();
    if n <= 5 || n.is_multiple_of(1000) {
        tracing::warn!(dropped = n, "dropped {what}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::encode;

    #[test]
    fn each_class_is_dropped_and_counted() {
        let keys = Keys::new("t").unwrap();
        let c = IntakeCounters::default();
        let good = CmdVel {
            agent: 1,
            seq: 3,
            stamp_ns: 0,
            vel: [0.1, 0.0, 0.0],
            flags: 0,
        };
        let k1 = keys.cmd_vel(1);
        assert_eq!(check_command(&keys, &k1, &encode(&good), 3, &c), Ok(good));
        assert!(check_command(&keys, &k1, &[skein_protocol::PROTOCOL_VERSION as u8, 0xff], 3, &c).is_err());
        let mut v = encode(&good);
        v[0] = 7;
        assert!(check_command(&keys, &k1, &v, 3, &c).is_err());
        let nan = CmdVel {
            vel: [f64::NAN, 0.0, 0.0],
            ..good
        };
        assert!(check_command(&keys, &k1, &encode(&nan), 3, &c).is_err());
        // Claims agent 1 on agent 2's key; agent 5 of a 3-vehicle world.
        assert!(check_command(&keys, &keys.cmd_vel(2), &encode(&good), 3, &c).is_err());
        let five = CmdVel { agent: 5, ..good };
        assert!(check_command(&keys, &keys.cmd_vel(5), &encode(&five), 3, &c).is_err());
        assert!(check_operator(&[1, 2, 3], &c).is_err());
        let s = c.snapshot();
        assert_eq!(
            (s.malformed, s.version, s.invalid, s.wrong_agent, s.operator),
            (1, 1, 1, 2, 1)
        );
    }
}
