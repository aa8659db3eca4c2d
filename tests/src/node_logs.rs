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

/// At most this many lines of each node's log in [`stall_context`].
const STALL_TAIL: usize = 4;

/// Where a launch writing to `out` stands when a test gives up waiting for it: the step the
/// plant reached, the tail of `run/events.log`, and each node's last log lines.
pub fn stall_context(out: &Path) -> String {
    let step = std::fs::read_to_string(out.join("run/step")).unwrap_or_default();
    let mut s = format!("\n  at step {}", step.trim());
    let events = std::fs::read_to_string(out.join("run/events.log")).unwrap_or_default();
    let ev: Vec<&str> = events.lines().collect();
    for l in &ev[ev.len().saturating_sub(STALL_TAIL * 2)..] {
        s.push_str(&format!("\n  events.log: {l}"));
    }
    for p in logs_of(&out.join("logs")) {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        for l in &lines[lines.len().saturating_sub(STALL_TAIL)..] {
            s.push_str(&format!("\n  {}: {}", stem(&p), l.trim()));
        }
    }
    s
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

    #[test]
    fn a_stalled_launch_says_its_step_its_last_events_and_each_nodes_last_lines() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("run")).unwrap();
        std::fs::create_dir_all(d.path().join("logs")).unwrap();
        std::fs::write(d.path().join("run/step"), "1999\n").unwrap();
        let events: String = (1..=10).map(|i| format!("event {i}\n")).collect();
        std::fs::write(d.path().join("run/events.log"), events).unwrap();
        let log: String = (1..=6).map(|i| format!("line {i}\n")).collect();
        std::fs::write(d.path().join("logs/plant.log"), log).unwrap();
        let c = stall_context(d.path());
        assert!(c.starts_with("\n  at step 1999\n  events.log: event 3\n"), "{c}");
        assert!(c.contains("events.log: event 10\n  plant: line 3\n"), "{c}");
        assert!(c.ends_with("plant: line 6") && !c.contains("line 2"), "{c}");
        // a run dir without anything yet
        assert_eq!(stall_context(&d.path().join("none")), "\n  at step ");
    }
}
