//! Validation of received messages: pure functions, no I/O, no panics.
//!
//! Each check returns a [`ValidationError`]: which message, from which agent,
//! and a typed [`Problem`]. Its `Display` reads like
//! `AgentState from agent 3: x[1] is NaN, expected a finite number`.
//!
//! Content checks ([`validate_agent_state`], [`validate_control`],
//! [`validate_controller_state`]) look at one message; steps are classified
//! against the receiver's lockstep position by [`crate::lockstep::StepBuffer`],
//! whose problems read the same way.

use std::collections::BTreeMap;
use std::fmt;
use std::time::{Duration, Instant};

use crate::msg::{AgentState, Control, ControllerState, Time, NANOS_PER_SEC};

/// Default bound on `|value|` of every float field.
pub const DEFAULT_MAX_ABS: f64 = 1e6;

/// Which message a problem was found in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MsgKind {
    AgentState,
    Control,
    ControllerState,
    Clock,
}

impl fmt::Display for MsgKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MsgKind::AgentState => "AgentState",
            MsgKind::Control => "Control",
            MsgKind::ControllerState => "ControllerState",
            MsgKind::Clock => "Clock",
        })
    }
}

/// A field name, possibly with an index: `u`, `x[1]`, `chi_hat[0]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Field {
    pub name: &'static str,
    pub index: Option<usize>,
}

impl Field {
    pub const fn scalar(name: &'static str) -> Field {
        Field { name, index: None }
    }
    pub const fn element(name: &'static str, index: usize) -> Field {
        Field {
            name,
            index: Some(index),
        }
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.index {
            Some(i) => write!(f, "{}[{}]", self.name, i),
            None => f.write_str(self.name),
        }
    }
}

/// What is wrong with a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// A float field is NaN or ±inf.
    NonFinite { field: Field, value: f64 },
    /// `|value|` exceeds the configured bound.
    OutOfBounds { field: Field, value: f64, max_abs: f64 },
    /// A vector field has the wrong number of elements.
    WrongLength {
        field: &'static str,
        len: usize,
        expected: usize,
    },
    /// The message names a different agent than the topic it came on.
    UnexpectedAgent { expected: u32 },
    /// `stamp.nanosec` is not below 10^9.
    BadStamp { nanosec: u32 },
    /// The step is older than the one the receiver is waiting for.
    StaleStep { step: u64, expected: u64 },
    /// The step was already received.
    DuplicateStep { step: u64 },
    /// The step is beyond the lookahead window.
    TooFarAhead { step: u64, expected: u64, max_ahead: u64 },
    /// The step is after the run's last step.
    BeyondLastStep { step: u64, last: u64 },
}

fn describe_non_finite(v: f64) -> &'static str {
    if v.is_nan() {
        "NaN"
    } else if v > 0.0 {
        "+inf"
    } else {
        "-inf"
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Problem::NonFinite { field, value } => write!(
                f,
                "{field} is {}, expected a finite number",
                describe_non_finite(*value)
            ),
            Problem::OutOfBounds {
                field,
                value,
                max_abs,
            } => write!(
                f,
                "{field} = {value:e} is out of bounds, expected |{field}| <= {max_abs:e}"
            ),
            Problem::WrongLength {
                field,
                len,
                expected,
            } => write!(
                f,
                "{field} has {len} elements, expected {expected}"
            ),
            Problem::UnexpectedAgent { expected } => {
                write!(f, "unexpected agent id, expected agent {expected}")
            }
            Problem::BadStamp { nanosec } => write!(
                f,
                "stamp.nanosec is {nanosec}, expected less than {NANOS_PER_SEC}"
            ),
            Problem::StaleStep { step, expected } => write!(
                f,
                "step {step} is stale, expected step {expected} or later"
            ),
            Problem::DuplicateStep { step } => write!(
                f,
                "step {step} is a duplicate, expected each step only once"
            ),
            Problem::TooFarAhead {
                step,
                expected,
                max_ahead,
            } => write!(
                f,
                "step {step} is too far ahead, expected at most step {} (current step {expected} + lookahead {max_ahead})",
                expected.saturating_add(*max_ahead)
            ),
            Problem::BeyondLastStep { step, last } => write!(
                f,
                "step {step} is beyond the run's last step {last}"
            ),
        }
    }
}

/// A rejected message: which kind, which agent it claims to be from, why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{msg} from agent {agent}: {problem}")]
pub struct ValidationError {
    pub msg: MsgKind,
    /// The `agent` field of the rejected message.
    pub agent: u32,
    pub problem: Problem,
}

