//! `skein up SCENARIO --hardware HW.toml`: one switch from the simulated world to real
//! vehicles. Here the "hardware" is the fake Crazyflie firmware (five vehicles on CrazySim-
//! style UDP links, two radios' broadcast ports) streaming its mocap as OptiTrack Motive
//! does (NatNet over loopback UDP); it opens no Zenoh session, as real vehicles and a real
//! Motive do not. The launcher starts everything else from the hardware file: the router
//! with the ACL, `skein-natnet`, `skein-sensing`, one `skein-crazyflie` per radio and the
//! five unchanged agents. The test only reads what is left afterwards.

mod cf_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use cf_support::*;
use skein_tests::*;

/// The example scenario for five Crazyflies, flown here on the fake firmware.
fn scenario() -> PathBuf {
    root().join("examples/pyramid/crazyflies.toml")
}

/// A hardware file for the fake firmware: its UDP ports as the radios' links and
/// broadcasts, its NatNet stream as the mocap. The envelope is the closed-loop tests'
/// (a larger box than the authors' room, and `mocap_timeout_s = 0.5` instead of 0.2 s
/// because on a loaded 2-core host the fake itself stalls for 200 ms at times: see
/// tests/tests/cf_support).
fn hardware_file(motive: &str, ports: &[u16], broadcast: &[u16]) -> String {
    let mut t = format!(
        "[mocap]\nsource = 'natnet'\nserver = '{motive}'\nup_axis = 'y'\n\
         [bridge]\nrate_hz = 50.0\n[bridge.safety]\nfence_min = [-3.0, -3.0, -0.05]\n\
         fence_max = [3.0, 3.0, 2.5]\nmocap_timeout_s = 0.5\n"
    );
    for (r, agents) in [vec![0u32, 1, 2], vec![3, 4]].iter().enumerate() {
        t += &format!("[[radio]]\nbroadcast = 'udp://127.0.0.1:{}'\n", broadcast[r]);
        for (k, &a) in agents.iter().enumerate() {
            t += &format!(
                "[[radio.vehicle]]\nagent = {a}\nuri = 'udp://127.0.0.1:{}'\npose_id = {}\n",
                ports[a as usize],
                k + 1
            );
        }
    }
    t
}

fn up(args: &[&str], runtime: &Path, limit: Duration) -> std::process::Output {
    run_with_deadline(
        Command::new(bin("skein"))
            .arg("up")
            .args(args)
            .env("SKEIN_RUNTIME_DIR", runtime),
        limit,
    )
}

