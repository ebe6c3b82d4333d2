//! Larger random formations (k-nearest-neighbour graphs): every design must pass checks
//! recomputed here from the assembled gain, and the solvers must agree where more than one
//! runs. The instances that take seconds are part of the normal suite; the two timing runs
//! take 20-35 s each on a shared 2-core machine and are not:
//! `cargo test --release -p skein-designer --test scaling -- --ignored --nocapture`
//! (`SIZES=200,500` picks the interior-point sizes of the second).

mod common;
use common::{kernel, Lcg};
use skein_config::Formation;
use skein_designer::{design, Design, DesignOptions, Method};

/// n random points in a 4 x 4 x 2 box, each joined to its k nearest neighbours.
fn knn_formation(n: usize, k: usize, seed: u64) -> Formation {
    let pts = Lcg(seed).points(n);
    let mut edges = std::collections::BTreeSet::new();
    for i in 0..n {
        let mut d: Vec<(f64, usize)> = (0..n)
            .filter(|&j| j != i)
            .map(|j| ((0..3).map(|c| (pts[i][c] - pts[j][c]).powi(2)).sum::<f64>(), j))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, j) in d.iter().take(k) {
            edges.insert([i.min(j), i.max(j)]);
        }
    }
    let edges: Vec<[usize; 2]> = edges.into_iter().collect();
    Formation::new(&format!("rand{n}-knn{k}"), pts, &edges).unwrap()
}

/// Design with `method` and check the result without trusting the designer's own checks:
/// Ar annihilates the kernel, its 3n - 6 other eigenvalues are all negative, the 6 kernel
/// ones are zero to rounding, and lambda_min (the smallest magnitude among the negative
/// ones) is positive and is what the report claims.
fn sound_design(f: &Formation, method: Method) -> Outcome {
    let start = std::time::Instant::now();
    let d: Design = design(
        f,
        &DesignOptions {
            method,
            ..DesignOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{} {method}: {e}", f.name));
    eprintln!("{}\n({:.1} s)\n", d.report, start.elapsed().as_secs_f64());
    let n = f.points.len();
    let ar = &d.matrix;
    let nm = kernel(&f.points);
    let residual = (ar * &nm).norm() / (ar.norm() * nm.norm());
    assert!(
        residual < 1e-8,
        "{} {method}: |Ar N| / (|Ar| |N|) = {residual:e}",
        f.name
    );
    let mut ev: Vec<f64> = ar.clone().symmetric_eigenvalues().iter().cloned().collect();
    ev.sort_by(|a, b| a.total_cmp(b));
    let scale = ev.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (nonzero, zero) = ev.split_at(3 * n - 6);
    assert!(
        nonzero.iter().all(|&v| v < 0.0),
        "{} {method}: eigenvalues not all negative, largest {}",
        f.name,
        nonzero[nonzero.len() - 1]
    );
    assert!(
        zero.iter().all(|v| v.abs() < 1e-8 * scale),
        "{} {method}: kernel eigenvalues {zero:?}",
        f.name
    );
    let lambda = -nonzero[nonzero.len() - 1];
    assert!(
        lambda > skein_designer::MIN_LAMBDA,
        "{} {method}: lambda_min {lambda}",
        f.name
    );
    let claimed = d.report.lambda_min();
    assert!(
        ((lambda - claimed) / lambda).abs() < 1e-8,
        "{} {method}: lambda_min {lambda} but the report says {claimed}",
        f.name
    );
    Outcome {
        method,
        lambda,
        solved: d.report.solves.iter().all(|s| s.status == "Solved"),
    }
}

struct Outcome {
    method: Method,
    lambda: f64,
    /// Every SDP of the design ended `Solved` (not `AlmostSolved`).
    solved: bool,
}

/// The solvers (different formulations and codes) reach the same optimum. Each result is a
/// checked, feasible gain, so none can beat the optimum: the best is the reference. A design
/// whose SDPs all ended `Solved` must be within 1e-6 of it; one that ended `AlmostSolved`
/// can fall short by more, up to the 1e-5 that `sdp.rs` documents for Clarabel's split
/// (4e-6 seen on this very formation, rand20-knn6).
fn agree(f: &Formation, results: &[Outcome]) {
    let best = results.iter().map(|o| o.lambda).fold(0.0, f64::max);
    for o in results {
        let short = (best - o.lambda) / best;
        let tol = if o.solved { 1e-6 } else { 1e-5 };
        assert!(
            short < tol,
            "{}: {} reaches {} ({short:.1e} below the best, {best})",
            f.name,
            o.method,
            o.lambda
        );
    }
    assert!(
        results.iter().filter(|o| o.solved).count() >= 1,
        "{}: no method solved to full accuracy",
        f.name
    );
}

/// The smallest instance, in the normal suite (about a second): all three solvers.
#[test]
fn knn6_twelve_agents_all_methods() {
    let f = knn_formation(12, 6, 2024 + 12);
    let results: Vec<Outcome> = [Method::Split, Method::Monolithic, Method::Ipm]
        .into_iter()
        .map(|m| sound_design(&f, m))
        .collect();
    agree(&f, &results);
}

/// The interior-point solver at the n = 50 target size and at n = 100, in the normal
/// suite (about 1 s and 4 s; Clarabel's split takes minutes at n = 50, BENCHMARKS.md).
#[test]
fn ipm_knn6_fifty_and_hundred_agents() {
    for n in [50, 100] {
        sound_design(&knn_formation(n, 6, 2024 + n as u64), Method::Ipm);
    }
}

/// n = 20 with all three solvers (Clarabel's monolithic SDP takes about 12 s) and n = 30
/// without the monolithic one (Clarabel's split about 19 s).
#[test]
#[ignore]
fn knn6_timings() {
    for (n, monolithic) in [(20, true), (30, false)] {
        let f = knn_formation(n, 6, 2024 + n as u64);
        let mut methods = vec![Method::Split, Method::Ipm];
        if monolithic {
            methods.push(Method::Monolithic);
        }
        let results: Vec<Outcome> = methods.into_iter().map(|m| sound_design(&f, m)).collect();
        agree(&f, &results);
    }
}

/// The interior-point solver alone from n = 200 (about 21 s) on.
#[test]
#[ignore]
fn ipm_knn6_timings() {
    let sizes: Vec<usize> = std::env::var("SIZES")
        .unwrap_or_else(|_| "200".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    for n in sizes {
        let f = knn_formation(n, 6, 2024 + n as u64);
        sound_design(&f, Method::Ipm);
    }
}
