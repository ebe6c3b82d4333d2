//! The bridge process (`skein-crazyflie`): the [`RadioCore`]s wired to Zenoh and to the
//! radios.
//!
//! - Zenoh: one subscriber per served agent's `cmd_vel`, one on `mocap/frame`, one on
//!   `operator` (land, e-stop), one on `radio/grounded`; telemetry out on
//!   `radio/<r>/telemetry` about once a second. Callbacks only queue; one loop owns the cores.
//! - The swarm-level rule across processes: when this bridge grounds a vehicle for a reason
//!   of its own and lands its other vehicles, it says so on `radio/grounded`
//!   ([`RadioGrounded`]); a bridge that hears another process say it lands its own
//!   vehicles (`swarm-land`), so one lab can run one process per Crazyradio.
//! - Each vehicle has a task that owns its `crazyflie-lib` connection: it connects (and
//!   reconnects), sends what the core decided, streams `pm.vbat`, and measures the link
//!   once a second (echo round trip, link statistics, supervisor bits). Three pings in a row
//!   unanswered and the link counts as lost.
//! - Each radio has a task for its broadcasts (packed poses, e-stop).
//! - On SIGTERM or Ctrl-C every airborne vehicle is landed before the process exits.
//!
//! Bad input never panics it: a payload that does not decode, a NaN, a command for an
//! agent no radio serves, a mocap body nobody flies are dropped and counted (in the
//! telemetry); a radio that vanishes is a lost link for its vehicles (they land when it
//! is back; meanwhile only the firmware's watchdog acts).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, NoTocCache};
use crazyflie_link::{LinkContext, Packet};
use skein_bus::zenoh;
use skein_protocol::{
    decode, encode, CmdVel, Keys, MocapFrame, OperatorAction, OperatorCmd, RadioGrounded, RadioTelemetry,
};
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};

use crate::config::{BridgeConfig, LinkUri};
use crate::core::{Cmd, RadioCore, NOTIFY_REMAIN_VALID_MS};
use crate::link::{self, Broadcaster};
use crate::safety::Reason;

pub struct BridgeNode {
    pub config: BridgeConfig,
    pub bus: skein_bus::BusArgs,
}

/// How long a connection attempt (link and `crazyflie-lib`'s handshake) may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
const RECONNECT_PAUSE: Duration = Duration::from_secs(1);
const HEALTH_PERIOD: Duration = Duration::from_secs(1);
const PINGS_LOST_IS_DOWN: u32 = 3;
const TELEMETRY_PERIOD: Duration = Duration::from_secs(1);
/// At shutdown, how long to wait for the landings before leaving anyway.
const SHUTDOWN_LAND_WAIT: Duration = Duration::from_secs(15);
/// A grounding this process announced goes out again at this many telemetry ticks after
/// the first, in case a router restart lost it (the others act on the first they hear).
const GROUNDED_REPEATS: u32 = 3;

/// A random id for this process, so it can tell its own `radio/grounded` from another
/// bridge's (std's hasher keys are random per process; no RNG crate needed).
fn process_origin() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    h.finish()
}

#[derive(Debug, Clone, Copy, Default)]
struct LinkStats {
    quality: Option<f64>,
    latency_ms: Option<f64>,
    supervisor: Option<u16>,
}

enum Event {
    Cmd(u32, Vec<u8>, Instant),
    Mocap(Vec<u8>, Instant),
    Operator(Vec<u8>),
    /// Another bridge process grounded a vehicle (`radio/grounded`).
    Grounded(Vec<u8>),
    Battery {
        radio: usize,
        agent: u32,
        vbat: f64,
        at: Instant,
    },
    Link {
        radio: usize,
        agent: u32,
        up: bool,
        at: Instant,
    },
    Stats {
        radio: usize,
        agent: u32,
        stats: LinkStats,
        at: Instant,
    },
}

/// What woke the bridge's loop.
enum Wake {
    Event(Event),
    Tick,
    Telemetry,
    Shutdown,
    /// An event, already taken.
    Idle,
}

#[derive(Default)]
struct Drops {
    malformed: u64,
    invalid: u64,
    unknown_agent: u64,
    logged: u64,
}

