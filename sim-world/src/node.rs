//! The world process on the bus: publishes what the agents' sensors see (their
//! measurements directly, or mocap frames for the sensing service), collects their
//! commands, and advances the simulation in lock-step or real time.
//!
//! Lock-step, one step k:
//! - direct: publish measurement k to each agent measured now, wait for their commands
//!   with `seq = k`;
//! - vicon: publish the mocap frames due by step k, then a [`SimTick`] k; the sensing
//!   service answers with a [`SensingTick`] k naming the agents it measured (`seq = k`);
//!   wait for those agents' commands.
//!
//! Then advance. A missing answer is chased by re-sending (measurements, or the tick) every
//! [`RESEND_AFTER`], up to the step deadline. Nothing depends on wall-clock timing, so a
//! seeded run repeats exactly.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use skein_bus::zenoh;
use skein_config::scenario::ClockMode;
use skein_protocol::{
    cmd_flags, decode, encode, CmdVel, Keys, OperatorCmd, Phase, SensingStatus, SensingTick, SimTick, Summary,
};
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
    /// How long to wait for every agent (and the sensing service) to come alive.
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
    SensingAlive(bool),
    SensingTick(SensingTick),
    SensingStatus(SensingStatus),
    Operator(OperatorCmd),
}

impl WorldNode {
    pub async fn run(mut self) -> anyhow::Result<Summary> {
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open_fanout().await?;
        let n = self.world.n();
        let vicon = self.world.uses_mocap();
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
        let sensing_alive_key = keys.alive_sensing();
        let _alive_sub = session
            .liveliness()
            .declare_subscriber(format!("{}/alive/**", keys.prefix()))
            .history(true)
            .callback(move |sample| {
                let alive = sample.kind() == zenoh::sample::SampleKind::Put;
                if sample.key_expr().as_str() == sensing_alive_key {
                    let _ = ltx.send(Event::SensingAlive(alive));
                } else if let Some(id) = lkeys.agent_id_of(sample.key_expr().as_str()) {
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
        let stx = tx.clone();
        let _stick_sub = session
            .declare_subscriber(keys.sensing_tick())
            .callback(
                move |sample| match decode::<SensingTick>(&sample.payload().to_bytes()) {
                    Ok(t) => {
                        let _ = stx.send(Event::SensingTick(t));
                    }
                    Err(e) => tracing::warn!("dropped sensing tick: {e}"),
                },
            )
            .await
            .map_err(|e| anyhow!("subscribe to sensing ticks: {e}"))?;
        let sstx = tx.clone();
        let _sstatus_sub = session
            .declare_subscriber(keys.sensing_status())
            .callback(move |sample| {
                if let Ok(s) = decode::<SensingStatus>(&sample.payload().to_bytes()) {
                    let _ = sstx.send(Event::SensingStatus(s));
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to sensing status: {e}"))?;
        drop(tx);

        // Real time: a late measurement (or frame) is useless, drop it under congestion.
        // Lock-step: the next step waits for this one anyway, so make the router queue it
        // rather than drop.
        let mode = self.world.scenario().clock.mode;
        let cc = match mode {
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
        if !vicon {
            for i in 0..n as u32 {
                sensing_pubs.push(
                    session
                        .declare_publisher(keys.sensing(i))
                        .congestion_control(cc)
                        .priority(Priority::RealTime)
                        .express(express)
                        .await
                        .map_err(|e| anyhow!("declare sensing publisher: {e}"))?,
                );
            }
        }
        // Frames and ticks share one priority, so a tick never overtakes its frames.
        let frame_pub = session
            .declare_publisher(keys.mocap_frame())
            .congestion_control(cc)
            .priority(Priority::RealTime)
            .express(true)
            .await
            .map_err(|e| anyhow!("declare mocap publisher: {e}"))?;
        let tick_pub = session
            .declare_publisher(keys.world_tick())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .await
            .map_err(|e| anyhow!("declare tick publisher: {e}"))?;
        let state_pub = session
            .declare_publisher(keys.world_state())
            .congestion_control(CongestionControl::Drop)
            .await
            .map_err(|e| anyhow!("declare state publisher: {e}"))?;

        // Wait for every agent (and the sensing service) before take-off: a vehicle
        // without its controller stays on the ground.
        let mut alive = BTreeSet::new();
        let mut sensing_alive = false;
        let deadline = Instant::now() + self.wait_agents;
        tracing::info!(agents = n, vicon, "waiting for agents");
        while alive.len() < n || (vicon && !sensing_alive) {
            let left = deadline.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, rx.recv()).await {
                Ok(Some(Event::Alive(id, true))) if (id as usize) < n => {
                    alive.insert(id);
                }
                Ok(Some(Event::Alive(id, false))) => {
                    alive.remove(&id);
                }
                Ok(Some(Event::SensingAlive(a))) => sensing_alive = a,
                Ok(Some(_)) => {}
                Ok(None) => return Err(anyhow!("session closed while waiting for agents")),
                Err(_) => {
                    let mut missing: Vec<String> = (0..n as u32)
                        .filter(|i| !alive.contains(i))
                        .map(|i| format!("agent {i}"))
                        .collect();
                    if vicon && !sensing_alive {
                        missing.push("the sensing service (skein-sensing)".into());
                    }
                    return Err(anyhow!(
                        "{} did not come alive within {:.0} s",
                        missing.join(", "),
                        self.wait_agents.as_secs_f64()
                    ));
                }
            }
        }
        // Liveliness says a process is up; its subscriptions may still be on their way.
        // Start only when every key we publish for it has a subscriber, so step 0 is not
        // lost. (With the vicon source the sensing service does this for the agents.)
        let mut must_match: Vec<(&zenoh::pubsub::Publisher<'_>, String)> = sensing_pubs
            .iter()
            .enumerate()
            .map(|(i, p)| {
                (
                    p,
                    format!("agent {i} is alive but not subscribed to its sensing key"),
                )
            })
            .collect();
        if vicon {
            must_match.push((
                &frame_pub,
                "the sensing service is not subscribed to mocap frames".into(),
            ));
            if mode == ClockMode::Lockstep {
                must_match.push((&tick_pub, "the sensing service is not subscribed to ticks".into()));
            }
        }
        for (p, what) in must_match {
            loop {
                let matched = p.matching_status().await.map(|m| m.matching()).unwrap_or(false);
                if matched {
                    break;
                }
                if Instant::now() > deadline {
                    return Err(anyhow!("{what}"));
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
        tracing::info!("all {n} agents alive; mission starts");

        let wall0 = Instant::now();
        let step_timeout = Duration::from_secs_f64(self.world.scenario().clock.step_timeout_s);
        let period = Duration::from_secs_f64(self.world.dt);
        let mut ticker = Ticker::new(period);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        let mut answered = vec![false; n];
        let mut faults = SensingFaults::new(self.world.scenario(), self.world.dt);
        let mut last_phase = Phase::Waiting;
        let mut resent = 0u64;
        let mut frames_total = 0u64;
        let mut timers = PhaseTimers::default();
        let mut lateness = Lateness::default();
        // Real time: the sequence number each agent's answer had to echo for the previous
        // step (unknown with the vicon source), and the newest one each agent answered.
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
            let k = self.world.step;
            let t_s = self.world.t_s();
            let t_ns = self.world.t_ns();
            let paced = faults.stalled(t_s) && mode == ClockMode::Lockstep;
            if paced {
                // A stall is a wall-clock event for the agents (their staleness limit is in
                // seconds): pace the world in real time while it lasts.
                tokio::time::sleep(period).await;
            }
            // 1. Publish step k's sensor data. `expect[i]`: the sequence number agent i's
            // answer must echo (`None`: nothing was delivered to it, so nothing is waited
            // for); `expect` itself is `None` while not known yet (vicon: the sensing
            // service has not said whom it measured).
            let t_sense = Instant::now();
            let mut t_publish = t_sense;
            let mut sensing: Vec<Option<Vec<u8>>> = vec![None; n];
            let mut expect: Option<Vec<Option<u64>>> = None;
            if vicon {
                for f in self.world.mocap_frames() {
                    frames_total += 1;
                    if let Err(e) = frame_pub.put(encode(&f)).await {
                        tracing::warn!("publish mocap frame: {e}");
                    }
                }
            } else {
                // Direct sensing, then the scripted sensing faults between it and the bus.
                let mut taken: Vec<Option<skein_protocol::Sensing>> = vec![None; n];
                for s in self.world.sense() {
                    let i = s.agent as usize;
                    taken[i] = Some(s);
                }
                let delivered = faults.apply(t_s, taken);
                expect = Some(delivered.iter().map(|s| s.as_ref().map(|s| s.seq)).collect());
                for (i, s) in delivered.iter().enumerate() {
                    sensing[i] = s.as_ref().map(encode);
                }
                t_publish = Instant::now();
                timers.sense += t_publish - t_sense;
                for (p, s) in sensing_pubs.iter().zip(&sensing) {
                    if let Some(s) = s {
                        if let Err(e) = p.put(s.as_slice()).await {
                            tracing::warn!("publish sensing: {e}");
                        }
                    }
                }
            }
            let tick = |resend: Vec<u32>| {
                encode(&SimTick {
                    step: k,
                    t_ns,
                    frames_total,
                    resend,
                })
            };
            let lockstep_vicon = vicon && mode == ClockMode::Lockstep;
            if lockstep_vicon && sensing_alive {
                let _ = tick_pub.put(tick(Vec::new())).await;
            }
            let mut last_send = Instant::now();
            timers.publish += last_send - t_publish;
            if let Some(at) = scheduled {
                lateness.phases(self.world.step, at, t_sense, last_send);
            }
            // 2. Collect commands. Lock-step: until every live agent measured at step k
            // answered (or the deadline). Real time: whatever has arrived; the latest
            // command wins.
            answered.iter_mut().for_each(|a| *a = false);
            // Vicon lock-step: an agent's answer can overtake the sensing service's tick
            // (they take different paths); keep it until the tick says it is owed.
            let mut early: Vec<Option<skein_protocol::CmdVel>> = vec![None; n];
            let step_deadline = Instant::now() + step_timeout;
            loop {
                let owes = |i: usize, exp: &Option<Vec<Option<u64>>>| {
                    exp.as_ref().is_some_and(|e| e[i].is_some())
                        && alive.contains(&(i as u32))
                        && !answered[i]
                };
                let pending = match mode {
                    ClockMode::Lockstep => {
                        (lockstep_vicon && sensing_alive && expect.is_none())
                            || (0..n).any(|i| owes(i, &expect))
                    }
                    ClockMode::Realtime => false,
                };
                if pending && last_send.elapsed() >= RESEND_AFTER {
                    // A message or its answer was lost: send the same bytes again (an
                    // agent answers a repeat with the command it already computed; the
                    // sensing service re-sends a repeated tick's measurements).
                    last_send = Instant::now();
                    let owed: Vec<u32> = (0..n).filter(|&i| owes(i, &expect)).map(|i| i as u32).collect();
                    resent += 1;
                    if lockstep_vicon {
                        tracing::debug!(step = k, ?owed, "re-sending tick");
                        let resend = if expect.is_none() { Vec::new() } else { owed };
                        let _ = tick_pub.put(tick(resend)).await;
                    } else {
                        for i in owed {
                            tracing::debug!(step = k, agent = i, "re-sending measurement");
                            if let Some(bytes) = &sensing[i as usize] {
                                let _ = sensing_pubs[i as usize].put(bytes.as_slice()).await;
                            }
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
                        let owed = expect
                            .as_ref()
                            .and_then(|e| e.get(c.agent as usize).copied().flatten());
                        let for_this_step = Some(c.seq) == owed && !stale;
                        match mode {
                            // In lock-step only the answer to step k counts; anything else is
                            // a leftover from an earlier step.
                            ClockMode::Lockstep if for_this_step => {
                                if !answered[c.agent as usize] {
                                    answered[c.agent as usize] = true;
                                    self.world.command(&c);
                                }
                            }
                            // A stale-watchdog command (the agent lost its measurements for
                            // 0.2 s of *wall* time) answers nothing. In lock-step the wall
                            // clock means nothing, except while a scripted sensing stall
                            // paces the world in real time: only then is the verdict acted
                            // on. Acting on it at other times would make a run depend on
                            // the machine's load (a silent agent's vehicle is handled by the
                            // firmware watchdog, on simulated time).
                            ClockMode::Lockstep if stale && paced => {
                                self.world.command(&c);
                            }
                            ClockMode::Lockstep if expect.is_none() && c.seq == k && !stale => {
                                if let Some(slot) = early.get_mut(c.agent as usize) {
                                    *slot = Some(c);
                                }
                            }
                            ClockMode::Lockstep => {}
                            ClockMode::Realtime => {
                                self.world.command(&c);
                            }
                        }
                    }
                    Event::SensingTick(t) => {
                        if t.step == k && expect.is_none() && mode == ClockMode::Lockstep {
                            // The sensing service measured these agents for step k: each
                            // measurement carries seq = k.
                            let mut e = vec![None; n];
                            for &a in &t.measured {
                                if let Some(x) = e.get_mut(a as usize) {
                                    *x = Some(k);
                                }
                            }
                            for (i, c) in early.iter_mut().enumerate() {
                                if let Some(c) = c.take() {
                                    if e[i] == Some(c.seq) && !answered[i] {
                                        answered[i] = true;
                                        self.world.command(&c);
                                    }
                                }
                            }
                            expect = Some(e);
                            self.world.note_sensing_status(t.status);
                        }
                    }
                    Event::SensingStatus(s) => {
                        // Lock-step takes the counters from the ticks, exactly per step.
                        if mode == ClockMode::Realtime {
                            self.world.note_sensing_status(s);
                        }
                    }
                    Event::SensingAlive(a) => {
                        if a != sensing_alive {
                            sensing_alive = a;
                            if a {
                                tracing::info!("sensing service alive again");
                            } else {
                                tracing::warn!(
                                    "sensing service lost (liveliness): vehicles get no measurements"
                                );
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
                // (`prev_expect` is last step's; this step's becomes it below.)
                let missed = (0..n)
                    .filter(|&i| matches!(prev_expect[i], Some(s) if answered_seq[i].is_none_or(|a| a < s)))
                    .count();
                if let Some(k) = prev_expect.iter().flatten().max() {
                    lateness.missed(*k, missed as u64);
                }
            }
            match &expect {
                Some(e) => prev_expect.clone_from(e),
                None => prev_expect.iter_mut().for_each(|x| *x = None),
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
            tracing::warn!(resent, "messages re-sent after a lost message");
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
