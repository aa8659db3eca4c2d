//! The in-process simulator: the same leader, controller and plant code as the nodes, in one
//! process with no DDS. The reference a distributed lockstep run must equal.
//!
//! `zoh` (DESIGN §6, what the distributed system runs): at t_k every follower computes u_k from
//! x(t_k); the plant holds u_k over [t_k, t_k + dt] with one RK4 step; zeta and chi_hat take one
//! forward-Euler step. `coupled-rk4` integrates plant and controller states together with RK4
//! (u re-evaluated at every stage): an accuracy reference for the discretisation.

use crate::controller::{FollowerController, Inputs, Signals};
use crate::plant::MAX_ORDER;
use crate::scenario::Scenario;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Zero-order hold of u with an RK4 plant step, forward-Euler controller states.
    Zoh,
    /// RK4 on the whole closed loop (plant + filters + estimates).
    CoupledRk4,
}

impl Integrator {
    pub fn name(&self) -> &'static str {
        match self {
            Integrator::Zoh => "zoh",
            Integrator::CoupledRk4 => "coupled-rk4",
        }
    }
}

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

/// Options of one run.
pub struct RunOptions<'a> {
    pub integrator: Integrator,
    /// Record every this many steps (1 = every step); 0 records nothing.
    pub record_every: u64,
    /// Called with the step index now and then (progress bars).
    pub progress: Option<&'a (dyn Fn(u64) + Sync)>,
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        RunOptions {
            integrator: Integrator::Zoh,
            record_every: 1,
            progress: None,
        }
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

/// Checks a follower's values at step k; the reason names what went wrong.
fn check(bound: f64, x: &[f64], s: &Signals) -> Option<String> {
    if let Some(i) = x.iter().position(|v| !v.is_finite() || v.abs() > bound) {
        return Some(format!("x_{} = {} left the divergence bound {bound}", i + 1, x[i]));
    }
    if !s.u.is_finite() {
        return Some(format!("u = {} is not finite", s.u));
    }
    for (name, v) in [("zeta", &s.zeta), ("chi_hat", &s.chi_hat), ("alpha", &s.alpha)] {
        if let Some(i) = v.iter().position(|v| !v.is_finite() || v.abs() > bound) {
            return Some(format!("{name}_{} = {} left the divergence bound {bound}", i + 1, v[i]));
        }
    }
    None
}

/// Runs a scenario in-process.
pub fn run(sc: &Scenario, opts: &RunOptions) -> RunResult {
    match opts.integrator {
        Integrator::Zoh => run_zoh(sc, opts),
        Integrator::CoupledRk4 => run_coupled(sc, opts),
    }
}

/// Gathers follower j's in-neighbour states from the stacked state vector.
#[inline]
fn gather(neighbours: &[(usize, f64)], x: &[f64], n: usize, out: &mut [f64]) {
    for (m, &(k, _)) in neighbours.iter().enumerate() {
        out[m * n..m * n + n].copy_from_slice(&x[k * n..k * n + n]);
    }
}

struct Recorder<'a> {
    every: u64,
    rows: Vec<f64>,
    row: Vec<f64>,
    progress: Option<&'a (dyn Fn(u64) + Sync)>,
    progress_every: u64,
}

impl<'a> Recorder<'a> {
    fn new(sc: &Scenario, opts: &RunOptions<'a>, width: usize) -> Self {
        let rows_expected = sc.steps.checked_div(opts.record_every).map_or(0, |r| r + 1);
        Recorder {
            every: opts.record_every,
            rows: Vec::with_capacity((rows_expected as usize).saturating_mul(width).min(1 << 28)),
            row: Vec::with_capacity(width),
            progress: opts.progress,
            progress_every: (sc.steps / 200).max(1),
        }
    }

    /// Keeps the row of step k (if recorded) and reports progress.
    #[inline]
    fn commit(&mut self, k: u64, record: bool) {
        if record {
            self.rows.extend_from_slice(&self.row);
        }
        if let Some(p) = self.progress {
            if k.is_multiple_of(self.progress_every) {
                p(k);
            }
        }
    }

    #[inline]
    fn wants(&self, k: u64) -> bool {
        self.every != 0 && k.is_multiple_of(self.every)
    }
}

