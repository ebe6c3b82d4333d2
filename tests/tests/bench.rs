//! `skein bench --quick` runs end to end (router, echo and ping processes, an agent, two
//! small lock-step missions, one real-time mission and the two floor missions with bare
//! stand-in clients), over TCP and over a Unix socket side by side, and writes JSON with
//! every key the issue asks for, all finite.

use std::time::Duration;

use skein_tests::*;

#[test]
fn quick_bench_writes_every_key() {
    let _g = heavy();
    let dir = scratch("bench-quick");
    let out = dir.join("bench.json");
    let o = skein(
        &[
            "bench",
            "--quick",
            "--samples",
            "100",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(
        o.status.success(),
        "skein bench failed\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let v = read_json(&out);
    let finite = |k: &str| {
        let x = v[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} missing or not a number: {v:#}"));
        assert!(x.is_finite(), "{k} = {x}");
        x
    };
    for k in [
        "zenoh_rtt_p50_us",
        "zenoh_rtt_p99_us",
        "agent_rtt_p50_us",
        "agent_rtt_p99_us",
        "bare_rss_mb",
        "agent_rss_mb",
        "realtime_n100_p99_lateness_ms",
        "realtime_n100_missed_steps",
        "bare_threads",
        "agent_threads",
        "floor_lockstep_rtf",
        "floor_realtime_p99_lateness_ms",
        "floor_realtime_missed_steps",
    ] {
        finite(k);
    }
    assert!(finite("zenoh_rtt_p50_us") > 0.0 && finite("agent_rtt_p50_us") > 0.0);
    assert!(finite("bare_rss_mb") > 1.0 && finite("agent_rss_mb") > 1.0);
    let rtf = v["lockstep_rtf"].as_object().expect("lockstep_rtf is an object");
    assert!(!rtf.is_empty());
    for (n, x) in rtf {
        let x = x.as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x > 0.0, "lockstep_rtf[{n}] = {x}");
    }
    // The floor missions ran with stand-ins, which answered: the world stepped, and in
    // lock-step every step waits for every answer.
    assert!(finite("floor_lockstep_rtf") > 0.0);
    assert!(v["floor_lockstep"]["steps"].as_u64().unwrap_or(0) > 10, "{v:#}");
    assert!(v["floor_realtime"]["steps"].as_u64().unwrap_or(0) > 10, "{v:#}");
    // The verdicts: the quick run measured N = 5 in lock-step (and no N = 100), so the
    // round-trip, RSS and N = 5 targets are judged, each from this run's own numbers.
    let targets = v["targets"].as_array().expect("targets");
    let judged: Vec<&str> = targets.iter().filter_map(|t| t["target"].as_str()).collect();
    assert!(
        judged.iter().any(|t| t.contains("RSS")) && judged.iter().any(|t| t.contains("N = 5")),
        "{judged:?}"
    );
    assert!(!judged.iter().any(|t| t.contains("N = 100")), "{judged:?}");
    let rss_met = targets
        .iter()
        .find(|t| t["target"].as_str().unwrap().contains("RSS"))
        .unwrap()["met"]
        .as_bool()
        .expect("met is a boolean");
    assert_eq!(rss_met, finite("agent_rss_mb") <= 1.2 * finite("bare_rss_mb"));
    let compute = v["compute_per_step"].as_array().expect("compute_per_step");
    assert!(compute.len() >= 3);
    for c in compute {
        assert!(
            c["total_us"].as_f64().is_some_and(|x| x.is_finite() && x > 0.0),
            "{c}"
        );
    }
    // Both transports ran side by side (TCP first, so the keys above are TCP's), each with
    // its own round trip and missions, and the comparison has every mission with ratios.
    assert_eq!(v["transport"], "tcp");
    for t in ["tcp", "unix"] {
        let r = &v["transports"][t];
        assert!(
            r["zenoh_rtt"]["p50_us"].as_f64().is_some_and(|x| x > 0.0),
            "{t}: {r:#}"
        );
        assert!(
            r["floor_realtime"]["steps"].as_u64().unwrap_or(0) > 10,
            "{t}: {r:#}"
        );
    }
    let cmp = &v["transport_comparison"];
    let ratio = cmp["zenoh_rtt_p50_us"]["ratio_unix"].as_f64();
    assert!(ratio.is_some_and(|x| x.is_finite() && x > 0.0), "{cmp:#}");
    let missions = cmp["missions"].as_array().expect("missions compared");
    // Lock-step N = 3 and 5, real time, the two floors.
    assert_eq!(missions.len(), 5, "{cmp:#}");
    for m in missions {
        let rows = m["rows"].as_array().unwrap();
        assert!(
            rows.iter()
                .any(|r| r["ratio_unix"].as_f64().is_some_and(f64::is_finite)),
            "{m:#}"
        );
    }
}
