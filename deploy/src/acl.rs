//! Who may say what on a swarm's bus: per-process credentials and the router's
//! default-deny access-control list (Zenoh 1.10 `access_control` + `transport/auth/usrpwd`).
//!
//! Every process is a client of the router, so the router sees every message and its ACL
//! is the one place that enforces this table (peers would bypass it). `P` is
//! `skein/v1/<swarm>`; "in" is what the router accepts *from* the process (ingress),
//! "out" what it forwards *to* it (egress). Anything not listed is dropped.
//!
//! | user | publish (in) | subscribe (in) | liveliness | receives (out) |
//! |---|---|---|---|---|
//! | `agent-<i>` | `P/agent/<i>/cmd_vel`, `P/agent/<i>/status` | `P/agent/<i>/sensing` | token `P/alive/agent/<i>` | `P/agent/<i>/sensing` |
//! | `world` | `P/agent/*/sensing`, `P/world/**`, `P/mocap/**` | `P/agent/*/cmd_vel`, `P/operator`, `P/sensing/**` | watch `P/alive/**`, token `P/alive/world` | commands, operator, sensing ticks and status |
//! | `sensing` | `P/agent/*/sensing`, `P/sensing/**` | `P/mocap/**`, `P/world/**`, `P/operator` | watch `P/alive/**`, token `P/alive/sensing` | mocap, world, operator (live maneuvers) |
//! | `operator` (launcher, `skein status/land/estop`) | `P/operator` | `P/world/**`, `P/agent/*/status` | watch `P/alive/**` | world, status |
//! | `observer` (viewers, recorders) | nothing | `P/**` | watch `P/alive/**`, token `P/alive/observer` | everything |
//! | `radio` (`skein-crazyflie`, the radio bridge) | `P/radio/**` (telemetry, groundings) | `P/agent/*/cmd_vel`, `P/mocap/**`, `P/operator`, `P/radio/grounded` | – | commands, mocap, operator, other bridges' groundings |
//! | `mocap` (`skein-natnet`, the mocap bridge) | `P/mocap/**` (frames, status) | nothing | – | nothing |
//! | `ros` (`skein-ros`, the ROS 2 mirror) | `P/operator` (land, e-stop, live maneuvers from ROS) | `P/world/**`, `P/agent/*/cmd_vel`, `P/agent/*/status` | – | world, commands, status |
//!
//! Everyone may *receive* subscriber declarations under `P/**`: that is how a publisher
//! learns that someone listens (matching), and it reveals key names only, never data.
//!
//! Allow rules only, under default deny: a deny rule would not stop a wildcard put
//! (`P/agent/*/cmd_vel` is not *included in* a rule for `P/agent/4/cmd_vel`), as the
//! project's Zenoh notes (§2.2) found. Infrastructure keys not under `world/`, `mocap/` or
//! `sensing/` need a line here.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use anyhow::Context;
use rand::RngCore;
use serde_json::{json, Value};
use skein_bus::Credentials;
use skein_protocol::Keys;

use crate::tls::Tls;

/// A process's identity on the bus (its Zenoh user name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    Agent(u32),
    World,
    Sensing,
    Operator,
    Observer,
    /// The radio bridge (`skein-crazyflie`), in the world's place on real vehicles: it
    /// hears the agents' commands, the mocap and the operator (land, e-stop), and says
    /// nothing but its telemetry.
    Radio,
    /// A real mocap bridge (`skein-natnet`), in the fake Vicon's place: it publishes mocap
    /// frames and its own status, and hears nothing.
    Mocap,
    /// The ROS 2 mirror (`skein-ros`): it hears the world, the agents' commands and their
    /// status, and says nothing but operator commands (land, e-stop, live maneuvers).
    Ros,
}

impl Role {
    /// Infrastructure roles, each one user.
    pub const INFRA: [Role; 7] = [
        Role::World,
        Role::Sensing,
        Role::Operator,
        Role::Observer,
        Role::Radio,
        Role::Mocap,
        Role::Ros,
    ];

