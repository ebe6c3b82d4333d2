//! `skein robustness` end to end, in-process, on two reduced row sets (`--only`) whose
//! claims draw sharp lines. Rotating the command about z: the paper claims convergence
//! below 90 degrees and failure above (and no more: docs/ROBUSTNESS.md shows avoidance does
//! not survive 60 degrees, so collisions are not judged there). Rotating it about a
//! horizontal axis (a tilted gravity estimate): convergence with no collision, as
//! docs/ROBUSTNESS.md states for every such row. Each row must show the claim the study's
//! own table gives it, and the printed table, robustness.md, robustness.json and every
//! row's summary.json must agree.

use std::time::Duration;

use serde_json::Value;
use skein_tests::*;

/// `skein robustness --only ONLY --in-process`, checked for agreement between its reports;
/// the rows of robustness.json.
fn study(only: &str) -> Vec<Value> {
    let _heavy = heavy();
    let out = scratch(&format!("robustness-{only}"));
    let o = skein(
        &[
            "robustness",
            "--only",
            only,
            "--in-process",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "skein robustness failed\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows = read_json(&out.join("robustness.json"))
        .as_array()
        .unwrap()
        .clone();

    let md = std::fs::read_to_string(out.join("robustness.md")).unwrap();
    assert!(stdout.contains(&md), "robustness.md is the printed table");
    let lines: Vec<&str> = md.lines().skip(2).collect();
    assert_eq!(lines.len(), rows.len(), "one table line per row:\n{md}");
    for (r, line) in rows.iter().zip(&lines) {
        let name = r["name"].as_str().unwrap();
        assert!(name.contains(only), "{name} selected by --only {only}");

        // The table line says what the JSON says.
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        assert_eq!(cells[1], r["group"].as_str().unwrap(), "{line}");
        assert_eq!(cells[2], r["setting"].as_str().unwrap(), "{line}");
        assert_eq!(cells[3], r["claim"].as_str().unwrap(), "{line}");
        assert_eq!(cells[6], r["verdict"].as_str().unwrap(), "{line}");
        for (law, cell) in [("paper", cells[4]), ("skein", cells[5])] {
            let o = &r[law];
            let converged = o["converged"].as_bool().unwrap();
            let error = o["formation_error"].as_f64().unwrap() * 100.0;
            let t = o["time_to_converge_s"].as_f64();
            assert_eq!(
                t.is_some(),
                converged,
                "{name} ({law}): a time to converge exactly when converged"
            );
            let label = match o["outcome"].as_str().unwrap() {
                "converged" => "yes",
                "z-mirror" => "**no** (z-mirror)",
                "planar" => "**no** (stayed planar)",
                "failed" => "**no**",
                other => panic!("{name} ({law}): unknown outcome {other}"),
            };
            assert_eq!(
                label == "yes",
                converged,
                "{name} ({law}): outcome and converged agree"
            );
            let expected = format!(
                "{label} {error:.3}% / {} / {:.3} m / {} / {}",
                t.map_or("-".into(), |t| format!("{t:.1} s")),
                o["min_separation_m"].as_f64().unwrap(),
                o["collisions"],
                o["ground_contacts"]
            );
            assert_eq!(cell, expected, "{name} ({law}): {line}");

            // The row's own mission summary is where its numbers came from.
            let run = std::path::PathBuf::from(o["run"].as_str().unwrap());
            assert_eq!(run, out.join(name).join(law).join("run"));
            let s = read_json(&run.join("summary.json"));
            for f in [
                "converged",
                "formation_error",
                "time_to_converge_s",
                "min_separation_m",
                "collisions",
                "ground_contacts",
                "max_tilt_deg",
                "max_gravity_error_deg",
                "sim_time_s",
            ] {
                assert_eq!(s[f], o[f], "{name} ({law}): {f}");
            }
            assert_eq!(s["clock"], "lockstep", "{name}");
            // Every result names the law it ran.
            let scenario = std::fs::read_to_string(out.join(name).join(law).join("scenario.toml")).unwrap();
            assert_eq!(
                scenario.contains("vertical_term = false"),
                law == "paper",
                "{name} ({law}): the law in its scenario"
            );
        }
    }
    rows
}

fn names(rows: &[Value]) -> Vec<&str> {
    rows.iter().map(|r| r["name"].as_str().unwrap()).collect()
}

fn outcome<'a>(r: &'a Value, law: &str) -> &'a str {
    r[law]["outcome"].as_str().unwrap()
}

#[test]
fn rotation_of_u_about_z_converges_below_90_degrees_and_fails_above() {
    let rows = study("rotation");
    assert_eq!(
        names(&rows),
        [
            "rotation-30",
            "rotation-60",
            "rotation-85",
            "rotation-alike-95",
            "rotation-alike-120"
        ]
    );
    for r in &rows {
        let name = &r["name"];
        match r["claim"].as_str().unwrap() {
            // Each agent with its own, time-varying angle: Skein's law converges. Law (2)
            // from the paper's level start never leaves the take-off plane (every vertical
            // term is zero there), so it cannot converge, whatever the rotation.
            "converges" => {
                assert_eq!(outcome(r, "skein"), "converged", "{name}: {r}");
                assert_eq!(outcome(r, "paper"), "planar", "{name}: {r}");
            }
            "fails (> 90 degrees)" => {
                for law in ["paper", "skein"] {
                    assert_eq!(r[law]["converged"], false, "{name} ({law}) claims failure: {r}");
                }
            }
            other => panic!("{name}: a claim this test does not know: {other}"),
        }
    }
}

