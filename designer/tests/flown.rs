//! The authors' flown gain design (`Normalisation::Flown`, FindGains3D_Ver1_0: maximise
//! lambda_min(Q^T A Q) with ||A||_2 <= 10, then Ar = -A / max|A_kl|) against the closed
//! form on complete graphs, the flown pyramid numbers, and `max-entry` on sparse graphs.

mod common;
use common::{hexagon, opts, run, PYRAMID};
use nalgebra::DMatrix;
use skein_config::Formation;
use skein_designer::{
    complete_graph_gains, design, Design, DesignError, DesignOptions, Method, Normalisation, Switching,
    FLOWN_NORM_BOUND,
};

/// examples/stacked/cube.toml
const CUBE: [[f64; 3]; 8] = [
    [0.5, 0.5, 0.0],
    [-0.5, 0.5, 0.0],
    [-0.5, -0.5, 0.0],
    [0.5, -0.5, 0.0],
    [0.5, 0.5, 1.0],
    [-0.5, 0.5, 1.0],
    [-0.5, -0.5, 1.0],
    [0.5, -0.5, 1.0],
];

/// examples/maneuvers/prism.toml
const PRISM: [[f64; 3]; 6] = [
    [-0.8, 0.0, -0.5],
    [-0.4, -0.6928, 0.5],
    [0.8, 0.0, 0.5],
    [-0.4, 0.6928, 0.5],
    [0.4, 0.6928, -0.5],
    [0.4, -0.6928, -0.5],
];

/// Orthogonal projector onto the design's kernel, from its own complete-graph closed form
/// in trace normalisation (tests/design.rs checks that one against the authors' N).
fn i_minus_p(f: &Formation) -> DMatrix<f64> {
    -run(f, &DesignOptions::default()).matrix
}

/// lambda_min / lambda_max of a design: invariant to scale, so the flown optimum
/// (lambda_min with ||A||_2 <= 10) is FLOWN_NORM_BOUND times the best ratio over all gains.
fn ratio(d: &Design) -> f64 {
    d.report.measured.lambda_min / d.report.measured.lambda_max
}

#[test]
fn flown_on_complete_graphs_is_the_closed_form() {
    let cases = [
        Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(),
        Formation::complete("cube", CUBE.to_vec()).unwrap(),
        Formation::complete("prism", PRISM.to_vec()).unwrap(),
        Formation::complete("hexagon", hexagon()).unwrap(),
    ];
    for f in cases {
        // A = 10 (I - P_N), then divided by its largest entry.
        let ip = i_minus_p(&f);
        let want = -&ip / ip.amax();
        for method in [Method::Auto, Method::Split, Method::Monolithic] {
            let d = run(&f, &opts(Normalisation::Flown, method));
            let diff = (&d.matrix - &want).amax();
            eprintln!("{} {method}: max |Ar - closed form| = {diff:.1e}", f.name);
            assert!(diff < 1e-7, "{} {method}: {diff:e}", f.name);
            // Before the max-entry step the optimum is 10 (I - P): all eigenvalues 10.
            let s = d.report.rescaled_by.expect("flown rescales");
            assert!(
                (s - FLOWN_NORM_BOUND * ip.amax()).abs() < 1e-6 * s,
                "{} {s}",
                f.name
            );
            assert_eq!(d.gains.normalisation, "flown");
        }
        let (g, _) = complete_graph_gains(&f, &opts(Normalisation::Flown, Method::Auto)).unwrap();
        let d = run(&f, &opts(Normalisation::Flown, Method::Split));
        assert!((g.lambda_min - d.gains.lambda_min).abs() < 1e-7);
        // ... and max-entry agrees with it here, on complete graphs only.
        let m = run(&f, &opts(Normalisation::MaxEntry, Method::Split));
        assert!((&m.matrix - &d.matrix).amax() < 1e-7, "{}", f.name);
    }
}

#[test]
fn flown_preset_on_the_pyramid_gives_kd_1_25_and_k_d_0_375() {
    let f = Formation::complete("pyramid", PYRAMID.to_vec()).unwrap();
    let d = run(&f, &DesignOptions::flown());
    assert_eq!(d.report.normalisation, Normalisation::Flown);
    assert!((d.matrix.amax() - 1.0).abs() < 1e-12);
    assert!(
        (d.report.lambda_min() - 1.25).abs() < 1e-7,
        "Kd = {}",
        d.report.lambda_min()
    );
    assert!((d.gains.k_d - 0.375).abs() < 1e-7, "k_d = {}", d.gains.k_d);
    assert_eq!(d.gains.normalisation, "flown");
    // The default scale gain with the same normalisation: 0.2 Kd.
    let d2 = run(&f, &opts(Normalisation::Flown, Method::Auto));
    assert!((d2.gains.k_d - 0.25).abs() < 1e-7);
}

