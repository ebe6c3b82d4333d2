//! Is the sensing graph universally rigid for the formation? The paper's sufficient
//! condition for Algorithm 1 to find a working gain. A report, not a gate: Skein designs
//! (and checks) gains on graphs this cannot certify too.
//!
//! The sufficient test (Connelly's super stability; Gortler and Thurston show it is also
//! necessary for generic frameworks): a framework (G, p) in R^d whose points span R^d
//! affinely, with n >= d + 2, is universally rigid if
//!
//! (a) it has an equilibrium stress omega (one scalar per edge, sum_j omega_ij (p_j - p_i)
//!     = 0 at every agent i) whose stress matrix Omega (Omega_ij = -omega_ij, zero row sums)
//!     is positive semidefinite of rank n - d - 1, the largest possible, and
//! (b) the edge directions p_i - p_j do not lie on a conic at infinity: no nonzero
//!     symmetric d x d matrix S has v^T S v = 0 for every edge direction v.
//!
//! (a) is a small SDP with the same shape as the designer's z block: maximise
//! lambda_min(Q^T Omega Q) with Omega [1, P] = 0 and trace Omega = n - d - 1, Q an
//! orthonormal basis of the complement of [1, P]. A positive optimum is a stress of full
//! rank on that complement, i.e. rank n - d - 1. (b) is the rank of the |E| x d(d+1)/2
//! matrix of the products v_a v_b (a <= b) of unit edge directions.
//!
//! Complete graphs are universally rigid trivially (every distance is held), and are
//! reported without a solve. The SDP is solved with Clarabel, whose cost grows steeply with
//! the LMI size, so it runs only up to [`MAX_AGENTS`]; larger designs say "not checked".

use std::fmt;
use std::time::Instant;

use nalgebra::DMatrix;

use crate::blocks::z_coefficients;
use crate::error::DesignError;
use crate::kernel::Geometry;
use crate::linalg::{complement_basis, range_basis, RANK_TOL};
use crate::sdp::{maximise_lambda_min, Level, LmiProblem};

/// Largest formation whose stress SDP is solved. Measured on this machine (2 loaded cores):
/// see docs/DESIGNER.md ("Universal rigidity").
pub const MAX_AGENTS: usize = 40;

/// The stress SDP's optimum (mean eigenvalue 1 on the complement) must exceed this to count
/// as a PSD stress of rank n - d - 1, the same threshold as a design's lambda_min.
pub const STRESS_TOL: f64 = crate::MIN_LAMBDA;

/// Singular values of the conic matrix (unit directions, O(1) entries) below this times
/// the largest count as zero.
const CONIC_TOL: f64 = 1e-8;

/// The verdict, in three kinds.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Universally rigid; `how` says by which argument.
    Certified { how: String },
    /// The sufficient condition does not hold (or could not be established); `reason`.
    /// This does not prove the framework is not universally rigid.
    NotCertified { reason: String },
    /// Not tested (too large).
    NotChecked { reason: String },
}

/// What the rigidity check found.
#[derive(Debug, Clone, PartialEq)]
pub struct Rigidity {
    pub verdict: Verdict,
    /// Affine dimension of the points used (3, or 2 for planar formations).
    pub dim: usize,
    /// Optimal lambda_min of the stress SDP (trace-normalised, mean 1) when it was solved;
    /// `None` if it was not solved or had no nonzero feasible stress.
    pub stress_lambda: Option<f64>,
    /// Whether the edge directions lie on a conic at infinity, when tested.
    pub on_conic: Option<bool>,
    /// Wall time of the check, seconds.
    pub time: f64,
}

impl Rigidity {
    /// What a design reports when [`crate::DesignOptions::rigidity`] is off.
    pub fn not_requested() -> Rigidity {
        Rigidity {
            verdict: Verdict::NotChecked {
                reason: "not requested".to_string(),
            },
            dim: 0,
            stress_lambda: None,
            on_conic: None,
            time: 0.0,
        }
    }

    pub fn is_certified(&self) -> bool {
        matches!(self.verdict, Verdict::Certified { .. })
    }

    /// "certified", "not certified" or "not checked" (the gains file's `rigidity.verdict`).
    pub fn kind(&self) -> &'static str {
        match self.verdict {
            Verdict::Certified { .. } => "certified",
            Verdict::NotCertified { .. } => "not certified",
            Verdict::NotChecked { .. } => "not checked",
        }
    }

    /// The record for the gains file.
    pub fn record(&self) -> skein_config::gains::RigidityRecord {
        skein_config::gains::RigidityRecord {
            verdict: self.kind().to_string(),
            summary: self.to_string(),
            stress_lambda: self.stress_lambda,
            on_conic: self.on_conic,
        }
    }
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Verdict::Certified { how } => write!(f, "universally rigid (certified: {how})"),
            Verdict::NotCertified { reason } => write!(f, "not certified ({reason})"),
            Verdict::NotChecked { reason } => write!(f, "not checked ({reason})"),
        }
    }
}

impl fmt::Display for Rigidity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.verdict)
    }
}

/// The check for a formation file's points and graph, validated as [`crate::design`]
/// validates them (the same errors for bad points or edges).
pub fn check_formation(formation: &skein_config::Formation) -> Result<Rigidity, DesignError> {
    let geometry = Geometry::new(&formation.points)?;
    let edges = crate::graph::validated_edges(geometry.n(), &formation.edges)?;
    Ok(check(&geometry, &edges))
}

