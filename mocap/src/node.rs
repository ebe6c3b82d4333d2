//! The bridge process (`skein-natnet`): Motive in over UDP, [`MocapFrame`]s out on Zenoh.
//!
//! - One thread owns the NatNet sockets (the `natnet` crate's clients are blocking std
//!   sockets). It connects to Motive's command port (NAT_CONNECT, bounded by a deadline),
//!   asks for the model definition (the rigid bodies' names), then receives frames: in
//!   unicast mode on the command socket, sending NAT_KEEPALIVE every 250 ms as the NatNet
//!   SDK's client does; in multicast mode on the group and data port SERVERINFO names.
//!   A body id with no name asks for the model definition again (at most once a second).
//!   No frame for `silence` and it connects again (Motive restarted or went away); the
//!   counters carry over.
//! - Each frame goes out on `mocap/frame` at once from that thread (congestion control
//!   *drop*: a late frame is worth less than the next one), the counters about once a
//!   period as JSON on `mocap/status`, and at exit in the log.
//! - Bad input never stops it: see [`crate::map`]. Datagrams from another host than the
//!   server are ignored and counted.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use natnet::command;
use natnet::net::{CommandClient, DataClient, RawCommandClient, MIN_DATA_BUFFER};
use serde_json::json;
use skein_bus::zenoh;
use skein_protocol::{encode, Keys};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use crate::map::{BadBody, Counters, LogGate, Mapper, Outcome, UpAxis};
use crate::recording::{self, Entry, Kind, Recorder};

/// Motive's default command port.
pub const COMMAND_PORT: u16 = 1510;
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
const KEEPALIVE_PERIOD: Duration = Duration::from_millis(250);
const RECONNECT_PAUSE: Duration = Duration::from_secs(1);
const MODELDEF_REFRESH: Duration = Duration::from_secs(1);
const POLL: Duration = Duration::from_millis(50);

#[derive(Debug, Clone)]
pub struct Settings {
    /// Motive's command address.
    pub server: SocketAddrV4,
    /// Local interface for the sockets (0.0.0.0: the system's choice).
    pub interface: Ipv4Addr,
    pub up: UpAxis,
    /// `--body ID=NAME`: names that win over Motive's.
    pub overrides: BTreeMap<i32, String>,
    /// No frame for this long: connect again.
    pub silence: Duration,
    pub status_period: Duration,
    /// `--record FILE`: keep every datagram from the server (see [`crate::recording`]).
    pub record: Option<std::path::PathBuf>,
    /// `--replay FILE`: no server; send a recording's datagrams through the same decoding
    /// at its pace times `speed`, then exit.
    pub replay: Option<Replay>,
}

/// A recording to replay, read and checked before anything connects.
#[derive(Debug, Clone)]
pub struct Replay {
    pub entries: Vec<Entry>,
    pub speed: f64,
}

impl Replay {
    pub fn load(path: &std::path::Path, speed: f64) -> Result<Replay, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let entries = recording::read(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Replay { entries, speed })
    }
}

/// `HOST[:PORT]` with an IPv4 host; the port defaults to Motive's 1510.
pub fn parse_server(s: &str) -> Result<SocketAddrV4, String> {
    if let Ok(a) = s.parse::<SocketAddrV4>() {
        return Ok(a);
    }
    s.parse::<Ipv4Addr>()
        .map(|ip| SocketAddrV4::new(ip, COMMAND_PORT))
        .map_err(|_| {
            format!("{s:?}: expected an IPv4 address, optionally with :PORT (default {COMMAND_PORT})")
        })
}

/// A mocap bridge's two publishers (every vendor's): frames at real-time priority, sent at
/// once and dropped rather than queued (a late frame is worth less than the next one),
/// and the JSON status.
pub async fn publishers(
    session: &zenoh::Session,
    keys: &Keys,
) -> anyhow::Result<(Publisher<'static>, Publisher<'static>)> {
    let frames = session
        .declare_publisher(keys.mocap_frame())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .await
        .map_err(|e| anyhow!("declare mocap publisher: {e}"))?;
    let status = session
        .declare_publisher(keys.mocap_status())
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| anyhow!("declare status publisher: {e}"))?;
    Ok((frames, status))
}

