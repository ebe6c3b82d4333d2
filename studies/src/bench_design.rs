//! `skein bench-design`: time the gain designer over formation sizes and graphs.
//!
//! Every case runs in a child process (this binary, `bench-design --case SPEC`) so that the
//! peak resident memory (VmHWM from /proc/self/status) belongs to that case alone, and a
//! case that runs past `--timeout` can be killed without losing the others.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use serde_json::{json, Value};
use skein_config::Formation;
use skein_designer::{design, DesignOptions, Method};

#[derive(Args)]
pub struct BenchArgs {
    /// Agent counts for the 6-nearest-neighbour graphs.
    #[arg(long, value_delimiter = ',', default_value = "10,20,30,50,100,200,500,1000")]
    pub knn_sizes: Vec<usize>,
    /// Agent counts for the complete graphs.
    #[arg(long, value_delimiter = ',', default_value = "5,10,20,30,50")]
    pub complete_sizes: Vec<usize>,
    /// Methods to run on every case (auto, split, ipm, monolithic).
    #[arg(long, value_delimiter = ',', default_value = "ipm")]
    pub methods: Vec<String>,
    /// Run Clarabel's split as well on cases with at most this many agents (0: never).
    #[arg(long, default_value_t = 30)]
    pub split_up_to: usize,
    /// Kill a case after this many seconds.
    #[arg(long, default_value_t = 900)]
    pub timeout: u64,
    /// Where to write the results as JSON.
    #[arg(long, default_value = "bench-design.json")]
    pub json: PathBuf,
    /// Internal: run one case (`knn6:N:METHOD` or `complete:N:METHOD`) and print JSON.
    #[arg(long, hide = true)]
    pub case: Option<String>,
}

/// Random points in a box of constant density (about one agent per m^3, half as tall as
/// wide), fixed seed per n, so each size is the same formation every run.
pub fn random_points(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ n as u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let a = 0.5 * (2.0 * n as f64).cbrt();
    (0..n)
        .map(|_| [a * next(), a * next(), 0.5 * a * next()])
        .collect()
}

fn formation(kind: &str, n: usize) -> anyhow::Result<Formation> {
    let pts = random_points(n, 2024);
    Ok(match kind {
        "knn6" => Formation::knn(&format!("rand{n}-knn6"), pts, 6.min(n - 1))?,
        "complete" => Formation::complete(&format!("rand{n}-complete"), pts)?,
        _ => bail!("unknown case kind {kind}"),
    })
}

fn run_case(spec: &str) -> anyhow::Result<Value> {
    let parts: Vec<&str> = spec.split(':').collect();
    if parts.len() != 3 {
        bail!("case must be KIND:N:METHOD, got {spec}");
    }
    let n: usize = parts[1].parse().context("N")?;
    let method: Method = parts[2].parse().map_err(|e: String| anyhow::anyhow!(e))?;
    let f = formation(parts[0], n)?;
    let start = Instant::now();
    let result = design(
        &f,
        &DesignOptions {
            method,
            ..DesignOptions::default()
        },
    );
    let time = start.elapsed().as_secs_f64();
    let peak_mb = vm_hwm_mb();
    let cpu = cpu_seconds();
    Ok(match result {
        Ok(d) => {
            let r = &d.report;
            json!({
                "case": spec, "kind": parts[0], "n": n, "edges": f.edges.len(), "method": r.method.as_str(),
                "ok": true, "time_s": time, "cpu_s": cpu, "solve_s": r.solve_time, "peak_mb": peak_mb,
                "lambda_min": r.lambda_min(),
                "iterations": r.solves.iter().map(|s| s.iterations).collect::<Vec<_>>(),
                "status": r.solves.iter().map(|s| s.status.clone()).collect::<Vec<_>>(),
                "phases": r.solves.iter().map(|s| json!({
                    "block": s.block,
                    "times": s.phases.iter().map(|(p, t)| json!({"phase": p, "s": t})).collect::<Vec<_>>(),
                    "wall_s": s.wall_time,
                })).collect::<Vec<_>>(),
                "kernel_residual": r.measured.kernel_residual,
            })
        }
        Err(e) => json!({
            "case": spec, "kind": parts[0], "n": n, "edges": f.edges.len(), "method": parts[2],
            "ok": false, "error": e.to_string(), "time_s": time, "cpu_s": cpu, "peak_mb": peak_mb,
        }),
    })
}

