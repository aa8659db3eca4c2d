//! What ROS 2 tools see of our nodes, and the ROS command line our nodes take (docs/src/ros2.md "Using it
//! from ROS 2", "Command line"): `-r __node:=`, `-r __ns:=`, `-p`, `--params-file`,
//! `--log-level`, checked through rclpy; each test on its own ROS_DOMAIN_ID (220..225).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 220;

/// Follower `j` of scenario `sc` with `ros` after `--ros-args`, stderr to `log`.
fn follower_with(d: u32, sc: &Path, j: u32, ros: &[&str], log: &Path) -> Group {
    let mut cmd = Command::new(bin("follower"));
    cmd.arg("--scenario")
        .arg(sc)
        .args(["--index", &j.to_string(), "--ros-args"])
        .args(ros)
        .stdout(Stdio::null())
        .stderr(Stdio::from(std::fs::File::create(log).unwrap()));
    Group::spawn("follower", cmd, d)
}

#[test]
fn ros_tools_see_our_nodes_and_topic_types() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let _f = waiting_followers(d, &sc);
    // (a follower subscribes to its inputs after its wait for observers, timing.observer_wait_s
    // = 2 s here: no recorder runs, whose reader it expects; ros2_graph() lets 4 s settle)
    let g = ros2_graph(
        d,
        "/follower_1,/follower_2,/follower_3,/follower_4",
        &tmp.path().join("graph.json"),
    );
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

/// The topic names of `node`'s publishers and subscriptions in a peer_graph dump.
fn topics_of(g: &serde_json::Value, node: &str) -> Vec<String> {
    let mut t: Vec<String> = ["publishers_by_node", "subscriptions_by_node"]
        .iter()
        .flat_map(|side| g[side][node].as_array().cloned().unwrap_or_default())
        .map(|e| e[0].as_str().unwrap().to_string())
        .collect();
    t.sort();
    t.dedup();
    t
}

#[test]
fn a_remapped_name_and_namespace_move_the_node_and_not_its_topics() {
    // follower 1 under -r __ns:=/fleet, follower 3 under -r __ns:=/fleet -r __node:=f3
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let _f1 = follower_with(d, &sc, 1, &["-r", "__ns:=/fleet"], &tmp.path().join("f1.log"));
    let _f3 = follower_with(
        d,
        &sc,
        3,
        &["-r", "__ns:=/fleet", "-r", "__node:=f3"],
        &tmp.path().join("f3.log"),
    );
    let g = ros2_graph(d, "/fleet/follower_1,/fleet/f3", &tmp.path().join("graph.json"));
    let nodes: Vec<(String, String)> = g["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| (n[0].as_str().unwrap().to_string(), n[1].as_str().unwrap().to_string()))
        .collect();
    for want in [("follower_1", "/fleet"), ("f3", "/fleet")] {
        assert!(
            nodes.iter().any(|(n, ns)| (n.as_str(), ns.as_str()) == want),
            "no node {want:?} in {nodes:?}"
        );
    }
    for gone in ["follower_1", "follower_3"] {
        assert!(
            !nodes.iter().any(|(n, ns)| n == gone && ns == "/"),
            "/{gone} is still there: {nodes:?}"
        );
    }
    // the topics stay absolute: the same names as without the namespace
    for (node, j) in [("/fleet/follower_1", 1), ("/fleet/f3", 3)] {
        let t = topics_of(&g, node);
        let ours: Vec<&String> = t.iter().filter(|n| n.starts_with(&format!("/follower_{j}/"))).collect();
        assert!(ours.len() >= 3, "{node}: only {ours:?} of /follower_{j}/* in {t:?}");
        let moved: Vec<&String> = t.iter().filter(|n| n.starts_with("/fleet")).collect();
        assert!(moved.is_empty(), "{node}: topics under the namespace: {moved:?}");
        assert!(
            t.iter().any(|n| n == &format!("/follower_{j}/control")),
            "{node}: {t:?}"
        );
    }
    // the parameter services are the node's: under its new name
    let v = params(d, &["--node", "/fleet/f3", "--get", "T", "--timeout", "20"]);
    assert_eq!(v["values"]["T"]["value"], 2.0, "{v}");
}

#[test]
fn parameters_from_the_command_line_and_a_params_file_hold_and_a_bad_one_is_refused_naming_it() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let file = tmp.path().join("params.yaml");
    std::fs::write(&file, "/**:\n  ros__parameters:\n    T: 2.5\n    varpi: 50.0\n").unwrap();
    let file_arg = file.to_str().unwrap();
    let _f3 = follower_with(
        d,
        &sc,
        3,
        &[
            "-p",
            "T:=3.5",
            "-p",
            "link_policy:=disconnect",
            "-p",
            "dropped_links:=[2]",
        ],
        &tmp.path().join("f3.log"),
    );
    let _f1 = follower_with(d, &sc, 1, &["--params-file", file_arg], &tmp.path().join("f1.log"));
    let names = ["T", "nu", "varpi", "link_policy", "dropped_links"];
    let get = |node: &str| {
        let mut a = vec!["--node", node, "--timeout", "30", "--get"];
        a.extend(names);
        params(d, &a)
    };
    let (v3, v1) = (get("/follower_3"), get("/follower_1"));
    let want3 = serde_json::json!({"T": 3.5, "nu": "16/121", "varpi": 100.0, "link_policy": "disconnect", "dropped_links": [2]});
    let want1 =
        serde_json::json!({"T": 2.5, "nu": "16/121", "varpi": 50.0, "link_policy": "hold", "dropped_links": []});
    for (node, v, want) in [("/follower_3", &v3, &want3), ("/follower_1", &v1, &want1)] {
        for n in names {
            assert_eq!(v["values"][n]["value"], want[n], "{node} {n}: {v}");
        }
    }
    // a bad value ends the node at once: exit 2 (bad input), the message names the parameter
    let bad_file = tmp.path().join("bad.yaml");
    std::fs::write(&bad_file, "/**:\n  ros__parameters:\n    T: -1.0\n").unwrap();
    let cases: [(&[&str], &str); 3] = [
        (&["-p", "nu:=3/121"], "--ros-args -p nu: nu: k1 must be even and k2 odd"),
        (
            &["--params-file", bad_file.to_str().unwrap()],
            "T must be a finite number > 0",
        ),
        (
            &["-p", "gain:=1.0"],
            "--ros-args -p gain: gain is not a parameter of this node",
        ),
    ];
    for (ros, said) in cases {
        let log = tmp.path().join("bad.log");
        let mut f = follower_with(d, &sc, 2, ros, &log);
        let st = f.wait_timeout(Duration::from_secs(30));
        let text = std::fs::read_to_string(&log).unwrap();
        assert_eq!(st.code(), Some(2), "{ros:?}: {text}");
        assert!(text.contains(said), "{ros:?}: expected '{said}' in: {text}");
    }
}

