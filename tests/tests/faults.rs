//! Processes that die, come back or stop answering during a lockstep run (launch.sh --restart,
//! launch_scripts/kill_agent.sh, SIGSTOP): the run goes on, finishes and says what it missed.
//! Each test on its own ROS_DOMAIN_ID; every process spawned is killed at the end.

use serde_json::Value;
use std::path::Path;
use std::time::Duration;
use systest::*;

const BASE: u32 = 140;
const LIMIT: Duration = Duration::from_secs(150);

/// summary.json, the recorded rows, the in-process twin's rows, the header.
type Finished = (Value, Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<String>);

/// The paper's example for 6 s, its in-process twin and the launch (in the background).
struct Run {
    tmp: tempfile::TempDir,
    launch: Group,
}

impl Run {
    fn start(args: &[&str]) -> Run {
        let tmp = tempfile::tempdir().unwrap();
        let mut all = vec!["--set", "timing.t_end=6"];
        all.extend_from_slice(args);
        let launch = launch_bg(&scenario("paper.toml"), &tmp.path().join("dist"), &all, domain(BASE));
        Run { tmp, launch }
    }
    /// Kills `name` (kill -9) once the plant is at step 2500, keeps it down until step 3500,
    /// lets `launch.sh --restart` bring it back, and waits for the end. Returns the step seen
    /// just before the kill.
    fn crash_and_restart(&mut self, name: &str) -> (u64, Finished) {
        let out = self.out();
        let killed = wait_for_step(&mut self.launch, &out, 2500, LIMIT);
        kill_agent(&out, name, Some("--hold"));
        wait_for_step(&mut self.launch, &out, 3500, LIMIT);
        kill_agent(&out, name, Some("--release"));
        (killed, self.finish())
    }

    fn out(&self) -> std::path::PathBuf {
        self.tmp.path().join("dist")
    }
    fn finish(&mut self) -> Finished {
        let st = self.launch.wait_timeout(LIMIT);
        let out = self.out();
        let s = std::fs::read_to_string(out.join("summary.json")).unwrap_or_else(|_| {
            panic!(
                "no summary.json (launch.sh {st}):\n{}\n{}",
                std::fs::read_to_string(out.with_extension("stdout")).unwrap_or_default(),
                std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default()
            )
        });
        let sim = self.tmp.path().join("sim");
        simulate(&out.join("scenario.toml"), &sim);
        let (h, rows) = read_csv(&out.join("trajectories.csv"));
        let (_, twin) = read_csv(&sim.join("trajectories.csv"));
        assert_eq!(rows.len(), 6001, "every step has a row, missing cells empty");
        (serde_json::from_str(&s).unwrap(), rows, twin, h)
    }
}

fn log(out: &Path, name: &str) -> String {
    std::fs::read_to_string(out.join("logs").join(format!("{name}.log"))).unwrap_or_default()
}

/// The missing step ranges of `topic` in the record (inclusive).
fn missing_ranges(s: &Value, topic: &str) -> Vec<(u64, u64)> {
    let m = s["distributed"]["missing"].as_array().unwrap();
    let e: Vec<&Value> = m.iter().filter(|e| e["topic"] == topic).collect();
    assert_eq!(e.len(), 1, "{topic} should have missing samples: {m:?}");
    e[0]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[0].as_u64().unwrap(), r[1].as_u64().unwrap()))
        .collect()
}

/// The outage of `topic`: one long range, then (a rejoining node catching up with the plant)
/// at most a few short gaps within `catch_up` steps after it. Returns the long range.
fn outage(s: &Value, topic: &str, catch_up: u64) -> (u64, u64) {
    let r = missing_ranges(s, topic);
    let (a, b) = r[0];
    let end = r.last().unwrap().1;
    assert!(
        end <= b + catch_up,
        "{topic}: gaps long after the outage {a}-{b}: {r:?}"
    );
    (a, b)
}

