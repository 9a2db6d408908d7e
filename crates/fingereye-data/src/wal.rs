//! The open episode's write-ahead log (`meta/fingereye/open_episode.wal`): every appended frame is written here, in
//! full, before `append` returns, so a recorder killed at any moment leaves every frame it appended
//! recoverable except, at most, the one it was writing. Chunks of the arrays are only written at chunk
//! boundaries, so without this log the open episode's buffered frames would die with the process.
//!
//! Layout: the magic `FEWAL001`, the episode's first global frame (u64 LE), then one record per frame:
//! payload length (u64 LE), payload, CRC-32C of the payload (u32 LE). The payload is the timestamp (i64 LE)
//! followed by each array's elements (little-endian, in the spec's array order, the timestamp array left
//! out). Reading stops at the first record that is short or fails its checksum: the frame being written
//! when the process died.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use crate::dataset::{ioerr, DataError, Result};
use crate::spec::{ArraySpec, Dtype, TIMESTAMP_KEY};
use crate::values::{Frame, Values};

/// The open episode's log.
pub const WAL_FILE: &str = "meta/fingereye/open_episode.wal";
/// The log while its frames are being recovered into a committed episode (a crash during recovery
/// recovers from it again).
pub const WAL_RECOVERING: &str = "meta/fingereye/open_episode.wal.recovering";

const MAGIC: &[u8; 8] = b"FEWAL001";
/// Largest record accepted (a frame of many full-HD cameras is far below this); a larger length is a torn
/// or foreign record, not a reason to allocate.
const MAX_RECORD: u64 = 1 << 30;

/// Appends frames to a log.
pub(crate) struct WalWriter {
    file: BufWriter<File>,
    path: PathBuf,
    payload: Vec<u8>,
}

fn put(out: &mut Vec<u8>, v: &Values) {
    match v {
        Values::U8(x) => out.extend_from_slice(x),
        Values::U16(x) => x
            .iter()
            .for_each(|e| out.extend_from_slice(&e.to_le_bytes())),
        Values::I64(x) => x
            .iter()
            .for_each(|e| out.extend_from_slice(&e.to_le_bytes())),
        Values::F32(x) => x
            .iter()
            .for_each(|e| out.extend_from_slice(&e.to_le_bytes())),
        Values::F64(x) => x
            .iter()
            .for_each(|e| out.extend_from_slice(&e.to_le_bytes())),
    }
}

fn take(bytes: &[u8], dtype: Dtype, n: usize) -> Option<(Values, &[u8])> {
    let size = match dtype {
        Dtype::U8 => 1,
        Dtype::U16 => 2,
        Dtype::I64 | Dtype::F64 => 8,
        Dtype::F32 => 4,
    };
    let len = n.checked_mul(size)?;
    if bytes.len() < len {
        return None;
    }
    let (b, rest) = bytes.split_at(len);
    let v = match dtype {
        Dtype::U8 => Values::U8(b.to_vec()),
        Dtype::U16 => Values::U16(
            b.chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect(),
        ),
        Dtype::I64 => Values::I64(
            b.chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect(),
        ),
        Dtype::F32 => Values::F32(
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap_or([0; 4])))
                .collect(),
        ),
        Dtype::F64 => Values::F64(
            b.chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect(),
        ),
    };
    Some((v, rest))
}

impl WalWriter {
    /// Starts a new log for an episode beginning at global frame `start` (replacing any old one).
    pub(crate) fn create(root: &Path, start: u64) -> Result<Self> {
        let path = root.join(WAL_FILE);
        let f = File::create(&path).map_err(ioerr(&path))?;
        let mut file = BufWriter::new(f);
        file.write_all(MAGIC).map_err(ioerr(&path))?;
        file.write_all(&start.to_le_bytes()).map_err(ioerr(&path))?;
        file.flush().map_err(ioerr(&path))?;
        Ok(Self {
            file,
            path,
            payload: Vec::new(),
        })
    }

    /// Writes one validated frame (arrays in `slots` order) and hands it to the kernel, so that it
    /// survives the process.
    pub(crate) fn append<'s>(
        &mut self,
        slots: impl Iterator<Item = &'s ArraySpec>,
        frame: &Frame,
    ) -> Result<()> {
        self.payload.clear();
        self.payload
            .extend_from_slice(&frame.timestamp_ns.to_le_bytes());
        for s in slots.filter(|s| s.key != TIMESTAMP_KEY) {
            let v = frame
                .values
                .get(&s.key)
                .ok_or_else(|| DataError::MissingKey(s.key.clone()))?;
            put(&mut self.payload, v);
        }
        let crc = crc32c::crc32c(&self.payload);
        let p = &self.path;
        self.file
            .write_all(&(self.payload.len() as u64).to_le_bytes())
            .map_err(ioerr(p))?;
        self.file.write_all(&self.payload).map_err(ioerr(p))?;
        self.file.write_all(&crc.to_le_bytes()).map_err(ioerr(p))?;
        self.file.flush().map_err(ioerr(p))
    }
}

