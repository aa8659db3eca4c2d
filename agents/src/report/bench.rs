//! bench.sh's table (`mas bench-report`): from bench.sh's run directories, one row per measure
//! (value and its ratio to the ping-pong yardstick or the paper example's rate), written as
//! bench.json and rendered as a Markdown table.

use super::bench_stats::Stats;
use super::files::{median, read_json, read_optional, read_text, ReportError};
use super::samples::{lockstep_samples_per_step, SamplesPerStep};
use crate::scenario::Scenario;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

/// One row: `value` in `unit` shown with `decimals`; None: the run failed or was not run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchRow {
    pub measure: String,
    pub value: Option<f64>,
    pub unit: String,
    pub decimals: usize,
    pub ratio: String,
}

/// The number after `key` (and anything up to ": " if `colon`) in a text: `median 137.4`.
fn number_after(text: &str, key: &str, colon: bool) -> Option<f64> {
    let mut rest = &text[text.find(key)? + key.len()..];
    if colon {
        rest = &rest[rest.find(':')? + 1..];
    }
    let rest = rest.trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

struct Bench<'a> {
    d: &'a Path,
    rows: Vec<BenchRow>,
    ncpu: usize,
}

impl Bench<'_> {
    fn row(&mut self, measure: &str, value: Option<f64>, unit: &str, decimals: usize, ratio: String) {
        self.rows.push(BenchRow {
            measure: measure.into(),
            value,
            unit: unit.into(),
            decimals,
            ratio,
        });
    }

    fn stats(&self, run: &str, node: &str) -> Result<Stats, ReportError> {
        Stats::read(&self.d.join(run).join("stats").join(format!("{node}.csv")))
    }

    /// us of CPU (all cores) per step and the busy share between 20 % and 80 % of a run (RUN.cpu).
    fn cpu_per_step(&self, run: &str) -> Option<(f64, f64)> {
        let text = read_optional(&self.d.join(format!("{run}.cpu"))).ok()??;
        let p: Vec<&str> = text.trim().split('|').collect();
        let jiffies = |s: &str| -> Vec<i64> {
            s.split_whitespace()
                .skip(1)
                .take(8)
                .filter_map(|v| v.parse().ok())
                .collect()
        };
        let (ja, jb) = (jiffies(p.first()?), jiffies(p.get(1)?));
        if ja.len() < 8 || jb.len() < 8 {
            return None;
        }
        let n = |i: usize| p.get(i).and_then(|v| v.parse::<i64>().ok());
        let busy: i64 = [0, 1, 2, 5, 6, 7].iter().map(|&i| jb[i] - ja[i]).sum();
        let total = busy + (jb[3] - ja[3]) + (jb[4] - ja[4]);
        let secs = (n(5)? - n(4)?) as f64 / 1e9;
        let share = busy as f64 / total as f64;
        Some((share * self.ncpu as f64 * secs / (n(3)? - n(2)?) as f64 * 1e6, share))
    }

    /// Whether every follower entered the band and stayed in it for the last second, else why not.
    fn tracks(&self, run: &str) -> String {
        if let Ok(s) = read_json(&self.d.join(run).join("summary.json")) {
            let end = s.pointer("/scenario/timing/t_end").and_then(Value::as_f64);
            if let (Some(end), Some(fs)) = (end, s.get("followers").and_then(Value::as_array)) {
                let ok = fs
                    .iter()
                    .all(|f| f["settling_time_s"].as_f64().is_some_and(|t| t <= end - 1.0));
                return if ok {
                    "tracks (all in the band)"
                } else {
                    "does not track (a follower out of the band)"
                }
                .into();
            }
        }
        let log = read_optional(&self.d.join(run).join("logs/plant.log"))
            .ok()
            .flatten()
            .unwrap_or_default();
        match log.find("diverged: follower ").map(|i| &log[i + "diverged: ".len()..]) {
            Some(r) => match r.find(" s") {
                Some(e) => format!("diverged: {}", &r[..e + 2]),
                None => "failed (see the plant's log)".into(),
            },
            None => "failed (see the plant's log)".into(),
        }
    }
}

pub struct BenchInput<'a> {
    pub dir: &'a Path,
    /// Wall time of the in-process simulator's run [ns].
    pub sim_ns: u64,
    pub t_end: f64,
    pub ncpu: usize,
}

