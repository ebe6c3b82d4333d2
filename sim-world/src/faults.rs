//! World-side faults scripted in the scenario's `[[faults]]`: the sensing service stalls,
//! loses measurements, or delivers them late. (Process faults, such as killing an agent or
//! restarting the router, are carried out by the launcher: `skein-deploy`'s `faults`.)
//!
//! The faults act on what is *published*, between the sensing model and the bus, so the
//! world's physics and its noise draws are the same with and without them, and a seeded
//! run with faults repeats exactly (the loss draws use their own seeded generator).

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skein_config::scenario::Fault;
use skein_config::Scenario;
use skein_protocol::Sensing;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounters {
    /// Measurements not published because of a `drop_sensing` fault.
    pub dropped: u64,
    /// Steps during which a `stall_sensing` fault published nothing.
    pub stalled_steps: u64,
    /// Measurements published late by a `delay_sensing` fault.
    pub delayed: u64,
}

#[derive(Debug, Clone)]
struct Window {
    from_s: f64,
    until_s: f64,
}

impl Window {
    fn new(at_s: f64, duration_s: Option<f64>) -> Window {
        Window {
            from_s: at_s,
            until_s: duration_s.map_or(f64::INFINITY, |d| at_s + d),
        }
    }
    fn contains(&self, t: f64) -> bool {
        t >= self.from_s - 1e-9 && t < self.until_s - 1e-9
    }
}

pub struct SensingFaults {
    stalls: Vec<Window>,
    drops: Vec<(Window, f64, Vec<u32>)>,
    delays: Vec<(Window, usize)>,
    rng: ChaCha8Rng,
    /// The last few measurements of every agent, newest last (for delays).
    history: Vec<VecDeque<Sensing>>,
    depth: usize,
    pub counters: FaultCounters,
}

