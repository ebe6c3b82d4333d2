//! `skein-observer`: record a swarm's traffic to `DIR/recording.mcap`, serve it live to
//! Foxglove, and draw `DIR/plots/*.png` when it ends (SIGTERM, Ctrl-C, or with
//! `--until-summary` the world's end-of-mission summary).

use std::borrow::Cow;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, Context as _};
use clap::Parser;
use foxglove::{Context, McapAttachment, McapCompression, McapWriteOptions};
use skein_config::Scenario;
use skein_observer::record::RAW_METADATA;
use skein_observer::tap::{now_ns, Tap, DEFAULT_QUEUE};
use skein_observer::{MissionInfo, Recorder, RECORDING};
use skein_protocol::Keys;

#[derive(Parser)]
#[command(
    name = "skein-observer",
    version,
    about = "Listen to a swarm: live Foxglove view, MCAP recording, PNG plots"
)]
struct Args {
    #[command(flatten)]
    bus: skein_bus::BusArgs,
    /// Run directory: recording.mcap and plots/ go here. Without it nothing is recorded.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Scenario file: the desired formation (drawn as a ghost), its graph, the vehicle radius.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket protocol).
    #[arg(long)]
    live: bool,
    /// Address the live view listens on (loopback by default: anyone who can connect sees
    /// the swarm).
    #[arg(long, default_value = "127.0.0.1")]
    live_host: String,
    #[arg(long, default_value_t = 8765)]
    live_port: u16,
    /// Stop once the world has published its end-of-mission summary.
    #[arg(long)]
    until_summary: bool,
    /// Do not draw the PNG plots at the end.
    #[arg(long)]
    no_plots: bool,
    /// Samples the recorder may fall behind by before it drops (and counts) new ones.
    #[arg(long, default_value_t = DEFAULT_QUEUE)]
    queue: usize,
    /// Scheduling niceness of the observer (0-19): by default it yields the CPU to the
    /// world and the agents, and catches up from its queue.
    #[arg(long, default_value_t = 10)]
    nice: i32,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info");
    let args = Args::parse();
    // Before any thread exists: on Linux niceness is per thread, and threads inherit it.
    // SAFETY: setpriority only changes this process's scheduling priority.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, args.nice.clamp(0, 19)) } != 0 {
        tracing::warn!("cannot lower the observer's priority");
    }
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-observer: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-observer: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn run(args: Args) -> anyhow::Result<()> {
    let swarm = args.bus.swarm.clone();
    let keys = Keys::new(&swarm)?;
    let scenario = match &args.scenario {
        Some(p) => Some(Scenario::load(p).map_err(|e| anyhow!("{e}"))?),
        None => None,
    };
    let mission = match &scenario {
        Some(s) => MissionInfo::from_scenario(&swarm, s),
        None => MissionInfo::bare(&swarm),
    };

    let ctx = Context::new();
    let mcap = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join(RECORDING);
            let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            let opts = McapWriteOptions::default()
                .compression(Some(McapCompression::Lz4))
                .chunk_size(Some(1 << 20));
            let w = ctx
                .mcap_writer_with_options(opts)
                .create(BufWriter::new(file))
                .map_err(|e| anyhow!("{}: {e}", path.display()))?;
            // The files the run was described by travel with the recording.
            if let Some(s) = &scenario {
                for (name, p) in [("scenario.toml", &s.path), ("formation.toml", &s.formation_path)] {
                    if let Ok(data) = std::fs::read(p) {
                        let _ = w.attach(&McapAttachment {
                            log_time: now_ns(),
                            create_time: now_ns(),
                            name: name.into(),
                            media_type: "application/toml".into(),
                            data: Cow::Owned(data),
                        });
                    }
                }
            }
            Some((w, path))
        }
        None => None,
    };

    let live = if args.live {
        let started = ctx
            .websocket_server()
            .name(format!("skein swarm {swarm}"))
            .bind(args.live_host.clone(), args.live_port)
            // Raw postcard payloads mean nothing to Foxglove: they go to the file only.
            .channel_filter_fn(|c| !c.metadata().contains_key(RAW_METADATA))
            .start()
            .await;
        match started {
            Ok(h) => {
                println!(
                    "live view: open Foxglove, connect to ws://{}:{} (Open connection > Foxglove WebSocket)",
                    args.live_host,
                    h.port()
                );
                Some(h)
            }
            Err(e) => {
                // The recording matters more than the view: carry on without it.
                eprintln!(
                    "skein-observer: live view not started on {}:{}: {e}",
                    args.live_host, args.live_port
                );
                None
            }
        }
    } else {
        None
    };

    let session = args.bus.open().await?;
    let (tap, rx) = Tap::open(&session, &keys, args.queue).await?;
    // Declared after the subscriptions (same session, same link, in order): once a launcher
    // sees this token, the router routes every sample of the swarm to us.
    let token = session
        .liveliness()
        .declare_token(keys.observer_alive())
        .await
        .map_err(|e| anyhow!("declare liveliness token: {e}"))?;
    tracing::info!(
        swarm,
        recording = mcap.is_some(),
        live = live.is_some(),
        "observer up"
    );

    let mut recorder = Recorder::new(ctx.clone(), keys.clone(), mission, now_ns());
    if let Some(dir) = &args.out {
        // The ROS-only bag is a second view of the same messages; without it the run goes on.
        match skein_observer::ros::RosBag::create(dir) {
            Ok(bag) => recorder.set_ros_bag(bag),
            Err(e) => eprintln!("skein-observer: no ROS 2 bag: {e:#}"),
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flag = stop.clone();
    let (until_summary, queue) = (args.until_summary, args.queue);
    let mut worker = tokio::task::spawn_blocking(move || {
        loop {
            if stop_flag.load(Ordering::Relaxed) {
                break;
            }
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(h) => {
                    if recorder.handle(h) && until_summary {
                        break;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        // What was already queued still goes in (bounded: new samples keep coming).
        for h in rx.try_iter().take(queue) {
            recorder.handle(h);
        }
        recorder
    });
    let shutdown = skein_bus::shutdown_signal();
    let mut recorder = tokio::select! {
        r = &mut worker => r?,
        _ = shutdown => {
            stop.store(true, Ordering::Relaxed);
            worker.await?
        }
    };
    let dropped = tap.dropped();
    drop(token);
    drop(tap);
    let _ = session.close().await;
    if let Some(h) = live {
        h.stop().wait().await;
    }

    if let Some(done) = recorder.finish_ros_bag() {
        match done {
            Ok(dir) => println!("ROS 2 bag: {}", dir.display()),
            Err(e) => eprintln!("skein-observer: ROS 2 bag unfinished: {e:#}"),
        }
    }
    let st = &recorder.stats;
    let cpu = cpu_seconds();
    println!(
        "observer: {} samples ({} payload bytes, {} world states, {} scene frames), {} dropped, {} undecodable, {} raw-only, cpu {cpu:.2} s",
        st.samples, st.payload_bytes, st.world_states, st.scene_frames, dropped, st.decode_errors, st.raw_only
    );
    if let Some((w, path)) = mcap {
        let mut meta = std::collections::BTreeMap::new();
        if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(st) {
            for (k, v) in m {
                meta.insert(k, v.to_string());
            }
        }
        meta.insert("dropped".into(), dropped.to_string());
        meta.insert("cpu_s".into(), format!("{cpu:.3}"));
        meta.insert("swarm".into(), swarm.clone());
        let _ = w.write_metadata("skein-observer", meta);
        w.close()
            .map_err(|e| anyhow!("finishing {}: {e}", path.display()))?;
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        println!("recording: {} ({:.1} kB)", path.display(), size as f64 / 1e3);
        if !args.no_plots {
            let dir = args.out.as_deref().expect("a recording has a run directory");
            match skein_observer::plot_run(dir) {
                Ok(files) => {
                    for f in files {
                        println!("plot: {}", f.display());
                    }
                }
                // No world state (the world never started): nothing to plot, not a failure
                // of the recording.
                Err(e) => eprintln!("skein-observer: no plots: {e:#}"),
            }
        }
    }
    Ok(())
}

/// User + system CPU time of this process so far (the recording's cost, for benchmarks).
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes into the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}
