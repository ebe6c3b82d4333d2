//! `skein-fake-crazyflie`: test support. A fake Crazyflie firmware for every vehicle of a
//! scenario, each on its own CrazySim-style UDP port (one datagram = CRTP header + data),
//! plus broadcast ports that every vehicle hears (one per radio channel). It answers what
//! `crazyflie-lib` asks at connect time, flies Skein's vehicle model with what the radio
//! says (see `world`), publishes `MocapFrame`s on Zenoh as a mocap system would (the
//! simulator's fake Vicon, on real time), and records every packet it hears, every frame
//! it publishes and every firmware event, one JSON object a line:
//!
//! ```text
//! {"t_ns":..,"kind":"rx","port":19850,"vehicle":0,"bytes":"70..."}   vehicle null: a broadcast port
//! {"t_ns":..,"kind":"mocap","frame":12,"pos":[[x,y,z],..]}
//! {"t_ns":..,"kind":"event","vehicle":3,"event":"level-out"}
//! {"t_ns":..,"kind":"toggle","body":2,"on":true}                      the latency bench's steps
//! ```
//!
//! `t_ns` is the system clock (Unix time), so a test can line it up with what it saw on
//! the bus.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::anyhow;
use clap::Parser;
use crazyflie_link::Packet;
use serde_json::json;
use skein_bus::zenoh;
use skein_crazyflie::link::{UDP_GOODBYE, UDP_HELLO};
use skein_crazyflie::packets::{self, Uplink};
use skein_fake_crazyflie::protocol::Services;
use skein_fake_crazyflie::world::{FakeWorld, FwEvent};
use skein_protocol::{encode, Keys};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};

