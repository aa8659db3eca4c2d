//! Our nodes against a real ROS 2: rclpy on Fast DDS (PyPI wheels, tests/ros2/setup.sh), each
//! test on its own ROS_DOMAIN_ID, every process killed at the end.

use serde_json::Value;
use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 120;

fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().unwrap(),
        v => v.as_f64().unwrap(),
    }
}

/// Issue 12 item 4: a subscriber that exists before the run gets every step from step 0 on every
/// topic (each node waits before its first sample until its writers matched every subscription of
/// the participants already there; mas_node::observers). No retry: one run must deliver all.
#[test]
fn an_rclpy_subscriber_started_before_the_run_receives_every_step_from_step_0() {
    let (run, o, _tmp) = observed_run();
    check_observed(&run, &o, 0);
}

fn topic_names() -> Vec<String> {
    let mut names: Vec<String> = vec!["/leader/state".into()];
    for j in 1..=4 {
        for t in ["state", "measurement", "control", "controller_state"] {
            names.push(format!("/follower_{j}/{t}"));
        }
    }
    names
}

/// The observer's arguments: every topic of the paper run, t_end = 4 s, a reader history deeper
/// than the run (4 001 steps) so that a slow Python reader cannot lose a sample to keep-last.
fn observer_args(obs: &std::path::Path) -> Vec<String> {
    [
        ros2_script("peer_subscriber.py").as_str(),
        "--followers",
        "4",
        "--steps",
        "4000",
        "--dt",
        "0.001",
        "--depth",
        "5000",
        "--out",
        obs.to_str().unwrap(),
        "--timeout",
        "60",
    ]
    .map(String::from)
    .to_vec()
}

fn observed_run() -> (Launched, Value, tempfile::TempDir) {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let obs = tmp.path().join("obs.json");
    let args = observer_args(&obs);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut observer = start_ready("peer_subscriber", &args, d);
    let run = launch(
        &scenario("paper.toml"),
        &tmp.path().join("run"),
        &["timing.t_end=4"],
        d,
        Duration::from_secs(90),
    );
    assert!(run.status.success(), "{}\n{}", run.stdout, run.stderr);
    let o = observer_result(&mut observer, &obs);
    (run, o, tmp)
}