impl Drops {
    fn note(&mut self, what: &str, e: &dyn std::fmt::Display) {
        self.logged += 1;
        // The first few, then one in a thousand: garbage must not flood the log.
        if self.logged <= 5 || self.logged.is_multiple_of(1000) {
            tracing::warn!(count = self.logged, "dropped {what}: {e}");
        }
    }
}

impl BridgeNode {
    /// The cores, one per radio, checked (a bad configuration is refused before any I/O).
    pub fn cores(config: &BridgeConfig) -> anyhow::Result<Vec<RadioCore>> {
        config
            .radios
            .iter()
            .enumerate()
            .map(|(r, radio)| {
                let mut core = RadioCore::new(
                    radio.vehicles.iter().map(|v| v.spec.clone()).collect(),
                    config.limits.clone(),
                    config.flight.clone(),
                )
                .map_err(|e| anyhow!("radio {r}: {e}"))?;
                let radio_links: Vec<u32> = radio
                    .vehicles
                    .iter()
                    .filter(|v| matches!(v.uri, LinkUri::Radio { .. }))
                    .map(|v| v.spec.agent)
                    .collect();
                core.require_preflight(config.preflight.clone(), &radio_links)
                    .map_err(|e| anyhow!("radio {r}: {e}"))?;
                Ok(core)
            })
            .collect()
    }

