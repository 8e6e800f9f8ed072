//! `mbilqr._core`: the PyO3 binding of `mbilqr-core`, one file per family of the Python
//! package: the dynamics ([`dynamics`]), iLQR ([`ilqr`]), the small numerical kernels
//! ([`kernels`]), the memory ([`memory`]) and its controllers ([`controller`]); [`signals`] lets Ctrl-C
//! stop their long calls. Each wraps pure
//! core functions in thin `#[pyfunction]`s and `#[pyclass]`es: it converts arrays, fills
//! omitted options from the core's defaults, and maps errors onto `mbilqr.errors`.

use mbilqr_core::controller::{Kernel, Selection, Variant};
use mbilqr_core::ilqr::ForwardPass;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

mod controller;
mod convert;
mod dynamics;
mod error;
mod ilqr;
mod kernels;
mod memory;
mod signals;

/// The extension module `mbilqr._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::init(m.py())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    let py = m.py();
    m.add("VARIANTS", PyTuple::new(py, Variant::NAMES)?)?;
    m.add("KERNELS", PyTuple::new(py, Kernel::NAMES)?)?;
    m.add("SELECTIONS", PyTuple::new(py, Selection::NAMES)?)?;
    m.add("FORWARD_PASSES", PyTuple::new(py, ForwardPass::NAMES)?)?;
    m.add_class::<dynamics::PyPendulum>()?;
    m.add_class::<dynamics::PyDoublePendulum>()?;
    m.add_class::<dynamics::PyDoublePendulumBatch>()?;
    m.add_class::<dynamics::PyDelayPredictor>()?;
    ilqr::register(m)?;
    kernels::register(m)?;
    memory::register(m)?;
    controller::register(m)?;
    Ok(())
}
