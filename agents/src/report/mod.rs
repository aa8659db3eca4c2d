//! Turns a run's recorded rows into the figures of [`crate::report::plot`].
//! Also the comparison table of several runs (`mas compare`), the fold of node reports and the
//! soak's report (`mas soak-report`) and the interactive page of a run (`mas report`, [`page`]).
//!
//! Layer: imports `record`, `scenario`, `control` and the layers below; never `sim` or `node`.

pub mod bench;
mod bench_stats;
pub mod files;
pub mod page;
pub mod plot;
pub mod samples;
pub mod soak;
pub mod soak_md;

use crate::record::{Quantity, RowLayout, RunResult};
use crate::scenario::Scenario;
use plot::{FollowerTrace, Interval, PlotError, PlotInput};
use std::path::{Path, PathBuf};

/// Writes z1.png, outputs.png, control.png, chi_hat.png and filter.png for a run;
/// `shaded[j]` holds follower j's fault intervals (may be empty).
pub fn plot_run_shaded(
    dir: &Path,
    sc: &Scenario,
    res: &RunResult,
    shaded: &[Vec<Interval>],
    what: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    let (l, col) = (res.layout, |c: usize| res.column(c));
    let t = col(RowLayout::T);
    let y0 = col(RowLayout::Y0);
    let n = l.n;
    struct Cols {
        y: Vec<f64>,
        z1: Vec<f64>,
        u: Vec<f64>,
        chi: Vec<Vec<f64>>,
        alpha1: Vec<f64>,
        zeta1: Vec<f64>,
    }
    let cols: Vec<Cols> = (0..l.followers)
        .map(|j| Cols {
            y: col(l.col(Quantity::X, j, 1)),
            z1: col(l.col(Quantity::Z, j, 1)),
            u: col(l.col(Quantity::U, j, 1)),
            chi: (1..=n).map(|i| col(l.col(Quantity::ChiHat, j, i))).collect(),
            alpha1: col(l.col(Quantity::Alpha, j, 1)),
            zeta1: col(l.col(Quantity::Zeta, j, 1)),
        })
        .collect();
    let followers = cols
        .iter()
        .enumerate()
        .map(|(j, c)| FollowerTrace {
            index: j + 1,
            y: &c.y,
            z1: &c.z1,
            u: &c.u,
            chi_hat: c.chi.iter().map(|v| v.as_slice()).collect(),
            alpha1: &c.alpha1,
            zeta1: &c.zeta1,
            shaded: shaded.get(j).cloned().unwrap_or_default(),
        })
        .collect();
    let law = match sc.law.kind {
        crate::control::law::LawKind::Proposed => "proposed law (4.32)",
        crate::control::law::LawKind::Baseline => "comparison law (5.2)",
    };
    let input = PlotInput {
        t: &t,
        y0: &y0,
        nu: sc.law.nu,
        nu_label: sc.nu.to_string(),
        t_pred: sc.t_pred(),
        title: format!(
            "{law}, T = {} s, nu = {}, N = {}, n = {}, dt = {}, {what}",
            sc.t_pred(),
            sc.nu,
            sc.followers(),
            n,
            sc.dt
        ),
        followers,
    };
    plot::write_plots(dir, &input)
}

/// [`plot_run_shaded`] with the run's own dropped-link intervals.
pub fn plot_run(dir: &Path, sc: &Scenario, res: &RunResult) -> Result<Vec<PathBuf>, PlotError> {
    let shaded = dropped_intervals(&res.dropped, sc.followers(), sc.dt);
    plot_run_shaded(dir, sc, res, &shaded, "in-process")
}

/// (step, follower, sources whose link was down) as shaded intervals per follower and link,
/// each labelled with its own edge "link k->j down".
pub fn dropped_intervals(dropped: &[(u64, usize, Vec<u32>)], followers: usize, dt: f64) -> Vec<Vec<Interval>> {
    let mut per: Vec<std::collections::BTreeMap<u32, Vec<(u64, u64)>>> = vec![Default::default(); followers];
    let mut sorted = dropped.to_vec();
    sorted.sort();
    for (k, j, links) in sorted {
        for l in links {
            let v = per[j].entry(l).or_default();
            match v.last_mut() {
                Some((_, b)) if *b + 1 == k => *b = k,
                _ => v.push((k, k)),
            }
        }
    }
    per.into_iter()
        .enumerate()
        .map(|(j, m)| {
            m.into_iter()
                .flat_map(|(l, rs)| {
                    rs.into_iter().map(move |(a, b)| Interval {
                        t0: a as f64 * dt,
                        t1: (b + 1) as f64 * dt,
                        label: if l == 0 {
                            format!("link 0->{} (leader) down", j + 1)
                        } else {
                            format!("link {l}->{} down", j + 1)
                        },
                    })
                })
                .collect()
        })
        .collect()
}

