//! Waiting for discovery: "this publisher has at least k matched
//! subscriptions", "this subscription has a matched publisher", for a list of
//! topics, with a timeout whose error says exactly what is missing.
//!
//! What ros2-client 0.12 exposes (DDS backend):
//! - `Publisher::get_subscription_count(&node)` /
//!   `Subscription::get_publisher_count(&node)`: matched endpoints of this
//!   very writer/reader, QoS-compatible ones only, those of this participant
//!   included: the participant's matched endpoints, kept by RustDDS's event
//!   loop (vendor/rustdds patch 18, vendor/ros2-client patch 7), which miss
//!   no match even when the participant's status channel drops events.
//! - `Publisher::wait_for_subscription(&node)` /
//!   `Subscription::wait_for_publisher(&node)`: futures for "at least one",
//!   no timeout, no count; ready at once if already matched.
//! - `Node::subscription_count(topic)` / `Node::publisher_count(topic)`:
//!   remote readers/writers *discovered* on a topic name (SEDP), matched or
//!   not (e.g. with incompatible QoS). Used here to explain failures.
//! - `Node::status_receiver()`: async channel of `NodeEvent`s (graph changes);
//!   used here only as a wake-up, with polling as a fallback.
//!
//! RustDDS per-endpoint `PublicationMatched`/`SubscriptionMatched` statuses
//! exist but ros2-client's `Publisher`/`Subscription` do not expose their
//! DataWriter/DataReader.

use std::{
    fmt,
    time::{Duration, Instant},
};

use ros2_client::{dds::rustdds::GUID, Node, Publisher, Subscription};
use serde::Serialize;

/// How often matched counts are re-read when no graph event wakes us.
pub const POLL_INTERVAL: Duration = Duration::from_millis(25);

/// Which end of a topic the local endpoint is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// A local publisher waiting for remote subscriptions.
    Publisher,
    /// A local subscription waiting for remote publishers.
    Subscription,
}

/// Anything that can report its matched remote endpoints.
pub trait Matched {
    fn side(&self) -> Side;
    /// Matched endpoints; `node` must be the node that created `self`.
    fn matched_count(&self, node: &Node) -> usize;
    /// The endpoint's DDS GUID.
    fn guid(&self) -> GUID;
}

impl<M: Serialize> Matched for Publisher<M> {
    fn side(&self) -> Side {
        Side::Publisher
    }
    fn matched_count(&self, node: &Node) -> usize {
        self.get_subscription_count(node)
    }
    fn guid(&self) -> GUID {
        Publisher::guid(self)
    }
}

impl<M: 'static> Matched for Subscription<M> {
    fn side(&self) -> Side {
        Side::Subscription
    }
    fn matched_count(&self, node: &Node) -> usize {
        self.get_publisher_count(node)
    }
    fn guid(&self) -> GUID {
        Subscription::guid(self)
    }
}

/// One thing to wait for.
pub struct Requirement<'a> {
    /// Fully qualified topic name of the endpoint (as it was created with).
    pub topic: String,
    /// Matched remote endpoints needed.
    pub min_matched: usize,
    /// Nodes expected on the other end, for the error message.
    pub peers: Vec<String>,
    endpoint: &'a (dyn Matched + Sync),
}

impl<'a> Requirement<'a> {
    /// `endpoint` (a `Publisher` or `Subscription` created on `topic`) needs
    /// at least `min_matched` matched remote endpoints.
    pub fn new(endpoint: &'a (dyn Matched + Sync), topic: impl Into<String>, min_matched: usize) -> Self {
        Requirement {
            topic: topic.into(),
            min_matched,
            peers: Vec::new(),
            endpoint,
        }
    }

    /// Names the nodes expected on the other end (only used in messages).
    pub fn peers<S: Into<String>>(mut self, peers: impl IntoIterator<Item = S>) -> Self {
        self.peers = peers.into_iter().map(Into::into).collect();
        self
    }
}

