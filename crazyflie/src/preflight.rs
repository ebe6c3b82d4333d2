//! Preflight: what must hold before the bridge lets a radio's vehicles take off. Pure: the
//! bridge ([`crate::core`]) and `skein preflight` (the operator's view, a read-only client
//! of the bus) feed it what they hear and get the same verdicts from the same code.
//!
//! Per vehicle, six checks, each [`Verdict::Pass`], [`Verdict::Warn`] (flies, but look at
//! it) or [`Verdict::Fail`] (no take-off):
//!
//! | check | pass | warn | fail |
//! |---|---|---|---|
//! | `mocap-rate` | the body's tracked samples per second in `mocap_rate_hz` (80-120) | – | outside, no frames, or under half a window of them |
//! | `tracking` | in every frame of the window, not occluded | occluded in some | not in the frames, or occluded in the latest |
//! | `latency` | echo round trip below `latency_warn_ms` | below `latency_max_ms` | above, no answer, link down |
//! | `link-quality` | ACK rate above `link_quality_warn` (radio links only; n/a on UDP) | above `link_quality_min` | below, or a radio link without statistics |
//! | `battery` | `pm.vbat` at least `battery_margin_v` above the warning (3.8 V) | within the margin | below the warning (the bridge's take-off minimum; critical is 3.7 V), out of range, none |
//! | `supervisor` | can fly; not tumbled, locked or crashed | flying while the bridge waits to take off | otherwise, or no reading |
//!
//! The mocap rate is counted on the mocap system's own clock (`timestamp_us`) over the
//! frames that *arrived* in the last `window_s`: frames lost on the way lower it, a burst
//! after a stall on a loaded host does not raise it. A stream whose timestamps do not
//! increase is timed by arrival instead.

use std::collections::VecDeque;
use std::fmt;

use skein_protocol::MocapFrame;

/// Supervisor bits (`crazyflie-lib`'s `SupervisorInfo`).
pub const SUP_CAN_FLY: u16 = 1 << 3;
pub const SUP_IS_FLYING: u16 = 1 << 4;
pub const SUP_IS_TUMBLED: u16 = 1 << 5;
pub const SUP_IS_LOCKED: u16 = 1 << 6;
pub const SUP_IS_CRASHED: u16 = 1 << 7;

/// The thresholds (the bridge file's `[preflight]`).
#[derive(Debug, Clone, PartialEq)]
pub struct PreflightLimits {
    /// The bridge takes off only once every check of every vehicle of the radio passes.
    pub required: bool,
    pub mocap_rate_hz: [f64; 2],
    /// The window the mocap rate is counted over (s).
    pub window_s: f64,
    /// The newest frame may be this old (s) for the rate to count.
    pub mocap_max_age_s: f64,
    pub latency_warn_ms: f64,
    pub latency_max_ms: f64,
    pub link_quality_warn: f64,
    pub link_quality_min: f64,
    /// Battery: at least this much above the warning voltage, or a warning (V).
    pub battery_margin_v: f64,
    /// The link's numbers (echo, statistics, supervisor) may be this old (s).
    pub stats_max_age_s: f64,
}

impl Default for PreflightLimits {
    fn default() -> Self {
        PreflightLimits {
            required: true,
            mocap_rate_hz: [80.0, 120.0],
            window_s: 1.0,
            mocap_max_age_s: 0.2,
            latency_warn_ms: 30.0,
            latency_max_ms: 100.0,
            link_quality_warn: 0.9,
            link_quality_min: 0.7,
            battery_margin_v: 0.1,
            stats_max_age_s: 3.5,
        }
    }
}

