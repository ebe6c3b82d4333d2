//! One agent's settings, in one typed form: built from a scenario by the launcher, the
//! compose writer and the in-process harness alike, validated once here, and handed to
//! `skein-agent` as one JSON file (`--config`). Nothing else about the mission reaches an
//! agent: its gains row comes from the gains file this names, and everything it senses
//! comes over its own sensing key.
//!
//! ```json
//! { "id": 2, "gains": "gains.json", "max_speed": 0.5, "vertical_term": true,
//!   "stale_after_s": 0.2, "gridlock_after_s": 5.0,
//!   "avoidance": { "enabled": true, "mode": "cylinder", "radius": 0.45, "height": 1.0,
//!                  "activation": 0.55, "headings": 50 } }
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{parse_json, read, ConfigError};
use crate::scenario::{AvoidanceMode, Escape};
use crate::Scenario;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// This agent's id: its row in the gains file and its keys on the bus.
    pub id: u32,
    /// The gains file from `skein design` (relative paths are taken from the config
    /// file's directory).
    pub gains: PathBuf,
    /// Speed limit for commands, m/s.
    #[serde(default = "d_max_speed")]
    pub max_speed: f64,
    /// Skein's vertical-offset term; `false` runs the paper's law (2) exactly.
    #[serde(default = "d_true")]
    pub vertical_term: bool,
    /// Command zero velocity when the newest measurement is older than this (s).
    #[serde(default = "d_stale")]
    pub stale_after_s: f64,
    /// Report gridlock when avoidance has held the vehicle still this long (s).
    #[serde(default = "d_gridlock")]
    pub gridlock_after_s: f64,
    #[serde(default)]
    pub avoidance: AgentAvoidance,
    /// Maneuvers: a leader adds `goal_gain * (goal - own position)` to its law when its
    /// measurement carries a goal point (`[steering] gain`, 1/s).
    #[serde(default = "d_goal_gain")]
    pub goal_gain: f64,
}

/// Collision avoidance, applied by the agent to its own measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentAvoidance {
    #[serde(default = "d_true")]
    pub enabled: bool,
    #[serde(default = "d_mode")]
    pub mode: AvoidanceMode,
    /// Keep-out distance between centres (m), horizontal for cylinders.
    #[serde(default = "d_radius")]
    pub radius: f64,
    /// Full height of a neighbour's safety cylinder (m).
    #[serde(default = "d_height")]
    pub height: f64,
    /// Neighbours farther than this are ignored (m).
    #[serde(default = "d_activation")]
    pub activation: f64,
    /// Grid mode: number of candidate headings.
    #[serde(default = "d_headings")]
    pub headings: u32,
    /// What the vehicle does while avoidance holds it still.
    #[serde(default = "d_escape")]
    pub escape: Escape,
}

impl Default for AgentAvoidance {
    fn default() -> Self {
        AgentAvoidance {
            enabled: true,
            mode: d_mode(),
            radius: d_radius(),
            height: d_height(),
            activation: d_activation(),
            headings: d_headings(),
            escape: d_escape(),
        }
    }
}

fn d_goal_gain() -> f64 {
    0.6
}
fn d_true() -> bool {
    true
}
fn d_max_speed() -> f64 {
    0.5
}
fn d_stale() -> f64 {
    0.2
}
fn d_gridlock() -> f64 {
    5.0
}
fn d_mode() -> AvoidanceMode {
    AvoidanceMode::Cylinder
}
fn d_radius() -> f64 {
    0.45
}
fn d_height() -> f64 {
    1.0
}
fn d_activation() -> f64 {
    0.55
}
fn d_headings() -> u32 {
    50
}
fn d_escape() -> Escape {
    Escape::Climb
}

impl AgentConfig {
    /// Defaults for everything but who the agent is and where its gains are.
    pub fn new(id: u32, gains: impl Into<PathBuf>) -> AgentConfig {
        AgentConfig {
            id,
            gains: gains.into(),
            max_speed: d_max_speed(),
            vertical_term: true,
            stale_after_s: d_stale(),
            gridlock_after_s: d_gridlock(),
            avoidance: AgentAvoidance::default(),
            goal_gain: d_goal_gain(),
        }
    }

