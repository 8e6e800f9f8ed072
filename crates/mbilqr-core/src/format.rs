//! The memory file format, version 5, and atomic saving.
//!
//! All numbers are little-endian. With `N` exemplars, `n` states and `m` controls:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `\x89MBILQR\n` |
//! | 8 | 4 | format version (`u32`, = 5; version 1 files, which never set bits 2 to 4, version 2 files, which never set bits 3 and 4, version 3 files, which never set bit 4, and version 4 files still read) |
//! | 12 | 4 | flags (`u32`): bit 0 TI gains present, bit 1 goal present, bit 2 TI controls present, bit 3 value terms present, bit 4 TI `Q_uu` present; other bits 0 |
//! | 16 | 8 | `n` (`u64`) |
//! | 24 | 8 | `m` (`u64`) |
//! | 32 | 8 | `N` (`u64`) |
//! | 40 | 8 | `J`, the length of the metadata JSON (`u64`) |
//! | 48 | | states `N n` (in the k-d tree's leaf blocks; in exemplar order, `N x n`, before version 5), controls `N m`, gains `N m n` (`f64`) |
//! | | | TI gains `N m n` (`f64`, if flagged), TI controls `N m` (`f64`, if flagged) |
//! | | | values `V_i` `N`, value gradients `V_x,i` `N n`, value Hessians `V_xx,i` `N n n` (`f64`, if flagged) |
//! | | | TI `Q_uu,i` `N m m` (`f64`, if flagged) |
//! | | | solution ids `N`, steps `N` (`u32`) |
//! | | | from version 5: the tree's index `N` (`u32`), split values `I` (`f64`), split dimensions `I` (`u32`), `I = 2^depth - 1` its internal nodes |
//! | | | lower `m`, upper `m`, weights `n` (`f64`), goal `n` (`f64`, if flagged) |
//! | | `J` | metadata: a UTF-8 JSON object |
//! | end - 4 | 4 | CRC-32 (IEEE) of every byte before it |
//!
//! Reading checks, in order: the length of the header, the magic, the version (a newer one
//! is [`Error::UnsupportedVersion`]), the flags, the exact file length implied by the header
//! (with overflow-checked arithmetic, before anything is allocated), the CRC (which detects
//! every error burst of up to 32 bits, so every single-byte change), and finally the contents
//! themselves through [`Memory::new`] (before version 5, which builds the k-d tree) or the
//! checks of a stored tree (from version 5: the index is a permutation, each leaf in index
//! order, every split separates its children; `O(N n)`, see `KdTree::from_parts`), so that a
//! file is never read into a tree whose searches are not exact. Every failure other than the
//! version is [`Error::Corrupt`].
//!
//! **The stored tree.** From version 5 the states are stored as the memory's k-d tree keeps
//! them, in its leaf blocks, with its index and splits: loading reads the tree instead of
//! building it, and saving writes the blocks as they lie. The tree of a loaded file is the
//! tree the saved memory had, so every answer is the same, bit for bit.
//!
//! [`load`] reads a file once, in chunks, straight into the memory's final arrays, updating
//! the CRC on the way; it reads only regular files (a FIFO, a device such as `/dev/zero`, a
//! socket or a directory is refused before anything is read) and no more bytes than the
//! header declares. [`save`] writes the same way, in chunks, without a copy of the file in
//! memory. Operating-system failures are [`Error::Io`] with the path they concern.

use std::fs::{self, File, FileType};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde_json::Value;

use crate::error::{Error, Result};
use crate::kdtree::{LEAF_SIZE, TreeParts, internal_nodes};
use crate::memory::{Exemplars, Memory, Metadata};
use crate::pages;
use crate::value::ValueTerms;

/// The first eight bytes of a memory file.
pub const MAGIC: [u8; 8] = *b"\x89MBILQR\n";
/// The format version written, and the newest one read.
pub const VERSION: u32 = 5;
/// The size of the fixed header.
const HEADER: usize = 48;
const FLAG_TI: u32 = 1;
const FLAG_GOAL: u32 = 2;
const FLAG_TI_CONTROLS: u32 = 4;
const FLAG_VALUES: u32 = 8;
const FLAG_TI_QUU: u32 = 16;
/// The bytes read or written at a time: small enough to stay in the caches between the
/// system call, the CRC and the conversion of the numbers.
const CHUNK: usize = 1 << 20;
/// `EISDIR`, the same on Linux, the BSDs and macOS.
const EISDIR: i32 = 21;

