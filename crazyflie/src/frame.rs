//! Frames. An agent commands a velocity in its own frame: z up, x along the vehicle's
//! heading, which the agent does not know. The bridge knows the heading from motion capture
//! and rotates the command into the world frame the firmware's `velocity_world` setpoint
//! expects: `v_world = Rz(yaw) * v_agent`. This is the same rotation the simulated world
//! applies for a level sensing frame, so the agent cannot tell the two apart.

/// Heading (rad) of a unit quaternion given as (x, y, z, w): the angle of the body x axis
/// projected on the world x-y plane. `None` for a non-finite or zero quaternion, so a bad
/// mocap pose can never become a command.
pub fn yaw_of(q: [f64; 4]) -> Option<f64> {
    let [x, y, z, w] = q;
    let n2 = x * x + y * y + z * z + w * w;
    if !n2.is_finite() || n2 < 1e-12 {
        return None;
    }
    // Normalising first keeps the heading right for a slightly non-unit mocap quaternion.
    let (x, y, z, w) = (x / n2.sqrt(), y / n2.sqrt(), z / n2.sqrt(), w / n2.sqrt());
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    yaw.is_finite().then_some(yaw)
}

/// An agent-frame velocity into the world frame with the vehicle's heading `yaw` (rad).
/// `None` when anything is not finite: the caller then keeps the vehicle's last safe state
/// instead of streaming garbage.
pub fn agent_to_world(v_agent: [f64; 3], yaw: f64) -> Option<[f64; 3]> {
    if !yaw.is_finite() || v_agent.iter().any(|c| !c.is_finite()) {
        return None;
    }
    let (s, c) = yaw.sin_cos();
    Some([
        c * v_agent[0] - s * v_agent[1],
        s * v_agent[0] + c * v_agent[1],
        v_agent[2],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn yaw_quat(yaw: f64) -> [f64; 4] {
        [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
    }

    #[test]
    fn a_vehicle_facing_world_y_flies_agent_x_along_world_y() {
        let v = agent_to_world([0.3, 0.0, 0.1], FRAC_PI_2).unwrap();
        assert!(
            v[0].abs() < 1e-12 && (v[1] - 0.3).abs() < 1e-12 && v[2] == 0.1,
            "{v:?}"
        );
        // Agent y (left) is world -x when facing +y.
        let v = agent_to_world([0.0, 0.2, 0.0], FRAC_PI_2).unwrap();
        assert!((v[0] + 0.2).abs() < 1e-12 && v[1].abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn rotation_keeps_speed_and_inverts_with_minus_yaw() {
        for k in -8..=8 {
            let yaw = k as f64 * 0.4;
            let u = [0.25, -0.4, 0.05];
            let w = agent_to_world(u, yaw).unwrap();
            let n = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            assert!((n(u) - n(w)).abs() < 1e-12);
            let back = agent_to_world(w, -yaw).unwrap();
            for i in 0..3 {
                assert!((back[i] - u[i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn yaw_comes_from_the_quaternion_even_when_tilted_or_not_unit() {
        for k in -7..=7 {
            let yaw = k as f64 * 0.43;
            assert!((yaw_of(yaw_quat(yaw)).unwrap() - yaw).abs() < 1e-9);
            let q = yaw_quat(yaw).map(|c| c * 1.02);
            assert!((yaw_of(q).unwrap() - yaw).abs() < 1e-9);
        }
        // 10 degrees of roll after a yaw of 1 rad: the heading is still 1 rad (Rz * Rx).
        let (r, y) = (10f64.to_radians() / 2.0, 0.5f64);
        let (qz, qx) = ([0.0, 0.0, y.sin(), y.cos()], [r.sin(), 0.0, 0.0, r.cos()]);
        let q = [
            qz[3] * qx[0] + qz[0] * qx[3] + qz[1] * qx[2] - qz[2] * qx[1],
            qz[3] * qx[1] - qz[0] * qx[2] + qz[1] * qx[3] + qz[2] * qx[0],
            qz[3] * qx[2] + qz[0] * qx[1] - qz[1] * qx[0] + qz[2] * qx[3],
            qz[3] * qx[3] - qz[0] * qx[0] - qz[1] * qx[1] - qz[2] * qx[2],
        ];
        assert!((yaw_of(q).unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn bad_input_gives_none_never_a_command() {
        assert_eq!(yaw_of([f64::NAN, 0.0, 0.0, 1.0]), None);
        assert_eq!(yaw_of([0.0; 4]), None);
        assert_eq!(yaw_of([f64::INFINITY, 0.0, 0.0, 1.0]), None);
        assert_eq!(agent_to_world([f64::NAN, 0.0, 0.0], 0.0), None);
        assert_eq!(agent_to_world([0.1, 0.0, 0.0], f64::NAN), None);
    }
}
