//! Studies built on `skein run`: `skein robustness` (the paper's robustness claims, one
//! lock-step mission per setting) and `skein bench-sim` (lock-step speed per vehicle model
//! and swarm size). Each writes one scenario file per row into its output directory, so
//! every row can be re-run alone with `skein run DIR/<row>/scenario.toml --out ...`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use skein_config::Scenario;
use skein_deploy::MissionSpec;
use skein_protocol::Summary;

use crate::run::{execute, resolve_gains};
use skein_deploy::ObserverOptions;

/// One mission's set-up, as scenario-file text.
#[derive(Clone)]
struct Setup {
    agents: usize,
    model: &'static str,
    max_speed: f64,
    /// Extra lines for `[sensing]` (source, frame, noise, ...).
    sensing: String,
    /// Lines for `[mocap]` (vicon source only).
    mocap: String,
    /// Lines for `[disturbance]`.
    disturbance: String,
    duration_s: f64,
    hold_converged_s: Option<f64>,
}

impl Setup {
    fn new(agents: usize, model: &'static str) -> Setup {
        Setup {
            agents,
            model,
            max_speed: 0.5,
            sensing: String::new(),
            mocap: String::new(),
            disturbance: String::new(),
            duration_s: 60.0,
            hold_converged_s: None,
        }
    }

    fn sensing(mut self, s: &str) -> Setup {
        self.sensing.push_str(s);
        self.sensing.push('\n');
        self
    }

    fn disturbance(mut self, s: &str) -> Setup {
        self.disturbance.push_str(s);
        self.disturbance.push('\n');
        self
    }

    /// Through the fake Vicon with realistic mocap: 100 Hz, 0.5 mm and 0.1 degree noise,
    /// 4 ms latency plus up to 1 ms jitter.
    fn vicon(mut self, frame: &str) -> Setup {
        self.sensing
            .push_str(&format!("source = \"vicon\"\nframe = \"{frame}\"\n"));
        self.mocap = "rate_hz = 100.0\nnoise_std = 0.0005\nrotation_noise_deg = 0.1\nlatency_s = 0.004\njitter_s = 0.001\n".into();
        self
    }

    /// Write `dir/scenario.toml` and its formation; returns the scenario path.
    fn write(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("formation.toml"), formation(self.agents))?;
        // The paper's start: a line on the ground, 0.5 m apart; take off to 0.7 m.
        let starts: Vec<String> = (0..self.agents)
            .map(|i| {
                format!(
                    "[{:.2}, 1.5, 0.0]",
                    (self.agents as f64 - 1.0) / 4.0 - i as f64 * 0.5
                )
            })
            .collect();
        let mut t = String::new();
        writeln!(
            t,
            "formation = \"formation.toml\"\nduration_s = {}\nseed = 7\n",
            self.duration_s
        )?;
        writeln!(t, "[start]\npositions = [{}]\n", starts.join(", "))?;
        writeln!(
            t,
            "[vehicle]\nmodel = \"{}\"\nmax_speed = {}\nradius = 0.1\n",
            self.model, self.max_speed
        )?;
        writeln!(t, "[sensing]\nyaw = \"random\"\n{}", self.sensing)?;
        if !self.mocap.is_empty() {
            writeln!(t, "[mocap]\n{}", self.mocap)?;
        }
        if !self.disturbance.is_empty() {
            writeln!(t, "[disturbance]\n{}", self.disturbance)?;
        }
        writeln!(t, "[clock]\nmode = \"lockstep\"\nrate_hz = 50.0\n")?;
        writeln!(t, "[mission]\ntakeoff_height = 0.7")?;
        if let Some(h) = self.hold_converged_s {
            writeln!(t, "hold_converged_s = {h}")?;
        }
        let p = dir.join("scenario.toml");
        std::fs::write(&p, t)?;
        Ok(p)
    }
}

/// The paper's square pyramid for 5 agents; for other sizes, stacked rings of 5 (a
/// pentagon per layer, each layer turned by 36 degrees), complete sensing graph.
fn formation(n: usize) -> String {
    if n == 5 {
        return include_str!("../../examples/pyramid/pyramid.toml").to_owned();
    }
    let pts: Vec<String> = (0..n)
        .map(|i| {
            let layer = (i / 5) as f64;
            let a = (i % 5) as f64 * 72f64.to_radians() + layer * 36f64.to_radians();
            format!("[{:.4}, {:.4}, {:.4}]", a.cos(), a.sin(), layer * 0.8)
        })
        .collect();
    format!(
        "name = \"rings-{n}\"\npoints = [{}]\ngraph = \"complete\"\n",
        pts.join(", ")
    )
}

