//! The live view (`launch.sh --live`, docs/src/live.md) seen by the client the Foxglove app
//! uses: tests/live/client.mjs on @foxglove/ws-protocol, @foxglove/rosmsg and
//! @foxglove/rosmsg2-serialization (installed by tests/live/setup.sh). Every topic is advertised
//! with its ros2msg schema and received as the record holds it, bit for bit; the server's time is
//! the simulated time; a viewer that never reads loses frames (counted in the node's report) and
//! the run stays exact; bad client input is answered with a status naming it. Each test on its
//! own ROS_DOMAIN_ID (and port); every process spawned is killed at the end.

use mas_msgs::topics::TopicId;
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use systest::*;

const BASE: u32 = 130;
const LIMIT: Duration = Duration::from_secs(180);
/// Simulated seconds of the runs here (the paper's example, T = 2 s).
const T_END: &str = "timing.t_end=3";
const FOLLOWERS: u32 = 4;

/// The client's npm packages, installed once per test binary (tests/run.sh did it already).
fn live_env() {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let r = DONE.get_or_init(|| {
        let o = Command::new("bash")
            .arg(root().join("tests/live/setup.sh"))
            .output()
            .map_err(|e| e.to_string())?;
        o.status.success().then_some(()).ok_or_else(|| {
            format!(
                "{}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            )
        })
    });
    if let Err(e) = r {
        panic!("tests/live/setup.sh failed:\n{e}");
    }
}

/// The port of the live view of a run on domain `d` (one domain per test, so one port).
fn port(d: u32) -> u16 {
    17000 + d as u16
}

/// The test client in `mode` (read, stall, bad) against the live view on `port`, writing `out`.
fn client(mode: &str, port: u16, out: &Path, d: u32) -> Group {
    live_env();
    let mut cmd = Command::new("node");
    cmd.arg(root().join("tests/live/client.mjs"))
        .arg(format!("ws://127.0.0.1:{port}"))
        .arg(out)
        .arg(mode)
        .current_dir(root().join("tests/live"));
    Group::spawn(&format!("live client ({mode})"), cmd, d)
}

fn wait_ok(g: &mut Group, what: &str, limit: Duration, out: &Path) {
    let s = g.wait_timeout(limit);
    assert!(s.success(), "{what} failed ({s}); {}", launch_said(out));
}

/// A float64 the client wrote as its 16 hex digits.
fn f(v: &Value) -> f64 {
    let h = v.as_str().unwrap_or_else(|| panic!("not a hex float64: {v}"));
    f64::from_bits(u64::from_str_radix(h, 16).unwrap_or_else(|e| panic!("{h}: {e}")))
}

fn int(v: &Value) -> u64 {
    v.as_u64()
        .or_else(|| v.as_str().and_then(|s| s.parse().ok()))
        .unwrap_or_else(|| panic!("not an integer: {v}"))
}

fn stamp_ns(v: &Value) -> u64 {
    int(&v["sec"]) * 1_000_000_000 + int(&v["nanosec"])
}

/// The simulated time of a record's row (its `t`), in ns, as the stamps carry it.
fn t_ns(t: f64) -> u64 {
    mas_msgs::Time::from_secs_f64(t).unwrap().to_nanos() as u64
}

/// (field of the message, index in it, column of the record) that topic `t`'s messages carry.
fn fields(t: TopicId, n: usize) -> Vec<(&'static str, Option<usize>, String)> {
    let each = |field: &'static str, q: &str, j: u32, count: usize| {
        (0..count)
            .map(|i| (field, Some(i), format!("{q}{j}_{}", i + 1)))
            .collect::<Vec<_>>()
    };
    match t {
        TopicId::LeaderState => vec![("x", Some(0), "y0".into())],
        TopicId::FollowerState(j) | TopicId::FollowerMeasurement(j) => each("x", "x", j, n),
        TopicId::FollowerControl(j) => vec![("u", None, format!("u{j}"))],
        TopicId::FollowerControllerState(j) => {
            let mut v = each("z", "z", j, n);
            v.extend(each("alpha", "alpha", j, n - 1));
            v.extend(each("zeta", "zeta", j, n - 1));
            v.extend(each("chi_hat", "chi_hat", j, n));
            v.push(("u", None, format!("u{j}")));
            v
        }
        TopicId::Clock => vec![],
    }
}

