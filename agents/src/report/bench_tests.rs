//! bench.sh's table on small synthetic run files.

use crate::report::bench::*;

#[test]
fn the_pingpong_numbers_and_a_missing_run_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let i = BenchInput {
        dir: d,
        sim_ns: 1_000_000_000,
        t_end: 1.0,
        ncpu: 2,
    };
    let e = bench_rows(&i).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("cannot read {}", d.join("pingpong.txt").display())),
        "{e}"
    );
    std::fs::write(d.join("pingpong.txt"), "RTT median 137.4 us, p99 201.3 us\n").unwrap();
    let e = bench_rows(&i).unwrap_err().to_string();
    assert_eq!(
        e,
        format!("{}: CPU us per round trip: not found", d.join("pingpong.txt").display())
    );
    std::fs::write(
        d.join("pingpong.txt"),
        "RTT median 137.4 us, p99 201.3 us\nCPU us per round trip (one side): 76.3\n",
    )
    .unwrap();
    // the paper run's plant: 301 steps 1 ms apart, so 1000 st/s from step 100 on
    std::fs::create_dir_all(d.join("lockstep/stats")).unwrap();
    let csv: String = std::iter::once("step,meas_pub_ns\n".to_string())
        .chain((0..=300u64).map(|k| format!("{k},{}\n", 1_700_000_000_000_000_000 + k * 1_000_000)))
        .collect();
    std::fs::write(d.join("lockstep/stats/plant.csv"), &csv).unwrap();
    // the next file the table needs: follower_1 of the same run
    let e = bench_rows(&i).unwrap_err().to_string();
    assert!(
        e.contains("lockstep/stats/nopin") || e.contains("nopin/stats/plant.csv"),
        "{e}"
    );
    std::fs::write(d.join("lockstep/stats/plant.csv"), "step,meas_pub_ns\n0,x\n").unwrap();
    let e = bench_rows(&i).unwrap_err().to_string();
    assert!(
        e.ends_with("plant.csv: line 2, column \"meas_pub_ns\": expected an integer, got 'x'"),
        "{e}"
    );
}

#[test]
fn the_markdown_rows_show_value_unit_and_ratio() {
    let row = |measure: &str, value, unit: &str, decimals, ratio: &str| BenchRow {
        measure: measure.into(),
        value,
        unit: unit.into(),
        decimals,
        ratio: ratio.into(),
    };
    let md = bench_markdown(&[
        row("ping-pong round trip", Some(137.44), "us", 1, "1 (yardstick)"),
        row("  lockstep", Some(1249.6), "st/s", 0, "step = 5.8 x RTT"),
        row("mas dst, 16 followers", None, "", 0, ""),
        row(
            "lockstep, 32 followers on four netns hosts",
            None,
            "not run",
            0,
            "needs root",
        ),
    ]);
    assert_eq!(
        md,
        "| measure | value | ratio |\n| --- | --- | --- |\n\
         | ping-pong round trip | 137.4 us | 1 (yardstick) |\n\
         | lockstep | 1250 st/s | step = 5.8 x RTT |\n\
         | mas dst, 16 followers | failed |  |\n\
         | lockstep, 32 followers on four netns hosts | not run | needs root |\n"
    );
}

#[test]
fn cpu_per_sample_divides_the_step_by_the_scenarios_writes_and_deliveries() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = super::Bench {
        d: dir.path(),
        rows: Vec::new(),
        ncpu: 2,
    };
    super::per_sample_row(&mut b, "lockstep", 1456.0, 76.3);
    assert_eq!(b.rows[0].value, None);
    assert_eq!(b.rows[0].ratio, "lockstep/scenario.toml unreadable");
    std::fs::create_dir_all(dir.path().join("lockstep")).unwrap();
    std::fs::write(dir.path().join("lockstep/scenario.toml"), crate::scenario::PAPER_TOML).unwrap();
    super::per_sample_row(&mut b, "lockstep", 1456.0, 76.3);
    // the paper: 17.1 written and 29.6 delivered a step (report::samples)
    let r = &b.rows[1];
    assert!((r.value.unwrap() - 1456.0 / 17.1).abs() < 1e-9, "{r:?}");
    assert_eq!(
        r.ratio,
        "49.2 us per delivered (17.1 written, 29.6 delivered a step); per write or take 0.82 x a ping-pong side's"
    );
}

#[test]
fn the_dst_summary_line_gives_schedules_failures_and_rate() {
    // as `mas dst` prints it (2026-12-24): the rate is followed by what was held and lost
    let l = "dst: 200 schedules (0 failed) of 4 followers x 101 steps, 514677 events, in 0.49 s: \
             404 schedules/s; 200 held against mas simulate in full, 20200 rows to the bit";
    assert_eq!(super::dst_line(l), Some((200, 0, 404.0)));
    assert_eq!(
        super::dst_line("dst: 3 schedules (1 failed) in 1 s: 3 schedules/s"),
        Some((3, 1, 3.0))
    );
    assert_eq!(super::dst_line("dst: 3 schedules (1 failed) in 1 s"), None);
    assert_eq!(super::dst_line("mas dst: no scenario"), None);
}
