//! Why a design was refused. Every message is one line that says what is wrong with the
//! input (or the solve) and, where there is one, what to change.
//!
//! One enum for the whole crate, in four groups: the input (formation, graph, options),
//! what solving found about the graph (no stabilising gain), the solver failing on its own
//! terms, and the independent checks on the finished gain refusing it. Callers that need the
//! group ask [`DesignError::is_solver_failure`] instead of listing variants.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    // --- The input: formation, sensing graph, options. ---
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

    /// Also what a path graph gets: its end agents have one neighbour.
    #[error("graph admits no stabilising gain: agent {agent} has {degree} neighbour(s), and every agent needs at least 2 (with one, the kernel conditions force its gains to zero); add an edge at agent {agent} (or use a larger k / range)")]
    LowDegree { agent: usize, degree: usize },

    #[error("switching set: the graph {graph} cannot be stabilised ({reason}); drop it from the set or add edges to the base graph")]
    SwitchingGraph { graph: String, reason: String },

    #[error("switching sets are solved by the interior-point solver only: use --method ipm or auto (got {method})")]
    SwitchingNeedsIpm { method: &'static str },

    #[error(
        "a time or iteration limit needs the interior-point solver: use --method ipm or auto (got {method})"
    )]
    LimitNeedsIpm { method: &'static str },

    #[error("the flown normalisation (spectral-norm bound) is solved with Clarabel only: use --method auto, split or monolithic, with no switching set and no limit (got {what})")]
    FlownNeedsClarabel { what: &'static str },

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

    #[error("invalid design option {name} = {value}: must be a finite number >= 0")]
    BadOption { name: &'static str, value: f64 },

    #[error("the closed form needs a complete graph ({needed} edges), this one has {got}")]
    NotComplete { needed: usize, got: usize },

    // --- What solving found out about the graph. ---
    #[error("graph admits no stabilising gain (optimal lambda_min = {lambda:.1e}{}): add edges, e.g. make it rigid", limit_note(.limited_by))]
    NoStabilisingGain {
        lambda: f64,
        limited_by: Option<&'static str>,
    },

    /// The kernel equalities and the trace row have no common solution: only zero-trace
    /// (hence, being PSD, zero) gains satisfy the kernel conditions of this block.
    #[error("graph admits no stabilising gain: no nonzero gain meets the {block} block's kernel conditions: add edges, e.g. make it rigid")]
    Infeasible { block: &'static str },

    /// The equality rows of the KKT system have more dependencies than the generic ones the
    /// interior-point solver drops (a special graph).
    #[error("the {block} kernel conditions are rank-deficient for this graph (more dependent rows than the generic 4 + 1); try --method split")]
    RankDeficient { block: &'static str },

    // --- The solver failing on its own terms. ---
    #[error("SDP solver hit its iteration limit on the {block} block: {iterations} iterations, relative gap {rel_gap:.1e}; try the other design method")]
    IterationLimit {
        block: &'static str,
        iterations: u32,
        rel_gap: f64,
    },

    #[error("SDP solver reached the time limit on the {block} block: {iterations} iterations, relative gap {rel_gap:.1e}")]
    TimeLimit {
        block: &'static str,
        iterations: u32,
        rel_gap: f64,
    },

    /// A time- or iteration-limited design whose last iterate is not a stabilising gain.
    #[error("no certified gain within the {limit}: the {block} block's best iterate after {iterations} iterations has lambda_min = {lambda:.1e} (needs > 0); allow more time")]
    NoCertifiedGain {
        limit: String,
        block: &'static str,
        iterations: u32,
        lambda: f64,
    },

    #[error("SDP solver stalled on the {block} block after {iterations} iterations with relative gap {rel_gap:.1e}; try the other design method")]
    Stalled {
        block: &'static str,
        iterations: u32,
        rel_gap: f64,
    },

    #[error("numerical failure in the SDP solver on the {block} block: {what}; try the other design method")]
    Numerical { block: &'static str, what: &'static str },

    /// Any other status Clarabel ends with (its Debug name).
    #[error("SDP solver failed on the {block} block: status {status} after {iterations} iterations; try the other design method")]
    Solver {
        block: &'static str,
        status: String,
        iterations: u32,
    },

    #[error("SDP solver could not be set up for the {block} block: {message}")]
    Setup { block: &'static str, message: String },

    // --- The independent checks on the assembled gain (`checks`) refusing it. ---
    #[error("designed gain failed a check: block structure or sparsity violated")]
    BlockStructure,

    #[error("designed gain failed a check: |Ar N| / |Ar| = {residual:.1e}, the kernel is not annihilated")]
    KernelResidual { residual: f64 },

    #[error("designed gain failed a check: a nonzero eigenvalue of Ar is not negative")]
    NotNegative,

    #[error("designed gain failed a check: kernel eigenvalues up to {max_kernel_eigenvalue:.1e} do not separate from lambda_min = {lambda_min:.1e}")]
    KernelSeparation {
        max_kernel_eigenvalue: f64,
        lambda_min: f64,
    },

    #[error("designed gain failed a check: lambda_min of Ar (worst over its graphs) is {measured:.6e} but the SDP optimum is {solver:.6e}")]
    LambdaMismatch { measured: f64, solver: f64 },
}

impl DesignError {
    /// Whether the solve (or the code behind it) failed, as opposed to the input being one
    /// that no gain can work for. `skein design --check` says "the solver failed" for these
    /// and "the graph cannot work" for the rest. Exhaustive on purpose: a new variant has to
    /// be placed in one group or the other.
    pub fn is_solver_failure(&self) -> bool {
        use DesignError::*;
        match self {
            TooFewAgents(_)
            | NonFinite { .. }
            | Duplicate { .. }
            | BadEdge { .. }
            | Disconnected { .. }
            | LowDegree { .. }
            | SwitchingGraph { .. }
            | SwitchingNeedsIpm { .. }
            | LimitNeedsIpm { .. }
            | FlownNeedsClarabel { .. }
            | VerticalLine
            | Collinear
            | KernelRank { .. }
            | BadOption { .. }
            | NotComplete { .. }
            | NoStabilisingGain { .. }
            | Infeasible { .. }
            | RankDeficient { .. } => false,
            IterationLimit { .. }
            | TimeLimit { .. }
            | NoCertifiedGain { .. }
            | Stalled { .. }
            | Numerical { .. }
            | Solver { .. }
            | Setup { .. }
            | BlockStructure
            | KernelResidual { .. }
            | NotNegative
            | KernelSeparation { .. }
            | LambdaMismatch { .. } => true,
        }
    }
}

fn limit_note(block: &Option<&'static str>) -> String {
    match block {
        Some(b) => format!(", limited by the {b} block"),
        None => String::new(),
    }
}
