//! The reference against the types: a fully populated scenario of every plant model, serialized
//! with serde, holds exactly the keys the reference names; the parser takes it back; every
//! default written as a value is the parser's; every variant of every enum is allowed.

use super::*;
use crate::control::faults::{FaultSpec, LinkPolicy};
use crate::control::law::LawKind;
use crate::plant::expr::{ExprPlant, ExprSpec, Override, Param};
use crate::plant::PlantModel;
use crate::scenario::{ControllerSpec, FuzzySpec, GraphSpec, InitialSpec, ScenarioFile, SimulationSpec, SwitchSpec};
use leader::{LeaderExpr, Term, Trajectory, Wave};
use mas_msgs::qos::QosKind;
use mas_node::timing::{Mode, OnAbsent, TimingSpec};
use std::collections::{BTreeMap, BTreeSet};

/// The plant models, every field set (a struct literal: a new field must be written here).
fn plants() -> Vec<PlantModel> {
    let expr = ExprSpec {
        f: vec!["c*x1".into(), "x2".into()],
        tau: vec!["d*sin(t)".into(), "0".into()],
        params: BTreeMap::from([
            ("c".to_string(), Param::PerFollower(vec![1.0, 2.0])),
            ("d".to_string(), Param::All(0.5)),
        ]),
        overrides: vec![Override {
            followers: vec![2],
            f: vec!["x1".into(), "x2".into()],
        }],
    };
    let all = vec![
        PlantModel::Paper51 {
            c: vec![1.0, 1.1],
            disturbance: vec![0.25, 0.25],
        },
        PlantModel::Strict3 {
            c: vec![1.0, 1.1],
            disturbance: vec![0.1, 0.1, 0.1],
        },
        PlantModel::Chain { order: 3 },
        PlantModel::Expr(ExprPlant::from(expr)),
    ];
    for p in &all {
        // a new model must be added above
        match p {
            PlantModel::Paper51 { .. }
            | PlantModel::Strict3 { .. }
            | PlantModel::Chain { .. }
            | PlantModel::Expr(_) => {}
        }
    }
    all
}

/// A scenario with every optional key given, on `plant`.
fn populated(plant: PlantModel) -> ScenarioFile {
    ScenarioFile {
        name: Some("all".into()),
        description: Some("every key".into()),
        graph: GraphSpec {
            adjacency: vec![vec![0.0, 0.0], vec![1.0, 0.0]],
            leader: vec![1.0, 0.0],
            switch: vec![SwitchSpec {
                at: 1.0,
                adjacency: vec![vec![0.0, 0.0], vec![1.0, 0.0]],
                leader: vec![1.0, 1.0],
            }],
            period: Some(2.0),
        },
        leader: Trajectory {
            offset: 0.5,
            terms: vec![Term {
                kind: Wave::Sin,
                amplitude: 1.0,
                omega: 0.5,
                phase: 0.1,
            }],
            y0: Some(LeaderExpr::try_from("sin(t)".to_string()).unwrap()),
        },
        plant,
        initial: InitialSpec {
            x: vec![vec![0.0, 0.0], vec![1.0, 0.0]],
            chi_hat: 0.5,
        },
        controller: ControllerSpec {
            kind: LawKind::Baseline,
            t_pred: 2.0,
            nu: "16/121".into(),
            omega: 0.01,
            varpi: 100.0,
            k2: Some(0.3),
            fuzzy: FuzzySpec {
                lo: -4.0,
                hi: 4.0,
                count: 9,
                width: 1.0,
            },
            link_policy: LinkPolicy::Disconnect,
        },
        timing: TimingSpec {
            dt: 1e-3,
            t_end: 1.0,
            mode: Mode::Realtime,
            deadline_ms: 100.0,
            discovery_timeout_s: 10.0,
            qos: Some(QosKind::BestEffort),
            depth: 10,
            clock_period_s: 0.02,
            absent_after: 2,
            on_absent: OnAbsent::Hold,
            absent_timeout_s: 10.0,
            observer_wait_s: 1.0,
            wait_for_subscribers: BTreeMap::from([("/follower_1/state".to_string(), 1)]),
        },
        simulation: SimulationSpec { divergence_bound: 1e3 },
        faults: vec![FaultSpec {
            link: "1->2".into(),
            from: Some(0.1),
            until: Some(0.2),
            loss: Some(0.5),
            seed: Some(3),
            delay_steps: Some(4),
        }],
    }
}