/// What a receiver expects of a message's content.
#[derive(Debug, Clone, PartialEq)]
pub struct Expect {
    /// Required `agent` field; `None` accepts any id.
    pub agent: Option<u32>,
    /// Required length of the main vector (`AgentState::x`); `None` accepts
    /// any length.
    pub dim: Option<usize>,
    /// Bound on `|value|` of every float field.
    pub max_abs: f64,
    /// The run's last step; `u64::MAX` accepts any step.
    pub last_step: u64,
}

impl Default for Expect {
    fn default() -> Self {
        Expect {
            agent: None,
            dim: None,
            max_abs: DEFAULT_MAX_ABS,
            last_step: u64::MAX,
        }
    }
}

impl Expect {
    pub fn new() -> Expect {
        Expect::default()
    }
    pub fn agent(mut self, agent: u32) -> Expect {
        self.agent = Some(agent);
        self
    }
    pub fn dim(mut self, dim: usize) -> Expect {
        self.dim = Some(dim);
        self
    }
    pub fn max_abs(mut self, max_abs: f64) -> Expect {
        self.max_abs = max_abs;
        self
    }
    pub fn last_step(mut self, last: u64) -> Expect {
        self.last_step = last;
        self
    }
}

/// Expected vector lengths of a [`ControllerState`]; `None` = any length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControllerDims {
    pub z: Option<usize>,
    pub alpha: Option<usize>,
    pub zeta: Option<usize>,
    pub chi_hat: Option<usize>,
}

/// Checks one float: finite, and `|v| <= max_abs`.
pub fn check_value(field: Field, value: f64, max_abs: f64) -> Result<(), Problem> {
    if !value.is_finite() {
        return Err(Problem::NonFinite { field, value });
    }
    // A NaN bound (misconfiguration) rejects nothing rather than everything.
    if value.abs() > max_abs {
        return Err(Problem::OutOfBounds { field, value, max_abs });
    }
    Ok(())
}

/// Checks every element of a float vector; reports the first bad one.
pub fn check_values(name: &'static str, values: &[f64], max_abs: f64) -> Result<(), Problem> {
    values
        .iter()
        .enumerate()
        .try_for_each(|(i, &v)| check_value(Field::element(name, i), v, max_abs))
}

fn check_len(field: &'static str, len: usize, expected: Option<usize>) -> Result<(), Problem> {
    match expected {
        Some(expected) if expected != len => Err(Problem::WrongLength { field, len, expected }),
        _ => Ok(()),
    }
}

fn check_agent(agent: u32, expected: Option<u32>) -> Result<(), Problem> {
    match expected {
        Some(expected) if expected != agent => Err(Problem::UnexpectedAgent { expected }),
        _ => Ok(()),
    }
}

fn check_stamp(stamp: &Time) -> Result<(), Problem> {
    if stamp.is_normalized() {
        Ok(())
    } else {
        Err(Problem::BadStamp { nanosec: stamp.nanosec })
    }
}

fn check_in_run(step: u64, last: u64) -> Result<(), Problem> {
    if step > last {
        Err(Problem::BeyondLastStep { step, last })
    } else {
        Ok(())
    }
}

fn wrap(msg: MsgKind, agent: u32, r: Result<(), Problem>) -> Result<(), ValidationError> {
    r.map_err(|problem| ValidationError { msg, agent, problem })
}

/// Checks the step is in the run, agent id, stamp, `x` length, and that `x` is finite and
/// bounded.
pub fn validate_agent_state(m: &AgentState, expect: &Expect) -> Result<(), ValidationError> {
    wrap(MsgKind::AgentState, m.agent, {
        check_in_run(m.step, expect.last_step)
            .and_then(|_| check_agent(m.agent, expect.agent))
            .and_then(|_| check_stamp(&m.stamp))
            .and_then(|_| check_len("x", m.x.len(), expect.dim))
            .and_then(|_| check_values("x", &m.x, expect.max_abs))
    })
}

/// Checks the step is in the run, agent id, stamp, and that `u` is finite and bounded
/// (`expect.dim` is not used).
pub fn validate_control(m: &Control, expect: &Expect) -> Result<(), ValidationError> {
    wrap(MsgKind::Control, m.agent, {
        check_in_run(m.step, expect.last_step)
            .and_then(|_| check_agent(m.agent, expect.agent))
            .and_then(|_| check_stamp(&m.stamp))
            .and_then(|_| check_value(Field::scalar("u"), m.u, expect.max_abs))
    })
}

