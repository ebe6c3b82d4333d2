//! The deterministic world: vehicles, the mission sequence and the metrics, stepped at a
//! fixed `dt`. Given the same scenario (seed included) and the same commands, it produces
//! the same trajectory bit for bit; lock-step mode relies on that.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skein_config::scenario::{Start, Yaw};
use skein_config::Scenario;
use skein_protocol::{
    cmd_flags, vehicle_flags, CmdVel, OperatorAction, Phase, Sensing, Summary, VehicleState, WorldState,
};

use crate::gridlock::GridlockWatch;
use crate::metrics::{formation_error, Separation};
use crate::nearby::{add_nearby, NearbyRange};
use crate::sensing::SensingModel;
use crate::vehicle::{Vehicle, COMMAND_TIMEOUT_S};

/// The latest command a vehicle received, with the mission time it arrived.
#[derive(Debug, Clone, Copy)]
struct Held {
    vel_local: [f64; 3],
    flags: u8,
    t_s: f64,
}

pub struct World {
    scenario: Scenario,
    pub dt: f64,
    pub step: u64,
    phase: Phase,
    vehicles: Vec<Vehicle>,
    held: Vec<Option<Held>>,
    sensing: SensingModel,
    rng: ChaCha8Rng,
    separation: Separation,
    formation_start_s: f64,
    below_since_s: Option<f64>,
    last_error: f64,
    final_positions: Option<Vec<[f64; 3]>>,
    end_reason: Option<String>,
    estop: bool,
    late_steps: u64,
    /// Other vehicles reported to each agent for its collision avoidance.
    nearby: Option<NearbyRange>,
    gridlock: GridlockWatch,
}

/// Why start positions could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct StartError(String);

