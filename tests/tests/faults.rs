//! Faults, as separate processes over a real Zenoh router, scripted with `[[faults]]` in
//! the scenario (so a user can rerun them) and checked against the world's ground truth.

mod support;

use std::time::Duration;

use skein_bus::zenoh;
use skein_protocol::{cmd_flags, encode, vehicle_flags, CmdVel, Keys, OperatorAction, OperatorCmd, Phase};
use skein_tests::*;
use support::*;
use zenoh::Wait;

const LIMIT: Duration = Duration::from_secs(120);

fn assert_converged_safely(s: &serde_json::Value) {
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["ground_contacts"], 0, "{s:#}");
}

#[test]
fn killed_agent_hovers_is_avoided_and_rejoins() {
    let _g = heavy();
    let dir = scratch("fault-kill");
    let scenario = pyramid_scenario(
        &dir,
        |t| t,
        "[[faults]]\nkind = \"kill_agent\"\nagent = 2\nat_s = 6.0\nrestart_after_s = 6.0\n",
    );
    let m = Mission::start(&scenario, &dir.join("out"), "kill", &[]);
    let s = m.finish(LIMIT);
    let rec = Recorded::read(&dir.join("out"), "kill");
    assert_converged_safely(&s);
    let faults: Vec<String> = serde_json::from_value(s["faults"].clone()).unwrap();
    assert!(
        faults.len() == 2 && faults[0].starts_with("Kill(2)") && faults[1].starts_with("Restart(2)"),
        "{faults:?}"
    );
    // When the launcher actually acted (it watches mission time, so a little late).
    let at = |f: &str| -> f64 {
        f.split(" at ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (killed, restarted) = (at(&faults[0]), at(&faults[1]));
    assert!(
        killed >= 6.0 && restarted >= 12.0 && restarted > killed,
        "{faults:?}"
    );
    // Dead: after the vehicle watchdog (0.5 s) vehicle 2 has no command and holds its
    // position horizontally (hovering, then landing straight down), while the others keep
    // flying.
    let dead = rec.dense_between(killed + 0.6, restarted - 0.1, "while agent 2 was dead");
    for w in &dead {
        let v = &w.vehicles[2];
        assert!(v.flags & vehicle_flags::NO_COMMAND != 0, "t={} {v:?}", w.t_ns);
        assert!(
            horizontal_speed(v) < 1e-9,
            "vehicle 2 drifts at t={}: {v:?}",
            w.t_ns
        );
    }
    // Restarted: a new process, which took its vehicle back.
    let log = dir.join("out/agent-2-restart-1.log");
    assert_eq!(count_in(&log, "agent up"), 1, "{}", log.display());
    // The vehicle watchdog: hover first, then (2 s without a command) land.
    let hovering_then_landed = dead
        .iter()
        .any(|w| w.vehicles[2].flags & vehicle_flags::LANDED != 0);
    assert!(
        hovering_then_landed,
        "vehicle 2 never landed while its agent was dead"
    );
    let first = dead.first().unwrap();
    let v = &first.vehicles[2];
    assert!(
        v.flags & vehicle_flags::LANDED == 0 && v.pos[2] > 0.2 && v.vel[2].abs() < 1e-9,
        "vehicle 2 did not hover first (killed at {killed} s): at t={} s {v:?}",
        first.t_ns as f64 * 1e-9
    );
    assert_eq!(s["watchdog_landings"], 1, "{s:#}");
    // Restarted: the vehicle takes off again and flies under its agent.
    let late = rec.between(restarted + 2.0, 1e9);
    assert!(late.iter().any(|w| {
        let v = &w.vehicles[2];
        v.flags & (vehicle_flags::NO_COMMAND | vehicle_flags::LANDED) == 0 && v.pos[2] > 0.2
    }));
    assert!(s["min_separation_m"].as_f64().unwrap() > 0.35, "{s:#}");
}

#[test]
fn sensing_stall_stops_every_vehicle_then_flight_resumes() {
    let _g = heavy();
    let dir = scratch("fault-stall");
    let scenario = pyramid_scenario(
        &dir,
        |t| t,
        "[[faults]]\nkind = \"stall_sensing\"\nat_s = 4.0\nduration_s = 1.5\n",
    );
    let m = Mission::start(&scenario, &dir.join("out"), "stall", &[]);
    let s = m.finish(LIMIT);
    let rec = Recorded::read(&dir.join("out"), "stall");
    assert_converged_safely(&s);
    // Within the 0.2 s staleness limit (plus the agent's 0.1 s watchdog period and a
    // command's trip) every agent commands zero, flagged STALE, and its vehicle stops.
    let stalled = rec.dense_between(4.5, 5.5, "during the stall");
    for w in &stalled {
        for v in &w.vehicles {
            assert!(v.cmd_flags & cmd_flags::STALE != 0, "t={} {v:?}", w.t_ns);
            assert!(v.vel.iter().all(|x| x.abs() < 1e-12), "t={} {v:?}", w.t_ns);
        }
    }
    // Measurements back: commands are fresh again.
    let after = rec.between(6.0, 1e9);
    assert!(!after.is_empty());
    assert!(after
        .iter()
        .all(|w| w.vehicles.iter().all(|v| v.cmd_flags & cmd_flags::STALE == 0)));
}

#[test]
fn router_restart_mission_resumes_without_restarting_agents() {
    let _g = heavy();
    let dir = scratch("fault-router");
    let scenario = pyramid_scenario(
        &dir,
        |t| t,
        "[[faults]]\nkind = \"restart_router\"\nat_s = 5.0\ndown_s = 1.5\n",
    );
    let m = Mission::start(&scenario, &dir.join("out"), "router", &[]);
    let s = m.finish(LIMIT);
    assert_converged_safely(&s);
    let faults: Vec<String> = serde_json::from_value(s["faults"].clone()).unwrap();
    assert!(
        faults.iter().any(|f| f.starts_with("RestartRouter")),
        "{faults:?}"
    );
    let out = dir.join("out");
    // The world lost every agent with the router, and got them back.
    assert!(count_in(&out.join("world.log"), "agent lost") >= 1);
    assert!(count_in(&out.join("world.log"), "agent alive again") >= 1);
    for i in 0..5 {
        // Same process all along: one start, and it answered after the restart too.
        assert_eq!(count_in(&out.join(format!("agent-{i}.log")), "agent up"), 1);
    }
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("restart")));
    assert!(s["sim_time_s"].as_f64().unwrap() > 30.0, "{s:#}");
}

