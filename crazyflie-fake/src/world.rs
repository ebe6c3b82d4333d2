//! The vehicles behind the fake radios: Skein's own vehicle models and firmware
//! (`skein-sim`'s `Vehicle` and `Firmware` with the real Crazyflie supervisor: level out at
//! 0.5 s without a setpoint, motors off at 2 s), driven by what arrives on the radio
//! instead of by the simulated world.
//!
//! | uplink | what the fake does |
//! |---|---|
//! | `velocity_world` | track it (formation flight; the supervisor's watchdog runs) |
//! | notify-setpoint-stop, high-level go-to | the high-level commander holds (at the go-to's point) |
//! | high-level take-off | climb to the height, then hold |
//! | high-level land | descend, motors off on the floor |
//! | high-level stop | motors off (a vehicle in the air falls) |
//! | emergency stop | motors off, locked until restart |
//! | packed poses | nothing (the model flies on ground truth); recorded |

use skein_config::scenario::Mission;
use skein_config::Scenario;
use skein_crazyflie::packets::Uplink;
use skein_sim::firmware::{Firmware, FlightMode};
use skein_sim::vehicle::{Env, Vehicle};

use crate::protocol::{SUP_CAN_FLY, SUP_IS_CRASHED, SUP_IS_FLYING, SUP_IS_LOCKED};

/// Something the firmware did that a test wants to see.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FwEvent {
    TakeOff,
    /// The supervisor's 0.5 s watchdog: no setpoint, it levels out.
    LevelOut,
    /// The supervisor's 2 s watchdog: motors off in the air.
    MotorCut,
    EmergencyStop,
    Landed,
    /// A ground touch while flying (a crash on hardware).
    Crash,
    /// A velocity setpoint to a vehicle on the ground, ignored.
    SetpointOnGround,
    /// A high-level stop (motors off) while in the air: it falls.
    StopInAir,
}

impl FwEvent {
    pub fn name(self) -> &'static str {
        match self {
            FwEvent::TakeOff => "takeoff",
            FwEvent::LevelOut => "level-out",
            FwEvent::MotorCut => "motor-cut",
            FwEvent::EmergencyStop => "estop",
            FwEvent::Landed => "landed",
            FwEvent::Crash => "crash",
            FwEvent::SetpointOnGround => "setpoint-on-ground",
            FwEvent::StopInAir => "stop-in-air",
        }
    }
}

pub struct FakeVehicle {
    pub v: Vehicle,
    pub fw: Firmware,
    /// Take-off and landing speeds; a high-level landing sets its own speed (its height
    /// over its duration), as the firmware's planner would.
    mission: Mission,
    locked: bool,
    hovers_seen: u64,
    cut_seen: bool,
    contacts_seen: u64,
}

pub struct FakeWorld {
    pub vehicles: Vec<FakeVehicle>,
    /// Vehicles do not move (the latency bench: constant commands until the mocap changes).
    frozen: bool,
}

impl FakeWorld {
    /// The scenario's vehicles, where and how the simulated world would start them (same
    /// seed: same start and yaws), on the ground or in the air as the scenario says.
    pub fn new(scenario: &Scenario, frozen: bool) -> anyhow::Result<FakeWorld> {
        let w = skein_sim::World::new(scenario.clone()).map_err(|e| anyhow::anyhow!("{e}"))?;
        let vehicles = w
            .vehicles()
            .iter()
            .map(|v| FakeVehicle {
                fw: Firmware::new(0.5, 2.0, false, v.pos)
                    .with_kind(skein_config::scenario::FirmwareKind::Crazyflie),
                v: v.clone(),
                mission: scenario.mission.clone(),
                locked: false,
                hovers_seen: 0,
                cut_seen: false,
                contacts_seen: 0,
            })
            .collect();
        Ok(FakeWorld { vehicles, frozen })
    }

    pub fn n(&self) -> usize {
        self.vehicles.len()
    }

