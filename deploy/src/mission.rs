//! One local mission: router (`skein-router`, with a fresh ACL and credentials), world,
//! the sensing service when the scenario's sensing source is the (fake) Vicon, and N agents
//! as separate processes, supervised until the world ends the mission; scripted process
//! faults (`[[faults]]`) are carried out on the way.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use skein_bus::{BusArgs, ENV_PASSWORD, ENV_USER};
use skein_config::scenario::{ClockMode, SensingSource};
use skein_config::{AgentConfig, Scenario};
use skein_protocol::{Keys, Summary};

use crate::acl::{Role, Secrets, USERS_FILE};
use crate::hardware_mission::{supervise_hardware, HardwarePlan, HardwareSummary};
use crate::observer::{Observer, ObserverOptions};
use crate::procs::{binary, free_port, ProcSpec};
use crate::runinfo;
use crate::supervise::{supervise, Supervised};
use crate::swarm::{Member, Swarm, SwarmPlan};
use crate::transport::{unix_socket_path, Listener, Transport, UnixSocket};

pub struct MissionSpec {
    pub scenario: Scenario,
    pub gains_path: PathBuf,
    pub run_dir: PathBuf,
    pub swarm: String,
    /// Router port on 127.0.0.1; a free one is picked when `None` (TCP only).
    pub port: Option<u16>,
    /// How the processes reach the router: TCP on loopback or a Unix socket in the run
    /// directory ([`crate::transport`]). `None`: `SKEIN_TRANSPORT`, else TCP.
    pub transport: Option<Transport>,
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
    /// Real vehicles (`skein up --hardware`): the mocap bridge, the sensing service and
    /// the radio bridges instead of the simulated world ([`crate::hardware_mission`]).
    pub hardware: Option<HardwarePlan>,
}

/// Benchmarks only ([`run_mission_with_stand_in`]): a program that takes every agent's
/// place (`skein bench` measures the floor with `skein-echo reflex`, a bare Zenoh client
/// that answers every measurement with a zero command). Its arguments, with `{id}` replaced
/// by the agent's id, follow the bus options (`--connect`, `--swarm`); it gets the agent's
/// login. Kept out of [`MissionSpec`], which holds only what a mission needs.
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
            transport: None,
            clock: None,
            progress: false,
            observer: ObserverOptions::default(),
            restart_crashed: false,
            announce: false,
            t0: Instant::now(),
            tls: false,
            hardware: None,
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

