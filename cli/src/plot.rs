//! `skein plot RUN_DIR`: draw a run's plots again from its recording.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

#[derive(Args)]
pub struct PlotArgs {
    /// Run directory holding recording.mcap (written by `skein run` and `skein demo`).
    pub run_dir: PathBuf,
}

pub fn main(a: PlotArgs) -> anyhow::Result<ExitCode> {
    match skein_observer::plot_run(&a.run_dir) {
        Ok(files) => {
            for f in files {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("skein plot: {e:#}");
            Ok(ExitCode::from(2))
        }
    }
}