/// The reference's path of a table's child `k` under `prefix`.
fn child(prefix: &str, k: &str) -> String {
    let wild = format!("{prefix}.<");
    match keys().find(|e| e.path.starts_with(&wild)) {
        Some(e) => e.path.to_string(),
        None if prefix.is_empty() => k.to_string(),
        None => format!("{prefix}.{k}"),
    }
}

/// Every key path of a serialized scenario, with its values (`[]` for arrays of tables).
fn walk(v: &toml::Value, prefix: &str, out: &mut BTreeMap<String, Vec<toml::Value>>) {
    match v {
        toml::Value::Table(t) if !keys().any(|e| e.path == prefix) => {
            for (k, v) in t {
                walk(v, &child(prefix, k), out);
            }
        }
        toml::Value::Array(a) if !a.is_empty() && a.iter().all(|e| e.is_table()) => {
            for e in a {
                walk(e, &format!("{prefix}[]"), out);
            }
        }
        leaf => out.entry(prefix.to_string()).or_default().push(leaf.clone()),
    }
}

fn paths_of(file: &ScenarioFile) -> BTreeMap<String, Vec<toml::Value>> {
    let mut out = BTreeMap::new();
    walk(
        &toml::Value::try_from(file).expect("a scenario serializes"),
        "",
        &mut out,
    );
    out
}

#[test]
fn every_key_of_a_populated_scenario_has_an_entry_and_every_entry_is_a_key() {
    let mut seen = BTreeSet::new();
    for plant in plants() {
        let file = populated(plant);
        // the parser takes back what serde wrote (unknown keys are errors)
        let text = toml::to_string(&file).unwrap();
        let back: ScenarioFile = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, file, "{text}");
        seen.extend(paths_of(&file).into_keys());
    }
    let named: BTreeSet<String> = keys().map(|k| k.path.to_string()).collect();
    let missing: Vec<&String> = seen.difference(&named).collect();
    assert!(
        missing.is_empty(),
        "scenario keys without an entry in agents/src/scenario/reference.rs: {missing:?}"
    );
    let stale: Vec<&String> = named.difference(&seen).collect();
    assert!(
        stale.is_empty(),
        "entries of agents/src/scenario/reference.rs that no scenario key has (or populated() leaves unset): {stale:?}"
    );
    assert!(seen.len() >= 50, "only {} keys", seen.len());
    assert_eq!(named.len(), keys().count(), "a key is named twice");
}

/// Only the required keys, for the paper's model.
const MINIMAL: &str = r#"
[graph]
adjacency = [[0, 0], [1, 0]]
leader = [1, 0]
[plant]
model = "paper51"
[initial]
x = [[0.0, 0.0], [1.0, 0.0]]
[controller]
T = 2.0
nu = "16/121"
omega = 0.01
varpi = 100.0
[timing]
dt = 1e-3
t_end = 1.0
"#;

#[test]
fn every_default_the_reference_writes_as_a_value_is_the_parsers() {
    let file: ScenarioFile = toml::from_str(MINIMAL).unwrap();
    let got = paths_of(&file);
    let mut checked = 0;
    for k in keys() {
        let KeyDefault::Value(v) = k.default else { continue };
        let want: toml::Value = format!("v = {v}").parse::<toml::Table>().unwrap()["v"].clone();
        let values = got
            .get(k.path)
            .unwrap_or_else(|| panic!("{}: default {v}, but a scenario without it has no such key", k.path));
        for g in values {
            assert_eq!(
                g, &want,
                "{}: the reference says the default is {v}, the parser gives {g}",
                k.path
            );
            checked += 1;
        }
    }
    assert!(checked >= 20, "only {checked} defaults checked");
}

