//! Gain design for distributed 3D formation control (Fathian et al., Algorithm 1).
//!
//! Finds the aggregate gain matrix Ar (3n x 3n, interleaved x1, y1, z1, x2, ...) that
//! maximises the smallest nonzero eigenvalue magnitude, subject to:
//! - Ar N = 0, where range(N) = translations, rotation about z, xy scale and z scale of
//!   the desired formation (dimension r = 6, or 5 when planar);
//! - the sensing graph's sparsity: only neighbours' blocks are nonzero;
//! - the block form Ar_ij = [[a, -b, 0], [b, a, 0], [0, 0, c]] that a local controller
//!   can implement from relative positions in its own frame;
//! - a normalisation fixing the overall gain level: the trace (Skein's default, the
//!   authors' "Original"), or the authors' flown design ([`Normalisation::Flown`]: a
//!   spectral-norm bound, then the largest entry scaled to 1).
//!
//! The default [`Method::Split`] solves it as two independent SDPs, one for the xy block
//! (a Hermitian matrix in real form) and one for the z block, and recombines them with a
//! closed form; [`Method::Monolithic`] solves the one big SDP and is kept as a cross-check.
//! See `../shared/notes/sdp.md` (shared notes, beside the repository) for why the split is exact.

// Comparisons are written `!(x > limit)` on purpose throughout: a NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use openblas_src as _; // links the system OpenBLAS that clarabel's SDP code calls

mod blocks;
mod checks;
mod closed_form;
mod densify;
mod error;
mod graph;
/// The structure-exploiting interior-point solver behind [`Method::Ipm`]. Public so that
/// its tests (`tests/ipm_tiny.rs`) can pose tiny SDPs with answers known by hand; designs go
/// through [`design`].
pub mod ipm;
mod kernel;
mod linalg;
mod progress;
/// The universal-rigidity report (the paper's sufficient condition on the graph).
pub mod rigidity;
mod sdp;
mod split_ipm;
mod switching;

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use skein_config::{AgentGains, Formation, GainsFile, NeighborGain};

pub use checks::{Measured, Report};
pub use closed_form::complete_graph_gains;
pub use densify::{design_with_min_lambda, Densified};
pub use error::DesignError;
pub use graph::GraphSummary;
pub use kernel::PLANAR_STD_Z;
pub use progress::{clock, SolverIteration};
pub use rigidity::Rigidity;
pub use sdp::SolveStats;
pub use switching::Switching;

use blocks::{full_coefficients, xy_coefficients, z_coefficients, EdgeParams};
use kernel::Geometry;
use linalg::{complement_basis, range_basis};
use sdp::{maximise_lambda_min, Level, LmiProblem};

/// An optimal lambda_min at or below this (with trace normalisation, where the mean
/// nonzero eigenvalue is 1) means the graph cannot stabilise the formation.
pub const MIN_LAMBDA: f64 = 1e-6;

/// How the overall gain level is fixed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Normalisation {
    /// trace(-Ar) = 3n - r: mean nonzero eigenvalue 1 (the authors' "Original").
    #[default]
    Trace,
    /// The trace optimum rescaled so its largest entry magnitude is 1. This equals the
    /// authors' flown design ([`Normalisation::Flown`]) on complete graphs only (both are
    /// then `I - P_N` up to scale); on sparse graphs the two optimise different things.
    MaxEntry,
    /// The authors' flown design (FindGains3D_Ver1_0, reference notes §3.1): maximise
    /// lambda_min(Q^T A Q) subject to the same constraints and `||A||_2 <= 10`
    /// ([`FLOWN_NORM_BOUND`]) instead of the trace row, then `Ar = -A / max|A_kl|`. The
    /// flights used k_d = 0.3 Kd ([`DesignOptions::flown`]). Solved with Clarabel.
    Flown,
}

/// The spectral-norm bound of the authors' flown design (FindGains3D_Ver1_0). Only the
/// direction of the optimum matters after the max-entry step; the value is kept as flown.
pub const FLOWN_NORM_BOUND: f64 = 10.0;

