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

#[cfg(test)]
mod tests {
    use super::super::testing::{base_with, fails, fails_at, parses, BASE};
    use super::*;

    #[test]
    fn explicit_and_default_agent_options_parse() {
        assert_eq!(
            parses(BASE).agent,
            AgentOptions {
                vertical_term: true,
                stale_after_s: 0.2,
            }
        );
        assert_eq!(
            parses(&base_with("agent", "vertical_term=false\nstale_after_s=0.5")).agent,
            AgentOptions {
                vertical_term: false,
                stale_after_s: 0.5,
            }
        );
    }

    #[test]
    fn each_check_names_its_field() {
        fails(
            &base_with("agent", "stale_after_s=0"),
            "agent.stale_after_s",
            "must be positive, got 0",
        );
        fails_at(&base_with("agent", "vertical_term=1"), "agent.vertical_term");
    }
}
