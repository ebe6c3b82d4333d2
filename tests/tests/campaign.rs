//! `skein campaign` end to end: a few small in-process missions and one of the same seeds
//! flown as processes. What it prints, campaign.json, campaign.md and every mission's own
//! summary.json must tell one story, and the two modes must fly the seed identically.

use std::path::Path;
use std::time::Duration;

use serde_json::Value;
use skein_tests::*;

/// Short missions: a campaign's numbers are checked here, not its convergence.
const DURATION_S: &str = "15";

fn campaign(out: &Path, extra: &[&str]) -> (std::process::Output, Value) {
    let mut args = vec![
        "campaign",
        "--min-agents",
        "6",
        "--max-agents",
        "7",
        "--duration-s",
        DURATION_S,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = skein(&args, Duration::from_secs(600));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        matches!(o.status.code(), Some(0 | 3)),
        "skein campaign failed: {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        o.status
    );
    let json = read_json(&out.join("campaign.json"));
    // Exit 0 exactly when no mission collided and none failed to run (3 otherwise).
    let clean = json["collisions"] == 0 && json["failed"].as_array().unwrap().is_empty();
    assert_eq!(
        o.status.code(),
        Some(if clean { 0 } else { 3 }),
        "exit status against campaign.json\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    (o, json)
}

/// The printed per-mission rows: `k seed n edges converged error% t_conv min_sep collis gridlock`.
fn printed_rows(stdout: &str) -> Vec<Vec<String>> {
    stdout
        .lines()
        .map(|l| l.split_whitespace().map(str::to_owned).collect::<Vec<_>>())
        .filter(|f| f.len() == 10 && f[0].parse::<u64>().is_ok())
        .collect()
}

/// Every count in campaign.json against its runs, the printed table and the summaries.
fn check_consistent(out: &Path, stdout: &str, json: &Value, missions: usize) {
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), missions, "{json}");
    assert_eq!(json["missions"], missions);
    assert!(json["failed"].as_array().unwrap().is_empty(), "{json}");
    let count = |f: &str| runs.iter().filter(|r| r[f].as_bool().unwrap()).count();
    let sum = |f: &str| runs.iter().map(|r| r[f].as_u64().unwrap()).sum::<u64>();
    assert_eq!(json["converged"], count("converged"));
    assert_eq!(json["success"], count("success"));
    assert_eq!(json["gridlock"], count("gridlock"));
    assert_eq!(json["collisions"], sum("collisions"));
    assert_eq!(json["ground_contacts"], sum("ground_contacts"));
    assert_eq!(
        json["missions_with_collisions"],
        runs.iter().filter(|r| r["collisions"] != 0).count()
    );
    let min_sep = runs
        .iter()
        .map(|r| r["min_separation_m"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert_eq!(json["min_separation_m"].as_f64().unwrap(), min_sep);
    // A success is a converged mission without collision or ground contact.
    for r in runs {
        let ok = r["converged"] == true && r["collisions"] == 0 && r["ground_contacts"] == 0;
        assert_eq!(r["success"], ok, "{r}");
    }

    // Seeds are consecutive from the first; the ones not flown were designer rejections,
    // each left in its own directory.
    let seeds: Vec<u64> = runs.iter().map(|r| r["seed"].as_u64().unwrap()).collect();
    let rejected = json["rejected"].as_u64().unwrap();
    let rejected_dirs = std::fs::read_dir(out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("rejected-seed-")
        })
        .count() as u64;
    assert_eq!(
        rejected_dirs, rejected,
        "rejected directories against campaign.json"
    );
    assert!(seeds.windows(2).all(|w| w[0] < w[1]), "{seeds:?}");

    // The printed rows, one per mission, in order.
    let rows = printed_rows(stdout);
    assert_eq!(rows.len(), missions, "printed rows:\n{stdout}");
    for (k, (row, r)) in rows.iter().zip(runs).enumerate() {
        assert_eq!(r["mission"], k);
        let want = [
            k.to_string(),
            r["seed"].to_string(),
            r["agents"].to_string(),
            r["edges"].to_string(),
            r["converged"].to_string(),
            format!("{:.3}", r["formation_error"].as_f64().unwrap() * 100.0),
            r["time_to_converge_s"]
                .as_f64()
                .map_or("-".into(), |t| format!("{t:.1}")),
            format!("{:.3}", r["min_separation_m"].as_f64().unwrap()),
            r["collisions"].to_string(),
            r["gridlock"].to_string(),
        ];
        assert_eq!(row[..], want[..], "printed row {k} against campaign.json");

        // The mission's own summary says the same.
        let s = read_json(&out.join(format!("seed-{}", r["seed"])).join("run/summary.json"));
        for f in [
            "converged",
            "success",
            "formation_error",
            "time_to_converge_s",
            "min_separation_m",
            "collisions",
            "ground_contacts",
            "gridlock",
            "gridlock_events",
            "late_steps",
            "final_positions",
        ] {
            assert_eq!(s[f], r[f], "mission {k} (seed {}): {f}", r["seed"]);
        }
        assert_eq!(s["agents"], r["agents"]);
        // It flew: to the end of the formation phase, or until it converged (and held).
        let flown = match s["end_reason"].as_str().unwrap() {
            "duration" => s["sim_time_s"].as_f64().unwrap() >= DURATION_S.parse::<f64>().unwrap(),
            "converged" => r["converged"] == true,
            _ => false,
        };
        assert!(flown, "mission {k}: {s}");
        assert!((6..=7).contains(&r["agents"].as_u64().unwrap()), "{r}");
    }

    // The overall line of the size table, as printed and as written to campaign.md.
    let md = std::fs::read_to_string(out.join("campaign.md")).unwrap();
    assert!(stdout.contains(&md), "campaign.md is the printed table");
    let all = md
        .lines()
        .find(|l| l.starts_with("| all |"))
        .unwrap_or_else(|| panic!("no overall line in campaign.md:\n{md}"));
    let cells: Vec<&str> = all.split('|').map(str::trim).collect();
    assert_eq!(cells[2], missions.to_string(), "{all}");
    assert!(cells[3].starts_with(&format!("{} (", json["converged"])), "{all}");
    assert_eq!(cells[4], json["success"].to_string(), "{all}");
    assert_eq!(cells[5], json["collisions"].to_string(), "{all}");
    assert_eq!(cells[6], json["ground_contacts"].to_string(), "{all}");
    assert_eq!(cells[7], format!("{min_sep:.3} m"), "{all}");
}

