//! What the nodes' logs (`logs/*.log` of a run) say about a failed comparison: where restarted
//! nodes resumed, and what RustDDS said about the topics whose samples are missing.

use std::path::{Path, PathBuf};

/// At most this many RustDDS lines per node and topic.
const MAX_LINES: usize = 12;

fn logs_of(dir: &Path) -> Vec<PathBuf> {
    let Ok(d) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut names: Vec<PathBuf> = d
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "log"))
        .collect();
    names.sort();
    names
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The log lines in which a restarted node says where it resumed, one per line, named.
pub fn resumed_lines(logs: &Path) -> String {
    let mut out = String::new();
    for p in logs_of(logs) {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        for l in text.lines().filter(|l| l.contains("resuming")) {
            out.push_str(&format!("\n  {}: {}", stem(&p), l.trim()));
        }
    }
    out
}

/// Whether `line` is RustDDS's word on a match of `rt_topic`'s endpoints: matched, removed,
/// lost, asked again or GAPped (logged with `rustdds::rtps::writer=info,rustdds::rtps::reader=info`).
fn is_match_event(line: &str, rt_topic: &str) -> bool {
    const EVENTS: [&str; 6] = [
        "Matched new remote",
        "Removed reader proxy",
        "reader_lost",
        "Asking writer",
        "giving up",
        "Rediscovered",
    ];
    line.contains(rt_topic) && EVENTS.iter().any(|e| line.contains(e))
}

/// Per node, how often DDS Security failed to decode or encode a submessage, and RustDDS's
/// match events of each of `topics` (ROS names: `/follower_3/controller_state`).
pub fn dds_lines(logs: &Path, topics: &[String]) -> String {
    let mut out = String::new();
    for p in logs_of(logs) {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        let decode = text.matches("Submessage decoding failed").count();
        let encode = text.matches("Encoding failed").count();
        if decode + encode > 0 {
            out.push_str(&format!(
                "\n  {}: {decode} submessages undecodable, {encode} messages not encoded",
                stem(&p)
            ));
        }
        for t in topics {
            let rt = format!("\"rt{t}\"");
            let events: Vec<&str> = text.lines().filter(|l| is_match_event(l, &rt)).collect();
            for l in events.iter().take(MAX_LINES) {
                out.push_str(&format!("\n  {}: {}", stem(&p), l.trim()));
            }
            if events.len() > MAX_LINES {
                out.push_str(&format!(
                    "\n  {}: ... {} more on {t}",
                    stem(&p),
                    events.len() - MAX_LINES
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_match_events_of_a_missing_topic_and_the_security_failures_are_named() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(
            d.path().join("recorder.log"),
            "t INFO Matched new remote writer on topic=\"rt/follower_3/controller_state\" writer=W\n\
             t INFO Matched new remote writer on topic=\"rt/follower_3/state\" writer=W\n\
             t ERROR Submessage decoding failed: x\n\
             t WARN resuming the record\n",
        )
        .unwrap();
        std::fs::write(
            d.path().join("plant.out"),
            "Matched new remote writer \"rt/follower_3/controller_state\"",
        )
        .unwrap();
        let topics = ["/follower_3/controller_state".to_string()];
        assert_eq!(
            dds_lines(d.path(), &topics),
            "\n  recorder: 1 submessages undecodable, 0 messages not encoded\
             \n  recorder: t INFO Matched new remote writer on topic=\"rt/follower_3/controller_state\" writer=W"
        );
        assert_eq!(resumed_lines(d.path()), "\n  recorder: t WARN resuming the record");
        assert_eq!(dds_lines(d.path(), &[]).lines().count(), 2);
    }
}