#[test]
fn every_required_key_is_required() {
    let mut checked = 0;
    for k in keys().filter(|k| k.default == KeyDefault::Required && !k.path.contains('[')) {
        let Some((table, name)) = k.path.split_once('.') else {
            continue;
        };
        if k.path == "plant.order" || k.path == "plant.f" {
            continue; // required by their model only (the minimal one is paper51)
        }
        let mut t: toml::Table = MINIMAL.parse().unwrap();
        let removed = t
            .get_mut(table)
            .and_then(|v| v.as_table_mut())
            .and_then(|t| t.remove(name));
        assert!(
            removed.is_some(),
            "{} is required but the minimal scenario lacks it",
            k.path
        );
        let err = toml::Value::Table(t)
            .try_into::<ScenarioFile>()
            .unwrap_err()
            .to_string();
        assert!(err.contains(&format!("missing field `{name}`")), "{}: {err}", k.path);
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} required keys checked");
}

fn name_of<T: serde::Serialize>(v: T) -> String {
    match toml::Value::try_from(std::collections::BTreeMap::from([("v", v)])).unwrap()["v"].clone() {
        toml::Value::String(s) => s,
        other => panic!("not a string: {other}"),
    }
}

#[test]
fn every_variant_of_every_enum_key_is_allowed() {
    let mut variants: Vec<(&str, Vec<String>)> = vec![
        (
            "controller.kind",
            [LawKind::Proposed, LawKind::Baseline].map(name_of).into(),
        ),
        (
            "controller.link_policy",
            [LinkPolicy::Hold, LinkPolicy::Disconnect].map(name_of).into(),
        ),
        ("timing.mode", [Mode::Lockstep, Mode::Realtime].map(name_of).into()),
        (
            "timing.on_absent",
            [OnAbsent::Wait, OnAbsent::Hold, OnAbsent::Zero].map(name_of).into(),
        ),
        (
            "timing.qos",
            [QosKind::Reliable, QosKind::BestEffort].map(name_of).into(),
        ),
        ("leader.terms[].kind", [Wave::Sin, Wave::Cos].map(name_of).into()),
    ];
    // a new variant must be added above
    fn _exhaustive(a: LawKind, b: LinkPolicy, c: Mode, d: OnAbsent, e: QosKind, f: Wave) {
        match a {
            LawKind::Proposed | LawKind::Baseline => {}
        }
        match b {
            LinkPolicy::Hold | LinkPolicy::Disconnect => {}
        }
        match c {
            Mode::Lockstep | Mode::Realtime => {}
        }
        match d {
            OnAbsent::Wait | OnAbsent::Hold | OnAbsent::Zero => {}
        }
        match e {
            QosKind::Reliable | QosKind::BestEffort => {}
        }
        match f {
            Wave::Sin | Wave::Cos => {}
        }
    }
    variants.push(("plant.model", plants().iter().map(|p| p.name().to_string()).collect()));
    let mut checked = 0;
    for (path, names) in variants {
        let k = keys()
            .find(|k| k.path == path)
            .unwrap_or_else(|| panic!("no entry {path}"));
        for n in names {
            assert!(
                k.allowed.contains(&format!("`\"{n}\"`")),
                "{path}: \"{n}\" is a value the parser takes, but the reference allows only {}",
                k.allowed
            );
            checked += 1;
        }
    }
    assert!(checked >= 15, "only {checked} variants checked");
}

#[test]
fn the_markdown_has_a_row_per_key_and_a_section_per_table() {
    let md = markdown();
    let rows = md.lines().filter(|l| l.starts_with("| `")).count();
    assert_eq!(rows, keys().count());
    for t in TABLES {
        assert!(md.contains(&format!("\n## {}\n", t.heading)), "{}", t.heading);
    }
    // a `|` inside a cell is escaped: every row has the 6 separators of its 5 cells
    for l in md.lines().filter(|l| l.starts_with("| `")) {
        assert_eq!(l.replace("\\|", "").matches('|').count(), 6, "{l}");
    }
}