    /// Agent `id`'s settings for a mission: the scenario's `[vehicle] max_speed`,
    /// `[agent]` and `[avoidance]` sections.
    pub fn from_scenario(sc: &Scenario, id: u32, gains: impl Into<PathBuf>) -> AgentConfig {
        let a = &sc.avoidance;
        AgentConfig {
            id,
            gains: gains.into(),
            max_speed: sc.vehicle.max_speed,
            vertical_term: sc.agent.vertical_term,
            stale_after_s: sc.agent.stale_after_s,
            gridlock_after_s: a.gridlock_after_s,
            avoidance: AgentAvoidance {
                enabled: a.enabled,
                mode: a.mode,
                radius: a.radius,
                height: a.height,
                activation: a.activation,
                headings: a.headings,
                escape: a.escape,
            },
            goal_gain: sc.steering.gain,
        }
    }

    /// Read and check a config file (JSON). A relative `gains` path is resolved against
    /// the file's directory, so a run directory can be moved as a whole.
    pub fn load(path: &Path) -> Result<AgentConfig, ConfigError> {
        let text = read(path)?;
        let mut c: AgentConfig = parse_json(path, &text)?;
        if c.gains.is_relative() {
            if let Some(dir) = path.parent() {
                c.gains = dir.join(&c.gains);
            }
        }
        c.validate(path)?;
        Ok(c)
    }

    /// Every number in range; `file` is named in the error.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(
                    file,
                    Some(field),
                    format!("must be a positive number, got {v}"),
                ))
            }
        };
        positive("max_speed", self.max_speed)?;
        positive("stale_after_s", self.stale_after_s)?;
        positive("gridlock_after_s", self.gridlock_after_s)?;
        positive("goal_gain", self.goal_gain)?;
        let a = &self.avoidance;
        positive("avoidance.radius", a.radius)?;
        positive("avoidance.height", a.height)?;
        positive("avoidance.activation", a.activation)?;
        if a.activation < a.radius {
            return Err(ConfigError::new(
                file,
                Some("avoidance.activation"),
                format!(
                    "({}) must be at least avoidance.radius ({})",
                    a.activation, a.radius
                ),
            ));
        }
        if a.headings == 0 {
            return Err(ConfigError::new(
                file,
                Some("avoidance.headings"),
                "must be at least 1",
            ));
        }
        Ok(())
    }

    /// Write as JSON (what `skein-agent --config` reads).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).expect("an agent config serialises");
        std::fs::write(path, text + "\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("skein-agent-config-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trips_and_resolves_the_gains_path() {
        let d = scratch("rt");
        let mut c = AgentConfig::new(3, "g.json");
        c.vertical_term = false;
        c.avoidance.mode = AvoidanceMode::Grid;
        let p = d.join("agent-3.json");
        c.write(&p).unwrap();
        let back = AgentConfig::load(&p).unwrap();
        assert_eq!(back.gains, d.join("g.json"));
        assert_eq!(
            AgentConfig {
                gains: "g.json".into(),
                ..back
            },
            c
        );
    }

    #[test]
    fn defaults_fill_what_is_left_out() {
        let d = scratch("defaults");
        let p = d.join("a.json");
        std::fs::write(&p, r#"{"id": 1, "gains": "/g.json"}"#).unwrap();
        assert_eq!(AgentConfig::load(&p).unwrap(), AgentConfig::new(1, "/g.json"));
    }

    #[test]
    fn bad_values_name_the_field() {
        let d = scratch("bad");
        let cases = [
            (r#"{"id": 1, "gains": "g", "max_speed": -1}"#, "max_speed"),
            (r#"{"id": 1, "gains": "g", "stale_after_s": 0}"#, "stale_after_s"),
            (r#"{"id": 1, "gains": "g", "goal_gain": -0.5}"#, "goal_gain"),
            (
                r#"{"id": 1, "gains": "g", "avoidance": {"radius": 0.6}}"#,
                "avoidance.activation",
            ),
            (
                r#"{"id": 1, "gains": "g", "avoidance": {"headings": 0}}"#,
                "avoidance.headings",
            ),
            (
                r#"{"id": 1, "gains": "g", "avoidance": {"mode": "cube"}}"#,
                "avoidance.mode",
            ),
            (r#"{"id": 1, "gains": "g", "speed": 1}"#, ""),
            (r#"{"gains": "g"}"#, ""),
        ];
        for (text, field) in cases {
            let p = d.join("a.json");
            std::fs::write(&p, text).unwrap();
            let e = AgentConfig::load(&p).unwrap_err();
            assert!(e.to_string().contains(field), "{text}: {e}");
            assert!(e.to_string().contains("a.json"), "{text}: {e}");
        }
    }
}
