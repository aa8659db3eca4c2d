//! The plant's protocol as a sans-IO machine ([`PlantMachine`]) with two policies
//! (`timing.mode`). Lockstep: publishes x(t_k), waits for every u_j(k) up to the deadline
//! (absent followers under `timing.on_absent`), says the step again while it waits, integrates
//! one RK4 step, and resumes from a checkpoint. Real time ([`realtime`]): ticks every dt on the
//! newest u_j it holds, and never checkpoints.
//!
//! Layer: protocol.

use crate::plant::PlantModel;
use crate::protocol::{check_divergence, ProtocolError};
use crate::scenario::{Mode, Scenario};
use mas_msgs::lockstep::{Change, Liveness};
use mas_msgs::machine::{nanos, Machine, Nanos};
use mas_msgs::{topics, AgentState, Clock, Control, Time};
use mas_node::timing::OnAbsent;
use std::collections::VecDeque;

mod checkpoint;
mod controls;
pub mod realtime;
#[cfg(test)]
mod realtime_tests;
#[cfg(test)]
mod tests;

pub use checkpoint::PlantCheckpoint;
pub use controls::Controls;
use realtime::Realtime;
pub use realtime::RealtimeReport;

/// What arrives at the plant.
#[derive(Debug, Clone)]
pub enum PlantEvent {
    /// Follower j's (0-based) control, from its owner's writer.
    Control {
        j: usize,
        msg: Control,
    },
    Undecodable {
        topic: String,
        error: String,
    },
    /// The run-time `disturbance` parameter.
    Disturbance(Vec<f64>),
    /// Every reliable subscription acknowledged the first step's measurements (or the driver
    /// gave up waiting: `timing.observer_wait_s`).
    Acknowledged,
}

/// A follower's outage as the plant saw it: from the step it went absent, to the step it was
/// back at.
#[derive(Debug, Clone, PartialEq)]
pub struct Outage {
    /// 0-based.
    pub follower: usize,
    pub step: u64,
    pub since: Nanos,
    pub end_step: Option<u64>,
    pub seconds: Option<f64>,
}

/// The end of a plant's run, for its report.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantReport {
    pub first: u64,
    pub resumed: bool,
    pub deadline_misses: Vec<u64>,
    pub outages: Vec<Outage>,
    pub ended: Nanos,
    /// Real time: its latencies and tick lateness.
    pub realtime: Option<RealtimeReport>,
}

/// What the plant asks its driver for, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantAction {
    Checkpoint(Box<PlantCheckpoint>),
    PublishMeasurement(AgentState),
    PublishClock(Clock),
    /// Tell once the step's measurements are acknowledged ([`PlantEvent::Acknowledged`]).
    AwaitAcknowledgement,
    /// The run is at step k (`--progress`).
    Progress(u64),
    /// Step k's measurements went out at `published`, its controls were in at `done`.
    Step {
        step: u64,
        published: Nanos,
        done: Nanos,
    },
    Finished(Box<PlantReport>),
    Failed(ProtocolError),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Step k is next to publish.
    Publish(u64),
    /// Step k published; waiting for the acknowledgement of the first step.
    Acks {
        k: u64,
        published: Nanos,
    },
    /// Waiting for step k's controls.
    Collect {
        k: u64,
        published: Nanos,
        began: Nanos,
        deadline: Nanos,
    },
    /// Real time: step 0 out at `began`; said again at `again` to whoever has not answered.
    Answers {
        began: Nanos,
        again: Nanos,
    },
    /// Real time: step k is out; the next tick steps to k + 1.
    Ticking {
        k: u64,
    },
    /// Lockstep: the last step is complete (at `ended`); the end /clock goes out `left` more
    /// times, the next at `next`.
    Closing {
        next: Nanos,
        left: u32,
        ended: Nanos,
    },
    Over,
}

/// Lockstep: how many times the end of the run is said, [`CLOSE_EVERY`] apart: /clock at
/// t_end + dt, the clock past the last step. The followers and the leader wait for it (a
/// node that has answered the last step may still be needed by a plant restarted during it);
/// /clock is best effort, so once is not enough.
pub const CLOSE_TIMES: u32 = 5;
pub const CLOSE_EVERY: Nanos = 100_000_000;

