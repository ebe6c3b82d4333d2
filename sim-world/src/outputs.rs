//! What the world produces at a step besides physics, and at the end: the sensor data
//! that reaches each agent (direct sensing through the scripted faults), and the
//! mission's summary and `timing.json`. Shared by the world process and the in-process
//! mode, so both report the same thing in the same way.

use std::path::Path;

use anyhow::Context;
use skein_protocol::{DropCounts, Sensing, Summary};

use crate::faults::SensingFaults;
use crate::timing::TimingReport;
use crate::world::World;

/// Direct sensing at the world's current step, then the scripted sensing faults between
/// the sensor and the bus: `out[i]` is what reaches agent i now (`None`: nothing).
pub fn deliver_direct(world: &mut World, faults: &mut SensingFaults) -> Vec<Option<Sensing>> {
    let t_s = world.t_s();
    let mut taken: Vec<Option<Sensing>> = vec![None; world.n()];
    for s in world.sense() {
        let i = s.agent as usize;
        taken[i] = Some(s);
    }
    faults.apply(t_s, taken)
}

/// The sequence number each agent's answer must echo, for what was delivered.
pub fn expectations(delivered: &[Option<Sensing>]) -> Vec<Option<u64>> {
    delivered.iter().map(|s| s.as_ref().map(|s| s.seq)).collect()
}

/// The mission's summary: the world's own, with the faults it ran (the world-side ones;
/// process faults are the launcher's) and what its intake dropped.
pub fn summary(world: &World, wall_time_s: f64, dropped: DropCounts) -> Summary {
    let mut summary = world.summary(wall_time_s);
    summary.faults = world
        .scenario()
        .faults
        .iter()
        .filter(|f| !f.is_process_fault())
        .map(|f| f.describe())
        .collect();
    summary.dropped_commands = dropped;
    summary
}

/// Write `summary.json` and, when given, `timing.json` into `dir`.
pub fn write(dir: &Path, summary: &Summary, timing: Option<&TimingReport>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    if let Some(t) = timing {
        let p = dir.join("timing.json");
        let text = serde_json::to_string_pretty(t).expect("timing serialises");
        std::fs::write(&p, text + "\n").with_context(|| format!("writing {}", p.display()))?;
    }
    let p = dir.join("summary.json");
    let text = serde_json::to_string_pretty(summary).expect("summary serialises");
    std::fs::write(&p, text + "\n").with_context(|| format!("writing {}", p.display()))
}

/// `maneuvers.csv`: one row per formation-phase step of a mission with `[[maneuvers]]`: the
/// commanded formation (centroid, yaw, scale, formation index, the maneuver running) next
/// to the vehicles' centroid and the formation error. `None` without maneuvers.
pub fn maneuvers_csv(world: &World) -> Option<String> {
    if !world.steering().has_plan() {
        return None;
    }
    let mut out =
        String::from("t_s,maneuver,formation,scale,ref_x,ref_y,ref_z,ref_yaw_deg,x,y,z,formation_error\n");
    for s in world.steering_trace() {
        let m = s.maneuver.map_or(String::new(), |m| m.to_string());
        let (r, yaw) = match s.reference {
            Some(p) => (
                format!("{:.5},{:.5},{:.5}", p.centroid[0], p.centroid[1], p.centroid[2]),
                format!("{:.3}", p.yaw.to_degrees()),
            ),
            None => (",,".to_owned(), String::new()),
        };
        out.push_str(&format!(
            "{:.3},{m},{},{:.5},{r},{yaw},{:.5},{:.5},{:.5},{:.6}\n",
            s.t_s, s.formation, s.scale, s.centroid[0], s.centroid[1], s.centroid[2], s.error
        ));
    }
    Some(out)
}

/// Write [`maneuvers_csv`] into `dir` (nothing without maneuvers).
pub fn write_maneuvers(dir: &Path, csv: Option<&str>) -> anyhow::Result<()> {
    if let Some(text) = csv {
        let p = dir.join("maneuvers.csv");
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
