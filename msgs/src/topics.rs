//! Topic and node names: the single source of truth.
//!
//! | topic                            | type                        | publisher | subscribers |
//! |----------------------------------|-----------------------------|-----------|-------------|
//! | `/leader/state`                  | `mas_msgs/AgentState`       | leader    | followers with b_j > 0, recorder |
//! | `/follower_{j}/state`            | `mas_msgs/AgentState`       | follower j| followers k with a_kj > 0 |
//! | `/follower_{j}/measurement`      | `mas_msgs/AgentState`       | plant     | follower j, recorder |
//! | `/follower_{j}/control`          | `mas_msgs/Control`          | follower j| plant, recorder |
//! | `/follower_{j}/controller_state` | `mas_msgs/ControllerState`  | follower j| recorder |
//! | `/clock`                         | `rosgraph_msgs/Clock`       | plant     | all |
//!
//! A topic's publisher is its owner: nodes take its samples only from that node's writers
//! (`mas_node::provenance`, [`peer`]), and a secure run's permissions allow only it to publish.
//!
//! Agent ids: 0 is the leader, `j >= 1` is follower `j`. Nodes: `/leader`,
//! `/follower_{j}`, `/plant`, `/recorder`, all in the root namespace.
//!
//! ros2-client wants its own name types: topics as [`Name`] (built with
//! [`Name::parse`], absolute when starting with `/`) and nodes as
//! [`NodeName`] (namespace + base name, e.g. `("/", "follower_3")`). The
//! `*_name()` helpers return those; DDS sees topic `/a/b` as `rt/a/b`.

use std::fmt;

use ros2_client::{names::NameError, MessageTypeName, Name, NodeName};

use crate::msg::{AgentState, Clock, Control, ControllerState, RosMessageType};

pub const LEADER_STATE: &str = "/leader/state";
pub const CLOCK: &str = "/clock";

pub const LEADER_NODE: &str = "/leader";
pub const PLANT_NODE: &str = "/plant";
pub const RECORDER_NODE: &str = "/recorder";

/// The leader's agent id.
pub const LEADER_AGENT: u32 = 0;

pub fn follower_state(j: u32) -> String {
    format!("/follower_{j}/state")
}
pub fn follower_measurement(j: u32) -> String {
    format!("/follower_{j}/measurement")
}
pub fn follower_control(j: u32) -> String {
    format!("/follower_{j}/control")
}
pub fn follower_controller_state(j: u32) -> String {
    format!("/follower_{j}/controller_state")
}
pub fn follower_node(j: u32) -> String {
    format!("/follower_{j}")
}

/// Node `default_fqn` (e.g. `/plant`) in the namespace of `own_fqn` (e.g. `/fleet/follower_1`
/// gives `/fleet/plant`): the node a topic's samples must come from (`mas_node::provenance`).
pub fn peer(own_fqn: &str, default_fqn: &str) -> String {
    let ns = own_fqn.rsplit_once('/').map_or("", |(ns, _)| ns);
    format!("{ns}/{}", default_fqn.trim_start_matches('/'))
}

/// Every node of a run with `n_followers`, in the namespace of `own_fqn`.
pub fn run_nodes(own_fqn: &str, n_followers: u32) -> Vec<String> {
    [NodeId::Leader, NodeId::Plant, NodeId::Recorder]
        .into_iter()
        .chain((1..=n_followers).map(NodeId::Follower))
        .map(|n| peer(own_fqn, &n.name()))
        .collect()
}

/// The node that owns agent `agent`'s state topic ([`agent_state`]): `/leader` for 0, else
/// `/follower_{agent}`.
pub fn agent_node(agent: u32) -> String {
    if agent == LEADER_AGENT {
        LEADER_NODE.to_owned()
    } else {
        follower_node(agent)
    }
}

/// State topic of any agent: `/leader/state` for 0, else
/// `/follower_{agent}/state`.
pub fn agent_state(agent: u32) -> String {
    if agent == LEADER_AGENT {
        LEADER_STATE.to_owned()
    } else {
        follower_state(agent)
    }
}

/// A ROS name that ros2-client rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid ROS {kind} name '{name}': {source}")]
pub struct BadName {
    pub kind: &'static str,
    pub name: String,
    #[source]
    pub source: NameError,
}

/// Parses a fully qualified topic name (e.g. `/follower_1/state`) into a
/// ros2-client [`Name`].
pub fn topic_name(topic: &str) -> Result<Name, BadName> {
    Name::parse(topic).map_err(|source| BadName {
        kind: "topic",
        name: topic.to_owned(),
        source,
    })
}

