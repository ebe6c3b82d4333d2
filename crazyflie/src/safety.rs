//! The safety envelope of one vehicle, owned by the bridge: the agent knows nothing of it.
//! Pure: the bridge feeds it mocap, battery, command and clock events and does what
//! [`Envelope::tick`] says.
//!
//! Rules, in order of precedence:
//! - **e-stop** (operator): motors off now, latched.
//! - **geofence**: a vehicle whose mocap position leaves the box is landed.
//! - **mocap loss**: no pose of this body for `mocap_timeout_s` -> land (the firmware's
//!   estimator drifts without external poses); still no pose `mocap_estop_after_s` later
//!   and still airborne -> emergency stop, because a blind landing by then is a guess.
//! - **battery**: a reading below `battery_critical_v` for `battery_debounce_s` -> land (the
//!   voltage sags under load, so one low sample is not enough); below `battery_warning_v` ->
//!   warning only. A reading outside the physical range of a 1S LiPo (or not finite) is a
//!   broken sensor or link: land.
//! - **command watchdog**: no agent command for `hold_after_s` -> hand over to the
//!   high-level commander and hold; commands coming back resume flight; silent for
//!   `land_after_s` -> land. `hold_after_s` must be below the firmware's 0.5 s level-out,
//!   so the firmware's own watchdog (and its 2 s motor cut) never fires.
//!
//! Landing and e-stop are latched: a vehicle the envelope grounded needs a new take-off.

/// The firmware's supervisor: levels out after this without a setpoint.
pub const FIRMWARE_LEVEL_OUT_S: f64 = 0.5;
/// The firmware's supervisor: cuts the motors after this without a setpoint.
pub const FIRMWARE_MOTOR_CUT_S: f64 = 2.0;

#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    pub fence_min: [f64; 3],
    pub fence_max: [f64; 3],
    pub mocap_timeout_s: f64,
    pub mocap_estop_after_s: f64,
    pub battery_warning_v: f64,
    pub battery_critical_v: f64,
    pub battery_debounce_s: f64,
    pub hold_after_s: f64,
    pub land_after_s: f64,
}

