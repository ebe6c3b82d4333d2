//! Test support: a fake QTM real-time server on loopback TCP, as far as a client can see
//! one. It greets every connection with QTM's welcome, answers `Version`, `QTMVersion`,
//! `GetParameters 6D` (its body names as QTM's XML) and `StreamFrames ... 6D` (one data
//! packet per period from its script, until `StreamFrames Stop` or the client goes), and
//! answers anything else with an error packet, as QTM does. [`FakeQtm::inject`] sends any
//! bytes to the connected client. It is not QTM: its timing, its other components and its
//! UDP streaming are not modelled.

use std::io::{self, Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::wire::{self, Frame6d, Framer};

/// Frame `k` (0, 1, ... one per period while streaming), or `None` to skip it.
pub type Script = Box<dyn FnMut(u32) -> Option<Frame6d> + Send>;

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub connects: u64,
    pub commands: Vec<String>,
    pub frames_sent: u64,
}

pub struct FakeQtm {
    addr: SocketAddr,
    stats: Arc<Mutex<Stats>>,
    client: Arc<Mutex<Option<TcpStream>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeQtm {
    /// Listen on `127.0.0.1:<free port>`; stream `script`'s frames at `rate_hz`.
    pub fn start(names: Vec<String>, rate_hz: f64, script: Script) -> io::Result<FakeQtm> {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stats: Arc<Mutex<Stats>> = Arc::default();
        let client: Arc<Mutex<Option<TcpStream>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (st, cl, halt) = (stats.clone(), client.clone(), stop.clone());
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let thread = std::thread::spawn(move || serve(listener, names, period, script, st, cl, halt));
        Ok(FakeQtm {
            addr,
            stats,
            client,
            stop,
            thread: Some(thread),
        })
    }

    /// Where to point the bridge (`--server`).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stats(&self) -> Stats {
        self.stats.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Send `bytes` to the connected client.
    pub fn inject(&self, bytes: &[u8]) -> io::Result<()> {
        match &mut *self.client.lock().unwrap_or_else(|e| e.into_inner()) {
            Some(s) => s.write_all(bytes),
            None => Err(io::Error::new(io::ErrorKind::NotConnected, "no client")),
        }
    }

    /// Drop the connected client (QTM closed or restarted).
    pub fn disconnect(&self) {
        if let Some(s) = self.client.lock().unwrap_or_else(|e| e.into_inner()).take() {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }
}

impl Drop for FakeQtm {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(
    listener: TcpListener,
    names: Vec<String>,
    period: Duration,
    mut script: Script,
    stats: Arc<Mutex<Stats>>,
    client: Arc<Mutex<Option<TcpStream>>>,
    stop: Arc<AtomicBool>,
) {
    let xml = wire::parameters_xml(&names);
    let mut k = 0u32;
    let mut streaming = false;
    let mut next = Instant::now();
    let mut framer = Framer::default();
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        if let Ok((s, _)) = listener.accept() {
            // A new client replaces the old one (QTM serves several; one is enough here).
            let _ = s.set_nonblocking(false);
            let _ = s.set_read_timeout(Some(Duration::from_millis(1)));
            let _ = s.set_nodelay(true);
            let mut w = s.try_clone().ok();
            if let Some(w) = &mut w {
                let _ = w.write_all(&wire::text_packet(wire::COMMAND, wire::WELCOME));
            }
            stats.lock().unwrap_or_else(|e| e.into_inner()).connects += 1;
            *client.lock().unwrap_or_else(|e| e.into_inner()) = Some(s);
            framer = Framer::default();
            streaming = false;
        }
        let mut guard = client.lock().unwrap_or_else(|e| e.into_inner());
        let Some(s) = guard.as_mut() else {
            drop(guard);
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        match s.read(&mut buf) {
            Ok(0) => {
                *guard = None;
                continue;
            }
            Ok(n) => framer.push(&buf[..n]),
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
            Err(_) => {
                *guard = None;
                continue;
            }
        }
        let mut out: Vec<u8> = Vec::new();
        while let Ok(Some(p)) = framer.next_packet() {
            let cmd = p.text();
            stats
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .commands
                .push(cmd.clone());
            let lower = cmd.to_ascii_lowercase();
            let words: Vec<&str> = lower.split_whitespace().collect();
            match words.as_slice() {
                ["version", v] => {
                    out.extend(wire::text_packet(wire::COMMAND, &format!("Version set to {v}")))
                }
                ["qtmversion"] => out.extend(wire::text_packet(
                    wire::COMMAND,
                    "QTM Version is 2024.1 (Skein fake)",
                )),
                ["getparameters", "6d"] => out.extend(wire::text_packet(wire::XML, &xml)),
                ["streamframes", "stop"] => streaming = false,
                ["streamframes", _, rest @ ..] if rest.contains(&"6d") => {
                    streaming = true;
                    next = Instant::now();
                }
                _ => out.extend(wire::text_packet(wire::ERROR, "Parse error")),
            }
        }
        if streaming && Instant::now() >= next {
            next += period;
            if let Some(f) = script(k) {
                out.extend(wire::encode(wire::DATA, &wire::encode_6d(&f)));
                stats.lock().unwrap_or_else(|e| e.into_inner()).frames_sent += 1;
            }
            k = k.wrapping_add(1);
        }
        if !out.is_empty() && s.write_all(&out).is_err() {
            *guard = None;
        }
    }
}
