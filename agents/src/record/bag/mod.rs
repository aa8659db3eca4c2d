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
    /// A file to continue does not start with the MCAP magic.
    NotMcap { path: PathBuf },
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
            | BagError::BadCdr { path, .. }
            | BagError::NotMcap { path } => path,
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
            BagError::NotMcap { .. } => write!(f, "not an MCAP file (it does not start with the MCAP magic)"),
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
    /// Messages written, and the first and last log time among them (ns).
    messages: u64,
    span: Option<(u64, u64)>,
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
            messages: 0,
            span: None,
        })
    }

    /// What the file holds so far, for a bag directory's metadata.yaml; `path` is the file's
    /// name in the directory.
    pub fn file_info(&self, path: &str) -> rosbag2::FileInfo {
        let (start_ns, end) = self.span.unwrap_or((0, 0));
        rosbag2::FileInfo {
            path: path.to_string(),
            start_ns,
            duration_ns: end - start_ns,
            messages: self.messages,
        }
    }

    /// Flushes what was written, then gives the file its final name `to` (atomically replacing
    /// a file there) and goes on writing it.
    pub fn rename_to(&mut self, to: &Path) -> Result<(), BagError> {
        self.flush()?;
        std::fs::rename(&self.path, to).map_err(|source| BagError::Io {
            path: to.to_path_buf(),
            what: "move the continued bag into place",
            source,
        })?;
        self.path = to.to_path_buf();
        Ok(())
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
    /// text (see [`ros2msg_schema`]), message encoding "cdr", the channel's metadata (rosbag2's:
    /// [`rosbag2::TopicMeta::channel_metadata`]). Returns the channel id.
    ///
    /// Registering the same topic with the same type again returns the same id. The schema is
    /// written once per type name; another text for a known type is an error.
    pub fn add_topic(
        &mut self,
        topic: &str,
        ros_type: &str,
        schema_text: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16, BagError> {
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
        let r = w.add_channel(schema_id, topic, MESSAGE_ENCODING, metadata);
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
        self.messages += 1;
        self.span = Some(match self.span {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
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

mod resume;
pub mod rosbag2;
pub use resume::Copied;

#[cfg(test)]
mod tests;
