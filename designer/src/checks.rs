//! Independent checks on the finished gain matrix, and the human-readable report.
//!
//! Nothing here trusts the solver: everything is recomputed from the assembled 3n x 3n
//! Ar (the published MATLAB code checks none of it, see reference notes §6.2).

use std::collections::BTreeSet;
use std::fmt;

use nalgebra::DMatrix;

use crate::error::DesignError;
use crate::graph::GraphSummary;
use crate::kernel::Geometry;
use crate::linalg::range_basis;
use crate::sdp::SolveStats;
use crate::split_ipm::lambda_min_on_complement;
use crate::{Method, Normalisation};
use faer::{c64, Mat};

/// ||Ar P|| / ||Ar|| above this means the kernel was not annihilated. The equalities are
/// eliminated exactly, so a sound design sits at rounding level (about 1e-15).
const KERNEL_RESIDUAL_TOL: f64 = 1e-8;

/// What was measured on Ar.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Smallest magnitude among the 3n - r nonzero eigenvalues.
    pub lambda_min: f64,
    /// Largest eigenvalue magnitude.
    pub lambda_max: f64,
    /// ||Ar P||_F / ||Ar||_F, with P an orthonormal basis of range(N).
    pub kernel_residual: f64,
    /// Largest |eigenvalue| among the r eigenvalues that should be zero.
    pub max_kernel_eigenvalue: f64,
    /// Whether all 3n - r nonzero eigenvalues are negative.
    pub nonzero_negative: bool,
    /// Block structure [[a, -b, 0], [b, a, 0], [0, 0, c]], zero non-neighbour blocks,
    /// diagonal blocks diag(., ., .) with the row-sum property, symmetry: all exact.
    pub structure_ok: bool,
    pub max_entry: f64,
    pub trace: f64,
}

pub fn measure(ar: &DMatrix<f64>, geometry: &Geometry, edges: &[(usize, usize)]) -> Measured {
    let n = geometry.n();
    let r = geometry.kernel_dim();
    let p = range_basis(&geometry.full_kernel());
    let norm = ar.norm().max(f64::MIN_POSITIVE);
    let kernel_residual = (ar * &p).norm() / norm;

    // Ar is negative semidefinite: ascending order puts the 3n - r nonzero eigenvalues
    // first and the r kernel eigenvalues (about 0) last.
    let ev = block_eigenvalues(ar, n);
    let nonzero = &ev[..3 * n - r];
    let kernel = &ev[3 * n - r..];
    let lambda_max = ev.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let nonzero_negative = nonzero.iter().all(|&v| v < 0.0);
    let lambda_min = nonzero.iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
    let max_kernel_eigenvalue = kernel.iter().fold(0.0f64, |m, v| m.max(v.abs()));

    Measured {
        lambda_min,
        lambda_max,
        kernel_residual,
        max_kernel_eigenvalue,
        nonzero_negative,
        structure_ok: structure_ok(ar, n, edges),
        max_entry: ar.amax(),
        trace: ar.trace(),
    }
}

/// The spectrum of Ar from its two n x n blocks. After permuting to (x, y, z) blocks, Ar is
/// realrep(H) (+) C exactly (structure_ok checks the zero coupling and the [[a, -b], [b, a]]
/// form), and realrep(H) has every eigenvalue of H twice: two n x n eigenproblems instead
/// of one 3n x 3n (27x fewer flops than the dense 3n problem; H is Hermitian complex).
/// If the structure is violated this spectrum is meaningless, but validate() refuses such
/// a matrix first.
fn block_eigenvalues(ar: &DMatrix<f64>, n: usize) -> Vec<f64> {
    let h = Mat::<c64>::from_fn(n, n, |i, j| c64::new(ar[(3 * i, 3 * j)], ar[(3 * i + 1, 3 * j)]));
    let cz = Mat::<f64>::from_fn(n, n, |i, j| ar[(3 * i + 2, 3 * j + 2)]);
    let mut ev: Vec<f64> = Vec::with_capacity(3 * n);
    let eh = h
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .unwrap_or_else(|_| vec![f64::NAN; n]);
    let ez = cz
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .unwrap_or_else(|_| vec![f64::NAN; n]);
    for v in eh {
        ev.push(v);
        ev.push(v);
    }
    ev.extend(ez);
    ev.sort_by(|a, b| a.total_cmp(b));
    ev
}

