//! A mission on real vehicles (`skein up SCENARIO --hardware HW.toml`), from the launcher's
//! side. No world runs: the radio bridges take off by themselves once their preflight
//! passes and every agent commands, so the launcher's part is the mission's clock, as the
//! world keeps it in simulation: once every vehicle flies, the formation phase lasts the
//! scenario's `duration_s` (or ends once the formation has stayed converged for `[mission]
//! hold_converged_s`); then the launcher sends the operator's land and waits until every
//! vehicle is down. A vehicle grounded on its own (its envelope, its link; the bridge's
//! swarm rule lands its process's others) ends the formation phase at once and the launcher
//! lands every bridge's vehicles. The formation error is judged on the mocap frames, as
//! the tests judge it: the scenario's body of each agent, every body tracked.
//!
//! [`HardwarePlan`] is what to start, already checked: `skein up` derives it from the
//! hardware file (`cli/src/hardware.rs`, which knows the bridges' file formats; this crate
//! does not link the radio bridge's USB stack into the router). [`HwMission`] is the clock,
//! pure; [`supervise_hardware`] the loop around it (telemetry and mocap in with the
//! observer's read-only login, land and e-stop out with the operator's, crashes reported,
//! Ctrl-C as in simulation).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use serde::{Deserialize, Serialize};
use skein_bus::zenoh;
use skein_config::Scenario;
use skein_protocol::{
    decode, encode, Keys, MocapFrame, OperatorAction, OperatorCmd, RadioPhase, RadioTelemetry,
};

use crate::mission::MissionSpec;
use crate::supervise::{operator_desk, Interrupts, Restarts};
use crate::swarm::{Member, Swarm};

/// After the land is sent, how long the vehicles may take to be down before the launcher
/// gives up waiting (the bridges still land what flies when they are stopped).
pub const LANDING_LIMIT_S: f64 = 60.0;

/// The land is sent again this often until every vehicle has taken it in.
const LAND_RESEND_S: f64 = 1.0;

pub const SUMMARY_FILE: &str = "hardware-summary.json";

/// A mocap bridge to start: `program` (next to `skein`) with `args` before the bus options.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapBridge {
    pub program: String,
    pub args: Vec<String>,
}

/// One radio bridge process: its name (log `bridge-<name>.log`) and its file's text.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeFile {
    pub name: String,
    pub text: String,
    /// The agents whose vehicles it flies.
    pub agents: Vec<u32>,
}

/// What `skein up --hardware` starts in the world's place, checked against the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct HardwarePlan {
    /// The hardware file it came from (copied into the run directory).
    pub file: std::path::PathBuf,
    /// "natnet", "qtm" or "external".
    pub mocap_source: String,
    /// `None`: someone else publishes the frames (with the `mocap` login).
    pub mocap: Option<MocapBridge>,
    pub bridges: Vec<BridgeFile>,
}

impl HardwarePlan {
    /// Write each bridge's file into `dir` (`bridge-<name>.toml`) and a copy of the
    /// hardware file; the bridge files' absolute paths, in the order of `bridges`.
    pub fn write(&self, dir: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
        use anyhow::Context;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        if self.file.is_file() {
            std::fs::copy(&self.file, dir.join("hardware.toml"))
                .with_context(|| format!("copying {}", self.file.display()))?;
        }
        let mut out = Vec::new();
        for b in &self.bridges {
            let p = dir.join(format!("bridge-{}.toml", b.name));
            let text = format!(
                "# Written by `skein up --hardware` from {}: radio bridge process {:?}.\n{}",
                self.file.display(),
                b.name,
                b.text
            );
            std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
            out.push(std::path::absolute(&p)?);
        }
        Ok(out)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HwPhase {
    /// Until every vehicle flies.
    Waiting,
    /// Every vehicle flew: the formation phase.
    Formation,
    /// The land was sent.
    Landing,
    /// Every vehicle is down.
    Done,
}

/// What the loop must do after a [`HwMission::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Nothing,
    /// Every vehicle flies now.
    SwarmUp,
    /// Send (or send again) the operator's land.
    Land,
    /// Every vehicle is down.
    Done,
}

/// The mission's clock on hardware; times are seconds on any one clock.
#[derive(Debug, Clone)]
pub struct HwMission {
    agents: Vec<u32>,
    duration_s: f64,
    hold_converged_s: Option<f64>,
    threshold: f64,
    pub phase: HwPhase,
    /// "converged", "duration", "grounded", "interrupted" (Ctrl-C), "bridge-exited".
    pub end_reason: Option<String>,
    pub flying_at: Option<f64>,
    pub formation_end_at: Option<f64>,
    /// From every vehicle flying to the error's last drop below the threshold.
    pub time_to_converge_s: Option<f64>,
    /// The formation error when the formation phase ended.
    pub end_error: Option<f64>,
    converged_since: Option<f64>,
    last_land: Option<f64>,
}

fn grounded(p: RadioPhase) -> bool {
    matches!(p, RadioPhase::Landing | RadioPhase::Landed | RadioPhase::Stopped)
}

fn down(p: RadioPhase) -> bool {
    matches!(p, RadioPhase::Landed | RadioPhase::Stopped)
}

impl HwMission {
    pub fn new(scenario: &Scenario) -> HwMission {
        HwMission::with(
            scenario.formation.n(),
            scenario.duration_s,
            scenario.mission.hold_converged_s,
            scenario.converged_threshold,
        )
    }

