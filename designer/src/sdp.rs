//! One "maximise lambda_min" SDP, solved with Clarabel.
//!
//! Given coefficient matrices M_k on R^dim, an orthonormal basis P of the kernel and Q of
//! its complement, solve
//!
//! ```text
//!   maximise t  over x, t
//!   s.t.  M(x) P = 0,   tr M(x) = T,   Q^T M(x) Q - t I >= 0,      M(x) = sum_k x_k M_k
//! ```
//!
//! or, for the authors' flown design ([`Level::NormBound`]), the same with the trace row
//! replaced by the spectral-norm bound `Q^T M(x) Q <= U I` (a second PSD cone). Since
//! M(x) P = 0 and Q^T M Q >= t I > 0 make M(x) = Q (Q^T M Q) Q^T positive semidefinite,
//! `||M(x)||_2 <= U` is exactly that bound.
//!
//! The kernel condition is linear in x, so it is eliminated exactly: x = Z y with Z an
//! orthonormal basis of its null space (SVD, which also discards the always-present
//! redundant rows). Only the trace row stays as an equality, so the KKT system has no
//! dependent rows, and A N = 0 holds to rounding whatever the solver's accuracy.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;

use crate::blocks::{combine, Entries};
use crate::error::DesignError;
use crate::linalg::{null_space, sorted_eigenvalues, svec_index, svec_len};

/// Clarabel's default gap tolerance is 1e-8; the complete-graph oracle is checked to
/// 1e-9, and tightening costs only a couple of iterations on these well-scaled problems.
/// Harder instances (flat optimal faces, n >= 20) often end `AlmostSolved` instead, when
/// the dual residual stalls around 1e-6. That is accepted: lambda_min is recomputed from
/// the returned (exactly kernel-feasible) parameters, so a reduced-accuracy solve can only
/// be slightly suboptimal, never wrong (worst seen: 4e-6 relative, rand20-knn6).
const TOL: f64 = 1e-10;

pub struct LmiProblem<'a> {
    pub block: &'static str,
    pub dim: usize,
    pub coeffs: &'a [Entries],
    /// Orthonormal basis of the kernel, dim x r.
    pub kernel: &'a DMatrix<f64>,
    /// Orthonormal basis of the kernel's complement, dim x m.
    pub complement: &'a DMatrix<f64>,
    /// How the overall level is fixed.
    pub level: Level,
}

/// The normalisation row of the SDP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Level {
    /// tr M(x) = T (the LMI size m makes t about 1).
    Trace(f64),
    /// ||M(x)||_2 <= U, i.e. Q^T M(x) Q <= U I (FindGains3D_Ver1_0: U = 10).
    NormBound(f64),
}

/// What one solver call did, for the report.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveStats {
    pub block: &'static str,
    /// The solver's status (Debug name): "Solved" or "AlmostSolved".
    pub status: String,
    pub iterations: u32,
    /// Clarabel's own setup + solve time, seconds.
    pub solve_time: f64,
    /// Wall time including building the problem, seconds.
    pub wall_time: f64,
    /// Size of the LMI (m).
    pub lmi_size: usize,
    /// Free variables after eliminating the kernel equalities (plus t).
    pub variables: usize,
    /// Relative primal-dual objective gap at termination.
    pub rel_gap: f64,
    /// Upper bound on the block's optimal LMI level (the primal objective; Skein's
    /// interior-point solver only), valid up to the primal residual `pinf`.
    pub bound: Option<f64>,
    pub pinf: Option<f64>,
    /// Where the solver's time went (seconds), when it reports it.
    pub phases: Vec<(&'static str, f64)>,
}

pub struct LmiOptimum {
    /// Parameters, with tr M(x) = T exactly ([`Level::Trace`]), or with
    /// ||M(x)||_2 <= U to the solver's tolerance ([`Level::NormBound`]).
    pub x: Vec<f64>,
    /// lambda_min(Q^T M(x) Q), recomputed from x (not the solver's t).
    pub lambda: f64,
    pub stats: SolveStats,
}

