//! Zenoh key expressions. All keys of one swarm live under `skein/v1/<swarm>/`:
//!
//! | key | publisher | subscriber | payload |
//! |---|---|---|---|
//! | `skein/v1/<swarm>/agent/<id>/sensing` | sensing service (world) | agent `id` only | [`Sensing`](crate::Sensing) |
//! | `skein/v1/<swarm>/agent/<id>/cmd_vel` | agent `id` only | world (vehicle `id`) | [`CmdVel`](crate::CmdVel) |
//! | `skein/v1/<swarm>/agent/<id>/status` | agent `id` | tools | [`AgentStatus`](crate::AgentStatus) |
//! | `skein/v1/<swarm>/alive/agent/<id>` | liveliness token of agent `id` | world, launcher | – |
//! | `skein/v1/<swarm>/alive/observer` | liveliness token of the observer (recorder, live view) | launcher | – |
//! | `skein/v1/<swarm>/operator` | `skein` (operator) | world, sensing service, radio bridge | [`OperatorCmd`](crate::OperatorCmd) |
//! | `skein/v1/<swarm>/world/state` | world | observers, tests | [`WorldState`](crate::WorldState) |
//! | `skein/v1/<swarm>/world/summary` | world (end of mission) | launcher | [`Summary`](crate::Summary) JSON |
//! | `skein/v1/<swarm>/mocap/frame` | mocap bridge or the world's fake Vicon | sensing service | [`MocapFrame`](crate::MocapFrame) |
//! | `skein/v1/<swarm>/world/tick` | world (lock-step, vicon source) | sensing service | [`SimTick`](crate::SimTick) |
//! | `skein/v1/<swarm>/sensing/tick` | sensing service (lock-step) | world | [`SensingTick`](crate::SensingTick) |
//! | `skein/v1/<swarm>/sensing/status` | sensing service | world, tools | [`SensingStatus`](crate::SensingStatus) |
//! | `skein/v1/<swarm>/alive/sensing` | liveliness token of the sensing service | world | – |
//! | `skein/v1/<swarm>/mocap/status` | mocap bridge (`skein-natnet`) | tools, tests | counters, JSON |
//! | `skein/v1/<swarm>/radio/<r>/telemetry` | radio bridge (`skein-crazyflie`), radio `r` | observers, tools | [`RadioTelemetry`](crate::RadioTelemetry) |
//! | `skein/v1/<swarm>/radio/grounded` | radio bridge that grounded a vehicle on its own | every other radio bridge | [`RadioGrounded`](crate::RadioGrounded) |
//!
//! The version is a plain chunk (`v1`), not a verbatim `@v1` chunk, so that `skein/**`
//! subscriptions and ACL rules match it.

use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError(pub String);

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for KeyError {}

