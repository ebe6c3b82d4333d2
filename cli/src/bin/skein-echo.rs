//! `skein-echo`: the bare-Zenoh reference processes for `skein bench`.
//!
//! Each mode opens a client session exactly as every Skein process does (`skein-bus`, the
//! same one-worker runtime), so the numbers `skein bench` compares differ only by what the
//! agent adds on top of Zenoh:
//! - `idle`: a session and nothing else (the footprint of a bare client);
//! - `echo --sub K1 --pub K2`: republishes every payload from K1 on K2 unchanged, with the
//!   agent's command QoS (the round trip with no controller in it);
//! - `reflex --agent I`: stands in for agent I in a mission (`skein bench`'s floor): holds
//!   the agent's liveliness token and answers each measurement on I's sensing key with a
//!   zero command on I's command key, with the agent's QoS. Everything an agent process
//!   must do on the bus, and nothing else;
//! - `ping --pub K1 --sub K2`: sends `Sensing` messages on K1 and times the answer on K2
//!   (from `skein-echo echo` or from a real `skein-agent`), printing the raw round trips
//!   (ns) as JSON on stdout.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use skein_bus::zenoh;
use skein_protocol::{cmd_flags, decode, encode, CmdVel, Measurement, Sensing};
use zenoh::Wait;

