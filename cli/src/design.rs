//! `skein design FORMATION --out GAINS` (or `--check`: report whether the graph can work,
//! write nothing).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, ValueEnum};
use skein_config::Formation;
use skein_designer::{design, DesignOptions, GraphSummary, Method, Normalisation, Switching};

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
    /// trace: mean nonzero eigenvalue 1 (the authors' "Original"); max-entry: largest entry 1 (as flown).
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
    /// Scale-term gain relative to lambda_min: k_d = scale_gain * lambda_min.
    #[arg(long, default_value_t = 0.2)]
    pub scale_gain: f64,
    /// Vertical-offset term gain relative to lambda_min: k_v = vertical_gain * lambda_min.
    #[arg(long, default_value_t = 0.2)]
    pub vertical_gain: f64,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum NormArg {
    Trace,
    MaxEntry,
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
    for (name, v) in [
        ("--scale-gain", a.scale_gain),
        ("--vertical-gain", a.vertical_gain),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            eprintln!("skein design: {name} must be a number >= 0, got {v}");
            return Ok(ExitCode::from(2));
        }
    }
    let opts = DesignOptions {
        normalisation: match a.normalisation {
            NormArg::Trace => Normalisation::Trace,
            NormArg::MaxEntry => Normalisation::MaxEntry,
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
        scale_gain: a.scale_gain,
        vertical_gain: a.vertical_gain,
        progress: true,
    };
    if a.check {
        println!("{}", GraphSummary::new(formation.n(), &formation.edges));
        return Ok(match design(&formation, &opts) {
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
    match skein_studies::mission::design_to(&formation, &opts, &out) {
        Ok(report) => {
            println!("{report}");
            println!("wrote {}", out.display());
            warn_ill_conditioned(&opts, report.lambda_min());
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("skein design: {}: {e}", a.formation.display());
            Ok(ExitCode::FAILURE)
        }
    }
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
