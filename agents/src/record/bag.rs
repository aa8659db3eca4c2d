//! Writes a run as an MCAP file that ROS 2 tools open (`ros2 bag info/play`, Foxglove,
//! PlotJuggler): profile `ros2`, `ros2msg` schemas, `cdr` messages.
//!
//! The layout is what `ros2 bag record -s mcap` writes by default (mcap's own defaults):
//! zstd-compressed chunks of about 768 KiB, a message index after every chunk, and a summary
//! (schemas, channels, statistics, chunk indexes) at the end. Chunks are streamed to the file
//! as they fill, and the open chunk is closed at least every [`FLUSH_INTERVAL`], so memory stays
//! bounded and a crash leaves a file whose completed chunks a linear reader (or `mcap recover`)
//! still reads.
//!
//! One schema record is written per ROS type name, however many topics share it.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Profile named in the MCAP header (the one rosbag2 writes).
pub const PROFILE: &str = "ros2";
/// Library named in the MCAP header.
pub const LIBRARY: &str = "mas-consensus";
/// Schema encoding of ROS 2 `.msg` definitions.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of ROS 2 serialized messages.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Target uncompressed chunk size (the mcap C++ writer's default, which rosbag2 uses).
pub const CHUNK_SIZE: u64 = 768 * 1024;
/// `write` closes the open chunk and flushes the file when this long has passed since the last
/// flush (so while messages keep coming, a crash loses at most about this much of the run).
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// Separator line between definitions in a concatenated `ros2msg` schema.
pub const SCHEMA_SEPARATOR: &str = "================================================================================";

/// `builtin_interfaces/Time` (for [`ros2msg_schema`] deps).
pub const BUILTIN_INTERFACES_TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");

/// Message definition of `rosgraph_msgs/msg/Clock` (depends on [`BUILTIN_INTERFACES_TIME`]).
pub const ROSGRAPH_MSGS_CLOCK: &str = "builtin_interfaces/Time clock\n";

/// Write buffer in front of the file.
const BUFFER: usize = 1 << 16;

/// Builds a `ros2msg` schema in the concatenated form rosbag2 writes: the main definition, then
/// for each dependency a separator line of 80 `=`, `MSG: <type name>` and its definition.
///
/// `deps` are (type name as the definitions refer to it, e.g. `builtin_interfaces/Time`,
/// definition); all nested types, transitively, belong there. A repeated name is written once.
pub fn ros2msg_schema(main_definition: &str, deps: &[(&str, &str)]) -> String {
    let mut out =
        String::with_capacity(main_definition.len() + deps.iter().map(|(n, d)| n.len() + d.len() + 90).sum::<usize>());
    out.push_str(main_definition.trim_end_matches(['\n', '\r']));
    out.push('\n');
    let mut seen: Vec<&str> = Vec::new();
    for (name, def) in deps {
        if seen.contains(name) {
            continue;
        }
        seen.push(name);
        out.push_str(SCHEMA_SEPARATOR);
        out.push_str("\nMSG: ");
        out.push_str(name);
        out.push('\n');
        out.push_str(def.trim_end_matches(['\n', '\r']));
        out.push('\n');
    }
    out
}

/// What went wrong with a bag; every variant names the file.
#[derive(Debug)]
pub enum BagError {
    /// Creating or writing the file failed.
    Io {
        path: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
    /// The MCAP writer failed (usually an I/O error underneath).
    Mcap {
        path: PathBuf,
        what: &'static str,
        source: mcap::McapError,
    },
    /// The topic was registered before with another type.
    TopicConflict {
        path: PathBuf,
        topic: String,
        registered: String,
        requested: String,
    },
    /// The type was registered before with another schema text.
    SchemaConflict { path: PathBuf, ros_type: String },
    /// An empty topic or type name.
    BadName { path: PathBuf, what: &'static str },
    /// `write` with a channel id that `add_topic` did not return.
    UnknownChannel { path: PathBuf, channel: u16 },
    /// The message is shorter than the 4-byte CDR encapsulation header, or the header is not one.
    BadCdr { path: PathBuf, channel: u16, len: usize },
}

impl BagError {
    /// The bag file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            BagError::Io { path, .. }
            | BagError::Mcap { path, .. }
            | BagError::TopicConflict { path, .. }
            | BagError::SchemaConflict { path, .. }
            | BagError::BadName { path, .. }
            | BagError::UnknownChannel { path, .. }
            | BagError::BadCdr { path, .. } => path,
        }
    }
}

