//! The run record: the row layout of `trajectories.csv` ([`RowLayout`]), the figures every run
//! reports ([`Metrics`], [`FollowerSummary`]) and a run's result ([`RunResult`]), with their
//! writers ([`output`]: CSV and summary.json; [`bag`]: MCAP). Shared by the simulator, the
//! recorder node, the reports and the studies.
//!
//! Layer: imports `control` and `scenario` only (never `sim`, `report` or `node`).

use crate::control::controller::Signals;
use serde::Serialize;

pub mod bag;
pub mod output;

/// A quantity of a follower's part of a row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// States x_{j,1..n}.
    X,
    /// Errors z_{j,1..n} ((3.3), (3.4)).
    Z,
    /// Virtual controls alpha_{j,1..n-1} ((4.7), (4.23)).
    Alpha,
    /// Command-filter outputs zeta_{j,1..n-1} ((3.5)).
    Zeta,
    /// Adaptive estimates chi_hat_{j,1..n}.
    ChiHat,
    /// Control u_j.
    U,
}

impl Quantity {
    pub const ALL: [Quantity; 6] = [
        Quantity::X,
        Quantity::Z,
        Quantity::Alpha,
        Quantity::Zeta,
        Quantity::ChiHat,
        Quantity::U,
    ];

    /// Its column-name prefix.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::X => "x",
            Quantity::Z => "z",
            Quantity::Alpha => "alpha",
            Quantity::Zeta => "zeta",
            Quantity::ChiHat => "chi_hat",
            Quantity::U => "u",
        }
    }
}

/// The row layout of every recorded run and of `trajectories.csv`: `t, y0`, then per follower j
/// `x{j}_1..n, z{j}_1..n, alpha{j}_1..n-1, zeta{j}_1..n-1, chi_hat{j}_1..n, u{j}` (5n - 1
/// values). The simulator, the recorder node, the reports and the studies index rows only
/// through it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowLayout {
    pub followers: usize,
    pub n: usize,
}

impl RowLayout {
    /// Column of t.
    pub const T: usize = 0;
    /// Column of the leader's output y_0.
    pub const Y0: usize = 1;

    pub fn new(followers: usize, n: usize) -> Self {
        RowLayout { followers, n }
    }

    /// How many values quantity q has per follower.
    pub fn count(&self, q: Quantity) -> usize {
        match q {
            Quantity::X | Quantity::Z | Quantity::ChiHat => self.n,
            Quantity::Alpha | Quantity::Zeta => self.n - 1,
            Quantity::U => 1,
        }
    }

    /// Values per follower: 5n - 1.
    pub fn follower_width(&self) -> usize {
        5 * self.n - 1
    }

    /// Values per row.
    pub fn width(&self) -> usize {
        2 + self.followers * self.follower_width()
    }

    /// The cells of follower j (0-based).
    pub fn follower(&self, j: usize) -> std::ops::Range<usize> {
        let b = 2 + j * self.follower_width();
        b..b + self.follower_width()
    }

    /// The cells of quantity q of follower j (0-based).
    pub fn cells(&self, q: Quantity, j: usize) -> std::ops::Range<usize> {
        let mut b = self.follower(j).start;
        for p in Quantity::ALL.into_iter().take_while(|p| *p != q) {
            b += self.count(p);
        }
        b..b + self.count(q)
    }

    /// Column of component i (1-based; 1 for u) of quantity q of follower j (0-based).
    pub fn col(&self, q: Quantity, j: usize, i: usize) -> usize {
        self.cells(q, j).start + i - 1
    }

    /// Every column of quantity q whose component is `i` (None: all components), all followers.
    pub fn columns_of(&self, q: Quantity, i: Option<usize>) -> Vec<usize> {
        (0..self.followers)
            .flat_map(|j| {
                let c = self.cells(q, j);
                match i {
                    Some(i) => (c.start + i - 1..c.start + i).collect::<Vec<_>>(),
                    None => c.collect(),
                }
            })
            .collect()
    }

    /// The column names, as the CSV header writes them.
    pub fn names(&self) -> Vec<String> {
        let mut c = vec!["t".to_string(), "y0".to_string()];
        for j in 1..=self.followers {
            for q in Quantity::ALL {
                if q == Quantity::U {
                    c.push(format!("u{j}"));
                } else {
                    c.extend((1..=self.count(q)).map(|i| format!("{}{j}_{i}", q.name())));
                }
            }
        }
        c
    }

