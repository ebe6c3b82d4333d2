//! The agent process: one Zenoh client that subscribes to its own sensing key only and
//! publishes on its own command key only.

use std::time::{Duration, Instant};

use anyhow::Context;
use skein_bus::zenoh;
use skein_protocol::{cmd_flags, encode, AgentStatus, CmdVel, Keys};
use zenoh::qos::{CongestionControl, Priority};

use crate::control::Controller;
use crate::gridlock::BlockedWatch;
use crate::intake::{Accepted, Intake};

pub struct AgentNode {
    pub id: u32,
    pub controller: Controller,
    /// Measurements older than this make the agent command zero velocity.
    pub stale_after: Duration,
    /// Report this agent as gridlocked after avoidance held it still this long (s).
    pub gridlock_after_s: f64,
    pub bus: skein_bus::BusArgs,
}

/// How often counters go out on the status key.
const STATUS_PERIOD: Duration = Duration::from_secs(1);

impl AgentNode {
    pub async fn run(self) -> anyhow::Result<()> {
        let keys = Keys::new(&self.bus.swarm)?;
        let session = self.bus.open().await?;
        // A small ring: if this process falls behind, old measurements are overwritten
        // rather than blocking the session (zenoh's default FIFO would block).
        let sub = session
            .declare_subscriber(keys.sensing(self.id))
            .with(zenoh::handlers::RingChannel::new(4))
            .await
            .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
        // A late command is worse than a lost one: drop under congestion, never block.
        let express = std::env::var("SKEIN_AGENT_CMD_EXPRESS").is_ok_and(|v| v == "1");
        let publisher = session
            .declare_publisher(keys.cmd_vel(self.id))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(express)
            .await
            .map_err(|e| anyhow::anyhow!("declare publisher: {e}"))?;
        let status_pub = session
            .declare_publisher(keys.status(self.id))
            .await
            .map_err(|e| anyhow::anyhow!("declare status publisher: {e}"))?;
        let _token = session
            .liveliness()
            .declare_token(keys.alive(self.id))
            .await
            .map_err(|e| anyhow::anyhow!("liveliness token: {e}"))?;
        tracing::info!(
            agent = self.id,
            neighbors = self.controller.neighbor_count(),
            avoidance = ?self.controller.avoidance(),
            key = %keys.sensing(self.id),
            "agent up"
        );

        let mut intake = Intake::new(self.id);
        let mut watch = BlockedWatch::new(self.gridlock_after_s);
        let mut watchdog = tokio::time::interval(self.stale_after / 2);
        watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last_status = Instant::now();
        let mut buf = Vec::with_capacity(64);
        let mut drop_log = DropLog::default();
        let shutdown = skein_bus::shutdown_signal();
        tokio::pin!(shutdown);

        loop {
            tokio::select! {
                sample = sub.recv_async() => {
                    let sample = sample.map_err(|e| anyhow::anyhow!("sensing subscriber closed: {e}"))?;
                    let bytes = sample.payload().to_bytes();
                    match intake.accept(&bytes, Instant::now(), &self.controller) {
                        Ok(Accepted::New(s)) => {
                            let cmd = self.controller.step(&s.neighbors);
                            if cmd.flags & cmd_flags::AVOIDING != 0 {
                                intake.counters.avoiding += 1;
                            }
                            if cmd.flags & cmd_flags::BLOCKED != 0 {
                                intake.counters.blocked += 1;
                            }
                            let law_speed = cmd.law[0].hypot(cmd.law[1]).hypot(cmd.law[2]);
                            if watch.update(s.stamp_ns, cmd.flags, law_speed) {
                                tracing::warn!(
                                    agent = self.id,
                                    t = s.stamp_ns as f64 * 1e-9,
                                    "gridlock: avoidance stopped this agent in most of the last {:.1} s while its law asks it to move",
                                    self.gridlock_after_s
                                );
                            }
                            intake.counters.blocked_for_s = watch.blocked_for_s(s.stamp_ns);
                            intake.counters.gridlocked = watch.gridlocked();
                            let msg = CmdVel { agent: self.id, seq: s.seq, stamp_ns: s.stamp_ns, vel: cmd.vel, flags: cmd.flags };
                            skein_protocol::codec::encode_into(&msg, &mut buf);
                            if let Err(e) = publisher.put(buf.as_slice()).await {
                                tracing::warn!("publish command: {e}");
                            }
                        }
                        // `buf` still holds the answer to that sequence number.
                        Ok(Accepted::Repeat) => {
                            if let Err(e) = publisher.put(buf.as_slice()).await {
                                tracing::warn!("publish command: {e}");
                            }
                        }
                        Err(d) => drop_log.log(self.id, &d.kind, &d.reason),
                    }
                }
                _ = watchdog.tick() => {
                    let fresh = intake.last_accept().is_some_and(|t| t.elapsed() <= self.stale_after);
                    if !fresh {
                        // Lost our sensing: the only safe command is "stay where you are".
                        intake.counters.stale_commands += 1;
                        let msg = CmdVel {
                            agent: self.id,
                            seq: intake.last_seq().unwrap_or(0),
                            stamp_ns: 0,
                            vel: [0.0; 3],
                            flags: cmd_flags::STALE,
                        };
                        if let Err(e) = publisher.put(encode(&msg)).await {
                            tracing::warn!("publish stale command: {e}");
                        }
                    }
                    if last_status.elapsed() >= STATUS_PERIOD {
                        last_status = Instant::now();
                        publish_status(&status_pub, &intake.counters).await;
                    }
                }
                _ = &mut shutdown => {
                    tracing::info!(agent = self.id, counters = ?intake.counters, "agent shutting down");
                    break;
                }
            }
        }
        // Leave a last, stopped command behind so the vehicle does not keep the old one.
        let stop = CmdVel {
            agent: self.id,
            seq: intake.last_seq().unwrap_or(0),
            stamp_ns: 0,
            vel: [0.0; 3],
            flags: cmd_flags::STALE,
        };
        let _ = publisher.put(encode(&stop)).await;
        publish_status(&status_pub, &intake.counters).await;
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("close: {e}"))
            .context("closing session")?;
        Ok(())
    }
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
        if *n <= 5 || *n % 1000 == 0 {
            tracing::warn!(agent, kind, count = *n, "dropped measurement: {reason}");
        }
    }
}
