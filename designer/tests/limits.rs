//! Time- and iteration-limited designs return the best certified gain found so far: a gain
//! that passes every check (recomputed here from the assembled matrix, not trusted from
//! the report), no better than the optimum, with a bound no lower than it; and a clear
//! error when no certified iterate exists yet. The limits are injected as an iteration cap
//! (and a zero time budget), so nothing here depends on the machine's speed.

use std::time::Duration;

mod common;
use common::{kernel, Lcg};
use skein_config::Formation;
use skein_designer::{design, Design, DesignError, DesignOptions, Method, MIN_LAMBDA};

/// 30 random points in a 4 x 4 x 2 box with their 6 nearest neighbours.
fn formation() -> Formation {
    let pts = Lcg(7).points(30);
    Formation::knn("rand30-knn6", pts, 6).unwrap()
}

/// lambda_min of the assembled gain after the independent checks: Ar N = 0, the 3n - 6
/// other eigenvalues all negative, the gains file carrying the same matrix entries.
fn checked_lambda(f: &Formation, d: &Design) -> f64 {
    let n = f.points.len();
    let ar = &d.matrix;
    let nm = kernel(&f.points);
    let residual = (ar * &nm).norm() / (ar.norm() * nm.norm());
    assert!(residual < 1e-8, "|Ar N| / (|Ar| |N|) = {residual:e}");
    let mut ev: Vec<f64> = ar.clone().symmetric_eigenvalues().iter().cloned().collect();
    ev.sort_by(|a, b| a.total_cmp(b));
    let (nonzero, zero) = ev.split_at(3 * n - 6);
    let scale = ev.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        nonzero.iter().all(|&v| v < 0.0),
        "not all negative: {:?}",
        nonzero.last()
    );
    assert!(
        zero.iter().all(|v| v.abs() < 1e-8 * scale),
        "kernel eigenvalues {zero:?}"
    );
    for a in &d.gains.agents {
        for nb in &a.neighbors {
            let (i, j) = (a.id as usize, nb.id as usize);
            assert_eq!(nb.a, ar[(3 * i, 3 * j)]);
            assert_eq!(nb.c, ar[(3 * i + 2, 3 * j + 2)]);
        }
    }
    let lambda = -nonzero[nonzero.len() - 1];
    assert!(
        ((lambda - d.report.lambda_min()) / lambda).abs() < 1e-8,
        "measured {lambda}, reported {}",
        d.report.lambda_min()
    );
    assert!((lambda - d.gains.lambda_min).abs() <= 1e-12 * lambda);
    lambda
}

fn capped(k: u32) -> DesignOptions {
    DesignOptions {
        method: Method::Ipm,
        max_iterations: Some(k),
        ..DesignOptions::default()
    }
}

#[test]
fn an_iteration_capped_design_returns_a_checked_gain_below_the_optimum() {
    let f = formation();
    let full = design(&f, &capped(u32::MAX)).expect("full design");
    assert_eq!(full.report.limited, None, "enough iterations: not limited");
    let optimum = checked_lambda(&f, &full);
    let full_its: u32 = full.report.solves.iter().map(|s| s.iterations).max().unwrap();

    let mut certified_early = Vec::new();
    for k in 0..full_its {
        match design(&f, &capped(k)) {
            Ok(d) => {
                let lambda = checked_lambda(&f, &d);
                assert!(lambda > MIN_LAMBDA);
                assert!(
                    lambda <= optimum * (1.0 + 1e-9),
                    "cap {k}: lambda {lambda} beats the optimum {optimum}"
                );
                // Early iterates can have a primal objective <= 0, which bounds nothing.
                let bound = d.report.bound.unwrap_or(f64::INFINITY);
                assert!(bound >= lambda, "cap {k}: bound {bound} below lambda {lambda}");
                if d.report.limited.is_some() {
                    assert!(d
                        .report
                        .limited
                        .as_deref()
                        .unwrap()
                        .contains(&format!("{k} iterations")));
                    assert!(d.report.to_string().contains("best certified gain found so far"));
                    if let Some(gap) = d.report.gap() {
                        assert!((0.0..=1.0).contains(&gap), "cap {k}: gap {gap}");
                    }
                    certified_early.push((k, lambda, bound));
                }
            }
            Err(DesignError::NoCertifiedGain {
                block,
                iterations,
                lambda,
                limit,
            }) => {
                assert_eq!(iterations, k);
                assert!(["xy", "z"].contains(&block));
                // NaN (a failed eigensolve) must count as refused too.
                assert!(
                    lambda.is_nan() || lambda <= MIN_LAMBDA,
                    "refused a positive lambda {lambda}"
                );
                assert!(limit.contains(&format!("{k} iterations")), "{limit}");
            }
            Err(e) => panic!("cap {k}: {e}"),
        }
    }
    // Somewhere between nothing and convergence there are certified, not yet optimal gains,
    // and the later ones are the better ones.
    assert!(
        certified_early.len() >= 2,
        "no certified early stops below {full_its} iterations: {certified_early:?}"
    );
    let last = certified_early.last().unwrap();
    assert!(last.1 > certified_early[0].1, "{certified_early:?}");
    // The bound is a bound: every reported one is above the optimum (weak duality; the
    // primal residual of these iterates is too small to spoil it).
    for &(k, _, bound) in &certified_early {
        assert!(
            bound >= optimum * (1.0 - 1e-9),
            "cap {k}: bound {bound} below the optimum {optimum}"
        );
    }
    assert!(
        last.2 < optimum * 1.01,
        "the last bound {} is close to the optimum {optimum}",
        last.2
    );
    eprintln!("optimum {optimum} after {full_its} iterations; certified early stops (cap, lambda, bound): {certified_early:?}");
}

#[test]
fn no_certified_gain_is_a_clear_error() {
    let f = formation();
    let err = design(&f, &capped(0)).unwrap_err();
    assert!(
        matches!(err, DesignError::NoCertifiedGain { iterations: 0, .. }),
        "{err:?}"
    );
    let why = err.to_string();
    assert!(
        why.contains("no certified gain within the limit of 0 iterations per block"),
        "{why}"
    );
    assert!(err.is_solver_failure());

    // A zero time budget is decided before the first step, whatever the machine.
    let zero = DesignOptions {
        time_limit: Some(Duration::ZERO),
        ..DesignOptions::default()
    };
    let err = design(&f, &zero).unwrap_err();
    assert!(
        matches!(
            err,
            DesignError::NoCertifiedGain {
                block: "xy",
                iterations: 0,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("time limit of 0s"), "{err}");

    // Clarabel's methods have no limits.
    let split = DesignOptions {
        method: Method::Split,
        max_iterations: Some(5),
        ..DesignOptions::default()
    };
    assert!(matches!(
        design(&f, &split),
        Err(DesignError::LimitNeedsIpm { .. })
    ));
}

/// A generous time budget changes nothing: the design converges and is not marked limited.
#[test]
fn a_generous_time_limit_gives_the_optimum() {
    let f = formation();
    let free = design(&f, &DesignOptions::default()).unwrap();
    let timed = design(
        &f,
        &DesignOptions {
            time_limit: Some(Duration::from_secs(3600)),
            ..DesignOptions::default()
        },
    )
    .unwrap();
    assert_eq!(timed.report.limited, None);
    let (a, b) = (checked_lambda(&f, &free), checked_lambda(&f, &timed));
    assert!(((a - b) / a).abs() < 1e-9, "{a} vs {b}");
    let gap = timed.report.gap().unwrap();
    assert!(gap < 1e-6, "converged design with gap {gap}");
}
