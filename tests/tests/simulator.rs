//! The simulator as a whole, through `skein run` (real processes, lock-step): the pyramid
//! through the fake Vicon with quadrotor dynamics and body-frame sensing, determinism for
//! every vehicle model and under every mocap fault.

use std::path::{Path, PathBuf};
use std::time::Duration;

use skein_tests::*;

fn run(scenario: &Path, out: &Path) -> serde_json::Value {
    let o = skein(
        &["run", scenario.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Duration::from_secs(240),
    );
    assert!(
        o.status.success(),
        "skein run failed\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    read_json(&out.join("summary.json"))
}

/// `examples/pyramid/lockstep.toml` in a scratch dir, with `edits` (find, replace) applied
/// and `extra` appended.
fn variant(name: &str, base: &str, edits: &[(&str, &str)], extra: &str) -> PathBuf {
    let dir = scratch(name);
    std::fs::copy(
        root().join("examples/pyramid/pyramid.toml"),
        dir.join("pyramid.toml"),
    )
    .unwrap();
    let mut text = std::fs::read_to_string(root().join("examples/pyramid").join(base)).unwrap();
    for (a, b) in edits {
        assert!(text.contains(a), "{base} has no {a:?}");
        text = text.replace(a, b);
    }
    text.push_str(extra);
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn twice(scenario: &Path) -> (serde_json::Value, serde_json::Value) {
    let dir = scenario.parent().unwrap();
    let a = run(scenario, &dir.join("a"));
    let b = run(scenario, &dir.join("b"));
    assert_eq!(
        a["final_positions"], b["final_positions"],
        "same seed, same result, bit for bit"
    );
    assert_eq!(a["steps"], b["steps"]);
    assert_eq!(a["sensing_service"], b["sensing_service"]);
    assert_eq!(a["mocap"], b["mocap"]);
    (a, b)
}

fn assert_clean(s: &serde_json::Value) {
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["ground_contacts"], 0, "{s:#}");
    assert_eq!(s["late_steps"], 0, "lock-step never gave up on anyone: {s:#}");
}

#[test]
fn pyramid_through_the_fake_vicon_with_quadrotors_in_body_frames() {
    let _g = heavy();
    // examples/pyramid/vicon.toml: quadrotor model, source = "vicon", frame = "body",
    // 100 Hz mocap with 0.5 mm / 0.1 degree noise, 4 ms latency + 1 ms jitter.
    let sc = variant("sim-vicon", "vicon.toml", &[], "");
    let (s, _) = twice(&sc);
    assert_clean(&s);
    assert_eq!(s["model"], "quadrotor");
    let tilt = s["max_tilt_deg"].as_f64().unwrap();
    assert!(tilt > 2.0, "vehicles tilt when they accelerate: {tilt}");
    let svc = &s["sensing_service"];
    assert!(svc["measurements"].as_u64().unwrap() > 1000, "{svc}");
    assert_eq!(
        svc["frames"], s["mocap"]["frames_published"],
        "every frame arrived"
    );
    assert_eq!(svc["outliers"], 0, "0.5 mm noise is not an outlier");
    let dir = sc.parent().unwrap().join("a");
    assert!(
        dir.join("sensing.log").is_file(),
        "the sensing service ran as its own process"
    );
}

#[test]
fn every_vehicle_model_is_deterministic_in_lockstep() {
    let _g = heavy();
    // First-order, with sensing latency, a lower sensing rate, dropout and a range limit.
    let fo = variant(
        "sim-det-first-order",
        "lockstep.toml",
        &[("model = \"kinematic\"", "model = \"first-order\"")],
        "",
    );
    let text = std::fs::read_to_string(&fo).unwrap().replace(
        "noise_std = 0.002",
        "noise_std = 0.002\nlatency_s = 0.04\nrate_hz = 25.0\ndropout = 0.02\nrange_m = 3.0",
    );
    std::fs::write(&fo, text).unwrap();
    let (s, _) = twice(&fo);
    assert_clean(&s);
    assert_eq!(s["model"], "first-order");
    // Quadrotor, body frame, with gusty wind and downwash.
    let q = variant(
        "sim-det-quadrotor",
        "lockstep.toml",
        &[
            ("model = \"kinematic\"", "model = \"quadrotor\""),
            ("yaw = \"random\"", "yaw = \"random\"\nframe = \"body\""),
        ],
        "\n[disturbance]\nwind = { mean = [0.3, 0.0, 0.0], gust_std = 0.2, gust_tau_s = 1.0 }\ndownwash = {}\n",
    );
    let (s, _) = twice(&q);
    assert_clean(&s);
    assert_eq!(s["model"], "quadrotor");
}

#[test]
fn every_mocap_fault_is_survived_and_repeats_exactly() {
    let _g = heavy();
    let sc = variant(
        "sim-mocap-faults",
        "vicon.toml",
        &[
            ("duration_s = 20.0", "duration_s = 25.0"),
            ("hold_converged_s = 2.0", ""),
            (
                "jitter_s = 0.001",
                "jitter_s = 0.001\ndrop_prob = 0.05\noutlier_prob = 0.01\n\
                 occlusion_rate_hz = 0.05\nocclusion_duration_s = 0.3\n\
                 occlusions = [{ agent = 2, start_s = 8.0, duration_s = 1.0 }]\n\
                 stalls = [{ start_s = 10.0, duration_s = 0.3 }]\n\
                 restarts = [{ start_s = 14.0, duration_s = 0.5 }]",
            ),
        ],
        "",
    );
    let (s, _) = twice(&sc);
    assert_clean(&s);
    let m = &s["mocap"];
    let svc = &s["sensing_service"];
    // What the fake Vicon did, the service saw.
    assert_eq!(m["restarts"], 1);
    assert_eq!(svc["restarts"], 1, "{svc}");
    let dropped = m["frames_dropped"].as_u64().unwrap();
    assert!(dropped > 20, "{m}");
    assert!(
        svc["frames_missed"].as_u64().unwrap() >= dropped,
        "drops and the stall show as gaps: {svc}"
    );
    assert!(svc["outliers"].as_u64().unwrap() > 0, "{svc}");
    assert!(
        svc["occluded"].as_u64().unwrap() >= 100,
        "agent 2 for a second, and more: {svc}"
    );
    assert!(svc["stale_agents"].as_u64().unwrap() > 0, "{svc}");
    assert!(svc["stale_neighbors"].as_u64().unwrap() > 0, "{svc}");
}
