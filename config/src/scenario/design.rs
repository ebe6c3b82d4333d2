//! `[design]`: how the gains are designed when the scenario names no gains file. The
//! defaults are Skein's; `normalisation = "flown"` with `scale_gain = 0.3` is the authors'
//! experiment code (FindGains3D_Ver1_0: a spectral-norm bound, then the largest entry
//! scaled to 1, and k_d = 0.3 Kd).

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg, positive};
use crate::error::ConfigError;

/// The normalisations the designer knows (`skein design --normalisation`).
pub const NORMALISATIONS: [&str; 3] = ["trace", "max-entry", "flown"];

#[derive(Debug, Clone, PartialEq)]
pub struct DesignSettings {
    /// `"trace"` (default), `"max-entry"` or `"flown"`.
    pub normalisation: String,
    /// k_d = scale_gain * lambda_min.
    pub scale_gain: f64,
    /// k_v = vertical_gain * lambda_min (Skein's vertical-offset term; unused by law (2)).
    pub vertical_gain: f64,
}

impl Default for DesignSettings {
    fn default() -> Self {
        DesignSettings {
            normalisation: d_normalisation(),
            scale_gain: d_gain(),
            vertical_gain: d_gain(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDesign {
    #[serde(default = "d_normalisation")]
    normalisation: String,
    #[serde(default = "d_gain")]
    scale_gain: f64,
    #[serde(default = "d_gain")]
    vertical_gain: f64,
}

impl Default for RawDesign {
    fn default() -> Self {
        RawDesign {
            normalisation: d_normalisation(),
            scale_gain: d_gain(),
            vertical_gain: d_gain(),
        }
    }
}

fn d_normalisation() -> String {
    "trace".into()
}
fn d_gain() -> f64 {
    0.2
}

impl RawDesign {
    pub(super) fn check(self, path: &Path) -> Result<DesignSettings, ConfigError> {
        if !NORMALISATIONS.contains(&self.normalisation.as_str()) {
            return fail(
                path,
                "design.normalisation",
                format!(
                    "unknown normalisation `{}` (expected one of {})",
                    self.normalisation,
                    NORMALISATIONS.map(|n| format!("\"{n}\"")).join(", ")
                ),
            );
        }
        Ok(DesignSettings {
            normalisation: self.normalisation,
            scale_gain: positive(path, "design.scale_gain", self.scale_gain)?,
            vertical_gain: nonneg(path, "design.vertical_gain", self.vertical_gain)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{base_with, fails, fails_at, parses, BASE};
    use super::*;

    #[test]
    fn defaults_and_the_flown_preset_parse() {
        assert_eq!(parses(BASE).design, DesignSettings::default());
        let d = parses(&base_with(
            "design",
            "normalisation = \"flown\"\nscale_gain = 0.3",
        ))
        .design;
        assert_eq!(d.normalisation, "flown");
        assert_eq!(d.scale_gain, 0.3);
        assert_eq!(d.vertical_gain, 0.2);
    }

    #[test]
    fn each_check_names_its_field() {
        fails(
            &base_with("design", "normalisation = \"best\""),
            "design.normalisation",
            "unknown normalisation `best` (expected one of \"trace\", \"max-entry\", \"flown\")",
        );
        fails(
            &base_with("design", "scale_gain = 0"),
            "design.scale_gain",
            "must be positive, got 0",
        );
        fails(
            &base_with("design", "vertical_gain = -1"),
            "design.vertical_gain",
            "must be >= 0, got -1",
        );
        fails_at(&base_with("design", "k_d = 1"), "design.k_d");
    }
}
