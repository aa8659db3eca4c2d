//! Every observer that exists when a run starts gets every step from step 0.
//!
//! Our topics are volatile: a RustDDS writer GAPs every sample it wrote before it matched a
//! reader (`matched_reader_update`: "pending GAP up to" its last sequence number), as the rmw
//! implementations do. A subscription that exists before the run (`ros2 topic echo`, an rclpy
//! observer, a bag recorder) is matched by our writers only once its SEDP DATA(r) has arrived,
//! and that can be after a node's first samples: lockstep runs 1 000 steps a second. So before
//! its first sample every node that writes waits ([`wait_for_observers`]) until
//! 1. every participant discovery knows (SPDP) has announced its ROS 2 nodes on
//!    `ros_discovery_info` ([`Provenance`]);
//! 2. every reader those announcements list is known to discovery (SEDP): no subscription of an
//!    existing participant is still on its way;
//! 3. each of its writers has matched every QoS-compatible subscription discovery knows on the
//!    writer's topic;
//! 4. the run's own readers in `needs` are there. The followers create their input
//!    subscriptions only once their own wait is over, and the plant requires each follower's
//!    measurement reader, so its step 0 comes after every follower's wait. The recorder's
//!    readers and the leader's `/clock` reader are only expected (waited for as long as items
//!    1-3): the leader makes its reader before its wait (see leader::node).
//! 5. `timing.wait_for_subscribers`: at least that many subscriptions from outside the run on a
//!    topic (an observer that starts after the run).
//!
//! Items 1-3 wait at most `timing.observer_wait_s`: a participant that is not ROS 2 never
//! announces anything. Then the node starts and logs what was missing. Items 4 and 5 wait up to
//! `timing.discovery_timeout_s`; then the node exits, naming the topic and node.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::{QosPolicies, RTPSEntity};
use ros2_client::{Context, Gid, Node};

use crate::discovery::Matched;
use crate::provenance::{hex, participant_name, prefix, Announced, Provenance};

/// How often the state is looked at again.
const POLL: Duration = Duration::from_millis(10);

/// One writer of this node.
pub struct Writer<'a> {
    pub topic: String,
    pub qos: QosPolicies,
    /// Subscriptions from outside the run to wait for (`timing.wait_for_subscribers`).
    pub outside: u32,
    endpoint: &'a (dyn Matched + Sync),
}

impl<'a> Writer<'a> {
    /// `endpoint`, a publisher on `topic` created with `qos`.
    pub fn new(endpoint: &'a (dyn Matched + Sync), topic: impl Into<String>, qos: impl Into<QosPolicies>) -> Self {
        Writer {
            topic: topic.into(),
            qos: qos.into(),
            outside: 0,
            endpoint,
        }
    }

    /// As [`Self::new`], waiting for the subscriptions from outside the run that `timing` asks
    /// for on `topic` (`timing.wait_for_subscribers`).
    pub fn of_run(
        endpoint: &'a (dyn Matched + Sync),
        topic: impl Into<String>,
        qos: impl Into<QosPolicies>,
        timing: &crate::timing::TimingSpec,
    ) -> Self {
        let topic = topic.into();
        let outside = timing.wait_for(&topic);
        Writer::new(endpoint, topic, qos).outside(outside)
    }

    /// Waits for `outside` subscriptions from outside the run too.
    pub fn outside(mut self, outside: u32) -> Self {
        self.outside = outside;
        self
    }
}

/// A reader of the run: node `node`'s subscription on `topic`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Need {
    pub topic: String,
    pub node: String,
    /// Waited for up to `timing.discovery_timeout_s` (item 4), else only as long as items 1-3
    /// (a recorder the run may do without).
    pub required: bool,
}

impl Need {
    /// Item 4: without it after `timing.discovery_timeout_s` the node exits.
    pub fn required(topic: impl Into<String>, node: impl Into<String>) -> Need {
        Need {
            topic: topic.into(),
            node: node.into(),
            required: true,
        }
    }

    /// Waited for like the participants already there (at most `timing.observer_wait_s`).
    pub fn expected(topic: impl Into<String>, node: impl Into<String>) -> Need {
        Need {
            required: false,
            ..Need::required(topic, node)
        }
    }
}

/// A subscription discovery knows (SEDP).
#[derive(Debug, Clone)]
pub struct Reader {
    pub gid: Gid,
    /// ROS name (`/follower_1/state`).
    pub topic: String,
    pub qos: QosPolicies,
}

