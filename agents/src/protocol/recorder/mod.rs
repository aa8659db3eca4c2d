//! The recorder's protocol as a sans-IO machine ([`RecorderMachine`]): samples in; out, what
//! goes to the bag, when the CSV advances and when the record closes. The machine keeps no
//! clock: it says how long its driver may wait for the next sample ([`RecorderMachine::wait`])
//! and is told when that wait ran out ([`RecorderEvent::TimedOut`]).
//!
//! Layer: protocol.

use crate::protocol::assembly::{Assembler, Part};
use crate::scenario::Scenario;
use mas_msgs::{AgentState, ControllerState};
use mas_node::timing::TimingSpec;
use std::collections::VecDeque;
use std::time::Duration;

mod tail;
#[cfg(test)]
mod tests;

pub use tail::BagTail;

/// One part of a row, from its owner's writer.
#[derive(Debug, Clone, PartialEq)]
pub enum Sample {
    Leader(AgentState),
    /// Follower j's (0-based) measurement, from the plant.
    Measurement(usize, AgentState),
    /// Follower j's (0-based) controller state.
    ControllerState(usize, ControllerState),
}

impl Sample {
    pub fn part(&self) -> Part {
        match self {
            Sample::Leader(_) => Part::Leader,
            Sample::Measurement(j, _) => Part::Measurement(*j),
            Sample::ControllerState(j, _) => Part::ControllerState(*j),
        }
    }

    pub fn step(&self) -> u64 {
        match self {
            Sample::Leader(m) | Sample::Measurement(_, m) => m.step,
            Sample::ControllerState(_, m) => m.step,
        }
    }
}

/// What arrives at the recorder.
#[derive(Debug, Clone, PartialEq)]
pub enum RecorderEvent {
    Sample(Sample),
    /// A sample of `part`'s topic that could not be decoded.
    Undecodable {
        part: Part,
        why: String,
    },
    /// Nothing arrived within [`RecorderMachine::wait`].
    TimedOut,
    /// Every subscription's stream has ended.
    StreamEnded,
    /// The CSV now holds rows 0..n (the answer to [`RecorderAction::AdvanceCsv`]).
    RowsWritten(u64),
}

/// Why the record closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloseReason {
    /// Every part of every row is in.
    Complete,
    StreamEnded,
    /// Nothing arrived for `waited`.
    TimedOut {
        waited: Duration,
    },
}

impl CloseReason {
    pub fn as_str(&self) -> &'static str {
        match self {
            CloseReason::Complete => "complete",
            CloseReason::StreamEnded => "stream ended",
            CloseReason::TimedOut { .. } => "timed out",
        }
    }
}

/// What the recorder asks its driver for, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum RecorderAction {
    /// An accepted sample: into the bag.
    BagWrite(Sample),
    /// Write the rows that are due (complete, or past the horizon behind `newest`), then tell
    /// [`RecorderEvent::RowsWritten`].
    AdvanceCsv { newest: Option<u64> },
    /// The record is over: write the remaining rows and the summary. Comes once, last.
    Close { reason: CloseReason },
}

/// How long the recorder waits for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Waits {
    /// Before the first sample: discovery is still on.
    pub first: Duration,
    /// Once samples came: simulated time may stand still while a node is away
    /// (`on_absent = "wait"`).
    pub idle: Duration,
    /// Once a measurement of the last step is in: only stragglers can come.
    pub straggle: Duration,
}

impl Waits {
    pub fn new(timing: &TimingSpec) -> Self {
        let straggle = Duration::from_secs_f64((timing.deadline_ms / 1e3 * 10.0).max(5.0));
        Waits {
            first: timing.discovery_timeout() + Duration::from_secs(5),
            idle: timing.silence_limit(straggle),
            straggle,
        }
    }
}

/// The recorder: assembles rows from the samples, says what the bag and the CSV get and when
/// the record closes.
#[derive(Debug)]
pub struct RecorderMachine {
    asm: Assembler,
    waits: Waits,
    /// Samples between two CSV advances: more than this many.
    flush_every: usize,
    /// Rows the CSV holds.
    written: u64,
    resumed_rows: u64,
    /// The newest step of any measurement accepted.
    newest: Option<u64>,
    /// Accepted samples whose row was written already.
    late: u64,
    /// Whether anything arrived (a sample, decodable or not).
    any: bool,
    since_flush: usize,
    out: VecDeque<RecorderAction>,
    closed: Option<CloseReason>,
}

