//! A fuzz test of the memory loader, [`format::from_bytes`], for a fixed budget of cases: over
//! arbitrary bytes and over mutations of a valid file (bit flips, truncations, appended bytes,
//! rewritten header counts, each with the checksum left stale or made valid again), it never
//! panics, returns either a memory or a typed error ([`Error::Corrupt`] or
//! [`Error::UnsupportedVersion`]), and never allocates more than a small multiple of the input.
//!
//! The allocations are counted by the [`Counting`] global allocator of this test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use mbilqr_core::format;
use mbilqr_core::{Error, Exemplars, Memory, Metadata};
use proptest::prelude::*;
use proptest::test_runner::Config;

/// The system allocator, counting the bytes live now and the most live since [`reset_peak`].
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded to `System` unchanged; only counters are updated.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// One test at a time, so that the counters see one loader only.
static SERIAL: Mutex<()> = Mutex::new(());

/// The fixed part of the allowance: the error message, the k-d tree's fixed buffers, ...
const SLACK: usize = 64 << 10;
/// The allowance per input byte: the arrays (1x), the k-d tree (its leaf blocks hold up to
/// twice the states), the JSON values and the checksum buffer.
const PER_BYTE: usize = 8;

/// The most bytes allocated, beyond those live before, while `from_bytes(bytes)` runs.
fn peak_of(bytes: &[u8]) -> (Result<Memory, Error>, usize) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let out = format::from_bytes(bytes);
    (out, PEAK.load(Ordering::Relaxed) - before)
}

/// Loads `bytes`, asserting a typed outcome within the allocation allowance.
fn check(bytes: &[u8]) -> Result<(), TestCaseError> {
    let (out, peak) = peak_of(bytes);
    prop_assert!(
        peak <= SLACK + PER_BYTE * bytes.len(),
        "{peak} bytes allocated for an input of {}",
        bytes.len()
    );
    match out {
        Ok(_) | Err(Error::Corrupt(_) | Error::UnsupportedVersion { .. }) => Ok(()),
        Err(other) => Err(TestCaseError::fail(format!("untyped outcome {other:?}"))),
    }
}

/// A valid file: 40 exemplars of 3 states and 2 controls, with TI gains and controls, a
/// goal and metadata.
fn valid_file() -> Vec<u8> {
    let (len, n, m) = (40, 3, 2);
    let wave = |k: usize| {
        (0..k)
            .map(|i| (i as f64 * 0.37).sin())
            .collect::<Vec<f64>>()
    };
    let mut data = Exemplars::new(n, m, wave(len * n), wave(len * m), wave(len * m * n));
    data.ti_gains = Some(wave(len * m * n));
    data.ti_controls = Some(wave(len * m));
    let mut meta = Metadata::unbounded(n, m)
        .unwrap()
        .with_extra_json(r#"{"system": "fuzz", "dt": 0.05}"#)
        .unwrap();
    meta.goal = Some(vec![0.0, 1.0, 0.0]);
    format::to_bytes(&Memory::new(data, meta).unwrap())
}

/// Recomputes the trailing CRC of `bytes` (at least 4 long), so that only the other checks
/// guard against the mutation.
fn fix_crc(bytes: &mut [u8]) {
    let body = bytes.len() - 4;
    let crc = crc32fast_hash(&bytes[..body]);
    bytes[body..].copy_from_slice(&crc.to_le_bytes());
}

/// CRC-32 (IEEE), bit by bit: the test does not depend on the core's own implementation.
fn crc32fast_hash(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = (crc >> 1) ^ (0xEDB8_8320 & (crc & 1).wrapping_neg());
        }
    }
    !crc
}

/// A mutation of a valid file.
#[derive(Debug, Clone)]
enum Mutation {
    /// Flips bit `bit` of byte `at` (modulo the length) for each pair.
    Flips(Vec<(usize, u8)>),
    /// Keeps the first `at` bytes (modulo the length).
    Truncate(usize),
    /// Appends bytes.
    Append(Vec<u8>),
    /// Sets the header count at `field` (0: n, 1: m, 2: N, 3: J) to `value`.
    Count(usize, u64),
    /// Grows the count at `field` by `by` and appends as many bytes of every section as
    /// that implies (zero bytes), so that the length matches again.
    Grow(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        prop::collection::vec((any::<usize>(), 0u8..8), 1..6).prop_map(Mutation::Flips),
        any::<usize>().prop_map(Mutation::Truncate),
        prop::collection::vec(any::<u8>(), 1..64).prop_map(Mutation::Append),
        (0usize..4, any::<u64>()).prop_map(|(f, v)| Mutation::Count(f, v)),
        (0usize..4, 0u64..1 << 20).prop_map(|(f, v)| Mutation::Count(f, v)),
        (0usize..4, 1u8..8).prop_map(|(f, by)| Mutation::Grow(f, by)),
    ]
}

