//! The sensing service's core: keep one track per agent's mocap body, decide which poses
//! can be trusted *now*, and turn them into each agent's measurement. It knows nothing
//! about where frames come from (the fake Vicon or a real bridge) or about Zenoh.
//!
//! Rules:
//! - Frame numbers: a gap counts the missing frames; going backwards is a restart of the
//!   mocap, which resets every track (vendor timestamps restart too).
//! - A body is **fresh** only if it was seen (not occluded, not absent) in the latest
//!   frame and its last accepted pose was captured at most `stale_after_s` ago. Anything
//!   else is left out of every measurement; an agent whose own body is not fresh gets no
//!   measurement at all (its firmware watchdog takes over).
//! - A pose implying a jump faster than `max_jump_speed` from the last accepted one is an
//!   outlier and rejected (the last good pose serves until it goes stale). A track that
//!   has no fresh pose is (re)acquired only from two consecutive, mutually plausible poses,
//!   so a lone outlier can never seed it.

use std::collections::BTreeSet;

use rand::Rng;
use skein_config::scenario::{Mocap, Sensing as SensingCfg};
use skein_protocol::{MocapFrame, Sensing, SensingStatus};

use crate::frames::{frame_rotation, quat_xyzw};
use crate::measure::{measure_neighbors, MeasureOpts, Pose};
use crate::nearby::{add_nearby, NearbyRange};

/// Jumps up to this much beyond `max_jump_speed * dt` are noise, not outliers (m).
const JUMP_SLACK_M: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    pose: Pose,
    vendor_us: u64,
    capture_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct Track {
    last: Option<Sample>,
    /// Seen in the most recent frame.
    visible: bool,
    /// Re-acquisition: the previous unconfirmed pose.
    candidate: Option<Sample>,
}

#[derive(Debug, Clone)]
pub struct Tracker {
    naming: Mocap,
    tracks: Vec<Track>,
    last_frame: Option<u64>,
    unknown: BTreeSet<String>,
    stale_after_s: f64,
    max_jump_speed: f64,
    pub status: SensingStatus,
}

impl Tracker {
    /// Tracks for agents `0..n`, with body names from `naming` (`[mocap]`) and the
    /// staleness and outlier limits from `[sensing]`.
    pub fn new(n: usize, naming: &Mocap, sensing: &SensingCfg) -> Tracker {
        Tracker {
            naming: naming.clone(),
            tracks: vec![Track::default(); n],
            last_frame: None,
            unknown: BTreeSet::new(),
            stale_after_s: sensing.stale_after_s,
            max_jump_speed: sensing.max_jump_speed,
            status: SensingStatus::default(),
        }
    }

    fn plausible(&self, from: &Sample, to: &Sample) -> bool {
        let dt = to.vendor_us.saturating_sub(from.vendor_us) as f64 * 1e-6;
        let d = skein_config::geometry::dist(&from.pose.pos, &to.pose.pos);
        d <= self.max_jump_speed * dt + JUMP_SLACK_M
    }

    /// Take in one frame, received at `recv_s` (service clock, seconds).
    pub fn ingest(&mut self, frame: &MocapFrame, recv_s: f64) {
        self.status.frames += 1;
        match self.last_frame {
            Some(last) if frame.frame_number < last => {
                self.status.restarts += 1;
                tracing::warn!(
                    from = last,
                    to = frame.frame_number,
                    "mocap restarted: every track reset"
                );
                self.tracks.iter_mut().for_each(|t| *t = Track::default());
            }
            Some(last) if frame.frame_number == last => {
                // The same frame again: nothing new.
                return;
            }
            Some(last) => self.status.frames_missed += frame.frame_number - last - 1,
            None => {}
        }
        self.last_frame = Some(frame.frame_number);
        let capture_s = recv_s - frame.latency_us as f64 * 1e-6;
        let mut listed = vec![false; self.tracks.len()];
        for b in &frame.bodies {
            let Some(id) = self
                .naming
                .agent_of(&b.name)
                .filter(|&id| (id as usize) < self.tracks.len())
            else {
                if self.unknown.len() < 1024 && self.unknown.insert(b.name.clone()) {
                    self.status.unknown_bodies += 1;
                    tracing::info!(body = %b.name, "ignoring a body that maps to no agent");
                }
                continue;
            };
            let i = id as usize;
            listed[i] = true;
            let att = if b.occluded { None } else { quat_xyzw(b.quaternion) };
            let Some(att) = att else {
                self.status.occluded += 1;
                self.tracks[i].visible = false;
                continue;
            };
            let s = Sample {
                pose: Pose { pos: b.position, att },
                vendor_us: frame.timestamp_us,
                capture_s,
            };
            let fresh_last = self.tracks[i]
                .last
                .filter(|l| capture_s - l.capture_s <= self.stale_after_s);
            let accept = match (fresh_last, self.tracks[i].candidate) {
                (Some(l), _) => {
                    let ok = self.plausible(&l, &s);
                    if !ok {
                        self.status.outliers += 1;
                    }
                    ok
                }
                // Re-acquiring: two consecutive plausible poses.
                (None, Some(c)) => capture_s - c.capture_s <= self.stale_after_s && self.plausible(&c, &s),
                (None, _) => false,
            };
            let t = &mut self.tracks[i];
            t.visible = true;
            if accept {
                t.last = Some(s);
                t.candidate = None;
            } else if fresh_last.is_none() {
                t.candidate = Some(s);
            }
        }
        for (t, listed) in self.tracks.iter_mut().zip(listed) {
            if !listed {
                // Left out of the frame: libmotioncapture's way of saying occluded.
                self.status.occluded += 1;
                t.visible = false;
            }
        }
    }