impl fmt::Debug for Requirement<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Requirement")
            .field("topic", &self.topic)
            .field("side", &self.endpoint.side())
            .field("min_matched", &self.min_matched)
            .field("peers", &self.peers)
            .finish()
    }
}

/// State of one requirement at one moment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MatchStatus {
    pub topic: String,
    pub side: Side,
    pub required: usize,
    /// QoS-compatible matched remote endpoints.
    pub matched: usize,
    /// Remote endpoints of the other kind discovered on the topic name.
    pub discovered: usize,
    pub peers: Vec<String>,
}

impl MatchStatus {
    pub fn is_met(&self) -> bool {
        self.matched >= self.required
    }
}

impl fmt::Display for MatchStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (me, them) = match self.side {
            Side::Publisher => ("publisher", "subscriptions"),
            Side::Subscription => ("subscription", "publishers"),
        };
        write!(
            f,
            "{}: {me} has {} matched {them}, expected at least {}",
            self.topic, self.matched, self.required
        )?;
        if !self.peers.is_empty() {
            write!(f, " (from {})", self.peers.join(", "))?;
        }
        if self.discovered > self.matched {
            write!(
                f,
                "; {} {them} discovered on the topic but not matched (incompatible QoS?)",
                self.discovered - self.matched
            )?;
        } else if self.discovered == 0 {
            write!(f, "; no {them} discovered on the topic")?;
        }
        Ok(())
    }
}

/// Discovery did not complete.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DiscoveryError {
    #[error("node '{node}' has no running Spinner, whose graph events wake the wait; call spawn_spinner first")]
    NoSpinner { node: String },
    #[error("node '{node}': discovery timed out after {:.1} s; missing: {}", waited.as_secs_f64(), list(missing))]
    Timeout {
        node: String,
        waited: Duration,
        /// The requirements not met at the deadline.
        missing: Vec<MatchStatus>,
    },
}

fn list(v: &[MatchStatus]) -> String {
    v.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
}

/// Whom local endpoint `local` of `ctx`'s participant is matched with now, by node name (a
/// participant that announced none by its GUID prefix): what a node says of an input that
/// stopped coming, to tell a reader that lost its writer from a writer that stopped sending.
pub fn matched_nodes(ctx: &ros2_client::Context, prov: &crate::provenance::Provenance, local: GUID) -> String {
    let remote: Vec<[u8; 12]> = ctx
        .domain_participant()
        .matched_endpoints()
        .of(local)
        .into_iter()
        .map(|g| {
            let mut p = [0; 12];
            p.copy_from_slice(g.prefix.as_ref());
            p
        })
        .collect();
    name_matches(&remote, &prov.announced())
}

/// [`matched_nodes`]' text for the matched endpoints' GUID prefixes (one per endpoint).
fn name_matches(
    remote: &[[u8; 12]],
    announced: &std::collections::HashMap<[u8; 12], crate::provenance::Announced>,
) -> String {
    if remote.is_empty() {
        return "matched with no remote endpoint".into();
    }
    let names: Vec<String> = remote
        .iter()
        .map(|p| crate::provenance::participant_name(announced, p))
        .collect();
    format!("matched with {} remote endpoint(s): {}", names.len(), names.join(", "))
}

