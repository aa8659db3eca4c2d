//! Scenario files (TOML): parsing, `--set KEY=VALUE` overrides and validation. Every error
//! names the field and the rule it breaks.
//!
//! Layer: imports `bounds`, `error`, `control` and `plant`.

use crate::bounds::MAX_RULES;
use crate::control::controller::ControllerConfig;
use crate::control::faults::{FaultPlan, FaultSpec, LinkPolicy};
use crate::control::fuzzy::FuzzyBasis;
use crate::control::graph::{Graph, GraphSchedule};
use crate::control::law::{LawKind, LawParams};
use crate::error::FieldError;
use crate::plant::PlantModel;
use leader::Trajectory;
pub use mas_node::timing::{Mode, TimingSpec};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The paper's example, the default scenario (same file as `launch_scripts/scenarios/paper.toml`).
pub const PAPER_TOML: &str = include_str!("../../../launch_scripts/scenarios/paper.toml");

// ---------------------------------------------------------------- file format

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    pub graph: GraphSpec,
    #[serde(default)]
    pub leader: Trajectory,
    pub plant: PlantModel,
    pub initial: InitialSpec,
    pub controller: ControllerSpec,
    pub timing: TimingSpec,
    #[serde(default)]
    pub simulation: SimulationSpec,
    /// Scheduled link faults.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultSpec>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSpec {
    /// The graph from t = 0 on.
    pub adjacency: Vec<Vec<f64>>,
    pub leader: Vec<f64>,
    /// Later graphs, each from its time `at` on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switch: Vec<SwitchSpec>,
    /// With switches: the sequence (this graph, then the switches) repeats every `period` s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period: Option<f64>,
}

/// `[[graph.switch]]`: from time `at` on, these adjacency and leader weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchSpec {
    pub at: f64,
    pub adjacency: Vec<Vec<f64>>,
    pub leader: Vec<f64>,
}

impl GraphSpec {
    /// The graphs and their first steps, each checked; an error names the switch and, for a
    /// follower the leader cannot reach, the interval.
    pub fn resolve(&self, dt: f64) -> Result<GraphSchedule, FieldError> {
        let g0 = Graph::from_rows(&self.adjacency, &self.leader).map_err(|e| self.in_interval(e, None))?;
        let nf = g0.len();
        let mut graphs = vec![g0];
        let mut starts = vec![0u64];
        let period = match self.period {
            None => None,
            Some(p) => {
                let field = "graph.period";
                positive(field, p)?;
                if self.switch.is_empty() {
                    return Err(FieldError::new(field, "needs at least one [[graph.switch]] to repeat"));
                }
                Some(steps_of(field, p, dt)?)
            }
        };
        for (i, sw) in self.switch.iter().enumerate() {
            let field = format!("graph.switch[{i}]");
            positive(&format!("{field}.at"), sw.at)?;
            let k = steps_of(&format!("{field}.at"), sw.at, dt)?;
            let prev = *starts.last().unwrap_or(&0);
            if k <= prev {
                return Err(FieldError::new(
                    format!("{field}.at"),
                    format!(
                        "switch times must increase: {} s is not after the previous graph's start {} s",
                        sw.at,
                        prev as f64 * dt
                    ),
                ));
            }
            if let Some(p) = period.filter(|&p| k >= p) {
                return Err(FieldError::new(
                    format!("{field}.at"),
                    format!(
                        "must be before graph.period = {} s (the sequence repeats from there), got {}",
                        p as f64 * dt,
                        sw.at
                    ),
                ));
            }
            let g = Graph::from_rows(&sw.adjacency, &sw.leader).map_err(|e| self.in_interval(e, Some(i)))?;
            if g.len() != nf {
                return Err(FieldError::new(
                    format!("{field}.adjacency"),
                    format!(
                        "must have {nf} rows (the followers of graph.adjacency), got {}",
                        g.len()
                    ),
                ));
            }
            graphs.push(g);
            starts.push(k);
        }
        Ok(GraphSchedule { graphs, starts, period })
    }

