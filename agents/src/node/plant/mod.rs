//! The plant simulator as a node: owns the follower dynamics and the clock. Lockstep: publishes
//! every x_j(t_k), waits for every u_j(k) (with a deadline: a missing u_j is held from its last
//! value), integrates one RK4 step, repeats. Real time: steps at wall-clock rate 1/dt and
//! applies the latest u_j it holds (zero-order hold).

use super::params;
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use mas_msgs::{qos, topics, AgentState, Clock, Control, Time};
use mas_node::discovery::Requirement;
use mas_node::observers::{Need, Writer};
use mas_node::rosargs::RosArgs;
use mas_node::runtime::LINGER;
use mas_node::RunError;
use ros2_client::{MessageInfo, Publisher, Subscription};
use std::path::PathBuf;

mod lockstep;
mod realtime;

type Item = (usize, ros2_client::ReadResult<(Control, MessageInfo)>);

pub use crate::protocol::plant::Controls;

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
        ros.enclave.as_deref(),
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
    let mut reqs = Vec::new();
    for j in 0..nf {
        let f = topics::follower_node(j as u32 + 1);
        reqs.push(
            Requirement::new(&meas_pubs[j], topics::follower_measurement(j as u32 + 1), 2)
                .peers([f.clone(), topics::RECORDER_NODE.to_string()]),
        );
        reqs.push(Requirement::new(&control_subs[j], topics::follower_control(j as u32 + 1), 1).peers([f]));
    }
    reqs.push(Requirement::new(&clock_pub, topics::CLOCK, 1).peers([topics::LEADER_NODE]));
    rt.discover(&reqs, timing.discovery_timeout()).await?;
    drop(reqs);
    tracing::info!(followers = nf, steps = timing.steps(), mode = ?timing.mode, "plant discovered its peers");
    // step 0 once every observer there is has matched, and every other node's wait is over
    let mut writers = Vec::new();
    let mut needs = Vec::new();
    for (j, p) in meas_pubs.iter().enumerate() {
        let topic = topics::follower_measurement(j as u32 + 1);
        needs.push(Need::required(
            topic.clone(),
            topics::peer(&fqn, &topics::follower_node(j as u32 + 1)),
        ));
        needs.push(Need::expected(topic.clone(), topics::peer(&fqn, topics::RECORDER_NODE)));
        writers.push(Writer::of_run(p, topic, &profile, &timing));
    }
    writers.push(Writer::of_run(&clock_pub, topics::CLOCK, qos::clock(), &timing));
    needs.push(Need::expected(topics::CLOCK, topics::peer(&fqn, topics::LEADER_NODE)));
    rt.wait_for_observers(&writers, &needs, &topics::run_nodes(&fqn, nf as u32), &timing)
        .await?;
    drop(writers);

    // only follower j's own controls
    let prov = rt.provenance()?.clone();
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
    let mut controls = Controls::new(nf, timing.depth as u64);
    controls.last = timing.steps();
    let mut live = PlantLive {
        node: &rt.node,
        watch,
        model: sc.plant.clone(),
    };
    live.refresh();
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
            controls,
            merged: select_all(streams),
            live,
            stats_path,
            progress,
            prov: prov.clone(),
        };
        let result = match timing.mode {
            Mode::Lockstep => lockstep::run(&mut plant, checkpoint.as_ref()).await,
            Mode::Realtime => realtime::run(&mut plant).await,
        };
        (
            result,
            std::mem::take(&mut plant.io.outlet),
            std::mem::take(&mut plant.controls.rejections),
        )
    };
    rejections.absorb(&prov.rejections.lock().unwrap());
    super::warn_refused(&outlet, &rejections);
    rt.shutdown(LINGER, (meas_pubs, control_subs, clock_pub)).await?;
    result
}

/// What a running plant works with, built by [`run`] for the lockstep or real-time loop.
struct Plant<'s, 'n> {
    sc: &'s Scenario,
    io: PlantIo<'n>,
    controls: Controls,
    merged: Merged<'n>,
    live: PlantLive<'n>,
    stats_path: Option<PathBuf>,
    progress: Option<PathBuf>,
    prov: mas_node::provenance::Provenance,
}

type Merged<'n> = futures::stream::SelectAll<futures::stream::BoxStream<'n, Item>>;

impl<'s, 'n> Plant<'s, 'n> {
    /// Its parts, borrowed apart, for a loop.
    #[allow(clippy::type_complexity)]
    fn parts(
        &mut self,
    ) -> (
        &'s Scenario,
        &mut PlantIo<'n>,
        &mut Controls,
        &mut Merged<'n>,
        &mut PlantLive<'n>,
        Option<&std::path::Path>,
        Option<&std::path::Path>,
    ) {
        (
            self.sc,
            &mut self.io,
            &mut self.controls,
            &mut self.merged,
            &mut self.live,
            self.stats_path.as_deref(),
            self.progress.as_deref(),
        )
    }
}

/// The plant model with the parameters set while running (disturbance amplitudes).
struct PlantLive<'a> {
    node: &'a ros2_client::Node,
    watch: params::ParamWatch,
    model: crate::plant::PlantModel,
}

impl PlantLive<'_> {
    /// The disturbance amplitudes, if any parameter was set since the last look.
    fn changed(&mut self) -> Option<Vec<f64>> {
        if !self.watch.changed() {
            return None;
        }
        match self.node.get_parameter("disturbance") {
            Some(ros2_client::ParameterValue::DoubleArray(d)) => Some(d),
            _ => None,
        }
    }

    /// Real time: [`Self::changed`] applied to the model.
    fn refresh(&mut self) {
        if let Some(d) = self.changed() {
            if d.as_slice() != self.model.disturbance_amplitudes() {
                tracing::info!(disturbance = ?d, "disturbance amplitudes changed");
                self.model.set_disturbance_amplitudes(&d);
            }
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
    fn publish(&mut self, sc: &Scenario, k: u64, x: &[f64], clock: bool) -> Result<(), RunError> {
        for j in 0..self.meas.len() {
            self.measure(sc, j, k, x)?;
        }
        if clock {
            let stamp = Time::from_secs_f64_clamped(sc.timing.t(k));
            self.outlet
                .publish(self.clock, topics::CLOCK, Clock { clock: stamp }, self.on_full)?;
        }
        Ok(())
    }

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

    /// Follower j's step-k measurement.
    fn measure(&mut self, sc: &Scenario, j: usize, k: u64, x: &[f64]) -> Result<(), RunError> {
        let n = sc.n;
        self.publish_measurement(AgentState {
            stamp: Time::from_secs_f64_clamped(sc.timing.t(k)),
            step: k,
            agent: j as u32 + 1,
            x: x[j * n..j * n + n].to_vec(),
        })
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

/// [`crate::protocol::check_divergence`], as `mas simulate` words it.
fn check(sc: &Scenario, k: u64, x: &[f64]) -> Result<(), RunError> {
    crate::protocol::check_divergence(sc, k, x).map_err(RunError::from)
}
