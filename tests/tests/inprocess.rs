//! The in-process mode against the process mode: the same scenario and gains, flown once
//! as real processes over a real Zenoh router (`skein run`, lock-step) and once in one
//! process (`skein run --in-process`), must give bit-identical final positions and the
//! same summary. Three scenarios: kinematic with direct sensing and noise; quadrotors
//! through the fake Vicon and the sensing service with body-frame measurements; and
//! direct sensing with scripted sensing faults (loss and latency) that both modes carry
//! out inside the world.

use std::path::{Path, PathBuf};
use std::time::Duration;

use skein_tests::*;

/// `examples/pyramid/<base>` in a scratch dir, with `extra` appended.
fn scenario(name: &str, base: &str, extra: &str) -> PathBuf {
    let dir = scratch(name);
    std::fs::copy(
        root().join("examples/pyramid/pyramid.toml"),
        dir.join("pyramid.toml"),
    )
    .unwrap();
    let mut text = std::fs::read_to_string(root().join("examples/pyramid").join(base)).unwrap();
    text.push_str(extra);
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Fly `scenario` both ways; returns both summaries after comparing them.
fn both_ways(scenario: &Path) -> (serde_json::Value, serde_json::Value) {
    let _g = heavy();
    let (a, b) = fly_both_ways(
        scenario,
        scenario.parent().unwrap(),
        &[],
        Duration::from_secs(300),
    );
    // Everything but the wall time must agree; final positions to the last bit (JSON
    // prints f64 exactly, round-trippable).
    let obj = a.as_object().unwrap();
    assert!(obj.contains_key("final_positions"));
    for (k, v) in obj {
        if k == "wall_time_s" {
            continue;
        }
        assert_eq!(
            &b[k], v,
            "summary field {k} differs between the process and in-process modes"
        );
    }
    assert_eq!(
        b.as_object().unwrap().len(),
        obj.len(),
        "the summaries have different fields"
    );
    (a, b)
}

#[test]
fn kinematic_pyramid_is_bit_identical_in_process() {
    let (a, _) = both_ways(&scenario("inproc-kinematic", "lockstep.toml", ""));
    assert_eq!(a["converged"], true, "{a:#}");
    assert_eq!(a["model"], "kinematic");
}

#[test]
fn quadrotors_through_the_fake_vicon_are_bit_identical_in_process() {
    let (a, _) = both_ways(&scenario("inproc-vicon", "vicon.toml", ""));
    assert_eq!(a["model"], "quadrotor");
    assert!(
        a["sensing_service"]["measurements"].as_u64().unwrap() > 100,
        "{a:#}"
    );
    assert!(a["mocap"]["frames_published"].as_u64().unwrap() > 100, "{a:#}");
}

#[test]
fn scripted_sensing_faults_are_bit_identical_in_process() {
    let (a, _) = both_ways(&scenario(
        "inproc-faults",
        "lockstep.toml",
        "\n[[faults]]\nkind = \"drop_sensing\"\nprobability = 0.3\nagents = [1, 3]\nat_s = 4.0\nduration_s = 6.0\n\
         \n[[faults]]\nkind = \"delay_sensing\"\nlatency_s = 0.1\nat_s = 12.0\nduration_s = 3.0\n",
    ));
    assert_eq!(a["faults"].as_array().unwrap().len(), 2, "{a:#}");
    assert_eq!(a["converged"], true, "{a:#}");
}

#[test]
fn in_process_refuses_what_only_processes_can_do() {
    let p = scenario(
        "inproc-refuse",
        "lockstep.toml",
        "\n[[faults]]\nkind = \"restart_router\"\nat_s = 3.0\ndown_s = 1.0\n",
    );
    let out = p.parent().unwrap().join("out");
    let o = skein(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--in-process",
        ],
        Duration::from_secs(120),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("restart a router"), "{err}");
    assert!(err.lines().count() <= 2, "one clear line, not a backtrace: {err}");
}