fn run_zoh(sc: &Scenario, opts: &RunOptions) -> RunResult {
    let (nf, n, dt) = (sc.followers(), sc.n, sc.dt);
    let cols = columns(nf, n);
    let mut rec = Recorder::new(sc, opts, cols.len());
    let mut metrics = Metrics::new(nf, sc.law.nu, sc.t_pred(), dt);
    let mut ctrls: Vec<FollowerController> = (0..nf)
        .map(|j| FollowerController::new(sc.controller_config(j)))
        .collect();
    let mut nbuf: Vec<Vec<f64>> = ctrls.iter().map(|c| vec![0.0; c.neighbours().len() * n]).collect();
    let mut active: Vec<Vec<bool>> = ctrls.iter().map(|c| vec![true; c.neighbours().len()]).collect();
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    // scheduled link faults: the states of the last max_delay steps, and what each link held
    let faulted = !sc.faults.is_empty();
    let max_delay = (1..=nf as u32).map(|j| sc.faults.max_delay(j)).max().unwrap_or(0);
    let mut hist: std::collections::VecDeque<Vec<f64>> = std::collections::VecDeque::new();
    let mut links: Vec<FaultedLinks> = ctrls
        .iter()
        .map(|c| FaultedLinks::new(c.neighbours().len(), n))
        .collect();
    let mut dropped: Vec<(u64, usize, Vec<u32>)> = Vec::new();
    let mut u = vec![0.0; nf];
    let mut x0 = [0.0; MAX_ORDER];
    let mut divergence = None;
    let mut computed = 0;
    for k in 0..=sc.steps {
        let t = k as f64 * dt;
        sc.leader.state(t, &mut x0[..n.max(2)]);
        let record = rec.wants(k);
        if record {
            rec.row.clear();
            rec.row.push(t);
            rec.row.push(x0[0]);
        }
        if faulted {
            hist.push_back(x.clone());
            if hist.len() > max_delay as usize + 1 {
                hist.pop_front();
            }
        }
        for j in 0..nf {
            let leader_active = if faulted {
                links[j].apply(
                    sc,
                    j,
                    k,
                    t,
                    &hist,
                    ctrls[j].neighbours(),
                    n,
                    &mut nbuf[j],
                    &mut active[j],
                    &mut dropped,
                )
            } else {
                gather(ctrls[j].neighbours(), &x, n, &mut nbuf[j]);
                true
            };
            let leader_x: &[f64] = if faulted { &links[j].leader_x } else { &x0 };
            let xj = &x[j * n..j * n + n];
            let s = ctrls[j].step(&Inputs {
                x: xj,
                neighbours: &nbuf[j],
                active: &active[j],
                leader: leader_x,
                leader_active,
            });
            if divergence.is_none() {
                if let Some(reason) = check(sc.divergence_bound, xj, s) {
                    divergence = Some(Divergence {
                        agent: j + 1,
                        time_s: t,
                        step: k,
                        reason,
                    });
                }
            }
            u[j] = s.u;
            metrics.observe(k, j, s.z[0], s.u);
            if record {
                push_follower_row(&mut rec.row, xj, s);
            }
        }
        if divergence.is_some() {
            break;
        }
        computed = k + 1;
        rec.commit(k, record);
        if k == sc.steps {
            break;
        }
        sc.plant.rk4_step_all(t, dt, &mut x, &u);
        for c in ctrls.iter_mut() {
            c.advance(dt);
        }
    }
    let mut r = finish(cols, rec.rows, &metrics, divergence, computed);
    r.dropped = dropped;
    r
}

/// In-process link faults of one follower: the same [`crate::faults::FaultPlan`] and link
/// policy the follower node applies to the messages it receives.
struct FaultedLinks {
    held: Vec<Option<Vec<f64>>>,
    held_leader: Option<Vec<f64>>,
    leader_x: Vec<f64>,
}

impl FaultedLinks {
    fn new(m: usize, n: usize) -> Self {
        FaultedLinks {
            held: vec![None; m],
            held_leader: None,
            leader_x: vec![0.0; n.max(2)],
        }
    }

