//! Dense kernels the interior-point solver needs, nalgebra against faer, on this machine:
//! `cargo run --release -p skein-designer --example linalg_probe -- 2000`.
//! The numbers decided the choice recorded in docs/DESIGNER.md.

use std::time::Instant;

use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, Side};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let p = n / 2;
    // A well-conditioned SPD matrix: B B^T / n + I.
    let b = Mat::<f64>::from_fn(n, n, |i, j| {
        (((i * 7919 + j * 104729) % 1000) as f64) / 1000.0 - 0.5
    });
    let a = &b * b.transpose() * faer::Scale(1.0 / n as f64) + Mat::<f64>::identity(n, n);
    let rhs = Mat::<f64>::from_fn(n, p, |i, j| ((i + 3 * j) % 17) as f64);

    let t = Instant::now();
    let llt = a.llt(Side::Lower).expect("SPD");
    let t_llt = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut x = rhs.clone();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(llt.L(), x.as_mut(), faer::Par::rayon(0));
    let t_trsm = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let _inv = llt.inverse();
    let t_inv = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ev = a.self_adjoint_eigenvalues(Side::Lower).expect("eig");
    let t_eig = t.elapsed().as_secs_f64();
    let flops = |f: f64, s: f64| f / s / 1e9;
    let nf = n as f64;
    println!(
        "faer   n={n}: llt {t_llt:.3} s ({:.1} GF/s), trsm n x {p} {t_trsm:.3} s ({:.1} GF/s), inverse {t_inv:.3} s, eigenvalues {t_eig:.3} s (min {:.3})",
        flops(nf.powi(3) / 3.0, t_llt),
        flops(nf * nf * p as f64, t_trsm),
        ev[0]
    );

    let na = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| a[(i, j)]);
    let t = Instant::now();
    let c = na.clone().cholesky().expect("SPD");
    let t_nllt = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let _ = c.l();
    let ne = na.symmetric_eigenvalues();
    let t_neig = t.elapsed().as_secs_f64();
    println!(
        "nalgebra n={n}: cholesky {t_nllt:.3} s ({:.1} GF/s), eigenvalues {t_neig:.3} s (min {:.3})",
        flops(nf.powi(3) / 3.0, t_nllt),
        ne.min()
    );
}
