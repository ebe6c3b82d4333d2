//! The deterministic world: vehicles with their firmware, sensing (direct, or the fake
//! Vicon), disturbances, the mission sequence and the metrics, stepped at a fixed `dt`
//! with a fixed number of integration substeps per step. Given the same scenario (seed
//! included) and the same commands, it produces the same trajectory bit for bit;
//! lock-step mode relies on that.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skein_config::scenario::{Landing, SensingSource, Start, VehicleModel, Yaw};
use skein_config::Scenario;
use skein_protocol::{
    cmd_flags, vehicle_flags, CmdVel, ManeuverReport, MocapFrame, OperatorAction, OperatorCmd, Phase,
    Sensing, SensingStatus, Summary, VehicleState, WorldState,
};

use crate::disturbance::{downwash, CommandInstruments, WindField};
use crate::firmware::{Firmware, FlightMode};
use crate::frames::{frame_rotation, to_world};
use crate::gridlock::GridlockWatch;
use crate::imu::GravityEstimator;
use crate::landing::LandingPlan;
use crate::metrics::{formation_error, Separation};
use crate::mocap::FakeVicon;
use crate::nearby::NearbyRange;
use crate::sensing::DirectSensing;
use crate::vehicle::{Env, Vehicle};
use skein_sensing::steering::{Sample as SteeringSample, Steering};

/// The latest command a vehicle received, with the mission time it arrived.
#[derive(Debug, Clone, Copy)]
struct Held {
    flags: u8,
    t_s: f64,
}

