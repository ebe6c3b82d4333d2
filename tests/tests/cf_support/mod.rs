//! The radio bridge's closed loop without hardware, shared by its process test and its
//! latency bench: a router with the default-deny ACL, the fake Crazyflie firmware (every
//! vehicle on its own UDP port, one broadcast port per radio, mocap published on Zenoh),
//! the real `skein-crazyflie` bridge, `skein-sensing` and one `skein-agent` per vehicle,
//! each process with its own login. The test watches the bus as an observer and reads the
//! fake firmware's recording afterwards.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::zenoh;
use skein_deploy::acl::{Role, Secrets, USERS_FILE};
use skein_protocol::{
    decode, encode, CmdVel, Keys, MocapFrame, OperatorAction, OperatorCmd, RadioPhase, RadioTelemetry,
};
use skein_tests::*;
use zenoh::Wait;

pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// The pyramid of the closed-loop tests: five quadrotors from the ground, real time, sensed
/// through the mocap (the fake firmware's, or NatNet from it), random yaws.
pub const PYRAMID_SCENARIO: &str = "
duration_s = 300.0
seed = 7
[start]
positions = [[1.0, 1.5, 0.0], [0.5, 1.5, 0.0], [0.0, 1.5, 0.0], [-0.5, 1.5, 0.0], [-1.0, 1.5, 0.0]]
[vehicle]
model = 'quadrotor'
max_speed = 0.5
radius = 0.1
[sensing]
source = 'vicon'
frame = 'level'
yaw = 'random'
[mocap]
rate_hz = 100.0
noise_std = 0.0005
rotation_noise_deg = 0.0
latency_s = 0.004
jitter_s = 0.001
[avoidance]
radius = 0.45
activation = 0.55
[clock]
mode = 'realtime'
rate_hz = 50.0
[mission]
takeoff_height = 0.7
";

/// What the test saw on the bus.
#[derive(Default)]
pub struct Seen {
    pub telemetry: BTreeMap<u32, RadioTelemetry>,
    pub last_frame: Option<MocapFrame>,
    /// Each body's latest heading (rad), from the frames' quaternions.
    pub yaw: BTreeMap<String, f64>,
    /// Every agent command, with the time the test received it.
    pub cmds: Vec<(u64, CmdVel)>,
    /// The frame number of every mocap frame, in arrival order.
    pub frame_numbers: Vec<u64>,
    /// Bodies seen occluded at least once.
    pub occluded: std::collections::BTreeSet<String>,
    /// Every (agent, phase) any telemetry message showed.
    pub phases: Vec<(u32, RadioPhase)>,
}

impl Seen {
    pub fn vehicle(&self, agent: u32) -> Option<&skein_protocol::RadioVehicle> {
        self.telemetry
            .values()
            .flat_map(|t| &t.vehicles)
            .find(|v| v.agent == agent)
    }
    pub fn phase(&self, agent: u32) -> Option<RadioPhase> {
        self.vehicle(agent).map(|v| v.phase)
    }
}

/// One line of the fake firmware's recording.
#[derive(Debug, Clone)]
pub enum Rec {
    Rx {
        t_ns: u64,
        port: u16,
        vehicle: Option<usize>,
        bytes: Vec<u8>,
    },
    Mocap {
        t_ns: u64,
        frame: u64,
        pos: Vec<Option<[f64; 3]>>,
    },
    Event {
        t_ns: u64,
        vehicle: usize,
        event: String,
    },
    Toggle {
        t_ns: u64,
        on: bool,
    },
}

pub fn read_recording(p: &Path) -> Vec<Rec> {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let unhex = |s: &str| {
        (0..s.len() / 2)
            .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
            .collect()
    };
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}"));
            let t_ns = v["t_ns"].as_u64().unwrap();
            match v["kind"].as_str().unwrap() {
                "rx" => Rec::Rx {
                    t_ns,
                    port: v["port"].as_u64().unwrap() as u16,
                    vehicle: v["vehicle"].as_u64().map(|x| x as usize),
                    bytes: unhex(v["bytes"].as_str().unwrap()),
                },
                "mocap" => Rec::Mocap {
                    t_ns,
                    frame: v["frame"].as_u64().unwrap(),
                    pos: v["pos"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|p| {
                            p.as_array().map(|a| {
                                [
                                    a[0].as_f64().unwrap(),
                                    a[1].as_f64().unwrap(),
                                    a[2].as_f64().unwrap(),
                                ]
                            })
                        })
                        .collect(),
                },
                "event" => Rec::Event {
                    t_ns,
                    vehicle: v["vehicle"].as_u64().unwrap() as usize,
                    event: v["event"].as_str().unwrap().to_owned(),
                },
                "toggle" => Rec::Toggle {
                    t_ns,
                    on: v["on"].as_bool().unwrap(),
                },
                k => panic!("unknown record kind {k}"),
            }
        })
        .collect()
}