impl PreflightLimits {
    pub fn check(&self) -> Result<(), String> {
        let [lo, hi] = self.mocap_rate_hz;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
            return Err(format!("mocap_rate_hz = [{lo}, {hi}]: need 0 < min < max"));
        }
        for (name, x) in [
            ("window_s", self.window_s),
            ("mocap_max_age_s", self.mocap_max_age_s),
            ("latency_warn_ms", self.latency_warn_ms),
            ("latency_max_ms", self.latency_max_ms),
            ("stats_max_age_s", self.stats_max_age_s),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(format!("{name} = {x}: must be positive and finite"));
            }
        }
        if self.window_s > 60.0 {
            return Err("window_s must be at most 60 s".into());
        }
        if self.latency_warn_ms > self.latency_max_ms {
            return Err("latency_warn_ms must not exceed latency_max_ms".into());
        }
        let (w, m) = (self.link_quality_warn, self.link_quality_min);
        if !((0.0..=1.0).contains(&m) && (0.0..=1.0).contains(&w) && m <= w) {
            return Err("link quality: need 0 <= link_quality_min <= link_quality_warn <= 1".into());
        }
        if !(self.battery_margin_v.is_finite() && self.battery_margin_v >= 0.0) {
            return Err("battery_margin_v must be zero or positive".into());
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    Pass,
    Warn,
    Fail,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Warn => "WARN",
            Verdict::Fail => "FAIL",
        }
    }
}

/// One check's outcome: the measured value as people read it, and why if not a pass.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: &'static str,
    pub verdict: Verdict,
    pub value: String,
    pub why: String,
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}: {}", self.verdict.name(), self.name, self.value)?;
        if !self.why.is_empty() {
            write!(f, " ({})", self.why)?;
        }
        Ok(())
    }
}

fn check(name: &'static str, verdict: Verdict, value: impl Into<String>, why: impl Into<String>) -> Check {
    Check {
        name,
        verdict,
        value: value.into(),
        why: why.into(),
    }
}

/// The check names, in table order.
pub const CHECKS: [&str; 6] = [
    "mocap-rate",
    "tracking",
    "latency",
    "link-quality",
    "battery",
    "supervisor",
];

/// How one body looked over the window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyEstimate {
    /// Frames that arrived in the window, and the mocap-clock time they span (s).
    pub frames: usize,
    pub span_s: f64,
    /// Of them: the body tracked (listed, not occluded) / listed but occluded.
    pub tracked: usize,
    pub occluded: usize,
    /// The body in the newest frame: tracked.
    pub tracked_now: bool,
    /// Seconds since the newest frame arrived.
    pub age_s: Option<f64>,
}

impl BodyEstimate {
    /// Tracked samples per second, once the window holds enough frames.
    pub fn rate_hz(&self, min_span_s: f64) -> Option<f64> {
        (self.frames >= 2 && self.span_s >= min_span_s && self.span_s > 0.0)
            .then(|| (self.frames - 1) as f64 / self.span_s * self.tracked as f64 / self.frames as f64)
    }
}

#[derive(Debug, Clone)]
struct Sample {
    arrival_s: f64,
    stamp_s: f64,
    /// Per expected body: 0 absent, 1 occluded, 2 tracked.
    bodies: Vec<u8>,
}

/// The recent frames, as far as the expected bodies go.
#[derive(Debug, Clone)]
pub struct MocapWindow {
    bodies: Vec<String>,
    window_s: f64,
    samples: VecDeque<Sample>,
}

impl MocapWindow {
    pub fn new(bodies: Vec<String>, window_s: f64) -> MocapWindow {
        MocapWindow {
            bodies,
            window_s,
            samples: VecDeque::new(),
        }
    }

    pub fn bodies(&self) -> &[String] {
        &self.bodies
    }

    /// A frame arrived at `arrival_s` (the receiver's monotonic clock).
    pub fn push(&mut self, f: &MocapFrame, arrival_s: f64) {
        let stamp_s = f.timestamp_us as f64 * 1e-6;
        if self.samples.back().is_some_and(|s| stamp_s < s.stamp_s) {
            // The mocap system restarted: its clock starts again.
            self.samples.clear();
        }
        let bodies = self
            .bodies
            .iter()
            .map(|name| match f.bodies.iter().find(|b| &b.name == name) {
                None => 0,
                Some(b) if b.occluded || !b.position.iter().all(|x| x.is_finite()) => 1,
                Some(_) => 2,
            })
            .collect();
        self.samples.push_back(Sample {
            arrival_s,
            stamp_s,
            bodies,
        });
        self.trim(arrival_s);
    }

    fn trim(&mut self, now_s: f64) {
        while self
            .samples
            .front()
            .is_some_and(|s| s.arrival_s <= now_s - self.window_s)
        {
            self.samples.pop_front();
        }
    }

