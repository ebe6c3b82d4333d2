//! The firmware's side of the CRTP services `crazyflie-lib` talks to, for one vehicle:
//! enough to let `Crazyflie::connect_from_link` through and to serve the bridge.
//!
//! - platform (port 13): the protocol version;
//! - log (port 5): a TOC of one variable, `pm.vbat` (float), and log blocks streamed at
//!   their period;
//! - param (2) and memory (4): empty;
//! - link (15): echo (the bridge's latency ping);
//! - supervisor (9): the state bitfield.
//!
//! Everything else is for the vehicle model ([`crate::world`]).

use crazyflie_link::Packet;

pub const PROTOCOL_VERSION: u8 = 12;
const PLATFORM_PORT: u8 = 13;
const PARAM_PORT: u8 = 2;
const MEMORY_PORT: u8 = 4;
const LOG_PORT: u8 = 5;
const LINK_PORT: u8 = 15;
const SUPERVISOR_PORT: u8 = 9;

const TOC_GET_ITEM: u8 = 2;
const TOC_INFO: u8 = 3;
const LOG_DELETE: u8 = 2;
const LOG_START: u8 = 3;
const LOG_STOP: u8 = 4;
const LOG_RESET: u8 = 5;
const LOG_CREATE: u8 = 6;
const LOG_APPEND: u8 = 7;
const SUPERVISOR_GET_STATE: u8 = 0x0C;
/// The only log variable: (group, name, type 7 = float).
const LOG_TOC: [(&str, &str, u8); 1] = [("pm", "vbat", 7)];
/// Any CRC: the bridge keeps no TOC cache.
const TOC_CRC: u32 = 0x5EC0_0016;
const ENOENT: u8 = 2;

/// Supervisor bits (`crazyflie-lib`'s `SupervisorInfo`).
pub const SUP_CAN_FLY: u16 = 1 << 3;
pub const SUP_IS_FLYING: u16 = 1 << 4;
pub const SUP_IS_LOCKED: u16 = 1 << 6;
pub const SUP_IS_CRASHED: u16 = 1 << 7;

#[derive(Debug, Clone)]
struct Block {
    id: u8,
    vars: Vec<u16>,
    period_ms: u64,
    started: bool,
    next_ms: u64,
}

/// One vehicle's service state.
#[derive(Debug, Default)]
pub struct Services {
    blocks: Vec<Block>,
}

impl Services {
    /// The answers to an uplink packet (none for what the services do not handle).
    pub fn answer(&mut self, pk: &Packet, supervisor_bits: u16, now_ms: u64) -> Vec<Packet> {
        let d = pk.get_data();
        let (port, ch) = (pk.get_port(), pk.get_channel());
        let Some(&cmd) = d.first() else {
            return Vec::new();
        };
        let reply = |data: Vec<u8>| vec![Packet::new(port, ch, data)];
        match (port, ch) {
            (PLATFORM_PORT, 1) if cmd == 0 => reply(vec![0, PROTOCOL_VERSION]),
            (LINK_PORT, 0) => reply(d.to_vec()),
            (SUPERVISOR_PORT, 0) if cmd == SUPERVISOR_GET_STATE => {
                let b = supervisor_bits.to_le_bytes();
                reply(vec![SUPERVISOR_GET_STATE | 0x80, b[0], b[1]])
            }
            (LOG_PORT, 0) if cmd == TOC_INFO => {
                let mut r = vec![TOC_INFO];
                r.extend_from_slice(&(LOG_TOC.len() as u16).to_le_bytes());
                r.extend_from_slice(&TOC_CRC.to_le_bytes());
                r.extend_from_slice(&[16, 16]);
                reply(r)
            }
            (LOG_PORT, 0) if cmd == TOC_GET_ITEM && d.len() >= 3 => {
                let id = u16::from_le_bytes([d[1], d[2]]);
                match LOG_TOC.get(id as usize) {
                    Some((group, name, ty)) => {
                        let mut r = vec![TOC_GET_ITEM, d[1], d[2], *ty];
                        r.extend_from_slice(group.as_bytes());
                        r.push(0);
                        r.extend_from_slice(name.as_bytes());
                        r.push(0);
                        reply(r)
                    }
                    None => Vec::new(),
                }
            }
            (LOG_PORT, 1) => self.log_control(d, now_ms).map(reply).unwrap_or_default(),
            // Param and memory: an empty TOC (0 items, CRC 0) and no memories; the
            // handshake asks for nothing else.
            (PARAM_PORT | MEMORY_PORT, 0 | 1) => {
                let mut r = vec![cmd];
                r.resize(8, 0);
                reply(r)
            }
            _ => Vec::new(),
        }
    }

    fn log_control(&mut self, d: &[u8], now_ms: u64) -> Option<Vec<u8>> {
        let cmd = d[0];
        if cmd == LOG_RESET {
            self.blocks.clear();
            return Some(vec![LOG_RESET, 0, 0]);
        }
        let id = *d.get(1)?;
        let status = match cmd {
            LOG_CREATE => {
                self.blocks.retain(|b| b.id != id);
                self.blocks.push(Block {
                    id,
                    vars: Vec::new(),
                    period_ms: 100,
                    started: false,
                    next_ms: 0,
                });
                0
            }
            LOG_APPEND if d.len() >= 5 => {
                let var = u16::from_le_bytes([d[3], d[4]]);
                match self.blocks.iter_mut().find(|b| b.id == id) {
                    Some(b) if (var as usize) < LOG_TOC.len() => {
                        b.vars.push(var);
                        0
                    }
                    _ => ENOENT,
                }
            }
            LOG_START if d.len() >= 3 => match self.blocks.iter_mut().find(|b| b.id == id) {
                Some(b) => {
                    b.period_ms = d[2] as u64 * 10;
                    b.started = true;
                    b.next_ms = now_ms;
                    0
                }
                None => ENOENT,
            },
            LOG_STOP => match self.blocks.iter_mut().find(|b| b.id == id) {
                Some(b) => {
                    b.started = false;
                    0
                }
                None => ENOENT,
            },
            LOG_DELETE => {
                self.blocks.retain(|b| b.id != id);
                0
            }
            _ => return None,
        };
        Some(vec![cmd, id, status])
    }

    /// Log data due by `now_ms` (`vbat` is the only variable).
    pub fn due_logs(&mut self, now_ms: u64, vbat: f32) -> Vec<Packet> {
        let mut out = Vec::new();
        for b in &mut self.blocks {
            if !b.started || b.period_ms == 0 || now_ms < b.next_ms {
                continue;
            }
            b.next_ms = now_ms + b.period_ms;
            let mut d = vec![b.id];
            d.extend_from_slice(&((now_ms as u32) & 0x00FF_FFFF).to_le_bytes()[..3]);
            for _ in &b.vars {
                d.extend_from_slice(&vbat.to_le_bytes());
            }
            out.push(Packet::new(LOG_PORT, 2, d));
        }
        out
    }
}