    pub async fn run(self) -> anyhow::Result<()> {
        let cfg = self.config;
        let mut cores = Self::cores(&cfg)?;
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open().await?;
        let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
        let ctx = Arc::new(LinkContext::new());

        // Radio side: one task per vehicle, one per radio for broadcasts.
        let mut vehicle_tx: BTreeMap<(usize, u32), mpsc::UnboundedSender<Cmd>> = BTreeMap::new();
        let mut bcast_tx: Vec<mpsc::UnboundedSender<Packet>> = Vec::new();
        let radio_errors: Vec<Arc<AtomicU64>> = cfg.radios.iter().map(|_| Arc::default()).collect();
        for (r, radio) in cfg.radios.iter().enumerate() {
            let mut b = Broadcaster::open(&ctx, &radio.broadcast)
                .await
                .map_err(|e| anyhow!("radio {r}: {e:#}"))?;
            let (btx, mut brx) = mpsc::unbounded_channel::<Packet>();
            let errors = radio_errors[r].clone();
            tokio::spawn(async move {
                while let Some(p) = brx.recv().await {
                    if let Err(e) = b.send(&p).await {
                        if errors.fetch_add(1, Ordering::Relaxed) < 5 {
                            tracing::warn!(radio = r, "broadcast failed: {e:#}");
                        }
                    }
                }
            });
            bcast_tx.push(btx);
            for v in &radio.vehicles {
                let (ctx_, ev, errors) = (ctx.clone(), tx.clone(), radio_errors[r].clone());
                let (ctx_tx, crx) = mpsc::unbounded_channel::<Cmd>();
                vehicle_tx.insert((r, v.spec.agent), ctx_tx);
                let (agent, uri, period) = (v.spec.agent, v.uri.clone(), cfg.battery_period_ms);
                tokio::spawn(vehicle_task(r, agent, uri, ctx_, period, crx, ev, errors));
            }
        }

        // Bus side.
        let mut subs = Vec::new();
        for core in &cores {
            for agent in core.agents() {
                let t = tx.clone();
                subs.push(
                    session
                        .declare_subscriber(keys.cmd_vel(agent))
                        .callback(move |s| {
                            let _ = t.send(Event::Cmd(
                                agent,
                                s.payload().to_bytes().into_owned(),
                                Instant::now(),
                            ));
                        })
                        .await
                        .map_err(|e| anyhow!("subscribe to agent {agent}'s commands: {e}"))?,
                );
            }
        }
        let t = tx.clone();
        subs.push(
            session
                .declare_subscriber(keys.mocap_frame())
                .callback(move |s| {
                    let _ = t.send(Event::Mocap(s.payload().to_bytes().into_owned(), Instant::now()));
                })
                .await
                .map_err(|e| anyhow!("subscribe to mocap frames: {e}"))?,
        );
        let t = tx.clone();
        subs.push(
            session
                .declare_subscriber(keys.operator())
                .callback(move |s| {
                    let _ = t.send(Event::Operator(s.payload().to_bytes().into_owned()));
                })
                .await
                .map_err(|e| anyhow!("subscribe to the operator: {e}"))?,
        );
        let t = tx.clone();
        subs.push(
            session
                .declare_subscriber(keys.radio_grounded())
                .callback(move |s| {
                    let _ = t.send(Event::Grounded(s.payload().to_bytes().into_owned()));
                })
                .await
                .map_err(|e| anyhow!("subscribe to the other bridges' groundings: {e}"))?,
        );
        drop(tx);
        // Reliable and not dropped under load: one message may land a whole swarm.
        let grounded_pub = session
            .declare_publisher(keys.radio_grounded())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .await
            .map_err(|e| anyhow!("declare grounding publisher: {e}"))?;
        let origin = process_origin();
        // What this process announced, and how many repeats are left.
        let mut announced: Option<(RadioGrounded, u32)> = None;
        let mut telemetry_pubs = Vec::new();
        for r in 0..cores.len() {
            telemetry_pubs.push(
                session
                    .declare_publisher(keys.radio_telemetry(cfg.radios[r].id))
                    .congestion_control(CongestionControl::Drop)
                    .priority(Priority::DataHigh)
                    .await
                    .map_err(|e| anyhow!("declare telemetry publisher: {e}"))?,
            );
        }
        tracing::info!(
            radios = cores.len(),
            agents = ?cores.iter().map(|c| c.agents()).collect::<Vec<_>>(),
            rate_hz = cfg.rate_hz,
            "radio bridge up"
        );

        let start = Instant::now();
        let t_of = |i: Instant| i.saturating_duration_since(start).as_secs_f64();
        let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.rate_hz));
        // A late tick is skipped, not made up in a burst: a burst of setpoints says nothing
        // newer than one.
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut telemetry = tokio::time::interval(TELEMETRY_PERIOD);
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        let mut leaving: Option<Instant> = None;
        let mut drops = Drops::default();
        let mut stats: BTreeMap<(usize, u32), LinkStats> = BTreeMap::new();
        // The swarm-level rule fired (once: afterwards every vehicle is landing or down).
        let mut swarm_landed = false;
        let send = |r: usize, out: Vec<(u32, Cmd)>| {
            for (agent, c) in out {
                if let Some(tx) = vehicle_tx.get(&(r, agent)) {
                    let _ = tx.send(c);
                }
            }
        };

        loop {
            let wake = tokio::select! {
                ev = rx.recv() => match ev {
                    Some(ev) => Wake::Event(ev),
                    None => break,
                },
                _ = ticker.tick() => Wake::Tick,
                _ = telemetry.tick() => Wake::Telemetry,
                _ = &mut shutdown, if leaving.is_none() => Wake::Shutdown,
            };
            // A tick acts on everything that has arrived: after this loop was held up (a
            // loaded host), the queued mocap frames and commands go in first, with their
            // arrival times, so a hold-up of this loop alone is not taken for a lost body
            // or a silent agent (the select would otherwise pick the tick first half the
            // time).
            let mut events = Vec::new();
            let wake = match wake {
                Wake::Event(ev) => {
                    events.push(ev);
                    Wake::Idle
                }
                w => w,
            };
            if matches!(wake, Wake::Tick) {
                while let Ok(ev) = rx.try_recv() {
                    events.push(ev);
                }
            }
            for ev in events {
                match ev {
                    Event::Cmd(key_agent, bytes, at) => match decode::<CmdVel>(&bytes) {
                        Err(e) => {
                            if e.kind() == "invalid" {
                                drops.invalid += 1
                            } else {
                                drops.malformed += 1
                            }
                            drops.note("command", &e);
                        }
                        Ok(c) if c.agent != key_agent => {
                            drops.invalid += 1;
                            drops.note(
                                "command",
                                &format!("body names agent {} on agent {key_agent}'s key", c.agent),
                            );
                        }
                        Ok(c) => match cores.iter_mut().find(|core| core.serves(c.agent)) {
                            Some(core) => {
                                if let Err(e) = core.on_command(&c, t_of(at)) {
                                    drops.invalid += 1;
                                    drops.note("command", &e);
                                }
                            }
                            None => {
                                drops.unknown_agent += 1;
                                drops.note("command", &format!("agent {} is not served here", c.agent));
                            }
                        },
                    },
                    Event::Mocap(bytes, at) => match decode::<MocapFrame>(&bytes) {
                        Err(e) => {
                            if e.kind() == "invalid" {
                                drops.invalid += 1
                            } else {
                                drops.malformed += 1
                            }
                            drops.note("mocap frame", &e);
                        }
                        Ok(f) => {
                            for (r, core) in cores.iter_mut().enumerate() {
                                for p in core.on_mocap(&f, t_of(at)) {
                                    let _ = bcast_tx[r].send(p);
                                }
                            }
                        }
                    },
                    Event::Operator(bytes) => match decode::<OperatorCmd>(&bytes) {
                        Err(e) => {
                            drops.malformed += 1;
                            drops.note("operator message", &e);
                        }
                        // Maneuvers are the sensing side's: they reach the vehicles
                        // as the agents' commands.
                        Ok(OperatorCmd {
                            action: OperatorAction::Maneuver(_),
                            ..
                        }) => {}
                        Ok(op) => {
                            let t = t_of(Instant::now());
                            tracing::warn!(action = ?op.action, "operator");
                            for (r, core) in cores.iter_mut().enumerate() {
                                match op.action {
                                    OperatorAction::Land => send(r, core.land_all(t)),
                                    OperatorAction::EmergencyStop => {
                                        let (out, bc) = core.estop_all(t);
                                        // The broadcast first: it reaches every vehicle on
                                        // the channel, even one whose link is down.
                                        let _ = bcast_tx[r].send(bc);
                                        send(r, out);
                                    }
                                    OperatorAction::Maneuver(_) => {}
                                }
                            }
                        }
                    },
                    Event::Grounded(bytes) => match decode::<RadioGrounded>(&bytes) {
                        Err(e) => {
                            drops.malformed += 1;
                            drops.note("grounding", &e);
                        }
                        Ok(g) if g.origin == origin => {}
                        Ok(g) => {
                            if cfg.swarm_land && !swarm_landed {
                                // Another process's vehicle is down: the formation law
                                // would pull these after it, as with one of our own.
                                tracing::warn!(
                                    agent = g.agent,
                                    reason = %g.reason,
                                    "another radio bridge grounded a vehicle: landing the swarm"
                                );
                                swarm_landed = true;
                                let t = t_of(Instant::now());
                                for (r, core) in cores.iter_mut().enumerate() {
                                    let out = core.land_all_because(t, Reason::SwarmLand);
                                    send(r, out);
                                }
                            }
                        }
                    },
                    Event::Battery {
                        radio,
                        agent,
                        vbat,
                        at,
                    } => cores[radio].on_battery(agent, vbat, t_of(at)),
                    Event::Link { radio, agent, up, at } => {
                        if up {
                            let out = cores[radio].link_up(agent, t_of(at));
                            send(radio, out);
                        } else {
                            cores[radio].link_down(agent, t_of(at));
                        }
                    }
                    Event::Stats {
                        radio,
                        agent,
                        stats: s,
                        at,
                    } => {
                        cores[radio].on_link_stats(agent, s.latency_ms, s.quality, s.supervisor, t_of(at));
                        stats.insert((radio, agent), s);
                    }
                }
            }
            match wake {
                Wake::Tick => {
                    let t = t_of(Instant::now());
                    for (r, core) in cores.iter_mut().enumerate() {
                        let out = core.tick(t);
                        send(r, out);
                    }
                    if cfg.swarm_land && !swarm_landed {
                        if let Some((agent, why)) = cores.iter().find_map(|c| c.left_formation()) {
                            // The formation law would pull the others towards a vehicle on
                            // the floor: land them all, now, before they follow it down.
                            tracing::warn!(
                                agent,
                                reason = why.name(),
                                "a vehicle left formation flight: landing the swarm"
                            );
                            swarm_landed = true;
                            for (r, core) in cores.iter_mut().enumerate() {
                                let out = core.land_all_because(t, Reason::SwarmLand);
                                send(r, out);
                            }
                            // And every other bridge process of the swarm.
                            let g = RadioGrounded {
                                origin,
                                agent,
                                reason: why.name().to_owned(),
                            };
                            let _ = grounded_pub.put(encode(&g)).await;
                            announced = Some((g, GROUNDED_REPEATS));
                        }
                    }
                    if let Some(since) = leaving {
                        if cores.iter().all(|c| c.all_down()) || since.elapsed() > SHUTDOWN_LAND_WAIT {
                            break;
                        }
                    }
                }
                Wake::Telemetry => {
                    if let Some((g, left)) = &mut announced {
                        if *left > 0 {
                            *left -= 1;
                            let _ = grounded_pub.put(encode(&*g)).await;
                        }
                    }
                    let t = t_of(Instant::now());
                    for (r, core) in cores.iter().enumerate() {
                        let mut vehicles = core.report(t);
                        for v in &mut vehicles {
                            if let Some(s) = stats.get(&(r, v.agent)) {
                                v.link_quality = s.quality;
                                v.latency_ms = s.latency_ms;
                                v.supervisor = s.supervisor;
                            }
                        }
                        let msg = RadioTelemetry {
                            radio: cfg.radios[r].id,
                            vehicles,
                            mocap_frames: core.mocap_frames,
                            pose_broadcasts: core.pose_broadcasts,
                            dropped_malformed: drops.malformed,
                            dropped_invalid: drops.invalid + core.bad_poses,
                            unknown_agent: drops.unknown_agent,
                            radio_errors: radio_errors[r].load(Ordering::Relaxed),
                        };
                        let _ = telemetry_pubs[r].put(encode(&msg)).await;
                    }
                }
                Wake::Shutdown => {
                    tracing::info!("shutting down: landing every airborne vehicle first");
                    leaving = Some(Instant::now());
                    let t = t_of(Instant::now());
                    for (r, core) in cores.iter_mut().enumerate() {
                        let out = core.land_all(t);
                        send(r, out);
                    }
                }
                Wake::Event(_) | Wake::Idle => {}
            }
        }
        // Let the vehicle tasks send what is queued (the last MotorsOff) before the runtime
        // goes away.
        tokio::time::sleep(Duration::from_millis(100)).await;
        drop(subs);
        let _ = session.close().await;
        Ok(())
    }
}

