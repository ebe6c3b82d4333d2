//! `skein run SCENARIO --out DIR` and `skein demo`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::hardware::Hardware;
use anyhow::Context;
use clap::{Args, ValueEnum};
use skein_config::scenario::ClockMode;
use skein_config::Scenario;
use skein_deploy::{MissionSpec, ObserverOptions, Transport};
use skein_protocol::Summary;
use skein_studies::mission::{execute, resolve_gains};

#[derive(Args)]
pub struct RunArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Run directory: logs, gains and summary.json go here.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's clock.
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// Print progress about once a second.
    #[arg(long)]
    pub progress: bool,
    /// Exit with status 3 if the formation did not converge.
    #[arg(long)]
    pub expect_converged: bool,
    /// Exit with status 3 unless the mission succeeded: converged, with no collision and
    /// no ground contact from take-off to landing.
    #[arg(long)]
    pub expect_success: bool,
    /// Restart agents (and the router) that exit before the mission ends.
    #[arg(long)]
    pub restart_crashed: bool,
    /// Fly the whole closed loop in this one process (world, sensing, every agent's
    /// controller; no router): the same code and seeds, bit-identical results in lock-step,
    /// tens of times faster. For research; the process mode is the product.
    #[arg(long, conflicts_with_all = ["restart_crashed", "live", "tls"])]
    pub in_process: bool,
    #[command(flatten)]
    pub observe: ObserveArgs,
}

/// What `run` and `up` launch with.
#[derive(Args)]
pub struct LaunchArgs {
    /// Gains file; default: the scenario's `gains`, else designed now into DIR/gains.json.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Swarm name (key prefix skein/v1/<swarm>/).
    #[arg(long, default_value = "default")]
    pub swarm: String,
    /// Router port on 127.0.0.1 (default: a free one; TCP only).
    #[arg(long)]
    pub port: Option<u16>,
    /// How the local processes reach the router: TCP on loopback, or a Unix socket in the
    /// run directory (a short path under the runtime directory if that path is too long).
    /// Same logins and ACL either way; `--tls` needs tcp.
    #[arg(long, value_enum, env = skein_deploy::transport::TRANSPORT_ENV, default_value_t = Transport::Tcp)]
    pub transport: Transport,
    /// Mutual TLS on the bus: a fresh CA, a certificate per process, and an ACL that
    /// names each process by login and certificate (in DIR/secrets/). Experimental: Zenoh
    /// 1.10.2's TLS link can abort the router under load (eclipse-zenoh/zenoh#2557).
    #[arg(long)]
    pub tls: bool,
}

/// The observer next to a mission (recording and live view), for `run` and `up`.
#[derive(Args)]
pub struct ObserveArgs {
    /// Serve the live 3D view to Foxglove (WebSocket on 127.0.0.1, see --live-port).
    #[arg(long)]
    pub live: bool,
    /// Port of the live view (a free one is used if it is taken).
    #[arg(long, default_value_t = skein_deploy::observer::LIVE_PORT)]
    pub live_port: u16,
    /// Do not start the observer: no recording.mcap, no plots (for overhead measurements).
    #[arg(long, conflicts_with = "live")]
    pub no_record: bool,
}

impl ObserveArgs {
    pub fn options(&self) -> ObserverOptions {
        ObserverOptions {
            record: !self.no_record,
            live: self.live.then(|| ("127.0.0.1".to_owned(), self.live_port)),
        }
    }
}

