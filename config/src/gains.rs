//! Gains files: the designer's output and the agents' input.
//!
//! `A_ij = [[a, -b, 0], [b, a, 0], [0, 0, c]]` is the block agent `i` applies to neighbour
//! `j`'s relative position in `u_i = sum_j A_ij q_j^i`; `distance` is `d*_ij` for the scale
//! term and `dz` is `z*_j - z*_i` for Skein's vertical-offset term.
//!
//! An agent reads this file but keeps only its own row ([`GainsFile::into_row`], or
//! [`GainsFile::load_row`] in one call): that row is all the knowledge of the mission an
//! onboard controller needs.

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{finite, finite_at, parse_json, read, ConfigError};

pub const GAINS_FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    /// Format version of this file ([`GAINS_FORMAT_VERSION`]).
    pub version: u32,
    /// Name of the formation these gains were designed for.
    pub formation: String,
    /// `"trace"` (mean nonzero eigenvalue 1), `"max-entry"` (the trace optimum rescaled to
    /// largest entry magnitude 1) or `"flown"` (the authors' flown design: spectral-norm
    /// bound, then largest entry magnitude 1).
    pub normalisation: String,
    /// Smallest nonzero eigenvalue magnitude of the aggregate gain matrix.
    pub lambda_min: f64,
    /// Dimension of the kernel (6 for 3D formations, 5 for planar ones).
    pub kernel_dim: usize,
    /// Scale-term gain: `f(e) = k_d * atan(e)`.
    pub k_d: f64,
    /// Vertical-offset term gain (Skein's extension, see the agent docs); 0 disables it.
    pub k_v: f64,
    pub agents: Vec<AgentGains>,
    /// The other formations of a mission with reshapes (`[[maneuvers]] kind = "reshape"`),
    /// designed before the flight: `reshapes[k - 1]` is formation k. Each agent keeps its
    /// own row of each, and switches when the operator's directive names another formation.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reshapes: Vec<ReshapeGains>,
    /// The designer's universal-rigidity report on the formation and its sensing graph (the
    /// paper's sufficient condition; docs/DESIGNER.md). Informational: agents ignore it, and
    /// files written before it existed load without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rigidity: Option<RigidityRecord>,
}

/// Whether the sensing graph is universally rigid for the formation, as the designer found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigidityRecord {
    /// `"certified"`, `"not certified"` or `"not checked"`.
    pub verdict: String,
    /// The one-line report, e.g. `universally rigid (certified: PSD stress of rank n-d-1,
    /// edge directions not on a conic)` or `not certified (reason)`.
    pub summary: String,
    /// Optimal lambda_min of the stress SDP (trace-normalised, mean 1), when it was solved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stress_lambda: Option<f64>,
    /// Whether the edge directions lie on a conic at infinity, when tested.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_conic: Option<bool>,
}

/// The verdicts a [`RigidityRecord`] may carry.
pub const RIGIDITY_VERDICTS: [&str; 3] = ["certified", "not certified", "not checked"];