/// `file` with `mutation` applied.
fn apply(mut file: Vec<u8>, mutation: &Mutation) -> Vec<u8> {
    let count_at = |f: usize| 16 + 8 * f;
    match mutation {
        Mutation::Flips(flips) => {
            let len = file.len();
            flips
                .iter()
                .for_each(|&(at, bit)| file[at % len] ^= 1 << bit);
        }
        Mutation::Truncate(at) => file.truncate(at % file.len()),
        Mutation::Append(extra) => file.extend_from_slice(extra),
        Mutation::Count(f, v) => {
            file[count_at(*f)..count_at(*f) + 8].copy_from_slice(&v.to_le_bytes())
        }
        Mutation::Grow(f, by) => {
            let at = count_at(*f);
            let old = u64::from_le_bytes(file[at..at + 8].try_into().unwrap());
            file[at..at + 8].copy_from_slice(&(old + u64::from(*by)).to_le_bytes());
            let grown = grown_len(&file);
            file.resize(grown.max(file.len()), 0);
        }
    }
    file
}

/// The length the (valid-file) header of `file` implies for its flags (TI gains, TI
/// controls and goal set, as in [`valid_file`]).
fn grown_len(file: &[u8]) -> usize {
    let c =
        |f: usize| u64::from_le_bytes(file[16 + 8 * f..24 + 8 * f].try_into().unwrap()) as usize;
    let (n, m, len, json) = (c(0), c(1), c(2), c(3));
    let f64s = len * n + len * m * 2 + len * m * n * 2 + 2 * m + 2 * n;
    48 + 8 * f64s + 8 * len + tree_bytes(len) + json + 4
}

/// The bytes of the stored k-d tree's index (`N` `u32`) and splits (`I` `f64` and `I`
/// `u32`, `I = 2^depth - 1` for the smallest depth whose leaves hold at most 16 rows).
fn tree_bytes(len: usize) -> usize {
    let depth = (0..).find(|&d| len.div_ceil(1 << d) <= 16).unwrap();
    4 * len + 12 * ((1usize << depth) - 1)
}

/// The cases of each property: 1,000 each, a few seconds in all.
fn config() -> Config {
    Config {
        cases: 1000,
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// Arbitrary bytes, some starting with the magic and a valid version.
    #[test]
    fn arbitrary_bytes_are_refused_cheaply(
        bytes in prop::collection::vec(any::<u8>(), 0..512),
        magic in any::<bool>(),
    ) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let mut bytes = bytes;
        if magic && bytes.len() >= 12 {
            bytes[..8].copy_from_slice(&format::MAGIC);
            bytes[8..12].copy_from_slice(&format::VERSION.to_le_bytes());
        }
        check(&bytes)?;
    }

    /// Mutations of a valid file, with the checksum stale or recomputed.
    #[test]
    fn mutated_files_are_refused_or_read_cheaply(m in mutation(), recrc in any::<bool>()) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let mut bytes = apply(valid_file(), &m);
        if recrc && bytes.len() >= 4 {
            fix_crc(&mut bytes);
        }
        check(&bytes)?;
    }
}

/// The valid file reads back, within the allowance, and the test's CRC is the format's.
#[test]
fn the_valid_file_reads_within_the_allowance() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut bytes = valid_file();
    let stored = bytes[bytes.len() - 4..].to_vec();
    fix_crc(&mut bytes);
    assert_eq!(bytes[bytes.len() - 4..], stored[..]);
    let (out, peak) = peak_of(&bytes);
    assert_eq!(out.unwrap().len(), 40);
    assert!(peak <= SLACK + PER_BYTE * bytes.len(), "{peak} bytes");
}
