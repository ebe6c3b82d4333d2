//! `[avoidance]`: collision avoidance in each agent, from its own measurements.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, positive};
use crate::error::ConfigError;

#[derive(Debug, Clone, PartialEq)]
pub struct Avoidance {
    pub enabled: bool,
    pub mode: AvoidanceMode,
    pub radius: f64,
    pub height: f64,
    pub activation: f64,
    pub headings: u32,
    pub gridlock_after_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AvoidanceMode {
    /// Vertical cylinders, exact nearest clear heading (rotation about z).
    Cylinder,
    /// Vertical cylinders, the authors' grid of `headings` candidate headings.
    Grid,
    /// Spheres, exact nearest clear direction in 3D.
    Sphere,
}

impl AvoidanceMode {
    pub fn name(self) -> &'static str {
        match self {
            AvoidanceMode::Cylinder => "cylinder",
            AvoidanceMode::Grid => "grid",
            AvoidanceMode::Sphere => "sphere",
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAvoidance {
    #[serde(default = "d_enabled")]
    enabled: bool,
    #[serde(default = "d_av_mode")]
    mode: AvoidanceMode,
    #[serde(default = "d_av_radius")]
    radius: f64,
    #[serde(default = "d_av_height")]
    height: f64,
    #[serde(default = "d_av_activation")]
    activation: f64,
    #[serde(default = "d_av_headings")]
    headings: u32,
    #[serde(default = "d_gridlock")]
    gridlock_after_s: f64,
}

impl Default for RawAvoidance {
    fn default() -> Self {
        RawAvoidance {
            enabled: d_enabled(),
            mode: d_av_mode(),
            radius: d_av_radius(),
            height: d_av_height(),
            activation: d_av_activation(),
            headings: d_av_headings(),
            gridlock_after_s: d_gridlock(),
        }
    }
}

fn d_enabled() -> bool {
    true
}
fn d_av_mode() -> AvoidanceMode {
    AvoidanceMode::Cylinder
}
fn d_av_radius() -> f64 {
    0.45
}
fn d_av_height() -> f64 {
    1.0
}
fn d_av_activation() -> f64 {
    0.55
}
fn d_av_headings() -> u32 {
    50
}
fn d_gridlock() -> f64 {
    5.0
}

impl RawAvoidance {
    pub(super) fn check(self, path: &Path) -> Result<Avoidance, ConfigError> {
        let avoidance = Avoidance {
            enabled: self.enabled,
            mode: self.mode,
            radius: positive(path, "avoidance.radius", self.radius)?,
            height: positive(path, "avoidance.height", self.height)?,
            activation: positive(path, "avoidance.activation", self.activation)?,
            headings: self.headings,
            gridlock_after_s: positive(path, "avoidance.gridlock_after_s", self.gridlock_after_s)?,
        };
        // Neighbours farther than `activation` are ignored (docs/SAFETY.md): a smaller value
        // would ignore a vehicle already inside the keep-out radius, and make the vertical
        // band `height/2 + (activation - radius)` thinner than the cylinder itself.
        if avoidance.activation < avoidance.radius {
            return fail(
                path,
                "avoidance.activation",
                format!(
                    "must be at least avoidance.radius ({}), got {}",
                    avoidance.radius, avoidance.activation
                ),
            );
        }
        if avoidance.headings == 0 || avoidance.headings > 100_000 {
            return fail(path, "avoidance.headings", "must be between 1 and 100000");
        }
        Ok(avoidance)
    }
}
