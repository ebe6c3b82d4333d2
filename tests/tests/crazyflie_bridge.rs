//! The radio bridge (`skein-crazyflie`) flies the pyramid in closed loop without hardware:
//! router (default-deny ACL, one login per process) + fake Crazyflie firmware (Skein's
//! quadrotor model behind CrazySim-style UDP links, mocap on Zenoh) + the real bridge +
//! `skein-sensing` + five unchanged `skein-agent` processes. Two radios (3 + 2 vehicles),
//! each with its own broadcast port.
//!
//! The mission: take-off through the high-level commander (after the bridge's preflight),
//! formation flight to convergence, then agent 4 is killed (the bridge hands its vehicle to
//! the high-level commander and lands it before the firmware's own watchdog acts, and its
//! swarm-level rule lands the other four), then the operator's e-stop. Afterwards the fake firmware's recording is checked byte by byte: setpoint
//! layout, the frame rotation against the agents' own commands, setpoint rates per radio,
//! the packed-pose broadcasts against the published mocap, the hand-over and the e-stop.

mod cf_support;

use std::collections::BTreeMap;
use std::time::Duration;

use cf_support::*;
use skein_crazyflie::packets::{self, Uplink};
use skein_protocol::{OperatorAction, RadioPhase};
use skein_tests::*;

const RADIOS: [&[u32]; 2] = [&[0, 1, 2], &[3, 4]];
const PERIOD_NS: f64 = 1e9 / 50.0;

fn packet(bytes: &[u8]) -> skein_crazyflie::crazyflie_link::Packet {
    skein_crazyflie::crazyflie_link::Packet::from(bytes.to_vec())
}

