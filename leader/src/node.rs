//! The leader node: publishes x_0(t_k) on `/leader/state`.
//!
//! Lockstep: the leader follows `/clock` (sim time, published by the plant) and stays at most a
//! small window of steps ahead of it; followers buffer early steps. Real time: one state per
//! `/clock` tick. It exits by itself once the plant's clock reaches t_end (lockstep: passes it, t_end + dt).

use crate::protocol::{LeaderAction, LeaderEvent, LeaderMachine};
use crate::Trajectory;
use mas_msgs::machine::Machine;
use mas_msgs::{qos, topics, AgentState, Clock, Time};
use mas_node::discovery::Requirement;
use mas_node::drive::Driver;
use mas_node::node::NodeSettings;
use mas_node::observers::{Need, Writer};
use mas_node::runtime::NodeRuntime;
use mas_node::timing::{Mode, TimingSpec};
use mas_node::RunError;
use serde::Deserialize;

/// The part of a scenario file the leader reads (the rest is the agents' business).
#[derive(Clone, Debug, Deserialize)]
pub struct LeaderView {
    #[serde(default)]
    pub leader: Trajectory,
    pub timing: TimingSpec,
    pub graph: GraphView,
    pub initial: InitialView,
}

#[derive(Clone, Debug, Deserialize)]
pub struct GraphView {
    pub leader: Vec<f64>,
    /// A switching graph's later leader weights.
    #[serde(default)]
    pub switch: Vec<SwitchView>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct SwitchView {
    pub leader: Vec<f64>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct InitialView {
    pub x: Vec<Vec<f64>>,
}

impl LeaderView {
    /// Parses and checks the leader's part of a scenario; errors name the field.
    pub fn parse(text: &str) -> Result<LeaderView, String> {
        let v: LeaderView = toml::from_str(text).map_err(|e| e.to_string())?;
        v.timing.validate().map_err(|(f, m)| format!("{f}: {m}"))?;
        match v.initial.x.first() {
            Some(x) if x.len() >= 2 => {}
            _ => return Err("initial.x: must hold one row of n >= 2 states per follower".into()),
        }
        v.leader.validate_order(v.order()).map_err(|e| format!("leader.{e}"))?;
        Ok(v)
    }

    /// Order n: the leader publishes x_0 = (y_0, ..., y_0^(n-1)).
    pub fn order(&self) -> usize {
        self.initial.x[0].len()
    }

    /// Followers that listen to the leader (b_j > 0) in every interval of the graph (the
    /// ones discovery waits for).
    pub fn listeners(&self) -> Vec<usize> {
        (0..self.graph.leader.len())
            .filter(|&j| {
                self.graph.leader[j] > 0.0
                    && self
                        .graph
                        .switch
                        .iter()
                        .all(|s| s.leader.get(j).is_some_and(|b| *b > 0.0))
            })
            .collect()
    }

    /// Whether the graph switches: followers subscribe and unsubscribe during the run.
    pub fn switches(&self) -> bool {
        !self.graph.switch.is_empty()
    }
}

/// The state message of step k (pure: the same numbers the in-process simulator uses).
pub fn state_message(tr: &Trajectory, timing: &TimingSpec, n: usize, k: u64) -> AgentState {
    let t = timing.t(k);
    let mut x = vec![0.0; n];
    tr.state(t, &mut x);
    AgentState {
        stamp: Time::from_secs_f64_clamped(t),
        step: k,
        agent: topics::LEADER_AGENT,
        x,
    }
}

/// Whether a /clock at step `s` is believable after `prev` (pure): within the run, not
/// backwards, and (once started) not further ahead than `max_jump` steps.
pub fn clock_check(s: u64, prev: u64, started: bool, last: u64, max_jump: u64) -> Result<(), String> {
    if s > last {
        // no step number: the text is a rejection key, one per reason
        Err("clock beyond the run's last step".into())
    } else if started && s < prev {
        Err("clock went backwards".into())
    } else if started && s - prev > max_jump {
        Err(format!("clock jumped ahead by more than {max_jump} steps"))
    } else {
        Ok(())
    }
}

/// Runs the leader node until the run ends; `rejoin`: restarted into a running run (its
/// start-up waits warn instead of failing, [`NodeRuntime::rejoining`]).
pub async fn run(view: LeaderView, node_name: &str, enclave: Option<String>, rejoin: bool) -> Result<(), RunError> {
    let mut rt = NodeRuntime::create(
        &NodeSettings::new(node_name)
            .parameter_services(true)
            .use_sim_time(true)
            .enclave(enclave),
    )?;
    rt.rejoining = rejoin;
    let timing = &view.timing;
    let profile = mas_msgs::qos::state_writer(
        timing.qos_kind(),
        timing.depth,
        view.switches(),
        timing.leader_window() as usize + 2,
    );
    let publisher = rt.publisher::<AgentState>(topics::LEADER_STATE, &profile)?;
    // before the spinner (which adds ros2-client's sim-time /clock reader), so the plant cannot
    // take this reader as the sign that our wait below is over (in a secured run a /clock reader
    // made after that one never received a sample, until RustDDS patch 15)
    let clock = rt.subscription::<Clock>(topics::CLOCK, &qos::clock())?;
    rt.wait_for_observers(
        &[Writer::of_run(&publisher, topics::LEADER_STATE, &profile, timing)],
        &[Need::expected(
            topics::LEADER_STATE,
            topics::peer(node_name, topics::RECORDER_NODE),
        )],
        &topics::run_nodes(node_name, view.graph.leader.len() as u32),
        timing,
    )
    .await?;
    let listeners: Vec<String> = view
        .listeners()
        .iter()
        .map(|j| topics::follower_node(*j as u32 + 1))
        .chain([topics::RECORDER_NODE.to_string()])
        .collect();
    rt.discover(
        &[
            Requirement::new(&publisher, topics::LEADER_STATE, listeners.len()).peers(listeners),
            Requirement::new(&clock, topics::CLOCK, 1).peers([topics::PLANT_NODE]),
        ],
        timing.discovery_timeout(),
    )
    .await?;
    tracing::info!(steps = timing.steps(), mode = ?timing.mode, "leader discovered its peers");
    let mut m = LeaderMachine::new(view.leader.clone(), timing.clone(), view.order());
    let mut outlet = mas_node::publish::Outlet::default();
    let on_full = match timing.mode {
        Mode::Lockstep => mas_node::publish::OnFull::Retry(timing.absent_timeout()),
        Mode::Realtime => mas_node::publish::OnFull::Drop,
    };
    let prov = rt.provenance()?.room_for_replay(timing.depth).clone();
    let d = Driver::new();
    {
        // only the plant's clock
        let stream = prov.gate(
            clock.async_stream(),
            topics::CLOCK,
            &topics::peer(node_name, topics::PLANT_NODE),
        );
        futures::pin_mut!(stream);
        'run: loop {
            while let Some(a) = m.poll_action(d.now()) {
                match a {
                    LeaderAction::Publish(msg) => {
                        outlet.publish(&publisher, topics::LEADER_STATE, msg, on_full)?;
                    }
                    LeaderAction::Finished { .. } => break 'run,
                    LeaderAction::Failed(e) => return Err(RunError::PeerAbsent(e.to_string())),
                }
            }
            let got = d
                .wait(&mut m, &mut stream, |r| match r {
                    Ok((c, _)) => Some(LeaderEvent::Clock(c)),
                    Err(e) => Some(LeaderEvent::Undecodable {
                        error: format!("{e:?}"),
                    }),
                })
                .await;
            if got.is_err() {
                break;
            }
        }
    }
    let mut rejections = mas_msgs::validate::Rejections::default();
    rejections.absorb(m.rejections());
    rejections.absorb(&prov.rejections.lock().unwrap());
    if rejections.total() > 0 {
        tracing::warn!(rejected = rejections.total(), counts = ?rejections.counts(), "messages rejected during the run");
    }
    // the clock reached the last step, but the recorder and observers may still need a repair
    // of the last window (seen: the recorder lacked the last 8 leader states under load)
    mas_node::runtime::linger_for_record(&[&publisher], "states").await;
    rt.shutdown(mas_node::runtime::LINGER, (clock, publisher)).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_of_the_paper_scenario() {
        let text = include_str!("../../launch_scripts/scenarios/paper.toml");
        let v = LeaderView::parse(text).unwrap();
        assert_eq!((v.order(), v.listeners(), v.timing.steps()), (2, vec![1], 10_000));
        let m = state_message(&v.leader, &v.timing, 2, 0);
        assert_eq!(m.x, vec![-1.0, 0.5], "y0(0) = -1, y0'(0) = 1.5 sin 0 + 0.5 cos 0");
        assert_eq!((m.step, m.agent), (0, 0));
        let m = state_message(&v.leader, &v.timing, 2, 1500);
        let t = 1500.0 * 1e-3;
        assert_eq!(m.x[0], v.leader.output(t));
        assert_eq!(m.stamp, Time::new(1, 500_000_000));
    }

    #[test]
    fn clocks_beyond_the_run_backwards_or_jumping_are_refused() {
        assert_eq!(
            clock_check(5, 0, false, 100, 42),
            Ok(()),
            "a first clock may be anywhere in the run"
        );
        assert_eq!(
            clock_check(101, 0, false, 100, 42).unwrap_err(),
            "clock beyond the run's last step"
        );
        assert_eq!(clock_check(9, 10, true, 100, 42).unwrap_err(), "clock went backwards");
        assert_eq!(clock_check(10, 10, true, 100, 42), Ok(()));
        assert_eq!(clock_check(52, 10, true, 100, 42), Ok(()));
        assert_eq!(
            clock_check(53, 10, true, 100, 42).unwrap_err(),
            "clock jumped ahead by more than 42 steps"
        );
    }

    #[test]
    fn bad_views_are_named() {
        let text = include_str!("../../launch_scripts/scenarios/paper.toml");
        let e = LeaderView::parse(&text.replace("dt = 1e-3", "dt = -1e-3")).unwrap_err();
        assert_eq!(e, "timing.dt: must be a finite number > 0, got -0.001");
        let e = LeaderView::parse(&text.replace("omega = 1.5", "omega = -1.5")).unwrap_err();
        assert!(e.starts_with("leader.terms[0].omega: must be >= 0"), "{e}");
    }
}