    /// A graph error of interval `i` (None: the first), its field under `graph.switch[i]` and
    /// a missing path with the interval's times.
    fn in_interval(&self, e: FieldError, i: Option<usize>) -> FieldError {
        if self.switch.is_empty() {
            return e;
        }
        let from = i.map_or(0.0, |i| self.switch[i].at);
        let to = match self.switch.get(i.map_or(0, |i| i + 1)) {
            Some(next) => format!("{} s", next.at),
            None => self.period.map_or("the end".to_string(), |p| format!("{p} s")),
        };
        let field = match i {
            Some(i) => e.field.replacen("graph", &format!("graph.switch[{i}]"), 1),
            None => e.field,
        };
        let again = self
            .period
            .map_or(String::new(), |p| format!(" (and again every {p} s)"));
        if e.message.contains("no directed path") {
            FieldError::new(
                field,
                format!("in the interval from {from} s to {to}{again}: {}", e.message),
            )
        } else {
            FieldError::new(field, e.message)
        }
    }
}

/// A time as a whole number of steps of dt.
fn steps_of(field: &str, t: f64, dt: f64) -> Result<u64, FieldError> {
    let k = (t / dt).round();
    if (k * dt - t).abs() > 1e-9 * t.max(1.0) {
        return Err(FieldError::new(
            field,
            format!("must be a whole number of steps of timing.dt = {dt}, got {t}"),
        ));
    }
    Ok(k as u64)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// x_j(0), one row per follower.
    pub x: Vec<Vec<f64>>,
    #[serde(default)]
    pub chi_hat: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    #[serde(default = "default_kind")]
    pub kind: LawKind,
    #[serde(rename = "T")]
    pub t_pred: f64,
    /// "k1/k2".
    pub nu: String,
    pub omega: f64,
    pub varpi: f64,
    #[serde(default)]
    pub k2: Option<f64>,
    #[serde(default)]
    pub fuzzy: FuzzySpec,
    /// What a follower does with an in-link that delivers nothing: "hold" or "disconnect".
    #[serde(default)]
    pub link_policy: LinkPolicy,
}

fn default_kind() -> LawKind {
    LawKind::Proposed
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuzzySpec {
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    pub width: f64,
}

impl Default for FuzzySpec {
    fn default() -> Self {
        FuzzySpec {
            lo: -5.0,
            hi: 5.0,
            count: 11,
            width: 2.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// A run is declared divergent once any |state| exceeds this.
    #[serde(default = "default_bound")]
    pub divergence_bound: f64,
}

fn default_bound() -> f64 {
    1e6
}

impl Default for SimulationSpec {
    fn default() -> Self {
        SimulationSpec {
            divergence_bound: default_bound(),
        }
    }
}

// ---------------------------------------------------------------- errors

#[derive(Debug)]
pub enum ScenarioError {
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// TOML syntax, or a value of the wrong type / an unknown key.
    Parse {
        source: String,
        message: String,
    },
    /// A `--set` argument that cannot be applied.
    Set {
        arg: String,
        message: String,
    },
    /// A value that breaks a rule.
    Field {
        source: String,
        error: FieldError,
    },
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Io { path, error } => {
                write!(f, "cannot read scenario {}: {error}", path.display())
            }
            ScenarioError::Parse { source, message } => write!(f, "scenario {source}: {message}"),
            ScenarioError::Set { arg, message } => write!(f, "--set {arg}: {message}"),
            ScenarioError::Field { source, error } => write!(f, "scenario {source}: {error}"),
        }
    }
}

impl std::error::Error for ScenarioError {}

impl ScenarioError {
    /// The field the error is about, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Field { error, .. } => Some(&error.field),
            _ => None,
        }
    }
}

// ---------------------------------------------------------------- resolved scenario

/// nu = k1/k2 as written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NuFraction {
    pub k1: u64,
    pub k2: u64,
}

impl NuFraction {
    pub fn value(&self) -> f64 {
        self.k1 as f64 / self.k2 as f64
    }

