//! The node skeleton every node of a run stands on (leader, followers, plant, recorder): the
//! DDS context from the environment, one node with its publishers and subscriptions, the
//! spinner, the discovery wait, receiving with a deadline, and the shutdown.
//!
//! ```text
//! let mut rt = NodeRuntime::create(&settings)?;        // or NodeRuntime::new(ctx, node)
//! let p = rt.publisher::<AgentState>(topic, &qos)?;    // ... every entity first
//! rt.discover(&[Requirement::new(&p, topic, 1)], t).await?;  // spinner, then matches
//! loop { match next_before(&mut stream, deadline).await? { Some(item) => .., None => .. } }
//! rt.shutdown(LINGER, (p,)).await?;     // acknowledged (<= LINGER), drop the entities, the node
//! ```

use std::time::Duration;

use futures::{FutureExt, Stream, StreamExt};
use ros2_client::{Context, Node, Publisher, QosProfile, Subscription};

use crate::discovery::{wait_for_matches, Requirement};
use crate::exit::{Closed, RunError};
use crate::node::{create_node, create_publisher, create_subscription, spawn_spinner, NodeSettings, SpinnerHandle};
use crate::observers::{self, Need, Waited, Writer};
use crate::provenance::Provenance;
use crate::timing::TimingSpec;
use mas_msgs::msg::RosMessageType;

/// How long a node keeps its DDS participant after its last publication at most, waiting for
/// every reliable reader (the recorder, rclpy tools, bags) to acknowledge the final samples.
pub const LINGER: Duration = Duration::from_millis(1500);

/// How long [`NodeRuntime::shutdown`] waits for the spinner to stop.
const SPINNER_STOP: Duration = Duration::from_secs(2);

/// The [`Provenance`] of the nodes of one process, once the first of them started.
pub type SharedProvenance = std::sync::Arc<std::sync::Mutex<Option<Provenance>>>;

/// One node of one process, from start-up to shutdown. Errors are what a node exits with
/// ([`RunError`]: they name the node, topic and type).
pub struct NodeRuntime {
    pub ctx: Context,
    pub node: Node,
    spinner: Option<SpinnerHandle>,
    provenance: Option<Provenance>,
    /// The provenance the nodes of this process share, made by the first of them to start.
    shared_provenance: Option<SharedProvenance>,
    /// A node restarted into a running run (`launch.sh --restart`): its start-up waits
    /// ([`Self::discover`], [`Self::wait_for_observers`]) do not fail when they time out, they
    /// warn and let the node go on. Its peers may be dead at that moment (two nodes killed
    /// together): the lockstep protocol waits for them as for any absent source
    /// (`timing.absent_timeout_s`), and a first start that cannot find its peers still fails.
    pub rejoining: bool,
}

impl NodeRuntime {
    /// The DDS context of this process (`ROS_DOMAIN_ID`, discovery range, `ROS_SECURITY_*` with
    /// `enclave`): made first when the node itself needs it to be created (parameters with
    /// validators).
    pub fn context(enclave: Option<&str>) -> Result<Context, RunError> {
        Ok(crate::domain::context_from_env(enclave)?)
    }

    /// A node made on `ctx` (by [`Self::context`]).
    pub fn new(ctx: Context, node: Node) -> NodeRuntime {
        NodeRuntime {
            ctx,
            node,
            spinner: None,
            provenance: None,
            shared_provenance: None,
            rejoining: false,
        }
    }

    /// The context, and a node from `settings` on it.
    pub fn create(settings: &NodeSettings) -> Result<NodeRuntime, RunError> {
        let ctx = Self::context(settings.enclave.as_deref())?;
        let node = create_node(&ctx, settings)?;
        Ok(Self::new(ctx, node))
    }

    /// A publisher of `M` on `topic` (the project's writer window, [`create_publisher`]).
    pub fn publisher<M: RosMessageType>(&mut self, topic: &str, qos: &QosProfile) -> Result<Publisher<M>, RunError> {
        Ok(create_publisher(&self.ctx, &mut self.node, topic, qos)?)
    }

    /// A subscription to `M` on `topic`.
    pub fn subscription<M: RosMessageType>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<Subscription<M>, RunError> {
        Ok(create_subscription(&self.ctx, &mut self.node, topic, qos)?)
    }

