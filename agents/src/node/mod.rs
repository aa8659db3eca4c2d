//! The node runtime: thin loops around the pure core, over DDS (ros2-client / RustDDS).
//! Every binary (follower, plant, recorder) runs one node in one current-thread tokio runtime,
//! on the node skeleton [`mas_node::runtime::NodeRuntime`] (the leader's too).
//!
//! Layer: the top of the library; imports every layer below (`report`, `record`, `scenario`,
//! `control`, `plant`, `bounds`) and `mas_msgs`.

pub mod checkpoint;
pub mod follower;
pub mod keystore;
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

/// Percentiles of a latency sample in microseconds: (p50, p90, p99, max).
pub fn percentiles_us(ns: &mut [i64]) -> Option<[f64; 4]> {
    if ns.is_empty() {
        return None;
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    Some([at(0.5), at(0.9), at(0.99), ns[ns.len() - 1] as f64 / 1e3])
}

/// Per-step event times of one node, written as CSV with `--stats FILE` (wall ns).
#[derive(Debug)]
pub struct StepStats {
    pub names: Vec<&'static str>,
    pub rows: Vec<i64>,
}

impl StepStats {
    pub fn new(names: Vec<&'static str>, steps: u64) -> Self {
        let w = names.len();
        StepStats {
            names,
            rows: Vec::with_capacity((steps as usize + 1).min(1 << 24) * w),
        }
    }

    pub fn push(&mut self, values: &[i64]) {
        self.rows.extend_from_slice(values);
    }

    /// Writes to `path` if one was asked for (`--stats`); the error names the file.
    pub fn write_to(&self, path: Option<&Path>) -> Result<(), RunError> {
        match path {
            Some(p) => self
                .write(p)
                .map_err(|e| RunError::Io(format!("cannot write {}: {e}", p.display()))),
            None => Ok(()),
        }
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", self.names.join(","))?;
        for r in self.rows.chunks_exact(self.names.len()) {
            let line: Vec<String> = r.iter().map(|v| v.to_string()).collect();
            writeln!(w, "{}", line.join(","))?;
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
