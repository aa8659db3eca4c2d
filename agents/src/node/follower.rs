//! Follower j as a node: receives its measurement from the plant, re-publishes its state for
//! its out-neighbours, receives its in-neighbours' states (and the leader's if b_j > 0), runs
//! [`FollowerController`] and publishes u_j and its internal signals.

use super::params::{self, LinkPolicy};
use super::{latency_ns, wall_ns, Rejections, StepStats};
use crate::control::controller::{FollowerController, Inputs};
use crate::control::faults::{Fate, FaultPlan};
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use futures::FutureExt;
use mas_msgs::discovery::{wait_for_matches, Requirement};
use mas_msgs::lockstep::{Change, Liveness, Offer, StepBuffer};
use mas_msgs::node::{create_publisher, create_subscription, spawn_spinner};
use mas_msgs::rosargs::RosArgs;
use mas_msgs::validate::{validate_agent_state, Expect, MsgKind, ValidationError};
use mas_msgs::{topics, AgentState, Control, ControllerState, Time};
use ros2_client::{MessageInfo, Subscription};
use std::path::PathBuf;
use std::time::Duration;
use tokio::time::{timeout_at, Instant};

/// Where a received state came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Src {
    /// The plant's measurement of this follower.
    Meas,
    /// In-neighbour number m (in [`FollowerController::neighbours`] order).
    Neigh(usize),
    Leader,
}

/// One input channel: a step buffer (lockstep) and the last value that passed validation.
#[derive(Debug)]
pub struct Channel {
    pub agent: u32,
    pub topic: String,
    pub buf: StepBuffer<Vec<f64>>,
    pub held: Option<(u64, Vec<f64>)>,
    /// Lockstep: whether to wait for this source (absent after misses in a row).
    pub alive: Liveness,
    /// Whether a message was accepted yet: the first one may start the window anywhere (a node
    /// that joins a run late).
    pub synced: bool,
    /// Real time: the newest states received (step, x), oldest first, at most `lag + 1`: what
    /// a delayed link delivers.
    pub recent: std::collections::VecDeque<(u64, Vec<f64>)>,
    /// Real time: the value a `hold` link uses while it is down, frozen when it went down.
    pub frozen: Option<Option<Vec<f64>>>,
}

/// Everything follower j has received, validated and classified by step (pure, no I/O).
#[derive(Debug)]
pub struct Inbox {
    pub n: usize,
    pub max_abs: f64,
    pub meas: Channel,
    pub neigh: Vec<Channel>,
    pub leader: Option<Channel>,
    pub rejections: Rejections,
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
    pub fn new(
        j: usize,
        n: usize,
        neighbours: &[(usize, f64)],
        hears_leader: bool,
        lookahead: u64,
        max_abs: f64,
    ) -> Self {
        let ch = |agent: u32, topic: String| Channel {
            agent,
            topic,
            buf: StepBuffer::new(0, lookahead),
            held: None,
            alive: Liveness::new(0),
            synced: false,
            recent: std::collections::VecDeque::new(),
            frozen: None,
        };
        Inbox {
            n,
            max_abs,
            meas: ch(j as u32 + 1, topics::follower_measurement(j as u32 + 1)),
            neigh: neighbours
                .iter()
                .map(|(k, _)| ch(*k as u32 + 1, topics::follower_state(*k as u32 + 1)))
                .collect(),
            leader: hears_leader.then(|| ch(topics::LEADER_AGENT, topics::LEADER_STATE.to_string())),
            rejections: Rejections::default(),
            lag: 0,
            last: u64::MAX,
            meas_repeat: None,
            meas_age_ns: 0,
            meas_fastest_ns: i64::MAX,
        }
    }

    pub fn channel(&mut self, src: Src) -> Option<&mut Channel> {
        match src {
            Src::Meas => Some(&mut self.meas),
            Src::Neigh(m) => self.neigh.get_mut(m),
            Src::Leader => self.leader.as_mut(),
        }
    }

    /// Sets how many deadline misses in a row make a neighbour or the leader absent (the
    /// plant, the clock master, is always waited for), and whether an absent one is still
    /// waited for (`timing.on_absent = "wait"`).
    pub fn set_absent_after(&mut self, misses: u32, wait: bool) {
        for c in self.neigh.iter_mut().chain(self.leader.as_mut()) {
            c.alive = if wait {
                Liveness::always_waited(misses)
            } else {
                Liveness::new(misses)
            };
        }
    }

