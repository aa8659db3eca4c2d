//! Follower j as a node: receives its measurement from the plant, re-publishes its state for
//! its out-neighbours, receives its in-neighbours' states (and the leader's if b_j > 0), runs
//! its machine ([`crate::protocol::follower::FollowerMachine`], lockstep or real time) and
//! publishes u_j and its internal signals.

use super::params::{self, LinkPolicy};
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use mas_msgs::{topics, AgentState, Clock, Control, ControllerState};
use mas_node::discovery::Requirement;
use mas_node::observers::{Need, Writer};
use mas_node::rosargs::RosArgs;
use mas_node::runtime::NodeRuntime;
use mas_node::runtime::LINGER;
use mas_node::RunError;
use ros2_client::Subscription;
use std::path::PathBuf;

mod driver;
mod inbox;

use crate::protocol::follower::{ahead, Links, Src};
use inbox::In;

/// What the followers of one process share ([`super::group`]): the participant, and the
/// provenance made by the first of them to start.
pub struct SharedParticipant {
    pub ctx: ros2_client::Context,
    pub provenance: mas_node::runtime::SharedProvenance,
}

/// Runs follower j (0-based) until the run ends: on a participant of its own, or on the one
/// shared with the other followers of its process ([`super::group`]).
pub async fn run(
    sc: Scenario,
    j: usize,
    stats_path: Option<PathBuf>,
    checkpoint: Option<super::Checkpointing>,
    ros: RosArgs,
    shared: Option<SharedParticipant>,
) -> Result<(), RunError> {
    let agent = j as u32 + 1;
    let name = topics::follower_node(agent);
    let timing = sc.timing.clone();
    // the in-links the graph may ever have (a switching graph changes them during the run)
    let union = sc.graphs.union();
    let in_links: Vec<u32> = union
        .in_neighbours(j)
        .iter()
        .map(|(k, _)| *k as u32 + 1)
        .chain((union.b[j] > 0.0).then_some(topics::LEADER_AGENT))
        .collect();
    let fqn = params::node_fqn(&name, &ros);
    let (mut rt, watch) = params::create_param_node(
        &fqn,
        params::follower_defaults(&sc, &in_links),
        &ros.params,
        match &shared {
            Some(s) => params::Participant::Shared(s.ctx.clone()),
            None => params::Participant::Own(ros.enclave.as_deref()),
        },
        true,
        move |n: &str, v: &ros2_client::ParameterValue| params::check_follower_param(&in_links, n, v),
    )?;
    if let Some(s) = shared {
        rt.share_provenance(s.provenance);
    }
    // restarted: peers that are dead now are waited for by the lockstep loop, not by start-up
    rt.rejoining = checkpoint.as_ref().is_some_and(|c| c.resume);
    let profile = timing.qos_kind().profile(timing.depth);
    let (state_profile, state_writer) = super::state_profiles(&sc);
    let state_pub = rt.publisher::<AgentState>(&topics::follower_state(agent), &state_writer)?;
    let control_pub = rt.publisher::<Control>(&topics::follower_control(agent), &profile)?;
    let cs_pub = rt.publisher::<ControllerState>(&topics::follower_controller_state(agent), &profile)?;
    // lockstep: the run ends with /clock past its last step, once the plant has every control.
    // Made before the spinner (which adds ros2-client's sim-time /clock reader), as the leader's
    // (in a secured run a /clock reader made after that one never received a sample, until
    // RustDDS patch 15)
    let clock_sub = match timing.mode {
        Mode::Lockstep => Some(rt.subscription::<Clock>(topics::CLOCK, &mas_msgs::qos::clock())?),
        Mode::Realtime => None,
    };
    rt.wait_for_observers(
        &[
            Writer::of_run(&state_pub, topics::follower_state(agent), &state_writer, &timing),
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
    // node's wait for observers (mas_node::observers)
    let meas_sub: Subscription<AgentState> = rt.subscription(&topics::follower_measurement(agent), &profile)?;
    let sources = sc.graphs.sources(j, 0, ahead(sc.dt));
    let link_subs: Vec<(u32, Subscription<AgentState>)> = sources
        .iter()
        .map(|&a| Ok((a, rt.subscription(&topics::agent_state(a), &state_profile)?)))
        .collect::<Result<_, RunError>>()?;

    // who listens to us: followers k with a_kj > 0 (on a switching graph, a late subscription
    // gets our history: nobody is waited for)
    let out: Vec<String> = (0..sc.followers())
        .filter(|&k| !sc.graphs.switches() && sc.graph.a[(k, j)] > 0.0)
        .map(|k| topics::follower_node(k as u32 + 1))
        .collect();
    let state_topic = topics::follower_state(agent);
    let meas_topic = topics::follower_measurement(agent);
    let control_topic = topics::follower_control(agent);
    let cs_topic = topics::follower_controller_state(agent);
    // the recorder reads every topic (its bag): it counts among the matches of our writers, so a
    // missing out-neighbour is not hidden by the recorder's reader
    let mut state_readers = out.clone();
    state_readers.push(topics::RECORDER_NODE.to_string());
    let mut reqs = vec![
        Requirement::new(&meas_sub, meas_topic.clone(), 1).peers([topics::PLANT_NODE]),
        Requirement::new(&state_pub, state_topic.clone(), state_readers.len()).peers(state_readers),
        Requirement::new(&control_pub, control_topic.clone(), 2).peers([topics::PLANT_NODE, topics::RECORDER_NODE]),
        Requirement::new(&cs_pub, cs_topic.clone(), 1).peers([topics::RECORDER_NODE]),
    ];
    for (a, sub) in &link_subs {
        reqs.push(Requirement::new(sub, topics::agent_state(*a), 1).peers([topics::agent_node(*a)]));
    }
    rt.discover(&reqs, timing.discovery_timeout()).await?;
    drop(reqs);
    tracing::info!(follower = agent, sources = ?sources, "discovered its peers");

    // only the owners' samples: the plant's measurement, follower k's state, the leader's
    let prov = rt.provenance()?.room_for_replay(timing.depth).clone();
    let mut subs = Subscriptions {
        fqn: fqn.clone(),
        profile: state_profile.clone(),
        prov: prov.clone(),
        handles: Default::default(),
        readers: Default::default(),
        merged: select_all(Vec::new()),
    };
    subs.add(Src::Meas, &meas_topic, topics::PLANT_NODE, meas_sub);
    if let Some(c) = clock_sub {
        subs.add_clock(c);
    }
    for (a, sub) in link_subs {
        subs.add(Src::Link(a), &topics::agent_state(a), &topics::agent_node(a), sub);
    }
    let publishers = Publishers {
        agent,
        state: &state_pub,
        control: &control_pub,
        cs: &cs_pub,
        outlet: mas_node::publish::Outlet::default(),
        on_full: match timing.mode {
            Mode::Lockstep => mas_node::publish::OnFull::Retry(timing.absent_timeout()),
            Mode::Realtime => mas_node::publish::OnFull::Drop,
        },
    };
    let (result, outlet, mut rejections) = {
        let mut f = Follower {
            sc: &sc,
            wiring: Wiring {
                j,
                rt: &mut rt,
                subs,
                keep: mas_node::security::SecurityEnv::from_env().enable.as_deref() == Some("true"),
            },
            p: publishers,
            live: Live { watch },
            stats_path,
            rejections: Default::default(),
        };
        let result = driver::run(&mut f, checkpoint.as_ref()).await;
        (
            result,
            std::mem::take(&mut f.p.outlet),
            std::mem::take(&mut f.rejections),
        )
    };
    rejections.absorb(&prov.rejections.lock().unwrap());
    mas_node::report::append(
        name.trim_start_matches('/'),
        &serde_json::json!({"publish": outlet.to_json(), "rejected": rejections.total(), "writers": prov.report()}),
    );
    super::warn_refused(&outlet, &rejections);
    // the record first (RECORD_LINGER), then every writer, up to LINGER (the state writer's
    // readers may include a killed neighbour's, which never acknowledge)
    mas_node::runtime::linger_for_record(&[&cs_pub], "controller states").await;
    rt.shutdown(LINGER, (state_pub, control_pub, cs_pub)).await?;
    result
}

/// What a running follower works with, built by [`run`] for its [`driver`].
struct Follower<'s, 'n> {
    sc: &'s Scenario,
    wiring: Wiring<'n>,
    p: Publishers<'n>,
    live: Live,
    stats_path: Option<PathBuf>,
    /// What the machine rejected, once it is done.
    rejections: mas_msgs::validate::Rejections,
}

/// Follower j's node and its input subscriptions.
struct Wiring<'n> {
    j: usize,
    rt: &'n mut NodeRuntime,
    subs: Subscriptions,
    /// Keep every subscription once made (a secured run: RustDDS's DDS Security cannot decode
    /// what a writer sends to a reader made again on a topic the participant left, seen as
    /// `SecurityError` "ring ... Unspecified" at the second switch to such a topic).
    keep: bool,
}

impl Wiring<'_> {
    fn merged(&mut self) -> &mut Merged {
        &mut self.subs.merged
    }

    fn node(&self) -> &ros2_client::Node {
        &self.rt.node
    }
}

