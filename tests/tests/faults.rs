//! Processes that die, come back or stop answering during a lockstep run (launch.sh --restart,
//! launch_scripts/kill_agent.sh, SIGSTOP): the run goes on, finishes and says what it missed.
//! Each test on its own ROS_DOMAIN_ID; every process spawned is killed at the end.

use std::time::Duration;
use systest::*;

mod fault_run;
use fault_run::*;

#[test]
fn a_killed_follower_is_restarted_and_rejoins_at_the_current_step() {
    // on_absent = "zero": the plant goes on without it (actuator released)
    let mut run = Run::start(&["--restart", "--set", "timing.on_absent=\"zero\""]);
    let out = run.out();
    let (killed, (s, rows, twin, h)) = run.crash_and_restart("follower_3");
    // exactly follower 3's controller states of its outage are missing, nothing else
    let (a, b) = crash_outage(&s, "/follower_3/controller_state", 60, killed, (&out, "follower_3", 0));
    let l3 = node_log(&out, "follower_3");
    assert!(l3.contains(&format!("joined the run at step {}", b + 1)), "{l3}");
    assert_reinitialised(&rows, &h, 3, b as usize + 1);
    let plant = node_log(&out, "plant");
    assert!(plant.contains("follower absent"), "{plant}");
    assert!(plant.contains("follower is back"), "{plant}");
    let ev = events_log(&out);
    assert!(
        ev.contains("exit follower_3") && ev.contains("rc=137") && ev.contains("restart follower_3"),
        "{ev}"
    );
    // before the crash the run is the in-process computation, to the bit. The kill can land
    // after follower 3 checkpointed step a - 1 and before that step's state reached follower 4,
    // its only out-neighbour: follower 4 then went on without it (on_absent = "zero", after one
    // deadline), and the restarted follower 3 sends step a - 1 again, so the record has all of
    // follower 3's step a - 1. In that step only follower 4's controller may differ.
    assert_rows_equal(&rows, &twin, a as usize - 1, &h);
    let k = a as usize - 1;
    for (c, name) in h.iter().enumerate() {
        let of_4 = name
            .trim_start_matches(|ch: char| ch.is_ascii_alphabetic() || ch == '_')
            .starts_with('4');
        if !of_4 || name.starts_with('x') {
            assert_eq!(
                rows[k][c].to_bits(),
                twin[k][c].to_bits(),
                "step {k}, column {name}: {} vs in-process {}",
                rows[k][c],
                twin[k][c]
            );
        }
    }
    // the plant kept integrating follower 3 (its measurement is complete) ...
    for (k, row) in rows.iter().enumerate() {
        for c in cols(&h, "x3_") {
            assert!(row[c].is_finite(), "x3 at step {k}");
        }
    }
    // ... and the restarted controller keeps it (or brings it back) in the band
    let nu = 16.0 / 121.0;
    let z = cols(&h, "z3_1")[0];
    assert!(rows.len() > b as usize + 1300, "a window of 1 s after the rejoin");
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
    let mut run = Run::start(&["--restart", "--set", "timing.on_absent=\"hold\""]);
    let out = run.out();
    let (killed, (s, rows, twin, h)) = run.crash_and_restart("leader");
    // the leader publishes up to 22 steps ahead of the clock, so the gap starts after the kill
    let (a, b) = crash_outage(&s, "/leader/state", 0, killed, (&out, "leader", 22));
    assert!(
        node_log(&out, "leader").contains("joined the run at step"),
        "{}",
        node_log(&out, "leader")
    );
    let f2 = node_log(&out, "follower_2");
    assert!(f2.contains("source absent"), "{f2}");
    assert!(f2.contains("source is back"), "{f2}");
    // follower 2 (the only one hearing the leader, b_2 = 1) held y0 while it was gone
    assert!(
        s["distributed"]["deadline_misses"][1].as_u64().unwrap() >= b - a,
        "{}",
        s["distributed"]
    );
    assert_rows_equal(&rows, &twin, a as usize, &h);
    // every follower is back in the band from 0.5 s after the leader's return to the end
    assert_in_band(&rows, &h, b as usize + 500, "after the leader came back");
}

