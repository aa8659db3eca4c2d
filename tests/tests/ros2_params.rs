//! Our nodes' ROS 2 parameters through the standard services, set by rclpy (peer_params.py,
//! drop_link.sh) before and while a run goes; each test on its own ROS_DOMAIN_ID (216..219).

use serde_json::Value;
use std::process::{Command, Stdio};
use std::time::Duration;
use systest::*;

const BASE: u32 = 216;

/// README: `launch_scripts/drop_link.sh FROM TO [--restore]` (sets `dropped_links` of
/// /follower_TO through rclpy); asserts the set succeeded.
fn drop_link(d: u32, args: &[&str]) {
    let o = Command::new("bash")
        .arg(root().join("launch_scripts/drop_link.sh"))
        .args(args)
        .env("ROS_DOMAIN_ID", d.to_string())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "drop_link.sh {args:?}: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(v["results"][0]["successful"], true, "{v}");
}

#[test]
fn parameters_through_the_standard_services() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.discovery_timeout_s=60"], &sc);
    let _f = waiting_followers(d, &sc);
    let l = params(
        d,
        &["--node", "/follower_3", "--list", "--names-only", "--timeout", "30"],
    );
    let names: Vec<&str> = l["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for p in [
        "T",
        "nu",
        "omega",
        "varpi",
        "dropped_links",
        "link_policy",
        "use_sim_time",
    ] {
        assert!(names.contains(&p), "{p} missing from {names:?}");
    }
    let g = params(d, &["--node", "/follower_3", "--get", "T", "nu", "link_policy"]);
    assert_eq!(g["values"]["T"]["value"], 2.0);
    assert_eq!(g["values"]["nu"]["value"], "16/121");
    assert_eq!(g["values"]["link_policy"]["value"], "hold");
    let ok = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[2]"]);
    assert_eq!(ok["results"][0]["successful"], true, "{ok}");
    assert_eq!(ok["value"]["value"], serde_json::json!([2]));
    let bad = params(d, &["--node", "/follower_3", "--set", "nu", "\"3/121\""]);
    assert_eq!(bad["results"][0]["successful"], false, "{bad}");
    assert!(
        bad["results"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("k1 must be even and k2 odd"),
        "{bad}"
    );
    assert_eq!(bad["value"]["value"], "16/121", "a rejected set leaves the value");
    let bad = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[4]"]);
    assert_eq!(bad["results"][0]["successful"], false);
    assert!(
        bad["results"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("4 is not an in-link"),
        "{bad}"
    );
    let bad = params(d, &["--node", "/follower_3", "--set", "T", "-1.5", "--type", "double"]);
    assert_eq!(bad["results"][0]["successful"], false);
    // the CLI types `[]` as a bool array: an empty array of any type means none
    for t in ["bool_array", "string_array", "double_array"] {
        let ok = params(
            d,
            &["--node", "/follower_3", "--set", "dropped_links", "[]", "--type", t],
        );
        assert_eq!(ok["results"][0]["successful"], true, "[] as {t}: {ok}");
        assert_eq!(
            ok["value"],
            serde_json::json!({"type": "integer_array", "value": []}),
            "{t}"
        );
    }
    let bad = params(d, &["--node", "/follower_3", "--set", "dropped_links", "[true]"]);
    assert_eq!(bad["results"][0]["successful"], false, "{bad}");
    // every parameter describes itself
    let names = ["T", "nu", "omega", "varpi", "dropped_links", "link_policy"];
    let mut a = vec!["--node", "/follower_3", "--describe"];
    a.extend(names);
    let ds = params(d, &a);
    for n in names {
        let dsc = &ds["descriptors"][n];
        let text = dsc["description"].as_str().unwrap_or_default();
        assert!(text.len() > 20 && !text.contains("missing"), "{n}: {dsc}");
        assert!(
            !dsc["additional_constraints"].as_str().unwrap().is_empty(),
            "{n}: {dsc}"
        );
        assert_eq!(dsc["read_only"], false, "{n}: {dsc}");
    }
    assert_eq!(ds["descriptors"]["T"]["type"], "double");
    assert_eq!(ds["descriptors"]["dropped_links"]["type"], "integer_array");
    assert!(
        ds["descriptors"]["dropped_links"]["additional_constraints"]
            .as_str()
            .unwrap()
            .contains("[2]"),
        "{ds}"
    );
    for n in ["T", "omega", "varpi"] {
        let r = &ds["descriptors"][n]["floating_point_range"];
        assert_eq!(r[0]["from_value"], 0.0, "{n}: {r}");
        assert_eq!(r[0]["to_value"], "inf", "{n}: {r}");
    }
    assert!(ds["descriptors"]["nu"]["additional_constraints"]
        .as_str()
        .unwrap()
        .contains("k1/k2"));
}

#[test]
fn dropping_a_link_at_run_time_through_a_parameter_is_applied_and_recorded() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let mut cmd = Command::new("bash");
    cmd.arg(launch_script())
        .arg(scenario("paper.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--set", "timing.t_end=5"]);
    cmd.stdout(Stdio::null()).stderr(Stdio::null());
    let mut run = Group::spawn("launch.sh", cmd, d).watch(&out);
    // lockstep (on_absent = "wait"): the plant is paused while drop_link.sh (two rclpy nodes
    // that discover the run, seconds on a loaded host) sets the parameter, so the drop and the
    // restore land about 1 000 steps apart, wherever the host's speed puts them
    let at = wait_for_step(&mut run, &out, 1000, Duration::from_secs(60));
    let plant = pid_of(&out, "plant");
    let drop_link = |args: &[&str]| {
        // SAFETY: signals to a process this test started.
        unsafe { libc::kill(plant, libc::SIGSTOP) };
        drop_link(d, args);
        unsafe { libc::kill(plant, libc::SIGCONT) };
    };
    drop_link(&["2", "3"]);
    wait_for_step(&mut run, &out, at + 1000, Duration::from_secs(60));
    drop_link(&["2", "3", "--restore"]);
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let s = read_json(&out.join("summary.json"));
    let dropped = s["distributed"]["steps_with_dropped_links"].as_u64().unwrap();
    assert!(dropped > 100, "dropped_links was not applied: {dropped} steps");
    assert_eq!(s["distributed"]["missing_samples"], 0);
    // follower 3 hears only 2 (a_32 = 1, b_3 = 0): z3_1 + x3_1 is the y_2 it used (to rounding).
    // Lockstep: while the link is down that value is frozen at the last y_2 before the drop;
    // otherwise it is y_2 of the same step.
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let (z3, x3, x2) = (col(&h, "z3_1"), col(&h, "x3_1"), col(&h, "x2_1"));
    let used: Vec<f64> = rows.iter().map(|r| r[z3] + r[x3]).collect();
    let live = |k: usize| (used[k] - rows[k][x2]).abs() <= 1e-12 * rows[k][x2].abs().max(1.0);
    let down: Vec<usize> = (0..rows.len()).filter(|&k| !live(k)).collect();
    assert!(
        down.len() as u64 + 2 >= dropped,
        "{} steps not live, {dropped} dropped",
        down.len()
    );
    let (a, b) = (down[0], *down.last().unwrap());
    assert_eq!(b - a + 1, down.len(), "one contiguous drop: {a}..{b}");
    for (k, used_k) in used.iter().enumerate().take(b + 1).skip(a) {
        let used_k = *used_k;
        let frozen = rows[a - 1][x2];
        assert!(
            (used_k - frozen).abs() <= 1e-12 * frozen.abs().max(1.0),
            "step {k}: y_2 used {} should stay frozen at step {}'s {frozen}",
            used_k,
            a - 1
        );
    }
    assert!((rows[b][x2] - rows[a][x2]).abs() > 1e-3, "y_2 itself moved meanwhile");
    assert!(b + 1000 < rows.len(), "restored well before the end (down {a}..{b})");
    // the recorder wrote the intervals into the plots' data: follower 3 only, link 2
    assert!(out.join("z1.png").exists());
}

