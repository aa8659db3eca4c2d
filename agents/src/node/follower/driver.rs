//! Follower j's DDS driver: its machine ([`FollowerMachine`]), lockstep or real time as
//! `timing.mode` says, fed from its subscriptions; the actions published, checkpointed,
//! subscribed, and each step's times written to the stats CSV.
//!
//! Layer: node.

use crate::node::journal::{self, Journal};
use crate::node::StepStats;
use crate::protocol::follower::{
    FollowerAction, FollowerCheckpoint, FollowerEvent, FollowerMachine, FollowerSetup, StepTimes,
};
use crate::scenario::Mode;
use mas_msgs::machine::{Machine, Nanos};
use mas_msgs::{topics, ControllerState};
use mas_node::drive::Driver;

use super::inbox::Arrivals;
use super::{Follower, Src};

/// Runs the machine until the run's last step (real time: or until the plant stops).
pub(super) async fn run(
    f: &mut Follower<'_, '_>,
    checkpoint: Option<&crate::node::Checkpointing>,
) -> Result<(), mas_node::RunError> {
    let sc = f.sc;
    let mut m = machine(f, checkpoint)?;
    let mut journal = match checkpoint.filter(|_| sc.timing.mode == Mode::Lockstep) {
        Some(c) => Some(Journal::open(&journal::beside(&c.path), sc.timing.depth, c.resume)?),
        None => None,
    };
    f.wiring.subscribe_exactly(&m.sources())?;
    let resumed = checkpoint.is_some_and(|c| c.resume) && sc.timing.mode == Mode::Lockstep;
    let mut stats = Stats::new(sc.timing.mode, f.stats_path.as_deref(), resumed)?;
    let d = Driver::new();
    let agent = f.p.agent;
    let mut arrivals = Arrivals::default();
    let mut result: Result<(), mas_node::RunError> = Ok(());
    let (law, links) = super::Live::current(f.wiring.node(), sc);
    m.handle(d.now(), FollowerEvent::Params { law, links });
    'run: loop {
        if let Some((law, links)) = f.live.changed(f.wiring.node(), sc) {
            m.handle(d.now(), FollowerEvent::Params { law, links });
        }
        while let Some(a) = m.poll_action(d.now()) {
            match a {
                FollowerAction::PublishState(st) => {
                    f.p.publish_state(st)?;
                    stats.state_pub = crate::node::wall_ns();
                }
                FollowerAction::PublishControl(c) => f.p.publish_control(c)?,
                FollowerAction::PublishControllerState(cs) => f.p.controller_state(cs)?,
                FollowerAction::Checkpoint(cp) => {
                    if let Some(c) = checkpoint {
                        crate::node::write_checkpoint(&c.path, &*cp)?;
                    }
                    if let Some(j) = journal.as_mut() {
                        j.append(cp.step, &cp.controller_state)?;
                    }
                }
                FollowerAction::Subscribe(a) => f.wiring.subscribe(a)?,
                FollowerAction::Unsubscribe(a) => f.wiring.unsubscribe(a),
                FollowerAction::Step(t) => stats.step(&d, &t, &mut arrivals),
                FollowerAction::Finished { .. } => break 'run,
                FollowerAction::Failed(e) => {
                    let subs = &f.wiring.subs;
                    crate::node::explain_absent(&f.wiring.rt.ctx, &subs.prov, &e, |n| subs.readers.get(n).cloned());
                    result = Err(e.into());
                    break 'run;
                }
            }
        }
        d.wait(&mut m, f.wiring.merged(), |item| Some(arrivals.event(agent, item)))
            .await?;
        stats.woke = d.now();
    }
    f.rejections.absorb(m.rejections());
    result?;
    stats.rows.write_to(f.stats_path.as_deref())
}

