//! The CRTP packets the bridge writes itself. Layouts are the firmware's (checked against
//! `crazyflie-firmware`'s `crtp_commander_generic.c` and `crtp_localization_service.c`, and
//! against the packets `crazyflie-lib` 0.8 builds for the same commands):
//!
//! | packet | port | channel | data |
//! |---|---|---|---|
//! | velocity setpoint, world frame | 7 | 0 | `08`, vx vy vz (m/s) yaw rate (deg/s), f32 LE: 17 bytes |
//! | notify setpoint stop (hand over to the high-level commander) | 7 | 1 | `00`, remain valid (ms) u32 LE |
//! | packed external poses (broadcast) | 6 | 1 | `09`, then per vehicle: id u8, x y z i16 LE (mm), quaternion u32 LE (compressed): 11 bytes, 2 per packet |
//! | emergency stop (broadcast) | 6 | 1 | `03` |
//! | high-level take-off | 8 | 0 | `07`, group u8, height f32, yaw f32, use current yaw u8, duration f32 |
//! | high-level land | 8 | 0 | `08`, the same fields as take-off |
//! | high-level go-to (hold a point) | 8 | 0 | `0C`, group, relative u8, linear u8, x y z yaw duration f32 |
//! | high-level stop (motors off) | 8 | 0 | `03`, group |
//! | emergency stop (unicast, supervisor) | 9 | 1 | `03` |
//!
//! The packed pose is how one radio serves many vehicles: every vehicle on a channel hears
//! every broadcast and keeps the item whose id is the last byte of its own address.

use crazyflie_link::Packet;

pub const GENERIC_SETPOINT_PORT: u8 = 7;
pub const SETPOINT_CHANNEL: u8 = 0;
pub const META_CHANNEL: u8 = 1;
pub const TYPE_VELOCITY_WORLD: u8 = 8;
pub const TYPE_NOTIFY_SETPOINT_STOP: u8 = 0;
pub const LOCALIZATION_PORT: u8 = 6;
pub const LOCALIZATION_GENERIC_CHANNEL: u8 = 1;
pub const TYPE_EXT_POSE_PACKED: u8 = 9;
pub const TYPE_EMERGENCY_STOP: u8 = 3;
pub const HL_COMMANDER_PORT: u8 = 8;
pub const HL_TAKEOFF: u8 = 7;
pub const HL_LAND: u8 = 8;
pub const HL_STOP: u8 = 3;
pub const HL_GO_TO: u8 = 12;
pub const SUPERVISOR_PORT: u8 = 9;
pub const SUPERVISOR_COMMAND_CHANNEL: u8 = 1;
pub const SUPERVISOR_EMERGENCY_STOP: u8 = 3;
/// CRTP payload limit (bytes after the header).
pub const CRTP_MAX_DATA: usize = 30;
/// One packed pose item: id, 3 x i16, u32.
pub const PACKED_POSE_ITEM: usize = 11;
/// Items per packet: (30 - 1 type byte) / 11.
pub const POSES_PER_PACKET: usize = (CRTP_MAX_DATA - 1) / PACKED_POSE_ITEM;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PacketError {
    #[error("vehicle {id}: pose is not finite")]
    NotFinite { id: u8 },
    #[error("vehicle {id}: position {pos_m:?} m is outside the packed range (+-32.767 m)")]
    OutOfRange { id: u8, pos_m: [f64; 3] },
}

/// `setpoint_velocity_world`: a world-frame velocity (m/s) and a yaw rate (deg/s). The
/// bridge always sends yaw rate 0: the formation law does not steer heading.
pub fn velocity_world(v: [f64; 3], yaw_rate_dps: f64) -> Packet {
    let mut d = Vec::with_capacity(17);
    d.push(TYPE_VELOCITY_WORLD);
    for c in [v[0], v[1], v[2], yaw_rate_dps] {
        d.extend_from_slice(&(c as f32).to_le_bytes());
    }
    Packet::new(GENERIC_SETPOINT_PORT, SETPOINT_CHANNEL, d)
}

