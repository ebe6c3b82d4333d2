//! `[clock]`: how the world advances time.

use std::path::Path;

use serde::Deserialize;

use super::check::{fail, positive};
use crate::error::ConfigError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// The world waits for every live agent's command for step k (or a deadline) before
    /// advancing: deterministic, and as fast as the processes allow.
    Lockstep,
    /// The world advances on the wall clock at `rate_hz` and uses the latest commands.
    Realtime,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Clock {
    pub mode: ClockMode,
    pub rate_hz: f64,
    /// Lock-step: wall-clock seconds to wait for a step's commands before moving on.
    pub step_timeout_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawClock {
    #[serde(default = "d_mode")]
    mode: ClockMode,
    #[serde(default = "d_rate")]
    rate_hz: f64,
    #[serde(default = "d_step_timeout")]
    step_timeout_s: f64,
}

impl Default for RawClock {
    fn default() -> Self {
        RawClock {
            mode: d_mode(),
            rate_hz: d_rate(),
            step_timeout_s: d_step_timeout(),
        }
    }
}

fn d_mode() -> ClockMode {
    ClockMode::Lockstep
}
fn d_rate() -> f64 {
    50.0
}
fn d_step_timeout() -> f64 {
    1.0
}

impl RawClock {
    pub(super) fn check(self, path: &Path) -> Result<Clock, ConfigError> {
        let rate_hz = positive(path, "clock.rate_hz", self.rate_hz)?;
        if rate_hz > 1000.0 {
            return fail(path, "clock.rate_hz", "must be at most 1000 Hz");
        }
        Ok(Clock {
            mode: self.mode,
            rate_hz,
            step_timeout_s: positive(path, "clock.step_timeout_s", self.step_timeout_s)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{all_fail, base_with, fails_at, parses, BASE};
    use super::*;

    #[test]
    fn explicit_and_default_clock_parse() {
        assert_eq!(
            parses(BASE).clock,
            Clock {
                mode: ClockMode::Lockstep,
                rate_hz: 50.0,
                step_timeout_s: 1.0,
            }
        );
        assert_eq!(
            parses(&base_with(
                "clock",
                "mode='realtime'\nrate_hz=1000\nstep_timeout_s=0.5"
            ))
            .clock,
            Clock {
                mode: ClockMode::Realtime,
                rate_hz: 1000.0,
                step_timeout_s: 0.5,
            }
        );
    }

    #[test]
    fn each_check_names_its_field() {
        let c = |line: &str| base_with("clock", line);
        all_fail(&[
            (c("rate_hz=0"), "clock.rate_hz", "must be positive, got 0"),
            (c("rate_hz=1001"), "clock.rate_hz", "must be at most 1000 Hz"),
            (
                c("step_timeout_s=-1"),
                "clock.step_timeout_s",
                "must be positive, got -1",
            ),
        ]);
        fails_at(&c("mode='fast'"), "clock.mode");
    }
}
