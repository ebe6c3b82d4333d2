//! What a long solve shows while it runs: one [`SolverIteration`] per interior-point
//! iteration, with an estimate of the time left, for a spinner on stderr (only when stderr
//! is a terminal, so logs and pipes stay clean) and for callers that keep a trace
//! ([`SolverIteration::json_line`], `skein design --trace`).

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::ipm;

const SHOW_AFTER: Duration = Duration::from_secs(1);

/// The z block's solve time as a fraction of the xy block's, for the time-left estimate
/// while xy runs. Measured with `skein bench-design` (6-NN, BENCHMARKS.md): n = 500 12 s
/// against 38 s. The z Newton systems have about a third of the xy unknowns but the same
/// n x n dense work, so the ratio drifts with n; it is an estimate, shown as one.
const Z_OVER_XY: f64 = 0.3;

/// One interior-point iteration of one block, as seen from the whole design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverIteration {
    /// "xy" or "z".
    pub block: &'static str,
    /// 0-based position of the block among `blocks` solved one after the other.
    pub block_index: usize,
    pub blocks: usize,
    pub ipm: ipm::Iteration,
    /// Seconds since the design started.
    pub elapsed: f64,
    /// Estimated seconds until the design ends (all blocks), when there is enough history.
    pub eta: Option<f64>,
}

impl SolverIteration {
    /// One JSON object on one line (non-finite numbers as null).
    pub fn json_line(&self) -> String {
        let i = &self.ipm;
        let num = |v: f64| {
            if v.is_finite() {
                format!("{v:e}")
            } else {
                "null".to_string()
            }
        };
        format!(
            "{{\"block\":\"{}\",\"iteration\":{},\"t\":{},\"rel_gap\":{},\"bound\":{},\"pinf\":{},\"dinf\":{},\"mu\":{},\
             \"step_primal\":{},\"step_dual\":{},\"block_elapsed_s\":{},\"elapsed_s\":{},\"eta_s\":{},\
             \"schur_s\":{},\"kkt_s\":{},\"dense_s\":{}}}",
            self.block,
            i.iteration,
            num(i.t),
            num(i.rel_gap),
            num(i.bound),
            num(i.pinf),
            num(i.dinf),
            num(i.mu),
            num(i.step_primal),
            num(i.step_dual),
            num(i.elapsed),
            num(self.elapsed),
            self.eta.map_or("null".to_string(), num),
            num(i.time_schur),
            num(i.time_kkt),
            num(i.time_dense),
        )
    }
}

/// Time-left estimate for one block from its (elapsed, gap) history: the gap falls by a
/// roughly constant factor per iteration once the method is in its fast phase, so the
/// recent rate gives the iterations left to `ipm::TOL`, and the recent iterations' pace
/// gives their time. Capped by the iterations the limit allows.
#[derive(Debug, Default)]
pub struct Eta {
    history: Vec<(f64, f64)>,
}

/// Iterations looked back over for the rate and the pace.
const WINDOW: usize = 3;

impl Eta {
    pub fn push(&mut self, elapsed: f64, rel_gap: f64) {
        self.history.push((elapsed, rel_gap));
    }

    /// Seconds left in this block, or None before `WINDOW + 1` iterations.
    pub fn block_left(&self, iterations_allowed: u32) -> Option<f64> {
        let h = &self.history;
        if h.len() <= WINDOW {
            return None;
        }
        let (t0, g0) = h[h.len() - 1 - WINDOW];
        let (t1, g1) = *h.last()?;
        let pace = (t1 - t0) / WINDOW as f64;
        if !(g1 > 0.0 && g0 > 0.0 && pace >= 0.0) {
            return None;
        }
        // Decades of gap per iteration; a floor keeps a stall from promising forever.
        let rate = ((g0.log10() - g1.log10()) / WINDOW as f64).max(0.1);
        let decades = (g1 / ipm::TOL).log10().max(0.0);
        let done = (h.len() - 1) as f64;
        let left = ((decades / rate).ceil() + 1.0).min((iterations_allowed as f64 - done).max(0.0));
        Some(left * pace)
    }

