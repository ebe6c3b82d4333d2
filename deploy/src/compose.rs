//! `skein compose SCENARIO --out DIR`: a directory that runs the mission in containers.
//!
//! ```text
//! DIR/docker-compose.yml   router, world, sensing (vicon scenarios), observer,
//!                          agent-0 .. agent-N-1 (one service each)
//! DIR/mission/             scenario.toml, formation.toml, gains.json (designed on the host),
//!                          agents/agent-<i>.json (each agent's settings)
//! DIR/secrets/             router.json5 (ACL), users.txt, <user>.json5 (one login each)
//! DIR/out/                 summary.json (world), recording.mcap and plots/ (observer)
//! DIR/swarm.json           how `skein status/land/estop --run DIR` reach the router
//! ```
//!
//! The file avoids everything Debian's docker-compose 1.29 rejects (top-level `name:`,
//! `include:`), so it works with compose v1 and v2. Each service mounts only its own
//! login (`SKEIN_ZENOH_CONFIG`), never another's; credentials are not in the compose
//! file, the command line or the image.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use skein_config::scenario::ClockMode;
use skein_config::Scenario;
use skein_protocol::Keys;

use crate::acl::{Role, Secrets, ROUTER_FILE, USERS_FILE};
use crate::runinfo::RunInfo;

/// Port the router listens on inside its container.
pub const ROUTER_PORT: u16 = 7447;
pub const COMPOSE_FILE: &str = "docker-compose.yml";

pub struct ComposeSpec {
    pub scenario: Scenario,
    pub gains_path: PathBuf,
    pub out_dir: PathBuf,
    pub swarm: String,
    /// The router's port on the host.
    pub host_port: u16,
    /// Host address the router's port is published on: 127.0.0.1 (this host only) or
    /// 0.0.0.0 (agents on other hosts may connect).
    pub publish_addr: String,
    /// Image tag (`skein images --tag`).
    pub tag: String,
    /// Overrides the scenario's clock.
    pub clock: Option<ClockMode>,
    /// `uid:gid` the containers run as (owner of DIR/out and of the secrets).
    pub user: String,
}

/// The `uid:gid` of this process.
pub fn current_user() -> String {
    // SAFETY: getuid/getgid never fail.
    unsafe { format!("{}:{}", libc::getuid(), libc::getgid()) }
}