    /// Fills follower j's inputs of step k; returns whether the leader link takes part.
    #[allow(clippy::too_many_arguments)]
    fn apply(
        &mut self,
        sc: &Scenario,
        j: usize,
        k: u64,
        t: f64,
        hist: &std::collections::VecDeque<Vec<f64>>,
        neighbours: &[(usize, f64)],
        n: usize,
        nbuf: &mut [f64],
        active: &mut [bool],
        dropped: &mut Vec<(u64, usize, Vec<u32>)>,
    ) -> bool {
        use crate::faults::Fate;
        let policy = sc.file.controller.link_policy;
        let me = j as u32 + 1;
        let mut lost = Vec::new();
        for (m, &(src, _)) in neighbours.iter().enumerate() {
            match sc.faults.fate(src as u32 + 1, me, k, t) {
                Fate::Deliver(s) => {
                    let xs = &hist[hist.len() - 1 - (k - s) as usize][src * n..src * n + n];
                    nbuf[m * n..m * n + n].copy_from_slice(xs);
                    self.held[m] = Some(xs.to_vec());
                    active[m] = true;
                }
                Fate::Lost => {
                    lost.push(src as u32 + 1);
                    match policy.fallback(self.held[m].as_deref()) {
                        Some(v) => {
                            nbuf[m * n..m * n + n].copy_from_slice(v);
                            active[m] = true;
                        }
                        None => active[m] = false,
                    }
                }
            }
        }
        let mut leader_active = false;
        if sc.graph.b[j] > 0.0 {
            match sc.faults.fate(0, me, k, t) {
                Fate::Deliver(s) => {
                    // the leader node's message of step s: x_0(t_s), n values
                    let mut v = vec![0.0; n];
                    sc.leader.state(sc.timing.t(s), &mut v);
                    self.leader_x[..n].copy_from_slice(&v);
                    self.held_leader = Some(v);
                    leader_active = true;
                }
                Fate::Lost => {
                    lost.push(0);
                    if let Some(v) = policy.fallback(self.held_leader.as_deref()) {
                        self.leader_x[..n].copy_from_slice(v);
                        leader_active = true;
                    }
                }
            }
        }
        if !lost.is_empty() {
            dropped.push((k, j, lost));
        }
        leader_active
    }
}

fn finish(
    columns: Vec<String>,
    rows: Vec<f64>,
    metrics: &Metrics,
    divergence: Option<Divergence>,
    computed: u64,
) -> RunResult {
    let summary = metrics.summary(divergence.is_none());
    RunResult {
        columns,
        rows,
        summary,
        divergence,
        steps_computed: computed,
        dropped: Vec::new(),
    }
}

/// The closed loop as one ODE: per follower [x (n), zeta (n-1), chi_hat (n)].
struct ClosedLoop<'a> {
    sc: &'a Scenario,
    configs: Vec<crate::controller::ControllerConfig>,
    signals: Vec<Signals>,
    nbuf: Vec<Vec<f64>>,
    active: Vec<Vec<bool>>,
    zeta_tmp: Vec<f64>,
}

impl<'a> ClosedLoop<'a> {
    fn new(sc: &'a Scenario) -> Self {
        let n = sc.n;
        let configs: Vec<_> = (0..sc.followers()).map(|j| sc.controller_config(j)).collect();
        ClosedLoop {
            sc,
            signals: configs.iter().map(|_| Signals::new(n)).collect(),
            nbuf: configs.iter().map(|c| vec![0.0; c.neighbours.len() * n]).collect(),
            active: configs.iter().map(|c| vec![true; c.neighbours.len()]).collect(),
            configs,
            zeta_tmp: vec![0.0; n],
        }
    }

    fn block(&self) -> usize {
        3 * self.sc.n - 1
    }

