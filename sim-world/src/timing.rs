//! Where the world's wall time goes, and how late commands arrive: written to
//! `timing.json` next to `summary.json` (read by `skein bench`).
//!
//! **Per-phase timers** (both clocks): each world step is split into
//! - `sense`: computing every agent's measurement and encoding it;
//! - `publish`: the `put`s of those measurements (the fan-out);
//! - `collect`: waiting for and applying commands (lock-step: until every live agent has
//!   answered; real time: draining what has arrived);
//! - `advance`: integrating the vehicles and publishing ground truth;
//! - `idle`: real time only, sleeping until the next tick.
//!
//! **Command lateness** (real time only). Step `k` has a *scheduled* tick instant
//! `T_k = T_0 + k * period` (the instant tokio's interval was due, not when the world woke
//! up). The world stamps every command with the instant its subscriber callback received
//! it, `R_{i,k}`, before any queueing inside the world. Agent `i`'s lateness for step `k`
//! is `R_{i,k} - T_k`: it includes the world's own wake-up jitter and fan-out (sensing for
//! step `k` is published after `T_k`), the router hops both ways and the agent's compute.
//! It is what a vehicle would see: how long after the instant the measurement describes
//! its new command is in hand.
//!
//! A **missed step** is a pair `(i, k)` where sensing for step `k` was published to agent `i`
//! and no command answering `k` had arrived when the world applied commands at tick `k + 1`
//! (so the vehicle flew step `k + 1` on an older command). `skipped_ticks` counts ticks the
//! world itself overran and skipped (every vehicle misses those).

use std::time::{Duration, Instant};

use serde::Serialize;

#[derive(Debug, Default)]
pub struct PhaseTimers {
    pub sense: Duration,
    pub publish: Duration,
    pub collect: Duration,
    pub advance: Duration,
    pub idle: Duration,
    pub steps: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct PhaseMeansUs {
    pub sense: f64,
    pub publish: f64,
    pub collect: f64,
    pub advance: f64,
    pub idle: f64,
}

impl PhaseTimers {
    pub fn means_us(&self) -> PhaseMeansUs {
        let per = |d: Duration| d.as_secs_f64() * 1e6 / self.steps.max(1) as f64;
        PhaseMeansUs {
            sense: per(self.sense),
            publish: per(self.publish),
            collect: per(self.collect),
            advance: per(self.advance),
            idle: per(self.idle),
        }
    }
}

/// How many recent ticks' scheduled instants are kept to compute lateness.
const RING: usize = 64;

/// Real-time command lateness and missed steps (see the module docs for definitions).
#[derive(Debug)]
pub struct Lateness {
    ticks: [(u64, Option<Instant>); RING],
    /// Lateness of every command answering a published step, in microseconds.
    samples_us: Vec<u32>,
    /// Per tick: when the world woke up, and when it had published every measurement,
    /// both after the scheduled instant, in microseconds.
    wake_us: Vec<u32>,
    fanout_us: Vec<u32>,
    pub missed_steps: u64,
    pub skipped_ticks: u64,
    pub answered_late: u64,
    last_tick: Option<(u64, Instant)>,
    /// Per recent tick: (step, wake-up, fan-out done), microseconds after the schedule.
    phase_ring: [(u64, u32, u32); RING],
    /// The first [`MAX_MISSED_TICKS`] ticks with missed steps, to tell a stall (every agent
    /// missing one tick) from a steady overload.
    missed_ticks: Vec<MissedTick>,
}

/// How many ticks with missed steps the report lists one by one.
const MAX_MISSED_TICKS: usize = 32;

/// One tick some agents missed.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MissedTick {
    pub step: u64,
    /// Agents whose command for `step` had not arrived when the next tick applied commands.
    pub agents: u64,
    /// The world's wake-up and the end of its fan-out for `step`, after the scheduled
    /// tick (NaN when not known).
    pub wake_ms: f64,
    pub fanout_done_ms: f64,
}

impl Default for Lateness {
    fn default() -> Self {
        Lateness {
            ticks: [(0, None); RING],
            samples_us: Vec::new(),
            wake_us: Vec::new(),
            fanout_us: Vec::new(),
            missed_steps: 0,
            skipped_ticks: 0,
            answered_late: 0,
            last_tick: None,
            phase_ring: [(u64::MAX, 0, 0); RING],
            missed_ticks: Vec::new(),
        }
    }
}

impl Lateness {
    /// Step `k` was scheduled at `at`.
    pub fn tick(&mut self, k: u64, at: Instant, period: Duration) {
        if let Some((_, prev)) = self.last_tick {
            let gap = at.saturating_duration_since(prev).as_secs_f64() / period.as_secs_f64();
            if gap > 1.5 {
                self.skipped_ticks += gap.round() as u64 - 1;
            }
        }
        self.last_tick = Some((k, at));
        self.ticks[(k as usize) % RING] = (k, Some(at));
    }