/// The authors' k_dist: the flights used k_d = 0.3 Kd (goto.py; reference notes §2).
pub const FLOWN_SCALE_GAIN: f64 = 0.3;

/// Which SDP formulation and solver to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// `Split` for small formations, `Ipm` from [`AUTO_IPM_FROM`] agents on (both exact;
    /// `Ipm` is the only one that scales, and the one that supports switching sets).
    #[default]
    Auto,
    /// Two independent SDPs (xy and z blocks), recombined exactly, solved with Clarabel.
    Split,
    /// The same two SDPs with the structure-exploiting interior-point solver (`ipm`).
    Ipm,
    /// One SDP on the full interleaved matrix with Clarabel (slowest; a cross-check).
    Monolithic,
}

/// `Method::Auto` uses the interior-point solver from this many agents on. Below it both
/// agree to 1e-7 relative (tests/design.rs) and Clarabel's split takes well under a second.
pub const AUTO_IPM_FROM: usize = 12;

impl Normalisation {
    /// The name used in gains files.
    pub fn as_str(self) -> &'static str {
        match self {
            Normalisation::Trace => "trace",
            Normalisation::MaxEntry => "max-entry",
            Normalisation::Flown => "flown",
        }
    }
}

impl Method {
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Auto => "auto",
            Method::Split => "split",
            Method::Ipm => "ipm",
            Method::Monolithic => "monolithic",
        }
    }
}

impl fmt::Display for Normalisation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Normalisation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "trace" => Ok(Normalisation::Trace),
            "max-entry" => Ok(Normalisation::MaxEntry),
            "flown" => Ok(Normalisation::Flown),
            _ => Err(format!(
                "unknown normalisation `{s}` (expected \"trace\", \"max-entry\" or \"flown\")"
            )),
        }
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Method::Auto),
            "split" => Ok(Method::Split),
            "ipm" => Ok(Method::Ipm),
            "monolithic" => Ok(Method::Monolithic),
            _ => Err(format!(
                "unknown method `{s}` (expected \"auto\", \"split\", \"ipm\" or \"monolithic\")"
            )),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DesignOptions {
    pub normalisation: Normalisation,
    pub method: Method,
    /// k_d = scale_gain * lambda_min (scale term gain).
    pub scale_gain: f64,
    /// k_v = vertical_gain * lambda_min (vertical-offset term gain).
    pub vertical_gain: f64,
    /// Graphs the one gain set must also work on (besides the formation's own graph).
    pub switching: Switching,
    /// Show a progress indicator on stderr for solves longer than a second (only when
    /// stderr is a terminal).
    pub progress: bool,
    /// Stop the interior-point solves by this budget (the xy block gets [`XY_SHARE`] of it,
    /// the z block the rest) and return the best certified gain found so far: the last
    /// dual iterate, equalities restored, if its recomputed lambda_min is positive.
    /// [`Report::limited`] says when that happened. `Ipm` (and `Auto` from 12 agents) only.
    pub time_limit: Option<Duration>,
    /// The same with an iteration cap per block instead of a clock (deterministic).
    pub max_iterations: Option<u32>,
    /// Report whether the graph is universally rigid for the formation (the paper's
    /// sufficient condition; [`rigidity`]). On by default; a small SDP up to
    /// [`rigidity::MAX_AGENTS`] agents, "not checked" above. Off, the report says so.
    pub rigidity: bool,
}

impl DesignOptions {
    /// The authors' flown gains: [`Normalisation::Flown`] and k_d = 0.3 Kd
    /// ([`FLOWN_SCALE_GAIN`]); the rest as [`Default`] (k_v is Skein's and unused by the
    /// paper's law).
    pub fn flown() -> Self {
        DesignOptions {
            normalisation: Normalisation::Flown,
            scale_gain: FLOWN_SCALE_GAIN,
            ..DesignOptions::default()
        }
    }
}

/// Share of [`DesignOptions::time_limit`] the xy block may use before it must return its
/// best iterate; the z block, about a third of the xy block's work (progress.rs), gets the
/// rest, plus whatever xy leaves unused.
pub const XY_SHARE: f64 = 0.75;

