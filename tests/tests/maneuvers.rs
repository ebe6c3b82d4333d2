//! Maneuvers without inter-agent communication (`[[maneuvers]]`, docs/MANEUVERS.md):
//! - five vehicles fly the pyramid, a line, a pentagon and the pyramid again, and six fly an
//!   octahedron then a triangular prism listed so that they must swap sides; each as real
//!   processes over a real Zenoh router in lock-step, every phase converging with no
//!   collision, and bit-identical to the in-process mode;
//! - the pyramid moved 2 m, turned 90 degrees, grown by half and moved back (in-process: the
//!   same code, and fast) follows the commanded path and ends where it was commanded.

use std::path::{Path, PathBuf};
use std::time::Duration;

use skein_tests::*;

fn example(name: &str) -> PathBuf {
    root().join("examples/maneuvers").join(name)
}

/// Fly `scenario` as processes and in-process with the same gains; the process run's
/// summary, after checking the two agree bit for bit.
fn both_ways(name: &str, scenario: &Path) -> serde_json::Value {
    let _g = heavy();
    let dir = scratch(name);
    let (a, b) = fly_both_ways(scenario, &dir, &["--expect-success"], Duration::from_secs(600));
    for k in [
        "final_positions",
        "landed_positions",
        "steps",
        "maneuvers",
        "collisions",
        "converged",
    ] {
        assert_eq!(a[k], b[k], "{k} differs between processes and in-process");
    }
    assert!(dir.join("processes/maneuvers.csv").exists() && dir.join("in-process/maneuvers.csv").exists());
    a
}

/// Every maneuver ran and the formation settled after it; no collision, no ground contact.
fn every_phase_settled(s: &serde_json::Value, kinds: &[&str]) {
    assert_eq!(s["success"], true, "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["ground_contacts"], 0, "{s:#}");
    let m = s["maneuvers"].as_array().unwrap();
    assert_eq!(m.len(), kinds.len(), "{s:#}");
    for (r, kind) in m.iter().zip(kinds) {
        assert_eq!(r["kind"], *kind, "{s:#}");
        assert!(r["started_s"].is_number(), "{kind} never started: {s:#}");
        assert!(r["settle_s"].is_number(), "{kind} never settled: {s:#}");
    }
}

#[test]
fn pyramid_line_pentagon_pyramid_as_processes() {
    let s = both_ways("maneuver-reshape", &example("reshape.toml"));
    every_phase_settled(&s, &["reshape", "reshape", "reshape"]);
    // Each reshape starts only after the previous shape converged (`after = "converged"`).
    let m = s["maneuvers"].as_array().unwrap();
    for w in m.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let settled = a["started_s"].as_f64().unwrap() + a["settle_s"].as_f64().unwrap();
        assert!(b["started_s"].as_f64().unwrap() >= settled - 1e-9, "{s:#}");
    }
}

#[test]
fn octahedron_to_a_prism_with_swapped_sides_as_processes() {
    let s = both_ways("maneuver-swap", &example("swap.toml"));
    every_phase_settled(&s, &["reshape"]);
    // prism.toml sends the octahedron's top vehicle (4) to the lower triangle and
    // equator vehicles 1-3 to the upper one: they did pass each other.
    let p = s["final_positions"].as_array().unwrap();
    let z = |i: usize| p[i][2].as_f64().unwrap();
    for up in [1, 2, 3] {
        for down in [0, 4, 5] {
            assert!(z(up) > z(down) + 0.8, "agent {up} above agent {down}: {s:#}");
        }
    }
}

#[test]
fn a_moved_turned_and_scaled_pyramid_follows_the_command() {
    let _g = heavy();
    let dir = scratch("maneuver-move");
    let out = dir.join("run");
    skein_ok(
        &[
            "run",
            example("move.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--in-process",
            "--expect-success",
        ],
        Duration::from_secs(600),
    );
    let s = read_json(&out.join("summary.json"));
    every_phase_settled(&s, &["translate", "rotate", "scale", "translate"]);
    let m = s["maneuvers"].as_array().unwrap();
    for t in [&m[0], &m[3]] {
        // Two leaders with the goal's velocity: the centroid stays on the commanded path.
        assert!(t["path_p99"].as_f64().unwrap() < 0.05, "{t:#}");
    }
    // The formation grew by half: the pyramid's base diagonal (sqrt 2 m) is now 1.5 x.
    let p = s["final_positions"].as_array().unwrap();
    let d = |a: usize, b: usize| {
        let q = |i: usize, k: usize| p[i][k].as_f64().unwrap();
        ((q(a, 0) - q(b, 0)).powi(2) + (q(a, 1) - q(b, 1)).powi(2) + (q(a, 2) - q(b, 2)).powi(2)).sqrt()
    };
    let diag = d(0, 2);
    assert!((diag / (1.5 * 2f64.sqrt()) - 1.0).abs() < 0.02, "diagonal {diag}");

    // maneuvers.csv: the centroid went 2 m along +x and came back.
    let csv = std::fs::read_to_string(out.join("maneuvers.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(4).is_some_and(|v| !v.is_empty()))
        .map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect())
        .collect();
    let (x0, y0) = (rows[0][8], rows[0][9]);
    let max_dx = rows.iter().map(|r| r[8] - x0).fold(f64::NEG_INFINITY, f64::max);
    assert!((max_dx - 2.0).abs() < 0.05, "went {max_dx} m along x");
    let last = rows.last().unwrap();
    assert!(
        (last[8] - x0).abs() < 0.05 && (last[9] - y0).abs() < 0.05,
        "came back: {last:?}"
    );
}
