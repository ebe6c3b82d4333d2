//! End-to-end tests of the gain design against closed forms and known optima.

use nalgebra::DMatrix;
use skein_config::Formation;
mod common;
use common::{hexagon, opts, run, Lcg, PYRAMID};
use skein_designer::{design, DesignError, DesignOptions, Method, Normalisation, Switching};

/// The authors' N (interleaved), as in the reference code.
fn kernel(points: &[[f64; 3]], planar: bool) -> DMatrix<f64> {
    let n = points.len();
    let r = if planar { 5 } else { 6 };
    DMatrix::from_fn(3 * n, r, |row, c| {
        let (i, k) = (row / 3, row % 3);
        let [x, y, z] = points[i];
        let cols: Vec<[f64; 3]> = if planar {
            vec![[x, y, 0.0], [-y, x, 0.0]]
        } else {
            vec![[x, y, z], [-y, x, z], [x, y, 0.0]]
        };
        if c < cols.len() {
            cols[c][k]
        } else if c - cols.len() == k {
            1.0
        } else {
            0.0
        }
    })
}

/// Orthogonal projector onto range(N).
fn projector(nm: &DMatrix<f64>) -> DMatrix<f64> {
    let svd = nm.clone().svd(true, false);
    let u = svd.u.unwrap();
    let smax = svd.singular_values.max();
    let keep: Vec<usize> = (0..nm.ncols())
        .filter(|&k| svd.singular_values[k] > 1e-9 * smax)
        .collect();
    let b = DMatrix::from_fn(nm.nrows(), keep.len(), |r, c| u[(r, keep[c])]);
    &b * b.transpose()
}

fn edges(list: &[(usize, usize)]) -> Vec<[usize; 2]> {
    list.iter().map(|&(i, j)| [i, j]).collect()
}

fn pyramid_wheel() -> Formation {
    let e = edges(&[(0, 1), (1, 2), (2, 3), (0, 3), (0, 4), (1, 4), (2, 4), (3, 4)]);
    Formation::new("pyramid-wheel", PYRAMID.to_vec(), &e).unwrap()
}

fn hexagon_ring2() -> Formation {
    let mut e = Vec::new();
    for i in 0..6 {
        e.push([i, (i + 1) % 6]);
        e.push([i, (i + 2) % 6]);
    }
    Formation::new("hexagon-ring2", hexagon(), &e).unwrap()
}

#[test]
fn complete_graph_is_the_projector() {
    let mut rng = Lcg(7);
    let cases = [
        (Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(), false),
        (Formation::complete("rand8", rng.points(8)).unwrap(), false),
        (Formation::complete("hexagon", hexagon()).unwrap(), true),
    ];
    for (f, planar) in cases {
        let d = run(&f, &DesignOptions::default());
        let n = f.points.len();
        let expected = -(DMatrix::identity(3 * n, 3 * n) - projector(&kernel(&f.points, planar)));
        let diff = (&d.matrix - &expected).amax();
        eprintln!("{}: max abs diff from -(I - P_N) = {diff:.1e}", f.name);
        assert!(diff < 1e-9, "{}: max |Ar + (I - P_N)| = {diff:e}", f.name);
        assert!(
            (d.report.lambda_min() - 1.0).abs() < 1e-9,
            "{}: {}",
            f.name,
            d.report.lambda_min()
        );
        assert_eq!(d.gains.kernel_dim, if planar { 5 } else { 6 });
        assert!((d.gains.lambda_min - 1.0).abs() < 1e-9);
    }
}

#[test]
fn smallest_formations() {
    // n = 3: the z LMI is 1 x 1 (3D) and the xy LMI 2 x 2.
    let tri3d =
        Formation::complete("tri3d", vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 1.0, 1.0]]).unwrap();
    let tri = Formation::complete("tri", vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]).unwrap();
    for (f, r) in [(tri3d, 6), (tri, 5)] {
        for method in [Method::Split, Method::Monolithic] {
            let d = run(&f, &opts(Normalisation::Trace, method));
            assert_eq!(d.gains.kernel_dim, r);
            assert!(
                (d.report.lambda_min() - 1.0).abs() < 1e-9,
                "{} {method}: {}",
                f.name,
                d.report.lambda_min()
            );
        }
    }
}

