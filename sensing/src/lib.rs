//! The sensing service: turns motion-capture frames into each agent's relative
//! measurements, the same way whether the frames come from the simulator's fake Vicon or
//! from a real mocap bridge. It has no simulator in it, so a lab's mocap host runs it alone.
//!
//! - [`frames`]: level and body frames from an attitude, quaternion conventions.
//! - [`measure`]: the one definition of a measurement (range, dropout, frame, noise), also
//!   used by the simulator's direct sensing.
//! - [`nearby`]: other vehicles close to an agent, reported for its collision avoidance.
//! - [`tracker`]: mocap frames in, trusted poses out (stale, implausible jumps, unknown
//!   bodies).
//! - [`service`]: the service's logic per step, without the bus (lock-step and real time);
//!   the in-process mode runs exactly this.
//! - [`node`]: the process on the bus (binary `skein-sensing`).

pub mod frames;
pub mod measure;
pub mod nearby;
pub mod node;
pub mod service;
pub mod steering;
pub mod tracker;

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