/// Follower j's machine; lockstep resumes from the checkpoint when asked to (real time does
/// not checkpoint).
fn machine(
    f: &Follower<'_, '_>,
    checkpoint: Option<&crate::node::Checkpointing>,
) -> Result<FollowerMachine, mas_node::RunError> {
    let sc = f.sc;
    let checkpoint = checkpoint.filter(|_| sc.timing.mode == Mode::Lockstep);
    let resume = match checkpoint.filter(|c| c.resume) {
        Some(c) => Some(crate::node::read_checkpoint::<FollowerCheckpoint>(&c.path)?),
        None => None,
    };
    let resumed = resume.as_ref().map(|c| c.step);
    let replay = match (checkpoint, resumed) {
        (Some(c), Some(_)) => journal::read::<ControllerState>(&journal::beside(&c.path))?
            .into_iter()
            .map(|(_, cs)| cs)
            .collect(),
        _ => Vec::new(),
    };
    let setup = FollowerSetup {
        j: f.wiring.j,
        keep_subscriptions: f.wiring.keep,
        resume,
        replay,
    };
    let m = FollowerMachine::new(sc, setup).map_err(|e| match (checkpoint, e) {
        (Some(c), crate::protocol::ProtocolError::Checkpoint(m)) => {
            mas_node::RunError::Input(format!("checkpoint {}: {m}", c.path.display()))
        }
        (_, e) => e.into(),
    })?;
    if let (Some(c), Some(step)) = (checkpoint, resumed) {
        tracing::warn!(
            step,
            replayed = m.replay_len(),
            "resuming from the checkpoint {}: step {step} was answered",
            c.path.display()
        );
    }
    Ok(m)
}

/// The per-step stats CSV (`--stats FILE`): lockstep's event times (wall ns), or real time's
/// measurement latency, compute time (from the wake-up to the step's answer out) and oldest
/// input.
struct Stats {
    mode: Mode,
    rows: StepStats,
    /// When the last state went out (wall ns) and the driver last woke (machine ns).
    state_pub: i64,
    woke: Nanos,
}

impl Stats {
    fn new(mode: Mode, path: Option<&std::path::Path>, append: bool) -> Result<Self, mas_node::RunError> {
        let names = match mode {
            Mode::Lockstep => vec![
                "step",
                "meas_recv_ns",
                "state_pub_ns",
                "inputs_ready_ns",
                "control_pub_ns",
            ],
            Mode::Realtime => vec!["step", "meas_latency_ns", "compute_ns", "max_input_age_steps"],
        };
        Ok(Stats {
            mode,
            rows: StepStats::streaming(names, path, append)?,
            state_pub: 0,
            woke: 0,
        })
    }

    fn step(&mut self, d: &Driver, t: &StepTimes, arrivals: &mut Arrivals) {
        let latency = arrivals.answered(t.step);
        match self.mode {
            Mode::Lockstep => self.rows.push(&[
                t.step as i64,
                d.wall_ns(t.meas_recv),
                self.state_pub,
                d.wall_ns(t.inputs_ready),
                crate::node::wall_ns(),
            ]),
            Mode::Realtime => self.rows.push(&[
                t.step as i64,
                latency,
                d.now().saturating_sub(self.woke) as i64,
                t.max_input_age as i64,
            ]),
        }
    }
}

impl super::Wiring<'_> {
    /// Subscriptions to exactly `sources` (a resumed follower on a switching graph).
    fn subscribe_exactly(&mut self, sources: &[u32]) -> Result<(), mas_node::RunError> {
        let have: Vec<u32> = self.subs.handles.keys().copied().collect();
        for &a in have.iter().filter(|a| !sources.contains(a)) {
            self.unsubscribe(a);
        }
        for &a in sources.iter().filter(|a| !have.contains(a)) {
            self.subscribe(a)?;
        }
        Ok(())
    }

    pub(super) fn subscribe(&mut self, a: u32) -> Result<(), mas_node::RunError> {
        let sub = self.rt.subscription(&topics::agent_state(a), &self.subs.profile)?;
        self.subs
            .add(Src::Link(a), &topics::agent_state(a), &topics::agent_node(a), sub);
        Ok(())
    }

    pub(super) fn unsubscribe(&mut self, a: u32) {
        if let Some(gid) = self.subs.remove(a) {
            self.rt.node.forget_reader(gid);
        }
    }
}