impl Default for DesignOptions {
    fn default() -> Self {
        DesignOptions {
            normalisation: Normalisation::Trace,
            method: Method::Auto,
            scale_gain: 0.2,
            vertical_gain: 0.2,
            switching: Switching::None,
            progress: false,
            time_limit: None,
            max_iterations: None,
            rigidity: true,
        }
    }
}

/// A finished, checked design.
#[derive(Debug, Clone)]
pub struct Design {
    pub gains: GainsFile,
    pub report: Report,
    /// Ar (negative semidefinite), interleaved coordinates.
    pub matrix: DMatrix<f64>,
}

/// Design the gains for `formation`.
pub fn design(formation: &Formation, opts: &DesignOptions) -> Result<Design, DesignError> {
    design_observed(formation, opts, &mut |_| {})
}

/// [`design`], calling `observer` after every interior-point iteration (Clarabel's methods
/// report none), e.g. to keep a trace.
pub fn design_observed(
    formation: &Formation,
    opts: &DesignOptions,
    observer: &mut dyn FnMut(&SolverIteration),
) -> Result<Design, DesignError> {
    let start = Instant::now();
    for (name, value) in [
        ("scale_gain", opts.scale_gain),
        ("vertical_gain", opts.vertical_gain),
    ] {
        if !value.is_finite() || value < 0.0 {
            return Err(DesignError::BadOption { name, value });
        }
    }
    let geometry = Geometry::new(&formation.points)?;
    let n = geometry.n();
    let edges = graph::validated_edges(n, &formation.edges)?;
    graph::check_connected(n, &edges)?;
    graph::check_degree(n, &edges)?;
    let extra = opts.switching.graphs(n, &edges)?;
    let limited = opts.time_limit.is_some() || opts.max_iterations.is_some();
    let flown = opts.normalisation == Normalisation::Flown;
    if flown {
        let what = if opts.method == Method::Ipm {
            Some("method ipm")
        } else if !extra.is_empty() {
            Some("a switching set")
        } else if limited {
            Some("a time or iteration limit")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(DesignError::FlownNeedsClarabel { what });
        }
    }
    let method = match opts.method {
        // Only Clarabel has the norm bound's second cone.
        Method::Auto if flown => Method::Split,
        // Only the interior-point solver has switching sets and limits.
        Method::Auto if n >= AUTO_IPM_FROM || !extra.is_empty() || limited => Method::Ipm,
        Method::Auto => Method::Split,
        m => m,
    };
    if !extra.is_empty() && method != Method::Ipm {
        return Err(DesignError::SwitchingNeedsIpm {
            method: method.as_str(),
        });
    }
    if limited && method != Method::Ipm {
        return Err(DesignError::LimitNeedsIpm {
            method: method.as_str(),
        });
    }

    let mut progress = progress::Progress::new(opts.progress);
    let solved = match method {
        Method::Split if flown => solve_split_flown(&geometry, &edges)?,
        Method::Split => solve_split(&geometry, &edges)?,
        Method::Ipm | Method::Auto => {
            let mut tick = |ev: &SolverIteration| {
                progress.tick(ev);
                observer(ev);
            };
            solve_split_ipm(&geometry, &edges, &extra, opts, start, &mut tick)?
        }
        Method::Monolithic => solve_monolithic(&geometry, &edges, flown)?,
    };
    progress.finish();

    // The SDP matrix A is positive semidefinite; the controller uses Ar = -A.
    let mut ar = -solved.params.assemble(n, &edges);
    let mut solver_lambda = solved.lambda;
    let mut bound = solved.bound;
    let mut rescaled_by = None;
    if matches!(opts.normalisation, Normalisation::MaxEntry | Normalisation::Flown) {
        let s = ar.amax();
        ar /= s;
        solver_lambda /= s;
        bound = bound.map(|b| b / s);
        rescaled_by = Some(s);
    }

    let measured = checks::measure(&ar, &geometry, &edges);
    measured.validate()?;
    let lambda_min = measured.lambda_min;
    let switching: Vec<checks::SubgraphCheck> = extra
        .iter()
        .map(|(name, mask)| checks::measure_subgraph(&ar, &geometry, &edges, name, mask))
        .collect();
    // The recombination (split) and the normalisation are closed forms; if the spectrum of
    // the assembled matrix disagrees with them, something upstream is wrong. With a
    // switching set the optimum is the worst graph's rate.
    let worst = switching.iter().map(|s| s.lambda_min).fold(lambda_min, f64::min);
    if !((solver_lambda - worst).abs() <= 1e-6 * worst) {
        return Err(DesignError::LambdaMismatch {
            measured: worst,
            solver: solver_lambda,
        });
    }

    let rigidity = if opts.rigidity {
        rigidity::check(&geometry, &edges)
    } else {
        Rigidity::not_requested()
    };
    let mut gains = gains_file(formation, &ar, &edges, opts, lambda_min, geometry.kernel_dim());
    gains.rigidity = Some(rigidity.record());
    let solve_time = solved.stats.iter().map(|s| s.solve_time).sum();
    let report = Report {
        formation: formation.name.clone(),
        agents: n,
        edges: edges.len(),
        kernel_dim: geometry.kernel_dim(),
        planar: geometry.planar,
        method,
        normalisation: opts.normalisation,
        solver_lambda,
        measured,
        switching,
        graph: GraphSummary::new(n, &edges),
        solves: solved.stats,
        solve_time,
        bound,
        limited: solved.limited.then(|| limit_description(opts)),
        total_time: start.elapsed().as_secs_f64(),
        rescaled_by,
        rigidity,
    };
    Ok(Design {
        gains,
        report,
        matrix: ar,
    })
}

