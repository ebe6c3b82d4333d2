//! The bridge process (`skein-qtm`): QTM's real-time server in over TCP, [`MocapFrame`]s
//! out on Zenoh.
//!
//! One thread owns the TCP connection: connect (bounded), wait for QTM's welcome, ask for
//! protocol 1.25, read the 6D bodies' names (`GetParameters 6D`), then `StreamFrames
//! AllFrames 6D` and publish each data packet's 6D component as it comes (congestion
//! control *drop*). A closed connection, a stream out of step, or no frame for `silence`:
//! connect again, counters carried over. The counters go out as JSON on `mocap/status`
//! about once a period and into the log at exit.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use serde_json::json;
use skein_protocol::{encode, Keys};
use zenoh::pubsub::Publisher;
use zenoh::Wait;

use super::wire::{self, Framer, Packet};
use super::{frame, Counters};
use crate::map::{LogGate, UpAxis};
use skein_bus::zenoh;

const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
const RECONNECT_PAUSE: Duration = Duration::from_secs(1);
const POLL: Duration = Duration::from_millis(50);

#[derive(Debug, Clone)]
pub struct Settings {
    /// QTM's little-endian real-time port.
    pub server: SocketAddr,
    pub up: UpAxis,
    /// No frame for this long: connect again.
    pub silence: Duration,
    pub status_period: Duration,
}

/// `HOST[:PORT]` with an IPv4 host; the port defaults to QTM's 22223.
pub fn parse_server(s: &str) -> Result<SocketAddr, String> {
    if let Ok(a) = s.parse::<std::net::SocketAddrV4>() {
        return Ok(a.into());
    }
    s.parse::<std::net::Ipv4Addr>()
        .map(|ip| SocketAddr::from((ip, wire::PORT)))
        .map_err(|_| {
            format!(
                "{s:?}: expected an IPv4 address, optionally with :PORT (default {})",
                wire::PORT
            )
        })
}

/// Run until SIGTERM or Ctrl-C; returns the counters.
pub async fn run(settings: Settings, bus: skein_bus::BusArgs) -> anyhow::Result<Counters> {
    let keys = Keys::new(&bus.swarm)?;
    let session = bus.open().await?;
    let (frames, status) = crate::node::publishers(&session, &keys).await?;
    tracing::info!(server = %settings.server, up = ?settings.up, key = %keys.mocap_frame(), "QTM bridge up");
    let stop = Arc::new(AtomicBool::new(false));
    let halt = stop.clone();
    let worker = std::thread::Builder::new()
        .name("qtm".into())
        .spawn(move || {
            let c = qtm_loop(&settings, &halt, &frames, &status);
            (c, status)
        })
        .map_err(|e| anyhow!("start the QTM thread: {e}"))?;
    skein_bus::shutdown_signal().await;
    tracing::info!("shutting down");
    stop.store(true, Ordering::Relaxed);
    let (counters, status) = tokio::task::spawn_blocking(move || worker.join())
        .await
        .map_err(|e| anyhow!("{e}"))?
        .map_err(|_| anyhow!("the QTM thread panicked"))?;
    let _ = status
        .put(serde_json::to_vec(&json!({ "connected": false, "counters": counters })).unwrap_or_default())
        .await;
    tracing::info!(?counters, "QTM bridge counters at exit");
    let _ = session.close().await;
    Ok(counters)
}

fn qtm_loop(s: &Settings, stop: &AtomicBool, frames: &Publisher<'_>, status: &Publisher<'_>) -> Counters {
    let mut c = Counters::default();
    let mut connect_log = LogGate::default();
    let mut gates = (LogGate::default(), LogGate::default());
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = session(s, stop, frames, status, &mut c, &mut gates) {
            if connect_log.should_log() {
                tracing::warn!(server = %s.server, attempt = connect_log.count(), "QTM: {e:#}");
            }
            let until = Instant::now() + RECONNECT_PAUSE;
            while Instant::now() < until && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(POLL);
            }
        }
    }
    c
}

/// Packets off a connection, with a deadline for the next one.
struct Conn {
    stream: TcpStream,
    framer: Framer,
    buf: Vec<u8>,
}

