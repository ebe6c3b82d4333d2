//! `skein sweep`: the same scenario from many seeds (random starts, yaws, noise), one
//! mission after the other, with a table and totals.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use skein_config::Scenario;

use crate::mission::{fly, resolve_gains, Mode};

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
    /// Fly every seed in this process instead of as separate processes.
    #[arg(long)]
    pub in_process: bool,
}

pub fn main(a: SweepArgs) -> anyhow::Result<ExitCode> {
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
        let s = fly(sc, &gains, &dir, Mode::from_flag(a.in_process))?;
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
        "mode": Mode::from_flag(a.in_process).name(),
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
