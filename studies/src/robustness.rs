//! `skein robustness`: the paper's robustness claims, one lock-step mission per setting
//! and law. Every row flies twice: with the paper's law (2) as its authors flew it, and
//! with Skein's defaults (see [`Law`]), so no one mistakes an extension for the paper's
//! result. Each row's scenario is written into its own directory, so it can be re-run
//! alone.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use skein_protocol::Summary;

use crate::mission::Mode;
use crate::setup::{mission, Law, Setup};

#[derive(Args)]
pub struct RobustnessArgs {
    /// Output directory: ROW/LAW/ per row and law, plus robustness.md and robustness.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Run only the rows whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
    /// Which laws: both (default), paper or skein.
    #[arg(long, default_value = "both")]
    pub law: String,
    /// Fly every row in this process (bit-identical to the process mode, much faster).
    #[arg(long)]
    pub in_process: bool,
    /// Fly every row with seeds 1..=N instead (random yaws and noise draws per seed) and
    /// count the outcomes per law: robustness-seeds.md / .json.
    #[arg(long)]
    pub seeds: Option<u64>,
    /// With --seeds: measurement noise (m per axis) for rows that have none. With exact
    /// measurements law (2) cannot leave the paper's level start; a little noise lets it.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
}

/// One row: a setting, what the paper claims for it, and the mission.
struct Row {
    group: &'static str,
    name: String,
    setting: String,
    claim: &'static str,
    setup: Setup,
}

fn row(group: &'static str, name: &str, setting: &str, claim: &'static str, setup: Setup) -> Row {
    Row {
        group,
        name: name.to_owned(),
        setting: setting.to_owned(),
        claim,
        setup,
    }
}

/// The paper's experiment: 5 agents, the square pyramid, a line on the ground, take-off
/// to 0.7 m, random yaws; up to 200 s of formation flight, ending once the error has
/// stayed below 1% for 5 s.
fn base() -> Setup {
    let mut s = Setup::new(5, "kinematic");
    s.duration_s = 200.0;
    s.hold_converged_s = Some(5.0);
    s
}

/// The authors' execution pipeline on a Crazyflie-like quadrotor (reference-code notes
/// 5.2-5.3): each loop turns u into a position step kp_ctrl T u = 0.3 u, saturated at
/// d_sat = 0.07 m, flown over 1 s (`goTo`), at the measured loop rate of about 6.5 Hz.
/// Here: measurements at 6.5 Hz, the agent's speed limit 0.07 / 0.3 (so saturating u and
/// then scaling it by 0.3 is the flown saturate-after-scaling), and the vehicle scales u
/// by 0.3, so it flies at most 0.07 m/s towards the step.
fn as_flown() -> Setup {
    let mut s = base();
    s.model = "quadrotor";
    s.max_speed = 0.07 / 0.3;
    s.duration_s = 300.0;
    s.sensing("rate_hz = 6.5")
        .disturbance("command_scale = { min = 0.3, max = 0.3, period_s = 1.0 }")
}

