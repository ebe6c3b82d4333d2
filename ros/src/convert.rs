//! Skein's messages as stock ROS 2 messages (hiroz-msgs' generated Jazzy types), laid out
//! as in Skein's recordings (docs/ROS2.md, observer/src/ros.rs): the same frames, names and
//! values, so a live view and a replayed bag look the same.

use hiroz_msgs::builtin_interfaces::Time;
use hiroz_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use hiroz_msgs::geometry_msgs::{
    Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Twist, TwistStamped, Vector3,
};
use hiroz_msgs::std_msgs::{ColorRGBA, Header};
use hiroz_msgs::tf2_msgs::TFMessage;
use hiroz_msgs::visualization_msgs::{Marker, MarkerArray};
use skein_protocol::{AgentStatus, CmdVel, VehicleState, WorldState};

/// The fixed frame: Skein's world frame, z up.
pub const WORLD_FRAME: &str = "world";

/// ns since the epoch as a ROS time; past i32 seconds (2038) it saturates rather than wraps.
pub fn time(ns: u64) -> Time {
    Time {
        sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

fn header(frame: &str, at_ns: u64) -> Header {
    Header {
        stamp: time(at_ns),
        frame_id: frame.to_owned(),
    }
}

/// The frame a vehicle's body and its agent's commands are expressed in.
pub fn vehicle_frame(id: u32) -> String {
    format!("vehicle_{id}")
}

pub fn pose_topic(id: u32) -> String {
    format!("/skein/vehicle_{id}/pose")
}

pub fn cmd_vel_topic(id: u32) -> String {
    format!("/skein/agent_{id}/cmd_vel")
}

fn vector(p: [f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn point(p: [f64; 3]) -> Point {
    Point {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

/// Rotation by `yaw` about z.
pub fn yaw(yaw: f64) -> Quaternion {
    let h = 0.5 * yaw;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

/// world -> vehicle_<i> for every vehicle.
pub fn tf_of(ws: &WorldState, at_ns: u64) -> TFMessage {
    TFMessage {
        transforms: ws
            .vehicles
            .iter()
            .map(|v| TransformStamped {
                header: header(WORLD_FRAME, at_ns),
                child_frame_id: vehicle_frame(v.id),
                transform: Transform {
                    translation: vector(v.pos),
                    rotation: yaw(v.yaw),
                },
            })
            .collect(),
    }
}

pub fn pose_of(v: &VehicleState, at_ns: u64) -> PoseStamped {
    PoseStamped {
        header: header(WORLD_FRAME, at_ns),
        pose: Pose {
            position: point(v.pos),
            orientation: yaw(v.yaw),
        },
    }
}

/// An agent's command: a velocity in its own frame (vehicle_<i>), no rotation.
pub fn twist_of(c: &CmdVel, at_ns: u64) -> TwistStamped {
    TwistStamped {
        header: header(&vehicle_frame(c.agent), at_ns),
        twist: Twist {
            linear: vector(c.vel),
            angular: Vector3::default(),
        },
    }
}

/// diagnostic_msgs/DiagnosticStatus levels.
pub const LEVEL_OK: u8 = 0;
pub const LEVEL_WARN: u8 = 1;

/// One agent's counters: every field of the protocol message by name, its value as JSON
/// text; WARN while gridlocked.
pub fn diagnostics_of(s: &AgentStatus, at_ns: u64) -> DiagnosticArray {
    let values = match serde_json::to_value(s) {
        Ok(serde_json::Value::Object(m)) => m
            .into_iter()
            .map(|(key, v)| KeyValue {
                key,
                value: v.to_string(),
            })
            .collect(),
        _ => vec![],
    };
    let (level, message) = if s.gridlocked {
        (LEVEL_WARN, "gridlocked")
    } else {
        (LEVEL_OK, "ok")
    };
    DiagnosticArray {
        header: header("", at_ns),
        status: vec![DiagnosticStatus {
            level,
            name: format!("skein/agent_{}", s.agent),
            message: message.to_owned(),
            hardware_id: vehicle_frame(s.agent),
            values,
        }],
    }
}

/// The vehicles as one SPHERE_LIST (blue), and while a maneuver runs the formation the
/// operator commands as another (orange): marker namespaces `skein/vehicles` and
/// `skein/commanded`. With no maneuver running the commanded marker is deleted.
pub fn markers_of(ws: &WorldState, at_ns: u64) -> MarkerArray {
    let sphere_list = |ns: &str, pts: Vec<Point>, color: ColorRGBA, action: i32| Marker {
        header: header(WORLD_FRAME, at_ns),
        ns: ns.to_owned(),
        id: 0,
        r#type: Marker::SPHERE_LIST,
        action,
        pose: Pose {
            position: Point::default(),
            orientation: yaw(0.0),
        },
        scale: Vector3 {
            x: 0.15,
            y: 0.15,
            z: 0.15,
        },
        color,
        points: pts,
        ..Default::default()
    };
    let vehicles = sphere_list(
        "skein/vehicles",
        ws.vehicles.iter().map(|v| point(v.pos)).collect(),
        ColorRGBA {
            r: 0.2,
            g: 0.5,
            b: 1.0,
            a: 1.0,
        },
        Marker::ADD,
    );
    let commanded = sphere_list(
        "skein/commanded",
        ws.commanded.iter().map(|p| point(*p)).collect(),
        ColorRGBA {
            r: 1.0,
            g: 0.6,
            b: 0.1,
            a: 0.6,
        },
        if ws.commanded.is_empty() {
            Marker::DELETE
        } else {
            Marker::ADD
        },
    );
    MarkerArray {
        markers: vec![vehicles, commanded],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hiroz::msg::ZMessage;
    use skein_protocol::Phase;

    fn world() -> WorldState {
        WorldState {
            step: 7,
            t_ns: 7_000_000,
            phase: Phase::Formation,
            formation_error: 0.1,
            vehicles: vec![VehicleState {
                id: 3,
                pos: [1.0, -2.0, 0.5],
                vel: [0.0; 3],
                yaw: std::f64::consts::FRAC_PI_2,
                flags: 0,
                cmd_flags: 0,
            }],
            operator_seq: 0,
            operator_refused: 0,
            maneuvers_started: 0,
            maneuvers_done: 0,
            commanded: vec![],
        }
    }

    #[test]
    fn a_twist_stamped_is_laid_out_as_ros_cdr() {
        let c = CmdVel {
            agent: 2,
            seq: 1,
            stamp_ns: 0,
            vel: [0.25, -0.5, 1.0],
            flags: 0,
        };
        let bytes = twist_of(&c, 1_500_000_000).serialize();
        // header, stamp (sec, nanosec), frame_id "vehicle_2" (length with NUL), pad to 8.
        let mut want = vec![0u8, 1, 0, 0];
        want.extend_from_slice(&1i32.to_le_bytes());
        want.extend_from_slice(&500_000_000u32.to_le_bytes());
        want.extend_from_slice(&10u32.to_le_bytes());
        want.extend_from_slice(b"vehicle_2\0");
        while (want.len() - 4) % 8 != 0 {
            want.push(0);
        }
        for x in [0.25f64, -0.5, 1.0, 0.0, 0.0, 0.0] {
            want.extend_from_slice(&x.to_le_bytes());
        }
        assert_eq!(bytes, want);
    }

    #[test]
    fn poses_and_transforms_name_the_vehicle() {
        let ws = world();
        let tf = tf_of(&ws, 5);
        assert_eq!(tf.transforms.len(), 1);
        assert_eq!(tf.transforms[0].child_frame_id, "vehicle_3");
        assert_eq!(tf.transforms[0].header.frame_id, "world");
        let p = pose_of(&ws.vehicles[0], 5);
        assert_eq!((p.pose.position.x, p.pose.position.y), (1.0, -2.0));
        assert!((p.pose.orientation.z - 0.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(pose_topic(3), "/skein/vehicle_3/pose");
        assert_eq!(cmd_vel_topic(3), "/skein/agent_3/cmd_vel");
        let m = markers_of(&ws, 5);
        assert_eq!(m.markers.len(), 2);
        assert_eq!(m.markers[1].action, Marker::DELETE);
        assert!(!markers_of(&ws, 5).serialize().is_empty());
    }

    #[test]
    fn diagnostics_carry_every_counter() {
        let s = AgentStatus {
            agent: 4,
            answered: 12,
            gridlocked: true,
            ..Default::default()
        };
        let d = diagnostics_of(&s, 0);
        let st = &d.status[0];
        assert_eq!((st.level, st.name.as_str()), (LEVEL_WARN, "skein/agent_4"));
        assert!(st
            .values
            .iter()
            .any(|kv| kv.key == "answered" && kv.value == "12"));
    }
}
