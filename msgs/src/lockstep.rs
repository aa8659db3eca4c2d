//! Lockstep helper: a bounded buffer of messages keyed by step. Pure, no I/O.
//!
//! A node waiting for step `k` offers every received message; messages for
//! `k` are accepted, those for `k+1 ..= k+lookahead` are buffered as early,
//! anything older than `k` is stale, anything further ahead is rejected, and a
//! second message for a step already offered is a duplicate (even after it
//! was taken). Memory is bounded: at most `lookahead + 1` slots.
//!
//! ```
//! use mas_msgs::lockstep::{Offer, StepBuffer};
//! let mut buf = StepBuffer::new(0, 2);
//! assert_eq!(buf.offer(0, "a"), Offer::Accepted);
//! assert_eq!(buf.offer(2, "c"), Offer::Early);
//! assert_eq!(buf.offer(3, "d"), Offer::TooFarAhead);
//! assert_eq!(buf.take(0), Some("a"));
//! assert_eq!(buf.offer(0, "a again"), Offer::Duplicate);
//! buf.advance_to(1);
//! assert_eq!(buf.offer(0, "late"), Offer::Stale);
//! ```

use std::collections::BTreeMap;

use crate::validate::Problem;

/// How [`StepBuffer::offer`] classified a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Offer {
    /// For the current step; stored, ready to [`StepBuffer::take`].
    Accepted,
    /// For a later step inside the lookahead window; stored.
    Early,
    /// Older than the current step; dropped.
    Stale,
    /// A message for this step was already offered; dropped (the first one
    /// is kept).
    Duplicate,
    /// Beyond the lookahead window; dropped.
    TooFarAhead,
}

impl Offer {
    /// Whether the message was stored.
    pub fn is_stored(self) -> bool {
        matches!(self, Offer::Accepted | Offer::Early)
    }

    /// The matching validation [`Problem`] for a rejected offer of `step`
    /// to `buf`, or `None` if it was stored.
    pub fn problem<T>(self, step: u64, buf: &StepBuffer<T>) -> Option<Problem> {
        match self {
            Offer::Accepted | Offer::Early => None,
            Offer::Stale => Some(Problem::StaleStep {
                step,
                expected: buf.current_step(),
            }),
            Offer::Duplicate => Some(Problem::DuplicateStep { step }),
            Offer::TooFarAhead => Some(Problem::TooFarAhead {
                step,
                expected: buf.current_step(),
                max_ahead: buf.lookahead(),
            }),
        }
    }
}

#[derive(Debug, Clone)]
enum Slot<T> {
    Filled(T),
    Taken,
}

/// Messages keyed by step, for steps `current ..= current + lookahead`.
#[derive(Debug, Clone)]
pub struct StepBuffer<T> {
    current: u64,
    lookahead: u64,
    slots: BTreeMap<u64, Slot<T>>,
}

impl<T> StepBuffer<T> {
    /// A buffer waiting for `start_step`, accepting up to `lookahead` steps
    /// ahead of the current one.
    pub fn new(start_step: u64, lookahead: u64) -> StepBuffer<T> {
        StepBuffer {
            current: start_step,
            lookahead,
            slots: BTreeMap::new(),
        }
    }

    /// The step the buffer is waiting for.
    pub fn current_step(&self) -> u64 {
        self.current
    }

    pub fn lookahead(&self) -> u64 {
        self.lookahead
    }

    /// Last step inside the window (`current + lookahead`, saturating).
    pub fn window_end(&self) -> u64 {
        self.current.saturating_add(self.lookahead)
    }

    /// Classifies `step` without storing anything.
    pub fn classify(&self, step: u64) -> Offer {
        if step < self.current {
            Offer::Stale
        } else if step > self.window_end() {
            Offer::TooFarAhead
        } else if self.slots.contains_key(&step) {
            Offer::Duplicate
        } else if step == self.current {
            Offer::Accepted
        } else {
            Offer::Early
        }
    }

    /// Offers a message for `step`; stores it if it is [`Offer::Accepted`]
    /// or [`Offer::Early`], drops it otherwise.
    pub fn offer(&mut self, step: u64, msg: T) -> Offer {
        let class = self.classify(step);
        if class.is_stored() {
            self.slots.insert(step, Slot::Filled(msg));
        }
        class
    }

