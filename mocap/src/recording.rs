//! Recorded NatNet sessions: `skein-natnet --record FILE` keeps what Motive sent, and
//! `--replay FILE` sends it again through the same decoding, at the recorded pace, with no
//! Motive. A lab records a session once and replays it to test the swarm's stack offline,
//! or to debug a flight.
//!
//! One JSON object a line (the fake firmware's recordings look the same):
//!
//! ```text
//! {"t_us":0,"kind":"serverinfo","bytes":"0400..."}    the handshake's answer, first
//! {"t_us":1234,"kind":"datagram","bytes":"0700..."}   every datagram from the server
//! ```
//!
//! `t_us` counts from the start of the recording; a reconnection writes a new
//! `serverinfo` line. `bytes` is the datagram in hex, exactly as received, so a replay
//! decodes exactly what the live bridge decoded, and another decoder can read it too
//! (tests/python/natnet_oracle.py).

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;
use std::time::Instant;

/// What a line holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    ServerInfo,
    Datagram,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::ServerInfo => "serverinfo",
            Kind::Datagram => "datagram",
        }
    }
}

/// One recorded datagram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Microseconds since the recording started.
    pub t_us: u64,
    pub kind: Kind,
    pub bytes: Vec<u8>,
}

/// Writes a recording as datagrams arrive.
pub struct Recorder {
    out: io::BufWriter<std::fs::File>,
    start: Instant,
    /// Lines written.
    pub lines: u64,
    /// Lines that could not be written (a full disk).
    pub failed: u64,
}

impl Recorder {
    pub fn create(path: &Path) -> io::Result<Recorder> {
        Ok(Recorder {
            out: io::BufWriter::new(std::fs::File::create(path)?),
            start: Instant::now(),
            lines: 0,
            failed: 0,
        })
    }

    pub fn write(&mut self, kind: Kind, bytes: &[u8]) -> io::Result<()> {
        let t_us = self.start.elapsed().as_micros() as u64;
        match self.out.write_all(line(t_us, kind, bytes).as_bytes()) {
            Ok(()) => {
                self.lines += 1;
                Ok(())
            }
            Err(e) => {
                self.failed += 1;
                Err(e)
            }
        }
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// One line of the file, with its newline.
pub fn line(t_us: u64, kind: Kind, bytes: &[u8]) -> String {
    let mut hex = String::with_capacity(2 * bytes.len());
    for b in bytes {
        let _ = write!(hex, "{b:02x}");
    }
    format!(
        "{{\"t_us\":{t_us},\"kind\":\"{}\",\"bytes\":\"{hex}\"}}\n",
        kind.name()
    )
}

/// Read a whole recording. Errors name the line; a recording must start with a
/// `serverinfo` line (the replay needs the server's NatNet version and clock), and its
/// times must not go backwards.
pub fn read(text: &str) -> Result<Vec<Entry>, String> {
    let mut out: Vec<Entry> = Vec::new();
    for (k, l) in text.lines().enumerate() {
        let n = k + 1;
        if l.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(l).map_err(|e| format!("line {n}: {e}"))?;
        let t_us = v["t_us"]
            .as_u64()
            .ok_or_else(|| format!("line {n}: no t_us (microseconds, a whole number)"))?;
        let kind = match v["kind"].as_str() {
            Some("serverinfo") => Kind::ServerInfo,
            Some("datagram") => Kind::Datagram,
            other => {
                return Err(format!(
                    "line {n}: kind {other:?}: expected \"serverinfo\" or \"datagram\""
                ))
            }
        };
        let hex = v["bytes"]
            .as_str()
            .ok_or_else(|| format!("line {n}: no bytes (hex)"))?;
        let bytes =
            unhex(hex).ok_or_else(|| format!("line {n}: bytes is not an even number of hex digits"))?;
        if out.is_empty() && kind != Kind::ServerInfo {
            return Err(format!(
                "line {n}: a recording starts with the server's serverinfo"
            ));
        }
        if let Some(last) = out.last() {
            if t_us < last.t_us {
                return Err(format!("line {n}: t_us {t_us} goes back from {}", last.t_us));
            }
        }
        out.push(Entry { t_us, kind, bytes });
    }
    if out.is_empty() {
        return Err("the recording is empty".into());
    }
    Ok(out)
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return None;
    }
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_read_back_as_written() {
        let text =
            line(0, Kind::ServerInfo, &[4, 0, 1, 0xff]) + &line(10_000, Kind::Datagram, &[7, 0]) + "\n";
        assert_eq!(
            read(&text).unwrap(),
            vec![
                Entry {
                    t_us: 0,
                    kind: Kind::ServerInfo,
                    bytes: vec![4, 0, 1, 0xff]
                },
                Entry {
                    t_us: 10_000,
                    kind: Kind::Datagram,
                    bytes: vec![7, 0]
                },
            ]
        );
    }

    #[test]
    fn broken_recordings_are_refused_with_the_line() {
        let si = line(0, Kind::ServerInfo, &[4]);
        for (text, want) in [
            (String::new(), "empty"),
            (line(0, Kind::Datagram, &[7]), "line 1: a recording starts"),
            (si.clone() + "{not json\n", "line 2"),
            (
                si.clone() + "{\"t_us\":-1,\"kind\":\"datagram\",\"bytes\":\"00\"}\n",
                "line 2: no t_us",
            ),
            (
                si.clone() + "{\"t_us\":5,\"kind\":\"frame\",\"bytes\":\"00\"}\n",
                "line 2: kind",
            ),
            (
                si.clone() + "{\"t_us\":5,\"kind\":\"datagram\",\"bytes\":\"0g\"}\n",
                "line 2: bytes",
            ),
            (
                si.clone() + "{\"t_us\":5,\"kind\":\"datagram\",\"bytes\":\"000\"}\n",
                "line 2: bytes",
            ),
            (
                line(9, Kind::ServerInfo, &[4]) + &line(5, Kind::Datagram, &[7]),
                "line 2: t_us 5 goes back",
            ),
        ] {
            let e = read(&text).unwrap_err();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