    /// Lockstep, `on_absent = "wait"`: a deadline passed before every wanted input of step k
    /// came; counts a miss for each late source and returns their agent ids.
    pub fn note_deadline(&mut self, wants: &[Option<u64>], k: u64) -> Vec<u32> {
        let mut late = Vec::new();
        for (c, w) in self.neigh.iter_mut().chain(self.leader.as_mut()).zip(wants) {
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
        let (n, max_abs, last) = (self.n, self.max_abs, self.last);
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

    /// Real time: keeps the newest valid value of each source.
    pub fn offer_latest(&mut self, src: Src, msg: AgentState) -> bool {
        let (n, max_abs, lag) = (self.n, self.max_abs, self.lag);
        let Some(ch) = self.channel(src) else { return false };
        let expect = Expect::new().agent(ch.agent).dim(n).max_abs(max_abs);
        match validate_agent_state(&msg, &expect) {
            Ok(()) if ch.held.as_ref().is_none_or(|(s, _)| msg.step > *s) => {
                if src != Src::Meas {
                    ch.recent.push_back((msg.step, msg.x.clone()));
                    while ch.recent.len() as u64 > lag + 1 {
                        ch.recent.pop_front();
                    }
                }
                ch.held = Some((msg.step, msg.x));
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
        &self,
        plan: &FaultPlan,
        me: u32,
        k: u64,
        t: f64,
        dropped: &std::collections::BTreeSet<u32>,
    ) -> Vec<Option<u64>> {
        self.neigh
            .iter()
            .chain(self.leader.as_ref())
            .map(|c| {
                if dropped.contains(&c.agent) {
                    return None;
                }
                match plan.fate(c.agent, me, k, t) {
                    Fate::Deliver(s) => Some(s),
                    Fate::Lost => None,
                }
            })
            .collect()
    }

    /// Whether every input this step wants from a present source is buffered.
    pub fn inputs_ready(&self, wants: &[Option<u64>]) -> bool {
        self.neigh
            .iter()
            .chain(self.leader.as_ref())
            .zip(wants)
            .all(|(c, w)| !c.alive.wait_for() || w.is_none_or(|s| c.buf.is_ready(s)))
    }

    /// Moves every buffer past step k, keeping the last `lag` steps of in-links for delays.
    pub fn advance_past(&mut self, k: u64) {
        self.advance_to(k + 1);
    }

    /// Moves every buffer to step k (in-links keep `lag` steps of history).
    pub fn advance_to(&mut self, k: u64) {
        self.meas.buf.advance_to(k);
        let keep = k.saturating_sub(self.lag);
        for c in self.neigh.iter_mut().chain(self.leader.as_mut()) {
            c.buf.advance_to(keep);
        }
    }

    /// The newest measurement step buffered, if any.
    pub fn newest_measurement(&self) -> Option<u64> {
        self.meas.buf.ready_steps().last()
    }
}

impl Channel {
    /// Step k's value if it arrived (it becomes the held value), else the held value.
    /// Returns (value, arrived in time).
    pub fn take_or_hold(&mut self, k: u64) -> (Option<&[f64]>, bool) {
        if let Some(x) = self.buf.take(k) {
            self.held = Some((k, x));
            (self.held.as_ref().map(|(_, x)| x.as_slice()), true)
        } else {
            (self.held.as_ref().map(|(_, x)| x.as_slice()), false)
        }
    }
}

type Item = (Src, ros2_client::ReadResult<(AgentState, MessageInfo)>);

/// A follower this many steps behind the plant or less integrates over the gap; further behind
/// it re-initialises its filter and estimates as a restarted one does.
pub const MAX_CATCH_UP: u64 = 20;

/// How long a follower left far behind reads its backlog before it picks the current step.
pub const RESYNC: Duration = Duration::from_millis(50);

/// Runs follower j (0-based) until the run ends.
pub async fn run(
    sc: Scenario,
    j: usize,
    stats_path: Option<PathBuf>,
    checkpoint: Option<super::Checkpointing>,
    ros: RosArgs,
) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let agent = j as u32 + 1;
    let name = topics::follower_node(agent);
    let timing = sc.timing.clone();
    let n = sc.n;
    let ctx = mas_msgs::domain::context_from_env().map_err(|x| e(&x))?;
    let mut ctrl = FollowerController::new(sc.controller_config(j));
    let neighbours = ctrl.neighbours().to_vec();
    let hears_leader = sc.graph.b[j] > 0.0;
    let in_links: Vec<u32> = neighbours
        .iter()
        .map(|(k, _)| *k as u32 + 1)
        .chain(hears_leader.then_some(topics::LEADER_AGENT))
        .collect();
    let fqn = params::node_fqn(&name, &ros);
    let (mut node, generation) = params::create_param_node(
        &ctx,
        &fqn,
        params::follower_defaults(&sc),
        &ros.params,
        true,
        move |n: &str, v: &ros2_client::ParameterValue| params::check_follower_param(&in_links, n, v),
    )?;
    let profile = timing.qos_kind().profile(timing.depth);
    let meas_sub: Subscription<AgentState> =
        create_subscription(&ctx, &mut node, &topics::follower_measurement(agent), &profile).map_err(|x| e(&x))?;
    let mut neigh_subs: Vec<Subscription<AgentState>> = Vec::new();
    for (k, _) in &neighbours {
        neigh_subs.push(
            create_subscription(&ctx, &mut node, &topics::follower_state(*k as u32 + 1), &profile)
                .map_err(|x| e(&x))?,
        );
    }
    let leader_sub: Option<Subscription<AgentState>> = if hears_leader {
        Some(create_subscription(&ctx, &mut node, topics::LEADER_STATE, &profile).map_err(|x| e(&x))?)
    } else {
        None
    };
    let state_pub =
        create_publisher::<AgentState>(&ctx, &mut node, &topics::follower_state(agent), &profile).map_err(|x| e(&x))?;
    let control_pub =
        create_publisher::<Control>(&ctx, &mut node, &topics::follower_control(agent), &profile).map_err(|x| e(&x))?;
    let cs_pub =
        create_publisher::<ControllerState>(&ctx, &mut node, &topics::follower_controller_state(agent), &profile)
            .map_err(|x| e(&x))?;
    let spinner = spawn_spinner(&mut node).map_err(|x| e(&x))?;

    // who listens to us: followers k with a_kj > 0
    let out: Vec<String> = (0..sc.followers())
        .filter(|&k| sc.graph.a[(k, j)] > 0.0)
        .map(|k| topics::follower_node(k as u32 + 1))
        .collect();
    let state_topic = topics::follower_state(agent);
    let meas_topic = topics::follower_measurement(agent);
    let control_topic = topics::follower_control(agent);
    let cs_topic = topics::follower_controller_state(agent);
    let neigh_topics: Vec<String> = neighbours
        .iter()
        .map(|(k, _)| topics::follower_state(*k as u32 + 1))
        .collect();
    let mut reqs = vec![
        Requirement::new(&meas_sub, meas_topic.clone(), 1).peers([topics::PLANT_NODE]),
        Requirement::new(&state_pub, state_topic.clone(), out.len()).peers(out.clone()),
        Requirement::new(&control_pub, control_topic.clone(), 1).peers([topics::PLANT_NODE]),
        Requirement::new(&cs_pub, cs_topic.clone(), 1).peers([topics::RECORDER_NODE]),
    ];
    for (m, sub) in neigh_subs.iter().enumerate() {
        reqs.push(
            Requirement::new(sub, neigh_topics[m].clone(), 1)
                .peers([topics::follower_node(neighbours[m].0 as u32 + 1)]),
        );
    }
    if let Some(s) = &leader_sub {
        reqs.push(Requirement::new(s, topics::LEADER_STATE, 1).peers([topics::LEADER_NODE]));
    }
    wait_for_matches(&node, &reqs, timing.discovery_timeout())
        .await
        .map_err(|x| e(&x))?;
    drop(reqs);
    tracing::info!(follower = agent, neighbours = ?neigh_topics, leader = hears_leader, "discovered its peers");

    let mut streams: Vec<futures::stream::BoxStream<'_, Item>> =
        vec![meas_sub.async_stream().map(|r| (Src::Meas, r)).boxed()];
    for (m, s) in neigh_subs.iter().enumerate() {
        streams.push(s.async_stream().map(move |r| (Src::Neigh(m), r)).boxed());
    }
    if let Some(s) = &leader_sub {
        streams.push(s.async_stream().map(|r| (Src::Leader, r)).boxed());
    }
    let mut merged = select_all(streams);
    let mut inbox = Inbox::new(
        j,
        n,
        &neighbours,
        hears_leader,
        timing.depth as u64,
        sc.divergence_bound,
    );
    inbox.lag = sc.faults.max_delay(agent);
    inbox.last = timing.steps();
    let mut publishers = Publishers {
        agent,
        state: &state_pub,
        control: &control_pub,
        cs: &cs_pub,
        outlet: mas_msgs::publish::Outlet::default(),
        on_full: match timing.mode {
            Mode::Lockstep => mas_msgs::publish::OnFull::Retry(timing.absent_timeout()),
            Mode::Realtime => mas_msgs::publish::OnFull::Drop,
        },
        last_control: None,
        last_state: None,
        last_repeat: None,
    };
    let mut live = Live {
        node: &node,
        generation,
        seen: u64::MAX,
        links: Links::default(),
    };
    live.refresh(&sc, &mut ctrl);
    let result = match timing.mode {
        Mode::Lockstep => {
            lockstep(
                &sc,
                &mut ctrl,
                &mut inbox,
                &mut merged,
                &mut publishers,
                &mut live,
                stats_path,
                checkpoint.as_ref(),
            )
            .await
        }
        Mode::Realtime => {
            realtime(
                &sc,
                &mut ctrl,
                &mut inbox,
                &mut merged,
                &mut publishers,
                &mut live,
                stats_path,
            )
            .await
        }
    };
    drop(live);
    if publishers.outlet.total() > 0 {
        tracing::warn!(refusals = ?publishers.outlet.would_block, dropped = ?publishers.outlet.dropped, "writes refused by a full send window");
    }
    mas_msgs::report::append(
        name.trim_start_matches('/'),
        &serde_json::json!({"publish": publishers.outlet.to_json(), "rejected": inbox.rejections.total()}),
    );
    if inbox.rejections.total() > 0 {
        tracing::warn!(rejected = inbox.rejections.total(), counts = ?inbox.rejections.counts(), "messages rejected during the run");
    }
    // let reliable writers deliver their last samples before the participant goes away
    tokio::time::sleep(super::LINGER).await;
    drop(merged);
    drop((state_pub, control_pub, cs_pub, meas_sub, neigh_subs, leader_sub));
    spinner
        .shutdown(node, Duration::from_secs(2))
        .await
        .map_err(|x| e(&x))?;
    result
}

/// Link faults in force: sources to ignore and the policy for missing or ignored links.
#[derive(Debug, Clone, Default)]
pub struct Links {
    pub dropped: std::collections::BTreeSet<u32>,
    pub policy: LinkPolicy,
}

/// Parameters that apply while the node runs (set through the rcl_interfaces services).
struct Live<'a> {
    node: &'a ros2_client::Node,
    generation: std::sync::Arc<std::sync::atomic::AtomicU64>,
    seen: u64,
    links: Links,
}

impl Live<'_> {
    /// Re-reads the parameters if any was set since the last look (one atomic load otherwise).
    fn refresh(&mut self, sc: &Scenario, ctrl: &mut FollowerController) {
        let g = self.generation.load(std::sync::atomic::Ordering::SeqCst);
        if g == self.seen {
            return;
        }
        self.seen = g;
        let c = &sc.file.controller;
        let t = params::get_f64(self.node, "T").unwrap_or(c.t_pred);
        let nu = params::get_string(self.node, "nu")
            .and_then(|s| crate::scenario::NuFraction::parse(&s).ok())
            .map_or(sc.law.nu, |f| f.value());
        let omega = params::get_f64(self.node, "omega").unwrap_or(c.omega);
        let varpi = params::get_f64(self.node, "varpi").unwrap_or(c.varpi);
        let law = crate::control::law::LawParams::new(c.kind, t, nu, sc.n, omega, varpi, c.k2);
        if law != ctrl.config.law {
            tracing::info!(
                T = t,
                nu,
                omega,
                varpi,
                "gains changed: mu1 = {}, mu2 = {}, mu3 = {}",
                law.mu1,
                law.mu2,
                law.mu3
            );
            ctrl.config.law = law;
        }
        let dropped: std::collections::BTreeSet<u32> = match self.node.get_parameter("dropped_links") {
            Some(ros2_client::ParameterValue::IntegerArray(v)) => v.iter().map(|k| *k as u32).collect(),
            _ => Default::default(),
        };
        let policy = params::get_string(self.node, "link_policy")
            .and_then(|s| LinkPolicy::parse(&s).ok())
            .unwrap_or(LinkPolicy::Hold);
        if dropped != self.links.dropped || policy != self.links.policy {
            tracing::info!(dropped = ?dropped, policy = ?policy, "in-links changed");
        }
        self.links = Links { dropped, policy };
    }
}

/// Lockstep: step k's in-neighbour and leader values into `nbuf` / `leader_x`, with `active`
/// per link, as `wants` says (see [`Inbox::wants`]). A wanted state that did not arrive in time
/// counts a deadline miss; it and an unwanted link fall back per the policy. Returns (arrived,
/// not arrived, leader active) with sources as agent ids.
#[allow(clippy::too_many_arguments)]
fn gather_inputs(
    inbox: &mut Inbox,
    wants: &[Option<u64>],
    policy: LinkPolicy,
    k: u64,
    n: usize,
    nbuf: &mut [f64],
    active: &mut [bool],
    leader_x: &mut [f64],
    misses: &mut u64,
) -> (Vec<u32>, Vec<u32>, bool) {
    let (mut arrived, mut missing) = (Vec::new(), Vec::new());
    let mut pick =
        |ch: &mut Channel, want: Option<u64>, missing: &mut Vec<u32>, arrived: &mut Vec<u32>| -> Option<Vec<f64>> {
            let agent = ch.agent;
            if let Some(s) = want {
                if let Some(v) = ch.buf.peek(s) {
                    let v = v.clone();
                    ch.held = Some((s, v.clone()));
                    arrived.push(agent);
                    return Some(v);
                }
                *misses += 1;
                if ch.alive.missed() == Change::WentAbsent {
                    tracing::warn!(
                        step = k,
                        from = agent,
                        "source absent: not waiting for it until it sends again"
                    );
                }
            }
            missing.push(agent);
            let v = policy
                .fallback(ch.held.as_ref().map(|(_, x)| x.as_slice()))
                .map(|v| v.to_vec());
            if want.is_some() && !ch.alive.is_absent() {
                tracing::warn!(
                    step = k,
                    from = agent,
                    "deadline: no state, {}",
                    if v.is_some() {
                        "holding the last one"
                    } else {
                        "link left out"
                    }
                );
            }
            v
        };
    let m_count = inbox.neigh.len();
    for (m, ch) in inbox.neigh.iter_mut().enumerate() {
        match pick(ch, wants[m], &mut missing, &mut arrived) {
            Some(v) => {
                nbuf[m * n..m * n + n].copy_from_slice(&v);
                active[m] = true;
            }
            None => active[m] = false,
        }
    }
    let mut leader_active = false;
    if let Some(ch) = &mut inbox.leader {
        if let Some(v) = pick(ch, wants[m_count], &mut missing, &mut arrived) {
            leader_x[..n].copy_from_slice(&v);
            leader_active = true;
        }
    }
    (arrived, missing, leader_active)
}

/// Real time: what follower `me` uses from every in-link at its measurement step k (time t):
/// the newest state received, or for a link delayed by m steps the newest one of step <= k - m;
/// a link that is down (run-time `dropped_links`, or a scheduled drop or loss) falls back per the
/// policy on the value frozen when it went down, so what still arrives on it changes nothing.
/// Returns (used, not used, leader active, oldest input age in steps).
#[allow(clippy::too_many_arguments)]
fn latest_inputs(
    inbox: &mut Inbox,
    plan: &FaultPlan,
    me: u32,
    links: &Links,
    k: u64,
    t: f64,
    n: usize,
    nbuf: &mut [f64],
    active: &mut [bool],
    leader_x: &mut [f64],
) -> (Vec<u32>, Vec<u32>, bool, u64) {
    let (mut used, mut unused, mut age) = (Vec::new(), Vec::new(), 0u64);
    let mut pick = |ch: &mut Channel| -> Option<Vec<f64>> {
        let fate = if links.dropped.contains(&ch.agent) {
            Fate::Lost
        } else {
            plan.fate(ch.agent, me, k, t)
        };
        match fate {
            Fate::Deliver(s) => {
                ch.frozen = None;
                let v = if s >= k {
                    ch.held.as_ref()
                } else {
                    ch.recent.iter().rev().find(|(st, _)| *st <= s).or(ch.recent.front())
                };
                let Some((st, x)) = v else {
                    unused.push(ch.agent);
                    return None;
                };
                used.push(ch.agent);
                age = age.max(k.saturating_sub(*st));
                Some(x.clone())
            }
            Fate::Lost => {
                unused.push(ch.agent);
                let held = &ch.held;
                let frozen = ch.frozen.get_or_insert_with(|| held.as_ref().map(|(_, x)| x.clone()));
                links.policy.fallback(frozen.as_deref()).map(|v| v.to_vec())
            }
        }
    };
    for (m, ch) in inbox.neigh.iter_mut().enumerate() {
        match pick(ch) {
            Some(v) => {
                nbuf[m * n..m * n + n].copy_from_slice(&v);
                active[m] = true;
            }
            None => active[m] = false,
        }
    }
    let mut leader_active = false;
    if let Some(ch) = &mut inbox.leader {
        if let Some(v) = pick(ch) {
            leader_x[..n].copy_from_slice(&v);
            leader_active = true;
        }
    }
    (used, unused, leader_active, age)
}

struct Publishers<'a> {
    agent: u32,
    state: &'a ros2_client::Publisher<AgentState>,
    control: &'a ros2_client::Publisher<Control>,
    cs: &'a ros2_client::Publisher<ControllerState>,
    outlet: mas_msgs::publish::Outlet,
    on_full: mas_msgs::publish::OnFull,
    /// The last state and control published (the plant may ask for them again).
    last_control: Option<Control>,
    last_state: Option<AgentState>,
    last_repeat: Option<std::time::Instant>,
}