#[derive(Parser, Debug)]
#[command(
    name = "skein-fake-crazyflie",
    about = "Fake Crazyflie firmware over UDP, with mocap (test support)"
)]
struct Args {
    /// Scenario (TOML): vehicles, start, yaws, [mocap] (body names, rate, noise, latency).
    #[arg(long)]
    scenario: PathBuf,
    /// One UDP port per vehicle (vehicle i listens on the i-th), on 127.0.0.1.
    #[arg(long, value_delimiter = ',', required = true)]
    ports: Vec<u16>,
    /// Broadcast ports: every vehicle hears what arrives on any of them.
    #[arg(long, value_delimiter = ',')]
    broadcast: Vec<u16>,
    /// The battery voltage every vehicle reports (`pm.vbat`).
    #[arg(long, default_value_t = 4.1)]
    vbat: f32,
    /// Vehicle INDEX reports VOLTS instead (`INDEX=VOLTS`, repeatable): a low battery.
    #[arg(long = "vbat-of", value_name = "INDEX=VOLTS")]
    vbat_of: Vec<String>,
    /// Leave body INDEX out of every published mocap frame (repeatable): a body the
    /// mocap system does not see (recorded as `null`, like an occluded one).
    #[arg(long = "hide-body", value_name = "INDEX")]
    hide_body: Vec<usize>,
    /// Vehicles do not move (the latency bench).
    #[arg(long)]
    freeze: bool,
    /// The latency bench: every PERIOD seconds, shift body INDEX's published x by METRES,
    /// then back (`INDEX:METRES:PERIOD`).
    #[arg(long)]
    toggle: Option<String>,
    /// Record to this file (JSON lines).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Stream the mocap as OptiTrack Motive would, NatNet over UDP on this address (Y up,
    /// streaming ids 1, 2, ... in body order; `skein-natnet --server ADDR` turns it back
    /// into `MocapFrame`s), instead of publishing `MocapFrame`s on Zenoh itself; the fake
    /// then opens no Zenoh session (the bus options are ignored).
    #[arg(long, value_name = "IP:PORT")]
    natnet: Option<SocketAddr>,
    #[command(flatten)]
    bus: skein_bus::BusArgs,
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The recording, shared by the socket tasks and the main loop.
#[derive(Clone)]
struct Recorder(Option<Arc<Mutex<std::io::BufWriter<std::fs::File>>>>);

impl Recorder {
    fn line(&self, v: serde_json::Value) {
        if let Some(w) = &self.0 {
            let mut w = w.lock().unwrap_or_else(|e| e.into_inner());
            let _ = writeln!(w, "{v}");
        }
    }
    fn flush(&self) {
        if let Some(w) = &self.0 {
            let _ = w.lock().unwrap_or_else(|e| e.into_inner()).flush();
        }
    }
}

/// What the main loop must apply: vehicle `Some(i)` or every vehicle (a broadcast).
struct Rx {
    vehicle: Option<usize>,
    uplink: Uplink,
}

/// What the socket of vehicle `i` needs from the model.
#[derive(Default, Clone, Copy)]
struct Shared {
    supervisor: u16,
}

fn main() -> ExitCode {
    skein_bus::init_logging("info,zenoh=warn");
    let args = Args::parse();
    let rt = match skein_bus::runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skein-fake-crazyflie: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skein-fake-crazyflie: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn parse_vbat_of(s: &str, n: usize) -> anyhow::Result<(usize, f32)> {
    if let Some((i, v)) = s.split_once('=') {
        if let (Ok(i), Ok(v)) = (i.trim().parse::<usize>(), v.trim().parse::<f32>()) {
            if i < n && v.is_finite() {
                return Ok((i, v));
            }
        }
    }
    Err(anyhow!(
        "--vbat-of {s:?}: expected INDEX=VOLTS with INDEX below {n}"
    ))
}

fn parse_toggle(s: &str) -> anyhow::Result<(usize, f64, f64)> {
    let p: Vec<&str> = s.split(':').collect();
    if let [i, m, t] = p[..] {
        if let (Ok(i), Ok(m), Ok(t)) = (i.parse(), m.parse::<f64>(), t.parse::<f64>()) {
            if t > 0.0 && m.is_finite() {
                return Ok((i, m, t));
            }
        }
    }
    Err(anyhow!("--toggle {s:?}: expected INDEX:METRES:PERIOD"))
}

async fn run(args: Args) -> anyhow::Result<()> {
    let scenario =
        skein_sim::load_scenario(&args.scenario, None, Some("realtime")).map_err(|e| anyhow!("{e}"))?;
    let mut world = FakeWorld::new(&scenario, args.freeze)?;
    let n = world.n();
    if args.ports.len() != n {
        return Err(anyhow!("{} ports for {n} vehicles", args.ports.len()));
    }
    let toggle = args.toggle.as_deref().map(parse_toggle).transpose()?;
    let mut vbat = vec![args.vbat; n];
    for s in &args.vbat_of {
        let (i, v) = parse_vbat_of(s, n)?;
        vbat[i] = v;
    }
    if let Some(&i) = args.hide_body.iter().find(|&&i| i >= n) {
        return Err(anyhow!("--hide-body {i}: there are {n} bodies"));
    }
    let rec = Recorder(match &args.record {
        Some(p) => Some(Arc::new(Mutex::new(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| anyhow!("{}: {e}", p.display()))?,
        )))),
        None => None,
    });
    let keys = Keys::new(&args.bus.swarm)?;
    // With --natnet the mocap leaves as NatNet datagrams, as a real Motive's does, and the
    // fake needs no bus at all: it stands for a lab's vehicles and mocap, which are there
    // before any router is (`skein up --hardware` starts its own).
    let bus = match args.natnet {
        Some(_) => None,
        None => {
            let session = args.bus.open().await?;
            let frames = session
                .declare_publisher(keys.mocap_frame())
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
                .await
                .map_err(|e| anyhow!("declare mocap publisher: {e}"))?;
            Some((session, frames))
        }
    };

    let start = Instant::now();
    let (tx, mut rx) = mpsc::unbounded_channel::<Rx>();
    let shared: Vec<Arc<Mutex<Shared>>> = (0..n).map(|_| Arc::default()).collect();
    for (i, &port) in args.ports.iter().enumerate() {
        let sock = UdpSocket::bind(("127.0.0.1", port))
            .await
            .map_err(|e| anyhow!("vehicle {i}: port {port}: {e}"))?;
        tokio::spawn(vehicle_socket(
            i,
            port,
            sock,
            start,
            vbat[i],
            shared[i].clone(),
            tx.clone(),
            rec.clone(),
        ));
    }
    for &port in &args.broadcast {
        let sock = UdpSocket::bind(("127.0.0.1", port))
            .await
            .map_err(|e| anyhow!("broadcast port {port}: {e}"))?;
        tokio::spawn(broadcast_socket(port, sock, tx.clone(), rec.clone()));
    }
    drop(tx);
    tracing::info!(vehicles = n, ports = ?args.ports, broadcast = ?args.broadcast, "fake firmware up");

