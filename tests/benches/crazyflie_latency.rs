//! The radio bridge's latency budget, measured through the fake firmware: from a mocap
//! frame leaving the mocap system to the first velocity setpoint on the radio that
//! reflects it, through the whole chain (Zenoh -> `skein-sensing` -> `skein-agent` ->
//! `skein-crazyflie` -> UDP link), on this machine.
//!
//! `cargo bench --workspace --bench crazyflie_latency` (release profile; builds the
//! binaries). The vehicles hang still (`--freeze`), the mocap has no noise, so every
//! agent's command, and every setpoint, stays bit for bit the same until the mocap changes:
//! every half second the apex body's published x moves by 2 cm (and back). Both
//! timestamps are the fake firmware's: when it published the first moved frame, and when
//! the first changed setpoint datagram arrived at a vehicle's port. Each run prints a row;
//! `SKEIN_CF_BENCH_S` sets the seconds measured per row (default 40).

#[path = "../tests/cf_support/mod.rs"]
mod cf_support;

use std::time::Duration;

use cf_support::*;
use skein_protocol::RadioPhase;

fn scenario(sensing_hz: f64) -> String {
    format!(
        "
duration_s = 600.0
seed = 7
[start]
positions = [[1.0, 1.5, 0.7], [0.0, 1.5, 0.7], [-1.0, 1.5, 0.7], [-1.0, 0.0, 0.7], [1.0, 0.0, 0.7]]
[vehicle]
model = 'quadrotor'
max_speed = 0.5
radius = 0.1
[sensing]
source = 'vicon'
frame = 'level'
yaw = 'random'
rate_hz = {sensing_hz}
[mocap]
rate_hz = 100.0
noise_std = 0.0
rotation_noise_deg = 0.0
latency_s = 0.0
jitter_s = 0.0
[clock]
mode = 'realtime'
rate_hz = 50.0
[mission]
takeoff_height = 0.7
"
    )
}

struct Row {
    sensing_hz: f64,
    bridge_hz: f64,
    samples: Vec<f64>,
    missed: usize,
}

fn one(name: &str, sensing_hz: f64, bridge_hz: f64, secs: f64) -> Row {
    let mut swarm = Swarm::start(
        name,
        Layout {
            radios: vec![vec![0, 1, 2, 3, 4]],
            scenario: scenario(sensing_hz),
            fake_args: skein_tests::strings(&["--freeze", "--toggle", "4:0.02:0.5"]),
            rate_hz: bridge_hz,
            agents: true,
            split_bridges: false,
        },
    );
    swarm.wait(Duration::from_secs(90), "every vehicle flying", |s| {
        (0..5).all(|a| s.phase(a) == Some(RadioPhase::Flying))
    });
    let from = unix_ns();
    let ok = skein_tests::wait_until(Duration::from_secs_f64(secs + 60.0), || {
        unix_ns() > from + (secs * 1e9) as u64
    });
    assert!(ok);
    let rec = swarm.stop_fake();
    // The instants the published mocap changed (the first frame of each new state).
    let mut steps = Vec::new();
    let mut last: Option<bool> = None;
    for r in &rec {
        if let Rec::Toggle { t_ns, on } = r {
            if last.is_some_and(|l| l != *on) && *t_ns > from {
                steps.push(*t_ns);
            }
            last = Some(*on);
        }
    }
    let mut samples = Vec::new();
    let mut missed = 0;
    for v in 0..5 {
        let sp = setpoints(&rec, swarm.ports[v]);
        for (k, &t0) in steps.iter().enumerate() {
            let until = steps.get(k + 1).copied().unwrap_or(u64::MAX);
            let Some(before) = sp.iter().rev().find(|s| s.0 <= t0) else {
                continue;
            };
            match sp.iter().find(|s| s.0 > t0 && s.0 < until && s.2 != before.2) {
                Some(s) => samples.push((s.0 - t0) as f64 / 1e6),
                None => missed += 1,
            }
        }
    }
    samples.sort_by(f64::total_cmp);
    Row {
        sensing_hz,
        bridge_hz,
        samples,
        missed,
    }
}

fn main() {
    let secs: f64 = std::env::var("SKEIN_CF_BENCH_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40.0);
    let rows = [
        one("cflat-50", 50.0, 50.0, secs),
        one("cflat-100", 100.0, 100.0, secs),
    ];
    println!();
    println!("mocap frame published -> first setpoint reflecting it on the radio (5 vehicles, 1 radio, 100 Hz mocap)");
    println!(
        "{:>10} {:>10} {:>8} {:>9} {:>9} {:>9} {:>9} {:>7}",
        "sensing", "bridge", "samples", "p50 ms", "p99 ms", "max ms", "min ms", "missed"
    );
    for r in &rows {
        println!(
            "{:>7} Hz {:>7} Hz {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>7}",
            r.sensing_hz,
            r.bridge_hz,
            r.samples.len(),
            percentile(&r.samples, 0.5),
            percentile(&r.samples, 0.99),
            r.samples.last().copied().unwrap_or(f64::NAN),
            r.samples.first().copied().unwrap_or(f64::NAN),
            r.missed
        );
    }
    println!(
        "(the floor is structural: up to one sensing period waiting for the service's tick, up to one bridge tick \
         waiting for the setpoint; the radio itself, 10-26 ms on hardware, is not in these numbers)"
    );
}
