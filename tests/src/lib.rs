//! Helpers for Skein's process-level tests: build the real binaries once, run them with
//! deadlines, and talk to them over a real Zenoh router on loopback.

pub mod mocap_watch;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, Once};
use std::time::{Duration, Instant};

static BUILD: Once = Once::new();
static HEAVY: Mutex<()> = Mutex::new(());

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Where cargo puts this workspace's builds (`CARGO_TARGET_DIR`, or `target/`).
pub fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target"))
}

/// A `cargo` command for a build from inside a test: without the variables cargo set for
/// this test binary (its package name, manifest directory, ...). Build scripts such as
/// ring's rerun when they change, so an inner build that inherited them would rebuild
/// zenoh's TLS stack, and the next outer `cargo test` would rebuild it back, minutes each on
/// 2 cores.
pub fn cargo() -> Command {
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy();
        let set_for_test = k.starts_with("CARGO_PKG_")
            || k.starts_with("CARGO_BIN_")
            || [
                "CARGO_MANIFEST_DIR",
                "CARGO_MANIFEST_PATH",
                "CARGO_CRATE_NAME",
                "CARGO_PRIMARY_PACKAGE",
                "CARGO_TARGET_TMPDIR",
                "CARGO_RUSTC_CURRENT_DIR",
                "OUT_DIR",
            ]
            .contains(&k.as_ref());
        if set_for_test {
            build.env_remove(k.as_ref());
        }
    }
    build
}

/// Build every Skein binary (release, the project's one profile) once per test process.
pub fn build_binaries() {
    BUILD.call_once(|| {
        let st = cargo()
            .current_dir(root())
            // The whole workspace's binaries: the same package set as `cargo test
            // --workspace`, so cargo resolves the same features and reuses what that build
            // made, instead of building zenoh a second time for a subset.
            .args(["build", "--release", "--workspace", "--bins"])
            .status()
            .expect("run cargo build");
        assert!(st.success(), "building the Skein binaries failed");
    });
}

pub fn bin(name: &str) -> PathBuf {
    build_binaries();
    target_dir().join("release").join(name)
}

/// Closed-loop missions use both cores; run them one at a time so lock-step deadlines are
/// never hit because two missions share the CPU.
pub fn heavy() -> MutexGuard<'static, ()> {
    HEAVY.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh, empty directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = target_dir()
        .join("test-runs")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `skein ARGS` to completion, killing it after `limit`.
pub fn skein(args: &[&str], limit: Duration) -> Output {
    run_with_deadline(Command::new(bin("skein")).args(args), limit)
}

/// `skein ARGS`, which must succeed (its output shown if not).
pub fn skein_ok(args: &[&str], limit: Duration) -> Output {
    let o = skein(args, limit);
    assert!(
        o.status.success(),
        "skein {args:?} failed ({:?})\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Fly `scenario` twice with `skein run`: as real processes into `dir/processes` (with
/// `--no-record` and `process_args`), then in this one process into `dir/in-process`
/// with the gains the first run designed. Both summaries, once the process run is known to
/// have met every step deadline (otherwise it did not run the lock-step protocol to the
/// end, and nothing can be compared).
pub fn fly_both_ways(
    scenario: &Path,
    dir: &Path,
    process_args: &[&str],
    limit: Duration,
) -> (serde_json::Value, serde_json::Value) {
    let (procs, inproc) = (dir.join("processes"), dir.join("in-process"));
    let s = scenario.to_str().unwrap();
    let mut args = vec!["run", s, "--out", procs.to_str().unwrap(), "--no-record"];
    args.extend_from_slice(process_args);
    skein_ok(&args, limit);
    let gains = procs.join("gains.json");
    skein_ok(
        &[
            "run",
            s,
            "--out",
            inproc.to_str().unwrap(),
            "--gains",
            gains.to_str().unwrap(),
            "--in-process",
        ],
        limit,
    );
    let a = read_json(&procs.join("summary.json"));
    let b = read_json(&inproc.join("summary.json"));
    assert_eq!(
        a["late_steps"], 0,
        "the process run hit a step deadline, so it did not run the protocol to the end: {a:#}"
    );
    (a, b)
}

pub fn run_with_deadline(cmd: &mut Command, limit: Duration) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // Both pipes are drained while the child runs: a child that writes more than a pipe
    // holds (64 kB) would otherwise block on it, and never exit.
    let drain = |r: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut buf);
            }
            buf
        })
    };
    let out = drain(
        child
            .stdout
            .take()
            .map(|r| Box::new(r) as Box<dyn std::io::Read + Send>),
    );
    let err = drain(
        child
            .stderr
            .take()
            .map(|r| Box::new(r) as Box<dyn std::io::Read + Send>),
    );
    let deadline = Instant::now() + limit;
    let status = loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "command did not finish within {limit:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&out.join().unwrap_or_default()),
                String::from_utf8_lossy(&err.join().unwrap_or_default())
            );
        }
        // Polled every millisecond: the exit time is part of what benches measure (a
        // 20 ms poll added 0-20 ms to every in-process mission of ~0.15 s).
        std::thread::sleep(Duration::from_millis(1));
    };
    Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    }
}

