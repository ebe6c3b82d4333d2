//! Everything a measurement must pass before the control law sees it.
//!
//! Bad input is dropped and counted, never acted on and never fatal: garbage bytes,
//! truncated or oversized payloads, another protocol version, non-finite or huge numbers,
//! duplicate neighbours, neighbours this agent has no gain for, a message addressed to
//! another agent, and repeated or out-of-order sequence numbers.

use std::time::{Duration, Instant};

use skein_protocol::{decode, AgentStatus, DecodeError, Sensing, Validate};

use crate::control::Controller;

/// After this long without an accepted measurement, any sequence number is accepted
/// again (the sensing service restarted and counts from 0).
const RESYNC_AFTER: Duration = Duration::from_secs(1);

/// What to do with an accepted payload.
#[derive(Debug, Clone, PartialEq)]
pub enum Accepted {
    /// A new measurement: run the law on it.
    New(Sensing),
    /// The latest sequence number again (the sender retried because our answer was lost):
    /// re-send the answer already given, without looking at the new content.
    Repeat,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    pub kind: &'static str,
    pub reason: String,
}

#[derive(Debug)]
pub struct Intake {
    agent: u32,
    last_seq: Option<u64>,
    last_accept: Option<Instant>,
    pub counters: AgentStatus,
}

impl Intake {
    pub fn new(agent: u32) -> Intake {
        Intake {
            agent,
            last_seq: None,
            last_accept: None,
            counters: AgentStatus {
                agent,
                ..Default::default()
            },
        }
    }

    /// When the last measurement was accepted.
    pub fn last_accept(&self) -> Option<Instant> {
        self.last_accept
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }

    pub fn accept(
        &mut self,
        bytes: &[u8],
        now: Instant,
        controller: &Controller,
    ) -> Result<Accepted, Dropped> {
        match decode::<Sensing>(bytes) {
            Ok(s) => self.accept_checked(s, now, controller),
            Err(e) => Err(self.drop_undecodable(e)),
        }
    }

    /// A measurement handed over in memory, not as bytes (the in-process mode, which
    /// would otherwise encode and decode it only to get the same values back: postcard
    /// writes an f64 as its 8 bytes). It passes the checks [`decode`] runs on bytes
    /// (`Validate`; a valid measurement is always within the size limit, a protocol test
    /// shows), then the same ones as [`Intake::accept`], with the same counters.
    pub fn accept_sensing(
        &mut self,
        s: Sensing,
        now: Instant,
        controller: &Controller,
    ) -> Result<Accepted, Dropped> {
        match s.validate() {
            Ok(()) => self.accept_checked(s, now, controller),
            Err(reason) => Err(self.drop_undecodable(DecodeError::Invalid(reason))),
        }
    }

    fn drop_undecodable(&mut self, e: DecodeError) -> Dropped {
        match e {
            DecodeError::WrongVersion(_) => self.counters.dropped_version += 1,
            DecodeError::Invalid(_) => self.counters.dropped_invalid += 1,
            _ => self.counters.dropped_malformed += 1,
        }
        Dropped {
            kind: e.kind(),
            reason: e.to_string(),
        }
    }

