//! `[[maneuvers]]` and `[steering]`: moving, turning, scaling and reshaping the formation in
//! flight, without communication between agents (docs/MANEUVERS.md).
//!
//! ```toml
//! [steering]
//! leaders = [0, 3]        # agents that see the goal point; default: the two farthest apart
//! gain = 0.6              # leader goal gain (1/s)
//! feedforward = "all"     # commanded velocity to leaders and, for translations, to all;
//!                         # or "leaders", or "none"
//! formations = ["line.toml"]  # more formations with gains, for live reshapes (numbered
//!                         # after the scripted reshape targets)
//! assemble_scale = 1.5    # assemble the formation this much larger first, then close in
//! assemble_rate = 0.03    # ... shrinking the scale by this much per second (default 0.03)
//!
//! [[maneuvers]]
//! kind = "translate"      # the centroid along a path at `speed`:
//! to = [1.0, 0.0, 1.2]    #   one point (world frame), or `by = [dx, dy, dz]` (from where
//! speed = 0.2             #   it is), or `waypoints = [[x, y, z], ...]`
//! at_s = 30.0             # mission time (the measurements' clock, take-off included), or:
//! [[maneuvers]]
//! kind = "rotate"         # about the vertical through the centroid
//! angle_deg = 90.0
//! rate_deg_s = 10.0
//! after = "converged"     # once the previous maneuver is done and the formation converged
//! delay_s = 2.0           # ... and this much later
//! [[maneuvers]]
//! kind = "scale"
//! factor = 1.5            # multiplies the current size
//! rate = 0.1              # change of the size per second, relative to its start
//! [[maneuvers]]
//! kind = "reshape"
//! formation = "line.toml" # same number of agents; its own sensing graph and gains
//! assign = "shortest"     # or "as-listed" (default): vehicle i goes to point i
//! ```
//!
//! Maneuvers run one after another in the order written: one whose `at_s` has passed
//! waits for the previous one to finish.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::check::{fail, nonneg, positive};
use crate::assign::assign_shortest;
use crate::error::ConfigError;
use crate::formation::Formation;

/// When a maneuver starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// At this mission time (s), or when the previous maneuver finishes if later.
    At(f64),
    /// Once the previous maneuver is done (or, for the first, at once) and the formation
    /// error has stayed below the scenario's threshold, plus `delay_s`.
    Converged { delay_s: f64 },
}

/// Where a translation goes.
#[derive(Debug, Clone, PartialEq)]
pub enum Path3 {
    /// World-frame points for the centroid, in order.
    Waypoints(Vec<[f64; 3]>),
    /// A displacement from the centroid where the maneuver starts.
    By([f64; 3]),
}

#[derive(Debug, Clone, PartialEq)]
pub enum ManeuverKind {
    Translate {
        path: Path3,
        speed: f64,
    },
    /// Turn about the vertical through the centroid, `angle_deg` (signed, counter-clockwise
    /// seen from above) at `rate_deg_s`.
    Rotate {
        angle_deg: f64,
        rate_deg_s: f64,
    },
    /// Multiply the size by `factor`, changing it by `rate` x the starting size per second.
    Scale {
        factor: f64,
        rate: f64,
    },
    /// Switch to formation `formation` (an index into [`super::Scenario::formations`], >= 1).
    Reshape {
        formation: usize,
    },
}

