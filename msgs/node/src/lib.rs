//! `mas_node`: the runtime every node of mas-consensus stands on (leader, followers, plant,
//! recorder), on `ros2-client` 0.12 (RustDDS) and tokio; the messages it carries are
//! [`mas_msgs`]'.
//!
//! - [`domain`]: `ROS_DOMAIN_ID`, discovery range, `Context` creation.
//! - [`settle`]: peers that exist already hear of a new participant before its endpoints.
//! - [`security`]: DDS Security from `ROS_SECURITY_*` and the enclave, as rcl resolves it.
//! - [`node`]: node creation, spinner task, typed publishers/subscriptions.
//! - [`discovery`]: wait for matched endpoints with an explanatory timeout.
//! - [`provenance`]: writers are who they claim (`ros_discovery_info`), in plain runs.
//! - [`observers`]: before the first sample, wait for the subscriptions already there.
//! - [`publish`]: publishing that survives a full send window.
//! - [`runtime`]: the node skeleton: start-up, discovery wait, receiving with a deadline,
//!   shutdown.
//! - [`rosargs`]: `--ros-args` of a node's command line.
//! - [`timing`]: the scenario's `[timing]` table: how every node of a run advances and waits.
//! - [`report`]: end-of-run reports of the nodes.
//! - [`exit`]: [`RunError`], why a node's run failed, its exit status, and [`exit::block_on`].
//!
//! Typical node start-up ([`runtime::NodeRuntime`], the skeleton of every node):
//!
//! ```no_run
//! # async fn run() -> Result<(), mas_node::RunError> {
//! use mas_msgs::{msg::AgentState, qos, topics};
//! use mas_node::{discovery::Requirement, node::NodeSettings, runtime};
//! let mut rt = runtime::NodeRuntime::create(&NodeSettings::new("/follower_1"))?;
//! let sub = rt.subscription::<AgentState>(topics::LEADER_STATE, &qos::lockstep(qos::LOCKSTEP_DEFAULT_DEPTH))?;
//! rt.discover(
//!     &[Requirement::new(&sub, topics::LEADER_STATE, 1).peers(["/plant"])],
//!     std::time::Duration::from_secs(10),
//! ).await?;
//! let (msg, _info) = sub.async_take().await.map_err(|e| mas_node::RunError::Io(format!("{e:?}")))?;
//! # drop(msg); rt.shutdown(runtime::LINGER, sub).await?;
//! # Ok(()) }
//! ```

pub mod discovery;
pub mod domain;
pub mod drive;
pub mod exit;
pub mod node;
pub mod observers;
pub mod provenance;
pub mod publish;
pub mod report;
pub mod rosargs;
pub mod runtime;
pub mod security;
pub mod settle;
pub mod timing;

pub use exit::RunError;
