//! One agent without the bus: a measurement's bytes in, the command to send out. The
//! process ([`crate::node`]) calls this from its subscriber callback; the in-process mode
//! (`skein-harness`) hands it the decoded measurement itself ([`AgentCore::on_sensing`]),
//! which is what decoding its bytes gives back exactly. Both run the same intake checks,
//! the same law, the same avoidance and the same gridlock watch, so the two modes agree
//! bit for bit.

use std::path::Path;
use std::time::Instant;

use skein_config::{AgentConfig, ConfigError, GainsFile};
use skein_protocol::{cmd_flags, AgentStatus, CmdVel, Sensing};

use crate::avoid::{climb_out, AvoidOptions, Mode};
use crate::control::{Controller, LawOptions};
use crate::gridlock::BlockedWatch;
use crate::intake::{Accepted, Dropped, Intake};

/// What to send for one measurement.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// A new command, answering the measurement's sequence number.
    Command(CmdVel),
    /// The same measurement again (the sender lost our answer): send the last answer again.
    Repeat,
}

pub struct AgentCore {
    pub id: u32,
    controller: Controller,
    intake: Intake,
    watch: BlockedWatch,
    gridlock_after_s: f64,
}

/// Avoidance options from the config's section.
pub fn avoid_options(c: &AgentConfig) -> AvoidOptions {
    let a = &c.avoidance;
    AvoidOptions {
        enabled: a.enabled,
        mode: match a.mode {
            skein_config::scenario::AvoidanceMode::Grid => Mode::Grid { headings: a.headings },
            skein_config::scenario::AvoidanceMode::Sphere => Mode::Sphere,
            skein_config::scenario::AvoidanceMode::Cylinder => Mode::Cylinder,
        },
        radius: a.radius,
        height: a.height,
        activation: a.activation,
        escape: a.escape,
    }
}

impl AgentCore {
    /// Build agent `config.id` from its config and the whole gains file (which is read for
    /// the swarm size, since other vehicles may be measured for avoidance; only this
    /// agent's row is kept). `gains_path` names the file in errors.
    pub fn new(config: &AgentConfig, gains: GainsFile, gains_path: &Path) -> Result<AgentCore, ConfigError> {
        let swarm_size = gains.agents.len() as u32;
        let (g, row) = gains.into_row(gains_path, config.id)?;
        let law = LawOptions {
            k_d: g.k_d,
            k_v: g.k_v,
            vertical_term: config.vertical_term,
            max_speed: config.max_speed,
            goal_gain: config.goal_gain,
        };
        // This agent's row of every formation of the mission (reshapes after the first).
        let mut rows = vec![(&row, g.k_d, g.k_v)];
        rows.extend(
            g.reshapes
                .iter()
                .filter_map(|r| r.agents.first().map(|a| (a, r.k_d, r.k_v))),
        );
        Ok(AgentCore {
            id: config.id,
            controller: Controller::with_formations(&rows, law)
                .with_avoidance(avoid_options(config))
                .with_swarm_size(swarm_size),
            intake: Intake::new(config.id),
            watch: BlockedWatch::new(config.gridlock_after_s),
            gridlock_after_s: config.gridlock_after_s,
        })
    }

