//! Writers are who they claim, in plain runs: a sample counts only if its writer belongs to the
//! node that owns the topic (`/follower_k/state` to `/follower_k`, ...).
//!
//! Every ROS 2 participant announces its nodes and their writers on `ros_discovery_info`
//! (`rmw_dds_common/ParticipantEntitiesInfo`, reliable, transient local). [`Provenance`] reads
//! it into a map writer gid -> node name, and [`Gate`] checks every received sample's writer
//! (`MessageInfo::publisher_gid`) against it:
//! - the owner's writer: passed on;
//! - another node's writer: rejected, counted as `foreign writer (node /x)`;
//! - a writer nobody announced yet: held until an announcement says whose it is, since a
//!   genuine writer's samples can overtake its node's announcement (a restarted node's replay
//!   of a thousand steps does, and on a loaded host the announcement can take seconds). No
//!   clock decides: a queue holds at most [`Provenance::room`] samples, beyond that the oldest
//!   is rejected as `unannounced writer`, and so is what is still held when the gate is
//!   dropped (its node ends).
//!
//! A writer stays its node's after a later announcement no longer lists it (the node dropped
//! it, at shutdown say): its last samples can be read after that announcement.
//!
//! An announcement counts only for its own participant: the participant gid it names and every
//! writer gid in it must carry the GUID prefix of the DDS writer that sent it. Two participants
//! that claim one node name are reported (a restarted node does this until its old participant
//! is gone). What this cannot stop: a forger that announces itself as the owner's node name on
//! a participant of its own (reported as a second claim, but accepted); only DDS Security
//! (authenticated participants, permissions) stops that.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context as TaskContext, Poll};
use std::time::{Duration, Instant};

use futures::{Stream, StreamExt};
use ros2_client::{Gid, MessageInfo, Node};
use serde::{Deserialize, Serialize};

use mas_msgs::validate::Rejections;

use crate::node::NodeError;

/// A failure to create the `ros_discovery_info` subscription of node `name`.
fn entity_error(name: &str, source: ros2_client::CreateError) -> NodeError {
    NodeError::Entity {
        what: "subscription",
        topic: "ros_discovery_info".into(),
        type_name: "rmw_dds_common/msg/ParticipantEntitiesInfo".into(),
        node: name.to_owned(),
        source,
    }
}

/// How often held samples are looked at again.
const RECHECK: Duration = Duration::from_millis(20);

/// At least this many samples are held per subscription ([`Provenance::room_for_replay`]); beyond,
/// the oldest is rejected.
pub const HOLD_MAX: usize = 1024;

/// `rmw_dds_common/msg/NodeEntitiesInfo`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NodeEntitiesInfo {
    pub node_namespace: String,
    pub node_name: String,
    pub reader_gid_seq: Vec<Gid>,
    pub writer_gid_seq: Vec<Gid>,
}

/// `rmw_dds_common/msg/ParticipantEntitiesInfo`, as it is on the wire.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ParticipantEntitiesInfo {
    pub gid: Gid,
    pub node_entities_info_seq: Vec<NodeEntitiesInfo>,
}

/// The first 12 bytes of a gid: its participant.
pub(crate) fn prefix(g: &Gid) -> [u8; 12] {
    let mut p = [0; 12];
    p.copy_from_slice(&g.as_bytes()[..12]);
    p
}

/// A participant by the nodes it announced ("/follower_3"), or by its GUID prefix in hex if it
/// announced none.
pub(crate) fn participant_name(announced: &HashMap<[u8; 12], Announced>, p: &[u8; 12]) -> String {
    match announced.get(p) {
        Some(a) if !a.nodes.is_empty() => a.nodes.join("+"),
        _ => format!("participant {}", hex(p)),
    }
}

/// A GUID prefix in hex.
pub(crate) fn hex(p: &[u8; 12]) -> String {
    p.iter().map(|b| format!("{b:02x}")).collect()
}

fn fqn(ns: &str, name: &str) -> String {
    if ns.ends_with('/') {
        format!("{ns}{name}")
    } else {
        format!("{ns}/{name}")
    }
}

