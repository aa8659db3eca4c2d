//! The fault tests' run and what they read of it: the paper's example under launch.sh, its
//! in-process twin, the outages in summary.json, and assertions on the record.

use serde_json::Value;
use std::path::Path;
use std::time::Duration;
use systest::*;

/// The faults tests' first ROS_DOMAIN_ID.
pub const BASE: u32 = 140;
/// Longest a step or a run is waited for.
pub const LIMIT: Duration = Duration::from_secs(150);

/// summary.json, the recorded rows, the in-process twin's rows, the header.
pub type Finished = (Value, Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<String>);

/// The paper's example for 6 s, its in-process twin and the launch (in the background).
pub struct Run {
    pub tmp: tempfile::TempDir,
    pub launch: Group,
    pub rows: usize,
}

impl Run {
    pub fn start(args: &[&str]) -> Run {
        Run::start_for(6, args)
    }
    pub fn start_for(t_end: u32, args: &[&str]) -> Run {
        Run::start_on("paper.toml", t_end, args)
    }
    /// launch_scripts/scenarios/`name` for `t_end` s.
    pub fn start_on(name: &str, t_end: u32, args: &[&str]) -> Run {
        let tmp = systest::tempdir();
        let t = format!("timing.t_end={t_end}");
        let mut all = vec!["--set", t.as_str()];
        all.extend_from_slice(args);
        let launch = launch_bg(&scenario(name), &tmp.path().join("dist"), &all, domain(BASE));
        Run {
            tmp,
            launch,
            rows: t_end as usize * 1000 + 1,
        }
    }
    /// Kills `name` (kill -9) once the plant is at step 2500, keeps it down until step 3500,
    /// lets `launch.sh --restart` bring it back, and waits for the end. Returns the step seen
    /// just before the kill.
    pub fn crash_and_restart(&mut self, name: &str) -> (u64, Finished) {
        let out = self.out();
        let killed = wait_for_step(&mut self.launch, &out, 2500, LIMIT);
        kill_agent(&out, name, Some("--hold"));
        wait_for_step(&mut self.launch, &out, 3500, LIMIT);
        kill_agent(&out, name, Some("--release"));
        (killed, self.finish())
    }

    pub fn out(&self) -> std::path::PathBuf {
        self.tmp.path().join("dist")
    }
    pub fn finish(&mut self) -> Finished {
        let st = self.launch.wait_timeout(LIMIT);
        let out = self.out();
        let s = std::fs::read_to_string(out.join("summary.json")).unwrap_or_else(|_| {
            panic!(
                "no summary.json (launch.sh {st}):\n{}\n{}",
                std::fs::read_to_string(out.with_extension("stdout")).unwrap_or_default(),
                std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default()
            )
        });
        assert!(
            st.success(),
            "launch.sh {st}:\n{}",
            std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default()
        );
        let sim = self.tmp.path().join("sim");
        simulate(&out.join("scenario.toml"), &sim);
        let (h, rows) = read_csv(&out.join("trajectories.csv"));
        let (_, twin) = read_csv(&sim.join("trajectories.csv"));
        assert_eq!(rows.len(), self.rows, "every step has a row, missing cells empty");
        (serde_json::from_str(&s).unwrap(), rows, twin, h)
    }
}

