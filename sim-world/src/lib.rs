//! The simulated world: vehicles, the sensing service, the mission sequence and the
//! clock. The deterministic core ([`world::World`]) knows nothing about Zenoh; [`node`]
//! wires it to the bus in lock-step or real-time mode.
//!
//! - [`vehicle`]: vehicle models (kinematic for now) with the firmware-like command
//!   watchdog.
//! - [`sensing`]: what each agent's sensor reports: neighbours' relative positions in the
//!   agent's own frame, with noise.
//! - [`metrics`]: formation error, separations, collisions.
//! - [`world`]: the mission (take-off, formation, landing) stepped at a fixed rate.
//! - [`node`]: the process around it.
//! - [`nearby`]: other vehicles close to an agent, reported for its collision avoidance.
//! - [`gridlock`]: swarm gridlock from ground truth.
//! - [`faults`]: scripted sensing faults (stall, loss, latency).
//! - [`intake`]: checking commands and operator messages, with drop counters.
//! - [`timing`]: per-phase timers and real-time command lateness (`timing.json`).

pub mod faults;
pub mod gridlock;
pub mod intake;
pub mod metrics;
pub mod nearby;
pub mod node;
pub mod sensing;
pub mod timing;
pub mod vehicle;
pub mod world;

pub use world::World;
