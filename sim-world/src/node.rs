//! The world process on the bus: publishes every agent's measurement, collects their
//! commands, and advances the simulation in lock-step or real time.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use skein_bus::zenoh;
use skein_config::scenario::ClockMode;
use skein_protocol::{cmd_flags, encode, CmdVel, Keys, OperatorCmd, Phase, Summary};
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};

use crate::faults::SensingFaults;
use crate::intake::{check_command, check_operator, log_drop, IntakeCounters};
use crate::timing::{Lateness, PhaseTimers, TimingReport};
use crate::world::World;

pub struct WorldNode {
    pub world: World,
    pub bus: skein_bus::BusArgs,
    /// Where `summary.json` goes (the run directory).
    pub out_dir: Option<PathBuf>,
    /// How long to wait for every agent to come alive before starting.
    pub wait_agents: Duration,
}

/// Lock-step: re-send a step's measurement to an agent that has not answered after this.
/// A round trip normally takes about a millisecond; on a loaded 2-core machine zenoh does
/// drop the odd command (congestion control "drop" gives up after 1 ms), and waiting a
/// whole step deadline for it would stall the run.
const RESEND_AFTER: Duration = Duration::from_millis(25);

enum Event {
    /// A command and the instant the subscriber callback received it.
    Cmd(CmdVel, Instant),
    Alive(u32, bool),
    Operator(OperatorCmd),
}

