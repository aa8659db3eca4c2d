//! Follower j in lockstep: the DDS driver of its machine ([`FollowerMachine`]).
//!
//! Layer: node.

use crate::node::StepStats;
use crate::protocol::follower::{FollowerAction, FollowerCheckpoint, FollowerEvent, FollowerMachine, FollowerSetup};
use mas_msgs::machine::Machine;
use mas_msgs::topics;
use mas_node::drive::Driver;

use super::inbox::to_event;
use super::{Follower, Src};

/// Runs the lockstep machine until the run's last step.
pub(super) async fn run(
    f: &mut Follower<'_, '_>,
    checkpoint: Option<&crate::node::Checkpointing>,
) -> Result<(), mas_node::RunError> {
    let sc = f.sc;
    let last = sc.timing.steps();
    let resume = match checkpoint.filter(|c| c.resume) {
        Some(c) => Some(crate::node::read_checkpoint::<FollowerCheckpoint>(&c.path)?),
        None => None,
    };
    let resumed = resume.as_ref().map(|c| c.step);
    let mut m = FollowerMachine::new(
        sc,
        FollowerSetup {
            j: f.wiring.j,
            keep_subscriptions: f.wiring.keep,
            resume,
        },
    )
    .map_err(|e| match (checkpoint, e) {
        (Some(c), crate::protocol::ProtocolError::Checkpoint(m)) => {
            mas_node::RunError::Input(format!("checkpoint {}: {m}", c.path.display()))
        }
        (_, e) => e.into(),
    })?;
    if let (Some(c), Some(step)) = (checkpoint, resumed) {
        tracing::warn!(
            step,
            "resuming from the checkpoint {}: step {step} was answered",
            c.path.display()
        );
    }
    f.wiring.subscribe_exactly(&m.sources())?;
    let names = vec![
        "step",
        "meas_recv_ns",
        "state_pub_ns",
        "inputs_ready_ns",
        "control_pub_ns",
    ];
    let mut stats = StepStats::new(names, last);
    let d = Driver::new();
    let agent = f.p.agent;
    let mut fastest = i64::MAX;
    let mut state_pub = 0i64;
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
                    state_pub = crate::node::wall_ns();
                }
                FollowerAction::PublishControl(c) => f.p.publish_control(c)?,
                FollowerAction::PublishControllerState(cs) => f.p.controller_state(cs)?,
                FollowerAction::Checkpoint(cp) => {
                    if let Some(c) = checkpoint {
                        crate::node::write_checkpoint(&c.path, &*cp)?;
                    }
                }
                FollowerAction::Subscribe(a) => f.wiring.subscribe(a)?,
                FollowerAction::Unsubscribe(a) => f.wiring.unsubscribe(a),
                FollowerAction::Step(t) => stats.push(&[
                    t.step as i64,
                    d.wall_ns(t.meas_recv),
                    state_pub,
                    d.wall_ns(t.inputs_ready),
                    crate::node::wall_ns(),
                ]),
                FollowerAction::Finished { .. } => break 'run,
                FollowerAction::Failed(e) => {
                    result = Err(e.into());
                    break 'run;
                }
            }
        }
        d.wait(&mut m, f.wiring.merged(), |item| {
            Some(to_event(agent, &mut fastest, item))
        })
        .await?;
    }
    f.inbox.rejections.absorb(m.rejections());
    result?;
    stats.write_to(f.stats_path.as_deref())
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