/// Who owns which writer, as announced.
#[derive(Debug, Default)]
pub struct Registry {
    owner: HashMap<Gid, String>,
    /// Per participant, what it announced last (replaced by each new announcement).
    by_participant: HashMap<[u8; 12], Announced>,
    /// Per node name, the participants that claim it.
    claims: BTreeMap<String, BTreeSet<[u8; 12]>>,
    /// Names claimed by more than one participant, with how many.
    pub duplicate_names: BTreeMap<String, usize>,
    /// Announcements refused (they named another participant's entities).
    pub refused: u64,
    /// Announcements filed, per participant.
    filed: HashMap<[u8; 12], u64>,
}

/// What one participant announced last: its nodes (fully qualified names) and their readers
/// and writers.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Announced {
    pub nodes: Vec<String>,
    pub readers: Vec<Gid>,
    pub writers: Vec<Gid>,
}

/// What a sample's writer is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    Owner,
    Foreign(String),
    Unannounced,
}

impl Registry {
    /// Files an announcement sent by the DDS writer `sender`. Refused (and counted) when it
    /// names another participant, or writers of another participant.
    pub fn announce(&mut self, info: &ParticipantEntitiesInfo, sender: &Gid) -> bool {
        let p = prefix(sender);
        let own = prefix(&info.gid) == p
            && info
                .node_entities_info_seq
                .iter()
                .all(|n| n.writer_gid_seq.iter().chain(&n.reader_gid_seq).all(|w| prefix(w) == p));
        if !own {
            self.refused += 1;
            tracing::warn!(
                participant = ?info.gid,
                sender = ?sender,
                "ros_discovery_info names entities of another participant: ignored"
            );
            return false;
        }
        // A writer the participant no longer lists keeps its owner: its node dropped it, but
        // its last samples (acknowledged, not yet read) may still be in our readers (seen: the
        // recorder rejected a follower's last ControllerState, read after the announcement
        // that the follower had dropped its writers at shutdown).
        self.by_participant.remove(&p);
        for set in self.claims.values_mut() {
            set.remove(&p);
        }
        let mut announced = Announced::default();
        for n in &info.node_entities_info_seq {
            let name = fqn(&n.node_namespace, &n.node_name);
            for w in &n.writer_gid_seq {
                self.owner.insert(*w, name.clone());
                announced.writers.push(*w);
            }
            announced.readers.extend(&n.reader_gid_seq);
            announced.nodes.push(name.clone());
            let set = self.claims.entry(name.clone()).or_default();
            set.insert(p);
            if set.len() > 1 {
                let seen = self.duplicate_names.entry(name.clone()).or_insert(0);
                if set.len() > *seen {
                    *seen = set.len();
                    tracing::warn!(node = %name, participants = set.len(), "more than one participant claims node {name}");
                }
            }
        }
        let filed = self.filed.entry(p).or_default();
        if *filed == 0 {
            tracing::info!(participant = ?info.gid, nodes = ?announced.nodes, "a participant announced its nodes");
        }
        *filed += 1;
        self.by_participant.insert(p, announced);
        true
    }

    /// Why `writer` is unannounced, for the log: what its participant announced, if anything.
    pub fn explain(&self, writer: &Gid) -> String {
        let p = prefix(writer);
        match self.by_participant.get(&p) {
            Some(a) => format!(
                "its participant announced {} time(s), last nodes {:?} with {} writer(s), not this one",
                self.filed.get(&p).copied().unwrap_or(0),
                a.nodes,
                a.writers.len()
            ),
            None => format!(
                "its participant announced nothing ({} participant(s) did)",
                self.by_participant.len()
            ),
        }
    }

    /// Per participant (GUID prefix), what it announced last.
    pub fn announced(&self) -> HashMap<[u8; 12], Announced> {
        self.by_participant.clone()
    }

    /// Whether `writer` belongs to node `expected`.
    pub fn verdict(&self, writer: &Gid, expected: &str) -> Verdict {
        match self.owner.get(writer) {
            Some(n) if n == expected => Verdict::Owner,
            Some(n) => Verdict::Foreign(n.clone()),
            None => Verdict::Unannounced,
        }
    }
}

