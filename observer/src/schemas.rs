//! JSON Schemas of the decoded (JSON) channels, so Foxglove's Raw Messages and Plot panels
//! know the fields. Each describes exactly what `serde_json` writes for the protocol type
//! (the tests below check that field for field).

pub const VEC3: &str = r#"{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3}"#;

/// (schema name, JSON Schema text) for a decoded channel kind.
pub fn schema(kind: Kind) -> (&'static str, String) {
    match kind {
        Kind::WorldState => (
            "skein.WorldState",
            format!(
                r#"{{"type":"object","title":"Ground truth published by the world every step","properties":{{
"step":{{"type":"integer"}},"t_ns":{{"type":"integer","description":"mission time, ns"}},
"phase":{{"type":"string","enum":["Waiting","TakeOff","Formation","Landing","Done"]}},
"formation_error":{{"type":"number"}},
"vehicles":{{"type":"array","items":{{"type":"object","properties":{{
"id":{{"type":"integer"}},"pos":{VEC3},"vel":{VEC3},"yaw":{{"type":"number"}},
"flags":{{"type":"integer","description":"1 no command, 2 landed, 4 e-stop"}},
"cmd_flags":{{"type":"integer","description":"1 stale, 2 avoiding, 4 blocked"}}}}}}}},
"operator_seq":{{"type":"integer","description":"last operator command taken in"}},
"operator_refused":{{"type":"integer","description":"last operator command refused"}},
"maneuvers_started":{{"type":"integer"}},"maneuvers_done":{{"type":"integer"}},
"commanded":{{"type":"array","description":"the commanded formation, placed (maneuvers)","items":{VEC3}}}}}}}"#
            ),
        ),
        Kind::Sensing => (
            "skein.Sensing",
            format!(
                r#"{{"type":"object","title":"Relative positions of an agent's neighbours, in its own frame","properties":{{
"agent":{{"type":"integer"}},"seq":{{"type":"integer"}},"stamp_ns":{{"type":"integer"}},
"neighbors":{{"type":"array","items":{{"type":"object","properties":{{"id":{{"type":"integer"}},"rel":{VEC3}}}}}}},
"directive":{{"type":"object","description":"the operator's maneuver commands","properties":{{
"formation":{{"type":"integer"}},"scale":{{"type":"number"}},
"goal":{{"type":["array","null"],"items":{{"type":"number"}},"description":"leaders only: the goal point, relative, own frame"}},
"velocity":{VEC3}}}}}}}}}"#
            ),
        ),
        Kind::CmdVel => (
            "skein.CmdVel",
            format!(
                r#"{{"type":"object","title":"Velocity command, in the agent's own frame","properties":{{
"agent":{{"type":"integer"}},"seq":{{"type":"integer"}},"stamp_ns":{{"type":"integer"}},"vel":{VEC3},
"flags":{{"type":"integer","description":"1 stale, 2 avoiding, 4 blocked"}}}}}}"#
            ),
        ),
        Kind::Status => (
            "skein.AgentStatus",
            r#"{"type":"object","title":"An agent's health counters","properties":{
"agent":{"type":"integer"},"answered":{"type":"integer"},"dropped_malformed":{"type":"integer"},
"dropped_version":{"type":"integer"},"dropped_invalid":{"type":"integer"},"dropped_old":{"type":"integer"},
"repeats":{"type":"integer"},"stale_commands":{"type":"integer"},"avoiding":{"type":"integer"},
"blocked":{"type":"integer"},"blocked_for_s":{"type":"number"},"gridlocked":{"type":"boolean"}}}"#
                .to_owned(),
        ),
        Kind::Operator => (
            "skein.OperatorCmd",
            r#"{"type":"object","title":"Operator command to the whole swarm","properties":{
"seq":{"type":"integer"},"action":{"type":"string","enum":["Land","EmergencyStop"]}}}"#
                .to_owned(),
        ),
        Kind::Summary => ("skein.Summary", summary()),
        Kind::Mission => (
            "skein.Mission",
            format!(
                r#"{{"type":"object","title":"What the observer was told about the mission","properties":{{
"swarm":{{"type":"string"}},"scenario":{{"type":["string","null"]}},"formation":{{"type":["string","null"]}},
"points":{{"type":"array","items":{VEC3}}},"edges":{{"type":"array","items":{{"type":"array","items":{{"type":"integer"}}}}}},
"vehicle_radius_m":{{"type":"number"}},"collision_threshold_m":{{"type":"number"}},
"converged_threshold":{{"type":"number"}}}}}}"#
            ),
        ),
        Kind::MocapFrame => (
            "skein.MocapFrame",
            format!(
                r#"{{"type":"object","title":"One motion-capture frame (world frame, z up, metres)","properties":{{
"frame_number":{{"type":"integer"}},"timestamp_us":{{"type":"integer"}},"latency_us":{{"type":"integer"}},
"bodies":{{"type":"array","items":{{"type":"object","properties":{{"name":{{"type":"string"}},
"position":{VEC3},"quaternion":{{"type":"array","items":{{"type":"number"}},"minItems":4,"maxItems":4,"description":"x, y, z, w"}},
"occluded":{{"type":"boolean"}}}}}}}}}}}}"#
            ),
        ),
        Kind::SensingStatus => ("skein.SensingStatus", sensing_status()),
        Kind::SimTick => (
            "skein.SimTick",
            r#"{"type":"object","title":"Lock-step: the world asks the sensing service for a step's measurements","properties":{
"step":{"type":"integer"},"t_ns":{"type":"integer"},"frames_total":{"type":"integer"},
"resend":{"type":"array","items":{"type":"integer"}}}}"#
                .to_owned(),
        ),
        Kind::SensingTick => (
            "skein.SensingTick",
            format!(
                r#"{{"type":"object","title":"Lock-step: the sensing service has measured a step","properties":{{
"step":{{"type":"integer"}},"measured":{{"type":"array","items":{{"type":"integer"}}}},"status":{}}}}}"#,
                sensing_status()
            ),
        ),
        Kind::Alive => (
            "skein.Alive",
            r#"{"type":"object","title":"A liveliness token appeared or went away","properties":{
"key":{"type":"string"},"alive":{"type":"boolean"}}}"#
                .to_owned(),
        ),
    }
}

