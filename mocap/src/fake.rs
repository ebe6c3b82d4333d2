//! Test support: a fake Motive on loopback, built only on the `natnet` crate's encoders
//! (`ServerInfo::to_datagram`, `ModelDef::to_datagram`, `SyntheticServer` frames). It does
//! what a Motive server in unicast mode does for a NatNet client, as far as a client can
//! see it:
//!
//! - it answers NAT_CONNECT with a SERVERINFO (NatNet 4.1, a 10 MHz clock, unicast) and
//!   NAT_REQUEST_MODELDEF with its model definition;
//! - it streams one frame of data per period to the socket that connected, from its own
//!   (command) socket, for as long as that socket keeps sending NAT_KEEPALIVE (it stops
//!   one second after the last one, as a server drops a silent unicast client);
//! - [`FakeMotive::inject`] sends any bytes to the client from the server's address (bad
//!   input that passes the client's source check).
//!
//! It counts what it received. It is not Motive: its frames are whatever the script
//! builds, and Motive's exact timing and its handling of a second client are not modelled.

use std::io;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use natnet::{
    ConnectionInfo, FrameOfData, ModelDef, ServerInfo, Version, NAT_CONNECT, NAT_KEEPALIVE,
    NAT_REQUEST_MODELDEF,
};

/// The fake's clock (ticks per second), as Motive on Windows reports it.
pub const CLOCK_HZ: u64 = 10_000_000;

/// Frame `k` (0, 1, 2, ... one per period while streaming) to send, or `None` to skip it.
pub type Script = Box<dyn FnMut(u32) -> Option<FrameOfData> + Send>;

/// What the fake saw and did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    /// The client that connected last.
    pub client: Option<SocketAddr>,
    pub connects: u64,
    pub modeldef_requests: u64,
    pub keepalives: u64,
    /// Other datagrams (disconnects, unknown requests).
    pub other: u64,
    pub frames_sent: u64,
}

pub struct FakeMotive {
    addr: SocketAddr,
    socket: UdpSocket,
    stats: Arc<Mutex<Stats>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeMotive {
    /// Listen on `127.0.0.1:<free port>` and stream `script`'s frames at `rate_hz` to
    /// whoever connects.
    pub fn start(model: ModelDef, rate_hz: f64, script: Script) -> io::Result<FakeMotive> {
        FakeMotive::start_at(SocketAddr::from((Ipv4Addr::LOCALHOST, 0)), model, rate_hz, script)
    }

    /// [`FakeMotive::start`] on a given address (a fixed port the bridge is told about).
    pub fn start_at(
        bind: SocketAddr,
        model: ModelDef,
        rate_hz: f64,
        mut script: Script,
    ) -> io::Result<FakeMotive> {
        let socket = UdpSocket::bind(bind)?;
        let addr = socket.local_addr()?;
        let info = ServerInfo {
            application_name: "Motive (Skein fake)".into(),
            server_version: Version::new(3, 1, 0, 0),
            protocol_version: Version::V4_1,
            high_res_clock_frequency: CLOCK_HZ,
            connection: ConnectionInfo {
                data_port: 1511,
                multicast: false,
                multicast_group: [239, 255, 42, 99],
            },
        };
        let bad = |e: natnet::Error| io::Error::new(io::ErrorKind::InvalidData, e.to_string());
        let server_info = info.to_datagram().map_err(bad)?;
        let model_def = model.to_datagram(Version::V4_1).map_err(bad)?;
        let stats: Arc<Mutex<Stats>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (sock, st, halt) = (socket.try_clone()?, stats.clone(), stop.clone());
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_536];
            let mut next = Instant::now();
            let mut heard: Option<Instant> = None;
            let mut k = 0u32;
            while !halt.load(Ordering::Relaxed) {
                let wait = next
                    .saturating_duration_since(Instant::now())
                    .max(Duration::from_micros(200));
                let _ = sock.set_read_timeout(Some(wait));
                if let Ok((n, from)) = sock.recv_from(&mut buf) {
                    let id = (n >= 2).then(|| u16::from_le_bytes([buf[0], buf[1]]));
                    let mut s = st.lock().unwrap_or_else(|e| e.into_inner());
                    match id {
                        Some(NAT_CONNECT) => {
                            s.connects += 1;
                            s.client = Some(from);
                            heard = Some(Instant::now());
                            let _ = sock.send_to(&server_info, from);
                        }
                        Some(NAT_REQUEST_MODELDEF) => {
                            s.modeldef_requests += 1;
                            let _ = sock.send_to(&model_def, from);
                        }
                        Some(NAT_KEEPALIVE) if s.client == Some(from) => {
                            s.keepalives += 1;
                            heard = Some(Instant::now());
                        }
                        _ => s.other += 1,
                    }
                }
                let now = Instant::now();
                if now < next {
                    continue;
                }
                next += period;
                if next < now {
                    next = now + period;
                }
                let client = st.lock().unwrap_or_else(|e| e.into_inner()).client;
                let (Some(client), Some(h)) = (client, heard) else {
                    continue;
                };
                if h.elapsed() > Duration::from_secs(1) {
                    continue;
                }
                let frame = script(k);
                k = k.wrapping_add(1);
                if let Some(f) = frame {
                    if let Ok(dg) = f.to_datagram(Version::V4_1) {
                        if sock.send_to(&dg, client).is_ok() {
                            st.lock().unwrap_or_else(|e| e.into_inner()).frames_sent += 1;
                        }
                    }
                }
            }
        });
        Ok(FakeMotive {
            addr,
            socket,
            stats,
            stop,
            thread: Some(thread),
        })
    }

    /// The command port to give the bridge (`--server`).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stats(&self) -> Stats {
        self.stats.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Send `bytes` to the connected client from the server's own address.
    pub fn inject(&self, bytes: &[u8]) -> io::Result<()> {
        let client = self
            .stats()
            .client
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "no client yet"))?;
        self.socket.send_to(bytes, client).map(|_| ())
    }
}

