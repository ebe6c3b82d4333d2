//! `[[faults]]`: scripted faults, in mission time (docs/SAFETY.md).

use std::path::Path;

use serde::Deserialize;

use crate::error::{finite, ConfigError};

/// A scripted fault. Times are mission (simulated) seconds from the start of the world.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// Kill agent `agent`'s process (SIGKILL); start it again `restart_after_s` later.
    KillAgent {
        agent: u32,
        at_s: f64,
        restart_after_s: Option<f64>,
    },
    /// Stop the Zenoh router for `down_s` wall-clock seconds, then start it again.
    RestartRouter { at_s: f64, down_s: f64 },
    /// The sensing service publishes nothing for `duration_s`.
    StallSensing { at_s: f64, duration_s: f64 },
    /// Each measurement is dropped with `probability` (seeded), for `agents` (all if empty),
    /// from `at_s` for `duration_s` (to the end if absent).
    DropSensing {
        probability: f64,
        agents: Vec<u32>,
        at_s: f64,
        duration_s: Option<f64>,
    },
    /// Measurements reach agents `latency_s` late (whole steps), from `at_s`.
    DelaySensing {
        latency_s: f64,
        at_s: f64,
        duration_s: Option<f64>,
    },
    /// The operator's land or emergency stop, at `at_s`.
    Operator { action: OperatorFault, at_s: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatorFault {
    Land,
    EmergencyStop,
}

impl Fault {
    pub fn at_s(&self) -> f64 {
        match self {
            Fault::KillAgent { at_s, .. }
            | Fault::RestartRouter { at_s, .. }
            | Fault::StallSensing { at_s, .. }
            | Fault::DropSensing { at_s, .. }
            | Fault::DelaySensing { at_s, .. }
            | Fault::Operator { at_s, .. } => *at_s,
        }
    }

    /// Carried out by the launcher (processes, router, the operator's messages) rather
    /// than inside the world.
    pub fn is_process_fault(&self) -> bool {
        matches!(
            self,
            Fault::KillAgent { .. } | Fault::RestartRouter { .. } | Fault::Operator { .. }
        )
    }

    /// One line, for logs and the summary.
    pub fn describe(&self) -> String {
        match self {
            Fault::KillAgent {
                agent,
                at_s,
                restart_after_s,
            } => match restart_after_s {
                Some(r) => format!("kill_agent {agent} at {at_s} s, restart after {r} s"),
                None => format!("kill_agent {agent} at {at_s} s"),
            },
            Fault::RestartRouter { at_s, down_s } => format!("restart_router at {at_s} s, down {down_s} s"),
            Fault::StallSensing { at_s, duration_s } => {
                format!("stall_sensing at {at_s} s for {duration_s} s")
            }
            Fault::DropSensing {
                probability,
                agents,
                at_s,
                duration_s,
            } => format!(
                "drop_sensing p={probability} agents={} from {at_s} s{}",
                if agents.is_empty() {
                    "all".to_owned()
                } else {
                    format!("{agents:?}")
                },
                duration_s.map_or(String::new(), |d| format!(" for {d} s"))
            ),
            Fault::DelaySensing {
                latency_s,
                at_s,
                duration_s,
            } => format!(
                "delay_sensing {latency_s} s from {at_s} s{}",
                duration_s.map_or(String::new(), |d| format!(" for {d} s"))
            ),
            Fault::Operator { action, at_s } => format!("operator {action:?} at {at_s} s"),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFault {
    kind: String,
    #[serde(default)]
    agent: Option<u32>,
    #[serde(default)]
    agents: Vec<u32>,
    at_s: f64,
    #[serde(default)]
    restart_after_s: Option<f64>,
    #[serde(default)]
    down_s: Option<f64>,
    #[serde(default)]
    duration_s: Option<f64>,
    #[serde(default)]
    probability: Option<f64>,
    #[serde(default)]
    latency_s: Option<f64>,
    #[serde(default)]
    action: Option<OperatorFault>,
}

/// Check every `[[faults]]` entry, in the order written.
pub(super) fn check(path: &Path, raw: Vec<RawFault>) -> Result<Vec<Fault>, ConfigError> {
    let mut faults = Vec::with_capacity(raw.len());
    for (k, f) in raw.into_iter().enumerate() {
        faults.push(fault(path, k, f)?);
    }
    Ok(faults)
}

/// Check one `[[faults]]` entry: the fields its kind needs, and nothing else. That the
/// agents it names are in the formation is `rules::fault_agents_in_formation`.
fn fault(path: &Path, k: usize, f: RawFault) -> Result<Fault, ConfigError> {
    let field = |name: &str| format!("faults[{k}].{name}");
    let err = |name: &str, msg: String| ConfigError::new(path, Some(&field(name)), msg);
    let nonneg = |name: &str, v: f64| -> Result<f64, ConfigError> {
        let v = finite(path, &field(name), v)?;
        if v < 0.0 {
            return Err(err(name, format!("must be >= 0, got {v}")));
        }
        Ok(v)
    };
    let positive = |name: &str, v: f64| -> Result<f64, ConfigError> {
        let v = finite(path, &field(name), v)?;
        if v <= 0.0 {
            return Err(err(name, format!("must be positive, got {v}")));
        }
        Ok(v)
    };
    let required = |name: &str, v: Option<f64>| -> Result<f64, ConfigError> {
        v.ok_or_else(|| err(name, format!("is required for kind \"{}\"", f.kind)))
    };
    // Fields a kind does not use are an error, never silently ignored.
    let only = |allowed: &[&str]| -> Result<(), ConfigError> {
        let given = [
            ("agent", f.agent.is_some()),
            ("agents", !f.agents.is_empty()),
            ("restart_after_s", f.restart_after_s.is_some()),
            ("down_s", f.down_s.is_some()),
            ("duration_s", f.duration_s.is_some()),
            ("probability", f.probability.is_some()),
            ("latency_s", f.latency_s.is_some()),
            ("action", f.action.is_some()),
        ];
        for (name, present) in given {
            if present && !allowed.contains(&name) {
                return Err(err(name, format!("is not used by kind \"{}\"", f.kind)));
            }
        }
        Ok(())
    };
    let at_s = nonneg("at_s", f.at_s)?;
    let opt_duration = |v: Option<f64>| -> Result<Option<f64>, ConfigError> {
        v.map(|d| positive("duration_s", d)).transpose()
    };
    Ok(match f.kind.as_str() {
        "kill_agent" => {
            only(&["agent", "restart_after_s"])?;
            let agent = f.agent.ok_or_else(|| err("agent", "is required for kind \"kill_agent\"".into()))?;
            Fault::KillAgent {
                agent,
                at_s,
                restart_after_s: f.restart_after_s.map(|r| positive("restart_after_s", r)).transpose()?,
            }
        }
        "restart_router" => {
            only(&["down_s"])?;
            Fault::RestartRouter {
                at_s,
                down_s: positive("down_s", f.down_s.unwrap_or(2.0))?,
            }
        }
        "stall_sensing" => {
            only(&["duration_s"])?;
            Fault::StallSensing {
                at_s,
                duration_s: positive("duration_s", required("duration_s", f.duration_s)?)?,
            }
        }
        "drop_sensing" => {
            only(&["probability", "agents", "duration_s"])?;
            let p = finite(path, &field("probability"), required("probability", f.probability)?)?;
            if !(0.0..=1.0).contains(&p) {
                return Err(err("probability", format!("must be within [0, 1], got {p}")));
            }
            Fault::DropSensing {
                probability: p,
                agents: f.agents.clone(),
                at_s,
                duration_s: opt_duration(f.duration_s)?,
            }
        }
        "delay_sensing" => {
            only(&["latency_s", "duration_s"])?;
            let l = positive("latency_s", required("latency_s", f.latency_s)?)?;
            if l > 10.0 {
                return Err(err("latency_s", format!("must be at most 10 s, got {l}")));
            }
            Fault::DelaySensing {
                latency_s: l,
                at_s,
                duration_s: opt_duration(f.duration_s)?,
            }
        }
        "operator" => {
            only(&["action"])?;
            Fault::Operator {
                action: f
                    .action
                    .ok_or_else(|| err("action", "is required (\"land\" or \"emergency_stop\")".into()))?,
                at_s,
            }
        }
        other => {
            return Err(err(
                "kind",
                format!(
                    "unknown fault kind \"{other}\" (kill_agent, restart_router, stall_sensing, drop_sensing, delay_sensing, operator)"
                ),
            ))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, fails_at, parses, BASE};
    use super::*;

    fn with_faults(entries: &[&str]) -> String {
        let mut text = BASE.to_owned();
        for e in entries {
            text.push_str("[[faults]]\n");
            text.push_str(e);
            text.push('\n');
        }
        text
    }

    #[test]
    fn every_kind_parses_in_order() {
        let s = parses(&with_faults(&[
            "kind='kill_agent'\nagent=2\nat_s=20\nrestart_after_s=10",
            "kind='kill_agent'\nagent=3\nat_s=1",
            "kind='restart_router'\nat_s=16",
            "kind='stall_sensing'\nat_s=4\nduration_s=1.5",
            "kind='drop_sensing'\nprobability=0.2\nagents=[1,3]\nat_s=0\nduration_s=5",
            "kind='delay_sensing'\nlatency_s=0.1\nat_s=2",
            "kind='operator'\naction='land'\nat_s=30",
        ]));
        assert_eq!(
            s.faults,
            vec![
                Fault::KillAgent {
                    agent: 2,
                    at_s: 20.0,
                    restart_after_s: Some(10.0)
                },
                Fault::KillAgent {
                    agent: 3,
                    at_s: 1.0,
                    restart_after_s: None
                },
                // down_s defaults to 2 s.
                Fault::RestartRouter {
                    at_s: 16.0,
                    down_s: 2.0
                },
                Fault::StallSensing {
                    at_s: 4.0,
                    duration_s: 1.5
                },
                Fault::DropSensing {
                    probability: 0.2,
                    agents: vec![1, 3],
                    at_s: 0.0,
                    duration_s: Some(5.0)
                },
                Fault::DelaySensing {
                    latency_s: 0.1,
                    at_s: 2.0,
                    duration_s: None
                },
                Fault::Operator {
                    action: OperatorFault::Land,
                    at_s: 30.0
                },
            ]
        );
        let at: Vec<f64> = s.faults.iter().map(Fault::at_s).collect();
        assert_eq!(at, [20.0, 1.0, 16.0, 4.0, 0.0, 2.0, 30.0]);
        let process: Vec<bool> = s.faults.iter().map(Fault::is_process_fault).collect();
        assert_eq!(process, [true, true, true, false, false, false, true]);
        let described: Vec<String> = s.faults.iter().map(Fault::describe).collect();
        assert_eq!(
            described,
            [
                "kill_agent 2 at 20 s, restart after 10 s",
                "kill_agent 3 at 1 s",
                "restart_router at 16 s, down 2 s",
                "stall_sensing at 4 s for 1.5 s",
                "drop_sensing p=0.2 agents=[1, 3] from 0 s for 5 s",
                "delay_sensing 0.1 s from 2 s",
                "operator Land at 30 s",
            ]
        );
    }

    #[test]
    fn each_check_names_its_field() {
        let one = |e: &str| with_faults(&[e]);
        all_fail(&[
            (
                one("kind='meteor'\nat_s=1"),
                "faults[0].kind",
                "unknown fault kind \"meteor\" (kill_agent, restart_router, stall_sensing, drop_sensing, delay_sensing, operator)",
            ),
            (
                one("kind='restart_router'\nat_s=-1"),
                "faults[0].at_s",
                "must be >= 0, got -1",
            ),
            (
                one("kind='kill_agent'\nat_s=1"),
                "faults[0].agent",
                "is required for kind \"kill_agent\"",
            ),
            (
                one("kind='kill_agent'\nagent=1\nat_s=1\nrestart_after_s=0"),
                "faults[0].restart_after_s",
                "must be positive, got 0",
            ),
            (
                one("kind='restart_router'\nat_s=1\ndown_s=-1"),
                "faults[0].down_s",
                "must be positive, got -1",
            ),
            (
                one("kind='stall_sensing'\nat_s=1"),
                "faults[0].duration_s",
                "is required for kind \"stall_sensing\"",
            ),
            (
                one("kind='stall_sensing'\nat_s=1\nduration_s=0"),
                "faults[0].duration_s",
                "must be positive, got 0",
            ),
            (
                one("kind='drop_sensing'\nat_s=1"),
                "faults[0].probability",
                "is required for kind \"drop_sensing\"",
            ),
            (
                one("kind='drop_sensing'\nat_s=1\nprobability=1.5"),
                "faults[0].probability",
                "must be within [0, 1], got 1.5",
            ),
            (
                one("kind='drop_sensing'\nat_s=1\nprobability=nan"),
                "faults[0].probability",
                "must be a finite number, got NaN",
            ),
            (
                one("kind='drop_sensing'\nat_s=1\nprobability=0.5\nduration_s=-1"),
                "faults[0].duration_s",
                "must be positive, got -1",
            ),
            (
                one("kind='delay_sensing'\nat_s=1"),
                "faults[0].latency_s",
                "is required for kind \"delay_sensing\"",
            ),
            (
                one("kind='delay_sensing'\nat_s=1\nlatency_s=11"),
                "faults[0].latency_s",
                "must be at most 10 s, got 11",
            ),
            (
                one("kind='delay_sensing'\nat_s=1\nlatency_s=0"),
                "faults[0].latency_s",
                "must be positive, got 0",
            ),
            (
                one("kind='operator'\nat_s=1"),
                "faults[0].action",
                "is required (\"land\" or \"emergency_stop\")",
            ),
            // A second entry is named by its own index.
            (
                with_faults(&["kind='restart_router'\nat_s=1", "kind='stall_sensing'\nat_s=-1\nduration_s=1"]),
                "faults[1].at_s",
                "must be >= 0, got -1",
            ),
        ]);
        fails_at(
            &one("kind='operator'\nat_s=1\naction='dance'"),
            "faults[0].action",
        );
        fails_at(&one("kind='kill_agent'\nagent=1"), "faults[0]");
        fails_at(
            &one("kind='kill_agent'\nagent=1\nat_s=1\nwhen=2"),
            "faults[0].when",
        );
    }

    /// A field the kind does not use is an error, never silently ignored.
    #[test]
    fn fields_of_other_kinds_are_refused() {
        let cases = [
            ("kill_agent", "agent=1\nprobability=0.2", "probability"),
            ("restart_router", "agent=1", "agent"),
            ("stall_sensing", "duration_s=1\nagents=[1]", "agents"),
            ("drop_sensing", "probability=0.2\nlatency_s=0.1", "latency_s"),
            ("delay_sensing", "latency_s=0.1\ndown_s=1", "down_s"),
            ("operator", "action='land'\nrestart_after_s=1", "restart_after_s"),
            ("kill_agent", "agent=1\naction='land'", "action"),
        ];
        for (kind, lines, extra) in cases {
            let text = with_faults(&[&format!("kind='{kind}'\nat_s=1\n{lines}")]);
            let err = fails_at(&text, &format!("faults[0].{extra}"));
            assert_eq!(err.message, format!("is not used by kind \"{kind}\""), "{err}");
        }
    }
}
