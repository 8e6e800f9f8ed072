//! `mbilqr._core`: the PyO3 binding of `mbilqr-core`. Each submodule wraps pure core functions
//! in thin `#[pyfunction]`s and `#[pyclass]`es; errors map onto `mbilqr.errors`.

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
