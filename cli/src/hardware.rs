//! The hardware file of `skein up SCENARIO --hardware HW.toml`: which radio and which mocap
//! body is each agent's vehicle, where the mocap comes from, and the radio bridges'
//! envelope. With it the launcher starts, in the simulated world's place, the mocap bridge
//! (`skein-natnet` or `skein-qtm`), `skein-sensing` and one `skein-crazyflie` per radio (or
//! per named group of radios); the agents are the same processes as in simulation.
//!
//! ```toml
//! [mocap]
//! source = "natnet"                 # "natnet" (OptiTrack Motive), "qtm" (Qualisys) or "external"
//! server = "192.168.1.10"           # the mocap PC, IPv4[:PORT]
//! up_axis = "y"                     # optional: natnet's default y, qtm's z
//! interface = "0.0.0.0"             # optional, natnet only: the local interface
//!
//! [bridge]                          # optional: every radio bridge's settings, as in the
//! rate_hz = 50.0                    # bridge's own file (rate_hz, battery_period_ms,
//! [bridge.safety]                   # [flight], [safety], [preflight])
//! fence_min = [-1.5, -2.0, -0.05]
//! fence_max = [1.5, 2.0, 1.45]
//!
//! [[radio]]                         # one Crazyradio, as in the bridge's file
//! process = "a"                     # optional: radios with the same name share one bridge
//!                                   # process (default: one process per radio)
//! broadcast = "radio://0/80"        # optional, as in the bridge's file
//! [[radio.vehicle]]
//! agent = 0
//! uri = "radio://0/80/2M/E7E7E7E7E1"
//! body = "cf1"                      # optional: the scenario's body name for the agent
//! mocap_id = 1                      # optional, natnet only: Motive's streaming id of the body
//! pose_id = 0xE1                    # optional for radio URIs, as in the bridge's file
//! ```
//!
//! The `[[radio]]` tables are the bridge file's (`skein_crazyflie::config`): the launcher
//! writes one bridge file per process into the run directory (`hardware/bridge-<name>.toml`,
//! [`skein_deploy::hardware_mission::HardwarePlan`]),
//! numbering the radios in the order of this file (`id`: their telemetry keys), and each
//! is checked by the bridge's own parser before anything starts. What only the hardware file
//! can know is checked here: every agent of the scenario has exactly one vehicle and no
//! other agent does, bodies and streaming ids are distinct and are the names the sensing
//! service looks for, no link is given twice, and one Crazyradio dongle is opened by one
//! process only.
//!
//! `source = "external"` starts no mocap bridge: whatever publishes the `MocapFrame`s (a
//! bridge Skein does not have, a test) logs in as `mocap` with `secrets/mocap.json5`.

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use skein_config::scenario::SensingSource;
use skein_config::Scenario;
use skein_crazyflie::config::{BridgeConfig, Broadcast, LinkUri};
use skein_deploy::hardware_mission::{BridgeFile, HardwarePlan, MocapBridge};
use skein_mocap::map::UpAxis;

/// Where the mocap frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum MocapSource {
    /// OptiTrack Motive through `skein-natnet`.
    NatNet {
        server: SocketAddrV4,
        up: UpAxis,
        interface: Ipv4Addr,
        /// `--body ID=NAME`: Motive's streaming id of each agent's body.
        bodies: Vec<(i32, String)>,
    },
    /// Qualisys QTM through `skein-qtm`.
    Qtm { server: SocketAddr, up: UpAxis },
    /// Someone else publishes the frames, with the `mocap` login.
    External,
}