/// Reads the current state of each requirement. Needs a running Spinner.
pub fn match_status(node: &Node, reqs: &[Requirement<'_>]) -> Vec<MatchStatus> {
    reqs.iter()
        .map(|r| {
            let side = r.endpoint.side();
            let discovered = match side {
                Side::Publisher => node.subscription_count(&r.topic),
                Side::Subscription => node.publisher_count(&r.topic),
            };
            let matched = r.endpoint.matched_count(node);
            MatchStatus {
                topic: r.topic.clone(),
                side,
                required: r.min_matched,
                matched,
                // with the endpoints of this participant, which discovery does not list
                discovered: discovered.max(matched),
                peers: r.peers.clone(),
            }
        })
        .collect()
}

/// Waits until every requirement is met, or `timeout` passes. Needs the
/// node's Spinner running ([`crate::node::spawn_spinner`]) and a tokio
/// runtime.
pub async fn wait_for_matches(node: &Node, reqs: &[Requirement<'_>], timeout: Duration) -> Result<(), DiscoveryError> {
    let start = Instant::now();
    let deadline = start + timeout;
    let mut events = node.status_receiver();
    if events.is_none() {
        return Err(DiscoveryError::NoSpinner {
            node: node.fully_qualified_name(),
        });
    }
    loop {
        let status = match_status(node, reqs);
        if status.iter().all(MatchStatus::is_met) {
            tracing::debug!(
                node = %node.fully_qualified_name(),
                waited_ms = start.elapsed().as_millis() as u64,
                "discovery complete"
            );
            return Ok(());
        }
        let now = Instant::now();
        if now >= deadline {
            return Err(DiscoveryError::Timeout {
                node: node.fully_qualified_name(),
                waited: now - start,
                missing: status.into_iter().filter(|s| !s.is_met()).collect(),
            });
        }
        let wake = tokio::time::Instant::from_std(deadline.min(now + POLL_INTERVAL));
        let closed = match events.as_ref() {
            Some(rx) => tokio::select! {
                r = rx.recv() => r.is_err(),
                _ = tokio::time::sleep_until(wake) => false,
            },
            None => {
                tokio::time::sleep_until(wake).await;
                false
            }
        };
        if closed {
            // Spinner gone; keep polling until the deadline.
            events = None;
        }
    }
}

/// Shorthand: `publisher` on `topic` needs `k` matched subscriptions.
pub async fn wait_for_subscribers<M: Serialize + Sync>(
    node: &Node,
    publisher: &Publisher<M>,
    topic: &str,
    k: usize,
    timeout: Duration,
) -> Result<(), DiscoveryError> {
    wait_for_matches(node, &[Requirement::new(publisher, topic, k)], timeout).await
}

/// Shorthand: `subscription` on `topic` needs `k` matched publishers.
pub async fn wait_for_publishers<M: Sync + 'static>(
    node: &Node,
    subscription: &Subscription<M>,
    topic: &str,
    k: usize,
    timeout: Duration,
) -> Result<(), DiscoveryError> {
    wait_for_matches(node, &[Requirement::new(subscription, topic, k)], timeout).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matched_endpoints_are_named_by_their_nodes_or_participants() {
        let ann = std::collections::HashMap::from([(
            [3; 12],
            crate::provenance::Announced {
                nodes: vec!["/follower_3".into()],
                readers: vec![],
                writers: vec![],
            },
        )]);
        assert_eq!(name_matches(&[], &ann), "matched with no remote endpoint");
        assert_eq!(
            name_matches(&[[3; 12], [0xab; 12]], &ann),
            "matched with 2 remote endpoint(s): /follower_3, participant abababababababababababab"
        );
    }

    #[test]
    fn status_text() {
        let s = MatchStatus {
            topic: "/follower_1/control".into(),
            side: Side::Subscription,
            required: 1,
            matched: 0,
            discovered: 0,
            peers: vec!["/follower_1".into()],
        };
        assert_eq!(
            s.to_string(),
            "/follower_1/control: subscription has 0 matched publishers, expected at least 1 (from /follower_1); no publishers discovered on the topic"
        );
        let s2 = MatchStatus {
            topic: "/leader/state".into(),
            side: Side::Publisher,
            required: 2,
            matched: 1,
            discovered: 2,
            peers: vec![],
        };
        let e = DiscoveryError::Timeout {
            node: "/plant".into(),
            waited: Duration::from_millis(1500),
            missing: vec![s, s2],
        };
        let text = e.to_string();
        assert!(
            text.starts_with("node '/plant': discovery timed out after 1.5 s; missing: /follower_1/control"),
            "{text}"
        );
        assert!(text.contains("/leader/state: publisher has 1 matched subscriptions, expected at least 2; 1 subscriptions discovered on the topic but not matched (incompatible QoS?)"), "{text}");
    }
}
