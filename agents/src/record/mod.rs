//! The run record: the row layout of `trajectories.csv` ([`columns`]), the figures every run
//! reports ([`Metrics`], [`FollowerSummary`]) and a run's result ([`RunResult`]), with their
//! writers ([`output`]: CSV and summary.json; [`bag`]: MCAP). Shared by the simulator, the
//! recorder node, the reports and the studies.
//!
//! Layer: imports `control` and `scenario` only (never `sim`, `report` or `node`).

use crate::control::controller::Signals;
use serde::Serialize;

pub mod bag;
pub mod output;

/// Column names of `trajectories.csv`: `t,y0` then per follower j
/// `x{j}_1..n, z{j}_1..n, alpha{j}_1..n-1, zeta{j}_1..n-1, chi_hat{j}_1..n, u{j}`.
pub fn columns(followers: usize, n: usize) -> Vec<String> {
    let mut c = vec!["t".to_string(), "y0".to_string()];
    for j in 1..=followers {
        for (name, count) in [("x", n), ("z", n), ("alpha", n - 1), ("zeta", n - 1), ("chi_hat", n)] {
            c.extend((1..=count).map(|i| format!("{name}{j}_{i}")));
        }
        c.push(format!("u{j}"));
    }
    c
}

/// Splits a column name of [`columns`] into (quantity, follower j, index i): `zeta3_1` ->
/// `("zeta", 3, Some(1))`, `u2` -> `("u", 2, None)`; None for `t`, `y0` and other names.
pub fn parse_column(c: &str) -> Option<(&str, usize, Option<usize>)> {
    let p = c.find(|ch: char| ch.is_ascii_digit())?;
    let (q, rest) = c.split_at(p);
    if !["x", "z", "alpha", "zeta", "chi_hat", "u"].contains(&q) {
        return None;
    }
    let digits = |s: &str| {
        (!s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
            .then(|| s.parse().ok())
            .flatten()
    };
    match rest.split_once('_') {
        Some((j, i)) if q != "u" => Some((q, digits(j)?, Some(digits(i)?))),
        None if q == "u" => Some((q, digits(rest)?, None)),
        _ => None,
    }
}

/// Values per follower in a row: 5n - 1.
pub fn follower_width(n: usize) -> usize {
    5 * n - 1
}

/// Appends follower j's part of a row.
pub fn push_follower_row(row: &mut Vec<f64>, x: &[f64], s: &Signals) {
    row.extend_from_slice(x);
    row.extend_from_slice(&s.z);
    row.extend_from_slice(&s.alpha);
    row.extend_from_slice(&s.zeta);
    row.extend_from_slice(&s.chi_hat);
    row.push(s.u);
}

/// Where a run diverged.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Divergence {
    /// Follower, 1-based.
    pub agent: usize,
    pub time_s: f64,
    pub step: u64,
    pub reason: String,
}

/// Per-follower figures every run reports (the paper's claim, measured).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FollowerSummary {
    pub agent: usize,
    /// First t after which |z_{j,1}| <= nu holds to the end of the run; None if never.
    pub settling_time_s: Option<f64>,
    #[serde(rename = "settled_within_T")]
    pub settled_within_t: bool,
    /// max |z_{j,1}| over [T, t_end]; None if the run ends before T.
    #[serde(rename = "max_abs_z1_after_T")]
    pub max_abs_z1_after_t: Option<f64>,
    pub max_abs_u: f64,
}

/// Online metrics over every step (recorded or not).
#[derive(Clone, Debug)]
pub struct Metrics {
    nu: f64,
    t_pred: f64,
    dt: f64,
    last_violation: Vec<Option<u64>>,
    max_z1_after: Vec<Option<f64>>,
    max_u: Vec<f64>,
    last_step: Option<u64>,
}

impl Metrics {
    pub fn new(followers: usize, nu: f64, t_pred: f64, dt: f64) -> Self {
        Metrics {
            nu,
            t_pred,
            dt,
            last_violation: vec![None; followers],
            max_z1_after: vec![None; followers],
            max_u: vec![0.0; followers],
            last_step: None,
        }
    }

    /// Step k of follower j: z_{j,1} and u_j.
    #[inline]
    pub fn observe(&mut self, k: u64, j: usize, z1: f64, u: f64) {
        let a = z1.abs();
        if a > self.nu {
            self.last_violation[j] = Some(k);
        }
        // t_k >= T, with t_k = k dt (a tiny tolerance so t = T itself counts)
        if k as f64 * self.dt >= self.t_pred * (1.0 - 1e-12) {
            let m = self.max_z1_after[j].get_or_insert(0.0);
            *m = m.max(a);
        }
        self.max_u[j] = self.max_u[j].max(u.abs());
        self.last_step = Some(self.last_step.map_or(k, |s| s.max(k)));
    }