#[test]
fn in_real_time_dropping_a_link_through_the_parameter_freezes_then_restores_it() {
    // the run-time drop in real time: while 2 -> 3 is dropped (drop_link.sh), the y_2 follower 3
    // uses (z3_1 + x3_1, a_32 = 1, b_3 = 0) stays frozen; after the restore it moves again
    let _alone = cpu_alone();
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("rt");
    let mut run = launch_bg(
        &scenario("paper.toml"),
        &out,
        // 20 s of wall time: each drop_link.sh call (two rclpy nodes that have to discover the
        // run) took up to 14 s on two cores loaded by other tests; this test runs alone (about
        // 3 s a call), and the restore must come early enough to see y_2 live again
        &["--set", "timing.mode=\"realtime\"", "--set", "timing.t_end=20"],
        d,
    );
    wait_for_step(&mut run, &out, 2000, Duration::from_secs(60));
    let drop_link = |args: &[&str]| drop_link(d, args);
    let call = std::time::Instant::now();
    drop_link(&["2", "3"]);
    let drop_took = call.elapsed().as_secs_f64();
    let dropped = step_now(&out).expect("the plant wrote its step") as usize;
    std::thread::sleep(Duration::from_secs(2));
    let call = std::time::Instant::now();
    drop_link(&["2", "3", "--restore"]);
    let restore_took = call.elapsed().as_secs_f64();
    let restored = step_now(&out).expect("the plant wrote its step") as usize;
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let (h, rows) = read_csv(&out.join("trajectories.csv"));
    let (z3, x3, x2) = (col(&h, "z3_1"), col(&h, "x3_1"), col(&h, "x2_1"));
    let used: Vec<Option<f64>> = rows
        .iter()
        .map(|r| (r[z3].is_finite() && r[x3].is_finite()).then(|| r[z3] + r[x3]))
        .collect();
    // the longest span of steps over which every recorded y_2 is the same (to rounding): the
    // drop. A step with no record (best effort may lose a controller state) neither breaks nor
    // makes a span.
    let (mut best, mut start, mut last) = ((0, 0), 0, None::<f64>);
    for (k, u) in used.iter().enumerate() {
        let Some(v) = *u else { continue };
        if !last.is_some_and(|p| (v - p).abs() <= 1e-12 * v.abs().max(1.0)) {
            start = k;
        }
        last = Some(v);
        if k - start > best.1 - best.0 {
            best = (start, k);
        }
    }
    let (a, b) = best;
    let present = used[a..=b].iter().filter(|u| u.is_some()).count();
    let missing_while_down = used[dropped.min(used.len())..restored.min(used.len())]
        .iter()
        .filter(|u| u.is_none())
        .count();
    assert!(
        b - a > 1000 && present > (b - a) / 2,
        "no frozen y_2 for 1 s or more: longest {a}..{b} with {present} steps recorded; \
         dropped at about step {dropped}, restored at about {restored}, {missing_while_down} steps \
         without z3_1 in between"
    );
    assert!(
        (rows[b][x2] - rows[a][x2]).abs() > 1e-3,
        "y_2 itself moved while it was frozen"
    );
    assert!(b <= restored + 200, "frozen until {b}, restored at about {restored}");
    // live again: the value used moves with y_2 after the restore (a held link would give no
    // change at all; a step whose neighbour sample was lost repeats the last value)
    let after: Vec<f64> = used[(b + 200).min(used.len())..].iter().flatten().copied().collect();
    assert!(
        after.len() >= 1000,
        "only {} steps recorded after the restore: restored at about step {restored} of {} \
         (drop_link.sh took {drop_took:.1} s to drop, {restore_took:.1} s to restore)",
        after.len(),
        rows.len()
    );
    let moving = after.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(
        moving > after.len() / 4,
        "y_2 not live again: it moved in {moving} of {} steps after the restore at about step \
         {restored} (frozen {a}..{b})",
        after.len()
    );
    // the record names the drop: summary.json's intervals (what `mas report` shades) cover the
    // frozen span, on follower 3 only, and the report page shows them
    let s = read_json(&out.join("summary.json"));
    let iv = s["distributed"]["dropped_intervals"]
        .as_array()
        .expect("dropped_intervals");
    assert_eq!(iv.len(), 4, "{iv:?}");
    let dt = 1e-3;
    let mut covered = 0.0;
    for (j, f) in iv.iter().enumerate() {
        for i in f.as_array().unwrap() {
            assert_eq!(j, 2, "follower {} has a link down: {i}", j + 1);
            assert_eq!(i["label"], "link 2->3 down", "{i}");
            let (t0, t1) = (i["t0"].as_f64().unwrap(), i["t1"].as_f64().unwrap());
            covered += (t1.min((b + 1) as f64 * dt) - t0.max(a as f64 * dt)).max(0.0);
        }
    }
    let span = (b + 1 - a) as f64 * dt;
    assert!(
        covered >= 0.9 * span,
        "the intervals {iv:?} cover {covered:.3} s of the frozen {span:.3} s"
    );
    let o = std::process::Command::new(bin("mas"))
        .arg("report")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(page.contains("link 2->3 down"), "the report shades no drop");
}