/// The rows of bench.sh's table; an error names a run file the table cannot do without.
pub fn bench_rows(i: &BenchInput) -> Result<Vec<BenchRow>, ReportError> {
    let mut b = Bench {
        d: i.dir,
        rows: Vec::new(),
        ncpu: i.ncpu,
    };
    let pp = i.dir.join("pingpong.txt");
    let txt = read_text(&pp)?;
    let need = |v: Option<f64>, f: &str| v.ok_or_else(|| ReportError::field(&pp, f, "not found"));
    let rtt = need(number_after(&txt, "median", false), "median")?;
    let rtt_cpu = need(
        number_after(&txt, "CPU us per round trip", true),
        "CPU us per round trip",
    )?;
    let rtt99 = need(number_after(&txt, "p99", false), "p99")?;
    let plant = b.stats("lockstep", "plant")?;
    let (steps_s, steps) = plant.rate().ok_or_else(|| {
        ReportError::field(
            &i.dir.join("lockstep/stats/plant.csv"),
            "meas_pub_ns",
            "fewer than 102 steps",
        )
    })?;
    b.row(
        "ping-pong round trip, 2 ros2-client processes (median)",
        Some(rtt),
        "us",
        1,
        format!("1 (yardstick); p99 {rtt99:.1} us"),
    );
    b.row(
        "  CPU per round trip of one side (writes 1, takes 1 sample)",
        Some(rtt_cpu),
        "us",
        1,
        format!("{:.2} x RTT", rtt_cpu / rtt),
    );
    let step_us = 1e6 / steps_s;
    b.row(
        "lockstep, paper example, 7 processes",
        Some(steps_s),
        "st/s",
        0,
        format!("step = {:.1} x RTT ({step_us:.0} us)", step_us / rtt),
    );
    lockstep_variants(&mut b, steps_s, rtt, &steps)?;
    time_split(&mut b, &plant, &steps, rtt, step_us)?;
    for (run, label) in [("lockstep", "7 processes"), ("chain16", "19 processes")] {
        if let Some((c, busy)) = b.cpu_per_step(run) {
            let n = b.ncpu;
            b.row(
                &format!("  CPU per step, all {label} (20-80 % of the run)"),
                Some(c),
                "us",
                0,
                format!(
                    "busy {:.0} % of {n} cores; floor = CPU / {n} cores = {:.1} x RTT",
                    busy * 100.0,
                    c / n as f64 / rtt
                ),
            );
            per_sample_row(&mut b, run, c, rtt_cpu);
        }
    }
    let sim_steps = i.t_end / 1e-3 + 1.0;
    let sim_rate = sim_steps / (i.sim_ns as f64 / 1e9);
    b.row(
        "in-process simulator, same scenario",
        Some(sim_rate),
        "st/s",
        0,
        format!("{:.0} x lockstep (incl. start-up, CSV)", sim_rate / steps_s),
    );
    dst_rows(&mut b);
    realtime_rows(&mut b, rtt)?;
    scale_rows(&mut b, steps_s)?;
    Ok(b.rows)
}

/// CPU per step over the samples a step writes and delivers ([`lockstep_samples_per_step`], of
/// RUN/scenario.toml), against a ping-pong side's CPU per round trip (one written, one taken).
fn per_sample_row(b: &mut Bench, run: &str, cpu_step: f64, rtt_cpu: f64) {
    let sc = Scenario::load(Some(&b.d.join(run).join("scenario.toml")), &[]);
    let Ok(s) = sc.as_ref().map(lockstep_samples_per_step) else {
        return b.row(
            "    CPU per sample written",
            None,
            "",
            0,
            format!("{run}/scenario.toml unreadable"),
        );
    };
    let SamplesPerStep { written, delivered } = s;
    let per_event = cpu_step / (written + delivered);
    b.row(
        "    CPU per sample written / per sample delivered",
        Some(cpu_step / written),
        "us",
        1,
        format!(
            "{:.1} us per delivered ({written:.1} written, {delivered:.1} delivered a step); \
             per write or take {:.2} x a ping-pong side's",
            cpu_step / delivered,
            per_event / (rtt_cpu / 2.0)
        ),
    );
}