#[derive(Args)]
pub struct UpArgs {
    /// Scenario file (TOML); flown in real time.
    pub scenario: PathBuf,
    /// Run directory (default: runs/up-<unix time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// Restart agents (and the router) that exit before the mission ends.
    #[arg(long)]
    pub restart_crashed: bool,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Fly real vehicles: the hardware file (TOML, see examples/pyramid/hardware.toml)
    /// maps radios and mocap bodies to agents and names the mocap source and the envelope.
    /// The mocap bridge, the sensing service and one radio bridge per radio (or group) run
    /// instead of the simulated world; the agents are the same. Exit 2 for a bad file.
    #[arg(long, value_name = "HW.toml")]
    pub hardware: Option<PathBuf>,
    #[command(flatten)]
    pub observe: ObserveArgs,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ClockArg {
    Lockstep,
    Realtime,
}

impl ClockArg {
    pub fn mode(self) -> ClockMode {
        match self {
            ClockArg::Lockstep => ClockMode::Lockstep,
            ClockArg::Realtime => ClockMode::Realtime,
        }
    }
}

pub fn main(a: RunArgs) -> anyhow::Result<ExitCode> {
    let scenario = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein run: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let clock = a.clock.map(ClockArg::mode);
    let expect = Expect::of(&a);
    let gains = resolve_gains(&scenario, a.launch.gains, &a.out, a.progress)?;
    if a.in_process {
        return in_process(scenario, clock, &gains, &a.out, expect);
    }
    let mut spec = MissionSpec::new(scenario, gains, a.out.clone(), a.launch.swarm.clone());
    spec.port = a.launch.port;
    spec.tls = a.launch.tls;
    spec.transport = Some(a.launch.transport);
    spec.clock = clock;
    spec.progress = a.progress;
    spec.restart_crashed = a.restart_crashed;
    spec.observer = a.observe.options();
    let s = execute(spec)?;
    print_summary(&s, &a.out);
    Ok(expect.exit(&s))
}

/// What `--expect-converged` and `--expect-success` ask of the summary.
struct Expect {
    converged: bool,
    success: bool,
}

impl Expect {
    fn of(a: &RunArgs) -> Expect {
        Expect {
            converged: a.expect_converged,
            success: a.expect_success,
        }
    }

