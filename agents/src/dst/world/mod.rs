//! One simulated run: every node's machine in one thread over a simulated network, driven by
//! a [`Schedule`]. Reliable links deliver in order per writer and reader (a lost sample holds
//! back the ones after it until it is repaired); on best-effort ones (`/clock`, or
//! `timing.qos = "best_effort"`) a lost sample is gone; a killed node loses its in-flight work and
//! comes back from its last checkpoint; a paused one handles nothing until it is continued;
//! a node's readers and writers match `match_delay` after it starts; state writers of a
//! switching graph hand a new reader their history (transient local).
//!
//! Layer: dst.

use super::schedule::{Fault, NodeId, Rng, Schedule};

mod actions;
use crate::protocol::assembly::{Assembler, Part};
use crate::protocol::follower::{FollowerAction, FollowerCheckpoint, FollowerEvent, FollowerMachine, FollowerSetup};
use crate::protocol::plant::{PlantAction, PlantCheckpoint, PlantEvent, PlantMachine};
use crate::scenario::Scenario;
use leader::protocol::{LeaderAction, LeaderEvent, LeaderMachine};
use mas_msgs::machine::{Machine, Nanos};
use mas_msgs::{AgentState, Clock, Control, ControllerState};
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, VecDeque};

/// What travels on a simulated link.
#[derive(Debug, Clone)]
pub(super) enum Payload {
    /// An agent's state (agent 0 = the leader) to a follower.
    State(AgentState),
    Meas(AgentState),
    Control(Control),
    Clock(Clock),
    Acked,
}

/// What the recorder is sent.
#[derive(Debug, Clone)]
pub(super) enum Recorded {
    Leader(AgentState),
    Meas(AgentState),
    Cs(ControllerState),
}

impl Recorded {
    /// The record's part and step this sample fills.
    fn part_step(&self) -> (Part, u64) {
        match self {
            Recorded::Leader(m) => (Part::Leader, m.step),
            Recorded::Meas(m) => (Part::Measurement(m.agent as usize - 1), m.step),
            Recorded::Cs(m) => (Part::ControllerState(m.agent as usize - 1), m.step),
        }
    }
}

#[derive(Debug)]
enum Ev {
    /// `payload` on `from`'s writer (its topic), to `to`.
    Deliver {
        from: NodeId,
        to: NodeId,
        inc: u32,
        payload: Payload,
    },
    /// `r` from `from` (incarnation `inc`) to the recorder; `repaired`: lost once and sent
    /// again, which only a live writer does.
    Record {
        from: NodeId,
        inc: u32,
        repaired: bool,
        r: Recorded,
    },
    Timer {
        node: NodeId,
        inc: u32,
        at: Nanos,
    },
    Fault(usize),
    Restart(NodeId),
    /// Follower j's new subscription to agent a matched: the writer's history arrives.
    Matched {
        j: usize,
        inc: u32,
        a: u32,
    },
}

enum Proto {
    Leader(Box<LeaderMachine>),
    Follower(Box<FollowerMachine>),
    Plant(Box<PlantMachine>),
}

/// A node's machine and what the world knows of it.
struct Slot {
    id: NodeId,
    proto: Option<Proto>,
    inc: u32,
    paused_until: Nanos,
    dying_after: Option<usize>,
    timer_at: Option<Nanos>,
    done: bool,
    failed: Option<String>,
    follower_cp: Option<FollowerCheckpoint>,
    /// A follower's journal: its controller states of the last `timing.depth` steps.
    journal: VecDeque<ControllerState>,
    /// The plant's: its states x of the last `timing.depth` steps.
    plant_journal: VecDeque<(u64, Vec<f64>)>,
    plant_cp: Option<PlantCheckpoint>,
    /// A follower's subscriptions: source agent -> matched from.
    subs: BTreeMap<u32, Nanos>,
    restarts: u32,
    /// How long the kill under way keeps it down.
    down: Nanos,
}

/// How a simulated run ended.
#[derive(Debug, Default)]
pub struct Ending {
    pub sim_ns: Nanos,
    pub events: u64,
    /// Nodes that failed, with their error.
    pub failed: Vec<(NodeId, String)>,
    /// Nodes that never finished.
    pub unfinished: Vec<NodeId>,
    pub restarts: u32,
    /// (step, topic) recorded twice with different values.
    pub conflicts: Vec<(u64, String)>,
    /// The schedule's first fault that can make a node fall back (a kill, a pause, a sample or
    /// a match slower than a third of the deadline), with the plant's step at that time.
    pub first_cause: Option<Cause>,
    /// The plant's divergence error, if it ended the run with one.
    pub diverged: Option<String>,
    /// When the plant first published the run's last step.
    pub last_step_at: Option<Nanos>,
    /// The leader's samples to the recorder that its killed writer took with it (the plant's
    /// and a follower's journal say their own again).
    pub lost_with_writer: super::Lost,
}

