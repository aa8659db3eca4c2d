//! The node runtime: thin loops around the pure core, over DDS (ros2-client / RustDDS).
//! Every binary (follower, plant, recorder, live) runs one node in one current-thread tokio runtime,
//! on the node skeleton [`mas_node::runtime::NodeRuntime`] (the leader's too).
//!
//! Layer: the top of the library; imports every layer below (`report`, `record`, `scenario`,
//! `control`, `plant`, `bounds`) and `mas_msgs`.

pub mod checkpoint;
pub mod follower;
pub mod group;
pub mod journal;
pub mod keystore;
pub mod live;
pub mod params;
pub mod plant;
pub mod recorder;

use crate::scenario::Scenario;
use mas_node::RunError;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Loads the scenario a node was given (bad input otherwise).
pub fn load_scenario(path: &Path) -> Result<Scenario, RunError> {
    Scenario::load(Some(path), &[]).map_err(|e| RunError::Input(e.to_string()))
}

pub use checkpoint::CheckpointError;
pub use mas_node::exit::block_on;

/// Wall-clock nanoseconds since the Unix epoch (what DDS source timestamps use), so latencies
/// between processes on one machine can be measured.
pub fn wall_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

/// Latency of a received sample from its DDS source timestamp [ns].
pub fn latency_ns(info: &ros2_client::MessageInfo) -> Option<i64> {
    info.source_timestamp().map(|t| wall_ns() - t.to_nanos())
}

pub use mas_msgs::validate::Rejections;

/// The end-of-run warnings of a node that published and received: writes a full send window
/// refused, messages rejected.
pub fn warn_refused(outlet: &mas_node::publish::Outlet, rejections: &Rejections) {
    if outlet.total() > 0 {
        tracing::warn!(refusals = ?outlet.would_block, dropped = ?outlet.dropped, "writes refused by a full send window");
    }
    if rejections.total() > 0 {
        tracing::warn!(rejected = rejections.total(), counts = ?rejections.counts(), "messages rejected during the run");
    }
}

/// When the protocol gives up on absent peers, says whom the reader of each one's input is
/// matched with (`reader_of`: node name -> its input's topic and our reader's GUID): a reader
/// that lost its writer, or a writer that stopped sending to a reader it still has.
pub fn explain_absent(
    ctx: &ros2_client::Context,
    prov: &mas_node::provenance::Provenance,
    e: &crate::protocol::ProtocolError,
    reader_of: impl Fn(&str) -> Option<(String, ros2_client::dds::rustdds::GUID)>,
) {
    if let crate::protocol::ProtocolError::Absent { nodes, .. } = e {
        for n in nodes {
            if let Some((topic, guid)) = reader_of(n) {
                let who = mas_node::discovery::matched_nodes(ctx, prov, guid);
                tracing::warn!(topic = %topic, "{n} absent: our reader of {topic} is {who}");
            }
        }
    }
}

/// Percentiles of a latency sample in microseconds: (p50, p90, p99, max).
pub fn percentiles_us(ns: &mut [i64]) -> Option<[f64; 4]> {
    if ns.is_empty() {
        return None;
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    Some([at(0.5), at(0.9), at(0.99), ns[ns.len() - 1] as f64 / 1e3])
}

/// Per-step event times of one node, written as CSV with `--stats FILE` (wall ns). Streamed
/// ([`StepStats::streaming`]): each row goes to the file as it is pushed, so a killed node's rows
/// stay, and a resumed one appends to them (a step it does again has a second row; the last one
/// is the step that counted).
#[derive(Debug)]
pub struct StepStats {
    pub names: Vec<&'static str>,
    pub rows: Vec<i64>,
    sink: Option<StatsSink>,
}

#[derive(Debug)]
struct StatsSink {
    path: PathBuf,
    file: std::fs::File,
    /// The first write that failed; the rows after it are not written.
    error: Option<std::io::Error>,
    /// The row being written (reused: no allocation per step).
    line: String,
}

/// One CSV row of `values`, with its newline, appended to `out`.
fn csv_line(out: &mut String, values: &[i64]) {
    use std::fmt::Write;
    for (i, v) in values.iter().enumerate() {
        let sep = if i == 0 { "" } else { "," };
        let _ = write!(out, "{sep}{v}");
    }
    out.push('\n');
}

impl StepStats {
    /// Rows kept in memory, written by [`StepStats::write_to`].
    pub fn new(names: Vec<&'static str>, steps: u64) -> Self {
        let w = names.len();
        StepStats {
            names,
            rows: Vec::with_capacity((steps as usize + 1).min(1 << 24) * w),
            sink: None,
        }
    }

    /// Rows streamed to `path` (none kept in memory); nothing without a path. With `append` (a
    /// resumed node) a file with the same header is continued, any other is written anew.
    pub fn streaming(names: Vec<&'static str>, path: Option<&Path>, append: bool) -> Result<Self, RunError> {
        let mut s = StepStats {
            names,
            rows: Vec::new(),
            sink: None,
        };
        let Some(path) = path else {
            return Ok(s);
        };
        let header = s.names.join(",");
        let same = |p: &Path| {
            std::fs::read_to_string(p).is_ok_and(|t| t.lines().next() == Some(header.as_str()) && t.ends_with('\n'))
        };
        let io = |e: std::io::Error| RunError::Io(format!("cannot write {}: {e}", path.display()));
        let file = if append && same(path) {
            std::fs::OpenOptions::new().append(true).open(path).map_err(io)?
        } else {
            let mut f = std::fs::File::create(path).map_err(io)?;
            std::io::Write::write_all(&mut f, format!("{header}\n").as_bytes()).map_err(io)?;
            f
        };
        s.sink = Some(StatsSink {
            path: path.to_path_buf(),
            file,
            error: None,
            line: String::new(),
        });
        Ok(s)
    }

    pub fn push(&mut self, values: &[i64]) {
        let Some(sink) = self.sink.as_mut() else {
            self.rows.extend_from_slice(values);
            return;
        };
        if sink.error.is_none() {
            sink.line.clear();
            csv_line(&mut sink.line, values);
            if let Err(e) = std::io::Write::write_all(&mut sink.file, sink.line.as_bytes()) {
                tracing::warn!("stats {}: {e}; no more rows are written", sink.path.display());
                sink.error = Some(e);
            }
        }
    }

    /// Writes to `path` if one was asked for (`--stats`); a streamed file only reports its first
    /// failed write. The error names the file.
    pub fn write_to(&self, path: Option<&Path>) -> Result<(), RunError> {
        if let Some(sink) = &self.sink {
            return match &sink.error {
                Some(e) => Err(RunError::Io(format!("cannot write {}: {e}", sink.path.display()))),
                None => Ok(()),
            };
        }
        match path {
            Some(p) => self
                .write(p)
                .map_err(|e| RunError::Io(format!("cannot write {}: {e}", p.display()))),
            None => Ok(()),
        }
    }

    fn write(&self, path: &Path) -> std::io::Result<()> {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", self.names.join(","))?;
        let mut line = String::new();
        for r in self.rows.chunks_exact(self.names.len()) {
            line.clear();
            csv_line(&mut line, r);
            w.write_all(line.as_bytes())?;
        }
        w.flush()
    }
}

/// Where a node checkpoints its state each step, and whether it starts from the checkpoint
/// there (a restarted node: `--checkpoint FILE --resume`).
#[derive(Debug, Clone)]
pub struct Checkpointing {
    pub path: PathBuf,
    pub resume: bool,
}

/// The command-line flags of a node that checkpoints (follower, plant).
#[derive(Debug, Clone, clap::Args)]
pub struct CheckpointArgs {
    /// Checkpoint this node's state here at every step (atomically), so that a restarted node
    /// goes on with the same computation (lockstep).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Start from the checkpoint (`--checkpoint`): a restarted node.
    #[arg(long, requires = "checkpoint")]
    pub resume: bool,
}

impl CheckpointArgs {
    pub fn checkpointing(self) -> Option<Checkpointing> {
        let resume = self.resume;
        self.checkpoint.map(|path| Checkpointing { path, resume })
    }
}

/// Replaces the checkpoint at `path` with `value` (JSON, floats round-trip exactly): a reader
/// never sees half a checkpoint. In place, one write per call ([`checkpoint`]: two slots).
pub fn write_checkpoint<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    checkpoint::write(path, value)
}