pub struct World {
    scenario: Scenario,
    pub dt: f64,
    pub step: u64,
    substeps: usize,
    phase: Phase,
    vehicles: Vec<Vehicle>,
    firmware: Vec<Firmware>,
    held: Vec<Option<Held>>,
    direct: Option<DirectSensing>,
    vicon: Option<FakeVicon>,
    wind: Option<WindField>,
    rng: ChaCha8Rng,
    separation: Separation,
    formation_start_s: f64,
    below_since_s: Option<f64>,
    last_error: f64,
    final_positions: Option<Vec<[f64; 3]>>,
    end_reason: Option<String>,
    estop: bool,
    /// `seq` of the last operator command taken in, and of the last one refused.
    operator_seq: u64,
    operator_refused: u64,
    late_steps: u64,
    gridlock: GridlockWatch,
    max_tilt: f64,
    sensing_status: Option<SensingStatus>,
    /// `disturbance.command_tilt_deg`: each agent's fixed rotation of its command.
    command_tilts: Vec<nalgebra::Rotation3<f64>>,
    /// `[disturbance]`'s rotation, gain and saturation of each agent's command.
    instruments: CommandInstruments,
    /// `[sensing.imu]`: each vehicle's gravity estimate, which its agent's frame is built on.
    imus: Vec<GravityEstimator>,
    /// The largest gravity-estimate error in formation flight (rad).
    max_gravity_error: f64,
    /// `mission.landing = "ordered"`: the landing order, once landing began.
    landing: Option<LandingPlan>,
    /// The operator's maneuvers, judged from ground truth: the commanded formation the
    /// error is measured against (and, with direct sensing, what the agents are told).
    steering: Steering,
    /// One sample per step while a maneuver plan runs (`maneuvers.csv`).
    steering_trace: Vec<SteeringSample>,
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
            .map(|i| Vehicle::new(i as u32, &scenario.vehicle, starts[i], yaws[i]))
            .collect();
        let deadbeat = scenario.vehicle.model == VehicleModel::Kinematic;
        let mut firmware: Vec<Firmware> = vehicles
            .iter()
            .map(|v| {
                Firmware::new(
                    scenario.vehicle.hover_after_s,
                    scenario.vehicle.land_after_s,
                    deadbeat,
                    v.pos,
                )
                .with_kind(scenario.vehicle.firmware)
            })
            .collect();
        for (f, v) in firmware.iter_mut().zip(&vehicles) {
            f.take_off(v.pos, scenario.mission.takeoff_height);
        }
        let neighbors: Vec<Vec<u32>> = (0..n).map(|i| scenario.sensing_neighbors(i)).collect();
        let dt = 1.0 / scenario.clock.rate_hz;
        let (direct, vicon) = match scenario.sensing.source {
            SensingSource::Direct => {
                let mut d = DirectSensing::new(neighbors, &scenario.sensing, dt);
                d.nearby = NearbyRange::for_avoidance(&scenario.avoidance);
                d.tilts = frame_tilts(n, scenario.disturbance.frame_tilt_deg, scenario.seed);
                (Some(d), None)
            }
            SensingSource::Vicon => {
                let mut v = FakeVicon::new(&scenario.mocap, n, scenario.seed);
                v.capture(0.0, &vehicles);
                (None, Some(v))
            }
        };
        let wind = scenario
            .disturbance
            .wind
            .as_ref()
            .map(|w| WindField::new(w, scenario.seed));
        let mut separation = Separation::new(n, scenario.vehicle.radius);
        let pos: Vec<[f64; 3]> = vehicles.iter().map(|v| v.pos).collect();
        separation.update(&pos);
        let last_error = formation_error(&pos, &scenario.formation.points);
        let steering = Steering::new(&scenario);
        let gridlock = GridlockWatch::new(scenario.avoidance.gridlock_after_s);
        let command_tilts = frame_tilts(n, scenario.disturbance.command_tilt_deg, scenario.seed ^ 0x7117);
        let instruments = CommandInstruments::new(&scenario.disturbance, n, scenario.seed);
        let imus: Vec<GravityEstimator> = match &scenario.sensing.imu {
            Some(cfg) => vehicles
                .iter()
                .enumerate()
                .map(|(i, v)| GravityEstimator::new(cfg, scenario.seed, i, &v.att))
                .collect(),
            None => Vec::new(),
        };
        let substeps = (scenario.vehicle.substep_hz / scenario.clock.rate_hz - 1e-9)
            .ceil()
            .max(1.0) as usize;
        Ok(World {
            dt,
            substeps,
            gridlock,
            scenario,
            step: 0,
            phase: Phase::TakeOff,
            vehicles,
            firmware,
            held: vec![None; n],
            direct,
            vicon,
            wind,
            rng,
            separation,
            formation_start_s: 0.0,
            below_since_s: None,
            last_error,
            final_positions: None,
            end_reason: None,
            estop: false,
            operator_seq: 0,
            operator_refused: 0,
            late_steps: 0,
            max_tilt: 0.0,
            sensing_status: None,
            command_tilts,
            instruments,
            imus,
            max_gravity_error: 0.0,
            landing: None,
            steering,
            steering_trace: Vec::new(),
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
    /// The maneuvers' reference as the world judges it.
    pub fn steering(&self) -> &Steering {
        &self.steering
    }
    /// One sample per formation-phase step of a mission with maneuvers.
    pub fn steering_trace(&self) -> &[SteeringSample] {
        &self.steering_trace
    }
    pub fn positions(&self) -> Vec<[f64; 3]> {
        self.vehicles.iter().map(|v| v.pos).collect()
    }
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }
    pub fn flight_mode(&self, i: usize) -> FlightMode {
        self.firmware[i].mode
    }
    pub fn note_late_step(&mut self) {
        self.late_steps += 1;
    }
    pub fn uses_mocap(&self) -> bool {
        self.vicon.is_some()
    }
    /// The sensing service's latest counters, for the summary.
    pub fn note_sensing_status(&mut self, s: SensingStatus) {
        self.sensing_status = Some(s);
    }

    /// Direct sensing: the measurements to deliver at the current step (seq = step), for
    /// the agents that get one now. Empty with the vicon source.
    pub fn sense(&mut self) -> Vec<Sensing> {
        let (step, t) = (self.step, self.t_s());
        match &mut self.direct {
            Some(d) => {
                if !self.imus.is_empty() {
                    let errors = self
                        .imus
                        .iter()
                        .zip(&self.vehicles)
                        .map(|(e, v)| e.error(&v.att))
                        .collect();
                    d.set_gravity_errors(errors);
                }
                d.step(step, t, &self.vehicles, &self.steering, &mut self.rng)
            }
            None => Vec::new(),
        }
    }

    /// Vicon source: the mocap frames that leave the fake Vicon by the current step.
    pub fn mocap_frames(&mut self) -> Vec<MocapFrame> {
        let t = self.t_s();
        match &mut self.vicon {
            Some(v) => v.due(t),
            None => Vec::new(),
        }
    }

    /// Hand a command to its vehicle. Returns false if it was not for a known vehicle.
    /// The command is in the agent's frame (level or body, as its measurements were): the
    /// vehicle rotates it into the world with its attitude now, after the test
    /// instruments of `[disturbance]` had their say.
    pub fn command(&mut self, cmd: &CmdVel) -> bool {
        let i = cmd.agent as usize;
        if i >= self.vehicles.len() {
            return false;
        }
        let t = self.t_s();
        self.held[i] = Some(Held {
            flags: cmd.flags,
            t_s: t,
        });
        // A stale agent asks to stay where it is.
        let u = if cmd.flags & cmd_flags::STALE != 0 {
            [0.0; 3]
        } else {
            let u = self.instruments.apply(i, cmd.vel, t);
            match self.command_tilts.get(i) {
                Some(r) => to_world(r, u),
                None => u,
            }
        };
        let r = match &self.direct {
            Some(d) => d.frame_of(i, &self.vehicles[i]),
            None => frame_rotation(&self.vehicles[i].att, self.scenario.sensing.frame),
        };
        let f = &mut self.firmware[i];
        if f.mode == FlightMode::Landed
            && f.watchdog_landed
            && self.phase == Phase::Formation
            && cmd.flags & cmd_flags::STALE == 0
        {
            // The watchdog landed this vehicle because its agent went silent; the agent is
            // back (a restarted process) and flying again. Like a restarted Crazyflie
            // script, take off to the mission height first, then hand over (see
            // `advance`).
            f.take_off(self.vehicles[i].pos, self.scenario.mission.takeoff_height);
            f.rejoins += 1;
        }
        f.command(t, to_world(&r, u));
        true
    }

    /// An operator command from the bus: taken in (its `seq` goes into the world state, so
    /// the sender knows it was heard), then carried out. A live maneuver the mission cannot
    /// fly (a reshape to a formation it has no gains for) is refused, and the error says
    /// why; the sender sees it in `maneuvers_started` not moving.
    pub fn operator_cmd(&mut self, cmd: &OperatorCmd) -> Result<(), String> {
        // The sender re-sends until it sees its seq here: a maneuver already taken in must
        // not run twice.
        if cmd.seq <= self.operator_seq && matches!(cmd.action, OperatorAction::Maneuver(_)) {
            return Ok(());
        }
        self.operator_seq = self.operator_seq.max(cmd.seq);
        let r = self.operator(cmd.action);
        if r.is_err() {
            self.operator_refused = cmd.seq;
        }
        r
    }

    pub fn operator(&mut self, action: OperatorAction) -> Result<(), String> {
        if self.phase == Phase::Done {
            return Ok(());
        }
        match action {
            OperatorAction::Maneuver(m) => {
                if self.phase != Phase::Formation {
                    return Err(format!(
                        "{} refused: the swarm is not in formation flight (phase {})",
                        m.name(),
                        self.phase.name()
                    ));
                }
                return self.steering.push_live(&m, self.t_s());
            }
            OperatorAction::Land => self.begin_landing("operator-land"),
            OperatorAction::EmergencyStop => {
                self.estop = true;
                if self.phase == Phase::Landing {
                    // Already landing in order: everything still up drops straight down now.
                    self.landing = None;
                    for (f, v) in self.firmware.iter_mut().zip(&self.vehicles) {
                        f.land(v.pos);
                    }
                }
                self.begin_landing("emergency-stop");
            }
        }
        Ok(())
    }

    fn begin_landing(&mut self, reason: &str) {
        if matches!(self.phase, Phase::Landing | Phase::Done) {
            return;
        }
        if self.final_positions.is_none() {
            self.final_positions = Some(self.positions());
        }
        self.end_reason.get_or_insert_with(|| reason.to_owned());
        if self.scenario.mission.land || self.estop {
            self.phase = Phase::Landing;
            if self.estop || self.scenario.mission.landing == Landing::Straight {
                for (f, v) in self.firmware.iter_mut().zip(&self.vehicles) {
                    f.land(v.pos);
                }
            } else {
                let pos = self.positions();
                let down = self.down();
                for (f, v) in self.firmware.iter_mut().zip(&self.vehicles) {
                    f.hold(v.pos);
                }
                self.landing = Some(LandingPlan::new(&pos, &down, self.landing_gap()));
                self.release_landings();
            }
        } else {
            self.phase = Phase::Done;
        }
    }

    /// Vehicles on the ground with their motors off.
    fn down(&self) -> Vec<bool> {
        self.firmware
            .iter()
            .map(|f| matches!(f.mode, FlightMode::Landed | FlightMode::Grounded))
            .collect()
    }

    /// The clearance the landing order keeps between spots and paths: the avoidance
    /// cylinder's radius when avoidance is on, and never less than two vehicle radii plus
    /// 5 cm.
    fn landing_gap(&self) -> f64 {
        let touch = 2.0 * self.scenario.vehicle.radius + 0.05;
        if self.scenario.avoidance.enabled {
            self.scenario.avoidance.radius.max(touch)
        } else {
            touch
        }
    }

    /// Ordered landing: send the vehicles the plan releases now to their spots.
    fn release_landings(&mut self) {
        let pos = self.positions();
        let down = self.down();
        let Some(plan) = &mut self.landing else {
            return;
        };
        for i in plan.release(&pos, &down) {
            self.firmware[i].land_at(plan.spot(i), pos[i]);
        }
    }

    /// Advance the world by one step: firmware setpoints, then `substeps` integration
    /// substeps of every vehicle (with wind, downwash and mocap captures in between).
    pub fn advance(&mut self) {
        let t = self.t_s();
        let mission = self.scenario.mission.clone();
        let n = self.n();
        if !matches!(self.phase, Phase::Waiting | Phase::Done) {
            // Each setpoint limited to its vehicle's speed once, for all the substeps.
            let setpoints: Vec<[f64; 3]> = (0..n)
                .map(|i| {
                    let sp = self.firmware[i].setpoint(t, self.vehicles[i].pos, self.dt, &mission);
                    self.vehicles[i].limit(sp)
                })
                .collect();
            let h = self.dt / self.substeps as f64;
            let mut env = vec![Env::default(); n];
            for s in 1..=self.substeps {
                if let Some(w) = &mut self.wind {
                    w.advance(h);
                    let air = w.air_velocity();
                    env.iter_mut().for_each(|e| e.air_vel = air);
                }
                if let Some(dw) = &self.scenario.disturbance.downwash {
                    let pos = self.positions();
                    let mass: Vec<f64> = self.vehicles.iter().map(|v| v.mass()).collect();
                    let active: Vec<bool> = self.firmware.iter().map(|f| f.motors_on()).collect();
                    env.iter_mut().for_each(|e| e.force = nalgebra::Vector3::zeros());
                    downwash(dw, &pos, &mass, &active, &mut env);
                }
                for i in 0..n {
                    let f = &mut self.firmware[i];
                    if !f.motors_on() {
                        continue;
                    }
                    let v = &mut self.vehicles[i];
                    v.step_limited(setpoints[i], h, &env[i], f.in_formation_flight());
                    if f.mode == FlightMode::Landing && (v.on_ground() || v.pos[2] <= 1e-9) {
                        v.pos[2] = 0.0;
                        f.touched_down();
                        v.shut_down();
                    }
                }
                // Every IMU samples every substep, flying or not (at rest it reads gravity).
                for (e, v) in self.imus.iter_mut().zip(&self.vehicles) {
                    e.update(h, v.vel, &v.att);
                }
                if let Some(vicon) = &mut self.vicon {
                    vicon.capture(t + s as f64 * h, &self.vehicles);
                }
            }
        }
        match self.phase {
            Phase::Waiting | Phase::Done => {}
            Phase::TakeOff => {
                let all_up = self
                    .firmware
                    .iter()
                    .zip(&self.vehicles)
                    .all(|(f, v)| f.reached_takeoff_height(v.pos, v.vel));
                if all_up {
                    self.phase = Phase::Formation;
                    self.formation_start_s = t + self.dt;
                    for f in &mut self.firmware {
                        f.start_formation(t + self.dt);
                    }
                }
            }
            Phase::Formation => {
                for (v, f) in self.vehicles.iter().zip(&mut self.firmware) {
                    if f.in_formation_flight() {
                        self.max_tilt = self.max_tilt.max(v.tilt());
                    }
                }
                for ((e, v), f) in self.imus.iter().zip(&self.vehicles).zip(&self.firmware) {
                    if f.in_formation_flight() {
                        self.max_gravity_error = self.max_gravity_error.max(e.tilt_error(&v.att));
                    }
                }
                for (v, f) in self.vehicles.iter().zip(&mut self.firmware) {
                    // A vehicle taking off again to rejoin (see `command`) is handed back
                    // to its agent once at height.
                    if f.mode == FlightMode::TakingOff && f.reached_takeoff_height(v.pos, v.vel) {
                        f.start_formation(t + self.dt);
                    }
                }
                let elapsed = t + self.dt - self.formation_start_s;
                if elapsed >= self.scenario.duration_s - 1e-9 {
                    self.begin_landing("duration");
                } else if let (Some(hold), Some(since)) = (mission.hold_converged_s, self.below_since_s) {
                    // With maneuvers, only once the last one has run.
                    if t + self.dt - since >= hold && self.steering.finished() {
                        self.begin_landing("converged");
                    }
                }
            }
            Phase::Landing => {
                self.release_landings();
                if self
                    .firmware
                    .iter()
                    .all(|f| matches!(f.mode, FlightMode::Landed | FlightMode::Grounded))
                {
                    self.phase = Phase::Done;
                }
            }
        }
        self.step += 1;
        let pos = self.positions();
        self.separation.update(&pos);
        if self.final_positions.is_none() {
            self.last_error = if self.steering.has_plan() {
                let sample = self.steering.update(self.t_s(), &pos);
                if self.phase == Phase::Formation {
                    self.steering_trace.push(sample);
                }
                sample.error
            } else {
                formation_error(&pos, &self.scenario.formation.points)
            };
            if self.phase == Phase::Formation {
                let converged = self.last_error < self.scenario.converged_threshold;
                // The flags `state()` would report, without building the whole state
                // (its headings' trigonometry) every step.
                let held = self
                    .held
                    .iter()
                    .any(|h| crate::gridlock::avoidance_acted(h.map_or(0, |h| h.flags)));
                self.gridlock
                    .update_held(self.t_s(), self.last_error, converged, held);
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
        let hover_after = self.scenario.vehicle.hover_after_s;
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
                    if h.is_none_or(|h| t - h.t_s > hover_after) {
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
                        yaw: v.heading(),
                        flags,
                        cmd_flags: h.map_or(0, |h| h.flags),
                    }
                })
                .collect(),
            operator_seq: self.operator_seq,
            operator_refused: self.operator_refused,
            maneuvers_started: self.steering.started() as u32,
            maneuvers_done: self.steering.done() as u32,
            commanded: if self.steering.has_plan() {
                self.steering.placed()
            } else {
                Vec::new()
            },
        }
    }

