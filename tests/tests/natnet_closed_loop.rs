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
    let _g = heavy();
    let motive = format!("127.0.0.1:{}", free_udp_ports(1)[0]);
    let mut swarm = Swarm::start(
        "cfnatnet",
        Layout {
            radios: vec![vec![0, 1, 2], vec![3, 4]],
            scenario: PYRAMID_SCENARIO.into(),
            fake_args: strings(&["--natnet", &motive]),
            rate_hz: 50.0,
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
    let last = swarm.seen.lock().unwrap().last_frame.clone().unwrap();

    swarm.operator(OperatorAction::Land);
    swarm.wait(Duration::from_secs(60), "every vehicle landed", |s| {
        all.iter().all(|&a| s.phase(a) == Some(RadioPhase::Landed))
    });

    // The bus frames are the firmware's mocap samples, through NatNet and back.
    let rec = swarm.stop_fake();
    let sample = rec
        .iter()
        .find_map(|r| match r {
            Rec::Mocap { frame, pos, .. } if *frame == last.frame_number => Some(pos.clone()),
            _ => None,
        })
        .unwrap_or_else(|| panic!("frame {} is in the firmware's recording", last.frame_number));
    assert_eq!(last.bodies.len(), 5, "{last:?}");
    for (k, (b, p)) in last.bodies.iter().zip(&sample).enumerate() {
        assert_eq!(b.name, format!("cf{}", k + 1), "Motive's names from MODELDEF");
        let p = p.unwrap_or_else(|| panic!("body {k} tracked in the recording"));
        for (x, y) in b.position.iter().zip(&p) {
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
}
