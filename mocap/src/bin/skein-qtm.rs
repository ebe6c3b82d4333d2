//! `skein-qtm`: Qualisys QTM's real-time 6D stream to Skein's `MocapFrame` on Zenoh.

use std::process::ExitCode;
use std::time::Duration;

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
    /// Seconds without a frame before connecting again.
    #[arg(long, default_value_t = 2.0)]
    silence_s: f64,
    /// Seconds between status messages (mocap/status, JSON counters).
    #[arg(long, default_value_t = 1.0)]
    status_period_s: f64,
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
    for (what, v) in [
        ("--silence-s", args.silence_s),
        ("--status-period-s", args.status_period_s),
    ] {
        if !(v.is_finite() && (0.01..=3600.0).contains(&v)) {
            eprintln!("skein-qtm: {what} {v}: expected 0.01..=3600 seconds");
            return ExitCode::from(2);
        }
    }
    let settings = Settings {
        server,
        up: args.up_axis,
        silence: Duration::from_secs_f64(args.silence_s),
        status_period: Duration::from_secs_f64(args.status_period_s),
    };
    skein_mocap::run_bridge("skein-qtm", node::run(settings, args.bus))
}
