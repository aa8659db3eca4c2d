//! Rows of a distributed run, built from the parts as they arrive (pure): every step of every
//! follower stored exactly once, what never arrived reported as missing.
//!
//! Layer: protocol.

use crate::record::{Divergence, Metrics, Quantity, RowLayout, RunResult};
use crate::scenario::Scenario;
use mas_msgs::validate::Rejections;
use mas_msgs::validate::{validate_agent_state, validate_controller_state, ControllerDims, Expect};
use mas_msgs::{topics, AgentState, ControllerState};
use serde::Serialize;

/// Which part of a row a message fills.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum Part {
    Leader,
    Measurement(usize),
    ControllerState(usize),
}

impl Part {
    pub fn topic(&self) -> String {
        self.topic_id().name()
    }

    /// The topic the part comes on.
    pub fn topic_id(&self) -> topics::TopicId {
        match self {
            Part::Leader => topics::TopicId::LeaderState,
            Part::Measurement(j) => topics::TopicId::FollowerMeasurement(*j as u32 + 1),
            Part::ControllerState(j) => topics::TopicId::FollowerControllerState(*j as u32 + 1),
        }
    }
}

/// Samples that never arrived, for one topic.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Missing {
    pub topic: String,
    /// Agent the samples belong to (0 = leader).
    pub agent: u32,
    pub count: u64,
    /// Missing steps as inclusive ranges.
    pub steps: Vec<(u64, u64)>,
}

/// Builds rows from the parts as they arrive (pure).
#[derive(Debug)]
pub struct Assembler {
    pub layout: RowLayout,
    pub columns: Vec<String>,
    nf: usize,
    n: usize,
    last: u64,
    rows: Vec<f64>,
    parts_in: Vec<u16>,
    /// Rows whose every part is in: `all_complete` without a scan of the run per message.
    rows_complete: usize,
    seen: Vec<Vec<bool>>,
    pub duplicates: u64,
    pub rejections: Rejections,
    /// (step, follower 0-based, dropped in-links) for every step that had any.
    pub dropped: Vec<(u64, usize, Vec<u32>)>,
    pub deadline_misses: Vec<u64>,
    max_abs: f64,
}

impl Assembler {
    pub fn new(sc: &Scenario) -> Self {
        let (nf, n, last) = (sc.followers(), sc.n, sc.steps);
        let layout = RowLayout::new(nf, n);
        let columns = layout.names();
        let w = layout.width();
        let mut rows = vec![f64::NAN; (last as usize + 1) * w];
        for k in 0..=last {
            rows[k as usize * w] = sc.timing.t(k);
        }
        Assembler {
            layout,
            columns,
            nf,
            n,
            last,
            rows,
            parts_in: vec![0; last as usize + 1],
            rows_complete: 0,
            seen: vec![vec![false; last as usize + 1]; 1 + 2 * nf],
            duplicates: 0,
            rejections: Rejections::default(),
            dropped: Vec::new(),
            deadline_misses: vec![0; nf],
            // the plant's bound on u; states and signals of a run that did not diverge are far below
            max_abs: sc.divergence_bound.max(crate::bounds::MAX_ABS_U),
        }
    }

    fn width(&self) -> usize {
        self.layout.width()
    }

    fn parts_per_row(&self) -> u16 {
        (1 + 2 * self.nf) as u16
    }

    fn slot(&self, p: Part) -> usize {
        match p {
            Part::Leader => 0,
            Part::Measurement(j) => 1 + j,
            Part::ControllerState(j) => 1 + self.nf + j,
        }
    }

    /// Marks (part, step) as received; false for a duplicate. `step` was validated to be in
    /// the run ([`Self::expect`]).
    fn claim(&mut self, p: Part, step: u64) -> bool {
        let s = self.slot(p);
        if self.seen[s][step as usize] {
            self.duplicates += 1;
            self.rejections
                .reject_other(&p.topic(), "duplicate step (the first sample is kept)");
            return false;
        }
        self.seen[s][step as usize] = true;
        self.count_part(step);
        true
    }

    fn count_part(&mut self, k: u64) {
        self.parts_in[k as usize] += 1;
        if self.parts_in[k as usize] == self.parts_per_row() {
            self.rows_complete += 1;
        }
    }

