//! The lock-step protocol as a state machine, without the bus and without a clock of its
//! own: events go in (measurements sent, answers, the sensing service's tick, liveliness,
//! the passing of time), decisions come out (apply this command, re-send to these agents,
//! the step is complete, the step is late). The world process ([`crate::node`]) turns bus
//! events into calls here and carries out the decisions; the in-process mode
//! (`skein-harness`) drives the very same machine with its controllers called directly.
//!
//! One step k:
//! - direct sensing: the world delivered measurement k to some agents ([`Lockstep::begin`]
//!   with the sequence number each answer must echo); it waits for their answers;
//! - vicon: the world sent frames and a tick; the sensing service's [`SensingTick`] says
//!   which agents it measured ([`Lockstep::sensing_tick`]); until then the agents owed are
//!   unknown, and an answer that overtakes the tick is kept as *early*.
//!
//! The rules, each with a unit test below:
//! - only an answer to step k from a live agent that owes one counts, once;
//! - an answer that overtakes the sensing tick is kept, and applied once the tick says it
//!   is owed;
//! - a stale-watchdog answer (the agent lost its measurements for 0.2 s of *wall* time)
//!   counts only while a scripted sensing stall paces the world in real time: otherwise
//!   acting on it would make a run depend on the machine's load;
//! - an agent that is not alive owes nothing (a dead agent never stalls the swarm); one
//!   that comes back owes answers again from the next step it is measured in;
//! - while answers are owed, re-send every `resend_after` (a message or its answer was
//!   lost); at `step_timeout` give up on the step and mark it late.
//!
//! Nothing here reads a clock: `now` is passed in, so a test can play any timing.

use std::time::Duration;

use skein_protocol::{cmd_flags, CmdVel, SensingTick};

/// What the world must do next for the current step.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Every answer owed has arrived (or none was owed): advance.
    Complete,
    /// Answers are owed: wait for events until `until` (then poll again).
    Wait { until: Duration },
    /// Answers are owed and overdue: send the same bytes again (and then wait).
    Resend(Resend),
    /// The step deadline passed with answers still owed: advance without them.
    Late { owed: Vec<u32> },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Resend {
    /// Direct sensing: these agents' measurements again.
    Measurements(Vec<u32>),
    /// Vicon: the tick again, naming the agents still owed (empty: the sensing service's
    /// own answer was lost, so it re-sends everything).
    Tick(Vec<u32>),
}

/// The protocol's state across steps: who is alive, and the step under way.
#[derive(Debug, Clone)]
pub struct Lockstep {
    n: usize,
    vicon: bool,
    resend_after: Duration,
    step_timeout: Duration,
    alive: Vec<bool>,
    sensing_alive: bool,
    round: Round,
    /// Re-sends so far (each [`Decision::Resend`]).
    pub resent: u64,
    /// Steps given up at the deadline.
    pub late: u64,
}

#[derive(Debug, Clone)]
struct Round {
    k: u64,
    /// `expect[i]`: the sequence number agent i's answer must echo (`None`: nothing was
    /// delivered to it, so nothing is waited for); `None` as a whole while not known (vicon,
    /// before the sensing tick).
    expect: Option<Vec<Option<u64>>>,
    answered: Vec<bool>,
    /// Vicon: answers for step k that arrived before the sensing tick.
    early: Vec<Option<CmdVel>>,
    last_send: Duration,
    deadline: Duration,
}

impl Lockstep {
    /// `vicon`: the agents are measured by the sensing service, which says whom it measured.
    pub fn new(n: usize, vicon: bool, resend_after: Duration, step_timeout: Duration) -> Lockstep {
        Lockstep {
            n,
            vicon,
            resend_after,
            step_timeout,
            alive: vec![false; n],
            sensing_alive: false,
            round: Round {
                k: 0,
                expect: Some(vec![None; n]),
                answered: vec![false; n],
                early: vec![None; n],
                last_send: Duration::ZERO,
                deadline: Duration::ZERO,
            },
            resent: 0,
            late: 0,
        }
    }

    /// An agent's liveliness changed. Returns whether that is news. Ids past the swarm are
    /// ignored.
    pub fn set_alive(&mut self, id: u32, alive: bool) -> bool {
        match self.alive.get_mut(id as usize) {
            Some(a) if *a != alive => {
                *a = alive;
                true
            }
            _ => false,
        }
    }

