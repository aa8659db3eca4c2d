//! Message types of the `mas_msgs` ROS 2 package, plus the two standard
//! messages the system uses (`builtin_interfaces/Time`,
//! `rosgraph_msgs/Clock`).
//!
//! Every struct mirrors its `.msg` file (see `msg/` in this crate) field for
//! field, **in the same order**, using the Rust type that rosidl maps each ROS
//! type to (`uint64` -> `u64`, `float64[]` -> `Vec<f64>`, ...). Serialized
//! with the CDR serializer RustDDS uses ([`crate::cdr`]), the bytes are the
//! ones a C++/Python node built from the same `.msg` files would produce.
//! Do not reorder fields: that changes the wire format.

use std::fmt;

use ros2_client::{Message, MessageTypeName};
use serde::{Deserialize, Serialize};

/// Nanoseconds per second.
pub const NANOS_PER_SEC: u32 = 1_000_000_000;

/// Compile-time ROS type information of a message.
///
/// `PACKAGE` and `NAME` give the ROS 2 type `PACKAGE/msg/NAME`; on DDS it is
/// `PACKAGE::msg::dds_::NAME_` (see [`MessageTypeName::dds_msg_type`]).
pub trait RosMessageType: Message + Clone + fmt::Debug + Send + Sync + 'static {
    /// ROS package, e.g. `"mas_msgs"`.
    const PACKAGE: &'static str;
    /// Message name inside the package, e.g. `"AgentState"`.
    const NAME: &'static str;
    /// Text of the `.msg` file.
    const DEFINITION: &'static str;
    /// `.msg` texts of the other message types this one uses, as
    /// `(full name, definition)` pairs, e.g. `("builtin_interfaces/Time", ..)`.
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[];

    /// The name ros2-client wants when creating a topic.
    fn type_name() -> MessageTypeName {
        MessageTypeName::new(Self::PACKAGE, Self::NAME)
    }

    /// `package/msg/Name`, as `ros2 topic info` prints it.
    fn ros_type() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// DDS type name, e.g. `mas_msgs::msg::dds_::AgentState_`.
    fn dds_type() -> String {
        Self::type_name().dds_msg_type()
    }

    /// Full definition in the `ros2msg` format MCAP and rosbag2 store as a
    /// schema: the message's own text, then each dependency after a line of
    /// 80 `=` and a `MSG: pkg/Name` line.
    fn schema_text() -> String {
        let mut s = String::from(Self::DEFINITION.trim_end());
        s.push('\n');
        for (name, def) in Self::DEPENDENCIES {
            s.push_str(&"=".repeat(80));
            s.push_str("\nMSG: ");
            s.push_str(name);
            s.push('\n');
            s.push_str(def.trim_end());
            s.push('\n');
        }
        s
    }
}

const TIME_DEFINITION: &str = "int32 sec\nuint32 nanosec\n";
const TIME_DEP: (&str, &str) = ("builtin_interfaces/Time", TIME_DEFINITION);

// ---------------------------------------------------------------------------
// Time
// ---------------------------------------------------------------------------

/// `builtin_interfaces/msg/Time`: seconds plus nanoseconds, `nanosec` in
/// `0..1_000_000_000` for a well-formed value.
///
/// In this project stamps carry simulation time (seconds since the start of
/// the run), so they are small and non-negative.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// Why a value could not be turned into a [`Time`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TimeError {
    #[error("time {0} s is not a finite number, expected a finite number of seconds >= 0")]
    NotFinite(f64),
    #[error("time {0} s is negative, expected seconds >= 0")]
    Negative(f64),
    #[error("time {0} s is too large, expected at most {max} s (builtin_interfaces/Time.sec is an int32)", max = i32::MAX)]
    TooLarge(f64),
}

impl Time {
    pub const ZERO: Time = Time { sec: 0, nanosec: 0 };
    /// The largest representable well-formed time.
    pub const MAX: Time = Time {
        sec: i32::MAX,
        nanosec: NANOS_PER_SEC - 1,
    };

    pub const fn new(sec: i32, nanosec: u32) -> Time {
        Time { sec, nanosec }
    }

    /// Converts seconds to a `Time`, rounding to the nearest nanosecond
    /// (ties away from zero).
    ///
    /// Never panics. Errors, rather than clamping, on NaN/±inf, on negative
    /// input (`-0.0` is accepted as zero) and on values whose rounded
    /// seconds exceed `i32::MAX`. Use [`Time::from_secs_f64_clamped`] for the
    /// saturating variant.
    ///
    /// The fractional part is rounded on its own, so the result is exact to
    /// the nanosecond for any simulation time well below 2^31 s (a `t * 1e9`
    /// conversion would lose nanoseconds above ~10^7 s).
    pub fn from_secs_f64(t: f64) -> Result<Time, TimeError> {
        if !t.is_finite() {
            return Err(TimeError::NotFinite(t));
        }
        if t < 0.0 {
            return Err(TimeError::Negative(t));
        }
        let whole = t.floor();
        let mut ns = ((t - whole) * 1e9).round();
        let mut whole = whole;
        if ns >= 1e9 {
            whole += 1.0;
            ns -= 1e9;
        }
        if whole > i32::MAX as f64 {
            return Err(TimeError::TooLarge(t));
        }
        // Both casts are in range: 0 <= whole <= i32::MAX, 0 <= ns < 1e9.
        Ok(Time {
            sec: whole as i32,
            nanosec: ns as u32,
        })
    }

