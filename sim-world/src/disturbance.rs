//! What the world does to vehicles besides their own dynamics: wind, downwash, and the
//! test instruments that perturb an agent's command u on the vehicle side (rotation about
//! z, a positive time-varying scale, per-axis saturation). The instruments exist to check
//! the paper's robustness claims; the agent never knows they are there.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use skein_config::scenario::{Disturbance, Downwash, Wind};

use crate::quadrotor::GRAVITY;
use crate::vehicle::Env;

/// A uniform wind field: constant mean plus gusts, each axis an Ornstein-Uhlenbeck process
/// with standard deviation `gust_std` and correlation time `gust_tau_s` (exact
/// discretisation, so the statistics do not depend on the substep).
#[derive(Debug, Clone)]
pub struct WindField {
    cfg: Wind,
    gust: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl WindField {
    pub fn new(cfg: &Wind, seed: u64) -> WindField {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        WindField {
            cfg: cfg.clone(),
            gust: Vector3::zeros(),
            rng,
        }
    }

    pub fn advance(&mut self, h: f64) {
        if self.cfg.gust_std <= 0.0 {
            return;
        }
        let a = (-h / self.cfg.gust_tau_s).exp();
        let s = self.cfg.gust_std * (1.0 - a * a).sqrt();
        for k in 0..3 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            self.gust[k] = a * self.gust[k] + s * z;
        }
    }

    pub fn air_velocity(&self) -> Vector3<f64> {
        Vector3::from(self.cfg.mean) + self.gust
    }
}

/// The downward force on each vehicle from the rotors of those above it: a Gaussian jet of
/// radius `radius_m` whose strength fades linearly to zero `depth_m` below the upper
/// vehicle. `active[j]` says whether vehicle j's motors are on.
pub fn downwash(cfg: &Downwash, pos: &[[f64; 3]], mass: &[f64], active: &[bool], out: &mut [Env]) {
    for i in 0..pos.len() {
        let mut f = 0.0;
        for j in 0..pos.len() {
            if i == j || !active[j] {
                continue;
            }
            let dz = pos[j][2] - pos[i][2];
            if dz <= 0.0 || dz >= cfg.depth_m {
                continue;
            }
            let r2 = (pos[j][0] - pos[i][0]).powi(2) + (pos[j][1] - pos[i][1]).powi(2);
            f += cfg.force_frac
                * mass[i]
                * GRAVITY
                * (-r2 / (cfg.radius_m * cfg.radius_m)).exp()
                * (1.0 - dz / cfg.depth_m);
        }
        out[i].force.z -= f;
    }
}

/// The vehicle-side perturbation of a command u (agent frame) at mission time `t_s`.
pub fn perturb_command(d: &Disturbance, u: [f64; 3], t_s: f64) -> [f64; 3] {
    let mut u = u;
    if d.command_rotation_deg != 0.0 {
        let (s, c) = d.command_rotation_deg.to_radians().sin_cos();
        u = [c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]];
    }
    if let Some(sc) = &d.command_scale {
        let phase = (2.0 * std::f64::consts::PI * t_s / sc.period_s).sin();
        let g = sc.min + (sc.max - sc.min) * 0.5 * (1.0 + phase);
        u = [u[0] * g, u[1] * g, u[2] * g];
    }
    if let Some(lim) = d.command_axis_limit {
        u = u.map(|x| x.clamp(-lim, lim));
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_config::scenario::CommandScale;

    #[test]
    fn gusts_have_the_configured_spread() {
        let mut w = WindField::new(
            &Wind {
                mean: [1.0, 0.0, 0.0],
                gust_std: 0.5,
                gust_tau_s: 0.5,
            },
            3,
        );
        let (mut sum, mut sq, n) = (0.0, 0.0, 200_000);
        for _ in 0..n {
            w.advance(0.01);
            let a = w.air_velocity().x;
            sum += a;
            sq += a * a;
        }
        let mean = sum / n as f64;
        let std = (sq / n as f64 - mean * mean).sqrt();
        assert!((mean - 1.0).abs() < 0.05, "{mean}");
        assert!((std - 0.5).abs() < 0.05, "{std}");
    }

    #[test]
    fn downwash_pushes_only_the_vehicle_below() {
        let cfg = Downwash {
            force_frac: 0.3,
            radius_m: 0.15,
            depth_m: 1.0,
        };
        let pos = [[0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [2.0, 0.0, 0.5]];
        let mut env = [Env::default(); 3];
        downwash(&cfg, &pos, &[0.033; 3], &[true; 3], &mut env);
        assert!((env[0].force.z + 0.3 * 0.033 * GRAVITY * 0.5).abs() < 1e-12);
        assert_eq!(env[1].force.z, 0.0);
        assert!(env[2].force.z.abs() < 1e-12);
    }

    #[test]
    fn command_instruments() {
        let mut d = Disturbance {
            command_rotation_deg: 90.0,
            ..Default::default()
        };
        let u = perturb_command(&d, [1.0, 0.0, 0.5], 0.0);
        assert!(u[0].abs() < 1e-12 && (u[1] - 1.0).abs() < 1e-12 && u[2] == 0.5);
        d.command_rotation_deg = 0.0;
        d.command_scale = Some(CommandScale {
            min: 0.2,
            max: 1.0,
            period_s: 4.0,
        });
        assert!((perturb_command(&d, [1.0, 0.0, 0.0], 1.0)[0] - 1.0).abs() < 1e-12);
        assert!((perturb_command(&d, [1.0, 0.0, 0.0], 3.0)[0] - 0.2).abs() < 1e-12);
        d.command_scale = None;
        d.command_axis_limit = Some(0.1);
        assert_eq!(perturb_command(&d, [0.3, -0.05, -0.2], 0.0), [0.1, -0.05, -0.1]);
    }
}
