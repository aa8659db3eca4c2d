//! `launch_scripts/mas.launch.xml` against what `launch.sh` starts (`launch.sh --dry-run`, its
//! plan): the same nodes in the same order, each the same binary with the same arguments. No
//! process is started (no ROS_DOMAIN_ID); `ros2 launch` itself is not in tests/ros2/setup.sh's
//! venv (launch and launch_xml are no PyPI wheels).

use std::collections::BTreeMap;
use std::process::Command;
use systest::*;

/// Arguments only launch.sh's supervision needs (a launch has no progress file for kill_agent.sh
/// and no placement): flag and its value, per node.
const SUPERVISOR_ONLY: [(&str, &str); 2] = [("recorder", "--nice"), ("plant", "--progress")];

/// Nodes in start order: (name, command words).
type Plan = Vec<(String, Vec<String>)>;

/// The launch file's executables: (name, cmd) with `$(var NAME)` replaced by the arg defaults
/// (`$(dirname)` = launch_scripts/), and the defaults themselves.
fn launch_file() -> (Plan, BTreeMap<String, String>) {
    let script = r#"
import json, sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
args = {a.get("name"): a.get("default") for a in root.findall("arg")}
nodes = [[e.get("name"), e.get("cmd")] for e in root.findall("executable")]
print(json.dumps({"args": args, "nodes": nodes, "other": [c.tag for c in root if c.tag not in ("arg", "executable")]}))
"#;
    let file = root().join("launch_scripts/mas.launch.xml");
    let o = Command::new("python3")
        .args(["-c", script])
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["other"],
        serde_json::json!([]),
        "the launch file has more than args and executables"
    );
    let dir = root().join("launch_scripts").display().to_string();
    let defaults: BTreeMap<String, String> = v["args"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, d)| (k.clone(), d.as_str().unwrap().replace("$(dirname)", &dir)))
        .collect();
    let nodes = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            let mut cmd = n[1].as_str().unwrap().to_string();
            for (k, d) in &defaults {
                cmd = cmd.replace(&format!("$(var {k})"), d);
            }
            assert!(!cmd.contains("$("), "unresolved substitution in {cmd}");
            let words = cmd.split_whitespace().map(String::from).collect();
            (n[0].as_str().unwrap().to_string(), words)
        })
        .collect();
    (nodes, defaults)
}

/// `launch.sh SCENARIO --dry-run --no-pin --out OUT`: (name, command words) per node.
fn launch_sh_plan(scenario: &std::path::Path, out: &std::path::Path) -> Plan {
    let o = Command::new("bash")
        .arg(launch_script())
        .arg(scenario)
        .args(["--dry-run", "--no-pin", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "launch.sh --dry-run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let mut w = l.split_whitespace().map(String::from);
            (w.next().unwrap(), w.collect())
        })
        .collect()
}

/// The command with its program (first word) as a canonical path.
fn program_canonical(mut w: Vec<String>) -> Vec<String> {
    let p = std::fs::canonicalize(&w[0]).unwrap_or_else(|e| panic!("{}: {e}", w[0]));
    w[0] = p.display().to_string();
    w
}

#[test]
fn the_launch_file_starts_the_same_processes_as_launch_sh() {
    let (file, defaults) = launch_file();
    let bin_dir = std::fs::canonicalize(&defaults["bin"]).unwrap();
    assert_eq!(bin_dir, std::fs::canonicalize(root().join("target/release")).unwrap());
    // the launch file is the paper's example: launch.sh's plan for paper.toml
    let paper = scenario("paper.toml");
    assert_eq!(
        std::fs::canonicalize(&defaults["scenario"]).unwrap(),
        std::fs::canonicalize(&paper).unwrap()
    );
    let tmp = systest::tempdir();
    let out = tmp.path().join("plan");
    let plan = launch_sh_plan(&paper, &out);
    let resolved = out.join("scenario.toml").display().to_string();
    let names = |n: &[(String, Vec<String>)]| n.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&file), names(&plan), "the nodes (in start order) differ");
    assert_eq!(
        plan.len(),
        7,
        "recorder, leader, 4 followers, plant: {:?}",
        names(&plan)
    );
    let mut compared = 0;
    for ((name, f), (_, p)) in file.iter().zip(&plan) {
        // the same program and arguments, the scenario and report paths aside
        let same_path = |w: &String, ours: &str, theirs: &str| if w == theirs { ours.to_string() } else { w.clone() };
        let mut want: Vec<String> = p
            .iter()
            .map(|w| same_path(w, "SCENARIO", &resolved))
            .map(|w| same_path(&w, "OUT", &out.display().to_string()))
            .collect();
        for (node, flag) in SUPERVISOR_ONLY {
            if let Some(i) = want.iter().position(|w| w == flag).filter(|_| node == name) {
                want.drain(i..i + 2);
            }
        }
        let got: Vec<String> = f
            .iter()
            .map(|w| same_path(w, "SCENARIO", &defaults["scenario"]))
            .map(|w| same_path(&w, "OUT", &defaults["out"]))
            .collect();
        let (want, got) = (program_canonical(want), program_canonical(got));
        let ros = got.iter().position(|w| w == "--ros-args").unwrap_or(got.len());
        assert_eq!(
            got[..ros],
            want[..],
            "{name}: the launch file runs {f:?}, launch.sh {p:?}"
        );
        // the node name ROS sees is the one launch.sh's node takes by default
        assert_eq!(
            got[ros..],
            ["--ros-args", "-r", &format!("__node:={name}")],
            "{name}: {f:?}"
        );
        compared += 1;
    }
    assert_eq!(compared, 7);
}