#[test]
fn the_pyramid_flies_through_the_real_bridge_and_a_fake_firmware() {
    let _g = heavy();
    let mut swarm = Swarm::start(
        "cfbridge",
        Layout {
            radios: RADIOS.iter().map(|r| r.to_vec()).collect(),
            scenario: PYRAMID_SCENARIO.into(),
            fake_args: Vec::new(),
            rate_hz: 50.0,
            agents: true,
            split_bridges: false,
        },
    );
    let all: Vec<u32> = (0..5).collect();

    // Take-off, then formation flight.
    swarm.wait(Duration::from_secs(90), "every vehicle flying", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Flying))
    });
    let flying_ns = unix_ns();
    {
        let s = swarm.seen.lock().unwrap();
        for &a in &all {
            let v = s.vehicle(a).unwrap();
            assert!(v.link_up, "{v:?}");
            assert!(
                (v.vbat.unwrap() - 4.1).abs() < 1e-3,
                "pm.vbat from the log block: {v:?}"
            );
            assert!(v.latency_ms.is_some(), "the echo ping answers: {v:?}");
            assert!(
                v.supervisor.is_some_and(|b| b & (1 << 4) != 0),
                "supervisor: is flying: {v:?}"
            );
        }
    }
    let points = PYRAMID;
    swarm.wait(
        Duration::from_secs(120),
        "the pyramid converged (formation error < 1%)",
        |s| {
            let Some(f) = &s.last_frame else { return false };
            let pos: Vec<[f64; 3]> = (0..5)
                .map(|i| {
                    f.bodies
                        .iter()
                        .find(|b| b.name == format!("cf{}", i + 1))
                        .map_or([f64::NAN; 3], |b| b.position)
                })
                .collect();
            skein_config::geometry::formation_error(&pos, &points) < 0.01
        },
    );
    let converged_ns = unix_ns();
    // Each vehicle's heading while it flies in formation (the rotation check below).
    let yaw_at_convergence = swarm.seen.lock().unwrap().yaw.clone();
    // The bridge took off only once its own preflight passed; `skein preflight` (read-only)
    // agrees on the flying swarm. (Not earlier: a process starting on a loaded host delays
    // the test's view of the commands that the frame-rotation check below lines up.)
    let (code, out) = swarm.preflight(30.0);
    assert_eq!(code, 0, "{out}");

    // Agent 4 dies: the bridge holds its vehicle, then lands it; the swarm-level rule
    // lands the other four at that moment, before the formation law pulls them down
    // towards a vehicle on the floor.
    // Hand-overs so far: on a loaded host a late command now and then is handed over and
    // resumed (the watchdog's 0.25 s); the agent's death must add one.
    let handovers_before = swarm.seen.lock().unwrap().vehicle(4).unwrap().handovers;
    let killed_ns = swarm.kill_agent(4);
    swarm.wait(
        Duration::from_secs(30),
        "every vehicle landed by the bridge",
        |s| all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Landed)),
    );
    {
        let s = swarm.seen.lock().unwrap();
        assert_eq!(s.vehicle(4).unwrap().reason, "agent-silent");
        assert!(s.vehicle(4).unwrap().handovers > handovers_before);
        for a in 0..4 {
            let v = s.vehicle(a).unwrap();
            assert_eq!(v.reason, "swarm-land", "vehicle {a}: {v:?}");
        }
    }

    // The operator's e-stop.
    let estop_ns = unix_ns();
    swarm.operator(OperatorAction::EmergencyStop);
    swarm.wait(Duration::from_secs(20), "every vehicle stopped", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Stopped))
    });
    {
        let s = swarm.seen.lock().unwrap();
        for t in s.telemetry.values() {
            assert_eq!(
                (
                    t.dropped_malformed,
                    t.dropped_invalid,
                    t.unknown_agent,
                    t.radio_errors
                ),
                (0, 0, 0, 0),
                "{t:?}"
            );
            assert!(t.mocap_frames > 1000, "{t:?}");
        }
    }
    let seen = std::mem::take(&mut *swarm.seen.lock().unwrap());
    let rec = swarm.stop_fake();

    // --- The recording ---------------------------------------------------------------
    let events: Vec<(u64, usize, &str)> = rec
        .iter()
        .filter_map(|r| match r {
            Rec::Event { t_ns, vehicle, event } => Some((*t_ns, *vehicle, event.as_str())),
            _ => None,
        })
        .collect();
    let has = |v: usize, e: &str| events.iter().any(|&(_, w, x)| w == v && x == e);
    for v in 0..5 {
        assert!(
            has(v, "takeoff"),
            "vehicle {v} took off through the high-level commander"
        );
        // The bridge acted before the firmware's supervisor ever had to.
        assert!(
            !has(v, "level-out") && !has(v, "motor-cut"),
            "vehicle {v}: {events:?}"
        );
        assert!(
            !has(v, "setpoint-on-ground") && !has(v, "stop-in-air"),
            "vehicle {v}: {events:?}"
        );
        assert!(has(v, "estop"), "vehicle {v} got the e-stop");
        // Nobody touches the ground while flying: vehicle 4 is landed by its envelope, the
        // others by the swarm-level rule, all by the high-level commander. (Without the
        // rule the other four followed the grounded apex down and hit the floor.)
        let crash = events.iter().any(|&(_, w, x)| w == v && x == "crash");
        assert!(!crash, "vehicle {v} touched the ground while flying: {events:?}");
        let landed = events
            .iter()
            .any(|&(t, w, x)| w == v && x == "landed" && t > killed_ns && t < estop_ns);
        assert!(landed, "vehicle {v} landed: {events:?}");
    }

    // Setpoints: exact layout, one per tick, rotated by the vehicle's heading.
    let mut counts = BTreeMap::new();
    for v in 0..5usize {
        let sp = setpoints(&rec, swarm.ports[v]);
        assert!(sp.len() > 100, "vehicle {v}: {} setpoints", sp.len());
        for (_, _, b) in &sp {
            assert_eq!(b.len(), 18, "header + type + 4 f32");
            assert_eq!(&b[14..18], &[0, 0, 0, 0], "yaw rate 0");
        }
        // The rate: the median gap between setpoints is the bridge's tick.
        let in_flight: Vec<u64> = sp
            .iter()
            .map(|s| s.0)
            .filter(|&t| t > flying_ns && t < killed_ns)
            .collect();
        let mut gaps: Vec<f64> = in_flight.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
        gaps.sort_by(f64::total_cmp);
        let med = percentile(&gaps, 0.5);
        assert!(
            med > 0.8 * PERIOD_NS && med < 1.25 * PERIOD_NS,
            "vehicle {v}: median gap {med} ns"
        );
        counts.insert(v, in_flight.len());

        // The frame rotation: back in the agent's frame with the vehicle's mocap heading,
        // every setpoint (but at most 2 %) is one of the commands agent v sent just before.
        let yaw = yaw_at_convergence[&format!("cf{}", v + 1)];
        let cmds: Vec<(u64, [f64; 3])> = seen
            .cmds
            .iter()
            .filter(|(_, c)| c.agent == v as u32)
            .map(|(t, c)| (*t, c.vel))
            .collect();
        let (s, c) = (-yaw).sin_cos();
        let mut checked = 0;
        let mut unmatched = Vec::new();
        for (t, w, _) in sp.iter().filter(|s| s.0 > flying_ns && s.0 < converged_ns) {
            let w = w.map(f64::from);
            let a = [c * w[0] - s * w[1], s * w[0] + c * w[1], w[2]];
            // A command the test saw at most 0.25 s after the setpoint (the test's own
            // subscriber lags on a loaded host) and at most 1 s before it.
            let found = cmds
                .iter()
                .filter(|(tc, _)| *tc <= *t + 250_000_000 && *tc + 1_000_000_000 > *t)
                .any(|(_, u)| (0..3).all(|k| (u[k] - a[k]).abs() < 2e-3));
            if !found {
                unmatched.push((w, a));
            }
            checked += 1;
        }
        assert!(checked > 50, "vehicle {v}: {checked} setpoints checked");
        // All but a few: on a loaded host the test's own subscriber now and then misses a
        // command the bridge got (seen: one setpoint in a run). A wrong rotation would
        // match none.
        assert!(
            unmatched.len() * 50 <= checked,
            "vehicle {v}: {} of {checked} setpoints are no command of agent {v} (world, agent frame): {unmatched:?}",
            unmatched.len()
        );
        // Not trivially true: the heading differs from vehicle to vehicle (yaw = random).
    }
    let yaws: Vec<f64> = (1..=5).map(|i| yaw_at_convergence[&format!("cf{i}")]).collect();
    assert!(
        yaws.windows(2).all(|w| (w[0] - w[1]).abs() > 0.05),
        "distinct headings {yaws:?}"
    );
    // Vehicles of one radio get their setpoints in the same ticks.
    for r in RADIOS {
        let c: Vec<usize> = r.iter().map(|&a| counts[&(a as usize)]).collect();
        let (lo, hi) = (c.iter().min().unwrap(), c.iter().max().unwrap());
        assert!(hi - lo <= 3, "radio {r:?}: setpoint counts {c:?}");
    }

    // Poses go out only as packed broadcasts, never unicast.
    for v in 0..5 {
        let unicast_pose = rec.iter().any(|r| matches!(r, Rec::Rx { port, bytes, .. } if *port == swarm.ports[v] && bytes.first() == Some(&0x61) && bytes.get(1).is_some_and(|&b| b == 9 || b == 8)));
        assert!(!unicast_pose, "vehicle {v} got a pose by unicast");
    }
    // The packed layout, per radio: radio 0 (ids 1, 2, 3) two packets a frame, radio 1
    // (ids 4, 5 here as its ids 1, 2) one; every position is a published mocap position.
    let mut recent: Vec<Vec<Option<[f64; 3]>>> = Vec::new();
    let mut per_radio = [0usize; 2];
    // Frames published while each radio was broadcasting (its first to its last packet).
    let mut frames_seen = 0usize;
    let mut span = [(0usize, 0usize); 2];
    for r in &rec {
        match r {
            Rec::Mocap { pos, .. } => {
                frames_seen += 1;
                recent.push(pos.clone());
                // The last second of frames: a bridge stalled for a few hundred ms on a
                // loaded host broadcasts a frame well after the next ones were published.
                if recent.len() > 100 {
                    recent.remove(0);
                }
            }
            Rec::Rx {
                port,
                vehicle: None,
                bytes,
                ..
            } if bytes.get(1) == Some(&packets::TYPE_EXT_POSE_PACKED) => {
                let radio = swarm
                    .broadcast
                    .iter()
                    .position(|p| p == port)
                    .expect("a broadcast port");
                if per_radio[radio] == 0 {
                    span[radio].0 = frames_seen;
                }
                span[radio].1 = frames_seen;
                per_radio[radio] += 1;
                let Uplink::PackedPoses(items) = packets::decode(&packet(bytes)) else {
                    panic!("not a packed pose: {bytes:02x?}")
                };
                assert_eq!(bytes[0], 0x61, "port 6, channel 1");
                assert!(items.len() <= 2 && bytes.len() == 2 + 11 * items.len());
                for it in &items {
                    assert!(
                        (1..=RADIOS[radio].len()).contains(&(it.id as usize)),
                        "radio {radio} carries only its own vehicles: {it:?}"
                    );
                    let agent = RADIOS[radio][it.id as usize - 1] as usize;
                    let matched = recent.iter().any(|f| {
                        f[agent].is_some_and(|p| (0..3).all(|k| (p[k] - it.pos_m[k]).abs() <= 0.0005 + 1e-9))
                    });
                    assert!(
                        matched,
                        "radio {radio}: item {it:?} matches no published pose of agent {agent}"
                    );
                }
            }
            _ => {}
        }
    }
    // Each radio: one broadcast round per frame (2 packets for 3 vehicles, 1 for 2), give
    // or take the frames around its first and last packet: never more, and not much less.
    // Less happens on a loaded 2-core host: some frames never reach the bridge (the mocap
    // publisher's congestion control is Drop) and some broadcasts never reach the fake's
    // socket (seen: 5 % of them missing while other builds ran; never one too many).
    let frames = [span[0].1 - span[0].0 + 1, span[1].1 - span[1].0 + 1];
    assert!(frames[0] > 1000, "{frames:?}");
    for (r, per_frame) in [(0, 2), (1, 1)] {
        let (got, want) = (per_radio[r], per_frame * frames[r]);
        assert!(
            got <= want + 10 && got >= want * 9 / 10,
            "radio {r}: {got} packets for {} frames",
            frames[r]
        );
    }

    // The hand-over of vehicle 4, in order on its link: setpoints, notify-stop + go-to
    // (the high-level commander holds), then notify-stop + land, then motors off.
    let v4: Vec<Uplink> = rec
        .iter()
        .filter_map(|r| match r {
            Rec::Rx {
                port, bytes, t_ns, ..
            } if *port == swarm.ports[4] && *t_ns > killed_ns && bytes.len() > 1 => {
                let u = packets::decode(&packet(bytes));
                (!matches!(u, Uplink::Other)).then_some(u)
            }
            _ => None,
        })
        .collect();
    let first_stop = v4
        .iter()
        .position(|u| matches!(u, Uplink::NotifySetpointStop { .. }))
        .expect("notify-stop");
    assert_eq!(v4[first_stop], Uplink::NotifySetpointStop { remain_valid_ms: 0 });
    assert!(
        matches!(v4[first_stop + 1], Uplink::GoTo { relative: false, .. }),
        "{:?}",
        &v4[first_stop..]
    );
    let after = &v4[first_stop + 2..];
    assert!(
        !after.iter().any(|u| matches!(u, Uplink::VelocityWorld { .. })),
        "no setpoint after the hand-over"
    );
    let land = after
        .iter()
        .position(|u| matches!(u, Uplink::Land { .. }))
        .expect("land");
    assert_eq!(after[land - 1], Uplink::NotifySetpointStop { remain_valid_ms: 0 });
    assert!(matches!(after[land], Uplink::Land { height, .. } if height == 0.0));
    assert!(after[land..].contains(&Uplink::Stop), "motors off after landing");

    // The e-stop: broadcast on both channels, and to every vehicle by unicast.
    for (r, port) in swarm.broadcast.iter().enumerate() {
        let n = rec.iter().filter(|x| matches!(x, Rec::Rx { port: p, bytes, t_ns, .. } if p == port && bytes[..] == [0x61, 0x03] && *t_ns > estop_ns)).count();
        assert_eq!(n, 1, "radio {r}: one broadcast e-stop");
    }
    for v in 0..5 {
        let n = rec.iter().filter(|x| matches!(x, Rec::Rx { port, bytes, t_ns, .. } if *port == swarm.ports[v] && bytes[..] == [0x91, 0x03] && *t_ns > estop_ns)).count();
        assert_eq!(n, 1, "vehicle {v}: one supervisor e-stop");
    }
}

