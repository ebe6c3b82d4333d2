//! Acting on a running swarm from outside: `skein status` (who is alive, how fast, what
//! was dropped), `skein land` and `skein estop`. These are plain Zenoh clients with the
//! operator's credentials; they find the swarm through its run directory
//! ([`runinfo`](crate::runinfo)) or an explicit endpoint.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use serde::Serialize;
use skein_bus::{zenoh, BusArgs};
use skein_protocol::{
    decode, encode, vehicle_flags, AgentStatus, Keys, OperatorAction, OperatorCmd, Phase, WorldState,
};

use crate::runinfo::{self, RunInfo};

/// Which swarm to talk to.
#[derive(Debug, Clone, clap::Args)]
pub struct TargetArgs {
    /// Run directory of `skein up`, `skein run` or `skein compose` (default: the swarm
    /// `skein up` started last).
    #[arg(long, conflicts_with = "connect")]
    pub run: Option<PathBuf>,
    /// Router endpoint(s) instead of a run directory, e.g. tcp/10.0.0.5:7447.
    #[arg(long, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Swarm name (with --connect).
    #[arg(long, default_value = "default", requires = "connect")]
    pub swarm: String,
    /// Zenoh client config holding the operator's credentials (with --connect; or set
    /// SKEIN_ZENOH_USER / SKEIN_ZENOH_PASSWORD).
    #[arg(long, requires = "connect")]
    pub zenoh_config: Option<PathBuf>,
    /// Seconds to wait for the router and the world.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
}

pub struct Target {
    pub bus: BusArgs,
    /// Agents the swarm was started with, when known.
    pub agents: Option<usize>,
    pub timeout: Duration,
}

impl TargetArgs {
    pub fn resolve(&self) -> anyhow::Result<Target> {
        let timeout = Duration::from_secs_f64(self.timeout_s.max(0.1));
        if !self.connect.is_empty() {
            return Ok(Target {
                bus: bus_args(&self.connect, &self.swarm, self.zenoh_config.clone(), timeout),
                agents: None,
                timeout,
            });
        }
        let dir = match &self.run {
            Some(d) => d.clone(),
            None => runinfo::current()?,
        };
        let info = RunInfo::read(&dir)?;
        if let Some(pid) = info.launcher_pid {
            // SAFETY: signal 0 only checks that the process exists.
            if unsafe { libc::kill(pid as i32, 0) } != 0 {
                bail!(
                    "the swarm in {} is not running (its launcher, pid {pid}, has exited)",
                    dir.display()
                );
            }
        }
        Ok(Target {
            bus: bus_args(
                &info.connect,
                &info.swarm,
                Some(info.operator_config.clone()),
                timeout,
            ),
            agents: Some(info.agents),
            timeout,
        })
    }
}

fn bus_args(connect: &[String], swarm: &str, zenoh_config: Option<PathBuf>, timeout: Duration) -> BusArgs {
    let mut bus = BusArgs::local("", swarm);
    bus.connect = connect.to_vec();
    bus.zenoh_config = zenoh_config;
    bus.connect_timeout_s = timeout.as_secs_f64();
    bus
}

#[derive(Debug, Clone, Serialize)]
pub struct AgentRow {
    pub id: u32,
    /// Its liveliness token is present.
    pub alive: bool,
    /// Measurements answered per second over the observation window.
    pub rate_hz: Option<f64>,
    /// Seconds since its last status message.
    pub status_age_s: Option<f64>,
    /// It sent zero-velocity "stale" commands during the window (its sensing is late).
    pub stale: bool,
    pub status: Option<AgentStatus>,
}

