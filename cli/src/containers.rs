//! `skein images` and `skein compose`: the swarm in containers (see
//! `skein_deploy::images` and `skein_deploy::compose`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use skein_config::Scenario;
use skein_deploy::compose::{self, ComposeSpec};
use skein_deploy::images::{self, ImageSpec};

use crate::run::ClockArg;
use skein_studies::mission::resolve_gains;

#[derive(Args)]
pub struct ImagesArgs {
    /// Build static-glibc binaries (a separate target/static build, ~10 min the first
    /// time) instead of packing the release binaries with their shared libraries.
    #[arg(long = "static")]
    pub static_build: bool,
    /// Image tag.
    #[arg(long, default_value = env!("CARGO_PKG_VERSION"))]
    pub tag: String,
    /// The Skein workspace (for --static).
    #[arg(long)]
    pub workspace: Option<PathBuf>,
    /// Also write the images into one tar file, for `docker load -i` on other hosts.
    #[arg(long)]
    pub save: Option<PathBuf>,
}

pub fn images(a: ImagesArgs) -> anyhow::Result<ExitCode> {
    let workspace = a.workspace.unwrap_or_else(|| {
        // The workspace this binary was built from, if it is still there.
        let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        if built.join("Cargo.toml").is_file() {
            built
        } else {
            PathBuf::from(".")
        }
    });
    let spec = ImageSpec {
        static_build: a.static_build,
        tag: a.tag,
        bin_dir: skein_deploy::procs::bin_dir(),
        work_dir: std::env::temp_dir().join(format!("skein-images-{}", std::process::id())),
        workspace,
    };
    let built = images::build(&spec);
    let _ = std::fs::remove_dir_all(&spec.work_dir);
    let built = built?;
    for b in &built {
        println!(
            "{:<24} {:>6.1} MB  {}",
            b.image,
            b.bytes as f64 / 1e6,
            if b.libs.is_empty() {
                "static binary only".to_owned()
            } else {
                format!("binary + {} shared libraries", b.libs.len())
            }
        );
    }
    if let Some(file) = &a.save {
        let names: Vec<String> = built.iter().map(|b| b.image.clone()).collect();
        images::save(&names, file)?;
        println!(
            "saved to {} (on another host: docker load -i FILE)",
            file.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Args)]
pub struct ComposeArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Directory to write (compose file, mission files, secrets, out/).
    #[arg(long)]
    pub out: PathBuf,
    /// Gains file; default: the scenario's `gains`, else designed now on this host.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Swarm name (key prefix skein/v1/<swarm>/).
    #[arg(long, default_value = "default")]
    pub swarm: String,
    /// The router's port on the host.
    #[arg(long, default_value_t = compose::ROUTER_PORT)]
    pub port: u16,
    /// Host address to publish the router's port on (0.0.0.0 lets other hosts join).
    #[arg(long, default_value = "127.0.0.1")]
    pub publish: String,
    /// Image tag (as built by `skein images --tag`).
    #[arg(long, default_value = env!("CARGO_PKG_VERSION"))]
    pub tag: String,
    /// Override the scenario's clock.
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
}

pub fn compose(a: ComposeArgs) -> anyhow::Result<ExitCode> {
    let scenario = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skein compose: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let gains = resolve_gains(&scenario, a.gains, &a.out.join("mission"), false)?;
    let n = scenario.formation.n();
    let spec = ComposeSpec {
        scenario,
        gains_path: gains,
        out_dir: a.out.clone(),
        swarm: a.swarm,
        host_port: a.port,
        publish_addr: a.publish,
        tag: a.tag,
        clock: a.clock.map(ClockArg::mode),
        user: compose::current_user(),
    };
    let file = compose::write(&spec)?;
    println!("wrote {} (router, world, {n} agents)", file.display());
    println!(
        "  start:  docker-compose -f {} up --exit-code-from world",
        file.display()
    );
    println!("  watch:  skein status --run {}", a.out.display());
    println!("  result: {}", a.out.join("out/summary.json").display());
    Ok(ExitCode::SUCCESS)
}
