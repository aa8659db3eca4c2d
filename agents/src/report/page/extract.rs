//! What the report page shows, taken from a run's files (pure): the figures' series, the shaded
//! link-down intervals and outages, the settling table, the timeline of faults and restarts and
//! the summary's counts. Every error names the file and the field.

use super::{Band, Bar, Columns, Figure, Line, Mark, SettlingRow, Span, Timeline, View};
use crate::record::{Quantity, RowLayout};
use crate::report::files::{ReportError, Table};
use crate::report::plot::Interval;
use crate::report::soak::{Fault, NodeOutage};
use crate::scenario::Scenario;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// The link drops of a run as its scenario schedules them: (step, follower index, sources down)
/// for every step on which a fault of the scenario loses an in-link of the graph of that step,
/// as the in-process simulator resolves them.
pub fn scheduled_drops(sc: &Scenario) -> Vec<(u64, usize, Vec<u32>)> {
    let mut out = Vec::new();
    if sc.faults.is_empty() {
        return out;
    }
    for k in 0..=sc.steps {
        let t = k as f64 * sc.dt;
        for j in 0..sc.followers() {
            let me = j as u32 + 1;
            let down: Vec<u32> = sc
                .graphs
                .sources(j, k, 0)
                .into_iter()
                .filter(|&src| sc.faults.fate(src, me, k, t) == crate::control::faults::Fate::Lost)
                .collect();
            if !down.is_empty() {
                out.push((k, j, down));
            }
        }
    }
    out
}

/// The steps a follower sent no controller state (summary.json's `distributed.missing`), as
/// intervals "no controller state" per follower index.
pub fn outages(summary: &Value, sc: &Scenario, path: &Path) -> Result<Vec<Vec<Interval>>, ReportError> {
    let mut per = vec![Vec::new(); sc.followers()];
    let Some(missing) = summary.pointer("/distributed/missing") else {
        return Ok(per);
    };
    let list = missing
        .as_array()
        .ok_or_else(|| ReportError::field(path, "distributed.missing", "expected an array"))?;
    for (i, m) in list.iter().enumerate() {
        let field = |k: &str| format!("distributed.missing[{i}].{k}");
        let topic = m["topic"]
            .as_str()
            .ok_or_else(|| ReportError::field(path, field("topic"), "expected a string"))?;
        let agent = m["agent"]
            .as_u64()
            .ok_or_else(|| ReportError::field(path, field("agent"), "expected an agent number"))?;
        if agent == 0
            || agent as usize > sc.followers()
            || topic != mas_msgs::topics::follower_controller_state(agent as u32)
        {
            continue;
        }
        for (a, b) in step_ranges(&m["steps"], path, &field("steps"))? {
            per[agent as usize - 1].push(Interval {
                t0: sc.timing.t(a),
                t1: sc.timing.t(b + 1),
                label: "no controller state".into(),
            });
        }
    }
    Ok(per)
}

/// `[[a, b], ...]`: inclusive step ranges.
fn step_ranges(v: &Value, path: &Path, field: &str) -> Result<Vec<(u64, u64)>, ReportError> {
    let bad = || ReportError::field(path, field, "expected [[first step, last step], ...]");
    let list = v.as_array().ok_or_else(bad)?;
    list.iter()
        .map(|r| {
            match r
                .as_array()
                .map(|p| (p.first().and_then(Value::as_u64), p.get(1).and_then(Value::as_u64)))
            {
                Some((Some(a), Some(b))) if a <= b => Ok((a, b)),
                _ => Err(bad()),
            }
        })
        .collect()
}

/// The lines of every figure, and the columns they draw.
struct Lines {
    z1: Vec<Line>,
    outputs: Vec<Line>,
    u: Vec<Line>,
    chi: Vec<Line>,
    /// Per follower: alpha_{j,1} and zeta_{j,1}.
    filter: Vec<Vec<Line>>,
    columns: Columns,
}

fn line(column: String, label: String, color: usize, dash: usize, width: f64) -> Line {
    Line {
        column,
        label,
        color,
        dash,
        width,
    }
}

