//! A simulated IMU and the gravity estimate an agent's frame is built on
//! (`[sensing.imu]`). The paper's premise is that each vehicle's z axis comes from its own
//! gravity estimate; a real one tilts while the vehicle accelerates (an accelerometer
//! cannot tell acceleration from gravity) and settles off vertical by its bias. This is
//! the Crazyflie's way of estimating it: a complementary (Mahony-style) filter that turns
//! the estimate with the gyro and pulls it towards the measured specific force.
//!
//! The IMU is emulated from the vehicle's own motion, so it works with every vehicle
//! model: the specific force is the velocity change per substep plus gravity, the rate is
//! the attitude change per substep, both in the body frame, each with a fixed bias of
//! seeded random direction and white noise.

use nalgebra::{Rotation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use skein_config::scenario::Imu;

use crate::quadrotor::GRAVITY;

/// One vehicle's IMU and its filter's estimate of "up".
#[derive(Debug, Clone)]
pub struct GravityEstimator {
    cfg: Imu,
    /// The estimate of world up, in the body frame (unit).
    up_body: Vector3<f64>,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    rng: ChaCha8Rng,
    /// Velocity and attitude at the previous substep.
    last: Option<([f64; 3], UnitQuaternion<f64>)>,
}

fn random_direction(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

impl GravityEstimator {
    /// Vehicle `i`'s estimator, initialised to the true vertical of attitude `att` (a
    /// vehicle calibrated at rest on the ground). Its biases come from `seed` and `i`
    /// alone, on a stream of their own, so no other draw moves them.
    pub fn new(cfg: &Imu, seed: u64, i: usize, att: &UnitQuaternion<f64>) -> GravityEstimator {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1a0u64.wrapping_mul(i as u64 + 1));
        rng.set_stream(9);
        let accel_bias = random_direction(&mut rng) * cfg.accel_bias;
        let gyro_bias = random_direction(&mut rng) * cfg.gyro_bias;
        GravityEstimator {
            cfg: cfg.clone(),
            up_body: att.inverse() * Vector3::z(),
            accel_bias,
            gyro_bias,
            rng,
            last: None,
        }
    }

    fn noise(&mut self, std: f64) -> Vector3<f64> {
        if std <= 0.0 {
            return Vector3::zeros();
        }
        let mut s = || -> f64 { StandardNormal.sample(&mut self.rng) };
        Vector3::new(s(), s(), s()) * std
    }

    /// One IMU sample after a substep of `h` seconds that left the vehicle at `vel`
    /// (world) and `att` (body to world), and the filter's update.
    pub fn update(&mut self, h: f64, vel: [f64; 3], att: &UnitQuaternion<f64>) {
        let Some((v0, q0)) = self.last.replace((vel, *att)) else {
            return;
        };
        if h <= 0.0 {
            return;
        }
        // What the sensors read: specific force (acceleration minus gravity, so +g up at
        // rest) and body rate, in the body frame.
        let accel = (Vector3::from(vel) - Vector3::from(v0)) / h + Vector3::z() * GRAVITY;
        let noise_a = self.noise(self.cfg.accel_noise_std);
        let noise_g = self.noise(self.cfg.gyro_noise_std);
        let f_body = att.inverse() * accel + self.accel_bias + noise_a;
        let rate = (q0.inverse() * att).scaled_axis() / h + self.gyro_bias + noise_g;
        // A vector fixed in the world turns the other way in the body frame.
        self.up_body = Rotation3::new(-rate * h) * self.up_body;
        let n = f_body.norm();
        if n > 1e-6 {
            let k = (self.cfg.filter_gain * h).min(1.0);
            self.up_body += (f_body / n - self.up_body) * k;
        }
        let n = self.up_body.norm();
        if n > 1e-9 {
            self.up_body /= n;
        }
    }

    /// The estimate of up, in the world frame, for a vehicle at attitude `att`.
    pub fn up_world(&self, att: &UnitQuaternion<f64>) -> Vector3<f64> {
        att * self.up_body
    }

    /// The smallest rotation that takes the true vertical to the estimated one: an agent
    /// whose level frame is `r` (frame to world) flies in `error * r`.
    pub fn error(&self, att: &UnitQuaternion<f64>) -> Rotation3<f64> {
        let up = self.up_world(att);
        let z = Vector3::z();
        let axis = z.cross(&up);
        let s = axis.norm();
        let angle = s.atan2(z.dot(&up));
        if s < 1e-15 {
            return Rotation3::identity();
        }
        Rotation3::from_axis_angle(&Unit::new_unchecked(axis / s), angle)
    }

    /// How far the estimate is off vertical (rad).
    pub fn tilt_error(&self, att: &UnitQuaternion<f64>) -> f64 {
        self.up_world(att).z.clamp(-1.0, 1.0).acos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(accel_bias: f64, gyro_bias: f64, noise: bool) -> Imu {
        Imu {
            accel_bias,
            accel_noise_std: if noise { 0.1 } else { 0.0 },
            gyro_bias,
            gyro_noise_std: if noise { 0.005 } else { 0.0 },
            filter_gain: 0.8,
        }
    }

    #[test]
    fn at_rest_it_settles_at_the_accelerometer_bias_angle() {
        let att = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7);
        let mut e = GravityEstimator::new(&cfg(0.1, 0.0, false), 3, 0, &att);
        for _ in 0..20_000 {
            e.update(0.002, [0.0; 3], &att);
        }
        // The bias's horizontal part over g: at most 0.1 / 9.81 rad.
        let tilt = e.tilt_error(&att);
        let horizontal = {
            let b = att * e.accel_bias;
            (b.x * b.x + b.y * b.y).sqrt()
        };
        let expected = (horizontal / (GRAVITY + (att * e.accel_bias).z)).atan();
        assert!((tilt - expected).abs() < 1e-4, "{tilt} vs {expected}");
        assert!(tilt > 0.0 && tilt <= 0.1 / GRAVITY + 1e-6);
    }

    #[test]
    fn a_perfect_imu_on_a_turning_vehicle_stays_vertical() {
        let mut e = GravityEstimator::new(&cfg(0.0, 0.0, false), 1, 0, &UnitQuaternion::identity());
        for k in 0..5_000 {
            let att = UnitQuaternion::from_euler_angles(0.0, 0.0, k as f64 * 0.002);
            e.update(0.002, [0.0; 3], &att);
            assert!(e.tilt_error(&att) < 1e-9);
        }
    }

    #[test]
    fn it_leans_into_a_sustained_acceleration() {
        // 1 m/s^2 along world x for 3 s (a level kinematic vehicle): the accelerometer
        // says "up" leans towards +x by atan(1/g); the filter follows with gain 0.8/s.
        let att = UnitQuaternion::identity();
        let mut e = GravityEstimator::new(&cfg(0.0, 0.0, false), 1, 0, &att);
        let h = 0.002;
        for k in 0..1_500 {
            e.update(h, [k as f64 * h, 0.0, 0.0], &att);
        }
        let up = e.up_world(&att);
        let full = (1.0 / GRAVITY).atan();
        let tilt = e.tilt_error(&att);
        assert!(up.x > 0.0, "leans towards the acceleration");
        assert!(tilt > 0.8 * full && tilt < full, "{tilt} of {full}");
        // The error rotation takes true up to the estimate.
        let r = e.error(&att);
        assert!((r * Vector3::z() - up).norm() < 1e-12);
    }

    #[test]
    fn gyro_bias_is_held_off_by_the_accelerometer() {
        let att = UnitQuaternion::identity();
        let mut e = GravityEstimator::new(&cfg(0.0, 0.01, true), 5, 2, &att);
        let mut worst: f64 = 0.0;
        for _ in 0..50_000 {
            e.update(0.002, [0.0; 3], &att);
            worst = worst.max(e.tilt_error(&att));
        }
        // Steady state about bias / gain = 0.0125 rad, plus noise.
        assert!(worst < 0.03, "{worst}");
    }

    #[test]
    fn biases_are_per_vehicle_and_seeded() {
        let c = cfg(0.1, 0.01, false);
        let att = UnitQuaternion::identity();
        let a = GravityEstimator::new(&c, 7, 0, &att);
        let b = GravityEstimator::new(&c, 7, 1, &att);
        let a2 = GravityEstimator::new(&c, 7, 0, &att);
        assert_eq!(a.accel_bias, a2.accel_bias);
        assert_ne!(a.accel_bias, b.accel_bias);
        assert!((a.accel_bias.norm() - 0.1).abs() < 1e-12);
    }
}
