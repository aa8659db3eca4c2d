//! Publishing that a full send window cannot stop.
//!
//! A reliable RustDDS writer refuses a sample (`WriteError::WouldBlock`, after the profile's
//! max blocking time) while [`mas_msgs::qos::WRITER_WINDOW`] samples are unacknowledged by some
//! matched reader, e.g. one of a killed process that stays matched until its lease runs out.
//! That is never fatal here: [`Outlet::publish`] counts it per topic and, in lockstep
//! ([`OnFull::Retry`]), tries again until the sample is admitted or the retry budget is spent;
//! in real time ([`OnFull::Drop`]) the sample is dropped (a newer one follows within a step).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use ros2_client::{Publisher, WriteError};

use crate::exit::RunError;

/// What to do when a writer's window is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnFull {
    /// Try again until admitted, for at most this long in all; then drop the sample.
    Retry(Duration),
    /// Drop the sample.
    Drop,
}

/// Counts of refused writes, by topic: what a node reports at the end of a run.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Outlet {
    /// `WouldBlock` answers per topic (a retried sample counts once per refusal).
    pub would_block: BTreeMap<String, u64>,
    /// Samples given up on per topic (dropped after `OnFull`).
    pub dropped: BTreeMap<String, u64>,
    last_log: Option<Instant>,
}

impl Outlet {
    /// Publishes `m` on `p` (topic name `topic`, for counts and messages). `Ok(false)`: dropped
    /// after a full window. Errors other than a full window are returned with the topic named.
    pub fn publish<M: serde::Serialize>(
        &mut self,
        p: &Publisher<M>,
        topic: &str,
        m: M,
        on_full: OnFull,
    ) -> Result<bool, RunError> {
        let start = Instant::now();
        let mut m = m;
        loop {
            match p.publish(m) {
                Ok(()) => return Ok(true),
                Err(WriteError::WouldBlock { data }) => {
                    *self.would_block.entry(topic.to_owned()).or_default() += 1;
                    if self.last_log.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        self.last_log = Some(Instant::now());
                        tracing::warn!(
                            topic,
                            refusals = self.would_block[topic],
                            "send window full (a reader that no longer acknowledges, e.g. of a dead process, until its lease ends): {}",
                            match on_full {
                                OnFull::Retry(_) => "retrying",
                                OnFull::Drop => "sample dropped",
                            }
                        );
                    }
                    match on_full {
                        OnFull::Retry(budget) if start.elapsed() < budget => m = data,
                        _ => {
                            *self.dropped.entry(topic.to_owned()).or_default() += 1;
                            return Ok(false);
                        }
                    }
                }
                Err(e) => return Err(RunError::Io(format!("publish {topic}: {e}"))),
            }
        }
    }

    /// Total refusals.
    pub fn total(&self) -> u64 {
        self.would_block.values().sum()
    }

    /// `{"would_block": {topic: n}, "dropped": {topic: n}}` for a node report.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"would_block": self.would_block, "dropped": self.dropped})
    }
}