/// Sparse graphs on the cube's points (examples/stacked/cube.toml) where the two designs
/// differ. (On others, e.g. the pyramid without its base diagonals or the prism with 3
/// nearest neighbours, both give the same gain: the trace optimum already has the best
/// lambda_min / lambda_max.)
fn sparse_cases() -> Vec<Formation> {
    vec![
        Formation::knn("cube-knn2", CUBE.to_vec(), 2).unwrap(),
        Formation::knn("cube-knn4", CUBE.to_vec(), 4).unwrap(),
    ]
}

#[test]
fn flown_differs_from_max_entry_on_sparse_graphs_and_is_optimal() {
    for f in sparse_cases() {
        let flown = run(&f, &opts(Normalisation::Flown, Method::Split));
        let mono = run(&f, &opts(Normalisation::Flown, Method::Monolithic));
        let me = run(&f, &opts(Normalisation::MaxEntry, Method::Split));
        // The flown optimum, as the SDP saw it (before the max-entry step).
        let s = flown.report.rescaled_by.unwrap();
        let t_flown = flown.report.measured.lambda_min * s;
        // The norm bound is active: the largest eigenvalue sits on it.
        let top = flown.report.measured.lambda_max * s;
        assert!(
            (top - FLOWN_NORM_BOUND).abs() < 1e-6,
            "{}: largest eigenvalue {top}",
            f.name
        );
        // The split is exact: the monolithic SDP (the authors' formulation as written,
        // one LMI on the 3n x 3n matrix) reaches the same optimum.
        let t_mono = mono.report.measured.lambda_min * mono.report.rescaled_by.unwrap();
        assert!(
            ((t_flown - t_mono) / t_mono).abs() < 1e-6,
            "{}: {t_flown} vs {t_mono}",
            f.name
        );
        // max-entry's gain (the trace optimum), scaled to the same norm bound, is feasible
        // for the flown SDP, so it cannot do better; on these graphs it does strictly worse.
        let t_me = FLOWN_NORM_BOUND * ratio(&me);
        eprintln!(
            "{}: flown lambda_min (||A|| <= 10) {t_flown:.6}, max-entry rescaled to ||A|| = 10 {t_me:.6}; \
             Kd flown {:.6}, max-entry {:.6}",
            f.name,
            flown.report.lambda_min(),
            me.report.lambda_min()
        );
        assert!(t_flown >= t_me * (1.0 - 1e-7), "{}: {t_flown} < {t_me}", f.name);
        assert!(t_flown > t_me * (1.0 + 1e-3), "{}: not a differing case", f.name);
        assert!((&flown.matrix - &me.matrix).amax() > 1e-3, "{}", f.name);
    }
}

#[test]
fn flown_needs_clarabel() {
    let f = Formation::complete("pyramid", PYRAMID.to_vec()).unwrap();
    let cases = [
        (opts(Normalisation::Flown, Method::Ipm), "method ipm"),
        (
            DesignOptions {
                switching: Switching::SingleEdgeDropout,
                ..DesignOptions::flown()
            },
            "a switching set",
        ),
        (
            DesignOptions {
                max_iterations: Some(5),
                ..DesignOptions::flown()
            },
            "a time or iteration limit",
        ),
    ];
    for (o, what) in cases {
        let e = design(&f, &o).unwrap_err();
        assert_eq!(e, DesignError::FlownNeedsClarabel { what });
        assert!(!e.is_solver_failure());
    }
}

#[test]
fn flown_parses_and_prints() {
    for (s, n) in [
        ("trace", Normalisation::Trace),
        ("max-entry", Normalisation::MaxEntry),
        ("flown", Normalisation::Flown),
    ] {
        assert_eq!(s.parse::<Normalisation>().unwrap(), n);
        assert_eq!(n.to_string(), s);
    }
    assert!("as-flown"
        .parse::<Normalisation>()
        .unwrap_err()
        .contains("\"flown\""));
}

#[test]
fn flown_refuses_graphs_that_cannot_work() {
    // The octahedron skeleton (12 edges): no stabilising gain in any normalisation.
    let pts = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let mut e = Vec::new();
    for i in 0..6 {
        for j in i + 1..6 {
            if i / 2 != j / 2 {
                e.push([i, j]);
            }
        }
    }
    let f = Formation::new("octahedron-skeleton", pts, &e).unwrap();
    let err = design(&f, &DesignOptions::flown()).unwrap_err();
    assert!(err.to_string().contains("no stabilising gain"), "{err}");
}