    /// `n` agents, the formation phase's `duration_s`, `[mission] hold_converged_s` and the
    /// convergence threshold.
    pub fn with(n: usize, duration_s: f64, hold_converged_s: Option<f64>, threshold: f64) -> HwMission {
        HwMission {
            agents: (0..n as u32).collect(),
            duration_s,
            hold_converged_s,
            threshold,
            phase: HwPhase::Waiting,
            end_reason: None,
            flying_at: None,
            formation_end_at: None,
            time_to_converge_s: None,
            end_error: None,
            converged_since: None,
            last_land: None,
        }
    }

    /// Every agent's vehicle in `phases` satisfies `f` (an agent no telemetry lists yet does not).
    fn all(&self, phases: &BTreeMap<u32, RadioPhase>, f: impl Fn(RadioPhase) -> bool) -> bool {
        self.agents.iter().all(|a| phases.get(a).is_some_and(|p| f(*p)))
    }

    /// End the formation phase (or the wait) at `t` for `why`: land everyone.
    pub fn end(&mut self, t: f64, why: &str, error: Option<f64>) -> Step {
        if !matches!(self.phase, HwPhase::Waiting | HwPhase::Formation) {
            return Step::Nothing;
        }
        self.phase = HwPhase::Landing;
        self.end_reason = Some(why.to_owned());
        self.formation_end_at = Some(t);
        self.end_error = error;
        self.last_land = Some(t);
        Step::Land
    }

    /// The formation ended converged: its error then was below the threshold.
    pub fn converged(&self) -> bool {
        self.end_error.is_some_and(|e| e < self.threshold)
    }

    /// At `t`, with each vehicle's latest phase (from the bridges' telemetry) and the
    /// formation error of the latest mocap frame (`None` unless every body is tracked).
    pub fn step(&mut self, t: f64, phases: &BTreeMap<u32, RadioPhase>, error: Option<f64>) -> Step {
        match self.phase {
            HwPhase::Waiting => {
                if self.all(phases, |p| p == RadioPhase::Flying) {
                    self.phase = HwPhase::Formation;
                    self.flying_at = Some(t);
                    return Step::SwarmUp;
                }
                // A take-off that failed, or a vehicle landed before the others flew.
                if self
                    .agents
                    .iter()
                    .any(|a| phases.get(a).is_some_and(|p| grounded(*p)))
                {
                    return self.end(t, "grounded", error);
                }
                Step::Nothing
            }
            HwPhase::Formation => {
                if self
                    .agents
                    .iter()
                    .any(|a| phases.get(a).is_some_and(|p| grounded(*p)))
                {
                    return self.end(t, "grounded", error);
                }
                let since = self.flying_at.unwrap_or(t);
                match error {
                    Some(e) if e < self.threshold => {
                        if self.converged_since.is_none() {
                            self.converged_since = Some(t);
                            self.time_to_converge_s = Some(t - since);
                        }
                    }
                    _ => self.converged_since = None,
                }
                if let (Some(h), Some(c)) = (self.hold_converged_s, self.converged_since) {
                    if t - c >= h {
                        return self.end(t, "converged", error);
                    }
                }
                if t - since >= self.duration_s {
                    return self.end(t, "duration", error);
                }
                Step::Nothing
            }
            HwPhase::Landing => {
                if self.all(phases, down) {
                    self.phase = HwPhase::Done;
                    return Step::Done;
                }
                let taken = self.all(phases, grounded);
                if !taken && self.last_land.is_none_or(|l| t - l >= LAND_RESEND_S) {
                    self.last_land = Some(t);
                    return Step::Land;
                }
                Step::Nothing
            }
            HwPhase::Done => Step::Nothing,
        }
    }
}

/// One vehicle at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleEnd {
    pub agent: u32,
    /// The bridge's last word: "Landed", "Stopped", ... ("unknown": no telemetry heard).
    pub phase: String,
    pub reason: String,
}

