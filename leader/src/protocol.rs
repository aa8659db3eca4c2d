//! The leader's protocol as a sans-IO machine ([`LeaderMachine`]): it follows the plant's
//! `/clock` and publishes x_0 for the steps up to a window ahead of it (lockstep), or up to it
//! (real time); joins a run under way at its step; says its steps again when the plant waits.
//! Joined late (restarted) in lockstep under `on_absent = "wait"`, it first says the
//! `timing.depth` states before the plant's step again: x_0(k) is a function of k alone, so it
//! needs no journal, and its killed writer took with it what the recorder had not acknowledged.
//!
//! No I/O and no clock inside: the node driver (`node`) and the deterministic simulation run it.

use crate::node::{clock_check, state_message};
use crate::Trajectory;
use mas_msgs::machine::{nanos, Machine, Nanos};
use mas_msgs::validate::Rejections;
use mas_msgs::{topics, AgentState, Clock};
use mas_node::timing::{Mode, TimingSpec};
use std::collections::VecDeque;
use std::time::Duration;

/// How long a fresh leader listens for a /clock before it takes the run to start at step 0.
pub const SNIFF: Nanos = 100_000_000;

/// At most one repeat of our window per this long [ns].
pub const REPEAT_EVERY: Nanos = 100_000_000;

/// What arrives at the leader.
#[derive(Debug, Clone)]
pub enum LeaderEvent {
    /// A /clock sample from the plant's writer.
    Clock(Clock),
    Undecodable {
        error: String,
    },
}

/// Why the leader ended its run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LeaderFailure {
    #[error("no /clock from /plant for {silent_s:.1} s (last sim time step {step} of {last})")]
    PlantGone { silent_s: f64, step: u64, last: u64 },
}

/// What the leader asks its driver for.
#[derive(Debug, Clone, PartialEq)]
pub enum LeaderAction {
    Publish(AgentState),
    /// The run is over (the clock passed its last step, lockstep; reached it, real time);
    /// `published` steps went out.
    Finished {
        published: u64,
    },
    Failed(LeaderFailure),
}

/// The leader's protocol (pure).
pub struct LeaderMachine {
    tr: Trajectory,
    timing: TimingSpec,
    n: usize,
    next: u64,
    clock_step: u64,
    started: bool,
    sniffed: bool,
    /// When the current wait for a /clock ends; set at the first poll.
    deadline: Option<Nanos>,
    last_repeat: Option<Nanos>,
    rejections: Rejections,
    out: VecDeque<LeaderAction>,
    over: bool,
    /// Joined a run under way at this step (its states before it were said again).
    joined_at: Option<u64>,
}

impl LeaderMachine {
    /// The leader of order `n` following `tr`.
    pub fn new(tr: Trajectory, timing: TimingSpec, n: usize) -> Self {
        LeaderMachine {
            tr,
            timing,
            n,
            next: 0,
            clock_step: 0,
            started: false,
            sniffed: false,
            deadline: None,
            last_repeat: None,
            rejections: Rejections::default(),
            out: VecDeque::new(),
            over: false,
            joined_at: None,
        }
    }

    /// The step this leader joined a run under way at: its states before it, published at the
    /// join, are said again for the record.
    pub fn joined_at(&self) -> Option<u64> {
        self.joined_at
    }

    pub fn rejections(&self) -> &Rejections {
        &self.rejections
    }

    /// Silence for this long means the plant is gone.
    fn idle(&self) -> Nanos {
        let t = &self.timing;
        nanos(t.silence_limit(Duration::from_secs_f64((t.deadline_ms / 1e3 * 20.0).max(5.0))))
    }

    fn wait(&self) -> Nanos {
        match (self.started, self.sniffed) {
            (true, _) => self.idle(),
            (false, false) => SNIFF,
            // the plant may still be discovering its own peers before its first /clock
            (false, true) => self.idle() + nanos(self.timing.discovery_timeout()),
        }
    }

    fn publish_from(&mut self, from: u64, upto: u64) {
        let last = self.timing.steps();
        for k in from..=upto.min(last) {
            self.out
                .push_back(LeaderAction::Publish(state_message(&self.tr, &self.timing, self.n, k)));
        }
    }

    fn publish_up_to(&mut self, upto: u64) {
        let from = self.next;
        if from <= upto.min(self.timing.steps()) {
            self.publish_from(from, upto);
            self.next = upto.min(self.timing.steps()) + 1;
        }
    }

