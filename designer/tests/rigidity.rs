//! The universal-rigidity report (`skein_designer::rigidity`): Connelly's sufficient
//! condition, a PSD equilibrium stress of rank n - d - 1 and edge directions not on a conic
//! at infinity, on frameworks whose answer is known by hand.

use std::time::Instant;

mod common;
use common::{Lcg, PYRAMID};
use skein_config::Formation;
use skein_designer::rigidity::{check_formation, Verdict, MAX_AGENTS};
use skein_designer::{design, DesignOptions};

const CERTIFIED: &str =
    "universally rigid (certified: PSD stress of rank n-d-1, edge directions not on a conic)";

fn report(f: &Formation) -> skein_designer::Rigidity {
    let r = check_formation(f).unwrap_or_else(|e| panic!("{}: {e}", f.name));
    eprintln!(
        "{} (n = {}, |E| = {}, d = {}): {r} [stress lambda {:?}, on conic {:?}, {:.3} s]",
        f.name,
        f.n(),
        f.edges.len(),
        r.dim,
        r.stress_lambda,
        r.on_conic,
        r.time
    );
    r
}

/// A trilateration graph in 3D: K4 on the first four points, then every point joined to
/// four earlier ones. In general position such frameworks are universally rigid (Zhu, So and
/// Ye 2010), and generic universally rigid frameworks have a PSD stress of rank n - d - 1
/// (Gortler and Thurston 2014): the SDP must find it.
fn trilateration(name: &str, points: Vec<[f64; 3]>) -> Formation {
    let mut e = Vec::new();
    for i in 0..4 {
        for j in i + 1..4 {
            e.push([i, j]);
        }
    }
    for i in 4..points.len() {
        for k in 1..=4 {
            e.push([i - k, i]);
        }
    }
    Formation::new(name, points, &e).unwrap()
}

#[test]
fn the_complete_pyramid_is_certified_and_the_design_reports_it() {
    let f = Formation::complete("pyramid", PYRAMID.to_vec()).unwrap();
    let d = design(&f, &DesignOptions::default()).unwrap();
    assert!(d.report.rigidity.is_certified(), "{}", d.report.rigidity);
    let rec = d
        .gains
        .rigidity
        .as_ref()
        .expect("the gains file carries the report");
    assert_eq!(rec.verdict, "certified");
    assert!(
        rec.summary.starts_with("universally rigid (certified"),
        "{}",
        rec.summary
    );
    assert!(d.report.to_string().contains("rigidity: universally rigid"));
}

#[test]
fn trilateration_graphs_are_certified_by_the_stress_sdp() {
    let mut rng = Lcg(11);
    for n in [6, 8, 12, 20] {
        let f = trilateration(&format!("trilateration{n}"), rng.points(n));
        assert!(f.edges.len() < n * (n - 1) / 2, "sparse");
        let r = report(&f);
        assert_eq!(r.to_string(), CERTIFIED, "{}", f.name);
        assert_eq!(r.on_conic, Some(false));
        // The band graph's stress gets small as n grows (0.95 at n = 6, 3e-4 at n = 20),
        // still well above the 1e-6 threshold.
        assert!(r.stress_lambda.unwrap() > 1e-5, "{}", f.name);
        assert_eq!(r.dim, 3);
    }
}

#[test]
fn sparse_pyramid_is_not_certified_but_still_designs() {
    // The pyramid "wheel" (8 edges): fewer than the 3n - 6 = 9 any rigid 5-point framework
    // in 3D needs, so it flexes, and no stress exists. Skein's SDP still finds a
    // stabilising gain for it (lambda_min 0.8653846, tests/design.rs).
    let f = Formation::new(
        "pyramid-sparse",
        PYRAMID.to_vec(),
        &[[0, 1], [1, 2], [2, 3], [3, 0], [4, 0], [4, 1], [4, 2], [4, 3]],
    )
    .unwrap();
    let r = report(&f);
    assert!(matches!(r.verdict, Verdict::NotCertified { .. }), "{r}");
    let d = design(&f, &DesignOptions::default()).unwrap();
    assert!(d.report.lambda_min() > 0.8);
    assert_eq!(d.gains.rigidity.unwrap().verdict, "not certified");
}

#[test]
fn rigid_but_not_universally_rigid_is_not_certified() {
    // K5 minus an edge on generic points in 3D: 9 = 3n - 6 edges, infinitesimally rigid,
    // but with no self-stress, so not globally (hence not universally) rigid.
    let mut rng = Lcg(5);
    let pts = rng.points(5);
    let mut e = Vec::new();
    for i in 0..5 {
        for j in i + 1..5 {
            if (i, j) != (0, 1) {
                e.push([i, j]);
            }
        }
    }
    let f = Formation::new("k5-minus-edge", pts, &e).unwrap();
    let r = report(&f);
    match &r.verdict {
        Verdict::NotCertified { reason } => assert!(reason.contains("stress"), "{reason}"),
        v => panic!("{v}"),
    }
}

