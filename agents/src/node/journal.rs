//! The journal of a node that checkpoints (`--checkpoint FILE`): what it sent for the record in
//! its last `timing.depth` steps, one slot per step, so that a restarted node can say it again.
//!
//! A reliable writer keeps its samples until every reader has acknowledged them; killed, it
//! takes the unacknowledged ones with it. A recorder behind by a few hundred steps (a loaded
//! host, DDS Security) then never gets them, although the node computed and sent them. The
//! journal is beside the checkpoint (`FILE` with the extension `journal`): a 16-byte header
//! (magic `MASJRNL1`, slot size and slot count, u32 little-endian), then `count` slots, step k
//! in slot k mod count, each in the checkpoint's slot format with the step as its sequence
//! number. The file is sparse: a slot takes room once written. A slot torn by a kill fails its
//! hash and is skipped.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use super::checkpoint::{parse_slot, slot_bytes, CheckpointError, HEADER};

const MAGIC: &[u8; 8] = b"MASJRNL1";
const FILE_HEADER: usize = 16;
/// Slot sizes are multiples of this.
const ROUND: usize = 256;

/// An open journal: `count` slots of `size` bytes.
pub struct Journal {
    path: PathBuf,
    count: usize,
    open: Option<(File, usize)>,
}

impl Journal {
    /// The journal at `path` with room for `count` steps. A fresh start (`resume` false)
    /// empties it; a resumed node writes on in it.
    pub fn open(path: &Path, count: usize, resume: bool) -> Result<Journal, CheckpointError> {
        let mut j = Journal {
            path: path.to_path_buf(),
            count: count.max(1),
            open: None,
        };
        if resume {
            j.open = read_header(path).filter(|&(_, n)| n == j.count).and_then(|(size, _)| {
                let f = File::options().read(true).write(true).open(path).ok()?;
                Some((f, size))
            });
        } else if path.exists() {
            std::fs::remove_file(path).map_err(|source| j.write_error(source))?;
        }
        Ok(j)
    }

    fn write_error(&self, source: std::io::Error) -> CheckpointError {
        CheckpointError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes `value` as step `step`'s entry (over the entry `count` steps older).
    pub fn append<T: serde::Serialize>(&mut self, step: u64, value: &T) -> Result<(), CheckpointError> {
        let payload = serde_json::to_vec(value).map_err(CheckpointError::Encode)?;
        let fits = self
            .open
            .as_ref()
            .is_some_and(|&(_, size)| HEADER + payload.len() <= size);
        if !fits {
            self.remake(HEADER + payload.len())?;
        }
        let (f, size) = self.open.as_ref().expect("made above");
        let at = FILE_HEADER + (step % self.count as u64) as usize * size;
        f.write_all_at(&slot_bytes(*size, step, &payload), at as u64)
            .map_err(|e| self.write_error(e))
    }

    /// Makes the file anew (atomically) with slots of at least twice `need` bytes, the entries
    /// it held copied over.
    fn remake(&mut self, need: usize) -> Result<(), CheckpointError> {
        let kept = entries(&self.path).unwrap_or_default();
        let size = (2 * need).div_ceil(ROUND) * ROUND;
        let tmp = self.path.with_extension("journal.tmp");
        let made = (|| {
            let f = File::options()
                .read(true)
                .write(true)
                .create(true)
                .truncate(true)
                .open(&tmp)?;
            let mut head = MAGIC.to_vec();
            head.extend_from_slice(&(size as u32).to_le_bytes());
            head.extend_from_slice(&(self.count as u32).to_le_bytes());
            f.write_all_at(&head, 0)?;
            f.set_len((FILE_HEADER + self.count * size) as u64)?;
            for (step, payload) in kept.iter().filter(|(_, p)| HEADER + p.len() <= size) {
                let at = FILE_HEADER + (step % self.count as u64) as usize * size;
                f.write_all_at(&slot_bytes(size, *step, payload), at as u64)?;
            }
            std::fs::rename(&tmp, &self.path)?;
            Ok(f)
        })();
        let f = made.map_err(|e| self.write_error(e))?;
        self.open = Some((f, size));
        Ok(())
    }
}

/// The slot size and count of the journal at `path`, if it is one.
fn read_header(path: &Path) -> Option<(usize, usize)> {
    let mut head = [0u8; FILE_HEADER];
    File::open(path).ok()?.read_exact_at(&mut head, 0).ok()?;
    let u32_at = |at: usize| u32::from_le_bytes(head[at..at + 4].try_into().expect("4 bytes")) as usize;
    (&head[..8] == MAGIC && u32_at(8) >= HEADER).then(|| (u32_at(8), u32_at(12)))
}

/// Every complete entry of the journal at `path`, by step: (step, payload).
fn entries(path: &Path) -> Result<Vec<(u64, Vec<u8>)>, CheckpointError> {
    let Some((size, count)) = read_header(path) else {
        return Ok(Vec::new());
    };
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut all: Vec<(u64, Vec<u8>)> = (0..count)
        .filter_map(|i| bytes.get(FILE_HEADER + i * size..FILE_HEADER + (i + 1) * size))
        .filter_map(|b| parse_slot(b, size).map(|(step, p)| (step, p.to_vec())))
        .collect();
    all.sort_by_key(|&(step, _)| step);
    Ok(all)
}

/// The journal's entries at `path`, oldest first; none when there is no journal. An entry
/// that does not decode is an error naming the file.
pub fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<(u64, T)>, CheckpointError> {
    entries(path)?
        .into_iter()
        .map(|(step, p)| {
            serde_json::from_slice(&p)
                .map(|v| (step, v))
                .map_err(|source| CheckpointError::Decode {
                    path: path.to_path_buf(),
                    source,
                })
        })
        .collect()
}

/// The journal beside the checkpoint `checkpoint`.
pub fn beside(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("journal")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(step: u64, len: usize) -> Vec<f64> {
        (0..len).map(|i| (i as f64 - step as f64) / 7.0).collect()
    }

    #[test]
    fn the_last_count_steps_are_kept_in_order_and_floats_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.journal");
        let mut j = Journal::open(&p, 8, false).unwrap();
        for k in 0..21 {
            j.append(k, &value(k, 5)).unwrap();
        }
        let got: Vec<(u64, Vec<f64>)> = read(&p).unwrap();
        let want: Vec<(u64, Vec<f64>)> = (13..21).map(|k| (k, value(k, 5))).collect();
        assert_eq!(got, want);
        // sparse: 8 slots of 256 bytes and the header, no more
        assert_eq!(std::fs::metadata(&p).unwrap().len(), 16 + 8 * 256);
    }

