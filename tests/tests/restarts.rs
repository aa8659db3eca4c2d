//! `launch.sh --restart` under the default on_absent = "wait" when nodes die together, again, or
//! while another one is down (issue 27): every death is seen and restarted, a restarted node
//! whose peers are dead rejoins anyway, and the record is `mas simulate`'s to the bit. Each
//! test on its own ROS_DOMAIN_ID; every process spawned is killed at the end.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use systest::*;

const BASE: u32 = 190;
const LIMIT: Duration = Duration::from_secs(180);

/// The paper's example for `t_end` s with `--restart` (and `args`), in the background.
struct Run {
    tmp: tempfile::TempDir,
    launch: Group,
    rows: usize,
}

impl Run {
    fn start(t_end: u32, args: &[&str]) -> Run {
        let tmp = systest::tempdir();
        let t = format!("timing.t_end={t_end}");
        let mut all = vec!["--restart", "--set", t.as_str()];
        all.extend_from_slice(args);
        let launch = launch_bg(&scenario("paper.toml"), &tmp.path().join("dist"), &all, domain(BASE));
        Run {
            tmp,
            launch,
            rows: t_end as usize * 1000 + 1,
        }
    }

    fn out(&self) -> PathBuf {
        self.tmp.path().join("dist")
    }

    fn at(&mut self, k: u64) -> u64 {
        let out = self.out();
        wait_for_step(&mut self.launch, &out, k, LIMIT)
    }

    /// kill -9 of every one of `names` at once (one loop of kill(2), no script in between),
    /// each an injected exit (rc 137) for the exit check.
    fn kill_together(&self, names: &[&str]) {
        let pids: Vec<i32> = names.iter().map(|n| pid_of(&self.out(), n)).collect();
        for n in names {
            expect_exit(&self.out(), n, 128 + libc::SIGKILL);
        }
        for p in pids {
            // SAFETY: a signal to a process this test started (through launch.sh).
            unsafe { libc::kill(p, libc::SIGKILL) };
        }
    }

