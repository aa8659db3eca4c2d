//! Deterministic simulation of whole runs (`mas dst`): the leader's, the plant's and every
//! follower's protocol machine in one thread over a simulated network, one seeded
//! [`Schedule`] of delays, repairs, duplicates, malformed samples, kills and pauses per run, and
//! the run's invariants checked on each: it ends; under `on_absent = "wait"` the record equals
//! `mas simulate` to the bit; no step is recorded twice with different values; nothing panics.
//! A failing seed prints its schedule and replays bit for bit (`mas dst --seed S`).
//!
//! Layer: dst (imports `protocol`, `sim`, `scenario`, `record`).

pub mod schedule;
mod world;

use crate::protocol::assembly::{Assembler, Part};
use crate::record::RunResult;
use crate::scenario::Scenario;
use mas_msgs::machine::Nanos;
pub use schedule::{Fault, Schedule};
use schedule::{FaultMix, NodeId, Rng};
use world::{Payload, World};

/// What every simulated run of a scenario is held against.
pub struct Reference {
    pub sc: Scenario,
    /// `mas simulate` of the scenario.
    pub result: RunResult,
    /// The run's nodes, in the order schedules pick them.
    pub nodes: Vec<NodeId>,
}

impl Reference {
    pub fn new(sc: Scenario) -> Self {
        let result = crate::sim::run(&sc, &crate::sim::RunOptions::default());
        let mut nodes = vec![NodeId::Leader, NodeId::Plant];
        nodes.extend((0..sc.followers()).map(NodeId::Follower));
        Reference { sc, result, nodes }
    }
}

/// One simulated run: its schedule, what it broke, and how it went.
#[derive(Debug)]
pub struct Outcome {
    pub schedule: Schedule,
    /// The invariants it broke; empty when it passed.
    pub violations: Vec<String>,
    pub sim_s: f64,
    pub events: u64,
    pub restarts: u32,
    /// How many rows were held against `mas simulate` to the bit.
    pub exact_rows: u64,
    /// Under hold or zero: the loop, left open by a fault, diverged and the plant ended the run.
    pub diverged: bool,
    /// When the plant first published the run's last step [simulated s].
    pub last_step_s: Option<f64>,
    /// Samples lost once whose killed writer took the repair with it; its next incarnation
    /// says them again (the follower's and the plant's journals; under wait, the leader's
    /// states before its join).
    pub lost_with_writer: u64,
    /// Of those, the ones the record lacks at the end (under wait there may be none: a
    /// violation; under hold and zero, rows after the first cause are not held to the bit).
    pub lost_unrecorded: u64,
}

/// How long a run may take in simulated time before "it did not end" [ns]: every step's hops
/// at the slowest delay with repairs, every fault's time, and the absent time-out twice.
fn limit(r: &Reference, s: &Schedule) -> Nanos {
    let t = &r.sc.timing;
    let steps = t.steps() + 1;
    let hop = s.delay.1 + s.repair;
    let faults: Nanos = s
        .faults
        .iter()
        .map(|f| match f {
            Fault::Kill { down, .. } => down + s.match_delay.1 + s.repair,
            Fault::Pause { for_ns, .. } => *for_ns,
        })
        .sum();
    steps * 4 * hop + faults + 2 * mas_msgs::machine::nanos(t.absent_timeout()) + 10_000_000_000
}

