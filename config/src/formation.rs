//! Formation files: the desired shape (points) and the sensing graph (who measures whom).
//!
//! ```toml
//! name = "square-pyramid"
//! points = [[-0.5, 0.0, 0.0], [-0.5, -1.0, 0.0], [0.5, -1.0, 0.0], [0.5, 0.0, 0.0], [0.0, -0.5, 1.0]]
//! graph = "complete"             # or: edges = [[0, 1], [1, 2], ...]  (undirected, 0-based ids)
//! scale = 1.0                    # optional, multiplies every point
//! ```
//!
//! Graphs built from the formation itself (distances after `scale`):
//! `graph = "knn"` with `k = 6` joins every agent to its k nearest agents (undirected union),
//! `graph = "range"` with `range_m = 2.5` joins every pair at most range_m apart.

use std::collections::BTreeSet;
use std::path::Path;

use serde::Deserialize;

use crate::error::{finite, finite_at, parse_toml, read, ConfigError};

/// How the sensing graph was specified.
#[derive(Debug, Clone, PartialEq)]
pub enum GraphSpec {
    Complete,
    Edges,
    /// Each agent to its k nearest agents (ties broken by lower id), made undirected.
    Knn {
        k: usize,
    },
    /// Every pair of agents at most `range_m` apart.
    Range {
        range_m: f64,
    },
}

/// A validated formation: at least 3 finite, distinct points and an undirected simple graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Formation {
    pub name: String,
    /// Desired positions (after `scale`), indexed by agent id.
    pub points: Vec<[f64; 3]>,
    /// Undirected edges with `i < j`, sorted, no duplicates.
    pub edges: Vec<(usize, usize)>,
    pub graph: GraphSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFormation {
    name: String,
    points: Vec<[f64; 3]>,
    #[serde(default)]
    graph: Option<String>,
    #[serde(default)]
    edges: Option<Vec<[usize; 2]>>,
    #[serde(default)]
    scale: Option<f64>,
    #[serde(default)]
    k: Option<i64>,
    #[serde(default)]
    range_m: Option<f64>,
}

/// Two points closer than this (relative to the formation's size) are "the same point".
const DUPLICATE_TOL: f64 = 1e-6;

impl Formation {
    /// Read and validate a formation file.
    pub fn load(path: &Path) -> Result<Formation, ConfigError> {
        let text = read(path)?;
        Formation::parse(path, &text)
    }

    /// Parse formation TOML; `path` is only used in error messages.
    pub fn parse(path: &Path, text: &str) -> Result<Formation, ConfigError> {
        let raw: RawFormation = parse_toml(path, text)?;
        let scale = finite(path, "scale", raw.scale.unwrap_or(1.0))?;
        if scale <= 0.0 {
            return Err(ConfigError::new(
                path,
                Some("scale"),
                format!("must be positive, got {scale}"),
            ));
        }
        let n = raw.points.len();
        let points: Vec<[f64; 3]> = raw
            .points
            .iter()
            .map(|p| [p[0] * scale, p[1] * scale, p[2] * scale])
            .collect();
        let kind = raw.graph.as_deref();
        if raw.k.is_some() && kind != Some("knn") {
            return Err(ConfigError::new(
                path,
                Some("k"),
                "is only used with graph = \"knn\"",
            ));
        }
        if raw.range_m.is_some() && kind != Some("range") {
            return Err(ConfigError::new(
                path,
                Some("range_m"),
                "is only used with graph = \"range\"",
            ));
        }
        if raw.edges.is_some() && !matches!(kind, None | Some("edges")) {
            return Err(ConfigError::new(
                path,
                Some("edges"),
                format!(
                    "give either graph = \"{}\" or an `edges` list, not both",
                    kind.unwrap_or("")
                ),
            ));
        }
        let graph = match (kind, raw.edges) {
            (Some("complete"), _) => (GraphSpec::Complete, complete_edges(n)),
            (Some("knn"), _) => {
                let k = match raw.k {
                    None => {
                        return Err(ConfigError::new(
                            path,
                            Some("k"),
                            "missing: graph = \"knn\" needs k = <neighbours per agent>",
                        ))
                    }
                    Some(k) if k < 1 || k as u64 >= n as u64 => {
                        return Err(ConfigError::new(
                            path,
                            Some("k"),
                            format!("must be between 1 and {} (agents - 1), got {k}", n.saturating_sub(1)),
                        ))
                    }
                    Some(k) => k as usize,
                };
                (GraphSpec::Knn { k }, knn_edges(&points, k))
            }
            (Some("range"), _) => {
                let r = match raw.range_m {
                    None => {
                        return Err(ConfigError::new(
                            path,
                            Some("range_m"),
                            "missing: graph = \"range\" needs range_m = <sensing range in metres>",
                        ))
                    }
                    Some(r) => finite(path, "range_m", r)?,
                };
                if r <= 0.0 {
                    return Err(ConfigError::new(
                        path,
                        Some("range_m"),
                        format!("must be positive, got {r}"),
                    ));
                }
                (GraphSpec::Range { range_m: r }, range_edges(&points, r))
            }
            (None | Some("edges"), Some(e)) => (GraphSpec::Edges, e),
            (None | Some("edges"), None) => {
                return Err(ConfigError::new(
                    path,
                    Some("graph"),
                    "missing: set graph = \"complete\", \"knn\" (with k) or \"range\" (with range_m), or give edges = [[i, j], ...]",
                ))
            }
            (Some(other), _) => {
                return Err(ConfigError::new(
                    path,
                    Some("graph"),
                    format!(
                        "unknown graph `{other}`: expected \"complete\", \"knn\", \"range\" or an `edges` list"
                    ),
                ))
            }
        };
        Formation::new_in(path, raw.name, points, &graph.1, graph.0)
    }