/// The optimum before the max-entry step: trace(A) = 3n - r, or ||A||_2 <= 10 (flown).
struct Solved {
    params: EdgeParams,
    lambda: f64,
    /// Upper bound on the optimal lambda_min (interior-point solves only).
    bound: Option<f64>,
    /// Whether a block stopped at its time or iteration limit (best so far, certified).
    limited: bool,
    stats: Vec<SolveStats>,
}

/// One block's optimum: parameters, lambda_min, and the real trace it was normalised to.
struct BlockOptimum {
    x: Vec<f64>,
    lambda: f64,
    /// Upper bound on the block's optimal lambda, same normalisation as `lambda`.
    bound: Option<f64>,
    limited: bool,
    trace: f64,
    stats: SolveStats,
}

/// "time limit of 5m00s", "limit of 6 iterations per block".
fn limit_description(opts: &DesignOptions) -> String {
    match (opts.time_limit, opts.max_iterations) {
        (Some(d), Some(k)) => format!(
            "time limit of {} and {k} iterations per block",
            clock(d.as_secs_f64())
        ),
        (Some(d), None) => format!("time limit of {}", clock(d.as_secs_f64())),
        (None, Some(k)) => format!("limit of {k} iterations per block"),
        (None, None) => "limit".to_string(),
    }
}

/// Per unit of its real trace, the xy block reaches mu_xy = lambda_xy / trace_xy and the
/// z block mu_z; splitting the budget 3n - r so both reach the same level gives
/// t* = (3n - r) / (1/mu_xy + 1/mu_z), the optimum of the joint problem.
fn recombine(g: &Geometry, xy: BlockOptimum, z: BlockOptimum) -> Result<Solved, DesignError> {
    let total = (3 * g.n() - g.kernel_dim()) as f64;
    let mu_xy = xy.lambda / xy.trace;
    let mu_z = z.lambda / z.trace;
    // The recombined optimum is increasing in each block's, so the same closed form on the
    // blocks' bounds bounds it.
    let bound = match (xy.bound, z.bound) {
        (Some(bx), Some(bz)) if bx > 0.0 && bz > 0.0 => Some(total / (xy.trace / bx + z.trace / bz)),
        _ => None,
    };
    // With a block at lambda <= 0 no split of the budget helps: report that block's value.
    let t_star = if mu_xy > 0.0 && mu_z > 0.0 {
        total / (1.0 / mu_xy + 1.0 / mu_z)
    } else {
        xy.lambda.min(z.lambda)
    };
    if !(t_star > MIN_LAMBDA) {
        let limited_by = if xy.lambda <= z.lambda { "xy" } else { "z" };
        return Err(DesignError::NoStabilisingGain {
            lambda: t_star,
            limited_by: Some(limited_by),
        });
    }
    // Scale each block so its lambda_min is exactly t*.
    let sxy = t_star / xy.lambda;
    let sz = t_star / z.lambda;
    let axy: Vec<f64> = xy.x.iter().map(|v| v * sxy).collect();
    let az: Vec<f64> = z.x.iter().map(|v| v * sz).collect();
    Ok(Solved {
        params: EdgeParams::from_split(&axy, &az),
        lambda: t_star,
        bound,
        limited: xy.limited || z.limited,
        stats: vec![xy.stats, z.stats],
    })
}

