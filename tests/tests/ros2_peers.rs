//! Our nodes against a real ROS 2: rclpy on Fast DDS (PyPI wheels, tests/ros2/setup.sh), each
//! test on its own ROS_DOMAIN_ID, every process killed at the end.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 120;

/// Starts an rclpy script and waits until it prints READY (or fails the test).
fn start_ready(name: &str, args: &[&str], d: u32) -> Group {
    let mut cmd = ros2_python(args);
    cmd.stdout(Stdio::piped()).stderr(Stdio::inherit());
    let mut g = Group::spawn(name, cmd, d);
    let out = g.child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if line.trim() == "READY" {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("{name} never printed READY"));
    g
}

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
    let tmp = tempfile::tempdir().unwrap();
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
    let st = observer.wait_timeout(Duration::from_secs(120));
    let o = read_json(&obs);
    assert_eq!(
        st.code(),
        Some(0),
        "the rclpy observer did not see step 4000 everywhere: {}",
        o["complete"]
    );
    (run, o, tmp)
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
    let tmp = tempfile::tempdir().unwrap();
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
    let ost = observer.wait_timeout(Duration::from_secs(120));
    let o = read_json(&obs);
    assert_eq!(ost.code(), Some(0), "observer: {}", o["complete"]);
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
    let tmp = tempfile::tempdir().unwrap();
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
    let tmp = tempfile::tempdir().unwrap();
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
    assert_eq!(
        s["distributed"]["deadline_misses"],
        serde_json::json!([0, 0, 0, 0]),
        "{}",
        s["distributed"]
    );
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

/// Followers that wait for a plant that never comes: their endpoints and parameters are up.
fn waiting_followers(d: u32, sc: &std::path::Path) -> Vec<Group> {
    (1..=4)
        .map(|j| {
            let mut cmd = Command::new(bin("follower"));
            cmd.arg("--scenario")
                .arg(sc)
                .args(["--index", &j.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null());
            Group::spawn("follower", cmd, d)
        })
        .collect()
}

#[test]
fn ros_tools_see_our_nodes_and_topic_types() {
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let _f = waiting_followers(d, &sc);
    let out = tmp.path().join("graph.json");
    let o = ros2_python(&[
        &ros2_script("peer_graph.py"),
        "--expect-nodes",
        "/follower_1,/follower_2,/follower_3,/follower_4",
        "--timeout",
        "40",
        // a follower subscribes to its inputs after its wait for observers, which lasts
        // timing.observer_wait_s (2 s) here: no recorder runs, whose reader it expects
        "--settle",
        "4",
        "--out",
        out.to_str().unwrap(),
    ])
    .env("ROS_DOMAIN_ID", d.to_string())
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = read_json(&out);
    let text = g.to_string();
    for node in ["follower_1", "follower_2", "follower_3", "follower_4"] {
        assert!(text.contains(node), "node {node} not seen: {text}");
    }
    let topics: Vec<(String, Vec<String>)> = g["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t[0].as_str().unwrap().to_string(),
                t[1].as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_str().unwrap().to_string())
                    .collect(),
            )
        })
        .collect();
    let type_of = |name: &str| {
        topics
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t.clone())
            .unwrap_or_default()
    };
    for j in 1..=4 {
        assert_eq!(
            type_of(&format!("/follower_{j}/state")),
            vec!["mas_msgs/msg/AgentState"]
        );
        assert_eq!(
            type_of(&format!("/follower_{j}/measurement")),
            vec!["mas_msgs/msg/AgentState"]
        );
        assert_eq!(type_of(&format!("/follower_{j}/control")), vec!["mas_msgs/msg/Control"]);
        assert_eq!(
            type_of(&format!("/follower_{j}/controller_state")),
            vec!["mas_msgs/msg/ControllerState"]
        );
    }
    assert_eq!(type_of("/leader/state"), vec!["mas_msgs/msg/AgentState"]);
    // ros2-client's sim-time reader is on /clock too: one type there, or `ros2 topic echo
    // /clock` refuses ("contains more than one type")
    assert_eq!(type_of("/clock"), vec!["rosgraph_msgs/msg/Clock"], "{topics:?}");
    // issue 12 item 5: every endpoint of ours on our topics announces the RIHS01 hash rosidl
    // computed for its type (`ros2 topic info -v`: "Topic type hash")
    let mut checked = 0;
    for (topic, ends) in g["endpoints"].as_object().unwrap() {
        if !(topic.starts_with("/follower_") || topic == "/leader/state" || topic == "/clock") {
            continue;
        }
        for side in ["publishers", "subscriptions"] {
            for e in ends[side].as_array().unwrap() {
                let ty = e["type"].as_str().unwrap();
                let want = &g["reference_hashes"][ty];
                assert!(want.is_string(), "no rosidl hash for {ty}: {}", g["reference_hashes"]);
                assert_eq!(&e["type_hash"], want, "{topic} {side} of {}", e["node"]);
                checked += 1;
            }
        }
    }
    assert!(checked >= 16, "only {checked} endpoints checked");
}

