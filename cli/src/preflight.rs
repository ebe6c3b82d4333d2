//! `skein preflight`: before a take-off on real vehicles, check what the radio bridge
//! (`skein-crazyflie`) will check before it takes off, from a read-only client of the bus
//! (the observer's login: it subscribes, it never publishes). Per vehicle of the bridge's
//! file: the mocap rate and tracking of its body (counted here, from the `MocapFrame`s on
//! the mocap key), and from the bridge's telemetry the link's echo round trip and ACK rate,
//! `pm.vbat` and the firmware supervisor's bits. The checks and thresholds are the bridge's
//! own (`skein_crazyflie::preflight`, the file's `[preflight]` and `[safety]`), so what
//! this prints is what holds the bridge on the ground; its last column is the bridge's own
//! word (phase and waiting reason).
//!
//! Exit status: 0 every check passed (warnings allowed), 1 a check failed (or the router
//! could not be reached), 2 bad arguments or a bad bridge file. It waits at most
//! `--timeout` seconds: it stops early once every check passes.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use clap::Args;
use skein_crazyflie::config::{BridgeConfig, LinkUri};
use skein_crazyflie::preflight::{self, Battery, Check, Inputs, MocapWindow, Verdict, CHECKS};
use skein_protocol::{decode, Keys, MocapFrame, RadioPhase, RadioTelemetry, RadioVehicle};

#[derive(Args)]
pub struct PreflightArgs {
    /// The radio bridge's file (`skein-crazyflie --config`): which vehicles, bodies and
    /// links to expect, and the thresholds (`[preflight]`, `[safety]`).
    #[arg(long)]
    pub config: PathBuf,
    /// Seconds to wait for every check to pass.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub bus: skein_bus::BusArgs,
}

struct Vehicle {
    radio: u32,
    agent: u32,
    body: String,
    quality_expected: bool,
}

#[derive(Default)]
struct Heard {
    window: Option<MocapWindow>,
    frames: u64,
    bad_frames: u64,
    telemetry: BTreeMap<u32, (f64, RadioTelemetry)>,
}

struct Row {
    vehicle: usize,
    checks: Vec<Check>,
    bridge: Option<RadioVehicle>,
}

