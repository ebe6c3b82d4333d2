//! `[vehicle]` and `[vehicle.quadrotor]`: the simulated vehicle and its firmware watchdog.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, nonneg, positive};
use crate::error::ConfigError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleModel {
    /// Velocity tracked exactly, speed-limited.
    Kinematic,
    /// Velocity tracks the setpoint with a time constant, limited acceleration and speed.
    FirstOrder,
    /// Rigid body with motor thrusts, under a cascaded velocity -> attitude -> rate
    /// controller: the vehicle tilts to accelerate.
    Quadrotor,
}

/// What the firmware's command watchdog does after `land_after_s` without a command.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FirmwareKind {
    /// Skein's original simulated firmware: it lands by itself (kind, but no real
    /// firmware does this, so a mission that relies on it would crash on hardware).
    #[default]
    SafeLand,
    /// The real Crazyflie supervisor: it levels out after `hover_after_s` and cuts the
    /// motors after `land_after_s` (2 s in the firmware); the vehicle falls and the ground
    /// touch counts as a crash.
    Crazyflie,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    pub model: VehicleModel,
    pub max_speed: f64,
    pub radius: f64,
    /// `first-order`: time constant of the velocity response (s).
    pub time_constant_s: f64,
    /// `first-order`: acceleration limit (m/s^2).
    pub max_accel: f64,
    /// Internal integration rate: every world step is split into
    /// `ceil(substep_hz / clock.rate_hz)` equal substeps.
    pub substep_hz: f64,
    /// Firmware watchdog: without a command for this long the vehicle levels and hovers.
    pub hover_after_s: f64,
    /// Firmware watchdog: without a command for this long the vehicle lands (and stays down).
    pub land_after_s: f64,
    /// `firmware = "safe-land"` (default) or `"crazyflie"`: see [`FirmwareKind`].
    pub firmware: FirmwareKind,
    pub quadrotor: Quadrotor,
}

/// The `quadrotor` model's parameters. Defaults are a Crazyflie 2.x (27 g frame plus
/// battery and markers) with a PID-like cascaded controller, tuned for this model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Quadrotor {
    /// kg.
    pub mass: f64,
    /// Centre to motor axis (m); motors in an X.
    pub arm: f64,
    /// Principal moments of inertia (kg m^2).
    pub inertia: [f64; 3],
    /// Largest thrust of all four motors together (N).
    pub max_thrust: f64,
    /// First-order lag of each motor's thrust (s).
    pub motor_time_constant_s: f64,
    /// Yaw torque per newton of thrust (m), sign alternating between motors.
    pub yaw_torque_per_thrust: f64,
    /// Linear aerodynamic drag (kg/s): force = drag * (air velocity - vehicle velocity).
    pub drag: f64,
    /// Tilt limit of the velocity controller (degrees).
    pub max_tilt_deg: f64,
    /// Velocity loop: acceleration per m/s of velocity error (1/s).
    pub velocity_gain: f64,
    /// Velocity loop integral gain (1/s^2), so wind leaves no steady error.
    pub velocity_integral_gain: f64,
    /// Attitude loop: body rate per radian of attitude error (1/s).
    pub attitude_gain: f64,
    /// Rate loop: angular acceleration per rad/s of rate error (1/s).
    pub rate_gain: f64,
    /// Body-rate limit of the attitude loop (degrees/s).
    pub max_rate_dps: f64,
}

