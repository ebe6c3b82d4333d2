//! A running local swarm: the router, the world and one process per agent, each started
//! from a [`ProcSpec`] that is kept so any member can be stopped, killed or restarted the
//! same way (crash recovery in [`mission`](crate::mission), and fault injection).

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::Duration;

use anyhow::{bail, Context};

use crate::procs::{Proc, ProcSpec};
use crate::transport::Listener;

/// How long a radio bridge may take to exit after SIGTERM: it lands every airborne
/// vehicle first, for up to 15 s (`skein-crazyflie`'s own limit), plus a margin.
pub const RADIO_BRIDGE_GRACE: Duration = Duration::from_secs(20);

/// A member of the swarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Member {
    Router,
    World,
    /// The sensing service (`skein-sensing`, scenarios with `source = "vicon"`).
    Sensing,
    /// On hardware (`skein up --hardware`): the mocap bridge (`skein-natnet`, `skein-qtm`).
    MocapBridge,
    /// On hardware: radio bridge process `k` (`skein-crazyflie`), in the hardware file's order.
    RadioBridge(u32),
    Agent(u32),
}

impl fmt::Display for Member {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Member::Router => f.write_str("router"),
            Member::World => f.write_str("world"),
            Member::Sensing => f.write_str("sensing service"),
            Member::MocapBridge => f.write_str("mocap bridge"),
            Member::RadioBridge(k) => write!(f, "radio bridge {k}"),
            Member::Agent(i) => write!(f, "agent {i}"),
        }
    }
}

/// How every member is started.
#[derive(Debug, Clone)]
pub struct SwarmPlan {
    /// Logs go here, one file per member.
    pub run_dir: PathBuf,
    pub router: ProcSpec,
    /// Where the router accepts connections (TCP or a Unix socket), to wait for it before
    /// starting the others (they would wait by themselves, but retrying costs up to a
    /// retry period).
    pub router_addr: Option<Listener>,
    /// The simulated world; `None` on hardware, where the bridges take its place.
    pub world: Option<ProcSpec>,
    /// The sensing service, when the scenario has one.
    pub sensing: Option<ProcSpec>,
    /// On hardware: the mocap bridge, if the launcher starts one.
    pub mocap_bridge: Option<ProcSpec>,
    /// On hardware: the radio bridges.
    pub radio_bridges: Vec<ProcSpec>,
    pub agents: Vec<ProcSpec>,
}

/// A member that ended.
#[derive(Debug)]
pub struct Exit {
    pub who: Member,
    pub status: ExitStatus,
    pub log: PathBuf,
    /// Ended by [`Swarm::kill`] (a deliberate fault), not on its own.
    pub intended: bool,
}

struct Slot {
    proc: Proc,
    /// The exit has been handed out by [`Swarm::exited`].
    reported: bool,
    intended: bool,
}

pub struct Swarm {
    plan: SwarmPlan,
    slots: BTreeMap<Member, Slot>,
    /// Restarts per member.
    pub restarts: BTreeMap<Member, u32>,
}

impl Swarm {
    /// Start the router, wait until it listens, then start the world and the agents.
    pub async fn start(plan: SwarmPlan) -> anyhow::Result<Swarm> {
        let mut swarm = Swarm::start_router(plan).await?;
        swarm.start_members()?;
        Ok(swarm)
    }

    /// Only the router, until it listens: whoever must be on the bus before the mission
    /// starts (the observer, to record step 0) connects now, then [`Self::start_members`].
    pub async fn start_router(plan: SwarmPlan) -> anyhow::Result<Swarm> {
        let mut swarm = Swarm {
            plan,
            slots: BTreeMap::new(),
            restarts: BTreeMap::new(),
        };
        swarm.spawn_router(false)?;
        swarm.router_ready().await?;
        Ok(swarm)
    }

