//! Node creation, the Spinner task, typed publishers and subscriptions.
//!
//! A ros2-client `Node` does its background work (DDS match bookkeeping
//! behind matched counts and `wait_for_*`, `/clock` for sim time, parameter
//! services, `status_receiver` events) only while its Spinner runs:
//! `node.spinner()?.spin()` is a `Send + 'static` future, so
//! [`spawn_spinner`] runs it with `tokio::spawn`. It stops when the Node is
//! dropped ([`SpinnerHandle::shutdown`]). A Node can have only one
//! Spinner.

use std::time::Duration;

use ros2_client::{
    Context, CreateError, Name, Node, NodeCreateError, NodeName, NodeOptions, ParameterValue, Publisher, QosProfile,
    Subscription,
};
use tokio::task::JoinHandle;

use mas_msgs::{
    msg::RosMessageType,
    topics::{node_name, topic_name, BadName},
};

/// Failure to create a node or one of its entities.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error(transparent)]
    Name(#[from] BadName),
    #[error("cannot create node '{node}': {source}")]
    Node {
        node: String,
        #[source]
        source: NodeCreateError,
    },
    #[error("cannot create {what} for topic '{topic}' ({type_name}) on node '{node}': {source}")]
    Entity {
        what: &'static str,
        topic: String,
        type_name: String,
        node: String,
        #[source]
        source: CreateError,
    },
    #[error("cannot start the spinner of node '{node}': {source}")]
    Spinner {
        node: String,
        #[source]
        source: CreateError,
    },
}

/// What [`create_node`] needs.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSettings {
    /// Fully qualified node name, e.g. `/follower_1` or `/sim/plant`.
    pub name: String,
    /// Publish log records to `/rosout` (ros2-client default: true).
    pub enable_rosout: bool,
    /// Offer the six `rcl_interfaces` parameter services (ros2-client
    /// default: true; they add 12 DDS endpoints per node).
    pub parameter_services: bool,
    /// Parameters to declare, with their initial values.
    pub parameters: Vec<(String, ParameterValue)>,
    /// Allow setting parameters that were not declared.
    pub allow_undeclared_parameters: bool,
    /// The security enclave (`--ros-args --enclave`), [`crate::security`].
    pub enclave: Option<String>,
    /// What `describe_parameters` says of each declared parameter.
    pub descriptors: Vec<ros2_client::ParameterDescriptor>,
}

impl NodeSettings {
    /// Defaults for this project: rosout on, parameter services off.
    pub fn new(name: impl Into<String>) -> NodeSettings {
        NodeSettings {
            name: name.into(),
            enable_rosout: true,
            parameter_services: false,
            parameters: Vec::new(),
            allow_undeclared_parameters: false,
            enclave: None,
            descriptors: Vec::new(),
        }
    }

    /// Describes a declared parameter (description, type, range, read-only).
    pub fn describe_parameter(mut self, d: ros2_client::ParameterDescriptor) -> Self {
        self.descriptors.push(d);
        self
    }

    /// The security enclave, from `--ros-args --enclave` ([`crate::security::resolve`]).
    pub fn enclave(mut self, enclave: Option<String>) -> Self {
        self.enclave = enclave;
        self
    }

    pub fn enable_rosout(mut self, on: bool) -> Self {
        self.enable_rosout = on;
        self
    }

    pub fn parameter_services(mut self, on: bool) -> Self {
        self.parameter_services = on;
        self
    }

    pub fn declare_parameter(mut self, name: impl Into<String>, value: ParameterValue) -> Self {
        self.parameters.push((name.into(), value));
        self
    }

    /// `use_sim_time` (built into ros2-client): `node.time_now()` then
    /// follows `/clock`.
    pub fn use_sim_time(self, on: bool) -> Self {
        self.declare_parameter("use_sim_time", ParameterValue::Boolean(on))
    }

