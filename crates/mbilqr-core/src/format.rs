//! The memory file format, version 2, and atomic saving.
//!
//! All numbers are little-endian. With `N` exemplars, `n` states and `m` controls:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `\x89MBILQR\n` |
//! | 8 | 4 | format version (`u32`, = 2; version 1 files, which never set bit 2, still read) |
//! | 12 | 4 | flags (`u32`): bit 0 TI gains present, bit 1 goal present, bit 2 TI controls present; other bits 0 |
//! | 16 | 8 | `n` (`u64`) |
//! | 24 | 8 | `m` (`u64`) |
//! | 32 | 8 | `N` (`u64`) |
//! | 40 | 8 | `J`, the length of the metadata JSON (`u64`) |
//! | 48 | | states `N n`, controls `N m`, gains `N m n` (`f64`) |
//! | | | TI gains `N m n` (`f64`, if flagged), TI controls `N m` (`f64`, if flagged) |
//! | | | solution ids `N`, steps `N` (`u32`) |
//! | | | lower `m`, upper `m`, weights `n` (`f64`), goal `n` (`f64`, if flagged) |
//! | | `J` | metadata: a UTF-8 JSON object |
//! | end - 4 | 4 | CRC-32 (IEEE) of every byte before it |
//!
//! Reading checks, in order: the length of the header, the magic, the version (a newer one
//! is [`Error::UnsupportedVersion`]), the flags, the exact file length implied by the header
//! (with overflow-checked arithmetic, before anything is allocated), the CRC (which detects
//! every error burst of up to 32 bits, so every single-byte change), and finally the contents
//! themselves through [`Memory::new`]. Every failure other than the version is
//! [`Error::Corrupt`].

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde_json::Value;

use crate::error::{Error, Result};
use crate::memory::{Exemplars, Memory, Metadata};

/// The first eight bytes of a memory file.
pub const MAGIC: [u8; 8] = *b"\x89MBILQR\n";
/// The format version written, and the newest one read.
pub const VERSION: u32 = 2;
/// The size of the fixed header.
const HEADER: usize = 48;
const FLAG_TI: u32 = 1;
const FLAG_GOAL: u32 = 2;
const FLAG_TI_CONTROLS: u32 = 4;

/// Serializes `memory` in the format of the module docs.
pub fn to_bytes(memory: &Memory) -> Vec<u8> {
    let (d, meta) = (memory.exemplars(), memory.metadata());
    let json = Value::Object(meta.extra.clone()).to_string().into_bytes();
    let flags = u32::from(d.ti_gains.is_some()) * FLAG_TI
        + u32::from(meta.goal.is_some()) * FLAG_GOAL
        + u32::from(d.ti_controls.is_some()) * FLAG_TI_CONTROLS;
    let mut out =
        Vec::with_capacity(HEADER + 8 * (d.states.len() + d.gains.len() * 2) + json.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    for v in [d.state_dim, d.control_dim, d.len(), json.len()] {
        out.extend_from_slice(&(v as u64).to_le_bytes());
    }
    let f64s = [
        Some(&d.states),
        Some(&d.controls),
        Some(&d.gains),
        d.ti_gains.as_ref(),
        d.ti_controls.as_ref(),
    ];
    f64s.into_iter()
        .flatten()
        .flatten()
        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    d.solution_ids
        .iter()
        .chain(&d.steps)
        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    let tail = [
        Some(&meta.lower),
        Some(&meta.upper),
        Some(&meta.weights),
        meta.goal.as_ref(),
    ];
    tail.into_iter()
        .flatten()
        .flatten()
        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out.extend_from_slice(&json);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Parses a memory from `bytes` (see the module docs for the checks and errors).
pub fn from_bytes(bytes: &[u8]) -> Result<Memory> {
    if bytes.len() < HEADER + 4 {
        return Err(corrupt(format!(
            "{} bytes is shorter than any memory file",
            bytes.len()
        )));
    }
    if bytes[..8] != MAGIC {
        return Err(corrupt("not a memory file (bad magic)".into()));
    }
    let mut r = Reader { bytes, at: 8 };
    let version = r.u32();
    if version == 0 {
        return Err(corrupt("format version 0".into()));
    }
    if version > VERSION {
        return Err(Error::UnsupportedVersion {
            found: version,
            supported: VERSION,
        });
    }
    let flags = r.u32();
    let known = if version == 1 {
        FLAG_TI | FLAG_GOAL
    } else {
        FLAG_TI | FLAG_GOAL | FLAG_TI_CONTROLS
    };
    if flags & !known != 0 {
        return Err(corrupt(format!("unknown flags {flags:#x}")));
    }
    let [n, m, len, json] = [r.u64(), r.u64(), r.u64(), r.u64()];
    let shape = Shape {
        n,
        m,
        len,
        json,
        ti: flags & FLAG_TI != 0,
        ti_controls: flags & FLAG_TI_CONTROLS != 0,
        goal: flags & FLAG_GOAL != 0,
    };
    let expected = shape
        .file_len()
        .ok_or_else(|| corrupt("header counts overflow".into()))?;
    if expected != bytes.len() as u64 {
        return Err(corrupt(format!(
            "the header implies {expected} bytes, the file has {}",
            bytes.len()
        )));
    }
    let (body, crc) = bytes.split_at(bytes.len() - 4);
    if crc32fast::hash(body).to_le_bytes() != crc {
        return Err(corrupt("checksum mismatch".into()));
    }
    shape.parse(&mut r).map_err(|e| match e {
        Error::Corrupt(_) => e,
        other => corrupt(format!("invalid contents: {other}")),
    })
}

/// Writes `memory` to `path` atomically: a temporary file in the same directory is written
/// and fsynced, then renamed onto `path` (and the directory fsynced). Without `overwrite`,
/// an existing `path` is never replaced ([`Error::FileExists`]).
pub fn save(memory: &Memory, path: &Path, overwrite: bool) -> Result<()> {
    if !overwrite && path.exists() {
        return Err(Error::FileExists(path.to_path_buf()));
    }
    let tmp = temp_path(path);
    let written =
        write_synced(&tmp, &to_bytes(memory)).and_then(|()| publish(&tmp, path, overwrite));
    if written.is_err() {
        // Best effort: the temporary file may not exist, and the original error matters more.
        let _ = fs::remove_file(&tmp);
    }
    written?;
    sync_dir(path)
}

/// Reads a memory file (see [`from_bytes`]).
pub fn load(path: &Path) -> Result<Memory> {
    from_bytes(&fs::read(path)?)
}

/// An [`Error::Corrupt`].
fn corrupt(why: String) -> Error {
    Error::Corrupt(why)
}

/// A fresh temporary name beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map_or("memory".into(), |s| s.to_string_lossy());
    let unique = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}-{unique}.tmp", std::process::id()))
}