    pub fn user(&self) -> String {
        match self {
            Role::Agent(i) => format!("agent-{i}"),
            Role::World => "world".into(),
            Role::Sensing => "sensing".into(),
            Role::Operator => "operator".into(),
            Role::Observer => "observer".into(),
            Role::Radio => "radio".into(),
            Role::Mocap => "mocap".into(),
            Role::Ros => "ros".into(),
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.user())
    }
}

/// One password per role for a swarm of `n` agents, and with [`Secrets::with_tls`] one
/// certificate per role as well.
#[derive(Clone)]
pub struct Secrets {
    n: usize,
    passwords: BTreeMap<Role, String>,
    tls: Option<Tls>,
}

impl fmt::Debug for Secrets {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Secrets {{ {} users, passwords redacted }}",
            self.passwords.len()
        )
    }
}

/// File names inside a secrets directory.
pub const USERS_FILE: &str = "users.txt";
pub const ROUTER_FILE: &str = "router.json5";

impl Secrets {
    /// Fresh random passwords (128 bits each, from the OS).
    pub fn generate(n: usize) -> Secrets {
        let mut rng = rand::rngs::OsRng;
        let mut passwords = BTreeMap::new();
        let roles = (0..n as u32).map(Role::Agent).chain(Role::INFRA);
        for role in roles {
            let mut b = [0u8; 16];
            rng.fill_bytes(&mut b);
            passwords.insert(role, b.iter().map(|x| format!("{x:02x}")).collect());
        }
        Secrets {
            n,
            passwords,
            tls: None,
        }
    }

    /// Mutual TLS on top of the logins: a CA, the router's certificate and one client
    /// certificate per role (see [`crate::tls`]).
    pub fn with_tls(mut self) -> anyhow::Result<Secrets> {
        self.tls = Some(Tls::generate(self.passwords.keys())?);
        Ok(self)
    }

    pub fn tls(&self) -> bool {
        self.tls.is_some()
    }

    pub fn agents(&self) -> usize {
        self.n
    }

    pub fn credentials(&self, role: Role) -> Credentials {
        Credentials {
            user: role.user(),
            password: self.passwords[&role].clone(),
        }
    }

    /// The router's `user:password` dictionary (`transport/auth/usrpwd/dictionary_file`).
    pub fn dictionary(&self) -> String {
        self.passwords
            .iter()
            .map(|(r, p)| format!("{}:{p}\n", r.user()))
            .collect()
    }

    /// Write the secrets directory: `users.txt` (the router's dictionary), `router.json5`
    /// (the ACL) and one client config `<user>.json5` per role, all readable by the
    /// owner only. `users_path` is where the router will find `users.txt` (a path inside a
    /// container for compose). With TLS also `ca.pem`, `router.crt`/`.key` and
    /// `<user>.crt`/`.key`, which the configs name by their path in `dir` (so `dir` should
    /// be absolute, and TLS is for processes that see `dir` as it is: local swarms).
    pub fn write(&self, dir: &Path, keys: &Keys, users_path: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        restrict(dir, 0o700)?;
        write_private(&dir.join(USERS_FILE), &self.dictionary())?;
        let tls_files = |name: &str| TlsFiles {
            ca: dir.join(CA_FILE),
            cert: dir.join(format!("{name}.crt")),
            key: dir.join(format!("{name}.key")),
        };
        if let Some(tls) = &self.tls {
            write_private(&dir.join(CA_FILE), &tls.ca_cert)?;
            let mut pems: Vec<(String, &crate::tls::Pem)> = vec![("router".into(), &tls.router)];
            pems.extend(tls.clients.iter().map(|(r, p)| (r.user(), p)));
            for (name, pem) in pems {
                let f = tls_files(&name);
                write_private(&f.cert, &pem.cert)?;
                write_private(&f.key, &pem.key)?;
            }
        }
        let tls = self.tls.is_some();
        let router = router_config(
            keys,
            self.n,
            users_path,
            tls.then(|| tls_files("router")).as_ref(),
        );
        write_private(&dir.join(ROUTER_FILE), &pretty(&router))?;
        for role in self.passwords.keys() {
            let files = tls.then(|| tls_files(&role.user()));
            let cfg = client_config(&self.credentials(*role), files.as_ref());
            write_private(&dir.join(format!("{}.json5", role.user())), &pretty(&cfg))?;
        }
        Ok(())
    }
}