/// The observer's record once it exited (it gives up after 60 s without a message, at most
/// 300 s in all); fails naming the topics it did not see to the end and how far each got.
fn observer_result(observer: &mut Group, obs: &std::path::Path) -> Value {
    let st = observer.wait_timeout(Duration::from_secs(330));
    let o = read_json(obs);
    let newest: Vec<String> = o["topics"]
        .as_object()
        .map(|t| {
            t.iter()
                .map(|(name, v)| {
                    let last = v["samples"]
                        .as_array()
                        .and_then(|s| s.iter().filter_map(|x| x[0].as_u64()).max());
                    format!("{name} to step {last:?}")
                })
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(
        st.code(),
        Some(0),
        "the rclpy observer did not see step 4000 everywhere (missing on {}; timed out: {}, after {} s): {}",
        o["missing_last_step"],
        o["timed_out"],
        o["elapsed_s"],
        newest.join(", ")
    );
    o
}

/// Every topic the observer subscribed to has every step `first..=4000` of the record once, each
/// value equal to the record; `first` is 0 except where the test says otherwise.
fn check_observed(run: &Launched, o: &Value, first: u64) {
    check_observed_from(run, o, &|_| first)
}

fn check_observed_from(run: &Launched, o: &Value, first_of: &dyn Fn(&str) -> u64) {
    let (header, rows) = read_csv(&run.out.join("trajectories.csv"));
    let col = |name: &str| header.iter().position(|c| c == name).unwrap();
    let topics = o["topics"].as_object().unwrap();
    let names = topic_names();
    let mut received = 0;
    let mut repeats = 0;
    for name in &names {
        let t = &topics[name.as_str()];
        let samples = t["samples"].as_array().unwrap();
        let steps: Vec<u64> = samples.iter().map(|s| s[0].as_u64().unwrap()).collect();
        let mut sorted = steps.clone();
        sorted.sort();
        let n_all = sorted.len();
        sorted.dedup();
        // a step said again (lockstep repeats a step after a deadline) must carry the same
        // values: every sample is compared with the record below
        repeats += n_all - sorted.len();
        let first = first_of(name);
        let want: Vec<u64> = (first..=4000).collect();
        if sorted != want {
            let gap = want.iter().find(|k| sorted.binary_search(k).is_err());
            panic!(
                "{name}: received {} steps, {}..={}, expected every step {first}..=4000; first missing: {gap:?}",
                sorted.len(),
                sorted.first().map_or(-1, |v| *v as i64),
                sorted.last().map_or(-1, |v| *v as i64),
            );
        }
        received += 1;
        for s in samples {
            let k = s[0].as_u64().unwrap() as usize;
            let v = &s[1];
            let row = &rows[k];
            let j = name.trim_start_matches("/follower_").split('/').next().unwrap();
            if name == "/leader/state" {
                assert_eq!(num(&v["x"][0]), row[col("y0")], "{name} step {k}");
            } else if name.ends_with("/state") || name.ends_with("/measurement") {
                assert_eq!(num(&v["x"][0]), row[col(&format!("x{j}_1"))], "{name} step {k}");
                assert_eq!(num(&v["x"][1]), row[col(&format!("x{j}_2"))], "{name} step {k}");
            } else if name.ends_with("/control") {
                assert_eq!(num(&v["u"]), row[col(&format!("u{j}"))], "{name} step {k}");
            } else {
                assert_eq!(num(&v["z"][0]), row[col(&format!("z{j}_1"))], "{name} step {k}");
                assert_eq!(num(&v["alpha"][0]), row[col(&format!("alpha{j}_1"))], "{name} step {k}");
                assert_eq!(num(&v["zeta"][0]), row[col(&format!("zeta{j}_1"))], "{name} step {k}");
                assert_eq!(
                    num(&v["chi_hat"][1]),
                    row[col(&format!("chi_hat{j}_2"))],
                    "{name} step {k}"
                );
                assert_eq!(num(&v["u"]), row[col(&format!("u{j}"))], "{name} step {k}");
            }
        }
        let ty = t["type"].as_str().unwrap();
        let want = if name.ends_with("/control") {
            "mas_msgs/msg/Control"
        } else if name.ends_with("controller_state") {
            "mas_msgs/msg/ControllerState"
        } else {
            "mas_msgs/msg/AgentState"
        };
        assert_eq!(ty, want, "{name}");
    }
    assert!(o["clock_count"].as_u64().unwrap() > 0, "/clock: {}", o["clock_count"]);
    eprintln!(
        "rclpy observer: every step on {received} of {} topics, all equal to the record \
         ({repeats} repeated samples)",
        names.len()
    );
}

/// Issue 12 item 4, `--wait-for`: an observer that starts 3 s after the run still gets step 0 on
/// the topics the run was told to wait for (`timing.wait_for_subscribers`). The followers and
/// the leader create their inputs only after their own wait, so the whole run waits at step 0.
#[test]
fn a_run_told_to_wait_for_an_observer_gives_it_step_0() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let mut run = launch_bg(
        &scenario("paper.toml"),
        &out,
        &[
            "--set",
            "timing.t_end=4",
            "--wait-for",
            "/follower_2/state=1",
            "--wait-for",
            "/leader/state=1",
        ],
        d,
    );
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        !out.join("run/step").exists(),
        "the plant started before the observer it was told to wait for"
    );
    let obs = tmp.path().join("obs.json");
    let args = observer_args(&obs);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut observer = start_ready("peer_subscriber", &args, d);
    let st = run.wait_timeout(Duration::from_secs(90));
    let launched = Launched {
        status: st,
        out: out.clone(),
        stdout: std::fs::read_to_string(out.with_extension("stdout")).unwrap_or_default(),
        stderr: std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default(),
    };
    assert!(st.success(), "{}\n{}", launched.stdout, launched.stderr);
    let o = observer_result(&mut observer, &obs);
    // the two topics waited for: every step from 0; the others: from wherever they matched
    let waited = ["/follower_2/state", "/leader/state"];
    let firsts: std::collections::BTreeMap<String, u64> = topic_names()
        .into_iter()
        .map(|t| {
            let first = o["topics"][t.as_str()]["samples"]
                .as_array()
                .and_then(|v| v.iter().filter_map(|s| s[0].as_u64()).min())
                .unwrap_or(u64::MAX);
            (t, first)
        })
        .collect();
    for t in waited {
        assert_eq!(firsts[t], 0, "{t}: first step received (all: {firsts:?})");
    }
    check_observed_from(&launched, &o, &|t| firsts[t]);
    let log = std::fs::read_to_string(out.join("logs/leader.log")).unwrap();
    assert!(
        log.contains("first sample") && log.contains("outside_subscriptions=1"),
        "leader log: {log}"
    );
}