#[derive(Parser)]
#[command(
    name = "skein-echo",
    about = "Bare Zenoh reference processes for `skein bench`"
)]
struct Args {
    #[command(subcommand)]
    mode: Mode,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

#[derive(Subcommand)]
enum Mode {
    /// Open a client session and wait for SIGTERM.
    Idle,
    /// Republish every payload from `--sub` on `--pub`.
    Echo {
        #[arg(long = "sub")]
        sub: String,
        #[arg(long = "pub")]
        publ: String,
    },
    /// Stand in for agent `--agent` in a mission: answer every measurement at once with a
    /// zero command (same keys, QoS and liveliness token as `skein-agent`).
    Reflex {
        #[arg(long)]
        agent: u32,
    },
    /// Time round trips: a `Sensing` for `--agent` on `--pub`, the answer on `--sub`.
    Ping {
        #[arg(long = "pub")]
        publ: String,
        #[arg(long = "sub")]
        sub: String,
        #[arg(long, default_value_t = 0)]
        agent: u32,
        /// Neighbour ids in the measurement (their relative positions are fixed).
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,4")]
        neighbors: Vec<u32>,
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        #[arg(long, default_value_t = 200)]
        warmup: usize,
        /// Pause between round trips (ms), so each one starts from an idle path.
        #[arg(long, default_value_t = 1.0)]
        gap_ms: f64,
    },
}

fn main() -> ExitCode {
    skein_bus::init_logging("warn");
    let args = Args::parse();
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-echo: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-echo: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn run(args: Args) -> anyhow::Result<()> {
    let session = args.bus.open().await?;
    let err = |what: &'static str| move |e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    match args.mode {
        Mode::Idle => skein_bus::shutdown_signal().await,
        Mode::Echo { sub, publ } => {
            let s = session
                .declare_subscriber(sub)
                .with(zenoh::handlers::RingChannel::new(4))
                .await
                .map_err(err("subscribe"))?;
            let p = skein_bus::command_publisher(&session, publ, true)
                .await
                .map_err(err("publisher"))?;
            let shutdown = skein_bus::shutdown_signal();
            tokio::pin!(shutdown);
            loop {
                tokio::select! {
                    r = s.recv_async() => {
                        let sample = r.map_err(|e| anyhow::anyhow!("subscriber closed: {e}"))?;
                        let _ = p.put(sample.payload().clone()).await;
                    }
                    _ = &mut shutdown => break,
                }
            }
        }
        Mode::Reflex { agent } => {
            let keys = skein_protocol::Keys::new(&args.bus.swarm)?;
            // Exactly the agent's command publisher.
            let p = skein_bus::command_publisher(&session, keys.cmd_vel(agent), skein_bus::command_express())
                .await
                .map_err(err("publisher"))?;
            // The same work as the agent minus the controller: decode (the world matches
            // commands to steps by sequence number), encode, publish, in the callback.
            let _s = session
                .declare_subscriber(keys.sensing(agent))
                .callback(move |sample| {
                    if let Ok(m) = decode::<Sensing>(&sample.payload().to_bytes()) {
                        let cmd = CmdVel {
                            agent,
                            seq: m.seq,
                            stamp_ns: m.stamp_ns,
                            vel: [0.0; 3],
                            flags: 0,
                        };
                        let _ = p.put(encode(&cmd)).wait();
                    }
                })
                .await
                .map_err(err("subscribe"))?;
            let _token = session
                .liveliness()
                .declare_token(keys.alive(agent))
                .await
                .map_err(err("liveliness token"))?;
            skein_bus::shutdown_signal().await;
        }
        Mode::Ping {
            publ,
            sub,
            agent,
            neighbors,
            samples,
            warmup,
            gap_ms,
        } => {
            let s = session
                .declare_subscriber(sub)
                .with(zenoh::handlers::RingChannel::new(16))
                .await
                .map_err(err("subscribe"))?;
            let p = skein_bus::command_publisher(&session, publ, true)
                .await
                .map_err(err("publisher"))?;
            // Wait until the other side is subscribed.
            let t0 = Instant::now();
            while !p.matching_status().await.map(|m| m.matching()).unwrap_or(false) {
                if t0.elapsed() > Duration::from_secs(30) {
                    anyhow::bail!("nobody subscribed to the ping key within 30 s");
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
            let mut rtts_ns: Vec<u64> = Vec::with_capacity(samples);
            let mut lost = 0u64;
            let gap = Duration::from_secs_f64(gap_ms.max(0.0) / 1000.0);
            let rel = |k: usize| [1.0 + k as f64 * 0.3, 0.5 - k as f64 * 0.2, 0.1 * k as f64];
            for seq in 1..=(warmup + samples) as u64 {
                let msg = Sensing {
                    directive: Default::default(),
                    agent,
                    seq,
                    stamp_ns: seq * 10_000_000,
                    neighbors: neighbors
                        .iter()
                        .enumerate()
                        .map(|(k, &id)| Measurement { id, rel: rel(k) })
                        .collect(),
                };
                let bytes = encode(&msg);
                let sent = Instant::now();
                p.put(bytes).await.map_err(err("put"))?;
                let deadline = sent + Duration::from_millis(500);
                let got = loop {
                    let left = deadline.saturating_duration_since(Instant::now());
                    match tokio::time::timeout(left, s.recv_async()).await {
                        Ok(Ok(sample)) => {
                            let b = sample.payload().to_bytes();
                            if answers(&b, seq) {
                                break Some(sent.elapsed());
                            }
                        }
                        Ok(Err(e)) => anyhow::bail!("subscriber closed: {e}"),
                        Err(_) => break None,
                    }
                };
                match got {
                    Some(d) if seq as usize > warmup => rtts_ns.push(d.as_nanos() as u64),
                    Some(_) => {}
                    None => lost += 1,
                }
                if !gap.is_zero() {
                    tokio::time::sleep(gap).await;
                }
            }
            // Raw samples: `skein bench` interleaves several runs and pools them.
            let out = serde_json::json!({
                "lost": lost,
                "rtt_ns": rtts_ns,
                "request_bytes": encode(&Sensing {
                    directive: Default::default(),
                    agent,
                    seq: 1,
                    stamp_ns: 1,
                    neighbors: neighbors.iter().map(|&id| Measurement { id, rel: [0.5; 3] }).collect(),
                }).len(),
            });
            println!("{out}");
        }
    }
    let _ = session.close().await;
    Ok(())
}

/// Whether a payload answers round trip `seq`: the echoed `Sensing`, or the agent's
/// command for it (not a stale-watchdog command).
fn answers(bytes: &[u8], seq: u64) -> bool {
    let cmd = decode::<CmdVel>(bytes).is_ok_and(|c| c.seq == seq && c.flags & cmd_flags::STALE == 0);
    cmd || decode::<Sensing>(bytes).is_ok_and(|s| s.seq == seq)
}