/// One run of a comparison: its name and its summary.json.
pub struct Case {
    pub name: String,
    pub summary: serde_json::Value,
}

/// A markdown table comparing runs (the fault study): settling, worst error after T, deadline
/// misses, missing samples and rejections per case. Errors name the case and the field.
pub fn compare_table(cases: &[Case]) -> Result<String, String> {
    let mut out = String::from(
        "| case | all settled within T | worst t_s [s] | t_s per follower [s] | max abs z1 on [T, t_end] (follower) \
         | deadline misses per follower | missing samples | rejected messages |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for c in cases {
        let s = &c.summary;
        let field = |k: &str| {
            s.get(k)
                .ok_or_else(|| format!("case {}: summary.json has no \"{k}\"", c.name))
        };
        let followers = field("followers")?
            .as_array()
            .ok_or_else(|| format!("case {}: \"followers\" is not an array", c.name))?;
        let num = |f: &serde_json::Value, k: &str| -> Option<f64> { f.get(k).and_then(|v| v.as_f64()) };
        let ts: Vec<String> = followers
            .iter()
            .map(|f| num(f, "settling_time_s").map_or("never".into(), |v| format!("{v:.3}")))
            .collect();
        let (worst_z, worst_j) = followers
            .iter()
            .enumerate()
            .filter_map(|(j, f)| num(f, "max_abs_z1_after_T").map(|v| (v, j + 1)))
            .fold((f64::NAN, 0), |a, b| if a.0.is_nan() || b.0 > a.0 { b } else { a });
        let all = field("all_settled_within_T")?.as_bool().unwrap_or(false);
        let worst_ts = s
            .get("worst_settling_time_s")
            .and_then(|v| v.as_f64())
            .map_or("never".into(), |v| format!("{v:.3}"));
        let d = s.get("distributed").filter(|d| !d.is_null());
        let misses = d
            .and_then(|d| d.get("deadline_misses"))
            .and_then(|v| v.as_array())
            .map_or("-".into(), |a| {
                a.iter()
                    .map(|v| v.as_u64().unwrap_or(0).to_string())
                    .collect::<Vec<_>>()
                    .join(" / ")
            });
        let missing = d
            .and_then(|d| d.get("missing_samples"))
            .and_then(|v| v.as_u64())
            .map_or("-".into(), |v| v.to_string());
        let rejected = d
            .and_then(|d| d.get("rejected"))
            .and_then(|v| v.as_object())
            .map_or("-".into(), |m| {
                m.values().filter_map(|v| v.as_u64()).sum::<u64>().to_string()
            });
        out.push_str(&format!(
            "| {} | {} | {worst_ts} | {} | {} | {misses} | {missing} | {rejected} |\n",
            c.name,
            if all { "yes" } else { "no" },
            ts.join(" / "),
            if worst_z.is_nan() {
                "-".to_string()
            } else {
                format!("{worst_z:.4} ({worst_j})")
            },
        ));
    }
    Ok(out)
}

/// Adds the nodes' end-of-run reports (one list of incarnations per node name) to a run's
/// summary: `distributed.nodes`, the totals `distributed.would_block` (writes refused by a
/// full send window) and `distributed.plant_restarts`, and in `distributed.duplicate_node_names`
/// every name some node saw claimed twice (the most participants any node saw claim it; a
/// node that discovered a claimant late, or not at all, hides it from no one).
pub fn fold_node_reports(
    summary: &mut serde_json::Value,
    reports: &[(String, Vec<serde_json::Value>)],
) -> Result<(), String> {
    let dist = summary
        .get_mut("distributed")
        .and_then(|d| d.as_object_mut())
        .ok_or("summary.json has no \"distributed\" object (not a distributed run)")?;
    let mut nodes = serde_json::Map::new();
    let mut would_block = 0u64;
    let mut claims = dist
        .get("duplicate_node_names")
        .and_then(|d| d.as_object())
        .cloned()
        .unwrap_or_default();
    for (name, incarnations) in reports {
        for r in incarnations {
            if let Some(m) = r.pointer("/publish/would_block").and_then(|w| w.as_object()) {
                would_block += m.values().filter_map(|v| v.as_u64()).sum::<u64>();
            }
            let seen = r.pointer("/writers/duplicate_node_names").and_then(|w| w.as_object());
            for (claimed, n) in seen.into_iter().flatten() {
                let most = claims.get(claimed).and_then(|c| c.as_u64()).unwrap_or(0);
                if n.as_u64().unwrap_or(0) > most {
                    claims.insert(claimed.clone(), n.clone());
                }
            }
        }
        nodes.insert(name.clone(), serde_json::Value::from(incarnations.clone()));
    }
    let restarts = reports.iter().find(|(n, _)| n == "plant").map_or(0, |(_, v)| {
        v.iter().filter(|r| !r["resumed_from_step"].is_null()).count()
    });
    dist.insert("nodes".into(), serde_json::Value::Object(nodes));
    dist.insert("duplicate_node_names".into(), serde_json::Value::Object(claims));
    dist.insert("would_block".into(), would_block.into());
    dist.insert("plant_resumes".into(), restarts.into());
    Ok(())
}