#[test]
fn a_cycle_is_not_certified() {
    // A 6-cycle with 2-hop chords in 3D: 12 edges = 3n - 6, and each agent has degree 4;
    // random points give no stress.
    let mut rng = Lcg(3);
    let mut e = Vec::new();
    for i in 0..6 {
        e.push([i, (i + 1) % 6]);
        e.push([i, (i + 2) % 6]);
    }
    let f = Formation::new("ring2", rng.points(6), &e).unwrap();
    let r = report(&f);
    assert!(!r.is_certified(), "{r}");
}

/// Three collinear triples through one centre, along x, y and z: each triple carries a
/// stress (+1 on the halves, -1/2 on the whole), PSD of rank 1, so together rank 3 =
/// n - d - 1. But every edge direction is a coordinate axis, on the conic xy = 0 at
/// infinity, and the framework flexes (each bar turns about the centre). Also in the
/// plane with two triples.
#[test]
fn edge_directions_on_a_conic_are_caught() {
    let mut pts = vec![[0.0, 0.0, 0.0]];
    let mut e = Vec::new();
    for axis in 0..3 {
        let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
        a[axis] = 1.0;
        b[axis] = -1.0;
        let (ia, ib) = (pts.len(), pts.len() + 1);
        pts.push(a);
        pts.push(b);
        e.extend([[0, ia], [0, ib], [ia, ib]]);
    }
    let cross3 = Formation::new("cross3d", pts.clone(), &e).unwrap();
    let planar: Vec<[f64; 3]> = pts[..5].to_vec();
    let cross2 = Formation::new("cross2d", planar, &e[..6]).unwrap();
    for (f, dim) in [(cross3, 3), (cross2, 2)] {
        let r = report(&f);
        assert_eq!(r.dim, dim);
        assert_eq!(r.on_conic, Some(true), "{}", f.name);
        assert!(r.stress_lambda.unwrap() > 1e-3, "{}: the stress exists", f.name);
        match &r.verdict {
            Verdict::NotCertified { reason } => assert!(reason.contains("conic"), "{reason}"),
            v => panic!("{}: {v}", f.name),
        }
    }
}

#[test]
fn planar_formations_are_checked_in_the_plane() {
    // The complete hexagon, raised to z = 0.5: d = 2.
    let hex: Vec<[f64; 3]> = (0..6)
        .map(|k| {
            let t = std::f64::consts::PI / 3.0 * k as f64;
            [t.cos(), t.sin(), 0.5]
        })
        .collect();
    let r = report(&Formation::complete("hexagon", hex.clone()).unwrap());
    assert!(r.is_certified());
    // A 2D trilateration graph: a triangle, then each point joined to three earlier ones.
    let pts = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.1, 0.0],
        [0.2, 1.0, 0.0],
        [1.1, 1.2, 0.0],
        [0.6, 0.4, 0.0],
    ];
    let e = [
        [0, 1],
        [0, 2],
        [1, 2],
        [0, 3],
        [1, 3],
        [2, 3],
        [0, 4],
        [1, 4],
        [3, 4],
    ];
    let r = report(&Formation::new("planar-lateration", pts, &e).unwrap());
    assert_eq!(r.dim, 2);
    assert_eq!(r.to_string(), CERTIFIED);
}

#[test]
fn large_formations_are_not_checked() {
    let mut rng = Lcg(8);
    let n = MAX_AGENTS + 1;
    let f = Formation::knn("big", rng.points(n), 6).unwrap();
    let start = Instant::now();
    let r = report(&f);
    assert!(start.elapsed().as_secs_f64() < 0.5);
    match &r.verdict {
        Verdict::NotChecked { reason } => assert!(reason.starts_with("n too large"), "{reason}"),
        v => panic!("{v}"),
    }
}

/// The largest formation checked: a 3D trilateration graph with n = MAX_AGENTS, timed.
#[test]
fn the_largest_checked_size_is_certified() {
    let mut rng = Lcg(21);
    let f = trilateration("trilateration-max", rng.points(MAX_AGENTS));
    let r = report(&f);
    assert_eq!(r.to_string(), CERTIFIED);
    eprintln!("rigidity check at n = {MAX_AGENTS}: {:.3} s", r.time);
}