impl Drop for FakeMotive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Motive's model definition for bodies named `names`, with streaming ids 1, 2, ... in
/// that order (what [`motive_frame`] sends).
pub fn model_for(names: &[String]) -> ModelDef {
    ModelDef {
        datasets: names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                natnet::DataSet::RigidBody(natnet::RigidBodyDef {
                    name: name.clone(),
                    id: i as i32 + 1,
                    parent_id: -1,
                    offset: [0.0; 3],
                    // NatNet 4.1: no markers in the description.
                    tail: vec![0, 0, 0, 0],
                })
            })
            .collect(),
    }
}

/// A Skein mocap frame (Z up, metres) as Motive would stream it with `up` as its up axis:
/// body k gets streaming id k + 1 (see [`model_for`]), an occluded body goes out with its
/// tracking-valid bit clear, and the frame's latency becomes the gap between the
/// mid-exposure and transmit stamps. Test support: a fake Motive that follows simulated
/// vehicles (the fake Crazyflie firmware's `--natnet`).
pub fn motive_frame(f: &skein_protocol::MocapFrame, up: crate::map::UpAxis) -> FrameOfData {
    use crate::map::{to_motive_position, to_motive_quaternion};
    let planned: Vec<natnet::PlannedBody> = f
        .bodies
        .iter()
        .enumerate()
        .map(|(k, b)| {
            let id = k as i32 + 1;
            if b.occluded {
                natnet::PlannedBody::dropout(id)
            } else {
                natnet::PlannedBody::tracked(
                    id,
                    to_motive_position(up, b.position),
                    to_motive_quaternion(up, b.quaternion),
                )
            }
        })
        .collect();
    let mut out = natnet::SyntheticServer::new(Version::V4_1, CLOCK_HZ).frame(
        f.frame_number as i32,
        f.timestamp_us as f64 * 1e-6,
        &planned,
    );
    out.timing.transmit = out.timing.camera_mid_exposure + u64::from(f.latency_us) * (CLOCK_HZ / 1_000_000);
    out
}