    fn on_clock(&mut self, now: Nanos, c: Clock) {
        let t = &self.timing;
        let (last, window, mode, depth) = (t.steps(), t.leader_window(), t.mode, t.depth as u64);
        let waits = t.waits_for_absent();
        // the plant's /clock advances clock_every steps per message; allow a few lost ones
        let max_jump = match t.mode {
            Mode::Lockstep => 4 * t.clock_every() + 2,
            Mode::Realtime => u64::MAX,
        };
        let s = t.step_at(c.clock.to_secs_f64());
        // lockstep ends with the clock past the last step (t_end + dt), once the plant has every
        // control of it: until then a restarted follower may still need our states
        let end = match t.mode {
            Mode::Lockstep => last + 1,
            Mode::Realtime => last,
        };
        if let Err(why) = clock_check(s, self.clock_step, self.started, end, max_jump) {
            self.rejections.reject_other(topics::CLOCK, &why);
            return;
        }
        if !self.started && s > window {
            self.next = self.next.max(s);
            self.joined_at = Some(s);
            // under wait the run stood still without us: every step before s was said by the
            // previous incarnation (under hold and zero the run went on, and an outage is a fact)
            let again = if waits {
                let from = s.saturating_sub(depth);
                self.publish_from(from, s - 1);
                s - from
            } else {
                0
            };
            tracing::warn!(step = s, said_again = again, "joined the run at step {s}");
        }
        // the same clock again: the plant waits at step s (for a restarted node, or it was
        // restarted itself): say our steps from s on again, at most every REPEAT_EVERY
        // (receivers drop duplicates)
        if self.started && s == self.clock_step && s < self.next && mode == Mode::Lockstep {
            if self.last_repeat.is_none_or(|r| now >= r + REPEAT_EVERY) {
                self.last_repeat = Some(now);
                self.publish_from(s, self.next - 1);
            }
            return;
        }
        self.started = true;
        self.clock_step = s;
        match mode {
            Mode::Lockstep => self.publish_up_to(s + window),
            // every step up to the clock (a best-effort /clock may skip ticks)
            Mode::Realtime => self.publish_up_to(s),
        }
        if self.clock_step >= end {
            tracing::info!(published = self.next, "leader done");
            self.out.push_back(LeaderAction::Finished { published: self.next });
            self.over = true;
        }
    }
}

impl Machine for LeaderMachine {
    type Event = LeaderEvent;
    type Action = LeaderAction;

    fn handle(&mut self, now: Nanos, ev: LeaderEvent) {
        if self.over {
            return;
        }
        match ev {
            LeaderEvent::Clock(c) => self.on_clock(now, c),
            LeaderEvent::Undecodable { error } => {
                tracing::warn!("bad /clock sample: {error}");
            }
        }
        if !self.over {
            self.deadline = Some(now + self.wait());
        }
    }

    fn handle_timeout(&mut self, now: Nanos) {
        if self.over || self.deadline.is_none_or(|d| now < d) {
            return;
        }
        if !self.sniffed && !self.started {
            // no run under way: a fresh start, whose plant waits at step 0 for us
            self.sniffed = true;
            if self.timing.mode == Mode::Lockstep {
                self.publish_up_to(self.timing.leader_window());
            }
            self.deadline = Some(now + self.wait());
            return;
        }
        self.over = true;
        if self.started && self.next > self.timing.steps() {
            // every state of the run is out: the last /clock (best effort) was lost, not the run
            tracing::info!(
                published = self.next,
                silent_s = self.wait() as f64 / 1e9,
                "no /clock since step {} and every state up to the last step is out: the run is over",
                self.clock_step
            );
            self.out.push_back(LeaderAction::Finished { published: self.next });
            return;
        }
        self.out.push_back(LeaderAction::Failed(LeaderFailure::PlantGone {
            silent_s: self.wait() as f64 / 1e9,
            step: self.clock_step,
            last: self.timing.steps(),
        }));
    }