    /// Whether a message for `step` is stored and not yet taken.
    pub fn is_ready(&self, step: u64) -> bool {
        matches!(self.slots.get(&step), Some(Slot::Filled(_)))
    }

    /// Borrows the stored message for `step`, if any.
    pub fn peek(&self, step: u64) -> Option<&T> {
        match self.slots.get(&step) {
            Some(Slot::Filled(m)) => Some(m),
            _ => None,
        }
    }

    /// Removes and returns the message for `step`. The step stays marked as
    /// received, so a later copy is still reported as a duplicate.
    pub fn take(&mut self, step: u64) -> Option<T> {
        match self.slots.get_mut(&step) {
            Some(slot @ Slot::Filled(_)) => match std::mem::replace(slot, Slot::Taken) {
                Slot::Filled(m) => Some(m),
                Slot::Taken => None,
            },
            _ => None,
        }
    }

    /// Moves the window so that `step` is the current step, dropping
    /// everything older. Never moves backwards. Returns how many stored
    /// messages were dropped without having been taken.
    pub fn advance_to(&mut self, step: u64) -> usize {
        if step <= self.current {
            return 0;
        }
        self.current = step;
        let keep = self.slots.split_off(&step);
        let dropped = self.slots.values().filter(|s| matches!(s, Slot::Filled(_))).count();
        self.slots = keep;
        dropped
    }

    /// Number of stored (not yet taken) messages.
    pub fn len(&self) -> usize {
        self.slots.values().filter(|s| matches!(s, Slot::Filled(_))).count()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps with a stored message, ascending.
    pub fn ready_steps(&self) -> impl Iterator<Item = u64> + '_ {
        self.slots
            .iter()
            .filter(|(_, s)| matches!(s, Slot::Filled(_)))
            .map(|(k, _)| *k)
    }
}

/// Lockstep liveness of one source (DESIGN §4: never deadlock on a dead process). After
/// `absent_after` deadline misses in a row the source is absent: the receiver stops waiting for
/// it (it still takes what arrives) until any valid message from it arrives again.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Liveness {
    absent_after: u32,
    /// Wait for it even while absent (`timing.on_absent = "wait"`).
    wait: bool,
    in_row: u32,
    absent: bool,
    /// Times the source went absent.
    pub outages: u32,
}

/// What a [`Liveness`] update changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    None,
    WentAbsent,
    CameBack,
}

impl Liveness {
    pub fn new(absent_after: u32) -> Self {
        Liveness {
            absent_after,
            ..Default::default()
        }
    }

    /// A source that is waited for even while absent (its outages are still counted).
    pub fn always_waited(absent_after: u32) -> Self {
        Liveness {
            absent_after,
            wait: true,
            ..Default::default()
        }
    }

    /// Whether a receiver should wait for this source.
    pub fn wait_for(&self) -> bool {
        self.wait || !self.absent
    }

    pub fn is_absent(&self) -> bool {
        self.absent
    }

    /// A valid message from the source arrived.
    pub fn heard(&mut self) -> Change {
        self.in_row = 0;
        if std::mem::replace(&mut self.absent, false) {
            Change::CameBack
        } else {
            Change::None
        }
    }

