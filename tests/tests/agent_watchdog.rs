//! The agent's stale watchdog, end to end: a real `skein-agent` process on a real Zenoh
//! router on loopback, fed by hand on its sensing key, judged by what it publishes.
//!
//! What the agent really does (agent/src/node.rs): a timer ticks every `stale_after_s / 2`
//! of the agent's own (monotonic) clock; on a tick where the last accepted measurement is
//! older than `stale_after_s`, or there has been none, it sends a zero-velocity command
//! flagged `STALE` that carries the last accepted sequence number (0 before the first) and
//! counts it in `AgentStatus::stale_commands`. Measurements are answered as they arrive.
//! So staleness is a wall-clock matter inside the agent, and the test cannot avoid real
//! time; but it uses none as a threshold that load could break. "Not before" is checked as
//! a causal bound: the agent accepts measurement k after the test put it, and a stale
//! command arrives after the tick that sent it, so a stale command carrying k can only
//! arrive more than `stale_after_s` after the test put k. Delays only widen that gap; an
//! agent that goes stale early (or ignores fresh measurements) breaks it. "After" is
//! checked by waiting, with a deadline, for the stale commands once feeding stops.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skein_bus::zenoh;
use skein_protocol::{cmd_flags, decode, encode, AgentStatus, CmdVel, Keys, Measurement, Sensing};
use skein_tests::*;
use zenoh::Wait;

/// The agent's staleness limit in this test (its watchdog ticks every half of it).
const STALE_AFTER: Duration = Duration::from_millis(400);
const ID: u32 = 2;
const SWARM: &str = "watchdog";

/// A measurement agent 2 accepts: two neighbours, both out of avoidance range, away from
/// their desired offsets, so the law commands a non-zero velocity.
fn measurement(seq: u64) -> Vec<u8> {
    encode(&Sensing {
        directive: Default::default(),
        agent: ID,
        seq,
        stamp_ns: 1_000 * seq,
        neighbors: vec![
            Measurement {
                id: 0,
                rel: [-1.3, 1.1, 0.2],
            },
            Measurement {
                id: 4,
                rel: [-0.6, 0.7, 1.2],
            },
        ],
    })
}

/// What the test saw on the agent's keys, in arrival order.
#[derive(Default)]
struct Seen {
    cmds: Vec<(Instant, CmdVel)>,
    statuses: Vec<AgentStatus>,
}

impl Seen {
    fn stale(&self) -> impl Iterator<Item = &(Instant, CmdVel)> {
        self.cmds.iter().filter(|(_, c)| c.flags & cmd_flags::STALE != 0)
    }
    fn answer(&self, seq: u64) -> Option<CmdVel> {
        self.cmds
            .iter()
            .map(|(_, c)| *c)
            .find(|c| c.seq == seq && c.flags & cmd_flags::STALE == 0)
    }
}

