//! How `skein status`, `skein land` and `skein estop` find a running swarm.
//!
//! `skein up` (and `skein run`, `skein compose`) writes `DIR/swarm.json`: the swarm name,
//! the router endpoint a client on this host connects to, and the zenoh config file that
//! holds the operator's credentials. `skein up` also records DIR in a well-known pointer
//! file (`$SKEIN_RUNTIME_DIR`, else `$XDG_RUNTIME_DIR/skein`, else `/tmp/skein-<uid>`, then
//! `/current`), so the commands work without arguments from any directory.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};

pub const RUN_INFO_FILE: &str = "swarm.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub swarm: String,
    /// Router endpoint(s) for a client on this host.
    pub connect: Vec<String>,
    /// Zenoh client config with the operator's credentials.
    pub operator_config: PathBuf,
    /// Zenoh client config with the (read-only) observer's credentials.
    pub observer_config: PathBuf,
    pub agents: usize,
    /// "local" (`skein up`/`run`) or "compose".
    pub kind: String,
    /// The launcher's pid, for local runs.
    pub launcher_pid: Option<u32>,
}

impl RunInfo {
    pub fn write(&self, run_dir: &Path) -> anyhow::Result<()> {
        let p = run_dir.join(RUN_INFO_FILE);
        let text = serde_json::to_string_pretty(self)? + "\n";
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    }

    pub fn read(run_dir: &Path) -> anyhow::Result<RunInfo> {
        let p = run_dir.join(RUN_INFO_FILE);
        let text = std::fs::read_to_string(&p).with_context(|| {
            format!(
                "reading {} (is {} a run directory of `skein up` or `skein compose`?)",
                p.display(),
                run_dir.display()
            )
        })?;
        let mut info: RunInfo =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        // Relative paths are relative to the run directory (compose directories move).
        for f in [&mut info.operator_config, &mut info.observer_config] {
            if f.is_relative() {
                *f = run_dir.join(&*f);
            }
        }
        Ok(info)
    }
}

/// The directory holding the `current` pointer.
pub fn runtime_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SKEIN_RUNTIME_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR") {
        return PathBuf::from(d).join("skein");
    }
    // SAFETY: getuid never fails.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("skein-{uid}"))
}

fn pointer() -> PathBuf {
    runtime_dir().join("current")
}

/// Record `run_dir` as the current swarm.
pub fn set_current(run_dir: &Path) -> anyhow::Result<()> {
    let dir = runtime_dir();
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let abs = std::path::absolute(run_dir)?;
    let tmp = dir.join(format!("current.{}", std::process::id()));
    std::fs::write(&tmp, abs.display().to_string() + "\n")?;
    std::fs::rename(&tmp, pointer()).with_context(|| format!("writing {}", pointer().display()))
}

/// Forget `run_dir` as the current swarm, unless another one has replaced it.
pub fn clear_current(run_dir: &Path) {
    if let (Ok(cur), Ok(abs)) = (current(), std::path::absolute(run_dir)) {
        if cur == abs {
            let _ = std::fs::remove_file(pointer());
        }
    }
}

/// The current swarm's run directory.
pub fn current() -> anyhow::Result<PathBuf> {
    let p = pointer();
    let text = std::fs::read_to_string(&p).map_err(|_| {
        anyhow!(
            "no running swarm found ({} is missing): start one with `skein up`, or pass --run DIR or --connect",
            p.display()
        )
    })?;
    Ok(PathBuf::from(text.trim()))
}
