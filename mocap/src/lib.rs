//! `skein-mocap`: the mocap bridge for real motion capture (issue 16). OptiTrack NatNet
//! first: `skein-natnet` connects to Motive, decodes its frames with the `natnet` crate and
//! publishes the same [`MocapFrame`](skein_protocol::MocapFrame) the simulator's fake Vicon
//! publishes, on the same key, so `skein-sensing` runs unchanged.
//!
//! - [`map`]: the pure part, datagram in, frame out: Motive's Y-up axes to Skein's Z up,
//!   quaternion order, occlusion, names, frame number, timestamp, latency, and the
//!   counters of everything left out.
//! - [`node`]: the process around it: NatNet's command handshake and keepalives, unicast
//!   or multicast data, reconnection, Zenoh out through `skein-bus`.
//! - [`qtm`]: Qualisys QTM's real-time protocol, the second vendor (`skein-qtm`).
//! - [`recording`]: `--record` and `--replay`, a session's datagrams kept as received.
//! - [`fake`]: test support, a fake Motive on loopback built on the `natnet` crate's own
//!   encoders.

pub mod fake;
pub mod map;
pub mod node;
pub mod qtm;
pub mod recording;

/// The NatNet crate the bridge is built on, for its users (tests, emitters).
pub use natnet;