impl RecorderMachine {
    /// `asm` as [`Assembler::new`] made it, or filled by an earlier recorder's rows, of which
    /// the CSV holds `written` (resume).
    pub fn new(sc: &Scenario, asm: Assembler, written: u64) -> Self {
        let mut m = RecorderMachine {
            asm,
            waits: Waits::new(&sc.timing),
            flush_every: 2 * sc.followers(),
            written,
            resumed_rows: written,
            newest: None,
            late: 0,
            any: false,
            since_flush: 0,
            out: VecDeque::new(),
            closed: None,
        };
        if m.asm.all_complete() {
            m.close(CloseReason::Complete);
        }
        m
    }

    /// How long a sample of the last step may still come once a measurement of it is in.
    pub fn straggle(&self) -> Duration {
        self.waits.straggle
    }

    /// How long to wait for the next event at most; then [`RecorderEvent::TimedOut`].
    pub fn wait(&self) -> Duration {
        match (self.any, self.newest) {
            (_, Some(k)) if k >= self.asm.last() => self.waits.straggle,
            (true, _) => self.waits.idle,
            (false, _) => self.waits.first,
        }
    }

    pub fn handle(&mut self, ev: RecorderEvent) {
        if self.closed.is_some() {
            return;
        }
        match ev {
            RecorderEvent::Sample(s) => {
                self.offer(s);
                self.counted();
            }
            RecorderEvent::Undecodable { part, why } => {
                self.any = true;
                self.asm
                    .rejections
                    .reject_other(&part.topic(), &format!("undecodable sample: {why}"));
                self.counted();
            }
            RecorderEvent::TimedOut => self.close(CloseReason::TimedOut { waited: self.wait() }),
            RecorderEvent::StreamEnded => self.close(CloseReason::StreamEnded),
            RecorderEvent::RowsWritten(n) => self.written = n,
        }
    }

    pub fn poll_action(&mut self) -> Option<RecorderAction> {
        self.out.pop_front()
    }

    fn offer(&mut self, s: Sample) {
        self.any = true;
        let step = s.step();
        let accepted = match &s {
            Sample::Leader(m) => self.asm.offer_leader(m),
            Sample::Measurement(j, m) => self.asm.offer_measurement(*j, m),
            Sample::ControllerState(j, m) => self.asm.offer_controller_state(*j, m),
        };
        if !accepted {
            return;
        }
        self.late += u64::from(step < self.written);
        if let Sample::Measurement(..) = s {
            self.newest = self.newest.max(Some(step));
        }
        self.out.push_back(RecorderAction::BagWrite(s));
    }

    /// One more sample in: the CSV advances every `flush_every + 1`; the record closes once
    /// every row is complete.
    fn counted(&mut self) {
        self.since_flush += 1;
        if self.since_flush > self.flush_every {
            self.out.push_back(RecorderAction::AdvanceCsv { newest: self.newest });
            self.since_flush = 0;
        }
        if self.asm.all_complete() {
            self.close(CloseReason::Complete);
        }
    }

    fn close(&mut self, reason: CloseReason) {
        self.out.push_back(RecorderAction::AdvanceCsv { newest: self.newest });
        self.out.push_back(RecorderAction::Close { reason });
        self.closed = Some(reason);
    }

    pub fn assembler(&self) -> &Assembler {
        &self.asm
    }

    /// To count rejections made before the machine saw the samples (the provenance gate's).
    pub fn assembler_mut(&mut self) -> &mut Assembler {
        &mut self.asm
    }

    /// Whether anything arrived yet (before it, discovery is still on).
    pub fn any_arrived(&self) -> bool {
        self.any
    }

    pub fn newest(&self) -> Option<u64> {
        self.newest
    }

    pub fn late(&self) -> u64 {
        self.late
    }

    pub fn closed(&self) -> Option<CloseReason> {
        self.closed
    }

    /// The record's part of summary.json's "distributed" block (the driver adds the bag and
    /// the duplicate node names).
    pub fn distributed(&self) -> serde_json::Map<String, serde_json::Value> {
        use serde_json::json;
        let a = &self.asm;
        let missing = a.missing();
        let mut d = serde_json::Map::new();
        d.insert(
            "missing_samples".into(),
            json!(missing.iter().map(|m| m.count).sum::<u64>()),
        );
        d.insert("missing".into(), json!(missing));
        d.insert("duplicates".into(), json!(a.duplicates));
        d.insert("rejected".into(), json!(a.rejections.counts()));
        d.insert("deadline_misses".into(), json!(a.deadline_misses));
        d.insert("steps_with_dropped_links".into(), json!(a.dropped.len()));
        // samples that came after their row was first written (finish() wrote the file anew)
        d.insert("late_samples".into(), json!(self.late));
        d.insert("resumed_rows".into(), json!(self.resumed_rows));
        d
    }
}
