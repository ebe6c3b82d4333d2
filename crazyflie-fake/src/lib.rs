//! Test support for the radio bridge (issue 16): a fake Crazyflie firmware. The process
//! (`skein-fake-crazyflie`) serves every vehicle of a scenario over CrazySim-style UDP:
//!
//! - [`protocol`]: the CRTP services `crazyflie-lib` talks to (connect handshake, log of
//!   `pm.vbat`, echo, supervisor bits);
//! - [`world`]: Skein's vehicle model and firmware (with the real Crazyflie supervisor's
//!   watchdog) flown by what arrives on the radio.
//!
//! It publishes the vehicles' mocap on Zenoh with the simulator's fake Vicon, and records
//! everything it hears, so tests can assert on the exact bytes.

pub mod protocol;
pub mod world;
