//! `skein-natnet`: OptiTrack NatNet (Motive) to Skein's `MocapFrame` on Zenoh.

use std::collections::BTreeMap;
use std::net::Ipv4Addr;
use std::process::ExitCode;

use clap::Parser;
use skein_mocap::map::{parse_body, UpAxis};
use skein_mocap::node::{self, parse_server, Settings};

#[derive(Parser, Debug)]
#[command(
    name = "skein-natnet",
    version,
    about = "Mocap bridge: OptiTrack NatNet frames from Motive to Skein's MocapFrame on Zenoh"
)]
struct Args {
    /// Motive's command address, IPv4[:PORT] (port default 1510). Unicast or multicast
    /// data follows what Motive's SERVERINFO says.
    #[arg(long, required_unless_present = "replay")]
    server: Option<String>,
    /// Keep every datagram from Motive in FILE (JSON lines, hex; `--replay` sends it again).
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    record: Option<std::path::PathBuf>,
    /// No Motive: send a recording's datagrams through the same decoding, at the recorded
    /// pace, then exit.
    #[arg(long, value_name = "FILE", conflicts_with = "server")]
    replay: Option<std::path::PathBuf>,
    /// Replay this many times faster than recorded.
    #[arg(long, default_value_t = 1.0)]
    replay_speed: f64,
    /// Local IPv4 interface for the NatNet sockets (0.0.0.0: the system's choice).
    #[arg(long, default_value = "0.0.0.0")]
    interface: Ipv4Addr,
    /// Which axis is up in Motive's stream. Motive's default is Y up, converted to Skein's
    /// Z up; set `z` if Motive's streaming pane is set to Z up.
    #[arg(long, value_enum, default_value = "y")]
    up_axis: UpAxis,
    /// ID=NAME: publish Motive's rigid body ID as NAME (wins over Motive's own name),
    /// e.g. --body 1=cf1. Repeatable.
    #[arg(long = "body", value_parser = parse_body)]
    bodies: Vec<(i32, String)>,
    #[command(flatten)]
    timing: skein_mocap::StreamTiming,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let server = match args.server.as_deref().map(parse_server) {
        Some(Ok(s)) => s,
        Some(Err(e)) => {
            eprintln!("skein-natnet: --server {e}");
            return ExitCode::from(2);
        }
        // A replay: the recorded server stands at Motive's default address.
        None => std::net::SocketAddrV4::new(Ipv4Addr::LOCALHOST, node::COMMAND_PORT),
    };
    if !(args.replay_speed.is_finite() && (0.01..=1000.0).contains(&args.replay_speed)) {
        eprintln!(
            "skein-natnet: --replay-speed {}: expected 0.01..=1000",
            args.replay_speed
        );
        return ExitCode::from(2);
    }
    let replay = match &args.replay {
        Some(p) => match node::Replay::load(p, args.replay_speed) {
            Ok(r) => Some(r),
            Err(e) => {
                eprintln!("skein-natnet: --replay {e}");
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    let (silence, status_period) = match args.timing.durations() {
        Ok(d) => d,
        Err(e) => {
            eprintln!("skein-natnet: {e}");
            return ExitCode::from(2);
        }
    };
    let mut overrides = BTreeMap::new();
    for (id, name) in args.bodies {
        if let Some(old) = overrides.insert(id, name.clone()) {
            eprintln!("skein-natnet: --body {id} given twice ({old}, {name})");
            return ExitCode::from(2);
        }
    }
    let settings = Settings {
        server,
        interface: args.interface,
        up: args.up_axis,
        overrides,
        silence,
        status_period,
        record: args.record,
        replay,
    };
    skein_mocap::run_bridge("skein-natnet", node::run(settings, args.bus))
}