#[test]
fn skein_up_with_a_hardware_file_flies_the_pyramid_on_the_fake_firmware_and_lands() {
    let _g = heavy();
    let dir = scratch("hwup");
    let free = free_udp_ports(8);
    let (ports, broadcast, motive) = (&free[..5], &free[5..7], format!("127.0.0.1:{}", free[7]));
    let hw = dir.join("hardware.toml");
    std::fs::write(&hw, hardware_file(&motive, ports, broadcast)).unwrap();
    let join = |p: &[u16]| p.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
    let record = dir.join("firmware.jsonl");
    let fake = spawn_logged(
        &bin("skein-fake-crazyflie"),
        &strings(&[
            "--scenario",
            scenario().to_str().unwrap(),
            "--ports",
            &join(ports),
            "--broadcast",
            &join(broadcast),
            "--natnet",
            &motive,
            "--record",
            record.to_str().unwrap(),
        ]),
        &[],
        &dir.join("fake.log"),
    );
    let run = dir.join("run");
    let out = up(
        &[
            scenario().to_str().unwrap(),
            "--hardware",
            hw.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--swarm",
            "hwup",
        ],
        &dir.join("runtime"),
        // Take-off through the preflight gate, up to the scenario's 120 s formation phase
        // and the landing; the launcher's own landing limit is 60 s.
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let logs = format!("stdout:\n{stdout}\nstderr:\n{stderr}\nlogs in {}", run.display());
    assert_eq!(out.status.code(), Some(0), "{logs}");
    assert!(stdout.contains("swarm up: 5 vehicles flying"), "{logs}");
    assert!(!stderr.contains("panicked"), "{logs}");

    // What the launcher derived and started, from the hardware file alone.
    for b in ["radio-0", "radio-1"] {
        let f = run.join("hardware").join(format!("bridge-{b}.toml"));
        let cfg = skein_crazyflie::config::BridgeConfig::load(&f).unwrap();
        assert_eq!(cfg.limits.mocap_timeout_s, 0.5, "{b}: [bridge] reached it");
        assert!(run.join(format!("bridge-{b}.log")).is_file(), "{b}'s log");
    }
    let mocap_log = std::fs::read_to_string(run.join("mocap.log")).unwrap();
    assert!(
        mocap_log.contains("connected to the NatNet server"),
        "{mocap_log}"
    );
    assert!(run.join("sensing.log").is_file() && !run.join("world.log").exists());
    assert!(run.join("recording.mcap").is_file(), "the observer recorded");

    // The launcher's summary: converged on the mocap, every vehicle landed on its land.
    let s = read_json(&run.join("hardware-summary.json"));
    assert_eq!(s["end_reason"], "converged", "{s:#}");
    assert_eq!(s["converged"], true, "{s:#}");
    assert!(s["formation_error"].as_f64().unwrap() < 0.01, "{s:#}");
    assert_eq!(s["all_down"], true, "{s:#}");
    assert_eq!(s["mocap"], "natnet");
    assert_eq!(s["bridges"], serde_json::json!(["radio-0", "radio-1"]));
    assert!(s["mocap_frames"].as_u64().unwrap() > 500, "{s:#}");
    // Collision radius of the scenario's vehicles: 2 x 0.1 m.
    assert!(s["min_separation_m"].as_f64().unwrap() > 0.2, "{s:#}");
    for v in s["vehicles"].as_array().unwrap() {
        assert_eq!(v["phase"], "Landed", "{s:#}");
        assert_eq!(v["reason"], "operator-land", "{s:#}");
    }

    // The firmware's side, independent of the launcher's judgement.
    let mut fake = fake;
    unsafe {
        libc::kill(fake.0.id() as i32, libc::SIGTERM);
    }
    assert!(
        wait_until(Duration::from_secs(20), || fake
            .0
            .try_wait()
            .ok()
            .flatten()
            .is_some()),
        "the fake firmware did not stop on SIGTERM"
    );
    let rec = read_recording(&record);
    let events: Vec<(usize, &str)> = rec
        .iter()
        .filter_map(|r| match r {
            Rec::Event { vehicle, event, .. } => Some((*vehicle, event.as_str())),
            _ => None,
        })
        .collect();
    for v in 0..5 {
        let count = |e: &str| events.iter().filter(|&&(w, x)| w == v && x == e).count();
        assert_eq!(count("takeoff"), 1, "vehicle {v}: {events:?}");
        assert!(count("landed") >= 1, "vehicle {v} landed: {events:?}");
        for bad in [
            "level-out",
            "motor-cut",
            "crash",
            "setpoint-on-ground",
            "stop-in-air",
            "estop",
        ] {
            assert_eq!(count(bad), 0, "vehicle {v} {bad}: {events:?}");
        }
    }
    // The formation the vehicles held when the first land went out on a radio link
    // (notify-stop, then the high-level land `80 08`), from the firmware's own mocap.
    let first_land = rec
        .iter()
        .find_map(|r| match r {
            Rec::Rx {
                t_ns,
                vehicle: Some(_),
                bytes,
                ..
            } if bytes.starts_with(&[0x80, 0x08]) => Some(*t_ns),
            _ => None,
        })
        .expect("a land command on a vehicle's link");
    let held = rec
        .iter()
        .rev()
        .find_map(|r| match r {
            Rec::Mocap { t_ns, pos, .. } if *t_ns < first_land => {
                pos.iter().copied().collect::<Option<Vec<[f64; 3]>>>()
            }
            _ => None,
        })
        .expect("a full mocap sample before the landing");
    let e = skein_config::geometry::formation_error(&held, &PYRAMID);
    assert!(e < 0.01, "the firmware's mocap at the landing: error {e}");
}

#[test]
fn a_broken_hardware_file_is_refused_with_the_reason_and_exit_2_before_anything_starts() {
    let dir = scratch("hwbad");
    let free = free_udp_ports(8);
    let good = hardware_file("127.0.0.1:1511", &free[..5], &free[5..7]);
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "unknown agent",
            good.replace("agent = 4\n", "agent = 9\n"),
            "agent 9 is not in the scenario",
        ),
        (
            "duplicate body",
            good.replace("agent = 3\n", "agent = 3\nbody = 'cf1'\n"),
            "body \"cf1\" is given to agents 0 and 3",
        ),
        (
            "agent twice",
            good.replace("agent = 4\n", "agent = 3\n"),
            "agent 3 has two vehicles",
        ),
        (
            "agent without radio",
            {
                let cut = good.rfind("[[radio.vehicle]]").unwrap();
                good[..cut].to_owned()
            },
            "agent 4 has no vehicle",
        ),
        (
            "unknown mocap source",
            good.replace("source = 'natnet'", "source = 'vicon'"),
            "[mocap] source = \"vicon\"",
        ),
        (
            "bad bridge setting",
            good.replace("rate_hz = 50.0", "rate_hz = 5000.0"),
            "rate_hz",
        ),
        ("not TOML", "[[radio]\n".into(), "hardware file"),
    ];
    for (k, (what, text, needle)) in cases.iter().enumerate() {
        let hw = dir.join(format!("bad-{k}.toml"));
        std::fs::write(&hw, text).unwrap();
        let run = dir.join(format!("run-{k}"));
        let o = up(
            &[
                scenario().to_str().unwrap(),
                "--hardware",
                hw.to_str().unwrap(),
                "--out",
                run.to_str().unwrap(),
            ],
            &dir.join("runtime"),
            Duration::from_secs(30),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains(needle), "{what}: expected {needle:?} in {err}");
        assert!(
            err.contains(hw.to_str().unwrap()),
            "{what}: names the file: {err}"
        );
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert!(!run.exists(), "{what}: nothing was started");
    }
    // A file that does not exist, and a scenario the mocap does not sense.
    let o = up(
        &[
            scenario().to_str().unwrap(),
            "--hardware",
            dir.join("missing.toml").to_str().unwrap(),
        ],
        &dir.join("runtime"),
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.toml"));
    let hw = dir.join("good.toml");
    std::fs::write(&hw, &good).unwrap();
    let demo = root().join("examples/pyramid/demo.toml");
    let o = up(
        &[demo.to_str().unwrap(), "--hardware", hw.to_str().unwrap()],
        &dir.join("runtime"),
        Duration::from_secs(30),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("source = \"vicon\""), "{err}");
}
