//! Follower j's lockstep protocol as a sans-IO machine ([`FollowerMachine`]): one step per
//! measurement of the plant (the clock master), in-links waited for up to the deadline, absent
//! sources under `timing.on_absent`, repeats of a step the plant says again, catch-up after a
//! few steps missed, a fresh start when far behind, resume from a checkpoint.
//!
//! Layer: protocol.

use crate::control::controller::FollowerController;
use crate::control::law::LawParams;
use crate::control::links::InLinks;
use crate::protocol::ProtocolError;
use crate::scenario::Scenario;
use mas_msgs::machine::{nanos, Machine, Nanos};
use mas_msgs::{topics, AgentState, Control, Time};
use std::collections::VecDeque;

mod events;
pub mod inbox;
mod links;
#[cfg(test)]
mod tests;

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

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Waiting for a measurement of step `want` or later; `waited` in silent deadlines.
    Measure {
        want: u64,
        deadline: Nanos,
        waited: Nanos,
    },
    /// Far behind: reading the backlog until `until`.
    Resync {
        until: Nanos,
    },
    /// Waiting for step k's in-links.
    Inputs {
        k: u64,
        began: Nanos,
        deadline: Nanos,
        meas_recv: Nanos,
    },
    Over,
}

/// Follower j's lockstep protocol (pure: no I/O, no clock).
pub struct FollowerMachine {
    sc: Scenario,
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
}

