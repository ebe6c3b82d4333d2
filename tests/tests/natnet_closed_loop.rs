//! The whole hardware path at the protocol level, mocap included: the pyramid flies to
//! convergence with its mocap coming over **NatNet**, as it would from OptiTrack Motive.
//!
//! The fake Crazyflie firmware flies Skein's quadrotor model and streams the mocap as Motive
//! does (`--natnet`: NatNet 4.1 datagrams over loopback UDP, Y up, unicast to the client
//! that connected, MODELDEF names) instead of publishing `MocapFrame`s itself. The real
//! `skein-natnet` bridge (its own `mocap` login) turns them into `MocapFrame`s on Zenoh;
//! `skein-sensing`, five unchanged `skein-agent` processes and the real radio bridge
//! `skein-crazyflie` fly on them; the radio bridge's setpoints go back to the fake firmware
//! over its CrazySim-style links. Nothing in the loop knows the mocap is not a Motive.
//!
//! Checked: every vehicle takes off, the formation converges (error < 1% on the bridge's
//! frames), and then the operator's land brings every vehicle down; the frames on the bus
//! carry the firmware's own mocap samples (its recording) turned Y up and back, to f32
//! precision, under Motive's names; the NatNet bridge counted no malformed datagram and no
//! unknown body.

mod cf_support;

use std::time::Duration;

use cf_support::*;
use skein_deploy::acl::Role;
use skein_protocol::{OperatorAction, RadioPhase};
use skein_tests::*;

#[test]
fn the_pyramid_flies_on_natnet_mocap_through_both_bridges() {
    let s = fly("cfnatnet", "");
    // No restart and no occlusion in a clean stream. (Gaps are not checked: on a loaded
    // machine a real-time pipeline loses frames, as a real one does.)
    assert_eq!(s.resets, 0);
    assert!(s.occluded.is_empty(), "{:?}", s.occluded);
}

/// The fake Vicon's fault scripts, at the datagram level: frames lost at random (gaps in
/// Motive's frame numbers), a stall, a mocap restart (frame numbers from zero again, no
/// datagram for 0.1 s) and short occlusions (tracking-valid bit clear). Each stays below
/// the radio bridge's mocap-loss limit (the envelope's default is 0.2 s; the tests' bridge
/// file sets 0.5 s for a loaded machine), so the swarm flies on and converges.
#[test]
fn natnet_drops_stalls_a_restart_and_occlusions_are_flown_through() {
    let s = fly(
        "cfnatnetfaults",
        "drop_prob = 0.05\n\
         occlusions = [{ agent = 2, start_s = 5.0, duration_s = 0.12 }, { agent = 4, start_s = 7.5, duration_s = 0.1 }]\n\
         stalls = [{ start_s = 6.0, duration_s = 0.1 }]\n\
         restarts = [{ start_s = 8.0, duration_s = 0.1 }]\n",
    );
    assert!(
        s.gaps >= 5,
        "lost frames and the stall show as gaps: {} gaps",
        s.gaps
    );
    assert_eq!(s.resets, 1, "the restart shows as frame numbers going back");
    assert!(
        s.occluded.contains(&"cf3".to_owned()) && s.occluded.contains(&"cf5".to_owned()),
        "{:?}",
        s.occluded
    );
}

/// What the frames on the bus showed.
struct Stream {
    /// Frame-number jumps of more than one.
    gaps: u64,
    /// Frame numbers going back (a restart).
    resets: u64,
    /// Bodies seen occluded at least once.
    occluded: Vec<String>,
}

