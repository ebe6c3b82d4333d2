//! Why a design was refused. Every message is one line that says what is wrong with the
//! input (or the solve) and, where there is one, what to change.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    #[error("a formation needs at least 3 agents, got {0}")]
    TooFewAgents(usize),

    #[error("point {agent} has a non-finite coordinate; every coordinate must be a finite number")]
    NonFinite { agent: usize },

    #[error("points {i} and {j} coincide; every agent needs its own place")]
    Duplicate { i: usize, j: usize },

    #[error("edge ({i}, {j}) is invalid for {n} agents: edges must join two different agents in 0..{n}, listed once")]
    BadEdge { i: usize, j: usize, n: usize },

    #[error("sensing graph is disconnected: agent {unreachable} cannot be reached from agent {from}; add an edge joining the two parts")]
    Disconnected { unreachable: usize, from: usize },

    #[error("graph admits no stabilising gain: agent {agent} has {degree} neighbour(s), and every agent needs at least 2 (with one, the kernel conditions force its gains to zero); add an edge at agent {agent} (or use a larger k / range)")]
    LowDegree { agent: usize, degree: usize },

    #[error("switching set: the graph {graph} cannot be stabilised ({reason}); drop it from the set or add edges to the base graph")]
    SwitchingGraph { graph: String, reason: String },

    #[error("the {block} kernel conditions are rank-deficient for this graph (more dependent rows than the generic 4 + 1); try --method split")]
    KernelConditions { block: &'static str },

    #[error("switching sets are solved by the interior-point solver only: use --method ipm or auto (got {method})")]
    SwitchingNeedsIpm { method: &'static str },

    #[error("all points share one (x, y) position, so the xy kernel has rank 2 instead of 4 (no xy rotation or scale to control): spread the formation out horizontally")]
    VerticalLine,

    #[error("all points lie on one line, so the kernel is degenerate: the formation must span a plane (at least 3 non-collinear points)")]
    Collinear,

    #[error("degenerate formation: the {what} kernel has rank {got}, expected {expected}")]
    KernelRank {
        what: &'static str,
        got: usize,
        expected: usize,
    },

    #[error("graph admits no stabilising gain (optimal lambda_min = {lambda:.1e}{}): add edges, e.g. make it rigid", limit_note(.limited_by))]
    NoStabilisingGain {
        lambda: f64,
        limited_by: Option<&'static str>,
    },

    #[error("SDP solver failed on the {block} block: status {status} after {iterations} iterations; try the other design method")]
    Solver {
        block: &'static str,
        status: String,
        iterations: u32,
    },

    #[error("SDP solver could not be set up for the {block} block: {message}")]
    Setup { block: &'static str, message: String },

    #[error("designed gain failed a check: {0}")]
    CheckFailed(String),

    #[error("invalid design option {name} = {value}: must be a finite number >= 0")]
    BadOption { name: &'static str, value: f64 },
}

fn limit_note(block: &Option<&'static str>) -> String {
    match block {
        Some(b) => format!(", limited by the {b} block"),
        None => String::new(),
    }
}
