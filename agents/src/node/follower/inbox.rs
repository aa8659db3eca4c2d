//! Follower j's samples as they come off DDS, as events of its machine.
//!
//! Layer: node.

use crate::node::latency_ns;
use crate::protocol::follower::{FollowerEvent, Src};
use mas_msgs::AgentState;
use ros2_client::MessageInfo;
use std::collections::BTreeMap;

pub(super) type Item = (Src, ros2_client::ReadResult<(AgentState, MessageInfo)>);

/// What comes off follower j's subscriptions: a state-shaped sample, or the plant's /clock.
pub(super) enum In {
    Sample(Item),
    Clock(ros2_client::ReadResult<(mas_msgs::Clock, MessageInfo)>),
}

/// How long the measurements took to arrive, from their DDS source timestamps [ns].
#[derive(Debug)]
pub(super) struct Arrivals {
    /// The fastest delivery seen so far: lateness is measured from it, so a constant clock
    /// offset between hosts cancels.
    fastest: i64,
    /// Each recent measurement step's latency (the real-time stats), until its step is answered.
    latency: BTreeMap<u64, i64>,
}

impl Default for Arrivals {
    fn default() -> Self {
        Arrivals {
            fastest: i64::MAX,
            latency: BTreeMap::new(),
        }
    }
}

/// Steps of latency kept at most (a follower that answers nothing forgets the oldest).
const KEPT: usize = 1024;

impl Arrivals {
    /// One received item as an event of follower j's machine (agent `agent`).
    pub(super) fn event(&mut self, agent: u32, item: In) -> FollowerEvent {
        let (src, r) = match item {
            In::Sample(item) => item,
            In::Clock(Ok((c, _))) => return FollowerEvent::Clock(c),
            In::Clock(Err(err)) => {
                return FollowerEvent::Undecodable {
                    topic: mas_msgs::topics::CLOCK.to_string(),
                    error: format!("{err:?}"),
                }
            }
        };
        match (src, r) {
            (Src::Meas, Ok((msg, info))) => {
                let age = latency_ns(&info).unwrap_or(0);
                self.fastest = self.fastest.min(age);
                self.latency.insert(msg.step, age);
                if self.latency.len() > KEPT {
                    self.latency.pop_first();
                }
                FollowerEvent::Measurement {
                    msg,
                    late_ns: age - self.fastest,
                }
            }
            (Src::Link(from), Ok((msg, _))) => FollowerEvent::State { from, msg },
            (src, Err(err)) => FollowerEvent::Undecodable {
                topic: match src {
                    Src::Meas => mas_msgs::topics::follower_measurement(agent),
                    Src::Link(a) => mas_msgs::topics::agent_state(a),
                },
                error: format!("{err:?}"),
            },
        }
    }

    /// Step k was answered: the latency of its measurement (0 if unknown), and those of steps
    /// up to k forgotten.
    pub(super) fn answered(&mut self, k: u64) -> i64 {
        let v = self.latency.get(&k).copied().unwrap_or(0);
        self.latency = self.latency.split_off(&(k + 1));
        v
    }
}
