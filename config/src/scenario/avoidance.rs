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
    /// What a vehicle that avoidance has stopped does (Skein's addition; the paper stops).
    pub escape: Escape,
}

/// `avoidance.escape`: what a vehicle does while avoidance holds it still (cylinder and
/// grid modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Escape {
    /// Wait until a heading frees up (the paper's avoidance as flown; Skein's default
    /// before 0.7).
    None,
    /// Climb over (the default): a stopped vehicle that is the upper one of every vehicle whose cylinder
    /// it is pressed against (higher, or level within 0.1 m and of higher id, both from its
    /// own measurements) climbs at its law's horizontal speed until it clears their
    /// cylinders' tops, then flies on over them.
    Climb,
}

impl Escape {
    pub fn name(self) -> &'static str {
        match self {
            Escape::None => "none",
            Escape::Climb => "climb",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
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
    #[serde(default = "d_escape")]
    escape: Escape,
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
            escape: d_escape(),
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
fn d_escape() -> Escape {
    Escape::Climb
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
            escape: self.escape,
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

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, fails, fails_at, parses};
    use super::*;

    #[test]
    fn explicit_avoidance_parses() {
        let a = parses(&base_with(
            "avoidance",
            "enabled=false\nmode='grid'\nradius=0.3\nheight=0.8\nactivation=0.3\nheadings=36\ngridlock_after_s=2\nescape='none'",
        ))
        .avoidance;
        assert_eq!(
            a,
            Avoidance {
                enabled: false,
                mode: AvoidanceMode::Grid,
                radius: 0.3,
                height: 0.8,
                activation: 0.3,
                headings: 36,
                gridlock_after_s: 2.0,
                escape: Escape::None,
            }
        );
        let d = parses(&base_with("avoidance", "")).avoidance;
        assert_eq!((d.gridlock_after_s, d.escape), (5.0, Escape::Climb));
        assert_eq!(
            [
                AvoidanceMode::Cylinder,
                AvoidanceMode::Grid,
                AvoidanceMode::Sphere
            ]
            .map(AvoidanceMode::name),
            ["cylinder", "grid", "sphere"]
        );
    }

    #[test]
    fn each_check_names_its_field() {
        let a = |line: &str| base_with("avoidance", line);
        all_fail(&[
            (a("radius=0"), "avoidance.radius", "must be positive, got 0"),
            (
                a("height=inf"),
                "avoidance.height",
                "must be a finite number, got inf",
            ),
            (
                a("activation=-1"),
                "avoidance.activation",
                "must be positive, got -1",
            ),
            (
                a("gridlock_after_s=0"),
                "avoidance.gridlock_after_s",
                "must be positive, got 0",
            ),
            (
                a("headings=0"),
                "avoidance.headings",
                "must be between 1 and 100000",
            ),
            (
                a("headings=100001"),
                "avoidance.headings",
                "must be between 1 and 100000",
            ),
        ]);
        parses(&a("headings=100000"));
        fails_at(&a("mode='wall'"), "avoidance.mode");
        fails_at(&a("enabled='yes'"), "avoidance.enabled");
        fails_at(&a("headings=-1"), "avoidance.headings");
    }

    /// Within the section, but relating two of its fields: activation >= radius. The
    /// default activation (0.55) is below a radius of 0.6, so only this rule is broken.
    #[test]
    fn activation_must_reach_the_radius() {
        fails(
            &base_with("avoidance", "radius=0.6"),
            "avoidance.activation",
            "must be at least avoidance.radius (0.6), got 0.55",
        );
        parses(&base_with("avoidance", "radius=0.6\nactivation=0.6"));
    }
}
