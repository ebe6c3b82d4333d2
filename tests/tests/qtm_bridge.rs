//! The Qualisys QTM bridge (`skein-qtm`) against a fake QTM real-time server on loopback
//! TCP (`skein_mocap::qtm::fake`).
//!
//! - First the fake itself is checked with an independent client: Qualisys' own Python SDK
//!   (`qtm-rt` 3.1.0; scripts/test installs it; tests/python/qtm_oracle.py) connects, reads
//!   the 6D bodies' names with Python's XML parser and streams 6D frames, and finds exactly
//!   what the script sent. So the bytes the bridge is tested on are QTM's format as Qualisys'
//!   SDK reads it, not only as Skein's own decoder does.
//! - Then the bridge as a process (router with the default-deny ACL, the `mocap` login, the
//!   test as an observer): the frames on the bus carry the script's bodies under QTM's
//!   names, in metres, with the rotation as a quaternion and untracked bodies occluded; an
//!   error packet, a data packet without 6D and a truncated one are counted while the stream
//!   goes on; QTM closing the connection is followed by a reconnection; SIGTERM exits cleanly.

use std::process::Command;
use std::time::Duration;

use skein_deploy::acl::Role;
use skein_mocap::qtm::fake::{FakeQtm, Script};
use skein_mocap::qtm::wire::{self, matrix, Body6d, Frame6d};
use skein_tests::mocap_watch::{MocapSeen, MocapWatch};
use skein_tests::*;

const RATE_HZ: f64 = 100.0;
const FIRST: u32 = 9000;

fn names() -> Vec<String> {
    ["cf1", "cf2", "wand & <tool>"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Body 0 moves and yaws, body 1 is untracked every fifth frame, body 2 stands still.
fn body(k: u32, i: usize) -> Body6d {
    let yaw = 0.01 * k as f64;
    match i {
        0 => Body6d {
            position_mm: [500.0 + k as f32, -250.5, 700.25],
            rotation: matrix([0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]),
        },
        1 if k % 5 == 2 => Body6d {
            position_mm: [f32::NAN; 3],
            rotation: [f32::NAN; 9],
        },
        1 => Body6d {
            position_mm: [-1000.0, 1500.0, 1100.0],
            rotation: matrix([0.0, 0.0, 0.0, 1.0]),
        },
        _ => Body6d {
            position_mm: [0.0, 0.0, 50.0],
            rotation: matrix([0.5, 0.5, 0.5, 0.5]),
        },
    }
}

fn frame(k: u32) -> Frame6d {
    Frame6d {
        timestamp_us: 1_000_000 + i64::from(k) * 10_000,
        frame_number: FIRST + k,
        drop_rate: 0,
        out_of_sync: 0,
        bodies: (0..3).map(|i| body(k, i)).collect(),
    }
}

fn script() -> Script {
    Box::new(|k| Some(frame(k)))
}

fn f32s(v: &serde_json::Value) -> Vec<Option<f32>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().map(|x| x as f32))
        .collect()
}

#[test]
fn qualisys_own_sdk_reads_the_fakes_stream_as_the_script_says() {
    require_python("qtm_rt", "qtm-rt==3.1.0");
    let fake = FakeQtm::start(names(), RATE_HZ, script()).unwrap();
    let out = run_with_deadline(
        Command::new("python3")
            .arg(root().join("tests/python/qtm_oracle.py"))
            .arg("127.0.0.1")
            .arg(fake.addr().port().to_string())
            .arg("50"),
        Duration::from_secs(60),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "qtm-rt against the fake:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines[0]["kind"], "qtm_version");
    assert_eq!(
        lines[1]["names"],
        serde_json::json!(names()),
        "names through Python's XML parser"
    );
    let frames = &lines[2..];
    assert_eq!(frames.len(), 50);
    let k0 = frames[0]["frame"].as_u64().unwrap() as u32 - FIRST;
    for (j, f) in frames.iter().enumerate() {
        let k = k0 + j as u32;
        assert_eq!(
            f["frame"].as_u64().unwrap() as u32,
            FIRST + k,
            "consecutive frames"
        );
        assert_eq!(f["timestamp"].as_i64().unwrap(), frame(k).timestamp_us);
        assert_eq!(f["count"], 3);
        for (i, b) in f["bodies"].as_array().unwrap().iter().enumerate() {
            let want = body(k, i);
            let (pos, rot) = (f32s(&b[0]), f32s(&b[1]));
            if want.position_mm[0].is_nan() {
                assert!(
                    pos.iter().chain(&rot).all(|x| x.is_none()),
                    "frame {k} body {i}: NaN"
                );
                continue;
            }
            let bits = |v: &[Option<f32>]| v.iter().map(|x| x.unwrap().to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&pos),
                want.position_mm.map(f32::to_bits).to_vec(),
                "frame {k} body {i}"
            );
            assert_eq!(
                bits(&rot),
                want.rotation.map(f32::to_bits).to_vec(),
                "frame {k} body {i}"
            );
        }
    }
    let cmds = fake.stats().commands;
    assert!(
        cmds.iter()
            .any(|c| c.eq_ignore_ascii_case("streamframes allframes 6d")),
        "{cmds:?}"
    );
}