/// How to lay the swarm out.
pub struct Layout {
    /// Agents per radio (radio r's vehicles have pose ids 1, 2, ... in agent order + 1).
    pub radios: Vec<Vec<u32>>,
    /// The scenario (TOML) without its formation line.
    pub scenario: String,
    /// Extra arguments of the fake firmware (`--freeze`, `--toggle ...`).
    pub fake_args: Vec<String>,
    /// The bridge's setpoint rate.
    pub rate_hz: f64,
    /// Start `skein-sensing` and one `skein-agent` per vehicle (false: the bridge waits
    /// for commands forever; enough for preflight).
    pub agents: bool,
    /// One `skein-crazyflie` process per radio (`bridge-<r>.toml`, radio id `r`, log
    /// `bridge-<r>.log`) instead of one for all; `bridge_cfg` still names every radio
    /// (for `skein preflight`).
    pub split_bridges: bool,
}

pub struct Swarm {
    pub dir: PathBuf,
    /// The router's endpoint, the logins, the bridge's file.
    pub ep: String,
    pub secrets: Secrets,
    pub bridge_cfg: PathBuf,
    pub keys: Keys,
    pub ports: Vec<u16>,
    pub broadcast: Vec<u16>,
    pub seen: Arc<Mutex<Seen>>,
    pub rt: tokio::runtime::Runtime,
    operator: zenoh::Session,
    _observer: zenoh::Session,
    pub fake: Option<std::process::Child>,
    pub agents: Vec<Option<KillOnDrop>>,
    _others: Vec<KillOnDrop>,
    swarm: String,
}

impl Drop for Swarm {
    fn drop(&mut self) {
        if let Some(mut f) = self.fake.take() {
            let _ = f.kill();
            let _ = f.wait();
        }
    }
}

fn session(rt: &tokio::runtime::Runtime, ep: &str, swarm: &str, c: skein_bus::Credentials) -> zenoh::Session {
    let mut b = skein_bus::BusArgs::local(ep, swarm);
    b.credentials = Some(c);
    b.connect_timeout_s = 20.0;
    rt.block_on(b.open()).unwrap()
}