    /// Summaries; `complete` is false when the run stopped early (divergence), in which case
    /// nothing counts as settled.
    pub fn summary(&self, complete: bool) -> Vec<FollowerSummary> {
        let last = self.last_step.unwrap_or(0);
        (0..self.max_u.len())
            .map(|j| {
                let settling = if !complete {
                    None
                } else {
                    match self.last_violation[j] {
                        None => Some(0.0),
                        Some(k) if k < last => Some((k + 1) as f64 * self.dt),
                        Some(_) => None,
                    }
                };
                FollowerSummary {
                    agent: j + 1,
                    settling_time_s: settling,
                    settled_within_t: settling.is_some_and(|t| t <= self.t_pred * (1.0 + 1e-12)),
                    max_abs_z1_after_t: self.max_z1_after[j],
                    max_abs_u: self.max_u[j],
                }
            })
            .collect()
    }
}

/// Everything a run produced.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub columns: Vec<String>,
    /// Recorded rows, back to back (`columns.len()` values each).
    pub rows: Vec<f64>,
    pub summary: Vec<FollowerSummary>,
    pub divergence: Option<Divergence>,
    /// Steps computed (K + 1 on a complete run).
    pub steps_computed: u64,
    /// (step, follower 0-based, in-link sources that delivered nothing) for every step with any.
    pub dropped: Vec<(u64, usize, Vec<u32>)>,
}

impl RunResult {
    pub fn width(&self) -> usize {
        self.columns.len()
    }

    pub fn row_count(&self) -> usize {
        self.rows.len() / self.width()
    }

    pub fn row(&self, r: usize) -> &[f64] {
        &self.rows[r * self.width()..(r + 1) * self.width()]
    }

    /// One column over all recorded rows.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let c = self.columns.iter().position(|n| n == name)?;
        Some(self.rows.iter().skip(c).step_by(self.width()).copied().collect())
    }

    /// Worst settling time over followers (None if any never settled).
    pub fn worst_settling_time(&self) -> Option<f64> {
        self.summary
            .iter()
            .try_fold(0.0f64, |acc, f| f.settling_time_s.map(|t| acc.max(t)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_names_parse_back() {
        let cols = columns(12, 3);
        for (k, c) in cols.iter().enumerate().skip(2) {
            let (q, j, i) = parse_column(c).unwrap_or_else(|| panic!("column {k} {c:?} does not parse"));
            let back = match i {
                Some(i) => format!("{q}{j}_{i}"),
                None => format!("{q}{j}"),
            };
            assert_eq!(&back, c, "column {k}");
        }
        assert_eq!(parse_column("zeta3_1"), Some(("zeta", 3, Some(1))));
        assert_eq!(parse_column("z12_1"), Some(("z", 12, Some(1))));
        assert_eq!(parse_column("chi_hat2_2"), Some(("chi_hat", 2, Some(2))));
        for bad in ["t", "y0", "u", "z1", "z1_", "z_1", "u1_1", "w1_1", "z1_1x"] {
            assert_eq!(parse_column(bad), None, "{bad}");
        }
    }

    #[test]
    fn columns_follow_the_documented_header() {
        let c = columns(1, 2);
        assert_eq!(
            c.join(","),
            "t,y0,x1_1,x1_2,z1_1,z1_2,alpha1_1,zeta1_1,chi_hat1_1,chi_hat1_2,u1"
        );
        assert_eq!(columns(4, 3).len(), 2 + 4 * follower_width(3));
    }

    #[test]
    fn settling_time_is_first_time_after_which_the_band_holds() {
        let mut m = Metrics::new(1, 0.1, 0.3, 0.1);
        for (k, z) in [0.5, 0.05, 0.2, 0.05, 0.01, 0.02].iter().enumerate() {
            m.observe(k as u64, 0, *z, -3.0 * *z);
        }
        let s = &m.summary(true)[0];
        assert_eq!(s.settling_time_s, Some(0.30000000000000004));
        assert!(s.settled_within_t);
        assert_eq!(s.max_abs_z1_after_t, Some(0.05));
        assert_eq!(s.max_abs_u, 1.5);
        // violation at the last step: never settled
        m.observe(6, 0, 0.2, 0.0);
        assert_eq!(m.summary(true)[0].settling_time_s, None);
        assert!(!m.summary(true)[0].settled_within_t);
    }
}
