//! The `quadrotor` model: a rigid body driven by four motor thrusts, under a cascaded
//! velocity -> attitude -> rate controller like a Crazyflie's. The vehicle tilts to
//! accelerate, its motors lag, and it can saturate, so the agents' velocity commands are
//! followed with the dynamics the paper calls "unmodelled".
//!
//! Frames: world z up; body z along the thrust; motors in an X at 45, 135, 225 and 315
//! degrees from body x, spinning in alternate directions.

use nalgebra::{Matrix3, Matrix4, UnitQuaternion, Vector3, Vector4};
use skein_config::scenario::Quadrotor as Params;

use crate::vehicle::Env;

pub const GRAVITY: f64 = 9.81;

/// How far the velocity integrator may push (m/s^2 of acceleration).
const MAX_INTEGRAL_ACCEL: f64 = 2.0;

#[derive(Debug, Clone, PartialEq)]
pub struct Quadrotor {
    mass: f64,
    inertia: Vector3<f64>,
    max_motor: f64,
    motor_tau: f64,
    drag: f64,
    max_tilt: f64,
    kv: f64,
    ki: f64,
    kr: f64,
    kw: f64,
    max_rate: f64,
    /// [total thrust, torque x, y, z] = mix * motor thrusts.
    mix: Matrix4<f64>,
    mix_inv: Matrix4<f64>,
    /// Body rates (rad/s).
    pub omega: Vector3<f64>,
    /// Actual motor thrusts (N).
    pub motors: Vector4<f64>,
    vel_integral: Vector3<f64>,
    /// Heading the controller holds (rad): the agent's frame has a fixed yaw.
    yaw_setpoint: f64,
}

impl Quadrotor {
    pub fn new(p: &Params, yaw: f64) -> Quadrotor {
        let l = p.arm;
        let mut mix = Matrix4::zeros();
        for (i, deg) in [45.0f64, 135.0, 225.0, 315.0].iter().enumerate() {
            let (s, c) = deg.to_radians().sin_cos();
            let (rx, ry) = (l * c, l * s);
            let spin = if i % 2 == 0 { 1.0 } else { -1.0 };
            mix[(0, i)] = 1.0;
            // Torque of thrust f along body z applied at (rx, ry, 0): r x f z = (ry f, -rx f, 0).
            mix[(1, i)] = ry;
            mix[(2, i)] = -rx;
            mix[(3, i)] = spin * p.yaw_torque_per_thrust;
        }
        // The X layout with nonzero arm and yaw coefficient is always invertible, and the
        // configuration checks both are positive.
        let mix_inv = mix.try_inverse().expect("quadrotor mixer is invertible");
        let hover = p.mass * GRAVITY / 4.0;
        Quadrotor {
            mass: p.mass,
            inertia: Vector3::from(p.inertia),
            max_motor: p.max_thrust / 4.0,
            motor_tau: p.motor_time_constant_s,
            drag: p.drag,
            max_tilt: p.max_tilt_deg.to_radians(),
            kv: p.velocity_gain,
            ki: p.velocity_integral_gain,
            kr: p.attitude_gain,
            kw: p.rate_gain,
            max_rate: p.max_rate_dps.to_radians(),
            mix,
            mix_inv,
            omega: Vector3::zeros(),
            motors: Vector4::repeat(hover),
            vel_integral: Vector3::zeros(),
            yaw_setpoint: yaw,
        }
    }

    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Motors off (on the ground): no rates, no memory in the controller.
    pub fn stop(&mut self) {
        self.omega = Vector3::zeros();
        self.motors = Vector4::zeros();
        self.vel_integral = Vector3::zeros();
    }