/// Serializes `memory` in the format of the module docs.
pub fn to_bytes(memory: &Memory) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + 4);
    write_to(memory, &mut out).expect("writing to a Vec cannot fail");
    out
}

/// Parses a memory from `bytes` (see the module docs for the checks and errors).
pub fn from_bytes(bytes: &[u8]) -> Result<Memory> {
    read_from(bytes, bytes.len() as u64, None)
}

/// Writes `memory` to `path` atomically: a temporary file in the same directory is written
/// and fsynced, then renamed onto `path` (and the directory fsynced). Without `overwrite`,
/// an existing `path` is never replaced ([`Error::FileExists`]); a directory never is
/// ([`Error::Io`], `EISDIR`). Every [`Error::Io`] names `path` (the directory, for its
/// fsync), not the temporary file.
pub fn save(memory: &Memory, path: &Path, overwrite: bool) -> Result<()> {
    if path.is_dir() {
        return Err(io_error(path, io::Error::from_raw_os_error(EISDIR)));
    }
    if !overwrite && path.exists() {
        return Err(Error::FileExists(path.to_path_buf()));
    }
    let tmp = temp_path(path);
    let written = write_synced(memory, &tmp)
        .map_err(|e| io_error(path, e))
        .and_then(|()| publish(&tmp, path, overwrite));
    if written.is_err() {
        // Best effort: the temporary file may not exist, and the original error matters more.
        let _ = fs::remove_file(&tmp);
    }
    written?;
    sync_dir(path)
}

/// Reads a memory file (see the module docs): only a regular file, and only the bytes its
/// header declares.
///
/// Errors: [`Error::Io`] with `path` (`EISDIR` for a directory), [`Error::Corrupt`] for
/// anything that is not a regular file (a FIFO or a device is never opened) or whose length
/// is not the one its header implies, and those of [`from_bytes`].
pub fn load(path: &Path) -> Result<Memory> {
    let file = open_regular(path)?;
    let len = file.metadata().map_err(|e| io_error(path, e))?.len();
    read_from(file, len, Some(path))
}

/// An [`Error::Corrupt`].
fn corrupt(why: String) -> Error {
    Error::Corrupt(why)
}

/// An [`Error::Io`] about `path`.
fn io_error(path: &Path, source: io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens `path` for reading if it is a regular file. Its type is checked before it is opened
/// (opening a FIFO would wait for a writer) and again on the open file.
fn open_regular(path: &Path) -> Result<File> {
    let kind = fs::metadata(path)
        .map_err(|e| io_error(path, e))?
        .file_type();
    ensure_regular(path, kind)?;
    let file = File::open(path).map_err(|e| io_error(path, e))?;
    ensure_regular(
        path,
        file.metadata().map_err(|e| io_error(path, e))?.file_type(),
    )?;
    Ok(file)
}

/// `Ok` for a regular file, `EISDIR` for a directory, [`Error::Corrupt`] for anything else.
fn ensure_regular(path: &Path, kind: FileType) -> Result<()> {
    if kind.is_file() {
        return Ok(());
    }
    if kind.is_dir() {
        return Err(io_error(path, io::Error::from_raw_os_error(EISDIR)));
    }
    Err(corrupt(format!(
        "{} is {}, not a memory file (only regular files are read)",
        path.display(),
        special_kind(kind)
    )))
}

/// What a file that is neither regular nor a directory is, in words.
#[cfg(unix)]
fn special_kind(kind: FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    match () {
        () if kind.is_fifo() => "a FIFO",
        () if kind.is_char_device() => "a character device",
        () if kind.is_block_device() => "a block device",
        () if kind.is_socket() => "a socket",
        () => "not a regular file",
    }
}

/// What a file that is neither regular nor a directory is, in words.
#[cfg(not(unix))]
fn special_kind(_kind: FileType) -> &'static str {
    "not a regular file"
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

/// Creates `path` (never replacing a file), writes `memory` and fsyncs.
fn write_synced(memory: &Memory, path: &Path) -> io::Result<()> {
    let f = File::options().write(true).create_new(true).open(path)?;
    let mut w = BufWriter::with_capacity(CHUNK, f);
    write_to(memory, &mut w)?;
    w.into_inner()
        .map_err(io::IntoInnerError::into_error)?
        .sync_all()
}

/// Moves `tmp` to `path`. Without `overwrite` a hard link does it, which fails atomically if
/// `path` appeared meanwhile; on a file system without hard links it falls back to a rename.
fn publish(tmp: &Path, path: &Path, overwrite: bool) -> Result<()> {
    let at = |e| io_error(path, e);
    if overwrite {
        return fs::rename(tmp, path).map_err(at);
    }
    match fs::hard_link(tmp, path) {
        Ok(()) => fs::remove_file(tmp).map_err(at),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
            Err(Error::FileExists(path.to_path_buf()))
        }
        Err(_) if !path.exists() => fs::rename(tmp, path).map_err(at),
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
        let synced = File::open(dir).and_then(|d| d.sync_all());
        synced.map_err(|e| io_error(dir, e))?;
    }
    Ok(())
}

