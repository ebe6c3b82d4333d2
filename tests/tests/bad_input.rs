//! Bad input never crashes a process: payloads on the world's command keys are dropped and
//! counted (summary `dropped_commands`), and broken files stop `skein-agent`, `skein-world`
//! and `skein run` with one line naming the file and the field.

mod support;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use skein_bus::zenoh;
use skein_protocol::{encode, CmdVel, Keys, Phase};
use skein_tests::*;
use support::*;
use zenoh::Wait;

#[test]
fn world_drops_and_counts_bad_commands_and_flies_on() {
    let _g = heavy();
    let dir = scratch("bad-commands");
    // Lock-step runs the 30 s pyramid in under a second here, less than it takes to open
    // the sessions below; 120 s of flight leaves the payloads several times that margin,
    // and the check after sending says so if a machine is faster still.
    let longer = |t: String| {
        assert!(t.contains("duration_s = 30.0"), "{t}");
        t.replace("duration_s = 30.0", "duration_s = 120.0")
    };
    let scenario = pyramid_scenario(&dir, longer, "");
    let rt = runtime();
    // Without the observer: it subscribes to the command keys too, and the publishers below
    // wait until *the world* listens (matching status), which must not be the observer.
    let m = Mission::start(&scenario, &dir.join("out"), "badcmd", &["--no-record"]);
    let rec = Recorder::new(&rt, &m, "badcmd");
    let keys = Keys::new("badcmd").unwrap();
    let good = CmdVel {
        agent: 1,
        seq: 0,
        stamp_ns: 0,
        vel: [0.1, 0.0, 0.0],
        flags: 0,
    };
    let v = encode(&good);
    let mut other_version = v.clone();
    other_version[0] = 9;
    // (login, key, payload): each sent with the login the router lets publish on that key
    // (agent 9 does not exist: its key is refused by the router's ACL, never seen).
    let payloads: Vec<(&str, String, Vec<u8>)> = vec![
        ("agent-1", keys.cmd_vel(1), b"\xff\xfe\xfd garbage".to_vec()),
        ("agent-1", keys.cmd_vel(1), v[..v.len() / 2].to_vec()),
        ("agent-1", keys.cmd_vel(1), vec![2u8; 100_000]),
        ("agent-1", keys.cmd_vel(1), other_version),
        (
            "agent-1",
            keys.cmd_vel(1),
            encode(&CmdVel {
                vel: [f64::INFINITY, 0.0, 0.0],
                ..good
            }),
        ),
        ("agent-2", keys.cmd_vel(2), encode(&good)),
        ("agent-1", keys.cmd_vel(9), encode(&CmdVel { agent: 9, ..good })),
        ("operator", keys.operator(), b"land now please".to_vec()),
    ];
    // Send once the world flies (its first state heard), so the payloads meet the flight
    // loop, not the wait for agents.
    assert!(
        wait_until(Duration::from_secs(60), || !rec.states.lock().unwrap().is_empty()),
        "the world never published a state"
    );
    let mut sessions = std::collections::BTreeMap::new();
    // Send as soon as the world listens on each key (a lock-step mission is over in a
    // couple of seconds), so every payload arrives while it runs.
    for (user, key, bytes) in payloads {
        let session = sessions
            .entry(user)
            .or_insert_with(|| session_as(&rt, &m, "badcmd", user));
        let p = session.declare_publisher(key).wait().unwrap();
        assert!(
            wait_until(Duration::from_secs(60), || p
                .matching_status()
                .wait()
                .is_ok_and(|m| m.matching())),
            "the world never subscribed"
        );
        p.put(bytes).wait().unwrap();
    }
    // The world must have been heard, and not yet landing: otherwise the payloads may have
    // met a world that was no longer listening, and the counts below would say little.
    let last_phase = rec.states.lock().unwrap().last().map(|w| w.phase);
    assert!(
        last_phase.is_some(),
        "no world state was recorded by the time the last payload went out"
    );
    assert!(
        !matches!(last_phase, Some(Phase::Landing | Phase::Done)),
        "the mission was over before the last payload was sent ({last_phase:?})"
    );
    let s = m.finish(Duration::from_secs(120));
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["collisions"], 0);
    assert_eq!(
        s["end_reason"], "duration",
        "the garbage on the operator key did nothing"
    );
    let d = &s["dropped_commands"];
    assert_eq!(
        (
            &d["malformed"],
            &d["version"],
            &d["invalid"],
            &d["wrong_agent"],
            &d["operator"]
        ),
        (&3.into(), &1.into(), &1.into(), &1.into(), &1.into()),
        "{s:#}"
    );
}

