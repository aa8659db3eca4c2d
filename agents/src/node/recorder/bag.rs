//! The run as a rosbag2 bag: the run directory is the bag directory (`metadata.yaml` beside
//! `run.mcap`), and the bag holds every topic of the run as `ros2 bag record -a` would: every
//! sample that arrived, each channel with its writer's QoS and type hash. A failure of the bag is
//! logged and reported in summary.json; it never stops the CSV record.

use crate::record::bag::rosbag2::{self, TopicMeta};
use crate::record::bag::{BagError, BagWriter, Copied};
use crate::scenario::Scenario;
use mas_msgs::rcl::{ParameterEvent, PARAMETER_EVENTS};
use mas_msgs::topics::TopicId;
use mas_msgs::{AgentState, Clock, Control, ControllerState, RosMessageType};
use ros2_client::qos::{Durability, History};
use ros2_client::QosProfile;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A topic of the bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum BagTopic {
    Run(TopicId),
    ParameterEvents,
}

impl BagTopic {
    pub fn name(&self) -> String {
        match self {
            BagTopic::Run(t) => t.name(),
            BagTopic::ParameterEvents => PARAMETER_EVENTS.to_string(),
        }
    }
}

/// The QoS of ros2-client's `/parameter_events` writers (`builtin_topics::parameter_events`),
/// and of the recorder's reader, which keeps a burst of them.
pub fn parameter_events_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth })
}

/// Every topic of the run's bag, in the order of `ros2 bag info`'s listing (by name).
pub fn topics(sc: &Scenario) -> Vec<BagTopic> {
    let mut v: Vec<BagTopic> = TopicId::all(sc.followers() as u32)
        .into_iter()
        .map(BagTopic::Run)
        .collect();
    v.push(BagTopic::ParameterEvents);
    v.sort_by_key(|t| t.name());
    v
}

fn meta_of<M: RosMessageType>(name: String, qos: QosProfile) -> (TopicMeta, String) {
    let meta = TopicMeta {
        name,
        ros_type: M::ros_type(),
        type_hash: mas_msgs::typehash::rihs01::<M>().unwrap_or_default(),
        offered_qos: vec![qos],
    };
    (meta, M::schema_text())
}

/// The topic's metadata (type, hash, offered QoS) and its `ros2msg` schema.
pub fn meta(sc: &Scenario, t: BagTopic) -> (TopicMeta, String) {
    let name = t.name();
    let BagTopic::Run(id) = t else {
        return meta_of::<ParameterEvent>(name, parameter_events_qos(1));
    };
    let qos = crate::node::writer_profile(sc, id);
    match id {
        TopicId::LeaderState | TopicId::FollowerState(_) | TopicId::FollowerMeasurement(_) => {
            meta_of::<AgentState>(name, qos)
        }
        TopicId::FollowerControl(_) => meta_of::<Control>(name, qos),
        TopicId::FollowerControllerState(_) => meta_of::<ControllerState>(name, qos),
        TopicId::Clock => meta_of::<Clock>(name, qos),
    }
}

struct Channel {
    id: u16,
    seq: u32,
    count: u64,
    meta: TopicMeta,
}

/// The bag of a recorder, open for writing.
pub struct Bag {
    w: Option<BagWriter>,
    channels: BTreeMap<BagTopic, Channel>,
    error: Option<String>,
    dir: PathBuf,
    /// The latest log time written (ns): the log time of a sample without a sim-time stamp.
    now_ns: u64,
    continued: Option<Copied>,
    undecodable: BTreeMap<String, u64>,
}

/// The bag file of a run directory.
pub const FILE: &str = "run.mcap";

impl Bag {
    /// Opens `out/run.mcap` with every topic of the run. With `resume` and a `run.mcap` there,
    /// the earlier recorder's messages are copied into the new file first, which then replaces
    /// it: the bag goes on.
    pub fn open(out: &Path, sc: &Scenario, resume: bool) -> Bag {
        let mut b = Bag {
            w: None,
            channels: BTreeMap::new(),
            error: None,
            dir: out.to_path_buf(),
            now_ns: 0,
            continued: None,
            undecodable: BTreeMap::new(),
        };
        match b.create(sc, resume) {
            Ok(w) => b.w = Some(w),
            Err(e) => b.fail(e.to_string()),
        }
        b
    }

    fn create(&mut self, sc: &Scenario, resume: bool) -> Result<BagWriter, BagError> {
        let path = self.dir.join(FILE);
        let earlier = resume && path.exists();
        let mut w = BagWriter::create(&if earlier {
            self.dir.join("run.mcap.part")
        } else {
            path.clone()
        })?;
        for t in topics(sc) {
            let (meta, schema) = meta(sc, t);
            let id = w.add_topic(&meta.name, &meta.ros_type, &schema, &meta.channel_metadata())?;
            self.channels.insert(
                t,
                Channel {
                    id,
                    seq: 0,
                    count: 0,
                    meta,
                },
            );
        }
        if !earlier {
            return Ok(w);
        }
        match w.copy_from(&path) {
            Ok(copied) => {
                for c in self.channels.values_mut() {
                    if let Some((n, seq)) = copied.topics.get(&c.meta.name) {
                        (c.count, c.seq) = (*n, *seq);
                    }
                }
                w.rename_to(&path)?;
                let m = copied.messages();
                tracing::warn!(
                    messages = m,
                    torn = copied.torn,
                    "continuing the bag {}",
                    path.display()
                );
                self.continued = Some(copied);
            }
            Err(e) => {
                // kept as it is; this recorder's bag is a file of its own
                let free = (1..)
                    .map(|i| self.dir.join(format!("run.{i}.mcap")))
                    .find(|p| !p.exists());
                let to = free.unwrap_or_else(|| self.dir.join("run.new.mcap"));
                tracing::error!("bag: {e}; it is kept, the bag goes on in {}", to.display());
                self.error = Some(format!("{e} (kept; the bag went on in {})", to.display()));
                w.rename_to(&to)?;
            }
        }
        Ok(w)
    }