/// Creates `path` (never replacing a file), writes `bytes` and fsyncs.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = File::options().write(true).create_new(true).open(path)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    Ok(())
}

/// Moves `tmp` to `path`. Without `overwrite` a hard link does it, which fails atomically if
/// `path` appeared meanwhile; on a file system without hard links it falls back to a rename.
fn publish(tmp: &Path, path: &Path, overwrite: bool) -> Result<()> {
    if overwrite {
        return Ok(fs::rename(tmp, path)?);
    }
    match fs::hard_link(tmp, path) {
        Ok(()) => Ok(fs::remove_file(tmp)?),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
            Err(Error::FileExists(path.to_path_buf()))
        }
        Err(_) if !path.exists() => Ok(fs::rename(tmp, path)?),
        Err(_) => Err(Error::FileExists(path.to_path_buf())),
    }
}

/// Fsyncs the directory holding `path`, so that the rename survives a crash (Unix only).
fn sync_dir(path: &Path) -> Result<()> {
    if cfg!(unix) {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(dir)?.sync_all()?;
    }
    Ok(())
}

/// The counts of a file, from its header.
struct Shape {
    n: u64,
    m: u64,
    len: u64,
    json: u64,
    ti: bool,
    ti_controls: bool,
    goal: bool,
}

impl Shape {
    /// The file length these counts imply, `None` on overflow.
    fn file_len(&self) -> Option<u64> {
        let (n, m, len) = (self.n, self.m, self.len);
        let gain = len.checked_mul(m)?.checked_mul(n)?;
        let per_f64 = [
            len.checked_mul(n)?,
            len.checked_mul(m)?,
            gain,
            if self.ti { gain } else { 0 },
            if self.ti_controls {
                len.checked_mul(m)?
            } else {
                0
            },
            m.checked_mul(2)?,
            n,
            if self.goal { n } else { 0 },
        ];
        let f64s = per_f64.iter().try_fold(0u64, |a, &b| a.checked_add(b))?;
        let body = f64s.checked_mul(8)?.checked_add(len.checked_mul(8)?)?;
        body.checked_add(self.json)?.checked_add(HEADER as u64 + 4)
    }

