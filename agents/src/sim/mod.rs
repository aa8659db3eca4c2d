//! The in-process simulator: the same leader, controller and plant code as the nodes, in one
//! process with no DDS. The reference a distributed lockstep run must equal.
//!
//! `zoh` (DESIGN §6, what the distributed system runs): at t_k every follower computes u_k from
//! x(t_k); the plant holds u_k over [t_k, t_k + dt] with one RK4 step; zeta and chi_hat take one
//! forward-Euler step. `coupled-rk4` integrates plant and controller states together with RK4
//! (u re-evaluated at every stage): an accuracy reference for the discretisation.
//!
//! Layer: imports `bounds`, `control`, `plant`, `scenario` and `record`; `study` runs it many times.

use crate::bounds::MAX_ORDER;
use crate::control::controller::{FollowerController, Inputs, Signals};
use crate::control::faults::Fate;
use crate::control::links::{Arrival, InLinks};
use crate::record::{Divergence, Metrics, RowLayout, RunResult};
use crate::scenario::Scenario;
use serde::Serialize;

pub mod study;

#[cfg(test)]
mod generated_tests;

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

/// What both integrators do with a step once its signals exist: the first divergence, the
/// metrics, the recorded row, progress, and whether the run stops there.
struct Recorder<'a> {
    sc: &'a Scenario,
    every: u64,
    rows: Vec<f64>,
    row: Vec<f64>,
    /// Whether the step under way is recorded.
    record: bool,
    progress: Option<&'a (dyn Fn(u64) + Sync)>,
    progress_every: u64,
    metrics: Metrics,
    divergence: Option<Divergence>,
    /// Steps computed: k + 1 for the last step k that did not diverge.
    computed: u64,
}

impl<'a> Recorder<'a> {
    fn new(sc: &'a Scenario, opts: &RunOptions<'a>, layout: RowLayout) -> Self {
        let width = layout.width();
        let rows_expected = sc.steps.checked_div(opts.record_every).map_or(0, |r| r + 1);
        Recorder {
            sc,
            every: opts.record_every,
            rows: Vec::with_capacity((rows_expected as usize).saturating_mul(width).min(1 << 28)),
            row: Vec::with_capacity(width),
            record: false,
            progress: opts.progress,
            progress_every: (sc.steps / 200).max(1),
            metrics: Metrics::new(sc.followers(), sc.law.nu, sc.t_pred(), sc.dt),
            divergence: None,
            computed: 0,
        }
    }

    /// Starts step k at time t, with the leader's output y_0(t).
    #[inline]
    fn begin(&mut self, k: u64, t: f64, y0: f64) {
        self.record = self.every != 0 && k.is_multiple_of(self.every);
        if self.record {
            self.row.clear();
            self.row.push(t);
            self.row.push(y0);
        }
    }

    /// Follower j's (0-based) part of step k at time t: keeps the first divergence
    /// ([`Divergence::check`]), the metrics observe z_{j,1} and u_j, and it goes into the row.
    #[inline(always)]
    fn follower(&mut self, (k, t, j): (u64, f64, usize), xj: &[f64], s: &Signals) {
        if self.divergence.is_none() {
            if let Some(reason) = Divergence::check(self.sc.divergence_bound, xj, s) {
                self.divergence = Some(Divergence {
                    agent: j + 1,
                    time_s: t,
                    step: k,
                    reason,
                });
            }
        }
        self.metrics.observe(k, j, s.z[0], s.u);
        if self.record {
            RowLayout::push_follower(&mut self.row, xj, s);
        }
    }

    /// Ends step k: keeps its row (if recorded), reports progress; whether the run stops here
    /// (a divergence, or the last step).
    #[inline]
    fn end(&mut self, k: u64) -> bool {
        if self.divergence.is_some() {
            return true;
        }
        self.computed = k + 1;
        if self.record {
            self.rows.extend_from_slice(&self.row);
        }
        if let Some(p) = self.progress {
            if k.is_multiple_of(self.progress_every) {
                p(k);
            }
        }
        k == self.sc.steps
    }

    fn finish(self, layout: RowLayout) -> RunResult {
        let summary = self.metrics.summary(self.divergence.is_none());
        RunResult {
            layout,
            columns: layout.names(),
            rows: self.rows,
            summary,
            divergence: self.divergence,
            steps_computed: self.computed,
            dropped: Vec::new(),
        }
    }
}