    /// Body `i` (index into the expected bodies) as of `now_s`.
    pub fn body(&self, i: usize, now_s: f64) -> BodyEstimate {
        let recent: Vec<&Sample> = self
            .samples
            .iter()
            .filter(|s| s.arrival_s > now_s - self.window_s)
            .collect();
        let (Some(first), Some(last)) = (recent.first(), recent.last()) else {
            return BodyEstimate {
                age_s: self.samples.back().map(|s| now_s - s.arrival_s),
                ..Default::default()
            };
        };
        let by_clock = last.stamp_s - first.stamp_s;
        let increasing = recent.windows(2).all(|w| w[1].stamp_s > w[0].stamp_s);
        let span_s = if increasing && by_clock > 0.0 {
            by_clock
        } else {
            last.arrival_s - first.arrival_s
        };
        let state = |s: &Sample| s.bodies.get(i).copied().unwrap_or(0);
        BodyEstimate {
            frames: recent.len(),
            span_s,
            tracked: recent.iter().filter(|s| state(s) == 2).count(),
            occluded: recent.iter().filter(|s| state(s) == 1).count(),
            tracked_now: state(last) == 2,
            age_s: Some(now_s - last.arrival_s),
        }
    }
}

/// What one vehicle's checks look at. `None`: nothing heard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    pub mocap: BodyEstimate,
    pub link_up: bool,
    pub vbat: Option<f64>,
    pub latency_ms: Option<f64>,
    pub link_quality: Option<f64>,
    /// A radio link (it has ACK statistics); UDP links have none.
    pub quality_expected: bool,
    pub supervisor: Option<u16>,
    /// Age of the link's numbers (s), when the caller knows it.
    pub stats_age_s: Option<f64>,
    /// The bridge has the vehicle on the ground, waiting to take off.
    pub on_ground: bool,
}

/// The battery thresholds the bridge's envelope uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    pub warning_v: f64,
    pub critical_v: f64,
}

