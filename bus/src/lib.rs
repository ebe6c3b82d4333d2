//! Opening Zenoh sessions the same way in every Skein process.
//!
//! Topology (README.md, "How it works"): one router; every other process is a *client*
//! of it. Clients never open peer links, so the router sees (and its access-control list
//! can police) every message. Multicast scouting is off: endpoints are always explicit,
//! which works the same on a laptop, in containers and across hosts.

use zenoh::Session;

pub use zenoh;

/// Default router endpoint for a local swarm.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("zenoh configuration: {0}")]
    Config(String),
    #[error(
        "cannot open a zenoh session to {endpoints}: {reason} (is the router running? `skein` starts one; \
         a router with access control also refuses missing or wrong credentials)"
    )]
    Open { endpoints: String, reason: String },
}

/// A Zenoh user name and password (the router checks them against its dictionary and
/// applies that user's access-control rules). `Debug` never prints the password.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    pub user: String,
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("user", &self.user)
            .field("password", &"<redacted>")
            .finish()
    }
}

/// Environment variables that carry credentials to a process (never the command line,
/// which any local user can read in `ps`).
pub const ENV_USER: &str = "SKEIN_ZENOH_USER";
pub const ENV_PASSWORD: &str = "SKEIN_ZENOH_PASSWORD";

impl Credentials {
    /// `SKEIN_ZENOH_USER` and `SKEIN_ZENOH_PASSWORD`, both or neither.
    pub fn from_env() -> Result<Option<Credentials>, BusError> {
        match (std::env::var(ENV_USER), std::env::var(ENV_PASSWORD)) {
            (Ok(user), Ok(password)) => Ok(Some(Credentials { user, password })),
            (Err(_), Err(_)) => Ok(None),
            _ => Err(BusError::Config(format!(
                "set both {ENV_USER} and {ENV_PASSWORD}, or neither"
            ))),
        }
    }

    /// Put these credentials into a zenoh config (`transport/auth/usrpwd`).
    pub fn apply(&self, cfg: &mut zenoh::Config) -> Result<(), BusError> {
        let q = |s: &str| serde_json::to_string(s).expect("strings serialise");
        set(cfg, "transport/auth/usrpwd/user", &q(&self.user))?;
        set(cfg, "transport/auth/usrpwd/password", &q(&self.password))
    }
}

/// Command-line options every process that joins a swarm accepts.
#[derive(Debug, Clone, clap::Args)]
pub struct BusArgs {
    /// Router endpoint(s) to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "connect", env = "SKEIN_CONNECT", value_delimiter = ',', default_value = DEFAULT_ENDPOINT)]
    pub connect: Vec<String>,
    /// Swarm name: all keys live under skein/v1/<swarm>/.
    #[arg(long, env = "SKEIN_SWARM", default_value = "default")]
    pub swarm: String,
    /// A zenoh JSON5 config file applied first (credentials, TLS, ...); explicit flags win.
    #[arg(long, env = "SKEIN_ZENOH_CONFIG")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Seconds to wait for the router at start-up before giving up.
    #[arg(long, env = "SKEIN_CONNECT_TIMEOUT_S", default_value_t = 30.0)]
    pub connect_timeout_s: f64,
    /// Credentials set by the program itself; they win over the environment, which wins
    /// over `--zenoh-config`.
    #[arg(skip)]
    pub credentials: Option<Credentials>,
}

impl BusArgs {
    pub fn local(endpoint: &str, swarm: &str) -> BusArgs {
        BusArgs {
            connect: vec![endpoint.to_owned()],
            swarm: swarm.to_owned(),
            zenoh_config: None,
            connect_timeout_s: 30.0,
            credentials: None,
        }
    }

    /// Open a client session. Credentials: `self.credentials`, else `SKEIN_ZENOH_USER` /
    /// `SKEIN_ZENOH_PASSWORD` (environment, so they never show up in `ps`), else whatever
    /// the `--zenoh-config` file holds.
    pub async fn open(&self) -> Result<Session, BusError> {
        self.open_with(self.client_config()?).await
    }

    /// Open a client session that publishes a burst of measurements every step (the
    /// world, the sensing service): [`open`](Self::open) with room for a whole step's
    /// fan-out in the send queue ([`FANOUT_QUEUE_BATCHES`]).
    pub async fn open_fanout(&self) -> Result<Session, BusError> {
        let mut cfg = self.client_config()?;
        set(
            &mut cfg,
            "transport/link/tx/queue/size/real_time",
            &FANOUT_QUEUE_BATCHES.to_string(),
        )?;
        self.open_with(cfg).await
    }