/// One more formation's gains (same normalisation; its own `k_d` and `k_v`, which the
/// designer ties to that formation's `lambda_min`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReshapeGains {
    pub formation: String,
    pub lambda_min: f64,
    pub k_d: f64,
    pub k_v: f64,
    pub agents: Vec<AgentGains>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentGains {
    pub id: u32,
    pub neighbors: Vec<NeighborGain>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeighborGain {
    pub id: u32,
    pub a: f64,
    pub b: f64,
    pub c: f64,
    /// Desired distance `d*_ij` (metres).
    pub distance: f64,
    /// Desired vertical offset `z*_j - z*_i` (metres).
    pub dz: f64,
}

impl GainsFile {
    pub fn load(path: &Path) -> Result<GainsFile, ConfigError> {
        let text = read(path)?;
        GainsFile::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<GainsFile, ConfigError> {
        let g: GainsFile = parse_json(path, text)?;
        g.validate(path)?;
        Ok(g)
    }

    /// Load the file and keep only agent `id`'s row (plus the shared scalars).
    pub fn load_row(path: &Path, id: u32) -> Result<(GainsFile, AgentGains), ConfigError> {
        GainsFile::load(path)?.into_row(path, id)
    }

    /// Keep only agent `id`'s row (plus the shared scalars); `path` names the file in errors.
    /// Each reshape formation keeps only this agent's row too (`reshapes[k].agents` = `[row]`).
    pub fn into_row(mut self, path: &Path, id: u32) -> Result<(GainsFile, AgentGains), ConfigError> {
        let row = take_row(&mut self.agents, path, "agents", id)?;
        for (k, r) in self.reshapes.iter_mut().enumerate() {
            let own = take_row(&mut r.agents, path, &format!("reshapes[{k}].agents"), id)?;
            r.agents = vec![own];
        }
        Ok((self, row))
    }

    /// The number of formations these gains fly (1 + reshapes).
    pub fn formations(&self) -> usize {
        1 + self.reshapes.len()
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).expect("gains serialise");
        std::fs::write(path, text + "\n")
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if self.version != GAINS_FORMAT_VERSION {
            return Err(ConfigError::new(
                path,
                Some("version"),
                format!(
                    "unsupported gains format version {} (expected {GAINS_FORMAT_VERSION})",
                    self.version
                ),
            ));
        }
        if !matches!(self.normalisation.as_str(), "trace" | "max-entry" | "flown") {
            return Err(ConfigError::new(
                path,
                Some("normalisation"),
                format!(
                    "unknown normalisation `{}` (expected \"trace\", \"max-entry\" or \"flown\")",
                    self.normalisation
                ),
            ));
        }
        if let Some(r) = &self.rigidity {
            if !RIGIDITY_VERDICTS.contains(&r.verdict.as_str()) {
                return Err(ConfigError::new(
                    path,
                    Some("rigidity.verdict"),
                    format!(
                        "unknown rigidity verdict `{}` (expected \"certified\", \"not certified\" or \"not checked\")",
                        r.verdict
                    ),
                ));
            }
        }
        finite(path, "lambda_min", self.lambda_min)?;
        for (name, v) in [("k_d", self.k_d), ("k_v", self.k_v)] {
            finite(path, name, v)?;
            if v < 0.0 {
                return Err(ConfigError::new(
                    path,
                    Some(name),
                    format!("must be >= 0, got {v}"),
                ));
            }
        }
        validate_rows(path, "agents", &self.agents)?;
        for (k, r) in self.reshapes.iter().enumerate() {
            finite(path, &format!("reshapes[{k}].lambda_min"), r.lambda_min)?;
            for (name, v) in [("k_d", r.k_d), ("k_v", r.k_v)] {
                let field = format!("reshapes[{k}].{name}");
                finite(path, &field, v)?;
                if v < 0.0 {
                    return Err(ConfigError::new(
                        path,
                        Some(&field),
                        format!("must be >= 0, got {v}"),
                    ));
                }
            }
            let field = format!("reshapes[{k}].agents");
            validate_rows(path, &field, &r.agents)?;
            let mut a: Vec<u32> = self.agents.iter().map(|a| a.id).collect();
            let mut b: Vec<u32> = r.agents.iter().map(|a| a.id).collect();
            a.sort_unstable();
            b.sort_unstable();
            if a != b {
                return Err(ConfigError::new(
                    path,
                    Some(&field),
                    "must list the same agents as `agents`",
                ));
            }
        }
        Ok(())
    }
}

/// Agent `id`'s row out of `agents` (the rest dropped); `field` names the list in errors.
fn take_row(
    agents: &mut Vec<AgentGains>,
    path: &Path,
    field: &str,
    id: u32,
) -> Result<AgentGains, ConfigError> {
    let pos = agents.iter().position(|a| a.id == id).ok_or_else(|| {
        let ids: Vec<String> = agents.iter().map(|a| a.id.to_string()).collect();
        ConfigError::new(
            path,
            Some(field),
            format!("agent id {id} is not in the gains file (ids: {})", ids.join(", ")),
        )
    })?;
    let row = agents.swap_remove(pos);
    agents.clear();
    Ok(row)
}

/// Every row of one formation's gains: distinct agents, neighbours that are agents of the
/// file, listed once, finite gains, positive distances.
fn validate_rows(path: &Path, prefix: &str, agents: &[AgentGains]) -> Result<(), ConfigError> {
    let ids: BTreeSet<u32> = agents.iter().map(|a| a.id).collect();
    if ids.len() != agents.len() {
        return Err(ConfigError::new(
            path,
            Some(prefix),
            "an agent id is listed twice",
        ));
    }
    for (ai, agent) in agents.iter().enumerate() {
        let mut seen = BTreeSet::new();
        for (ni, nb) in agent.neighbors.iter().enumerate() {
            let field = |f: &str| format!("{prefix}[{ai}].neighbors[{ni}].{f}");
            if nb.id == agent.id {
                return Err(ConfigError::new(
                    path,
                    Some(&field("id")),
                    "an agent cannot be its own neighbour",
                ));
            }
            if !ids.contains(&nb.id) {
                return Err(ConfigError::new(
                    path,
                    Some(&field("id")),
                    format!(
                        "neighbour {} of agent {} is not an agent in this file",
                        nb.id, agent.id
                    ),
                ));
            }
            if !seen.insert(nb.id) {
                return Err(ConfigError::new(
                    path,
                    Some(&field("id")),
                    format!("neighbour {} listed twice", nb.id),
                ));
            }
            for (f, v) in [
                ("a", nb.a),
                ("b", nb.b),
                ("c", nb.c),
                ("distance", nb.distance),
                ("dz", nb.dz),
            ] {
                finite_at(path, v, || field(f))?;
            }
            if nb.distance <= 0.0 {
                return Err(ConfigError::new(
                    path,
                    Some(&field("distance")),
                    "must be positive",
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> GainsFile {
        let nb = |id| NeighborGain {
            id,
            a: 0.2,
            b: 0.0,
            c: 0.2,
            distance: 1.0,
            dz: 0.0,
        };
        GainsFile {
            reshapes: Vec::new(),
            rigidity: None,
            version: 1,
            formation: "t".into(),
            normalisation: "trace".into(),
            lambda_min: 1.0,
            kernel_dim: 6,
            k_d: 0.2,
            k_v: 0.2,
            agents: vec![
                AgentGains {
                    id: 0,
                    neighbors: vec![nb(1)],
                },
                AgentGains {
                    id: 1,
                    neighbors: vec![nb(0)],
                },
            ],
        }
    }

    #[test]
    fn round_trip_and_row() {
        let dir = std::env::temp_dir().join(format!("skein-gains-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("g.json");
        sample().write(&p).unwrap();
        let (g, row) = GainsFile::load_row(&p, 1).unwrap();
        assert_eq!(row.id, 1);
        assert!(g.agents.is_empty(), "only the agent's own row is kept");
        let err = GainsFile::load_row(&p, 9).unwrap_err().to_string();
        assert!(err.contains("agent id 9 is not in the gains file"), "{err}");
    }

    #[test]
    fn bad_values_name_the_field() {
        let p = Path::new("g.json");
        let mut text = serde_json::to_string(&sample()).unwrap();
        text = text.replacen("\"a\":0.2", "\"a\":\"x\"", 1);
        let err = GainsFile::parse(p, &text).unwrap_err();
        assert_eq!(err.field.as_deref(), Some("agents[0].neighbors[0].a"));

        let mut g = sample();
        g.agents[0].neighbors[0].id = 7;
        let err = GainsFile::parse(p, &serde_json::to_string(&g).unwrap()).unwrap_err();
        assert!(err.to_string().contains("not an agent"), "{err}");

        let err = GainsFile::parse(p, "{\"version\": 1").unwrap_err();
        assert!(err.to_string().starts_with("g.json"), "{err}");
    }

    #[test]
    fn flown_normalisation_and_rigidity_record_load() {
        let p = Path::new("g.json");
        let mut g = sample();
        g.normalisation = "flown".into();
        g.rigidity = Some(RigidityRecord {
            verdict: "certified".into(),
            summary: "universally rigid (certified: complete graph: every distance is sensed)".into(),
            stress_lambda: None,
            on_conic: None,
        });
        let text = serde_json::to_string(&g).unwrap();
        assert_eq!(GainsFile::parse(p, &text).unwrap(), g);

        // A file written before the field existed has none, and still loads.
        let old = serde_json::to_string(&sample()).unwrap();
        assert!(!old.contains("rigidity"));
        assert_eq!(GainsFile::parse(p, &old).unwrap().rigidity, None);

        g.rigidity.as_mut().unwrap().verdict = "maybe".into();
        let err = GainsFile::parse(p, &serde_json::to_string(&g).unwrap()).unwrap_err();
        assert_eq!(err.field.as_deref(), Some("rigidity.verdict"));
        g.rigidity = None;
        g.normalisation = "as-flown".into();
        let err = GainsFile::parse(p, &serde_json::to_string(&g).unwrap()).unwrap_err();
        assert!(err.to_string().contains("\"flown\""), "{err}");
    }
}
