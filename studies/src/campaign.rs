//! `skein campaign`: many seeded random missions, to measure safety with numbers.
//!
//! Mission k (seed = `--seed` + k) draws 6..=16 agents, a random 3D formation whose points
//! respect the avoidance geometry (no two desired points inside each other's safety
//! cylinder: the formation must be reachable without violating the rule), a sparse graph
//! (each agent linked to its few nearest, made connected; the designer rejects the graphs
//! that admit no stabilising gain, and those draws are skipped and counted), random start
//! positions in the air and sensing noise. Each mission runs in lock-step with collision
//! avoidance on, as real processes (`skein run`'s machinery) or, with `--in-process`, in
//! this process on `--jobs` threads (bit-identical outcomes, tens of times faster). The
//! table reports collisions (centres closer than 2 x vehicle radius), convergence,
//! gridlock, the smallest separation seen and the time to converge, overall and by size.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use anyhow::Context;
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skein_config::Scenario;
use skein_designer::{design_with_min_lambda, DesignOptions};
use skein_protocol::Summary;

use crate::mission::{fly, Mode};

#[derive(Args)]
pub struct CampaignArgs {
    /// Number of missions to fly (designer rejections do not count).
    #[arg(long, default_value_t = 200)]
    pub missions: u64,
    /// Output directory: one directory per mission, campaign.json and campaign.md.
    #[arg(long)]
    pub out: PathBuf,
    /// First seed (mission k uses seed + k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fewest and most agents per mission.
    #[arg(long, default_value_t = 6)]
    pub min_agents: usize,
    #[arg(long, default_value_t = 16)]
    pub max_agents: usize,
    /// Avoidance mode for every agent: cylinder, grid or sphere; `off` flies without
    /// avoidance (for comparison).
    #[arg(long, default_value = "cylinder", value_parser = ["cylinder", "grid", "sphere", "off"])]
    pub avoidance: String,
    /// What a vehicle stopped by avoidance does: `none` waits (the paper), `climb` climbs
    /// over (docs/SAFETY.md). Default: the scenario default (climb).
    #[arg(long, value_parser = ["none", "climb"])]
    pub escape: Option<String>,
    /// Scale-term gain relative to lambda_min (as `skein design --scale-gain`).
    #[arg(long, default_value_t = DesignOptions::default().scale_gain)]
    pub scale_gain: f64,
    /// Vertical-offset term gain relative to lambda_min (as `skein design --vertical-gain`).
    #[arg(long, default_value_t = DesignOptions::default().vertical_gain)]
    pub vertical_gain: f64,
    /// The designer adds sensing edges (shortest first) until the gain's trace-normalised
    /// lambda_min reaches this (0: fly the drawn graph as it is).
    #[arg(long, default_value_t = 0.3)]
    pub min_lambda: f64,
    /// Start every vehicle on the ground (same box, z = 0) and take off to 1.5 m before the
    /// formation phase, instead of random starts in the air.
    #[arg(long)]
    pub ground_starts: bool,
    /// Land every mission at the end (the ground station's ordered landing), so collisions
    /// count from the start to the ground; without it missions end in the air.
    #[arg(long)]
    pub land: bool,
    /// Formation-phase length (simulated seconds); missions end earlier once converged.
    #[arg(long, default_value_t = 120.0)]
    pub duration_s: f64,
    /// Fly every mission in this process (the closed loop without processes or router).
    #[arg(long)]
    pub in_process: bool,
    /// In-process: missions flown at once (default: one per core). Process missions are
    /// flown one at a time, since each already uses every core.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Formations: `random` points (the default), or `mixed`: each mission draws one of
    /// random points, stacked layers (two or three layers 0.9 m apart, points stacked over
    /// one another), a spherical shell, or a jittered 3D lattice.
    #[arg(long, default_value = "random", value_parser = ["random", "mixed"])]
    pub shapes: String,
    /// Sensing graphs: `knn` (each agent to its 3-5 nearest, the default), or `mixed`: each
    /// mission draws k-NN with k = 4-6, or a range-limited graph (every pair within a
    /// radius: the median distance to the 4th-6th nearest). Both are then made connected.
    #[arg(long, default_value = "knn", value_parser = ["knn", "mixed"])]
    pub graph: String,
    /// Assemble every formation this much larger first, then close in to its own size
    /// (`[steering] assemble_scale`, Skein's extension; 1: off, the formation's own size).
    #[arg(long, default_value_t = 1.0)]
    pub assemble_scale: f64,
    /// Closing-in rate after assembling wide, scale units per second.
    #[arg(long, default_value_t = 0.03)]
    pub assemble_rate: f64,
}

