//! `skein-agent`: one quadrotor's controller, one OS process.
//!
//! Its settings come in one form: `--config agent.json` (an [`AgentConfig`], written by
//! `skein run`/`skein up`/`skein compose` from the scenario), or, by hand, `--id` and
//! `--gains` with every other setting at its default.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use skein_agent::core::AgentCore;
use skein_agent::node::AgentNode;
use skein_config::AgentConfig;

#[derive(Parser, Debug)]
#[command(
    name = "skein-agent",
    version,
    about = "Distributed formation controller for one vehicle"
)]
struct Args {
    /// This agent's settings (JSON, see skein_config::agent_config).
    #[arg(long, env = "SKEIN_AGENT_CONFIG", conflicts_with_all = ["id", "gains"])]
    config: Option<PathBuf>,
    /// Without --config: this agent's id (its row in the gains file).
    #[arg(long, env = "SKEIN_AGENT_ID", requires = "gains")]
    id: Option<u32>,
    /// Without --config: the gains file from `skein design`; only this agent's row is kept.
    #[arg(long, env = "SKEIN_GAINS", requires = "id")]
    gains: Option<PathBuf>,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let config = match (&args.config, args.id, &args.gains) {
        (Some(path), _, _) => match AgentConfig::load(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("skein-agent: {e}");
                return ExitCode::from(2);
            }
        },
        (None, Some(id), Some(gains)) => AgentConfig::new(id, gains.clone()),
        _ => {
            eprintln!("skein-agent: give --config FILE, or --id N and --gains FILE");
            return ExitCode::from(2);
        }
    };
    let core = match AgentCore::load(&config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("skein-agent: {e}");
            return ExitCode::from(2);
        }
    };
    let node = AgentNode {
        core,
        stale_after: Duration::from_secs_f64(config.stale_after_s),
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
            eprintln!("skein-agent {}: {e:#}", config.id);
            ExitCode::FAILURE
        }
    }
}
