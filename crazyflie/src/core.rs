//! The bridge's core for one radio: pure, no I/O. The process feeds it what arrives
//! (agent commands, mocap frames, battery readings, link events, the operator) with the
//! time of arrival, calls [`RadioCore::tick`] at a fixed rate, and sends what it returns.
//!
//! Per vehicle:
//!
//! ```text
//! Waiting --(every vehicle of the radio tracked, commanded, charged)--> TakingOff
//! TakingOff --(take-off time over, at height, every body the mocap sees off the ground)--> Flying <--> Holding
//! any airborne phase --(envelope, operator, link loss)--> Landing --> Landed
//! any phase --(envelope or operator e-stop)--> Stopped
//! ```
//!
//! - Flying: every tick, one `velocity_world` setpoint: the agent's latest command rotated
//!   into the world frame with that vehicle's latest mocap yaw ([`crate::frame`]). The
//!   agent never learns its yaw.
//! - The [`Envelope`] decides hand-over (the agent went quiet: the high-level commander
//!   holds where the vehicle is), landing and e-stop, well before the firmware's own
//!   0.5 s / 2 s watchdog would.
//! - Every mocap frame becomes packed external-pose broadcasts for the radio's vehicles
//!   ([`crate::packets::packed_poses`]): two vehicles per packet, not one unicast each.
//!
//! A command flagged stale (the agent has no measurement and asks for zero velocity) is
//! flown, but it does not count as the agent being there: an agent without sensing is
//! handed over and landed like a silent one.

use crazyflie_link::Packet;
use skein_protocol::{cmd_flags, CmdVel, MocapFrame, RadioPhase, RadioVehicle};

use crate::frame;
use crate::packets::{self, PackedPose};
use crate::preflight::{self, Battery, Inputs, MocapWindow, PreflightLimits};
use crate::safety::{Action, Envelope, Limits, LimitsError, Reason, State};

/// One vehicle a radio serves.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// The agent that commands it.
    pub agent: u32,
    /// Its rigid body's name in the mocap system.
    pub body: String,
    /// Its id in the packed-pose broadcast: the last byte of its radio address.
    pub pose_id: u8,
}

/// Take-off and landing.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    pub takeoff_height: f64,
    pub takeoff_duration_s: f64,
    /// At the end of the take-off time the vehicle must be this close to its height...
    pub takeoff_tolerance_m: f64,
    /// ... within this much more time, or it is landed.
    pub takeoff_timeout_s: f64,
    /// Landing duration = height / this (at least 1 s).
    pub land_speed: f64,
    /// Above this height (mocap z) a vehicle counts as airborne.
    pub airborne_z: f64,
    /// The high-level go-to that holds a handed-over vehicle takes this long.
    pub hold_goto_s: f64,
    /// Take off by itself once every vehicle of the radio is ready.
    pub auto_takeoff: bool,
}

impl Default for Flight {
    fn default() -> Self {
        Flight {
            takeoff_height: 0.7,
            takeoff_duration_s: 2.0,
            takeoff_tolerance_m: 0.1,
            takeoff_timeout_s: 3.0,
            land_speed: 0.3,
            airborne_z: 0.05,
            hold_goto_s: 0.5,
            auto_takeoff: true,
        }
    }
}

/// What the bridge sends to one vehicle. [`Cmd::packets`] gives the exact CRTP bytes;
/// the process sends them through `crazyflie-lib`, which builds the same bytes (checked in
/// `tests/fake_firmware.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cmd {
    /// World-frame velocity (m/s), yaw rate 0.
    Velocity([f32; 3]),
    /// Stop streaming; the high-level commander holds `pos` with heading `yaw` (rad).
    HandOver {
        pos: [f32; 3],
        yaw: f32,
        duration_s: f32,
    },
    TakeOff {
        height: f32,
        duration_s: f32,
    },
    /// Stop streaming (if it was) and land on the spot.
    Land {
        duration_s: f32,
    },
    /// Landed: the high-level commander stops and the motors with it.
    MotorsOff,
    /// The supervisor's emergency stop, to this vehicle only.
    EmergencyStop,
}

/// After a high-level landing's duration, this much more before the motors go off (the
/// planner ends on the floor; the vehicle settles).
pub const LAND_SETTLE_S: f64 = 0.5;

/// How long the last low-level setpoint stays valid after the bridge stops streaming:
/// none, the high-level commander takes over at once.
pub const NOTIFY_REMAIN_VALID_MS: u32 = 0;

