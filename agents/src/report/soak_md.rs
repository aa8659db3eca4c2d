//! soak.md: the soak's report ([`super::soak::SoakReport`]) for humans. Tests read soak.json.

use super::soak::{Fault, SoakReport};
use serde_json::Value;
use std::fmt::Write;

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map_or("-".into(), |v| v.to_string())
}

fn f2(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

fn f5(v: Option<f64>) -> String {
    v.map_or("nan".into(), |v| format!("{v:.5}"))
}

fn val(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::String(s) => s.clone(),
        Value::Array(a) => format!("[{}]", a.iter().map(val).collect::<Vec<_>>().join(", ")),
        v => v.to_string(),
    }
}

/// "#2 kill leader, #3 kill plant", or "none (unexplained)".
fn faults_text(faults: &[Fault], ns: &[u32]) -> String {
    let d: Vec<String> = ns
        .iter()
        .filter_map(|n| faults.iter().find(|f| f.n == *n).map(Fault::describe))
        .collect();
    if d.is_empty() {
        "none (unexplained)".into()
    } else {
        d.join(", ")
    }
}

fn faults_section(r: &SoakReport, s: &mut String) {
    s.push_str(
        "## Faults injected\n\n\
         Steps are the plant's (its progress file, every 10 steps). Lasted: from the injection until the\n\
         fault was over (restart started, SIGCONT, link restored); recovered: from the injection until\n\
         the node was back and the plant had gone on for 300 steps.\n\n\
         | # | kind | target | scheduled step | at step | over at step | lasted [s] | recovered at step | recovered after [s] | status |\n\
         |---|------|--------|----------------|---------|--------------|------------|-------------------|---------------------|--------|\n",
    );
    for f in &r.faults {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            f.n,
            f.kind,
            f.target,
            opt(f.scheduled),
            opt(f.at),
            opt(f.ended),
            f2(f.lasted_s),
            opt(f.recovered),
            f2(f.took_s),
            f.status
        );
    }
    s.push_str("\n## Outages per node (events.log)\n\n");
    s.push_str("| node | exit at step | rc | down [s] (exit to restart) | restarted at step |\n");
    s.push_str("|------|--------------|----|----------------------------|-------------------|\n");
    for o in &r.node_outages {
        let down = o.down_s.map_or("not restarted".into(), |d| format!("{d:.2}"));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {down} | {} |",
            o.node,
            opt(o.exit_step),
            opt(o.rc),
            opt(o.restart_step)
        );
    }
    s.push('\n');
}

fn plant_section(r: &SoakReport, s: &mut String) {
    let p = |k: &str| val(&r.plant[k]);
    let _ = write!(
        s,
        "## Follower outages seen by the plant (summary distributed.nodes.plant)\n\n\
         Plant resumed from a checkpoint: {} time(s), the last from step {}; would_block (all nodes): {}; \
         deadline misses per follower: {}; steps with dropped links: {}.\n\n\
         | follower | from step | back at step | seconds | fault |\n\
         |----------|-----------|--------------|---------|-------|\n",
        p("plant_resumes"),
        p("resumed_from_step"),
        p("would_block"),
        p("deadline_misses"),
        p("steps_with_dropped_links")
    );
    for o in &r.follower_outages {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {} |",
            val(&o.follower),
            o.from_step,
            o.back_at_step.map_or("never".into(), |b| b.to_string()),
            o.seconds,
            faults_text(&r.faults, &o.faults)
        );
    }
    if r.follower_outages.is_empty() {
        s.push_str("| - | - | - | - | (none reported) |\n");
    }
    let rows = &r.rows;
    let _ = write!(
        s,
        "\n## Rows recorded\n\nrows recorded: {} of {} expected (steps + 1); rows with every cell: {}; missing samples: {}\n\n",
        rows.recorded,
        rows.expected,
        rows.complete,
        val(&rows.missing_samples)
    );
    s.push_str("## Cells missing (summary distributed.missing)\n\n");
    s.push_str("| topic | agent | count | step ranges | fault |\n|-------|-------|-------|-------------|-------|\n");
    for m in &r.missing {
        let mut shown: Vec<String> = m
            .ranges
            .iter()
            .take(6)
            .map(|x| format!("{}-{}", x.from, x.to))
            .collect();
        if m.ranges.len() > 6 {
            shown.push(format!("... ({} ranges)", m.ranges.len()));
        }
        let mut why: Vec<String> = m.ranges.iter().map(|x| faults_text(&r.faults, &x.faults)).collect();
        why.sort();
        why.dedup();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            m.topic,
            val(&m.agent),
            m.count,
            shown.join(", "),
            why.join("; ")
        );
    }
    if r.missing.is_empty() {
        s.push_str("| - | - | 0 | - | (nothing missing) |\n");
    }
    s.push('\n');
}

fn band_section(r: &SoakReport, s: &mut String) {
    let _ = write!(
        s,
        "## Back in the band\n\n\
         nu = {:.5}. After the last fault's recovery: steps {}..{}; last 10 %: steps {}..{} (t = {:.3}..{:.3} s). Columns z<j>_1.\n\n\
         | follower | max abs(z1) after the last recovery | max abs(z1) on the last 10 % | empty cells on the last 10 % | back in band |\n\
         |----------|-------------------------------------|------------------------------|------------------------------|--------------|\n",
        r.nu,
        r.last_recovery_step,
        r.steps,
        r.tail_from_step,
        r.steps,
        r.tail_from_step as f64 * r.dt,
        r.steps as f64 * r.dt
    );
    for b in &r.band {
        if !b.column_present {
            let _ = writeln!(s, "| {} | - | - | - | no (no column z{}_1) |", b.follower, b.follower);
            continue;
        }
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            b.follower,
            f5(b.max_abs_z1_after_last_recovery),
            f5(b.max_abs_z1_last_10pct),
            b.empty_cells_last_10pct,
            if b.in_band { "yes" } else { "no" }
        );
    }
    let _ = write!(
        s,
        "\nmax abs(z1) over all followers after the last fault's recovery (step {}): {:.5}\n\n",
        r.last_recovery_step, r.max_abs_z1_after_last_recovery
    );
}

/// soak.md of a report.
pub fn render(r: &SoakReport) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "# Soak run: paper.toml, t_end = {} s ({} steps), seed {}\n\n\
         ROS_DOMAIN_ID {}, launch.sh exit status {}, wall time {:.2} s; run directory {}.\n\n",
        r.t_end,
        r.steps,
        r.seed,
        r.domain,
        r.launch_rc,
        r.wall_s,
        r.out.display()
    );
    faults_section(r, &mut s);
    plant_section(r, &mut s);
    band_section(r, &mut s);
    s.push_str("## Node errors (logs/*.log)\n\n");
    for e in &r.node_errors {
        let _ = writeln!(s, "- {}: `{}`", e.log, e.line);
    }
    if r.node_error_count == 0 {
        s.push_str("(none)\n");
    }
    s.push('\n');
    if r.launch_rc == 0 {
        s.push_str("The run completed: launch.sh exit status 0.\n");
    } else {
        let named: Vec<String> = r.launch_failed.iter().map(|(n, c)| format!("{n} (exit {c})")).collect();
        let _ = writeln!(
            s,
            "The run did not complete: launch.sh exit status {}; failed nodes: {}.",
            r.launch_rc,
            if named.is_empty() {
                "none named".into()
            } else {
                named.join(", ")
            }
        );
    }
    s.push_str("\n## Verdict\n\n");
    if r.pass {
        s.push_str("PASS\n");
    } else {
        let _ = writeln!(s, "FAIL: {}", r.fail.join("; "));
    }
    s
}
