//! The plant simulator as a node: owns the follower dynamics and the clock. Lockstep: publishes
//! every x_j(t_k), waits for every u_j(k) (with a deadline: a missing u_j is held from its last
//! value), integrates one RK4 step, repeats. Real time: steps at wall-clock rate 1/dt and
//! applies the latest u_j it holds (zero-order hold).

use super::params;
use super::Rejections;
use crate::bounds::MAX_ABS_U;
use crate::record::Divergence;
use crate::scenario::{Mode, Scenario};
use futures::stream::{select_all, StreamExt};
use mas_msgs::lockstep::{Change, Liveness, StepBuffer};
use mas_msgs::validate::{validate_control, Expect, MsgKind, ValidationError};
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

/// Received controls, validated and classified by step (pure).
#[derive(Debug)]
pub struct Controls {
    pub bufs: Vec<StepBuffer<f64>>,
    pub held: Vec<f64>,
    pub rejections: Rejections,
    topics: Vec<String>,
    /// The run's last step: controls beyond it are rejected.
    pub last: u64,
}

impl Controls {
    pub fn new(followers: usize, lookahead: u64) -> Self {
        Controls {
            bufs: (0..followers).map(|_| StepBuffer::new(0, lookahead)).collect(),
            held: vec![0.0; followers],
            rejections: Rejections::default(),
            topics: (0..followers).map(|j| topics::follower_control(j as u32 + 1)).collect(),
            last: u64::MAX,
        }
    }

    /// Lockstep: validates and buffers `c`, received on follower j's control topic. Returns
    /// whether it was a valid control (stored, or for a step already past: the sender is alive).
    pub fn offer(&mut self, j: usize, c: Control) -> bool {
        let expect = Expect::new()
            .agent(j as u32 + 1)
            .max_abs(MAX_ABS_U)
            .last_step(self.last);
        let step = c.step;
        let mut valid = false;
        let r = validate_control(&c, &expect).and_then(|()| {
            valid = true;
            let offer = self.bufs[j].offer(step, c.u);
            match offer.problem(step, &self.bufs[j]) {
                None => Ok(()),
                Some(problem) => Err(ValidationError {
                    msg: MsgKind::Control,
                    agent: j as u32 + 1,
                    problem,
                }),
            }
        });
        if let Err(e) = r {
            self.rejections.reject(&self.topics[j], &e);
        }
        valid
    }

    /// Lockstep: files one received item; a valid control marks its follower alive. Returns
    /// the follower that came back, if this did it.
    fn receive(&mut self, (j, r): Item, alive: &mut [Liveness], k: u64) -> Option<usize> {
        match r {
            Ok((c, _)) => {
                let step = c.step;
                if self.offer(j, c) && alive[j].heard() == Change::CameBack {
                    tracing::warn!(step = k, follower = j + 1, from_step = step, "follower is back");
                    return Some(j);
                }
                None
            }
            Err(err) => {
                self.rejections.reject_other(
                    &topics::follower_control(j as u32 + 1),
                    &format!("undecodable sample: {err:?}"),
                );
                None
            }
        }
    }

    /// Real time: holds the newest valid u_j; returns the step it was computed for.
    pub fn offer_latest(&mut self, j: usize, c: Control, newest: &mut [Option<u64>]) -> Option<u64> {
        let expect = Expect::new().agent(j as u32 + 1).max_abs(MAX_ABS_U);
        match validate_control(&c, &expect) {
            Ok(()) if newest[j].is_none_or(|s| c.step > s) => {
                newest[j] = Some(c.step);
                self.held[j] = c.u;
                Some(c.step)
            }
            Ok(()) => {
                self.rejections.reject_other(&self.topics[j], "stale or repeated step");
                None
            }
            Err(e) => {
                self.rejections.reject(&self.topics[j], &e);
                None
            }
        }
    }
}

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
    /// Re-reads the parameters if any was set since the last look.
    fn refresh(&mut self) {
        if !self.watch.changed() {
            return;
        }
        if let Some(ros2_client::ParameterValue::DoubleArray(d)) = self.node.get_parameter("disturbance") {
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
        let m = AgentState {
            stamp: Time::from_secs_f64_clamped(sc.timing.t(k)),
            step: k,
            agent: j as u32 + 1,
            x: x[j * n..j * n + n].to_vec(),
        };
        self.outlet
            .publish(
                &self.meas[j],
                &topics::follower_measurement(j as u32 + 1),
                m,
                self.on_full,
            )
            .map(drop)
    }
}