/// The swarm-level rule across bridge processes: one `skein-crazyflie` per radio, as a lab
/// with one process per Crazyradio runs them. Agent 4 (the second process's) dies; that
/// bridge lands vehicle 4 and, by its own rule, vehicle 3, and says so on `radio/grounded`;
/// the first process hears it and lands vehicles 0-2 (`swarm-land`). Nothing else in this
/// rig lands them: without the message they fly on after the grounded pair.
#[test]
fn a_vehicle_grounded_by_one_bridge_process_lands_the_other_process_vehicles() {
    let _g = heavy();
    let mut swarm = Swarm::start(
        "cfsplit",
        Layout {
            radios: RADIOS.iter().map(|r| r.to_vec()).collect(),
            scenario: PYRAMID_SCENARIO.into(),
            fake_args: Vec::new(),
            rate_hz: 50.0,
            agents: true,
            split_bridges: true,
        },
    );
    let all: Vec<u32> = (0..5).collect();
    swarm.wait(Duration::from_secs(90), "every vehicle flying", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Flying))
    });
    {
        // Two processes, each with its own radio id on the bus.
        let s = swarm.seen.lock().unwrap();
        assert_eq!(s.telemetry.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(s.telemetry[&0].vehicles.len(), 3);
        assert_eq!(s.telemetry[&1].vehicles.len(), 2);
    }
    let killed_ns = swarm.kill_agent(4);
    swarm.wait(
        Duration::from_secs(30),
        "every vehicle of both bridge processes landed",
        |s| all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Landed)),
    );
    {
        let s = swarm.seen.lock().unwrap();
        assert_eq!(s.vehicle(4).unwrap().reason, "agent-silent");
        for a in 0..4 {
            let v = s.vehicle(a).unwrap();
            assert_eq!(v.reason, "swarm-land", "vehicle {a}: {v:?}");
        }
    }
    let log = |k: usize| std::fs::read_to_string(swarm.dir.join(format!("bridge-{k}.log"))).unwrap();
    assert!(
        log(1).contains("a vehicle left formation flight"),
        "the second process grounded vehicle 4 itself:\n{}",
        log(1)
    );
    assert!(
        log(0).contains("another radio bridge grounded a vehicle"),
        "the first process heard it:\n{}",
        log(0)
    );
    assert!(
        !log(1).contains("another radio bridge grounded a vehicle"),
        "a process ignores its own announcement:\n{}",
        log(1)
    );
    let rec = swarm.stop_fake();
    for v in 0..5 {
        let has = |e: &str, after: u64| {
            rec.iter()
                .any(|r| matches!(r, Rec::Event { t_ns, vehicle, event } if *vehicle == v && event == e && *t_ns > after))
        };
        assert!(
            has("landed", killed_ns),
            "vehicle {v} landed after the agent died"
        );
        assert!(!has("crash", 0), "vehicle {v} touched the ground while flying");
        assert!(
            !has("motor-cut", 0) && !has("level-out", 0),
            "vehicle {v}: the bridge acted first"
        );
    }
}