    /// The checks that need this agent's state: addressee, known vehicles, formations,
    /// sequence numbers.
    fn accept_checked(
        &mut self,
        s: Sensing,
        now: Instant,
        controller: &Controller,
    ) -> Result<Accepted, Dropped> {
        if s.agent != self.agent {
            self.counters.dropped_invalid += 1;
            return Err(Dropped {
                kind: "invalid",
                reason: format!("measurement addressed to agent {}, not {}", s.agent, self.agent),
            });
        }
        // Graph neighbours feed the law; other vehicles of the swarm may be reported for
        // collision avoidance. Anything else is not a vehicle we know.
        if let Some(m) = s.neighbors.iter().find(|m| !controller.is_vehicle(m.id)) {
            self.counters.dropped_invalid += 1;
            return Err(Dropped {
                kind: "invalid",
                reason: format!("{} is not a vehicle of this swarm (not in the gains file)", m.id),
            });
        }
        if s.directive.formation as usize >= controller.formations() {
            self.counters.dropped_invalid += 1;
            return Err(Dropped {
                kind: "invalid",
                reason: format!(
                    "directive names formation {} but this agent has gains for {}",
                    s.directive.formation,
                    controller.formations()
                ),
            });
        }
        let resync = self
            .last_accept
            .is_none_or(|t| now.duration_since(t) > RESYNC_AFTER);
        if let Some(last) = self.last_seq {
            if s.seq == last && !resync {
                self.counters.repeats += 1;
                self.last_accept = Some(now);
                return Ok(Accepted::Repeat);
            }
            if s.seq < last && !resync {
                self.counters.dropped_old += 1;
                return Err(Dropped {
                    kind: "old",
                    reason: format!("sequence {} after {}", s.seq, last),
                });
            }
        }
        self.last_seq = Some(s.seq);
        self.last_accept = Some(now);
        self.counters.answered += 1;
        Ok(Accepted::New(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::LawOptions;
    use skein_config::{AgentGains, NeighborGain};
    use skein_protocol::{encode, Measurement};

    fn controller() -> Controller {
        let nb = |id| NeighborGain {
            id,
            a: 0.1,
            b: 0.0,
            c: 0.1,
            distance: 1.0,
            dz: 0.0,
        };
        Controller::new(
            &AgentGains {
                id: 1,
                neighbors: vec![nb(0), nb(2)],
            },
            LawOptions {
                k_d: 0.1,
                k_v: 0.1,
                vertical_term: true,
                max_speed: 1.0,
                goal_gain: 0.6,
            },
        )
    }

    fn msg(agent: u32, seq: u64, ids: &[u32]) -> Vec<u8> {
        encode(&Sensing {
            directive: Default::default(),
            agent,
            seq,
            stamp_ns: 0,
            neighbors: ids
                .iter()
                .map(|&id| Measurement {
                    id,
                    rel: [1.0, 0.0, 0.0],
                })
                .collect(),
        })
    }

    #[test]
    fn a_directive_for_a_formation_without_gains_is_dropped() {
        let c = controller();
        let mut intake = Intake::new(1);
        let mut s = skein_protocol::decode::<Sensing>(&msg(1, 5, &[0])).unwrap();
        s.directive.formation = 1;
        let e = intake.accept(&encode(&s), Instant::now(), &c).unwrap_err();
        assert_eq!(e.kind, "invalid");
        assert!(e.reason.contains("formation 1"), "{}", e.reason);
        assert_eq!(intake.counters.dropped_invalid, 1);
        s.directive.formation = 0;
        assert!(intake.accept(&encode(&s), Instant::now(), &c).is_ok());
    }

    #[test]
    fn drops_and_counts_each_class() {
        let c = controller();
        let mut intake = Intake::new(1);
        let t0 = Instant::now();
        assert!(intake.accept(&msg(1, 5, &[0, 2]), t0, &c).is_ok());
        assert_eq!(
            intake
                .accept(&[skein_protocol::PROTOCOL_VERSION as u8, 0xff], t0, &c)
                .unwrap_err()
                .kind,
            "malformed"
        );
        assert_eq!(
            intake.accept(&msg(3, 6, &[0]), t0, &c).unwrap_err().kind,
            "invalid"
        );
        assert_eq!(
            intake.accept(&msg(1, 6, &[7]), t0, &c).unwrap_err().kind,
            "invalid"
        );
        assert_eq!(intake.accept(&msg(1, 5, &[0]), t0, &c), Ok(Accepted::Repeat));
        assert_eq!(intake.accept(&msg(1, 4, &[0]), t0, &c).unwrap_err().kind, "old");
        assert_eq!(intake.accept(&msg(1, 3, &[0]), t0, &c).unwrap_err().kind, "old");
        assert!(intake.accept(&msg(1, 6, &[0]), t0, &c).is_ok());
        let st = intake.counters;
        assert_eq!(
            (
                st.answered,
                st.dropped_malformed,
                st.dropped_invalid,
                st.dropped_old
            ),
            (2, 1, 2, 2)
        );
        // After a long silence the sensing service may have restarted from 0.
        assert!(intake
            .accept(&msg(1, 0, &[0]), t0 + Duration::from_secs(2), &c)
            .is_ok());
    }
}
