//! `skein-qtm`: Qualisys QTM's real-time 6D stream to Skein's `MocapFrame` on Zenoh.

use std::process::ExitCode;

use clap::Parser;
use skein_mocap::map::UpAxis;
use skein_mocap::qtm::node::{self, parse_server, Settings};

#[derive(Parser, Debug)]
#[command(
    name = "skein-qtm",
    version,
    about = "Mocap bridge: Qualisys QTM's real-time 6D stream to Skein's MocapFrame on Zenoh"
)]
struct Args {
    /// QTM's real-time server, IPv4[:PORT] (default port 22223, little endian).
    #[arg(long)]
    server: String,
    /// Which axis is up in QTM's global frame (QTM's default: z).
    #[arg(long, value_enum, default_value = "z")]
    up_axis: UpAxis,
    #[command(flatten)]
    timing: skein_mocap::StreamTiming,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let server = match parse_server(&args.server) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein-qtm: --server {e}");
            return ExitCode::from(2);
        }
    };
    let (silence, status_period) = match args.timing.durations() {
        Ok(d) => d,
        Err(e) => {
            eprintln!("skein-qtm: {e}");
            return ExitCode::from(2);
        }
    };
    let settings = Settings {
        server,
        up: args.up_axis,
        silence,
        status_period,
    };
    skein_mocap::run_bridge("skein-qtm", node::run(settings, args.bus))
}