/// The writer map of one node, kept up to date by a task reading `ros_discovery_info`.
#[derive(Clone, Debug)]
pub struct Provenance {
    registry: Arc<Mutex<Registry>>,
    /// Bumped by every announcement filed: held samples are looked at again only then.
    generation: Arc<AtomicU64>,
    /// What the gates rejected (merged into the node's own counts at the end).
    pub rejections: Arc<Mutex<Rejections>>,
    /// Samples held for an announcement and then passed: how many, and the longest wait [ms].
    pub held: Arc<Mutex<(u64, f64)>>,
    /// How many samples a gate holds ([`Provenance::room_for_replay`]).
    room: Arc<std::sync::atomic::AtomicUsize>,
}

impl Provenance {
    /// Subscribes `node` to `ros_discovery_info` (transient local: the announcements made
    /// before we joined too) and spawns the task that files them (call inside the runtime).
    pub fn start(ctx: &ros2_client::Context, node: &mut Node) -> Result<Provenance, NodeError> {
        use ros2_client::dds::rustdds::{QosPolicies, TopicKind};
        use ros2_client::qos::{Durability, History, WhenFull};
        let qos = ros2_client::QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Wait(Duration::ZERO))
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: 1000 });
        let policies = QosPolicies::from(&qos);
        let name = node.fully_qualified_name();
        let topic = ctx
            .domain_participant()
            .create_topic(
                "ros_discovery_info".to_string(),
                "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_".to_string(),
                &policies,
                TopicKind::NoKey,
            )
            .map_err(|e| entity_error(&name, e.into()))?;
        let sub = node
            .create_subscription::<ParticipantEntitiesInfo>(&topic, Some(qos))
            .map_err(|e| entity_error(&name, e))?;
        let p = Provenance {
            registry: Arc::default(),
            generation: Arc::default(),
            rejections: Arc::default(),
            held: Arc::default(),
            room: Arc::new(HOLD_MAX.into()),
        };
        let registry = p.registry.clone();
        let generation = p.generation.clone();
        tokio::spawn(async move {
            let s = sub.async_stream();
            futures::pin_mut!(s);
            while let Some(r) = s.next().await {
                match r {
                    Ok((info, mi)) => {
                        registry.lock().unwrap().announce(&info, &mi.publisher_gid());
                        generation.fetch_add(1, Ordering::Release);
                    }
                    Err(e) => tracing::warn!("undecodable ros_discovery_info sample: {e:?}"),
                }
            }
        });
        Ok(p)
    }

    /// Another node's view of the same registry (the nodes of one process, `--per-process`):
    /// one `ros_discovery_info` reader per participant, each node's own rejection counts.
    pub fn for_another_node(&self) -> Provenance {
        Provenance {
            registry: self.registry.clone(),
            generation: self.generation.clone(),
            rejections: Arc::default(),
            held: Arc::default(),
            room: Arc::new(self.room().into()),
        }
    }

    /// A provenance with a given registry (tests).
    pub fn with_registry(r: Registry) -> Provenance {
        Provenance {
            registry: Arc::new(Mutex::new(r)),
            generation: Arc::default(),
            rejections: Arc::default(),
            held: Arc::default(),
            room: Arc::new(HOLD_MAX.into()),
        }
    }

    /// Gates made from now on hold up to `depth` + [`HOLD_MAX`] samples of unannounced
    /// writers: room for a restarted peer's journal (`timing.depth` steps, said again at once)
    /// and what it sends before its announcement is in.
    pub fn room_for_replay(&self, depth: usize) -> &Self {
        self.room.store(depth.saturating_add(HOLD_MAX), Ordering::Relaxed);
        self
    }

    /// How many samples of unannounced writers a gate holds.
    pub fn room(&self) -> usize {
        self.room.load(Ordering::Relaxed)
    }

    pub fn verdict(&self, writer: &Gid, expected: &str) -> Verdict {
        self.registry.lock().unwrap().verdict(writer, expected)
    }

    /// Per participant (GUID prefix), what it announced last.
    pub fn announced(&self) -> HashMap<[u8; 12], Announced> {
        self.registry.lock().unwrap().announced()
    }

    /// For a node's end-of-run report: samples rejected for their writer, names claimed twice.
    pub fn report(&self) -> serde_json::Value {
        let r = self.rejections.lock().unwrap();
        let (held, max_ms) = *self.held.lock().unwrap();
        serde_json::json!({
            "foreign_writers": r.matching("foreign writer") + r.matching("unannounced writer"),
            "duplicate_node_names": self.duplicate_names(),
            "held_then_passed": held,
            "longest_hold_ms": max_ms,
        })
    }

    /// Node names claimed by more than one participant, with how many.
    pub fn duplicate_names(&self) -> BTreeMap<String, usize> {
        self.registry.lock().unwrap().duplicate_names.clone()
    }

    /// `stream` (of a subscription to `topic`, owned by node `owner`) with only the owner's
    /// samples; undecodable samples pass (their node counts them).
    pub fn gate<'a, M, S>(&self, stream: S, topic: &str, owner: &str) -> Gate<'a, M>
    where
        S: Stream<Item = ros2_client::ReadResult<(M, MessageInfo)>> + Send + 'a,
        M: Send + 'a,
    {
        Gate {
            inner: stream.boxed(),
            provenance: self.clone(),
            topic: topic.to_string(),
            owner: owner.to_string(),
            held: VecDeque::new(),
            room: self.room(),
            tick: None,
            scanned: 0,
            explained: Default::default(),
        }
    }
}

