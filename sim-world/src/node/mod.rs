//! The world process on the bus: publishes what the agents' sensors see (their
//! measurements directly, or mocap frames for the sensing service), collects their
//! commands, and advances the simulation in lock-step or real time.
//!
//! - [`bus`]: the Zenoh wiring (subscriptions as events, publishers, waiting for agents);
//! - the step protocol is [`crate::lockstep::Lockstep`]: this module only turns bus events
//!   into its inputs and carries out its decisions;
//! - [`crate::outputs`]: what reaches each agent, the summary and `timing.json`.
//!
//! Lock-step, one step k:
//! - direct: publish measurement k to each agent measured now, wait for their commands
//!   with `seq = k`;
//! - vicon: publish the mocap frames due by step k, then a [`SimTick`] k; the sensing
//!   service answers with a `SensingTick` k naming the agents it measured (`seq = k`);
//!   wait for those agents' commands.
//!
//! Then advance. A missing answer is chased by re-sending (measurements, or the tick) every
//! [`RESEND_AFTER`], up to the step deadline. Nothing depends on wall-clock timing, so a
//! seeded run repeats exactly.

pub mod bus;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use skein_config::scenario::ClockMode;
use skein_protocol::{cmd_flags, encode, OperatorAction, Phase, SimTick, Summary};
use tokio::sync::mpsc;

use crate::faults::SensingFaults;
use crate::lockstep::{Decision, Lockstep, Resend};
use crate::outputs;
use crate::timing::{Lateness, PhaseTimers, TimingReport};
use crate::world::World;
use bus::{Event, WorldBus};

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
pub const RESEND_AFTER: Duration = Duration::from_millis(25);

/// A running mission: the world, its bus, the protocol state and the meters.
struct Flight {
    world: World,
    bus: WorldBus,
    rx: mpsc::UnboundedReceiver<Event>,
    proto: Lockstep,
    faults: SensingFaults,
    timers: PhaseTimers,
    lateness: Lateness,
    vicon: bool,
    /// Mocap frames published so far (the sensing service checks it has them all).
    frames_total: u64,
    /// Direct sensing: this step's encoded measurements (kept for re-sends).
    sensing: Vec<Option<Vec<u8>>>,
    /// Wall-clock origin of the protocol's `now`.
    origin: Instant,
    wait_agents: Duration,
    last_phase: Phase,
}

impl WorldNode {
    pub async fn run(self) -> anyhow::Result<Summary> {
        let n = self.world.n();
        let vicon = self.world.uses_mocap();
        let mode = self.world.scenario().clock.mode;
        let (bus, mut rx) = WorldBus::open(&self.bus, n, vicon, mode).await?;
        let step_timeout = Duration::from_secs_f64(self.world.scenario().clock.step_timeout_s);
        let mut proto = Lockstep::new(n, vicon, RESEND_AFTER, step_timeout);
        bus.wait_ready(&mut rx, &mut proto, n, vicon, mode, self.wait_agents)
            .await?;

        let faults = SensingFaults::new(self.world.scenario(), self.world.dt);
        let mut f = Flight {
            world: self.world,
            bus,
            rx,
            proto,
            faults,
            timers: PhaseTimers::default(),
            lateness: Lateness::default(),
            vicon,
            frames_total: 0,
            sensing: vec![None; n],
            origin: Instant::now(),
            wait_agents: self.wait_agents,
            last_phase: Phase::Waiting,
        };
        let wall0 = Instant::now();
        match mode {
            ClockMode::Lockstep => f.lockstep().await?,
            ClockMode::Realtime => f.realtime().await?,
        }
        let wall = wall0.elapsed().as_secs_f64();
        if f.proto.resent > 0 {
            tracing::warn!(resent = f.proto.resent, "messages re-sent after a lost message");
        }
        if !f.faults.is_empty() {
            tracing::info!(counters = ?f.faults.counters, "sensing faults applied");
        }
        let summary = outputs::summary(&f.world, wall, f.bus.counters.snapshot());
        let timing = f.timing(&summary, mode);
        if let Some(dir) = &self.out_dir {
            outputs::write(dir, &summary, Some(&timing))?;
            outputs::write_maneuvers(dir, outputs::maneuvers_csv(&f.world).as_deref())?;
        }
        let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
        let _ = f.bus.session.put(f.bus.keys.summary(), json).await;
        let _ = f.bus.session.close().await;
        Ok(summary)
    }
}

