//! The simulated world: vehicles, sensing, a fake motion-capture system, the mission
//! sequence and the clock. The deterministic core ([`world::World`]) knows nothing about
//! Zenoh; [`node`] wires it to the bus in lock-step or real-time mode. The sensing service
//! that turns mocap frames into measurements is a process of its own
//! ([`sensing_node`], binary `skein-sensing`).
//!
//! - [`vehicle`]: vehicle models (kinematic, first-order, [`quadrotor`]).
//! - [`firmware`]: take-off, landing and the command watchdog, vehicle-side.
//! - [`disturbance`]: wind, downwash and the command perturbations used as test instruments.
//! - [`frames`]: level and body frames from an attitude.
//! - [`sensing`]: what an agent's sensor reports (range, dropout, noise), computed
//!   directly by the world.
//! - [`mocap`]: the fake Vicon, with its faults.
//! - [`tracker`]: the sensing service's core: mocap frames in, trusted poses and
//!   measurements out; [`sensing_node`]: its process.
//! - [`metrics`]: formation error, separations, collisions.
//! - [`world`]: the mission (take-off, formation, landing) stepped at a fixed rate.
//! - [`nearby`]: other vehicles close to an agent, reported for its collision avoidance.
//! - [`gridlock`]: swarm gridlock from ground truth.
//! - [`faults`]: scripted sensing faults (stall, loss, latency).
//! - [`intake`]: checking commands and operator messages, with drop counters.
//! - [`node`]: the world process around it.
//! - [`timing`]: per-phase timers and real-time command lateness (`timing.json`).

pub mod disturbance;
pub mod faults;
pub mod firmware;
pub mod frames;
pub mod gridlock;
pub mod intake;
pub mod metrics;
pub mod mocap;
pub mod nearby;
pub mod node;
pub mod quadrotor;
pub mod sensing;
pub mod sensing_node;
pub mod timing;
pub mod tracker;
pub mod vehicle;
pub mod world;

pub use world::World;

/// The scenario a world or sensing-service process runs: the file, with the command line's
/// `--seed` and `--clock` overrides applied. Both processes must agree on them.
pub fn load_scenario(
    path: &std::path::Path,
    seed: Option<u64>,
    clock: Option<&str>,
) -> Result<skein_config::Scenario, skein_config::ConfigError> {
    let mut scenario = skein_config::Scenario::load(path)?;
    if let Some(seed) = seed {
        scenario.seed = seed;
    }
    match clock {
        Some("lockstep") => scenario.clock.mode = skein_config::scenario::ClockMode::Lockstep,
        Some("realtime") => scenario.clock.mode = skein_config::scenario::ClockMode::Realtime,
        _ => {}
    }
    Ok(scenario)
}