impl Swarm {
    pub fn start(name: &str, layout: Layout) -> Swarm {
        let dir = scratch(name);
        let gains = pyramid_gains(&dir);
        let n: usize = layout.radios.iter().map(|r| r.len()).sum();
        let scenario = dir.join("scenario.toml");
        std::fs::write(&scenario, format!("formation = 'pyr.toml'\n{}", layout.scenario)).unwrap();
        let keys = Keys::new(name).unwrap();
        let sdir = dir.join("secrets");
        let secrets = Secrets::generate(n);
        secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let mut others = vec![spawn_router(&ep, &sdir, &dir.join("router.log"))];
        let conn = |role: Role| {
            let a = strings(&["--connect", &ep, "--swarm", name]);
            (a, login_env(secrets.credentials(role)))
        };

        // The test's own eyes and hands: an observer and an operator.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let observer = session(&rt, &ep, name, secrets.credentials(Role::Observer));
        let operator = session(&rt, &ep, name, secrets.credentials(Role::Operator));
        let seen: Arc<Mutex<Seen>> = Arc::default();
        let s = seen.clone();
        observer
            .declare_subscriber(format!("{}/radio/*/telemetry", keys.prefix()))
            .callback(move |m| {
                if let Ok(t) = decode::<RadioTelemetry>(&m.payload().to_bytes()) {
                    let mut s = s.lock().unwrap();
                    for v in &t.vehicles {
                        if !s.phases.contains(&(v.agent, v.phase)) {
                            s.phases.push((v.agent, v.phase));
                        }
                    }
                    s.telemetry.insert(t.radio, t);
                }
            })
            .background()
            .wait()
            .unwrap();
        let s = seen.clone();
        observer
            .declare_subscriber(keys.mocap_frame())
            .callback(move |m| {
                if let Ok(f) = decode::<MocapFrame>(&m.payload().to_bytes()) {
                    let mut s = s.lock().unwrap();
                    s.frame_numbers.push(f.frame_number);
                    for b in f.bodies.iter().filter(|b| b.occluded) {
                        s.occluded.insert(b.name.clone());
                    }
                    for b in f.bodies.iter().filter(|b| !b.occluded) {
                        let [x, y, z, w] = b.quaternion;
                        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
                        s.yaw.insert(b.name.clone(), yaw);
                    }
                    s.last_frame = Some(f);
                }
            })
            .background()
            .wait()
            .unwrap();
        let s = seen.clone();
        observer
            .declare_subscriber(keys.cmd_vel_all())
            .callback(move |m| {
                if let Ok(c) = decode::<CmdVel>(&m.payload().to_bytes()) {
                    s.lock().unwrap().cmds.push((unix_ns(), c));
                }
            })
            .background()
            .wait()
            .unwrap();

        // Ports: one per vehicle, one broadcast port per radio.
        let mut free = free_udp_ports(n + layout.radios.len()).into_iter();
        let ports: Vec<u16> = free.by_ref().take(n).collect();
        let broadcast: Vec<u16> = free.collect();
        // `mocap_timeout_s`: 0.5 s instead of the envelope's 0.2 s, because on a loaded
        // 2-core host the fake firmware itself (which publishes the mocap) stalls for
        // 200 ms at times (seen: 211 ms during a take-off); the 0.2 s rule is the
        // envelope's unit tests'.
        let mut bridge = format!(
            "rate_hz = {}\n[safety]\nfence_min = [-3.0, -3.0, -0.05]\nfence_max = [3.0, 3.0, 2.5]\n\
             mocap_timeout_s = 0.5\n",
            layout.rate_hz
        );
        for (r, agents) in layout.radios.iter().enumerate() {
            bridge += &format!("[[radio]]\nbroadcast = 'udp://127.0.0.1:{}'\n", broadcast[r]);
            for (k, &a) in agents.iter().enumerate() {
                bridge += &format!(
                    "[[radio.vehicle]]\nagent = {a}\nuri = 'udp://127.0.0.1:{}'\npose_id = {}\n",
                    ports[a as usize],
                    k + 1
                );
            }
        }
        let bridge_cfg = dir.join("bridge.toml");
        std::fs::write(&bridge_cfg, &bridge).unwrap();
        // Split: the same file cut at each radio, the header kept, each radio's id its
        // place in the whole file (its telemetry key).
        let mut bridge_files = vec![bridge_cfg.clone()];
        if layout.split_bridges {
            let mut parts = bridge.split("[[radio]]\n");
            let header = parts.next().unwrap().to_owned();
            bridge_files = parts
                .enumerate()
                .map(|(r, radio)| {
                    let f = dir.join(format!("bridge-{r}.toml"));
                    std::fs::write(&f, format!("{header}[[radio]]\nid = {r}\n{radio}")).unwrap();
                    f
                })
                .collect();
        }

        let join = |p: &[u16]| p.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
        let (mut args, env) = conn(Role::World);
        args.extend(strings(&[
            "--scenario",
            scenario.to_str().unwrap(),
            "--ports",
            &join(&ports),
            "--broadcast",
            &join(&broadcast),
            "--record",
            dir.join("firmware.jsonl").to_str().unwrap(),
        ]));
        args.extend(layout.fake_args.iter().cloned());
        let log = std::fs::File::create(dir.join("fake.log")).unwrap();
        let fake = std::process::Command::new(bin("skein-fake-crazyflie"))
            .args(&args)
            .envs(env)
            .stdin(std::process::Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        let mut agents = Vec::new();
        if layout.agents {
            let (mut args, env) = conn(Role::Sensing);
            args.extend(strings(&[
                "--scenario",
                scenario.to_str().unwrap(),
                "--clock",
                "realtime",
            ]));
            others.push(spawn_logged(
                &bin("skein-sensing"),
                &args,
                &env,
                &dir.join("sensing.log"),
            ));
        }
        for i in (0..n as u32).filter(|_| layout.agents) {
            let (mut args, env) = conn(Role::Agent(i));
            args.extend(strings(&[
                "--id",
                &i.to_string(),
                "--gains",
                gains.to_str().unwrap(),
            ]));
            agents.push(Some(spawn_logged(
                &bin("skein-agent"),
                &args,
                &env,
                &dir.join(format!("agent-{i}.log")),
            )));
        }
        for (k, f) in bridge_files.iter().enumerate() {
            let (mut args, env) = conn(Role::Radio);
            args.extend(strings(&["--config", f.to_str().unwrap()]));
            let log = if layout.split_bridges {
                format!("bridge-{k}.log")
            } else {
                "bridge.log".to_owned()
            };
            others.push(spawn_logged(&bin("skein-crazyflie"), &args, &env, &dir.join(log)));
        }
        Swarm {
            dir,
            ep,
            secrets,
            bridge_cfg,
            keys,
            ports,
            broadcast,
            seen,
            rt,
            operator,
            _observer: observer,
            fake: Some(fake),
            agents,
            _others: others,
            swarm: name.to_owned(),
        }
    }

    /// Start one more process on the swarm's router with `role`'s login (e.g. the NatNet
    /// bridge with the `mocap` login); it lives as long as the swarm.
    pub fn spawn_with_login(&mut self, role: Role, program: &str, args: &[&str], log: &str) {
        let mut a = strings(&["--connect", &self.ep, "--swarm", &self.swarm]);
        a.extend(strings(args));
        let env = login_env(self.secrets.credentials(role));
        let child = spawn_logged(&bin(program), &a, &env, &self.dir.join(log));
        self._others.push(child);
    }

    /// Wait (polling, with a deadline) until `cond` holds on what the test has seen.
    pub fn wait(&self, limit: Duration, what: &str, cond: impl Fn(&Seen) -> bool) {
        let ok = wait_until(limit, || cond(&self.seen.lock().unwrap()));
        if !ok {
            let s = self.seen.lock().unwrap();
            let tele: Vec<String> = s
                .telemetry
                .values()
                .flat_map(|t| &t.vehicles)
                .map(|v| format!("{}:{:?}({})", v.agent, v.phase, v.reason))
                .collect();
            panic!(
                "{what}: not within {limit:?}; telemetry {tele:?}; logs in {}",
                self.dir.display()
            );
        }
    }

    /// Run `skein preflight` on this swarm with the observer's (read-only) login: its exit
    /// code and what it printed.
    pub fn preflight(&self, timeout_s: f64) -> (i32, String) {
        self.preflight_with(&self.bridge_cfg, timeout_s)
    }

    /// [`Swarm::preflight`] with another bridge file.
    pub fn preflight_with(&self, config: &Path, timeout_s: f64) -> (i32, String) {
        let out = std::process::Command::new(bin("skein"))
            .args(strings(&[
                "preflight",
                "--connect",
                &self.ep,
                "--swarm",
                self.keys.prefix().trim_start_matches("skein/v1/"),
                "--config",
                config.to_str().unwrap(),
                "--timeout",
                &timeout_s.to_string(),
            ]))
            .envs(login_env(self.secrets.credentials(Role::Observer)))
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out.status.code().unwrap_or(-1), text)
    }

