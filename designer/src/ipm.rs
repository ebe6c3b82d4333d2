//! A primal-dual interior-point method for the edge-parameter SDPs, in Schur-complement
//! form (the SDPT3/DSDP family): HKM search direction, Mehrotra predictor-corrector.
//!
//! Why a dedicated solver: Clarabel (and every generic conic IPM with a MOSEK-like KKT)
//! stores each PSD cone's scaling as a dense svec x svec block, so one iteration costs
//! O(m^6) for an m x m LMI; that is what stops the split form near n = 50. Here every data
//! matrix is an edge term U_e m U_e^T with U_e = [e_i, e_j] and m a fixed 2 x 2 pattern, so
//! the Schur matrix entries
//!
//! ```text
//!   M_kl = Re tr(A_k X A_l S^{-1}) = Re tr(m_k X[e, f] m_l S^{-1}[f, e])
//! ```
//!
//! need only 2 x 2 blocks of X and S^{-1}: forming M costs O(|E|^2), and everything else is
//! dense n x n or Schur-sized linear algebra, O(n^3) per iteration in all.
//!
//! The problem, with y = (x, t), one LMI block per graph in the set (block 0 is the base):
//!
//! ```text
//!   maximise t   s.t.   S_b = K K^* + Pi A_b(x) Pi - t Pi  >= 0   for every block b,
//!                       E x = f   (kernel rows A(x) K = 0 and the trace row)
//! ```
//!
//! with K an orthonormal basis of the kernel (complex n x r) and Pi = I - K K^*. S_b >= 0
//! is exactly Q^* A_b(x) Q >= t I for any orthonormal basis Q of range(Pi), without ever
//! forming Q; the K K^* term is a constant identity block that keeps S_b invertible. The
//! LMI matrices are Hermitian: the xy block is solved as the n x n Hermitian H (half the
//! size of its real 2n x 2n form, about 4x fewer flops), the z block as a real matrix
//! stored with zero imaginary parts.
//!
//! The iterates stay dual feasible (S is rebuilt from y each step, so A^T y + S = C
//! exactly); the primal X and the equalities E y = f are reached by the Newton steps. Step
//! lengths come from Lanczos on L^{-1} dX L^{-*}, confirmed by a Cholesky factorisation.

use std::time::{Duration, Instant};

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::DenseSolveCore;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{c64, Accum, Mat, Par, Side};
use rayon::prelude::*;

use crate::error::DesignError;

/// A 2 x 2 Hermitian coefficient pattern on the node pair (i, j) of an edge.
pub type Pattern = [[c64; 2]; 2];

/// One LMI block: the graph's edges that carry gain in it.
pub struct Block {
    /// Per edge of the problem, whether it is present in this block's graph.
    pub active: Vec<bool>,
}

pub struct Problem<'a> {
    /// Which problem this is ("xy", "z"), for the error messages.
    pub block: &'static str,
    /// Number of nodes; the LMI matrices are n x n.
    pub n: usize,
    /// Undirected edges (i < j).
    pub edges: &'a [(usize, usize)],
    /// Variables per edge, each with its pattern; variable index = edge * patterns.len() + s.
    pub patterns: &'a [Pattern],
    /// Orthonormal basis of the kernel, n x r.
    pub kernel: &'a Mat<c64>,
    pub blocks: &'a [Block],
    /// Equality rows on x (p x k, k = edges * patterns), right-hand sides f.
    pub eq: &'a Mat<f64>,
    pub eq_rhs: &'a [f64],
    /// Optional change of variables x = T u (sparse columns of T, over x indices) that
    /// satisfies some equalities by construction; `eq` then holds only the others. The
    /// Newton systems are solved for u: M' = T^T M T, E' = E T, which shrinks both.
    pub transform: Option<&'a [Vec<(usize, f64)>]>,
    pub limits: Limits,
}

/// When to stop short of the optimum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Iteration limit; [`MAX_ITER`] unless a caller wants to stop early.
    pub max_iter: u32,
    /// Stop before an iteration that would end after this instant (the previous
    /// iteration's duration is the estimate).
    pub deadline: Option<Instant>,
    /// When the iteration limit or the deadline comes first, return the current iterate
    /// (equalities restored) as [`Status::BestSoFar`] instead of an error. The caller must
    /// certify it: its LMI level is recomputed from the gain, which may not be positive.
    pub best_so_far: bool,
}

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            max_iter: MAX_ITER,
            deadline: None,
            best_so_far: false,
        }
    }
}

/// x = T u with t carried through as the last coordinate.
struct Reduce<'a> {
    cols: Option<&'a [Vec<(usize, f64)>]>,
    k: usize,
}

impl Reduce<'_> {
    fn dim(&self) -> usize {
        self.cols.map_or(self.k, |c| c.len()) + 1
    }
    /// Full-space vector from reduced coordinates.
    fn expand(&self, u: &[f64]) -> Vec<f64> {
        let Some(cols) = self.cols else { return u.to_vec() };
        let mut x = vec![0.0; self.k + 1];
        for (c, col) in cols.iter().enumerate() {
            for &(i, v) in col {
                x[i] += v * u[c];
            }
        }
        x[self.k] = u[cols.len()];
        x
    }
    /// T^T v.
    fn restrict(&self, v: &[f64]) -> Vec<f64> {
        let Some(cols) = self.cols else { return v.to_vec() };
        let mut out: Vec<f64> = cols
            .iter()
            .map(|col| col.iter().map(|&(i, c)| c * v[i]).sum())
            .collect();
        out.push(v[self.k]);
        out
    }
    /// T^T M T for symmetric M (full space), one output column at a time (in parallel),
    /// so only M and the result exist at once; M is freed before the caller factorises.
    fn sandwich(&self, m: Mat<f64>) -> Mat<f64> {
        let Some(cols) = self.cols else { return m };
        let md = self.dim();
        let full = m.nrows();
        let t_col = [(self.k, 1.0)];
        let col_of = |c: usize| -> &[(usize, f64)] {
            if c < cols.len() {
                &cols[c]
            } else {
                &t_col
            }
        };
        let mut out = Mat::<f64>::zeros(md, md);
        out.par_col_chunks_mut(1).enumerate().for_each(|(c, mut dst)| {
            // M T[:, c] (columns of T are short), then T^T of it.
            let mut mt = vec![0.0; full];
            for &(i, v) in col_of(c) {
                mt.iter_mut()
                    .zip(m.col_as_slice(i))
                    .for_each(|(d, s)| *d += v * s);
            }
            for r in 0..md {
                dst[(r, 0)] = col_of(r).iter().map(|&(i, v)| v * mt[i]).sum();
            }
        });
        drop(m);
        out
    }
    /// E T.
    fn right(&self, e: &Mat<f64>) -> Mat<f64> {
        let Some(cols) = self.cols else { return e.clone() };
        let md = self.dim();
        Mat::from_fn(e.nrows(), md, |r, c| {
            if c < cols.len() {
                cols[c].iter().map(|&(i, v)| v * e[(r, i)]).sum()
            } else {
                e[(r, self.k)]
            }
        })
    }
}

