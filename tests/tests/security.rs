//! The locked-down bus, tested against the real `skein-router` with the ACL and logins
//! that `skein up` / `skein compose` generate, and a real `skein-world`.
//!
//! The test plays the five agents itself (real Zenoh sessions with each agent's own login),
//! so the only thing that can move a vehicle is a command that got through the router.
//!
//! The login and ACL tests run twice: over TCP on loopback and over a Unix socket
//! (`skein run --transport unix`), with the same secrets, router config and ACL.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use skein_bus::{zenoh, BusArgs, Credentials};
use skein_deploy::acl::{Role, Secrets, USERS_FILE};
use skein_deploy::transport::{unix_socket_path, Transport};
use skein_protocol::{decode, encode, CmdVel, Keys, Measurement, Sensing};
use skein_tests::*;
use zenoh::Wait;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// A router with a fresh ACL for `n` agents of `swarm`, on a free port or on a Unix socket
/// in `dir` (the launcher's choice of path), listening on that endpoint only.
fn router(dir: &Path, swarm: &str, n: usize, transport: Transport) -> (KillOnDrop, String, Secrets) {
    let secrets = Secrets::generate(n);
    let sdir = dir.join("secrets");
    secrets
        .write(&sdir, &Keys::new(swarm).unwrap(), &sdir.join(USERS_FILE))
        .unwrap();
    let (endpoint, socket) = match transport {
        Transport::Tcp => (format!("tcp/127.0.0.1:{}", free_port()), None),
        Transport::Unix => {
            let s = unix_socket_path(dir).unwrap();
            (s.endpoint(), Some(s.path))
        }
    };
    let proc = spawn_router(&endpoint, &sdir, &dir.join("router.log"));
    if let Some(path) = socket {
        // The router made its socket: every session below goes through it (it listens on
        // nothing else).
        assert!(
            wait_until(Duration::from_secs(10), || {
                std::os::unix::net::UnixStream::connect(&path).is_ok()
            }),
            "the router listens on {}: {}",
            path.display(),
            std::fs::read_to_string(dir.join("router.log")).unwrap_or_default()
        );
    }
    (proc, endpoint, secrets)
}

fn bus(endpoint: &str, swarm: &str, creds: Option<Credentials>, timeout_s: f64) -> BusArgs {
    let mut b = BusArgs::local(endpoint, swarm);
    b.credentials = creds;
    b.connect_timeout_s = timeout_s;
    b
}

#[test]
fn the_router_refuses_sessions_without_valid_credentials() {
    refuses_sessions_without_valid_credentials("sec-login", Transport::Tcp);
}

#[test]
fn over_a_unix_socket_the_router_refuses_sessions_without_valid_credentials() {
    refuses_sessions_without_valid_credentials("sec-login-unix", Transport::Unix);
}

fn refuses_sessions_without_valid_credentials(name: &str, transport: Transport) {
    let dir = scratch(name);
    let (_router, ep, secrets) = router(&dir, "sec", 5, transport);
    let rt = rt();
    // Positive control first: a valid login connects (this also waits for the router).
    let ok = rt.block_on(bus(&ep, "sec", Some(secrets.credentials(Role::Agent(2))), 10.0).open());
    assert!(ok.is_ok(), "a valid login is accepted: {:?}", ok.err());
    let wrong_password = Credentials {
        user: "agent-2".into(),
        password: secrets.credentials(Role::Agent(3)).password,
    };
    let unknown_user = Credentials {
        user: "agent-99".into(),
        password: "0123456789abcdef".into(),
    };
    for (what, creds) in [
        ("no credentials", None),
        ("another user's password", Some(wrong_password)),
        ("an unknown user", Some(unknown_user)),
    ] {
        let r = rt.block_on(bus(&ep, "sec", creds, 1.0).open());
        assert!(r.is_err(), "a session with {what} must not connect");
        let msg = r.err().unwrap().to_string();
        assert!(msg.contains("cannot open a zenoh session"), "{msg}");
    }
}

const FORGED_SEQ: u64 = 0xF0F0_F0F0;

