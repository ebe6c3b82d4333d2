//! The sensing service's logic, without the bus: what it measures, when, and what it
//! answers a lock-step tick with. [`crate::node`] feeds it from Zenoh; the in-process mode
//! (`skein-harness`) feeds it directly. Both therefore measure the same thing from the same
//! frames with the same random draws, which is what makes the two modes agree bit for bit.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use skein_config::Scenario;
use skein_protocol::{MocapFrame, OperatorAction, OperatorCmd, Sensing, SensingStatus, SensingTick};

use crate::frames::frame_rotation;
use crate::measure::{MeasureOpts, RateGate};
use crate::nearby::NearbyRange;
use crate::steering::{into_frame, Steering};
use crate::tracker::Tracker;

pub struct SensingService {
    tracker: Tracker,
    /// `neighbors[i]`: whom agent i measures (its sensing-graph neighbours).
    neighbors: Vec<Vec<u32>>,
    opts: MeasureOpts,
    /// Every vehicle near an agent is reported for its collision avoidance.
    nearby: Option<NearbyRange>,
    /// Dropout draws: a stream of their own, seeded by the scenario.
    rng: ChaCha8Rng,
    gate: RateGate,
    /// Lock-step: the last step answered.
    last_step: Option<u64>,
    /// The operator's maneuvers (`[[maneuvers]]`): what goes out with each measurement.
    steering: Steering,
    /// Time of the last measurement: a live maneuver starts there.
    last_now_s: f64,
    /// `seq` of the last operator command taken in (the sender re-sends until the world
    /// acknowledges; a maneuver must run once).
    last_operator_seq: u64,
    /// Live maneuvers taken in and refused (`skein move`, ...).
    pub live_accepted: u64,
    pub live_refused: u64,
}

/// What a lock-step tick asks of the service.
#[derive(Debug, Clone, PartialEq)]
pub enum TickKind {
    /// A step not seen before: take in its frames and measure.
    New,
    /// The step just answered again: the world is missing an answer, so re-send it.
    Repeat,
    /// A step before the last one answered (a late duplicate): ignore it.
    Past,
}

impl SensingService {
    pub fn new(sc: &Scenario) -> SensingService {
        let n = sc.formation.n();
        let mut rng = ChaCha8Rng::seed_from_u64(sc.seed);
        rng.set_stream(3);
        SensingService {
            tracker: Tracker::new(n, &sc.mocap, &sc.sensing),
            neighbors: (0..n).map(|i| sc.sensing_neighbors(i)).collect(),
            // The service adds no noise of its own (config refuses sensing.noise_std here).
            opts: MeasureOpts::from_config(&sc.sensing),
            nearby: NearbyRange::for_avoidance(&sc.avoidance),
            rng,
            gate: RateGate::new(sc.sensing.rate_hz),
            last_step: None,
            steering: Steering::new(sc),
            last_now_s: 0.0,
            last_operator_seq: 0,
            live_accepted: 0,
            live_refused: 0,
        }
    }

    /// An operator command. Only maneuvers concern the sensing side (landing and e-stop
    /// belong to the vehicles' side): the maneuver joins the plan at the last measurement's
    /// time, so the next directives carry it. Refused: a reshape to a formation the agents
    /// have no gains for.
    pub fn operator(&mut self, cmd: &OperatorCmd) -> Result<(), String> {
        let OperatorAction::Maneuver(m) = &cmd.action else {
            return Ok(());
        };
        if cmd.seq <= self.last_operator_seq {
            return Ok(());
        }
        self.last_operator_seq = cmd.seq;
        match self.steering.push_live(m, self.last_now_s) {
            Ok(()) => {
                self.live_accepted += 1;
                Ok(())
            }
            Err(e) => {
                self.live_refused += 1;
                Err(e)
            }
        }
    }

    pub fn steering(&self) -> &Steering {
        &self.steering
    }

    pub fn n(&self) -> usize {
        self.neighbors.len()
    }