fn vm_hwm_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// User + system CPU time of this process (all threads), seconds: on a shared machine this
/// is the number to compare, since wall time depends on what else runs.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // rest starts at field 3 (state), so field k is at index k - 3.
    (ticks(11) + ticks(12)) / 100.0
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

pub fn main(a: BenchArgs) -> anyhow::Result<ExitCode> {
    if let Some(spec) = &a.case {
        println!("{}", run_case(spec)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut cases = Vec::new();
    for (kind, sizes) in [("complete", &a.complete_sizes), ("knn6", &a.knn_sizes)] {
        for &n in sizes.iter() {
            let mut methods = a.methods.clone();
            if n <= a.split_up_to && !methods.iter().any(|m| m == "split") {
                methods.push("split".into());
            }
            for m in methods {
                cases.push(format!("{kind}:{n}:{m}"));
            }
        }
    }
    let exe = std::env::current_exe()?;
    let load_start = loadavg();
    println!(
        "skein bench-design: {} cases, load average at start {load_start}",
        cases.len()
    );
    println!(
        "{:<10} {:>5} {:>6} {:>10} {:>10} {:>10} {:>9} {:>9} {:>12}  status",
        "graph", "n", "edges", "method", "wall s", "cpu s", "iters", "peak MB", "lambda_min"
    );
    let mut results = Vec::new();
    for spec in &cases {
        let mut child = Command::new(&exe)
            .args(["bench-design", "--case", spec])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()?;
        let stdout = child.stdout.take().expect("piped");
        let reader = std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            line
        });
        let deadline = Instant::now() + Duration::from_secs(a.timeout);
        let status = loop {
            if let Some(s) = child.try_wait()? {
                break Some(s);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let line = reader.join().unwrap_or_default();
        let v: Value = match (status, serde_json::from_str::<Value>(line.trim())) {
            (Some(_), Ok(v)) => v,
            (None, _) => failed(spec, format!("killed after {} s", a.timeout)),
            (Some(s), Err(_)) => failed(spec, format!("child exited with {s}")),
        };
        print_row(spec, &v);
        results.push(v);
    }
    let load_end = loadavg();
    println!("load average at end {load_end}");
    let doc = json!({
        "load_average_start": load_start,
        "load_average_end": load_end,
        "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "results": results,
    });
    std::fs::write(&a.json, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", a.json.display()))?;
    println!("wrote {}", a.json.display());
    Ok(ExitCode::SUCCESS)
}

/// A case that produced no result: keep what the spec says (kind, n, method, and the edge
/// count, which is cheap to rebuild) so the JSON rows stay comparable.
fn failed(spec: &str, error: String) -> Value {
    let parts: Vec<&str> = spec.split(':').collect();
    let n = parts.get(1).and_then(|s| s.parse::<usize>().ok());
    let edges = match (parts.first(), n) {
        (Some(kind), Some(n)) => formation(kind, n).ok().map(|f| f.edges.len()),
        _ => None,
    };
    json!({
        "case": spec, "kind": parts.first(), "n": n, "edges": edges, "method": parts.get(2),
        "ok": false, "error": error,
    })
}

fn print_row(spec: &str, v: &Value) {
    let num = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    let iters = v
        .get("iterations")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(Value::as_u64)
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join("+")
        })
        .unwrap_or_default();
    let status = if v.get("ok").and_then(Value::as_bool) == Some(true) {
        v.get("status")
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_str).collect::<Vec<_>>().join("/"))
            .unwrap_or_default()
    } else {
        v.get("error")
            .and_then(Value::as_str)
            .unwrap_or("failed")
            .to_string()
    };
    let parts: Vec<&str> = spec.split(':').collect();
    println!(
        "{:<10} {:>5} {:>6} {:>10} {:>10.3} {:>10.2} {:>9} {:>9.0} {:>12.7}  {}",
        parts.first().unwrap_or(&""),
        parts.get(1).unwrap_or(&""),
        v.get("edges")
            .and_then(Value::as_u64)
            .map(|e| e.to_string())
            .unwrap_or_default(),
        v.get("method")
            .and_then(Value::as_str)
            .unwrap_or(parts.get(2).unwrap_or(&"")),
        num("time_s"),
        num("cpu_s"),
        iters,
        num("peak_mb"),
        num("lambda_min"),
        status
    );
}