/// The figures' lines over the trajectories' columns; an absent column is an error naming it.
fn lines(table: &Table, path: &Path, sc: &Scenario) -> Result<Lines, ReportError> {
    let layout = RowLayout::new(sc.followers(), sc.n);
    let names = layout.names();
    let mut columns = BTreeMap::new();
    let mut take = |c: usize| -> Result<String, ReportError> {
        let name = names[c].clone();
        let i = table.column(&name).ok_or_else(|| {
            ReportError::field(
                path,
                format!("line 1, column \"{name}\""),
                format!(
                    "missing: the scenario has {} followers of order {}",
                    sc.followers(),
                    sc.n
                ),
            )
        })?;
        columns
            .entry(name.clone())
            .or_insert_with(|| table.rows.iter().map(|r| r[i]).collect());
        Ok(name)
    };
    take(RowLayout::T)?;
    let y0 = take(RowLayout::Y0)?;
    let nf = sc.followers();
    let mut per = |q: Quantity, label: &dyn Fn(usize) -> String| -> Result<Vec<Line>, ReportError> {
        (0..nf)
            .map(|j| Ok(line(take(layout.col(q, j, 1))?, label(j + 1), j + 1, 0, 1.6)))
            .collect()
    };
    let z1 = per(Quantity::Z, &|j| format!("z_{j},1  follower {j}"))?;
    let mut outputs = vec![line(y0, "y_0  leader".into(), 0, 1, 2.0)];
    outputs.extend(per(Quantity::X, &|j| format!("y_{j}  follower {j}"))?);
    let u = per(Quantity::U, &|j| format!("u_{j}  follower {j}"))?;
    let mut chi = Vec::new();
    let mut filter = Vec::new();
    for j in 0..nf {
        for i in 1..=sc.n {
            let label = format!("χ̂_{},{i}  follower {}, i = {i}", j + 1, j + 1);
            chi.push(line(
                take(layout.col(Quantity::ChiHat, j, i))?,
                label,
                j + 1,
                i - 1,
                1.6,
            ));
        }
        let alpha = take(layout.col(Quantity::Alpha, j, 1))?;
        let zeta = take(layout.col(Quantity::Zeta, j, 1))?;
        filter.push(vec![
            line(alpha, format!("α_{},1  virtual control", j + 1), j + 1, 0, 2.4),
            line(zeta, format!("ζ_{},1  filter output", j + 1), 0, 1, 1.2),
        ]);
    }
    Ok(Lines {
        z1,
        outputs,
        u,
        chi,
        filter,
        columns,
    })
}

/// The figures of [`crate::report::plot`] (Zhu & Li 2025, Figs. 4-6) over the trajectories'
/// columns; `shaded[j]` are follower j's intervals. Checks that every column exists.
pub fn figures(
    table: &Table,
    path: &Path,
    sc: &Scenario,
    shaded: &[Vec<Interval>],
) -> Result<(Vec<Figure>, Columns), ReportError> {
    let l = lines(table, path, sc)?;
    let all: Vec<Span> = spans(shaded.iter().flatten());
    let t_pred = sc.t_pred();
    let t_end = table.rows.last().map_or(sc.t_end, |r| r[RowLayout::T]);
    let t_line = (t_pred <= t_end).then_some(t_pred);
    let band = Band {
        nu: sc.law.nu,
        label: sc.nu.to_string(),
    };
    let fig = |id: &str, title: &str, y_label: &str, lines: Vec<Line>, spans: Vec<Span>| Figure {
        id: id.into(),
        title: title.into(),
        y_label: y_label.into(),
        lines,
        spans,
        band: None,
        t_line,
        view: None,
        robust_y: id == "control" || id.starts_with("filter_"),
    };
    let mut z1_fig = fig(
        "z1",
        "Consensus tracking errors z_j,1(t)",
        "z_j,1",
        l.z1.clone(),
        all.clone(),
    );
    z1_fig.band = Some(band.clone());
    let x0 = if t_pred < t_end {
        t_pred - 0.04 * (t_end - t_pred)
    } else {
        0.5 * t_end
    };
    let mut zoom = fig(
        "z1_zoom",
        "z_j,1(t) after t = T: |z| ≤ 3ν (zoom)",
        "z_j,1",
        l.z1,
        all.clone(),
    );
    zoom.band = Some(band);
    zoom.view = Some(View {
        x0: x0.max(0.0),
        x1: t_end,
        y0: -3.0 * sc.law.nu,
        y1: 3.0 * sc.law.nu,
    });
    let outputs = "Outputs y_j(t) of the followers and y_0(t) of the leader";
    let mut out = vec![
        z1_fig,
        zoom,
        fig("outputs", outputs, "y_j, y_0", l.outputs, all.clone()),
        fig("control", "Control inputs u_j(t)", "u_j", l.u, all.clone()),
        fig("chi_hat", "Adaptive parameter estimates χ̂_j,i(t)", "χ̂_j,i", l.chi, all),
    ];
    for (j, lines) in l.filter.into_iter().enumerate() {
        let id = format!("filter_{}", j + 1);
        let title = format!(
            "Virtual control α_{0},1(t) and command-filter output ζ_{0},1(t), follower {0}",
            j + 1
        );
        let own = spans(shaded.get(j).into_iter().flatten());
        out.push(fig(&id, &title, &format!("α_{0},1, ζ_{0},1", j + 1), lines, own));
    }
    Ok((out, l.columns))
}