impl fmt::Display for BagError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "MCAP bag {}: ", self.path().display())?;
        match self {
            BagError::Io { what, source, .. } => write!(f, "cannot {what}: {source}"),
            BagError::Mcap { what, source, .. } => write!(f, "cannot {what}: {source}"),
            BagError::TopicConflict {
                topic,
                registered,
                requested,
                ..
            } => write!(f, "topic {topic} is already recorded as {registered}, not {requested}"),
            BagError::SchemaConflict { ros_type, .. } => {
                write!(f, "type {ros_type} is already registered with a different schema text")
            }
            BagError::BadName { what, .. } => write!(f, "empty {what}"),
            BagError::UnknownChannel { channel, .. } => write!(f, "no topic has channel id {channel}"),
            BagError::BadCdr { channel, len, .. } => write!(
                f,
                "message of {len} bytes on channel {channel} does not start with a CDR encapsulation header"
            ),
        }
    }
}

impl std::error::Error for BagError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            BagError::Io { source, .. } => Some(source),
            BagError::Mcap { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Writes one MCAP file; see the module docs.
pub struct BagWriter {
    path: PathBuf,
    /// `None` once finished.
    w: Option<mcap::Writer<BufWriter<File>>>,
    /// ROS type name -> (schema id, schema text).
    schemas: HashMap<String, (u16, String)>,
    /// Topic -> (channel id, ROS type name).
    topics: HashMap<String, (u16, String)>,
    /// Channel ids handed out (index = id).
    channels: Vec<bool>,
    last_flush: Instant,
}

impl fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("topics", &self.topics)
            .field("finished", &self.w.is_none())
            .finish()
    }
}