    pub fn operator(&self, action: OperatorAction) {
        let cmd = OperatorCmd { seq: 1, action };
        self.operator
            .put(self.keys.operator(), encode(&cmd))
            .wait()
            .unwrap();
    }

    pub fn kill_agent(&mut self, i: usize) -> u64 {
        self.agents[i] = None;
        unix_ns()
    }

    /// Stop the fake firmware (SIGTERM: it flushes its recording) and read the recording.
    pub fn stop_fake(&mut self) -> Vec<Rec> {
        let mut f = self.fake.take().expect("fake firmware running");
        unsafe {
            libc::kill(f.id() as i32, libc::SIGTERM);
        }
        let ok = wait_until(Duration::from_secs(20), || f.try_wait().ok().flatten().is_some());
        assert!(ok, "the fake firmware did not stop on SIGTERM");
        read_recording(&self.dir.join("firmware.jsonl"))
    }
}

/// `n` distinct free UDP ports (all held at once while they are chosen, so none repeats).
pub fn free_udp_ports(n: usize) -> Vec<u16> {
    let held: Vec<std::net::UdpSocket> = (0..n)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    held.iter().map(|s| s.local_addr().unwrap().port()).collect()
}

/// The velocity setpoints of a vehicle port: (t_ns, world velocity).
pub fn setpoints(rec: &[Rec], port: u16) -> Vec<(u64, [f32; 3], Vec<u8>)> {
    rec.iter()
        .filter_map(|r| match r {
            Rec::Rx {
                t_ns, port: p, bytes, ..
            } if *p == port && bytes.first() == Some(&0x70) && bytes.get(1) == Some(&0x08) => {
                let f = |i: usize| f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
                Some((*t_ns, [f(2), f(6), f(10)], bytes.clone()))
            }
            _ => None,
        })
        .collect()
}

pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[k]
}
