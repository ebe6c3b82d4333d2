//! An agent can tell only that *it* is being held by avoidance while its law still asks it
//! to move (so its part of the formation error is not zero). Whether the swarm as a whole
//! is in gridlock is a ground-truth question that the world answers (`gridlock` in the
//! summary). Resolving it would need agents to talk, which the paper rules out, so the
//! agent only notices and reports it (status key and log).
//!
//! "Held" is judged over windows of `after_s` of mission time: the agent is gridlocked if
//! avoidance stopped it (BLOCKED) in at least half of the window's commands. A window,
//! not a run of consecutive stops, because a held vehicle often alternates between being
//! stopped and being turned back and forth without getting anywhere.

use skein_protocol::cmd_flags;

/// The law's command must be at least this fast (m/s) for a stop to count as "held".
const MOVING: f64 = 1e-3;
/// Fraction of a window's commands that must be stops.
const HELD_FRACTION: f64 = 0.5;

#[derive(Debug, Clone)]
pub struct BlockedWatch {
    after_ns: u64,
    window_start: Option<u64>,
    commands: u64,
    held: u64,
    since_ns: Option<u64>,
    gridlocked: bool,
    /// Times this agent entered the gridlocked state.
    pub events: u64,
}

impl BlockedWatch {
    pub fn new(after_s: f64) -> BlockedWatch {
        BlockedWatch {
            after_ns: (after_s.max(1e-3) * 1e9) as u64,
            window_start: None,
            commands: 0,
            held: 0,
            since_ns: None,
            gridlocked: false,
            events: 0,
        }
    }

    /// Feed one command (its measurement's mission time, its flags and the law's speed).
    /// Returns true exactly when the agent has just become gridlocked.
    pub fn update(&mut self, stamp_ns: u64, flags: u8, law_speed: f64) -> bool {
        let held = flags & cmd_flags::BLOCKED != 0 && law_speed > MOVING;
        if held {
            self.since_ns.get_or_insert(stamp_ns);
        } else {
            self.since_ns = None;
        }
        let start = *self.window_start.get_or_insert(stamp_ns);
        self.commands += 1;
        self.held += held as u64;
        if stamp_ns.saturating_sub(start) < self.after_ns {
            return false;
        }
        let was = self.gridlocked;
        self.gridlocked = self.held as f64 >= HELD_FRACTION * self.commands as f64;
        self.window_start = Some(stamp_ns);
        self.commands = 0;
        self.held = 0;
        if self.gridlocked && !was {
            self.events += 1;
            return true;
        }
        false
    }

    /// How long the agent has been stopped without a break (seconds), at `now_ns`.
    pub fn blocked_for_s(&self, now_ns: u64) -> f64 {
        self.since_ns
            .map_or(0.0, |s| now_ns.saturating_sub(s) as f64 * 1e-9)
    }

    /// Held in at least half of the last full window.
    pub fn gridlocked(&self) -> bool {
        self.gridlocked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn held_in_most_of_a_window() {
        let mut w = BlockedWatch::new(1.0);
        let mut became = Vec::new();
        // 0..1 s free, 1..3 s mostly stopped (turned every third step), 3..5 s free.
        for k in 0..250u64 {
            let t = k * 20 * MS;
            let flags = if (50..150).contains(&k) && k % 3 != 0 {
                cmd_flags::BLOCKED
            } else if (50..150).contains(&k) {
                cmd_flags::AVOIDING
            } else {
                0
            };
            if w.update(t, flags, 0.3) {
                became.push(k);
            }
        }
        assert_eq!(
            became,
            vec![100],
            "reported once, at the end of the first held window"
        );
        assert_eq!(w.events, 1);
        assert!(!w.gridlocked(), "free again");
        // Stopped because the law is satisfied is not being held.
        let mut w = BlockedWatch::new(1.0);
        for k in 0..200u64 {
            assert!(!w.update(k * 20 * MS, cmd_flags::BLOCKED, 0.0));
        }
        assert_eq!(w.blocked_for_s(4000 * MS), 0.0);
    }

    #[test]
    fn blocked_for_counts_the_current_stop() {
        let mut w = BlockedWatch::new(5.0);
        w.update(0, 0, 0.3);
        w.update(100 * MS, cmd_flags::BLOCKED, 0.3);
        w.update(300 * MS, cmd_flags::BLOCKED, 0.3);
        assert!((w.blocked_for_s(300 * MS) - 0.2).abs() < 1e-12);
        w.update(400 * MS, cmd_flags::AVOIDING, 0.3);
        assert_eq!(w.blocked_for_s(400 * MS), 0.0);
    }
}
