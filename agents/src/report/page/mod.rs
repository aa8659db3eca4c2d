//! `mas report`: one self-contained HTML page of a run (a `mas simulate` directory or a
//! distributed run's, launch.sh / run.sh): the paper's figures as zoomable plots with the links
//! down and the outages shaded, the settling table, the faults and restarts on a timeline and
//! the summary's counts. Everything the page needs is inline (its script and style from
//! `agents/assets/`, the data as JSON), so it opens with no network.
//!
//! [`RunFiles::read`] reads the directory (summary.json is required; the rest may be absent,
//! and the page then says what it lacks); [`extract`] makes the page's data (pure); [`html`]
//! writes the page.

pub mod extract;
pub mod html;
#[cfg(test)]
mod tests;

use super::files::{parse_json, read_optional, read_text, ReportError, Table};
use super::soak::{parse_faults, Fault};
use crate::report::plot::Interval;
use crate::scenario::{Scenario, ScenarioFile};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One line of a figure: a column of trajectories.csv against t.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Line {
    pub column: String,
    pub label: String,
    /// 0 the leader (black), j follower j's colour.
    pub color: usize,
    /// Stroke pattern: 0 solid, 1 dashed, 2 dotted, 3 dash-dot, 4 long dash.
    pub dash: usize,
    pub width: f64,
}

/// A shaded time span, e.g. "link 2->3 down".
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Span {
    pub t0: f64,
    pub t1: f64,
    pub label: String,
}

/// The tracking band ±nu.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Band {
    pub nu: f64,
    /// As the scenario writes it, e.g. "16/121".
    pub label: String,
}

/// A figure's first view (None: all of its data).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct View {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Figure {
    pub id: String,
    pub title: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub spans: Vec<Span>,
    pub band: Option<Band>,
    /// The predefined time T, if the run reaches it.
    pub t_line: Option<f64>,
    pub view: Option<View>,
    /// Clip the first view's y range to the bulk of the signal when spikes dominate (as the
    /// PNG figures of u_j and alpha_j,1 do).
    pub robust_y: bool,
}

/// An interval on a lane of the timeline; `kind` is its colour ("fault", "down", "outage").
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Bar {
    pub lane: usize,
    pub t0: f64,
    pub t1: f64,
    pub label: String,
    pub kind: String,
}

impl Bar {
    pub fn new(lane: usize, t0: f64, t1: f64, label: String, kind: &str) -> Bar {
        Bar {
            lane,
            t0,
            t1,
            label,
            kind: kind.into(),
        }
    }
}

/// An instant on a lane ("start follower_2", "recovered").
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mark {
    pub lane: usize,
    pub t: f64,
    pub label: String,
    pub kind: String,
}