impl SensingFaults {
    pub fn new(scenario: &Scenario, dt: f64) -> SensingFaults {
        let mut f = SensingFaults {
            stalls: Vec::new(),
            drops: Vec::new(),
            delays: Vec::new(),
            // Its own stream, so loss draws never shift the world's noise draws.
            rng: ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x5eed_fa17),
            history: vec![VecDeque::new(); scenario.formation.n()],
            depth: 0,
            counters: FaultCounters::default(),
        };
        for fault in &scenario.faults {
            match fault {
                Fault::StallSensing { at_s, duration_s } => {
                    f.stalls.push(Window::new(*at_s, Some(*duration_s)))
                }
                Fault::DropSensing {
                    probability,
                    agents,
                    at_s,
                    duration_s,
                } => f
                    .drops
                    .push((Window::new(*at_s, *duration_s), *probability, agents.clone())),
                Fault::DelaySensing {
                    latency_s,
                    at_s,
                    duration_s,
                } => {
                    let steps = (latency_s / dt).round().max(1.0) as usize;
                    f.depth = f.depth.max(steps);
                    f.delays.push((Window::new(*at_s, *duration_s), steps));
                }
                _ => {}
            }
        }
        f
    }

    pub fn is_empty(&self) -> bool {
        self.stalls.is_empty() && self.drops.is_empty() && self.delays.is_empty()
    }

    /// Whether the sensing service is stalled at mission time `t_s`.
    pub fn stalled(&self, t_s: f64) -> bool {
        self.stalls.iter().any(|w| w.contains(t_s))
    }

    /// What reaches the bus at mission time `t_s`, agent by agent (`sensing[i]` is agent
    /// i's measurement taken for this step, `None` when its sensor produced none now, e.g.
    /// between two samples of a slower sensing rate): `None` for nothing.
    pub fn apply(&mut self, t_s: f64, sensing: Vec<Option<Sensing>>) -> Vec<Option<Sensing>> {
        if self.is_empty() {
            return sensing;
        }
        let stalled = self.stalled(t_s);
        let delay = self
            .delays
            .iter()
            .filter(|(w, _)| w.contains(t_s))
            .map(|(_, d)| *d)
            .max()
            .unwrap_or(0);
        let mut out = Vec::with_capacity(sensing.len());
        for (i, s) in sensing.into_iter().enumerate() {
            let h = &mut self.history[i];
            let Some(s) = s else {
                out.push(None);
                continue;
            };
            if self.depth > 0 {
                h.push_back(s.clone());
                while h.len() > self.depth + 1 {
                    h.pop_front();
                }
            }
            if stalled {
                out.push(None);
                continue;
            }
            // One draw per agent and active drop fault, every step, in a fixed order.
            let mut lost = false;
            for (w, p, agents) in &self.drops {
                if w.contains(t_s) && (agents.is_empty() || agents.contains(&(i as u32))) {
                    lost |= self.rng.gen_bool(*p);
                }
            }
            if lost {
                self.counters.dropped += 1;
                out.push(None);
                continue;
            }
            if delay > 0 {
                // The measurement taken `delay` steps ago (nothing yet at the very start).
                // It is delivered now, so it carries this step's sequence number (the world
                // waits for the answer to this step), and keeps the time it was taken as its
                // stamp, as the sensor's own latency does. With its old number, an agent that
                // answered newer ones would rightly drop it as old.
                let seq = s.seq;
                let late = h
                    .len()
                    .checked_sub(delay + 1)
                    .and_then(|k| h.get(k))
                    .cloned()
                    .map(|old| Sensing { seq, ..old });
                if late.is_some() {
                    self.counters.delayed += 1;
                }
                out.push(late);
                continue;
            }
            out.push(Some(s));
        }
        if stalled {
            self.counters.stalled_steps += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(faults: &str) -> Scenario {
        let dir = std::env::temp_dir().join(format!("skein-faults-{}-{}", std::process::id(), faults.len()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("f.toml"),
            "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'",
        )
        .unwrap();
        std::fs::write(
            dir.join("s.toml"),
            format!("formation='f.toml'\nduration_s=10\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\n[vehicle]\nmax_speed=0.5\nradius=0.1\n{faults}"),
        )
        .unwrap();
        Scenario::load(&dir.join("s.toml")).unwrap()
    }

    fn sensing(step: u64) -> Vec<Sensing> {
        (0..4)
            .map(|i| Sensing {
                directive: Default::default(),
                agent: i,
                seq: step,
                stamp_ns: step,
                neighbors: vec![],
            })
            .collect()
    }

    #[test]
    fn stall_drop_and_delay() {
        let sc = scenario(
            "[[faults]]\nkind='stall_sensing'\nat_s=1.0\nduration_s=0.5\n\
             [[faults]]\nkind='drop_sensing'\nprobability=0.2\nat_s=2.0\nduration_s=10.0\n\
             [[faults]]\nkind='delay_sensing'\nlatency_s=0.1\nat_s=0.0\nduration_s=0.5\n",
        );
        let dt = 0.02;
        let mut f = SensingFaults::new(&sc, dt);
        let mut sent = 0;
        for k in 0..1000u64 {
            let t = k as f64 * dt;
            let out = f.apply(t, sensing(k).into_iter().map(Some).collect());
            if (1.0..1.5).contains(&t) {
                assert!(out.iter().all(Option::is_none), "stalled at {t}");
            }
            if t < 0.5 - 1e-9 {
                // 0.1 s late = 5 steps; nothing at all for the first 5 steps. What arrives
                // was taken 5 steps ago (its stamp) and answers this step (its number).
                for o in &out {
                    assert_eq!(o.as_ref().map(|s| s.stamp_ns), k.checked_sub(5));
                    assert!(o.as_ref().is_none_or(|s| s.seq == k));
                }
            }
            if (2.0..12.0 - 1e-9).contains(&t) {
                sent += out.iter().filter(|o| o.is_some()).count();
            }
        }
        assert_eq!(f.counters.stalled_steps, 25);
        // 500 steps x 4 agents at 20% loss.
        let total = 500 * 4;
        let lost = total - sent;
        assert_eq!(lost as u64, f.counters.dropped);
        assert!((lost as f64 / total as f64 - 0.2).abs() < 0.03, "{lost}/{total}");
        // Seeded: the same scenario loses the same messages.
        let mut g = SensingFaults::new(&sc, dt);
        for k in 0..1000u64 {
            g.apply(k as f64 * dt, sensing(k).into_iter().map(Some).collect());
        }
        assert_eq!(f.counters, g.counters);
    }
}