#[test]
fn sparse_known_optima() {
    for (f, want) in [(pyramid_wheel(), 0.8653846), (hexagon_ring2(), 0.9285714)] {
        let d = run(&f, &DesignOptions::default());
        let got = d.report.lambda_min();
        assert!(
            ((got - want) / want).abs() < 1e-6,
            "{}: lambda_min {got}, want {want}",
            f.name
        );
        assert!((d.matrix.trace() + (3 * f.points.len() - d.gains.kernel_dim) as f64).abs() < 1e-9);
        // sparsity reaches the gains file: only graph neighbours appear
        for a in &d.gains.agents {
            let want: Vec<u32> = f.neighbors(a.id as usize).into_iter().map(|j| j as u32).collect();
            let got: Vec<u32> = a.neighbors.iter().map(|nb| nb.id).collect();
            assert_eq!(got, want);
        }
    }
}

#[test]
fn split_and_monolithic_agree() {
    let mut rng = Lcg(2024);
    let mut tried = 0;
    for (n, p) in [(7, 0.55), (9, 0.5), (8, 0.6)] {
        let pts = rng.points(n);
        let mut e = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if j == i + 1 || (rng.next() + 1.0) / 2.0 < p {
                    e.push([i, j]);
                }
            }
        }
        let f = Formation::new(&format!("rand{n}"), pts, &e).unwrap();
        let s = run(&f, &opts(Normalisation::Trace, Method::Split));
        let m = run(&f, &opts(Normalisation::Trace, Method::Monolithic));
        let (ls, lm) = (s.report.lambda_min(), m.report.lambda_min());
        assert!(
            ls < 1.0 - 1e-3,
            "{}: want a genuinely sparse case, got lambda {ls}",
            f.name
        );
        assert!(
            ((ls - lm) / lm).abs() < 1e-6,
            "{}: split {ls} vs monolithic {lm}",
            f.name
        );
        tried += 1;
    }
    assert_eq!(tried, 3);
}

/// max-entry is the trace optimum rescaled to largest entry 1. On the complete pyramid that
/// is also the authors' flown gain (both are I - P_N up to scale; reference notes §3.4), so
/// the entries below are the flown ones; k_d = 0.25 is Skein's default scale_gain 0.2 times
/// Kd = 1.25, not the flown 0.3 Kd = 0.375 (that is `DesignOptions::flown()`, tests/flown.rs).
/// On sparse graphs max-entry and flown differ (tests/flown.rs).
#[test]
fn max_entry_rescaling_on_the_complete_pyramid_has_the_flown_entries() {
    let f = Formation::complete("pyramid", PYRAMID.to_vec()).unwrap();
    let d = run(&f, &opts(Normalisation::MaxEntry, Method::Split));
    assert!((d.matrix.amax() - 1.0).abs() < 1e-12);
    assert!(
        (d.report.lambda_min() - 1.25).abs() < 1e-8,
        "{}",
        d.report.lambda_min()
    );
    assert_eq!(d.gains.normalisation, "max-entry");
    assert!((d.gains.k_d - 0.2 * 1.25).abs() < 1e-8);

    // Reference notes §3.4 numbers agents 1..5; here they are 0..4.
    let nb = |i: usize, j: u32| {
        let g = d.gains.agents[i].neighbors.iter().find(|g| g.id == j).unwrap();
        [g.a, g.b, g.c]
    };
    let close = |got: [f64; 3], want: [f64; 3], what: &str| {
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < 1e-8,
                "{what}: got {got:?}, want {want:?}"
            );
        }
    };
    for i in 0..4 {
        let next = ((i + 1) % 4) as u32;
        let prev = ((i + 3) % 4) as u32;
        let opp = ((i + 2) % 4) as u32;
        close(nb(i, next), [0.25, -0.3125, 0.3125], "base to next base");
        close(nb(i, prev), [0.25, 0.3125, 0.3125], "base to previous base");
        close(nb(i, opp), [-0.0625, 0.0, 0.3125], "base to opposite base");
        close(nb(i, 4), [0.25, 0.0, 0.0], "base to apex");
        close(nb(4, i as u32), [0.25, 0.0, 0.0], "apex to base");
        let m = &d.matrix;
        close(
            [
                m[(3 * i, 3 * i)],
                m[(3 * i + 1, 3 * i)],
                m[(3 * i + 2, 3 * i + 2)],
            ],
            [-0.6875, 0.0, -0.9375],
            "base diagonal",
        );
    }
    let m = &d.matrix;
    assert!(
        (m[(12, 12)] + 1.0).abs() < 1e-8 && m[(14, 14)].abs() < 1e-8,
        "apex diagonal"
    );
    // distance and dz are the desired ones
    let g = d.gains.agents[0].neighbors.iter().find(|g| g.id == 4).unwrap();
    assert!((g.distance - 1.5f64.sqrt()).abs() < 1e-12 && (g.dz - 1.0).abs() < 1e-12);
}

