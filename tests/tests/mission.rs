//! Whole missions as separate processes: `skein run` starts a router, the world and one
//! agent process per vehicle, in lock-step.

use std::time::Duration;

use skein_tests::*;

fn run(scenario: &std::path::Path, out: &std::path::Path) -> serde_json::Value {
    let o = skein(
        &["run", scenario.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Duration::from_secs(240),
    );
    assert!(
        o.status.success(),
        "skein run failed\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    read_json(&out.join("summary.json"))
}

fn assert_clean_convergence(s: &serde_json::Value) {
    assert_eq!(s["agents"], 5);
    assert_eq!(s["converged"], true, "{s:#}");
    assert!(s["formation_error"].as_f64().unwrap() < 0.01, "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["ground_contacts"], 0, "{s:#}");
    assert_eq!(
        s["late_steps"], 0,
        "lock-step never had to give up on an agent: {s:#}"
    );
}

#[test]
fn pyramid_converges_and_lockstep_is_deterministic() {
    let _g = heavy();
    let scenario = root().join("examples/pyramid/lockstep.toml");
    let a = scratch("pyramid-a");
    let b = scratch("pyramid-b");
    let sa = run(&scenario, &a);
    assert_clean_convergence(&sa);
    // One log per process: proof that the agents ran as their own processes.
    for i in 0..5 {
        assert!(a.join(format!("agent-{i}.log")).is_file());
    }
    let sb = run(&scenario, &b);
    assert_eq!(
        sa["final_positions"], sb["final_positions"],
        "same seed, same result, bit for bit"
    );
    assert_eq!(sa["steps"], sb["steps"]);
}

#[test]
fn sparse_pyramid_converges() {
    let _g = heavy();
    let dir = scratch("pyramid-sparse");
    std::fs::copy(
        root().join("examples/pyramid/pyramid-sparse.toml"),
        dir.join("pyramid-sparse.toml"),
    )
    .unwrap();
    let text = std::fs::read_to_string(root().join("examples/pyramid/lockstep.toml"))
        .unwrap()
        .replace("pyramid.toml", "pyramid-sparse.toml")
        .replace("duration_s = 30.0", "duration_s = 40.0");
    std::fs::write(dir.join("scenario.toml"), text).unwrap();
    let s = run(&dir.join("scenario.toml"), &dir.join("out"));
    assert_clean_convergence(&s);
    let gains = read_json(&dir.join("out/gains.json"));
    let lambda = gains["lambda_min"].as_f64().unwrap();
    assert!(
        (lambda - 0.8653846).abs() < 1e-5,
        "designed for the sparse graph: lambda {lambda}"
    );
}

/// `skein run --transport unix`: every process reaches the router over a Unix socket in
/// the run directory, or, when that path is too long for a socket (108 bytes), over a
/// short one elsewhere that is removed afterwards. Lock-step gives the same result bit
/// for bit as over TCP.
#[test]
fn lockstep_over_a_unix_socket_matches_tcp_bit_for_bit() {
    let _g = heavy();
    let scenario = root().join("examples/pyramid/lockstep.toml");
    let dir = scratch("pyramid-unix");
    let fly = |out: &std::path::Path, transport: &str| -> serde_json::Value {
        let o = skein(
            &[
                "run",
                scenario.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--transport",
                transport,
            ],
            Duration::from_secs(240),
        );
        assert!(
            o.status.success(),
            "skein run --transport {transport} failed\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        read_json(&out.join("summary.json"))
    };
    let connect = |out: &std::path::Path| -> String {
        read_json(&out.join("swarm.json"))["connect"][0]
            .as_str()
            .unwrap()
            .to_owned()
    };
    let tcp = dir.join("tcp");
    let st = fly(&tcp, "tcp");
    assert_clean_convergence(&st);
    assert!(connect(&tcp).starts_with("tcp/127.0.0.1:"), "{}", connect(&tcp));

    let unix = dir.join("unix");
    let su = fly(&unix, "unix");
    assert_clean_convergence(&su);
    let sock = std::path::absolute(unix.join("router.sock")).unwrap();
    assert_eq!(connect(&unix), format!("unixsock-stream/{}", sock.display()));

    // A run directory whose socket path would not fit in sun_path.
    let long = dir.join("d".repeat(110));
    let sl = fly(&long, "unix");
    assert_clean_convergence(&sl);
    let ep = connect(&long);
    let path = ep
        .strip_prefix("unixsock-stream/")
        .unwrap_or_else(|| panic!("a unix endpoint: {ep}"));
    assert!(path.len() <= 107, "{path}");
    assert!(!std::path::Path::new(path).starts_with(&long), "{path}");
    assert!(
        !std::path::Path::new(path).exists(),
        "the fallback socket {path} is removed after the mission"
    );

    for s in [&su, &sl] {
        assert_eq!(
            st["final_positions"], s["final_positions"],
            "same result over both links"
        );
        assert_eq!(st["steps"], s["steps"]);
    }
}