/// Intervals as spans, each once (the same interval of two followers is one span).
fn spans<'a>(it: impl Iterator<Item = &'a Interval>) -> Vec<Span> {
    let mut out: Vec<Span> = Vec::new();
    for i in it {
        let s = Span {
            t0: i.t0,
            t1: i.t1,
            label: i.label.clone(),
        };
        if !out.contains(&s) {
            out.push(s);
        }
    }
    out
}

/// The settling table: one row per follower of summary.json's `followers`.
pub fn settling(summary: &Value, path: &Path) -> Result<Vec<SettlingRow>, ReportError> {
    let list = summary["followers"]
        .as_array()
        .ok_or_else(|| ReportError::field(path, "followers", "expected an array"))?;
    let t_pred = summary["T"].as_f64();
    list.iter()
        .enumerate()
        .map(|(i, f)| {
            let num = |k: &str, nullable: bool| -> Result<Option<f64>, ReportError> {
                match &f[k] {
                    Value::Null if nullable => Ok(None),
                    v => v.as_f64().map(Some).ok_or_else(|| {
                        ReportError::field(
                            path,
                            format!("followers[{i}].{k}"),
                            format!("expected a number, got {v}"),
                        )
                    }),
                }
            };
            Ok(SettlingRow {
                agent: f["agent"].as_u64().unwrap_or(i as u64 + 1),
                settling_time_s: num("settling_time_s", true)?,
                t_pred,
                settled_within_t: f["settled_within_T"].as_bool().ok_or_else(|| {
                    ReportError::field(
                        path,
                        format!("followers[{i}].settled_within_T"),
                        "expected true or false",
                    )
                })?,
                max_abs_z1_after_t: num("max_abs_z1_after_T", true)?,
                max_abs_u: num("max_abs_u", true)?,
            })
        })
        .collect()
}

/// The summary's counts as (name, value) rows: the in-process facts, then every entry of
/// `distributed` (nested objects flattened to `a.b`, arrays joined with " / ") but the
/// missing ranges and the node reports, which the timeline and the node table show.
pub fn counts(summary: &Value) -> Vec<(String, String)> {
    let mut out = vec![("run".to_string(), summary["run"].as_str().unwrap_or("-").to_string())];
    for k in [
        "steps_computed",
        "integrator",
        "all_settled_within_T",
        "worst_settling_time_s",
    ] {
        if let Some(v) = summary.get(k) {
            out.push((k.to_string(), cell(v)));
        }
    }
    if let Some(d) = summary.get("divergence").filter(|d| !d.is_null()) {
        out.push(("divergence".into(), d.to_string()));
    }
    if let Some(d) = summary.get("distributed").and_then(Value::as_object) {
        for (k, v) in d {
            match (k.as_str(), v) {
                ("missing" | "nodes", _) => {}
                (_, Value::Object(m)) => {
                    let total: u64 = m.values().filter_map(Value::as_u64).sum();
                    if m.values().all(|v| v.is_u64()) && !m.is_empty() {
                        out.push((format!("{k} (total)"), total.to_string()));
                    }
                    out.extend(m.iter().map(|(kk, vv)| (format!("{k}.{kk}"), cell(vv))));
                }
                _ => out.push((k.clone(), cell(v))),
            }
        }
    }
    out
}

fn cell(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::String(s) => s.clone(),
        Value::Array(a) => a.iter().map(cell).collect::<Vec<_>>().join(" / "),
        v => v.to_string(),
    }
}

