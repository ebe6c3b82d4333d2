//! Scenario files: one mission, everything a run needs besides the binaries.
//!
//! ```toml
//! formation = "pyramid.toml"     # path relative to the scenario file
//! gains = "pyramid.gains.json"   # optional: designed at launch when absent
//! duration_s = 60.0              # length of the formation phase (simulated seconds)
//! seed = 7
//! [start]
//! positions = [[0.0, 1.5, 0.0], ...]   # or: random = { min = [x,y,z], max = [x,y,z], min_separation = 1.0 }
//! [vehicle]
//! model = "kinematic"            # or "first-order", "quadrotor" (docs/SIMULATOR.md)
//! max_speed = 0.5                # m/s
//! radius = 0.1                   # centres closer than 2*radius are a collision
//! hover_after_s = 0.5            # watchdog: no command this long -> level and hover
//! land_after_s = 2.0             # watchdog: no command this long -> land
//! [vehicle.quadrotor]            # Crazyflie-sized defaults; see `Quadrotor`
//! [sensing]
//! source = "direct"              # or "vicon": fake mocap frames + the skein-sensing process
//! frame = "level"                # or "body": measurements tilt with the vehicle's attitude
//! noise_std = 0.0                # metres, per axis (direct only; vicon: mocap.noise_std)
//! yaw = "random"                 # or degrees, the same for every agent
//! range_m = 3.0                  # optional: neighbours farther away are not measured
//! dropout = 0.0                  # probability that one neighbour is missing from one measurement
//! [mocap]                        # the fake Vicon (source = "vicon"); faults in docs/SIMULATOR.md
//! rate_hz = 100.0
//! noise_std = 0.0005
//! [disturbance]                  # wind, downwash, and test instruments that perturb u
//! command_rotation_deg = 0.0
//! [avoidance]                    # in each agent, from its own measurements (docs/SAFETY.md)
//! enabled = true
//! mode = "cylinder"              # exact boundary direction; "grid" (authors' 50 headings); "sphere" (3D)
//! radius = 0.45                  # keep-out distance between centres (horizontal for cylinders)
//! height = 1.0                   # full height of a neighbour's safety cylinder
//! activation = 0.55              # neighbours farther than this are ignored
//! headings = 50                  # grid mode only
//! gridlock_after_s = 5.0         # held still this long = gridlock (reported, not resolved)
//! [[faults]]                     # scripted faults, mission time (see docs/SAFETY.md)
//! kind = "kill_agent"            # also: restart_router, stall_sensing, drop_sensing,
//! agent = 2                      #       delay_sensing, operator
//! at_s = 20.0
//! restart_after_s = 10.0
//! [clock]
//! mode = "lockstep"              # or "realtime"
//! rate_hz = 50.0
//! [mission]
//! takeoff_height = 0.7
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{finite, finite_at, parse_toml, read, ConfigError};
use crate::formation::Formation;

#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The scenario file itself.
    pub path: PathBuf,
    pub formation_path: PathBuf,
    pub formation: Formation,
    pub gains_path: Option<PathBuf>,
    pub duration_s: f64,
    pub seed: u64,
    pub start: Start,
    pub vehicle: Vehicle,
    pub sensing: Sensing,
    pub mocap: Mocap,
    pub disturbance: Disturbance,
    pub avoidance: Avoidance,
    pub clock: Clock,
    pub mission: Mission,
    pub agent: AgentOptions,
    /// Formation error below which a run counts as converged (default 0.01 = 1%).
    pub converged_threshold: f64,
    /// Scripted faults, in the order written.
    pub faults: Vec<Fault>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    Positions(Vec<[f64; 3]>),
    Random {
        min: [f64; 3],
        max: [f64; 3],
        min_separation: f64,
    },
}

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
}

/// How the fake Vicon reports an occluded body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OcclusionStyle {
    /// Listed with `occluded = true` (Vicon DataStream's flag).
    Flag,
    /// Left out of the frame (libmotioncapture's behaviour).
    Absent,
}

/// One scripted occlusion: agent `agent`'s body is not seen during the window.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    pub agent: u32,
    pub start_s: f64,
    pub duration_s: f64,
}

/// A time window of mission time (s).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    pub start_s: f64,
    pub duration_s: f64,
}

/// The fake Vicon (`sensing.source = "vicon"`): rate, timing, noise and faults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mocap {
    /// Camera frames per second.
    pub rate_hz: f64,
    /// Fixed capture-to-output latency (s).
    pub latency_s: f64,
    /// Extra latency drawn uniformly in [0, jitter_s] per frame (bursts when > 1/rate).
    pub jitter_s: f64,
    /// Gaussian position noise per axis (m).
    pub noise_std: f64,
    /// Gaussian attitude noise per axis (degrees).
    pub rotation_noise_deg: f64,
    /// Probability that a whole frame is lost (a gap in frame numbers).
    pub drop_prob: f64,
    /// Probability, per body and frame, of an outlier jump of `outlier_m`.
    pub outlier_prob: f64,
    pub outlier_m: f64,
    /// Body names are `<body_prefix><agent id + first_body>`: cf1, cf2, ...
    pub body_prefix: String,
    pub first_body: u32,
    pub occlusion_style: OcclusionStyle,
    /// Scripted occlusions.
    pub occlusions: Vec<Occlusion>,
    /// Random occlusion episodes: expected starts per body per second ...
    pub occlusion_rate_hz: f64,
    /// ... each lasting this long (s).
    pub occlusion_duration_s: f64,
    /// No frames at all during these windows (frame numbers go on: a gap).
    pub stalls: Vec<Window>,
    /// The mocap system restarts: no frames for the window, then frame numbers (and the
    /// vendor clock) start again from zero.
    pub restarts: Vec<Window>,
}

