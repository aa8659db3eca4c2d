//! Follower j in real time ([`FollowerMachine`] under `timing.mode = "realtime"`): the newest
//! measurement of a wake-up is answered on the newest in-link states; the steps it overtook
//! are run on their own measurements (or the last one) and counted as deadline misses; the run
//! ends at the last step or when the plant falls silent.
//!
//! Layer: protocol.

use super::{links, messages, FollowerAction, FollowerEvent, FollowerMachine, Phase, Src, StepTimes};
use crate::control::links::Resolved;
use mas_msgs::machine::{nanos, Nanos};
use mas_msgs::{AgentState, ControllerState, Time};

/// What only real time keeps between wake-ups.
#[derive(Debug, Default)]
pub(super) struct Realtime {
    /// The in-links of the last step answered: what the steps it overtakes ran on.
    prev_r: Resolved,
    /// The valid measurements received since the last answer (step, x).
    queued: Vec<(u64, Vec<f64>)>,
    /// A measurement newer than the last one answered came.
    fresh: bool,
    /// When the last measurement came; how long without one ends the run.
    last_meas: Option<Nanos>,
    idle: Nanos,
}

impl Realtime {
    /// At `dt`: the plant has stopped after max(200 dt, 2 s) without a measurement.
    pub(super) fn new(dt: f64) -> Self {
        Realtime {
            idle: nanos(std::time::Duration::from_secs_f64((dt * 200.0).max(2.0))),
            ..Default::default()
        }
    }
}

impl FollowerMachine {
    /// A measurement or an in-link state: the newest one of each source kept. The plant sends
    /// the measurement of step 0 again until it has our control of it (best effort may lose
    /// either): the answered step is answered again.
    pub(super) fn realtime_sample(&mut self, now: Nanos, ev: FollowerEvent) {
        match ev {
            FollowerEvent::Measurement { msg, .. } => {
                self.rt.last_meas = Some(now);
                if Some(msg.step) == self.computed {
                    return self.repeat_step(now, msg.step);
                }
                if self.computed.is_none_or(|c| msg.step > c) && self.inbox.valid_measurement(&msg) {
                    self.rt.queued.push((msg.step, msg.x.clone()));
                }
                self.rt.fresh |= self.inbox.offer_latest(Src::Meas, msg);
            }
            FollowerEvent::State { from, msg } => {
                self.inbox.offer_latest(Src::Link(from), msg);
            }
            _ => {}
        }
    }

    /// The newest measurement, if one came since the last answer: the steps it overtook, then
    /// its control (and controller state), its state, the overtaken steps' controller states.
    pub(super) fn realtime_progress(&mut self, now: Nanos) {
        if !std::mem::take(&mut self.rt.fresh) {
            return;
        }
        let Some((k, x)) = self.inbox.meas.newest.clone() else {
            return;
        };
        let late = match self.computed {
            Some(kp) => self.overtaken(kp, k),
            None => Vec::new(),
        };
        self.apply_params();
        self.follow_graph(k);
        let t = self.sc.timing.t(k);
        let (r, max_age) = links::realtime_links(
            &self.inbox,
            &mut self.links,
            &self.sc.faults,
            self.agent,
            &self.live,
            (k, t),
        );
        let s = self.ctrl.step(&self.links.inputs(&x));
        let (c, cs) = messages(self.agent, k, t, s, r.clone(), self.misses);
        self.rt.prev_r = r;
        // the state after the control: the plant waits for the control, the neighbours take
        // whatever state is newest when their own measurement comes
        let st = AgentState {
            stamp: Time::from_secs_f64_clamped(t),
            step: k,
            agent: self.agent,
            x: x.clone(),
        };
        self.last_control = Some(c.clone());
        self.last_state = Some(st.clone());
        self.out.push_back(FollowerAction::PublishControl(c));
        self.out.push_back(FollowerAction::PublishControllerState(cs));
        self.out.push_back(FollowerAction::PublishState(st));
        self.out
            .extend(late.into_iter().map(FollowerAction::PublishControllerState));
        self.out.push_back(FollowerAction::Step(StepTimes {
            step: k,
            meas_recv: self.rt.last_meas.unwrap_or(now),
            inputs_ready: now,
            max_input_age: max_age,
        }));
        self.rt.queued.clear();
        self.computed = Some(k);
        self.x = x;
        self.steps_done += 1;
        if k >= self.sc.timing.steps() {
            self.realtime_done();
        }
    }

    /// Steps kp+1..k, overtaken (lost, or queued behind k): run on the inputs last had, one dt
    /// each (one Euler step over the gap makes the command filter unstable once
    /// dt * gap * varpi > 2, 20 steps in the paper's example), on their own measurement when
    /// it came, else on the last one. Each is a missed deadline: its controller state is kept
    /// for the record, its control is late. Returns those controller states.
    fn overtaken(&mut self, kp: u64, k: u64) -> Vec<ControllerState> {
        let dt = self.sc.timing.dt;
        self.ctrl.advance(dt);
        let mut late = Vec::new();
        for s in kp + 1..k {
            let xs = self.rt.queued.iter().find(|(q, _)| *q == s).map_or(&self.x, |(_, x)| x);
            let sig = self.ctrl.step(&self.links.inputs(xs));
            self.misses += 1;
            let r = Resolved {
                used: self.rt.prev_r.used.clone(),
                down: self.rt.prev_r.down.clone(),
                missing: Vec::new(),
            };
            late.push(messages(self.agent, s, self.sc.timing.t(s), sig, r, self.misses).1);
            self.ctrl.advance(dt);
        }
        late
    }

    /// After the first answer: woken when the plant has been silent for the idle time.
    pub(super) fn realtime_deadline(&self) -> Option<Nanos> {
        self.computed?;
        self.rt.last_meas.map(|t| t.saturating_add(self.rt.idle))
    }

    pub(super) fn realtime_timeout(&mut self, now: Nanos) {
        if self.realtime_deadline().is_some_and(|d| now >= d) {
            tracing::info!(
                last_step = ?self.computed,
                "no measurement for {:.1} s: the plant has stopped",
                self.rt.idle as f64 / 1e9
            );
            self.realtime_done();
        }
    }

    fn realtime_done(&mut self) {
        tracing::info!(last_step = ?self.computed, "follower done (real time)");
        self.out.push_back(FollowerAction::Finished {
            steps: self.steps_done,
            deadline_misses: self.misses,
        });
        self.phase = Phase::Over;
    }
}