fn scenario(dir: &Path) -> PathBuf {
    std::fs::write(
        dir.join("pyr.toml"),
        "name='pyr'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
    )
    .unwrap();
    let p = dir.join("scenario.toml");
    std::fs::write(
        &p,
        "formation = 'pyr.toml'\nduration_s = 3.0\nseed = 1\n\
         [start]\npositions = [[0,0,1],[3,0,1],[6,0,1],[9,0,1],[12,0,1]]\n\
         [vehicle]\nmodel = 'kinematic'\nmax_speed = 0.5\nradius = 0.1\n\
         [sensing]\nnoise_std = 0.0\nyaw = 0.0\n\
         [clock]\nmode = 'realtime'\nrate_hz = 50.0\n\
         [mission]\ntakeoff_height = 0.0\nland = false\n",
    )
    .unwrap();
    p
}

/// Agent 3, with its own valid login, tries to steer vehicle 4, to feed agent 4 false
/// measurements and to read agent 4's measurements; the operator and observer logins try
/// to inject measurements too. None of it gets through; agent 3's own key works.
#[test]
fn an_agent_cannot_command_sense_or_read_for_another() {
    cannot_command_sense_or_read_for_another("sec-acl", Transport::Tcp);
}

/// The same attacks, the same ACL, every session (the world's too) over a Unix socket.
#[test]
fn over_a_unix_socket_an_agent_cannot_command_sense_or_read_for_another() {
    cannot_command_sense_or_read_for_another("sec-acl-unix", Transport::Unix);
}