impl Mark {
    pub fn new(lane: usize, t: f64, label: String, kind: &str) -> Mark {
        Mark {
            lane,
            t,
            label,
            kind: kind.into(),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timeline {
    pub t_end: f64,
    pub lanes: Vec<String>,
    pub bars: Vec<Bar>,
    pub marks: Vec<Mark>,
}

impl Timeline {
    /// The index of lane `name`, added if new.
    pub fn lane(&mut self, name: &str) -> usize {
        match self.lanes.iter().position(|l| l == name) {
            Some(i) => i,
            None => {
                self.lanes.push(name.to_string());
                self.lanes.len() - 1
            }
        }
    }
}

/// One follower's row of the settling table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SettlingRow {
    pub agent: u64,
    pub settling_time_s: Option<f64>,
    pub t_pred: Option<f64>,
    pub settled_within_t: bool,
    pub max_abs_z1_after_t: Option<f64>,
    pub max_abs_u: Option<f64>,
}

/// trajectories.csv's columns by name.
pub type Columns = BTreeMap<String, Vec<f64>>;

/// What the page's script draws (embedded as JSON).
#[derive(Clone, Debug, Serialize)]
pub struct PageData {
    pub title: String,
    pub columns: Columns,
    pub figures: Vec<Figure>,
    pub timeline: Timeline,
    /// The follower palette (Tableau-10, as the PNG figures), then the leader's black.
    pub palette: Vec<String>,
    /// The shaded spans' colours, by first appearance of their label (as the PNG figures).
    pub span_palette: Vec<String>,
}

/// Everything of the page: the data for the script and the tables.
#[derive(Clone, Debug)]
pub struct Page {
    pub data: PageData,
    pub subtitle: String,
    pub settling: Vec<SettlingRow>,
    pub counts: Vec<(String, String)>,
    /// Per node: incarnations, refused writes, rejections (from the node reports).
    pub nodes: Vec<(String, usize, u64, u64)>,
    /// What the page lacks and why (absent files, drops it cannot know of).
    pub notes: Vec<String>,
}

/// A run directory's files, read.
#[derive(Clone, Debug)]
pub struct RunFiles {
    pub dir: PathBuf,
    pub summary: Value,
    pub scenario: Scenario,
    pub trajectories: Option<Table>,
    pub events: Option<String>,
    pub faults: Option<Vec<Fault>>,
    pub node_reports: Vec<(String, Vec<Value>)>,
}

impl RunFiles {
    /// Reads DIR/summary.json (required), the scenario (DIR/scenario.toml, else summary.json's
    /// "scenario"), DIR/trajectories.csv, DIR/run/events.log, DIR/faults.tsv and
    /// DIR/run/*.report.jsonl (each optional).
    pub fn read(dir: &Path) -> Result<RunFiles, ReportError> {
        if !dir.is_dir() {
            return Err(ReportError::field(dir, "run directory", "is not a directory"));
        }
        let sp = dir.join("summary.json");
        let summary = parse_json(&sp, &read_text(&sp)?)?;
        let toml_path = dir.join("scenario.toml");
        let scenario = match read_optional(&toml_path)? {
            Some(text) => Scenario::from_toml(&toml_path.display().to_string(), &text, &[])
                .map_err(|e| ReportError::field(&toml_path, "scenario", e.to_string()))?,
            None => {
                let file: ScenarioFile = serde_path_to_error::deserialize(&summary["scenario"]).map_err(|e| {
                    ReportError::field(&sp, format!("scenario.{}", e.path()), e.into_inner().to_string())
                })?;
                Scenario::resolve(&sp.display().to_string(), file)
                    .map_err(|e| ReportError::field(&sp, "scenario", e.to_string()))?
            }
        };
        let tp = dir.join("trajectories.csv");
        let trajectories = read_optional(&tp)?
            .map(|t| Table::parse_complete(&tp, &t))
            .transpose()?;
        let fp = dir.join("faults.tsv");
        let faults = read_optional(&fp)?.map(|t| parse_faults(&fp, &t)).transpose()?;
        Ok(RunFiles {
            dir: dir.to_path_buf(),
            summary,
            scenario,
            trajectories,
            events: read_optional(&dir.join("run/events.log"))?,
            faults,
            node_reports: read_node_reports(&dir.join("run"))?,
        })
    }
}

/// DIR/NAME.report.jsonl for every node: (NAME, one JSON value per incarnation), by name;
/// none if DIR does not exist. A bad line is an error naming the file and the line.
pub fn read_node_reports(dir: &Path) -> Result<Vec<(String, Vec<Value>)>, ReportError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".report.jsonl"))
        .collect();
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let name = f
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .replace(".report.jsonl", "");
        let text = read_text(&f)?;
        let mut lines = Vec::new();
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let v = serde_json::from_str(line)
                .map_err(|e| ReportError::field(&f, format!("line {}", i + 1), e.to_string()))?;
            lines.push(v);
        }
        out.push((name, lines));
    }
    Ok(out)
}

/// Writes the report page of `dir` to `out` (default DIR/report.html); returns where.
pub fn write_report(dir: &Path, out: Option<&Path>) -> Result<PathBuf, ReportError> {
    let files = RunFiles::read(dir)?;
    let page = page(&files)?;
    let out = out.map_or_else(|| dir.join("report.html"), Path::to_path_buf);
    std::fs::write(&out, html::render(&page)).map_err(|error| ReportError::Io {
        path: out.clone(),
        error,
    })?;
    Ok(out)
}

