//! Follower j's protocol as a sans-IO machine ([`FollowerMachine`]), with two policies
//! (`timing.mode`): lockstep (`lockstep.rs`: every step answered, in-links waited for, resume
//! from a checkpoint) and real time (`realtime.rs`: the newest measurement answered on the
//! newest in-link states). Shared: the controller and its in-links, run-time parameters, the
//! switching graph, the messages, repeats of a step the plant says again.
//!
//! Layer: protocol.

use crate::control::controller::FollowerController;
use crate::control::law::LawParams;
use crate::control::links::InLinks;
use crate::protocol::ProtocolError;
use crate::scenario::{Mode, Scenario};
use mas_msgs::machine::{Machine, Nanos};
use mas_msgs::{AgentState, Control, ControllerState};
use std::collections::VecDeque;

mod events;
pub mod inbox;
mod links;
mod lockstep;
mod realtime;
#[cfg(test)]
mod realtime_tests;
#[cfg(test)]
mod tests;

use lockstep::Phase;

pub use events::{FollowerAction, FollowerCheckpoint, FollowerEvent, FollowerSetup, Links, StepTimes};
pub use inbox::{Channel, Inbox, Src};
pub use links::{follow_graph, messages};

/// A follower this many steps behind the plant or less integrates over the gap; further behind
/// it re-initialises its filter and estimates as a restarted one does.
pub const MAX_CATCH_UP: u64 = 20;

/// How long a follower left far behind reads its backlog before it picks the current step [ns].
pub const RESYNC: Nanos = 50_000_000;

/// At most one repeat of our step per this long [ns], when the plant says a step again.
pub const REPEAT_EVERY: Nanos = 100_000_000;

/// How long ahead of a switch (in simulated time) a follower subscribes to its new
/// in-neighbours: in real time a new link delivers only once discovery has matched it (a few
/// ms, more under load), and until then it is left out. Lockstep does not need it (the writers
/// hand a new subscription the steps it missed, `mas_msgs::qos::state_writer`).
pub const AHEAD_S: f64 = 0.1;

/// [`AHEAD_S`] in steps of `dt`, at least one.
pub fn ahead(dt: f64) -> u64 {
    ((AHEAD_S / dt).ceil() as u64).max(1)
}

/// Follower j's protocol (pure: no I/O, no clock), lockstep or real time as `timing.mode` says.
pub struct FollowerMachine {
    sc: Scenario,
    mode: Mode,
    j: usize,
    agent: u32,
    keep: bool,
    ctrl: FollowerController,
    inbox: Inbox,
    links: InLinks,
    live: Links,
    /// Parameters set while a step is under way apply from the next measurement on.
    params: Option<(LawParams, Links)>,
    interval: usize,
    misses: u64,
    /// The last measurement step consumed, and the last step computed.
    pos: Option<u64>,
    computed: Option<u64>,
    resynced: bool,
    stale_skipped: u64,
    steps_done: u64,
    phase: Phase,
    /// The measurement and in-link wants of the step under way.
    x: Vec<f64>,
    wants: Vec<(u32, Option<u64>)>,
    last_state: Option<AgentState>,
    last_control: Option<Control>,
    last_repeat: Option<Nanos>,
    out: VecDeque<FollowerAction>,
    started: bool,
    resume: Option<FollowerCheckpoint>,
    replay: Vec<ControllerState>,
    rt: realtime::Realtime,
}

impl FollowerMachine {
    /// Follower `setup.j` of `sc`, subscribed to the sources of step 0 (or of the checkpoint's
    /// step: the driver subscribes as [`FollowerMachine::sources`] says). Real time does not
    /// resume from a checkpoint.
    pub fn new(sc: &Scenario, setup: FollowerSetup) -> Result<Self, ProtocolError> {
        let j = setup.j;
        let mode = sc.timing.mode;
        if mode == Mode::Realtime && setup.resume.is_some() {
            return Err(ProtocolError::Checkpoint(
                "real time does not resume from a checkpoint".into(),
            ));
        }
        let timing = &sc.timing;
        let ctrl = FollowerController::new(sc.controller_config(j));
        let from = setup.resume.as_ref().map_or(0, |c| c.step);
        let sources = sc.graphs.sources(j, from, ahead(sc.dt));
        let mut inbox = Inbox::new(j, sc.n, &sources, timing.depth as u64, sc.divergence_bound);
        inbox.history = sc.graphs.switches();
        inbox.lag = sc.faults.max_delay(j as u32 + 1);
        inbox.last = timing.steps();
        inbox.set_absent_after(timing.absent_after, timing.waits_for_absent());
        let links = InLinks::new(ctrl.neighbours(), sc.graph.b[j] > 0.0, sc.n);
        let mut m = FollowerMachine {
            sc: sc.clone(),
            mode,
            j,
            agent: j as u32 + 1,
            keep: setup.keep_subscriptions,
            ctrl,
            inbox,
            links,
            live: Links::default(),
            params: None,
            interval: 0,
            misses: 0,
            pos: None,
            computed: None,
            resynced: false,
            stale_skipped: 0,
            steps_done: 0,
            phase: Phase::Measure {
                want: 0,
                deadline: 0,
                waited: 0,
            },
            x: Vec::new(),
            wants: Vec::new(),
            last_state: None,
            last_control: None,
            last_repeat: None,
            out: VecDeque::new(),
            started: false,
            resume: setup.resume,
            replay: setup.replay,
            rt: realtime::Realtime::new(timing.dt),
        };
        if let Some(cp) = m.resume.clone() {
            m.restore(cp)?;
        }
        Ok(m)
    }