    /// The ros2-client options these settings describe (excluding
    /// `use_sim_time`, which ros2-client declares itself).
    pub fn options(&self) -> NodeOptions {
        let mut o = NodeOptions::new()
            .enable_rosout(self.enable_rosout)
            .start_parameter_services(self.parameter_services)
            .allow_undeclared_parameters(self.allow_undeclared_parameters);
        for (name, value) in &self.parameters {
            if name != "use_sim_time" {
                o = o.declare_parameter(name, value.clone());
            }
        }
        for d in &self.descriptors {
            o = o.describe_parameter(d.clone());
        }
        o
    }
}

/// Creates a node on `ctx` from `settings`. `use_sim_time`, when given, is
/// set after creation (ros2-client declares it itself).
pub fn create_node(ctx: &Context, settings: &NodeSettings) -> Result<Node, NodeError> {
    let name = node_name(&settings.name)?;
    let node = create_node_with_options(ctx, name, settings.options())?;
    for (pname, value) in &settings.parameters {
        if pname == "use_sim_time" {
            node.set_parameter(pname, value.clone())
                .map_err(|reason| NodeError::Node {
                    node: settings.name.clone(),
                    source: NodeCreateError::BadParameter(reason),
                })?;
        }
    }
    Ok(node)
}

/// Creates a node with full control over ros2-client [`NodeOptions`]
/// (validators, set actions, ...).
pub fn create_node_with_options(ctx: &Context, name: NodeName, options: NodeOptions) -> Result<Node, NodeError> {
    let fqn = name.fully_qualified_name();
    ctx.new_node(name, options)
        .map_err(|source| NodeError::Node { node: fqn, source })
}

/// A running Spinner task.
#[derive(Debug)]
pub struct SpinnerHandle {
    node: String,
    join: JoinHandle<Result<(), CreateError>>,
}

/// Why a spinner ended badly.
#[derive(Debug, thiserror::Error)]
pub enum SpinnerError {
    #[error("spinner of node '{node}' failed: {source}")]
    Failed {
        node: String,
        #[source]
        source: CreateError,
    },
    #[error("spinner task of node '{node}' panicked or was cancelled: {reason}")]
    Join { node: String, reason: String },
    #[error("spinner of node '{node}' did not stop within {timeout:?}")]
    Timeout { node: String, timeout: Duration },
}

/// Starts `node`'s Spinner as a tokio task. Must be called inside a tokio
/// runtime. Start it right after creating the node's publishers and
/// subscriptions (match events that happen earlier are queued by RustDDS,
/// up to 2048, and processed once it runs).
pub fn spawn_spinner(node: &mut Node) -> Result<SpinnerHandle, NodeError> {
    let name = node.fully_qualified_name();
    let spinner = node.spinner().map_err(|source| NodeError::Spinner {
        node: name.clone(),
        source,
    })?;
    let join = tokio::spawn(spinner.spin());
    Ok(SpinnerHandle { node: name, join })
}

impl SpinnerHandle {
    /// Whether the task has ended (it should not while its Node lives).
    pub fn is_finished(&self) -> bool {
        self.join.is_finished()
    }

    /// Drops `node` (which tells its spinner to stop) and waits up to
    /// `timeout` for the spinner task to end. Do this before the Context is
    /// dropped, so RustDDS can tell peers it is leaving. (Prefer this over
    /// `node.stop_spinner()`: that makes the Node's own drop log a
    /// "Cannot notify spin task to stop" error.)
    pub async fn shutdown(self, node: Node, timeout: Duration) -> Result<(), SpinnerError> {
        drop(node);
        self.join(timeout).await
    }

    /// Waits up to `timeout` for the task to end (after the Node was dropped).
    pub async fn join(self, timeout: Duration) -> Result<(), SpinnerError> {
        let node = self.node;
        match tokio::time::timeout(timeout, self.join).await {
            Err(_) => Err(SpinnerError::Timeout { node, timeout }),
            Ok(Err(e)) => Err(SpinnerError::Join {
                node,
                reason: e.to_string(),
            }),
            Ok(Ok(Err(source))) => Err(SpinnerError::Failed { node, source }),
            Ok(Ok(Ok(()))) => Ok(()),
        }
    }
}

