//! Skein's configuration files, parsed and validated in one place.
//!
//! Three files describe a mission:
//! - a **formation** (TOML): desired points and the sensing graph;
//! - a **gains** file (JSON): the designer's output, one row per agent;
//! - a **scenario** (TOML): which formation, how vehicles start, the clock, noise, ...
//!
//! and one derived form: an [`AgentConfig`] (JSON), the settings one agent process runs with.
//!
//! Every error names the file and the field it is about, on one line, so a user can fix
//! it without reading a backtrace (see [`ConfigError`]).

pub mod agent_config;
pub mod assign;
mod error;
pub mod formation;
pub mod gains;
pub mod geometry;
pub mod scenario;

pub use agent_config::AgentConfig;
pub use error::ConfigError;
pub use formation::{Formation, GraphSpec};
pub use gains::{AgentGains, GainsFile, NeighborGain, ReshapeGains};
pub use scenario::Scenario;