    pub fn is_alive(&self, id: u32) -> bool {
        self.alive.get(id as usize).copied().unwrap_or(false)
    }

    pub fn alive_count(&self) -> usize {
        self.alive.iter().filter(|a| **a).count()
    }

    /// The sensing service's liveliness changed. Returns whether that is news.
    pub fn set_sensing_alive(&mut self, alive: bool) -> bool {
        std::mem::replace(&mut self.sensing_alive, alive) != alive
    }

    pub fn sensing_alive(&self) -> bool {
        self.sensing_alive
    }

    /// Step `k`'s sensor data has just been sent (at `now`). Direct sensing passes
    /// `expect`, the sequence number each agent's answer must echo; vicon passes `None`
    /// (the sensing tick will say).
    pub fn begin(&mut self, k: u64, expect: Option<Vec<Option<u64>>>, now: Duration) {
        debug_assert!(expect.as_ref().is_none_or(|e| e.len() == self.n));
        let r = &mut self.round;
        r.k = k;
        r.expect = expect;
        r.answered.iter_mut().for_each(|a| *a = false);
        r.early.iter_mut().for_each(|e| *e = None);
        r.last_send = now;
        r.deadline = now + self.step_timeout;
    }

    /// The step under way.
    pub fn step(&self) -> u64 {
        self.round.k
    }

    /// Whom this step waits for, once known.
    pub fn expected(&self) -> Option<&[Option<u64>]> {
        self.round.expect.as_deref()
    }

    fn owes(&self, i: usize) -> bool {
        let r = &self.round;
        r.expect.as_ref().is_some_and(|e| e[i].is_some()) && self.alive[i] && !r.answered[i]
    }

    /// The agents that still owe an answer to this step.
    pub fn owed(&self) -> Vec<u32> {
        (0..self.n).filter(|&i| self.owes(i)).map(|i| i as u32).collect()
    }

    fn pending(&self) -> bool {
        (self.vicon && self.sensing_alive && self.round.expect.is_none()) || (0..self.n).any(|i| self.owes(i))
    }

    /// An agent's answer. Returns the command to hand to its vehicle, if it is one.
    /// `paced`: a scripted sensing stall paces the world in real time now, so an agent's
    /// stale-watchdog verdict means something (see the module doc).
    pub fn answer(&mut self, c: &CmdVel, paced: bool) -> Option<CmdVel> {
        let i = c.agent as usize;
        if i >= self.n {
            return None;
        }
        let stale = c.flags & cmd_flags::STALE != 0;
        let r = &mut self.round;
        let owed = r.expect.as_ref().and_then(|e| e[i]);
        if !stale && Some(c.seq) == owed {
            // Only the first answer to step k counts (a re-sent measurement is answered
            // again with the same command).
            return (!std::mem::replace(&mut r.answered[i], true)).then_some(*c);
        }
        if stale && paced {
            return Some(*c);
        }
        if !stale && r.expect.is_none() && c.seq == r.k {
            // Overtook the sensing tick: keep it until the tick says it is owed.
            r.early[i] = Some(*c);
        }
        // Anything else is a leftover from an earlier step.
        None
    }

    /// The sensing service's tick. For this step (and the first such tick), it fixes whom
    /// the step waits for, and returns the early answers that are now owed, to apply.
    /// Returns `None` for a tick of another step or a repeated one.
    pub fn sensing_tick(&mut self, t: &SensingTick) -> Option<Vec<CmdVel>> {
        let r = &mut self.round;
        if t.step != r.k || r.expect.is_some() {
            return None;
        }
        // The sensing service measured these agents for step k: each measurement carries
        // seq = k.
        let mut e = vec![None; self.n];
        for &a in &t.measured {
            if let Some(x) = e.get_mut(a as usize) {
                *x = Some(r.k);
            }
        }
        let mut apply = Vec::new();
        for (i, slot) in r.early.iter_mut().enumerate() {
            if let Some(c) = slot.take() {
                if e[i] == Some(c.seq) && !r.answered[i] {
                    r.answered[i] = true;
                    apply.push(c);
                }
            }
        }
        r.expect = Some(e);
        Some(apply)
    }

