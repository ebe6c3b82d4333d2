//! What the mocap bridges' process tests share: a router with the swarm's default-deny ACL
//! (no agents) and the test as an observer of the mocap keys.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use skein_bus::zenoh;
use skein_deploy::acl::{Role, Secrets, USERS_FILE};
use skein_protocol::{decode, Keys, MocapFrame};
use zenoh::Wait;

use crate::{free_port, scratch, spawn_router, KillOnDrop};

/// What the observer saw.
#[derive(Default)]
pub struct MocapSeen {
    pub frames: Vec<MocapFrame>,
    /// Payloads on `mocap/frame` that did not decode as a valid `MocapFrame`.
    pub undecodable: u64,
    /// The latest `mocap/status` (JSON).
    pub status: Option<serde_json::Value>,
}

impl MocapSeen {
    /// A counter of the latest status, 0 before there is one.
    pub fn counter(&self, name: &str) -> u64 {
        self.status
            .as_ref()
            .and_then(|v| v["counters"][name].as_u64())
            .unwrap_or(0)
    }
}

pub struct MocapWatch {
    pub dir: PathBuf,
    pub keys: Keys,
    pub secrets: Secrets,
    pub endpoint: String,
    pub seen: Arc<Mutex<MocapSeen>>,
    pub rt: tokio::runtime::Runtime,
    pub observer: zenoh::Session,
    pub router: KillOnDrop,
}

impl MocapWatch {
    /// A fresh run directory `name`, its secrets, the router and the observer.
    pub fn start(name: &str) -> MocapWatch {
        let dir = scratch(name);
        let keys = Keys::new(name).unwrap();
        let sdir = dir.join("secrets");
        let secrets = Secrets::generate(0);
        secrets.write(&sdir, &keys, &sdir.join(USERS_FILE)).unwrap();
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let router = spawn_router(&endpoint, &sdir, &dir.join("router.log"));
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let mut b = skein_bus::BusArgs::local(&endpoint, name);
        b.credentials = Some(secrets.credentials(Role::Observer));
        b.connect_timeout_s = 20.0;
        let observer = rt.block_on(b.open()).unwrap();
        let seen: Arc<Mutex<MocapSeen>> = Arc::default();
        let s = seen.clone();
        observer
            .declare_subscriber(keys.mocap_frame())
            .callback(move |m| {
                let mut s = s.lock().unwrap();
                match decode::<MocapFrame>(&m.payload().to_bytes()) {
                    Ok(f) => s.frames.push(f),
                    Err(_) => s.undecodable += 1,
                }
            })
            .background()
            .wait()
            .unwrap();
        let s = seen.clone();
        observer
            .declare_subscriber(keys.mocap_status())
            .callback(move |m| {
                if let Ok(v) = serde_json::from_slice(&m.payload().to_bytes()) {
                    s.lock().unwrap().status = Some(v);
                }
            })
            .background()
            .wait()
            .unwrap();
        MocapWatch {
            dir,
            keys,
            secrets,
            endpoint,
            seen,
            rt,
            observer,
            router,
        }
    }
}