    /// Like [`Time::from_secs_f64`] but clamps instead of failing: NaN and
    /// negative values give [`Time::ZERO`], too large values and +inf give
    /// [`Time::MAX`].
    pub fn from_secs_f64_clamped(t: f64) -> Time {
        match Time::from_secs_f64(t) {
            Ok(time) => time,
            Err(TimeError::TooLarge(_)) => Time::MAX,
            Err(TimeError::NotFinite(v)) if v == f64::INFINITY => Time::MAX,
            Err(_) => Time::ZERO,
        }
    }

    /// Builds a `Time` from a nanosecond count, normalizing `nanosec`.
    /// Errors if the seconds do not fit in an `i32`.
    pub fn from_nanos(nanos: u64) -> Result<Time, TimeError> {
        let sec = nanos / NANOS_PER_SEC as u64;
        let ns = (nanos % NANOS_PER_SEC as u64) as u32;
        i32::try_from(sec)
            .map(|sec| Time { sec, nanosec: ns })
            .map_err(|_| TimeError::TooLarge(nanos as f64 * 1e-9))
    }

    /// Seconds as `f64` (`sec + nanosec * 1e-9`). Exact to the nanosecond for
    /// times below ~10^7 s.
    pub fn to_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// Total nanoseconds; also meaningful for negative `sec` and for a
    /// non-normalized `nanosec`.
    pub fn to_nanos(&self) -> i64 {
        self.sec as i64 * NANOS_PER_SEC as i64 + self.nanosec as i64
    }

    /// `nanosec < 1_000_000_000`, as ROS requires.
    pub fn is_normalized(&self) -> bool {
        self.nanosec < NANOS_PER_SEC
    }
}

impl fmt::Display for Time {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:09}", self.sec, self.nanosec)
    }
}

impl From<Time> for ros2_client::builtin_interfaces::Time {
    fn from(t: Time) -> Self {
        ros2_client::builtin_interfaces::Time::from_nanos(t.to_nanos())
    }
}

impl Message for Time {}
impl RosMessageType for Time {
    const PACKAGE: &'static str = "builtin_interfaces";
    const NAME: &'static str = "Time";
    const DEFINITION: &'static str = TIME_DEFINITION;
}

// ---------------------------------------------------------------------------
// mas_msgs
// ---------------------------------------------------------------------------

/// `mas_msgs/msg/AgentState` (`msg/AgentState.msg`): the state of one agent
/// at one control step. Published by the plant on `/leader/state`,
/// `/follower_{j}/state` and `/follower_{j}/measurement`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct AgentState {
    /// Simulation time of the sample.
    pub stamp: Time,
    /// Lockstep step index this state belongs to.
    pub step: u64,
    /// Agent id: 0 = leader, j >= 1 = follower j.
    pub agent: u32,
    /// State vector.
    pub x: Vec<f64>,
}

/// `mas_msgs/msg/Control` (`msg/Control.msg`): the scalar control input of
/// one follower for one step, on `/follower_{j}/control`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct Control {
    pub stamp: Time,
    pub step: u64,
    pub agent: u32,
    pub u: f64,
}

/// `mas_msgs/msg/ControllerState` (`msg/ControllerState.msg`): internal state
/// of a follower's controller after computing step `step`, on
/// `/follower_{j}/controller_state` (for recording and diagnostics).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ControllerState {
    pub stamp: Time,
    pub step: u64,
    pub agent: u32,
    pub z: Vec<f64>,
    pub alpha: Vec<f64>,
    pub zeta: Vec<f64>,
    pub chi_hat: Vec<f64>,
    pub u: f64,
    /// Neighbor agent ids whose message arrived in time for this step.
    pub active_links: Vec<u32>,
    /// In-link sources that were down (a scheduled drop or loss, or `dropped_links`).
    pub dropped_links: Vec<u32>,
    /// Cumulative number of missed deadlines of this controller.
    pub deadline_misses: u64,
}

/// `rosgraph_msgs/msg/Clock`, on `/clock`.
///
/// Note: ros2-client's own `Spinner` subscribes to `/clock` with type
/// `builtin_interfaces/Time`; the CDR bytes are identical and RustDDS matches
/// by topic name, so a ros2-client node with `use_sim_time = true` picks up
/// this clock too.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Clock {
    pub clock: Time,
}