/// How one graph of a switching set does with the designed gains: A_G is Ar restricted to
/// the graph's edges with each diagonal block recomputed as minus its row sum.
#[derive(Debug, Clone, PartialEq)]
pub struct SubgraphCheck {
    pub graph: String,
    /// lambda_min(Q^T A_G Q) with Q the formation's kernel complement (negated: A_G = -Ar_G).
    pub lambda_min: f64,
    /// |Ar_G N| / |Ar_G|: the forcing on the rotation/scale directions while G is active.
    pub kernel_residual: f64,
}

pub fn measure_subgraph(
    ar: &DMatrix<f64>,
    geometry: &Geometry,
    edges: &[(usize, usize)],
    name: &str,
    mask: &[bool],
) -> SubgraphCheck {
    let n = geometry.n();
    let mut sub = DMatrix::<f64>::zeros(3 * n, 3 * n);
    for (&(i, j), _) in edges.iter().zip(mask).filter(|(_, &m)| m) {
        for (a, b) in [(i, j), (j, i)] {
            for r in 0..3 {
                for c in 0..3 {
                    let v = ar[(3 * a + r, 3 * b + c)];
                    sub[(3 * a + r, 3 * b + c)] = v;
                    sub[(3 * a + r, 3 * a + c)] -= v;
                }
            }
        }
    }
    let p = range_basis(&geometry.full_kernel());
    let kernel_residual = (&sub * &p).norm() / sub.norm().max(f64::MIN_POSITIVE);
    // -Ar_G = realrep(H_G) (+) C_G; lambda_min on the complement of each block's kernel.
    let h = Mat::<c64>::from_fn(n, n, |i, j| {
        -c64::new(sub[(3 * i, 3 * j)], sub[(3 * i + 1, 3 * j)])
    });
    let cz = Mat::<c64>::from_fn(n, n, |i, j| c64::new(-sub[(3 * i + 2, 3 * j + 2)], 0.0));
    let kh = orthonormal(&geometry.xy_kernel_complex());
    let kz = orthonormal(&geometry.z_kernel_complex());
    let lambda_min = lambda_min_on_complement(&h, &kh).min(lambda_min_on_complement(&cz, &kz));
    SubgraphCheck {
        graph: name.to_string(),
        lambda_min,
        kernel_residual,
    }
}

/// Gram-Schmidt on a few columns.
fn orthonormal(cols: &Mat<c64>) -> Mat<c64> {
    let (n, r) = (cols.nrows(), cols.ncols());
    let mut q = cols.clone();
    for c in 0..r {
        for _ in 0..2 {
            for prev in 0..c {
                let h: c64 = (0..n).map(|i| q[(i, prev)].conj() * q[(i, c)]).sum();
                for i in 0..n {
                    let v = q[(i, prev)];
                    q[(i, c)] -= h * v;
                }
            }
        }
        let nrm = (0..n).map(|i| q[(i, c)].norm_sqr()).sum::<f64>().sqrt();
        for i in 0..n {
            q[(i, c)] /= nrm;
        }
    }
    q
}

fn structure_ok(ar: &DMatrix<f64>, n: usize, edges: &[(usize, usize)]) -> bool {
    if ar != &ar.transpose() {
        return false;
    }
    let neighbours: BTreeSet<(usize, usize)> = edges.iter().flat_map(|&(i, j)| [(i, j), (j, i)]).collect();
    let blk = |i: usize, j: usize, r: usize, c: usize| ar[(3 * i + r, 3 * j + c)];
    let zero_at = |i: usize, j: usize, rc: &[(usize, usize)]| rc.iter().all(|&(r, c)| blk(i, j, r, c) == 0.0);
    let all9: Vec<(usize, usize)> = (0..9).map(|k| (k / 3, k % 3)).collect();
    for i in 0..n {
        for j in (0..n).filter(|&j| j != i) {
            let ok = if neighbours.contains(&(i, j)) {
                blk(i, j, 0, 0) == blk(i, j, 1, 1)
                    && blk(i, j, 0, 1) == -blk(i, j, 1, 0)
                    && zero_at(i, j, &[(0, 2), (1, 2), (2, 0), (2, 1)])
            } else {
                zero_at(i, j, &all9)
            };
            if !ok {
                return false;
            }
        }
        // Diagonal block diag(alpha, alpha, gamma), and block-row sums zero (A 1 = 0).
        let d_ok = blk(i, i, 0, 0) == blk(i, i, 1, 1)
            && zero_at(i, i, &[(0, 1), (1, 0), (0, 2), (1, 2), (2, 0), (2, 1)]);
        let scale = (0..3).map(|k| blk(i, i, k, k).abs()).fold(1e-300, f64::max);
        let sums_ok = all9
            .iter()
            .all(|&(r, c)| (0..n).map(|j| blk(i, j, r, c)).sum::<f64>().abs() <= 1e-12 * scale);
        if !(d_ok && sums_ok) {
            return false;
        }
    }
    true
}