    /// The source's message for the step did not come by the deadline (or at all, if absent).
    pub fn missed(&mut self) -> Change {
        self.in_row = self.in_row.saturating_add(1);
        if !self.absent && self.absent_after > 0 && self.in_row >= self.absent_after {
            self.absent = true;
            self.outages += 1;
            Change::WentAbsent
        } else {
            Change::None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn liveness_goes_absent_after_misses_in_a_row_and_comes_back() {
        let mut l = Liveness::new(3);
        assert_eq!((l.missed(), l.missed()), (Change::None, Change::None));
        assert_eq!(l.heard(), Change::None, "two misses then a hit: still present");
        assert!(l.wait_for());
        assert_eq!(
            (l.missed(), l.missed(), l.missed()),
            (Change::None, Change::None, Change::WentAbsent)
        );
        assert!(!l.wait_for() && l.is_absent());
        assert_eq!(l.missed(), Change::None, "stays absent");
        assert_eq!(l.heard(), Change::CameBack);
        assert_eq!((l.wait_for(), l.outages), (true, 1));
        let mut never = Liveness::new(0);
        for _ in 0..100 {
            assert_eq!(never.missed(), Change::None);
        }
        assert!(never.wait_for(), "absent_after = 0: always wait");
        let mut w = Liveness::always_waited(2);
        assert_eq!((w.missed(), w.missed()), (Change::None, Change::WentAbsent));
        assert!(
            w.is_absent() && w.wait_for(),
            "on_absent = wait: absent, still waited for"
        );
        assert_eq!((w.heard(), w.outages), (Change::CameBack, 1));
    }

    #[test]
    fn classification() {
        let mut b = StepBuffer::new(5, 3);
        assert_eq!(b.offer(5, 'a'), Offer::Accepted);
        assert_eq!(b.offer(6, 'b'), Offer::Early);
        assert_eq!(b.offer(8, 'c'), Offer::Early);
        assert_eq!(b.offer(9, 'x'), Offer::TooFarAhead);
        assert_eq!(b.offer(4, 'x'), Offer::Stale);
        assert_eq!(b.offer(0, 'x'), Offer::Stale);
        assert_eq!(b.offer(6, 'x'), Offer::Duplicate);
        assert_eq!(b.offer(5, 'x'), Offer::Duplicate);
        assert_eq!(b.len(), 3);
        assert_eq!(b.ready_steps().collect::<Vec<_>>(), vec![5, 6, 8]);
        // The first copy is kept.
        assert_eq!(b.peek(6), Some(&'b'));
    }

    #[test]
    fn take_and_duplicates_after_take() {
        let mut b = StepBuffer::new(0, 1);
        assert_eq!(b.take(0), None);
        assert_eq!(b.offer(0, 10), Offer::Accepted);
        assert!(b.is_ready(0));
        assert_eq!(b.take(0), Some(10));
        assert_eq!(b.take(0), None);
        assert!(!b.is_ready(0));
        assert_eq!(b.offer(0, 11), Offer::Duplicate);
        assert!(b.is_empty());
        // Taking outside the window gives nothing.
        assert_eq!(b.take(100), None);
    }

    #[test]
    fn advance_drops_older_and_moves_window() {
        let mut b = StepBuffer::new(0, 2);
        b.offer(0, "s0");
        b.offer(1, "s1");
        b.offer(2, "s2");
        assert_eq!(b.take(0), Some("s0"));
        // Moving to 2 drops s1 (never taken); s0 was taken, not counted.
        assert_eq!(b.advance_to(2), 1);
        assert_eq!(b.current_step(), 2);
        assert_eq!(b.window_end(), 4);
        assert_eq!(b.offer(1, "late"), Offer::Stale);
        assert_eq!(b.offer(2, "dup"), Offer::Duplicate);
        assert_eq!(b.offer(4, "s4"), Offer::Early);
        assert_eq!(b.offer(5, "s5"), Offer::TooFarAhead);
        // Never moves backwards.
        assert_eq!(b.advance_to(1), 0);
        assert_eq!(b.current_step(), 2);
        assert_eq!(b.take(2), Some("s2"));
        assert_eq!(b.advance_to(3), 0);
        // s4 was early, now accepted-in-window and still there.
        assert_eq!(b.take(4), Some("s4"));
    }

    #[test]
    fn memory_is_bounded() {
        let lookahead = 4;
        let mut b = StepBuffer::new(0, lookahead);
        for round in 0..1000u64 {
            for s in round..round + 50 {
                b.offer(s, s);
            }
            assert!(b.slots.len() as u64 <= lookahead + 1);
            assert_eq!(b.take(round), Some(round));
            b.advance_to(round + 1);
        }
    }

    #[test]
    fn zero_lookahead_and_saturation() {
        let mut b = StepBuffer::new(u64::MAX - 1, 10);
        assert_eq!(b.window_end(), u64::MAX);
        assert_eq!(b.offer(u64::MAX, 1), Offer::Early);
        let mut b = StepBuffer::new(3, 0);
        assert_eq!(b.offer(4, 1), Offer::TooFarAhead);
        assert_eq!(b.offer(3, 1), Offer::Accepted);
    }

    #[test]
    fn problems_for_rejections() {
        let b: StepBuffer<()> = StepBuffer::new(6, 4);
        assert_eq!(
            b.classify(20).problem(20, &b),
            Some(Problem::TooFarAhead {
                step: 20,
                expected: 6,
                max_ahead: 4
            })
        );
        assert_eq!(
            b.classify(2).problem(2, &b),
            Some(Problem::StaleStep { step: 2, expected: 6 })
        );
        assert_eq!(b.classify(7).problem(7, &b), None);
    }
}
