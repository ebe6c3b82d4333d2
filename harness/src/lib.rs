//! The whole closed loop in one process, for research and tests: the simulated world, the
//! sensing pipeline (direct, or the fake Vicon and the sensing service's logic) and N agent
//! controllers, stepped in lock-step by the same protocol machine the world process uses
//! ([`skein_sim::lockstep::Lockstep`]).
//!
//! Every piece is the code the process mode runs, called directly instead of over Zenoh:
//! the world ([`skein_sim::World`]), the sensing faults and outputs
//! ([`skein_sim::outputs`]), the sensing service ([`skein_sensing::service`]) and each
//! agent ([`skein_agent::core::AgentCore`], fed the measurement it would receive, in memory
//! rather than as bytes, through the same checks). So for
//! the same scenario and seed, a lock-step run here gives bit-identical `final_positions`
//! and the same summary as `skein run` (`tests/tests/inprocess.rs` checks it), tens of
//! times faster, with no router and no processes.
//!
//! What only the process mode can do: kill an agent *process* or restart the router
//! (here a `kill_agent` fault silences the agent at mission time instead, which the
//! process mode does on a wall-clock poll, so those runs are not compared), and stall the
//! sensing service (a stall is a wall-clock event for the agents' staleness watchdog;
//! refused here). Operator faults fire at exact mission time here, and on a poll of the
//! world's state in the process mode.

use std::path::Path;
use std::time::{Duration, Instant};

use skein_agent::core::{AgentCore, Reply};
use skein_config::scenario::{ClockMode, Fault, OperatorFault};
use skein_config::{AgentConfig, GainsFile, Scenario};
use skein_protocol::{decode, encode, AgentStatus, MocapFrame, OperatorAction, Phase, Sensing, Summary};
use skein_sensing::service::SensingService;
use skein_sim::faults::SensingFaults;
use skein_sim::lockstep::{Decision, Lockstep};
use skein_sim::{outputs, World};

#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error("{0}")]
    Start(#[from] skein_sim::world::StartError),
    #[error("{0}")]
    Config(#[from] skein_config::ConfigError),
    #[error("the in-process mode cannot {what}: only the process mode can (skein run without --in-process)")]
    Unsupported { what: String },
    #[error("no agent alive in the formation phase at t = {t_s:.2} s, and none will come back")]
    NoAgent { t_s: f64 },
}

/// The outcome of one in-process mission.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub summary: Summary,
    /// Each agent's counters at the end (as its status key would report them).
    pub agents: Vec<AgentStatus>,
    /// `maneuvers.csv` of a mission with maneuvers (see `skein_sim::outputs`).
    pub maneuvers_csv: Option<String>,
}

/// A fault carried out at mission time.
#[derive(Debug, Clone, Copy)]
enum Timed {
    Kill { agent: u32, restart_at_s: Option<f64> },
    Restart { agent: u32 },
    Operator(OperatorAction),
}

/// Check that the in-process mode can run this scenario.
pub fn check(scenario: &Scenario) -> Result<(), HarnessError> {
    if scenario.clock.mode != ClockMode::Lockstep {
        return Err(HarnessError::Unsupported {
            what: "run in real time (it is lock-step only)".into(),
        });
    }
    for f in &scenario.faults {
        match f {
            Fault::RestartRouter { .. } => {
                return Err(HarnessError::Unsupported {
                    what: "restart a router (there is none)".into(),
                })
            }
            Fault::StallSensing { .. } => {
                return Err(HarnessError::Unsupported {
                    what: "stall the sensing service (a wall-clock event for the agents' watchdog)".into(),
                })
            }
            _ => {}
        }
    }
    Ok(())
}

