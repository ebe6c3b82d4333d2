//! Shared by the safety and fault tests: scenarios written into a scratch directory, a
//! mission launched as `skein run` on a known router port, the world's ground truth read
//! back from the mission's own recording, and a live recorder over a real Zenoh client
//! session for tests that must act while the mission runs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::zenoh;
use skein_protocol::{decode, WorldState};
use skein_tests::*;

/// `examples/pyramid/lockstep.toml` in `dir` (with its formation), edited by `edit`, plus
/// `extra` appended (e.g. `[[faults]]` tables). Returns the scenario path.
pub fn pyramid_scenario(dir: &Path, edit: impl Fn(String) -> String, extra: &str) -> PathBuf {
    std::fs::copy(
        root().join("examples/pyramid/pyramid.toml"),
        dir.join("pyramid.toml"),
    )
    .unwrap();
    let text = std::fs::read_to_string(root().join("examples/pyramid/lockstep.toml")).unwrap();
    let p = dir.join("scenario.toml");
    std::fs::write(&p, format!("{}\n{extra}", edit(text))).unwrap();
    p
}

/// A running `skein run`, killed if the test fails before it ends.
pub struct Mission {
    pub child: Child,
    pub endpoint: String,
    pub out: PathBuf,
}

impl Drop for Mission {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Mission {
    pub fn start(scenario: &Path, out: &Path, swarm: &str, extra: &[&str]) -> Mission {
        let port = free_port();
        let mut args = vec![
            "run".to_owned(),
            scenario.display().to_string(),
            "--out".to_owned(),
            out.display().to_string(),
            "--port".to_owned(),
            port.to_string(),
            "--swarm".to_owned(),
            swarm.to_owned(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let child = Command::new(bin("skein"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Mission {
            child,
            endpoint: format!("tcp/127.0.0.1:{port}"),
            out: out.to_path_buf(),
        }
    }

    /// Wait for `skein run` to end (within `limit`); the summary it wrote.
    pub fn finish(mut self, limit: Duration) -> serde_json::Value {
        assert!(
            wait_until(limit, || self.child.try_wait().unwrap().is_some()),
            "skein run did not finish within {limit:?}"
        );
        let child = std::mem::replace(&mut self.child, Command::new("true").spawn().unwrap());
        let o = child.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "skein run failed\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        read_json(&self.out.join("summary.json"))
    }
}

/// The world's ground truth as the mission's observer recorded it (`OUT/recording.mcap`),
/// in recording order. The launcher starts the observer and waits for it before the world
/// runs, so the recording holds the mission from step 0; a [`Recorder`] joins a running
/// mission, and a lock-step mission can be seconds of simulated time along by then.
pub struct Recorded {
    pub states: Vec<WorldState>,
}

impl Recorded {
    /// Read `out/recording.mcap` of a finished mission (`skein run` exits only once its
    /// observer has closed the recording).
    pub fn read(out: &Path, swarm: &str) -> Recorded {
        let path = out.join("recording.mcap");
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let topic = skein_protocol::Keys::new(swarm).unwrap().world_state();
        let states = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap_or_else(|e| panic!("{}: {e}", path.display())))
            .filter(|m| m.channel.topic == topic)
            .map(|m| decode::<WorldState>(&m.data).expect("a recorded state decodes"))
            .collect();
        Recorded { states }
    }

    /// States with mission time in `[from_s, to_s)`.
    pub fn between(&self, from_s: f64, to_s: f64) -> Vec<WorldState> {
        in_window(&self.states, from_s, to_s)
    }

    /// [`between`](Self::between), asserting the window holds every step of the pyramid's
    /// 50 Hz clock or very nearly (the bus may drop a few states): a test judging a window
    /// must not judge a gap. `what` names the window in the failure.
    pub fn dense_between(&self, from_s: f64, to_s: f64, what: &str) -> Vec<WorldState> {
        let states = self.between(from_s, to_s);
        let steps = ((to_s - from_s) * PYRAMID_RATE_HZ) as usize;
        assert!(
            states.len() * 100 >= steps * 98,
            "recorded {} states of {steps} steps {what}",
            states.len()
        );
        states
    }
}

/// The control rate of `examples/pyramid/lockstep.toml`.
const PYRAMID_RATE_HZ: f64 = 50.0;

fn in_window(states: &[WorldState], from_s: f64, to_s: f64) -> Vec<WorldState> {
    states
        .iter()
        .filter(|w| {
            let t = w.t_ns as f64 * 1e-9;
            t >= from_s && t < to_s
        })
        .cloned()
        .collect()
}

/// Every world state seen on the bus from when it subscribed, in arrival order.
pub struct Recorder {
    pub session: zenoh::Session,
    pub states: Arc<Mutex<Vec<WorldState>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

/// A client session on the mission's router with one of its logins (`user` is `observer`,
/// `operator`, `agent-<i>`, ...): the launcher writes `OUT/secrets/<user>.json5` at start-up,
/// and its router refuses sessions without valid credentials.
pub fn session_as(rt: &tokio::runtime::Runtime, m: &Mission, swarm: &str, user: &str) -> zenoh::Session {
    let cfg = m.out.join("secrets").join(format!("{user}.json5"));
    assert!(
        wait_until(Duration::from_secs(60), || zenoh::Config::from_file(&cfg).is_ok()),
        "the launcher never wrote {}",
        cfg.display()
    );
    let mut bus = skein_bus::BusArgs::local(&m.endpoint, swarm);
    bus.zenoh_config = Some(cfg);
    rt.block_on(bus.open()).expect("connect to the mission's router")
}

impl Recorder {
    /// Records with the observer's login (it may read everything, send nothing).
    pub fn new(rt: &tokio::runtime::Runtime, m: &Mission, swarm: &str) -> Recorder {
        let session = session_as(rt, m, swarm, "observer");
        let keys = skein_protocol::Keys::new(swarm).unwrap();
        let states: Arc<Mutex<Vec<WorldState>>> = Arc::default();
        let sink = states.clone();
        let sub = rt
            .block_on(async {
                session
                    .declare_subscriber(keys.world_state())
                    .callback(move |s| {
                        if let Ok(ws) = decode::<WorldState>(&s.payload().to_bytes()) {
                            sink.lock().unwrap().push(ws);
                        }
                    })
                    .await
            })
            .unwrap();
        Recorder {
            session,
            states,
            _sub: sub,
        }
    }

    /// States with mission time in `[from_s, to_s)`.
    pub fn between(&self, from_s: f64, to_s: f64) -> Vec<WorldState> {
        in_window(&self.states.lock().unwrap(), from_s, to_s)
    }

    pub fn latest_t(&self) -> f64 {
        self.states
            .lock()
            .unwrap()
            .last()
            .map_or(0.0, |w| w.t_ns as f64 * 1e-9)
    }
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

pub fn horizontal_speed(v: &skein_protocol::VehicleState) -> f64 {
    v.vel[0].hypot(v.vel[1])
}

/// Lines of a log file that contain `needle`.
pub fn count_in(path: &Path, needle: &str) -> usize {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains(needle))
        .count()
}
