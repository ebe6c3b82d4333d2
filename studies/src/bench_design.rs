//! `skein bench-design`: time the gain designer over formation sizes, shapes and graphs.
//!
//! Every case runs in a child process (this binary, `bench-design --case SPEC`) so that the
//! peak resident memory (VmHWM from /proc/self/status) belongs to that case alone, and a
//! case that runs past `--timeout` can be killed without losing the others.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use std::fmt::Write as _;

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
    /// Point clouds for the 6-NN cases (see `shape_points`): knn6 (a box half as tall as
    /// wide, the historical rows), cube, slab, shell, clustered.
    #[arg(long, value_delimiter = ',', default_value = "knn6")]
    pub shapes: Vec<String>,
    /// Give every design this time limit, seconds (the best certified gain when it runs out).
    #[arg(long)]
    pub time_limit: Option<f64>,
    /// Also write every case's formation as a TOML file into this directory (for
    /// `skein design`).
    #[arg(long)]
    pub formations: Option<PathBuf>,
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
    /// Internal: run one case (`SHAPE:N:METHOD[:LIMIT_S]` or `complete:N:METHOD`) and print JSON.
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

/// The 6-NN point clouds, about one agent per m^3 (the slab and the shell per m^2 of a
/// 1 m thick layer), fixed seed per (shape, n):
/// - `knn6`: a box half as tall as wide (the rows recorded before the shapes existed);
/// - `cube`: uniform in a cube;
/// - `slab`: a flat 1 m thick layer, as wide as it needs to be;
/// - `shell`: a 1 m thick spherical shell;
/// - `clustered`: 80% of the agents in Gaussian clusters of about 50 (sigma 1 m) around
///   centres spread through a cube, 20% uniform in it, which joins the clusters.
pub fn shape_points(shape: &str, n: usize) -> Option<Vec<[f64; 3]>> {
    let mut rng = Lcg::new(shape_seed(shape), n);
    let nf = n as f64;
    Some(match shape {
        "knn6" => return Some(random_points(n, 2024)),
        "cube" => {
            let a = 0.5 * nf.cbrt();
            (0..n)
                .map(|_| [a * rng.next(), a * rng.next(), a * rng.next()])
                .collect()
        }
        "slab" => {
            let a = 0.5 * nf.sqrt();
            (0..n)
                .map(|_| [a * rng.next(), a * rng.next(), 0.5 * rng.next()])
                .collect()
        }
        "shell" => {
            // Area 4 pi R^2 = n m^2; radius uniform in the layer, direction uniform.
            let r0 = (nf / (4.0 * std::f64::consts::PI)).sqrt().max(1.0);
            (0..n)
                .map(|_| loop {
                    let v = [rng.next(), rng.next(), rng.next()];
                    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    if len > 1e-3 && len <= 1.0 {
                        let r = r0 + 0.5 * rng.next();
                        break [r * v[0] / len, r * v[1] / len, r * v[2] / len];
                    }
                })
                .collect()
        }
        "clustered" => {
            let a = 0.5 * nf.cbrt() * 1.5;
            let clusters = (n / 50).max(2);
            let centres: Vec<[f64; 3]> = (0..clusters)
                .map(|_| [0.7 * a * rng.next(), 0.7 * a * rng.next(), 0.7 * a * rng.next()])
                .collect();
            (0..n)
                .map(|i| {
                    if i % 5 == 4 {
                        [a * rng.next(), a * rng.next(), a * rng.next()]
                    } else {
                        let c = centres[i % clusters];
                        [c[0] + rng.gauss(), c[1] + rng.gauss(), c[2] + rng.gauss()]
                    }
                })
                .collect()
        }
        _ => return None,
    })
}

fn shape_seed(shape: &str) -> u64 {
    shape
        .bytes()
        .fold(2024u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64))
}

/// The same 64-bit LCG as `random_points`, uniform on [-1, 1).
struct Lcg(u64);

