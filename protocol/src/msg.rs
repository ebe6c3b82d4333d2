//! Message bodies. Positions and velocities are metres and metres per second; times are
//! nanoseconds of *mission* time (simulated time in the simulator, wall time on hardware).

use serde::{Deserialize, Serialize};

/// One neighbour's relative position `q_j^i = R_i^T (p_j - p_i)`, expressed in the
/// measuring agent's own frame (z along gravity, arbitrary yaw).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub id: u32,
    pub rel: [f64; 3],
}

/// What agent `agent` can see at one instant. Published by the sensing service on the
/// agent's own sensing key. In lock-step mode `seq` is the world's step number, and the
/// world waits for the command that echoes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensing {
    pub agent: u32,
    pub seq: u64,
    pub stamp_ns: u64,
    pub neighbors: Vec<Measurement>,
    /// What the operator commands, as delivered with this measurement (maneuvers).
    pub directive: Directive,
}

/// The operator's maneuver commands as one agent receives them, with its measurement
/// (docs/MANEUVERS.md). `formation` and `scale` are the same for every agent: what the
/// operator broadcasts. `goal` is a measurement, and only leaders get one: where this
/// agent's point of the commanded formation is, relative to the agent in its own frame,
/// measured the way a neighbour is. Nothing here comes from another agent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Directive {
    /// Which of the pre-designed formations to hold (0: the scenario's own; its gains row
    /// for each was distributed before the flight).
    pub formation: u32,
    /// Factor on every desired distance and vertical offset (1: as designed).
    pub scale: f64,
    /// Leaders only: the goal point's position relative to this agent, in its frame.
    pub goal: Option<[f64; 3]>,
    /// The commanded velocity (m/s) in this agent's frame, added to its command: a
    /// leader's is its goal point's; a follower's, with `[steering] feedforward = "all"`,
    /// the commanded formation's translation. Zero otherwise.
    pub velocity: [f64; 3],
}

impl Default for Directive {
    fn default() -> Self {
        Directive {
            formation: 0,
            scale: 1.0,
            goal: None,
            velocity: [0.0; 3],
        }
    }
}

/// Flags a command carries (bit set).
pub mod cmd_flags {
    /// The agent had no fresh measurement and commands zero velocity.
    pub const STALE: u8 = 1 << 0;
    /// Collision avoidance rotated the command.
    pub const AVOIDING: u8 = 1 << 1;
    /// Collision avoidance stopped the vehicle (rotation would exceed 90 degrees).
    pub const BLOCKED: u8 = 1 << 2;
}

/// A velocity setpoint from agent `agent`, in the agent's own frame (the same frame its
/// measurements were expressed in). `seq` and `stamp_ns` echo the measurement answered.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CmdVel {
    pub agent: u32,
    pub seq: u64,
    pub stamp_ns: u64,
    pub vel: [f64; 3],
    pub flags: u8,
}

/// Operator commands, for the whole swarm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OperatorAction {
    /// Land every vehicle now, then end the mission.
    Land,
    /// Cut every vehicle's velocity to zero at once and land; wins over any agent command.
    EmergencyStop,
    /// Move, turn, scale or reshape the formation now (after any maneuver still running),
    /// as a scripted `[[maneuvers]]` entry would. The sensing side turns it into each
    /// agent's directive; no agent hears it directly (docs/MANEUVERS.md).
    Maneuver(LiveManeuver),
}

/// A maneuver commanded live: `skein move`, `skein turn`, `skein scale`, `skein reshape`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum LiveManeuver {
    /// Move the formation by `by` (world frame, m) at `speed` (m/s).
    Translate { by: [f64; 3], speed: f64 },
    /// Turn it about the vertical through its centroid by `angle_deg` (counter-clockwise
    /// seen from above) at `rate_deg_s`.
    Rotate { angle_deg: f64, rate_deg_s: f64 },
    /// Multiply its size by `factor` at `rate` x the starting size per second.
    Scale { factor: f64, rate: f64 },
    /// Switch to pre-designed formation `formation`: 0 is the scenario's own, 1.. its
    /// reshape targets in order (their gains were designed before the flight).
    Reshape { formation: u32 },
}

