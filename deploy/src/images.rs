//! `skein images`: container images of the router, the world, the sensing service, the
//! observer and the agent, built from
//! binaries made on this machine. No registry is needed: every image is `FROM scratch`
//! (an empty base, nothing to pull) plus one binary and, for a normal (dynamic) build, the
//! exact shared libraries `ldd` says it loads, at the same paths. `--static` builds
//! static-glibc binaries instead (`+crt-static`, in `target/static`, once: ~10 min on 2
//! cores) and the image holds the binary alone. The `skein` command itself is never in an
//! image (it links the gain designer's BLAS); gains are designed on the host and mounted.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{anyhow, bail, Context};

/// (image name, binary).
pub const IMAGES: [(&str, &str); 5] = [
    ("skein-router", "skein-router"),
    ("skein-world", "skein-world"),
    ("skein-sensing", "skein-sensing"),
    ("skein-observer", "skein-observer"),
    ("skein-agent", "skein-agent"),
];

/// The (crate, binary) pairs a static build compiles.
const CRATES: [(&str, &str); 5] = [
    ("skein-deploy", "skein-router"),
    ("skein-sim", "skein-world"),
    ("skein-sensing", "skein-sensing"),
    ("skein-observer", "skein-observer"),
    ("skein-agent", "skein-agent"),
];

pub const STATIC_TARGET: &str = "x86_64-unknown-linux-gnu";

pub struct ImageSpec {
    /// Build static-glibc binaries first (otherwise use the ones in `bin_dir`).
    pub static_build: bool,
    pub tag: String,
    /// Where the dynamic binaries are (normally next to `skein`).
    pub bin_dir: PathBuf,
    /// The workspace to build from (for `static_build`).
    pub workspace: PathBuf,
    /// Scratch space for the build contexts.
    pub work_dir: PathBuf,
}

#[derive(Debug, Clone)]
pub struct Built {
    pub image: String,
    pub bytes: u64,
    /// Files in the image besides the binary (shared libraries).
    pub libs: Vec<PathBuf>,
}

/// Is a Docker engine reachable? `Err` holds the reason, for a skip message.
pub fn docker_available() -> Result<(), String> {
    match Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
    {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "docker info failed: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .next()
                .unwrap_or("")
                .trim()
        )),
        Err(e) => Err(format!("cannot run docker: {e}")),
    }
}

pub fn build(spec: &ImageSpec) -> anyhow::Result<Vec<Built>> {
    docker_available().map_err(|e| anyhow!("no Docker engine: {e}"))?;
    let bin_dir = if spec.static_build {
        static_build(&spec.workspace)?
    } else {
        spec.bin_dir.clone()
    };
    let mut out = Vec::new();
    for (image, bin) in IMAGES {
        let exe = bin_dir.join(bin);
        if !exe.is_file() {
            bail!(
                "{} is missing: run `cargo build --release --bins` first{}",
                exe.display(),
                if spec.static_build {
                    ""
                } else {
                    " (or use --static)"
                }
            );
        }
        let libs = shared_libraries(&exe)?;
        if spec.static_build && !libs.is_empty() {
            bail!("{} is not static: it loads {libs:?}", exe.display());
        }
        let ctx = spec.work_dir.join(image);
        let _ = std::fs::remove_dir_all(&ctx);
        let rootfs = ctx.join("rootfs");
        let target = rootfs.join("usr/local/bin").join(bin);
        copy_into(&exe, &target)?;
        strip(&target);
        for lib in &libs {
            copy_into(lib, &rootfs.join(lib.strip_prefix("/").unwrap_or(lib)))?;
        }
        std::fs::write(ctx.join("Dockerfile"), dockerfile(bin))?;
        let name = format!("{image}:{}", spec.tag);
        let st = Command::new("docker")
            .args(["build", "--quiet", "--tag", &name])
            .arg(&ctx)
            // The legacy builder: BuildKit may try to pull a frontend image.
            .env("DOCKER_BUILDKIT", "0")
            .stdout(Stdio::null())
            .status()
            .context("running docker build")?;
        if !st.success() {
            bail!("docker build of {name} failed ({st})");
        }
        let size = Command::new("docker")
            .args(["image", "inspect", "--format", "{{.Size}}", &name])
            .output()
            .context("docker image inspect")?;
        let bytes = String::from_utf8_lossy(&size.stdout).trim().parse().unwrap_or(0);
        out.push(Built {
            image: name,
            bytes,
            libs,
        });
    }
    Ok(out)
}

