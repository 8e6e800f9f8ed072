//! `mbilqr.solve_dare`.

use pyo3::prelude::*;

use crate::convert::{NdPair, matrix, matrix_to_numpy};
use crate::error::CoreResultExt;

/// Solves P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA for the stabilizing P; returns
/// (P, K) with K = (R + B'PB)^-1 B'PA.
#[pyfunction]
#[pyo3(name = "solve_dare")]
pub(crate) fn py_solve_dare<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    q: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
) -> PyResult<NdPair<'py>> {
    let (a, b) = (matrix(a, "A", None, None)?, matrix(b, "B", None, None)?);
    let (q, r) = (matrix(q, "Q", None, None)?, matrix(r, "R", None, None)?);
    let sol = py
        .detach(|| mbilqr_core::dare::solve_dare(&a, &b, &q, &r))
        .py()?;
    Ok((matrix_to_numpy(py, &sol.p)?, matrix_to_numpy(py, &sol.k)?))
}