    /// Waits until events.log says `name` was restarted `times` times.
    fn restarted(&mut self, name: &str, times: usize) {
        let since = Instant::now();
        while restarts(&self.out(), name) < times {
            assert!(
                since.elapsed() < LIMIT,
                "{name} not restarted {times} time(s):\n{}",
                events_log(&self.out())
            );
            if let Some(st) = self.launch.child.try_wait().unwrap() {
                panic!("launch.sh ended ({st}):\n{}", events_log(&self.out()));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until each of `members` of the group process `name` said `times` times in its log
    /// that it resumed from its checkpoint.
    fn resumed(&mut self, name: &str, members: &[u32], times: usize) {
        let since = Instant::now();
        while !members
            .iter()
            .all(|&j| resumed(&node_log(&self.out(), name), j) >= times)
        {
            assert!(
                since.elapsed() < LIMIT,
                "{name}: {members:?} did not resume:\n{}",
                node_log(&self.out(), name)
            );
            if let Some(st) = self.launch.child.try_wait().unwrap() {
                panic!("launch.sh ended ({st}):\n{}", events_log(&self.out()));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits for the end: launch.sh succeeded, and the record is the in-process run to the bit
    /// with no sample missing. Returns summary.json.
    fn finish_exact(&mut self) -> Value {
        let st = self.launch.wait_timeout(LIMIT);
        let out = self.out();
        let said = || {
            format!(
                "{}\n{}",
                std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default(),
                events_log(&out)
            )
        };
        assert!(st.success(), "launch.sh {st}:\n{}", said());
        let s: Value = read_json(&out.join("summary.json"));
        let sim = self.tmp.path().join("sim");
        simulate(&out.join("scenario.toml"), &sim);
        let (_, rows) = read_csv(&out.join("trajectories.csv"));
        assert_eq!(rows.len(), self.rows, "every step has a row");
        assert_same_record(
            &out.join("trajectories.csv"),
            &sim.join("trajectories.csv"),
            &misses_context(&out.join("summary.json")),
        );
        assert_eq!(
            s["distributed"]["missing_samples"], 0,
            "{}",
            s["distributed"]["missing"]
        );
        s
    }
}

#[test]
fn two_followers_killed_at_once_are_both_restarted() {
    // bash's `wait -n` returned one of two children that died together and dropped the other:
    // follower 3 was never restarted and the run waited for it until absent_timeout_s
    let mut run = Run::start(4, &[]);
    run.at(1500);
    run.kill_together(&["follower_2", "follower_3"]);
    run.finish_exact();
    let out = run.out();
    for f in ["follower_2", "follower_3"] {
        assert_eq!(restarts(&out, f), 1, "{}", events_log(&out));
        assert!(
            node_log(&out, f).contains("resuming from the checkpoint"),
            "{f}: {}",
            node_log(&out, f)
        );
    }
    // `mas report` of this run puts both deaths and restarts on its timeline
    let tl = report_data(&out, &run.tmp.path().join("report.html"))["timeline"].clone();
    let lanes = tl["lanes"].as_array().unwrap();
    for f in ["follower_2", "follower_3"] {
        let lane = lanes
            .iter()
            .position(|l| l == f)
            .unwrap_or_else(|| panic!("no lane {f}: {lanes:?}"));
        let on = |what: &str| -> Vec<Value> {
            tl[what]
                .as_array()
                .unwrap()
                .iter()
                .filter(|b| b["lane"] == lane)
                .cloned()
                .collect()
        };
        let marks: Vec<String> = on("marks")
            .iter()
            .map(|m| m["label"].as_str().unwrap().to_string())
            .collect();
        assert!(
            marks
                .iter()
                .any(|m| m.starts_with(&format!("exit {f} ")) && m.ends_with(" rc=137")),
            "{f}: {marks:?}"
        );
        assert!(marks.contains(&format!("restart {f}")), "{f}: {marks:?}");
        let down = on("bars");
        assert_eq!(down.len(), 1, "{f}: one outage: {down:?}");
        let (t0, t1) = (down[0]["t0"].as_f64().unwrap(), down[0]["t1"].as_f64().unwrap());
        assert!(
            (1.5..=4.0).contains(&t0) && (t0..=4.0).contains(&t1),
            "{f}: [{t0}, {t1}]"
        );
        let label = down[0]["label"].as_str().unwrap();
        assert!(
            label.starts_with(&format!("{f} down (rc 137), restarted after ")),
            "{label}"
        );
    }
}

/// `mas report OUT --out PAGE`, and the data the page plots (its JSON).
fn report_data(out: &Path, page: &Path) -> Value {
    let o = std::process::Command::new(bin("mas"))
        .arg("report")
        .arg(out)
        .arg("--out")
        .arg(page)
        .output()
        .unwrap();
    assert!(o.status.success(), "mas report: {}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(page).unwrap();
    let open = "<script type=\"application/json\" id=\"data\">";
    let start = html.find(open).expect("the page's data") + open.len();
    let len = html[start..].find("</script>").unwrap();
    serde_json::from_str(&html[start..start + len]).unwrap()
}

#[test]
fn three_nodes_killed_at_once_are_all_restarted() {
    // the plant too: it and two followers rejoin one another
    let mut run = Run::start(4, &[]);
    run.at(1500);
    run.kill_together(&["plant", "follower_1", "follower_4"]);
    let s = run.finish_exact();
    let out = run.out();
    for n in ["plant", "follower_1", "follower_4"] {
        assert_eq!(restarts(&out, n), 1, "{}", events_log(&out));
    }
    assert_eq!(s["distributed"]["plant_resumes"], 1, "{}", s["distributed"]["nodes"]);
}

#[test]
fn the_leader_killed_with_the_plant_and_a_follower_says_its_states_again() {
    // every kind of node at once; the record must still be complete and exact: what the
    // killed writers had not delivered is said again (journals; the leader's states before
    // the step it rejoins at)
    let mut run = Run::start(4, &[]);
    run.at(1500);
    run.kill_together(&["leader", "plant", "follower_2"]);
    let s = run.finish_exact();
    let out = run.out();
    for n in ["leader", "plant", "follower_2"] {
        assert_eq!(restarts(&out, n), 1, "{}", events_log(&out));
    }
    let l = node_log(&out, "leader");
    assert!(l.contains("joined the run at step") && l.contains("said_again"), "{l}");
    assert_eq!(s["distributed"]["plant_resumes"], 1, "{}", s["distributed"]["nodes"]);
}

#[test]
fn the_same_follower_killed_twice_is_restarted_twice() {
    // the second kill soon after the first restart, while it rejoins
    let mut run = Run::start(4, &[]);
    run.at(1200);
    run.kill_together(&["follower_1"]);
    run.restarted("follower_1", 1);
    std::thread::sleep(Duration::from_millis(300));
    run.kill_together(&["follower_1"]);
    run.restarted("follower_1", 2);
    run.finish_exact();
}

#[test]
fn a_node_killed_while_another_is_held_down_is_restarted_meanwhile() {
    // the supervisor used to sit in follower 2's hold loop: follower 3's death was only seen
    // (if at all) once follower 2 was released
    let mut run = Run::start(4, &[]);
    let out = run.out();
    run.at(1500);
    kill_agent(&out, "follower_2", Some("--hold"));
    std::thread::sleep(Duration::from_millis(200));
    run.kill_together(&["follower_3"]);
    run.restarted("follower_3", 1);
    assert_eq!(
        restarts(&out, "follower_2"),
        0,
        "follower 2 is held: {}",
        events_log(&out)
    );
    kill_agent(&out, "follower_2", Some("--release"));
    run.finish_exact();
    assert_eq!(restarts(&out, "follower_2"), 1, "{}", events_log(&out));
}

#[test]
fn a_restarted_follower_whose_out_neighbour_is_still_dead_rejoins() {
    // follower 2's state is read by followers 1 and 3. Both 2 and 3 die; 3 stays down for
    // longer than the discovery wait: the restarted follower 2 used to fail its start-up
    // ("/follower_2/state: publisher has 1 matched subscriptions, expected at least 2", exit 1)
    let mut run = Run::start(4, &["--set", "timing.discovery_timeout_s=6"]);
    let out = run.out();
    run.at(1500);
    kill_agent(&out, "follower_3", Some("--hold"));
    run.kill_together(&["follower_2"]);
    run.restarted("follower_2", 1);
    std::thread::sleep(Duration::from_secs(9));
    kill_agent(&out, "follower_3", Some("--release"));
    run.finish_exact();
    let l2 = node_log(&out, "follower_2");
    assert!(l2.contains("rejoining the run without them"), "{l2}");
    assert!(
        !events_log(&out).lines().any(|l| l.ends_with(" rc=1")),
        "a node failed: {}",
        events_log(&out)
    );
}

#[test]
fn a_killed_group_restarts_each_of_its_followers_from_its_checkpoint() {
    // two followers per process: the process of 1 and 2 dies; once both of them resumed, both
    // processes die at once. Each follower resumes from its own checkpoint every time
    let mut run = Run::start(4, &["--per-process", "2"]);
    run.at(1200);
    run.kill_together(&["followers_1-2"]);
    run.restarted("followers_1-2", 1);
    run.resumed("followers_1-2", &[1, 2], 1);
    run.kill_together(&["followers_1-2", "followers_3-4"]);
    run.restarted("followers_1-2", 2);
    run.restarted("followers_3-4", 1);
    let s = run.finish_exact();
    let out = run.out();
    for (g, members, resumes) in [("followers_1-2", [1, 2], 2), ("followers_3-4", [3, 4], 1)] {
        let l = node_log(&out, g);
        for j in members {
            assert_eq!(resumed(&l, j), resumes, "follower {j} in {g}:\n{l}");
            // a process killed -9 reports nothing: the last life's report
            let r = &s["distributed"]["nodes"][format!("follower_{j}")];
            assert_eq!(r.as_array().map(Vec::len), Some(1), "follower {j}: {r}");
        }
    }
}

/// How many times follower `j` of a group says in the group's log `l` that it resumed.
fn resumed(l: &str, j: u32) -> usize {
    let span = format!("follower{{j={j}}}");
    l.lines()
        .filter(|line| line.contains(&span) && line.contains("resuming from the checkpoint"))
        .count()
}