/// Which formation a mission drew (`--shapes mixed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Random,
    Layers,
    Shell,
    Lattice,
}

impl Shape {
    fn name(self) -> &'static str {
        match self {
            Shape::Random => "random",
            Shape::Layers => "layers",
            Shape::Shell => "shell",
            Shape::Lattice => "lattice",
        }
    }
}

/// One drawn mission, before it is flown.
struct Draw {
    n: usize,
    points: Vec<[f64; 3]>,
    edges: Vec<[usize; 2]>,
    noise: f64,
    shape: Shape,
    /// `knn` or `range`.
    graph: &'static str,
}

/// Points of a structured formation (`--shapes mixed`), each pair outside the other's
/// safety region (`h_gap` horizontally or `v_gap` vertically), like the random ones.
fn structured(rng: &mut ChaCha8Rng, n: usize, shape: Shape, h_gap: f64, v_gap: f64) -> Vec<[f64; 3]> {
    let fits = |pts: &[[f64; 3]], p: &[f64; 3]| {
        pts.iter()
            .all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= h_gap || (p[2] - q[2]).abs() >= v_gap)
    };
    match shape {
        Shape::Layers => {
            // Two or three layers 0.9 m apart; a layer's points on a jittered grid 0.8 m
            // apart, and every layer over the same grid, so points stack.
            let layers = rng.gen_range(2..=3usize).min(n);
            let per = n.div_ceil(layers);
            let cols = (per as f64).sqrt().ceil() as usize;
            let mut pts = Vec::with_capacity(n);
            for k in 0..n {
                let (l, c) = (k / per, k % per);
                pts.push([0.8 * (c % cols) as f64, 0.8 * (c / cols) as f64, 0.9 * l as f64]);
            }
            pts
        }
        Shape::Shell => {
            // On a sphere big enough for n points at the horizontal gap.
            let r = 0.45 * (n as f64).sqrt().max(1.5);
            let mut pts: Vec<[f64; 3]> = Vec::with_capacity(n);
            let mut tries = 0;
            while pts.len() < n {
                tries += 1;
                if tries % 5000 == 0 {
                    pts.clear();
                }
                let (z, a): (f64, f64) = (
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.0..std::f64::consts::TAU),
                );
                let s = (1.0 - z * z).sqrt();
                let p = [r * s * a.cos(), r * s * a.sin(), r * (z + 1.0)];
                if fits(&pts, &p) {
                    pts.push(p);
                }
            }
            pts
        }
        Shape::Lattice => {
            // A jittered cubic lattice, 0.9 m in every direction.
            let side = (n as f64).cbrt().ceil() as usize;
            (0..n)
                .map(|k| {
                    let (i, j, l) = (k % side, (k / side) % side, k / (side * side));
                    let jit = |rng: &mut ChaCha8Rng| rng.gen_range(-0.04..0.04);
                    [
                        0.9 * i as f64 + jit(rng),
                        0.9 * j as f64 + jit(rng),
                        0.9 * l as f64 + jit(rng).abs(),
                    ]
                })
                .collect()
        }
        Shape::Random => unreachable!("random points are drawn by `draw`"),
    }
}

