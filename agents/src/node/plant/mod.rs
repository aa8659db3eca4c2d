//! The plant simulator as a node: owns the follower dynamics and the clock. Lockstep: publishes
//! every x_j(t_k), waits for every u_j(k) (with a deadline: a missing u_j is held from its last
//! value), integrates one RK4 step, repeats. Real time: steps at wall-clock rate 1/dt and
//! applies the latest u_j it holds (zero-order hold). Both are policies of one machine
//! ([`crate::protocol::plant::PlantMachine`]), driven by [`drive`].

use super::params;
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use mas_msgs::{qos, topics, AgentState, Clock, Control};
use mas_node::discovery::Requirement;
use mas_node::observers::{Need, Writer};
use mas_node::rosargs::RosArgs;
use mas_node::runtime::LINGER;
use mas_node::RunError;
use ros2_client::{MessageInfo, Publisher, Subscription};
use std::path::PathBuf;

mod drive;

type Item = (usize, ros2_client::ReadResult<(Control, MessageInfo)>);

/// Runs the plant until t_end.
pub async fn run(
    sc: Scenario,
    stats_path: Option<PathBuf>,
    progress: Option<PathBuf>,
    checkpoint: Option<Checkpointing>,
    ros: RosArgs,
) -> Result<(), RunError> {
    let timing = sc.timing.clone();
    let nf = sc.followers();
    let sc_check = sc.clone();
    let fqn = params::node_fqn(topics::PLANT_NODE, &ros);
    let (mut rt, watch) = params::create_param_node(
        &fqn,
        params::plant_defaults(&sc),
        &ros.params,
        params::Participant::Own(ros.enclave.as_deref()),
        false,
        move |n: &str, v: &ros2_client::ParameterValue| params::check_plant_param(&sc_check, n, v),
    )?;
    // restarted: followers that are dead now are waited for by the lockstep loop
    rt.rejoining = checkpoint.as_ref().is_some_and(|c| c.resume);
    let profile = timing.qos_kind().profile(timing.depth);
    let mut meas_pubs: Vec<Publisher<AgentState>> = Vec::new();
    let mut control_subs: Vec<Subscription<Control>> = Vec::new();
    for j in 0..nf as u32 {
        meas_pubs.push(rt.publisher(&topics::follower_measurement(j + 1), &profile)?);
        control_subs.push(rt.subscription(&topics::follower_control(j + 1), &profile)?);
    }
    let clock_pub = rt.publisher::<Clock>(topics::CLOCK, &qos::clock())?;
    discovered(&mut rt, (&meas_pubs, &control_subs, &clock_pub), &timing).await?;
    tracing::info!(followers = nf, steps = timing.steps(), mode = ?timing.mode, "plant discovered its peers");
    observed(&mut rt, &fqn, (&meas_pubs, &clock_pub), &profile, &timing).await?;

    // only follower j's own controls
    let prov = rt.provenance()?.room_for_replay(timing.depth).clone();
    let streams: Vec<futures::stream::BoxStream<'_, Item>> = control_subs
        .iter()
        .enumerate()
        .map(|(j, s)| {
            let a = j as u32 + 1;
            let owner = topics::peer(&fqn, &topics::follower_node(a));
            prov.gate(s.async_stream(), &topics::follower_control(a), &owner)
                .map(move |r| (j, r))
                .boxed()
        })
        .collect();
    let live = PlantLive { node: &rt.node, watch };
    let io = PlantIo {
        meas: &meas_pubs,
        clock: &clock_pub,
        outlet: mas_node::publish::Outlet::default(),
        on_full: match timing.mode {
            Mode::Lockstep => mas_node::publish::OnFull::Retry(timing.absent_timeout()),
            Mode::Realtime => mas_node::publish::OnFull::Drop,
        },
    };
    let (result, outlet, mut rejections) = {
        let mut plant = Plant {
            sc: &sc,
            io,
            rejections: Default::default(),
            merged: select_all(streams),
            live,
            stats_path,
            progress,
            prov: prov.clone(),
            ctx: &rt.ctx,
            control_guids: control_subs.iter().map(|s| s.guid()).collect(),
        };
        let result = drive::run(&mut plant, checkpoint.as_ref()).await;
        (
            result,
            std::mem::take(&mut plant.io.outlet),
            std::mem::take(&mut plant.rejections),
        )
    };
    rejections.absorb(&prov.rejections.lock().unwrap());
    super::warn_refused(&outlet, &rejections);
    let meas: Vec<&dyn mas_node::runtime::Acknowledge> = meas_pubs.iter().map(|p| p as _).collect();
    mas_node::runtime::linger_for_record(&meas, "measurements").await;
    drop(meas);
    rt.shutdown(LINGER, (meas_pubs, control_subs, clock_pub)).await?;
    result
}

/// Every follower's endpoints, the recorder's and the leader's have matched the plant's.
async fn discovered(
    rt: &mut mas_node::runtime::NodeRuntime,
    (meas_pubs, control_subs, clock_pub): (&[Publisher<AgentState>], &[Subscription<Control>], &Publisher<Clock>),
    timing: &mas_node::timing::TimingSpec,
) -> Result<(), RunError> {
    let mut reqs = Vec::new();
    for j in 0..meas_pubs.len() {
        let f = topics::follower_node(j as u32 + 1);
        reqs.push(
            Requirement::new(&meas_pubs[j], topics::follower_measurement(j as u32 + 1), 2)
                .peers([f.clone(), topics::RECORDER_NODE.to_string()]),
        );
        reqs.push(Requirement::new(&control_subs[j], topics::follower_control(j as u32 + 1), 1).peers([f]));
    }
    reqs.push(Requirement::new(clock_pub, topics::CLOCK, 1).peers([topics::LEADER_NODE]));
    rt.discover(&reqs, timing.discovery_timeout()).await
}

