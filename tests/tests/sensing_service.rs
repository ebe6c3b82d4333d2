//! The sensing service (`skein-sensing`) as its own process behind a real Zenoh router. The
//! test plays the mocap bridge (it publishes `MocapFrame`s) and the world (lock-step
//! `SimTick`s), and reads what comes out: each agent's measurement and the service's
//! counters. One test per mocap fault; one in real time, as against a real bridge.

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::zenoh;
use skein_protocol::{
    decode, encode, Keys, MocapBody, MocapFrame, Sensing, SensingStatus, SensingTick, SimTick,
};
use skein_tests::*;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Four agents (cf1..cf4), complete graph; `extra` is appended to the scenario.
fn scenario(dir: &std::path::Path, extra: &str) -> std::path::PathBuf {
    std::fs::write(
        dir.join("f.toml"),
        "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'\n",
    )
    .unwrap();
    let p = dir.join("s.toml");
    std::fs::write(
        &p,
        format!(
            "formation='f.toml'\nduration_s=10\nseed=1\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\n\
             [vehicle]\nmax_speed=0.5\nradius=0.1\n[sensing]\nsource='vicon'\nstale_after_s=0.1\nmax_jump_speed=5.0\n{extra}"
        ),
    )
    .unwrap();
    p
}

struct Harness {
    rt: tokio::runtime::Runtime,
    router: zenoh::Session,
    keys: Keys,
    frame_pub: zenoh::pubsub::Publisher<'static>,
    tick_pub: zenoh::pubsub::Publisher<'static>,
    sensing: Arc<Mutex<Vec<Sensing>>>,
    ticks: Arc<Mutex<Vec<SensingTick>>>,
    /// Every status the service published, in order.
    status: Arc<Mutex<Vec<SensingStatus>>>,
    frames_total: u64,
    step: u64,
    _child: Kill,
}

