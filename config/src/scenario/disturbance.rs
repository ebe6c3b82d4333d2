//! `[disturbance]`: wind and downwash, and test instruments that perturb each agent's
//! command on the vehicle side.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg, opt_positive, positive};
use crate::error::{finite, ConfigError};

/// Wind: a constant air velocity plus seeded gusts (an Ornstein-Uhlenbeck process).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wind {
    /// Mean air velocity, world frame (m/s).
    #[serde(default)]
    pub mean: [f64; 3],
    /// Standard deviation of the gusts per axis (m/s).
    #[serde(default)]
    pub gust_std: f64,
    /// Correlation time of the gusts (s).
    #[serde(default = "d_gust_tau")]
    pub gust_tau_s: f64,
}

/// Downwash: a vehicle below another is pushed down.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Downwash {
    /// Peak downward force, as a fraction of the lower vehicle's weight.
    #[serde(default = "d_dw_force")]
    pub force_frac: f64,
    /// Gaussian radius of the jet (m).
    #[serde(default = "d_dw_radius")]
    pub radius_m: f64,
    /// The force fades linearly to zero this far below the upper vehicle (m).
    #[serde(default = "d_dw_depth")]
    pub depth_m: f64,
}

/// A positive, time-varying gain on u: `min + (max - min) (1 + sin(2 pi t / period)) / 2`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandScale {
    pub min: f64,
    pub max: f64,
    pub period_s: f64,
}