/// The outage of `topic` after a [`Run::crash_and_restart`] at `killed`: the only topic with
/// missing samples, starting at the kill (within the kill's latency) and ending after the
/// release at step 3500.
fn crash_outage(s: &Value, topic: &str, catch_up: u64, killed: u64) -> (u64, u64) {
    let (a, b) = outage(s, topic, catch_up);
    assert_eq!(
        s["distributed"]["missing"].as_array().unwrap().len(),
        1,
        "{}",
        s["distributed"]
    );
    assert!(
        a >= killed && a <= killed + 300,
        "{topic}: outage starts at the kill ({killed}): {a}"
    );
    assert!(
        (3500..5700).contains(&b),
        "{topic}: outage ends after the release (3500): {b}"
    );
    (a, b)
}

/// Columns of `name` prefix (e.g. "f3_") in the header.
fn cols(h: &[String], prefix: &str) -> Vec<usize> {
    h.iter()
        .enumerate()
        .filter(|(_, c)| c.starts_with(prefix))
        .map(|(i, _)| i)
        .collect()
}

fn assert_rows_equal(rows: &[Vec<f64>], twin: &[Vec<f64>], upto: usize, h: &[String]) {
    for k in 0..upto {
        for c in 0..h.len() {
            assert_eq!(
                rows[k][c].to_bits(),
                twin[k][c].to_bits(),
                "step {k}, column {}: {} vs in-process {}",
                h[c],
                rows[k][c],
                twin[k][c]
            );
        }
    }
}

#[test]
fn a_killed_follower_is_restarted_and_rejoins_at_the_current_step() {
    let mut run = Run::start(&["--restart"]);
    let out = run.out();
    let (killed, (s, rows, twin, h)) = run.crash_and_restart("follower_3");
    // exactly follower 3's controller states of its outage are missing, nothing else
    let (a, b) = crash_outage(&s, "/follower_3/controller_state", 60, killed);
    let l3 = log(&out, "follower_3");
    assert!(l3.contains(&format!("joined the run at step {}", b + 1)), "{l3}");
    let plant = log(&out, "plant");
    assert!(plant.contains("follower absent"), "{plant}");
    assert!(plant.contains("follower is back"), "{plant}");
    let ev = std::fs::read_to_string(out.join("run/events.log")).unwrap();
    assert!(
        ev.contains("exit follower_3") && ev.contains("rc=137") && ev.contains("restart follower_3"),
        "{ev}"
    );
    // before the crash the run is the in-process computation, to the bit
    assert_rows_equal(&rows, &twin, a as usize, &h);
    // the plant kept integrating follower 3 (its measurement is complete) ...
    for (k, row) in rows.iter().enumerate() {
        for c in cols(&h, "x3_") {
            assert!(row[c].is_finite(), "x3 at step {k}");
        }
    }
    // ... and the restarted controller keeps it (or brings it back) in the band
    let nu = 16.0 / 121.0;
    let z = cols(&h, "z3_1")[0];
    for (k, row) in rows.iter().enumerate().skip(b as usize + 300) {
        assert!(
            row[z].abs() <= nu,
            "z3_1 = {} at step {k}, after rejoining at {}",
            row[z],
            b + 1
        );
    }
    // its neighbour (4 hears 3) counted the missing states as deadline misses
    assert!(
        s["distributed"]["deadline_misses"][3].as_u64().unwrap() > 0,
        "{}",
        s["distributed"]
    );
}

