//! What rosbag2 keeps beside the messages, written as rosbag2 (Kilted, metadata version 9)
//! writes it: each channel's `offered_qos_profiles` (a YAML list) and `topic_type_hash`, and the
//! bag directory's `metadata.yaml`, which `ros2 bag info/play` and `rosbags` read.

use ros2_client::qos::{Durability, History, Liveliness, Reliability};
use ros2_client::QosProfile;
use std::collections::BTreeMap;
use std::time::Duration;

/// `rosbag2_storage::BagMetadata::version` of Jazzy and Kilted.
pub const METADATA_VERSION: u32 = 9;
/// Channel metadata key of the offered QoS profiles (the `ros2` MCAP profile requires it).
pub const OFFERED_QOS_PROFILES: &str = "offered_qos_profiles";
/// Channel metadata key of the RIHS01 type hash.
pub const TOPIC_TYPE_HASH: &str = "topic_type_hash";
/// The file name of a bag directory's metadata.
pub const METADATA_FILE: &str = "metadata.yaml";
/// `RMW_DURATION_INFINITE` as rosbag2 writes it: `{sec: 9223372036, nsec: 854775807}`.
const INFINITE: (u64, u64) = (9_223_372_036, 854_775_807);

/// One topic of a bag as rosbag2 describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicMeta {
    pub name: String,
    /// `pkg/msg/Name`.
    pub ros_type: String,
    /// `RIHS01_<hex>`.
    pub type_hash: String,
    /// The QoS of each writer of the topic.
    pub offered_qos: Vec<QosProfile>,
}

impl TopicMeta {
    /// The MCAP channel metadata rosbag2's MCAP storage plugin writes and reads.
    pub fn channel_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            (OFFERED_QOS_PROFILES.to_string(), qos_yaml(&self.offered_qos, "")),
            (TOPIC_TYPE_HASH.to_string(), self.type_hash.clone()),
        ])
    }
}

fn duration(d: Option<Duration>) -> (u64, u64) {
    d.map_or(INFINITE, |d| (d.as_secs(), u64::from(d.subsec_nanos())))
}

/// A list of profiles as `rosbag2_storage::serialize_rclcpp_qos_vector` (version 9) dumps it,
/// every line after the first indented by `indent` (no trailing newline; `[]` for none).
pub fn qos_yaml(profiles: &[QosProfile], indent: &str) -> String {
    if profiles.is_empty() {
        return "[]".into();
    }
    let mut lines = Vec::new();
    for p in profiles {
        let (history, depth) = match p.history {
            History::KeepLast { depth } => ("keep_last", depth),
            History::KeepAll => ("keep_all", 0),
        };
        let reliability = match p.reliability {
            Reliability::Reliable { .. } => "reliable",
            Reliability::BestEffort => "best_effort",
        };
        let durability = match p.durability {
            Durability::Volatile => "volatile",
            Durability::TransientLocal => "transient_local",
        };
        let liveliness = match p.liveliness {
            Liveliness::Automatic => "automatic",
            Liveliness::ManualByTopic => "manual_by_topic",
        };
        lines.push(format!("- history: {history}"));
        lines.push(format!("  depth: {depth}"));
        lines.push(format!("  reliability: {reliability}"));
        lines.push(format!("  durability: {durability}"));
        for (key, d) in [("deadline", p.deadline), ("lifespan", p.lifespan)] {
            let (s, ns) = duration(d);
            lines.extend([format!("  {key}:"), format!("    sec: {s}"), format!("    nsec: {ns}")]);
        }
        lines.push(format!("  liveliness: {liveliness}"));
        let (s, ns) = duration(p.liveliness_lease);
        lines.extend([
            "  liveliness_lease_duration:".to_string(),
            format!("    sec: {s}"),
            format!("    nsec: {ns}"),
        ]);
        lines.push("  avoid_ros_namespace_conventions: false".into());
    }
    lines.join(&format!("\n{indent}"))
}

/// One file of a bag, with what it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct FileInfo {
    /// Relative to the bag directory.
    pub path: String,
    pub start_ns: u64,
    pub duration_ns: u64,
    pub messages: u64,
}