impl ManeuverKind {
    pub fn name(&self) -> &'static str {
        match self {
            ManeuverKind::Translate { .. } => "translate",
            ManeuverKind::Rotate { .. } => "rotate",
            ManeuverKind::Scale { .. } => "scale",
            ManeuverKind::Reshape { .. } => "reshape",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Maneuver {
    pub trigger: Trigger,
    pub kind: ManeuverKind,
}

/// `[steering]`: which agents see the goal point, and how hard they follow it.
#[derive(Debug, Clone, PartialEq)]
pub struct Steering {
    /// Agents that are told, through their own sensing, where their point of the
    /// commanded formation is. Two leaders at different horizontal positions pin the
    /// translation and the rotation about z; the law's scale term pins the size.
    pub leaders: Vec<u32>,
    /// Leader goal gain (1/s): a leader adds `gain * (goal - own position)` to its law.
    pub gain: f64,
    /// Who is also told a commanded velocity (in their own frame) to add to their command.
    pub feedforward: Feedforward,
    /// Assemble wide, then close in (`assemble_scale`, `assemble_rate`).
    pub assemble: Option<Assemble>,
}

/// `[steering] assemble_scale`: the swarm first assembles the formation `scale` times larger
/// (every desired distance and vertical offset times `scale`, by the operator's broadcast
/// scale), and once that has converged, the broadcast scale falls to 1 at `rate` per second.
///
/// Why: the desired points of a dense formation are kept apart only by the safety margin
/// (0.7 m horizontally for a 0.45 m keep-out radius), so a layer or a lattice is a wall that
/// no vehicle can pass through, and a vehicle that must cross one gridlocks. At 1.5 x the
/// gaps are 1.05 m, wide enough to pass. Shrinking a formation uniformly moves every pair
/// closer monotonically, and never below its final distance, so the close-in needs no
/// avoidance. It uses only what the operator broadcasts to every agent alike (a scale), not
/// communication between agents, and it is Skein's extension, not the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assemble {
    pub scale: f64,
    /// Scale units per second while closing in.
    pub rate: f64,
}

/// `[steering] feedforward`: velocity feed-forward during maneuvers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedforward {
    /// Nobody: leaders are pinned by position only (they lag by speed / gain).
    None,
    /// Leaders get their goal point's velocity.
    Leaders,
    /// Leaders get their goal point's velocity, and every other agent the commanded
    /// translation velocity (the same vector for all, turned into each one's frame by the
    /// sensing service, which measures in that frame anyway). Rotation and scaling stay
    /// with the leaders.
    All,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawManeuver {
    kind: String,
    #[serde(default)]
    at_s: Option<f64>,
    #[serde(default)]
    after: Option<String>,
    #[serde(default)]
    delay_s: Option<f64>,
    // translate
    #[serde(default)]
    to: Option<[f64; 3]>,
    #[serde(default)]
    by: Option<[f64; 3]>,
    #[serde(default)]
    waypoints: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    speed: Option<f64>,
    // rotate
    #[serde(default)]
    angle_deg: Option<f64>,
    #[serde(default)]
    rate_deg_s: Option<f64>,
    // scale
    #[serde(default)]
    factor: Option<f64>,
    #[serde(default)]
    rate: Option<f64>,
    // reshape
    #[serde(default)]
    formation: Option<PathBuf>,
    #[serde(default)]
    assign: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSteering {
    #[serde(default)]
    leaders: Option<Vec<u32>>,
    #[serde(default)]
    gain: Option<f64>,
    #[serde(default)]
    feedforward: Option<Feedforward>,
    /// More formations to hold gains for, for live reshapes (`skein reshape --to N`): they
    /// follow the scripted reshape targets in the formation numbering.
    #[serde(default)]
    formations: Vec<PathBuf>,
    #[serde(default)]
    assemble_scale: Option<f64>,
    #[serde(default)]
    assemble_rate: Option<f64>,
}

fn d_gain() -> f64 {
    0.6
}

/// Everything the maneuvers section produces: the plan, and the formations it reshapes to
/// (appended after the scenario's own, which is index 0).
pub(super) struct Checked {
    pub maneuvers: Vec<Maneuver>,
    pub extra_formations: Vec<(PathBuf, Formation)>,
    pub steering: Steering,
}

fn finite3(path: &Path, field: &str, v: [f64; 3]) -> Result<[f64; 3], ConfigError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        fail(path, field, format!("must be finite, got {v:?}"))
    }
}

