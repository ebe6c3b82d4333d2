//! `skein maneuvers`: the ways to steer a formation without inter-agent communication, side
//! by side on one scenario (docs/MANEUVERS.md). Every variant flies the same maneuver plan
//! from the same seeds; only `[steering]` changes:
//!
//! - **2 leaders, velocity to all** (the default): two agents see their point of the
//!   commanded formation and its velocity; every other agent is told the commanded
//!   translation velocity in its own frame and keeps the rest by the formation law;
//! - **2 leaders, velocity to leaders**: the followers get nothing but their measurements;
//! - **2 leaders, position only**: plain virtual-leader pinning (lags by speed / gain);
//! - **1 leader**: pins the translation only; the yaw is left to the law;
//! - **every agent a leader**: every vehicle is told its own point (formation control
//!   reduced to tracking, for comparison).
//!
//! Scaling is a broadcast factor on the desired distances in every variant.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use skein_config::scenario::Feedforward;
use skein_config::Scenario;
use skein_protocol::{ManeuverReport, Summary};

use crate::mission::{fly, resolve_gains, Mode};

#[derive(Args)]
pub struct ManeuversArgs {
    /// Scenario with `[[maneuvers]]` (its `[steering]` is replaced by each variant's).
    #[arg(default_value = "examples/maneuvers/move.toml")]
    pub scenario: PathBuf,
    /// Seeds per variant (missions), 1..=SEEDS.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Output directory: one run directory per mission, plus maneuvers.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Fly as separate processes instead of in this process.
    #[arg(long)]
    pub processes: bool,
}

/// One way of steering.
struct Variant {
    name: &'static str,
    leaders: Option<Vec<u32>>,
    feedforward: Feedforward,
}

fn variants(sc: &Scenario) -> Vec<Variant> {
    let all: Vec<u32> = (0..sc.formation.n() as u32).collect();
    let two = skein_config::scenario::default_leaders(&sc.formation.points);
    vec![
        Variant {
            name: "2 leaders, velocity to all (default)",
            leaders: Some(two.clone()),
            feedforward: Feedforward::All,
        },
        Variant {
            name: "2 leaders, velocity to leaders",
            leaders: Some(two.clone()),
            feedforward: Feedforward::Leaders,
        },
        Variant {
            name: "2 leaders, position only",
            leaders: Some(two.clone()),
            feedforward: Feedforward::None,
        },
        Variant {
            name: "1 leader, velocity to all",
            leaders: Some(vec![two[0]]),
            feedforward: Feedforward::All,
        },
        Variant {
            name: "every agent a leader (tracking)",
            leaders: Some(all),
            feedforward: Feedforward::Leaders,
        },
    ]
}

fn fmt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{:.*}", digits, x * scale))
}

pub fn main(a: ManeuversArgs) -> anyhow::Result<ExitCode> {
    let base = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein maneuvers: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if base.maneuvers.is_empty() {
        eprintln!("skein maneuvers: {} has no [[maneuvers]]", a.scenario.display());
        return Ok(ExitCode::from(2));
    }
    let gains = resolve_gains(&base, None, &a.out, false)?;
    let mode = if a.processes {
        Mode::Processes
    } else {
        Mode::InProcess
    };
    let mut results: Vec<(&'static str, Vec<Summary>)> = Vec::new();
    let vs = variants(&base);
    for v in &vs {
        let mut runs = Vec::new();
        for seed in 1..=a.seeds {
            let mut sc = base.clone();
            sc.seed = seed;
            if let Some(l) = &v.leaders {
                sc.steering.leaders = l.clone();
            }
            sc.steering.feedforward = v.feedforward;
            let dir = a.out.join(format!("{}-seed-{seed}", slug(v.name)));
            eprintln!("  {} seed {seed} ...", v.name);
            runs.push(fly(sc, &gains, &dir, mode)?);
        }
        results.push((v.name, runs));
    }
    println!(
        "{} ({} seeds per row, {}; `skein maneuvers {} --seeds {}`)\n",
        a.scenario.display(),
        a.seeds,
        mode.name(),
        a.scenario.display(),
        a.seeds
    );
    println!("| steering | maneuver | error while moving p50 / p99 (%) | distance to path p50 / p99 (m) | lag p50 / p99 (m) | settle (s, median) | converged | collisions | smallest separation (m) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, runs) in &results {
        let n_man = runs.first().map_or(0, |r| r.maneuvers.len());
        let conv = runs.iter().filter(|r| r.converged).count();
        let coll: u64 = runs.iter().map(|r| r.collisions).sum();
        let sep = runs
            .iter()
            .map(|r| r.min_separation_m)
            .fold(f64::INFINITY, f64::min);
        for k in 0..n_man {
            let reps: Vec<&ManeuverReport> = runs.iter().filter_map(|r| r.maneuvers.get(k)).collect();
            let med = |f: &dyn Fn(&ManeuverReport) -> Option<f64>| {
                median(reps.iter().filter_map(|r| f(r)).collect())
            };
            let worst = |f: &dyn Fn(&ManeuverReport) -> Option<f64>| {
                reps.iter()
                    .filter_map(|r| f(r))
                    .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
            };
            let kind = reps.first().map_or("-", |r| r.kind.as_str());
            let started = reps.iter().filter(|r| r.started_s.is_some()).count();
            println!(
                "| {name} | {k}: {kind} ({started}/{} ran) | {} / {} | {} / {} | {} / {} | {} | {conv}/{} | {coll} | {:.3} |",
                reps.len(),
                fmt(med(&|r| r.moving_error_p50), 100.0, 2),
                fmt(worst(&|r| r.moving_error_p99), 100.0, 2),
                fmt(med(&|r| r.path_p50), 1.0, 3),
                fmt(worst(&|r| r.path_p99), 1.0, 3),
                fmt(med(&|r| r.lag_p50), 1.0, 3),
                fmt(worst(&|r| r.lag_p99), 1.0, 3),
                fmt(med(&|r| r.settle_s), 1.0, 1),
                runs.len(),
                sep,
            );
        }
    }
    println!("\np50 columns: median over seeds of each mission's p50; p99 columns: the worst mission's p99.");
    let json = serde_json::json!({
        "scenario": a.scenario.display().to_string(),
        "mode": mode.name(),
        "seeds": a.seeds,
        "variants": results.iter().map(|(name, runs)| serde_json::json!({
            "steering": name,
            "missions": runs.iter().map(|s| serde_json::json!({
                "converged": s.converged, "collisions": s.collisions,
                "min_separation_m": s.min_separation_m, "maneuvers": s.maneuvers,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    let p = a.out.join("maneuvers.json");
    std::fs::write(&p, serde_json::to_string_pretty(&json)? + "\n")?;
    println!("wrote {}", p.display());
    let ok = results
        .iter()
        .all(|(_, runs)| runs.iter().all(|r| r.collisions == 0));
    Ok(if ok { ExitCode::SUCCESS } else { ExitCode::from(3) })
}

fn slug(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect::<String>()
        .split('-')
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}
