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
