//! launch.sh as docs/src/distributed.md and its usage header describe it: one failing node
//! stops the run and is named, Ctrl-C stops every node, the placement (pinned or `--no-pin`),
//! `timing.absent_timeout_s` ends a run naming the absent node; and the exit check that every
//! launch passes through (docs/src/faults.md) reports a crash that `--restart` papered over. Each
//! test on its own ROS_DOMAIN_ID; every process spawned is killed at the end.

use std::path::{Path, PathBuf};
use std::time::Duration;
use systest::*;

const BASE: u32 = 160;
const LIMIT: Duration = Duration::from_secs(120);
const NODES: [&str; 7] = [
    "follower_1",
    "follower_2",
    "follower_3",
    "follower_4",
    "leader",
    "plant",
    "recorder",
];

/// The paper's example with `args`, in the background, writing to `tmp/run`.
fn start(tmp: &Path, args: &[&str]) -> (PathBuf, Group) {
    let out = tmp.join("run");
    let g = launch_bg(&scenario("paper.toml"), &out, args, domain(BASE));
    (out, g)
}

/// The nodes' pids (`run/NAME.pid`), asserting that there is one for each of the 7 nodes.
fn node_pids(out: &Path) -> Vec<(String, i32)> {
    let pids = run_pids(out);
    let names: Vec<&str> = pids.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, NODES, "the pid files of {}", out.display());
    pids
}

/// The state letter of `pid` (/proc/PID/stat), if it exists.
fn state(pid: i32) -> Option<(char, i32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "PID (COMM) S PPID PGRP ...": COMM may hold spaces, so from the last ')'
    let rest: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    Some((rest.first()?.chars().next()?, rest.get(2)?.parse().ok()?))
}

fn cmdline(pid: i32) -> String {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .unwrap_or_default()
}

/// What of the run is still there: a node of `pids` still running this checkout's binary, or
/// any process of launch.sh's process group `pgid`.
fn left_over(pids: &[(String, i32)], pgid: i32) -> Vec<String> {
    let bin = root().join("target/release").display().to_string();
    let mut left: Vec<String> = pids
        .iter()
        .filter(|(_, p)| state(*p).is_some_and(|(s, _)| s != 'Z' && s != 'X') && cmdline(*p).contains(&bin))
        .map(|(n, p)| format!("{n} (pid {p}): {}", cmdline(*p)))
        .collect();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        if state(p).is_some_and(|(s, g)| g == pgid && s != 'Z') {
            left.push(format!("pid {p} of the launch's group: {}", cmdline(p)));
        }
    }
    left
}

fn stderr_of(out: &Path) -> String {
    std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default()
}

/// The non-zero exits of events.log: (node, rc).
fn failures(out: &Path) -> Vec<(String, i32)> {
    exits(out)
        .into_iter()
        .filter(|e| e.1 != 0)
        .map(|(n, rc, _)| (n, rc))
        .collect()
}

#[test]
fn a_node_killed_without_restart_stops_the_run_and_launch_sh_names_it() {
    // kill_agent.sh: "Without --restart, launch.sh treats the kill as a failure and stops the run"
    let tmp = systest::tempdir();
    let (out, mut launch) = start(tmp.path(), &["--set", "timing.t_end=30"]);
    wait_for_step(&mut launch, &out, 1000, LIMIT);
    let pids = node_pids(&out);
    kill_agent(&out, "follower_2", None);
    let st = launch.wait_timeout(LIMIT);
    let said = stderr_of(&out);
    assert_eq!(st.code(), Some(1), "launch.sh {st}:\n{said}");
    let named = format!(
        "launch.sh: follower_2 failed (exit 137); see {}/logs/follower_2.log:",
        out.display()
    );
    assert!(said.contains(&named), "no '{named}' in:\n{said}");
    assert!(said.contains("launch.sh: stopping the others"), "{said}");
    assert_eq!(failures(&out), [("follower_2".to_string(), 137)], "{said}");
    let left = left_over(&pids, launch.child.id() as i32);
    assert!(
        left.is_empty(),
        "left running after launch.sh ended:\n{}",
        left.join("\n")
    );
}

