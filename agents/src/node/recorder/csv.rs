//! trajectories.csv as the recorder writes it: rows in step order, flushed as they complete.
//!
//! Layer: node.

use super::Assembler;
use crate::record::output;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes rows to trajectories.csv in step order as they complete, or once the run is
/// `horizon` measurement steps past them (a part that late is not coming: its cells stay
/// empty), so a dead follower does not hold the file back. A part that still comes after its
/// row was written is kept: [`CsvStream::finish`] then writes the file anew from the record.
pub struct CsvStream {
    w: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    /// Whether a row was written before all its parts came.
    wrote_incomplete: bool,
    next: u64,
    buf: ryu::Buffer,
    pub horizon: u64,
}

impl CsvStream {
    pub fn create(path: &Path, columns: &[String]) -> std::io::Result<Self> {
        let mut w = std::io::BufWriter::with_capacity(1 << 16, std::fs::File::create(path)?);
        writeln!(w, "{}", columns.join(","))?;
        w.flush()?;
        Ok(CsvStream {
            w,
            path: path.to_path_buf(),
            wrote_incomplete: false,
            next: 0,
            buf: ryu::Buffer::new(),
            horizon: u64::MAX,
        })
    }

    /// Continues a file an earlier recorder of the same run wrote (it was killed): checks the
    /// header, drops a torn last line, puts every row back into `a` and appends after it.
    pub fn resume(path: &Path, a: &mut Assembler) -> Result<Self, String> {
        let shown = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {shown}: {e}"))?;
        let whole = text.rfind('\n').map_or(0, |i| i + 1);
        let mut lines = text[..whole].lines();
        let header = lines.next().unwrap_or("");
        if header != a.columns.join(",") {
            return Err(format!(
                "{shown}: header does not match this scenario's columns (a different run?)"
            ));
        }
        let mut next = 0u64;
        for (i, line) in lines.enumerate() {
            let cells: Result<Vec<Option<f64>>, String> = line
                .split(',')
                .map(|c| {
                    if c.is_empty() {
                        Ok(None)
                    } else {
                        c.parse::<f64>()
                            .map(Some)
                            .map_err(|e| format!("{shown} line {}: '{c}': {e}", i + 2))
                    }
                })
                .collect();
            a.restore_row(i as u64, &cells?)
                .map_err(|e| format!("{shown} line {}: {e}", i + 2))?;
            next = i as u64 + 1;
        }
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_len(whole as u64).map(|()| f))
            .map_err(|e| format!("cannot append to {shown}: {e}"))?;
        let mut f = f;
        std::io::Seek::seek(&mut f, std::io::SeekFrom::End(0)).map_err(|e| format!("cannot append to {shown}: {e}"))?;
        Ok(CsvStream {
            w: std::io::BufWriter::with_capacity(1 << 16, f),
            path: path.to_path_buf(),
            // rows put back may lack parts that the resumed record still receives
            wrote_incomplete: true,
            next,
            buf: ryu::Buffer::new(),
            horizon: u64::MAX,
        })
    }

    /// Rows written so far (steps 0..next).
    pub fn written(&self) -> u64 {
        self.next
    }

    fn write_row(&mut self, row: &[f64]) -> std::io::Result<()> {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                self.w.write_all(b",")?;
            }
            // a missing sample is an empty cell
            if !v.is_nan() {
                self.w.write_all(output::format_f64(&mut self.buf, *v).as_bytes())?;
            }
        }
        self.w.write_all(b"\n")
    }

    /// Writes every complete row from the next one on, and incomplete ones `horizon` steps
    /// behind the newest measurement; flushes what it wrote.
    pub fn advance(&mut self, a: &Assembler, newest: Option<u64>) -> std::io::Result<()> {
        let start = self.next;
        let horizon = self.horizon;
        let behind = |k: u64| newest.is_some_and(|s| s >= k.saturating_add(horizon));
        while self.next <= a.last() && (a.complete(self.next) || behind(self.next)) {
            self.wrote_incomplete |= !a.complete(self.next);
            let row = a.row(self.next).to_vec();
            self.write_row(&row)?;
            self.next += 1;
        }
        if self.next > start {
            self.w.flush()?;
        }
        Ok(())
    }

    /// Writes the remaining rows, incomplete ones included (missing cells empty). If a row went out before all its parts came, the file is
    /// written anew from the record (write + rename), so a part that came late is in it too.
    pub fn finish(mut self, a: &Assembler) -> std::io::Result<()> {
        while self.next <= a.last() {
            let row = a.row(self.next).to_vec();
            self.write_row(&row)?;
            self.next += 1;
        }
        self.w.flush()?;
        if !self.wrote_incomplete {
            return Ok(());
        }
        let tmp = self.path.with_extension("csv.tmp");
        let mut again = CsvStream::create(&tmp, &a.columns)?;
        for k in 0..=a.last() {
            again.write_row(a.row(k))?;
        }
        again.w.flush()?;
        std::fs::rename(&tmp, &self.path)
    }
}
