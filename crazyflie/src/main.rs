//! `skein-crazyflie`: the radio bridge. It takes the simulated world's place on real
//! Crazyflies (or CrazySim, or Skein's fake firmware): agent commands in, world-frame
//! velocity setpoints and packed mocap poses out on the radio, telemetry back.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use skein_crazyflie::config::BridgeConfig;
use skein_crazyflie::node::BridgeNode;

#[derive(Parser, Debug)]
#[command(
    name = "skein-crazyflie",
    version,
    about = "Radio bridge: agents' velocity commands to Crazyflies, mocap poses to the vehicles, a safety envelope"
)]
struct Args {
    /// The bridge's configuration (TOML): radios, vehicles, agents, mocap bodies, limits.
    #[arg(long)]
    config: PathBuf,
    /// Check the configuration and exit.
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let config = match BridgeConfig::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("skein-crazyflie: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = BridgeNode::cores(&config) {
        eprintln!("skein-crazyflie: {}: {e:#}", args.config.display());
        return ExitCode::from(2);
    }
    if args.check {
        println!(
            "skein-crazyflie: {}: {} radio(s), {} vehicle(s), {} Hz",
            args.config.display(),
            config.radios.len(),
            config.radios.iter().map(|r| r.vehicles.len()).sum::<usize>(),
            config.rate_hz
        );
        return ExitCode::SUCCESS;
    }
    // Zenoh's threads as every Skein client has them; two workers of our own, so a slow
    // radio call never holds the setpoint tick.
    skein_bus::use_zenoh_threads(skein_bus::Threads::Client);
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-crazyflie: cannot start runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let node = BridgeNode {
        config,
        bus: args.bus,
    };
    match rt.block_on(node.run()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-crazyflie: {e:#}");
            ExitCode::FAILURE
        }
    }
}