/// Physical disturbances, and test instruments that perturb each agent's command u on the
/// vehicle side (the agent never knows): they exist to check the paper's robustness claims.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    pub wind: Option<Wind>,
    pub downwash: Option<Downwash>,
    /// Rotate u about the agent's z axis by this angle (degrees).
    pub command_rotation_deg: f64,
    pub command_scale: Option<CommandScale>,
    /// Clamp each axis of u to +-this (m/s): a saturation that changes u's direction.
    pub command_axis_limit: Option<f64>,
    /// Direct sensing: tilt every agent's frame by this angle (degrees) about a horizontal
    /// axis of seeded random direction, for measurements and commands alike (a wrong
    /// gravity estimate).
    pub frame_tilt_deg: f64,
    /// Rotate every agent's command u by this angle (degrees) about a horizontal axis of
    /// seeded random direction, on the vehicle side only (measurements stay level): the
    /// paper's model of a wrong gravity estimate, "a rotation of the control vector".
    pub command_tilt_deg: f64,
    /// Each agent gets its own, time-varying instruments (default): its own period and
    /// phase of `command_scale`, and a rotation about z whose angle varies between half
    /// and all of `command_rotation_deg`, with a sign of its own. `false`: every agent
    /// alike, the angle fixed.
    pub per_agent: bool,
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance {
            wind: None,
            downwash: None,
            command_rotation_deg: 0.0,
            command_scale: None,
            command_axis_limit: None,
            frame_tilt_deg: 0.0,
            command_tilt_deg: 0.0,
            per_agent: true,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDisturbance {
    #[serde(default)]
    wind: Option<Wind>,
    #[serde(default)]
    downwash: Option<Downwash>,
    #[serde(default)]
    command_rotation_deg: f64,
    #[serde(default)]
    command_scale: Option<CommandScale>,
    #[serde(default)]
    command_axis_limit: Option<f64>,
    #[serde(default)]
    frame_tilt_deg: f64,
    #[serde(default)]
    command_tilt_deg: f64,
    #[serde(default = "d_per_agent")]
    per_agent: bool,
}

impl Default for RawDisturbance {
    fn default() -> Self {
        RawDisturbance {
            wind: None,
            downwash: None,
            command_rotation_deg: 0.0,
            command_scale: None,
            command_axis_limit: None,
            frame_tilt_deg: 0.0,
            command_tilt_deg: 0.0,
            per_agent: d_per_agent(),
        }
    }
}

fn d_per_agent() -> bool {
    true
}

fn d_gust_tau() -> f64 {
    1.0
}
fn d_dw_force() -> f64 {
    0.3
}
fn d_dw_radius() -> f64 {
    0.15
}
fn d_dw_depth() -> f64 {
    1.0
}

impl RawDisturbance {
    /// Check `[disturbance]` on its own; which vehicle model and sensing source each
    /// disturbance needs is in `rules`.
    pub(super) fn check(self, path: &Path) -> Result<Disturbance, ConfigError> {
        let d = self;
        if let Some(w) = &d.wind {
            for k in 0..3 {
                finite(path, "disturbance.wind.mean", w.mean[k])?;
            }
            nonneg(path, "disturbance.wind.gust_std", w.gust_std)?;
            positive(path, "disturbance.wind.gust_tau_s", w.gust_tau_s)?;
        }
        if let Some(dw) = &d.downwash {
            nonneg(path, "disturbance.downwash.force_frac", dw.force_frac)?;
            positive(path, "disturbance.downwash.radius_m", dw.radius_m)?;
            positive(path, "disturbance.downwash.depth_m", dw.depth_m)?;
        }
        finite(path, "disturbance.command_rotation_deg", d.command_rotation_deg)?;
        if let Some(c) = &d.command_scale {
            positive(path, "disturbance.command_scale.min", c.min)?;
            positive(path, "disturbance.command_scale.period_s", c.period_s)?;
            if positive(path, "disturbance.command_scale.max", c.max)? < c.min {
                return fail(path, "disturbance.command_scale.max", "must be >= min");
            }
        }
        let tilt = finite(path, "disturbance.frame_tilt_deg", d.frame_tilt_deg)?;
        if !(0.0..90.0).contains(&tilt) {
            return fail(path, "disturbance.frame_tilt_deg", "must be in [0, 90) degrees");
        }
        let command_tilt = finite(path, "disturbance.command_tilt_deg", d.command_tilt_deg)?;
        if !(0.0..180.0).contains(&command_tilt) {
            return fail(
                path,
                "disturbance.command_tilt_deg",
                "must be in [0, 180) degrees",
            );
        }
        Ok(Disturbance {
            frame_tilt_deg: tilt,
            command_tilt_deg: command_tilt,
            command_axis_limit: opt_positive(path, "disturbance.command_axis_limit", d.command_axis_limit)?,
            wind: d.wind,
            downwash: d.downwash,
            command_rotation_deg: d.command_rotation_deg,
            command_scale: d.command_scale,
            per_agent: d.per_agent,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, fails_at, parses, with, BASE};
    use super::*;

    /// A scenario whose vehicle feels forces, with `lines` in `[disturbance]`.
    fn dist(lines: &str) -> String {
        with(
            &with(BASE, "vehicle", "model='first-order'"),
            "disturbance",
            lines,
        )
    }

    #[test]
    fn explicit_and_default_disturbance_parse() {
        assert_eq!(parses(BASE).disturbance, Disturbance::default());
        let d = parses(&dist(
            "wind={mean=[1,0,0]}\ndownwash={}\ncommand_rotation_deg=-30\n\
             command_scale={min=0.5,max=2,period_s=10}\ncommand_axis_limit=0.3\n\
             frame_tilt_deg=5\ncommand_tilt_deg=120\nper_agent=false",
        ))
        .disturbance;
        assert_eq!(
            d,
            Disturbance {
                wind: Some(Wind {
                    mean: [1.0, 0.0, 0.0],
                    gust_std: 0.0,
                    gust_tau_s: 1.0,
                }),
                downwash: Some(Downwash {
                    force_frac: 0.3,
                    radius_m: 0.15,
                    depth_m: 1.0,
                }),
                command_rotation_deg: -30.0,
                command_scale: Some(CommandScale {
                    min: 0.5,
                    max: 2.0,
                    period_s: 10.0,
                }),
                command_axis_limit: Some(0.3),
                frame_tilt_deg: 5.0,
                command_tilt_deg: 120.0,
                per_agent: false,
            }
        );
    }

    #[test]
    fn each_check_names_its_field() {
        all_fail(&[
            (
                dist("wind={mean=[0,nan,0]}"),
                "disturbance.wind.mean",
                "must be a finite number, got NaN",
            ),
            (
                dist("wind={gust_std=-1}"),
                "disturbance.wind.gust_std",
                "must be >= 0, got -1",
            ),
            (
                dist("wind={gust_tau_s=0}"),
                "disturbance.wind.gust_tau_s",
                "must be positive, got 0",
            ),
            (
                dist("downwash={force_frac=-0.1}"),
                "disturbance.downwash.force_frac",
                "must be >= 0, got -0.1",
            ),
            (
                dist("downwash={radius_m=0}"),
                "disturbance.downwash.radius_m",
                "must be positive, got 0",
            ),
            (
                dist("downwash={depth_m=-1}"),
                "disturbance.downwash.depth_m",
                "must be positive, got -1",
            ),
            (
                dist("command_rotation_deg=inf"),
                "disturbance.command_rotation_deg",
                "must be a finite number, got inf",
            ),
            (
                dist("command_scale={min=0,max=1,period_s=1}"),
                "disturbance.command_scale.min",
                "must be positive, got 0",
            ),
            (
                dist("command_scale={min=1,max=2,period_s=0}"),
                "disturbance.command_scale.period_s",
                "must be positive, got 0",
            ),
            (
                dist("command_scale={min=1,max=0.5,period_s=1}"),
                "disturbance.command_scale.max",
                "must be >= min",
            ),
            (
                dist("command_axis_limit=0"),
                "disturbance.command_axis_limit",
                "must be positive, got 0",
            ),
            (
                dist("frame_tilt_deg=90"),
                "disturbance.frame_tilt_deg",
                "must be in [0, 90) degrees",
            ),
            (
                dist("frame_tilt_deg=-1"),
                "disturbance.frame_tilt_deg",
                "must be in [0, 90) degrees",
            ),
            (
                dist("command_tilt_deg=180"),
                "disturbance.command_tilt_deg",
                "must be in [0, 180) degrees",
            ),
        ]);
        fails_at(&dist("command_scale={min=1,max=2}"), "disturbance.command_scale");
        fails_at(&dist("wind={speed=3}"), "disturbance.wind.speed");
        fails_at(&dist("rain=1"), "disturbance.rain");
    }
}
