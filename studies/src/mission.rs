//! Flying one study mission, either way: as real processes over Zenoh (`skein-deploy`,
//! the product) or in one process (`skein-harness`, bit-identical in lock-step and much
//! faster). And the gains it flies with.

use std::path::{Path, PathBuf};

use anyhow::Context;
use skein_config::Scenario;
use skein_deploy::{run_mission, MissionSpec, ObserverOptions};
use skein_designer::{design, DesignOptions};
use skein_protocol::Summary;

/// How a study flies its missions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// One OS process per agent, a world, a router: what flies.
    Processes,
    /// The whole closed loop in this process.
    InProcess,
}

impl Mode {
    pub fn from_flag(in_process: bool) -> Mode {
        if in_process {
            Mode::InProcess
        } else {
            Mode::Processes
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Processes => "processes",
            Mode::InProcess => "in-process",
        }
    }
}

/// Fly `scenario` with the gains at `gains`; the run's files go to `dir`. A study flies
/// many missions: no recorder next to them.
pub fn fly(scenario: Scenario, gains: &Path, dir: &Path, mode: Mode) -> anyhow::Result<Summary> {
    match mode {
        Mode::Processes => {
            let mut spec = MissionSpec::new(scenario, gains.to_path_buf(), dir.to_path_buf(), "study".into());
            spec.observer = ObserverOptions::off();
            execute(spec)
        }
        Mode::InProcess => {
            let o = skein_harness::run_file(scenario, gains)?;
            skein_sim::outputs::write(dir, &o.summary, None)?;
            Ok(o.summary)
        }
    }
}

/// Run one mission as processes, warning about agents that exited early or restarts.
pub fn execute(spec: MissionSpec) -> anyhow::Result<Summary> {
    let out = &spec.run_dir;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let outcome = rt.block_on(run_mission(spec))?;
    for (id, how) in &outcome.early_exits {
        println!("  warning: agent {id} exited early: {how}");
    }
    for (who, k) in &outcome.restarts {
        println!("  warning: the {who} was restarted {k} time(s)");
    }
    Ok(outcome.summary)
}

/// The designer's options a scenario's `[design]` asks for.
pub fn design_options(scenario: &Scenario) -> anyhow::Result<DesignOptions> {
    let d = &scenario.design;
    Ok(DesignOptions {
        normalisation: d
            .normalisation
            .parse()
            .map_err(|e: String| anyhow::anyhow!("{}: design.normalisation: {e}", scenario.path.display()))?,
        scale_gain: d.scale_gain,
        vertical_gain: d.vertical_gain,
        ..DesignOptions::default()
    })
}

/// Design gains for `formation` and write them to `out`; returns the printable report.
pub fn design_to(
    formation: &skein_config::Formation,
    opts: &DesignOptions,
    out: &Path,
) -> anyhow::Result<skein_designer::Report> {
    let spinner =
        skein_deploy::progress::Spinner::new(format!("designing gains for {} agents (SDP)", formation.n()));
    let d = design(formation, opts);
    spinner.finish();
    let d = d?;
    d.gains
        .write(out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(d.report)
}

/// The gains to fly: `gains`, else the scenario's `gains`, else designed now into
/// `out/gains.json`. A scenario that reshapes (`[[maneuvers]] kind = "reshape"`) also needs
/// the gains of every formation it reshapes to: they are designed now and written with the
/// first formation's into `out/gains.json`, unless the file already has them.
pub fn resolve_gains(
    scenario: &Scenario,
    gains: Option<PathBuf>,
    out: &Path,
    progress: bool,
) -> anyhow::Result<PathBuf> {
    let base = resolve_base_gains(scenario, gains, out, progress)?;
    let extra = scenario.formations.len().saturating_sub(1);
    if extra == 0 {
        return Ok(base);
    }
    let mut file = skein_config::GainsFile::load(&base).map_err(|e| anyhow::anyhow!("{e}"))?;
    if file.reshapes.len() == extra {
        return Ok(base);
    }
    if !file.reshapes.is_empty() {
        anyhow::bail!(
            "{}: has gains for {} reshape formations but the scenario's maneuvers reshape to {extra}",
            base.display(),
            file.reshapes.len()
        );
    }
    let opts = design_options(scenario)?;
    for f in scenario.formations.iter().skip(1) {
        let spinner =
            skein_deploy::progress::Spinner::new(format!("designing gains for reshape `{}` (SDP)", f.name));
        let d = design(f, &opts);
        spinner.finish();
        let d = d.with_context(|| format!("designing gains for the reshape to `{}`", f.name))?;
        if d.gains.normalisation != file.normalisation {
            anyhow::bail!(
                "{}: its normalisation `{}` differs from the scenario's `[design]` `{}`, which the reshape gains use",
                base.display(),
                file.normalisation,
                d.gains.normalisation
            );
        }
        if progress {
            println!("  reshape `{}`: lambda_min {:.4}", f.name, d.gains.lambda_min);
        }
        file.reshapes.push(skein_config::ReshapeGains {
            formation: f.name.clone(),
            lambda_min: d.gains.lambda_min,
            k_d: d.gains.k_d,
            k_v: d.gains.k_v,
            agents: d.gains.agents,
        });
    }
    let p = out.join("gains.json");
    file.write(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

fn resolve_base_gains(
    scenario: &Scenario,
    gains: Option<PathBuf>,
    out: &Path,
    progress: bool,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    match gains.or_else(|| scenario.gains_path.clone()) {
        Some(g) => {
            // Fail here, with the file's own message, rather than in N agent logs.
            let file = skein_config::GainsFile::load(&g).map_err(|e| anyhow::anyhow!("{e}"))?;
            if file.agents.len() != scenario.formation.n() {
                anyhow::bail!(
                    "{}: has {} agents but the formation has {}",
                    g.display(),
                    file.agents.len(),
                    scenario.formation.n()
                );
            }
            Ok(g)
        }
        None => {
            let p = out.join("gains.json");
            let report = design_to(&scenario.formation, &design_options(scenario)?, &p)
                .with_context(|| format!("designing gains for {}", scenario.formation_path.display()))?;
            if progress {
                println!(
                    "  gains designed: {}",
                    report.to_string().lines().nth(1).unwrap_or_default()
                );
            }
            Ok(p)
        }
    }
}
