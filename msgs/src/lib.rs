//! `mas_msgs`: the messages of mas-consensus and what is fixed about them on the wire, shared by
//! every node (leader, followers, plant, recorder). The node runtime that sends and receives
//! them is `mas_node` (msgs/node).
//!
//! - [`msg`]: `Time`, `AgentState`, `Control`, `ControllerState`, `Clock`,
//!   byte-compatible with rosidl-generated ROS 2 types (`msg/*.msg`).
//! - [`cdr`]: the exact wire bytes of a message.
//! - [`typehash`]: the messages' ROS 2 type hashes (RIHS01), announced in discovery.
//! - [`validate`]: checks of received messages with typed reasons.
//! - [`lockstep`]: `StepBuffer`, a bounded per-step buffer, and `Liveness` of a source.
//! - [`topics`]: topic and node names (single source of truth).
//! - [`rcl`]: `ParameterEvent` (rcl_interfaces), as the recorder records it.
//! - [`qos`]: `lockstep`, `realtime`, `clock` profiles, `QosKind`.

pub mod cdr;
pub mod lockstep;
pub mod machine;
pub mod msg;
pub mod qos;
pub mod rcl;
pub mod topics;
pub mod typehash;
pub mod validate;

pub use msg::{AgentState, Clock, Control, ControllerState, RosMessageType, Time, TimeError};

/// The ros2-client crate this crate is built against, for node authors who
/// need more of it (same version, no second copy).
pub use ros2_client;
