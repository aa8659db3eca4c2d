//! Readers of a run directory's files for the reports (`mas soak-report`, `mas bench-report`):
//! summary.json, trajectories.csv and the stats CSVs, tab-separated logs. Every error names the
//! file and, where there is one, the line and the field.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot read {}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{}: {error}", path.display())]
    Json { path: PathBuf, error: serde_json::Error },
    /// A bad value: `field` is e.g. `line 3, column "at"` or `distributed.missing[0].count`.
    #[error("{}: {field}: {message}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
}

impl ReportError {
    pub fn field(path: &Path, field: impl Into<String>, message: impl Into<String>) -> Self {
        ReportError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            message: message.into(),
        }
    }
}

pub fn read_text(path: &Path) -> Result<String, ReportError> {
    std::fs::read(path)
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .map_err(|error| ReportError::Io {
            path: path.to_path_buf(),
            error,
        })
}

/// The file's text, or None if it does not exist (other read errors are errors).
pub fn read_optional(path: &Path) -> Result<Option<String>, ReportError> {
    match std::fs::read(path) {
        Ok(b) => Ok(Some(String::from_utf8_lossy(&b).into_owned())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(error) => Err(ReportError::Io {
            path: path.to_path_buf(),
            error,
        }),
    }
}

pub fn parse_json(path: &Path, text: &str) -> Result<serde_json::Value, ReportError> {
    serde_json::from_str(text).map_err(|error| ReportError::Json {
        path: path.to_path_buf(),
        error,
    })
}

pub fn read_json(path: &Path) -> Result<serde_json::Value, ReportError> {
    parse_json(path, &read_text(path)?)
}

/// A CSV as the simulator, the recorder and `--stats` write it: its header and rows, an empty
/// cell NaN. A row shorter than the header is padded with NaN.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    pub fn parse(path: &Path, text: &str) -> Result<Table, ReportError> {
        Table::parse_with(path, text, false)
    }

    /// [`Table::parse`], but a row with fewer cells than the header (a truncated file) is an
    /// error naming its line.
    pub fn parse_complete(path: &Path, text: &str) -> Result<Table, ReportError> {
        Table::parse_with(path, text, true)
    }

    fn parse_with(path: &Path, text: &str, complete: bool) -> Result<Table, ReportError> {
        let mut lines = text.lines();
        let header: Vec<String> = match lines.next() {
            Some(h) if !h.is_empty() => h.split(',').map(String::from).collect(),
            _ => return Ok(Table::default()),
        };
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
            let mut row = Vec::with_capacity(header.len());
            for (c, v) in line.split(',').enumerate() {
                let x = if v.is_empty() {
                    f64::NAN
                } else {
                    v.parse().map_err(|_| {
                        let col = header
                            .get(c)
                            .map_or(format!("column {}", c + 1), |h| format!("column \"{h}\""));
                        ReportError::field(
                            path,
                            format!("line {}, {col}", i + 2),
                            format!("expected a number, got '{v}'"),
                        )
                    })?
                };
                row.push(x);
            }
            if complete && row.len() < header.len() {
                return Err(ReportError::field(
                    path,
                    format!("line {}, column \"{}\"", i + 2, header[row.len()]),
                    format!(
                        "missing: the row has {} of {} cells (truncated?)",
                        row.len(),
                        header.len()
                    ),
                ));
            }
            row.resize(row.len().max(header.len()), f64::NAN);
            rows.push(row);
        }
        Ok(Table { header, rows })
    }

    pub fn read(path: &Path) -> Result<Table, ReportError> {
        Table::parse(path, &read_text(path)?)
    }

    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
}

/// A tab-separated file with a header line: one map from column to cell per row.
pub fn parse_tsv(text: &str) -> Vec<std::collections::BTreeMap<String, String>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split('\t').collect();
    lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            let cells: Vec<&str> = l.split('\t').collect();
            header
                .iter()
                .enumerate()
                .map(|(i, h)| (h.to_string(), cells.get(i).unwrap_or(&"").to_string()))
                .collect()
        })
        .collect()
}

/// The median (the mean of the middle two of an even count); None if empty.
pub fn median(xs: &mut [f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let m = xs.len() / 2;
    Some(if xs.len() % 2 == 1 {
        xs[m]
    } else {
        (xs[m - 1] + xs[m]) / 2.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_cell_that_is_no_number_names_the_line_and_column() {
        let p = Path::new("run/trajectories.csv");
        let t = Table::parse(p, "t,z1_1\n0,0.5\n0.001,\n").unwrap();
        assert_eq!(t.rows.len(), 2);
        assert!(t.rows[1][1].is_nan());
        let e = Table::parse(p, "t,z1_1\n0,0.5\n0.001,x\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "run/trajectories.csv: line 3, column \"z1_1\": expected a number, got 'x'"
        );
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }
}