    /// Build a formation in code, with the same validation as a file.
    pub fn new(name: &str, points: Vec<[f64; 3]>, edges: &[[usize; 2]]) -> Result<Formation, ConfigError> {
        Formation::new_in(
            Path::new("<formation>"),
            name.to_owned(),
            points,
            edges,
            GraphSpec::Edges,
        )
    }

    /// A formation with each agent joined to its k nearest agents (undirected union).
    pub fn knn(name: &str, points: Vec<[f64; 3]>, k: usize) -> Result<Formation, ConfigError> {
        let edges = knn_edges(&points, k);
        Formation::new_in(
            Path::new("<formation>"),
            name.to_owned(),
            points,
            &edges,
            GraphSpec::Knn { k },
        )
    }

    /// A formation with every pair at most `range_m` apart joined.
    pub fn range(name: &str, points: Vec<[f64; 3]>, range_m: f64) -> Result<Formation, ConfigError> {
        let edges = range_edges(&points, range_m);
        Formation::new_in(
            Path::new("<formation>"),
            name.to_owned(),
            points,
            &edges,
            GraphSpec::Range { range_m },
        )
    }

    /// A formation with the complete graph on its points.
    pub fn complete(name: &str, points: Vec<[f64; 3]>) -> Result<Formation, ConfigError> {
        let edges = complete_edges(points.len());
        Formation::new_in(
            Path::new("<formation>"),
            name.to_owned(),
            points,
            &edges,
            GraphSpec::Complete,
        )
    }

    fn new_in(
        path: &Path,
        name: String,
        points: Vec<[f64; 3]>,
        edges: &[[usize; 2]],
        graph: GraphSpec,
    ) -> Result<Formation, ConfigError> {
        let n = points.len();
        if n < 3 {
            return Err(ConfigError::new(
                path,
                Some("points"),
                format!("a formation needs at least 3 agents, got {n}"),
            ));
        }
        for (i, p) in points.iter().enumerate() {
            for (k, v) in p.iter().enumerate() {
                finite_at(path, *v, || format!("points[{i}][{k}]"))?;
            }
        }
        let size = points
            .iter()
            .flat_map(|p| p.iter())
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(1.0);
        for i in 0..n {
            for j in i + 1..n {
                if dist(&points[i], &points[j]) <= DUPLICATE_TOL * size {
                    return Err(ConfigError::new(
                        path,
                        Some("points"),
                        format!("points {i} and {j} coincide; every agent needs its own place"),
                    ));
                }
            }
        }
        let mut set = BTreeSet::new();
        for (k, e) in edges.iter().enumerate() {
            let (i, j) = (e[0], e[1]);
            let field = format!("edges[{k}]");
            if i >= n || j >= n {
                return Err(ConfigError::new(
                    path,
                    Some(&field),
                    format!("edge [{i}, {j}] names an agent outside 0..{n}"),
                ));
            }
            if i == j {
                return Err(ConfigError::new(
                    path,
                    Some(&field),
                    format!("edge [{i}, {j}] is a self-loop"),
                ));
            }
            if !set.insert((i.min(j), i.max(j))) {
                return Err(ConfigError::new(
                    path,
                    Some(&field),
                    format!("edge [{i}, {j}] is listed twice"),
                ));
            }
        }
        Ok(Formation {
            name,
            points,
            edges: set.into_iter().collect(),
            graph,
        })
    }