    /// A command answering step `seq` arrived at `received`.
    pub fn command(&mut self, seq: u64, received: Instant, current_step: u64) {
        let (k, at) = self.ticks[(seq as usize) % RING];
        let Some(at) = at.filter(|_| k == seq) else { return };
        let us = received
            .saturating_duration_since(at)
            .as_micros()
            .min(u32::MAX as u128) as u32;
        self.samples_us.push(us);
        if seq + 1 < current_step {
            self.answered_late += 1;
        }
    }

    /// The tick scheduled at `at` woke the world at `woke`; its fan-out ended at `published`.
    pub fn phases(&mut self, k: u64, at: Instant, woke: Instant, published: Instant) {
        let us = |t: Instant| t.saturating_duration_since(at).as_micros().min(u32::MAX as u128) as u32;
        let (w, f) = (us(woke), us(published));
        self.wake_us.push(w);
        self.fanout_us.push(f);
        self.phase_ring[(k as usize) % RING] = (k, w, f);
    }

    /// `count` agents had no command for step `k` when the next tick applied commands.
    pub fn missed(&mut self, k: u64, count: u64) {
        self.missed_steps += count;
        if count > 0 && self.missed_ticks.len() < MAX_MISSED_TICKS {
            let (step, w, f) = self.phase_ring[(k as usize) % RING];
            let ms = |v: u32| if step == k { v as f64 / 1000.0 } else { f64::NAN };
            self.missed_ticks.push(MissedTick {
                step: k,
                agents: count,
                wake_ms: ms(w),
                fanout_done_ms: ms(f),
            });
        }
    }

    pub fn report(&mut self) -> LatenessReport {
        for v in [&mut self.samples_us, &mut self.wake_us, &mut self.fanout_us] {
            v.sort_unstable();
        }
        let q = |v: &[u32], p: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let i = ((v.len() - 1) as f64 * p).round() as usize;
            v[i] as f64 / 1000.0
        };
        let s = &self.samples_us;
        LatenessReport {
            commands: s.len() as u64,
            p50_ms: q(s, 0.5),
            p99_ms: q(s, 0.99),
            max_ms: q(s, 1.0),
            wake_p50_ms: q(&self.wake_us, 0.5),
            wake_p99_ms: q(&self.wake_us, 0.99),
            fanout_done_p50_ms: q(&self.fanout_us, 0.5),
            fanout_done_p99_ms: q(&self.fanout_us, 0.99),
            missed_steps: self.missed_steps,
            skipped_ticks: self.skipped_ticks,
            answered_late: self.answered_late,
            missed_ticks: self.missed_ticks.clone(),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct LatenessReport {
    /// Commands that answered a published step (samples of lateness).
    pub commands: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Where the lateness goes: the world's wake-up after the scheduled tick, and the end
    /// of its fan-out (every measurement put), both after the scheduled tick.
    pub wake_p50_ms: f64,
    pub wake_p99_ms: f64,
    pub fanout_done_p50_ms: f64,
    pub fanout_done_p99_ms: f64,
    pub missed_steps: u64,
    pub skipped_ticks: u64,
    /// Commands that arrived after the tick that should have applied them.
    pub answered_late: u64,
    /// The first ticks with missed steps, one by one.
    pub missed_ticks: Vec<MissedTick>,
}

/// The contents of `timing.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TimingReport {
    pub clock: String,
    pub agents: usize,
    pub rate_hz: f64,
    pub steps: u64,
    pub wall_time_s: f64,
    pub sim_time_s: f64,
    pub steps_per_s: f64,
    pub real_time_factor: f64,
    /// Mean wall time per world step in each phase, microseconds.
    pub phase_us: PhaseMeansUs,
    /// Measurements re-sent after a lost message (lock-step).
    pub resent: u64,
    /// Real time only.
    pub lateness: Option<LatenessReport>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_and_skips() {
        let p = Duration::from_millis(20);
        let t0 = Instant::now();
        let mut l = Lateness::default();
        l.tick(0, t0, p);
        l.command(0, t0 + Duration::from_millis(2), 0);
        l.tick(1, t0 + p, p);
        // Tick 2 skipped.
        l.tick(3, t0 + 3 * p, p);
        l.command(1, t0 + p + Duration::from_millis(4), 3);
        l.command(99, t0, 3); // never scheduled: ignored
        let r = l.report();
        assert_eq!(r.commands, 2);
        assert_eq!(r.skipped_ticks, 1);
        assert_eq!(r.answered_late, 1);
        assert_eq!(r.max_ms, 4.0);
        assert!(r.p50_ms >= 2.0 && r.p50_ms <= 4.0);
    }
}