type Item<M> = ros2_client::ReadResult<(M, MessageInfo)>;

/// A subscription's stream that passes only its owner's samples ([`Provenance::gate`]).
pub struct Gate<'a, M> {
    inner: futures::stream::BoxStream<'a, Item<M>>,
    provenance: Provenance,
    topic: String,
    owner: String,
    held: VecDeque<(Instant, M, MessageInfo)>,
    /// At most this many held ([`Provenance::room_for_replay`]).
    room: usize,
    tick: Option<Pin<Box<tokio::time::Sleep>>>,
    /// The registry generation the held samples were last looked at in.
    scanned: u64,
    /// Writers already explained in the log (once each, a flood has many).
    explained: std::collections::HashSet<Gid>,
}

impl<M> Gate<'_, M> {
    fn reject(&self, reason: &str) {
        self.provenance
            .rejections
            .lock()
            .unwrap()
            .reject_other(&self.topic, reason);
    }

    /// Rejects a held sample; says once per writer what its participant announced.
    fn reject_unannounced(&mut self, info: &MessageInfo) {
        let w = info.publisher_gid();
        if self.explained.insert(w) {
            let why = self.provenance.registry.lock().unwrap().explain(&w);
            tracing::warn!(topic = %self.topic, writer = ?w, "a writer no node claims: {why}");
        }
        self.reject("unannounced writer (no node claims it)");
    }

    /// The first held sample whose writer is now known to be the owner; drops the ones now
    /// known to be foreign.
    ///
    /// The queue is looked at only after a new announcement (a flood of unannounced samples
    /// costs O(1) per sample, not O(held)).
    fn release(&mut self) -> Option<(M, MessageInfo)> {
        let generation = self.provenance.generation.load(Ordering::Acquire);
        if generation == self.scanned {
            return None;
        }
        let mut i = 0;
        while i < self.held.len() {
            let (_, _, info) = &self.held[i];
            match self.provenance.verdict(&info.publisher_gid(), &self.owner) {
                Verdict::Owner => {
                    let (since, m, info) = self.held.remove(i).unwrap();
                    let mut h = self.provenance.held.lock().unwrap();
                    h.0 += 1;
                    h.1 = h.1.max(since.elapsed().as_secs_f64() * 1e3);
                    return Some((m, info));
                }
                Verdict::Foreign(n) => {
                    self.held.remove(i);
                    self.reject(&format!("foreign writer (node {n})"));
                }
                Verdict::Unannounced => i += 1,
            }
        }
        self.scanned = generation;
        None
    }
}

// held samples are plain values, never pinned
impl<M> Unpin for Gate<'_, M> {}

/// What is still held when the gate goes never passed: rejected, counted.
impl<M> Drop for Gate<'_, M> {
    fn drop(&mut self) {
        while let Some((_, _, info)) = self.held.pop_front() {
            self.reject_unannounced(&info);
        }
    }
}

