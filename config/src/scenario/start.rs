//! `[start]`: where the vehicles stand before take-off.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg};
use crate::error::{finite, finite_at, ConfigError};

#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    Positions(Vec<[f64; 3]>),
    Random {
        min: [f64; 3],
        max: [f64; 3],
        min_separation: f64,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawStart {
    #[serde(default)]
    positions: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    random: Option<RawRandom>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRandom {
    min: [f64; 3],
    max: [f64; 3],
    #[serde(default = "d_min_sep")]
    min_separation: f64,
}

fn d_min_sep() -> f64 {
    0.5
}

impl RawStart {
    /// Check `[start]` on its own; that there is one position per agent is a rule of the
    /// whole scenario (`rules::start_positions_match_formation`).
    pub(super) fn check(self, path: &Path) -> Result<Start, ConfigError> {
        match (self.positions, self.random) {
            (Some(p), None) => {
                for (i, q) in p.iter().enumerate() {
                    for (k, &v) in q.iter().enumerate() {
                        finite_at(path, v, || format!("start.positions[{i}][{k}]"))?;
                    }
                    if q[2] < 0.0 {
                        return fail(
                            path,
                            &format!("start.positions[{i}]"),
                            "starts below the ground (z < 0)",
                        );
                    }
                }
                Ok(Start::Positions(p))
            }
            (None, Some(r)) => {
                for k in 0..3 {
                    finite(path, "start.random.min", r.min[k])?;
                    finite(path, "start.random.max", r.max[k])?;
                    if r.min[k] > r.max[k] {
                        return fail(path, "start.random", "min must be <= max on every axis");
                    }
                }
                if r.min[2] < 0.0 {
                    return fail(path, "start.random.min", "z must be >= 0 (the ground)");
                }
                Ok(Start::Random {
                    min: r.min,
                    max: r.max,
                    min_separation: nonneg(path, "start.random.min_separation", r.min_separation)?,
                })
            }
            _ => fail(path, "start", "give exactly one of `positions` or `random`"),
        }
    }
}