/// Two independent SDPs with Clarabel.
fn solve_split(g: &Geometry, edges: &[(usize, usize)]) -> Result<Solved, DesignError> {
    let n = g.n();
    let xy_coeffs = xy_coefficients(n, edges);
    let xy_kernel = g.xy_kernel();
    let xy_basis = range_basis(&xy_kernel);
    let xy_complement = complement_basis(&xy_kernel);
    let xy = maximise_lambda_min(&LmiProblem {
        block: "xy",
        dim: 2 * n,
        coeffs: &xy_coeffs,
        kernel: &xy_basis,
        complement: &xy_complement,
        level: Level::Trace(xy_complement.ncols() as f64),
    })?;

    let z_coeffs = z_coefficients(edges);
    let z_kernel = g.z_kernel();
    let z_basis = range_basis(&z_kernel);
    let z_complement = complement_basis(&z_kernel);
    let z = maximise_lambda_min(&LmiProblem {
        block: "z",
        dim: n,
        coeffs: &z_coeffs,
        kernel: &z_basis,
        complement: &z_complement,
        level: Level::Trace(z_complement.ncols() as f64),
    })?;
    recombine(
        g,
        BlockOptimum {
            x: xy.x,
            lambda: xy.lambda,
            bound: None,
            limited: false,
            trace: xy_complement.ncols() as f64,
            stats: xy.stats,
        },
        BlockOptimum {
            x: z.x,
            lambda: z.lambda,
            bound: None,
            limited: false,
            trace: z_complement.ncols() as f64,
            stats: z.stats,
        },
    )
}

/// The authors' flown design with Clarabel, split: permuted to (x, y, z) blocks,
/// A = realrep(H) (+) C, so ||A||_2 = max(||H||_2, ||C||_2) and lambda_min(Q^T A Q) is the
/// smaller of the blocks' values. The joint problem (maximise the smaller lambda subject to
/// both norms <= 10) is therefore solved by each block alone: maximise its lambda subject
/// to its own norm <= 10, with no budget to share; the optimum t* is the smaller value.
/// When one block limits, the optimum is not unique: the other block may be anything with
/// lambda >= t* and norm <= 10, and the choice changes the largest entry, hence Kd. Skein
/// scales the other block down to lambda = t* exactly, as the trace recombination does: no
/// block gets more gain than the rate needs (CVX in the authors' code returns some point of
/// that optimal set, so Kd can differ from theirs on such graphs; on complete graphs the
/// optimum, A = 10 (I - P_N), is unique).
fn solve_split_flown(g: &Geometry, edges: &[(usize, usize)]) -> Result<Solved, DesignError> {
    let n = g.n();
    let level = Level::NormBound(FLOWN_NORM_BOUND);
    let xy_coeffs = xy_coefficients(n, edges);
    let xy_kernel = g.xy_kernel();
    let xy = maximise_lambda_min(&LmiProblem {
        block: "xy",
        dim: 2 * n,
        coeffs: &xy_coeffs,
        kernel: &range_basis(&xy_kernel),
        complement: &complement_basis(&xy_kernel),
        level,
    })?;
    let z_coeffs = z_coefficients(edges);
    let z_kernel = g.z_kernel();
    let z = maximise_lambda_min(&LmiProblem {
        block: "z",
        dim: n,
        coeffs: &z_coeffs,
        kernel: &range_basis(&z_kernel),
        complement: &complement_basis(&z_kernel),
        level,
    })?;
    let lambda = xy.lambda.min(z.lambda);
    if !(lambda > MIN_LAMBDA * FLOWN_NORM_BOUND) {
        let limited_by = if xy.lambda <= z.lambda { "xy" } else { "z" };
        return Err(DesignError::NoStabilisingGain {
            lambda: lambda / FLOWN_NORM_BOUND,
            limited_by: Some(limited_by),
        });
    }
    let axy: Vec<f64> = xy.x.iter().map(|v| v * lambda / xy.lambda).collect();
    let az: Vec<f64> = z.x.iter().map(|v| v * lambda / z.lambda).collect();
    Ok(Solved {
        params: EdgeParams::from_split(&axy, &az),
        lambda,
        bound: None,
        limited: false,
        stats: vec![xy.stats, z.stats],
    })
}