/// `timing.wait_for_subscribers` with nobody coming: the node says which topic lacks what, and
/// the run fails (nothing hangs).
#[test]
fn a_run_waiting_for_an_observer_that_never_comes_fails_naming_the_topic() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    // the plant's verdict: a start-up time-out, exit 1 (the only exit the check lets pass)
    expect_exit(&tmp.path().join("run"), "plant", 1);
    let run = launch(
        &scenario("paper.toml"),
        &tmp.path().join("run"),
        &[
            "timing.t_end=1",
            "timing.discovery_timeout_s=3",
            r#"timing.wait_for_subscribers={ "/follower_3/measurement" = 2 }"#,
        ],
        d,
        Duration::from_secs(60),
    );
    assert!(!run.status.success(), "the run succeeded without its observers");
    // the plant writes the topic: the other nodes are waiting for its step 0 meanwhile
    let log = std::fs::read_to_string(run.out.join("logs/plant.log")).unwrap();
    let want = "/plant: no first sample after 3.0 s (timing.discovery_timeout_s): \
                /follower_3/measurement: 0 subscription(s) from outside the run, expected 2 \
                (timing.wait_for_subscribers)";
    assert!(log.contains(want), "the plant's log lacks\n{want}\n---\n{log}");
    assert!(!run.out.join("run/step").exists(), "the plant published a step");
}

#[test]
fn an_rclpy_leader_drives_our_followers() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    // a generous deadline: Fast DDS may resend a first sample only on its next heartbeat
    resolve(&["timing.t_end=3", "timing.deadline_ms=8000"], &sc);
    let out = tmp.path().join("run");
    let mut groups = Vec::new();
    let spawn = |name: &str, b: &str, extra: &[&str]| {
        let mut cmd = Command::new(bin(b));
        cmd.arg("--scenario")
            .arg(&sc)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        Group::spawn(name, cmd, d)
    };
    let mut recorder = spawn("recorder", "recorder", &["--out", out.to_str().unwrap()]);
    for j in 1..=4 {
        groups.push(spawn("follower", "follower", &["--index", &j.to_string()]));
    }
    let mut plant = spawn("plant", "plant", &[]);
    let mut leader = ros2_python(&[
        &ros2_script("peer_leader.py"),
        "--scenario-dt",
        "0.001",
        "--t-end",
        "3",
        "--order",
        "2",
        "--timeout",
        "90",
    ]);
    leader.stdout(Stdio::null());
    let mut leader = Group::spawn("rclpy leader", leader, d);
    assert!(
        leader.wait_timeout(Duration::from_secs(120)).success(),
        "rclpy leader failed"
    );
    assert!(plant.wait_timeout(Duration::from_secs(60)).success(), "plant failed");
    assert!(
        recorder.wait_timeout(Duration::from_secs(60)).success(),
        "recorder failed"
    );
    drop(groups);
    let s = read_json(&out.join("summary.json"));
    for f in s["followers"].as_array().unwrap() {
        assert_eq!(f["settled_within_T"], true, "{f}");
    }
    // the rclpy leader's numbers are the leader trajectory itself: the run equals in-process
    let sim = tmp.path().join("sim");
    simulate(&sc, &sim);
    // (deadline misses are not asserted: under `wait` a loaded host misses some, the record
    // stays exact)
    let (a, b) = (
        read_csv(&out.join("trajectories.csv")).1,
        read_csv(&sim.join("trajectories.csv")).1,
    );
    assert_eq!(a.len(), b.len());
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "a lockstep run led by rclpy differs from mas simulate at step {k}"
        );
    }
}

#[test]
fn the_bag_holds_every_topic_and_reads_back_in_mcap_and_rosbags() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let run = launch(
        &scenario("paper.toml"),
        &tmp.path().join("run"),
        &["timing.t_end=2"],
        d,
        Duration::from_secs(60),
    );
    assert!(run.status.success(), "{}", run.stderr);
    let text = check_bag(&run.out, false);
    let s = read_json(&run.out.join("summary.json"));
    let bag = &s["distributed"]["bag"];
    let topics = bag["topics"].as_object().unwrap();
    // 4 topics per follower, /leader/state, /clock, /parameter_events: what `ros2 bag record -a` holds
    assert_eq!(topics.len(), 4 * 4 + 3, "{topics:?}");
    let mut total = 0;
    for (tp, n) in topics {
        let n = n.as_u64().unwrap();
        total += n;
        for reader in ["mcap", "rosbags"] {
            let line = format!("[{reader}] {tp}: {n} messages");
            assert!(text.contains(&line), "summary.json says {n} for {tp}; not in:\n{text}");
        }
        let want = if tp.starts_with("/follower_") || tp == "/leader/state" {
            2001
        } else {
            1
        };
        assert!(n >= want, "{tp}: {n} messages, expected at least {want}");
    }
    // every step of every follower topic, each equal to the CSV in both readers
    assert!(
        text.contains("[rosbags] /follower_4/control: 2001 messages, 2001 samples in the CSV, 2001 equal"),
        "{text}"
    );
    assert!(
        text.contains("[mcap] /follower_3/state: 2001 messages, 2001 samples in the CSV, 2001 equal"),
        "{text}"
    );
    assert_eq!(bag["messages"].as_u64().unwrap(), total);
    let meta = std::fs::read_to_string(run.out.join("metadata.yaml")).unwrap();
    assert!(meta.contains(&format!("  message_count: {total}\n")), "{meta}");
}

