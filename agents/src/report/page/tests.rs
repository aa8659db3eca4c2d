use super::extract::{counts, events, figures, outages, plant_outages, scheduled_drops, settling, timeline};
use super::html::{escape, script_json, settling_table};
use super::*;
use crate::report::dropped_intervals;
use serde_json::json;

/// The paper's scenario, 10 ms (steps 0..=10), with `faults` (a TOML array) if given.
fn sc(faults: &str) -> Scenario {
    let mut sets = vec!["timing.t_end=0.01".to_string()];
    if !faults.is_empty() {
        sets.push(format!("faults={faults}"));
    }
    Scenario::load(None, &sets).unwrap()
}

/// A trajectories.csv of the scenario's layout: row k holds k + column / 100 in every column but t.
fn table(sc: &Scenario, rows: usize) -> Table {
    let names = crate::record::RowLayout::new(sc.followers(), sc.n).names();
    let rows = (0..rows)
        .map(|k| {
            (0..names.len())
                .map(|c| {
                    if c == 0 {
                        k as f64 * sc.dt
                    } else {
                        k as f64 + c as f64 / 100.0
                    }
                })
                .collect()
        })
        .collect();
    Table { header: names, rows }
}

#[test]
fn a_scheduled_drop_is_one_interval_of_its_link_and_a_loss_only_its_lost_steps() {
    let s = sc(r#"[{link="2->3",from=0.003,until=0.006},{link="0->2",loss=0.5,seed=7}]"#);
    let drops = scheduled_drops(&s);
    // follower 3 (index 2) loses source 2 on steps 3, 4, 5 (t in [0.003, 0.006))
    let f3: Vec<u64> = drops.iter().filter(|d| d.1 == 2).map(|d| d.0).collect();
    assert_eq!(f3, vec![3, 4, 5], "{drops:?}");
    assert!(drops.iter().filter(|d| d.1 == 2).all(|d| d.2 == vec![2]));
    // the loss: some of the 11 steps of follower 2, each the leader's link, none of the others
    let lost: Vec<u64> = drops.iter().filter(|d| d.1 == 1).map(|d| d.0).collect();
    assert!(!lost.is_empty() && lost.len() < 11, "{lost:?}");
    for k in &lost {
        assert_eq!(
            s.faults.fate(0, 2, *k, *k as f64 * s.dt),
            crate::control::faults::Fate::Lost
        );
    }
    assert!(drops.iter().all(|d| d.1 == 1 || d.1 == 2), "{drops:?}");
    let iv = dropped_intervals(&drops, 4, s.dt);
    assert_eq!(iv[2].len(), 1);
    assert_eq!(iv[2][0].label, "link 2->3 down");
    assert_eq!((iv[2][0].t0, iv[2][0].t1), (3.0 * s.dt, 6.0 * s.dt));
    assert!(scheduled_drops(&sc("")).is_empty());
}

#[test]
fn the_figures_take_the_papers_columns_and_name_a_missing_one() {
    let s = sc("");
    let t = table(&s, 5);
    let shaded = vec![
        vec![],
        vec![],
        vec![crate::report::plot::Interval {
            t0: 0.001,
            t1: 0.003,
            label: "link 2->3 down".into(),
        }],
        vec![],
    ];
    let (figs, cols) = figures(&t, Path::new("r/trajectories.csv"), &s, &shaded).unwrap();
    let ids: Vec<&str> = figs.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(
        ids,
        ["z1", "z1_zoom", "outputs", "control", "chi_hat", "filter_1", "filter_2", "filter_3", "filter_4"]
    );
    let z1 = &figs[0];
    assert_eq!(
        z1.lines.iter().map(|l| l.column.as_str()).collect::<Vec<_>>(),
        ["z1_1", "z2_1", "z3_1", "z4_1"]
    );
    assert_eq!(
        z1.band,
        Some(Band {
            nu: 16.0 / 121.0,
            label: "16/121".into()
        })
    );
    // T = 2 s lies after this 4 ms table: no T line
    assert_eq!(z1.t_line, None);
    assert_eq!(z1.spans.len(), 1);
    assert_eq!(figs[2].lines[0].column, "y0");
    assert_eq!(figs[2].lines[1].column, "x1_1");
    assert_eq!(figs[4].lines.len(), 8, "chi_hat: 4 followers x n = 2");
    assert_eq!(figs[4].lines[1].dash, 1);
    // the filter panel of follower 3 has its own span; follower 1's none
    assert_eq!((figs[5].spans.len(), figs[7].spans.len()), (0, 1));
    assert_eq!(figs[7].lines[0].column, "alpha3_1");
    // the columns hold the table's values, each once
    let c = t.column("u2").unwrap();
    assert_eq!(cols["u2"], t.rows.iter().map(|r| r[c]).collect::<Vec<_>>());
    assert_eq!(cols["t"].len(), 5);
    assert!(!cols.contains_key("z1_2"), "only what is plotted");
    let mut bad = t.clone();
    bad.header[4] = "zz".into();
    let e = figures(&bad, Path::new("r/trajectories.csv"), &s, &shaded).unwrap_err();
    assert_eq!(
        e.to_string(),
        "r/trajectories.csv: line 1, column \"z1_1\": missing: the scenario has 4 followers of order 2"
    );
}

#[test]
fn the_settling_table_reads_each_follower_and_names_a_bad_field() {
    let p = Path::new("r/summary.json");
    let s = json!({"T": 2.0, "followers": [
        {"agent": 1, "settling_time_s": 0.16, "settled_within_T": true, "max_abs_z1_after_T": 0.01, "max_abs_u": 9.5},
        {"agent": 2, "settling_time_s": null, "settled_within_T": false, "max_abs_z1_after_T": 0.2, "max_abs_u": 1.0}
    ]});
    let rows = settling(&s, p).unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(
        rows[1],
        SettlingRow {
            agent: 2,
            settling_time_s: None,
            t_pred: Some(2.0),
            settled_within_t: false,
            max_abs_z1_after_t: Some(0.2),
            max_abs_u: Some(1.0),
        }
    );
    let html = settling_table(&rows, 16.0 / 121.0, "16/121");
    assert!(html.contains("<tr><td>1</td><td class=\"yes\">yes</td><td>0.160</td><td>2</td><td>0.010000</td><td class=\"yes\">yes</td><td>9.500</td></tr>"), "{html}");
    assert!(
        html.contains("<tr><td>2</td><td class=\"no\">no</td><td>never</td>"),
        "{html}"
    );
    let bad = json!({"followers": [{"settling_time_s": "soon", "settled_within_T": true}]});
    assert_eq!(
        settling(&bad, p).unwrap_err().to_string(),
        "r/summary.json: followers[0].settling_time_s: expected a number, got \"soon\""
    );
    assert_eq!(
        settling(&json!({}), p).unwrap_err().to_string(),
        "r/summary.json: followers: expected an array"
    );
}

#[test]
fn the_counts_flatten_the_distributed_block_but_the_missing_ranges_and_nodes() {
    let s = json!({"run": "distributed-lockstep", "steps_computed": 10001, "distributed": {
        "missing_samples": 12, "missing": [{"topic": "x"}], "nodes": {"plant": []},
        "rejected": {"stale": 2, "duplicate": 3}, "deadline_misses": [0, 4, 1, 0], "would_block": 7
    }});
    let c = counts(&s);
    let get = |k: &str| c.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str());
    assert_eq!(get("run"), Some("distributed-lockstep"));
    assert_eq!(get("steps_computed"), Some("10001"));
    assert_eq!(get("missing_samples"), Some("12"));
    assert_eq!(get("rejected (total)"), Some("5"));
    assert_eq!(get("rejected.stale"), Some("2"));
    assert_eq!(get("deadline_misses"), Some("0 / 4 / 1 / 0"));
    assert_eq!(get("would_block"), Some("7"));
    assert_eq!((get("missing"), get("nodes")), (None, None));
}