impl Measured {
    /// Refuse a gain that is not what it claims to be.
    pub fn validate(&self) -> Result<(), DesignError> {
        if !self.structure_ok {
            return Err(DesignError::BlockStructure);
        }
        if !(self.kernel_residual <= KERNEL_RESIDUAL_TOL) {
            return Err(DesignError::KernelResidual {
                residual: self.kernel_residual,
            });
        }
        if !self.nonzero_negative {
            return Err(DesignError::NotNegative);
        }
        if !(self.max_kernel_eigenvalue <= KERNEL_RESIDUAL_TOL * self.lambda_max.max(1e-300))
            || !(self.lambda_min > self.max_kernel_eigenvalue)
        {
            return Err(DesignError::KernelSeparation {
                max_kernel_eigenvalue: self.max_kernel_eigenvalue,
                lambda_min: self.lambda_min,
            });
        }
        Ok(())
    }
}

/// Everything a user (or a test) wants to know about one design.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub formation: String,
    pub agents: usize,
    pub edges: usize,
    pub kernel_dim: usize,
    pub planar: bool,
    pub method: Method,
    pub normalisation: Normalisation,
    /// The optimum as the solver(s) saw it, in this design's normalisation.
    pub solver_lambda: f64,
    /// Measured on Ar.
    pub measured: Measured,
    /// One entry per extra graph of the switching set (empty without one).
    pub switching: Vec<SubgraphCheck>,
    pub graph: GraphSummary,
    pub solves: Vec<SolveStats>,
    /// Sum of the solvers' times, seconds.
    pub solve_time: f64,
    /// Upper bound on the optimal lambda_min, in this design's normalisation, from the
    /// interior-point solver's primal objectives (exact up to their primal residuals,
    /// `SolveStats::pinf`); None for Clarabel's methods.
    pub bound: Option<f64>,
    /// Set when a time or iteration limit stopped a block early (which limit): the gain
    /// is the best certified iterate found, not the optimum.
    pub limited: Option<String>,
    /// Wall time of the whole design() call, seconds.
    pub total_time: f64,
    /// For max-entry and flown: the largest entry magnitude of the optimum before it was
    /// divided out (flown: the optimum with ||A||_2 <= 10, so its largest eigenvalue is
    /// `measured.lambda_max * rescaled_by`).
    pub rescaled_by: Option<f64>,
    /// Whether the graph is universally rigid for the formation (informational).
    pub rigidity: crate::rigidity::Rigidity,
}

impl Report {
    pub fn lambda_min(&self) -> f64 {
        self.measured.lambda_min
    }

