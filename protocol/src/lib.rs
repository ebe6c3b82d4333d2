//! Skein's wire protocol, in one place: Zenoh key expressions ([`keys`]) and the
//! postcard-encoded messages that travel on them ([`msg`]), with their validation
//! ([`codec`]).
//!
//! Data flow (each arrow is one key; no process shares memory with another):
//!
//! ```text
//!  world/sensing ──sensing(i)──▶ agent i ──cmd_vel(i)──▶ world
//!        │                         ▲
//!        └──world/state──▶ observers            operator ──▶ world (take off, land, e-stop)
//! ```
//!
//! Agents never subscribe to another agent's keys: the paper assumes no communication
//! between agents, and the key layout (plus the router ACL in deployments) enforces it.
//!
//! Every payload is `postcard((PROTOCOL_VERSION, body))`. A receiver checks the version,
//! the size, that the bytes are fully consumed, and that numbers are finite and sane
//! before it acts on a message; anything else is dropped and counted, never trusted.

pub mod codec;
pub mod keys;
pub mod msg;

pub use codec::{decode, encode, encode_into, DecodeError, Validate};
pub use keys::{KeyError, Keys};
pub use msg::*;

/// Bumped on any incompatible change to a message layout or key.
pub const PROTOCOL_VERSION: u16 = 4;
