//! One swarm over several hosts (ground stations): each host runs its own router, and its
//! processes connect to it; the routers are meshed hub and spokes (every other router
//! connects to the hub's). Each router keeps the swarm's default-deny ACL for its own
//! clients, so a process is held to its role by the router it logs in to, on whatever host.
//!
//! The router-to-router link needs a subject of its own in both ACLs, allowed to carry
//! everything of the swarm (what crosses it is already filtered where it entered):
//! - on the hub, the spoke logs in as the user [`MESH_USER`] (usrpwd, like any client);
//! - on a spoke, the hub does not log in (usrpwd proves only the connecting side), so the
//!   hub is recognised by its Zenoh id, which [`hub`] fixes. A client that claimed the
//!   hub's id at a spoke's listener would be trusted too: on a network where that matters,
//!   the mesh needs mutual TLS (`--tls` certificates), which is not done here.

use serde_json::{json, Value};
use skein_protocol::Keys;

/// The user a spoke router logs in to the hub as.
pub const MESH_USER: &str = "mesh";

fn allow_all(cfg: &mut Value, keys: &Keys, subject: Value) {
    let ac = &mut cfg["access_control"];
    let id = subject["id"].as_str().unwrap_or("mesh").to_owned();
    let rule = format!("{id}-everything");
    ac["subjects"]
        .as_array_mut()
        .expect("the ACL has subjects")
        .push(subject);
    ac["rules"]
        .as_array_mut()
        .expect("the ACL has rules")
        .push(json!({
            "id": rule,
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": [
                "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"
            ],
            "key_exprs": [format!("{}/**", keys.prefix())],
        }));
    ac["policies"]
        .as_array_mut()
        .expect("the ACL has policies")
        .push(json!({ "rules": [rule], "subjects": [id] }));
}

/// The hub's router config: `base` (from [`crate::acl::router_config`]) with a fixed Zenoh
/// id and the mesh login allowed. Add `MESH_USER:password` to its users file
/// ([`dictionary_line`]).
pub fn hub(mut base: Value, keys: &Keys, hub_zid: &str) -> Value {
    base["id"] = json!(hub_zid);
    allow_all(
        &mut base,
        keys,
        json!({ "id": "mesh-spoke", "usernames": [MESH_USER] }),
    );
    base
}

/// A spoke's router config: `base` with its own id, connecting to the hub at
/// `hub_endpoint` as [`MESH_USER`], and the hub (by its id) allowed.
pub fn spoke(
    mut base: Value,
    keys: &Keys,
    own_zid: &str,
    hub_zid: &str,
    hub_endpoint: &str,
    password: &str,
) -> Value {
    base["id"] = json!(own_zid);
    base["connect"] = json!({ "endpoints": [hub_endpoint] });
    base["transport"]["auth"]["usrpwd"]["user"] = json!(MESH_USER);
    base["transport"]["auth"]["usrpwd"]["password"] = json!(password);
    allow_all(&mut base, keys, json!({ "id": "mesh-hub", "zids": [hub_zid] }));
    base
}

/// The hub's users-file line for the mesh login.
pub fn dictionary_line(password: &str) -> String {
    format!("{MESH_USER}:{password}\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::acl::router_config;
    use std::path::Path;

    #[test]
    fn the_mesh_subjects_are_added_to_the_swarms_acl() {
        let keys = Keys::new("lab").unwrap();
        let base = router_config(&keys, 2, Path::new("users.txt"), None);
        let n_rules = base["access_control"]["rules"].as_array().unwrap().len();
        let h = hub(base.clone(), &keys, "a1");
        assert_eq!(h["id"], "a1");
        assert_eq!(
            h["access_control"]["rules"].as_array().unwrap().len(),
            n_rules + 1
        );
        assert_eq!(
            h["access_control"]["default_permission"], "deny",
            "still default-deny"
        );
        let s = spoke(base, &keys, "b2", "a1", "tcp/10.0.0.1:7447", "pw");
        assert_eq!(s["connect"]["endpoints"][0], "tcp/10.0.0.1:7447");
        assert_eq!(s["transport"]["auth"]["usrpwd"]["user"], MESH_USER);
        assert_eq!(s["transport"]["auth"]["usrpwd"]["dictionary_file"], "users.txt");
        let subj = s["access_control"]["subjects"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .clone();
        assert_eq!(subj["zids"][0], "a1");
        let rule = s["access_control"]["rules"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .clone();
        assert_eq!(rule["key_exprs"][0], "skein/v1/lab/**", "only the swarm's keys");
    }
}