impl LiveManeuver {
    pub fn name(&self) -> &'static str {
        match self {
            LiveManeuver::Translate { .. } => "translate",
            LiveManeuver::Rotate { .. } => "rotate",
            LiveManeuver::Scale { .. } => "scale",
            LiveManeuver::Reshape { .. } => "reshape",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatorCmd {
    pub seq: u64,
    pub action: OperatorAction,
}

/// Mission phase of the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Waiting for every agent to come alive.
    Waiting,
    TakeOff,
    /// Agents' commands drive the vehicles.
    Formation,
    Landing,
    Done,
}

impl Phase {
    /// The phase as people read it (progress lines, `skein status`, the live view).
    pub fn name(self) -> &'static str {
        match self {
            Phase::Waiting => "waiting",
            Phase::TakeOff => "take-off",
            Phase::Formation => "formation",
            Phase::Landing => "landing",
            Phase::Done => "done",
        }
    }
}

/// Per-vehicle flags in [`VehicleState`].
pub mod vehicle_flags {
    /// The vehicle's last command is older than the watchdog limit: it hovers.
    pub const NO_COMMAND: u8 = 1 << 0;
    /// On the ground.
    pub const LANDED: u8 = 1 << 1;
    /// Emergency-stopped.
    pub const ESTOP: u8 = 1 << 2;
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    pub id: u32,
    /// World-frame position.
    pub pos: [f64; 3],
    /// World-frame velocity.
    pub vel: [f64; 3],
    pub yaw: f64,
    pub flags: u8,
    /// Flags of the last command applied (see [`cmd_flags`]).
    pub cmd_flags: u8,
}

/// Ground truth, published by the world every step (for observers and tests; agents
/// never subscribe to it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldState {
    pub step: u64,
    pub t_ns: u64,
    pub phase: Phase,
    pub formation_error: f64,
    pub vehicles: Vec<VehicleState>,
    /// `seq` of the last operator command the world took in (0: none yet): how `skein
    /// land`, `skein move`, ... know they were heard.
    pub operator_seq: u64,
    /// `seq` of the last operator command the world refused (0: none): a live maneuver
    /// outside formation flight, or a reshape to a formation without gains.
    pub operator_refused: u64,
    /// Maneuvers started so far, scripted and live, and those whose commanded motion has
    /// ended.
    pub maneuvers_started: u32,
    pub maneuvers_done: u32,
    /// While a maneuver plan runs: the commanded formation, placed where the operator wants
    /// it now (world frame, by agent id), for the live view. Empty otherwise.
    pub commanded: Vec<[f64; 3]>,
}

/// An agent's health counters, published about once a second on its status key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentStatus {
    pub agent: u32,
    /// Measurements accepted and answered.
    pub answered: u64,
    /// Payloads that did not decode (garbage, truncated, oversized, trailing bytes).
    pub dropped_malformed: u64,
    /// Payloads of another protocol version.
    pub dropped_version: u64,
    /// Decoded but invalid: non-finite or huge numbers, unknown/duplicate neighbours,
    /// addressed to another agent.
    pub dropped_invalid: u64,
    /// Out-of-order (older) sequence numbers.
    pub dropped_old: u64,
    /// The latest sequence number received again (a retry): answered with the same command.
    pub repeats: u64,
    /// Zero-velocity commands sent because measurements were stale.
    pub stale_commands: u64,
    /// Commands that collision avoidance turned (flag AVOIDING).
    pub avoiding: u64,
    /// Commands that collision avoidance stopped (flag BLOCKED).
    pub blocked: u64,
    /// How long avoidance has stopped this agent without a break, while its law asks it
    /// to move (s).
    pub blocked_for_s: f64,
    /// Stopped by avoidance in most of the last `[avoidance] gridlock_after_s`.
    pub gridlocked: bool,
}

