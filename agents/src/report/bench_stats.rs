//! A node's `--stats` CSV (one row of integer columns per step), as bench.sh's table reads it.

use super::files::{read_text, ReportError};
use std::collections::BTreeMap;
use std::path::Path;

/// A `--stats` CSV: integer columns by name, rows by step.
pub(super) struct Stats {
    cols: Vec<String>,
    rows: BTreeMap<u64, Vec<i64>>,
}

impl Stats {
    pub(super) fn read(path: &Path) -> Result<Stats, ReportError> {
        let text = read_text(path)?;
        let mut lines = text.lines();
        let cols: Vec<String> = lines.next().unwrap_or_default().split(',').map(String::from).collect();
        let step = cols
            .iter()
            .position(|c| c == "step")
            .ok_or_else(|| ReportError::field(path, "header", "has no column \"step\""))?;
        let mut rows = BTreeMap::new();
        for (i, l) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
            let r: Vec<i64> = l
                .split(',')
                .enumerate()
                .map(|(c, v)| {
                    v.parse().map_err(|_| {
                        let col = cols.get(c).map_or("?", String::as_str);
                        ReportError::field(
                            path,
                            format!("line {}, column \"{col}\"", i + 2),
                            format!("expected an integer, got '{v}'"),
                        )
                    })
                })
                .collect::<Result<_, _>>()?;
            rows.insert(r[step] as u64, r);
        }
        Ok(Stats { cols, rows })
    }

    pub(super) fn get(&self, k: u64, col: &str) -> Option<i64> {
        let c = self.cols.iter().position(|x| x == col)?;
        self.rows.get(&k)?.get(c).copied()
    }

    /// Steps per second from step 100 on (by meas_pub_ns), and those steps.
    pub(super) fn rate(&self) -> Option<(f64, Vec<u64>)> {
        let s: Vec<u64> = self.rows.keys().copied().skip(100).collect();
        let (a, b) = (*s.first()?, *s.last()?);
        let ns = self.get(b, "meas_pub_ns")? - self.get(a, "meas_pub_ns")?;
        Some(((s.len() - 1) as f64 / (ns as f64 / 1e9), s))
    }

    /// Steps per second over steps a..b (by meas_recv_ns).
    pub(super) fn window_rate(&self, a: u64, b: u64) -> Option<f64> {
        let s: Vec<u64> = self.rows.range(a..b).map(|(k, _)| *k).collect();
        let ns = self.get(*s.last()?, "meas_recv_ns")? - self.get(*s.first()?, "meas_recv_ns")?;
        (ns > 0 && s.len() > 1).then(|| (s.len() - 1) as f64 / (ns as f64 / 1e9))
    }
}