/// What discovery and the announcements say at one moment.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// Remote participants (SPDP), by GUID prefix.
    pub participants: Vec<[u8; 12]>,
    pub announced: HashMap<[u8; 12], Announced>,
    pub readers: Vec<Reader>,
    /// Per writer, the subscriptions of other participants it has matched.
    pub matched: Vec<Vec<Gid>>,
    /// Participants given up on (items 1-3 left them out).
    pub ignored: HashSet<[u8; 12]>,
}

/// One writer's state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterState {
    pub topic: String,
    pub matched: usize,
    /// QoS-compatible subscriptions discovery knows on the topic.
    pub compatible: usize,
    /// Of those, announced by participants outside the run.
    pub outside: usize,
    pub outside_wanted: u32,
    /// The compatible subscriptions not matched, by their node (or participant, if it
    /// announced none).
    pub unmatched_of: Vec<String>,
}

/// What [`assess`] found missing (empty lists: nothing).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Missing {
    /// Participants that have not announced any ROS 2 node.
    pub unannounced: Vec<[u8; 12]>,
    /// Per announcing node set, how many of its readers discovery does not know yet.
    pub unseen: Vec<(String, usize)>,
    /// Writers that have not matched every compatible subscription.
    pub unmatched: Vec<WriterState>,
    pub needs: Vec<Need>,
    /// The run's readers expected (not required) that are not there yet.
    pub expected: Vec<Need>,
    /// Writers short of subscriptions from outside the run.
    pub outside: Vec<WriterState>,
    /// Subscriptions from outside the run on all the writers' topics (not a missing thing).
    pub outside_total: usize,
    /// The participants behind what items 1-3 miss.
    pub involved: HashSet<[u8; 12]>,
}

impl Missing {
    /// Items 1-3 of the module doc are met.
    pub fn existing_met(&self) -> bool {
        self.unannounced.is_empty() && self.unseen.is_empty() && self.unmatched.is_empty() && self.expected.is_empty()
    }
    /// Items 4 and 5 are met.
    pub fn required_met(&self) -> bool {
        self.needs.is_empty() && self.outside.is_empty()
    }
}

impl fmt::Display for Missing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts: Vec<String> = Vec::new();
        if !self.unannounced.is_empty() {
            let p: Vec<String> = self.unannounced.iter().map(hex).collect();
            parts.push(format!(
                "{} participant(s) announced no ROS 2 node on ros_discovery_info (not ROS 2?): {}",
                p.len(),
                p.join(", ")
            ));
        }
        for (nodes, n) in &self.unseen {
            parts.push(format!("{n} subscription(s) of {nodes} not yet discovered"));
        }
        for w in &self.unmatched {
            parts.push(format!(
                "{}: matched {} of the {} compatible subscriptions discovered (not matched: {})",
                w.topic,
                w.matched,
                w.compatible,
                w.unmatched_of.join(", ")
            ));
        }
        for n in self.needs.iter().chain(&self.expected) {
            parts.push(format!("{}: no subscription of {} yet", n.topic, n.node));
        }
        for w in &self.outside {
            parts.push(format!(
                "{}: {} subscription(s) from outside the run, expected {} (timing.wait_for_subscribers)",
                w.topic, w.outside, w.outside_wanted
            ));
        }
        f.write_str(&parts.join("; "))
    }
}