    /// Parses "k1/k2" and checks k1 even, k2 odd, k1/k2 in (0, 1/e).
    pub fn parse(s: &str) -> Result<NuFraction, FieldError> {
        let bad = |m: String| FieldError::new("controller.nu", m);
        let (a, b) = s.split_once('/').ok_or_else(|| {
            bad(format!(
                "must be a fraction \"k1/k2\" (k1 even, k2 odd, e.g. \"16/121\"), got \"{s}\""
            ))
        })?;
        let parse = |t: &str, what: &str| {
            t.trim().parse::<u64>().map_err(|_| {
                bad(format!(
                    "{what} in \"{s}\" must be a positive integer, got \"{}\"",
                    t.trim()
                ))
            })
        };
        let (k1, k2) = (parse(a, "k1")?, parse(b, "k2")?);
        if k1 == 0 || k2 == 0 {
            return Err(bad(format!("k1 and k2 must be positive, got \"{s}\"")));
        }
        if k1 % 2 != 0 || k2 % 2 != 1 {
            return Err(bad(format!(
                "k1 must be even and k2 odd so that 1 ± nu are ratios of odd integers (Section 4), got {k1}/{k2}"
            )));
        }
        let nu = k1 as f64 / k2 as f64;
        let e_inv = (-1f64).exp();
        if nu >= e_inv {
            return Err(bad(format!(
                "must lie in (0, 1/e) = (0, {e_inv:.6}) (Lemma 2.7), got {k1}/{k2} = {nu}"
            )));
        }
        Ok(NuFraction { k1, k2 })
    }
}

impl fmt::Display for NuFraction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.k1, self.k2)
    }
}

/// A validated scenario, ready to run.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Where it came from ("paper (built-in)" or a path), for messages.
    pub source: String,
    /// The scenario's `name`, else its source.
    pub name: String,
    /// The file as written (with `--set`s applied): for records only; runtime code reads the
    /// resolved values below.
    file: ScenarioFile,
    /// The graph from t = 0 on (`graphs.graphs[0]`).
    pub graph: Graph,
    /// The graph at every step (one interval unless it switches).
    pub graphs: GraphSchedule,
    pub leader: Trajectory,
    pub plant: PlantModel,
    pub law: LawParams,
    /// Predefined time T [s] (the gains of `law` follow from it).
    pub t_pred: f64,
    pub nu: NuFraction,
    /// K2 as given (None: Lemma 2.4's value).
    pub k2: Option<f64>,
    /// What a follower does with an in-link that delivers nothing.
    pub link_policy: LinkPolicy,
    pub fuzzy: FuzzyBasis,
    /// Order n of every follower.
    pub n: usize,
    pub x0: Vec<Vec<f64>>,
    pub chi_hat0: f64,
    pub dt: f64,
    pub t_end: f64,
    /// Number of steps K: rows k = 0..=K with t_k = k dt.
    pub steps: u64,
    pub timing: TimingSpec,
    pub divergence_bound: f64,
    pub faults: FaultPlan,
}

fn positive(field: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("must be a finite number > 0, got {v}")))
    }
}

