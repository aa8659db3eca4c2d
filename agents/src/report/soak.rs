//! The soak's report (`mas soak-report`, called by `launch_scripts/soak.sh`): from the run
//! directory and soak.sh's fault log (faults.tsv), the faults with their steps and recovery, the
//! outages per node, rows recorded, missing cells and the fault each belongs to, |z1| after the
//! last recovery and over the last 10 %, and the reasons the soak failed. [`SoakReport`] is
//! written as soak.json; [`super::soak_md::render`] makes soak.md of the same data.

use super::files::{parse_json, parse_tsv, read_optional, read_text, ReportError, Table};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The fault kinds that must each be injected and recovered once ("KIND TARGET" prefixes).
pub const KINDS: [&str; 6] = [
    "kill recorder",
    "kill leader",
    "kill follower",
    "kill plant",
    "stop follower",
    "drop",
];
/// A cell missing up to this many steps before a fault's injection still belongs to it.
const LEAD: u64 = 20;

/// What the report is made of: the run's files, read, and soak.sh's facts.
#[derive(Clone, Debug, Default)]
pub struct SoakInput {
    pub out: PathBuf,
    pub steps: u64,
    pub followers: usize,
    pub t_end: f64,
    /// nu of the scenario, used when summary.json has none.
    pub nu: f64,
    pub seed: u64,
    pub domain: u32,
    pub launch_rc: i32,
    pub wall_s: f64,
    pub faults: Vec<Fault>,
    pub summary: Option<Value>,
    pub events: String,
    pub trajectories: Table,
    /// logs/*.log, sorted by name.
    pub logs: Vec<(String, String)>,
    pub launch_log: String,
}

/// One row of faults.tsv.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Fault {
    pub n: u32,
    pub kind: String,
    pub target: String,
    pub scheduled: Option<u64>,
    pub at: Option<u64>,
    pub ended: Option<u64>,
    pub lasted_s: Option<f64>,
    pub recovered: Option<u64>,
    pub took_s: Option<f64>,
    pub status: String,
}

impl Fault {
    pub fn ok(&self) -> bool {
        self.status == "ok"
    }
    pub fn describe(&self) -> String {
        format!("#{} {} {}", self.n, self.kind, self.target)
    }
}

/// faults.tsv as soak.sh writes it; an error names the line and the column.
pub fn parse_faults(path: &Path, text: &str) -> Result<Vec<Fault>, ReportError> {
    let rows = parse_tsv(text);
    let mut faults = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let line = i + 2;
        let cell = |k: &str| r.get(k).map(String::as_str).unwrap_or("");
        fn num<T: std::str::FromStr>(path: &Path, line: usize, k: &str, v: &str) -> Result<Option<T>, ReportError> {
            if v.is_empty() {
                return Ok(None);
            }
            v.parse().map(Some).map_err(|_| {
                ReportError::field(
                    path,
                    format!("line {line}, column \"{k}\""),
                    format!("expected a number, got '{v}'"),
                )
            })
        }
        let n = num(path, line, "n", cell("n"))?
            .ok_or_else(|| ReportError::field(path, format!("line {line}, column \"n\""), "is empty"))?;
        faults.push(Fault {
            n,
            kind: cell("kind").to_string(),
            target: cell("target").to_string(),
            scheduled: num(path, line, "scheduled", cell("scheduled"))?,
            at: num(path, line, "at", cell("at"))?,
            ended: num(path, line, "ended", cell("ended"))?,
            lasted_s: num(path, line, "lasted_s", cell("lasted_s"))?,
            recovered: num(path, line, "recovered", cell("recovered"))?,
            took_s: num(path, line, "took_s", cell("took_s"))?,
            status: cell("status").to_string(),
        });
    }
    Ok(faults)
}

