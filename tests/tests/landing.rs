//! Landing without touching: formations with one vehicle right over another (an
//! octahedron's top over its bottom, a two-layer cube) converge and land with no collision,
//! as real processes over a real Zenoh router in lock-step. The ordered landing
//! (`mission.landing = "ordered"`, the default) brings the lower vehicle down first and
//! the upper one to a spot beside it. The same scenario landed the old way (`"straight"`,
//! in-process for speed) collides, so these formations do test what they claim to.

mod support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use skein_protocol::{vehicle_flags, Phase};
use skein_tests::*;
use support::*;

const LIMIT: Duration = Duration::from_secs(240);
/// The landing clearance these scenarios get: the avoidance cylinder's default radius.
const GAP_M: f64 = 0.45;

/// `examples/stacked/<scenario>` and its formation in a scratch dir, with `extra` appended.
fn stacked(name: &str, scenario: &str, formation: &str, extra: &str) -> PathBuf {
    let dir = scratch(name);
    let src = root().join("examples/stacked");
    std::fs::copy(src.join(formation), dir.join(formation)).unwrap();
    let text = std::fs::read_to_string(src.join(scenario)).unwrap();
    let p = dir.join("scenario.toml");
    std::fs::write(&p, format!("{text}\n{extra}")).unwrap();
    p
}

fn xy_dist(a: &serde_json::Value, b: &serde_json::Value) -> f64 {
    let f = |v: &serde_json::Value, k: usize| v[k].as_f64().unwrap();
    (f(a, 0) - f(b, 0)).hypot(f(a, 1) - f(b, 1))
}

/// Pairs of vehicles stacked in the converged formation: centres less than `GAP_M` apart
/// horizontally, (lower, upper).
fn stacked_pairs(s: &serde_json::Value) -> Vec<(usize, usize)> {
    let p = s["final_positions"].as_array().unwrap();
    let mut out = Vec::new();
    for a in 0..p.len() {
        for b in 0..p.len() {
            let (za, zb) = (p[a][2].as_f64().unwrap(), p[b][2].as_f64().unwrap());
            if a != b && za < zb && xy_dist(&p[a], &p[b]) < GAP_M {
                out.push((a, b));
            }
        }
    }
    out
}

/// Fly as processes and check the landing from the recorded ground truth.
fn lands_clear(name: &str, scenario: &str, formation: &str, min_pairs: usize) {
    let _g = heavy();
    let p = stacked(name, scenario, formation, "");
    let out = p.parent().unwrap().join("out");
    let m = Mission::start(&p, &out, name, &["--expect-success"]);
    let s = m.finish(LIMIT);
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["success"], true, "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["ground_contacts"], 0, "{s:#}");
    assert_eq!(s["landing"], "ordered", "{s:#}");
    assert_eq!(
        s["landing_forced"], 0,
        "nothing released with something in its way: {s:#}"
    );
    let pairs = stacked_pairs(&s);
    assert!(
        pairs.len() >= min_pairs,
        "the converged formation is stacked ({min_pairs}+ pairs): {pairs:?} {s:#}"
    );

    // On the ground, every vehicle is clear of every other by the landing gap.
    let landed = s["landed_positions"].as_array().unwrap();
    for a in 0..landed.len() {
        assert!(landed[a][2].as_f64().unwrap().abs() < 1e-6, "{a} is down: {s:#}");
        for b in 0..a {
            let d = xy_dist(&landed[a], &landed[b]);
            assert!(d >= GAP_M - 1e-6, "{a} and {b} landed {d:.3} m apart");
        }
    }

    // The upper vehicle of each stacked pair held its height until the lower one was down.
    let rec = Recorded::read(&out, name);
    let landing: Vec<_> = rec
        .states
        .iter()
        .filter(|w| matches!(w.phase, Phase::Landing | Phase::Done))
        .collect();
    assert!(
        landing.len() > 50,
        "the landing was recorded: {} states",
        landing.len()
    );
    for &(lo, hi) in &pairs {
        let z0 = landing[0].vehicles[hi].pos[2];
        let lower_down = landing
            .iter()
            .position(|w| w.vehicles[lo].flags & vehicle_flags::LANDED != 0)
            .expect("the lower vehicle landed");
        for w in &landing[..lower_down] {
            let z = w.vehicles[hi].pos[2];
            assert!(
                z > z0 - 1e-3,
                "vehicle {hi} (over {lo}) descended to {z:.3} m before {lo} was down (t = {} ns)",
                w.t_ns
            );
        }
    }
}

#[test]
fn an_octahedron_lands_bottom_first_with_no_collision() {
    lands_clear(
        "land-octahedron",
        "octahedron-lockstep.toml",
        "octahedron.toml",
        1,
    );
}

#[test]
fn a_two_layer_cube_lands_with_no_collision() {
    lands_clear("land-cube", "cube-lockstep.toml", "cube.toml", 4);
}

/// The same octahedron landed straight down (the old way) collides: the hazard is real.
#[test]
fn straight_landing_of_the_octahedron_collides() {
    let p = stacked("land-straight", "octahedron-lockstep.toml", "octahedron.toml", "");
    let text = std::fs::read_to_string(&p).unwrap().replace(
        "hold_converged_s = 3.0",
        "hold_converged_s = 3.0\nlanding = \"straight\"",
    );
    std::fs::write(&p, text).unwrap();
    let out: &Path = &p.parent().unwrap().join("out");
    let o = skein(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--in-process",
        ],
        LIMIT,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["landing"], "straight", "{s:#}");
    assert!(s["collisions"].as_u64().unwrap() >= 1, "{s:#}");
    assert_eq!(s["success"], false, "a collision is no success: {s:#}");
}