#[cfg(test)]
mod compare_tests {
    use super::*;

    #[test]
    fn the_table_has_one_row_per_case_with_the_numbers() {
        let s = serde_json::json!({
            "all_settled_within_T": false,
            "worst_settling_time_s": 5.309,
            "followers": [
                {"settling_time_s": 0.16, "max_abs_z1_after_T": 0.0099},
                {"settling_time_s": 5.309, "max_abs_z1_after_T": 0.405},
                {"settling_time_s": null, "max_abs_z1_after_T": 0.2}
            ],
            "distributed": {"deadline_misses": [0, 3, 1], "missing_samples": 1216, "rejected": {"a": 2, "b": 5}}
        });
        let t = compare_table(&[Case {
            name: "crash3".into(),
            summary: s,
        }])
        .unwrap();
        let row = t.lines().nth(2).unwrap();
        assert_eq!(
            row,
            "| crash3 | no | 5.309 | 0.160 / 5.309 / never | 0.4050 (2) | 0 / 3 / 1 | 1216 | 7 |"
        );
        let e = compare_table(&[Case {
            name: "x".into(),
            summary: serde_json::json!({}),
        }])
        .unwrap_err();
        assert_eq!(e, "case x: summary.json has no \"followers\"");
    }

    #[test]
    fn dropped_links_become_one_labelled_interval_per_link_and_contiguous_run() {
        // follower 3 (index 2) loses link 2 on steps 3000..=4999 and, later, link 2 again on
        // 6000..=6001; follower 2 (index 1) loses the leader on step 10; given out of order
        let mut dropped: Vec<(u64, usize, Vec<u32>)> = (3000..5000).map(|k| (k, 2, vec![2])).collect();
        dropped.insert(0, (6001, 2, vec![2]));
        dropped.push((6000, 2, vec![2]));
        dropped.push((10, 1, vec![0]));
        let iv = dropped_intervals(&dropped, 4, 1e-3);
        assert_eq!(iv.len(), 4, "one list per follower");
        assert!(iv[0].is_empty() && iv[3].is_empty(), "{iv:?}");
        let lead = &iv[1];
        assert_eq!(lead.len(), 1, "{lead:?}");
        assert_eq!(lead[0].label, "link 0->2 (leader) down");
        assert_eq!((lead[0].t0, lead[0].t1), (10.0 * 1e-3, 11.0 * 1e-3));
        let f3 = &iv[2];
        assert_eq!(f3.len(), 2, "two runs of link 2->3: {f3:?}");
        for (i, (a, b)) in [(3000u32, 5000u32), (6000, 6002)].into_iter().enumerate() {
            assert_eq!(f3[i].label, "link 2->3 down", "interval {i}");
            assert_eq!(
                (f3[i].t0, f3[i].t1),
                (f64::from(a) * 1e-3, f64::from(b) * 1e-3),
                "interval {i}"
            );
        }
    }

    #[test]
    fn the_nodes_reports_are_folded_in_and_a_second_claim_seen_by_one_node_is_the_runs() {
        let mut s = serde_json::json!({"distributed": {"duplicate_node_names": {}}});
        let claim = |n: u64| serde_json::json!({"writers": {"duplicate_node_names": {"/follower_2": n}}});
        let reports = vec![
            ("follower_1".to_string(), vec![claim(2), claim(3)]),
            (
                "plant".to_string(),
                vec![
                    serde_json::json!({"resumed_from_step": null, "publish": {"would_block": {"/clock": 4}}}),
                    serde_json::json!({"resumed_from_step": 7, "publish": {"would_block": {"/clock": 1}}}),
                ],
            ),
            ("follower_3".to_string(), vec![claim(2)]),
        ];
        fold_node_reports(&mut s, &reports).unwrap();
        let d = &s["distributed"];
        assert_eq!(d["duplicate_node_names"], serde_json::json!({"/follower_2": 3}), "{d}");
        assert_eq!(
            (d["would_block"].as_u64(), d["plant_resumes"].as_u64()),
            (Some(5), Some(1)),
            "{d}"
        );
        assert_eq!(d["nodes"]["follower_1"].as_array().map(Vec::len), Some(2), "{d}");
        let mut none = serde_json::json!({"leader": 1});
        let e = fold_node_reports(&mut none, &[]).unwrap_err();
        assert!(e.contains("no \"distributed\" object"), "{e}");
    }
}