fn rejected(f: &Formation, needle: &str) -> DesignError {
    let e = design(f, &DesignOptions::default()).expect_err(&f.name);
    let shown = e.to_string();
    eprintln!("{}: {shown}", f.name);
    assert!(!shown.contains('\n'), "one line: {shown}");
    assert!(shown.contains(needle), "{shown} should mention {needle}");
    e
}

#[test]
fn rejections_say_why() {
    let mut rng = Lcg(99);
    let path = Formation::new("path", rng.points(5), &edges(&[(0, 1), (1, 2), (2, 3), (3, 4)])).unwrap();
    let e = rejected(&path, "agent 0 has 1 neighbour");
    assert_eq!(e, DesignError::LowDegree { agent: 0, degree: 1 });

    let octa_f = octahedron_skeleton();
    assert_eq!(octa_f.edges.len(), 12, "all pairs except the 3 antipodal ones");
    let e = rejected(&octa_f, "no stabilising gain");
    assert!(matches!(e, DesignError::NoStabilisingGain { .. }));
    // the monolithic path agrees
    let e = design(&octa_f, &opts(Normalisation::Trace, Method::Monolithic)).unwrap_err();
    assert!(matches!(e, DesignError::NoStabilisingGain { .. }), "{e}");

    let disc = Formation::new(
        "disconnected",
        PYRAMID.to_vec(),
        &edges(&[(0, 1), (1, 2), (0, 2), (3, 4)]),
    )
    .unwrap();
    let e = rejected(&disc, "disconnected");
    assert_eq!(
        e,
        DesignError::Disconnected {
            unreachable: 3,
            from: 0
        }
    );

    let line = Formation::complete(
        "line",
        (0..4)
            .map(|k| [k as f64, 0.5 * k as f64, 0.2 * k as f64])
            .collect(),
    )
    .unwrap();
    let e = rejected(&line, "one line");
    assert_eq!(e, DesignError::Collinear);

    let vertical = Formation::complete("vertical", (0..4).map(|k| [1.0, 2.0, k as f64]).collect()).unwrap();
    rejected(&vertical, "(x, y)");

    let mut bad = pyramid_wheel();
    bad.points[2][1] = f64::NAN;
    rejected(&bad, "non-finite");
    let mut bad = pyramid_wheel();
    bad.edges.push((1, 7));
    rejected(&bad, "invalid");
    let bad_opts = DesignOptions {
        scale_gain: -1.0,
        ..DesignOptions::default()
    };
    let e = design(&pyramid_wheel(), &bad_opts).unwrap_err().to_string();
    assert!(e.contains("scale_gain"), "{e}");
}

/// Each agent's control from its own gains-file row: u_i = sum_j A_ij (q_j - q_i), with
/// A_ij = [[a, -b, 0], [b, a, 0], [0, 0, c]]. Stacked, this is Ar q (Ar_ii = -sum_j Ar_ij).
fn local_control(gains: &skein_config::GainsFile, q: &DMatrix<f64>) -> DMatrix<f64> {
    let mut u = DMatrix::zeros(q.nrows(), 1);
    for agent in &gains.agents {
        let i = agent.id as usize;
        for nb in &agent.neighbors {
            let j = nb.id as usize;
            let rel: Vec<f64> = (0..3).map(|k| q[3 * j + k] - q[3 * i + k]).collect();
            u[3 * i] += nb.a * rel[0] - nb.b * rel[1];
            u[3 * i + 1] += nb.b * rel[0] + nb.a * rel[1];
            u[3 * i + 2] += nb.c * rel[2];
        }
    }
    u
}