/// The missing step ranges of `topic` in the record (inclusive).
pub fn missing_ranges(s: &Value, topic: &str) -> Vec<(u64, u64)> {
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
pub fn outage(s: &Value, topic: &str, catch_up: u64) -> (u64, u64) {
    let r = missing_ranges(s, topic);
    let (a, b) = r[0];
    let end = r.last().unwrap().1;
    assert!(
        end <= b + catch_up,
        "{topic}: gaps long after the outage {a}-{b}: {r:?}"
    );
    (a, b)
}

/// The outage of `topic` after a [`Run::crash_and_restart`] of `name` at `killed`: the only
/// topic with missing samples, starting after the kill and no later than the plant's step
/// when launch.sh saw the exit (its progress, written every 10 steps, plus `lead`: how far
/// ahead of the plant `name` publishes), and ending at the release at step 3500 or after it.
pub fn crash_outage(
    s: &Value,
    topic: &str,
    catch_up: u64,
    killed: u64,
    (out, name, lead): (&Path, &str, u64),
) -> (u64, u64) {
    let (a, b) = outage(s, topic, catch_up);
    assert_eq!(
        s["distributed"]["missing"].as_array().unwrap().len(),
        1,
        "{}",
        s["distributed"]
    );
    let at_exit = step_at_exit(out, name);
    assert!(
        a >= killed && a <= at_exit + 10 + lead,
        "{topic}: outage from {a}, but the test saw step {killed} before the kill and the plant \
         was at {at_exit} when {name} had exited"
    );
    // how soon after the release it rejoins is wall-clock (the restart, discovery): not
    // asserted here, bench.sh's --restart row measures it; restarted at the release, it
    // answers the plant's step of then (3500) or a later one
    assert!(
        b + 1 >= 3500,
        "{topic}: outage ends before the release at 3500: {a}..={b}"
    );
    (a, b)
}

/// Columns of `name` prefix (e.g. "f3_") in the header.
pub fn cols(h: &[String], prefix: &str) -> Vec<usize> {
    h.iter()
        .enumerate()
        .filter(|(_, c)| c.starts_with(prefix))
        .map(|(i, _)| i)
        .collect()
}

/// Every follower's z_{j,1} inside [-nu, nu] on rows `from..` (nu of the paper's example).
pub fn assert_in_band(rows: &[Vec<f64>], h: &[String], from: usize, why: &str) {
    let nu = 16.0 / 121.0;
    assert!(rows.len() > from + 100, "{why}: the window {from}.. has too few rows");
    for j in 1..=4 {
        let z = col(h, &format!("z{j}_1"));
        for (k, row) in rows.iter().enumerate().skip(from) {
            assert!(
                row[z].abs() <= nu,
                "{why}: z{j}_1 = {} at step {k}, outside the band",
                row[z]
            );
        }
    }
}

/// Follower `j`'s controller at step `k` of the record started afresh, as at t = 0 (README
/// "Faults": a follower that joins a run that went on without it): its estimates chi_hat_j are
/// their initial values (row 0's) and its command filter starts at the virtual control,
/// zeta_{j,1} = alpha_{j,1}. Checked to hold at step 0 and not at step `k - 1`.
pub fn assert_reinitialised(rows: &[Vec<f64>], h: &[String], j: usize, k: usize) {
    let (zeta, alpha) = (col(h, &format!("zeta{j}_1")), col(h, &format!("alpha{j}_1")));
    let chi = cols(h, &format!("chi_hat{j}_"));
    assert!(!chi.is_empty(), "no chi_hat{j} columns in {h:?}");
    let fresh = |r: &[f64]| {
        r[zeta].to_bits() == r[alpha].to_bits() && chi.iter().all(|&c| r[c].to_bits() == rows[0][c].to_bits())
    };
    assert!(fresh(&rows[0]), "step 0 is not a fresh start: {:?}", &rows[0]);
    let show = |r: &[f64]| {
        let c: Vec<f64> = chi.iter().map(|&c| r[c]).collect();
        format!("zeta = {}, alpha = {}, chi_hat = {c:?}", r[zeta], r[alpha])
    };
    assert!(
        fresh(&rows[k]),
        "follower {j} at step {k} is not re-initialised: {} (step 0: {})",
        show(&rows[k]),
        show(&rows[0])
    );
    assert!(
        !fresh(&rows[k - 1]),
        "follower {j} at step {}: {}",
        k - 1,
        show(&rows[k - 1])
    );
}

pub fn assert_rows_equal(rows: &[Vec<f64>], twin: &[Vec<f64>], upto: usize, h: &[String]) {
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

/// The plant's report (its last incarnation) in summary.json.
pub fn plant_report(s: &Value) -> Value {
    s["distributed"]["nodes"]["plant"]
        .as_array()
        .and_then(|v| v.last().cloned())
        .unwrap_or_else(|| panic!("no plant report: {}", s["distributed"]))
}
