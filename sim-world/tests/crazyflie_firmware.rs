//! `firmware = "crazyflie"` in the whole world: an agent that falls silent loses its
//! vehicle to the motor cut (a crash), where the default firmware lands it (no crash).

use skein_config::scenario::Scenario;
use skein_protocol::{CmdVel, Phase};
use skein_sim::firmware::FlightMode;
use skein_sim::world::World;

fn scenario(name: &str, extra: &str) -> Scenario {
    let dir = std::env::temp_dir().join(format!("skein-cf-fw-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("f.toml"),
        "name='p'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("s.toml"),
        format!(
            "formation='f.toml'\nduration_s=10\nseed=4\n[start]\npositions=[[1,1.5,0],[0.5,1.5,0],[0,1.5,0],[-0.5,1.5,0],[-1,1.5,0]]\n{extra}"
        ),
    )
    .unwrap();
    Scenario::load(&dir.join("s.toml")).unwrap()
}

fn zero(id: u32) -> CmdVel {
    CmdVel {
        agent: id,
        seq: 0,
        stamp_ns: 0,
        vel: [0.0; 3],
        flags: 0,
    }
}

/// Fly until formation flight, then silence agent 0 for 5 s while the others command zero.
/// Returns (first time agent 0 was seen falling after silence, the world).
fn silence_agent_0(extra: &str, name: &str) -> (Option<f64>, World) {
    let mut w = World::new(scenario(name, extra)).unwrap();
    let mut guard = 0;
    while w.phase() != Phase::Formation {
        w.advance();
        guard += 1;
        assert!(guard < 5000, "never finished take-off");
    }
    let t0 = w.t_s();
    w.command(&zero(0));
    let mut falling_at = None;
    while w.t_s() < t0 + 5.0 {
        for i in 1..5 {
            w.command(&zero(i));
        }
        w.advance();
        if w.flight_mode(0) == FlightMode::Falling && falling_at.is_none() {
            falling_at = Some(w.t_s() - t0);
        }
    }
    (falling_at, w)
}

#[test]
fn crazyflie_firmware_cuts_the_motors_after_two_seconds_and_the_fall_is_a_crash() {
    for model in ["kinematic", "first-order", "quadrotor"] {
        let (falling_at, w) = silence_agent_0(
            &format!("[vehicle]\nmodel='{model}'\nmax_speed=1.0\nradius=0.1\nfirmware='crazyflie'\n"),
            &format!("cf-{model}"),
        );
        let t = falling_at.unwrap_or_else(|| panic!("{model}: never cut the motors"));
        assert!((t - 2.02).abs() < 0.03, "{model}: cut after 2 s, at {t}");
        assert_eq!(w.flight_mode(0), FlightMode::Landed, "{model}: down, motors off");
        assert_eq!(w.positions()[0][2], 0.0, "{model}: on the floor");
        let s = w.summary(0.0);
        assert_eq!(s.ground_contacts, 1, "{model}: the fall is counted as a crash");
        assert_eq!(s.watchdog_landings, 0, "{model}: nothing landed it");
        for i in 1..5 {
            assert_eq!(w.flight_mode(i), FlightMode::Flying, "{model}: the others fly on");
        }
    }
}

#[test]
fn safe_land_firmware_is_still_the_default_and_lands_without_a_crash() {
    let (falling_at, w) = silence_agent_0(
        "[vehicle]\nmodel='quadrotor'\nmax_speed=1.0\nradius=0.1\n",
        "safe",
    );
    assert_eq!(falling_at, None);
    assert_eq!(w.flight_mode(0), FlightMode::Landed);
    let s = w.summary(0.0);
    assert_eq!(s.ground_contacts, 0);
    assert_eq!(s.watchdog_landings, 1);
}