    async fn open_with(&self, cfg: zenoh::Config) -> Result<Session, BusError> {
        zenoh::open(cfg).await.map_err(|e| BusError::Open {
            endpoints: self.connect.join(","),
            reason: e.to_string(),
        })
    }

    /// The client configuration [`open`](Self::open) uses.
    pub fn client_config(&self) -> Result<zenoh::Config, BusError> {
        let mut cfg = match &self.zenoh_config {
            Some(p) => {
                zenoh::Config::from_file(p).map_err(|e| BusError::Config(format!("{}: {e}", p.display())))?
            }
            None => zenoh::Config::default(),
        };
        set(&mut cfg, "mode", "\"client\"")?;
        let eps = serde_json::to_string(&self.connect).expect("endpoints serialise");
        set(&mut cfg, "connect/endpoints", &eps)?;
        let timeout_ms = (self.connect_timeout_s.max(0.0) * 1000.0) as i64;
        set(&mut cfg, "connect/timeout_ms", &timeout_ms.to_string())?;
        common(&mut cfg)?;
        let creds = match &self.credentials {
            Some(c) => Some(c.clone()),
            None => Credentials::from_env()?,
        };
        if let Some(c) = creds {
            c.apply(&mut cfg)?;
        }
        Ok(cfg)
    }
}

/// Batches (of up to 64 KiB on TCP) in the real-time send queue of a process that fans
/// measurements out: zenoh's most, against its default of 2. A world step of 100 agents
/// with complete graphs is 100 measurements of 2.8 KB, 280 KB, and under load the send
/// thread may not run until the world has pushed all of them: with 2 batches the
/// measurements of agents 38-99 were dropped on such steps (`skein bench`, BENCHMARKS.md).
pub const FANOUT_QUEUE_BATCHES: u32 = 16;

/// Settings shared by clients and routers.
fn common(cfg: &mut zenoh::Config) -> Result<(), BusError> {
    set(cfg, "scouting/multicast/enabled", "false")?;
    // Detect a hung (not crashed) process within ~2 s instead of the default 10 s.
    set(cfg, "transport/link/tx/lease", "2000")?;
    // Come back quickly after a router restart.
    set(
        cfg,
        "connect/retry",
        "{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }",
    )?;
    Ok(())
}

/// Set one configuration key to a JSON5 value, with the key in the error.
pub fn set(cfg: &mut zenoh::Config, key: &str, value: &str) -> Result<(), BusError> {
    cfg.insert_json5(key, value)
        .map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
}

/// Open a router session listening on `listen`, optionally starting from a JSON5 config
/// file (ACL and credentials). The returned session *is* the router while it lives.
pub async fn open_router(
    listen: &[String],
    config_file: Option<&std::path::Path>,
) -> Result<Session, BusError> {
    let cfg = router_config(listen, config_file)?;
    zenoh::open(cfg).await.map_err(|e| BusError::Open {
        endpoints: listen.join(","),
        reason: e.to_string(),
    })
}

/// A router configuration listening on `listen`, starting from a JSON5 config file (ACL,
/// credentials dictionary).
pub fn router_config(
    listen: &[String],
    config_file: Option<&std::path::Path>,
) -> Result<zenoh::Config, BusError> {
    let mut cfg = match config_file {
        Some(p) => {
            zenoh::Config::from_file(p).map_err(|e| BusError::Config(format!("{}: {e}", p.display())))?
        }
        None => zenoh::Config::default(),
    };
    set(&mut cfg, "mode", "\"router\"")?;
    let eps = serde_json::to_string(listen).expect("endpoints serialise");
    set(&mut cfg, "listen/endpoints", &eps)?;
    // `connect/endpoints` stays as the file has it: empty for a lone router (zenoh's
    // default), the hub for a meshed one (skein_deploy::mesh).
    common(&mut cfg)?;
    Ok(cfg)
}

/// Which layout of zenoh's internal threads a process gets (see [`zenoh_threads`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threads {
    /// Agents, the world, sensing, the observer: every zenoh task on one worker thread.
    Client,
    /// Routers: receiving and routing on one worker, sending on a thread of its own.
    Router,
}