/// Parses a fully qualified node name (e.g. `/follower_1`, `/ns/plant`) into
/// a ros2-client [`NodeName`] (namespace `/` resp. `/ns`, base name after the
/// last slash).
pub fn node_name(fqn: &str) -> Result<NodeName, BadName> {
    let bad = |source| BadName {
        kind: "node",
        name: fqn.to_owned(),
        source,
    };
    let (ns, base) = match fqn.rsplit_once('/') {
        Some(("", base)) => ("/", base),
        Some((ns, base)) => (ns, base),
        None => return Err(bad(NameError::BadSlash(String::new(), fqn.to_owned()))),
    };
    NodeName::new(ns, base).map_err(bad)
}

/// Every topic of the system, with its message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TopicId {
    LeaderState,
    FollowerState(u32),
    FollowerMeasurement(u32),
    FollowerControl(u32),
    FollowerControllerState(u32),
    Clock,
}

impl TopicId {
    /// The topic of a fully qualified name (`/follower_2/state` -> `FollowerState(2)`), for any
    /// follower index >= 1; `None` if the system has no such topic.
    pub fn parse(name: &str) -> Option<TopicId> {
        match name {
            LEADER_STATE => return Some(TopicId::LeaderState),
            CLOCK => return Some(TopicId::Clock),
            _ => {}
        }
        let (j, leaf) = name.strip_prefix("/follower_")?.split_once('/')?;
        if j.starts_with('0') || !j.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let j: u32 = j.parse().ok()?;
        match leaf {
            "state" => Some(TopicId::FollowerState(j)),
            "measurement" => Some(TopicId::FollowerMeasurement(j)),
            "control" => Some(TopicId::FollowerControl(j)),
            "controller_state" => Some(TopicId::FollowerControllerState(j)),
            _ => None,
        }
    }

    /// The follower a topic belongs to (`/follower_j/...`).
    pub fn follower(&self) -> Option<u32> {
        match *self {
            TopicId::FollowerState(j)
            | TopicId::FollowerMeasurement(j)
            | TopicId::FollowerControl(j)
            | TopicId::FollowerControllerState(j) => Some(j),
            TopicId::LeaderState | TopicId::Clock => None,
        }
    }

    /// Fully qualified ROS topic name.
    pub fn name(&self) -> String {
        match *self {
            TopicId::LeaderState => LEADER_STATE.to_owned(),
            TopicId::FollowerState(j) => follower_state(j),
            TopicId::FollowerMeasurement(j) => follower_measurement(j),
            TopicId::FollowerControl(j) => follower_control(j),
            TopicId::FollowerControllerState(j) => follower_controller_state(j),
            TopicId::Clock => CLOCK.to_owned(),
        }
    }

    /// As a ros2-client [`Name`].
    pub fn ros_name(&self) -> Result<Name, BadName> {
        topic_name(&self.name())
    }

    /// ROS type carried on the topic.
    pub fn type_name(&self) -> MessageTypeName {
        match self {
            TopicId::LeaderState | TopicId::FollowerState(_) | TopicId::FollowerMeasurement(_) => {
                AgentState::type_name()
            }
            TopicId::FollowerControl(_) => Control::type_name(),
            TopicId::FollowerControllerState(_) => ControllerState::type_name(),
            TopicId::Clock => Clock::type_name(),
        }
    }

    /// The node that publishes on this topic.
    pub fn publisher_node(&self) -> NodeId {
        match *self {
            TopicId::LeaderState => NodeId::Leader,
            TopicId::FollowerMeasurement(_) | TopicId::Clock => NodeId::Plant,
            TopicId::FollowerState(j) | TopicId::FollowerControl(j) | TopicId::FollowerControllerState(j) => {
                NodeId::Follower(j)
            }
        }
    }

    /// All topics of a system with followers `1..=n_followers`.
    pub fn all(n_followers: u32) -> Vec<TopicId> {
        let mut v = vec![TopicId::Clock, TopicId::LeaderState];
        for j in 1..=n_followers {
            v.extend([
                TopicId::FollowerState(j),
                TopicId::FollowerMeasurement(j),
                TopicId::FollowerControl(j),
                TopicId::FollowerControllerState(j),
            ]);
        }
        v
    }
}

impl fmt::Display for TopicId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// Every node of the system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NodeId {
    Leader,
    Follower(u32),
    Plant,
    Recorder,
}