/// `DIR/hardware-summary.json`: what the launcher saw of a mission on hardware. Positions
/// and errors are the mocap's; nothing here is ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HardwareSummary {
    pub scenario: String,
    pub hardware: String,
    /// "natnet", "qtm" or "external".
    pub mocap: String,
    pub agents: usize,
    /// The radio bridge processes, by name.
    pub bridges: Vec<String>,
    /// "converged", "duration", "grounded", "interrupted", "bridge-exited", or "" if the
    /// vehicles never flew.
    pub end_reason: String,
    /// From the launch to every vehicle flying.
    pub flying_after_s: Option<f64>,
    /// The formation phase's length.
    pub formation_s: Option<f64>,
    /// The formation error (mocap) when the formation phase ended was below the threshold.
    pub converged: bool,
    pub formation_error: Option<f64>,
    pub converged_threshold: f64,
    pub time_to_converge_s: Option<f64>,
    /// Smallest distance between two tracked bodies in any mocap frame heard.
    pub min_separation_m: Option<f64>,
    /// Mocap positions by agent at the end of the formation phase (`None`: not tracked).
    pub final_positions: Vec<Option<[f64; 3]>>,
    /// Mocap positions by agent at the end.
    pub landed_positions: Vec<Option<[f64; 3]>>,
    /// Every vehicle's bridge said Landed or Stopped.
    pub all_down: bool,
    pub vehicles: Vec<VehicleEnd>,
    pub mocap_frames: u64,
    /// Members that exited before the end, with how.
    pub early_exits: Vec<String>,
    pub wall_time_s: f64,
}

/// What the launcher hears on hardware.
#[derive(Default)]
struct Heard {
    telemetry: BTreeMap<u32, RadioTelemetry>,
    /// The latest frame's position of each agent's body (`None`: not tracked in it).
    positions: Vec<Option<[f64; 3]>>,
    frames: u64,
    min_separation: Option<f64>,
}

impl Heard {
    fn phases(&self) -> BTreeMap<u32, RadioPhase> {
        self.telemetry
            .values()
            .flat_map(|t| &t.vehicles)
            .map(|v| (v.agent, v.phase))
            .collect()
    }
}

