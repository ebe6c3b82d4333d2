//! The NatNet mocap bridge (`skein-natnet`) as a process: a router with the default-deny
//! ACL and one login per process, a fake Motive on loopback UDP (`skein_mocap::fake`,
//! built only on the `natnet` crate's encoders: SERVERINFO, MODELDEF and
//! `SyntheticServer` frames), the real bridge with its own `mocap` login, and the test
//! watching the bus as an observer.
//!
//! - The frames on `mocap/frame` carry the fake's bodies under their MODELDEF names, with
//!   Motive's Y-up poses turned to Skein's Z up, (x, y, z, w) quaternions, the occlusion
//!   of a dropped-out body, the frame numbers, timestamps and latencies Motive sent.
//! - Garbage from the server's address, a NaN pose, an unknown body and a datagram from
//!   another host are counted (on `mocap/status`), logged only a few times, and the
//!   stream goes on; SIGTERM ends the bridge cleanly with its counters in the log.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::zenoh;
use skein_deploy::acl::{Role, Secrets};
use skein_mocap::fake::{FakeMotive, Script, CLOCK_HZ};
use skein_mocap::natnet::{ModelDef, PlannedBody, SyntheticServer, Version};
use skein_protocol::{decode, Keys, Sensing, SensingStatus};
use skein_tests::mocap_watch::{MocapSeen, MocapWatch};
use skein_tests::*;
use zenoh::Wait;

const RATE_HZ: f64 = 100.0;
const FIRST_FRAME: i32 = 5000;
/// 2.5 ms from mid-exposure to transmit, in the fake's 10 MHz ticks.
const LATENCY_TICKS: u64 = 25_000;
const YAW: f32 = 0.3;

/// Motive's poses (Y up) of the fake's bodies in frame `k`.
fn cf1_position(k: u32) -> [f32; 3] {
    // 0.7 m up (Motive's y), drifting along Motive's x, 0.25 m along Motive's -z.
    [0.5 + 0.001 * (k % 200) as f32, 0.7, -0.25]
}
const CF2_POSITION: [f32; 3] = [-0.5, 1.1, 1.0];
const OBSTACLE_POSITION: [f32; 3] = [0.0, 0.05, 0.0];

fn cf2_dropped_out(k: u32) -> bool {
    k % 10 == 3
}

/// Yaw about Motive's up axis (y), scalar last.
fn yaw_quaternion() -> [f32; 4] {
    [0.0, (YAW / 2.0).sin(), 0.0, (YAW / 2.0).cos()]
}

fn model() -> ModelDef {
    skein_mocap::fake::model_for(&["cf1", "cf2", "obstacle"].map(String::from))
}

fn server() -> SyntheticServer {
    SyntheticServer::new(Version::V4_1, CLOCK_HZ)
}

