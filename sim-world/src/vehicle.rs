//! Vehicle models. Setpoints are world-frame velocities here: the firmware
//! ([`crate::firmware`]) turns agents' local-frame commands, take-off and landing into
//! them. Each model integrates with a fixed substep chosen by the world, so lock-step stays
//! deterministic whatever the model.

use nalgebra::{UnitQuaternion, Vector3};
use skein_config::scenario::{Vehicle as VehicleCfg, VehicleModel};

use crate::quadrotor::{Quadrotor, GRAVITY};

/// What the air does to a vehicle during one substep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Env {
    /// Air velocity at the vehicle (wind), world frame (m/s).
    pub air_vel: Vector3<f64>,
    /// Any other external force (downwash), world frame (N).
    pub force: Vector3<f64>,
}

impl Default for Env {
    fn default() -> Self {
        Env {
            air_vel: Vector3::zeros(),
            force: Vector3::zeros(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Dynamics {
    Kinematic,
    FirstOrder {
        tau: f64,
        max_accel: f64,
        mass: f64,
        drag: f64,
    },
    Quadrotor(Box<Quadrotor>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    pub id: u32,
    pub pos: [f64; 3],
    pub vel: [f64; 3],
    /// Body-to-world attitude. Level (a pure yaw) for the kinematic and first-order models.
    pub att: UnitQuaternion<f64>,
    pub max_speed: f64,
    /// Ground contacts while flying (each touch-down counts once).
    pub ground_contacts: u64,
    on_ground: bool,
    dynamics: Dynamics,
}

impl Vehicle {
    pub fn new(id: u32, cfg: &VehicleCfg, pos: [f64; 3], yaw: f64) -> Vehicle {
        let dynamics = match cfg.model {
            VehicleModel::Kinematic => Dynamics::Kinematic,
            VehicleModel::FirstOrder => Dynamics::FirstOrder {
                tau: cfg.time_constant_s,
                max_accel: cfg.max_accel,
                mass: cfg.quadrotor.mass,
                drag: cfg.quadrotor.drag,
            },
            VehicleModel::Quadrotor => {
                let mut q = Quadrotor::new(&cfg.quadrotor, yaw);
                if pos[2] <= 0.0 {
                    q.stop();
                }
                Dynamics::Quadrotor(Box::new(q))
            }
        };
        Vehicle {
            id,
            pos,
            vel: [0.0; 3],
            att: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            max_speed: cfg.max_speed,
            ground_contacts: 0,
            on_ground: pos[2] <= 0.0,
            dynamics,
        }
    }

    pub fn model(&self) -> VehicleModel {
        match self.dynamics {
            Dynamics::Kinematic => VehicleModel::Kinematic,
            Dynamics::FirstOrder { .. } => VehicleModel::FirstOrder,
            Dynamics::Quadrotor(_) => VehicleModel::Quadrotor,
        }
    }

    pub fn on_ground(&self) -> bool {
        self.on_ground
    }

    /// Mass used to turn forces into accelerations (kg).
    pub fn mass(&self) -> f64 {
        match &self.dynamics {
            Dynamics::Kinematic => 0.0,
            Dynamics::FirstOrder { mass, .. } => *mass,
            Dynamics::Quadrotor(q) => q.mass(),
        }
    }

    /// Heading of the body x axis, radians.
    pub fn heading(&self) -> f64 {
        crate::frames::heading(&self.att)
    }

    /// Angle between body z and true vertical, radians.
    pub fn tilt(&self) -> f64 {
        crate::frames::tilt(&self.att)
    }

    /// Motors off on the ground: level, still, controller reset.
    pub fn shut_down(&mut self) {
        self.vel = [0.0; 3];
        self.att = UnitQuaternion::from_euler_angles(0.0, 0.0, self.heading());
        if let Dynamics::Quadrotor(q) = &mut self.dynamics {
            q.stop();
        }
    }

    /// Advance by `h` tracking the world-frame velocity setpoint `v`. With `flying`, a
    /// touch of the ground counts as a contact (a crash on real hardware).
    pub fn step(&mut self, v: [f64; 3], h: f64, env: &Env, flying: bool) {
        self.step_limited(self.limit(v), h, env, flying);
    }

    /// The setpoint `v` limited to this vehicle's speed, as [`Vehicle::step`] flies it.
    pub fn limit(&self, v: [f64; 3]) -> [f64; 3] {
        clamp_speed(v, self.max_speed)
    }

    /// [`Vehicle::step`] with a setpoint already [`Vehicle::limit`]ed (so the world limits
    /// it once per step, not once per substep: the same numbers).
    pub fn step_limited(&mut self, v: [f64; 3], h: f64, env: &Env, flying: bool) {
        match &mut self.dynamics {
            Dynamics::Kinematic => {
                self.vel = v;
                for k in 0..3 {
                    self.pos[k] += self.vel[k] * h;
                }
            }
            Dynamics::FirstOrder {
                tau,
                max_accel,
                mass,
                drag,
            } => {
                // dv/dt = (v_sp - v) / tau, limited, plus what the air does. The velocity
                // loop is closed already (still-air drag is part of it), so only the
                // wind's push and external forces disturb it.
                let mut a = [0.0; 3];
                for k in 0..3 {
                    a[k] = (v[k] - self.vel[k]) / *tau;
                }
                let a = clamp_speed(a, *max_accel);
                for (k, a) in a.iter().enumerate() {
                    let ext = (*drag * env.air_vel[k] + env.force[k]) / *mass;
                    self.vel[k] += (a + ext) * h;
                }
                for k in 0..3 {
                    self.pos[k] += self.vel[k] * h;
                }
            }
            Dynamics::Quadrotor(q) => {
                let mut p = Vector3::from(self.pos);
                let mut vel = Vector3::from(self.vel);
                q.step(&mut p, &mut vel, &mut self.att, Vector3::from(v), env, h);
                self.pos = p.into();
                self.vel = vel.into();
            }
        }
        if self.pos[2] <= 0.0 {
            self.pos[2] = 0.0;
            if self.vel[2] < 0.0 {
                self.vel[2] = 0.0;
            }
            if self.model() != VehicleModel::Kinematic {
                // Feet on the floor: friction stops it sliding, and it sits level.
                self.vel[0] = 0.0;
                self.vel[1] = 0.0;
                self.att = UnitQuaternion::from_euler_angles(0.0, 0.0, self.heading());
            }
            if flying && !self.on_ground {
                self.ground_contacts += 1;
            }
            self.on_ground = true;
        } else {
            self.on_ground = false;
        }
    }
}

/// Weight of a vehicle of `mass` (N).
pub fn weight(mass: f64) -> f64 {
    mass * GRAVITY
}

pub fn clamp_speed(v: [f64; 3], max: f64) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if !n.is_finite() {
        return [0.0; 3];
    }
    if n > max {
        let s = max / n;
        [v[0] * s, v[1] * s, v[2] * s]
    } else {
        v
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use skein_config::scenario::Quadrotor as QuadCfg;

    pub(crate) fn cfg(model: VehicleModel, max_speed: f64) -> VehicleCfg {
        VehicleCfg {
            model,
            max_speed,
            radius: 0.1,
            time_constant_s: 0.25,
            max_accel: 2.0,
            substep_hz: 1000.0,
            hover_after_s: 0.5,
            land_after_s: 2.0,
            firmware: Default::default(),
            quadrotor: QuadCfg::default(),
        }
    }

    #[test]
    fn kinematic_speed_limit_and_ground() {
        let env = Env::default();
        let mut v = Vehicle::new(0, &cfg(VehicleModel::Kinematic, 0.5), [0.0, 0.0, 0.1], 0.0);
        v.step([10.0, 0.0, 0.0], 1.0, &env, true);
        assert!((v.pos[0] - 0.5).abs() < 1e-12);
        v.step([0.0, 0.0, -0.5], 1.0, &env, true);
        assert_eq!(v.pos[2], 0.0);
        assert_eq!(v.ground_contacts, 1);
        v.step([0.0, 0.0, -0.5], 1.0, &env, true);
        assert_eq!(v.ground_contacts, 1, "staying down is one contact");
        v.step([f64::NAN, 0.0, 0.0], 1.0, &env, true);
        assert!(v.pos.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn first_order_lags_with_limited_acceleration() {
        let env = Env::default();
        let mut v = Vehicle::new(0, &cfg(VehicleModel::FirstOrder, 1.0), [0.0, 0.0, 1.0], 0.0);
        let h = 1e-3;
        // A 1 m/s step: the acceleration limit (2 m/s^2) binds at first.
        for _ in 0..100 {
            v.step([1.0, 0.0, 0.0], h, &env, true);
        }
        assert!((v.vel[0] - 0.2).abs() < 1e-9, "{}", v.vel[0]);
        // Later it is a plain exponential with tau = 0.25 s: after 2 s it is there.
        for _ in 0..1900 {
            v.step([1.0, 0.0, 0.0], h, &env, true);
        }
        assert!((v.vel[0] - 1.0).abs() < 1e-3, "{}", v.vel[0]);
        assert!(v.vel[0] <= 1.0, "no overshoot");
        assert_eq!(v.tilt(), 0.0);
    }
}
