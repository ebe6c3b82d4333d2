//! The observer next to a mission: one more process (`skein-observer`), started before the
//! world so the recording sees step 0, and finished after it so the recording is complete.
//! It only listens: a failure of the observer is reported, never fatal to the mission.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use skein_bus::zenoh::Session;
use skein_protocol::Keys;

use crate::procs::{binary, free_port, Proc};

/// Default port of the Foxglove WebSocket view.
pub const LIVE_PORT: u16 = 8765;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObserverOptions {
    /// Record `recording.mcap` and draw `plots/` in the run directory.
    pub record: bool,
    /// Serve the live Foxglove view on this host and port.
    pub live: Option<(String, u16)>,
}

impl Default for ObserverOptions {
    /// Record every run; live view only when asked for.
    fn default() -> Self {
        ObserverOptions {
            record: true,
            live: None,
        }
    }
}

impl ObserverOptions {
    /// No observer at all: no recording, no plots, no live view (campaigns, benchmarks).
    pub fn off() -> ObserverOptions {
        ObserverOptions {
            record: false,
            live: None,
        }
    }

    pub fn live_local() -> ObserverOptions {
        ObserverOptions {
            record: true,
            live: Some(("127.0.0.1".into(), LIVE_PORT)),
        }
    }
}

pub struct Observer {
    proc: Proc,
}

/// Where a live view can listen: `port` if it is free, else any free port (a second demo,
/// or a test suite, may already hold 8765).
fn live_port(host: &str, port: u16) -> u16 {
    match std::net::TcpListener::bind((host, port)) {
        Ok(_) => port,
        Err(_) => free_port().unwrap_or(port),
    }
}

/// Start `skein-observer` for this mission and wait (a few seconds at most) until its
/// subscriptions are in place. `None` when neither recording nor live view is wanted.
/// `session` is any session on the swarm's router allowed to watch liveliness; `envs`
/// carry the observer's own credentials.
pub async fn start(
    opts: &ObserverOptions,
    session: &Session,
    swarm: &str,
    endpoint: &str,
    scenario: &Path,
    run_dir: &Path,
    envs: &[(String, String)],
) -> anyhow::Result<Option<Observer>> {
    if !opts.record && opts.live.is_none() {
        return Ok(None);
    }
    let keys = Keys::new(swarm)?;
    let bin = binary("skein-observer")?;
    let mut args = vec![
        "--connect".to_owned(),
        endpoint.to_owned(),
        "--swarm".to_owned(),
        swarm.to_owned(),
        "--scenario".to_owned(),
        scenario.display().to_string(),
        "--until-summary".to_owned(),
    ];
    if opts.record {
        args.push("--out".into());
        args.push(run_dir.display().to_string());
    }
    if let Some((host, port)) = &opts.live {
        let port = live_port(host, *port);
        args.extend(["--live".into(), "--live-host".into(), host.clone()]);
        args.extend(["--live-port".into(), port.to_string()]);
        println!("  live view: open Foxglove, connect to ws://{host}:{port}");
    }
    let mut proc = Proc::spawn("observer", &bin, &args, envs, run_dir).context("starting the observer")?;
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let ready = match session.liveliness().get(keys.observer_alive()).await {
            Ok(replies) => replies.recv_async().await.is_ok_and(|r| r.result().is_ok()),
            Err(_) => false,
        };
        if ready {
            break;
        }
        if let Some(st) = proc.try_status() {
            eprintln!(
                "skein: the observer exited ({st}); no recording. {}",
                proc.log_tail(3)
            );
            return Ok(None);
        }
        if Instant::now() > deadline {
            eprintln!("skein: the observer is slow to start; the recording may miss the first steps");
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(Some(Observer { proc }))
}

impl Observer {
    /// After the world has ended: the observer stops by itself once it has the world's
    /// summary (`world_ok`) and has drawn the plots; otherwise, or if it takes too long, it
    /// is stopped (SIGTERM: it still closes the recording and draws what it has).
    pub async fn finish(mut self, world_ok: bool) {
        if world_ok {
            let _ = tokio::time::timeout(Duration::from_secs(30), self.proc.wait()).await;
        }
        match self.proc.stop(Duration::from_secs(20)).await {
            Some(st) if st.success() => {}
            other => eprintln!(
                "skein: the observer ended badly ({}); see {}",
                other.map_or("killed".to_owned(), |s| s.to_string()),
                self.proc.log.display()
            ),
        }
    }
}
