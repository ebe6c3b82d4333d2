//! `[agent]`: options of the agent process's control law.

use std::path::Path;

use serde::Deserialize;

use super::check::positive;
use crate::error::ConfigError;

#[derive(Debug, Clone, PartialEq)]
pub struct AgentOptions {
    /// Skein's vertical-offset term (fixes the z-mirror ambiguity). `false` runs the
    /// paper's law (2) exactly.
    pub vertical_term: bool,
    /// Measurements older than this make the agent command zero velocity.
    pub stale_after_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAgent {
    #[serde(default = "d_vertical_term")]
    vertical_term: bool,
    #[serde(default = "d_stale")]
    stale_after_s: f64,
}

impl Default for RawAgent {
    fn default() -> Self {
        RawAgent {
            vertical_term: d_vertical_term(),
            stale_after_s: d_stale(),
        }
    }
}

fn d_vertical_term() -> bool {
    true
}
fn d_stale() -> f64 {
    0.2
}

impl RawAgent {
    pub(super) fn check(self, path: &Path) -> Result<AgentOptions, ConfigError> {
        Ok(AgentOptions {
            vertical_term: self.vertical_term,
            stale_after_s: positive(path, "agent.stale_after_s", self.stale_after_s)?,
        })
    }
}