/// The timeline: the scenario's faults, the links down, the followers' missing controller states, the nodes' exits and restarts
/// (events.log), soak.sh's faults (faults.tsv) and the plant's view of follower outages.
pub fn timeline(
    sc: &Scenario,
    t_end: f64,
    (links, no_state): (&[Vec<Interval>], &[Vec<Interval>]),
    outages: &[NodeOutage],
    events: &[(Option<u64>, String)],
    faults: &[Fault],
    plant_outages: &[(u64, Option<u64>, u64)],
) -> Timeline {
    let mut tl = Timeline {
        t_end,
        ..Timeline::default()
    };
    let t = |k: u64| sc.timing.t(k);
    for f in &sc.as_written().faults {
        let what = match (f.loss, f.delay_steps) {
            (Some(p), _) => format!("loss p = {p}"),
            (_, Some(m)) => format!("delay {m} steps"),
            _ => "drop".into(),
        };
        let lane = tl.lane("scenario faults");
        let (t0, t1) = (f.from.unwrap_or(0.0), f.until.unwrap_or(t_end).min(t_end));
        tl.bars
            .push(Bar::new(lane, t0, t1, format!("link {}: {what}", f.link), "fault"));
    }
    for i in links.iter().flatten() {
        let lane = tl.lane(i.label.trim_end_matches(" down"));
        tl.bars.push(Bar::new(lane, i.t0, i.t1, i.label.clone(), "down"));
    }
    for (j, iv) in no_state.iter().enumerate() {
        for i in iv {
            let lane = tl.lane(&format!("follower_{}", j + 1));
            let label = format!("follower_{}: {}", j + 1, i.label);
            tl.bars.push(Bar::new(lane, i.t0, i.t1, label, "outage"));
        }
    }
    for f in faults {
        let lane = tl.lane(&format!("fault {}", f.target));
        let t0 = t(f.at.or(f.scheduled).unwrap_or(0));
        let t1 = f.ended.map_or(t0, t);
        tl.bars.push(Bar::new(
            lane,
            t0,
            t1,
            format!("{} ({})", f.describe(), f.status),
            "fault",
        ));
        if let Some(r) = f.recovered {
            tl.marks.push(Mark::new(
                lane,
                t(r),
                format!("{}: recovered", f.describe()),
                "recovered",
            ));
        }
    }
    // the nodes' lanes in launch order: recorder, leader, followers by index, plant
    let mut nodes: Vec<&str> = events.iter().filter_map(|(_, w)| w.split_whitespace().nth(1)).collect();
    nodes.extend(outages.iter().map(|o| o.node.as_str()));
    nodes.sort_by_key(|n| node_order(n));
    nodes.dedup();
    for n in nodes {
        tl.lane(n);
    }
    for o in outages {
        let lane = tl.lane(&o.node);
        let t0 = t(o.exit_step.unwrap_or(0));
        let t1 = o.restart_step.map_or(t_end, t);
        let rc = o.rc.map_or("no status".into(), |r| format!("rc {r}"));
        let back = o
            .down_s
            .map_or("not restarted".into(), |d| format!("restarted after {d:.1} s"));
        tl.bars.push(Bar::new(
            lane,
            t0,
            t1,
            format!("{} down ({rc}), {back}", o.node),
            "outage",
        ));
    }
    for (step, what) in events {
        let node = what.split_whitespace().nth(1).unwrap_or("?").to_string();
        let lane = tl.lane(&node);
        tl.marks
            .push(Mark::new(lane, step.map_or(0.0, t), what.clone(), "event"));
    }
    for &(from, back, j) in plant_outages {
        let lane = tl.lane(&format!("follower_{j} (plant's view)"));
        let t1 = back.map_or(t_end, t);
        tl.bars.push(Bar::new(
            lane,
            t(from),
            t1,
            format!("plant heard no control of follower {j}"),
            "outage",
        ));
    }
    tl
}

/// Where node `name` comes in launch order (then by name).
fn node_order(name: &str) -> (u8, u64, String) {
    let j = name.strip_prefix("follower_").and_then(|j| j.parse().ok());
    let rank = match (name, j) {
        ("recorder", _) => 0,
        ("leader", _) => 1,
        (_, Some(_)) => 2,
        ("plant", _) => 3,
        _ => 4,
    };
    (rank, j.unwrap_or(0), name.to_string())
}

/// events.log's `start`, `exit`, `restart` and `hold` lines as (step, "start NAME ..."): the words after the step.
pub fn events(text: &str) -> Vec<(Option<u64>, String)> {
    text.lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            let step = w.get(1)?.strip_prefix("step=")?;
            matches!(
                w.get(2),
                Some(&"start") | Some(&"exit") | Some(&"restart") | Some(&"hold")
            )
            .then(|| (step.parse().ok(), w[2..].join(" ")))
        })
        .collect()
}

/// The plant's outages of its followers from the node reports: (from step, back at step,
/// follower), as the plant's report lines hold them.
pub fn plant_outages(reports: &[(String, Vec<Value>)]) -> Vec<(u64, Option<u64>, u64)> {
    reports
        .iter()
        .filter(|(n, _)| n == "plant")
        .flat_map(|(_, v)| v.iter())
        .filter_map(|r| r["outages"].as_array())
        .flatten()
        .filter_map(|o| {
            Some((
                o["from_step"].as_u64()?,
                o["back_at_step"].as_u64(),
                o["follower"].as_u64()?,
            ))
        })
        .collect()
}
