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

pub mod frame;
pub mod packets;
pub mod safety;
