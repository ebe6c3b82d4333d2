//! `skein preflight` and the bridge's take-off gate, against the fake Crazyflie firmware and
//! the real radio bridge on a loopback router (default-deny ACL, one login per process;
//! `skein preflight` runs with the observer's read-only login). Two radios, 3 + 2 vehicles,
//! as in `crazyflie_bridge.rs`.
//!
//! - a healthy swarm passes (exit 0), and the bridge's own checks pass too: without agents
//!   the only thing it still waits for is their commands;
//! - a low battery on one vehicle and a body missing from the mocap fail (exit 1), naming
//!   the vehicle and the check; the bridge waits for the same reason;
//! - a 50 Hz mocap fails every vehicle's rate check, and with sensing and five agents
//!   commanding, everything else ready, the bridge never takes off.
//!
//! Waits are on conditions with generous deadlines; nothing is timed by a sleep.

mod cf_support;

use std::time::Duration;

use cf_support::*;
use skein_protocol::RadioPhase;
use skein_tests::*;

const RADIOS: [&[u32]; 2] = [&[0, 1, 2], &[3, 4]];

/// The closed-loop tests' pyramid with its mocap at `mocap_hz`.
fn scenario(mocap_hz: f64) -> String {
    let s = PYRAMID_SCENARIO.replacen(
        "[mocap]\nrate_hz = 100.0\n",
        &format!("[mocap]\nrate_hz = {mocap_hz}\n"),
        1,
    );
    assert!(
        s.contains(&format!("rate_hz = {mocap_hz}\n")),
        "the mocap rate is set"
    );
    s
}

fn start(name: &str, mocap_hz: f64, fake_args: &[&str], agents: bool) -> Swarm {
    Swarm::start(
        name,
        Layout {
            radios: RADIOS.iter().map(|r| r.to_vec()).collect(),
            scenario: scenario(mocap_hz),
            fake_args: strings(fake_args),
            rate_hz: 50.0,
            agents,
            split_bridges: false,
        },
    )
}

/// The table row of `agent` (it starts with the agent's id and its body's name).
fn row(out: &str, agent: u32) -> &str {
    let body = format!("cf{}", agent + 1);
    out.lines()
        .find(|l| {
            let mut w = l.split_whitespace();
            w.next() == Some(&agent.to_string()) && w.next() == Some(&body)
        })
        .unwrap_or_else(|| panic!("no row for agent {agent}:\n{out}"))
}

fn no_take_off(rec: &[Rec]) {
    for r in rec {
        if let Rec::Event { vehicle, event, .. } = r {
            assert_ne!(event, "takeoff", "vehicle {vehicle} took off");
        }
        if let Rec::Rx { bytes, vehicle, .. } = r {
            // High-level commander (port 8), type 7: take-off.
            assert!(
                !(bytes.first() == Some(&0x80) && bytes.get(1) == Some(&0x07)),
                "a take-off went out to {vehicle:?}"
            );
        }
    }
}

#[test]
fn preflight_passes_on_a_healthy_fake_swarm() {
    let _g = heavy();
    let mut swarm = start("pfok", 100.0, &[], false);
    // The bridge connected to every vehicle and heard its battery and link numbers; its own
    // preflight passed, so without agents all it waits for is their commands.
    swarm.wait(
        Duration::from_secs(60),
        "every vehicle waits only for its agent",
        |s| {
            (0..5).all(|a| {
                s.vehicle(a).is_some_and(|v| {
                    v.phase == RadioPhase::Waiting
                        && v.reason == "no-command"
                        && v.latency_ms.is_some()
                        && v.supervisor.is_some()
                })
            })
        },
    );
    let (code, out) = swarm.preflight(30.0);
    println!("{out}");
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("preflight: PASS"), "{out}");
    for a in 0..5 {
        let r = row(&out, a);
        assert_eq!(r.matches("PASS").count(), 6, "agent {a}: {r}");
        // The bridge's word, as of its latest telemetry: on the ground. (Its reason was
        // `no-command` above; at load 10+ its own rate check fails now and then too.)
        assert!(r.contains("waiting ("), "agent {a}: {r}");
        // The fake's 100 Hz on the mocap clock, counted by `skein preflight` itself (frames
        // lost on the way on a loaded host lower it: seen 95.8 Hz; a PASS is 80-120).
        let hz: f64 = r
            .split_whitespace()
            .nth(4)
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{r}"));
        assert!((80.0..=100.5).contains(&hz), "agent {a}: {hz} Hz");
        assert!(r.contains("4.10 V"), "agent {a}: {r}");
    }
    no_take_off(&swarm.stop_fake());
}