/// A fault of the schedule that can make a source miss a deadline.
#[derive(Debug, Clone)]
pub struct Cause {
    pub at: Nanos,
    /// The newest step the plant had published by then: every row before it was final.
    pub step: u64,
    pub what: String,
}

pub(super) struct World<'a> {
    sc: &'a Scenario,
    s: &'a Schedule,
    rng: Rng,
    /// The recorder's links' losses, drawn apart from `rng`: each seed's run is what it was
    /// before they were drawn.
    record_rng: Rng,
    /// The draws of the samples of a journal said again (a resumed plant's or follower's).
    replay_rng: Rng,
    now: Nanos,
    seq: u64,
    queue: BinaryHeap<Reverse<(Nanos, u64)>>,
    evs: BTreeMap<u64, Ev>,
    slots: Vec<Slot>,
    /// In-order delivery: the last arrival per (writer, reader).
    links: BTreeMap<(NodeId, NodeId), Nanos>,
    /// State writers' history (switching graphs): agent -> last samples.
    history: BTreeMap<u32, VecDeque<AgentState>>,
    depth: usize,
    /// The newest step the plant published.
    plant_step: u64,
    /// A transit this slow or slower can cost a deadline (a step is three hops) [ns].
    slow: Nanos,
    /// Print every event (`MAS_DST_TRACE=1`, for a seed being replayed).
    trace: bool,
    pub recorder: Assembler,
    pub ending: Ending,
}

fn idx(sc: &Scenario, id: NodeId) -> usize {
    match id {
        NodeId::Leader => 0,
        NodeId::Plant => 1,
        NodeId::Follower(j) => 2 + j.min(sc.followers()),
    }
}

impl<'a> World<'a> {
    pub fn new(sc: &'a Scenario, s: &'a Schedule) -> Result<Self, String> {
        let mut ids = vec![NodeId::Leader, NodeId::Plant];
        ids.extend((0..sc.followers()).map(NodeId::Follower));
        let slots = ids
            .into_iter()
            .map(|id| Slot {
                id,
                proto: None,
                inc: 0,
                paused_until: 0,
                dying_after: None,
                timer_at: None,
                done: false,
                failed: None,
                follower_cp: None,
                journal: VecDeque::new(),
                plant_journal: VecDeque::new(),
                plant_cp: None,
                subs: BTreeMap::new(),
                restarts: 0,
                down: 0,
            })
            .collect();
        let mut w = World {
            sc,
            s,
            rng: super::schedule::Rng::new(s.seed.wrapping_mul(31).wrapping_add(7)),
            record_rng: super::schedule::Rng::new(s.seed.wrapping_mul(37).wrapping_add(11)),
            replay_rng: super::schedule::Rng::new(s.seed.wrapping_mul(41).wrapping_add(13)),
            now: 0,
            seq: 0,
            queue: BinaryHeap::new(),
            evs: BTreeMap::new(),
            slots,
            links: BTreeMap::new(),
            history: BTreeMap::new(),
            depth: sc.timing.leader_window() as usize + 2,
            plant_step: 0,
            slow: mas_msgs::machine::nanos(sc.timing.deadline()) / 3,
            trace: std::env::var_os("MAS_DST_TRACE").is_some(),
            recorder: Assembler::new(sc),
            ending: Ending::default(),
        };
        for (i, f) in s.faults.iter().enumerate() {
            let at = match f {
                Fault::Kill { at, .. } | Fault::Pause { at, .. } => *at,
            };
            w.push(at, Ev::Fault(i));
        }
        // the plant last: its discovery waits for every follower's measurement reader
        let mut order: Vec<NodeId> = (0..sc.followers()).map(NodeId::Follower).collect();
        order.extend([NodeId::Leader, NodeId::Plant]);
        for id in order {
            w.start(id, false)?;
        }
        Ok(w)
    }

    fn push(&mut self, at: Nanos, ev: Ev) {
        self.seq += 1;
        self.queue.push(Reverse((at, self.seq)));
        self.evs.insert(self.seq, ev);
    }