    pub fn n(&self) -> usize {
        self.points.len()
    }

    /// Neighbours of agent `i`, ascending.
    /// The same formation with its points relabelled: agent `i` takes point `perm[i]`, and
    /// the sensing graph follows its points (an edge between two points stays between
    /// whichever agents now hold them). `perm` must be a permutation of `0..n`.
    pub fn permuted(&self, perm: &[usize]) -> Formation {
        assert_eq!(perm.len(), self.n(), "a permutation of every agent");
        let mut inv = vec![0usize; perm.len()];
        for (i, &p) in perm.iter().enumerate() {
            inv[p] = i;
        }
        let mut edges: Vec<(usize, usize)> = self
            .edges
            .iter()
            .map(|&(a, b)| {
                let (x, y) = (inv[a], inv[b]);
                (x.min(y), x.max(y))
            })
            .collect();
        edges.sort_unstable();
        Formation {
            name: self.name.clone(),
            points: perm.iter().map(|&p| self.points[p]).collect(),
            edges,
            graph: self.graph.clone(),
        }
    }

    pub fn neighbors(&self, i: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .edges
            .iter()
            .filter_map(|&(a, b)| {
                if a == i {
                    Some(b)
                } else if b == i {
                    Some(a)
                } else {
                    None
                }
            })
            .collect();
        v.sort_unstable();
        v
    }