fn pretty(v: &Value) -> String {
    serde_json::to_string_pretty(v).expect("json serialises") + "\n"
}

fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let _ = std::fs::remove_file(path);
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut opts, 0o600);
    let mut f = opts
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

fn restrict(path: &Path, mode: u32) -> anyhow::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
            .with_context(|| format!("setting permissions of {}", path.display()))?;
    }
    let _ = mode;
    Ok(())
}

/// The CA certificate's file name in a secrets directory.
pub const CA_FILE: &str = "ca.pem";

/// Where one process finds its TLS material.
pub struct TlsFiles {
    pub ca: std::path::PathBuf,
    pub cert: std::path::PathBuf,
    pub key: std::path::PathBuf,
}

/// A client's zenoh config holding only its credentials (for `--zenoh-config` /
/// `SKEIN_ZENOH_CONFIG`: a mounted file in a container, or `skein status --run DIR`), and
/// with `tls` its client certificate and the swarm's CA.
pub fn client_config(c: &Credentials, tls: Option<&TlsFiles>) -> Value {
    let mut cfg =
        json!({ "transport": { "auth": { "usrpwd": { "user": c.user, "password": c.password } } } });
    if let Some(t) = tls {
        cfg["transport"]["link"] = json!({ "tls": {
            "root_ca_certificate": t.ca.display().to_string(),
            "connect_certificate": t.cert.display().to_string(),
            "connect_private_key": t.key.display().to_string(),
            "enable_mtls": true,
        }});
    }
    cfg
}

/// The router's config: the usrpwd dictionary at `users_path` and the default-deny ACL;
/// with `tls`, its server certificate and mutual TLS (clients must show a certificate from
/// the swarm's CA, and the ACL names each subject by certificate too).
pub fn router_config(keys: &Keys, n: usize, users_path: &Path, tls: Option<&TlsFiles>) -> Value {
    let mut cfg = json!({
        "transport": { "auth": { "usrpwd": { "dictionary_file": users_path.display().to_string() } } },
        "access_control": access_control(keys, n, tls.is_some()),
    });
    if let Some(t) = tls {
        cfg["transport"]["link"] = json!({ "tls": {
            "root_ca_certificate": t.ca.display().to_string(),
            "listen_certificate": t.cert.display().to_string(),
            "listen_private_key": t.key.display().to_string(),
            "enable_mtls": true,
        }});
    }
    cfg
}

/// One rule: `flow` is "ingress" or "egress".
fn rule(id: &str, flow: &str, messages: &[&str], key_exprs: Vec<String>) -> Value {
    json!({
        "id": id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    })
}

const LIVELINESS_WATCH: [&str; 2] = ["declare_liveliness_subscriber", "liveliness_query"];