#[test]
fn preflight_fails_on_a_low_battery_and_a_body_missing_from_mocap() {
    let _g = heavy();
    let mut swarm = start(
        "pflow",
        100.0,
        &["--vbat-of", "2=3.75", "--hide-body", "3"],
        false,
    );
    swarm.wait(
        Duration::from_secs(60),
        "the bridge holds vehicle 2 for its battery and 3 for its mocap",
        |s| {
            let reason = |a| s.vehicle(a).map(|v| v.reason.clone()).unwrap_or_default();
            reason(2) == "preflight-battery"
                && reason(3) == "no-mocap"
                && [0, 1, 4].iter().all(|&a| reason(a) == "no-command")
        },
    );
    let mut want = strings(&[
        "FAIL agent 2 (cf3) battery: 3.75 V (below the 3.8 V warning level",
        "FAIL agent 3 (cf4) mocap-rate: 0.0 Hz",
        "FAIL agent 3 (cf4) tracking: missing",
    ]);
    let (code, out) = preflight_until(&swarm, &swarm.bridge_cfg, 5.0, &want);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("preflight: FAIL"), "{out}");
    let has = |s: &str| out.lines().any(|l| l.starts_with(s));
    assert!(
        has("FAIL agent 2 (cf3) battery: 3.75 V (below the 3.8 V warning level"),
        "{out}"
    );
    assert!(has("FAIL agent 3 (cf4) tracking: missing"), "{out}");
    assert!(has("FAIL agent 3 (cf4) mocap-rate"), "{out}");
    for a in [0, 1, 4] {
        assert!(!out.contains(&format!("FAIL agent {a} ")), "agent {a}: {out}");
        assert_eq!(row(&out, a).matches("PASS").count(), 6, "{out}");
    }
    assert!(row(&out, 2).contains("waiting ("), "{out}");

    // A source that is not there: the file names a third radio no bridge serves. Its
    // vehicle fails with the reason, within the timeout; the others still pass.
    let extra = swarm.dir.join("bridge-extra.toml");
    let mut text = std::fs::read_to_string(&swarm.bridge_cfg).unwrap();
    text += "[[radio]]\nbroadcast = 'udp://127.0.0.1:9'\n[[radio.vehicle]]\nagent = 5\nuri = 'udp://127.0.0.1:9'\npose_id = 1\n";
    std::fs::write(&extra, text).unwrap();
    for check in [
        "mocap-rate",
        "tracking",
        "latency",
        "link-quality",
        "battery",
        "supervisor",
    ] {
        want.push(format!("FAIL agent 5 (cf6) {check}: "));
    }
    let (code, out) = preflight_until(&swarm, &extra, 3.0, &want);
    assert_eq!(code, 1, "{out}");
    for check in ["latency", "link-quality", "battery", "supervisor"] {
        assert!(
            has_line(
                &out,
                &format!("FAIL agent 5 (cf6) {check}: - (no telemetry from the radio bridge's radio 2")
            ),
            "{check}: {out}"
        );
    }
    assert!(has_line(&out, "FAIL agent 5 (cf6) tracking: missing"), "{out}");
    assert_eq!(row(&out, 0).matches("PASS").count(), 6, "{out}");
    no_take_off(&swarm.stop_fake());
}

fn has_line(out: &str, start: &str) -> bool {
    out.lines().any(|l| l.starts_with(start))
}

/// Run `skein preflight` until its FAIL lines are exactly those starting with `want`, for at
/// most a minute; the last run's exit code and output. (A loaded host now and then drops
/// enough mocap frames on the way to fail a healthy vehicle's rate for a moment: seen
/// 62 Hz delivered while other builds ran. Preflight is right to fail then; the test waits
/// for the condition it checks.)
fn preflight_until(
    swarm: &Swarm,
    config: &std::path::Path,
    timeout_s: f64,
    want: &[String],
) -> (i32, String) {
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let (code, out) = swarm.preflight_with(config, timeout_s);
        let fails: Vec<&str> = out.lines().filter(|l| l.starts_with("FAIL ")).collect();
        let exact = fails.len() == want.len()
            && want
                .iter()
                .all(|w| fails.iter().any(|f| f.starts_with(w.as_str())));
        if exact || std::time::Instant::now() >= deadline {
            println!("{out}");
            return (code, out);
        }
    }
}

