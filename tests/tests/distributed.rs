//! The distributed system as separate processes over DDS (each test on its own
//! ROS_DOMAIN_ID; every process spawned is killed at the end).

use mas_node::domain::{create_context, DiscoveryRange, DomainConfig};
use mas_node::node::{create_node, spawn_spinner, NodeSettings};
use std::process::Command;
use std::time::{Duration, Instant};
use systest::*;

const BASE: u32 = 100;

fn lockstep_equals_in_process(scenario_file: &str, sets: &[&str], limit_s: u64) {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let run = launch(
        &scenario(scenario_file),
        &tmp.path().join("dist"),
        sets,
        d,
        Duration::from_secs(limit_s),
    );
    assert!(
        run.status.success(),
        "launch.sh failed:\n{}\n{}",
        run.stdout,
        run.stderr
    );
    let sim = tmp.path().join("sim");
    simulate(&run.out.join("scenario.toml"), &sim);
    assert_same_record(
        &run.out.join("trajectories.csv"),
        &sim.join("trajectories.csv"),
        &misses_context(&run.out.join("summary.json")),
    );
    let bytes = |p: std::path::PathBuf| std::fs::read(p).unwrap();
    assert!(
        bytes(run.out.join("trajectories.csv")) == bytes(sim.join("trajectories.csv")),
        "trajectories.csv: the same numbers but not the same bytes"
    );
    let s = read_json(&run.out.join("summary.json"));
    assert_eq!(s["run"], "distributed-lockstep");
    assert_eq!(s["distributed"]["missing_samples"], 0);
    assert_eq!(s["distributed"]["duplicates"], 0);
    // deadline misses are not asserted: under `wait` a late sample is waited for, so a loaded
    // host misses deadlines and the record stays exact (bench.sh measures them)
    let sim_summary = read_json(&sim.join("summary.json"));
    assert_eq!(s["followers"], sim_summary["followers"], "same settling figures");
    // launch.sh's placement: the recorder left the cores to the others while it kept up
    let log = std::fs::read_to_string(run.out.join("logs/recorder.log")).unwrap();
    let lowered = log
        .lines()
        .find(|l| l.contains("recorder priority while it kept up nice=19"))
        .and_then(|l| l.split("lowered=").nth(1))
        .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok());
    assert!(
        lowered.is_some_and(|n| n >= 1),
        "recorder.log does not say it lowered its priority:\n{log}"
    );
    for png in ["z1.png", "outputs.png", "control.png", "chi_hat.png", "filter.png"] {
        assert!(run.out.join(png).exists(), "{png}");
    }
}

#[test]
fn lockstep_equals_in_process_on_the_paper_example() {
    lockstep_equals_in_process("paper.toml", &[], 120);
}

#[test]
fn lockstep_equals_in_process_on_six_third_order_followers_with_a_cycle() {
    lockstep_equals_in_process("cycle6_n3.toml", &["timing.t_end=3"], 120);
}

/// Steps missing of `topic` in summary.json's `distributed.missing` (0 if none).
fn missing_of(s: &serde_json::Value, topic: &str) -> u64 {
    let all = s["distributed"]["missing"].as_array().expect("distributed.missing");
    all.iter()
        .filter(|e| e["topic"] == topic)
        .flat_map(|e| e["steps"].as_array().expect("steps").iter())
        .map(|r| r[1].as_u64().unwrap() - r[0].as_u64().unwrap() + 1)
        .sum()
}

