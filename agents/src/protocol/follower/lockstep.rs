//! Follower j in lockstep ([`FollowerMachine`] under `timing.mode = "lockstep"`): one step per
//! measurement of the plant (the clock master), in-links waited for up to the deadline, absent
//! sources under `timing.on_absent`, catch-up after a few steps missed, a fresh start when far
//! behind.
//!
//! Layer: protocol.

use super::{
    links, messages, FollowerAction, FollowerCheckpoint, FollowerEvent, FollowerMachine, Inbox, Src, StepTimes,
};
use super::{MAX_CATCH_UP, RESYNC};
use crate::protocol::ProtocolError;
use mas_msgs::machine::{nanos, Nanos};
use mas_msgs::{topics, AgentState, Time};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Phase {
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
    /// The last step is answered: it is said again while the plant says it (a plant restarted
    /// during it needs it), until the clock passes it or the plant is silent until `until`.
    Ending {
        until: Nanos,
    },
    Over,
}

impl FollowerMachine {
    /// The first poll: a resumed follower says its checkpointed step again (the previous
    /// incarnation may have died before all of it went out; receivers drop what they have),
    /// after the controller states of its journal.
    fn start(&mut self, now: Nanos) {
        self.started = true;
        self.phase = self.measure_phase(now);
        if self.computed == Some(self.sc.timing.steps()) {
            // resumed after answering the last step: the run's end is all that is left
            self.phase = Phase::Ending {
                until: now + self.plant_gone_after(),
            };
        }
        if let Some(cp) = self.resume.take() {
            // what the previous incarnation sent for the record before its checkpointed step
            // (its writer died with what the recorder had not acknowledged)
            for cs in std::mem::take(&mut self.replay)
                .into_iter()
                .filter(|cs| cs.step < cp.step)
            {
                self.out.push_back(FollowerAction::PublishControllerState(cs));
            }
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

    /// Without the plant (the clock master) there is no step to compute: how long to wait for it.
    fn plant_gone_after(&self) -> Nanos {
        let t = &self.sc.timing;
        nanos(t.silence_limit(
            std::time::Duration::from_secs_f64((t.deadline_ms / 1e3 * 20.0).max(10.0)) + t.discovery_timeout(),
        ))
    }

    /// Runs the protocol at `now` until it must wait.
    pub(super) fn progress(&mut self, now: Nanos) {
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
                Phase::Ending { .. } | Phase::Over => return,
            }
            if self.phase == before {
                return;
            }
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
        if !self.join_at(now, s) {
            return;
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

    /// Measurement s is the one to answer: the filter and estimates brought to step s (caught
    /// up over a short gap, started afresh after a long one). False: far behind, reading the
    /// backlog first.
    fn join_at(&mut self, now: Nanos, s: u64) -> bool {
        match self.computed {
            Some(c) if s <= c + 1 => {}
            Some(c) if s <= c + 1 + MAX_CATCH_UP => {
                // a few steps behind (a slow step): integrate the filter and estimates over the gap
                self.ctrl.advance(self.sc.timing.dt * (s - c - 1) as f64);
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
                return false;
            }
            _ => {
                // joined late (a restart) or left far behind (paused): start afresh at the plant's step
                self.ctrl.reset();
                tracing::warn!(
                    step = s,
                    behind = self.computed.map_or(s, |c| s - c - 1),
                    "joined the run at step {s} (t = {} s): filter and estimates initialised here",
                    self.sc.timing.t(s)
                );
            }
        }
        true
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
            max_input_age: 0,
        }));
        self.inbox.advance_past(k);
        self.steps_done += 1;
        if k >= timing.steps() {
            self.phase = Phase::Ending {
                until: now + self.plant_gone_after(),
            };
        } else {
            self.phase = self.measure_phase(now);
        }
    }

    /// The run is over: the clock passed its last step (or the plant went silent after it).
    fn finish(&mut self) {
        tracing::info!(steps = self.steps_done, deadline_misses = self.misses, "follower done");
        self.out.push_back(FollowerAction::Finished {
            steps: self.steps_done,
            deadline_misses: self.misses,
        });
        self.phase = Phase::Over;
    }

    pub(super) fn on_timeout(&mut self, now: Nanos) {
        let d = self.deadline();
        match self.phase {
            Phase::Ending { until } if now >= until => {
                // the end /clock (best effort) lost every time, or the plant gone after it had
                // every control of the last step: nothing is owed
                tracing::warn!(
                    waited_s = self.plant_gone_after() as f64 / 1e9,
                    "no end of the run from /plant after the last step was answered: taking it as over"
                );
                self.finish();
            }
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

    /// A measurement or an in-link state, filed by step.
    pub(super) fn lockstep_sample(&mut self, now: Nanos, ev: FollowerEvent) {
        match ev {
            FollowerEvent::Measurement { msg, late_ns } => {
                self.inbox.meas_age_ns = late_ns;
                self.inbox.offer(Src::Meas, msg);
                if let Some(r) = self.inbox.meas_repeat.take() {
                    if Some(r) == self.computed && matches!(self.phase, Phase::Measure { .. } | Phase::Ending { .. }) {
                        self.repeat_step(now, r);
                    }
                }
                if let Phase::Ending { .. } = self.phase {
                    self.phase = Phase::Ending {
                        until: now + self.plant_gone_after(),
                    };
                }
            }
            FollowerEvent::State { from, msg } => {
                self.inbox.offer(Src::Link(from), msg);
            }
            FollowerEvent::Clock(c) => {
                // the clock just past the last step: the plant has every control of it
                let t = &self.sc.timing;
                let s = t.step_at(c.clock.to_secs_f64());
                if s > t.steps() + 1 {
                    self.inbox
                        .rejections
                        .reject_other(topics::CLOCK, "clock beyond the run's end");
                } else if s == t.steps() + 1 {
                    // not having answered the last step: the run ended without us (under hold or
                    // zero, or restarted from an older checkpoint after it): nothing is owed
                    if !matches!(self.phase, Phase::Ending { .. }) {
                        tracing::warn!(at_step = ?self.computed, "the run ended without us");
                    }
                    self.finish();
                }
                return;
            }
            _ => return,
        }
        if let Phase::Measure { want, waited, .. } = self.phase {
            self.phase = Phase::Measure {
                want,
                deadline: now + self.deadline(),
                waited,
            };
        }
    }
}