    pub fn summary(&self, wall_time_s: f64) -> Summary {
        let final_positions = self.final_positions.clone().unwrap_or_else(|| self.positions());
        let err = formation_error(&final_positions, self.steering.target());
        let model = match self.scenario.vehicle.model {
            VehicleModel::Kinematic => "kinematic",
            VehicleModel::FirstOrder => "first-order",
            VehicleModel::Quadrotor => "quadrotor",
        };
        Summary {
            scenario: self.scenario.path.display().to_string(),
            formation: self.scenario.formation.name.clone(),
            clock: format!("{:?}", self.scenario.clock.mode).to_lowercase(),
            // With maneuvers: converged to the last commanded formation, all of them run.
            converged: err < self.scenario.converged_threshold && self.steering.finished(),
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
            model: model.into(),
            max_tilt_deg: self.max_tilt.to_degrees(),
            max_gravity_error_deg: self.max_gravity_error.to_degrees(),
            watchdog_hovers: self.firmware.iter().map(|f| f.watchdog_hovers).sum(),
            watchdog_landings: self.firmware.iter().filter(|f| f.watchdog_landed).count() as u64,
            mocap: self.vicon.as_ref().map(|v| v.counters),
            sensing_service: self.sensing_status,
            success: false,
            landing: if !self.scenario.mission.land {
                "none"
            } else if self.landing.is_some() {
                "ordered"
            } else {
                "straight"
            }
            .into(),
            landing_forced: self.landing.as_ref().map_or(0, |p| p.forced),
            maneuvers: self.steering.log().iter().map(report).collect(),
        }
        .judged()
    }
}