type Merged = futures::stream::SelectAll<futures::stream::BoxStream<'static, In>>;

/// Follower j's input subscriptions, each gated to its owner's samples, merged into one stream;
/// each stream owns its subscription, so dropping one ends (and deletes) it.
struct Subscriptions {
    fqn: String,
    /// Of the state topics.
    profile: ros2_client::QosProfile,
    prov: mas_node::provenance::Provenance,
    /// Per in-link source, what ends its stream and its reader's gid.
    handles: std::collections::BTreeMap<u32, (futures::stream::AbortHandle, ros2_client::Gid)>,
    /// Per node we read, its input's topic and our reader's GUID (the last one made).
    readers: std::collections::BTreeMap<String, (String, ros2_client::dds::rustdds::GUID)>,
    merged: Merged,
}

impl Subscriptions {
    fn add(&mut self, src: Src, topic: &str, owner_node: &str, sub: Subscription<AgentState>) {
        let gid = ros2_client::Gid::from(sub.guid());
        self.readers
            .insert(owner_node.to_string(), (topic.to_string(), sub.guid()));
        let owned = futures::stream::unfold(sub, |sub| async move {
            let r = sub.async_take().await;
            Some((r, sub))
        });
        let gated = self.prov.gate(owned, topic, &topics::peer(&self.fqn, owner_node));
        let (stream, handle) = futures::stream::abortable(gated.map(move |r| In::Sample((src, r))));
        if let Src::Link(a) = src {
            self.handles.insert(a, (handle, gid));
        }
        self.merged.push(stream.boxed());
    }