/// Check every maneuver (in order) and `[steering]`; `dir` is the scenario's directory
/// (formation paths are relative to it) and `base` the scenario's own formation.
pub(super) fn check(
    path: &Path,
    dir: &Path,
    base: &Formation,
    raw: Vec<RawManeuver>,
    steering: Option<RawSteering>,
) -> Result<Checked, ConfigError> {
    let mut maneuvers = Vec::with_capacity(raw.len());
    let mut extra: Vec<(PathBuf, Formation)> = Vec::new();
    // The shape the swarm holds before each maneuver (for `assign = "shortest"`).
    let mut current: Formation = base.clone();
    for (k, m) in raw.into_iter().enumerate() {
        let f = |name: &str| format!("maneuvers[{k}].{name}");
        let trigger = match (m.at_s, m.after.as_deref()) {
            (Some(_), Some(_)) => return fail(path, &f("after"), "give `at_s` or `after`, not both"),
            (Some(t), None) => {
                if m.delay_s.is_some() {
                    return fail(path, &f("delay_s"), "only with `after = \"converged\"`");
                }
                Trigger::At(nonneg(path, &f("at_s"), t)?)
            }
            (None, Some("converged")) => Trigger::Converged {
                delay_s: nonneg(path, &f("delay_s"), m.delay_s.unwrap_or(0.0))?,
            },
            (None, Some(other)) => {
                return fail(
                    path,
                    &f("after"),
                    format!("unknown trigger `{other}` (expected \"converged\")"),
                )
            }
            (None, None) => {
                return fail(
                    path,
                    &f("at_s"),
                    "missing: give `at_s = <s>` or `after = \"converged\"`",
                )
            }
        };
        // Fields that belong to other kinds are refused rather than ignored: a typo'd kind
        // must not fly a different maneuver than the file seems to say.
        let only = |allowed: &[&str]| -> Result<(), ConfigError> {
            let given = [
                ("to", m.to.is_some()),
                ("by", m.by.is_some()),
                ("waypoints", m.waypoints.is_some()),
                ("speed", m.speed.is_some()),
                ("angle_deg", m.angle_deg.is_some()),
                ("rate_deg_s", m.rate_deg_s.is_some()),
                ("factor", m.factor.is_some()),
                ("rate", m.rate.is_some()),
                ("formation", m.formation.is_some()),
                ("assign", m.assign.is_some()),
            ];
            for (name, present) in given {
                if present && !allowed.contains(&name) {
                    return fail(path, &f(name), format!("does not apply to kind = \"{}\"", m.kind));
                }
            }
            Ok(())
        };
        let kind = match m.kind.as_str() {
            "translate" => {
                only(&["to", "by", "waypoints", "speed"])?;
                let route = match (m.to, m.by, &m.waypoints) {
                    (Some(p), None, None) => Path3::Waypoints(vec![finite3(path, &f("to"), p)?]),
                    (None, Some(d), None) => Path3::By(finite3(path, &f("by"), d)?),
                    (None, None, Some(w)) => {
                        if w.is_empty() {
                            return fail(path, &f("waypoints"), "needs at least one point");
                        }
                        let mut pts = Vec::with_capacity(w.len());
                        for (i, p) in w.iter().enumerate() {
                            pts.push(finite3(path, &format!("maneuvers[{k}].waypoints[{i}]"), *p)?);
                        }
                        Path3::Waypoints(pts)
                    }
                    (None, None, None) => {
                        return fail(path, &f("to"), "missing: give `to`, `by` or `waypoints`")
                    }
                    _ => return fail(path, &f("to"), "give only one of `to`, `by` and `waypoints`"),
                };
                let speed = positive(path, &f("speed"), m.speed.unwrap_or(0.2))?;
                ManeuverKind::Translate { path: route, speed }
            }
            "rotate" => {
                only(&["angle_deg", "rate_deg_s"])?;
                let Some(angle) = m.angle_deg else {
                    return fail(path, &f("angle_deg"), "missing");
                };
                let angle_deg = crate::error::finite(path, &f("angle_deg"), angle)?;
                let rate_deg_s = positive(path, &f("rate_deg_s"), m.rate_deg_s.unwrap_or(10.0))?;
                ManeuverKind::Rotate {
                    angle_deg,
                    rate_deg_s,
                }
            }
            "scale" => {
                only(&["factor", "rate"])?;
                let Some(factor) = m.factor else {
                    return fail(path, &f("factor"), "missing");
                };
                let factor = positive(path, &f("factor"), factor)?;
                if !(0.1..=10.0).contains(&factor) {
                    return fail(path, &f("factor"), format!("must be in [0.1, 10], got {factor}"));
                }
                let rate = positive(path, &f("rate"), m.rate.unwrap_or(0.1))?;
                ManeuverKind::Scale { factor, rate }
            }
            "reshape" => {
                only(&["formation", "assign"])?;
                let Some(rel) = &m.formation else {
                    return fail(path, &f("formation"), "missing: the formation file to reshape to");
                };
                let fpath = dir.join(rel);
                let mut target = Formation::load(&fpath)?;
                if target.n() != base.n() {
                    return fail(
                        path,
                        &f("formation"),
                        format!(
                            "{} has {} agents but the scenario's formation has {}",
                            fpath.display(),
                            target.n(),
                            base.n()
                        ),
                    );
                }
                match m.assign.as_deref().unwrap_or("as-listed") {
                    "as-listed" => {}
                    "shortest" => target = target.permuted(&assign_shortest(&current.points, &target.points)),
                    other => {
                        return fail(
                            path,
                            &f("assign"),
                            format!("unknown assignment `{other}` (expected \"as-listed\" or \"shortest\")"),
                        )
                    }
                }
                current = target.clone();
                extra.push((fpath, target));
                ManeuverKind::Reshape {
                    formation: extra.len(),
                }
            }
            other => {
                return fail(
                    path,
                    &f("kind"),
                    format!("unknown maneuver `{other}` (expected translate, rotate, scale or reshape)"),
                )
            }
        };
        maneuvers.push(Maneuver { trigger, kind });
    }
    let raw_s = steering.unwrap_or_default();
    let n = base.n();
    for (k, rel) in raw_s.formations.iter().enumerate() {
        let fpath = dir.join(rel);
        let target = Formation::load(&fpath)?;
        if target.n() != n {
            return fail(
                path,
                &format!("steering.formations[{k}]"),
                format!(
                    "{} has {} agents but the scenario's formation has {n}",
                    fpath.display(),
                    target.n()
                ),
            );
        }
        extra.push((fpath, target));
    }
    let leaders = match raw_s.leaders {
        Some(l) => {
            if l.is_empty() {
                return fail(path, "steering.leaders", "needs at least one agent");
            }
            for (i, a) in l.iter().enumerate() {
                if *a as usize >= n {
                    return fail(
                        path,
                        "steering.leaders",
                        format!("agent {a} is not in the formation (ids 0..{n})"),
                    );
                }
                if l[..i].contains(a) {
                    return fail(path, "steering.leaders", format!("agent {a} is listed twice"));
                }
            }
            l
        }
        None => default_leaders(&base.points),
    };
    let gain = positive(path, "steering.gain", raw_s.gain.unwrap_or(d_gain()))?;
    let assemble = match (raw_s.assemble_scale, raw_s.assemble_rate) {
        (None, None) => None,
        (None, Some(_)) => return fail(path, "steering.assemble_rate", "only with `assemble_scale`"),
        (Some(sc), rate) => {
            let scale = positive(path, "steering.assemble_scale", sc)?;
            if !(1.0..=3.0).contains(&scale) {
                return fail(
                    path,
                    "steering.assemble_scale",
                    format!("must be in [1, 3] (1: assemble at the formation's own size), got {scale}"),
                );
            }
            let rate = positive(path, "steering.assemble_rate", rate.unwrap_or(0.03))?;
            // Exactly 1 is the formation's own size: nothing to do.
            (scale > 1.0).then_some(Assemble { scale, rate })
        }
    };
    Ok(Checked {
        maneuvers,
        extra_formations: extra,
        steering: Steering {
            leaders,
            gain,
            feedforward: raw_s.feedforward.unwrap_or(Feedforward::All),
            assemble,
        },
    })
}