/// Runs one schedule of `r`'s scenario and checks the invariants.
pub fn run_schedule(r: &Reference, schedule: Schedule) -> Outcome {
    let lim = limit(r, &schedule);
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut w = World::new(&r.sc, &schedule)?;
        w.run(lim);
        Ok::<_, String>((w.ending, w.recorder))
    }));
    let mut violations = Vec::new();
    let (ending, recorder) = match ran {
        Ok(Ok(x)) => x,
        Ok(Err(e)) => {
            violations.push(format!("a node could not start: {e}"));
            return outcome(schedule, violations, Default::default());
        }
        Err(p) => {
            let what = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            violations.push(format!("panicked: {what}"));
            return outcome(schedule, violations, Default::default());
        }
    };
    // under hold and zero a fault can leave the loop open long enough to diverge: the plant
    // ends the run saying where, and every other node's failure follows from that
    let diverged = !r.sc.timing.waits_for_absent() && ending.diverged.is_some() && ending.first_cause.is_some();
    for (id, e) in ending.failed.iter().filter(|_| !diverged) {
        violations.push(format!("{id} failed: {e}"));
    }
    if !ending.unfinished.is_empty() && !diverged {
        let who: Vec<String> = ending.unfinished.iter().map(|n| n.to_string()).collect();
        violations.push(format!(
            "did not end within {:.1} s of simulated time: {} unfinished",
            lim as f64 / 1e9,
            who.join(", ")
        ));
    }
    for (step, topic) in ending.conflicts.iter().take(3) {
        violations.push(format!("step {step} of {topic} recorded twice with different values"));
    }
    let rows = match (&ending.first_cause, r.sc.timing.waits_for_absent()) {
        (Some(c), false) => c.step,
        _ => r.sc.timing.steps() + 1,
    };
    if violations.is_empty() {
        violations.extend(record_violation(
            r,
            &recorder,
            rows,
            ending.first_cause.as_ref(),
            diverged,
        ));
    }
    let lost = ending.lost_with_writer.len() as u64;
    let unrecorded = ending
        .lost_with_writer
        .iter()
        .filter(|&&(p, k)| !recorder.has(p, k))
        .count() as u64;
    let mut o = outcome(schedule, violations, ending);
    o.lost_with_writer = lost;
    o.lost_unrecorded = unrecorded;
    o.exact_rows = if o.violations.is_empty() { rows } else { 0 };
    o.diverged = diverged;
    o
}

fn outcome(schedule: Schedule, violations: Vec<String>, e: world::Ending) -> Outcome {
    Outcome {
        schedule,
        violations,
        sim_s: e.sim_ns as f64 / 1e9,
        events: e.events,
        restarts: e.restarts,
        exact_rows: 0,
        diverged: false,
        last_step_s: e.last_step_at.map(|t| t as f64 / 1e9),
        lost_with_writer: 0,
        lost_unrecorded: 0,
    }
}

/// The record against `mas simulate`. Under `wait`: equal to the bit. Under `hold`/`zero`:
/// every fallback the record shows is one the schedule caused, that is, the rows before the
/// step of its first cause (all rows, when none) are equal to the bit; and every step's
/// measurements are recorded (up to the divergence, when the run `diverged`).
/// `rows`: how many rows are held to the bit (under hold and zero, those before the cause).
/// No cell may be empty: what a killed writer took with it, its restarted node says again.
fn record_violation(
    r: &Reference,
    rec: &Assembler,
    rows: u64,
    cause: Option<&world::Cause>,
    diverged: bool,
) -> Option<String> {
    if r.sc.timing.waits_for_absent() {
        return first_difference(&r.result, rec);
    }
    let why = cause.map_or("the schedule causes no fallback".to_string(), |c| {
        format!("before step {} ({} at {:.6} s)", c.step, c.what, c.at as f64 / 1e9)
    });
    if let Some(d) = first_difference_in(&r.result, rec, rows) {
        return Some(format!("{d}, {why}"));
    }
    if diverged {
        return None;
    }
    let never = (0..=rec.last()).find(|&k| (0..r.sc.followers()).any(|j| !rec.has(Part::Measurement(j), k)));
    never.map(|k| format!("step {k}: a measurement was never recorded"))
}

/// Samples lost with their killed writer, to be said again by its next incarnation: (part,
/// step).
pub type Lost = std::collections::BTreeSet<(Part, u64)>;

/// The first cell where the record differs from `mas simulate` (bit for bit), or a missing row.
pub fn first_difference(reference: &RunResult, rec: &Assembler) -> Option<String> {
    let last = rec.last();
    if reference.row_count() as u64 != last + 1 {
        return Some(format!(
            "the reference has {} rows, the run {}",
            reference.row_count(),
            last + 1
        ));
    }
    first_difference_in(reference, rec, last + 1)
}

/// [`first_difference`] over the first `rows` rows.
fn first_difference_in(reference: &RunResult, rec: &Assembler, rows: u64) -> Option<String> {
    for k in 0..rows.min(rec.last() + 1) {
        if !rec.complete(k) {
            return Some(format!("row {k} incomplete: {:?}", rec.missing().first()));
        }
        let (a, b) = (reference.row(k as usize), rec.row(k));
        if let Some(c) = (0..a.len()).find(|&c| a[c].to_bits() != b[c].to_bits()) {
            return Some(format!(
                "row {k} column {} ({}): simulate {:e}, run {:e}",
                c, reference.columns[c], a[c], b[c]
            ));
        }
    }
    None
}