impl FollowerMachine {
    /// Follower `setup.j` of `sc`, subscribed to the sources of step 0 (or of the checkpoint's
    /// step: the driver subscribes as [`FollowerMachine::sources`] says).
    pub fn new(sc: &Scenario, setup: FollowerSetup) -> Result<Self, ProtocolError> {
        let j = setup.j;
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

    /// The first poll: a resumed follower says its checkpointed step again (the previous
    /// incarnation may have died before all of it went out; receivers drop what they have).
    fn start(&mut self, now: Nanos) {
        self.started = true;
        self.phase = self.measure_phase(now);
        if let Some(cp) = self.resume.take() {
            self.last_state = Some(cp.state.clone());
            self.last_control = Some(cp.control.clone());
            self.out.push_back(FollowerAction::PublishState(cp.state));
            self.out.push_back(FollowerAction::PublishControl(cp.control));
            self.out
                .push_back(FollowerAction::PublishControllerState(cp.controller_state));
        }
    }

    fn measure_phase(&self, now: Nanos) -> Phase {
        Phase::Measure {
            want: self.pos.map_or(0, |k| k + 1),
            deadline: now + self.deadline(),
            waited: 0,
        }
    }

    fn deadline(&self) -> Nanos {
        nanos(self.sc.timing.deadline())
    }

    fn fail(&mut self, e: ProtocolError) {
        self.phase = Phase::Over;
        self.out.push_back(FollowerAction::Failed(e));
    }

    /// Without the plant (the clock master) there is no step to compute: how long to wait for it.
    fn plant_gone_after(&self) -> Nanos {
        let t = &self.sc.timing;
        nanos(t.silence_limit(
            std::time::Duration::from_secs_f64((t.deadline_ms / 1e3 * 20.0).max(10.0)) + t.discovery_timeout(),
        ))
    }

    /// Runs the protocol at `now` until it must wait.
    fn progress(&mut self, now: Nanos) {
        if !self.started {
            self.start(now);
        }
        loop {
            let before = self.phase;
            match self.phase {
                Phase::Measure { want, .. } => {
                    if self.inbox.newest_measurement().is_some_and(|s| s >= want) {
                        self.took_measurement(now, want);
                    }
                }
                Phase::Resync { until } => {
                    if now >= until {
                        // the newest measurement now, at least the one that sent us here (which
                        // may be the run's last: waiting for a newer one would wait for ever)
                        self.resynced = true;
                        let s = self.pos.unwrap_or(0);
                        self.phase = Phase::Measure {
                            want: s,
                            deadline: now + self.deadline(),
                            waited: 0,
                        };
                    }
                }
                Phase::Inputs { k, meas_recv, .. } => {
                    if self.inbox.inputs_ready(&self.wants) {
                        self.answer(now, k, meas_recv);
                    }
                }
                Phase::Over => return,
            }
            if self.phase == before {
                return;
            }
        }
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

    /// A measurement of step `want` or later is in: pick the step to answer.
    fn took_measurement(&mut self, now: Nanos, want: u64) {
        self.apply_params();
        let timing = &self.sc.timing;
        let last = timing.steps();
        let waits = timing.waits_for_absent();
        // measurement s exists only once the plant has finished step s-1, so the newest one is
        // where the run is; one that waited longer than the deadline to reach us is of no use
        // (the plant has given up on that step): a stopped or starved follower skips its backlog
        // (under on_absent = "wait" the plant waits for us: nothing is ever skipped)
        let s = self.inbox.newest_measurement().unwrap_or(want);
        self.pos = Some(s);
        if !waits && self.inbox.meas_age_ns > self.deadline() as i64 && s < last {
            self.stale_skipped += s + 1 - want;
            self.inbox.advance_past(s);
            self.phase = self.measure_phase(now);
            return;
        }
        if self.stale_skipped > 0 {
            tracing::warn!(
                skipped = self.stale_skipped,
                step = s,
                "skipped measurements older than the deadline"
            );
            self.stale_skipped = 0;
        }
        match self.computed {
            Some(c) if s <= c + 1 => {}
            Some(c) if s <= c + 1 + MAX_CATCH_UP => {
                // a few steps behind (a slow step): integrate the filter and estimates over the gap
                self.ctrl.advance(timing.dt * (s - c - 1) as f64);
                tracing::warn!(
                    step = s,
                    skipped = s - c - 1,
                    "the plant went on without us: catching up"
                );
            }
            None if s == 0 => {}
            Some(_) if !self.resynced => {
                // left far behind (stopped, starved): what arrives first is our own backlog; read
                // it for a moment, then take the newest measurement
                self.phase = Phase::Resync { until: now + RESYNC };
                return;
            }
            _ => {
                // joined late (a restart) or left far behind (paused): start afresh at the plant's step
                self.ctrl.reset();
                tracing::warn!(
                    step = s,
                    behind = self.computed.map_or(s, |c| s - c - 1),
                    "joined the run at step {s} (t = {} s): filter and estimates initialised here",
                    timing.t(s)
                );
            }
        }
        self.inbox.advance_to(s);
        self.computed = Some(s);
        self.resynced = false;
        self.follow_graph(s);
        let Some(x) = self.inbox.meas.buf.take(s) else {
            return self.fail(ProtocolError::Internal(format!(
                "measurement of step {s} vanished from its buffer"
            )));
        };
        self.inbox.meas.newest = Some((s, x.clone()));
        let st = AgentState {
            stamp: Time::from_secs_f64_clamped(self.sc.timing.t(s)),
            step: s,
            agent: self.agent,
            x: x.clone(),
        };
        self.x = x;
        self.last_state = Some(st.clone());
        self.out.push_back(FollowerAction::PublishState(st));
        self.wants = Inbox::wants(
            self.links.sources(),
            &self.sc.faults,
            self.agent,
            s,
            self.sc.timing.t(s),
            &self.live.dropped,
        );
        self.phase = Phase::Inputs {
            k: s,
            began: now,
            deadline: now + self.deadline(),
            meas_recv: now,
        };
    }

    /// Every wanted input of step k is in (or the deadline passed): compute and send u_j(k).
    fn answer(&mut self, now: Nanos, k: u64, meas_recv: Nanos) {
        let timing = &self.sc.timing;
        let t = timing.t(k);
        let r = links::lockstep_links(
            &mut self.inbox,
            &mut self.links,
            &self.wants,
            self.live.policy,
            k,
            &mut self.misses,
        );
        let s = self.ctrl.step(&self.links.inputs(&self.x));
        let (control, cs) = messages(self.agent, k, t, s, r, self.misses);
        // advance changes the filters and estimates only, not the signals just computed
        self.ctrl.advance(timing.dt);
        let Some(state) = self.last_state.clone().filter(|m| m.step == k) else {
            return self.fail(ProtocolError::Internal(format!("no state message of step {k}")));
        };
        self.out
            .push_back(FollowerAction::Checkpoint(Box::new(FollowerCheckpoint {
                step: k,
                memory: self.ctrl.memory(),
                held: self.links.held.clone(),
                deadline_misses: self.misses,
                state,
                control: control.clone(),
                controller_state: cs.clone(),
            })));
        self.last_control = Some(control.clone());
        self.out.push_back(FollowerAction::PublishControl(control));
        self.out.push_back(FollowerAction::PublishControllerState(cs));
        self.out.push_back(FollowerAction::Step(StepTimes {
            step: k,
            meas_recv,
            inputs_ready: now,
        }));
        self.inbox.advance_past(k);
        self.steps_done += 1;
        if k >= timing.steps() {
            tracing::info!(steps = self.steps_done, deadline_misses = self.misses, "follower done");
            self.out.push_back(FollowerAction::Finished {
                steps: self.steps_done,
                deadline_misses: self.misses,
            });
            self.phase = Phase::Over;
        } else {
            self.phase = self.measure_phase(now);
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

    fn on_timeout(&mut self, now: Nanos) {
        let d = self.deadline();
        match self.phase {
            Phase::Measure { want, deadline, waited } if now >= deadline => {
                let waited = waited + d;
                if self.pos.is_some() {
                    self.misses += 1;
                    tracing::warn!(step = want, "deadline: no measurement from /plant yet, waiting");
                }
                if waited >= self.plant_gone_after() {
                    return self.fail(ProtocolError::PlantGone {
                        step: want,
                        waited_s: waited as f64 / 1e9,
                    });
                }
                self.phase = Phase::Measure {
                    want,
                    deadline: now + d,
                    waited,
                };
            }
            Phase::Inputs {
                k,
                began,
                deadline,
                meas_recv,
            } if now >= deadline => {
                if !self.sc.timing.waits_for_absent() {
                    return self.answer(now, k, meas_recv);
                }
                // on_absent = "wait": count the miss, keep waiting up to the absent time-out
                let late = self.inbox.note_deadline(&self.wants, k);
                self.misses += late.len() as u64;
                if now - began >= nanos(self.sc.timing.absent_timeout()) {
                    let timeout_s = self.sc.timing.absent_timeout_s;
                    return self.fail(ProtocolError::Absent {
                        nodes: late.iter().map(|&a| topics::agent_node(a)).collect(),
                        what: "state",
                        step: k,
                        timeout_s,
                    });
                }
                self.phase = Phase::Inputs {
                    k,
                    began,
                    deadline: deadline + d,
                    meas_recv,
                };
            }
            _ => {}
        }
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
            FollowerEvent::Measurement { msg, late_ns } => {
                self.inbox.meas_age_ns = late_ns;
                self.inbox.offer(Src::Meas, msg);
                if let Some(r) = self.inbox.meas_repeat.take() {
                    if Some(r) == self.computed && matches!(self.phase, Phase::Measure { .. }) {
                        self.repeat_step(now, r);
                    }
                }
                if let Phase::Measure { want, waited, .. } = self.phase {
                    self.phase = Phase::Measure {
                        want,
                        deadline: now + self.deadline(),
                        waited,
                    };
                }
            }
            FollowerEvent::State { from, msg } => {
                self.inbox.offer(Src::Link(from), msg);
                if let Phase::Measure { want, waited, .. } = self.phase {
                    self.phase = Phase::Measure {
                        want,
                        deadline: now + self.deadline(),
                        waited,
                    };
                }
            }
            FollowerEvent::Undecodable { topic, error } => {
                self.inbox
                    .rejections
                    .reject_other(&topic, &format!("undecodable sample: {error}"));
            }
            FollowerEvent::Params { law, links } => self.params = Some((law, links)),
        }
    }

    fn handle_timeout(&mut self, now: Nanos) {
        if self.started {
            self.on_timeout(now);
        }
    }

    fn poll_action(&mut self, now: Nanos) -> Option<FollowerAction> {
        if self.out.is_empty() {
            self.progress(now);
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Option<Nanos> {
        match self.phase {
            Phase::Measure { deadline, .. } | Phase::Inputs { deadline, .. } => Some(deadline),
            Phase::Resync { until } => Some(until),
            Phase::Over => None,
        }
    }
}