/// `Summary` (summary.json), nested counters included. Optional fields are `null` when
/// absent (serde writes `None` as `null`).
fn summary() -> String {
    let vec3s = format!(r#"{{"type":"array","items":{VEC3}}}"#);
    let counts = |title: &str, fields: &[&str]| {
        let props: Vec<String> = fields
            .iter()
            .map(|f| format!(r#""{f}":{{"type":"integer"}}"#))
            .collect();
        format!(
            r#"{{"type":["object","null"],"title":"{title}","properties":{{{}}}}}"#,
            props.join(",")
        )
    };
    let fields: Vec<(&str, String)> = vec![
        ("scenario", r#"{"type":"string"}"#.into()),
        ("formation", r#"{"type":"string"}"#.into()),
        (
            "clock",
            r#"{"type":"string","enum":["lockstep","realtime"]}"#.into(),
        ),
        ("converged", r#"{"type":"boolean"}"#.into()),
        ("formation_error", r#"{"type":"number"}"#.into()),
        ("converged_threshold", r#"{"type":"number"}"#.into()),
        ("time_to_converge_s", r#"{"type":["number","null"]}"#.into()),
        ("min_separation_m", r#"{"type":"number"}"#.into()),
        ("collisions", r#"{"type":"integer"}"#.into()),
        ("ground_contacts", r#"{"type":"integer"}"#.into()),
        ("agents", r#"{"type":"integer"}"#.into()),
        ("steps", r#"{"type":"integer"}"#.into()),
        ("sim_time_s", r#"{"type":"number"}"#.into()),
        ("wall_time_s", r#"{"type":"number"}"#.into()),
        ("late_steps", r#"{"type":"integer"}"#.into()),
        ("final_positions", vec3s.clone()),
        ("landed_positions", vec3s),
        ("end_reason", r#"{"type":"string"}"#.into()),
        ("gridlock", r#"{"type":"boolean"}"#.into()),
        ("gridlock_events", r#"{"type":"integer"}"#.into()),
        ("faults", r#"{"type":"array","items":{"type":"string"}}"#.into()),
        (
            "dropped_commands",
            counts(
                "Payloads the world dropped",
                &["malformed", "version", "invalid", "wrong_agent", "operator"],
            ),
        ),
        ("model", r#"{"type":"string"}"#.into()),
        ("max_tilt_deg", r#"{"type":"number"}"#.into()),
        ("max_gravity_error_deg", r#"{"type":"number"}"#.into()),
        ("watchdog_hovers", r#"{"type":"integer"}"#.into()),
        ("watchdog_landings", r#"{"type":"integer"}"#.into()),
        (
            "mocap",
            counts(
                "The fake Vicon's counters",
                &[
                    "frames_captured",
                    "frames_published",
                    "frames_dropped",
                    "frames_stalled",
                    "restarts",
                    "occluded",
                    "outliers",
                ],
            ),
        ),
        (
            "sensing_service",
            sensing_status().replacen(r#""type":"object""#, r#""type":["object","null"]"#, 1),
        ),
        (
            "success",
            r#"{"type":"boolean","description":"converged, no collision, no ground contact"}"#.into(),
        ),
        (
            "landing",
            r#"{"type":"string","enum":["ordered","straight","none"]}"#.into(),
        ),
        ("landing_forced", r#"{"type":"integer"}"#.into()),
        ("maneuvers", maneuver_reports()),
    ];
    let props: Vec<String> = fields.iter().map(|(k, v)| format!(r#""{k}":{v}"#)).collect();
    format!(
        r#"{{"type":"object","title":"End-of-mission summary (summary.json)","properties":{{{}}}}}"#,
        props.join(",")
    )
}

/// `Summary.maneuvers`: one report per `[[maneuvers]]` entry.
fn maneuver_reports() -> String {
    let opt = r#"{"type":["number","null"]}"#;
    let fields = [
        "started_s",
        "reference_done_s",
        "settle_s",
        "moving_error_p50",
        "moving_error_p99",
        "path_p50",
        "path_p99",
        "lag_p50",
        "lag_p99",
    ];
    let mut props: Vec<String> =
        vec![r#""kind":{"type":"string","enum":["translate","rotate","scale","reshape"]}"#.to_owned()];
    props.extend(fields.iter().map(|f| format!(r#""{f}":{opt}"#)));
    format!(
        r#"{{"type":"array","items":{{"type":"object","title":"One maneuver's outcome","properties":{{{}}}}}}}"#,
        props.join(",")
    )
}

fn sensing_status() -> String {
    let fields = [
        "frames",
        "frames_missed",
        "restarts",
        "frames_malformed",
        "occluded",
        "outliers",
        "unknown_bodies",
        "stale_neighbors",
        "stale_agents",
        "out_of_range",
        "dropped_out",
        "measurements",
    ];
    let props: Vec<String> = fields
        .iter()
        .map(|f| format!(r#""{f}":{{"type":"integer"}}"#))
        .collect();
    format!(
        r#"{{"type":"object","title":"The sensing service's counters","properties":{{{}}}}}"#,
        props.join(",")
    )
}

/// The decoded channel kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    WorldState,
    Sensing,
    CmdVel,
    Status,
    Operator,
    Summary,
    Mission,
    Alive,
    MocapFrame,
    SensingStatus,
    SimTick,
    SensingTick,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;
    use skein_protocol::*;

    /// Every field serde writes is declared, and every declared field is written.
    fn same_fields(schema: &Value, value: &Value, path: &str) {
        match (schema.get("properties"), value) {
            (Some(Value::Object(props)), Value::Object(obj)) => {
                let mut a: Vec<&String> = props.keys().collect();
                let mut b: Vec<&String> = obj.keys().collect();
                a.sort();
                b.sort();
                assert_eq!(a, b, "fields of {path}");
                for (k, v) in obj {
                    same_fields(&props[k], v, &format!("{path}.{k}"));
                }
            }
            (_, Value::Array(items)) => {
                if let Some(item_schema) = schema.get("items") {
                    for v in items {
                        same_fields(item_schema, v, &format!("{path}[]"));
                    }
                }
            }
            _ => {}
        }
    }

    fn check<T: serde::Serialize>(kind: Kind, msg: &T) {
        let (_, text) = schema(kind);
        let s: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{kind:?}: {e}\n{text}"));
        same_fields(&s, &serde_json::to_value(msg).unwrap(), &format!("{kind:?}"));
    }

    #[test]
    fn schemas_match_what_serde_writes() {
        check(
            Kind::WorldState,
            &WorldState {
                step: 1,
                t_ns: 2,
                phase: Phase::Formation,
                formation_error: 0.1,
                vehicles: vec![VehicleState {
                    id: 0,
                    pos: [0.0; 3],
                    vel: [0.0; 3],
                    yaw: 0.0,
                    flags: 0,
                    cmd_flags: 0,
                }],
                operator_seq: 3,
                operator_refused: 2,
                maneuvers_started: 1,
                maneuvers_done: 0,
                commanded: vec![[1.0, 2.0, 3.0]],
            },
        );
        check(
            Kind::Sensing,
            &Sensing {
                directive: skein_protocol::Directive {
                    formation: 1,
                    scale: 1.5,
                    goal: Some([0.0; 3]),
                    velocity: [0.0; 3],
                },
                agent: 0,
                seq: 1,
                stamp_ns: 2,
                neighbors: vec![Measurement { id: 1, rel: [0.0; 3] }],
            },
        );
        check(
            Kind::CmdVel,
            &CmdVel {
                agent: 0,
                seq: 1,
                stamp_ns: 2,
                vel: [0.0; 3],
                flags: 0,
            },
        );
        check(Kind::Status, &AgentStatus::default());
        check(
            Kind::Operator,
            &OperatorCmd {
                seq: 1,
                action: OperatorAction::Land,
            },
        );
        check(Kind::Mission, &crate::record::MissionInfo::example());
        check(
            Kind::Alive,
            &serde_json::json!({"key": "skein/v1/x/alive/agent/0", "alive": true}),
        );
        check(
            Kind::MocapFrame,
            &MocapFrame {
                frame_number: 1,
                timestamp_us: 2,
                latency_us: 3,
                bodies: vec![MocapBody {
                    name: "cf0".into(),
                    position: [0.0; 3],
                    quaternion: [0.0, 0.0, 0.0, 1.0],
                    occluded: false,
                }],
            },
        );
        check(Kind::SensingStatus, &SensingStatus::default());
        check(
            Kind::SimTick,
            &SimTick {
                step: 1,
                t_ns: 2,
                frames_total: 3,
                resend: vec![0],
            },
        );
        check(
            Kind::SensingTick,
            &SensingTick {
                step: 1,
                measured: vec![0, 1],
                status: SensingStatus::default(),
            },
        );
        check(Kind::Summary, &example_summary());
    }

    /// A summary with every optional part present, so nested counters are checked too.
    fn example_summary() -> Summary {
        Summary {
            scenario: "s".into(),
            formation: "f".into(),
            clock: "lockstep".into(),
            converged: true,
            formation_error: 0.001,
            converged_threshold: 0.01,
            time_to_converge_s: Some(3.0),
            min_separation_m: 0.4,
            collisions: 0,
            ground_contacts: 0,
            agents: 1,
            steps: 10,
            sim_time_s: 0.2,
            wall_time_s: 0.1,
            late_steps: 0,
            final_positions: vec![[0.0; 3]],
            landed_positions: vec![[0.0; 3]],
            end_reason: "converged".into(),
            gridlock: false,
            gridlock_events: 0,
            faults: vec!["kill_agent 0".into()],
            dropped_commands: DropCounts::default(),
            model: "kinematic".into(),
            max_tilt_deg: 0.0,
            max_gravity_error_deg: 0.0,
            watchdog_hovers: 0,
            watchdog_landings: 0,
            mocap: Some(MocapCounters::default()),
            sensing_service: Some(SensingStatus::default()),
            success: true,
            landing: "ordered".into(),
            landing_forced: 0,
            maneuvers: vec![skein_protocol::ManeuverReport {
                kind: "translate".into(),
                started_s: Some(1.0),
                ..Default::default()
            }],
        }
    }
}
