//! The interior-point solver (`skein_designer::ipm`) on SDPs small enough to solve by hand.
//!
//! The solver's problem, for one LMI block b per graph of the set:
//!
//! ```text
//!   maximise t   s.t.   K K^* + Pi A_b(x) Pi - t Pi >= 0,   E x = f,
//! ```
//!
//! with A_b(x) = sum over b's active edges e and patterns s of x_{e,s} U_e m_s U_e^T, K an
//! orthonormal kernel basis and Pi = I - K K^*. So t* is the largest lambda_min of A(x) on
//! the complement of the kernel over all x meeting the equalities. Every expected value
//! below is derived in the comment next to it; the solver's answer is judged by recomputing
//! lambda_min from the returned x with a dense eigensolver, never by trusting its t.

use faer::{c64, Mat, Side};
use skein_designer::ipm::{self, Block, Outcome, Pattern, Problem, Status};
use skein_designer::DesignError;

fn c(re: f64) -> c64 {
    c64::new(re, 0.0)
}

const ZERO: c64 = c64 { re: 0.0, im: 0.0 };
/// w (e_i - e_j)(e_i - e_j)^T: a weighted graph Laplacian, edge by edge.
const LAPLACIAN: Pattern = [
    [c64 { re: 1.0, im: 0.0 }, c64 { re: -1.0, im: 0.0 }],
    [c64 { re: -1.0, im: 0.0 }, c64 { re: 1.0, im: 0.0 }],
];

/// One small SDP: n nodes, edges, patterns, kernel columns (orthonormalised here), the
/// equality rows E x = f and the LMI blocks as edge masks (one block = the whole graph).
struct Tiny {
    n: usize,
    edges: Vec<(usize, usize)>,
    patterns: Vec<Pattern>,
    kernel: Mat<c64>,
    eq: Mat<f64>,
    rhs: Vec<f64>,
    blocks: Vec<Vec<bool>>,
}

impl Tiny {
    fn new(n: usize, edges: &[(usize, usize)], patterns: &[Pattern], kernel_cols: &[Vec<f64>]) -> Tiny {
        Tiny {
            n,
            edges: edges.to_vec(),
            patterns: patterns.to_vec(),
            kernel: orthonormal(n, kernel_cols),
            eq: Mat::zeros(0, edges.len() * patterns.len()),
            rhs: Vec::new(),
            blocks: vec![vec![true; edges.len()]],
        }
    }

    /// Add the equality row sum_k row[k] x_k = rhs.
    fn row(mut self, row: &[f64], rhs: f64) -> Tiny {
        let (p, k) = (self.eq.nrows(), self.eq.ncols());
        assert_eq!(row.len(), k);
        let old = self.eq.clone();
        self.eq = Mat::from_fn(p + 1, k, |r, col| if r < p { old[(r, col)] } else { row[col] });
        self.rhs.push(rhs);
        self
    }

    fn solve_with(&self, max_iter: u32) -> Result<Outcome, DesignError> {
        let blocks: Vec<Block> = self.blocks.iter().map(|a| Block { active: a.clone() }).collect();
        ipm::solve(
            &Problem {
                block: "tiny",
                n: self.n,
                edges: &self.edges,
                patterns: &self.patterns,
                kernel: &self.kernel,
                blocks: &blocks,
                eq: &self.eq,
                eq_rhs: &self.rhs,
                transform: None,
                limits: ipm::Limits {
                    max_iter,
                    ..ipm::Limits::default()
                },
            },
            &mut |_| {},
        )
    }

    fn solve(&self) -> Result<Outcome, DesignError> {
        self.solve_with(ipm::MAX_ITER)
    }

    /// A_b(x) as a dense matrix.
    fn matrix(&self, x: &[f64], block: usize) -> Mat<c64> {
        let nv = self.patterns.len();
        let mut a = Mat::<c64>::zeros(self.n, self.n);
        for (e, &(i, j)) in self.edges.iter().enumerate() {
            if !self.blocks[block][e] {
                continue;
            }
            let idx = [i, j];
            for (s, pat) in self.patterns.iter().enumerate() {
                for r in 0..2 {
                    for cc in 0..2 {
                        a[(idx[r], idx[cc])] += pat[r][cc] * c(x[e * nv + s]);
                    }
                }
            }
        }
        a
    }