impl SoakInput {
    /// Reads OUT/summary.json, OUT/trajectories.csv, OUT/run/events.log, OUT/logs/*.log and
    /// OUT/launch.log (each may be absent: a run that failed early) and the fault log.
    pub fn read(out: &Path, faults_tsv: &Path) -> Result<SoakInput, ReportError> {
        if !out.is_dir() {
            return Err(ReportError::field(out, "run directory", "is not a directory"));
        }
        let faults = parse_faults(faults_tsv, &read_text(faults_tsv)?)?;
        let sp = out.join("summary.json");
        let summary = read_optional(&sp)?.map(|t| parse_json(&sp, &t)).transpose()?;
        let tp = out.join("trajectories.csv");
        let trajectories = read_optional(&tp)?
            .map(|t| Table::parse(&tp, &t))
            .transpose()?
            .unwrap_or_default();
        let mut logs = Vec::new();
        if let Ok(dir) = std::fs::read_dir(out.join("logs")) {
            let mut names: Vec<String> = dir
                .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
                .filter(|n| n.ends_with(".log"))
                .collect();
            names.sort();
            for n in names {
                let text = read_text(&out.join("logs").join(&n))?;
                logs.push((n, text));
            }
        }
        Ok(SoakInput {
            out: out.to_path_buf(),
            faults,
            summary,
            events: read_optional(&out.join("run/events.log"))?.unwrap_or_default(),
            trajectories,
            logs,
            launch_log: read_optional(&out.join("launch.log"))?.unwrap_or_default(),
            ..SoakInput::default()
        })
    }
}

/// A node down: an exit with rc != 0 (or none) until the node's next start.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeOutage {
    pub node: String,
    pub exit_step: Option<u64>,
    pub rc: Option<i32>,
    /// Wall seconds from the exit to the restart; None: not restarted.
    pub down_s: Option<f64>,
    pub restart_step: Option<u64>,
}