impl Default for Mocap {
    fn default() -> Self {
        Mocap {
            rate_hz: 100.0,
            latency_s: 0.004,
            jitter_s: 0.001,
            noise_std: 0.0005,
            rotation_noise_deg: 0.1,
            drop_prob: 0.0,
            outlier_prob: 0.0,
            outlier_m: 0.3,
            body_prefix: "cf".into(),
            first_body: 1,
            occlusion_style: OcclusionStyle::Flag,
            occlusions: Vec::new(),
            occlusion_rate_hz: 0.0,
            occlusion_duration_s: 0.3,
            stalls: Vec::new(),
            restarts: Vec::new(),
        }
    }
}

impl Mocap {
    /// The mocap body name of agent `id`.
    pub fn body_name(&self, id: u32) -> String {
        format!("{}{}", self.body_prefix, id as u64 + self.first_body as u64)
    }

    /// The agent id a body name stands for, if it is one of ours.
    pub fn agent_of(&self, name: &str) -> Option<u32> {
        let digits = name.strip_prefix(self.body_prefix.as_str())?;
        if digits.is_empty() || (digits.len() > 1 && digits.starts_with('0')) {
            return None;
        }
        if !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let k: u64 = digits.parse().ok()?;
        k.checked_sub(self.first_body as u64)
            .and_then(|id| u32::try_from(id).ok())
    }
}

/// Wind: a constant air velocity plus seeded gusts (an Ornstein-Uhlenbeck process).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wind {
    /// Mean air velocity, world frame (m/s).
    #[serde(default)]
    pub mean: [f64; 3],
    /// Standard deviation of the gusts per axis (m/s).
    #[serde(default)]
    pub gust_std: f64,
    /// Correlation time of the gusts (s).
    #[serde(default = "d_gust_tau")]
    pub gust_tau_s: f64,
}

/// Downwash: a vehicle below another is pushed down.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Downwash {
    /// Peak downward force, as a fraction of the lower vehicle's weight.
    #[serde(default = "d_dw_force")]
    pub force_frac: f64,
    /// Gaussian radius of the jet (m).
    #[serde(default = "d_dw_radius")]
    pub radius_m: f64,
    /// The force fades linearly to zero this far below the upper vehicle (m).
    #[serde(default = "d_dw_depth")]
    pub depth_m: f64,
}

/// A positive, time-varying gain on u: `min + (max - min) (1 + sin(2 pi t / period)) / 2`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandScale {
    pub min: f64,
    pub max: f64,
    pub period_s: f64,
}

/// Physical disturbances, and test instruments that perturb each agent's command u on the
/// vehicle side (the agent never knows): they exist to check the paper's robustness claims.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Disturbance {
    pub wind: Option<Wind>,
    pub downwash: Option<Downwash>,
    /// Rotate u about the agent's z axis by this angle (degrees).
    pub command_rotation_deg: f64,
    pub command_scale: Option<CommandScale>,
    /// Clamp each axis of u to +-this (m/s): a saturation that changes u's direction.
    pub command_axis_limit: Option<f64>,
    /// Direct sensing: tilt every agent's frame by this angle (degrees) about a horizontal
    /// axis of seeded random direction, for measurements and commands alike (a wrong
    /// gravity estimate).
    pub frame_tilt_deg: f64,
    /// Rotate every agent's command u by this angle (degrees) about a horizontal axis of
    /// seeded random direction, on the vehicle side only (measurements stay level): the
    /// paper's model of a wrong gravity estimate, "a rotation of the control vector".
    pub command_tilt_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Avoidance {
    pub enabled: bool,
    pub mode: AvoidanceMode,
    pub radius: f64,
    pub height: f64,
    pub activation: f64,
    pub headings: u32,
    pub gridlock_after_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AvoidanceMode {
    /// Vertical cylinders, exact nearest clear heading (rotation about z).
    Cylinder,
    /// Vertical cylinders, the authors' grid of `headings` candidate headings.
    Grid,
    /// Spheres, exact nearest clear direction in 3D.
    Sphere,
}

impl AvoidanceMode {
    pub fn name(self) -> &'static str {
        match self {
            AvoidanceMode::Cylinder => "cylinder",
            AvoidanceMode::Grid => "grid",
            AvoidanceMode::Sphere => "sphere",
        }
    }
}

