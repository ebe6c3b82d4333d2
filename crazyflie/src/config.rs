//! The bridge's configuration file (TOML): which radios, which vehicles on each, which
//! agent commands each vehicle and which mocap body it is, the rate and the safety
//! envelope. Parsed and checked here, without I/O, so every mistake is a clear error before
//! anything flies.
//!
//! ```toml
//! rate_hz = 50.0                      # setpoints per vehicle per second
//! [flight]                            # optional: take-off and landing
//! takeoff_height = 0.7
//! [safety]                            # optional: the envelope (crate::safety::Limits)
//! fence_min = [-1.5, -2.0, -0.05]
//! fence_max = [1.5, 2.0, 1.45]
//! swarm_land = true                   # one vehicle grounded by its envelope lands them all
//! [preflight]                         # optional: crate::preflight::PreflightLimits
//! required = true                     # no take-off before every check passes
//! mocap_rate_hz = [80.0, 120.0]
//!
//! [[radio]]                           # one Crazyradio (or one CrazySim host)
//! id = 0                              # optional: its number on the bus (default: its place here)
//! broadcast = "radio://0/80"          # optional; see below
//! [[radio.vehicle]]
//! agent = 0
//! uri = "radio://0/80/2M/E7E7E7E7E1"
//! body = "cf1"                        # optional: cf<agent + 1>
//! pose_id = 0xE1                      # optional for radio URIs: the address's last byte
//! ```
//!
//! `uri` is a `crazyflie-link` URI (`radio://...`, `usb://...`) or `udp://HOST:PORT` (a
//! CrazySim vehicle or Skein's fake firmware: one datagram is a CRTP header byte and its
//! data). `broadcast` is where the radio's packed-pose and e-stop broadcasts go:
//! `radio://N/CHANNEL` (sent without acknowledgement to the broadcast address), or one or
//! more `udp://` addresses. Left out, radio vehicles broadcast on their own radio and
//! channel, and UDP vehicles get each broadcast on their own address (CrazySim has no
//! broadcast).

use std::net::SocketAddr;

use serde::Deserialize;

use crate::core::{Flight, VehicleSpec};
use crate::preflight::PreflightLimits;
use crate::safety::Limits;

/// A link address the bridge can open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkUri {
    /// A Crazyradio link: dongle index, channel, the whole URI for `crazyflie-link`.
    Radio {
        nth: usize,
        channel: u8,
        address: [u8; 5],
        uri: String,
    },
    /// USB (or anything else `crazyflie-link` opens) that has no broadcast.
    Other(String),
    Udp(SocketAddr),
}

