//! Signals (Ctrl-C) during long Rust work.
//!
//! The binding releases the GIL for its long calls, so Python's own handler for SIGINT only
//! records the signal; the exception it raises (`KeyboardInterrupt`) is delivered when the
//! thread next runs [`Python::check_signals`]. Two helpers make that happen within a fraction
//! of a second:
//!
//! - [`chunked`] runs work over the rows of a batch in consecutive chunks, each without the
//!   GIL, and checks for signals between chunks; the chunks grow or shrink so that each takes
//!   about [`TARGET`] (the first has [`FIRST_ROWS`] rows);
//! - [`detached`] runs work that cannot be split (a k-d tree build) on its own thread while the
//!   calling thread checks for signals every [`POLL`]; on a signal it returns the exception at
//!   once and the thread finishes on its own, its result dropped.

use std::ops::Range;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::thread;
use std::time::{Duration, Instant};

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::error::CoreResultExt;

/// The rows of the first chunk of [`chunked`]: few enough to take well under a second at
/// the slowest query rates (many neighbours in a large memory, a busy machine).
const FIRST_ROWS: usize = 1 << 12;
/// The fewest rows of a chunk of [`chunked`].
const MIN_ROWS: usize = 1 << 10;
/// The time a chunk of [`chunked`] aims at: short enough that a chunk sized at a quiet moment
/// still ends well within a second when a loaded machine runs it four times slower.
const TARGET: Duration = Duration::from_millis(50);
/// How often [`detached`] checks for signals.
const POLL: Duration = Duration::from_millis(50);

/// Runs `work(rows)` over consecutive ranges covering `0..rows`, in order, each without the
/// GIL, and checks for signals between them (see the module docs). There is at least one
/// range (`0..0` for no rows), so that the work's own argument checks always run.
pub(crate) fn chunked<F>(py: Python<'_>, rows: usize, mut work: F) -> PyResult<()>
where
    F: FnMut(Range<usize>) -> mbilqr_core::Result<()> + Send,
{
    let (mut at, mut size) = (0, FIRST_ROWS);
    loop {
        let end = rows.min(at + size);
        let started = Instant::now();
        py.detach(|| work(at..end)).py()?;
        py.check_signals()?;
        if end == rows {
            return Ok(());
        }
        size = next_size(size, started.elapsed());
        at = end;
    }
}

/// The rows of the chunk after one of `size` rows that took `took`: as many as would take
/// [`TARGET`] at the same rate, but at most 8 times `size` and at least [`MIN_ROWS`].
fn next_size(size: usize, took: Duration) -> usize {
    let rate = size as f64 / took.as_secs_f64().max(1e-6);
    let rows = (rate * TARGET.as_secs_f64()) as usize;
    rows.clamp(MIN_ROWS, size.saturating_mul(8).max(MIN_ROWS))
}

/// Runs `work` on a new thread and waits for its result without the GIL, checking for signals
/// every [`POLL`] (see the module docs).
pub(crate) fn detached<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    let (send, mut result) = mpsc::sync_channel(1);
    thread::Builder::new()
        .name("mbilqr-work".into())
        .spawn(move || {
            // The receiver is gone only if a signal ended the call: the result is not needed.
            let _ = send.send(work());
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start a thread: {e}")))?;
    loop {
        // The receiver moves to the GIL-free closure and back (it is `Send`, not `Sync`).
        let (back, received) = py.detach(move || {
            let received = result.recv_timeout(POLL);
            (result, received)
        });
        result = back;
        match received {
            Ok(value) => return Ok(value),
            Err(RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err("the worker thread panicked"));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_track_the_target_time() {
        assert_eq!(next_size(10_000, Duration::ZERO), 80_000);
        assert_eq!(next_size(10_000, TARGET / 2), 20_000);
        assert_eq!(next_size(10_000, TARGET * 4), 2_500);
        assert_eq!(next_size(MIN_ROWS, TARGET * 3), MIN_ROWS);
    }
}