/// Tell the firmware the low-level setpoint stream stops; the last one stays valid for
/// `remain_valid_ms`, then the high-level commander takes over (its hold or land).
pub fn notify_setpoint_stop(remain_valid_ms: u32) -> Packet {
    let mut d = vec![TYPE_NOTIFY_SETPOINT_STOP];
    d.extend_from_slice(&remain_valid_ms.to_le_bytes());
    Packet::new(GENERIC_SETPOINT_PORT, META_CHANNEL, d)
}

/// The broadcast emergency stop: every vehicle on the channel stops its motors.
pub fn emergency_stop_broadcast() -> Packet {
    Packet::new(
        LOCALIZATION_PORT,
        LOCALIZATION_GENERIC_CHANNEL,
        vec![TYPE_EMERGENCY_STOP],
    )
}

/// High-level take-off to `height` (m, world z) over `duration_s`, keeping the current
/// yaw, for every group (the bridge addresses one vehicle per link).
pub fn hl_takeoff(height: f32, duration_s: f32) -> Packet {
    hl_vertical(HL_TAKEOFF, height, duration_s)
}

/// High-level land to `height` (m) over `duration_s`, keeping the current yaw.
pub fn hl_land(height: f32, duration_s: f32) -> Packet {
    hl_vertical(HL_LAND, height, duration_s)
}

fn hl_vertical(kind: u8, height: f32, duration_s: f32) -> Packet {
    let mut d = vec![kind, 0];
    d.extend_from_slice(&height.to_le_bytes());
    d.extend_from_slice(&0f32.to_le_bytes());
    d.push(1);
    d.extend_from_slice(&duration_s.to_le_bytes());
    Packet::new(HL_COMMANDER_PORT, 0, d)
}

/// High-level go-to an absolute world point with heading `yaw` (rad) over `duration_s`:
/// how the bridge makes the high-level commander hold where the vehicle is.
pub fn hl_go_to(pos: [f32; 3], yaw: f32, duration_s: f32) -> Packet {
    let mut d = vec![HL_GO_TO, 0, 0, 0];
    for c in [pos[0], pos[1], pos[2], yaw, duration_s] {
        d.extend_from_slice(&c.to_le_bytes());
    }
    Packet::new(HL_COMMANDER_PORT, 0, d)
}

/// High-level stop: the plan ends and the motors stop (sent after a landing).
pub fn hl_stop() -> Packet {
    Packet::new(HL_COMMANDER_PORT, 0, vec![HL_STOP, 0])
}

/// The supervisor's emergency stop, to one vehicle.
pub fn emergency_stop_unicast() -> Packet {
    Packet::new(
        SUPERVISOR_PORT,
        SUPERVISOR_COMMAND_CHANNEL,
        vec![SUPERVISOR_EMERGENCY_STOP],
    )
}

/// What an uplink packet asks of the firmware, as far as a bridge or a fake firmware
/// cares. The inverse of the builders above; anything else is `Other`, and a packet of a
/// known kind with the wrong length is `Malformed` (never a panic).
#[derive(Debug, Clone, PartialEq)]
pub enum Uplink {
    VelocityWorld {
        v: [f32; 3],
        yaw_rate_dps: f32,
    },
    NotifySetpointStop {
        remain_valid_ms: u32,
    },
    TakeOff {
        height: f32,
        duration_s: f32,
    },
    Land {
        height: f32,
        duration_s: f32,
    },
    GoTo {
        pos: [f32; 3],
        yaw: f32,
        duration_s: f32,
        relative: bool,
    },
    Stop,
    PackedPoses(Vec<DecodedPose>),
    /// Broadcast (localization) or unicast (supervisor) emergency stop.
    EmergencyStop,
    Malformed,
    Other,
}

/// One item of a packed-pose broadcast, decoded: millimetres back to metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedPose {
    pub id: u8,
    pub pos_m: [f64; 3],
    pub quat_xyzw: [f64; 4],
}