/// Writes `memory` to `w` in the format of the module docs, a chunk at a time.
fn write_to<W: Write>(memory: &Memory, w: &mut W) -> io::Result<()> {
    let (d, meta) = (memory.exemplars(), memory.metadata());
    let json = Value::Object(meta.extra.clone()).to_string().into_bytes();
    let flags = u32::from(d.ti_gains.is_some()) * FLAG_TI
        + u32::from(meta.goal.is_some()) * FLAG_GOAL
        + u32::from(d.ti_controls.is_some()) * FLAG_TI_CONTROLS
        + u32::from(d.values.is_some()) * FLAG_VALUES
        + u32::from(d.ti_quu.is_some()) * FLAG_TI_QUU;
    let mut out = Checked::new(w);
    let mut head = MAGIC.to_vec();
    head.extend_from_slice(&VERSION.to_le_bytes());
    head.extend_from_slice(&flags.to_le_bytes());
    for v in [d.state_dim, d.control_dim, d.len(), json.len()] {
        head.extend_from_slice(&(v as u64).to_le_bytes());
    }
    out.put(&head)?;
    out.put_numbers(memory.tree().leaf_points())?;
    for values in [Some(&d.controls), Some(&d.gains)]
        .into_iter()
        .chain([d.ti_gains.as_ref(), d.ti_controls.as_ref()])
    {
        values.map_or(Ok(()), |v| out.put_numbers(v))?;
    }
    if let Some(v) = &d.values {
        for values in [&v.values, &v.gradients, &v.hessians] {
            out.put_numbers(values)?;
        }
    }
    d.ti_quu.as_ref().map_or(Ok(()), |v| out.put_numbers(v))?;
    out.put_numbers(&d.solution_ids)?;
    out.put_numbers(&d.steps)?;
    let (split_values, split_dims) = memory.tree().splits();
    out.put_numbers(memory.tree().tree_index())?;
    out.put_numbers(&split_values)?;
    out.put_numbers(&split_dims)?;
    for values in [&meta.lower, &meta.upper, &meta.weights] {
        out.put_numbers(values)?;
    }
    meta.goal.as_ref().map_or(Ok(()), |g| out.put_numbers(g))?;
    out.put(&json)?;
    let crc = out.crc.clone().finalize();
    out.inner.write_all(&crc.to_le_bytes())?;
    out.inner.flush()
}