impl Default for Limits {
    /// The seed paper's flight volume (x +-1.5, y +-2, z 0.3-1.45 m; the floor of the box
    /// is the ground so take-off and landing stay inside), Crazyswarm2's battery
    /// thresholds, and a watchdog well inside the firmware's 0.5 s.
    fn default() -> Self {
        Limits {
            fence_min: [-1.5, -2.0, -0.05],
            fence_max: [1.5, 2.0, 1.45],
            mocap_timeout_s: 0.2,
            mocap_estop_after_s: 1.5,
            battery_warning_v: 3.8,
            battery_critical_v: 3.7,
            battery_debounce_s: 1.0,
            hold_after_s: 0.25,
            land_after_s: 1.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitsError {
    #[error("hold_after_s = {0} s must be positive and below the firmware's 0.5 s level-out")]
    WatchdogTooSlow(f64),
    #[error("land_after_s = {0} s must be between hold_after_s and the firmware's 2 s motor cut")]
    LandAfter(f64),
    #[error("geofence: min must be below max on every axis")]
    Fence,
    #[error("battery: need 0 < critical < warning (got {critical} V, {warning} V)")]
    Battery { critical: f64, warning: f64 },
    #[error("{0} must be positive and finite")]
    NotPositive(&'static str),
}

impl Limits {
    pub fn check(&self) -> Result<(), LimitsError> {
        if !(self.hold_after_s > 0.0 && self.hold_after_s < FIRMWARE_LEVEL_OUT_S) {
            return Err(LimitsError::WatchdogTooSlow(self.hold_after_s));
        }
        if !(self.land_after_s >= self.hold_after_s && self.land_after_s < FIRMWARE_MOTOR_CUT_S) {
            return Err(LimitsError::LandAfter(self.land_after_s));
        }
        if !(0..3).all(|k| self.fence_min[k] < self.fence_max[k]) {
            return Err(LimitsError::Fence);
        }
        if !(self.battery_critical_v > 0.0 && self.battery_critical_v < self.battery_warning_v) {
            return Err(LimitsError::Battery {
                critical: self.battery_critical_v,
                warning: self.battery_warning_v,
            });
        }
        for (name, v) in [
            ("mocap_timeout_s", self.mocap_timeout_s),
            ("mocap_estop_after_s", self.mocap_estop_after_s),
            ("battery_debounce_s", self.battery_debounce_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(LimitsError::NotPositive(name));
            }
        }
        Ok(())
    }
}

/// Why the envelope grounded a vehicle (or warns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    Geofence,
    MocapLost,
    BatteryCritical,
    BatteryReadingInvalid,
    AgentSilent,
    /// The operator's e-stop.
    Operator,
    /// The operator (or the end of the mission) lands the swarm.
    OperatorLand,
    /// The radio link to the vehicle went down.
    LinkLost,
    /// The vehicle did not reach its take-off height in time.
    TakeOffFailed,
    /// Another vehicle of the swarm left formation flight (the bridge's `swarm_land`):
    /// the formation law would pull this one towards a vehicle on the floor.
    SwarmLand,
}

impl Reason {
    /// A stable name, for telemetry and logs.
    pub fn name(self) -> &'static str {
        match self {
            Reason::Geofence => "geofence",
            Reason::MocapLost => "mocap-lost",
            Reason::BatteryCritical => "battery-critical",
            Reason::BatteryReadingInvalid => "battery-reading-invalid",
            Reason::AgentSilent => "agent-silent",
            Reason::Operator => "operator-estop",
            Reason::OperatorLand => "operator-land",
            Reason::LinkLost => "link-lost",
            Reason::TakeOffFailed => "take-off-failed",
            Reason::SwarmLand => "swarm-land",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Streaming the agent's commands.
    Flying,
    /// The agent went quiet: the high-level commander holds position.
    Holding,
    Landing(Reason),
    Stopped(Reason),
}

/// What the bridge must do now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Keep streaming velocity setpoints.
    Stream,
    /// Stop streaming: `notify_setpoint_stop`, then the high-level commander holds.
    HandOver,
    /// High-level land (sent once, on the transition).
    Land(Reason),
    /// Emergency stop (sent once, on the transition).
    EmergencyStop(Reason),
    /// Nothing new to send (holding, landing or stopped already).
    None,
}

#[derive(Debug, Clone)]
pub struct Envelope {
    limits: Limits,
    state: State,
    last_cmd_s: f64,
    last_pose_s: f64,
    last_pos: Option<[f64; 3]>,
    battery_low_since: Option<f64>,
    battery_invalid: bool,
    pub battery_warning: bool,
}

/// A 1S LiPo reads between these; anything else is not a battery voltage.
const VBAT_PLAUSIBLE: std::ops::RangeInclusive<f64> = 2.5..=4.5;

impl Envelope {
    /// A vehicle handed to its agent at `t_s` (after take-off).
    pub fn new(limits: Limits, t_s: f64) -> Result<Envelope, LimitsError> {
        limits.check()?;
        Ok(Envelope {
            limits,
            state: State::Flying,
            last_cmd_s: t_s,
            last_pose_s: t_s,
            last_pos: None,
            battery_low_since: None,
            battery_invalid: false,
            battery_warning: false,
        })
    }

    pub fn state(&self) -> State {
        self.state
    }

    pub fn command(&mut self, t_s: f64) {
        self.last_cmd_s = self.last_cmd_s.max(t_s);
    }

    /// A mocap pose of this body. A non-finite position is no pose at all (it does not
    /// reset the mocap-loss clock).
    pub fn pose(&mut self, t_s: f64, pos: [f64; 3]) {
        if pos.iter().all(|c| c.is_finite()) {
            self.last_pose_s = self.last_pose_s.max(t_s);
            self.last_pos = Some(pos);
        }
    }

    pub fn battery(&mut self, t_s: f64, vbat: f64) {
        if !VBAT_PLAUSIBLE.contains(&vbat) {
            self.battery_invalid = true;
            return;
        }
        self.battery_warning = vbat < self.limits.battery_warning_v;
        if vbat < self.limits.battery_critical_v {
            self.battery_low_since.get_or_insert(t_s);
        } else {
            self.battery_low_since = None;
        }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Land now for a reason the envelope does not watch itself (the operator, a lost
    /// link, a failed take-off). Latched like every landing.
    pub fn land_now(&mut self, r: Reason) -> Action {
        self.land(r)
    }

    /// The operator's e-stop.
    pub fn estop(&mut self) -> Action {
        self.stop(Reason::Operator)
    }

    fn stop(&mut self, r: Reason) -> Action {
        if matches!(self.state, State::Stopped(_)) {
            return Action::None;
        }
        self.state = State::Stopped(r);
        Action::EmergencyStop(r)
    }

    fn land(&mut self, r: Reason) -> Action {
        if matches!(self.state, State::Landing(_) | State::Stopped(_)) {
            return Action::None;
        }
        self.state = State::Landing(r);
        Action::Land(r)
    }

    /// Apply the rules at time `t_s`; `airborne` is whether the vehicle is above the floor.
    pub fn tick(&mut self, t_s: f64, airborne: bool) -> Action {
        if matches!(self.state, State::Stopped(_)) {
            return Action::None;
        }
        let l = &self.limits;
        let pose_age = t_s - self.last_pose_s;
        if let State::Landing(_) = self.state {
            if airborne && pose_age > l.mocap_timeout_s + l.mocap_estop_after_s {
                return self.stop(Reason::MocapLost);
            }
            return Action::None;
        }
        if pose_age > l.mocap_timeout_s {
            return self.land(Reason::MocapLost);
        }
        if let Some(p) = self.last_pos {
            if (0..3).any(|k| p[k] < l.fence_min[k] || p[k] > l.fence_max[k]) {
                return self.land(Reason::Geofence);
            }
        }
        if self.battery_invalid {
            return self.land(Reason::BatteryReadingInvalid);
        }
        if let Some(since) = self.battery_low_since {
            if t_s - since >= l.battery_debounce_s {
                return self.land(Reason::BatteryCritical);
            }
        }
        let cmd_age = t_s - self.last_cmd_s;
        if cmd_age > l.land_after_s {
            return self.land(Reason::AgentSilent);
        }
        match self.state {
            State::Flying if cmd_age > l.hold_after_s => {
                self.state = State::Holding;
                Action::HandOver
            }
            State::Holding if cmd_age <= l.hold_after_s => {
                self.state = State::Flying;
                Action::Stream
            }
            State::Flying => Action::Stream,
            _ => Action::None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env() -> Envelope {
        Envelope::new(Limits::default(), 0.0).unwrap()
    }

    /// Feed poses and commands every 10 ms up to `t_end`, ticking; return the actions.
    fn fly(e: &mut Envelope, from: f64, to: f64, pos: [f64; 3], cmds: bool) -> Vec<(f64, Action)> {
        let mut out = Vec::new();
        let mut k = (from * 100.0).round() as i64;
        while (k as f64) / 100.0 <= to + 1e-9 {
            let t = k as f64 / 100.0;
            e.pose(t, pos);
            if cmds {
                e.command(t);
            }
            let a = e.tick(t, true);
            if a != Action::Stream && a != Action::None {
                out.push((t, a));
            }
            k += 1;
        }
        out
    }

    #[test]
    fn limits_must_act_before_the_firmware() {
        let l = Limits {
            hold_after_s: 0.5,
            ..Limits::default()
        };
        assert_eq!(l.check(), Err(LimitsError::WatchdogTooSlow(0.5)));
        let l = Limits {
            land_after_s: 2.0,
            ..Limits::default()
        };
        assert_eq!(l.check(), Err(LimitsError::LandAfter(2.0)));
        let l = Limits {
            battery_critical_v: 3.9,
            ..Limits::default()
        };
        assert!(matches!(l.check(), Err(LimitsError::Battery { .. })));
        let l = Limits {
            hold_after_s: f64::NAN,
            ..Limits::default()
        };
        assert!(l.check().is_err());
        assert_eq!(Limits::default().check(), Ok(()));
    }

    #[test]
    fn watchdog_hands_over_before_half_a_second_resumes_then_lands_before_two() {
        let mut e = env();
        let p = [0.0, 0.0, 0.7];
        assert!(fly(&mut e, 0.0, 1.0, p, true).is_empty());
        // Agent silent from 1.0 s.
        let acts = fly(&mut e, 1.01, 1.5, p, false);
        assert_eq!(acts.len(), 1);
        let (t, a) = acts[0];
        assert_eq!(a, Action::HandOver);
        assert!(
            t - 1.0 > 0.25 && t - 1.0 < FIRMWARE_LEVEL_OUT_S,
            "hand-over at +{}",
            t - 1.0
        );
        assert_eq!(e.state(), State::Holding);
        // It comes back: streaming resumes.
        e.command(1.5);
        assert_eq!(e.tick(1.5, true), Action::Stream);
        assert_eq!(e.state(), State::Flying);
        // Silent again from 1.5 s: hold, then land before the firmware's motor cut.
        let acts = fly(&mut e, 1.51, 4.0, p, false);
        assert_eq!(acts[0].1, Action::HandOver);
        let (tl, al) = acts[1];
        assert_eq!(al, Action::Land(Reason::AgentSilent));
        assert!(
            tl - 1.5 > 1.5 && tl - 1.5 < FIRMWARE_MOTOR_CUT_S,
            "land at +{}",
            tl - 1.5
        );
        assert_eq!(acts.len(), 2, "landing is latched: {acts:?}");
        // Late commands do not revive it.
        e.command(4.1);
        assert_eq!(e.tick(4.1, true), Action::None);
    }

    #[test]
    fn leaving_the_geofence_lands() {
        let mut e = env();
        assert!(fly(&mut e, 0.0, 0.5, [1.4, 0.0, 0.7], true).is_empty());
        let acts = fly(&mut e, 0.51, 1.0, [1.52, 0.0, 0.7], true);
        assert_eq!(acts, vec![(0.51, Action::Land(Reason::Geofence))]);
        let mut e = env();
        let acts = fly(&mut e, 0.0, 0.1, [0.0, 0.0, 1.5], true);
        assert_eq!(acts[0].1, Action::Land(Reason::Geofence), "too high");
    }

    #[test]
    fn mocap_loss_lands_then_stops_if_it_never_comes_back() {
        let mut e = env();
        fly(&mut e, 0.0, 1.0, [0.0, 0.0, 0.7], true);
        let mut acts = Vec::new();
        for k in 101..=400 {
            let t = k as f64 / 100.0;
            e.command(t);
            // A NaN pose is no pose.
            e.pose(t, [f64::NAN, 0.0, 0.7]);
            match e.tick(t, true) {
                Action::Stream | Action::None => {}
                a => acts.push((t, a)),
            }
        }
        assert_eq!(acts.len(), 2, "{acts:?}");
        assert_eq!(acts[0].1, Action::Land(Reason::MocapLost));
        assert!((acts[0].0 - 1.2).abs() < 0.015, "{acts:?}");
        assert_eq!(acts[1].1, Action::EmergencyStop(Reason::MocapLost));
        assert!((acts[1].0 - 2.7).abs() < 0.015, "{acts:?}");
    }

    #[test]
    fn battery_lands_on_sustained_critical_warns_on_low_and_rejects_nonsense() {
        let mut e = env();
        let p = [0.0, 0.0, 0.7];
        e.battery(0.0, 3.75);
        assert!(e.battery_warning);
        assert!(fly(&mut e, 0.0, 0.5, p, true).is_empty());
        // One sag below 3.7 V is not enough...
        e.battery(0.5, 3.65);
        assert!(fly(&mut e, 0.5, 0.9, p, true).is_empty());
        e.battery(0.9, 3.72);
        assert!(fly(&mut e, 0.9, 2.0, p, true).is_empty());
        // ...a second of it is.
        e.battery(2.0, 3.68);
        let acts = fly(&mut e, 2.0, 3.5, p, true);
        assert_eq!(acts, vec![(3.0, Action::Land(Reason::BatteryCritical))]);
        for bad in [f64::NAN, 0.0, 12.6, -1.0] {
            let mut e = env();
            e.battery(0.0, bad);
            assert_eq!(
                e.tick(0.0, true),
                Action::Land(Reason::BatteryReadingInvalid),
                "{bad}"
            );
        }
    }

    #[test]
    fn estop_wins_and_is_latched() {
        let mut e = env();
        fly(&mut e, 0.0, 0.2, [0.0, 0.0, 0.7], true);
        assert_eq!(e.estop(), Action::EmergencyStop(Reason::Operator));
        assert_eq!(e.estop(), Action::None);
        e.command(0.3);
        assert_eq!(e.tick(0.3, true), Action::None);
        assert_eq!(e.state(), State::Stopped(Reason::Operator));
    }
}