/// Lockstep: /clock goes out every `timing.clock_every` steps, and at a step begun this long
/// after the last one. Slow steps (under hold, each waits a deadline for an absent follower)
/// would otherwise space them seconds apart, and /clock is best effort: two lost in a row left
/// the leader 10 s without one, and it took the plant for gone (DST seeds 238, 162).
pub const CLOCK_AT_LEAST_EVERY: Nanos = 1_000_000_000;

/// The /clock that ends a lockstep run: t_end + dt (step last + 1).
pub fn end_clock(timing: &mas_node::timing::TimingSpec) -> Clock {
    Clock {
        clock: Time::from_secs_f64_clamped(timing.t(timing.steps() + 1)),
    }
}

/// The plant's protocol, lockstep or real time (pure: no I/O, no clock).
pub struct PlantMachine {
    sc: Scenario,
    model: PlantModel,
    x: Vec<f64>,
    u: Vec<f64>,
    misses: Vec<u64>,
    first: u64,
    resumed: bool,
    controls: Controls,
    alive: Vec<Liveness>,
    outages: Vec<Outage>,
    /// A disturbance set while a step is under way applies from the next one.
    disturbance: Option<Vec<f64>>,
    phase: Phase,
    out: VecDeque<PlantAction>,
    /// When /clock last went out (lockstep).
    clock_at: Option<Nanos>,
    /// A resumed plant's states of the steps before its checkpoint's (its journal): their
    /// measurements are said again, for the record.
    replay: Vec<(u64, Vec<f64>)>,
    /// The real-time policy's state (None: lockstep).
    rt: Option<Realtime>,
}

impl PlantMachine {
    /// The plant of `sc` at step 0, or at a checkpoint's step (checked against the scenario).
    pub fn new(sc: &Scenario, resume: Option<PlantCheckpoint>) -> Result<Self, ProtocolError> {
        let timing = &sc.timing;
        let nf = sc.followers();
        let mut controls = Controls::new(nf, timing.depth as u64);
        controls.last = timing.steps();
        let waits = timing.waits_for_absent();
        let alive = (0..nf)
            .map(|_| {
                if waits {
                    Liveness::always_waited(timing.absent_after)
                } else {
                    Liveness::new(timing.absent_after)
                }
            })
            .collect();
        let mut m = PlantMachine {
            sc: sc.clone(),
            model: sc.plant.clone(),
            x: sc.x0.iter().flatten().copied().collect(),
            u: vec![0.0; nf],
            misses: vec![0; nf],
            first: 0,
            resumed: false,
            controls,
            alive,
            outages: Vec::new(),
            disturbance: None,
            phase: Phase::Publish(0),
            out: VecDeque::new(),
            clock_at: None,
            replay: Vec::new(),
            rt: (timing.mode == Mode::Realtime).then(|| Realtime::new(nf, timing.steps(), timing.dt)),
        };
        if m.rt.is_some() && resume.is_some() {
            return Err(ProtocolError::Checkpoint("real time never resumes".into()));
        }
        if let Some(cp) = resume {
            cp.check(sc)
                .map_err(|(field, want)| ProtocolError::Checkpoint(format!("{field}: expected {want}")))?;
            tracing::warn!(step = cp.step, "resuming the run from the checkpoint");
            m.first = cp.step;
            m.resumed = true;
            m.x = cp.x;
            m.controls.held = cp.held;
            m.misses = cp.deadline_misses;
            if cp.disturbance.as_slice() != m.model.disturbance_amplitudes() {
                m.model.set_disturbance_amplitudes(&cp.disturbance);
            }
            for b in m.controls.bufs.iter_mut() {
                b.advance_to(cp.step);
            }
            m.phase = Phase::Publish(cp.step);
        }
        Ok(m)
    }

    pub fn rejections(&self) -> &mas_msgs::validate::Rejections {
        &self.controls.rejections
    }

    fn deadline(&self) -> Nanos {
        nanos(self.sc.timing.deadline())
    }

    fn fail(&mut self, e: ProtocolError) {
        self.phase = Phase::Over;
        self.out.push_back(PlantAction::Failed(e));
    }

    /// Follower j's step-k measurement.
    fn measure(&mut self, j: usize, k: u64) {
        let n = self.sc.n;
        self.out.push_back(PlantAction::PublishMeasurement(AgentState {
            stamp: Time::from_secs_f64_clamped(self.sc.timing.t(k)),
            step: k,
            agent: j as u32 + 1,
            x: self.x[j * n..j * n + n].to_vec(),
        }));
    }