impl Publishers<'_> {
    fn state(&mut self, k: u64, t: f64, x: &[f64]) -> Result<(), String> {
        let m = AgentState {
            stamp: Time::from_secs_f64_clamped(t),
            step: k,
            agent: self.agent,
            x: x.to_vec(),
        };
        self.last_state = Some(m.clone());
        self.outlet
            .publish(self.state, &topics::follower_state(self.agent), m, self.on_full)
            .map(drop)
    }

    /// Follower j's control and controller state of step k.
    fn messages(
        &self,
        k: u64,
        t: f64,
        s: &crate::control::controller::Signals,
        active: Vec<u32>,
        dropped: Vec<u32>,
        misses: u64,
    ) -> (Control, ControllerState) {
        let stamp = Time::from_secs_f64_clamped(t);
        let c = Control {
            stamp,
            step: k,
            agent: self.agent,
            u: s.u,
        };
        let cs = ControllerState {
            stamp,
            step: k,
            agent: self.agent,
            z: s.z.clone(),
            alpha: s.alpha.clone(),
            zeta: s.zeta.clone(),
            chi_hat: s.chi_hat.clone(),
            u: s.u,
            active_links: active,
            dropped_links: dropped,
            deadline_misses: misses,
        };
        (c, cs)
    }

    fn controller_state(&mut self, cs: ControllerState) -> Result<(), String> {
        self.outlet
            .publish(
                self.cs,
                &topics::follower_controller_state(self.agent),
                cs,
                self.on_full,
            )
            .map(drop)
    }

    fn send(&mut self, c: Control, cs: ControllerState) -> Result<(), String> {
        self.last_control = Some(c.clone());
        self.outlet
            .publish(self.control, &topics::follower_control(self.agent), c, self.on_full)?;
        self.controller_state(cs)
    }

    /// The plant repeats the measurement of step k, which we have answered (it was restarted,
    /// or it waits for a follower that was): send our state and control of step k again, for a
    /// restarted node that missed them (receivers drop duplicates). At most every 100 ms.
    fn repeat_step(&mut self, k: u64) -> Result<(), String> {
        if self
            .last_repeat
            .is_some_and(|t| t.elapsed() < Duration::from_millis(100))
        {
            return Ok(());
        }
        let (Some(c), Some(st)) = (self.last_control.clone(), self.last_state.clone()) else {
            return Ok(());
        };
        if c.step != k || st.step != k {
            return Ok(());
        }
        self.last_repeat = Some(std::time::Instant::now());
        tracing::info!(
            step = k,
            "the plant repeated step {k}: sending our state and control of it again"
        );
        self.outlet
            .publish(self.state, &topics::follower_state(self.agent), st, self.on_full)?;
        self.outlet
            .publish(self.control, &topics::follower_control(self.agent), c, self.on_full)
            .map(drop)
    }
}