#[test]
fn gains_and_the_disturbance_follow_ros2_param_set_live() {
    // README: `ros2 param set /follower_3 nu "'8/121'"` and `ros2 param set /plant disturbance
    // "[0.5, 0.5]"` while a lockstep run goes. nu first: the record equals the unchanged
    // in-process twin (`mas simulate` of the same scenario) up to the step it took effect,
    // where only follower 3's control law differs (its virtual control and u_3, no state yet).
    // Then the disturbance: every step of the record is one RK4 step of the plant from the
    // recorded state and controls, with amplitudes 0.25 up to the step it took effect and
    // 0.5 from there on, to the bit.
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let out = tmp.path().join("run");
    let mut run = launch_bg(&scenario("paper.toml"), &out, &["--set", "timing.t_end=8"], d);
    wait_for_step(&mut run, &out, 1500, Duration::from_secs(60));
    let step_now = || step_now(&out).expect("the plant wrote its step") as usize;
    let nu = params(
        d,
        &["--node", "/follower_3", "--set", "nu", "\"8/121\"", "--timeout", "20"],
    );
    assert_eq!(nu["results"][0]["successful"], true, "{nu}");
    assert_eq!(nu["value"]["value"], "8/121", "{nu}");
    let nu_at = step_now();
    let dist = params(
        d,
        &[
            "--node",
            "/plant",
            "--set",
            "disturbance",
            "[0.5, 0.5]",
            "--timeout",
            "20",
        ],
    );
    assert_eq!(dist["results"][0]["successful"], true, "{dist}");
    assert_eq!(dist["value"]["value"], serde_json::json!([0.5, 0.5]), "{dist}");
    let d_at = step_now();
    assert!(
        run.wait_timeout(Duration::from_secs(120)).success(),
        "the run failed; {}",
        launch_said(&out)
    );
    let log = |n: &str| std::fs::read_to_string(out.join(format!("logs/{n}.log"))).unwrap();
    assert!(log("follower_3").contains("gains changed"), "{}", log("follower_3"));
    // the bag holds both sets as /parameter_events, and every value of the run
    let bag = check_bag(&out, false);
    for reader in ["mcap", "rosbags"] {
        let line = format!("[{reader}] /parameter_events changed: /follower_3 nu=8/121; /plant disturbance=[0.5, 0.5]");
        assert!(bag.contains(&line), "no line\n{line}\nin\n{bag}");
    }
    let sim = tmp.path().join("sim");
    simulate(&out.join("scenario.toml"), &sim);
    let (h, a) = read_csv(&out.join("trajectories.csv"));
    let (h2, b) = read_csv(&sim.join("trajectories.csv"));
    assert_eq!(h, h2);
    assert_eq!(a.len(), b.len(), "rows: run {} twin {}", a.len(), b.len());
    let differing = |k: usize| -> Vec<&str> {
        (0..h.len())
            .filter(|&c| a[k][c].to_bits() != b[k][c].to_bits())
            .map(|c| h[c].as_str())
            .collect()
    };
    let first = (0..a.len())
        .find(|&k| !differing(k).is_empty())
        .expect("the sets changed nothing");
    assert!(
        first >= 1500 && first <= nu_at + 50,
        "first difference at row {first} ({:?}), nu set at about step {nu_at}",
        differing(first)
    );
    let cols = differing(first);
    assert!(
        cols.iter()
            .all(|c| !c.starts_with('x') && (c.ends_with("3_1") || c.ends_with("3_2") || *c == "u3")),
        "row {first}: only follower 3's law may differ, not {cols:?}"
    );
    assert!(cols.contains(&"u3"), "row {first}: u3 did not change with nu: {cols:?}");
    check_disturbance_switch(&out, &h, &a, 1500, nu_at, d_at);
}

