//! The radio side's I/O: opening a vehicle's link and sending a radio's broadcasts.
//!
//! - `radio://` and `usb://` links are `crazyflie-link`'s own.
//! - `udp://HOST:PORT` is [`UdpLink`], in the style of CrazySim's SITL: one datagram is a
//!   CRTP header byte followed by the packet's data, a lone `0xF3` says hello and a lone
//!   `0xF4` goodbye. It sits behind `crazyflie-link`'s public `ConnectionTrait`, so
//!   `crazyflie-lib` runs on it unchanged, and so does the bridge against CrazySim or
//!   Skein's fake firmware.
//! - Broadcasts (packed poses, the e-stop) go without acknowledgement to the radio's
//!   broadcast address on its channel, or as datagrams to UDP addresses.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crazyflie_link::crazyradio::{Channel, SharedCrazyradio};
use crazyflie_link::{
    Connection, ConnectionStatus, ConnectionTrait, LinkContext, Packet, RadioLinkStatistics,
};
use tokio::net::UdpSocket;
use tokio::sync::Notify;

use crate::config::{Broadcast, LinkUri};

/// CrazySim's hello and goodbye datagrams.
pub const UDP_HELLO: u8 = 0xF3;
pub const UDP_GOODBYE: u8 = 0xF4;

/// The address every Crazyflie on a channel listens to for broadcasts (Crazyswarm's).
pub const BROADCAST_ADDRESS: [u8; 5] = [0xFF, 0xE7, 0xE7, 0xE7, 0xE7];

/// A CRTP link over UDP (see the module documentation).
pub struct UdpLink {
    socket: UdpSocket,
    peer: SocketAddr,
    closed: AtomicBool,
    close_reason: std::sync::Mutex<String>,
    on_close: Notify,
    /// Datagrams sent and received, for the bridge's own counts.
    pub sent: AtomicU64,
    pub received: AtomicU64,
}

impl UdpLink {
    pub async fn open(peer: SocketAddr) -> std::io::Result<UdpLink> {
        let bind: SocketAddr = if peer.is_ipv4() {
            "0.0.0.0:0".parse().expect("literal address")
        } else {
            "[::]:0".parse().expect("literal address")
        };
        let socket = UdpSocket::bind(bind).await?;
        socket.connect(peer).await?;
        socket.send(&[UDP_HELLO]).await?;
        Ok(UdpLink {
            socket,
            peer,
            closed: AtomicBool::new(false),
            close_reason: std::sync::Mutex::new(String::new()),
            on_close: Notify::new(),
            sent: AtomicU64::new(0),
            received: AtomicU64::new(0),
        })
    }

    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    fn mark_closed(&self, reason: &str) {
        if !self.closed.swap(true, Ordering::SeqCst) {
            *self.close_reason.lock().unwrap_or_else(|e| e.into_inner()) = reason.to_owned();
        }
        self.on_close.notify_waiters();
    }
}

#[async_trait::async_trait]
impl ConnectionTrait for UdpLink {
    async fn wait_close(&self) -> String {
        while !self.closed.load(Ordering::SeqCst) {
            let notified = self.on_close.notified();
            if self.closed.load(Ordering::SeqCst) {
                break;
            }
            notified.await;
        }
        self.close_reason
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    async fn close(&self) {
        if !self.closed.load(Ordering::SeqCst) {
            let _ = self.socket.send(&[UDP_GOODBYE]).await;
        }
        self.mark_closed("closed by the bridge");
    }

    async fn status(&self) -> ConnectionStatus {
        if self.closed.load(Ordering::SeqCst) {
            ConnectionStatus::Disconnected(
                self.close_reason
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .clone(),
            )
        } else {
            ConnectionStatus::Connected
        }
    }

    async fn wait_disconnect(&self) {
        self.wait_close().await;
    }

    async fn send_packet(&self, packet: Packet) -> Result<(), crazyflie_link::Error> {
        if self.closed.load(Ordering::SeqCst) {
            return Err(crazyflie_link::Error::Timeout);
        }
        let bytes: Vec<u8> = packet.into();
        // A refused datagram (nobody listens on the port) is the peer's problem, as a lost
        // radio packet would be: the bridge notices through its pings, not here.
        let _ = self.socket.send(&bytes).await;
        self.sent.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    async fn recv_packet(&self) -> Result<Packet, crazyflie_link::Error> {
        let mut buf = [0u8; 64];
        loop {
            if self.closed.load(Ordering::SeqCst) {
                return Err(crazyflie_link::Error::Timeout);
            }
            match self.socket.recv(&mut buf).await {
                // An empty datagram has no header; `Packet::from` would panic on it.
                Ok(0) => continue,
                Ok(n) => {
                    self.received.fetch_add(1, Ordering::Relaxed);
                    return Ok(Packet::from(buf[..n].to_vec()));
                }
                // Connection refused (ICMP) while the peer is away: keep listening, but do
                // not spin.
                Err(_) => tokio::time::sleep(Duration::from_millis(10)).await,
            }
        }
    }

    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        // UDP has no acknowledgements to count: no link quality to report.
        None
    }
}

/// Open a vehicle's link.
pub async fn open(ctx: &LinkContext, uri: &LinkUri) -> anyhow::Result<Connection> {
    match uri {
        LinkUri::Radio { uri, .. } | LinkUri::Other(uri) => ctx
            .open_link(uri)
            .await
            .map_err(|e| anyhow::anyhow!("opening {uri}: {e}")),
        LinkUri::Udp(peer) => Ok(Connection::new(Box::new(
            UdpLink::open(*peer)
                .await
                .map_err(|e| anyhow::anyhow!("opening udp://{peer}: {e}"))?,
        ))),
    }
}

/// Where one radio's broadcasts go, opened.
pub enum Broadcaster {
    Radio {
        radio: SharedCrazyradio,
        channel: Channel,
    },
    Udp {
        socket: UdpSocket,
        targets: Vec<SocketAddr>,
    },
}

impl Broadcaster {
    pub async fn open(ctx: &LinkContext, b: &Broadcast) -> anyhow::Result<Broadcaster> {
        match b {
            Broadcast::Radio { nth, channel } => Ok(Broadcaster::Radio {
                radio: ctx
                    .get_radio(*nth)
                    .await
                    .map_err(|e| anyhow::anyhow!("opening Crazyradio {nth} for broadcasts: {e}"))?,
                channel: Channel::from_number(*channel)
                    .map_err(|e| anyhow::anyhow!("radio channel {channel}: {e:?}"))?,
            }),
            Broadcast::Udp(targets) => Ok(Broadcaster::Udp {
                socket: UdpSocket::bind("0.0.0.0:0").await?,
                targets: targets.clone(),
            }),
        }
    }

    /// Send one broadcast packet; an error means the dongle is gone.
    pub async fn send(&mut self, p: &Packet) -> anyhow::Result<()> {
        let bytes: Vec<u8> = p.clone().into();
        match self {
            Broadcaster::Radio { radio, channel } => radio
                .send_packet_no_ack_async(*channel, BROADCAST_ADDRESS, bytes)
                .await
                .map_err(|e| anyhow::anyhow!("broadcast: {e:?}")),
            Broadcaster::Udp { socket, targets } => {
                for t in targets.iter() {
                    // As on the radio, nobody listening is not an error of the sender.
                    let _ = socket.send_to(&bytes, t).await;
                }
                Ok(())
            }
        }
    }
}

/// Shared counters of a link task, read by the telemetry.
#[derive(Debug, Default)]
pub struct LinkCounters {
    pub errors: AtomicU64,
}

pub type SharedCounters = Arc<LinkCounters>;
