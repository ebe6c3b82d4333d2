//! One local mission: router (`skein-router`, with a fresh ACL and credentials), world,
//! the sensing service when the scenario's sensing source is the (fake) Vicon, and N agents
//! as separate processes, supervised until the world ends the mission; scripted process
//! faults (`[[faults]]`) are carried out on the way.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use skein_bus::{zenoh, BusArgs, ENV_PASSWORD, ENV_USER};
use skein_config::scenario::{ClockMode, SensingSource};
use skein_config::Scenario;
use skein_protocol::{decode, encode, Keys, OperatorAction, OperatorCmd, Summary, WorldState};

use crate::acl::{Role, Secrets, USERS_FILE};
use crate::faults::{Action, ProcessFaults};
use crate::observer::{Observer, ObserverOptions};
use crate::procs::{binary, free_port, ProcSpec};
use crate::progress::MissionProgress;
use crate::runinfo::{self, RunInfo};
use crate::swarm::{Member, Swarm, SwarmPlan};

pub struct MissionSpec {
    pub scenario: Scenario,
    pub gains_path: PathBuf,
    pub run_dir: PathBuf,
    pub swarm: String,
    /// Router port on 127.0.0.1; a free one is picked when `None`.
    pub port: Option<u16>,
    /// Overrides the scenario's clock mode.
    pub clock: Option<ClockMode>,
    /// Print a progress line about once a second.
    pub progress: bool,
    /// Recording (MCAP, plots) and live view; see [`crate::observer`].
    pub observer: ObserverOptions,
    /// Restart agents (and the router) that exit before the mission ends.
    pub restart_crashed: bool,
    /// Record this run as the current swarm (for `skein status/land/estop` without
    /// arguments) and print how to reach it.
    pub announce: bool,
    /// When the user's command started (start-up times are measured from here).
    pub t0: Instant,
    /// Mutual TLS on the bus (a CA and one certificate per process, on top of the logins).
    pub tls: bool,
    /// Benchmarks only: run this program in place of `skein-agent` (`skein bench` measures
    /// the floor with `skein-echo reflex`, a bare Zenoh client that answers every
    /// measurement with a zero command).
    pub agent_stand_in: Option<StandIn>,
}

/// A program that takes an agent's place: its arguments, with `{id}` replaced by the agent's
/// id, after the bus options (`--connect`, `--swarm`); it gets the agent's login.
#[derive(Debug, Clone)]
pub struct StandIn {
    pub program: PathBuf,
    pub args: Vec<String>,
}

impl MissionSpec {
    pub fn new(scenario: Scenario, gains_path: PathBuf, run_dir: PathBuf, swarm: String) -> MissionSpec {
        MissionSpec {
            scenario,
            gains_path,
            run_dir,
            swarm,
            port: None,
            clock: None,
            progress: false,
            observer: ObserverOptions::default(),
            restart_crashed: false,
            announce: false,
            t0: Instant::now(),
            agent_stand_in: None,
            tls: false,
        }
    }
}

/// Seconds from [`MissionSpec::t0`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Startup {
    /// Every agent's liveliness token seen by the launcher.
    pub agents_alive_s: Option<f64>,
    /// The world's first state message (it publishes none while waiting for agents).
    pub mission_start_s: Option<f64>,
}