impl<M> Stream for Gate<'_, M> {
    type Item = Item<M>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut TaskContext<'_>) -> Poll<Option<Item<M>>> {
        let this = &mut *self;
        loop {
            if !this.held.is_empty() {
                if let Some(s) = this.release() {
                    return Poll::Ready(Some(Ok(s)));
                }
            }
            match this.inner.poll_next_unpin(cx) {
                Poll::Ready(Some(Ok((m, info)))) => match this.provenance.verdict(&info.publisher_gid(), &this.owner) {
                    Verdict::Owner => return Poll::Ready(Some(Ok((m, info)))),
                    Verdict::Foreign(n) => this.reject(&format!("foreign writer (node {n})")),
                    Verdict::Unannounced => {
                        if this.held.len() >= this.room {
                            let (_, _, old) = this.held.pop_front().unwrap();
                            this.reject_unannounced(&old);
                        }
                        this.held.push_back((Instant::now(), m, info));
                    }
                },
                Poll::Ready(other) => return Poll::Ready(other),
                Poll::Pending => break,
            }
        }
        if this.held.is_empty() {
            this.tick = None;
            return Poll::Pending;
        }
        // look at the held samples again soon (an announcement wakes no one here)
        let tick = this.tick.get_or_insert_with(|| Box::pin(tokio::time::sleep(RECHECK)));
        if std::future::Future::poll(tick.as_mut(), cx).is_ready() {
            this.tick = None;
            cx.waker().wake_by_ref();
        }
        Poll::Pending
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Entity `entity` of a participant whose prefix is 12 bytes `participant` (tests).
    pub(crate) fn gid(participant: u8, entity: u8) -> Gid {
        let mut b = [0u8; 16];
        b[..12].fill(participant);
        b[15] = entity;
        Gid::from(b)
    }

    fn info(participant: u8, nodes: &[(&str, &[u8])]) -> ParticipantEntitiesInfo {
        ParticipantEntitiesInfo {
            gid: gid(participant, 0xc1),
            node_entities_info_seq: nodes
                .iter()
                .map(|(name, ws)| NodeEntitiesInfo {
                    node_namespace: "/".into(),
                    node_name: name.to_string(),
                    reader_gid_seq: vec![],
                    writer_gid_seq: ws.iter().map(|w| gid(participant, *w)).collect(),
                })
                .collect(),
        }
    }

    #[test]
    fn owners_foreigners_and_the_unannounced() {
        let mut r = Registry::default();
        assert!(r.announce(&info(1, &[("follower_2", &[3, 4])]), &gid(1, 0x02)));
        assert!(r.announce(&info(9, &[("forger", &[3])]), &gid(9, 0x02)));
        assert_eq!(r.verdict(&gid(1, 3), "/follower_2"), Verdict::Owner);
        assert_eq!(r.verdict(&gid(9, 3), "/follower_2"), Verdict::Foreign("/forger".into()));
        assert_eq!(r.verdict(&gid(7, 3), "/follower_2"), Verdict::Unannounced);
        // a new announcement of a participant replaces its old one; a writer it no longer
        // lists stays its node's (samples written before it was dropped still count)
        assert!(r.announce(&info(1, &[("follower_2", &[5])]), &gid(1, 0x02)));
        assert_eq!(r.verdict(&gid(1, 3), "/follower_2"), Verdict::Owner);
        assert_eq!(r.verdict(&gid(1, 5), "/follower_2"), Verdict::Owner);
        assert_eq!(r.announced()[&prefix(&gid(1, 0))].writers, vec![gid(1, 5)]);
        // ... unless another of its nodes claims it now
        assert!(r.announce(&info(1, &[("follower_3", &[3])]), &gid(1, 0x02)));
        assert_eq!(
            r.verdict(&gid(1, 3), "/follower_2"),
            Verdict::Foreign("/follower_3".into())
        );
        assert!(r.duplicate_names.is_empty());
    }

    #[test]
    fn an_announcement_for_another_participant_is_refused_and_a_second_claim_reported() {
        let mut r = Registry::default();
        // participant 9 claims that participant 1's writer is its own /follower_2's
        let mut lie = info(9, &[("follower_2", &[3])]);
        lie.node_entities_info_seq[0].writer_gid_seq = vec![gid(1, 3)];
        assert!(!r.announce(&lie, &gid(9, 0x02)));
        // ... or sends participant 1's announcement
        assert!(!r.announce(&info(1, &[("follower_2", &[3])]), &gid(9, 0x02)));
        assert_eq!(r.refused, 2);
        assert_eq!(r.verdict(&gid(1, 3), "/follower_2"), Verdict::Unannounced);
        assert!(r.announce(&info(1, &[("follower_2", &[3])]), &gid(1, 0x02)));
        assert!(r.announce(&info(9, &[("follower_2", &[3])]), &gid(9, 0x02)));
        assert_eq!(r.duplicate_names.get("/follower_2"), Some(&2));
    }

    fn sample(writer: Gid, n: u32) -> Item<u32> {
        Ok((n, MessageInfo::new(None, None, i64::from(n), writer, None)))
    }

    /// What the gate passes now, in order (it is polled until it has nothing ready).
    fn passed(g: &mut Gate<'_, u32>) -> Vec<u32> {
        use futures::FutureExt;
        std::iter::from_fn(|| g.next().now_or_never().flatten().map(|r| r.unwrap().0)).collect()
    }

    // no clock decides: a genuine writer whose announcement comes late loses nothing; only
    // the room (depth + HOLD_MAX) and the stream's end reject
    #[tokio::test]
    async fn a_late_announcement_loses_nothing_and_the_room_bounds_the_rest() {
        let p = Provenance::with_registry(Registry::default());
        p.room_for_replay(6);
        assert_eq!(p.room(), 6 + HOLD_MAX);
        let (tx, rx) = futures::channel::mpsc::unbounded();
        let mut g = p.gate(rx, "/follower_3/controller_state", "/follower_3");
        let n = 1000 + 30; // a replay of a depth of 1000 and 30 live steps
        for k in 0..n {
            tx.unbounded_send(sample(gid(4, 3), k)).unwrap();
        }
        assert_eq!(passed(&mut g), Vec::<u32>::new(), "held: nobody announced writer 4.3");
        tokio::time::sleep(RECHECK * 3).await;
        assert_eq!(passed(&mut g), Vec::<u32>::new(), "still held after rechecks");
        assert!(p.rejections.lock().unwrap().counts().is_empty());
        p.registry
            .lock()
            .unwrap()
            .announce(&info(4, &[("follower_3", &[3])]), &gid(4, 0x02));
        p.generation.fetch_add(1, Ordering::Release);
        let got = passed(&mut g);
        assert_eq!(got.len(), n as usize, "every held sample passes once announced");
        assert!(got.windows(2).all(|w| w[0] < w[1]), "in the order they came");
        assert_eq!(p.report()["held_then_passed"], u64::from(n));
        // a writer never announced: the oldest beyond the room, then the rest at the end
        let extra = 5;
        for k in 0..(p.room() + extra) as u32 {
            tx.unbounded_send(sample(gid(7, 3), k)).unwrap();
        }
        assert_eq!(passed(&mut g), Vec::<u32>::new());
        let unannounced = |p: &Provenance| p.rejections.lock().unwrap().matching("unannounced writer");
        assert_eq!(unannounced(&p), extra as u64);
        drop(g);
        assert_eq!(
            unannounced(&p),
            (p.room() + extra) as u64,
            "what was held at the end is counted"
        );
    }

    // the nodes of one process: one registry, each node's own rejections
    #[test]
    fn another_node_sees_the_same_announcements_and_keeps_its_own_counts() {
        let mut r = Registry::default();
        assert!(r.announce(&info(1, &[("leader", &[3])]), &gid(1, 0x02)));
        let first = Provenance::with_registry(r);
        let second = first.for_another_node();
        assert_eq!(second.verdict(&gid(1, 3), "/leader"), Verdict::Owner);
        first
            .registry
            .lock()
            .unwrap()
            .announce(&info(2, &[("follower_1", &[4])]), &gid(2, 0x02));
        assert_eq!(
            second.verdict(&gid(2, 4), "/follower_1"),
            Verdict::Owner,
            "an announcement filed later"
        );
        first
            .rejections
            .lock()
            .unwrap()
            .reject_other("/t", "unannounced writer (no node claims it)");
        assert_eq!(first.report()["foreign_writers"], 1);
        assert_eq!(
            second.report()["foreign_writers"],
            0,
            "the other node's rejections are its own"
        );
    }
}
