//! The sensing service process (`skein-sensing`): subscribes to motion-capture frames on
//! `mocap/frame` (from the world's fake Vicon or a real mocap bridge: it cannot tell), keeps
//! a [`Tracker`], and publishes every agent's measurement on that agent's sensing key.
//!
//! - Real time: frames are taken in as they arrive (stamped with this host's clock minus
//!   the frame's latency); measurements go out at `sensing.rate_hz` on this host's clock.
//! - Lock-step (the simulator): the world sends a [`SimTick`] after the frames of step k;
//!   the service takes those frames in at step k's time, measures if the sensing rate says
//!   so, publishes with `seq = k`, and answers with a [`skein_protocol::SensingTick`] naming the agents it
//!   measured. The world then waits for exactly those agents' commands. Everything is driven
//!   by the world's step clock, so a seeded run repeats exactly.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use skein_bus::zenoh;
use skein_config::scenario::ClockMode;
use skein_config::Scenario;
use skein_protocol::{decode, encode, Keys, MocapFrame, OperatorCmd, SensingStatus, SimTick};
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};

use crate::service::{SensingService, TickKind};

pub struct SensingNode {
    pub scenario: Scenario,
    pub bus: skein_bus::BusArgs,
}

enum Event {
    Frame(Result<MocapFrame, String>, Instant),
    Tick(SimTick),
    Operator(OperatorCmd),
}

/// How often counters go out on the status key.
const STATUS_PERIOD: Duration = Duration::from_secs(1);
/// Lock-step: how long to wait for frames a tick says were sent but have not arrived.
const FRAME_WAIT: Duration = Duration::from_millis(500);
/// Lock-step: how long to wait for agents to subscribe before the first measurement.
const SUBSCRIBE_WAIT: Duration = Duration::from_secs(10);

