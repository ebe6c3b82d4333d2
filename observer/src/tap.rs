//! Listening to a swarm without ever holding it up.
//!
//! Zenoh runs subscriber callbacks on the session's receive path: a callback that blocks
//! (zenoh's default FIFO handler blocks when its 256 slots are full) stops the observer
//! reading its link, the router's queue towards the observer fills, and messages published
//! with `CongestionControl::Block` (lock-step measurements) would then wait in the router.
//! So the callbacks here only copy the payload into a bounded queue with `try_send` and, if
//! the recorder has fallen behind, drop the sample and count it. Recording may lose samples;
//! the control loop never waits for it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::SystemTime;

use anyhow::anyhow;
use skein_bus::zenoh;
use skein_protocol::Keys;
use zenoh::sample::SampleKind;

/// One thing heard on the bus, stamped with the wall-clock time it arrived.
#[derive(Debug, Clone)]
pub enum Heard {
    /// A put on some key under the swarm's prefix: the raw payload.
    Put {
        key: String,
        payload: Vec<u8>,
        recv_ns: u64,
    },
    /// A liveliness token appeared (`alive`) or went away.
    Alive { key: String, alive: bool, recv_ns: u64 },
}

/// Default queue length: a 60 s lock-step mission of 5 agents is about 60k samples, so the
/// recorder, running at a lower priority than the control path, can fall a whole mission
/// behind and still catch up; in real time it is about 40 minutes of a 5-agent swarm
/// (at most a few hundred bytes a sample: tens of MB if ever full).
pub const DEFAULT_QUEUE: usize = 1 << 17;

/// The live subscriptions; dropping the tap undeclares them.
pub struct Tap {
    dropped: Arc<AtomicU64>,
    _puts: zenoh::pubsub::Subscriber<()>,
    _alive: zenoh::pubsub::Subscriber<()>,
}

pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

fn offer(tx: &SyncSender<Heard>, dropped: &AtomicU64, h: Heard) {
    match tx.try_send(h) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Tap {
    /// Subscribe to every key of the swarm (`skein/v1/<swarm>/**`) and to every liveliness
    /// token under it. What is heard comes out of the returned receiver.
    pub async fn open(
        session: &zenoh::Session,
        keys: &Keys,
        queue: usize,
    ) -> anyhow::Result<(Tap, Receiver<Heard>)> {
        let (tx, rx) = sync_channel(queue.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        let (ptx, pdrop) = (tx.clone(), dropped.clone());
        let puts = session
            .declare_subscriber(keys.all())
            .callback(move |s| {
                if s.kind() != SampleKind::Put {
                    return;
                }
                let h = Heard::Put {
                    key: s.key_expr().as_str().to_owned(),
                    payload: s.payload().to_bytes().into_owned(),
                    recv_ns: now_ns(),
                };
                offer(&ptx, &pdrop, h);
            })
            .await
            .map_err(|e| anyhow!("subscribe to {}: {e}", keys.all()))?;
        let (ltx, ldrop) = (tx, dropped.clone());
        let alive = session
            .liveliness()
            .declare_subscriber(format!("{}/alive/**", keys.prefix()))
            .history(true)
            .callback(move |s| {
                let h = Heard::Alive {
                    key: s.key_expr().as_str().to_owned(),
                    alive: s.kind() == SampleKind::Put,
                    recv_ns: now_ns(),
                };
                offer(&ltx, &ldrop, h);
            })
            .await
            .map_err(|e| anyhow!("subscribe to liveliness: {e}"))?;
        let tap = Tap {
            dropped,
            _puts: puts,
            _alive: alive,
        };
        Ok((tap, rx))
    }

    /// Samples dropped because the recorder had fallen behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}
