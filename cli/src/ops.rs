//! `skein status`, `skein land`, `skein estop`: act on a running swarm (see
//! `skein_deploy::operator`).

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use skein_deploy::operator::{self, TargetArgs};
use skein_protocol::OperatorAction;

#[derive(Args)]
pub struct StatusArgs {
    #[command(flatten)]
    pub target: TargetArgs,
    /// Seconds to listen (agents report about once a second; rates need two reports).
    #[arg(long, default_value_t = 2.5)]
    pub window_s: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct OpArgs {
    #[command(flatten)]
    pub target: TargetArgs,
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?)
}

pub fn status(a: StatusArgs) -> anyhow::Result<ExitCode> {
    if !(a.window_s.is_finite() && a.window_s > 0.0 && a.window_s < 3600.0) {
        eprintln!(
            "skein status: --window-s must be a number of seconds in (0, 3600), got {}",
            a.window_s
        );
        return Ok(ExitCode::from(2));
    }
    let target = a.target.resolve()?;
    let report = runtime()?.block_on(operator::status(&target, Duration::from_secs_f64(a.window_s)))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(ExitCode::SUCCESS)
}

pub fn act(a: OpArgs, action: OperatorAction) -> anyhow::Result<ExitCode> {
    let target = a.target.resolve()?;
    let ack = runtime()?.block_on(operator::send(&target, action))?;
    println!(
        "{}: the world acknowledged (phase {}{})",
        match action {
            OperatorAction::Land => "land",
            OperatorAction::EmergencyStop => "emergency stop",
        },
        ack.phase.name(),
        if ack.estopped {
            ", vehicles emergency-stopped"
        } else {
            ""
        }
    );
    Ok(ExitCode::SUCCESS)
}