/// Where a radio's broadcasts go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Broadcast {
    Radio { nth: usize, channel: u8 },
    Udp(Vec<SocketAddr>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    pub spec: VehicleSpec,
    pub uri: LinkUri,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RadioConfig {
    /// The radio's number on the bus (`radio/<id>/telemetry`): `id = N` in the file, else
    /// its place among the file's radios. Several bridge processes on one swarm (`skein up
    /// --hardware` writes one file per process) give their radios distinct ids.
    pub id: u32,
    pub vehicles: Vec<VehicleConfig>,
    pub broadcast: Broadcast,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub rate_hz: f64,
    /// `pm.vbat` log period (ms, 10..=2550).
    pub battery_period_ms: u64,
    pub flight: Flight,
    pub limits: Limits,
    /// The checks before take-off (`[preflight]`; required unless `required = false`).
    pub preflight: PreflightLimits,
    /// `[safety] swarm_land` (default true): once a vehicle that took off leaves formation
    /// flight for a reason of its own, land every vehicle of every radio of this process.
    pub swarm_land: bool,
    pub radios: Vec<RadioConfig>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

fn err<T>(msg: impl Into<String>) -> Result<T, ConfigError> {
    Err(ConfigError(msg.into()))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(default = "d_rate")]
    rate_hz: f64,
    #[serde(default = "d_battery")]
    battery_period_ms: u64,
    #[serde(default)]
    flight: RawFlight,
    #[serde(default)]
    safety: RawSafety,
    #[serde(default)]
    preflight: RawPreflight,
    #[serde(default)]
    radio: Vec<RawRadio>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPreflight {
    required: Option<bool>,
    mocap_rate_hz: Option<[f64; 2]>,
    window_s: Option<f64>,
    mocap_max_age_s: Option<f64>,
    latency_warn_ms: Option<f64>,
    latency_max_ms: Option<f64>,
    link_quality_warn: Option<f64>,
    link_quality_min: Option<f64>,
    battery_margin_v: Option<f64>,
    stats_max_age_s: Option<f64>,
}

fn d_rate() -> f64 {
    50.0
}
fn d_battery() -> u64 {
    500
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawFlight {
    takeoff_height: Option<f64>,
    takeoff_duration_s: Option<f64>,
    takeoff_tolerance_m: Option<f64>,
    takeoff_timeout_s: Option<f64>,
    land_speed: Option<f64>,
    airborne_z: Option<f64>,
    hold_goto_s: Option<f64>,
    auto_takeoff: Option<bool>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSafety {
    fence_min: Option<[f64; 3]>,
    fence_max: Option<[f64; 3]>,
    mocap_timeout_s: Option<f64>,
    mocap_estop_after_s: Option<f64>,
    battery_warning_v: Option<f64>,
    battery_critical_v: Option<f64>,
    battery_debounce_s: Option<f64>,
    hold_after_s: Option<f64>,
    land_after_s: Option<f64>,
    swarm_land: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRadio {
    id: Option<u32>,
    broadcast: Option<RawBroadcast>,
    #[serde(default)]
    vehicle: Vec<RawVehicle>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawBroadcast {
    One(String),
    Many(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    agent: u32,
    uri: String,
    body: Option<String>,
    pose_id: Option<u8>,
}

/// Parse a link URI.
pub fn parse_uri(uri: &str) -> Result<LinkUri, ConfigError> {
    if let Some(rest) = uri.strip_prefix("udp://") {
        return rest
            .parse::<SocketAddr>()
            .map(LinkUri::Udp)
            .or_else(|_| err(format!("{uri:?}: expected udp://IP:PORT")));
    }
    if let Some(rest) = uri.strip_prefix("radio://") {
        let path = rest.split('?').next().unwrap_or("");
        let parts: Vec<&str> = path.split('/').collect();
        let bad = || {
            err(format!(
                "{uri:?}: expected radio://N/CHANNEL/RATE/ADDRESS (address: 10 hex digits)"
            ))
        };
        if parts.len() != 4 {
            return bad();
        }
        let (Ok(nth), Ok(channel)) = (parts[0].parse::<usize>(), parts[1].parse::<u8>()) else {
            return bad();
        };
        if channel > 125 || !["250K", "1M", "2M"].contains(&parts[2]) {
            return bad();
        }
        let a = parts[3];
        if a.len() != 10 || !a.bytes().all(|b| b.is_ascii_hexdigit()) {
            return bad();
        }
        let mut address = [0u8; 5];
        for (k, byte) in address.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&a[2 * k..2 * k + 2], 16).expect("checked hex digits");
        }
        return Ok(LinkUri::Radio {
            nth,
            channel,
            address,
            uri: uri.to_owned(),
        });
    }
    if uri.starts_with("usb://") {
        return Ok(LinkUri::Other(uri.to_owned()));
    }
    err(format!("{uri:?}: expected a radio://, usb:// or udp:// URI"))
}

fn parse_broadcast(s: &str) -> Result<Broadcast, ConfigError> {
    if let Some(rest) = s.strip_prefix("radio://") {
        let parts: Vec<&str> = rest.split('/').collect();
        if let [n, ch] = parts[..] {
            if let (Ok(nth), Ok(channel)) = (n.parse(), ch.parse::<u8>()) {
                if channel <= 125 {
                    return Ok(Broadcast::Radio { nth, channel });
                }
            }
        }
        return err(format!("broadcast {s:?}: expected radio://N/CHANNEL"));
    }
    match parse_uri(s)? {
        LinkUri::Udp(a) => Ok(Broadcast::Udp(vec![a])),
        _ => err(format!(
            "broadcast {s:?}: expected radio://N/CHANNEL or udp://IP:PORT"
        )),
    }
}

impl BridgeConfig {
    pub fn load(path: &std::path::Path) -> Result<BridgeConfig, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError(format!("{}: {e}", path.display())))?;
        BridgeConfig::parse(&text).map_err(|e| ConfigError(format!("{}: {e}", path.display())))
    }

    pub fn parse(text: &str) -> Result<BridgeConfig, ConfigError> {
        let raw: Raw = toml::from_str(text).map_err(|e| ConfigError(e.to_string()))?;
        if !(raw.rate_hz.is_finite() && (10.0..=500.0).contains(&raw.rate_hz)) {
            return err(format!(
                "rate_hz = {}: must be 10..=500 (the firmware levels out after 0.5 s without a setpoint)",
                raw.rate_hz
            ));
        }
        if !(10..=2550).contains(&raw.battery_period_ms) {
            return err("battery_period_ms must be 10..=2550 (the firmware's log periods)");
        }
        let d = Flight::default();
        let f = raw.flight;
        let flight = Flight {
            takeoff_height: f.takeoff_height.unwrap_or(d.takeoff_height),
            takeoff_duration_s: f.takeoff_duration_s.unwrap_or(d.takeoff_duration_s),
            takeoff_tolerance_m: f.takeoff_tolerance_m.unwrap_or(d.takeoff_tolerance_m),
            takeoff_timeout_s: f.takeoff_timeout_s.unwrap_or(d.takeoff_timeout_s),
            land_speed: f.land_speed.unwrap_or(d.land_speed),
            airborne_z: f.airborne_z.unwrap_or(d.airborne_z),
            hold_goto_s: f.hold_goto_s.unwrap_or(d.hold_goto_s),
            auto_takeoff: f.auto_takeoff.unwrap_or(d.auto_takeoff),
        };
        let d = Limits::default();
        let s = raw.safety;
        let swarm_land = s.swarm_land.unwrap_or(true);
        let limits = Limits {
            fence_min: s.fence_min.unwrap_or(d.fence_min),
            fence_max: s.fence_max.unwrap_or(d.fence_max),
            mocap_timeout_s: s.mocap_timeout_s.unwrap_or(d.mocap_timeout_s),
            mocap_estop_after_s: s.mocap_estop_after_s.unwrap_or(d.mocap_estop_after_s),
            battery_warning_v: s.battery_warning_v.unwrap_or(d.battery_warning_v),
            battery_critical_v: s.battery_critical_v.unwrap_or(d.battery_critical_v),
            battery_debounce_s: s.battery_debounce_s.unwrap_or(d.battery_debounce_s),
            hold_after_s: s.hold_after_s.unwrap_or(d.hold_after_s),
            land_after_s: s.land_after_s.unwrap_or(d.land_after_s),
        };
        limits
            .check()
            .map_err(|e| ConfigError(format!("[safety]: {e}")))?;
        let d = PreflightLimits::default();
        let p = raw.preflight;
        let preflight = PreflightLimits {
            required: p.required.unwrap_or(d.required),
            mocap_rate_hz: p.mocap_rate_hz.unwrap_or(d.mocap_rate_hz),
            window_s: p.window_s.unwrap_or(d.window_s),
            mocap_max_age_s: p.mocap_max_age_s.unwrap_or(d.mocap_max_age_s),
            latency_warn_ms: p.latency_warn_ms.unwrap_or(d.latency_warn_ms),
            latency_max_ms: p.latency_max_ms.unwrap_or(d.latency_max_ms),
            link_quality_warn: p.link_quality_warn.unwrap_or(d.link_quality_warn),
            link_quality_min: p.link_quality_min.unwrap_or(d.link_quality_min),
            battery_margin_v: p.battery_margin_v.unwrap_or(d.battery_margin_v),
            stats_max_age_s: p.stats_max_age_s.unwrap_or(d.stats_max_age_s),
        };
        preflight
            .check()
            .map_err(|e| ConfigError(format!("[preflight]: {e}")))?;
        if 1.0 / raw.rate_hz >= limits.hold_after_s {
            return err(
                "rate_hz is too low for the command watchdog: one tick must be shorter than hold_after_s",
            );
        }
        if flight.takeoff_height > limits.fence_max[2] {
            return err("flight.takeoff_height is above the geofence");
        }
        if raw.radio.is_empty() {
            return err("no [[radio]]: nothing to fly");
        }
        let mut radios = Vec::new();
        let mut agents = Vec::new();
        for (r, rr) in raw.radio.into_iter().enumerate() {
            if rr.vehicle.is_empty() {
                return err(format!("radio {r} has no [[radio.vehicle]]"));
            }
            let mut vehicles = Vec::new();
            for rv in rr.vehicle {
                if agents.contains(&rv.agent) {
                    return err(format!("agent {} is assigned twice", rv.agent));
                }
                agents.push(rv.agent);
                let uri = parse_uri(&rv.uri)
                    .map_err(|e| ConfigError(format!("radio {r}, agent {}: {e}", rv.agent)))?;
                let pose_id = match (&uri, rv.pose_id) {
                    (_, Some(id)) => id,
                    (LinkUri::Radio { address, .. }, None) => address[4],
                    _ => {
                        return err(format!(
                            "radio {r}, agent {}: pose_id is needed for a {} URI (the radio address gives it otherwise)",
                            rv.agent, rv.uri
                        ))
                    }
                };
                let body = rv.body.unwrap_or_else(|| format!("cf{}", rv.agent as u64 + 1));
                vehicles.push(VehicleConfig {
                    spec: VehicleSpec {
                        agent: rv.agent,
                        body,
                        pose_id,
                    },
                    uri,
                });
            }
            let broadcast = match rr.broadcast {
                Some(RawBroadcast::One(s)) => parse_broadcast(&s)?,
                Some(RawBroadcast::Many(list)) => {
                    let mut addrs = Vec::new();
                    for s in &list {
                        match parse_broadcast(s)? {
                            Broadcast::Udp(a) => addrs.extend(a),
                            _ => {
                                return err(format!(
                                    "radio {r}: a list of broadcasts must be udp:// addresses"
                                ))
                            }
                        }
                    }
                    Broadcast::Udp(addrs)
                }
                None => default_broadcast(r, &vehicles)?,
            };
            let id = rr.id.unwrap_or(r as u32);
            if let Some(other) = radios.iter().position(|o: &RadioConfig| o.id == id) {
                return err(format!("radios {other} and {r} both have id {id}"));
            }
            radios.push(RadioConfig {
                id,
                vehicles,
                broadcast,
            });
        }
        Ok(BridgeConfig {
            rate_hz: raw.rate_hz,
            battery_period_ms: raw.battery_period_ms,
            flight,
            limits,
            preflight,
            swarm_land,
            radios,
        })
    }
}

fn default_broadcast(r: usize, vehicles: &[VehicleConfig]) -> Result<Broadcast, ConfigError> {
    match &vehicles[0].uri {
        LinkUri::Radio { nth, channel, .. } => {
            let same = vehicles.iter().all(
                |v| matches!(v.uri, LinkUri::Radio { nth: n, channel: c, .. } if n == *nth && c == *channel),
            );
            if !same {
                return err(format!(
                    "radio {r}: its vehicles are on different radios or channels; give `broadcast` or split the radio"
                ));
            }
            Ok(Broadcast::Radio {
                nth: *nth,
                channel: *channel,
            })
        }
        LinkUri::Udp(_) => {
            let mut addrs = Vec::new();
            for v in vehicles {
                match v.uri {
                    LinkUri::Udp(a) => addrs.push(a),
                    _ => return err(format!("radio {r}: mixes udp:// with other links")),
                }
            }
            Ok(Broadcast::Udp(addrs))
        }
        LinkUri::Other(u) => err(format!(
            "radio {r}: {u} has no broadcast; give `broadcast = \"radio://N/CHANNEL\"`"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_RADIOS: &str = r#"
rate_hz = 50.0
[safety]
fence_min = [-2.0, -2.0, -0.05]
[[radio]]
[[radio.vehicle]]
agent = 0
uri = "radio://0/80/2M/E7E7E7E7E1"
[[radio.vehicle]]
agent = 1
uri = "radio://0/80/2M/E7E7E7E7E2"
body = "drone-b"
[[radio]]
broadcast = "udp://127.0.0.1:19849"
[[radio.vehicle]]
agent = 2
uri = "udp://127.0.0.1:19852"
pose_id = 3
"#;

    #[test]
    fn radios_vehicles_bodies_and_broadcasts() {
        let c = BridgeConfig::parse(TWO_RADIOS).unwrap();
        assert_eq!(c.radios.len(), 2);
        let r0 = &c.radios[0];
        assert_eq!(r0.broadcast, Broadcast::Radio { nth: 0, channel: 80 });
        assert_eq!(r0.vehicles[0].spec.pose_id, 0xE1, "the address's last byte");
        assert_eq!(r0.vehicles[0].spec.body, "cf1");
        assert_eq!(r0.vehicles[1].spec.body, "drone-b");
        assert!(matches!(&r0.vehicles[1].uri, LinkUri::Radio { address, .. } if address[0] == 0xE7));
        assert_eq!(
            c.radios[1].broadcast,
            Broadcast::Udp(vec!["127.0.0.1:19849".parse().unwrap()])
        );
        assert_eq!(c.radios[1].vehicles[0].spec.pose_id, 3);
        assert_eq!(
            (c.radios[0].id, c.radios[1].id),
            (0, 1),
            "ids default to the place"
        );
        assert_eq!(c.limits.fence_min, [-2.0, -2.0, -0.05]);
        assert_eq!(c.limits.fence_max, Limits::default().fence_max);
    }

    #[test]
    fn a_radio_id_names_its_telemetry() {
        let c = BridgeConfig::parse(
            "[[radio]]\nid = 7\n[[radio.vehicle]]\nagent=3\nuri='udp://127.0.0.1:19850'\npose_id=1\n",
        )
        .unwrap();
        assert_eq!(c.radios[0].id, 7);
    }

    #[test]
    fn crazysim_style_udp_vehicles_broadcast_to_every_vehicle_by_default() {
        let c = BridgeConfig::parse(
            "[[radio]]\n[[radio.vehicle]]\nagent=0\nuri='udp://127.0.0.1:19850'\npose_id=1\n\
             [[radio.vehicle]]\nagent=1\nuri='udp://127.0.0.1:19851'\npose_id=2\n",
        )
        .unwrap();
        assert_eq!(
            c.radios[0].broadcast,
            Broadcast::Udp(vec![
                "127.0.0.1:19850".parse().unwrap(),
                "127.0.0.1:19851".parse().unwrap()
            ])
        );
    }

    #[test]
    fn mistakes_are_clear_errors() {
        let v = "[[radio]]\n[[radio.vehicle]]\nagent=0\nuri='udp://127.0.0.1:1'\npose_id=1\n";
        for (text, needle) in [
            (String::new(), "no [[radio]]"),
            (format!("rate_hz = 1.0\n{v}"), "rate_hz"),
            (format!("[safety]\nhold_after_s = 0.6\n{v}"), "0.5 s"),
            (
                format!("{v}[[radio.vehicle]]\nagent=0\nuri='udp://127.0.0.1:2'\npose_id=2\n"),
                "assigned twice",
            ),
            (
                "[[radio]]\n[[radio.vehicle]]\nagent=0\nuri='udp://127.0.0.1:1'\n".into(),
                "pose_id is needed",
            ),
            (
                "[[radio]]\n[[radio.vehicle]]\nagent=0\nuri='radio://0/80/2M/E7E7'\n".into(),
                "10 hex digits",
            ),
            (
                "[[radio]]\n[[radio.vehicle]]\nagent=0\nuri='tcp://x'\n".into(),
                "expected a radio://",
            ),
            (
                format!("{v}[[radio.vehicle]]\nagent=1\nuri='udp://127.0.0.1:2'\npose_id=1\n"),
                "",
            ),
            (format!("bogus = 1\n{v}"), "unknown field"),
            (
                format!("[flight]\ntakeoff_height = 2.0\n{v}"),
                "above the geofence",
            ),
            (
                format!("[preflight]\nmocap_rate_hz = [120.0, 80.0]\n{v}"),
                "[preflight]: mocap_rate_hz",
            ),
            (format!("[preflight]\nbogus = 1\n{v}"), "unknown field"),
            (
                format!(
                    "{v}[[radio]]\nid = 0\n[[radio.vehicle]]\nagent=1\nuri='udp://127.0.0.1:2'\npose_id=2\n"
                ),
                "both have id 0",
            ),
        ] {
            match BridgeConfig::parse(&text) {
                Err(e) => assert!(e.to_string().contains(needle), "{text:?}: {e}"),
                Ok(_) if needle.is_empty() => {
                    // Duplicate pose ids on one radio are the core's to refuse.
                    let c = BridgeConfig::parse(&text).unwrap();
                    let specs = c.radios[0].vehicles.iter().map(|v| v.spec.clone()).collect();
                    assert!(crate::core::RadioCore::new(specs, c.limits, c.flight).is_err());
                }
                Ok(_) => panic!("{text:?} was accepted"),
            }
        }
    }
}
