//! Process faults scripted in the scenario's `[[faults]]`, carried out by the launcher at
//! the right *mission* time (read from the world's ground truth): kill an agent process
//! (and start it again later), restart the Zenoh router, send an operator command.
//! Sensing faults (stall, loss, latency) happen inside the world (`skein-sim`'s `faults`).

use skein_config::scenario::{Fault, OperatorFault};
use skein_config::Scenario;
use skein_protocol::OperatorAction;

#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// SIGKILL agent `0`'s process.
    Kill(u32),
    /// Start agent `0` again.
    Restart(u32),
    /// Close the router, wait this many wall-clock seconds, open it again.
    RestartRouter(f64),
    Operator(OperatorAction),
}

/// The launcher's fault schedule.
pub struct ProcessFaults {
    /// (mission time, action), not yet done, in time order (stable for equal times).
    pending: Vec<(f64, Action)>,
    /// What was done, with the mission time it was done at.
    pub log: Vec<String>,
}

impl ProcessFaults {
    pub fn new(scenario: &Scenario) -> ProcessFaults {
        let mut pending = Vec::new();
        for f in &scenario.faults {
            match f {
                Fault::KillAgent {
                    agent,
                    at_s,
                    restart_after_s,
                } => {
                    pending.push((*at_s, Action::Kill(*agent)));
                    if let Some(r) = restart_after_s {
                        pending.push((at_s + r, Action::Restart(*agent)));
                    }
                }
                Fault::RestartRouter { at_s, down_s } => {
                    pending.push((*at_s, Action::RestartRouter(*down_s)))
                }
                Fault::Operator { action, at_s } => pending.push((
                    *at_s,
                    Action::Operator(match action {
                        OperatorFault::Land => OperatorAction::Land,
                        OperatorFault::EmergencyStop => OperatorAction::EmergencyStop,
                    }),
                )),
                _ => {}
            }
        }
        pending.sort_by(|a, b| a.0.total_cmp(&b.0));
        ProcessFaults {
            pending,
            log: Vec::new(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// The actions due at mission time `t_s`, in order; each is returned once.
    pub fn due(&mut self, t_s: f64) -> Vec<Action> {
        let k = self
            .pending
            .iter()
            .take_while(|(at, _)| *at <= t_s + 1e-9)
            .count();
        let due: Vec<(f64, Action)> = self.pending.drain(..k).collect();
        for (at, a) in &due {
            self.log
                .push(format!("{a:?} at {t_s:.2} s (scheduled {at:.2} s)"));
            // `restart_after_s` counts from the kill as it happened: the launcher polls
            // mission time, and a fast lock-step run can be well past `at` by then.
            if let Action::Kill(i) = a {
                let lag = t_s - at;
                if lag > 0.0 {
                    for (when, r) in &mut self.pending {
                        if matches!(r, Action::Restart(j) if j == i) {
                            *when += lag;
                        }
                    }
                    self.pending.sort_by(|a, b| a.0.total_cmp(&b.0));
                }
            }
        }
        due.into_iter().map(|(_, a)| a).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_in_mission_time_order() {
        let dir = std::env::temp_dir().join(format!("skein-pf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("f.toml"),
            "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'",
        )
        .unwrap();
        std::fs::write(
            dir.join("s.toml"),
            "formation='f.toml'\nduration_s=10\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\n\
             [vehicle]\nmax_speed=0.5\nradius=0.1\n\
             [[faults]]\nkind='kill_agent'\nagent=2\nat_s=2.0\nrestart_after_s=3.0\n\
             [[faults]]\nkind='restart_router'\nat_s=1.0\ndown_s=0.5\n\
             [[faults]]\nkind='stall_sensing'\nat_s=0.5\nduration_s=1\n",
        )
        .unwrap();
        let sc = Scenario::load(&dir.join("s.toml")).unwrap();
        let mut f = ProcessFaults::new(&sc);
        assert!(f.due(0.9).is_empty());
        assert_eq!(f.due(2.5), vec![Action::RestartRouter(0.5), Action::Kill(2)]);
        assert!(f.due(2.6).is_empty());
        // The kill happened 0.5 s late, so the restart (3 s after it) moves to 5.5 s.
        assert!(f.due(5.0).is_empty());
        assert_eq!(f.due(5.5), vec![Action::Restart(2)]);
        assert!(f.is_empty());
        assert_eq!(f.log.len(), 3);
    }
}