#[test]
fn missing_controller_states_are_outages_and_a_bad_range_is_named() {
    let s = sc("");
    let p = Path::new("r/summary.json");
    let sum = json!({"distributed": {"missing": [
        {"topic": "/follower_3/controller_state", "agent": 3, "count": 3, "steps": [[2, 4]]},
        {"topic": "/follower_3/measurement", "agent": 3, "count": 1, "steps": [[7, 7]]}
    ]}});
    let o = outages(&sum, &s, p).unwrap();
    assert_eq!(o.len(), 4);
    assert_eq!(o[2].len(), 1, "only the controller state's gap: {o:?}");
    assert_eq!(
        (o[2][0].t0, o[2][0].t1, o[2][0].label.as_str()),
        (0.002, 0.005, "no controller state")
    );
    let bad =
        json!({"distributed": {"missing": [{"topic": "/follower_1/controller_state", "agent": 1, "steps": [[4, 2]]}]}});
    assert_eq!(
        outages(&bad, &s, p).unwrap_err().to_string(),
        "r/summary.json: distributed.missing[0].steps: expected [[first step, last step], ...]"
    );
    assert!(outages(&json!({}), &s, p).unwrap().iter().all(Vec::is_empty));
}

#[test]
fn the_timeline_holds_faults_links_restarts_and_the_plants_outages() {
    let s = sc(r#"[{link="2->3",from=0.003,until=0.006}]"#);
    let links = dropped_intervals(&scheduled_drops(&s), 4, s.dt);
    let log = "10:00:00.000 step=- start recorder pid=1\n10:00:01.000 step=4 exit follower_2 pid=7 rc=137\n\
               10:00:02.500 step=6 start follower_2 pid=9\nnot an event\n";
    let ev = events(log);
    assert_eq!(ev.len(), 3);
    assert_eq!(ev[1], (Some(4), "exit follower_2 pid=7 rc=137".to_string()));
    let node = crate::report::soak::node_outages(log);
    assert_eq!(node.len(), 1);
    let reports = vec![(
        "plant".to_string(),
        vec![json!({"outages": [{"follower": 2, "from_step": 4, "back_at_step": 7, "seconds": 1.5}]})],
    )];
    let plant = plant_outages(&reports);
    assert_eq!(plant, vec![(4, Some(7), 2)]);
    let empty = vec![Vec::new(); 4];
    let tl = timeline(&s, 0.01, (&links, &empty), &node, &ev, &[], &plant);
    assert_eq!(
        tl.lanes,
        [
            "scenario faults",
            "link 2->3",
            "recorder",
            "follower_2",
            "follower_2 (plant's view)"
        ]
    );
    let bar = |lane: usize| tl.bars.iter().filter(move |b| b.lane == lane).collect::<Vec<_>>();
    assert_eq!(bar(0)[0].label, "link 2->3: drop");
    assert_eq!((bar(0)[0].t0, bar(0)[0].t1), (0.003, 0.006));
    assert_eq!(
        (bar(1)[0].t0, bar(1)[0].t1, bar(1)[0].kind.as_str()),
        (0.003, 0.006, "down")
    );
    let out = bar(3);
    assert_eq!(out.len(), 1);
    assert_eq!((out[0].t0, out[0].t1), (0.004, 0.006));
    assert!(
        out[0]
            .label
            .starts_with("follower_2 down (rc 137), restarted after 1.5 s"),
        "{}",
        out[0].label
    );
    assert_eq!(tl.marks.len(), 3, "{:?}", tl.marks);
    assert_eq!(bar(4)[0].label, "plant heard no control of follower 2");
}

#[test]
fn the_data_cannot_end_its_script_and_text_is_escaped() {
    let j = script_json(&json!({"label": "</script><b>"}));
    assert!(!j.contains('<'), "{j}");
    let back: Value = serde_json::from_str(&j).unwrap();
    assert_eq!(back["label"], "</script><b>");
    assert_eq!(escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
}

#[test]
fn a_run_directory_reads_and_a_truncated_or_bad_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = sc("");
    let e = RunFiles::read(d).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("cannot read {}", d.join("summary.json").display())),
        "{e}"
    );
    let summary = json!({"run": "in-process", "T": 2.0, "followers": [], "scenario": s.as_written()});
    std::fs::write(d.join("summary.json"), summary.to_string()).unwrap();
    // the scenario comes back from summary.json; no trajectories: a note, no figures
    let f = RunFiles::read(d).unwrap();
    assert_eq!(f.scenario.followers(), 4);
    let p = page(&f).unwrap();
    assert!(p.data.figures.is_empty());
    assert_eq!(
        p.notes,
        [format!("no {}: no figures", d.join("trajectories.csv").display())]
    );
    let t = table(&s, 3);
    let mut csv = t.header.join(",") + "\n";
    for r in &t.rows {
        csv += &r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
        csv += "\n";
    }
    std::fs::write(d.join("trajectories.csv"), &csv).unwrap();
    let p = page(&RunFiles::read(d).unwrap()).unwrap();
    assert_eq!(p.data.figures.len(), 9);
    assert!(p.notes.is_empty(), "{:?}", p.notes);
    let html = html::render(&p);
    assert!(html.starts_with("<!doctype html>") && html.contains("id=\"plotted\""));
    assert!(
        !html.contains("src=\"http") && !html.contains("href=\"http"),
        "nothing from the network"
    );
    // a truncated last row: its line and the first absent column
    let cut = &csv[..csv.len() - 30];
    std::fs::write(d.join("trajectories.csv"), cut).unwrap();
    let e = RunFiles::read(d).unwrap_err().to_string();
    let tp = d.join("trajectories.csv");
    assert!(e.starts_with(&format!("{}: line 4, column \"", tp.display())), "{e}");
    assert!(e.contains("(truncated?)"), "{e}");
    std::fs::write(d.join("summary.json"), "{\"run\": \"in-pro").unwrap();
    let e = RunFiles::read(d).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{}: EOF while parsing a string at line 1",
            d.join("summary.json").display()
        )),
        "{e}"
    );
    std::fs::create_dir_all(d.join("run")).unwrap();
    std::fs::write(d.join("run/plant.report.jsonl"), "{\"a\": 1}\n{\"b\": \n").unwrap();
    let e = read_node_reports(&d.join("run")).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{}: line 2: EOF while parsing",
            d.join("run/plant.report.jsonl").display()
        )),
        "{e}"
    );
}