/// The processes of a local swarm, with credentials written to `run_dir/secrets/`; every
/// agent is `skein-agent` unless a benchmark's `stand_in` takes its place.
pub fn plan(
    spec: &MissionSpec,
    endpoint: &str,
    secrets: &Secrets,
    stand_in: Option<&StandIn>,
) -> anyhow::Result<SwarmPlan> {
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
    // them into measurements. It gets the same scenario, seed and clock as the world. (On
    // hardware the scenario must sense through the mocap: `skein up` checks its hardware file
    // against it, cli/src/hardware.rs.)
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
    let (world, mocap_bridge, radio_bridges) = match &spec.hardware {
        None => (
            Some(ProcSpec {
                name: "world".into(),
                program: binary("skein-world")?,
                args: world_args,
                envs: creds(Role::World),
            }),
            None,
            Vec::new(),
        ),
        Some(hw) => {
            let mocap_bridge = match &hw.mocap {
                Some(m) => {
                    let mut args = m.args.clone();
                    args.extend(common.iter().cloned());
                    Some(ProcSpec {
                        name: "mocap".into(),
                        program: binary(&m.program)?,
                        args,
                        envs: creds(Role::Mocap),
                    })
                }
                None => None,
            };
            // The launcher's derived files, one per bridge process, next to the logs.
            let files = hw.write(&spec.run_dir.join("hardware"))?;
            let program = binary("skein-crazyflie")?;
            let radio_bridges = hw
                .bridges
                .iter()
                .zip(files)
                .map(|(b, file)| {
                    let mut args = vec!["--config".to_owned(), file.display().to_string()];
                    args.extend(common.iter().cloned());
                    ProcSpec {
                        name: format!("bridge-{}", b.name),
                        program: program.clone(),
                        args,
                        envs: creds(Role::Radio),
                    }
                })
                .collect();
            (None, mocap_bridge, radio_bridges)
        }
    };
    let agent_bin = binary("skein-agent")?;
    let agents = (0..spec.scenario.formation.n() as u32)
        .map(|i| -> anyhow::Result<ProcSpec> {
            let (program, mut args) = match stand_in {
                None => {
                    let gains = std::path::absolute(&spec.gains_path)?;
                    let dir = std::path::absolute(spec.run_dir.join("agents"))?;
                    let config = write_agent_config(&spec.scenario, i, &gains, &dir)?;
                    (
                        agent_bin.clone(),
                        vec!["--config".to_owned(), config.display().to_string()],
                    )
                }
                // Bus options first: a stand-in may take a subcommand after them.
                Some(s) => {
                    let mut args = common.clone();
                    args.extend(s.args.iter().map(|a| a.replace("{id}", &i.to_string())));
                    (s.program.clone(), args)
                }
            };
            if stand_in.is_none() {
                args.extend(common.iter().cloned());
            }
            Ok(ProcSpec {
                name: format!("agent-{i}"),
                program,
                args,
                envs: creds(Role::Agent(i)),
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(SwarmPlan {
        run_dir: spec.run_dir.clone(),
        router,
        // TLS runs over TCP: a plain connect says the router listens either way.
        // A Unix socket is probed the same way, on its path.
        router_addr: Listener::of(endpoint),
        world,
        sensing,
        mocap_bridge,
        radio_bridges,
        agents,
    })
}

/// Agent `i`'s settings for this mission, written as `dir/agent-<i>.json` (what
/// `skein-agent --config` reads; `gains` is the path the agent will see). Returns the
/// file's path.
pub fn write_agent_config(scenario: &Scenario, i: u32, gains: &Path, dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let p = dir.join(format!("agent-{i}.json"));
    AgentConfig::from_scenario(scenario, i, gains)
        .write(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

pub async fn run_mission(spec: MissionSpec) -> anyhow::Result<MissionOutcome> {
    launch(spec, None).await
}

/// [`run_mission`] with `stand_in` in place of every `skein-agent` (benchmarks only).
pub async fn run_mission_with_stand_in(
    spec: MissionSpec,
    stand_in: StandIn,
) -> anyhow::Result<MissionOutcome> {
    launch(spec, Some(&stand_in)).await
}

async fn launch(spec: MissionSpec, stand_in: Option<&StandIn>) -> anyhow::Result<MissionOutcome> {
    if spec.hardware.is_some() {
        bail!("a mission on hardware is flown with run_hardware_mission");
    }
    let (flown, endpoint, restarts) = start_and_fly(&spec, stand_in).await?;
    let Flown::Sim(Supervised {
        early_exits,
        startup,
        faults_log,
        cpu,
        cpu_in_flight,
    }) = flown
    else {
        bail!("the simulated mission ended without its supervisor's report");
    };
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
        restarts,
    })
}

/// `skein up --hardware`: the mission on real vehicles (or the fake firmware), from the
/// router to the last vehicle down; its summary is also written to
/// `DIR/hardware-summary.json`.
pub async fn run_hardware_mission(spec: MissionSpec) -> anyhow::Result<HardwareSummary> {
    if spec.hardware.is_none() {
        bail!("run_hardware_mission needs a hardware file");
    }
    match start_and_fly(&spec, None).await?.0 {
        Flown::Hardware(s) => Ok(s),
        Flown::Sim(_) => bail!("the hardware mission ended without its supervisor's report"),
    }
}

/// What the supervisor of either kind of mission reports.
enum Flown {
    Sim(Supervised),
    Hardware(HardwareSummary),
}

/// Everything both kinds of mission share: the run directory, the router and its
/// credentials, the members, and their shutdown. The report, the router's endpoint and the
/// restarts.
async fn start_and_fly(
    spec: &MissionSpec,
    stand_in: Option<&StandIn>,
) -> anyhow::Result<(Flown, String, Vec<(String, u32)>)> {
    let n = spec.scenario.formation.n();
    let keys = Keys::new(&spec.swarm)?;
    std::fs::create_dir_all(&spec.run_dir).with_context(|| format!("creating {}", spec.run_dir.display()))?;
    let transport = match spec.transport {
        Some(t) => t,
        None => Transport::from_env()?,
    };
    let (endpoint, socket) = router_endpoint(spec, transport)?;
    let secrets = if spec.tls {
        Secrets::generate(n).with_tls()?
    } else {
        Secrets::generate(n)
    };
    // Absolute: the configs name the TLS files by path, and children may run elsewhere.
    let sdir = std::path::absolute(spec.run_dir.join("secrets"))?;
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE))?;
    let mut swarm = match Swarm::start_router(plan(spec, &endpoint, &secrets, stand_in)?).await {
        Ok(s) => s,
        Err(e) => {
            // A socket in the run directory may be another launcher's (zenoh's lock file
            // refused ours): leave it. A fallback name is this launcher's own.
            socket.iter().filter(|s| s.fallback).for_each(UnixSocket::remove);
            return Err(e);
        }
    };
    let result = fly(spec, &keys, &endpoint, &secrets, &mut swarm).await;
    swarm.shutdown(Duration::from_secs(3)).await;
    // A router that closed removed its socket; one that was killed (a fault, a crash) did not.
    socket.iter().for_each(UnixSocket::remove);
    if spec.announce {
        runinfo::clear_current(&spec.run_dir);
    }
    let restarts = swarm.restarts.iter().map(|(m, k)| (m.to_string(), *k)).collect();
    Ok((result?, endpoint, restarts))
}

/// The router's endpoint for `transport`, and for a Unix socket the socket (to remove
/// when the mission is over). TLS runs over TCP only.
fn router_endpoint(spec: &MissionSpec, transport: Transport) -> anyhow::Result<(String, Option<UnixSocket>)> {
    match transport {
        Transport::Tcp => {
            let port = match spec.port {
                Some(p) => p,
                None => free_port().context("finding a free port for the router")?,
            };
            let proto = if spec.tls { "tls" } else { "tcp" };
            Ok((format!("{proto}/127.0.0.1:{port}"), None))
        }
        Transport::Unix => {
            if spec.tls {
                bail!("--tls runs over TCP: it cannot be combined with --transport unix");
            }
            if spec.port.is_some() {
                bail!("--port is for --transport tcp; a Unix socket has no port");
            }
            let socket = unix_socket_path(&spec.run_dir)?;
            if socket.fallback {
                tracing::info!(
                    socket = %socket.path.display(),
                    "the run directory's path is too long for a Unix socket: using a short path"
                );
            }
            // A stale socket from an earlier run in the same directory (a killed router)
            // is replaced; zenoh's lock file says whether a router still holds it.
            Ok((socket.endpoint(), Some(socket)))
        }
    }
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
) -> anyhow::Result<Flown> {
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
    let result = match (swarm.start_members(), &spec.hardware) {
        (Err(e), _) => Err(e),
        (Ok(()), None) => supervise(spec, keys, endpoint, &session, swarm)
            .await
            .map(Flown::Sim),
        (Ok(()), Some(hw)) => {
            // The operator's login publishes the land and e-stop; what the launcher must
            // hear on hardware (the bridges' telemetry, the mocap) is the observer's to read.
            let listen = BusArgs {
                credentials: Some(secrets.credentials(Role::Observer)),
                zenoh_config: secrets.tls().then(|| {
                    spec.run_dir
                        .join("secrets")
                        .join(format!("{}.json5", Role::Observer.user()))
                }),
                ..BusArgs::local(endpoint, &spec.swarm)
            };
            match listen.open().await {
                Ok(ears) => {
                    let r = supervise_hardware(spec, hw, keys, endpoint, &session, &ears, swarm).await;
                    let _ = ears.close().await;
                    r.map(Flown::Hardware)
                }
                Err(e) => Err(anyhow::anyhow!("opening the launcher's listening session: {e}")),
            }
        }
    };
    if let Some(o) = observer {
        // On hardware no world publishes a summary: the observer is stopped, and closes
        // its recording then.
        let summary_coming = result.is_ok() && spec.hardware.is_none();
        finish_observer(o, summary_coming, swarm).await;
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

/// Resolves when the router has exited (polls; the router is not ours to await here).
async fn router_died(swarm: &mut Swarm) {
    loop {
        if !swarm.running(Member::Router) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
