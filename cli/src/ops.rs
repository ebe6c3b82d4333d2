//! `skein status`, `skein land`, `skein estop`, and the live maneuvers `skein move`,
//! `skein turn`, `skein scale`, `skein reshape`: act on a running swarm (see
//! `skein_deploy::operator`).

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use skein_deploy::operator::{self, TargetArgs};
use skein_protocol::{LiveManeuver, OperatorAction};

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

/// `skein move`: translate the formation.
#[derive(Args)]
pub struct MoveArgs {
    #[command(flatten)]
    pub target: TargetArgs,
    /// Displacement of the formation's centroid, world frame (m): X,Y,Z.
    #[arg(long, required = true, value_delimiter = ',', allow_negative_numbers = true)]
    pub by: Vec<f64>,
    /// Speed along the way (m/s).
    #[arg(long, default_value_t = 0.2)]
    pub speed: f64,
}

/// `skein turn`: rotate the formation about the vertical through its centroid.
#[derive(Args)]
pub struct TurnArgs {
    #[command(flatten)]
    pub target: TargetArgs,
    /// Angle, counter-clockwise seen from above (degrees; negative turns clockwise).
    #[arg(long, allow_negative_numbers = true)]
    pub deg: f64,
    /// Turn rate (degrees per second).
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
}

/// `skein scale`: grow or shrink the formation.
#[derive(Args)]
pub struct ScaleArgs {
    #[command(flatten)]
    pub target: TargetArgs,
    /// Factor on the formation's size (0.1 to 10).
    #[arg(long)]
    pub factor: f64,
    /// Rate of change, as a fraction of the starting size per second.
    #[arg(long, default_value_t = 0.1)]
    pub rate: f64,
}

/// `skein reshape`: switch to another pre-designed formation.
#[derive(Args)]
pub struct ReshapeArgs {
    #[command(flatten)]
    pub target: TargetArgs,
    /// The formation: 0 is the scenario's own, 1, 2, ... its `[[maneuvers]] kind =
    /// "reshape"` targets in order (their gains were designed before the flight).
    #[arg(long)]
    pub to: u32,
}

/// `skein move`: `--by` must be three numbers.
pub fn move_by(a: MoveArgs) -> anyhow::Result<ExitCode> {
    let [x, y, z] = a.by[..] else {
        eprintln!(
            "skein move: --by takes three numbers, X,Y,Z (m), got {}",
            a.by.len()
        );
        return Ok(ExitCode::from(2));
    };
    maneuver(
        &a.target,
        LiveManeuver::Translate {
            by: [x, y, z],
            speed: a.speed,
        },
    )
}

/// Send a live maneuver; the same checks the receivers make come first, so a bad value
/// is refused here with the reason.
pub fn maneuver(target: &TargetArgs, m: LiveManeuver) -> anyhow::Result<ExitCode> {
    let probe = skein_protocol::encode(&skein_protocol::OperatorCmd {
        seq: 1,
        action: OperatorAction::Maneuver(m),
    });
    if let Err(e) = skein_protocol::decode::<skein_protocol::OperatorCmd>(&probe) {
        eprintln!("skein {}: {e}", verb(&m));
        return Ok(ExitCode::from(2));
    }
    let target = target.resolve()?;
    let ack = runtime()?.block_on(operator::send(&target, OperatorAction::Maneuver(m)))?;
    println!(
        "{}: the world took it in (phase {}, {} maneuver(s) started so far; it starts once those before it are done)",
        verb(&m),
        ack.phase.name(),
        ack.maneuvers_started
    );
    Ok(ExitCode::SUCCESS)
}

fn verb(m: &LiveManeuver) -> &'static str {
    match m {
        LiveManeuver::Translate { .. } => "move",
        LiveManeuver::Rotate { .. } => "turn",
        LiveManeuver::Scale { .. } => "scale",
        LiveManeuver::Reshape { .. } => "reshape",
    }
}

pub fn act(a: OpArgs, action: OperatorAction) -> anyhow::Result<ExitCode> {
    let target = a.target.resolve()?;
    let ack = runtime()?.block_on(operator::send(&target, action))?;
    println!(
        "{}: the world acknowledged (phase {}{})",
        match action {
            OperatorAction::Land => "land",
            OperatorAction::EmergencyStop => "emergency stop",
            OperatorAction::Maneuver(m) => verb(&m),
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