impl WorldNode {
    pub async fn run(mut self) -> anyhow::Result<Summary> {
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open().await?;
        let n = self.world.n();
        let (tx, mut rx) = mpsc::unbounded_channel::<Event>();

        // Commands from every agent: the key names the sender, and a command whose body
        // claims another agent is dropped (with the ACL in place, a key can only be
        // published by its own agent).
        let ktx = tx.clone();
        let kkeys = keys.clone();
        let counters = std::sync::Arc::new(IntakeCounters::default());
        let kcount = counters.clone();
        let _cmd_sub = session
            .declare_subscriber(keys.cmd_vel_all())
            .callback(move |sample| {
                match check_command(
                    &kkeys,
                    sample.key_expr().as_str(),
                    &sample.payload().to_bytes(),
                    n,
                    &kcount,
                ) {
                    Ok(c) => {
                        let _ = ktx.send(Event::Cmd(c, Instant::now()));
                    }
                    Err(e) => log_drop(&kcount, &e),
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to commands: {e}"))?;
        let ltx = tx.clone();
        let lkeys = keys.clone();
        let _alive_sub = session
            .liveliness()
            .declare_subscriber(keys.alive_all())
            .history(true)
            .callback(move |sample| {
                if let Some(id) = lkeys.agent_id_of(sample.key_expr().as_str()) {
                    let alive = sample.kind() == zenoh::sample::SampleKind::Put;
                    let _ = ltx.send(Event::Alive(id, alive));
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?;
        let otx = tx.clone();
        let ocount = counters.clone();
        let _op_sub = session
            .declare_subscriber(keys.operator())
            .callback(
                move |sample| match check_operator(&sample.payload().to_bytes(), &ocount) {
                    Ok(c) => {
                        let _ = otx.send(Event::Operator(c));
                    }
                    Err(e) => log_drop(&ocount, &e),
                },
            )
            .await
            .map_err(|e| anyhow!("subscribe to operator: {e}"))?;
        drop(tx);

        // Real time: a late measurement is useless, drop it under congestion. Lock-step: the
        // next step waits for this one anyway, so make the router queue it rather than drop.
        let sensing_cc = match self.world.scenario().clock.mode {
            ClockMode::Realtime => CongestionControl::Drop,
            ClockMode::Lockstep => CongestionControl::Block,
        };
        // Not express: zenoh batches the fan-out of N measurements into a few writes. With
        // express every put is its own write and wake-up; `skein bench` measured the world's
        // publish phase at 20 agents at 1.4-1.9 ms per step with express and 0.03-0.1 ms
        // without, and lock-step twice as fast (BENCHMARKS.md). SKEIN_WORLD_SENSING_EXPRESS=1
        // restores express.
        let express = std::env::var("SKEIN_WORLD_SENSING_EXPRESS").is_ok_and(|v| v == "1");
        let mut sensing_pubs = Vec::with_capacity(n);
        for i in 0..n as u32 {
            sensing_pubs.push(
                session
                    .declare_publisher(keys.sensing(i))
                    .congestion_control(sensing_cc)
                    .priority(Priority::RealTime)
                    .express(express)
                    .await
                    .map_err(|e| anyhow!("declare sensing publisher: {e}"))?,
            );
        }
        let state_pub = session
            .declare_publisher(keys.world_state())
            .congestion_control(CongestionControl::Drop)
            .await
            .map_err(|e| anyhow!("declare state publisher: {e}"))?;

        // Wait for every agent before take-off: a vehicle without its controller stays on
        // the ground.
        let mut alive = BTreeSet::new();
        let deadline = Instant::now() + self.wait_agents;
        tracing::info!(agents = n, "waiting for agents");
        while alive.len() < n {
            let left = deadline.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, rx.recv()).await {
                Ok(Some(Event::Alive(id, true))) if (id as usize) < n => {
                    alive.insert(id);
                }
                Ok(Some(Event::Alive(id, false))) => {
                    alive.remove(&id);
                }
                Ok(Some(_)) => {}
                Ok(None) => return Err(anyhow!("session closed while waiting for agents")),
                Err(_) => {
                    let missing: Vec<String> = (0..n as u32)
                        .filter(|i| !alive.contains(i))
                        .map(|i| i.to_string())
                        .collect();
                    return Err(anyhow!(
                        "agents {} did not come alive within {:.0} s",
                        missing.join(", "),
                        self.wait_agents.as_secs_f64()
                    ));
                }
            }
        }
        // Liveliness says the agent process is up; its sensing subscription may still be on
        // its way to us. Start only when every sensing key has a subscriber, so step 0 is
        // not lost.
        for (i, p) in sensing_pubs.iter().enumerate() {
            loop {
                let matched = p.matching_status().await.map(|m| m.matching()).unwrap_or(false);
                if matched {
                    break;
                }
                if Instant::now() > deadline {
                    return Err(anyhow!(
                        "agent {i} is alive but not subscribed to its sensing key"
                    ));
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
        tracing::info!("all {n} agents alive; mission starts");

        let wall0 = Instant::now();
        let mode = self.world.scenario().clock.mode;
        let step_timeout = Duration::from_secs_f64(self.world.scenario().clock.step_timeout_s);
        let period = Duration::from_secs_f64(self.world.dt);
        let mut ticker = Ticker::new(period);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        let mut answered = vec![false; n];
        let mut faults = SensingFaults::new(self.world.scenario(), self.world.dt);
        // The sequence number each agent's answer must echo this step (None: nothing was
        // delivered to it, so nothing is waited for).
        let mut expect: Vec<Option<u64>> = vec![None; n];
        let mut last_phase = Phase::Waiting;
        let mut resent = 0u64;
        let mut timers = PhaseTimers::default();
        let mut lateness = Lateness::default();
        // Real time: the sequence number each agent's answer must echo for the previous
        // step, and the newest sequence number each agent has answered.
        let mut prev_expect: Vec<Option<u64>> = vec![None; n];
        let mut answered_seq: Vec<Option<u64>> = vec![None; n];

        while !self.world.done() {
            let mut scheduled = None;
            if mode == ClockMode::Realtime {
                let idle = Instant::now();
                tokio::select! {
                    at = ticker.tick() => {
                        lateness.tick(self.world.step, at, period);
                        scheduled = Some(at);
                    }
                    _ = &mut shutdown => { self.world.operator(skein_protocol::OperatorAction::Land); }
                }
                timers.idle += idle.elapsed();
            }
            // Lock-step with no live agent at all (every agent lost, or the router is
            // restarting): wait for one to come back rather than fly on without them.
            if mode == ClockMode::Lockstep && alive.is_empty() && self.world.phase() == Phase::Formation {
                tracing::warn!("no live agent; waiting for agents");
                match tokio::time::timeout(self.wait_agents, rx.recv()).await {
                    Ok(Some(Event::Alive(id, true))) if (id as usize) < n => {
                        tracing::info!(agent = id, "agent alive again");
                        alive.insert(id);
                    }
                    Ok(Some(Event::Operator(op))) => self.world.operator(op.action),
                    Ok(Some(_)) => {}
                    Ok(None) => return Err(anyhow!("session closed")),
                    Err(_) => {
                        return Err(anyhow!(
                            "no agent alive for {:.0} s",
                            self.wait_agents.as_secs_f64()
                        ))
                    }
                }
                continue;
            }
            // 1. Publish step k's measurements (through the scripted sensing faults).
            let k = self.world.step;
            let t_s = self.world.t_s();
            if faults.stalled(t_s) && mode == ClockMode::Lockstep {
                // A stall is a wall-clock event for the agents (their staleness limit is in
                // seconds): pace the world in real time while it lasts.
                tokio::time::sleep(period).await;
            }
            let t_sense = Instant::now();
            prev_expect.clone_from(&expect);
            let sensing: Vec<Option<Vec<u8>>> = faults
                .apply(t_s, self.world.sense_all())
                .into_iter()
                .enumerate()
                .map(|(i, s)| {
                    expect[i] = s.as_ref().map(|s| s.seq);
                    s.as_ref().map(encode)
                })
                .collect();
            let t_publish = Instant::now();
            timers.sense += t_publish - t_sense;
            for (p, s) in sensing_pubs.iter().zip(&sensing) {
                let Some(s) = s else { continue };
                if let Err(e) = p.put(s.as_slice()).await {
                    tracing::warn!("publish sensing: {e}");
                }
            }
            let mut last_send = Instant::now();
            timers.publish += last_send - t_publish;
            if let Some(at) = scheduled {
                lateness.phases(at, t_sense, last_send);
            }
            // 2. Collect commands. Lock-step: until every live agent answered step k (or
            // the deadline). Real time: whatever has arrived; the latest command wins.
            answered.iter_mut().for_each(|a| *a = false);
            let step_deadline = Instant::now() + step_timeout;
            loop {
                let waiting = |i: usize| alive.contains(&(i as u32)) && expect[i].is_some() && !answered[i];
                let pending = match mode {
                    ClockMode::Lockstep => (0..n).any(waiting),
                    ClockMode::Realtime => false,
                };
                if pending && last_send.elapsed() >= RESEND_AFTER {
                    // A measurement or its answer was lost: send the same bytes again (the
                    // agent answers a repeat with the command it already computed).
                    last_send = Instant::now();
                    for i in (0..n).filter(|&i| waiting(i)) {
                        resent += 1;
                        tracing::debug!(step = k, agent = i, "re-sending measurement");
                        if let Some(s) = &sensing[i] {
                            let _ = sensing_pubs[i].put(s.as_slice()).await;
                        }
                    }
                }
                let ev = if pending {
                    let left = step_deadline
                        .saturating_duration_since(Instant::now())
                        .min(RESEND_AFTER.saturating_sub(last_send.elapsed()));
                    tokio::select! {
                        r = tokio::time::timeout(left, rx.recv()) => match r {
                            Ok(Some(ev)) => ev,
                            Ok(None) => return Err(anyhow!("session closed")),
                            Err(_) if Instant::now() >= step_deadline => { self.world.note_late_step(); break; }
                            Err(_) => continue,
                        },
                        _ = &mut shutdown => { self.world.operator(skein_protocol::OperatorAction::Land); break; }
                    }
                } else {
                    match rx.try_recv() {
                        Ok(ev) => ev,
                        Err(_) => break,
                    }
                };
                match ev {
                    Event::Cmd(c, received) => {
                        let stale = c.flags & cmd_flags::STALE != 0;
                        if mode == ClockMode::Realtime && !stale {
                            lateness.command(c.seq, received, k);
                            let a = &mut answered_seq[c.agent as usize];
                            *a = Some(a.map_or(c.seq, |s| s.max(c.seq)));
                        }
                        let for_this_step = Some(c.seq) == expect[c.agent as usize] && !stale;
                        match mode {
                            // In lock-step only the answer to step k counts; anything else is
                            // a leftover from an earlier step. A stale-watchdog command (the
                            // agent lost its measurements) is applied but answers nothing.
                            ClockMode::Lockstep if for_this_step => {
                                answered[c.agent as usize] = true;
                                self.world.command(&c);
                            }
                            ClockMode::Lockstep if stale => {
                                self.world.command(&c);
                            }
                            ClockMode::Lockstep => {}
                            ClockMode::Realtime => {
                                self.world.command(&c);
                            }
                        }
                    }
                    Event::Alive(id, true) => {
                        if (id as usize) < n && alive.insert(id) {
                            tracing::info!(agent = id, "agent alive again");
                        }
                    }
                    Event::Alive(id, false) => {
                        if alive.remove(&id) {
                            tracing::warn!(agent = id, "agent lost (liveliness)");
                        }
                    }
                    Event::Operator(op) => {
                        tracing::info!(action = ?op.action, "operator command");
                        self.world.operator(op.action);
                    }
                }
            }
            if mode == ClockMode::Realtime {
                // Step k-1's commands are applied now: count the agents still without one.
                let missed = (0..n)
                    .filter(|&i| matches!(prev_expect[i], Some(s) if answered_seq[i].is_none_or(|a| a < s)))
                    .count();
                lateness.missed(missed as u64);
            }
            // 3. Advance and publish ground truth.
            let t_advance = Instant::now();
            timers.collect += t_advance - last_send;
            self.world.advance();
            if self.world.phase() != last_phase {
                last_phase = self.world.phase();
                tracing::info!(phase = ?last_phase, t = self.world.t_s(), err = self.world.formation_error(), "phase");
            }
            let _ = state_pub.put(encode(&self.world.state())).await;
            timers.advance += t_advance.elapsed();
            timers.steps += 1;
        }

        if resent > 0 {
            tracing::warn!(resent, "measurements re-sent after a lost message");
        }
        let mut summary = self.world.summary(wall0.elapsed().as_secs_f64());
        summary.faults = self
            .world
            .scenario()
            .faults
            .iter()
            .filter(|f| !f.is_process_fault())
            .map(|f| f.describe())
            .collect();
        summary.dropped_commands = counters.snapshot();
        if !faults.is_empty() {
            tracing::info!(counters = ?faults.counters, "sensing faults applied");
        }
        let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
        let timing = TimingReport {
            clock: summary.clock.clone(),
            agents: n,
            rate_hz: 1.0 / self.world.dt,
            steps: timers.steps,
            wall_time_s: summary.wall_time_s,
            sim_time_s: summary.sim_time_s,
            steps_per_s: timers.steps as f64 / summary.wall_time_s.max(1e-9),
            real_time_factor: summary.sim_time_s / summary.wall_time_s.max(1e-9),
            phase_us: timers.means_us(),
            resent,
            lateness: (mode == ClockMode::Realtime).then(|| lateness.report()),
        };
        if let Some(dir) = &self.out_dir {
            let p = dir.join("timing.json");
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let text = serde_json::to_string_pretty(&timing).expect("timing serialises");
            std::fs::write(&p, text + "\n").with_context(|| format!("writing {}", p.display()))?;
        }
        if let Some(dir) = &self.out_dir {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let p = dir.join("summary.json");
            std::fs::write(&p, json.clone() + "\n").with_context(|| format!("writing {}", p.display()))?;
        }
        let _ = session.put(keys.summary(), json).await;
        let _ = session.close().await;
        Ok(summary)
    }
}

/// The real-time clock: tick `k` is due at `T_0 + k * period`. tokio's timers fire on a
/// 1 ms wheel and round deadlines up, which measured about 1 ms of wake-up delay per tick
/// (`skein bench`); so the ticker sleeps with tokio until shortly before the deadline and
/// then with the OS's precise sleep for the rest. A tick the world overran is skipped,
/// never bunched.
struct Ticker {
    t0: Option<Instant>,
    k: u32,
    period: Duration,
}

/// The part of each wait slept precisely rather than on tokio's 1 ms wheel.
const FINE_SLEEP: Duration = Duration::from_millis(2);

impl Ticker {
    fn new(period: Duration) -> Ticker {
        Ticker {
            t0: None,
            k: 0,
            period,
        }
    }

    /// Wait for the next tick; returns the instant it was due.
    async fn tick(&mut self) -> Instant {
        let t0 = *self.t0.get_or_insert_with(Instant::now);
        let mut due = t0 + self.period * self.k;
        let coarse = due.checked_sub(FINE_SLEEP).unwrap_or(due);
        tokio::time::sleep_until(coarse.into()).await;
        let left = due.saturating_duration_since(Instant::now());
        if !left.is_zero() {
            tokio::task::block_in_place(|| std::thread::sleep(left));
        }
        let late = Instant::now().saturating_duration_since(due);
        if late >= self.period {
            // Overran: skip the ticks already past.
            let skip = (late.as_nanos() / self.period.as_nanos()) as u32;
            self.k += skip;
            due += self.period * skip;
        }
        self.k += 1;
        due
    }
}
