//! The scenario file as written: its tables, each a serde type (unknown keys are errors), and
//! the graph's resolution into a schedule. Every key is in the reference (`reference.rs`).

use crate::control::faults::{FaultSpec, LinkPolicy};
use crate::control::graph::{Graph, GraphSchedule};
use crate::control::law::LawKind;
use crate::error::FieldError;
use crate::plant::PlantModel;
use leader::Trajectory;
use mas_node::timing::TimingSpec;
use serde::{Deserialize, Serialize};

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

pub(super) fn positive(field: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("must be a finite number > 0, got {v}")))
    }
}
