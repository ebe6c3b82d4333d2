//! The Qualisys QTM real-time protocol (RT protocol 1.25, little-endian port 22223), as far
//! as the bridge needs it: packet framing, the command strings, the 6D parameters' body
//! names, and the 6D component of a data packet. Pure: bytes in, values out, every error a
//! value, never a panic. No Rust crate implements the RT protocol, so this is written from
//! the protocol's public description; `tests/python/qtm_oracle.py` checks what the fake
//! server writes with Qualisys' own Python SDK (`qtm-rt`), an independent implementation.
//!
//! - A packet: `u32 size` (the whole packet, header included), `u32 type`, payload.
//!   Commands, errors and XML are NUL-terminated strings.
//! - A data packet: `i64 timestamp` (microseconds), `u32 frame number`, `u32 component
//!   count`, then components: `u32 size` (header included), `u32 type`, body.
//! - The 6D component (type 5): `i32 body count`, `u16 2D drop rate`, `u16 out-of-sync
//!   rate`, then per body `3 x f32` position (millimetres) and `9 x f32` rotation matrix,
//!   column by column (r11 r21 r31 r12 ...). A body QTM does not see has NaN in them.

use std::fmt::Write as _;

/// Packet types.
pub const ERROR: u32 = 0;
pub const COMMAND: u32 = 1;
pub const XML: u32 = 2;
pub const DATA: u32 = 3;
pub const NO_MORE_DATA: u32 = 4;
pub const EVENT: u32 = 6;
/// The 6D component of a data packet.
pub const COMPONENT_6D: u32 = 5;

/// The RT protocol version the bridge asks for.
pub const VERSION: &str = "1.25";
/// What QTM says first, on every connection.
pub const WELCOME: &str = "QTM RT Interface connected";
/// The little-endian RT port.
pub const PORT: u16 = 22223;

const HEADER: usize = 8;
/// Larger than any 6D packet of a few hundred bodies; a larger size means the stream is
/// out of step (or not QTM), and the connection is dropped.
pub const MAX_PACKET: usize = 4 << 20;

/// One packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub kind: u32,
    pub payload: Vec<u8>,
}

impl Packet {
    /// The payload as a string (up to its NUL), for commands, errors and XML.
    pub fn text(&self) -> String {
        let end = self
            .payload
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.payload.len());
        String::from_utf8_lossy(&self.payload[..end]).into_owned()
    }
}

/// The bytes of a packet.
pub fn encode(kind: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(&((HEADER + payload.len()) as u32).to_le_bytes());
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// A command (or error, or XML) packet: the string and its NUL.
pub fn text_packet(kind: u32, s: &str) -> Vec<u8> {
    let mut p = s.as_bytes().to_vec();
    p.push(0);
    encode(kind, &p)
}

/// Cuts a TCP byte stream into packets.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
}

impl Framer {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole packet, if one is in; an error means the stream cannot be trusted
    /// from here on (a size below the header or above [`MAX_PACKET`]).
    pub fn next_packet(&mut self) -> Result<Option<Packet>, String> {
        if self.buf.len() < HEADER {
            return Ok(None);
        }
        let size = u32::from_le_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]) as usize;
        let kind = u32::from_le_bytes([self.buf[4], self.buf[5], self.buf[6], self.buf[7]]);
        if !(HEADER..=MAX_PACKET).contains(&size) {
            return Err(format!(
                "packet size {size} (type {kind}) is not in {HEADER}..={MAX_PACKET}"
            ));
        }
        if self.buf.len() < size {
            return Ok(None);
        }
        let payload = self.buf[HEADER..size].to_vec();
        self.buf.drain(..size);
        Ok(Some(Packet { kind, payload }))
    }
}

/// One body of a 6D component, as QTM sends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body6d {
    /// Millimetres, in QTM's global frame.
    pub position_mm: [f32; 3],
    /// Column by column: r11 r21 r31 r12 r22 r32 r13 r23 r33.
    pub rotation: [f32; 9],
}

