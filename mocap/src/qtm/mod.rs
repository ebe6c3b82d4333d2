//! Qualisys QTM, the second mocap vendor: `skein-qtm` connects to QTM's real-time server
//! (RT protocol 1.25 over TCP), streams the 6D component and publishes the same
//! [`MocapFrame`] as `skein-natnet` and the simulator's fake Vicon.
//!
//! - [`wire`]: the protocol, pure.
//! - [`frame`] (here): a 6D frame to a `MocapFrame`: millimetres to metres, the rotation
//!   matrix to an `(x, y, z, w)` quaternion, QTM's NaN for an untracked body to
//!   `occluded`, QTM's body order to the names of its 6D parameters.
//! - [`node`]: the process: handshake, streaming, reconnection, Zenoh out.
//! - [`fake`]: test support, a fake QTM server.

pub mod fake;
pub mod node;
pub mod wire;

use skein_protocol::{MocapBody, MocapFrame};

use crate::map::UpAxis;
use wire::Frame6d;

/// What a 6D frame held that could not go out.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    pub connects: u64,
    pub packets: u64,
    pub frames: u64,
    pub published: u64,
    /// Data packets that did not decode, or a stream out of step (then: reconnect).
    pub malformed: u64,
    /// Data packets without a 6D component (6D not enabled in QTM's output).
    pub no_6d: u64,
    /// Bodies whose pose is not finite and not all NaN, or whose matrix is no rotation.
    pub bad_poses: u64,
    /// Bodies beyond the names QTM's parameters gave.
    pub unknown_bodies: u64,
    /// QTM's error packets (an answer to a command it refused).
    pub errors: u64,
}

/// Turn a QTM position (metres, `up` the up axis) into Skein's Z-up world.
fn z_up(up: UpAxis, [x, y, z]: [f64; 3]) -> [f64; 3] {
    match up {
        UpAxis::Y => [x, -z, y],
        UpAxis::Z => [x, y, z],
    }
}

/// A 6D frame as a `MocapFrame`, body `k` under `names[k]`. QTM reports no latency in the
/// 6D stream: `latency_us` is 0 (the sensing service then back-dates nothing).
pub fn frame(f: &Frame6d, names: &[String], up: UpAxis, c: &mut Counters) -> MocapFrame {
    let mut bodies = Vec::with_capacity(f.bodies.len());
    for (k, b) in f.bodies.iter().enumerate() {
        let Some(name) = names.get(k) else {
            c.unknown_bodies += 1;
            continue;
        };
        let all_nan = b.position_mm.iter().chain(&b.rotation).all(|x| x.is_nan());
        if all_nan || b.position_mm.iter().any(|x| x.is_nan()) {
            // QTM's way of saying it does not see the body.
            bodies.push(MocapBody {
                name: name.clone(),
                position: [0.0; 3],
                quaternion: [0.0, 0.0, 0.0, 1.0],
                occluded: true,
            });
            continue;
        }
        let p = b.position_mm.map(|x| f64::from(x) / 1000.0);
        let q = wire::quaternion(&b.rotation);
        match q {
            Some(q) if p.iter().all(|x| x.is_finite()) => {
                let [qx, qy, qz] = z_up(up, [q[0], q[1], q[2]]);
                bodies.push(MocapBody {
                    name: name.clone(),
                    position: z_up(up, p),
                    quaternion: [qx, qy, qz, q[3]],
                    occluded: false,
                });
            }
            _ => c.bad_poses += 1,
        }
    }
    c.frames += 1;
    MocapFrame {
        frame_number: u64::from(f.frame_number),
        timestamp_us: f.timestamp_us.max(0) as u64,
        latency_us: 0,
        bodies,
    }
}

#[cfg(test)]
mod tests {
    use super::wire::{matrix, Body6d};
    use super::*;

    #[test]
    fn millimetres_matrices_and_nan_become_a_mocap_frame() {
        let yaw = 0.4f64;
        let q = [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()];
        let f = Frame6d {
            timestamp_us: 5_000_000,
            frame_number: 77,
            drop_rate: 0,
            out_of_sync: 0,
            bodies: vec![
                Body6d {
                    position_mm: [1500.0, -250.0, 700.0],
                    rotation: matrix(q),
                },
                Body6d {
                    position_mm: [f32::NAN; 3],
                    rotation: [f32::NAN; 9],
                },
                Body6d {
                    position_mm: [0.0; 3],
                    rotation: [3.0; 9],
                },
                Body6d {
                    position_mm: [1.0; 3],
                    rotation: matrix([0.0, 0.0, 0.0, 1.0]),
                },
            ],
        };
        let names: Vec<String> = ["cf1", "cf2", "cf3"].iter().map(|s| s.to_string()).collect();
        let mut c = Counters::default();
        let m = frame(&f, &names, UpAxis::Z, &mut c);
        assert_eq!((m.frame_number, m.timestamp_us, m.latency_us), (77, 5_000_000, 0));
        assert_eq!(m.bodies.len(), 2);
        assert_eq!(m.bodies[0].name, "cf1");
        assert_eq!(m.bodies[0].position, [1.5, -0.25, 0.7]);
        for (a, b) in m.bodies[0].quaternion.iter().zip(&q) {
            assert!((a - b).abs() < 1e-6);
        }
        assert!(m.bodies[1].occluded && m.bodies[1].name == "cf2");
        assert_eq!((c.bad_poses, c.unknown_bodies, c.frames), (1, 1, 1));
        // Y up: QTM's y is Skein's z.
        let m = frame(&f, &names, UpAxis::Y, &mut c);
        assert_eq!(m.bodies[0].position, [1.5, -0.7, -0.25]);
    }
}