/// Every check of one vehicle, in [`CHECKS`] order.
pub fn evaluate(l: &PreflightLimits, battery: Battery, v: &Inputs) -> Vec<Check> {
    use Verdict::*;
    let mut out = Vec::with_capacity(CHECKS.len());
    let m = &v.mocap;
    let [lo, hi] = l.mocap_rate_hz;
    let stale = m.age_s.is_none_or(|a| a > l.mocap_max_age_s);
    out.push(match m.rate_hz(l.window_s / 2.0) {
        _ if m.frames == 0 => check(
            "mocap-rate",
            Fail,
            "-",
            match m.age_s {
                None => "no mocap frame received".to_owned(),
                Some(a) => format!("no mocap frame for {a:.1} s"),
            },
        ),
        _ if stale => check(
            "mocap-rate",
            Fail,
            "-",
            format!("no mocap frame for {:.2} s", m.age_s.unwrap_or(f64::INFINITY)),
        ),
        None => check(
            "mocap-rate",
            Fail,
            "-",
            format!("only {:.2} s of frames so far", m.span_s),
        ),
        Some(r) if !(lo..=hi).contains(&r) => check(
            "mocap-rate",
            Fail,
            format!("{r:.1} Hz"),
            format!("outside {lo}-{hi} Hz"),
        ),
        Some(r) => check("mocap-rate", Pass, format!("{r:.1} Hz"), ""),
    });
    out.push(if m.frames == 0 {
        check("tracking", Fail, "-", "no mocap frame")
    } else if m.tracked == 0 && m.occluded == 0 {
        check("tracking", Fail, "missing", "the body is in no mocap frame")
    } else if !m.tracked_now {
        check("tracking", Fail, "occluded", "occluded in the latest frame")
    } else if m.tracked < m.frames {
        check(
            "tracking",
            Warn,
            format!("{}/{}", m.tracked, m.frames),
            format!(
                "occluded or missing in {} of {} frames",
                m.frames - m.tracked,
                m.frames
            ),
        )
    } else {
        check("tracking", Pass, format!("{}/{}", m.tracked, m.frames), "")
    });
    let stats_stale = v.stats_age_s.is_some_and(|a| a > l.stats_max_age_s);
    let link_problem = if !v.link_up {
        Some("link down".to_owned())
    } else if stats_stale {
        Some(format!(
            "link numbers {:.1} s old",
            v.stats_age_s.unwrap_or(f64::INFINITY)
        ))
    } else {
        None
    };
    out.push(match (&link_problem, v.latency_ms) {
        (Some(p), _) => check("latency", Fail, "-", p.clone()),
        (None, None) => check("latency", Fail, "-", "no answer to the echo ping"),
        (None, Some(ms)) if ms.is_nan() || ms > l.latency_max_ms => check(
            "latency",
            Fail,
            format!("{ms:.1} ms"),
            format!("above {} ms", l.latency_max_ms),
        ),
        (None, Some(ms)) if ms > l.latency_warn_ms => check(
            "latency",
            Warn,
            format!("{ms:.1} ms"),
            format!("above {} ms", l.latency_warn_ms),
        ),
        (None, Some(ms)) => check("latency", Pass, format!("{ms:.1} ms"), ""),
    });
    out.push(match (&link_problem, v.link_quality) {
        (Some(p), _) => check("link-quality", Fail, "-", p.clone()),
        (None, None) if v.quality_expected => {
            check("link-quality", Fail, "-", "no link statistics from the radio")
        }
        (None, None) => check("link-quality", Pass, "n/a", ""),
        (None, Some(q)) if q.is_nan() || q < l.link_quality_min => check(
            "link-quality",
            Fail,
            format!("{:.0}%", q * 100.0),
            format!("below {:.0}%", l.link_quality_min * 100.0),
        ),
        (None, Some(q)) if q < l.link_quality_warn => check(
            "link-quality",
            Warn,
            format!("{:.0}%", q * 100.0),
            format!("below {:.0}%", l.link_quality_warn * 100.0),
        ),
        (None, Some(q)) => check("link-quality", Pass, format!("{:.0}%", q * 100.0), ""),
    });
    out.push(match v.vbat {
        None => check("battery", Fail, "-", "no pm.vbat reading"),
        Some(b) if !(2.5..=4.5).contains(&b) => check(
            "battery",
            Fail,
            format!("{b:.2} V"),
            "outside 2.5-4.5 V: a broken reading",
        ),
        Some(b) if b < battery.critical_v => check(
            "battery",
            Fail,
            format!("{b:.2} V"),
            format!("below the {} V critical level", battery.critical_v),
        ),
        Some(b) if b < battery.warning_v => check(
            "battery",
            Fail,
            format!("{b:.2} V"),
            format!(
                "below the {} V warning level (the take-off minimum)",
                battery.warning_v
            ),
        ),
        Some(b) if b < battery.warning_v + l.battery_margin_v => check(
            "battery",
            Warn,
            format!("{b:.2} V"),
            format!(
                "within {} V of the {} V warning level",
                l.battery_margin_v, battery.warning_v
            ),
        ),
        Some(b) => check("battery", Pass, format!("{b:.2} V"), ""),
    });
    out.push(match (&link_problem, v.supervisor) {
        (Some(p), _) => check("supervisor", Fail, "-", p.clone()),
        (None, None) => check("supervisor", Fail, "-", "no supervisor reading"),
        (None, Some(bits)) => {
            let value = format!("{bits:#06x}");
            let why = if bits & SUP_IS_CRASHED != 0 {
                "crashed"
            } else if bits & SUP_IS_LOCKED != 0 {
                "locked (emergency stop): restart the vehicle"
            } else if bits & SUP_IS_TUMBLED != 0 {
                "tumbled"
            } else if bits & SUP_CAN_FLY == 0 {
                "not ready to fly (not armed?)"
            } else {
                ""
            };
            if !why.is_empty() {
                check("supervisor", Fail, value, why)
            } else if v.on_ground && bits & SUP_IS_FLYING != 0 {
                // Already in the air while the bridge has it waiting (a bridge restarted
                // in flight, or a test that starts its vehicles hovering): the take-off
                // command will find it flying.
                check("supervisor", Warn, value, "flying before the bridge's take-off")
            } else {
                check("supervisor", Pass, value, "")
            }
        }
    });
    out
}

/// The worst verdict of some checks (a pass when there are none).
pub fn worst(checks: &[Check]) -> Verdict {
    checks.iter().map(|c| c.verdict).max().unwrap_or(Verdict::Pass)
}

