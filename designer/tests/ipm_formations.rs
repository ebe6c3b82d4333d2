//! The interior-point design (`Method::Ipm`: the xy and z SDPs in split form) against the
//! two references that do not share its code: the complete-graph closed form
//! (`complete_graph_gains`, no SDP at all) and the monolithic SDP on the full interleaved
//! matrix solved by Clarabel (`Method::Monolithic`).

use skein_config::{Formation, GainsFile};
use skein_designer::{
    complete_graph_gains, design, Design, DesignError, DesignOptions, Method, Normalisation,
};

const PYRAMID: [[f64; 3]; 5] = [
    [-0.5, 0.0, 0.0],
    [-0.5, -1.0, 0.0],
    [0.5, -1.0, 0.0],
    [0.5, 0.0, 0.0],
    [0.0, -0.5, 1.0],
];

/// Vertices 2k and 2k + 1 are antipodal.
const OCTAHEDRON: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
];

fn with(method: Method, normalisation: Normalisation) -> DesignOptions {
    DesignOptions {
        method,
        normalisation,
        ..DesignOptions::default()
    }
}

fn run(f: &Formation, o: &DesignOptions) -> Design {
    let d = design(f, o).unwrap_or_else(|e| panic!("{} {}: {e}", f.name, o.method));
    eprintln!("{}\n", d.report);
    d
}

/// The octahedron's 12 skeleton edges plus the antipodal pairs listed (pair k joins vertices
/// 2k and 2k + 1; pair 2 is the vertical one).
fn octahedron(antipodal: &[usize]) -> Formation {
    let mut e = Vec::new();
    for i in 0..6 {
        for j in i + 1..6 {
            let opposite = j == i + 1 && i % 2 == 0;
            if !opposite || antipodal.contains(&(i / 2)) {
                e.push([i, j]);
            }
        }
    }
    Formation::new(&format!("octahedron+{antipodal:?}"), OCTAHEDRON.to_vec(), &e).unwrap()
}

fn pyramid_wheel() -> Formation {
    let e = [[0, 1], [1, 2], [2, 3], [0, 3], [0, 4], [1, 4], [2, 4], [3, 4]];
    Formation::new("pyramid-wheel", PYRAMID.to_vec(), &e).unwrap()
}

/// Largest difference between two gains files' per-neighbour (a, b, c), same graph.
fn max_gain_difference(x: &GainsFile, y: &GainsFile) -> f64 {
    let mut worst = 0.0f64;
    assert_eq!(x.agents.len(), y.agents.len());
    for (ax, ay) in x.agents.iter().zip(&y.agents) {
        assert_eq!(ax.neighbors.len(), ay.neighbors.len());
        for (gx, gy) in ax.neighbors.iter().zip(&ay.neighbors) {
            assert_eq!(gx.id, gy.id);
            for (u, v) in [(gx.a, gy.a), (gx.b, gy.b), (gx.c, gy.c)] {
                worst = worst.max((u - v).abs());
            }
        }
    }
    worst
}

/// On a complete graph the optimum is unique, -(I - P_N), which `complete_graph_gains`
/// writes down without solving anything. The IPM must find the same gains, entry by entry,
/// in both normalisations (max-entry rescales both the same way), and lambda_min = 1 with
/// trace normalisation (all nonzero eigenvalues equal their mean, 1).
#[test]
fn complete_graphs_match_the_closed_form() {
    let hexagon: Vec<[f64; 3]> = (0..6)
        .map(|k| {
            let t = std::f64::consts::PI / 3.0 * k as f64;
            [t.cos(), t.sin(), 0.0]
        })
        .collect();
    for f in [
        Formation::complete("pyramid", PYRAMID.to_vec()).unwrap(),
        Formation::complete("octahedron", OCTAHEDRON.to_vec()).unwrap(),
        Formation::complete("hexagon (planar)", hexagon).unwrap(),
    ] {
        for normalisation in [Normalisation::Trace, Normalisation::MaxEntry] {
            let o = with(Method::Ipm, normalisation);
            let (closed, measured) = complete_graph_gains(&f, &o).unwrap();
            let d = run(&f, &o);
            let diff = max_gain_difference(&d.gains, &closed);
            assert!(
                diff < 1e-6,
                "{} {normalisation}: gains differ by {diff:e}",
                f.name
            );
            let (li, lc) = (d.report.lambda_min(), measured.lambda_min);
            assert!(
                (li - lc).abs() < 1e-6,
                "{} {normalisation}: lambda {li} vs {lc}",
                f.name
            );
            if normalisation == Normalisation::Trace {
                assert!((li - 1.0).abs() < 1e-6, "{}: lambda {li}", f.name);
            }
        }
    }
}

/// The split IPM and the monolithic Clarabel SDP are different formulations and different
/// solvers; on sparse graphs, where no closed form is known, they must still reach the same
/// optimum. The cases are genuinely sparse (lambda well below the complete graph's 1).
#[test]
fn split_ipm_and_monolithic_agree_on_small_formations() {
    for f in [pyramid_wheel(), octahedron(&[2]), octahedron(&[0, 2])] {
        let ipm = run(&f, &with(Method::Ipm, Normalisation::Trace));
        let mono = run(&f, &with(Method::Monolithic, Normalisation::Trace));
        let (li, lm) = (ipm.report.lambda_min(), mono.report.lambda_min());
        eprintln!("{}: ipm {li:.10}, monolithic {lm:.10}", f.name);
        assert!(li < 1.0 - 1e-3, "{}: not a sparse case (lambda {li})", f.name);
        assert!(
            ((li - lm) / lm).abs() < 1e-6,
            "{}: ipm {li} vs monolithic {lm}",
            f.name
        );
    }
}

/// Without the vertical diagonal (4, 5) no octahedron graph short of that edge admits a
/// stabilising gain (nothing can act on the z scale through the equator), whatever the
/// horizontal diagonals: both paths must say so, with an optimum of zero (to rounding), as a
/// property of the graph rather than a solver failure. The split IPM names the z block.
#[test]
fn octahedra_without_the_vertical_diagonal_are_refused_by_both_paths() {
    for f in [octahedron(&[]), octahedron(&[0]), octahedron(&[0, 1])] {
        for method in [Method::Ipm, Method::Monolithic] {
            let e = design(&f, &with(method, Normalisation::Trace)).expect_err("designed");
            eprintln!("{} {method}: {e}", f.name);
            match e {
                DesignError::NoStabilisingGain { lambda, limited_by } => {
                    assert!(lambda.abs() < 1e-9, "{} {method}: optimum {lambda}", f.name);
                    let want = if method == Method::Ipm { Some("z") } else { None };
                    assert_eq!(limited_by, want, "{} {method}", f.name);
                }
                other => panic!("{} {method}: {other:?}", f.name),
            }
            assert!(!e.is_solver_failure());
            assert!(e.to_string().contains("no stabilising gain"), "{e}");
        }
    }
}
