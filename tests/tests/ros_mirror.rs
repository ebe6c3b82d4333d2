//! The live ROS 2 mirror (`skein-ros`, ros/, its own Cargo workspace) seen by an independent
//! ROS 2-over-Zenoh peer: tests/python/ros_live_oracle.py, with `eclipse-zenoh` and `rosbags`
//! from PyPI (scripts/test installs them; there is no ROS here).
//!
//! The swarm's side is a real `skein-router` with the default-deny ACL and a login per role;
//! the test puts Skein messages on it as the world and agent 0 would. The ROS side is a
//! second `skein-router` without access control, in `rmw_zenohd`'s place. Two mirrors run:
//! one on rmw_zenoh's conventions (domain 7), one in the plain-key mode of
//! zenoh-bridge-ros2dds. The oracle discovers, decodes and checks both, then sends the way
//! back in good and bad operator messages; the test checks which operator commands reached
//! the swarm and the mirror's refusal counters, and that the mirror's login can put
//! nothing but operator commands.
//!
//! Without python3 or those modules this test fails and says so.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

use skein_deploy::acl::{Role, Secrets, USERS_FILE};
use skein_protocol::*;
use skein_tests::*;
use zenoh::Wait;

const DOMAIN: &str = "7";

/// Build the ros/ workspace (release) into its own target directory, `<target>/ros`, once:
/// the mirror's zenoh features never meet the main workspace's. scripts/test builds it
/// first, so here this is a no-op there.
fn mirror_bin() -> PathBuf {
    static BUILD: Once = Once::new();
    let dir = target_dir().join("ros");
    BUILD.call_once(|| {
        let st = cargo()
            .current_dir(root().join("ros"))
            .env("CARGO_TARGET_DIR", &dir)
            .args(["build", "--release"])
            .status()
            .expect("run cargo build in ros/");
        assert!(st.success(), "building the ros/ workspace (skein-ros) failed");
    });
    dir.join("release").join("skein-ros")
}

/// The last status line a mirror wrote to its log.
fn last_status(log: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .filter(|l| l.starts_with("{\"skein_ros\""))
        .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| v["skein_ros"].clone())
}

fn vehicle(id: u32, k: u64) -> VehicleState {
    let x = k as f64 * 0.001;
    VehicleState {
        id,
        pos: [x + id as f64, -1.0 - x, 0.5 + 0.25 * id as f64],
        vel: [0.1, 0.0, 0.0],
        yaw: 0.01 * k as f64 - 1.0,
        flags: 0,
        cmd_flags: 0,
    }
}

