//! The controls the plant receives, validated and classified by step (pure).
//!
//! Layer: protocol.

use crate::bounds::MAX_ABS_U;
use mas_msgs::lockstep::StepBuffer;
use mas_msgs::validate::{validate_control, Expect, MsgKind, Rejections, ValidationError};
use mas_msgs::{topics, Control};

/// Received controls, validated and classified by step.
#[derive(Debug)]
pub struct Controls {
    pub bufs: Vec<StepBuffer<f64>>,
    pub held: Vec<f64>,
    pub rejections: Rejections,
    pub topics: Vec<String>,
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

#[cfg(test)]
mod tests {
    use super::*;
    use mas_msgs::Time;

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
