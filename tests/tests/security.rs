//! Secure runs (DDS Security with a keystore.sh keystore) and forgers: each test on its own
//! ROS_DOMAIN_ID; every process spawned is killed at the end.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 180;
const LIMIT: Duration = Duration::from_secs(180);

/// The keystore's governance with write access control turned off, signed with its CA: what a
/// DDS stack that skips its own permission checks would behave like.
fn lax_governance(ks: &Path, out: &Path) -> PathBuf {
    let g = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    let lax = g.replace(
        "<enable_write_access_control>true",
        "<enable_write_access_control>false",
    );
    assert_ne!(g, lax);
    let xml = out.join("lax_governance.xml");
    std::fs::write(&xml, lax).unwrap();
    let p7s = out.join("lax_governance.p7s");
    let o = openssl(&[
        "smime",
        "-sign",
        "-text",
        "-in",
        xml.to_str().unwrap(),
        "-out",
        p7s.to_str().unwrap(),
        "-signer",
        ks.join("public/ca.cert.pem").to_str().unwrap(),
        "-inkey",
        ks.join("private/ca.key.pem").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    p7s
}

/// An enclave `/intruder` in keystore `ks`: a new key and certificate from its CA, and
/// /follower_2's permissions granted to it, signed by its CA.
fn intruder_enclave(ks: &Path) -> PathBuf {
    let e = ks.join("enclaves/intruder");
    let cp = Command::new("cp")
        .arg("-rL")
        .arg(ks.join("enclaves/follower_2"))
        .arg(&e)
        .status()
        .unwrap();
    assert!(cp.success());
    let p = |f: &str| e.join(f).to_str().unwrap().to_string();
    let ca = ks.join("public/ca.cert.pem").to_str().unwrap().to_string();
    let ca_key = ks.join("private/ca.key.pem").to_str().unwrap().to_string();
    let (key, csr, cert, perm) = (p("key.pem"), p("cert.csr"), p("cert.pem"), p("permissions.xml"));
    for a in [
        vec![
            "genpkey",
            "-algorithm",
            "EC",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-out",
            &key,
        ],
        vec!["req", "-new", "-key", &key, "-subj", "/CN=\\/intruder", "-out", &csr],
        vec![
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            &ca,
            "-CAkey",
            &ca_key,
            "-set_serial",
            "77",
            "-days",
            "30",
            "-out",
            &cert,
        ],
    ] {
        let o = openssl(&a);
        assert!(
            o.status.success(),
            "openssl {a:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let xml = std::fs::read_to_string(&perm).unwrap();
    std::fs::write(&perm, xml.replace("CN=/follower_2", "CN=/intruder")).unwrap();
    let signed = p("permissions.p7s");
    let o = openssl(&[
        "smime", "-sign", "-text", "-in", &perm, "-out", &signed, "-signer", &ca, "-inkey", &ca_key,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    e
}

/// A forger in the background, its stdout (one JSON line at the end) to `out`.
fn forger(name: &str, mut cmd: Command, out: &Path, d: u32) -> (Group, PathBuf) {
    let file = out.join(format!("{name}.json"));
    cmd.stdout(Stdio::from(std::fs::File::create(&file).unwrap()))
        .stderr(Stdio::from(
            std::fs::File::create(out.join(format!("{name}.log"))).unwrap(),
        ));
    (Group::spawn(name, cmd, d), file)
}

fn forger_report(mut g: Group, file: &Path) -> serde_json::Value {
    let st = g.wait_timeout(LIMIT);
    let text = std::fs::read_to_string(file).unwrap_or_default();
    let log = std::fs::read_to_string(file.with_extension("log")).unwrap_or_default();
    assert!(st.success(), "{} {st}: {text}\n{log}", g.name);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{}: {e}: {text:?}\n{log}", g.name))
}

/// The record equals the in-process run to the bit, with no sample missing. (Duplicates are not
/// counted against it: when the CPU is busy, a first sample can go out before the endpoints'
/// keys are exchanged, is repaired later, and the plant has meanwhile repeated its step.)
fn assert_equals_in_process(out: &Path, sim: &Path) {
    assert_as_simulated(out, sim);
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["distributed"]["missing_samples"], 0, "{}", s["distributed"]);
}

/// What launch.sh printed, and every node log that has an error line, for a failure message.
fn launch_output(out: &Path) -> String {
    let r = |p: PathBuf| std::fs::read_to_string(p).unwrap_or_default();
    let mut s = format!(
        "{}\n{}",
        r(out.with_extension("stdout")),
        r(out.with_extension("stderr"))
    );
    for e in std::fs::read_dir(out.join("logs")).into_iter().flatten().flatten() {
        let log = r(e.path());
        if log.contains("error") || log.contains("ERROR") || log.contains("panicked") {
            s.push_str(&format!("\n== {}\n{log}", e.path().display()));
        }
    }
    s
}

#[test]
fn a_secured_run_equals_the_in_process_run_and_no_forger_reaches_a_reader() {
    // The forgers also load secure discovery: a forger whose handshake never completes is
    // resent to every second, in the same burst as the genuine handshakes. With RustDDS's
    // stateless reader at depth 1 a burst kept only its last message, and about 2 runs in 5
    // one genuine pair ran out of resends and never met (PATCHED.md, patch 6); this run must
    // pass at the first try.
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore(&ks, d, &[]);
    // another CA's keystore, and in it an identity /intruder that may publish
    // /follower_2/state, for that CA
    let other = tmp.path().join("other_ca");
    keystore(&other, d, &[]);
    let intruder = intruder_enclave(&other);
    let lax = lax_governance(&ks, tmp.path());
    // each forger goes on until the run has written its summary (at most 60 s)
    let out = tmp.path().join("dist");
    let done = out.join("summary.json");
    let until = ["--seconds", "60", "--until", done.to_str().unwrap()];
    // the forger of another CA is on the domain before the run starts, the others join it
    let mut other_cmd = Command::new(bin("dds_forger"));
    other_cmd.arg("--enclave").arg(&intruder).args(until);
    let (g3, f3) = forger("other_ca_forger", other_cmd, tmp.path(), d);
    let mut launch = launch_bg(
        &scenario("paper.toml"),
        &out,
        // 3 s: the forgers publish through the whole run (> 1 000 samples each)
        &["--secure", ks.to_str().unwrap(), "--set", "timing.t_end=3"],
        d,
    );
    // the forgers: rclpy without credentials (the issue's); RustDDS with the recorder's valid
    // identity and permissions (no right to publish /follower_2/state) under a governance that
    // does not check writes, so its own stack lets it write; RustDDS with another CA's identity
    let forger_py = ros2_script("forger.py");
    let mut a = vec![forger_py.as_str()];
    a.extend(until);
    let mut rclpy = ros2_python(&a);
    rclpy.env_remove("ROS_SECURITY_ENABLE");
    let (g1, f1) = forger("rclpy_forger", rclpy, tmp.path(), d);
    let mut lax_cmd = Command::new(bin("dds_forger"));
    lax_cmd
        .arg("--enclave")
        .arg(ks.join("enclaves/recorder"))
        .arg("--governance")
        .arg(&lax);
    lax_cmd.args(until);
    let (g2, f2) = forger("recorder_forger", lax_cmd, tmp.path(), d);

    let st = launch.wait_timeout(LIMIT);
    assert!(st.success(), "launch.sh --secure {st}:\n{}", launch_output(&out));
    let rclpy = forger_report(g1, &f1);
    let recorder = forger_report(g2, &f2);
    let other_ca = forger_report(g3, &f3);
    for (name, r) in [
        ("rclpy", &rclpy),
        ("recorder identity", &recorder),
        ("other CA", &other_ca),
    ] {
        assert!(r["published"].as_u64().unwrap() > 1000, "{name} forger: {r}");
        assert_eq!(r["max_matched_readers"], 0, "{name} forger reached a reader: {r}");
        assert_eq!(r["measurements"], 0, "{name} forger read the plant: {r}");
    }
    assert_equals_in_process(&out, &tmp.path().join("sim"));
    let f2log = std::fs::read_to_string(out.join("logs/follower_2.log")).unwrap();
    assert!(f2log.contains("DDS Security on"), "{f2log}");
}

#[test]
fn a_secured_run_on_a_switching_graph_equals_the_in_process_run() {
    // switching.toml's followers subscribe to new in-neighbours at every switch; secured, they
    // keep a subscription once made (a reader made again on a topic failed to decode with
    // RustDDS's DDS Security: the run stalled at the second switch, 2 s)
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore_of("switching.toml", &ks, d, &[]);
    let out = tmp.path().join("dist");
    let mut launch = launch_bg(
        &scenario("switching.toml"),
        &out,
        &["--secure", ks.to_str().unwrap(), "--set", "timing.t_end=4"],
        d,
    );
    let st = launch.wait_timeout(LIMIT);
    assert!(st.success(), "launch.sh --secure {st}:\n{}", launch_output(&out));
    assert_equals_in_process(&out, &tmp.path().join("sim"));
}

#[test]
fn a_secured_killed_follower_authenticates_again_and_the_run_stays_exact() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore(&ks, d, &[]);
    let out = tmp.path().join("dist");
    let mut launch = launch_bg_env(
        &scenario("paper.toml"),
        &out,
        // under wait, simulated time stops while a node is down: 4 s hold both deaths
        &["--secure", ks.to_str().unwrap(), "--restart", "--set", "timing.t_end=4"],
        d,
        // RustDDS's errors and its endpoints' matches, named by a failed comparison
        // (systest::misses_context): CI lost 8, 33 and 151 controller states of the restarted
        // follower after its restart (RustDDS patch 27)
        &[(
            "RUST_LOG",
            "info,rustdds=error,rustdds::rtps::writer=info,rustdds::rtps::reader=info,ros2_client=error",
        )],
    );
    wait_for_step(&mut launch, &out, 1500, LIMIT);
    kill_agent(&out, "follower_3", None);
    wait_for_step(&mut launch, &out, 2000, LIMIT);
    kill_agent(&out, "plant", None);
    let st = launch.wait_timeout(LIMIT);
    assert!(
        st.success(),
        "launch.sh --secure --restart {st}:\n{}",
        launch_output(&out)
    );
    let ev = events_log(&out);
    assert!(
        ev.contains("restart follower_3") && ev.contains("restart plant"),
        "{ev}"
    );
    for n in ["follower_3", "plant"] {
        let l = std::fs::read_to_string(out.join(format!("logs/{n}.log"))).unwrap();
        assert_eq!(
            l.matches("DDS Security on").count(),
            2,
            "{n} started twice, secured:\n{l}"
        );
    }
    assert_equals_in_process(&out, &tmp.path().join("sim"));
}

/// Follower `j`'s end-of-run report in summary.json.
fn follower_report(s: &serde_json::Value, j: u32) -> serde_json::Value {
    s["distributed"]["nodes"][format!("follower_{j}")]
        .as_array()
        .and_then(|v| v.last().cloned())
        .unwrap_or_else(|| panic!("no report of follower {j}: {}", s["distributed"]))
}

#[test]
fn in_a_plain_run_the_forger_is_a_foreign_writer_and_changes_nothing() {
    // the forger, without DDS Security: /follower_2/state from node /forger
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("dist");
    let sniffer = sniffer(d, "in_a_plain_run_the_forger_is_a_foreign_writer_and_changes_nothing");
    let mut launch = launch_bg(&scenario("paper.toml"), &out, &["--set", "timing.t_end=6"], d);
    let done = out.join("summary.json");
    let (g, f) = forger(
        "rclpy_forger",
        ros2_python(&[
            &ros2_script("forger.py"),
            "--seconds",
            "60",
            "--until",
            done.to_str().unwrap(),
        ]),
        tmp.path(),
        d,
    );
    let st = launch.wait_timeout(LIMIT);
    let payloads = sniffer.map(|s| s.stop());
    assert!(st.success(), "launch.sh {st}:\n{}", launch_output(&out));
    // unsecured, the values travel as they are: a listener on the wire reads them
    if let Some(p) = payloads {
        let (found, of) = values_on_the_wire(&out, &p);
        assert!(
            found * 2 > of,
            "only {found} of {of} values seen on the wire: the capture misses the run"
        );
    }
    let r = forger_report(g, &f);
    // it heard the plant and reached the followers that hear follower 2 ...
    assert!(r["measurements"].as_u64().unwrap() > 1000, "{r}");
    assert_eq!(
        r["max_matched_readers"], 3,
        "followers 1 and 3, and the recorder (its bag): {r}"
    );
    // ... which took none of it
    assert_equals_in_process(&out, &tmp.path().join("sim"));
    let s = read_json(&out.join("summary.json"));
    for j in [1, 3] {
        let w = &follower_report(&s, j)["writers"];
        assert!(
            w["foreign_writers"].as_u64().unwrap() > 1000,
            "follower {j}: {w}; forger {r}"
        );
        assert_eq!(w["duplicate_node_names"], serde_json::json!({}), "follower {j}: {w}");
    }
    for j in [2, 4] {
        assert_eq!(follower_report(&s, j)["writers"]["foreign_writers"], 0, "follower {j}");
    }
    let l1 = std::fs::read_to_string(out.join("logs/follower_1.log")).unwrap();
    assert!(l1.contains("foreign writer (node /forger)"), "{l1}");
}

#[test]
fn in_a_plain_run_a_second_node_named_follower_2_is_reported() {
    // what plain mode cannot stop: a forger on its own participant that calls itself
    // /follower_2 is taken for it; every node that hears it reports the second claim
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("dist");
    let mut launch = launch_bg(&scenario("paper.toml"), &out, &["--set", "timing.t_end=3"], d);
    let done = out.join("summary.json");
    let cmd = ros2_python(&[
        &ros2_script("forger.py"),
        "--seconds",
        "60",
        "--until",
        done.to_str().unwrap(),
        "--node-name",
        "follower_2",
    ]);
    let (g, f) = forger("rclpy_follower_2", cmd, tmp.path(), d);
    let st = launch.wait_timeout(LIMIT);
    let r = forger_report(g, &f);
    assert!(st.success(), "launch.sh {st}:\n{}", launch_output(&out));
    assert!(r["published"].as_u64().unwrap() > 100, "{r}");
    let s = read_json(&out.join("summary.json"));
    let rec = std::fs::read_to_string(out.join("logs/recorder.log")).unwrap_or_default();
    let claims: Vec<&str> = rec
        .lines()
        .filter(|l| l.contains("claim") || l.contains("announced"))
        .collect();
    assert_eq!(
        s["distributed"]["duplicate_node_names"],
        serde_json::json!({"/follower_2": 2}),
        "{}\nthe recorder's log on claims and announcements:\n{}",
        s["distributed"],
        claims.join("\n")
    );
    let w = &follower_report(&s, 1)["writers"];
    assert_eq!(w["duplicate_node_names"], serde_json::json!({"/follower_2": 2}), "{w}");
    let l1 = std::fs::read_to_string(out.join("logs/follower_1.log")).unwrap();
    assert!(l1.contains("more than one participant claims node /follower_2"), "{l1}");
}

#[test]
fn with_encrypt_a_listener_on_the_wire_reads_no_value_of_the_run() {
    // docs/src/security.md: with --encrypt nothing can be read. A listener on the wire (an
    // AF_PACKET capture of the run's RTPS ports, as tshark) looks for the states' values of
    // the record, as CDR doubles, and finds none (the same capture finds them in a plain run:
    // in_a_plain_run_the_forger_is_a_foreign_writer_and_changes_nothing).
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore(&ks, d, &["--encrypt"]);
    let Some(sniffer) = sniffer(d, "with_encrypt_a_listener_on_the_wire_reads_no_value_of_the_run") else {
        return;
    };
    let out = tmp.path().join("dist");
    let mut launch = launch_bg(
        &scenario("paper.toml"),
        &out,
        &["--secure", ks.to_str().unwrap(), "--set", "timing.t_end=1"],
        d,
    );
    let st = launch.wait_timeout(LIMIT);
    let payloads = sniffer.stop();
    assert!(st.success(), "launch.sh --secure {st}:\n{}", launch_output(&out));
    let (found, of) = values_on_the_wire(&out, &payloads);
    assert_eq!(found, 0, "{found} of {of} values readable on the wire");
}

/// A capture of domain `d`'s RTPS ports; `None` (the test noted as skipped) when it cannot be
/// opened (not root).
fn sniffer(d: u32, test: &str) -> Option<systest::sniff::Sniffer> {
    match systest::sniff::Sniffer::start(d) {
        Ok(s) => Some(s),
        Err(e) => {
            note(
                "SKIPPED",
                &format!("security::{test}"),
                0,
                &[format!("no packet capture ({e}): needs root")],
            );
            None
        }
    }
}

/// How many of the record's state values (every follower's x at every 10th step from 100 on,
/// 8 a step) appear in the captured datagrams as CDR doubles, of how many; asserts that the
/// capture saw the run (more than 5 000 datagrams) and that there are 700 values or more.
fn values_on_the_wire(out: &Path, payloads: &[Vec<u8>]) -> (usize, usize) {
    assert!(payloads.len() > 5_000, "only {} datagrams captured", payloads.len());
    let seen: std::collections::HashSet<[u8; 8]> = payloads
        .iter()
        .flat_map(|p| p.windows(8).map(|w| <[u8; 8]>::try_from(w).unwrap()))
        .collect();
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let xs: Vec<usize> = (1..=4)
        .flat_map(|j| (1..=2).map(move |i| (j, i)))
        .map(|(j, i)| col(&h, &format!("x{j}_{i}")))
        .collect();
    let values: Vec<f64> = rows
        .iter()
        .skip(100)
        .step_by(10)
        .flat_map(|r| xs.iter().map(|&c| r[c]))
        .collect();
    assert!(values.len() >= 700, "{} values", values.len());
    let found = values.iter().filter(|v| seen.contains(&v.to_le_bytes())).count();
    (found, values.len())
}