#[test]
fn ros_2_over_zenoh_sees_the_mirror_and_only_good_operator_messages_come_back() {
    require_python("zenoh, rosbags", "eclipse-zenoh==1.10.2 rosbags==0.11.9");
    let mirror = mirror_bin();
    let name = "rosm";
    let dir = scratch("ros-mirror");
    let keys = Keys::new(name).unwrap();
    let sdir = dir.join("secrets");
    let secrets = Secrets::generate(1);
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
    let skein_ep = format!("tcp/127.0.0.1:{}", free_port());
    let _router = spawn_router(&skein_ep, &sdir, &dir.join("router.log"));
    let ros_ep = format!("tcp/127.0.0.1:{}", free_port());
    let _ros_router = spawn_logged(
        &bin("skein-router"),
        &strings(&["--listen", &ros_ep]),
        &[],
        &dir.join("ros-router.log"),
    );

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let open = |role: Role| {
        let mut b = skein_bus::BusArgs::local(&skein_ep, name);
        b.credentials = Some(secrets.credentials(role));
        b.connect_timeout_s = 20.0;
        rt.block_on(b.open()).unwrap()
    };
    let world = open(Role::World);
    let agent = open(Role::Agent(0));
    // What reaches the world: operator commands, and (must not) agent commands from anyone
    // but agent 0.
    let operator_cmds: Arc<Mutex<Vec<OperatorCmd>>> = Arc::default();
    let o = operator_cmds.clone();
    let _op_sub = world
        .declare_subscriber(keys.operator())
        .callback(move |s| {
            if let Ok(c) = decode::<OperatorCmd>(&s.payload().to_bytes()) {
                o.lock().unwrap().push(c);
            }
        })
        .wait()
        .unwrap();
    let foreign_cmds = Arc::new(Mutex::new(0u32));
    let f = foreign_cmds.clone();
    let _cmd_sub = world
        .declare_subscriber(keys.cmd_vel(1))
        .callback(move |_| *f.lock().unwrap() += 1)
        .wait()
        .unwrap();
    let foreign_sensing = Arc::new(Mutex::new(Vec::<u64>::new()));
    let f = foreign_sensing.clone();
    let _sensing_sub = agent
        .declare_subscriber(keys.sensing(0))
        .callback(move |s| {
            if let Ok(m) = decode::<Sensing>(&s.payload().to_bytes()) {
                f.lock().unwrap().push(m.seq);
            }
        })
        .wait()
        .unwrap();

    let common = [
        "--connect",
        &skein_ep,
        "--swarm",
        name,
        "--ros-connect",
        &ros_ep,
        "--domain",
        DOMAIN,
        "--status-period-s",
        "0.2",
    ];
    let login = login_env(secrets.credentials(Role::Ros));
    let (rmw_log, plain_log) = (dir.join("mirror.log"), dir.join("mirror-plain.log"));
    let mut rmw_mirror = spawn_logged(&mirror, &strings(&common), &login, &rmw_log);
    let mut plain_args = strings(&common);
    plain_args.extend(strings(&["--mode", "bridge-ros2dds"]));
    let mut plain_mirror = spawn_logged(&mirror, &plain_args, &login, &plain_log);

    // The oracle runs while the swarm's messages flow: a world state (vehicles 0 and 1), a
    // command and a status of agent 0 every 20 ms, each also written to sent.jsonl.
    let sent_path = dir.join("sent.jsonl");
    let mut sent = std::fs::File::create(&sent_path).unwrap();
    let oracle_out = dir.join("oracle.log");
    let mut oracle = Command::new("python3")
        .arg(root().join("tests/python/ros_live_oracle.py"))
        .args([&ros_ep, DOMAIN, sent_path.to_str().unwrap()])
        .stdout(std::fs::File::create(&oracle_out).unwrap())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn python3");
    let deadline = Instant::now() + Duration::from_secs(150);
    let mut k = 0u64;
    let status = loop {
        if let Some(st) = oracle.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = oracle.kill();
            let _ = oracle.wait();
            panic!(
                "the oracle did not finish in time:\n{}\nmirror log:\n{}",
                std::fs::read_to_string(&oracle_out).unwrap_or_default(),
                std::fs::read_to_string(&rmw_log).unwrap_or_default()
            );
        }
        k += 1;
        let ws = WorldState {
            step: k,
            t_ns: k * 20_000_000,
            phase: Phase::Formation,
            formation_error: 0.5 / k as f64,
            vehicles: vec![vehicle(0, k), vehicle(1, k)],
            operator_seq: 0,
            operator_refused: 0,
            maneuvers_started: 0,
            maneuvers_done: 0,
            commanded: vec![],
        };
        let cmd = CmdVel {
            agent: 0,
            seq: k,
            stamp_ns: k * 20_000_000,
            vel: [0.001 * k as f64, -0.5, 0.125],
            flags: 0,
        };
        let st = AgentStatus {
            agent: 0,
            answered: k,
            dropped_malformed: k / 7,
            blocked_for_s: 0.5 * (k % 4) as f64,
            gridlocked: k.is_multiple_of(5),
            ..Default::default()
        };
        for (kind, msg) in [
            ("world", serde_json::to_value(&ws).unwrap()),
            ("cmd", serde_json::to_value(cmd).unwrap()),
            ("status", serde_json::to_value(st).unwrap()),
        ] {
            writeln!(sent, "{}", serde_json::json!({ "kind": kind, "msg": msg })).unwrap();
        }
        sent.flush().unwrap();
        world.put(keys.world_state(), encode(&ws)).wait().unwrap();
        agent.put(keys.cmd_vel(0), encode(&cmd)).wait().unwrap();
        agent.put(keys.status(0), encode(&st)).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
    };
    let report = std::fs::read_to_string(&oracle_out).unwrap_or_default();
    println!("{report}");
    assert!(
        status.success() && report.contains("live oracle: OK"),
        "the oracle refused the mirror:\n{report}\nmirror log:\n{}",
        std::fs::read_to_string(&rmw_log).unwrap_or_default()
    );
    for what in [
        "discovered node skein_mirror",
        "RIHS01",
        "33-byte attachments",
        "/tf match",
        "pose match",
        "cmd_vel match",
        "/diagnostics match",
        "/skein/formation match",
        "plain keys (bridge-ros2dds)",
        "way back in: sent",
    ] {
        assert!(
            report.contains(what),
            "the oracle did not check {what}:\n{report}"
        );
    }

    // The way back in: exactly the good messages became operator commands, the others were
    // refused and counted by reason.
    let want_in = serde_json::json!({
        "accepted": 2, "refused_malformed": 2, "refused_wrong_type": 1, "refused_invalid": 1,
        "operator_sent": 2, "operator_send_failed": 0,
    });
    let ok = wait_until(Duration::from_secs(20), || {
        operator_cmds.lock().unwrap().len() >= 3
            && last_status(&rmw_log).is_some_and(|s| s["in"] == want_in)
            && last_status(&plain_log).is_some_and(|s| s["in"]["operator_sent"] == 1)
    });
    let cmds = operator_cmds.lock().unwrap().clone();
    assert!(
        ok,
        "operator commands {cmds:?}\nrmw mirror: {:?}\nplain mirror: {:?}",
        last_status(&rmw_log),
        last_status(&plain_log)
    );
    let mut actions: Vec<String> = cmds.iter().map(|c| format!("{:?}", c.action)).collect();
    actions.sort();
    assert_eq!(
        actions,
        [
            "EmergencyStop",
            "Land",
            "Maneuver(Translate { by: [0.5, -0.25, 0.0], speed: 0.2 })"
        ],
        "{cmds:?}"
    );
    assert!(cmds.iter().all(|c| c.seq > 1_600_000_000_000), "{cmds:?}");
    let out = last_status(&rmw_log).unwrap()["out"].clone();
    println!("rmw mirror counters: {out}");
    assert!(out["world_states"].as_u64().unwrap() > 10, "{out}");
    assert_eq!(out["undecodable"], 0, "{out}");
    assert_eq!(out["ros_publish_failed"], 0, "{out}");
    // Bad input never took a mirror down.
    assert!(rmw_mirror.0.try_wait().unwrap().is_none(), "the rmw mirror died");
    assert!(
        plain_mirror.0.try_wait().unwrap().is_none(),
        "the plain mirror died"
    );

    // The mirror's login: operator commands only. An agent's command or a measurement put
    // with it is dropped by the router. Each forbidden put is followed by an allowed one on
    // the same session; once the world has heard that one, the router has long handled the
    // forbidden put (and a legitimate measurement put after it shows the agent's link).
    let ros = open(Role::Ros);
    let before = operator_cmds.lock().unwrap().len();
    let forged_cmd = CmdVel {
        agent: 1,
        seq: 1,
        stamp_ns: 0,
        vel: [5.0, 0.0, 0.0],
        flags: 0,
    };
    ros.put(keys.cmd_vel(1), encode(&forged_cmd)).wait().unwrap();
    let forged_sensing = Sensing {
        agent: 0,
        seq: 666,
        stamp_ns: 0,
        neighbors: vec![],
        directive: Directive::default(),
    };
    ros.put(keys.sensing(0), encode(&forged_sensing)).wait().unwrap();
    let sentinel = OperatorCmd {
        seq: 1,
        action: OperatorAction::Maneuver(LiveManeuver::Reshape { formation: 0 }),
    };
    ros.put(keys.operator(), encode(&sentinel)).wait().unwrap();
    assert!(
        wait_until(Duration::from_secs(10), || operator_cmds.lock().unwrap().len()
            > before),
        "the ros login's operator command did not arrive"
    );
    let genuine = Sensing {
        seq: 7,
        ..forged_sensing.clone()
    };
    let sensing_login = open(Role::Sensing);
    sensing_login
        .put(keys.sensing(0), encode(&genuine))
        .wait()
        .unwrap();
    assert!(
        wait_until(Duration::from_secs(10), || foreign_sensing
            .lock()
            .unwrap()
            .contains(&7)),
        "the genuine measurement did not arrive"
    );
    assert_eq!(
        *foreign_sensing.lock().unwrap(),
        [7],
        "a measurement put with the ros login got through"
    );
    assert_eq!(
        *foreign_cmds.lock().unwrap(),
        0,
        "an agent command put with the ros login got through"
    );
    // And a session without a valid login is refused outright.
    let mut b = skein_bus::BusArgs::local(&skein_ep, name);
    b.credentials = Some(skein_bus::Credentials {
        user: "ros".into(),
        password: "not-the-password".into(),
    });
    b.connect_timeout_s = 2.0;
    assert!(
        rt.block_on(b.open()).is_err(),
        "a wrong password opened a session"
    );
    println!("ACL: the ros login put no agent command and no measurement; a wrong password was refused");
}