fn run_zoh(sc: &Scenario, opts: &RunOptions) -> RunResult {
    let (nf, n, dt) = (sc.followers(), sc.n, sc.dt);
    let layout = RowLayout::new(nf, n);
    let mut rec = Recorder::new(sc, opts, layout);
    let mut ctrls: Vec<FollowerController> = (0..nf)
        .map(|j| FollowerController::new(sc.controller_config(j)))
        .collect();
    let mut links: Vec<InLinks> = ctrls
        .iter()
        .enumerate()
        .map(|(j, c)| InLinks::new(c.neighbours(), sc.graph.b[j] > 0.0, n))
        .collect();
    let policy = sc.link_policy;
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    // scheduled link faults: the states of the last max_delay steps
    let faulted = !sc.faults.is_empty();
    let max_delay = (1..=nf as u32).map(|j| sc.faults.max_delay(j)).max().unwrap_or(0);
    let mut hist: std::collections::VecDeque<Vec<f64>> = std::collections::VecDeque::new();
    let mut dropped: Vec<(u64, usize, Vec<u32>)> = Vec::new();
    let mut resolved = crate::control::links::Resolved::default();
    let mut u = vec![0.0; nf];
    let mut x0 = [0.0; MAX_ORDER];
    let mut x0_delayed = [0.0; MAX_ORDER];
    let mut interval = 0;
    for k in 0..=sc.steps {
        let t = k as f64 * dt;
        sc.leader.state(t, &mut x0[..n.max(2)]);
        rec.begin(k, t, x0[0]);
        if sc.graphs.switches() && sc.graphs.interval(k) != interval {
            interval = sc.graphs.interval(k);
            for (j, (l, c)) in links.iter_mut().zip(ctrls.iter_mut()).enumerate() {
                l.rewire(c, &sc.graphs.graphs[interval], j);
            }
        }
        if faulted {
            hist.push_back(x.clone());
            if hist.len() > max_delay as usize + 1 {
                hist.pop_front();
            }
        }
        for j in 0..nf {
            let me = j as u32 + 1;
            // what the leader node published at step s: x_0(t_s), n values
            let leader_fate = sc.faults.fate(0, me, k, t);
            if let Fate::Deliver(s) = leader_fate {
                if s != k {
                    sc.leader.state(sc.timing.t(s), &mut x0_delayed[..n.max(2)]);
                }
            }
            links[j].resolve_into(
                policy,
                |_, src| {
                    let fate = if src == 0 {
                        leader_fate
                    } else {
                        sc.faults.fate(src, me, k, t)
                    };
                    match fate {
                        Fate::Deliver(s) if src == 0 => {
                            Arrival::Delivered(s, if s == k { &x0[..n] } else { &x0_delayed[..n] })
                        }
                        Fate::Deliver(s) => {
                            let xs: &[f64] = if s == k {
                                &x
                            } else {
                                &hist[hist.len() - 1 - (k - s) as usize]
                            };
                            let i = (src - 1) as usize * n;
                            Arrival::Delivered(s, &xs[i..i + n])
                        }
                        Fate::Lost => Arrival::Down,
                    }
                },
                &mut resolved,
            );
            if !resolved.down.is_empty() {
                dropped.push((k, j, resolved.down.clone()));
            }
            let xj = &x[j * n..j * n + n];
            let s = ctrls[j].step(&links[j].inputs(xj));
            rec.follower((k, t, j), xj, s);
            u[j] = s.u;
        }
        if rec.end(k) {
            break;
        }
        sc.plant.rk4_step_all(t, dt, &mut x, &u);
        for c in ctrls.iter_mut() {
            c.advance(dt);
        }
    }
    let mut r = rec.finish(layout);
    r.dropped = dropped;
    r
}

/// The closed loop as one ODE: per follower [x (n), zeta (n-1), chi_hat (n)].
struct ClosedLoop<'a> {
    sc: &'a Scenario,
    configs: Vec<crate::control::controller::ControllerConfig>,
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

    /// Every controller on graph `g` (a switch).
    fn rewire(&mut self, g: &crate::control::graph::Graph) {
        for (j, c) in self.configs.iter_mut().enumerate() {
            c.rewire(g, j);
            self.nbuf[j] = vec![0.0; c.neighbours.len() * self.sc.n];
            self.active[j] = vec![true; c.neighbours.len()];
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
            self.sc
                .plant
                .deriv(j, t, &state[j * b..j * b + n], s.u, &tau, &mut o[..n]);
            o[n..2 * n - 1].copy_from_slice(&s.zeta_dot);
            o[2 * n - 1..].copy_from_slice(&s.chi_hat_dot);
        }
    }
}

fn run_coupled(sc: &Scenario, opts: &RunOptions) -> RunResult {
    let (nf, n, dt) = (sc.followers(), sc.n, sc.dt);
    let layout = RowLayout::new(nf, n);
    let mut rec = Recorder::new(sc, opts, layout);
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
    let mut interval = 0;
    for k in 0..=sc.steps {
        let t = k as f64 * dt;
        if sc.graphs.interval(k) != interval {
            interval = sc.graphs.interval(k);
            cl.rewire(&sc.graphs.graphs[interval]);
        }
        cl.evaluate(t, &mut state, false);
        rec.begin(k, t, sc.leader.output(t));
        for j in 0..nf {
            rec.follower((k, t, j), &state[j * b..j * b + n], &cl.signals[j]);
        }
        if rec.end(k) {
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
    rec.finish(layout)
}