#[test]
fn campaign_reports_agree_and_processes_fly_the_in_process_seed_identically() {
    let _heavy = heavy();
    let dir = scratch("campaign");

    let ip = dir.join("in-process");
    let (o, json) = campaign(&ip, &["--missions", "3", "--in-process", "--seed", "1"]);
    assert_eq!(json["mode"], "in-process");
    check_consistent(&ip, &String::from_utf8_lossy(&o.stdout), &json, 3);

    // The first in-process mission's seed again, as real processes: the same draw, the
    // same lock-step mission, so the same final positions to the bit.
    let first = &json["runs"][0];
    let seed = first["seed"].to_string();
    let pr = dir.join("processes");
    let (o, pjson) = campaign(&pr, &["--missions", "1", "--seed", &seed]);
    assert_eq!(pjson["mode"], "processes");
    check_consistent(&pr, &String::from_utf8_lossy(&o.stdout), &pjson, 1);
    let p = &pjson["runs"][0];
    assert_eq!(p["seed"], first["seed"]);
    assert!(
        !p["final_positions"].as_array().unwrap().is_empty(),
        "no final positions: {p}"
    );
    for f in [
        "agents",
        "edges",
        "final_positions",
        "converged",
        "formation_error",
        "min_separation_m",
        "collisions",
    ] {
        assert_eq!(p[f], first[f], "seed {seed}, {f}: processes against in-process");
    }
}