    /// Lockstep: the plant's /clock, whose last sample (past the last step) ends the run.
    fn add_clock(&mut self, sub: Subscription<Clock>) {
        let owned = futures::stream::unfold(sub, |sub| async move {
            let r = sub.async_take().await;
            Some((r, sub))
        });
        let gated = self
            .prov
            .gate(owned, topics::CLOCK, &topics::peer(&self.fqn, topics::PLANT_NODE));
        self.merged.push(gated.map(In::Clock).boxed());
    }

    /// Ends source `a`'s stream: its subscription goes with it when the merged stream next
    /// looks. Returns the reader's gid.
    fn remove(&mut self, a: u32) -> Option<ros2_client::Gid> {
        self.readers.remove(&topics::agent_node(a));
        self.handles.remove(&a).map(|(h, gid)| {
            h.abort();
            gid
        })
    }
}

/// Parameters that apply while the node runs (set through the rcl_interfaces services).
struct Live {
    watch: params::ParamWatch,
}

impl Live {
    /// The gains and link faults, if any parameter was set since the last look (one atomic load
    /// otherwise).
    fn changed(&mut self, node: &ros2_client::Node, sc: &Scenario) -> Option<(crate::control::law::LawParams, Links)> {
        self.watch.changed().then(|| Self::current(node, sc))
    }

    /// The gains and link faults the parameters say now.
    fn current(node: &ros2_client::Node, sc: &Scenario) -> (crate::control::law::LawParams, Links) {
        let t = params::get_f64(node, "T").unwrap_or(sc.t_pred);
        let nu = params::get_string(node, "nu")
            .and_then(|s| crate::scenario::NuFraction::parse(&s).ok())
            .map_or(sc.law.nu, |f| f.value());
        let omega = params::get_f64(node, "omega").unwrap_or(sc.law.omega);
        let varpi = params::get_f64(node, "varpi").unwrap_or(sc.law.varpi);
        let dropped: std::collections::BTreeSet<u32> = match node.get_parameter("dropped_links") {
            Some(ros2_client::ParameterValue::IntegerArray(v)) => v.iter().map(|k| *k as u32).collect(),
            _ => Default::default(),
        };
        let policy = params::get_string(node, "link_policy")
            .and_then(|s| LinkPolicy::parse(&s).ok())
            .unwrap_or(LinkPolicy::Hold);
        (sc.law_with(t, nu, omega, varpi), Links { dropped, policy })
    }
}

struct Publishers<'a> {
    agent: u32,
    state: &'a ros2_client::Publisher<AgentState>,
    control: &'a ros2_client::Publisher<Control>,
    cs: &'a ros2_client::Publisher<ControllerState>,
    outlet: mas_node::publish::Outlet,
    on_full: mas_node::publish::OnFull,
}

impl Publishers<'_> {
    /// A state the machine made.
    fn publish_state(&mut self, m: AgentState) -> Result<(), RunError> {
        self.outlet
            .publish(self.state, &topics::follower_state(self.agent), m, self.on_full)
            .map(drop)
    }

    /// A control the machine made.
    fn publish_control(&mut self, c: Control) -> Result<(), RunError> {
        self.outlet
            .publish(self.control, &topics::follower_control(self.agent), c, self.on_full)
            .map(drop)
    }

    fn controller_state(&mut self, cs: ControllerState) -> Result<(), RunError> {
        self.outlet
            .publish(
                self.cs,
                &topics::follower_controller_state(self.agent),
                cs,
                self.on_full,
            )
            .map(drop)
    }
}