/// The plant at the start of step `step`, before that step's measurements go out: what a
/// restarted plant resumes from (`plant --checkpoint FILE --resume`). Floats round-trip exactly
/// through JSON, so a resumed run is the same computation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    pub step: u64,
    /// x_{j,i}, follower by follower.
    pub x: Vec<f64>,
    /// The last control received from each follower.
    pub held: Vec<f64>,
    /// Disturbance amplitudes in force (a run-time parameter).
    pub disturbance: Vec<f64>,
    pub deadline_misses: Vec<u64>,
}

pub use super::Checkpointing;
use super::{read_checkpoint, write_checkpoint};

impl Checkpoint {
    /// Replaces the file atomically (write, then rename).
    pub fn write(&self, path: &std::path::Path) -> Result<(), RunError> {
        write_checkpoint(path, self)
    }

    /// Reads a checkpoint and checks it against the scenario; errors name the file and field.
    pub fn read(path: &std::path::Path, sc: &Scenario) -> Result<Checkpoint, RunError> {
        let c: Checkpoint = read_checkpoint(path)?;
        let nf = sc.followers();
        let bad = |field: &str, want: String| {
            Err(RunError::Input(format!(
                "checkpoint {}: {field}: expected {want}",
                path.display()
            )))
        };
        if c.step > sc.timing.steps() {
            return bad(
                "step",
                format!("a step of the run (0..={}), got {}", sc.timing.steps(), c.step),
            );
        }
        if c.x.len() != nf * sc.n || c.x.iter().any(|v| !v.is_finite()) {
            return bad("x", format!("{} finite values", nf * sc.n));
        }
        if c.held.len() != nf || c.deadline_misses.len() != nf {
            return bad("held / deadline_misses", format!("{nf} values each"));
        }
        Ok(c)
    }
}

/// [`Divergence::check_x`] for every follower, as `mas simulate` words it.
fn check(sc: &Scenario, k: u64, x: &[f64]) -> Result<(), RunError> {
    for (j, xj) in x.chunks_exact(sc.n).enumerate() {
        if let Some(reason) = Divergence::check_x(sc.divergence_bound, xj) {
            return Err(RunError::Divergence(format!(
                "diverged: follower {} at t = {} s (step {k}): {reason}",
                j + 1,
                sc.timing.t(k)
            )));
        }
    }
    Ok(())
}

/// A follower's outage as the plant saw it: from the step it went absent, for how long.
#[derive(Debug)]
struct Outage {
    follower: usize,
    step: u64,
    since: std::time::Instant,
    end_step: Option<u64>,
    seconds: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(step: u64, agent: u32, u: f64) -> Control {
        Control {
            stamp: Time::ZERO,
            step,
            agent,
            u,
        }
    }

    #[test]
    fn controls_are_validated_and_held() {
        let mut cs = Controls::new(2, 8);
        assert!(cs.offer(0, c(0, 1, 3.0)));
        assert!(
            cs.offer(0, c(0, 1, 4.0)),
            "a duplicate is rejected, but its sender is alive"
        );
        assert!(!cs.offer(1, c(0, 1, 4.0)), "agent 1 on follower 2's topic");
        assert!(!cs.offer(1, c(0, 2, f64::INFINITY)));
        assert!(!cs.offer(1, c(0, 2, 1e300)));
        assert_eq!(cs.bufs[0].take(0), Some(3.0));
        assert_eq!(cs.rejections.total(), 4);
        let mut newest = vec![None, None];
        assert_eq!(cs.offer_latest(1, c(7, 2, 1.5), &mut newest), Some(7));
        assert_eq!(cs.offer_latest(1, c(6, 2, 2.5), &mut newest), None);
        assert_eq!(cs.held, vec![0.0, 1.5]);
    }
}
