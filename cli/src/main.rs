//! `skein`: the user's entry point. Each subcommand delegates to the crate that owns the
//! job: `design` to skein-designer, `run` and `demo` to skein-deploy (which starts the
//! router, the world from skein-sim and one skein-agent process per vehicle).

mod bench_runtime;
mod containers;
mod design;
mod hardware;
mod ops;
mod plot;
mod preflight;
mod run;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "skein",
    version,
    about = "Distributed 3D formation control for quadrotor swarms"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Design formation gains (the paper's Algorithm 1, an SDP) and write a gains file.
    Design(design::DesignArgs),
    /// Benchmark the gain designer over formation sizes (table + JSON).
    BenchDesign(skein_studies::bench_design::BenchArgs),
    /// Run a scenario as separate processes (lock-step by default) and write DIR/summary.json.
    Run(run::RunArgs),
    /// Run one scenario from many seeds and report convergence, collisions and separations.
    Sweep(skein_studies::sweep::SweepArgs),
    /// Fly many seeded random missions (6-16 agents, random formations and sparse graphs,
    /// random starts, noise) and report collisions, convergence and gridlock.
    Campaign(skein_studies::campaign::CampaignArgs),
    /// Reproduce the paper's robustness claims (noise, dynamics, saturation, scaling and
    /// rotation of u, tilted frames): one lock-step mission per setting, and a table.
    Robustness(skein_studies::robustness::RobustnessArgs),
    /// Compare the ways of steering a formation (leaders, velocity feed-forward) on one
    /// scenario with `[[maneuvers]]`: tracking error, path distance, settling (table + JSON).
    Maneuvers(skein_studies::maneuvers::ManeuversArgs),
    /// Measure lock-step speed (steps/s, real-time factor) per vehicle model and swarm size.
    BenchSim(skein_studies::bench_sim::BenchArgs),
    /// Runtime speed and footprint against Zenoh itself: round trips, RSS/threads, compute
    /// per step, lock-step real-time factor up to N = 100, real-time lateness (table + JSON).
    Bench(bench_runtime::BenchArgs),
    /// Fly the paper's experiment in real time: 5 vehicles, square pyramid, take off, form, land.
    Demo {
        /// Run directory (default: runs/demo-<unix time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Fly a scenario in real time as separate processes until it ends or Ctrl-C lands it.
    Up(run::UpArgs),
    /// List a running swarm's live agents: rates, staleness, dropped-message counters.
    Status(ops::StatusArgs),
    /// Real vehicles: check mocap rate and tracking, radio link, battery and the firmware's
    /// supervisor for every vehicle of a radio bridge's file, as the bridge checks before
    /// it takes off (exit 0 all pass, 1 a check failed, 2 bad arguments).
    Preflight(preflight::PreflightArgs),
    /// Land every vehicle of a running swarm.
    Land(ops::OpArgs),
    /// Emergency stop: every vehicle stops at once and lands.
    Estop(ops::OpArgs),
    /// Move a running swarm's formation by X,Y,Z metres (world frame), live.
    Move(ops::MoveArgs),
    /// Turn a running swarm's formation about its vertical axis, live.
    Turn(ops::TurnArgs),
    /// Scale a running swarm's formation, live.
    Scale(ops::ScaleArgs),
    /// Switch a running swarm to another of its pre-designed formations, live.
    Reshape(ops::ReshapeArgs),
    /// Build container images (router, world, agent) FROM scratch, without a registry.
    Images(containers::ImagesArgs),
    /// Write a docker-compose directory for a scenario (router, world, one service per agent).
    Compose(containers::ComposeArgs),
    /// Run a swarm router with access control (as the skein-router binary does).
    Router(skein_deploy::router::RouterArgs),
    /// Draw a run's PNG plots again from its recording (RUN_DIR/recording.mcap).
    Plot(plot::PlotArgs),
}

fn main() -> ExitCode {
    // `skein run ... | head` must end quietly when the reader goes away, as Unix tools do,
    // not panic in println! on EPIPE (Rust ignores SIGPIPE by default).
    // SAFETY: called first thing, before any thread exists; restores the default action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    skein_bus::init_logging("warn");
    // Before any thread: this process may host a router (`skein router`, the benchmark's
    // in-process router) as well as clients (the launcher's session).
    skein_bus::use_zenoh_threads(skein_bus::Threads::Router);
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Design(a) => design::main(a),
        Command::BenchDesign(a) => skein_studies::bench_design::main(a),
        Command::Run(a) => run::main(a),
        Command::Sweep(a) => skein_studies::sweep::main(a),
        Command::Campaign(a) => skein_studies::campaign::main(a),
        Command::Bench(a) => bench_runtime::main(a),
        Command::Demo { out } => run::demo(out),
        Command::Robustness(a) => skein_studies::robustness::main(a),
        Command::BenchSim(a) => skein_studies::bench_sim::main(a),
        Command::Maneuvers(a) => skein_studies::maneuvers::main(a),
        Command::Up(a) => run::up(a),
        Command::Status(a) => ops::status(a),
        Command::Preflight(a) => preflight::main(a),
        Command::Land(a) => ops::act(a, skein_protocol::OperatorAction::Land),
        Command::Estop(a) => ops::act(a, skein_protocol::OperatorAction::EmergencyStop),
        Command::Move(a) => ops::move_by(a),
        Command::Turn(a) => ops::maneuver(
            &a.target,
            skein_protocol::LiveManeuver::Rotate {
                angle_deg: a.deg,
                rate_deg_s: a.rate,
            },
        ),
        Command::Scale(a) => ops::maneuver(
            &a.target,
            skein_protocol::LiveManeuver::Scale {
                factor: a.factor,
                rate: a.rate,
            },
        ),
        Command::Reshape(a) => ops::maneuver(
            &a.target,
            skein_protocol::LiveManeuver::Reshape { formation: a.to },
        ),
        Command::Images(a) => containers::images(a),
        Command::Compose(a) => containers::compose(a),
        Command::Router(a) => return skein_deploy::router::main(a),
        Command::Plot(a) => plot::main(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("skein: {e:#}");
            ExitCode::FAILURE
        }
    }
}
