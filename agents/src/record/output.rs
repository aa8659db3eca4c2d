//! What a run writes: `trajectories.csv`, `summary.json` and the summary table.

use super::{Divergence, FollowerSummary, RunResult};
use crate::scenario::Scenario;
use serde::Serialize;
use std::io::{self, Write};
use std::path::Path;

/// Writes the header and every recorded row at full precision (shortest round-trip decimal).
pub fn write_csv(path: &Path, columns: &[String], rows: &[f64]) -> io::Result<()> {
    let mut w = io::BufWriter::with_capacity(1 << 20, std::fs::File::create(path)?);
    writeln!(w, "{}", columns.join(","))?;
    let mut buf = ryu::Buffer::new();
    for row in rows.chunks_exact(columns.len()) {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                w.write_all(b",")?;
            }
            w.write_all(format_f64(&mut buf, *v).as_bytes())?;
        }
        w.write_all(b"\n")?;
    }
    w.flush()
}

/// Shortest decimal that parses back to the same f64 (`NaN`, `inf`, `-inf` spelled out).
pub fn format_f64(buf: &mut ryu::Buffer, v: f64) -> &str {
    if v.is_finite() {
        buf.format_finite(v)
    } else if v.is_nan() {
        "NaN"
    } else if v > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// Derived constants shown next to the scenario in `summary.json`.
#[derive(Serialize)]
pub struct Derived {
    pub followers: usize,
    pub order: usize,
    pub nu: f64,
    pub mu1: f64,
    pub mu2: f64,
    pub mu3: f64,
    pub k2: f64,
    pub m1: f64,
    pub m2: f64,
    pub steps: u64,
    pub laplacian: Vec<Vec<f64>>,
}

impl Derived {
    pub fn of(sc: &Scenario) -> Self {
        let l = sc.graph.laplacian();
        Derived {
            followers: sc.followers(),
            order: sc.n,
            nu: sc.law.nu,
            mu1: sc.law.mu1,
            mu2: sc.law.mu2,
            mu3: sc.law.mu3,
            k2: sc.law.k2,
            m1: sc.law.xi.m1,
            m2: sc.law.xi.m2,
            steps: sc.steps,
            laplacian: (0..l.nrows()).map(|r| l.row(r).iter().copied().collect()).collect(),
        }
    }
}

#[derive(Serialize)]
pub struct Summary<'a> {
    pub scenario_source: &'a str,
    pub integrator: &'a str,
    /// "in-process" or "distributed-lockstep" etc.
    pub run: &'a str,
    #[serde(rename = "T")]
    pub t_pred: f64,
    pub nu: String,
    #[serde(rename = "all_settled_within_T")]
    pub all_settled_within_t: bool,
    pub worst_settling_time_s: Option<f64>,
    pub followers: &'a [FollowerSummary],
    pub divergence: Option<&'a Divergence>,
    pub steps_computed: u64,
    pub derived: Derived,
    pub scenario: &'a crate::scenario::ScenarioFile,
    /// Distributed runs: missing samples, duplicates, rejections, deadline misses.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distributed: Option<serde_json::Value>,
}

impl<'a> Summary<'a> {
    pub fn new(sc: &'a Scenario, res: &'a RunResult, integrator: &'a str, run: &'a str) -> Self {
        Summary {
            scenario_source: &sc.source,
            integrator,
            run,
            t_pred: sc.t_pred(),
            nu: sc.nu.to_string(),
            all_settled_within_t: res.divergence.is_none() && res.summary.iter().all(|f| f.settled_within_t),
            worst_settling_time_s: res.worst_settling_time(),
            followers: &res.summary,
            divergence: res.divergence.as_ref(),
            steps_computed: res.steps_computed,
            derived: Derived::of(sc),
            scenario: sc.as_written(),
            distributed: None,
        }
    }

    pub fn write(&self, path: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(path, text + "\n")
    }
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("never".to_string(), |v| format!("{v:.prec$}"))
}

/// The per-follower table printed after a run.
pub fn summary_table(sc: &Scenario, res: &RunResult) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{} | N = {}, n = {}, law = {:?}, T = {} s, nu = {} = {:.6}, dt = {}, t_end = {} s\n",
        sc.name,
        sc.followers(),
        sc.n,
        sc.law.kind,
        sc.t_pred(),
        sc.nu,
        sc.law.nu,
        sc.dt,
        sc.t_end
    ));
    s.push_str("follower | settling time t_s [s] | t_s <= T | max |z1| on [T, t_end] | max |u|\n");
    s.push_str("---------+-----------------------+----------+------------------------+-----------\n");
    for f in &res.summary {
        s.push_str(&format!(
            "{:>8} | {:>21} | {:>8} | {:>22} | {:>9.3}\n",
            f.agent,
            opt(f.settling_time_s, 3),
            if f.settled_within_t { "yes" } else { "no" },
            f.max_abs_z1_after_t.map_or("-".to_string(), |v| format!("{v:.6}")),
            f.max_abs_u
        ));
    }
    if let Some(d) = &res.divergence {
        s.push_str(&format!(
            "DIVERGED: follower {} at t = {} s (step {}): {}\n",
            d.agent, d.time_s, d.step, d.reason
        ));
    }
    s
}