impl Scenario {
    /// Loads `path` (or the built-in paper scenario) and applies `sets` ("key.path=value").
    pub fn load(path: Option<&Path>, sets: &[String]) -> Result<Scenario, ScenarioError> {
        let (source, text) = match path {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|error| ScenarioError::Io {
                    path: p.to_path_buf(),
                    error,
                })?;
                (p.display().to_string(), text)
            }
            None => ("paper (built-in)".to_string(), PAPER_TOML.to_string()),
        };
        Self::from_toml(&source, &text, sets)
    }

    /// Parses TOML text, applies overrides and validates.
    pub fn from_toml(source: &str, text: &str, sets: &[String]) -> Result<Scenario, ScenarioError> {
        let hint_for = |path: &str| {
            if path == "controller.nu" {
                " (write nu as a fraction string, e.g. nu = \"16/121\")"
            } else {
                ""
            }
        };
        let file: ScenarioFile = if sets.is_empty() {
            // straight from the text, so errors carry line and column
            serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
                let path = e.path().to_string();
                let inner = e.into_inner().to_string();
                let inner = inner.trim_end();
                let message = if path == "." || path.is_empty() {
                    inner.to_string()
                } else {
                    format!("{path}: {inner}{}", hint_for(&path))
                };
                ScenarioError::Parse {
                    source: source.into(),
                    message,
                }
            })?
        } else {
            let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| ScenarioError::Parse {
                source: source.into(),
                message: e.to_string(),
            })?;
            for arg in sets {
                apply_set(&mut table, arg)?;
            }
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let path = e.path().to_string();
                let inner = e.into_inner().to_string();
                // toml appends "in `table`" lines; the path already says where.
                let inner = inner.lines().next().unwrap_or_default().to_string();
                ScenarioError::Parse {
                    source: source.into(),
                    message: format!("{path}: {}{}", inner.trim_end(), hint_for(&path)),
                }
            })?
        };
        Self::resolve(source, file).map_err(|error| ScenarioError::Field {
            source: source.into(),
            error,
        })
    }

    /// Validates a parsed file and builds the run's objects.
    pub fn resolve(source: &str, file: ScenarioFile) -> Result<Scenario, FieldError> {
        let c = &file.controller;
        let nu = NuFraction::parse(&c.nu)?;
        positive("controller.T", c.t_pred)?;
        positive("controller.omega", c.omega)?;
        positive("controller.varpi", c.varpi)?;
        if let Some(k2) = c.k2 {
            positive("controller.k2", k2)?;
        }
        let f = &c.fuzzy;
        if !(1..=MAX_RULES).contains(&f.count) {
            return Err(FieldError::new(
                "controller.fuzzy.count",
                format!("must be in 1..={MAX_RULES}, got {}", f.count),
            ));
        }
        positive("controller.fuzzy.width", f.width)?;
        if !f.lo.is_finite() || !f.hi.is_finite() || f.lo > f.hi || (f.lo == f.hi && f.count > 1) {
            return Err(FieldError::new(
                "controller.fuzzy.lo",
                format!(
                    "must be finite with lo < hi (lo = hi only for count = 1), got lo = {}, hi = {}",
                    f.lo, f.hi
                ),
            ));
        }
        let t = &file.timing;
        t.validate()
            .map_err(|(field, message)| FieldError::new(field, message))?;
        if t.dt >= c.t_pred {
            return Err(FieldError::new(
                "timing.dt",
                format!(
                    "must be smaller than the predefined time controller.T = {}, got {}",
                    c.t_pred, t.dt
                ),
            ));
        }
        positive("simulation.divergence_bound", file.simulation.divergence_bound)?;

        let graphs = file.graph.resolve(t.dt)?;
        let graph = graphs.graphs[0].clone();
        let faults = FaultPlan::new(&file.faults, &graphs.union())?;
        let nf = graph.len();
        for topic in t.wait_for_subscribers.keys() {
            let agent = mas_msgs::topics::TopicId::parse(topic).and_then(|id| id.follower());
            if agent.is_some_and(|j| j as usize > nf) {
                return Err(FieldError::new(
                    format!("timing.wait_for_subscribers.\"{topic}\""),
                    format!("names follower {} of a run with N = {nf} followers", agent.unwrap_or(0)),
                ));
            }
        }
        let mut plant = file.plant.clone();
        plant.prepare(nf)?;
        let plant = plant;
        let n = file.plant.order();
        file.leader
            .validate_order(n)
            .map_err(|e| FieldError::new(format!("leader.{}", e.field), e.message))?;
        let x0 = &file.initial.x;
        if x0.len() != nf {
            return Err(FieldError::new(
                "initial.x",
                format!(
                    "must have one row per follower (N = {nf} from graph.adjacency), got {} rows",
                    x0.len()
                ),
            ));
        }
        for (j, row) in x0.iter().enumerate() {
            if row.len() != n {
                return Err(FieldError::new(
                    format!("initial.x[{j}]"),
                    format!(
                        "must have n = {n} entries (plant model {} has order {n}), got {}",
                        file.plant.name(),
                        row.len()
                    ),
                ));
            }
            if let Some(i) = row.iter().position(|v| !v.is_finite()) {
                return Err(FieldError::new(
                    format!("initial.x[{j}][{i}]"),
                    format!("must be finite, got {}", row[i]),
                ));
            }
            plant.check_initial(j, row)?;
        }
        let chi0 = file.initial.chi_hat;
        if !chi0.is_finite() || chi0 < 0.0 {
            return Err(FieldError::new(
                "initial.chi_hat",
                format!("must be finite and >= 0 (Lemma 2.6), got {chi0}"),
            ));
        }
        let law = LawParams::new(c.kind, c.t_pred, nu.value(), n, c.omega, c.varpi, c.k2);
        Ok(Scenario {
            source: source.to_string(),
            name: file.name.clone().unwrap_or_else(|| source.to_string()),
            t_pred: c.t_pred,
            k2: c.k2,
            link_policy: c.link_policy,
            graph,
            graphs,
            leader: file.leader.clone(),
            plant: plant.clone(),
            law,
            nu,
            fuzzy: FuzzyBasis::new(f.lo, f.hi, f.count, f.width),
            n,
            x0: x0.clone(),
            chi_hat0: chi0,
            dt: t.dt,
            t_end: t.t_end,
            steps: t.steps(),
            timing: t.clone(),
            divergence_bound: file.simulation.divergence_bound,
            faults,
            file,
        })
    }

    /// Number of followers N.
    pub fn followers(&self) -> usize {
        self.graph.len()
    }

    /// Predefined time T.
    pub fn t_pred(&self) -> f64 {
        self.t_pred
    }

    /// The file as written, with `--set`s applied (for `mas resolve` and summary.json).
    pub fn as_written(&self) -> &ScenarioFile {
        &self.file
    }

    /// The law with T, nu, omega and varpi changed (a follower's live parameters).
    pub fn law_with(&self, t_pred: f64, nu: f64, omega: f64, varpi: f64) -> LawParams {
        LawParams::new(self.law.kind, t_pred, nu, self.n, omega, varpi, self.k2)
    }

    /// Follower j's (0-based) controller configuration.
    pub fn controller_config(&self, j: usize) -> ControllerConfig {
        ControllerConfig {
            law: self.law,
            fuzzy: self.fuzzy.clone(),
            n: self.n,
            neighbours: self.graph.in_neighbours(j),
            b: self.graph.b[j],
            chi_hat0: self.chi_hat0,
        }
    }

    /// The same scenario with another step (for convergence studies).
    pub fn with_dt(&self, dt: f64) -> Result<Scenario, FieldError> {
        let mut file = self.file.clone();
        file.timing.dt = dt;
        Scenario::resolve(&self.source, file)
    }

    /// The same scenario with other initial states.
    pub fn with_initial(&self, x0: Vec<Vec<f64>>) -> Result<Scenario, FieldError> {
        let mut file = self.file.clone();
        file.initial.x = x0;
        Scenario::resolve(&self.source, file)
    }
}