/// Reads a log back frame by frame.
pub(crate) struct WalReader {
    file: BufReader<File>,
    /// The episode's first global frame.
    pub(crate) start: u64,
}

impl WalReader {
    /// Opens a log; None when its header is missing or foreign (nothing recoverable).
    pub(crate) fn open(path: &Path) -> Result<Option<Self>> {
        let f = match File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(ioerr(path)(e)),
        };
        let mut file = BufReader::new(f);
        let mut head = [0u8; 16];
        if file.read_exact(&mut head).is_err() || &head[..8] != MAGIC {
            return Ok(None);
        }
        let start = u64::from_le_bytes(head[8..16].try_into().unwrap_or([0; 8]));
        Ok(Some(Self { file, start }))
    }

    /// The next complete frame, or None at the end or at a torn or corrupt record.
    pub(crate) fn next_frame<'s>(
        &mut self,
        slots: impl Iterator<Item = &'s ArraySpec>,
    ) -> Option<Frame> {
        let mut len = [0u8; 8];
        self.file.read_exact(&mut len).ok()?;
        let len = u64::from_le_bytes(len);
        if !(8..=MAX_RECORD).contains(&len) {
            return None;
        }
        let mut payload = vec![0u8; len as usize];
        self.file.read_exact(&mut payload).ok()?;
        let mut crc = [0u8; 4];
        self.file.read_exact(&mut crc).ok()?;
        if crc32c::crc32c(&payload) != u32::from_le_bytes(crc) {
            return None;
        }
        let ts = i64::from_le_bytes(payload[..8].try_into().ok()?);
        let mut rest = &payload[8..];
        let mut frame = Frame::new(ts);
        for s in slots.filter(|s| s.key != TIMESTAMP_KEY) {
            let (v, r) = take(rest, s.dtype, s.frame_len() as usize)?;
            frame.insert(s.key.clone(), v);
            rest = r;
        }
        rest.is_empty().then_some(frame)
    }
}

/// Complete frames in the log at `path` and its first global frame (None: no usable log).
pub fn count_frames(path: &Path, slots: &[ArraySpec]) -> Result<Option<(u64, u64)>> {
    let Some(mut r) = WalReader::open(path)? else {
        return Ok(None);
    };
    let mut n = 0;
    while r.next_frame(slots.iter()).is_some() {
        n += 1;
    }
    Ok(Some((r.start, n)))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn specs() -> Vec<ArraySpec> {
        let mut img = ArraySpec::vector("obs/cam/rgb", Dtype::U8, &[], "");
        img.shape = vec![2, 3, 3];
        vec![
            crate::dataset::timestamp_spec(),
            img,
            ArraySpec::vector("obs/q", Dtype::F64, &["a", "b"], "rad"),
            ArraySpec::vector("obs/n", Dtype::U16, &["n"], "1"),
        ]
    }

    fn frame(i: u8) -> Frame {
        Frame::new(100 + i64::from(i))
            .with("obs/cam/rgb", Values::U8(vec![i; 18]))
            .with("obs/q", Values::F64(vec![f64::from(i) * 0.5, -0.0]))
            .with("obs/n", Values::U16(vec![u16::from(i) * 300]))
    }

    fn frames_in(path: &Path) -> Vec<Frame> {
        let s = specs();
        let mut r = WalReader::open(path).unwrap().unwrap();
        assert_eq!(r.start, 7);
        std::iter::from_fn(|| r.next_frame(s.iter())).collect()
    }

    #[test]
    fn frames_round_trip_and_a_torn_or_damaged_record_ends_the_log() {
        let dir = std::env::temp_dir().join(format!("fe-wal-{}", std::process::id()));
        std::fs::create_dir_all(dir.join(crate::dataset::SIDECAR)).unwrap();
        let mut w = WalWriter::create(&dir, 7).unwrap();
        for i in 0..3 {
            w.append(specs().iter(), &frame(i)).unwrap();
        }
        drop(w);
        let path = dir.join(WAL_FILE);
        let all = frames_in(&path);
        assert_eq!(all, (0..3).map(frame).collect::<Vec<_>>());
        let bytes = std::fs::read(&path).unwrap();
        // The process died while writing the third frame: its record is short.
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        assert_eq!(frames_in(&path).len(), 2);
        // A flipped byte inside the second record fails its checksum: the log ends before it.
        let mut bad = bytes.clone();
        let record = (bytes.len() - 16) / 3;
        bad[16 + record + 20] ^= 0x40;
        std::fs::write(&path, &bad).unwrap();
        assert_eq!(frames_in(&path), vec![frame(0)]);
        // A foreign file is no log.
        std::fs::write(&path, b"not a log at all").unwrap();
        assert!(WalReader::open(&path).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