fn lockstep_variants(b: &mut Bench, steps_s: f64, rtt: f64, steps: &[u64]) -> Result<(), ReportError> {
    let (nopin, _) = b.stats("nopin", "plant")?.rate().unwrap_or((f64::NAN, vec![]));
    b.row(
        "  the same, --no-pin (the kernel places every node)",
        Some(nopin),
        "st/s",
        0,
        format!("{:.2} x pinned; step = {:.1} x RTT", nopin / steps_s, 1e6 / nopin / rtt),
    );
    let (restart, _) = b.stats("restart", "plant")?.rate().unwrap_or((f64::NAN, vec![]));
    b.row(
        "  the same, --restart (plant, followers checkpoint each step)",
        Some(restart),
        "st/s",
        0,
        format!("{:.2} x without --restart", restart / steps_s),
    );
    let killed = b.stats("killed", "follower_4").ok().and_then(|f4| {
        let n = steps.last()? + 1;
        let before = f4.window_rate(n / 10, n * 3 / 10)?;
        Some((
            before,
            f4.window_rate(n * 4 / 10, n * 6 / 10)?,
            f4.window_rate(n * 7 / 10, n)?,
        ))
    });
    match killed {
        Some((before, between, after)) => b.row(
            "  the same, --restart, follower_1 killed at 30 %, plant at 60 %",
            Some(before),
            "st/s",
            0,
            format!(
                "before the kills; {:.2} x between, {:.2} x after",
                between / before,
                after / before
            ),
        ),
        None => b.row(
            "  the same, --restart, follower_1 and plant killed",
            None,
            "",
            0,
            "no rates (see killed/)".into(),
        ),
    }
    let (expr, _) = b.stats("lockstep_expr", "plant")?.rate().unwrap_or((f64::NAN, vec![]));
    b.row(
        "lockstep, paper_expr.toml (plant, leader as expressions)",
        Some(expr),
        "st/s",
        0,
        format!("{:.3} x the built-in model's rate", expr / steps_s),
    );
    Ok(())
}

fn time_split(b: &mut Bench, plant: &Stats, steps: &[u64], rtt: f64, step_us: f64) -> Result<(), ReportError> {
    let fol: Vec<(usize, Stats)> = (1..=4)
        .map(|j| Ok((j, b.stats("lockstep", &format!("follower_{j}"))?)))
        .collect::<Result<_, ReportError>>()?;
    let f = |j: usize| &fol[j - 1].1;
    let med = |mut xs: Vec<f64>| median(&mut xs).map_or(f64::NAN, |m| m / 1e3);
    let all = |g: &dyn Fn(&Stats, u64) -> Option<i64>| -> Vec<f64> {
        fol.iter()
            .flat_map(|(_, s)| steps.iter().filter_map(move |&k| g(s, k).map(|v| v as f64)))
            .collect()
    };
    let p2f = med(all(&|s, k| {
        Some(s.get(k, "meas_recv_ns")? - plant.get(k, "meas_pub_ns")?)
    }));
    // follower -> neighbours: the neighbour's state publication to the input being ready (2->1, 2->3, 3->4)
    let f2n = med([(2, 1), (2, 3), (3, 4)]
        .iter()
        .flat_map(|&(i, j)| {
            steps
                .iter()
                .filter_map(move |&k| Some((f(j).get(k, "inputs_ready_ns")? - f(i).get(k, "state_pub_ns")?) as f64))
        })
        .collect());
    let f2p = med(steps
        .iter()
        .filter_map(|&k| {
            let last = fol
                .iter()
                .map(|(_, s)| s.get(k, "control_pub_ns"))
                .collect::<Option<Vec<_>>>()?
                .into_iter()
                .max()?;
            Some((plant.get(k, "controls_done_ns")? - last) as f64)
        })
        .collect());
    let compute = med(all(&|s, k| {
        Some(s.get(k, "control_pub_ns")? - s.get(k, "inputs_ready_ns")?)
    }));
    let ow = rtt / 2.0;
    b.row(
        "  plant -> follower (measurement, median)",
        Some(p2f),
        "us",
        1,
        format!("{:.1} x one-way (RTT/2)", p2f / ow),
    );
    b.row(
        "  follower -> neighbours (state, median)",
        Some(f2n),
        "us",
        1,
        format!("{:.1} x one-way", f2n / ow),
    );
    b.row(
        "  follower -> plant (last control, median)",
        Some(f2p),
        "us",
        1,
        format!("{:.1} x one-way", f2p / ow),
    );
    b.row(
        "  follower compute + publish (median)",
        Some(compute),
        "us",
        1,
        format!("{:.1} % of a step", compute / step_us * 100.0),
    );
    Ok(())
}