/// The same two SDPs with the structure-exploiting interior-point solver; `extra` adds one
/// LMI per switching graph. lambda per block is the smallest over all its graphs,
/// recomputed from the returned parameters. With a time or iteration limit a block that
/// runs out returns its last iterate, accepted only if that lambda is positive.
fn solve_split_ipm(
    g: &Geometry,
    edges: &[(usize, usize)],
    extra: &[(String, Vec<bool>)],
    opts: &DesignOptions,
    start: Instant,
    tick: &mut dyn FnMut(&SolverIteration),
) -> Result<Solved, DesignError> {
    let mut blocks = vec![ipm::Block {
        active: vec![true; edges.len()],
    }];
    blocks.extend(extra.iter().map(|(_, mask)| ipm::Block { active: mask.clone() }));
    let parts = [split_ipm::Part::Xy, split_ipm::Part::Z];
    let limited = opts.time_limit.is_some() || opts.max_iterations.is_some();
    let mut out = Vec::new();
    for (index, part) in parts.into_iter().enumerate() {
        let block = part.name();
        let block_start = Instant::now();
        let limits = ipm::Limits {
            max_iter: opts.max_iterations.unwrap_or(ipm::MAX_ITER),
            deadline: opts.time_limit.map(|budget| match part {
                split_ipm::Part::Xy => start + budget.mul_f64(XY_SHARE),
                split_ipm::Part::Z => start + budget,
            }),
            best_so_far: limited,
        };
        let pp = split_ipm::PartProblem::new(part, g, edges);
        let mut eta = progress::Eta::default();
        let mut on_iteration = |it: &ipm::Iteration| {
            eta.push(it.elapsed, it.rel_gap);
            let mut left = eta.design_left(index, parts.len(), limits.max_iter);
            if let Some(d) = limits.deadline {
                let until = d.saturating_duration_since(Instant::now()).as_secs_f64();
                let overall = opts
                    .time_limit
                    .map(|b| {
                        (start + b)
                            .saturating_duration_since(Instant::now())
                            .as_secs_f64()
                    })
                    .unwrap_or(until);
                left = Some(left.map_or(overall, |l| l.min(overall)));
            }
            tick(&SolverIteration {
                block,
                block_index: index,
                blocks: parts.len(),
                ipm: *it,
                elapsed: start.elapsed().as_secs_f64(),
                eta: left,
            });
        };
        // The solver's errors already say what went wrong and in which block; an Ok is a
        // usable optimum (Solved or AlmostSolved) or, with a limit, a candidate (BestSoFar).
        let res = pp.solve(&blocks, limits, &mut on_iteration)?;
        let lambda = blocks
            .iter()
            .map(|b| pp.lambda_min(&pp.matrix(&res.x, &b.active)))
            .fold(f64::INFINITY, f64::min);
        let stopped_early = res.status == ipm::Status::BestSoFar;
        if stopped_early && !(lambda > MIN_LAMBDA) {
            return Err(DesignError::NoCertifiedGain {
                limit: limit_description(opts),
                block,
                iterations: res.iterations,
                lambda,
            });
        }
        let wall = block_start.elapsed().as_secs_f64();
        let stats = SolveStats {
            block,
            status: format!("{:?}", res.status),
            iterations: res.iterations,
            solve_time: wall,
            wall_time: wall,
            lmi_size: pp.n - pp.kernel.ncols(),
            variables: res.x.len() + 1,
            rel_gap: res.rel_gap,
            bound: Some(res.bound),
            pinf: Some(res.pinf),
            phases: vec![
                ("schur", res.time_schur),
                ("kkt", res.time_kkt),
                ("dense", res.time_dense),
            ],
        };
        // The bound is the block's primal objective; it can sit a rounding below the
        // recomputed lambda of a converged solve, never usefully.
        let bound = (res.bound.is_finite() && res.bound > 0.0).then(|| res.bound.max(lambda));
        out.push(BlockOptimum {
            x: res.x,
            lambda,
            bound,
            limited: stopped_early,
            trace: pp.real_trace,
            stats,
        });
    }
    let z = out.pop().expect("z block");
    let xy = out.pop().expect("xy block");
    recombine(g, xy, z)
}

