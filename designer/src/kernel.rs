//! The formation's geometry and the kernel the gain must annihilate.
//!
//! The controller u = Ar q must leave the desired shape still up to translation, rotation
//! about z, xy scale and z scale; those motions span range(N). The same subspace splits
//! into an xy part (span{1x, 1y, (x, y), (-y, x)} on the (x-block, y-block) 2n-vector) and
//! a z part (span{1, z}), which is what makes the decoupled design exact.

use nalgebra::DMatrix;

use crate::error::DesignError;
use crate::linalg::{range_basis, RANK_TOL};

/// The authors' planarity rule (SDPGainDesign3D_Original): sample standard deviation of z
/// below 1e-2 (in the formation's own units) means planar, kernel dimension 5.
pub const PLANAR_STD_Z: f64 = 1e-2;

/// Same relative tolerance skein_config uses for coincident points.
const DUPLICATE_TOL: f64 = 1e-6;

/// Validated geometry, with points centred and scaled to unit RMS radius.
///
/// range(N) is unchanged by translating or uniformly scaling the points (the kernel
/// contains the translations and the scalings), so the SDP, and the gain, are exactly the
/// same; normalising only keeps the numbers O(1) for the rank tests and the solver.
#[derive(Debug, Clone)]
pub struct Geometry {
    pub points: Vec<[f64; 3]>,
    pub planar: bool,
}

impl Geometry {
    pub fn new(points: &[[f64; 3]]) -> Result<Geometry, DesignError> {
        let n = points.len();
        if n < 3 {
            return Err(DesignError::TooFewAgents(n));
        }
        if let Some(agent) = points.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(DesignError::NonFinite { agent });
        }
        let size = points
            .iter()
            .flat_map(|p| p.iter())
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(1.0);
        for i in 0..n {
            for j in i + 1..n {
                if dist(&points[i], &points[j]) <= DUPLICATE_TOL * size {
                    return Err(DesignError::Duplicate { i, j });
                }
            }
        }

        // Sample std (n - 1), as MATLAB's std() in the reference code.
        let mean_z = points.iter().map(|p| p[2]).sum::<f64>() / n as f64;
        let var_z = points.iter().map(|p| (p[2] - mean_z).powi(2)).sum::<f64>() / (n - 1) as f64;
        let planar = var_z.sqrt() < PLANAR_STD_Z;

        let mut c = [0.0; 3];
        for p in points {
            for k in 0..3 {
                c[k] += p[k] / n as f64;
            }
        }
        let centred: Vec<[f64; 3]> = points
            .iter()
            .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
            .collect();
        let rms = (centred
            .iter()
            .map(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
            .sum::<f64>()
            / n as f64)
            .sqrt();
        let pts: Vec<[f64; 3]> = centred
            .iter()
            .map(|p| [p[0] / rms, p[1] / rms, p[2] / rms])
            .collect();

        // Degenerate shapes: tested on the normalised points, so the thresholds are relative.
        let xy_spread = pts.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
        if xy_spread <= RANK_TOL {
            return Err(DesignError::VerticalLine);
        }
        let m = DMatrix::from_fn(n, 3, |i, k| pts[i][k]);
        let sv = m.singular_values();
        let mut s: Vec<f64> = sv.iter().cloned().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        if s[1] <= RANK_TOL * s[0] {
            return Err(DesignError::Collinear);
        }

        let g = Geometry { points: pts, planar };
        // Defensive: the tests above should guarantee full rank; a failure here is a bug
        // or an input so close to degenerate that no well-posed design exists.
        for (what, basis, expected) in [
            ("xy", g.xy_kernel(), 4),
            ("z", g.z_kernel(), g.z_kernel_dim()),
            ("full", g.full_kernel(), g.kernel_dim()),
        ] {
            let got = range_basis(&basis).ncols();
            if got != expected {
                return Err(DesignError::KernelRank { what, got, expected });
            }
        }
        Ok(g)
    }

    pub fn n(&self) -> usize {
        self.points.len()
    }

    /// dim ker Ar: 6, or 5 for a planar formation (no separate z scale).
    pub fn kernel_dim(&self) -> usize {
        if self.planar {
            5
        } else {
            6
        }
    }

    pub fn z_kernel_dim(&self) -> usize {
        if self.planar {
            1
        } else {
            2
        }
    }

    /// N on interleaved coordinates (x1, y1, z1, x2, ...), 3n x r, with the columns the
    /// authors use: 3D [s, (-y, x, z), (x, y, 0), 1x, 1y, 1z]; planar
    /// [(x, y, 0), (-y, x, 0), 1x, 1y, 1z].
    pub fn full_kernel(&self) -> DMatrix<f64> {
        let n = self.n();
        let r = self.kernel_dim();
        let mut nm = DMatrix::zeros(3 * n, r);
        for (i, p) in self.points.iter().enumerate() {
            let [x, y, z] = *p;
            let cols: Vec<[f64; 3]> = if self.planar {
                vec![[x, y, 0.0], [-y, x, 0.0]]
            } else {
                vec![[x, y, z], [-y, x, z], [x, y, 0.0]]
            };
            for (c, v) in cols.iter().enumerate() {
                for k in 0..3 {
                    nm[(3 * i + k, c)] = v[k];
                }
            }
            let t0 = cols.len();
            for k in 0..3 {
                nm[(3 * i + k, t0 + k)] = 1.0;
            }
        }
        nm
    }

    /// xy part on the 2n-vector (x-block, y-block): 1x, 1y, (x, y), (-y, x). This is the
    /// real form of span_C{1, x + iy}.
    pub fn xy_kernel(&self) -> DMatrix<f64> {
        let n = self.n();
        let mut k = DMatrix::zeros(2 * n, 4);
        for (i, p) in self.points.iter().enumerate() {
            k[(i, 0)] = 1.0;
            k[(n + i, 1)] = 1.0;
            k[(i, 2)] = p[0];
            k[(n + i, 2)] = p[1];
            k[(i, 3)] = -p[1];
            k[(n + i, 3)] = p[0];
        }
        k
    }

    /// The xy kernel as complex columns [1, x + iy] (n x 2).
    pub fn xy_kernel_complex(&self) -> faer::Mat<faer::c64> {
        faer::Mat::from_fn(self.n(), 2, |i, c| {
            if c == 0 {
                faer::c64::new(1.0, 0.0)
            } else {
                faer::c64::new(self.points[i][0], self.points[i][1])
            }
        })
    }

    /// The z kernel as complex columns (imaginary parts zero).
    pub fn z_kernel_complex(&self) -> faer::Mat<faer::c64> {
        let z = self.z_kernel();
        faer::Mat::from_fn(self.n(), z.ncols(), |i, c| faer::c64::new(z[(i, c)], 0.0))
    }

    /// z part: span{1, z}, or span{1} when planar.
    pub fn z_kernel(&self) -> DMatrix<f64> {
        let n = self.n();
        DMatrix::from_fn(n, self.z_kernel_dim(), |i, c| {
            if c == 0 {
                1.0
            } else {
                self.points[i][2]
            }
        })
    }
}

pub fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