/// End-of-mission summary (also written as `summary.json` by the world).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub formation: String,
    pub clock: String,
    pub converged: bool,
    /// Formation error at the end of the formation phase (see `skein-sim`'s metrics).
    pub formation_error: f64,
    pub converged_threshold: f64,
    /// Simulated time at which the error first stayed below the threshold, if it did.
    pub time_to_converge_s: Option<f64>,
    /// Smallest distance between two vehicle centres over the whole run.
    pub min_separation_m: f64,
    /// Pairs that came closer than 2 x vehicle radius (counted once per approach).
    pub collisions: u64,
    /// Vehicles that touched the ground while flying.
    pub ground_contacts: u64,
    pub agents: usize,
    pub steps: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Lock-step: steps at which some live agent's command missed the deadline.
    pub late_steps: u64,
    /// World-frame positions at the end of the formation phase, by agent id.
    pub final_positions: Vec<[f64; 3]>,
    /// World-frame positions after landing (equal to `final_positions` if not landing).
    pub landed_positions: Vec<[f64; 3]>,
    /// How the mission ended: "duration", "converged", "operator-land", "emergency-stop".
    pub end_reason: String,
    /// Swarm gridlock (from ground truth) at the end of the formation phase: over the last
    /// `[avoidance] gridlock_after_s`, not converged, no progress (error down by < 2%) and
    /// avoidance acting on some vehicle in most steps (see `skein-sim`'s `gridlock`).
    #[serde(default)]
    pub gridlock: bool,
    /// How many times the swarm entered gridlock during the formation phase.
    #[serde(default)]
    pub gridlock_events: u64,
    /// Scripted faults that were applied (`[[faults]]` in the scenario), in order.
    #[serde(default)]
    pub faults: Vec<String>,
    /// Payloads the world dropped instead of acting on them.
    #[serde(default)]
    pub dropped_commands: DropCounts,
    /// Vehicle model flown ("kinematic", "first-order", "quadrotor").
    #[serde(default)]
    pub model: String,
    /// Largest tilt of any vehicle during formation flight (degrees).
    #[serde(default)]
    pub max_tilt_deg: f64,
    /// `[sensing.imu]`: largest error of any vehicle's gravity estimate during formation
    /// flight (degrees; 0 with a true vertical).
    #[serde(default)]
    pub max_gravity_error_deg: f64,
    /// Times the command watchdog stopped a flying vehicle / vehicles it landed.
    #[serde(default)]
    pub watchdog_hovers: u64,
    #[serde(default)]
    pub watchdog_landings: u64,
    /// The fake Vicon's counters (`sensing.source = "vicon"`).
    #[serde(default)]
    pub mocap: Option<MocapCounters>,
    /// The sensing service's last status (`sensing.source = "vicon"`).
    #[serde(default)]
    pub sensing_service: Option<SensingStatus>,
    /// The mission succeeded: converged, with no collision and no ground contact over the
    /// whole run (take-off, formation and landing). `converged` alone says nothing of
    /// safety (see [`Summary::judged`]).
    #[serde(default)]
    pub success: bool,
    /// How the swarm landed: "ordered" (lowest first, to clear spots), "straight" (all
    /// straight down at once: `mission.landing = "straight"`, or an e-stop), "none".
    #[serde(default)]
    pub landing: String,
    /// Ordered landing: vehicles released while something was still in their way, because
    /// nothing else could move.
    #[serde(default)]
    pub landing_forced: u64,
    /// `[[maneuvers]]`: what each did, in order (empty without maneuvers).
    #[serde(default)]
    pub maneuvers: Vec<ManeuverReport>,
}

/// One maneuver's outcome, judged from ground truth against the commanded formation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ManeuverReport {
    /// "translate", "rotate", "scale" or "reshape".
    pub kind: String,
    /// Mission time it started (s); `None`: it never did.
    pub started_s: Option<f64>,
    /// When the commanded formation stopped moving.
    pub reference_done_s: Option<f64>,
    /// From the start until the formation error was below the threshold with the
    /// commanded formation at rest (s).
    pub settle_s: Option<f64>,
    /// Formation error while the commanded formation moved: median and 99th percentile.
    pub moving_error_p50: Option<f64>,
    pub moving_error_p99: Option<f64>,
    /// Translations: distance from the vehicles' centroid to the commanded path (m).
    pub path_p50: Option<f64>,
    pub path_p99: Option<f64>,
    /// Distance from the vehicles' centroid to the commanded centroid at the same instant.
    pub lag_p50: Option<f64>,
    pub lag_p99: Option<f64>,
}

impl Summary {
    /// Set `success` from the fields it depends on.
    pub fn judged(mut self) -> Summary {
        self.success = self.converged && self.collisions == 0 && self.ground_contacts == 0;
        self
    }
}

/// What a receiver dropped, by class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// Did not decode (garbage, truncated, oversized, trailing bytes).
    pub malformed: u64,
    /// Another protocol version.
    pub version: u64,
    /// Decoded but invalid (non-finite or huge numbers).
    pub invalid: u64,
    /// A command whose body names another agent than its key, or no vehicle of this world.
    pub wrong_agent: u64,
    /// Operator messages that did not decode.
    pub operator: u64,
}