#[test]
fn our_leader_follows_a_clock_published_by_rclpy() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.t_end=0.5"], &sc);
    let mut cmd = Command::new(bin("leader"));
    cmd.arg("--scenario")
        .arg(&sc)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut leader = Group::spawn("leader", cmd, d);
    let out = tmp.path().join("clock.json");
    let mut peer = ros2_python(&[
        &ros2_script("peer_clock.py"),
        "--dt",
        "0.001",
        "--steps",
        "500",
        "--timeout",
        "60",
        "--out",
        out.to_str().unwrap(),
    ]);
    peer.stdout(Stdio::null());
    let mut peer = Group::spawn("rclpy clock", peer, d);
    let st = peer.wait_timeout(Duration::from_secs(90));
    assert!(
        leader.wait_timeout(Duration::from_secs(60)).success(),
        "our leader did not finish on the rclpy clock"
    );
    let o = read_json(&out);
    assert!(st.success(), "step 500 never arrived: {}", o["complete"]);
    let got = o["received"].as_object().unwrap();
    assert!(got.len() >= 400, "only {} of 501 leader states", got.len());
    // our leader never runs more than its window (2 clock periods + 2 = 22 steps) ahead
    assert!(
        o["ahead"].as_u64().unwrap() <= 22 + 10,
        "ran {} steps ahead of the clock",
        o["ahead"]
    );
    let tr = leader::Trajectory::default();
    for (k, x) in got {
        let k: u64 = k.parse().unwrap();
        let mut want = [0.0; 2];
        tr.state(k as f64 * 1e-3, &mut want);
        assert_eq!(num(&x[0]), want[0], "y0 at step {k}");
        assert_eq!(num(&x[1]), want[1], "y0' at step {k}");
    }
}

#[test]
fn an_rclpy_follower_sends_state_control_and_controller_state_to_our_nodes() {
    // rclpy plays follower 2 (it hears the leader; followers 1 and 3 hear it) from the
    // in-process recording: its AgentState goes to our followers, its Control to our plant, its
    // ControllerState to our recorder. The run must equal the recording bit for bit. A run in
    // which the RustDDS recorder lost some of Fast DDS's samples for good (the interop
    // limitation in the notes) is repeated, at most 3 times; every value that arrived must be
    // exact in every run.
    let mut tries = Vec::new();
    for _ in 0..3 {
        match rclpy_follower_run() {
            Ok(()) => {
                note(
                    "TRIES",
                    "ros2_peers::an_rclpy_follower_sends_state_control_and_controller_state_to_our_nodes",
                    tries.len() + 1,
                    &tries,
                );
                return;
            }
            Err(e) => {
                eprintln!("retrying: {e}");
                tries.push(e)
            }
        }
    }
    panic!("3 runs lost samples: {tries:?}");
}