/// q' = u(q) from a perturbed start, using only the agents' rows of the gains file: the
/// part of q outside range(N) decays at rate lambda_min, so the agents reach the formation
/// up to the allowed motions (translation, z rotation, xy and z scale).
#[test]
fn designed_gains_stabilise() {
    for (f, planar) in [(pyramid_wheel(), false), (hexagon_ring2(), true)] {
        let d = run(&f, &DesignOptions::default());
        let n = f.points.len();
        let p = projector(&kernel(&f.points, planar));
        let off = |q: &DMatrix<f64>| (q - &p * q).norm();
        let mut rng = Lcg(5);
        let mut q = DMatrix::from_fn(3 * n, 1, |r, _| f.points[r / 3][r % 3] + 0.5 * rng.next());
        let u0 = local_control(&d.gains, &q);
        assert!(
            (&u0 - &d.matrix * &q).amax() < 1e-12,
            "gains file rows reproduce Ar q"
        );
        let e0 = off(&q);
        let (dt, t_end) = (0.01, 10.0);
        for _ in 0..(t_end / dt) as usize {
            q += dt * local_control(&d.gains, &q);
        }
        let e1 = off(&q);
        let bound = e0 * (-0.99 * d.report.lambda_min() * t_end).exp();
        eprintln!(
            "{}: distance to the kernel {e0:.3} -> {e1:.2e} (bound {bound:.2e})",
            f.name
        );
        assert!(e1 <= bound, "{}: error {e0} -> {e1}, bound {bound}", f.name);
        assert!(e1 < 1e-3 * e0);
    }
}

fn ipm() -> DesignOptions {
    opts(Normalisation::Trace, Method::Ipm)
}

#[test]
fn ipm_reaches_the_known_optima() {
    for (f, want) in [(pyramid_wheel(), 0.8653846), (hexagon_ring2(), 0.9285714)] {
        let d = run(&f, &ipm());
        assert_eq!(d.report.method, Method::Ipm);
        let got = d.report.lambda_min();
        assert!(
            ((got - want) / want).abs() < 1e-6,
            "{}: lambda_min {got}, want {want}",
            f.name
        );
        // and against Clarabel's split to 1e-7 relative (the reference's own digits)
        let s = run(&f, &opts(Normalisation::Trace, Method::Split))
            .report
            .lambda_min();
        assert!(((got - s) / s).abs() < 1e-7, "{}: ipm {got} vs split {s}", f.name);
    }
    let mut rng = Lcg(11);
    for f in [
        Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(),
        Formation::complete("rand9", rng.points(9)).unwrap(),
        Formation::complete("hexagon", hexagon()).unwrap(),
    ] {
        let d = run(&f, &ipm());
        let got = d.report.lambda_min();
        assert!(
            (got - 1.0).abs() < 1e-9,
            "{}: complete graph lambda {got}",
            f.name
        );
    }
}

/// Random 3D formations with sparse k-nearest-neighbour graphs: the interior-point solver
/// against Clarabel's split on the same problem.
#[test]
fn ipm_agrees_with_clarabel_on_random_sparse_formations() {
    let mut rng = Lcg(31);
    for (n, k) in [(10, 4), (14, 5), (18, 4), (24, 6)] {
        let f = Formation::knn(&format!("rand{n}-knn{k}"), rng.points(n), k).unwrap();
        let s = match design(&f, &opts(Normalisation::Trace, Method::Split)) {
            Ok(d) => d.report.lambda_min(),
            Err(e) => panic!("{}: split: {e}", f.name),
        };
        let i = run(&f, &ipm()).report.lambda_min();
        eprintln!("{}: split {s:.9}, ipm {i:.9}", f.name);
        assert!(
            s < 1.0 - 1e-3,
            "{}: want a genuinely sparse case, got {s}",
            f.name
        );
        assert!(((i - s) / s).abs() < 1e-6, "{}: ipm {i} vs split {s}", f.name);
    }
}

#[test]
fn auto_picks_the_solver_by_size() {
    let mut rng = Lcg(3);
    let small = Formation::knn("small", rng.points(8), 4).unwrap();
    let large = Formation::knn("large", rng.points(skein_designer::AUTO_IPM_FROM), 4).unwrap();
    assert_eq!(
        design(&small, &DesignOptions::default()).unwrap().report.method,
        Method::Split
    );
    assert_eq!(
        design(&large, &DesignOptions::default()).unwrap().report.method,
        Method::Ipm
    );
}