/// Subscriptions of the listening session, kept alive as long as this is.
struct Ears {
    heard: Arc<Mutex<Heard>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Ears {
    async fn open(session: &zenoh::Session, keys: &Keys, scenario: &Scenario) -> anyhow::Result<Ears> {
        let n = scenario.formation.n();
        let heard = Arc::new(Mutex::new(Heard {
            positions: vec![None; n],
            ..Heard::default()
        }));
        let sink = heard.clone();
        let telemetry = session
            .declare_subscriber(format!("{}/radio/*/telemetry", keys.prefix()))
            .callback(move |s| {
                if let Ok(t) = decode::<RadioTelemetry>(&s.payload().to_bytes()) {
                    sink.lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .telemetry
                        .insert(t.radio, t);
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe to the radio telemetry: {e}"))?;
        let sink = heard.clone();
        let mocap = scenario.mocap.clone();
        let frames = session
            .declare_subscriber(keys.mocap_frame())
            .callback(move |s| {
                let Ok(f) = decode::<MocapFrame>(&s.payload().to_bytes()) else {
                    return;
                };
                let mut pos = vec![None; n];
                for b in f.bodies.iter().filter(|b| !b.occluded) {
                    if let Some(a) = mocap.agent_of(&b.name).filter(|a| (*a as usize) < n) {
                        pos[a as usize] = Some(b.position);
                    }
                }
                let tracked: Vec<[f64; 3]> = pos.iter().flatten().copied().collect();
                let mut h = sink.lock().unwrap_or_else(|e| e.into_inner());
                for (i, p) in tracked.iter().enumerate() {
                    for q in &tracked[i + 1..] {
                        let d =
                            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                        if h.min_separation.is_none_or(|m| d < m) {
                            h.min_separation = Some(d);
                        }
                    }
                }
                h.positions = pos;
                h.frames += 1;
            })
            .await
            .map_err(|e| anyhow!("subscribe to the mocap frames: {e}"))?;
        Ok(Ears {
            heard,
            _subs: vec![telemetry, frames],
        })
    }

    fn heard(&self) -> std::sync::MutexGuard<'_, Heard> {
        self.heard.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// From the members' start to every vehicle down (or the landing limit): the mission's
/// clock, crashes, Ctrl-C. Writes and returns the summary.
#[allow(clippy::too_many_arguments)]
pub async fn supervise_hardware(
    spec: &MissionSpec,
    hw: &HardwarePlan,
    keys: &Keys,
    endpoint: &str,
    session: &zenoh::Session,
    listen: &zenoh::Session,
    swarm: &mut Swarm,
) -> anyhow::Result<HardwareSummary> {
    let scenario = &spec.scenario;
    let n = scenario.formation.n();
    let ears = Ears::open(listen, keys, scenario).await?;
    let operator = operator_desk(spec, keys, endpoint, session, n).await?;
    let put = |action: OperatorAction, seq: u64| {
        let payload = encode(&OperatorCmd { seq, action });
        let op = &operator;
        async move {
            let _ = op.put(payload).await;
        }
    };

    let mut mission = HwMission::new(scenario);
    let mut seq = 0u64;
    let mut interrupts = Interrupts::default();
    let mut restarts = Restarts::default();
    let mut early_exits: Vec<String> = Vec::new();
    let mut final_positions: Vec<Option<[f64; 3]>> = vec![None; n];
    let mut last_progress = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    use tokio::signal::unix::{signal, SignalKind};
    let mut interrupt = signal(SignalKind::interrupt())?;
    let mut terminate = signal(SignalKind::terminate())?;
    let error_of = |pos: &[Option<[f64; 3]>]| -> Option<f64> {
        let p: Option<Vec<[f64; 3]>> = pos.iter().copied().collect();
        p.map(|p| skein_config::geometry::formation_error(&p, &scenario.formation.points))
    };
    loop {
        let interrupted = tokio::select! {
            _ = interrupt.recv() => true,
            _ = terminate.recv() => true,
            _ = tick.tick() => false,
        };
        let t = spec.t0.elapsed().as_secs_f64();
        let (phases, error, positions) = {
            let h = ears.heard();
            (h.phases(), error_of(&h.positions), h.positions.clone())
        };
        if interrupted {
            let flying = phases
                .values()
                .any(|p| !matches!(p, RadioPhase::Waiting | RadioPhase::Landed | RadioPhase::Stopped));
            let Some(action) = interrupts.next(flying) else {
                eprintln!("skein: stopping every process (the radio bridges land what flies first)");
                bail!("interrupted before the mission ended");
            };
            eprintln!("skein: {action:?} requested (Ctrl-C again for emergency stop, a third time to kill)");
            if mission.end(t, "interrupted", error) == Step::Land {
                final_positions = positions.clone();
            }
            seq += 1;
            put(action, seq).await;
            continue;
        }
        for exit in swarm.exited() {
            if exit.intended {
                continue;
            }
            let how = format!("{}; see {}", exit.status, exit.log.display());
            eprintln!("skein: the {} exited ({how})", exit.who);
            early_exits.push(format!("{}: {how}", exit.who));
            match exit.who {
                Member::Router if !spec.restart_crashed => {
                    bail!("the router exited during the mission (use --restart-crashed to restart it)")
                }
                Member::RadioBridge(_) | Member::MocapBridge => {
                    // Without its bridge a vehicle is in its firmware's hands, and without
                    // the mocap every vehicle soon is: land the rest now.
                    let step = mission.end(t, "bridge-exited", error);
                    if step == Step::Land {
                        final_positions = positions.clone();
                        seq += 1;
                        put(OperatorAction::Land, seq).await;
                    }
                }
                _ => {}
            }
            // Agents and the router come back with --restart-crashed; a bridge would find
            // its vehicles in the air, so it is not restarted.
            if spec.restart_crashed && matches!(exit.who, Member::Agent(_) | Member::Router) {
                restarts.schedule(exit.who, swarm);
            }
        }
        restarts.restart_due(swarm).await?;
        let before = mission.phase;
        match mission.step(t, &phases, error) {
            Step::SwarmUp => {
                if spec.announce || spec.progress {
                    println!("  swarm up: {n} vehicles flying after {t:.2} s");
                }
                if spec.announce {
                    println!("  router {endpoint}; run directory {}", spec.run_dir.display());
                    // `skein land` waits for a world's acknowledgement, which no world gives
                    // here: the launcher's own Ctrl-C is the operator's land.
                    println!("  Ctrl-C here lands every vehicle; `skein status` lists the agents");
                }
            }
            Step::Land => {
                if before != HwPhase::Landing {
                    final_positions = positions.clone();
                    if spec.progress {
                        println!(
                            "  formation phase over ({}): landing every vehicle",
                            mission.end_reason.as_deref().unwrap_or("")
                        );
                    }
                }
                seq += 1;
                put(OperatorAction::Land, seq).await;
            }
            Step::Done => break,
            Step::Nothing => {}
        }
        if mission.phase == HwPhase::Landing
            && mission.formation_end_at.is_some_and(|e| t - e > LANDING_LIMIT_S)
        {
            eprintln!("skein: not every vehicle is down {LANDING_LIMIT_S} s after the land; stopping");
            break;
        }
        if spec.progress && last_progress.elapsed() >= Duration::from_secs(2) {
            last_progress = Instant::now();
            let flying = phases.values().filter(|p| **p == RadioPhase::Flying).count();
            let err = error.map_or("-".to_owned(), |e| format!("{:.2}%", e * 100.0));
            println!(
                "  t={t:.1}s {:?}: {flying}/{n} flying, formation error (mocap) {err}",
                mission.phase
            );
        }
    }

    let h = ears.heard();
    let last: BTreeMap<u32, (RadioPhase, String)> = h
        .telemetry
        .values()
        .flat_map(|t| &t.vehicles)
        .map(|v| (v.agent, (v.phase, v.reason.clone())))
        .collect();
    let vehicles: Vec<VehicleEnd> = (0..n as u32)
        .map(|a| match last.get(&a) {
            Some((p, r)) => VehicleEnd {
                agent: a,
                phase: format!("{p:?}"),
                reason: r.clone(),
            },
            None => VehicleEnd {
                agent: a,
                phase: "unknown".into(),
                reason: String::new(),
            },
        })
        .collect();
    let summary = HardwareSummary {
        scenario: scenario.path.display().to_string(),
        hardware: hw.file.display().to_string(),
        mocap: hw.mocap_source.clone(),
        agents: n,
        bridges: hw.bridges.iter().map(|b| b.name.clone()).collect(),
        end_reason: mission.end_reason.clone().unwrap_or_default(),
        flying_after_s: mission.flying_at,
        formation_s: mission
            .flying_at
            .zip(mission.formation_end_at)
            .map(|(a, b)| b - a),
        converged: mission.converged(),
        formation_error: mission.end_error,
        converged_threshold: scenario.converged_threshold,
        time_to_converge_s: mission.time_to_converge_s,
        min_separation_m: h.min_separation,
        final_positions,
        landed_positions: h.positions.clone(),
        all_down: mission.phase == HwPhase::Done,
        vehicles,
        mocap_frames: h.frames,
        early_exits,
        wall_time_s: spec.t0.elapsed().as_secs_f64(),
    };
    drop(h);
    let path = spec.run_dir.join(SUMMARY_FILE);
    let json = serde_json::to_string_pretty(&summary)? + "\n";
    std::fs::write(&path, json).map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Five agents, a 10 s formation phase, the default 1 % threshold.
    fn mission(hold_converged_s: Option<f64>) -> HwMission {
        HwMission::with(5, 10.0, hold_converged_s, 0.01)
    }

    fn all(p: RadioPhase) -> BTreeMap<u32, RadioPhase> {
        (0..5).map(|a| (a, p)).collect()
    }

    #[test]
    fn the_formation_phase_starts_when_every_vehicle_flies_and_lasts_the_duration() {
        let mut m = mission(None);
        let mut four = all(RadioPhase::Flying);
        four.insert(4, RadioPhase::TakingOff);
        assert_eq!(m.step(1.0, &four, None), Step::Nothing, "one still taking off");
        four.remove(&4);
        assert_eq!(m.step(1.5, &four, None), Step::Nothing, "one not heard yet");
        assert_eq!(m.step(2.0, &all(RadioPhase::Flying), None), Step::SwarmUp);
        assert_eq!(m.step(11.9, &all(RadioPhase::Flying), Some(0.5)), Step::Nothing);
        assert_eq!(m.step(12.0, &all(RadioPhase::Flying), Some(0.5)), Step::Land);
        assert_eq!(m.end_reason.as_deref(), Some("duration"));
        assert!(!m.converged(), "50% is not converged");
        assert_eq!(m.phase, HwPhase::Landing);
    }

    #[test]
    fn hold_converged_ends_it_once_the_error_stayed_below_the_threshold_that_long() {
        let mut m = mission(Some(2.0));
        let f = all(RadioPhase::Flying);
        m.step(0.0, &f, None);
        assert_eq!(m.step(1.0, &f, Some(0.005)), Step::Nothing);
        assert_eq!(
            m.step(2.0, &f, Some(0.02)),
            Step::Nothing,
            "out again: the hold restarts"
        );
        assert_eq!(m.step(3.0, &f, Some(0.005)), Step::Nothing);
        assert_eq!(m.step(4.9, &f, Some(0.004)), Step::Nothing);
        assert_eq!(
            m.step(4.95, &f, None),
            Step::Nothing,
            "a frame with a body missing is no error"
        );
        assert_eq!(
            m.step(5.0, &f, Some(0.004)),
            Step::Nothing,
            "and restarts the hold"
        );
        assert_eq!(m.step(7.0, &f, Some(0.004)), Step::Land);
        assert_eq!(m.end_reason.as_deref(), Some("converged"));
        assert!(m.converged());
        assert_eq!(m.time_to_converge_s, Some(5.0));
    }

    #[test]
    fn landing_resends_until_taken_in_and_is_done_when_every_vehicle_is_down() {
        let mut m = mission(None);
        let f = all(RadioPhase::Flying);
        m.step(0.0, &f, None);
        assert_eq!(m.end(1.0, "interrupted", Some(0.1)), Step::Land);
        assert_eq!(m.end(1.1, "interrupted", None), Step::Nothing, "once");
        assert_eq!(m.step(1.5, &f, None), Step::Nothing);
        assert_eq!(
            m.step(2.0, &f, None),
            Step::Land,
            "not taken in after a second: again"
        );
        let mut landing = all(RadioPhase::Landing);
        assert_eq!(m.step(3.5, &landing, None), Step::Nothing, "taken in");
        landing.insert(2, RadioPhase::Landed);
        assert_eq!(m.step(4.0, &landing, None), Step::Nothing);
        let mut end = all(RadioPhase::Landed);
        end.insert(3, RadioPhase::Stopped);
        assert_eq!(m.step(5.0, &end, None), Step::Done);
        assert_eq!(m.end_reason.as_deref(), Some("interrupted"));
    }

    #[test]
    fn a_vehicle_grounded_on_its_own_ends_the_formation_for_everyone() {
        let mut m = mission(None);
        let mut f = all(RadioPhase::Flying);
        m.step(0.0, &f, None);
        f.insert(1, RadioPhase::Holding);
        assert_eq!(
            m.step(1.0, &f, None),
            Step::Nothing,
            "a hand-over is not a landing"
        );
        f.insert(1, RadioPhase::Landing);
        assert_eq!(m.step(2.0, &f, None), Step::Land);
        assert_eq!(m.end_reason.as_deref(), Some("grounded"));
        // Before every vehicle flew, too: a take-off that failed.
        let mut w = mission(None);
        let mut p = all(RadioPhase::Waiting);
        assert_eq!(w.step(0.0, &p, None), Step::Nothing);
        p.insert(0, RadioPhase::Landing);
        assert_eq!(w.step(1.0, &p, None), Step::Land);
        assert_eq!(w.flying_at, None);
    }
}
