//! QoS profiles, as ros2-client [`QosProfile`]s.
//!
//! ros2-client 0.12 has its own backend-neutral `QosProfile` (converted to
//! RustDDS `QosPolicies` internally). Builder: start from
//! `QosProfile::publisher_default()` (reliable) or
//! `QosProfile::subscription_default()` (best effort, keep-last 1, volatile)
//! and chain `.reliability_reliable(WhenFull::..)`,
//! `.reliability_best_effort()`, `.history(History::KeepLast { depth })`,
//! `.durability(Durability::Volatile)`, `.deadline(..)`, `.lifespan(..)`,
//! `.liveliness(..)`.
//!
//! A reliable writer only matches a reliable reader; a best-effort reader
//! matches both. Publisher and subscription of one topic should use the same
//! profile.

use std::{fmt, str::FromStr, time::Duration};

use ros2_client::{
    qos::{Durability, History, Reliability, WhenFull},
    QosProfile,
};
use serde::{Deserialize, Serialize};

/// Default keep-last depth of [`lockstep`] topics.
pub const LOCKSTEP_DEFAULT_DEPTH: usize = 16;
/// Depth of ROS 2's sensor-data profile (`rmw_qos_profile_sensor_data`).
pub const SENSOR_DATA_DEPTH: usize = 5;
/// How long a reliable `publish` waits for send-window space before it
/// returns `WouldBlock` (ros2-client's default).
pub const LOCKSTEP_MAX_BLOCKING: Duration = Duration::from_millis(100);

/// Send window of every reliable writer (`ResourceLimits.max_samples`, set on the topic by
/// `mas_node::node::create_publisher`): how many unacknowledged samples a writer admits before
/// `publish` blocks. A killed participant's readers stay matched until its lease runs out
/// (RustDDS announces 50 s and checks every 2 s), and they hold the window: it must cover 52 s of
/// samples at the fastest rate a topic runs (one sample a step; 2^18 covers 5 000 steps/s).
/// RustDDS's default, 8192, lasted about 7 s of a lockstep run after a `kill -9`.
pub const WRITER_WINDOW: usize = 1 << 18;

/// Reliable, keep-last `depth`, volatile: for lockstep topics where every
/// step's message must arrive. Keep `depth` above the number of steps a
/// reader may lag behind; older samples are replaced even on a reliable
/// topic. A `depth` of 0 is raised to 1.
pub fn lockstep(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(LOCKSTEP_MAX_BLOCKING))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: depth.max(1) })
}

/// A subscription to an agent state topic (`/follower_k/state`, `/leader/state`) of a run of
/// `kind` at `depth`. With `late_readers` (subscriptions that come and go during the run: a
/// switching graph) a reliable one is transient local, so that it gets what its writer holds
/// ([`state_writer`]).
pub fn state(kind: QosKind, depth: usize, late_readers: bool) -> QosProfile {
    match kind {
        QosKind::Reliable if late_readers => lockstep(depth).durability(Durability::TransientLocal),
        k => k.profile(depth),
    }
}

/// The writer of an agent state topic, as [`state`]; with `late_readers` it is transient local
/// with the last `history` samples: a subscription made at a switch gets them at once, so the
/// step it needs is there however late the match (a volatile writer GAPs what it wrote before
/// the match). Unacknowledged samples are kept for repair whatever the depth.
pub fn state_writer(kind: QosKind, depth: usize, late_readers: bool, history: usize) -> QosProfile {
    match kind {
        QosKind::Reliable if late_readers => lockstep(depth)
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: history.max(1) }),
        k => k.profile(depth),
    }
}

/// Best effort, keep-last `depth`, volatile (sensor-data style): for
/// real-time topics where a late sample is worthless. A `depth` of 0 is
/// raised to 1.
pub fn realtime(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: depth.max(1) })
}

/// ROS 2's `rmw_qos_profile_sensor_data` / rclcpp `SensorDataQoS`: best
/// effort, keep-last 5, volatile.
pub fn sensor_data() -> QosProfile {
    realtime(SENSOR_DATA_DEPTH)
}

/// QoS of `/clock` as ROS 2 uses it (rclcpp `ClockQoS`: the sensor-data
/// profile with keep-last 1, i.e. best effort, volatile, depth 1). This is
/// also what ros2-client's Spinner subscribes `/clock` with.
pub fn clock() -> QosProfile {
    realtime(1)
}

/// Reliability choice of a scenario, parsed from `"reliable"` or
/// `"best_effort"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QosKind {
    Reliable,
    BestEffort,
}

impl QosKind {
    /// [`lockstep`] for `Reliable`, [`realtime`] for `BestEffort`.
    pub fn profile(self, depth: usize) -> QosProfile {
        match self {
            QosKind::Reliable => lockstep(depth),
            QosKind::BestEffort => realtime(depth),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            QosKind::Reliable => "reliable",
            QosKind::BestEffort => "best_effort",
        }
    }

    /// The kind of an existing profile.
    pub fn of(profile: &QosProfile) -> QosKind {
        match profile.reliability {
            Reliability::Reliable { .. } => QosKind::Reliable,
            Reliability::BestEffort => QosKind::BestEffort,
        }
    }
}

impl fmt::Display for QosKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A string that is not a [`QosKind`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown QoS kind '{0}', expected \"reliable\" or \"best_effort\"")]
pub struct BadQosKind(pub String);

impl FromStr for QosKind {
    type Err = BadQosKind;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "reliable" => Ok(QosKind::Reliable),
            "best_effort" => Ok(QosKind::BestEffort),
            other => Err(BadQosKind(other.to_owned())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles() {
        let l = lockstep(10);
        assert!(matches!(l.reliability, Reliability::Reliable { .. }));
        assert_eq!(l.durability, Durability::Volatile);
        assert_eq!(l.history, History::KeepLast { depth: 10 });
        let r = realtime(0);
        assert_eq!(r.reliability, Reliability::BestEffort);
        assert_eq!(r.history, History::KeepLast { depth: 1 });
        assert_eq!(sensor_data().history, History::KeepLast { depth: 5 });
        let c = clock();
        assert_eq!(c.reliability, Reliability::BestEffort);
        assert_eq!(c.durability, Durability::Volatile);
        assert_eq!(c.history, History::KeepLast { depth: 1 });
        assert_eq!(QosKind::of(&l), QosKind::Reliable);
        assert_eq!(QosKind::BestEffort.profile(3), realtime(3));
    }

    #[test]
    fn qos_kind_parsing() {
        assert_eq!("reliable".parse::<QosKind>(), Ok(QosKind::Reliable));
        assert_eq!(" best_effort ".parse::<QosKind>(), Ok(QosKind::BestEffort));
        let e = "fast".parse::<QosKind>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown QoS kind 'fast', expected \"reliable\" or \"best_effort\""
        );
        for k in [QosKind::Reliable, QosKind::BestEffort] {
            assert_eq!(k.to_string().parse::<QosKind>(), Ok(k));
        }
    }
}