impl Cmd {
    pub fn packets(&self) -> Vec<Packet> {
        match *self {
            Cmd::Velocity(v) => vec![packets::velocity_world(v.map(f64::from), 0.0)],
            Cmd::HandOver { pos, yaw, duration_s } => vec![
                packets::notify_setpoint_stop(NOTIFY_REMAIN_VALID_MS),
                packets::hl_go_to(pos, yaw, duration_s),
            ],
            Cmd::TakeOff { height, duration_s } => vec![packets::hl_takeoff(height, duration_s)],
            Cmd::Land { duration_s } => vec![
                packets::notify_setpoint_stop(NOTIFY_REMAIN_VALID_MS),
                packets::hl_land(0.0, duration_s),
            ],
            Cmd::MotorsOff => vec![packets::hl_stop()],
            Cmd::EmergencyStop => vec![packets::emergency_stop_unicast()],
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoreError {
    #[error(transparent)]
    Limits(#[from] LimitsError),
    #[error("agent {0} is listed twice")]
    DuplicateAgent(u32),
    #[error("packed-pose id {0:#04x} is used twice on one radio")]
    DuplicatePoseId(u8),
    #[error("mocap body {0:?} is listed twice (or empty)")]
    BadBody(String),
    #[error("flight setting {0} must be positive and finite")]
    Flight(&'static str),
    #[error("a radio needs at least one vehicle")]
    NoVehicles,
    #[error("[preflight]: {0}")]
    Preflight(String),
}

/// Why a command was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    #[error("agent {0} is not served by this radio")]
    UnknownAgent(u32),
    #[error("command of agent {0} is not finite")]
    NotFinite(u32),
}

#[derive(Debug, Clone, Copy)]
struct Pose {
    pos: [f64; 3],
    yaw: f64,
    t: f64,
}

#[derive(Debug, Clone, Copy)]
struct Latest {
    vel: [f64; 3],
    t: f64,
}

#[derive(Debug, Clone)]
struct Vehicle {
    spec: VehicleSpec,
    phase: RadioPhase,
    since: f64,
    reason: Option<Reason>,
    env: Option<Envelope>,
    pose: Option<Pose>,
    cmd: Option<Latest>,
    last_fresh_cmd: Option<f64>,
    vbat: Option<f64>,
    link_up: bool,
    /// The link went down while landing was due: land again when it is back.
    land_on_reconnect: bool,
    /// The high-level landing's duration: motors off only after it (and on the floor).
    land_s: f64,
    setpoints: u64,
    commands: u64,
    stale_commands: u64,
    handovers: u64,
    /// The link's latest numbers (echo round trip, ACK rate, supervisor bits) and when.
    latency_ms: Option<f64>,
    link_quality: Option<f64>,
    supervisor: Option<u16>,
    stats_t: Option<f64>,
    /// A radio link: it must report its ACK rate before take-off.
    quality_expected: bool,
    /// The bridge sent it a take-off.
    launched: bool,
    /// Since when the mocap has shown it at or below `airborne_z` (None: above).
    low_since: Option<f64>,
}

impl Vehicle {
    fn airborne(&self, flight: &Flight) -> bool {
        self.pose.is_some_and(|p| p.pos[2] > flight.airborne_z)
    }
}

/// What a radio's vehicles need before a take-off, checked every tick while waiting.
/// `preflight`: the vehicle's preflight checks, when the bridge requires them.
fn not_ready(
    v: &Vehicle,
    t: f64,
    limits: &Limits,
    preflight: Option<&[preflight::Check]>,
) -> Option<&'static str> {
    if !v.link_up {
        return Some("link-down");
    }
    let Some(p) = v.pose.filter(|p| t - p.t <= limits.mocap_timeout_s) else {
        return Some("no-mocap");
    };
    if (0..3).any(|k| p.pos[k] < limits.fence_min[k] || p.pos[k] > limits.fence_max[k]) {
        return Some("outside-geofence");
    }
    if let Some(c) = preflight.and_then(preflight::first_failure) {
        return Some(match c.name {
            "mocap-rate" => "preflight-mocap-rate",
            "tracking" => "preflight-tracking",
            "latency" => "preflight-latency",
            "link-quality" => "preflight-link-quality",
            "battery" => "preflight-battery",
            "supervisor" => "preflight-supervisor",
            _ => "preflight",
        });
    }
    if !v.last_fresh_cmd.is_some_and(|c| t - c <= limits.hold_after_s) {
        return Some("no-command");
    }
    match v.vbat {
        None => Some("no-battery-reading"),
        Some(b) if !(b >= limits.battery_warning_v && b <= 4.5) => Some("battery-low"),
        Some(_) => None,
    }
}

/// The core of one radio. Times are seconds on the bridge's monotonic clock.
#[derive(Debug, Clone)]
pub struct RadioCore {
    flight: Flight,
    limits: Limits,
    vehicles: Vec<Vehicle>,
    pub mocap_frames: u64,
    pub pose_broadcasts: u64,
    /// Poses that could not be packed (non-finite, out of range) or had no yaw.
    pub bad_poses: u64,
    /// The latest mocap frame showed every body it tracks above `airborne_z`. Radios (and
    /// their bridges) take off on their own; an agent handed its vehicle while another
    /// vehicle is still on the ground would be pulled down towards it by the formation law,
    /// so a vehicle at height waits for the whole swarm (what the simulated world does by
    /// starting formation flight once all are up).
    swarm_up: bool,
    /// Take off only once every vehicle's preflight checks pass ([`crate::preflight`]).
    preflight: Option<PreflightLimits>,
    /// The recent mocap frames, for the preflight's rate and tracking checks.
    mocap_window: MocapWindow,
}

/// How long a vehicle at take-off height waits for the rest of the swarm to leave the
/// ground before it lands (`TakeOffFailed`).
pub const SWARM_WAIT_S: f64 = 30.0;

impl RadioCore {
    pub fn new(specs: Vec<VehicleSpec>, limits: Limits, flight: Flight) -> Result<RadioCore, CoreError> {
        limits.check()?;
        if specs.is_empty() {
            return Err(CoreError::NoVehicles);
        }
        for (name, x) in [
            ("takeoff_height", flight.takeoff_height),
            ("takeoff_duration_s", flight.takeoff_duration_s),
            ("takeoff_tolerance_m", flight.takeoff_tolerance_m),
            ("takeoff_timeout_s", flight.takeoff_timeout_s),
            ("land_speed", flight.land_speed),
            ("airborne_z", flight.airborne_z),
            ("hold_goto_s", flight.hold_goto_s),
        ] {
            if !(x > 0.0 && x.is_finite()) {
                return Err(CoreError::Flight(name));
            }
        }
        for (i, s) in specs.iter().enumerate() {
            let earlier = &specs[..i];
            if earlier.iter().any(|e| e.agent == s.agent) {
                return Err(CoreError::DuplicateAgent(s.agent));
            }
            if earlier.iter().any(|e| e.pose_id == s.pose_id) {
                return Err(CoreError::DuplicatePoseId(s.pose_id));
            }
            if s.body.is_empty() || earlier.iter().any(|e| e.body == s.body) {
                return Err(CoreError::BadBody(s.body.clone()));
            }
        }
        let vehicles = specs
            .into_iter()
            .map(|spec| Vehicle {
                spec,
                phase: RadioPhase::Waiting,
                since: 0.0,
                reason: None,
                env: None,
                pose: None,
                cmd: None,
                last_fresh_cmd: None,
                vbat: None,
                // Up once the process has connected to the vehicle.
                link_up: false,
                land_on_reconnect: false,
                land_s: 0.0,
                setpoints: 0,
                commands: 0,
                stale_commands: 0,
                handovers: 0,
                latency_ms: None,
                link_quality: None,
                supervisor: None,
                stats_t: None,
                quality_expected: false,
                launched: false,
                low_since: None,
            })
            .collect::<Vec<Vehicle>>();
        let bodies = vehicles.iter().map(|v| v.spec.body.clone()).collect();
        Ok(RadioCore {
            flight,
            limits,
            vehicles,
            mocap_frames: 0,
            pose_broadcasts: 0,
            bad_poses: 0,
            swarm_up: false,
            preflight: None,
            mocap_window: MocapWindow::new(bodies, PreflightLimits::default().window_s),
        })
    }

    /// Take off only once every vehicle's preflight checks pass. `radio_links`: the agents
    /// whose links are Crazyradio links (they must report an ACK rate).
    pub fn require_preflight(&mut self, p: PreflightLimits, radio_links: &[u32]) -> Result<(), CoreError> {
        p.check().map_err(CoreError::Preflight)?;
        self.mocap_window = MocapWindow::new(
            self.vehicles.iter().map(|v| v.spec.body.clone()).collect(),
            p.window_s,
        );
        for v in &mut self.vehicles {
            v.quality_expected = radio_links.contains(&v.spec.agent);
        }
        self.preflight = p.required.then_some(p);
        Ok(())
    }

    /// The link's numbers for `agent`'s vehicle, measured at `t`.
    pub fn on_link_stats(
        &mut self,
        agent: u32,
        latency_ms: Option<f64>,
        link_quality: Option<f64>,
        supervisor: Option<u16>,
        t: f64,
    ) {
        if let Some(v) = self.vehicle(agent) {
            v.latency_ms = latency_ms;
            v.link_quality = link_quality;
            v.supervisor = supervisor;
            v.stats_t = Some(t);
        }
    }

    /// Every vehicle's preflight checks at `t` (whether or not the bridge requires them),
    /// in the order of [`RadioCore::agents`].
    pub fn preflight(&self, t: f64) -> Vec<(u32, Vec<preflight::Check>)> {
        (0..self.vehicles.len())
            .map(|i| (self.vehicles[i].spec.agent, self.preflight_of(i, t)))
            .collect()
    }

    fn preflight_of(&self, i: usize, t: f64) -> Vec<preflight::Check> {
        let v = &self.vehicles[i];
        let p = self.preflight.clone().unwrap_or_default();
        preflight::evaluate(
            &p,
            Battery {
                warning_v: self.limits.battery_warning_v,
                critical_v: self.limits.battery_critical_v,
            },
            &Inputs {
                mocap: self.mocap_window.body(i, t),
                link_up: v.link_up,
                vbat: v.vbat,
                latency_ms: v.latency_ms,
                link_quality: v.link_quality,
                quality_expected: v.quality_expected,
                supervisor: v.supervisor,
                stats_age_s: v.stats_t.map(|s| t - s),
                on_ground: v.phase == RadioPhase::Waiting,
            },
        )
    }

    /// Why vehicle `i` is not ready to take off (`None`: ready).
    fn waiting_reason(&self, i: usize, t: f64) -> Option<&'static str> {
        let checks = self.preflight.as_ref().map(|_| self.preflight_of(i, t));
        not_ready(&self.vehicles[i], t, &self.limits, checks.as_deref())
    }

    pub fn agents(&self) -> Vec<u32> {
        self.vehicles.iter().map(|v| v.spec.agent).collect()
    }

    pub fn serves(&self, agent: u32) -> bool {
        self.vehicles.iter().any(|v| v.spec.agent == agent)
    }

    fn vehicle(&mut self, agent: u32) -> Option<&mut Vehicle> {
        self.vehicles.iter_mut().find(|v| v.spec.agent == agent)
    }

    pub fn phase(&self, agent: u32) -> Option<RadioPhase> {
        self.vehicles
            .iter()
            .find(|v| v.spec.agent == agent)
            .map(|v| v.phase)
    }

    /// Every vehicle is on the ground (landed, stopped, or never took off).
    pub fn all_down(&self) -> bool {
        self.vehicles.iter().all(|v| {
            matches!(
                v.phase,
                RadioPhase::Waiting | RadioPhase::Landed | RadioPhase::Stopped
            )
        })
    }

    /// An agent's command arrived at `t`.
    pub fn on_command(&mut self, c: &CmdVel, t: f64) -> Result<(), CommandError> {
        let v = self.vehicle(c.agent).ok_or(CommandError::UnknownAgent(c.agent))?;
        if !c.vel.iter().all(|x| x.is_finite()) {
            return Err(CommandError::NotFinite(c.agent));
        }
        let stale = c.flags & cmd_flags::STALE != 0;
        v.cmd = Some(Latest { vel: c.vel, t });
        v.commands += 1;
        if stale {
            v.stale_commands += 1;
        } else {
            v.last_fresh_cmd = Some(t);
            if let Some(e) = &mut v.env {
                // While the high-level commander takes off, the bridge feeds the watchdog
                // itself (see `tick`); afterwards only the agent does.
                if v.phase != RadioPhase::TakingOff {
                    e.command(t);
                }
            }
        }
        Ok(())
    }

    /// A mocap frame arrived at `t`: update this radio's vehicles and return the packed
    /// external-pose broadcasts for them (bodies of other radios are not ours to send).
    pub fn on_mocap(&mut self, f: &MocapFrame, t: f64) -> Vec<Packet> {
        self.mocap_frames += 1;
        self.mocap_window.push(f, t);
        let ground = self.flight.airborne_z;
        self.swarm_up = f
            .bodies
            .iter()
            .filter(|b| !b.occluded)
            .all(|b| b.position[2].is_finite() && b.position[2] > ground);
        let mut poses = Vec::with_capacity(self.vehicles.len());
        for v in &mut self.vehicles {
            let Some(b) = f.bodies.iter().find(|b| b.name == v.spec.body) else {
                continue;
            };
            if b.occluded {
                continue;
            }
            let Some(yaw) = frame::yaw_of(b.quaternion).filter(|_| b.position.iter().all(|x| x.is_finite()))
            else {
                self.bad_poses += 1;
                continue;
            };
            v.pose = Some(Pose {
                pos: b.position,
                yaw,
                t,
            });
            if b.position[2] > ground {
                v.low_since = None;
            } else if v.low_since.is_none() {
                v.low_since = Some(t);
            }
            if let Some(e) = &mut v.env {
                e.pose(t, b.position);
            }
            poses.push(PackedPose {
                id: v.spec.pose_id,
                pos_m: b.position,
                quat_xyzw: b.quaternion,
            });
        }
        let (packets, errors) = packets::packed_poses(&poses);
        self.bad_poses += errors.len() as u64;
        self.pose_broadcasts += packets.len() as u64;
        packets
    }

    /// A battery reading (`pm.vbat`, V).
    pub fn on_battery(&mut self, agent: u32, vbat: f64, t: f64) {
        if let Some(v) = self.vehicle(agent) {
            v.vbat = Some(vbat);
            if let Some(e) = &mut v.env {
                e.battery(t, vbat);
            }
        }
    }

    /// The link to `agent`'s vehicle went down. Nothing can reach it now; an airborne
    /// vehicle is marked for landing, sent as soon as the link is back (meanwhile the
    /// firmware's own watchdog is all there is).
    pub fn link_down(&mut self, agent: u32, t: f64) {
        let Some(v) = self.vehicle(agent) else { return };
        v.link_up = false;
        if matches!(
            v.phase,
            RadioPhase::TakingOff | RadioPhase::Flying | RadioPhase::Holding | RadioPhase::Landing
        ) {
            if let Some(e) = &mut v.env {
                e.land_now(Reason::LinkLost);
            }
            if v.phase != RadioPhase::Landing {
                v.reason = Some(Reason::LinkLost);
            }
            v.phase = RadioPhase::Landing;
            v.since = t;
            v.land_on_reconnect = true;
        }
    }

    /// The link is back: land a vehicle whose landing could not be sent.
    pub fn link_up(&mut self, agent: u32, _t: f64) -> Vec<(u32, Cmd)> {
        let flight = self.flight.clone();
        let Some(v) = self.vehicle(agent) else {
            return Vec::new();
        };
        v.link_up = true;
        if std::mem::take(&mut v.land_on_reconnect) && v.phase == RadioPhase::Landing {
            return vec![(agent, land_cmd(v, &flight))];
        }
        Vec::new()
    }

    /// The operator's e-stop: every vehicle, latched. Also returns the broadcast e-stop,
    /// which reaches a vehicle even when its own link is down.
    pub fn estop_all(&mut self, t: f64) -> (Vec<(u32, Cmd)>, Packet) {
        let mut out = Vec::new();
        for v in &mut self.vehicles {
            if v.phase == RadioPhase::Stopped {
                continue;
            }
            if let Some(e) = &mut v.env {
                e.estop();
            }
            v.phase = RadioPhase::Stopped;
            v.reason = Some(Reason::Operator);
            v.since = t;
            out.push((v.spec.agent, Cmd::EmergencyStop));
        }
        (out, packets::emergency_stop_broadcast())
    }

    /// Land every airborne vehicle (the operator, or the bridge shutting down); vehicles
    /// still waiting will not take off any more.
    pub fn land_all(&mut self, t: f64) -> Vec<(u32, Cmd)> {
        self.land_all_because(t, Reason::OperatorLand)
    }

    /// A vehicle that took off and is now landing, landed or stopped for a reason of its
    /// own (its envelope, its link, a failed take-off), not because the operator or the
    /// swarm rule grounded everyone: `(agent, reason)`. The swarm-level rule lands every
    /// other vehicle then ([`RadioCore::land_all_because`] with [`Reason::SwarmLand`]).
    pub fn left_formation(&self) -> Option<(u32, Reason)> {
        self.vehicles.iter().find_map(|v| {
            let grounded = matches!(
                v.phase,
                RadioPhase::Landing | RadioPhase::Landed | RadioPhase::Stopped
            );
            match v.reason {
                Some(r)
                    if v.launched
                        && grounded
                        && !matches!(r, Reason::Operator | Reason::OperatorLand | Reason::SwarmLand) =>
                {
                    Some((v.spec.agent, r))
                }
                _ => None,
            }
        })
    }

    /// [`RadioCore::land_all`], naming `reason`.
    pub fn land_all_because(&mut self, t: f64, reason: Reason) -> Vec<(u32, Cmd)> {
        let flight = self.flight.clone();
        let mut out = Vec::new();
        for v in &mut self.vehicles {
            match v.phase {
                RadioPhase::Waiting => {
                    v.phase = RadioPhase::Landed;
                    v.reason = Some(reason);
                }
                RadioPhase::TakingOff | RadioPhase::Flying | RadioPhase::Holding => {
                    if let Some(e) = &mut v.env {
                        e.land_now(reason);
                    }
                    v.phase = RadioPhase::Landing;
                    v.reason = Some(reason);
                    v.since = t;
                    out.push((v.spec.agent, land_cmd(v, &flight)));
                }
                _ => {}
            }
        }
        out
    }

    /// One tick at `t`: what goes on the radio now.
    pub fn tick(&mut self, t: f64) -> Vec<(u32, Cmd)> {
        let mut out = Vec::new();
        let flight = self.flight.clone();
        let all_waiting = self.vehicles.iter().all(|v| v.phase == RadioPhase::Waiting);
        if all_waiting
            && flight.auto_takeoff
            && (0..self.vehicles.len()).all(|i| self.waiting_reason(i, t).is_none())
        {
            for v in &mut self.vehicles {
                // The envelope starts now; the watchdog clock is the bridge's during take-off.
                v.env = Some(
                    Envelope::new(self.limits.clone(), t).expect("limits were checked in RadioCore::new"),
                );
                if let (Some(e), Some(b)) = (&mut v.env, v.vbat) {
                    e.battery(t, b);
                }
                v.phase = RadioPhase::TakingOff;
                v.since = t;
                v.launched = true;
                out.push((
                    v.spec.agent,
                    Cmd::TakeOff {
                        height: flight.takeoff_height as f32,
                        duration_s: flight.takeoff_duration_s as f32,
                    },
                ));
            }
            return out;
        }
        let swarm_up = self.swarm_up;
        for v in &mut self.vehicles {
            let airborne = v.airborne(&flight);
            let agent = v.spec.agent;
            match v.phase {
                RadioPhase::Waiting | RadioPhase::Landed | RadioPhase::Stopped => {}
                RadioPhase::TakingOff => {
                    let Some(e) = &mut v.env else { continue };
                    e.command(t);
                    match e.tick(t, airborne) {
                        Action::Land(r) => land(v, r, t, &flight, &mut out),
                        Action::EmergencyStop(r) => stop(v, r, t, &mut out),
                        _ => {
                            let elapsed = t - v.since;
                            let at_height = v.pose.is_some_and(|p| {
                                (p.pos[2] - flight.takeoff_height).abs() <= flight.takeoff_tolerance_m
                            });
                            if elapsed >= flight.takeoff_duration_s && at_height && swarm_up {
                                // Handed to the agent: from now on its commands feed the
                                // watchdog, starting with a clean clock.
                                let mut fresh =
                                    Envelope::new(self.limits.clone(), t).expect("limits checked");
                                if let Some(p) = v.pose {
                                    fresh.pose(p.t, p.pos);
                                }
                                if let Some(b) = v.vbat {
                                    fresh.battery(t, b);
                                }
                                v.env = Some(fresh);
                                v.phase = RadioPhase::Flying;
                                v.since = t;
                                if let Some(c) = stream(v) {
                                    out.push((agent, c));
                                }
                            } else if (!at_height
                                && elapsed > flight.takeoff_duration_s + flight.takeoff_timeout_s)
                                || elapsed > flight.takeoff_duration_s + SWARM_WAIT_S
                            {
                                // Did not reach its height, or the swarm never got off the
                                // ground: land rather than hover on.
                                land(v, Reason::TakeOffFailed, t, &flight, &mut out);
                            }
                        }
                    }
                }
                RadioPhase::Flying | RadioPhase::Holding => {
                    let Some(e) = &mut v.env else { continue };
                    match e.tick(t, airborne) {
                        Action::Stream => {
                            v.phase = RadioPhase::Flying;
                            if let Some(c) = stream(v) {
                                out.push((agent, c));
                            }
                        }
                        Action::HandOver => {
                            v.phase = RadioPhase::Holding;
                            v.handovers += 1;
                            v.since = t;
                            if let Some(p) = v.pose {
                                out.push((
                                    agent,
                                    Cmd::HandOver {
                                        pos: p.pos.map(|x| x as f32),
                                        yaw: p.yaw as f32,
                                        duration_s: flight.hold_goto_s as f32,
                                    },
                                ));
                            }
                        }
                        Action::Land(r) => land(v, r, t, &flight, &mut out),
                        Action::EmergencyStop(r) => stop(v, r, t, &mut out),
                        Action::None => {}
                    }
                }
                RadioPhase::Landing => {
                    if let Some(e) = &mut v.env {
                        if let Action::EmergencyStop(r) = e.tick(t, airborne) {
                            stop(v, r, t, &mut out);
                            continue;
                        }
                    }
                    // Down on the floor (by mocap) once the landing had its time: motors
                    // off. (Earlier, a vehicle a few centimetres up would drop.) Down means
                    // at or below `airborne_z` for LAND_SETTLE_S: a vehicle that lags its
                    // landing plan crosses that height still descending. A lost link
                    // cannot take it.
                    let settled = v.low_since.is_some_and(|s| t - s >= LAND_SETTLE_S);
                    if v.link_up
                        && !airborne
                        && settled
                        && v.pose.is_some()
                        && t - v.since >= v.land_s + LAND_SETTLE_S
                    {
                        v.phase = RadioPhase::Landed;
                        v.since = t;
                        out.push((agent, Cmd::MotorsOff));
                    }
                }
            }
        }
        out
    }

    /// Telemetry as far as the core knows it (the process adds the link's numbers).
    pub fn report(&self, t: f64) -> Vec<RadioVehicle> {
        self.vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let reason = match v.phase {
                    RadioPhase::Waiting => self.waiting_reason(i, t).unwrap_or("").to_owned(),
                    _ => v.reason.map(|r| r.name().to_owned()).unwrap_or_default(),
                };
                RadioVehicle {
                    agent: v.spec.agent,
                    phase: v.phase,
                    reason,
                    link_up: v.link_up,
                    vbat: v.vbat.filter(|b| b.is_finite()),
                    battery_warning: v.vbat.is_some_and(|b| b < self.limits.battery_warning_v),
                    link_quality: None,
                    latency_ms: None,
                    supervisor: None,
                    setpoints: v.setpoints,
                    commands: v.commands,
                    stale_commands: v.stale_commands,
                    handovers: v.handovers,
                    cmd_age_s: v.cmd.map(|c| t - c.t),
                    pose_age_s: v.pose.map(|p| t - p.t),
                }
            })
            .collect()
    }
}

