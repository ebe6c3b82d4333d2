//! One swarm over two "hosts", each with its own router (`skein_deploy::mesh`): the hub's
//! router carries the world and agents 0-2, a spoke router carries agents 3 and 4 and
//! connects to the hub with the mesh login. Both routers enforce the swarm's default-deny
//! ACL on their own clients.
//!
//! Checked: the pyramid flies to convergence in lock-step with its agents split across the
//! routers (bit for bit what the same scenario gives on one router, run by `skein run`);
//! and, while it flies, agent 3's login at the spoke can neither command vehicle 0 (on the
//! hub) nor vehicle 4 (on its own router), nor read agent 0's or agent 4's measurements,
//! while its own commands cross the mesh to the world.
//!
//! The two hosts are two routers on loopback here, each on its own port: what differs from
//! two machines is the network, not the routing or the ACL.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use skein_bus::zenoh;
use skein_deploy::acl::{Role, Secrets, ROUTER_FILE, USERS_FILE};
use skein_deploy::mesh;
use skein_protocol::{decode, encode, CmdVel, Keys, Measurement, Sensing};
use skein_tests::*;
use zenoh::Wait;

const HUB_ZID: &str = "a1a1a1a1a1a1a1a1";
const SPOKE_ZID: &str = "b2b2b2b2b2b2b2b2";
const FORGED_SEQ: u64 = 777_777_777;

