//! The soak's report on small synthetic runs: its numbers and its pass/fail reasons.

use crate::report::files::Table;
use crate::report::soak::*;
use std::path::Path;

const TSV_HEADER: &str = "n\tkind\ttarget\tscheduled\tat\tended\tlasted_s\trecovered\ttook_s\tstatus\n";

/// Six faults, each kind once, all ok: fault n at steps [25 n, 25 n + 5], recovered at 25 n + 8.
fn faults_tsv() -> String {
    let kinds = [
        ("drop", "2->1"),
        ("kill", "recorder"),
        ("kill", "leader"),
        ("kill", "follower_3"),
        ("kill", "plant"),
        ("stop", "follower_2"),
    ];
    let mut s = TSV_HEADER.to_string();
    for (i, (k, t)) in kinds.iter().enumerate() {
        let n = i as u64 + 1;
        s += &format!(
            "{n}\t{k}\t{t}\t{}\t{}\t{}\t1.50\t{}\t2.25\tok\n",
            25 * n,
            25 * n,
            25 * n + 5,
            25 * n + 8
        );
    }
    s
}

/// 200 steps, 2 followers: z1 = 0.5 until step 150, then 0.05 (follower 2: -0.08).
fn input(faults: &str, missing: serde_json::Value) -> SoakInput {
    let rows = (0..=200)
        .map(|k| {
            let z = if k < 150 { 0.5 } else { 0.05 };
            vec![k as f64 * 0.01, z, -1.6 * z]
        })
        .collect();
    SoakInput {
        out: "/runs/soak".into(),
        steps: 200,
        followers: 2,
        t_end: 2.0,
        nu: 0.1,
        faults: parse_faults(Path::new("faults.tsv"), faults).unwrap(),
        summary: Some(serde_json::json!({
            "nu": "1/10",
            "distributed": {
                "missing": missing,
                "missing_samples": 3,
                "plant_resumes": 1,
                "nodes": {"plant": [{"outages": []}, {"resumed_from_step": 50, "outages": [
                    {"follower": 3, "from_step": 100, "back_at_step": 104, "seconds": 1.25}]}]}
            }
        })),
        events: "10:00:00.000 step=0 start plant pid=1\n\
                 10:00:01.000 step=50 exit plant pid=1 rc=137\n\
                 10:00:02.500 step=50 start plant pid=2\n\
                 10:00:03.000 step=60 exit leader pid=3 rc=137\n\
                 10:00:04.000 step=100 exit recorder pid=4 rc=0\n"
            .into(),
        trajectories: Table {
            header: vec!["t".into(), "z1_1".into(), "z2_1".into()],
            rows,
        },
        logs: vec![("plant.log".into(), "ok\nerror: no leader\n".into())],
        ..SoakInput::default()
    }
}