impl Lcg {
    fn new(seed: u64, n: usize) -> Lcg {
        Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ n as u64)
    }
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    /// Standard normal (Box-Muller).
    fn gauss(&mut self) -> f64 {
        let u = 0.5 * (self.next() + 1.0);
        let v = 0.5 * (self.next() + 1.0);
        (-2.0 * (1.0 - u).ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

pub fn formation(kind: &str, n: usize) -> anyhow::Result<Formation> {
    if kind == "complete" {
        return Ok(Formation::complete(
            &format!("rand{n}-complete"),
            random_points(n, 2024),
        )?);
    }
    let Some(pts) = shape_points(kind, n) else {
        bail!("unknown case kind {kind} (expected complete, knn6, cube, slab, shell or clustered)")
    };
    let name = if kind == "knn6" {
        format!("rand{n}-knn6")
    } else {
        format!("{kind}{n}-knn6")
    };
    Ok(Formation::knn(&name, pts, 6.min(n - 1))?)
}

/// The formation as a TOML file `skein design` reads (explicit edges, so the file is the
/// case whatever the loader's k-NN tie-breaking).
pub fn formation_toml(f: &Formation) -> String {
    let mut s = format!("name = \"{}\"\npoints = [\n", f.name);
    for p in &f.points {
        let _ = writeln!(s, "  [{:?}, {:?}, {:?}],", p[0], p[1], p[2]);
    }
    s.push_str("]\nedges = [\n");
    for e in &f.edges {
        let _ = writeln!(s, "  [{}, {}],", e.0, e.1);
    }
    s.push_str("]\n");
    s
}

fn run_case(spec: &str) -> anyhow::Result<Value> {
    let parts: Vec<&str> = spec.split(':').collect();
    if !(3..=4).contains(&parts.len()) {
        bail!("case must be KIND:N:METHOD[:LIMIT_S], got {spec}");
    }
    let n: usize = parts[1].parse().context("N")?;
    let method: Method = parts[2].parse().map_err(|e: String| anyhow::anyhow!(e))?;
    let time_limit = match parts.get(3) {
        Some(s) => {
            let v: f64 = s.parse().context("LIMIT_S")?;
            Some(Duration::try_from_secs_f64(v).context("LIMIT_S")?)
        }
        None => None,
    };
    let f = formation(parts[0], n)?;
    let start = Instant::now();
    let result = design(
        &f,
        &DesignOptions {
            method,
            time_limit,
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
                "bound": r.bound, "gap": r.gap(), "limited": r.limited,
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
    let mut kinds = vec![("complete".to_string(), &a.complete_sizes)];
    for shape in &a.shapes {
        if shape_points(shape, 3).is_none() {
            bail!("unknown shape {shape} (expected knn6, cube, slab, shell or clustered)");
        }
        kinds.push((shape.clone(), &a.knn_sizes));
    }
    let limit = a.time_limit.map(|s| format!(":{s}")).unwrap_or_default();
    for (kind, sizes) in &kinds {
        for &n in sizes.iter() {
            if let Some(dir) = &a.formations {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                let f = formation(kind, n)?;
                let path = dir.join(format!("{}.toml", f.name));
                std::fs::write(&path, formation_toml(&f))
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            let mut methods = a.methods.clone();
            if n <= a.split_up_to && !methods.iter().any(|m| m == "split") {
                methods.push("split".into());
            }
            for m in methods {
                // Limits are for the interior-point solver only.
                let lim = if m == "split" || m == "monolithic" {
                    ""
                } else {
                    limit.as_str()
                };
                cases.push(format!("{kind}:{n}:{m}{lim}"));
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
        "{:<10} {:>5} {:>6} {:>10} {:>10} {:>10} {:>9} {:>9} {:>12} {:>8}  status",
        "graph", "n", "edges", "method", "wall s", "cpu s", "iters", "peak MB", "lambda_min", "gap"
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
    let gap = v
        .get("gap")
        .and_then(Value::as_f64)
        .map(|g| format!("{g:.1e}"))
        .unwrap_or_default();
    let status = match v.get("limited").and_then(Value::as_str) {
        Some(l) => format!("{status} ({l})"),
        None => status,
    };
    println!(
        "{:<10} {:>5} {:>6} {:>10} {:>10.3} {:>10.2} {:>9} {:>9.0} {:>12.7} {:>8}  {}",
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
        gap,
        status
    );
}