fn run_bin(name: &str, args: &[&str]) -> (i32, String) {
    let o = run_with_deadline(Command::new(bin(name)).args(args), Duration::from_secs(30));
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Exit status 2 and exactly one line that names the file and (if given) the field.
fn assert_one_line(what: &str, (code, err): (i32, String), file: &Path, field: &str) {
    assert_eq!(code, 2, "{what}: exit {code}, stderr {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: {err}");
    assert!(lines[0].contains(&file.display().to_string()), "{what}: {err}");
    assert!(lines[0].contains(field), "{what}: no `{field}` in {err}");
}

#[test]
fn broken_gains_files_stop_the_agent_with_one_line() {
    let dir = scratch("bad-gains");
    let pyr = dir.join("pyr.toml");
    std::fs::copy(root().join("examples/pyramid/pyramid.toml"), &pyr).unwrap();
    let gains = dir.join("gains.json");
    let o = skein(
        &["design", pyr.to_str().unwrap(), "--out", gains.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert!(o.status.success());
    let text = std::fs::read_to_string(&gains).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let variant = |name: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = v.clone();
        f(&mut v);
        let p = dir.join(name);
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
        p
    };
    let wrong_type = variant("wrong-type.json", &|v| {
        v["agents"][0]["neighbors"][0]["a"] = "strong".into()
    });
    let missing = variant("missing.json", &|v| {
        v.as_object_mut().unwrap().remove("k_d");
    });
    let truncated = dir.join("truncated.json");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    let huge = dir.join("huge.json");
    std::fs::write(&huge, text.replacen("\"k_d\": ", "\"k_d\": 1e999, \"x\": ", 1)).unwrap();
    let agent = |g: &Path, id: &str| {
        run_bin(
            "skein-agent",
            &[
                "--id",
                id,
                "--gains",
                g.to_str().unwrap(),
                "--connect",
                "tcp/127.0.0.1:1",
                "--connect-timeout-s",
                "0",
            ],
        )
    };
    assert_one_line(
        "wrong type",
        agent(&wrong_type, "0"),
        &wrong_type,
        "agents[0].neighbors[0].a",
    );
    assert_one_line("missing field", agent(&missing, "0"), &missing, "k_d");
    assert_one_line("agent not in gains", agent(&gains, "7"), &gains, "agents");
    assert_one_line("truncated", agent(&truncated, "0"), &truncated, "");
    assert_one_line("out-of-range number", agent(&huge, "0"), &huge, "");
    let nofile = dir.join("nope.json");
    assert_one_line("missing file", agent(&nofile, "0"), &nofile, "");
    // A broken settings file is refused before anything starts, naming file and field.
    let config = dir.join("agent-0.json");
    for (text, field) in [
        (
            format!(
                r#"{{"id": 0, "gains": {:?}, "avoidance": {{"radius": -1}}}}"#,
                gains
            ),
            "avoidance.radius",
        ),
        (
            format!(r#"{{"id": 0, "gains": {:?}, "max_speed": 0}}"#, gains),
            "max_speed",
        ),
        (
            format!(r#"{{"id": 0, "gains": {:?}, "speed": 1}}"#, gains),
            "speed",
        ),
        ("{\"id\": 0".to_owned(), ""),
    ] {
        std::fs::write(&config, &text).unwrap();
        assert_one_line(
            &format!("agent config {text}"),
            run_bin(
                "skein-agent",
                &[
                    "--config",
                    config.to_str().unwrap(),
                    "--connect",
                    "tcp/127.0.0.1:1",
                    "--connect-timeout-s",
                    "0",
                ],
            ),
            &config,
            field,
        );
    }
}

#[test]
fn broken_scenarios_and_formations_stop_world_and_run_with_one_line() {
    let dir = scratch("bad-scenario");
    let good = pyramid_scenario(&dir, |t| t, "");
    let text = std::fs::read_to_string(&good).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "wrong type",
            text.replace("max_speed = 0.5", "max_speed = \"fast\""),
            "vehicle.max_speed",
        ),
        ("missing field", text.replace("radius = 0.1", ""), "vehicle"),
        (
            "non-finite",
            text.replace("duration_s = 30.0", "duration_s = nan"),
            "duration_s",
        ),
        (
            "bad avoidance",
            format!("{text}\n[avoidance]\nactivation = 0.1\n"),
            "avoidance.activation",
        ),
        (
            "bad fault",
            format!("{text}\n[[faults]]\nkind = \"kill_agent\"\nagent = 12\nat_s = 1.0\n"),
            "faults[0].agent",
        ),
    ];
    for (what, body, field) in cases {
        let p = dir.join(format!("{}.toml", what.replace(' ', "-")));
        std::fs::write(&p, body).unwrap();
        assert_one_line(
            what,
            run_bin(
                "skein-world",
                &["--scenario", p.to_str().unwrap(), "--connect", "tcp/127.0.0.1:1"],
            ),
            &p,
            field,
        );
        let o = skein(
            &[
                "run",
                p.to_str().unwrap(),
                "--out",
                dir.join("out").to_str().unwrap(),
            ],
            Duration::from_secs(30),
        );
        assert_one_line(
            what,
            (
                o.status.code().unwrap_or(-1),
                String::from_utf8_lossy(&o.stderr).into_owned(),
            ),
            &p,
            field,
        );
    }
    // A broken formation named by a good scenario: the error names the formation file.
    std::fs::write(
        dir.join("pyramid.toml"),
        "name = 'p'\npoints = [[0, 0, 'up']]\ngraph = 'complete'\n",
    )
    .unwrap();
    let o = skein(
        &[
            "run",
            good.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ],
        Duration::from_secs(30),
    );
    assert_one_line(
        "broken formation",
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        ),
        &dir.join("pyramid.toml"),
        "points",
    );
}
