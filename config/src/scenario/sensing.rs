//! `[sensing]`: what each agent measures of its neighbours, and where the measurements come
//! from.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg, opt_positive, positive, probability};
use crate::error::{finite, ConfigError};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Yaw {
    /// Each agent's frame gets a yaw drawn from the scenario seed.
    Random,
    /// The same yaw (degrees) for every agent.
    Fixed(f64),
}

/// Where measurements come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensingSource {
    /// The world computes each agent's relative measurements itself.
    Direct,
    /// The world only publishes motion-capture frames (a fake Vicon); the separate
    /// `skein-sensing` process turns them into measurements.
    Vicon,
}

/// Which frame an agent's measurements (and so its commands) are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensingFrame {
    /// z along true vertical, x along the vehicle's heading.
    Level,
    /// The vehicle's body frame: tilts with its attitude (the authors' Vicon body axes).
    Body,
}

/// `[sensing.imu]`: each agent's z axis is its own vehicle's gravity estimate, from a
/// simulated IMU (accelerometer and gyro, each with a bias of seeded random direction and
/// white noise) through a complementary filter, as a Crazyflie estimates its attitude. The
/// estimate tilts while the vehicle accelerates and settles `accel_bias / g` off vertical.
/// Direct sensing, level frame only.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Imu {
    /// Accelerometer bias magnitude, body frame, random direction per vehicle (m/s^2).
    #[serde(default = "d_accel_bias")]
    pub accel_bias: f64,
    /// Accelerometer white noise per axis per sample (m/s^2).
    #[serde(default = "d_accel_noise")]
    pub accel_noise_std: f64,
    /// Gyro bias magnitude, random direction per vehicle (rad/s).
    #[serde(default = "d_gyro_bias")]
    pub gyro_bias: f64,
    /// Gyro white noise per axis per sample (rad/s).
    #[serde(default = "d_gyro_noise")]
    pub gyro_noise_std: f64,
    /// Complementary-filter gain: how fast the estimate is pulled towards the measured
    /// specific force (1/s). The Crazyflie firmware's Mahony filter uses 2 Kp = 0.8.
    #[serde(default = "d_filter_gain")]
    pub filter_gain: f64,
}

fn d_accel_bias() -> f64 {
    0.05
}
fn d_accel_noise() -> f64 {
    0.1
}
fn d_gyro_bias() -> f64 {
    0.005
}
fn d_gyro_noise() -> f64 {
    0.005
}
fn d_filter_gain() -> f64 {
    0.8
}