#[test]
fn a_swarm_split_over_two_meshed_routers_converges_and_the_acl_holds_across_the_mesh() {
    let _g = heavy();
    let swarm = "mesh";
    let dir = scratch("mesh");
    let keys = Keys::new(swarm).unwrap();
    let sdir = std::path::absolute(dir.join("secrets")).unwrap();
    let secrets = Secrets::generate(5);
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
    let hub_ep = format!("tcp/127.0.0.1:{}", free_port());
    let spoke_ep = format!("tcp/127.0.0.1:{}", free_port());
    let (hub_file, spoke_file) = mesh_configs(&sdir, &keys, &hub_ep);
    let _hub = spawn_in(
        None,
        "skein-router",
        &["--listen", &hub_ep, "--config", hub_file.to_str().unwrap()],
        &[],
        &dir.join("router-hub.log"),
    );
    let _spoke = spawn_in(
        None,
        "skein-router",
        &["--listen", &spoke_ep, "--config", spoke_file.to_str().unwrap()],
        &[],
        &dir.join("router-spoke.log"),
    );

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let open = |ep: &str, role: Role| {
        let mut b = skein_bus::BusArgs::local(ep, swarm);
        b.credentials = Some(secrets.credentials(role));
        b.connect_timeout_s = 20.0;
        rt.block_on(b.open())
            .unwrap_or_else(|e| panic!("{role} connects to {ep}: {e}"))
    };

    // The world's view at the hub: every command that reaches the world side.
    let tap = open(&hub_ep, Role::World);
    let (own3, forged) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let (o, f) = (own3.clone(), forged.clone());
    let _tap = tap
        .declare_subscriber(keys.cmd_vel_all())
        .callback(move |s| {
            if let Ok(c) = decode::<CmdVel>(&s.payload().to_bytes()) {
                if c.seq == FORGED_SEQ {
                    f.fetch_add(1, Ordering::SeqCst);
                } else if c.agent == 3 {
                    o.fetch_add(1, Ordering::SeqCst);
                }
            }
        })
        .wait()
        .unwrap();
    // Agent 3's login at the spoke, compromised: it listens to others' measurements and
    // forges commands and measurements for vehicles on both routers.
    let attacker = open(&spoke_ep, Role::Agent(3));
    let spy = open(&spoke_ep, Role::Agent(3));
    let eavesdropped = Arc::new(AtomicU64::new(0));
    let mut spies = Vec::new();
    for ke in [keys.sensing(0), keys.sensing(4), format!("{}/**", keys.prefix())] {
        let e = eavesdropped.clone();
        spies.push(
            spy.declare_subscriber(ke)
                .callback(move |s| {
                    // Its own key is the one thing it may hear.
                    if let Ok(m) = decode::<Sensing>(&s.payload().to_bytes()) {
                        if m.agent != 3 {
                            e.fetch_add(1, Ordering::SeqCst);
                        }
                    } else {
                        e.fetch_add(1, Ordering::SeqCst);
                    }
                })
                .wait()
                .unwrap(),
        );
    }

    // The mission: world and agents 0-2 at the hub, agents 3-4 at the spoke.
    let (gains, scenario) = mission_files(&dir);
    let mut procs = spawn_mission(
        &dir,
        swarm,
        &secrets,
        &gains,
        &scenario,
        (None, &hub_ep),
        (None, &spoke_ep),
    );
    let world = &mut procs[0];

    let forged_cmd = |agent| {
        encode(&CmdVel {
            agent,
            seq: FORGED_SEQ,
            stamp_ns: 0,
            vel: [0.5, 0.0, 0.0],
            flags: 0,
        })
    };
    let forged_sensing = |agent| {
        encode(&Sensing {
            directive: Default::default(),
            agent,
            seq: FORGED_SEQ,
            stamp_ns: 0,
            neighbors: vec![Measurement {
                id: 1,
                rel: [5.0, 0.0, 0.0],
            }],
        })
    };
    let t0 = Instant::now();
    let mut rounds = 0u64;
    while world.0.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(120) {
        rt.block_on(async {
            for v in [0u32, 4] {
                attacker.put(keys.cmd_vel(v), forged_cmd(v)).await.unwrap();
                attacker.put(keys.sensing(v), forged_sensing(v)).await.unwrap();
            }
            attacker
                .put(format!("{}/agent/*/cmd_vel", keys.prefix()), forged_cmd(0))
                .await
                .unwrap();
        });
        rounds += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let st = world.0.wait().unwrap();
    assert!(
        st.success(),
        "world: {}",
        std::fs::read_to_string(dir.join("world.log")).unwrap()
    );
    let split = read_json(&dir.join("summary.json"));
    assert_eq!(split["converged"], true, "{split:#}");
    assert_eq!(split["late_steps"], 0, "{split:#}");
    assert_eq!(split["collisions"], 0);
    assert!(rounds > 20, "the attack ran ({rounds} rounds)");
    assert!(
        own3.load(Ordering::SeqCst) > 50,
        "agent 3's own commands crossed the mesh to the world"
    );
    assert_eq!(
        forged.load(Ordering::SeqCst),
        0,
        "no forged command reached the world side"
    );
    assert_eq!(
        eavesdropped.load(Ordering::SeqCst),
        0,
        "agent 3 heard nothing but its own key"
    );
    drop(procs);
    assert_eq!(
        split["final_positions"],
        one_router(&dir, &scenario, &gains)["final_positions"],
        "meshed as on one router"
    );
}

/// The same, with the two hosts as two network namespaces joined by a veth pair (each
/// router listens on its namespace's address; the spoke reaches the hub across the link).
/// Needs root and iproute2; otherwise it says SKIPPED and passes nothing off as tested.
#[test]
fn a_swarm_split_over_two_network_namespaces_converges() {
    let Some(net) = Netns::create() else {
        eprintln!("SKIPPED: network namespaces need root and iproute2 (ip netns) here");
        return;
    };
    let _g = heavy();
    let swarm = "meshns";
    let dir = scratch("mesh-netns");
    let keys = Keys::new(swarm).unwrap();
    let sdir = std::path::absolute(dir.join("secrets")).unwrap();
    let secrets = Secrets::generate(5);
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
    let hub_ep = format!("tcp/{}:7447", Netns::HUB_IP);
    let spoke_ep = format!("tcp/{}:7447", Netns::SPOKE_IP);
    let (hub_file, spoke_file) = mesh_configs(&sdir, &keys, &hub_ep);
    let _hub = spawn_in(
        Some(&net.hub),
        "skein-router",
        &["--listen", &hub_ep, "--config", hub_file.to_str().unwrap()],
        &[],
        &dir.join("router-hub.log"),
    );
    let _spoke = spawn_in(
        Some(&net.spoke),
        "skein-router",
        &["--listen", &spoke_ep, "--config", spoke_file.to_str().unwrap()],
        &[],
        &dir.join("router-spoke.log"),
    );
    let (gains, scenario) = mission_files(&dir);
    let mut procs = spawn_mission(
        &dir,
        swarm,
        &secrets,
        &gains,
        &scenario,
        (Some(&net.hub), &hub_ep),
        (Some(&net.spoke), &spoke_ep),
    );
    let ok = wait_until(Duration::from_secs(120), || {
        procs[0].0.try_wait().unwrap().is_some()
    });
    assert!(ok, "the world did not finish; logs in {}", dir.display());
    assert!(
        procs[0].0.wait().unwrap().success(),
        "world: {}",
        std::fs::read_to_string(dir.join("world.log")).unwrap()
    );
    let split = read_json(&dir.join("summary.json"));
    assert_eq!(split["converged"], true, "{split:#}");
    assert_eq!(split["late_steps"], 0, "{split:#}");
    drop(procs);
    assert_eq!(
        split["final_positions"],
        one_router(&dir, &scenario, &gains)["final_positions"],
        "across namespaces as on one router"
    );
}

/// The hub's and the spoke's router configs (`skein_deploy::mesh`) next to the swarm's
/// secrets: the hub's users file gains the mesh login.
fn mesh_configs(
    sdir: &std::path::Path,
    keys: &Keys,
    hub_ep: &str,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let base: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sdir.join(ROUTER_FILE)).unwrap()).unwrap();
    let mesh_password = "mesh-password-for-this-test-only";
    let hub_users = sdir.join("hub-users.txt");
    let users = std::fs::read_to_string(sdir.join(USERS_FILE)).unwrap();
    std::fs::write(&hub_users, users + &mesh::dictionary_line(mesh_password)).unwrap();
    let mut hub_cfg = mesh::hub(base.clone(), keys, HUB_ZID);
    hub_cfg["transport"]["auth"]["usrpwd"]["dictionary_file"] =
        serde_json::json!(hub_users.display().to_string());
    let hub_file = sdir.join("hub.json5");
    std::fs::write(&hub_file, serde_json::to_string_pretty(&hub_cfg).unwrap()).unwrap();
    let spoke_cfg = mesh::spoke(base, keys, SPOKE_ZID, HUB_ZID, hub_ep, mesh_password);
    let spoke_file = sdir.join("spoke.json5");
    std::fs::write(&spoke_file, serde_json::to_string_pretty(&spoke_cfg).unwrap()).unwrap();
    (hub_file, spoke_file)
}