    /// The objective at x: the smallest lambda_min over the blocks, on the kernel's
    /// complement (Pi A Pi with the kernel directions lifted far above the rest).
    fn lambda(&self, x: &[f64]) -> f64 {
        let k = &self.kernel;
        let pi = Mat::<c64>::identity(self.n, self.n) - k * k.adjoint();
        (0..self.blocks.len())
            .map(|b| {
                let a = self.matrix(x, b);
                let lift = 1.0 + 2.0 * a.norm_l2();
                let m = &pi * &a * &pi + k * k.adjoint() * faer::Scale(c(lift));
                let ev = m.self_adjoint_eigenvalues(Side::Lower).unwrap();
                ev.into_iter().fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// max_r |f_r - (E x)_r|.
    fn eq_residual(&self, x: &[f64]) -> f64 {
        (0..self.eq.nrows())
            .map(|r| (self.rhs[r] - (0..x.len()).map(|k| self.eq[(r, k)] * x[k]).sum::<f64>()).abs())
            .fold(0.0, f64::max)
    }
}

/// Gram-Schmidt on the given real columns (an empty list gives an n x 0 kernel).
fn orthonormal(n: usize, cols: &[Vec<f64>]) -> Mat<c64> {
    let mut q: Vec<Vec<f64>> = Vec::new();
    for col in cols {
        let mut v = col.clone();
        for _ in 0..2 {
            for u in &q {
                let h: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(a, b)| *a -= h * b);
            }
        }
        let nrm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        q.push(v.iter().map(|a| a / nrm).collect());
    }
    Mat::from_fn(n, q.len(), |i, col| c(q[col][i]))
}

/// Solve, insist on `Solved`, and check the answer: meets the equalities, and its lambda_min
/// (recomputed) is the derived optimum.
fn solved(p: &Tiny, want: f64, what: &str) -> Vec<f64> {
    let out = p.solve().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(out.status, Status::Solved, "{what}");
    assert!(out.rel_gap < ipm::TOL, "{what}: gap {:e}", out.rel_gap);
    let res = p.eq_residual(&out.x);
    assert!(res < 1e-9, "{what}: |f - E x| = {res:e}");
    let lam = p.lambda(&out.x);
    assert!(
        (lam - want).abs() < 1e-6,
        "{what}: lambda_min {lam} vs derived {want}"
    );
    out.x
}

fn all_pairs(n: usize) -> Vec<(usize, usize)> {
    (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect()
}

/// The trace of a weighted Laplacian is 2 sum_e w_e: the row of twos, for `n_vars` weights.
fn laplacian_trace_row(n_vars: usize) -> Vec<f64> {
    vec![2.0; n_vars]
}

/// A 2 x 2 Hermitian [[x1, x3 + i x4], [x3 - i x4, x2]] with the trace fixed to 2 tau and the
/// coupling fixed to a + ib. Its eigenvalues are (x1 + x2)/2 +- sqrt(((x1 - x2)/2)^2 + |c|^2),
/// so the best lambda_min is tau - |c|, at x1 = x2 = tau (any imbalance only lowers it).
/// This also covers a negative optimum (|c| > tau) and the complex pattern.
#[test]
fn two_by_two_with_fixed_trace_and_coupling() {
    let e11: Pattern = [[c(1.0), ZERO], [ZERO, ZERO]];
    let e22: Pattern = [[ZERO, ZERO], [ZERO, c(1.0)]];
    let re: Pattern = [[ZERO, c(1.0)], [c(1.0), ZERO]];
    let im: Pattern = [[ZERO, c64::new(0.0, 1.0)], [c64::new(0.0, -1.0), ZERO]];
    for (tau, a, b) in [
        (1.0, 0.0, 0.0),
        (1.0, 0.3, 0.4),
        (0.5, 1.2, -0.5),
        (2.0, -0.7, 0.0),
    ] {
        let p = Tiny::new(2, &[(0, 1)], &[e11, e22, re, im], &[])
            .row(&[1.0, 1.0, 0.0, 0.0], 2.0 * tau)
            .row(&[0.0, 0.0, 1.0, 0.0], a)
            .row(&[0.0, 0.0, 0.0, 1.0], b);
        let want = tau - f64::hypot(a, b);
        let what = format!("tau {tau}, c = {a} + {b}i");
        let x = solved(&p, want, &what);
        assert!(
            (x[0] - tau).abs() < 1e-5 && (x[1] - tau).abs() < 1e-5,
            "{what}: diagonal {x:?}, want both {tau}"
        );
    }
}

/// Weighted Laplacians on 3 to 5 nodes, kernel 1 (r = 1), trace fixed to the LMI size
/// n - 1 (mean nonzero eigenvalue 1), maximising the algebraic connectivity.
///
/// - Complete graph: the symmetric group acts on the problem and lambda_min is concave, so
///   the uniform weight w is optimal; L = w (n I - 1 1^T) has n w on 1^perp, and the trace
///   n (n - 1) w = n - 1 gives w = 1/n and t* = 1.
/// - Star with m = n - 1 leaves: uniform weights again by symmetry; the spectrum is
///   {0, w (m - 1 times), (m + 1) w}, the trace 2 m w = m gives w = 1/2 and t* = 1/2. On
///   three nodes this is the path 0 - 1 - 2.
#[test]
fn laplacians_of_complete_graphs_and_stars() {
    for n in 3..=5 {
        let complete = all_pairs(n);
        let p = Tiny::new(n, &complete, &[LAPLACIAN], &[vec![1.0; n]])
            .row(&laplacian_trace_row(complete.len()), (n - 1) as f64);
        let x = solved(&p, 1.0, &format!("K{n}"));
        for w in x {
            assert!((w - 1.0 / n as f64).abs() < 1e-6, "K{n}: weight {w}");
        }

        let star: Vec<(usize, usize)> = (1..n).map(|j| (0, j)).collect();
        let p = Tiny::new(n, &star, &[LAPLACIAN], &[vec![1.0; n]])
            .row(&laplacian_trace_row(star.len()), (n - 1) as f64);
        let x = solved(&p, 0.5, &format!("star on {n}"));
        for w in x {
            assert!((w - 0.5).abs() < 1e-6, "star on {n}: weight {w}");
        }
    }
}

/// A second LMI block (the switching form): the triangle must also work with edge (0, 2)
/// dropped. On the path, the best lambda_min for weight sum s is s/2 (the star on three
/// nodes above), and the triangle's weight w02 adds nothing to it, so the common optimum puts
/// all the trace on the path: w01 = w12 = 1/2, w02 = 0, t* = 1/2. (The triangle with those
/// weights has spectrum {1/2, 3/2} on 1^perp: u + 2 w02 and 3u at u = 1/2, never the limit.)
#[test]
fn a_switching_block_caps_the_rate_at_the_weaker_graph() {
    let edges = [(0, 1), (0, 2), (1, 2)];
    let mut p = Tiny::new(3, &edges, &[LAPLACIAN], &[vec![1.0; 3]]).row(&laplacian_trace_row(3), 2.0);
    // Without the second block this is K3: t* = 1.
    solved(&p, 1.0, "triangle alone");
    p.blocks.push(vec![true, false, true]);
    let x = solved(&p, 0.5, "triangle and path");
    let want = [0.5, 0.0, 0.5];
    for (got, want) in x.iter().zip(want) {
        assert!((got - want).abs() < 1e-5, "weights {x:?}, want {want:?}");
    }
}

/// The z block of a complete-graph formation in the solver's own terms: Laplacian weights,
/// kernel span{1, z}, rows (L z)_i = 0 (one dropped: they sum to 1^T L z = 0) and trace
/// n - 2. The optimum is L = I - P with P the projector onto the kernel (every eigenvalue on
/// the complement 1, the largest possible minimum at mean 1), i.e. w_ij = P_ij.
#[test]
fn complete_graph_z_block_is_the_projector() {
    let z = [0.0, 0.0, 0.0, 0.0, 1.0, -0.3, 0.7];
    let n = z.len();
    let edges = all_pairs(n);
    let kernel = orthonormal(n, &[vec![1.0; n], z.to_vec()]);
    let mut p = Tiny::new(n, &edges, &[LAPLACIAN], &[vec![1.0; n], z.to_vec()]);
    for i in 0..n - 1 {
        // (L z)_i = sum_j w_ij (z_i - z_j)
        let row: Vec<f64> = edges
            .iter()
            .map(|&(a, b)| match i {
                _ if i == a => z[a] - z[b],
                _ if i == b => z[b] - z[a],
                _ => 0.0,
            })
            .collect();
        p = p.row(&row, 0.0);
    }
    let p = p.row(&laplacian_trace_row(edges.len()), (n - 2) as f64);
    let x = solved(&p, 1.0, "complete z block");
    let proj = &kernel * kernel.adjoint();
    for (e, &(i, j)) in edges.iter().enumerate() {
        let want = proj[(i, j)].re;
        assert!((x[e] - want).abs() < 1e-6, "w{i}{j} = {} vs P_ij = {want}", x[e]);
    }
}

/// Rows that depend on each other (here the trace row twice, consistent) make
/// E M^-1 E^T singular; the solver's regularised factorisation absorbs that and finds the
/// same optimum as without the copy (the path on three nodes, t* = 1/2).
#[test]
fn a_consistent_dependent_row_is_absorbed() {
    let path = [(0, 1), (1, 2)];
    let p = Tiny::new(3, &path, &[LAPLACIAN], &[vec![1.0; 3]])
        .row(&[2.0, 2.0], 2.0)
        .row(&[1.0, 1.0], 1.0);
    solved(&p, 0.5, "path with its trace row twice");
}

/// Points 0, 1, 3 on a line with the path 0 - 1 - 2, and the kernel span{1, p}: the rows
/// (L p)_0 = w01 (p0 - p1) = 0 and (L p)_2 = w12 (p2 - p1) = 0 force both weights to zero,
/// so the trace row 2 (w01 + w12) = 1 cannot be met. The same situation as a graph whose
/// kernel conditions leave only the zero gain (a 6-cycle), reported as `Infeasible`.
#[test]
fn kernel_rows_that_leave_only_zero_are_infeasible() {
    let pts = [0.0, 1.0, 3.0];
    let p = Tiny::new(3, &[(0, 1), (1, 2)], &[LAPLACIAN], &[vec![1.0; 3], pts.to_vec()])
        .row(&[pts[0] - pts[1], 0.0], 0.0)
        .row(&[0.0, pts[2] - pts[1]], 0.0)
        .row(&laplacian_trace_row(2), 1.0);
    match p.solve() {
        Err(e @ DesignError::Infeasible { block: "tiny" }) => {
            assert!(
                !e.is_solver_failure(),
                "a property of the problem, not a solver failure"
            );
            assert!(e.to_string().contains("no stabilising gain"), "{e}");
        }
        other => panic!("expected Infeasible, got {:?}", other.map(|o| o.status)),
    }
    // Without the second kernel column the same graph is the feasible path (t* = 1/2).
    let p = Tiny::new(3, &[(0, 1), (1, 2)], &[LAPLACIAN], &[vec![1.0; 3]]).row(&laplacian_trace_row(2), 1.0);
    solved(&p, 0.25, "path, trace 1");
}

/// Stopping the same solve after 0, 1, 2, ... iterations walks through every way it can end:
/// `IterationLimit` while no iterate is near-optimal, then `AlmostSolved` (the best iterate
/// with gap below TOL_ALMOST, close to the optimum), then `Solved` once the full run's
/// iteration count is allowed. The problem is K4 (t* = 1, derived above).
#[test]
fn truncated_solves_end_with_the_right_status() {
    let n = 4;
    let edges = all_pairs(n);
    let p = Tiny::new(n, &edges, &[LAPLACIAN], &[vec![1.0; n]]).row(&laplacian_trace_row(edges.len()), 3.0);
    let full = p.solve().expect("K4");
    assert_eq!(full.status, Status::Solved);
    // Solved is decided when the iterate after `full.iterations` steps is evaluated, which
    // a limit of that many steps still does; with fewer the limit comes first.
    let mut seen = Vec::new();
    for max_iter in 0..=full.iterations + 1 {
        let kind = match p.solve_with(max_iter) {
            Err(DesignError::IterationLimit {
                block, iterations, ..
            }) => {
                assert_eq!(block, "tiny");
                assert_eq!(iterations, max_iter, "stopped by the limit, not before");
                "limit"
            }
            Ok(out) if out.status == Status::AlmostSolved => {
                assert!(out.rel_gap < ipm::TOL_ALMOST, "gap {:e}", out.rel_gap);
                let lam = p.lambda(&out.x);
                assert!(
                    (lam - 1.0).abs() < 1e-6,
                    "AlmostSolved after {max_iter}: lambda {lam}"
                );
                assert!(p.eq_residual(&out.x) < 1e-9);
                "almost"
            }
            Ok(out) => {
                assert_eq!(out.status, Status::Solved);
                assert!((p.lambda(&out.x) - 1.0).abs() < 1e-9);
                "solved"
            }
            Err(e) => panic!("after {max_iter} iterations: {e}"),
        };
        if seen.last() != Some(&kind) {
            seen.push(kind);
        }
    }
    assert_eq!(
        seen,
        ["limit", "almost", "solved"],
        "statuses in order of the iteration limit"
    );
    // One step short of the full run is not enough to be Solved.
    assert!(!matches!(
        p.solve_with(full.iterations - 1),
        Ok(Outcome {
            status: Status::Solved,
            ..
        })
    ));
}

/// Input the solver cannot work with is a typed error naming the block, not a panic: rows of
/// the wrong width are a set-up error, a non-finite kernel a numerical failure.
#[test]
fn malformed_input_is_a_typed_error() {
    let mut p = Tiny::new(3, &[(0, 1), (1, 2)], &[LAPLACIAN], &[vec![1.0; 3]]).row(&[2.0, 2.0], 2.0);
    p.eq = Mat::from_fn(1, 3, |_, _| 2.0);
    match p.solve() {
        Err(e @ DesignError::Setup { block: "tiny", .. }) => assert!(e.is_solver_failure()),
        other => panic!("expected Setup, got {:?}", other.map(|o| o.status)),
    }
    let mut p = Tiny::new(3, &[(0, 1), (1, 2)], &[LAPLACIAN], &[vec![1.0; 3]]).row(&[2.0, 2.0], 2.0);
    p.kernel[(0, 0)] = c(f64::NAN);
    match p.solve() {
        Err(e @ DesignError::Numerical { block: "tiny", .. }) => assert!(e.is_solver_failure()),
        other => panic!("expected Numerical, got {:?}", other.map(|o| o.status)),
    }
}