impl BagWriter {
    /// Creates `path` (MCAP, profile "ros2", library string "mas-consensus"); truncates an
    /// existing file.
    pub fn create(path: &Path) -> Result<BagWriter, BagError> {
        let file = File::create(path).map_err(|source| BagError::Io {
            path: path.to_path_buf(),
            what: "create the file",
            source,
        })?;
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            // compress on the calling thread: no worker pool per bag, and chunks are small
            .compression_threads(0);
        let w = opts
            .create(BufWriter::with_capacity(BUFFER, file))
            .map_err(|source| BagError::Mcap {
                path: path.to_path_buf(),
                what: "write the header",
                source,
            })?;
        Ok(BagWriter {
            path: path.to_path_buf(),
            w: Some(w),
            schemas: HashMap::new(),
            topics: HashMap::new(),
            channels: Vec::new(),
            last_flush: Instant::now(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn mcap_err(&self, what: &'static str) -> impl FnOnce(mcap::McapError) -> BagError + '_ {
        move |source| BagError::Mcap {
            path: self.path.clone(),
            what,
            source,
        }
    }

    /// Registers a topic: ROS type name like "mas_msgs/msg/AgentState", its `ros2msg` schema
    /// text (see [`ros2msg_schema`]), message encoding "cdr". Returns the channel id.
    ///
    /// Registering the same topic with the same type again returns the same id. The schema is
    /// written once per type name; another text for a known type is an error.
    pub fn add_topic(&mut self, topic: &str, ros_type: &str, schema_text: &str) -> Result<u16, BagError> {
        if topic.is_empty() || ros_type.is_empty() {
            return Err(BagError::BadName {
                path: self.path.clone(),
                what: if topic.is_empty() { "topic name" } else { "type name" },
            });
        }
        if let Some((id, registered)) = self.topics.get(topic) {
            if registered == ros_type {
                return Ok(*id);
            }
            return Err(BagError::TopicConflict {
                path: self.path.clone(),
                topic: topic.to_string(),
                registered: registered.clone(),
                requested: ros_type.to_string(),
            });
        }
        let schema_id = match self.schemas.get(ros_type) {
            Some((id, text)) if text == schema_text => *id,
            Some(_) => {
                return Err(BagError::SchemaConflict {
                    path: self.path.clone(),
                    ros_type: ros_type.to_string(),
                })
            }
            None => {
                let w = self.w.as_mut().expect("BagWriter used after finish");
                let r = w.add_schema(ros_type, SCHEMA_ENCODING, schema_text.as_bytes());
                let id = r.map_err(self.mcap_err("write a schema"))?;
                self.schemas.insert(ros_type.to_string(), (id, schema_text.to_string()));
                id
            }
        };
        let w = self.w.as_mut().expect("BagWriter used after finish");
        let r = w.add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new());
        let id = r.map_err(self.mcap_err("write a channel"))?;
        self.topics.insert(topic.to_string(), (id, ros_type.to_string()));
        let i = id as usize;
        if self.channels.len() <= i {
            self.channels.resize(i + 1, false);
        }
        self.channels[i] = true;
        Ok(id)
    }

    /// One message: CDR bytes including the 4-byte encapsulation header (00 01 00 00), log and
    /// publish times in ns (the run's sim time, i.e. the stamp, for both), sequence number.
    pub fn write(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        if !self.channels.get(channel as usize).copied().unwrap_or(false) {
            return Err(BagError::UnknownChannel {
                path: self.path.clone(),
                channel,
            });
        }
        // all OMG representation identifiers (CDR_BE/LE, PL_CDR*, CDR2*, ...) start with 0x00
        if cdr.len() < 4 || cdr[0] != 0 {
            return Err(BagError::BadCdr {
                path: self.path.clone(),
                channel,
                len: cdr.len(),
            });
        }
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        let w = self.w.as_mut().expect("BagWriter used after finish");
        let r = w.write_to_known_channel(&header, cdr);
        r.map_err(self.mcap_err("write a message"))?;
        if self.last_flush.elapsed() >= FLUSH_INTERVAL {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk (if any) and flushes the file, so that everything written so far
    /// survives a crash. `write` does this by itself after [`FLUSH_INTERVAL`]; call it when the
    /// messages stop for a while.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.last_flush = Instant::now();
        let w = self.w.as_mut().expect("BagWriter used after finish");
        let r = w.flush();
        r.map_err(self.mcap_err("flush"))
    }

    /// Writes the summary/index and closes the file. Also called on drop if not called
    /// (errors are then printed to stderr).
    pub fn finish(mut self) -> Result<(), BagError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), BagError> {
        let Some(mut w) = self.w.take() else {
            return Ok(());
        };
        let r = w.finish();
        // into_inner() hands back the buffered file whatever happened; flushing it is what
        // makes the summary land
        let buf = w.into_inner();
        r.map_err(self.mcap_err("write the summary"))?;
        let file = buf.into_inner().map_err(|e| BagError::Io {
            path: self.path.clone(),
            what: "write the summary",
            source: e.into_error(),
        })?;
        file.sync_data().map_err(|source| BagError::Io {
            path: self.path.clone(),
            what: "sync the file",
            source,
        })
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.w.is_some() {
            if let Err(e) = self.close() {
                eprintln!("{e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    const AGENT_STATE: &str = "builtin_interfaces/Time stamp\nuint64 step\nuint32 agent\nfloat64[] x\n";
    const CONTROL: &str = "builtin_interfaces/Time stamp\nuint64 step\nuint32 agent\nfloat64 u\n";

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mas-bag-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// AgentState as CDR (little endian, encapsulation header 00 01 00 00).
    fn agent_state_cdr(sec: i32, nanosec: u32, step: u64, agent: u32, x: &[f64]) -> Vec<u8> {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&sec.to_le_bytes());
        b.extend_from_slice(&nanosec.to_le_bytes());
        b.extend_from_slice(&step.to_le_bytes());
        b.extend_from_slice(&agent.to_le_bytes());
        b.extend_from_slice(&(x.len() as u32).to_le_bytes());
        // offset (after the header) is 24 here: already 8-aligned for the doubles
        for v in x {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    fn control_cdr(sec: i32, nanosec: u32, step: u64, agent: u32, u: f64) -> Vec<u8> {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&sec.to_le_bytes());
        b.extend_from_slice(&nanosec.to_le_bytes());
        b.extend_from_slice(&step.to_le_bytes());
        b.extend_from_slice(&agent.to_le_bytes());
        b.extend_from_slice(&[0; 4]); // pad to 8 for the double
        b.extend_from_slice(&u.to_le_bytes());
        b
    }

    struct Expected {
        channel: u16,
        sequence: u32,
        time: u64,
        data: Vec<u8>,
    }

    /// Writes `steps` steps of /leader/state, /follower_1/measurement (both AgentState) and
    /// /follower_1/control (Control) at dt = 1 ms.
    fn write_run(path: &Path, steps: u64) -> (Vec<(String, u16)>, Vec<Expected>) {
        let state_schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
        let control_schema = ros2msg_schema(CONTROL, &[BUILTIN_INTERFACES_TIME]);
        let mut bag = BagWriter::create(path).unwrap();
        let leader = bag
            .add_topic("/leader/state", "mas_msgs/msg/AgentState", &state_schema)
            .unwrap();
        let meas = bag
            .add_topic("/follower_1/measurement", "mas_msgs/msg/AgentState", &state_schema)
            .unwrap();
        let control = bag
            .add_topic("/follower_1/control", "mas_msgs/msg/Control", &control_schema)
            .unwrap();
        let mut expected = Vec::new();
        for k in 0..steps {
            let ns = k * 1_000_000;
            let (sec, nanosec) = ((ns / 1_000_000_000) as i32, (ns % 1_000_000_000) as u32);
            let t = k as f64 * 1e-3;
            let msgs = [
                (leader, agent_state_cdr(sec, nanosec, k, 0, &[t.sin(), t.cos()])),
                (meas, agent_state_cdr(sec, nanosec, k, 1, &[-0.0, f64::NAN, 1e300])),
                (control, control_cdr(sec, nanosec, k, 1, -(k as f64) / 3.0)),
            ];
            for (ch, data) in msgs {
                // the control topic misses every 10th step
                if ch == control && k % 10 == 9 {
                    continue;
                }
                bag.write(ch, k as u32, ns, ns, &data).unwrap();
                expected.push(Expected {
                    channel: ch,
                    sequence: k as u32,
                    time: ns,
                    data,
                });
            }
        }
        bag.finish().unwrap();
        let topics = vec![
            ("/leader/state".to_string(), leader),
            ("/follower_1/measurement".to_string(), meas),
            ("/follower_1/control".to_string(), control),
        ];
        (topics, expected)
    }

    #[test]
    fn the_writer_can_move_into_an_async_task() {
        fn send<T: Send + 'static>() {}
        fn sync<T: Sync>() {}
        sync::<BagError>();
        send::<BagWriter>();
        send::<BagError>();
    }

    #[test]
    fn schema_text_is_the_concatenated_ros2msg_form() {
        let s = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME, BUILTIN_INTERFACES_TIME]);
        assert_eq!(
            s,
            format!(
                "{}\n{}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
                AGENT_STATE.trim_end(),
                "=".repeat(80)
            )
        );
        assert_eq!(ros2msg_schema("float64 u\n\n", &[]), "float64 u\n");
        let clock = ros2msg_schema(ROSGRAPH_MSGS_CLOCK, &[BUILTIN_INTERFACES_TIME]);
        assert!(clock.starts_with("builtin_interfaces/Time clock\n===="));
    }

    #[test]
    fn round_trip_through_the_mcap_reader() {
        let path = tmp("round_trip.mcap");
        let steps = 300;
        let (topics, expected) = write_run(&path, steps);
        let bytes = std::fs::read(&path).unwrap();

        // header
        match mcap::read::LinearReader::new(&bytes).unwrap().next().unwrap().unwrap() {
            mcap::records::Record::Header(h) => {
                assert_eq!(h.profile, "ros2");
                assert_eq!(h.library, "mas-consensus");
            }
            r => panic!("first record is {r:?}"),
        }

        // summary
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
        assert_eq!(summary.schemas.len(), 2, "AgentState is shared by two topics");
        assert_eq!(summary.channels.len(), 3);
        let mut names: Vec<&str> = summary.schemas.values().map(|s| s.name.as_str()).collect();
        names.sort();
        assert_eq!(names, ["mas_msgs/msg/AgentState", "mas_msgs/msg/Control"]);
        for s in summary.schemas.values() {
            assert_eq!(s.encoding, "ros2msg");
            let text = std::str::from_utf8(&s.data).unwrap();
            assert!(text.contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
        }
        for (topic, id) in &topics {
            let c = &summary.channels[id];
            assert_eq!(&c.topic, topic);
            assert_eq!(c.message_encoding, "cdr");
            let ty = if topic.ends_with("control") {
                "mas_msgs/msg/Control"
            } else {
                "mas_msgs/msg/AgentState"
            };
            assert_eq!(c.schema.as_ref().unwrap().name, ty);
        }
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, expected.len() as u64);
        assert_eq!(stats.schema_count, 2);
        assert_eq!(stats.channel_count, 3);
        assert_eq!(stats.message_start_time, 0);
        assert_eq!(stats.message_end_time, (steps - 1) * 1_000_000);
        let (leader, control) = (topics[0].1, topics[2].1);
        assert_eq!(stats.channel_message_counts[&leader], steps);
        assert_eq!(stats.channel_message_counts[&topics[1].1], steps);
        assert_eq!(stats.channel_message_counts[&control], steps - steps / 10);
        assert!(!summary.chunk_indexes.is_empty());
        for c in &summary.chunk_indexes {
            assert_eq!(c.compression, "zstd");
            assert!(c.compressed_size < c.uncompressed_size);
        }

        // messages, in order, bytes exact
        let got: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(got.len(), expected.len());
        for (g, e) in got.iter().zip(&expected) {
            assert_eq!(g.channel.id, e.channel);
            assert_eq!(g.sequence, e.sequence);
            assert_eq!(g.log_time, e.time);
            assert_eq!(g.publish_time, e.time);
            assert_eq!(g.data, Cow::<[u8]>::Borrowed(&e.data));
        }
        // per-channel counts from the messages themselves
        let mut counts: HashMap<u16, u64> = HashMap::new();
        for g in &got {
            *counts.entry(g.channel.id).or_default() += 1;
        }
        assert_eq!(counts[&control], steps - steps / 10);

        // the indexed path: message indexes point at the same messages
        let mut indexed = 0;
        for ci in &summary.chunk_indexes {
            let idx = summary.read_message_indexes(&bytes, ci).unwrap();
            for entries in idx.values() {
                for entry in entries {
                    let m = summary.seek_message(&bytes, ci, entry).unwrap();
                    assert_eq!(m.log_time, entry.log_time);
                    indexed += 1;
                }
            }
        }
        assert_eq!(indexed, expected.len());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn many_messages_make_many_chunks() {
        let path = tmp("many.mcap");
        let (_, expected) = write_run(&path, 20_000);
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() >= 3,
            "{} chunks",
            summary.chunk_indexes.len()
        );
        for c in &summary.chunk_indexes {
            assert!(c.uncompressed_size <= CHUNK_SIZE + 200);
        }
        let n = mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(n, expected.len());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn drop_without_finish_writes_the_summary() {
        let path = tmp("dropped.mcap");
        {
            let mut bag = BagWriter::create(&path).unwrap();
            let ch = bag
                .add_topic(
                    "/clock",
                    "rosgraph_msgs/msg/Clock",
                    &ros2msg_schema(ROSGRAPH_MSGS_CLOCK, &[BUILTIN_INTERFACES_TIME]),
                )
                .unwrap();
            for k in 0..10u32 {
                let mut cdr = vec![0, 1, 0, 0];
                cdr.extend_from_slice(&(k as i32).to_le_bytes());
                cdr.extend_from_slice(&0u32.to_le_bytes());
                bag.write(ch, k, k as u64 * 1_000_000_000, k as u64 * 1_000_000_000, &cdr)
                    .unwrap();
            }
        }
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().message_count, 10);
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 10);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_crash_leaves_the_flushed_chunks_readable() {
        let path = tmp("crashed.mcap");
        let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
        let mut bag = BagWriter::create(&path).unwrap();
        let ch = bag
            .add_topic("/leader/state", "mas_msgs/msg/AgentState", &schema)
            .unwrap();
        for k in 0..100u64 {
            bag.write(ch, k as u32, k, k, &agent_state_cdr(0, k as u32, k, 0, &[1.0]))
                .unwrap();
        }
        bag.flush().unwrap();
        for k in 100..150u64 {
            bag.write(ch, k as u32, k, k, &agent_state_cdr(0, k as u32, k, 0, &[1.0]))
                .unwrap();
        }
        // no finish, no drop: as if the process died here
        std::mem::forget(bag);
        let bytes = std::fs::read(&path).unwrap();
        assert!(mcap::Summary::read(&bytes).is_err() || mcap::Summary::read(&bytes).unwrap().is_none());
        let mut ok = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            match m {
                Ok(m) => {
                    assert_eq!(m.log_time, ok);
                    ok += 1;
                }
                Err(_) => break,
            }
        }
        assert_eq!(ok, 100, "the flushed chunk is readable");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn write_flushes_by_itself_after_the_interval() {
        let path = tmp("interval.mcap");
        let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
        let mut bag = BagWriter::create(&path).unwrap();
        let ch = bag
            .add_topic("/leader/state", "mas_msgs/msg/AgentState", &schema)
            .unwrap();
        let on_disk = || {
            let bytes = std::fs::read(&path).unwrap();
            mcap::MessageStream::new(&bytes)
                .unwrap()
                .take_while(|m| m.is_ok())
                .count()
        };
        bag.write(ch, 0, 0, 0, &agent_state_cdr(0, 0, 0, 0, &[1.0])).unwrap();
        assert_eq!(on_disk(), 0, "still in the open chunk");
        std::thread::sleep(FLUSH_INTERVAL + Duration::from_millis(50));
        bag.write(ch, 1, 1, 1, &agent_state_cdr(0, 1, 1, 0, &[2.0])).unwrap();
        assert_eq!(on_disk(), 2, "the chunk was closed and flushed");
        bag.finish().unwrap();
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn errors_name_the_file_and_the_cause() {
        let missing = Path::new("/nonexistent-dir-for-bag-test/run.mcap");
        let e = BagWriter::create(missing).unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains("/nonexistent-dir-for-bag-test/run.mcap") && s.contains("create"),
            "{s}"
        );
        assert!(std::error::Error::source(&e).is_some());

        let path = tmp("errors.mcap");
        let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
        let mut bag = BagWriter::create(&path).unwrap();
        let a = bag.add_topic("/a", "mas_msgs/msg/AgentState", &schema).unwrap();
        assert_eq!(bag.add_topic("/a", "mas_msgs/msg/AgentState", &schema).unwrap(), a);
        let e = bag.add_topic("/a", "mas_msgs/msg/Control", CONTROL).unwrap_err();
        assert!(matches!(e, BagError::TopicConflict { .. }), "{e}");
        let e = bag.add_topic("/b", "mas_msgs/msg/AgentState", AGENT_STATE).unwrap_err();
        assert!(matches!(e, BagError::SchemaConflict { .. }), "{e}");
        assert!(e.to_string().contains("errors.mcap"), "{e}");
        assert!(matches!(
            bag.add_topic("", "x/msg/Y", "").unwrap_err(),
            BagError::BadName { .. }
        ));
        let e = bag.write(a + 7, 0, 0, 0, &[0, 1, 0, 0]).unwrap_err();
        assert!(matches!(e, BagError::UnknownChannel { .. }), "{e}");
        let e = bag.write(a, 0, 0, 0, &[0, 1]).unwrap_err();
        assert!(matches!(e, BagError::BadCdr { len: 2, .. }), "{e}");
        bag.write(a, 0, 5, 5, &agent_state_cdr(0, 5, 0, 0, &[])).unwrap();
        bag.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.schemas.len(), 1);
        assert_eq!(summary.channels.len(), 1);
        assert_eq!(summary.stats.unwrap().message_count, 1);
        std::fs::remove_file(&path).unwrap();
    }
}