fn rclpy_follower_run() -> Result<(), String> {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.t_end=2", "timing.deadline_ms=8000"], &sc);
    let sim = tmp.path().join("sim");
    simulate(&sc, &sim);
    let csv = sim.join("trajectories.csv");
    let out = tmp.path().join("run");
    let spawn = |name: &str, b: &str, extra: &[&str]| {
        let mut cmd = Command::new(bin(b));
        cmd.arg("--scenario")
            .arg(&sc)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(tmp.path().join(format!("{name}.log"))).unwrap());
        Group::spawn(name, cmd, d)
    };
    let mut recorder = spawn("recorder", "recorder", &["--out", out.to_str().unwrap()]);
    let _leader = spawn("leader", "leader", &[]);
    let _followers: Vec<Group> = [1, 3, 4]
        .iter()
        .map(|j| spawn(&format!("follower_{j}"), "follower", &["--index", &j.to_string()]))
        .collect();
    // the plant (step 0) only once rclpy's writers know their readers
    let mut peer = start_ready(
        "rclpy follower 2",
        &[
            &ros2_script("peer_follower.py"),
            "--index",
            "2",
            "--order",
            "2",
            "--csv",
            csv.to_str().unwrap(),
            "--hears-leader",
            "--readers",
            "2",
            "--timeout",
            "150",
        ],
        d,
    );
    let mut plant = spawn("plant", "plant", &[]);
    let log = |n: &str| std::fs::read_to_string(tmp.path().join(format!("{n}.log"))).unwrap_or_default();
    assert!(
        plant.wait_timeout(Duration::from_secs(180)).success(),
        "plant: {}",
        log("plant")
    );
    assert!(
        peer.wait_timeout(Duration::from_secs(60)).success(),
        "the rclpy follower did not see the last step"
    );
    let p = log("plant");
    assert!(!p.contains("rejected"), "the plant rejected rclpy's controls: {p}");
    // an incomplete record waits 10 deadlines (80 s) for late samples before it closes
    let st = recorder.wait_timeout(Duration::from_secs(150));
    let s = read_json(&out.join("summary.json"));
    let (h, got) = read_csv(&out.join("trajectories.csv"));
    let (_, want) = read_csv(&csv);
    assert_eq!(got.len(), want.len());
    for (k, (a, b)) in got.iter().zip(&want).enumerate() {
        for c in 0..h.len() {
            assert!(
                a[c].is_nan() || a[c].to_bits() == b[c].to_bits(),
                "step {k}, {}: {} recorded, {} in process",
                h[c],
                a[c],
                b[c]
            );
        }
    }
    if !st.success() {
        return Err(format!("recorder: {}", s["distributed"]["missing"]));
    }
    assert_eq!(s["distributed"]["missing_samples"], 0);
    assert_same_record(
        &out.join("trajectories.csv"),
        &csv,
        &format!(
            "the run with an rclpy follower 2 differs from the recording; {}",
            misses_context(&out.join("summary.json"))
        ),
    );
    Ok(())
}

/// Issue 13 item 5: on a switching graph the subscriptions follow the graph as ROS 2 tools see
/// them (`ros2 topic info -v` asks what `get_subscriptions_info_by_topic` answers): switching.toml
/// is a chain, then a star around follower 1 (and follower 4 hears the leader), then a ring, every
/// 1 s, repeating every 3 s.
#[test]
fn the_subscriptions_of_a_switching_graph_follow_it_in_rclpy() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let (watch, stop) = (tmp.path().join("watch.json"), tmp.path().join("stop"));
    let mut w = start_ready(
        "peer_topic_watch",
        &[
            &ros2_script("peer_topic_watch.py"),
            "--topics",
            "/follower_1/state,/leader/state",
            "--duration",
            "200",
            "--stop-file",
            stop.to_str().unwrap(),
            "--out",
            watch.to_str().unwrap(),
        ],
        d,
    );
    let run = launch(
        &scenario("switching.toml"),
        &tmp.path().join("run"),
        &["timing.t_end=5.5"],
        d,
        Duration::from_secs(120),
    );
    assert!(run.status.success(), "launch.sh failed:\n{}", run.stderr);
    std::fs::write(&stop, "").unwrap();
    assert!(w.wait_timeout(Duration::from_secs(30)).success());
    let o = read_json(&watch);
    // each topic's subscriber sets, in the order seen, without our recorder
    let seen = |topic: &str| -> Vec<Vec<String>> {
        o["changes"][topic]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                c[1].as_array()
                    .unwrap()
                    .iter()
                    .map(|n| n.as_str().unwrap().to_string())
                    .filter(|n| n != "/recorder")
                    .collect::<Vec<_>>()
            })
            .filter(|s| !s.is_empty())
            .collect()
    };
    let nodes = |js: &[u32]| -> Vec<String> { js.iter().map(|j| format!("/follower_{j}")).collect() };
    // the sets that last an interval, in order: chain, star, ring (the chain's set here), chain,
    // star, ring;
    // in between, the moments while the followers of a switch subscribe one after the other
    let expect = |topic: &str, chain: &[u32], star: &[u32]| {
        let s = seen(topic);
        let (chain, star) = (nodes(chain), nodes(star));
        let mut want = vec![&chain, &star, &chain, &star, &chain].into_iter().peekable();
        for set in &s {
            if want.peek() == Some(&set) {
                want.next();
            }
        }
        assert!(
            want.peek().is_none(),
            "{topic}: the subscribers seen were {s:?}; chain {chain:?} and star {star:?} should alternate"
        );
    };
    expect("/follower_1/state", &[2], &[2, 3, 5, 6]);
    expect("/leader/state", &[1], &[1, 4]);
}
