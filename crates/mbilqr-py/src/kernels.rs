//! `mbilqr._core.solve_dare` and `box_qp`: the small numerical kernels of the core.

use mbilqr_core::boxqp::{BoxQp, BoxQpOptions};
use mbilqr_core::dare::solve_dare;
use pyo3::prelude::*;

use crate::convert::{NdArray, NdPair, read, read_opt, to_numpy};
use crate::error::CoreResultExt;

/// Registers the functions of this module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(py_solve_dare, m)?)?;
    m.add_function(wrap_pyfunction!(box_qp, m)?)?;
    Ok(())
}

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
    let a = read(a, "A", &[None, None])?;
    let n = a.shape[0];
    let b = read(b, "B", &[Some(n), None])?;
    let m = b.shape[1];
    let q = read(q, "Q", &[Some(n), Some(n)])?.data;
    let r = read(r, "R", &[Some(m), Some(m)])?.data;
    let sol = py
        .detach(|| solve_dare(n, m, &a.data, &b.data, &q, &r))
        .py()?;
    Ok((to_numpy(py, sol.p, &[n, n])?, to_numpy(py, sol.k, &[m, n])?))
}

/// Solves min 1/2 x'Hx + g'x subject to lower <= x <= upper by projected Newton; returns
/// (x, free) where free[i] is False for variables clamped at the solution.
#[pyfunction]
#[pyo3(signature = (H, g, lower, upper, x0 = None))]
#[allow(non_snake_case)]
fn box_qp<'py>(
    py: Python<'py>,
    H: &Bound<'py, PyAny>,
    g: &Bound<'py, PyAny>,
    lower: &Bound<'py, PyAny>,
    upper: &Bound<'py, PyAny>,
    x0: Option<&Bound<'py, PyAny>>,
) -> PyResult<(NdArray<'py>, Vec<bool>)> {
    let g = read(g, "g", &[None])?.data;
    let m = g.len();
    let h = read(H, "H", &[Some(m), Some(m)])?.data;
    let lower = read(lower, "lower", &[Some(m)])?.data;
    let upper = read(upper, "upper", &[Some(m)])?.data;
    let start = read_opt(x0, "x0", &[Some(m)])?;
    let mut qp = BoxQp::new(m, BoxQpOptions::default()).py()?;
    let mut x = vec![0.0; m]; // the output
    qp.solve(&h, &g, &lower, &upper, start.as_deref(), &mut x)
        .py()?;
    let free = qp.free().to_vec();
    Ok((to_numpy(py, x, &[m])?, free))
}
