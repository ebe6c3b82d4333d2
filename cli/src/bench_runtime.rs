//! `skein bench`: runtime speed and footprint, measured against Zenoh itself.
//!
//! Everything runs on this machine, over loopback. Round trips and footprints go through a
//! Zenoh router inside this process; missions run exactly as `skein run` does, through
//! `skein-router` (its own process, with the access-control list and logins):
//!
//! 1. **Round trip, bare Zenoh**: `skein-echo ping` -> router -> `skein-echo echo` -> router
//!    -> ping. Both are separate client processes opened with `skein-bus`, like the agent.
//! 2. **Round trip, agent**: the same ping, the same request bytes (a `Sensing` message with
//!    4 neighbours), answered by a real `skein-agent` process (decode, checks, control law,
//!    avoidance, encode, publish).
//! 3. **Footprint**: RSS and threads from `/proc/PID/status` of an idle agent and of
//!    `skein-echo idle` (a bare client session), both connected to the router.
//! 4. **Compute per control step** in-process, against the number of neighbours: decoding
//!    and checking a measurement (`Intake::accept`), the law with avoidance
//!    (`Controller::step`) and encoding the command.
//! 5. **Lock-step**: whole missions with N agent processes at 100 Hz; steps per second and
//!    the real-time factor (simulated seconds per wall second).
//! 6. **Real time** at 50 Hz: command lateness and missed steps, as the world measures them
//!    (`skein-sim`'s `timing` module defines both precisely).
//! 7. **The floor**: the largest lock-step mission and the real-time mission again, with
//!    every agent replaced by `skein-echo reflex`, a bare client that answers each
//!    measurement with a zero command. What is left is the cost of one Zenoh client process
//!    per agent, the router and the world: the limit no agent can beat on this machine.
//!
//! Missions use a lattice formation with a complete sensing graph, whose optimal gains
//! have a closed form (`skein_designer::complete_graph_gains`), so no SDP is solved here.
//! `--knn K` flies a K-nearest-neighbour graph instead (gains from the SDP, designed here).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use clap::Args;
use serde_json::{json, Value};
use skein_agent::avoid::{AvoidOptions, Mode};
use skein_agent::control::{Controller, LawOptions};
use skein_agent::intake::{Accepted, Intake};
use skein_config::scenario::ClockMode;
use skein_config::{AgentGains, Formation, NeighborGain, Scenario};
use skein_deploy::procs::{binary, free_port, Proc};
use skein_deploy::{run_mission, MissionSpec, Transport};
use skein_designer::DesignOptions;
use skein_protocol::{CmdVel, Keys, Measurement, Sensing};

#[derive(Args)]
pub struct BenchArgs {
    /// Where to write the JSON (default: runs/bench-<unix time>/bench.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Small and fast: N = 3, 5 in lock-step, N = 5 in real time, few samples.
    #[arg(long)]
    pub quick: bool,
    /// Agent counts for the lock-step runs (default 5,20,50,100).
    #[arg(long, value_delimiter = ',')]
    pub lockstep_n: Option<Vec<usize>>,
    /// Agent count for the real-time run (default 100).
    #[arg(long)]
    pub realtime_n: Option<usize>,
    /// Round trips per ping run (default 5000).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Simulated seconds of formation flight per lock-step mission (default 5).
    #[arg(long)]
    pub lockstep_s: Option<f64>,
    /// Fly a K-nearest-neighbour sensing graph (gains from the SDP) instead of the complete
    /// graph: each measurement then carries about K neighbours instead of N - 1.
    #[arg(long, value_name = "K")]
    pub knn: Option<usize>,
    /// Simulated (= wall) seconds of the real-time mission (default 20).
    #[arg(long)]
    pub realtime_s: Option<f64>,
    /// Links between the processes and the router, each measured side by side in this run
    /// (round trips and every mission, interleaved), with the ratios to the first one. The
    /// first one also gives the single-transport figures and targets (default tcp,unix).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub transports: Option<Vec<Transport>>,
}

const SWARM: &str = "bench";
/// Lock-step control rate of the targets.
const LOCKSTEP_HZ: f64 = 100.0;
/// Real-time rate of the targets.
const REALTIME_HZ: f64 = 50.0;

