//! The core [`Error`] enum mapped, variant by variant, onto the exception classes of
//! `mbilqr.errors` (a small hierarchy under `mbilqr.MbilqrError`, defined in Python so that
//! classes such as `ShapeError` can also derive from `ValueError`). The classes are looked up
//! once, when `mbilqr._core` is imported ([`init`]).

use std::io;
use std::path::Path;

use mbilqr_core::Error;
use pyo3::exceptions::{PyOSError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// The `mbilqr.errors` class of each error variant, in the order of [`slot`].
const CLASS_NAMES: [&str; 11] = [
    "ShapeError",
    "NonFiniteError",
    "InvalidArgumentError",
    "NotPositiveDefiniteError",
    "UnstabilizableError",
    "ConvergenceError",
    "DynamicsError",
    "EmptyMemoryError",
    "CorruptFileError",
    "UnsupportedVersionError",
    "MemoryFileExistsError",
];

/// The classes of [`CLASS_NAMES`], resolved at import.
static CLASSES: PyOnceLock<Vec<Py<PyType>>> = PyOnceLock::new();

/// Resolves the exception classes of `mbilqr.errors` (which does not import `_core`, so this
/// is safe from the module's init).
pub(crate) fn init(py: Python<'_>) -> PyResult<()> {
    CLASSES.get_or_try_init(py, || {
        let module = py.import("mbilqr.errors")?;
        CLASS_NAMES
            .iter()
            .map(|name| Ok(module.getattr(*name)?.cast_into::<PyType>()?.unbind()))
            .collect::<PyResult<Vec<_>>>()
    })?;
    Ok(())
}

/// The index in [`CLASS_NAMES`] of an error variant; `None` for I/O errors, which map onto
/// the builtin `OSError` classes.
fn slot(err: &Error) -> Option<usize> {
    Some(match err {
        Error::Shape(_) => 0,
        Error::NonFinite(_) => 1,
        Error::InvalidArgument(_) => 2,
        Error::NotPositiveDefinite(_) => 3,
        Error::Unstabilizable(_) => 4,
        Error::NoConvergence(_) => 5,
        Error::Dynamics(_) => 6,
        Error::EmptyMemory => 7,
        Error::Corrupt(_) => 8,
        Error::UnsupportedVersion { .. } => 9,
        Error::FileExists(_) => 10,
        Error::Io { .. } => return None,
    })
}

/// Converts a core error into the matching Python exception. I/O errors become the builtin
/// `OSError` subclass of their errno (`FileNotFoundError`, `PermissionError`, ...), with
/// `errno`, `strerror` and `filename` set ([`os_error`]).
pub(crate) fn to_py(err: Error) -> PyErr {
    match (slot(&err), err) {
        (_, Error::Io { path, source }) => os_error(&path, &source),
        (Some(i), err) => Python::attach(|py| match CLASSES.get(py) {
            Some(classes) => PyErr::from_type(classes[i].bind(py).clone(), err.to_string()),
            None => PyRuntimeError::new_err(format!("mbilqr._core is not initialized: {err}")),
        }),
        (None, err) => PyRuntimeError::new_err(err.to_string()),
    }
}

/// `OSError(errno, strerror, filename)`, which Python turns into the subclass of the errno,
/// as `open` raises it: `FileNotFoundError(2, 'No such file or directory', '/x.mbq')`. An
/// error with no errno (none of the core's) gets `EIO` and its own message.
fn os_error(path: &Path, source: &io::Error) -> PyErr {
    const EIO: i32 = 5;
    Python::attach(|py| {
        let errno = source.raw_os_error().unwrap_or(EIO);
        let strerror = match source.raw_os_error() {
            Some(e) => py
                .import("os")
                .and_then(|os| os.call_method1("strerror", (e,)))
                .and_then(|s| s.extract::<String>())
                .unwrap_or_else(|_| source.to_string()),
            None => source.to_string(),
        };
        PyOSError::new_err((errno, strerror, path.as_os_str().to_os_string()))
    })
}

/// `.py()` turns a core `Result` into a `PyResult` through [`to_py`].
pub(crate) trait CoreResultExt<T> {
    /// Maps the error with [`to_py`].
    fn py(self) -> PyResult<T>;
}

impl<T> CoreResultExt<T> for mbilqr_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}