    let mut vicon = skein_sim::mocap::FakeVicon::new(&scenario.mocap, n, scenario.seed);
    // With --natnet, frames queue here for the fake Motive's thread, which sends each one
    // to its connected client (it polls every millisecond; the mocap runs at 100-ish Hz).
    let natnet_queue: Arc<Mutex<std::collections::VecDeque<skein_protocol::MocapFrame>>> = Arc::default();
    let _motive = match args.natnet {
        Some(addr) => {
            let names: Vec<String> = (0..n as u32).map(|i| scenario.mocap.body_name(i)).collect();
            let q = natnet_queue.clone();
            let script: skein_mocap::fake::Script = Box::new(move |_| {
                let f = q.lock().unwrap_or_else(|e| e.into_inner()).pop_front()?;
                Some(skein_mocap::fake::motive_frame(&f, skein_mocap::map::UpAxis::Y))
            });
            let m = skein_mocap::fake::FakeMotive::start_at(
                addr,
                skein_mocap::fake::model_for(&names),
                1000.0,
                script,
            )
            .map_err(|e| anyhow!("--natnet {addr}: {e}"))?;
            tracing::info!(%addr, bodies = ?names, "streaming the mocap as NatNet (Y up)");
            Some(m)
        }
        None => None,
    };
    let h = 1.0 / scenario.vehicle.substep_hz;
    let mut sim_t = 0.0;
    vicon.capture(
        0.0,
        &world.vehicles.iter().map(|f| f.v.clone()).collect::<Vec<_>>(),
    );
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut flush = tokio::time::interval(Duration::from_millis(200));
    let shutdown = skein_bus::shutdown_signal();
    tokio::pin!(shutdown);
    let mut toggled = false;
    let mut next_toggle = toggle.map(|(_, _, p)| p);
    let event = |rec: &Recorder, i: usize, e: FwEvent| {
        rec.line(json!({"t_ns": unix_ns(), "kind": "event", "vehicle": i, "event": e.name()}));
    };
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = flush.tick() => { rec.flush(); continue; }
            _ = &mut shutdown => break,
        }
        let now = start.elapsed().as_secs_f64();
        while let Ok(r) = rx.try_recv() {
            let targets: Vec<usize> = match r.vehicle {
                Some(i) => vec![i],
                // A broadcast e-stop reaches everyone; packed poses are only recorded.
                None => (0..n).collect(),
            };
            for i in targets {
                for e in world.apply(i, &r.uplink, now) {
                    event(&rec, i, e);
                }
            }
        }
        let mut moved = false;
        while sim_t + h <= now {
            sim_t += h;
            for (i, e) in world.step(sim_t, h) {
                event(&rec, i, e);
            }
            moved = true;
        }
        if moved {
            let vs: Vec<_> = world.vehicles.iter().map(|f| f.v.clone()).collect();
            vicon.capture(sim_t, &vs);
        }
        if let (Some((_, _, period)), Some(at)) = (toggle, next_toggle) {
            if now >= at {
                toggled = !toggled;
                next_toggle = Some(at + period);
            }
        }
        for mut f in vicon.due(sim_t) {
            if let Some((body, metres, _)) = toggle {
                if toggled {
                    if let Some(b) = f.bodies.get_mut(body) {
                        b.position[0] += metres;
                    }
                }
            }
            let pos: Vec<serde_json::Value> = f
                .bodies
                .iter()
                .enumerate()
                .map(|(k, b)| {
                    if b.occluded || args.hide_body.contains(&k) {
                        serde_json::Value::Null
                    } else {
                        json!(b.position)
                    }
                })
                .collect();
            // Recorded before it goes out, so nothing it causes can be recorded before it.
            let t = unix_ns();
            rec.line(json!({"t_ns": t, "kind": "mocap", "frame": f.frame_number, "pos": pos}));
            if let Some((body, _, _)) = toggle {
                let on = f.bodies.get(body).is_some_and(|_| toggled);
                rec.line(
                    json!({"t_ns": t, "kind": "toggle", "body": body, "on": on, "frame": f.frame_number}),
                );
            }
            if args.natnet.is_some() {
                // NatNet names bodies by streaming id (their index): a hidden body goes out
                // untracked rather than left out, so the others keep their ids.
                for &i in &args.hide_body {
                    if let Some(b) = f.bodies.get_mut(i) {
                        b.occluded = true;
                    }
                }
                let mut q = natnet_queue.lock().unwrap_or_else(|e| e.into_inner());
                // No client yet (or a slow one): keep only the newest frames, as a mocap
                // system streams the present, not a backlog.
                while q.len() >= 4 {
                    q.pop_front();
                }
                q.push_back(f);
            } else {
                if !args.hide_body.is_empty() {
                    let mut k = 0;
                    f.bodies.retain(|_| {
                        k += 1;
                        !args.hide_body.contains(&(k - 1))
                    });
                }
                if let Some((_, frames)) = &bus {
                    let _ = frames.put(encode(&f)).await;
                }
            }
        }
        for (i, s) in shared.iter().enumerate() {
            s.lock().unwrap_or_else(|e| e.into_inner()).supervisor = world.supervisor_bits(i);
        }
    }
    rec.flush();
    if let Some((session, frames)) = bus {
        drop(frames);
        let _ = session.close().await;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
async fn vehicle_socket(
    i: usize,
    port: u16,
    sock: UdpSocket,
    start: Instant,
    vbat: f32,
    shared: Arc<Mutex<Shared>>,
    tx: mpsc::UnboundedSender<Rx>,
    rec: Recorder,
) {
    let mut services = Services::default();
    let mut peer: Option<SocketAddr> = None;
    let mut buf = [0u8; 256];
    let mut logs = tokio::time::interval(Duration::from_millis(10));
    let now_ms = || start.elapsed().as_millis() as u64;
    loop {
        let (n, from) = tokio::select! {
            r = sock.recv_from(&mut buf) => match r {
                Ok(x) => x,
                Err(_) => continue,
            },
            _ = logs.tick() => {
                if let Some(p) = peer {
                    for pk in services.due_logs(now_ms(), vbat) {
                        let b: Vec<u8> = pk.into();
                        let _ = sock.send_to(&b, p).await;
                    }
                }
                continue;
            }
        };
        rec.line(
            json!({"t_ns": unix_ns(), "kind": "rx", "port": port, "vehicle": i, "bytes": hex(&buf[..n])}),
        );
        if n == 0 {
            continue;
        }
        if n == 1 && (buf[0] == UDP_HELLO || buf[0] == UDP_GOODBYE) {
            if buf[0] == UDP_HELLO {
                peer = Some(from);
            }
            continue;
        }
        peer = Some(from);
        let pk = Packet::from(buf[..n].to_vec());
        let bits = shared.lock().unwrap_or_else(|e| e.into_inner()).supervisor;
        for reply in services.answer(&pk, bits, now_ms()) {
            let b: Vec<u8> = reply.into();
            let _ = sock.send_to(&b, from).await;
        }
        let uplink = packets::decode(&pk);
        if !matches!(uplink, Uplink::Other) {
            let _ = tx.send(Rx {
                vehicle: Some(i),
                uplink,
            });
        }
    }
}

async fn broadcast_socket(port: u16, sock: UdpSocket, tx: mpsc::UnboundedSender<Rx>, rec: Recorder) {
    let mut buf = [0u8; 256];
    loop {
        let Ok((n, _)) = sock.recv_from(&mut buf).await else {
            continue;
        };
        rec.line(
            json!({"t_ns": unix_ns(), "kind": "rx", "port": port, "vehicle": null, "bytes": hex(&buf[..n])}),
        );
        if n == 0 {
            continue;
        }
        let uplink = packets::decode(&Packet::from(buf[..n].to_vec()));
        if matches!(uplink, Uplink::EmergencyStop | Uplink::PackedPoses(_)) {
            let _ = tx.send(Rx {
                vehicle: None,
                uplink,
            });
        }
    }
}