fn dockerfile(bin: &str) -> String {
    format!(
        "# Written by `skein images`. FROM scratch is empty: nothing is pulled, no registry needed.\n\
         FROM scratch\n\
         COPY rootfs/ /\n\
         # Not root by default; `skein compose` sets the invoking user's uid:gid.\n\
         USER 65534:65534\n\
         ENTRYPOINT [\"/usr/local/bin/{bin}\"]\n"
    )
}

fn copy_into(from: &Path, to: &Path) -> anyhow::Result<()> {
    if let Some(d) = to.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    // fs::copy follows symlinks: the image gets the library itself under the linked name.
    std::fs::copy(from, to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    Ok(())
}

/// Strip symbols if `strip` is installed (a smaller image; the binary works either way).
fn strip(path: &Path) {
    let _ = Command::new("strip")
        .arg(path)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// The shared objects `ldd` lists for `exe` (loader included); empty for a static binary.
pub fn shared_libraries(exe: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let o = Command::new("ldd")
        .arg(exe)
        .output()
        .context("running ldd (needed to collect the shared libraries of a dynamic binary)")?;
    let text = String::from_utf8_lossy(&o.stdout);
    if text.contains("statically linked") || String::from_utf8_lossy(&o.stderr).contains("not a dynamic") {
        return Ok(Vec::new());
    }
    if !o.status.success() {
        bail!(
            "ldd {} failed: {}",
            exe.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(parse_ldd(&text))
}

/// `libc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x...)` and `/lib64/ld-linux-x86-64.so.2
/// (0x...)` lines give paths; `linux-vdso.so.1 (0x...)` is in the kernel and has none.
fn parse_ldd(text: &str) -> Vec<PathBuf> {
    let mut libs = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        let path = match line.split_once("=>") {
            Some((_, rest)) => rest.split_whitespace().next(),
            None => line.split_whitespace().next(),
        };
        if let Some(p) = path.filter(|p| p.starts_with('/')) {
            libs.push(PathBuf::from(p));
        }
    }
    libs
}

/// Build static-glibc binaries into `WORKSPACE/target/static`; returns their directory.
fn static_build(workspace: &Path) -> anyhow::Result<PathBuf> {
    if !workspace.join("Cargo.toml").is_file() {
        bail!(
            "{} is not the Skein workspace (pass --workspace DIR)",
            workspace.display()
        );
    }
    let target_dir = workspace.join("target/static");
    eprintln!(
        "skein images: static build into {} (the first one takes ~10 min on 2 cores)",
        target_dir.display()
    );
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace)
        .args(["build", "--release", "--target", STATIC_TARGET])
        .env("CARGO_TARGET_DIR", &target_dir)
        // With --target, only the target's code is static; build scripts stay host-dynamic.
        .env("RUSTFLAGS", "-C target-feature=+crt-static");
    for (krate, bin) in CRATES {
        cmd.args(["-p", krate, "--bin", bin]);
    }
    let st = cmd.status().context("running cargo")?;
    if !st.success() {
        bail!("static build failed ({st})");
    }
    Ok(target_dir.join(STATIC_TARGET).join("release"))
}

/// `docker save` the images into one tar file (to carry them to other hosts: `docker load -i`).
pub fn save(images: &[String], file: &Path) -> anyhow::Result<()> {
    let st = Command::new("docker")
        .arg("save")
        .arg("-o")
        .arg(file)
        .args(images)
        .status()
        .context("running docker save")?;
    if !st.success() {
        bail!("docker save failed ({st})");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ldd_lines() {
        let text = "\tlinux-vdso.so.1 (0x00007ffd)\n\
                    \tlibgcc_s.so.1 => /lib/x86_64-linux-gnu/libgcc_s.so.1 (0x00007f)\n\
                    \tlibc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x00007f)\n\
                    \t/lib64/ld-linux-x86-64.so.2 (0x00007f)\n";
        assert_eq!(
            parse_ldd(text),
            vec![
                PathBuf::from("/lib/x86_64-linux-gnu/libgcc_s.so.1"),
                PathBuf::from("/lib/x86_64-linux-gnu/libc.so.6"),
                PathBuf::from("/lib64/ld-linux-x86-64.so.2"),
            ]
        );
    }
}