    /// Seconds left in the whole design: this block, plus (while the xy block runs) the z
    /// block estimated from this block's projected total.
    pub fn design_left(&self, block_index: usize, blocks: usize, iterations_allowed: u32) -> Option<f64> {
        let left = self.block_left(iterations_allowed)?;
        let later = if block_index + 1 < blocks {
            let total = self.history.last()?.0 + left;
            Z_OVER_XY * total * (blocks - block_index - 1) as f64
        } else {
            0.0
        };
        Some(left + later)
    }
}

pub struct Progress {
    enabled: bool,
    start: Instant,
    bar: Option<ProgressBar>,
}

impl Progress {
    pub fn new(enabled: bool) -> Progress {
        Progress {
            enabled: enabled && std::io::stderr().is_terminal(),
            start: Instant::now(),
            bar: None,
        }
    }

    /// One solver iteration finished.
    pub fn tick(&mut self, ev: &SolverIteration) {
        if !self.enabled {
            return;
        }
        if self.bar.is_none() && self.start.elapsed() >= SHOW_AFTER {
            let bar = ProgressBar::new_spinner();
            bar.set_style(
                ProgressStyle::with_template("{spinner} designing gains [{elapsed}] {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar.enable_steady_tick(Duration::from_millis(120));
            self.bar = Some(bar);
        }
        if let Some(bar) = &self.bar {
            bar.set_message(message(ev));
        }
    }

    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The spinner's text: block, iteration, gap, the block's LMI level so far, time left.
pub fn message(ev: &SolverIteration) -> String {
    let i = &ev.ipm;
    let left = match ev.eta {
        Some(s) => format!(", about {} left", clock(s)),
        None => String::new(),
    };
    format!(
        "{} block ({}/{}), iteration {}, gap {:.1e}, t {:.6}{left}",
        ev.block,
        ev.block_index + 1,
        ev.blocks,
        i.iteration,
        i.rel_gap,
        i.t
    )
}

/// 75 -> "1m15s", 4000 -> "1h06m".
pub fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iteration(iteration: u32, rel_gap: f64) -> ipm::Iteration {
        ipm::Iteration {
            iteration,
            t: 0.5,
            rel_gap,
            bound: f64::INFINITY,
            pinf: 1e-3,
            dinf: 0.0,
            mu: 1e-4,
            step_primal: 0.9,
            step_dual: 1.0,
            elapsed: 2.0,
            time_schur: 0.5,
            time_kkt: 1.0,
            time_dense: 0.5,
        }
    }

    /// A gap falling one decade per 2-second iteration from 1e-2 needs 8 more decades to
    /// 1e-10: 8 iterations + 1 for the final look, 18 s; the xy block adds 0.3 x its total.
    #[test]
    fn eta_follows_the_recent_rate_and_pace() {
        let mut e = Eta::default();
        for k in 0..4 {
            assert_eq!(e.block_left(80), None, "too little history");
            e.push(2.0 * k as f64, 10f64.powi(1 - k));
        }
        assert_eq!(e.block_left(80), Some(18.0));
        assert_eq!(e.design_left(1, 2, 80), Some(18.0));
        assert!((e.design_left(0, 2, 80).unwrap() - (18.0 + 0.3 * (6.0 + 18.0))).abs() < 1e-12);
        // The iteration limit caps it: 5 allowed, 3 done.
        assert_eq!(e.block_left(5), Some(4.0));
    }

    #[test]
    fn trace_lines_are_json_with_nulls_for_non_finite_numbers() {
        let ev = SolverIteration {
            block: "xy",
            block_index: 0,
            blocks: 2,
            ipm: iteration(7, 3e-5),
            elapsed: 2.5,
            eta: None,
        };
        let line = ev.json_line();
        assert!(!line.contains('\n'));
        assert!(line.starts_with("{\"block\":\"xy\",\"iteration\":7,"), "{line}");
        assert!(
            line.contains("\"bound\":null") && line.contains("\"eta_s\":null"),
            "{line}"
        );
        assert!(line.contains("\"rel_gap\":3e-5"), "{line}");
        assert_eq!(
            message(&ev),
            "xy block (1/2), iteration 7, gap 3.0e-5, t 0.500000"
        );
        assert_eq!(clock(75.0), "1m15s");
        assert_eq!(clock(4000.0), "1h06m");
        assert_eq!(clock(9.4), "9s");
    }
}
