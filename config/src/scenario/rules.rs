//! The rules that relate two sections of a scenario (or a section and the formation it
//! names). Each section checks itself on its own first (see its `check`); these run on the
//! whole, checked scenario, and each says why it exists.

use super::check::fail;
use super::{Fault, Scenario, SensingSource, VehicleModel};
use crate::error::ConfigError;

/// Every rule, in a fixed order so that a file with several problems always reports the
/// same one first.
pub(super) fn check(s: &Scenario) -> Result<(), ConfigError> {
    start_positions_match_formation(s)?;
    fault_agents_in_formation(s)?;
    substeps_at_least_clock_rate(s)?;
    vicon_sensing_adds_no_noise(s)?;
    vicon_sensing_adds_no_latency(s)?;
    sensing_faults_need_direct_source(s)?;
    occlusions_name_formation_agents(s)?;
    forces_need_a_dynamic_model(s)?;
    frame_tilt_needs_direct_source(s)?;
    imu_needs_direct_level_sensing(s)?;
    Ok(())
}

/// `[start] positions`: vehicle i starts at positions[i], so the list must give one
/// position for each agent of the formation, no more and no fewer.
fn start_positions_match_formation(s: &Scenario) -> Result<(), ConfigError> {
    let n = s.formation.n();
    if let super::Start::Positions(p) = &s.start {
        if p.len() != n {
            return fail(
                &s.path,
                "start.positions",
                format!("has {} positions but the formation has {n} agents", p.len()),
            );
        }
    }
    Ok(())
}