    fn exit(&self, s: &Summary) -> ExitCode {
        if (self.converged && !s.converged) || (self.success && !s.success) {
            ExitCode::from(3)
        } else {
            ExitCode::SUCCESS
        }
    }
}

/// `skein run --in-process`: the closed loop in this process; writes `DIR/summary.json`.
fn in_process(
    mut scenario: Scenario,
    clock: Option<ClockMode>,
    gains: &Path,
    out: &Path,
    expect: Expect,
) -> anyhow::Result<ExitCode> {
    if let Some(c) = clock {
        scenario.clock.mode = c;
    }
    let o = match skein_harness::run_file(scenario, gains) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("skein run: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    skein_sim::outputs::write(out, &o.summary, None)?;
    skein_sim::outputs::write_maneuvers(out, o.maneuvers_csv.as_deref())?;
    print_summary(&o.summary, out);
    Ok(expect.exit(&o.summary))
}

/// `skein up SCENARIO`: the mission in real time, reachable by `skein status`, `skein
/// land` and `skein estop` until it ends or Ctrl-C lands it.
pub fn up(a: UpArgs) -> anyhow::Result<ExitCode> {
    let t0 = std::time::Instant::now();
    let scenario = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein up: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    // The hardware file is checked against the scenario before anything starts.
    let hardware = match a.hardware.as_deref().map(|p| Hardware::load(p, &scenario)) {
        None => None,
        Some(Ok(h)) => Some(h),
        Some(Err(e)) => {
            eprintln!("skein up: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let dir = a.out.unwrap_or_else(|| timestamped("up"));
    match &hardware {
        None => println!(
            "skein up: {} agents, real time, run directory {}",
            scenario.formation.n(),
            dir.display()
        ),
        Some(h) => println!(
            "skein up: {} agents on hardware ({}): mocap {}, {} radio bridge process(es) [{}]; run directory {}",
            scenario.formation.n(),
            h.path.display(),
            h.mocap.name(),
            h.bridges.len(),
            h.bridges.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", "),
            dir.display()
        ),
    }
    let gains = resolve_gains(&scenario, a.launch.gains, &dir, !a.quiet)?;
    let mut spec = MissionSpec::new(scenario, gains, dir.clone(), a.launch.swarm);
    spec.t0 = t0;
    spec.port = a.launch.port;
    spec.tls = a.launch.tls;
    spec.transport = Some(a.launch.transport);
    spec.clock = Some(ClockMode::Realtime);
    spec.progress = !a.quiet;
    spec.restart_crashed = a.restart_crashed;
    spec.observer = a.observe.options();
    spec.announce = true;
    if let Some(h) = hardware {
        spec.hardware = Some(h.plan());
        return up_hardware(spec, &dir);
    }
    let s = execute(spec)?;
    print_summary(&s, &dir);
    Ok(ExitCode::SUCCESS)
}

/// `skein up --hardware`: exit 0 once every vehicle is down, 3 if the launcher stopped
/// waiting for one (the bridges still land what flies when they are stopped).
fn up_hardware(spec: MissionSpec, dir: &Path) -> anyhow::Result<ExitCode> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let s = rt.block_on(skein_deploy::run_hardware_mission(spec))?;
    let pct = |e: Option<f64>| e.map_or("-".to_owned(), |e| format!("{:.3}%", e * 100.0));
    println!(
        "{}: end={} converged={} formation_error={} (mocap) min_separation={} agents={} all_down={} wall_time={:.1}s",
        if s.all_down { "DOWN" } else { "NOT ALL DOWN" },
        if s.end_reason.is_empty() { "none" } else { &s.end_reason },
        s.converged,
        pct(s.formation_error),
        s.min_separation_m.map_or("-".to_owned(), |m| format!("{m:.3} m")),
        s.agents,
        s.all_down,
        s.wall_time_s
    );
    for v in &s.vehicles {
        println!("  agent {}: {} {}", v.agent, v.phase, v.reason);
    }
    for e in &s.early_exits {
        println!("  warning: {e}");
    }
    println!(
        "  summary: {}",
        dir.join(skein_deploy::hardware_mission::SUMMARY_FILE).display()
    );
    Ok(if s.all_down {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}

fn timestamped(kind: &str) -> PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!("runs/{kind}-{t}"))
}

pub fn demo(out: Option<PathBuf>) -> anyhow::Result<ExitCode> {
    let dir = out.unwrap_or_else(|| timestamped("demo"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // The demo's files ship inside the binary, so `skein demo` works from any directory.
    std::fs::write(
        dir.join("pyramid.toml"),
        include_str!("../../examples/pyramid/pyramid.toml"),
    )?;
    std::fs::write(
        dir.join("demo.toml"),
        include_str!("../../examples/pyramid/demo.toml"),
    )?;
    let scenario = Scenario::load(&dir.join("demo.toml")).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("skein demo: the paper's experiment, in real time, as separate OS processes");
    println!(
        "  5 agents (skein-agent), 1 world (skein-world), 1 Zenoh router; run directory {}",
        dir.display()
    );
    let gains = resolve_gains(&scenario, None, &dir, true)?;
    let mut spec = MissionSpec::new(scenario, gains, dir.clone(), "demo".into());
    spec.progress = true;
    spec.observer = ObserverOptions::live_local();
    let s = execute(spec)?;
    print_summary(&s, &dir);
    Ok(if s.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}

pub fn print_summary(s: &Summary, out: &Path) {
    println!(
        "{}: converged={} formation_error={:.3}% min_separation={:.3} m collisions={} ground_contacts={} \
         agents={} steps={} sim_time={:.1}s wall_time={:.1}s end={} landing={}",
        match (s.success, s.converged) {
            (true, _) => "SUCCESS",
            (false, true) => "CONVERGED, NOT SAFE",
            (false, false) => "NOT CONVERGED",
        },
        s.converged,
        s.formation_error * 100.0,
        s.min_separation_m,
        s.collisions,
        s.ground_contacts,
        s.agents,
        s.steps,
        s.sim_time_s,
        s.wall_time_s,
        s.end_reason,
        s.landing
    );
    if let Some(t) = s.time_to_converge_s {
        println!(
            "  reached {:.1}% after {t:.1} s of formation flight",
            s.converged_threshold * 100.0
        );
    }
    println!("  summary: {}", out.join("summary.json").display());
    let rec = out.join(skein_observer::RECORDING);
    if rec.is_file() {
        println!(
            "  recording: {} (open it in Foxglove); plots: {}/",
            rec.display(),
            out.join(skein_observer::plots::PLOTS_DIR).display()
        );
    }
}