/// The page of a run's files (pure but for the names of the files in its notes).
pub fn page(f: &RunFiles) -> Result<Page, ReportError> {
    let sc = &f.scenario;
    let sp = f.dir.join("summary.json");
    let mut notes = Vec::new();
    // a distributed run's record says which links were down (scheduled or set at run time);
    // otherwise the scenario's schedule does
    let drops = extract::scheduled_drops(sc);
    let links = match f.summary.pointer("/distributed/dropped_intervals") {
        Some(v) => recorded_drops(v, sc.followers(), &sp)?,
        None => {
            notes.extend(unexplained_drops(&f.summary, drops.len() as u64));
            crate::report::dropped_intervals(&drops, sc.followers(), sc.dt)
        }
    };
    let outages = extract::outages(&f.summary, sc, &sp)?;
    let shaded: Vec<Vec<_>> = links
        .iter()
        .zip(&outages)
        .map(|(a, b)| a.iter().chain(b).cloned().collect())
        .collect();
    let tp = f.dir.join("trajectories.csv");
    let (figures, columns, t_end) = match &f.trajectories {
        Some(t) if !t.rows.is_empty() => {
            let (figs, cols) = extract::figures(t, &tp, sc, &shaded)?;
            let t_end = t.rows.last().map_or(sc.t_end, |r| r[0]);
            (figs, cols, t_end)
        }
        Some(_) => {
            notes.push(format!("{} has no rows: no figures", tp.display()));
            (Vec::new(), BTreeMap::new(), sc.t_end)
        }
        None => {
            notes.push(format!("no {}: no figures", tp.display()));
            (Vec::new(), BTreeMap::new(), sc.t_end)
        }
    };
    let distributed = f.summary.get("distributed").is_some_and(|d| !d.is_null());
    let node_outages = match &f.events {
        Some(text) => crate::report::soak::node_outages(text),
        None => {
            if distributed {
                notes.push("no run/events.log: the nodes' starts, exits and restarts are not shown".into());
            }
            Vec::new()
        }
    };
    let events = f.events.as_deref().map(extract::events).unwrap_or_default();
    let faults = f.faults.clone().unwrap_or_default();
    let plant = extract::plant_outages(&f.node_reports);
    let timeline = extract::timeline(sc, t_end, (&links, &outages), &node_outages, &events, &faults, &plant);
    if distributed && f.node_reports.is_empty() {
        notes.push("no run/*.report.jsonl: the nodes' own reports (refused writes, outages) are not shown".into());
    }
    let nodes = f.node_reports.iter().map(node_row).collect();
    let subtitle = run_title(&f.summary, sc);
    Ok(Page {
        data: PageData {
            title: format!("{}: {}", sc.name, f.dir.display()),
            columns,
            figures,
            timeline,
            palette: palette(),
            span_palette: (0..4).map(|i| hex(crate::report::plot::span_rgb(i))).collect(),
        },
        subtitle,
        settling: extract::settling(&f.summary, &sp)?,
        counts: {
            let mut c = extract::counts(&f.summary);
            let rows = f.trajectories.as_ref().map_or(0, |t| t.rows.len());
            c.insert(1, ("rows in trajectories.csv".into(), rows.to_string()));
            c.insert(
                2,
                (
                    "(step, follower) pairs with a link down by the scenario's faults".into(),
                    drops.len().to_string(),
                ),
            );
            c
        },
        nodes,
        notes,
    })
}

/// summary.json's `distributed.dropped_intervals`: per follower, the intervals its links were
/// down, as the recorder saw them.
fn recorded_drops(v: &Value, followers: usize, sp: &Path) -> Result<Vec<Vec<Interval>>, ReportError> {
    let field = "distributed.dropped_intervals";
    let iv: Vec<Vec<Interval>> = serde_json::from_value(v.clone()).map_err(|e| {
        ReportError::field(
            sp,
            field,
            format!("expected a list of interval lists per follower: {e}"),
        )
    })?;
    if iv.len() != followers {
        return Err(ReportError::field(
            sp,
            field,
            format!("{} lists, the scenario has {followers} followers", iv.len()),
        ));
    }
    Ok(iv)
}

/// A note if the record counts more (step, follower) pairs with a link down than the
/// scenario's schedule explains (`known`): those were dropped at run time.
fn unexplained_drops(summary: &Value, known: u64) -> Option<String> {
    let n = summary.pointer("/distributed/steps_with_dropped_links")?.as_u64()?;
    (n > known).then(|| {
        format!(
            "the record counts {n} (step, follower) pairs with a link down, the scenario's schedule explains \
             {known}: the others were dropped at run time (drop_link.sh, ros2 param set dropped_links) and are \
             not shaded (run.mcap's controller states hold them)"
        )
    })
}

/// A node's row of the node table: name, incarnations, refused writes, rejections.
fn node_row((name, v): &(String, Vec<Value>)) -> (String, usize, u64, u64) {
    // a count, or an object of counts (per topic, per reason)
    let sum = |ptr: &str| -> u64 {
        v.iter()
            .filter_map(|r| r.pointer(ptr))
            .map(|x| {
                x.as_u64()
                    .unwrap_or_else(|| x.as_object().map_or(0, |m| m.values().filter_map(Value::as_u64).sum()))
            })
            .sum()
    };
    (name.clone(), v.len(), sum("/publish/would_block"), sum("/rejected"))
}

/// The line under each figure's title in the PNGs: law, T, nu, N, n, dt and the kind of run.
fn run_title(summary: &Value, sc: &Scenario) -> String {
    let law = match sc.law.kind {
        crate::control::law::LawKind::Proposed => "proposed law (4.32)",
        crate::control::law::LawKind::Baseline => "comparison law (5.2)",
    };
    format!(
        "{law}, T = {} s, ν = {}, N = {}, n = {}, dt = {}, {}",
        sc.t_pred(),
        sc.nu,
        sc.followers(),
        sc.n,
        sc.dt,
        summary["run"].as_str().unwrap_or("run")
    )
}

fn hex((r, g, b): (u8, u8, u8)) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

fn palette() -> Vec<String> {
    let mut p: Vec<String> = (1..=10).map(|j| hex(crate::report::plot::follower_rgb(j))).collect();
    p.push("#000000".into());
    p
}
