//! What runs on the vehicle besides the model: take-off, landing and the command watchdog,
//! like a Crazyflie's commander. The world tells a vehicle to take off or land and hands it
//! the agents' commands (already in the world frame); the firmware decides which velocity
//! setpoint the controller tracks.
//!
//! Watchdog: a vehicle whose last command is older than `hover_after_s` levels and hovers
//! (zero velocity setpoint); older than `land_after_s` it lands by itself and stays on the
//! ground for the rest of the mission, as real firmware needs a new take-off.
//!
//! With `firmware = "crazyflie"` the second stage is the real Crazyflie supervisor's: the
//! motors stop and the vehicle falls. The firmware then commands the free-fall velocity
//! (thrust can only push up, so the velocity loop's thrust goes to zero); the model's own
//! speed limit caps the fall speed, so the simulated impact is gentler than a real one.
//! The ground touch is a contact (a crash) and the vehicle stays down.

use skein_config::scenario::{FirmwareKind, Mission};

/// Standard gravity (m/s^2), for the free fall after a motor cut.
const GRAVITY: f64 = 9.81;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    /// On the ground, motors off, before take-off.
    Grounded,
    TakingOff,
    /// Tracking the agent's commands.
    Flying,
    /// Watchdog: no recent command, holding still.
    Hovering,
    Landing,
    /// Down after landing, motors off.
    Landed,
    /// `crazyflie` firmware: the watchdog cut the motors in the air; falling.
    Falling,
    /// Ordered landing: holding position until the ground station releases it.
    Holding,
    /// Ordered landing: flying level to above its landing spot (`hold_xy`).
    Transit,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Firmware {
    pub mode: FlightMode,
    /// Horizontal position held during take-off and landing.
    hold_xy: [f64; 2],
    /// Take-off height: the mission's, or the start height if that is higher (a vehicle
    /// starting in the air does not descend to it).
    target_z: f64,
    /// Mission time of the last command (or of the start of formation flight).
    last_cmd_s: f64,
    /// Latest command, world frame.
    setpoint: [f64; 3],
    hover_after_s: f64,
    land_after_s: f64,
    /// The watchdog (not the mission) landed this vehicle.
    pub watchdog_landed: bool,
    /// Take-offs after a watchdog landing, when the agent came back.
    pub rejoins: u64,
    /// Times the watchdog stopped a flying vehicle.
    pub watchdog_hovers: u64,
    /// What the watchdog does after `land_after_s`.
    kind: FirmwareKind,
    /// The watchdog cut the motors in the air (`crazyflie` firmware).
    pub motors_cut: bool,
    /// Vertical velocity of the free fall so far (m/s, negative).
    fall_vz: f64,
    /// Kinematic vehicles follow setpoints exactly, so take-off and landing can be
    /// dead-beat (exactly on the target height at a step); others use a gentle P law.
    deadbeat: bool,
}

/// P gain of take-off, landing and position hold for the dynamic models (1/s).
const HOLD_GAIN: f64 = 2.0;
/// A dynamic vehicle has reached its take-off height within this (m) and this speed (m/s).
const TAKEOFF_TOL_M: f64 = 0.01;
const TAKEOFF_TOL_V: f64 = 0.05;
/// A dynamic vehicle is above its landing spot within this (m); it then descends, the
/// position hold taking out what is left.
const SPOT_TOL_M: f64 = 0.01;

impl Firmware {
    pub fn new(hover_after_s: f64, land_after_s: f64, deadbeat: bool, pos: [f64; 3]) -> Firmware {
        Firmware {
            mode: if pos[2] <= 0.0 {
                FlightMode::Grounded
            } else {
                FlightMode::Hovering
            },
            hold_xy: [pos[0], pos[1]],
            target_z: pos[2],
            last_cmd_s: 0.0,
            setpoint: [0.0; 3],
            hover_after_s,
            land_after_s,
            watchdog_landed: false,
            rejoins: 0,
            watchdog_hovers: 0,
            kind: FirmwareKind::SafeLand,
            motors_cut: false,
            fall_vz: 0.0,
            deadbeat,
        }
    }

    /// Choose the watchdog's second stage (default: `SafeLand`).
    pub fn with_kind(mut self, kind: FirmwareKind) -> Firmware {
        self.kind = kind;
        self
    }

