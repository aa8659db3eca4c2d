//! The soak: `launch_scripts/soak.sh`, ONE lockstep run of the paper's example (launch.sh
//! --restart) with a fault of every kind injected in turn, each once the previous one has
//! recovered: kill -9 of the recorder, the leader, a follower and the plant, a follower
//! SIGSTOPped for 5 s, a link dropped through the follower parameter `dropped_links` and
//! restored. The run must complete with every row recorded and every follower back in the band.
//! soak.sh runs in its own process group (with launch.sh and every node), killed at the end.
//! The test reads the report soak.sh has `mas soak-report` write, DIR/soak.json (soak.md is for
//! humans). Binaries: $MAS_BIN if set, else target/release (as for launch.sh).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use systest::*;

const BASE: u32 = 170;
/// 24 s of simulated time (faults go in one after another and one drop_link.sh call can take
/// 15 s: in 12 s some found no room) take ~80 s of wall time, the faults ~60 s more.
const LIMIT: Duration = Duration::from_secs(480);

/// The soak's output directory, kept (and named on stderr) when the test panics, so that
/// `soak.log`, `launch.log` and the node logs of a failed run can be read afterwards.
struct KeepOnPanic(Option<tempfile::TempDir>);

impl Drop for KeepOnPanic {
    fn drop(&mut self) {
        if let Some(dir) = self.0.take() {
            if std::thread::panicking() {
                eprintln!("soak output kept in {}", dir.keep().display());
            }
        }
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

#[test]
fn a_soak_with_every_fault_kind_completes_with_every_row_and_back_in_the_band() {
    if std::env::var_os("MAS_BIN").is_none() {
        bin("mas");
    }
    ros2_env(); // drop_link.sh sets the parameter with rclpy
    let tmp = KeepOnPanic(Some(systest::tempdir()));
    let dir = tmp.0.as_ref().unwrap().path().to_path_buf();
    let out = dir.join("soak");
    let (so, se) = (dir.join("soak.stdout"), dir.join("soak.stderr"));
    let mut cmd = Command::new("bash");
    cmd.arg(root().join("launch_scripts/soak.sh"))
        .args(["--t-end", "24", "--seed", "3", "--out"])
        .arg(&out)
        .current_dir(root())
        .stdout(Stdio::from(std::fs::File::create(&so).unwrap()))
        .stderr(Stdio::from(std::fs::File::create(&se).unwrap()));
    let started = Instant::now();
    let mut soak = Group::spawn("soak.sh", cmd, domain(BASE));
    let Some(status) = soak.ended_within(LIMIT) else {
        soak.kill();
        panic!(
            "soak.sh did not finish within {LIMIT:?}; its progress:\n{}\nlaunch.sh:\n{}\n\
             --- soak.log (kill_agent.sh, drop_link.sh) ---\n{}",
            read(&se),
            read(&out.join("launch.log")),
            read(&out.join("soak.log"))
        );
    };
    let took = started.elapsed();
    eprintln!("soak.sh: {status} after {took:.1?}");
    let report_text = read(&out.join("soak.json"));
    let context = format!(
        "soak.sh {status} after {took:.1?}\n--- soak.md ---\n{}\n--- progress (stderr) ---\n{}\n\
         --- soak.log (kill_agent.sh, drop_link.sh) ---\n{}",
        read(&out.join("soak.md")),
        read(&se),
        read(&out.join("soak.log"))
    );
    assert!(status.success(), "{context}");
    let report: serde_json::Value =
        serde_json::from_str(&report_text).unwrap_or_else(|e| panic!("soak.json: {e}\n{context}"));
    // the exit check: soak.sh's kills ("kill_agent.sh: killed NAME (pid P) ..." in soak.log)
    // are the only exits injected
    for name in read(&out.join("soak.log"))
        .lines()
        .filter_map(|l| l.strip_prefix("kill_agent.sh: killed "))
        .filter_map(|l| l.split_whitespace().next())
    {
        expect_exit(&out, name, 128 + libc::SIGKILL);
    }
    assert_exits_injected(&out);

    // every fault kind was injected and recovered, one fault of each
    let faults = report["faults"]
        .as_array()
        .unwrap_or_else(|| panic!("no faults\n{context}"));
    assert!(
        faults.len() >= 6,
        "{} faults injected, 6 expected\n{context}",
        faults.len()
    );
    for (kind, target) in [
        ("kill", "recorder"),
        ("kill", "leader"),
        ("kill", "follower_"),
        ("kill", "plant"),
        ("stop", "follower_"),
        ("drop", ""),
    ] {
        let of_kind: Vec<&serde_json::Value> = faults
            .iter()
            .filter(|f| f["kind"] == kind && f["target"].as_str().is_some_and(|t| t.starts_with(target)))
            .collect();
        assert_eq!(of_kind.len(), 1, "faults '{kind} {target}': {of_kind:?}\n{context}");
        let f = of_kind[0];
        assert_eq!(
            f["status"], "ok",
            "fault '{kind} {target}' did not recover: {f}\n{context}"
        );
        let (at, rec) = (f["at"].as_u64(), f["recovered"].as_u64());
        assert!(
            at.zip(rec).is_some_and(|(a, r)| a < r),
            "fault '{kind} {target}': at {at:?}, recovered {rec:?}\n{context}"
        );
    }

    // every row recorded, every missing cell within a fault
    let rows = &report["rows"];
    assert_eq!(
        (rows["recorded"].as_u64(), rows["expected"].as_u64()),
        (Some(24001), Some(24001)),
        "rows recorded vs expected: {rows}\n{context}"
    );
    for m in report["missing"].as_array().into_iter().flatten() {
        for r in m["ranges"].as_array().into_iter().flatten() {
            assert!(
                r["faults"].as_array().is_some_and(|f| !f.is_empty()),
                "missing cells of {} at {r} outside every fault\n{context}",
                m["topic"]
            );
        }
    }

    // every follower back in the band over the last 10 % of the run
    let band = report["band"]
        .as_array()
        .unwrap_or_else(|| panic!("no band\n{context}"));
    assert_eq!(band.len(), 4, "band rows\n{context}");
    let nu = report["nu"].as_f64().unwrap();
    for (j, b) in band.iter().enumerate() {
        assert_eq!(b["follower"], j + 1, "{b}");
        assert_eq!(
            b["in_band"],
            true,
            "follower {} not back in the band: {b}\n{context}",
            j + 1
        );
        assert_eq!(b["empty_cells_last_10pct"], 0, "{b}\n{context}");
        assert!(
            b["max_abs_z1_last_10pct"].as_f64().is_some_and(|z| z <= nu),
            "{b}\n{context}"
        );
    }
    assert_eq!(report["pass"], true, "{context}");
    assert_eq!(report["fail"], serde_json::json!([]), "{context}");
}
