//! What goes into follower j's machine and what comes out of it.
//!
//! Layer: protocol.

use crate::control::controller::ControllerMemory;
use crate::control::faults::LinkPolicy;
use crate::control::law::LawParams;
use crate::protocol::ProtocolError;
use mas_msgs::machine::Nanos;
use mas_msgs::{AgentState, Control, ControllerState};
use std::collections::BTreeSet;

/// Follower j after answering step `step`: what a restarted follower resumes from
/// (`follower --checkpoint FILE --resume`), written before its control of that step goes out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FollowerCheckpoint {
    pub step: u64,
    pub memory: ControllerMemory,
    /// The last value of each in-link (neighbours in order, then the leader): what `hold` uses.
    pub held: Vec<Option<(u64, Vec<f64>)>>,
    pub deadline_misses: u64,
    pub state: AgentState,
    pub control: Control,
    pub controller_state: ControllerState,
}

/// Link faults set at run time: sources to ignore and the policy for missing or ignored links.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Links {
    pub dropped: BTreeSet<u32>,
    pub policy: LinkPolicy,
}

/// What arrives at follower j.
#[derive(Debug, Clone)]
pub enum FollowerEvent {
    /// Its own measurement from the plant, `late_ns` longer on the way than the fastest one.
    Measurement { msg: AgentState, late_ns: i64 },
    /// An in-link source's state (agent `from`, 0 = the leader), from its owner's writer.
    State { from: u32, msg: AgentState },
    /// A sample that could not be decoded, on `topic`.
    Undecodable { topic: String, error: String },
    /// Run-time parameters: the law's gains and the link faults.
    Params { law: LawParams, links: Links },
    /// The plant's /clock (lockstep: past the last step, the run is complete).
    Clock(mas_msgs::Clock),
}

/// Per-step event times of the step just answered [driver ns].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepTimes {
    pub step: u64,
    pub meas_recv: Nanos,
    pub inputs_ready: Nanos,
    /// Real time: the oldest in-link input's age in steps (lockstep: 0).
    pub max_input_age: u64,
}

/// What follower j asks its driver for, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum FollowerAction {
    PublishState(AgentState),
    PublishControl(Control),
    PublishControllerState(ControllerState),
    /// Write this checkpoint (before the control that follows it goes out).
    Checkpoint(Box<FollowerCheckpoint>),
    /// Subscribe to agent a's state topic (a switching graph), or drop that subscription.
    Subscribe(u32),
    Unsubscribe(u32),
    Step(StepTimes),
    /// The run's last step is answered (real time: or the plant has stopped).
    Finished {
        steps: u64,
        deadline_misses: u64,
    },
    Failed(ProtocolError),
}

/// How follower j is set up: what its driver knows before the first event.
#[derive(Debug, Clone)]
pub struct FollowerSetup {
    /// 0-based.
    pub j: usize,
    /// Keep every subscription once made (secured runs, see the node driver).
    pub keep_subscriptions: bool,
    pub resume: Option<FollowerCheckpoint>,
    /// A resumed follower's controller states of the steps before its checkpoint's (its
    /// journal, oldest first): said again for the record, which may not have had them.
    pub replay: Vec<ControllerState>,
}
