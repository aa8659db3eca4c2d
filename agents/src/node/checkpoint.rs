//! The checkpoint file of a node that checkpoints every step (follower, plant; `--checkpoint
//! FILE`): two slots, written in turn in place, so a step costs one `pwrite` of the JSON.
//!
//! Before, every step wrote a temporary file and renamed it over the checkpoint. On ext4 a
//! rename over a file starts the writeback of the new one (`auto_da_alloc`) and each create,
//! truncate and rename is a journalled metadata change: with the plant and every follower doing
//! it on the step's critical path, `launch.sh --restart` ran the paper's example at 1/1.6 of
//! the speed. Now the file is made once (atomically, write + rename) and then each step
//! overwrites the older of its two slots: the page cache takes the write, nothing is
//! allocated, renamed or flushed.
//!
//! A slot is a 40-byte header (magic `MASCKPT1`, slot size, sequence number, payload length,
//! FNV-1a hash of the payload, all u64 little-endian) and the JSON payload (floats round-trip
//! exactly). The reader takes the valid slot with the highest sequence number: a node killed
//! in the middle of a write leaves that slot torn (its hash does not match) and the other one
//! holds the step before, which is then the last step the node answered (a node writes its
//! checkpoint before the step's messages go out). A file that begins with `{` is a checkpoint
//! in the old format (one JSON value) and is read as such.

use std::collections::HashMap;
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const MAGIC: &[u8; 8] = b"MASCKPT1";
pub(super) const HEADER: usize = 40;
const PAGE: usize = 4096;

/// What went wrong with a checkpoint file; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint: {0}")]
    Encode(serde_json::Error),
    #[error("cannot write the checkpoint {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    #[error("cannot read the checkpoint {}: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {}: no complete slot (size {len} bytes)", path.display())]
    NoSlot { path: PathBuf, len: usize },
    #[error("checkpoint {}: {source}", path.display())]
    Decode { path: PathBuf, source: serde_json::Error },
}

impl From<CheckpointError> for mas_node::RunError {
    /// A file that cannot be read or written: I/O (1); one that does not decode: bad input (2).
    fn from(e: CheckpointError) -> Self {
        use mas_node::RunError;
        match e {
            CheckpointError::Write { .. } | CheckpointError::Read { .. } => RunError::Io(e.to_string()),
            CheckpointError::Encode(_) => RunError::Internal(e.to_string()),
            CheckpointError::NoSlot { .. } | CheckpointError::Decode { .. } => RunError::Input(e.to_string()),
        }
    }
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// One slot: header, then the payload.
pub(super) fn slot_bytes(size: usize, seq: u64, payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(HEADER + payload.len());
    v.extend_from_slice(MAGIC);
    for x in [size as u64, seq, payload.len() as u64, fnv1a(payload)] {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v.extend_from_slice(payload);
    v
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// The sequence number and payload of a slot, if it is complete.
pub(super) fn parse_slot(b: &[u8], size: usize) -> Option<(u64, &[u8])> {
    if b.len() < HEADER || &b[..8] != MAGIC || u64_at(b, 8) != size as u64 {
        return None;
    }
    let (seq, len, hash) = (u64_at(b, 16), u64_at(b, 24) as usize, u64_at(b, 32));
    let payload = b.get(HEADER..HEADER.checked_add(len)?)?;
    (fnv1a(payload) == hash).then_some((seq, payload))
}

/// The newest complete slot of a file's bytes: (slot index, sequence number, payload).
fn newest(bytes: &[u8]) -> Option<(usize, u64, &[u8])> {
    let size = bytes.len() / 2;
    if size < HEADER || bytes.len() != 2 * size {
        return None;
    }
    (0..2)
        .filter_map(|i| parse_slot(&bytes[i * size..(i + 1) * size], size).map(|(s, p)| (i, s, p)))
        .max_by_key(|&(_, s, _)| s)
}

/// An open checkpoint file: where the next write goes.
struct Slots {
    file: File,
    size: usize,
    next: usize,
    seq: u64,
}

impl Slots {
    /// Makes the file anew, atomically (write + rename): slot 0 holds `payload` as `seq`.
    fn create(path: &Path, payload: &[u8], seq: u64) -> std::io::Result<Slots> {
        // room for the payload twice over, so that a longer step does not make the file anew
        let size = (2 * (HEADER + payload.len())).div_ceil(PAGE).max(1) * PAGE;
        let tmp = path.with_extension("tmp");
        let mut file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        let mut all = slot_bytes(size, seq, payload);
        all.resize(2 * size, 0);
        file.write_all(&all)?;
        std::fs::rename(&tmp, path)?;
        Ok(Slots {
            file,
            size,
            next: 1,
            seq: seq + 1,
        })
    }

    /// Opens a file in this format to go on writing it (a resumed node), if it is one.
    fn open(path: &Path) -> Option<Slots> {
        let bytes = std::fs::read(path).ok()?;
        let (i, seq, _) = newest(&bytes)?;
        let file = File::options().read(true).write(true).open(path).ok()?;
        Some(Slots {
            file,
            size: bytes.len() / 2,
            next: 1 - i,
            seq: seq + 1,
        })
    }

    /// Writes `payload` over the older slot; false if it does not fit.
    fn write(&mut self, payload: &[u8]) -> std::io::Result<bool> {
        if HEADER + payload.len() > self.size {
            return Ok(false);
        }
        let b = slot_bytes(self.size, self.seq, payload);
        self.file.write_all_at(&b, (self.next * self.size) as u64)?;
        self.next = 1 - self.next;
        self.seq += 1;
        Ok(true)
    }
}

/// The open checkpoint files of this process, by path.
static OPEN: std::sync::LazyLock<Mutex<HashMap<PathBuf, Slots>>> = std::sync::LazyLock::new(Default::default);

/// Replaces the checkpoint at `path` with `value`: a reader ([`read`]) gets either this value
/// or the one written before, never half of one. Returns once the bytes are in the page cache
/// (a process killed after it has them on disk; no fsync: a restart is of a process, not of
/// the machine).
pub fn write<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    let payload = serde_json::to_vec(value).map_err(CheckpointError::Encode)?;
    let werr = |source| CheckpointError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut open = OPEN.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(s) = open.get_mut(path) {
        if s.write(&payload).map_err(werr)? {
            return Ok(());
        }
    }
    let seq = match open.remove(path).or_else(|| Slots::open(path)) {
        Some(mut s) => {
            if s.write(&payload).map_err(werr)? {
                open.insert(path.to_path_buf(), s);
                return Ok(());
            }
            s.seq
        }
        None => 0,
    };
    open.insert(path.to_path_buf(), Slots::create(path, &payload, seq).map_err(werr)?);
    Ok(())
}

/// Reads the newest value [`write`] left at `path` (or a checkpoint of the old format: one
/// JSON value).
pub fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let payload = if bytes.first() == Some(&b'{') {
        &bytes[..]
    } else {
        newest(&bytes).map(|(_, _, p)| p).ok_or(CheckpointError::NoSlot {
            path: path.to_path_buf(),
            len: bytes.len(),
        })?
    };
    serde_json::from_slice(payload).map_err(|source| CheckpointError::Decode {
        path: path.to_path_buf(),
        source,
    })
}

/// Forgets the open file of `path` (tests: another "process" takes it over).
#[cfg(test)]
fn forget(path: &Path) {
    OPEN.lock().unwrap().remove(path);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Cp {
        step: u64,
        x: Vec<f64>,
    }

    fn cp(step: u64, len: usize) -> Cp {
        Cp {
            step,
            x: (0..len).map(|i| (i as f64 + step as f64) / 3.0 + 1e-300).collect(),
        }
    }

    #[test]
    fn each_write_replaces_the_last_and_floats_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.checkpoint.json");
        use std::os::unix::fs::MetadataExt;
        let mut inode = None;
        for k in 0..5 {
            write(&p, &cp(k, 8)).unwrap();
            assert_eq!(read::<Cp>(&p).unwrap(), cp(k, 8));
            // made once, then written in place: no new file (create + rename) per step
            let now = std::fs::metadata(&p).unwrap().ino();
            assert_eq!(*inode.get_or_insert(now), now, "step {k}: the checkpoint was made anew");
        }
        assert!(!p.with_extension("tmp").exists());
        assert_eq!(std::fs::metadata(&p).unwrap().len() as usize % (2 * PAGE), 0);
    }