/// The two agents farthest apart horizontally in the formation (lower ids win ties): two
/// leaders at distinct horizontal positions pin both the translation and the yaw.
pub fn default_leaders(points: &[[f64; 3]]) -> Vec<u32> {
    let mut best = (0usize, 1usize.min(points.len().saturating_sub(1)), -1.0f64);
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            let d = (points[i][0] - points[j][0]).hypot(points[i][1] - points[j][1]);
            if d > best.2 + 1e-9 {
                best = (i, j, d);
            }
        }
    }
    vec![best.0 as u32, best.1 as u32]
}

#[cfg(test)]
mod tests {
    use super::super::testing::{fails_at, parses, setup, BASE};
    use super::*;

    fn with(extra: &str) -> String {
        format!("{BASE}{extra}")
    }

    #[test]
    fn each_kind_parses_with_defaults() {
        let s = parses(&with(
            "[[maneuvers]]\nkind='translate'\nto=[1,2,3]\nat_s=5\n\
             [[maneuvers]]\nkind='rotate'\nangle_deg=-90\nafter='converged'\ndelay_s=1\n\
             [[maneuvers]]\nkind='scale'\nfactor=1.5\nafter='converged'\n\
             [[maneuvers]]\nkind='translate'\nby=[0,1,0]\nspeed=0.5\nat_s=0\n",
        ));
        assert_eq!(
            s.maneuvers,
            vec![
                Maneuver {
                    trigger: Trigger::At(5.0),
                    kind: ManeuverKind::Translate {
                        path: Path3::Waypoints(vec![[1.0, 2.0, 3.0]]),
                        speed: 0.2
                    }
                },
                Maneuver {
                    trigger: Trigger::Converged { delay_s: 1.0 },
                    kind: ManeuverKind::Rotate {
                        angle_deg: -90.0,
                        rate_deg_s: 10.0
                    }
                },
                Maneuver {
                    trigger: Trigger::Converged { delay_s: 0.0 },
                    kind: ManeuverKind::Scale {
                        factor: 1.5,
                        rate: 0.1
                    }
                },
                Maneuver {
                    trigger: Trigger::At(0.0),
                    kind: ManeuverKind::Translate {
                        path: Path3::By([0.0, 1.0, 0.0]),
                        speed: 0.5
                    }
                },
            ]
        );
        assert_eq!(s.formations.len(), 1, "no reshape: only the scenario's formation");
        assert_eq!(s.steering.gain, 0.6);
        assert_eq!(s.steering.leaders.len(), 2);
    }

