//! Several followers per process (`launch.sh --per-process K`, `follower --index 1,2,3`): the
//! lockstep record is the in-process run's to the bit for every K, and ROS 2 tools see the
//! same nodes and topics as with one process per follower (docs/src/distributed.md, "Several
//! followers per process"). Each test on its own ROS_DOMAIN_ID; every process spawned is killed.

use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 236;
/// The nodes ros2_tools_see_the_same_nodes_and_topics_in_one_process_as_in_four waits for.
const FOUR: &str = "/follower_1,/follower_2,/follower_3,/follower_4";
const LIMIT: Duration = Duration::from_secs(120);

#[test]
fn a_grouped_run_equals_the_in_process_run_for_every_k() {
    // six third-order followers on a graph with a cycle: groups of 2, of 4 (and one of 2) and
    // one of all six; links cross groups and stay inside them
    let mut runs = 0;
    for (k, groups) in [
        (2, vec!["1-2", "3-4", "5-6"]),
        (4, vec!["1-4", "5-6"]),
        (6, vec!["1-6"]),
    ] {
        let d = domain(BASE);
        let tmp = systest::tempdir();
        let out = tmp.path().join("dist");
        let per = k.to_string();
        let mut launch = launch_bg(
            &scenario("cycle6_n3.toml"),
            &out,
            &["--per-process", &per, "--set", "timing.t_end=2"],
            d,
        );
        let st = launch.wait_timeout(LIMIT);
        assert!(st.success(), "--per-process {k}: launch.sh {st}\n{}", launch_said(&out));
        let said = std::fs::read_to_string(out.with_extension("stderr")).unwrap();
        let processes = groups.len() + 3;
        assert!(
            said.contains(&format!(", {processes} processes")),
            "--per-process {k}: {said}"
        );
        let ev = events_log(&out);
        for g in &groups {
            assert!(
                ev.contains(&format!(" start followers_{g} pid=")),
                "--per-process {k}: {ev}"
            );
        }
        assert!(
            !ev.contains(" start follower_"),
            "--per-process {k}: a follower alone: {ev}"
        );
        // how long discovery took: printed, and in events.log
        let line = format!(" s after the launch ({processes} processes)");
        assert!(
            said.contains("launch.sh: discovery: step 0 began ") && said.contains(&line),
            "--per-process {k}: {said}"
        );
        assert_eq!(ev.matches(" discovered after ").count(), 1, "--per-process {k}: {ev}");
        let sim = tmp.path().join("sim");
        simulate(&out.join("scenario.toml"), &sim);
        assert_as_simulated(&out, &sim);
        let s = read_json(&out.join("summary.json"));
        assert_eq!(
            s["distributed"]["missing_samples"], 0,
            "--per-process {k}: {}",
            s["distributed"]
        );
        // every follower is its own node with its own report
        for j in 1..=6 {
            let r = &s["distributed"]["nodes"][format!("follower_{j}")];
            assert_eq!(
                r.as_array().map(Vec::len),
                Some(1),
                "--per-process {k}, follower {j}: {r}"
            );
            assert_eq!(
                r[0]["writers"]["foreign_writers"], 0,
                "--per-process {k}, follower {j}: {r}"
            );
        }
        runs += 1;
    }
    assert_eq!(runs, 3);
}

/// Per node of the run (sorted), its publishers' and subscriptions' topics with their types.
fn endpoints(g: &serde_json::Value) -> Vec<(String, String, Vec<String>)> {
    let mut all = Vec::new();
    for side in ["publishers_by_node", "subscriptions_by_node"] {
        for (node, ends) in g[side].as_object().unwrap() {
            for e in ends.as_array().unwrap() {
                all.push((node.clone(), side.to_string(), vec![e.to_string()]));
            }
        }
    }
    all.sort();
    all
}