/// Run until SIGTERM or Ctrl-C; returns the counters.
pub async fn run(settings: Settings, bus: skein_bus::BusArgs) -> anyhow::Result<Counters> {
    let keys = Keys::new(&bus.swarm)?;
    let session = bus.open().await?;
    let (frames, status) = publishers(&session, &keys).await?;
    let recorder = match &settings.record {
        Some(p) => Some(Recorder::create(p).map_err(|e| anyhow!("--record {}: {e}", p.display()))?),
        None => None,
    };
    match &settings.replay {
        Some(r) => {
            tracing::info!(datagrams = r.entries.len(), speed = r.speed, up = ?settings.up, key = %keys.mocap_frame(), "NatNet bridge up, replaying a recording")
        }
        None => {
            tracing::info!(server = %settings.server, up = ?settings.up, key = %keys.mocap_frame(), "NatNet bridge up")
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let halt = stop.clone();
    let worker = std::thread::Builder::new()
        .name("natnet".into())
        .spawn(move || {
            let out = match &settings.replay {
                Some(r) => replay_loop(&settings, r, &halt, &frames, &status),
                None => natnet_loop(&settings, &halt, &frames, &status, recorder),
            };
            let _ = done_tx.send(());
            (out, status)
        })
        .map_err(|e| anyhow!("start the NatNet thread: {e}"))?;
    let shutdown = skein_bus::shutdown_signal();
    tokio::select! {
        _ = shutdown => tracing::info!("shutting down"),
        _ = done_rx => {}
    }
    stop.store(true, Ordering::Relaxed);
    let (counters, status) = tokio::task::spawn_blocking(move || worker.join())
        .await
        .map_err(|e| anyhow!("{e}"))?
        .map_err(|_| anyhow!("the NatNet thread panicked"))?;
    let _ = status
        .put(serde_json::to_vec(&json!({ "connected": false, "counters": counters })).unwrap_or_default())
        .await;
    tracing::info!(?counters, "NatNet bridge counters at exit");
    let _ = session.close().await;
    Ok(counters)
}

struct Gates {
    malformed: LogGate,
    bodies: LogGate,
    foreign: LogGate,
    connect: LogGate,
}

fn gates() -> Gates {
    Gates {
        malformed: LogGate::default(),
        bodies: LogGate::default(),
        foreign: LogGate::default(),
        connect: LogGate::default(),
    }
}

fn natnet_loop(
    s: &Settings,
    stop: &AtomicBool,
    frames: &Publisher<'_>,
    status: &Publisher<'_>,
    mut recorder: Option<Recorder>,
) -> Counters {
    let mut carry = Counters::default();
    let mut gates = gates();
    while !stop.load(Ordering::Relaxed) {
        let out = session(s, stop, frames, status, carry, &mut gates, &mut recorder);
        if let Some(r) = &mut recorder {
            if let Err(e) = r.flush() {
                tracing::warn!("--record: {e}");
            }
        }
        match out {
            Ok(c) | Err((c, _)) if stop.load(Ordering::Relaxed) => {
                carry = c;
                break;
            }
            Ok(c) => carry = c,
            Err((c, e)) => {
                carry = c;
                if gates.connect.should_log() {
                    tracing::warn!(server = %s.server, attempt = gates.connect.count(), "NatNet: {e:#}");
                }
                let until = Instant::now() + RECONNECT_PAUSE;
                while Instant::now() < until && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(POLL);
                }
            }
        }
    }
    if let Some(r) = &mut recorder {
        tracing::info!(lines = r.lines, "recording closed");
    }
    carry
}

/// Send a recording's datagrams through the same decoding and publishing as live ones, at
/// the recorded pace (times `speed`), with the recorded server's NatNet version and clock.
fn replay_loop(
    s: &Settings,
    r: &Replay,
    stop: &AtomicBool,
    frames: &Publisher<'_>,
    status: &Publisher<'_>,
) -> Counters {
    let mut gates = gates();
    let mut carry = Counters::default();
    let mut m: Option<Mapper> = None;
    let server = SocketAddr::V4(s.server);
    let start = Instant::now();
    let mut last_status: Option<Instant> = None;
    let mut inbox = Inbox {
        server_ip: server.ip(),
        frames,
        raw: None,
        recorder: &mut None,
        last_refresh: Instant::now(),
        last_frame: Instant::now(),
        gates: &mut gates,
    };
    for e in &r.entries {
        let due = start + Duration::from_secs_f64(e.t_us as f64 * 1e-6 / r.speed);
        loop {
            if stop.load(Ordering::Relaxed) {
                return m.map_or(carry, |m| m.counters);
            }
            let now = Instant::now();
            if now >= due {
                break;
            }
            std::thread::sleep((due - now).min(POLL));
        }
        match e.kind {
            Kind::ServerInfo => {
                let c = m.take().map_or(carry, |m| m.counters);
                carry = c;
                match natnet::ServerInfo::parse(&e.bytes)
                    .map_err(|e| e.to_string())
                    .and_then(|info| Mapper::for_server(s.up, &info, s.overrides.clone()))
                {
                    Ok(mut mapper) => {
                        mapper = mapper.with_counters(carry);
                        mapper.counters.connects += 1;
                        tracing::info!(natnet = %mapper.version(), "replay: the recorded server");
                        m = Some(mapper);
                    }
                    Err(err) => {
                        carry.malformed += 1;
                        tracing::warn!("replay: a recorded serverinfo does not decode ({err}); its datagrams are skipped");
                    }
                }
            }
            Kind::Datagram => match &mut m {
                Some(m) => inbox.take(m, &e.bytes, server),
                None => carry.malformed += 1,
            },
        }
        if last_status.is_none_or(|t| t.elapsed() >= s.status_period) {
            let counters = m.as_ref().map_or(carry, |m| m.counters);
            let _ = status
                .put(
                    serde_json::to_vec(&json!({ "replay": true, "connected": true, "counters": counters }))
                        .unwrap_or_default(),
                )
                .wait();
            last_status = Some(Instant::now());
        }
    }
    tracing::info!(datagrams = r.entries.len(), "replay finished");
    m.map_or(carry, |m| m.counters)
}

/// One connection to the server: until it falls silent (`Ok`) or fails (`Err`), or `stop`.
fn session(
    s: &Settings,
    stop: &AtomicBool,
    frames: &Publisher<'_>,
    status: &Publisher<'_>,
    carry: Counters,
    gates: &mut Gates,
    recorder: &mut Option<Recorder>,
) -> Result<Counters, (Counters, anyhow::Error)> {
    let fail = |e: anyhow::Error| (carry, e);
    let mut client = CommandClient::bind(s.interface, s.server).map_err(|e| fail(anyhow!("bind: {e}")))?;
    let info = client
        .connect_handshake(HANDSHAKE_TIMEOUT)
        .map_err(|e| fail(anyhow!("NAT_CONNECT: {e}")))?;
    let mut m = Mapper::for_server(s.up, &info, s.overrides.clone())
        .map_err(|e| fail(anyhow!(e)))?
        .with_counters(carry);
    m.counters.connects += 1;
    if let Some(r) = recorder {
        // The handshake's answer, re-encoded (the crate keeps only its decoded form).
        match info.to_datagram() {
            Ok(dg) => record(r, Kind::ServerInfo, &dg),
            Err(e) => tracing::warn!("--record: cannot encode the server's info: {e}"),
        }
    }
    let modeldef = command::request_modeldef().map_err(|e| fail(anyhow!("{e:?}")))?;
    match client.exchange(&modeldef, HANDSHAKE_TIMEOUT) {
        Ok(dg) => {
            if let Some(r) = recorder {
                record(r, Kind::Datagram, &dg);
            }
            m.datagram(&dg);
        }
        Err(e) => tracing::warn!("no model definition yet ({e}); names from --body only until one arrives"),
    }
    tracing::info!(
        app = %info.application_name,
        motive = %info.server_version,
        natnet = %info.protocol_version,
        clock_hz = info.high_res_clock_frequency,
        multicast = info.connection.multicast,
        bodies = ?m.names(),
        "connected to the NatNet server"
    );
    let raw = client.into_raw();
    let data = if info.connection.multicast {
        let d = DataClient::bind_multicast(s.interface, info.multicast_group(), info.connection.data_port)
            .map_err(|e| {
                (
                    m.counters,
                    anyhow!(
                        "join {}:{}: {e}",
                        info.multicast_group(),
                        info.connection.data_port
                    ),
                )
            })?;
        raw.set_nonblocking(true)
            .map_err(|e| (m.counters, anyhow!("{e}")))?;
        Some(d)
    } else {
        None
    };
    let mut buf = vec![0u8; MIN_DATA_BUFFER];
    let mut last_keepalive: Option<Instant> = None;
    let mut last_status: Option<Instant> = None;
    let mut inbox = Inbox {
        server_ip: IpAddr::V4(*s.server.ip()),
        frames,
        raw: Some(&raw),
        recorder,
        last_refresh: Instant::now(),
        last_frame: Instant::now(),
        gates,
    };
    let publish_status = |m: &Mapper, connected: bool| {
        let names: BTreeMap<String, String> =
            m.names().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        let doc = json!({
            "server": s.server.to_string(),
            "connected": connected,
            "natnet": m.version().to_string(),
            "up_axis": s.up,
            "bodies": names,
            "counters": m.counters,
        });
        let _ = status.put(serde_json::to_vec(&doc).unwrap_or_default()).wait();
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            let _ = raw.send(&command::disconnect_datagram());
            return Ok(m.counters);
        }
        if data.is_none() && last_keepalive.is_none_or(|t| t.elapsed() >= KEEPALIVE_PERIOD) {
            let _ = raw.send(&command::keepalive_datagram());
            last_keepalive = Some(Instant::now());
        }
        if last_status.is_none_or(|t| t.elapsed() >= s.status_period) {
            publish_status(&m, true);
            last_status = Some(Instant::now());
        }
        if inbox.last_frame.elapsed() > s.silence {
            let _ = raw.send(&command::disconnect_datagram());
            publish_status(&m, false);
            tracing::warn!(
                silent_s = s.silence.as_secs_f64(),
                "no frame from the server: connecting again"
            );
            return Ok(m.counters);
        }
        // Model definitions (multicast: the command socket, polled) and frames.
        if let Some(d) = &data {
            for _ in 0..16 {
                let Ok((n, from)) = raw.recv(&mut buf) else { break };
                inbox.take(&mut m, &buf[..n], from);
            }
            let _ = d.set_read_timeout(Some(POLL));
            if let Ok((n, from)) = d.recv(&mut buf) {
                inbox.take(&mut m, &buf[..n], from);
            }
        } else {
            let _ = raw.set_read_timeout(Some(POLL.min(KEEPALIVE_PERIOD)));
            if let Ok((n, from)) = raw.recv(&mut buf) {
                inbox.take(&mut m, &buf[..n], from);
            }
        }
    }
}