fn entity_error<M: RosMessageType>(
    what: &'static str,
    topic: &str,
    node: &Node,
) -> impl FnOnce(CreateError) -> NodeError {
    let topic = topic.to_owned();
    let node = node.fully_qualified_name();
    move |source| NodeError::Entity {
        what,
        topic,
        type_name: M::ros_type(),
        node,
        source,
    }
}

/// The topic, created on `ctx`'s participant with `qos`; for a reliable writer (`window`) plus
/// [`mas_msgs::qos::WRITER_WINDOW`] as `ResourceLimits.max_samples`: RustDDS 0.15 takes a
/// reliable writer's send window from the writer's ResourceLimits (default 8192), which a
/// writer inherits from its topic; ros2-client's `QosProfile` cannot carry it.
///
/// A reader's topic must not get it: RustDDS sizes the participant's cache of a topic from the
/// topic's `max_samples` too (`TopicCache::update_keep_limits`), and its garbage collection
/// (every 4 s) trims a cache only to that, whatever the readers' keep-last depth. With the
/// window, every reliable reader kept every sample of the run (1 << 18 per topic): the nodes'
/// memory grew all run long and a lockstep step took 2-3x as long after 10 s as at the start.
fn make_topic<M: RosMessageType>(
    ctx: &Context,
    node: &Node,
    topic: &str,
    qos: &QosProfile,
    what: &'static str,
) -> Result<ros2_client::dds::rustdds::Topic, NodeError> {
    use ros2_client::dds::rustdds::TopicKind;
    let name: Name = topic_name(topic)?;
    let dds_name = name.to_dds_name("rt", &node_name(&node.fully_qualified_name())?, "");
    ctx.domain_participant()
        .create_topic(
            dds_name,
            M::type_name().dds_msg_type(),
            &topic_policies(what, qos),
            TopicKind::NoKey,
        )
        .map_err(|e| entity_error::<M>(what, topic, node)(e.into()))
}

/// The QoS of a topic made for `what` ("publisher", "subscription") with `qos`: a reliable
/// publisher's carries the send window ([`make_topic`]), any other's RustDDS's default
/// `max_samples`, which its cache raises to the keep-last depth.
fn topic_policies(what: &str, qos: &QosProfile) -> ros2_client::dds::rustdds::QosPolicies {
    use ros2_client::dds::rustdds::{policy::ResourceLimits, QosPolicies, QosPolicyBuilder};
    let policies = QosPolicies::from(qos);
    let reliable = matches!(qos.reliability, ros2_client::qos::Reliability::Reliable { .. });
    if what != "publisher" || !reliable {
        return policies;
    }
    let window = mas_msgs::qos::WRITER_WINDOW as i32;
    policies.modify_by(
        &QosPolicyBuilder::new()
            .resource_limits(ResourceLimits {
                max_samples: window,
                max_instances: 1,
                max_samples_per_instance: window,
            })
            .build(),
    )
}