/// Ctrl-C: SIGINT to `target` (launch.sh's pid, or its process group as a terminal sends it).
fn ctrl_c_stops_every_node(to_group: bool) {
    let tmp = systest::tempdir();
    let (out, mut launch) = start(tmp.path(), &["--set", "timing.t_end=30"]);
    wait_for_step(&mut launch, &out, 1000, LIMIT);
    let pids = node_pids(&out);
    let running: Vec<&str> = pids
        .iter()
        .filter(|(_, p)| state(*p).is_some_and(|(s, _)| s != 'Z'))
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(running, NODES, "before Ctrl-C");
    let pid = launch.child.id() as i32;
    // SAFETY: SIGINT to the launch.sh this test started, or to its process group.
    unsafe { libc::kill(if to_group { -pid } else { pid }, libc::SIGINT) };
    let st = launch.wait_timeout(LIMIT);
    let said = stderr_of(&out);
    assert_eq!(st.code(), Some(130), "launch.sh {st}:\n{said}");
    assert!(said.contains("launch.sh: interrupted, stopping all nodes"), "{said}");
    assert_eq!(failures(&out), [], "{said}");
    let left = left_over(&pids, pid);
    assert!(left.is_empty(), "left running after Ctrl-C:\n{}", left.join("\n"));
}

#[test]
fn sigint_to_launch_sh_stops_every_node() {
    ctrl_c_stops_every_node(false);
}

#[test]
fn sigint_to_the_process_group_stops_every_node() {
    ctrl_c_stops_every_node(true);
}

/// Cpus_allowed_list of `pid` ("self" for this process).
fn cpus_allowed(pid: &str) -> String {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or_else(|| panic!("no Cpus_allowed_list in /proc/{pid}/status"))
        .trim()
        .to_string()
}

/// The cores of a Cpus_allowed_list ("0-1,3" -> 0, 1, 3).
fn cores(list: &str) -> Vec<u32> {
    list.split(',')
        .flat_map(|r| {
            let (a, b) = r.split_once('-').unwrap_or((r, r));
            a.parse::<u32>().unwrap()..=b.parse::<u32>().unwrap()
        })
        .collect()
}

/// Each node's affinity and the recorder's command line while the run is at step 500 or later,
/// then the run to its end.
fn placement(args: &[&str]) -> Vec<(String, String, String)> {
    let tmp = systest::tempdir();
    let mut all = vec!["--set", "timing.t_end=5"];
    all.extend_from_slice(args);
    let (out, mut launch) = start(tmp.path(), &all);
    wait_for_step(&mut launch, &out, 500, LIMIT);
    let seen = node_pids(&out)
        .into_iter()
        .map(|(n, p)| (n, cpus_allowed(&p.to_string()), cmdline(p)))
        .collect();
    let st = launch.wait_timeout(LIMIT);
    assert!(st.success(), "launch.sh {st}:\n{}", launch_said(&out));
    seen
}

#[test]
fn pinned_the_plant_and_each_follower_run_on_one_core_round_robin() {
    // launch.sh: the plant on the first core, follower j on core j (round robin); the leader
    // and the recorder (at nice 19) anywhere
    let mine = cpus_allowed("self");
    let cs = cores(&mine);
    assert!(!cs.is_empty(), "{mine}");
    for (name, allowed, cmd) in placement(&[]) {
        let want = match name.strip_prefix("follower_") {
            Some(j) => cs[j.parse::<usize>().unwrap() % cs.len()].to_string(),
            None if name == "plant" => cs[0].to_string(),
            None => mine.clone(),
        };
        assert_eq!(allowed, want, "{name}'s Cpus_allowed_list (this test's: {mine}); {cmd}");
        assert_eq!(cmd.contains("--nice 19"), name == "recorder", "{name}: {cmd}");
    }
}

#[test]
fn with_no_pin_every_node_may_run_on_every_core() {
    let mine = cpus_allowed("self");
    for (name, allowed, cmd) in placement(&["--no-pin"]) {
        assert_eq!(allowed, mine, "{name}'s Cpus_allowed_list under --no-pin; {cmd}");
        assert!(!cmd.contains("--nice"), "{name} niced under --no-pin: {cmd}");
    }
}

#[test]
fn past_absent_timeout_s_the_run_ends_with_an_error_naming_the_absent_node() {
    // README, timing.on_absent = "wait": "after timing.absent_timeout_s without it the run ends
    // with an error naming the node". Follower 1 (nobody else hears it) is stopped: the plant
    // alone waits for its control, and gives up with status 4 (PeerAbsent)
    let tmp = systest::tempdir();
    let (out, mut launch) = start(
        tmp.path(),
        &["--set", "timing.t_end=30", "--set", "timing.absent_timeout_s=2"],
    );
    wait_for_step(&mut launch, &out, 1000, LIMIT);
    let pids = node_pids(&out);
    expect_exit(&out, "plant", 4);
    signal(&out, "follower_1", libc::SIGSTOP);
    let st = launch.wait_timeout(LIMIT);
    let said = stderr_of(&out);
    assert_eq!(st.code(), Some(1), "launch.sh {st}:\n{said}");
    assert!(said.contains("launch.sh: plant failed (exit 4)"), "{said}");
    let why = "within timing.absent_timeout_s = 2 s (timing.on_absent = \"wait\"): giving up";
    let line = said
        .lines()
        .find(|l| l.contains(why))
        .unwrap_or_else(|| panic!("no '{why}' in:\n{said}"));
    assert!(line.contains("no control from /follower_1 for step "), "{line}");
    assert_eq!(failures(&out), [("plant".to_string(), 4)], "{said}");
    let left = left_over(&pids, launch.child.id() as i32);
    assert!(
        left.is_empty(),
        "left running after launch.sh ended:\n{}",
        left.join("\n")
    );
}