/// A_G = -(Ar restricted to G's edges, diagonal blocks recomputed), checked from scratch.
fn subgraph_lambda(ar: &DMatrix<f64>, f: &Formation, planar: bool, keep: &[(usize, usize)]) -> f64 {
    let n = f.points.len();
    let mut a = DMatrix::<f64>::zeros(3 * n, 3 * n);
    for &(i, j) in keep {
        for (p, q) in [(i, j), (j, i)] {
            for r in 0..3 {
                for c in 0..3 {
                    let v = -ar[(3 * p + r, 3 * q + c)];
                    a[(3 * p + r, 3 * q + c)] = v;
                    a[(3 * p + r, 3 * p + c)] -= v;
                }
            }
        }
    }
    let proj = projector(&kernel(&f.points, planar));
    let q = {
        // orthonormal basis of range(I - P)
        let eig = (DMatrix::identity(3 * n, 3 * n) - &proj).symmetric_eigen();
        let cols: Vec<usize> = (0..3 * n).filter(|&k| eig.eigenvalues[k] > 0.5).collect();
        DMatrix::from_fn(3 * n, cols.len(), |r, c| eig.eigenvectors[(r, cols[c])])
    };
    // A_G is not symmetric once an edge is missing (the diagonal keeps -sum b); the rate of
    // d/dt |q|^2 is set by its symmetric part.
    let s = q.transpose() * a * &q;
    (0.5 * (&s + s.transpose())).symmetric_eigenvalues().min()
}

#[test]
fn switching_gains_are_stable_on_every_graph_of_the_set() {
    let mut rng = Lcg(77);
    for f in [
        Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(),
        Formation::knn("rand9-knn5", rng.points(9), 5).unwrap(),
    ] {
        let o = DesignOptions {
            switching: Switching::SingleEdgeDropout,
            ..DesignOptions::default()
        };
        let d = run(&f, &o);
        let plain = run(&f, &DesignOptions::default()).report.lambda_min();
        assert_eq!(d.report.method, Method::Ipm);
        assert_eq!(d.report.switching.len(), f.edges.len());
        // The common rate over the base graph and every dropout graph.
        let t = d.report.solver_lambda;
        assert!(d.report.lambda_min() >= t * (1.0 - 1e-9));
        // One gain set for more graphs can only cost rate.
        assert!(t <= plain * (1.0 + 1e-6), "{}: {t} > {plain}", f.name);
        let mut worst = f64::INFINITY;
        for (drop, check) in f.edges.iter().zip(&d.report.switching) {
            let keep: Vec<(usize, usize)> = f.edges.iter().filter(|e| *e != drop).cloned().collect();
            let lam = subgraph_lambda(&d.matrix, &f, false, &keep);
            eprintln!("{} without {drop:?}: lambda_min(Q^T A_G Q) = {lam:.6}", f.name);
            assert!(lam > 1e-3 * t, "{} without {drop:?}: lambda {lam}", f.name);
            assert!(
                ((lam - check.lambda_min) / lam).abs() < 1e-7,
                "report {}",
                check.lambda_min
            );
            worst = worst.min(lam);
        }
        // The common rate t is attained on the base graph or on one of the dropouts.
        let base = subgraph_lambda(&d.matrix, &f, false, &f.edges);
        assert!(
            (base.min(worst) - t).abs() < 1e-6 * t,
            "{}: min {} vs t {t}",
            f.name,
            base.min(worst)
        );
    }
}

#[test]
fn more_rejections_say_why() {
    // Fields are public, so the designer re-checks what Formation::new guarantees.
    let mut f = pyramid_wheel();
    f.points.truncate(2);
    f.edges = vec![(0, 1)];
    assert_eq!(
        design(&f, &DesignOptions::default()).unwrap_err(),
        DesignError::TooFewAgents(2)
    );
    let mut f = pyramid_wheel();
    f.points[3] = f.points[1];
    let e = rejected(&f, "coincide");
    assert_eq!(e, DesignError::Duplicate { i: 1, j: 3 });

    // A cycle: every agent has two neighbours, but no gain stabilises it (IPM path too).
    let mut rng = Lcg(4);
    let ring = Formation::new(
        "ring",
        rng.points(6),
        &edges(&[(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 5)]),
    )
    .unwrap();
    let e = match design(&ring, &ipm()) {
        Ok(d) => panic!("ring designed: {}", d.report),
        Err(e) => e,
    };
    // The IPM finds the kernel conditions and the trace row inconsistent (only the zero
    // gain meets them), before there is an optimum to report.
    assert!(matches!(e, DesignError::Infeasible { .. }), "{e}");
    assert!(e.to_string().contains("add edges"), "{e}");

    // Switching: a set member that loses an agent's second neighbour, and the wrong solver.
    let e = design(
        &ring_with_chords(),
        &DesignOptions {
            switching: Switching::SingleEdgeDropout,
            ..DesignOptions::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, DesignError::SwitchingGraph { .. }), "{e}");
    assert!(
        e.to_string().contains("without (0, 1)") && e.to_string().contains("1 neighbour"),
        "{e}"
    );
    let e = design(
        &Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(),
        &DesignOptions {
            switching: Switching::SingleEdgeDropout,
            method: Method::Split,
            ..DesignOptions::default()
        },
    )
    .unwrap_err();
    assert_eq!(e, DesignError::SwitchingNeedsIpm { method: "split" });
    for e in [e, DesignError::TooFewAgents(2)] {
        assert!(!e.to_string().contains('\n'));
    }
}

