//! `skein-sensing`: the sensing service. Turns motion-capture frames (`mocap/frame`) into
//! each agent's relative measurements. The same binary runs against the simulator's fake
//! Vicon (lock-step or real time) and against a real mocap bridge that publishes the same
//! frames (real time).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use skein_sensing::node::SensingNode;

#[derive(Parser, Debug)]
#[command(
    name = "skein-sensing",
    version,
    about = "Sensing service: mocap frames in, per-agent relative measurements out"
)]
struct Args {
    /// Scenario file (TOML): the formation's sensing graph, [sensing] and [mocap] body names.
    #[arg(long)]
    scenario: PathBuf,
    /// Override the scenario's clock mode (lockstep: driven by the world's ticks).
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    clock: Option<String>,
    /// Override the scenario's seed (neighbour dropout draws).
    #[arg(long)]
    seed: Option<u64>,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let scenario = match skein_sensing::load_scenario(&args.scenario, args.seed, args.clock.as_deref()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein-sensing: {e}");
            return ExitCode::from(2);
        }
    };
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-sensing: cannot start runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let node = SensingNode {
        scenario,
        bus: args.bus,
    };
    match rt.block_on(node.run()) {
        Ok(s) => {
            println!(
                "skein-sensing: frames={} missed={} restarts={} malformed={} occluded={} outliers={} stale_neighbors={} stale_agents={} measurements={}",
                s.frames, s.frames_missed, s.restarts, s.frames_malformed, s.occluded, s.outliers, s.stale_neighbors, s.stale_agents, s.measurements
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("skein-sensing: {e:#}");
            ExitCode::FAILURE
        }
    }
}
