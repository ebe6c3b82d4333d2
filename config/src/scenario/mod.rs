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
//! firmware = "safe-land"         # or "crazyflie": after land_after_s the motors stop, it falls
//! [vehicle.quadrotor]            # Crazyflie-sized defaults; see `Quadrotor`
//! [sensing]
//! source = "direct"              # or "vicon": fake mocap frames + the skein-sensing process
//! frame = "level"                # or "body": measurements tilt with the vehicle's attitude
//! noise_std = 0.0                # metres, per axis (direct only; vicon: mocap.noise_std)
//! yaw = "random"                 # or degrees, the same for every agent
//! range_m = 3.0                  # optional: neighbours farther away are not measured
//! dropout = 0.0                  # probability that one neighbour is missing from one measurement
//! imu = { accel_bias = 0.05 }    # optional: each agent's vertical from its own simulated IMU
//! [mocap]                        # the fake Vicon (source = "vicon"); faults in docs/SIMULATOR.md
//! rate_hz = 100.0
//! noise_std = 0.0005
//! [disturbance]                  # wind, downwash, and test instruments that perturb u
//! command_rotation_deg = 0.0
//! per_agent = true               # each agent its own, time-varying scale and rotation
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
//! [agent]
//! vertical_term = true           # false: the paper's law (2) exactly
//! [design]                       # gains designed at launch (no `gains` file)
//! normalisation = "trace"        # or "max-entry", "flown" (the authors' experiment code)
//! scale_gain = 0.2               # k_d = scale_gain * lambda_min (flown: 0.3)
//! [mission]
//! takeoff_height = 0.7
//! landing = "ordered"            # lowest first, to clear spots; or "straight"
//! [[maneuvers]]                  # translate, rotate, scale, reshape in flight (docs/MANEUVERS.md)
//! kind = "reshape"
//! formation = "line.toml"
//! after = "converged"
//! [steering]                     # who leads the maneuvers
//! leaders = [0, 3]
//! ```
//!
//! The file is split by section: each section's module holds its public type, its raw (as
//! written) form, its defaults and the checks it can make on its own; `rules` holds the
//! rules that relate two sections.

mod agent;
mod avoidance;
mod check;
mod clock;
mod design;
mod disturbance;
mod faults;
mod maneuvers;
mod mission;
mod mocap;
mod rules;
mod sensing;
mod start;
#[cfg(test)]
mod testing;
mod vehicle;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{parse_toml, read, ConfigError};
use crate::formation::Formation;

use check::positive;

// Every type keeps the path it had before the split: `skein_config::scenario::Fault`, ...
pub use agent::AgentOptions;
pub use avoidance::{Avoidance, AvoidanceMode, Escape};
pub use clock::{Clock, ClockMode};
pub use design::{DesignSettings, NORMALISATIONS};
pub use disturbance::{CommandScale, Disturbance, Downwash, Wind};
pub use faults::{Fault, OperatorFault};
pub use maneuvers::{
    default_leaders, Assemble, Feedforward, Maneuver, ManeuverKind, Path3, Steering, Trigger,
};
pub use mission::{Landing, Mission};
pub use mocap::{Mocap, Occlusion, OcclusionStyle, Window};
pub use sensing::{Imu, Sensing, SensingFrame, SensingSource, Yaw};
pub use start::Start;
pub use vehicle::{FirmwareKind, Quadrotor, Vehicle, VehicleModel};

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
    /// `[design]`: how gains are designed when no gains file is named.
    pub design: DesignSettings,
    /// Formation error below which a run counts as converged (default 0.01 = 1%).
    pub converged_threshold: f64,
    /// Scripted faults, in the order written.
    pub faults: Vec<Fault>,
    /// Every formation the mission flies: `formations[0]` is `formation`, the rest are the
    /// reshape targets of `maneuvers` in order (points already assigned to agents).
    pub formations: Vec<Formation>,
    /// `[[maneuvers]]`, in the order they run.
    pub maneuvers: Vec<Maneuver>,
    /// `[steering]`: who leads the maneuvers.
    pub steering: Steering,
}

/// The whole file as written; each section converts and checks its own part.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    formation: PathBuf,
    #[serde(default)]
    gains: Option<PathBuf>,
    duration_s: f64,
    #[serde(default)]
    seed: u64,
    start: start::RawStart,
    vehicle: vehicle::RawVehicle,
    #[serde(default)]
    sensing: sensing::RawSensing,
    #[serde(default)]
    mocap: Mocap,
    #[serde(default)]
    disturbance: disturbance::RawDisturbance,
    #[serde(default)]
    avoidance: avoidance::RawAvoidance,
    #[serde(default)]
    clock: clock::RawClock,
    #[serde(default)]
    mission: mission::RawMission,
    #[serde(default)]
    agent: agent::RawAgent,
    #[serde(default)]
    design: design::RawDesign,
    #[serde(default = "d_threshold")]
    converged_threshold: f64,
    #[serde(default)]
    faults: Vec<faults::RawFault>,
    #[serde(default)]
    maneuvers: Vec<maneuvers::RawManeuver>,
    #[serde(default)]
    steering: Option<maneuvers::RawSteering>,
}

fn d_threshold() -> f64 {
    0.01
}