pub struct MissionOutcome {
    pub summary: Summary,
    pub endpoint: String,
    /// Agents that exited before the end of the mission, with how.
    pub early_exits: Vec<(u32, String)>,
    pub startup: Startup,
    /// Restarts of crashed members (with `restart_crashed`) and scripted restarts.
    pub restarts: Vec<(String, u32)>,
    /// CPU time (user + system, seconds) used by the processes over the mission, read
    /// from /proc when the world has finished. Zero where /proc is not available.
    pub cpu: CpuTimes,
    /// The same counters read once the world was flying (its first state message), with
    /// the step it was at: `cpu` minus this is what the control steps cost, without
    /// start-up (loading gains, opening sessions), which a short mission would otherwise
    /// spread over few steps.
    pub cpu_in_flight: Option<(u64, CpuTimes)>,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct CpuTimes {
    /// All agents together.
    pub agents_s: f64,
    pub world_s: f64,
    /// The router process (`skein-router`).
    pub router_s: f64,
    /// This launcher (a client of the router that watches the mission).
    pub launcher_s: f64,
}

/// utime + stime of a process, seconds (Linux /proc; None elsewhere or once reaped).
pub fn cpu_seconds(pid: &str) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &text[text.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(ticks / hz)
}

/// After this many restarts a member is left down.
const MAX_RESTARTS: u32 = 10;

/// What gives a local process its login: user and password, and with TLS its config file
/// in `sdir` (certificate, key and CA).
fn login_env(secrets: &Secrets, sdir: &Path, role: Role) -> Vec<(String, String)> {
    let c = secrets.credentials(role);
    let mut env = vec![
        (ENV_USER.to_owned(), c.user),
        (ENV_PASSWORD.to_owned(), c.password),
    ];
    if secrets.tls() {
        let cfg = sdir.join(format!("{}.json5", role.user()));
        env.push(("SKEIN_ZENOH_CONFIG".to_owned(), cfg.display().to_string()));
    }
    env
}

/// The processes of a local swarm, with credentials written to `run_dir/secrets/`.
pub fn plan(spec: &MissionSpec, endpoint: &str, secrets: &Secrets) -> anyhow::Result<SwarmPlan> {
    let sdir = std::path::absolute(spec.run_dir.join("secrets"))?;
    let creds = |role: Role| login_env(secrets, &sdir, role);
    let router = ProcSpec {
        name: "router".into(),
        program: binary("skein-router")?,
        args: vec![
            "--listen".into(),
            endpoint.into(),
            "--config".into(),
            sdir.join(crate::acl::ROUTER_FILE).display().to_string(),
            "--users".into(),
            sdir.join(USERS_FILE).display().to_string(),
        ],
        envs: vec![],
    };
    let common = vec![
        "--connect".to_owned(),
        endpoint.to_owned(),
        "--swarm".to_owned(),
        spec.swarm.clone(),
    ];
    // The world reads the scenario file itself; pass what the launcher changed in memory.
    let mut world_args = vec![
        "--scenario".to_owned(),
        spec.scenario.path.display().to_string(),
        "--out".to_owned(),
        spec.run_dir.display().to_string(),
        "--seed".to_owned(),
        spec.scenario.seed.to_string(),
    ];
    if let Some(mode) = spec.clock {
        world_args.push("--clock".into());
        world_args.push(match mode {
            ClockMode::Lockstep => "lockstep".into(),
            ClockMode::Realtime => "realtime".into(),
        });
    }
    world_args.extend(common.iter().cloned());
    // `source = "vicon"`: the world only publishes mocap frames; the sensing service turns
    // them into measurements. It gets the same scenario, seed and clock as the world.
    let sensing = if spec.scenario.sensing.source == SensingSource::Vicon {
        let mut args = world_args.clone();
        if let Some(i) = args.iter().position(|a| a == "--out") {
            args.drain(i..i + 2);
        }
        Some(ProcSpec {
            name: "sensing".into(),
            program: binary("skein-sensing")?,
            args,
            envs: creds(Role::Sensing),
        })
    } else {
        None
    };
    let world = ProcSpec {
        name: "world".into(),
        program: binary("skein-world")?,
        args: world_args,
        envs: creds(Role::World),
    };
    let agent_bin = binary("skein-agent")?;
    let agents = (0..spec.scenario.formation.n() as u32)
        .map(|i| {
            let (program, mut args) = match &spec.agent_stand_in {
                None => (
                    agent_bin.clone(),
                    agent_args(&spec.scenario, i, &spec.gains_path.display().to_string()),
                ),
                // Bus options first: a stand-in may take a subcommand after them.
                Some(s) => {
                    let mut args = common.clone();
                    args.extend(s.args.iter().map(|a| a.replace("{id}", &i.to_string())));
                    (s.program.clone(), args)
                }
            };
            if spec.agent_stand_in.is_none() {
                args.extend(common.iter().cloned());
            }
            ProcSpec {
                name: format!("agent-{i}"),
                program,
                args,
                envs: creds(Role::Agent(i)),
            }
        })
        .collect();
    Ok(SwarmPlan {
        run_dir: spec.run_dir.clone(),
        router,
        // TLS runs over TCP: a plain connect says the router listens either way.
        router_addr: endpoint
            .strip_prefix("tcp/")
            .or_else(|| endpoint.strip_prefix("tls/"))
            .and_then(|a| a.parse().ok()),
        world,
        sensing,
        agents,
    })
}

/// Agent `i`'s own arguments (no bus options), for local processes and containers alike.
pub fn agent_args(scenario: &Scenario, i: u32, gains: &str) -> Vec<String> {
    let mut args = vec![
        "--id".to_owned(),
        i.to_string(),
        "--gains".to_owned(),
        gains.to_owned(),
        "--max-speed".to_owned(),
        scenario.vehicle.max_speed.to_string(),
        "--stale-after-s".to_owned(),
        scenario.agent.stale_after_s.to_string(),
    ];
    if !scenario.agent.vertical_term {
        args.push("--paper-law".into());
    }
    args.extend(avoidance_args(scenario));
    args
}

/// The scenario's `[avoidance]` section as `skein-agent` flags (each agent applies it to
/// its own measurements; nothing about avoidance is shared at run time).
pub fn avoidance_args(scenario: &Scenario) -> Vec<String> {
    let a = &scenario.avoidance;
    let mut args = vec![
        "--avoid-mode".to_owned(),
        a.mode.name().to_owned(),
        "--avoid-radius".to_owned(),
        a.radius.to_string(),
        "--avoid-height".to_owned(),
        a.height.to_string(),
        "--avoid-activation".to_owned(),
        a.activation.to_string(),
        "--avoid-headings".to_owned(),
        a.headings.to_string(),
        "--gridlock-after-s".to_owned(),
        a.gridlock_after_s.to_string(),
    ];
    if !a.enabled {
        args.push("--no-avoidance".to_owned());
    }
    args
}

/// What the launcher hears on the bus (it is a client with the operator's rights).
#[derive(Default)]
struct Heard {
    state: Option<WorldState>,
    alive: std::collections::BTreeSet<u32>,
}

pub async fn run_mission(spec: MissionSpec) -> anyhow::Result<MissionOutcome> {
    let n = spec.scenario.formation.n();
    let keys = Keys::new(&spec.swarm)?;
    std::fs::create_dir_all(&spec.run_dir).with_context(|| format!("creating {}", spec.run_dir.display()))?;
    let port = match spec.port {
        Some(p) => p,
        None => free_port().context("finding a free port for the router")?,
    };
    let (endpoint, secrets) = if spec.tls {
        (format!("tls/127.0.0.1:{port}"), Secrets::generate(n).with_tls()?)
    } else {
        (format!("tcp/127.0.0.1:{port}"), Secrets::generate(n))
    };
    // Absolute: the configs name the TLS files by path, and children may run elsewhere.
    let sdir = std::path::absolute(spec.run_dir.join("secrets"))?;
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE))?;
    let mut swarm = Swarm::start_router(plan(&spec, &endpoint, &secrets)?).await?;
    let result = fly(&spec, &keys, &endpoint, &secrets, &mut swarm).await;
    swarm.shutdown(Duration::from_secs(3)).await;
    if spec.announce {
        runinfo::clear_current(&spec.run_dir);
    }
    let Supervised {
        early_exits,
        startup,
        faults_log,
        cpu,
        cpu_in_flight,
    } = result?;
    let path = spec.run_dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut summary: Summary =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if !faults_log.is_empty() {
        // The world wrote its own faults; add the launcher's, as they happened.
        summary.faults.extend(faults_log);
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(MissionOutcome {
        cpu,
        cpu_in_flight,
        summary,
        endpoint,
        early_exits,
        startup,
        restarts: swarm.restarts.iter().map(|(m, k)| (m.to_string(), *k)).collect(),
    })
}