/// A data packet's header and its 6D component.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame6d {
    pub timestamp_us: i64,
    pub frame_number: u32,
    pub drop_rate: u16,
    pub out_of_sync: u16,
    pub bodies: Vec<Body6d>,
}

/// The payload of a data packet carrying `f` as its only component.
pub fn encode_6d(f: &Frame6d) -> Vec<u8> {
    let mut comp = Vec::with_capacity(16 + 48 * f.bodies.len());
    comp.extend_from_slice(&(f.bodies.len() as i32).to_le_bytes());
    comp.extend_from_slice(&f.drop_rate.to_le_bytes());
    comp.extend_from_slice(&f.out_of_sync.to_le_bytes());
    for b in &f.bodies {
        for x in b.position_mm.iter().chain(&b.rotation) {
            comp.extend_from_slice(&x.to_le_bytes());
        }
    }
    let mut out = Vec::with_capacity(24 + comp.len());
    out.extend_from_slice(&f.timestamp_us.to_le_bytes());
    out.extend_from_slice(&f.frame_number.to_le_bytes());
    out.extend_from_slice(&1u32.to_le_bytes());
    out.extend_from_slice(&((8 + comp.len()) as u32).to_le_bytes());
    out.extend_from_slice(&COMPONENT_6D.to_le_bytes());
    out.extend_from_slice(&comp);
    out
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let end = self.at.checked_add(N).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(format!(
                "{what} at byte {}: the packet ends at {}",
                self.at,
                self.b.len()
            ));
        };
        let mut out = [0u8; N];
        out.copy_from_slice(&self.b[self.at..end]);
        self.at = end;
        Ok(out)
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        self.take::<4>(what).map(u32::from_le_bytes)
    }
    fn f32(&mut self, what: &str) -> Result<f32, String> {
        self.take::<4>(what).map(f32::from_le_bytes)
    }
}

/// Decode a data packet's payload: `Ok(None)` if it has no 6D component (other components
/// are skipped by their sizes).
pub fn decode_6d(payload: &[u8]) -> Result<Option<Frame6d>, String> {
    let mut r = Reader { b: payload, at: 0 };
    let timestamp_us = i64::from_le_bytes(r.take::<8>("timestamp")?);
    let frame_number = r.u32("frame number")?;
    let components = r.u32("component count")?;
    for k in 0..components {
        let start = r.at;
        let size = r.u32("component size")? as usize;
        let kind = r.u32("component type")?;
        let end = start
            .checked_add(size)
            .filter(|&e| size >= 8 && e <= payload.len())
            .ok_or_else(|| {
                format!("component {k} (type {kind}) of {size} bytes at byte {start} does not fit")
            })?;
        if kind != COMPONENT_6D {
            r.at = end;
            continue;
        }
        let mut c = Reader {
            b: &payload[..end],
            at: r.at,
        };
        let count = i32::from_le_bytes(c.take::<4>("body count")?);
        let drop_rate = u16::from_le_bytes(c.take::<2>("drop rate")?);
        let out_of_sync = u16::from_le_bytes(c.take::<2>("out-of-sync rate")?);
        if count < 0 || count as usize > (end - c.at) / 48 {
            return Err(format!(
                "{count} bodies do not fit a 6D component of {size} bytes"
            ));
        }
        let mut bodies = Vec::with_capacity(count as usize);
        for _ in 0..count {
            let mut position_mm = [0f32; 3];
            for x in &mut position_mm {
                *x = c.f32("position")?;
            }
            let mut rotation = [0f32; 9];
            for x in &mut rotation {
                *x = c.f32("rotation")?;
            }
            bodies.push(Body6d {
                position_mm,
                rotation,
            });
        }
        return Ok(Some(Frame6d {
            timestamp_us,
            frame_number,
            drop_rate,
            out_of_sync,
            bodies,
        }));
    }
    Ok(None)
}