impl Flight {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    /// Publish step k's sensor data. Direct: returns the sequence number each agent's
    /// answer must echo; vicon: `None` (the sensing service will say).
    async fn publish_sensor_data(&mut self) -> Option<Vec<Option<u64>>> {
        let t_sense = Instant::now();
        if self.vicon {
            for frame in self.world.mocap_frames() {
                self.frames_total += 1;
                WorldBus::put(&self.bus.frames, &encode(&frame), "mocap frame").await;
            }
            self.timers.sense += t_sense.elapsed();
            return None;
        }
        let delivered = outputs::deliver_direct(&mut self.world, &mut self.faults);
        for (slot, s) in self.sensing.iter_mut().zip(&delivered) {
            *slot = s.as_ref().map(encode);
        }
        let t_publish = Instant::now();
        self.timers.sense += t_publish - t_sense;
        for (p, s) in self.bus.sensing.iter().zip(&self.sensing) {
            if let Some(s) = s {
                WorldBus::put(p, s, "sensing").await;
            }
        }
        self.timers.publish += t_publish.elapsed();
        Some(outputs::expectations(&delivered))
    }

    fn sim_tick(&self, resend: Vec<u32>) -> Vec<u8> {
        encode(&SimTick {
            step: self.world.step,
            t_ns: self.world.t_ns(),
            frames_total: self.frames_total,
            resend,
        })
    }

    /// Advance one step and publish ground truth.
    async fn advance(&mut self) {
        let t_advance = Instant::now();
        self.world.advance();
        if self.world.phase() != self.last_phase {
            self.last_phase = self.world.phase();
            tracing::info!(phase = ?self.last_phase, t = self.world.t_s(), err = self.world.formation_error(), "phase");
        }
        WorldBus::put(&self.bus.state, &encode(&self.world.state()), "state").await;
        self.timers.advance += t_advance.elapsed();
        self.timers.steps += 1;
    }

    /// Liveliness and operator events, the same in both clocks.
    fn housekeeping(&mut self, ev: Event) -> Option<Event> {
        match ev {
            Event::SensingAlive(a) => {
                if self.proto.set_sensing_alive(a) {
                    if a {
                        tracing::info!("sensing service alive again");
                    } else {
                        tracing::warn!("sensing service lost (liveliness): vehicles get no measurements");
                    }
                }
            }
            Event::Alive(id, a) => {
                if self.proto.set_alive(id, a) {
                    if a {
                        tracing::info!(agent = id, "agent alive again");
                    } else {
                        tracing::warn!(agent = id, "agent lost (liveliness)");
                    }
                }
            }
            Event::Operator(op) => {
                tracing::info!(action = ?op.action, "operator command");
                if let Err(e) = self.world.operator_cmd(&op) {
                    tracing::warn!("operator command refused: {e}");
                }
            }
            other => return Some(other),
        }
        None
    }