fn dst_rows(b: &mut Bench) {
    for (name, label) in [
        ("paper", "4 followers x 101 steps"),
        ("chain16", "16 followers x 51 steps"),
    ] {
        let txt = read_optional(&b.d.join(format!("dst_{name}.txt")))
            .ok()
            .flatten()
            .unwrap_or_default();
        let parsed = txt.lines().find_map(dst_line);
        match parsed {
            Some((n, failed, rate)) => b.row(
                &format!("mas dst, {label}, all faults"),
                Some(rate),
                "/s",
                0,
                format!("schedules per second, one core; {failed} of {n} failed"),
            ),
            None => b.row(&format!("mas dst, {label}"), None, "", 0, String::new()),
        }
    }
}

/// `mas dst`'s summary line, "dst: N schedules (F failed) of ... : R schedules/s; ...": (N, F, R).
fn dst_line(l: &str) -> Option<(u64, u64, f64)> {
    let r = &l[l.find("dst: ")? + 5..];
    let (n, r) = r.split_once(" schedules (")?;
    let (failed, r) = r.split_once(" failed)")?;
    let rate = r
        .split_once(" schedules/s")?
        .0
        .rsplit(' ')
        .next()?
        .parse::<f64>()
        .ok()?;
    Some((n.parse().ok()?, failed.parse().ok()?, rate))
}