/// Step 0 once every observer there is has matched, and every other node's wait is over.
async fn observed(
    rt: &mut mas_node::runtime::NodeRuntime,
    fqn: &str,
    (meas_pubs, clock_pub): (&[Publisher<AgentState>], &Publisher<Clock>),
    profile: &ros2_client::QosProfile,
    timing: &mas_node::timing::TimingSpec,
) -> Result<(), RunError> {
    let mut writers = Vec::new();
    let mut needs = Vec::new();
    for (j, p) in meas_pubs.iter().enumerate() {
        let topic = topics::follower_measurement(j as u32 + 1);
        needs.push(Need::required(
            topic.clone(),
            topics::peer(fqn, &topics::follower_node(j as u32 + 1)),
        ));
        needs.push(Need::expected(topic.clone(), topics::peer(fqn, topics::RECORDER_NODE)));
        writers.push(Writer::of_run(p, topic, profile, timing));
    }
    writers.push(Writer::of_run(clock_pub, topics::CLOCK, qos::clock(), timing));
    needs.push(Need::expected(topics::CLOCK, topics::peer(fqn, topics::LEADER_NODE)));
    let nodes = topics::run_nodes(fqn, meas_pubs.len() as u32);
    rt.wait_for_observers(&writers, &needs, &nodes, timing).await?;
    Ok(())
}

/// What a running plant works with, built by [`run`] for its driver ([`drive`]).
struct Plant<'s, 'n> {
    sc: &'s Scenario,
    io: PlantIo<'n>,
    /// What the machine rejected (merged in at the end of the run).
    rejections: super::Rejections,
    merged: Merged<'n>,
    live: PlantLive<'n>,
    stats_path: Option<PathBuf>,
    progress: Option<PathBuf>,
    prov: mas_node::provenance::Provenance,
    /// For what an absent follower's control reader is matched with ([`super::explain_absent`]).
    ctx: &'n ros2_client::Context,
    control_guids: Vec<ros2_client::dds::rustdds::GUID>,
}

type Merged<'n> = futures::stream::SelectAll<futures::stream::BoxStream<'n, Item>>;

/// The parameters set while running (disturbance amplitudes).
struct PlantLive<'a> {
    node: &'a ros2_client::Node,
    watch: params::ParamWatch,
}

impl PlantLive<'_> {
    /// The disturbance amplitudes, if any parameter was set since the last look (at the first
    /// look: those given at start-up).
    fn changed(&mut self) -> Option<Vec<f64>> {
        if !self.watch.changed() {
            return None;
        }
        match self.node.get_parameter("disturbance") {
            Some(ros2_client::ParameterValue::DoubleArray(d)) => Some(d),
            _ => None,
        }
    }
}

struct PlantIo<'a> {
    meas: &'a [Publisher<AgentState>],
    clock: &'a Publisher<Clock>,
    outlet: mas_node::publish::Outlet,
    on_full: mas_node::publish::OnFull,
}

impl PlantIo<'_> {
    /// The first step's measurements: waits (at most `limit`) until every reliable subscription
    /// has acknowledged them, so a reader that matched only just before has them before the
    /// step's deadline starts (ros2-client `Publisher::wait_for_acknowledgments`).
    async fn first_acked(&self, limit: std::time::Duration) {
        let writers: Vec<&dyn mas_node::runtime::Acknowledge> = self.meas.iter().map(|p| p as _).collect();
        match mas_node::runtime::acknowledged(&writers, limit).await {
            Some(took) => tracing::debug!(waited_ms = took.as_millis() as u64, "first step acknowledged"),
            None => tracing::warn!(
                waited_s = limit.as_secs_f64(),
                "first step not acknowledged by every subscription (timing.observer_wait_s); going on"
            ),
        }
    }

    /// A measurement, on its follower's topic.
    fn publish_measurement(&mut self, m: AgentState) -> Result<(), RunError> {
        let j = m.agent as usize - 1;
        let topic = topics::follower_measurement(m.agent);
        self.outlet.publish(&self.meas[j], &topic, m, self.on_full).map(drop)
    }

    fn publish_clock(&mut self, c: Clock) -> Result<(), RunError> {
        self.outlet
            .publish(self.clock, topics::CLOCK, c, self.on_full)
            .map(drop)
    }
}

/// What a restarted plant resumes from ([`crate::protocol::plant::PlantCheckpoint`]).
pub use crate::protocol::plant::PlantCheckpoint as Checkpoint;

pub use super::Checkpointing;

/// Reads a checkpoint and checks it against the scenario; errors name the file and field.
pub fn read_checkpoint(path: &std::path::Path, sc: &Scenario) -> Result<Checkpoint, RunError> {
    let c: Checkpoint = super::read_checkpoint(path)?;
    c.check(sc)
        .map_err(|(field, want)| RunError::Input(format!("checkpoint {}: {field}: expected {want}", path.display())))?;
    Ok(c)
}