/// Fly the pyramid on NatNet mocap, with `faults` added to the scenario's `[mocap]`, to
/// convergence and landing; check the frames against the firmware's recording.
fn fly(name: &str, faults: &str) -> Stream {
    let _g = heavy();
    let motive = format!("127.0.0.1:{}", free_udp_ports(1)[0]);
    let scenario = PYRAMID_SCENARIO.replacen("[mocap]\n", &format!("[mocap]\n{faults}"), 1);
    assert!(scenario.contains(faults));
    let mut swarm = Swarm::start(
        name,
        Layout {
            radios: vec![vec![0, 1, 2], vec![3, 4]],
            scenario,
            fake_args: strings(&["--natnet", &motive]),
            rate_hz: 50.0,
            agents: true,
            split_bridges: false,
        },
    );
    swarm.spawn_with_login(
        Role::Mocap,
        "skein-natnet",
        &["--server", &motive, "--up-axis", "y"],
        "natnet.log",
    );
    let all: Vec<u32> = (0..5).collect();
    swarm.wait(Duration::from_secs(90), "every vehicle flying", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Flying))
    });
    let error = |s: &Seen| {
        let f = s.last_frame.as_ref()?;
        let pos: Vec<[f64; 3]> = (0..5)
            .map(|i| {
                f.bodies
                    .iter()
                    .find(|b| b.name == format!("cf{}", i + 1) && !b.occluded)
                    .map_or([f64::NAN; 3], |b| b.position)
            })
            .collect();
        Some(skein_config::geometry::formation_error(&pos, &PYRAMID))
    };
    swarm.wait(
        Duration::from_secs(120),
        "the pyramid converged on NatNet mocap (formation error < 1%)",
        |s| error(s).is_some_and(|e| e < 0.01),
    );
    if !faults.is_empty() {
        // Every scripted fault has happened (they are timed from the fake's start) before
        // the landing, whenever the convergence came.
        swarm.wait(
            Duration::from_secs(60),
            "the restart and both occlusions seen",
            |s| {
                s.frame_numbers.windows(2).any(|w| w[1] < w[0])
                    && ["cf3", "cf5"].iter().all(|b| s.occluded.contains(*b))
            },
        );
    }
    let (last, seen_ns) = (swarm.seen.lock().unwrap().last_frame.clone().unwrap(), unix_ns());

    swarm.operator(OperatorAction::Land);
    swarm.wait(Duration::from_secs(60), "every vehicle landed", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Landed))
    });

    // The bus frames are the firmware's mocap samples, through NatNet and back.
    let rec = swarm.stop_fake();
    // The latest sample of that number recorded before the test saw it (after a restart a
    // number comes twice).
    let sample = rec
        .iter()
        .rev()
        .find_map(|r| match r {
            Rec::Mocap { frame, pos, t_ns } if *frame == last.frame_number && *t_ns <= seen_ns => {
                Some(pos.clone())
            }
            _ => None,
        })
        .unwrap_or_else(|| panic!("frame {} is in the firmware's recording", last.frame_number));
    assert_eq!(last.bodies.len(), 5, "{last:?}");
    for (k, (b, p)) in last.bodies.iter().zip(&sample).enumerate() {
        assert_eq!(b.name, format!("cf{}", k + 1), "Motive's names from MODELDEF");
        assert_eq!(b.occluded, p.is_none(), "body {k}: occluded alike");
        let Some(p) = p else { continue };
        for (x, y) in b.position.iter().zip(p) {
            assert!(
                (x - y).abs() <= 1e-6 * y.abs().max(1.0),
                "body {k}: bus {:?} against firmware {p:?}",
                b.position
            );
        }
    }
    let natnet_log = std::fs::read_to_string(swarm.dir.join("natnet.log")).unwrap_or_default();
    assert!(
        natnet_log.contains("connected to the NatNet server"),
        "the NatNet bridge connected:\n{natnet_log}"
    );
    assert!(
        !natnet_log.contains("dropped a datagram") && !natnet_log.contains("left a body out"),
        "no malformed datagram and no unknown body:\n{natnet_log}"
    );
    let s = swarm.seen.lock().unwrap();
    let mut stream = Stream {
        gaps: 0,
        resets: 0,
        occluded: s.occluded.iter().cloned().collect(),
    };
    for w in s.frame_numbers.windows(2) {
        if w[1] < w[0] {
            stream.resets += 1;
        } else if w[1] > w[0] + 1 {
            stream.gaps += 1;
        }
    }
    assert!(
        s.frame_numbers.len() > 500,
        "{} frames on the bus",
        s.frame_numbers.len()
    );
    stream
}