    /// Agent `id`'s body pose, if it is fresh at `now_s`.
    pub fn pose(&self, id: u32, now_s: f64) -> Option<Pose> {
        let t = self.tracks.get(id as usize)?;
        let l = t.last?;
        (t.visible && now_s - l.capture_s <= self.stale_after_s + 1e-9).then_some(l.pose)
    }

    /// Every agent's measurement at `now_s`, for the agents whose own body is fresh.
    // Each argument is one knob of a measurement; a struct of them would only be built to
    // be taken apart again here.
    #[allow(clippy::too_many_arguments)]
    pub fn measure<R: Rng>(
        &mut self,
        now_s: f64,
        seq: u64,
        stamp_ns: u64,
        neighbors: &[Vec<u32>],
        opts: &MeasureOpts,
        nearby: Option<NearbyRange>,
        rng: &mut R,
    ) -> Vec<Sensing> {
        let mut out = Vec::new();
        for (i, nbrs) in neighbors.iter().enumerate() {
            let Some(me) = self.pose(i as u32, now_s) else {
                self.status.stale_agents += 1;
                continue;
            };
            let mut status = self.status;
            let frame = frame_rotation(&me.att, opts.frame);
            let mut m = measure_neighbors(&me, &frame, nbrs, |j| self.pose(j, now_s), opts, rng, &mut status);
            self.status = status;
            if let Some(range) = nearby {
                let n = neighbors.len();
                let pose_of = |j: u32| self.pose(j, now_s);
                add_nearby(
                    &mut m,
                    i,
                    nbrs,
                    &me,
                    &frame,
                    n,
                    pose_of,
                    range,
                    opts.noise.as_ref(),
                    rng,
                );
            }
            out.push(Sensing {
                directive: Default::default(),
                agent: i as u32,
                seq,
                stamp_ns,
                neighbors: m,
            });
        }
        self.status.measurements += out.len() as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use skein_config::scenario::{SensingFrame, SensingSource, Yaw};
    use skein_protocol::MocapBody;

    fn sensing() -> SensingCfg {
        SensingCfg {
            noise_std: 0.0,
            yaw: Yaw::Random,
            source: SensingSource::Vicon,
            frame: SensingFrame::Level,
            latency_s: 0.0,
            rate_hz: None,
            dropout: 0.0,
            range_m: None,
            stale_after_s: 0.1,
            max_jump_speed: 5.0,
            imu: None,
        }
    }

    fn body(name: &str, x: f64) -> MocapBody {
        MocapBody {
            name: name.into(),
            position: [x, 0.0, 1.0],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            occluded: false,
        }
    }

    fn frame(n: u64, bodies: Vec<MocapBody>) -> MocapFrame {
        MocapFrame {
            frame_number: n,
            timestamp_us: n * 10_000,
            latency_us: 0,
            bodies,
        }
    }

    #[test]
    fn acquires_from_two_frames_then_rejects_a_jump() {
        let mut t = Tracker::new(2, &Mocap::default(), &sensing());
        t.ingest(
            &frame(0, vec![body("cf1", 0.0), body("cf2", 1.0), body("wand", 3.0)]),
            0.0,
        );
        assert!(
            t.pose(0, 0.0).is_none(),
            "one frame is not enough to trust a body"
        );
        t.ingest(&frame(1, vec![body("cf1", 0.001), body("cf2", 1.0)]), 0.01);
        assert!(t.pose(0, 0.01).is_some());
        t.ingest(&frame(2, vec![body("cf1", 0.5), body("cf2", 1.0)]), 0.02);
        assert_eq!(t.status.outliers, 1);
        assert_eq!(
            t.pose(0, 0.02).unwrap().pos[0],
            0.001,
            "the last good pose serves"
        );
        assert_eq!(t.status.unknown_bodies, 1);
        // Frames 3..5 lost, then an occluded flag and an absent body.
        let mut occl = body("cf1", 0.0);
        occl.occluded = true;
        t.ingest(&frame(6, vec![occl]), 0.06);
        assert_eq!(t.status.frames_missed, 3);
        assert!(t.pose(0, 0.06).is_none() && t.pose(1, 0.06).is_none());
        assert_eq!(t.status.occluded, 2);
        // A restart: tracks reset, two frames to re-acquire.
        t.ingest(&frame(0, vec![body("cf1", 0.0), body("cf2", 1.0)]), 0.07);
        assert_eq!(t.status.restarts, 1);
        assert!(t.pose(1, 0.07).is_none());
        t.ingest(&frame(1, vec![body("cf1", 0.0), body("cf2", 1.0)]), 0.08);
        assert!(t.pose(1, 0.08).is_some());
        // Stale once the last pose is older than stale_after_s.
        assert!(t.pose(1, 0.08 + 0.11).is_none());
    }

    #[test]
    fn measurements_skip_stale_agents_and_neighbours() {
        let mut t = Tracker::new(3, &Mocap::default(), &sensing());
        for n in 0..2 {
            t.ingest(
                &frame(n, vec![body("cf1", 0.0), body("cf2", 1.0)]),
                n as f64 * 0.01,
            );
        }
        let opts = MeasureOpts::from_config(&sensing());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let nb = vec![vec![1, 2], vec![0, 2], vec![0, 1]];
        let out = t.measure(0.01, 5, 0, &nb, &opts, None, &mut rng);
        assert_eq!(out.len(), 2, "cf3 was never seen: no measurement for agent 2");
        assert_eq!(out[0].neighbors.len(), 1);
        assert_eq!(out[0].neighbors[0].rel, [1.0, 0.0, 0.0]);
        assert_eq!(t.status.stale_agents, 1);
        assert_eq!(t.status.stale_neighbors, 2);
    }
}
