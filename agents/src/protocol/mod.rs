//! The node protocols as sans-IO machines ([`mas_msgs::machine::Machine`]): events in (a sample
//! with its writer's node and step, a timer, a parameter change, start or resume from a
//! checkpoint), actions out (publish, checkpoint, subscribe, report, finish or fail). The DDS
//! drivers (`node`) and the deterministic simulation (`dst`) run the same machines.
//!
//! Layer: imports `bounds`, `control`, `plant`, `scenario` and `record` (its tests `sim`).

pub mod assembly;
pub mod follower;
pub mod plant;
pub mod recorder;

use crate::record::Divergence;
use crate::scenario::Scenario;

/// Why a node's protocol ended its run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// A peer sent nothing for the step within `timing.absent_timeout_s` under `on_absent = "wait"`.
    #[error(
        "no {what} from {} for step {step} within timing.absent_timeout_s = {timeout_s} s \
         (timing.on_absent = \"wait\"): giving up", nodes.join(", ")
    )]
    Absent {
        nodes: Vec<String>,
        what: &'static str,
        step: u64,
        timeout_s: f64,
    },
    /// Real time: followers that sent no control of step 0 within `timing.absent_timeout_s`.
    #[error(
        "real time: no control of step 0 from {} within timing.absent_timeout_s = {timeout_s} s",
        followers.iter().map(|j| format!("follower {j}")).collect::<Vec<_>>().join(", ")
    )]
    Unanswered { followers: Vec<usize>, timeout_s: f64 },
    /// The plant, the clock master, sent no measurement for that long.
    #[error("no measurement from /plant for {waited_s:.1} s while waiting for step {step}: the plant is gone")]
    PlantGone { step: u64, waited_s: f64 },
    /// A state left the divergence bound.
    #[error("diverged: follower {follower} at t = {t} s (step {step}): {reason}")]
    Diverged {
        follower: usize,
        t: f64,
        step: u64,
        reason: String,
    },
    /// A checkpoint that does not fit this node.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("internal: {0}")]
    Internal(String),
}

/// [`Divergence::check_x`] for every follower's state at step k, as `mas simulate` words it.
pub fn check_divergence(sc: &Scenario, k: u64, x: &[f64]) -> Result<(), ProtocolError> {
    for (j, xj) in x.chunks_exact(sc.n).enumerate() {
        if let Some(reason) = Divergence::check_x(sc.divergence_bound, xj) {
            return Err(ProtocolError::Diverged {
                follower: j + 1,
                t: sc.timing.t(k),
                step: k,
                reason,
            });
        }
    }
    Ok(())
}

impl From<ProtocolError> for mas_node::RunError {
    /// A peer absent past its time-out or the plant gone: exit 4; a divergence: 3; a
    /// checkpoint that does not fit: 2; a bug: 1.
    fn from(e: ProtocolError) -> Self {
        use mas_node::RunError;
        match e {
            ProtocolError::Absent { .. } | ProtocolError::Unanswered { .. } | ProtocolError::PlantGone { .. } => {
                RunError::PeerAbsent(e.to_string())
            }
            ProtocolError::Diverged { .. } => RunError::Divergence(e.to_string()),
            ProtocolError::Checkpoint(_) => RunError::Input(e.to_string()),
            ProtocolError::Internal(m) => RunError::Internal(m),
        }
    }
}