    /// What every message must satisfy: agent `agent`, values bounded, step in the run.
    fn expect(&self, agent: u32) -> Expect {
        Expect::new().agent(agent).max_abs(self.max_abs).last_step(self.last)
    }

    /// Where quantity q of follower j starts in the row buffer at step k.
    fn cell(&self, k: u64, q: Quantity, j: usize) -> usize {
        k as usize * self.width() + self.layout.cells(q, j).start
    }

    pub fn offer_leader(&mut self, m: &AgentState) -> bool {
        // x_0 = (y_0, ..., y_0^(n-1)): only y_0 is recorded, but a sample of another length is
        // not the leader's (seen: a flood's 1-entry [0.5] taken as y_0 at step 1)
        if let Err(e) = validate_agent_state(m, &self.expect(0).dim(self.n)) {
            self.rejections.reject(topics::LEADER_STATE, &e);
            return false;
        }
        if !self.claim(Part::Leader, m.step) {
            return false;
        }
        let w = self.width();
        self.rows[m.step as usize * w + RowLayout::Y0] = m.x[0];
        true
    }

    pub fn offer_measurement(&mut self, j: usize, m: &AgentState) -> bool {
        let p = Part::Measurement(j);
        if let Err(e) = validate_agent_state(m, &self.expect(j as u32 + 1).dim(self.n)) {
            self.rejections.reject(&p.topic(), &e);
            return false;
        }
        if !self.claim(p, m.step) {
            return false;
        }
        let b = self.cell(m.step, Quantity::X, j);
        self.rows[b..b + self.n].copy_from_slice(&m.x);
        true
    }

    pub fn offer_controller_state(&mut self, j: usize, m: &ControllerState) -> bool {
        let p = Part::ControllerState(j);
        let n = self.n;
        let dims = ControllerDims {
            z: Some(n),
            alpha: Some(n - 1),
            zeta: Some(n - 1),
            chi_hat: Some(n),
        };
        if let Err(e) = validate_controller_state(m, &self.expect(j as u32 + 1), &dims) {
            self.rejections.reject(&p.topic(), &e);
            return false;
        }
        if !self.claim(p, m.step) {
            return false;
        }
        for (q, v) in [
            (Quantity::Z, &m.z),
            (Quantity::Alpha, &m.alpha),
            (Quantity::Zeta, &m.zeta),
            (Quantity::ChiHat, &m.chi_hat),
        ] {
            let b = self.cell(m.step, q, j);
            self.rows[b..b + v.len()].copy_from_slice(v);
        }
        let b = self.cell(m.step, Quantity::U, j);
        self.rows[b] = m.u;
        if !m.dropped_links.is_empty() {
            self.dropped.push((m.step, j, m.dropped_links.clone()));
        }
        self.deadline_misses[j] = self.deadline_misses[j].max(m.deadline_misses);
        true
    }

    /// Puts back row k as an earlier recorder wrote it (empty cells = None): every part whose
    /// cells are all there counts as received.
    pub fn restore_row(&mut self, k: u64, cells: &[Option<f64>]) -> Result<(), String> {
        if k > self.last || cells.len() != self.width() {
            return Err(format!(
                "row {k}: expected step <= {} and {} cells, got {}",
                self.last,
                self.width(),
                cells.len()
            ));
        }
        let w = self.width();
        for (i, c) in cells.iter().enumerate().skip(1) {
            self.rows[k as usize * w + i] = c.unwrap_or(f64::NAN);
        }
        let mut parts = Vec::new();
        if cells[RowLayout::Y0].is_some() {
            parts.push(Part::Leader);
        }
        for j in 0..self.nf {
            let (f, x) = (self.layout.follower(j), self.layout.cells(Quantity::X, j));
            if cells[x.clone()].iter().all(|c| c.is_some()) {
                parts.push(Part::Measurement(j));
            }
            if cells[x.end..f.end].iter().all(|c| c.is_some()) {
                parts.push(Part::ControllerState(j));
            }
        }
        for p in parts {
            let s = self.slot(p);
            if !self.seen[s][k as usize] {
                self.seen[s][k as usize] = true;
                self.count_part(k);
            }
        }
        Ok(())
    }