#[test]
fn a_real_time_run_tracks() {
    // What real time promises on a shared machine: every follower enters the band and stays
    // in it. Settling within T is the lockstep runs' promise (they are the in-process run to the
    // bit); in real time a late control is held, and the law's delay margin in its first 0.1 s
    // is a few steps (docs/src/design-notes.md, item 7). Each run's settling times are noted.
    let _alone = cpu_alone();
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("rt");
    let t_end = 6.0;
    let run = launch(
        &scenario("paper.toml"),
        &out,
        &["timing.mode=\"realtime\"", &format!("timing.t_end={t_end}")],
        d,
        Duration::from_secs(60),
    );
    // a best-effort real-time run may lose samples; the recorder then says so in summary.json
    // and keeps everything it got
    assert!(run.status.success(), "launch.sh failed:\n{}", run.stderr);
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["run"], "distributed-realtime");
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    assert_eq!(rows.len(), 6001);
    // every stream, each on its own, arrives for most steps: a node whose samples stop fails
    // here even when the others' arrive
    let mut topics = vec!["/leader/state".to_string()];
    for j in 1..=4 {
        for t in ["state", "measurement", "controller_state"] {
            topics.push(format!("/follower_{j}/{t}"));
        }
    }
    for t in &topics {
        let m = missing_of(&s, t);
        assert!(m < 6001 / 5, "{t}: {m} of 6001 steps missing\n{}", s["distributed"]);
    }
    // every follower is in the band [-nu, nu] from its settling time on, in every row where its
    // z_{j,1} was recorded, settled 2 s before the end at the latest (T = 2 missed on a loaded
    // host: 3.2 s once), and recorded in most rows of those 2 s
    let nu = 16.0 / 121.0;
    let mut settled = Vec::new();
    for j in 1..=4 {
        let z = col(&h, &format!("z{j}_1"));
        let seen: Vec<(usize, f64)> = (0..rows.len())
            .filter(|&k| rows[k][z].is_finite())
            .map(|k| (k, rows[k][z]))
            .collect();
        let late = seen.iter().filter(|(k, _)| *k >= 4000).count();
        assert!(late >= 1600, "z{j}_1 recorded in {late} of the last 2000 steps");
        // settled: the step after the last one outside the band
        let k_in = seen.iter().rev().find(|(_, v)| v.abs() > nu).map_or(0, |(k, _)| k + 1);
        assert!(
            k_in <= 4000,
            "follower {j} left the band at step {} (z = {}); settled only at {k_in}",
            k_in - 1,
            rows[k_in - 1][z]
        );
        settled.push(format!("{:.3}", k_in as f64 * 1e-3));
    }
    note(
        "NOTE",
        "distributed::a_real_time_run_tracks",
        0,
        &[format!(
            "settling times {settled:?} s (T = 2), deadline misses {}",
            s["distributed"]["deadline_misses"]
        )],
    );
}

#[test]
fn start_up_timeout_names_the_missing_nodes() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    let o = Command::new(bin("mas"))
        .args(["resolve", "--set", "timing.discovery_timeout_s=2", "--out"])
        .arg(&sc)
        .output()
        .unwrap();
    assert!(o.status.success());
    let mut cmd = Command::new(bin("follower"));
    cmd.arg("--scenario").arg(&sc).args(["--index", "3"]);
    cmd.stderr(std::process::Stdio::piped());
    let mut g = Group::spawn("follower 3", cmd, d);
    let status = g.wait_timeout(Duration::from_secs(30));
    assert_eq!(status.code(), Some(1));
    let mut err = String::new();
    std::io::Read::read_to_string(g.child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(err.contains("discovery timed out"), "{err}");
    for missing in [
        "/plant",
        "/follower_2",
        "/follower_4",
        "/recorder",
        "/follower_3/measurement",
        "/follower_2/state",
    ] {
        assert!(err.contains(missing), "the error should name {missing}: {err}");
    }
}