    /// Reads the body after the header (the length is already checked) into a memory.
    fn parse(&self, r: &mut Reader<'_>) -> Result<Memory> {
        let (n, m, len) = (self.n as usize, self.m as usize, self.len as usize);
        let states = r.f64s(len * n);
        let controls = r.f64s(len * m);
        let gains = r.f64s(len * m * n);
        let ti_gains = self.ti.then(|| r.f64s(len * m * n));
        let ti_controls = self.ti_controls.then(|| r.f64s(len * m));
        let solution_ids = r.u32s(len);
        let steps = r.u32s(len);
        let (lower, upper, weights) = (r.f64s(m), r.f64s(m), r.f64s(n));
        let goal = self.goal.then(|| r.f64s(n));
        let extra = match serde_json::from_slice(r.take(self.json as usize)) {
            Ok(Value::Object(map)) => map,
            Ok(_) => return Err(corrupt("the metadata is not a JSON object".into())),
            Err(e) => return Err(corrupt(format!("the metadata is not JSON: {e}"))),
        };
        let data = Exemplars {
            state_dim: n,
            control_dim: m,
            states,
            controls,
            gains,
            ti_gains,
            ti_controls,
            solution_ids,
            steps,
        };
        Memory::new(
            data,
            Metadata {
                lower,
                upper,
                weights,
                goal,
                extra,
            },
        )
    }
}

/// A cursor over a buffer whose length has been checked against the header.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, len: usize) -> &'a [u8] {
        let out = &self.bytes[self.at..self.at + len];
        self.at += len;
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take(4).try_into().expect("4 bytes"))
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take(8).try_into().expect("8 bytes"))
    }
    fn f64s(&mut self, count: usize) -> Vec<f64> {
        let raw = self.take(count * 8);
        raw.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect()
    }
    fn u32s(&mut self, count: usize) -> Vec<u32> {
        let raw = self.take(count * 4);
        raw.chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn memory() -> Memory {
        let data = Exemplars {
            state_dim: 2,
            control_dim: 1,
            states: vec![0.0, 1.0, 2.0, 3.0],
            controls: vec![0.5, -0.5],
            gains: vec![1.0, 2.0, 3.0, 4.0],
            ti_gains: Some(vec![5.0, 6.0, 7.0, 8.0]),
            ti_controls: Some(vec![0.25, -0.25]),
            solution_ids: vec![7, 8],
            steps: vec![0, 1],
        };
        let mut meta = Metadata::unbounded(2, 1).unwrap();
        meta.goal = Some(vec![0.0, 1.0]);
        meta.extra.insert("system".into(), Value::from("pendulum"));
        Memory::new(data, meta).unwrap()
    }

    #[test]
    fn round_trip_is_exact() {
        let m = memory();
        let back = from_bytes(&to_bytes(&m)).unwrap();
        assert_eq!(back.exemplars(), m.exemplars());
        assert_eq!(back.metadata(), m.metadata());
    }

    #[test]
    fn every_flip_and_truncation_is_detected() {
        let bytes = to_bytes(&memory());
        for at in 0..bytes.len() {
            assert!(from_bytes(&bytes[..at]).is_err(), "truncated to {at}");
            for bit in 0..8 {
                let mut bad = bytes.clone();
                bad[at] ^= 1 << bit;
                let err = from_bytes(&bad).unwrap_err();
                assert!(
                    matches!(err, Error::Corrupt(_) | Error::UnsupportedVersion { .. }),
                    "{at}"
                );
            }
        }
    }

    #[test]
    fn huge_counts_do_not_allocate() {
        let mut bytes = to_bytes(&memory());
        bytes[32..40].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(from_bytes(&bytes), Err(Error::Corrupt(_))));
        bytes[8..12].copy_from_slice(&(VERSION + 1).to_le_bytes());
        assert!(matches!(
            from_bytes(&bytes),
            Err(Error::UnsupportedVersion { found, .. }) if found == VERSION + 1
        ));
    }

    /// Rewrites the version field of a serialized memory and fixes its CRC.
    fn with_version(mut bytes: Vec<u8>, version: u32) -> Vec<u8> {
        bytes[8..12].copy_from_slice(&version.to_le_bytes());
        let body = bytes.len() - 4;
        let crc = crc32fast::hash(&bytes[..body]);
        bytes[body..].copy_from_slice(&crc.to_le_bytes());
        bytes
    }

    #[test]
    fn version_1_files_still_read_but_cannot_hold_ti_controls() {
        let mut data = memory().exemplars().clone();
        data.ti_controls = None;
        let old = Memory::new(data, memory().metadata().clone()).unwrap();
        let back = from_bytes(&with_version(to_bytes(&old), 1)).unwrap();
        assert_eq!(to_bytes(&back), to_bytes(&old));
        let v1_with_controls = with_version(to_bytes(&memory()), 1);
        assert!(matches!(
            from_bytes(&v1_with_controls),
            Err(Error::Corrupt(_))
        ));
    }

    #[test]
    fn save_never_overwrites_unless_asked() {
        let dir = std::env::temp_dir().join(format!("mbilqr-format-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.mbm");
        let _ = fs::remove_file(&path);
        save(&memory(), &path, false).unwrap();
        assert!(matches!(
            save(&memory(), &path, false),
            Err(Error::FileExists(_))
        ));
        save(&memory(), &path, true).unwrap();
        assert_eq!(load(&path).unwrap().len(), 2);
        assert_eq!(
            fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file left"
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
