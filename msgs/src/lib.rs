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
//! - [`node`]: node creation, spinner task, typed publishers/subscriptions.
//! - [`discovery`]: wait for matched endpoints with an explanatory timeout.
//!
//! Typical node start-up:
//!
//! ```no_run
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! use mas_msgs::{discovery, domain, msg::AgentState, node, qos, topics};
//! let ctx = domain::context_from_env()?;
//! let mut n = node::create_node(&ctx, &node::NodeSettings::new("/follower_1"))?;
//! let sub = node::create_subscription::<AgentState>(
//!     &ctx, &mut n, topics::LEADER_STATE, &qos::lockstep(qos::LOCKSTEP_DEFAULT_DEPTH))?;
//! let spinner = node::spawn_spinner(&mut n)?;
//! discovery::wait_for_matches(
//!     &n,
//!     &[discovery::Requirement::new(&sub, topics::LEADER_STATE, 1).peers(["/plant"])],
//!     std::time::Duration::from_secs(10),
//! ).await?;
//! let (msg, _info) = sub.async_take().await?;
//! # drop(msg); drop(sub); spinner.shutdown(n, std::time::Duration::from_secs(1)).await?;
//! # Ok(()) }
//! ```

pub mod cdr;
pub mod discovery;
pub mod domain;
pub mod lockstep;
pub mod msg;
pub mod node;
pub mod publish;
pub mod qos;
pub mod report;
pub mod rosargs;
pub mod settle;
pub mod timing;
pub mod topics;
pub mod validate;

pub use msg::{AgentState, Clock, Control, ControllerState, RosMessageType, Time, TimeError};

/// The ros2-client crate this crate is built against, for node authors who
/// need more of it (same version, no second copy).
pub use ros2_client;
