//! What the bag is still owed when the record closes complete: the last step of each topic only
//! the bag keeps (every follower's state and control). Follower j writes its control and its
//! state with the controller state that can complete the record, and the recorder takes its
//! streams in turn, so those may be queued, or still on the way, when the last row is in.
//!
//! Layer: protocol.

use mas_msgs::topics::TopicId;
use std::collections::BTreeSet;

/// The bag-only topics whose sample of the record's last step has not come.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagTail {
    last: u64,
    owed: BTreeSet<TopicId>,
}

impl BagTail {
    /// For `followers` followers and a record of steps 0..=`last`.
    pub fn new(followers: usize, last: u64) -> Self {
        let owed = (1..=followers as u32)
            .flat_map(|j| [TopicId::FollowerState(j), TopicId::FollowerControl(j)])
            .collect();
        BagTail { last, owed }
    }

    /// A bag-only sample of `topic` for `step` arrived.
    pub fn saw(&mut self, topic: TopicId, step: u64) {
        if step >= self.last {
            self.owed.remove(&topic);
        }
    }

    /// The topics still owed their last step, in order.
    pub fn owed(&self) -> impl Iterator<Item = &TopicId> {
        self.owed.iter()
    }

    pub fn is_settled(&self) -> bool {
        self.owed.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_follower_owes_its_state_and_control_of_the_last_step_until_they_come() {
        let mut t = BagTail::new(2, 100);
        assert_eq!(t.owed().count(), 4);
        for j in 1..=2 {
            t.saw(TopicId::FollowerState(j), 99);
            t.saw(TopicId::FollowerControl(j), 50);
        }
        assert_eq!(t.owed().count(), 4, "earlier steps settle nothing");
        t.saw(TopicId::FollowerState(1), 100);
        t.saw(TopicId::FollowerControl(2), 100);
        t.saw(TopicId::Clock, 100);
        t.saw(TopicId::FollowerMeasurement(1), 100);
        assert_eq!(
            t.owed().copied().collect::<Vec<_>>(),
            [TopicId::FollowerState(2), TopicId::FollowerControl(1)]
        );
        assert!(!t.is_settled());
        t.saw(TopicId::FollowerControl(1), 101);
        t.saw(TopicId::FollowerState(2), 100);
        assert!(t.is_settled());
    }

    #[test]
    fn a_run_without_followers_owes_nothing() {
        assert!(BagTail::new(0, 10).is_settled());
    }
}
