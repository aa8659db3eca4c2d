//! Turns a run's recorded rows into the figures of [`crate::plot`].

use crate::plot::{self, FollowerTrace, Interval, PlotError, PlotInput};
use crate::scenario::Scenario;
use crate::sim::RunResult;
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
    let col = |name: &str| res.column(name).unwrap_or_default();
    let t = col("t");
    let y0 = col("y0");
    let n = sc.n;
    struct Cols {
        y: Vec<f64>,
        z1: Vec<f64>,
        u: Vec<f64>,
        chi: Vec<Vec<f64>>,
        alpha1: Vec<f64>,
        zeta1: Vec<f64>,
    }
    let cols: Vec<Cols> = (1..=sc.followers())
        .map(|j| Cols {
            y: col(&format!("x{j}_1")),
            z1: col(&format!("z{j}_1")),
            u: col(&format!("u{j}")),
            chi: (1..=n).map(|i| col(&format!("chi_hat{j}_{i}"))).collect(),
            alpha1: col(&format!("alpha{j}_1")),
            zeta1: col(&format!("zeta{j}_1")),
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
        crate::law::LawKind::Proposed => "proposed law (4.32)",
        crate::law::LawKind::Baseline => "comparison law (5.2)",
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

/// (step, follower, sources that delivered nothing) as shaded intervals per follower and link.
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
        .map(|m| {
            m.into_iter()
                .flat_map(|(l, rs)| {
                    rs.into_iter().map(move |(a, b)| Interval {
                        t0: a as f64 * dt,
                        t1: (b + 1) as f64 * dt,
                        label: if l == 0 {
                            "link 0->j (leader) dropped".to_string()
                        } else {
                            format!("link {l}->j dropped")
                        },
                    })
                })
                .collect()
        })
        .collect()
}