/// The first failed check, for the bridge's waiting reason (`preflight-<check>`).
pub fn first_failure(checks: &[Check]) -> Option<&Check> {
    checks.iter().find(|c| c.verdict == Verdict::Fail)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::MocapBody;

    const BATTERY: Battery = Battery {
        warning_v: 3.8,
        critical_v: 3.7,
    };

    fn frame(n: u64, stamp_s: f64, bodies: &[(&str, bool)]) -> MocapFrame {
        MocapFrame {
            frame_number: n,
            timestamp_us: (stamp_s * 1e6).round() as u64,
            latency_us: 0,
            bodies: bodies
                .iter()
                .map(|&(name, occluded)| MocapBody {
                    name: name.into(),
                    position: [0.0, 0.0, 0.0],
                    quaternion: [0.0, 0.0, 0.0, 1.0],
                    occluded,
                })
                .collect(),
        }
    }

    /// `secs` of frames at `hz` on the mocap clock, arriving at `arrival(k)`.
    fn stream(
        w: &mut MocapWindow,
        hz: f64,
        secs: f64,
        arrival: impl Fn(usize, f64) -> f64,
        bodies: impl Fn(usize) -> Vec<(&'static str, bool)>,
    ) -> f64 {
        let n = (secs * hz) as usize;
        let mut last = 0.0;
        for k in 0..n {
            let t = k as f64 / hz;
            last = arrival(k, t);
            w.push(&frame(k as u64, t, &bodies(k)), last);
        }
        last
    }

    fn healthy() -> Inputs {
        Inputs {
            mocap: BodyEstimate {
                frames: 100,
                span_s: 0.99,
                tracked: 100,
                occluded: 0,
                tracked_now: true,
                age_s: Some(0.005),
            },
            link_up: true,
            vbat: Some(4.1),
            latency_ms: Some(2.0),
            link_quality: Some(0.98),
            quality_expected: true,
            supervisor: Some(SUP_CAN_FLY),
            stats_age_s: Some(0.5),
            on_ground: true,
        }
    }

    fn verdict_of(l: &PreflightLimits, v: &Inputs, name: &str) -> (Verdict, String) {
        let c = evaluate(l, BATTERY, v);
        let c = c.iter().find(|c| c.name == name).unwrap();
        (c.verdict, c.why.clone())
    }

    #[test]
    fn the_rate_is_counted_on_the_mocap_clock_per_tracked_body() {
        let mut w = MocapWindow::new(vec!["cf1".into(), "cf2".into(), "cf3".into()], 1.0);
        // 100 Hz for 3 s; cf2 occluded every other frame; cf3 never in the frames.
        let now = stream(
            &mut w,
            100.0,
            3.0,
            |_, t| t,
            |k| vec![("cf1", false), ("cf2", k % 2 == 0)],
        );
        let r1 = w.body(0, now).rate_hz(0.5).unwrap();
        assert!((r1 - 100.0).abs() < 0.5, "{r1}");
        let r2 = w.body(1, now).rate_hz(0.5).unwrap();
        assert!((r2 - 50.0).abs() < 1.0, "{r2}");
        let b3 = w.body(2, now);
        assert_eq!((b3.tracked, b3.occluded), (0, 0));
        assert_eq!(b3.rate_hz(0.5), Some(0.0));
        // The window is one second of arrivals, not the whole stream.
        assert!(
            (95..=101).contains(&w.body(0, now).frames),
            "{:?}",
            w.body(0, now)
        );
    }

    #[test]
    fn bursts_after_a_stall_do_not_change_the_rate_but_lost_frames_do() {
        let body = |_| vec![("cf1", false)];
        // A loaded host: every tenth of a second nothing arrives, then the frames in a
        // burst (the same instant). On the mocap clock they are still 100 Hz.
        let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
        let now = stream(&mut w, 100.0, 2.0, |_, t| (t * 10.0).ceil() / 10.0 + 0.001, body);
        let r = w.body(0, now).rate_hz(0.5).unwrap();
        assert!((r - 100.0).abs() < 1.0, "bursts: {r}");
        // One frame in three lost on the way: about 67 Hz.
        let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
        let mut now = 0.0;
        for k in 0..300u64 {
            let t = k as f64 / 100.0;
            now = t;
            if k % 3 != 0 {
                w.push(&frame(k, t, &body(0)), t);
            }
        }
        let r = w.body(0, now).rate_hz(0.5).unwrap();
        assert!((r - 66.7).abs() < 2.0, "lost frames: {r}");
    }

    #[test]
    fn a_stream_without_a_clock_is_timed_by_arrival_and_a_restart_starts_over() {
        let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
        for k in 0..200u64 {
            let mut f = frame(k, 0.0, &[("cf1", false)]);
            f.timestamp_us = 0;
            w.push(&f, k as f64 / 50.0);
        }
        let r = w.body(0, 199.0 / 50.0).rate_hz(0.5).unwrap();
        assert!((r - 50.0).abs() < 1.0, "{r}");
        // Timestamps going back: the old frames no longer count.
        let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
        stream(&mut w, 100.0, 0.9, |_, t| t, |_| vec![("cf1", false)]);
        w.push(&frame(0, 0.0, &[("cf1", false)]), 0.9);
        assert_eq!(w.body(0, 0.9).frames, 1);
        assert_eq!(w.body(0, 0.9).rate_hz(0.5), None, "not enough frames yet");
    }

    #[test]
    fn mocap_rate_thresholds_and_missing_frames() {
        let l = PreflightLimits::default();
        let at = |hz: f64| {
            let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
            let now = stream(&mut w, hz, 2.0, |_, t| t, |_| vec![("cf1", false)]);
            let mut v = healthy();
            v.mocap = w.body(0, now);
            verdict_of(&l, &v, "mocap-rate")
        };
        assert_eq!(at(100.0).0, Verdict::Pass);
        assert_eq!(at(85.0).0, Verdict::Pass);
        assert_eq!(at(115.0).0, Verdict::Pass);
        for hz in [50.0, 75.0, 125.0, 150.0] {
            let (v, why) = at(hz);
            assert_eq!(v, Verdict::Fail, "{hz} Hz");
            assert!(why.contains("outside 80-120 Hz"), "{why}");
        }
        let mut v = healthy();
        v.mocap = BodyEstimate::default();
        assert_eq!(
            verdict_of(&l, &v, "mocap-rate"),
            (Verdict::Fail, "no mocap frame received".into())
        );
        // Frames stopped coming: the window empties, and a stale newest frame fails too.
        let mut w = MocapWindow::new(vec!["cf1".into()], 1.0);
        let last = stream(&mut w, 100.0, 2.0, |_, t| t, |_| vec![("cf1", false)]);
        v.mocap = w.body(0, last + 0.5);
        let (verdict, why) = verdict_of(&l, &v, "mocap-rate");
        assert_eq!(verdict, Verdict::Fail);
        assert!(why.contains("no mocap frame for"), "{why}");
        v.mocap = w.body(0, last + 5.0);
        assert_eq!(verdict_of(&l, &v, "mocap-rate").0, Verdict::Fail);
    }

    #[test]
    fn tracking_missing_occluded_and_intermittent() {
        let l = PreflightLimits::default();
        let mut w = MocapWindow::new(vec!["cf1".into(), "cf2".into(), "cf3".into(), "cf4".into()], 1.0);
        let now = stream(
            &mut w,
            100.0,
            2.0,
            |_, t| t,
            |k| {
                vec![
                    ("cf1", false),
                    ("cf2", true),
                    ("cf4", k % 10 == 3), // occluded now and then
                ]
            },
        );
        let verdict = |i: usize| {
            let mut v = healthy();
            v.mocap = w.body(i, now);
            verdict_of(&l, &v, "tracking")
        };
        assert_eq!(verdict(0).0, Verdict::Pass);
        assert_eq!(verdict(1), (Verdict::Fail, "occluded in the latest frame".into()));
        assert_eq!(
            verdict(2),
            (Verdict::Fail, "the body is in no mocap frame".into())
        );
        assert_eq!(verdict(3).0, Verdict::Warn);
    }

    #[test]
    fn battery_thresholds_are_the_envelopes() {
        let l = PreflightLimits::default();
        let at = |b: f64| {
            let mut v = healthy();
            v.vbat = Some(b);
            verdict_of(&l, &v, "battery")
        };
        assert_eq!(at(4.1).0, Verdict::Pass);
        assert_eq!(at(3.9).0, Verdict::Pass);
        assert_eq!(at(3.85).0, Verdict::Warn);
        assert_eq!(at(3.8).0, Verdict::Warn, "the take-off minimum itself flies");
        let (v, why) = at(3.75);
        assert_eq!(v, Verdict::Fail);
        assert!(why.contains("3.8 V warning"), "{why}");
        let (v, why) = at(3.6);
        assert_eq!(v, Verdict::Fail);
        assert!(why.contains("3.7 V critical"), "{why}");
        for b in [f64::NAN, 0.0, 5.0] {
            assert_eq!(at(b).0, Verdict::Fail, "{b}");
        }
        let mut v = healthy();
        v.vbat = None;
        assert_eq!(verdict_of(&l, &v, "battery").0, Verdict::Fail);
    }

    #[test]
    fn link_thresholds_and_a_missing_link() {
        let l = PreflightLimits::default();
        let mut v = healthy();
        assert_eq!(worst(&evaluate(&l, BATTERY, &v)), Verdict::Pass);
        v.latency_ms = Some(50.0);
        assert_eq!(verdict_of(&l, &v, "latency").0, Verdict::Warn);
        v.latency_ms = Some(150.0);
        assert_eq!(verdict_of(&l, &v, "latency").0, Verdict::Fail);
        v.latency_ms = None;
        assert_eq!(verdict_of(&l, &v, "latency").0, Verdict::Fail);
        let mut v = healthy();
        v.link_quality = Some(0.8);
        assert_eq!(verdict_of(&l, &v, "link-quality").0, Verdict::Warn);
        v.link_quality = Some(0.5);
        assert_eq!(verdict_of(&l, &v, "link-quality").0, Verdict::Fail);
        v.link_quality = None;
        assert_eq!(
            verdict_of(&l, &v, "link-quality").0,
            Verdict::Fail,
            "a radio link reports it"
        );
        v.quality_expected = false;
        assert_eq!(verdict_of(&l, &v, "link-quality").0, Verdict::Pass, "n/a on UDP");
        // Link down or stale numbers: every link check fails with the reason.
        let mut v = healthy();
        v.link_up = false;
        for name in ["latency", "link-quality", "supervisor"] {
            assert_eq!(verdict_of(&l, &v, name), (Verdict::Fail, "link down".into()));
        }
        let mut v = healthy();
        v.stats_age_s = Some(10.0);
        assert!(verdict_of(&l, &v, "latency").1.contains("old"));
    }

    #[test]
    fn supervisor_bits() {
        let l = PreflightLimits::default();
        let at = |bits: Option<u16>, on_ground: bool| {
            let mut v = healthy();
            v.supervisor = bits;
            v.on_ground = on_ground;
            verdict_of(&l, &v, "supervisor")
        };
        assert_eq!(at(Some(SUP_CAN_FLY), true).0, Verdict::Pass);
        assert_eq!(at(Some(SUP_CAN_FLY | SUP_IS_FLYING), false).0, Verdict::Pass);
        assert_eq!(at(Some(SUP_CAN_FLY | SUP_IS_FLYING), true).0, Verdict::Warn);
        assert_eq!(at(Some(0), true).0, Verdict::Fail);
        assert!(at(Some(SUP_IS_LOCKED), true).1.contains("locked"));
        assert!(at(Some(SUP_CAN_FLY | SUP_IS_CRASHED), true).1.contains("crashed"));
        assert!(at(Some(SUP_CAN_FLY | SUP_IS_TUMBLED), true).1.contains("tumbled"));
        assert_eq!(at(None, true).0, Verdict::Fail);
    }

    #[test]
    fn the_first_failure_names_the_check_and_limits_are_checked() {
        let l = PreflightLimits::default();
        let mut v = healthy();
        v.vbat = Some(3.75);
        v.supervisor = Some(0);
        let c = evaluate(&l, BATTERY, &v);
        assert_eq!(c.iter().map(|c| c.name).collect::<Vec<_>>(), CHECKS);
        assert_eq!(first_failure(&c).unwrap().name, "battery");
        assert_eq!(worst(&c), Verdict::Fail);
        assert!(l.check().is_ok());
        for bad in [
            PreflightLimits {
                mocap_rate_hz: [120.0, 80.0],
                ..l.clone()
            },
            PreflightLimits {
                window_s: 0.0,
                ..l.clone()
            },
            PreflightLimits {
                latency_warn_ms: 200.0,
                ..l.clone()
            },
            PreflightLimits {
                link_quality_min: 1.5,
                ..l.clone()
            },
            PreflightLimits {
                battery_margin_v: f64::NAN,
                ..l.clone()
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
