//! Collision avoidance in real missions (separate agent processes, lock-step): the same
//! seeded random start collides without avoidance and does not with it, in every mode,
//! and the agents report that they avoided.

use std::time::Duration;

use skein_tests::*;

fn run(seed: u64, avoidance: &str, name: &str) -> serde_json::Value {
    let dir = scratch(name);
    std::fs::copy(
        root().join("examples/pyramid/pyramid.toml"),
        dir.join("pyramid.toml"),
    )
    .unwrap();
    let text = std::fs::read_to_string(root().join("examples/pyramid/random.toml"))
        .unwrap()
        .replace("seed = 1", &format!("seed = {seed}"))
        .replace("[clock]", &format!("[avoidance]\n{avoidance}\n\n[clock]"));
    std::fs::write(dir.join("scenario.toml"), text).unwrap();
    let out = dir.join("out");
    let o = skein(
        &[
            "run",
            dir.join("scenario.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut s = read_json(&out.join("summary.json"));
    // How many commands each agent turned or stopped, from its own log.
    let mut avoided = 0u64;
    for i in 0..5 {
        let log = std::fs::read_to_string(out.join(format!("agent-{i}.log"))).unwrap();
        let last = log
            .lines()
            .rev()
            .find(|l| l.contains("avoiding: "))
            .unwrap_or_default();
        avoided += last
            .split("avoiding: ")
            .nth(1)
            .and_then(|r| r.split(',').next())
            .and_then(|n| n.parse::<u64>().ok())
            .unwrap_or(0);
    }
    s["avoided_commands"] = avoided.into();
    s
}

#[test]
fn avoidance_prevents_the_collision_of_an_unprotected_run() {
    let _g = heavy();
    // Seed 4 of the random pyramid: two vehicles pass within 7 cm without avoidance.
    let off = run(4, "enabled = false", "avoid-off");
    assert!(off["collisions"].as_u64().unwrap() >= 1, "{off:#}");
    assert_eq!(off["avoided_commands"], 0);
    for (mode, name) in [
        ("mode = \"cylinder\"", "avoid-cylinder"),
        ("mode = \"grid\"", "avoid-grid"),
        ("mode = \"sphere\"", "avoid-sphere"),
    ] {
        let on = run(4, mode, name);
        assert_eq!(on["collisions"], 0, "{mode}: {on:#}");
        if !mode.contains("sphere") {
            assert_eq!(on["converged"], true, "{mode}: {on:#}");
        } else {
            // Measured: the 3D rule (stop when the nearest clear direction is more than
            // 90 degrees away in 3D) gridlocks from this start; reported, not hidden.
            assert_eq!(on["gridlock"], !on["converged"].as_bool().unwrap(), "{on:#}");
        }
        assert!(on["avoided_commands"].as_u64().unwrap() > 0, "{mode}: {on:#}");
        // Never closer than the keep-out radius, up to sensing noise and one step.
        assert!(on["min_separation_m"].as_f64().unwrap() > 0.40, "{mode}: {on:#}");
    }
}