/// How a successful solve ended. Everything else is an error: the equalities cannot be met
/// ([`DesignError::Infeasible`]), the iteration limit came first
/// ([`DesignError::IterationLimit`]), progress stopped far from the optimum
/// ([`DesignError::Stalled`]) or a factorisation broke down ([`DesignError::Numerical`],
/// [`DesignError::RankDeficient`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Gap, primal and equality residuals all below their tolerances.
    Solved,
    /// Stopped early (a stall, a failed factorisation or the iteration limit) with the best
    /// iterate's gap below [`TOL_ALMOST`].
    AlmostSolved,
    /// The iteration limit or the deadline came first ([`Problem::best_so_far`]): the last
    /// dual iterate with the equalities restored. Not certified here.
    BestSoFar,
}

/// Why the main loop stopped short of `Solved`.
enum Stop {
    Limit,
    Deadline,
    Stalled,
    /// The KKT factorisation failed after a usable iterate was found.
    Factor(DesignError),
}

pub struct Outcome {
    pub x: Vec<f64>,
    pub status: Status,
    pub iterations: u32,
    pub rel_gap: f64,
    /// The primal objective f^T w at the returned iterate: an upper bound on the optimal t
    /// up to the primal residual `pinf` (weak duality needs A(X) + E^T w = b exactly).
    pub bound: f64,
    /// Relative primal residual at the returned iterate.
    pub pinf: f64,
    /// Where the time went, seconds: forming the Schur matrix, factorising/solving the KKT
    /// system, and the dense n x n work (inverses, products, step lengths).
    pub time_schur: f64,
    pub time_kkt: f64,
    pub time_dense: f64,
}

/// Relative gap and feasibility at which to stop. Tighter than Clarabel's 1e-8 so that the
/// complete-graph closed form holds to 1e-9 in lambda.
pub const TOL: f64 = 1e-10;
/// Primal residual |b - A(X) - E^T w|: X only certifies the bound, y (always feasible after
/// the final equality clean-up) is the answer, so this can be looser.
const TOL_PRIMAL: f64 = 1e-7;
/// Largest primal residual of an iterate kept as the `AlmostSolved` answer.
const TOL_BEST_PRIMAL: f64 = 1e-5;
/// Stop with `AlmostSolved` if progress stalls below this gap.
pub const TOL_ALMOST: f64 = 1e-7;
pub const MAX_ITER: u32 = 80;
/// Fraction of the way to the boundary of the PSD cone a step may go.
const STEP_FRACTION: f64 = 0.98;
const LANCZOS_STEPS: usize = 40;
/// Step reduction while the checked point is outside the cone: a Cholesky factorisation
/// per try is cheap next to the KKT system, so fine steps lose little length.
const BACKTRACK: f64 = 0.9;

fn c(re: f64) -> c64 {
    c64::new(re, 0.0)
}

/// What one iteration saw, for progress displays and traces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iteration {
    pub iteration: u32,
    /// The dual objective: the LMI level of the current (dual-feasible) iterate.
    pub t: f64,
    /// Duality gap sum_b <X_b, S_b> relative to 1 + |t|.
    pub rel_gap: f64,
    /// Primal objective f^T w (an upper bound on the optimum once `pinf` is 0).
    pub bound: f64,
    /// Relative primal residual |b - A(X) - E^T w| / (1 + |b|).
    pub pinf: f64,
    /// Relative equality residual |f - E y| / (1 + |f|).
    pub dinf: f64,
    pub mu: f64,
    /// Primal and dual step lengths of the step that led here (0 at the start).
    pub step_primal: f64,
    pub step_dual: f64,
    /// Seconds since the solve started.
    pub elapsed: f64,
    /// Cumulative seconds in the Schur matrix, the KKT system and the dense work.
    pub time_schur: f64,
    pub time_kkt: f64,
    pub time_dense: f64,
}

/// Iteration callback, called once per iteration before the step.
pub type Progress<'a> = &'a mut dyn FnMut(&Iteration);