#[test]
fn the_log_level_changes_what_a_node_logs() {
    // four followers that end on their own (no plant: discovery times out after 3 s, exit 1),
    // each at another --log-level; counted: the lines of each level in its stderr
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=3"], &sc);
    let levels: [&[&str]; 4] = [
        &["--log-level", "debug"],
        &[],
        &["--log-level", "WARN"],
        &["--log-level", "fatal"],
    ];
    let mut runs: Vec<(Group, std::path::PathBuf)> = levels
        .iter()
        .enumerate()
        .map(|(i, ros)| {
            let log = tmp.path().join(format!("f{}.log", i + 1));
            (follower_with(d, &sc, i as u32 + 1, ros, &log), log)
        })
        .collect();
    let mut counts = Vec::new();
    for ((g, log), ros) in runs.iter_mut().zip(levels) {
        let st = g.wait_timeout(Duration::from_secs(60));
        let text = std::fs::read_to_string(log.as_path()).unwrap();
        assert_eq!(st.code(), Some(1), "{ros:?}: a discovery time-out: {text}");
        assert!(text.contains("error: follower: node '/follower_"), "{ros:?}: {text}");
        let n = |l: &str| text.lines().filter(|s| s.contains(&format!(" {l} "))).count();
        counts.push((ros, n("DEBUG"), n("INFO"), n("WARN")));
    }
    let [dbg, def, warn, fatal] = [counts[0], counts[1], counts[2], counts[3]];
    let what = format!("(level, DEBUG, INFO, WARN lines): {counts:?}");
    assert!(dbg.1 >= 1 && dbg.2 >= 1, "debug shows DEBUG and INFO {what}");
    assert!(def.1 == 0 && def.2 >= 1, "the default is info {what}");
    assert!(warn.1 == 0 && warn.2 == 0 && warn.3 >= 1, "warn shows WARN only {what}");
    assert!(
        fatal.1 + fatal.2 + fatal.3 == 0,
        "fatal (error) shows none of them {what}"
    );
}