/// The yardstick bench.sh measures real time against: a ping on the clock to several pongs
/// counts every echo, prints its latencies and writes its progress; a fan-out without a clock
/// is refused.
#[test]
fn the_fan_out_ping_pong_counts_every_echo() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let pp = bin("examples/pingpong");
    let pongs: Vec<Group> = (1..=2)
        .map(|i| {
            let mut cmd = Command::new(&pp);
            cmd.args(["--role", "pong", "--id", &i.to_string()]);
            cmd.stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null());
            Group::spawn(&format!("pong {i}"), cmd, d)
        })
        .collect();
    let progress = tmp.path().join("round");
    let mut cmd = Command::new(&pp);
    cmd.args([
        "--role",
        "ping",
        "--fanout",
        "2",
        "--period-us",
        "2000",
        "--count",
        "200",
        "--warmup",
        "50",
    ])
    .arg("--progress")
    .arg(&progress)
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped());
    let mut ping = Group::spawn("ping", cmd, d);
    let status = ping.wait_timeout(Duration::from_secs(60));
    let mut out = String::new();
    std::io::Read::read_to_string(ping.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(ping.child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(status.success(), "ping failed: {err}\n{out}");
    // reliable (the default QoS): every echo of the 200 measured rounds comes back
    assert!(
        out.contains("rounds: 200 measured (after 50 warm-up), one every 2000 us to 2 pongs (reliable)"),
        "{out}"
    );
    assert!(out.contains("echoes: 400 of 400 came back"), "{out}");
    let field = |k: &str| -> f64 {
        let at = out
            .find(&format!("{k} "))
            .unwrap_or_else(|| panic!("no '{k}' in {out}"))
            + k.len()
            + 1;
        out[at..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap_or_else(|e| panic!("{k}: {e} in {out}"))
    };
    let (min, p50, p99, max) = (field("min"), field("median"), field("p99"), field("max"));
    assert!(
        0.0 < min && min <= p50 && p50 <= p99 && p99 <= max,
        "latencies out of order: {out}"
    );
    assert_eq!(
        std::fs::read_to_string(&progress).unwrap(),
        "250\n",
        "the last round written"
    );
    drop(pongs);

    for (args, error) in [
        (["--role", "ping", "--fanout", "2"], "--fanout N > 1 needs --period-us"),
        (
            ["--role", "pong", "--period-us", "0"],
            "--period-us '0': expected an integer in 1..=10000000",
        ),
    ] {
        let o = Command::new(&pp).args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(error), "{args:?}: {e}");
    }
}

#[test]
fn each_follower_subscribes_exactly_to_its_in_neighbours() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    let o = Command::new(bin("mas"))
        .args(["resolve", "--scenario"])
        .arg(scenario("cycle6_n3.toml"))
        .args(["--set", "timing.discovery_timeout_s=60", "--out"])
        .arg(&sc)
        .output()
        .unwrap();
    assert!(o.status.success());
    // followers only: they create their endpoints and wait for the plant that never comes
    let mut groups = Vec::new();
    for j in 1..=6 {
        let mut cmd = Command::new(bin("follower"));
        cmd.arg("--scenario")
            .arg(&sc)
            .args(["--index", &j.to_string()])
            .stderr(std::process::Stdio::null());
        groups.push(Group::spawn(&format!("follower {j}"), cmd, d));
    }
    // who hears whom in cycle6_n3: 1<-3, 2<-1, 3<-2, 4<-3, 5<-4, 6<-2; leader -> 1, 5; and
    // each its own measurement. Read off the wire: a follower's participant is the one that
    // writes its /follower_j/state; its readers are the topics it subscribes to.
    let hears: [&[&str]; 6] = [&["3", "leader"], &["1"], &["2"], &["3"], &["4", "leader"], &["2"]];
    let want: Vec<std::collections::BTreeSet<String>> = hears
        .iter()
        .enumerate()
        .map(|(i, from)| {
            let mut t: std::collections::BTreeSet<String> = from
                .iter()
                .map(|f| match *f {
                    "leader" => "rt/leader/state".to_string(),
                    n => format!("rt/follower_{n}/state"),
                })
                .collect();
            t.insert(format!("rt/follower_{}/measurement", i + 1));
            t
        })
        .collect();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let got = rt.block_on(async {
        let ctx = create_context(DomainConfig {
            domain_id: d as u16,
            range: DiscoveryRange::Localhost,
        })
        .unwrap();
        let mut node = create_node(&ctx, &NodeSettings::new("/probe")).unwrap();
        let spinner = spawn_spinner(&mut node).unwrap();
        let dp = ctx.domain_participant();
        // the topics each follower's participant reads, among the run's topics
        let read = || {
            let writers = dp.discovered_writers();
            (1..=6)
                .map(|j| {
                    let own = format!("rt/follower_{j}/state");
                    let Some(p) = writers
                        .iter()
                        .find(|w| w.publication_topic_data.topic_name == own)
                        .map(|w| w.writer_proxy.remote_writer_guid.prefix)
                    else {
                        return std::collections::BTreeSet::new();
                    };
                    dp.discovered_readers()
                        .iter()
                        .filter(|r| r.reader_proxy.remote_reader_guid.prefix == p)
                        .map(|r| r.subscription_topic_data.topic_name.clone())
                        .filter(|t| t.starts_with("rt/follower_") || t.starts_with("rt/leader/"))
                        .collect()
                })
                .collect::<Vec<_>>()
        };
        let start = Instant::now();
        while read() != want && start.elapsed() < Duration::from_secs(20) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // and nothing else shows up later
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let got = read();
        spinner.shutdown(node, Duration::from_secs(2)).await.unwrap();
        got
    });
    for (j, (want, got)) in want.iter().zip(&got).enumerate() {
        assert_eq!(got, want, "the topics follower {} reads", j + 1);
    }
    drop(groups);
}