/// Reads a memory of `len` bytes from `r` (a file at `path`, or bytes in memory).
fn read_from<R: Read>(r: R, len: u64, path: Option<&Path>) -> Result<Memory> {
    if len < (HEADER + 4) as u64 {
        return Err(corrupt(format!(
            "{len} bytes is shorter than any memory file"
        )));
    }
    let mut src = Checked::new(r);
    let mut head = [0u8; HEADER];
    src.take(&mut head).map_err(|e| read_error(e, path))?;
    let shape = Shape::from_header(&head)?;
    let expected = shape
        .file_len()
        .ok_or_else(|| corrupt("header counts overflow".into()))?;
    if expected != len {
        return Err(corrupt(format!(
            "the header implies {expected} bytes, the file has {len}"
        )));
    }
    let (data, tree, meta, json) = shape.read_body(&mut src).map_err(|e| read_error(e, path))?;
    let mut crc = [0u8; 4];
    src.inner
        .read_exact(&mut crc)
        .map_err(|e| read_error(e, path))?;
    if src.crc.finalize().to_le_bytes() != crc {
        return Err(corrupt("checksum mismatch".into()));
    }
    build(data, tree, meta, &json)
}

/// An I/O error while reading: a file that ends early is [`Error::Corrupt`], anything else
/// [`Error::Io`] with `path`.
fn read_error(e: io::Error, path: Option<&Path>) -> Error {
    match path {
        Some(p) if e.kind() != io::ErrorKind::UnexpectedEof => io_error(p, e),
        _ => corrupt(format!("the file ends early: {e}")),
    }
}

/// The memory of checked arrays, the stored tree (from version 5) and the metadata JSON
/// text `json`.
fn build(
    data: Exemplars,
    tree: Option<TreeParts>,
    mut meta: Metadata,
    json: &[u8],
) -> Result<Memory> {
    meta.extra = match serde_json::from_slice(json) {
        Ok(Value::Object(map)) => map,
        Ok(_) => return Err(corrupt("the metadata is not a JSON object".into())),
        Err(e) => return Err(corrupt(format!("the metadata is not JSON: {e}"))),
    };
    let memory = match tree {
        Some(parts) => Memory::with_tree(data, meta, parts),
        None => Memory::new(data, meta),
    };
    memory.map_err(|e| match e {
        Error::Corrupt(_) => e,
        other => corrupt(format!("invalid contents: {other}")),
    })
}

/// A reader or writer that keeps the CRC-32 of every byte through it.
struct Checked<S> {
    inner: S,
    crc: crc32fast::Hasher,
}

impl<S> Checked<S> {
    /// `inner`, with the CRC of no bytes.
    fn new(inner: S) -> Self {
        Checked {
            inner,
            crc: crc32fast::Hasher::new(),
        }
    }
}

impl<W: Write> Checked<W> {
    /// Writes `bytes`.
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.crc.update(bytes);
        self.inner.write_all(bytes)
    }

    /// Writes `values` little-endian, a chunk at a time.
    fn put_numbers<T: Number>(&mut self, values: &[T]) -> io::Result<()> {
        let mut buf = Vec::with_capacity(CHUNK);
        for chunk in values.chunks(CHUNK / T::SIZE) {
            buf.clear();
            chunk.iter().for_each(|v| v.put_le(&mut buf));
            self.put(&buf)?;
        }
        Ok(())
    }
}

impl<R: Read> Checked<R> {
    /// Fills `buf`.
    fn take(&mut self, buf: &mut [u8]) -> io::Result<()> {
        self.inner.read_exact(buf)?;
        self.crc.update(buf);
        Ok(())
    }

    /// Reads `count` little-endian numbers, a chunk at a time, into one new vector.
    fn numbers<T: Number>(&mut self, count: usize) -> io::Result<Vec<T>> {
        self.numbers_reserving(count, 0)
    }

    /// [`Checked::numbers`] into a vector with room for `extra` more, so that the k-d tree's
    /// zero tail does not copy the leaf blocks.
    fn numbers_reserving<T: Number>(&mut self, count: usize, extra: usize) -> io::Result<Vec<T>> {
        let mut out = pages::huge_with_capacity(count + extra);
        let mut buf = vec![0u8; CHUNK.min(count * T::SIZE)];
        let mut left = count;
        while left > 0 {
            let now = left.min(CHUNK / T::SIZE);
            let raw = &mut buf[..now * T::SIZE];
            self.take(raw)?;
            out.extend(raw.chunks_exact(T::SIZE).map(T::from_le));
            left -= now;
        }
        Ok(out)
    }
}

