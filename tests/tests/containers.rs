//! The swarm in containers: `skein images` builds the images here (no registry), `skein
//! compose` writes the compose directory, docker-compose brings up the 5-agent pyramid, and
//! the test watches it from outside (a host client on the router's published port) until
//! the world writes its summary to the mounted volume; then everything is torn down.
//!
//! Needs a Docker engine and docker-compose, so these tests are ignored by default:
//! `scripts/test` runs them (`--ignored`) when both answer, and says "SKIPPED" otherwise.
//! Run without them, they fail with the reason; they never pass without running.
//! `SKEIN_TEST_STATIC_IMAGES=1` builds the static-glibc images instead (~10 min the first
//! time).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use skein_tests::*;

struct Project {
    name: String,
    file: PathBuf,
}

impl Project {
    fn compose(&self, args: &[&str], limit: Duration) -> std::process::Output {
        run_with_deadline(
            Command::new("docker-compose")
                .args(["-p", &self.name, "-f"])
                .arg(&self.file)
                .args(args),
            limit,
        )
    }

    fn containers(&self) -> Vec<String> {
        let o = Command::new("docker")
            .args([
                "ps",
                "-a",
                "-q",
                "--filter",
                &format!("label=com.docker.compose.project={}", self.name),
            ])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .map(String::from)
            .collect()
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let _ = Command::new("docker-compose")
            .args(["-p", &self.name, "-f"])
            .arg(&self.file)
            .args(["down", "--timeout", "5"])
            .output();
    }
}

fn alive_from_outside(dir: &Path) -> usize {
    let o = run_with_deadline(
        Command::new(bin("skein")).args([
            "status",
            "--json",
            // Agents send status once a second: 2.2 s always holds two, so a rate.
            "--window-s",
            "2.2",
            "--run",
            dir.to_str().unwrap(),
        ]),
        Duration::from_secs(30),
    );
    if !o.status.success() {
        return 0;
    }
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["agents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["alive"] == true && a["rate_hz"].as_f64().unwrap_or(0.0) > 10.0)
        .count()
}

/// Docker and docker-compose must be there: these tests are only run when asked for.
fn require_docker() {
    if let Err(why) = skein_deploy::images::docker_available() {
        panic!("no Docker engine ({why}): the container tests cannot run here");
    }
    if Command::new("docker-compose").arg("version").output().is_err() {
        panic!("docker-compose is not installed: the container tests cannot run here");
    }
}

const TAG: &str = "skein-test";

/// `skein images`, once per test process.
fn build_images() {
    static BUILT: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let static_images = std::env::var("SKEIN_TEST_STATIC_IMAGES").is_ok_and(|v| v == "1");
        let mut args = vec!["images", "--tag", TAG];
        if static_images {
            args.push("--static");
        }
        let o = skein(&args, Duration::from_secs(if static_images { 3600 } else { 300 }));
        assert!(
            o.status.success(),
            "skein images: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let listing = String::from_utf8_lossy(&o.stdout).to_string();
        for image in [
            "skein-router",
            "skein-world",
            "skein-sensing",
            "skein-observer",
            "skein-agent",
        ] {
            assert!(listing.contains(&format!("{image}:{TAG}")), "{listing}");
        }
    });
}