/// The environment variable zenoh reads, once, to lay out its runtimes.
pub const ZENOH_RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// Skein's layout of zenoh's internal runtimes, in zenoh's `ZENOH_RUNTIME` syntax (RON).
///
/// Zenoh's default gives a client five runtimes on five threads or more (`app`, `acc`,
/// `net`, `rx` with two workers, `tx`), so every message received wakes an rx thread,
/// which hands the reply to the tx thread: two thread wake-ups and two context switches
/// per control step, in each of N processes sharing a few cores. Handing every runtime
/// over to `app` (one worker) makes receive, callback and send one thread's work. On this
/// project's 2-core machine that cut the CPU of a bare Zenoh client answering a 100-agent
/// lock-step mission from about 80 to 36 us per step, and raised the lock-step real-time
/// factor at N = 100 from 1.0-1.2 to 1.6-1.7 (BENCHMARKS.md, the night run's A/B).
///
/// The price: in a client, subscriber callbacks run on the thread that also sends. A
/// callback must never wait for room in a send queue (a publisher with congestion control
/// *block*), or it waits for itself until zenoh closes the link. Skein's callbacks only
/// copy into a queue, or (the agent) compute and publish with congestion control *drop*;
/// every *block* publisher publishes from a task of its own.
///
/// A router keeps `tx` on its own thread: a message with congestion control *block*
/// (lock-step sensing) waits in the router's receive path for room in a slow agent's
/// queue, and only a sending thread other than that one can make the room.
pub fn zenoh_threads(role: Threads) -> &'static str {
    match role {
        Threads::Client => "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), net: (handover: app), acc: (handover: app))",
        Threads::Router => "(app: (worker_threads: 1), rx: (handover: app), net: (handover: app), acc: (handover: app))",
    }
}

/// Lay out zenoh's runtimes for `role` ([`zenoh_threads`]) unless the user set
/// `ZENOH_RUNTIME` already (their layout wins). A value that is one of Skein's own
/// layouts was inherited from a Skein parent (the launcher sets the router's layout for
/// itself, and its children inherit its environment), so it is replaced by `role`'s.
/// Zenoh reads the variable once, when it first starts a runtime, so this must run before
/// any zenoh call, and (as it changes the environment) while the process has a single
/// thread: first thing in `main`. [`runtime`] and [`router_runtime`] call it.
pub fn use_zenoh_threads(role: Threads) {
    let ours = [Threads::Client, Threads::Router].map(zenoh_threads);
    let inherited = std::env::var(ZENOH_RUNTIME_ENV).ok();
    if inherited.as_deref().is_none_or(|v| ours.contains(&v)) {
        std::env::set_var(ZENOH_RUNTIME_ENV, zenoh_threads(role));
    }
}

/// The runtime of a client process: zenoh's threads laid out for a client
/// ([`use_zenoh_threads`]), then a small multi-thread tokio runtime for our own tasks,
/// with one worker, as zenoh requires: an agent has one control loop, and more workers
/// only cost memory and scheduler noise on small boards. Call it before any other thread
/// exists.
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    use_zenoh_threads(Threads::Client);
    one_worker()
}

/// [`runtime`] for a router process.
pub fn router_runtime() -> std::io::Result<tokio::runtime::Runtime> {
    use_zenoh_threads(Threads::Router);
    one_worker()
}

fn one_worker() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
}

/// Whether velocity commands go out `express`: not unless `SKEIN_AGENT_CMD_EXPRESS=1`.
/// Without express, zenoh batches the commands of many agents at the router. With it each
/// command is a batch of its own, the router's real-time queue (2 batches) overflows when
/// N commands arrive together, and `skein bench` saw 60% of commands dropped at N = 50 in
/// real time (BENCHMARKS.md).
pub fn command_express() -> bool {
    std::env::var("SKEIN_AGENT_CMD_EXPRESS").is_ok_and(|v| v == "1")
}

/// A publisher with the QoS of velocity commands, for the agent and for whatever stands in
/// for it in a benchmark: a late command is worse than a lost one, so drop under
/// congestion and never block, at the highest priority.
pub async fn command_publisher(
    session: &Session,
    key: String,
    express: bool,
) -> Result<zenoh::pubsub::Publisher<'static>, zenoh::Error> {
    session
        .declare_publisher(key)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(zenoh::qos::Priority::RealTime)
        .express(express)
        .await
}

/// Wait for Ctrl-C or SIGTERM (so `docker stop` and the launcher shut us down cleanly).
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = match signal(SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                return;
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {},
            _ = term.recv() => {},
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Zenoh 1.10.2's Unix-socket link warns on every client connection that the client's
/// socket has no path ("Can not create a new UnixSocketStream link bound to ..."): a
/// connecting socket is unbound, which is normal, and zenoh names the link with a UUID
/// instead. Without `RUST_LOG`, that module logs errors only; a failed connection is
/// still reported, by [`BusError::Open`].
const QUIET_UNIXSOCK: &str = "zenoh_link_unixsock_stream=error";

/// Log to stderr, filtered by `RUST_LOG` (else `default`, with [`QUIET_UNIXSOCK`]).
/// Colours only on a terminal, so the launcher's per-process log files stay plain text.
pub fn init_logging(default: &str) {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("{default},{QUIET_UNIXSOCK}")));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}
