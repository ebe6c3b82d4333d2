//! Launching a swarm: a Zenoh router, the world, and one OS process per agent, supervised
//! until the mission ends, then torn down with nothing left behind.
//!
//! - [`procs`]: spawning and stopping child processes (log files, no orphans).
//! - [`mission`]: one local mission end to end.
//! - [`faults`]: scripted process faults (kill and restart an agent, restart the router,
//!   operator commands), carried out at the right mission time.
//! - [`observer`]: the recorder and live view next to a mission.
//! - [`progress`]: progress bar or lines while a mission runs.

pub mod faults;
pub mod mission;
pub mod observer;
pub mod procs;
pub mod progress;

pub use mission::{cpu_seconds, run_mission, CpuTimes, MissionOutcome, MissionSpec};
pub use observer::ObserverOptions;
