//! The observer: a Zenoh client that only listens. It never publishes a sample (its one
//! declaration besides subscriptions is a liveliness token saying it is ready), so it can
//! watch a simulated swarm or real vehicles without being able to move them.
//!
//! - [`tap`]: subscriptions that never block the bus (bounded queue, drop and count).
//! - [`record`]: what is heard, as Foxglove channels (raw per key, decoded JSON, 3D scene)
//!   feeding the MCAP recording and the live WebSocket view.
//! - [`scene`]: the 3D view in Foxglove's well-known schemas.
//! - [`readback`]: reading a recording back; [`plots`]: the PNG plots drawn from it.
//! - [`schemas`]: JSON Schemas of the decoded channels.
//! - [`ros`]: the same swarm in standard ROS 2 messages (CDR, `ros2msg`), and a ROS 2 bag.

pub mod plots;
pub mod readback;
pub mod record;
pub mod ros;
pub mod scene;
pub mod schemas;
pub mod tap;

pub use readback::{Recording, RECORDING};
pub use record::{MissionInfo, Recorder};

/// Draw the plots of the run in `dir` from its recording; returns the files written.
pub fn plot_run(dir: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let rec = Recording::read(&dir.join(RECORDING))?;
    if let Some(e) = &rec.truncated {
        tracing::warn!(
            "{}: recording ends early ({e}); plotting what it holds",
            dir.display()
        );
    }
    let mut files = plots::render(&rec, dir)?;
    // With maneuvers, the world wrote their trace next to the recording.
    let csv = dir.join("maneuvers.csv");
    if csv.is_file() {
        match std::fs::read_to_string(&csv)
            .map_err(anyhow::Error::from)
            .and_then(|t| plots::render_maneuvers(&t, dir))
        {
            Ok(p) => files.push(p),
            Err(e) => tracing::warn!("{}: no maneuver plot: {e:#}", csv.display()),
        }
    }
    Ok(files)
}
