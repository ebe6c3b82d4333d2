//! Launching a swarm: a Zenoh router, the world, and one OS process per agent, supervised
//! until the mission ends, then torn down with nothing left behind.
//!
//! - [`procs`]: spawning and stopping child processes (log files, no orphans).
//! - [`mission`]: one local mission end to end.
//! - [`faults`]: scripted process faults (kill and restart an agent, restart the router,
//!   operator commands), carried out at the right mission time.

pub mod faults;
pub mod mission;
pub mod procs;

pub use mission::{cpu_seconds, run_mission, CpuTimes, MissionOutcome, MissionSpec};