/// Fly `scenario` with `gains` (the file at `gains_path`, named in errors) to the end.
pub fn run(scenario: Scenario, gains: &GainsFile, gains_path: &Path) -> Result<Outcome, HarnessError> {
    check(&scenario)?;
    let n = scenario.formation.n();
    let configs: Vec<AgentConfig> = (0..n as u32)
        .map(|i| AgentConfig::from_scenario(&scenario, i, gains_path))
        .collect();
    for c in &configs {
        c.validate(&scenario.path)?;
    }
    let spawn = |i: u32| AgentCore::new(&configs[i as usize], gains.clone(), gains_path);
    let mut agents: Vec<Option<AgentCore>> = Vec::with_capacity(n);
    for i in 0..n as u32 {
        agents.push(Some(spawn(i)?));
    }
    // Counters of agents that were killed, carried over (a restarted process would start
    // from zero, but the study wants the totals).
    let mut schedule: Vec<(f64, Timed)> = scenario
        .faults
        .iter()
        .filter_map(|f| match *f {
            Fault::KillAgent {
                agent,
                at_s,
                restart_after_s,
            } => Some((
                at_s,
                Timed::Kill {
                    agent,
                    restart_at_s: restart_after_s.map(|r| at_s + r),
                },
            )),
            Fault::Operator { action, at_s } => Some((
                at_s,
                Timed::Operator(match action {
                    OperatorFault::Land => OperatorAction::Land,
                    OperatorFault::EmergencyStop => OperatorAction::EmergencyStop,
                }),
            )),
            _ => None,
        })
        .collect();
    let vicon = scenario.sensing.source == skein_config::scenario::SensingSource::Vicon;
    let mut svc = vicon.then(|| SensingService::new(&scenario));
    let step_timeout = Duration::from_secs_f64(scenario.clock.step_timeout_s);
    let mut world = World::new(scenario)?;
    let mut faults = SensingFaults::new(world.scenario(), world.dt);
    let mut proto = Lockstep::new(n, vicon, skein_sim::node::RESEND_AFTER, step_timeout);
    for i in 0..n as u32 {
        proto.set_alive(i, true);
    }
    proto.set_sensing_alive(vicon);
    let wall0 = Instant::now();
    // The protocol's clock never moves here: every answer is in before it is polled.
    let now = Duration::ZERO;
    // Each agent's measurement this step, if it gets one. It is handed over in memory,
    // not as bytes: encoding and decoding it would only give the same values back
    // (postcard writes an f64 as its 8 bytes), and the agent runs the same checks on it
    // as on a payload (`AgentCore::on_sensing`).
    let mut inbox: Vec<Option<Sensing>> = vec![None; n];

    while !world.done() {
        let t = world.t_s();
        schedule.sort_by(|a, b| a.0.total_cmp(&b.0));
        while schedule.first().is_some_and(|(at, _)| *at <= t + 1e-9) {
            let (_, what) = schedule.remove(0);
            match what {
                Timed::Kill { agent, restart_at_s } => {
                    if let Some(slot) = agents.get_mut(agent as usize) {
                        *slot = None;
                        proto.set_alive(agent, false);
                        if let Some(r) = restart_at_s {
                            schedule.push((r, Timed::Restart { agent }));
                        }
                    }
                }
                Timed::Restart { agent } => {
                    agents[agent as usize] = Some(spawn(agent)?);
                    proto.set_alive(agent, true);
                }
                Timed::Operator(a) => {
                    // A scripted operator fault is land or e-stop, which cannot be refused.
                    let _ = world.operator(a);
                }
            }
        }
        if proto.alive_count() == 0 && world.phase() == Phase::Formation {
            // The world process waits for an agent to come back with mission time frozen;
            // so does this, by carrying out the next restart now.
            match schedule
                .iter()
                .position(|(_, w)| matches!(w, Timed::Restart { .. }))
            {
                Some(k) => {
                    schedule[k].0 = t;
                    continue;
                }
                None => return Err(HarnessError::NoAgent { t_s: t }),
            }
        }
        let k = world.step;
        if let Some(svc) = &mut svc {
            // The frames cross the bus in the process mode: encode and decode them here
            // too, so the sensing service sees exactly what it would have received.
            let frames: Vec<MocapFrame> = world
                .mocap_frames()
                .iter()
                .filter_map(|f| decode::<MocapFrame>(&encode(f)).ok())
                .collect();
            proto.begin(k, None, now);
            let (out, tick) = svc.step(k, world.t_ns(), frames.iter());
            inbox.iter_mut().for_each(|b| *b = None);
            for s in out {
                if let Some(b) = inbox.get_mut(s.agent as usize) {
                    *b = Some(s);
                }
            }
            if let Some(apply) = proto.sensing_tick(&tick) {
                for c in &apply {
                    world.command(c);
                }
                world.note_sensing_status(tick.status);
            }
        } else {
            let delivered = outputs::deliver_direct(&mut world, &mut faults);
            proto.begin(k, Some(outputs::expectations(&delivered)), now);
            inbox = delivered;
        }
        let t_wall = Instant::now();
        for (agent, s) in agents.iter_mut().zip(inbox.iter_mut()) {
            let (Some(agent), Some(s)) = (agent, s.take()) else {
                continue;
            };
            if let Ok(Reply::Command(c)) = agent.on_sensing(s, t_wall) {
                if let Some(c) = proto.answer(&c, false) {
                    world.command(&c);
                }
            }
        }
        match proto.poll(now) {
            Decision::Complete => {}
            // An agent dropped its measurement (it would again on every re-send): the
            // process mode waits out the deadline and marks the step late; so does this,
            // without the wait.
            _ => world.note_late_step(),
        }
        world.advance();
    }
    let summary = outputs::summary(&world, wall0.elapsed().as_secs_f64(), Default::default());
    Ok(Outcome {
        summary,
        maneuvers_csv: outputs::maneuvers_csv(&world),
        agents: agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                a.as_ref().map_or(
                    AgentStatus {
                        agent: i as u32,
                        ..Default::default()
                    },
                    |a| a.counters(),
                )
            })
            .collect(),
    })
}

/// [`run`] with the gains file read from `gains_path`.
pub fn run_file(scenario: Scenario, gains_path: &Path) -> Result<Outcome, HarnessError> {
    let gains = GainsFile::load(gains_path)?;
    run(scenario, &gains, gains_path)
}