    /// A resumed plant's journal: the states x of the steps before `first` (oldest first; from
    /// its checkpoints), whose measurements it says again before its own step. Its killed
    /// writers took with them what the recorder had not acknowledged. Followers take them for
    /// stale (and count them).
    pub fn set_replay(&mut self, journal: Vec<(u64, Vec<f64>)>) {
        let width = self.x.len();
        self.replay = journal.into_iter().filter(|(_, x)| x.len() == width).collect();
    }

    fn say_journal_again(&mut self, first: u64) {
        let n = self.sc.n;
        for (k, x) in std::mem::take(&mut self.replay).into_iter().filter(|(k, _)| *k < first) {
            for j in 0..self.sc.followers() {
                self.out.push_back(PlantAction::PublishMeasurement(AgentState {
                    stamp: Time::from_secs_f64_clamped(self.sc.timing.t(k)),
                    step: k,
                    agent: j as u32 + 1,
                    x: x[j * n..j * n + n].to_vec(),
                }));
            }
        }
    }

    /// Step k's measurements, and /clock when `clock`.
    fn publish(&mut self, k: u64, clock: bool) {
        for j in 0..self.sc.followers() {
            self.measure(j, k);
        }
        if clock {
            let stamp = Time::from_secs_f64_clamped(self.sc.timing.t(k));
            self.out.push_back(PlantAction::PublishClock(Clock { clock: stamp }));
        }
    }

    /// A disturbance set since the last step applies from this one.
    fn apply_disturbance(&mut self) {
        if let Some(d) = self.disturbance.take() {
            if d.as_slice() != self.model.disturbance_amplitudes() {
                tracing::info!(disturbance = ?d, "disturbance amplitudes changed");
                self.model.set_disturbance_amplitudes(&d);
            }
        }
    }

    /// The end of the run at `now`, for the report.
    fn report(&self, now: Nanos) -> PlantReport {
        PlantReport {
            first: self.first,
            resumed: self.resumed,
            deadline_misses: self.misses.clone(),
            outages: self.outages.clone(),
            ended: now,
            realtime: None,
        }
    }

    fn start_step(&mut self, now: Nanos, k: u64) {
        if k > self.sc.timing.steps() {
            // resumed from the checkpoint of a complete run: say its end (again)
            return self.close(now);
        }
        self.apply_disturbance();
        if let Err(e) = check_divergence(&self.sc, k, &self.x) {
            return self.fail(e);
        }
        if k == self.first {
            self.say_journal_again(k);
        }
        self.out
            .push_back(PlantAction::Checkpoint(Box::new(self.checkpoint(k))));
        let timing = &self.sc.timing;
        let (every, last) = (timing.clock_every(), timing.steps());
        let due = self.clock_at.is_some_and(|t| now >= t + CLOCK_AT_LEAST_EVERY);
        let clock = k.is_multiple_of(every) || k == last || k == self.first || due;
        if clock {
            self.clock_at = Some(now);
        }
        self.publish(k, clock);
        if k.is_multiple_of(every) || k == last {
            self.out.push_back(PlantAction::Progress(k));
        }
        if k == self.first {
            self.out.push_back(PlantAction::AwaitAcknowledgement);
            self.phase = Phase::Acks { k, published: now };
        } else {
            self.collect(now, k, now);
        }
    }

    fn collect(&mut self, now: Nanos, k: u64, published: Nanos) {
        self.phase = Phase::Collect {
            k,
            published,
            began: now,
            deadline: now + self.deadline(),
        };
    }

    /// Whether every follower waited for has sent its control of step k.
    fn all_in(&self, k: u64) -> bool {
        (0..self.sc.followers()).all(|j| !self.alive[j].wait_for() || self.controls.bufs[j].is_ready(k))
    }

    fn went_absent(&mut self, now: Nanos, j: usize, k: u64) {
        self.outages.push(Outage {
            follower: j,
            step: k,
            since: now,
            end_step: None,
            seconds: None,
        });
        tracing::warn!(
            step = k,
            follower = j + 1,
            misses_in_row = self.sc.timing.absent_after,
            "follower absent: {}",
            match self.sc.timing.on_absent {
                OnAbsent::Wait => "simulated time stops until it is back",
                OnAbsent::Hold => "not waiting for it, its last control held until it is back",
                OnAbsent::Zero => "not waiting for it, u = 0 until it is back",
            }
        );
    }

