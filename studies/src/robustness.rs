//! `skein robustness`: the paper's robustness claims, one lock-step mission per setting.
//! Each row's scenario is written into its own directory, so it can be re-run alone.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;

use crate::mission::Mode;
use crate::setup::{mission, Setup};

#[derive(Args)]
pub struct RobustnessArgs {
    /// Output directory: one directory per row, plus robustness.md and robustness.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Run only the rows whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
    /// Fly every row in this process (bit-identical to the process mode, much faster).
    #[arg(long)]
    pub in_process: bool,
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

pub fn main(a: RobustnessArgs) -> anyhow::Result<ExitCode> {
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
        let s = mission(&setup, &a.out.join(&name), &a.out, Mode::from_flag(a.in_process))?;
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