impl MocapSource {
    /// The mocap bridge's program and arguments (before the bus options), if the launcher
    /// starts one.
    pub fn command(&self) -> Option<(&'static str, Vec<String>)> {
        let axis = |up: &UpAxis| match up {
            UpAxis::Y => "y".to_owned(),
            UpAxis::Z => "z".to_owned(),
        };
        match self {
            MocapSource::NatNet {
                server,
                up,
                interface,
                bodies,
            } => {
                let mut args = vec![
                    "--server".to_owned(),
                    server.to_string(),
                    "--up-axis".to_owned(),
                    axis(up),
                    "--interface".to_owned(),
                    interface.to_string(),
                ];
                for (id, name) in bodies {
                    args.push("--body".into());
                    args.push(format!("{id}={name}"));
                }
                Some(("skein-natnet", args))
            }
            MocapSource::Qtm { server, up } => Some((
                "skein-qtm",
                vec![
                    "--server".to_owned(),
                    server.to_string(),
                    "--up-axis".to_owned(),
                    axis(up),
                ],
            )),
            MocapSource::External => None,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            MocapSource::NatNet { .. } => "natnet",
            MocapSource::Qtm { .. } => "qtm",
            MocapSource::External => "external",
        }
    }
}

/// One `skein-crazyflie` process: its name (for its log and file), its bridge file as
/// written, and that file as the bridge will read it.
#[derive(Debug, Clone)]
pub struct BridgeProcess {
    pub name: String,
    pub file: String,
    pub config: BridgeConfig,
}

impl BridgeProcess {
    pub fn agents(&self) -> Vec<u32> {
        self.config
            .radios
            .iter()
            .flat_map(|r| r.vehicles.iter().map(|v| v.spec.agent))
            .collect()
    }
}