    #[test]
    fn no_maneuvers_by_default() {
        let s = parses(BASE);
        assert!(s.maneuvers.is_empty());
        assert_eq!(s.formations.len(), 1);
        assert_eq!(s.steering.assemble, None, "the formation's own size by default");
    }

    #[test]
    fn assembling_wide_parses_with_a_default_rate_and_1_means_off() {
        let s = parses(&with("[steering]\nassemble_scale=1.5\n"));
        assert_eq!(
            s.steering.assemble,
            Some(Assemble {
                scale: 1.5,
                rate: 0.03
            })
        );
        let s = parses(&with("[steering]\nassemble_scale=2\nassemble_rate=0.1\n"));
        assert_eq!(
            s.steering.assemble,
            Some(Assemble {
                scale: 2.0,
                rate: 0.1
            })
        );
        assert_eq!(
            parses(&with("[steering]\nassemble_scale=1\n")).steering.assemble,
            None
        );
    }

    #[test]
    fn default_leaders_are_the_widest_horizontal_pair() {
        let pts = [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [3.0, 0.0, 0.0], [1.0, 1.0, 0.0]];
        assert_eq!(default_leaders(&pts), vec![0, 2]);
        // A vertical pair is no use for the yaw, however far apart.
        let pts = [[0.0, 0.0, 0.0], [0.0, 0.0, 9.0], [0.5, 0.0, 0.0]];
        assert_eq!(default_leaders(&pts), vec![0, 2]);
    }