/// The numbers of the format: `f64` and `u32`, stored little-endian.
trait Number: Copy {
    /// The bytes of one number.
    const SIZE: usize;
    /// Appends the little-endian bytes of `self` to `out`.
    fn put_le(&self, out: &mut Vec<u8>);
    /// The number of the `SIZE` little-endian `bytes`.
    fn from_le(bytes: &[u8]) -> Self;
}

impl Number for f64 {
    const SIZE: usize = 8;
    fn put_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn from_le(bytes: &[u8]) -> Self {
        f64::from_le_bytes(bytes.try_into().expect("8 bytes"))
    }
}

impl Number for u32 {
    const SIZE: usize = 4;
    fn put_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn from_le(bytes: &[u8]) -> Self {
        u32::from_le_bytes(bytes.try_into().expect("4 bytes"))
    }
}

/// Reads the value terms of `len` rows of `n` states.
fn read_values<R: Read>(r: &mut Checked<R>, len: usize, n: usize) -> io::Result<ValueTerms> {
    Ok(ValueTerms {
        values: r.numbers(len)?,
        gradients: r.numbers(len * n)?,
        hessians: r.numbers(len * n * n)?,
    })
}

/// The counts of a file, from its header.
struct Shape {
    version: u32,
    n: u64,
    m: u64,
    len: u64,
    json: u64,
    ti: bool,
    ti_controls: bool,
    values: bool,
    ti_quu: bool,
    goal: bool,
}

impl Shape {
    /// Checks the magic, the version and the flags of `head` and reads its counts.
    fn from_header(head: &[u8; HEADER]) -> Result<Self> {
        if head[..8] != MAGIC {
            return Err(corrupt("not a memory file (bad magic)".into()));
        }
        let u32_at = |at: usize| u32::from_le_bytes(head[at..at + 4].try_into().expect("4"));
        let u64_at = |at: usize| u64::from_le_bytes(head[at..at + 8].try_into().expect("8"));
        let (version, flags) = (u32_at(8), u32_at(12));
        if version == 0 {
            return Err(corrupt("format version 0".into()));
        }
        if version > VERSION {
            return Err(Error::UnsupportedVersion {
                found: version,
                supported: VERSION,
            });
        }
        let known = match version {
            1 => FLAG_TI | FLAG_GOAL,
            2 => FLAG_TI | FLAG_GOAL | FLAG_TI_CONTROLS,
            3 => FLAG_TI | FLAG_GOAL | FLAG_TI_CONTROLS | FLAG_VALUES,
            _ => FLAG_TI | FLAG_GOAL | FLAG_TI_CONTROLS | FLAG_VALUES | FLAG_TI_QUU,
        };
        if flags & !known != 0 {
            return Err(corrupt(format!("unknown flags {flags:#x}")));
        }
        Ok(Shape {
            version,
            n: u64_at(16),
            m: u64_at(24),
            len: u64_at(32),
            json: u64_at(40),
            ti: flags & FLAG_TI != 0,
            ti_controls: flags & FLAG_TI_CONTROLS != 0,
            values: flags & FLAG_VALUES != 0,
            ti_quu: flags & FLAG_TI_QUU != 0,
            goal: flags & FLAG_GOAL != 0,
        })
    }