/// Send what the core decided through `crazyflie-lib` (which builds exactly
/// [`Cmd::packets`]).
pub async fn send_cmd(cf: &Crazyflie, c: Cmd) -> crazyflie_lib::Result<()> {
    let hl = &cf.high_level_commander;
    match c {
        Cmd::Velocity(v) => cf.commander.setpoint_velocity_world(v[0], v[1], v[2], 0.0).await,
        Cmd::HandOver { pos, yaw, duration_s } => {
            cf.commander.notify_setpoint_stop(NOTIFY_REMAIN_VALID_MS).await?;
            hl.go_to(pos[0], pos[1], pos[2], yaw, duration_s, false, false, None)
                .await
        }
        Cmd::TakeOff { height, duration_s } => hl.take_off(height, None, duration_s, None).await,
        Cmd::Land { duration_s } => {
            cf.commander.notify_setpoint_stop(NOTIFY_REMAIN_VALID_MS).await?;
            hl.land(0.0, None, duration_s, None).await
        }
        Cmd::MotorsOff => hl.stop(None).await,
        Cmd::EmergencyStop => cf.supervisor.send_emergency_stop().await,
    }
}

async fn connect(ctx: &LinkContext, uri: &LinkUri) -> anyhow::Result<Crazyflie> {
    let attempt = async {
        let link = link::open(ctx, uri).await?;
        Crazyflie::connect_from_link(link, NoTocCache)
            .await
            .map_err(|e| anyhow!("handshake: {e}"))
    };
    tokio::time::timeout(CONNECT_TIMEOUT, attempt)
        .await
        .map_err(|_| anyhow!("no answer within {CONNECT_TIMEOUT:?}"))?
}

