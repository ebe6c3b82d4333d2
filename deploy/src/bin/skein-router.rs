//! `skein-router`: the swarm's Zenoh router with its access-control list (see
//! `skein_deploy::router`).

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "skein-router",
    version,
    about = "Zenoh router for a Skein swarm, with access control"
)]
struct Cli {
    #[command(flatten)]
    router: skein_deploy::router::RouterArgs,
}

fn main() -> std::process::ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    skein_deploy::router::main(Cli::parse().router)
}