/// README: `launch_scripts/drop_link.sh FROM TO [--restore]` (sets `dropped_links` of
/// /follower_TO through rclpy); asserts the set succeeded.
fn drop_link(d: u32, args: &[&str]) {
    let o = Command::new("bash")
        .arg(root().join("launch_scripts/drop_link.sh"))
        .args(args)
        .env("ROS_DOMAIN_ID", d.to_string())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "drop_link.sh {args:?}: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(v["results"][0]["successful"], true, "{v}");
}

fn params(d: u32, args: &[&str]) -> Value {
    let mut a = vec![ros2_script("peer_params.py")];
    a.extend(args.iter().map(|s| s.to_string()));
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let o = ros2_python(&a).env("ROS_DOMAIN_ID", d.to_string()).output().unwrap();
    // exit 1 = a set was refused (the JSON says why); anything else is a failure of the call
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "peer_params {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("peer_params {args:?}: {e}: {}", String::from_utf8_lossy(&o.stdout)))
}

#[test]
fn parameters_through_the_standard_services() {
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let _f = waiting_followers(d, &sc);
    let l = params(
        d,
        &["--node", "/follower_3", "--list", "--names-only", "--timeout", "30"],
    );
    let names: Vec<&str> = l["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for p in [
        "T",
        "nu",
        "omega",
        "varpi",
        "dropped_links",
        "link_policy",
        "use_sim_time",
    ] {
        assert!(names.contains(&p), "{p} missing from {names:?}");
    }
    let g = params(d, &["--node", "/follower_3", "--get", "T", "nu", "link_policy"]);
    assert_eq!(g["values"]["T"]["value"], 2.0);
    assert_eq!(g["values"]["nu"]["value"], "16/121");
    assert_eq!(g["values"]["link_policy"]["value"], "hold");
    let ok = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[2]"]);
    assert_eq!(ok["results"][0]["successful"], true, "{ok}");
    assert_eq!(ok["value"]["value"], serde_json::json!([2]));
    let bad = params(d, &["--node", "/follower_3", "--set", "nu", "\"3/121\""]);
    assert_eq!(bad["results"][0]["successful"], false, "{bad}");
    assert!(
        bad["results"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("k1 must be even and k2 odd"),
        "{bad}"
    );
    assert_eq!(bad["value"]["value"], "16/121", "a rejected set leaves the value");
    let bad = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[4]"]);
    assert_eq!(bad["results"][0]["successful"], false);
    assert!(
        bad["results"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("4 is not an in-link"),
        "{bad}"
    );
    let bad = params(d, &["--node", "/follower_3", "--set", "T", "-1.5", "--type", "double"]);
    assert_eq!(bad["results"][0]["successful"], false);
    // the CLI types `[]` as a bool array: an empty array of any type means none
    for t in ["bool_array", "string_array", "double_array"] {
        let ok = params(
            d,
            &["--node", "/follower_3", "--set", "dropped_links", "[]", "--type", t],
        );
        assert_eq!(ok["results"][0]["successful"], true, "[] as {t}: {ok}");
        assert_eq!(
            ok["value"],
            serde_json::json!({"type": "integer_array", "value": []}),
            "{t}"
        );
    }
    let bad = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[true]"]);
    assert_eq!(bad["results"][0]["successful"], false, "{bad}");
    // every parameter describes itself
    let names = ["T", "nu", "omega", "varpi", "dropped_links", "link_policy"];
    let mut a = vec!["--node", "/follower_3", "--describe"];
    a.extend(names);
    let ds = params(d, &a);
    for n in names {
        let dsc = &ds["descriptors"][n];
        let text = dsc["description"].as_str().unwrap_or_default();
        assert!(text.len() > 20 && !text.contains("missing"), "{n}: {dsc}");
        assert!(
            !dsc["additional_constraints"].as_str().unwrap().is_empty(),
            "{n}: {dsc}"
        );
        assert_eq!(dsc["read_only"], false, "{n}: {dsc}");
    }
    assert_eq!(ds["descriptors"]["T"]["type"], "double");
    assert_eq!(ds["descriptors"]["dropped_links"]["type"], "integer_array");
    assert!(
        ds["descriptors"]["dropped_links"]["additional_constraints"]
            .as_str()
            .unwrap()
            .contains("[2]"),
        "{ds}"
    );
    for n in ["T", "omega", "varpi"] {
        let r = &ds["descriptors"][n]["floating_point_range"];
        assert_eq!(r[0]["from_value"], 0.0, "{n}: {r}");
        assert_eq!(r[0]["to_value"], "inf", "{n}: {r}");
    }
    assert!(ds["descriptors"]["nu"]["additional_constraints"]
        .as_str()
        .unwrap()
        .contains("k1/k2"));
}

#[test]
fn dropping_a_link_at_run_time_through_a_parameter_is_applied_and_recorded() {
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut cmd = Command::new("bash");
    cmd.arg(launch_script())
        .arg(scenario("paper.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--set", "timing.t_end=30"]);
    cmd.stdout(Stdio::null()).stderr(Stdio::null());
    let mut run = Group::spawn("launch.sh", cmd, d).watch(&out);
    std::thread::sleep(Duration::from_secs(4));
    let drop_link = |args: &[&str]| drop_link(d, args);
    drop_link(&["2", "3"]);
    std::thread::sleep(Duration::from_secs(2));
    drop_link(&["2", "3", "--restore"]);
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let s = read_json(&out.join("summary.json"));
    let dropped = s["distributed"]["steps_with_dropped_links"].as_u64().unwrap();
    assert!(dropped > 100, "dropped_links was not applied: {dropped} steps");
    assert_eq!(s["distributed"]["missing_samples"], 0);
    // follower 3 hears only 2 (a_32 = 1, b_3 = 0): z3_1 + x3_1 is the y_2 it used (to rounding).
    // Lockstep: while the link is down that value is frozen at the last y_2 before the drop;
    // otherwise it is y_2 of the same step.
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let (z3, x3, x2) = (col(&h, "z3_1"), col(&h, "x3_1"), col(&h, "x2_1"));
    let used: Vec<f64> = rows.iter().map(|r| r[z3] + r[x3]).collect();
    let live = |k: usize| (used[k] - rows[k][x2]).abs() <= 1e-12 * rows[k][x2].abs().max(1.0);
    let down: Vec<usize> = (0..rows.len()).filter(|&k| !live(k)).collect();
    assert!(
        down.len() as u64 + 2 >= dropped,
        "{} steps not live, {dropped} dropped",
        down.len()
    );
    let (a, b) = (down[0], *down.last().unwrap());
    assert_eq!(b - a + 1, down.len(), "one contiguous drop: {a}..{b}");
    for (k, used_k) in used.iter().enumerate().take(b + 1).skip(a) {
        let used_k = *used_k;
        let frozen = rows[a - 1][x2];
        assert!(
            (used_k - frozen).abs() <= 1e-12 * frozen.abs().max(1.0),
            "step {k}: y_2 used {} should stay frozen at step {}'s {frozen}",
            used_k,
            a - 1
        );
    }
    assert!((rows[b][x2] - rows[a][x2]).abs() > 1e-3, "y_2 itself moved meanwhile");
    assert!(b + 1000 < rows.len(), "restored well before the end (down {a}..{b})");
    // the recorder wrote the intervals into the plots' data: follower 3 only, link 2
    assert!(out.join("z1.png").exists());
}

#[test]
fn in_real_time_dropping_a_link_through_the_parameter_freezes_then_restores_it() {
    // the run-time drop in real time: while 2 -> 3 is dropped (drop_link.sh), the y_2 follower 3
    // uses (z3_1 + x3_1, a_32 = 1, b_3 = 0) stays frozen; after the restore it moves again
    let _alone = cpu_alone();
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rt");
    let mut run = launch_bg(
        &scenario("paper.toml"),
        &out,
        // 60 s of wall time: each drop_link.sh call (setup.sh and two rclpy nodes that have to
        // discover the run) took up to 14 s on two loaded cores, and the restore must come
        // early enough to see y_2 live again
        &["--set", "timing.mode=\"realtime\"", "--set", "timing.t_end=60"],
        d,
    );
    wait_for_step(&mut run, &out, 2000, Duration::from_secs(60));
    let drop_link = |args: &[&str]| drop_link(d, args);
    let call = std::time::Instant::now();
    drop_link(&["2", "3"]);
    let drop_took = call.elapsed().as_secs_f64();
    let dropped = std::fs::read_to_string(out.join("run/step"))
        .unwrap()
        .trim()
        .parse::<usize>()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let call = std::time::Instant::now();
    drop_link(&["2", "3", "--restore"]);
    let restore_took = call.elapsed().as_secs_f64();
    let restored = std::fs::read_to_string(out.join("run/step"))
        .unwrap()
        .trim()
        .parse::<usize>()
        .unwrap();
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let (z3, x3, x2) = (col(&h, "z3_1"), col(&h, "x3_1"), col(&h, "x2_1"));
    let used: Vec<Option<f64>> = rows
        .iter()
        .map(|r| (r[z3].is_finite() && r[x3].is_finite()).then(|| r[z3] + r[x3]))
        .collect();
    // the longest span of steps over which every recorded y_2 is the same (to rounding): the
    // drop. A step with no record (best effort may lose a controller state) neither breaks nor
    // makes a span.
    let (mut best, mut start, mut last) = ((0, 0), 0, None::<f64>);
    for (k, u) in used.iter().enumerate() {
        let Some(v) = *u else { continue };
        if !last.is_some_and(|p| (v - p).abs() <= 1e-12 * v.abs().max(1.0)) {
            start = k;
        }
        last = Some(v);
        if k - start > best.1 - best.0 {
            best = (start, k);
        }
    }
    let (a, b) = best;
    let present = used[a..=b].iter().filter(|u| u.is_some()).count();
    let missing_while_down = used[dropped.min(used.len())..restored.min(used.len())]
        .iter()
        .filter(|u| u.is_none())
        .count();
    assert!(
        b - a > 1000 && present > (b - a) / 2,
        "no frozen y_2 for 1 s or more: longest {a}..{b} with {present} steps recorded; \
         dropped at about step {dropped}, restored at about {restored}, {missing_while_down} steps \
         without z3_1 in between"
    );
    assert!(
        (rows[b][x2] - rows[a][x2]).abs() > 1e-3,
        "y_2 itself moved while it was frozen"
    );
    assert!(b <= restored + 200, "frozen until {b}, restored at about {restored}");
    // live again: the value used moves with y_2 after the restore (a held link would give no
    // change at all; a step whose neighbour sample was lost repeats the last value)
    let after: Vec<f64> = used[(b + 200).min(used.len())..].iter().flatten().copied().collect();
    assert!(
        after.len() >= 1000,
        "only {} steps recorded after the restore: restored at about step {restored} of {} \
         (drop_link.sh took {drop_took:.1} s to drop, {restore_took:.1} s to restore)",
        after.len(),
        rows.len()
    );
    let moving = after.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(
        moving > after.len() / 4,
        "y_2 not live again: it moved in {moving} of {} steps after the restore at about step \
         {restored} (frozen {a}..{b})",
        after.len()
    );
}

#[test]
fn gains_and_the_disturbance_follow_ros2_param_set_live() {
    // README: `ros2 param set /follower_3 nu "'8/121'"` (gains follow live) and
    // `ros2 param set /plant disturbance "[0.5, 0.5]"`: the run is the in-process one until the
    // set, and differs after it.
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut run = launch_bg(&scenario("paper.toml"), &out, &["--set", "timing.t_end=8"], d);
    wait_for_step(&mut run, &out, 1500, Duration::from_secs(60));
    let nu = params(
        d,
        &["--node", "/follower_3", "--set", "nu", "\"8/121\"", "--timeout", "20"],
    );
    assert_eq!(nu["results"][0]["successful"], true, "{nu}");
    let dist = params(
        d,
        &[
            "--node",
            "/plant",
            "--set",
            "disturbance",
            "[0.5, 0.5]",
            "--timeout",
            "20",
        ],
    );
    assert_eq!(dist["results"][0]["successful"], true, "{dist}");
    let set_at = std::fs::read_to_string(out.join("run/step"))
        .unwrap()
        .trim()
        .parse::<usize>()
        .unwrap();
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let log = |n: &str| std::fs::read_to_string(out.join(format!("logs/{n}.log"))).unwrap();
    assert!(log("follower_3").contains("gains changed"), "{}", log("follower_3"));
    assert!(
        log("plant").contains("disturbance amplitudes changed"),
        "{}",
        log("plant")
    );
    let sim = tmp.path().join("sim");
    simulate(&out.join("scenario.toml"), &sim);
    let (h, a) = read_csv(&out.join("trajectories.csv"));
    let (_, b) = read_csv(&sim.join("trajectories.csv"));
    let first = (0..a.len()).find(|&k| (0..h.len()).any(|c| a[k][c].to_bits() != b[k][c].to_bits()));
    let first = first.expect("the sets changed nothing");
    assert!(
        first >= 1400 && first <= set_at + 50,
        "first difference at step {first}, sets around {set_at}"
    );
    // the gains of nu = 8/121 are larger: follower 3's |u| right after the set is not the twin's
    let u3 = col(&h, "u3");
    assert!(a[first..]
        .iter()
        .zip(&b[first..])
        .any(|(x, y)| (x[u3] - y[u3]).abs() > 1e-6));
}

#[test]
fn the_launch_file_starts_the_same_processes_as_launch_sh() {
    // `ros2 launch` is not installable here (no PyPI wheel); check what it would run: one
    // executable per node of the paper's example, each with --scenario and its node name
    let script = r#"
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
for e in root.findall("executable"):
    print(e.get("name"), e.get("cmd"))
"#;
    let o = Command::new("python3")
        .args(["-c", script])
        .arg(root().join("launch_scripts/mas.launch.xml"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let names: Vec<&str> = text.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert_eq!(
        names,
        [
            "recorder",
            "leader",
            "follower_1",
            "follower_2",
            "follower_3",
            "follower_4",
            "plant"
        ]
    );
    for l in text.lines() {
        let (name, cmd) = l.split_once(' ').unwrap();
        let exe = if name.starts_with("follower_") {
            "follower"
        } else {
            name
        };
        assert!(
            cmd.starts_with(&format!("$(var bin)/{exe} --scenario $(var scenario)")),
            "{l}"
        );
        assert!(cmd.ends_with(&format!("--ros-args -r __node:={name}")), "{l}");
        if let Some(j) = name.strip_prefix("follower_") {
            assert!(cmd.contains(&format!("--index {j} ")), "{l}");
        }
    }
}

#[test]
fn the_mcap_bag_reads_back_in_an_independent_reader() {
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
    let run = launch(
        &scenario("paper.toml"),
        &tmp.path().join("run"),
        &["timing.t_end=2"],
        d,
        Duration::from_secs(60),
    );
    assert!(run.status.success(), "{}", run.stderr);
    let bag = run.out.join("run.mcap");
    let o = ros2_python(&[
        &ros2_script("mcap_check.py"),
        bag.to_str().unwrap(),
        run.out.join("trajectories.csv").to_str().unwrap(),
    ])
    .output()
    .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}\n{}", String::from_utf8_lossy(&o.stderr));
    // 9 topics x 2001 steps, each sample equal to the CSV
    assert!(
        text.contains("/follower_4/controller_state: 2001 messages, 2001 samples in the CSV, 2001 equal"),
        "{text}"
    );
    assert!(text.trim_end().ends_with(" passed, 0 failed"), "{text}");
    let s = read_json(&run.out.join("summary.json"));
    assert_eq!(s["distributed"]["bag"]["messages"], 9 * 2001);
}

#[test]
fn our_leader_follows_a_clock_published_by_rclpy() {
    let d = domain(BASE);
    let tmp = tempfile::tempdir().unwrap();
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
fn a_hostile_rclpy_flood_is_rejected_counted_and_changes_nothing() {
    // peer_flood.py sends NaN, inf, 1e300, wrong lengths, wrong and unknown agent ids, replayed
    // (repeated and stale) steps, steps beyond the run and bad stamps to every topic, and bad
    // /clock values; the run must be the in-process computation, bit for bit. If Fast DDS never
    // matched our readers (the known interop limitation), the run is repeated, at most 3 times.
    let mut tries = Vec::new();
    for _ in 0..3 {
        let d = domain(BASE);
        let tmp = tempfile::tempdir().unwrap();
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
                // it stops at the run's last step; a pause of the run shorter than this
                // does not end the flood (one of 3 s did, c26 and c32: 2 490 messages sent)
                "--idle",
                "10",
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
        assert!(flood.wait_timeout(Duration::from_secs(60)).success(), "flood failed");
        let sent = read_json(&fj);
        let total: u64 = sent["sent"]
            .as_object()
            .map_or(0, |m| m.values().filter_map(|v| v.as_u64()).sum());
        eprintln!(
            "the flood sent {total} messages: {}; newest genuine step it saw {}, genuine messages {}",
            sent["sent"], sent["seen_steps"], sent["genuine"]
        );
        let s = read_json(&run.out.join("summary.json"));
        let rejected = s["distributed"]["rejected"].as_object().unwrap().clone();
        let logs: Vec<String> = [
            "plant",
            "leader",
            "follower_1",
            "follower_2",
            "follower_3",
            "follower_4",
        ]
        .iter()
        .map(|n| std::fs::read_to_string(run.out.join(format!("logs/{n}.log"))).unwrap())
        .collect();
        // every node rejected something: the flood reached it
        let reached = logs.iter().all(|l| l.contains("messages rejected during the run")) && !rejected.is_empty();
        let quiet: Vec<&str> = [
            "plant",
            "leader",
            "follower_1",
            "follower_2",
            "follower_3",
            "follower_4",
        ]
        .iter()
        .zip(&logs)
        .filter(|(_, l)| !l.contains("messages rejected during the run"))
        .map(|(n, _)| *n)
        .collect();
        tries.push(format!(
            "sent {total}; nodes that rejected nothing: {quiet:?}; reasons at the recorder: {}",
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
            "ros2_peers::a_hostile_rclpy_flood_is_rejected_counted_and_changes_nothing",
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
            "clock went backwards",
        ] {
            assert!(all.contains(r), "no node reported '{r}'");
        }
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
        assert!(total > 1000, "the plant rejected {total}");
        assert!(
            (lines as f64) <= bound && (lines as u64) < total,
            "rate-limited: {lines} log lines for {total} rejections on {} topics over {span:.1} s (at most {bound})",
            topics.len()
        );
        return;
    }
    panic!("the flood never reached every node in 3 runs: {tries:?}");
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
    let tmp = tempfile::tempdir().unwrap();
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
    assert!(p.contains("deadline_misses=[0, 0, 0, 0]"), "{p}");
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
    let tmp = tempfile::tempdir().unwrap();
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