    #[test]
    fn a_resumed_node_writes_on_and_a_fresh_one_starts_empty() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.journal");
        let mut j = Journal::open(&p, 4, false).unwrap();
        (0..3).for_each(|k| j.append(k, &value(k, 2)).unwrap());
        drop(j);
        let mut j = Journal::open(&p, 4, true).unwrap();
        j.append(3, &value(3, 2)).unwrap();
        j.append(4, &value(4, 2)).unwrap();
        let steps: Vec<u64> = read::<Vec<f64>>(&p).unwrap().into_iter().map(|e| e.0).collect();
        assert_eq!(steps, [1, 2, 3, 4]);
        drop(Journal::open(&p, 4, false).unwrap());
        assert!(read::<Vec<f64>>(&p).unwrap().is_empty());
    }

    #[test]
    fn a_longer_entry_remakes_the_file_and_keeps_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.journal");
        let mut j = Journal::open(&p, 4, false).unwrap();
        j.append(0, &value(0, 2)).unwrap();
        j.append(1, &value(1, 200)).unwrap();
        let got: Vec<(u64, Vec<f64>)> = read(&p).unwrap();
        assert_eq!(got, [(0, value(0, 2)), (1, value(1, 200))]);
    }

    #[test]
    fn a_torn_slot_is_skipped_and_a_bad_entry_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.journal");
        let mut j = Journal::open(&p, 4, false).unwrap();
        (0..3).for_each(|k| j.append(k, &value(k, 3)).unwrap());
        // a kill in the middle of step 1's write: its slot's last bytes never came
        let f = File::options().write(true).open(&p).unwrap();
        f.write_all_at(&[0; 40], (FILE_HEADER + 256 + 60) as u64).unwrap();
        let steps: Vec<u64> = read::<Vec<f64>>(&p).unwrap().into_iter().map(|e| e.0).collect();
        assert_eq!(steps, [0, 2]);
        let e = read::<String>(&p).unwrap_err().to_string();
        assert!(e.contains("f.journal"), "{e}");
        // no journal at all: nothing to say again
        assert!(read::<Vec<f64>>(&dir.path().join("none.journal")).unwrap().is_empty());
    }
}