/// The server's info and its channels: every topic of the run (4N+2), CDR with its ros2msg
/// schema named by the ROS type.
fn check_channels(got: &Value) -> Vec<TopicId> {
    assert_eq!(got["serverInfo"]["capabilities"], serde_json::json!(["time"]));
    let topics = TopicId::all(FOLLOWERS);
    let advertised: Vec<&str> = got["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    let names: Vec<String> = topics.iter().map(|t| t.name()).collect();
    assert_eq!(advertised, names, "the advertised channels, 4N+2 = 18");
    for (c, t) in got["channels"].as_array().unwrap().iter().zip(&topics) {
        let ty = t.type_name();
        let want = format!("{}/msg/{}", ty.package_name(), ty.type_name());
        assert_eq!(
            (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
            (Some("cdr"), Some("ros2msg")),
            "{t}"
        );
        assert_eq!(c["schemaName"].as_str(), Some(want.as_str()), "{t}");
    }
    topics
}

/// Checks what a reading client received against the run's record: every topic advertised with
/// its schema and received (a minimum count each), every value equal to the record's to the bit,
/// stamps and time frames the simulated time.
fn check_received(got: &Value, out: &Path) {
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let steps = rows.len();
    assert!(steps >= 3000, "the record has {steps} rows");
    let row_ns: Vec<u64> = rows.iter().map(|r| t_ns(r[0])).collect();
    // the /clock that ends a lockstep run, t_end + dt (step last + 1), said after the last row
    let sc = agents::scenario::Scenario::load(Some(&out.join("scenario.toml")), &[]).unwrap();
    let end_ns = t_ns(sc.timing.t(sc.timing.steps() + 1));
    let step_or_end = |ts: u64| row_ns.binary_search(&ts).is_ok() || ts == end_ns;
    let topics = check_channels(got);
    let mut compared = 0u64;
    for t in &topics {
        let msgs = got["messages"][t.name()]
            .as_array()
            .unwrap_or_else(|| panic!("nothing received on {t}"));
        // /clock comes every clock period (10 steps), best effort; the rest every step. The
        // client may connect after step 0 (on a loaded machine), so a quarter of the steps
        let min = if *t == TopicId::Clock { steps / 80 } else { steps / 4 };
        assert!(
            msgs.len() >= min,
            "{t}: {} messages received, expected at least {min} of {steps} steps",
            msgs.len()
        );
        for m in msgs {
            let ts = int(&m["timestamp"]);
            if *t == TopicId::Clock {
                assert_eq!(ts, stamp_ns(&m["clock"]), "{t}: timestamp of {m}");
                assert!(
                    step_or_end(ts),
                    "{t}: {ts} ns is no step's time, nor the end's {end_ns}"
                );
                continue;
            }
            let k = int(&m["step"]) as usize;
            assert!(k < steps, "{t}: step {k} beyond the record's {steps} rows");
            assert_eq!(
                ts,
                stamp_ns(&m["stamp"]),
                "{t} step {k}: the message timestamp is its stamp"
            );
            assert_eq!(
                ts, row_ns[k],
                "{t} step {k}: stamp {ts} ns, the record's t is {}",
                rows[k][0]
            );
            for (field, i, column) in fields(*t, 2) {
                let v = match i {
                    Some(i) => f(&m[field][i]),
                    None => f(&m[field]),
                };
                let want = rows[k][col(&h, &column)];
                assert!(
                    v.to_bits() == want.to_bits(),
                    "{t} step {k}: {field}[{i:?}] = {v:e} received, the record's {column} is {want:e}"
                );
                compared += 1;
            }
        }
    }
    // 49 values a step: y_0, and per follower x twice, u twice, z, alpha, zeta, chi_hat
    assert!(compared >= 12 * steps as u64, "{compared} values compared");
    let time: Vec<u64> = got["time"].as_array().unwrap().iter().map(int).collect();
    assert!(time.len() >= steps / 80, "{} time frames", time.len());
    for w in time.windows(2) {
        assert!(w[0] < w[1], "time frames go {} -> {} ns: not monotone", w[0], w[1]);
    }
    for t in &time {
        assert!(
            step_or_end(*t),
            "time frame {t} ns is no step's simulated time, nor the end's {end_ns}"
        );
    }
}

#[test]
fn a_live_client_receives_every_topic_as_the_record_holds_it() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let p = port(d).to_string();
    let recv = tmp.path().join("received.json");
    // the client first: it retries until the live view listens, and is there before step 0
    let mut reader = client("read", port(d), &recv, d);
    // through run.sh (the main job), which hands --live to launch.sh
    let mut cmd = Command::new("bash");
    cmd.arg(root().join("launch_scripts/run.sh"))
        .args(["--no-build", "--out"])
        .arg(&out)
        .args(["--set", T_END, "--live", &p])
        .stdout(std::fs::File::create(out.with_extension("stdout")).unwrap())
        .stderr(std::fs::File::create(out.with_extension("stderr")).unwrap());
    let mut launch = Group::spawn("run.sh --live", cmd, d).watch(&out);
    wait_ok(&mut launch, "run.sh --live", LIMIT, &out);
    wait_ok(&mut reader, "the reading client", Duration::from_secs(30), &out);
    let said = std::fs::read_to_string(out.with_extension("stderr")).unwrap();
    assert!(said.contains(&format!("live view: ws://localhost:{p}")), "{said}");
    // kept for a look: what a live client received
    let keep = root().join("target/live");
    std::fs::create_dir_all(&keep).unwrap();
    std::fs::copy(&recv, keep.join("received.json")).unwrap();
    check_received(&read_json(&recv), &out);
    let s = read_json(&out.join("summary.json"));
    let live = &s["distributed"]["nodes"]["live"][0];
    assert_eq!(live["clients"].as_array().map(|c| c.len()), Some(1), "{live}");
    // a quarter of the 3000 steps on each of the 18 channels at least (as check_received)
    assert!(int(&live["clients"][0]["sent"]) >= 18 * 3000 / 4, "{live}");
}

#[test]
fn a_viewer_that_never_reads_loses_frames_never_the_run_and_bad_input_is_named() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let p = port(d).to_string();
    let stalled = tmp.path().join("stalled.json");
    let bad = tmp.path().join("bad.json");
    let mut staller = client("stall", port(d), &stalled, d);
    let mut launch = launch_bg(
        &scenario("paper.toml"),
        &out,
        &["--set", T_END, "--live", &p, "--live-queue", "64"],
        d,
    );
    let mut bad_client = client("bad", port(d), &bad, d);
    wait_ok(&mut bad_client, "the bad client", Duration::from_secs(60), &out);
    wait_ok(&mut launch, "launch.sh --live", LIMIT, &out);
    staller.kill();
    // the run is what `mas simulate` computes, to the bit
    assert_as_simulated(&out, &tmp.path().join("sim"));
    assert_eq!(read_json(&stalled)["subscribed"], 18);
    // the stalled client's drops, per topic, in the node's report (mas node-reports)
    let s = read_json(&out.join("summary.json"));
    let live = &s["distributed"]["nodes"]["live"][0];
    let clients = live["clients"].as_array().expect("clients in the live view's report");
    let worst = clients
        .iter()
        .max_by_key(|c| c["dropped"].as_object().map_or(0, |m| m.values().map(int).sum::<u64>()))
        .unwrap();
    let per_topic = worst["dropped"].as_object().unwrap();
    let dropped: u64 = per_topic.values().map(int).sum();
    assert!(dropped > 0, "no frames dropped for a client that never read: {live}");
    assert!(
        per_topic.keys().any(|k| TopicId::parse(k).is_some()),
        "drops are counted per topic: {per_topic:?}"
    );
    assert!(int(&live["dropped"]) >= dropped, "{live}");
    let log = std::fs::read_to_string(out.join("logs/live.log")).unwrap();
    assert!(
        log.contains("frames dropped"),
        "live.log does not name the drops:\n{log}"
    );
    check_bad_input(&read_json(&bad));
}