fn realtime_rows(b: &mut Bench, rtt: f64) -> Result<(), ReportError> {
    let rt = read_json(&b.d.join("realtime/stats/plant.json"))?;
    let g = |v: &Value, k: &str| v.pointer(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    let (rate, target) = (g(&rt, "/achieved_rate_hz"), g(&rt, "/target_rate_hz"));
    b.row(
        "real time dt = 1 ms: achieved rate",
        Some(rate),
        "Hz",
        1,
        format!("{:.4} of target", rate / target),
    );
    let l = |k: &str| g(&rt, &format!("/meas_to_control_us/{k}"));
    b.row(
        "  measurement -> control latency p50 / p90 / p99",
        Some(l("p50")),
        "us",
        0,
        format!("p90 {:.0}, p99 {:.0}, max {:.0} us", l("p90"), l("p99"), l("max")),
    );
    b.row(
        "  controls received / expected",
        Some(g(&rt, "/controls_received")),
        "",
        0,
        format!("of {}", g(&rt, "/controls_expected")),
    );
    let t = b.tracks("realtime");
    b.row("  tracking, 4 followers", None, "-", 0, t);
    if let Some((c, busy)) = b.cpu_per_step("realtime") {
        let n = b.ncpu;
        b.row(
            "  CPU per step, all 7 processes (20-80 % of the run)",
            Some(c),
            "us",
            0,
            format!("busy {:.0} % of {n} cores", busy * 100.0),
        );
    }
    // the transport alone in the same pattern: its p99 is what the control path cannot beat
    for n in [4, 8] {
        let f = read_optional(&b.d.join(format!("fan{n}.txt")))
            .ok()
            .flatten()
            .unwrap_or_default();
        let echoes = f.find("echoes: ").and_then(|i| {
            let (a, r) = f[i + 8..].split_once(" of ")?;
            Some((
                a.parse::<u64>().ok()?,
                r.split(|c: char| !c.is_ascii_digit()).next()?.parse::<u64>().ok()?,
            ))
        });
        match (
            number_after(&f, "median", false),
            number_after(&f, "p99", false),
            echoes,
        ) {
            (Some(p50), Some(p99), Some((e, of))) => {
                let cpu = b.cpu_per_step(&format!("fan{n}")).map_or(String::new(), |(c, busy)| {
                    format!("; CPU {c:.0} us per round, busy {:.0} %", busy * 100.0)
                });
                b.row(
                    &format!("  transport alone: 1 ping -> {n} pongs every 1 ms, p50 / p99"),
                    Some(p50),
                    "us",
                    0,
                    format!("p99 {p99:.0} us = {:.1} x RTT; echoes {e} of {of}{cpu}", p99 / rtt),
                );
            }
            _ => b.row(
                &format!("  transport alone: 1 ping -> {n} pongs every 1 ms"),
                None,
                "",
                0,
                String::new(),
            ),
        }
    }
    Ok(())
}

fn scale_rows(b: &mut Bench, steps_s: f64) -> Result<(), ReportError> {
    for (run, label) in [
        ("chain16", "16 followers (19 processes)"),
        ("chain32", "32 followers (35 processes)"),
    ] {
        let (r, _) = b.stats(run, "plant")?.rate().unwrap_or((f64::NAN, vec![]));
        b.row(
            &format!("lockstep, {label}"),
            Some(r),
            "st/s",
            0,
            format!("{:.2} x the 4-follower rate", r / steps_s),
        );
    }
    match b.stats("hosts32", "plant").ok().and_then(|s| s.rate()) {
        Some((h, _)) => b.row(
            "lockstep, 32 followers on four netns hosts",
            Some(h),
            "st/s",
            0,
            format!("{:.2} x the 4-follower rate", h / steps_s),
        ),
        None => b.row(
            "lockstep, 32 followers on four netns hosts",
            None,
            "not run",
            0,
            "needs root and iproute2".into(),
        ),
    }
    for n in [8, 16] {
        let t = b.tracks(&format!("rt{n}"));
        match read_json(&b.d.join(format!("rt{n}/stats/plant.json"))) {
            Ok(r) => {
                let g = |k: &str| r.pointer(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
                b.row(
                    &format!("real time dt = 1 ms, {n} followers: rate, p99 latency"),
                    Some(g("/achieved_rate_hz")),
                    "Hz",
                    1,
                    format!(
                        "p50 {:.0}, p99 {:.0} us; controls {} of {}; {t}",
                        g("/meas_to_control_us/p50"),
                        g("/meas_to_control_us/p99"),
                        g("/controls_received"),
                        g("/controls_expected")
                    ),
                );
            }
            Err(_) => b.row(&format!("real time dt = 1 ms, {n} followers"), None, "", 0, t),
        }
    }
    for (name, label) in [("signed", "signed (AES-GMAC)"), ("encrypted", "encrypted (AES-GCM)")] {
        let (r, _) = b.stats(name, "plant")?.rate().unwrap_or((f64::NAN, vec![]));
        b.row(
            &format!("lockstep, paper example, DDS Security {label}"),
            Some(r),
            "st/s",
            0,
            format!("{:.2} x plain", r / steps_s),
        );
    }
    Ok(())
}

/// The Markdown table of the rows (a row without a value shows its unit, else "failed").
pub fn bench_markdown(rows: &[BenchRow]) -> String {
    let mut s = String::from("| measure | value | ratio |\n| --- | --- | --- |\n");
    for r in rows {
        let value = match r.value {
            Some(v) if r.unit.is_empty() => format!("{v:.p$}", p = r.decimals),
            Some(v) => format!("{v:.p$} {}", r.unit, p = r.decimals),
            None if r.unit.is_empty() => "failed".into(),
            None => r.unit.clone(),
        };
        s.push_str(&format!("| {} | {value} | {} |\n", r.measure.trim(), r.ratio));
    }
    s
}

/// Reads bench.sh's run directories in DIR, writes DIR/bench.json and DIR/bench.md; returns the
/// Markdown.
pub fn write_bench_report(i: &BenchInput) -> Result<String, ReportError> {
    let rows = bench_rows(i)?;
    let md = bench_markdown(&rows);
    let write = |name: &str, text: String| {
        let path = i.dir.join(name);
        std::fs::write(&path, text).map_err(|error| ReportError::Io { path, error })
    };
    let json = serde_json::json!({"t_end": i.t_end, "cores": i.ncpu, "rows": rows});
    write(
        "bench.json",
        serde_json::to_string_pretty(&json).unwrap_or_default() + "\n",
    )?;
    write("bench.md", md.clone())?;
    Ok(md)
}

#[cfg(test)]
#[path = "bench_tests.rs"]
mod tests;