/// Desired points: horizontal spacing at least `h_gap` or vertical spacing at least
/// `v_gap` for every pair (outside each other's safety region, with a margin).
fn draw(rng: &mut ChaCha8Rng, n: usize, h_gap: f64, v_gap: f64, a: &CampaignArgs) -> Draw {
    // The default draws (random points, 3-5-NN) take exactly the random numbers they took
    // before the options existed, so earlier campaigns repeat.
    let shape = if a.shapes == "mixed" {
        [Shape::Random, Shape::Layers, Shape::Shell, Shape::Lattice][rng.gen_range(0..4usize)]
    } else {
        Shape::Random
    };
    let side = 1.2 * (n as f64).sqrt();
    let mut points: Vec<[f64; 3]> = if shape == Shape::Random {
        Vec::with_capacity(n)
    } else {
        structured(rng, n, shape, h_gap, v_gap)
    };
    while points.len() < n {
        let p = [
            rng.gen_range(-side / 2.0..side / 2.0),
            rng.gen_range(-side / 2.0..side / 2.0),
            rng.gen_range(0.0..1.5),
        ];
        let ok = points.iter().all(|q| {
            let h = (p[0] - q[0]).hypot(p[1] - q[1]);
            h >= h_gap || (p[2] - q[2]).abs() >= v_gap
        });
        if ok {
            points.push(p);
        }
    }
    // Sparse graph: each agent to its k nearest (or every pair within a range), then join
    // components nearest-first.
    let (k, range) = if a.graph == "mixed" {
        (rng.gen_range(4..=6usize).min(n - 1), rng.gen_bool(0.5))
    } else {
        (rng.gen_range(3..=5usize).min(n - 1), false)
    };
    let mut edges: Vec<[usize; 2]> = Vec::new();
    let d = |a: &[f64; 3], b: &[f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let nearest: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            let mut others: Vec<usize> = (0..n).filter(|&j| j != i).collect();
            others.sort_by(|&a, &b| d(&points[i], &points[a]).total_cmp(&d(&points[i], &points[b])));
            others
        })
        .collect();
    if range {
        // A sensor's range: the median distance to the k-th nearest.
        let mut kth: Vec<f64> = (0..n)
            .map(|i| d(&points[i], &points[nearest[i][k - 1]]))
            .collect();
        kth.sort_by(f64::total_cmp);
        let r = kth[n / 2];
        for i in 0..n {
            for j in i + 1..n {
                if d(&points[i], &points[j]) <= r {
                    edges.push([i, j]);
                }
            }
        }
    } else {
        for (i, others) in nearest.iter().enumerate() {
            for &j in others.iter().take(k) {
                let e = [i.min(j), i.max(j)];
                if !edges.contains(&e) {
                    edges.push(e);
                }
            }
        }
    }
    loop {
        let comp = components(n, &edges);
        if comp.iter().all(|&c| c == comp[0]) {
            break;
        }
        let mut best = (f64::INFINITY, 0, 0);
        for i in 0..n {
            for j in 0..n {
                if comp[i] == comp[0] && comp[j] != comp[0] && d(&points[i], &points[j]) < best.0 {
                    best = (d(&points[i], &points[j]), i, j);
                }
            }
        }
        edges.push([best.1.min(best.2), best.1.max(best.2)]);
    }
    edges.sort();
    Draw {
        n,
        points,
        edges,
        noise: rng.gen_range(0.0..0.01),
        shape,
        graph: if range { "range" } else { "knn" },
    }
}

fn components(n: usize, edges: &[[usize; 2]]) -> Vec<usize> {
    let mut c: Vec<usize> = (0..n).collect();
    let mut changed = true;
    while changed {
        changed = false;
        for &[a, b] in edges {
            let m = c[a].min(c[b]);
            if c[a] != m || c[b] != m {
                c[a] = m;
                c[b] = m;
                changed = true;
            }
        }
    }
    c
}