/// One SDP on the interleaved 3n x 3n matrix, LMI of size 3n - r; with `flown`, the
/// authors' spectral-norm bound instead of the trace row (their formulation as written).
fn solve_monolithic(g: &Geometry, edges: &[(usize, usize)], flown: bool) -> Result<Solved, DesignError> {
    let n = g.n();
    let coeffs = full_coefficients(edges);
    let kernel = g.full_kernel();
    let basis = range_basis(&kernel);
    let complement = complement_basis(&kernel);
    let full = maximise_lambda_min(&LmiProblem {
        block: "full",
        dim: 3 * n,
        coeffs: &coeffs,
        kernel: &basis,
        complement: &complement,
        level: if flown {
            Level::NormBound(FLOWN_NORM_BOUND)
        } else {
            Level::Trace(complement.ncols() as f64)
        },
    })?;
    let floor = if flown {
        MIN_LAMBDA * FLOWN_NORM_BOUND
    } else {
        MIN_LAMBDA
    };
    if !(full.lambda > floor) {
        return Err(DesignError::NoStabilisingGain {
            lambda: full.lambda,
            limited_by: None,
        });
    }
    Ok(Solved {
        params: EdgeParams::from_full(&full.x),
        lambda: full.lambda,
        bound: None,
        limited: false,
        stats: vec![full.stats],
    })
}

/// Agent i's row: for each neighbour j, (a, b, c) of the block Ar_ij, read from i's rows
/// of Ar, so b has the sign agent i needs (b_ji = -b_ij).
fn gains_file(
    formation: &Formation,
    ar: &DMatrix<f64>,
    edges: &[(usize, usize)],
    opts: &DesignOptions,
    lambda_min: f64,
    kernel_dim: usize,
) -> GainsFile {
    let n = formation.points.len();
    let mut nbrs = vec![Vec::new(); n];
    for &(i, j) in edges {
        nbrs[i].push(j);
        nbrs[j].push(i);
    }
    let pts = &formation.points;
    let agents = (0..n)
        .map(|i| {
            let mut js = nbrs[i].clone();
            js.sort_unstable();
            AgentGains {
                id: i as u32,
                neighbors: js
                    .into_iter()
                    .map(|j| NeighborGain {
                        id: j as u32,
                        a: ar[(3 * i, 3 * j)],
                        b: ar[(3 * i + 1, 3 * j)],
                        c: ar[(3 * i + 2, 3 * j + 2)],
                        distance: kernel::dist(&pts[i], &pts[j]),
                        dz: pts[j][2] - pts[i][2],
                    })
                    .collect(),
            }
        })
        .collect();
    GainsFile {
        reshapes: Vec::new(),
        version: skein_config::gains::GAINS_FORMAT_VERSION,
        formation: formation.name.clone(),
        normalisation: opts.normalisation.as_str().into(),
        lambda_min,
        kernel_dim,
        k_d: opts.scale_gain * lambda_min,
        k_v: opts.vertical_gain * lambda_min,
        agents,
        rigidity: None,
    }
}