impl Default for Quadrotor {
    fn default() -> Self {
        Quadrotor {
            mass: 0.033,
            arm: 0.046,
            inertia: [1.66e-5, 1.66e-5, 2.93e-5],
            max_thrust: 0.6,
            motor_time_constant_s: 0.02,
            yaw_torque_per_thrust: 0.006,
            drag: 0.006,
            max_tilt_deg: 25.0,
            velocity_gain: 2.5,
            velocity_integral_gain: 1.0,
            attitude_gain: 8.0,
            rate_gain: 25.0,
            max_rate_dps: 360.0,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawVehicle {
    #[serde(default = "d_model")]
    model: VehicleModel,
    max_speed: f64,
    radius: f64,
    #[serde(default = "d_tau")]
    time_constant_s: f64,
    #[serde(default = "d_accel")]
    max_accel: f64,
    #[serde(default = "d_substep")]
    substep_hz: f64,
    #[serde(default = "d_hover_after")]
    hover_after_s: f64,
    #[serde(default = "d_land_after")]
    land_after_s: f64,
    #[serde(default)]
    firmware: FirmwareKind,
    #[serde(default)]
    quadrotor: Quadrotor,
}

fn d_model() -> VehicleModel {
    VehicleModel::Kinematic
}
fn d_tau() -> f64 {
    0.25
}
fn d_accel() -> f64 {
    2.0
}
fn d_substep() -> f64 {
    1000.0
}
fn d_hover_after() -> f64 {
    0.5
}
fn d_land_after() -> f64 {
    2.0
}

impl RawVehicle {
    /// Check `[vehicle]` on its own; `substep_hz` against the clock is
    /// `rules::substeps_at_least_clock_rate`.
    pub(super) fn check(self, path: &Path) -> Result<Vehicle, ConfigError> {
        let q = &self.quadrotor;
        for (field, v) in [
            ("vehicle.quadrotor.mass", q.mass),
            ("vehicle.quadrotor.arm", q.arm),
            ("vehicle.quadrotor.inertia", q.inertia[0]),
            ("vehicle.quadrotor.inertia", q.inertia[1]),
            ("vehicle.quadrotor.inertia", q.inertia[2]),
            ("vehicle.quadrotor.motor_time_constant_s", q.motor_time_constant_s),
            ("vehicle.quadrotor.max_tilt_deg", q.max_tilt_deg),
            ("vehicle.quadrotor.velocity_gain", q.velocity_gain),
            ("vehicle.quadrotor.attitude_gain", q.attitude_gain),
            ("vehicle.quadrotor.rate_gain", q.rate_gain),
            ("vehicle.quadrotor.max_rate_dps", q.max_rate_dps),
        ] {
            positive(path, field, v)?;
        }
        for (field, v) in [
            ("vehicle.quadrotor.yaw_torque_per_thrust", q.yaw_torque_per_thrust),
            ("vehicle.quadrotor.drag", q.drag),
            (
                "vehicle.quadrotor.velocity_integral_gain",
                q.velocity_integral_gain,
            ),
        ] {
            nonneg(path, field, v)?;
        }
        if positive(path, "vehicle.quadrotor.max_thrust", q.max_thrust)? <= q.mass * 9.81 {
            return fail(
                path,
                "vehicle.quadrotor.max_thrust",
                "must exceed the weight (mass * 9.81 N), or the vehicle cannot fly",
            );
        }
        if q.max_tilt_deg >= 80.0 {
            return fail(path, "vehicle.quadrotor.max_tilt_deg", "must be below 80 degrees");
        }
        let substep_hz = positive(path, "vehicle.substep_hz", self.substep_hz)?;
        // The lower bound, clock.rate_hz, is checked with the clock (same message).
        if substep_hz > 100_000.0 {
            return fail(
                path,
                "vehicle.substep_hz",
                "must be between clock.rate_hz and 100000 Hz",
            );
        }
        let hover_after_s = positive(path, "vehicle.hover_after_s", self.hover_after_s)?;
        if positive(path, "vehicle.land_after_s", self.land_after_s)? < hover_after_s {
            return fail(path, "vehicle.land_after_s", "must be >= vehicle.hover_after_s");
        }
        Ok(Vehicle {
            model: self.model,
            max_speed: positive(path, "vehicle.max_speed", self.max_speed)?,
            radius: positive(path, "vehicle.radius", self.radius)?,
            time_constant_s: positive(path, "vehicle.time_constant_s", self.time_constant_s)?,
            max_accel: positive(path, "vehicle.max_accel", self.max_accel)?,
            substep_hz,
            hover_after_s,
            land_after_s: self.land_after_s,
            firmware: self.firmware,
            quadrotor: self.quadrotor,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, fails, fails_at, parses, BASE};
    use super::*;

    #[test]
    fn first_order_and_quadrotor_parse() {
        let v = parses(&base_with(
            "vehicle",
            "model='first-order'\ntime_constant_s=0.3\nmax_accel=3\nsubstep_hz=500\nhover_after_s=1\nland_after_s=3\nfirmware='crazyflie'",
        ))
        .vehicle;
        assert_eq!(
            v,
            Vehicle {
                model: VehicleModel::FirstOrder,
                max_speed: 0.5,
                radius: 0.1,
                time_constant_s: 0.3,
                max_accel: 3.0,
                substep_hz: 500.0,
                hover_after_s: 1.0,
                land_after_s: 3.0,
                firmware: FirmwareKind::Crazyflie,
                quadrotor: Quadrotor::default(),
            }
        );
        let v = parses(
            &base_with("vehicle.quadrotor", "mass=0.04\ndrag=0")
                .replace("[vehicle]\n", "[vehicle]\nmodel='quadrotor'\n"),
        )
        .vehicle;
        assert_eq!(v.model, VehicleModel::Quadrotor);
        assert_eq!(
            v.quadrotor,
            Quadrotor {
                mass: 0.04,
                drag: 0.0,
                ..Quadrotor::default()
            }
        );
        // Defaults of a minimal [vehicle].
        let v = parses(&base_with("vehicle", "")).vehicle;
        assert_eq!(
            (v.model, v.time_constant_s, v.max_accel, v.substep_hz),
            (VehicleModel::Kinematic, 0.25, 2.0, 1000.0)
        );
        assert_eq!((v.hover_after_s, v.land_after_s), (0.5, 2.0));
    }

    #[test]
    fn each_check_names_its_field() {
        let v = |line: &str| base_with("vehicle", line);
        let q = |line: &str| base_with("vehicle.quadrotor", line);
        let cases = [
            (
                BASE.replace("max_speed=0.5", "max_speed=0"),
                "vehicle.max_speed",
                "must be positive, got 0",
            ),
            (
                BASE.replace("radius=0.1", "radius=nan"),
                "vehicle.radius",
                "must be a finite number, got NaN",
            ),
            (
                v("time_constant_s=-1"),
                "vehicle.time_constant_s",
                "must be positive, got -1",
            ),
            (v("max_accel=0"), "vehicle.max_accel", "must be positive, got 0"),
            (v("substep_hz=0"), "vehicle.substep_hz", "must be positive, got 0"),
            (
                v("substep_hz=200000"),
                "vehicle.substep_hz",
                "must be between clock.rate_hz and 100000 Hz",
            ),
            (
                v("hover_after_s=0"),
                "vehicle.hover_after_s",
                "must be positive, got 0",
            ),
            (
                v("land_after_s=-1"),
                "vehicle.land_after_s",
                "must be positive, got -1",
            ),
            (
                v("hover_after_s=1\nland_after_s=0.5"),
                "vehicle.land_after_s",
                "must be >= vehicle.hover_after_s",
            ),
            (
                q("inertia=[1e-5,0,1e-5]"),
                "vehicle.quadrotor.inertia",
                "must be positive, got 0",
            ),
            (
                q("max_thrust=0.3"),
                "vehicle.quadrotor.max_thrust",
                "must exceed the weight (mass * 9.81 N), or the vehicle cannot fly",
            ),
            (
                q("max_thrust=0"),
                "vehicle.quadrotor.max_thrust",
                "must be positive, got 0",
            ),
            (
                q("max_tilt_deg=80"),
                "vehicle.quadrotor.max_tilt_deg",
                "must be below 80 degrees",
            ),
        ];
        all_fail(&cases);
        for name in [
            "mass",
            "arm",
            "motor_time_constant_s",
            "max_tilt_deg",
            "velocity_gain",
            "attitude_gain",
            "rate_gain",
            "max_rate_dps",
        ] {
            let field = format!("vehicle.quadrotor.{name}");
            fails(&q(&format!("{name}=0")), &field, "must be positive, got 0");
        }
        for name in ["yaw_torque_per_thrust", "drag", "velocity_integral_gain"] {
            let field = format!("vehicle.quadrotor.{name}");
            fails(&q(&format!("{name}=-1")), &field, "must be >= 0, got -1");
        }
        // Written wrongly: serde names the field.
        fails_at(&v("model='helicopter'"), "vehicle.model");
        fails_at(&v("wings=2"), "vehicle.wings");
        fails_at(&q("rotors=6"), "vehicle.quadrotor.rotors");
    }
}