/// Files one received item; read errors are counted as rejections.
fn dispatch(inbox: &mut Inbox, item: Item, latest: bool) -> Option<Src> {
    let (src, r) = item;
    match r {
        Ok((msg, info)) => {
            if src == Src::Meas {
                // relative to the fastest delivery seen, so a constant clock offset between
                // hosts cancels
                let age = latency_ns(&info).unwrap_or(0);
                inbox.meas_fastest_ns = inbox.meas_fastest_ns.min(age);
                inbox.meas_age_ns = age - inbox.meas_fastest_ns;
            }
            let ok = if latest {
                inbox.offer_latest(src, msg)
            } else {
                inbox.offer(src, msg)
            };
            ok.then_some(src)
        }
        Err(err) => {
            let topic = inbox.channel(src).map(|c| c.topic.clone()).unwrap_or_default();
            inbox
                .rejections
                .reject_other(&topic, &format!("undecodable sample: {err:?}"));
            None
        }
    }
}

/// Follower j after answering step `step`: what a restarted follower resumes from
/// (`follower --checkpoint FILE --resume`), written before its control of that step goes out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FollowerCheckpoint {
    pub step: u64,
    pub memory: crate::control::controller::ControllerMemory,
    /// The last value of each in-link (neighbours in order, then the leader): what `hold` uses.
    pub held: Vec<Option<(u64, Vec<f64>)>>,
    pub deadline_misses: u64,
    pub state: AgentState,
    pub control: Control,
    pub controller_state: ControllerState,
}