    /// The file length these counts imply, `None` on overflow.
    fn file_len(&self) -> Option<u64> {
        let (n, m, len) = (self.n, self.m, self.len);
        let gain = len.checked_mul(m)?.checked_mul(n)?;
        let hessians = len.checked_mul(m)?.checked_mul(m)?;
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
            if self.values {
                // V (1), V_x (n) and V_xx (n²) per row.
                len.checked_mul(n.checked_mul(n)?.checked_add(n)?.checked_add(1)?)?
            } else {
                0
            },
            if self.ti_quu { hessians } else { 0 },
            m.checked_mul(2)?,
            n,
            if self.goal { n } else { 0 },
        ];
        let f64s = per_f64.iter().try_fold(0u64, |a, &b| a.checked_add(b))?;
        let body = f64s.checked_mul(8)?.checked_add(len.checked_mul(8)?)?;
        body.checked_add(self.tree_len()?)?
            .checked_add(self.json)?
            .checked_add(HEADER as u64 + 4)
    }

    /// The bytes of the stored tree's index and splits (`4 N + 12 I`; none before version
    /// 5), `None` on overflow.
    fn tree_len(&self) -> Option<u64> {
        if self.version < 5 {
            return Some(0);
        }
        let internal = internal_nodes(usize::try_from(self.len).ok()?) as u64;
        self.len
            .checked_mul(4)?
            .checked_add(internal.checked_mul(12)?)
    }

    /// Reads the body after the header (its length is already checked against the file's)
    /// into unchecked arrays, metadata without its free-form fields, and the JSON text.
    fn read_body<R: Read>(&self, r: &mut Checked<R>) -> io::Result<Body> {
        let (n, m, len) = (self.n as usize, self.m as usize, self.len as usize);
        let stored_tree = self.version >= 5;
        // The tree's zero tail (LEAF_SIZE values) follows its leaf blocks.
        let states = r.numbers_reserving(len * n, usize::from(stored_tree) * LEAF_SIZE)?;
        let (states, points) = match stored_tree {
            true => (Vec::new(), Some(states)),
            false => (states, None),
        };
        let data = Exemplars {
            state_dim: n,
            control_dim: m,
            states,
            controls: r.numbers(len * m)?,
            gains: r.numbers(len * m * n)?,
            ti_gains: self.ti.then(|| r.numbers(len * m * n)).transpose()?,
            ti_controls: self.ti_controls.then(|| r.numbers(len * m)).transpose()?,
            values: self.values.then(|| read_values(r, len, n)).transpose()?,
            ti_quu: self.ti_quu.then(|| r.numbers(len * m * m)).transpose()?,
            solution_ids: r.numbers(len)?,
            steps: r.numbers(len)?,
        };
        let tree = match points {
            Some(points) => {
                let (index, internal) = (r.numbers(len)?, internal_nodes(len));
                let values = r.numbers(internal)?;
                let dims = r.numbers(internal)?;
                Some(TreeParts {
                    points,
                    index,
                    values,
                    dims,
                })
            }
            None => None,
        };
        let meta = Metadata {
            lower: r.numbers(m)?,
            upper: r.numbers(m)?,
            weights: r.numbers(n)?,
            goal: self.goal.then(|| r.numbers(n)).transpose()?,
            extra: serde_json::Map::new(),
        };
        let mut json = vec![0u8; self.json as usize];
        r.take(&mut json)?;
        Ok((data, tree, meta, json))
    }
}

