//! One local mission: router (embedded in this process), world, N agents, and the sensing
//! service when the scenario's sensing source is the (fake) Vicon.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use skein_config::scenario::{ClockMode, SensingSource};
use skein_config::Scenario;
use skein_protocol::{decode, encode, Keys, OperatorAction, OperatorCmd, Summary, WorldState};

use crate::faults::{Action, ProcessFaults};
use crate::observer::ObserverOptions;
use crate::procs::{binary, free_port, Proc};
use crate::progress::MissionProgress;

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
}

pub struct MissionOutcome {
    pub summary: Summary,
    pub endpoint: String,
    /// Agents that exited before the end of the mission, with how.
    pub early_exits: Vec<(u32, String)>,
    /// CPU time (user + system, seconds) used by the processes over the mission, read
    /// from /proc when the world has finished: all agents together, the world, and this
    /// launcher (which hosts the router). Zero where /proc is not available.
    pub cpu: CpuTimes,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct CpuTimes {
    pub agents_s: f64,
    pub world_s: f64,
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

pub async fn run_mission(spec: MissionSpec) -> anyhow::Result<MissionOutcome> {
    let n = spec.scenario.formation.n();
    let keys = Keys::new(&spec.swarm)?;
    std::fs::create_dir_all(&spec.run_dir).with_context(|| format!("creating {}", spec.run_dir.display()))?;
    let world_bin = binary("skein-world")?;
    let agent_bin = binary("skein-agent")?;

    let port = match spec.port {
        Some(p) => p,
        None => free_port().context("finding a free port for the router")?,
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut router = skein_bus::open_router(std::slice::from_ref(&endpoint), None).await?;
    tracing::info!(%endpoint, "router up");

    // Watch the world's ground truth for progress output and fault timing (the launcher is
    // an observer; it never sends anything to agents).
    let latest: Arc<Mutex<Option<WorldState>>> = Arc::default();
    let (mut state_sub, mut operator) = observe(&router, &keys, &latest).await?;

    let observer = crate::observer::start(
        &spec.observer,
        &router,
        &spec.swarm,
        &endpoint,
        &spec.scenario.path,
        &spec.run_dir,
    )
    .await?;

    let common = vec![
        "--connect".to_owned(),
        endpoint.clone(),
        "--swarm".to_owned(),
        spec.swarm.clone(),
    ];
    let mut world_args = vec![
        "--scenario".to_owned(),
        spec.scenario.path.display().to_string(),
        "--out".to_owned(),
        spec.run_dir.display().to_string(),
    ];
    // The world reads the scenario file itself; pass what the launcher changed in memory.
    world_args.push("--seed".into());
    world_args.push(spec.scenario.seed.to_string());
    if let Some(mode) = spec.clock {
        world_args.push("--clock".into());
        world_args.push(match mode {
            ClockMode::Lockstep => "lockstep".into(),
            ClockMode::Realtime => "realtime".into(),
        });
    }
    world_args.extend(common.iter().cloned());
    let mut world = Proc::spawn("world", &world_bin, &world_args, &[], &spec.run_dir)?;
    // `source = "vicon"`: the world only publishes mocap frames; the sensing service turns
    // them into measurements. It gets the same scenario, seed and clock as the world.
    let mut sensing = None;
    if spec.scenario.sensing.source == SensingSource::Vicon {
        let mut args = world_args.clone();
        if let Some(i) = args.iter().position(|a| a == "--out") {
            args.drain(i..i + 2);
        }
        sensing = Some(Proc::spawn(
            "sensing",
            &binary("skein-sensing")?,
            &args,
            &[],
            &spec.run_dir,
        )?);
    }
    let world_pid = world.pid();
    // The world reports its own CPU time at the end (it is reaped before we could read it).

    let mut agents = Vec::with_capacity(n);
    let mut agent_args = Vec::with_capacity(n);
    for i in 0..n {
        let mut args = vec![
            "--id".to_owned(),
            i.to_string(),
            "--gains".to_owned(),
            spec.gains_path.display().to_string(),
            "--max-speed".to_owned(),
            spec.scenario.vehicle.max_speed.to_string(),
            "--stale-after-s".to_owned(),
            spec.scenario.agent.stale_after_s.to_string(),
        ];
        if !spec.scenario.agent.vertical_term {
            args.push("--paper-law".into());
        }
        args.extend(avoidance_args(&spec.scenario));
        args.extend(common.iter().cloned());
        agents.push(Proc::spawn(
            &format!("agent-{i}"),
            &agent_bin,
            &args,
            &[],
            &spec.run_dir,
        )?);
        agent_args.push(args);
    }
    let mut faults = ProcessFaults::new(&spec.scenario);
    let mut fault_tick = tokio::time::interval(Duration::from_millis(10));
    let mut restarts = 0u32;
    tracing::info!(agents = n, "processes started");

    let mut early_exits: Vec<(u32, String)> = Vec::new();
    let mut reported = vec![false; n];
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let mut progress = MissionProgress::new(&spec.scenario, spec.progress);
    let mut interrupts = 0;
    let started = Instant::now();
    let mut world_cpu = 0.0;
    let world_status = loop {
        if let Some(c) = world_pid.and_then(|p| cpu_seconds(&p.to_string())) {
            world_cpu = c;
        }
        tokio::select! {
            st = world.wait() => break st.context("waiting for the world")?,
            _ = tokio::signal::ctrl_c() => {
                interrupts += 1;
                let action = if interrupts == 1 { OperatorAction::Land } else { OperatorAction::EmergencyStop };
                eprintln!("skein: {action:?} requested (Ctrl-C again for emergency stop)");
                let _ = operator.put(encode(&OperatorCmd { seq: interrupts, action })).await;
            }
            _ = fault_tick.tick(), if !faults.is_empty() => {
                let t = latest.lock().unwrap().as_ref().map(|ws| ws.t_ns as f64 * 1e-9);
                let Some(t) = t else { continue };
                for action in faults.due(t) {
                    tracing::warn!(?action, t, "fault");
                    match action {
                        Action::Kill(i) => {
                            let i = i as usize;
                            reported[i] = true;
                            agents[i].kill().await;
                        }
                        Action::Restart(i) => {
                            let i = i as usize;
                            restarts += 1;
                            agents[i] = Proc::spawn(
                                &format!("agent-{i}-restart-{restarts}"),
                                &agent_bin,
                                &agent_args[i],
                                &[],
                                &spec.run_dir,
                            )?;
                            reported[i] = false;
                        }
                        Action::RestartRouter(down_s) => {
                            drop(state_sub);
                            drop(operator);
                            let _ = router.close().await;
                            tokio::time::sleep(Duration::from_secs_f64(down_s)).await;
                            router = open_router_retrying(&endpoint).await?;
                            (state_sub, operator) = observe(&router, &keys, &latest).await?;
                            tracing::warn!(%endpoint, "router up again");
                        }
                        Action::Operator(action) => {
                            let seq = 1000 + faults.log.len() as u64;
                            let _ = operator.put(encode(&OperatorCmd { seq, action })).await;
                        }
                    }
                }
            }
            _ = tick.tick() => {
                for (i, a) in agents.iter_mut().enumerate() {
                    if !reported[i] {
                        if let Some(st) = a.try_status() {
                            reported[i] = true;
                            let how = format!("{st}; see {}", a.log.display());
                            eprintln!("skein: agent {i} exited early ({how})");
                            early_exits.push((i as u32, how));
                        }
                    }
                }
                if let Some(ws) = latest.lock().unwrap().clone() {
                    progress.update(&ws, started.elapsed());
                }
            }
        }
    };

    let cpu = CpuTimes {
        agents_s: agents
            .iter()
            .filter_map(|a| a.pid().and_then(|p| cpu_seconds(&p.to_string())))
            .sum(),
        world_s: world_cpu,
        launcher_s: cpu_seconds("self").unwrap_or(0.0),
    };
    progress.finish();
    for a in &mut agents {
        a.stop(Duration::from_secs(3)).await;
    }
    if let Some(p) = &mut sensing {
        p.stop(Duration::from_secs(3)).await;
    }
    if let Some(o) = observer {
        o.finish(world_status.success()).await;
    }
    let _ = router.close().await;
    if !world_status.success() {
        bail!("the world exited with {world_status}:\n{}", world.log_tail(15));
    }
    let path = spec.run_dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut summary: Summary =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if !faults.log.is_empty() {
        // The world wrote its own faults; add the launcher's, as they happened.
        summary.faults.extend(faults.log.iter().cloned());
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(MissionOutcome {
        summary,
        endpoint,
        early_exits,
        cpu,
    })
}

/// The launcher's own subscriptions on its router session: ground truth, and the operator.
async fn observe(
    router: &zenoh::Session,
    keys: &Keys,
    latest: &Arc<Mutex<Option<WorldState>>>,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, zenoh::pubsub::Publisher<'static>)> {
    let sink = latest.clone();
    let sub = router
        .declare_subscriber(keys.world_state())
        .callback(move |s| {
            if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                *sink.lock().unwrap() = Some(ws);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to world state: {e}"))?;
    let operator = router
        .declare_publisher(keys.operator())
        .await
        .map_err(|e| anyhow!("declare operator publisher: {e}"))?;
    Ok((sub, operator))
}

/// Open the router again on the same endpoint (the port may take a moment to free up).
async fn open_router_retrying(endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let mut last = None;
    for _ in 0..50 {
        match skein_bus::open_router(&[endpoint.to_owned()], None).await {
            Ok(r) => return Ok(r),
            Err(e) => last = Some(e),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Err(anyhow!(
        "cannot reopen the router on {endpoint}: {}",
        last.map(|e| e.to_string()).unwrap_or_default()
    ))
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