/// The rigid bodies' names, in QTM's order (the order of the 6D component's bodies), from
/// the XML answer to `GetParameters 6D`: every `<Name>` directly inside a `<Body>` of
/// `<The_6D>`. A small reader for this one document shape (QTM's parameters are flat
/// XML); entities are decoded. Errors say what is missing.
pub fn body_names(xml: &str) -> Result<Vec<String>, String> {
    let start = xml
        .find("<The_6D>")
        .ok_or("no <The_6D> in the parameters (is 6D enabled in QTM's real-time output?)")?;
    let end = xml[start..]
        .find("</The_6D>")
        .map(|e| start + e)
        .ok_or("<The_6D> is not closed")?;
    let six = &xml[start..end];
    let mut names = Vec::new();
    let mut rest = six;
    while let Some(b) = rest.find("<Body>") {
        let body_end = rest[b..]
            .find("</Body>")
            .map(|e| b + e)
            .ok_or("a <Body> is not closed")?;
        let body = &rest[b + 6..body_end];
        // The body's own <Name>, not one of a nested element (points have none in 1.25,
        // but a name may still only come before the first nested element's).
        let n0 = body.find("<Name>").ok_or("a <Body> without <Name>")?;
        let n1 = body[n0..].find("</Name>").ok_or("a <Name> is not closed")?;
        names.push(unescape(&body[n0 + 6..n0 + n1])?);
        rest = &rest[body_end + 7..];
    }
    Ok(names)
}

fn unescape(s: &str) -> Result<String, String> {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let semi = rest[i..]
            .find(';')
            .ok_or_else(|| format!("unterminated entity in {s:?}"))?;
        let ent = &rest[i + 1..i + semi];
        match ent {
            "amp" => out.push('&'),
            "lt" => out.push('<'),
            "gt" => out.push('>'),
            "quot" => out.push('"'),
            "apos" => out.push('\''),
            _ => {
                let code = ent
                    .strip_prefix("#x")
                    .map(|h| u32::from_str_radix(h, 16))
                    .or_else(|| ent.strip_prefix('#').map(|d| d.parse::<u32>()))
                    .and_then(|r| r.ok())
                    .and_then(char::from_u32)
                    .ok_or_else(|| format!("unknown entity &{ent}; in {s:?}"))?;
                out.push(code);
            }
        }
        rest = &rest[i + semi + 1..];
    }
    out.push_str(rest);
    Ok(out.trim().to_owned())
}

/// The XML QTM would answer `GetParameters 6D` with, for these body names (test support:
/// the fake server).
pub fn parameters_xml(names: &[String]) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
            .replace('\'', "&apos;")
    };
    let mut x = String::from("<QTM_Parameters_Ver_1.25>\n  <The_6D>\n");
    let _ = writeln!(x, "    <Bodies>{}</Bodies>", names.len());
    for n in names {
        let _ = writeln!(
            x,
            "    <Body>\n      <Name>{}</Name>\n      <Color R=\"255\" G=\"0\" B=\"0\"/>\n      <Points>\n        <Point X=\"0\" Y=\"0\" Z=\"0\" Virtual=\"0\" PhysicalId=\"0\"/>\n      </Points>\n    </Body>",
            esc(n)
        );
    }
    x.push_str("  </The_6D>\n</QTM_Parameters_Ver_1.25>\n");
    x
}