fn robustness_rows() -> Vec<Row> {
    let mut rows = vec![row(
        "baseline",
        "baseline",
        "kinematic, exact measurements",
        "converges",
        base(),
    )];
    for cm in [1.0, 5.0] {
        rows.push(row(
            "noise",
            &format!("noise-{cm}cm"),
            &format!("Gaussian noise {cm} cm per axis on every measurement"),
            "converges (to a neighbourhood)",
            base().sensing(&format!("noise_std = {}", cm / 100.0)),
        ));
    }
    let mut fo = base();
    fo.model = "first-order";
    rows.push(row(
        "unmodelled dynamics",
        "first-order",
        "first-order velocity response, tau 0.25 s, |a| <= 2 m/s^2",
        "converges",
        fo,
    ));
    let mut q = base();
    q.model = "quadrotor";
    rows.push(row(
        "unmodelled dynamics",
        "quadrotor",
        "Crazyflie rigid body, cascaded velocity/attitude/rate control, motor lag",
        "converges",
        q.clone(),
    ));
    rows.push(row(
        "unmodelled dynamics",
        "quadrotor-wind",
        "quadrotor + wind 0.5 m/s with 0.3 m/s gusts + downwash",
        "converges",
        q.clone().disturbance(
            "wind = { mean = [0.5, 0.0, 0.0], gust_std = 0.3, gust_tau_s = 1.0 }\ndownwash = {}",
        ),
    ));
    let mut sat = base();
    sat.max_speed = 0.1;
    rows.push(row(
        "input saturation",
        "saturation-norm",
        "|u| saturated at 0.1 m/s (agent and vehicle)",
        "converges",
        sat,
    ));
    rows.push(row(
        "input saturation",
        "saturation-axis",
        "each axis of u clamped to +-0.05 m/s (changes u's direction)",
        "converges",
        base().disturbance("command_axis_limit = 0.05"),
    ));
    for (min, max, period) in [(0.2, 1.5, 5.0), (0.05, 2.0, 1.0)] {
        rows.push(row(
            "positive scaling of u",
            &format!("scale-{min}-{max}"),
            &format!(
                "each agent's own u x s_i(t), s_i in [{min}, {max}], sinusoidal, period {}-{} s, own phase",
                period / 2.0,
                period * 2.0
            ),
            "converges",
            base().disturbance(&format!(
                "command_scale = {{ min = {min}, max = {max}, period_s = {period} }}"
            )),
        ));
    }
    for deg in [30, 60, 85] {
        rows.push(row(
            "rotation of u about z",
            &format!("rotation-{deg}"),
            &format!(
                "each agent's own u rotated about z, {}-{deg} degrees, own sign, period 2-10 s",
                deg / 2
            ),
            "converges",
            base().disturbance(&format!("command_rotation_deg = {deg}.0")),
        ));
    }
    for deg in [95, 120] {
        rows.push(row(
            "rotation of u about z",
            &format!("rotation-alike-{deg}"),
            &format!("every agent's u rotated {deg} degrees about z, alike"),
            "fails (> 90 degrees)",
            base().disturbance(&format!("command_rotation_deg = {deg}.0\nper_agent = false")),
        ));
    }
    for deg in [10, 30, 60, 85] {
        rows.push(row(
            "tilted gravity estimate",
            &format!("command-tilt-{deg}"),
            &format!("each agent's u rotated {deg} degrees about its own random horizontal axis (measurements level)"),
            "converges",
            base().disturbance(&format!("command_tilt_deg = {deg}.0")),
        ));
    }
    for (name, setting, imu) in [
        (
            "imu",
            "quadrotor, each agent's vertical from its own simulated IMU (complementary filter; accel bias 0.05 m/s^2, about 0.3 degrees; gyro bias 0.005 rad/s; noise)",
            "imu = {}",
        ),
        (
            "imu-bias-0.15",
            "as above, accel bias 0.15 m/s^2 (about 0.9 degrees off vertical)",
            "imu = { accel_bias = 0.15 }",
        ),
        (
            "imu-bias-0.5",
            "as above, accel bias 0.5 m/s^2 (about 2.9 degrees off vertical), gyro bias 0.02 rad/s",
            "imu = { accel_bias = 0.5, gyro_bias = 0.02 }",
        ),
    ] {
        rows.push(row(
            "tilted gravity estimate",
            name,
            setting,
            "converges",
            q.clone().sensing(imu),
        ));
    }
    for deg in [10, 30] {
        rows.push(row(
            "tilted frames",
            &format!("tilt-{deg}"),
            &format!(
                "every agent's whole frame held tilted {deg} degrees (random horizontal axis), measurements and u alike"
            ),
            "converges (a wrong gravity direction)",
            base().disturbance(&format!("frame_tilt_deg = {deg}.0")),
        ));
    }
    rows.push(row(
        "tilted frames",
        "vicon-body",
        "quadrotor, body-frame measurements through the fake Vicon (0.5 mm noise)",
        "converges",
        q.vicon("body"),
    ));
    // The paper's pyramid experiment, replayed as its authors ran it.
    rows.push(row(
        "the paper's experiment",
        "replay-exact",
        "pyramid, as flown (position steps 0.3 u <= 0.07 m at 6.5 Hz, quadrotor), exact measurements",
        "converges",
        as_flown(),
    ));
    for seed in 1..=10 {
        let mut s = as_flown().sensing("noise_std = 0.005");
        s.seed = seed;
        rows.push(row(
            "the paper's experiment",
            &format!("replay-noise-seed{seed}"),
            &format!("as above, 5 mm noise, seed {seed}"),
            "converges",
            s,
        ));
    }
    rows
}

