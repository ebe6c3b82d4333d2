//! `skein up` as a user drives it from two terminals: the swarm comes up, `skein status`
//! lists it, `skein land` / `skein estop` end it; crashed members are reported and, with
//! `--restart-crashed`, restarted; a process started before its router waits for it.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::{zenoh, BusArgs};
use skein_deploy::acl::{Role, Secrets, USERS_FILE};
use skein_protocol::Keys;
use skein_tests::*;

/// A `skein up` process with its output collected line by line.
struct Up {
    child: KillOnDrop,
    out: Arc<Mutex<Vec<String>>>,
    err: Arc<Mutex<Vec<String>>>,
}

impl Up {
    fn start(args: &[&str], runtime_dir: &Path) -> Up {
        let mut child = Command::new(bin("skein"))
            .arg("up")
            .args(args)
            .env("SKEIN_RUNTIME_DIR", runtime_dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out: Arc<Mutex<Vec<String>>> = Arc::default();
        let err: Arc<Mutex<Vec<String>>> = Arc::default();
        for (pipe, sink) in [
            (
                Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
                out.clone(),
            ),
            (Box::new(child.stderr.take().unwrap()), err.clone()),
        ] {
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                    sink.lock().unwrap().push(line);
                }
            });
        }
        Up {
            child: KillOnDrop(child),
            out,
            err,
        }
    }

    fn has(lines: &Arc<Mutex<Vec<String>>>, needle: &str) -> bool {
        lines.lock().unwrap().iter().any(|l| l.contains(needle))
    }

    fn wait_out(&self, needle: &str, limit: Duration) {
        assert!(
            wait_until(limit, || Up::has(&self.out, needle)),
            "`skein up` never printed {needle:?}\nstdout:\n{}\nstderr:\n{}",
            self.out.lock().unwrap().join("\n"),
            self.err.lock().unwrap().join("\n")
        );
    }

    fn wait_err(&self, needle: &str, limit: Duration) {
        assert!(
            wait_until(limit, || Up::has(&self.err, needle)),
            "`skein up` never reported {needle:?}\nstderr:\n{}",
            self.err.lock().unwrap().join("\n")
        );
    }

    /// Wait for the launcher to exit; its status.
    fn finish(&mut self, limit: Duration) -> std::process::ExitStatus {
        assert!(
            wait_until(limit, || self.child.0.try_wait().unwrap().is_some()),
            "`skein up` did not exit\nstdout:\n{}",
            self.out.lock().unwrap().join("\n")
        );
        self.child.0.wait().unwrap()
    }
}

