//! Swarm gridlock, from ground truth. Judged over consecutive windows of
//! `[avoidance] gridlock_after_s` of formation flight: the swarm is in gridlock when, over
//! a whole window, the formation has not converged, its error fell by less than 2%, and
//! collision avoidance changed some vehicle's command (turned or stopped it) in at least
//! half of the steps. So a stop at a wrong equilibrium of the law itself (no avoidance
//! involved) is not gridlock, and neither is slow progress around an obstacle; vehicles
//! held in place, or chattering between turning and stopping without getting anywhere, are.

use skein_protocol::{cmd_flags, VehicleState};

/// Relative error decrease over a window below which the swarm makes "no progress".
const PROGRESS: f64 = 0.02;
/// Fraction of a window's steps in which avoidance must be acting.
const HELD_FRACTION: f64 = 0.5;

/// Whether a vehicle's last command flags say avoidance turned or stopped it.
pub fn avoidance_acted(cmd_flags: u8) -> bool {
    cmd_flags & (cmd_flags::AVOIDING | cmd_flags::BLOCKED) != 0
}

#[derive(Debug, Clone)]
pub struct GridlockWatch {
    after_s: f64,
    window: Option<(f64, f64)>, // (start time, error at start)
    steps: u64,
    held_steps: u64,
    /// In gridlock over the last full window.
    pub active: bool,
    /// Times gridlock was entered.
    pub events: u64,
}

impl GridlockWatch {
    pub fn new(after_s: f64) -> GridlockWatch {
        GridlockWatch {
            after_s: after_s.max(1e-3),
            window: None,
            steps: 0,
            held_steps: 0,
            active: false,
            events: 0,
        }
    }

    /// One formation-phase step at mission time `t_s`.
    pub fn update(&mut self, t_s: f64, error: f64, converged: bool, vehicles: &[VehicleState]) {
        let held = vehicles.iter().any(|v| avoidance_acted(v.cmd_flags));
        self.update_held(t_s, error, converged, held);
    }

    /// [`GridlockWatch::update`] told only whether avoidance changed some vehicle's
    /// command this step (`held`, see [`avoidance_acted`]).
    pub fn update_held(&mut self, t_s: f64, error: f64, converged: bool, held: bool) {
        let (start, e0) = *self.window.get_or_insert((t_s, error));
        self.steps += 1;
        if held {
            self.held_steps += 1;
        }
        if t_s - start < self.after_s - 1e-9 {
            return;
        }
        let stuck = !converged
            && error > (1.0 - PROGRESS) * e0
            && self.held_steps as f64 >= HELD_FRACTION * self.steps as f64;
        if stuck && !self.active {
            self.events += 1;
        }
        self.active = stuck;
        self.window = Some((t_s, error));
        self.steps = 0;
        self.held_steps = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn veh(flags: u8) -> VehicleState {
        VehicleState {
            id: 0,
            pos: [0.0; 3],
            vel: [0.0; 3],
            yaw: 0.0,
            flags: 0,
            cmd_flags: flags,
        }
    }

    #[test]
    fn needs_no_progress_and_avoidance_over_a_window() {
        let dt = 0.1;
        // Error stuck at 0.3, avoidance acting every other step: gridlock after one window.
        let mut w = GridlockWatch::new(2.0);
        for k in 0..=20 {
            let f = if k % 2 == 0 {
                cmd_flags::BLOCKED
            } else {
                cmd_flags::AVOIDING
            };
            w.update(k as f64 * dt, 0.3, false, &[veh(f), veh(0)]);
        }
        assert!(w.active && w.events == 1);
        // Then progress resumes: over.
        for k in 21..=40 {
            w.update(
                k as f64 * dt,
                0.3 - 0.01 * (k - 20) as f64,
                false,
                &[veh(cmd_flags::AVOIDING)],
            );
        }
        assert!(!w.active);
        assert_eq!(w.events, 1);
        // Stuck but avoidance not involved: a wrong equilibrium, not gridlock.
        let mut w = GridlockWatch::new(1.0);
        for k in 0..50 {
            w.update(k as f64 * dt, 0.3, false, &[veh(0)]);
        }
        assert!(!w.active);
        // Converged: never gridlock.
        for k in 50..100 {
            w.update(k as f64 * dt, 0.001, true, &[veh(cmd_flags::BLOCKED)]);
        }
        assert_eq!(w.events, 0);
    }
}
