//! A study's mission set-up as scenario-file text: the paper's start (a line on the
//! ground, take-off to 0.7 m), the pyramid for 5 agents or stacked pentagon rings for
//! more, with the sensing, mocap and disturbance lines a row needs. Every row is written
//! as a scenario file, so it can be re-run alone with `skein run DIR/<row>/scenario.toml`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use skein_config::Scenario;
use skein_protocol::Summary;

use crate::mission::{fly, resolve_gains, Mode};

/// One mission's set-up, as scenario-file text.
#[derive(Clone)]
pub struct Setup {
    pub agents: usize,
    pub model: &'static str,
    pub max_speed: f64,
    /// Extra lines for `[sensing]` (source, frame, noise, ...).
    pub sensing: String,
    /// Lines for `[mocap]` (vicon source only).
    pub mocap: String,
    /// Lines for `[disturbance]`.
    pub disturbance: String,
    pub duration_s: f64,
    pub hold_converged_s: Option<f64>,
    /// Which control law and set-up around it the mission flies.
    pub law: Law,
    pub seed: u64,
}

/// The two systems a study compares. Every result names the one it ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// The paper as its authors flew it: law (2) exactly (no vertical-offset term), the
    /// gains of their experiment code (`[design] normalisation = "flown"`: the spectral-norm
    /// bound, the largest entry scaled to 1, `scale_gain = 0.3`: k_d = 0.3 Kd), and
    /// their avoidance (50 headings, stop when blocked, radius 0.45 m, activation 0.55 m).
    Paper,
    /// Skein's defaults: law (2) plus the vertical-offset term, trace-normalised gains
    /// with k_d = k_v = 0.2 lambda_min, exact-tangent cylinders with the climb escape.
    Skein,
}

impl Law {
    pub fn name(self) -> &'static str {
        match self {
            Law::Paper => "paper",
            Law::Skein => "skein",
        }
    }

    /// The scenario sections that make the law: `(section, lines)`.
    fn sections(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Law::Paper => &[
                ("agent", "vertical_term = false"),
                ("design", "normalisation = \"flown\"\nscale_gain = 0.3"),
                (
                    "avoidance",
                    "mode = \"grid\"\nescape = \"none\"\nradius = 0.45\nactivation = 0.55",
                ),
            ],
            Law::Skein => &[],
        }
    }
}

impl Setup {
    pub fn new(agents: usize, model: &'static str) -> Setup {
        Setup {
            agents,
            model,
            max_speed: 0.5,
            sensing: String::new(),
            mocap: String::new(),
            disturbance: String::new(),
            duration_s: 60.0,
            hold_converged_s: None,
            law: Law::Skein,
            seed: 7,
        }
    }

    pub fn law(mut self, law: Law) -> Setup {
        self.law = law;
        self
    }

    pub fn sensing(mut self, s: &str) -> Setup {
        self.sensing.push_str(s);
        self.sensing.push('\n');
        self
    }

    pub fn disturbance(mut self, s: &str) -> Setup {
        self.disturbance.push_str(s);
        self.disturbance.push('\n');
        self
    }

    /// Through the fake Vicon with realistic mocap: 100 Hz, 0.5 mm and 0.1 degree noise,
    /// 4 ms latency plus up to 1 ms jitter.
    pub fn vicon(mut self, frame: &str) -> Setup {
        self.sensing
            .push_str(&format!("source = \"vicon\"\nframe = \"{frame}\"\n"));
        self.mocap = "rate_hz = 100.0\nnoise_std = 0.0005\nrotation_noise_deg = 0.1\nlatency_s = 0.004\njitter_s = 0.001\n".into();
        self
    }

    /// Write `dir/scenario.toml` and its formation; returns the scenario path.
    pub fn write(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("formation.toml"), formation(self.agents))?;
        // The paper's start: a line on the ground, 0.5 m apart; take off to 0.7 m.
        let starts: Vec<String> = (0..self.agents)
            .map(|i| {
                format!(
                    "[{:.2}, 1.5, 0.0]",
                    (self.agents as f64 - 1.0) / 4.0 - i as f64 * 0.5
                )
            })
            .collect();
        let mut t = String::new();
        writeln!(
            t,
            "formation = \"formation.toml\"\nduration_s = {}\nseed = {}\n",
            self.duration_s, self.seed
        )?;
        writeln!(t, "[start]\npositions = [{}]\n", starts.join(", "))?;
        writeln!(
            t,
            "[vehicle]\nmodel = \"{}\"\nmax_speed = {}\nradius = 0.1\n",
            self.model, self.max_speed
        )?;
        writeln!(t, "[sensing]\nyaw = \"random\"\n{}", self.sensing)?;
        if !self.mocap.is_empty() {
            writeln!(t, "[mocap]\n{}", self.mocap)?;
        }
        if !self.disturbance.is_empty() {
            writeln!(t, "[disturbance]\n{}", self.disturbance)?;
        }
        writeln!(t, "[clock]\nmode = \"lockstep\"\nrate_hz = 50.0\n")?;
        writeln!(t, "[mission]\ntakeoff_height = 0.7")?;
        if let Some(h) = self.hold_converged_s {
            writeln!(t, "hold_converged_s = {h}")?;
        }
        for (section, lines) in self.law.sections() {
            writeln!(t, "\n[{section}]\n{lines}")?;
        }
        let p = dir.join("scenario.toml");
        std::fs::write(&p, t)?;
        Ok(p)
    }
}

/// The paper's square pyramid for 5 agents; for other sizes, stacked rings of 5 (a
/// pentagon per layer, each layer turned by 36 degrees), complete sensing graph.
fn formation(n: usize) -> String {
    if n == 5 {
        return include_str!("../../examples/pyramid/pyramid.toml").to_owned();
    }
    let pts: Vec<String> = (0..n)
        .map(|i| {
            let layer = (i / 5) as f64;
            let a = (i % 5) as f64 * 72f64.to_radians() + layer * 36f64.to_radians();
            format!("[{:.4}, {:.4}, {:.4}]", a.cos(), a.sin(), layer * 0.8)
        })
        .collect();
    format!(
        "name = \"rings-{n}\"\npoints = [{}]\ngraph = \"complete\"\n",
        pts.join(", ")
    )
}

/// Run one set-up in `dir` (gains designed once per formation size, in `gains_dir`).
pub fn mission(setup: &Setup, dir: &Path, gains_dir: &Path, mode: Mode) -> anyhow::Result<Summary> {
    let path = setup.write(dir)?;
    let scenario = Scenario::load(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
    // One design per formation size and law (the two laws design differently).
    let gains = gains_dir.join(format!("gains-{}-{}.json", setup.agents, setup.law.name()));
    if !gains.is_file() {
        let designed = resolve_gains(&scenario, None, dir, false)?;
        std::fs::copy(&designed, &gains)?;
    }
    fly(scenario, &gains, &dir.join("run"), mode)
}