impl Message for AgentState {}
impl Message for Control {}
impl Message for ControllerState {}
impl Message for Clock {}

impl RosMessageType for AgentState {
    const PACKAGE: &'static str = "mas_msgs";
    const NAME: &'static str = "AgentState";
    const DEFINITION: &'static str = include_str!("../msg/AgentState.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[TIME_DEP];
}

impl RosMessageType for Control {
    const PACKAGE: &'static str = "mas_msgs";
    const NAME: &'static str = "Control";
    const DEFINITION: &'static str = include_str!("../msg/Control.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[TIME_DEP];
}

impl RosMessageType for ControllerState {
    const PACKAGE: &'static str = "mas_msgs";
    const NAME: &'static str = "ControllerState";
    const DEFINITION: &'static str = include_str!("../msg/ControllerState.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[TIME_DEP];
}

impl RosMessageType for Clock {
    const PACKAGE: &'static str = "rosgraph_msgs";
    const NAME: &'static str = "Clock";
    const DEFINITION: &'static str = "# This message communicates the current time.\nbuiltin_interfaces/Time clock\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[TIME_DEP];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_secs_rounds_to_nearest_ns() {
        assert_eq!(Time::from_secs_f64(0.0), Ok(Time::ZERO));
        assert_eq!(Time::from_secs_f64(-0.0), Ok(Time::ZERO));
        assert_eq!(Time::from_secs_f64(0.3), Ok(Time::new(0, 300_000_000)));
        assert_eq!(Time::from_secs_f64(1.5), Ok(Time::new(1, 500_000_000)));
        // 0.1 * 3 = 0.30000000000000004
        assert_eq!(Time::from_secs_f64(0.1 * 3.0), Ok(Time::new(0, 300_000_000)));
        // Rounds up into the next second.
        assert_eq!(Time::from_secs_f64(1.999_999_999_9), Ok(Time::new(2, 0)));
        assert_eq!(Time::from_secs_f64(2.000_000_000_4), Ok(Time::new(2, 0)));
        assert_eq!(Time::from_secs_f64(2.000_000_000_6), Ok(Time::new(2, 1)));
        // Large values keep nanosecond precision of the fraction.
        let t = Time::from_secs_f64(1_000_000.25).unwrap();
        assert_eq!(t, Time::new(1_000_000, 250_000_000));
        assert_eq!(Time::from_secs_f64(i32::MAX as f64), Ok(Time::new(i32::MAX, 0)));
    }

    #[test]
    fn from_secs_rejects_bad_input() {
        assert!(matches!(Time::from_secs_f64(f64::NAN), Err(TimeError::NotFinite(_))));
        assert!(matches!(
            Time::from_secs_f64(f64::INFINITY),
            Err(TimeError::NotFinite(_))
        ));
        assert_eq!(Time::from_secs_f64(-1e-9), Err(TimeError::Negative(-1e-9)));
        assert_eq!(Time::from_secs_f64(3e9), Err(TimeError::TooLarge(3e9)));
        assert_eq!(Time::from_secs_f64_clamped(-5.0), Time::ZERO);
        assert_eq!(Time::from_secs_f64_clamped(f64::NAN), Time::ZERO);
        assert_eq!(Time::from_secs_f64_clamped(f64::INFINITY), Time::MAX);
        assert_eq!(Time::from_secs_f64_clamped(1e12), Time::MAX);
        let msg = Time::from_secs_f64(f64::NAN).unwrap_err().to_string();
        assert!(msg.contains("expected a finite number"), "{msg}");
    }

    #[test]
    fn to_secs_roundtrip() {
        for &t in &[0.0, 0.001, 0.5, 1.25, 12.345_678_901, 86_400.000_000_001] {
            let time = Time::from_secs_f64(t).unwrap();
            assert!((time.to_secs_f64() - t).abs() < 1e-9, "{t} -> {time}");
        }
        assert_eq!(Time::new(3, 5).to_nanos(), 3_000_000_005);
        assert_eq!(Time::from_nanos(3_000_000_005), Ok(Time::new(3, 5)));
        assert!(Time::from_nanos(u64::MAX).is_err());
        assert_eq!(Time::new(1, 2).to_string(), "1.000000002");
    }

    #[test]
    fn type_names() {
        assert_eq!(AgentState::ros_type(), "mas_msgs/msg/AgentState");
        assert_eq!(AgentState::dds_type(), "mas_msgs::msg::dds_::AgentState_");
        assert_eq!(Control::dds_type(), "mas_msgs::msg::dds_::Control_");
        assert_eq!(ControllerState::dds_type(), "mas_msgs::msg::dds_::ControllerState_");
        assert_eq!(Clock::dds_type(), "rosgraph_msgs::msg::dds_::Clock_");
        assert_eq!(Time::dds_type(), "builtin_interfaces::msg::dds_::Time_");
        let schema = AgentState::schema_text();
        assert!(schema.contains("float64[] x"));
        assert!(schema.contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
    }
}