/// Agent 0 has exactly two neighbours (1 and 5); everyone else has more.
fn ring_with_chords() -> Formation {
    let mut rng = Lcg(8);
    let mut e = vec![[0, 1], [0, 5]];
    for i in 1..6 {
        for j in i + 1..6 {
            e.push([i, j]);
        }
    }
    Formation::new("ring-chords", rng.points(6), &e).unwrap()
}

fn octahedron_skeleton() -> Formation {
    let octa = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let mut sk = Vec::new();
    for i in 0..6 {
        for j in i + 1..6 {
            if !(j == i + 1 && i % 2 == 0) {
                sk.push([i, j]); // all pairs except the 3 antipodal ones
            }
        }
    }
    Formation::new("octahedron-skeleton", octa, &sk).unwrap()
}

/// The interior-point solver against every known optimum of the issue, and against
/// Clarabel's split on the same problems: complete graphs (lambda = 1 and the unique
/// optimum A = I - P_N), the pyramid wheel, the hexagon with 2-hop chords, and the
/// octahedron skeleton (no stabilising gain, rejected by both).
#[test]
fn ipm_and_split_agree_on_every_known_case() {
    let mut rng = Lcg(12);
    for (f, planar) in [
        (Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(), false),
        (Formation::complete("rand10", rng.points(10)).unwrap(), false),
        (Formation::complete("hexagon", hexagon()).unwrap(), true),
    ] {
        let n = f.points.len();
        let expected = -(DMatrix::identity(3 * n, 3 * n) - projector(&kernel(&f.points, planar)));
        for method in [Method::Ipm, Method::Split] {
            let d = run(&f, &opts(Normalisation::Trace, method));
            let diff = (&d.matrix - &expected).amax();
            let lam = d.report.lambda_min();
            eprintln!(
                "{} {method}: lambda {lam:.12}, max |Ar + (I - P_N)| = {diff:.1e}",
                f.name
            );
            assert!((lam - 1.0).abs() < 1e-9, "{} {method}: lambda {lam}", f.name);
            assert!(
                diff < 1e-6,
                "{} {method}: max |Ar + (I - P_N)| = {diff:e}",
                f.name
            );
        }
    }
    for (f, want) in [(pyramid_wheel(), 0.8653846), (hexagon_ring2(), 0.9285714)] {
        let i = run(&f, &ipm()).report.lambda_min();
        let s = run(&f, &opts(Normalisation::Trace, Method::Split))
            .report
            .lambda_min();
        eprintln!("{}: ipm {i:.10}, split {s:.10}, known {want}", f.name);
        assert!(((i - want) / want).abs() < 1e-6, "{}: ipm {i} vs {want}", f.name);
        assert!(((i - s) / s).abs() < 1e-6, "{}: ipm {i} vs split {s}", f.name);
    }
    let octa = octahedron_skeleton();
    for method in [Method::Ipm, Method::Split, Method::Monolithic] {
        match design(&octa, &opts(Normalisation::Trace, method)) {
            Ok(d) => panic!("octahedron skeleton designed with {method}: {}", d.report),
            Err(e) => {
                eprintln!("octahedron skeleton {method}: {e}");
                assert!(
                    matches!(e, DesignError::NoStabilisingGain { .. }),
                    "{method}: {e}"
                );
            }
        }
    }
}
