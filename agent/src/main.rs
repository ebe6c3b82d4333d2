//! `skein-agent`: one quadrotor's controller, one OS process.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use skein_agent::avoid::{AvoidOptions, Mode};
use skein_agent::control::{Controller, LawOptions};
use skein_agent::node::AgentNode;
use skein_config::GainsFile;

#[derive(Parser, Debug)]
#[command(
    name = "skein-agent",
    version,
    about = "Distributed formation controller for one vehicle"
)]
struct Args {
    /// This agent's id (its row in the gains file).
    #[arg(long, env = "SKEIN_AGENT_ID")]
    id: u32,
    /// Gains file from `skein design`; only this agent's row is kept.
    #[arg(long, env = "SKEIN_GAINS")]
    gains: PathBuf,
    /// Speed limit for commands, m/s.
    #[arg(long, default_value_t = 0.5)]
    max_speed: f64,
    /// Run the paper's law (2) exactly, without Skein's vertical-offset term.
    #[arg(long)]
    paper_law: bool,
    /// Command zero velocity when the newest measurement is older than this (seconds).
    #[arg(long, default_value_t = 0.2)]
    stale_after_s: f64,
    /// Turn collision avoidance off (it is on by default).
    #[arg(long)]
    no_avoidance: bool,
    /// Avoidance: `cylinder` (exact boundary direction), `grid` (the authors' heading
    /// grid) or `sphere` (3D, exact).
    #[arg(long, value_parser = ["cylinder", "grid", "sphere"], default_value = "cylinder")]
    avoid_mode: String,
    /// Avoidance: keep-out distance between centres (m), horizontal for cylinders.
    #[arg(long, default_value_t = 0.45)]
    avoid_radius: f64,
    /// Avoidance: full height of a neighbour's safety cylinder (m).
    #[arg(long, default_value_t = 1.0)]
    avoid_height: f64,
    /// Avoidance: neighbours farther than this are ignored (m).
    #[arg(long, default_value_t = 0.55)]
    avoid_activation: f64,
    /// Avoidance, grid mode: number of candidate headings.
    #[arg(long, default_value_t = 50)]
    avoid_headings: u32,
    /// Report gridlock when avoidance has held the vehicle still this long (s).
    #[arg(long, default_value_t = 5.0)]
    gridlock_after_s: f64,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    if !(args.max_speed.is_finite() && args.max_speed > 0.0) {
        eprintln!(
            "skein-agent: --max-speed must be a positive number, got {}",
            args.max_speed
        );
        return ExitCode::from(2);
    }
    if !(args.stale_after_s.is_finite() && args.stale_after_s > 0.0) {
        eprintln!(
            "skein-agent: --stale-after-s must be a positive number, got {}",
            args.stale_after_s
        );
        return ExitCode::from(2);
    }
    for (name, v) in [
        ("--avoid-radius", args.avoid_radius),
        ("--avoid-height", args.avoid_height),
        ("--avoid-activation", args.avoid_activation),
        ("--gridlock-after-s", args.gridlock_after_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            eprintln!("skein-agent: {name} must be a positive number, got {v}");
            return ExitCode::from(2);
        }
    }
    if args.avoid_activation < args.avoid_radius {
        eprintln!(
            "skein-agent: --avoid-activation ({}) must be at least --avoid-radius ({})",
            args.avoid_activation, args.avoid_radius
        );
        return ExitCode::from(2);
    }
    if args.avoid_headings == 0 {
        eprintln!("skein-agent: --avoid-headings must be at least 1");
        return ExitCode::from(2);
    }
    let avoidance = AvoidOptions {
        enabled: !args.no_avoidance,
        mode: match args.avoid_mode.as_str() {
            "grid" => Mode::Grid {
                headings: args.avoid_headings,
            },
            "sphere" => Mode::Sphere,
            _ => Mode::Cylinder,
        },
        radius: args.avoid_radius,
        height: args.avoid_height,
        activation: args.avoid_activation,
    };
    // The whole file for the swarm size (other vehicles may be measured for avoidance),
    // then only this agent's row is kept.
    let file = match GainsFile::load(&args.gains) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("skein-agent: {e}");
            return ExitCode::from(2);
        }
    };
    let swarm_size = file.agents.len() as u32;
    let (gains, row) = match file.into_row(&args.gains, args.id) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("skein-agent: {e}");
            return ExitCode::from(2);
        }
    };
    let law = LawOptions {
        k_d: gains.k_d,
        k_v: gains.k_v,
        vertical_term: !args.paper_law,
        max_speed: args.max_speed,
    };
    let node = AgentNode {
        id: args.id,
        controller: Controller::new(&row, law)
            .with_avoidance(avoidance)
            .with_swarm_size(swarm_size),
        stale_after: Duration::from_secs_f64(args.stale_after_s),
        gridlock_after_s: args.gridlock_after_s,
        bus: args.bus,
    };
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-agent: cannot start runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(node.run()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-agent {}: {e:#}", args.id);
            ExitCode::FAILURE
        }
    }
}
