//! The shape of every node's protocol: a sans-IO state machine (as quinn-proto is for QUIC).
//! Events in, actions out, time an argument: nothing in a machine touches tokio, DDS, files or
//! the wall clock. Two callers drive the same machines: the DDS driver of each node
//! (`mas_node::drive`) and the deterministic simulation (`mas dst`).
//!
//! ```
//! use mas_msgs::machine::{Machine, Nanos};
//! /// Says "tick" every 10 ns until 30 ns.
//! struct Ticker { next: Nanos, out: Vec<&'static str> }
//! impl Machine for Ticker {
//!     type Event = ();
//!     type Action = &'static str;
//!     fn handle(&mut self, _now: Nanos, _ev: ()) {}
//!     fn handle_timeout(&mut self, _now: Nanos) {}
//!     fn poll_action(&mut self, now: Nanos) -> Option<&'static str> {
//!         if now >= self.next && self.next <= 30 { self.next += 10; self.out.push("tick"); }
//!         self.out.pop()
//!     }
//!     fn poll_timeout(&self) -> Option<Nanos> { (self.next <= 30).then_some(self.next) }
//! }
//! let mut t = Ticker { next: 10, out: vec![] };
//! assert_eq!(t.poll_action(5), None);
//! assert_eq!(t.poll_timeout(), Some(10));
//! assert_eq!(t.poll_action(10), Some("tick"));
//! ```

/// A point on the driver's monotonic clock, in nanoseconds from an origin the driver chooses.
pub type Nanos = u64;

/// Nanoseconds of a [`std::time::Duration`], saturating.
pub fn nanos(d: std::time::Duration) -> Nanos {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// A node's protocol: the driver hands it events, then takes its actions until there are none,
/// and calls [`Machine::handle_timeout`] once [`Machine::poll_timeout`] has come.
pub trait Machine {
    /// What arrives: samples with their writer's node and step, timers, parameter changes.
    type Event;
    /// What the machine asks for: publish, checkpoint, subscribe, finish, fail.
    type Action;

    /// Files one event at `now`. Work that follows from it happens in [`Machine::poll_action`].
    fn handle(&mut self, now: Nanos, ev: Self::Event);

    /// The time asked for by [`Machine::poll_timeout`] has come (or passed).
    fn handle_timeout(&mut self, now: Nanos);

    /// Runs the protocol at `now` as far as it goes without waiting, and hands out the next
    /// action, in the order they must be carried out.
    fn poll_action(&mut self, now: Nanos) -> Option<Self::Action>;

    /// When the machine wants to be woken if nothing arrives before.
    fn poll_timeout(&self) -> Option<Nanos>;
}