#[test]
fn ros2_tools_see_the_same_nodes_and_topics_in_one_process_as_in_four() {
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    // four processes, then one, each waiting for a plant that never comes
    let d4 = domain(BASE);
    let four = {
        let _f = waiting_followers(d4, &sc);
        ros2_graph(d4, FOUR, &tmp.path().join("four.json"))
    };
    let d1 = domain(BASE);
    let mut cmd = Command::new(bin("follower"));
    cmd.arg("--scenario")
        .arg(&sc)
        .args(["--index", "1,2,3,4"])
        .stdout(Stdio::null())
        .stderr(Stdio::from(
            std::fs::File::create(tmp.path().join("group.log")).unwrap(),
        ));
    let one = {
        let _g = Group::spawn("followers 1-4", cmd, d1);
        ros2_graph(d1, FOUR, &tmp.path().join("one.json"))
    };
    let nodes = |g: &serde_json::Value| {
        let mut n: Vec<String> = g["nodes"].as_array().unwrap().iter().map(|n| n.to_string()).collect();
        n.sort();
        n
    };
    assert_eq!(nodes(&one), nodes(&four));
    assert!(nodes(&one).len() >= 4, "{:?}", nodes(&one));
    let (e1, e4) = (endpoints(&one), endpoints(&four));
    assert!(e4.len() >= 4 * 5, "only {} endpoints in four processes", e4.len());
    if let Some(i) = (0..e1.len().max(e4.len())).find(|&i| e1.get(i) != e4.get(i)) {
        panic!(
            "the first endpoint that differs (#{i}): one process {:?}, four {:?}",
            e1.get(i),
            e4.get(i)
        );
    }
    let log = std::fs::read_to_string(tmp.path().join("group.log")).unwrap();
    assert!(
        log.contains("one process, one participant, one node per follower"),
        "{log}"
    );
}

#[test]
fn a_group_refuses_what_would_apply_to_all_of_its_followers() {
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&[], &sc);
    let run = |args: &[&str]| {
        let o = Command::new(bin("follower"))
            .arg("--scenario")
            .arg(&sc)
            .args(args)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (rc, e) = run(&["--index", "1,2", "--stats", "s.csv"]);
    assert_eq!(rc, Some(2), "{e}");
    assert!(
        e.contains("--stats s.csv: with several followers (--index 1,2) the path must hold {j}"),
        "{e}"
    );
    let (rc, e) = run(&["--index", "1,5"]);
    assert_eq!(
        (rc, e.contains("--index 5: the scenario has followers 1..4")),
        (Some(2), true),
        "{e}"
    );
    let (rc, e) = run(&["--index", "3,3"]);
    assert_eq!((rc, e.contains("--index 3: given twice")), (Some(2), true), "{e}");
    let (rc, e) = run(&["--index", "1,2", "--ros-args", "-r", "__node:=f"]);
    assert_eq!((rc, e.contains("-r __node:=NAME")), (Some(2), true), "{e}");
    let o = Command::new("bash")
        .arg(launch_script())
        .arg(scenario("paper.toml"))
        .args(["--per-process", "0", "--dry-run", "--out"])
        .arg(tmp.path().join("x"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("--per-process: expected a number of followers per process >= 1, got '0'"),
        "{e}"
    );
    let o = Command::new("bash")
        .arg(launch_script())
        .arg(scenario("paper.toml"))
        .args(["--per-process", "3", "--dry-run", "--out"])
        .arg(tmp.path().join("y"))
        .output()
        .unwrap();
    let plan = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{plan}");
    let lines: Vec<&str> = plan.lines().collect();
    let names: Vec<&str> = lines.iter().map(|l| l.split(' ').next().unwrap()).collect();
    assert_eq!(
        names,
        ["recorder", "leader", "followers_1-3", "follower_4", "plant"],
        "{plan}"
    );
    // (the plan's words are shell-quoted: printf %q writes 1\,2\,3)
    assert!((lines[2].replace('\\', "") + " ").contains(" --index 1,2,3 "), "{plan}");
}