#[test]
fn a_distributed_runs_recorded_drops_are_shaded_and_a_bad_list_is_named() {
    let s = sc("");
    let recorded = json!([[], [], [{"t0": 0.002, "t1": 0.007, "label": "link 2->3 down"}], []]);
    let files = |summary: Value| RunFiles {
        dir: PathBuf::from("/run"),
        summary,
        scenario: s.clone(),
        trajectories: Some(table(&s, 11)),
        events: None,
        faults: None,
        node_reports: vec![],
    };
    let summary = json!({"T": 2.0, "followers": [], "distributed": {"dropped_intervals": recorded, "steps_with_dropped_links": 5}});
    let p = page(&files(summary)).unwrap();
    let spans: Vec<&Span> = p.data.figures.iter().flat_map(|f| &f.spans).collect();
    assert!(!spans.is_empty(), "no figure shades the recorded drop");
    for sp in &spans {
        assert_eq!((sp.t0, sp.t1, sp.label.as_str()), (0.002, 0.007, "link 2->3 down"));
    }
    // the recorder's list explains every drop: no note that some are not shaded
    assert!(!p.notes.iter().any(|n| n.contains("not shaded")), "{:?}", p.notes);
    let bad = json!({"T": 2.0, "followers": [], "distributed": {"dropped_intervals": [[]]}});
    let e = page(&files(bad)).unwrap_err().to_string();
    assert!(
        e.contains("distributed.dropped_intervals") && e.contains("1 lists, the scenario has 4"),
        "{e}"
    );
}