// ---- motion capture ---------------------------------------------------------------------

/// One rigid body in a [`MocapFrame`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MocapBody {
    /// Subject name as set up in the mocap software, e.g. `cf3` (a single-segment subject:
    /// subject name = segment name).
    pub name: String,
    /// Position of the body origin in the mocap world frame (z up), **metres**.
    pub position: [f64; 3],
    /// Body-to-world orientation as a unit quaternion in **(x, y, z, w)** order, scalar
    /// last (Vicon DataStream's `GetSegmentGlobalRotationQuaternion` order).
    pub quaternion: [f64; 4],
    /// The system did not see the body in this frame: `position` and `quaternion` mean
    /// nothing (Vicon reports zeros). A bridge may also leave the body out instead.
    pub occluded: bool,
}

/// One motion-capture frame with every tracked body, as a mocap bridge (Vicon DataStream,
/// OptiTrack NatNet, libmotioncapture) outputs it. The fake Vicon in `skein-world`
/// publishes exactly this, so the sensing service cannot tell it from a real bridge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MocapFrame {
    /// The mocap system's frame number: +1 per camera frame. A gap means frames were lost;
    /// going backwards means the system restarted.
    pub frame_number: u64,
    /// Vendor timestamp of the capture (microseconds, vendor clock; restarts with it).
    pub timestamp_us: u64,
    /// Capture-to-output latency the system reports (like Vicon's `GetLatencyTotal`),
    /// microseconds: the receiver back-dates the frame by this much.
    pub latency_us: u32,
    pub bodies: Vec<MocapBody>,
}

/// The fake Vicon's own counters (what it did to the stream), for tests and summaries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MocapCounters {
    pub frames_captured: u64,
    pub frames_published: u64,
    /// Lost on purpose (`drop_prob`): gaps in frame numbers.
    pub frames_dropped: u64,
    /// Not published because the system was stalled or restarting.
    pub frames_stalled: u64,
    pub restarts: u64,
    /// Body samples reported occluded (or left out).
    pub occluded: u64,
    /// Body samples replaced by an outlier jump.
    pub outliers: u64,
}

// ---- lock-step through the sensing service ---------------------------------------------

/// Lock-step only (world -> sensing service): every mocap frame due at step `step` has
/// been published; produce that step's measurements. The world sends it again (same
/// `step`) when an answer is missing; `resend` then names the agents whose measurement
/// must go out again (empty: all of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimTick {
    pub step: u64,
    /// Mission time of the step (ns).
    pub t_ns: u64,
    /// Frames the world published so far (all steps), so the service can tell it has
    /// received all of them before it measures.
    pub frames_total: u64,
    pub resend: Vec<u32>,
}

/// Lock-step only (sensing service -> world): step `step`'s measurements are out, to
/// these agents (each got one with `seq = step`); the world waits for their commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensingTick {
    pub step: u64,
    pub measured: Vec<u32>,
    /// The service's counters after this step (so the world's summary has them exactly).
    pub status: SensingStatus,
}

/// The sensing service's counters: what it received from the mocap and what it refused to
/// pass on. Published about once a second on `sensing/status` (and with every
/// [`SensingTick`] in lock-step).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SensingStatus {
    pub frames: u64,
    /// Frames missing according to gaps in frame numbers.
    pub frames_missed: u64,
    /// Frame numbers went backwards: the mocap restarted (all tracks reset).
    pub restarts: u64,
    /// Frames whose payload did not decode or validate.
    pub frames_malformed: u64,
    /// Body samples that were occluded or absent.
    pub occluded: u64,
    /// Poses rejected as implausible jumps.
    pub outliers: u64,
    /// Bodies whose names map to no agent (ignored).
    pub unknown_bodies: u64,
    /// Neighbour measurements left out because the neighbour was stale or occluded.
    pub stale_neighbors: u64,
    /// Measurements not sent because the agent's own body was stale or occluded.
    pub stale_agents: u64,
    /// Neighbours left out because they were out of sensing range.
    pub out_of_range: u64,
    /// Neighbours left out by the configured dropout.
    pub dropped_out: u64,
    /// Measurements published.
    pub measurements: u64,
}

// ---- radio bridge (skein-crazyflie) -----------------------------------------------------

