//! `[mission]`: take-off, landing, and when the formation phase may end early.

use std::path::Path;

use serde::Deserialize;

use super::check::{nonneg, positive};
use crate::error::ConfigError;

#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    pub takeoff_height: f64,
    pub takeoff_speed: f64,
    pub land: bool,
    pub land_speed: f64,
    /// End the formation phase early once the error stayed below the threshold this long.
    pub hold_converged_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMission {
    #[serde(default = "d_takeoff_h")]
    takeoff_height: f64,
    #[serde(default = "d_takeoff_v")]
    takeoff_speed: f64,
    #[serde(default = "d_land")]
    land: bool,
    #[serde(default = "d_land_v")]
    land_speed: f64,
    #[serde(default)]
    hold_converged_s: Option<f64>,
}

impl Default for RawMission {
    fn default() -> Self {
        RawMission {
            takeoff_height: d_takeoff_h(),
            takeoff_speed: d_takeoff_v(),
            land: d_land(),
            land_speed: d_land_v(),
            hold_converged_s: None,
        }
    }
}

fn d_takeoff_h() -> f64 {
    0.7
}
fn d_takeoff_v() -> f64 {
    0.4
}
fn d_land() -> bool {
    true
}
fn d_land_v() -> f64 {
    0.3
}

impl RawMission {
    pub(super) fn check(self, path: &Path) -> Result<Mission, ConfigError> {
        let hold_converged_s = match self.hold_converged_s {
            Some(h) => Some(nonneg(path, "mission.hold_converged_s", h)?),
            None => None,
        };
        Ok(Mission {
            takeoff_height: nonneg(path, "mission.takeoff_height", self.takeoff_height)?,
            takeoff_speed: positive(path, "mission.takeoff_speed", self.takeoff_speed)?,
            land: self.land,
            land_speed: positive(path, "mission.land_speed", self.land_speed)?,
            hold_converged_s,
        })
    }
}
