//! `skein-ros`: a live ROS 2 mirror of a Skein swarm (issue 21 part 2, docs/ROS2.md).
//!
//! Two Zenoh sessions, never bridged to each other:
//! - the **Skein side**: a client of the swarm's router with its own login (`ros`, see
//!   deploy/src/acl.rs), which may hear the world's state, the agents' commands and status,
//!   and say nothing but operator commands;
//! - the **ROS side**: a [hiroz](https://crates.io/crates/hiroz) context (ZettaScale's ROS 2
//!   over Zenoh, rmw_zenoh compatible: data keys, liveliness tokens, attachments, type
//!   hashes) connected to the ROS host's `rmw_zenohd`, or in `--mode bridge-ros2dds` a plain
//!   Zenoh session that puts raw CDR on `<ROS name without the leading />`, as
//!   zenoh-bridge-ros2dds maps names.
//!
//! What is heard is copied into a bounded queue by the Zenoh callbacks (dropped and counted
//! if the mirror falls behind, so the swarm never waits for ROS) and republished by one
//! worker thread. Counters go to stdout as one JSON line every `--status-period-s`.

mod convert;
mod inbound;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{anyhow, bail, Context};
use clap::{CommandFactory, FromArgMatches, Parser, ValueEnum};
use hiroz::msg::ZMessage;
use hiroz::pubsub::ZPub;
use hiroz::{Builder, WithTypeInfo};
use skein_protocol::{decode, encode, AgentStatus, CmdVel, Keys, OperatorCmd, WorldState};
use zenoh::Wait;

use crate::inbound::{InCounters, Rates, Refusal, Seq};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// rmw_zenoh's conventions (ROS 2 nodes with RMW_IMPLEMENTATION=rmw_zenoh_cpp).
    RmwZenoh,
    /// zenoh-bridge-ros2dds' plain keys: `skein/vehicle_0/pose`, raw CDR, no attachment.
    BridgeRos2dds,
}

#[derive(Debug, Parser)]
#[command(
    name = "skein-ros",
    about = "Mirror a Skein swarm onto ROS 2 (rmw_zenoh or zenoh-bridge-ros2dds), with land, e-stop and live maneuvers back in"
)]
struct Args {
    /// A running swarm's directory (`skein up --out DIR`, `skein run --out DIR`): its
    /// swarm.json names the swarm and the router, and its secrets hold the `ros` login
    /// (ros.json5 beside the operator's config). Flags given as well win.
    #[arg(long)]
    run: Option<PathBuf>,
    /// The Skein router's endpoint(s).
    #[arg(
        long,
        env = "SKEIN_CONNECT",
        value_delimiter = ',',
        default_value = "tcp/127.0.0.1:7447"
    )]
    connect: Vec<String>,
    /// Swarm name: Skein's keys live under skein/v1/<swarm>/.
    #[arg(long, env = "SKEIN_SWARM", default_value = "default")]
    swarm: String,
    /// A zenoh JSON5 config for the Skein side (credentials, TLS); the login can also come
    /// from SKEIN_ZENOH_USER / SKEIN_ZENOH_PASSWORD (the `ros` login of `skein secrets`).
    #[arg(long, env = "SKEIN_ZENOH_CONFIG")]
    zenoh_config: Option<PathBuf>,
    /// The ROS side's router (`rmw_zenohd`, or the zenoh-bridge-ros2dds endpoint).
    #[arg(
        long,
        env = "SKEIN_ROS_CONNECT",
        value_delimiter = ',',
        default_value = "tcp/127.0.0.1:7447"
    )]
    ros_connect: Vec<String>,
    /// Where the ROS side listens for rmw_zenoh peers (hiroz's default: tcp/localhost:0,
    /// which is right when the ROS nodes are on this host; e.g. tcp/0.0.0.0:0 when they are
    /// not).
    #[arg(long, value_delimiter = ',')]
    ros_listen: Vec<String>,
    /// ROS domain id (rmw_zenoh: the first chunk of every key).
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0)]
    domain: usize,
    #[arg(long, value_enum, default_value_t = Mode::RmwZenoh)]
    mode: Mode,
    /// Mirror only: no land, e-stop or maneuver topics.
    #[arg(long)]
    read_only: bool,
    /// Speed of a /skein/move (m/s), as `skein move --speed`.
    #[arg(long, default_value_t = 0.2)]
    move_speed: f64,
    /// Rate of a /skein/turn (deg/s), as `skein turn --rate`.
    #[arg(long, default_value_t = 10.0)]
    turn_rate: f64,
    /// Rate of a /skein/scale (fraction of the size per second), as `skein scale --rate`.
    #[arg(long, default_value_t = 0.1)]
    scale_rate: f64,
    /// Seconds between two status lines on stdout.
    #[arg(long, default_value_t = 1.0)]
    status_period_s: f64,
    /// Samples the callbacks may queue for the worker before dropping (and counting) them.
    #[arg(long, default_value_t = 8192)]
    queue: usize,
    /// Vehicles/agents with an id at or above this are not mirrored (one publisher each).
    #[arg(long, default_value_t = 1024)]
    max_vehicles: u32,
    /// Seconds to wait for either router at start-up.
    #[arg(long, default_value_t = 30.0)]
    connect_timeout_s: f64,
}