#[derive(Debug, Clone, Serialize)]
pub struct WorldRow {
    pub phase: String,
    pub t_s: f64,
    pub formation_error: f64,
    pub vehicles_without_command: usize,
    /// The vehicles' centroid (world frame, m).
    pub centroid: [f64; 3],
    pub maneuvers_started: u32,
    pub maneuvers_done: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct StatusReport {
    pub swarm: String,
    pub connect: Vec<String>,
    pub world: Option<WorldRow>,
    pub agents: Vec<AgentRow>,
    pub window_s: f64,
}

#[derive(Default)]
struct Seen {
    status: BTreeMap<u32, Vec<(Instant, AgentStatus)>>,
    alive: BTreeMap<u32, bool>,
    world: Option<WorldState>,
}

/// Listen for `window`, then report every agent that is alive, has sent a status, or was
/// expected.
pub async fn status(target: &Target, window: Duration) -> anyhow::Result<StatusReport> {
    let keys = Keys::new(&target.bus.swarm)?;
    let session = target.bus.open().await?;
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let (s1, k1) = (seen.clone(), keys.clone());
    let _status = session
        .declare_subscriber(keys.status_all())
        .callback(move |s| {
            let Some(id) = k1.agent_id_of(s.key_expr().as_str()) else {
                return;
            };
            if let Ok(st) = decode::<AgentStatus>(&s.payload().to_bytes()) {
                if st.agent == id {
                    s1.lock()
                        .unwrap()
                        .status
                        .entry(id)
                        .or_default()
                        .push((Instant::now(), st));
                }
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to agent status: {e}"))?;
    let (s2, k2) = (seen.clone(), keys.clone());
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            if let Some(id) = k2.agent_id_of(s.key_expr().as_str()) {
                let up = s.kind() == zenoh::sample::SampleKind::Put;
                s2.lock().unwrap().alive.insert(id, up);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?;
    let s3 = seen.clone();
    let _world = session
        .declare_subscriber(keys.world_state())
        .callback(move |s| {
            if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                s3.lock().unwrap().world = Some(ws);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to world state: {e}"))?;
    let t0 = Instant::now();
    tokio::time::sleep(window).await;
    let now = Instant::now();
    let seen = std::mem::take(&mut *seen.lock().unwrap());
    let _ = session.close().await;

    let mut ids: std::collections::BTreeSet<u32> = seen.alive.keys().copied().collect();
    ids.extend(seen.status.keys().copied());
    ids.extend((0..target.agents.unwrap_or(0) as u32).collect::<Vec<_>>());
    let agents = ids
        .into_iter()
        .map(|id| {
            let msgs = seen.status.get(&id).map(Vec::as_slice).unwrap_or(&[]);
            let (first, last) = (msgs.first(), msgs.last());
            let rate_hz = match (first, last) {
                (Some((ta, a)), Some((tb, b))) if (*tb - *ta) >= Duration::from_millis(500) => {
                    Some(b.answered.saturating_sub(a.answered) as f64 / (*tb - *ta).as_secs_f64())
                }
                _ => None,
            };
            AgentRow {
                id,
                alive: seen.alive.get(&id).copied().unwrap_or(false),
                rate_hz,
                status_age_s: last.map(|(t, _)| (now - *t).as_secs_f64()),
                stale: matches!((first, last), (Some((_, a)), Some((_, b))) if b.stale_commands > a.stale_commands),
                status: last.map(|(_, s)| *s),
            }
        })
        .collect();
    let world = seen.world.map(|ws| WorldRow {
        phase: ws.phase.name().into(),
        t_s: ws.t_ns as f64 * 1e-9,
        formation_error: ws.formation_error,
        vehicles_without_command: ws
            .vehicles
            .iter()
            .filter(|v| v.flags & vehicle_flags::NO_COMMAND != 0)
            .count(),
        centroid: {
            let n = ws.vehicles.len().max(1) as f64;
            let mut c = [0.0; 3];
            for v in &ws.vehicles {
                for (ck, pk) in c.iter_mut().zip(v.pos) {
                    *ck += pk / n;
                }
            }
            c
        },
        maneuvers_started: ws.maneuvers_started,
        maneuvers_done: ws.maneuvers_done,
    });
    Ok(StatusReport {
        swarm: target.bus.swarm.clone(),
        connect: target.bus.connect.clone(),
        world,
        agents,
        window_s: (now - t0).as_secs_f64(),
    })
}

impl std::fmt::Display for StatusReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "swarm {:?} via {}", self.swarm, self.connect.join(","))?;
        match &self.world {
            Some(w) => writeln!(
                f,
                ": world {} t={:.1}s formation error {:.3}%{}{}",
                w.phase,
                w.t_s,
                w.formation_error * 100.0,
                if w.maneuvers_started > 0 {
                    format!(
                        ", maneuvers {} done of {} started",
                        w.maneuvers_done, w.maneuvers_started
                    )
                } else {
                    String::new()
                },
                if w.vehicles_without_command > 0 {
                    format!(", {} vehicle(s) without a command", w.vehicles_without_command)
                } else {
                    String::new()
                }
            )?,
            None => writeln!(f, ": no world state heard")?,
        }
        let alive = self.agents.iter().filter(|a| a.alive).count();
        writeln!(
            f,
            "{alive} of {} agents alive (observed for {:.1} s)",
            self.agents.len(),
            self.window_s
        )?;
        writeln!(
            f,
            "{:>5} {:>5} {:>8} {:>9} {:>6} {:>9} {:>8} {:>8} {:>8} {:>6} {:>8}",
            "agent",
            "alive",
            "rate_hz",
            "status_s",
            "stale",
            "answered",
            "malform",
            "version",
            "invalid",
            "old",
            "stale_cmd"
        )?;
        for a in &self.agents {
            let s = a.status.unwrap_or_default();
            let opt = |v: Option<f64>, p: usize| v.map_or("-".to_owned(), |x| format!("{x:.p$}"));
            let have = a.status.is_some();
            let num = |v: u64| if have { v.to_string() } else { "-".into() };
            writeln!(
                f,
                "{:>5} {:>5} {:>8} {:>9} {:>6} {:>9} {:>8} {:>8} {:>8} {:>6} {:>8}",
                a.id,
                if a.alive { "yes" } else { "NO" },
                opt(a.rate_hz, 1),
                opt(a.status_age_s, 1),
                if a.stale { "STALE" } else { "ok" },
                num(s.answered),
                num(s.dropped_malformed),
                num(s.dropped_version),
                num(s.dropped_invalid),
                num(s.dropped_old),
                num(s.stale_commands),
            )?;
        }
        Ok(())
    }
}

/// What the world did after an operator command.
#[derive(Debug, Clone)]
pub struct Acknowledged {
    pub phase: Phase,
    pub estopped: bool,
    /// Maneuvers started so far (scripted and live), as the world last said.
    pub maneuvers_started: u32,
}

/// Send `action` to the world and wait until its state shows it (landing, or done), re-sending
/// until then. Fails if no world listens.
pub async fn send(target: &Target, action: OperatorAction) -> anyhow::Result<Acknowledged> {
    let keys = Keys::new(&target.bus.swarm)?;
    let session = target.bus.open().await?;
    let deadline = Instant::now() + target.timeout;
    let latest: Arc<Mutex<Option<WorldState>>> = Arc::default();
    let sink = latest.clone();
    let _world = session
        .declare_subscriber(keys.world_state())
        .callback(move |s| {
            if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                *sink.lock().unwrap() = Some(ws);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to world state: {e}"))?;
    let publisher = session
        .declare_publisher(keys.operator())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::InteractiveHigh)
        .await
        .map_err(|e| anyhow!("declare operator publisher: {e}"))?;
    while !publisher
        .matching_status()
        .await
        .map(|m| m.matching())
        .unwrap_or(false)
    {
        if Instant::now() > deadline {
            bail!(
                "no world listens on {} (is the swarm running? is this the operator's login?)",
                keys.operator()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let seq = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(1);
    let body = encode(&OperatorCmd { seq, action });
    loop {
        publisher
            .put(body.clone())
            .await
            .map_err(|e| anyhow!("publish operator command: {e}"))?;
        let resend_at = Instant::now() + Duration::from_millis(300);
        while Instant::now() < resend_at {
            if let Some(ws) = latest.lock().unwrap().as_ref() {
                let estopped = ws.vehicles.iter().any(|v| v.flags & vehicle_flags::ESTOP != 0);
                let done = match action {
                    OperatorAction::Land => matches!(ws.phase, Phase::Landing | Phase::Done),
                    OperatorAction::EmergencyStop => estopped || ws.phase == Phase::Done,
                    // Taken in: the world's state names this command's seq.
                    OperatorAction::Maneuver(m) => {
                        if ws.operator_refused == seq {
                            bail!(
                                "the world refused the {} (phase {}): see its log for why \
                                 (a maneuver needs formation flight; a reshape needs a formation with gains)",
                                m.name(),
                                ws.phase.name()
                            );
                        }
                        ws.operator_seq >= seq
                    }
                };
                if done {
                    return Ok(Acknowledged {
                        phase: ws.phase,
                        estopped,
                        maneuvers_started: ws.maneuvers_started,
                    });
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        if Instant::now() > deadline {
            bail!(
                "the world did not acknowledge {action:?} within {:.1} s",
                target.timeout.as_secs_f64()
            );
        }
    }
}