#[test]
fn a_soak_with_every_kind_recovered_and_every_cell_explained_passes_with_its_numbers() {
    let missing = serde_json::json!([{"topic": "/mas/state", "agent": 3, "count": 3, "steps": [[101, 103]]}]);
    let r = soak_report(&input(&faults_tsv(), missing));
    assert!(r.pass, "{:?}", r.fail);
    assert!(r.faults.len() >= 6, "{:?}", r.faults);
    assert!(r.kinds_recovered.iter().all(|(_, ok)| *ok), "{:?}", r.kinds_recovered);
    assert_eq!(r.kinds_recovered.len(), KINDS.len());
    assert_eq!(
        (r.faults[0].at, r.faults[0].recovered, r.faults[0].took_s),
        (Some(25), Some(33), Some(2.25))
    );
    assert_eq!(r.nu, 0.1);
    assert_eq!((r.last_recovery_step, r.tail_from_step), (158, 180));
    assert_eq!((r.rows.recorded, r.rows.expected, r.rows.complete), (201, 201, 201));
    // the missing cells 101-103 fall in fault 4 (steps 100..108), not in 5 (from 125, less 20)
    assert_eq!(r.missing[0].ranges[0].faults, vec![4]);
    assert_eq!(r.follower_outages[0].faults, vec![4]);
    assert_eq!(r.band.len(), 2);
    assert_eq!(r.band[0].max_abs_z1_after_last_recovery, Some(0.05));
    assert!((r.band[1].max_abs_z1_last_10pct.unwrap() - 0.08).abs() < 1e-12);
    assert!(r.band.iter().all(|b| b.in_band && b.empty_cells_last_10pct == 0));
    assert!((r.max_abs_z1_after_last_recovery - 0.08).abs() < 1e-12);
    // plant down 1.5 s from step 50; the leader not restarted; the recorder's rc 0 no outage
    assert_eq!(r.node_outages.len(), 2, "{:?}", r.node_outages);
    assert_eq!(
        (r.node_outages[0].node.as_str(), r.node_outages[0].down_s),
        ("plant", Some(1.5))
    );
    assert_eq!(
        (r.node_outages[1].node.as_str(), r.node_outages[1].down_s),
        ("leader", None)
    );
    assert_eq!(r.plant["resumed_from_step"], 50);
    assert_eq!(r.node_error_count, 1);
    let md = crate::report::soak_md::render(&r);
    assert!(
        md.contains("| 4 | kill | follower_3 | 100 | 100 | 105 | 1.50 | 108 | 2.25 | ok |"),
        "{md}"
    );
    assert!(
        md.contains("| /mas/state | 3 | 3 | 101-103 | #4 kill follower_3 |"),
        "{md}"
    );
    assert!(md.ends_with("## Verdict\n\nPASS\n"), "{md}");
}

#[test]
fn a_missing_cell_of_no_fault_a_missing_kind_a_short_record_and_a_follower_out_of_band_fail() {
    // cells missing at 170-172, after every fault (the last recovered at 158)
    let missing = serde_json::json!([{"topic": "/mas/control", "agent": 1, "count": 3, "steps": [[170, 172]]}]);
    let tsv: String = faults_tsv()
        .lines()
        .filter(|l| !l.contains("\tstop\t"))
        .map(|l| format!("{l}\n"))
        .collect();
    let mut i = input(&tsv, missing);
    i.trajectories.rows.truncate(195);
    i.trajectories.rows[193][2] = 0.2;
    i.launch_rc = 1;
    let r = soak_report(&i);
    assert!(!r.pass);
    assert!(r.missing[0].ranges[0].faults.is_empty());
    assert_eq!(
        r.fail,
        [
            "launch.sh exit status 1 (see /runs/soak/launch.log)",
            "fault 'stop follower' was not injected and recovered",
            "195 rows recorded, 201 expected",
            "missing cells of /mas/control outside every fault",
            "follower 2 not in the band over steps 180..200 (max abs(z1) 0.20000, 0 empty)",
        ]
    );
    let md = crate::report::soak_md::render(&r);
    assert!(
        md.contains("| /mas/control | 1 | 3 | 170-172 | none (unexplained) |"),
        "{md}"
    );
    assert!(md.contains("\nFAIL: launch.sh exit status 1"), "{md}");
}

#[test]
fn bad_input_names_the_file_and_the_field() {
    let bad = format!("{TSV_HEADER}1\tkill\tplant\t10\tten\t\t\t\t\tok\n");
    let e = parse_faults(Path::new("/r/faults.tsv"), &bad).unwrap_err();
    assert_eq!(
        e.to_string(),
        "/r/faults.tsv: line 2, column \"at\": expected a number, got 'ten'"
    );
    let dir = tempfile::tempdir().unwrap();
    let e = SoakInput::read(&dir.path().join("none"), Path::new("f.tsv")).unwrap_err();
    assert!(
        e.to_string().ends_with("none: run directory: is not a directory"),
        "{e}"
    );
    let e = SoakInput::read(dir.path(), &dir.path().join("faults.tsv")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("cannot read {}", dir.path().join("faults.tsv").display())),
        "{e}"
    );
    std::fs::write(dir.path().join("faults.tsv"), TSV_HEADER).unwrap();
    std::fs::write(dir.path().join("summary.json"), "{\"nu\": ").unwrap();
    let e = SoakInput::read(dir.path(), &dir.path().join("faults.tsv")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("{}: EOF", dir.path().join("summary.json").display())),
        "{e}"
    );
}