/// What [`supervise`] found.
struct Supervised {
    early_exits: Vec<(u32, String)>,
    startup: Startup,
    /// The scripted process faults carried out, as they happened.
    faults_log: Vec<String>,
    cpu: CpuTimes,
    cpu_in_flight: Option<(u64, CpuTimes)>,
}

/// The bus side of a mission, once the router listens: the launcher's own session (with
/// the operator's rights), the observer (before anything else, so the recording has step
/// 0), then the world and the agents, supervised until the world exits.
async fn fly(
    spec: &MissionSpec,
    keys: &Keys,
    endpoint: &str,
    secrets: &Secrets,
    swarm: &mut Swarm,
) -> anyhow::Result<Supervised> {
    let bus = BusArgs {
        credentials: Some(secrets.credentials(Role::Operator)),
        // With TLS the operator's config file holds its certificate and the CA.
        zenoh_config: secrets.tls().then(|| {
            spec.run_dir
                .join("secrets")
                .join(format!("{}.json5", Role::Operator.user()))
        }),
        ..BusArgs::local(endpoint, &spec.swarm)
    };
    // The router may die at start-up (port taken): do not wait 30 s to find out.
    let opened = tokio::select! {
        s = bus.open() => Some(s),
        _ = router_died(swarm) => None,
    };
    let Some(session) = opened else {
        bail!(
            "the router exited at start-up:\n{}",
            swarm.log_tail(Member::Router, 10)
        );
    };
    let session = session?;
    let observer_env = login_env(
        secrets,
        &std::path::absolute(spec.run_dir.join("secrets"))?,
        Role::Observer,
    );
    let observer = crate::observer::start(
        &spec.observer,
        &session,
        &spec.swarm,
        endpoint,
        &spec.scenario.path,
        &spec.run_dir,
        &observer_env,
    )
    .await?;
    let result = match swarm.start_members() {
        Ok(()) => supervise(spec, keys, endpoint, &session, swarm).await,
        Err(e) => Err(e),
    };
    if let Some(o) = observer {
        finish_observer(o, result.is_ok(), swarm).await;
    }
    let _ = session.close().await;
    result
}