    fn fail(&mut self, e: String) {
        tracing::error!("bag: {e}; the CSV record goes on without it");
        self.error = Some(e);
        self.w = None;
    }

    /// A sample that arrived on `topic`, as CDR; `stamp_ns` is its sim-time stamp (log and
    /// publish time), `None` for a message whose stamp is not the run's time (a parameter event:
    /// logged at the latest time written).
    pub fn write(&mut self, topic: BagTopic, stamp_ns: Option<u64>, bytes: &[u8]) {
        let (Some(w), Some(c)) = (self.w.as_mut(), self.channels.get_mut(&topic)) else {
            return;
        };
        let log = stamp_ns.unwrap_or(self.now_ns);
        self.now_ns = self.now_ns.max(log);
        c.seq = c.seq.wrapping_add(1);
        c.count += 1;
        if let Err(e) = w.write(c.id, c.seq, log, log, bytes) {
            self.fail(e.to_string());
        }
    }

    /// A sample on `topic` that could not be decoded (so not recorded).
    pub fn undecodable(&mut self, topic: BagTopic) {
        *self.undecodable.entry(topic.name()).or_default() += 1;
    }

    /// Closes the file and writes `metadata.yaml`; what summary.json says about the bag.
    pub fn finish(mut self) -> serde_json::Value {
        let mut counts: Vec<(TopicMeta, u64)> = self.channels.values().map(|c| (c.meta.clone(), c.count)).collect();
        counts.sort_by(|a, b| a.0.name.cmp(&b.0.name));
        let mut path = self.dir.join(FILE);
        if let Some(w) = self.w.take() {
            path = w.path().to_path_buf();
            let name = w
                .path()
                .file_name()
                .map_or(FILE.into(), |n| n.to_string_lossy().into_owned());
            let info = w.file_info(&name);
            let r = w.finish().map_err(|e| e.to_string()).and_then(|()| {
                let p = self.dir.join(rosbag2::METADATA_FILE);
                std::fs::write(&p, rosbag2::metadata_yaml(&[info], &counts))
                    .map_err(|e| format!("cannot write {}: {e}", p.display()))
            });
            if let Err(e) = r {
                self.error = Some(e);
            }
        }
        let topics: serde_json::Map<String, serde_json::Value> = counts
            .iter()
            .map(|(m, n)| (m.name.clone(), serde_json::json!(n)))
            .collect();
        serde_json::json!({
            "path": path,
            "metadata": self.dir.join(rosbag2::METADATA_FILE),
            "messages": counts.iter().map(|(_, n)| n).sum::<u64>(),
            "topics": topics,
            "continued": self.continued.as_ref().map(|c| serde_json::json!({"messages": c.messages(), "torn": c.torn})),
            "undecodable": self.undecodable,
            "error": self.error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::qos::Reliability;

    #[test]
    fn the_bag_has_every_topic_of_the_run_with_its_type_hash_and_writer_qos() {
        let sc = crate::scenario::Scenario::load(None, &[]).unwrap();
        let all = topics(&sc);
        assert_eq!(all.len(), 4 * 4 + 3);
        let names: Vec<String> = all.iter().map(BagTopic::name).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(names, sorted);
        for t in &all {
            let (m, schema) = meta(&sc, *t);
            assert!(m.type_hash.starts_with("RIHS01_") && m.type_hash.len() == 71, "{m:?}");
            assert!(schema.contains("MSG: builtin_interfaces/Time"), "{}: {schema}", m.name);
            assert_eq!(m.offered_qos.len(), 1);
            let want = match m.name.as_str() {
                "/clock" => mas_msgs::qos::clock(),
                "/parameter_events" => parameter_events_qos(1),
                n if n.ends_with("/state") => crate::node::state_profiles(&sc).1,
                _ => sc.timing.qos_kind().profile(sc.timing.depth),
            };
            assert_eq!(m.offered_qos[0], want, "{}", m.name);
        }
        let (clock, _) = meta(&sc, BagTopic::Run(TopicId::Clock));
        assert_eq!(clock.offered_qos[0].reliability, Reliability::BestEffort);
        let (pe, schema) = meta(&sc, BagTopic::ParameterEvents);
        assert_eq!(pe.ros_type, "rcl_interfaces/msg/ParameterEvent");
        assert!(schema.contains("MSG: rcl_interfaces/ParameterValue"), "{schema}");
    }
}