    /// Notes a fault that can cost a deadline, if it is the first.
    fn cause(&mut self, what: impl FnOnce() -> String) {
        if self.ending.first_cause.is_none() {
            self.ending.first_cause = Some(Cause {
                at: self.now,
                step: self.plant_step,
                what: what(),
            });
        }
    }

    fn slot(&mut self, id: NodeId) -> &mut Slot {
        let i = idx(self.sc, id);
        &mut self.slots[i]
    }

    /// Starts (or restarts) a node: a follower or the plant from its last checkpoint. Its
    /// machine starts once its discovery wait is over: every link to a live peer is matched.
    fn start(&mut self, id: NodeId, restart: bool) -> Result<(), String> {
        let sc = self.sc;
        let now = self.now;
        let slot = self.slot(id);
        slot.timer_at = None;
        let proto = match id {
            NodeId::Leader => {
                let n = sc.n;
                Proto::Leader(Box::new(LeaderMachine::new(sc.leader.clone(), sc.timing.clone(), n)))
            }
            NodeId::Plant => {
                let mut m = PlantMachine::new(sc, slot.plant_cp.clone()).map_err(|e| e.to_string())?;
                if slot.plant_cp.is_some() {
                    m.set_replay(slot.plant_journal.iter().cloned().collect());
                }
                Proto::Plant(Box::new(m))
            }
            NodeId::Follower(j) => {
                let f = FollowerMachine::new(
                    sc,
                    FollowerSetup {
                        j,
                        keep_subscriptions: false,
                        resume: slot.follower_cp.clone(),
                        replay: slot.journal.iter().cloned().collect(),
                    },
                )
                .map_err(|e| e.to_string())?;
                slot.subs = f.sources().into_iter().map(|a| (a, now)).collect();
                Proto::Follower(Box::new(f))
            }
        };
        slot.proto = Some(proto);
        if restart {
            slot.restarts += 1;
            let subs: Vec<u32> = slot.subs.keys().copied().collect();
            if let NodeId::Follower(j) = id {
                let inc = slot.inc;
                for a in subs {
                    self.push(now, Ev::Matched { j, inc, a });
                }
            }
        }
        self.run_node(id);
        Ok(())
    }

    /// Schedules `payload` from `from` to `to`, in order on that link, unless `to` is dead.
    fn send(&mut self, from: NodeId, to: NodeId, payload: Payload) {
        let now = self.now;
        let to_slot = self.slot(to);
        if to_slot.proto.is_none() {
            return;
        }
        let inc = to_slot.inc;
        let mut at = now + self.rng.range(self.s.delay.0, self.s.delay.1);
        if self.rng.chance(self.s.loss) {
            // reliable: repaired after a heartbeat; best effort (/clock, or `timing.qos`): gone
            if self.best_effort(&payload) {
                self.cause(|| format!("a sample {from} -> {to} lost (best effort)"));
                return;
            }
            at += self.s.repair;
        }
        let last = self.links.entry((from, to)).or_insert(0);
        at = at.max(*last + 1);
        *last = at;
        if at - now >= self.slow {
            self.cause(|| format!("a sample {from} -> {to} {} ms on the way", (at - now) / 1_000_000));
        }
        if self.rng.chance(self.s.duplicate) {
            let again = at + self.rng.range(0, self.s.repair);
            self.push_delivery(again, (from, to, inc), payload.clone());
        }
        if self.rng.chance(self.s.malformed) {
            let bad = super::malformed(&mut self.rng, &payload, self.sc.timing.steps());
            self.push_delivery(at, (from, to, inc), bad);
        }
        self.push_delivery(at, (from, to, inc), payload);
    }

    /// `payload` on `from`'s writer reaches `to` (incarnation `inc`) at `at`.
    fn push_delivery(&mut self, at: Nanos, (from, to, inc): (NodeId, NodeId, u32), payload: Payload) {
        self.push(at, Ev::Deliver { from, to, inc, payload });
    }

    /// Whether `payload`'s topic is best effort: `/clock` always (ROS 2's clock QoS), the
    /// others as `timing.qos` says.
    fn best_effort(&self, payload: &Payload) -> bool {
        matches!(payload, Payload::Clock(_)) || self.sc.timing.qos_kind() == mas_msgs::qos::QosKind::BestEffort
    }