#[test]
fn frames_from_a_fake_qtm_reach_the_bus_and_bad_packets_are_counted() {
    let _g = heavy();
    let name = "qtmbridge";
    let MocapWatch {
        dir,
        secrets,
        endpoint: ep,
        seen,
        // Held to the end (dropped in reverse: the observer before its runtime, the
        // router last): the router, the observer's runtime and session.
        router: _router,
        rt: _rt,
        observer: _observer,
        keys: _,
    } = MocapWatch::start(name);
    let fake = FakeQtm::start(names(), RATE_HZ, script()).unwrap();
    let mut bridge = spawn_logged(
        &bin("skein-qtm"),
        &strings(&[
            "--connect",
            &ep,
            "--swarm",
            name,
            "--server",
            &fake.addr().to_string(),
            "--status-period-s",
            "0.1",
        ]),
        &login_env(secrets.credentials(Role::Mocap)),
        &dir.join("bridge.log"),
    );
    let wait = |limit: u64, what: &str, cond: &dyn Fn(&MocapSeen) -> bool| {
        let ok = wait_until(Duration::from_secs(limit), || cond(&seen.lock().unwrap()));
        assert!(ok, "{what}: not within {limit} s; logs in {}", dir.display());
    };
    let counter = |s: &MocapSeen, c: &str| s.counter(c);
    wait(30, "100 frames on the bus", &|s| s.frames.len() >= 100);
    {
        let s = seen.lock().unwrap();
        for f in &s.frames {
            let k = f.frame_number as u32 - FIRST;
            assert_eq!(f.timestamp_us, frame(k).timestamp_us as u64);
            assert_eq!(f.latency_us, 0, "QTM's 6D stream reports no latency");
            assert_eq!(f.bodies.len(), 3);
            for (i, b) in f.bodies.iter().enumerate() {
                assert_eq!(b.name, names()[i]);
                let want = body(k, i);
                assert_eq!(b.occluded, want.position_mm[0].is_nan(), "frame {k} body {i}");
                if b.occluded {
                    continue;
                }
                assert_eq!(
                    b.position,
                    want.position_mm.map(|x| f64::from(x) / 1000.0),
                    "metres, Z up"
                );
                let q = wire::quaternion(&want.rotation).unwrap();
                assert!(
                    b.quaternion.iter().zip(&q).all(|(a, c)| (a - c).abs() < 1e-12),
                    "frame {k} body {i}: {:?} against {q:?}",
                    b.quaternion
                );
            }
        }
        // Body 0's yaw: the quaternion's angle about z is the script's.
        let f = s.frames.last().unwrap();
        let [x, y, z, w] = f.bodies[0].quaternion;
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let k = f.frame_number as u32 - FIRST;
        assert!((yaw - 0.01 * f64::from(k)).abs() < 1e-6, "yaw {yaw} at frame {k}");
    }

    // Bad input from QTM's side: counted, and the stream goes on.
    fake.inject(&wire::text_packet(wire::ERROR, "Command not supported"))
        .unwrap();
    let mut no6d = frame(0);
    no6d.bodies.clear();
    let mut p = wire::encode_6d(&no6d);
    p[20..24].copy_from_slice(&1u32.to_le_bytes()); // the component claims to be 3D
    fake.inject(&wire::encode(wire::DATA, &p)).unwrap();
    let good = wire::encode_6d(&frame(1));
    fake.inject(&wire::encode(wire::DATA, &good[..good.len() - 7]))
        .unwrap();
    let n = seen.lock().unwrap().frames.len();
    wait(20, "the three bad packets counted, frames going on", &|s| {
        counter(s, "errors") >= 1
            && counter(s, "no_6d") >= 1
            && counter(s, "malformed") >= 1
            && s.frames.len() >= n + 50
    });

    // QTM closes the connection: the bridge connects again and frames come back.
    fake.disconnect();
    wait(30, "a second connection", &|s| counter(s, "connects") >= 2);
    let n = seen.lock().unwrap().frames.len();
    wait(20, "frames after reconnecting", &|s| s.frames.len() >= n + 50);
    assert!(fake.stats().connects >= 2);

    unsafe {
        libc::kill(bridge.0.id() as i32, libc::SIGTERM);
    }
    let ok = wait_until(Duration::from_secs(20), || {
        bridge.0.try_wait().ok().flatten().is_some()
    });
    assert!(ok, "the bridge did not stop on SIGTERM");
    assert!(bridge.0.wait().unwrap().success());
    let log = std::fs::read_to_string(dir.join("bridge.log")).unwrap();
    assert!(
        log.contains("counters at exit") && !log.contains("panicked"),
        "{log}"
    );
}

#[test]
fn bad_settings_are_refused_with_one_line() {
    for args in [
        &["--server", "qtm.local"][..],
        &["--server", "10.0.0.5:x"],
        &["--server", "127.0.0.1", "--silence-s", "0"],
    ] {
        let out = run_with_deadline(Command::new(bin("skein-qtm")).args(args), Duration::from_secs(20));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line: {err}");
    }
}
