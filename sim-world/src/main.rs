//! `skein-world`: the simulated world and its sensing service, one process.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use skein_sim::node::WorldNode;
use skein_sim::World;

#[derive(Parser, Debug)]
#[command(
    name = "skein-world",
    version,
    about = "Simulated vehicles and sensing for a Skein swarm"
)]
struct Args {
    /// Scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// Run directory: summary.json is written here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the scenario's clock mode.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    clock: Option<String>,
    /// Override the scenario's seed (start positions, yaws, noise).
    #[arg(long)]
    seed: Option<u64>,
    /// Seconds to wait for all agents to come alive.
    #[arg(long, default_value_t = 30.0)]
    wait_agents_s: f64,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let scenario = match skein_sim::load_scenario(&args.scenario, args.seed, args.clock.as_deref()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein-world: {e}");
            return ExitCode::from(2);
        }
    };
    let world = match World::new(scenario) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("skein-world: {}: {e}", args.scenario.display());
            return ExitCode::from(2);
        }
    };
    let node = WorldNode {
        world,
        bus: args.bus,
        out_dir: args.out,
        wait_agents: Duration::from_secs_f64(args.wait_agents_s.max(0.0)),
    };
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-world: cannot start runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(node.run()) {
        Ok(s) => {
            println!(
                "skein-world: converged={} formation_error={:.5} min_separation={:.3} m collisions={} steps={} sim={:.1}s wall={:.1}s",
                s.converged, s.formation_error, s.min_separation_m, s.collisions, s.steps, s.sim_time_s, s.wall_time_s
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("skein-world: {e:#}");
            ExitCode::FAILURE
        }
    }
}
