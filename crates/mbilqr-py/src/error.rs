//! The core [`Error`] enum mapped, variant by variant, onto the exception classes of
//! `mbilqr.errors` (a small hierarchy under `mbilqr.MbilqrError`, defined in Python so that
//! classes such as `ShapeError` can also derive from `ValueError`).

use mbilqr_core::Error;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// The `mbilqr.errors` class for a core error variant.
fn class_name(err: &Error) -> &'static str {
    match err {
        Error::Shape(_) => "ShapeError",
        Error::NonFinite(_) => "NonFiniteError",
        Error::InvalidArgument(_) => "InvalidArgumentError",
        Error::NotPositiveDefinite(_) => "NotPositiveDefiniteError",
        Error::Unstabilizable(_) => "UnstabilizableError",
        Error::NoConvergence(_) => "ConvergenceError",
        Error::Dynamics(_) => "DynamicsError",
        Error::EmptyMemory => "EmptyMemoryError",
        Error::Corrupt(_) => "CorruptFileError",
        Error::UnsupportedVersion { .. } => "UnsupportedVersionError",
        Error::FileExists(_) => "MemoryFileExistsError",
        Error::Io(_) => "OSError",
    }
}

/// Looks up `mbilqr.errors.<name>` once per class.
fn exception_type<'py>(py: Python<'py>, name: &'static str) -> PyResult<Bound<'py, PyType>> {
    static MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let module = MODULE.get_or_try_init(py, || py.import("mbilqr.errors").map(Bound::unbind))?;
    Ok(module.bind(py).getattr(name)?.cast_into::<PyType>()?)
}

/// Converts a core error into the matching Python exception. I/O errors become the builtin
/// `OSError` subclass for their kind (`FileNotFoundError`, `PermissionError`, ...).
pub(crate) fn to_py(err: Error) -> PyErr {
    if let Error::Io(io) = err {
        return io.into();
    }
    Python::attach(|py| match exception_type(py, class_name(&err)) {
        Ok(cls) => PyErr::from_type(cls, err.to_string()),
        Err(lookup) => lookup,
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