impl NodeId {
    /// Fully qualified node name, e.g. `/follower_2`.
    pub fn name(&self) -> String {
        match *self {
            NodeId::Leader => LEADER_NODE.to_owned(),
            NodeId::Follower(j) => follower_node(j),
            NodeId::Plant => PLANT_NODE.to_owned(),
            NodeId::Recorder => RECORDER_NODE.to_owned(),
        }
    }

    /// As a ros2-client [`NodeName`] (namespace `/`).
    pub fn node_name(&self) -> Result<NodeName, BadName> {
        node_name(&self.name())
    }

    /// Agent id of the node, for the leader and followers.
    pub fn agent(&self) -> Option<u32> {
        match *self {
            NodeId::Leader => Some(LEADER_AGENT),
            NodeId::Follower(j) => Some(j),
            NodeId::Plant | NodeId::Recorder => None,
        }
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert_eq!(TopicId::LeaderState.name(), "/leader/state");
        assert_eq!(TopicId::FollowerState(3).name(), "/follower_3/state");
        assert_eq!(TopicId::FollowerMeasurement(3).name(), "/follower_3/measurement");
        assert_eq!(TopicId::FollowerControl(12).name(), "/follower_12/control");
        assert_eq!(
            TopicId::FollowerControllerState(1).name(),
            "/follower_1/controller_state"
        );
        assert_eq!(TopicId::Clock.name(), "/clock");
        assert_eq!(agent_state(0), "/leader/state");
        assert_eq!(agent_state(2), "/follower_2/state");
        assert_eq!(NodeId::Follower(4).name(), "/follower_4");
        assert_eq!(NodeId::Plant.to_string(), "/plant");
        assert_eq!(TopicId::all(2).len(), 10);
        assert_eq!(
            run_nodes("/sim/plant", 2),
            [
                "/sim/leader",
                "/sim/plant",
                "/sim/recorder",
                "/sim/follower_1",
                "/sim/follower_2"
            ]
        );
        for t in TopicId::all(12) {
            assert_eq!(TopicId::parse(&t.name()), Some(t), "{t}");
            assert!(t.follower().is_none_or(|j| (1..=12).contains(&j)), "{t}");
        }
        for bad in [
            "/follower_0/state",
            "/follower_01/state",
            "/follower_x/state",
            "/follower_2/u",
            "/leader",
        ] {
            assert_eq!(TopicId::parse(bad), None, "{bad}");
        }
    }

    #[test]
    fn ros2_client_name_types() {
        let n = TopicId::FollowerState(3).ros_name().unwrap();
        assert!(n.is_absolute());
        assert_eq!(n.to_string(), "/follower_3/state");
        let node = NodeId::Follower(3).node_name().unwrap();
        assert_eq!(node.namespace(), "/");
        assert_eq!(node.base_name(), "follower_3");
        assert_eq!(node.fully_qualified_name(), "/follower_3");
        let dds = n.to_dds_name("rt", &node, "");
        assert_eq!(dds, "rt/follower_3/state");
        for node in [NodeId::Leader, NodeId::Plant, NodeId::Recorder] {
            assert_eq!(node.node_name().unwrap().fully_qualified_name(), node.name());
        }
        let nested = node_name("/sim/plant").unwrap();
        assert_eq!((nested.namespace(), nested.base_name()), ("/sim", "plant"));
        for t in TopicId::all(3) {
            assert!(t.ros_name().is_ok(), "{t}");
        }
    }

    #[test]
    fn bad_names_are_errors() {
        assert!(node_name("plant").is_err());
        assert!(node_name("/").is_err());
        assert!(node_name("/9lives").is_err());
        let e = topic_name("/a//b").unwrap_err();
        assert!(e.to_string().contains("'/a//b'"), "{e}");
        assert!(topic_name("/x/").is_err());
    }

    #[test]
    fn every_topic_is_published_by_its_owner() {
        let owners: Vec<(String, String)> = TopicId::all(2)
            .iter()
            .map(|t| (t.name(), t.publisher_node().name()))
            .collect();
        let want = [
            ("/clock", "/plant"),
            ("/leader/state", "/leader"),
            ("/follower_1/state", "/follower_1"),
            ("/follower_1/measurement", "/plant"),
            ("/follower_1/control", "/follower_1"),
            ("/follower_1/controller_state", "/follower_1"),
            ("/follower_2/state", "/follower_2"),
            ("/follower_2/measurement", "/plant"),
            ("/follower_2/control", "/follower_2"),
            ("/follower_2/controller_state", "/follower_2"),
        ];
        let want: Vec<(String, String)> = want.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
        assert_eq!(owners, want);
    }
}