impl Scenario {
    /// Whom agent `i` is measured against: its neighbours in every formation the mission
    /// flies (one graph without reshapes), ascending. The sensing service measures all of
    /// them; the agent's law uses those of the formation it holds now.
    pub fn sensing_neighbors(&self, i: usize) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .all_formations()
            .flat_map(|f| f.neighbors(i))
            .map(|j| j as u32)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// `formation`, then the reshape targets (`formations[1..]`): read through here, so a
    /// study that swaps `formation` after loading is still seen.
    pub fn all_formations(&self) -> impl Iterator<Item = &Formation> {
        std::iter::once(&self.formation).chain(self.formations.iter().skip(1))
    }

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
        let plan = maneuvers::check(path, dir, &formation, raw.maneuvers, raw.steering)?;
        let mut formations = vec![formation.clone()];
        formations.extend(plan.extra_formations.into_iter().map(|(_, f)| f));
        let scenario = Scenario {
            path: path.to_path_buf(),
            formation_path,
            formation,
            gains_path,
            duration_s: positive(path, "duration_s", raw.duration_s)?,
            seed: raw.seed,
            start: raw.start.check(path)?,
            vehicle: raw.vehicle.check(path)?,
            sensing: raw.sensing.check(path)?,
            mocap: {
                raw.mocap.check(path)?;
                raw.mocap
            },
            disturbance: raw.disturbance.check(path)?,
            avoidance: raw.avoidance.check(path)?,
            clock: raw.clock.check(path)?,
            mission: raw.mission.check(path)?,
            agent: raw.agent.check(path)?,
            design: raw.design.check(path)?,
            converged_threshold: positive(path, "converged_threshold", raw.converged_threshold)?,
            faults: faults::check(path, raw.faults)?,
            formations,
            maneuvers: plan.maneuvers,
            steering: plan.steering,
        };
        rules::check(&scenario)?;
        Ok(scenario)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{fails, fails_at, parses, setup, with, BASE};
    use super::*;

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

    #[test]
    fn top_level_fields() {
        let s = parses(&with(
            BASE,
            "",
            "gains='g.json'
converged_threshold=0.05",
        ));
        assert_eq!(s.gains_path, Some(s.path.parent().unwrap().join("g.json")));
        assert_eq!(s.formation_path, s.path.parent().unwrap().join("f.toml"));
        assert_eq!((s.duration_s, s.seed, s.converged_threshold), (10.0, 3, 0.05));
        fails(
            &BASE.replace("duration_s=10", "duration_s=0"),
            "duration_s",
            "must be positive, got 0",
        );
        fails(
            &with(BASE, "", "converged_threshold=-0.1"),
            "converged_threshold",
            "must be positive, got -0.1",
        );
        fails_at(&with(BASE, "", "colour='red'"), "colour");
        // serde reports a missing top-level key without a field path, but names the key.
        let err = setup(&BASE.replace("duration_s=10\n", "")).unwrap_err();
        assert!(err.message.starts_with("missing field `duration_s`"), "{err}");
        // A formation that cannot be read: the error names the formation file.
        let err = setup(&BASE.replace("'f.toml'", "'missing.toml'")).unwrap_err();
        assert!(err.file.ends_with("missing.toml"), "{err}");
    }

    /// Every `*.toml` under `dir`, recursively, sorted.
    fn toml_files(dir: &Path) -> Vec<PathBuf> {
        let mut found = Vec::new();
        for entry in std::fs::read_dir(dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                found.extend(toml_files(&p));
            } else if p.extension().is_some_and(|e| e == "toml") {
                found.push(p);
            }
        }
        found.sort();
        found
    }

    /// Every scenario under `examples/` parses, with the formation it names, so that an
    /// example a document points to (e.g. `pyramid/faults.toml`) cannot rot unseen.
    /// Formation files are TOML too: a file is a scenario if it has a `formation` key and a
    /// formation if it has `points` (a hardware file, with `[[radio]]`, is the CLI's to
    /// check); anything else fails here, so that a scenario missing
    /// its `formation` key is not skipped silently.
    #[test]
    fn every_example_parses() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let (mut scenarios, mut problems) = (Vec::new(), Vec::new());
        for p in toml_files(&root) {
            let text = std::fs::read_to_string(&p).unwrap();
            let table: toml::Table = match text.parse() {
                Ok(t) => t,
                Err(e) => {
                    problems.push(format!("{}: {e}", p.display()));
                    continue;
                }
            };
            let result = if table.contains_key("formation") {
                scenarios.push(p.strip_prefix(&root).unwrap().to_path_buf());
                Scenario::load(&p).map(drop)
            } else if table.contains_key("points") {
                Formation::load(&p).map(drop)
            } else if table.contains_key("radio") {
                // A hardware file (`skein up --hardware`): the CLI checks it, against its
                // scenario (cli/src/hardware.rs, `the_example_hardware_file_*`).
                continue;
            } else {
                problems.push(format!("{}: neither a scenario nor a formation", p.display()));
                continue;
            };
            if let Err(e) = result {
                problems.push(e.to_string());
            }
        }
        assert!(problems.is_empty(), "{}", problems.join("\n"));
        for expected in ["pyramid/faults.toml", "pyramid/vicon.toml", "swarm20/up.toml"] {
            assert!(
                scenarios.iter().any(|p| p.ends_with(expected)),
                "{expected} not found among {scenarios:?}"
            );
        }
    }
}
