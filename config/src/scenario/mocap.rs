//! `[mocap]`: the fake Vicon that `sensing.source = "vicon"` reads, with its timing, noise
//! and scripted faults. It is written as-is (no separate raw form).

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg, positive, probability};
use crate::error::ConfigError;

/// How the fake Vicon reports an occluded body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OcclusionStyle {
    /// Listed with `occluded = true` (Vicon DataStream's flag).
    Flag,
    /// Left out of the frame (libmotioncapture's behaviour).
    Absent,
}

/// One scripted occlusion: agent `agent`'s body is not seen during the window.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    pub agent: u32,
    pub start_s: f64,
    pub duration_s: f64,
}

/// A time window of mission time (s).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    pub start_s: f64,
    pub duration_s: f64,
}

/// The fake Vicon (`sensing.source = "vicon"`): rate, timing, noise and faults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mocap {
    /// Camera frames per second.
    pub rate_hz: f64,
    /// Fixed capture-to-output latency (s).
    pub latency_s: f64,
    /// Extra latency drawn uniformly in [0, jitter_s] per frame (bursts when > 1/rate).
    pub jitter_s: f64,
    /// Gaussian position noise per axis (m).
    pub noise_std: f64,
    /// Gaussian attitude noise per axis (degrees).
    pub rotation_noise_deg: f64,
    /// Probability that a whole frame is lost (a gap in frame numbers).
    pub drop_prob: f64,
    /// Probability, per body and frame, of an outlier jump of `outlier_m`.
    pub outlier_prob: f64,
    pub outlier_m: f64,
    /// Body names are `<body_prefix><agent id + first_body>`: cf1, cf2, ...
    pub body_prefix: String,
    pub first_body: u32,
    pub occlusion_style: OcclusionStyle,
    /// Scripted occlusions.
    pub occlusions: Vec<Occlusion>,
    /// Random occlusion episodes: expected starts per body per second ...
    pub occlusion_rate_hz: f64,
    /// ... each lasting this long (s).
    pub occlusion_duration_s: f64,
    /// No frames at all during these windows (frame numbers go on: a gap).
    pub stalls: Vec<Window>,
    /// The mocap system restarts: no frames for the window, then frame numbers (and the
    /// vendor clock) start again from zero.
    pub restarts: Vec<Window>,
}

impl Default for Mocap {
    fn default() -> Self {
        Mocap {
            rate_hz: 100.0,
            latency_s: 0.004,
            jitter_s: 0.001,
            noise_std: 0.0005,
            rotation_noise_deg: 0.1,
            drop_prob: 0.0,
            outlier_prob: 0.0,
            outlier_m: 0.3,
            body_prefix: "cf".into(),
            first_body: 1,
            occlusion_style: OcclusionStyle::Flag,
            occlusions: Vec::new(),
            occlusion_rate_hz: 0.0,
            occlusion_duration_s: 0.3,
            stalls: Vec::new(),
            restarts: Vec::new(),
        }
    }
}

impl Mocap {
    /// The mocap body name of agent `id`.
    pub fn body_name(&self, id: u32) -> String {
        format!("{}{}", self.body_prefix, id as u64 + self.first_body as u64)
    }

    /// The agent id a body name stands for, if it is one of ours.
    pub fn agent_of(&self, name: &str) -> Option<u32> {
        let digits = name.strip_prefix(self.body_prefix.as_str())?;
        if digits.is_empty() || (digits.len() > 1 && digits.starts_with('0')) {
            return None;
        }
        if !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let k: u64 = digits.parse().ok()?;
        k.checked_sub(self.first_body as u64)
            .and_then(|id| u32::try_from(id).ok())
    }
}