pub fn main(a: PreflightArgs) -> anyhow::Result<ExitCode> {
    let bad = |msg: String| {
        eprintln!("skein preflight: {msg}");
        Ok(ExitCode::from(2))
    };
    if !(a.timeout.is_finite() && a.timeout > 0.0 && a.timeout <= 3600.0) {
        return bad(format!(
            "--timeout must be seconds in (0, 3600], got {}",
            a.timeout
        ));
    }
    let cfg = match BridgeConfig::load(&a.config) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    if let Err(e) = skein_crazyflie::node::BridgeNode::cores(&cfg) {
        return bad(format!("{}: {e:#}", a.config.display()));
    }
    let keys = match Keys::new(&a.bus.swarm) {
        Ok(k) => k,
        Err(e) => return bad(e.to_string()),
    };
    let vehicles: Vec<Vehicle> = cfg
        .radios
        .iter()
        .flat_map(|radio| {
            radio.vehicles.iter().map(move |v| Vehicle {
                radio: radio.id,
                agent: v.spec.agent,
                body: v.spec.body.clone(),
                quality_expected: matches!(v.uri, LinkUri::Radio { .. }),
            })
        })
        .collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let mut bus = a.bus.clone();
    bus.connect_timeout_s = a.timeout;
    let timeout = Duration::from_secs_f64(a.timeout);
    let outcome = rt.block_on(watch(&bus, &keys, &cfg, &vehicles, timeout));
    let (rows, watched, heard) = match outcome {
        Ok(x) => x,
        Err(e) => {
            println!("preflight: FAIL: {e:#}");
            return Ok(ExitCode::from(1));
        }
    };
    print_table(&a, cfg.preflight.required, &vehicles, &rows, watched, &heard);
    let fails: usize = rows
        .iter()
        .map(|r| r.checks.iter().filter(|c| c.verdict == Verdict::Fail).count())
        .sum();
    Ok(if fails == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

async fn watch(
    bus: &skein_bus::BusArgs,
    keys: &Keys,
    cfg: &BridgeConfig,
    vehicles: &[Vehicle],
    timeout: Duration,
) -> anyhow::Result<(Vec<Row>, f64, Heard)> {
    let start = Instant::now();
    let session = bus
        .open()
        .await
        .map_err(|e| anyhow!("cannot reach the router at {}: {e}", bus.connect.join(",")))?;
    let heard: Arc<Mutex<Heard>> = Arc::new(Mutex::new(Heard {
        window: Some(MocapWindow::new(
            vehicles.iter().map(|v| v.body.clone()).collect(),
            cfg.preflight.window_s,
        )),
        ..Heard::default()
    }));
    let h = heard.clone();
    let _frames = session
        .declare_subscriber(keys.mocap_frame())
        .callback(move |s| {
            let at = start.elapsed().as_secs_f64();
            let mut h = h.lock().unwrap_or_else(|e| e.into_inner());
            match decode::<MocapFrame>(&s.payload().to_bytes()) {
                Ok(f) => {
                    h.frames += 1;
                    if let Some(w) = &mut h.window {
                        w.push(&f, at);
                    }
                }
                Err(_) => h.bad_frames += 1,
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to mocap frames (is this a read-only observer login?): {e}"))?;
    let h = heard.clone();
    let _telemetry = session
        .declare_subscriber(format!("{}/radio/*/telemetry", keys.prefix()))
        .callback(move |s| {
            if let Ok(t) = decode::<RadioTelemetry>(&s.payload().to_bytes()) {
                let at = start.elapsed().as_secs_f64();
                h.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .telemetry
                    .insert(t.radio, (at, t));
            }
        })
        .await
        .map_err(|e| anyhow!("subscribe to the radio telemetry: {e}"))?;
    let watch_start = start.elapsed().as_secs_f64();
    let deadline = start + timeout;
    let rows = loop {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let now = start.elapsed().as_secs_f64();
        let rows = evaluate(
            cfg,
            vehicles,
            &heard.lock().unwrap_or_else(|e| e.into_inner()),
            now,
        );
        let passed = rows.iter().all(|r| preflight::worst(&r.checks) != Verdict::Fail);
        // A pass needs a whole window of frames heard here.
        if (passed && now - watch_start >= cfg.preflight.window_s) || Instant::now() >= deadline {
            break rows;
        }
    };
    let watched = start.elapsed().as_secs_f64() - watch_start;
    let _ = session.close().await;
    let mut heard = std::mem::take(&mut *heard.lock().unwrap_or_else(|e| e.into_inner()));
    heard.window = None;
    Ok((rows, watched, heard))
}

fn evaluate(cfg: &BridgeConfig, vehicles: &[Vehicle], heard: &Heard, now: f64) -> Vec<Row> {
    let battery = Battery {
        warning_v: cfg.limits.battery_warning_v,
        critical_v: cfg.limits.battery_critical_v,
    };
    vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let mocap = heard.window.as_ref().map(|w| w.body(i, now)).unwrap_or_default();
            let tele = heard.telemetry.get(&v.radio);
            let bridge = tele.and_then(|(_, t)| t.vehicles.iter().find(|x| x.agent == v.agent).cloned());
            let inputs = Inputs {
                mocap,
                link_up: bridge.as_ref().is_some_and(|b| b.link_up),
                vbat: bridge.as_ref().and_then(|b| b.vbat),
                latency_ms: bridge.as_ref().and_then(|b| b.latency_ms),
                link_quality: bridge.as_ref().and_then(|b| b.link_quality),
                quality_expected: v.quality_expected,
                supervisor: bridge.as_ref().and_then(|b| b.supervisor),
                stats_age_s: tele.map(|(at, _)| now - at),
                on_ground: bridge.as_ref().is_none_or(|b| b.phase == RadioPhase::Waiting),
            };
            let mut checks = preflight::evaluate(&cfg.preflight, battery, &inputs);
            if bridge.is_none() {
                let why = match tele {
                    None => format!(
                        "no telemetry from the radio bridge's radio {} (is skein-crazyflie running?)",
                        v.radio
                    ),
                    Some(_) => format!(
                        "the bridge's radio {} telemetry does not list agent {}",
                        v.radio, v.agent
                    ),
                };
                for c in checks.iter_mut().skip(2) {
                    c.verdict = Verdict::Fail;
                    c.value = "-".into();
                    c.why = why.clone();
                }
            }
            Row {
                vehicle: i,
                checks,
                bridge,
            }
        })
        .collect()
}

fn phase_name(p: RadioPhase) -> &'static str {
    match p {
        RadioPhase::Waiting => "waiting",
        RadioPhase::TakingOff => "taking-off",
        RadioPhase::Flying => "flying",
        RadioPhase::Holding => "holding",
        RadioPhase::Landing => "landing",
        RadioPhase::Landed => "landed",
        RadioPhase::Stopped => "stopped",
    }
}

fn print_table(
    a: &PreflightArgs,
    required: bool,
    vehicles: &[Vehicle],
    rows: &[Row],
    watched: f64,
    heard: &Heard,
) {
    println!(
        "skein preflight: swarm {:?} via {}, {}: {} vehicle(s) on {} radio(s); watched {:.1} s, {} mocap frame(s){}",
        a.bus.swarm,
        a.bus.connect.join(","),
        a.config.display(),
        vehicles.len(),
        vehicles
            .iter()
            .map(|v| v.radio)
            .collect::<std::collections::BTreeSet<_>>()
            .len(),
        watched,
        heard.frames,
        if heard.bad_frames > 0 {
            format!(", {} that did not decode", heard.bad_frames)
        } else {
            String::new()
        }
    );
    let mut header: Vec<String> = ["agent", "body", "radio"].map(String::from).to_vec();
    header.extend(CHECKS.iter().map(|c| c.to_string()));
    header.push("bridge".into());
    let mut table = vec![header];
    for r in rows {
        let v = &vehicles[r.vehicle];
        let mut line = vec![v.agent.to_string(), v.body.clone(), v.radio.to_string()];
        line.extend(
            r.checks
                .iter()
                .map(|c| format!("{} {}", c.verdict.name(), c.value)),
        );
        line.push(match &r.bridge {
            None => "-".into(),
            Some(b) if b.reason.is_empty() => phase_name(b.phase).into(),
            Some(b) => format!("{} ({})", phase_name(b.phase), b.reason),
        });
        table.push(line);
    }
    let widths: Vec<usize> = (0..table[0].len())
        .map(|k| table.iter().map(|l| l[k].len()).max().unwrap_or(0))
        .collect();
    for l in &table {
        let cells: Vec<String> = l.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}")).collect();
        println!("{}", cells.join("  ").trim_end());
    }
    let (mut fails, mut warns) = (0, 0);
    for r in rows {
        let v = &vehicles[r.vehicle];
        for c in r.checks.iter().filter(|c| c.verdict != Verdict::Pass) {
            if c.verdict == Verdict::Fail {
                fails += 1;
            } else {
                warns += 1;
            }
            println!(
                "{} agent {} ({}) {}: {}{}",
                c.verdict.name(),
                v.agent,
                v.body,
                c.name,
                c.value,
                if c.why.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", c.why)
                }
            );
        }
    }
    if heard.frames == 0 {
        println!(
            "note: no mocap frame heard at all on mocap/frame: is the mocap bridge running, and is this a login that may read it (observer)?"
        );
    }
    if heard.telemetry.is_empty() {
        println!(
            "note: no radio telemetry heard at all: is skein-crazyflie running on this swarm, and is this a login that may read it (observer)?"
        );
    }
    let gate = if required {
        ""
    } else {
        " (but this bridge file says [preflight] required = false: the bridge does not wait for these)"
    };
    if fails == 0 {
        println!("preflight: PASS ({warns} warning(s)){gate}");
    } else if required {
        println!(
            "preflight: FAIL ({fails} failed check(s), {warns} warning(s)): the bridge will not take off"
        );
    } else {
        println!("preflight: FAIL ({fails} failed check(s), {warns} warning(s)){gate}");
    }
}
