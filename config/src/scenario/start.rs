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

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, parses, BASE};
    use super::*;

    const POSITIONS: &str = "positions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]";

    fn start(lines: &str) -> String {
        BASE.replace(POSITIONS, lines)
    }

    #[test]
    fn positions_and_random_parse() {
        assert_eq!(
            parses(&start("positions=[[0,0,0],[1,0,0.5],[2,0,0],[3,-1,0]]")).start,
            Start::Positions(vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.5],
                [2.0, 0.0, 0.0],
                [3.0, -1.0, 0.0]
            ])
        );
        assert_eq!(
            parses(&start("random={min=[-1,-1,0],max=[1,1,0]}")).start,
            Start::Random {
                min: [-1.0, -1.0, 0.0],
                max: [1.0, 1.0, 0.0],
                min_separation: 0.5,
            }
        );
    }

    #[test]
    fn each_check_names_its_field() {
        all_fail(&[
            (
                start("positions=[[0,0,0],[1,0,0],[2,nan,0],[3,0,0]]"),
                "start.positions[2][1]",
                "must be a finite number, got NaN",
            ),
            (
                start("positions=[[0,0,0],[1,0,-0.1],[2,0,0],[3,0,0]]"),
                "start.positions[1]",
                "starts below the ground (z < 0)",
            ),
            (
                start("random={min=[0,nan,0],max=[1,1,1]}"),
                "start.random.min",
                "must be a finite number, got NaN",
            ),
            (
                start("random={min=[0,0,0],max=[1,inf,1]}"),
                "start.random.max",
                "must be a finite number, got inf",
            ),
            (
                start("random={min=[0,2,0],max=[1,1,1]}"),
                "start.random",
                "min must be <= max on every axis",
            ),
            (
                start("random={min=[0,0,-1],max=[1,1,1]}"),
                "start.random.min",
                "z must be >= 0 (the ground)",
            ),
            (
                start("random={min=[0,0,0],max=[1,1,1],min_separation=-1}"),
                "start.random.min_separation",
                "must be >= 0, got -1",
            ),
            (
                start(&format!("{POSITIONS}\nrandom={{min=[0,0,0],max=[1,1,1]}}")),
                "start",
                "give exactly one of `positions` or `random`",
            ),
            (start(""), "start", "give exactly one of `positions` or `random`"),
        ]);
    }
}