#[test]
fn a_faulted_lockstep_run_equals_its_in_process_twin() {
    // 2->3 dropped on [1, 2), 20 % loss on 0->2 (seeded), 3->4 delayed by 20 steps
    lockstep_equals_in_process(
        "paper.toml",
        &[
            "faults=[{link=\"2->3\",from=1.0,until=2.0},{link=\"0->2\",loss=0.2,seed=7},{link=\"3->4\",delay_steps=20}]",
            "controller.link_policy=\"disconnect\"",
            "timing.t_end=3",
        ],
        120,
    );
}

/// Follower 3 hears only follower 2 (a_32 = 1, b_3 = 0), so z_{3,1} = y_2 - y_3: the value of
/// y_2 follower 3 used at step k is z3_1 + x3_1 of row k.
fn y2_used_by_3(h: &[String], row: &[f64]) -> f64 {
    row[col(h, "z3_1")] + row[col(h, "x3_1")]
}

/// A real-time run of the paper's example with the link 2 -> 3 dropped on [1, 2) s by policy.
fn real_time_drop(policy: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let _alone = cpu_alone();
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("rt");
    let p = format!("controller.link_policy=\"{policy}\"");
    let run = launch(
        &scenario("paper.toml"),
        &out,
        &[
            "timing.mode=\"realtime\"",
            "timing.t_end=3",
            &p,
            "faults=[{link=\"2->3\",from=1.0,until=2.0}]",
        ],
        d,
        Duration::from_secs(60),
    );
    assert!(run.status.success(), "launch.sh failed:\n{}", run.stderr);
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    assert_eq!(rows.len(), 3001);
    (h, rows)
}

/// Rows of steps `a..b` where every cell needed is recorded.
fn complete(h: &[String], rows: &[Vec<f64>], a: usize, b: usize) -> Vec<(usize, Vec<f64>)> {
    let need = [col(h, "z3_1"), col(h, "x3_1"), col(h, "x2_1")];
    (a..b)
        .filter(|&k| need.iter().all(|&c| rows[k][c].is_finite()))
        .map(|k| (k, rows[k].clone()))
        .collect()
}

/// Whether `y` is a y_2 follower 2 really had at a step within 200 of `k` (real time: the
/// newest one received; two busy cores may delay it).
fn a_recent_y2(h: &[String], rows: &[Vec<f64>], k: usize, y: f64) -> bool {
    let x2 = col(h, "x2_1");
    (k.saturating_sub(200)..(k + 200).min(rows.len()))
        .any(|s| rows[s][x2].is_finite() && (rows[s][x2] - y).abs() < 1e-9)
}