/// A rotation matrix (column by column, f32) as a unit quaternion `(x, y, z, w)` in f64,
/// or `None` if it is not close to a rotation (columns not unit within 5%, determinant not
/// within 5% of 1, or not finite).
pub fn quaternion(m: &[f32; 9]) -> Option<[f64; 4]> {
    let r = |row: usize, col: usize| f64::from(m[3 * col + row]);
    if m.iter().any(|x| !x.is_finite()) {
        return None;
    }
    for c in 0..3 {
        let n = (r(0, c).powi(2) + r(1, c).powi(2) + r(2, c).powi(2)).sqrt();
        if (n - 1.0).abs() > 0.05 {
            return None;
        }
    }
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1))
        - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    if (det - 1.0).abs() > 0.05 {
        return None;
    }
    // The largest of w, x, y, z first, for accuracy (Shepperd's method).
    let t = r(0, 0) + r(1, 1) + r(2, 2);
    let q = if t > 0.0 {
        let s = (t + 1.0).sqrt() * 2.0;
        [
            (r(2, 1) - r(1, 2)) / s,
            (r(0, 2) - r(2, 0)) / s,
            (r(1, 0) - r(0, 1)) / s,
            0.25 * s,
        ]
    } else if r(0, 0) > r(1, 1) && r(0, 0) > r(2, 2) {
        let s = (1.0 + r(0, 0) - r(1, 1) - r(2, 2)).sqrt() * 2.0;
        [
            0.25 * s,
            (r(0, 1) + r(1, 0)) / s,
            (r(0, 2) + r(2, 0)) / s,
            (r(2, 1) - r(1, 2)) / s,
        ]
    } else if r(1, 1) > r(2, 2) {
        let s = (1.0 + r(1, 1) - r(0, 0) - r(2, 2)).sqrt() * 2.0;
        [
            (r(0, 1) + r(1, 0)) / s,
            0.25 * s,
            (r(1, 2) + r(2, 1)) / s,
            (r(0, 2) - r(2, 0)) / s,
        ]
    } else {
        let s = (1.0 + r(2, 2) - r(0, 0) - r(1, 1)).sqrt() * 2.0;
        [
            (r(0, 2) + r(2, 0)) / s,
            (r(1, 2) + r(2, 1)) / s,
            0.25 * s,
            (r(1, 0) - r(0, 1)) / s,
        ]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    // One sign for one rotation: w >= 0.
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    Some(q.map(|x| sign * x / n))
}

