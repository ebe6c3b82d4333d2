//! Child processes: each writes to its own log file in the run directory, dies with the
//! launcher (Linux parent-death signal, so a `kill -9` of the launcher leaves no orphans),
//! and is stopped politely (SIGTERM) before it is killed.

use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

use anyhow::{anyhow, Context};
use tokio::process::{Child, Command};

pub struct Proc {
    pub name: String,
    pub log: PathBuf,
    child: Child,
}

/// Where the Skein binaries live: `$SKEIN_BIN_DIR`, else next to the running executable.
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SKEIN_BIN_DIR") {
        return PathBuf::from(d);
    }
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

pub fn binary(name: &str) -> anyhow::Result<PathBuf> {
    let p = bin_dir().join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(anyhow!(
            "cannot find `{name}` in {} (build the workspace with `cargo build --release`, or set SKEIN_BIN_DIR)",
            bin_dir().display()
        ))
    }
}

/// What a process is started with, kept so it can be started again the same way.
#[derive(Clone, Debug)]
pub struct ProcSpec {
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<String>,
    /// Extra environment (credentials travel here, never in `args`).
    pub envs: Vec<(String, String)>,
}

impl ProcSpec {
    /// Start it, with a fresh log `<log_dir>/<name>.log`.
    pub fn spawn(&self, log_dir: &Path) -> anyhow::Result<Proc> {
        Proc::start(self, log_dir, false)
    }

    /// Start it again, appending to the same log.
    pub fn respawn(&self, log_dir: &Path) -> anyhow::Result<Proc> {
        Proc::start(self, log_dir, true)
    }
}

impl Proc {
    pub fn spawn(
        name: &str,
        program: &Path,
        args: &[String],
        envs: &[(String, String)],
        log_dir: &Path,
    ) -> anyhow::Result<Proc> {
        let spec = ProcSpec {
            name: name.to_owned(),
            program: program.to_owned(),
            args: args.to_vec(),
            envs: envs.to_vec(),
        };
        Proc::start(&spec, log_dir, false)
    }

    fn start(spec: &ProcSpec, log_dir: &Path, append: bool) -> anyhow::Result<Proc> {
        let (name, program, args, envs) = (&spec.name, &spec.program, &spec.args, &spec.envs);
        let log = log_dir.join(format!("{name}.log"));
        let out = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(&log)
            .with_context(|| format!("creating {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .envs(envs.iter().map(|(k, v)| (k.as_str(), v.as_str())))
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .kill_on_drop(true);
        #[cfg(target_os = "linux")]
        unsafe {
            // SAFETY: prctl and setpgid are async-signal-safe and touch only the child.
            cmd.pre_exec(|| {
                // Die with the launcher, whatever killed it.
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                // Own process group: a terminal Ctrl-C reaches the launcher only, which
                // then lands the swarm in order instead of every process at once.
                libc::setpgid(0, 0);
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        Ok(Proc {
            name: name.to_owned(),
            log,
            child,
        })
    }

    /// Send a signal (e.g. `libc::SIGKILL`, `libc::SIGSTOP`) if the process still runs.
    pub fn signal(&mut self, sig: i32) {
        if self.try_status().is_some() {
            return;
        }
        if let Some(pid) = self.child.id() {
            // SAFETY: plain kill(2) on our own, not yet reaped, child's pid.
            unsafe {
                libc::kill(pid as i32, sig);
            }
        }
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.id()
    }

    /// Non-blocking: the exit status if the process has ended.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    pub async fn wait(&mut self) -> std::io::Result<ExitStatus> {
        self.child.wait().await
    }

    /// SIGTERM, wait up to `grace`, then SIGKILL.
    pub async fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.try_status() {
            return Some(s);
        }
        if let Some(pid) = self.child.id() {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe {
                libc::kill(pid as i32, libc::SIGTERM);
            }
        }
        match tokio::time::timeout(grace, self.child.wait()).await {
            Ok(Ok(s)) => Some(s),
            _ => {
                let _ = self.child.start_kill();
                self.child.wait().await.ok()
            }
        }
    }

    /// SIGKILL, as a crash would (no chance to clean up), and reap it.
    pub async fn kill(&mut self) -> Option<ExitStatus> {
        let _ = self.child.start_kill();
        self.child.wait().await.ok()
    }

    /// Last lines of the log, for error reports.
    pub fn log_tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let v: Vec<&str> = text.lines().collect();
        v[v.len().saturating_sub(lines)..].join("\n")
    }
}

/// A free TCP port on loopback (for the router). The small window between probing and
/// the router binding is acceptable for local runs and tests.
pub fn free_port() -> std::io::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}