#[derive(Debug, Clone, PartialEq)]
pub struct Sensing {
    /// Direct source: Gaussian noise on each relative position, per axis (m).
    pub noise_std: f64,
    pub yaw: Yaw,
    pub source: SensingSource,
    pub frame: SensingFrame,
    /// Direct source: delay between taking a measurement and delivering it (s).
    pub latency_s: f64,
    /// Measurements per second per agent; `None`: one per world step.
    pub rate_hz: Option<f64>,
    /// Probability that a neighbour is left out of one measurement.
    pub dropout: f64,
    /// Neighbours farther than this are not measured (the graph varies in time).
    pub range_m: Option<f64>,
    /// Vicon source: a body whose last good pose is older than this is stale (s).
    pub stale_after_s: f64,
    /// Vicon source: a pose implying a faster jump than this (m/s) is an outlier.
    pub max_jump_speed: f64,
    /// `[sensing.imu]`: the agents' vertical from simulated IMUs (`None`: true vertical).
    pub imu: Option<Imu>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawYaw {
    Name(String),
    Degrees(f64),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSensing {
    #[serde(default)]
    noise_std: f64,
    #[serde(default = "d_yaw")]
    yaw: RawYaw,
    #[serde(default = "d_source")]
    source: SensingSource,
    #[serde(default = "d_frame")]
    frame: SensingFrame,
    #[serde(default)]
    latency_s: f64,
    #[serde(default)]
    rate_hz: Option<f64>,
    #[serde(default)]
    dropout: f64,
    #[serde(default)]
    range_m: Option<f64>,
    #[serde(default = "d_stale_body")]
    stale_after_s: f64,
    #[serde(default = "d_jump")]
    max_jump_speed: f64,
    #[serde(default)]
    imu: Option<Imu>,
}

impl Default for RawSensing {
    fn default() -> Self {
        RawSensing {
            noise_std: 0.0,
            yaw: d_yaw(),
            source: d_source(),
            frame: d_frame(),
            latency_s: 0.0,
            rate_hz: None,
            dropout: 0.0,
            range_m: None,
            stale_after_s: d_stale_body(),
            max_jump_speed: d_jump(),
            imu: None,
        }
    }
}

fn d_yaw() -> RawYaw {
    RawYaw::Name("random".into())
}
fn d_source() -> SensingSource {
    SensingSource::Direct
}
fn d_frame() -> SensingFrame {
    SensingFrame::Level
}
fn d_stale_body() -> f64 {
    0.1
}
fn d_jump() -> f64 {
    5.0
}

impl RawSensing {
    /// Check `[sensing]` on its own; what the Vicon source forbids is in `rules`.
    pub(super) fn check(self, path: &Path) -> Result<Sensing, ConfigError> {
        let yaw = match &self.yaw {
            RawYaw::Name(s) if s == "random" => Yaw::Random,
            RawYaw::Name(s) => {
                return fail(
                    path,
                    "sensing.yaw",
                    format!("expected \"random\" or a number of degrees, got \"{s}\""),
                )
            }
            RawYaw::Degrees(d) => Yaw::Fixed(finite(path, "sensing.yaw", *d)?),
        };
        Ok(Sensing {
            noise_std: nonneg(path, "sensing.noise_std", self.noise_std)?,
            yaw,
            source: self.source,
            frame: self.frame,
            latency_s: nonneg(path, "sensing.latency_s", self.latency_s)?,
            rate_hz: opt_positive(path, "sensing.rate_hz", self.rate_hz)?,
            dropout: probability(path, "sensing.dropout", self.dropout)?,
            range_m: opt_positive(path, "sensing.range_m", self.range_m)?,
            stale_after_s: positive(path, "sensing.stale_after_s", self.stale_after_s)?,
            max_jump_speed: positive(path, "sensing.max_jump_speed", self.max_jump_speed)?,
            imu: match self.imu {
                None => None,
                Some(m) => {
                    nonneg(path, "sensing.imu.accel_bias", m.accel_bias)?;
                    nonneg(path, "sensing.imu.accel_noise_std", m.accel_noise_std)?;
                    nonneg(path, "sensing.imu.gyro_bias", m.gyro_bias)?;
                    nonneg(path, "sensing.imu.gyro_noise_std", m.gyro_noise_std)?;
                    positive(path, "sensing.imu.filter_gain", m.filter_gain)?;
                    Some(m)
                }
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, fails_at, parses};
    use super::*;

    #[test]
    fn explicit_and_default_sensing_parse() {
        let s = parses(&base_with(
            "sensing",
            "noise_std=0.01\nyaw=30\nframe='body'\nlatency_s=0.02\nrate_hz=25\ndropout=0.1\nrange_m=3\nstale_after_s=0.2\nmax_jump_speed=4",
        ))
        .sensing;
        assert_eq!(
            s,
            Sensing {
                noise_std: 0.01,
                yaw: Yaw::Fixed(30.0),
                source: SensingSource::Direct,
                frame: SensingFrame::Body,
                latency_s: 0.02,
                rate_hz: Some(25.0),
                dropout: 0.1,
                range_m: Some(3.0),
                stale_after_s: 0.2,
                max_jump_speed: 4.0,
                imu: None,
            }
        );
        let imu = parses(&base_with("sensing", "imu = { accel_bias = 0.2 }"))
            .sensing
            .imu;
        assert_eq!(
            imu,
            Some(Imu {
                accel_bias: 0.2,
                accel_noise_std: 0.1,
                gyro_bias: 0.005,
                gyro_noise_std: 0.005,
                filter_gain: 0.8,
            })
        );
        // An empty table gets the same defaults as none at all.
        let empty = parses(&base_with("sensing", "")).sensing;
        assert_eq!(empty, parses(super::super::testing::BASE).sensing);
        assert_eq!(
            (empty.yaw, empty.source, empty.frame, empty.rate_hz, empty.range_m),
            (
                Yaw::Random,
                SensingSource::Direct,
                SensingFrame::Level,
                None,
                None
            )
        );
        assert_eq!((empty.stale_after_s, empty.max_jump_speed), (0.1, 5.0));
        let v = parses(&base_with("sensing", "source='vicon'")).sensing;
        assert_eq!(v.source, SensingSource::Vicon);
    }

    #[test]
    fn each_check_names_its_field() {
        let s = |line: &str| base_with("sensing", line);
        all_fail(&[
            (
                s("yaw='north'"),
                "sensing.yaw",
                "expected \"random\" or a number of degrees, got \"north\"",
            ),
            (s("yaw=nan"), "sensing.yaw", "must be a finite number, got NaN"),
            (s("noise_std=-1"), "sensing.noise_std", "must be >= 0, got -1"),
            (s("latency_s=-0.5"), "sensing.latency_s", "must be >= 0, got -0.5"),
            (s("rate_hz=0"), "sensing.rate_hz", "must be positive, got 0"),
            (
                s("dropout=1.5"),
                "sensing.dropout",
                "must be a probability in [0, 1], got 1.5",
            ),
            (s("range_m=-3"), "sensing.range_m", "must be positive, got -3"),
            (
                s("stale_after_s=0"),
                "sensing.stale_after_s",
                "must be positive, got 0",
            ),
            (
                s("max_jump_speed=inf"),
                "sensing.max_jump_speed",
                "must be a finite number, got inf",
            ),
        ]);
        fails_at(&s("source='radar'"), "sensing.source");
        fails_at(&s("frame='world'"), "sensing.frame");
        fails_at(&s("gain=2"), "sensing.gain");
    }
}
