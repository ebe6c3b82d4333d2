//! From start-up to the world's exit: what the launcher does while a local mission flies,
//! one role per part.
//!
//! - [`Heard`]: what the launcher hears on the bus (the world's state, who is alive); it is
//!   a client with the operator's rights.
//! - [`Interrupts`]: Ctrl-C relayed as land, then emergency stop, then kill.
//! - [`CpuMeter`]: the processes' CPU time from /proc, at the end and once in flight.
//! - [`Restarts`]: the crash policy (`--restart-crashed`): back off, give up after
//!   [`MAX_RESTARTS`].
//! - [`carry_out`]: a scripted process fault, at its mission time.
//! - [`supervise`]: the loop that polls them all every 10-100 ms.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use skein_bus::zenoh;
use skein_protocol::{decode, encode, Keys, OperatorAction, OperatorCmd, WorldState};

use crate::acl::Role;
use crate::faults::{Action, ProcessFaults};
use crate::mission::{cpu_seconds, CpuTimes, MissionSpec, Startup};
use crate::progress::MissionProgress;
use crate::runinfo::{self, RunInfo};
use crate::swarm::{Member, Swarm};

/// After this many restarts a member is left down.
pub const MAX_RESTARTS: u32 = 10;

/// What [`supervise`] found.
pub struct Supervised {
    pub early_exits: Vec<(u32, String)>,
    pub startup: Startup,
    /// The scripted process faults carried out, as they happened.
    pub faults_log: Vec<String>,
    pub cpu: CpuTimes,
    pub cpu_in_flight: Option<(u64, CpuTimes)>,
}

/// What the launcher hears on the bus.
#[derive(Default)]
pub struct Heard {
    pub state: Option<WorldState>,
    pub alive: BTreeSet<u32>,
}

