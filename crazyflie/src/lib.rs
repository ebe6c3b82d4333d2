//! `skein-crazyflie`: the radio bridge that takes the simulated world's place on real
//! Crazyflies (issue 16). This crate holds the bridge's pure parts, each testable on exact
//! bytes without a radio:
//!
//! - [`frame`]: an agent's command, in its own yaw-unknown frame, into the world frame with
//!   that vehicle's mocap yaw (the agent never learns its yaw);
//! - [`packets`]: the CRTP packets the bridge writes, built on `crazyflie-link`'s `Packet`:
//!   the world-frame velocity setpoint, the hand-over to the high-level commander, the
//!   packed external-pose broadcast (one packet carries two vehicles) and the broadcast
//!   emergency stop;
//! - [`safety`]: the per-vehicle safety envelope (geofence, mocap loss, battery, the
//!   bridge's own command watchdog that acts before the firmware's 0.5 s).
//! - [`core`]: one radio's bridge logic, pure: what goes on the radio at each tick and for
//!   each mocap frame (setpoints, hand-over, take-off and landing, e-stop, packed poses).
//! - [`preflight`]: the checks before take-off (mocap rate and tracking per body, link
//!   latency and quality, battery, the firmware's supervisor), shared by the bridge, which
//!   takes off only once they pass, and `skein preflight`, which shows them.
//! - [`config`]: the configuration file (radios, vehicles, agents, mocap bodies, limits).
//!
//! And the process around them (`skein-crazyflie`): [`link`] (radio, USB and CrazySim-style
//! UDP links, broadcasts) and [`node`] (Zenoh in, radios out, telemetry).

pub mod config;
pub mod core;
pub mod frame;
pub mod link;
pub mod node;
pub mod packets;
pub mod preflight;
pub mod safety;

/// The link crate the packets are built on, for users of [`packets`].
pub use crazyflie_link;
