//! The `[timing]` table every node reads from the scenario: step, horizon, lockstep or real
//! time, deadlines and QoS. One definition, shared by the leader (which cannot depend on the
//! controller crate) and the agents.

use mas_msgs::qos::QosKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Duration;

/// How the distributed system advances (DESIGN §2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The plant is the clock master; every message carries its step; deterministic.
    #[default]
    Lockstep,
    /// The plant integrates at wall-clock rate 1/dt with zero-order hold of the latest u_j.
    Realtime,
}

/// Lockstep: what a receiver does while a source it waits for is late or absent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OnAbsent {
    /// Keep waiting: simulated time stops until the source is back (its outage becomes a pause
    /// and the run stays the in-process computation); misses are still counted per deadline.
    /// The run ends with an error after `timing.absent_timeout_s` without it.
    #[default]
    Wait,
    /// After `timing.absent_after` misses, go on without it: the plant keeps the follower's
    /// last control, followers use their link policy.
    Hold,
    /// As `hold`, but the plant applies u_j = 0 to an absent follower (actuator released).
    Zero,
}

impl OnAbsent {
    pub fn as_str(self) -> &'static str {
        match self {
            OnAbsent::Wait => "wait",
            OnAbsent::Hold => "hold",
            OnAbsent::Zero => "zero",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingSpec {
    /// Step [s].
    pub dt: f64,
    /// Horizon [s]: steps k = 0..=round(t_end/dt).
    pub t_end: f64,
    #[serde(default)]
    pub mode: Mode,
    /// Lockstep: how long a node waits for a step's message before it falls back [ms].
    #[serde(default = "default_deadline_ms")]
    pub deadline_ms: f64,
    /// How long a node waits for its peers at start-up [s].
    #[serde(default = "default_discovery_s")]
    pub discovery_timeout_s: f64,
    /// Reliability of the state/control topics; default reliable in lockstep, best effort in
    /// real time.
    #[serde(default)]
    pub qos: Option<QosKind>,
    /// Keep-last depth of those topics.
    #[serde(default = "default_depth")]
    pub depth: usize,
    /// `/clock` is published every this many seconds of sim time (lockstep) [s].
    #[serde(default = "default_clock_period")]
    pub clock_period_s: f64,
    /// Lockstep: after this many deadline misses in a row a source is absent and nobody waits
    /// for it until it sends again (a dead or paused process costs this many deadlines, not
    /// one per step); 0 = always wait.
    #[serde(default = "default_absent_after")]
    pub absent_after: u32,
    /// Lockstep: wait for an absent source, or go on without it (see [`OnAbsent`]).
    #[serde(default)]
    pub on_absent: OnAbsent,
    /// Lockstep with `on_absent = "wait"`: how long a node waits for one missing message (of a
    /// source that is dead, stopped or cut off) before the run ends with an error naming it [s].
    #[serde(default = "default_absent_timeout")]
    pub absent_timeout_s: f64,
    /// Before its first sample, each node that writes waits at most this long until its writers
    /// have matched every subscription of the ROS 2 participants that exist already (an
    /// observer started before the run gets step 0; [`crate::observers`]); then it starts anyway
    /// and says what was missing [s]. 0 = no wait.
    #[serde(default = "default_observer_wait")]
    pub observer_wait_s: f64,
    /// Subscriptions from outside the run that a topic's writer waits for before its first
    /// sample, e.g. `{ "/follower_1/state" = 1 }`: an observer that starts after the run gets
    /// step 0 too. Without them within `discovery_timeout_s` the node exits, naming the topic.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub wait_for_subscribers: BTreeMap<String, u32>,
}

fn default_deadline_ms() -> f64 {
    500.0
}
fn default_discovery_s() -> f64 {
    30.0
}
fn default_depth() -> usize {
    1000
}
fn default_clock_period() -> f64 {
    0.01
}
fn default_absent_after() -> u32 {
    3
}
fn default_absent_timeout() -> f64 {
    120.0
}
fn default_observer_wait() -> f64 {
    2.0
}

/// Most steps one run may take.
pub const MAX_STEPS: u64 = 2_000_000_000;

/// A timing value that breaks a rule: (`timing.<field>`, what was expected).
pub type TimingError = (String, String);

impl TimingSpec {
    /// Checks every value; errors name `timing.<field>`.
    pub fn validate(&self) -> Result<(), TimingError> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    format!("timing.{name}"),
                    format!("must be a finite number > 0, got {v}"),
                ))
            }
        };
        positive("dt", self.dt)?;
        positive("t_end", self.t_end)?;
        positive("deadline_ms", self.deadline_ms)?;
        positive("discovery_timeout_s", self.discovery_timeout_s)?;
        positive("clock_period_s", self.clock_period_s)?;
        positive("absent_timeout_s", self.absent_timeout_s)?;
        if self.dt > self.t_end {
            return Err((
                "timing.dt".into(),
                format!("must not exceed timing.t_end = {}, got {}", self.t_end, self.dt),
            ));
        }
        let steps = (self.t_end / self.dt).round();
        if steps > MAX_STEPS as f64 {
            return Err((
                "timing.dt".into(),
                format!("t_end/dt = {steps} steps exceeds the limit of {MAX_STEPS}"),
            ));
        }
        if !(self.observer_wait_s.is_finite() && self.observer_wait_s >= 0.0) {
            return Err((
                "timing.observer_wait_s".into(),
                format!("must be a finite number >= 0, got {}", self.observer_wait_s),
            ));
        }
        for (topic, &count) in &self.wait_for_subscribers {
            let field = format!("timing.wait_for_subscribers.\"{topic}\"");
            if mas_msgs::topics::TopicId::parse(topic).is_none() {
                return Err((
                    field,
                    "is not a topic of the run: expected /leader/state, /clock or /follower_J/state, \
                     /follower_J/measurement, /follower_J/control, /follower_J/controller_state"
                        .into(),
                ));
            }
            if count == 0 {
                return Err((field, "must be a count >= 1, got 0".into()));
            }
        }
        if !(1..=100_000).contains(&self.depth) {
            return Err((
                "timing.depth".into(),
                format!("must be in 1..=100000, got {}", self.depth),
            ));
        }
        Ok(())
    }

    /// K: the last step index (rows k = 0..=K).
    pub fn steps(&self) -> u64 {
        (self.t_end / self.dt).round() as u64
    }

    /// t_k = k dt, the one formula every node uses.
    #[inline]
    pub fn t(&self, k: u64) -> f64 {
        k as f64 * self.dt
    }

    pub fn deadline(&self) -> Duration {
        Duration::from_secs_f64(self.deadline_ms / 1e3)
    }

    /// Lockstep: whether receivers wait for absent sources (`on_absent = "wait"`).
    pub fn waits_for_absent(&self) -> bool {
        self.mode == Mode::Lockstep && self.on_absent == OnAbsent::Wait
    }

    pub fn absent_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.absent_timeout_s)
    }

    /// How long a node may hear nothing of the run before it concludes the run is gone:
    /// `usual`, or, when lockstep waits for absent sources (simulated time stands still while
    /// one is away, and a restarted plant needs its discovery time), the absent time-out plus
    /// the discovery time-out plus 10 s, whichever is longer.
    pub fn silence_limit(&self, usual: Duration) -> Duration {
        if self.waits_for_absent() {
            usual.max(self.absent_timeout() + self.discovery_timeout() + Duration::from_secs(10))
        } else {
            usual
        }
    }

    pub fn discovery_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.discovery_timeout_s)
    }

    pub fn observer_wait(&self) -> Duration {
        Duration::from_secs_f64(self.observer_wait_s)
    }

    /// Subscriptions from outside the run `topic`'s writer waits for.
    pub fn wait_for(&self, topic: &str) -> u32 {
        self.wait_for_subscribers.get(topic).copied().unwrap_or(0)
    }

    /// Reliability in force for state, measurement and control topics.
    pub fn qos_kind(&self) -> QosKind {
        self.qos.unwrap_or(match self.mode {
            Mode::Lockstep => QosKind::Reliable,
            Mode::Realtime => QosKind::BestEffort,
        })
    }

    /// `/clock` every this many steps in lockstep (at least 1).
    pub fn clock_every(&self) -> u64 {
        ((self.clock_period_s / self.dt).round() as u64).max(1)
    }

    /// Lockstep: how many steps the leader publishes ahead of the plant's `/clock` (two clock
    /// periods and slack); real time: none.
    pub fn leader_window(&self) -> u64 {
        match self.mode {
            Mode::Lockstep => 2 * self.clock_every() + 2,
            Mode::Realtime => 0,
        }
    }

    /// The nearest step to sim time `t` (for nodes that follow `/clock`).
    pub fn step_at(&self, t: f64) -> u64 {
        if t.is_finite() && t > 0.0 {
            (t / self.dt).round() as u64
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> TimingSpec {
        toml_like(1e-3, 10.0)
    }

    fn toml_like(dt: f64, t_end: f64) -> TimingSpec {
        TimingSpec {
            dt,
            t_end,
            mode: Mode::Lockstep,
            deadline_ms: 500.0,
            discovery_timeout_s: 30.0,
            qos: None,
            depth: 1000,
            clock_period_s: 0.01,
            absent_after: 3,
            on_absent: OnAbsent::Wait,
            absent_timeout_s: 120.0,
            observer_wait_s: 2.0,
            wait_for_subscribers: BTreeMap::new(),
        }
    }

    #[test]
    fn steps_and_times() {
        let s = spec();
        assert_eq!(s.steps(), 10_000);
        assert_eq!(s.t(239), 239.0 * 1e-3);
        assert_eq!(s.clock_every(), 10);
        assert_eq!(s.step_at(0.0105), 11);
        assert_eq!(s.qos_kind(), QosKind::Reliable);
        assert_eq!(
            TimingSpec {
                mode: Mode::Realtime,
                ..spec()
            }
            .qos_kind(),
            QosKind::BestEffort
        );
    }

    #[test]
    fn errors_name_the_field() {
        assert_eq!(
            toml_like(0.0, 1.0).validate().unwrap_err(),
            (
                "timing.dt".to_string(),
                "must be a finite number > 0, got 0".to_string()
            )
        );
        assert_eq!(
            toml_like(2.0, 1.0).validate().unwrap_err().1,
            "must not exceed timing.t_end = 1, got 2"
        );
        assert_eq!(
            TimingSpec { depth: 0, ..spec() }.validate().unwrap_err().0,
            "timing.depth"
        );
        assert_eq!(
            TimingSpec {
                deadline_ms: f64::NAN,
                ..spec()
            }
            .validate()
            .unwrap_err()
            .0,
            "timing.deadline_ms"
        );
        let wait = |topic: &str, n: u32| TimingSpec {
            wait_for_subscribers: [(topic.to_string(), n)].into(),
            ..spec()
        };
        assert_eq!(wait("/follower_2/state", 1).validate(), Ok(()));
        let e = wait("/follower_2/stat", 1).validate().unwrap_err();
        assert_eq!(e.0, "timing.wait_for_subscribers.\"/follower_2/stat\"");
        assert!(e.1.starts_with("is not a topic of the run"), "{}", e.1);
        assert_eq!(
            wait("/clock", 0).validate().unwrap_err().1,
            "must be a count >= 1, got 0"
        );
        assert_eq!(
            TimingSpec {
                observer_wait_s: -1.0,
                ..spec()
            }
            .validate()
            .unwrap_err()
            .0,
            "timing.observer_wait_s"
        );
    }
}
