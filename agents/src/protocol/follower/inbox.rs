//! What follower j receives: its channels, filed by step and validated ([`Inbox`]).
//!
//! Layer: protocol.

use crate::control::faults::{Fate, FaultPlan};
use mas_msgs::lockstep::{Change, Liveness, Offer, StepBuffer};
use mas_msgs::validate::{validate_agent_state, Expect, MsgKind, Rejections, ValidationError};
use mas_msgs::{topics, AgentState};

/// Where a received state came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Src {
    /// The plant's measurement of this follower.
    Meas,
    /// An in-link's source: follower k's state (agent k) or the leader's (agent 0).
    Link(u32),
}

/// One input channel: a step buffer (lockstep) and the newest value that passed validation.
#[derive(Debug)]
pub struct Channel {
    pub agent: u32,
    pub topic: String,
    pub buf: StepBuffer<Vec<f64>>,
    /// Real time: the newest valid state (step, x); lockstep: the measurement in use.
    pub newest: Option<(u64, Vec<f64>)>,
    /// Lockstep: whether to wait for this source (absent after misses in a row).
    pub alive: Liveness,
    /// Whether a message was accepted yet: the first one may start the window anywhere (a node
    /// that joins a run late).
    pub synced: bool,
    /// Real time: the newest states received (step, x), oldest first, at most `lag + 1`: what
    /// a delayed link delivers.
    pub recent: std::collections::VecDeque<(u64, Vec<f64>)>,
}

impl Channel {
    fn new(agent: u32, topic: String, lookahead: u64) -> Self {
        Channel {
            agent,
            topic,
            buf: StepBuffer::new(0, lookahead),
            newest: None,
            alive: Liveness::new(0),
            synced: false,
            recent: std::collections::VecDeque::new(),
        }
    }
}

/// Absent after `misses` in a row; with `wait`, waited for all the same.
fn liveness((misses, wait): (u32, bool)) -> Liveness {
    if wait {
        Liveness::always_waited(misses)
    } else {
        Liveness::new(misses)
    }
}

/// Everything follower j has received, validated and classified by step (pure, no I/O).
#[derive(Debug)]
pub struct Inbox {
    pub n: usize,
    pub max_abs: f64,
    pub meas: Channel,
    /// One channel per subscribed in-link source (a switching graph changes them).
    pub links: Vec<Channel>,
    pub rejections: Rejections,
    /// The step buffers' look-ahead.
    lookahead: u64,
    /// Deadline misses in a row that make a source absent, and whether an absent one is waited
    /// for ([`Self::set_absent_after`]).
    absent: (u32, bool),
    /// The sources' writers hand a new subscription their history (transient local, a switching
    /// graph): its steps already passed are expected, not rejected.
    pub history: bool,
    /// Steps of in-link history kept for delayed links.
    pub lag: u64,
    /// The run's last step: anything beyond it is rejected.
    pub last: u64,
    /// A valid measurement for a step already passed (a restarted plant repeats its step).
    pub meas_repeat: Option<u64>,
    /// How much longer than the fastest one seen the last measurement took to arrive (from
    /// DDS source timestamps) [ns].
    pub meas_age_ns: i64,
    pub meas_fastest_ns: i64,
}

impl Inbox {
    /// Follower j's inbox with channels for `sources` (agent ids, 0 = the leader).
    pub fn new(j: usize, n: usize, sources: &[u32], lookahead: u64, max_abs: f64) -> Self {
        let mut ib = Inbox {
            n,
            max_abs,
            meas: Channel::new(j as u32 + 1, topics::follower_measurement(j as u32 + 1), lookahead),
            links: Vec::new(),
            rejections: Rejections::default(),
            lookahead,
            absent: (0, false),
            history: false,
            lag: 0,
            last: u64::MAX,
            meas_repeat: None,
            meas_age_ns: 0,
            meas_fastest_ns: i64::MAX,
        };
        ib.set_sources(sources, 0);
        ib
    }

    /// The channel of source `agent`, if subscribed.
    pub fn link(&self, agent: u32) -> Option<&Channel> {
        self.links.iter().find(|c| c.agent == agent)
    }

    pub fn channel(&mut self, src: Src) -> Option<&mut Channel> {
        match src {
            Src::Meas => Some(&mut self.meas),
            Src::Link(a) => self.links.iter_mut().find(|c| c.agent == a),
        }
    }

    /// Channels for exactly `sources` (a switch): kept ones keep what they hold, a new one starts
    /// at step `k` (less the delay history). Returns the sources added and removed.
    pub fn set_sources(&mut self, sources: &[u32], k: u64) -> (Vec<u32>, Vec<u32>) {
        let removed: Vec<u32> = self
            .links
            .iter()
            .map(|c| c.agent)
            .filter(|a| !sources.contains(a))
            .collect();
        self.links.retain(|c| sources.contains(&c.agent));
        let mut added = Vec::new();
        for &a in sources {
            if self.link(a).is_none() {
                let mut c = Channel::new(a, topics::agent_state(a), self.lookahead);
                c.buf.advance_to(k.saturating_sub(self.lag));
                c.alive = liveness(self.absent);
                self.links.push(c);
                added.push(a);
            }
        }
        (added, removed)
    }

