//! Follower j as a node: receives its measurement from the plant, re-publishes its state for
//! its out-neighbours, receives its in-neighbours' states (and the leader's if b_j > 0), runs
//! [`FollowerController`] and publishes u_j and its internal signals.

use super::params::{self, LinkPolicy};
use crate::control::controller::FollowerController;
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use mas_msgs::discovery::Requirement;
use mas_msgs::observers::{Need, Writer};
use mas_msgs::rosargs::RosArgs;
use mas_msgs::runtime::LINGER;
use mas_msgs::{topics, AgentState, Control, ControllerState, Time};
use ros2_client::Subscription;
use std::path::PathBuf;
use std::time::Duration;

mod inbox;
mod lockstep;
mod realtime;

use inbox::Item;
pub use inbox::{Channel, Inbox, Src};
pub use lockstep::{FollowerCheckpoint, MAX_CATCH_UP, RESYNC};

/// Runs follower j (0-based) until the run ends.
pub async fn run(
    sc: Scenario,
    j: usize,
    stats_path: Option<PathBuf>,
    checkpoint: Option<super::Checkpointing>,
    ros: RosArgs,
) -> Result<(), String> {
    let agent = j as u32 + 1;
    let name = topics::follower_node(agent);
    let timing = sc.timing.clone();
    let n = sc.n;
    let mut ctrl = FollowerController::new(sc.controller_config(j));
    let neighbours = ctrl.neighbours().to_vec();
    let hears_leader = sc.graph.b[j] > 0.0;
    let in_links: Vec<u32> = neighbours
        .iter()
        .map(|(k, _)| *k as u32 + 1)
        .chain(hears_leader.then_some(topics::LEADER_AGENT))
        .collect();
    let fqn = params::node_fqn(&name, &ros);
    let (mut rt, watch) = params::create_param_node(
        &fqn,
        params::follower_defaults(&sc, &in_links),
        &ros.params,
        ros.enclave.as_deref(),
        true,
        move |n: &str, v: &ros2_client::ParameterValue| params::check_follower_param(&in_links, n, v),
    )?;
    let profile = timing.qos_kind().profile(timing.depth);
    let state_pub = rt.publisher::<AgentState>(&topics::follower_state(agent), &profile)?;
    let control_pub = rt.publisher::<Control>(&topics::follower_control(agent), &profile)?;
    let cs_pub = rt.publisher::<ControllerState>(&topics::follower_controller_state(agent), &profile)?;
    rt.wait_for_observers(
        &[
            Writer::of_run(&state_pub, topics::follower_state(agent), &profile, &timing),
            Writer::of_run(&control_pub, topics::follower_control(agent), &profile, &timing),
            Writer::of_run(&cs_pub, topics::follower_controller_state(agent), &profile, &timing),
        ],
        // the recorder's reader of what only it reads
        &[Need::expected(
            topics::follower_controller_state(agent),
            topics::peer(&fqn, topics::RECORDER_NODE),
        )],
        &topics::run_nodes(&fqn, sc.followers() as u32),
        &timing,
    )
    .await?;
    // the inputs only now: the plant's step 0 waits for the measurement reader, so for this
    // node's wait for observers (mas_msgs::observers)
    let meas_sub: Subscription<AgentState> = rt.subscription(&topics::follower_measurement(agent), &profile)?;
    let mut neigh_subs: Vec<Subscription<AgentState>> = Vec::new();
    for (k, _) in &neighbours {
        neigh_subs.push(rt.subscription(&topics::follower_state(*k as u32 + 1), &profile)?);
    }
    let leader_sub: Option<Subscription<AgentState>> = if hears_leader {
        Some(rt.subscription(topics::LEADER_STATE, &profile)?)
    } else {
        None
    };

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
    rt.discover(&reqs, timing.discovery_timeout()).await?;
    drop(reqs);
    tracing::info!(follower = agent, neighbours = ?neigh_topics, leader = hears_leader, "discovered its peers");

    // only the owners' samples: the plant's measurement, follower k's state, the leader's
    let prov = rt.provenance()?.clone();
    let owner = |node: &str| topics::peer(&fqn, node);
    let mut streams: Vec<futures::stream::BoxStream<'_, Item>> = vec![prov
        .gate(meas_sub.async_stream(), &meas_topic, &owner(topics::PLANT_NODE))
        .map(|r| (Src::Meas, r))
        .boxed()];
    for (m, (s, (k, _))) in neigh_subs.iter().zip(&neighbours).enumerate() {
        let a = *k as u32 + 1;
        let g = prov.gate(
            s.async_stream(),
            &topics::follower_state(a),
            &owner(&topics::follower_node(a)),
        );
        streams.push(g.map(move |r| (Src::Neigh(m), r)).boxed());
    }
    if let Some(s) = &leader_sub {
        let g = prov.gate(s.async_stream(), topics::LEADER_STATE, &owner(topics::LEADER_NODE));
        streams.push(g.map(|r| (Src::Leader, r)).boxed());
    }
    let merged = select_all(streams);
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
    let publishers = Publishers {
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
        node: &rt.node,
        watch,
        links: Links::default(),
    };
    live.refresh(&sc, &mut ctrl);
    let (result, outlet, mut rejections) = {
        let mut f = Follower {
            sc: &sc,
            ctrl,
            inbox,
            merged,
            p: publishers,
            live,
            stats_path,
        };
        let result = match timing.mode {
            Mode::Lockstep => lockstep::run(&mut f, checkpoint.as_ref()).await,
            Mode::Realtime => realtime::run(&mut f).await,
        };
        (
            result,
            std::mem::take(&mut f.p.outlet),
            std::mem::take(&mut f.inbox.rejections),
        )
    };
    rejections.absorb(&prov.rejections.lock().unwrap());
    mas_msgs::report::append(
        name.trim_start_matches('/'),
        &serde_json::json!({"publish": outlet.to_json(), "rejected": rejections.total(), "writers": prov.report()}),
    );
    super::warn_refused(&outlet, &rejections);
    // reliable writers deliver their last samples before the participant goes away
    rt.shutdown(
        LINGER,
        (state_pub, control_pub, cs_pub, meas_sub, neigh_subs, leader_sub),
    )
    .await?;
    result
}