    /// What to do now.
    pub fn poll(&mut self, now: Duration) -> Decision {
        if !self.pending() {
            return Decision::Complete;
        }
        if now >= self.round.deadline {
            self.late += 1;
            return Decision::Late { owed: self.owed() };
        }
        if now.saturating_sub(self.round.last_send) >= self.resend_after {
            self.round.last_send = now;
            self.resent += 1;
            let owed = self.owed();
            return Decision::Resend(if self.vicon {
                Resend::Tick(if self.round.expect.is_none() {
                    Vec::new()
                } else {
                    owed
                })
            } else {
                Resend::Measurements(owed)
            });
        }
        Decision::Wait {
            until: self.round.deadline.min(self.round.last_send + self.resend_after),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::SensingStatus;

    const RESEND: Duration = Duration::from_millis(25);
    const TIMEOUT: Duration = Duration::from_secs(2);

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    fn cmd(agent: u32, seq: u64) -> CmdVel {
        CmdVel {
            agent,
            seq,
            stamp_ns: 0,
            vel: [0.1, 0.0, 0.0],
            flags: 0,
        }
    }

    fn stale(agent: u32, seq: u64) -> CmdVel {
        CmdVel {
            flags: cmd_flags::STALE,
            vel: [0.0; 3],
            ..cmd(agent, seq)
        }
    }

    /// Three agents, all alive, direct sensing, step `k` delivered to all at t = 0.
    fn direct(k: u64) -> Lockstep {
        let mut l = Lockstep::new(3, false, RESEND, TIMEOUT);
        for i in 0..3 {
            l.set_alive(i, true);
        }
        l.begin(k, Some(vec![Some(k); 3]), ms(0));
        l
    }

    fn tick(step: u64, measured: Vec<u32>) -> SensingTick {
        SensingTick {
            step,
            measured,
            status: SensingStatus::default(),
        }
    }

    #[test]
    fn completes_when_every_owed_answer_is_in() {
        let mut l = direct(7);
        assert!(matches!(l.poll(ms(1)), Decision::Wait { .. }));
        for i in 0..3 {
            assert_eq!(l.answer(&cmd(i, 7), false), Some(cmd(i, 7)));
        }
        assert_eq!(l.poll(ms(2)), Decision::Complete);
    }

    #[test]
    fn a_repeated_answer_counts_once() {
        let mut l = direct(7);
        assert!(l.answer(&cmd(0, 7), false).is_some());
        assert_eq!(l.answer(&cmd(0, 7), false), None, "applied twice");
        assert_eq!(l.owed(), vec![1, 2]);
    }

    #[test]
    fn a_leftover_from_an_earlier_step_is_ignored() {
        let mut l = direct(7);
        assert_eq!(l.answer(&cmd(0, 6), false), None);
        assert_eq!(l.owed(), vec![0, 1, 2]);
    }

    #[test]
    fn a_lost_answer_is_chased_by_resending_then_the_step_is_late() {
        let mut l = direct(7);
        l.answer(&cmd(0, 7), false);
        l.answer(&cmd(1, 7), false);
        // Not yet overdue: wait until the re-send is due.
        assert_eq!(l.poll(ms(10)), Decision::Wait { until: ms(25) });
        assert_eq!(l.poll(ms(25)), Decision::Resend(Resend::Measurements(vec![2])));
        // The next re-send counts from this one.
        assert_eq!(l.poll(ms(30)), Decision::Wait { until: ms(50) });
        assert_eq!(l.resent, 1);
        assert_eq!(l.poll(TIMEOUT), Decision::Late { owed: vec![2] });
        assert_eq!(l.late, 1);
    }

    #[test]
    fn the_wait_never_passes_the_deadline() {
        let mut l = Lockstep::new(1, false, Duration::from_secs(5), ms(100));
        l.set_alive(0, true);
        l.begin(0, Some(vec![Some(0)]), ms(0));
        assert_eq!(l.poll(ms(1)), Decision::Wait { until: ms(100) });
    }

    #[test]
    fn a_dead_agent_owes_nothing_and_a_restarted_one_owes_again() {
        let mut l = direct(3);
        l.answer(&cmd(0, 3), false);
        l.answer(&cmd(1, 3), false);
        assert!(l.set_alive(2, false));
        assert_eq!(l.poll(ms(1)), Decision::Complete, "waited for a dead agent");
        // Restarted: owes the steps it is measured in from now on.
        assert!(l.set_alive(2, true));
        l.begin(4, Some(vec![Some(4); 3]), ms(2));
        assert_eq!(l.owed(), vec![0, 1, 2]);
        assert!(!l.set_alive(2, true), "no news");
        assert!(!l.set_alive(9, true), "not a vehicle of this swarm");
    }

    #[test]
    fn an_agent_not_measured_owes_nothing() {
        let mut l = Lockstep::new(3, false, RESEND, TIMEOUT);
        for i in 0..3 {
            l.set_alive(i, true);
        }
        l.begin(5, Some(vec![Some(5), None, Some(5)]), ms(0));
        assert_eq!(l.owed(), vec![0, 2]);
        // Its answer to a measurement it never got (a forgery or a leftover) is ignored.
        assert_eq!(l.answer(&cmd(1, 5), false), None);
    }

    #[test]
    fn a_stale_verdict_counts_only_while_paced() {
        let mut l = direct(7);
        assert_eq!(
            l.answer(&stale(0, 6), false),
            None,
            "acted on wall-clock staleness"
        );
        assert_eq!(l.answer(&stale(0, 6), true), Some(stale(0, 6)));
        // It answers nothing: agent 0 still owes step 7.
        assert_eq!(l.owed(), vec![0, 1, 2]);
        // Not even one that echoes the step.
        assert_eq!(l.answer(&stale(1, 7), false), None);
    }

    #[test]
    fn unknown_agents_are_ignored() {
        let mut l = direct(1);
        assert_eq!(l.answer(&cmd(99, 1), false), None);
    }

    #[test]
    fn vicon_waits_for_the_sensing_tick_then_its_agents() {
        let mut l = Lockstep::new(3, true, RESEND, TIMEOUT);
        for i in 0..3 {
            l.set_alive(i, true);
        }
        l.set_sensing_alive(true);
        l.begin(4, None, ms(0));
        assert!(
            matches!(l.poll(ms(1)), Decision::Wait { .. }),
            "must wait for the tick"
        );
        // The service's answer was lost: the tick goes again, naming nobody (everything).
        assert_eq!(l.poll(ms(25)), Decision::Resend(Resend::Tick(vec![])));
        assert_eq!(l.sensing_tick(&tick(4, vec![0, 2])), Some(vec![]));
        assert_eq!(l.owed(), vec![0, 2]);
        // A second copy of the tick changes nothing.
        assert_eq!(l.sensing_tick(&tick(4, vec![0, 1, 2])), None);
        // A tick of another step is not this step's.
        assert_eq!(l.sensing_tick(&tick(3, vec![1])), None);
        l.answer(&cmd(0, 4), false);
        assert_eq!(l.poll(ms(50)), Decision::Resend(Resend::Tick(vec![2])));
        l.answer(&cmd(2, 4), false);
        assert_eq!(l.poll(ms(51)), Decision::Complete);
    }

    #[test]
    fn an_early_answer_is_kept_until_the_tick_says_it_is_owed() {
        let mut l = Lockstep::new(3, true, RESEND, TIMEOUT);
        for i in 0..3 {
            l.set_alive(i, true);
        }
        l.set_sensing_alive(true);
        l.begin(4, None, ms(0));
        // Answers overtake the tick (they take different paths through the router).
        assert_eq!(l.answer(&cmd(0, 4), false), None);
        assert_eq!(l.answer(&cmd(1, 4), false), None);
        // Agent 1 was not measured after all (say, its body was occluded): its early
        // answer is not applied.
        assert_eq!(l.sensing_tick(&tick(4, vec![0, 2])), Some(vec![cmd(0, 4)]));
        assert_eq!(l.owed(), vec![2]);
        // Agent 0's answer again (re-sent) is not applied twice.
        assert_eq!(l.answer(&cmd(0, 4), false), None);
    }

    #[test]
    fn vicon_without_a_sensing_service_does_not_wait() {
        let mut l = Lockstep::new(2, true, RESEND, TIMEOUT);
        l.set_alive(0, true);
        l.begin(0, None, ms(0));
        assert_eq!(l.poll(ms(0)), Decision::Complete);
    }
}