    /// Sets how many deadline misses in a row make a neighbour or the leader absent (the
    /// plant, the clock master, is always waited for), and whether an absent one is still
    /// waited for (`timing.on_absent = "wait"`).
    pub fn set_absent_after(&mut self, misses: u32, wait: bool) {
        self.absent = (misses, wait);
        for c in self.links.iter_mut() {
            c.alive = liveness((misses, wait));
        }
    }

    /// Lockstep, `on_absent = "wait"`: a deadline passed before every wanted input of step k
    /// came; counts a miss for each late source and returns their agent ids.
    pub fn note_deadline(&mut self, wants: &[(u32, Option<u64>)], k: u64) -> Vec<u32> {
        let mut late = Vec::new();
        for &(a, w) in wants {
            let Some(c) = self.channel(Src::Link(a)) else { continue };
            if w.is_some_and(|s| !c.buf.is_ready(s)) {
                late.push(c.agent);
                if c.alive.missed() == Change::WentAbsent {
                    tracing::warn!(step = k, from = c.agent, "source absent: simulated time waits for it");
                } else if !c.alive.is_absent() {
                    tracing::warn!(step = k, from = c.agent, "deadline: no state yet, waiting");
                }
            }
        }
        late
    }

    /// Validates and files a message (lockstep). Returns false if it was rejected. A source's
    /// first message may start its window anywhere (joining a run late), and a measurement beyond
    /// the window moves it (the plant, the clock master, has gone on without this follower).
    pub fn offer(&mut self, src: Src, msg: AgentState) -> bool {
        let (n, max_abs, last, history) = (self.n, self.max_abs, self.last, self.history);
        let Some(ch) = self.channel(src) else { return false };
        let expect = Expect::new().agent(ch.agent).dim(n).max_abs(max_abs).last_step(last);
        let topic = ch.topic.clone();
        let mut repeat = None;
        let verdict = validate_agent_state(&msg, &expect).and_then(|()| {
            let step = msg.step;
            // a valid message, even for a past step: the sender is alive
            if ch.alive.heard() == Change::CameBack {
                tracing::warn!(from = ch.agent, step, "source is back: waiting for it again");
            }
            if (src == Src::Meas || !ch.synced) && ch.buf.classify(step) == Offer::TooFarAhead {
                ch.buf.advance_to(step);
            }
            let offer = ch.buf.offer(step, msg.x);
            ch.synced |= offer.is_stored();
            if history && src != Src::Meas && matches!(offer, Offer::Stale) {
                return Ok(()); // the writer's history, handed to a new subscription
            }
            if src == Src::Meas && matches!(offer, Offer::Stale | Offer::Duplicate) {
                repeat = Some(step);
            }
            match offer.problem(step, &ch.buf) {
                None => Ok(()),
                Some(problem) => Err(ValidationError {
                    msg: MsgKind::AgentState,
                    agent: ch.agent,
                    problem,
                }),
            }
        });
        if repeat.is_some() {
            self.meas_repeat = repeat;
        }
        match verdict {
            Ok(()) => true,
            Err(e) => {
                self.rejections.reject(&topic, &e);
                false
            }
        }
    }

    /// Real time: whether `msg` is a valid measurement of this follower (whatever its step).
    pub fn valid_measurement(&self, msg: &AgentState) -> bool {
        let expect = Expect::new().agent(self.meas.agent).dim(self.n).max_abs(self.max_abs);
        validate_agent_state(msg, &expect).is_ok()
    }

    /// Real time: keeps the newest valid value of each source.
    pub fn offer_latest(&mut self, src: Src, msg: AgentState) -> bool {
        let (n, max_abs, lag) = (self.n, self.max_abs, self.lag);
        let Some(ch) = self.channel(src) else { return false };
        let expect = Expect::new().agent(ch.agent).dim(n).max_abs(max_abs);
        match validate_agent_state(&msg, &expect) {
            Ok(()) if ch.newest.as_ref().is_none_or(|(s, _)| msg.step > *s) => {
                if src != Src::Meas {
                    ch.recent.push_back((msg.step, msg.x.clone()));
                    while ch.recent.len() as u64 > lag + 1 {
                        ch.recent.pop_front();
                    }
                }
                ch.newest = Some((msg.step, msg.x));
                true
            }
            Ok(()) => {
                let topic = ch.topic.clone();
                self.rejections.reject_other(&topic, "stale or repeated step");
                false
            }
            Err(e) => {
                let topic = ch.topic.clone();
                self.rejections.reject(&topic, &e);
                false
            }
        }
    }