    /// Motors on (if they were off) and climb to `height` (or stay at the current height
    /// if that is higher).
    pub fn take_off(&mut self, pos: [f64; 3], height: f64) {
        self.hold_xy = [pos[0], pos[1]];
        self.target_z = height.max(pos[2]);
        self.mode = FlightMode::TakingOff;
    }

    /// Start obeying commands; the watchdog counts from `t_s`.
    pub fn start_formation(&mut self, t_s: f64) {
        if matches!(self.mode, FlightMode::Landing | FlightMode::Landed) {
            return;
        }
        self.mode = FlightMode::Hovering;
        self.last_cmd_s = t_s;
        self.setpoint = [0.0; 3];
    }

    /// A command arrived at mission time `t_s` (world-frame velocity).
    pub fn command(&mut self, t_s: f64, vel_world: [f64; 3]) {
        match self.mode {
            FlightMode::Flying | FlightMode::Hovering => {
                self.setpoint = vel_world;
                self.last_cmd_s = t_s;
                self.mode = FlightMode::Flying;
            }
            // Before formation flight commands are ignored; after the watchdog landed the
            // vehicle it needs a new take-off.
            _ => {}
        }
    }

    /// The mission lands this vehicle.
    pub fn land(&mut self, pos: [f64; 3]) {
        if matches!(self.mode, FlightMode::Landing | FlightMode::Landed) {
            return;
        }
        self.hold_xy = [pos[0], pos[1]];
        self.mode = if pos[2] <= 0.0 {
            FlightMode::Landed
        } else {
            FlightMode::Landing
        };
    }

    /// Ordered landing: hold the current position until `land_at`.
    pub fn hold(&mut self, pos: [f64; 3]) {
        if matches!(
            self.mode,
            FlightMode::Landing | FlightMode::Landed | FlightMode::Grounded
        ) {
            return;
        }
        self.hold_xy = [pos[0], pos[1]];
        self.target_z = pos[2];
        self.mode = FlightMode::Holding;
    }

    /// Ordered landing: fly level to above `spot`, then land there.
    pub fn land_at(&mut self, spot: [f64; 2], pos: [f64; 3]) {
        if matches!(
            self.mode,
            FlightMode::Landing | FlightMode::Landed | FlightMode::Grounded
        ) {
            return;
        }
        self.hold_xy = spot;
        self.target_z = pos[2];
        self.mode = FlightMode::Transit;
    }

    /// The vehicle is on the ground during landing: motors off.
    pub fn touched_down(&mut self) {
        if self.mode == FlightMode::Landing {
            self.mode = FlightMode::Landed;
        }
    }

    /// Whether the model integrates at all. A falling vehicle has its motors off but still
    /// moves, so the world must keep integrating it until it hits the ground.
    pub fn motors_on(&self) -> bool {
        !matches!(self.mode, FlightMode::Grounded | FlightMode::Landed)
    }

    /// Flying under the agent's control, or falling out of it: a ground touch now is a
    /// crash.
    pub fn in_formation_flight(&self) -> bool {
        matches!(
            self.mode,
            FlightMode::Flying | FlightMode::Hovering | FlightMode::Falling
        )
    }

    pub fn reached_takeoff_height(&self, pos: [f64; 3], vel: [f64; 3]) -> bool {
        if self.deadbeat {
            pos[2] >= self.target_z - 1e-9
        } else {
            (pos[2] - self.target_z).abs() < TAKEOFF_TOL_M && vel[2].abs() < TAKEOFF_TOL_V
        }
    }