fn f32_at(d: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

pub fn decode(p: &Packet) -> Uplink {
    let d = p.get_data();
    let Some(&kind) = d.first() else {
        return Uplink::Other;
    };
    let need = |n: usize, u: Uplink| if d.len() == n { u } else { Uplink::Malformed };
    match (p.get_port(), p.get_channel(), kind) {
        (GENERIC_SETPOINT_PORT, SETPOINT_CHANNEL, TYPE_VELOCITY_WORLD) => {
            if d.len() != 17 {
                return Uplink::Malformed;
            }
            Uplink::VelocityWorld {
                v: [f32_at(d, 1), f32_at(d, 5), f32_at(d, 9)],
                yaw_rate_dps: f32_at(d, 13),
            }
        }
        (GENERIC_SETPOINT_PORT, META_CHANNEL, TYPE_NOTIFY_SETPOINT_STOP) => {
            if d.len() != 5 {
                return Uplink::Malformed;
            }
            Uplink::NotifySetpointStop {
                remain_valid_ms: u32::from_le_bytes([d[1], d[2], d[3], d[4]]),
            }
        }
        (HL_COMMANDER_PORT, 0, HL_TAKEOFF | HL_LAND) => {
            if d.len() != 15 {
                return Uplink::Malformed;
            }
            let (height, duration_s) = (f32_at(d, 2), f32_at(d, 11));
            if kind == HL_TAKEOFF {
                Uplink::TakeOff { height, duration_s }
            } else {
                Uplink::Land { height, duration_s }
            }
        }
        (HL_COMMANDER_PORT, 0, HL_GO_TO) => {
            if d.len() != 24 {
                return Uplink::Malformed;
            }
            Uplink::GoTo {
                pos: [f32_at(d, 4), f32_at(d, 8), f32_at(d, 12)],
                yaw: f32_at(d, 16),
                duration_s: f32_at(d, 20),
                relative: d[2] != 0,
            }
        }
        (HL_COMMANDER_PORT, 0, HL_STOP) => need(2, Uplink::Stop),
        (SUPERVISOR_PORT, SUPERVISOR_COMMAND_CHANNEL, SUPERVISOR_EMERGENCY_STOP) => {
            need(1, Uplink::EmergencyStop)
        }
        (LOCALIZATION_PORT, LOCALIZATION_GENERIC_CHANNEL, TYPE_EMERGENCY_STOP) => {
            need(1, Uplink::EmergencyStop)
        }
        (LOCALIZATION_PORT, LOCALIZATION_GENERIC_CHANNEL, TYPE_EXT_POSE_PACKED) => {
            let items = &d[1..];
            if items.is_empty() || !items.len().is_multiple_of(PACKED_POSE_ITEM) {
                return Uplink::Malformed;
            }
            Uplink::PackedPoses(
                items
                    .chunks(PACKED_POSE_ITEM)
                    .map(|c| {
                        let mm = |k: usize| i16::from_le_bytes([c[1 + 2 * k], c[2 + 2 * k]]) as f64 / 1000.0;
                        DecodedPose {
                            id: c[0],
                            pos_m: [mm(0), mm(1), mm(2)],
                            quat_xyzw: quat_decompress(u32::from_le_bytes([c[7], c[8], c[9], c[10]])),
                        }
                    })
                    .collect(),
            )
        }
        _ => Uplink::Other,
    }
}

/// One vehicle's pose for the broadcast: `id` is the last byte of its radio address.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PackedPose {
    pub id: u8,
    pub pos_m: [f64; 3],
    /// (x, y, z, w), the firmware's order.
    pub quat_xyzw: [f64; 4],
}

/// Pack poses two to a packet. A pose that cannot be encoded (non-finite, or beyond the
/// i16-millimetre range) is left out and reported, so one bad body never blocks the others.
pub fn packed_poses(poses: &[PackedPose]) -> (Vec<Packet>, Vec<PacketError>) {
    let mut errors = Vec::new();
    let mut items: Vec<[u8; PACKED_POSE_ITEM]> = Vec::with_capacity(poses.len());
    for p in poses {
        match pose_item(p) {
            Ok(item) => items.push(item),
            Err(e) => errors.push(e),
        }
    }
    let packets = items
        .chunks(POSES_PER_PACKET)
        .map(|chunk| {
            let mut d = Vec::with_capacity(1 + chunk.len() * PACKED_POSE_ITEM);
            d.push(TYPE_EXT_POSE_PACKED);
            chunk.iter().for_each(|i| d.extend_from_slice(i));
            Packet::new(LOCALIZATION_PORT, LOCALIZATION_GENERIC_CHANNEL, d)
        })
        .collect();
    (packets, errors)
}