/// `metadata.yaml` of a bag directory holding `files` (MCAP) with `topics` and their counts.
pub fn metadata_yaml(files: &[FileInfo], topics: &[(TopicMeta, u64)]) -> String {
    let start = files.iter().map(|f| f.start_ns).min().unwrap_or(0);
    let end = files.iter().map(|f| f.start_ns + f.duration_ns).max().unwrap_or(0);
    let total: u64 = topics.iter().map(|(_, n)| n).sum();
    let mut y = String::from("rosbag2_bagfile_information:\n");
    let mut line = |depth: usize, s: &str| {
        y.push_str(&"  ".repeat(depth));
        y.push_str(s);
        y.push('\n');
    };
    line(1, &format!("version: {METADATA_VERSION}"));
    line(1, "storage_identifier: mcap");
    line(1, "duration:");
    line(2, &format!("nanoseconds: {}", end - start));
    line(1, "starting_time:");
    line(2, &format!("nanoseconds_since_epoch: {start}"));
    line(1, &format!("message_count: {total}"));
    line(1, "topics_with_message_count:");
    for (t, n) in topics {
        line(2, "- topic_metadata:");
        line(4, &format!("name: {}", t.name));
        line(4, &format!("type: {}", t.ros_type));
        line(4, "serialization_format: cdr");
        line(4, "offered_qos_profiles:");
        line(5, &qos_yaml(&t.offered_qos, &"  ".repeat(5)));
        line(4, &format!("type_description_hash: {}", t.type_hash));
        line(3, &format!("message_count: {n}"));
    }
    line(1, "compression_format: \"\"");
    line(1, "compression_mode: \"\"");
    line(1, "relative_file_paths:");
    for f in files {
        line(2, &format!("- {}", f.path));
    }
    line(1, "files:");
    for f in files {
        line(2, &format!("- path: {}", f.path));
        line(3, "starting_time:");
        line(4, &format!("nanoseconds_since_epoch: {}", f.start_ns));
        line(3, "duration:");
        line(4, &format!("nanoseconds: {}", f.duration_ns));
        line(3, &format!("message_count: {}", f.messages));
    }
    line(1, "custom_data: ~");
    line(1, "ros_distro: kilted");
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What rosbag2 (Jazzy/Kilted) writes for rclcpp's default publisher QoS, keep-last 10.
    const RCLCPP_DEFAULT: &str = "- history: keep_last
  depth: 10
  reliability: reliable
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false";

    #[test]
    fn qos_is_written_as_rosbag2_dumps_it() {
        let p = mas_msgs::qos::lockstep(10);
        assert_eq!(qos_yaml(std::slice::from_ref(&p), ""), RCLCPP_DEFAULT);
        let clock = qos_yaml(&[mas_msgs::qos::clock()], "");
        assert!(
            clock.starts_with("- history: keep_last\n  depth: 1\n  reliability: best_effort\n"),
            "{clock}"
        );
        let tl = p
            .clone()
            .durability(Durability::TransientLocal)
            .deadline(Some(Duration::from_millis(1500)));
        let two = qos_yaml(&[p, tl], "  ");
        assert_eq!(two.matches("- history").count(), 2, "{two}");
        assert!(
            two.contains("\n    durability: transient_local\n    deadline:\n      sec: 1\n      nsec: 500000000"),
            "{two}"
        );
        assert_eq!(qos_yaml(&[], ""), "[]");
    }

    #[test]
    fn metadata_lists_every_topic_and_file_with_its_counts() {
        let t = TopicMeta {
            name: "/clock".into(),
            ros_type: "rosgraph_msgs/msg/Clock".into(),
            type_hash: "RIHS01_692f".into(),
            offered_qos: vec![mas_msgs::qos::clock()],
        };
        let files = [
            FileInfo {
                path: "run.mcap".into(),
                start_ns: 0,
                duration_ns: 2_000_000_000,
                messages: 7,
            },
            FileInfo {
                path: "run.1.mcap".into(),
                start_ns: 2_000_000_000,
                duration_ns: 1_000,
                messages: 3,
            },
        ];
        let y = metadata_yaml(&files, &[(t, 10)]);
        for want in [
            "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n",
            "  duration:\n    nanoseconds: 2000001000\n",
            "  message_count: 10\n",
            "    - topic_metadata:\n        name: /clock\n        type: rosgraph_msgs/msg/Clock\n",
            "        offered_qos_profiles:\n          - history: keep_last\n            depth: 1\n",
            "        type_description_hash: RIHS01_692f\n      message_count: 10\n",
            "  relative_file_paths:\n    - run.mcap\n    - run.1.mcap\n",
            "    - path: run.1.mcap\n      starting_time:\n        nanoseconds_since_epoch: 2000000000\n",
        ] {
            assert!(y.contains(want), "missing\n{want}\nin\n{y}");
        }
    }
}
