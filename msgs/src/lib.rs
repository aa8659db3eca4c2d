//! `mas_msgs`: message types, topic names, QoS profiles and the DDS plumbing
//! shared by every node of mas-consensus (leader, followers, plant,
//! recorder), on `ros2-client` 0.12 (RustDDS) and tokio.
//!
//! - [`msg`]: `Time`, `AgentState`, `Control`, `ControllerState`, `Clock`,
//!   byte-compatible with rosidl-generated ROS 2 types (`msg/*.msg`).
//! - [`cdr`]: the exact wire bytes of a message.
//! - [`validate`]: checks of received messages with typed reasons.
//! - [`lockstep`]: `StepBuffer`, a bounded per-step buffer.
//! - [`topics`]: topic and node names (single source of truth).
//! - [`qos`]: `lockstep`, `realtime`, `clock` profiles, `QosKind`.
//! - [`domain`]: `ROS_DOMAIN_ID`, discovery range, `Context` creation.
//! - [`provenance`]: writers are who they claim (`ros_discovery_info`), in plain runs.
//! - [`security`]: DDS Security from `ROS_SECURITY_*` and the enclave, as rcl resolves it.
//! - [`node`]: node creation, spinner task, typed publishers/subscriptions.
//! - [`discovery`]: wait for matched endpoints with an explanatory timeout.
//! - [`runtime`]: the node skeleton: start-up, discovery wait, receiving with a deadline,
//!   shutdown.
//!
//! Typical node start-up ([`runtime::NodeRuntime`], the skeleton of every node):
//!
//! ```no_run
//! # async fn run() -> Result<(), String> {
//! use mas_msgs::{discovery::Requirement, msg::AgentState, node::NodeSettings, qos, runtime, topics};
//! let mut rt = runtime::NodeRuntime::create(&NodeSettings::new("/follower_1"))?;
//! let sub = rt.subscription::<AgentState>(topics::LEADER_STATE, &qos::lockstep(qos::LOCKSTEP_DEFAULT_DEPTH))?;
//! rt.discover(
//!     &[Requirement::new(&sub, topics::LEADER_STATE, 1).peers(["/plant"])],
//!     std::time::Duration::from_secs(10),
//! ).await?;
//! let (msg, _info) = sub.async_take().await.map_err(|e| format!("{e:?}"))?;
//! # drop(msg); rt.shutdown(runtime::LINGER, sub).await?;
//! # Ok(()) }
//! ```

pub mod cdr;
pub mod discovery;
pub mod domain;
pub mod drive;
pub mod expr;
pub mod lockstep;
pub mod machine;
pub mod msg;
pub mod node;
pub mod observers;
pub mod provenance;
pub mod publish;
pub mod qos;
pub mod report;
pub mod rosargs;
pub mod runtime;
pub mod security;
pub mod settle;
pub mod timing;
pub mod topics;
pub mod typehash;
pub mod validate;

pub use msg::{AgentState, Clock, Control, ControllerState, RosMessageType, Time, TimeError};

/// The ros2-client crate this crate is built against, for node authors who
/// need more of it (same version, no second copy).
pub use ros2_client;