    /// One integration substep of length `h`: run the controller on the current state,
    /// then integrate motors and rigid body (semi-implicit Euler, exponential map for
    /// the attitude).
    pub fn step(
        &mut self,
        pos: &mut Vector3<f64>,
        vel: &mut Vector3<f64>,
        att: &mut UnitQuaternion<f64>,
        v_sp: Vector3<f64>,
        env: &Env,
        h: f64,
    ) {
        let z = Vector3::z();
        let r = att.to_rotation_matrix();
        let rm = r.matrix();

        // 1. Velocity loop -> desired acceleration (with gravity compensation).
        let err = v_sp - *vel;
        if self.ki > 0.0 {
            self.vel_integral += err * h;
            let lim = MAX_INTEGRAL_ACCEL / self.ki;
            self.vel_integral = self.vel_integral.map(|x| x.clamp(-lim, lim));
        }
        let mut a = err * self.kv + self.vel_integral * self.ki;
        let max_up = 4.0 * self.max_motor / self.mass - GRAVITY;
        a.z = a.z.clamp(-0.8 * GRAVITY, 0.9 * max_up);
        let mut a_des = a + z * GRAVITY;
        // Tilt limit: the horizontal part may be at most tan(max_tilt) of the vertical.
        let horiz = (a_des.x * a_des.x + a_des.y * a_des.y).sqrt();
        let max_h = a_des.z * self.max_tilt.tan();
        if horiz > max_h && horiz > 0.0 {
            a_des.x *= max_h / horiz;
            a_des.y *= max_h / horiz;
        }

        // 2. Thrust along the current body z; desired attitude from the thrust direction
        // and the held heading.
        let b3 = rm.column(2).into_owned();
        let thrust = (self.mass * a_des.dot(&b3)).clamp(0.0, 4.0 * self.max_motor);
        let b3d = a_des.normalize();
        let b1c = Vector3::new(self.yaw_setpoint.cos(), self.yaw_setpoint.sin(), 0.0);
        let b2d = b3d.cross(&b1c).normalize();
        let b1d = b2d.cross(&b3d);
        let rd = Matrix3::from_columns(&[b1d, b2d, b3d]);

        // 3. Attitude loop -> body-rate setpoint.
        let e = rd.transpose() * rm - rm.transpose() * rd;
        let e_r = 0.5 * Vector3::new(e[(2, 1)], e[(0, 2)], e[(1, 0)]);
        let mut w_sp = -e_r * self.kr;
        let n = w_sp.norm();
        if n > self.max_rate {
            w_sp *= self.max_rate / n;
        }

        // 4. Rate loop -> torques, 5. mixer -> motor commands.
        let jw = self.inertia.component_mul(&self.omega);
        let tau = self.inertia.component_mul(&((w_sp - self.omega) * self.kw)) + self.omega.cross(&jw);
        let cmd = self.mix_inv * Vector4::new(thrust, tau.x, tau.y, tau.z);
        let keep = 1.0 - (-h / self.motor_tau).exp();
        for i in 0..4 {
            let c = cmd[i].clamp(0.0, self.max_motor);
            self.motors[i] += (c - self.motors[i]) * keep;
        }

        // 6. Rigid body with the thrusts the motors actually give.
        let w = self.mix * self.motors;
        let force = b3 * w[0] + (env.air_vel - *vel) * self.drag + env.force;
        let acc = force / self.mass - z * GRAVITY;
        let torque = Vector3::new(w[1], w[2], w[3]);
        let jw = self.inertia.component_mul(&self.omega);
        let w_dot = (torque - self.omega.cross(&jw)).component_div(&self.inertia);
        *vel += acc * h;
        *pos += *vel * h;
        self.omega += w_dot * h;
        *att = UnitQuaternion::new_normalize(
            (*att * UnitQuaternion::from_scaled_axis(self.omega * h)).into_inner(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        q: &mut Quadrotor,
        v_sp: [f64; 3],
        secs: f64,
        st: &mut (Vector3<f64>, Vector3<f64>, UnitQuaternion<f64>),
    ) -> f64 {
        let h = 1e-3;
        let mut max_tilt: f64 = 0.0;
        for _ in 0..(secs / h).round() as usize {
            q.step(
                &mut st.0,
                &mut st.1,
                &mut st.2,
                Vector3::from(v_sp),
                &Env::default(),
                h,
            );
            let tilt = st.2.to_rotation_matrix().matrix()[(2, 2)].clamp(-1.0, 1.0).acos();
            max_tilt = max_tilt.max(tilt);
        }
        max_tilt
    }

    #[test]
    fn hovers_then_tracks_a_velocity_step_by_tilting() {
        let p = Params::default();
        let mut q = Quadrotor::new(&p, 0.4);
        let mut st = (
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::zeros(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        );
        let tilt = run(&mut q, [0.0; 3], 2.0, &mut st);
        assert!(tilt < 1e-6, "hover stays level: {tilt}");
        assert!((st.0.z - 1.0).abs() < 1e-6, "hover holds height: {}", st.0.z);
        let tilt = run(&mut q, [0.5, 0.0, 0.0], 2.0, &mut st);
        // PI velocity loop: a few per cent of overshoot, gone within seconds.
        assert!((st.1.x - 0.5).abs() < 0.05, "tracks 0.5 m/s: {}", st.1);
        run(&mut q, [0.5, 0.0, 0.0], 6.0, &mut st);
        assert!((st.1.x - 0.5).abs() < 0.002, "tracks 0.5 m/s: {}", st.1);
        assert!(st.1.y.abs() < 0.01 && st.1.z.abs() < 0.01, "{}", st.1);
        let deg = tilt.to_degrees();
        assert!(
            deg > 3.0 && deg <= 25.0 + 0.5,
            "tilted to accelerate, within the limit: {deg}"
        );
        // The heading (the agent's frame) is held while it manoeuvres.
        let (_, _, yaw) = st.2.euler_angles();
        assert!((yaw - 0.4).abs() < 1e-3, "yaw {yaw}");
        // At constant velocity it flies level again (drag needs a tiny tilt).
        let now = st.2.to_rotation_matrix().matrix()[(2, 2)].acos().to_degrees();
        assert!(now < 1.0, "{now}");
    }

    #[test]
    fn integral_rejects_steady_wind() {
        let p = Params::default();
        let mut q = Quadrotor::new(&p, 0.0);
        let mut st = (
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        );
        let env = Env {
            air_vel: Vector3::new(2.0, 0.0, 0.0),
            force: Vector3::zeros(),
        };
        let h = 1e-3;
        for _ in 0..15_000 {
            q.step(&mut st.0, &mut st.1, &mut st.2, Vector3::zeros(), &env, h);
        }
        assert!(st.1.norm() < 1e-3, "no steady drift: {}", st.1);
        assert!(st.0.x > 0.0, "but it was pushed downwind first: {}", st.0);
    }
}
