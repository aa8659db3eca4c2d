//! A hostile rclpy peer floods every topic of a run (peer_flood.py): our nodes reject and count
//! every bad sample and the run stays the in-process computation; ROS_DOMAIN_ID 226..228.

use std::time::Duration;
use systest::*;

/// The nodes the flood must reach.
const NODES: [&str; 6] = [
    "plant",
    "leader",
    "follower_1",
    "follower_2",
    "follower_3",
    "follower_4",
];

const BASE: u32 = 226;

#[test]
fn a_hostile_rclpy_flood_is_rejected_counted_and_changes_nothing() {
    // peer_flood.py sends NaN, inf, 1e300, wrong lengths, wrong and unknown agent ids, replayed
    // (repeated and stale) steps, steps beyond the run and bad stamps to every topic, and bad
    // /clock values; the run must be the in-process computation, bit for bit. If Fast DDS never
    // matched our readers (the known interop limitation), the run is repeated, at most 3 times.
    let mut tries = Vec::new();
    for _ in 0..3 {
        let d = domain(BASE);
        let tmp = systest::tempdir();
        let fj = tmp.path().join("flood.json");
        let mut flood = start_ready(
            "rclpy flood",
            &[
                &ros2_script("peer_flood.py"),
                "--followers",
                "4",
                "--order",
                "2",
                "--last-step",
                "6000",
                // it stops at the run's last step or when told, after the run: no pause of the
                // run ends it (a 10 s idle limit did, CI of ea02dc5: 2 324 messages sent)
                "--idle",
                "0",
                "--out",
                fj.to_str().unwrap(),
            ],
            d,
        );
        // a generous deadline: two cores shared with the flood
        let run = launch(
            &scenario("paper.toml"),
            &tmp.path().join("dist"),
            &["timing.t_end=6", "timing.deadline_ms=8000"],
            d,
            Duration::from_secs(240),
        );
        assert!(
            run.status.success(),
            "launch.sh failed:\n{}\n{}",
            run.stdout,
            run.stderr
        );
        // it stops by itself once it has seen the run's last step; SIGINT only if it did not
        // (a SIGINT in its shutdown, after rclpy has given the signal back, killed it: CI of
        // 8d490ec, "flood failed" with nothing on its stderr)
        if flood.ended_within(Duration::from_secs(30)).is_none() {
            flood.interrupt();
        }
        let st = flood.wait_timeout(Duration::from_secs(60));
        assert!(st.success(), "the flood failed: {st}");
        let sent = read_json(&fj);
        let total_sent: u64 = sent["sent"]
            .as_object()
            .map_or(0, |m| m.values().filter_map(|v| v.as_u64()).sum());
        eprintln!(
            "the flood sent {total_sent} messages in {} rounds: {}; newest genuine step it saw {}, genuine messages {}, taken {}",
            sent["rounds"], sent["sent"], sent["seen_steps"], sent["genuine"], sent["taken"]
        );
        let s = read_json(&run.out.join("summary.json"));
        let rejected = s["distributed"]["rejected"].as_object().unwrap().clone();
        let logs: Vec<String> = NODES
            .iter()
            .map(|n| std::fs::read_to_string(run.out.join(format!("logs/{n}.log"))).unwrap())
            .collect();
        // every node rejected something: the flood reached it
        let reached = logs.iter().all(|l| l.contains("messages rejected during the run")) && !rejected.is_empty();
        let quiet: Vec<&str> = NODES
            .iter()
            .zip(&logs)
            .filter(|(_, l)| !l.contains("messages rejected during the run"))
            .map(|(n, _)| *n)
            .collect();
        tries.push(format!(
            "sent {total_sent}; nodes that rejected nothing: {quiet:?}; reasons at the recorder: {}",
            rejected.len()
        ));
        if !reached {
            eprintln!("retrying: {}", tries.last().unwrap());
            continue;
        }
        let causes: Vec<String> = tries[..tries.len() - 1]
            .iter()
            .map(|t| format!("the flood's Fast DDS writers did not reach every node ({t})"))
            .collect();
        note(
            "TRIES",
            "ros2_flood::a_hostile_rclpy_flood_is_rejected_counted_and_changes_nothing",
            tries.len(),
            &causes,
        );
        // the trajectories are those of the in-process simulator, to the last bit
        let sim = tmp.path().join("sim");
        simulate(&run.out.join("scenario.toml"), &sim);
        assert_same_record(
            &run.out.join("trajectories.csv"),
            &sim.join("trajectories.csv"),
            &format!(
                "the flood changed the run; {}",
                misses_context(&run.out.join("summary.json"))
            ),
        );
        assert_eq!(s["distributed"]["missing_samples"], 0);
        // rejections are counted by reason (no unbounded keys) and logged at most once a second
        // per reason
        let reasons: std::collections::BTreeSet<&str> =
            rejected.keys().map(|k| k.split_once(": ").unwrap().1).collect();
        for r in [
            "non-finite value",
            "wrong length",
            "unexpected agent id",
            "bad stamp",
            "step beyond the run's last step",
        ] {
            assert!(reasons.contains(r), "recorder never rejected '{r}': {reasons:?}");
        }
        assert!(reasons.len() <= 10, "{reasons:?}");
        let all = logs.join("\n");
        for r in [
            "non-finite value",
            "value out of bounds",
            "wrong length",
            "unexpected agent id",
            "step beyond the run's last step",
            // (a repeated copy of a genuine message mostly arrives after its step: stale, so
            // "duplicate step" is not asserted here; validate's unit tests and `mas dst` are)
            "stale step",
            "clock went backwards",
            "clock jumped ahead",
        ] {
            assert!(all.contains(r), "no node reported '{r}'");
        }
        // what the nodes and the recorder counted is a share of what the flood sent, noted, not
        // asserted: it is a rate (a topic nobody of ours reads, follower 4's state, counts
        // nothing; the flood's Fast DDS writers keep the last 1 000 samples, and what a busy
        // socket dropped is repaired only at their next HEARTBEAT, if still held: 2026-12-24,
        // 37 343 at the nodes of 215 639 sent; CI of 2026-12-25, 27 280 of 70 307)
        let at_nodes: u64 = logs
            .iter()
            .filter_map(|l| l.lines().rev().find_map(|x| x.split("rejected=").nth(1)))
            .filter_map(|t| t.split_whitespace().next()?.parse::<u64>().ok())
            .sum();
        let at_recorder: u64 = rejected.values().filter_map(|v| v.as_u64()).sum();
        note(
            "NOTE",
            "ros2_flood::a_hostile_rclpy_flood_is_rejected_counted_and_changes_nothing",
            0,
            &[format!(
                "counted {at_nodes} at the nodes and {at_recorder} at the recorder of {total_sent} sent"
            )],
        );
        assert!(
            at_nodes > 0 && at_recorder > 0,
            "counted {at_nodes} rejections at the nodes and {at_recorder} at the recorder of {total_sent} bad messages sent"
        );
        let plant = &logs[0];
        let rejected_lines: Vec<&str> = plant.lines().filter(|l| l.contains("rejected:")).collect();
        let lines = rejected_lines.len();
        // at most one line a second per topic and reason (at most 10 reasons, as above): the
        // bound from the lines' own time span (ISO stamps, seconds of the day)
        let secs = |l: &str| -> Option<f64> {
            let t = l.split_whitespace().next()?.split('T').nth(1)?.trim_end_matches('Z');
            let mut p = t.split(':').map(|x| x.parse::<f64>().ok());
            Some(p.next()?? * 3600.0 + p.next()?? * 60.0 + p.next()??)
        };
        let span = match (
            rejected_lines.first().and_then(|l| secs(l)),
            rejected_lines.last().and_then(|l| secs(l)),
        ) {
            (Some(a), Some(b)) => (b - a).max(0.0),
            _ => 0.0,
        };
        let topics: std::collections::BTreeSet<&str> = rejected_lines
            .iter()
            .filter_map(|l| l.split("topic=").nth(1).and_then(|t| t.split_whitespace().next()))
            .collect();
        let bound = topics.len().max(1) as f64 * 10.0 * (span + 1.0);
        let total: u64 = plant
            .lines()
            .find_map(|l| l.split("rejected=").nth(1))
            .and_then(|t| t.split_whitespace().next())
            .and_then(|t| t.parse().ok())
            .expect("plant's rejection total");
        // the plant counts every rejection and logs a few: more of them than lines
        assert!(
            (lines as f64) <= bound && (lines as u64) < total,
            "rate-limited: {lines} log lines for {total} rejections on {} topics over {span:.1} s (at most {bound})",
            topics.len()
        );
        return;
    }
    panic!("the flood never reached every node in 3 runs: {tries:?}");
}