/// Checks the step is in the run, agent id, stamp, vector lengths (`dims`), and that every
/// float is finite and bounded. `expect.dim` is not used (see `dims`).
pub fn validate_controller_state(
    m: &ControllerState,
    expect: &Expect,
    dims: &ControllerDims,
) -> Result<(), ValidationError> {
    let max = expect.max_abs;
    wrap(MsgKind::ControllerState, m.agent, {
        check_in_run(m.step, expect.last_step)
            .and_then(|_| check_agent(m.agent, expect.agent))
            .and_then(|_| check_stamp(&m.stamp))
            .and_then(|_| check_len("z", m.z.len(), dims.z))
            .and_then(|_| check_len("alpha", m.alpha.len(), dims.alpha))
            .and_then(|_| check_len("zeta", m.zeta.len(), dims.zeta))
            .and_then(|_| check_len("chi_hat", m.chi_hat.len(), dims.chi_hat))
            .and_then(|_| check_values("z", &m.z, max))
            .and_then(|_| check_values("alpha", &m.alpha, max))
            .and_then(|_| check_values("zeta", &m.zeta, max))
            .and_then(|_| check_values("chi_hat", &m.chi_hat, max))
            .and_then(|_| check_value(Field::scalar("u"), m.u, max))
    })
}

/// Counts rejected messages by reason and logs them, at most once per second per reason.
#[derive(Debug, Default)]
pub struct Rejections {
    counts: BTreeMap<String, u64>,
    last_log: BTreeMap<String, Instant>,
}

impl Rejections {
    pub fn reject(&mut self, topic: &str, e: &ValidationError) {
        self.count(format!("{topic}: {}", reason_kind(e)), topic, e);
    }

    pub fn reject_other(&mut self, topic: &str, reason: &str) {
        self.count(format!("{topic}: {reason}"), topic, &reason);
    }

    /// Counts one rejection under `key`; logs `why` at most once a second per key.
    fn count(&mut self, key: String, topic: &str, why: &dyn fmt::Display) {
        let n = self.counts.entry(key.clone()).or_insert(0);
        *n += 1;
        let n = *n;
        let now = Instant::now();
        if self
            .last_log
            .get(&key)
            .is_none_or(|t| now.duration_since(*t) >= Duration::from_secs(1))
        {
            tracing::warn!(topic, count = n, "rejected: {why}");
            self.last_log.insert(key, now);
        }
    }

    /// Adds `other`'s counts to ours.
    pub fn absorb(&mut self, other: &Rejections) {
        for (k, n) in &other.counts {
            *self.counts.entry(k.clone()).or_insert(0) += n;
        }
    }

    /// The rejections whose reason contains `needle`.
    pub fn matching(&self, needle: &str) -> u64 {
        self.counts
            .iter()
            .filter(|(k, _)| k.contains(needle))
            .map(|(_, n)| n)
            .sum()
    }

    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }
}