    /// Evaluates every controller at (t, state); with `init`, zeta in `state` is set to alpha.
    fn evaluate(&mut self, t: f64, state: &mut [f64], init: bool) {
        let n = self.sc.n;
        let b = self.block();
        let mut x0 = [0.0; MAX_ORDER];
        self.sc.leader.state(t, &mut x0[..n.max(2)]);
        let xs: Vec<f64> = state.chunks_exact(b).flat_map(|blk| blk[..n].to_vec()).collect();
        for j in 0..self.configs.len() {
            gather(&self.configs[j].neighbours, &xs, n, &mut self.nbuf[j]);
            let blk = &mut state[j * b..(j + 1) * b];
            let (xj, rest) = blk.split_at_mut(n);
            let (zeta, chi) = rest.split_at_mut(n - 1);
            self.zeta_tmp[..n - 1].copy_from_slice(zeta);
            let inp = Inputs {
                x: xj,
                neighbours: &self.nbuf[j],
                active: &self.active[j],
                leader: &x0,
                leader_active: true,
            };
            self.configs[j].evaluate(&mut self.zeta_tmp[..n - 1], chi, &inp, init, &mut self.signals[j]);
            if init {
                zeta.copy_from_slice(&self.zeta_tmp[..n - 1]);
            }
        }
    }

    /// d(state)/dt at t.
    fn deriv(&mut self, t: f64, state: &[f64], out: &mut [f64]) {
        let n = self.sc.n;
        let b = self.block();
        let mut tmp = state.to_vec();
        self.evaluate(t, &mut tmp, false);
        let tau = self.sc.plant.disturbance(t);
        for j in 0..self.configs.len() {
            let s = &self.signals[j];
            let o = &mut out[j * b..(j + 1) * b];
            self.sc.plant.deriv(j, &state[j * b..j * b + n], s.u, &tau, &mut o[..n]);
            o[n..2 * n - 1].copy_from_slice(&s.zeta_dot);
            o[2 * n - 1..].copy_from_slice(&s.chi_hat_dot);
        }
    }
}

fn run_coupled(sc: &Scenario, opts: &RunOptions) -> RunResult {
    let (nf, n, dt) = (sc.followers(), sc.n, sc.dt);
    let cols = columns(nf, n);
    let mut rec = Recorder::new(sc, opts, cols.len());
    let mut metrics = Metrics::new(nf, sc.law.nu, sc.t_pred(), dt);
    let mut cl = ClosedLoop::new(sc);
    let b = cl.block();
    let mut state = vec![0.0; nf * b];
    for j in 0..nf {
        state[j * b..j * b + n].copy_from_slice(&sc.x0[j]);
        state[j * b + 2 * n - 1..(j + 1) * b].fill(sc.chi_hat0);
    }
    cl.evaluate(0.0, &mut state, true);
    let len = state.len();
    let (mut k1, mut k2, mut k3, mut k4, mut y) = (
        vec![0.0; len],
        vec![0.0; len],
        vec![0.0; len],
        vec![0.0; len],
        vec![0.0; len],
    );
    let mut divergence = None;
    let mut computed = 0;
    for k in 0..=sc.steps {
        let t = k as f64 * dt;
        cl.evaluate(t, &mut state, false);
        let record = rec.wants(k);
        if record {
            rec.row.clear();
            rec.row.push(t);
            rec.row.push(sc.leader.output(t));
        }
        for j in 0..nf {
            let s = &cl.signals[j];
            let xj = &state[j * b..j * b + n];
            if divergence.is_none() {
                if let Some(reason) = check(sc.divergence_bound, xj, s) {
                    divergence = Some(Divergence {
                        agent: j + 1,
                        time_s: t,
                        step: k,
                        reason,
                    });
                }
            }
            metrics.observe(k, j, s.z[0], s.u);
            if record {
                push_follower_row(&mut rec.row, xj, s);
            }
        }
        if divergence.is_some() {
            break;
        }
        computed = k + 1;
        rec.commit(k, record);
        if k == sc.steps {
            break;
        }
        cl.deriv(t, &state, &mut k1);
        for i in 0..len {
            y[i] = state[i] + 0.5 * dt * k1[i];
        }
        cl.deriv(t + 0.5 * dt, &y, &mut k2);
        for i in 0..len {
            y[i] = state[i] + 0.5 * dt * k2[i];
        }
        cl.deriv(t + 0.5 * dt, &y, &mut k3);
        for i in 0..len {
            y[i] = state[i] + dt * k3[i];
        }
        cl.deriv(t + dt, &y, &mut k4);
        for i in 0..len {
            state[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    finish(cols, rec.rows, &metrics, divergence, computed)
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