/// The `access_control` block for a swarm of `n` agents (see the table at the top). With
/// `tls`, a subject is its login *and* its certificate's common name (zenoh ANDs the lists).
pub fn access_control(keys: &Keys, n: usize, tls: bool) -> Value {
    let p = keys.prefix();
    let k = |s: &str| format!("{p}/{s}");
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut grant = |role: Role, role_rules: Vec<Value>| {
        let subject = format!("user-{}", role.user());
        let mut s = json!({ "id": subject, "usernames": [role.user()] });
        if tls {
            s["cert_common_names"] = json!([role.user()]);
        }
        subjects.push(s);
        let ids: Vec<Value> = role_rules.iter().map(|r| r["id"].clone()).collect();
        rules.extend(role_rules);
        policies.push(json!({ "rules": ids, "subjects": [subject] }));
    };

    for i in 0..n as u32 {
        let a = format!("agent-{i}");
        grant(
            Role::Agent(i),
            vec![
                rule(
                    &format!("{a}-publish"),
                    "ingress",
                    &["put"],
                    vec![keys.cmd_vel(i), keys.status(i)],
                ),
                rule(
                    &format!("{a}-subscribe"),
                    "ingress",
                    &["declare_subscriber"],
                    vec![keys.sensing(i)],
                ),
                rule(
                    &format!("{a}-alive"),
                    "ingress",
                    &["liveliness_token"],
                    vec![keys.alive(i)],
                ),
                rule(&format!("{a}-receive"), "egress", &["put"], vec![keys.sensing(i)]),
            ],
        );
    }
    grant(
        Role::World,
        vec![
            rule(
                "world-publish",
                "ingress",
                &["put", "delete"],
                vec![k("agent/*/sensing"), k("world/**"), k("mocap/**")],
            ),
            rule(
                "world-subscribe",
                "ingress",
                &["declare_subscriber"],
                vec![keys.cmd_vel_all(), keys.operator(), k("sensing/**")],
            ),
            rule("world-watch", "ingress", &LIVELINESS_WATCH, vec![k("alive/**")]),
            rule(
                "world-alive",
                "ingress",
                &["liveliness_token"],
                vec![k("alive/world")],
            ),
            rule(
                "world-receive",
                "egress",
                &["put"],
                vec![keys.cmd_vel_all(), keys.operator(), k("sensing/**")],
            ),
            rule("world-seen", "egress", &["liveliness_token"], vec![k("alive/**")]),
        ],
    );
    grant(
        Role::Sensing,
        vec![
            rule(
                "sensing-publish",
                "ingress",
                &["put", "delete"],
                vec![k("agent/*/sensing"), k("sensing/**")],
            ),
            rule(
                "sensing-subscribe",
                "ingress",
                &["declare_subscriber"],
                vec![k("mocap/**"), k("world/**"), keys.operator()],
            ),
            rule("sensing-watch", "ingress", &LIVELINESS_WATCH, vec![k("alive/**")]),
            rule(
                "sensing-alive",
                "ingress",
                &["liveliness_token"],
                vec![k("alive/sensing")],
            ),
            rule(
                "sensing-receive",
                "egress",
                &["put"],
                vec![k("mocap/**"), k("world/**"), keys.operator()],
            ),
            rule(
                "sensing-seen",
                "egress",
                &["liveliness_token"],
                vec![k("alive/**")],
            ),
        ],
    );
    grant(
        Role::Operator,
        vec![
            rule("operator-publish", "ingress", &["put"], vec![keys.operator()]),
            rule(
                "operator-subscribe",
                "ingress",
                &["declare_subscriber"],
                vec![k("world/**"), keys.status_all()],
            ),
            rule(
                "operator-watch",
                "ingress",
                &LIVELINESS_WATCH,
                vec![k("alive/**")],
            ),
            rule(
                "operator-receive",
                "egress",
                &["put"],
                vec![k("world/**"), keys.status_all()],
            ),
            rule(
                "operator-seen",
                "egress",
                &["liveliness_token"],
                vec![k("alive/**")],
            ),
        ],
    );
    grant(
        Role::Observer,
        vec![
            rule(
                "observer-subscribe",
                "ingress",
                &["declare_subscriber"],
                vec![k("**")],
            ),
            rule(
                "observer-watch",
                "ingress",
                &LIVELINESS_WATCH,
                vec![k("alive/**")],
            ),
            rule(
                "observer-alive",
                "ingress",
                &["liveliness_token"],
                vec![keys.observer_alive()],
            ),
            rule("observer-receive", "egress", &["put"], vec![k("**")]),
            rule(
                "observer-seen",
                "egress",
                &["liveliness_token"],
                vec![k("alive/**")],
            ),
        ],
    );
    grant(
        Role::Radio,
        vec![
            rule("radio-publish", "ingress", &["put"], vec![keys.radio_all()]),
            // `radio/grounded`, the one radio key a bridge hears: another bridge process
            // grounded a vehicle, so this one lands its own (the swarm-level rule across
            // processes). Not `radio/**`: bridges have no business with each other's
            // telemetry.
            rule(
                "radio-subscribe",
                "ingress",
                &["declare_subscriber"],
                vec![
                    keys.cmd_vel_all(),
                    k("mocap/**"),
                    keys.operator(),
                    keys.radio_grounded(),
                ],
            ),
            rule(
                "radio-receive",
                "egress",
                &["put"],
                vec![
                    keys.cmd_vel_all(),
                    k("mocap/**"),
                    keys.operator(),
                    keys.radio_grounded(),
                ],
            ),
        ],
    );
    grant(
        Role::Mocap,
        vec![rule("mocap-publish", "ingress", &["put"], vec![keys.mocap_all()])],
    );
    let ros_hears = vec![k("world/**"), keys.cmd_vel_all(), keys.status_all()];
    grant(
        Role::Ros,
        vec![
            rule("ros-publish", "ingress", &["put"], vec![keys.operator()]),
            rule(
                "ros-subscribe",
                "ingress",
                &["declare_subscriber"],
                ros_hears.clone(),
            ),
            rule("ros-receive", "egress", &["put"], ros_hears),
        ],
    );
    // Matching: a publisher learns that a subscriber exists.
    rules.push(rule(
        "everyone-matching",
        "egress",
        &["declare_subscriber", "declare_queryable"],
        vec![k("**")],
    ));
    subjects.push(json!({ "id": "everyone" }));
    policies.push(json!({ "rules": ["everyone-matching"], "subjects": ["everyone"] }));

    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ACL rule with this id (the test fails if there is none).
    fn rule_named(rules: &[Value], id: &str) -> Value {
        rules
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("rule {id}"))
            .clone()
    }

    #[test]
    fn passwords_are_distinct_and_never_printed() {
        let s = Secrets::generate(3);
        let a = s.credentials(Role::Agent(0));
        let b = s.credentials(Role::Agent(1));
        assert_ne!(a.password, b.password);
        assert_eq!(a.password.len(), 32);
        assert!(!format!("{s:?} {a:?}").contains(&a.password));
        assert_eq!(s.dictionary().lines().count(), 3 + Role::INFRA.len());
        assert!(s.dictionary().contains(&format!("agent-1:{}\n", b.password)));
    }

    #[test]
    fn agent_rules_name_only_its_own_keys() {
        let keys = Keys::new("t").unwrap();
        let acl = access_control(&keys, 5, false);
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().unwrap();
        let of = |id: &str| rule_named(rules, id)["key_exprs"].clone();
        assert_eq!(
            of("agent-3-publish"),
            json!(["skein/v1/t/agent/3/cmd_vel", "skein/v1/t/agent/3/status"])
        );
        assert_eq!(of("agent-3-subscribe"), json!(["skein/v1/t/agent/3/sensing"]));
        assert_eq!(of("agent-3-receive"), json!(["skein/v1/t/agent/3/sensing"]));
        // Every rule allows; nothing relies on a deny rule.
        assert!(rules.iter().all(|r| r["permission"] == "allow"));
        // Every policy refers to rules and subjects that exist.
        let subjects: Vec<&Value> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| &s["id"])
            .collect();
        for p in acl["policies"].as_array().unwrap() {
            for r in p["rules"].as_array().unwrap() {
                assert!(rules.iter().any(|x| &x["id"] == r), "{r}");
            }
            for s in p["subjects"].as_array().unwrap() {
                assert!(subjects.contains(&s), "{s}");
            }
        }
    }

    #[test]
    fn the_radio_bridge_hears_commands_mocap_the_operator_and_other_bridges_groundings_and_says_only_radio_keys(
    ) {
        let keys = Keys::new("t").unwrap();
        let acl = access_control(&keys, 2, false);
        let rules = acl["rules"].as_array().unwrap();
        let of = |id: &str| rule_named(rules, id);
        assert_eq!(of("radio-publish")["key_exprs"], json!(["skein/v1/t/radio/**"]));
        assert_eq!(of("radio-publish")["messages"], json!(["put"]));
        let hears = json!([
            "skein/v1/t/agent/*/cmd_vel",
            "skein/v1/t/mocap/**",
            "skein/v1/t/operator",
            "skein/v1/t/radio/grounded"
        ]);
        assert_eq!(of("radio-subscribe")["key_exprs"], hears);
        assert_eq!(of("radio-receive")["key_exprs"], hears);
        let radio_rules: Vec<&Value> = rules
            .iter()
            .filter(|r| r["id"].as_str().is_some_and(|id| id.starts_with("radio-")))
            .collect();
        assert_eq!(radio_rules.len(), 3, "no liveliness, no sensing, no world keys");
        assert!(Secrets::generate(1).dictionary().contains("radio:"));
    }

    #[test]
    fn the_mocap_bridge_publishes_only_mocap_keys_and_hears_nothing() {
        let keys = Keys::new("t").unwrap();
        let acl = access_control(&keys, 2, false);
        let rules = acl["rules"].as_array().unwrap();
        let of = |id: &str| rule_named(rules, id);
        assert_eq!(of("mocap-publish")["key_exprs"], json!(["skein/v1/t/mocap/**"]));
        assert_eq!(of("mocap-publish")["messages"], json!(["put"]));
        assert_eq!(of("mocap-publish")["flows"], json!(["ingress"]));
        let mocap_rules: Vec<&Value> = rules
            .iter()
            .filter(|r| r["id"].as_str().is_some_and(|id| id.starts_with("mocap-")))
            .collect();
        assert_eq!(
            mocap_rules.len(),
            1,
            "no subscription, no liveliness, nothing received"
        );
        let policy = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["subjects"] == json!(["user-mocap"]))
            .expect("a policy for the mocap login");
        assert_eq!(policy["rules"], json!(["mocap-publish"]));
        assert!(Secrets::generate(1).dictionary().contains("mocap:"));
    }

    #[test]
    fn the_ros_mirror_hears_world_commands_and_status_and_says_only_operator_commands() {
        let keys = Keys::new("t").unwrap();
        let acl = access_control(&keys, 2, false);
        let rules = acl["rules"].as_array().unwrap();
        let of = |id: &str| rule_named(rules, id);
        assert_eq!(of("ros-publish")["key_exprs"], json!(["skein/v1/t/operator"]));
        assert_eq!(of("ros-publish")["messages"], json!(["put"]));
        let hears = json!([
            "skein/v1/t/world/**",
            "skein/v1/t/agent/*/cmd_vel",
            "skein/v1/t/agent/*/status"
        ]);
        assert_eq!(of("ros-subscribe")["key_exprs"], hears);
        assert_eq!(of("ros-receive")["key_exprs"], hears);
        let ros_rules = rules
            .iter()
            .filter(|r| r["id"].as_str().is_some_and(|id| id.starts_with("ros-")))
            .count();
        assert_eq!(ros_rules, 3, "no sensing, no liveliness, no other key");
        assert!(Secrets::generate(1).dictionary().contains("ros:"));
    }

    #[test]
    fn router_config_is_a_valid_zenoh_config() {
        let keys = Keys::new("t").unwrap();
        let cfg = router_config(&keys, 4, Path::new("/run/skein/users.txt"), None);
        let text = serde_json::to_string(&cfg).unwrap();
        skein_bus::zenoh::Config::from_json5(&text).expect("zenoh accepts the generated config");
        let files = TlsFiles {
            ca: "/s/ca.pem".into(),
            cert: "/s/router.crt".into(),
            key: "/s/router.key".into(),
        };
        let cfg = router_config(&keys, 4, Path::new("/s/users.txt"), Some(&files));
        let text = serde_json::to_string(&cfg).unwrap();
        skein_bus::zenoh::Config::from_json5(&text).expect("zenoh accepts the TLS router config");
        let acl = &cfg["access_control"];
        let agent3 = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["id"] == "user-agent-3")
            .unwrap();
        assert_eq!(agent3["cert_common_names"], json!(["agent-3"]));
        assert_eq!(agent3["usernames"], json!(["agent-3"]));
    }
}
