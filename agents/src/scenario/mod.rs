//! Scenario files (TOML): parsing, `--set KEY=VALUE` overrides and validation. Every error
//! names the field and the rule it breaks.
//!
//! The file's tables are in `file.rs`, generated scenarios in `generate.rs`, the reference of
//! every key (`mas scenario-reference`) in `reference.rs`.
//!
//! Layer: imports `bounds`, `error`, `control` and `plant`.

mod file;
mod generate;
pub mod reference;

pub use file::{ControllerSpec, FuzzySpec, GraphSpec, InitialSpec, ScenarioFile, SimulationSpec, SwitchSpec};
pub use generate::{generated, leader_share, topology, weights_for_convergence, Topology};
pub use mas_node::timing::{Mode, TimingSpec};

use crate::bounds::MAX_RULES;
use crate::control::controller::ControllerConfig;
use crate::control::faults::{FaultPlan, LinkPolicy};
use crate::control::fuzzy::FuzzyBasis;
use crate::control::graph::{Graph, GraphSchedule};
use crate::control::law::LawParams;
use crate::error::FieldError;
use crate::plant::PlantModel;
use file::positive;
use leader::Trajectory;
use std::fmt;
use std::path::{Path, PathBuf};

/// The paper's example, the default scenario (same file as `launch_scripts/scenarios/paper.toml`).
pub const PAPER_TOML: &str = include_str!("../../../launch_scripts/scenarios/paper.toml");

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