/// What [`Shape::read_body`] reads: the unchecked arrays (without their states from version
/// 5), the stored tree (from version 5), the metadata without its free-form fields, and the
/// JSON text.
type Body = (Exemplars, Option<TreeParts>, Metadata, Vec<u8>);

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
            values: Some(ValueTerms {
                values: vec![3.0, 1.5],
                gradients: vec![0.5, -1.0, 0.25, 2.0],
                hessians: vec![2.0, 0.5, 0.5, 1.0, 4.0, -1.0, -1.0, 3.0],
            }),
            ti_quu: Some(vec![1.5, 0.5]),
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
        assert_eq!(back.states(), m.states());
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

    /// The bytes of `memory` in the layout of format versions 1 to 4 (states in exemplar
    /// order, no stored tree), written here field by field as those versions' code wrote
    /// them, independently of [`write_to`]; `version` goes in the header as given.
    fn old_bytes(memory: &Memory, version: u32) -> Vec<u8> {
        let (d, meta) = (memory.exemplars(), memory.metadata());
        let json = Value::Object(meta.extra.clone()).to_string().into_bytes();
        let flags = u32::from(d.ti_gains.is_some())
            | u32::from(meta.goal.is_some()) << 1
            | u32::from(d.ti_controls.is_some()) << 2
            | u32::from(d.values.is_some()) << 3
            | u32::from(d.ti_quu.is_some()) << 4;
        let mut out = MAGIC.to_vec();
        out.extend(version.to_le_bytes());
        out.extend(flags.to_le_bytes());
        for v in [d.state_dim, d.control_dim, d.len(), json.len()] {
            out.extend((v as u64).to_le_bytes());
        }
        let states = memory.states();
        let values = d
            .values
            .iter()
            .flat_map(|v| [&v.values, &v.gradients, &v.hessians]);
        let f64s = [&states, &d.controls, &d.gains]
            .into_iter()
            .chain(d.ti_gains.iter())
            .chain(d.ti_controls.iter())
            .chain(values)
            .chain(d.ti_quu.iter());
        for v in f64s.flatten() {
            out.extend(v.to_le_bytes());
        }
        for v in d.solution_ids.iter().chain(&d.steps) {
            out.extend(v.to_le_bytes());
        }
        let tail = [&meta.lower, &meta.upper, &meta.weights].into_iter();
        for v in tail.chain(meta.goal.iter()).flatten() {
            out.extend(v.to_le_bytes());
        }
        out.extend(&json);
        let crc = crc32fast::hash(&out);
        out.extend(crc.to_le_bytes());
        out
    }

    #[test]
    fn version_2_files_still_read_without_value_terms() {
        let mut data = memory().into_parts().0;
        (data.values, data.ti_quu) = (None, None);
        let old = Memory::new(data, memory().metadata().clone()).unwrap();
        let back = from_bytes(&old_bytes(&old, 2)).unwrap();
        assert_eq!(back.exemplars(), old.exemplars());
        assert_eq!(back.states(), old.states());
        assert_eq!(back.metadata(), old.metadata());
        assert_eq!(
            to_bytes(&back)[8..12],
            VERSION.to_le_bytes(),
            "rewritten as the current version"
        );
        let mut data = memory().into_parts().0;
        data.ti_quu = None;
        let with_values = Memory::new(data, memory().metadata().clone()).unwrap();
        let v2_with_values = old_bytes(&with_values, 2);
        assert!(matches!(
            from_bytes(&v2_with_values),
            Err(Error::Corrupt(_))
        ));
    }

    #[test]
    fn version_1_files_still_read_but_cannot_hold_ti_controls() {
        let mut data = memory().into_parts().0;
        (data.ti_controls, data.values, data.ti_quu) = (None, None, None);
        let old = Memory::new(data, memory().metadata().clone()).unwrap();
        let back = from_bytes(&old_bytes(&old, 1)).unwrap();
        assert_eq!(to_bytes(&back), to_bytes(&old));
        let mut data = memory().into_parts().0;
        (data.values, data.ti_quu) = (None, None);
        let with_controls = Memory::new(data, memory().metadata().clone()).unwrap();
        let v1_with_controls = old_bytes(&with_controls, 1);
        assert!(matches!(
            from_bytes(&v1_with_controls),
            Err(Error::Corrupt(_))
        ));
    }

    /// A version 3 file is a version 4 one without `Q_uu` (bit 4 unset): it reads
    /// to the same memory; one that sets those bits is corrupt.
    #[test]
    fn version_3_files_still_read_without_quu() {
        let mut data = memory().into_parts().0;
        data.ti_quu = None;
        let old = Memory::new(data, memory().metadata().clone()).unwrap();
        let back = from_bytes(&old_bytes(&old, 3)).unwrap();
        assert_eq!(back.exemplars(), old.exemplars());
        assert_eq!(back.states(), old.states());
        assert!(back.exemplars().ti_quu.is_none());
        let v3_with_quu = old_bytes(&memory(), 3);
        assert!(matches!(from_bytes(&v3_with_quu), Err(Error::Corrupt(_))));
    }

    /// A version 4 file (every field, the states in exemplar order) reads to the same memory,
    /// with the same tree: it is rewritten as the current version byte for byte.
    #[test]
    fn version_4_files_still_read_to_the_same_tree() {
        let big = wide_memory(300, None);
        for m in [memory(), big] {
            let back = from_bytes(&old_bytes(&m, 4)).unwrap();
            assert_eq!(back.exemplars(), m.exemplars());
            assert_eq!(back.states(), m.states());
            assert_eq!(to_bytes(&back), to_bytes(&m));
        }
    }

    /// `len` exemplars of 3 states (on a grid, so with ties) and 1 control, with `weights`.
    fn wide_memory(len: usize, weights: Option<Vec<f64>>) -> Memory {
        let grid = |k: usize, p: usize| (0..k).map(|i| ((i * p) % 97) as f64 / 4.0).collect();
        let data = Exemplars::new(3, 1, grid(len * 3, 31), grid(len, 7), grid(len * 3, 11));
        let mut meta = Metadata::unbounded(3, 1).unwrap();
        meta.weights = weights.unwrap_or(meta.weights);
        Memory::new(data, meta).unwrap()
    }

    /// The byte offsets of the stored tree's index, split values and split dimensions in
    /// the file of a [`wide_memory`] of `len` exemplars.
    fn tree_offsets(len: usize) -> (usize, usize, usize) {
        let index = HEADER + 8 * (3 * len + len + 3 * len) + 8 * len;
        let values = index + 4 * len;
        (index, values, values + 8 * internal_nodes(len))
    }

    /// The stored tree round-trips bit for bit, with and without weights; a tree whose splits
    /// or index were changed (with a valid checksum) is corrupt, never a memory whose
    /// searches are not exact.
    #[test]
    fn stored_trees_are_checked() {
        for weights in [None, Some(vec![1.0, 0.0, 9.0])] {
            let m = wide_memory(300, weights);
            let bytes = to_bytes(&m);
            let back = from_bytes(&bytes).unwrap();
            assert_eq!(
                (back.states(), to_bytes(&back)),
                (m.states(), bytes.clone())
            );
            let (index, values, dims) = tree_offsets(300);
            let at = |offset: usize, new: &[u8]| {
                let mut bad = bytes.clone();
                bad[offset..offset + new.len()].copy_from_slice(new);
                with_version(bad, VERSION)
            };
            let cases = [
                (at(values, &1e9f64.to_le_bytes()), "does not separate"),
                (at(dims + 4, &7u32.to_le_bytes()), "does not separate"),
                (at(index, &bytes[index + 4..index + 8]), "twice"),
                (
                    at(
                        index,
                        &[&bytes[index + 4..index + 8], &bytes[index..index + 4]].concat(),
                    ),
                    "index order",
                ),
            ];
            for (bad, why) in cases {
                match from_bytes(&bad) {
                    Err(Error::Corrupt(e)) => assert!(e.contains(why), "{why}: {e}"),
                    other => panic!("{why}: {other:?}"),
                }
            }
        }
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

    /// The errno of an [`Error::Io`] about `path`.
    fn errno_at(err: Error, path: &Path) -> Option<i32> {
        match err {
            Error::Io { path: p, source } if p == path => source.raw_os_error(),
            other => panic!("not an I/O error about {}: {other:?}", path.display()),
        }
    }

    #[test]
    fn load_reads_only_regular_files_of_their_declared_length() {
        let dir = std::env::temp_dir().join(format!("mbilqr-load-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        assert_eq!(errno_at(load(&dir).unwrap_err(), &dir), Some(EISDIR));
        let missing = dir.join("missing.mbq");
        assert_eq!(errno_at(load(&missing).unwrap_err(), &missing), Some(2));
        if cfg!(unix) {
            let zero = Path::new("/dev/zero");
            assert!(
                matches!(load(zero), Err(Error::Corrupt(why)) if why.contains("character device"))
            );
        }
        let path = dir.join("m.mbq");
        let bytes = to_bytes(&memory());
        for bad in [&bytes[..bytes.len() - 1], &[&bytes[..], b"x"].concat()[..]] {
            fs::write(&path, bad).unwrap();
            assert!(matches!(load(&path), Err(Error::Corrupt(why)) if why.contains("implies")));
        }
        fs::write(&path, &bytes).unwrap();
        assert_eq!(to_bytes(&load(&path).unwrap()), bytes);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn save_errors_name_the_path() {
        let dir = std::env::temp_dir().join(format!("mbilqr-save-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("no/such/folder/m.mbq");
        assert_eq!(
            errno_at(save(&memory(), &missing, false).unwrap_err(), &missing),
            Some(2)
        );
        for overwrite in [false, true] {
            let err = save(&memory(), &dir, overwrite).unwrap_err();
            assert_eq!(errno_at(err, &dir), Some(EISDIR));
        }
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0, "no file left");
        fs::remove_dir_all(&dir).unwrap();
    }
}