/// How a mission ended, beyond converged or not: law (2) has two ways of not converging
/// that say why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Converged,
    /// At the formation's mirror image in z (below 1% against it). Law (2)'s kernel holds
    /// a vertical scaling of either sign, and distances cannot tell a formation from its
    /// mirror, so the mirror is an equilibrium of law (2).
    Mirror,
    /// Every vehicle still at one height (within 1 cm): from a level start with exact
    /// measurements, every vertical term of law (2) is zero, so the plane is invariant.
    Planar,
    Failed,
}

impl Outcome {
    fn of(s: &Summary, desired: &[[f64; 3]]) -> Outcome {
        if s.converged {
            return Outcome::Converged;
        }
        let p = &s.final_positions;
        if p.len() != desired.len() {
            return Outcome::Failed;
        }
        let (lo, hi) = p
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), q| (lo.min(q[2]), hi.max(q[2])));
        if hi - lo < 0.01 {
            return Outcome::Planar;
        }
        let mirrored: Vec<[f64; 3]> = desired.iter().map(|q| [q[0], q[1], -q[2]]).collect();
        // Looser than convergence: wind and gusts keep a formation a little off.
        if skein_config::geometry::formation_error(p, &mirrored) < 0.05 {
            return Outcome::Mirror;
        }
        Outcome::Failed
    }

    fn name(self) -> &'static str {
        match self {
            Outcome::Converged => "converged",
            Outcome::Mirror => "z-mirror",
            Outcome::Planar => "planar",
            Outcome::Failed => "failed",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Outcome::Converged => "yes",
            Outcome::Mirror => "**no** (z-mirror)",
            Outcome::Planar => "**no** (stayed planar)",
            Outcome::Failed => "**no**",
        }
    }
}

/// One law's outcome of one row, as a table cell.
fn cell(s: &Summary, o: Outcome) -> String {
    format!(
        "{} {:.3}% / {} / {:.3} m / {} / {}",
        o.label(),
        s.formation_error * 100.0,
        s.time_to_converge_s.map_or("-".into(), |t| format!("{t:.1} s")),
        s.min_separation_m,
        s.collisions,
        s.ground_contacts
    )
}

/// The verdict column: for which law the paper's claim (about convergence) holds, and for
/// law (2) why not when the reason is one of its own equilibria. Collisions are Skein's
/// concern, not a claim of the paper; the cells count them and the verdict notes them.
fn verdict(claim: &str, paper: Option<Outcome>, skein: Option<Outcome>) -> String {
    let converges = claim.starts_with("converges");
    if !converges && !claim.starts_with("fails") {
        return "no claim".into();
    }
    let holds = |o: Outcome| (o == Outcome::Converged) == converges;
    match (paper, skein) {
        (Some(p), Some(k)) => match (holds(p), holds(k)) {
            (true, true) => "holds for both".into(),
            (false, false) => "fails for both".into(),
            (true, false) => "holds for law (2) only".into(),
            (false, true) => match p {
                Outcome::Mirror => "holds with Skein's term only: law (2) ends upside down".into(),
                Outcome::Planar => {
                    "holds with Skein's term only: law (2) never leaves the take-off plane".into()
                }
                _ => "holds with Skein's extensions only".into(),
            },
        },
        (Some(o), None) | (None, Some(o)) => if holds(o) {
            "holds (one law run)"
        } else {
            "fails (one law run)"
        }
        .into(),
        (None, None) => "not run".into(),
    }
}