/// What the Skein-side callbacks hand the worker.
enum Heard {
    World(Vec<u8>, u64),
    Cmd(Vec<u8>, u64),
    Status(Vec<u8>, u64),
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[derive(Default)]
struct OutCounters {
    heard: AtomicU64,
    queue_dropped: AtomicU64,
    undecodable: AtomicU64,
    beyond_max_vehicles: AtomicU64,
    published: AtomicU64,
    publish_failed: AtomicU64,
    world_states: AtomicU64,
    cmd_vels: AtomicU64,
    statuses: AtomicU64,
    /// Worker time from dequeue to the last put of one Skein message (ns, summed).
    work_ns: AtomicU64,
    work_max_ns: AtomicU64,
}

impl OutCounters {
    fn json(&self) -> serde_json::Value {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let handled = g(&self.world_states) + g(&self.cmd_vels) + g(&self.statuses);
        serde_json::json!({
            "heard": g(&self.heard),
            "queue_dropped": g(&self.queue_dropped),
            "undecodable": g(&self.undecodable),
            "beyond_max_vehicles": g(&self.beyond_max_vehicles),
            "world_states": g(&self.world_states),
            "cmd_vels": g(&self.cmd_vels),
            "statuses": g(&self.statuses),
            "ros_published": g(&self.published),
            "ros_publish_failed": g(&self.publish_failed),
            "work_mean_us": if handled > 0 { g(&self.work_ns) as f64 / handled as f64 / 1e3 } else { 0.0 },
            "work_max_us": g(&self.work_max_ns) as f64 / 1e3,
        })
    }
}

/// The ROS side.
enum Out {
    Rmw(Box<hiroz::node::ZNode>),
    Plain(zenoh::Session),
}

/// Publishers of one message type, by ROS topic, made on first use.
struct Pubs<T: ZMessage + WithTypeInfo> {
    by_topic: HashMap<String, ZPub<T, T::Serdes>>,
}

impl<T: ZMessage + WithTypeInfo> Pubs<T> {
    fn new() -> Self {
        Pubs {
            by_topic: HashMap::new(),
        }
    }

    fn publish(&mut self, out: &Out, topic: &str, msg: &T) -> anyhow::Result<()> {
        match out {
            Out::Rmw(node) => {
                if !self.by_topic.contains_key(topic) {
                    let p = node
                        .create_pub::<T>(topic)
                        .build()
                        .map_err(|e| anyhow!("ROS publisher {topic}: {e}"))?;
                    self.by_topic.insert(topic.to_owned(), p);
                }
                self.by_topic[topic]
                    .publish(msg)
                    .map_err(|e| anyhow!("publish {topic}: {e}"))
            }
            Out::Plain(s) => s
                .put(plain_key(topic), msg.serialize())
                .wait()
                .map_err(|e| anyhow!("put {topic}: {e}")),
        }
    }
}

/// zenoh-bridge-ros2dds' key for a ROS name: the name without its leading `/`.
fn plain_key(topic: &str) -> &str {
    topic.trim_start_matches('/')
}

struct Mirror {
    out: Out,
    tf: Pubs<hiroz_msgs::tf2_msgs::TFMessage>,
    poses: Pubs<hiroz_msgs::geometry_msgs::PoseStamped>,
    twists: Pubs<hiroz_msgs::geometry_msgs::TwistStamped>,
    diagnostics: Pubs<hiroz_msgs::diagnostic_msgs::DiagnosticArray>,
    markers: Pubs<hiroz_msgs::visualization_msgs::MarkerArray>,
    max_vehicles: u32,
    c: Arc<OutCounters>,
}

impl Mirror {
    fn done(&self, r: anyhow::Result<()>) {
        match r {
            Ok(()) => self.c.published.fetch_add(1, Ordering::Relaxed),
            Err(e) => {
                tracing::warn!("{e:#}");
                self.c.publish_failed.fetch_add(1, Ordering::Relaxed)
            }
        };
    }

