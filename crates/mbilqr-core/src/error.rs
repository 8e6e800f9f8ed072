//! The one error type of `mbilqr-core`.
//!
//! Every fallible public function returns [`Result<T>`]. The Python binding maps each
//! variant onto one exception class of `mbilqr` (see `crates/mbilqr-py/src/error.rs`).

use std::path::PathBuf;

/// Everything that can go wrong in `mbilqr-core`.
///
/// ```
/// use mbilqr_core::{Error, QuadraticCost};
/// let err = QuadraticCost::new(&[1.0], &[1.0], &[1.0], vec![f64::NAN], None).unwrap_err();
/// assert!(matches!(err, Error::NonFinite(_)));
/// ```
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An array or matrix has the wrong shape or length.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// An input holds NaN or an infinity where a finite number is required.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// An argument is out of its valid range (e.g. a negative tolerance, lower > upper).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A matrix that must be symmetric positive (semi)definite is not.
    #[error("not positive definite: {0}")]
    NotPositiveDefinite(String),
    /// The Riccati data have no stabilizing solution: (A, B) is not stabilizable.
    #[error("unstabilizable: {0}")]
    Unstabilizable(String),
    /// An iterative method did not converge to a solution that passes its checks.
    #[error("no convergence: {0}")]
    NoConvergence(String),
    /// A user-supplied dynamics model failed or returned bad data.
    #[error("dynamics failed: {0}")]
    Dynamics(String),
    /// An operation needs at least one exemplar, and the memory has none.
    #[error("the memory is empty")]
    EmptyMemory,
    /// A memory file is truncated, corrupted, or not a memory file at all.
    #[error("corrupt memory file: {0}")]
    Corrupt(String),
    /// A memory file was written by a newer, unsupported version of the format.
    #[error("unsupported memory file version {found} (this build reads up to {supported})")]
    UnsupportedVersion {
        /// The version stored in the file.
        found: u32,
        /// The newest version this build can read.
        supported: u32,
    },
    /// Saving would overwrite an existing file and `overwrite` was not requested.
    #[error("file exists: {0} (pass overwrite=True to replace it)")]
    FileExists(PathBuf),
    /// An operating-system I/O error on a file or directory.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory concerned, as the caller named it.
        path: PathBuf,
        /// The error of the operating system (its `raw_os_error` is the errno).
        #[source]
        source: std::io::Error,
    },
}

/// `Result` specialised to [`Error`].
///
/// ```
/// use mbilqr_core::{Error, QuadraticCost, Result};
/// fn cost_of(x: &[f64], u: &[f64]) -> Result<f64> {
///     QuadraticCost::new(&[2.0], &[3.0], &[5.0], vec![1.0], None)?.total(x, u)
/// }
/// assert_eq!(cost_of(&[0.0, 2.0], &[1.0]).unwrap(), 10.0); // 2 (0 - 1)² + 3 + 5 (2 - 1)²
/// assert!(matches!(cost_of(&[0.0], &[1.0]), Err(Error::Shape(_))), "X needs H + 1 states");
/// ```
pub type Result<T> = std::result::Result<T, Error>;

/// Returns [`Error::NonFinite`] naming `what` unless every value is finite.
pub fn ensure_finite(what: &str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::NonFinite(what.to_owned()))
    }
}

/// Returns [`Error::Shape`] unless `values.len() == expected`.
pub fn ensure_len(what: &str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(Error::Shape(format!(
            "{what} has {} values, expected {expected}",
            values.len()
        )))
    }
}

/// Returns [`Error::InvalidArgument`] naming `what` unless `lower_i <= upper_i` for every `i`,
/// with no NaN (infinite bounds are fine).
pub fn ensure_bounds(what: &str, lower: &[f64], upper: &[f64]) -> Result<()> {
    if lower.iter().zip(upper).all(|(l, u)| l <= u) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "{what} need lower <= upper, without NaN"
        )))
    }
}

/// The length `Π dims` of a buffer of `f64`, or [`Error::InvalidArgument`] naming `what` when
/// the product overflows or exceeds what one allocation can hold.
pub fn buffer_len(what: &str, dims: &[usize]) -> Result<usize> {
    let len = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
    match len {
        Some(len) if len <= isize::MAX as usize / size_of::<f64>() => Ok(len),
        _ => Err(Error::InvalidArgument(format!(
            "{what}: dimensions {dims:?} are too large"
        ))),
    }
}

/// The item of `all` whose `name` is `text`, or [`Error::InvalidArgument`] listing the valid
/// names of `what`: the [`std::str::FromStr`] of the core's named enums.
pub(crate) fn parse_name<T: Copy>(
    what: &str,
    text: &str,
    all: &[T],
    name: impl Fn(T) -> &'static str,
) -> Result<T> {
    all.iter()
        .copied()
        .find(|&v| name(v) == text)
        .ok_or_else(|| {
            let names: Vec<String> = all.iter().map(|&v| format!("{:?}", name(v))).collect();
            Error::InvalidArgument(format!(
                "unknown {what} {text:?} (expected one of {})",
                names.join(", ")
            ))
        })
}