impl World {
    pub fn new(scenario: Scenario) -> Result<World, StartError> {
        let n = scenario.formation.n();
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        let starts = start_positions(&scenario.start, n, &mut rng)?;
        let yaws: Vec<f64> = (0..n)
            .map(|_| match scenario.sensing.yaw {
                Yaw::Random => rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                Yaw::Fixed(deg) => deg.to_radians(),
            })
            .collect();
        let vehicles: Vec<Vehicle> = (0..n)
            .map(|i| {
                Vehicle::new(
                    i as u32,
                    scenario.vehicle.model,
                    starts[i],
                    yaws[i],
                    scenario.vehicle.max_speed,
                )
            })
            .collect();
        let neighbors = (0..n)
            .map(|i| {
                scenario
                    .formation
                    .neighbors(i)
                    .into_iter()
                    .map(|j| j as u32)
                    .collect()
            })
            .collect();
        let sensing = SensingModel::new(neighbors, scenario.sensing.noise_std);
        let mut separation = Separation::new(n, scenario.vehicle.radius);
        let pos: Vec<[f64; 3]> = vehicles.iter().map(|v| v.pos).collect();
        separation.update(&pos);
        let last_error = formation_error(&pos, &scenario.formation.points);
        let nearby = NearbyRange::for_avoidance(&scenario.avoidance);
        let gridlock = GridlockWatch::new(scenario.avoidance.gridlock_after_s);
        Ok(World {
            nearby,
            gridlock,
            dt: 1.0 / scenario.clock.rate_hz,
            scenario,
            step: 0,
            phase: Phase::TakeOff,
            vehicles,
            held: vec![None; n],
            sensing,
            rng,
            separation,
            formation_start_s: 0.0,
            below_since_s: None,
            last_error,
            final_positions: None,
            end_reason: None,
            estop: false,
            late_steps: 0,
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    pub fn n(&self) -> usize {
        self.vehicles.len()
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn t_s(&self) -> f64 {
        self.step as f64 * self.dt
    }
    pub fn t_ns(&self) -> u64 {
        (self.t_s() * 1e9).round() as u64
    }
    pub fn done(&self) -> bool {
        self.phase == Phase::Done
    }
    pub fn formation_error(&self) -> f64 {
        self.last_error
    }
    pub fn positions(&self) -> Vec<[f64; 3]> {
        self.vehicles.iter().map(|v| v.pos).collect()
    }
    pub fn note_late_step(&mut self) {
        self.late_steps += 1;
    }

    /// Every agent's measurement for the current step (seq = step).
    pub fn sense_all(&mut self) -> Vec<Sensing> {
        let (step, t) = (self.step, self.t_ns());
        let mut out: Vec<Sensing> = (0..self.n())
            .map(|i| self.sensing.measure(i, &self.vehicles, step, t, &mut self.rng))
            .collect();
        if let Some(range) = self.nearby {
            for (i, s) in out.iter_mut().enumerate() {
                add_nearby(
                    s,
                    i,
                    &self.vehicles,
                    range,
                    self.scenario.sensing.noise_std,
                    &mut self.rng,
                );
            }
        }
        out
    }

    /// Hand a command to its vehicle. Returns false if it was not for a known vehicle.
    pub fn command(&mut self, cmd: &CmdVel) -> bool {
        let Some(slot) = self.held.get_mut(cmd.agent as usize) else {
            return false;
        };
        *slot = Some(Held {
            vel_local: cmd.vel,
            flags: cmd.flags,
            t_s: self.step as f64 * self.dt,
        });
        true
    }

    pub fn operator(&mut self, action: OperatorAction) {
        if self.phase == Phase::Done {
            return;
        }
        match action {
            OperatorAction::Land => self.begin_landing("operator-land"),
            OperatorAction::EmergencyStop => {
                self.estop = true;
                self.begin_landing("emergency-stop");
            }
        }
    }

    fn begin_landing(&mut self, reason: &str) {
        if matches!(self.phase, Phase::Landing | Phase::Done) {
            return;
        }
        if self.final_positions.is_none() {
            self.final_positions = Some(self.positions());
        }
        self.end_reason.get_or_insert_with(|| reason.to_owned());
        self.phase = if self.scenario.mission.land || self.estop {
            Phase::Landing
        } else {
            Phase::Done
        };
    }

    /// Advance the world by one step.
    pub fn advance(&mut self) {
        let t = self.t_s();
        let mission = self.scenario.mission.clone();
        match self.phase {
            Phase::Waiting | Phase::Done => {}
            Phase::TakeOff => {
                let mut all_up = true;
                for v in &mut self.vehicles {
                    let climb =
                        (mission.takeoff_height - v.pos[2]).clamp(0.0, mission.takeoff_speed * self.dt);
                    v.step([0.0, 0.0, climb / self.dt], self.dt, false);
                    all_up &= v.pos[2] >= mission.takeoff_height - 1e-9;
                }
                if all_up {
                    self.phase = Phase::Formation;
                    self.formation_start_s = t + self.dt;
                }
            }
            Phase::Formation => {
                for (v, held) in self.vehicles.iter_mut().zip(&self.held) {
                    // Watchdog: without a recent command the vehicle hovers.
                    let cmd = match held {
                        Some(h)
                            if t - h.t_s <= COMMAND_TIMEOUT_S + 1e-9 && h.flags & cmd_flags::STALE == 0 =>
                        {
                            v.local_to_world(h.vel_local)
                        }
                        _ => [0.0; 3],
                    };
                    v.step(cmd, self.dt, true);
                }
                let elapsed = t + self.dt - self.formation_start_s;
                if elapsed >= self.scenario.duration_s - 1e-9 {
                    self.begin_landing("duration");
                } else if let (Some(hold), Some(since)) = (mission.hold_converged_s, self.below_since_s) {
                    if t + self.dt - since >= hold {
                        self.begin_landing("converged");
                    }
                }
            }
            Phase::Landing => {
                let mut all_down = true;
                for v in &mut self.vehicles {
                    let drop = v.pos[2].min(mission.land_speed * self.dt);
                    v.step([0.0, 0.0, -drop / self.dt], self.dt, false);
                    all_down &= v.pos[2] <= 0.0;
                }
                if all_down {
                    self.phase = Phase::Done;
                }
            }
        }
        self.step += 1;
        let pos = self.positions();
        self.separation.update(&pos);
        if self.final_positions.is_none() {
            self.last_error = formation_error(&pos, &self.scenario.formation.points);
            if self.phase == Phase::Formation {
                let converged = self.last_error < self.scenario.converged_threshold;
                let vehicles = self.state().vehicles;
                self.gridlock
                    .update(self.t_s(), self.last_error, converged, &vehicles);
            }
            if self.phase == Phase::Formation {
                if self.last_error < self.scenario.converged_threshold {
                    self.below_since_s.get_or_insert(self.t_s());
                } else {
                    self.below_since_s = None;
                }
            }
        }
    }

    pub fn state(&self) -> WorldState {
        let t = self.t_s();
        WorldState {
            step: self.step,
            t_ns: self.t_ns(),
            phase: self.phase,
            formation_error: self.last_error,
            vehicles: self
                .vehicles
                .iter()
                .zip(&self.held)
                .map(|(v, h)| {
                    let mut flags = 0;
                    if h.is_none_or(|h| t - h.t_s > COMMAND_TIMEOUT_S) {
                        flags |= vehicle_flags::NO_COMMAND;
                    }
                    if v.pos[2] <= 0.0 {
                        flags |= vehicle_flags::LANDED;
                    }
                    if self.estop {
                        flags |= vehicle_flags::ESTOP;
                    }
                    VehicleState {
                        id: v.id,
                        pos: v.pos,
                        vel: v.vel,
                        yaw: v.yaw,
                        flags,
                        cmd_flags: h.map_or(0, |h| h.flags),
                    }
                })
                .collect(),
        }
    }

    pub fn summary(&self, wall_time_s: f64) -> Summary {
        let final_positions = self.final_positions.clone().unwrap_or_else(|| self.positions());
        let err = formation_error(&final_positions, &self.scenario.formation.points);
        Summary {
            scenario: self.scenario.path.display().to_string(),
            formation: self.scenario.formation.name.clone(),
            clock: format!("{:?}", self.scenario.clock.mode).to_lowercase(),
            converged: err < self.scenario.converged_threshold,
            formation_error: err,
            converged_threshold: self.scenario.converged_threshold,
            time_to_converge_s: self.below_since_s.map(|s| s - self.formation_start_s),
            min_separation_m: self.separation.min_separation,
            collisions: self.separation.collisions,
            ground_contacts: self.vehicles.iter().map(|v| v.ground_contacts).sum(),
            agents: self.n(),
            steps: self.step,
            sim_time_s: self.t_s(),
            wall_time_s,
            late_steps: self.late_steps,
            final_positions,
            landed_positions: self.positions(),
            end_reason: self.end_reason.clone().unwrap_or_else(|| "unfinished".into()),
            gridlock: self.gridlock.active,
            gridlock_events: self.gridlock.events,
            faults: Vec::new(),
            dropped_commands: Default::default(),
        }
    }
}

fn start_positions(start: &Start, n: usize, rng: &mut ChaCha8Rng) -> Result<Vec<[f64; 3]>, StartError> {
    match start {
        Start::Positions(p) => Ok(p.clone()),
        Start::Random {
            min,
            max,
            min_separation,
        } => {
            let mut out: Vec<[f64; 3]> = Vec::with_capacity(n);
            let mut tries = 0;
            while out.len() < n {
                tries += 1;
                if tries > 100_000 {
                    return Err(StartError(format!(
                        "cannot place {n} vehicles {min_separation} m apart inside the start box; enlarge it or lower min_separation"
                    )));
                }
                let mut p = [0.0; 3];
                for k in 0..3 {
                    p[k] = if max[k] > min[k] {
                        rng.gen_range(min[k]..max[k])
                    } else {
                        min[k]
                    };
                }
                if out.iter().all(|q| crate::metrics::dist(&p, q) >= *min_separation) {
                    out.push(p);
                }
            }
            Ok(out)
        }
    }
}
