//! The soak: `launch_scripts/soak.sh`, ONE lockstep run of the paper's example (launch.sh
//! --restart) with a fault of every kind injected in turn, each once the previous one has
//! recovered: kill -9 of the recorder, the leader, a follower and the plant, a follower
//! SIGSTOPped for 5 s, a link dropped through the follower parameter `dropped_links` and
//! restored. The run must complete with every row recorded and every follower back in the band.
//! soak.sh runs in its own process group (with launch.sh and every node), killed at the end.
//! Binaries: $MAS_BIN if set, else target/release (as for launch.sh).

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

/// The lines of the section `## title` of the table.
fn section<'a>(table: &'a str, title: &str) -> Vec<&'a str> {
    table
        .lines()
        .skip_while(|l| l.trim() != format!("## {title}"))
        .skip(1)
        .take_while(|l| !l.starts_with("## "))
        .collect()
}

#[test]
fn a_soak_with_every_fault_kind_completes_with_every_row_and_back_in_the_band() {
    if std::env::var_os("MAS_BIN").is_none() {
        bin("mas");
    }
    ros2_env(); // drop_link.sh sets the parameter with rclpy
    let tmp = KeepOnPanic(Some(tempfile::tempdir().unwrap()));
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
    let status = loop {
        if let Some(s) = soak.child.try_wait().expect("try_wait") {
            break s;
        }
        if started.elapsed() > LIMIT {
            soak.kill();
            panic!(
                "soak.sh did not finish within {LIMIT:?}; its progress:\n{}\nlaunch.sh:\n{}\n\
                 --- soak.log (kill_agent.sh, drop_link.sh) ---\n{}",
                read(&se),
                read(&out.join("launch.log")),
                read(&out.join("soak.log"))
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let took = started.elapsed();
    eprintln!("soak.sh: {status} after {took:.1?}");
    let table = read(&out.join("soak.md"));
    let context = format!(
        "soak.sh {status} after {took:.1?}\n--- soak.md ---\n{table}\n--- progress (stderr) ---\n{}\n\
         --- soak.log (kill_agent.sh, drop_link.sh) ---\n{}",
        read(&se),
        read(&out.join("soak.log"))
    );
    assert!(status.success(), "{context}");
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

    // every fault kind was injected and recovered
    let faults = section(&table, "Faults injected");
    for kind in [
        "| kill | recorder |",
        "| kill | leader |",
        "| kill | follower_",
        "| kill | plant |",
        "| stop | follower_",
        "| drop | ",
    ] {
        let row = faults
            .iter()
            .find(|l| l.contains(kind))
            .unwrap_or_else(|| panic!("no fault '{kind}' in the table\n{context}"));
        assert!(
            row.trim_end().ends_with("| ok |"),
            "fault '{kind}' did not recover: {row}\n{context}"
        );
    }

    // every row recorded: "rows recorded: A of B expected (steps + 1)"
    let rows = table
        .lines()
        .find_map(|l| l.strip_prefix("rows recorded: "))
        .unwrap_or_else(|| panic!("no 'rows recorded' line\n{context}"));
    let n: Vec<u64> = rows.split_whitespace().take(3).filter_map(|w| w.parse().ok()).collect();
    assert_eq!(n, [24001, 24001], "rows recorded vs expected: {rows}\n{context}");

    // every follower back in the band over the last 10 % of the run
    let band = section(&table, "Back in the band");
    for j in 1..=4 {
        let row = band
            .iter()
            .find(|l| l.starts_with(&format!("| {j} |")))
            .unwrap_or_else(|| panic!("no band row for follower {j}\n{context}"));
        assert!(
            row.trim_end().ends_with("| yes |"),
            "follower {j} not back in the band: {row}\n{context}"
        );
    }
    assert!(table.contains("\nPASS"), "{context}");
}