    /// Load the gains file the config names, then [`AgentCore::new`].
    pub fn load(config: &AgentConfig) -> Result<AgentCore, ConfigError> {
        let gains = GainsFile::load(&config.gains)?;
        AgentCore::new(config, gains, &config.gains)
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    pub fn counters(&self) -> AgentStatus {
        self.intake.counters
    }

    pub fn counters_mut(&mut self) -> &mut AgentStatus {
        &mut self.intake.counters
    }

    pub fn intake(&self) -> &Intake {
        &self.intake
    }

    /// One measurement (its bytes as received, at `now`): checked, then answered.
    pub fn on_measurement(&mut self, bytes: &[u8], now: Instant) -> Result<Reply, Dropped> {
        let a = self.intake.accept(bytes, now, &self.controller)?;
        Ok(self.on_accepted(a))
    }

    /// [`AgentCore::on_measurement`] for a measurement handed over in memory (the
    /// in-process mode): the same checks and the same command as for its bytes.
    pub fn on_sensing(&mut self, s: Sensing, now: Instant) -> Result<Reply, Dropped> {
        let a = self.intake.accept_sensing(s, now, &self.controller)?;
        Ok(self.on_accepted(a))
    }

    fn on_accepted(&mut self, a: Accepted) -> Reply {
        let s = match a {
            Accepted::New(s) => s,
            Accepted::Repeat => return Reply::Repeat,
        };
        let mut cmd = self.controller.step_directed(&s.neighbors, &s.directive);
        // `escape = "climb"` needs how long avoidance has held this agent, which only the
        // watch below knows; the law and avoidance themselves stay memoryless.
        (cmd.vel, cmd.flags) = climb_out(
            cmd.vel,
            cmd.flags,
            cmd.law,
            &s.neighbors,
            self.controller.avoidance(),
            self.id,
            self.watch.blocked_for_s(s.stamp_ns),
        );
        let c = &mut self.intake.counters;
        if cmd.flags & cmd_flags::AVOIDING != 0 {
            c.avoiding += 1;
        }
        if cmd.flags & cmd_flags::BLOCKED != 0 {
            c.blocked += 1;
        }
        // The watch looks at the law's speed only for a stopped (BLOCKED) command; the
        // hypot pair is skipped otherwise.
        let law_speed = if cmd.flags & cmd_flags::BLOCKED != 0 {
            cmd.law[0].hypot(cmd.law[1]).hypot(cmd.law[2])
        } else {
            0.0
        };
        if self.watch.update(s.stamp_ns, cmd.flags, law_speed) {
            tracing::warn!(
                agent = self.id,
                t = s.stamp_ns as f64 * 1e-9,
                "gridlock: avoidance stopped this agent in most of the last {:.1} s while its law asks it to move",
                self.gridlock_after_s
            );
        }
        c.blocked_for_s = self.watch.blocked_for_s(s.stamp_ns);
        c.gridlocked = self.watch.gridlocked();
        Reply::Command(CmdVel {
            agent: self.id,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            vel: cmd.vel,
            flags: cmd.flags,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_config::{AgentGains, NeighborGain};
    use skein_protocol::{encode, Measurement, Sensing};

    fn gains() -> GainsFile {
        let nb = |id| NeighborGain {
            id,
            a: 0.2,
            b: 0.0,
            c: 0.2,
            distance: 1.0,
            dz: 0.0,
        };
        GainsFile {
            reshapes: Vec::new(),
            rigidity: None,
            version: skein_config::gains::GAINS_FORMAT_VERSION,
            normalisation: "trace".into(),
            formation: "pair".into(),
            k_d: 0.1,
            k_v: 0.1,
            lambda_min: 0.1,
            kernel_dim: 4,
            agents: vec![
                AgentGains {
                    id: 0,
                    neighbors: vec![nb(1)],
                },
                AgentGains {
                    id: 1,
                    neighbors: vec![nb(0)],
                },
            ],
        }
    }

    #[test]
    fn answers_a_measurement_with_the_law_and_repeats_on_a_resend() {
        let mut a = AgentCore::new(&AgentConfig::new(0, "g.json"), gains(), Path::new("g.json")).unwrap();
        let m = encode(&Sensing {
            directive: Default::default(),
            agent: 0,
            seq: 4,
            stamp_ns: 80_000_000,
            neighbors: vec![Measurement {
                id: 1,
                rel: [2.0, 0.0, 0.0],
            }],
        });
        let now = Instant::now();
        let Ok(Reply::Command(c)) = a.on_measurement(&m, now) else {
            panic!("no command")
        };
        assert_eq!((c.agent, c.seq, c.stamp_ns), (0, 4, 80_000_000));
        // The neighbour is 1 m farther than desired along +x: move towards it.
        assert!(c.vel[0] > 0.0 && c.vel[1].abs() < 1e-12, "{:?}", c.vel);
        assert_eq!(a.on_measurement(&m, now), Ok(Reply::Repeat));
        assert_eq!(a.counters().answered, 1);
        assert_eq!(a.counters().repeats, 1);
        assert!(a.on_measurement(&m[..m.len() - 3], now).is_err(), "truncated");
        assert_eq!(a.counters().dropped_malformed, 1);
    }

    /// The in-process mode's way in: the same command as for the bytes, and the same
    /// refusals and counters for what decoding would have refused.
    #[test]
    fn a_measurement_in_memory_is_checked_and_answered_as_its_bytes_are() {
        let core = || AgentCore::new(&AgentConfig::new(0, "g.json"), gains(), Path::new("g.json")).unwrap();
        let (mut by_bytes, mut in_memory) = (core(), core());
        let now = Instant::now();
        let s = |seq, x: f64| Sensing {
            directive: Default::default(),
            agent: 0,
            seq,
            stamp_ns: seq * 20_000_000,
            neighbors: vec![Measurement {
                id: 1,
                rel: [x, 0.3, -0.1],
            }],
        };
        for (seq, x) in [(1, 2.0), (2, 1.5), (2, 1.5), (3, f64::NAN), (4, 1e9), (1, 0.7)] {
            let a = by_bytes.on_measurement(&encode(&s(seq, x)), now);
            let b = in_memory.on_sensing(s(seq, x), now);
            assert_eq!(a, b, "seq {seq}, x {x}");
        }
        assert_eq!(by_bytes.counters(), in_memory.counters());
        let c = in_memory.counters();
        // NaN and 1e9 (beyond the largest magnitude accepted) are refused; seq 1 is old.
        assert_eq!(
            (c.answered, c.repeats, c.dropped_invalid, c.dropped_old),
            (2, 1, 2, 1)
        );
    }

    #[test]
    fn an_agent_not_in_the_gains_file_is_refused() {
        let e = AgentCore::new(&AgentConfig::new(7, "g.json"), gains(), Path::new("g.json"))
            .err()
            .unwrap();
        assert!(e.to_string().contains("agents"), "{e}");
    }
}