    /// (bound - lambda_min) / bound, when there is a bound; 0 means proven optimal.
    pub fn gap(&self) -> Option<f64> {
        self.bound.map(|b| ((b - self.lambda_min()) / b).max(0.0))
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let m = &self.measured;
        writeln!(
            f,
            "formation {}: {} agents, {} edges, kernel dim {}{}",
            self.formation,
            self.agents,
            self.edges,
            self.kernel_dim,
            if self.planar { " (planar)" } else { "" }
        )?;
        writeln!(
            f,
            "gain: lambda_min = {:.7} (largest |eig| {:.4}, max |entry| {:.4}), normalisation {}, method {}",
            m.lambda_min, m.lambda_max, m.max_entry, self.normalisation, self.method
        )?;
        writeln!(
            f,
            "checks: {} nonzero eigenvalues {}, |Ar N|/|Ar| = {:.1e}, max |kernel eig| = {:.1e}, block structure {}",
            3 * self.agents - self.kernel_dim,
            if m.nonzero_negative { "all negative" } else { "NOT all negative" },
            m.kernel_residual,
            m.max_kernel_eigenvalue,
            if m.structure_ok { "exact" } else { "VIOLATED" }
        )?;
        writeln!(f, "{}", self.graph)?;
        writeln!(f, "rigidity: {} [{:.3} s]", self.rigidity, self.rigidity.time)?;
        if let (Some(bound), Some(gap)) = (self.bound, self.gap()) {
            let pinf = self.solves.iter().filter_map(|s| s.pinf).fold(0.0f64, f64::max);
            writeln!(
                f,
                "bound: optimal lambda_min <= {bound:.7} (gap {gap:.1e} relative; primal objectives, primal residual up to {pinf:.0e})"
            )?;
        }
        if let Some(limit) = &self.limited {
            writeln!(
                f,
                "stopped by the {limit}: this is the best certified gain found so far (checked as every design), not the optimum"
            )?;
        }
        if !self.switching.is_empty() {
            let worst = self
                .switching
                .iter()
                .min_by(|a, b| a.lambda_min.total_cmp(&b.lambda_min))
                .expect("non-empty");
            let max_res = self
                .switching
                .iter()
                .map(|s| s.kernel_residual)
                .fold(0.0, f64::max);
            writeln!(
                f,
                "switching: {} extra graphs, all with lambda_min(Q^T A_G Q) >= {:.6} (worst: {}), |A_G N|/|A_G| up to {:.1e}",
                self.switching.len(),
                worst.lambda_min,
                worst.graph,
                max_res
            )?;
        }
        let solves: Vec<String> = self
            .solves
            .iter()
            .map(|s| {
                let phases: Vec<String> = s.phases.iter().map(|(p, t)| format!("{p} {t:.2}")).collect();
                format!(
                    "{} {} (LMI {}, {} vars) in {} it, gap {:.0e}, {:.3} s{}",
                    s.block,
                    s.status,
                    s.lmi_size,
                    s.variables,
                    s.iterations,
                    s.rel_gap,
                    s.solve_time,
                    if phases.is_empty() {
                        String::new()
                    } else {
                        format!(" [{}]", phases.join(", "))
                    }
                )
            })
            .collect();
        write!(f, "solver: {}; total {:.3} s", solves.join("; "), self.total_time)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blocks::EdgeParams;
    use crate::error::DesignError;

    fn pyramid() -> (Geometry, Vec<(usize, usize)>) {
        let pts = [
            [-0.5, 0.0, 0.0],
            [-0.5, -1.0, 0.0],
            [0.5, -1.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, -0.5, 1.0],
        ];
        let edges = (0..5).flat_map(|i| (i + 1..5).map(move |j| (i, j))).collect();
        (Geometry::new(&pts).unwrap(), edges)
    }

    /// The check refuses with the expected variant, and its message still says so in words.
    fn check_failed(m: &Measured, want: fn(&DesignError) -> bool, needle: &str) {
        match m.validate() {
            Err(e) if want(&e) => {
                let why = e.to_string();
                assert!(why.contains("failed a check") && why.contains(needle), "{why}");
                assert!(e.is_solver_failure(), "{e:?}");
            }
            other => panic!("expected a failed check ({needle}), got {other:?}"),
        }
    }

    #[test]
    fn tampered_gains_fail_their_checks() {
        let (g, edges) = pyramid();
        // Structure-exact but arbitrary parameters (b = 0 keeps the row sums zero): the
        // kernel is not annihilated.
        let params = EdgeParams(
            (0..edges.len())
                .map(|e| [-0.1 - 0.01 * e as f64, 0.0, -0.2])
                .collect(),
        );
        let ar = params.assemble(5, &edges);
        let m = measure(&ar, &g, &edges);
        assert!(m.structure_ok);
        check_failed(
            &m,
            |e| matches!(e, DesignError::KernelResidual { .. }),
            "kernel is not annihilated",
        );

        // One entry outside the [[a, -b, 0], [b, a, 0], [0, 0, c]] form.
        let mut bad = ar.clone();
        bad[(0, 5)] = 0.1;
        bad[(5, 0)] = 0.1;
        check_failed(
            &measure(&bad, &g, &edges),
            |e| *e == DesignError::BlockStructure,
            "block structure",
        );

        // A gain on a pair that is not an edge.
        let few: Vec<(usize, usize)> = edges.iter().cloned().filter(|&e| e != (0, 2)).collect();
        check_failed(
            &measure(&ar, &g, &few),
            |e| *e == DesignError::BlockStructure,
            "sparsity",
        );

        // The right kernel but a positive direction: I - P_N flipped in sign on one mode is
        // easiest to get by negating a valid design.
        let good = -crate::design(
            &skein_config::Formation::complete("p", g.points.clone()).unwrap(),
            &crate::DesignOptions::default(),
        )
        .unwrap()
        .matrix;
        check_failed(
            &measure(&good, &g, &edges),
            |e| *e == DesignError::NotNegative,
            "not negative",
        );
    }
}