    fn handle(&mut self, h: Heard) {
        let t0 = Instant::now();
        match h {
            Heard::World(b, at) => {
                let Ok(ws) = decode::<WorldState>(&b) else {
                    self.c.undecodable.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                self.c.world_states.fetch_add(1, Ordering::Relaxed);
                let r = self.tf.publish(&self.out, "/tf", &convert::tf_of(&ws, at));
                self.done(r);
                for v in &ws.vehicles {
                    if v.id >= self.max_vehicles {
                        self.c.beyond_max_vehicles.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let r =
                        self.poses
                            .publish(&self.out, &convert::pose_topic(v.id), &convert::pose_of(v, at));
                    self.done(r);
                }
                let r = self
                    .markers
                    .publish(&self.out, "/skein/formation", &convert::markers_of(&ws, at));
                self.done(r);
            }
            Heard::Cmd(b, at) => {
                let Ok(c) = decode::<CmdVel>(&b) else {
                    self.c.undecodable.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                if c.agent >= self.max_vehicles {
                    self.c.beyond_max_vehicles.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                self.c.cmd_vels.fetch_add(1, Ordering::Relaxed);
                let r = self.twists.publish(
                    &self.out,
                    &convert::cmd_vel_topic(c.agent),
                    &convert::twist_of(&c, at),
                );
                self.done(r);
            }
            Heard::Status(b, at) => {
                let Ok(s) = decode::<AgentStatus>(&b) else {
                    self.c.undecodable.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                self.c.statuses.fetch_add(1, Ordering::Relaxed);
                let r = self
                    .diagnostics
                    .publish(&self.out, "/diagnostics", &convert::diagnostics_of(&s, at));
                self.done(r);
            }
        }
        let ns = t0.elapsed().as_nanos() as u64;
        self.c.work_ns.fetch_add(ns, Ordering::Relaxed);
        self.c.work_max_ns.fetch_max(ns, Ordering::Relaxed);
    }
}

fn offer(tx: &SyncSender<Heard>, c: &OutCounters, h: Heard) {
    c.heard.fetch_add(1, Ordering::Relaxed);
    match tx.try_send(h) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            c.queue_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

fn skein_config(a: &Args) -> anyhow::Result<zenoh::Config> {
    let mut cfg = match &a.zenoh_config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| anyhow!("{}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let set = |cfg: &mut zenoh::Config, k: &str, v: String| {
        cfg.insert_json5(k, &v).map_err(|e| anyhow!("config {k}: {e}"))
    };
    set(&mut cfg, "mode", "\"client\"".into())?;
    set(&mut cfg, "connect/endpoints", serde_json::to_string(&a.connect)?)?;
    set(
        &mut cfg,
        "connect/timeout_ms",
        ((a.connect_timeout_s.max(0.0) * 1000.0) as i64).to_string(),
    )?;
    set(&mut cfg, "scouting/multicast/enabled", "false".into())?;
    match (
        std::env::var("SKEIN_ZENOH_USER"),
        std::env::var("SKEIN_ZENOH_PASSWORD"),
    ) {
        (Ok(u), Ok(p)) => {
            set(&mut cfg, "transport/auth/usrpwd/user", serde_json::to_string(&u)?)?;
            set(
                &mut cfg,
                "transport/auth/usrpwd/password",
                serde_json::to_string(&p)?,
            )?;
        }
        (Err(_), Err(_)) => {}
        _ => bail!("set both SKEIN_ZENOH_USER and SKEIN_ZENOH_PASSWORD, or neither"),
    }
    Ok(cfg)
}

/// The ROS side's session config for the plain-key mode: a client of the bridge's router.
fn plain_config(a: &Args) -> anyhow::Result<zenoh::Config> {
    let mut cfg = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"client\"".to_owned()),
        ("connect/endpoints", serde_json::to_string(&a.ros_connect)?),
        (
            "connect/timeout_ms",
            ((a.connect_timeout_s.max(0.0) * 1000.0) as i64).to_string(),
        ),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        cfg.insert_json5(k, &v).map_err(|e| anyhow!("config {k}: {e}"))?;
    }
    Ok(cfg)
}

/// One inbound topic's ROS subscriber, held for its lifetime.
type Held = Box<dyn std::any::Any + Send>;

/// The payload as received, for our own checks (hiroz would decode and only log failures).
struct RawCdr;

impl hiroz::msg::ZDeserializer for RawCdr {
    type Input<'a> = &'a [u8];
    type Output = Vec<u8>;
    type Error = std::convert::Infallible;
    fn deserialize(input: &[u8]) -> Result<Vec<u8>, std::convert::Infallible> {
        Ok(input.to_vec())
    }
}

struct Inbound {
    rates: Rates,
    c: Arc<InCounters>,
    tx: SyncSender<OperatorCmd>,
    seq: Seq,
}

impl Inbound {
    fn take(&self, topic: &str, payload: &[u8]) {
        match inbound::action_of(topic, payload, &self.rates) {
            Ok(action) => {
                self.c.accepted.fetch_add(1, Ordering::Relaxed);
                let cmd = OperatorCmd {
                    seq: self.seq.next(),
                    action,
                };
                tracing::info!(topic, ?action, "operator command from ROS");
                if self.tx.try_send(cmd).is_err() {
                    self.c.send_failed.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(r) => self.refuse(topic, &r),
        }
    }

    fn refuse(&self, topic: &str, r: &Refusal) {
        tracing::warn!(topic, reason = r.kind(), "refused: {r:?}");
        self.c.refuse(r);
    }
}

/// Subscribe to one operator topic with its type on rmw_zenoh, and count as a wrong type
/// anything put on the same topic with another type name or hash.
fn rmw_inbound<T>(
    node: &hiroz::node::ZNode,
    domain: usize,
    topic: &'static str,
    inb: &Arc<Inbound>,
) -> anyhow::Result<Vec<Held>>
where
    T: ZMessage + WithTypeInfo + Send + Sync + 'static,
{
    let i = inb.clone();
    let sub = node
        .create_sub::<T>(topic)
        .with_serdes::<RawCdr>()
        .build_with_callback(move |bytes: Vec<u8>| i.take(topic, &bytes))
        .map_err(|e| anyhow!("ROS subscriber {topic}: {e}"))?;
    let exact = hiroz_protocol::KeyExprFormat::default()
        .topic_key_expr(sub.entity())
        .map_err(|e| anyhow!("key of {topic}: {e}"))?
        .as_str()
        .to_owned();
    let any_type = format!("{domain}{topic}/*/*");
    let i = inb.clone();
    let watch = node
        .session()
        .declare_subscriber(any_type.clone())
        .callback(move |s| {
            if s.key_expr().as_str() != exact {
                i.refuse(
                    topic,
                    &Refusal::WrongType(format!("{} (expected {exact})", s.key_expr())),
                );
            }
        })
        .wait()
        .map_err(|e| anyhow!("subscribe {any_type}: {e}"))?;
    Ok(vec![Box::new(sub), Box::new(watch)])
}

fn open_inbound(a: &Args, out: &Out, inb: &Arc<Inbound>) -> anyhow::Result<Vec<Held>> {
    use hiroz_msgs::geometry_msgs::Vector3;
    use hiroz_msgs::std_msgs::{Empty, Float64, UInt32};
    use inbound::*;
    let mut held = Vec::new();
    match out {
        Out::Rmw(node) => {
            let d = a.domain;
            held.extend(rmw_inbound::<Empty>(node, d, LAND, inb)?);
            held.extend(rmw_inbound::<Empty>(node, d, ESTOP, inb)?);
            held.extend(rmw_inbound::<Vector3>(node, d, MOVE, inb)?);
            held.extend(rmw_inbound::<Float64>(node, d, TURN, inb)?);
            held.extend(rmw_inbound::<Float64>(node, d, SCALE, inb)?);
            held.extend(rmw_inbound::<UInt32>(node, d, RESHAPE, inb)?);
        }
        Out::Plain(s) => {
            for topic in TOPICS {
                let i = inb.clone();
                let sub = s
                    .declare_subscriber(plain_key(topic))
                    .callback(move |s| i.take(topic, &s.payload().to_bytes()))
                    .wait()
                    .map_err(|e| anyhow!("subscribe {topic}: {e}"))?;
                held.push(Box::new(sub));
            }
        }
    }
    Ok(held)
}

fn status_line(out: &OutCounters, inc: &InCounters, mode: Mode) {
    let line = serde_json::json!({ "skein_ros": {
        "mode": format!("{mode:?}"),
        "out": out.json(),
        "in": inc.json(),
    }});
    println!("{line}");
}

/// Fill swarm, router and login from a run directory's swarm.json (flags and environment
/// given explicitly win).
fn from_run_dir(a: &mut Args, matches: &clap::ArgMatches) -> anyhow::Result<()> {
    let Some(dir) = a.run.clone() else {
        return Ok(());
    };
    let p = dir.join("swarm.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let info: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
    let given = |id: &str| {
        matches!(
            matches.value_source(id),
            Some(clap::parser::ValueSource::CommandLine | clap::parser::ValueSource::EnvVariable)
        )
    };
    if !given("swarm") {
        if let Some(s) = info["swarm"].as_str() {
            a.swarm = s.to_owned();
        }
    }
    if !given("connect") {
        if let Some(eps) = info["connect"].as_array() {
            a.connect = eps.iter().filter_map(|e| e.as_str().map(str::to_owned)).collect();
        }
    }
    if !given("zenoh_config") {
        let op = info["operator_config"]
            .as_str()
            .ok_or_else(|| anyhow!("{}: no operator_config", p.display()))?;
        let ros = Path::new(op).with_file_name("ros.json5");
        if !ros.is_file() {
            bail!(
                "{}: no such file (a run from before the ros login existed? run it again)",
                ros.display()
            );
        }
        a.zenoh_config = Some(ros);
    }
    Ok(())
}

fn run(a: Args) -> anyhow::Result<()> {
    let keys = Keys::new(&a.swarm).map_err(|e| anyhow!("--swarm: {e}"))?;
    if !(a.status_period_s.is_finite() && a.status_period_s > 0.0) {
        bail!("--status-period-s must be a positive number");
    }
    let rates = Rates {
        move_speed: a.move_speed,
        turn_rate_deg_s: a.turn_rate,
        scale_rate: a.scale_rate,
    };

    let skein = zenoh::open(skein_config(&a)?)
        .wait()
        .map_err(|e| anyhow!("cannot join the swarm at {}: {e}", a.connect.join(",")))?;
    let out = match a.mode {
        Mode::RmwZenoh => {
            let mut ctx = hiroz::context::ZContextBuilder::default()
                .with_domain_id(a.domain)
                .with_connect_endpoints(a.ros_connect.clone())
                .with_json("scouting/multicast/enabled", false);
            if !a.ros_listen.is_empty() {
                ctx = ctx.with_listen_endpoints(a.ros_listen.clone());
            }
            let ctx = ctx
                .build()
                .map_err(|e| anyhow!("cannot open the ROS side at {}: {e}", a.ros_connect.join(",")))?;
            let node = ctx
                .create_node("skein_mirror")
                .without_parameters()
                .build()
                .map_err(|e| anyhow!("ROS node: {e}"))?;
            Out::Rmw(Box::new(node))
        }
        Mode::BridgeRos2dds => Out::Plain(
            zenoh::open(plain_config(&a)?)
                .wait()
                .map_err(|e| anyhow!("cannot open the ROS side at {}: {e}", a.ros_connect.join(",")))?,
        ),
    };

    let oc = Arc::new(OutCounters::default());
    let ic = Arc::new(InCounters::default());
    let (tx, rx) = sync_channel::<Heard>(a.queue.max(1));
    let mut subs = Vec::new();
    type Make = fn(Vec<u8>, u64) -> Heard;
    for (key, make) in [
        (keys.world_state(), Heard::World as Make),
        (keys.cmd_vel_all(), Heard::Cmd as Make),
        (keys.status_all(), Heard::Status as Make),
    ] {
        let (tx, c) = (tx.clone(), oc.clone());
        let sub = skein
            .declare_subscriber(key.clone())
            .callback(move |s| {
                let h = make(s.payload().to_bytes().into_owned(), now_ns());
                offer(&tx, &c, h);
            })
            .wait()
            .map_err(|e| anyhow!("subscribe {key}: {e}"))?;
        subs.push(sub);
    }
    drop(tx);

    // The way back in: validated ROS messages become operator commands, put by one thread.
    let (otx, orx) = sync_channel::<OperatorCmd>(64);
    let inb = Arc::new(Inbound {
        rates,
        c: ic.clone(),
        tx: otx,
        seq: Seq::default(),
    });
    let _held = if a.read_only {
        Vec::new()
    } else {
        open_inbound(&a, &out, &inb).context("the way back in")?
    };
    drop(inb);
    let operator = skein
        .declare_publisher(keys.operator())
        .wait()
        .map_err(|e| anyhow!("publisher {}: {e}", keys.operator()))?;
    let ic2 = ic.clone();
    let sender = std::thread::spawn(move || {
        while let Ok(cmd) = orx.recv() {
            match operator.put(encode(&cmd)).wait() {
                Ok(()) => ic2.sent.fetch_add(1, Ordering::Relaxed),
                Err(e) => {
                    tracing::warn!("operator command: {e}");
                    ic2.send_failed.fetch_add(1, Ordering::Relaxed)
                }
            };
        }
    });

    let stop = Arc::new(AtomicBool::new(false));
    let worker = {
        let (stop, oc, ic) = (stop.clone(), oc.clone(), ic.clone());
        let period = Duration::from_secs_f64(a.status_period_s);
        let mode = a.mode;
        let mut m = Mirror {
            out,
            tf: Pubs::new(),
            poses: Pubs::new(),
            twists: Pubs::new(),
            diagnostics: Pubs::new(),
            markers: Pubs::new(),
            max_vehicles: a.max_vehicles,
            c: oc.clone(),
        };
        std::thread::spawn(move || {
            work(&mut m, &rx, &stop, period, mode, &ic);
            m
        })
    };
    eprintln!(
        "skein-ros: mirroring swarm {} ({}) onto ROS 2 at {} ({:?}, domain {}){}",
        a.swarm,
        a.connect.join(","),
        a.ros_connect.join(","),
        a.mode,
        a.domain,
        if a.read_only { ", read-only" } else { "" }
    );
    status_line(&oc, &ic, a.mode);

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {},
            _ = term.recv() => {},
        }
        anyhow::Ok(())
    })?;
    stop.store(true, Ordering::Relaxed);
    drop(subs);
    let m = worker
        .join()
        .map_err(|_| anyhow!("the mirror's worker panicked"))?;
    drop(_held);
    let _ = sender.join();
    status_line(&oc, &ic, a.mode);
    drop(m);
    let _ = skein.close().wait();
    Ok(())
}

fn work(
    m: &mut Mirror,
    rx: &Receiver<Heard>,
    stop: &AtomicBool,
    period: Duration,
    mode: Mode,
    ic: &InCounters,
) {
    let mut next = Instant::now() + period;
    while !stop.load(Ordering::Relaxed) {
        match rx.recv_timeout(
            next.saturating_duration_since(Instant::now())
                .max(Duration::from_millis(1)),
        ) {
            Ok(h) => m.handle(h),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if Instant::now() >= next {
            status_line(&m.c, ic, mode);
            next += period;
        }
    }
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "skein_ros=info,hiroz=warn,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let matches = Args::command().get_matches();
    let args = Args::from_arg_matches(&matches).and_then(|mut a| {
        from_run_dir(&mut a, &matches)
            .map_err(|e| clap::Error::raw(clap::error::ErrorKind::InvalidValue, format!("--run: {e:#}\n")))?;
        Ok(a)
    });
    let args = match args {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-ros: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
