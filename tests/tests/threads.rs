//! Zenoh's thread layout in Skein processes (`skein_bus::zenoh_threads`): a client runs
//! every zenoh task on one worker thread, a router keeps a sending thread of its own, a
//! layout inherited from a Skein parent (the launcher) is replaced by the process's own,
//! and a user's `ZENOH_RUNTIME` wins. Real processes, a real router, and a real round trip
//! through each client before its threads are read, so every runtime it needs has started.

use std::time::{Duration, Instant};

use skein_bus::zenoh;
use skein_bus::{zenoh_threads, Threads, ZENOH_RUNTIME_ENV};
use skein_tests::*;
use zenoh::Wait;

/// Thread names of a live process (`/proc/PID/task/*/comm`).
fn thread_names(pid: u32) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap_or_else(|e| panic!("process {pid} is gone: {e}"))
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
        .map(|s| s.trim().to_owned())
        .collect();
    names.sort();
    names
}

fn has(names: &[String], prefix: &str) -> bool {
    names.iter().any(|n| n.starts_with(prefix))
}

#[test]
fn clients_run_zenoh_on_one_thread_and_a_users_layout_wins() {
    let dir = scratch("threads");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    // A bare router (no ACL): only the thread layout is under test.
    let router = spawn_logged(
        &bin("skein-router"),
        &strings(&["--listen", &endpoint]),
        &[],
        &dir.join("router.log"),
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut bus = skein_bus::BusArgs::local(&endpoint, "threads");
    bus.connect_timeout_s = 20.0;
    let session = rt.block_on(bus.open()).expect("open a session to the router");

    // (case, ZENOH_RUNTIME for the child: None = unset)
    let router_layout = zenoh_threads(Threads::Router).to_owned();
    let users_layout = "(rx: (worker_threads: 2))".to_owned();
    let cases = [
        ("unset", None),
        ("inherited-router-layout", Some(router_layout)),
        ("users-layout", Some(users_layout)),
    ];
    let mut seen = Vec::new();
    for (case, layout) in &cases {
        let ping = format!("threads/{case}/ping");
        let pong = format!("threads/{case}/pong");
        let mut cmd = std::process::Command::new(bin("skein-echo"));
        cmd.args(["--connect", &endpoint, "echo", "--sub", &ping, "--pub", &pong])
            .stdin(std::process::Stdio::null())
            .stdout(std::fs::File::create(dir.join(format!("{case}.log"))).unwrap())
            .stderr(std::process::Stdio::inherit());
        match layout {
            Some(v) => cmd.env(ZENOH_RUNTIME_ENV, v),
            None => cmd.env_remove(ZENOH_RUNTIME_ENV),
        };
        let echo = KillOnDrop(cmd.spawn().expect("spawn skein-echo"));
        let (tx, rx) = std::sync::mpsc::channel();
        let _sub = session
            .declare_subscriber(pong.as_str())
            .callback(move |_| {
                let _ = tx.send(());
            })
            .wait()
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            session.put(ping.as_str(), vec![1u8]).wait().unwrap();
            if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "{case}: no echo within 20 s (log in {})",
                dir.display()
            );
        }
        seen.push((case.to_string(), thread_names(echo.0.id())));
    }
    let router_threads = thread_names(router.0.id());
    let report = format!("client threads: {seen:?}\nrouter threads: {router_threads:?}");

    for (case, names) in &seen[..2] {
        assert!(has(names, "app-"), "{case}: no zenoh app thread\n{report}");
        for other in ["rx-", "tx-", "net-", "acc-"] {
            assert!(
                !has(names, other),
                "{case}: a client has a zenoh {other} thread\n{report}"
            );
        }
    }
    let users = &seen[2].1;
    assert!(
        has(users, "rx-0") && has(users, "rx-1") && has(users, "tx-"),
        "the user's ZENOH_RUNTIME (two rx workers, zenoh's default tx) was not used\n{report}"
    );
    assert!(
        has(&router_threads, "tx-") && !has(&router_threads, "rx-"),
        "the router should send on a thread of its own and receive on app\n{report}"
    );
}