/// Where the radio bridge has one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RadioPhase {
    /// On the ground, waiting until every vehicle of its radio is tracked, commanded and
    /// charged (`reason` says what is missing).
    Waiting,
    /// High-level take-off under way.
    TakingOff,
    /// Streaming the agent's commands.
    Flying,
    /// The agent went quiet: the high-level commander holds the vehicle.
    Holding,
    Landing,
    /// On the ground, motors off.
    Landed,
    /// Emergency-stopped.
    Stopped,
}

/// One vehicle in a [`RadioTelemetry`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadioVehicle {
    pub agent: u32,
    pub phase: RadioPhase,
    /// Why it is waiting, landing or stopped (empty otherwise), e.g. `agent-silent`.
    pub reason: String,
    pub link_up: bool,
    /// Battery voltage (`pm.vbat`), if the vehicle reported one.
    pub vbat: Option<f64>,
    pub battery_warning: bool,
    /// The link's ACK success rate (0..1); radio links only.
    pub link_quality: Option<f64>,
    /// Round trip of the link service's echo (ms).
    pub latency_ms: Option<f64>,
    /// The firmware supervisor's state bits (`supervisor.read_bitfield`).
    pub supervisor: Option<u16>,
    /// Velocity setpoints sent.
    pub setpoints: u64,
    /// Agent commands accepted / of them flagged stale (the agent had no measurement).
    pub commands: u64,
    pub stale_commands: u64,
    /// Times the bridge handed the vehicle to the high-level commander.
    pub handovers: u64,
    pub cmd_age_s: Option<f64>,
    pub pose_age_s: Option<f64>,
}

/// The radio bridge's telemetry for one radio, about once a second on
/// [`Keys::radio_telemetry`](crate::Keys::radio_telemetry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadioTelemetry {
    /// The radio's id in the bridge's configuration (`id`, by default its index there).
    pub radio: u32,
    pub vehicles: Vec<RadioVehicle>,
    /// Mocap frames received, and packed-pose broadcasts sent.
    pub mocap_frames: u64,
    pub pose_broadcasts: u64,
    /// Payloads dropped: did not decode / decoded but invalid / command for an agent no
    /// radio of this bridge serves.
    pub dropped_malformed: u64,
    pub dropped_invalid: u64,
    pub unknown_agent: u64,
    /// Packets the radio refused (link down, dongle gone).
    pub radio_errors: u64,
}

/// A radio bridge grounded one of its vehicles for a reason of its own (its envelope, its
/// link, a failed take-off), on [`Keys::radio_grounded`](crate::Keys::radio_grounded):
/// every other bridge process of the swarm lands its vehicles (`swarm-land`), as the
/// sender does with its own other radios.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RadioGrounded {
    /// The sending process's random id: a bridge ignores its own message.
    pub origin: u64,
    pub agent: u32,
    /// Why, as in the telemetry (`agent-silent`, `mocap-lost`, ...).
    pub reason: String,
}

impl crate::codec::Validate for RadioGrounded {
    fn validate(&self) -> Result<(), String> {
        if self.reason.len() > MAX_REASON {
            return Err(format!("reason of {} bytes", self.reason.len()));
        }
        Ok(())
    }
}

/// Most vehicles one radio telemetry message may list, and the longest reason.
pub const MAX_RADIO_VEHICLES: usize = 256;
pub const MAX_REASON: usize = 64;

impl crate::codec::Validate for RadioTelemetry {
    fn validate(&self) -> Result<(), String> {
        if self.vehicles.len() > MAX_RADIO_VEHICLES {
            return Err(format!(
                "{} vehicles exceeds {MAX_RADIO_VEHICLES}",
                self.vehicles.len()
            ));
        }
        for v in &self.vehicles {
            if v.reason.len() > MAX_REASON {
                return Err(format!("reason of {} bytes", v.reason.len()));
            }
            for (name, x) in [
                ("vbat", v.vbat),
                ("link_quality", v.link_quality),
                ("latency_ms", v.latency_ms),
                ("cmd_age_s", v.cmd_age_s),
                ("pose_age_s", v.pose_age_s),
            ] {
                if x.is_some_and(|x| !x.is_finite() || x.abs() > crate::codec::MAX_MAGNITUDE * 1e3) {
                    return Err(format!("vehicle {}: {name} is not a finite number", v.agent));
                }
            }
        }
        Ok(())
    }
}