    /// `r` from `from`'s writer to the recorder: reliable, so a lost sample is repaired after a
    /// heartbeat, by the writer; one that dies first takes it with it.
    fn record(&mut self, from: NodeId, r: Recorded) {
        let mut at = self.now + self.rng.range(self.s.delay.0, self.s.delay.1);
        let repaired = self.record_rng.chance(self.s.loss);
        if repaired {
            at += self.s.repair;
        }
        let inc = self.slot(from).inc;
        self.push(at, Ev::Record { from, inc, repaired, r });
    }

    /// An agent's state to every follower subscribed to it, into the writer's history.
    fn publish_state(&mut self, from: NodeId, agent: u32, st: AgentState) {
        if self.sc.graphs.switches() {
            let h = self.history.entry(agent).or_default();
            h.push_back(st.clone());
            while h.len() > self.depth {
                h.pop_front();
            }
        }
        let now = self.now;
        let to: Vec<NodeId> = self
            .slots
            .iter()
            .filter(|s| s.subs.get(&agent).is_some_and(|&m| now >= m))
            .map(|s| s.id)
            .collect();
        for t in to {
            self.send(from, t, Payload::State(st.clone()));
        }
    }

    /// Runs node `id`'s machine until it has nothing to do, carrying out its actions.
    fn run_node(&mut self, id: NodeId) {
        let now = self.now;
        loop {
            let slot = self.slot(id);
            let Some(proto) = slot.proto.as_mut() else { return };
            let act = match proto {
                Proto::Leader(m) => m.poll_action(now).map(Act::Leader),
                Proto::Follower(m) => m.poll_action(now).map(Act::Follower),
                Proto::Plant(m) => m.poll_action(now).map(Act::Plant),
            };
            let Some(act) = act else { break };
            if let Some(n) = slot.dying_after.as_mut() {
                if *n == 0 {
                    self.die(id);
                    return;
                }
                *n -= 1;
            }
            if self.trace {
                eprintln!("{:.9}   {id} {act:?}", now as f64 / 1e9);
            }
            self.carry_out(id, act);
        }
        self.arm(id);
    }

    fn arm(&mut self, id: NodeId) {
        let slot = self.slot(id);
        let Some(proto) = slot.proto.as_ref() else { return };
        let t = match proto {
            Proto::Leader(m) => m.poll_timeout(),
            Proto::Follower(m) => m.poll_timeout(),
            Proto::Plant(m) => m.poll_timeout(),
        };
        if t.is_none() {
            slot.timer_at = None;
        } else if t != slot.timer_at {
            slot.timer_at = t;
            let (inc, at) = (slot.inc, t.unwrap_or(0));
            self.push(at.max(self.now), Ev::Timer { node: id, inc, at });
        }
    }

    fn die(&mut self, id: NodeId) {
        let now = self.now;
        let slot = self.slot(id);
        let down = slot.down;
        slot.proto = None;
        slot.dying_after = None;
        slot.inc += 1;
        slot.subs.clear();
        // up again after `down`, and its discovery wait
        let wait = self.rng.range(self.s.match_delay.0, self.s.match_delay.1);
        self.push(now + down + wait, Ev::Restart(id));
    }

    /// Hands `payload`, from `from`'s writer, to node `to`'s machine. A state is filed under
    /// the writer it came on, as a node's subscription files it, whatever agent it claims to be.
    fn deliver(&mut self, from: NodeId, to: NodeId, payload: Payload) {
        let now = self.now;
        let Some(proto) = self.slot(to).proto.as_mut() else {
            return;
        };
        match (proto, payload) {
            (Proto::Leader(m), Payload::Clock(c)) => m.handle(now, LeaderEvent::Clock(c)),
            (Proto::Follower(m), Payload::Meas(msg)) => m.handle(now, FollowerEvent::Measurement { msg, late_ns: 0 }),
            (Proto::Follower(m), Payload::State(msg)) => {
                let from = match from {
                    NodeId::Leader => 0,
                    NodeId::Follower(k) => k as u32 + 1,
                    NodeId::Plant => return, // the plant writes no states
                };
                m.handle(now, FollowerEvent::State { from, msg })
            }
            (Proto::Plant(m), Payload::Control(msg)) => {
                let j = (msg.agent as usize).wrapping_sub(1);
                m.handle(now, PlantEvent::Control { j, msg })
            }
            (Proto::Plant(m), Payload::Acked) => m.handle(now, PlantEvent::Acknowledged),
            (Proto::Follower(m), Payload::Clock(c)) => m.handle(now, FollowerEvent::Clock(c)),
            _ => {}
        }
        self.run_node(to);
    }

