//! `skein design FORMATION --out GAINS` (or `--check`: report whether the graph can work,
//! write nothing).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, ValueEnum};
use skein_config::Formation;
use skein_designer::{
    design_observed, Design, DesignError, DesignOptions, GraphSummary, Method, Normalisation, Switching,
};

#[derive(Args)]
pub struct DesignArgs {
    /// Formation file (TOML).
    pub formation: PathBuf,
    /// Where to write the gains (JSON).
    #[arg(long, required_unless_present = "check")]
    pub out: Option<PathBuf>,
    /// Only report whether the graph can work (connected, degrees, stabilisable and with what
    /// lambda_min); write no file. Exit status 0 if it can, 1 if not.
    #[arg(long)]
    pub check: bool,
    /// trace: mean nonzero eigenvalue 1 (the authors' "Original"); flown: the authors' flown
    /// design (spectral-norm bound 10, then largest entry 1; Clarabel, split or monolithic);
    /// max-entry: the trace optimum rescaled to largest entry 1 (equal to flown on complete
    /// graphs only).
    #[arg(long, value_enum, default_value_t = NormArg::Trace)]
    pub normalisation: NormArg,
    /// auto: split below 12 agents, ipm from 12 on; split: the xy and z parts as two SDPs with
    /// Clarabel; ipm: the same two SDPs with the structure-exploiting interior-point solver
    /// (measured to 500 agents, BENCHMARKS.md); monolithic: one SDP with Clarabel (cross-check, small n only).
    #[arg(long, value_enum, default_value_t = MethodArg::Auto)]
    pub method: MethodArg,
    /// Also stabilise every graph of this set with the same gains (ipm only):
    /// single-edge-dropout = the graph with any one edge missing.
    #[arg(long, value_enum, default_value_t = SwitchArg::None)]
    pub switching: SwitchArg,
    /// Scale-term gain relative to lambda_min: k_d = scale_gain * lambda_min. Default 0.2,
    /// or 0.3 with --normalisation flown (the authors' k_d = 0.3 Kd).
    #[arg(long)]
    pub scale_gain: Option<f64>,
    /// Vertical-offset term gain relative to lambda_min: k_v = vertical_gain * lambda_min.
    #[arg(long, default_value_t = 0.2)]
    pub vertical_gain: f64,
    /// Stop after this long (e.g. 90s, 5m, 1.5h; a bare number is seconds) and write the
    /// best certified gain found so far, with its lambda_min and the gap to the bound;
    /// exit 1 if there is none yet. ipm/auto only.
    #[arg(long, value_parser = parse_duration)]
    pub time_limit: Option<Duration>,
    /// Write one JSON line per solver iteration to this file (block, iteration, t, gap,
    /// bound, residuals, step lengths, elapsed and estimated time left).
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

/// "90s", "5m", "1.5h", "300" (seconds): a finite, non-negative time.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (num, unit) = match s.char_indices().last() {
        Some((i, 's')) => (&s[..i], 1.0),
        Some((i, 'm')) => (&s[..i], 60.0),
        Some((i, 'h')) => (&s[..i], 3600.0),
        _ => (s, 1.0),
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a duration: use a number with s, m or h (90s, 5m, 1.5h)"))?;
    let secs = v * unit;
    if !(secs.is_finite() && (0.0..1e9).contains(&secs)) {
        return Err(format!(
            "`{s}` is not a usable duration: it must be >= 0 and finite"
        ));
    }
    Ok(Duration::from_secs_f64(secs))
}