    /// Step k's controls are in (or its deadline passed): apply them, step the model.
    fn finish_step(&mut self, now: Nanos, k: u64, published: Nanos) {
        let zero = self.sc.timing.on_absent == OnAbsent::Zero;
        for j in 0..self.sc.followers() {
            match self.controls.bufs[j].take(k) {
                Some(v) => {
                    self.u[j] = v;
                    self.controls.held[j] = v;
                }
                None => {
                    self.misses[j] += 1;
                    let was_absent = self.alive[j].is_absent();
                    if self.alive[j].missed() == Change::WentAbsent {
                        self.went_absent(now, j, k);
                    }
                    // hold through single misses; an absent follower's actuator is released under
                    // on_absent = "zero"
                    self.u[j] = if self.alive[j].is_absent() && zero {
                        0.0
                    } else {
                        self.controls.held[j]
                    };
                    if !was_absent {
                        tracing::warn!(step = k, follower = j + 1, u = self.u[j], "deadline: no control");
                    }
                }
            }
            self.controls.bufs[j].advance_to(k + 1);
        }
        self.out.push_back(PlantAction::Step {
            step: k,
            published,
            done: now,
        });
        let timing = &self.sc.timing;
        if k == timing.steps() {
            // the end /clock ([`CLOSE_TIMES`]): a leader restarted after the last clock went out
            // learns that the run is over (`mas dst` seed 633); not under wait, where every
            // follower has answered the last step, the last measurements again too, for a
            // follower restarted after they went out (1690)
            // complete: a plant restarted from here says the end, not the last step again
            // (its followers may have heard the end and gone)
            self.out
                .push_back(PlantAction::Checkpoint(Box::new(self.checkpoint(k + 1))));
            if !timing.waits_for_absent() {
                self.publish(k, true);
            }
            let counts: Vec<u32> = self.alive.iter().map(|l| l.outages).collect();
            tracing::info!(steps = k + 1, deadline_misses = ?self.misses, outages = ?counts, "plant done");
            return self.close(now);
        }
        self.model.rk4_step_all(timing.t(k), timing.dt, &mut self.x, &self.u);
        self.phase = Phase::Publish(k + 1);
    }

    fn progress(&mut self, now: Nanos) {
        loop {
            let before = self.phase;
            match self.phase {
                Phase::Publish(_) if self.rt.is_some() => self.rt_first(now),
                Phase::Publish(k) => self.start_step(now, k),
                Phase::Collect { k, published, .. } if self.all_in(k) => self.finish_step(now, k, published),
                Phase::Answers { .. } if self.rt_all_answered() => self.rt_start_ticking(now),
                _ => return,
            }
            if self.phase == before {
                return;
            }
        }
    }

    /// The run is complete: the end /clock, the first of [`CLOSE_TIMES`].
    fn close(&mut self, now: Nanos) {
        self.out
            .push_back(PlantAction::PublishClock(end_clock(&self.sc.timing)));
        self.phase = Phase::Closing {
            next: now + CLOSE_EVERY,
            left: CLOSE_TIMES - 1,
            ended: now,
        };
    }

    /// What a plant restarted at step k resumes from.
    fn checkpoint(&self, k: u64) -> PlantCheckpoint {
        PlantCheckpoint {
            step: k,
            x: self.x.clone(),
            held: self.controls.held.clone(),
            disturbance: self.model.disturbance_amplitudes().to_vec(),
            deadline_misses: self.misses.clone(),
        }
    }

    /// The end /clock again, and after the last time the report.
    fn closing(&mut self, now: Nanos, next: Nanos, left: u32, ended: Nanos) {
        if now < next {
            return;
        }
        self.out
            .push_back(PlantAction::PublishClock(end_clock(&self.sc.timing)));
        if left <= 1 {
            self.out.push_back(PlantAction::Finished(Box::new(self.report(ended))));
            self.phase = Phase::Over;
        } else {
            self.phase = Phase::Closing {
                next: next + CLOSE_EVERY,
                left: left - 1,
                ended,
            };
        }
    }