#[test]
fn a_killed_recorder_resumes_and_keeps_every_row_it_wrote() {
    let mut run = Run::start(&["--restart"]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 2500, LIMIT);
    // nobody waits for the recorder: under load it runs behind the plant (1 000 steps once, c44)
    let rows_on_disk = || {
        std::fs::read_to_string(out.join("trajectories.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let since = std::time::Instant::now();
    while rows_on_disk() <= 2000 && since.elapsed() < LIMIT {
        std::thread::sleep(Duration::from_millis(20));
    }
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
    // one bag: the restarted recorder copied what the killed one had flushed and went on
    let bag = &s["distributed"]["bag"];
    assert!(bag["continued"]["messages"].as_u64().unwrap() > 0, "{bag}");
    assert!(out.join("run.mcap").exists() && !out.join("run.1.mcap").exists());
    let text = check_bag(&out, true);
    assert!(text.contains("[rosbags] /follower_2/controller_state: "), "{text}");
}

#[test]
fn a_paused_follower_under_hold_does_not_stall_the_run_and_comes_back() {
    // on_absent = "hold": the plant goes on with follower 2's last control; a pause shorter than
    // the writers' history (timing.depth = 1000 steps)
    // (--restart is for nothing here: a node stopped and continued carries on, it does not exit)
    let mut run = Run::start_for(4, &["--restart", "--set", "timing.on_absent=\"hold\""]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 1200, LIMIT);
    let pid = pid_of(&out, "follower_2");
    // SAFETY: signals to a process this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    // the others go on without it (absent after 3 deadlines): the plant passes step 1800
    let k = wait_for_step(&mut run.launch, &out, 1800, LIMIT);
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let (s, rows, twin, h) = run.finish();
    assert!(k >= 1800, "the plant stopped at step {k} while follower 2 was paused");
    let plant = node_log(&out, "plant");
    assert!(
        plant.contains("follower absent") && plant.contains("follower is back"),
        "{plant}"
    );
    // its controller states of the pause are missing (and reported), then it is back
    let r = missing_ranges(&s, "/follower_2/controller_state");
    let end = r.last().unwrap().1;
    // left far behind (more than 20 steps): it skipped its backlog and started afresh
    let l2 = node_log(&out, "follower_2");
    let joined: usize = l2
        .split("joined the run at step ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("follower 2 did not start afresh after its pause:\n{l2}"));
    assert_reinitialised(&rows, &h, 2, joined);
    // Its gaps: one long one, ending where it joined (the newest measurement it had once
    // continued, which can be the step the plant had just said), from step 1200 or later (the
    // plant had published 1200); the others catch-ups of at most MAX_CATCH_UP = 20 steps, where
    // it answered the newest of a few measurements that came at once after being late. CI of
    // 1a86861: 1201..=1203, 1205..=1209, 1211..=1815 and the join at 1816 (its logs were not
    // kept: whether it was starved before the SIGSTOP landed is not known).
    let long: Vec<(u64, u64)> = r.iter().copied().filter(|(c, d)| d - c + 1 > 20).collect();
    assert_eq!(long.len(), 1, "not one gap longer than 20 steps (the pause): {r:?}");
    let (a, b) = long[0];
    assert!(a >= 1200, "its pause {a}..={b} begins before step 1200: {r:?}");
    assert_eq!(
        b + 1,
        joined as u64,
        "its pause {a}..={b} does not end where it joined: {r:?}"
    );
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
    assert_rows_equal(&rows, &twin, 1200, &h);
    assert_in_band(&rows, &h, end as usize + 1000, "1 s after follower 2 came back");
}

/// How long each node stays stopped in [`every_node_kind_stopped_and_continued_carries_on_and_the_run_stays_exact`].
const STOP: Duration = Duration::from_secs(3);

#[test]
fn every_node_kind_stopped_and_continued_carries_on_and_the_run_stays_exact() {
    // No --restart: a node stopped (SIGSTOP) and continued (SIGCONT) just carries on. On Linux
    // its epoll_wait fails with EINTR on SIGCONT (signal(7)); RustDDS patch 14 takes that for a
    // wake-up, where 0.15.1 ended its event and discovery loops (the participant never sent or
    // received again). In turn, each for STOP: the recorder at step 1000, the plant at 2000,
    // follower 2 at 3000, the leader at 4000. Under on_absent = "wait" a stopped plant,
    // follower or leader stops simulated time; the recorder is waited for by nobody, so the
    // run goes on while it is stopped (until the plant's own stop, which may then overlap it),
    // and timing.depth keeps every sample of the run for its repair.
    let tmp = systest::tempdir();
    let out = tmp.path().join("dist");
    let mut launch = launch_bg_env(
        &scenario("paper.toml"),
        &out,
        &["--set", "timing.t_end=6", "--set", "timing.depth=6001"],
        domain(BASE),
        // RustDDS's own errors in the node logs (its loops said there why they ended), and the
        // patched poll's word that it was interrupted and polls again
        &[(
            "RUST_LOG",
            "info,rustdds=error,rustdds::polling=debug,ros2_client=error",
        )],
    );
    let plan = [
        ("recorder", 1000u64),
        ("plant", 2000),
        ("follower_2", 3000),
        ("leader", 4000),
    ];
    let mut pids = Vec::new();
    // (name, pid, stopped at, step when stopped, step just before SIGCONT)
    let mut stops: Vec<(&str, i32, std::time::Instant, u64, Option<u64>)> = Vec::new();
    let step_now = || step_now(&out).unwrap_or(0);
    let start = std::time::Instant::now();
    loop {
        let k = step_now();
        if let Some(&(name, _)) = plan.iter().find(|(n, at)| k >= *at && !stops.iter().any(|s| s.0 == *n)) {
            let pid = pid_of(&out, name);
            // SAFETY: signals to a process this test started.
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            eprintln!("stopped {name} (pid {pid}) at step {k}");
            pids.push((name, pid));
            stops.push((name, pid, std::time::Instant::now(), k, None));
        }
        for s in stops.iter_mut().filter(|s| s.4.is_none() && s.2.elapsed() >= STOP) {
            s.4 = Some(step_now());
            unsafe { libc::kill(s.1, libc::SIGCONT) };
            eprintln!("continued {} at step {}", s.0, s.4.unwrap());
        }
        if stops.len() == plan.len() && stops.iter().all(|s| s.4.is_some()) {
            break;
        }
        if let Some(st) = launch.child.try_wait().unwrap() {
            for s in &stops {
                unsafe { libc::kill(s.1, libc::SIGCONT) };
            }
            panic!(
                "the launch ended ({st}) with {stops:?} done of {plan:?}:\n{}",
                std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default()
            );
        }
        assert!(
            start.elapsed() < LIMIT,
            "the plan did not complete: {stops:?} at step {k}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let st = launch.wait_timeout(LIMIT);
    let said = std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default();
    assert!(st.success(), "launch.sh {st}:\n{said}");
    // every node is the process it was: nobody exited early or was restarted
    let mut interrupted = Vec::new();
    for (name, pid) in &pids {
        assert_eq!(pid_of(&out, name), *pid, "{name} was replaced");
        let l = node_log(&out, name);
        assert!(
            !l.contains("poll failed") && !l.contains("Failed in waiting of poll"),
            "{name}: a RustDDS loop ended on its poll:\n{l}"
        );
        if l.contains("poll interrupted") {
            interrupted.push(*name);
        }
    }
    // the mechanism: SIGCONT made polls fail with EINTR, and they polled again. Only a thread
    // asleep in epoll_wait at the SIGSTOP gets EINTR; one running, or woken and waiting for a
    // core (a busy node on a loaded host), does not. So one node may show none (ci of
    // 2026-12-24: the leader), but the run must have taken that path.
    assert!(
        !interrupted.is_empty(),
        "no node logged an interrupted poll (RUST_LOG rustdds::polling=debug) of {pids:?}"
    );
    let ev = events_log(&out);
    assert!(!ev.contains("restart"), "{ev}");
    for (name, _) in &pids {
        let exits: Vec<&str> = ev.lines().filter(|l| l.contains(&format!("exit {name} "))).collect();
        assert!(
            exits.len() == 1 && exits[0].contains("rc=0"),
            "{name} exits once, at the end, with 0: {exits:?}"
        );
    }
    // a stopped plant, follower 2 or leader stops simulated time (the leader runs a few steps
    // ahead of the plant, within its look-ahead window)
    for s in stops.iter().filter(|s| s.0 != "recorder") {
        let (at, before_cont) = (s.3, s.4.unwrap());
        assert!(
            before_cont < at + 200,
            "simulated time went on while {} was stopped: step {at} to {before_cont}",
            s.0
        );
    }
    // the record is the in-process computation to the bit, with nothing missing
    let summary = out.join("summary.json");
    let ctx = misses_context(&summary);
    let sim = tmp.path().join("sim");
    simulate(&out.join("scenario.toml"), &sim);
    assert_same_record(&out.join("trajectories.csv"), &sim.join("trajectories.csv"), &ctx);
    let (_, rows) = read_csv(&out.join("trajectories.csv"));
    assert_eq!(rows.len(), 6001, "every step has a row; {ctx}");
    let s = read_json(&summary);
    assert_eq!(
        s["distributed"]["missing_samples"], 0,
        "{}",
        s["distributed"]["missing"]
    );
    let p = plant_report(&s);
    assert_eq!(p["on_absent"], "wait");
    // the plant saw follower 2 away for most of its stop
    let o = p["outages"].as_array().unwrap();
    assert!(
        o.iter()
            .any(|o| o["follower"] == 2 && o["seconds"].as_f64().unwrap() > 1.0),
        "an outage of follower 2 reported: {p}"
    );
}

#[test]
fn under_wait_a_killed_plant_resumes_from_its_checkpoint_and_the_run_stays_exact() {
    // (under wait simulated time stops while it is down: 4 s are enough)
    let mut run = Run::start_for(4, &["--restart"]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 1500, LIMIT);
    kill_agent(&out, "plant", Some("--hold"));
    // the step the dead plant said last (its progress goes out every clock period, 10 steps)
    let said: u64 = step_now(&out).expect("the plant wrote its step");
    // down for longer than a deadline and the followers' discovery of a new plant
    std::thread::sleep(Duration::from_secs(3));
    kill_agent(&out, "plant", Some("--release"));
    let (s, rows, twin, h) = run.finish();
    assert_rows_equal(&rows, &twin, rows.len(), &h);
    assert_eq!(
        s["distributed"]["missing_samples"], 0,
        "{}",
        s["distributed"]["missing"]
    );
    assert_eq!(s["distributed"]["plant_resumes"], 1, "{}", s["distributed"]["nodes"]);
    let resumed = plant_report(&s)["resumed_from_step"].as_u64().unwrap();
    // from the checkpoint of the step under way when it died: at most one clock period past
    // the last progress it wrote (how far the run got after step 1500 depends on the load)
    assert!(
        resumed >= 1500 && (said..=said + 10).contains(&resumed),
        "resumed at {resumed}, its last progress said step {said}"
    );
    let plant = node_log(&out, "plant");
    assert!(plant.contains("resuming the run from the checkpoint"), "{plant}");
}

#[test]
fn a_recorder_dead_for_longer_than_rustdds_send_window_stalls_no_writer() {
    // A killed participant's readers stay matched for its 50 s lease; RustDDS's default send
    // window (8192 unacknowledged samples) used to fill about 8200 steps after the kill and end
    // the run with WouldBlock. The recorder reads every topic: down for 11 000 steps.
    let mut run = Run::start_for(15, &["--restart"]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 2000, LIMIT);
    kill_agent(&out, "recorder", Some("--hold"));
    wait_for_step(&mut run.launch, &out, 13000, LIMIT);
    kill_agent(&out, "recorder", Some("--release"));
    let (s, rows, twin, h) = run.finish();
    assert_eq!(s["distributed"]["would_block"], 0, "{}", s["distributed"]["nodes"]);
    // every cell that was recorded is the in-process value: no writer was held up
    for k in 0..rows.len() {
        for c in 0..h.len() {
            if !rows[k][c].is_nan() {
                assert_eq!(rows[k][c].to_bits(), twin[k][c].to_bits(), "step {k}, {}", h[c]);
            }
        }
    }
    let ev = events_log(&out);
    assert!(ev.contains("restart recorder"), "{ev}");
}

#[test]
fn under_wait_a_killed_follower_resumes_from_its_checkpoint_and_the_run_stays_exact() {
    let mut run = Run::start_for(4, &["--restart"]);
    let out = run.out();
    let killed = wait_for_step(&mut run.launch, &out, 1500, LIMIT);
    kill_agent(&out, "follower_3", None);
    let (s, rows, twin, h) = run.finish();
    let l3 = node_log(&out, "follower_3");
    let resumed: u64 = l3
        .split("resuming from the checkpoint ")
        .nth(1)
        .and_then(|t| t.split(": step ").nth(1))
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("follower 3 never resumed:\n{l3}"));
    // simulated time waited for it: when the plant said step k (the test saw `killed` before
    // the kill) every follower had answered k - 1, and once follower 3 was dead the plant said
    // no step past its checkpoint's next one (launch.sh writes the plant's step into the exit
    // line when it sees the exit) ...
    let at_exit = step_at_exit(&out, "follower_3");
    assert!(
        resumed + 1 >= killed && at_exit <= resumed + 1,
        "seen at step {killed} before the kill, at {at_exit} at its exit; resumed after {resumed}"
    );
    // ... with its filters and estimates: the run is the in-process computation, to the bit
    assert_rows_equal(&rows, &twin, rows.len(), &h);
    assert_eq!(
        s["distributed"]["missing_samples"], 0,
        "{}",
        s["distributed"]["missing"]
    );
    let o = plant_report(&s)["outages"].clone();
    assert!(o.as_array().unwrap().iter().any(|o| o["follower"] == 3), "{o}");
}

#[test]
fn on_a_switching_graph_a_killed_follower_resumes_on_the_graph_of_its_step() {
    // switching.toml: killed in the star (1 s to 2 s), follower 3 comes back subscribed to
    // what the graph of its checkpoint's step says, and follows the later switches
    let mut run = Run::start_on("switching.toml", 5, &["--restart"]);
    let out = run.out();
    let killed = wait_for_step(&mut run.launch, &out, 1400, LIMIT);
    kill_agent(&out, "follower_3", None);
    let (s, rows, twin, h) = run.finish();
    let l3 = node_log(&out, "follower_3");
    let after = l3
        .split("resuming from the checkpoint ")
        .nth(1)
        .unwrap_or_else(|| panic!("follower 3 never resumed (killed after step {killed}):\n{l3}"));
    // its second life makes the switches at 2 s and 4 s (it hears 1 in the star, 2 otherwise)
    for change in [
        "step=1900 subscribed=[2] dropped=[]",
        "step=2000 subscribed=[] dropped=[1]",
        "step=3900 subscribed=[1] dropped=[]",
        "step=4000 subscribed=[] dropped=[2]",
    ] {
        assert!(
            after.contains(&format!("in-links follow {change}")),
            "not after the restart: {change}\n{after}"
        );
    }
    assert_rows_equal(&rows, &twin, rows.len(), &h);
    assert_eq!(
        s["distributed"]["missing_samples"], 0,
        "{}",
        s["distributed"]["missing"]
    );
}

#[test]
fn under_zero_the_plant_applies_u_0_to_an_absent_follower() {
    // README: on_absent = "zero" releases an absent follower's actuator. Check it on the record:
    // while follower 2 is absent, x(k+1) is one RK4 step of the plant model from x(k) with
    // u_2 = 0 and the other followers' recorded controls, to the bit.
    let mut run = Run::start_for(4, &["--restart", "--set", "timing.on_absent=\"zero\""]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 1500, LIMIT);
    let pid = pid_of(&out, "follower_2");
    // SAFETY: signals to a process this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    wait_for_step(&mut run.launch, &out, 1800, Duration::from_secs(30));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let (s, rows, _, h) = run.finish();
    let p = plant_report(&s);
    let o = p["outages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["follower"] == 2)
        .unwrap_or_else(|| panic!("no outage of follower 2: {p}"))
        .clone();
    let (a, b) = (
        o["from_step"].as_u64().unwrap() as usize,
        o["back_at_step"].as_u64().unwrap() as usize,
    );
    assert!(b > a + 100, "outage {a}..{b}");
    let sc = agents::scenario::Scenario::load(Some(&out.join("scenario.toml")), &[]).unwrap();
    let xc: Vec<usize> = (1..=4)
        .flat_map(|j| (1..=2).map(move |i| (j, i)))
        .map(|(j, i)| col(&h, &format!("x{j}_{i}")))
        .collect();
    let uc: Vec<usize> = (1..=4).map(|j| col(&h, &format!("u{j}"))).collect();
    // other followers late at the plant (1 and 3 wait for 2 until it is absent for them too)
    let others: Vec<(usize, usize)> = p["outages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["follower"] != 2)
        .map(|o| {
            (
                o["from_step"].as_u64().unwrap() as usize,
                o["back_at_step"].as_u64().unwrap_or(u64::MAX) as usize,
            )
        })
        .collect();
    let mut checked = 0;
    for k in a + 10..b - 1 {
        if others.iter().any(|&(f, t)| (f..=t + 1).contains(&k)) {
            continue;
        }
        let mut u: Vec<f64> = uc.iter().map(|&c| rows[k][c]).collect();
        if u.iter().enumerate().any(|(j, v)| j != 1 && !v.is_finite()) {
            continue; // a control of another follower not recorded
        }
        u[1] = 0.0;
        let mut x: Vec<f64> = xc.iter().map(|&c| rows[k][c]).collect();
        sc.plant.rk4_step_all(sc.timing.t(k as u64), sc.timing.dt, &mut x, &u);
        for (i, &c) in xc.iter().enumerate() {
            assert_eq!(
                x[i].to_bits(),
                rows[k + 1][c].to_bits(),
                "step {}: {} with u_2 = 0",
                k + 1,
                h[c]
            );
        }
        checked += 1;
    }
    assert!(checked > 100, "only {checked} steps checked");
}

#[test]
fn a_recorder_stopped_over_the_last_steps_still_gets_every_sample_of_them() {
    // SIGSTOP the recorder just before the end for 4 s: longer than LINGER (1.5 s), shorter
    // than RECORD_LINGER (10 s). The leader, the plant and the followers wait for its
    // acknowledgements before they leave (mas_node::runtime::linger_for_record); when they
    // left after LINGER, the last rows lacked their samples for good.
    let mut run = Run::start_for(2, &[]);
    let out = run.out();
    wait_for_step(&mut run.launch, &out, 1900, LIMIT);
    let pid = pid_of(&out, "recorder");
    // SAFETY: signals to a process this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs(4));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let (s, rows, twin, h) = run.finish();
    assert_eq!(rows.len(), twin.len(), "rows of the run and of its twin");
    assert_rows_equal(&rows, &twin, rows.len(), &h);
    assert_eq!(
        s["distributed"]["missing_samples"], 0,
        "{}",
        s["distributed"]["missing"]
    );
}
