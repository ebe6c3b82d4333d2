//! What the world does to vehicles besides their own dynamics: wind, downwash, and the
//! test instruments that perturb an agent's command u on the vehicle side (rotation about
//! z, a positive time-varying scale, per-axis saturation). The instruments exist to check
//! the paper's robustness claims; the agent never knows they are there.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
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

/// One agent's own instruments (`disturbance.per_agent`): the period and phase of its
/// gain on u, and the sign, period and phase of its rotation about z.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Own {
    scale_period_s: f64,
    scale_phase: f64,
    rotation_sign: f64,
    rotation_period_s: f64,
    rotation_phase: f64,
}

/// The vehicle-side perturbation of each agent's command u: rotation about z, a positive
/// time-varying gain, per-axis saturation. With `per_agent` (the default) each agent has
/// its own: the paper's "any positive scaling" and "any rotation below 90 degrees" are
/// claims about each agent's own, time-varying factor and angle.
#[derive(Debug, Clone)]
pub struct CommandInstruments {
    d: Disturbance,
    own: Vec<Own>,
}

impl CommandInstruments {
    /// Seeded per agent on a stream of their own, so other draws do not move.
    pub fn new(d: &Disturbance, n: usize, seed: u64) -> CommandInstruments {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(6);
        let tau = 2.0 * std::f64::consts::PI;
        let period = d.command_scale.as_ref().map_or(1.0, |c| c.period_s);
        let own = if d.per_agent {
            (0..n)
                .map(|_| Own {
                    // Between half and twice the configured period.
                    scale_period_s: period * 2f64.powf(rng.gen_range(-1.0..1.0)),
                    scale_phase: rng.gen_range(0.0..tau),
                    rotation_sign: if rng.gen_bool(0.5) { 1.0 } else { -1.0 },
                    rotation_period_s: rng.gen_range(2.0..10.0),
                    rotation_phase: rng.gen_range(0.0..tau),
                })
                .collect()
        } else {
            Vec::new()
        };
        CommandInstruments { d: d.clone(), own }
    }

    /// Agent `i`'s rotation about z at time `t_s` (degrees): with `per_agent`, between
    /// half and all of `command_rotation_deg`, in the agent's own direction.
    pub fn rotation_deg(&self, i: usize, t_s: f64) -> f64 {
        let deg = self.d.command_rotation_deg;
        match self.own.get(i) {
            Some(o) if deg != 0.0 => {
                let w = (std::f64::consts::TAU * t_s / o.rotation_period_s + o.rotation_phase).sin();
                o.rotation_sign * deg * (0.75 + 0.25 * w)
            }
            _ => deg,
        }
    }

    /// Agent `i`'s gain on u at time `t_s`, in [min, max] of `command_scale`.
    pub fn scale(&self, i: usize, t_s: f64) -> Option<f64> {
        let sc = self.d.command_scale.as_ref()?;
        let (period, phase) = match self.own.get(i) {
            Some(o) => (o.scale_period_s, o.scale_phase),
            None => (sc.period_s, 0.0),
        };
        let w = (std::f64::consts::TAU * t_s / period + phase).sin();
        Some(sc.min + (sc.max - sc.min) * 0.5 * (1.0 + w))
    }

    /// Agent `i`'s command u (its own frame) at mission time `t_s`, perturbed.
    pub fn apply(&self, i: usize, u: [f64; 3], t_s: f64) -> [f64; 3] {
        let mut u = u;
        let deg = self.rotation_deg(i, t_s);
        if deg != 0.0 {
            let (s, c) = deg.to_radians().sin_cos();
            u = [c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]];
        }
        if let Some(g) = self.scale(i, t_s) {
            u = [u[0] * g, u[1] * g, u[2] * g];
        }
        if let Some(lim) = self.d.command_axis_limit {
            u = u.map(|x| x.clamp(-lim, lim));
        }
        u
    }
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
    fn command_instruments_alike() {
        let mut d = Disturbance {
            command_rotation_deg: 90.0,
            per_agent: false,
            ..Default::default()
        };
        let at = |d: &Disturbance, u: [f64; 3], t: f64| CommandInstruments::new(d, 3, 1).apply(2, u, t);
        let u = at(&d, [1.0, 0.0, 0.5], 0.0);
        assert!(u[0].abs() < 1e-12 && (u[1] - 1.0).abs() < 1e-12 && u[2] == 0.5);
        d.command_rotation_deg = 0.0;
        d.command_scale = Some(CommandScale {
            min: 0.2,
            max: 1.0,
            period_s: 4.0,
        });
        assert!((at(&d, [1.0, 0.0, 0.0], 1.0)[0] - 1.0).abs() < 1e-12);
        assert!((at(&d, [1.0, 0.0, 0.0], 3.0)[0] - 0.2).abs() < 1e-12);
        d.command_scale = None;
        d.command_axis_limit = Some(0.1);
        assert_eq!(at(&d, [0.3, -0.05, -0.2], 0.0), [0.1, -0.05, -0.1]);
    }

    #[test]
    fn command_instruments_per_agent_differ_and_stay_in_their_bounds() {
        let d = Disturbance {
            command_rotation_deg: 80.0,
            command_scale: Some(CommandScale {
                min: 0.2,
                max: 1.5,
                period_s: 5.0,
            }),
            ..Default::default()
        };
        assert!(d.per_agent, "per agent is the default");
        let c = CommandInstruments::new(&d, 8, 3);
        let mut signs = std::collections::BTreeSet::new();
        for i in 0..8 {
            let mut seen = (f64::MAX, f64::MIN);
            for k in 0..2_000 {
                let t = k as f64 * 0.01;
                let deg = c.rotation_deg(i, t);
                assert!((40.0 - 1e-9..=80.0 + 1e-9).contains(&deg.abs()), "{deg}");
                let g = c.scale(i, t).unwrap();
                assert!((0.2 - 1e-12..=1.5 + 1e-12).contains(&g), "{g}");
                seen = (seen.0.min(deg.abs()), seen.1.max(deg.abs()));
                // The rotation keeps u's length; the gain scales it.
                let u = c.apply(i, [0.3, 0.4, 0.0], t);
                assert!(((u[0] * u[0] + u[1] * u[1]).sqrt() - 0.5 * g).abs() < 1e-12);
            }
            assert!(seen.1 - seen.0 > 20.0, "time-varying: {seen:?}");
            signs.insert(c.rotation_deg(i, 0.0) > 0.0);
        }
        assert_eq!(signs.len(), 2, "both directions among 8 agents");
        assert_ne!(c.scale(0, 1.0), c.scale(1, 1.0), "agents differ");
        // Seeded: the same draw again.
        assert_eq!(
            CommandInstruments::new(&d, 8, 3).apply(5, [1.0, 0.0, 0.0], 2.5),
            c.apply(5, [1.0, 0.0, 0.0], 2.5)
        );
    }
}