/// `[[faults]]`: a fault aimed at an agent id the formation does not have would silently
/// do nothing, so the run would not test what its file says.
fn fault_agents_in_formation(s: &Scenario) -> Result<(), ConfigError> {
    let n = s.formation.n();
    let check = |k: usize, name: &str, a: u32| {
        if (a as usize) < n {
            Ok(())
        } else {
            fail(
                &s.path,
                &format!("faults[{k}].{name}"),
                format!("agent {a} is not in the formation (ids 0..{n})"),
            )
        }
    };
    for (k, f) in s.faults.iter().enumerate() {
        match f {
            Fault::KillAgent { agent, .. } => check(k, "agent", *agent)?,
            Fault::DropSensing { agents, .. } => {
                for a in agents {
                    check(k, "agents", *a)?;
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// `vehicle.substep_hz` vs `clock.rate_hz`: a world step is split into
/// `ceil(substep_hz / rate_hz)` substeps, so fewer substeps than steps per second would
/// leave the vehicle integrating at the (coarser) world step without saying so.
fn substeps_at_least_clock_rate(s: &Scenario) -> Result<(), ConfigError> {
    if s.vehicle.substep_hz < s.clock.rate_hz {
        // The same message as the upper bound, which `[vehicle]` checks on its own.
        return fail(
            &s.path,
            "vehicle.substep_hz",
            "must be between clock.rate_hz and 100000 Hz",
        );
    }
    Ok(())
}

/// `sensing.noise_std` with `sensing.source = "vicon"`: the sensing service must work
/// unchanged on a real mocap feed, so it adds no synthetic noise of its own; noise belongs
/// to the (fake) mocap, `mocap.noise_std`.
fn vicon_sensing_adds_no_noise(s: &Scenario) -> Result<(), ConfigError> {
    if s.sensing.source == SensingSource::Vicon && s.sensing.noise_std > 0.0 {
        return fail(
            &s.path,
            "sensing.noise_std",
            "applies to source = \"direct\" only; set mocap.noise_std for the fake Vicon",
        );
    }
    Ok(())
}

/// `sensing.latency_s` with `sensing.source = "vicon"`: as for noise, delay belongs to the
/// (fake) mocap, `mocap.latency_s`, not to the sensing service.
fn vicon_sensing_adds_no_latency(s: &Scenario) -> Result<(), ConfigError> {
    if s.sensing.source == SensingSource::Vicon && s.sensing.latency_s > 0.0 {
        return fail(
            &s.path,
            "sensing.latency_s",
            "applies to source = \"direct\" only; set mocap.latency_s for the fake Vicon",
        );
    }
    Ok(())
}

/// `[[faults]]` sensing faults with `sensing.source = "vicon"`: the scripted sensing faults
/// sit between the world's own sensing and the bus; with the Vicon the sensing is another
/// process, and the mocap has its own faults (`[mocap]` stalls, drops, occlusions).
fn sensing_faults_need_direct_source(s: &Scenario) -> Result<(), ConfigError> {
    if s.sensing.source == SensingSource::Vicon {
        if let Some(k) = s.faults.iter().position(|f| !f.is_process_fault()) {
            return fail(
                &s.path,
                &format!("faults[{k}].kind"),
                "sensing faults apply to sensing.source = \"direct\" only; with the Vicon use the [mocap] faults",
            );
        }
    }
    Ok(())
}

/// `mocap.occlusions[i].agent`: an occlusion of a body the formation does not have would
/// never happen, so the run would not test what its file says.
fn occlusions_name_formation_agents(s: &Scenario) -> Result<(), ConfigError> {
    let n = s.formation.n();
    for (i, o) in s.mocap.occlusions.iter().enumerate() {
        if o.agent as usize >= n {
            return fail(
                &s.path,
                &format!("mocap.occlusions[{i}].agent"),
                format!("no agent {} (the formation has {n})", o.agent),
            );
        }
    }
    Ok(())
}

/// `disturbance.wind` and `disturbance.downwash` vs `vehicle.model`: both are forces, and
/// the kinematic model tracks its velocity setpoint exactly, with no mass to push: it would
/// ignore them, and the run would look robust to a disturbance it never felt.
fn forces_need_a_dynamic_model(s: &Scenario) -> Result<(), ConfigError> {
    if s.vehicle.model == VehicleModel::Kinematic {
        let d = &s.disturbance;
        for (field, given) in [
            ("disturbance.wind", d.wind.is_some()),
            ("disturbance.downwash", d.downwash.is_some()),
        ] {
            if given {
                return fail(
                    &s.path,
                    field,
                    "is a force: it needs vehicle.model = \"first-order\" or \"quadrotor\"",
                );
            }
        }
    }
    Ok(())
}

/// `disturbance.frame_tilt_deg` with `sensing.source = "vicon"`: the tilt is applied where
/// the world computes measurements itself (direct sensing); the Vicon path has no such
/// place, and measures in the tilted body frame with `sensing.frame = "body"` instead.
fn frame_tilt_needs_direct_source(s: &Scenario) -> Result<(), ConfigError> {
    if s.disturbance.frame_tilt_deg > 0.0 && s.sensing.source == SensingSource::Vicon {
        return fail(
            &s.path,
            "disturbance.frame_tilt_deg",
            "applies to source = \"direct\" only; with the Vicon use frame = \"body\"",
        );
    }
    Ok(())
}

/// `[sensing.imu]` replaces the true vertical of the level frame with each vehicle's own
/// estimate. The world applies it where it computes measurements (direct sensing); the
/// body frame has no vertical to replace.
fn imu_needs_direct_level_sensing(s: &Scenario) -> Result<(), ConfigError> {
    if s.sensing.imu.is_some()
        && (s.sensing.source == SensingSource::Vicon || s.sensing.frame != super::SensingFrame::Level)
    {
        return fail(
            &s.path,
            "sensing.imu",
            "applies to source = \"direct\" with frame = \"level\" only",
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! One test per rule: a scenario that breaks only that rule (the same scenario with the
    //! one setting changed back parses), and the exact field and message of its error.

    use super::super::testing::{fails, fails_at, parses, with, BASE};

    /// `good` parses and `bad` fails only at `field` with `message`.
    fn only_rule(good: &str, bad: &str, field: &str, message: &str) {
        parses(good);
        fails(bad, field, message);
    }

    fn first_order() -> String {
        with(BASE, "vehicle", "model='first-order'")
    }

    fn vicon() -> String {
        with(&first_order(), "sensing", "source='vicon'")
    }

    fn fault(text: &str, entry: &str) -> String {
        format!("{text}[[faults]]\n{entry}\n")
    }

    #[test]
    fn start_positions_match_formation() {
        let positions = "positions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]";
        only_rule(
            BASE,
            &BASE.replace(positions, "positions=[[0,0,0],[1,0,0],[2,0,0]]"),
            "start.positions",
            "has 3 positions but the formation has 4 agents",
        );
        fails(
            &BASE.replace(positions, "positions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0],[4,0,0]]"),
            "start.positions",
            "has 5 positions but the formation has 4 agents",
        );
        // A random start is drawn for however many agents there are.
        parses(&BASE.replace(positions, "random={min=[0,0,0],max=[5,5,0]}"));
    }

    #[test]
    fn fault_agents_in_formation() {
        only_rule(
            &fault(BASE, "kind='kill_agent'\nagent=3\nat_s=1"),
            &fault(BASE, "kind='kill_agent'\nagent=4\nat_s=1"),
            "faults[0].agent",
            "agent 4 is not in the formation (ids 0..4)",
        );
        only_rule(
            &fault(BASE, "kind='drop_sensing'\nprobability=0.5\nagents=[0,3]\nat_s=1"),
            &fault(BASE, "kind='drop_sensing'\nprobability=0.5\nagents=[0,7]\nat_s=1"),
            "faults[0].agents",
            "agent 7 is not in the formation (ids 0..4)",
        );
    }

    #[test]
    fn substeps_at_least_clock_rate() {
        let good = with(&with(BASE, "vehicle", "substep_hz=100"), "clock", "rate_hz=100");
        only_rule(
            &good,
            &good.replace("substep_hz=100", "substep_hz=99"),
            "vehicle.substep_hz",
            "must be between clock.rate_hz and 100000 Hz",
        );
    }

    #[test]
    fn vicon_sensing_adds_no_noise() {
        let good = with(&vicon(), "mocap", "noise_std=0.01");
        only_rule(
            &good,
            &with(&good, "sensing", "noise_std=0.01"),
            "sensing.noise_std",
            "applies to source = \"direct\" only; set mocap.noise_std for the fake Vicon",
        );
        parses(&with(&first_order(), "sensing", "noise_std=0.01"));
    }

    #[test]
    fn vicon_sensing_adds_no_latency() {
        let good = with(&vicon(), "mocap", "latency_s=0.01");
        only_rule(
            &good,
            &with(&good, "sensing", "latency_s=0.01"),
            "sensing.latency_s",
            "applies to source = \"direct\" only; set mocap.latency_s for the fake Vicon",
        );
        parses(&with(&first_order(), "sensing", "latency_s=0.01"));
    }

    #[test]
    fn sensing_faults_need_direct_source() {
        // Process faults are fine with the Vicon; the first sensing fault is named.
        let good = fault(&vicon(), "kind='kill_agent'\nagent=1\nat_s=1");
        parses(&good);
        let message =
            "sensing faults apply to sensing.source = \"direct\" only; with the Vicon use the [mocap] faults";
        for entry in [
            "kind='stall_sensing'\nat_s=1\nduration_s=1",
            "kind='drop_sensing'\nat_s=1\nprobability=0.5",
            "kind='delay_sensing'\nat_s=1\nlatency_s=0.1",
        ] {
            let bad = fault(&good, entry);
            parses(&bad.replace("source='vicon'", "source='direct'"));
            fails(&bad, "faults[1].kind", message);
        }
    }

    #[test]
    fn occlusions_name_formation_agents() {
        only_rule(
            &with(BASE, "mocap", "occlusions=[{agent=3,start_s=1,duration_s=1}]"),
            &with(BASE, "mocap", "occlusions=[{agent=4,start_s=1,duration_s=1}]"),
            "mocap.occlusions[0].agent",
            "no agent 4 (the formation has 4)",
        );
    }

    #[test]
    fn forces_need_a_dynamic_model() {
        let message = "is a force: it needs vehicle.model = \"first-order\" or \"quadrotor\"";
        for (line, field) in [
            ("wind={mean=[0.5,0,0]}", "disturbance.wind"),
            ("downwash={}", "disturbance.downwash"),
        ] {
            let dynamic = with(&first_order(), "disturbance", line);
            only_rule(
                &dynamic,
                &dynamic.replace("model='first-order'", "model='kinematic'"),
                field,
                message,
            );
            parses(&dynamic.replace("model='first-order'", "model='quadrotor'"));
        }
    }

    #[test]
    fn imu_needs_direct_level_sensing() {
        let vicon_imu = with(&vicon(), "sensing", "imu = {}");
        fails_at(&vicon_imu, "sensing.imu");
        let direct = vicon_imu.replace("source='vicon'", "source='direct'");
        parses(&direct);
        fails_at(&with(&direct, "sensing", "frame='body'"), "sensing.imu");
    }

    #[test]
    fn frame_tilt_needs_direct_source() {
        let bad = with(&vicon(), "disturbance", "frame_tilt_deg=5");
        only_rule(
            &bad.replace("source='vicon'", "source='direct'"),
            &bad,
            "disturbance.frame_tilt_deg",
            "applies to source = \"direct\" only; with the Vicon use frame = \"body\"",
        );
        // The Vicon's way to tilt the measurements with the vehicle.
        parses(&with(&vicon(), "sensing", "frame='body'"));
    }
}