pub fn solve(p: &Problem, progress: Progress) -> Result<Outcome, DesignError> {
    let n = p.n;
    let nv = p.patterns.len();
    let k = p.edges.len() * nv;
    let m = k + 1; // + t
    let nb = p.blocks.len();
    let kk = p.kernel;
    if p.eq.ncols() != k || p.eq.nrows() != p.eq_rhs.len() {
        return Err(DesignError::Setup {
            block: p.block,
            message: format!(
                "{} x {} equality rows for {k} variables and {} right-hand sides",
                p.eq.nrows(),
                p.eq.ncols(),
                p.eq_rhs.len()
            ),
        });
    }
    // Equality rows sorted by their first nonzero column (see Kkt::factor); the order of
    // the rows is otherwise irrelevant (w is internal).
    let order: Vec<usize> = (0..p.eq.nrows()).collect();
    let eq = Mat::<f64>::from_fn(
        order.len(),
        m,
        |r, c| if c < k { p.eq[(order[r], c)] } else { 0.0 },
    );
    let eq_rhs: Vec<f64> = order.iter().map(|&r| p.eq_rhs[r]).collect();
    let reduce = Reduce { cols: p.transform, k };
    let eq_red = reduce.right(&eq);
    let starts: Vec<usize> = (0..eq_red.nrows())
        .map(|r| (0..eq_red.ncols()).find(|&c| eq_red[(r, c)] != 0.0).unwrap_or(0))
        .collect();
    // Rows must stay sorted by start for the grouped KKT products.
    let mut order2: Vec<usize> = (0..eq_red.nrows()).collect();
    order2.sort_by_key(|&r| starts[r]);
    let eq = Mat::<f64>::from_fn(order2.len(), m, |r, c| eq[(order2[r], c)]);
    let eq_red = Mat::<f64>::from_fn(order2.len(), eq_red.ncols(), |r, c| eq_red[(order2[r], c)]);
    let eq_rhs: Vec<f64> = order2.iter().map(|&r| eq_rhs[r]).collect();
    let starts: Vec<usize> = order2.iter().map(|&r| starts[r]).collect();

    let mut times = [0.0f64; 3];
    // Dual-feasible start: x = 0, t = -1 gives S = K K^* + Pi = I.
    let mut y = vec![0.0; m];
    y[k] = -1.0;
    let mut xs: Vec<Mat<c64>> = (0..nb).map(|_| Mat::identity(n, n)).collect();
    let mut w = vec![0.0; eq.nrows()];
    let total_dim = (nb * n) as f64;
    let b_norm = 1.0;
    let f_norm = eq_rhs.iter().map(|v| v * v).sum::<f64>().sqrt();

    let trace = std::env::var_os("SKEIN_IPM_TRACE").is_some();
    let started = Instant::now();
    let mut iter_started = started;
    let mut last_iter = Duration::ZERO;
    let mut steps = (0.0, 0.0);
    let mut bound: f64;
    let mut pinf: f64;
    let mut solved = false;
    let mut stop = Stop::Limit;
    let mut gaps: Vec<f64> = Vec::new();
    let mut dinfs: Vec<f64> = Vec::new();
    let mut pinfs: Vec<f64> = Vec::new();
    let mut it = 0;
    let mut rel_gap: f64;
    // (y, relative gap, bound, primal residual) of the best near-optimal iterate.
    let mut best: Option<(Vec<f64>, f64, f64, f64)> = None;
    let mut kkt_last: Option<Kkt> = None;
    // Every iterate is evaluated (residuals, gap, progress) before the limits are looked at,
    // so the iterate after the last allowed step is judged like any other, and a
    // `BestSoFar` result carries its own gap and bound.
    loop {
        let td = Instant::now();
        let ss: Vec<Mat<c64>> = (0..nb).map(|b| slack(p, b, &y)).collect();
        let mut ys = Vec::with_capacity(nb); // S^{-1}
        for s in &ss {
            let llt = s.llt(Side::Lower).map_err(|_| DesignError::Numerical {
                block: p.block,
                what: "the dual slack matrix lost positive definiteness",
            })?;
            ys.push(llt.inverse());
        }
        let gap: f64 = (0..nb).map(|b| re_inner(&xs[b], &ss[b])).sum();
        let mu = gap / total_dim;
        let t = y[k];
        // Primal residual b - A(X) - E^T w, equality residual f - E y.
        let ax = apply_a(p, &xs.iter().map(|x| project(x, kk)).collect::<Vec<_>>());
        let mut rp_full: Vec<f64> = (0..m).map(|i| -ax[i]).collect();
        rp_full[k] += 1.0;
        let mut rp = reduce.restrict(&rp_full);
        for (r, &wr) in w.iter().enumerate() {
            for (i, v) in rp.iter_mut().enumerate() {
                *v -= eq_red[(r, i)] * wr;
            }
        }
        let re: Vec<f64> = (0..eq.nrows())
            .map(|r| eq_rhs[r] - (0..m).map(|i| eq[(r, i)] * y[i]).sum::<f64>())
            .collect();
        pinf = norm(&rp) / (1.0 + b_norm);
        let dinf = norm(&re) / (1.0 + f_norm);
        rel_gap = gap / (1.0 + t.abs());
        bound = eq_rhs.iter().zip(&w).map(|(f, w)| f * w).sum();
        let now = Instant::now();
        if it > 0 {
            last_iter = now - iter_started;
        }
        iter_started = now;
        progress(&Iteration {
            iteration: it,
            t,
            rel_gap,
            bound,
            pinf,
            dinf,
            mu,
            step_primal: steps.0,
            step_dual: steps.1,
            elapsed: (now - started).as_secs_f64(),
            time_schur: times[0],
            time_kkt: times[1],
            time_dense: times[2],
        });
        if trace {
            eprintln!(
                "ipm it {it:2}: t {t:.12} gap {rel_gap:.2e} pinf {pinf:.2e} dinf {dinf:.2e} mu {mu:.2e} bound {bound:.12} steps {:.3} {:.3} ({:.2} s)",
                steps.0,
                steps.1,
                last_iter.as_secs_f64()
            );
        }
        // A usable answer: the dual iterate (the gain) meets the equalities and the gap is
        // small; the primal residual only qualifies the certificate. Near the optimum it can
        // grow from rounding in the Schur system: cube1000-knn6's z block ended at gap 3e-11
        // with it stuck at 1.5e-6, and a gate of 1e-6 threw that solve away as `Stalled`.
        if dinf < 1e-9 && pinf < TOL_BEST_PRIMAL && rel_gap < 1e-6 {
            best = Some((y.clone(), rel_gap, bound, pinf));
        }
        if rel_gap < TOL && pinf < TOL_PRIMAL && dinf < TOL {
            solved = true;
            break;
        }
        // Full dual steps satisfy the (linear) equalities exactly, so a residual that stays
        // put is an inconsistent system, not slow progress.
        dinfs.push(dinf);
        if dinfs.len() > 10 && dinf > 1e-4 && dinf > 0.9 * dinfs[dinfs.len() - 6] {
            return Err(DesignError::Infeasible { block: p.block });
        }
        // Rounding in the Schur system limits how far the gap can fall; once it is small
        // and has stopped falling, more iterations only burn time.
        gaps.push(rel_gap);
        if gaps.len() > 5 && rel_gap < 1e-8 && rel_gap > 0.7 * gaps[gaps.len() - 6] {
            stop = Stop::Stalled;
            break;
        }
        // Gap and equalities converged but the primal residual (only a certificate, see
        // TOL_PRIMAL) has stopped falling: seen from n = 200 on, with the gap near 1e-12 and
        // the residual stuck just above 1e-7 for a dozen more iterations that change nothing.
        pinfs.push(pinf);
        if rel_gap < TOL && dinf < TOL && pinfs.len() > 3 && pinf > 0.8 * pinfs[pinfs.len() - 4] {
            stop = Stop::Stalled;
            break;
        }
        if it >= p.limits.max_iter {
            stop = Stop::Limit;
            break;
        }
        // The deadline: stop before an iteration that, at the last one's pace, would end
        // after it (so the caller still has the time to certify the result).
        if p.limits.deadline.is_some_and(|d| now + last_iter >= d) {
            stop = Stop::Deadline;
            break;
        }

        let xt: Vec<Mat<c64>> = xs.iter().map(|x| project(x, kk)).collect();
        // Pi S^{-1}, for the products with the sparse steps dS = Pi D Pi.
        let pys: Vec<Mat<c64>> = ys
            .iter()
            .map(|y| {
                let mut py = y.clone();
                let ky = kk.adjoint() * y;
                matmul(&mut py, Accum::Add, kk, &ky, c(-1.0), Par::Seq);
                py
            })
            .collect();
        let yt: Vec<Mat<c64>> = ys.iter().map(|y| project(y, kk)).collect();
        times[2] += td.elapsed().as_secs_f64();
        let tsch = Instant::now();
        let schur = reduce.sandwich(schur_matrix(p, &xt, &yt));
        times[0] += tsch.elapsed().as_secs_f64();
        let tk = Instant::now();
        let kkt = match Kkt::factor(p.block, schur, &eq_red, &starts) {
            Ok(f) => f,
            // A factorisation that breaks down near the optimum ends the solve with the best
            // iterate, if that is good enough (below); before one exists it is the answer.
            Err(e) if best.is_some() => {
                stop = Stop::Factor(e);
                break;
            }
            Err(e) => return Err(e),
        };
        times[1] += tk.elapsed().as_secs_f64();

        // Predictor (sigma = 0).
        let td = Instant::now();
        let ay = apply_a(p, &yt);
        let mut r1 = vec![0.0; m];
        r1[k] = 1.0;
        let (du_a, _) = kkt.solve(&reduce.restrict(&r1), &re);
        let dy_a = reduce.expand(&du_a);
        let ds_a: Vec<Mat<c64>> = (0..nb).map(|b| slack_step(p, b, &dy_a)).collect();
        let dx_a: Vec<Mat<c64>> = (0..nb)
            .map(|b| primal_step(p, b, &dy_a, &xs[b], &ys[b], &pys[b], 0.0, None))
            .collect();
        let ap_a = (0..nb)
            .map(|b| max_step(&xs[b], &dx_a[b]))
            .fold(f64::INFINITY, f64::min)
            .min(1.0);
        let ad_a = (0..nb)
            .map(|b| max_step(&ss[b], &ds_a[b]))
            .fold(f64::INFINITY, f64::min)
            .min(1.0);
        let gap_a: f64 = (0..nb)
            .map(|b| {
                let xa = &xs[b] + &dx_a[b] * faer::Scale(c64::new(ap_a, 0.0));
                let sa = &ss[b] + &ds_a[b] * faer::Scale(c64::new(ad_a, 0.0));
                re_inner(&xa, &sa)
            })
            .sum();
        let sigma = (gap_a / gap).clamp(0.0, 1.0).powi(3);

        // Corrector: centring sigma*mu and the second-order term dX_a dS_a S^{-1}.
        let corr: Vec<Mat<c64>> = (0..nb)
            .map(|b| hermitian_part(&times_step(p, b, &dy_a, &dx_a[b], &pys[b])))
            .collect();
        let acorr = apply_a(p, &corr.iter().map(|v| project(v, kk)).collect::<Vec<_>>());
        let r1: Vec<f64> = (0..m)
            .map(|i| if i == k { 1.0 } else { 0.0 } - sigma * mu * ay[i] + acorr[i])
            .collect();
        times[2] += td.elapsed().as_secs_f64();
        let tk = Instant::now();
        let (du, w_full) = kkt.solve(&reduce.restrict(&r1), &re);
        let dy = reduce.expand(&du);
        times[1] += tk.elapsed().as_secs_f64();
        let td = Instant::now();
        let ds: Vec<Mat<c64>> = (0..nb).map(|b| slack_step(p, b, &dy)).collect();
        let dx: Vec<Mat<c64>> = (0..nb)
            .map(|b| primal_step(p, b, &dy, &xs[b], &ys[b], &pys[b], sigma * mu, Some(&corr[b])))
            .collect();
        let mut ap = (0..nb)
            .map(|b| max_step(&xs[b], &dx[b]))
            .fold(f64::INFINITY, f64::min);
        let mut ad = (0..nb)
            .map(|b| max_step(&ss[b], &ds[b]))
            .fold(f64::INFINITY, f64::min);
        ap = (STEP_FRACTION * ap).min(1.0);
        ad = (STEP_FRACTION * ad).min(1.0);

        // Confirm the steps by factorising. The Ritz value of 40 Lanczos steps can
        // overestimate the distance to the boundary a lot (n > 80), and a step that is
        // merely inside the cone can then end within a hair of its boundary: the next steps
        // are tiny for a dozen iterations (traced on a 200-agent shell, BENCHMARKS.md). So
        // the point checked is the one at 1 / STEP_FRACTION of the step: if it is inside,
        // the step really keeps its 2% margin.
        let margin = 1.0 / STEP_FRACTION;
        let new_x: Vec<Mat<c64>>;
        loop {
            let inside = (0..nb).all(|b| {
                (&xs[b] + &dx[b] * faer::Scale(c64::new(margin * ap, 0.0)))
                    .llt(Side::Lower)
                    .is_ok()
            });
            if inside || ap < 1e-12 {
                new_x = (0..nb)
                    .map(|b| &xs[b] + &dx[b] * faer::Scale(c64::new(ap, 0.0)))
                    .collect();
                break;
            }
            ap *= BACKTRACK;
        }
        let new_y: Vec<f64>;
        loop {
            let probe: Vec<f64> = (0..m).map(|i| y[i] + margin * ad * dy[i]).collect();
            if (0..nb).all(|b| slack(p, b, &probe).llt(Side::Lower).is_ok()) || ad < 1e-12 {
                new_y = (0..m).map(|i| y[i] + ad * dy[i]).collect();
                break;
            }
            ad *= BACKTRACK;
        }
        times[2] += td.elapsed().as_secs_f64();
        it += 1;
        if ap < 1e-10 && ad < 1e-10 {
            kkt_last = Some(kkt);
            stop = Stop::Stalled;
            break;
        }
        steps = (ap, ad);
        xs = new_x;
        y = new_y;
        for (wi, wf) in w.iter_mut().zip(&w_full) {
            *wi += ap * (wf - *wi);
        }
        kkt_last = Some(kkt);
    }
    let status = if solved {
        Status::Solved
    } else {
        match best {
            Some((yb, g, bd, pi)) if g < TOL_ALMOST => {
                y = yb;
                rel_gap = g;
                bound = bd;
                pinf = pi;
                Status::AlmostSolved
            }
            _ if p.limits.best_so_far && matches!(stop, Stop::Limit | Stop::Deadline) => Status::BestSoFar,
            _ => {
                let (block, iterations) = (p.block, it);
                return Err(match stop {
                    Stop::Limit => DesignError::IterationLimit {
                        block,
                        iterations,
                        rel_gap,
                    },
                    Stop::Deadline => DesignError::TimeLimit {
                        block,
                        iterations,
                        rel_gap,
                    },
                    Stop::Stalled => DesignError::Stalled {
                        block,
                        iterations,
                        rel_gap,
                    },
                    Stop::Factor(e) => e,
                });
            }
        }
    };
    // Make E x = f hold to rounding: the smallest M-norm correction, with the last factors.
    if let Some(kkt) = &kkt_last {
        let re: Vec<f64> = (0..eq.nrows())
            .map(|r| eq_rhs[r] - (0..m).map(|i| eq[(r, i)] * y[i]).sum::<f64>())
            .collect();
        let (du, _) = kkt.solve(&vec![0.0; reduce.dim()], &re);
        let dy = reduce.expand(&du);
        for i in 0..k {
            y[i] += dy[i];
        }
    }
    Ok(Outcome {
        x: y[..k].to_vec(),
        status,
        iterations: it,
        rel_gap,
        bound,
        pinf,
        time_schur: times[0],
        time_kkt: times[1],
        time_dense: times[2],
    })
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// Re tr(A B) for Hermitian A, B.
fn re_inner(a: &Mat<c64>, b: &Mat<c64>) -> f64 {
    let n = a.nrows();
    let mut s = 0.0;
    for j in 0..n {
        let ca = a.col_as_slice(j);
        let cb = b.col_as_slice(j);
        for i in 0..n {
            // tr(AB) = sum_ij A_ij B_ji = sum_ij A_ij conj(B_ij)
            s += ca[i].re * cb[i].re + ca[i].im * cb[i].im;
        }
    }
    s
}

fn hermitian_part(v: &Mat<c64>) -> Mat<c64> {
    let n = v.nrows();
    Mat::from_fn(n, n, |i, j| (v[(i, j)] + v[(j, i)].conj()) * 0.5)
}

/// Pi V Pi for Hermitian V, Pi = I - K K^*.
fn project(v: &Mat<c64>, k: &Mat<c64>) -> Mat<c64> {
    let vk = v * k; // n x r
    let kvk = k.adjoint() * &vk; // r x r
    let mut out = v.clone();
    // out -= K (VK)^* + (VK) K^* - K (K^* V K) K^*
    let kkvk = k * &kvk;
    matmul(&mut out, Accum::Add, k, vk.adjoint(), c(-1.0), Par::Seq);
    matmul(&mut out, Accum::Add, &vk, k.adjoint(), c(-1.0), Par::Seq);
    matmul(&mut out, Accum::Add, &kkvk, k.adjoint(), c(1.0), Par::Seq);
    out
}

/// A_b(x) as a dense n x n matrix (edge terms only, no projection).
fn edge_matrix(p: &Problem, b: usize, y: &[f64]) -> Mat<c64> {
    let nv = p.patterns.len();
    let mut a = Mat::<c64>::zeros(p.n, p.n);
    for (e, &(i, j)) in p.edges.iter().enumerate() {
        if !p.blocks[b].active[e] {
            continue;
        }
        let idx = [i, j];
        for (s, pat) in p.patterns.iter().enumerate() {
            let v = y[e * nv + s];
            if v == 0.0 {
                continue;
            }
            for r in 0..2 {
                for cc in 0..2 {
                    a[(idx[r], idx[cc])] += pat[r][cc] * v;
                }
            }
        }
    }
    a
}

/// S_b(y) = K K^* + Pi A_b(x) Pi - t Pi.
fn slack(p: &Problem, b: usize, y: &[f64]) -> Mat<c64> {
    let n = p.n;
    let t = y[y.len() - 1];
    let mut s = edge_matrix(p, b, y);
    for i in 0..n {
        s[(i, i)] -= c(t);
    }
    let mut s = project(&s, p.kernel);
    matmul(&mut s, Accum::Add, p.kernel, p.kernel.adjoint(), c(1.0), Par::Seq);
    s
}

/// The change of S_b along dy: Pi A_b(dx) Pi - dt Pi.
fn slack_step(p: &Problem, b: usize, dy: &[f64]) -> Mat<c64> {
    let n = p.n;
    let dt = dy[dy.len() - 1];
    let mut s = edge_matrix(p, b, dy);
    for i in 0..n {
        s[(i, i)] -= c(dt);
    }
    project(&s, p.kernel)
}

/// HKM primal direction: dX = sigma_mu S^{-1} - X - herm(X dS S^{-1}) - corr.
#[allow(clippy::too_many_arguments)]
fn primal_step(
    p: &Problem,
    b: usize,
    dy: &[f64],
    x: &Mat<c64>,
    sinv: &Mat<c64>,
    py: &Mat<c64>,
    sigma_mu: f64,
    corr: Option<&Mat<c64>>,
) -> Mat<c64> {
    let h = hermitian_part(&times_step(p, b, dy, x, py));
    let mut out = sinv * faer::Scale(c64::new(sigma_mu, 0.0)) - x - h;
    if let Some(cr) = corr {
        out -= cr;
    }
    out
}

/// left * dS_b * S^{-1} for dS_b = Pi D Pi along dy, with D = A_b(dx) - dt I sparse (the
/// diagonal plus one entry pair per edge): (left Pi) D costs O(n |E|), leaving one dense
/// product with Pi S^{-1} instead of two.
fn times_step(p: &Problem, b: usize, dy: &[f64], left: &Mat<c64>, py: &Mat<c64>) -> Mat<c64> {
    let n = p.n;
    let nv = p.patterns.len();
    let kk = p.kernel;
    let lk = left * kk;
    let mut lp = left.clone();
    matmul(&mut lp, Accum::Add, &lk, kk.adjoint(), c(-1.0), Par::Seq);
    let dt = dy[dy.len() - 1];
    let mut diag = vec![c(-dt); n];
    let mut t = Mat::<c64>::zeros(n, n);
    for (e, &(i, j)) in p.edges.iter().enumerate() {
        if !p.blocks[b].active[e] {
            continue;
        }
        let mut off = [[c(0.0); 2]; 2];
        for (s_, pat) in p.patterns.iter().enumerate() {
            let v = dy[e * nv + s_];
            for r in 0..2 {
                for cc in 0..2 {
                    off[r][cc] += pat[r][cc] * v;
                }
            }
        }
        diag[i] += off[0][0];
        diag[j] += off[1][1];
        // column j gets lp[:, i] D[i, j]; column i gets lp[:, j] D[j, i]
        for (dst, src, v) in [(j, i, off[0][1]), (i, j, off[1][0])] {
            if v == c(0.0) {
                continue;
            }
            for r in 0..n {
                let add = lp[(r, src)] * v;
                t[(r, dst)] += add;
            }
        }
    }
    for (j, &dj) in diag.iter().enumerate() {
        for r in 0..n {
            let add = lp[(r, j)] * dj;
            t[(r, j)] += add;
        }
    }
    let mut out = Mat::<c64>::zeros(n, n);
    matmul(&mut out, Accum::Replace, &t, py, c(1.0), Par::rayon(0));
    out
}

/// A(V) for projected Hermitian V_b (one per block): component k is -Re tr(M_k V) summed
/// over the blocks where edge k is active, component t is Re tr(V) summed over blocks.
fn apply_a(p: &Problem, vs: &[Mat<c64>]) -> Vec<f64> {
    let nv = p.patterns.len();
    let k = p.edges.len() * nv;
    let mut out = vec![0.0; k + 1];
    for (b, v) in vs.iter().enumerate() {
        for (e, &(i, j)) in p.edges.iter().enumerate() {
            if !p.blocks[b].active[e] {
                continue;
            }
            for (s, pat) in p.patterns.iter().enumerate() {
                out[e * nv + s] -= edge_trace(pat, v, i, j);
            }
        }
        out[k] += (0..p.n).map(|i| v[(i, i)].re).sum::<f64>();
    }
    out
}

/// The Schur matrix M_kl = sum_b Re tr(A_k X_b A_l S_b^{-1}) with projected X~, Y~.
/// Built in place: each edge's columns get the rows of edges f <= e (the upper triangle),
/// then the lower triangle is mirrored, so the m x m matrix exists once (at n = 2000 with
/// a 6-NN graph it is 1.7 GB).
fn schur_matrix(p: &Problem, xt: &[Mat<c64>], yt: &[Mat<c64>]) -> Mat<f64> {
    let nv = p.patterns.len();
    let k = p.edges.len() * nv;
    let m = k + 1;
    let mut out = Mat::<f64>::zeros(m, m);
    for (b, (x, yy)) in xt.iter().zip(yt).enumerate() {
        let active = &p.blocks[b].active;
        // Columns of edge e (nv of them), rows of edges f <= e. The last chunk is t's.
        out.par_col_chunks_mut(nv).enumerate().for_each(|(e, mut cols)| {
            if e >= p.edges.len() || !active[e] {
                return;
            }
            let (i, j) = p.edges[e];
            let (xi, xj) = (x.col_as_slice(i), x.col_as_slice(j));
            let (yi, yj) = (yy.col_as_slice(i), yy.col_as_slice(j));
            for f in 0..=e {
                if !active[f] {
                    continue;
                }
                let (pp, q) = p.edges[f];
                // X~[e, f] (rows i, j; cols p, q) = conj of columns i, j at p, q.
                let xef = [[xi[pp].conj(), xi[q].conj()], [xj[pp].conj(), xj[q].conj()]];
                // S^{-1}[f, e] (rows p, q; cols i, j)
                let yfe = [[yi[pp], yj[pp]], [yi[q], yj[q]]];
                for (s2, ml) in p.patterns.iter().enumerate() {
                    // Z = xef * ml * yfe
                    let z = mul2(&mul2(&xef, ml), &yfe);
                    for (s1, mk) in p.patterns.iter().enumerate() {
                        let v = (mk[0][0] * z[0][0]
                            + mk[0][1] * z[1][0]
                            + mk[1][0] * z[0][1]
                            + mk[1][1] * z[1][1])
                            .re;
                        cols[(f * nv + s2, s1)] += v;
                    }
                }
            }
        });
        // The t row/column: M_kt = -Re tr(M_k X~ Y~), M_tt = Re tr(X~ Y~).
        let wmat = x * yy;
        for (e, &(i, j)) in p.edges.iter().enumerate() {
            if !active[e] {
                continue;
            }
            for (s, pat) in p.patterns.iter().enumerate() {
                out[(e * nv + s, k)] -= edge_trace(pat, &wmat, i, j);
            }
        }
        out[(k, k)] += (0..p.n).map(|i| wmat[(i, i)].re).sum::<f64>();
    }
    mirror_upper(&mut out);
    out
}

/// a[i, j] = a[j, i] for i > j, in tiles so both sides stay in cache.
fn mirror_upper(a: &mut Mat<f64>) {
    const TILE: usize = 64;
    let m = a.nrows();
    for jb in (0..m).step_by(TILE) {
        for ib in (jb..m).step_by(TILE) {
            for j in jb..(jb + TILE).min(m) {
                for i in ib.max(j + 1)..(ib + TILE).min(m) {
                    a[(i, j)] = a[(j, i)];
                }
            }
        }
    }
}

/// Split sorted column starts into about 16 contiguous groups.
fn group_bounds(starts: &[usize]) -> Vec<(usize, usize)> {
    let p = starts.len();
    let size = p.div_ceil(16).max(1);
    (0..p).step_by(size).map(|c0| (c0, (c0 + size).min(p))).collect()
}

/// Re tr(M V) for the data matrix of one edge (i, j): M is zero outside rows and columns
/// i, j, where it is the 2x2 `pat`, so tr(M V) = sum_rc pat[r][c] V[c, r] over {i, j}.
#[inline]
fn edge_trace(pat: &Pattern, v: &Mat<c64>, i: usize, j: usize) -> f64 {
    let idx = [i, j];
    let mut acc = 0.0;
    for r in 0..2 {
        for cc in 0..2 {
            acc += (pat[r][cc] * v[(idx[cc], idx[r])]).re;
        }
    }
    acc
}

fn mul2(a: &[[c64; 2]; 2], b: &[[c64; 2]; 2]) -> [[c64; 2]; 2] {
    [
        [
            a[0][0] * b[0][0] + a[0][1] * b[1][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1],
        ],
        [
            a[1][0] * b[0][0] + a[1][1] * b[1][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1],
        ],
    ]
}

/// Largest alpha with X + alpha D >= 0 (infinity if D >= 0 on X's scale), from the
/// smallest eigenvalue of L^{-1} D L^{-*}, X = L L^*. Small blocks use a dense eigensolver;
/// larger ones Lanczos, whose Ritz value can only overestimate the step, which the caller's
/// Cholesky check then catches.
fn max_step(x: &Mat<c64>, d: &Mat<c64>) -> f64 {
    let n = x.nrows();
    let Ok(llt) = x.llt(Side::Lower) else {
        return 0.0;
    };
    let l = llt.L();
    let lam = if n <= 2 * LANCZOS_STEPS {
        let mut z = d.clone();
        solve_lower_triangular_in_place(l, z.as_mut(), Par::Seq);
        let mut bm = z.adjoint().to_owned();
        solve_lower_triangular_in_place(l, bm.as_mut(), Par::Seq);
        let bm = hermitian_part(&bm);
        match bm.self_adjoint_eigenvalues(Side::Lower) {
            Ok(ev) => ev.iter().cloned().fold(f64::INFINITY, f64::min),
            Err(_) => return 0.0,
        }
    } else {
        lanczos_min(n, |v| {
            let mut u = v.clone();
            solve_upper_triangular_in_place(l.adjoint(), u.as_mut(), Par::Seq);
            let mut wv = d * &u;
            solve_lower_triangular_in_place(l, wv.as_mut(), Par::Seq);
            wv
        })
    };
    if lam >= 0.0 {
        f64::INFINITY
    } else {
        -1.0 / lam
    }
}

/// Smallest Ritz value of a Hermitian operator after LANCZOS_STEPS steps with full
/// reorthogonalisation.
fn lanczos_min(n: usize, op: impl Fn(&Mat<c64>) -> Mat<c64>) -> f64 {
    let steps = LANCZOS_STEPS.min(n);
    let mut basis: Vec<Mat<c64>> = Vec::with_capacity(steps);
    let mut v = Mat::<c64>::from_fn(n, 1, |i, _| c(1.0 + ((i * 7919) % 13) as f64 / 13.0));
    let nv = v.norm_l2();
    v *= faer::Scale(c64::new(1.0 / nv, 0.0));
    let mut alpha = Vec::new();
    let mut beta: Vec<f64> = Vec::new();
    for _ in 0..steps {
        let mut wv = op(&v);
        let a = (0..n).map(|i| (v[(i, 0)].conj() * wv[(i, 0)]).re).sum::<f64>();
        alpha.push(a);
        basis.push(v.clone());
        for _ in 0..2 {
            for q in &basis {
                let h: c64 = (0..n).map(|i| q[(i, 0)].conj() * wv[(i, 0)]).sum();
                wv -= q * faer::Scale(h);
            }
        }
        let bnorm = wv.norm_l2();
        if bnorm < 1e-12 {
            break;
        }
        beta.push(bnorm);
        v = wv * faer::Scale(c64::new(1.0 / bnorm, 0.0));
    }
    let s = alpha.len();
    let t = nalgebra::DMatrix::from_fn(s, s, |i, j| {
        if i == j {
            alpha[i]
        } else if i + 1 == j || j + 1 == i {
            beta[i.min(j)]
        } else {
            0.0
        }
    });
    t.symmetric_eigenvalues().min()
}

/// Cholesky factor of a symmetric positive (semi)definite matrix, adding a diagonal shift
/// 1e-14, 1e-12, ... times the largest diagonal entry until it succeeds, up to `max_rel`.
/// In place: L is returned in the lower triangle of `a` (nothing reads the strict upper
/// triangle), so a KKT matrix of gigabytes is not copied. A failed attempt is undone from
/// the upper triangle, which holds a's entries (a is symmetric), and from a saved band next
/// to the diagonal: faer's blocked factorisation leaves the upper triangle alone except
/// inside its small diagonal base blocks (64 wide; `BAND` is a margin over that), where its
/// SIMD kernel may write (its own Llt zeroes the upper triangle afterwards). The test
/// below checks the undo on a matrix larger than the band.
fn regularised_llt(mut a: Mat<f64>, max_rel: f64) -> Option<Mat<f64>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
    const BAND: usize = 256;
    let m = a.nrows();
    // band[j][d] = a[j + d, j]: the diagonal and the BAND - 1 subdiagonals, by column.
    let band: Vec<Vec<f64>> = (0..m)
        .map(|j| (j..(j + BAND).min(m)).map(|i| a[(i, j)]).collect())
        .collect();
    let dmax = (0..m).fold(0.0f64, |d, i| d.max(a[(i, i)].abs())).max(1e-300);
    let par = faer::get_global_parallelism();
    let mut mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(m, par, Default::default()));
    let mut reg = 0.0;
    loop {
        let ok = cholesky_in_place(
            a.as_mut(),
            Default::default(),
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .is_ok();
        if ok {
            return Some(a);
        }
        // An infinite diagonal would make every shift infinite and never exceed the limit.
        if !dmax.is_finite() {
            return None;
        }
        let next = if reg == 0.0 { 1e-14 * dmax } else { reg * 100.0 };
        if next > max_rel * dmax {
            return None;
        }
        for (j, col) in band.iter().enumerate() {
            for (d, &v) in col.iter().enumerate() {
                a[(j + d, j)] = v;
            }
            for i in j + col.len()..m {
                a[(i, j)] = a[(j, i)];
            }
            a[(j, j)] += next;
        }
        reg = next;
    }
}

