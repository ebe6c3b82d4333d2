//! The swarm's Zenoh router as its own small process (`skein-router`, also `skein router`):
//! the only listener on the bus, holding the credentials dictionary and the ACL. It links
//! no BLAS and no simulator, so it builds statically for `FROM scratch` images.

use std::path::PathBuf;

use anyhow::{anyhow, bail};
use skein_bus::zenoh;

#[derive(Debug, Clone, clap::Args)]
pub struct RouterArgs {
    /// Endpoint(s) to listen on, e.g. tcp/127.0.0.1:7447 or tcp/0.0.0.0:7447 (repeatable).
    #[arg(long, required = true, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Zenoh JSON5 config with the access-control list (`router.json5` from `skein up`,
    /// `skein compose` or `skein secrets`).
    #[arg(long, env = "SKEIN_ROUTER_CONFIG")]
    pub config: Option<PathBuf>,
    /// The `user:password` dictionary; overrides the path inside the config file.
    #[arg(long, env = "SKEIN_ROUTER_USERS")]
    pub users: Option<PathBuf>,
    /// Other routers to connect to (a swarm over several hosts: see `skein_deploy::mesh`;
    /// the config then holds the mesh login). Default: the config's, or none.
    #[arg(long, value_delimiter = ',')]
    pub connect: Vec<String>,
}

/// The router's configuration, checked: an ACL without a dictionary would deny everyone
/// silently, so it is refused here with a clear message.
pub fn config(args: &RouterArgs) -> anyhow::Result<zenoh::Config> {
    let mut cfg = skein_bus::router_config(&args.listen, args.config.as_deref())?;
    // A meshed router names its hub in its config file, or here (which wins).
    if !args.connect.is_empty() {
        skein_bus::set(
            &mut cfg,
            "connect/endpoints",
            &serde_json::to_string(&args.connect)?,
        )?;
    }
    if let Some(users) = &args.users {
        if !users.is_file() {
            bail!("--users {}: no such file", users.display());
        }
        let path = serde_json::to_string(&users.display().to_string())?;
        skein_bus::set(&mut cfg, "transport/auth/usrpwd/dictionary_file", &path)?;
    }
    let acl_on = cfg
        .get_json("access_control/enabled")
        .is_ok_and(|v| v.trim() == "true");
    let dictionary = cfg
        .get_json("transport/auth/usrpwd/dictionary_file")
        .ok()
        .filter(|v| v.trim() != "null");
    if acl_on && dictionary.is_none() {
        bail!(
            "{}: the access-control list names users but no dictionary is set (pass --users FILE)",
            args.config
                .as_ref()
                .map_or("config".into(), |p| p.display().to_string())
        );
    }
    Ok(cfg)
}

/// Run the router until SIGTERM or Ctrl-C.
pub async fn serve(args: RouterArgs) -> anyhow::Result<()> {
    let cfg = config(&args)?;
    let acl = cfg
        .get_json("access_control/enabled")
        .is_ok_and(|v| v.trim() == "true");
    let session = zenoh::open(cfg)
        .await
        .map_err(|e| anyhow!("cannot start the router on {}: {e}", args.listen.join(",")))?;
    tracing::info!(
        listen = %args.listen.join(","),
        access_control = acl,
        zid = %session.zid(),
        "router up"
    );
    skein_bus::shutdown_signal().await;
    tracing::info!("router shutting down");
    session.close().await.map_err(|e| anyhow!("close: {e}"))?;
    Ok(())
}

/// Entry point shared by `skein-router` and `skein router`.
pub fn main(args: RouterArgs) -> std::process::ExitCode {
    let rt = match skein_bus::router_runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-router: cannot start runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match rt.block_on(serve(args)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-router: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