/// Where a session's datagrams go, and what taking them in keeps track of.
struct Inbox<'a, 'p> {
    server_ip: IpAddr,
    frames: &'a Publisher<'p>,
    /// The command socket, to ask for the model definition again (none in a replay).
    raw: Option<&'a RawCommandClient>,
    recorder: &'a mut Option<Recorder>,
    /// The last model-definition request (sent again at most every `MODELDEF_REFRESH`).
    last_refresh: Instant,
    /// The last frame taken in (silence means connecting again).
    last_frame: Instant,
    gates: &'a mut Gates,
}

impl Inbox<'_, '_> {
    /// One datagram from `from`: a frame is published, model definitions rename bodies,
    /// anything else is counted.
    fn take(&mut self, m: &mut Mapper, bytes: &[u8], from: SocketAddr) {
        let Inbox {
            server_ip,
            frames,
            raw,
            recorder,
            last_refresh,
            last_frame,
            gates,
        } = self;
        if from.ip() != *server_ip {
            m.counters.foreign += 1;
            if gates.foreign.should_log() {
                tracing::warn!(%from, count = gates.foreign.count(), "ignored a datagram from another host than the server");
            }
            return;
        }
        if let Some(r) = recorder {
            record(r, Kind::Datagram, bytes);
        }
        match m.datagram(bytes) {
            Outcome::Frame(f, bad) => {
                *last_frame = Instant::now();
                if frames.put(encode(&f)).wait().is_ok() {
                    m.counters.published += 1;
                }
                let mut unknown = false;
                for b in &bad {
                    unknown |= matches!(b, BadBody::Unknown(_));
                    if gates.bodies.should_log() {
                        tracing::warn!(
                            frame = f.frame_number,
                            count = gates.bodies.count(),
                            "left a body out: {b}"
                        );
                    }
                }
                if let (true, Some(raw)) = (unknown, raw) {
                    if last_refresh.elapsed() >= MODELDEF_REFRESH {
                        *last_refresh = Instant::now();
                        if let Ok(r) = command::request_modeldef() {
                            let _ = raw.send(r.as_bytes());
                        }
                    }
                }
            }
            Outcome::Names(n) => tracing::info!(bodies = ?m.names(), "model definition: {n} rigid bodies"),
            Outcome::Malformed(e) | Outcome::BadFrame(e) => {
                if gates.malformed.should_log() {
                    tracing::warn!(
                        count = gates.malformed.count(),
                        len = bytes.len(),
                        "dropped a datagram: {e}"
                    );
                }
            }
            Outcome::Other(id) => tracing::debug!(id, "ignored a NatNet message"),
        }
    }
}

/// Write one line of the recording; a full disk is logged, never fatal to the flight.
fn record(r: &mut Recorder, kind: Kind, bytes: &[u8]) {
    if let Err(e) = r.write(kind, bytes) {
        if r.failed == 1 || r.failed.is_multiple_of(1000) {
            tracing::warn!(failed = r.failed, "--record: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn server_addresses_default_to_motives_command_port() {
        assert_eq!(parse_server("10.0.0.5"), Ok("10.0.0.5:1510".parse().unwrap()));
        assert_eq!(
            parse_server("127.0.0.1:4000"),
            Ok("127.0.0.1:4000".parse().unwrap())
        );
        assert!(parse_server("motive.local").is_err());
        assert!(parse_server("10.0.0.5:x").is_err());
    }
}