    /// The sources the driver subscribes to before the first event.
    pub fn sources(&self) -> Vec<u32> {
        self.inbox.links.iter().map(|c| c.agent).collect()
    }

    /// Everything received and rejected so far.
    pub fn rejections(&self) -> &mas_msgs::validate::Rejections {
        &self.inbox.rejections
    }

    /// How many controller states of its journal a resumed follower will say again.
    pub fn replay_len(&self) -> usize {
        let at = self.resume.as_ref().map_or(0, |c| c.step);
        self.replay.iter().filter(|cs| cs.step < at).count()
    }

    pub fn deadline_misses(&self) -> u64 {
        self.misses
    }

    fn restore(&mut self, cp: FollowerCheckpoint) -> Result<(), ProtocolError> {
        let bad = |e: String| ProtocolError::Checkpoint(e);
        self.ctrl.restore(&cp.memory).map_err(bad)?;
        self.follow_graph(cp.step);
        self.out.clear(); // subscriptions of that step are made by the driver from `sources`
        let count = self.links.sources().len();
        if cp.held.len() != count || cp.state.agent != self.agent || cp.control.agent != self.agent {
            return Err(bad(format!(
                "held: expected {count} in-links of follower {}",
                self.agent
            )));
        }
        self.links.held = cp.held;
        self.misses = cp.deadline_misses;
        self.pos = Some(cp.step);
        self.computed = Some(cp.step);
        self.inbox.advance_past(cp.step);
        Ok(())
    }

    fn fail(&mut self, e: ProtocolError) {
        self.phase = Phase::Over;
        self.out.push_back(FollowerAction::Failed(e));
    }

    fn apply_params(&mut self) {
        let Some((law, links)) = self.params.take() else { return };
        if law != self.ctrl.config.law {
            tracing::info!("gains changed: mu1 = {}, mu2 = {}, mu3 = {}", law.mu1, law.mu2, law.mu3);
            self.ctrl.config.law = law;
        }
        if links != self.live {
            tracing::info!(dropped = ?links.dropped, policy = ?links.policy, "in-links changed");
            self.live = links;
        }
    }

    /// The plant repeats the measurement of step k, which we have answered (it was restarted,
    /// or it waits for a follower that was): our state and control of step k again, for a
    /// restarted node that missed them (receivers drop duplicates). At most every
    /// [`REPEAT_EVERY`].
    fn repeat_step(&mut self, now: Nanos, k: u64) {
        if self.last_repeat.is_some_and(|t| now < t + REPEAT_EVERY) {
            return;
        }
        let (Some(c), Some(st)) = (self.last_control.clone(), self.last_state.clone()) else {
            return;
        };
        if c.step != k || st.step != k {
            return;
        }
        self.last_repeat = Some(now);
        tracing::info!(
            step = k,
            "the plant repeated step {k}: sending our state and control of it again"
        );
        self.out.push_back(FollowerAction::PublishState(st));
        self.out.push_back(FollowerAction::PublishControl(c));
    }

    /// Before step k: [`follow_graph`], its subscriptions as actions.
    fn follow_graph(&mut self, k: u64) {
        let (added, removed) = follow_graph(
            &self.sc,
            self.j,
            self.keep,
            k,
            &mut self.inbox,
            &mut self.interval,
            &mut self.ctrl,
            &mut self.links,
        );
        self.out.extend(removed.iter().map(|&a| FollowerAction::Unsubscribe(a)));
        self.out.extend(added.iter().map(|&a| FollowerAction::Subscribe(a)));
    }
}

impl Machine for FollowerMachine {
    type Event = FollowerEvent;
    type Action = FollowerAction;

    fn handle(&mut self, now: Nanos, ev: FollowerEvent) {
        if self.phase == Phase::Over {
            return;
        }
        match ev {
            FollowerEvent::Undecodable { topic, error } => {
                self.inbox
                    .rejections
                    .reject_other(&topic, &format!("undecodable sample: {error}"));
            }
            FollowerEvent::Params { law, links } => self.params = Some((law, links)),
            ev => match self.mode {
                Mode::Lockstep => self.lockstep_sample(now, ev),
                Mode::Realtime => self.realtime_sample(now, ev),
            },
        }
    }

    fn handle_timeout(&mut self, now: Nanos) {
        match self.mode {
            Mode::Lockstep if self.started => self.on_timeout(now),
            Mode::Lockstep => {}
            Mode::Realtime => self.realtime_timeout(now),
        }
    }

    fn poll_action(&mut self, now: Nanos) -> Option<FollowerAction> {
        if self.out.is_empty() {
            match self.mode {
                Mode::Lockstep => self.progress(now),
                Mode::Realtime => self.realtime_progress(now),
            }
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Option<Nanos> {
        match (self.mode, self.phase) {
            (_, Phase::Over) => None,
            (Mode::Realtime, _) => self.realtime_deadline(),
            (_, Phase::Measure { deadline, .. } | Phase::Inputs { deadline, .. }) => Some(deadline),
            (_, Phase::Resync { until } | Phase::Ending { until }) => Some(until),
        }
    }
}
