//! The control step (law, saturation, avoidance in every mode) allocates nothing: checked
//! with a counting global allocator around many steps on scenes that exercise every path
//! (free, turned, stopped, inside a safety region).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use skein_agent::avoid::{AvoidOptions, Mode};
use skein_agent::control::{Controller, LawOptions};
use skein_config::{AgentGains, NeighborGain};
use skein_protocol::{cmd_flags, Measurement};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only this test's thread is counted (the test harness allocates on its own threads).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn control_step_does_not_allocate() {
    let nb = |id| NeighborGain {
        id,
        a: 0.4,
        b: 0.1,
        c: 0.3,
        distance: 1.0,
        dz: 0.0,
    };
    let row = AgentGains {
        id: 0,
        neighbors: (1..6).map(nb).collect(),
    };
    let law = LawOptions {
        k_d: 0.2,
        k_v: 0.2,
        vertical_term: true,
        max_speed: 0.5,
        goal_gain: 0.6,
    };
    let scenes: Vec<Vec<Measurement>> = vec![
        vec![Measurement {
            id: 1,
            rel: [2.0, 0.0, 0.0],
        }],
        vec![
            Measurement {
                id: 1,
                rel: [0.5, 0.0, 0.0],
            },
            Measurement {
                id: 2,
                rel: [0.3, -0.4, 0.1],
            },
            Measurement {
                id: 7,
                rel: [-0.2, 0.5, 0.0],
            },
        ],
        (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 3.0;
                Measurement {
                    id: k + 1,
                    rel: [0.5 * a.cos(), 0.5 * a.sin(), 0.0],
                }
            })
            .collect(),
        vec![Measurement {
            id: 3,
            rel: [0.1, 0.1, -0.55],
        }],
    ];
    let mut flags_seen = 0u8;
    for mode in [Mode::Cylinder, Mode::Grid { headings: 50 }, Mode::Sphere] {
        let c = Controller::new(&row, law)
            .with_avoidance(AvoidOptions {
                mode,
                ..AvoidOptions::paper()
            })
            .with_swarm_size(8);
        let before = ALLOCS.load(Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        for _ in 0..1000 {
            for s in &scenes {
                let cmd = std::hint::black_box(c.step(std::hint::black_box(s)));
                flags_seen |= cmd.flags;
            }
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCS.load(Ordering::Relaxed);
        assert_eq!(
            after - before,
            0,
            "{mode:?}: {} allocations in 4000 steps",
            after - before
        );
    }
    assert_eq!(
        flags_seen,
        cmd_flags::AVOIDING | cmd_flags::BLOCKED,
        "every path ran"
    );
}