/// Run one set-up in `dir` (gains designed once per formation size, in `gains_dir`).
fn mission(setup: &Setup, dir: &Path, gains_dir: &Path) -> anyhow::Result<Summary> {
    let path = setup.write(dir)?;
    let scenario = Scenario::load(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let gains = gains_dir.join(format!("gains-{}.json", setup.agents));
    if !gains.is_file() {
        let designed = resolve_gains(&scenario, None, dir, false)?;
        std::fs::copy(&designed, &gains)?;
    }
    // Many short missions, and a benchmark among them: no recorder next to them.
    let mut spec = MissionSpec::new(scenario, gains, dir.join("run"), "study".into());
    spec.observer = ObserverOptions::off();
    execute(spec)
}

#[derive(Args)]
pub struct RobustnessArgs {
    /// Output directory: one directory per row, plus robustness.md and robustness.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Run only the rows whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
}

/// The rows: (group, name, setting, what the paper claims, set-up).
fn robustness_rows() -> Vec<(&'static str, String, String, &'static str, Setup)> {
    let base = || {
        let mut s = Setup::new(5, "kinematic");
        s.duration_s = 200.0;
        s.hold_converged_s = Some(5.0);
        s
    };
    let mut rows = vec![(
        "baseline",
        "baseline".to_owned(),
        "kinematic, exact measurements".to_owned(),
        "converges",
        base(),
    )];
    for cm in [1.0, 5.0] {
        rows.push((
            "noise",
            format!("noise-{cm}cm"),
            format!("Gaussian noise {cm} cm per axis on every measurement"),
            "converges (to a neighbourhood)",
            base().sensing(&format!("noise_std = {}", cm / 100.0)),
        ));
    }
    let mut fo = base();
    fo.model = "first-order";
    rows.push((
        "unmodelled dynamics",
        "first-order".into(),
        "first-order velocity response, tau 0.25 s, |a| <= 2 m/s^2".into(),
        "converges",
        fo,
    ));
    let mut q = base();
    q.model = "quadrotor";
    rows.push((
        "unmodelled dynamics",
        "quadrotor".into(),
        "Crazyflie rigid body, cascaded velocity/attitude/rate control, motor lag".into(),
        "converges",
        q.clone(),
    ));
    rows.push((
        "unmodelled dynamics",
        "quadrotor-wind".into(),
        "quadrotor + wind 0.5 m/s with 0.3 m/s gusts + downwash".into(),
        "converges",
        q.clone().disturbance(
            "wind = { mean = [0.5, 0.0, 0.0], gust_std = 0.3, gust_tau_s = 1.0 }\ndownwash = {}",
        ),
    ));
    let mut sat = base();
    sat.max_speed = 0.1;
    rows.push((
        "input saturation",
        "saturation-norm".into(),
        "|u| saturated at 0.1 m/s (agent and vehicle)".into(),
        "converges",
        sat,
    ));
    rows.push((
        "input saturation",
        "saturation-axis".into(),
        "each axis of u clamped to +-0.05 m/s (changes u's direction)".into(),
        "converges",
        base().disturbance("command_axis_limit = 0.05"),
    ));
    for (min, max, period) in [(0.2, 1.5, 5.0), (0.05, 2.0, 1.0)] {
        rows.push((
            "positive scaling of u",
            format!("scale-{min}-{max}"),
            format!("u x s(t), s in [{min}, {max}], sinusoidal, period {period} s"),
            "converges",
            base().disturbance(&format!(
                "command_scale = {{ min = {min}, max = {max}, period_s = {period} }}"
            )),
        ));
    }
    for deg in [30, 60, 85, 95, 120] {
        rows.push((
            "rotation of u about z",
            format!("rotation-{deg}"),
            format!("u rotated {deg} degrees about z"),
            if deg < 90 {
                "converges"
            } else {
                "fails (> 90 degrees)"
            },
            base().disturbance(&format!("command_rotation_deg = {deg}.0")),
        ));
    }
    for deg in [10, 30] {
        rows.push((
            "tilted frames",
            format!("tilt-{deg}"),
            format!(
                "every agent's frame tilted {deg} degrees (random horizontal axis), measurements and u alike"
            ),
            "not claimed (see below)",
            base().disturbance(&format!("frame_tilt_deg = {deg}.0")),
        ));
    }
    for deg in [10, 30, 60, 85] {
        rows.push((
            "tilted gravity estimate",
            format!("command-tilt-{deg}"),
            format!("u rotated {deg} degrees about a random horizontal axis (measurements level)"),
            "converges",
            base().disturbance(&format!("command_tilt_deg = {deg}.0")),
        ));
    }
    rows.push((
        "tilted frames",
        "vicon-body".into(),
        "quadrotor, body-frame measurements through the fake Vicon (0.5 mm noise)".into(),
        "converges",
        q.vicon("body"),
    ));
    rows
}

pub fn robustness(a: RobustnessArgs) -> anyhow::Result<ExitCode> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut table = String::new();
    writeln!(
        table,
        "| group | setting | paper | converged | final error | time to converge | min separation | collisions | max tilt |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|---|---|---|")?;
    print!("{table}");
    let mut json = Vec::new();
    for (group, name, setting, claim, setup) in robustness_rows() {
        if a.only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        let s = mission(&setup, &a.out.join(&name), &a.out)?;
        let line = format!(
            "| {group} | {} | {claim} | {} | {:.3}% | {} | {:.3} m | {} | {:.1} deg |",
            setting.replace('|', "\\|"),
            if s.converged { "yes" } else { "**no**" },
            s.formation_error * 100.0,
            s.time_to_converge_s.map_or("-".into(), |t| format!("{t:.1} s")),
            s.min_separation_m,
            s.collisions,
            s.max_tilt_deg
        );
        println!("{line}");
        writeln!(table, "{line}")?;
        json.push(serde_json::json!({
            "name": name, "group": group, "setting": setting, "paper": claim,
            "converged": s.converged, "formation_error": s.formation_error,
            "time_to_converge_s": s.time_to_converge_s, "min_separation_m": s.min_separation_m,
            "collisions": s.collisions, "max_tilt_deg": s.max_tilt_deg, "sim_time_s": s.sim_time_s,
            "run": a.out.join(&name).join("run").display().to_string(),
        }));
    }
    std::fs::write(a.out.join("robustness.md"), &table)?;
    std::fs::write(
        a.out.join("robustness.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    println!("written: {}", a.out.join("robustness.md").display());
    Ok(ExitCode::SUCCESS)
}

#[derive(Args)]
pub struct BenchArgs {
    /// Output directory: one run per row, plus bench.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "5,20")]
    pub agents: Vec<usize>,
    /// Formation-phase length of each run (simulated seconds).
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
}

/// `skein bench-sim`: lock-step steps per second and real-time factor for each vehicle
/// model (and the fake-Vicon path) at each swarm size, from each run's summary.json.
pub fn bench(a: BenchArgs) -> anyhow::Result<ExitCode> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut table = String::new();
    writeln!(
        table,
        "| agents | model | sensing | steps | sim time | wall time | steps/s | real-time factor |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|---|---|")?;
    print!("{table}");
    for &n in &a.agents {
        for (model, vicon) in [
            ("kinematic", false),
            ("first-order", false),
            ("quadrotor", false),
            ("quadrotor", true),
        ] {
            let mut setup = Setup::new(n, model);
            setup.duration_s = a.duration_s;
            if vicon {
                setup = setup.vicon("body");
            }
            let sensing = if vicon { "vicon" } else { "direct" };
            let s = mission(&setup, &a.out.join(format!("{n}-{model}-{sensing}")), &a.out)?;
            let line = format!(
                "| {n} | {model} | {sensing} | {} | {:.1} s | {:.2} s | {:.0} | {:.1}x |",
                s.steps,
                s.sim_time_s,
                s.wall_time_s,
                s.steps as f64 / s.wall_time_s,
                s.sim_time_s / s.wall_time_s
            );
            println!("{line}");
            writeln!(table, "{line}")?;
        }
    }
    std::fs::write(a.out.join("bench.md"), &table)?;
    println!("written: {}", a.out.join("bench.md").display());
    Ok(ExitCode::SUCCESS)
}