    /// Starts the spinner, once every entity exists (a node that waits for no one: the
    /// recorder). Idempotent.
    pub fn start(&mut self) -> Result<(), RunError> {
        if self.provenance.is_none() {
            self.provenance = Some(match &self.shared_provenance {
                None => Provenance::start(&self.ctx, &mut self.node)?,
                Some(shared) => {
                    let mut slot = shared.lock().unwrap();
                    match slot.as_ref() {
                        Some(first) => first.for_another_node(),
                        None => {
                            let p = Provenance::start(&self.ctx, &mut self.node)?;
                            *slot = Some(p.for_another_node());
                            p
                        }
                    }
                }
            });
        }
        if self.spinner.is_none() {
            self.spinner = Some(spawn_spinner(&mut self.node)?);
        }
        Ok(())
    }

    /// This node shares its process's [`Provenance`] (one `ros_discovery_info` reader per
    /// participant): the first node of `shared` to start makes it. Call before [`Self::start`].
    pub fn share_provenance(&mut self, shared: SharedProvenance) {
        self.shared_provenance = Some(shared);
    }

    /// Who owns which writer ([`crate::provenance`]); there once [`Self::start`] ran.
    pub fn provenance(&self) -> Result<&Provenance, RunError> {
        self.provenance
            .as_ref()
            .ok_or_else(|| RunError::Internal("the node runtime was not started".into()))
    }

    /// [`Self::start`], then waits until every requirement is met; the time-out names what is
    /// missing.
    pub async fn discover(&mut self, reqs: &[Requirement<'_>], timeout: Duration) -> Result<(), RunError> {
        self.start()?;
        let r = wait_for_matches(&self.node, reqs, timeout)
            .await
            .map_err(RunError::from);
        self.lenient(r, ())
    }

    /// `r`, or for a [rejoining](Self::rejoining) node `Ok(otherwise)` with a warning.
    fn lenient<T>(&self, r: Result<T, RunError>, otherwise: T) -> Result<T, RunError> {
        match r {
            Err(e) if self.rejoining => {
                tracing::warn!("rejoining the run without them (the run waits for absent peers): {e}");
                Ok(otherwise)
            }
            r => r,
        }
    }

    /// Before the first sample: waits until this node's `writers` have matched every
    /// subscription of the participants already there, the run's readers in `needs` and the
    /// subscriptions from outside the run that `timing` asks for ([`crate::observers`]).
    /// [`Self::start`] first.
    pub async fn wait_for_observers(
        &mut self,
        writers: &[Writer<'_>],
        needs: &[Need],
        run_nodes: &[String],
        timing: &TimingSpec,
    ) -> Result<Waited, RunError> {
        self.start()?;
        let prov = self.provenance()?;
        let r = observers::wait_for_observers(
            &self.ctx,
            &self.node,
            prov,
            writers,
            needs,
            run_nodes,
            timing.observer_wait(),
            timing.discovery_timeout(),
        )
        .await
        .map_err(RunError::from);
        self.lenient(r, Waited::default())
    }

    /// Shutdown, in the one order that loses nothing: waits (at most `linger`) until every
    /// matched reliable subscription has acknowledged everything the publishers among
    /// `entities` wrote, so the recorder, rclpy tools and bags have the last samples repaired if
    /// they were lost; drops `entities` (the node's publishers and subscriptions, as one value,
    /// a `Vec`, an `Option` or a tuple), then stops the spinner and drops the node before the
    /// context, so peers hear that it leaves.
    pub async fn shutdown<E: Entities>(self, linger: Duration, entities: E) -> Result<(), RunError> {
        let mut writers = Vec::new();
        entities.writers(&mut writers);
        if acknowledged(&writers, linger).await.is_none() {
            tracing::warn!(
                linger_s = linger.as_secs_f64(),
                "leaving before every reliable subscription acknowledged our last samples"
            );
        }
        drop(writers);
        drop(entities);
        match self.spinner {
            Some(s) => Ok(s.shutdown(self.node, SPINNER_STOP).await?),
            None => Ok(()),
        }
    }
}

/// A writer whose reliable subscriptions acknowledge what it wrote (a [`Publisher`]).
pub trait Acknowledge: Sync {
    /// Resolves once every matched reliable subscription acknowledged every sample so far.
    fn acknowledged(&self) -> futures::future::BoxFuture<'_, ()>;
}

impl<M: serde::Serialize + Sync> Acknowledge for Publisher<M> {
    fn acknowledged(&self) -> futures::future::BoxFuture<'_, ()> {
        async move {
            // an error means the writer is gone: nothing left to wait for
            let _ = self.wait_for_acknowledgments().await;
        }
        .boxed()
    }
}

/// How long a finished node waits at most for the record to acknowledge the samples it keeps
/// (measurements, the leader's states, controller states), before [`LINGER`] for the rest: the
/// recorder runs niced and on a loaded host a few hundred steps behind, and what it has not
/// acknowledged dies with the writer (seen: the last 8 leader states of a secured run). A
/// killed reader, which never acknowledges, costs this once at the end.
pub const RECORD_LINGER: Duration = Duration::from_secs(10);

/// Waits at most [`RECORD_LINGER`] until `writers` (of what the record keeps) are
/// acknowledged; warns, naming `what`, if they were not.
pub async fn linger_for_record(writers: &[&dyn Acknowledge], what: &str) {
    if acknowledged(writers, RECORD_LINGER).await.is_none() {
        tracing::warn!(
            linger_s = RECORD_LINGER.as_secs_f64(),
            "not every reader acknowledged our last {what} (the recorder's among them)"
        );
    }
}

/// Waits at most `limit` until every one of `writers` is acknowledged ([`Acknowledge`]): how
/// long it took, or `None` after `limit`.
pub async fn acknowledged(writers: &[&dyn Acknowledge], limit: Duration) -> Option<Duration> {
    let began = std::time::Instant::now();
    let all = futures::future::join_all(writers.iter().map(|w| w.acknowledged()));
    tokio::time::timeout(limit, all).await.ok().map(|_| began.elapsed())
}

/// What [`NodeRuntime::shutdown`] drops: it finds the publishers among them.
pub trait Entities {
    /// Adds the publishers in `self` to `out`.
    fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>);
}