/// Write the compose directory; returns the compose file's path.
pub fn write(spec: &ComposeSpec) -> anyhow::Result<PathBuf> {
    let n = spec.scenario.formation.n();
    let keys = Keys::new(&spec.swarm)?;
    let dir = &spec.out_dir;
    let mission = dir.join("mission");
    for d in [dir.clone(), mission.clone(), dir.join("out")] {
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
    }
    // The mission files, self-contained: the scenario points at the copied formation.
    std::fs::copy(&spec.scenario.formation_path, mission.join("formation.toml"))
        .with_context(|| format!("copying {}", spec.scenario.formation_path.display()))?;
    let gains = mission.join("gains.json");
    if !same_file(&spec.gains_path, &gains) {
        std::fs::copy(&spec.gains_path, &gains)
            .with_context(|| format!("copying {}", spec.gains_path.display()))?;
    }
    let text = std::fs::read_to_string(&spec.scenario.path)
        .with_context(|| format!("reading {}", spec.scenario.path.display()))?;
    let mut table: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", spec.scenario.path.display()))?;
    table.insert("formation".into(), "formation.toml".into());
    table.remove("gains");
    if let Some(mode) = spec.clock {
        let clock = table
            .entry("clock")
            .or_insert_with(|| toml::Value::Table(Default::default()));
        let clock = clock
            .as_table_mut()
            .ok_or_else(|| anyhow!("{}: [clock] is not a table", spec.scenario.path.display()))?;
        let m = match mode {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        };
        clock.insert("mode".into(), m.into());
    }
    let header = format!(
        "# Copied by `skein compose` from {}; paths point into this directory.\n",
        spec.scenario.path.display()
    );
    std::fs::write(mission.join("scenario.toml"), header + &toml::to_string(&table)?)?;
    // Fail now, not inside a container, if the rewritten scenario does not load.
    let scenario = Scenario::load(&mission.join("scenario.toml")).map_err(|e| anyhow!("{e}"))?;
    // One settings file per agent, with the gains path as the container sees it.
    for i in 0..n as u32 {
        crate::mission::write_agent_config(
            &scenario,
            i,
            Path::new("/skein/gains.json"),
            &mission.join("agents"),
        )?;
    }

    let secrets = Secrets::generate(n);
    secrets.write(&dir.join("secrets"), &keys, Path::new("/run/skein/users.txt"))?;

    let file = dir.join(COMPOSE_FILE);
    std::fs::write(&file, compose_yaml(spec, n)).with_context(|| format!("writing {}", file.display()))?;
    RunInfo {
        swarm: spec.swarm.clone(),
        connect: vec![format!("tcp/127.0.0.1:{}", spec.host_port)],
        operator_config: PathBuf::from(format!("secrets/{}.json5", Role::Operator.user())),
        observer_config: PathBuf::from(format!("secrets/{}.json5", Role::Observer.user())),
        agents: n,
        kind: "compose".into(),
        launcher_pid: None,
    }
    .write(dir)?;
    Ok(file)
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

/// A YAML string (JSON string syntax is valid YAML and needs no thought about escaping).
fn q(s: &str) -> String {
    serde_json::to_string(s).expect("strings serialise")
}

fn list(items: &[String]) -> String {
    format!("[{}]", items.iter().map(|s| q(s)).collect::<Vec<_>>().join(", "))
}

fn compose_yaml(spec: &ComposeSpec, n: usize) -> String {
    let bus = |mut args: Vec<String>| {
        args.extend(["--swarm".into(), spec.swarm.clone()]);
        args
    };
    let mut y = String::new();
    let _ = writeln!(
        y,
        "# Written by `skein compose` for {} ({n} agents, swarm {:?}).\n\
         # Images: `skein images --tag {tag}`. Run: `docker-compose up --exit-code-from world`\n\
         # (stops everything when the mission ends), or `up -d` and `skein status --run .`.\n\
         # Every process is a client of `router`, whose default-deny ACL gives each service only\n\
         # its own keys; each service mounts only its own login from secrets/.\n\
         # Other hosts: same file and images, another endpoint, e.g.\n\
         #   SKEIN_ROUTER=tcp/10.0.0.5:{port} docker-compose up --no-deps agent-3 agent-4\n\
         # Works with docker-compose 1.29 (no top-level `name:`) and compose v2.",
        spec.scenario.path.display(),
        spec.swarm,
        tag = spec.tag,
        port = spec.host_port,
    );
    let _ = writeln!(
        y,
        "x-client: &client\n  user: {user}\n  environment:\n    SKEIN_ZENOH_CONFIG: \"/run/skein/zenoh.json5\"\n    \
         SKEIN_CONNECT: \"${{SKEIN_ROUTER:-tcp/router:{ROUTER_PORT}}}\"\n    RUST_LOG: \"info,zenoh=warn\"\n  depends_on: [router]\n  stop_grace_period: 5s\n",
        user = q(&spec.user)
    );
    let _ = writeln!(y, "services:");
    let router_cmd = vec![
        "--listen".to_owned(),
        format!("tcp/0.0.0.0:{ROUTER_PORT}"),
        "--config".into(),
        format!("/run/skein/{ROUTER_FILE}"),
        "--users".into(),
        format!("/run/skein/{USERS_FILE}"),
    ];
    let _ = writeln!(
        y,
        "  router:\n    image: {img}\n    command: {cmd}\n    user: {user}\n    environment:\n      \
         RUST_LOG: \"info,zenoh=warn\"\n    volumes:\n      - \"./secrets/{ROUTER_FILE}:/run/skein/{ROUTER_FILE}:ro\"\n      \
         - \"./secrets/{USERS_FILE}:/run/skein/{USERS_FILE}:ro\"\n    ports:\n      - {port}\n    \
         restart: on-failure\n    stop_grace_period: 5s\n",
        img = q(&format!("skein-router:{}", spec.tag)),
        cmd = list(&router_cmd),
        user = q(&spec.user),
        port = q(&format!("{}:{}:{ROUTER_PORT}", spec.publish_addr, spec.host_port)),
    );
    // A client service: its login mounted as its zenoh config, plus `mounts`.
    let client = |y: &mut String,
                  name: &str,
                  image: &str,
                  role: Role,
                  cmd: Vec<String>,
                  mounts: &[&str],
                  restart: bool| {
        let _ = write!(
            y,
            "  {name}:\n    <<: *client\n    image: {img}\n    command: {cmd}\n    volumes:\n      \
             - \"./secrets/{u}.json5:/run/skein/zenoh.json5:ro\"\n",
            img = q(&format!("{image}:{}", spec.tag)),
            cmd = list(&cmd),
            u = role.user(),
        );
        for m in mounts {
            let _ = writeln!(y, "      - {}", q(m));
        }
        if restart {
            y.push_str("    restart: on-failure\n");
        }
        y.push('\n');
    };
    let mission = "./mission:/skein/mission:ro";
    let out = "./out:/skein/out";
    let world_cmd = bus(vec![
        "--scenario".into(),
        "/skein/mission/scenario.toml".into(),
        "--out".into(),
        "/skein/out".into(),
    ]);
    client(
        &mut y,
        "world",
        "skein-world",
        Role::World,
        world_cmd,
        &[mission, out],
        false,
    );
    if spec.scenario.sensing.source == skein_config::scenario::SensingSource::Vicon {
        // The sensing service: the world's arguments without its output directory.
        let cmd = bus(vec!["--scenario".into(), "/skein/mission/scenario.toml".into()]);
        client(
            &mut y,
            "sensing",
            "skein-sensing",
            Role::Sensing,
            cmd,
            &[mission],
            true,
        );
    }
    // The recorder: listens to everything, publishes nothing (its login allows no more),
    // stops by itself after the world's summary and draws the plots into out/.
    let cmd = bus(vec![
        "--scenario".into(),
        "/skein/mission/scenario.toml".into(),
        "--out".into(),
        "/skein/out".into(),
        "--until-summary".into(),
    ]);
    client(
        &mut y,
        "observer",
        "skein-observer",
        Role::Observer,
        cmd,
        &[mission, out],
        false,
    );
    for i in 0..n as u32 {
        // Each agent sees its own settings and the gains, nothing else of the mission.
        let cmd = bus(vec!["--config".into(), "/skein/agent.json".into()]);
        let gains = "./mission/gains.json:/skein/gains.json:ro";
        let config = format!("./mission/agents/agent-{i}.json:/skein/agent.json:ro");
        client(
            &mut y,
            &format!("agent-{i}"),
            "skein-agent",
            Role::Agent(i),
            cmd,
            &[gains, &config],
            true,
        );
    }
    y
}