    fn poll_action(&mut self, now: Nanos) -> Option<LeaderAction> {
        if self.deadline.is_none() && !self.over {
            self.deadline = Some(now + self.wait());
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Option<Nanos> {
        if self.over {
            None
        } else {
            self.deadline
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::LeaderView;
    use mas_msgs::Time;

    fn paper() -> LeaderView {
        LeaderView::parse(include_str!("../../launch_scripts/scenarios/paper.toml")).unwrap()
    }

    fn drain(m: &mut LeaderMachine, now: Nanos) -> Vec<LeaderAction> {
        std::iter::from_fn(|| m.poll_action(now)).collect()
    }

    fn steps(actions: &[LeaderAction]) -> Vec<u64> {
        actions
            .iter()
            .filter_map(|a| match a {
                LeaderAction::Publish(m) => Some(m.step),
                _ => None,
            })
            .collect()
    }

    fn clock(v: &LeaderView, k: u64) -> LeaderEvent {
        LeaderEvent::Clock(Clock {
            clock: Time::from_secs_f64_clamped(v.timing.t(k)),
        })
    }

    #[test]
    fn a_fresh_leader_publishes_its_window_then_follows_the_clock_to_the_end() {
        let v = paper();
        let w = v.timing.leader_window();
        let mut m = LeaderMachine::new(v.leader.clone(), v.timing.clone(), 2);
        assert!(drain(&mut m, 0).is_empty());
        assert_eq!(m.poll_timeout(), Some(SNIFF), "listens for a run under way first");
        m.handle_timeout(SNIFF);
        assert_eq!(steps(&drain(&mut m, SNIFF)), (0..=w).collect::<Vec<_>>());
        m.handle(SNIFF + 1, clock(&v, 0));
        assert!(drain(&mut m, SNIFF + 1).is_empty(), "the window is out already");
        m.handle(SNIFF + 2, clock(&v, 10));
        assert_eq!(steps(&drain(&mut m, SNIFF + 2)), (w + 1..=10 + w).collect::<Vec<_>>());
        let last = v.timing.steps();
        let mut k = 10;
        while k < last {
            k = (k + v.timing.clock_every()).min(last);
            m.handle(SNIFF + 3 + k, clock(&v, k));
        }
        let a = drain(&mut m, SNIFF + 3 + last);
        assert_eq!(*steps(&a).last().unwrap(), last, "never beyond the run's last step");
        assert!(
            !a.contains(&LeaderAction::Finished { published: last + 1 }),
            "the last step is under way"
        );
        m.handle(SNIFF + 4 + last, clock(&v, last));
        assert_eq!(
            steps(&drain(&mut m, SNIFF + 4 + last)),
            vec![last],
            "says it again while it is"
        );
        m.handle(SNIFF + 5 + last, clock(&v, last + 1));
        let a = drain(&mut m, SNIFF + 5 + last);
        assert_eq!(
            a,
            vec![LeaderAction::Finished { published: last + 1 }],
            "the clock past the end"
        );
        assert_eq!(m.poll_timeout(), None);
    }

    #[test]
    fn a_restarted_leader_joins_at_the_clock_and_repeats_when_the_plant_waits() {
        let v = paper();
        let w = v.timing.leader_window();
        let d = v.timing.depth as u64;
        assert!(d >= 100, "a journal's worth: {d}");
        let mut m = LeaderMachine::new(v.leader.clone(), v.timing.clone(), 2);
        m.handle(0, clock(&v, 5000));
        let joined = drain(&mut m, 0);
        assert_eq!(
            steps(&joined),
            (5000 - d..=5000 + w).collect::<Vec<_>>(),
            "the depth's states before the clock's step said again, then its window"
        );
        assert_eq!(m.joined_at(), Some(5000));
        // said again exactly as first said: x_0(k) depends on k alone
        let LeaderAction::Publish(again) = &joined[0] else {
            panic!("{:?}", joined[0])
        };
        assert_eq!(again, &state_message(&v.leader, &v.timing, 2, 5000 - d));
        // near the start there is less to say again
        let mut early = LeaderMachine::new(v.leader.clone(), v.timing.clone(), 2);
        early.handle(0, clock(&v, w + 1));
        assert_eq!(steps(&drain(&mut early, 0)), (0..=2 * w + 1).collect::<Vec<_>>());
        m.handle(1, clock(&v, 5000));
        assert_eq!(
            steps(&drain(&mut m, 1)),
            (5000..=5000 + w).collect::<Vec<_>>(),
            "said again"
        );
        m.handle(2, clock(&v, 5000));
        assert!(drain(&mut m, 2).is_empty(), "at most every 100 ms");
        m.handle(REPEAT_EVERY + 1, clock(&v, 5000));
        assert_eq!(steps(&drain(&mut m, REPEAT_EVERY + 1)).len() as u64, w + 1);
        m.handle(REPEAT_EVERY + 2, clock(&v, 4000));
        assert!(drain(&mut m, REPEAT_EVERY + 2).is_empty());
        assert_eq!(m.rejections().counts().get("/clock: clock went backwards"), Some(&1));
    }

    /// `mas dst` seeds 87, 152, 298, 626, 662: the last /clocks (best effort) lost.
    #[test]
    fn silence_once_every_state_is_out_ends_the_run_without_failing() {
        let v = paper();
        let last = v.timing.steps();
        let mut m = LeaderMachine::new(v.leader.clone(), v.timing.clone(), 2);
        m.handle(0, clock(&v, last - v.timing.leader_window()));
        assert_eq!(*steps(&drain(&mut m, 0)).last().unwrap(), last);
        let t = m.poll_timeout().unwrap();
        m.handle_timeout(t);
        assert_eq!(drain(&mut m, t), vec![LeaderAction::Finished { published: last + 1 }]);
        assert_eq!(m.poll_timeout(), None);
    }

    #[test]
    fn silence_after_the_start_fails_naming_the_plant() {
        let v = paper();
        let mut m = LeaderMachine::new(v.leader.clone(), v.timing.clone(), 2);
        m.handle(0, clock(&v, 0));
        drain(&mut m, 0);
        let t = m.poll_timeout().unwrap();
        m.handle_timeout(t - 1);
        assert!(drain(&mut m, t - 1).is_empty(), "not before its time");
        m.handle_timeout(t);
        let a = drain(&mut m, t);
        let [LeaderAction::Failed(e)] = a.as_slice() else {
            panic!("{a:?}")
        };
        assert!(e.to_string().starts_with("no /clock from /plant for "), "{e}");
    }
}