pub fn main(a: BenchArgs) -> anyhow::Result<ExitCode> {
    let out = a.out.clone().unwrap_or_else(|| {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!("runs/bench-{t}/bench.json"))
    });
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
        .join(format!(
            "{}.runs",
            out.file_stem().and_then(|s| s.to_str()).unwrap_or("bench")
        ));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let lock_ns = a
        .lockstep_n
        .clone()
        .unwrap_or(if a.quick { vec![3, 5] } else { vec![5, 20, 50, 100] });
    let rt_n = a.realtime_n.unwrap_or(if a.quick { 5 } else { 100 });
    let samples = a.samples.unwrap_or(if a.quick { 300 } else { 5000 });
    let lock_s = a.lockstep_s.unwrap_or(if a.quick { 1.0 } else { 5.0 });
    let rt_s = a.realtime_s.unwrap_or(if a.quick { 2.0 } else { 20.0 });
    for &n in lock_ns.iter().chain([&rt_n]) {
        if n < 3 {
            bail!("agent counts must be at least 3, got {n}");
        }
        if a.knn.is_some_and(|k| k < 3 || k >= n) {
            bail!(
                "--knn K needs 3 <= K < N for every N, got K = {:?} with N = {n}",
                a.knn
            );
        }
    }
    let knn = a.knn;
    let load_before = loadavg();
    let started = Instant::now();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;

    let transports = a
        .transports
        .clone()
        .unwrap_or_else(|| vec![Transport::Tcp, Transport::Unix]);
    if transports.is_empty() {
        bail!("--transports needs at least one of tcp, unix");
    }
    if transports
        .iter()
        .enumerate()
        .any(|(i, t)| transports[..i].contains(t))
    {
        bail!("--transports lists a transport twice: {transports:?}");
    }
    let primary = transports[0];
    let several = transports.len() > 1;
    // "tcp  " in front of every line when several transports run side by side.
    let tag = |t: Transport| {
        if several {
            format!("[{:<4}] ", t.name())
        } else {
            String::new()
        }
    };

    println!("skein bench: load average {load_before} (2-core machines are noisy; compare ratios)");
    // 1-3: round trips and footprint, through one router, for every transport.
    let mut runs: Vec<TransportRun> = Vec::new();
    for &t in &transports {
        let w = rt.block_on(wire(&dir, samples, t, t == primary))?;
        println!(
            "  {}round trip  zenoh p50 {:7.1} us p99 {:7.1} us | agent p50 {:7.1} us p99 {:7.1} us",
            tag(t),
            f(&w.zenoh_rtt, "p50_us"),
            f(&w.zenoh_rtt, "p99_us"),
            f(&w.agent_rtt, "p50_us"),
            f(&w.agent_rtt, "p99_us")
        );
        runs.push(TransportRun::new(t, w));
    }
    let (bare, agent) = runs[0]
        .wire
        .idle
        .expect("the first transport measures the footprint");
    println!(
        "  idle        bare client {:5.1} MB {:2} threads | agent {:5.1} MB {:2} threads",
        bare.rss_mb, bare.threads, agent.rss_mb, agent.threads
    );
    // 4: compute per step.
    let compute = compute_per_step(if a.quick { 2_000 } else { 50_000 });
    for c in &compute {
        println!(
            "  compute     {:3} neighbours: decode {:6.2} us  law {:6.2} us  encode {:5.2} us  total {:6.2} us",
            c["neighbors"],
            f(c, "decode_us"),
            f(c, "law_us"),
            f(c, "encode_us"),
            f(c, "total_us")
        );
    }
    // 5: lock-step. Every transport flies each size before the next size, so a change in
    // the machine's load hits them alike.
    for &n in &lock_ns {
        for r in runs.iter_mut() {
            let tr = r.transport;
            let t = rt.block_on(mission(
                &dir,
                n,
                ClockMode::Lockstep,
                LOCKSTEP_HZ,
                lock_s,
                Variant {
                    agents: Agents::Real,
                    knn,
                    transport: tr,
                },
            ))?;
            println!(
                "  {}lock-step   N={n:3}: {:7.1} steps/s  RTF {:6.2} at {LOCKSTEP_HZ} Hz  ({} steps, world per step: sense {:.0} us, publish {:.0} us, collect {:.0} us, advance {:.0} us)",
                tag(tr),
                f(&t, "steps_per_s"),
                f(&t, "real_time_factor"),
                t["steps"],
                f(&t["phase_us"], "sense"),
                f(&t["phase_us"], "publish"),
                f(&t["phase_us"], "collect"),
                f(&t["phase_us"], "advance"),
            );
            println!(
                "              CPU per step: {} per agent, world {}, router {}",
                us(&t["cpu"], "agent_us_per_step"),
                us(&t["cpu"], "world_us_per_step"),
                us(&t["cpu"], "router_us_per_step"),
            );
            r.lockstep.push((n, t));
        }
    }
    // 6: real time.
    for r in runs.iter_mut() {
        let tr = r.transport;
        let realtime = rt.block_on(mission(
            &dir,
            rt_n,
            ClockMode::Realtime,
            REALTIME_HZ,
            rt_s,
            Variant {
                agents: Agents::Real,
                knn,
                transport: tr,
            },
        ))?;
        let late = &realtime["lateness"];
        println!(
            "  {}real time   N={rt_n:3} at {REALTIME_HZ} Hz: lateness p50 {:.2} ms p99 {:.2} ms max {:.2} ms, missed steps {} (of {} agent-steps), skipped ticks {}",
            tag(tr),
            f(late, "p50_ms"),
            f(late, "p99_ms"),
            f(late, "max_ms"),
            late["missed_steps"],
            realtime["steps"].as_u64().unwrap_or(0) * rt_n as u64,
            late["skipped_ticks"]
        );
        println!(
            "              wake-up p99 {:.2} ms, fan-out done p99 {:.2} ms after the tick; CPU per step: {} per agent, world {}, router {}",
            f(late, "wake_p99_ms"),
            f(late, "fanout_done_p99_ms"),
            us(&realtime["cpu"], "agent_us_per_step"),
            us(&realtime["cpu"], "world_us_per_step"),
            us(&realtime["cpu"], "router_us_per_step"),
        );
        r.realtime = realtime;
    }
    // 7: the floor. The largest lock-step and the real-time mission again, with every agent
    // replaced by a bare Zenoh client that only answers: what the bus alone costs here.
    let floor_n = lock_ns.iter().copied().max().unwrap_or(rt_n);
    for r in runs.iter_mut() {
        let tr = r.transport;
        let floor_lock = rt.block_on(mission(
            &dir,
            floor_n,
            ClockMode::Lockstep,
            LOCKSTEP_HZ,
            lock_s,
            Variant {
                agents: Agents::Reflex,
                knn,
                transport: tr,
            },
        ))?;
        println!(
            "  {}floor       N={floor_n:3} lock-step with bare reflex clients: RTF {:6.2}, CPU per step {} per client, world {}, router {}",
            tag(tr),
            f(&floor_lock, "real_time_factor"),
            us(&floor_lock["cpu"], "agent_us_per_step"),
            us(&floor_lock["cpu"], "world_us_per_step"),
            us(&floor_lock["cpu"], "router_us_per_step"),
        );
        r.floor_lockstep = floor_lock;
    }
    for r in runs.iter_mut() {
        let tr = r.transport;
        let floor_rt = rt.block_on(mission(
            &dir,
            rt_n,
            ClockMode::Realtime,
            REALTIME_HZ,
            rt_s,
            Variant {
                agents: Agents::Reflex,
                knn,
                transport: tr,
            },
        ))?;
        let floor_late = &floor_rt["lateness"];
        println!(
            "  {}floor       N={rt_n:3} real time with bare reflex clients: lateness p50 {:.2} ms p99 {:.2} ms max {:.2} ms, missed steps {}, CPU per step {} per client",
            tag(tr),
            f(floor_late, "p50_ms"),
            f(floor_late, "p99_ms"),
            f(floor_late, "max_ms"),
            floor_late["missed_steps"],
            us(&floor_rt["cpu"], "agent_us_per_step"),
        );
        r.floor_realtime = floor_rt;
    }
    // Side by side: every other transport against the first, mission by mission.
    let side_by_side = if several {
        let table = compare_transports(&runs, floor_n, rt_n);
        print_comparison(&table, &runs);
        Some(table)
    } else {
        None
    };
    let TransportRun {
        wire: Wire {
            zenoh_rtt, agent_rtt, ..
        },
        lockstep,
        realtime,
        floor_lockstep: floor_lock,
        floor_realtime: floor_rt,
        ..
    } = runs[0].clone();
    let late = &realtime["lateness"];
    let floor_late = &floor_rt["lateness"];
    let load_after = loadavg();

    let rtf: serde_json::Map<String, Value> = lockstep
        .iter()
        .map(|(n, t)| (n.to_string(), t["real_time_factor"].clone()))
        .collect();
    let sps: serde_json::Map<String, Value> = lockstep
        .iter()
        .map(|(n, t)| (n.to_string(), t["steps_per_s"].clone()))
        .collect();
    let cpu: serde_json::Map<String, Value> = lockstep
        .iter()
        .map(|(n, t)| (n.to_string(), t["cpu"]["agent_us_per_step"].clone()))
        .collect();
    let phases: serde_json::Map<String, Value> = lockstep
        .iter()
        .map(|(n, t)| (n.to_string(), t["phase_us"].clone()))
        .collect();
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let targets = verdicts(&Measured {
        rtt_ratio_p50: ratio(f(&agent_rtt, "p50_us"), f(&zenoh_rtt, "p50_us")),
        rss_ratio: ratio(agent.rss_mb, bare.rss_mb),
        rtf: lockstep
            .iter()
            .map(|(n, t)| (*n, f(t, "real_time_factor")))
            .collect(),
        realtime_n: rt_n,
        p99_ms: f(late, "p99_ms"),
        missed: late["missed_steps"].as_u64().unwrap_or(u64::MAX),
        floor_p99_ms: f(floor_late, "p99_ms"),
        floor_missed: floor_late["missed_steps"].as_u64().unwrap_or(u64::MAX),
    });
    println!("  targets (issue 8), this run:");
    for t in &targets {
        println!(
            "    {:<46} {:>10}  {}",
            t.target,
            t.value,
            if t.met { "met" } else { "missed" }
        );
    }
    let mut report = json!({
        "targets": targets.iter().map(|t| json!({"target": t.target, "value": t.value, "met": t.met})).collect::<Vec<_>>(),
        "date_unix_s": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "quick": a.quick,
        "machine": { "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
                     "loadavg_before": load_before, "loadavg_after": load_after },
        "zenoh_rtt_p50_us": f(&zenoh_rtt, "p50_us"),
        "zenoh_rtt_p99_us": f(&zenoh_rtt, "p99_us"),
        "agent_rtt_p50_us": f(&agent_rtt, "p50_us"),
        "agent_rtt_p99_us": f(&agent_rtt, "p99_us"),
        "agent_rtt_ratio_p50": ratio(f(&agent_rtt, "p50_us"), f(&zenoh_rtt, "p50_us")),
        "agent_rtt_ratio_p99": ratio(f(&agent_rtt, "p99_us"), f(&zenoh_rtt, "p99_us")),
        "zenoh_rtt": zenoh_rtt,
        "agent_rtt": agent_rtt,
        "bare_rss_mb": bare.rss_mb,
        "agent_rss_mb": agent.rss_mb,
        "agent_rss_ratio": ratio(agent.rss_mb, bare.rss_mb),
        "bare_threads": bare.threads,
        "agent_threads": agent.threads,
        "compute_per_step": compute,
        "lockstep_rate_hz": LOCKSTEP_HZ,
        "lockstep_rtf": rtf,
        "lockstep_steps_per_s": sps,
        "lockstep_world_phase_us": phases,
        "lockstep_agent_cpu_us_per_step": cpu,
        "realtime_n": rt_n,
        "graph": knn.map_or("complete".to_owned(), |k| format!("knn:{k}")),
        "realtime_rate_hz": REALTIME_HZ,
        "realtime_n100_p50_lateness_ms": f(late, "p50_ms"),
        "realtime_n100_p99_lateness_ms": f(late, "p99_ms"),
        "realtime_n100_max_lateness_ms": f(late, "max_ms"),
        "realtime_n100_missed_steps": late["missed_steps"],
        "realtime_n100_skipped_ticks": late["skipped_ticks"],
        "realtime": realtime,
        "floor_n": floor_n,
        "floor_lockstep_rtf": floor_lock["real_time_factor"],
        "floor_realtime_p50_lateness_ms": f(floor_late, "p50_ms"),
        "floor_realtime_p99_lateness_ms": f(floor_late, "p99_ms"),
        "floor_realtime_missed_steps": floor_late["missed_steps"],
        "floor_lockstep": floor_lock,
        "floor_realtime": floor_rt,
        "bench_wall_s": started.elapsed().as_secs_f64(),
    });
    // The transports, side by side (the keys above are the first transport's).
    report["transport"] = json!(primary.name());
    report["transports"] = Value::Object(
        runs.iter()
            .map(|r| (r.transport.name().to_owned(), r.json()))
            .collect(),
    );
    report["transport_comparison"] = json!(side_by_side);
    if let Some(p) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p)?;
    }
    std::fs::write(&out, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "  json: {}  (missions and logs in {})",
        out.display(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// What the targets are judged on.
struct Measured {
    rtt_ratio_p50: f64,
    rss_ratio: f64,
    /// (N, real-time factor) of each lock-step mission.
    rtf: Vec<(usize, f64)>,
    realtime_n: usize,
    p99_ms: f64,
    missed: u64,
    floor_p99_ms: f64,
    floor_missed: u64,
}

struct Verdict {
    target: String,
    value: String,
    met: bool,
}

/// The targets, for the sizes this run measured (a `--quick` run has no N = 100, so
/// it judges fewer).
fn verdicts(m: &Measured) -> Vec<Verdict> {
    let mut v = vec![
        Verdict {
            target: "agent round trip p50 <= 1.2x bare Zenoh".into(),
            value: format!("{:.2}x", m.rtt_ratio_p50),
            met: m.rtt_ratio_p50 <= 1.2,
        },
        Verdict {
            target: "idle agent RSS <= 1.2x bare client".into(),
            value: format!("{:.2}x", m.rss_ratio),
            met: m.rss_ratio <= 1.2,
        },
    ];
    for (n, min) in [(5usize, 10.0), (100, 1.0)] {
        if let Some(&(_, rtf)) = m.rtf.iter().find(|(k, _)| *k == n) {
            v.push(Verdict {
                target: format!("lock-step RTF >= {min} at N = {n}"),
                value: format!("{rtf:.2}"),
                met: rtf >= min,
            });
        }
    }
    if m.realtime_n == 100 {
        v.push(Verdict {
            target: "real time N = 100, 50 Hz: p99 lateness < 5 ms".into(),
            value: format!("{:.1} ms", m.p99_ms),
            met: m.p99_ms < 5.0,
        });
        v.push(Verdict {
            target: "real time N = 100, 50 Hz: no missed steps".into(),
            value: m.missed.to_string(),
            met: m.missed == 0,
        });
        v.push(Verdict {
            target: "(floor, for reference: p99 lateness; missed)".into(),
            value: format!("{:.1} ms; {}", m.floor_p99_ms, m.floor_missed),
            met: m.floor_p99_ms < 5.0 && m.floor_missed == 0,
        });
    }
    v
}

/// A CPU time per step for the table: `n/a` where the mission used too little CPU for
/// /proc's 10 ms clock (a `--quick` run).
fn us(v: &Value, key: &str) -> String {
    v[key]
        .as_f64()
        .map_or_else(|| "n/a".to_owned(), |x| format!("{x:.0} us"))
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

#[derive(Debug, Clone, Copy)]
struct Footprint {
    rss_mb: f64,
    threads: u64,
}

/// VmRSS and Threads of a live process.
fn footprint(pid: u32) -> anyhow::Result<Footprint> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let field = |name: &str| -> Option<u64> {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
    };
    Ok(Footprint {
        rss_mb: field("VmRSS:").ok_or_else(|| anyhow!("no VmRSS for {pid}"))? as f64 / 1024.0,
        threads: field("Threads:").ok_or_else(|| anyhow!("no Threads for {pid}"))?,
    })
}

/// The pyramid with its (closed-form, complete-graph) gains: the agent under test.
fn pyramid_gains(dir: &Path) -> anyhow::Result<PathBuf> {
    let f = Formation::complete(
        "pyramid",
        vec![
            [-0.5, 0.0, 0.0],
            [-0.5, -1.0, 0.0],
            [0.5, -1.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, -0.5, 1.0],
        ],
    )
    .map_err(|e| anyhow!("{e}"))?;
    let (g, _) = skein_designer::complete_graph_gains(&f, &DesignOptions::default())?;
    let p = dir.join("pyramid.gains.json");
    std::fs::write(&p, serde_json::to_string_pretty(&g)? + "\n")?;
    Ok(p)
}

/// What [`wire`] measures over one transport.
#[derive(Clone)]
struct Wire {
    zenoh_rtt: Value,
    agent_rtt: Value,
    /// Idle footprints (bare client, agent), when asked for.
    idle: Option<(Footprint, Footprint)>,
}

/// Everything one transport measured in this run.
#[derive(Clone)]
struct TransportRun {
    transport: Transport,
    wire: Wire,
    lockstep: Vec<(usize, Value)>,
    realtime: Value,
    floor_lockstep: Value,
    floor_realtime: Value,
}

impl TransportRun {
    fn new(transport: Transport, wire: Wire) -> TransportRun {
        TransportRun {
            transport,
            wire,
            lockstep: Vec::new(),
            realtime: Value::Null,
            floor_lockstep: Value::Null,
            floor_realtime: Value::Null,
        }
    }

    fn json(&self) -> Value {
        json!({
            "zenoh_rtt": self.wire.zenoh_rtt,
            "agent_rtt": self.wire.agent_rtt,
            "lockstep": self.lockstep.iter().map(|(n, t)| (n.to_string(), t.clone())).collect::<serde_json::Map<_, _>>(),
            "realtime": self.realtime,
            "floor_lockstep": self.floor_lockstep,
            "floor_realtime": self.floor_realtime,
        })
    }

    /// The missions, labelled, with their agent count, in the order they are compared.
    fn missions(&self, floor_n: usize, rt_n: usize) -> Vec<(String, usize, &Value)> {
        let mut v: Vec<(String, usize, &Value)> = self
            .lockstep
            .iter()
            .map(|(n, t)| (format!("lock-step N={n}"), *n, t))
            .collect();
        v.push((format!("real time N={rt_n}"), rt_n, &self.realtime));
        v.push((
            format!("floor lock-step N={floor_n}"),
            floor_n,
            &self.floor_lockstep,
        ));
        v.push((format!("floor real time N={rt_n}"), rt_n, &self.floor_realtime));
        v
    }
}

/// CPU per message of a mission: the router's, the world's and every client's CPU per
/// step over the 2N messages of a step (N measurements out, N commands back, each
/// through the router), in microseconds.
fn cpu_per_message(t: &Value, n: usize) -> Option<f64> {
    let c = &t["cpu"];
    let (r, w, a) = (
        c["router_us_per_step"].as_f64()?,
        c["world_us_per_step"].as_f64()?,
        c["agent_us_per_step"].as_f64()?,
    );
    Some((r + w + a * n as f64) / (2 * n) as f64)
}

/// Every transport's figures next to the first one's, mission by mission, with the ratio
/// (other / first) and the bare zenoh round trip each transport had in this run.
fn compare_transports(runs: &[TransportRun], floor_n: usize, rt_n: usize) -> Value {
    let names: Vec<&str> = runs.iter().map(|r| r.transport.name()).collect();
    let row = |measure: &str, unit: &str, values: Vec<Option<f64>>| -> Value {
        let base = values[0];
        let mut v = json!({ "measure": measure, "unit": unit });
        for (name, x) in names.iter().zip(&values) {
            v[*name] = json!(x);
        }
        for (name, x) in names.iter().zip(&values).skip(1) {
            let r = match (base, x) {
                (Some(b), Some(x)) if b > 0.0 => Some(x / b),
                _ => None,
            };
            v[format!("ratio_{name}")] = json!(r);
        }
        v
    };
    let rtt =
        |key: &str| -> Vec<Option<f64>> { runs.iter().map(|r| r.wire.zenoh_rtt[key].as_f64()).collect() };
    let mut missions = Vec::new();
    let per_transport: Vec<Vec<(String, usize, &Value)>> =
        runs.iter().map(|r| r.missions(floor_n, rt_n)).collect();
    for (i, (label, n, t0)) in per_transport[0].iter().enumerate() {
        let all: Vec<&Value> = per_transport.iter().map(|m| m[i].2).collect();
        let get = |f: &dyn Fn(&Value) -> Option<f64>| all.iter().map(|t| f(t)).collect::<Vec<_>>();
        let cpu = |key: &'static str| move |t: &Value| t["cpu"][key].as_f64();
        let mut rows = vec![
            row(
                "router+world+clients CPU per message",
                "us",
                get(&|t| cpu_per_message(t, *n)),
            ),
            row("router CPU per step", "us", get(&cpu("router_us_per_step"))),
            row("world CPU per step", "us", get(&cpu("world_us_per_step"))),
            row("CPU per step per client", "us", get(&cpu("agent_us_per_step"))),
        ];
        if t0["lateness"].is_object() {
            let late = |key: &'static str| move |t: &Value| t["lateness"][key].as_f64();
            rows.push(row("lateness p50", "ms", get(&late("p50_ms"))));
            rows.push(row("lateness p99", "ms", get(&late("p99_ms"))));
            rows.push(row("missed steps", "", get(&late("missed_steps"))));
        } else {
            rows.push(row(
                "real-time factor",
                "x",
                get(&|t| t["real_time_factor"].as_f64()),
            ));
        }
        missions.push(json!({ "mission": label, "agents": n, "rows": rows }));
    }
    json!({
        "transports": names,
        "zenoh_rtt_p50_us": row("zenoh round trip p50", "us", rtt("p50_us")),
        "zenoh_rtt_p99_us": row("zenoh round trip p99", "us", rtt("p99_us")),
        "missions": missions,
    })
}

/// The side-by-side table, on stdout.
fn print_comparison(table: &Value, runs: &[TransportRun]) {
    let names: Vec<&str> = runs.iter().map(|r| r.transport.name()).collect();
    let others = &names[1..];
    let cell = |v: &Value, unit: &str| match v.as_f64() {
        Some(x) if unit == "x" => format!("{x:.2}"),
        Some(x) if unit == "ms" => format!("{x:.2} ms"),
        Some(x) if unit == "us" => format!("{x:.0} us"),
        Some(x) => format!("{x:.0}"),
        None => "n/a".into(),
    };
    let ratio = |v: &Value| v.as_f64().map_or("n/a".to_owned(), |x| format!("{x:.2}x"));
    let line = |label: &str, r: &Value| {
        let unit = r["unit"].as_str().unwrap_or("");
        let mut l = format!("    {label:<24} {:<38}", r["measure"].as_str().unwrap_or(""));
        for n in &names {
            l += &format!(" {:>11}", cell(&r[*n], unit));
        }
        for n in others {
            l += &format!(" {:>7}", ratio(&r[format!("ratio_{n}")]));
        }
        println!("{l}");
    };
    println!(
        "  transports side by side (ratio = {} / {}; the bare zenoh round trip of this run on top):",
        others.join(", "),
        names[0]
    );
    let mut head = format!("    {:<24} {:<38}", "mission", "measure");
    for n in &names {
        head += &format!(" {n:>11}");
    }
    for n in others {
        head += &format!(" {:>7}", format!("{n}/{}", names[0]));
    }
    println!("{head}");
    line("wire", &table["zenoh_rtt_p50_us"]);
    line("", &table["zenoh_rtt_p99_us"]);
    for m in table["missions"].as_array().into_iter().flatten() {
        let label = m["mission"].as_str().unwrap_or("");
        for (i, r) in m["rows"].as_array().into_iter().flatten().enumerate() {
            line(if i == 0 { label } else { "" }, r);
        }
    }
}

/// Round trips (and with `idle` the idle footprints), through a router in this process
/// listening on `transport`.
async fn wire(dir: &Path, samples: usize, transport: Transport, idle: bool) -> anyhow::Result<Wire> {
    let wdir = dir.join(match transport {
        Transport::Tcp => "wire".to_owned(),
        t => format!("wire-{}", t.name()),
    });
    std::fs::create_dir_all(&wdir)?;
    let gains = pyramid_gains(&wdir)?;
    let echo_bin = binary("skein-echo")?;
    let agent_bin = binary("skein-agent")?;
    let socket = match transport {
        Transport::Tcp => None,
        Transport::Unix => Some(skein_deploy::transport::unix_socket_path(&wdir)?),
    };
    let endpoint = match &socket {
        None => format!("tcp/127.0.0.1:{}", free_port()?),
        Some(s) => s.endpoint(),
    };
    let router = skein_bus::open_router(std::slice::from_ref(&endpoint), None).await?;
    let keys = Keys::new(SWARM)?;
    let bus = |mut v: Vec<String>| {
        let mut a = vec![
            "--connect".to_owned(),
            endpoint.clone(),
            "--swarm".to_owned(),
            SWARM.to_owned(),
        ];
        a.append(&mut v);
        a
    };
    let s = |x: &str| x.to_owned();
    let ping = |label: &str| -> anyhow::Result<Value> {
        let o = Command::new(&echo_bin)
            .args(bus(vec![
                s("ping"),
                s("--pub"),
                keys.sensing(0),
                s("--sub"),
                keys.cmd_vel(0),
                s("--samples"),
                (samples / RTT_ROUNDS).max(10).to_string(),
                s("--warmup"),
                (samples / RTT_ROUNDS / 10).max(50).to_string(),
            ]))
            .stdin(Stdio::null())
            .stderr(Stdio::inherit())
            .output()
            .with_context(|| format!("running {}", echo_bin.display()))?;
        if !o.status.success() {
            bail!("ping against {label} failed ({})", o.status);
        }
        let v: Value = serde_json::from_slice(&o.stdout).context("parsing ping output")?;
        Ok(v)
    };

    // Bare Zenoh (echo) and the agent, same path, same request, interleaved in rounds so
    // that a change in the machine's load hits both alike; the samples are pooled.
    let agent_args = bus(vec![s("--id"), s("0"), s("--gains"), gains.display().to_string()]);
    let echo_args = bus(vec![
        s("echo"),
        s("--sub"),
        keys.sensing(0),
        s("--pub"),
        keys.cmd_vel(0),
    ]);
    let (mut z_ns, mut a_ns, mut z_lost, mut a_lost) = (Vec::new(), Vec::new(), 0u64, 0u64);
    for round in 0..RTT_ROUNDS {
        let mut echo = Proc::spawn(&format!("echo-{round}"), &echo_bin, &echo_args, &[], &wdir)?;
        let v = tokio::task::block_in_place(|| ping("skein-echo"))?;
        echo.stop(Duration::from_secs(3)).await;
        z_lost += v["lost"].as_u64().unwrap_or(0);
        z_ns.extend(
            v["rtt_ns"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_u64),
        );
        let mut agent = Proc::spawn(&format!("agent-rtt-{round}"), &agent_bin, &agent_args, &[], &wdir)?;
        let v = tokio::task::block_in_place(|| ping("skein-agent"))?;
        agent.stop(Duration::from_secs(3)).await;
        a_lost += v["lost"].as_u64().unwrap_or(0);
        a_ns.extend(
            v["rtt_ns"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_u64),
        );
    }
    let zenoh_rtt = rtt_stats(z_ns, z_lost);
    let agent_rtt = rtt_stats(a_ns, a_lost);
    if !idle {
        let _ = router.close().await;
        socket.iter().for_each(|s| s.remove());
        return Ok(Wire {
            zenoh_rtt,
            agent_rtt,
            idle: None,
        });
    }

    // Idle footprints: both connected, nothing flowing (the agent's stale watchdog runs).
    let mut idle = Proc::spawn("idle", &echo_bin, &bus(vec![s("idle")]), &[], &wdir)?;
    let mut agent = Proc::spawn("agent-idle", &agent_bin, &agent_args, &[], &wdir)?;
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let mut bare = Footprint {
        rss_mb: 0.0,
        threads: 0,
    };
    let mut ag = bare;
    // The larger of a few readings, a second apart.
    for _ in 0..3 {
        let b = footprint(idle.pid().ok_or_else(|| anyhow!("idle client exited"))?)?;
        let a = footprint(agent.pid().ok_or_else(|| anyhow!("idle agent exited"))?)?;
        bare.rss_mb = bare.rss_mb.max(b.rss_mb);
        bare.threads = bare.threads.max(b.threads);
        ag.rss_mb = ag.rss_mb.max(a.rss_mb);
        ag.threads = ag.threads.max(a.threads);
        tokio::time::sleep(Duration::from_millis(1000)).await;
    }
    idle.stop(Duration::from_secs(3)).await;
    agent.stop(Duration::from_secs(3)).await;
    let _ = router.close().await;
    socket.iter().for_each(|s| s.remove());
    Ok(Wire {
        zenoh_rtt,
        agent_rtt,
        idle: Some((bare, ag)),
    })
}

/// Rounds of (echo, agent) round-trip runs.
const RTT_ROUNDS: usize = 3;

/// Percentiles (microseconds) of pooled round trips.
fn rtt_stats(mut ns: Vec<u64>, lost: u64) -> Value {
    ns.sort_unstable();
    let q = |p: f64| {
        if ns.is_empty() {
            f64::NAN
        } else {
            ns[((ns.len() - 1) as f64 * p).round() as usize] as f64 / 1000.0
        }
    };
    let mean = ns.iter().sum::<u64>() as f64 / ns.len().max(1) as f64 / 1000.0;
    json!({
        "samples": ns.len(), "lost": lost, "p50_us": q(0.5), "p90_us": q(0.9), "p99_us": q(0.99),
        "p999_us": q(0.999), "max_us": q(1.0), "mean_us": mean,
    })
}

/// The agent's work for one measurement, in this process, against the neighbour count.
fn compute_per_step(budget: usize) -> Vec<Value> {
    let mut out = Vec::new();
    for k in [1usize, 4, 10, 20, 50, 99] {
        let row = AgentGains {
            id: 0,
            neighbors: (1..=k as u32)
                .map(|id| NeighborGain {
                    id,
                    a: -0.2,
                    b: 0.05,
                    c: -0.2,
                    distance: 1.0 + id as f64 * 0.1,
                    dz: 0.0,
                })
                .collect(),
        };
        let law = LawOptions {
            k_d: 0.2,
            k_v: 0.2,
            vertical_term: true,
            max_speed: 0.5,
            goal_gain: 0.6,
        };
        let controller = Controller::new(&row, law)
            .with_avoidance(AvoidOptions {
                enabled: true,
                mode: Mode::Cylinder,
                radius: 0.45,
                height: 1.0,
                activation: 0.55,
                escape: skein_config::scenario::Escape::None,
            })
            .with_swarm_size(k as u32 + 1);
        // Neighbours on a spiral, the first one inside the avoidance region.
        let neighbors: Vec<Measurement> = (1..=k as u32)
            .map(|id| {
                let r = 0.5 + 0.15 * id as f64;
                let th = id as f64 * 2.4;
                Measurement {
                    id,
                    rel: [r * th.cos(), r * th.sin(), 0.05 * id as f64],
                }
            })
            .collect();
        let iters = (budget * 10 / (k + 9)).max(200);
        let mut intake = Intake::new(0);
        let mut buf = Vec::with_capacity(64);
        let mut payloads = Vec::with_capacity(iters);
        for seq in 1..=iters as u64 {
            payloads.push(skein_protocol::encode(&Sensing {
                directive: Default::default(),
                agent: 0,
                seq,
                stamp_ns: seq * 10_000_000,
                neighbors: neighbors.clone(),
            }));
        }
        let (mut t_dec, mut t_law, mut t_enc) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
        let now = Instant::now();
        for bytes in &payloads {
            let t0 = Instant::now();
            let Ok(Accepted::New(s)) = intake.accept(bytes, now, &controller) else {
                continue;
            };
            let t1 = Instant::now();
            let cmd = std::hint::black_box(controller.step(&s.neighbors));
            let t2 = Instant::now();
            let msg = CmdVel {
                agent: 0,
                seq: s.seq,
                stamp_ns: s.stamp_ns,
                vel: cmd.vel,
                flags: cmd.flags,
            };
            skein_protocol::codec::encode_into(&msg, &mut buf);
            std::hint::black_box(&buf);
            let t3 = Instant::now();
            t_dec += t1 - t0;
            t_law += t2 - t1;
            t_enc += t3 - t2;
        }
        let us = |d: Duration| d.as_secs_f64() * 1e6 / iters as f64;
        out.push(json!({
            "neighbors": k,
            "iterations": iters,
            "decode_us": us(t_dec),
            "law_us": us(t_law),
            "encode_us": us(t_enc),
            "total_us": us(t_dec + t_law + t_enc),
            "request_bytes": payloads[0].len(),
        }));
    }
    out
}

/// A lattice formation of `n` points, 1.2 m apart horizontally and 1 m between layers.
/// `jitter`: move each point by up to 0.15 m (deterministically), so that nearest
/// neighbours have no ties and no sparse graph sits on collinear points.
fn lattice(n: usize, jitter: bool) -> Vec<[f64; 3]> {
    let side = ((n as f64).cbrt().ceil() as usize).max(2);
    // A fixed low-discrepancy sequence: the same lattice on every run.
    let j = |i: usize, axis: f64| {
        if jitter {
            0.15 * ((i as f64 * axis).fract() * 2.0 - 1.0)
        } else {
            0.0
        }
    };
    (0..n)
        .map(|i| {
            [
                (i % side) as f64 * 1.2 + j(i, 0.618_034),
                ((i / side) % side) as f64 * 1.2 + j(i, 0.414_214),
                (i / (side * side)) as f64 + j(i, 0.732_051) * 0.5,
            ]
        })
        .collect()
}

/// Who answers the world's measurements in a mission.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Agents {
    /// `skein-agent` processes.
    Real,
    /// `skein-echo reflex` processes: bare Zenoh clients that answer each measurement with a
    /// zero command. The same world, router, ACL, keys and QoS, with no controller: the
    /// floor that one Zenoh client process per agent sets on this machine.
    Reflex,
}

/// What a mission flies, besides its size and clock.
#[derive(Clone, Copy)]
struct Variant {
    /// Who answers the measurements.
    agents: Agents,
    /// A K-nearest-neighbour graph instead of the complete graph.
    knn: Option<usize>,
    /// The link between the processes and the router.
    transport: Transport,
}

/// One mission with `n` agent processes; returns the world's `timing.json`.
async fn mission(
    dir: &Path,
    n: usize,
    clock: ClockMode,
    rate_hz: f64,
    duration_s: f64,
    variant: Variant,
) -> anyhow::Result<Value> {
    let Variant {
        agents,
        knn,
        transport,
    } = variant;
    let graph = knn.map_or(String::new(), |k| format!("-knn{k}"));
    let link = match transport {
        Transport::Tcp => String::new(),
        t => format!("-{}", t.name()),
    };
    let suffix = format!(
        "{graph}{}{link}",
        if agents == Agents::Reflex { "-reflex" } else { "" }
    );
    let name = match clock {
        ClockMode::Lockstep => format!("lockstep-n{n}{suffix}"),
        ClockMode::Realtime => format!("realtime-n{n}{suffix}"),
    };
    let mdir = dir.join(name);
    std::fs::create_dir_all(&mdir)?;
    let points = lattice(n, knn.is_some());
    let g = match knn {
        None => {
            let fml =
                Formation::complete(&format!("lattice-{n}"), points.clone()).map_err(|e| anyhow!("{e}"))?;
            skein_designer::complete_graph_gains(&fml, &DesignOptions::default())?.0
        }
        Some(k) => {
            let fml = Formation::knn(&format!("lattice-{n}-knn{k}"), points.clone(), k)
                .map_err(|e| anyhow!("{e}"))?;
            skein_designer::design(&fml, &DesignOptions::default())
                .with_context(|| format!("designing gains for the {k}-NN lattice of {n}"))?
                .gains
        }
    };
    let gains = mdir.join("gains.json");
    std::fs::write(&gains, serde_json::to_string(&g)? + "\n")?;
    let pts = |v: &[[f64; 3]]| {
        v.iter()
            .map(|p| format!("[{:.3}, {:.3}, {:.3}]", p[0], p[1], p[2]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    std::fs::write(
        mdir.join("formation.toml"),
        format!(
            "name = \"lattice-{n}\"\npoints = [{}]\n{}\n",
            pts(&points),
            knn.map_or("graph = \"complete\"".to_owned(), |k| format!(
                "graph = \"knn\"\nk = {k}"
            ))
        ),
    )?;
    // Start in the air on a 1 m grid, so the formation phase begins at once, and do not
    // land: every step of the run is a control step.
    let cols = (n as f64).sqrt().ceil() as usize;
    let start: Vec<[f64; 3]> = (0..n)
        .map(|i| [(i % cols) as f64 - 3.0, (i / cols) as f64 + 2.0, 0.7])
        .collect();
    let mode = match clock {
        ClockMode::Lockstep => "lockstep",
        ClockMode::Realtime => "realtime",
    };
    let scenario_path = mdir.join("scenario.toml");
    std::fs::write(
        &scenario_path,
        format!(
            "formation = \"formation.toml\"\ngains = \"gains.json\"\nduration_s = {duration_s}\nseed = 1\n\
             [start]\npositions = [{}]\n[vehicle]\nmodel = \"kinematic\"\nmax_speed = 0.5\nradius = 0.1\n\
             [sensing]\nnoise_std = 0.002\nyaw = \"random\"\n[clock]\nmode = \"{mode}\"\nrate_hz = {rate_hz}\n\
             [mission]\ntakeoff_height = 0.7\nland = false\n",
            pts(&start)
        ),
    )?;
    let scenario = Scenario::load(&scenario_path).map_err(|e| anyhow!("{e}"))?;
    let mut spec = MissionSpec::new(scenario, gains, mdir.clone(), SWARM.to_owned());
    spec.clock = Some(clock);
    spec.transport = Some(transport);
    // A benchmark measures the swarm, not the recorder (its cost: BENCHMARKS.md).
    spec.observer = skein_deploy::ObserverOptions::off();
    let cpu_before = skein_deploy::cpu_seconds("self").unwrap_or(0.0);
    let outcome = match agents {
        Agents::Reflex => {
            let reflex = skein_deploy::StandIn {
                program: binary("skein-echo")?,
                args: vec!["reflex".into(), "--agent".into(), "{id}".into()],
            };
            skein_deploy::run_mission_with_stand_in(spec, reflex).await
        }
        Agents::Real => run_mission(spec).await,
    }
    .with_context(|| format!("mission with {n} agents ({mode})"))?;
    if !outcome.early_exits.is_empty() {
        bail!("agents exited early: {:?}", outcome.early_exits);
    }
    let p = mdir.join("timing.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let mut t: Value = serde_json::from_str(&text)?;
    t["formation_error"] = json!(outcome.summary.formation_error);
    t["late_steps"] = json!(outcome.summary.late_steps);
    // CPU per control step, from /proc: what the machine pays per step, much less
    // sensitive to other load than wall-clock numbers are.
    // Per control step: from the world's first state message (start-up excluded: loading
    // 100 agents' gains and opening sessions is not a step's work) to the end.
    let total_steps = t["steps"].as_f64().unwrap_or(0.0);
    let end = outcome.cpu;
    // A mission shorter than the launcher's 100 ms polling has no reading after the one in
    // flight: then the whole mission it is.
    let (from_step, start) = match outcome.cpu_in_flight {
        Some((k, c)) if (k as f64) < total_steps && end.agents_s > c.agents_s && end.world_s > c.world_s => {
            (k as f64, c)
        }
        _ => (
            0.0,
            skein_deploy::CpuTimes {
                launcher_s: cpu_before,
                ..Default::default()
            },
        ),
    };
    let steps = (total_steps - from_step).max(1.0);
    let agents_s = end.agents_s - start.agents_s;
    let world_s = end.world_s - start.world_s;
    // The router is its own process; the launcher (a client that only watches) is
    // counted with it.
    let router_s = (end.router_s - start.router_s) + (end.launcher_s - start.launcher_s).max(0.0);
    // /proc counts CPU in 10 ms ticks: below 0.1 s the figure would be mostly rounding.
    let per_step = |secs: f64, count: f64| (secs >= 0.1).then(|| secs / count * 1e6);
    t["cpu"] = json!({
        "measured_steps": steps,
        "agents_s": agents_s,
        "world_s": world_s,
        "router_and_launcher_s": router_s,
        "startup_agents_s": start.agents_s,
        "agent_us_per_step": per_step(agents_s, steps * n as f64),
        "world_us_per_step": per_step(world_s, steps),
        "router_us_per_step": per_step(router_s, steps),
    });
    Ok(t)
}