#[allow(clippy::too_many_arguments)]
async fn lockstep(
    sc: &Scenario,
    ctrl: &mut FollowerController,
    inbox: &mut Inbox,
    merged: &mut futures::stream::SelectAll<futures::stream::BoxStream<'_, Item>>,
    p: &mut Publishers<'_>,
    live: &mut Live<'_>,
    stats_path: Option<PathBuf>,
    checkpoint: Option<&super::Checkpointing>,
) -> Result<(), String> {
    let timing = &sc.timing;
    let n = sc.n;
    let last = timing.steps();
    let mut stats = StepStats::new(
        vec![
            "step",
            "meas_recv_ns",
            "state_pub_ns",
            "inputs_ready_ns",
            "control_pub_ns",
        ],
        last,
    );
    let m_count = inbox.neigh.len();
    let mut nbuf = vec![0.0; m_count * n];
    let mut active = vec![true; m_count];
    let mut leader_x = vec![0.0; n.max(2)];
    let mut misses = 0u64;
    let waits = timing.waits_for_absent();
    inbox.set_absent_after(timing.absent_after, waits);
    // Without the plant (the clock master) there is no step to compute: wait this long for it.
    let gone = timing.silence_limit(
        Duration::from_secs_f64((timing.deadline_ms / 1e3 * 20.0).max(10.0)) + timing.discovery_timeout(),
    );
    let mut pos: Option<u64> = None; // the last measurement step consumed
    let mut computed: Option<u64> = None; // the last step computed
    let mut stale_skipped = 0u64;
    let mut resynced = false;
    let mut steps_done = 0u64;
    if let Some(c) = checkpoint.filter(|c| c.resume) {
        let cp: FollowerCheckpoint = super::read_checkpoint(&c.path)?;
        let bad = |e: String| format!("checkpoint {}: {e}", c.path.display());
        ctrl.restore(&cp.memory).map_err(bad)?;
        let links = inbox.neigh.len() + usize::from(inbox.leader.is_some());
        if cp.held.len() != links || cp.state.agent != p.agent || cp.control.agent != p.agent {
            return Err(bad(format!("held: expected {links} in-links of follower {}", p.agent)));
        }
        for (ch, h) in inbox.neigh.iter_mut().chain(inbox.leader.as_mut()).zip(cp.held) {
            ch.held = h;
        }
        misses = cp.deadline_misses;
        pos = Some(cp.step);
        computed = Some(cp.step);
        inbox.advance_past(cp.step);
        tracing::warn!(
            step = cp.step,
            "resuming from the checkpoint {}: step {} was answered",
            c.path.display(),
            cp.step
        );
        // the previous incarnation may have died before all of step k went out: send it again
        // (receivers drop what they already have)
        p.last_state = Some(cp.state.clone());
        p.outlet
            .publish(p.state, &topics::follower_state(p.agent), cp.state, p.on_full)?;
        p.send(cp.control, cp.controller_state)?;
    }
    loop {
        live.refresh(sc, ctrl);
        // 1. own measurement of the next step: the first one says where the run is
        let want = pos.map_or(0, |k| k + 1);
        let mut waited = Duration::ZERO;
        while inbox.newest_measurement().is_none_or(|s| s < want) {
            let deadline = Instant::now() + timing.deadline();
            match timeout_at(deadline, merged.next()).await {
                Ok(Some(item)) => {
                    dispatch(inbox, item, false);
                    if let Some(r) = inbox.meas_repeat.take() {
                        if Some(r) == computed {
                            p.repeat_step(r)?;
                        }
                    }
                }
                Ok(None) => return Err("all subscriptions closed".into()),
                Err(_) => {
                    waited += timing.deadline();
                    if pos.is_some() {
                        misses += 1;
                        tracing::warn!(step = want, "deadline: no measurement from /plant yet, waiting");
                    }
                    if waited >= gone {
                        return Err(format!(
                            "no measurement from {} for {:.1} s while waiting for step {want}: the plant is gone",
                            topics::PLANT_NODE,
                            waited.as_secs_f64()
                        ));
                    }
                }
            }
        }
        while let Some(Some(item)) = merged.next().now_or_never() {
            dispatch(inbox, item, false);
        }
        // measurement s exists only once the plant has finished step s-1, so the newest one is
        // where the run is; and one that waited longer than the deadline to reach us is of no use
        // (the plant has given up on that step): a stopped or starved follower skips its backlog
        let s = inbox.newest_measurement().unwrap_or(want);
        pos = Some(s);
        // (under on_absent = "wait" the plant waits for us: nothing is ever skipped)
        if !waits && inbox.meas_age_ns > timing.deadline().as_nanos() as i64 && s < last {
            stale_skipped += s + 1 - want;
            inbox.advance_past(s);
            continue;
        }
        if stale_skipped > 0 {
            tracing::warn!(
                skipped = stale_skipped,
                step = s,
                "skipped measurements older than the deadline"
            );
            stale_skipped = 0;
        }
        match computed {
            Some(c) if s <= c + 1 => {}
            Some(c) if s <= c + 1 + MAX_CATCH_UP => {
                // a few steps behind (a slow step): integrate the filter and estimates over the gap
                ctrl.advance(timing.dt * (s - c - 1) as f64);
                tracing::warn!(
                    step = s,
                    skipped = s - c - 1,
                    "the plant went on without us: catching up"
                );
            }
            None if s == 0 => {}
            Some(_) if !resynced => {
                // left far behind (stopped, starved): what arrives first is our own backlog; read
                // it for a moment, then take the newest measurement
                let until = Instant::now() + RESYNC;
                while let Ok(Some(item)) = timeout_at(until, merged.next()).await {
                    dispatch(inbox, item, false);
                }
                resynced = true;
                inbox.advance_past(s);
                continue;
            }
            _ => {
                // joined late (a restart) or left far behind (paused): start afresh at the plant's step
                ctrl.reset();
                tracing::warn!(
                    step = s,
                    behind = computed.map_or(s, |c| s - c - 1),
                    "joined the run at step {s} (t = {} s): filter and estimates initialised here",
                    timing.t(s)
                );
            }
        }
        inbox.advance_to(s);
        computed = Some(s);
        resynced = false;

        let k_now = s;
        let t = timing.t(k_now);
        let meas_recv = wall_ns();
        let Some(x) = inbox.meas.buf.take(k_now) else {
            return Err(format!(
                "internal: measurement of step {k_now} vanished from its buffer"
            ));
        };
        inbox.meas.held = Some((k_now, x.clone()));
        p.state(k_now, t, &x)?;
        let state_pub = wall_ns();
        // 2. in-neighbours and leader for step k (absent sources are not waited for)
        let began = Instant::now();
        let mut deadline = began + timing.deadline();
        let wants = inbox.wants(&sc.faults, p.agent, k_now, t, &live.links.dropped);
        while !inbox.inputs_ready(&wants) {
            match timeout_at(deadline, merged.next()).await {
                Ok(Some(item)) => {
                    dispatch(inbox, item, false);
                }
                Ok(None) => return Err("all subscriptions closed".into()),
                Err(_) if !waits => break,
                Err(_) => {
                    // on_absent = "wait": count the miss, keep waiting up to the absent time-out
                    let late = inbox.note_deadline(&wants, k_now);
                    misses += late.len() as u64;
                    if began.elapsed() >= timing.absent_timeout() {
                        return Err(format!(
                            "no state from agent(s) {late:?} for step {k_now} within timing.absent_timeout_s = {} s \
                             (timing.on_absent = \"wait\"): giving up",
                            timing.absent_timeout_s
                        ));
                    }
                    deadline += timing.deadline();
                }
            }
        }
        while let Some(Some(item)) = merged.next().now_or_never() {
            dispatch(inbox, item, false);
        }
        let inputs_ready = wall_ns();
        let (act, dropped, leader_active) = gather_inputs(
            inbox,
            &wants,
            live.links.policy,
            k_now,
            n,
            &mut nbuf,
            &mut active,
            &mut leader_x,
            &mut misses,
        );
        let s = ctrl.step(&Inputs {
            x: &x,
            neighbours: &nbuf,
            active: &active,
            leader: &leader_x,
            leader_active,
        });
        let (control, cs) = p.messages(k_now, t, s, act, dropped, misses);
        // advance changes the filters and estimates only, not the signals just computed
        ctrl.advance(timing.dt);
        if let Some(c) = checkpoint {
            let st = p.last_state.clone().filter(|m| m.step == k_now);
            super::write_checkpoint(
                &c.path,
                &FollowerCheckpoint {
                    step: k_now,
                    memory: ctrl.memory(),
                    held: inbox
                        .neigh
                        .iter()
                        .chain(inbox.leader.as_ref())
                        .map(|ch| ch.held.clone())
                        .collect(),
                    deadline_misses: misses,
                    state: st.ok_or("internal: no state message of this step")?,
                    control: control.clone(),
                    controller_state: cs.clone(),
                },
            )?;
        }
        p.send(control, cs)?;
        let control_pub = wall_ns();
        inbox.advance_past(k_now);
        stats.push(&[k_now as i64, meas_recv, state_pub, inputs_ready, control_pub]);
        steps_done += 1;
        if k_now >= last {
            break;
        }
    }
    tracing::info!(steps = steps_done, deadline_misses = misses, "follower done");
    stats.write_to(stats_path.as_deref())
}