    fn on_timeout(&mut self, now: Nanos) {
        if let Phase::Closing { next, left, ended } = self.phase {
            return self.closing(now, next, left, ended);
        }
        let Phase::Collect {
            k,
            published,
            began,
            deadline,
        } = self.phase
        else {
            return;
        };
        if now < deadline {
            return;
        }
        if !self.sc.timing.waits_for_absent() {
            return self.finish_step(now, k, published);
        }
        // on_absent = "wait": a deadline without the control counts a miss; time stands still
        // until it comes or the absent time-out ends the run
        let nf = self.sc.followers();
        let late: Vec<usize> = (0..nf).filter(|&j| !self.controls.bufs[j].is_ready(k)).collect();
        for &j in &late {
            self.misses[j] += 1;
            if self.alive[j].missed() == Change::WentAbsent {
                self.went_absent(now, j, k);
            } else if !self.alive[j].is_absent() {
                tracing::warn!(step = k, follower = j + 1, "deadline: no control yet, waiting");
            }
        }
        // a restarted follower (or the neighbours it needs) missed this step's messages: say the
        // step again (who has answered it answers again)
        self.publish(k, true);
        if now - began >= nanos(self.sc.timing.absent_timeout()) {
            return self.fail(ProtocolError::Absent {
                nodes: late.iter().map(|j| topics::follower_node(*j as u32 + 1)).collect(),
                what: "control",
                step: k,
                timeout_s: self.sc.timing.absent_timeout_s,
            });
        }
        self.phase = Phase::Collect {
            k,
            published,
            began,
            deadline: deadline + self.deadline(),
        };
    }

    fn came_back(&mut self, now: Nanos, j: usize, k: u64) {
        if let Some(o) = self
            .outages
            .iter_mut()
            .rev()
            .find(|o| o.follower == j && o.end_step.is_none())
        {
            o.end_step = Some(k);
            o.seconds = Some(now.saturating_sub(o.since) as f64 / 1e9);
        }
    }
}

impl Machine for PlantMachine {
    type Event = PlantEvent;
    type Action = PlantAction;

    fn handle(&mut self, now: Nanos, ev: PlantEvent) {
        if let (Phase::Closing { next, ended, .. }, PlantEvent::Control { msg, .. }) = (self.phase, &ev) {
            // a control of a step before the last while the end is said: a follower restarted
            // during the close (it says its checkpointed step) has not heard the end yet, and
            // /clock is best effort: say it [`CLOSE_TIMES`] more times (DST paper, hold, 679),
            // for at most 10 s after the end
            if msg.step < self.sc.timing.steps() && now < ended + 10_000_000_000 {
                self.phase = Phase::Closing {
                    next,
                    left: CLOSE_TIMES,
                    ended,
                };
            }
        }
        if matches!(self.phase, Phase::Over | Phase::Closing { .. }) {
            return;
        }
        match ev {
            PlantEvent::Control { j, msg } => {
                if j >= self.controls.bufs.len() {
                    return;
                }
                if self.rt.is_some() {
                    return self.rt_control(now, j, msg);
                }
                let step = msg.step;
                if self.controls.offer(j, msg) && self.alive[j].heard() == Change::CameBack {
                    let k = match self.phase {
                        Phase::Publish(k) | Phase::Acks { k, .. } | Phase::Collect { k, .. } => k,
                        Phase::Answers { .. } => 0,
                        Phase::Ticking { k } => k,
                        Phase::Closing { .. } | Phase::Over => step,
                    };
                    tracing::warn!(step = k, follower = j + 1, from_step = step, "follower is back");
                    self.came_back(now, j, k);
                }
            }
            PlantEvent::Undecodable { topic, error } => {
                self.controls
                    .rejections
                    .reject_other(&topic, &format!("undecodable sample: {error}"));
            }
            PlantEvent::Disturbance(d) => self.disturbance = Some(d),
            PlantEvent::Acknowledged => {
                if let Phase::Acks { k, published } = self.phase {
                    self.collect(now, k, published);
                }
            }
        }
    }

    /// Real time: one tick per call; missed ticks stay due and fire back to back.
    fn handle_timeout(&mut self, now: Nanos) {
        if self.rt.is_some() {
            self.rt_timeout(now);
        } else {
            self.on_timeout(now);
        }
    }

    fn poll_action(&mut self, now: Nanos) -> Option<PlantAction> {
        if self.out.is_empty() {
            self.progress(now);
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Option<Nanos> {
        match self.phase {
            Phase::Collect { deadline, .. } => Some(deadline),
            Phase::Answers { again, .. } => Some(again),
            Phase::Ticking { k } => self.rt_due(k),
            Phase::Closing { next, .. } => Some(next),
            _ => None,
        }
    }
}