fn write_files(dir: &Path, k: u64, seed: u64, dr: &Draw, a: &CampaignArgs) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let pts: Vec<String> = dr
        .points
        .iter()
        .map(|p| format!("[{:.4}, {:.4}, {:.4}]", p[0], p[1], p[2]))
        .collect();
    let edges: Vec<String> = dr.edges.iter().map(|e| format!("[{}, {}]", e[0], e[1])).collect();
    std::fs::write(
        dir.join("formation.toml"),
        format!(
            "name = \"campaign-{k}\"\npoints = [{}]\nedges = [{}]\n",
            pts.join(", "),
            edges.join(", ")
        ),
    )?;
    let side = 2.0 * (dr.n as f64).sqrt();
    // The swarm holds its centroid, so a formation taller than the random points' 1.5 m
    // (a shell, a tall lattice) starts that much higher, or its lowest points would be
    // under the floor. Random formations are never taller: their starts do not move.
    let (zmin, zmax) = dr
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p[2]), b.max(p[2]))
        });
    // Assembling wide makes the formation that much taller while it assembles.
    let assemble = a.assemble_scale.max(1.0);
    let lift = ((zmax - zmin) * assemble - 1.5).max(0.0);
    let scenario = format!(
        "# campaign mission {k}: {n} agents, {e} edges, {shape} formation, {graph} graph\n\
         formation = \"formation.toml\"\nduration_s = {dur}\nseed = {seed}\n\n\
         [start]\nrandom = {{ min = [{lo}, {lo}, {zlo}], max = [{hi}, {hi}, {zhi}], min_separation = 0.6 }}\n\n\
         [vehicle]\nmodel = \"kinematic\"\nmax_speed = 0.5\nradius = 0.1\n\n\
         [sensing]\nnoise_std = {noise:.4}\nyaw = \"random\"\n\n\
         [avoidance]\n{avoid}\n\n\
         [clock]\nmode = \"lockstep\"\nrate_hz = 50.0\nstep_timeout_s = 2.0\n\n\
         [mission]\ntakeoff_height = {takeoff}\nland = {land}\nhold_converged_s = 3.0\n{steering}",
        n = dr.n,
        steering = if assemble > 1.0 {
            format!(
                "\n[steering]\nassemble_scale = {}\nassemble_rate = {}\n",
                a.assemble_scale, a.assemble_rate
            )
        } else {
            String::new()
        },
        e = dr.edges.len(),
        shape = dr.shape.name(),
        graph = dr.graph,
        dur = a.duration_s,
        lo = -side / 2.0,
        hi = side / 2.0,
        noise = dr.noise,
        land = a.land,
        // On the ground: every vehicle takes off straight up to 1.5 m first.
        zlo = if a.ground_starts { 0.0 } else { 0.5 + lift },
        zhi = if a.ground_starts { 0.0 } else { 3.0 + lift },
        takeoff = if a.ground_starts { 1.5 + lift } else { 0.0 },
        avoid = match (a.avoidance.as_str(), &a.escape) {
            ("off", _) => "enabled = false".to_owned(),
            (m, Some(e)) => format!("mode = \"{m}\"\nescape = \"{e}\""),
            (m, None) => format!("mode = \"{m}\""),
        },
    );
    let p = dir.join("scenario.toml");
    std::fs::write(&p, scenario)?;
    Ok(p)
}

struct Row {
    seed: u64,
    n: usize,
    /// Sensing edges flown, and how many of them the designer added to the drawn graph.
    edges: usize,
    added: usize,
    lambda_min: f64,
    shape: Shape,
    graph: &'static str,
    s: Summary,
}

/// What became of one draw.
enum Attempt {
    /// The designer found no stabilising gain for the drawn graph: skipped, as a user would.
    Rejected,
    /// The mission could not run (a failure of the stack, not a skip).
    Failed(String),
    Flown(Box<Row>),
}