    #[test]
    fn each_check_names_its_field() {
        let m = |body: &str| with(&format!("[[maneuvers]]\n{body}\n"));
        let cases: Vec<(String, &str, &str)> = vec![
            (
                m("kind='fly'\nat_s=1"),
                "maneuvers[0].kind",
                "unknown maneuver `fly`",
            ),
            (m("kind='rotate'\nangle_deg=9"), "maneuvers[0].at_s", "missing"),
            (
                m("kind='rotate'\nangle_deg=9\nat_s=1\nafter='converged'"),
                "maneuvers[0].after",
                "not both",
            ),
            (
                m("kind='rotate'\nangle_deg=9\nafter='landed'"),
                "maneuvers[0].after",
                "unknown trigger",
            ),
            (
                m("kind='rotate'\nangle_deg=9\nat_s=1\ndelay_s=2"),
                "maneuvers[0].delay_s",
                "only with",
            ),
            (m("kind='rotate'\nat_s=1"), "maneuvers[0].angle_deg", "missing"),
            (
                m("kind='rotate'\nangle_deg=9\nat_s=1\nspeed=2"),
                "maneuvers[0].speed",
                "does not apply to kind = \"rotate\"",
            ),
            (m("kind='translate'\nat_s=1"), "maneuvers[0].to", "missing"),
            (
                m("kind='translate'\nat_s=1\nto=[1,2,3]\nby=[1,0,0]"),
                "maneuvers[0].to",
                "only one of",
            ),
            (
                m("kind='translate'\nat_s=1\nto=[1,nan,3]"),
                "maneuvers[0].to",
                "finite",
            ),
            (
                m("kind='translate'\nat_s=1\nwaypoints=[]"),
                "maneuvers[0].waypoints",
                "at least one",
            ),
            (
                m("kind='translate'\nat_s=1\nby=[1,0,0]\nspeed=0"),
                "maneuvers[0].speed",
                "positive",
            ),
            (
                m("kind='scale'\nat_s=1\nfactor=20"),
                "maneuvers[0].factor",
                "[0.1, 10]",
            ),
            (
                m("kind='scale'\nat_s=1\nfactor=-1"),
                "maneuvers[0].factor",
                "positive",
            ),
            (m("kind='reshape'\nat_s=1"), "maneuvers[0].formation", "missing"),
            (
                m("kind='reshape'\nat_s=1\nformation='f.toml'\nassign='random'"),
                "maneuvers[0].assign",
                "unknown assignment",
            ),
            (
                with("[steering]\nleaders=[]\n"),
                "steering.leaders",
                "at least one",
            ),
            (
                with("[steering]\nleaders=[0,9]\n"),
                "steering.leaders",
                "not in the formation",
            ),
            (with("[steering]\nleaders=[1,1]\n"), "steering.leaders", "twice"),
            (with("[steering]\ngain=0\n"), "steering.gain", "positive"),
            (
                with("[steering]\nassemble_scale=0.8\n"),
                "steering.assemble_scale",
                "[1, 3]",
            ),
            (
                with("[steering]\nassemble_scale=nan\n"),
                "steering.assemble_scale",
                "",
            ),
            (
                with("[steering]\nassemble_scale=1.5\nassemble_rate=0\n"),
                "steering.assemble_rate",
                "positive",
            ),
            (
                with("[steering]\nassemble_rate=0.1\n"),
                "steering.assemble_rate",
                "only with",
            ),
        ];
        for (text, field, message) in &cases {
            let err = fails_at(text, field);
            assert!(err.message.contains(message), "{err}\nin:\n{text}");
        }
        // A missing formation file is named in the error.
        let err = setup(&m("kind='reshape'\nat_s=1\nformation='nope.toml'")).unwrap_err();
        assert!(err.to_string().contains("nope.toml"), "{err}");
    }
}