async fn realtime(
    sc: &Scenario,
    ctrl: &mut FollowerController,
    inbox: &mut Inbox,
    merged: &mut futures::stream::SelectAll<futures::stream::BoxStream<'_, Item>>,
    p: &mut Publishers<'_>,
    live: &mut Live<'_>,
    stats_path: Option<PathBuf>,
) -> Result<(), String> {
    let timing = &sc.timing;
    let n = sc.n;
    let last = timing.steps();
    let mut stats = StepStats::new(
        vec!["step", "meas_latency_ns", "compute_ns", "max_input_age_steps"],
        last,
    );
    let m_count = inbox.neigh.len();
    let mut nbuf = vec![0.0; m_count * n];
    let mut active = vec![false; m_count];
    let mut leader_x = vec![0.0; n.max(2)];
    let mut prev: Option<u64> = None;
    let mut prev_x = vec![0.0; n];
    let mut prev_leader_active = false;
    let (mut prev_act, mut prev_dropped) = (Vec::new(), Vec::new());
    // steps overtaken by a newer measurement (their deadline passed unanswered)
    let mut skipped = 0u64;
    // the measurements of one wake-up, and the controller states of the steps skipped
    let mut queued: Vec<(u64, Vec<f64>)> = Vec::new();
    let mut late: Vec<ControllerState> = Vec::new();
    let idle = Duration::from_secs_f64((timing.dt * 200.0).max(2.0));
    loop {
        let item = match tokio::time::timeout(idle, merged.next()).await {
            Ok(Some(item)) => item,
            Ok(None) => return Err("all subscriptions closed".into()),
            Err(_) if prev.is_some() => {
                tracing::info!(last_step = ?prev, "no measurement for {:.1} s: the plant has stopped", idle.as_secs_f64());
                break;
            }
            Err(_) => continue,
        };
        let latency = match &item.1 {
            Ok((_, info)) => latency_ns(info).unwrap_or(0),
            Err(_) => 0,
        };
        // the plant sends measurement 0 again until it has our control of it (best effort may
        // lose either): answer it again
        if let (Src::Meas, Ok((m, _))) = (&item.0, &item.1) {
            if prev == Some(m.step) {
                p.repeat_step(m.step)?;
                continue;
            }
        }
        let mut note = |item: &Item| {
            if let (Src::Meas, Ok((m, _))) = (&item.0, &item.1) {
                queued.push((m.step, m.x.clone()));
            }
        };
        note(&item);
        if dispatch(inbox, item, true) != Some(Src::Meas) {
            queued.clear();
            continue;
        }
        // the newest measurement is the one to answer: those queued behind it are already late
        while let Some(Some(more)) = merged.next().now_or_never() {
            note(&more);
            dispatch(inbox, more, true);
        }
        let started = wall_ns();
        let Some((k, x)) = inbox.meas.held.clone() else {
            continue;
        };
        p.state(k, timing.t(k), &x)?;
        if let Some(kp) = prev {
            ctrl.advance(timing.dt);
            // steps not seen (lost, or overtaken by a newer measurement) run on the inputs last
            // had, one dt each: one Euler step over the gap makes the command filter unstable
            // once dt * gap * varpi > 2 (20 steps in the paper's example)
            // (each a missed deadline: its controller state is published, for the record,
            // its control is not, as it is late)
            // (on its own measurement when it came, overtaken, else on the last one)
            for s in kp + 1..k {
                let xs = queued.iter().find(|(q, _)| *q == s).map_or(&prev_x, |(_, x)| x);
                let sig = ctrl.step(&Inputs {
                    x: xs,
                    neighbours: &nbuf,
                    active: &active,
                    leader: &leader_x,
                    leader_active: prev_leader_active,
                });
                skipped += 1;
                late.push(
                    p.messages(s, timing.t(s), sig, prev_act.clone(), prev_dropped.clone(), skipped)
                        .1,
                );
                ctrl.advance(timing.dt);
            }
        }
        live.refresh(sc, ctrl);
        let (act, dropped, leader_active, max_age) = latest_inputs(
            inbox,
            &sc.faults,
            p.agent,
            &live.links,
            k,
            timing.t(k),
            n,
            &mut nbuf,
            &mut active,
            &mut leader_x,
        );
        let s = ctrl.step(&Inputs {
            x: &x,
            neighbours: &nbuf,
            active: &active,
            leader: &leader_x,
            leader_active,
        });
        prev_act.clone_from(&act);
        prev_dropped.clone_from(&dropped);
        let (c, cs) = p.messages(k, timing.t(k), s, act, dropped, skipped);
        p.send(c, cs)?;
        // the skipped steps' controller states after the control that counts
        for cs in late.drain(..) {
            p.controller_state(cs)?;
        }
        queued.clear();
        stats.push(&[k as i64, latency, wall_ns() - started, max_age as i64]);
        prev = Some(k);
        prev_x = x;
        prev_leader_active = leader_active;
        if k >= last {
            break;
        }
    }
    tracing::info!(last_step = ?prev, "follower done (real time)");
    stats.write_to(stats_path.as_deref())
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let mut ib = Inbox::new(0, 2, &[(1, 1.0)], false, 8, 1e6);
        assert!(ib.offer(Src::Neigh(0), state(0, 2, vec![0.6, -0.9])));
        assert!(
            ib.offer(Src::Neigh(0), state(3, 2, vec![0.1, 0.2])),
            "early steps are buffered"
        );
        assert!(!ib.offer(Src::Neigh(0), state(0, 2, vec![9.0, 9.0])), "duplicate");
        assert!(!ib.offer(Src::Neigh(0), state(1, 3, vec![0.0, 0.0])), "wrong agent id");
        assert!(!ib.offer(Src::Neigh(0), state(1, 2, vec![0.0])), "wrong length");
        assert!(!ib.offer(Src::Neigh(0), state(1, 2, vec![f64::NAN, 0.0])), "NaN");
        assert!(!ib.offer(Src::Neigh(0), state(1, 2, vec![1e300, 0.0])), "out of bounds");
        assert!(!ib.offer(Src::Neigh(0), state(100, 2, vec![0.0, 0.0])), "too far ahead");
        ib.last = 50;
        assert!(
            !ib.offer(Src::Neigh(0), state(51, 2, vec![0.0, 0.0])),
            "beyond the last step"
        );
        assert!(
            !ib.offer(Src::Meas, state(51, 1, vec![0.0, 0.0])),
            "beyond the last step"
        );
        assert!(!ib.offer(Src::Leader, state(0, 0, vec![0.0, 0.0])), "no leader link");
        assert!(ib.inputs_ready(&ib.wants(&FaultPlan::default(), 1, 0, 0.0, &Default::default())));
        let (v, fresh) = ib.neigh[0].take_or_hold(0);
        assert_eq!((v.map(|v| v.to_vec()), fresh), (Some(vec![0.6, -0.9]), true));
        ib.advance_past(0);
        assert!(!ib.offer(Src::Neigh(0), state(0, 2, vec![0.6, -0.9])), "stale");
        let (v, fresh) = ib.neigh[0].take_or_hold(1);
        assert_eq!((v.map(|v| v.to_vec()), fresh), (Some(vec![0.6, -0.9]), false), "held");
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
        let mut ib = Inbox::new(0, 2, &[], true, 8, 1e6);
        assert!(ib.offer_latest(Src::Leader, state(5, 0, vec![1.0, 2.0])));
        assert!(!ib.offer_latest(Src::Leader, state(4, 0, vec![3.0, 4.0])));
        assert_eq!(ib.leader.as_ref().unwrap().held, Some((5, vec![1.0, 2.0])));
    }
}