impl Harness {
    fn start(name: &str, extra: &str, clock: &str) -> Harness {
        let dir = scratch(name);
        let sc = scenario(&dir, extra);
        let (rt, endpoint, router) = loopback_router();
        let keys = Keys::new(name).unwrap();
        let sensing: Arc<Mutex<Vec<Sensing>>> = Arc::default();
        let ticks: Arc<Mutex<Vec<SensingTick>>> = Arc::default();
        let status: Arc<Mutex<Vec<SensingStatus>>> = Arc::default();
        let (s2, t2, st2) = (sensing.clone(), ticks.clone(), status.clone());
        // The test stands in for every agent: one subscriber on all sensing keys.
        router
            .declare_subscriber(format!("{}/agent/*/sensing", keys.prefix()))
            .callback(move |s| {
                if let Ok(m) = decode::<Sensing>(&s.payload().to_bytes()) {
                    s2.lock().unwrap().push(m);
                }
            })
            .background()
            .wait()
            .unwrap();
        router
            .declare_subscriber(keys.sensing_tick())
            .callback(move |s| {
                if let Ok(t) = decode::<SensingTick>(&s.payload().to_bytes()) {
                    t2.lock().unwrap().push(t);
                }
            })
            .background()
            .wait()
            .unwrap();
        router
            .declare_subscriber(keys.sensing_status())
            .callback(move |s| {
                if let Ok(t) = decode::<SensingStatus>(&s.payload().to_bytes()) {
                    st2.lock().unwrap().push(t);
                }
            })
            .background()
            .wait()
            .unwrap();
        let alive = Arc::new(Mutex::new(false));
        let a2 = alive.clone();
        router
            .liveliness()
            .declare_subscriber(keys.alive_sensing())
            .history(true)
            .callback(move |s| *a2.lock().unwrap() = s.kind() == zenoh::sample::SampleKind::Put)
            .background()
            .wait()
            .unwrap();
        // Same QoS as the world's fake Vicon: frames and ticks in one ordered stream.
        let frame_pub = router
            .declare_publisher(keys.mocap_frame())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .unwrap();
        let tick_pub = router
            .declare_publisher(keys.world_tick())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .unwrap();
        let child = Kill(
            Command::new(bin("skein-sensing"))
                .args([
                    "--scenario",
                    sc.to_str().unwrap(),
                    "--clock",
                    clock,
                    "--connect",
                    &endpoint,
                    "--swarm",
                    name,
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
        assert!(
            wait_until(Duration::from_secs(20), || *alive.lock().unwrap()),
            "sensing service never came alive"
        );
        let matched = |p: &zenoh::pubsub::Publisher<'_>| p.matching_status().wait().unwrap().matching();
        assert!(
            wait_until(Duration::from_secs(10), || matched(&frame_pub)
                && matched(&tick_pub)),
            "sensing service never subscribed"
        );
        Harness {
            rt,
            router,
            keys,
            frame_pub,
            tick_pub,
            sensing,
            ticks,
            status,
            frames_total: 0,
            step: 0,
            _child: child,
        }
    }

    fn publish(&mut self, f: &MocapFrame) {
        self.frame_pub.put(encode(f)).wait().unwrap();
        self.frames_total += 1;
    }

    fn publish_raw(&mut self, bytes: Vec<u8>) {
        self.frame_pub.put(bytes).wait().unwrap();
        self.frames_total += 1;
    }

    /// One lock-step step at mission time `t_s`: the frames, the tick, then the service's
    /// answer and the measurements it sent (by agent id).
    fn step(&mut self, t_s: f64, frames: &[MocapFrame]) -> (SensingTick, Vec<Option<Sensing>>) {
        for f in frames {
            self.publish(f);
        }
        self.tick(t_s)
    }

    fn tick(&mut self, t_s: f64) -> (SensingTick, Vec<Option<Sensing>>) {
        let k = self.step;
        self.step += 1;
        self.tick_pub
            .put(encode(&SimTick {
                step: k,
                t_ns: (t_s * 1e9).round() as u64,
                frames_total: self.frames_total,
                resend: vec![],
            }))
            .wait()
            .unwrap();
        let got = |ticks: &Arc<Mutex<Vec<SensingTick>>>| {
            ticks.lock().unwrap().iter().find(|t| t.step == k).cloned()
        };
        assert!(
            wait_until(Duration::from_secs(10), || got(&self.ticks).is_some()),
            "no answer to tick {k}"
        );
        let tick = got(&self.ticks).unwrap();
        let mine = |s: &Arc<Mutex<Vec<Sensing>>>| {
            let s = s.lock().unwrap();
            (0..4u32)
                .map(|i| s.iter().rev().find(|m| m.agent == i && m.seq == k).cloned())
                .collect::<Vec<_>>()
        };
        assert!(
            wait_until(Duration::from_secs(10), || {
                let m = mine(&self.sensing);
                tick.measured.iter().all(|&a| m[a as usize].is_some())
            }),
            "measurements of tick {k} missing"
        );
        let m = mine(&self.sensing);
        for (i, s) in m.iter().enumerate() {
            assert_eq!(
                s.is_some(),
                tick.measured.contains(&(i as u32)),
                "the tick names exactly the agents measured"
            );
        }
        (tick, m)
    }
}

fn body(name: &str, pos: [f64; 3]) -> MocapBody {
    MocapBody {
        name: name.into(),
        position: pos,
        quaternion: [0.0, 0.0, 0.0, 1.0],
        occluded: false,
    }
}

/// The four bodies at x = 0, 1, 2, 3 (y = 0, z = 1), optionally shifted.
fn bodies(shift: [f64; 3]) -> Vec<MocapBody> {
    (0..4)
        .map(|i| {
            body(
                &format!("cf{}", i + 1),
                [i as f64 + shift[0], shift[1], 1.0 + shift[2]],
            )
        })
        .collect()
}

fn frame(n: u64, bodies: Vec<MocapBody>) -> MocapFrame {
    MocapFrame {
        frame_number: n,
        timestamp_us: n * 10_000,
        latency_us: 0,
        bodies,
    }
}

fn ids(s: &Option<Sensing>) -> Vec<u32> {
    s.as_ref().unwrap().neighbors.iter().map(|m| m.id).collect()
}

fn rel(s: &Option<Sensing>, id: u32) -> [f64; 3] {
    s.as_ref()
        .unwrap()
        .neighbors
        .iter()
        .find(|m| m.id == id)
        .unwrap()
        .rel
}

/// Two frames per 50 Hz step, as a 100 Hz mocap gives.
fn two(n: u64, shift: [f64; 3]) -> Vec<MocapFrame> {
    vec![frame(n, bodies(shift)), frame(n + 1, bodies(shift))]
}

#[test]
fn clean_frames_give_relative_positions_and_need_two_frames_to_trust() {
    let mut h = Harness::start("sense-clean", "", "lockstep");
    let (t, _) = h.step(0.0, &[frame(0, bodies([0.0; 3]))]);
    assert!(t.measured.is_empty(), "a single frame cannot seed a track");
    let (t, m) = h.step(0.02, &[frame(1, bodies([0.0; 3]))]);
    assert_eq!(t.measured, vec![0, 1, 2, 3]);
    assert_eq!(ids(&m[0]), vec![1, 2, 3]);
    // Identity attitude, level frame: plain differences of positions.
    assert_eq!(rel(&m[0], 3), [3.0, 0.0, 0.0]);
    assert_eq!(rel(&m[2], 1), [-1.0, 0.0, 0.0]);
    assert_eq!(m[0].as_ref().unwrap().seq, 1, "seq is the world's step");
    assert_eq!(t.status.frames, 2);
    assert_eq!(t.status.measurements, 4);
}

#[test]
fn body_frame_measurements_tilt_with_the_vehicle_level_ones_do_not() {
    // cf1 yawed 90 degrees and rolled 10 degrees (so its right side, where cf2 is, dips).
    let (s, c) = (10f64.to_radians() / 2.0).sin_cos();
    let roll = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(c, s, 0.0, 0.0));
    let yaw = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    let q = yaw * roll;
    let tilted = |n| {
        let mut b = bodies([0.0; 3]);
        b[0].quaternion = [q.i, q.j, q.k, q.w];
        frame(n, b)
    };
    for frame_kind in ["level", "body"] {
        let mut h = Harness::start(
            &format!("sense-frame-{frame_kind}"),
            &format!("frame = '{frame_kind}'\n"),
            "lockstep",
        );
        h.step(0.0, &[tilted(0)]);
        let (_, m) = h.step(0.02, &[tilted(1)]);
        let r = rel(&m[0], 1); // cf2 is 1 m along world +x
        let expect = match frame_kind {
            // Heading 90 degrees: world +x is the agent's -y.
            "level" => [0.0, -1.0, 0.0],
            _ => {
                let v = q.inverse() * nalgebra::Vector3::new(1.0, 0.0, 0.0);
                [v.x, v.y, v.z]
            }
        };
        for k in 0..3 {
            assert!(
                (r[k] - expect[k]).abs() < 1e-9,
                "{frame_kind}: {r:?} vs {expect:?}"
            );
        }
        if frame_kind == "body" {
            assert!(r[2].abs() > 0.1, "the tilt shows in z: {r:?}");
        }
    }
}

#[test]
fn dropped_frames_are_counted_and_a_burst_uses_the_latest() {
    let mut h = Harness::start("sense-drops", "", "lockstep");
    h.step(0.0, &two(0, [0.0; 3]));
    // Frames 2..4 lost; then 5 and 6 arrive together (jitter), cf1 moved 1 cm in between.
    let mut f6 = bodies([0.0; 3]);
    f6[0].position[0] += 0.01;
    let (t, m) = h.step(0.06, &[frame(5, bodies([0.0; 3])), frame(6, f6)]);
    assert_eq!(t.status.frames_missed, 3);
    assert_eq!(
        t.measured,
        vec![0, 1, 2, 3],
        "a gap shorter than stale_after_s is tolerated"
    );
    assert!(
        (rel(&m[0], 1)[0] - 0.99).abs() < 1e-12,
        "the latest frame of the burst wins"
    );
}

#[test]
fn occluded_bodies_are_never_passed_on_flagged_or_absent() {
    let mut h = Harness::start("sense-occl", "", "lockstep");
    h.step(0.0, &two(0, [0.0; 3]));
    // cf2 flagged occluded (Vicon), cf3 left out (libmotioncapture); last poses are fresh.
    let occluded = |n| {
        let mut b = bodies([0.0; 3]);
        b[1].occluded = true;
        b[1].position = [0.0; 3];
        b.remove(2);
        frame(n, b)
    };
    let (t, m) = h.step(0.02, &[occluded(2)]);
    assert_eq!(t.measured, vec![0, 3], "occluded agents get no measurement");
    assert_eq!(ids(&m[0]), vec![3], "and nobody sees them");
    assert_eq!(ids(&m[3]), vec![0]);
    assert_eq!(t.status.occluded, 2);
    assert_eq!(t.status.stale_agents, 2);
    assert_eq!(t.status.stale_neighbors, 4);
    // Seen again: back at once (the last good pose is recent, the new one plausible).
    let (t, m) = h.step(0.04, &[frame(3, bodies([0.0; 3]))]);
    assert_eq!(t.measured, vec![0, 1, 2, 3]);
    assert_eq!(ids(&m[1]), vec![0, 2, 3]);
}

#[test]
fn outliers_are_rejected_and_the_last_good_pose_serves() {
    let mut h = Harness::start("sense-outlier", "", "lockstep");
    h.step(0.0, &two(0, [0.0; 3]));
    // cf4 jumps 0.4 m in 10 ms (40 m/s, the limit is 5 m/s): a marker swap.
    let mut b = bodies([0.0; 3]);
    b[3].position[1] += 0.4;
    let (t, m) = h.step(0.02, &[frame(2, b)]);
    assert_eq!(t.status.outliers, 1);
    assert_eq!(t.measured, vec![0, 1, 2, 3]);
    assert_eq!(rel(&m[0], 3), [3.0, 0.0, 0.0], "the jump never reaches an agent");
    // A real, plausible motion is taken: 2 cm in 10 ms = 2 m/s.
    let mut b = bodies([0.0; 3]);
    b[3].position[1] += 0.02;
    let (t, m) = h.step(0.04, &[frame(3, b)]);
    assert_eq!(t.status.outliers, 1);
    assert!((rel(&m[0], 3)[1] - 0.02).abs() < 1e-12);
}

#[test]
fn a_stall_makes_every_body_stale_until_two_frames_reacquire() {
    let mut h = Harness::start("sense-stall", "", "lockstep");
    h.step(0.0, &two(0, [0.0; 3]));
    let (t, _) = h.step(0.02, &[]);
    assert_eq!(t.measured.len(), 4, "20 ms without frames is fine");
    // 120 ms since the last frame: older than stale_after_s (0.1 s).
    let (t, m) = h.step(0.12, &[]);
    assert!(
        t.measured.is_empty(),
        "nothing stale is passed on: {:?}",
        t.measured
    );
    assert!(m.iter().all(Option::is_none));
    assert_eq!(t.status.stale_agents, 4);
    // The stream resumes (frame numbers jumped: the cameras kept counting).
    let (t, _) = h.step(0.14, &[frame(14, bodies([0.05, 0.0, 0.0]))]);
    assert!(
        t.measured.is_empty(),
        "one frame after a stall is not trusted yet"
    );
    assert_eq!(t.status.frames_missed, 12);
    let (t, m) = h.step(0.16, &[frame(15, bodies([0.05, 0.0, 0.0]))]);
    assert_eq!(t.measured, vec![0, 1, 2, 3]);
    assert!((rel(&m[1], 0)[0] + 1.0).abs() < 1e-12);
}

#[test]
fn a_restart_resets_frame_numbers_and_every_track() {
    let mut h = Harness::start("sense-restart", "", "lockstep");
    h.step(0.0, &two(100, [0.0; 3]));
    let (t, _) = h.step(0.02, &[frame(102, bodies([0.0; 3]))]);
    assert_eq!(t.measured.len(), 4);
    // The mocap restarted: frame 0 again, vendor clock from 0.
    let (t, _) = h.step(0.04, &[frame(0, bodies([0.0; 3]))]);
    assert_eq!(t.status.restarts, 1);
    assert!(t.measured.is_empty(), "tracks were reset: {:?}", t.measured);
    let (t, _) = h.step(0.06, &[frame(1, bodies([0.0; 3]))]);
    assert_eq!(t.measured.len(), 4);
    assert_eq!(t.status.frames_missed, 0, "a restart is not a gap");
}

#[test]
fn garbage_payloads_and_unknown_bodies_are_counted_not_fatal() {
    let mut h = Harness::start("sense-garbage", "", "lockstep");
    h.publish_raw(vec![0xff; 9]);
    h.publish_raw(vec![]);
    let mut bad = frame(0, bodies([0.0; 3]));
    bad.bodies[0].quaternion = [0.0, 0.0, 0.0, 3.0];
    h.publish(&bad);
    let mut f0 = frame(1, bodies([0.0; 3]));
    f0.bodies.push(body("wand", [5.0, 5.0, 0.0]));
    f0.bodies.push(body("cf9", [5.0, 5.0, 0.0]));
    let mut f1 = frame(2, bodies([0.0; 3]));
    f1.bodies.push(body("wand", [5.0, 5.0, 0.0]));
    let (t, m) = h.step(0.0, &[f0, f1]);
    assert_eq!(t.status.frames_malformed, 3);
    assert_eq!(
        t.status.unknown_bodies, 2,
        "wand and cf9 (no agent 8), each counted once"
    );
    assert_eq!(t.measured, vec![0, 1, 2, 3], "the good frames still count");
    assert_eq!(ids(&m[0]), vec![1, 2, 3]);
}

#[test]
fn range_and_dropout_thin_the_graph() {
    let mut h = Harness::start("sense-range", "range_m = 1.5\ndropout = 0.5\n", "lockstep");
    h.step(0.0, &two(0, [0.0; 3]));
    let mut seen = 0;
    let mut total = 0;
    for k in 1..40u64 {
        let (_, m) = h.step(k as f64 * 0.02, &two(2 * k, [0.0; 3]));
        for s in m.iter().flatten() {
            // Only the neighbours 1 m away can be in range (the others are 2 or 3 m away).
            for n in &s.neighbors {
                assert_eq!((n.id as i64 - s.agent as i64).abs(), 1, "{s:?}");
            }
            seen += s.neighbors.len();
        }
        total += 6; // in-range pairs (0-1, 1-2, 2-3), both ways
    }
    let frac = seen as f64 / total as f64;
    assert!((frac - 0.5).abs() < 0.15, "about half dropped: {frac}");
}

#[test]
fn real_time_against_a_bridge_publishing_at_100_hz() {
    let mut h = Harness::start("sense-rt", "rate_hz = 50.0\n", "realtime");
    // A stand-in for a real mocap bridge: 100 Hz (it paces itself, as a bridge does),
    // vendor timestamps, 3 ms latency; it streams until measurements have flowed.
    let count = |h: &Harness| h.sensing.lock().unwrap().iter().filter(|s| s.agent == 0).count();
    let mut n = 0u64;
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while count(&h) < 10 {
        assert!(
            std::time::Instant::now() < deadline,
            "no measurements flow in real time"
        );
        let mut f = frame(1000 + n, bodies([0.0; 3]));
        f.latency_us = 3000;
        h.publish(&f);
        n += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    let last = h
        .sensing
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|s| s.agent == 0)
        .cloned();
    assert_eq!(ids(&last), vec![1, 2, 3]);
    assert_eq!(rel(&last, 2), [2.0, 0.0, 0.0]);
    // The bridge goes silent. Its last frame is counted (the status says so, about once a
    // second), and then the poses go stale: measurements stop, so two statuses in a row
    // report the same count, and no measurement arrives after the second.
    assert!(
        wait_until(Duration::from_secs(10), || h
            .status
            .lock()
            .unwrap()
            .last()
            .is_some_and(|st| st.frames == n)),
        "status is published: {:?} after {n} frames",
        h.status.lock().unwrap().last()
    );
    let settled = |h: &Harness| {
        let st = h.status.lock().unwrap();
        st.len() >= 2 && st[st.len() - 1].measurements == st[st.len() - 2].measurements
    };
    assert!(
        wait_until(Duration::from_secs(10), || settled(&h)),
        "measurements never stopped after the bridge went silent: {:?}",
        h.status.lock().unwrap().last()
    );
    let before = count(&h);
    let seen = h.status.lock().unwrap().len();
    assert!(wait_until(Duration::from_secs(10), || h
        .status
        .lock()
        .unwrap()
        .len()
        > seen));
    assert_eq!(count(&h), before, "no measurement from stale poses");
    let st = *h.status.lock().unwrap().last().unwrap();
    assert_eq!(st.frames_missed, 0, "{st:?}");
    let _ = (&h.rt, &h.router, &h.keys);
}