/// A scripted fault. Times are mission (simulated) seconds from the start of the world.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// Kill agent `agent`'s process (SIGKILL); start it again `restart_after_s` later.
    KillAgent {
        agent: u32,
        at_s: f64,
        restart_after_s: Option<f64>,
    },
    /// Stop the Zenoh router for `down_s` wall-clock seconds, then start it again.
    RestartRouter { at_s: f64, down_s: f64 },
    /// The sensing service publishes nothing for `duration_s`.
    StallSensing { at_s: f64, duration_s: f64 },
    /// Each measurement is dropped with `probability` (seeded), for `agents` (all if empty),
    /// from `at_s` for `duration_s` (to the end if absent).
    DropSensing {
        probability: f64,
        agents: Vec<u32>,
        at_s: f64,
        duration_s: Option<f64>,
    },
    /// Measurements reach agents `latency_s` late (whole steps), from `at_s`.
    DelaySensing {
        latency_s: f64,
        at_s: f64,
        duration_s: Option<f64>,
    },
    /// The operator's land or emergency stop, at `at_s`.
    Operator { action: OperatorFault, at_s: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatorFault {
    Land,
    EmergencyStop,
}

impl Fault {
    pub fn at_s(&self) -> f64 {
        match self {
            Fault::KillAgent { at_s, .. }
            | Fault::RestartRouter { at_s, .. }
            | Fault::StallSensing { at_s, .. }
            | Fault::DropSensing { at_s, .. }
            | Fault::DelaySensing { at_s, .. }
            | Fault::Operator { at_s, .. } => *at_s,
        }
    }

    /// Carried out by the launcher (processes, router, the operator's messages) rather
    /// than inside the world.
    pub fn is_process_fault(&self) -> bool {
        matches!(
            self,
            Fault::KillAgent { .. } | Fault::RestartRouter { .. } | Fault::Operator { .. }
        )
    }

    /// One line, for logs and the summary.
    pub fn describe(&self) -> String {
        match self {
            Fault::KillAgent {
                agent,
                at_s,
                restart_after_s,
            } => match restart_after_s {
                Some(r) => format!("kill_agent {agent} at {at_s} s, restart after {r} s"),
                None => format!("kill_agent {agent} at {at_s} s"),
            },
            Fault::RestartRouter { at_s, down_s } => format!("restart_router at {at_s} s, down {down_s} s"),
            Fault::StallSensing { at_s, duration_s } => {
                format!("stall_sensing at {at_s} s for {duration_s} s")
            }
            Fault::DropSensing {
                probability,
                agents,
                at_s,
                duration_s,
            } => format!(
                "drop_sensing p={probability} agents={} from {at_s} s{}",
                if agents.is_empty() {
                    "all".to_owned()
                } else {
                    format!("{agents:?}")
                },
                duration_s.map_or(String::new(), |d| format!(" for {d} s"))
            ),
            Fault::DelaySensing {
                latency_s,
                at_s,
                duration_s,
            } => format!(
                "delay_sensing {latency_s} s from {at_s} s{}",
                duration_s.map_or(String::new(), |d| format!(" for {d} s"))
            ),
            Fault::Operator { action, at_s } => format!("operator {action:?} at {at_s} s"),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// The world waits for every live agent's command for step k (or a deadline) before
    /// advancing: deterministic, and as fast as the processes allow.
    Lockstep,
    /// The world advances on the wall clock at `rate_hz` and uses the latest commands.
    Realtime,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Clock {
    pub mode: ClockMode,
    pub rate_hz: f64,
    /// Lock-step: wall-clock seconds to wait for a step's commands before moving on.
    pub step_timeout_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    pub takeoff_height: f64,
    pub takeoff_speed: f64,
    pub land: bool,
    pub land_speed: f64,
    /// End the formation phase early once the error stayed below the threshold this long.
    pub hold_converged_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct AgentOptions {
    /// Skein's vertical-offset term (fixes the z-mirror ambiguity). `false` runs the
    /// paper's law (2) exactly.
    pub vertical_term: bool,
    /// Measurements older than this make the agent command zero velocity.
    pub stale_after_s: f64,
}

// ---- raw (as written) -------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    formation: PathBuf,
    #[serde(default)]
    gains: Option<PathBuf>,
    duration_s: f64,
    #[serde(default)]
    seed: u64,
    start: RawStart,
    vehicle: RawVehicle,
    #[serde(default)]
    sensing: RawSensing,
    #[serde(default)]
    mocap: Mocap,
    #[serde(default)]
    disturbance: RawDisturbance,
    #[serde(default)]
    avoidance: RawAvoidance,
    #[serde(default)]
    clock: RawClock,
    #[serde(default)]
    mission: RawMission,
    #[serde(default)]
    agent: RawAgent,
    #[serde(default = "d_threshold")]
    converged_threshold: f64,
    #[serde(default)]
    faults: Vec<RawFault>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFault {
    kind: String,
    #[serde(default)]
    agent: Option<u32>,
    #[serde(default)]
    agents: Vec<u32>,
    at_s: f64,
    #[serde(default)]
    restart_after_s: Option<f64>,
    #[serde(default)]
    down_s: Option<f64>,
    #[serde(default)]
    duration_s: Option<f64>,
    #[serde(default)]
    probability: Option<f64>,
    #[serde(default)]
    latency_s: Option<f64>,
    #[serde(default)]
    action: Option<OperatorFault>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    #[serde(default)]
    positions: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    random: Option<RawRandom>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRandom {
    min: [f64; 3],
    max: [f64; 3],
    #[serde(default = "d_min_sep")]
    min_separation: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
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
    quadrotor: Quadrotor,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawYaw {
    Name(String),
    Degrees(f64),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensing {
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
        }
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDisturbance {
    #[serde(default)]
    wind: Option<Wind>,
    #[serde(default)]
    downwash: Option<Downwash>,
    #[serde(default)]
    command_rotation_deg: f64,
    #[serde(default)]
    command_scale: Option<CommandScale>,
    #[serde(default)]
    command_axis_limit: Option<f64>,
    #[serde(default)]
    frame_tilt_deg: f64,
    #[serde(default)]
    command_tilt_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAvoidance {
    #[serde(default = "d_true")]
    enabled: bool,
    #[serde(default = "d_av_mode")]
    mode: AvoidanceMode,
    #[serde(default = "d_av_radius")]
    radius: f64,
    #[serde(default = "d_av_height")]
    height: f64,
    #[serde(default = "d_av_activation")]
    activation: f64,
    #[serde(default = "d_av_headings")]
    headings: u32,
    #[serde(default = "d_gridlock")]
    gridlock_after_s: f64,
}

impl Default for RawAvoidance {
    fn default() -> Self {
        RawAvoidance {
            enabled: true,
            mode: d_av_mode(),
            radius: d_av_radius(),
            height: d_av_height(),
            activation: d_av_activation(),
            headings: d_av_headings(),
            gridlock_after_s: d_gridlock(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawClock {
    #[serde(default = "d_mode")]
    mode: ClockMode,
    #[serde(default = "d_rate")]
    rate_hz: f64,
    #[serde(default = "d_step_timeout")]
    step_timeout_s: f64,
}

impl Default for RawClock {
    fn default() -> Self {
        RawClock {
            mode: d_mode(),
            rate_hz: d_rate(),
            step_timeout_s: d_step_timeout(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMission {
    #[serde(default = "d_takeoff_h")]
    takeoff_height: f64,
    #[serde(default = "d_takeoff_v")]
    takeoff_speed: f64,
    #[serde(default = "d_true")]
    land: bool,
    #[serde(default = "d_land_v")]
    land_speed: f64,
    #[serde(default)]
    hold_converged_s: Option<f64>,
}

impl Default for RawMission {
    fn default() -> Self {
        RawMission {
            takeoff_height: d_takeoff_h(),
            takeoff_speed: d_takeoff_v(),
            land: true,
            land_speed: d_land_v(),
            hold_converged_s: None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    #[serde(default = "d_true")]
    vertical_term: bool,
    #[serde(default = "d_stale")]
    stale_after_s: f64,
}

impl Default for RawAgent {
    fn default() -> Self {
        RawAgent {
            vertical_term: true,
            stale_after_s: d_stale(),
        }
    }
}

fn d_threshold() -> f64 {
    0.01
}
fn d_min_sep() -> f64 {
    0.5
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
fn d_gust_tau() -> f64 {
    1.0
}
fn d_dw_force() -> f64 {
    0.3
}
fn d_dw_radius() -> f64 {
    0.15
}
fn d_dw_depth() -> f64 {
    1.0
}
fn d_yaw() -> RawYaw {
    RawYaw::Name("random".into())
}
fn d_av_radius() -> f64 {
    0.45
}
fn d_av_activation() -> f64 {
    0.55
}
fn d_av_mode() -> AvoidanceMode {
    AvoidanceMode::Cylinder
}
fn d_av_height() -> f64 {
    1.0
}
fn d_av_headings() -> u32 {
    50
}
fn d_gridlock() -> f64 {
    5.0
}
fn d_mode() -> ClockMode {
    ClockMode::Lockstep
}
fn d_rate() -> f64 {
    50.0
}
fn d_step_timeout() -> f64 {
    1.0
}
fn d_takeoff_h() -> f64 {
    0.7
}
fn d_takeoff_v() -> f64 {
    0.4
}
fn d_land_v() -> f64 {
    0.3
}
fn d_true() -> bool {
    true
}
fn d_stale() -> f64 {
    0.2
}

impl Scenario {
    /// Read a scenario and the formation it names, and check them against each other.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        let text = read(path)?;
        Scenario::parse(path, &text)
    }

    /// Parse scenario `text` as if read from `path` (the formation it names is read from
    /// disk, relative to `path`).
    pub fn parse(path: &Path, text: &str) -> Result<Scenario, ConfigError> {
        let raw: Raw = parse_toml(path, text)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let formation_path = dir.join(&raw.formation);
        let formation = Formation::load(&formation_path)?;
        let gains_path = raw.gains.as_ref().map(|g| dir.join(g));
        let n = formation.n();

        let pos = |field: &str, v: f64| -> Result<f64, ConfigError> {
            let v = finite(path, field, v)?;
            if v <= 0.0 {
                return Err(ConfigError::new(
                    path,
                    Some(field),
                    format!("must be positive, got {v}"),
                ));
            }
            Ok(v)
        };
        let nonneg = |field: &str, v: f64| -> Result<f64, ConfigError> {
            let v = finite(path, field, v)?;
            if v < 0.0 {
                return Err(ConfigError::new(
                    path,
                    Some(field),
                    format!("must be >= 0, got {v}"),
                ));
            }
            Ok(v)
        };

        let start = match (raw.start.positions, raw.start.random) {
            (Some(p), None) => {
                if p.len() != n {
                    return Err(ConfigError::new(
                        path,
                        Some("start.positions"),
                        format!("has {} positions but the formation has {n} agents", p.len()),
                    ));
                }
                for (i, q) in p.iter().enumerate() {
                    for k in 0..3 {
                        finite_at(path, q[k], || format!("start.positions[{i}][{k}]"))?;
                    }
                    if q[2] < 0.0 {
                        return Err(ConfigError::new(
                            path,
                            Some(&format!("start.positions[{i}]")),
                            "starts below the ground (z < 0)",
                        ));
                    }
                }
                Start::Positions(p)
            }
            (None, Some(r)) => {
                for k in 0..3 {
                    finite(path, "start.random.min", r.min[k])?;
                    finite(path, "start.random.max", r.max[k])?;
                    if r.min[k] > r.max[k] {
                        return Err(ConfigError::new(
                            path,
                            Some("start.random"),
                            "min must be <= max on every axis",
                        ));
                    }
                }
                if r.min[2] < 0.0 {
                    return Err(ConfigError::new(
                        path,
                        Some("start.random.min"),
                        "z must be >= 0 (the ground)",
                    ));
                }
                Start::Random {
                    min: r.min,
                    max: r.max,
                    min_separation: nonneg("start.random.min_separation", r.min_separation)?,
                }
            }
            _ => {
                return Err(ConfigError::new(
                    path,
                    Some("start"),
                    "give exactly one of `positions` or `random`",
                ))
            }
        };

        let yaw = match &raw.sensing.yaw {
            RawYaw::Name(s) if s == "random" => Yaw::Random,
            RawYaw::Name(s) => {
                return Err(ConfigError::new(
                    path,
                    Some("sensing.yaw"),
                    format!("expected \"random\" or a number of degrees, got \"{s}\""),
                ))
            }
            RawYaw::Degrees(d) => Yaw::Fixed(finite(path, "sensing.yaw", *d)?),
        };

        let rate_hz = pos("clock.rate_hz", raw.clock.rate_hz)?;
        if rate_hz > 1000.0 {
            return Err(ConfigError::new(
                path,
                Some("clock.rate_hz"),
                "must be at most 1000 Hz",
            ));
        }
        let avoidance = Avoidance {
            enabled: raw.avoidance.enabled,
            mode: raw.avoidance.mode,
            radius: pos("avoidance.radius", raw.avoidance.radius)?,
            height: pos("avoidance.height", raw.avoidance.height)?,
            activation: pos("avoidance.activation", raw.avoidance.activation)?,
            headings: raw.avoidance.headings,
            gridlock_after_s: pos("avoidance.gridlock_after_s", raw.avoidance.gridlock_after_s)?,
        };
        if avoidance.activation < avoidance.radius {
            return Err(ConfigError::new(
                path,
                Some("avoidance.activation"),
                format!(
                    "must be at least avoidance.radius ({}), got {}",
                    avoidance.radius, avoidance.activation
                ),
            ));
        }
        if avoidance.headings == 0 || avoidance.headings > 100_000 {
            return Err(ConfigError::new(
                path,
                Some("avoidance.headings"),
                "must be between 1 and 100000",
            ));
        }
        let mut faults = Vec::with_capacity(raw.faults.len());
        for (k, f) in raw.faults.into_iter().enumerate() {
            faults.push(fault(path, k, f, n)?);
        }
        let hold = match raw.mission.hold_converged_s {
            Some(h) => Some(nonneg("mission.hold_converged_s", h)?),
            None => None,
        };
        let threshold = pos("converged_threshold", raw.converged_threshold)?;
        let prob = |field: &str, v: f64| -> Result<f64, ConfigError> {
            let v = finite(path, field, v)?;
            if !(0.0..=1.0).contains(&v) {
                return Err(ConfigError::new(
                    path,
                    Some(field),
                    format!("must be a probability in [0, 1], got {v}"),
                ));
            }
            Ok(v)
        };
        let err = |field: &str, msg: &str| Err(ConfigError::new(path, Some(field), msg));

        // [vehicle]
        let rv = &raw.vehicle;
        let q = &rv.quadrotor;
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
            pos(field, v)?;
        }
        for (field, v) in [
            ("vehicle.quadrotor.yaw_torque_per_thrust", q.yaw_torque_per_thrust),
            ("vehicle.quadrotor.drag", q.drag),
            (
                "vehicle.quadrotor.velocity_integral_gain",
                q.velocity_integral_gain,
            ),
        ] {
            nonneg(field, v)?;
        }
        if pos("vehicle.quadrotor.max_thrust", q.max_thrust)? <= q.mass * 9.81 {
            return err(
                "vehicle.quadrotor.max_thrust",
                "must exceed the weight (mass * 9.81 N), or the vehicle cannot fly",
            );
        }
        if q.max_tilt_deg >= 80.0 {
            return err("vehicle.quadrotor.max_tilt_deg", "must be below 80 degrees");
        }
        let substep_hz = pos("vehicle.substep_hz", rv.substep_hz)?;
        if substep_hz < rate_hz || substep_hz > 100_000.0 {
            return err(
                "vehicle.substep_hz",
                "must be between clock.rate_hz and 100000 Hz",
            );
        }
        let hover_after_s = pos("vehicle.hover_after_s", rv.hover_after_s)?;
        if pos("vehicle.land_after_s", rv.land_after_s)? < hover_after_s {
            return err("vehicle.land_after_s", "must be >= vehicle.hover_after_s");
        }
        let vehicle = Vehicle {
            model: rv.model,
            max_speed: pos("vehicle.max_speed", rv.max_speed)?,
            radius: pos("vehicle.radius", rv.radius)?,
            time_constant_s: pos("vehicle.time_constant_s", rv.time_constant_s)?,
            max_accel: pos("vehicle.max_accel", rv.max_accel)?,
            substep_hz,
            hover_after_s,
            land_after_s: rv.land_after_s,
            quadrotor: q.clone(),
        };

        // [sensing]
        let rs = &raw.sensing;
        let opt_pos = |field: &str, v: Option<f64>| -> Result<Option<f64>, ConfigError> {
            v.map(|v| pos(field, v)).transpose()
        };
        let sensing = Sensing {
            noise_std: nonneg("sensing.noise_std", rs.noise_std)?,
            yaw,
            source: rs.source,
            frame: rs.frame,
            latency_s: nonneg("sensing.latency_s", rs.latency_s)?,
            rate_hz: opt_pos("sensing.rate_hz", rs.rate_hz)?,
            dropout: prob("sensing.dropout", rs.dropout)?,
            range_m: opt_pos("sensing.range_m", rs.range_m)?,
            stale_after_s: pos("sensing.stale_after_s", rs.stale_after_s)?,
            max_jump_speed: pos("sensing.max_jump_speed", rs.max_jump_speed)?,
        };
        if sensing.source == SensingSource::Vicon {
            // The sensing service must work unchanged on a real mocap feed, so it adds no
            // synthetic noise or delay of its own: those belong to the (fake) mocap.
            if sensing.noise_std > 0.0 {
                return err(
                    "sensing.noise_std",
                    "applies to source = \"direct\" only; set mocap.noise_std for the fake Vicon",
                );
            }
            if sensing.latency_s > 0.0 {
                return err(
                    "sensing.latency_s",
                    "applies to source = \"direct\" only; set mocap.latency_s for the fake Vicon",
                );
            }
            // The scripted sensing faults sit between the world's own sensing and the bus;
            // with the Vicon the sensing is another process, and the mocap has its faults.
            if let Some(k) = faults.iter().position(|f| !f.is_process_fault()) {
                return Err(ConfigError::new(
                    path,
                    Some(&format!("faults[{k}].kind")),
                    "sensing faults apply to sensing.source = \"direct\" only; with the Vicon use the [mocap] faults",
                ));
            }
        }

        // [mocap]
        let m = raw.mocap;
        if pos("mocap.rate_hz", m.rate_hz)? > 2000.0 {
            return err("mocap.rate_hz", "must be at most 2000 Hz");
        }
        nonneg("mocap.latency_s", m.latency_s)?;
        nonneg("mocap.jitter_s", m.jitter_s)?;
        nonneg("mocap.noise_std", m.noise_std)?;
        nonneg("mocap.rotation_noise_deg", m.rotation_noise_deg)?;
        prob("mocap.drop_prob", m.drop_prob)?;
        prob("mocap.outlier_prob", m.outlier_prob)?;
        nonneg("mocap.outlier_m", m.outlier_m)?;
        nonneg("mocap.occlusion_rate_hz", m.occlusion_rate_hz)?;
        nonneg("mocap.occlusion_duration_s", m.occlusion_duration_s)?;
        if m.body_prefix.is_empty()
            || m.body_prefix.len() > 32
            || !m
                .body_prefix
                .chars()
                .all(|c| c.is_ascii_alphabetic() || c == '_' || c == '-')
        {
            return err(
                "mocap.body_prefix",
                "must be 1..=32 ASCII letters, '-' or '_' (names are prefix + number)",
            );
        }
        for (i, o) in m.occlusions.iter().enumerate() {
            if o.agent as usize >= n {
                return Err(ConfigError::new(
                    path,
                    Some(&format!("mocap.occlusions[{i}].agent")),
                    format!("no agent {} (the formation has {n})", o.agent),
                ));
            }
            nonneg(&format!("mocap.occlusions[{i}].start_s"), o.start_s)?;
            nonneg(&format!("mocap.occlusions[{i}].duration_s"), o.duration_s)?;
        }
        for (name, list) in [("stalls", &m.stalls), ("restarts", &m.restarts)] {
            for (i, w) in list.iter().enumerate() {
                nonneg(&format!("mocap.{name}[{i}].start_s"), w.start_s)?;
                nonneg(&format!("mocap.{name}[{i}].duration_s"), w.duration_s)?;
            }
        }

        // [disturbance]
        let d = raw.disturbance;
        if let Some(w) = &d.wind {
            for k in 0..3 {
                finite(path, "disturbance.wind.mean", w.mean[k])?;
            }
            nonneg("disturbance.wind.gust_std", w.gust_std)?;
            pos("disturbance.wind.gust_tau_s", w.gust_tau_s)?;
        }
        if let Some(dw) = &d.downwash {
            nonneg("disturbance.downwash.force_frac", dw.force_frac)?;
            pos("disturbance.downwash.radius_m", dw.radius_m)?;
            pos("disturbance.downwash.depth_m", dw.depth_m)?;
        }
        if vehicle.model == VehicleModel::Kinematic {
            if d.wind.is_some() {
                return err(
                    "disturbance.wind",
                    "is a force: it needs vehicle.model = \"first-order\" or \"quadrotor\"",
                );
            }
            if d.downwash.is_some() {
                return err(
                    "disturbance.downwash",
                    "is a force: it needs vehicle.model = \"first-order\" or \"quadrotor\"",
                );
            }
        }
        finite(path, "disturbance.command_rotation_deg", d.command_rotation_deg)?;
        if let Some(c) = &d.command_scale {
            pos("disturbance.command_scale.min", c.min)?;
            pos("disturbance.command_scale.period_s", c.period_s)?;
            if pos("disturbance.command_scale.max", c.max)? < c.min {
                return err("disturbance.command_scale.max", "must be >= min");
            }
        }
        let tilt = finite(path, "disturbance.frame_tilt_deg", d.frame_tilt_deg)?;
        if !(0.0..90.0).contains(&tilt) {
            return err("disturbance.frame_tilt_deg", "must be in [0, 90) degrees");
        }
        if tilt > 0.0 && sensing.source == SensingSource::Vicon {
            return err(
                "disturbance.frame_tilt_deg",
                "applies to source = \"direct\" only; with the Vicon use frame = \"body\"",
            );
        }
        let command_tilt = finite(path, "disturbance.command_tilt_deg", d.command_tilt_deg)?;
        if !(0.0..180.0).contains(&command_tilt) {
            return err("disturbance.command_tilt_deg", "must be in [0, 180) degrees");
        }
        let disturbance = Disturbance {
            frame_tilt_deg: tilt,
            command_tilt_deg: command_tilt,
            command_axis_limit: opt_pos("disturbance.command_axis_limit", d.command_axis_limit)?,
            wind: d.wind,
            downwash: d.downwash,
            command_rotation_deg: d.command_rotation_deg,
            command_scale: d.command_scale,
        };

        Ok(Scenario {
            path: path.to_path_buf(),
            formation_path,
            formation,
            gains_path,
            duration_s: pos("duration_s", raw.duration_s)?,
            seed: raw.seed,
            start,
            vehicle,
            sensing,
            mocap: m,
            disturbance,
            avoidance,
            clock: Clock {
                mode: raw.clock.mode,
                rate_hz,
                step_timeout_s: pos("clock.step_timeout_s", raw.clock.step_timeout_s)?,
            },
            mission: Mission {
                takeoff_height: nonneg("mission.takeoff_height", raw.mission.takeoff_height)?,
                takeoff_speed: pos("mission.takeoff_speed", raw.mission.takeoff_speed)?,
                land: raw.mission.land,
                land_speed: pos("mission.land_speed", raw.mission.land_speed)?,
                hold_converged_s: hold,
            },
            agent: AgentOptions {
                vertical_term: raw.agent.vertical_term,
                stale_after_s: pos("agent.stale_after_s", raw.agent.stale_after_s)?,
            },
            converged_threshold: threshold,
            faults,
        })
    }
}

/// Check one `[[faults]]` entry: the fields its kind needs, and nothing else.
fn fault(path: &Path, k: usize, f: RawFault, n: usize) -> Result<Fault, ConfigError> {
    let field = |name: &str| format!("faults[{k}].{name}");
    let err = |name: &str, msg: String| ConfigError::new(path, Some(&field(name)), msg);
    let nonneg = |name: &str, v: f64| -> Result<f64, ConfigError> {
        let v = finite(path, &field(name), v)?;
        if v < 0.0 {
            return Err(err(name, format!("must be >= 0, got {v}")));
        }
        Ok(v)
    };
    let positive = |name: &str, v: f64| -> Result<f64, ConfigError> {
        let v = finite(path, &field(name), v)?;
        if v <= 0.0 {
            return Err(err(name, format!("must be positive, got {v}")));
        }
        Ok(v)
    };
    let required = |name: &str, v: Option<f64>| -> Result<f64, ConfigError> {
        v.ok_or_else(|| err(name, format!("is required for kind \"{}\"", f.kind)))
    };
    // Fields a kind does not use are an error, never silently ignored.
    let only = |allowed: &[&str]| -> Result<(), ConfigError> {
        let given = [
            ("agent", f.agent.is_some()),
            ("agents", !f.agents.is_empty()),
            ("restart_after_s", f.restart_after_s.is_some()),
            ("down_s", f.down_s.is_some()),
            ("duration_s", f.duration_s.is_some()),
            ("probability", f.probability.is_some()),
            ("latency_s", f.latency_s.is_some()),
            ("action", f.action.is_some()),
        ];
        for (name, present) in given {
            if present && !allowed.contains(&name) {
                return Err(err(name, format!("is not used by kind \"{}\"", f.kind)));
            }
        }
        Ok(())
    };
    let agent_ok = |name: &str, a: u32| -> Result<u32, ConfigError> {
        if (a as usize) < n {
            Ok(a)
        } else {
            Err(err(
                name,
                format!("agent {a} is not in the formation (ids 0..{n})"),
            ))
        }
    };
    let at_s = nonneg("at_s", f.at_s)?;
    let opt_duration = |v: Option<f64>| -> Result<Option<f64>, ConfigError> {
        v.map(|d| positive("duration_s", d)).transpose()
    };
    Ok(match f.kind.as_str() {
        "kill_agent" => {
            only(&["agent", "restart_after_s"])?;
            let agent = f.agent.ok_or_else(|| err("agent", "is required for kind \"kill_agent\"".into()))?;
            Fault::KillAgent {
                agent: agent_ok("agent", agent)?,
                at_s,
                restart_after_s: f.restart_after_s.map(|r| positive("restart_after_s", r)).transpose()?,
            }
        }
        "restart_router" => {
            only(&["down_s"])?;
            Fault::RestartRouter {
                at_s,
                down_s: positive("down_s", f.down_s.unwrap_or(2.0))?,
            }
        }
        "stall_sensing" => {
            only(&["duration_s"])?;
            Fault::StallSensing {
                at_s,
                duration_s: positive("duration_s", required("duration_s", f.duration_s)?)?,
            }
        }
        "drop_sensing" => {
            only(&["probability", "agents", "duration_s"])?;
            let p = finite(path, &field("probability"), required("probability", f.probability)?)?;
            if !(0.0..=1.0).contains(&p) {
                return Err(err("probability", format!("must be within [0, 1], got {p}")));
            }
            for a in &f.agents {
                agent_ok("agents", *a)?;
            }
            Fault::DropSensing {
                probability: p,
                agents: f.agents.clone(),
                at_s,
                duration_s: opt_duration(f.duration_s)?,
            }
        }
        "delay_sensing" => {
            only(&["latency_s", "duration_s"])?;
            let l = positive("latency_s", required("latency_s", f.latency_s)?)?;
            if l > 10.0 {
                return Err(err("latency_s", format!("must be at most 10 s, got {l}")));
            }
            Fault::DelaySensing {
                latency_s: l,
                at_s,
                duration_s: opt_duration(f.duration_s)?,
            }
        }
        "operator" => {
            only(&["action"])?;
            Fault::Operator {
                action: f
                    .action
                    .ok_or_else(|| err("action", "is required (\"land\" or \"emergency_stop\")".into()))?,
                at_s,
            }
        }
        other => {
            return Err(err(
                "kind",
                format!(
                    "unknown fault kind \"{other}\" (kill_agent, restart_router, stall_sensing, drop_sensing, delay_sensing, operator)"
                ),
            ))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn setup(scenario: &str) -> Result<Scenario, ConfigError> {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("skein-scn-{}-{k}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write(
            &dir,
            "f.toml",
            "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'",
        );
        let p = write(&dir, "s.toml", scenario);
        Scenario::load(&p)
    }

    const BASE: &str = "formation='f.toml'\nduration_s=10\nseed=3\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\n[vehicle]\nmax_speed=0.5\nradius=0.1\n";

    #[test]
    fn minimal_scenario_gets_defaults() {
        let s = setup(BASE).unwrap();
        assert_eq!(s.formation.n(), 4);
        assert_eq!(s.clock.mode, ClockMode::Lockstep);
        assert_eq!(s.sensing.yaw, Yaw::Random);
        assert!(s.agent.vertical_term);
        assert_eq!(s.converged_threshold, 0.01);
        assert!(s.avoidance.enabled);
        assert_eq!(s.avoidance.mode, AvoidanceMode::Cylinder);
        assert_eq!(
            (s.avoidance.radius, s.avoidance.activation, s.avoidance.height),
            (0.45, 0.55, 1.0)
        );
        assert!(s.faults.is_empty());
    }

    #[test]
    fn faults_parse() {
        let text = format!(
            "{BASE}[[faults]]\nkind='kill_agent'\nagent=2\nat_s=20.0\nrestart_after_s=10.0\n\
             [[faults]]\nkind='drop_sensing'\nprobability=0.2\nat_s=0\n\
             [[faults]]\nkind='operator'\naction='emergency_stop'\nat_s=5\n"
        );
        let s = setup(&text).unwrap();
        assert_eq!(
            s.faults,
            vec![
                Fault::KillAgent {
                    agent: 2,
                    at_s: 20.0,
                    restart_after_s: Some(10.0)
                },
                Fault::DropSensing {
                    probability: 0.2,
                    agents: vec![],
                    at_s: 0.0,
                    duration_s: None
                },
                Fault::Operator {
                    action: OperatorFault::EmergencyStop,
                    at_s: 5.0
                },
            ]
        );
        assert!(s.faults[0].is_process_fault() && !s.faults[1].is_process_fault());
    }

    #[test]
    fn errors_name_file_and_field() {
        let cases = [
            (
                BASE.replace("max_speed=0.5", "max_speed='fast'"),
                "vehicle.max_speed",
            ),
            (BASE.replace("max_speed=0.5", "max_speed=-1"), "vehicle.max_speed"),
            (BASE.replace("[2,0,0],", ""), "start.positions"),
            (BASE.replace("duration_s=10", "duration_s=nan"), "duration_s"),
            (BASE.replace("seed=3", "seed=3\nyaw=2"), ""),
            (format!("{BASE}[sensing]\nyaw='north'\n"), "sensing.yaw"),
            (format!("{BASE}[clock]\nmode='fast'\n"), "clock.mode"),
            (
                BASE.replace("radius=0.1", "model='helicopter'\nradius=0.1"),
                "vehicle.model",
            ),
            (BASE.replace("formation='f.toml'", "formation='missing.toml'"), ""),
            (format!("{BASE}[avoidance]\nmode='wall'\n"), "avoidance.mode"),
            (format!("{BASE}[avoidance]\nheight=inf\n"), "avoidance.height"),
            (format!("{BASE}[avoidance]\nradius=0.6\n"), "avoidance.activation"),
            (format!("{BASE}[avoidance]\nenabled='yes'\n"), "avoidance.enabled"),
            (
                format!("{BASE}[[faults]]\nkind='meteor'\nat_s=1\n"),
                "faults[0].kind",
            ),
            (
                format!("{BASE}[[faults]]\nkind='kill_agent'\nat_s=1\n"),
                "faults[0].agent",
            ),
            (
                format!("{BASE}[[faults]]\nkind='kill_agent'\nagent=9\nat_s=1\n"),
                "faults[0].agent",
            ),
            (
                format!("{BASE}[[faults]]\nkind='kill_agent'\nagent=1\nat_s=1\nprobability=0.2\n"),
                "faults[0].probability",
            ),
            (
                format!("{BASE}[[faults]]\nkind='drop_sensing'\nat_s=0\nprobability=1.5\n"),
                "faults[0].probability",
            ),
            (
                format!("{BASE}[[faults]]\nkind='stall_sensing'\nat_s=-1\nduration_s=1\n"),
                "faults[0].at_s",
            ),
            (
                format!("{BASE}[[faults]]\nkind='stall_sensing'\nat_s=1\n"),
                "faults[0].duration_s",
            ),
            (
                format!("{BASE}[[faults]]\nkind='operator'\nat_s=1\naction='dance'\n"),
                "faults[0].action",
            ),
        ];
        for (text, field) in cases {
            let err = setup(&text).expect_err(&text);
            let shown = err.to_string();
            assert!(shown.contains(".toml"), "{shown}");
            if !field.is_empty() {
                assert_eq!(err.field.as_deref(), Some(field), "{shown}");
            }
            assert!(!shown.contains('\n'), "{shown}");
        }
    }
}
