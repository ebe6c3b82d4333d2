//! Start-up time of a local swarm: from `skein up` being started to every agent alive and
//! the mission started (the world's first state message), for 5 and 20 agents.
//!
//! `cargo bench -p skein-tests --bench up_startup` (release profile; builds the binaries).
//! Gains are designed once beforehand, so the numbers are the launch itself. Each mission
//! is landed right after it starts. Prints a table and writes target/bench/up_startup.json.

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use skein_tests::*;

const RUNS: usize = 5;

struct Sample {
    /// From spawning `skein up` to its "mission started" line (includes process start).
    wall_s: f64,
    /// As `skein up` reports them, from its own start.
    agents_alive_s: f64,
    mission_start_s: f64,
}

fn one(scenario: &Path, gains: &Path, dir: &Path) -> Sample {
    let rtd = dir.join("rt");
    let t0 = Instant::now();
    let mut child = KillOnDrop(
        Command::new(bin("skein"))
            .args([
                "up",
                scenario.to_str().unwrap(),
                "--gains",
                gains.to_str().unwrap(),
                "--quiet",
            ])
            .arg("--out")
            .arg(dir)
            .env("SKEIN_RUNTIME_DIR", &rtd)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let out = child.0.stdout.take().unwrap();
    let mut line = String::new();
    let mut reader = std::io::BufReader::new(out);
    let wall_s = loop {
        line.clear();
        assert!(
            reader.read_line(&mut line).unwrap() > 0,
            "skein up ended before the mission started"
        );
        if line.contains("mission started") {
            break t0.elapsed().as_secs_f64();
        }
    };
    // "  swarm up: 20 agents alive after 1.23 s, mission started after 1.45 s"
    let nums: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.trim_end_matches(',').parse().ok())
        .collect();
    let land = run_with_deadline(
        Command::new(bin("skein"))
            .args(["land"])
            .env("SKEIN_RUNTIME_DIR", &rtd),
        Duration::from_secs(30),
    );
    assert!(land.status.success(), "{}", String::from_utf8_lossy(&land.stderr));
    std::thread::spawn(move || for _ in reader.lines() {});
    assert!(wait_until(Duration::from_secs(60), || child
        .0
        .try_wait()
        .unwrap()
        .is_some()));
    Sample {
        wall_s,
        agents_alive_s: nums[1],
        mission_start_s: nums[2],
    }
}

fn stats(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (s[0], s[s.len() / 2], s[s.len() - 1])
}

fn main() {
    let dir = scratch("bench-up");
    let mut rows = Vec::new();
    println!("skein up start-up, {RUNS} runs each (min / median / max, seconds)");
    println!(
        "{:>6} {:>26} {:>26} {:>26}",
        "agents", "all agents alive", "mission started", "wall, from spawn"
    );
    for (n, scen) in [
        (5, "examples/pyramid/demo.toml"),
        (20, "examples/swarm20/up.toml"),
    ] {
        let scenario = root().join(scen);
        let text = std::fs::read_to_string(&scenario).unwrap();
        let formation = text
            .lines()
            .find_map(|l| l.strip_prefix("formation = "))
            .unwrap()
            .trim_matches('"');
        let gains = dir.join(format!("gains-{n}.json"));
        let f = scenario.parent().unwrap().join(formation);
        let o = skein(
            &["design", f.to_str().unwrap(), "--out", gains.to_str().unwrap()],
            Duration::from_secs(600),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let samples: Vec<Sample> = (0..RUNS)
            .map(|k| one(&scenario, &gains, &dir.join(format!("n{n}-{k}"))))
            .collect();
        let fmt = |(a, b, c): (f64, f64, f64)| format!("{a:.2} / {b:.2} / {c:.2}");
        let alive = stats(&samples.iter().map(|s| s.agents_alive_s).collect::<Vec<_>>());
        let start = stats(&samples.iter().map(|s| s.mission_start_s).collect::<Vec<_>>());
        let wall = stats(&samples.iter().map(|s| s.wall_s).collect::<Vec<_>>());
        println!("{n:>6} {:>26} {:>26} {:>26}", fmt(alive), fmt(start), fmt(wall));
        rows.push(serde_json::json!({
            "agents": n,
            "runs": RUNS,
            "agents_alive_s": {"min": alive.0, "median": alive.1, "max": alive.2},
            "mission_start_s": {"min": start.0, "median": start.1, "max": start.2},
            "wall_from_spawn_s": {"min": wall.0, "median": wall.1, "max": wall.2},
        }));
    }
    let out = root().join("target/bench");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("up_startup.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "up_startup": rows })).unwrap() + "\n",
    )
    .unwrap();
}
