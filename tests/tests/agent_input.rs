//! A real agent process under bad input, over a real Zenoh router on loopback.

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skein_bus::zenoh;
use skein_protocol::{decode, encode, AgentStatus, CmdVel, Keys, Measurement, Sensing};
use skein_tests::*;
use zenoh::Wait;

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn agent_drops_garbage_and_keeps_answering() {
    let dir = scratch("agent-garbage");
    let gains = pyramid_gains(&dir);
    let (_rt, endpoint, router) = loopback_router();
    let keys = Keys::new("garbage").unwrap();

    let cmds: Arc<Mutex<Vec<CmdVel>>> = Arc::default();
    let status: Arc<Mutex<Option<AgentStatus>>> = Arc::default();
    let (c2, s2) = (cmds.clone(), status.clone());
    let _cmd_sub = router
        .declare_subscriber(keys.cmd_vel(2))
        .callback(move |s| {
            if let Ok(c) = decode::<CmdVel>(&s.payload().to_bytes()) {
                c2.lock().unwrap().push(c);
            }
        })
        .wait()
        .unwrap();
    let _status_sub = router
        .declare_subscriber(keys.status(2))
        .callback(move |s| {
            if let Ok(st) = decode::<AgentStatus>(&s.payload().to_bytes()) {
                *s2.lock().unwrap() = Some(st);
            }
        })
        .wait()
        .unwrap();
    let alive = Arc::new(Mutex::new(false));
    let a2 = alive.clone();
    let _alive_sub = router
        .liveliness()
        .declare_subscriber(keys.alive(2))
        .history(true)
        .callback(move |s| {
            *a2.lock().unwrap() = s.kind() == zenoh::sample::SampleKind::Put;
        })
        .wait()
        .unwrap();

    let mut agent = Kill(
        Command::new(bin("skein-agent"))
            .args([
                "--id",
                "2",
                "--gains",
                gains.to_str().unwrap(),
                "--connect",
                &endpoint,
                "--swarm",
                "garbage",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    assert!(
        wait_until(Duration::from_secs(20), || *alive.lock().unwrap()),
        "agent never came alive"
    );

    let sensing = keys.sensing(2);
    let put = |bytes: Vec<u8>| router.put(&sensing, bytes).wait().unwrap();
    let valid = |seq: u64| {
        encode(&Sensing {
            directive: Default::default(),
            agent: 2,
            seq,
            stamp_ns: seq,
            neighbors: vec![
                Measurement {
                    id: 0,
                    rel: [-1.0, 1.0, 0.0],
                },
                Measurement {
                    id: 4,
                    rel: [-0.5, 0.5, 1.0],
                },
            ],
        })
    };
    let answered = |seq: u64| cmds.lock().unwrap().iter().any(|c| c.seq == seq && c.flags == 0);
    let nan = |agent: u32, x: f64| {
        encode(&Sensing {
            directive: Default::default(),
            agent,
            seq: 2,
            stamp_ns: 0,
            neighbors: vec![Measurement {
                id: 0,
                rel: [x, 0.0, 0.0],
            }],
        })
    };
    let v = valid(1);
    let mut other_version = v.clone();
    other_version[0] = 9;
    let bad: Vec<(&str, Vec<u8>)> = vec![
        ("garbage", b"\xff\xfe garbage \x00".to_vec()),
        ("truncated", v[..v.len() / 2].to_vec()),
        ("oversized", vec![1u8; 100_000]),
        ("other protocol version", other_version),
        ("NaN", nan(2, f64::NAN)),
        ("huge", nan(2, 1e300)),
        ("addressed to agent 3", nan(3, 1.0)),
        (
            "duplicate neighbour",
            encode(&Sensing {
                directive: Default::default(),
                agent: 2,
                seq: 4,
                stamp_ns: 0,
                neighbors: vec![
                    Measurement { id: 0, rel: [1.0; 3] },
                    Measurement { id: 0, rel: [2.0; 3] },
                ],
            }),
        ),
        (
            "unknown neighbour",
            encode(&Sensing {
                directive: Default::default(),
                agent: 2,
                seq: 3,
                stamp_ns: 0,
                neighbors: vec![Measurement {
                    id: 77,
                    rel: [1.0; 3],
                }],
            }),
        ),
    ];
    // Each bad payload is followed by a valid measurement, which must still be answered
    // (echoing its sequence number). Waiting for that answer also paces the puts, so the
    // agent's small latest-value queue never overwrites a bad payload before it is seen.
    // A large bad payload travels in fragments and can land after the valid one, which it
    // then replaces in that queue; so the valid one is sent again until answered, as the
    // lock-step world re-sends (a repeat is answered with the same command and counted as
    // a repeat, not as a second answer).
    let mut resends = 0;
    for (k, (what, bytes)) in bad.into_iter().enumerate() {
        let seq = 100 + k as u64;
        put(bytes);
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        put(valid(seq));
        let mut ok = wait_until(Duration::from_millis(250), || answered(seq));
        while !ok && std::time::Instant::now() < deadline {
            resends += 1;
            put(valid(seq));
            ok = wait_until(Duration::from_millis(250), || answered(seq));
        }
        assert!(ok, "no answer after a {what} payload");
        assert!(
            agent.0.try_wait().unwrap().is_none(),
            "agent died after a {what} payload"
        );
    }
    let cmd = *cmds
        .lock()
        .unwrap()
        .iter()
        .find(|c| c.seq == 108 && c.flags == 0)
        .unwrap();
    assert!(cmd.vel.iter().all(|x| x.is_finite()));

    // Its counters saw every class, exactly.
    let counted = |s: &AgentStatus| {
        s.dropped_malformed == 3 && s.dropped_version == 1 && s.dropped_invalid == 5 && s.answered == 9
    };
    assert!(
        wait_until(Duration::from_secs(5), || status
            .lock()
            .unwrap()
            .as_ref()
            .is_some_and(counted)),
        "status counters: {:?}",
        status.lock().unwrap()
    );
    // An older sequence number is dropped; the latest one again (a retry after a lost
    // answer) gets the very same command, not a new computation from the new content.
    let before = cmds.lock().unwrap().iter().filter(|c| c.flags == 0).count();
    put(valid(106));
    put(encode(&Sensing {
        directive: Default::default(),
        agent: 2,
        seq: 108,
        stamp_ns: 0,
        neighbors: vec![Measurement { id: 1, rel: [9.0; 3] }],
    }));
    put(valid(200));
    assert!(wait_until(Duration::from_secs(5), || answered(200)));
    let got: Vec<CmdVel> = cmds
        .lock()
        .unwrap()
        .iter()
        .filter(|c| c.flags == 0)
        .copied()
        .collect();
    assert_eq!(
        got.len(),
        before + 2,
        "106 dropped, 108 re-answered, 200 answered: {got:?}"
    );
    assert_eq!(got[before], cmd, "the retry of 108 got the original answer");
    assert!(
        wait_until(Duration::from_secs(5), || status
            .lock()
            .unwrap()
            .as_ref()
            // The one deliberate retry, plus any re-send above that reached the agent after
            // its first copy had been answered.
            .is_some_and(
                |s| s.dropped_old == 1 && (1..=1 + resends).contains(&s.repeats)
            )),
        "status counters: {:?}",
        status.lock().unwrap()
    );
    drop(router);
}