#[test]
fn a_tilted_command_converges_without_collision_for_both_laws() {
    let rows = study("command-tilt");
    assert_eq!(
        names(&rows),
        [
            "command-tilt-10",
            "command-tilt-30",
            "command-tilt-60",
            "command-tilt-85"
        ]
    );
    for r in &rows {
        let name = &r["name"];
        assert_eq!(r["claim"], "converges", "{name}");
        for law in ["paper", "skein"] {
            assert_eq!(outcome(r, law), "converged", "{name} ({law}): {r}");
            assert_eq!(r[law]["collisions"], 0, "{name} ({law}): {r}");
        }
        assert_eq!(r["verdict"], "holds for both", "{name}");
    }
}

#[test]
fn an_imu_gravity_estimate_converges_until_its_bias_tilts_the_frame() {
    let rows = study("imu");
    assert_eq!(names(&rows), ["imu", "imu-bias-0.15", "imu-bias-0.5"]);
    // A calibrated IMU (0.05 m/s^2 bias, about 0.3 degrees): both laws converge, the
    // estimate tilting while the quadrotors accelerate.
    for law in ["paper", "skein"] {
        let r = &rows[0][law];
        assert_eq!(r["outcome"], "converged", "imu ({law}): {r}");
        assert_eq!(r["collisions"], 0, "imu ({law}): {r}");
        let e = r["max_gravity_error_deg"].as_f64().unwrap();
        assert!(
            e > 0.1 && e < 5.0,
            "imu ({law}): the estimate moved, a little: {e} deg"
        );
    }
    // A persistent tilt of the whole frame distorts the formation (the finding against the
    // paper): 0.5 m/s^2 of bias leaves both laws more than 1% off, without collision.
    for law in ["paper", "skein"] {
        let r = &rows[2][law];
        assert_eq!(r["converged"], false, "imu-bias-0.5 ({law}): {r}");
        let err = r["formation_error"].as_f64().unwrap();
        assert!(
            err > 0.01 && err < 0.1,
            "imu-bias-0.5 ({law}): distorted, not lost: {err}"
        );
        assert_eq!(r["collisions"], 0, "imu-bias-0.5 ({law}): {r}");
    }
}

#[test]
fn the_paper_replay_ends_upside_down_with_law_2_and_converges_with_skeins_term() {
    let rows = study("replay-exact");
    assert_eq!(names(&rows), ["replay-exact"]);
    let r = &rows[0];
    assert_eq!(outcome(r, "paper"), "z-mirror", "{r}");
    assert_eq!(outcome(r, "skein"), "converged", "{r}");
    for law in ["paper", "skein"] {
        assert_eq!(r[law]["collisions"], 0, "{law}: {r}");
    }
    // Upside down, the apex is pressed to the ground: law (2)'s mirror is not harmless.
    assert!(r["paper"]["ground_contacts"].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(r["skein"]["ground_contacts"], 0, "{r}");
}

/// `skein robustness --seeds N --noise M --only ONLY --in-process`: robustness-seeds.json.
fn seeded(only: &str, seeds: u64, noise: f64) -> Vec<Value> {
    let _heavy = heavy();
    let out = scratch(&format!("robustness-seeds-{only}"));
    let o = skein(
        &[
            "robustness",
            "--only",
            only,
            "--seeds",
            &seeds.to_string(),
            "--noise",
            &noise.to_string(),
            "--in-process",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    assert!(
        o.status.success(),
        "skein robustness --seeds failed\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let rows = read_json(&out.join("robustness-seeds.json"))
        .as_array()
        .unwrap()
        .clone();
    let md = std::fs::read_to_string(out.join("robustness-seeds.md")).unwrap();
    assert_eq!(md.lines().count(), rows.len() + 2, "{md}");
    rows
}

#[test]
fn per_agent_scaling_of_u_converges_every_seed_with_skein_and_up_to_the_mirror_with_law_2() {
    let rows = seeded("scale", 4, 0.002);
    assert_eq!(names(&rows), ["scale-0.2-1.5", "scale-0.05-2"]);
    for r in &rows {
        let name = &r["name"];
        let skein = &r["skein"]["outcomes"];
        assert_eq!(skein["converged"], 4, "{name}: Skein converges every seed: {r}");
        // Law (2) reaches the formation or its mirror image in z, nothing else: the
        // scaling does not break it; its own mirror ambiguity does.
        let paper = &r["paper"]["outcomes"];
        let c = paper["converged"].as_u64().unwrap_or(0);
        let m = paper["z-mirror"].as_u64().unwrap_or(0);
        assert_eq!(
            c + m,
            4,
            "{name}: law (2) ends at the formation or its mirror: {r}"
        );
        for law in ["paper", "skein"] {
            assert_eq!(r[law]["collisions"], 0, "{name} ({law})");
            let worst = r[law]["worst_converged_error"].as_f64().unwrap();
            assert!(worst < 0.01, "{name} ({law}): {worst}");
        }
    }
}