fn pose_item(p: &PackedPose) -> Result<[u8; PACKED_POSE_ITEM], PacketError> {
    if p.pos_m.iter().chain(&p.quat_xyzw).any(|c| !c.is_finite()) {
        return Err(PacketError::NotFinite { id: p.id });
    }
    let mut item = [0u8; PACKED_POSE_ITEM];
    item[0] = p.id;
    for k in 0..3 {
        let mm = (p.pos_m[k] * 1000.0).round();
        if !(i16::MIN as f64..=i16::MAX as f64).contains(&mm) {
            return Err(PacketError::OutOfRange {
                id: p.id,
                pos_m: p.pos_m,
            });
        }
        item[1 + 2 * k..3 + 2 * k].copy_from_slice(&(mm as i16).to_le_bytes());
    }
    let q = quat_compress(p.quat_xyzw).ok_or(PacketError::NotFinite { id: p.id })?;
    item[7..11].copy_from_slice(&q.to_le_bytes());
    Ok(item)
}

/// The firmware's 32-bit quaternion: "smallest three". The index of the largest component
/// (by magnitude) in the top two bits, then the other three in order, 10 bits each: a sign
/// bit and a 9-bit magnitude scaled so that 1/sqrt(2) (the largest the second-largest can
/// be) is 511. The largest is made positive first (q and -q are the same rotation), so its
/// sign need not be sent. `None` for a zero or non-finite quaternion.
pub fn quat_compress(q: [f64; 4]) -> Option<u32> {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    if !n.is_finite() || n < 1e-9 {
        return None;
    }
    let q = q.map(|c| c / n);
    // The first of equal largest components wins, as in the firmware's encoder.
    let mut largest = 0;
    for i in 1..4 {
        if q[i].abs() > q[largest].abs() {
            largest = i;
        }
    }
    let negate = q[largest] < 0.0;
    let mut out = largest as u32;
    for (i, &c) in q.iter().enumerate() {
        if i == largest {
            continue;
        }
        let sign = ((c < 0.0) != negate) as u32;
        let mag = (511.0 * (c.abs() / std::f64::consts::FRAC_1_SQRT_2) + 0.5).min(511.0) as u32;
        out = (out << 10) | (sign << 9) | mag;
    }
    Some(out)
}

