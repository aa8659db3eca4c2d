//! The `mas` command line: outputs, exit codes and error messages.

use std::path::Path;
use std::process::{Command, Output};

fn mas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mas"))
        .args(args)
        .output()
        .expect("run mas")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn simulate_writes_csv_summary_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = mas(&["simulate", "--out", out.to_str().unwrap(), "--set", "timing.t_end=3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("follower | settling time t_s [s] | t_s <= T"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with("t,y0,x1_1,x1_2,z1_1,z1_2,alpha1_1,zeta1_1,chi_hat1_1,chi_hat1_2,u1,x2_1,"),
        "{header}"
    );
    assert!(header.ends_with(",u4"));
    assert_eq!(csv.lines().count(), 1 + 3001);
    let first: Vec<f64> = lines.next().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(&first[..4], &[0.0, -1.0, -1.2, 1.0]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let followers = summary["followers"].as_array().unwrap();
    assert_eq!(followers.len(), 4);
    for (j, f) in followers.iter().enumerate() {
        assert_eq!(f["agent"], j + 1);
        assert!(f["settling_time_s"].as_f64().unwrap() < 2.0);
        assert_eq!(f["settled_within_T"], true);
        assert!(f["max_abs_z1_after_T"].as_f64().unwrap() < 16.0 / 121.0);
        assert!(f["max_abs_u"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(summary["divergence"], serde_json::Value::Null);
    assert_eq!(summary["scenario"]["controller"]["nu"], "16/121");
    assert_eq!(summary["scenario"]["timing"]["t_end"], 3.0);
    for png in ["z1.png", "outputs.png", "control.png", "chi_hat.png", "filter.png"] {
        let p = out.join(png);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
}

fn assert_rejected(args: &[&str], needle: &str) {
    let o = mas(args);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains(needle), "{args:?}: expected {needle:?} in {e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn bad_input_exits_2_with_the_field_named() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_str().unwrap();
    assert_rejected(
        &["simulate", "--out", out, "--set", "controller.nu=3/121"],
        "controller.nu: k1 must be even and k2 odd",
    );
    assert_rejected(
        &["simulate", "--out", out, "--set", "controller.nu=2/5"],
        "controller.nu: must lie in (0, 1/e)",
    );
    assert_rejected(
        &["simulate", "--out", out, "--set", "timing.dt=-1"],
        "timing.dt: must be a finite number > 0, got -1",
    );
    assert_rejected(
        &["simulate", "--out", out, "--set", "controller.wat=1"],
        "controller.wat: unknown field `wat`",
    );
    assert_rejected(
        &["simulate", "--out", out, "--set", "graph.leader=[0,0,0,0]"],
        "follower 1 has no directed path from the leader",
    );
    assert_rejected(
        &["simulate", "--out", out, "--set", "nonsense"],
        "--set nonsense: expected KEY=VALUE",
    );
    assert_rejected(
        &["simulate", "--out", out, "--scenario", "/nonexistent.toml"],
        "cannot read scenario /nonexistent.toml",
    );
    assert_rejected(
        &["simulate", "--out", out, "--integrator", "euler"],
        "invalid value 'euler' for '--integrator",
    );
    assert_rejected(&["sweep", "--initial", "gauss:0:1"], "--initial must be uniform:LO:HI");
    let bad = Path::new(out).join("bad.toml");
    std::fs::write(
        &bad,
        agents::scenario::PAPER_TOML.replace("omega = 0.01", "omega = -0.01"),
    )
    .unwrap();
    assert_rejected(
        &["simulate", "--out", out, "--scenario", bad.to_str().unwrap()],
        "controller.omega: must be a finite number > 0, got -0.01",
    );
}

#[test]
fn divergence_exits_3_and_says_where() {
    let tmp = tempfile::tempdir().unwrap();
    let o = mas(&[
        "simulate",
        "--out",
        tmp.path().to_str().unwrap(),
        "--no-plots",
        "--set",
        "timing.dt=0.05",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("DIVERGED: follower"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("summary.json")).unwrap()).unwrap();
    assert!(summary["divergence"]["agent"].as_u64().is_some());
    let csv = std::fs::read_to_string(tmp.path().join("trajectories.csv")).unwrap();
    assert!(!csv.contains("NaN") && !csv.contains("inf"));
}

#[test]
fn convergence_and_sweep_print_their_tables() {
    let o = mas(&["convergence", "--set", "timing.t_end=2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(
        t.starts_with("dt          | integrator  | max|x - x_ref| | order"),
        "{t}"
    );
    assert_eq!(t.lines().count(), 2 + 4);
    let tmp = tempfile::tempdir().unwrap();
    let o = mas(&[
        "sweep",
        "--initial",
        "uniform:-2:2",
        "--runs",
        "6",
        "--seed",
        "3",
        "--set",
        "timing.t_end=2.5",
        "--out",
        tmp.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(t.contains("sweep: 6 runs"), "{t}");
    let csv = std::fs::read_to_string(tmp.path().join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.starts_with("run,x1_1_0,x1_2_0,"));
}

#[test]
fn policy_writes_the_documents_of_every_node_and_names_a_bad_date() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("enclaves");
    let dates = [
        "--not-before",
        "2026-01-01T00:00:00",
        "--not-after",
        "2036-01-01T00:00:00",
    ];
    let mut args = vec!["policy", "--domain", "42", "--out", out.to_str().unwrap()];
    args.extend(dates);
    let o = mas(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        "/recorder\n/leader\n/follower_1\n/follower_2\n/follower_3\n/follower_4\n/plant\n"
    );
    let p = std::fs::read_to_string(out.join("follower_2/permissions.xml")).unwrap();
    assert!(p.contains("<subject_name>CN=/follower_2</subject_name>"), "{p}");
    assert!(p.contains("<id>42</id>"), "{p}");
    assert!(p.contains("<not_after>2036-01-01T00:00:00</not_after>"), "{p}");
    assert!(p.contains("<topic>rt/leader/state</topic>"), "{p}");
    assert!(!p.contains("rt/follower_1/state"), "follower 2 hears no follower: {p}");
    let g = std::fs::read_to_string(out.join("governance.xml")).unwrap();
    assert!(g.contains("<data_protection_kind>SIGN</data_protection_kind>"), "{g}");
    assert_rejected(
        &[
            "policy",
            "--out",
            "/tmp/x",
            "--not-before",
            "2026-01-01",
            "--not-after",
            "2036-01-01T00:00:00",
        ],
        "--not-before '2026-01-01': expected a UTC date YYYY-MM-DDTHH:MM:SS",
    );
    assert_rejected(
        &[
            "policy",
            "--domain",
            "300",
            "--out",
            "/tmp/x",
            "--not-before",
            "a",
            "--not-after",
            "b",
        ],
        "300 is not in 0..=232",
    );
}

#[test]
fn a_bad_expression_exits_2_naming_the_field_the_expression_and_the_position() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_str().unwrap();
    let sc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/paper_expr.toml");
    let sc = sc.to_str().unwrap();
    let rejected =
        |set: &str, needle: &str| assert_rejected(&["simulate", "--out", out, "--scenario", sc, "--set", set], needle);
    rejected(
        "plant.f=[\"c*cos(x1) + q\", \"x2\"]",
        "plant.f[0]: unknown variable 'q' (this field may use: x1, x2, t, c, d1, d2) at position 12 in \"c*cos(x1) + q\"",
    );
    rejected(
        "plant.f=[\"x1\", \"cosh(x1, x2)\"]",
        "plant.f[1]: 'cosh' takes 1 argument, got 2 at position 0 in \"cosh(x1, x2)\"",
    );
    rejected(
        "plant.f=[\"x1\", \"frob(x2)\"]",
        "plant.f[1]: unknown function 'frob' (known: abs, ",
    );
    rejected(
        "plant.tau=[\"d1*sin(t\", \"0\"]",
        "plant.tau[0]: '(' is never closed at position 6 in \"d1*sin(t\"",
    );
    rejected(
        "plant.f=[\"ln(x1)\", \"x2\"]",
        "plant.f[0]: is NaN for follower 1 at its initial state x = [-1.2, 1.0], t = 0: \"ln(x1)\"",
    );
    rejected(
        "plant.f=[\"x2\", \"x1\"]",
        "plant.f[0]: uses x2, but f_1 may depend on x1..x1 only",
    );
    rejected(
        "leader.y0=\"sin(omega*t)\"",
        "leader.y0: unknown variable 'omega' (this field may use: t) at position 4 in \"sin(omega*t)\"",
    );
    rejected(
        "leader.y0=\"ln(t)\"",
        "leader.y0: derivative 0 of \"ln(t)\" is -inf at t = 0",
    );
    rejected(
        "plant.params.c=\"x\"",
        "plant: params.c: must be a number, or an array of numbers (one per follower), got \"x\"",
    );
}

#[test]
fn dst_exits_0_when_every_schedule_holds_and_5_with_the_failing_seeds() {
    let ok = mas(&["dst", "--seeds", "30", "--set", "timing.t_end=0.05"]);
    let out = String::from_utf8_lossy(&ok.stdout).to_string();
    assert_eq!(ok.status.code(), Some(0), "{out}{}", stderr(&ok));
    assert!(
        out.contains("dst: 30 schedules (0 failed) of 4 followers x 51 steps")
            && out.contains("30 held against mas simulate in full, 1530 rows to the bit"),
        "{out}"
    );
    // a killed follower is down 1-3 s: past a 0.6 s absent time-out under wait, the run fails
    let bad = mas(&[
        "dst",
        "--seeds",
        "20",
        "--faults",
        "kill",
        "--set",
        "timing.t_end=0.05",
        "--set",
        "timing.absent_timeout_s=0.6",
    ]);
    let out = String::from_utf8_lossy(&bad.stdout).to_string();
    assert_eq!(bad.status.code(), Some(5), "{out}{}", stderr(&bad));
    assert!(
        out.contains("FAILED seed ") && out.contains("replay: mas dst --seed "),
        "{out}"
    );
    assert!(out.contains("/plant failed: no control from /follower_"), "{out}");
}

#[test]
fn dst_refuses_a_real_time_scenario_naming_the_field() {
    let o = mas(&["dst", "--seeds", "3", "--set", "timing.mode=\"realtime\""]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("timing.mode: the deterministic simulation checks lockstep runs, got \"realtime\""),
        "{e}"
    );
    assert!(
        o.stdout.is_empty(),
        "no schedule ran: {}",
        String::from_utf8_lossy(&o.stdout)
    );
}

#[test]
fn soak_report_exits_2_naming_a_missing_run_directory_or_a_bad_fault_log() {
    let dir = tempfile::tempdir().unwrap();
    let none = dir.path().join("none");
    let facts = ["--seed", "1", "--domain", "90", "--launch-rc", "0", "--wall-s", "1.5"];
    let o = mas(&[&["soak-report", "--run", none.to_str().unwrap()], &facts[..]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{}: run directory: is not a directory", none.display())),
        "{}",
        stderr(&o)
    );
    let tsv = dir.path().join("faults.tsv");
    std::fs::write(&tsv, "n\tkind\ttarget\tscheduled\tat\nx\tkill\tplant\t10\t12\n").unwrap();
    let o = mas(&[&["soak-report", "--run", dir.path().to_str().unwrap()], &facts[..]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!(
            "{}: line 2, column \"n\": expected a number, got 'x'",
            tsv.display()
        )),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("soak.json").exists());
}

#[test]
fn report_writes_one_self_contained_page_and_exits_2_naming_a_bad_file() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = mas(&[
        "simulate",
        "--no-plots",
        "--out",
        run.to_str().unwrap(),
        "--set",
        "timing.t_end=2.5",
        "--set",
        "faults=[{link=\"2->3\",from=1.0,until=1.5}]",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = dir.path().join("elsewhere.html");
    let o = mas(&["report", run.to_str().unwrap(), "--out", page.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        format!("wrote {}", page.display())
    );
    assert!(!run.join("report.html").exists(), "--out writes only there");
    let html = std::fs::read_to_string(&page).unwrap();
    // one row per follower in the settling table, all settled within T = 2 s
    let settling = html.split("<table class=\"settling\">").nth(1).unwrap();
    let settling = settling.split("</table>").next().unwrap();
    assert_eq!(settling.matches("<tr><td>").count(), 4, "{settling}");
    assert_eq!(settling.matches("<td class=\"yes\">yes</td>").count(), 8, "{settling}");
    // nothing from the network: no external script, style, image or font
    for needle in ["src=\"http", "href=\"http", "url(http", "@import"] {
        assert!(!html.contains(needle), "{needle}");
    }
    assert!(
        html.contains("\"label\":\"link 2->3 down\""),
        "the drop is in the page's data"
    );
    // the default place, RUN_DIR/report.html
    let o = mas(&["report", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(run.join("report.html").exists());

    // a truncated trajectories.csv: exit 2, the file, the line and the column named
    let csv = run.join("trajectories.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines = text.lines().count();
    std::fs::write(&csv, &text[..text.len() - 40]).unwrap();
    let o = mas(&["report", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.starts_with(&format!("error: {}: line {lines}, column \"", csv.display())) && e.contains("(truncated?)"),
        "{e}"
    );
    // a cell that is no number
    std::fs::write(&csv, text.replacen("\n0.0,", "\n0x,", 1)).unwrap();
    let e = stderr(&mas(&["report", run.to_str().unwrap()]));
    assert!(
        e.starts_with(&format!(
            "error: {}: line 2, column \"t\": expected a number, got '0x'",
            csv.display()
        )),
        "{e}"
    );
    // a bad summary.json and a missing run directory
    std::fs::write(&csv, &text).unwrap();
    std::fs::write(run.join("summary.json"), "{\"followers\": [").unwrap();
    let o = mas(&["report", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains(&format!("{}: EOF while parsing", run.join("summary.json").display())),
        "{}",
        stderr(&o)
    );
    let gone = dir.path().join("nothing");
    let o = mas(&["report", gone.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o).trim(),
        format!("error: {}: run directory: is not a directory", gone.display())
    );
}

#[test]
fn generate_writes_normalised_weights_with_the_leader_share_and_rejects_what_it_cannot_offer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ring.toml");
    let f = out.to_str().unwrap();
    let o = mas(&["generate", "--followers", "3", "--topology", "ring", "--out", f]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    // order 2's share 1/4: follower 1 already hears the leader with 1/2
    assert!(
        text.contains("adjacency = [\n  [0, 0, 0.5],\n  [0.75, 0, 0],\n  [0, 0.75, 0],\n]\nleader = [0.5, 0.25, 0.25]"),
        "{text}"
    );
    let o = mas(&[
        "generate",
        "--followers",
        "3",
        "--topology",
        "ring",
        "--leader-share",
        "0",
        "--out",
        f,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("leader = [0.5, 0, 0]"), "{text}");
    let o = mas(&[
        "generate",
        "--followers",
        "3",
        "--order",
        "4",
        "--topology",
        "star",
        "--out",
        f,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("leader = [1, 0.9, 0.9]"), "{text}");
    assert_rejected(
        &["generate", "--followers", "3", "--leader-share", "1", "--out", f],
        "expected a number in [0, 1), got \"1\"",
    );
    assert_rejected(&["generate", "--followers", "3", "--order", "5", "--out", f], "--order");
}