/// What is missing (pure). `run_nodes`: the run's node names; a participant that announces one
/// of them is the run's, every other announcing participant is outside it.
pub fn assess(snap: &Snapshot, writers: &[(&str, &QosPolicies, u32)], needs: &[Need], run_nodes: &[String]) -> Missing {
    let mut m = Missing {
        unannounced: snap
            .participants
            .iter()
            .filter(|p| !snap.announced.contains_key(*p) && !snap.ignored.contains(*p))
            .copied()
            .collect(),
        ..Missing::default()
    };
    m.involved.extend(m.unannounced.iter().copied());
    let mut ann: Vec<(&[u8; 12], &Announced)> = snap.announced.iter().collect();
    ann.sort_by_key(|(p, _)| **p);
    for (p, a) in &ann {
        if !snap.participants.contains(p) || snap.ignored.contains(*p) {
            continue; // gone, or given up on
        }
        let unseen = a
            .readers
            .iter()
            .filter(|g| !snap.readers.iter().any(|r| r.gid == **g))
            .count();
        if unseen > 0 {
            m.unseen.push((a.nodes.join(", "), unseen));
            m.involved.insert(**p);
        }
    }
    let outside_run = |g: &Gid| {
        snap.announced
            .get(&prefix(g))
            .is_some_and(|a| !a.nodes.iter().any(|n| run_nodes.contains(n)))
    };
    for (i, (topic, qos, wanted)) in writers.iter().enumerate() {
        let on_topic: Vec<&Reader> = snap
            .readers
            .iter()
            .filter(|r| r.topic == *topic && qos.compliance_failure_wrt(&r.qos).is_none())
            .collect();
        let matched: &[Gid] = snap.matched.get(i).map_or(&[], Vec::as_slice);
        // of the remote participants: discovery lists this participant's own readers too (the
        // plant's /clock reader), which `matched` leaves out
        let waited_for: Vec<&&Reader> = on_topic
            .iter()
            .filter(|r| snap.participants.contains(&prefix(&r.gid)) && !snap.ignored.contains(&prefix(&r.gid)))
            .collect();
        let w = WriterState {
            topic: topic.to_string(),
            matched: matched.len(),
            compatible: waited_for.len(),
            outside: on_topic.iter().filter(|r| outside_run(&r.gid)).count(),
            outside_wanted: *wanted,
            unmatched_of: waited_for
                .iter()
                .filter(|r| !matched.contains(&r.gid))
                .map(|r| participant_name(&snap.announced, &prefix(&r.gid)))
                .collect(),
        };
        m.outside_total += w.outside;
        if w.matched < w.compatible {
            m.unmatched.push(w.clone());
            m.involved.extend(on_topic.iter().map(|r| prefix(&r.gid)));
        }
        if (w.outside as u64) < u64::from(w.outside_wanted) {
            m.outside.push(w);
        }
    }
    for n in needs {
        let there = snap.readers.iter().any(|r| {
            r.topic == n.topic
                && snap
                    .announced
                    .get(&prefix(&r.gid))
                    .is_some_and(|a| a.nodes.contains(&n.node) && a.readers.contains(&r.gid))
        });
        match (there, n.required) {
            (true, _) => {}
            (false, true) => m.needs.push(n.clone()),
            (false, false) => m.expected.push(n.clone()),
        }
    }
    m
}

/// A DDS topic name (`rt/follower_1/state`) as its ROS name; other names (services, DDS
/// topics) as they are.
fn ros_name(dds: &str) -> String {
    match dds.strip_prefix("rt/") {
        Some(t) => format!("/{t}"),
        None => dds.to_string(),
    }
}

fn snapshot(ctx: &Context, prov: &Provenance, writers: &[Writer<'_>]) -> Snapshot {
    let dp = ctx.domain_participant();
    let me = dp.guid().prefix;
    let readers: Vec<Reader> = dp
        .discovered_readers()
        .iter()
        .map(|d| Reader {
            gid: Gid::from(d.reader_proxy.remote_reader_guid),
            topic: ros_name(d.subscription_topic_data.topic_name()),
            qos: d.subscription_topic_data.qos(),
        })
        .collect();
    // matched readers of other participants: `assess` counts only those as compatible, and
    // another node of a group must not stand in for an outside observer
    let matches = dp.matched_endpoints();
    let matched = writers
        .iter()
        .map(|w| {
            matches
                .of(w.endpoint.guid())
                .into_iter()
                .filter(|g| g.prefix != me)
                .map(Gid::from)
                .collect()
        })
        .collect();
    Snapshot {
        participants: dp
            .discovered_participants()
            .into_iter()
            .filter(|p| *p != me)
            .map(|p| {
                let mut b = [0; 12];
                b.copy_from_slice(p.as_ref());
                b
            })
            .collect(),
        announced: prov.announced(),
        readers,
        matched,
        ignored: HashSet::new(),
    }
}

/// How the wait went.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Waited {
    pub waited: Duration,
    /// What was still missing of items 1-3 when `timing.observer_wait_s` ran out (empty: none).
    pub gave_up_on: String,
    /// Subscriptions from outside the run on our topics at the end.
    pub outside: usize,
}

/// What a writer still lacked after `timing.discovery_timeout_s` (items 4-5); names the node
/// and topics.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{node}: no first sample after {:.1} s (timing.discovery_timeout_s): {missing}", waited.as_secs_f64())]
pub struct ObserverTimeout {
    pub node: String,
    pub waited: Duration,
    pub missing: String,
}

