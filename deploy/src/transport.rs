//! How the processes of a local swarm reach its router: TCP on loopback (the default) or a
//! Unix-domain socket (`unixsock-stream/<path>`), chosen by the launcher.
//!
//! Only the link changes. The logins (usrpwd) and the access-control list are the same on
//! both: the ACL's subjects are user names ([`crate::acl`]), which zenoh checks on any
//! link, and no rule names a network interface (a Unix socket has none).
//! `tests/tests/security.rs` runs the same denials over both.
//!
//! Containers and other hosts (`skein compose`, multi-host) always use TCP: a Unix socket
//! reaches only processes on the same host that can open the file.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

/// The router's link for a local swarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Transport {
    /// `tcp/127.0.0.1:<port>`.
    #[default]
    Tcp,
    /// `unixsock-stream/<run dir>/router.sock` (or a short path, see [`unix_socket_path`]).
    Unix,
}

/// The environment variable a launcher reads when no `--transport` was given (so studies,
/// campaigns and benchmarks that fly many missions can be switched without a flag).
pub const TRANSPORT_ENV: &str = "SKEIN_TRANSPORT";

impl Transport {
    pub fn name(self) -> &'static str {
        match self {
            Transport::Tcp => "tcp",
            Transport::Unix => "unix",
        }
    }

    pub fn parse(s: &str) -> anyhow::Result<Transport> {
        match s.trim() {
            "tcp" => Ok(Transport::Tcp),
            "unix" => Ok(Transport::Unix),
            other => bail!("unknown transport {other:?}: use tcp or unix"),
        }
    }

    /// `SKEIN_TRANSPORT` (`tcp` or `unix`), TCP when unset; an unknown value is an error,
    /// not silently TCP.
    pub fn from_env() -> anyhow::Result<Transport> {
        match std::env::var(TRANSPORT_ENV) {
            Ok(v) if !v.trim().is_empty() => {
                Transport::parse(&v).with_context(|| format!("{TRANSPORT_ENV}={v}"))
            }
            _ => Ok(Transport::Tcp),
        }
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The longest socket path Linux accepts: `sun_path` holds 108 bytes, NUL included.
pub const UNIX_PATH_MAX: usize = 107;

/// The socket's file name inside a run directory.
pub const SOCKET_FILE: &str = "router.sock";

/// Where a local swarm's router listens with [`Transport::Unix`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnixSocket {
    pub path: PathBuf,
    /// Not in the run directory (its path was too long, or not usable in an endpoint):
    /// a short path in the runtime directory instead.
    pub fallback: bool,
}

impl UnixSocket {
    /// The zenoh endpoint, `unixsock-stream/<absolute path>`.
    pub fn endpoint(&self) -> String {
        format!("unixsock-stream/{}", self.path.display())
    }

    /// Remove the socket and zenoh's lock file next to it (a router that was killed
    /// leaves both behind; one that closed removed them already).
    pub fn remove(&self) {
        let _ = std::fs::remove_file(&self.path);
        let mut lock = self.path.clone().into_os_string();
        lock.push(".lock");
        let _ = std::fs::remove_file(lock);
    }
}

/// A path usable as the socket: short enough for `sun_path`, valid UTF-8, and without the
/// characters an endpoint cannot hold (`?` starts zenoh metadata, `#` its config, `,`
/// separates endpoints in `--connect`).
fn usable(p: &Path) -> bool {
    p.to_str()
        .is_some_and(|s| s.len() <= UNIX_PATH_MAX && !s.contains(['?', '#', ',']) && p.is_absolute())
}