/// Frame `k`: cf1 moving, cf2 out every tenth frame, a static obstacle and body 7, which
/// Motive's model definition does not name.
fn script() -> Script {
    Box::new(|k| {
        let mut bodies = vec![PlannedBody::tracked(1, cf1_position(k), yaw_quaternion())];
        bodies.push(if cf2_dropped_out(k) {
            PlannedBody::dropout(2)
        } else {
            PlannedBody::tracked(2, CF2_POSITION, [0.0, 0.0, 0.0, 1.0])
        });
        bodies.push(PlannedBody::tracked(3, OBSTACLE_POSITION, [0.0, 0.0, 0.0, 1.0]));
        bodies.push(PlannedBody::tracked(7, [0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        let mut f = server().frame(FIRST_FRAME + k as i32, 10.0 + f64::from(k) / RATE_HZ, &bodies);
        f.timing.transmit = f.timing.camera_mid_exposure + LATENCY_TICKS;
        Some(f)
    })
}

type Seen = MocapSeen;

struct Rig {
    dir: PathBuf,
    seen: Arc<Mutex<Seen>>,
    fake: FakeMotive,
    bridge: KillOnDrop,
    observer: zenoh::Session,
    keys: Keys,
    secrets: Secrets,
    endpoint: String,
    _others: Vec<KillOnDrop>,
    rt: tokio::runtime::Runtime,
    _router: KillOnDrop,
}

impl Rig {
    fn start(name: &str) -> Rig {
        Rig::start_with(name, &[], |_, _, _| Vec::new())
    }

    /// `extra`: more bridge arguments; `more` starts other processes given the router's
    /// endpoint and the logins.
    fn start_with(
        name: &str,
        extra: &[&str],
        more: impl FnOnce(&Path, &str, &Secrets) -> Vec<KillOnDrop>,
    ) -> Rig {
        let MocapWatch {
            dir,
            keys,
            secrets,
            endpoint: ep,
            seen,
            rt,
            observer,
            router,
        } = MocapWatch::start(name);
        let others = more(&dir, &ep, &secrets);
        let fake = FakeMotive::start(model(), RATE_HZ, script()).unwrap();
        let mut args = strings(&[
            "--connect",
            &ep,
            "--swarm",
            name,
            "--server",
            &fake.addr().to_string(),
            "--up-axis",
            "y",
            "--status-period-s",
            "0.1",
        ]);
        args.extend(strings(extra));
        let bridge = spawn_logged(
            &bin("skein-natnet"),
            &args,
            &login_env(secrets.credentials(Role::Mocap)),
            &dir.join("bridge.log"),
        );
        Rig {
            dir,
            seen,
            fake,
            bridge,
            observer,
            keys,
            secrets,
            endpoint: ep,
            _others: others,
            rt,
            _router: router,
        }
    }

    fn wait(&self, limit: Duration, what: &str, cond: impl Fn(&Seen) -> bool) {
        let ok = wait_until(limit, || cond(&self.seen.lock().unwrap()));
        if !ok {
            let s = self.seen.lock().unwrap();
            panic!(
                "{what}: not within {limit:?}; {} frames, status {:?}, fake {:?}; logs in {}",
                s.frames.len(),
                s.status,
                self.fake.stats(),
                self.dir.display()
            );
        }
    }

    fn counter(&self, name: &str) -> u64 {
        counter(&self.seen.lock().unwrap(), name)
    }
}

fn counter(s: &Seen, name: &str) -> u64 {
    s.counter(name)
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
}

#[test]
fn frames_from_a_fake_motive_reach_the_bus_z_up_with_names_and_metadata() {
    let rig = Rig::start("natnet");
    rig.wait(Duration::from_secs(60), "200 mocap frames on the bus", |s| {
        s.frames.len() >= 200
    });
    rig.wait(
        Duration::from_secs(10),
        "a status counting the unnamed body",
        |s| counter(s, "unknown_bodies") > 0 && counter(s, "published") >= 200,
    );
    let frames = rig.seen.lock().unwrap().frames.clone();
    let mut occluded = 0;
    for (i, f) in frames.iter().enumerate() {
        assert!(f.frame_number >= FIRST_FRAME as u64, "{f:?}");
        let k = (f.frame_number - FIRST_FRAME as u64) as u32;
        if i > 0 {
            assert!(
                f.frame_number > frames[i - 1].frame_number,
                "frame numbers increase"
            );
        }
        assert_eq!(
            f.timestamp_us,
            ((10.0 + f64::from(k) / RATE_HZ) * 1e6).round() as u64
        );
        assert_eq!(f.latency_us, 2500, "mid-exposure to transmit");
        let names: Vec<&str> = f.bodies.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(
            names,
            ["cf1", "cf2", "obstacle"],
            "MODELDEF names; body 7 has none"
        );

        // Motive (x, y, z), y up -> Skein (x, -z, y), z up.
        let [x, y, z] = cf1_position(k).map(f64::from);
        let cf1 = &f.bodies[0];
        assert!(!cf1.occluded);
        assert_eq!(cf1.position, [x, -z, y], "frame {k}");
        assert!((cf1.position[2] - 0.7).abs() < 1e-6, "0.7 m up is z = 0.7");
        let half = f64::from(YAW) / 2.0;
        assert!(
            close(&cf1.quaternion, &[0.0, 0.0, half.sin(), half.cos()]),
            "{:?}",
            cf1.quaternion
        );
        let [qx, qy, qz, qw] = cf1.quaternion;
        let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
        assert!(
            (yaw - f64::from(YAW)).abs() < 1e-6,
            "the yaw about Motive's up is the yaw about z"
        );

        let cf2 = &f.bodies[1];
        assert_eq!(cf2.occluded, cf2_dropped_out(k), "frame {k}: {cf2:?}");
        if cf2.occluded {
            occluded += 1;
        } else {
            let [x, y, z] = CF2_POSITION.map(f64::from);
            assert_eq!(cf2.position, [x, -z, y]);
            assert_eq!(cf2.quaternion, [0.0, 0.0, 0.0, 1.0]);
        }
        let [x, y, z] = OBSTACLE_POSITION.map(f64::from);
        assert_eq!(f.bodies[2].position, [x, -z, y]);
    }
    assert!(occluded >= 15, "cf2 drops out every tenth frame: {occluded}");
    // On loopback nothing is lost: every frame the fake sent up to the last one seen.
    let span = frames.last().unwrap().frame_number - frames[0].frame_number + 1;
    assert_eq!(span, frames.len() as u64, "no gap in the frame numbers");

    assert_eq!(rig.seen.lock().unwrap().undecodable, 0);
    let stats = rig.fake.stats();
    assert_eq!(stats.connects, 1, "{stats:?}");
    assert!(stats.modeldef_requests >= 1, "{stats:?}");
    assert!(
        stats.keepalives >= 1,
        "unicast: the bridge keeps the stream alive: {stats:?}"
    );
    let s = rig.seen.lock().unwrap();
    let status = s.status.as_ref().unwrap();
    assert_eq!(status["connected"], true);
    assert_eq!(status["natnet"], "4.1.0.0");
    assert_eq!(status["bodies"]["1"], "cf1");
    for c in [
        "malformed",
        "bad_poses",
        "bad_frames",
        "foreign",
        "duplicate_bodies",
    ] {
        assert_eq!(counter(&s, c), 0, "{c}: {status}");
    }
    assert!(counter(&s, "occluded") >= 15, "{status}");
}

#[test]
fn garbage_a_nan_pose_and_a_foreign_sender_are_counted_and_the_stream_goes_on() {
    let mut rig = Rig::start("natnet-bad");
    rig.wait(Duration::from_secs(60), "the first frames", |s| {
        s.frames.len() >= 20
    });

    // Garbage from the server's own address (it passes the bridge's source check).
    for i in 0..40u8 {
        rig.fake.inject(&[0xff, i, 0x01]).unwrap(); // shorter than NatNet's header
        rig.fake.inject(&[7, 0, 2, 0, i, i]).unwrap(); // a frame of data, cut short
    }
    let good = server()
        .datagram(1, 1.0, &[PlannedBody::tracked(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0])])
        .unwrap();
    for cut in [4, 9, 17, good.len() / 2] {
        rig.fake.inject(&good[..cut]).unwrap();
    }
    // A NaN pose for a known body.
    let nan = server()
        .datagram(
            2,
            1.0,
            &[PlannedBody::tracked(
                1,
                [f32::NAN, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            )],
        )
        .unwrap();
    rig.fake.inject(&nan).unwrap();
    // Another host on the loopback network.
    let foreign = std::net::UdpSocket::bind("127.0.0.2:0").unwrap();
    foreign.send_to(&good, rig.fake.stats().client.unwrap()).unwrap();

    let before = rig.counter("published");
    rig.wait(Duration::from_secs(20), "every bad datagram counted", |s| {
        counter(s, "malformed") >= 80 && counter(s, "bad_poses") >= 1 && counter(s, "foreign") >= 1
    });
    rig.wait(Duration::from_secs(20), "the stream goes on", |s| {
        counter(s, "published") >= before + 50
    });
    assert!(
        rig.bridge.0.try_wait().unwrap().is_none(),
        "the bridge is still running"
    );
    {
        let s = rig.seen.lock().unwrap();
        // The NaN frame went out without its bad body; every frame on the bus decoded and
        // none carries a NaN.
        assert_eq!(s.undecodable, 0);
        let nan_frame = s
            .frames
            .iter()
            .find(|f| f.frame_number == 2)
            .expect("the NaN frame, without the body");
        assert!(nan_frame.bodies.is_empty(), "{nan_frame:?}");
        assert!(s
            .frames
            .iter()
            .flat_map(|f| &f.bodies)
            .all(|b| b.position.iter().all(|x| x.is_finite())));
    }

    // SIGTERM: a clean exit with the counters in the log.
    unsafe {
        libc::kill(rig.bridge.0.id() as i32, libc::SIGTERM);
    }
    let ok = wait_until(Duration::from_secs(20), || {
        rig.bridge.0.try_wait().ok().flatten().is_some()
    });
    assert!(ok, "the bridge did not stop on SIGTERM");
    assert!(rig.bridge.0.wait().unwrap().success());
    let log = std::fs::read_to_string(rig.dir.join("bridge.log")).unwrap();
    assert!(log.contains("counters at exit"), "{log}");
    assert!(!log.contains("panicked"), "{log}");
    // 84 malformed datagrams, logged the first five times only.
    let logged = log.lines().filter(|l| l.contains("dropped a datagram")).count();
    assert_eq!(logged, 5, "{log}");
}

/// The bridge's frames through the unchanged sensing service: `skein-sensing` (its own
/// login, real time) turns them into each agent's measurement. The obstacle is renamed
/// `cf3` with `--body`, so three agents are tracked: cf1 (moving, yawed), cf2 (static, out
/// every tenth frame) and cf3 (static).
#[test]
fn skein_sensing_measures_from_the_bridges_frames_unchanged() {
    let rig = Rig::start_with("natnet-sensing", &["--body", "3=cf3"], |dir, ep, secrets| {
        std::fs::write(
            dir.join("f.toml"),
            "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0]]\ngraph='complete'\n",
        )
        .unwrap();
        let scenario = dir.join("s.toml");
        std::fs::write(
            &scenario,
            "formation='f.toml'\nduration_s=10\nseed=1\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0]]\n\
             [vehicle]\nmax_speed=0.5\nradius=0.1\n[sensing]\nsource='vicon'\n[clock]\nmode='realtime'\n",
        )
        .unwrap();
        let args = strings(&[
            "--connect",
            ep,
            "--swarm",
            "natnet-sensing",
            "--scenario",
            scenario.to_str().unwrap(),
            "--clock",
            "realtime",
        ]);
        vec![spawn_logged(
            &bin("skein-sensing"),
            &args,
            &login_env(secrets.credentials(Role::Sensing)),
            &dir.join("sensing.log"),
        )]
    });
    let measured: Arc<Mutex<Vec<Sensing>>> = Arc::default();
    let status: Arc<Mutex<Option<SensingStatus>>> = Arc::default();
    let m = measured.clone();
    rig.observer
        .declare_subscriber(format!("{}/agent/*/sensing", rig.keys.prefix()))
        .callback(move |s| {
            if let Ok(x) = decode::<Sensing>(&s.payload().to_bytes()) {
                m.lock().unwrap().push(x);
            }
        })
        .background()
        .wait()
        .unwrap();
    let st = status.clone();
    rig.observer
        .declare_subscriber(rig.keys.sensing_status())
        .callback(move |s| {
            if let Ok(x) = decode::<SensingStatus>(&s.payload().to_bytes()) {
                *st.lock().unwrap() = Some(x);
            }
        })
        .background()
        .wait()
        .unwrap();
    let full = |a: u32| {
        move |v: &Vec<Sensing>| {
            v.iter()
                .filter(|s| s.agent == a && s.neighbors.len() == 2)
                .count()
                >= 20
        }
    };
    let ok = wait_until(Duration::from_secs(60), || {
        let v = measured.lock().unwrap();
        (0..3).all(|a| full(a)(&v))
    });
    assert!(
        ok,
        "every agent measured both neighbours 20 times; logs in {}",
        rig.dir.display()
    );
    let ok = wait_until(Duration::from_secs(20), || {
        status
            .lock()
            .unwrap()
            .is_some_and(|s| s.frames >= 100 && s.occluded > 0)
    });
    assert!(ok, "sensing status: {:?}", status.lock().unwrap());

    // Z up, metres: cf2 (Motive (-0.5, 1.1, 1.0)) and cf3 (Motive (0, 0.05, 0)) are at
    // (-0.5, -1.0, 1.1) and (0, 0, 0.05); cf2 has no yaw, so agent 1 sees cf3 at exactly
    // the difference, in its level frame.
    let z_up = |p: [f32; 3]| [f64::from(p[0]), -f64::from(p[2]), f64::from(p[1])];
    let (p1_z, p2, p3) = (
        f64::from(cf1_position(0)[1]),
        z_up(CF2_POSITION),
        z_up(OBSTACLE_POSITION),
    );
    let v = measured.lock().unwrap();
    for s in v.iter() {
        for n in &s.neighbors {
            match (s.agent, n.id) {
                (1, 2) => assert!(
                    close(&n.rel, &[p3[0] - p2[0], p3[1] - p2[1], p3[2] - p2[2]]),
                    "{s:?}"
                ),
                // cf1 flies 0.7 m up: heights are exact whatever its yaw.
                (0, 1) => assert!((n.rel[2] - (p2[2] - p1_z)).abs() < 1e-6, "{s:?}"),
                (0, 2) => assert!((n.rel[2] - (p3[2] - p1_z)).abs() < 1e-6, "{s:?}"),
                _ => {}
            }
        }
    }
    drop(v);
    let s = status.lock().unwrap().unwrap();
    assert_eq!((s.frames_malformed, s.unknown_bodies), (0, 0), "{s:?}");
    assert!(
        s.occluded > 0,
        "cf2's dropouts reach the sensing service as occlusion: {s:?}"
    );
}

/// The router lets the `mocap` login put under `mocap/**` and nowhere else: each round the
/// test, logged in as `mocap`, puts on other roles' keys and on `**`, then on a marker under
/// `mocap/`; the observer (which may receive everything) sees every marker and nothing else
/// from it. Same session, same priority: a put the router let through would arrive before
/// the marker that follows it.
#[test]
fn the_mocap_login_may_publish_only_under_mocap() {
    let rig = Rig::start("natnet-acl");
    rig.wait(
        Duration::from_secs(60),
        "the bridge's frames (its login works)",
        |s| s.frames.len() >= 10,
    );
    let p = rig.keys.prefix().to_owned();
    let seen: Arc<Mutex<Vec<String>>> = Arc::default();
    let k = seen.clone();
    rig.observer
        .declare_subscriber(format!("{p}/**"))
        .callback(move |s| {
            let key = s.key_expr().as_str().to_owned();
            if key.ends_with("/forged") || key.contains("/marker") || !key.contains("/mocap/") {
                k.lock().unwrap().push(key);
            }
        })
        .background()
        .wait()
        .unwrap();
    let mut b = skein_bus::BusArgs::local(&rig.endpoint, "natnet-acl");
    b.credentials = Some(rig.secrets.credentials(Role::Mocap));
    let mocap = rig.rt.block_on(b.open()).unwrap();
    let forbidden = [
        rig.keys.sensing(0),
        rig.keys.cmd_vel(0),
        rig.keys.operator(),
        rig.keys.world_state(),
        rig.keys.sensing_status(),
        rig.keys.radio_telemetry(0),
        format!("{p}/forged"),
        format!("{p}/**"),
    ];
    const ROUNDS: usize = 10;
    for i in 0..ROUNDS {
        for key in &forbidden {
            mocap.put(key.as_str(), b"forged".to_vec()).wait().unwrap();
        }
        let marker = format!("{p}/mocap/marker/{i}");
        mocap.put(marker.as_str(), b"marker".to_vec()).wait().unwrap();
        let ok = wait_until(Duration::from_secs(10), || seen.lock().unwrap().contains(&marker));
        assert!(ok, "marker {i} (mocap/** is the role's own) not received");
    }
    let keys = seen.lock().unwrap().clone();
    let markers = keys.iter().filter(|k| k.contains("/mocap/marker/")).count();
    assert_eq!(markers, ROUNDS);
    let leaked: Vec<&String> = keys.iter().filter(|k| !k.contains("/mocap/marker/")).collect();
    assert!(
        leaked.is_empty(),
        "the router let these through from the mocap login: {leaked:?}"
    );
}

/// Bad settings are refused before anything connects: exit 2, one line.
#[test]
fn bad_settings_are_refused_with_one_line() {
    for args in [
        &["--server", "motive.local"][..],
        &["--server", "10.0.0.5:x"],
        &["--server", "127.0.0.1", "--silence-s", "0"],
        &["--server", "127.0.0.1", "--body", "1=cf1", "--body", "1=cf2"],
        &["--replay", "/nonexistent/motive.jsonl"],
        &["--replay", "/dev/null"],
        &["--replay", "/dev/null", "--replay-speed", "0"],
    ] {
        let out = run_with_deadline(
            std::process::Command::new(bin("skein-natnet")).args(args),
            Duration::from_secs(20),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line: {err}");
    }
    let out = run_with_deadline(
        std::process::Command::new(bin("skein-natnet")).args(["--server", "127.0.0.1", "--body", "cf1"]),
        Duration::from_secs(20),
    );
    assert_eq!(out.status.code(), Some(2), "clap refuses a --body without ID=");
}

/// `--record` keeps a session's datagrams as received, and `--replay` sends them through
/// the same decoding again with no Motive: the replayed frames on the bus are the live ones,
/// every field equal. The recorded datagrams are read by an independent decoder too
/// (PyPI natnet, tests/python/natnet_oracle.py), which finds the bodies the bus carried.
#[test]
fn a_recorded_session_replays_to_the_same_frames_and_pypi_natnet_reads_the_recording() {
    let rec_dir = scratch("natnet-rec-file");
    let recording = rec_dir.join("motive.jsonl");
    let mut rig = Rig::start_with(
        "natnetrec",
        &["--record", recording.to_str().unwrap()],
        |_, _, _| Vec::new(),
    );
    rig.wait(Duration::from_secs(30), "150 frames recorded live", |s| {
        s.frames.len() >= 150
    });
    unsafe {
        libc::kill(rig.bridge.0.id() as i32, libc::SIGTERM);
    }
    let ok = wait_until(Duration::from_secs(20), || {
        rig.bridge.0.try_wait().ok().flatten().is_some()
    });
    assert!(ok, "the recording bridge did not stop on SIGTERM");
    let live = std::mem::take(&mut rig.seen.lock().unwrap().frames);

    // The replay, on the same router, four times faster; it exits at the end.
    let out = run_with_deadline(
        std::process::Command::new(bin("skein-natnet"))
            .args([
                "--connect",
                &rig.endpoint,
                "--swarm",
                "natnetrec",
                "--replay",
                recording.to_str().unwrap(),
                "--replay-speed",
                "4",
            ])
            .envs(login_env(rig.secrets.credentials(Role::Mocap))),
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The replay's frames went out before it exited; the observer may still be taking
    // in the last ones.
    let n = live.len();
    rig.wait(Duration::from_secs(20), "every replayed frame on the bus", |s| {
        s.frames.len() >= n
    });
    let replayed = rig.seen.lock().unwrap().frames.clone();
    assert_eq!(
        replayed.len(),
        live.len(),
        "as many frames replayed as published live"
    );
    for (a, b) in live.iter().zip(&replayed) {
        assert_eq!(a, b, "frame {}: replayed as published live", a.frame_number);
    }

    // The independent decoder reads the recorded datagrams and finds the same bodies.
    let text = std::fs::read_to_string(&recording).unwrap();
    let entries = skein_mocap::recording::read(&text).unwrap();
    assert_eq!(entries[0].kind, skein_mocap::recording::Kind::ServerInfo);
    let hex: String = entries[1..]
        .iter()
        .map(|e| e.bytes.iter().map(|b| format!("{b:02x}")).collect::<String>() + "\n")
        .collect();
    let hex_path = rec_dir.join("datagrams.hex");
    std::fs::write(&hex_path, hex).unwrap();
    let out = run_with_deadline(
        std::process::Command::new("python3")
            .arg(root().join("tests/python/natnet_oracle.py"))
            .arg(&hex_path)
            .arg("4.1"),
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "PyPI natnet (pip install natnet==0.3.0, as scripts/test does) on the recording:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "frame")
        .collect();
    let names = [(1, "cf1"), (2, "cf2"), (3, "obstacle")];
    let mut checked = 0;
    for f in &live {
        let py = decoded
            .iter()
            .find(|v| v["frame"].as_u64() == Some(f.frame_number))
            .unwrap_or_else(|| panic!("frame {} is in the recording", f.frame_number));
        for b in &f.bodies {
            let id = names.iter().find(|(_, n)| *n == b.name).unwrap().0;
            let pb = py["bodies"]
                .as_array()
                .unwrap()
                .iter()
                .find(|pb| pb[0] == id)
                .unwrap();
            assert_eq!(
                pb[3].as_bool().unwrap(),
                !b.occluded,
                "frame {}: {}",
                f.frame_number,
                b.name
            );
            if b.occluded {
                continue;
            }
            let p: Vec<f32> = pb[1]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            let q: Vec<f32> = pb[2]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            let up = skein_mocap::map::UpAxis::Y;
            assert_eq!(
                skein_mocap::map::position(up, [p[0], p[1], p[2]]),
                b.position,
                "frame {}",
                f.frame_number
            );
            // The bridge renormalises the f32 quaternion in f64.
            let raw = skein_mocap::map::quaternion(up, [q[0], q[1], q[2], q[3]]);
            assert!(
                raw.iter().zip(&b.quaternion).all(|(x, y)| (x - y).abs() < 1e-7),
                "frame {}: {raw:?} against {:?}",
                f.frame_number,
                b.quaternion
            );
            checked += 1;
        }
    }
    assert!(checked > 300, "{checked} bodies checked");
}
