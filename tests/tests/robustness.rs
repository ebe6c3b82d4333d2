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
        let converged = r["converged"].as_bool().unwrap();

        // The table line says what the JSON says.
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        assert_eq!(cells[1], r["group"].as_str().unwrap(), "{line}");
        assert_eq!(cells[2], r["setting"].as_str().unwrap(), "{line}");
        assert_eq!(cells[3], r["paper"].as_str().unwrap(), "{line}");
        assert_eq!(cells[4], if converged { "yes" } else { "**no**" }, "{line}");
        let error = r["formation_error"].as_f64().unwrap() * 100.0;
        assert_eq!(cells[5], format!("{error:.3}%"), "{line}");
        let t = r["time_to_converge_s"].as_f64();
        assert_eq!(cells[6], t.map_or("-".into(), |t| format!("{t:.1} s")), "{line}");
        assert_eq!(
            t.is_some(),
            converged,
            "{name}: a time to converge exactly when converged"
        );
        let min_sep = r["min_separation_m"].as_f64().unwrap();
        assert_eq!(cells[7], format!("{min_sep:.3} m"), "{line}");
        assert_eq!(cells[8], r["collisions"].to_string(), "{line}");

        // The row's own mission summary is where its numbers came from.
        let run = std::path::PathBuf::from(r["run"].as_str().unwrap());
        assert_eq!(run, out.join(name).join("run"));
        let s = read_json(&run.join("summary.json"));
        for f in [
            "converged",
            "formation_error",
            "time_to_converge_s",
            "min_separation_m",
            "collisions",
            "max_tilt_deg",
            "sim_time_s",
        ] {
            assert_eq!(s[f], r[f], "{name}: {f}");
        }
        assert_eq!(s["clock"], "lockstep", "{name}");
    }
    rows
}

fn names(rows: &[Value]) -> Vec<&str> {
    rows.iter().map(|r| r["name"].as_str().unwrap()).collect()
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
            "rotation-95",
            "rotation-120"
        ]
    );
    for r in &rows {
        let (name, converged) = (&r["name"], r["converged"] == true);
        match r["paper"].as_str().unwrap() {
            "converges" => assert!(converged, "{name} claims convergence: {r}"),
            "fails (> 90 degrees)" => assert!(!converged, "{name} claims failure: {r}"),
            other => panic!("{name}: a claim this test does not know: {other}"),
        }
    }
}

#[test]
fn a_tilted_gravity_estimate_converges_without_collision() {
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
        assert_eq!(r["paper"], "converges", "{name}");
        assert_eq!(r["converged"], true, "{name}: {r}");
        assert_eq!(r["collisions"], 0, "{name}: {r}");
    }
}
