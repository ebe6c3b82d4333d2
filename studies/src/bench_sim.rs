//! `skein bench-sim`: lock-step steps per second and real-time factor for each vehicle
//! model (and the fake-Vicon path) at each swarm size, as processes or in one process.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;

use crate::mission::Mode;
use crate::setup::{mission, Setup};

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
    /// Fly in this process instead of as separate processes.
    #[arg(long)]
    pub in_process: bool,
}

/// `skein bench-sim`: lock-step steps per second and real-time factor for each vehicle
/// model (and the fake-Vicon path) at each swarm size, from each run's summary.json.
pub fn main(a: BenchArgs) -> anyhow::Result<ExitCode> {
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
            let s = mission(
                &setup,
                &a.out.join(format!("{n}-{model}-{sensing}")),
                &a.out,
                Mode::from_flag(a.in_process),
            )?;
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