/// The inverse of [`quat_compress`], as the firmware decodes it (used by the fake firmware
/// and the tests).
pub fn quat_decompress(c: u32) -> [f64; 4] {
    let largest = (c >> 30) as usize;
    let mut q = [0.0; 4];
    let mut bits = c;
    let mut sum = 0.0;
    for i in (0..4).rev() {
        if i == largest {
            continue;
        }
        let mag = (bits & 0x1ff) as f64 * std::f64::consts::FRAC_1_SQRT_2 / 511.0;
        let neg = bits & 0x200 != 0;
        q[i] = if neg { -mag } else { mag };
        sum += mag * mag;
        bits >>= 10;
    }
    q[largest] = (1.0 - sum).max(0.0).sqrt();
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(p: &Packet) -> Vec<u8> {
        p.clone().into()
    }

    #[test]
    fn velocity_setpoint_is_port_7_channel_0_type_8_and_four_le_floats() {
        let p = velocity_world([0.25, -0.5, 1.0], 0.0);
        // Header pppp00cc: port 7, channel 0.
        let mut want = vec![0x70, 0x08];
        want.extend_from_slice(&[0x00, 0x00, 0x80, 0x3e]); // 0.25f32
        want.extend_from_slice(&[0x00, 0x00, 0x00, 0xbf]); // -0.5f32
        want.extend_from_slice(&[0x00, 0x00, 0x80, 0x3f]); // 1.0f32
        want.extend_from_slice(&[0x00, 0x00, 0x00, 0x00]); // yaw rate 0
        assert_eq!(bytes(&p), want);
        assert_eq!(p.get_data().len(), 17);
    }

    #[test]
    fn notify_stop_and_emergency_stop_bytes() {
        assert_eq!(bytes(&notify_setpoint_stop(100)), vec![0x71, 0x00, 100, 0, 0, 0]);
        assert_eq!(bytes(&emergency_stop_broadcast()), vec![0x61, 0x03]);
    }

    #[test]
    fn packed_poses_are_two_per_packet_in_millimetres() {
        let ident = [0.0, 0.0, 0.0, 1.0];
        let poses: Vec<PackedPose> = (0..5)
            .map(|i| PackedPose {
                id: 0xE0 + i,
                pos_m: [0.5 * i as f64, -1.234, 0.7],
                quat_xyzw: ident,
            })
            .collect();
        let (packets, errors) = packed_poses(&poses);
        assert!(errors.is_empty());
        assert_eq!(packets.len(), 3, "5 vehicles -> 2 + 2 + 1");
        assert_eq!(POSES_PER_PACKET, 2);
        let b = bytes(&packets[0]);
        assert_eq!(b.len(), 1 + 1 + 2 * 11);
        assert_eq!(&b[..2], &[0x61, 0x09]);
        // Vehicle 0xE0 at (0, -1.234, 0.7): 0 mm, -1234 mm, 700 mm, identity (w largest:
        // index 3, the rest zero).
        let mut item0 = vec![0xE0, 0x00, 0x00];
        item0.extend_from_slice(&(-1234i16).to_le_bytes());
        item0.extend_from_slice(&700i16.to_le_bytes());
        item0.extend_from_slice(&(3u32 << 30).to_le_bytes());
        assert_eq!(&b[2..13], &item0[..]);
        assert_eq!(b[13], 0xE1);
        assert_eq!(&b[14..16], &500i16.to_le_bytes());
        assert_eq!(bytes(&packets[2]).len(), 2 + 11, "the last packet carries one");
        assert!(packets.iter().all(|p| p.get_data().len() <= CRTP_MAX_DATA));
    }

    #[test]
    fn quaternion_compression_matches_the_bit_layout_and_round_trips() {
        // 90 degrees of yaw: (0, 0, s, s) with s = 1/sqrt(2). The largest is found first
        // (index 2); x, y are 0 and w is s -> 511 with sign 0.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let c = quat_compress([0.0, 0.0, s, s]).unwrap();
        assert_eq!(c, (2 << 30) | 511);
        // A negative largest flips every sign: -q decodes to q. (Zero components of -q get
        // a sign bit, as in the firmware's encoder; -0 and 0 decode alike.)
        let neg = quat_compress([0.0, 0.0, -s, -s]).unwrap();
        assert_eq!(neg, (2 << 30) | (1 << 29) | (1 << 19) | 511);
        assert_eq!(quat_decompress(neg), quat_decompress(c));
        let mut worst: f64 = 0.0;
        for k in 0..200 {
            let t = k as f64 * 0.37;
            let q = [
                t.sin() * 0.3,
                (1.7 * t).cos() * 0.2,
                (0.3 * t).sin(),
                (0.9 * t).cos(),
            ];
            let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            let q = q.map(|c| c / n);
            let d = quat_decompress(quat_compress(q).unwrap());
            let dot = (0..4).map(|i| q[i] * d[i]).sum::<f64>().abs();
            worst = worst.max(2.0 * dot.min(1.0).acos());
        }
        assert!(
            worst.to_degrees() < 0.3,
            "9 bits per element: {} deg",
            worst.to_degrees()
        );
    }

    #[test]
    fn high_level_commander_bytes() {
        let t = bytes(&hl_takeoff(0.7, 2.0));
        let mut want = vec![0x80, 0x07, 0x00];
        want.extend_from_slice(&0.7f32.to_le_bytes());
        want.extend_from_slice(&0f32.to_le_bytes());
        want.push(1);
        want.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(t, want);
        let l = bytes(&hl_land(0.0, 2.5));
        assert_eq!(&l[..3], &[0x80, 0x08, 0x00]);
        assert_eq!(l.len(), 16);
        assert_eq!(bytes(&hl_stop()), vec![0x80, 0x03, 0x00]);
        assert_eq!(bytes(&emergency_stop_unicast()), vec![0x91, 0x03]);
        let g = bytes(&hl_go_to([0.5, -1.0, 0.7], 0.25, 0.5));
        assert_eq!(&g[..5], &[0x80, 0x0C, 0x00, 0x00, 0x00]);
        assert_eq!(&g[5..9], &0.5f32.to_le_bytes());
        assert_eq!(&g[21..25], &0.5f32.to_le_bytes());
    }

    #[test]
    fn decode_is_the_inverse_of_every_builder_and_never_panics() {
        assert_eq!(
            decode(&velocity_world([0.25, -0.5, 1.0], 0.0)),
            Uplink::VelocityWorld {
                v: [0.25, -0.5, 1.0],
                yaw_rate_dps: 0.0
            }
        );
        assert_eq!(
            decode(&notify_setpoint_stop(100)),
            Uplink::NotifySetpointStop { remain_valid_ms: 100 }
        );
        assert_eq!(
            decode(&hl_takeoff(0.7, 2.0)),
            Uplink::TakeOff {
                height: 0.7,
                duration_s: 2.0
            }
        );
        assert_eq!(
            decode(&hl_land(0.0, 2.5)),
            Uplink::Land {
                height: 0.0,
                duration_s: 2.5
            }
        );
        assert_eq!(
            decode(&hl_go_to([0.5, -1.0, 0.7], 0.25, 0.5)),
            Uplink::GoTo {
                pos: [0.5, -1.0, 0.7],
                yaw: 0.25,
                duration_s: 0.5,
                relative: false
            }
        );
        assert_eq!(decode(&hl_stop()), Uplink::Stop);
        assert_eq!(decode(&emergency_stop_broadcast()), Uplink::EmergencyStop);
        assert_eq!(decode(&emergency_stop_unicast()), Uplink::EmergencyStop);
        let pose = PackedPose {
            id: 0xE3,
            pos_m: [1.234, -0.5, 0.7],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let (pk, _) = packed_poses(&[pose, PackedPose { id: 0xE4, ..pose }]);
        match decode(&pk[0]) {
            Uplink::PackedPoses(items) => {
                assert_eq!(items.len(), 2);
                assert_eq!(items[0].id, 0xE3);
                assert_eq!(items[1].id, 0xE4);
                for k in 0..3 {
                    assert!((items[0].pos_m[k] - pose.pos_m[k]).abs() < 1e-9);
                }
                assert_eq!(items[0].quat_xyzw, [0.0, 0.0, 0.0, 1.0]);
            }
            other => panic!("{other:?}"),
        }
        // Every truncation of every packet decodes to something, never a panic; a known
        // kind cut short is Malformed.
        for p in [
            velocity_world([0.1, 0.2, 0.3], 0.0),
            hl_takeoff(0.7, 2.0),
            hl_go_to([0.0; 3], 0.0, 0.5),
            pk[0].clone(),
        ] {
            let d = p.get_data().to_vec();
            for cut in 1..d.len() {
                let short = Packet::new(p.get_port(), p.get_channel(), d[..cut].to_vec());
                let whole_items =
                    d[0] == TYPE_EXT_POSE_PACKED && cut > 1 && (cut - 1) % PACKED_POSE_ITEM == 0;
                if whole_items {
                    assert!(matches!(decode(&short), Uplink::PackedPoses(v) if v.len() == 1));
                } else {
                    assert_eq!(decode(&short), Uplink::Malformed, "{:?} cut at {cut}", d);
                }
            }
        }
        assert_eq!(decode(&Packet::new(7, 0, vec![])), Uplink::Other);
        assert_eq!(decode(&Packet::new(3, 0, vec![1, 2])), Uplink::Other);
    }

    #[test]
    fn bad_poses_are_left_out_and_reported_never_sent() {
        let ok = PackedPose {
            id: 1,
            pos_m: [0.0; 3],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let nan = PackedPose {
            id: 2,
            pos_m: [f64::NAN, 0.0, 0.0],
            ..ok
        };
        let far = PackedPose {
            id: 3,
            pos_m: [40.0, 0.0, 0.0],
            ..ok
        };
        let zero_q = PackedPose {
            id: 4,
            quat_xyzw: [0.0; 4],
            ..ok
        };
        let (packets, errors) = packed_poses(&[nan, ok, far, zero_q]);
        assert_eq!(packets.len(), 1);
        assert_eq!(bytes(&packets[0])[2], 1, "only the good pose is sent");
        assert_eq!(errors.len(), 3);
        assert!(matches!(errors[1], PacketError::OutOfRange { id: 3, .. }));
    }
}