#[allow(clippy::too_many_arguments)]
async fn vehicle_task(
    radio: usize,
    agent: u32,
    uri: LinkUri,
    ctx: Arc<LinkContext>,
    battery_period_ms: u64,
    mut cmds: mpsc::UnboundedReceiver<Cmd>,
    events: mpsc::UnboundedSender<Event>,
    errors: Arc<AtomicU64>,
) {
    let mut failures = 0u64;
    loop {
        let cf = match connect(&ctx, &uri).await {
            Ok(cf) => Arc::new(cf),
            Err(e) => {
                failures += 1;
                if failures <= 3 || failures.is_multiple_of(60) {
                    tracing::warn!(radio, agent, ?uri, "cannot connect (attempt {failures}): {e:#}");
                }
                // What was decided for a vehicle out of reach is out of date by the time
                // it is back; the core re-sends what still matters (a landing).
                while cmds.try_recv().is_ok() {}
                tokio::time::sleep(RECONNECT_PAUSE).await;
                continue;
            }
        };
        while cmds.try_recv().is_ok() {}
        tracing::info!(radio, agent, ?uri, "connected");
        let _ = events.send(Event::Link {
            radio,
            agent,
            up: true,
            at: Instant::now(),
        });
        let battery = tokio::spawn(battery_task(
            radio,
            agent,
            cf.clone(),
            battery_period_ms,
            events.clone(),
        ));
        let mut health = tokio::spawn(health_task(radio, agent, cf.clone(), events.clone()));
        let reason = loop {
            tokio::select! {
                c = cmds.recv() => match c {
                    Some(c) => {
                        if let Err(e) = send_cmd(&cf, c).await {
                            errors.fetch_add(1, Ordering::Relaxed);
                            break format!("send failed: {e}");
                        }
                    }
                    None => {
                        battery.abort();
                        health.abort();
                        cf.disconnect().await;
                        return;
                    }
                },
                _ = &mut health => break "no answer to pings".to_owned(),
            }
        };
        tracing::warn!(radio, agent, "link lost: {reason}");
        battery.abort();
        health.abort();
        let _ = events.send(Event::Link {
            radio,
            agent,
            up: false,
            at: Instant::now(),
        });
        let _ = tokio::time::timeout(Duration::from_secs(2), cf.disconnect()).await;
        failures = 0;
    }
}