/// The socket for a swarm whose run directory is `run_dir`: `run_dir/router.sock` if its
/// absolute path fits, else `<runtime dir>/r-<pid>-<n>.sock` (the directory of
/// [`crate::runinfo::runtime_dir`], created with mode 0700), else the same name in
/// `/tmp/skein-<uid>`; an error if none fits.
pub fn unix_socket_path(run_dir: &Path) -> anyhow::Result<UnixSocket> {
    let abs =
        std::path::absolute(run_dir).with_context(|| format!("making {} absolute", run_dir.display()))?;
    let inside = abs.join(SOCKET_FILE);
    if usable(&inside) {
        return Ok(UnixSocket {
            path: inside,
            fallback: false,
        });
    }
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!("r-{}-{n}.sock", std::process::id());
    // SAFETY: getuid never fails.
    let uid = unsafe { libc::getuid() };
    let dirs = [
        crate::runinfo::runtime_dir(),
        PathBuf::from(format!("/tmp/skein-{uid}")),
    ];
    for dir in dirs {
        let path = dir.join(&name);
        if !usable(&path) {
            continue;
        }
        create_private_dir(&dir)?;
        return Ok(UnixSocket { path, fallback: true });
    }
    bail!(
        "no usable Unix socket path: {} is longer than {UNIX_PATH_MAX} bytes (or holds `?`, `#` or `,`), \
         and so is the fallback in {}; use a shorter run directory or --transport tcp",
        inside.display(),
        crate::runinfo::runtime_dir().display()
    )
}

fn create_private_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
            .with_context(|| format!("setting permissions of {}", dir.display()))?;
    }
    Ok(())
}

/// How the launcher sees that the router accepts connections.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Listener {
    Tcp(SocketAddr),
    Unix(PathBuf),
}

impl Listener {
    /// The listener behind a router endpoint (`tcp/`, `tls/` (over TCP) or
    /// `unixsock-stream/`), if it is one the launcher can probe.
    pub fn of(endpoint: &str) -> Option<Listener> {
        if let Some(p) = endpoint.strip_prefix("unixsock-stream/") {
            return Some(Listener::Unix(PathBuf::from(p)));
        }
        endpoint
            .strip_prefix("tcp/")
            .or_else(|| endpoint.strip_prefix("tls/"))
            .and_then(|a| a.parse().ok())
            .map(Listener::Tcp)
    }

    /// One connection attempt (closed at once).
    pub async fn accepts(&self) -> bool {
        match self {
            Listener::Tcp(a) => tokio::net::TcpStream::connect(a).await.is_ok(),
            Listener::Unix(p) => tokio::net::UnixStream::connect(p).await.is_ok(),
        }
    }
}

impl std::fmt::Display for Listener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Listener::Tcp(a) => write!(f, "{a}"),
            Listener::Unix(p) => write!(f, "{}", p.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_run_directory_holds_the_socket() {
        let s = unix_socket_path(Path::new("/tmp/run-1")).unwrap();
        assert_eq!(s.path, Path::new("/tmp/run-1/router.sock"));
        assert!(!s.fallback);
        assert_eq!(s.endpoint(), "unixsock-stream//tmp/run-1/router.sock");
        assert_eq!(Listener::of(&s.endpoint()), Some(Listener::Unix(s.path.clone())));
    }

    #[test]
    fn a_long_or_odd_run_directory_falls_back_to_a_short_path() {
        let long = PathBuf::from("/tmp").join("d".repeat(120));
        for dir in [long, PathBuf::from("/tmp/a,b"), PathBuf::from("/tmp/a#b")] {
            let s = unix_socket_path(&dir).unwrap();
            assert!(s.fallback, "{}", dir.display());
            assert!(s.path.as_os_str().len() <= UNIX_PATH_MAX, "{}", s.path.display());
            assert!(!s.path.starts_with(&dir));
        }
        // Two swarms of one launcher never share a socket.
        let d = PathBuf::from("/tmp").join("e".repeat(120));
        assert_ne!(
            unix_socket_path(&d).unwrap().path,
            unix_socket_path(&d).unwrap().path
        );
    }

    #[test]
    fn transports_parse_and_endpoints_are_probed_by_kind() {
        assert_eq!(Transport::parse("unix").unwrap(), Transport::Unix);
        assert_eq!(Transport::parse("tcp").unwrap(), Transport::Tcp);
        assert!(Transport::parse("udp").is_err());
        assert_eq!(
            Listener::of("tcp/127.0.0.1:7447"),
            Some(Listener::Tcp("127.0.0.1:7447".parse().unwrap()))
        );
        assert_eq!(
            Listener::of("tls/127.0.0.1:7447"),
            Some(Listener::Tcp("127.0.0.1:7447".parse().unwrap()))
        );
        assert_eq!(Listener::of("tcp/router:7447"), None);
    }
}