impl<M: serde::Serialize + Sync> Entities for Publisher<M> {
    fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>) {
        out.push(self);
    }
}

impl<M> Entities for Subscription<M> {
    fn writers<'a>(&'a self, _: &mut Vec<&'a dyn Acknowledge>) {}
}

impl<T: Entities> Entities for &T {
    fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>) {
        (**self).writers(out);
    }
}

impl<T: Entities> Entities for Vec<T> {
    fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>) {
        self.iter().for_each(|e| e.writers(out));
    }
}

impl<T: Entities> Entities for Option<T> {
    fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>) {
        if let Some(e) = self {
            e.writers(out);
        }
    }
}

macro_rules! tuple_entities {
    ($($t:ident . $i:tt),*) => {
        impl<$($t: Entities),*> Entities for ($($t,)*) {
            #[allow(unused_variables)]
            fn writers<'a>(&'a self, out: &mut Vec<&'a dyn Acknowledge>) {
                $(self.$i.writers(out);)*
            }
        }
    };
}
tuple_entities!();
tuple_entities!(A.0);
tuple_entities!(A.0, B.1);
tuple_entities!(A.0, B.1, C.2);
tuple_entities!(A.0, B.1, C.2, D.3);
tuple_entities!(A.0, B.1, C.2, D.3, E.4);
tuple_entities!(A.0, B.1, C.2, D.3, E.4, F.5);

/// Receives with a deadline: the next item of `stream` if it comes before `deadline`, `None`
/// once the deadline has passed. [`Closed`] when every subscription behind `stream` has closed.
pub async fn next_before<S: Stream + Unpin>(
    stream: &mut S,
    deadline: tokio::time::Instant,
) -> Result<Option<S::Item>, Closed> {
    match tokio::time::timeout_at(deadline, stream.next()).await {
        Ok(Some(item)) => Ok(Some(item)),
        Ok(None) => Err(Closed),
        Err(_) => Ok(None),
    }
}

/// Hands every item that has already arrived on `stream` to `take`, without waiting (after a
/// deadline: what came meanwhile still counts).
pub fn drain_ready<S: Stream + Unpin>(stream: &mut S, mut take: impl FnMut(S::Item)) {
    while let Some(Some(item)) = stream.next().now_or_never() {
        take(item);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::time::Instant;

    #[tokio::test]
    async fn a_deadline_gives_what_came_before_it_then_none() {
        let (tx, rx) = futures::channel::mpsc::unbounded::<u32>();
        let mut rx = rx;
        tx.unbounded_send(1).unwrap();
        let deadline = Instant::now() + Duration::from_millis(10);
        assert_eq!(next_before(&mut rx, deadline).await, Ok(Some(1)));
        assert_eq!(
            next_before(&mut rx, deadline).await,
            Ok(None),
            "nothing more before the deadline"
        );
        tx.unbounded_send(2).unwrap();
        tx.unbounded_send(3).unwrap();
        let mut got = Vec::new();
        drain_ready(&mut rx, |v| got.push(v));
        assert_eq!(got, vec![2, 3]);
        drop(tx);
        assert_eq!(
            next_before(&mut rx, Instant::now() + Duration::from_secs(1)).await,
            Err(Closed)
        );
        assert_eq!(Closed.to_string(), "all subscriptions closed");
    }
}