/// The columns of a row that `part` fills.
fn part_columns(rec: &Assembler, part: Part) -> Vec<usize> {
    use crate::record::Quantity;
    let lay = &rec.layout;
    match part {
        Part::Leader => vec![crate::record::RowLayout::Y0],
        Part::Measurement(j) => lay.cells(Quantity::X, j).collect(),
        Part::ControllerState(j) => [
            Quantity::Z,
            Quantity::Alpha,
            Quantity::Zeta,
            Quantity::ChiHat,
            Quantity::U,
        ]
        .iter()
        .flat_map(|q| lay.cells(*q, j))
        .collect(),
    }
}

/// A sample recorded again: it must equal the first one, cell for cell.
fn check_duplicate(rec: &Assembler, part: Part, step: u64, values: &[f64], conflicts: &mut Vec<(u64, String)>) {
    if !rec.has(part, step) {
        return; // rejected, not a duplicate
    }
    let row = rec.row(step);
    let cells: Vec<f64> = part_columns(rec, part).into_iter().map(|c| row[c]).collect();
    let same = cells.len() == values.len() && cells.iter().zip(values).all(|(a, b)| a.to_bits() == b.to_bits());
    if !same {
        conflicts.push((step, part.topic()));
    }
}

/// A malformed copy of a sample, as a broken or hostile owner's writer would send it.
fn malformed(rng: &mut Rng, p: &Payload, last: u64) -> Payload {
    let bend = |rng: &mut Rng, m: &mut mas_msgs::AgentState| match rng.range(0, 4) {
        0 => m.agent += 7,
        1 => m.x[0] = f64::NAN,
        2 => m.x.push(1.0),
        3 => m.step += 1_000_000,
        _ => m.step = last + 1,
    };
    match p {
        Payload::State(m) => {
            let mut m = m.clone();
            bend(rng, &mut m);
            Payload::State(m)
        }
        Payload::Meas(m) => {
            let mut m = m.clone();
            bend(rng, &mut m);
            Payload::Meas(m)
        }
        Payload::Control(c) => {
            let mut c = c.clone();
            match rng.range(0, 2) {
                0 => c.u = f64::INFINITY,
                1 => c.step += 1_000_000,
                _ => c.step = last + 1,
            }
            Payload::Control(c)
        }
        Payload::Clock(c) => Payload::Clock(mas_msgs::Clock {
            clock: mas_msgs::Time::from_secs_f64_clamped(c.clock.to_secs_f64() + 1e3),
        }),
        Payload::Acked => Payload::Acked,
    }
}

/// What a batch of schedules came to.
#[derive(Debug, Default)]
pub struct Summary {
    pub events: u64,
    pub failed: Vec<Outcome>,
    /// Schedules whose record was held against `mas simulate` in full (under `wait` every one;
    /// under `hold`/`zero` those with no fault that can cost a deadline).
    pub exact: u64,
    /// Rows held against `mas simulate`, over all schedules.
    pub exact_rows: u64,
    /// Schedules ended by the plant's divergence after a fault (hold and zero only).
    pub diverged: u64,
    /// Samples lost with their killed writer, over all schedules.
    pub lost_with_writer: u64,
    /// Of those, the ones not in the record, over all schedules.
    pub lost_unrecorded: u64,
}

/// Runs `count` schedules from `first_seed` on.
pub fn run_many(r: &Reference, mix: FaultMix, first_seed: u64, count: u64) -> Summary {
    let mut sum = Summary::default();
    for seed in first_seed..first_seed + count {
        let o = run_schedule(r, Schedule::draw(seed, mix, &r.nodes, r.sc.timing.steps()));
        sum.events += o.events;
        sum.exact_rows += o.exact_rows;
        sum.exact += u64::from(o.exact_rows == r.sc.timing.steps() + 1);
        sum.diverged += u64::from(o.diverged);
        sum.lost_with_writer += o.lost_with_writer;
        sum.lost_unrecorded += o.lost_unrecorded;
        if !o.violations.is_empty() {
            sum.failed.push(o);
        }
    }
    sum
}