/// The observer stops by itself once it has the world's summary; the agents go first, so
/// their last status is in the recording.
async fn finish_observer(o: Observer, world_ok: bool, swarm: &mut Swarm) {
    for i in 0..swarm.agents() as u32 {
        swarm.stop(Member::Agent(i), Duration::from_secs(3)).await;
    }
    o.finish(world_ok).await;
}

/// From start-up to the world's exit: watch, report crashes, restart if asked, carry out
/// scripted faults, relay Ctrl-C as land / emergency stop.
async fn supervise(
    spec: &MissionSpec,
    keys: &Keys,
    endpoint: &str,
    session: &zenoh::Session,
    swarm: &mut Swarm,
) -> anyhow::Result<Supervised> {
    let n = swarm.agents();
    let heard: Arc<Mutex<Heard>> = Arc::default();
    let sink = heard.clone();
    let _state_sub = session
        .declare_subscriber(keys.world_state())
        .callback(move |s| {
            if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                sink.lock().unwrap().state = Some(ws);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to world state: {e}"))?;
    let sink = heard.clone();
    let akeys = keys.clone();
    let _alive_sub = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            if let Some(id) = akeys.agent_id_of(s.key_expr().as_str()) {
                let mut h = sink.lock().unwrap();
                if s.kind() == zenoh::sample::SampleKind::Put {
                    h.alive.insert(id);
                } else {
                    h.alive.remove(&id);
                }
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?;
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
        agents: n,
        kind: "local".into(),
        launcher_pid: Some(std::process::id()),
    }
    .write(&spec.run_dir)?;
    if spec.announce {
        runinfo::set_current(&spec.run_dir)?;
    }

    let mut early_exits: Vec<(u32, String)> = Vec::new();
    let mut startup = Startup::default();
    let mut pending: Vec<(Member, Instant)> = Vec::new();
    // Scripted faults are timed on mission time, which runs fast in lock-step: poll often.
    let period = if spec.scenario.faults.is_empty() { 100 } else { 10 };
    let mut tick = tokio::time::interval(Duration::from_millis(period));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut progress = MissionProgress::new(&spec.scenario, spec.progress);
    let mut interrupts = 0u64;
    let mut faults = ProcessFaults::new(&spec.scenario);
    let mut scripted_restarts = 0u32;
    let mut world_cpu = 0.0;
    let mut cpu_others = CpuTimes::default();
    let mut cpu_in_flight = None;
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
            interrupts += 1;
            let flying = heard.lock().unwrap().state.is_some();
            if !flying || interrupts >= 3 {
                eprintln!("skein: stopping every process");
                bail!("interrupted before the mission ended");
            }
            let action = if interrupts == 1 {
                OperatorAction::Land
            } else {
                OperatorAction::EmergencyStop
            };
            eprintln!("skein: {action:?} requested (Ctrl-C again for emergency stop, a third time to kill)");
            let _ = operator
                .put(encode(&OperatorCmd {
                    seq: interrupts,
                    action,
                }))
                .await;
            continue;
        }
        // The world is reaped before its CPU time could be read after the end: poll it.
        if let Some(c) = swarm.pid(Member::World).and_then(|p| cpu_seconds(&p.to_string())) {
            world_cpu = c;
        }
        if let Some(st) = swarm.world_status() {
            if !st.success() {
                bail!(
                    "the world exited with {st}:\n{}",
                    swarm.log_tail(Member::World, 15)
                );
            }
            progress.finish();
            let cpu = CpuTimes {
                world_s: world_cpu,
                launcher_s: cpu_seconds("self").unwrap_or(0.0),
                ..cpu_others
            };
            return Ok(Supervised {
                early_exits,
                startup,
                faults_log: faults.log,
                cpu,
                cpu_in_flight,
            });
        }
        let cpu_of = |swarm: &Swarm, m: Member| swarm.pid(m).and_then(|p| cpu_seconds(&p.to_string()));
        cpu_others.agents_s = (0..n as u32)
            .filter_map(|i| cpu_of(swarm, Member::Agent(i)))
            .sum::<f64>()
            .max(cpu_others.agents_s);
        if let Some(c) = cpu_of(swarm, Member::Router) {
            cpu_others.router_s = c;
        }
        if cpu_in_flight.is_none() {
            if let Some(step) = heard.lock().unwrap().state.as_ref().map(|ws| ws.step) {
                cpu_in_flight = Some((
                    step,
                    CpuTimes {
                        world_s: world_cpu,
                        launcher_s: cpu_seconds("self").unwrap_or(0.0),
                        ..cpu_others
                    },
                ));
            }
        }
        if !faults.is_empty() {
            let t = heard
                .lock()
                .unwrap()
                .state
                .as_ref()
                .map(|ws| ws.t_ns as f64 * 1e-9);
            if let Some(t) = t {
                for action in faults.due(t) {
                    tracing::warn!(?action, t, "fault");
                    match action {
                        Action::Kill(i) => swarm.kill(Member::Agent(i)),
                        Action::Restart(i) => {
                            scripted_restarts += 1;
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
                            let seq = 1000 + faults.log.len() as u64;
                            let _ = operator.put(encode(&OperatorCmd { seq, action })).await;
                        }
                    }
                }
            }
        }
        for exit in swarm.exited() {
            let how = format!("{}; see {}", exit.status, exit.log.display());
            match exit.who {
                Member::World => {}
                _ if exit.intended => {}
                Member::Sensing => {
                    eprintln!("skein: the sensing service exited ({how})");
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
            let restarts = swarm.restarts.get(&exit.who).copied().unwrap_or(0);
            if spec.restart_crashed && !exit.intended && exit.who != Member::World {
                if restarts < MAX_RESTARTS {
                    // Back off: a member that crashes at once should not spin.
                    let delay = Duration::from_millis(250 << restarts.min(4));
                    pending.push((exit.who, Instant::now() + delay));
                } else {
                    eprintln!("skein: {} crashed {restarts} times; leaving it down", exit.who);
                }
            }
        }
        let now = Instant::now();
        for (who, _) in pending.iter().filter(|(_, at)| *at <= now) {
            swarm.restart(*who).await?;
            eprintln!(
                "skein: restarted the {who} (restart {})",
                swarm.restarts.get(who).copied().unwrap_or(0)
            );
        }
        pending.retain(|(_, at)| *at > now);

        let h = heard.lock().unwrap();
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

/// Resolves when the router has exited (polls; the router is not ours to await here).
async fn router_died(swarm: &mut Swarm) {
    loop {
        if !swarm.running(Member::Router) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn announce(run_dir: &Path, endpoint: &str) {
    println!("  router {endpoint}; run directory {}", run_dir.display());
    println!("  from another terminal: `skein status`, `skein land`, `skein estop`; Ctrl-C here lands");
}