/// Whether process `pid` is there and not a zombie.
fn running(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(')').map(|(_, r)| r.trim_start().to_string()))
        .is_some_and(|r| !r.starts_with('Z') && !r.starts_with('X'))
}

#[test]
fn ctrl_c_stops_the_live_view_with_the_run() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let p = port(d).to_string();
    let mut launch = launch_bg(
        &scenario("paper.toml"),
        &out,
        &["--set", "timing.t_end=30", "--live", &p],
        d,
    );
    wait_for_step(&mut launch, &out, 1000, LIMIT);
    let live = pid_of(&out, "live");
    assert!(running(live), "the live view (pid {live}) is not running at step 1000");
    // SAFETY: SIGINT to the launch.sh this test started.
    unsafe { libc::kill(launch.child.id() as i32, libc::SIGINT) };
    let st = launch.wait_timeout(LIMIT);
    assert_eq!(st.code(), Some(130), "launch.sh {st}; {}", launch_said(&out));
    assert!(!running(live), "the live view (pid {live}) outlived Ctrl-C");
}

#[test]
fn both_scripts_document_the_live_view() {
    for (script, want) in [
        ("launch.sh", "--live [PORT]  also start the live view"),
        ("run.sh", "--live: the live view"),
    ] {
        let o = Command::new("bash")
            .arg(root().join("launch_scripts").join(script))
            .arg("--help")
            .output()
            .unwrap();
        let usage = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && usage.contains(want), "{script} --help:\n{usage}");
        assert!(usage.contains("[--live [PORT]]"), "{script} --help:\n{usage}");
    }
    // a port that is none is named
    let o = Command::new("bash")
        .arg(launch_script())
        .args([scenario("paper.toml").to_str().unwrap(), "--live", "70000", "--dry-run"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--live: expected a port 1-65535, got '70000'"), "{err}");
}

/// Each bad input got an error status naming it; the handshake without the subprotocol was
/// refused naming it.
fn check_bad_input(got: &Value) {
    let status: Vec<(u64, &str)> = got["status"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (int(&s["level"]), s["message"].as_str().unwrap()))
        .collect();
    let unknown = got["channels"].as_array().unwrap().len() + 100;
    for want in [
        "malformed JSON: ".to_string(),
        "unknown op \"callService\"".to_string(),
        format!("unknown channel id {unknown} (subscription 1)"),
        "duplicate subscription id 2 (in use for channel 1)".to_string(),
        "binary message of 5 bytes refused".to_string(),
    ] {
        assert!(
            status.iter().any(|(l, m)| *l == 2 && m.contains(&want)),
            "no error status with \"{want}\"; the statuses: {status:?}"
        );
    }
    assert_eq!(status.len(), 5, "{status:?}");
    assert_eq!(got["refused"]["status"], 400, "{got}");
    assert!(
        got["refused"]["body"]
            .as_str()
            .unwrap()
            .contains("foxglove.websocket.v1"),
        "{got}"
    );
}