    /// An uplink packet for vehicle `i` at time `t_s`.
    pub fn apply(&mut self, i: usize, u: &Uplink, t_s: f64) -> Vec<FwEvent> {
        let mut ev = Vec::new();
        let Some(fv) = self.vehicles.get_mut(i) else {
            return ev;
        };
        if fv.locked {
            return ev;
        }
        let pos = fv.v.pos;
        let motors_on = fv.fw.motors_on();
        match *u {
            Uplink::VelocityWorld { v, .. } => {
                if !motors_on || fv.fw.mode == FlightMode::Landing {
                    // The bridge must never do this; a test counts it.
                    ev.push(FwEvent::SetpointOnGround);
                } else {
                    if !matches!(fv.fw.mode, FlightMode::Flying | FlightMode::Hovering) {
                        fv.fw.start_formation(t_s);
                    }
                    fv.fw.command(t_s, v.map(f64::from));
                }
            }
            Uplink::NotifySetpointStop { .. } => {
                if matches!(fv.fw.mode, FlightMode::Flying | FlightMode::Hovering) {
                    fv.fw.hold(pos);
                }
            }
            Uplink::GoTo { pos: p, relative, .. } => {
                if motors_on && fv.fw.mode != FlightMode::Falling {
                    let target = if relative {
                        [pos[0] + p[0] as f64, pos[1] + p[1] as f64, pos[2] + p[2] as f64]
                    } else {
                        p.map(f64::from)
                    };
                    fv.fw.hold(target);
                }
            }
            Uplink::TakeOff { height, .. } => {
                if matches!(fv.fw.mode, FlightMode::Grounded | FlightMode::Landed) {
                    fv.fw.take_off(pos, height as f64);
                    ev.push(FwEvent::TakeOff);
                }
            }
            Uplink::Land { height, duration_s } => {
                if duration_s > 0.0 && duration_s.is_finite() {
                    fv.mission.land_speed = ((pos[2] - height as f64) / duration_s as f64).max(0.05);
                }
                fv.fw.land(pos)
            }
            Uplink::Stop => {
                if fv.v.on_ground() {
                    fv.fw.mode = FlightMode::Landed;
                    fv.v.shut_down();
                } else if motors_on {
                    ev.push(FwEvent::StopInAir);
                    fv.fw.mode = FlightMode::Falling;
                    fv.fw.motors_cut = true;
                    // Not the supervisor's cut: do not report it as one.
                    fv.cut_seen = true;
                }
            }
            Uplink::EmergencyStop => {
                fv.locked = true;
                fv.cut_seen = true;
                ev.push(FwEvent::EmergencyStop);
                if fv.v.on_ground() {
                    fv.fw.mode = FlightMode::Landed;
                    fv.v.shut_down();
                } else {
                    fv.fw.mode = FlightMode::Falling;
                    fv.fw.motors_cut = true;
                }
            }
            Uplink::PackedPoses(_) | Uplink::Malformed | Uplink::Other => {}
        }
        ev
    }

    /// Advance every vehicle by `h` at time `t_s` (the end of the substep).
    pub fn step(&mut self, t_s: f64, h: f64) -> Vec<(usize, FwEvent)> {
        let mut ev = Vec::new();
        if self.frozen {
            return ev;
        }
        for (i, fv) in self.vehicles.iter_mut().enumerate() {
            let was_taking_off = fv.fw.mode == FlightMode::TakingOff;
            let sp = fv.fw.setpoint(t_s, fv.v.pos, h, &fv.mission);
            if fv.fw.motors_on() {
                let flying = fv.fw.in_formation_flight() || fv.fw.mode == FlightMode::Holding;
                fv.v.step(sp, h, &Env::default(), flying);
            }
            if was_taking_off && fv.fw.reached_takeoff_height(fv.v.pos, fv.v.vel) {
                // The high-level commander's take-off ends in a hold at the height.
                fv.fw.hold(fv.v.pos);
            }
            if fv.v.on_ground() && fv.fw.mode == FlightMode::Landing {
                fv.fw.touched_down();
                fv.v.shut_down();
                ev.push((i, FwEvent::Landed));
            }
            if fv.fw.watchdog_hovers > fv.hovers_seen {
                fv.hovers_seen = fv.fw.watchdog_hovers;
                ev.push((i, FwEvent::LevelOut));
            }
            if fv.fw.motors_cut && !fv.cut_seen && !fv.locked {
                ev.push((i, FwEvent::MotorCut));
            }
            fv.cut_seen |= fv.fw.motors_cut;
            if fv.v.ground_contacts > fv.contacts_seen {
                fv.contacts_seen = fv.v.ground_contacts;
                ev.push((i, FwEvent::Crash));
            }
        }
        ev
    }

    /// The supervisor's bits for vehicle `i`.
    pub fn supervisor_bits(&self, i: usize) -> u16 {
        let fv = &self.vehicles[i];
        let mut b = 0;
        if !fv.locked {
            b |= SUP_CAN_FLY;
        }
        if fv.fw.motors_on() && !fv.v.on_ground() {
            b |= SUP_IS_FLYING;
        }
        if fv.locked {
            b |= SUP_IS_LOCKED;
        }
        if fv.v.ground_contacts > 0 {
            b |= SUP_IS_CRASHED;
        }
        b
    }
}
