//! The in-process mode against the process mode, side by side in one run: the same
//! 16-agent, 60 s lock-step mission (kinematic vehicles, direct sensing with noise, a
//! 6-nearest-neighbour graph, avoidance on), flown `RUNS` times each way with `skein run`
//! and `skein run --in-process`, alternating so machine noise hits both alike. Wall time
//! is measured from spawning `skein` to its exit (both include process start; gains are
//! designed once beforehand). Checks the two modes agree bit for bit on every run.
//!
//! `cargo bench -p skein-tests --bench inprocess_speed` (release; builds the binaries).
//! Prints a table and writes target/bench/inprocess_speed.json.

use std::path::Path;
use std::time::{Duration, Instant};

use skein_tests::*;

const RUNS: usize = 5;
const AGENTS: usize = 16;

fn formation() -> String {
    // Two staggered rings of 8, 1.2 m apart vertically (the take-off height, 1.3 m, keeps
    // the lower ring off the ground). With cylinder avoidance this start ends in gridlock
    // (issue 15); the bench measures speed, the outcome only has to agree.
    let pts: Vec<String> = (0..AGENTS)
        .map(|i| {
            let layer = (i / 8) as f64;
            let a = (i % 8) as f64 * 45f64.to_radians() + layer * 22.5f64.to_radians();
            format!("[{:.4}, {:.4}, {:.4}]", 2.0 * a.cos(), 2.0 * a.sin(), layer * 1.2)
        })
        .collect();
    format!(
        "name = \"rings-16\"\npoints = [{}]\ngraph = \"knn\"\nk = 6\n",
        pts.join(", ")
    )
}

fn scenario(dir: &Path) -> std::path::PathBuf {
    std::fs::write(dir.join("formation.toml"), formation()).unwrap();
    let starts: Vec<String> = (0..AGENTS)
        .map(|i| {
            format!(
                "[{:.2}, {:.2}, 0.0]",
                (i % 4) as f64 * 1.0 - 1.5,
                (i / 4) as f64 * 1.0 - 1.5
            )
        })
        .collect();
    let text = format!(
        "formation = \"formation.toml\"\nduration_s = 60.0\nseed = 3\n\n\
         [start]\npositions = [{}]\n\n\
         [vehicle]\nmodel = \"kinematic\"\nmax_speed = 0.5\nradius = 0.1\n\n\
         [sensing]\nnoise_std = 0.002\nyaw = \"random\"\n\n\
         [clock]\nmode = \"lockstep\"\nrate_hz = 50.0\n\n\
         [mission]\ntakeoff_height = 1.3\n",
        starts.join(", ")
    );
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn fly(scenario: &Path, gains: &Path, out: &Path, in_process: bool) -> (f64, serde_json::Value) {
    let mut args = vec![
        "run",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--gains",
        gains.to_str().unwrap(),
        "--no-record",
    ];
    if in_process {
        args.pop();
        args.push("--in-process");
    }
    let t0 = Instant::now();
    let o = skein(&args, Duration::from_secs(600));
    let wall = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (wall, read_json(&out.join("summary.json")))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn main() {
    let dir = scratch("bench-inprocess");
    let scenario = scenario(&dir);
    let gains = dir.join("gains.json");
    let o = skein(
        &[
            "design",
            dir.join("formation.toml").to_str().unwrap(),
            "--out",
            gains.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut procs, mut inproc) = (Vec::new(), Vec::new());
    let mut sim_s = 0.0;
    for k in 0..RUNS {
        let (wp, a) = fly(&scenario, &gains, &dir.join(format!("p{k}")), false);
        let (wi, b) = fly(&scenario, &gains, &dir.join(format!("i{k}")), true);
        assert_eq!(
            a["final_positions"], b["final_positions"],
            "run {k}: the modes disagree"
        );
        sim_s = a["sim_time_s"].as_f64().unwrap();
        procs.push(wp);
        inproc.push(wi);
    }
    let (mp, mi) = (median(&procs), median(&inproc));
    println!("{AGENTS} agents, {sim_s:.1} s simulated (60 s formation phase), {RUNS} runs each, wall seconds from spawn to exit");
    println!("| mode | min | median | max | real-time factor (median) |");
    println!("|---|---|---|---|---|");
    for (name, v) in [
        ("processes (skein run)", &procs),
        ("in-process (skein run --in-process)", &inproc),
    ] {
        let mut s = v.clone();
        s.sort_by(f64::total_cmp);
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.0}x |",
            s[0],
            median(v),
            s[s.len() - 1],
            sim_s / median(v)
        );
    }
    println!(
        "in-process speed-up (median / median): {:.1}x; final positions identical in every run",
        mp / mi
    );
    let out = root().join("target/bench");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("inprocess_speed.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "agents": AGENTS, "sim_time_s": sim_s, "runs": RUNS,
            "processes_wall_s": procs, "in_process_wall_s": inproc, "speedup_median": mp / mi,
        }))
        .unwrap()
            + "\n",
    )
    .unwrap();
}
