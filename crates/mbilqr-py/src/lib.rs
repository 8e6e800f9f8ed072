//! `mbilqr._core`: the PyO3 binding of `mbilqr-core`. Each submodule wraps pure core functions
//! in thin `#[pyfunction]`s and `#[pyclass]`es; errors map onto `mbilqr.errors`.

// `!(x > 0.0)` is deliberate: unlike `x <= 0.0`, it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use pyo3::prelude::*;

mod convert;
mod dare;
mod error;
mod ilqr;
mod memory;

/// The extension module `mbilqr._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(dare::py_solve_dare, m)?)?;
    ilqr::register(m)?;
    memory::register(m)?;
    Ok(())
}