impl Conn {
    /// The next packet, or `Ok(None)` if none came within `POLL`.
    fn poll(&mut self) -> anyhow::Result<Option<Packet>> {
        if let Some(p) = self.framer.next_packet().map_err(|e| anyhow!(e))? {
            return Ok(Some(p));
        }
        match self.stream.read(&mut self.buf) {
            Ok(0) => bail!("QTM closed the connection"),
            Ok(n) => self.framer.push(&self.buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => bail!("read: {e}"),
        }
        self.framer.next_packet().map_err(|e| anyhow!(e))
    }

    /// Wait (up to the handshake limit) for a packet of `kind`; an error packet instead
    /// is QTM refusing the command.
    fn expect(&mut self, kind: u32, what: &str) -> anyhow::Result<String> {
        let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
        while Instant::now() < deadline {
            match self.poll()? {
                Some(p) if p.kind == kind => return Ok(p.text()),
                Some(p) if p.kind == wire::ERROR => bail!("QTM refused {what}: {}", p.text()),
                _ => {}
            }
        }
        bail!("no answer to {what} within {HANDSHAKE_TIMEOUT:?}")
    }

    fn send(&mut self, cmd: &str) -> anyhow::Result<()> {
        self.stream
            .write_all(&wire::text_packet(wire::COMMAND, cmd))
            .map_err(|e| anyhow!("send {cmd:?}: {e}"))
    }
}

fn session(
    s: &Settings,
    stop: &AtomicBool,
    frames: &Publisher<'_>,
    status: &Publisher<'_>,
    c: &mut Counters,
    (malformed_log, error_log): &mut (LogGate, LogGate),
) -> anyhow::Result<()> {
    let stream =
        TcpStream::connect_timeout(&s.server, HANDSHAKE_TIMEOUT).map_err(|e| anyhow!("connect: {e}"))?;
    stream.set_read_timeout(Some(POLL))?;
    let _ = stream.set_nodelay(true);
    let mut conn = Conn {
        stream,
        framer: Framer::default(),
        buf: vec![0u8; 64 * 1024],
    };
    let welcome = conn.expect(wire::COMMAND, "the connection (QTM's welcome)")?;
    if welcome != wire::WELCOME {
        bail!("not QTM's welcome: {welcome:?}");
    }
    conn.send(&format!("Version {}", wire::VERSION))?;
    let v = conn.expect(wire::COMMAND, "Version")?;
    if !v.starts_with("Version set to") {
        bail!("QTM answered {v:?} to Version {}", wire::VERSION);
    }
    conn.send("GetParameters 6D")?;
    let xml = conn.expect(wire::XML, "GetParameters 6D")?;
    let names = wire::body_names(&xml).map_err(|e| anyhow!("QTM's 6D parameters: {e}"))?;
    conn.send("StreamFrames AllFrames 6D")?;
    c.connects += 1;
    tracing::info!(server = %s.server, bodies = ?names, "connected to QTM, streaming 6D");
    let publish_status = |c: &Counters, connected: bool| {
        let doc = json!({
            "server": s.server.to_string(),
            "connected": connected,
            "protocol": wire::VERSION,
            "up_axis": s.up,
            "bodies": names,
            "counters": c,
        });
        let _ = status.put(serde_json::to_vec(&doc).unwrap_or_default()).wait();
    };
    let mut last_frame = Instant::now();
    let mut last_status: Option<Instant> = None;
    loop {
        if stop.load(Ordering::Relaxed) {
            let _ = conn.send("StreamFrames Stop");
            return Ok(());
        }
        if last_status.is_none_or(|t| t.elapsed() >= s.status_period) {
            publish_status(c, true);
            last_status = Some(Instant::now());
        }
        if last_frame.elapsed() > s.silence {
            publish_status(c, false);
            bail!("no frame for {:?}: connecting again", s.silence);
        }
        let p = match conn.poll() {
            Ok(Some(p)) => p,
            Ok(None) => continue,
            Err(e) => {
                c.malformed += 1;
                publish_status(c, false);
                return Err(e);
            }
        };
        c.packets += 1;
        match p.kind {
            wire::DATA => match wire::decode_6d(&p.payload) {
                Ok(Some(f)) => {
                    last_frame = Instant::now();
                    let m = frame(&f, &names, s.up, c);
                    if frames.put(encode(&m)).wait().is_ok() {
                        c.published += 1;
                    }
                }
                Ok(None) => c.no_6d += 1,
                Err(e) => {
                    c.malformed += 1;
                    if malformed_log.should_log() {
                        tracing::warn!(count = malformed_log.count(), "dropped a data packet: {e}");
                    }
                }
            },
            wire::ERROR => {
                c.errors += 1;
                if error_log.should_log() {
                    tracing::warn!(count = error_log.count(), "QTM: {}", p.text());
                }
            }
            wire::EVENT | wire::NO_MORE_DATA | wire::COMMAND | wire::XML => {
                tracing::debug!(kind = p.kind, "ignored a QTM packet")
            }
            other => tracing::debug!(kind = other, "ignored a QTM packet of unknown type"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn server_addresses_default_to_qtms_port() {
        assert_eq!(parse_server("10.0.0.5"), Ok("10.0.0.5:22223".parse().unwrap()));
        assert_eq!(
            parse_server("127.0.0.1:4000"),
            Ok("127.0.0.1:4000".parse().unwrap())
        );
        assert!(parse_server("qtm.local").is_err());
    }
}