    #[test]
    fn a_torn_write_leaves_the_step_before() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.checkpoint.json");
        write(&p, &cp(7, 8)).unwrap();
        write(&p, &cp(8, 8)).unwrap();
        // a kill in the middle of the next write (step 9, into the slot of step 7): its header
        // and half its payload
        let bytes = std::fs::read(&p).unwrap();
        let size = bytes.len() / 2;
        let (i, _, _) = newest(&bytes).unwrap();
        let next = slot_bytes(size, 99, &serde_json::to_vec(&cp(9, 8)).unwrap());
        let f = File::options().write(true).open(&p).unwrap();
        f.write_all_at(&next[..next.len() / 2], ((1 - i) * size) as u64)
            .unwrap();
        assert_eq!(read::<Cp>(&p).unwrap(), cp(8, 8));
    }

    #[test]
    fn a_restarted_writer_goes_on_in_the_same_file_and_a_longer_value_remakes_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.checkpoint.json");
        write(&p, &cp(1, 4)).unwrap();
        write(&p, &cp(2, 4)).unwrap();
        forget(&p); // the process died; its restart resumes and writes on
        assert_eq!(read::<Cp>(&p).unwrap(), cp(2, 4));
        write(&p, &cp(3, 4)).unwrap();
        assert_eq!(read::<Cp>(&p).unwrap(), cp(3, 4));
        let len = std::fs::metadata(&p).unwrap().len();
        write(&p, &cp(4, 2000)).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > len);
        assert_eq!(read::<Cp>(&p).unwrap(), cp(4, 2000));
        write(&p, &cp(5, 4)).unwrap();
        assert_eq!(read::<Cp>(&p).unwrap(), cp(5, 4));
    }

    #[test]
    fn a_checkpoint_of_the_old_format_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.checkpoint.json");
        std::fs::write(&p, serde_json::to_string(&cp(3, 2)).unwrap()).unwrap();
        assert_eq!(read::<Cp>(&p).unwrap(), cp(3, 2));
        write(&p, &cp(4, 2)).unwrap();
        assert_eq!(read::<Cp>(&p).unwrap(), cp(4, 2));
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("none.checkpoint.json");
        let e = read::<Cp>(&p).unwrap_err().to_string();
        assert!(e.contains("none.checkpoint.json"), "{e}");
        std::fs::write(&p, [0u8; 100]).unwrap();
        assert!(matches!(read::<Cp>(&p), Err(CheckpointError::NoSlot { .. })));
    }
}