/// Poll `cond` until it holds or `limit` passes.
pub fn wait_until(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The square pyramid's desired points.
pub const PYRAMID: [[f64; 3]; 5] = [
    [-0.5, 0.0, 0.0],
    [-0.5, -1.0, 0.0],
    [0.5, -1.0, 0.0],
    [0.5, 0.0, 0.0],
    [0.0, -0.5, 1.0],
];

pub fn read_json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("read {}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

/// A child process killed (SIGKILL) and reaped when the guard drops, so a failing test
/// leaves nothing running.
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start `program ARGS` with `envs`, stdout and stderr to `log`.
/// `skein-router` listening on `endpoint`, with the ACL and logins written to `secrets`
/// (`skein_deploy::acl::Secrets::write`), logging to `log`.
pub fn spawn_router(endpoint: &str, secrets: &Path, log: &Path) -> KillOnDrop {
    let args = strings(&[
        "--listen",
        endpoint,
        "--config",
        secrets.join(skein_deploy::acl::ROUTER_FILE).to_str().unwrap(),
        "--users",
        secrets.join(skein_deploy::acl::USERS_FILE).to_str().unwrap(),
    ]);
    spawn_logged(&bin("skein-router"), &args, &[], log)
}

/// Panic with the reason unless python3 can import `modules` (comma-separated), which the
/// independent oracles of the tests need; `pip` names what to install, as scripts/test
/// does. A check that passed because its oracle is missing would prove nothing.
pub fn require_python(modules: &str, pip: &str) {
    let probe = Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .unwrap_or_else(|e| panic!("python3 cannot be run ({e}); scripts/test and CI install it"));
    assert!(
        probe.status.success(),
        "python3 lacks {modules} (pip install {pip}, as scripts/test does): {}",
        String::from_utf8_lossy(&probe.stderr)
    );
}

/// Owned copies of command-line arguments.
pub fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// The environment that gives a process a login (`skein-bus` reads it).
pub fn login_env(c: skein_bus::Credentials) -> Vec<(String, String)> {
    vec![
        (skein_bus::ENV_USER.to_owned(), c.user),
        (skein_bus::ENV_PASSWORD.to_owned(), c.password),
    ]
}

pub fn spawn_logged(program: &Path, args: &[String], envs: &[(String, String)], log: &Path) -> KillOnDrop {
    let out = std::fs::File::create(log).unwrap_or_else(|e| panic!("create {}: {e}", log.display()));
    let err = out.try_clone().unwrap();
    let child = Command::new(program)
        .args(args)
        .envs(envs.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {}: {e}", program.display()));
    KillOnDrop(child)
}

/// Gains for the paper's square pyramid (complete graph), designed by the real
/// `skein design` into `dir/gains.json` (its formation goes to `dir/pyr.toml`).
pub fn pyramid_gains(dir: &Path) -> PathBuf {
    let f = dir.join("pyr.toml");
    std::fs::write(
        &f,
        "name='pyr'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
    )
    .unwrap();
    let g = dir.join("gains.json");
    let o = skein(
        &["design", f.to_str().unwrap(), "--out", g.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    g
}

/// A Zenoh router in this test process, listening on a free loopback port (no access
/// control), on a one-thread runtime: the runtime, the endpoint for clients to connect
/// to, and the router's own session (for the test's subscribers and publishers).
pub fn loopback_router() -> (tokio::runtime::Runtime, String, zenoh::Session) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = rt
        .block_on(skein_bus::open_router(std::slice::from_ref(&endpoint), None))
        .unwrap();
    (rt, endpoint, router)
}