#[test]
fn a_killed_leader_is_restarted_and_its_followers_go_on() {
    let mut run = Run::start(&["--restart"]);
    let out = run.out();
    let (killed, (s, rows, twin, h)) = run.crash_and_restart("leader");
    // the leader publishes up to 22 steps ahead of the clock, so the gap starts after the kill
    let (a, b) = crash_outage(&s, "/leader/state", 0, killed);
    assert!(
        log(&out, "leader").contains("joined the run at step"),
        "{}",
        log(&out, "leader")
    );
    let f2 = log(&out, "follower_2");
    assert!(f2.contains("source absent"), "{f2}");
    assert!(f2.contains("source is back"), "{f2}");
    // follower 2 (the only one hearing the leader, b_2 = 1) held y0 while it was gone
    assert!(
        s["distributed"]["deadline_misses"][1].as_u64().unwrap() >= b - a,
        "{}",
        s["distributed"]
    );
    assert_rows_equal(&rows, &twin, a as usize, &h);
    for f in s["followers"].as_array().unwrap() {
        assert!(
            f["settling_time_s"].as_f64().unwrap() < 6.0,
            "back in the band by the end: {f}"
        );
    }
}

#[test]
fn a_killed_recorder_resumes_and_keeps_every_row_it_wrote() {
    let mut run = Run::start(&["--restart"]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 2500, LIMIT);
    kill_agent(&out, "recorder", Some("--hold"));
    let written = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let lines_before = written.lines().count();
    wait_for_step(&mut run.launch, &out, 3000, LIMIT);
    kill_agent(&out, "recorder", Some("--release"));
    let (s, rows, twin, h) = run.finish();
    assert!(lines_before > 2000, "rows were on disk before the kill: {lines_before}");
    assert!(s["distributed"]["resumed_rows"].as_u64().unwrap() + 1 >= lines_before as u64 - 1);
    // nothing but the recorder failed: every cell that was recorded is the in-process value
    let mut empty = 0;
    for k in 0..rows.len() {
        for c in 0..h.len() {
            if rows[k][c].is_nan() {
                empty += 1;
                assert!(
                    k + 2 >= lines_before,
                    "a row on disk before the kill lost a cell: step {k}"
                );
            } else {
                assert_eq!(rows[k][c].to_bits(), twin[k][c].to_bits(), "step {k}, {}", h[c]);
            }
        }
    }
    assert!(empty > 0, "the recorder was down for some steps");
    assert!(s["distributed"]["missing_samples"].as_u64().unwrap() > 0);
    assert!(out.join("run.mcap").exists() && out.join("run.1.mcap").exists());
}

#[test]
fn a_paused_follower_does_not_stall_the_run() {
    let mut run = Run::start(&[]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 2000, LIMIT);
    let pid: i32 = std::fs::read_to_string(out.join("run/follower_2.pid"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // SAFETY: signals to a process this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let t0 = std::time::Instant::now();
    // the others go on without it: absent after 3 deadlines (1.5 s), then at full speed
    let k = wait_for_step(&mut run.launch, &out, 3000, Duration::from_secs(30));
    let paused_for = t0.elapsed();
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let (s, rows, twin, h) = run.finish();
    assert!(k >= 3000 && paused_for < Duration::from_secs(20), "{paused_for:?}");
    let plant = log(&out, "plant");
    assert!(plant.contains("follower absent"), "{plant}");
    // its controller states from the pause on are missing (and reported), the rest is complete
    let r = missing_ranges(&s, "/follower_2/controller_state");
    assert!(r[0].0 >= 2000 && r[0].1 >= 2900, "{r:?}");
    for m in s["distributed"]["missing"].as_array().unwrap() {
        assert_eq!(m["topic"], "/follower_2/controller_state", "{m}");
    }
    // the plant never stopped: every measurement of every follower is there
    for (k, row) in rows.iter().enumerate() {
        for c in (1..=4).flat_map(|j| cols(&h, &format!("x{j}_"))) {
            assert!(row[c].is_finite(), "{} at step {k}", h[c]);
        }
    }
    // followers 1 and 3 hear 2: their misses are counted
    let m = &s["distributed"]["deadline_misses"];
    assert!(m[0].as_u64().unwrap() > 0 && m[2].as_u64().unwrap() > 0, "{m}");
    assert_rows_equal(&rows, &twin, 2000, &h);
}