/// The rotation matrix of a unit quaternion `(x, y, z, w)`, column by column (test
/// support: the fake server).
pub fn matrix(q: [f64; 4]) -> [f32; 9] {
    let [x, y, z, w] = q;
    let m = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    let mut out = [0f32; 9];
    for col in 0..3 {
        for row in 0..3 {
            out[3 * col + row] = m[row][col] as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame6d {
        Frame6d {
            timestamp_us: 1_234_567,
            frame_number: 42,
            drop_rate: 3,
            out_of_sync: 1,
            bodies: vec![
                Body6d {
                    position_mm: [100.0, -250.5, 700.25],
                    rotation: matrix([0.0, 0.0, (0.15f64).sin(), (0.15f64).cos()]),
                },
                Body6d {
                    position_mm: [f32::NAN; 3],
                    rotation: [f32::NAN; 9],
                },
            ],
        }
    }

    #[test]
    fn a_6d_frame_round_trips_through_the_framer() {
        let f = frame();
        let mut bytes = text_packet(COMMAND, WELCOME);
        bytes.extend(encode(DATA, &encode_6d(&f)));
        let mut framer = Framer::default();
        // Byte by byte, as TCP may deliver it.
        let mut got = Vec::new();
        for b in bytes {
            framer.push(&[b]);
            while let Some(p) = framer.next_packet().unwrap() {
                got.push(p);
            }
        }
        assert_eq!(got.len(), 2);
        assert_eq!((got[0].kind, got[0].text().as_str()), (COMMAND, WELCOME));
        let back = decode_6d(&got[1].payload).unwrap().unwrap();
        assert_eq!(back.frame_number, 42);
        assert_eq!(back.timestamp_us, 1_234_567);
        assert_eq!((back.drop_rate, back.out_of_sync), (3, 1));
        assert_eq!(back.bodies[0], f.bodies[0]);
        assert!(back.bodies[1].position_mm.iter().all(|x| x.is_nan()));
    }

    #[test]
    fn other_components_are_skipped_and_broken_packets_are_errors() {
        let f = frame();
        let six = encode_6d(&f);
        // A 3D component (type 1, 4 bytes of body) before the 6D one.
        let mut p = six[..12].to_vec();
        p.extend_from_slice(&2u32.to_le_bytes());
        p.extend_from_slice(&12u32.to_le_bytes());
        p.extend_from_slice(&1u32.to_le_bytes());
        p.extend_from_slice(&[0, 0, 0, 0]);
        p.extend_from_slice(&six[16..]);
        assert_eq!(decode_6d(&p).unwrap().unwrap().bodies[0], f.bodies[0]);
        // Only a 3D component: no 6D.
        let mut only3d = six[..12].to_vec();
        only3d.extend_from_slice(&1u32.to_le_bytes());
        only3d.extend_from_slice(&12u32.to_le_bytes());
        only3d.extend_from_slice(&1u32.to_le_bytes());
        only3d.extend_from_slice(&[0, 0, 0, 0]);
        assert_eq!(decode_6d(&only3d).unwrap(), None);
        // Every truncation is an error, never a panic.
        for n in 0..six.len() {
            assert!(decode_6d(&six[..n]).is_err(), "{n} bytes");
        }
        // A body count that does not fit, a negative one, a component larger than the packet.
        let mut big = six.clone();
        big[24..28].copy_from_slice(&1000i32.to_le_bytes());
        assert!(decode_6d(&big).is_err());
        big[24..28].copy_from_slice(&(-1i32).to_le_bytes());
        assert!(decode_6d(&big).is_err());
        let mut wide = six.clone();
        wide[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_6d(&wide).is_err());
        // A packet size below the header or huge: the stream is out of step.
        let mut fr = Framer::default();
        fr.push(&[4, 0, 0, 0, 1, 0, 0, 0]);
        assert!(fr.next_packet().is_err());
        let mut fr = Framer::default();
        fr.push(&[0xff, 0xff, 0xff, 0x7f, 1, 0, 0, 0]);
        assert!(fr.next_packet().is_err());
    }

    #[test]
    fn body_names_come_from_the_6d_parameters() {
        let names: Vec<String> = ["cf1", "cf 2", "a&b<c>\"'"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(body_names(&parameters_xml(&names)).unwrap(), names);
        assert_eq!(body_names(&parameters_xml(&[])).unwrap(), Vec::<String>::new());
        assert_eq!(
            body_names("<x><The_6D><Body><Name>&#x63;f&#49;</Name></Body></The_6D></x>").unwrap(),
            vec!["cf1".to_owned()]
        );
        for bad in [
            "<QTM_Parameters_Ver_1.25></QTM_Parameters_Ver_1.25>",
            "<The_6D><Body><Name>cf1</Name>",
            "<The_6D><Body><Color/></Body></The_6D>",
            "<The_6D><Body><Name>cf1</Body></The_6D>",
            "<The_6D><Body><Name>&bogus;</Name></Body></The_6D>",
        ] {
            assert!(body_names(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn matrices_and_quaternions_agree() {
        let mut state = 7u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let q = [rnd(), rnd(), rnd(), rnd()];
            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            let mut q = q.map(|x| x / n);
            if q[3] < 0.0 {
                q = q.map(|x| -x);
            }
            let back = quaternion(&matrix(q)).unwrap();
            for (a, b) in q.iter().zip(&back) {
                assert!((a - b).abs() < 1e-6, "{q:?} -> {back:?}");
            }
        }
        // A yaw of 0.3 rad: the first column is (cos, sin, 0).
        let m = matrix([0.0, 0.0, (0.15f64).sin(), (0.15f64).cos()]);
        assert!(
            (f64::from(m[0]) - 0.3f64.cos()).abs() < 1e-7 && (f64::from(m[1]) - 0.3f64.sin()).abs() < 1e-7
        );
        assert_eq!(quaternion(&[f32::NAN; 9]), None);
        assert_eq!(
            quaternion(&[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            None,
            "not unit"
        );
        assert_eq!(
            quaternion(&[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            None,
            "a reflection"
        );
    }
}