/// A checked hardware file, for one scenario.
#[derive(Debug, Clone)]
pub struct Hardware {
    pub path: PathBuf,
    pub mocap: MocapSource,
    pub bridges: Vec<BridgeProcess>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct HardwareError(pub String);

impl std::fmt::Display for HardwareError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for HardwareError {}

fn err<T>(msg: impl Into<String>) -> Result<T, HardwareError> {
    Err(HardwareError(msg.into()))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    mocap: Option<RawMocap>,
    #[serde(default)]
    bridge: toml::Table,
    #[serde(default)]
    radio: Vec<RawRadio>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMocap {
    source: String,
    server: Option<String>,
    up_axis: Option<String>,
    interface: Option<String>,
}

/// A `[[radio]]`: what the launcher reads, and the rest for the bridge's own parser
/// (which refuses what it does not know).
#[derive(Deserialize)]
struct RawRadio {
    process: Option<String>,
    #[serde(default)]
    vehicle: Vec<RawVehicle>,
    #[serde(flatten)]
    rest: toml::Table,
}

#[derive(Deserialize)]
struct RawVehicle {
    agent: u32,
    uri: String,
    body: Option<String>,
    mocap_id: Option<i32>,
    #[serde(flatten)]
    rest: toml::Table,
}

/// A process name is part of a file and a log name.
fn check_process_name(name: &str) -> Result<(), HardwareError> {
    let ok = !name.is_empty()
        && name.len() <= 32
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        err(format!(
            "process {name:?}: 1-32 letters, digits, '-' or '_' (it names the bridge's log)"
        ))
    }
}

fn up_axis(s: Option<&str>, default: UpAxis) -> Result<UpAxis, HardwareError> {
    match s {
        None => Ok(default),
        Some("y") => Ok(UpAxis::Y),
        Some("z") => Ok(UpAxis::Z),
        Some(o) => err(format!("[mocap] up_axis = {o:?}: expected \"y\" or \"z\"")),
    }
}

fn mocap_source(m: RawMocap, any_mocap_id: bool) -> Result<MocapSource, HardwareError> {
    let server = |what: &str| {
        m.server.clone().ok_or_else(|| {
            HardwareError(format!(
                "[mocap] source = \"{what}\" needs `server` (the mocap PC, IPv4[:PORT])"
            ))
        })
    };
    let source = match m.source.as_str() {
        "natnet" => {
            let s = server("natnet")?;
            let server = skein_mocap::node::parse_server(&s)
                .map_err(|e| HardwareError(format!("[mocap] server: {e}")))?;
            let interface = match &m.interface {
                None => Ipv4Addr::UNSPECIFIED,
                Some(i) => i.parse().map_err(|_| {
                    HardwareError(format!("[mocap] interface = {i:?}: expected an IPv4 address"))
                })?,
            };
            MocapSource::NatNet {
                server,
                up: up_axis(m.up_axis.as_deref(), UpAxis::Y)?,
                interface,
                bodies: Vec::new(),
            }
        }
        "qtm" => {
            let s = server("qtm")?;
            let server = skein_mocap::qtm::node::parse_server(&s)
                .map_err(|e| HardwareError(format!("[mocap] server: {e}")))?;
            MocapSource::Qtm {
                server,
                up: up_axis(m.up_axis.as_deref(), UpAxis::Z)?,
            }
        }
        "external" => MocapSource::External,
        o => {
            return err(format!(
                "[mocap] source = {o:?}: expected \"natnet\", \"qtm\" or \"external\""
            ))
        }
    };
    if !matches!(source, MocapSource::NatNet { .. }) {
        if m.interface.is_some() {
            return err("[mocap] interface is for source = \"natnet\"");
        }
        if any_mocap_id {
            return err("mocap_id (Motive's streaming id) is for source = \"natnet\"");
        }
    }
    if matches!(source, MocapSource::External) && (m.server.is_some() || m.up_axis.is_some()) {
        return err("[mocap] source = \"external\" starts no mocap bridge: no server or up_axis");
    }
    Ok(source)
}

/// The Crazyradio dongles a bridge file opens (vehicles' links and broadcasts).
fn dongles(c: &BridgeConfig) -> Vec<usize> {
    let mut out = Vec::new();
    for r in &c.radios {
        if let Broadcast::Radio { nth, .. } = r.broadcast {
            out.push(nth);
        }
        for v in &r.vehicles {
            if let LinkUri::Radio { nth, .. } = v.uri {
                out.push(nth);
            }
        }
    }
    out
}

/// The same link, however it is spelled.
fn same_link(a: &LinkUri, b: &LinkUri) -> bool {
    match (a, b) {
        (
            LinkUri::Radio {
                nth: n1,
                channel: c1,
                address: a1,
                ..
            },
            LinkUri::Radio {
                nth: n2,
                channel: c2,
                address: a2,
                ..
            },
        ) => (n1, c1, a1) == (n2, c2, a2),
        _ => a == b,
    }
}

impl Hardware {
    pub fn load(path: &Path, scenario: &Scenario) -> Result<Hardware, HardwareError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| HardwareError(format!("hardware file {}: {e}", path.display())))?;
        Hardware::parse(&text, scenario)
            .map(|mut h| {
                h.path = path.to_owned();
                h
            })
            .map_err(|e| HardwareError(format!("hardware file {}: {e}", path.display())))
    }

    pub fn parse(text: &str, scenario: &Scenario) -> Result<Hardware, HardwareError> {
        let raw: RawFile =
            toml::from_str(text).map_err(|e| HardwareError(e.to_string().trim().to_owned()))?;
        let n = scenario.formation.n();
        if scenario.sensing.source != SensingSource::Vicon {
            return err(
                "the scenario must sense through the mocap ([sensing] source = \"vicon\"): on hardware, \
                 skein-sensing turns the mocap frames into the agents' measurements",
            );
        }
        let any_mocap_id = raw
            .radio
            .iter()
            .flat_map(|r| &r.vehicle)
            .any(|v| v.mocap_id.is_some());
        let Some(m) = raw.mocap else {
            return err("no [mocap]: name the mocap source (source = \"natnet\", \"qtm\" or \"external\")");
        };
        let mut mocap = mocap_source(m, any_mocap_id)?;
        if raw.bridge.contains_key("radio") {
            return err("[[radio]] goes at the top level of the hardware file, not under [bridge]");
        }
        if raw.radio.is_empty() {
            return err("no [[radio]]: nothing to fly");
        }

        // Agents, bodies, streaming ids and links, across the whole file.
        let mut radio_of: BTreeMap<u32, usize> = BTreeMap::new();
        let mut body_of: BTreeMap<String, u32> = BTreeMap::new();
        let mut id_of: BTreeMap<i32, u32> = BTreeMap::new();
        let mut links: Vec<(u32, LinkUri)> = Vec::new();
        let mut streaming = Vec::new();
        for (r, radio) in raw.radio.iter().enumerate() {
            if radio.rest.contains_key("id") {
                return err(format!(
                    "radio {r}: no `id` here: the launcher numbers the radios in the order of this file"
                ));
            }
            for v in &radio.vehicle {
                let a = v.agent;
                if a as usize >= n {
                    return err(format!(
                        "radio {r}: agent {a} is not in the scenario (its {n} agents are 0-{})",
                        n - 1
                    ));
                }
                if let Some(other) = radio_of.insert(a, r) {
                    return err(format!("agent {a} has two vehicles (radios {other} and {r})"));
                }
                let expected = scenario.mocap.body_name(a);
                let body = v.body.clone().unwrap_or_else(|| expected.clone());
                if let Some(other) = body_of.insert(body.clone(), a) {
                    return err(format!("body {body:?} is given to agents {other} and {a}"));
                }
                if body != expected {
                    return err(format!(
                        "agent {a}: body {body:?}, but the scenario's sensing knows agent {a} as \
                         {expected:?} ([mocap] body_prefix and first_body): name the rigid body so"
                    ));
                }
                if let Some(id) = v.mocap_id {
                    if let Some(other) = id_of.insert(id, a) {
                        return err(format!("mocap_id {id} is given to agents {other} and {a}"));
                    }
                    streaming.push((id, body.clone()));
                }
                let uri = skein_crazyflie::config::parse_uri(&v.uri)
                    .map_err(|e| HardwareError(format!("radio {r}, agent {a}: {e}")))?;
                if let Some((other, _)) = links.iter().find(|(_, l)| same_link(l, &uri)) {
                    return err(format!("agents {other} and {a} have the same link {}", v.uri));
                }
                links.push((a, uri));
            }
        }
        if let Some(a) = (0..n as u32).find(|a| !radio_of.contains_key(a)) {
            return err(format!(
                "agent {a} has no vehicle: every agent of the scenario needs a [[radio.vehicle]]"
            ));
        }
        if let MocapSource::NatNet { bodies, .. } = &mut mocap {
            *bodies = streaming;
        }

        // Radios into processes, in the order their names first appear.
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        for (r, radio) in raw.radio.iter().enumerate() {
            let name = match &radio.process {
                Some(p) => {
                    check_process_name(p).map_err(|e| HardwareError(format!("radio {r}: {e}")))?;
                    p.clone()
                }
                None => format!("radio-{r}"),
            };
            match groups.iter_mut().find(|(g, _)| *g == name) {
                Some((_, rs)) => rs.push(r),
                None => groups.push((name, vec![r])),
            }
        }
        let mut bridges = Vec::new();
        let mut dongle_of: BTreeMap<usize, String> = BTreeMap::new();
        for (name, rs) in groups {
            let mut file = raw.bridge.clone();
            let radios: Vec<toml::Value> = rs
                .iter()
                .map(|&r| {
                    let radio = &raw.radio[r];
                    let mut t = radio.rest.clone();
                    t.insert("id".into(), toml::Value::Integer(r as i64));
                    let vehicles = radio
                        .vehicle
                        .iter()
                        .map(|v| {
                            let mut vt = v.rest.clone();
                            vt.insert("agent".into(), toml::Value::Integer(v.agent.into()));
                            vt.insert("uri".into(), toml::Value::String(v.uri.clone()));
                            vt.insert(
                                "body".into(),
                                toml::Value::String(scenario.mocap.body_name(v.agent)),
                            );
                            toml::Value::Table(vt)
                        })
                        .collect();
                    t.insert("vehicle".into(), toml::Value::Array(vehicles));
                    toml::Value::Table(t)
                })
                .collect();
            file.insert("radio".into(), toml::Value::Array(radios));
            let text =
                toml::to_string(&file).map_err(|e| HardwareError(format!("bridge process {name:?}: {e}")))?;
            let which = rs.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", ");
            let in_process = |e: &dyn std::fmt::Display| {
                HardwareError(format!(
                    "bridge process {name:?} (radio(s) {which} of this file, numbered from 0 in it): {e}"
                ))
            };
            let config = BridgeConfig::parse(&text).map_err(|e| in_process(&e))?;
            skein_crazyflie::node::BridgeNode::cores(&config).map_err(|e| in_process(&format!("{e:#}")))?;
            for d in dongles(&config) {
                if let Some(other) = dongle_of.insert(d, name.clone()) {
                    if other != name {
                        return err(format!(
                            "Crazyradio {d} is used by bridge processes {other:?} and {name:?}: \
                             one process owns a dongle (give their radios the same `process`)"
                        ));
                    }
                }
            }
            bridges.push(BridgeProcess {
                name,
                file: text,
                config,
            });
        }
        Ok(Hardware {
            path: PathBuf::new(),
            mocap,
            bridges,
        })
    }

    /// What the launcher starts for this file.
    pub fn plan(&self) -> HardwarePlan {
        HardwarePlan {
            file: self.path.clone(),
            mocap_source: self.mocap.name().to_owned(),
            mocap: self.mocap.command().map(|(program, args)| MocapBridge {
                program: program.to_owned(),
                args,
            }),
            bridges: self
                .bridges
                .iter()
                .map(|b| BridgeFile {
                    name: b.name.clone(),
                    text: b.file.clone(),
                    agents: b.agents(),
                })
                .collect(),
        }
    }

    /// Every vehicle's agent, over all bridges.
    #[cfg(test)]
    pub fn agents(&self) -> Vec<u32> {
        let mut a: Vec<u32> = self.bridges.iter().flat_map(|b| b.agents()).collect();
        a.sort_unstable();
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The example scenarios: five agents sensed through the mocap ("vicon":
    /// crazyflies.toml), or by the world ("direct": demo.toml).
    fn scenario(source: &str) -> Scenario {
        let file = match source {
            "vicon" => "crazyflies.toml",
            _ => "demo.toml",
        };
        let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/pyramid");
        Scenario::load(&ex.join(file)).unwrap()
    }

    fn vehicle(agent: u32, port: u16) -> String {
        format!(
            "[[radio.vehicle]]\nagent = {agent}\nuri = 'udp://127.0.0.1:{port}'\npose_id = {}\n",
            agent + 1
        )
    }

    /// Two radios, each its own process (the default), on UDP like the fake firmware.
    fn two_radios() -> String {
        let mut t = "[mocap]\nsource = 'natnet'\nserver = '127.0.0.1:1511'\n\
                     [bridge]\nrate_hz = 50.0\n[bridge.safety]\nmocap_timeout_s = 0.5\n"
            .to_owned();
        t += "[[radio]]\nbroadcast = 'udp://127.0.0.1:2000'\n";
        for a in 0..3 {
            t += &vehicle(a, 1000 + a as u16);
        }
        t += "[[radio]]\nbroadcast = 'udp://127.0.0.1:2001'\n";
        for a in 3..5 {
            t += &vehicle(a, 1000 + a as u16);
        }
        t
    }

    #[test]
    fn one_bridge_file_per_radio_with_the_envelope_ids_and_the_scenarios_bodies() {
        let s = scenario("vicon");
        let h = Hardware::parse(&two_radios(), &s).unwrap();
        assert_eq!(h.bridges.len(), 2);
        assert_eq!(h.bridges[0].name, "radio-0");
        assert_eq!(h.bridges[1].name, "radio-1");
        assert_eq!(h.bridges[0].agents(), vec![0, 1, 2]);
        assert_eq!(h.bridges[1].agents(), vec![3, 4]);
        let c1 = &h.bridges[1].config;
        assert_eq!(c1.radios[0].id, 1, "numbered in the hardware file's order");
        assert_eq!(c1.limits.mocap_timeout_s, 0.5, "[bridge] reaches every process");
        assert_eq!(c1.rate_hz, 50.0);
        assert_eq!(c1.radios[0].vehicles[1].spec.body, "cf5");
        assert_eq!(c1.radios[0].vehicles[1].spec.pose_id, 5);
        // The file written is the one the bridge reads.
        assert_eq!(BridgeConfig::parse(&h.bridges[1].file).unwrap(), *c1);
        assert_eq!(h.agents(), vec![0, 1, 2, 3, 4]);
        let (prog, args) = h.mocap.command().unwrap();
        assert_eq!(prog, "skein-natnet");
        assert_eq!(
            args,
            [
                "--server",
                "127.0.0.1:1511",
                "--up-axis",
                "y",
                "--interface",
                "0.0.0.0"
            ]
        );
    }

    #[test]
    fn radios_with_one_process_name_share_a_bridge_and_streaming_ids_become_body_flags() {
        let s = scenario("vicon");
        let text = two_radios()
            .replace("[[radio]]\n", "[[radio]]\nprocess = 'lab'\n")
            .replace("agent = 4\n", "agent = 4\nmocap_id = 12\n");
        let h = Hardware::parse(&text, &s).unwrap();
        assert_eq!(h.bridges.len(), 1);
        assert_eq!(h.bridges[0].name, "lab");
        let ids: Vec<u32> = h.bridges[0].config.radios.iter().map(|r| r.id).collect();
        assert_eq!(ids, vec![0, 1]);
        let (_, args) = h.mocap.command().unwrap();
        assert!(
            args.ends_with(&["--body".to_owned(), "12=cf5".to_owned()]),
            "{args:?}"
        );
    }

    #[test]
    fn qtm_and_external_sources() {
        let s = scenario("vicon");
        let qtm = two_radios().replace(
            "source = 'natnet'\nserver = '127.0.0.1:1511'",
            "source = 'qtm'\nserver = '10.0.0.2'",
        );
        let h = Hardware::parse(&qtm, &s).unwrap();
        assert_eq!(
            h.mocap.command().unwrap(),
            (
                "skein-qtm",
                vec![
                    "--server".to_owned(),
                    "10.0.0.2:22223".to_owned(),
                    "--up-axis".to_owned(),
                    "z".to_owned()
                ]
            )
        );
        let ext = two_radios().replace(
            "source = 'natnet'\nserver = '127.0.0.1:1511'",
            "source = 'external'",
        );
        assert_eq!(Hardware::parse(&ext, &s).unwrap().mocap, MocapSource::External);
    }

    #[test]
    fn mistakes_are_clear_errors_never_panics() {
        let s = scenario("vicon");
        let good = two_radios();
        let cases: Vec<(String, &str)> = vec![
            (String::new(), "no [mocap]"),
            ("this is not toml".into(), "expected"),
            (
                good.replace("agent = 4\n", "agent = 7\n"),
                "agent 7 is not in the scenario",
            ),
            (
                good.replace("agent = 4\n", "agent = 3\n"),
                "agent 3 has two vehicles",
            ),
            (
                good.replace(
                    "[[radio.vehicle]]\nagent = 4\nuri = 'udp://127.0.0.1:1004'\npose_id = 5\n",
                    "",
                ),
                "agent 4 has no vehicle",
            ),
            (
                good.replace("agent = 3\n", "agent = 3\nbody = 'cf2'\n"),
                "body \"cf2\" is given to agents 1 and 3",
            ),
            (
                good.replace("agent = 3\n", "agent = 3\nbody = 'drone'\n"),
                "knows agent 3 as \"cf4\"",
            ),
            (
                good.replace("agent = 3\n", "agent = 3\nmocap_id = 1\n")
                    .replace("agent = 4\n", "agent = 4\nmocap_id = 1\n"),
                "mocap_id 1 is given to agents 3 and 4",
            ),
            (good.replace("1004", "1003"), "agents 3 and 4 have the same link"),
            (
                good.replace("source = 'natnet'", "source = 'vicon'"),
                "expected \"natnet\"",
            ),
            (good.replace("server = '127.0.0.1:1511'\n", ""), "needs `server`"),
            (good.replace("127.0.0.1:1511", "motive.local"), "[mocap] server"),
            (
                good.replace("[bridge]\nrate_hz = 50.0", "[bridge]\nrate_hz = 1.0"),
                "rate_hz",
            ),
            (good.replace("mocap_timeout_s", "bogus"), "unknown field"),
            (good.replace("[[radio]]\n", "[[radio]]\nid = 3\n"), "no `id` here"),
            (
                good.replace("[[radio]]\n", "[[radio]]\nprocess = 'a b'\n"),
                "process \"a b\"",
            ),
            (
                good.replace("pose_id = 5", "pose_id = 4"),
                "bridge process \"radio-1\"",
            ),
            (
                good.replace("udp://127.0.0.1:1004", "tcp://x"),
                "expected a radio://",
            ),
            (good.replace("agent = 0\n", "agent = -1\n"), "agent"),
            (good.replace("[mocap]\n", "[mocap]\nup_axis = 'x'\n"), "up_axis"),
            (good.replace("[mocap]\n", "[mocap]\nbogus = 1\n"), "unknown field"),
        ];
        for (text, needle) in cases {
            match Hardware::parse(&text, &s) {
                Err(e) => assert!(e.to_string().contains(needle), "{text:?}: {e}"),
                Ok(_) => panic!("{text:?} was accepted"),
            }
        }
        let direct = scenario("direct");
        let e = Hardware::parse(&good, &direct).unwrap_err().to_string();
        assert!(e.contains("source = \"vicon\""), "{e}");
    }

    #[test]
    fn the_example_hardware_file_fits_the_example_scenario() {
        let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/pyramid");
        let s = Scenario::load(&ex.join("crazyflies.toml")).unwrap();
        let h = Hardware::load(&ex.join("hardware.toml"), &s).unwrap();
        assert_eq!(h.bridges.len(), 2, "one process per Crazyradio");
        assert_eq!(h.agents(), vec![0, 1, 2, 3, 4]);
        assert_eq!(h.bridges[0].config.flight.takeoff_height, 0.5);
        assert_eq!(
            h.bridges[1].config.radios[0].broadcast,
            Broadcast::Radio { nth: 1, channel: 90 }
        );
        let MocapSource::NatNet { bodies, server, .. } = &h.mocap else {
            panic!("{:?}", h.mocap)
        };
        assert_eq!(server.to_string(), "192.168.1.10:1510");
        let want: Vec<(i32, String)> = (1..=5).map(|i| (i, format!("cf{i}"))).collect();
        assert_eq!(*bodies, want);
    }

    #[test]
    fn one_crazyradio_belongs_to_one_process() {
        let s = scenario("vicon");
        let mut t = "[mocap]\nsource = 'external'\n".to_owned();
        for a in 0..5u32 {
            t += &format!(
                "[[radio]]\n{}[[radio.vehicle]]\nagent = {a}\nuri = 'radio://0/{}/2M/E7E7E7E7E{}'\n",
                if a == 4 {
                    "process = 'other'\n"
                } else {
                    "process = 'main'\n"
                },
                80 + a,
                a + 1
            );
        }
        let e = Hardware::parse(&t, &s).unwrap_err().to_string();
        assert!(
            e.contains("Crazyradio 0 is used by bridge processes \"main\" and \"other\""),
            "{e}"
        );
        let ok = t.replace("process = 'other'", "process = 'main'");
        let h = Hardware::parse(&ok, &s).unwrap();
        assert_eq!(h.bridges.len(), 1);
        assert_eq!(h.bridges[0].config.radios.len(), 5);
    }
}