    fn fault(&mut self, i: usize) {
        let f = self.s.faults[i].clone();
        let plant_done = self.slot(NodeId::Plant).done;
        match f {
            Fault::Kill { node, cut, down, .. } => {
                let slot = self.slot(node);
                if slot.done || slot.proto.is_none() || plant_done {
                    return;
                }
                slot.down = down;
                slot.dying_after = Some(cut);
                self.cause(|| format!("{node} killed"));
                if cut == 0 {
                    self.die(node);
                }
            }
            Fault::Pause { node, for_ns, .. } => {
                let now = self.now;
                let slot = self.slot(node);
                slot.paused_until = slot.paused_until.max(now + for_ns);
                self.cause(|| format!("{node} paused"));
            }
        }
    }

    /// Runs the world until nothing is left to happen (every node done, its last samples
    /// delivered) or `limit`.
    pub fn run(&mut self, limit: Nanos) {
        while let Some(Reverse((at, seq))) = self.queue.pop() {
            let ev = self.evs.remove(&seq).expect("every queued event is stored");
            if at > limit {
                break;
            }
            if let Ev::Timer { node, inc, at: t } = ev {
                // a timer re-armed or of a node since restarted: nothing happens
                let slot = self.slot(node);
                if slot.inc != inc || slot.timer_at != Some(t) {
                    continue;
                }
            }
            self.now = at;
            self.ending.events += 1;
            if self.trace {
                eprintln!("{:.9} {ev:?}", at as f64 / 1e9);
            }
            if let Some(node) = ev_node(&ev) {
                let slot = self.slot(node);
                if slot.paused_until > at {
                    let until = slot.paused_until;
                    self.push(until, ev);
                    continue;
                }
            }
            match ev {
                Ev::Deliver { from, to, inc, payload } => {
                    if self.slot(to).inc == inc {
                        self.deliver(from, to, payload);
                    }
                }
                Ev::Record { from, inc, repaired, r } => {
                    // a sample the writer had to send again is lost if it died meanwhile
                    if !repaired || self.slot(from).inc == inc {
                        self.recorded(r);
                    } else {
                        self.ending.lost_with_writer.insert(r.part_step());
                    }
                }
                Ev::Timer { node, inc, at } => {
                    let slot = self.slot(node);
                    if slot.inc == inc && slot.timer_at == Some(at) {
                        slot.timer_at = None;
                        if let Some(p) = slot.proto.as_mut() {
                            match p {
                                Proto::Leader(m) => m.handle_timeout(at),
                                Proto::Follower(m) => m.handle_timeout(at),
                                Proto::Plant(m) => m.handle_timeout(at),
                            }
                        }
                        self.run_node(node);
                    }
                }
                Ev::Fault(i) => self.fault(i),
                Ev::Restart(node) => {
                    if !self.slot(NodeId::Plant).done || node == NodeId::Plant {
                        if let Err(e) = self.start(node, true) {
                            self.failed(node, e);
                        }
                    }
                }
                Ev::Matched { j, inc, a } => self.matched(j, inc, a),
            }
        }
        self.finish();
    }

    /// A new subscription of follower j to agent a matched: the writer's history (transient
    /// local on a switching graph).
    fn matched(&mut self, j: usize, inc: u32, a: u32) {
        let id = NodeId::Follower(j);
        if self.slot(id).inc != inc || !self.sc.graphs.switches() {
            return;
        }
        let from = if a == 0 {
            NodeId::Leader
        } else {
            NodeId::Follower(a as usize - 1)
        };
        let h: Vec<AgentState> = self
            .history
            .get(&a)
            .map(|h| h.iter().cloned().collect())
            .unwrap_or_default();
        for st in h {
            self.send(from, id, Payload::State(st));
        }
    }

    fn finish(&mut self) {
        self.ending.sim_ns = self.now;
        for s in &self.slots {
            self.ending.restarts += s.restarts;
            if let Some(e) = &s.failed {
                self.ending.failed.push((s.id, e.clone()));
            } else if !(s.done || s.proto.is_none() && self.slots[1].done) {
                self.ending.unfinished.push(s.id);
            }
        }
    }
}

#[derive(Debug)]
enum Act {
    Leader(LeaderAction),
    Follower(FollowerAction),
    Plant(PlantAction),
}

fn ev_node(ev: &Ev) -> Option<NodeId> {
    match ev {
        Ev::Deliver { to, .. } => Some(*to),
        Ev::Timer { node, .. } => Some(*node),
        Ev::Matched { j, .. } => Some(NodeId::Follower(*j)),
        _ => None,
    }
}