/// The demo's pyramid, in real time, without ending early on convergence (so the test
/// decides when the mission ends).
fn scenario(dir: &Path) -> PathBuf {
    let src = root().join("examples/pyramid");
    std::fs::copy(src.join("pyramid.toml"), dir.join("pyramid.toml")).unwrap();
    let text = std::fs::read_to_string(src.join("demo.toml"))
        .unwrap()
        .replace("hold_converged_s = 2.0", "")
        .replace("duration_s = 40.0", "duration_s = 120.0");
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn skein_env(args: &[&str], runtime_dir: &Path) -> std::process::Output {
    run_with_deadline(
        Command::new(bin("skein"))
            .args(args)
            .env("SKEIN_RUNTIME_DIR", runtime_dir),
        Duration::from_secs(30),
    )
}

fn status_json(args: &[&str], runtime_dir: &Path) -> serde_json::Value {
    let mut a = vec!["status", "--json", "--window-s", "2.2"];
    a.extend_from_slice(args);
    let o = skein_env(&a, runtime_dir);
    assert!(
        o.status.success(),
        "skein status failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

fn alive_ids(status: &serde_json::Value) -> Vec<u64> {
    status["agents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["alive"] == true)
        .map(|a| a["id"].as_u64().unwrap())
        .collect()
}

/// `skein up` of [`scenario`] in scratch directory `name` as swarm `swarm`, once its mission
/// started; with its runtime and run directories.
fn started(name: &str, swarm: &str, reshapes: bool) -> (Up, PathBuf, PathBuf) {
    let dir = scratch(name);
    let rtd = dir.join("rt");
    let run = dir.join("run");
    let scen = scenario(&dir);
    if reshapes {
        // Gains for a second formation, for a live reshape (formation 1).
        std::fs::copy(
            root().join("examples/maneuvers/line5.toml"),
            dir.join("line5.toml"),
        )
        .unwrap();
        let text = std::fs::read_to_string(&scen).unwrap() + "\n[steering]\nformations = [\"line5.toml\"]\n";
        std::fs::write(&scen, text).unwrap();
    }
    let up = Up::start(
        &[
            scen.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--swarm",
            swarm,
        ],
        &rtd,
    );
    up.wait_out("mission started", Duration::from_secs(60));
    (up, rtd, run)
}

#[test]
fn up_then_status_then_land() {
    let _g = heavy();
    let (mut up, rtd, run) = started("up-land", "upl", false);

    // No arguments: `skein status` finds the swarm `skein up` started.
    let s = status_json(&[], &rtd);
    assert_eq!(s["swarm"], "upl");
    assert_eq!(alive_ids(&s), vec![0, 1, 2, 3, 4], "{s:#}");
    for a in s["agents"].as_array().unwrap() {
        let rate = a["rate_hz"].as_f64().unwrap_or(0.0);
        // Real time at 50 Hz: every measurement is answered (loose bounds: 2 busy cores).
        assert!((25.0..=60.0).contains(&rate), "agent rate {rate} Hz: {a:#}");
        assert!(a["status_age_s"].as_f64().unwrap() < 2.0, "{a:#}");
        let st = &a["status"];
        for k in ["dropped_malformed", "dropped_version", "dropped_invalid"] {
            assert_eq!(st[k], 0, "{k}: {a:#}");
        }
    }
    assert!(
        ["take-off", "formation"].contains(&s["world"]["phase"].as_str().unwrap()),
        "{s:#}"
    );
    let table = skein_env(&["status", "--window-s", "1.2"], &rtd);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("5 of 5 agents alive"), "{text}");

    let o = skein_env(&["land"], &rtd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("acknowledged"));
    assert!(up.finish(Duration::from_secs(30)).success());
    let sum = read_json(&run.join("summary.json"));
    assert_eq!(sum["end_reason"], "operator-land", "{sum:#}");
    for p in sum["landed_positions"].as_array().unwrap() {
        assert_eq!(p[2].as_f64().unwrap(), 0.0, "every vehicle landed");
    }
    // The swarm is gone, and the commands say so.
    let o = skein_env(&["status"], &rtd);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no running swarm"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Pids of running processes whose arguments include all of `needles`.
fn pids_with(needles: &[&str]) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if needles.iter().all(|n| args.iter().any(|a| a.contains(n))) {
            out.push(pid);
        }
    }
    out
}

fn kill9(pid: u32) {
    // SAFETY: kill(2) on a pid this test found among its own swarm's processes.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGKILL) }, 0);
}

#[test]
fn crashed_agent_and_router_are_restarted_then_estop() {
    let _g = heavy();
    let dir = scratch("up-restart");
    let rtd = dir.join("rt");
    let run = dir.join("run");
    let rs = run.to_str().unwrap();
    let scen = scenario(&dir);
    let mut up = Up::start(
        &[
            scen.to_str().unwrap(),
            "--out",
            rs,
            "--swarm",
            "upr",
            "--restart-crashed",
            "--quiet",
        ],
        &rtd,
    );
    up.wait_out("mission started", Duration::from_secs(60));

    // Each agent runs with its own settings file, `agents/agent-<i>.json`.
    let agent2 = pids_with(&["skein-agent", rs, "--config"])
        .into_iter()
        .filter(|p| {
            let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap();
            String::from_utf8_lossy(&cmd).contains("agent-2.json\u{0}")
        })
        .collect::<Vec<_>>();
    assert_eq!(agent2.len(), 1, "one agent 2 process");
    kill9(agent2[0]);
    up.wait_err("agent 2 exited early", Duration::from_secs(5));
    up.wait_err("restarted the agent 2", Duration::from_secs(5));
    assert!(
        wait_until(Duration::from_secs(20), || alive_ids(&status_json(
            &["--run", rs],
            &rtd
        )) == vec![0, 1, 2, 3, 4]),
        "agent 2 is back"
    );

    let router = pids_with(&["skein-router", rs]);
    assert_eq!(router.len(), 1, "one router process");
    kill9(router[0]);
    up.wait_err("the router exited", Duration::from_secs(5));
    up.wait_err("restarted the router", Duration::from_secs(5));
    // Every client reconnects to the new router by itself (nothing else was restarted).
    assert!(
        wait_until(Duration::from_secs(20), || alive_ids(&status_json(
            &["--run", rs],
            &rtd
        )) == vec![0, 1, 2, 3, 4]),
        "all agents back after the router restart"
    );

    let o = skein_env(&["estop", "--run", rs], &rtd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(up.finish(Duration::from_secs(30)).success());
    let sum = read_json(&run.join("summary.json"));
    assert_eq!(sum["end_reason"], "emergency-stop", "{sum:#}");
    let log = std::fs::read_to_string(run.join("agent-2.log")).unwrap();
    assert_eq!(log.matches("agent up").count(), 2, "agent 2 ran twice, one log");
}

#[test]
fn a_process_started_before_its_router_waits_for_it() {
    let dir = scratch("router-late");
    let swarm = "late";
    let keys = Keys::new(swarm).unwrap();
    let secrets = Secrets::generate(5);
    let sdir = dir.join("secrets");
    secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
    std::fs::copy(root().join("examples/pyramid/pyramid.toml"), dir.join("pyr.toml")).unwrap();
    let gains = dir.join("gains.json");
    let o = skein(
        &[
            "design",
            dir.join("pyr.toml").to_str().unwrap(),
            "--out",
            gains.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success());

    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let c = secrets.credentials(Role::Agent(1));
    let args = strings(&[
        "--id",
        "1",
        "--gains",
        gains.to_str().unwrap(),
        "--connect",
        &ep,
        "--swarm",
        swarm,
    ]);
    let envs = login_env(c);
    let mut agent = spawn_logged(&bin("skein-agent"), &args, &envs, &dir.join("agent.log"));
    // No router yet: the agent keeps trying instead of giving up.
    assert!(
        !wait_until(Duration::from_secs(2), || agent.0.try_wait().unwrap().is_some()),
        "the agent gave up without a router: {}",
        std::fs::read_to_string(dir.join("agent.log")).unwrap()
    );
    let _router = spawn_router(&ep, &sdir, &dir.join("router.log"));

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut b = BusArgs::local(&ep, swarm);
    b.credentials = Some(secrets.credentials(Role::Observer));
    let obs = rt.block_on(b.open()).unwrap();
    let alive = || {
        rt.block_on(async {
            let replies = obs.liveliness().get(keys.alive(1)).await.unwrap();
            let mut n = 0;
            while let Ok(r) = replies.recv_async().await {
                n += r.result().is_ok() as usize;
            }
            n > 0
        })
    };
    assert!(
        wait_until(Duration::from_secs(15), alive),
        "the agent joined once the router came up: {}",
        std::fs::read_to_string(dir.join("agent.log")).unwrap()
    );
    let _ = zenoh::Wait::wait(obs.close());
}

/// The world row of `skein status --json`.
fn world_row(rtd: &Path) -> serde_json::Value {
    let o = skein_env(&["status", "--json", "--window-s", "0.5"], rtd);
    assert!(
        o.status.success(),
        "skein status failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["world"].clone()
}

fn centroid(w: &serde_json::Value) -> [f64; 3] {
    let c = w["centroid"].as_array().unwrap();
    [0, 1, 2].map(|k| c[k].as_f64().unwrap())
}

#[test]
fn live_maneuvers_reshape_and_move_the_formation_and_bad_ones_are_refused() {
    let _g = heavy();
    let (mut up, rtd, run) = started("up-live", "upm", true);
    let converged = |w: &serde_json::Value| {
        w["phase"] == "formation" && w["formation_error"].as_f64().is_some_and(|e| e < 0.01)
    };
    assert!(
        wait_until(Duration::from_secs(90), || converged(&world_row(&rtd))),
        "the pyramid never converged: {:#}",
        world_row(&rtd)
    );
    let before = world_row(&rtd);
    assert_eq!(before["maneuvers_started"], 0, "{before:#}");

    // Refused before sending: the same checks the receivers make.
    let o = skein_env(&["scale", "--factor", "0"], &rtd);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("factor 0 is not in [0.1, 10]"));
    // Refused by the world: this mission has formations 0 and 1 only.
    let o = skein_env(&["reshape", "--to", "7"], &rtd);
    assert!(!o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("the world refused the reshape"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // Reshape to the line, live: every agent switches to its pre-designed gains for it.
    let o = skein_env(&["reshape", "--to", "1"], &rtd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut lined = serde_json::Value::Null;
    assert!(
        wait_until(Duration::from_secs(90), || {
            lined = world_row(&rtd);
            lined["maneuvers_done"] == 1 && converged(&lined)
        }),
        "the reshape never settled: {lined:#}"
    );
    let before = lined;

    // Move it 1 m along x, live: the world takes it in, the formation follows, and holds.
    let o = skein_env(&["move", "--by", "1,0,0", "--speed", "0.3"], &rtd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("took it in"));
    let mut after = serde_json::Value::Null;
    assert!(
        wait_until(Duration::from_secs(60), || {
            after = world_row(&rtd);
            after["maneuvers_done"] == 2 && converged(&after)
        }),
        "the move never finished: {after:#}"
    );
    let (b, a) = (centroid(&before), centroid(&after));
    let moved = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    assert!(
        (moved[0] - 1.0).abs() < 0.1 && moved[1].abs() < 0.1 && moved[2].abs() < 0.1,
        "moved by {moved:?}"
    );

    let o = skein_env(&["land"], &rtd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(up.finish(Duration::from_secs(30)).success());
    let sum = read_json(&run.join("summary.json"));
    let m = sum["maneuvers"].as_array().unwrap();
    assert_eq!(m.len(), 2, "only the accepted maneuvers ran: {sum:#}");
    assert_eq!(
        (&m[0]["kind"], &m[1]["kind"]),
        (&"reshape".into(), &"translate".into())
    );
    for done in m {
        assert!(done["settle_s"].as_f64().is_some(), "{sum:#}");
    }
    assert!(
        m[1]["path_p99"].as_f64().unwrap() < 0.1,
        "followed the path: {sum:#}"
    );
    assert_eq!(sum["collisions"], 0);
}