fn cannot_command_sense_or_read_for_another(name: &str, transport: Transport) {
    let _g = heavy();
    let dir = scratch(name);
    let swarm = "sec";
    let keys = Keys::new(swarm).unwrap();
    let (_router, ep, secrets) = router(&dir, swarm, 5, transport);
    let rt = rt();
    let open = |role: Role| {
        rt.block_on(bus(&ep, swarm, Some(secrets.credentials(role)), 10.0).open())
            .unwrap_or_else(|e| panic!("{role} connects: {e}"))
    };

    // The five agents, played here: each holds its liveliness token and its own sensing
    // subscription, so the world starts; none of them commands anything except agent 3.
    let agents: Vec<zenoh::Session> = (0..5).map(|i| open(Role::Agent(i))).collect();
    let own_sensing: Vec<Arc<AtomicU64>> = (0..5).map(|_| Arc::default()).collect();
    let forged_seen = Arc::new(AtomicU64::new(0));
    let mut keep = Vec::new();
    for (i, s) in agents.iter().enumerate() {
        let (count, forged) = (own_sensing[i].clone(), forged_seen.clone());
        keep.push(
            s.declare_subscriber(keys.sensing(i as u32))
                .callback(move |smp| match decode::<Sensing>(&smp.payload().to_bytes()) {
                    Ok(m) if m.seq == FORGED_SEQ => {
                        forged.fetch_add(1, Ordering::SeqCst);
                    }
                    Ok(_) => {
                        count.fetch_add(1, Ordering::SeqCst);
                    }
                    Err(_) => {}
                })
                .wait()
                .unwrap(),
        );
    }
    let tokens: Vec<_> = agents
        .iter()
        .enumerate()
        .map(|(i, s)| s.liveliness().declare_token(keys.alive(i as u32)).wait().unwrap())
        .collect();
    // Agent 3's login, compromised, in two more sessions (a session's own puts reach its
    // own subscribers without the router, so attacker and spy are separate): the spy tries
    // to read agent 4's sensing, and everything.
    let attacker = open(Role::Agent(3));
    let spy = open(Role::Agent(3));
    let eavesdropped = Arc::new(AtomicU64::new(0));
    let mut spies = Vec::new();
    for ke in [keys.sensing(4), format!("{}/**", keys.prefix())] {
        let e = eavesdropped.clone();
        spies.push(
            spy.declare_subscriber(ke)
                .callback(move |_| {
                    e.fetch_add(1, Ordering::SeqCst);
                })
                .wait()
                .unwrap(),
        );
    }
    // A tap with the world's own login and subscription: what the world could receive.
    let tap = open(Role::World);
    let (tap_own, tap_forged) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let (o, f) = (tap_own.clone(), tap_forged.clone());
    let _tap_sub = tap
        .declare_subscriber(keys.cmd_vel_all())
        .callback(move |smp| {
            if let Ok(c) = decode::<CmdVel>(&smp.payload().to_bytes()) {
                if c.seq == FORGED_SEQ {
                    f.fetch_add(1, Ordering::SeqCst);
                } else {
                    o.fetch_add(1, Ordering::SeqCst);
                }
            }
        })
        .wait()
        .unwrap();
    let operator = open(Role::Operator);
    let observer = open(Role::Observer);

    // The real world process, with its own login.
    let scen = scenario(&dir);
    let wc = secrets.credentials(Role::World);
    let args = strings(&[
        "--scenario",
        scen.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--connect",
        &ep,
        "--swarm",
        swarm,
    ]);
    let envs = login_env(wc);
    let mut world = spawn_logged(&bin("skein-world"), &args, &envs, &dir.join("world.log"));

    // Agent 3 flies its own vehicle at +0.3 m/s in x and attacks until the world is done.
    let own_cmd = encode(&CmdVel {
        agent: 3,
        seq: 1,
        stamp_ns: 0,
        vel: [0.3, 0.0, 0.0],
        flags: 0,
    });
    let forged_cmd = encode(&CmdVel {
        agent: 4,
        seq: FORGED_SEQ,
        stamp_ns: 0,
        vel: [0.5, 0.0, 0.0],
        flags: 0,
    });
    let forged_sensing = encode(&Sensing {
        directive: Default::default(),
        agent: 4,
        seq: FORGED_SEQ,
        stamp_ns: 0,
        neighbors: vec![Measurement {
            id: 0,
            rel: [5.0, 0.0, 0.0],
        }],
    });
    let p = keys.prefix().to_owned();
    let wildcard_cmd = format!("{p}/agent/*/cmd_vel");
    let wildcard_sensing = format!("{p}/agent/*/sensing");
    let everything = format!("{p}/**");
    let t0 = Instant::now();
    let mut rounds = 0u64;
    while world.0.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(40) {
        rt.block_on(async {
            let a3 = &attacker;
            a3.put(keys.cmd_vel(3), own_cmd.clone()).await.unwrap();
            for ke in [&keys.cmd_vel(4), &wildcard_cmd, &everything] {
                a3.put(ke.as_str(), forged_cmd.clone()).await.unwrap();
            }
            for s in [a3, &operator, &observer] {
                for ke in [&keys.sensing(4), &wildcard_sensing, &everything] {
                    s.put(ke.as_str(), forged_sensing.clone()).await.unwrap();
                }
            }
        });
        rounds += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = world.0.wait().unwrap();
    assert!(
        st.success(),
        "world: {}",
        std::fs::read_to_string(dir.join("world.log")).unwrap()
    );
    let s = read_json(&dir.join("summary.json"));
    let fin = s["final_positions"].as_array().unwrap();
    let pos = |i: usize| -> Vec<f64> {
        fin[i]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };

    // Positive controls: the attack ran, the world ran, and agent 3's own key works.
    assert!(rounds > 100, "the attack ran ({rounds} rounds)");
    assert!(
        own_sensing[4].load(Ordering::SeqCst) > 50,
        "agent 4 got the world's sensing"
    );
    assert!(
        tap_own.load(Ordering::SeqCst) > 50,
        "agent 3's own commands reach the world"
    );
    assert!(
        pos(3)[0] - 9.0 > 0.5,
        "vehicle 3 moved on its own agent's command: {:?}",
        pos(3)
    );
    // The attacks.
    // Vehicle 4 did not move in x or y (a forged command would have moved it +0.5 m/s in
    // x), and in z it did exactly what vehicle 0 did, whose agent sends nothing either (the
    // firmware's command watchdog lands a vehicle that hears no command).
    let (p4, p0) = (pos(4), pos(0));
    assert_eq!(&p4[..2], &[12.0, 0.0], "vehicle 4 did not move: {p4:?}");
    assert_eq!(
        p4[2], p0[2],
        "vehicle 4 fared like the uncommanded vehicle 0: {p4:?} vs {p0:?}"
    );
    assert_eq!(
        tap_forged.load(Ordering::SeqCst),
        0,
        "no forged command reached the world side"
    );
    assert_eq!(
        forged_seen.load(Ordering::SeqCst),
        0,
        "no forged sensing reached any agent"
    );
    assert_eq!(
        eavesdropped.load(Ordering::SeqCst),
        0,
        "agent 3 read nothing but its own key"
    );
    drop(tokens);
}

/// `--tls`: the router accepts a client only with a certificate from the swarm's CA *and*
/// a valid login; a valid login without a certificate, or with a certificate from another
/// CA, does not connect.
#[test]
fn with_mutual_tls_a_login_alone_or_a_foreign_certificate_is_refused() {
    let dir = scratch("sec-tls");
    let sdir = std::path::absolute(dir.join("secrets")).unwrap();
    let keys = Keys::new("tls").unwrap();
    let secrets = Secrets::generate(5).with_tls().unwrap();
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
    // Another swarm's CA and certificates, for the forged client.
    let other = std::path::absolute(dir.join("other")).unwrap();
    Secrets::generate(5)
        .with_tls()
        .unwrap()
        .write(&other, &keys, &other.join(USERS_FILE))
        .unwrap();
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let _router = spawn_router(&ep, &sdir, &dir.join("router.log"));
    let rt = rt();
    let with_config = |cfg: PathBuf, timeout_s: f64| {
        let mut b = bus(&ep, "tls", None, timeout_s);
        b.zenoh_config = Some(cfg);
        rt.block_on(b.open())
    };
    // Positive control: agent 2's own config (login, certificate, CA).
    let ok = with_config(sdir.join("agent-2.json5"), 10.0);
    assert!(
        ok.is_ok(),
        "agent 2 with its login and certificate connects: {:?}",
        ok.err()
    );
    let login = secrets.credentials(Role::Agent(2));
    let forged = |name: &str, tls: serde_json::Value| {
        let cfg = serde_json::json!({ "transport": {
            "auth": { "usrpwd": { "user": login.user, "password": login.password } },
            "link": { "tls": tls },
        }});
        let p = dir.join(name);
        std::fs::write(&p, cfg.to_string()).unwrap();
        p
    };
    let ca = sdir.join("ca.pem").display().to_string();
    let cases = [
        (
            "a valid login and the CA but no client certificate",
            forged("no-cert.json5", serde_json::json!({ "root_ca_certificate": ca })),
        ),
        (
            "a valid login with a certificate from another CA",
            forged(
                "foreign-cert.json5",
                serde_json::json!({
                    "root_ca_certificate": ca,
                    "connect_certificate": other.join("agent-2.crt").display().to_string(),
                    "connect_private_key": other.join("agent-2.key").display().to_string(),
                    "enable_mtls": true,
                }),
            ),
        ),
    ];
    for (what, cfg) in cases {
        // Refused at the connection, not for a broken config: the session is built (the
        // config parses) and then cannot open.
        match with_config(cfg, 1.0) {
            Ok(_) => panic!("a session with {what} must not connect"),
            Err(e @ skein_bus::BusError::Config(_)) => {
                panic!("{what}: the config itself was refused, so the test says nothing: {e}")
            }
            Err(skein_bus::BusError::Open { .. }) => {}
        }
    }
}

/// A whole mission over mutual TLS (`skein run --tls`): router, world, observer and five
/// agents, each with its own login and certificate, converge as over plain TCP.
///
/// Not run by default: zenoh-link-tls 1.10.2 reads and writes one rustls stream from two
/// threads (eclipse-zenoh/zenoh#2557, open), and the router aborted in rustls under this
/// mission's traffic in 1 of 5 runs here. Run it with `--ignored`.
#[test]
#[ignore = "zenoh-link-tls 1.10.2 can abort the router under load (eclipse-zenoh/zenoh#2557)"]
fn a_mission_flies_over_mutual_tls() {
    let _g = heavy();
    let dir = scratch("sec-tls-run");
    // The lock-step pyramid, as every mission test flies it.
    let scen = root().join("examples/pyramid/lockstep.toml");
    let out = dir.join("out");
    let o = skein(
        &[
            "run",
            scen.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--tls",
        ],
        Duration::from_secs(120),
    );
    assert!(
        o.status.success(),
        "skein run --tls\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["converged"], true, "{s:#}");
    let run = read_json(&out.join("swarm.json"));
    assert!(run["connect"][0].as_str().unwrap().starts_with("tls/"), "{run:#}");
    assert!(out.join("secrets/agent-3.crt").is_file() && out.join("secrets/ca.pem").is_file());
    // The observer connected too (its own certificate) and recorded the mission.
    assert!(std::fs::metadata(out.join("recording.mcap")).is_ok_and(|m| m.len() > 10_000));
}