/// Creates a publisher of `M` on `topic` (fully qualified name) with `qos`, on `node` of
/// `ctx`. Its reliable send window is [`mas_msgs::qos::WRITER_WINDOW`] samples.
pub fn create_publisher<M: RosMessageType>(
    ctx: &Context,
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> Result<Publisher<M>, NodeError> {
    let t = make_topic::<M>(ctx, node, topic, qos, "publisher")?;
    let err = entity_error::<M>("publisher", topic, node);
    node.create_publisher::<M>(&t, Some(qos.clone())).map_err(err)
}

/// Creates a subscription to `M` on `topic` (fully qualified name) with
/// `qos`, on `node` of `ctx`.
pub fn create_subscription<M: RosMessageType>(
    ctx: &Context,
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> Result<Subscription<M>, NodeError> {
    let t = make_topic::<M>(ctx, node, topic, qos, "subscription")?;
    let err = entity_error::<M>("subscription", topic, node);
    node.create_subscription::<M>(&t, Some(qos.clone())).map_err(err)
}

/// Logging for a node process: `--ros-args --log-level LEVEL` (`level`, checked by
/// [`crate::rosargs`]), else `RUST_LOG`, else `info`; RustDDS's own log, which reports harmless
/// multicast and type-name noise on loopback, is off unless `RUST_LOG` asks for it. To stderr,
/// coloured only on a terminal.
pub fn init_tracing(node: &str, level: Option<&str>) {
    use std::io::IsTerminal;
    let quiet = |l: &str| tracing_subscriber::EnvFilter::new(format!("{l},rustdds=off,ros2_client=error"));
    let filter = match level {
        Some(l) => quiet(l),
        None => tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| quiet("info")),
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
    tracing::debug!(node, "logging ready");
}

/// `--progress FILE`: the step (or round) a run has reached, written whole (a temporary file
/// renamed over it), so that a script polling it never reads half a number.
pub fn write_progress(path: &std::path::Path, k: u64) {
    let tmp = path.with_extension("tmp");
    if let Err(e) = std::fs::write(&tmp, format!("{k}\n")).and_then(|()| std::fs::rename(&tmp, path)) {
        tracing::warn!("progress file {}: {e}", path.display());
    }
}

/// `--nice N` of a node that nobody waits for within a step (the recorder): the nice value its
/// threads take while it keeps up ([`Yielder`]); 0 leaves them.
pub fn parse_nice(s: &str) -> Result<i32, String> {
    match s.trim().parse::<i32>() {
        Ok(n) if (0..=19).contains(&n) => Ok(n),
        _ => Err(format!("expected a nice value from 0 to 19, got '{s}'")),
    }
}

/// Sets the calling thread to nice `nice` (Linux keeps nice per thread: the process's other
/// threads, RustDDS's among them, stay as they are).
pub fn set_thread_priority(nice: i32) -> std::io::Result<()> {
    // SAFETY: gettid has no arguments; setpriority reads only its integer arguments
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, nice) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// May this process raise a thread back to nice 0 once lowered? Root (CAP_SYS_NICE), or
/// an RLIMIT_NICE of 20 or more.
fn may_raise_back() -> bool {
    // SAFETY: geteuid has no arguments; getrlimit writes only the struct it is given
    unsafe {
        let mut r: libc::rlimit = std::mem::zeroed();
        libc::geteuid() == 0 || (libc::getrlimit(libc::RLIMIT_NICE, &mut r) == 0 && r.rlim_cur >= 20)
    }
}

/// The thread of a node that nobody waits for within a step (the recorder's loop) leaves the
/// cores to the control loop while it keeps up, and takes its share back when it falls behind:
/// - [`Yielder::caught_up`] (nothing queued): the calling thread goes to nice `low`;
/// - [`Yielder::took_queued`] [`Yielder::BEHIND`] times in a row: back to nice 0.
///
/// Only the calling thread: RustDDS's threads stay at nice 0 and drain the sockets, and what
/// they receive waits in the readers. With the whole process at nice 19 the recorder of a
/// secured run lost samples (NaN cells, `missing_samples` 157 and 748 in two tests), and one
/// with three forgers on the domain did not end within 180 s. The first call is `caught_up`
/// after the first sample: before it, discovery is on. A process that could not raise the
/// thread back (not root, RLIMIT_NICE below 20) never lowers it.
pub struct Yielder {
    low: i32,
    lowered: bool,
    in_row: u32,
    /// times it went down / back up, for the node's report
    pub lowered_times: u64,
    pub raised_times: u64,
}

impl Yielder {
    /// Messages taken without waiting, in a row, that mean "behind".
    pub const BEHIND: u32 = 256;

    pub fn new(low: i32) -> Yielder {
        let low = if low > 0 && !may_raise_back() {
            tracing::warn!(nice = low, "--nice: this process could not raise its priority back (not root, RLIMIT_NICE < 20): staying at nice 0");
            0
        } else {
            low
        };
        Yielder {
            low,
            lowered: false,
            in_row: 0,
            lowered_times: 0,
            raised_times: 0,
        }
    }

    /// Nothing was queued: keeping up.
    pub fn caught_up(&mut self) {
        self.in_row = 0;
        if self.low > 0 && !self.lowered && self.set(self.low) {
            self.lowered = true;
            self.lowered_times += 1;
        }
    }

    /// A message was there already: one more in a row.
    pub fn took_queued(&mut self) {
        self.in_row = self.in_row.saturating_add(1);
        if self.lowered && self.in_row >= Self::BEHIND && self.set(0) {
            self.lowered = false;
            self.raised_times += 1;
            tracing::debug!(
                queued_in_row = self.in_row,
                "behind the run: back to nice 0 until caught up"
            );
        }
    }

    fn set(&self, nice: i32) -> bool {
        match set_thread_priority(nice) {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!(nice, "cannot change this node's priority: {e}");
                false
            }
        }
    }
}

#[cfg(test)]
mod nice_tests {
    use super::*;

    #[test]
    fn only_a_reliable_publishers_topic_carries_the_send_window() {
        use ros2_client::dds::rustdds::policy::{History, ResourceLimits};
        let window = mas_msgs::qos::WRITER_WINDOW as i32;
        let reliable = mas_msgs::qos::lockstep(1000);
        let w = topic_policies("publisher", &reliable);
        assert_eq!(
            w.resource_limits(),
            Some(ResourceLimits {
                max_samples: window,
                max_instances: 1,
                max_samples_per_instance: window
            })
        );
        // a reader's topic: its cache is trimmed to its keep-last depth, not to the window
        let r = topic_policies("subscription", &reliable);
        assert_eq!(
            (r.resource_limits(), r.history()),
            (None, Some(History::KeepLast { depth: 1000 }))
        );
        // a best-effort writer has no send window (/clock)
        assert_eq!(
            topic_policies("publisher", &mas_msgs::qos::clock()).resource_limits(),
            None
        );
    }

    #[test]
    fn nice_values_from_0_to_19_and_a_clear_error_for_the_rest() {
        assert_eq!(parse_nice("19"), Ok(19));
        assert_eq!(parse_nice(" 0 "), Ok(0));
        for bad in ["20", "-1", "low", ""] {
            assert_eq!(
                parse_nice(bad),
                Err(format!("expected a nice value from 0 to 19, got '{bad}'"))
            );
        }
        // a Yielder at 0 never touches the threads
        let mut y = Yielder::new(0);
        y.caught_up();
        for _ in 0..Yielder::BEHIND {
            y.took_queued();
        }
        assert_eq!((y.lowered_times, y.raised_times), (0, 0));
    }

    #[test]
    fn a_yielder_lowers_its_own_thread_while_caught_up_and_raises_it_when_behind() {
        // in a thread of its own: nice is per thread, the test harness's threads stay as they are
        std::thread::spawn(|| {
            // SAFETY: gettid has no arguments; getpriority reads only its integer arguments
            let nice = || unsafe { libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t) };
            let mut y = Yielder::new(7);
            if !may_raise_back() {
                // this process could not come back: it never lowers itself
                y.caught_up();
                assert_eq!((nice(), y.lowered_times), (0, 0));
                return;
            }
            y.caught_up();
            assert_eq!((nice(), y.lowered_times), (7, 1));
            for _ in 1..Yielder::BEHIND {
                y.took_queued();
            }
            assert_eq!(nice(), 7, "one short of BEHIND: still down");
            y.took_queued();
            assert_eq!((nice(), y.raised_times), (0, 1), "behind: back to 0");
            y.caught_up();
            assert_eq!((nice(), y.lowered_times), (7, 2));
        })
        .join()
        .unwrap();
    }
}