/// The KKT system [M E^T; E 0] by block elimination: M = L L^T, U = L^{-1} E^T,
/// E M^{-1} E^T = U^T U = L2 L2^T.
///
/// M itself is only positive semidefinite: some parameter directions change A(x) only on
/// the kernel, where Pi A Pi cannot see them. Those directions violate E x = 0, so
/// M + rho E^T E is positive definite, and since E dy = r2 is imposed, solving with it and
/// r1 + rho E^T r2 gives the same dy and w (the augmented-Lagrangian form of the system).
struct Kkt {
    l: Mat<f64>,
    u: Mat<f64>,
    l2: Mat<f64>,
    rho: f64,
    rows: Vec<Vec<(usize, f64)>>,
}

impl Kkt {
    fn factor(
        block: &'static str,
        mut schur: Mat<f64>,
        eq: &Mat<f64>,
        starts: &[usize],
    ) -> Result<Kkt, DesignError> {
        let rows: Vec<Vec<(usize, f64)>> = (0..eq.nrows())
            .map(|r| {
                (starts[r]..eq.ncols())
                    .filter(|&c| eq[(r, c)] != 0.0)
                    .map(|c| (c, eq[(r, c)]))
                    .collect()
            })
            .collect();
        let diag_m = (0..schur.nrows()).map(|i| schur[(i, i)]).fold(0.0, f64::max);
        let mut diag_e = vec![0.0; schur.nrows()];
        for row in &rows {
            for &(c, v) in row {
                diag_e[c] += v * v;
            }
        }
        let rho = diag_m / diag_e.iter().cloned().fold(1e-300, f64::max);
        for row in &rows {
            for &(c1, v1) in row {
                for &(c2, v2) in row {
                    schur[(c1, c2)] += rho * v1 * v2;
                }
            }
        }
        // M is positive definite in exact arithmetic; near the optimum rounding can break
        // that, and a tiny diagonal shift keeps the direction usable.
        let l = regularised_llt(schur, 1e-6).ok_or(DesignError::Numerical {
            block,
            what: "the Schur complement matrix is not positive definite",
        })?;
        // U = L^{-1} E^T, exploiting that column c of E^T is zero above starts[c] (the rows
        // are sorted by it): a group of columns starting at s only needs the trailing
        // triangle L[s.., s..], and U^T U only the rows below the later group's start. With
        // starts spread evenly this cuts both products to about a third.
        let (p, m) = (eq.nrows(), eq.ncols());
        let mut u = Mat::<f64>::zeros(m, p);
        let groups = group_bounds(starts);
        for &(c0, c1) in &groups {
            let s = starts[c0];
            let mut blk = u.as_mut().submatrix_mut(s, c0, m - s, c1 - c0);
            blk.copy_from(eq.as_ref().submatrix(c0, s, c1 - c0, m - s).transpose());
            solve_lower_triangular_in_place(l.as_ref().submatrix(s, s, m - s, m - s), blk, Par::rayon(0));
        }
        let mut g = Mat::<f64>::zeros(p, p);
        for (ai, &(a0, a1)) in groups.iter().enumerate() {
            for &(b0, b1) in &groups[ai..] {
                let s = starts[b0];
                let ua = u.as_ref().submatrix(s, a0, m - s, a1 - a0);
                let ub = u.as_ref().submatrix(s, b0, m - s, b1 - b0);
                let mut blk = Mat::<f64>::zeros(a1 - a0, b1 - b0);
                matmul(&mut blk, Accum::Replace, ua.transpose(), ub, 1.0, Par::rayon(0));
                for i in 0..a1 - a0 {
                    for j in 0..b1 - b0 {
                        g[(a0 + i, b0 + j)] = blk[(i, j)];
                        g[(b0 + j, a0 + i)] = blk[(i, j)];
                    }
                }
            }
        }
        // Rows beyond the generic dependencies (a special graph) make E M^{-1} E^T singular;
        // the consistent system still solves with a small shift.
        let l2 = regularised_llt(g, 1e-8).ok_or(DesignError::RankDeficient { block })?;
        Ok(Kkt { l, u, l2, rho, rows })
    }