/// A maneuver's log as the summary reports it.
fn report(l: &skein_sensing::steering::ManeuverLog) -> ManeuverReport {
    let pct = |v: &[f64], p: f64| -> Option<f64> {
        if v.is_empty() {
            return None;
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        Some(s[((s.len() - 1) as f64 * p).round() as usize])
    };
    ManeuverReport {
        kind: l.kind.to_owned(),
        started_s: l.started_s,
        reference_done_s: l.reference_done_s,
        settle_s: l.started_s.zip(l.settled_s).map(|(a, b)| b - a),
        moving_error_p50: pct(&l.moving_error, 0.5),
        moving_error_p99: pct(&l.moving_error, 0.99),
        path_p50: pct(&l.path_distance, 0.5),
        path_p99: pct(&l.path_distance, 0.99),
        lag_p50: pct(&l.lag, 0.5),
        lag_p99: pct(&l.lag, 0.99),
    }
}

/// Each agent's fixed frame misalignment: `deg` about a horizontal axis of seeded random
/// direction (its own random stream, so other draws do not move).
fn frame_tilts(n: usize, deg: f64, seed: u64) -> Vec<nalgebra::Rotation3<f64>> {
    if deg == 0.0 {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(4);
    (0..n)
        .map(|_| {
            let az: f64 = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
            let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(az.cos(), az.sin(), 0.0));
            nalgebra::Rotation3::from_axis_angle(&axis, deg.to_radians())
        })
        .collect()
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use skein_protocol::LiveManeuver;

    /// A scenario from TOML text (the formation is the pyramid), in a scratch directory.
    pub(crate) fn scenario(name: &str, extra: &str) -> Scenario {
        let dir = std::env::temp_dir().join(format!("skein-world-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("f.toml"),
            "name='p'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
        )
        .unwrap();
        let text = format!(
            "formation='f.toml'\nduration_s=6\nseed=4\n[start]\npositions=[[1,1.5,0],[0.5,1.5,0],[0,1.5,0],[-0.5,1.5,0],[-1,1.5,0]]\n{extra}"
        );
        std::fs::write(dir.join("s.toml"), text).unwrap();
        Scenario::load(&dir.join("s.toml")).unwrap()
    }

    fn cmd(agent: u32, vel: [f64; 3]) -> CmdVel {
        CmdVel {
            agent,
            seq: 0,
            stamp_ns: 0,
            vel,
            flags: 0,
        }
    }

    fn take_off(w: &mut World) {
        for _ in 0..2000 {
            if w.phase() == Phase::Formation {
                return;
            }
            w.advance();
        }
        panic!("never finished take-off");
    }

    #[test]
    fn a_live_maneuver_is_taken_once_and_a_bad_one_is_refused() {
        let mut w = World::new(scenario(
            "live",
            "[vehicle]\nmodel='kinematic'\nmax_speed=0.5\nradius=0.1\n",
        ))
        .unwrap();
        let op = |seq, m| OperatorCmd {
            seq,
            action: OperatorAction::Maneuver(m),
        };
        let turn = LiveManeuver::Rotate {
            angle_deg: 30.0,
            rate_deg_s: 10.0,
        };
        // Not in formation flight yet: refused, and the state says which command.
        assert!(w
            .operator_cmd(&op(1, turn))
            .unwrap_err()
            .contains("not in formation flight"));
        assert_eq!((w.state().operator_seq, w.state().operator_refused), (1, 1));
        take_off(&mut w);
        w.operator_cmd(&op(2, turn)).unwrap();
        // The sender re-sends until acknowledged: the same seq again is not a second turn.
        w.operator_cmd(&op(2, turn)).unwrap();
        let err = w
            .operator_cmd(&op(3, LiveManeuver::Reshape { formation: 1 }))
            .unwrap_err();
        assert!(err.contains("formations 0..0"), "{err}");
        w.advance();
        let st = w.state();
        assert_eq!(
            (st.operator_seq, st.operator_refused, st.maneuvers_started),
            (3, 3, 1)
        );
        for _ in 0..300 {
            w.advance();
        }
        let st = w.state();
        assert_eq!(
            (st.maneuvers_started, st.maneuvers_done),
            (1, 1),
            "one 3 s turn, done"
        );
        assert_eq!(w.steering().log().len(), 1);
    }

    #[test]
    fn watchdog_in_the_world_hovers_then_lands_each_model() {
        for model in ["kinematic", "first-order", "quadrotor"] {
            let mut w = World::new(scenario(
                &format!("wd-{model}"),
                &format!("[vehicle]\nmodel='{model}'\nmax_speed=0.5\nradius=0.1\n"),
            ))
            .unwrap();
            take_off(&mut w);
            let z0 = w.positions()[0][2];
            assert!((z0 - 0.7).abs() < 0.02, "{model}: took off to {z0}");
            let t0 = w.t_s();
            // Agent 0 commands once, then falls silent; the others keep commanding zero.
            w.command(&cmd(0, [0.3, 0.0, 0.0]));
            let mut hovering_at = None;
            let mut landing_at = None;
            while w.t_s() < t0 + 3.0 {
                for i in 1..5 {
                    w.command(&cmd(i, [0.0; 3]));
                }
                w.advance();
                let m = w.flight_mode(0);
                if m == FlightMode::Hovering && hovering_at.is_none() {
                    hovering_at = Some(w.t_s() - t0);
                }
                if m == FlightMode::Landing && landing_at.is_none() {
                    landing_at = Some(w.t_s() - t0);
                }
            }
            let h = hovering_at.expect("hovered");
            let l = landing_at.expect("landed");
            assert!((h - 0.52).abs() < 0.03, "{model}: hover after 0.5 s, at {h}");
            assert!((l - 2.02).abs() < 0.03, "{model}: land after 2 s, at {l}");
            // It moved while commanded, then stopped.
            let v = w.vehicles()[0].vel;
            assert!(
                v[0].abs() < 0.05,
                "{model}: no longer following the old command: {v:?}"
            );
            for i in 1..5 {
                assert_eq!(w.flight_mode(i), FlightMode::Flying, "{model}: the others fly on");
            }
            let s = w.summary(0.0);
            assert_eq!(s.watchdog_hovers, 1, "{model}");
            assert_eq!(s.watchdog_landings, 1, "{model}");
            assert_eq!(s.ground_contacts, 0, "{model}: a watchdog landing is not a crash");
        }
    }

    #[test]
    fn quadrotor_tilts_when_it_accelerates_and_lands_flat() {
        let mut w = World::new(scenario(
            "tilt",
            "[vehicle]\nmodel='quadrotor'\nmax_speed=0.5\nradius=0.1\n[mission]\nland=true\n",
        ))
        .unwrap();
        take_off(&mut w);
        for _ in 0..100 {
            for i in 0..5 {
                w.command(&cmd(i, [0.5, 0.0, 0.0]));
            }
            w.advance();
        }
        let s = w.summary(0.0);
        assert!(s.max_tilt_deg > 3.0, "tilted: {}", s.max_tilt_deg);
        w.operator(OperatorAction::Land).unwrap();
        for _ in 0..1000 {
            if w.done() {
                break;
            }
            w.advance();
        }
        assert!(w.done());
        for v in w.vehicles() {
            assert_eq!(v.pos[2], 0.0);
            assert!(v.tilt() < 1e-9);
        }
    }
}