/// The pyramid's gains and its lock-step scenario in `dir`.
fn mission_files(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let gains = pyramid_gains(dir);
    std::fs::copy(
        root().join("examples/pyramid/pyramid.toml"),
        dir.join("pyramid.toml"),
    )
    .unwrap();
    std::fs::copy(
        root().join("examples/pyramid/lockstep.toml"),
        dir.join("scenario.toml"),
    )
    .unwrap();
    (gains, dir.join("scenario.toml"))
}

/// `program ARGS`, inside network namespace `ns` if given.
fn spawn_in(
    ns: Option<&str>,
    program: &str,
    args: &[&str],
    env: &[(String, String)],
    log: &std::path::Path,
) -> KillOnDrop {
    match ns {
        Some(ns) => {
            let mut a = strings(&["netns", "exec", ns, bin(program).to_str().unwrap()]);
            a.extend(strings(args));
            spawn_logged(std::path::Path::new("ip"), &a, env, log)
        }
        None => spawn_logged(&bin(program), &strings(args), env, log),
    }
}

/// The world and agents 0-2 at the hub, agents 3 and 4 at the spoke; the world first.
fn spawn_mission(
    dir: &std::path::Path,
    swarm: &str,
    secrets: &Secrets,
    gains: &std::path::Path,
    scenario: &std::path::Path,
    (hub_ns, hub_ep): (Option<&str>, &str),
    (spoke_ns, spoke_ep): (Option<&str>, &str),
) -> Vec<KillOnDrop> {
    let mut procs = vec![spawn_in(
        hub_ns,
        "skein-world",
        &[
            "--connect",
            hub_ep,
            "--swarm",
            swarm,
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
        &login_env(secrets.credentials(Role::World)),
        &dir.join("world.log"),
    )];
    for i in 0..5u32 {
        let (ns, ep) = if i < 3 {
            (hub_ns, hub_ep)
        } else {
            (spoke_ns, spoke_ep)
        };
        procs.push(spawn_in(
            ns,
            "skein-agent",
            &[
                "--connect",
                ep,
                "--swarm",
                swarm,
                "--id",
                &i.to_string(),
                "--gains",
                gains.to_str().unwrap(),
            ],
            &login_env(secrets.credentials(Role::Agent(i))),
            &dir.join(format!("agent-{i}.log")),
        ));
    }
    procs
}

/// The same scenario on one router, as `skein run` flies it.
fn one_router(
    dir: &std::path::Path,
    scenario: &std::path::Path,
    gains: &std::path::Path,
) -> serde_json::Value {
    let one = dir.join("one-router");
    let o = skein(
        &[
            "run",
            scenario.to_str().unwrap(),
            "--out",
            one.to_str().unwrap(),
            "--gains",
            gains.to_str().unwrap(),
            "--no-record",
        ],
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    read_json(&one.join("summary.json"))
}

/// Two network namespaces joined by a veth pair, removed on drop.
struct Netns {
    hub: String,
    spoke: String,
}

impl Netns {
    const HUB_IP: &'static str = "10.213.7.1";
    const SPOKE_IP: &'static str = "10.213.7.2";

    fn create() -> Option<Netns> {
        let ip = |args: &[&str]| {
            std::process::Command::new("ip")
                .args(args)
                .output()
                .is_ok_and(|o| o.status.success())
        };
        let id = std::process::id();
        let net = Netns {
            hub: format!("skein-hub-{id}"),
            spoke: format!("skein-spoke-{id}"),
        };
        let (vh, vs) = (format!("skh{id}"), format!("sks{id}"));
        let ok = ip(&["netns", "add", &net.hub])
            && ip(&["netns", "add", &net.spoke])
            && ip(&["link", "add", &vh, "type", "veth", "peer", "name", &vs])
            && ip(&["link", "set", &vh, "netns", &net.hub])
            && ip(&["link", "set", &vs, "netns", &net.spoke])
            && ip(&[
                "-n",
                &net.hub,
                "addr",
                "add",
                &format!("{}/24", Self::HUB_IP),
                "dev",
                &vh,
            ])
            && ip(&[
                "-n",
                &net.spoke,
                "addr",
                "add",
                &format!("{}/24", Self::SPOKE_IP),
                "dev",
                &vs,
            ])
            && ip(&["-n", &net.hub, "link", "set", &vh, "up"])
            && ip(&["-n", &net.spoke, "link", "set", &vs, "up"])
            && ip(&["-n", &net.hub, "link", "set", "lo", "up"])
            && ip(&["-n", &net.spoke, "link", "set", "lo", "up"]);
        if ok {
            Some(net)
        } else {
            drop(net);
            None
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        for ns in [&self.hub, &self.spoke] {
            let _ = std::process::Command::new("ip")
                .args(["netns", "del", ns])
                .output();
        }
    }
}