#[test]
fn bad_arguments_exit_2_and_an_unreachable_router_is_a_failure() {
    let dir = scratch("pfargs");
    let cfg = dir.join("bridge.toml");
    std::fs::write(
        &cfg,
        "[[radio]]\n[[radio.vehicle]]\nagent = 0\nuri = 'udp://127.0.0.1:9'\npose_id = 1\n",
    )
    .unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin("skein"))
            .arg("preflight")
            .args(args)
            .env_remove(skein_bus::ENV_USER)
            .env_remove(skein_bus::ENV_PASSWORD)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out.status.code().unwrap_or(-1), text)
    };
    let c = cfg.to_str().unwrap();
    let missing = dir.join("missing.toml");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "rate_hz = 1.0\n").unwrap();
    for (args, needle) in [
        (vec!["--config", missing.to_str().unwrap()], "missing.toml"),
        (vec!["--config", bad.to_str().unwrap()], "rate_hz"),
        (vec!["--config", c, "--timeout", "0"], "--timeout"),
        (vec!["--config", c, "--timeout", "NaN"], "--timeout"),
        (vec!["--config", c, "--swarm", "a/b"], "swarm name"),
        (vec!["--timeout", "1"], "--config"),
    ] {
        let (code, out) = run(&args);
        assert_eq!(code, 2, "{args:?}: {out}");
        assert!(out.contains(needle), "{args:?}: {out}");
        assert!(!out.contains("panicked"), "{out}");
    }
    // Nobody listens on the port: a failure with the reason, within the timeout.
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let t0 = std::time::Instant::now();
    let (code, out) = run(&["--config", c, "--connect", &ep, "--timeout", "2"]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("cannot reach the router"), "{out}");
    assert!(
        t0.elapsed() < Duration::from_secs(60),
        "it gave up: {:?}",
        t0.elapsed()
    );
}

#[test]
fn the_bridge_does_not_take_off_before_preflight_passes() {
    let _g = heavy();
    // Mocap at 50 Hz: the agents measure and command (sensing does not mind the rate), the
    // links, batteries and supervisors are fine; only the preflight's rate check fails.
    let mut swarm = start("pfgate", 50.0, &[], true);
    swarm.wait(
        Duration::from_secs(90),
        "every agent commands its waiting vehicle for 4 s",
        |s| {
            (0..5).all(|a| {
                s.vehicle(a).is_some_and(|v| {
                    v.phase == RadioPhase::Waiting
                        && v.reason == "preflight-mocap-rate"
                        && v.commands.saturating_sub(v.stale_commands) >= 200
                        && v.cmd_age_s.is_some_and(|c| c < 1.0)
                })
            })
        },
    );
    let want: Vec<String> = (0..5)
        .map(|a| format!("FAIL agent {a} (cf{}) mocap-rate: ", a + 1))
        .collect();
    let (code, out) = preflight_until(&swarm, &swarm.bridge_cfg, 5.0, &want);
    assert_eq!(code, 1, "{out}");
    for a in 0..5 {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("FAIL agent {a} (cf{}) mocap-rate: ", a + 1)))
            .unwrap_or_else(|| panic!("agent {a}: {out}"));
        assert!(line.contains("outside 80-120 Hz"), "{line}");
        let hz: f64 = line
            .split("mocap-rate: ")
            .nth(1)
            .and_then(|x| x.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{line}"));
        assert!(hz > 25.0 && hz <= 50.5, "{line}");
        assert_eq!(
            out.matches(&format!("FAIL agent {a} ")).count(),
            1,
            "only the rate fails: {out}"
        );
    }
    {
        let s = swarm.seen.lock().unwrap();
        assert!(
            s.phases.iter().all(|(_, p)| *p == RadioPhase::Waiting),
            "{:?}",
            s.phases
        );
    }
    no_take_off(&swarm.stop_fake());
}