/// Waits as the module doc says: items 1-3 at most `existing`, items 4-5 at most `required`;
/// the error names what items 4-5 still lack. Needs the node's Spinner and [`Provenance`]
/// running.
#[allow(clippy::too_many_arguments)]
pub async fn wait_for_observers(
    ctx: &Context,
    node: &Node,
    prov: &Provenance,
    writers: &[Writer<'_>],
    needs: &[Need],
    run_nodes: &[String],
    existing: Duration,
    required: Duration,
) -> Result<Waited, ObserverTimeout> {
    let start = Instant::now();
    let specs: Vec<(&str, &QosPolicies, u32)> = writers.iter().map(|w| (w.topic.as_str(), &w.qos, w.outside)).collect();
    let mut gave_up_on = String::new();
    let mut ignored = HashSet::new();
    let mut soft_deadline = start + existing;
    let mut needs: Vec<Need> = needs.to_vec();
    loop {
        let mut snap = snapshot(ctx, prov, writers);
        snap.ignored.clone_from(&ignored);
        let m = assess(&snap, &specs, &needs, run_nodes);
        let now = Instant::now();
        let waited = now - start;
        if !m.existing_met() && now >= soft_deadline {
            // not waited for again; whatever appears later gets its own observer_wait_s
            ignored.extend(m.involved.iter().copied());
            needs.retain(|n| !m.expected.contains(n));
            soft_deadline = now + existing;
            let what = Missing {
                needs: Vec::new(),
                outside: Vec::new(),
                ..m.clone()
            }
            .to_string();
            tracing::warn!(
                waited_ms = waited.as_millis() as u64,
                "not waiting any longer for what the participants already there have not matched \
                 (timing.observer_wait_s): {what}"
            );
            if !gave_up_on.is_empty() {
                gave_up_on.push_str("; ");
            }
            gave_up_on.push_str(&what);
            continue;
        }
        let existing_done = m.existing_met();
        if existing_done && m.required_met() {
            tracing::info!(
                waited_ms = waited.as_millis() as u64,
                participants = snap.participants.len(),
                outside_subscriptions = m.outside_total,
                "every subscription there is has matched our writers: first sample"
            );
            return Ok(Waited {
                waited,
                gave_up_on,
                outside: m.outside_total,
            });
        }
        if waited >= required {
            let short = Missing {
                needs: m.needs,
                outside: m.outside,
                ..Missing::default()
            };
            return Err(ObserverTimeout {
                node: node.fully_qualified_name(),
                waited,
                missing: short.to_string(),
            });
        }
        tokio::time::sleep(POLL).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::provenance::tests::gid;
    use mas_msgs::qos;

    fn reader(participant: u8, entity: u8, topic: &str, q: &ros2_client::QosProfile) -> Reader {
        Reader {
            gid: gid(participant, entity),
            topic: topic.into(),
            qos: q.into(),
        }
    }

    fn announced(nodes: &[&str], readers: &[Gid]) -> Announced {
        Announced {
            nodes: nodes.iter().map(|n| n.to_string()).collect(),
            readers: readers.to_vec(),
            writers: vec![],
        }
    }

    fn run() -> Vec<String> {
        ["/plant", "/leader", "/follower_1", "/follower_2", "/recorder"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn an_observer_counts_once_announced_discovered_and_matched() {
        let rel = qos::lockstep(1000);
        let w: QosPolicies = (&rel).into();
        let writers = [("/follower_1/state", &w, 1u32)];
        // follower_2 (participant 2) and the recorder (3) are the run's; the observer is 9
        let mut snap = Snapshot {
            participants: vec![[2; 12], [3; 12], [9; 12]],
            announced: HashMap::from([
                ([2; 12], announced(&["/follower_2"], &[gid(2, 1)])),
                ([3; 12], announced(&["/recorder"], &[gid(3, 1)])),
            ]),
            readers: vec![
                reader(2, 1, "/follower_1/state", &rel),
                reader(3, 1, "/follower_1/state", &rel),
            ],
            matched: vec![vec![gid(2, 1), gid(3, 1)]],
            ignored: HashSet::new(),
        };
        let m = assess(&snap, &writers, &[], &run());
        assert_eq!(m.unannounced, vec![[9; 12]]);
        assert_eq!(m.involved, HashSet::from([[9; 12]]));
        assert!(!m.existing_met());
        assert_eq!(m.outside[0].outside, 0);
        // given up on: no longer waited for
        snap.ignored.insert([9; 12]);
        assert!(assess(&snap, &writers, &[], &run()).existing_met());
        snap.ignored.clear();
        // the observer announces two readers; discovery knows one of them
        snap.announced
            .insert([9; 12], announced(&["/rclpy_observer"], &[gid(9, 1), gid(9, 2)]));
        snap.readers.push(reader(9, 1, "/follower_1/state", &rel));
        let m = assess(&snap, &writers, &[], &run());
        assert_eq!(m.unseen, vec![("/rclpy_observer".to_string(), 1)]);
        assert_eq!(m.unmatched[0].matched, 2);
        assert_eq!(m.unmatched[0].compatible, 3);
        assert!(m.required_met(), "one subscription from outside: {m}");
        assert_eq!(
            m.to_string(),
            "1 subscription(s) of /rclpy_observer not yet discovered; /follower_1/state: matched 2 of \
             the 3 compatible subscriptions discovered (not matched: /rclpy_observer)"
        );
        snap.readers.push(reader(9, 2, "/rosout", &rel));
        snap.matched = vec![vec![gid(2, 1), gid(3, 1), gid(9, 1)]];
        let m = assess(&snap, &writers, &[], &run());
        assert!(m.existing_met() && m.required_met(), "{m}");
    }

    #[test]
    fn an_incompatible_subscription_is_not_waited_for_and_needs_name_the_node() {
        let best = qos::realtime(10);
        let w: QosPolicies = (&best).into();
        let writers = [("/clock", &w, 0u32)];
        // a reliable reader cannot match a best-effort writer
        let snap = Snapshot {
            participants: vec![[9; 12]],
            announced: HashMap::from([([9; 12], announced(&["/echo"], &[gid(9, 1)]))]),
            readers: vec![reader(9, 1, "/clock", &qos::lockstep(10))],
            matched: vec![vec![]],
            ignored: HashSet::new(),
        };
        let needs = [
            Need::required("/clock", "/leader"),
            Need::expected("/clock", "/recorder"),
        ];
        let m = assess(&snap, &writers, &needs, &run());
        assert!(m.unmatched.is_empty(), "{m}");
        assert_eq!(
            m.to_string(),
            "/clock: no subscription of /leader yet; /clock: no subscription of /recorder yet"
        );
        assert!(!m.existing_met() && !m.required_met());
        // the leader's reader, announced by the leader's participant
        let mut snap = snap;
        snap.participants.push([1; 12]);
        snap.announced.insert([1; 12], announced(&["/leader"], &[gid(1, 7)]));
        snap.readers.push(reader(1, 7, "/clock", &best));
        snap.matched = vec![vec![gid(1, 7)]];
        let m = assess(&snap, &writers, &needs, &run());
        assert!(m.required_met() && !m.existing_met(), "{m}");
        assert_eq!(m.expected, [Need::expected("/clock", "/recorder")]);
    }

    #[test]
    fn our_own_subscription_on_a_topic_we_write_is_not_waited_for() {
        // the plant's own /clock reader, which discovery lists (participant 1, not a remote one)
        let rel = qos::lockstep(10);
        let w: QosPolicies = (&rel).into();
        let snap = Snapshot {
            participants: vec![[2; 12]],
            announced: HashMap::from([
                ([1; 12], announced(&["/plant"], &[gid(1, 1)])),
                ([2; 12], announced(&["/leader"], &[gid(2, 1)])),
            ]),
            readers: vec![reader(1, 1, "/clock", &rel), reader(2, 1, "/clock", &rel)],
            matched: vec![vec![gid(2, 1)]],
            ignored: HashSet::new(),
        };
        let m = assess(&snap, &[("/clock", &w, 0)], &[], &run());
        assert!(m.existing_met(), "{m}");
        // the leader's reader not matched yet is waited for, and named
        let snap = Snapshot {
            matched: vec![vec![]],
            ..snap
        };
        let m = assess(&snap, &[("/clock", &w, 0)], &[], &run());
        assert_eq!(
            m.to_string(),
            "/clock: matched 0 of the 1 compatible subscriptions discovered (not matched: /leader)"
        );
    }

    #[test]
    fn a_participant_that_left_is_not_waited_for() {
        let rel = qos::lockstep(10);
        let w: QosPolicies = (&rel).into();
        let snap = Snapshot {
            ignored: HashSet::new(),
            participants: vec![],
            announced: HashMap::from([([9; 12], announced(&["/gone"], &[gid(9, 1)]))]),
            readers: vec![],
            matched: vec![vec![]],
        };
        let m = assess(&snap, &[("/leader/state", &w, 0)], &[], &run());
        assert!(m.existing_met(), "{m}");
        assert_eq!(ros_name("rt/follower_1/state"), "/follower_1/state");
        assert_eq!(
            ros_name("rq/plant/get_parametersRequest"),
            "rq/plant/get_parametersRequest"
        );
    }
}