/// The launcher's subscriptions, kept alive as long as this is.
struct Listening {
    heard: Arc<Mutex<Heard>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Listening {
    async fn open(session: &zenoh::Session, keys: &Keys) -> anyhow::Result<Listening> {
        let heard: Arc<Mutex<Heard>> = Arc::default();
        let sink = heard.clone();
        let state = session
            .declare_subscriber(keys.world_state())
            .callback(move |s| {
                if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                    sink.lock().unwrap_or_else(|e| e.into_inner()).state = Some(ws);
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to world state: {e}"))?;
        let sink = heard.clone();
        let akeys = keys.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(keys.alive_all())
            .history(true)
            .callback(move |s| {
                if let Some(id) = akeys.agent_id_of(s.key_expr().as_str()) {
                    let mut h = sink.lock().unwrap_or_else(|e| e.into_inner());
                    if s.kind() == zenoh::sample::SampleKind::Put {
                        h.alive.insert(id);
                    } else {
                        h.alive.remove(&id);
                    }
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?;
        Ok(Listening {
            heard,
            _subs: vec![state, alive],
        })
    }

    fn heard(&self) -> std::sync::MutexGuard<'_, Heard> {
        self.heard.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Ctrl-C (or SIGTERM): the first lands, the second is an emergency stop, the third (or
/// any before the mission flies) stops every process.
#[derive(Default)]
pub struct Interrupts {
    count: u64,
}

impl Interrupts {
    /// The operator action for one more interrupt, or `None` to stop everything.
    pub fn next(&mut self, flying: bool) -> Option<OperatorAction> {
        self.count += 1;
        match self.count {
            _ if !flying => None,
            1 => Some(OperatorAction::Land),
            2 => Some(OperatorAction::EmergencyStop),
            _ => None,
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }
}

/// CPU time of the swarm's processes. The world is reaped before its time could be read
/// after the end, so it is polled; agents and the router only grow.
#[derive(Default)]
pub struct CpuMeter {
    world_s: f64,
    others: CpuTimes,
    in_flight: Option<(u64, CpuTimes)>,
}

impl CpuMeter {
    fn now(&self) -> CpuTimes {
        CpuTimes {
            world_s: self.world_s,
            launcher_s: cpu_seconds("self").unwrap_or(0.0),
            ..self.others
        }
    }

    fn poll_world(&mut self, swarm: &Swarm) {
        if let Some(c) = swarm.pid(Member::World).and_then(|p| cpu_seconds(&p.to_string())) {
            self.world_s = c;
        }
    }

    /// Read every member; `flying_step` is the world's step once it flies, for the one
    /// in-flight reading (what start-up cost is then left out).
    fn poll(&mut self, swarm: &Swarm, flying_step: Option<u64>) {
        let cpu_of = |m: Member| swarm.pid(m).and_then(|p| cpu_seconds(&p.to_string()));
        self.others.agents_s = (0..swarm.agents() as u32)
            .filter_map(|i| cpu_of(Member::Agent(i)))
            .sum::<f64>()
            .max(self.others.agents_s);
        if let Some(c) = cpu_of(Member::Router) {
            self.others.router_s = c;
        }
        if self.in_flight.is_none() {
            if let Some(step) = flying_step {
                self.in_flight = Some((step, self.now()));
            }
        }
    }
}

/// Which crashed members to restart, and when (`--restart-crashed`).
#[derive(Default)]
pub struct Restarts {
    pending: Vec<(Member, Instant)>,
}

impl Restarts {
    /// A member crashed after `restarts` restarts already: schedule the next one, backing
    /// off (a member that crashes at once should not spin), or give up.
    pub fn crashed(&mut self, who: Member, restarts: u32, now: Instant) -> bool {
        if restarts >= MAX_RESTARTS {
            return false;
        }
        let delay = Duration::from_millis(250 << restarts.min(4));
        self.pending.push((who, now + delay));
        true
    }

    /// `who` crashed: schedule its restart, or say that it stays down.
    pub fn schedule(&mut self, who: Member, swarm: &Swarm) {
        let k = swarm.restarts.get(&who).copied().unwrap_or(0);
        if !self.crashed(who, k, Instant::now()) {
            eprintln!("skein: {who} crashed {k} times; leaving it down");
        }
    }

    /// Restart every member whose restart is due now, and say so.
    pub async fn restart_due(&mut self, swarm: &mut Swarm) -> anyhow::Result<()> {
        for who in self.due(Instant::now()) {
            swarm.restart(who).await?;
            eprintln!(
                "skein: restarted the {who} (restart {})",
                swarm.restarts.get(&who).copied().unwrap_or(0)
            );
        }
        Ok(())
    }

    /// The members whose restart is due now (removed from the schedule).
    pub fn due(&mut self, now: Instant) -> Vec<Member> {
        let due = self
            .pending
            .iter()
            .filter(|(_, at)| *at <= now)
            .map(|(w, _)| *w)
            .collect();
        self.pending.retain(|(_, at)| *at > now);
        due
    }
}

/// Carry out one scripted process fault.
async fn carry_out(
    action: Action,
    swarm: &mut Swarm,
    operator: &zenoh::pubsub::Publisher<'_>,
    endpoint: &str,
    scripted_restarts: &mut u32,
    seq: u64,
) -> anyhow::Result<()> {
    match action {
        Action::Kill(i) => swarm.kill(Member::Agent(i)),
        Action::Restart(i) => {
            *scripted_restarts += 1;
            swarm.restart_as(
                Member::Agent(i),
                &format!("agent-{i}-restart-{scripted_restarts}"),
            )?;
        }
        Action::RestartRouter(down_s) => {
            swarm.stop(Member::Router, Duration::from_secs(1)).await;
            tokio::time::sleep(Duration::from_secs_f64(down_s)).await;
            swarm.restart(Member::Router).await?;
            tracing::warn!(%endpoint, "router up again");
        }
        Action::Operator(action) => {
            let _ = operator.put(encode(&OperatorCmd { seq, action })).await;
        }
    }
    Ok(())
}

/// The launcher's operator side of a local run (simulated or on hardware): the publisher of
/// operator commands, and the run's `run.json` that lets `skein land`, `skein status` and
/// the other commands find it (and, with `announce`, make it the current run).
pub(crate) async fn operator_desk<'a>(
    spec: &MissionSpec,
    keys: &Keys,
    endpoint: &str,
    session: &'a zenoh::Session,
    agents: usize,
) -> anyhow::Result<zenoh::pubsub::Publisher<'a>> {
    let operator = session
        .declare_publisher(keys.operator())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::InteractiveHigh)
        .await
        .map_err(|e| anyhow!("declare operator publisher: {e}"))?;
    let sdir = std::path::absolute(spec.run_dir.join("secrets"))?;
    RunInfo {
        swarm: spec.swarm.clone(),
        connect: vec![endpoint.to_owned()],
        operator_config: sdir.join(format!("{}.json5", Role::Operator.user())),
        observer_config: sdir.join(format!("{}.json5", Role::Observer.user())),
        agents,
        kind: "local".into(),
        launcher_pid: Some(std::process::id()),
    }
    .write(&spec.run_dir)?;
    if spec.announce {
        runinfo::set_current(&spec.run_dir)?;
    }
    Ok(operator)
}

/// From start-up to the world's exit: watch, report crashes, restart if asked, carry out
/// scripted faults, relay Ctrl-C as land / emergency stop.
pub async fn supervise(
    spec: &MissionSpec,
    keys: &Keys,
    endpoint: &str,
    session: &zenoh::Session,
    swarm: &mut Swarm,
) -> anyhow::Result<Supervised> {
    let n = swarm.agents();
    let listening = Listening::open(session, keys).await?;
    let operator = operator_desk(spec, keys, endpoint, session, n).await?;

    let mut early_exits: Vec<(u32, String)> = Vec::new();
    let mut startup = Startup::default();
    let mut restarts = Restarts::default();
    // Scripted faults are timed on mission time, which runs fast in lock-step: poll often.
    let period = if spec.scenario.faults.is_empty() { 100 } else { 10 };
    let mut tick = tokio::time::interval(Duration::from_millis(period));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut progress = MissionProgress::new(&spec.scenario, spec.progress);
    let mut interrupts = Interrupts { count: 0 };
    let mut faults = ProcessFaults::new(&spec.scenario);
    let mut scripted_restarts = 0u32;
    let mut cpu = CpuMeter::default();
    use tokio::signal::unix::{signal, SignalKind};
    let mut interrupt = signal(SignalKind::interrupt())?;
    let mut terminate = signal(SignalKind::terminate())?;
    loop {
        let interrupted = tokio::select! {
            _ = interrupt.recv() => true,
            _ = terminate.recv() => true,
            _ = tick.tick() => false,
        };
        if interrupted {
            let flying = listening.heard().state.is_some();
            let Some(action) = interrupts.next(flying) else {
                eprintln!("skein: stopping every process");
                bail!("interrupted before the mission ended");
            };
            eprintln!("skein: {action:?} requested (Ctrl-C again for emergency stop, a third time to kill)");
            let cmd = OperatorCmd {
                seq: interrupts.count(),
                action,
            };
            let _ = operator.put(encode(&cmd)).await;
            continue;
        }
        cpu.poll_world(swarm);
        if let Some(st) = swarm.world_status() {
            if !st.success() {
                bail!(
                    "the world exited with {st}:\n{}",
                    swarm.log_tail(Member::World, 15)
                );
            }
            progress.finish();
            return Ok(Supervised {
                early_exits,
                startup,
                faults_log: faults.log,
                cpu: cpu.now(),
                cpu_in_flight: cpu.in_flight,
            });
        }
        let (flying_step, t) = {
            let h = listening.heard();
            let ws = h.state.as_ref();
            (ws.map(|ws| ws.step), ws.map(|ws| ws.t_ns as f64 * 1e-9))
        };
        cpu.poll(swarm, flying_step);
        if let Some(t) = t {
            for action in faults.due(t) {
                tracing::warn!(?action, t, "fault");
                let seq = 1000 + faults.log.len() as u64;
                carry_out(action, swarm, &operator, endpoint, &mut scripted_restarts, seq).await?;
            }
        }
        for exit in swarm.exited() {
            let how = format!("{}; see {}", exit.status, exit.log.display());
            match exit.who {
                Member::World => {}
                _ if exit.intended => {}
                Member::Sensing | Member::MocapBridge | Member::RadioBridge(_) => {
                    eprintln!("skein: the {} exited ({how})", exit.who);
                }
                Member::Agent(i) => {
                    eprintln!("skein: agent {i} exited early ({how})");
                    early_exits.push((i, how));
                }
                Member::Router => {
                    eprintln!("skein: the router exited ({how})");
                    if !spec.restart_crashed {
                        bail!("the router exited during the mission (use --restart-crashed to restart it)");
                    }
                }
            }
            if spec.restart_crashed && !exit.intended && exit.who != Member::World {
                restarts.schedule(exit.who, swarm);
            }
        }
        restarts.restart_due(swarm).await?;

        let h = listening.heard();
        if startup.agents_alive_s.is_none() && h.alive.len() >= n {
            startup.agents_alive_s = Some(spec.t0.elapsed().as_secs_f64());
        }
        if startup.mission_start_s.is_none() && h.state.is_some() {
            let t = spec.t0.elapsed().as_secs_f64();
            startup.mission_start_s = Some(t);
            startup.agents_alive_s.get_or_insert(t);
            if spec.announce || spec.progress {
                println!(
                    "  swarm up: {n} agents alive after {:.2} s, mission started after {t:.2} s",
                    startup.agents_alive_s.unwrap_or(t)
                );
            }
            if spec.announce {
                announce(&spec.run_dir, endpoint);
            }
        }
        if let Some(ws) = &h.state {
            progress.update(ws, spec.t0.elapsed());
        }
    }
}

fn announce(run_dir: &std::path::Path, endpoint: &str) {
    println!("  router {endpoint}; run directory {}", run_dir.display());
    println!("  from another terminal: `skein status`, `skein land`, `skein estop`; Ctrl-C here lands");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interrupts_land_then_stop_then_kill() {
        let mut i = Interrupts { count: 0 };
        assert_eq!(i.next(true), Some(OperatorAction::Land));
        assert_eq!(i.next(true), Some(OperatorAction::EmergencyStop));
        assert_eq!(i.next(true), None);
        let mut j = Interrupts { count: 0 };
        assert_eq!(j.next(false), None, "nothing flies yet: stop at once");
    }

    #[test]
    fn restarts_back_off_then_give_up() {
        let t0 = Instant::now();
        let mut r = Restarts::default();
        assert!(r.crashed(Member::Agent(1), 0, t0));
        assert!(r.due(t0).is_empty(), "not at once");
        assert_eq!(r.due(t0 + Duration::from_millis(250)), vec![Member::Agent(1)]);
        assert!(r.due(t0 + Duration::from_secs(9)).is_empty(), "taken");
        // The fourth restart waits 250 ms << 3 = 2 s; the delay stops growing at 4 s.
        assert!(r.crashed(Member::Agent(1), 3, t0));
        assert!(r.due(t0 + Duration::from_millis(1999)).is_empty());
        assert_eq!(r.due(t0 + Duration::from_secs(2)).len(), 1);
        assert!(!r.crashed(Member::Router, MAX_RESTARTS, t0), "left down");
    }
}