/// Key builder for one swarm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// `swarm` must be a non-empty name of ASCII letters, digits, `-` and `_` (so it can
    /// never inject key-expression syntax such as `*`, `$` or `/`).
    pub fn new(swarm: &str) -> Result<Keys, KeyError> {
        if swarm.is_empty() || swarm.len() > 64 {
            return Err(KeyError(format!(
                "swarm name must be 1..=64 characters, got {:?}",
                swarm
            )));
        }
        if !swarm
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(KeyError(format!(
                "swarm name {swarm:?} may contain only ASCII letters, digits, '-' and '_'"
            )));
        }
        Ok(Keys {
            prefix: format!("skein/v1/{swarm}"),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }
    pub fn sensing(&self, id: u32) -> String {
        format!("{}/agent/{id}/sensing", self.prefix)
    }
    pub fn cmd_vel(&self, id: u32) -> String {
        format!("{}/agent/{id}/cmd_vel", self.prefix)
    }
    /// Every agent's command key (for the world's single subscriber).
    pub fn cmd_vel_all(&self) -> String {
        format!("{}/agent/*/cmd_vel", self.prefix)
    }
    pub fn status(&self, id: u32) -> String {
        format!("{}/agent/{id}/status", self.prefix)
    }
    pub fn status_all(&self) -> String {
        format!("{}/agent/*/status", self.prefix)
    }
    pub fn alive(&self, id: u32) -> String {
        format!("{}/alive/agent/{id}", self.prefix)
    }
    pub fn alive_all(&self) -> String {
        format!("{}/alive/agent/*", self.prefix)
    }
    /// The observer's liveliness token: declared once its subscriptions are in place, so a
    /// launcher can start the world only when the recording will see step 0.
    pub fn observer_alive(&self) -> String {
        format!("{}/alive/observer", self.prefix)
    }
    /// Everything of this swarm (for a recorder that keeps every payload).
    pub fn all(&self) -> String {
        format!("{}/**", self.prefix)
    }
    pub fn operator(&self) -> String {
        format!("{}/operator", self.prefix)
    }
    pub fn world_state(&self) -> String {
        format!("{}/world/state", self.prefix)
    }
    pub fn summary(&self) -> String {
        format!("{}/world/summary", self.prefix)
    }
    pub fn mocap_frame(&self) -> String {
        format!("{}/mocap/frame", self.prefix)
    }
    /// The mocap bridge's counters (JSON): frames, drops, names.
    pub fn mocap_status(&self) -> String {
        format!("{}/mocap/status", self.prefix)
    }
    /// Everything a mocap bridge may publish.
    pub fn mocap_all(&self) -> String {
        format!("{}/mocap/**", self.prefix)
    }
    pub fn world_tick(&self) -> String {
        format!("{}/world/tick", self.prefix)
    }
    pub fn sensing_tick(&self) -> String {
        format!("{}/sensing/tick", self.prefix)
    }
    pub fn sensing_status(&self) -> String {
        format!("{}/sensing/status", self.prefix)
    }
    pub fn alive_sensing(&self) -> String {
        format!("{}/alive/sensing", self.prefix)
    }

    /// The agent id in a concrete `.../agent/<id>/...` or `.../alive/agent/<id>` key.
    pub fn agent_id_of(&self, key: &str) -> Option<u32> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix('/')?;
        let rest = rest.strip_prefix("alive/").unwrap_or(rest);
        let rest = rest.strip_prefix("agent/")?;
        let id = rest.split('/').next()?;
        // Only canonical decimal ids: "03" or "+3" would alias agent 3.
        if id.is_empty() || (id.len() > 1 && id.starts_with('0')) || !id.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        id.parse().ok()
    }
}

// The radio bridge's keys (issue 16).
impl Keys {
    /// The radio bridge's telemetry for its radio `radio` (its id in the configuration).
    pub fn radio_telemetry(&self, radio: u32) -> String {
        format!("{}/radio/{radio}/telemetry", self.prefix)
    }
    /// Every radio bridge key: everything a radio bridge may publish.
    pub fn radio_all(&self) -> String {
        format!("{}/radio/**", self.prefix)
    }
    /// A radio bridge grounded a vehicle for a reason of its own: every other bridge
    /// process lands its vehicles too (the swarm-level rule across processes).
    pub fn radio_grounded(&self) -> String {
        format!("{}/radio/grounded", self.prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout() {
        let k = Keys::new("demo").unwrap();
        assert_eq!(k.sensing(3), "skein/v1/demo/agent/3/sensing");
        assert_eq!(k.cmd_vel(3), "skein/v1/demo/agent/3/cmd_vel");
        assert_eq!(k.alive(3), "skein/v1/demo/alive/agent/3");
        assert_eq!(k.agent_id_of("skein/v1/demo/agent/12/cmd_vel"), Some(12));
        assert_eq!(k.agent_id_of("skein/v1/demo/alive/agent/7"), Some(7));
        assert_eq!(k.agent_id_of("skein/v1/demo/agent/012/cmd_vel"), None);
        assert_eq!(k.agent_id_of("skein/v1/demo/agent/x/cmd_vel"), None);
        assert_eq!(k.agent_id_of("skein/v1/other/agent/1/cmd_vel"), None);
        assert_eq!(k.mocap_frame(), "skein/v1/demo/mocap/frame");
        assert_eq!(k.mocap_status(), "skein/v1/demo/mocap/status");
        assert_eq!(k.agent_id_of(&k.alive_sensing()), None, "not an agent");
        assert_eq!(k.radio_grounded(), "skein/v1/demo/radio/grounded");
        assert_eq!(k.radio_telemetry(2), "skein/v1/demo/radio/2/telemetry");
    }

    #[test]
    fn swarm_names_cannot_inject_wildcards() {
        for bad in ["", "a/b", "*", "a**", "$x", "a b", "@v1"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
    }
}