#[test]
fn message_loss_and_latency_still_converge_without_collision() {
    let _g = heavy();
    let dir = scratch("fault-loss");
    let scenario = pyramid_scenario(
        &dir,
        |t| t.replace("duration_s = 30.0", "duration_s = 45.0"),
        "[[faults]]\nkind = \"drop_sensing\"\nprobability = 0.2\nat_s = 0.0\n\
         [[faults]]\nkind = \"delay_sensing\"\nlatency_s = 0.1\nat_s = 0.0\n",
    );
    let m = Mission::start(&scenario, &dir.join("out"), "loss", &[]);
    let s = m.finish(LIMIT);
    assert_converged_safely(&s);
    let faults: Vec<String> = serde_json::from_value(s["faults"].clone()).unwrap();
    assert_eq!(faults.len(), 2, "{faults:?}");
    assert!(count_in(&dir.join("out/world.log"), "sensing faults applied") == 1);
    let log = std::fs::read_to_string(dir.join("out/world.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("sensing faults applied"))
        .unwrap();
    // About 20% of 5 x ~2300 measurements were lost.
    let dropped: u64 = line
        .split("dropped: ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(dropped > 1500, "{line}");
}

#[test]
fn scripted_land_reaches_every_vehicle() {
    let _g = heavy();
    let dir = scratch("fault-land");
    let scenario = pyramid_scenario(
        &dir,
        |t| t,
        "[[faults]]\nkind = \"operator\"\naction = \"land\"\nat_s = 6.0\n",
    );
    let s = Mission::start(&scenario, &dir.join("out"), "land", &[]).finish(LIMIT);
    assert_eq!(s["end_reason"], "operator-land", "{s:#}");
    // Landed soon after 6 s (the apex, highest at about 1.5 m, takes 5 s at 0.3 m/s),
    // long before the 30 s formation phase would have ended.
    assert!(s["sim_time_s"].as_f64().unwrap() < 15.0, "{s:#}");
    for p in s["landed_positions"].as_array().unwrap() {
        assert_eq!(p[2].as_f64().unwrap(), 0.0, "every vehicle landed: {s:#}");
    }
}

#[test]
fn emergency_stop_wins_over_agent_commands() {
    let _g = heavy();
    let dir = scratch("fault-estop");
    let scenario = pyramid_scenario(&dir, |t| t, "");
    let rt = runtime();
    // Real time, so that every command that arrives is applied (latest wins).
    let m = Mission::start(&scenario, &dir.join("out"), "estop", &["--clock", "realtime"]);
    let rec = Recorder::new(&rt, &m, "estop");
    assert!(
        wait_until(Duration::from_secs(60), || rec
            .states
            .lock()
            .unwrap()
            .last()
            .is_some_and(|w| w.phase == Phase::Formation && w.t_ns > 3_000_000_000)),
        "never reached formation"
    );
    let keys = Keys::new("estop").unwrap();
    // The operator's login sends the stop; agent 0's login keeps commanding its vehicle.
    let operator = session_as(&rt, &m, "estop", "operator");
    let agent0 = session_as(&rt, &m, "estop", "agent-0");
    operator
        .put(
            keys.operator(),
            encode(&OperatorCmd {
                seq: 1,
                action: OperatorAction::EmergencyStop,
            }),
        )
        .wait()
        .unwrap();
    let t_stop = rec.latest_t();
    // Someone keeps commanding vehicle 0 sideways, on its own key, all through the stop:
    // at about the world's 50 Hz, until every vehicle is down (or a deadline).
    let down = || {
        rec.states
            .lock()
            .unwrap()
            .last()
            .is_some_and(|w| w.vehicles.iter().all(|v| v.pos[2] <= 0.0))
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let mut seq = 0u64;
    while !down() {
        assert!(
            std::time::Instant::now() < deadline,
            "the vehicles never came down"
        );
        let c = CmdVel {
            agent: 0,
            seq: 1_000_000 + seq,
            stamp_ns: 0,
            vel: [0.5, 0.0, 0.0],
            flags: 0,
        };
        agent0.put(keys.cmd_vel(0), encode(&c)).wait().unwrap();
        seq += 1;
        // Pacing, not synchronisation: a sender at the control rate.
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(seq > 10, "the commands ran through the stop ({seq} sent)");
    let s = m.finish(LIMIT);
    assert_eq!(s["end_reason"], "emergency-stop", "{s:#}");
    for p in s["landed_positions"].as_array().unwrap() {
        assert_eq!(p[2].as_f64().unwrap(), 0.0, "{s:#}");
    }
    let after = rec.between(t_stop + 0.1, 1e9);
    assert!(after.len() > 20);
    for w in &after {
        for v in &w.vehicles {
            assert!(v.flags & vehicle_flags::ESTOP != 0, "{v:?}");
            assert!(horizontal_speed(v) < 1e-9, "t={} {v:?}", w.t_ns);
            assert!(v.vel[2] <= 0.0, "{v:?}");
        }
    }
}