fn reason_kind(e: &ValidationError) -> &'static str {
    use Problem::*;
    match e.problem {
        NonFinite { .. } => "non-finite value",
        OutOfBounds { .. } => "value out of bounds",
        WrongLength { .. } => "wrong length",
        UnexpectedAgent { .. } => "unexpected agent id",
        BadStamp { .. } => "bad stamp",
        StaleStep { .. } => "stale step",
        DuplicateStep { .. } => "duplicate step",
        TooFarAhead { .. } => "step too far ahead",
        BeyondLastStep { .. } => "step beyond the run's last step",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(agent: u32, x: Vec<f64>) -> AgentState {
        AgentState {
            stamp: Time::new(1, 0),
            step: 5,
            agent,
            x,
        }
    }

    #[test]
    fn nan_message_text() {
        let e = validate_agent_state(&state(3, vec![0.0, f64::NAN]), &Expect::new().agent(3)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "AgentState from agent 3: x[1] is NaN, expected a finite number"
        );
        assert!(matches!(
            e.problem,
            Problem::NonFinite { ref field, value } if *field == Field::element("x", 1) && value.is_nan()
        ));
    }

    #[test]
    fn infinities_and_bounds() {
        let e = validate_agent_state(&state(1, vec![f64::NEG_INFINITY]), &Expect::new()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "AgentState from agent 1: x[0] is -inf, expected a finite number"
        );
        let e = validate_control(
            &Control {
                stamp: Time::ZERO,
                step: 0,
                agent: 2,
                u: f64::INFINITY,
            },
            &Expect::new(),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "Control from agent 2: u is +inf, expected a finite number"
        );

        let e = validate_agent_state(&state(1, vec![1.0, -2e6]), &Expect::new()).unwrap_err();
        assert!(matches!(
            e.problem,
            Problem::OutOfBounds { ref field, value, max_abs }
                if *field == Field::element("x", 1) && value == -2e6 && max_abs == 1e6
        ));
        assert_eq!(
            e.to_string(),
            "AgentState from agent 1: x[1] = -2e6 is out of bounds, expected |x[1]| <= 1e6"
        );
        // Configurable bound.
        assert!(validate_agent_state(&state(1, vec![5.0]), &Expect::new().max_abs(4.0)).is_err());
        assert!(validate_agent_state(&state(1, vec![4.0]), &Expect::new().max_abs(4.0)).is_ok());
    }

    #[test]
    fn length_agent_and_stamp() {
        let e = validate_agent_state(&state(1, vec![1.0]), &Expect::new().dim(2)).unwrap_err();
        assert_eq!(
            e.problem,
            Problem::WrongLength {
                field: "x",
                len: 1,
                expected: 2
            }
        );
        assert_eq!(e.to_string(), "AgentState from agent 1: x has 1 elements, expected 2");

        let e = validate_agent_state(&state(4, vec![1.0]), &Expect::new().agent(3)).unwrap_err();
        assert_eq!(e.agent, 4);
        assert_eq!(e.problem, Problem::UnexpectedAgent { expected: 3 });
        assert_eq!(
            e.to_string(),
            "AgentState from agent 4: unexpected agent id, expected agent 3"
        );

        let mut m = state(1, vec![]);
        m.stamp.nanosec = 1_000_000_000;
        let e = validate_agent_state(&m, &Expect::new()).unwrap_err();
        assert_eq!(e.problem, Problem::BadStamp { nanosec: 1_000_000_000 });

        assert!(validate_agent_state(&state(0, vec![1.0, 2.0]), &Expect::new().agent(0).dim(2)).is_ok());
    }

    #[test]
    fn controller_state_checks() {
        let ok = ControllerState {
            stamp: Time::new(0, 1),
            step: 1,
            agent: 2,
            z: vec![1.0, 2.0],
            alpha: vec![0.5],
            zeta: vec![],
            chi_hat: vec![3.0, 4.0],
            u: 0.1,
            active_links: vec![0, 1],
            dropped_links: vec![3],
            deadline_misses: 0,
        };
        let dims = ControllerDims {
            z: Some(2),
            chi_hat: Some(2),
            ..Default::default()
        };
        assert!(validate_controller_state(&ok, &Expect::new().agent(2), &dims).is_ok());

        let mut bad = ok.clone();
        bad.chi_hat[1] = f64::NAN;
        let e = validate_controller_state(&bad, &Expect::new(), &dims).unwrap_err();
        assert_eq!(
            e.to_string(),
            "ControllerState from agent 2: chi_hat[1] is NaN, expected a finite number"
        );

        let mut bad = ok.clone();
        bad.z.push(0.0);
        let e = validate_controller_state(&bad, &Expect::new(), &dims).unwrap_err();
        assert_eq!(
            e.problem,
            Problem::WrongLength {
                field: "z",
                len: 3,
                expected: 2
            }
        );

        let mut bad = ok;
        bad.u = 1e9;
        let e = validate_controller_state(&bad, &Expect::new(), &dims).unwrap_err();
        assert!(matches!(e.problem, Problem::OutOfBounds { .. }));
    }

    #[test]
    fn step_problems_read_as_sentences() {
        let e = wrap(
            MsgKind::AgentState,
            0,
            Err(Problem::TooFarAhead {
                step: 20,
                expected: 6,
                max_ahead: 4,
            }),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "AgentState from agent 0: step 20 is too far ahead, expected at most step 10 (current step 6 + lookahead 4)"
        );
        let e = wrap(MsgKind::Control, 2, Err(Problem::StaleStep { step: 3, expected: 6 })).unwrap_err();
        assert_eq!(
            e.to_string(),
            "Control from agent 2: step 3 is stale, expected step 6 or later"
        );
        let e = wrap(MsgKind::Control, 2, Err(Problem::DuplicateStep { step: 5 })).unwrap_err();
        assert_eq!(
            e.to_string(),
            "Control from agent 2: step 5 is a duplicate, expected each step only once"
        );
    }
}