    /// The world (or on hardware the mocap bridge), the sensing service (if any), the
    /// radio bridges (hardware) and the agents.
    pub fn start_members(&mut self) -> anyhow::Result<()> {
        let mut members = Vec::new();
        if self.plan.world.is_some() {
            members.push(Member::World);
        }
        if self.plan.mocap_bridge.is_some() {
            members.push(Member::MocapBridge);
        }
        if self.plan.sensing.is_some() {
            members.push(Member::Sensing);
        }
        members.extend((0..self.plan.radio_bridges.len() as u32).map(Member::RadioBridge));
        members.extend((0..self.plan.agents.len() as u32).map(Member::Agent));
        for m in members {
            let proc = self
                .spec(m)
                .spawn(&self.plan.run_dir)
                .with_context(|| format!("starting the {m}"))?;
            self.slots.insert(
                m,
                Slot {
                    proc,
                    reported: false,
                    intended: false,
                },
            );
        }
        Ok(())
    }

    fn spawn_router(&mut self, again: bool) -> anyhow::Result<()> {
        let spec = &self.plan.router;
        let proc = if again {
            spec.respawn(&self.plan.run_dir)
        } else {
            spec.spawn(&self.plan.run_dir)
        }
        .context("starting the router")?;
        self.slots.insert(
            Member::Router,
            Slot {
                proc,
                reported: false,
                intended: false,
            },
        );
        Ok(())
    }