/// Replays the plant on the record from row `from`: x(k+1) is one RK4 step from x(k) with the
/// recorded u(k), under disturbance amplitudes 0.25 before the switch and 0.5 from it on; the
/// switch lies after `begun` (the set was started then) and at most 50 steps after `d_at` (the
/// step seen once it had returned).
fn check_disturbance_switch(
    out: &std::path::Path,
    h: &[String],
    a: &[Vec<f64>],
    from: usize,
    begun: usize,
    d_at: usize,
) {
    let old = agents::scenario::Scenario::load(Some(&out.join("scenario.toml")), &[]).unwrap();
    let mut new = old.clone();
    new.plant.set_disturbance_amplitudes(&[0.5, 0.5]);
    let xc: Vec<usize> = (1..=4)
        .flat_map(|j| (1..=2).map(move |i| (j, i)))
        .map(|(j, i)| col(h, &format!("x{j}_{i}")))
        .collect();
    let uc: Vec<usize> = (1..=4).map(|j| col(h, &format!("u{j}"))).collect();
    let step = |sc: &agents::scenario::Scenario, k: usize| {
        let mut x: Vec<f64> = xc.iter().map(|&c| a[k][c]).collect();
        let u: Vec<f64> = uc.iter().map(|&c| a[k][c]).collect();
        sc.plant.rk4_step_all(old.timing.t(k as u64), old.timing.dt, &mut x, &u);
        xc.iter().zip(&x).all(|(&c, v)| v.to_bits() == a[k + 1][c].to_bits())
    };
    let (mut before, mut after, mut switch) = (0, 0, None);
    for k in from..a.len() - 1 {
        match (switch, step(&old, k), step(&new, k)) {
            (None, true, _) => before += 1,
            (None, false, true) => {
                switch = Some(k);
                after += 1
            }
            (Some(_), _, true) => after += 1,
            (s, o, n) => panic!(
                "row {}: not one RK4 step of the plant from row {k} (amplitudes 0.25: {o}, 0.5: \
                 {n}; switched at {s:?})",
                k + 1
            ),
        }
    }
    let s = switch.expect("the disturbance never changed");
    assert!(
        s + 50 >= begun && s <= d_at + 50,
        "switched at step {s}, set between steps {begun} and {d_at}"
    );
    assert!(
        before >= 100 && after >= 1000,
        "{before} steps replayed before the switch, {after} after"
    );
}