impl Mocap {
    /// Check `[mocap]` on its own; that occlusions name agents of the formation is
    /// `rules::occlusions_name_formation_agents`.
    pub(super) fn check(&self, path: &Path) -> Result<(), ConfigError> {
        let m = self;
        if positive(path, "mocap.rate_hz", m.rate_hz)? > 2000.0 {
            return fail(path, "mocap.rate_hz", "must be at most 2000 Hz");
        }
        nonneg(path, "mocap.latency_s", m.latency_s)?;
        nonneg(path, "mocap.jitter_s", m.jitter_s)?;
        nonneg(path, "mocap.noise_std", m.noise_std)?;
        nonneg(path, "mocap.rotation_noise_deg", m.rotation_noise_deg)?;
        probability(path, "mocap.drop_prob", m.drop_prob)?;
        probability(path, "mocap.outlier_prob", m.outlier_prob)?;
        nonneg(path, "mocap.outlier_m", m.outlier_m)?;
        nonneg(path, "mocap.occlusion_rate_hz", m.occlusion_rate_hz)?;
        nonneg(path, "mocap.occlusion_duration_s", m.occlusion_duration_s)?;
        if m.body_prefix.is_empty()
            || m.body_prefix.len() > 32
            || !m
                .body_prefix
                .chars()
                .all(|c| c.is_ascii_alphabetic() || c == '_' || c == '-')
        {
            return fail(
                path,
                "mocap.body_prefix",
                "must be 1..=32 ASCII letters, '-' or '_' (names are prefix + number)",
            );
        }
        for (i, o) in m.occlusions.iter().enumerate() {
            nonneg(path, &format!("mocap.occlusions[{i}].start_s"), o.start_s)?;
            nonneg(path, &format!("mocap.occlusions[{i}].duration_s"), o.duration_s)?;
        }
        for (name, list) in [("stalls", &m.stalls), ("restarts", &m.restarts)] {
            for (i, w) in list.iter().enumerate() {
                nonneg(path, &format!("mocap.{name}[{i}].start_s"), w.start_s)?;
                nonneg(path, &format!("mocap.{name}[{i}].duration_s"), w.duration_s)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, fails, fails_at, parses, BASE};
    use super::*;

    #[test]
    fn explicit_and_default_mocap_parse() {
        assert_eq!(parses(BASE).mocap, Mocap::default());
        let m = parses(&base_with(
            "mocap",
            "rate_hz=200\nbody_prefix='uav_'\nfirst_body=0\nocclusion_style='absent'\n\
             occlusions=[{agent=3,start_s=1,duration_s=0.5}]\nstalls=[{start_s=2,duration_s=1}]\n\
             restarts=[{start_s=5,duration_s=0.2}]",
        ))
        .mocap;
        assert_eq!(m.rate_hz, 200.0);
        assert_eq!(m.occlusion_style, OcclusionStyle::Absent);
        assert_eq!(
            m.occlusions,
            vec![Occlusion {
                agent: 3,
                start_s: 1.0,
                duration_s: 0.5
            }]
        );
        assert_eq!((m.stalls[0].start_s, m.restarts[0].duration_s), (2.0, 0.2));
        assert_eq!(m.body_name(3), "uav_3");
        assert_eq!(m.noise_std, Mocap::default().noise_std);
    }

    #[test]
    fn body_names_round_trip_and_foreign_names_are_not_agents() {
        let m = Mocap::default();
        assert_eq!(m.body_name(0), "cf1");
        assert_eq!(m.agent_of("cf1"), Some(0));
        assert_eq!(m.agent_of("cf12"), Some(11));
        for name in ["cf", "cf0", "cf01", "cf1a", "xy1", "cf-1", "cf99999999999"] {
            assert_eq!(m.agent_of(name), None, "{name}");
        }
    }

    #[test]
    fn each_check_names_its_field() {
        let m = |line: &str| base_with("mocap", line);
        let mut cases = vec![
            (m("rate_hz=0"), "mocap.rate_hz", "must be positive, got 0"),
            (m("rate_hz=2001"), "mocap.rate_hz", "must be at most 2000 Hz"),
            (
                m("drop_prob=1.5"),
                "mocap.drop_prob",
                "must be a probability in [0, 1], got 1.5",
            ),
            (
                m("outlier_prob=-0.1"),
                "mocap.outlier_prob",
                "must be a probability in [0, 1], got -0.1",
            ),
            (
                m("occlusions=[{agent=1,start_s=-1,duration_s=1}]"),
                "mocap.occlusions[0].start_s",
                "must be >= 0, got -1",
            ),
            (
                m("occlusions=[{agent=1,start_s=0,duration_s=1},{agent=1,start_s=2,duration_s=nan}]"),
                "mocap.occlusions[1].duration_s",
                "must be a finite number, got NaN",
            ),
            (
                m("stalls=[{start_s=-2,duration_s=1}]"),
                "mocap.stalls[0].start_s",
                "must be >= 0, got -2",
            ),
            (
                m("restarts=[{start_s=2,duration_s=-1}]"),
                "mocap.restarts[0].duration_s",
                "must be >= 0, got -1",
            ),
        ];
        for name in [
            "latency_s",
            "jitter_s",
            "noise_std",
            "rotation_noise_deg",
            "outlier_m",
            "occlusion_rate_hz",
            "occlusion_duration_s",
        ] {
            fails(
                &m(&format!("{name}=-1")),
                &format!("mocap.{name}"),
                "must be >= 0, got -1",
            );
        }
        let prefix = "must be 1..=32 ASCII letters, '-' or '_' (names are prefix + number)";
        for bad in ["''", "'c f'", "'cf1'", "'ç'", &format!("'{}'", "a".repeat(33))] {
            cases.push((m(&format!("body_prefix={bad}")), "mocap.body_prefix", prefix));
        }
        all_fail(&cases);
        parses(&m(&format!("body_prefix='{}'", "a".repeat(32))));
        fails_at(&m("occlusion_style='hidden'"), "mocap.occlusion_style");
        fails_at(&m("first_body=-1"), "mocap.first_body");
        fails_at(&m("cameras=8"), "mocap.cameras");
    }
}