    /// Whether the sensing graph is connected.
    pub fn is_connected(&self) -> bool {
        let n = self.n();
        let mut seen = vec![false; n];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(i) = stack.pop() {
            for j in self.neighbors(i) {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        seen.iter().all(|&s| s)
    }

    /// Centroid of the desired points.
    pub fn centroid(&self) -> [f64; 3] {
        let n = self.n() as f64;
        let mut c = [0.0; 3];
        for p in &self.points {
            for k in 0..3 {
                c[k] += p[k] / n;
            }
        }
        c
    }
}

fn complete_edges(n: usize) -> Vec<[usize; 2]> {
    (0..n).flat_map(|i| (i + 1..n).map(move |j| [i, j])).collect()
}

/// Each point to its k nearest others (distance, then id), as a sorted undirected edge set.
/// O(n^2 log n): fine for the thousands of agents the designer handles.
fn knn_edges(points: &[[f64; 3]], k: usize) -> Vec<[usize; 2]> {
    let n = points.len();
    let mut set = BTreeSet::new();
    for i in 0..n {
        let mut d: Vec<(f64, usize)> = (0..n)
            .filter(|&j| j != i)
            .map(|j| (dist(&points[i], &points[j]), j))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, j) in d.iter().take(k) {
            set.insert([i.min(j), i.max(j)]);
        }
    }
    set.into_iter().collect()
}

fn range_edges(points: &[[f64; 3]], range_m: f64) -> Vec<[usize; 2]> {
    let n = points.len();
    let mut out = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if dist(&points[i], &points[j]) <= range_m {
                out.push([i, j]);
            }
        }
    }
    out
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const PYRAMID: &str = r#"
name = "square-pyramid"
points = [[-0.5, 0.0, 0.0], [-0.5, -1.0, 0.0], [0.5, -1.0, 0.0], [0.5, 0.0, 0.0], [0.0, -0.5, 1.0]]
graph = "complete"
"#;

    fn parse(text: &str) -> Result<Formation, ConfigError> {
        Formation::parse(Path::new("f.toml"), text)
    }

    #[test]
    fn pyramid_parses_as_k5() {
        let f = parse(PYRAMID).unwrap();
        assert_eq!(f.n(), 5);
        assert_eq!(f.edges.len(), 10);
        assert_eq!(f.neighbors(4), vec![0, 1, 2, 3]);
        assert!(f.is_connected());
    }

    #[test]
    fn explicit_edges_are_normalised() {
        let f = parse("name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\nedges=[[1,0],[2,1]]").unwrap();
        assert_eq!(f.edges, vec![(0, 1), (1, 2)]);
    }

    #[test]
    fn knn_and_range_graphs() {
        // a 2 x 3 grid with unit spacing
        let pts = "points=[[0,0,0],[1,0,0],[2,0,0],[0,1,0],[1,1,0],[2,1,0]]";
        let f = parse(&format!("name='g'\n{pts}\ngraph='knn'\nk=1")).unwrap();
        assert_eq!(f.graph, GraphSpec::Knn { k: 1 });
        // nearest of each (ties to the lower id): 0->1, 1->0, 2->1, 3->0, 4->1, 5->2
        assert_eq!(f.edges, vec![(0, 1), (0, 3), (1, 2), (1, 4), (2, 5)]);
        let f = parse(&format!("name='g'\n{pts}\ngraph='knn'\nk=5")).unwrap();
        assert_eq!(f.edges.len(), 15);
        // scale applies before distances: scale 2 makes the unit grid 2 m apart
        let f = parse(&format!("name='g'\n{pts}\ngraph='range'\nrange_m=2.0\nscale=2")).unwrap();
        assert_eq!(f.edges.len(), 7); // 4 horizontal + 3 vertical neighbours
        let f = parse(&format!("name='g'\n{pts}\ngraph='range'\nrange_m=1.5")).unwrap();
        assert_eq!(f.edges.len(), 11); // + 4 diagonals of length sqrt 2
        let code = Formation::knn("g", f.points.clone(), 1).unwrap();
        assert_eq!(code.edges, vec![(0, 1), (0, 3), (1, 2), (1, 4), (2, 5)]);
        assert_eq!(
            Formation::range("g", f.points.clone(), 1.5).unwrap().edges,
            f.edges
        );
    }

    #[test]
    fn rejections_name_the_field() {
        let cases = [
            (
                "name='t'\npoints=[[0,0,0],[1,0,0]]\ngraph='complete'",
                "points",
                "at least 3",
            ),
            (
                "name='t'\npoints=[[0,0,0],[0,0,0],[1,0,0]]\ngraph='complete'",
                "points",
                "coincide",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='ring'",
                "graph",
                "unknown graph",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='knn'",
                "k",
                "missing",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='knn'\nk=3",
                "k",
                "between 1 and 2",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='knn'\nk=-1",
                "k",
                "between",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='complete'\nk=2",
                "k",
                "only used",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='range'",
                "range_m",
                "missing",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='range'\nrange_m=0",
                "range_m",
                "positive",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='range'\nrange_m=nan",
                "range_m",
                "finite",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='knn'\nk=1\nrange_m=1",
                "range_m",
                "only used",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='knn'\nk=1\nedges=[[0,1]]",
                "edges",
                "not both",
            ),
            ("name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]", "graph", "missing"),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\nedges=[[0,5]]",
                "edges[0]",
                "outside",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\nedges=[[0,1],[1,0]]",
                "edges[1]",
                "twice",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\nedges=[[1,1]]",
                "edges[0]",
                "self-loop",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,'x'],[0,1,0]]\ngraph='complete'",
                "points[1][2]",
                "invalid type",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,nan],[0,1,0]]\ngraph='complete'",
                "points[1][2]",
                "finite",
            ),
            (
                "name='t'\npoints=[[0,0],[1,0,0],[0,1,0]]\ngraph='complete'",
                "points[0]",
                "length",
            ),
            (
                "points=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='complete'",
                "",
                "missing field `name`",
            ),
            (
                "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='complete'\nscael=2",
                "",
                "unknown field",
            ),
        ];
        for (text, field, msg) in cases {
            let err = parse(text).expect_err(text);
            let shown = err.to_string();
            assert!(shown.starts_with("f.toml"), "{shown}");
            if !field.is_empty() {
                assert_eq!(err.field.as_deref(), Some(field), "{shown}");
            }
            assert!(shown.contains(msg), "{shown} should mention {msg}");
            assert!(!shown.contains('\n'), "one line: {shown}");
        }
    }
}
