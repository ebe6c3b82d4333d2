//! `skein design FORMATION --out GAINS`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, ValueEnum};
use skein_config::Formation;
use skein_designer::{design, DesignOptions, Method, Normalisation};

#[derive(Args)]
pub struct DesignArgs {
    /// Formation file (TOML).
    pub formation: PathBuf,
    /// Where to write the gains (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// trace: mean nonzero eigenvalue 1 (the authors' "Original"); max-entry: largest entry 1 (as flown).
    #[arg(long, value_enum, default_value_t = NormArg::Trace)]
    pub normalisation: NormArg,
    /// split: the xy and z parts as two SDPs (exact, faster); monolithic: one SDP (cross-check).
    #[arg(long, value_enum, default_value_t = MethodArg::Split)]
    pub method: MethodArg,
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
    Split,
    Monolithic,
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
            MethodArg::Split => Method::Split,
            MethodArg::Monolithic => Method::Monolithic,
        },
        scale_gain: a.scale_gain,
        vertical_gain: a.vertical_gain,
    };
    match design_to(&formation, &opts, &a.out) {
        Ok(report) => {
            println!("{report}");
            println!("wrote {}", a.out.display());
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("skein design: {}: {e}", a.formation.display());
            Ok(ExitCode::FAILURE)
        }
    }
}

/// Design gains for `formation` and write them to `out`; returns the printable report.
pub fn design_to(formation: &Formation, opts: &DesignOptions, out: &Path) -> anyhow::Result<String> {
    let spinner =
        skein_deploy::progress::Spinner::new(format!("designing gains for {} agents (SDP)", formation.n()));
    let d = design(formation, opts);
    spinner.finish();
    let d = d?;
    d.gains
        .write(out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(d.report.to_string())
}
