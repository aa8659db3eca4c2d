//! Continuing a bag: a restarted recorder copies every message an earlier recorder's file
//! still holds into its new file, then puts the new file in the old one's place, so that a run
//! has one bag however often its recorder was restarted.
//!
//! The earlier file is read linearly and may end anywhere (a killed recorder writes no
//! summary): every complete chunk is copied, a torn tail is left out and counted as such.

use super::{BagError, BagWriter};
use mcap::read::Options;
use std::collections::BTreeMap;
use std::path::Path;

/// What [`BagWriter::copy_from`] took over from an earlier file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Copied {
    /// Per topic: messages copied, and the highest sequence number among them.
    pub topics: BTreeMap<String, (u64, u32)>,
    /// The file ended inside a record (the earlier recorder was killed while writing).
    pub torn: bool,
}

impl Copied {
    pub fn messages(&self) -> u64 {
        self.topics.values().map(|(n, _)| n).sum()
    }
}

impl BagWriter {
    /// Copies every readable message of the MCAP file `old` into this bag, each on the channel
    /// of its topic (a topic not registered yet is registered with the old channel's schema and
    /// metadata), with its times and sequence number.
    pub fn copy_from(&mut self, old: &Path) -> Result<Copied, BagError> {
        let bytes = std::fs::read(old).map_err(|source| BagError::Io {
            path: old.to_path_buf(),
            what: "read the earlier bag",
            source,
        })?;
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(BagError::NotMcap {
                path: old.to_path_buf(),
            });
        }
        let stream =
            mcap::MessageStream::new_with_options(&bytes, Options::IgnoreEndMagic.into()).map_err(|source| {
                BagError::Mcap {
                    path: old.to_path_buf(),
                    what: "read the earlier bag's header",
                    source,
                }
            })?;
        let mut copied = Copied::default();
        let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
        for m in stream {
            let Ok(m) = m else {
                copied.torn = true;
                break;
            };
            let id = match ids.get(&m.channel.id) {
                Some(id) => *id,
                None => {
                    let (name, text) = m.channel.schema.as_ref().map_or((String::new(), String::new()), |s| {
                        (s.name.clone(), String::from_utf8_lossy(&s.data).into_owned())
                    });
                    let id = self.add_topic(&m.channel.topic, &name, &text, &m.channel.metadata)?;
                    ids.insert(m.channel.id, id);
                    id
                }
            };
            self.write(id, m.sequence, m.log_time, m.publish_time, &m.data)?;
            let e = copied.topics.entry(m.channel.topic.clone()).or_default();
            e.0 += 1;
            e.1 = e.1.max(m.sequence);
        }
        Ok(copied)
    }
}

#[cfg(test)]
mod tests {
    use super::super::rosbag2::TopicMeta;
    use super::*;
    use mas_msgs::{AgentState, RosMessageType};

    const AGENT: &str = "mas_msgs/msg/AgentState";

    fn agent_schema() -> String {
        AgentState::schema_text()
    }

    fn meta() -> BTreeMap<String, String> {
        TopicMeta {
            name: "/leader/state".into(),
            ros_type: AGENT.into(),
            type_hash: mas_msgs::typehash::rihs01::<AgentState>().unwrap(),
            offered_qos: vec![mas_msgs::qos::lockstep(16)],
        }
        .channel_metadata()
    }

    fn state_cdr(k: u64) -> Vec<u8> {
        let m = AgentState {
            stamp: mas_msgs::Time::from_nanos(k * 1_000_000).unwrap(),
            step: k,
            agent: 0,
            x: vec![k as f64, -0.5],
        };
        mas_msgs::cdr::to_cdr_bytes(&m).unwrap()
    }

    #[test]
    fn a_torn_bag_is_continued_with_every_complete_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("run.mcap");
        let mut first = BagWriter::create(&old).unwrap();
        let ch = first
            .add_topic("/leader/state", AGENT, &agent_schema(), &meta())
            .unwrap();
        for k in 0..50u64 {
            first.write(ch, k as u32 + 1, k, k, &state_cdr(k)).unwrap();
        }
        // what a killed recorder leaves: the flushed chunks, then half of a record
        first.flush().unwrap();
        std::mem::forget(first);
        let mut bytes = std::fs::read(&old).unwrap();
        bytes.extend_from_slice(&[0x06, 0x40, 0, 0]);
        std::fs::write(&old, &bytes).unwrap();

        let part = dir.path().join("run.mcap.part");
        let mut next = BagWriter::create(&part).unwrap();
        let ch = next
            .add_topic("/leader/state", AGENT, &agent_schema(), &meta())
            .unwrap();
        let copied = next.copy_from(&old).unwrap();
        assert_eq!(copied.topics["/leader/state"], (50, 50));
        assert!(copied.torn);
        next.rename_to(&old).unwrap();
        for k in 50..60u64 {
            next.write(ch, k as u32 + 1, k, k, &state_cdr(k)).unwrap();
        }
        assert_eq!(next.file_info("run.mcap").messages, 60);
        next.finish().unwrap();
        assert!(!part.exists());
        let bytes = std::fs::read(&old).unwrap();
        let seqs: Vec<u32> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                assert_eq!(m.channel.metadata, meta(), "the channel keeps its metadata");
                m.sequence
            })
            .collect();
        assert_eq!(seqs, (1..=60).collect::<Vec<u32>>());
    }

    #[test]
    fn an_unreadable_earlier_bag_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("run.mcap");
        std::fs::write(&old, b"not an mcap file").unwrap();
        let mut next = BagWriter::create(&dir.path().join("n.mcap")).unwrap();
        let e = next.copy_from(&old).unwrap_err().to_string();
        assert!(e.contains("run.mcap") && e.contains("not an MCAP file"), "{e}");
        let e = next.copy_from(&dir.path().join("absent.mcap")).unwrap_err().to_string();
        assert!(e.contains("absent.mcap") && e.contains("read the earlier bag"), "{e}");
    }
}