/// The setpoint for the agent's latest command, rotated with the vehicle's latest yaw.
fn stream(v: &mut Vehicle) -> Option<Cmd> {
    let (c, p) = (v.cmd?, v.pose?);
    let w = frame::agent_to_world(c.vel, p.yaw)?;
    v.setpoints += 1;
    Some(Cmd::Velocity(w.map(|x| x as f32)))
}

fn land_cmd(v: &mut Vehicle, flight: &Flight) -> Cmd {
    let z = v.pose.map_or(flight.takeoff_height, |p| p.pos[2].max(0.0));
    v.land_s = (z / flight.land_speed).max(1.0);
    Cmd::Land {
        duration_s: v.land_s as f32,
    }
}

fn land(v: &mut Vehicle, r: Reason, t: f64, flight: &Flight, out: &mut Vec<(u32, Cmd)>) {
    if let Some(e) = &mut v.env {
        e.land_now(r);
    }
    v.phase = RadioPhase::Landing;
    v.reason = Some(r);
    v.since = t;
    out.push((v.spec.agent, land_cmd(v, flight)));
}

fn stop(v: &mut Vehicle, r: Reason, t: f64, out: &mut Vec<(u32, Cmd)>) {
    v.phase = RadioPhase::Stopped;
    v.reason = Some(r);
    v.since = t;
    out.push((v.spec.agent, Cmd::EmergencyStop));
}