#[test]
fn agent_commands_stale_zero_only_after_its_limit_and_recovers() {
    let dir = scratch("agent-watchdog");
    let gains = pyramid_gains(&dir);
    let mut config = skein_config::AgentConfig::new(ID, &gains);
    config.stale_after_s = STALE_AFTER.as_secs_f64();
    let config_path = dir.join("agent-2.json");
    config.write(&config_path).unwrap();

    let (_rt, endpoint, router) = loopback_router();
    let keys = Keys::new(SWARM).unwrap();
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let (s1, s2) = (seen.clone(), seen.clone());
    let _cmd_sub = router
        .declare_subscriber(keys.cmd_vel(ID))
        .callback(move |s| {
            if let Ok(c) = decode::<CmdVel>(&s.payload().to_bytes()) {
                s1.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .cmds
                    .push((Instant::now(), c));
            }
        })
        .wait()
        .unwrap();
    let _status_sub = router
        .declare_subscriber(keys.status(ID))
        .callback(move |s| {
            if let Ok(st) = decode::<AgentStatus>(&s.payload().to_bytes()) {
                s2.lock().unwrap_or_else(|e| e.into_inner()).statuses.push(st);
            }
        })
        .wait()
        .unwrap();

    let log = dir.join("agent.log");
    let mut agent = spawn_logged(
        &bin("skein-agent"),
        &strings(&[
            "--config",
            config_path.to_str().unwrap(),
            "--connect",
            &endpoint,
            "--swarm",
            SWARM,
        ]),
        &[],
        &log,
    );
    let seen_now = || seen.lock().unwrap_or_else(|e| e.into_inner());
    let agent_log = || std::fs::read_to_string(&log).unwrap_or_default();

    // Never measured: the only thing it may command is zero, flagged stale, sequence 0.
    assert!(
        wait_until(Duration::from_secs(30), || seen_now().stale().count() >= 2),
        "no stale command from an agent that has never been measured\n{}",
        agent_log()
    );
    {
        let s = seen_now();
        assert!(
            s.cmds
                .iter()
                .all(|(_, c)| c.flags == cmd_flags::STALE && c.seq == 0 && c.vel == [0.0; 3]),
            "before any measurement: {:?}",
            s.cmds
        );
    }

    // When the test put each measurement (the agent accepts it later).
    let mut put_at: Vec<Instant> = vec![Instant::now()];
    let feed = |seq: u64, put_at: &mut Vec<Instant>| -> CmdVel {
        assert_eq!(put_at.len() as u64, seq, "sequence numbers are fed in order");
        put_at.push(Instant::now());
        router.put(keys.sensing(ID), measurement(seq)).wait().unwrap();
        assert!(
            wait_until(Duration::from_secs(10), || seen_now().answer(seq).is_some()),
            "measurement {seq} never answered\n{}",
            agent_log()
        );
        seen_now().answer(seq).unwrap()
    };

    // Fed, each measurement as soon as the last is answered, for two of the agent's status
    // periods: statuses are sent from watchdog ticks, so its timer ran all along.
    let statuses_before = seen_now().statuses.len();
    let mut seq = 0;
    while seen_now().statuses.len() < statuses_before + 2 {
        seq += 1;
        let c = feed(seq, &mut put_at);
        assert_eq!(
            (c.agent, c.stamp_ns, c.flags),
            (ID, 1_000 * seq, 0),
            "answer echoes the measurement, unflagged"
        );
        assert!(
            c.vel.iter().all(|v| v.is_finite()) && c.vel != [0.0; 3],
            "a normal command moves: {c:?}"
        );
        assert!(agent.0.try_wait().unwrap().is_none(), "agent exited");
    }
    let last_fed = seq;
    let normal = seen_now().answer(last_fed).unwrap();

    // Silence: the watchdog must take over with zero commands carrying the last sequence
    // number, and keep sending them.
    assert!(
        wait_until(Duration::from_secs(20), || seen_now()
            .stale()
            .filter(|(_, c)| c.seq == last_fed)
            .count()
            >= 3),
        "no stale commands after measurements stopped (last fed {last_fed})\n{}",
        agent_log()
    );
    let stale_in_silence = {
        let s = seen_now();
        let after_last: Vec<CmdVel> = s
            .cmds
            .iter()
            .map(|(_, c)| *c)
            .skip_while(|c| *c != normal)
            .skip(1)
            .collect();
        assert!(
            after_last
                .iter()
                .all(|c| c.flags == cmd_flags::STALE && c.seq <= last_fed && c.vel == [0.0; 3]),
            "in silence only zero, stale commands: {after_last:?}"
        );
        after_last.len()
    };
    assert!(stale_in_silence >= 3);

    // Fresh measurements again: normal commands come back at once, and the agent's own
    // count of stale commands is exactly what it sent. Keep feeding (it would go stale
    // again otherwise) until a status (one a second) reports that count.
    let c = feed(last_fed + 1, &mut put_at);
    assert_eq!(c.flags, 0, "fresh measurement answered normally: {c:?}");
    assert!(c.vel != [0.0; 3], "{c:?}");
    let mut seq = last_fed + 1;
    let counted = |s: &Seen| {
        s.statuses
            .last()
            .is_some_and(|st| st.stale_commands == s.stale().count() as u64)
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    while !counted(&seen_now()) {
        if Instant::now() > deadline {
            let s = seen_now();
            panic!(
                "status never matched the stale commands seen: {} seen, last status {:?}",
                s.stale().count(),
                s.statuses.last()
            );
        }
        seq += 1;
        feed(seq, &mut put_at);
    }

    // Not before the limit: every stale command carrying measurement k arrived more than
    // the limit after k was put (see the module comment: delays only add to that gap).
    let s = seen_now();
    for (arrived, c) in s.stale().filter(|(_, c)| c.seq >= 1) {
        let since_put = arrived.duration_since(put_at[c.seq as usize]);
        assert!(
            since_put > STALE_AFTER,
            "stale command for measurement {} only {since_put:?} after it was put (limit {STALE_AFTER:?})",
            c.seq
        );
    }
    assert!(agent.0.try_wait().unwrap().is_none(), "agent exited");
    drop(s);
    drop(router);
}
