//! End-of-run reports of the nodes: what each incarnation of a node counted (refused writes,
//! deadline misses, outages, where it resumed). With `MAS_RUN_DIR` set (launch.sh sets it to
//! `RUN_DIR/run`), [`append`] adds one JSON line per incarnation to `MAS_RUN_DIR/NAME.report.jsonl`;
//! `mas node-reports` folds them into the run's summary.json.

use std::io::Write;
use std::path::PathBuf;

/// The variable naming the directory of node reports.
pub const RUN_DIR_VAR: &str = "MAS_RUN_DIR";

/// Where node `name` (e.g. `plant`, `follower_2`) reports, if anywhere.
pub fn path(name: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(RUN_DIR_VAR).filter(|d| !d.is_empty())?;
    Some(PathBuf::from(dir).join(format!("{name}.report.jsonl")))
}

/// Appends `report` as one line to node `name`'s report file (a failure is logged, never
/// fatal: the report is a by-product of the run).
pub fn append(name: &str, report: &serde_json::Value) {
    let Some(p) = path(name) else { return };
    let r = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p)
        .and_then(|mut f| f.write_all(format!("{report}\n").as_bytes()));
    if let Err(e) = r {
        tracing::warn!("cannot write the node report {}: {e}", p.display());
    }
}
