//! What the world does with a node's actions: publishing sends on the simulated links,
//! checkpoints are kept for its next incarnation, subscriptions match after a delay; what
//! reaches the recorder is filed.
//!
//! Layer: dst.

use super::{Act, Ev, NodeId, Payload, Recorded, World};
use crate::protocol::assembly::Part;
use crate::protocol::follower::FollowerAction;
use crate::protocol::plant::PlantAction;
use leader::protocol::LeaderAction;

impl World<'_> {
    pub(super) fn carry_out(&mut self, id: NodeId, act: Act) {
        match act {
            Act::Leader(a) => match a {
                LeaderAction::Publish(st) => {
                    // a restarted leader's states before its join, said again: drawn apart
                    let joined = match &self.slot(id).proto {
                        Some(super::Proto::Leader(m)) => m.joined_at(),
                        _ => None,
                    };
                    let again = joined.is_some_and(|s| st.step < s);
                    self.replaying(again, |w| {
                        w.record(id, Recorded::Leader(st.clone()));
                        w.publish_state(id, 0, st);
                    });
                }
                LeaderAction::Finished { .. } => self.slot(id).done = true,
                LeaderAction::Failed(e) => self.failed(id, e.to_string()),
            },
            Act::Follower(a) => self.follower_action(id, a),
            Act::Plant(a) => self.plant_action(id, a),
        }
    }

    /// Runs `f` with the draws of a journal said again (`again`) from their own stream: every
    /// seed's run is otherwise what it was before nodes said their journals.
    fn replaying(&mut self, again: bool, f: impl FnOnce(&mut Self)) {
        if again {
            std::mem::swap(&mut self.rng, &mut self.replay_rng);
        }
        f(self);
        if again {
            std::mem::swap(&mut self.rng, &mut self.replay_rng);
        }
    }

    pub(super) fn failed(&mut self, id: NodeId, e: String) {
        let slot = self.slot(id);
        slot.done = true;
        slot.failed = Some(e);
    }

    fn follower_action(&mut self, id: NodeId, a: FollowerAction) {
        let NodeId::Follower(j) = id else { return };
        match a {
            FollowerAction::PublishState(st) => self.publish_state(id, j as u32 + 1, st),
            FollowerAction::PublishControl(c) => self.send(id, NodeId::Plant, Payload::Control(c)),
            FollowerAction::PublishControllerState(cs) => {
                // a resumed follower's journal, said again: drawn apart (see `replaying`)
                let again = self.slot(id).follower_cp.as_ref().is_some_and(|cp| cs.step < cp.step);
                self.replaying(again, |w| w.record(id, Recorded::Cs(cs)));
            }
            FollowerAction::Checkpoint(cp) => {
                let depth = self.sc.timing.depth;
                let slot = self.slot(id);
                slot.journal.push_back(cp.controller_state.clone());
                while slot.journal.len() > depth {
                    slot.journal.pop_front();
                }
                slot.follower_cp = Some(*cp);
            }
            FollowerAction::Subscribe(a) => {
                let m = self.now + self.rng.range(self.s.match_delay.0, self.s.match_delay.1);
                let took = m - self.now;
                if took >= self.slow {
                    self.cause(|| format!("{id}'s subscription to agent {a} matched after {} ms", took / 1_000_000));
                }
                let slot = self.slot(id);
                slot.subs.insert(a, m);
                let inc = slot.inc;
                self.push(m, Ev::Matched { j, inc, a });
            }
            FollowerAction::Unsubscribe(a) => {
                self.slot(id).subs.remove(&a);
            }
            FollowerAction::Step(_) => {}
            FollowerAction::Finished { .. } => self.slot(id).done = true,
            FollowerAction::Failed(e) => self.failed(id, e.to_string()),
        }
    }

    fn plant_action(&mut self, id: NodeId, a: PlantAction) {
        match a {
            PlantAction::Checkpoint(cp) => {
                let depth = self.sc.timing.depth;
                let slot = self.slot(id);
                slot.plant_journal.push_back((cp.step, cp.x.clone()));
                while slot.plant_journal.len() > depth {
                    slot.plant_journal.pop_front();
                }
                slot.plant_cp = Some(*cp);
            }
            PlantAction::PublishMeasurement(m) => {
                let j = m.agent as usize - 1;
                // a resumed plant's journal, said again: drawn apart (see `replaying`)
                let again = m.step < self.plant_step;
                self.plant_step = self.plant_step.max(m.step);
                if m.step == self.sc.timing.steps() && self.ending.last_step_at.is_none() {
                    self.ending.last_step_at = Some(self.now);
                }
                self.replaying(again, |w| {
                    w.record(id, Recorded::Meas(m.clone()));
                    w.send(id, NodeId::Follower(j), Payload::Meas(m));
                });
            }
            PlantAction::PublishClock(c) => {
                // the leader, and the followers (a lockstep run ends with the clock past its
                // last step)
                let to: Vec<NodeId> = self.slots.iter().map(|s| s.id).filter(|&n| n != id).collect();
                for n in to {
                    self.send(id, n, Payload::Clock(c));
                }
            }
            PlantAction::AwaitAcknowledgement => {
                let (at, inc) = (self.now + 2 * self.s.delay.1, self.slot(id).inc);
                self.push(
                    at,
                    Ev::Deliver {
                        from: id,
                        to: id,
                        inc,
                        payload: Payload::Acked,
                    },
                );
            }
            PlantAction::Progress(_) | PlantAction::Step { .. } => {}
            PlantAction::Finished(_) => self.slot(id).done = true,
            PlantAction::Failed(e) => {
                if matches!(e, crate::protocol::ProtocolError::Diverged { .. }) {
                    self.ending.diverged = Some(e.to_string());
                }
                self.failed(id, e.to_string())
            }
        }
    }

    pub(super) fn recorded(&mut self, r: Recorded) {
        let rec = &mut self.recorder;
        let (part, step, ok, values) = match r {
            Recorded::Leader(m) => {
                let v = vec![m.x.first().copied().unwrap_or(f64::NAN)];
                (Part::Leader, m.step, rec.offer_leader(&m), v)
            }
            Recorded::Meas(m) => {
                let (j, v) = (m.agent as usize - 1, m.x.clone());
                (Part::Measurement(j), m.step, rec.offer_measurement(j, &m), v)
            }
            Recorded::Cs(m) => {
                let j = m.agent as usize - 1;
                let mut v = m.z.clone();
                v.extend(&m.alpha);
                v.extend(&m.zeta);
                v.extend(&m.chi_hat);
                v.push(m.u);
                (Part::ControllerState(j), m.step, rec.offer_controller_state(j, &m), v)
            }
        };
        if !ok && step <= rec.last() {
            crate::dst::check_duplicate(rec, part, step, &values, &mut self.ending.conflicts);
        }
    }
}