    /// Splits a column name into (quantity, follower j 1-based, index i): `zeta3_1` ->
    /// `(Zeta, 3, Some(1))`, `u2` -> `(U, 2, None)`; None for `t`, `y0` and other names.
    pub fn parse(c: &str) -> Option<(Quantity, usize, Option<usize>)> {
        let p = c.find(|ch: char| ch.is_ascii_digit())?;
        let (name, rest) = c.split_at(p);
        let q = Quantity::ALL.into_iter().find(|q| q.name() == name)?;
        let digits = |s: &str| {
            (!s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
                .then(|| s.parse().ok())
                .flatten()
        };
        match rest.split_once('_') {
            Some((j, i)) if q != Quantity::U => Some((q, digits(j)?, Some(digits(i)?))),
            None if q == Quantity::U => Some((q, digits(rest)?, None)),
            _ => None,
        }
    }

    /// Appends a follower's part of a row.
    #[inline]
    pub fn push_follower(row: &mut Vec<f64>, x: &[f64], s: &Signals) {
        row.extend_from_slice(x);
        row.extend_from_slice(&s.z);
        row.extend_from_slice(&s.alpha);
        row.extend_from_slice(&s.zeta);
        row.extend_from_slice(&s.chi_hat);
        row.push(s.u);
    }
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

impl Divergence {
    /// Why follower j's state at a step counts as diverged: its first value that is not finite or
    /// beyond `bound`. The plant node checks x; the simulator and the recorder check x, then the
    /// signals ([`Self::check_signals`]).
    pub fn check_x(bound: f64, x: &[f64]) -> Option<String> {
        let i = x.iter().position(|v| !v.is_finite() || v.abs() > bound)?;
        Some(format!("x_{} = {} left the divergence bound {bound}", i + 1, x[i]))
    }

    /// The same for a step's signals, in the order u (finite only), zeta, chi_hat, alpha.
    pub fn check_signals(bound: f64, u: f64, zeta: &[f64], chi_hat: &[f64], alpha: &[f64]) -> Option<String> {
        if !u.is_finite() {
            return Some(format!("u = {u} is not finite"));
        }
        for (name, v) in [("zeta", zeta), ("chi_hat", chi_hat), ("alpha", alpha)] {
            if let Some(i) = v.iter().position(|v| !v.is_finite() || v.abs() > bound) {
                return Some(format!("{name}_{} = {} left the divergence bound {bound}", i + 1, v[i]));
            }
        }
        None
    }

    /// [`Self::check_x`], then [`Self::check_signals`]; one pass without branches when all is well.
    #[inline]
    pub fn check(bound: f64, x: &[f64], s: &Signals) -> Option<String> {
        // with a finite bound, |v| <= bound also says v is finite (false for NaN)
        let within = |v: &[f64]| v.iter().all(|v| v.abs() <= bound);
        if bound.is_finite()
            && s.u.is_finite()
            && within(x)
            && within(&s.zeta)
            && within(&s.chi_hat)
            && within(&s.alpha)
        {
            return None;
        }
        Self::check_x(bound, x).or_else(|| Self::check_signals(bound, s.u, &s.zeta, &s.chi_hat, &s.alpha))
    }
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
    pub layout: RowLayout,
    /// `layout.names()`.
    pub columns: Vec<String>,
    /// Recorded rows, back to back (`columns.len()` values each).
    pub rows: Vec<f64>,
    pub summary: Vec<FollowerSummary>,
    pub divergence: Option<Divergence>,
    /// Steps computed (K + 1 on a complete run).
    pub steps_computed: u64,
    /// (step, follower 0-based, in-link sources that were down) for every step with any.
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

    /// Column c over all recorded rows.
    pub fn column(&self, c: usize) -> Vec<f64> {
        self.rows.iter().skip(c).step_by(self.width()).copied().collect()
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
    fn column_names_parse_back_to_their_index() {
        let l = RowLayout::new(12, 3);
        let cols = l.names();
        assert_eq!(cols.len(), l.width());
        for (k, c) in cols.iter().enumerate().skip(2) {
            let (q, j, i) = RowLayout::parse(c).unwrap_or_else(|| panic!("column {k} {c:?} does not parse"));
            let back = match i {
                Some(i) => format!("{}{j}_{i}", q.name()),
                None => format!("{}{j}", q.name()),
            };
            assert_eq!(&back, c, "column {k}");
            assert_eq!(l.col(q, j - 1, i.unwrap_or(1)), k, "column {k} {c}");
        }
        assert_eq!(RowLayout::parse("zeta3_1"), Some((Quantity::Zeta, 3, Some(1))));
        assert_eq!(RowLayout::parse("z12_1"), Some((Quantity::Z, 12, Some(1))));
        assert_eq!(RowLayout::parse("chi_hat2_2"), Some((Quantity::ChiHat, 2, Some(2))));
        for bad in ["t", "y0", "u", "z1", "z1_", "z_1", "u1_1", "w1_1", "z1_1x"] {
            assert_eq!(RowLayout::parse(bad), None, "{bad}");
        }
        // z_{j,1} only, not zeta{j}_1 (the convergence table once took both)
        let z1: Vec<&str> = l
            .columns_of(Quantity::Z, Some(1))
            .iter()
            .map(|&c| cols[c].as_str())
            .collect();
        assert_eq!(z1, (1..=12).map(|j| format!("z{j}_1")).collect::<Vec<_>>());
    }

    #[test]
    fn columns_follow_the_documented_header() {
        let c = RowLayout::new(1, 2).names();
        assert_eq!(
            c.join(","),
            "t,y0,x1_1,x1_2,z1_1,z1_2,alpha1_1,zeta1_1,chi_hat1_1,chi_hat1_2,u1"
        );
        let l = RowLayout::new(4, 3);
        assert_eq!(l.names().len(), 2 + 4 * l.follower_width());
        assert_eq!(l.cells(Quantity::U, 3), l.width() - 1..l.width());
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