/// Stream `pm.vbat` into the core. A firmware without it leaves the vehicle waiting
/// ("no-battery-reading"), never flying blind on its battery.
async fn battery_task(
    radio: usize,
    agent: u32,
    cf: Arc<Crazyflie>,
    period_ms: u64,
    events: mpsc::UnboundedSender<Event>,
) {
    let result: anyhow::Result<()> = async {
        let mut block = cf.log.create_block().await.map_err(|e| anyhow!("{e}"))?;
        block
            .add_variable("pm.vbat")
            .await
            .map_err(|e| anyhow!("pm.vbat: {e}"))?;
        let period = LogPeriod::from_millis(period_ms).map_err(|e| anyhow!("{e}"))?;
        let stream = block.start(period).await.map_err(|e| anyhow!("{e}"))?;
        loop {
            let d = stream.next().await.map_err(|e| anyhow!("{e}"))?;
            if let Some(v) = d.data.get("pm.vbat") {
                let _ = events.send(Event::Battery {
                    radio,
                    agent,
                    vbat: v.to_f64_lossy(),
                    at: Instant::now(),
                });
            }
        }
    }
    .await;
    if let Err(e) = result {
        tracing::warn!(radio, agent, "no battery telemetry: {e:#}");
    }
}

/// Once a second: the echo round trip, the link statistics and the supervisor's bits.
/// Returns when the link stops answering.
async fn health_task(radio: usize, agent: u32, cf: Arc<Crazyflie>, events: mpsc::UnboundedSender<Event>) {
    let mut lost = 0;
    let mut every = tokio::time::interval(HEALTH_PERIOD);
    loop {
        every.tick().await;
        let latency_ms = match cf.link_service.ping().await {
            Ok(ms) => {
                lost = 0;
                Some(ms)
            }
            Err(_) => {
                lost += 1;
                if lost >= PINGS_LOST_IS_DOWN {
                    return;
                }
                None
            }
        };
        let quality = cf.link_service.get_statistics().await.link_quality.map(f64::from);
        let supervisor = tokio::time::timeout(Duration::from_secs(1), cf.supervisor.read_bitfield())
            .await
            .ok()
            .and_then(|r| r.ok())
            .map(|b| b.raw);
        let _ = events.send(Event::Stats {
            radio,
            agent,
            stats: LinkStats {
                quality,
                latency_ms,
                supervisor,
            },
            at: Instant::now(),
        });
    }
}
