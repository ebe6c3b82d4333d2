//! Progress of a running mission: a bar on a terminal (indicatif, on stderr), plain lines
//! about once a second when asked for and the output is not a terminal (logs, CI), and
//! nothing otherwise.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use skein_config::Scenario;
use skein_protocol::WorldState;

pub struct MissionProgress {
    bar: Option<ProgressBar>,
    /// Print a line per second (`--progress`).
    lines: bool,
    last_line: Option<Duration>,
}

impl MissionProgress {
    /// `lines`: the user asked for progress lines. The bar's length is the mission's
    /// expected simulated time (take-off, formation phase, landing); a mission that
    /// converges early just ends sooner.
    pub fn new(scenario: &Scenario, lines: bool) -> MissionProgress {
        let m = &scenario.mission;
        let climb = |speed: f64| {
            if speed > 0.0 {
                m.takeoff_height / speed
            } else {
                0.0
            }
        };
        let land = if m.land { climb(m.land_speed) } else { 0.0 };
        let expected_s = climb(m.takeoff_speed) + scenario.duration_s + land;
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::with_draw_target(
                Some((expected_s * 10.0).ceil().max(1.0) as u64),
                ProgressDrawTarget::stderr(),
            );
            b.set_style(
                ProgressStyle::with_template("  {elapsed:>4} [{bar:30.cyan/blue}] {msg}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            b
        });
        MissionProgress {
            bar,
            lines,
            last_line: None,
        }
    }

    pub fn update(&mut self, ws: &WorldState, wall: Duration) {
        if let Some(b) = &self.bar {
            b.set_position((ws.t_ns as f64 * 1e-8) as u64);
            b.set_message(format!(
                "t={:.1}s {} error {:.2}%",
                ws.t_ns as f64 * 1e-9,
                ws.phase.name(),
                ws.formation_error * 100.0
            ));
        }
        if self.lines && self.last_line.is_none_or(|t| wall >= t + Duration::from_secs(1)) {
            self.last_line = Some(wall);
            // Only when a line is due: the launcher calls this every 10-100 ms.
            let line = describe(ws, wall);
            match &self.bar {
                // Above the bar, so the history of the error stays on screen.
                Some(b) => b.println(line),
                None => println!("{line}"),
            }
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

impl Drop for MissionProgress {
    /// A mission that fails mid-way must not leave a half-drawn bar behind.
    fn drop(&mut self) {
        self.finish();
    }
}

/// A spinner on stderr for long work of unknown length (a designer solve), only on a
/// terminal; `finish` clears it.
pub struct Spinner(Option<ProgressBar>);

impl Spinner {
    pub fn new(msg: impl Into<String>) -> Spinner {
        let msg = msg.into();
        Spinner(std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            b.set_style(ProgressStyle::with_template("  {spinner} {msg} {elapsed}").expect("valid template"));
            b.set_message(msg);
            b.enable_steady_tick(Duration::from_millis(120));
            b
        }))
    }

    pub fn finish(self) {
        if let Some(b) = self.0 {
            b.finish_and_clear();
        }
    }
}

fn describe(ws: &WorldState, wall: Duration) -> String {
    let pos: Vec<[f64; 3]> = ws.vehicles.iter().map(|v| v.pos).collect();
    let min_sep = skein_config::geometry::min_separation(&pos);
    format!(
        "  t={:6.1}s (wall {:5.1}s)  {:<9}  formation error {:7.3}%  min separation {:.2} m",
        ws.t_ns as f64 * 1e-9,
        wall.as_secs_f64(),
        ws.phase.name(),
        ws.formation_error * 100.0,
        min_sep
    )
}