    /// Solve M dy + E^T w = r1, E dy = r2.
    fn solve(&self, r1: &[f64], r2: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let m = r1.len();
        let p = r2.len();
        let mut r1 = r1.to_vec();
        for (row, &f) in self.rows.iter().zip(r2) {
            for &(c, v) in row {
                r1[c] += self.rho * v * f;
            }
        }
        let mut v = Mat::<f64>::from_fn(m, 1, |i, _| r1[i]);
        solve_lower_triangular_in_place(self.l.as_ref(), v.as_mut(), Par::Seq);
        // w = (U^T U)^{-1} (U^T v - r2)
        let mut wv = self.u.transpose() * &v;
        for i in 0..p {
            wv[(i, 0)] -= r2[i];
        }
        solve_lower_triangular_in_place(self.l2.as_ref(), wv.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.l2.transpose(), wv.as_mut(), Par::Seq);
        // dy = L^{-T} (v - U w)
        let uw = &self.u * &wv;
        let mut d = &v - &uw;
        solve_upper_triangular_in_place(self.l.transpose(), d.as_mut(), Par::Seq);
        (
            (0..m).map(|i| d[(i, 0)]).collect(),
            (0..p).map(|i| wv[(i, 0)]).collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shift absorbs a singular positive semidefinite matrix (dependent rows), refuses an
    /// indefinite one, and gives up on an infinite diagonal instead of shifting forever.
    #[test]
    fn regularised_llt_absorbs_singular_and_refuses_the_rest() {
        let singular = Mat::<f64>::from_fn(2, 2, |_, _| 1.0);
        assert!(regularised_llt(singular, 1e-8).is_some());
        let indefinite = Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
        assert!(regularised_llt(indefinite, 1e-8).is_none());
        // Overflowed data, as from iterates that blew up: without the guard every shift
        // is infinite, never exceeds max_rel * inf, and the loop never ends.
        let infinite = Mat::<f64>::from_fn(2, 2, |i, j| if i == j { f64::INFINITY } else { f64::NAN });
        assert!(regularised_llt(infinite, 1e-8).is_none());
    }

    /// The factor is computed in place, and a failed attempt is undone correctly: on a
    /// singular 600 x 600 matrix (larger than the saved band, so both halves of the undo
    /// run) the factor of the first shift that works satisfies L L^T = A + shift I.
    #[test]
    fn in_place_factor_with_retries_is_the_factor_of_the_shifted_matrix() {
        let (m, r) = (600, 400);
        let mut s = 1u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let b = Mat::<f64>::from_fn(m, r, |_, _| next());
        for (a, singular) in [
            (&b * b.transpose(), true),
            (&b * b.transpose() + Mat::<f64>::identity(m, m), false),
        ] {
            let l = regularised_llt(a.clone(), 1e-6).expect("factorises");
            let lower = Mat::<f64>::from_fn(m, m, |i, j| if i >= j { l[(i, j)] } else { 0.0 });
            let back = &lower * lower.transpose();
            let scale = (0..m).fold(0.0f64, |d, i| d.max(a[(i, i)]));
            let shift = back[(0, 0)] - a[(0, 0)];
            for j in 0..m {
                for i in 0..m {
                    let want = a[(i, j)] + if i == j { shift } else { 0.0 };
                    assert!((back[(i, j)] - want).abs() < 1e-9 * scale, "({i}, {j})");
                }
            }
            if singular {
                assert!(shift > 0.0, "a rank-{r} matrix needs a shift");
            } else {
                assert!(shift.abs() < 1e-9 * scale, "no shift needed, got {shift}");
            }
        }
    }
}