/// What a running follower works with, built by [`run`] for the lockstep or real-time loop.
struct Follower<'s, 'n> {
    sc: &'s Scenario,
    ctrl: FollowerController,
    inbox: Inbox,
    merged: Merged<'n>,
    p: Publishers<'n>,
    live: Live<'n>,
    stats_path: Option<PathBuf>,
}

type Merged<'n> = futures::stream::SelectAll<futures::stream::BoxStream<'n, Item>>;

impl<'s, 'n> Follower<'s, 'n> {
    /// Its parts, borrowed apart, for a loop.
    #[allow(clippy::type_complexity)]
    fn parts(
        &mut self,
    ) -> (
        &'s Scenario,
        &mut FollowerController,
        &mut Inbox,
        &mut Merged<'n>,
        &mut Publishers<'n>,
        &mut Live<'n>,
        Option<&std::path::Path>,
    ) {
        (
            self.sc,
            &mut self.ctrl,
            &mut self.inbox,
            &mut self.merged,
            &mut self.p,
            &mut self.live,
            self.stats_path.as_deref(),
        )
    }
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
    watch: params::ParamWatch,
    links: Links,
}

impl Live<'_> {
    /// Re-reads the parameters if any was set since the last look (one atomic load otherwise).
    fn refresh(&mut self, sc: &Scenario, ctrl: &mut FollowerController) {
        if !self.watch.changed() {
            return;
        }
        let t = params::get_f64(self.node, "T").unwrap_or(sc.t_pred);
        let nu = params::get_string(self.node, "nu")
            .and_then(|s| crate::scenario::NuFraction::parse(&s).ok())
            .map_or(sc.law.nu, |f| f.value());
        let omega = params::get_f64(self.node, "omega").unwrap_or(sc.law.omega);
        let varpi = params::get_f64(self.node, "varpi").unwrap_or(sc.law.varpi);
        let law = sc.law_with(t, nu, omega, varpi);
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