pub fn maximise_lambda_min(p: &LmiProblem) -> Result<LmiOptimum, DesignError> {
    let start = Instant::now();
    let k = p.coeffs.len();
    let m = p.complement.ncols();
    let r = p.kernel.ncols();

    // Equality rows (M_k P)[row, col] for every kernel column.
    let mut g = DMatrix::zeros(p.dim * r, k);
    for (var, entries) in p.coeffs.iter().enumerate() {
        for &(row, col, v) in entries {
            for c in 0..r {
                g[(c * p.dim + row, var)] += v * p.kernel[(col, c)];
            }
        }
    }
    // The rows are sums of ±1 coefficients times orthonormal kernel entries: O(1) data.
    let z = null_space(&g, 1.0);
    let d = z.ncols();

    let tau: Vec<f64> = p
        .coeffs
        .iter()
        .map(|e| e.iter().filter(|(r, c, _)| r == c).map(|(_, _, v)| v).sum())
        .collect();
    let tau_z: Vec<f64> = (0..d).map(|l| (0..k).map(|i| tau[i] * z[(i, l)]).sum()).collect();
    let tau_norm = tau_z.iter().map(|v| v * v).sum::<f64>().sqrt();

    let mut stats = SolveStats {
        block: p.block,
        status: String::new(),
        iterations: 0,
        solve_time: 0.0,
        wall_time: 0.0,
        lmi_size: m,
        variables: d + 1,
        rel_gap: 0.0,
        bound: None,
        pinf: None,
        phases: Vec::new(),
    };
    let trace_level = match p.level {
        Level::Trace(t) => Some(t),
        Level::NormBound(_) => None,
    };
    if d == 0 || (trace_level.is_some() && tau_norm < 1e-9) {
        // Only traceless (hence not PSD unless zero) matrices satisfy the kernel
        // condition, so the trace row cannot be met: the same verdict as the
        // interior-point solver's stalled equality residual.
        return Err(DesignError::Infeasible { block: p.block });
    }

    // svec(Q^T M_k Q) for every variable, then times Z. M_k has at most 8 entries, so each
    // projection is a handful of rank-1 updates on the rows of Q.
    let l = svec_len(m);
    let qt = p.complement.transpose(); // column `row` of qt = row `row` of Q, contiguous
    let sqrt2 = std::f64::consts::SQRT_2;
    let mut fs = DMatrix::zeros(l, k);
    for (var, entries) in p.coeffs.iter().enumerate() {
        let mut col = fs.column_mut(var);
        for &(row, c, v) in entries {
            let qa = qt.column(row);
            let qb = qt.column(c);
            for j in 0..m {
                let vb = v * qb[j];
                for i in 0..=j {
                    // (Q^T M Q)_ij gets v * Q[row, i] * Q[c, j]
                    col[svec_index(i, j)] += qa[i] * vb;
                }
            }
        }
        // The entries list both triangles, so the loop above formed the upper triangle of
        // the full symmetric product; scale off-diagonals for Clarabel's svec.
        for j in 0..m {
            for i in 0..j {
                col[svec_index(i, j)] *= sqrt2;
            }
        }
    }
    let fz = &fs * &z; // l x d

    // Variables v = (y_1..y_d, t). Rows: [trace (zero cone); svec LMI (PSD cone)], or
    // [svec LMI (PSD cone); svec bound (PSD cone)] with a norm bound.
    // Clarabel: A v + s = b. Trace: s = T - tau_z.y = 0. LMI: s = svec(F(y) - tI) = -A v.
    // Bound: s = svec(U I - F(y)) = b - A v with b = svec(U I).
    let lmi0 = usize::from(trace_level.is_some());
    let bound0 = lmi0 + l;
    let nrows = match p.level {
        Level::Trace(_) => 1 + l,
        Level::NormBound(_) => 2 * l,
    };
    let mut colptr = Vec::with_capacity(d + 2);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for col in 0..d {
        if trace_level.is_some() && tau_z[col] != 0.0 {
            rowval.push(0);
            nzval.push(tau_z[col]);
        }
        for i in 0..l {
            let v = fz[(i, col)];
            if v != 0.0 {
                rowval.push(lmi0 + i);
                nzval.push(-v);
            }
        }
        if let Level::NormBound(_) = p.level {
            for i in 0..l {
                let v = fz[(i, col)];
                if v != 0.0 {
                    rowval.push(bound0 + i);
                    nzval.push(v);
                }
            }
        }
        colptr.push(rowval.len());
    }
    for j in 0..m {
        rowval.push(lmi0 + svec_index(j, j));
        nzval.push(1.0);
    }
    colptr.push(rowval.len());
    let a = CscMatrix::new(nrows, d + 1, colptr, rowval, nzval);
    let mut b = vec![0.0; nrows];
    let cones = match p.level {
        Level::Trace(t) => {
            b[0] = t;
            vec![SupportedConeT::ZeroConeT(1), SupportedConeT::PSDTriangleConeT(m)]
        }
        Level::NormBound(u) => {
            for j in 0..m {
                b[bound0 + svec_index(j, j)] = u;
            }
            vec![
                SupportedConeT::PSDTriangleConeT(m),
                SupportedConeT::PSDTriangleConeT(m),
            ]
        }
    };
    let mut q = vec![0.0; d + 1];
    q[d] = -1.0;
    let pmat = CscMatrix::zeros((d + 1, d + 1));

    // faer + no dynamic regularisation: the only combination that solved every instance
    // in the reference grid (QDLDL and/or regularisation give NumericalError at step 1).
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .direct_solve_method("faer".into())
        .dynamic_regularization_enable(false)
        .tol_gap_abs(TOL)
        .tol_gap_rel(TOL)
        .tol_feas(TOL)
        // Q^T M(x) Q is dense, so chordal decomposition would find one clique anyway.
        .chordal_decomposition_enable(false)
        .build()
        .map_err(|e| DesignError::Setup {
            block: p.block,
            message: e.to_string(),
        })?;
    let mut solver =
        DefaultSolver::new(&pmat, &q, &a, &b, &cones, settings).map_err(|e| DesignError::Setup {
            block: p.block,
            message: e.to_string(),
        })?;
    solver.solve();
    let sol = &solver.solution;
    stats.status = format!("{:?}", sol.status);
    stats.iterations = sol.iterations;
    stats.solve_time = sol.solve_time;
    stats.rel_gap = (sol.obj_val - sol.obj_val_dual).abs() / sol.obj_val.abs().max(1e-300);
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::MaxIterations => {
            return Err(DesignError::IterationLimit {
                block: p.block,
                iterations: stats.iterations,
                rel_gap: stats.rel_gap,
            })
        }
        _ => {
            return Err(DesignError::Solver {
                block: p.block,
                status: stats.status,
                iterations: stats.iterations,
            })
        }
    }
    if sol.x.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Numerical {
            block: p.block,
            what: "Clarabel returned a non-finite solution",
        });
    }

    let mut x: Vec<f64> = (0..k)
        .map(|i| (0..d).map(|c| z[(i, c)] * sol.x[c]).sum())
        .collect();
    let mx = combine(p.dim, p.coeffs, &x);
    let proj = p.complement.transpose() * mx * p.complement;
    let ev = sorted_eigenvalues(&proj);
    let s = match p.level {
        // The trace row is met only to the solver's feasibility tolerance; make it exact.
        Level::Trace(t) => {
            let tr: f64 = x.iter().zip(&tau).map(|(a, b)| a * b).sum();
            if tr.abs() > 1e-12 {
                t / tr
            } else {
                1.0
            }
        }
        // The bound holds to the solver's tolerance; scale down onto it if it is exceeded,
        // so ||M(x)||_2 <= U holds to rounding (scaling never changes which gain it is).
        Level::NormBound(u) => {
            let top = ev.last().copied().unwrap_or(0.0);
            if top > u {
                u / top
            } else {
                1.0
            }
        }
    };
    x.iter_mut().for_each(|v| *v *= s);
    let lambda = ev[0] * s;
    stats.wall_time = start.elapsed().as_secs_f64();
    Ok(LmiOptimum { x, lambda, stats })
}