/// Draw, design and fly the mission of `seed`.
fn attempt(a: &CampaignArgs, seed: u64) -> anyhow::Result<Attempt> {
    // Desired points at least this far apart horizontally, or this far vertically: outside
    // each other's safety cylinder (radius 0.45, height 1.0) by a margin.
    let (h_gap, v_gap) = (0.7, 0.8);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = rng.gen_range(a.min_agents..=a.max_agents);
    let mut dr = draw(&mut rng, n, h_gap, v_gap, a);
    let drawn_edges = dr.edges.len();
    let dir = a.out.join(format!("seed-{seed}"));
    let mut scenario_path = write_files(&dir, seed, seed, &dr, a)?;
    let mut scenario = Scenario::load(&scenario_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let opts = DesignOptions {
        scale_gain: a.scale_gain,
        vertical_gain: a.vertical_gain,
        ..DesignOptions::default()
    };
    let gains = match design_with_min_lambda(&scenario.formation, &opts, a.min_lambda) {
        Ok(d) => {
            if !d.added.is_empty() {
                // The designer chose a denser sensing graph: the mission flies it.
                dr.edges.extend(d.added.iter().map(|&(i, j)| [i, j]));
                dr.edges.sort();
                scenario_path = write_files(&dir, seed, seed, &dr, a)?;
                scenario = Scenario::load(&scenario_path).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            d.design.gains
        }
        Err(e) => {
            std::fs::write(dir.join("rejected.txt"), format!("{e}\n"))?;
            let _ = std::fs::rename(&dir, a.out.join(format!("rejected-seed-{seed}")));
            return Ok(Attempt::Rejected);
        }
    };
    let gains_lambda = gains.lambda_min;
    let gains_path = dir.join("gains.json");
    gains.write(&gains_path)?;
    let mode = Mode::from_flag(a.in_process);
    match fly(scenario, &gains_path, &dir.join("run"), mode) {
        Ok(s) => Ok(Attempt::Flown(Box::new(Row {
            seed,
            n,
            edges: dr.edges.len(),
            added: dr.edges.len() - drawn_edges,
            lambda_min: gains_lambda,
            shape: dr.shape,
            graph: dr.graph,
            s,
        }))),
        Err(e) => Ok(Attempt::Failed(format!("seed {seed}: {e:#}"))),
    }
}

fn print_row(k: usize, r: &Row) {
    let s = &r.s;
    println!(
        "{:>4} {:>5} {:>3} {:>5} {:>9} {:>8.3} {:>8} {:>9.3} {:>7} {:>8}",
        k,
        r.seed,
        r.n,
        r.edges,
        s.converged,
        s.formation_error * 100.0,
        s.time_to_converge_s.map_or("-".into(), |t| format!("{t:.1}")),
        s.min_separation_m,
        s.collisions,
        s.gridlock
    );
}

/// Quantile `p` of sorted values (NaN for none).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// One line of the table for a group of missions.
fn band_line(label: &str, rows: &[&Row]) -> String {
    let m = rows.len();
    let conv = rows.iter().filter(|r| r.s.converged).count();
    let success = rows.iter().filter(|r| r.s.success).count();
    let grid = rows.iter().filter(|r| r.s.gridlock).count();
    let collisions: u64 = rows.iter().map(|r| r.s.collisions).sum();
    let ground: u64 = rows.iter().map(|r| r.s.ground_contacts).sum();
    let min_sep = rows
        .iter()
        .map(|r| r.s.min_separation_m)
        .fold(f64::INFINITY, f64::min);
    let mut t: Vec<f64> = rows.iter().filter_map(|r| r.s.time_to_converge_s).collect();
    t.sort_by(f64::total_cmp);
    format!(
        "| {label} | {m} | {conv} ({:.1}%) | {success} | {collisions} | {ground} | {min_sep:.3} m | {grid} | {:.1} s | {:.1} s |",
        100.0 * conv as f64 / m.max(1) as f64,
        quantile(&t, 0.5),
        quantile(&t, 0.95),
    )
}

pub fn main(a: CampaignArgs) -> anyhow::Result<ExitCode> {
    if a.min_agents < 3 || a.max_agents < a.min_agents {
        eprintln!("skein campaign: need 3 <= --min-agents <= --max-agents");
        return Ok(ExitCode::from(2));
    }
    if !((1.0..=3.0).contains(&a.assemble_scale) && a.assemble_rate > 0.0 && a.assemble_rate.is_finite()) {
        eprintln!("skein campaign: --assemble-scale must be in [1, 3] and --assemble-rate positive");
        return Ok(ExitCode::from(2));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mode = Mode::from_flag(a.in_process);
    let jobs = match mode {
        Mode::Processes => 1,
        Mode::InProcess => a
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1),
    };
    println!(
        "{:>4} {:>5} {:>3} {:>5} {:>9} {:>8} {:>8} {:>9} {:>7} {:>8}",
        "k", "seed", "n", "edges", "converged", "error%", "t_conv", "min_sep", "collis", "gridlock"
    );
    let mut rows: Vec<Row> = Vec::new();
    let mut rejected = 0u64;
    let mut failed: Vec<String> = Vec::new();
    let mut next_seed = a.seed;
    let wall0 = std::time::Instant::now();
    // Draws are independent: fly them in batches of `jobs` threads, then take the results
    // in seed order, so the table is the same whatever the number of jobs.
    while (rows.len() as u64) < a.missions {
        let want = a.missions - rows.len() as u64;
        let batch = if jobs == 1 {
            1
        } else {
            (want as usize).clamp(jobs, 4 * jobs) as u64
        };
        let seeds: Vec<u64> = (next_seed..next_seed + batch).collect();
        next_seed += batch;
        let results: Mutex<Vec<(u64, anyhow::Result<Attempt>)>> = Mutex::new(Vec::new());
        let cursor = AtomicU64::new(0);
        std::thread::scope(|scope| {
            for _ in 0..jobs.min(seeds.len()) {
                scope.spawn(|| loop {
                    let i = cursor.fetch_add(1, Ordering::Relaxed) as usize;
                    let Some(&seed) = seeds.get(i) else { break };
                    let r = attempt(&a, seed);
                    results.lock().unwrap_or_else(|e| e.into_inner()).push((seed, r));
                });
            }
        });
        let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
        results.sort_by_key(|(seed, _)| *seed);
        for (_, r) in results {
            if rows.len() as u64 >= a.missions {
                break;
            }
            match r? {
                Attempt::Rejected => rejected += 1,
                Attempt::Failed(msg) => {
                    eprintln!("skein campaign: {msg}");
                    failed.push(msg);
                }
                Attempt::Flown(row) => {
                    print_row(rows.len(), &row);
                    rows.push(*row);
                }
            }
        }
        if !failed.is_empty() && failed.len() as u64 >= a.missions {
            break;
        }
    }
    let wall = wall0.elapsed().as_secs_f64();
    let all: Vec<&Row> = rows.iter().collect();
    let m = rows.len() as f64;
    let conv = rows.iter().filter(|r| r.s.converged).count();
    let success = rows.iter().filter(|r| r.s.success).count();
    let forced: u64 = rows.iter().map(|r| r.s.landing_forced).sum();
    let grid = rows.iter().filter(|r| r.s.gridlock).count();
    let grid_any = rows.iter().filter(|r| r.s.gridlock_events > 0).count();
    let colliding = rows.iter().filter(|r| r.s.collisions > 0).count();
    let collisions: u64 = rows.iter().map(|r| r.s.collisions).sum();
    let ground: u64 = rows.iter().map(|r| r.s.ground_contacts).sum();
    let min_sep = rows
        .iter()
        .map(|r| r.s.min_separation_m)
        .fold(f64::INFINITY, f64::min);
    let late: u64 = rows.iter().map(|r| r.s.late_steps).sum();
    let mut t_conv: Vec<f64> = rows.iter().filter_map(|r| r.s.time_to_converge_s).collect();
    t_conv.sort_by(f64::total_cmp);
    let (median, p95) = (quantile(&t_conv, 0.5), quantile(&t_conv, 0.95));
    let mut bands = String::from(
        "| agents | missions | converged | success | collisions | ground contacts | smallest separation | gridlock | median t_conv | p95 t_conv |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    // Size bands of at most 5 agents each.
    let mut lo = a.min_agents;
    while lo <= a.max_agents {
        let hi = (lo + 4).min(a.max_agents);
        let band: Vec<&Row> = rows.iter().filter(|r| (lo..=hi).contains(&r.n)).collect();
        if !band.is_empty() {
            bands.push_str(&band_line(&format!("{lo}-{hi}"), &band));
            bands.push('\n');
        }
        lo = hi + 1;
    }
    bands.push_str(&band_line("all", &all));
    bands.push('\n');
    // The same by formation and by graph, where a mission could draw more than one kind.
    let mut kinds = String::new();
    if a.shapes == "mixed" || a.graph == "mixed" {
        kinds.push_str(
            "\n| formation, graph | missions | converged | success | collisions | ground contacts | smallest separation | gridlock | median t_conv | p95 t_conv |\n\
             |---|---|---|---|---|---|---|---|---|---|\n",
        );
        for shape in [Shape::Random, Shape::Layers, Shape::Shell, Shape::Lattice] {
            let group: Vec<&Row> = rows.iter().filter(|r| r.shape == shape).collect();
            if !group.is_empty() {
                kinds.push_str(&band_line(shape.name(), &group));
                kinds.push('\n');
            }
        }
        for graph in ["knn", "range"] {
            let group: Vec<&Row> = rows.iter().filter(|r| r.graph == graph).collect();
            if !group.is_empty() {
                kinds.push_str(&band_line(&format!("{graph} graph"), &group));
                kinds.push('\n');
            }
        }
    }
    bands.push_str(&kinds);
    let table = format!(
        "| quantity | value |\n|---|---|\n\
         | missions flown | {} ({} designer rejections skipped, {} failed to run) |\n\
         | agents per mission | {}..={} |\n\
         | law | paper's law (2) + Skein's vertical-offset term |\n\
         | avoidance | {}, escape {} |\n\
         | assembly | {} |\n\
         | formations | {} |\n\
         | graph | drawn {}, then edges added to lambda_min >= {} ({} missions, {} edges) |\n\
         | mode | {} |\n\
         | collisions (centres < 2 x 0.1 m) | **{collisions}** in {colliding} missions |\n\
         | ground contacts | {ground} |\n\
         | smallest separation seen | {min_sep:.3} m |\n\
         | converged (error < 1%) | {conv}/{} ({:.1}%) |\n\
         | success (converged, no collision, no ground contact) | {success}/{} |\n\
         | landing | {} ({forced} forced releases) |\n\
         | gridlock at the end | {grid}/{} ({:.1}%) |\n\
         | gridlock at some point | {grid_any}/{} |\n\
         | time to converge (simulated) | median {median:.1} s, p95 {p95:.1} s |\n\
         | lock-step late steps | {late} |\n\
         | wall time | {wall:.0} s ({} job(s)) |\n\n{bands}",
        rows.len(),
        rejected,
        failed.len(),
        a.min_agents,
        a.max_agents,
        a.avoidance,
        a.escape.as_deref().unwrap_or("default"),
        if a.assemble_scale > 1.0 {
            format!(
                "wide: at {} x the formation's size, then closing in at {}/s (Skein's extension)",
                a.assemble_scale, a.assemble_rate
            )
        } else {
            "at the formation's own size".to_owned()
        },
        if a.shapes == "mixed" {
            "mixed: random points, stacked layers, spherical shells, lattices"
        } else {
            "random points"
        },
        if a.graph == "mixed" {
            "4-6 nearest or range-limited"
        } else {
            "3-5 nearest"
        },
        a.min_lambda,
        rows.iter().filter(|r| r.added > 0).count(),
        rows.iter().map(|r| r.added).sum::<usize>(),
        mode.name(),
        rows.len(),
        100.0 * conv as f64 / m.max(1.0),
        rows.len(),
        rows.first().map_or("-", |r| r.s.landing.as_str()),
        rows.len(),
        100.0 * grid as f64 / m.max(1.0),
        rows.len(),
        jobs,
    );
    println!("\n{table}");
    let runs: Vec<serde_json::Value> = rows
        .iter()
        .enumerate()
        .map(|(k, r)| {
            serde_json::json!({
                "mission": k, "seed": r.seed, "agents": r.n, "edges": r.edges,
                "formation": r.shape.name(), "graph": r.graph,
                "edges_added": r.added, "lambda_min": r.lambda_min,
                "converged": r.s.converged, "success": r.s.success, "formation_error": r.s.formation_error,
                "landing": r.s.landing, "landing_forced": r.s.landing_forced,
                "time_to_converge_s": r.s.time_to_converge_s, "min_separation_m": r.s.min_separation_m,
                "collisions": r.s.collisions, "ground_contacts": r.s.ground_contacts,
                "gridlock": r.s.gridlock, "gridlock_events": r.s.gridlock_events,
                "late_steps": r.s.late_steps, "wall_time_s": r.s.wall_time_s,
                "final_positions": r.s.final_positions,
            })
        })
        .collect();
    let json = serde_json::json!({
        "missions": rows.len(), "rejected": rejected, "failed": failed,
        "avoidance": a.avoidance, "escape": a.escape, "assemble_scale": a.assemble_scale, "min_lambda": a.min_lambda, "mode": mode.name(), "jobs": jobs,
        "converged": conv, "success": success, "landing_forced": forced, "gridlock": grid, "gridlock_any": grid_any,
        "collisions": collisions, "missions_with_collisions": colliding, "ground_contacts": ground,
        "min_separation_m": min_sep, "median_time_to_converge_s": median, "p95_time_to_converge_s": p95,
        "wall_time_s": wall, "runs": runs,
    });
    std::fs::write(
        a.out.join("campaign.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    std::fs::write(a.out.join("campaign.md"), table)?;
    Ok(if collisions == 0 && failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}
