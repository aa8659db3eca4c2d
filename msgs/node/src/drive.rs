//! The one driver loop of every node: a [`Machine`] fed from a DDS stream, woken at its timeout.
//!
//! ```text
//! let d = Driver::new();
//! loop {
//!     while let Some(a) = m.poll_action(d.now()) { /* publish, checkpoint, ... */ }
//!     d.wait(&mut m, &mut samples, to_event).await?;   // the next events, or the timeout
//! }
//! ```

use crate::exit::Closed;
use futures::{FutureExt, Stream, StreamExt};
use mas_msgs::machine::{Machine, Nanos};
use std::time::{Duration, Instant};

/// A node's clock (monotonic, from the driver's start) and its wait.
#[derive(Debug, Clone, Copy)]
pub struct Driver {
    origin: Instant,
    wall_origin_ns: i64,
}

impl Default for Driver {
    fn default() -> Self {
        Self::new()
    }
}

impl Driver {
    pub fn new() -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0);
        Driver {
            origin: Instant::now(),
            wall_origin_ns: wall,
        }
    }

    /// Now on the machine's clock.
    pub fn now(&self) -> Nanos {
        mas_msgs::machine::nanos(self.origin.elapsed())
    }

    /// A machine time as wall-clock ns since the Unix epoch (per-step stats across processes).
    pub fn wall_ns(&self, t: Nanos) -> i64 {
        self.wall_origin_ns.saturating_add(t as i64)
    }

    /// Waits for the next item of `events` or the machine's timeout, whichever is first, then
    /// hands the machine that item and every one already there (`to_event` maps them; `None`
    /// drops one), or the timeout.
    pub async fn wait<M, S, F>(&self, m: &mut M, events: &mut S, mut to_event: F) -> Result<(), Closed>
    where
        M: Machine,
        S: Stream + Unpin,
        F: FnMut(S::Item) -> Option<M::Event>,
    {
        let first = match m.poll_timeout() {
            Some(at) => {
                let until = tokio::time::Instant::from_std(self.origin + Duration::from_nanos(at));
                match tokio::time::timeout_at(until, events.next()).await {
                    Ok(item) => item,
                    Err(_) => {
                        m.handle_timeout(self.now());
                        return Ok(());
                    }
                }
            }
            None => events.next().await,
        };
        let item = first.ok_or(Closed)?;
        if let Some(ev) = to_event(item) {
            m.handle(self.now(), ev);
        }
        while let Some(Some(item)) = events.next().now_or_never() {
            if let Some(ev) = to_event(item) {
                m.handle(self.now(), ev);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts events; wants to be woken 20 ms after its start.
    struct Counter {
        got: Vec<u32>,
        timeouts: u32,
        at: Option<Nanos>,
    }

    impl Machine for Counter {
        type Event = u32;
        type Action = ();
        fn handle(&mut self, _now: Nanos, ev: u32) {
            self.got.push(ev);
        }
        fn handle_timeout(&mut self, _now: Nanos) {
            self.timeouts += 1;
            self.at = None;
        }
        fn poll_action(&mut self, _now: Nanos) -> Option<()> {
            None
        }
        fn poll_timeout(&self) -> Option<Nanos> {
            self.at
        }
    }

    #[tokio::test]
    async fn a_wait_hands_over_everything_that_is_there_then_the_timeout_then_closed() {
        let d = Driver::new();
        let mut m = Counter {
            got: vec![],
            timeouts: 0,
            at: Some(20_000_000),
        };
        let (tx, mut rx) = futures::channel::mpsc::unbounded::<u32>();
        for v in [1, 2, 3] {
            tx.unbounded_send(v).unwrap();
        }
        d.wait(&mut m, &mut rx, |v| (v != 2).then_some(v * 10)).await.unwrap();
        assert_eq!(
            (m.got.clone(), m.timeouts),
            (vec![10, 30], 0),
            "all three in one wait, 2 dropped"
        );
        d.wait(&mut m, &mut rx, Some).await.unwrap();
        assert_eq!(m.timeouts, 1, "nothing more came: the timeout");
        assert!(d.now() >= 20_000_000, "not before its time: {} ns", d.now());
        drop(tx);
        assert_eq!(d.wait(&mut m, &mut rx, Some).await, Err(Closed));
    }
}