/// The check on a validated geometry and edge list. Planar formations (the designer's
/// test, std z < 1e-2) are checked in the plane: their z is dropped, as the design does.
pub fn check(geometry: &Geometry, edges: &[(usize, usize)]) -> Rigidity {
    let start = Instant::now();
    let n = geometry.n();
    let coords = affine_coordinates(geometry);
    let d = coords.ncols();
    let mut out = Rigidity {
        verdict: Verdict::NotChecked {
            reason: String::new(),
        },
        dim: d,
        stress_lambda: None,
        on_conic: None,
        time: 0.0,
    };
    let finish = |mut r: Rigidity, v: Verdict| {
        r.verdict = v;
        r.time = start.elapsed().as_secs_f64();
        r
    };
    if edges.len() == n * (n - 1) / 2 {
        let how = "complete graph: every distance is sensed".to_string();
        return finish(out, Verdict::Certified { how });
    }
    if n <= d + 1 {
        // d + 1 affinely independent points: only the complete graph is even rigid.
        let reason = format!("n = {n} = d + 1 points in {d}D and the graph is not complete: it flexes");
        return finish(out, Verdict::NotCertified { reason });
    }
    if n > MAX_AGENTS {
        let reason =
            format!("n too large: {n} agents > {MAX_AGENTS}, the stress SDP would cost more than the design");
        return finish(out, Verdict::NotChecked { reason });
    }

    // (b) first: it is cheap.
    let on_conic = directions_on_conic(&coords, edges);
    out.on_conic = Some(on_conic);

    // (a) The stress SDP: the z block's coefficients (one Laplacian pair per edge), with
    // the kernel [1, P] instead of [1, z].
    let kernel = DMatrix::from_fn(n, d + 1, |i, c| if c == 0 { 1.0 } else { coords[(i, c - 1)] });
    let basis = range_basis(&kernel);
    let complement = complement_basis(&kernel);
    let m = complement.ncols();
    let coeffs = z_coefficients(edges);
    let stress = maximise_lambda_min(&LmiProblem {
        block: "stress",
        dim: n,
        coeffs: &coeffs,
        kernel: &basis,
        complement: &complement,
        level: Level::Trace(m as f64),
    });
    let rank = n - d - 1;
    let verdict = match stress {
        Err(DesignError::Infeasible { .. }) => Verdict::NotCertified {
            reason: format!("no nonzero equilibrium stress that could be PSD of rank n-d-1 = {rank}"),
        },
        Err(e) => Verdict::NotCertified {
            reason: format!("the stress SDP failed: {e}"),
        },
        Ok(opt) => {
            out.stress_lambda = Some(opt.lambda);
            if !(opt.lambda > STRESS_TOL) {
                Verdict::NotCertified {
                    reason: format!(
                        "no PSD equilibrium stress of rank n-d-1 = {rank}: the best has lambda_min {:.1e} on the complement of [P, 1]",
                        opt.lambda
                    ),
                }
            } else if on_conic {
                Verdict::NotCertified {
                    reason: format!(
                        "a PSD stress of rank n-d-1 = {rank} exists (lambda_min {:.3}), but the edge directions lie on a conic at infinity",
                        opt.lambda
                    ),
                }
            } else {
                Verdict::Certified {
                    how: "PSD stress of rank n-d-1, edge directions not on a conic".to_string(),
                }
            }
        }
    };
    finish(out, verdict)
}

/// The points in coordinates of their affine span: centred, projected on the principal
/// axes with a nonzero singular value (n x d). Planar formations drop z first.
fn affine_coordinates(geometry: &Geometry) -> DMatrix<f64> {
    let n = geometry.n();
    let k = if geometry.planar { 2 } else { 3 };
    // Geometry's points are already centred (and unit RMS).
    let m = DMatrix::from_fn(n, k, |i, c| geometry.points[i][c]);
    let svd = m.svd(true, true);
    let u = svd.u.expect("requested U");
    let s = &svd.singular_values;
    let smax = s.iter().cloned().fold(0.0, f64::max);
    let keep: Vec<usize> = (0..s.len()).filter(|&c| s[c] > RANK_TOL * smax).collect();
    DMatrix::from_fn(n, keep.len(), |i, c| u[(i, keep[c])] * s[keep[c]])
}

/// Whether the unit edge directions v satisfy v^T S v = 0 for some nonzero symmetric S:
/// the |E| x d(d+1)/2 matrix of products v_a v_b (a <= b) has a null vector.
pub(crate) fn directions_on_conic(coords: &DMatrix<f64>, edges: &[(usize, usize)]) -> bool {
    let d = coords.ncols();
    let cols = d * (d + 1) / 2;
    if edges.len() < cols {
        return true;
    }
    let mut m = DMatrix::zeros(edges.len(), cols);
    for (row, &(i, j)) in edges.iter().enumerate() {
        let v: Vec<f64> = (0..d).map(|c| coords[(i, c)] - coords[(j, c)]).collect();
        let len = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mut col = 0;
        for a in 0..d {
            for b in a..d {
                m[(row, col)] = v[a] * v[b] / (len * len);
                col += 1;
            }
        }
    }
    let s = m.singular_values();
    let smax = s.iter().cloned().fold(0.0, f64::max);
    let rank = s.iter().filter(|&&x| x > CONIC_TOL * smax).count();
    rank < cols
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_directions_lie_on_a_conic() {
        // Directions only along x, y and z: the conic xy = 0 (S = e1 e2^T + e2 e1^T) holds.
        let coords = DMatrix::from_row_slice(
            4,
            3,
            &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        );
        let e = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
        assert!(directions_on_conic(&coords, &e[..3]));
        // Adding the diagonals (1,-1,0), (1,0,-1), (0,1,-1): six independent products.
        assert!(!directions_on_conic(&coords, &e));
    }
}