    pub fn status(&self) -> SensingStatus {
        self.tracker.status
    }

    /// A frame that could not be decoded.
    pub fn note_malformed(&mut self) {
        self.tracker.status.frames_malformed += 1;
    }

    /// Real time: take in a frame as it arrives (`recv_s` on this host's clock).
    pub fn ingest(&mut self, frame: &MocapFrame, recv_s: f64) {
        self.tracker.ingest(frame, recv_s);
    }

    /// Real time: every agent's measurement now.
    pub fn measure(&mut self, now_s: f64, seq: u64, stamp_ns: u64) -> Vec<Sensing> {
        self.last_now_s = now_s;
        let mut out = self.tracker.measure(
            now_s,
            seq,
            stamp_ns,
            &self.neighbors,
            &self.opts,
            self.nearby,
            &mut self.rng,
        );
        if self.steering.has_plan() {
            // The reference advances only on frames where every body is tracked: its
            // triggers judge the whole formation.
            let poses: Option<Vec<[f64; 3]>> = (0..self.n() as u32)
                .map(|i| self.tracker.pose(i, now_s).map(|p| p.pos))
                .collect();
            if let Some(p) = poses {
                self.steering.update(now_s, &p);
            }
            for s in &mut out {
                if let Some(me) = self.tracker.pose(s.agent, now_s) {
                    let frame = frame_rotation(&me.att, self.opts.frame);
                    s.directive = self
                        .steering
                        .directive(s.agent as usize, me.pos, into_frame(&frame));
                }
            }
        }
        out
    }

    /// Lock-step: how to treat a tick for `step`.
    pub fn classify(&self, step: u64) -> TickKind {
        match self.last_step {
            Some(l) if l == step => TickKind::Repeat,
            Some(l) if step < l => TickKind::Past,
            _ => TickKind::New,
        }
    }

    /// Lock-step, a new step: take in the step's frames at the step's time, measure if the
    /// sensing rate says so (each measurement carries `seq = step`), and say whom it
    /// measured. The world then waits for exactly those agents' commands.
    pub fn step<'a>(
        &mut self,
        step: u64,
        t_ns: u64,
        frames: impl IntoIterator<Item = &'a MocapFrame>,
    ) -> (Vec<Sensing>, SensingTick) {
        let now = t_ns as f64 * 1e-9;
        for f in frames {
            self.tracker.ingest(f, now);
        }
        let out = if self.gate.due(now) {
            self.measure(now, step, t_ns)
        } else {
            Vec::new()
        };
        self.last_step = Some(step);
        let tick = SensingTick {
            step,
            measured: out.iter().map(|s| s.agent).collect(),
            status: self.tracker.status,
        };
        (out, tick)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_new_then_repeated_then_past() {
        let dir = std::env::temp_dir().join(format!("skein-sensing-svc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("f.toml"),
            "name='l'\npoints=[[0,0,0],[1,0,0],[2,0,0]]\nedges=[[0,1],[1,2],[0,2]]\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("s.toml"),
            "formation='f.toml'\nduration_s=1\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0]]\n\
             [vehicle]\nmax_speed=0.5\nradius=0.1\n[sensing]\nsource='vicon'\n",
        )
        .unwrap();
        let sc = Scenario::load(&dir.join("s.toml")).unwrap();
        let mut svc = SensingService::new(&sc);
        assert_eq!(svc.classify(0), TickKind::New);
        // No frame yet: nobody can be measured, and the tick says so.
        let (out, tick) = svc.step(0, 0, []);
        assert!(out.is_empty());
        assert!(tick.measured.is_empty());
        assert_eq!(svc.classify(0), TickKind::Repeat);
        assert_eq!(svc.classify(1), TickKind::New);
        let (_, t1) = svc.step(1, 20_000_000, []);
        assert_eq!(t1.step, 1);
        assert_eq!(svc.classify(0), TickKind::Past);
    }
}