impl SensingNode {
    pub async fn run(self) -> anyhow::Result<SensingStatus> {
        let sc = &self.scenario;
        let n = sc.formation.n();
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open_fanout().await?;
        let lockstep = sc.clock.mode == ClockMode::Lockstep;
        let mut svc = SensingService::new(sc);

        let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
        let ftx = tx.clone();
        let _frame_sub = session
            .declare_subscriber(keys.mocap_frame())
            .callback(move |s| {
                let f = decode::<MocapFrame>(&s.payload().to_bytes()).map_err(|e| e.to_string());
                let _ = ftx.send(Event::Frame(f, Instant::now()));
            })
            .await
            .map_err(|e| anyhow!("subscribe to mocap frames: {e}"))?;
        let ttx = tx.clone();
        let _tick_sub = session
            .declare_subscriber(keys.world_tick())
            .callback(move |s| match decode::<SimTick>(&s.payload().to_bytes()) {
                Ok(t) => {
                    let _ = ttx.send(Event::Tick(t));
                }
                Err(e) => tracing::warn!("dropped tick: {e}"),
            })
            .await
            .map_err(|e| anyhow!("subscribe to ticks: {e}"))?;
        // The operator's live maneuvers (`skein move`, ...): the directive is the sensing
        // side's to give. The ACL lets only the operator's login publish here.
        let otx = tx.clone();
        let _operator_sub = session
            .declare_subscriber(keys.operator())
            .callback(move |s| match decode::<OperatorCmd>(&s.payload().to_bytes()) {
                Ok(c) => {
                    let _ = otx.send(Event::Operator(c));
                }
                Err(e) => tracing::warn!("dropped operator command: {e}"),
            })
            .await
            .map_err(|e| anyhow!("subscribe to operator: {e}"))?;
        drop(tx);

        // Lock-step: nothing may be lost (the world waits for it anyway). Real time: a late
        // measurement is useless.
        let cc = if lockstep {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        let mut pubs = Vec::with_capacity(n);
        for i in 0..n as u32 {
            pubs.push(
                session
                    .declare_publisher(keys.sensing(i))
                    .congestion_control(cc)
                    .priority(Priority::RealTime)
                    .express(true)
                    .await
                    .map_err(|e| anyhow!("declare sensing publisher: {e}"))?,
            );
        }
        let tick_pub = session
            .declare_publisher(keys.sensing_tick())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .await
            .map_err(|e| anyhow!("declare tick publisher: {e}"))?;
        let status_pub = session
            .declare_publisher(keys.sensing_status())
            .await
            .map_err(|e| anyhow!("declare status publisher: {e}"))?;
        let _token = session
            .liveliness()
            .declare_token(keys.alive_sensing())
            .await
            .map_err(|e| anyhow!("liveliness token: {e}"))?;
        tracing::info!(
            agents = n,
            key = %keys.mocap_frame(),
            mode = if lockstep { "lockstep" } else { "realtime" },
            frame = ?sc.sensing.frame,
            "sensing service up"
        );

        let t0 = Instant::now();
        let rate_hz = sc.sensing.rate_hz.unwrap_or(sc.clock.rate_hz);
        let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut status_timer = tokio::time::interval(STATUS_PERIOD);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        let mut frames_received: u64 = 0;
        let mut buffered: VecDeque<MocapFrame> = VecDeque::new();
        let mut seq: u64 = 0;
        // Lock-step: the last step's encoded measurements and its answer.
        let mut cached: Vec<Option<Vec<u8>>> = vec![None; n];
        let mut cached_tick: Vec<u8> = Vec::new();
        let mut subscribed = vec![false; n];
        let mut drops = 0u64;

        loop {
            let ev = tokio::select! {
                ev = rx.recv() => match ev {
                    Some(ev) => ev,
                    None => break,
                },
                _ = ticker.tick(), if !lockstep => {
                    // Real time: measure on our own clock.
                    let now = t0.elapsed().as_secs_f64();
                    let stamp = (now * 1e9) as u64;
                    for s in svc.measure(now, seq, stamp) {
                        let _ = pubs[s.agent as usize].put(encode(&s)).await;
                    }
                    seq += 1;
                    continue;
                }
                _ = status_timer.tick() => {
                    let _ = status_pub.put(encode(&svc.status())).await;
                    continue;
                }
                _ = &mut shutdown => break,
            };
            match ev {
                Event::Frame(f, at) => {
                    frames_received += 1;
                    match f {
                        Ok(f) if lockstep => buffered.push_back(f),
                        Ok(f) => svc.ingest(&f, at.duration_since(t0).as_secs_f64()),
                        Err(e) => {
                            svc.note_malformed();
                            drops += 1;
                            if drops <= 5 || drops.is_multiple_of(1000) {
                                tracing::warn!(count = drops, "dropped mocap frame: {e}");
                            }
                        }
                    }
                }
                Event::Operator(cmd) => take_operator(&mut svc, &cmd),
                Event::Tick(tick) if !lockstep => {
                    tracing::warn!(
                        step = tick.step,
                        "ignoring a lock-step tick: this service runs in real time"
                    );
                }
                Event::Tick(tick) => {
                    match svc.classify(tick.step) {
                        TickKind::Repeat => {
                            // The world is missing an answer: send the same bytes again.
                            for i in 0..n {
                                if tick.resend.is_empty() || tick.resend.contains(&(i as u32)) {
                                    if let Some(b) = &cached[i] {
                                        let _ = pubs[i].put(b.as_slice()).await;
                                    }
                                }
                            }
                            let _ = tick_pub.put(cached_tick.as_slice()).await;
                            continue;
                        }
                        TickKind::Past => {
                            tracing::warn!(step = tick.step, "tick from the past ignored");
                            continue;
                        }
                        TickKind::New => {}
                    }
                    // Every frame of this step must be in before we measure.
                    let deadline = Instant::now() + FRAME_WAIT;
                    while frames_received < tick.frames_total {
                        let left = deadline.saturating_duration_since(Instant::now());
                        match tokio::time::timeout(left, rx.recv()).await {
                            Ok(Some(Event::Frame(f, _))) => {
                                frames_received += 1;
                                match f {
                                    Ok(f) => buffered.push_back(f),
                                    Err(_) => svc.note_malformed(),
                                }
                            }
                            Ok(Some(Event::Tick(_))) => {}
                            // An operator command while frames are awaited: take it in now.
                            Ok(Some(Event::Operator(cmd))) => take_operator(&mut svc, &cmd),
                            Ok(None) => break,
                            Err(_) => {
                                tracing::warn!(
                                    step = tick.step,
                                    missing = tick.frames_total - frames_received,
                                    "frames announced by the world never arrived"
                                );
                                frames_received = tick.frames_total;
                            }
                        }
                    }
                    let (out, answer) = svc.step(tick.step, tick.t_ns, buffered.iter());
                    buffered.clear();
                    cached.iter_mut().for_each(|c| *c = None);
                    for s in &out {
                        let i = s.agent as usize;
                        if !subscribed[i] {
                            wait_subscribed(&pubs[i], i).await;
                            subscribed[i] = true;
                        }
                        let bytes = encode(s);
                        let _ = pubs[i].put(bytes.as_slice()).await;
                        cached[i] = Some(bytes);
                    }
                    cached_tick = encode(&answer);
                    let _ = tick_pub.put(cached_tick.as_slice()).await;
                }
            }
        }
        tracing::info!(status = ?svc.status(), "sensing service shutting down");
        let _ = status_pub.put(encode(&svc.status())).await;
        let _ = session.close().await;
        Ok(svc.status())
    }
}

/// The world started only once every agent was alive, but an agent's subscription may
/// still be on its way: wait for it (bounded) so its first measurement is not lost.
async fn wait_subscribed(p: &zenoh::pubsub::Publisher<'_>, i: usize) {
    let deadline = Instant::now() + SUBSCRIBE_WAIT;
    while Instant::now() < deadline {
        if p.matching_status().await.map(|m| m.matching()).unwrap_or(false) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tracing::warn!(agent = i, "no subscriber on its sensing key; publishing anyway");
}
/// An operator command for the sensing side (a live maneuver), logged either way.
fn take_operator(svc: &mut SensingService, cmd: &OperatorCmd) {
    match svc.operator(cmd) {
        Ok(()) => tracing::info!(action = ?cmd.action, "operator command"),
        Err(e) => tracing::warn!("operator command refused: {e}"),
    }
}