/// `skein compose` of the demo pyramid into `dir`, on a free host port; the project.
fn compose_dir(dir: &Path, name: &str) -> (Project, u16) {
    let port = free_port();
    let scenario = root().join("examples/pyramid/demo.toml");
    let o = skein(
        &[
            "compose",
            scenario.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--port",
            &port.to_string(),
            "--tag",
            TAG,
            "--swarm",
            name,
        ],
        Duration::from_secs(60),
    );
    assert!(
        o.status.success(),
        "skein compose: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let yaml = std::fs::read_to_string(dir.join("docker-compose.yml")).unwrap();
    assert!(
        !yaml.lines().any(|l| l.starts_with("name:")),
        "no top-level name: (compose 1.29)"
    );
    let project = Project {
        name: format!("{name}{}", std::process::id()),
        file: dir.join("docker-compose.yml"),
    };
    let cfg = project.compose(&["config", "--quiet"], Duration::from_secs(30));
    assert!(
        cfg.status.success(),
        "compose config: {}",
        String::from_utf8_lossy(&cfg.stderr)
    );
    (project, port)
}

/// Wait for the world's summary in `DIR/out`, check convergence, tear down.
fn converges_then_down(project: Project, dir: &Path) {
    // From outside: a host client with the operator's login, on the published port.
    assert!(
        wait_until(Duration::from_secs(60), || alive_from_outside(dir) == 5),
        "5 agents alive and answering, seen from the host"
    );
    let summary = dir.join("out/summary.json");
    let done = wait_until(Duration::from_secs(120), || {
        std::fs::read_to_string(&summary).is_ok_and(|t| serde_json::from_str::<serde_json::Value>(&t).is_ok())
    });
    if !done {
        let logs = project.compose(&["logs", "--tail", "20"], Duration::from_secs(30));
        panic!("no summary; logs:\n{}", String::from_utf8_lossy(&logs.stdout));
    }
    let s = read_json(&summary);
    assert_eq!(s["converged"], true, "{s:#}");
    assert_eq!(s["collisions"], 0);
    assert_eq!(s["agents"], 5);
    // The observer container records the mission and draws its plots after the summary.
    let recorded = wait_until(Duration::from_secs(60), || {
        dir.join("out/plots/formation_error.png").is_file()
    });
    assert!(recorded, "the observer wrote no plots in out/plots");
    let mcap = std::fs::metadata(dir.join("out/recording.mcap"))
        .map(|m| m.len())
        .unwrap_or(0);
    assert!(mcap > 100_000, "recording.mcap holds the mission ({mcap} bytes)");
    let down = project.compose(&["down", "--timeout", "5"], Duration::from_secs(120));
    assert!(
        down.status.success(),
        "compose down: {}",
        String::from_utf8_lossy(&down.stderr)
    );
    assert!(project.containers().is_empty(), "nothing left running");
}

#[test]
#[ignore = "needs a Docker engine and docker-compose (scripts/test runs it when both are there)"]
fn compose_pyramid_converges_in_containers() {
    require_docker();
    let _g = heavy();
    build_images();
    let dir = scratch("compose").join("swarm");
    let (project, _) = compose_dir(&dir, "ctest");
    let up = project.compose(&["up", "-d"], Duration::from_secs(120));
    assert!(
        up.status.success(),
        "compose up: {}",
        String::from_utf8_lossy(&up.stderr)
    );
    assert_eq!(
        project.containers().len(),
        8,
        "router, world, observer and 5 agents"
    );
    converges_then_down(project, &dir);
}

/// The multi-host layout on one machine: agent 4 runs outside the compose project (as on
/// another host), with the same login file, against the router's published port.
#[test]
#[ignore = "needs a Docker engine and docker-compose (scripts/test runs it when both are there)"]
fn an_agent_outside_the_containers_joins_through_the_published_port() {
    require_docker();
    let _g = heavy();
    build_images();
    let dir = scratch("compose-host").join("swarm");
    let (project, port) = compose_dir(&dir, "chost");
    let up = project.compose(
        &[
            "up", "-d", "router", "world", "observer", "agent-0", "agent-1", "agent-2", "agent-3",
        ],
        Duration::from_secs(120),
    );
    assert!(
        up.status.success(),
        "compose up: {}",
        String::from_utf8_lossy(&up.stderr)
    );
    assert_eq!(project.containers().len(), 7, "agent 4 is not a container");
    let args = strings(&[
        "--id",
        "4",
        "--gains",
        dir.join("mission/gains.json").to_str().unwrap(),
        "--connect",
        &format!("tcp/127.0.0.1:{port}"),
        "--swarm",
        "chost",
    ]);
    let login = dir.join("secrets/agent-4.json5");
    let envs = vec![("SKEIN_ZENOH_CONFIG".to_owned(), login.display().to_string())];
    let _agent = spawn_logged(&bin("skein-agent"), &args, &envs, &dir.join("host-agent-4.log"));
    converges_then_down(project, &dir);
}