#[derive(Clone, Copy, ValueEnum)]
pub enum NormArg {
    Trace,
    MaxEntry,
    Flown,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum MethodArg {
    Auto,
    Split,
    Ipm,
    Monolithic,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SwitchArg {
    None,
    SingleEdgeDropout,
}

pub fn main(a: DesignArgs) -> anyhow::Result<ExitCode> {
    let formation = match Formation::load(&a.formation) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("skein design: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let scale_gain = a.scale_gain.unwrap_or(match a.normalisation {
        NormArg::Flown => skein_designer::FLOWN_SCALE_GAIN,
        NormArg::Trace | NormArg::MaxEntry => DesignOptions::default().scale_gain,
    });
    for (name, v) in [("--scale-gain", scale_gain), ("--vertical-gain", a.vertical_gain)] {
        if !(v.is_finite() && v >= 0.0) {
            eprintln!("skein design: {name} must be a number >= 0, got {v}");
            return Ok(ExitCode::from(2));
        }
    }
    let opts = DesignOptions {
        normalisation: match a.normalisation {
            NormArg::Trace => Normalisation::Trace,
            NormArg::MaxEntry => Normalisation::MaxEntry,
            NormArg::Flown => Normalisation::Flown,
        },
        method: match a.method {
            MethodArg::Auto => Method::Auto,
            MethodArg::Split => Method::Split,
            MethodArg::Ipm => Method::Ipm,
            MethodArg::Monolithic => Method::Monolithic,
        },
        switching: match a.switching {
            SwitchArg::None => Switching::None,
            SwitchArg::SingleEdgeDropout => Switching::SingleEdgeDropout,
        },
        scale_gain,
        vertical_gain: a.vertical_gain,
        progress: true,
        time_limit: a.time_limit,
        max_iterations: None,
        rigidity: true,
    };
    let mut trace = match &a.trace {
        Some(p) => match std::fs::File::create(p) {
            Ok(f) => Some(std::io::BufWriter::new(f)),
            Err(e) => {
                eprintln!("skein design: cannot write the trace {}: {e}", p.display());
                return Ok(ExitCode::from(2));
            }
        },
        None => None,
    };
    let mut trace_error = None;
    let result = design_observed(&formation, &opts, &mut |ev| {
        if let Some(w) = trace.as_mut() {
            // Flushed per line so a trace of a long solve can be watched (tail -f).
            if let Err(e) = writeln!(w, "{}", ev.json_line()).and_then(|_| w.flush()) {
                trace_error.get_or_insert(e);
            }
        }
    });
    drop(trace);
    if let (Some(e), Some(p)) = (trace_error, &a.trace) {
        eprintln!("skein design: writing the trace {}: {e}", p.display());
        return Ok(ExitCode::from(2));
    }
    if a.check {
        println!("{}", GraphSummary::new(formation.n(), &formation.edges));
        return Ok(match result {
            Ok(d) => {
                println!("{}", d.report);
                println!(
                    "the graph can stabilise this formation (lambda_min = {:.7})",
                    d.report.lambda_min()
                );
                warn_ill_conditioned(&opts, d.report.lambda_min());
                ExitCode::SUCCESS
            }
            Err(e) => {
                let kind = if e.is_solver_failure() {
                    "the solver failed"
                } else {
                    "the graph cannot work"
                };
                eprintln!("skein design: {}: {kind}: {e}", a.formation.display());
                ExitCode::FAILURE
            }
        });
    }
    let out = a.out.expect("clap requires --out without --check");
    match write_gains(result, &out) {
        Ok(d) => {
            println!("{}", d.report);
            println!("wrote {}", out.display());
            warn_ill_conditioned(&opts, d.report.lambda_min());
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("skein design: {}: {e:#}", a.formation.display());
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The gains file is written only for a design that passed its checks.
fn write_gains(result: Result<Design, DesignError>, out: &Path) -> anyhow::Result<Design> {
    let d = result?;
    d.gains
        .write(out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(d)
}

/// Below this trace-normalised lambda_min, missions from random starts often crawl or stop
/// short of the formation (docs/SAFETY.md, "Why missions fail").
const WELL_CONDITIONED: f64 = 0.3;

fn warn_ill_conditioned(opts: &DesignOptions, lambda_min: f64) {
    if opts.normalisation == Normalisation::Trace && lambda_min < WELL_CONDITIONED {
        println!(
            "warning: lambda_min = {lambda_min:.3} is below {WELL_CONDITIONED}: in Skein's campaign such graphs \
             converged slowly or not at all from random starts (docs/SAFETY.md); add sensing edges \
             (a larger k or range; `skein campaign --min-lambda` shows the effect)"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::parse_duration;
    use std::time::Duration;

    #[test]
    fn durations_take_s_m_h_suffixes_and_refuse_the_rest() {
        assert_eq!(parse_duration("90s"), Ok(Duration::from_secs(90)));
        assert_eq!(parse_duration("5m"), Ok(Duration::from_secs(300)));
        assert_eq!(parse_duration("1.5h"), Ok(Duration::from_secs(5400)));
        assert_eq!(parse_duration("300"), Ok(Duration::from_secs(300)));
        assert_eq!(parse_duration("0s"), Ok(Duration::ZERO));
        for bad in ["", "m", "5x", "-1m", "inf", "NaNs", "1e300h"] {
            assert!(parse_duration(bad).is_err(), "{bad:?} accepted");
        }
    }
}