    async fn lockstep(&mut self) -> anyhow::Result<()> {
        let period = Duration::from_secs_f64(self.world.dt);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        while !self.world.done() {
            // No live agent at all (every agent lost, or the router is restarting): wait
            // for one to come back rather than fly on without them.
            if self.proto.alive_count() == 0 && self.world.phase() == Phase::Formation {
                tracing::warn!("no live agent; waiting for agents");
                match tokio::time::timeout(self.wait_agents, self.rx.recv()).await {
                    Ok(Some(ev)) => {
                        self.housekeeping(ev);
                    }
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
            // A stall is a wall-clock event for the agents (their staleness limit is in
            // seconds): pace the world in real time while it lasts.
            let paced = self.faults.stalled(self.world.t_s());
            if paced {
                tokio::time::sleep(period).await;
            }
            // 1. Send step k's sensor data.
            let expect = self.publish_sensor_data().await;
            if self.vicon && self.proto.sensing_alive() {
                WorldBus::put(&self.bus.tick, &self.sim_tick(Vec::new()), "tick").await;
            }
            let t_collect = Instant::now();
            self.proto.begin(k, expect, self.now());
            // 2. Collect: until the protocol says the step is complete (or late). Whatever
            // has already arrived is taken in first, even when no answer is owed: a stale
            // verdict while a stall paces the world, liveliness, the operator.
            loop {
                while let Ok(ev) = self.rx.try_recv() {
                    self.lockstep_event(ev, paced);
                }
                let until = match self.proto.poll(self.now()) {
                    Decision::Complete => break,
                    Decision::Late { owed } => {
                        tracing::debug!(step = k, ?owed, "step late");
                        self.world.note_late_step();
                        break;
                    }
                    Decision::Resend(r) => {
                        // A message or its answer was lost: send the same bytes again (an
                        // agent answers a repeat with the command it already computed; the
                        // sensing service re-sends a repeated tick's measurements).
                        match r {
                            Resend::Tick(owed) => {
                                tracing::debug!(step = k, ?owed, "re-sending tick");
                                WorldBus::put(&self.bus.tick, &self.sim_tick(owed), "tick").await;
                            }
                            Resend::Measurements(owed) => {
                                for i in owed {
                                    tracing::debug!(step = k, agent = i, "re-sending measurement");
                                    if let Some(bytes) = &self.sensing[i as usize] {
                                        WorldBus::put(&self.bus.sensing[i as usize], bytes, "sensing").await;
                                    }
                                }
                            }
                        }
                        continue;
                    }
                    Decision::Wait { until } => until,
                };
                let left = until.saturating_sub(self.now());
                let ev = tokio::select! {
                    r = tokio::time::timeout(left, self.rx.recv()) => match r {
                        Ok(Some(ev)) => ev,
                        Ok(None) => return Err(anyhow!("session closed")),
                        Err(_) => continue,
                    },
                    _ = &mut shutdown => { let _ = self.world.operator(OperatorAction::Land); break; }
                };
                self.lockstep_event(ev, paced);
            }
            self.timers.collect += t_collect.elapsed();
            self.advance().await;
        }
        Ok(())
    }

    /// One event during a lock-step step: answers and sensing ticks go through the
    /// protocol, which says what to apply.
    fn lockstep_event(&mut self, ev: Event, paced: bool) {
        match self.housekeeping(ev) {
            Some(Event::Cmd(c, _)) => {
                if let Some(c) = self.proto.answer(&c, paced) {
                    self.world.command(&c);
                }
            }
            Some(Event::SensingTick(t)) => {
                if let Some(apply) = self.proto.sensing_tick(&t) {
                    for c in &apply {
                        self.world.command(c);
                    }
                    self.world.note_sensing_status(t.status);
                }
            }
            // Lock-step takes the sensing counters from the ticks, exactly per step.
            _ => {}
        }
    }

    async fn realtime(&mut self) -> anyhow::Result<()> {
        let n = self.world.n();
        let period = Duration::from_secs_f64(self.world.dt);
        let mut ticker = Ticker::new(period);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        // The sequence number each agent's answer had to echo for the previous step
        // (unknown with the vicon source), and the newest one each agent answered.
        let mut prev_expect: Vec<Option<u64>> = vec![None; n];
        let mut answered_seq: Vec<Option<u64>> = vec![None; n];
        while !self.world.done() {
            let idle = Instant::now();
            let at = tokio::select! {
                at = ticker.tick() => at,
                _ = &mut shutdown => { let _ = self.world.operator(OperatorAction::Land); Instant::now() }
            };
            self.timers.idle += idle.elapsed();
            let k = self.world.step;
            self.lateness.tick(k, at, period);
            let woke = Instant::now();
            let expect = self.publish_sensor_data().await;
            self.lateness.phases(k, at, woke, Instant::now());
            // Whatever has arrived; the latest command wins.
            let t_collect = Instant::now();
            while let Ok(ev) = self.rx.try_recv() {
                match self.housekeeping(ev) {
                    Some(Event::Cmd(c, received)) => {
                        if c.flags & cmd_flags::STALE == 0 {
                            self.lateness.command(c.seq, received, k);
                            let a = &mut answered_seq[c.agent as usize];
                            *a = Some(a.map_or(c.seq, |s| s.max(c.seq)));
                        }
                        self.world.command(&c);
                    }
                    Some(Event::SensingStatus(s)) => self.world.note_sensing_status(s),
                    _ => {}
                }
            }
            // Step k-1's commands are applied now: count the agents still without one.
            let missed = (0..n)
                .filter(|&i| matches!(prev_expect[i], Some(s) if answered_seq[i].is_none_or(|a| a < s)))
                .count();
            if let Some(k) = prev_expect.iter().flatten().max() {
                self.lateness.missed(*k, missed as u64);
            }
            match &expect {
                Some(e) => prev_expect.clone_from(e),
                None => prev_expect.iter_mut().for_each(|x| *x = None),
            }
            self.timers.collect += t_collect.elapsed();
            self.advance().await;
        }
        Ok(())
    }

    fn timing(&mut self, summary: &Summary, mode: ClockMode) -> TimingReport {
        TimingReport {
            clock: summary.clock.clone(),
            agents: self.world.n(),
            rate_hz: 1.0 / self.world.dt,
            steps: self.timers.steps,
            wall_time_s: summary.wall_time_s,
            sim_time_s: summary.sim_time_s,
            steps_per_s: self.timers.steps as f64 / summary.wall_time_s.max(1e-9),
            real_time_factor: summary.sim_time_s / summary.wall_time_s.max(1e-9),
            phase_us: self.timers.means_us(),
            resent: self.proto.resent,
            lateness: (mode == ClockMode::Realtime).then(|| self.lateness.report()),
        }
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