    /// Run the watchdog at mission time `t_s`, then give the world-frame velocity setpoint
    /// for the next `dt` seconds.
    pub fn setpoint(&mut self, t_s: f64, pos: [f64; 3], dt: f64, mission: &Mission) -> [f64; 3] {
        if self.mode == FlightMode::Falling && pos[2] <= 1e-9 {
            // On the ground after the fall: motors stay off, a new take-off is needed.
            self.mode = FlightMode::Landed;
        }
        if matches!(self.mode, FlightMode::Flying | FlightMode::Hovering) {
            let age = t_s - self.last_cmd_s;
            if age > self.land_after_s + 1e-9 {
                match self.kind {
                    FirmwareKind::SafeLand => {
                        self.watchdog_landed = true;
                        self.land(pos);
                    }
                    FirmwareKind::Crazyflie => {
                        self.motors_cut = true;
                        self.fall_vz = 0.0;
                        self.mode = FlightMode::Falling;
                    }
                }
            } else if age > self.hover_after_s + 1e-9 && self.mode == FlightMode::Flying {
                self.mode = FlightMode::Hovering;
                self.watchdog_hovers += 1;
            }
        }
        if self.mode == FlightMode::Transit {
            let off = (self.hold_xy[0] - pos[0]).hypot(self.hold_xy[1] - pos[1]);
            if off <= if self.deadbeat { 1e-9 } else { SPOT_TOL_M } {
                self.mode = FlightMode::Landing;
            }
        }
        let k = if self.deadbeat { 1.0 / dt } else { HOLD_GAIN };
        let hold = |xy: [f64; 2]| [(xy[0] - pos[0]) * k, (xy[1] - pos[1]) * k];
        match self.mode {
            FlightMode::Grounded | FlightMode::Landed => [0.0; 3],
            FlightMode::TakingOff => {
                let [x, y] = hold(self.hold_xy);
                let vz = ((self.target_z - pos[2]) * k).clamp(-mission.takeoff_speed, mission.takeoff_speed);
                [x, y, vz]
            }
            FlightMode::Flying => self.setpoint,
            FlightMode::Hovering => [0.0; 3],
            FlightMode::Holding => {
                let [x, y] = hold(self.hold_xy);
                [x, y, (self.target_z - pos[2]) * k]
            }
            FlightMode::Transit => {
                // Level, at the landing speed at most.
                let [x, y] = hold(self.hold_xy);
                let s = x.hypot(y);
                let c = if s > mission.land_speed {
                    mission.land_speed / s
                } else {
                    1.0
                };
                [x * c, y * c, (self.target_z - pos[2]) * k]
            }
            FlightMode::Falling => {
                // Motors off: nothing but gravity (it was level and hovering before).
                self.fall_vz -= GRAVITY * dt;
                [0.0, 0.0, self.fall_vz]
            }
            FlightMode::Landing => {
                let [x, y] = hold(self.hold_xy);
                let vz = if self.deadbeat {
                    -(pos[2] / dt).min(mission.land_speed)
                } else {
                    -mission.land_speed
                };
                [x, y, vz]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission() -> Mission {
        Mission {
            takeoff_height: 0.7,
            takeoff_speed: 0.4,
            land: true,
            land_speed: 0.3,
            hold_converged_s: None,
            landing: skein_config::scenario::Landing::Ordered,
        }
    }

    #[test]
    fn watchdog_hovers_after_half_a_second_and_lands_after_two() {
        let m = mission();
        let p = [0.0, 0.0, 0.7];
        let mut f = Firmware::new(0.5, 2.0, true, p);
        f.start_formation(0.0);
        f.command(0.0, [0.3, 0.0, 0.0]);
        assert_eq!(
            f.setpoint(0.48, p, 0.02, &m),
            [0.3, 0.0, 0.0],
            "the last command holds"
        );
        assert_eq!(f.mode, FlightMode::Flying);
        assert_eq!(f.setpoint(0.52, p, 0.02, &m), [0.0; 3], "levels and hovers");
        assert_eq!(f.mode, FlightMode::Hovering);
        assert_eq!(f.watchdog_hovers, 1);
        // A new command resumes flight and restarts the clock.
        f.command(1.0, [0.0, 0.1, 0.0]);
        assert_eq!(f.setpoint(1.4, p, 0.02, &m), [0.0, 0.1, 0.0]);
        assert_eq!(f.setpoint(2.9, p, 0.02, &m), [0.0; 3]);
        assert_eq!(f.mode, FlightMode::Hovering);
        let sp = f.setpoint(3.02, p, 0.02, &m);
        assert_eq!(f.mode, FlightMode::Landing, "after 2 s it lands");
        assert!(f.watchdog_landed);
        assert!(sp[2] < 0.0);
        // Commands no longer revive it.
        f.command(3.1, [0.5, 0.0, 0.0]);
        assert_eq!(f.mode, FlightMode::Landing);
        f.touched_down();
        assert_eq!(f.mode, FlightMode::Landed);
        assert!(!f.motors_on());
    }

    #[test]
    fn take_off_is_deadbeat_for_kinematic_and_never_descends_to_the_target() {
        let m = mission();
        let mut f = Firmware::new(0.5, 2.0, true, [0.0; 3]);
        assert_eq!(f.mode, FlightMode::Grounded);
        f.take_off([0.0; 3], m.takeoff_height);
        assert_eq!(f.setpoint(0.0, [0.0, 0.0, 0.69], 0.02, &m)[2], 0.4f64.min(0.5));
        let v = f.setpoint(0.0, [0.0, 0.0, 0.695], 0.02, &m)[2];
        assert!((v - 0.25).abs() < 1e-9, "exactly onto the target: {v}");
        let mut up = Firmware::new(0.5, 2.0, true, [0.0, 0.0, 0.9]);
        up.take_off([0.0, 0.0, 0.9], m.takeoff_height);
        assert_eq!(
            up.setpoint(0.0, [0.0, 0.0, 0.9], 0.02, &m)[2],
            0.0,
            "already above"
        );
        assert!(up.reached_takeoff_height([0.0, 0.0, 0.9], [0.0; 3]));
    }

    #[test]
    fn crazyflie_firmware_levels_at_half_a_second_then_cuts_the_motors_at_two() {
        let m = mission();
        let p = [0.0, 0.0, 0.7];
        let mut f = Firmware::new(0.5, 2.0, true, p).with_kind(FirmwareKind::Crazyflie);
        f.start_formation(0.0);
        f.command(0.0, [0.3, 0.0, 0.0]);
        assert_eq!(f.setpoint(0.52, p, 0.02, &m), [0.0; 3], "levels out");
        assert_eq!(f.mode, FlightMode::Hovering);
        assert_eq!(f.setpoint(1.98, p, 0.02, &m), [0.0; 3], "still holding at 1.98 s");
        assert!(!f.motors_cut);
        // Past 2 s: no landing, the motors stop and gravity takes over.
        let v1 = f.setpoint(2.02, p, 0.02, &m);
        assert_eq!(f.mode, FlightMode::Falling);
        assert!(f.motors_cut && !f.watchdog_landed);
        assert_eq!(v1, [0.0, 0.0, -GRAVITY * 0.02]);
        let v2 = f.setpoint(2.04, [0.0, 0.0, 0.69], 0.02, &m);
        assert_eq!(v2[2], -2.0 * GRAVITY * 0.02, "speeds up like a free fall");
        assert!(f.in_formation_flight(), "a ground touch now is a crash");
        // A late command does not revive it.
        f.command(2.05, [0.0, 0.0, 0.5]);
        assert_eq!(f.mode, FlightMode::Falling);
        // On the ground: motors stay off.
        f.setpoint(2.3, [0.0, 0.0, 0.0], 0.02, &m);
        assert_eq!(f.mode, FlightMode::Landed);
        assert!(!f.motors_on());
    }

    #[test]
    fn ordered_landing_holds_then_flies_level_to_its_spot_then_descends() {
        let m = mission();
        let dt = 0.02;
        let mut p = [0.0, 0.0, 1.0];
        let mut f = Firmware::new(0.5, 2.0, true, p);
        f.start_formation(0.0);
        f.hold(p);
        assert_eq!(f.mode, FlightMode::Holding);
        let drift = [0.01, 0.0, 0.99];
        let back = f.setpoint(0.0, drift, dt, &m);
        assert!(
            (back[0] + 0.5).abs() < 1e-9 && back[1] == 0.0 && (back[2] - 0.5).abs() < 1e-9,
            "back to where it was held: {back:?}"
        );
        f.land_at([0.1, 0.0], p);
        let mut t = 0.0;
        for _ in 0..1000 {
            let v = f.setpoint(t, p, dt, &m);
            if f.mode == FlightMode::Transit {
                assert!(
                    v[0].hypot(v[1]) <= m.land_speed + 1e-12,
                    "level leg at the landing speed: {v:?}"
                );
                assert_eq!(v[2], 0.0, "level");
            }
            for k in 0..3 {
                p[k] += v[k] * dt;
            }
            t += dt;
            if p[2] <= 1e-9 {
                f.touched_down();
                break;
            }
        }
        assert!(
            (p[0] - 0.1).abs() < 1e-9 && p[1].abs() < 1e-9,
            "landed on its spot: {p:?}"
        );
        assert_eq!(f.mode, FlightMode::Landed, "{p:?}");
        assert!(!f.in_formation_flight(), "a ground touch now is no crash");
    }
}
