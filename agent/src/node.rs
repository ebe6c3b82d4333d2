//! The agent process: one Zenoh client that subscribes to its own sensing key only and
//! publishes on its own command key only.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use skein_bus::zenoh;
use skein_protocol::{cmd_flags, encode, AgentStatus, CmdVel, Keys};
use zenoh::Wait;

use crate::core::{AgentCore, Reply};

pub struct AgentNode {
    pub core: AgentCore,
    /// Measurements older than this make the agent command zero velocity.
    pub stale_after: Duration,
    pub bus: skein_bus::BusArgs,
}

/// How often counters go out on the status key.
const STATUS_PERIOD: Duration = Duration::from_secs(1);

impl AgentNode {
    pub async fn run(self) -> anyhow::Result<()> {
        let id = self.core.id;
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open().await?;
        // Commands: drop rather than block, not express (see `command_publisher`).
        let express = skein_bus::command_express();
        let publisher = skein_bus::command_publisher(&session, keys.cmd_vel(id), express)
            .await
            .map_err(|e| anyhow::anyhow!("declare publisher: {e}"))?;
        // Express: a status is rare, and the last one (at shutdown) must leave before the
        // session closes rather than wait in a batch.
        let status_pub = session
            .declare_publisher(keys.status(id))
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("declare status publisher: {e}"))?;

        // The control step runs in the subscriber's callback, on zenoh's receive thread:
        // measurement in, command out, with no hand-over to another thread in between
        // (`skein bench` counts the hops; see BENCHMARKS.md). The callback only decodes,
        // computes and enqueues the command, so it never holds the receive path for long,
        // and nothing queues up behind a slow agent: each measurement is answered or
        // dropped as it comes, the latest always wins.
        let neighbor_count = self.core.controller().neighbor_count();
        let avoidance = *self.core.controller().avoidance();
        let shared = Arc::new(Mutex::new(Loop {
            core: self.core,
            buf: Vec::with_capacity(64),
            drop_log: DropLog::default(),
            stopped: false,
        }));
        let cb_shared = shared.clone();
        let _sub = session
            .declare_subscriber(keys.sensing(id))
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let mut st = cb_shared.lock().unwrap_or_else(|e| e.into_inner());
                let st = &mut *st;
                if st.stopped {
                    return;
                }
                match st.core.on_measurement(&bytes, Instant::now()) {
                    Ok(Reply::Command(msg)) => {
                        skein_protocol::codec::encode_into(&msg, &mut st.buf);
                        if let Err(e) = publisher.put(st.buf.as_slice()).wait() {
                            tracing::warn!("publish command: {e}");
                        }
                    }
                    // `buf` still holds the answer to that sequence number.
                    Ok(Reply::Repeat) => {
                        if let Err(e) = publisher.put(st.buf.as_slice()).wait() {
                            tracing::warn!("publish command: {e}");
                        }
                    }
                    Err(d) => st.drop_log.log(id, d.kind, &d.reason),
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
        // Stale and stop commands go out on a second publisher of the same key, so the
        // callback owns the first one outright.
        let stale_pub = skein_bus::command_publisher(&session, keys.cmd_vel(id), express)
            .await
            .map_err(|e| anyhow::anyhow!("declare publisher: {e}"))?;
        let _token = session
            .liveliness()
            .declare_token(keys.alive(id))
            .await
            .map_err(|e| anyhow::anyhow!("liveliness token: {e}"))?;
        tracing::info!(
            agent = id,
            neighbors = neighbor_count,
            avoidance = ?avoidance,
            key = %keys.sensing(id),
            "agent up"
        );

        let mut watchdog = tokio::time::interval(self.stale_after / 2);
        watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        // A first status right away, so observers see every agent's counters from the start
        // even if the mission is over before the first period.
        let first = shared.lock().unwrap_or_else(|e| e.into_inner()).core.counters();
        publish_status(&status_pub, &first).await;
        let mut last_status = Instant::now();
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);
        let lock = || shared.lock().unwrap_or_else(|e| e.into_inner());

        loop {
            tokio::select! {
                _ = watchdog.tick() => {
                    let (fresh, seq) = {
                        let st = lock();
                        let intake = st.core.intake();
                        (intake.last_accept().is_some_and(|t| t.elapsed() <= self.stale_after), intake.last_seq())
                    };
                    if !fresh {
                        // Lost our sensing: the only safe command is "stay where you are".
                        lock().core.counters_mut().stale_commands += 1;
                        let msg = CmdVel {
                            agent: id,
                            seq: seq.unwrap_or(0),
                            stamp_ns: 0,
                            vel: [0.0; 3],
                            flags: cmd_flags::STALE,
                        };
                        if let Err(e) = stale_pub.put(encode(&msg)).await {
                            tracing::warn!("publish stale command: {e}");
                        }
                    }
                    if last_status.elapsed() >= STATUS_PERIOD {
                        last_status = Instant::now();
                        let counters = lock().core.counters();
                        publish_status(&status_pub, &counters).await;
                    }
                }
                _ = &mut shutdown => {
                    tracing::info!(agent = id, counters = ?lock().core.counters(), "agent shutting down");
                    break;
                }
            }
        }
        // No more commands from the callback (it checks `stopped` under the same lock it
        // publishes under), then a last, stopped command, so the vehicle does not keep the
        // old one.
        let (seq, counters) = {
            let mut st = lock();
            st.stopped = true;
            (st.core.intake().last_seq(), st.core.counters())
        };
        drop(_sub);
        let stop = CmdVel {
            agent: id,
            seq: seq.unwrap_or(0),
            stamp_ns: 0,
            vel: [0.0; 3],
            flags: cmd_flags::STALE,
        };
        let _ = stale_pub.put(encode(&stop)).await;
        publish_status(&status_pub, &counters).await;
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("close: {e}"))
            .context("closing session")?;
        Ok(())
    }
}

/// What the subscriber callback owns between measurements.
struct Loop {
    core: AgentCore,
    /// The last command sent, encoded (re-sent as is for a repeated sequence number).
    buf: Vec<u8>,
    drop_log: DropLog,
    /// Set at shutdown, under the lock, before the final stop command: no callback can
    /// publish after it.
    stopped: bool,
}

async fn publish_status(publisher: &zenoh::pubsub::Publisher<'_>, status: &AgentStatus) {
    if let Err(e) = publisher.put(encode(status)).await {
        tracing::debug!("publish status: {e}");
    }
}

/// Logs the first few drops of each kind, then one in a thousand, so a flood of garbage
/// cannot flood the log too.
#[derive(Default)]
struct DropLog {
    counts: std::collections::BTreeMap<String, u64>,
}

impl DropLog {
    fn log(&mut self, agent: u32, kind: &str, reason: &str) {
        let n = self.counts.entry(kind.to_owned()).or_insert(0);
        *n += 1;
        if *n <= 5 || n.is_multiple_of(1000) {
            tracing::warn!(agent, kind, count = *n, "dropped measurement: {reason}");
        }
    }
}
