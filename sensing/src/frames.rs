//! The frames an agent's measurements and commands live in, from a vehicle's attitude.
//! Shared by the world (direct sensing, applying commands) and the sensing service (from
//! mocap quaternions), so both mean the same thing by "level" and "body".

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use skein_config::scenario::SensingFrame;

/// Heading of the body x axis projected on the horizontal plane (radians).
pub fn heading(att: &UnitQuaternion<f64>) -> f64 {
    let x = att * Vector3::x();
    if x.x == 0.0 && x.y == 0.0 {
        // Pointing straight up or down: fall back to the Euler yaw.
        return att.euler_angles().2;
    }
    x.y.atan2(x.x)
}

/// Angle between body z and true vertical (radians).
pub fn tilt(att: &UnitQuaternion<f64>) -> f64 {
    (att * Vector3::z()).z.clamp(-1.0, 1.0).acos()
}

/// Frame-to-world rotation of the agent's frame: a pure yaw (level) or the full attitude.
pub fn frame_rotation(att: &UnitQuaternion<f64>, frame: SensingFrame) -> Rotation3<f64> {
    match frame {
        SensingFrame::Level => Rotation3::from_axis_angle(&Vector3::z_axis(), heading(att)),
        SensingFrame::Body => att.to_rotation_matrix(),
    }
}

/// Express the world vector `w` in the frame `r` (frame-to-world).
pub fn to_frame(r: &Rotation3<f64>, w: [f64; 3]) -> [f64; 3] {
    (r.inverse() * Vector3::from(w)).into()
}

/// Express the frame vector `u` in the world.
pub fn to_world(r: &Rotation3<f64>, u: [f64; 3]) -> [f64; 3] {
    (r * Vector3::from(u)).into()
}

/// Unit quaternion from (x, y, z, w) components (the wire order), normalised. `None` if
/// it is not finite or too far from unit length to be a rotation.
pub fn quat_xyzw(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    let qq = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
    let n = qq.norm();
    if !n.is_finite() || !(0.5..=1.5).contains(&n) {
        return None;
    }
    Some(UnitQuaternion::new_normalize(qq))
}

/// (x, y, z, w) components of a unit quaternion.
pub fn xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_frame_ignores_tilt_body_frame_does_not() {
        let yaw = 0.7;
        let att = UnitQuaternion::from_euler_angles(0.2, -0.1, yaw);
        assert!((heading(&att) - yaw).abs() < 0.05);
        let w = [1.0, 0.0, 0.0];
        let lvl = frame_rotation(&att, SensingFrame::Level);
        let q = to_frame(&lvl, w);
        assert!(q[2].abs() < 1e-12, "level frame keeps z vertical");
        let body = frame_rotation(&att, SensingFrame::Body);
        let qb = to_frame(&body, w);
        assert!(qb[2].abs() > 0.05, "body frame tilts: {qb:?}");
        let back = to_world(&body, qb);
        for k in 0..3 {
            assert!((back[k] - w[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn quaternion_order_is_xyzw() {
        // 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let q = quat_xyzw([0.0, 0.0, s, s]).unwrap();
        assert!((heading(&q) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(xyzw(&q), [0.0, 0.0, s, s]);
        assert!(quat_xyzw([0.0, 0.0, 0.0, 0.0]).is_none());
        assert!(quat_xyzw([f64::NAN, 0.0, 0.0, 1.0]).is_none());
    }
}
