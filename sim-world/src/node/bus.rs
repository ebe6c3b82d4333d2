//! The world's Zenoh wiring: its subscriptions (turned into [`Event`]s on one channel),
//! its publishers, and the wait until every agent (and the sensing service) is alive and
//! subscribed. No protocol decision is taken here.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use skein_bus::zenoh;
use skein_config::scenario::ClockMode;
use skein_protocol::{decode, CmdVel, Keys, OperatorCmd, SensingStatus, SensingTick};
use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};

use crate::intake::{check_command, check_operator, log_drop, IntakeCounters};
use crate::lockstep::Lockstep;

pub enum Event {
    /// A command and the instant the subscriber callback received it.
    Cmd(CmdVel, Instant),
    Alive(u32, bool),
    SensingAlive(bool),
    SensingTick(SensingTick),
    SensingStatus(SensingStatus),
    Operator(OperatorCmd),
}

pub struct WorldBus {
    pub keys: Keys,
    pub session: zenoh::Session,
    /// Direct sensing: one publisher per agent's sensing key (empty with the vicon).
    pub sensing: Vec<Publisher<'static>>,
    pub frames: Publisher<'static>,
    pub tick: Publisher<'static>,
    pub state: Publisher<'static>,
    pub counters: Arc<IntakeCounters>,
    _subs: Vec<Subscriber<()>>,
}

impl WorldBus {
    /// Open the session, subscribe (events go to the returned channel) and declare the
    /// publishers for a world of `n` vehicles.
    pub async fn open(
        args: &skein_bus::BusArgs,
        n: usize,
        vicon: bool,
        mode: ClockMode,
    ) -> anyhow::Result<(WorldBus, mpsc::UnboundedReceiver<Event>)> {
        let keys = Keys::new(&args.swarm)?;
        let session = args.open_fanout().await?;
        let (tx, rx) = mpsc::unbounded_channel::<Event>();
        let counters = Arc::new(IntakeCounters::default());
        let mut subs = Vec::new();

        // Commands from every agent: the key names the sender, and a command whose body
        // claims another agent is dropped (with the ACL in place, a key can only be
        // published by its own agent).
        let (ktx, kkeys, kcount) = (tx.clone(), keys.clone(), counters.clone());
        subs.push(
            session
                .declare_subscriber(keys.cmd_vel_all())
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    match check_command(&kkeys, sample.key_expr().as_str(), &bytes, n, &kcount) {
                        Ok(c) => {
                            let _ = ktx.send(Event::Cmd(c, Instant::now()));
                        }
                        Err(e) => log_drop(&kcount, &e),
                    }
                })
                .await
                .map_err(|e| anyhow!("subscribe to commands: {e}"))?,
        );
        let (ltx, lkeys) = (tx.clone(), keys.clone());
        let sensing_alive_key = keys.alive_sensing();
        subs.push(
            session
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
                .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?,
        );
        let (otx, ocount) = (tx.clone(), counters.clone());
        subs.push(
            session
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
                .map_err(|e| anyhow!("subscribe to operator: {e}"))?,
        );
        let stx = tx.clone();
        subs.push(
            session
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
                .map_err(|e| anyhow!("subscribe to sensing ticks: {e}"))?,
        );
        let sstx = tx;
        subs.push(
            session
                .declare_subscriber(keys.sensing_status())
                .callback(move |sample| {
                    if let Ok(s) = decode::<SensingStatus>(&sample.payload().to_bytes()) {
                        let _ = sstx.send(Event::SensingStatus(s));
                    }
                })
                .await
                .map_err(|e| anyhow!("subscribe to sensing status: {e}"))?,
        );

        // Real time: a late measurement (or frame) is useless, drop it under congestion.
        // Lock-step: the next step waits for this one anyway, so make the router queue it
        // rather than drop.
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
        let mut sensing = Vec::with_capacity(n);
        if !vicon {
            for i in 0..n as u32 {
                sensing.push(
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
        let frames = session
            .declare_publisher(keys.mocap_frame())
            .congestion_control(cc)
            .priority(Priority::RealTime)
            .express(true)
            .await
            .map_err(|e| anyhow!("declare mocap publisher: {e}"))?;
        let tick = session
            .declare_publisher(keys.world_tick())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .await
            .map_err(|e| anyhow!("declare tick publisher: {e}"))?;
        let state = session
            .declare_publisher(keys.world_state())
            .congestion_control(CongestionControl::Drop)
            .await
            .map_err(|e| anyhow!("declare state publisher: {e}"))?;
        Ok((
            WorldBus {
                keys,
                session,
                sensing,
                frames,
                tick,
                state,
                counters,
                _subs: subs,
            },
            rx,
        ))
    }

    /// Wait (up to `wait`) for every agent and, with the vicon, the sensing service to be
    /// alive, and for every key we publish for them to have a subscriber, so step 0 is not
    /// lost. A vehicle without its controller stays on the ground. Liveliness goes into
    /// `proto`.
    pub async fn wait_ready(
        &self,
        rx: &mut mpsc::UnboundedReceiver<Event>,
        proto: &mut Lockstep,
        n: usize,
        vicon: bool,
        mode: ClockMode,
        wait: Duration,
    ) -> anyhow::Result<()> {
        let deadline = Instant::now() + wait;
        tracing::info!(agents = n, vicon, "waiting for agents");
        while proto.alive_count() < n || (vicon && !proto.sensing_alive()) {
            let left = deadline.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, rx.recv()).await {
                Ok(Some(Event::Alive(id, a))) => {
                    proto.set_alive(id, a);
                }
                Ok(Some(Event::SensingAlive(a))) => {
                    proto.set_sensing_alive(a);
                }
                Ok(Some(_)) => {}
                Ok(None) => return Err(anyhow!("session closed while waiting for agents")),
                Err(_) => {
                    let mut missing: Vec<String> = (0..n as u32)
                        .filter(|&i| !proto.is_alive(i))
                        .map(|i| format!("agent {i}"))
                        .collect();
                    if vicon && !proto.sensing_alive() {
                        missing.push("the sensing service (skein-sensing)".into());
                    }
                    return Err(anyhow!(
                        "{} did not come alive within {:.0} s",
                        missing.join(", "),
                        wait.as_secs_f64()
                    ));
                }
            }
        }
        // Liveliness says a process is up; its subscriptions may still be on their way.
        // (With the vicon source the sensing service does this for the agents.)
        let mut must_match: Vec<(&Publisher<'_>, String)> = self
            .sensing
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
                &self.frames,
                "the sensing service is not subscribed to mocap frames".into(),
            ));
            if mode == ClockMode::Lockstep {
                must_match.push((
                    &self.tick,
                    "the sensing service is not subscribed to ticks".into(),
                ));
            }
        }
        for (p, what) in must_match {
            while !p.matching_status().await.map(|m| m.matching()).unwrap_or(false) {
                if Instant::now() > deadline {
                    return Err(anyhow!("{what}"));
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
        tracing::info!("all {n} agents alive; mission starts");
        Ok(())
    }

    /// Put one payload, logging (not failing on) a bus error.
    pub async fn put(p: &Publisher<'_>, bytes: &[u8], what: &str) {
        if let Err(e) = p.put(bytes).await {
            tracing::warn!("publish {what}: {e}");
        }
    }
}