#[test]
fn a_crash_that_restart_recovers_from_still_fails_the_exit_check() {
    // SIGABRT is a crash, not an injected kill: launch.sh --restart restarts the follower and
    // the run succeeds, but the exit check names it
    let tmp = systest::tempdir();
    let (out, mut launch) = start(tmp.path(), &["--restart", "--set", "timing.t_end=5"]);
    wait_for_step(&mut launch, &out, 1500, LIMIT);
    // no core file (core_pattern may be "core", in the current directory)
    let no_core = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: lowers a limit of a process this test started; the pointers outlive the call.
    let r = unsafe {
        libc::prlimit(
            pid_of(&out, "follower_2"),
            libc::RLIMIT_CORE,
            &no_core,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(r, 0, "prlimit: {}", std::io::Error::last_os_error());
    signal(&out, "follower_2", libc::SIGABRT);
    let (st, bad) = launch.wait_exits(LIMIT);
    let events = events_log(&out);
    assert!(st.success(), "launch.sh {st}:\n{}", launch_said(&out));
    assert_eq!(
        events.lines().filter(|l| l.ends_with(" restart follower_2")).count(),
        1,
        "{events}"
    );
    let got: Vec<(&str, Option<i32>)> = bad.iter().map(|b| (b.node.as_str(), b.rc)).collect();
    assert_eq!(got, [("follower_2", Some(134))], "{events}");
    let text = bad[0].to_string();
    assert!(text.starts_with("follower_2 exited rc=134, not injected ("), "{text}");
    assert!(text.contains("logs/follower_2.log ends:"), "{text}");
}

#[test]
fn the_exit_check_counts_injected_exits_and_finds_panics_in_the_logs() {
    // a run directory as launch.sh leaves it, without processes
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    std::fs::create_dir_all(out.join("run")).unwrap();
    std::fs::create_dir_all(out.join("logs")).unwrap();
    let events = [
        "00:00:01.000 step=10 exit follower_3 pid=11 rc=137",
        "00:00:02.000 step=20 exit follower_3 pid=12 rc=137",
        "00:00:03.000 step=30 exit follower_1 pid=13 rc=101",
        "00:00:04.000 step=40 exit recorder pid=14 rc=0",
    ];
    std::fs::write(out.join("run/events.log"), events.join("\n") + "\n").unwrap();
    let panic = "thread 'main' panicked at agents/src/x.rs:1:1:";
    std::fs::write(out.join("logs/follower_1.log"), format!("started\n{panic}\nboom\n")).unwrap();
    std::fs::write(out.join("logs/leader.log"), format!("{panic}\n")).unwrap();
    std::fs::write(out.join("logs/plant.log"), "fine\n").unwrap();
    expect_exit(&out, "follower_3", 137);
    let bad = unexpected_exits(&out);
    let got: Vec<(&str, Option<i32>)> = bad.iter().map(|b| (b.node.as_str(), b.rc)).collect();
    // the second kill of follower 3 was not injected; follower 1's panic is its exit 101;
    // the leader's panic did not end it
    assert_eq!(
        got,
        [("follower_3", Some(137)), ("follower_1", Some(101)), ("leader", None)]
    );
    assert_eq!(bad[0].what, events[1]);
    assert!(
        bad[1].log_tail.contains(panic) && bad[1].log_tail.contains("boom"),
        "{}",
        bad[1]
    );
    assert_eq!(bad[2].what, panic);
    expect_exit(&out, "follower_3", 137);
    expect_exit(&out, "follower_1", 101);
    expect_exit(&out, "leader", 101);
    assert_eq!(unexpected_exits(&out), []);
}

#[test]
fn run_sh_runs_the_paper_example_and_prints_the_summary_table() {
    // README "The two commands": the main job runs the paper's example as 7 processes, writes
    // the record to --out and prints the summary table (--no-build: the test build's binaries)
    let tmp = systest::tempdir();
    let out = tmp.path().join("main");
    let stdout = tmp.path().join("run.sh.stdout");
    let mut cmd = std::process::Command::new("bash");
    cmd.arg(root().join("launch_scripts/run.sh"))
        .args(["--no-build", "--out"])
        .arg(&out)
        .args(["--set", "timing.t_end=2.5"])
        .stdout(std::fs::File::create(&stdout).unwrap())
        .stderr(std::fs::File::create(tmp.path().join("run.sh.stderr")).unwrap());
    let st = Group::spawn("run.sh", cmd, domain(BASE))
        .watch(&out)
        .wait_timeout(LIMIT);
    let said = std::fs::read_to_string(&stdout).unwrap();
    assert!(st.success(), "run.sh {st}: {said}\n{}", launch_said(&out));
    // the table: the header, then one row per follower, each settled within T = 2 s
    let lines: Vec<&str> = said.lines().collect();
    let head = lines
        .iter()
        .position(|l| l.starts_with("follower | settling time t_s [s] | t_s <= T"))
        .unwrap_or_else(|| panic!("no summary table in:\n{said}"));
    for j in 1..=4 {
        let row: Vec<&str> = lines[head + 1 + j].split('|').map(str::trim).collect();
        assert_eq!(row[0], j.to_string(), "row {j}: {row:?}");
        assert_eq!(row[2], "yes", "follower {j} settled within T: {row:?}");
    }
    assert!(said.contains(&format!("wrote {}", out.display())), "{said}");
    // the record: the in-process computation, to the bit, with its plots
    assert_as_simulated(&out, &tmp.path().join("sim"));
    assert_eq!(read_json(&out.join("summary.json"))["all_settled_within_T"], true);
    for png in ["z1.png", "outputs.png", "control.png"] {
        assert!(out.join(png).exists(), "{png}");
    }
}

#[test]
fn run_sh_names_an_unknown_argument_and_shows_its_usage() {
    let run = |args: &[&str]| {
        std::process::Command::new("bash")
            .arg(root().join("launch_scripts/run.sh"))
            .args(args)
            .output()
            .unwrap()
    };
    let bad = run(&["--bogus"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("run.sh: unknown argument '--bogus'") && err.contains("--no-build"),
        "{err}"
    );
    let help = run(&["--help"]);
    assert_eq!(help.status.code(), Some(0));
    let usage = String::from_utf8_lossy(&help.stdout);
    assert!(
        usage.starts_with("The main job:") && usage.contains("[--secure KEYSTORE] [--no-build]"),
        "{usage}"
    );
}

#[test]
fn with_progress_launch_sh_prints_the_step_its_rate_and_the_time_left() {
    // a line a second: "step K/N (P%)", then with ", R steps/s, ETA S s" once K moved
    let tmp = systest::tempdir();
    let (out, mut g) = start(tmp.path(), &["--progress", "--set", "timing.t_end=3"]);
    let st = g.wait_timeout(LIMIT);
    assert!(st.success(), "launch.sh {st}: {}", launch_said(&out));
    let said = stderr_of(&out);
    // "step K/3000 (P%)[, R steps/s, ETA S s]" as numbers
    // (K, P, (R, S))
    type Progress = (u64, u64, Option<(u64, u64)>);
    let parse = |l: &str| -> Option<Progress> {
        let (head, rest) = l.strip_prefix("step ")?.split_once("/3000 (")?;
        let (pct, rest) = rest.split_once("%)")?;
        let tail = match rest {
            "" => None,
            r => {
                let (rate, eta) = r.strip_prefix(", ")?.split_once(" steps/s, ETA ")?;
                Some((rate.parse().ok()?, eta.strip_suffix(" s")?.parse().ok()?))
            }
        };
        Some((head.parse().ok()?, pct.parse().ok()?, tail))
    };
    let mut seen: Vec<u64> = Vec::new();
    for l in said.lines().filter(|l| l.starts_with("step ")) {
        let (k, pct, tail) = parse(l).unwrap_or_else(|| panic!("not a progress line: {l:?} in\n{said}"));
        assert_eq!(pct, 100 * k / 3000, "{l}");
        if let Some((rate, eta)) = tail {
            assert_eq!(eta, (3000 - k) / rate.max(1), "{l}");
        }
        if let Some(&prev) = seen.last() {
            assert!(k >= prev, "the step went back: {l} after step {prev}");
        }
        seen.push(k);
    }
    assert!(!seen.is_empty(), "no progress line in:\n{said}");
}