/// The envelope's view, for tests and logs.
pub fn envelope_state(core: &RadioCore, agent: u32) -> Option<State> {
    core.vehicles
        .iter()
        .find(|v| v.spec.agent == agent)
        .and_then(|v| v.env.as_ref().map(|e| e.state()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::MocapBody;
    use std::f64::consts::FRAC_PI_2;

    fn bytes(p: &Packet) -> Vec<u8> {
        p.clone().into()
    }

    fn specs(n: u32) -> Vec<VehicleSpec> {
        (0..n)
            .map(|i| VehicleSpec {
                agent: i,
                body: format!("cf{}", i + 1),
                pose_id: 0xE1 + i as u8,
            })
            .collect()
    }

    fn yaw_q(yaw: f64) -> [f64; 4] {
        [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
    }

    /// Vehicle i at x = 0.5 i, height z, heading `yaws[i]`.
    fn frame_at(n: usize, z: f64, yaws: &[f64]) -> MocapFrame {
        MocapFrame {
            frame_number: 0,
            timestamp_us: 0,
            latency_us: 0,
            bodies: (0..n)
                .map(|i| MocapBody {
                    name: format!("cf{}", i + 1),
                    position: [0.5 * i as f64, 0.0, z],
                    quaternion: yaw_q(yaws[i]),
                    occluded: false,
                })
                .collect(),
        }
    }

    fn cmd(agent: u32, vel: [f64; 3], flags: u8) -> CmdVel {
        CmdVel {
            agent,
            seq: 1,
            stamp_ns: 0,
            vel,
            flags,
        }
    }

    struct Sim {
        core: RadioCore,
        n: usize,
        yaws: Vec<f64>,
        z: f64,
        t: f64,
    }

    impl Sim {
        fn new(n: u32) -> Sim {
            let mut core = RadioCore::new(specs(n), Limits::default(), Flight::default()).unwrap();
            for i in 0..n {
                core.on_battery(i, 4.1, 0.0);
                assert!(core.link_up(i, 0.0).is_empty());
            }
            Sim {
                core,
                n: n as usize,
                yaws: (0..n).map(|i| 0.3 * i as f64).collect(),
                z: 0.0,
                t: 0.0,
            }
        }

        /// One 10 ms step: mocap for everyone, commands from `talking` agents, a tick.
        fn step(&mut self, talking: &[u32], vel: [f64; 3]) -> Vec<(u32, Cmd)> {
            self.t = ((self.t * 100.0).round() + 1.0) / 100.0;
            let f = frame_at(self.n, self.z, &self.yaws);
            self.core.on_mocap(&f, self.t);
            for &a in talking {
                self.core.on_command(&cmd(a, vel, 0), self.t).unwrap();
            }
            self.core.tick(self.t)
        }

        fn all(&self) -> Vec<u32> {
            (0..self.n as u32).collect()
        }

        /// Through take-off to formation flight (the vehicles climb to 0.7 m at once).
        fn airborne(&mut self) {
            let all = self.all();
            let out = self.step(&all, [0.0; 3]);
            assert_eq!(out.len(), self.n, "take-off for all: {out:?}");
            self.z = 0.7;
            while self.core.phase(0) != Some(RadioPhase::Flying) {
                self.step(&all, [0.0; 3]);
                assert!(self.t < 3.0, "never handed to the agents");
            }
        }
    }

    #[test]
    fn a_vehicle_grounded_by_its_envelope_is_named_for_the_swarm_rule_which_lands_the_rest() {
        let mut s = Sim::new(3);
        s.airborne();
        assert_eq!(s.core.left_formation(), None);
        // Agent 2 goes quiet: held, then landed by its envelope.
        while s.core.phase(2) != Some(RadioPhase::Landing) {
            s.step(&[0, 1], [0.0; 3]);
            assert!(s.t < 10.0);
        }
        assert_eq!(s.core.left_formation(), Some((2, Reason::AgentSilent)));
        let out = s.core.land_all_because(s.t, Reason::SwarmLand);
        let landed: Vec<u32> = out.iter().map(|(a, _)| *a).collect();
        assert_eq!(landed, [0, 1], "the others, once each: {out:?}");
        assert!(out.iter().all(|(_, c)| matches!(c, Cmd::Land { .. })));
        let r = s.core.report(s.t);
        assert_eq!(
            (r[0].reason.as_str(), r[1].reason.as_str()),
            ("swarm-land", "swarm-land")
        );
        assert_eq!(r[2].reason, "agent-silent");
        assert!(s
            .step(&[0, 1], [0.1, 0.0, 0.0])
            .iter()
            .all(|(_, c)| !matches!(c, Cmd::Velocity(_))));
        // The operator's landing or e-stop is no vehicle leaving on its own.
        let mut s = Sim::new(2);
        s.airborne();
        s.core.land_all(s.t);
        assert_eq!(s.core.left_formation(), None);
        let mut s = Sim::new(2);
        s.airborne();
        s.core.estop_all(s.t);
        assert_eq!(s.core.left_formation(), None);
        // A radio that never took off has nobody leaving.
        let s = Sim::new(2);
        assert_eq!(s.core.left_formation(), None);
    }

    #[test]
    fn with_preflight_required_take_off_waits_until_every_check_passes() {
        let mut core = RadioCore::new(specs(2), Limits::default(), Flight::default()).unwrap();
        core.require_preflight(PreflightLimits::default(), &[]).unwrap();
        for i in 0..2 {
            core.on_battery(i, 4.1, 0.0);
            assert!(core.link_up(i, 0.0).is_empty());
        }
        let mut n = 0u64;
        // Everything the bridge always wanted (link, mocap, commands, battery), but the
        // mocap at 50 Hz and no link numbers yet: no take-off, and the reason says why.
        let mut run = |core: &mut RadioCore, secs: f64, every: u64, stats: bool| {
            let mut out = Vec::new();
            let mut t = 0.0;
            for _ in 0..(secs * 100.0) as usize {
                n += 1;
                t = n as f64 / 100.0;
                if n.is_multiple_of(every) {
                    let mut f = frame_at(2, 0.0, &[0.0, 0.3]);
                    f.timestamp_us = n * 10_000;
                    core.on_mocap(&f, t);
                }
                for a in 0..2 {
                    core.on_command(&cmd(a, [0.0; 3], 0), t).unwrap();
                    if stats && n.is_multiple_of(100) {
                        core.on_link_stats(a, Some(1.0), None, Some(crate::preflight::SUP_CAN_FLY), t);
                    }
                }
                out.extend(core.tick(t));
            }
            (out, t)
        };
        let (out, t1) = run(&mut core, 2.0, 2, false);
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(core.report(t1)[0].reason, "preflight-mocap-rate");
        let (out, t2) = run(&mut core, 2.0, 2, true);
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(core.report(t2)[1].reason, "preflight-mocap-rate");
        let checks = core.preflight(t2);
        assert!(checks[0]
            .1
            .iter()
            .all(|c| c.name == "mocap-rate" || c.verdict != crate::preflight::Verdict::Fail));
        // 100 Hz: the checks pass once the window has filled, then the take-off.
        let (out, _) = run(&mut core, 2.0, 1, true);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(out.iter().all(|(_, c)| matches!(c, Cmd::TakeOff { .. })));
        // Without `required` the same radio would have taken off at once (the old rule).
        let mut free = RadioCore::new(specs(1), Limits::default(), Flight::default()).unwrap();
        free.require_preflight(
            PreflightLimits {
                required: false,
                ..PreflightLimits::default()
            },
            &[],
        )
        .unwrap();
        free.on_battery(0, 4.1, 0.0);
        free.link_up(0, 0.0);
        free.on_mocap(&frame_at(1, 0.0, &[0.0]), 0.01);
        free.on_command(&cmd(0, [0.0; 3], 0), 0.01).unwrap();
        assert_eq!(free.tick(0.01).len(), 1);
    }

    #[test]
    fn preflight_fails_name_the_check_for_battery_supervisor_and_a_missing_body() {
        let mut core = RadioCore::new(specs(3), Limits::default(), Flight::default()).unwrap();
        core.require_preflight(PreflightLimits::default(), &[1]).unwrap();
        for i in 0..3 {
            core.link_up(i, 0.0);
        }
        core.on_battery(0, 3.75, 0.0);
        core.on_battery(1, 4.1, 0.0);
        core.on_battery(2, 4.1, 0.0);
        let mut t = 0.0;
        for k in 1..=200u64 {
            t = k as f64 / 100.0;
            // cf3 is never in the frames.
            let mut f = frame_at(2, 0.0, &[0.0, 0.3]);
            f.timestamp_us = k * 10_000;
            core.on_mocap(&f, t);
            if k.is_multiple_of(100) {
                core.on_link_stats(0, Some(1.0), None, Some(crate::preflight::SUP_CAN_FLY), t);
                // Agent 1's radio link reports no ACK statistics, and it is locked.
                core.on_link_stats(1, Some(1.0), None, Some(crate::preflight::SUP_IS_LOCKED), t);
                core.on_link_stats(2, Some(1.0), None, Some(crate::preflight::SUP_CAN_FLY), t);
            }
            for a in 0..3 {
                core.on_command(&cmd(a, [0.0; 3], 0), t).unwrap();
            }
            assert!(core.tick(t).is_empty());
        }
        let r = core.report(t);
        assert_eq!(r[0].reason, "preflight-battery");
        assert_eq!(r[1].reason, "preflight-link-quality");
        assert_eq!(r[2].reason, "no-mocap", "the envelope's own rule comes first");
        let c = core.preflight(t);
        let fails = |i: usize| -> Vec<&str> {
            c[i].1
                .iter()
                .filter(|c| c.verdict == crate::preflight::Verdict::Fail)
                .map(|c| c.name)
                .collect()
        };
        assert_eq!(fails(0), ["battery"]);
        assert_eq!(fails(1), ["link-quality", "supervisor"]);
        assert_eq!(fails(2), ["mocap-rate", "tracking"]);
    }

    #[test]
    fn a_fresh_command_becomes_one_setpoint_rotated_by_that_vehicles_mocap_yaw() {
        let mut s = Sim::new(2);
        s.yaws = vec![FRAC_PI_2, -0.7];
        s.airborne();
        let out = s.step(&[0, 1], [0.3, 0.0, 0.1]);
        assert_eq!(out.len(), 2, "one setpoint per vehicle per tick: {out:?}");
        // Facing world +y, agent x is world y.
        let Cmd::Velocity(v0) = out[0].1 else {
            panic!("{out:?}")
        };
        assert!(
            v0[0].abs() < 1e-7 && (v0[1] - 0.3).abs() < 1e-7 && v0[2] == 0.1,
            "{v0:?}"
        );
        // The exact bytes: port 7 channel 0, type 8, the rotated f32s, yaw rate 0.
        let w = frame::agent_to_world([0.3, 0.0, 0.1], -0.7).unwrap();
        let mut want = vec![0x70, 0x08];
        for c in [w[0] as f32, w[1] as f32, w[2] as f32, 0.0] {
            want.extend_from_slice(&c.to_le_bytes());
        }
        let pk = out[1].1.packets();
        assert_eq!(pk.len(), 1);
        assert_eq!(bytes(&pk[0]), want);
    }

    #[test]
    fn take_off_waits_for_every_vehicle_of_the_radio_then_uses_the_high_level_commander() {
        let mut core = RadioCore::new(specs(2), Limits::default(), Flight::default()).unwrap();
        core.on_mocap(&frame_at(2, 0.0, &[0.0, 0.0]), 0.01);
        assert!(core.tick(0.01).is_empty());
        assert_eq!(core.report(0.01)[0].reason, "link-down", "not connected yet");
        core.link_up(0, 0.01);
        core.link_up(1, 0.01);
        core.on_command(&cmd(0, [0.0; 3], 0), 0.01).unwrap();
        core.on_command(&cmd(1, [0.0; 3], 0), 0.01).unwrap();
        core.on_battery(0, 4.0, 0.01);
        assert!(core.tick(0.01).is_empty(), "vehicle 1 has no battery reading");
        assert_eq!(core.report(0.01)[1].reason, "no-battery-reading");
        core.on_battery(1, 3.75, 0.01);
        assert!(core.tick(0.01).is_empty(), "below the 3.8 V warning: no take-off");
        assert_eq!(core.report(0.01)[1].reason, "battery-low");
        core.on_battery(1, 3.9, 0.02);
        // A stale-flagged command is no proof the agent measures: still waiting.
        core.on_command(&cmd(1, [0.0; 3], cmd_flags::STALE), 0.3).unwrap();
        core.on_command(&cmd(0, [0.0; 3], 0), 0.3).unwrap();
        core.on_mocap(&frame_at(2, 0.0, &[0.0, 0.0]), 0.3);
        assert!(core.tick(0.3).is_empty());
        assert_eq!(core.report(0.3)[1].reason, "no-command");
        core.on_command(&cmd(1, [0.0; 3], 0), 0.31).unwrap();
        let out = core.tick(0.31);
        assert_eq!(out.len(), 2);
        for (_, c) in &out {
            let pk = c.packets();
            assert_eq!(bytes(&pk[0]), bytes(&packets::hl_takeoff(0.7, 2.0)));
        }
        assert_eq!(core.phase(1), Some(RadioPhase::TakingOff));
    }

    #[test]
    fn vehicles_at_height_wait_for_every_body_the_mocap_sees_before_the_hand_over() {
        // Two vehicles on this radio; the mocap also sees cf3, another radio's vehicle.
        let mut core = RadioCore::new(specs(2), Limits::default(), Flight::default()).unwrap();
        for i in 0..2 {
            core.on_battery(i, 4.1, 0.0);
            assert!(core.link_up(i, 0.0).is_empty());
        }
        let frame = |ours: f64, theirs: f64| {
            let mut f = frame_at(3, ours, &[0.0; 3]);
            f.bodies[2].position[2] = theirs;
            f
        };
        let mut t = 0.0;
        let step = |core: &mut RadioCore, f: &MocapFrame, t: &mut f64| {
            *t += 0.01;
            core.on_mocap(f, *t);
            for a in 0..2 {
                core.on_command(&cmd(a, [0.0; 3], 0), *t).unwrap();
            }
            core.tick(*t)
        };
        assert_eq!(step(&mut core, &frame(0.0, 0.0), &mut t).len(), 2, "take-off");
        // Ours at height for 10 s while cf3 is still on the ground: no hand-over, no landing.
        while t < 10.0 {
            step(&mut core, &frame(0.7, 0.0), &mut t);
            assert_eq!(core.phase(0), Some(RadioPhase::TakingOff), "at {t}");
        }
        // cf3 takes off: the hand-over follows at once.
        step(&mut core, &frame(0.7, 0.7), &mut t);
        assert_eq!(core.phase(0), Some(RadioPhase::Flying));
        assert_eq!(core.phase(1), Some(RadioPhase::Flying));
    }

    #[test]
    fn a_swarm_that_never_gets_off_the_ground_is_landed() {
        let mut core = RadioCore::new(specs(1), Limits::default(), Flight::default()).unwrap();
        core.on_battery(0, 4.1, 0.0);
        assert!(core.link_up(0, 0.0).is_empty());
        let mut f = frame_at(2, 0.0, &[0.0; 2]);
        let mut t = 0.0;
        let mut landed_at = None;
        while t < 40.0 && landed_at.is_none() {
            t += 0.01;
            core.on_mocap(&f, t);
            core.on_command(&cmd(0, [0.0; 3], 0), t).unwrap();
            core.tick(t);
            f.bodies[0].position[2] = 0.7;
            if core.phase(0) == Some(RadioPhase::Landing) {
                landed_at = Some(t);
            }
        }
        let at = landed_at.expect("landed");
        assert!(at > SWARM_WAIT_S && at < SWARM_WAIT_S + 3.0, "landed at {at}");
    }

    #[test]
    fn a_silent_agent_is_handed_over_before_half_a_second_and_landed_before_two() {
        let mut s = Sim::new(2);
        s.airborne();
        let t0 = s.t;
        let mut handover = None;
        let mut landed = None;
        while s.t < t0 + 3.0 {
            // Agent 1 goes on; agent 0 is silent from t0.
            for (a, c) in s.step(&[1], [0.1, 0.0, 0.0]) {
                if a != 0 {
                    continue;
                }
                match c {
                    Cmd::Velocity(_) => assert!(handover.is_none(), "streamed after the hand-over"),
                    Cmd::HandOver { pos, yaw, .. } => {
                        handover = Some(s.t);
                        let pk = c.packets();
                        assert_eq!(
                            bytes(&pk[0]),
                            vec![0x71, 0x00, 0, 0, 0, 0],
                            "notify stop, valid 0 ms"
                        );
                        assert_eq!(bytes(&pk[1]), bytes(&packets::hl_go_to(pos, yaw, 0.5)));
                        assert_eq!(pos, [0.0, 0.0, 0.7]);
                    }
                    Cmd::Land { .. } => {
                        landed = Some(s.t);
                        let pk = c.packets();
                        assert_eq!(bytes(&pk[0]), bytes(&packets::notify_setpoint_stop(0)));
                        assert_eq!(bytes(&pk[1])[..3], [0x80, 0x08, 0x00]);
                    }
                    other => panic!("{other:?}"),
                }
            }
        }
        let h = handover.expect("handed over") - t0;
        let l = landed.expect("landed") - t0;
        assert!(h > 0.25 && h < 0.5, "hand-over at +{h} s");
        assert!(l > 1.5 && l < 2.0, "land at +{l} s");
        assert_eq!(
            s.core.phase(1),
            Some(RadioPhase::Flying),
            "the other vehicle flies on"
        );
        assert_eq!(s.core.report(s.t)[0].reason, "agent-silent");
        assert_eq!(s.core.report(s.t)[0].handovers, 1);
    }

    #[test]
    fn an_agent_that_comes_back_resumes_from_the_hold() {
        let mut s = Sim::new(1);
        s.airborne();
        for _ in 0..35 {
            s.step(&[], [0.0; 3]);
        }
        assert_eq!(s.core.phase(0), Some(RadioPhase::Holding));
        let out = s.step(&[0], [0.2, 0.0, 0.0]);
        assert!(matches!(out[..], [(0, Cmd::Velocity(_))]), "{out:?}");
        assert_eq!(s.core.phase(0), Some(RadioPhase::Flying));
    }

    #[test]
    fn mocap_loss_lands_then_stops_a_vehicle_still_blind_in_the_air() {
        let mut s = Sim::new(1);
        s.airborne();
        let t0 = s.t;
        let mut acts = Vec::new();
        while s.t < t0 + 3.0 {
            s.t = ((s.t * 100.0).round() + 1.0) / 100.0;
            s.core.on_command(&cmd(0, [0.0; 3], 0), s.t).unwrap();
            let mut f = frame_at(1, 0.7, &[0.0]);
            f.bodies[0].occluded = true;
            s.core.on_mocap(&f, s.t);
            for (_, c) in s.core.tick(s.t) {
                if !matches!(c, Cmd::Velocity(_)) {
                    acts.push((s.t - t0, c));
                }
            }
        }
        assert!(matches!(acts[0].1, Cmd::Land { .. }), "{acts:?}");
        assert!((acts[0].0 - 0.2).abs() < 0.015, "{acts:?}");
        assert_eq!(acts[1].1, Cmd::EmergencyStop);
        assert_eq!(acts.len(), 2);
        assert_eq!(s.core.phase(0), Some(RadioPhase::Stopped));
        assert_eq!(s.core.report(s.t)[0].reason, "mocap-lost");
    }

    #[test]
    fn low_battery_lands_after_a_second_below_critical() {
        let mut s = Sim::new(1);
        s.airborne();
        let t0 = s.t;
        s.core.on_battery(0, 3.65, t0);
        let mut land_at = None;
        while s.t < t0 + 2.0 && land_at.is_none() {
            if s.step(&[0], [0.0; 3])
                .iter()
                .any(|(_, c)| matches!(c, Cmd::Land { .. }))
            {
                land_at = Some(s.t - t0);
            }
        }
        let l = land_at.expect("landed");
        assert!((l - 1.0).abs() < 0.015, "{l}");
        assert_eq!(s.core.report(s.t)[0].reason, "battery-critical");
        assert!(s.core.report(s.t)[0].battery_warning);
    }

    #[test]
    fn leaving_the_geofence_lands() {
        let mut s = Sim::new(2);
        s.airborne();
        s.z = 1.5;
        let out = s.step(&[0, 1], [0.0, 0.0, 0.3]);
        assert_eq!(out.len(), 2);
        assert!(out.iter().all(|(_, c)| matches!(c, Cmd::Land { .. })), "{out:?}");
        assert_eq!(s.core.report(s.t)[1].reason, "geofence");
    }

    #[test]
    fn operator_estop_stops_every_vehicle_with_unicast_and_broadcast_and_is_latched() {
        let mut s = Sim::new(3);
        s.airborne();
        let (out, bc) = s.core.estop_all(s.t);
        assert_eq!(out.len(), 3);
        assert!(out
            .iter()
            .all(|(_, c)| bytes(&c.packets()[0]) == vec![0x91, 0x03]));
        assert_eq!(bytes(&bc), vec![0x61, 0x03]);
        assert!(s.step(&[0, 1, 2], [0.3, 0.0, 0.0]).is_empty(), "latched");
        assert!(s.core.all_down());
    }

    #[test]
    fn every_mocap_frame_becomes_packed_broadcasts_of_this_radios_vehicles_only() {
        let mut core = RadioCore::new(specs(3), Limits::default(), Flight::default()).unwrap();
        let mut f = frame_at(5, 0.7, &[0.0; 5]);
        // cf4 and cf5 belong to another radio; cf2 is occluded; an obstacle is tracked too.
        f.bodies[1].occluded = true;
        f.bodies.push(MocapBody {
            name: "wand".into(),
            position: [0.0; 3],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            occluded: false,
        });
        let pk = core.on_mocap(&f, 0.01);
        assert_eq!(pk.len(), 1, "two vehicles seen: one packet");
        let b = bytes(&pk[0]);
        assert_eq!(&b[..2], &[0x61, 0x09]);
        assert_eq!(b.len(), 2 + 2 * 11);
        assert_eq!((b[2], b[13]), (0xE1, 0xE3));
        assert_eq!(&b[14..16], &1000i16.to_le_bytes(), "cf3 at x = 1.0 m");
        f.bodies[1].occluded = false;
        assert_eq!(core.on_mocap(&f, 0.02).len(), 2, "three vehicles: 2 + 1");
        assert_eq!((core.mocap_frames, core.pose_broadcasts), (2, 3));
    }

    #[test]
    fn landing_ends_with_motors_off_on_the_floor() {
        let mut s = Sim::new(2);
        s.airborne();
        let t_land = s.t;
        let out = s.core.land_all(s.t);
        assert_eq!(out.len(), 2);
        assert!(matches!(out[0].1, Cmd::Land { duration_s } if (duration_s - 0.7 / 0.3).abs() < 1e-5));
        for _ in 0..40 {
            assert!(
                s.step(&[0, 1], [0.3, 0.0, 0.0]).is_empty(),
                "no setpoints while landing"
            );
        }
        // On the floor before the landing's time is up: not yet (the mocap may be a few
        // centimetres off, and motors off in the air is a drop).
        s.z = 0.02;
        assert!(s.step(&[0, 1], [0.0; 3]).is_empty());
        while s.t < t_land + 0.7 / 0.3 + LAND_SETTLE_S - 0.011 {
            assert!(s.step(&[0, 1], [0.0; 3]).is_empty());
        }
        s.z = 0.0;
        let out = s.step(&[0, 1], [0.0; 3]);
        assert_eq!(out.len(), 2);
        assert!(out
            .iter()
            .all(|(_, c)| bytes(&c.packets()[0]) == vec![0x80, 0x03, 0x00]));
        assert!(s.core.all_down());
        assert_eq!(s.core.report(s.t)[0].reason, "operator-land");
    }

    #[test]
    fn a_vehicle_that_lags_its_landing_gets_motors_off_only_once_it_has_settled() {
        let mut s = Sim::new(1);
        s.airborne();
        let t_land = s.t;
        s.core.land_all(s.t);
        // Still at 0.3 m when the landing's time is over: motors stay on.
        s.z = 0.3;
        while s.t < t_land + 0.7 / 0.3 + LAND_SETTLE_S + 0.2 {
            assert!(s.step(&[0], [0.0; 3]).is_empty());
        }
        // Just below `airborne_z`, maybe still descending: not yet.
        s.z = 0.04;
        let t_low = s.t + 0.01;
        while s.t < t_low + LAND_SETTLE_S - 0.011 {
            assert!(s.step(&[0], [0.0; 3]).is_empty(), "at {}", s.t - t_low);
        }
        s.z = 0.0;
        let mut out = Vec::new();
        for _ in 0..3 {
            out.extend(s.step(&[0], [0.0; 3]));
        }
        assert_eq!(out, vec![(0, Cmd::MotorsOff)]);
    }

    #[test]
    fn a_lost_link_lands_the_vehicle_once_it_is_back() {
        let mut s = Sim::new(2);
        s.airborne();
        s.core.link_down(1, s.t);
        assert_eq!(s.core.phase(1), Some(RadioPhase::Landing));
        let out = s.step(&[0, 1], [0.0; 3]);
        assert!(
            out.iter().all(|(a, _)| *a == 0),
            "nothing for the vehicle without a link"
        );
        let out = s.core.link_up(1, s.t);
        assert!(matches!(out[..], [(1, Cmd::Land { .. })]), "{out:?}");
        assert!(s.core.link_up(1, s.t).is_empty(), "once");
        assert_eq!(s.core.report(s.t)[1].reason, "link-lost");
    }

    #[test]
    fn bad_commands_and_configurations_are_refused() {
        let mut core = RadioCore::new(specs(2), Limits::default(), Flight::default()).unwrap();
        assert_eq!(
            core.on_command(&cmd(7, [0.0; 3], 0), 0.0),
            Err(CommandError::UnknownAgent(7))
        );
        assert_eq!(
            core.on_command(&cmd(1, [f64::NAN, 0.0, 0.0], 0), 0.0),
            Err(CommandError::NotFinite(1))
        );
        let mut dup = specs(2);
        dup[1].pose_id = dup[0].pose_id;
        assert_eq!(
            RadioCore::new(dup, Limits::default(), Flight::default()).unwrap_err(),
            CoreError::DuplicatePoseId(0xE1)
        );
        let mut dup = specs(2);
        dup[1].agent = 0;
        assert!(RadioCore::new(dup, Limits::default(), Flight::default()).is_err());
        let slow = Limits {
            hold_after_s: 0.6,
            ..Limits::default()
        };
        assert!(RadioCore::new(specs(1), slow, Flight::default()).is_err());
        assert!(RadioCore::new(Vec::new(), Limits::default(), Flight::default()).is_err());
        // A NaN pose neither moves the vehicle nor reaches the radio.
        let mut f = frame_at(2, 0.7, &[0.0, 0.0]);
        f.bodies[0].position[0] = f64::NAN;
        let pk = core.on_mocap(&f, 0.1);
        assert_eq!(pk.len(), 1);
        assert_eq!(core.bad_poses, 1);
        assert_eq!(bytes(&pk[0]).len(), 2 + 11);
    }
}
