//! The simulated world: vehicles, sensing, a fake motion-capture system, the mission
//! sequence and the clock. The deterministic core ([`world::World`]) knows nothing about
//! Zenoh; [`node`] wires it to the bus in lock-step or real-time mode, with the step
//! protocol itself in [`lockstep`]. The sensing service that turns mocap frames into
//! measurements is a crate and process of its own (`skein-sensing`).
//!
//! - [`vehicle`]: vehicle models (kinematic, first-order, [`quadrotor`]).
//! - [`firmware`]: take-off, landing and the command watchdog, vehicle-side.
//! - [`disturbance`]: wind, downwash and the command perturbations used as test instruments.
//! - [`sensing`]: what an agent's sensor reports (range, dropout, noise), computed
//!   directly by the world.
//! - [`mocap`]: the fake Vicon, with its faults.
//! - [`imu`]: a simulated IMU and each vehicle's gravity estimate (`[sensing.imu]`).
//! - [`metrics`]: formation error, separations, collisions.
//! - [`world`]: the mission (take-off, formation, landing) stepped at a fixed rate.
//! - [`gridlock`]: swarm gridlock from ground truth.
//! - [`faults`]: scripted sensing faults (stall, loss, latency).
//! - [`intake`]: checking commands and operator messages, with drop counters.
//! - [`lockstep`]: the lock-step step protocol as a state machine (who owes an answer,
//!   re-sends, early answers, deadlines), without the bus.
//! - [`node`]: the world process around it.
//! - [`timing`]: per-phase timers and real-time command lateness (`timing.json`).

pub mod disturbance;
pub mod faults;
pub mod firmware;
pub mod gridlock;
pub mod imu;
pub mod intake;
pub mod landing;
pub mod lockstep;
pub mod metrics;
pub mod mocap;
pub mod node;
pub mod outputs;
pub mod quadrotor;
pub mod sensing;
pub mod timing;
pub mod vehicle;
pub mod world;

pub use world::World;

// The sensing crate's geometry, under the names the simulator has always used.
pub use skein_sensing::{frames, load_scenario, nearby};
