//! `skein run SCENARIO --out DIR` and `skein demo`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, ValueEnum};
use skein_config::scenario::ClockMode;
use skein_config::Scenario;
use skein_deploy::{run_mission, MissionSpec, ObserverOptions};
use skein_designer::DesignOptions;
use skein_protocol::Summary;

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
    /// Restart agents (and the router) that exit before the mission ends.
    #[arg(long)]
    pub restart_crashed: bool,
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
    /// Router port on 127.0.0.1 (default: a free one).
    #[arg(long)]
    pub port: Option<u16>,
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
    let gains = resolve_gains(&scenario, a.launch.gains, &a.out, a.progress)?;
    let mut spec = MissionSpec::new(scenario, gains, a.out.clone(), a.launch.swarm.clone());
    spec.port = a.launch.port;
    spec.tls = a.launch.tls;
    spec.clock = clock;
    spec.progress = a.progress;
    spec.restart_crashed = a.restart_crashed;
    spec.observer = a.observe.options();
    let s = execute(spec)?;
    print_summary(&s, &a.out);
    Ok(if a.expect_converged && !s.converged {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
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
    let dir = a.out.unwrap_or_else(|| timestamped("up"));
    println!(
        "skein up: {} agents, real time, run directory {}",
        scenario.formation.n(),
        dir.display()
    );
    let gains = resolve_gains(&scenario, a.launch.gains, &dir, !a.quiet)?;
    let mut spec = MissionSpec::new(scenario, gains, dir.clone(), a.launch.swarm);
    spec.t0 = t0;
    spec.port = a.launch.port;
    spec.tls = a.launch.tls;
    spec.clock = Some(ClockMode::Realtime);
    spec.progress = !a.quiet;
    spec.restart_crashed = a.restart_crashed;
    spec.observer = a.observe.options();
    spec.announce = true;
    let s = execute(spec)?;
    print_summary(&s, &dir);
    Ok(ExitCode::SUCCESS)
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
    Ok(if s.converged {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}

/// The gains to fly: `--gains`, else the scenario's `gains`, else designed now into
/// `DIR/gains.json`.
pub(crate) fn resolve_gains(
    scenario: &Scenario,
    gains: Option<PathBuf>,
    out: &Path,
    progress: bool,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    match gains.or_else(|| scenario.gains_path.clone()) {
        Some(g) => {
            // Fail here, with the file's own message, rather than in N agent logs.
            let file = skein_config::GainsFile::load(&g).map_err(|e| anyhow::anyhow!("{e}"))?;
            if file.agents.len() != scenario.formation.n() {
                anyhow::bail!(
                    "{}: has {} agents but the formation has {}",
                    g.display(),
                    file.agents.len(),
                    scenario.formation.n()
                );
            }
            Ok(g)
        }
        None => {
            let p = out.join("gains.json");
            let report = crate::design::design_to(&scenario.formation, &DesignOptions::default(), &p)
                .with_context(|| format!("designing gains for {}", scenario.formation_path.display()))?;
            if progress {
                println!("  gains designed: {}", report.lines().nth(1).unwrap_or_default());
            }
            Ok(p)
        }
    }
}

pub(crate) fn execute(spec: MissionSpec) -> anyhow::Result<Summary> {
    let out = &spec.run_dir;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let outcome = rt.block_on(run_mission(spec))?;
    for (id, how) in &outcome.early_exits {
        println!("  warning: agent {id} exited early: {how}");
    }
    for (who, k) in &outcome.restarts {
        println!("  warning: the {who} was restarted {k} time(s)");
    }
    Ok(outcome.summary)
}

fn print_summary(s: &Summary, out: &Path) {
    println!(
        "{}: converged={} formation_error={:.3}% min_separation={:.3} m collisions={} ground_contacts={} \
         agents={} steps={} sim_time={:.1}s wall_time={:.1}s end={}",
        if s.converged { "CONVERGED" } else { "NOT CONVERGED" },
        s.converged,
        s.formation_error * 100.0,
        s.min_separation_m,
        s.collisions,
        s.ground_contacts,
        s.agents,
        s.steps,
        s.sim_time_s,
        s.wall_time_s,
        s.end_reason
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

#[derive(Args)]
pub struct SweepArgs {
    /// Scenario file (TOML); its seed is replaced by 1..=SEEDS.
    pub scenario: PathBuf,
    /// Number of seeds (missions).
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// Output directory: one run directory per seed, plus sweep.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Run the paper's law (2) exactly (no vertical-offset term).
    #[arg(long)]
    pub paper_law: bool,
}

/// `skein sweep`: the same scenario from many seeds (random starts, yaws, noise), one
/// mission after the other, with a table and totals.
pub fn sweep(a: SweepArgs) -> anyhow::Result<ExitCode> {
    let mut scenario = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein sweep: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if a.paper_law {
        scenario.agent.vertical_term = false;
    }
    let gains = resolve_gains(&scenario, None, &a.out, false)?;
    println!(
        "{:>5} {:>10} {:>9} {:>9} {:>10} {:>8}",
        "seed", "converged", "error%", "t_conv_s", "min_sep_m", "collis."
    );
    let mut rows = Vec::new();
    for seed in 1..=a.seeds {
        let mut sc = scenario.clone();
        sc.seed = seed;
        let dir = a.out.join(format!("seed-{seed}"));
        let s = execute(MissionSpec::new(sc, gains.clone(), dir, "sweep".into()))?;
        println!(
            "{:>5} {:>10} {:>9.3} {:>9} {:>10.3} {:>8}",
            seed,
            s.converged,
            s.formation_error * 100.0,
            s.time_to_converge_s.map_or("-".into(), |t| format!("{t:.1}")),
            s.min_separation_m,
            s.collisions
        );
        rows.push(s);
    }
    let conv = rows.iter().filter(|s| s.converged).count();
    let collisions: u64 = rows.iter().map(|s| s.collisions).sum();
    let min_sep = rows
        .iter()
        .map(|s| s.min_separation_m)
        .fold(f64::INFINITY, f64::min);
    let ground: u64 = rows.iter().map(|s| s.ground_contacts).sum();
    println!(
        "converged {conv}/{} | collisions {collisions} | ground contacts {ground} | smallest separation {min_sep:.3} m | law: {}",
        rows.len(),
        if a.paper_law { "paper (2)" } else { "paper (2) + vertical-offset term" }
    );
    let json = serde_json::json!({
        "scenario": a.scenario.display().to_string(),
        "paper_law": a.paper_law,
        "missions": rows.len(),
        "converged": conv,
        "collisions": collisions,
        "ground_contacts": ground,
        "min_separation_m": min_sep,
        "runs": rows,
    });
    std::fs::write(
        a.out.join("sweep.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    Ok(ExitCode::SUCCESS)
}