/// The graph of a generated scenario ([`generated`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topology {
    /// 1 hears the leader, j hears j-1 (weight 1) and j-2 (weight 0.5).
    Chain,
    /// 1 hears the leader and N, j hears j-1: a directed cycle.
    Ring,
    /// 1 hears the leader, every other follower hears 1.
    Star,
    /// Seeded: follower j (in a shuffled order) hears one earlier follower or the leader, so
    /// every follower has a path from the leader, plus each other link with probability 0.3;
    /// weights in [0.5, 1.5].
    Random,
}

impl Topology {
    pub fn parse(s: &str) -> Result<Topology, String> {
        match s {
            "chain" => Ok(Topology::Chain),
            "ring" => Ok(Topology::Ring),
            "star" => Ok(Topology::Star),
            "random" => Ok(Topology::Random),
            _ => Err(format!("--topology {s}: expected chain, ring, star or random")),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Topology::Chain => "chain",
            Topology::Ring => "ring",
            Topology::Star => "star",
            Topology::Random => "random",
        }
    }
}

/// splitmix64: the generator's seeded randomness (reproducible across platforms).
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// (a_jk, b_j) of a topology with `nf` followers.
pub fn topology(t: Topology, nf: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut a = vec![vec![0.0; nf]; nf];
    let mut b = vec![0.0; nf];
    b[0] = 1.0;
    match t {
        Topology::Chain => {
            for j in 1..nf {
                a[j][j - 1] = 1.0;
                if j >= 2 {
                    a[j][j - 2] = 0.5;
                }
            }
        }
        Topology::Ring => {
            for j in 1..nf {
                a[j][j - 1] = 1.0;
            }
            if nf > 1 {
                a[0][nf - 1] = 1.0;
            }
        }
        Topology::Star => {
            for row in a.iter_mut().skip(1) {
                row[0] = 1.0;
            }
        }
        Topology::Random => {
            let mut st = seed;
            let mut unit = || (splitmix(&mut st) >> 11) as f64 / (1u64 << 53) as f64;
            b[0] = 0.0;
            let mut order: Vec<usize> = (0..nf).collect();
            for i in (1..nf).rev() {
                let k = (unit() * (i + 1) as f64) as usize;
                order.swap(i, k.min(i));
            }
            for (pos, &j) in order.iter().enumerate() {
                // the first hears the leader; the others one earlier follower, or the leader
                let parent = (unit() * (pos + 1) as f64) as usize;
                if pos == 0 || parent == pos {
                    b[j] = 0.5 + unit();
                } else {
                    a[j][order[parent.min(pos - 1)]] = 0.5 + unit();
                }
            }
            for (j, row) in a.iter_mut().enumerate() {
                for (k, w) in row.iter_mut().enumerate() {
                    if j != k && *w == 0.0 && unit() < 0.3 {
                        *w = 0.5 + unit();
                    }
                }
            }
        }
    }
    (a, b)
}