    /// Wait (up to 10 s) until the router accepts connections; fail if it exits first.
    async fn router_ready(&mut self) -> anyhow::Result<()> {
        let Some(addr) = self.plan.router_addr.clone() else {
            return Ok(());
        };
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            if addr.accepts().await {
                return Ok(());
            }
            if !self.running(Member::Router) {
                bail!(
                    "the router exited at start-up:\n{}",
                    self.log_tail(Member::Router, 10)
                );
            }
            if std::time::Instant::now() > deadline {
                bail!("the router does not accept connections on {addr} after 10 s");
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    pub fn agents(&self) -> usize {
        self.plan.agents.len()
    }

    pub fn spec(&self, who: Member) -> &ProcSpec {
        match who {
            Member::Router => &self.plan.router,
            Member::World => self.plan.world.as_ref().expect("the swarm has a world"),
            Member::Sensing => self
                .plan
                .sensing
                .as_ref()
                .expect("the swarm has a sensing service"),
            Member::MocapBridge => self
                .plan
                .mocap_bridge
                .as_ref()
                .expect("the swarm has a mocap bridge"),
            Member::RadioBridge(k) => &self.plan.radio_bridges[k as usize],
            Member::Agent(i) => &self.plan.agents[i as usize],
        }
    }

    pub fn log(&self, who: Member) -> PathBuf {
        self.plan.run_dir.join(format!("{}.log", self.spec(who).name))
    }

    pub fn pid(&self, who: Member) -> Option<u32> {
        self.slots.get(&who).and_then(|s| s.proc.pid())
    }

    /// Still running?
    pub fn running(&mut self, who: Member) -> bool {
        self.slots
            .get_mut(&who)
            .is_some_and(|s| s.proc.try_status().is_none())
    }

    /// Send a signal (SIGSTOP to freeze, SIGCONT to resume, ...).
    pub fn signal(&mut self, who: Member, sig: i32) {
        if let Some(s) = self.slots.get_mut(&who) {
            s.proc.signal(sig);
        }
    }

    /// Kill with SIGKILL as a deliberate fault: [`exited`](Self::exited) reports it as
    /// intended, so the mission does not treat it as a crash.
    pub fn kill(&mut self, who: Member) {
        if let Some(s) = self.slots.get_mut(&who) {
            s.intended = true;
            s.proc.signal(libc::SIGKILL);
        }
    }

    /// Stop the member (politely, then by force) if it runs, and start it again with the
    /// same arguments, appending to its log. A router is waited for until it listens.
    pub async fn restart(&mut self, who: Member) -> anyhow::Result<()> {
        if let Some(s) = self.slots.get_mut(&who) {
            s.proc.stop(Duration::from_secs(2)).await;
        }
        if who == Member::Router {
            self.spawn_router(true)?;
            *self.restarts.entry(who).or_insert(0) += 1;
            return self.router_ready().await;
        }
        let proc = self
            .spec(who)
            .respawn(&self.plan.run_dir)
            .with_context(|| format!("restarting the {who}"))?;
        self.restarted(who, proc);
        Ok(())
    }

    /// `proc` is `who`'s new life.
    fn restarted(&mut self, who: Member, proc: Proc) {
        self.slots.insert(
            who,
            Slot {
                proc,
                reported: false,
                intended: false,
            },
        );
        *self.restarts.entry(who).or_insert(0) += 1;
    }

    /// Start agent `who` again (after a deliberate kill) under another log name, e.g.
    /// `agent-2-restart-1`, so the first life's log is kept as it was.
    pub fn restart_as(&mut self, who: Member, name: &str) -> anyhow::Result<()> {
        let mut spec = self.spec(who).clone();
        spec.name = name.to_owned();
        let proc = spec
            .spawn(&self.plan.run_dir)
            .with_context(|| format!("restarting the {who}"))?;
        self.restarted(who, proc);
        Ok(())
    }

    /// Members that ended since the last call (each exit reported once).
    pub fn exited(&mut self) -> Vec<Exit> {
        let mut out = Vec::new();
        for (who, s) in &mut self.slots {
            if s.reported {
                continue;
            }
            if let Some(status) = s.proc.try_status() {
                s.reported = true;
                out.push(Exit {
                    who: *who,
                    status,
                    log: s.proc.log.clone(),
                    intended: s.intended,
                });
            }
        }
        out
    }

    /// The world's exit status, once it has ended.
    pub fn world_status(&mut self) -> Option<ExitStatus> {
        self.slots.get_mut(&Member::World)?.proc.try_status()
    }

    pub fn log_tail(&self, who: Member, lines: usize) -> String {
        self.slots
            .get(&who)
            .map(|s| s.proc.log_tail(lines))
            .unwrap_or_default()
    }

    /// Stop one member (SIGTERM, then SIGKILL after `grace`).
    pub async fn stop(&mut self, who: Member, grace: Duration) {
        if let Some(s) = self.slots.get_mut(&who) {
            s.intended = true;
            s.proc.stop(grace).await;
        }
    }

    /// Stop everything: on hardware the radio bridges first, while the mocap and the
    /// agents still run (a bridge lands its airborne vehicles before it exits, up to 15 s,
    /// and needs the mocap to see them down); then agents and world (they say goodbye over
    /// the bus), the router last.
    pub async fn shutdown(&mut self, grace: Duration) {
        let bridges: Vec<Member> = (0..self.plan.radio_bridges.len() as u32)
            .map(Member::RadioBridge)
            .collect();
        for m in &bridges {
            if let Some(s) = self.slots.get_mut(m) {
                s.intended = true;
                s.proc.signal(libc::SIGTERM);
            }
        }
        for m in &bridges {
            self.stop(*m, grace.max(RADIO_BRIDGE_GRACE)).await;
        }
        let mut order: Vec<Member> = self
            .slots
            .keys()
            .copied()
            .filter(|m| matches!(m, Member::Agent(_)))
            .collect();
        if self.plan.sensing.is_some() {
            order.push(Member::Sensing);
        }
        if self.plan.mocap_bridge.is_some() {
            order.push(Member::MocapBridge);
        }
        if self.plan.world.is_some() {
            order.push(Member::World);
        }
        // SIGTERM to all agents at once, then wait: N agents do not cost N x grace.
        for m in &order {
            if let Some(s) = self.slots.get_mut(m) {
                s.intended = true;
                s.proc.signal(libc::SIGTERM);
            }
        }
        for m in &order {
            self.stop(*m, grace).await;
        }
        self.stop(Member::Router, grace).await;
    }
}
