//! Follower j's samples as they come off DDS: into its [`Inbox`] (real time) or as events of
//! its lockstep machine.
//!
//! Layer: node.

use crate::node::latency_ns;
use crate::protocol::follower::{FollowerEvent, Inbox, Src};
use mas_msgs::AgentState;
use ros2_client::MessageInfo;

pub(super) type Item = (Src, ros2_client::ReadResult<(AgentState, MessageInfo)>);

/// Files one received item (real time); read errors are counted as rejections.
pub(super) fn dispatch(inbox: &mut Inbox, item: Item, latest: bool) -> Option<Src> {
    let (src, r) = item;
    match r {
        Ok((msg, info)) => {
            if src == Src::Meas {
                // relative to the fastest delivery seen, so a constant clock offset between
                // hosts cancels
                let age = latency_ns(&info).unwrap_or(0);
                inbox.meas_fastest_ns = inbox.meas_fastest_ns.min(age);
                inbox.meas_age_ns = age - inbox.meas_fastest_ns;
            }
            let ok = if latest {
                inbox.offer_latest(src, msg)
            } else {
                inbox.offer(src, msg)
            };
            ok.then_some(src)
        }
        Err(err) => {
            let topic = inbox.channel(src).map(|c| c.topic.clone()).unwrap_or_default();
            inbox
                .rejections
                .reject_other(&topic, &format!("undecodable sample: {err:?}"));
            None
        }
    }
}

/// Lockstep: one received item as an event of follower j's machine. `fastest` is the fastest
/// delivery of a measurement seen so far [ns]: lateness is measured from it, so a constant
/// clock offset between hosts cancels.
pub(super) fn to_event(agent: u32, fastest: &mut i64, (src, r): Item) -> FollowerEvent {
    match (src, r) {
        (Src::Meas, Ok((msg, info))) => {
            let age = latency_ns(&info).unwrap_or(0);
            *fastest = (*fastest).min(age);
            FollowerEvent::Measurement {
                msg,
                late_ns: age - *fastest,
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
