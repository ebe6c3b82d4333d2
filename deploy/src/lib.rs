//! Deploying a swarm: a Zenoh router with a default-deny access-control list, the world,
//! and one OS process per agent, locally (supervised, no orphans) or in containers.
//!
//! - [`procs`]: spawning and stopping child processes (log files, no orphans).
//! - [`acl`]: per-process credentials and the router's access-control list.
//! - [`router`]: the router process (`skein-router`).
//! - [`tls`]: the swarm's CA and certificates for mutual TLS (`--tls`).
//! - [`transport`]: TCP on loopback or a Unix socket between the processes and the router.
//! - [`swarm`]: a running local swarm, member by member (restart, kill, stop).
//! - [`mission`]: one local mission end to end (`skein run`, `skein up`, `skein demo`):
//!   plan, start, then [`supervise`] (crashes, faults, Ctrl-C, CPU) until the world ends.
//! - [`runinfo`]: how tools find a running swarm (`swarm.json`, the `current` pointer).
//! - [`operator`]: `skein status`, `skein land`, `skein estop`.
//! - [`hardware_mission`]: a mission on real vehicles (`skein up --hardware`): the mocap
//!   and radio bridges in the world's place, the launcher keeping the mission's clock.
//! - [`faults`]: scripted process faults (kill and restart an agent, restart the router,
//!   operator commands), carried out at the right mission time.
//! - [`compose`]: a docker-compose directory for a scenario.
//! - [`mesh`]: one swarm over several hosts, one router each, meshed.
//! - [`images`]: `FROM scratch` container images of the router, world and agent.
//! - [`observer`]: the recorder and live view next to a mission.
//! - [`progress`]: progress bar or lines while a mission runs.

pub mod acl;
pub mod compose;
pub mod faults;
pub mod hardware_mission;
pub mod images;
pub mod mesh;
pub mod mission;
pub mod observer;
pub mod operator;
pub mod procs;
pub mod progress;
pub mod router;
pub mod runinfo;
pub mod supervise;
pub mod swarm;
pub mod tls;
pub mod transport;

pub use mission::{
    cpu_seconds, run_hardware_mission, run_mission, run_mission_with_stand_in, CpuTimes, MissionOutcome,
    MissionSpec, StandIn, Startup,
};
pub use observer::ObserverOptions;
pub use swarm::{Member, Swarm};
pub use transport::Transport;