/// A follower's outage as the plant saw it, and the faults (their `n`) it falls in.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FollowerOutage {
    pub follower: Value,
    pub from_step: u64,
    pub back_at_step: Option<u64>,
    pub seconds: f64,
    pub faults: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MissingRange {
    pub from: u64,
    pub to: u64,
    /// The faults (`n`) whose steps it overlaps; empty: it belongs to none.
    pub faults: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Missing {
    pub topic: String,
    pub agent: Value,
    pub count: u64,
    pub ranges: Vec<MissingRange>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Band {
    pub follower: usize,
    /// None: no column z<j>_1.
    pub max_abs_z1_after_last_recovery: Option<f64>,
    pub max_abs_z1_last_10pct: Option<f64>,
    pub empty_cells_last_10pct: usize,
    pub in_band: bool,
    pub column_present: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rows {
    pub recorded: usize,
    pub expected: u64,
    pub complete: usize,
    pub missing_samples: Value,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeError {
    pub log: String,
    pub line: String,
}

/// soak.json.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SoakReport {
    pub out: PathBuf,
    pub steps: u64,
    pub t_end: f64,
    pub seed: u64,
    pub domain: u32,
    pub launch_rc: i32,
    pub wall_s: f64,
    pub nu: f64,
    pub faults: Vec<Fault>,
    /// For every kind of [`KINDS`]: whether one was injected and recovered.
    pub kinds_recovered: Vec<(String, bool)>,
    pub node_outages: Vec<NodeOutage>,
    /// The plant's summary (distributed.*): plant_resumes, resumed_from_step, would_block,
    /// deadline_misses, steps_with_dropped_links, as recorded.
    pub plant: Value,
    pub follower_outages: Vec<FollowerOutage>,
    pub rows: Rows,
    pub missing: Vec<Missing>,
    pub last_recovery_step: u64,
    pub tail_from_step: u64,
    pub dt: f64,
    pub band: Vec<Band>,
    /// Over every follower after the last recovery (0 if none has a value).
    pub max_abs_z1_after_last_recovery: f64,
    /// Lines of logs/*.log with a fatal error, a panic or an ended event loop (first 4 a log).
    pub node_errors: Vec<NodeError>,
    pub node_error_count: usize,
    /// (node, exit status) that launch.sh named as failed.
    pub launch_failed: Vec<(String, String)>,
    pub pass: bool,
    pub fail: Vec<String>,
}

/// The faults whose steps [at, recovered (else ended)] overlap a..b (from LEAD steps before).
fn attribute(faults: &[Fault], a: u64, b: u64) -> Vec<u32> {
    faults
        .iter()
        .filter(|f| match (f.at, f.recovered.filter(|&r| r != 0).or(f.ended)) {
            (Some(lo), Some(hi)) => a <= hi && b + LEAD >= lo,
            _ => false,
        })
        .map(|f| f.n)
        .collect()
}

fn hms_seconds(t: &str) -> Option<f64> {
    let mut p = t.split(':');
    let (h, m, s) = (
        p.next()?.parse::<f64>().ok()?,
        p.next()?.parse::<f64>().ok()?,
        p.next()?.parse::<f64>().ok()?,
    );
    Some(h * 3600.0 + m * 60.0 + s)
}

/// events.log lines `HH:MM:SS.mmm step=K start|exit NAME [pid=P] [rc=R]`.
pub(crate) fn node_outages(events: &str) -> Vec<NodeOutage> {
    let mut out = Vec::new();
    let mut down: Vec<(String, f64, Option<u64>, Option<i32>)> = Vec::new();
    for line in events.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        let (Some(t), Some(k), Some(what), Some(name)) = (
            w.first().and_then(|t| hms_seconds(t)),
            w.get(1).and_then(|s| s.strip_prefix("step=")),
            w.get(2),
            w.get(3),
        ) else {
            continue;
        };
        let step = k.parse().ok();
        let rc = w
            .iter()
            .find_map(|x| x.strip_prefix("rc="))
            .and_then(|r| r.parse().ok());
        match *what {
            "exit" if rc != Some(0) => match down.iter_mut().find(|d| d.0 == *name) {
                Some(d) => *d = (name.to_string(), t, step, rc),
                None => down.push((name.to_string(), t, step, rc)),
            },
            "start" => {
                if let Some(i) = down.iter().position(|d| d.0 == *name) {
                    let (node, t0, exit_step, rc) = down.remove(i);
                    let d = t - t0;
                    out.push(NodeOutage {
                        node,
                        exit_step,
                        rc,
                        down_s: Some(if d < 0.0 { d + 86400.0 } else { d }),
                        restart_step: step,
                    });
                }
            }
            _ => {}
        }
    }
    out.extend(down.into_iter().map(|(node, _, exit_step, rc)| NodeOutage {
        node,
        exit_step,
        rc,
        down_s: None,
        restart_step: None,
    }));
    out
}

fn is_node_error(l: &str) -> bool {
    l.starts_with("error:")
        || l.contains("panicked")
        || l.contains("poll failed")
        || l.contains("Failed in waiting of poll")
}

/// `launch.sh: NAME failed (exit N)` lines.
fn launch_failed(log: &str) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = log
        .lines()
        .filter_map(|l| {
            let (name, rest) = l.strip_prefix("launch.sh: ")?.split_once(' ')?;
            let code = rest.strip_prefix("failed (exit ")?.split(')').next()?;
            (!code.is_empty() && code.bytes().all(|c| c.is_ascii_digit())).then(|| (name.to_string(), code.to_string()))
        })
        .collect();
    v.sort();
    v.dedup();
    v
}

fn max_abs(v: impl Iterator<Item = f64>) -> Option<f64> {
    v.filter(|x| !x.is_nan())
        .map(f64::abs)
        .fold(None, |m, x| Some(m.map_or(x, |m: f64| m.max(x))))
}

fn band(input: &SoakInput, nu: f64, last_rec: u64, tail: u64, fail: &mut Vec<String>) -> Vec<Band> {
    let t = &input.trajectories;
    let from = |k: u64| t.rows.get(k as usize..).unwrap_or(&[]);
    (1..=input.followers)
        .map(|j| {
            let name = format!("z{j}_1");
            let Some(c) = t.column(&name) else {
                fail.push(format!("no column {name}"));
                return Band {
                    follower: j,
                    max_abs_z1_after_last_recovery: None,
                    max_abs_z1_last_10pct: None,
                    empty_cells_last_10pct: 0,
                    in_band: false,
                    column_present: false,
                };
            };
            let end: Vec<f64> = from(tail).iter().map(|r| r[c]).collect();
            let empty = end.iter().filter(|v| v.is_nan()).count();
            let ok = !end.is_empty() && empty == 0 && end.iter().all(|v| v.abs() <= nu);
            let m_end = max_abs(end.iter().copied());
            if !ok {
                fail.push(format!(
                    "follower {j} not in the band over steps {tail}..{} (max abs(z1) {}, {empty} empty)",
                    input.steps,
                    m_end.map_or("nan".into(), |v| format!("{v:.5}"))
                ));
            }
            Band {
                follower: j,
                max_abs_z1_after_last_recovery: max_abs(from(last_rec).iter().map(|r| r[c])),
                max_abs_z1_last_10pct: m_end,
                empty_cells_last_10pct: empty,
                in_band: ok,
                column_present: true,
            }
        })
        .collect()
}

fn missing(dist: &Value, faults: &[Fault], fail: &mut Vec<String>) -> Vec<Missing> {
    let list = dist
        .get("missing")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    list.iter()
        .map(|m| {
            let topic = m.get("topic").and_then(Value::as_str).unwrap_or("-").to_string();
            let ranges: Vec<MissingRange> = m
                .get("steps")
                .and_then(Value::as_array)
                .map(|rs| {
                    rs.iter()
                        .filter_map(|r| Some((r.get(0)?.as_u64()?, r.get(1)?.as_u64()?)))
                        .map(|(a, b)| MissingRange {
                            from: a,
                            to: b,
                            faults: attribute(faults, a, b),
                        })
                        .collect()
                })
                .unwrap_or_default();
            if ranges.iter().any(|r| r.faults.is_empty()) {
                fail.push(format!("missing cells of {topic} outside every fault"));
            }
            Missing {
                topic,
                agent: m.get("agent").cloned().unwrap_or(Value::Null),
                count: m.get("count").and_then(Value::as_u64).unwrap_or(0),
                ranges,
            }
        })
        .collect()
}

/// The soak's report; `fail` empty = PASS (soak.sh's header says when).
pub fn soak_report(input: &SoakInput) -> SoakReport {
    let mut fail = Vec::new();
    let faults = &input.faults;
    let kinds_recovered: Vec<(String, bool)> = KINDS
        .iter()
        .map(|k| {
            let ok = faults
                .iter()
                .any(|f| format!("{} {}", f.kind, f.target).starts_with(k) && f.ok());
            if !ok {
                fail.push(format!("fault '{k}' was not injected and recovered"));
            }
            (k.to_string(), ok)
        })
        .collect();
    let null = Value::Null;
    let dist = input
        .summary
        .as_ref()
        .and_then(|s| s.get("distributed"))
        .unwrap_or(&null);
    let nu = input
        .summary
        .as_ref()
        .and_then(|s| s.get("nu"))
        .and_then(nu_value)
        .unwrap_or(input.nu);
    let plant_node = dist
        .pointer("/nodes/plant")
        .and_then(Value::as_array)
        .and_then(|v| v.last())
        .cloned()
        .unwrap_or(Value::Null);
    let steps = input.steps;
    let follower_outages = plant_node
        .get("outages")
        .and_then(Value::as_array)
        .map(|os| {
            os.iter()
                .map(|o| {
                    let a = o.get("from_step").and_then(Value::as_u64).unwrap_or(0);
                    let b = o.get("back_at_step").and_then(Value::as_u64);
                    FollowerOutage {
                        follower: o.get("follower").cloned().unwrap_or(Value::Null),
                        from_step: a,
                        back_at_step: b,
                        seconds: o.get("seconds").and_then(Value::as_f64).unwrap_or(f64::NAN),
                        faults: attribute(faults, a, b.unwrap_or(steps)),
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    let get = |k: &str| dist.get(k).cloned().unwrap_or(Value::Null);
    let plant = serde_json::json!({
        "plant_resumes": get("plant_resumes"),
        "resumed_from_step": plant_node.get("resumed_from_step").cloned().unwrap_or(Value::Null),
        "would_block": get("would_block"),
        "deadline_misses": get("deadline_misses"),
        "steps_with_dropped_links": get("steps_with_dropped_links"),
    });
    let t = &input.trajectories;
    let rows = Rows {
        recorded: t.rows.len(),
        expected: steps + 1,
        complete: t.rows.iter().filter(|r| !r.iter().any(|v| v.is_nan())).count(),
        missing_samples: get("missing_samples"),
    };
    if rows.recorded as u64 != rows.expected {
        fail.push(format!("{} rows recorded, {} expected", rows.recorded, rows.expected));
    }
    let missing = missing(dist, faults, &mut fail);
    let last_rec = faults.iter().filter_map(|f| f.recovered).max().unwrap_or(0);
    let tail = (steps as f64 * 0.9) as u64;
    let band = band(input, nu, last_rec, tail, &mut fail);
    let worst = band
        .iter()
        .filter_map(|b| b.max_abs_z1_after_last_recovery)
        .fold(0.0, f64::max);
    let mut node_errors = Vec::new();
    let mut node_error_count = 0;
    for (name, text) in &input.logs {
        let hits: Vec<&str> = text.lines().filter(|l| is_node_error(l)).collect();
        node_error_count += hits.len();
        node_errors.extend(hits.iter().take(4).map(|l| NodeError {
            log: name.clone(),
            line: l.trim_end().chars().take(300).collect(),
        }));
    }
    if input.launch_rc != 0 {
        let see = input.out.join("launch.log");
        fail.insert(
            0,
            format!("launch.sh exit status {} (see {})", input.launch_rc, see.display()),
        );
    }
    SoakReport {
        out: input.out.clone(),
        steps,
        t_end: input.t_end,
        seed: input.seed,
        domain: input.domain,
        launch_rc: input.launch_rc,
        wall_s: input.wall_s,
        nu,
        faults: faults.clone(),
        kinds_recovered,
        node_outages: node_outages(&input.events),
        plant,
        follower_outages,
        rows,
        missing,
        last_recovery_step: last_rec,
        tail_from_step: tail,
        dt: input.t_end / steps.max(1) as f64,
        band,
        max_abs_z1_after_last_recovery: worst,
        node_errors,
        node_error_count,
        launch_failed: launch_failed(&input.launch_log),
        pass: fail.is_empty(),
        fail,
    }
}

/// nu in summary.json: a number or "k1/k2".
fn nu_value(v: &Value) -> Option<f64> {
    if let Some(x) = v.as_f64() {
        return Some(x);
    }
    let s = v.as_str()?;
    let (a, b) = s.split_once('/').unwrap_or((s, "1"));
    Some(a.trim().parse::<f64>().ok()? / b.trim().parse::<f64>().ok()?)
}

/// soak.sh's facts the run directory does not hold.
#[derive(Clone, Debug)]
pub struct SoakFacts {
    pub seed: u64,
    pub domain: u32,
    pub launch_rc: i32,
    pub wall_s: f64,
}

/// Reads OUT (and the fault log), writes OUT/soak.json and OUT/soak.md; returns the report and
/// soak.md's text.
pub fn write_soak_report(
    out: &Path,
    faults_tsv: &Path,
    sc: &crate::scenario::Scenario,
    facts: &SoakFacts,
) -> Result<(SoakReport, String), ReportError> {
    let mut input = SoakInput::read(out, faults_tsv)?;
    input.steps = sc.steps;
    input.followers = sc.followers();
    input.t_end = sc.t_end;
    input.nu = sc.law.nu;
    input.seed = facts.seed;
    input.domain = facts.domain;
    input.launch_rc = facts.launch_rc;
    input.wall_s = facts.wall_s;
    let report = soak_report(&input);
    let md = super::soak_md::render(&report);
    let write = |name: &str, text: String| {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|error| ReportError::Io { path, error })
    };
    write(
        "soak.json",
        serde_json::to_string_pretty(&report).unwrap_or_default() + "\n",
    )?;
    write("soak.md", md.clone())?;
    Ok((report, md))
}

#[cfg(test)]
#[path = "soak_tests.rs"]
mod tests;