/// Reads a checkpoint written by [`write_checkpoint`]; errors name the file.
pub fn read_checkpoint<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    checkpoint::read(path)
}

/// The profiles of this run's agent state topics, subscription and writer: transient local on
/// a switching graph, whose subscriptions come and go ([`mas_msgs::qos::state_writer`]); the
/// writer keeps as many steps as the leader runs ahead, and two more.
pub fn state_profiles(sc: &crate::scenario::Scenario) -> (ros2_client::QosProfile, ros2_client::QosProfile) {
    let t = &sc.timing;
    let late = sc.graphs.switches();
    (
        mas_msgs::qos::state(t.qos_kind(), t.depth, late),
        mas_msgs::qos::state_writer(t.qos_kind(), t.depth, late, t.leader_window() as usize + 2),
    )
}

/// The QoS the writer of `topic` offers in this run (the bag records it as rosbag2 does).
pub fn writer_profile(sc: &crate::scenario::Scenario, topic: mas_msgs::topics::TopicId) -> ros2_client::QosProfile {
    use mas_msgs::topics::TopicId;
    match topic {
        TopicId::LeaderState | TopicId::FollowerState(_) => state_profiles(sc).1,
        TopicId::Clock => mas_msgs::qos::clock(),
        TopicId::FollowerMeasurement(_) | TopicId::FollowerControl(_) | TopicId::FollowerControllerState(_) => {
            sc.timing.qos_kind().profile(sc.timing.depth)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::StepStats;

    #[test]
    fn streamed_stats_outlive_their_node_and_a_resumed_node_appends() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plant.csv");
        let names = || vec!["step", "meas_pub_ns"];
        let mut s = StepStats::streaming(names(), Some(&p), false).unwrap();
        for k in 0..3 {
            s.push(&[k, 100 + k]);
        }
        // killed: never finished, the rows are there
        drop(s);
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "step,meas_pub_ns\n0,100\n1,101\n2,102\n"
        );
        let mut s = StepStats::streaming(names(), Some(&p), true).unwrap();
        s.push(&[2, 202]);
        s.write_to(Some(&p)).unwrap();
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "step,meas_pub_ns\n0,100\n1,101\n2,102\n2,202\n",
            "a resumed node appends (step 2 done again has a second row)"
        );
        // a file of other columns is written anew, resumed or not
        let s = StepStats::streaming(vec!["step", "x"], Some(&p), true).unwrap();
        drop(s);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,x\n");
        // without a path nothing is written, the rows stay in memory
        let mut m = StepStats::streaming(names(), None, false).unwrap();
        m.push(&[7, 8]);
        assert_eq!(m.rows, vec![7, 8]);
    }

    #[test]
    fn a_stats_file_that_cannot_be_made_names_itself() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("no/such/dir/f.csv");
        let e = StepStats::streaming(vec!["step"], Some(&p), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot write") && e.contains("no/such/dir/f.csv"), "{e}");
    }
}
