//! `skein-mocap`: the mocap bridge for real motion capture (issue 16). OptiTrack NatNet
//! first: `skein-natnet` connects to Motive, decodes its frames with the `natnet` crate and
//! publishes the same [`MocapFrame`](skein_protocol::MocapFrame) the simulator's fake Vicon
//! publishes, on the same key, so `skein-sensing` runs unchanged.
//!
//! - [`map`]: the pure part, datagram in, frame out: Motive's Y-up axes to Skein's Z up,
//!   quaternion order, occlusion, names, frame number, timestamp, latency, and the
//!   counters of everything left out.
//! - [`node`]: the process around it: NatNet's command handshake and keepalives, unicast
//!   or multicast data, reconnection, Zenoh out through `skein-bus`.
//! - [`qtm`]: Qualisys QTM's real-time protocol, the second vendor (`skein-qtm`).
//! - [`recording`]: `--record` and `--replay`, a session's datagrams kept as received.
//! - [`fake`]: test support, a fake Motive on loopback built on the `natnet` crate's own
//!   encoders.

pub mod fake;
pub mod map;
pub mod node;
pub mod qtm;
pub mod recording;

/// The NatNet crate the bridge is built on, for its users (tests, emitters).
pub use natnet;

/// A bridge process's main after its arguments are checked: zenoh's client thread layout,
/// a one-worker runtime, `bridge` until it ends; exit 1 with one line on an error.
pub fn run_bridge<T>(
    name: &str,
    bridge: impl std::future::Future<Output = anyhow::Result<T>>,
) -> std::process::ExitCode {
    skein_bus::use_zenoh_threads(skein_bus::Threads::Client);
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("{name}: cannot start runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match rt.block_on(bridge) {
        Ok(_) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The stream timing both bridges take: `--silence-s` and `--status-period-s`.
#[derive(Debug, Clone, clap::Args)]
pub struct StreamTiming {
    /// Seconds without a frame before connecting again.
    #[arg(long, default_value_t = 2.0)]
    pub silence_s: f64,
    /// Seconds between status messages (mocap/status, JSON counters).
    #[arg(long, default_value_t = 1.0)]
    pub status_period_s: f64,
}

impl StreamTiming {
    /// (silence, status period), each checked to be 0.01..=3600 s; the error names the flag.
    pub fn durations(&self) -> Result<(std::time::Duration, std::time::Duration), String> {
        for (what, v) in [
            ("--silence-s", self.silence_s),
            ("--status-period-s", self.status_period_s),
        ] {
            if !(v.is_finite() && (0.01..=3600.0).contains(&v)) {
                return Err(format!("{what} {v}: expected 0.01..=3600 seconds"));
            }
        }
        Ok((
            std::time::Duration::from_secs_f64(self.silence_s),
            std::time::Duration::from_secs_f64(self.status_period_s),
        ))
    }
}