    /// What this follower uses from each in-link at step k (neighbours in order, then the
    /// leader): Some(s) = the source's step-s state (s < k when the link is delayed), None = nothing
    /// (a scheduled loss or drop, or `dropped_links`).
    pub fn wants(
        sources: &[u32],
        plan: &FaultPlan,
        me: u32,
        k: u64,
        t: f64,
        dropped: &std::collections::BTreeSet<u32>,
    ) -> Vec<(u32, Option<u64>)> {
        sources
            .iter()
            .map(|&a| {
                if dropped.contains(&a) {
                    return (a, None);
                }
                match plan.fate(a, me, k, t) {
                    Fate::Deliver(s) => (a, Some(s)),
                    Fate::Lost => (a, None),
                }
            })
            .collect()
    }

    /// Whether every input this step wants from a present source is buffered.
    pub fn inputs_ready(&self, wants: &[(u32, Option<u64>)]) -> bool {
        wants.iter().all(|&(a, w)| {
            self.link(a)
                .is_none_or(|c| !c.alive.wait_for() || w.is_none_or(|s| c.buf.is_ready(s)))
        })
    }

    /// Moves every buffer past step k, keeping the last `lag` steps of in-links for delays.
    pub fn advance_past(&mut self, k: u64) {
        self.advance_to(k + 1);
    }

    /// Moves every buffer to step k (in-links keep `lag` steps of history).
    pub fn advance_to(&mut self, k: u64) {
        self.meas.buf.advance_to(k);
        let keep = k.saturating_sub(self.lag);
        for c in self.links.iter_mut() {
            c.buf.advance_to(keep);
        }
    }

    /// The newest measurement step buffered, if any.
    pub fn newest_measurement(&self) -> Option<u64> {
        self.meas.buf.ready_steps().last()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mas_msgs::Time;

    fn state(step: u64, agent: u32, x: Vec<f64>) -> AgentState {
        AgentState {
            stamp: Time::ZERO,
            step,
            agent,
            x,
        }
    }

    #[test]
    fn inbox_files_by_step_and_rejects_with_reasons() {
        // follower 1 hears follower 2
        let mut ib = Inbox::new(0, 2, &[2], 8, 1e6);
        assert!(ib.offer(Src::Link(2), state(0, 2, vec![0.6, -0.9])));
        assert!(
            ib.offer(Src::Link(2), state(3, 2, vec![0.1, 0.2])),
            "early steps are buffered"
        );
        assert!(!ib.offer(Src::Link(2), state(0, 2, vec![9.0, 9.0])), "duplicate");
        assert!(!ib.offer(Src::Link(2), state(1, 3, vec![0.0, 0.0])), "wrong agent id");
        assert!(!ib.offer(Src::Link(2), state(1, 2, vec![0.0])), "wrong length");
        assert!(!ib.offer(Src::Link(2), state(1, 2, vec![f64::NAN, 0.0])), "NaN");
        assert!(!ib.offer(Src::Link(2), state(1, 2, vec![1e300, 0.0])), "out of bounds");
        assert!(!ib.offer(Src::Link(2), state(100, 2, vec![0.0, 0.0])), "too far ahead");
        ib.last = 50;
        assert!(
            !ib.offer(Src::Link(2), state(51, 2, vec![0.0, 0.0])),
            "beyond the last step"
        );
        assert!(
            !ib.offer(Src::Meas, state(51, 1, vec![0.0, 0.0])),
            "beyond the last step"
        );
        assert!(!ib.offer(Src::Link(0), state(0, 0, vec![0.0, 0.0])), "no leader link");
        assert!(ib.inputs_ready(&Inbox::wants(
            &[2],
            &FaultPlan::default(),
            1,
            0,
            0.0,
            &Default::default()
        )));
        assert_eq!(ib.link(2).unwrap().buf.peek(0), Some(&vec![0.6, -0.9]));
        ib.advance_past(0);
        assert!(!ib.offer(Src::Link(2), state(0, 2, vec![0.6, -0.9])), "stale");
        assert_eq!(ib.link(2).unwrap().buf.peek(1), None);
        let c = ib.rejections.counts();
        for reason in [
            "duplicate step",
            "unexpected agent id",
            "wrong length",
            "non-finite value",
            "value out of bounds",
            "step too far ahead",
            "stale step",
            "step beyond the run's last step",
        ] {
            assert_eq!(
                c.get(&format!("/follower_2/state: {reason}")),
                Some(&1),
                "{reason}: {c:?}"
            );
        }
    }

    #[test]
    fn latest_keeps_the_newest() {
        let mut ib = Inbox::new(0, 2, &[0], 8, 1e6);
        assert!(ib.offer_latest(Src::Link(0), state(5, 0, vec![1.0, 2.0])));
        assert!(!ib.offer_latest(Src::Link(0), state(4, 0, vec![3.0, 4.0])));
        assert_eq!(ib.link(0).unwrap().newest, Some((5, vec![1.0, 2.0])));
    }
}