fn summary_json(s: &Summary, o: Outcome, run: &std::path::Path) -> serde_json::Value {
    serde_json::json!({
        "outcome": o.name(),
        "converged": s.converged, "formation_error": s.formation_error,
        "time_to_converge_s": s.time_to_converge_s, "min_separation_m": s.min_separation_m,
        "collisions": s.collisions, "ground_contacts": s.ground_contacts, "max_tilt_deg": s.max_tilt_deg,
        "max_gravity_error_deg": s.max_gravity_error_deg, "sim_time_s": s.sim_time_s,
        "run": run.display().to_string(),
    })
}

/// Fly one row with one law in `dir`; its summary and outcome.
fn fly_row(
    setup: &Setup,
    law: Law,
    dir: &std::path::Path,
    out: &std::path::Path,
    mode: Mode,
) -> anyhow::Result<(Summary, Outcome)> {
    let s = mission(&setup.clone().law(law), dir, out, mode)?;
    let desired = skein_config::Scenario::load(&dir.join("scenario.toml"))
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .formation
        .points;
    let o = Outcome::of(&s, &desired);
    Ok((s, o))
}

/// `--seeds N`: every row N times per law; counts of each outcome.
fn seeded(a: &RobustnessArgs, laws: &[Law], n: u64) -> anyhow::Result<ExitCode> {
    let mut table = String::new();
    writeln!(
        table,
        "| group | setting | the paper claims | law (2) as flown | Skein |"
    )?;
    writeln!(table, "|---|---|---|---|---|")?;
    print!("{table}");
    let mut json = Vec::new();
    for row in robustness_rows() {
        if a.only.as_ref().is_some_and(|o| !row.name.contains(o.as_str())) || row.name.contains("-seed") {
            continue;
        }
        let mut entry = serde_json::json!({
            "name": row.name, "group": row.group, "setting": row.setting, "claim": row.claim,
        });
        let mut cells = Vec::new();
        for law in [Law::Paper, Law::Skein] {
            if !laws.contains(&law) {
                cells.push("-".to_owned());
                continue;
            }
            let mut counts = std::collections::BTreeMap::<&str, u64>::new();
            let (mut worst, mut collisions, mut ground, mut times) = (0.0f64, 0u64, 0u64, Vec::new());
            for seed in 1..=n {
                let mut setup = row.setup.clone();
                setup.seed = seed;
                if a.noise > 0.0 && !setup.sensing.contains("noise_std") && !setup.sensing.contains("vicon") {
                    setup = setup.sensing(&format!("noise_std = {}", a.noise));
                }
                let dir = a.out.join(&row.name).join(format!("{}-seed{seed}", law.name()));
                let (s, o) = fly_row(&setup, law, &dir, &a.out, Mode::from_flag(a.in_process))?;
                *counts.entry(o.name()).or_default() += 1;
                collisions += s.collisions;
                ground += s.ground_contacts;
                if o == Outcome::Converged {
                    worst = worst.max(s.formation_error);
                    times.extend(s.time_to_converge_s);
                }
            }
            let c = counts.get("converged").copied().unwrap_or(0);
            let others: Vec<String> = ["z-mirror", "planar", "failed"]
                .iter()
                .filter_map(|k| counts.get(k).map(|v| format!("{v} {k}")))
                .collect();
            times.sort_by(f64::total_cmp);
            let median = times
                .get(times.len() / 2)
                .map_or("-".into(), |t| format!("{t:.1} s"));
            cells.push(format!(
                "{c}/{n}{} / worst {:.3}% / median {median} / {collisions} collisions / {ground} ground contacts",
                if others.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", others.join(", "))
                },
                worst * 100.0
            ));
            entry[law.name()] = serde_json::json!({
                "seeds": n, "outcomes": counts, "worst_converged_error": worst,
                "collisions": collisions, "ground_contacts": ground, "median_time_to_converge_s": times.get(times.len() / 2),
            });
        }
        let line = format!(
            "| {} | {} | {} | {} | {} |",
            row.group,
            row.setting.replace('|', "\\|"),
            row.claim,
            cells[0],
            cells[1]
        );
        println!("{line}");
        writeln!(table, "{line}")?;
        json.push(entry);
    }
    std::fs::write(a.out.join("robustness-seeds.md"), &table)?;
    std::fs::write(
        a.out.join("robustness-seeds.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    println!("each cell: converged/seeds (other outcomes) / worst error of the converged / median time to converge / collisions / ground contacts, summed");
    println!("written: {}", a.out.join("robustness-seeds.md").display());
    Ok(ExitCode::SUCCESS)
}

pub fn main(a: RobustnessArgs) -> anyhow::Result<ExitCode> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let laws: Vec<Law> = match a.law.as_str() {
        "both" => vec![Law::Paper, Law::Skein],
        "paper" => vec![Law::Paper],
        "skein" => vec![Law::Skein],
        other => anyhow::bail!("--law {other}: expected both, paper or skein"),
    };
    if let Some(n) = a.seeds {
        anyhow::ensure!(n > 0, "--seeds must be at least 1");
        anyhow::ensure!(
            a.noise >= 0.0 && a.noise.is_finite(),
            "--noise must be a finite number >= 0"
        );
        return seeded(&a, &laws, n);
    }
    let mut table = String::new();
    writeln!(
        table,
        "| group | setting | the paper claims | law (2) as flown | Skein | verdict |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|")?;
    print!("{table}");
    let mut json = Vec::new();
    for row in robustness_rows() {
        if a.only.as_ref().is_some_and(|o| !row.name.contains(o.as_str())) {
            continue;
        }
        let mut outcome: [Option<(Summary, Outcome)>; 2] = [None, None];
        let mut entry = serde_json::json!({
            "name": row.name, "group": row.group, "setting": row.setting, "claim": row.claim,
        });
        for (k, law) in [Law::Paper, Law::Skein].into_iter().enumerate() {
            if !laws.contains(&law) {
                continue;
            }
            let dir = a.out.join(&row.name).join(law.name());
            let (s, o) = fly_row(&row.setup, law, &dir, &a.out, Mode::from_flag(a.in_process))?;
            entry[law.name()] = summary_json(&s, o, &dir.join("run"));
            outcome[k] = Some((s, o));
        }
        let v = verdict(
            row.claim,
            outcome[0].as_ref().map(|o| o.1),
            outcome[1].as_ref().map(|o| o.1),
        );
        let collided: Vec<&str> = [Law::Paper, Law::Skein]
            .iter()
            .zip(&outcome)
            .filter(|(_, o)| o.as_ref().is_some_and(|(s, _)| s.collisions > 0))
            .map(|(l, _)| l.name())
            .collect();
        let v = if collided.is_empty() {
            v
        } else {
            format!("{v}; collisions ({})", collided.join(", "))
        };
        entry["verdict"] = v.clone().into();
        let line = format!(
            "| {} | {} | {} | {} | {} | {v} |",
            row.group,
            row.setting.replace('|', "\\|"),
            row.claim,
            outcome[0].as_ref().map_or("-".into(), |(s, o)| cell(s, *o)),
            outcome[1].as_ref().map_or("-".into(), |(s, o)| cell(s, *o)),
        );
        println!("{line}");
        writeln!(table, "{line}")?;
        json.push(entry);
    }
    std::fs::write(a.out.join("robustness.md"), &table)?;
    std::fs::write(
        a.out.join("robustness.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    println!("each cell: converged, final error / time to converge / smallest separation / collisions / ground contacts");
    println!("written: {}", a.out.join("robustness.md").display());
    Ok(ExitCode::SUCCESS)
}