    /// Whether part `p` of step k is in.
    pub fn has(&self, p: Part, k: u64) -> bool {
        self.seen[self.slot(p)].get(k as usize).copied().unwrap_or(false)
    }

    pub fn complete(&self, k: u64) -> bool {
        self.parts_in
            .get(k as usize)
            .is_some_and(|c| *c == self.parts_per_row())
    }

    pub fn all_complete(&self) -> bool {
        self.rows_complete == self.parts_in.len()
    }

    pub fn row(&self, k: u64) -> &[f64] {
        let w = self.width();
        &self.rows[k as usize * w..(k as usize + 1) * w]
    }

    pub fn last(&self) -> u64 {
        self.last
    }

    /// What never arrived, per topic.
    pub fn missing(&self) -> Vec<Missing> {
        let mut parts = vec![Part::Leader];
        parts.extend((0..self.nf).map(Part::Measurement));
        parts.extend((0..self.nf).map(Part::ControllerState));
        let mut out = Vec::new();
        for p in parts {
            let seen = &self.seen[self.slot(p)];
            let mut ranges: Vec<(u64, u64)> = Vec::new();
            for (k, s) in seen.iter().enumerate() {
                if !s {
                    match ranges.last_mut() {
                        Some((_, b)) if *b + 1 == k as u64 => *b = k as u64,
                        _ => ranges.push((k as u64, k as u64)),
                    }
                }
            }
            if !ranges.is_empty() {
                let agent = match p {
                    Part::Leader => 0,
                    Part::Measurement(j) | Part::ControllerState(j) => j as u32 + 1,
                };
                let count = ranges.iter().map(|(a, b)| b - a + 1).sum();
                out.push(Missing {
                    topic: p.topic(),
                    agent,
                    count,
                    steps: ranges,
                });
            }
        }
        out
    }

    /// The first step and follower whose recorded values diverged, by the simulator's check
    /// ([`Divergence::check_x`], then [`Divergence::check_signals`]) on the parts that arrived.
    pub fn divergence(&self, sc: &Scenario) -> Option<Divergence> {
        let (l, bound) = (self.layout, sc.divergence_bound);
        for k in 0..=self.last {
            let r = self.row(k);
            for j in 0..self.nf {
                let cells = |q| &r[l.cells(q, j)];
                let x = self.seen[self.slot(Part::Measurement(j))][k as usize]
                    .then(|| Divergence::check_x(bound, cells(Quantity::X)))
                    .flatten();
                let reason = x.or_else(|| {
                    self.seen[self.slot(Part::ControllerState(j))][k as usize]
                        .then(|| {
                            Divergence::check_signals(
                                bound,
                                cells(Quantity::U)[0],
                                cells(Quantity::Zeta),
                                cells(Quantity::ChiHat),
                                cells(Quantity::Alpha),
                            )
                        })
                        .flatten()
                });
                if let Some(reason) = reason {
                    return Some(Divergence {
                        agent: j + 1,
                        time_s: sc.timing.t(k),
                        step: k,
                        reason,
                    });
                }
            }
        }
        None
    }

    /// The recorded run as the simulator reports it: metrics skip missing samples and, as in
    /// `mas simulate`, stop at a divergence, after which nothing counts as settled.
    pub fn result(&self, sc: &Scenario) -> RunResult {
        let mut m = Metrics::new(self.nf, sc.law.nu, sc.t_pred(), sc.dt);
        let l = self.layout;
        let divergence = self.divergence(sc);
        let end = divergence.as_ref().map_or(self.last, |d| d.step);
        for k in 0..=end {
            let r = self.row(k);
            for j in 0..self.nf {
                let (z1, u) = (r[l.col(Quantity::Z, j, 1)], r[l.col(Quantity::U, j, 1)]);
                if z1.is_finite() && u.is_finite() {
                    m.observe(k, j, z1, u);
                }
            }
        }
        RunResult {
            layout: self.layout,
            columns: self.columns.clone(),
            rows: self.rows.clone(),
            summary: m.summary(divergence.is_none()),
            steps_computed: divergence.as_ref().map_or(self.last + 1, |d| d.step),
            divergence,
            dropped: self.dropped.clone(),
        }
    }
}