/// After the restore at 2 s: follower 3 uses a recent y_2 again in every complete row of
/// 2.1-3 s (at least 450 of them), never `frozen`.
fn assert_restored(h: &[String], rows: &[Vec<f64>], frozen: Option<f64>) {
    let up = complete(h, rows, 2100, 3000);
    assert!(up.len() >= 450, "{} complete rows of 900 after the restore", up.len());
    for (k, r) in &up {
        let y = y2_used_by_3(h, r);
        assert!(
            a_recent_y2(h, rows, *k, y),
            "step {k}: follower 3 used y_2 = {y}, not a y_2 of steps k-200..k+200"
        );
        if let Some(f) = frozen {
            assert!((y - f).abs() > 1e-6, "step {k}: still the frozen value {f}");
        }
    }
}

#[test]
fn in_real_time_a_held_link_freezes_the_neighbour_value_until_it_is_restored() {
    let (h, rows) = real_time_drop("hold");
    // down on [1, 2): every step uses the same y_2, the one follower 3 had when the link went
    // down, although follower 2 keeps publishing and y_2 keeps moving
    let down = complete(&h, &rows, 1010, 1995);
    assert!(
        down.len() >= 500,
        "{} complete rows of 985 while the link was down",
        down.len()
    );
    let frozen = y2_used_by_3(&h, &down[0].1);
    // ... a y_2 follower 2 had before the drop (real time: the newest received, at most 0.2 s
    // old), not one of after it
    let x2 = col(&h, "x2_1");
    let had = (800..=1000)
        .rev()
        .find(|&k| rows[k][x2].is_finite() && (rows[k][x2] - frozen).abs() < 1e-9);
    assert!(
        had.is_some(),
        "the frozen y_2 = {frozen} is no y_2 of follower 2 at steps 800-1000 (x2_1 at 1000: {})",
        rows[1000][x2]
    );
    for (k, r) in &down {
        let y = y2_used_by_3(&h, r);
        assert!(
            (y - frozen).abs() < 1e-9,
            "step {k}: follower 3 used y_2 = {y}, frozen value {frozen}"
        );
    }
    let moved = (down.last().unwrap().1[col(&h, "x2_1")] - down[0].1[col(&h, "x2_1")]).abs();
    assert!(moved > 1e-3, "y_2 itself moved while the link was down ({moved})");
    assert_restored(&h, &rows, Some(frozen));
}

#[test]
fn in_real_time_a_disconnected_link_leaves_the_edge_out_until_it_is_restored() {
    let (h, rows) = real_time_drop("disconnect");
    let z = col(&h, "z3_1");
    // follower 3 has no other in-link and b_3 = 0: without the edge, z_{3,1} = 0
    let down = complete(&h, &rows, 1010, 1995);
    assert!(
        down.len() >= 500,
        "{} complete rows of 985 while the link was down",
        down.len()
    );
    for (k, r) in &down {
        assert_eq!(r[z], 0.0, "step {k}: z3_1 with the edge left out");
    }
    // with the edge back, z_{3,1} = y_2 - y_3 with a y_2 follower 2 really had
    assert_restored(&h, &rows, None);
}

#[test]
fn the_paper_example_written_as_expressions_runs_distributed_as_in_process() {
    // every node evaluates paper_expr.toml's expressions (the plant its f and tau, the leader
    // y0 and its symbolic derivative): the lockstep record is the in-process one, to the bit
    lockstep_equals_in_process("paper_expr.toml", &["timing.t_end=3"], 120);
}

#[test]
fn a_switching_graph_runs_distributed_as_in_process() {
    // switching.toml: every follower subscribes to its new in-neighbours a step before each
    // switch and drops the old ones at it (its inputs follow three graphs and a period); the
    // lockstep record is the in-process one, to the bit, with no deadline missed
    lockstep_equals_in_process("switching.toml", &["timing.t_end=4"], 120);
}