/// A generated scenario: `nf` followers on `topology`, of order `n` (2: the paper's model
/// (5.1); 3: `strict3`; otherwise an integrator chain), initial states spread evenly on
/// [-1.5, 1.5] (for scale studies).
pub fn generated(t: Topology, nf: usize, n: usize, seed: u64, t_end: f64) -> String {
    let (a, b) = topology(t, nf, seed);
    let num = |v: f64| {
        if v == v.trunc() {
            format!("{v:.0}")
        } else {
            format!("{v:.3}")
        }
    };
    let rows: Vec<String> = a
        .iter()
        .map(|r| format!("  [{}],", r.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ")))
        .collect();
    let b: Vec<String> = b.iter().map(|v| num(*v)).collect();
    let x: Vec<String> = (0..nf)
        .map(|j| {
            let s = if nf > 1 { j as f64 / (nf - 1) as f64 } else { 0.5 };
            let mut x = vec![format!("{:.3}", -1.5 + 3.0 * s), format!("{:.3}", 1.0 - 2.0 * s)];
            x.resize(n, "0.0".into());
            format!("  [{}],", x.join(", "))
        })
        .collect();
    let (plant, what) = match n {
        2 => ("model = \"paper51\"".to_string(), "(5.1)"),
        3 => ("model = \"strict3\"".to_string(), "strict3"),
        _ => (format!("model = \"chain\"\norder = {n}"), "integrator chains"),
    };
    let seed_note = if t == Topology::Random {
        format!(", seed {seed}")
    } else {
        String::new()
    };
    format!(
        "# generated: {nf} followers of {what} on a {} graph{seed_note}\nname = \"{}{nf}\"\n\n[graph]\nadjacency = [\n{}\n]\nleader = [{}]\n\n\
         [plant]\n{plant}\n\n[initial]\nx = [\n{}\n]\n\n[controller]\nT = 2.0\nnu = \"16/121\"\nomega = 0.01\nvarpi = 100.0\n\n\
         [timing]\ndt = 1e-3\nt_end = {t_end}\n",
        t.name(),
        t.name(),
        rows.join("\n"),
        b.join(", "),
        x.join("\n")
    )
}

/// Applies one `key.path=value` to the raw table. The value is read as a TOML value
/// (`2`, `1e-4`, `"x"`, `[1, 2]`), and as a plain string when it is not one (`8/121`).
fn apply_set(table: &mut toml::Table, arg: &str) -> Result<(), ScenarioError> {
    let err = |m: String| ScenarioError::Set {
        arg: arg.to_string(),
        message: m,
    };
    let (key, raw) = arg
        .split_once('=')
        .ok_or_else(|| err("expected KEY=VALUE, e.g. controller.nu=8/121".into()))?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if key.is_empty() || parts.iter().any(|p| p.is_empty()) {
        return Err(err(format!("\"{key}\" is not a dotted key such as timing.dt")));
    }
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.trim().to_string()),
    };
    let mut cur = table;
    for (i, p) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(err(format!(
                    "{} is not a table, so it has no key {}",
                    parts[..=i].join("."),
                    parts[i + 1]
                )))
            }
        };
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests;
