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
    /// How the swarm lands at the end of the mission (an e-stop always drops straight down).
    pub landing: Landing,
}

/// `mission.landing`: the order in which the ground station lands the vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Landing {
    /// Lowest first, each to a spot clear of every other spot, released only when nothing
    /// airborne is in its way (see `skein-world`'s landing module). The default.
    Ordered,
    /// Every vehicle straight down at once (Skein before 0.7; stacked formations collide).
    Straight,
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
    #[serde(default = "d_landing")]
    landing: Landing,
}

impl Default for RawMission {
    fn default() -> Self {
        RawMission {
            takeoff_height: d_takeoff_h(),
            takeoff_speed: d_takeoff_v(),
            land: d_land(),
            land_speed: d_land_v(),
            hold_converged_s: None,
            landing: d_landing(),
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
fn d_landing() -> Landing {
    Landing::Ordered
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
            landing: self.landing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, parses, BASE};
    use super::*;

    #[test]
    fn explicit_and_default_mission_parse() {
        assert_eq!(
            parses(BASE).mission,
            Mission {
                takeoff_height: 0.7,
                takeoff_speed: 0.4,
                land: true,
                land_speed: 0.3,
                hold_converged_s: None,
                landing: Landing::Ordered,
            }
        );
        assert_eq!(
            parses(&base_with(
                "mission",
                "takeoff_height=0\ntakeoff_speed=1\nland=false\nland_speed=0.5\nhold_converged_s=3\nlanding=\"straight\""
            ))
            .mission,
            Mission {
                takeoff_height: 0.0,
                takeoff_speed: 1.0,
                land: false,
                land_speed: 0.5,
                hold_converged_s: Some(3.0),
                landing: Landing::Straight,
            }
        );
    }

    #[test]
    fn each_check_names_its_field() {
        let m = |line: &str| base_with("mission", line);
        all_fail(&[
            (
                m("takeoff_height=-1"),
                "mission.takeoff_height",
                "must be >= 0, got -1",
            ),
            (
                m("takeoff_speed=0"),
                "mission.takeoff_speed",
                "must be positive, got 0",
            ),
            (
                m("land_speed=nan"),
                "mission.land_speed",
                "must be a finite number, got NaN",
            ),
            (
                m("hold_converged_s=-2"),
                "mission.hold_converged_s",
                "must be >= 0, got -2",
            ),
        ]);
    }
}
