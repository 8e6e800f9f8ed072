//! `mbilqr._core.Controller`: the memory-based controllers (`mbilqr_core::controller`), with
//! the controller protocol of `mbilqr.controllers` (`__call__`, `batch`, `reset`, `fresh`,
//! `stateful`).

use std::cell::RefCell;

use mbilqr_core::Error;
use mbilqr_core::controller::{Averaging, Controller, ControllerOptions};
use mbilqr_core::kdtree::Scratch;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use crate::convert::{Int, Real, is_canonical, read, read_indices, type_name};
use crate::error::{CoreResultExt, to_py};
use crate::memory::PyMemory;

/// Registers `Controller`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyController>()
}

thread_local! {
    /// The query buffers of `Controller.__call__` on this thread.
    static SCRATCH: RefCell<Scratch> = RefCell::default();
}

/// A memory-based controller x -> u: variant "A" (u_i), "C-TD" (u_i + K_i (x - x_i)),
/// "C-TI" (TI gains) or "C-TI-FF" (u_i + k^TI_i + K^TI_i (x - x_i)), averaged over the k
/// nearest exemplars (selection "nearest": kernel "mean", or "gaussian" with weights
/// exp(-(d_j² - d_1²) / 2h²)) or taken from the one of them of lowest predicted cost-to-go
/// c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2 (selection "value"), clipped to the bounds; with
/// single_use, each exemplar serves once until reset().
#[pyclass(name = "Controller", module = "mbilqr._core", frozen)]
pub(crate) struct PyController {
    pub(crate) inner: Controller,
}

/// The `mbilqr._core.Memory` of `memory`: the object itself, or the `.core` of an
/// `mbilqr.Memory`; a `TypeError` naming both accepted types otherwise.
fn core_memory<'py>(memory: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyMemory>> {
    if let Ok(core) = memory.cast::<PyMemory>() {
        return Ok(core.clone());
    }
    let inner = memory.getattr_opt("core")?;
    inner
        .and_then(|c| c.cast_into::<PyMemory>().ok())
        .ok_or_else(|| {
            PyTypeError::new_err(format!(
                "memory must be an mbilqr.Memory or mbilqr._core.Memory, got {}",
                type_name(&memory.as_borrowed())
            ))
        })
}

/// The settings of a controller as Python passes them: `None` leaves the core's default.
pub(crate) struct Settings<'s> {
    pub(crate) variant: Option<&'s str>,
    pub(crate) k: Option<i64>,
    pub(crate) kernel: Option<&'s str>,
    pub(crate) bandwidth: Option<f64>,
    pub(crate) single_use: Option<bool>,
    pub(crate) selection: Option<&'s str>,
}

impl Settings<'_> {
    /// The core's options: each name parsed by the core, `None` its default.
    fn options(&self) -> PyResult<ControllerOptions> {
        let d = ControllerOptions::default();
        let kernel = self.kernel.map(str::parse).transpose().py()?;
        Ok(ControllerOptions {
            variant: self
                .variant
                .map(str::parse)
                .transpose()
                .py()?
                .unwrap_or(d.variant),
            k: match self.k {
                Some(k) => Int(k).at_least("k", 1)?,
                None => d.k,
            },
            averaging: Averaging::new(kernel.unwrap_or(d.averaging.kernel()), self.bandwidth)
                .py()?,
            selection: self
                .selection
                .map(str::parse)
                .transpose()
                .py()?
                .unwrap_or(d.selection),
            single_use: self.single_use.unwrap_or(d.single_use),
        })
    }
}

impl PyController {
    /// The controller over `memory` with `settings`, its single-use marks restored from
    /// `used`.
    pub(crate) fn new(
        memory: &Bound<'_, PyMemory>,
        settings: Settings<'_>,
        used: Option<Vec<u32>>,
    ) -> PyResult<Self> {
        let options = settings.options()?;
        let inner = Controller::new(memory.get().inner.clone(), options).py()?;
        if let Some(used) = used.filter(|u| !u.is_empty()) {
            inner.mark_used(&used).py()?;
        }
        Ok(PyController { inner })
    }
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (memory, variant = None, k = None, kernel = None, bandwidth = None, single_use = None, used = None, selection = None))]
    #[allow(clippy::too_many_arguments)]
    fn py_new(
        memory: &Bound<'_, PyAny>,
        variant: Option<&str>,
        k: Option<Int>,
        kernel: Option<&str>,
        bandwidth: Option<Real>,
        single_use: Option<bool>,
        used: Option<&Bound<'_, PyAny>>,
        selection: Option<&str>,
    ) -> PyResult<Self> {
        let memory = core_memory(memory)?;
        let len = memory.get().inner.len();
        let used = used
            .filter(|u| !u.is_none())
            .map(|u| read_indices(u, "used", len))
            .transpose()?
            .map(|ix| ix.into_iter().map(|i| i as u32).collect());
        let settings = Settings {
            variant,
            k: k.map(|k| k.0),
            kernel,
            bandwidth: bandwidth.map(|b| b.0),
            single_use,
            selection,
        };
        Self::new(&memory, settings, used)
    }

    /// The control u (m,) for one state x (n,): a 1-D float array or a sequence of floats.
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.memory().control_dim();
        let fast = x.cast::<PyArray1<f64>>().ok().filter(|a| is_canonical(a));
        // SAFETY: the GIL is held and no Python code runs until the state has been read, so
        // nothing can write to the array meanwhile; `is_canonical` makes it C-contiguous,
        // aligned and native.
        let slice = fast.and_then(|a| unsafe { a.as_slice() }.ok());
        let owned;
        let state = match slice {
            Some(s) => s,
            None => {
                owned = read(x, "x", &[Some(self.inner.memory().state_dim())])?.data;
                &owned
            }
        };
        let mut buf = [0.0; 8];
        let mut heap = Vec::new();
        let u = if m <= buf.len() {
            &mut buf[..m]
        } else {
            heap.resize(m, 0.0);
            &mut heap[..]
        };
        SCRATCH
            .with_borrow_mut(|s| self.inner.control(state, u, s))
            .py()?;
        Ok(PyArray1::from_slice(py, u))
    }

    /// The controls U (B, m) for the states X (B, n), computed without the GIL on rayon's
    /// threads (in order, one by one, in single-use mode).
    #[allow(non_snake_case)]
    fn batch<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (n, m) = (
            self.inner.memory().state_dim(),
            self.inner.memory().control_dim(),
        );
        let x = read(X, "X", &[None, Some(n)])?;
        let rows = x.shape[0];
        let mut us = vec![0.0; rows * m];
        py.detach(|| mbilqr_core::error::ensure_finite("states", &x.data))
            .py()?;
        crate::signals::chunked(py, rows, |r| {
            self.inner.batch(
                &x.data[r.start * n..r.end * n],
                &mut us[r.start * m..r.end * m],
            )
        })?;
        let arr = Array2::from_shape_vec((rows, m), us)
            .map_err(|e| to_py(Error::Shape(format!("internal array: {e}"))))?;
        Ok(arr.into_pyarray(py).into_any())
    }

    /// Forgets the single-use marks (a new control run starts); a no-op for a controller
    /// without state.
    fn reset(&self) {
        self.inner.reset();
    }

    /// A new controller over the same memory with the same settings and no spent exemplars:
    /// the fresh copy for one control run.
    fn fresh(&self) -> Self {
        PyController {
            inner: self.inner.fresh(),
        }
    }

    /// True when the controls depend on the calls before (exactly when single_use), so that
    /// each control run needs fresh() or reset().
    /// Whether the controller applies the exact box-QP law (m >= 2, C-TI or C-TI-FF, and a
    /// memory with the TI pass's Q_uu) rather than the clip of the averaged proposal.
    #[getter]
    fn exact(&self) -> bool {
        self.inner.is_exact()
    }

    #[getter]
    fn stateful(&self) -> bool {
        self.inner.is_stateful()
    }

    /// The indices of the exemplars spent since the last reset, ascending (int64).
    #[getter]
    fn used<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let used: Vec<i64> = self.inner.used().into_iter().map(i64::from).collect();
        PyArray1::from_vec(py, used)
    }

    /// The memory.
    #[getter]
    fn memory(&self) -> PyMemory {
        PyMemory {
            inner: self.inner.memory().clone(),
        }
    }

    /// "A", "C-TD", "C-TI" or "C-TI-FF".
    #[getter]
    fn variant(&self) -> &'static str {
        self.inner.options().variant.name()
    }

    /// The number of neighbours.
    #[getter]
    fn k(&self) -> usize {
        self.inner.options().k
    }

    /// "mean" or "gaussian".
    #[getter]
    fn kernel(&self) -> &'static str {
        self.inner.options().averaging.kernel().name()
    }

    /// The Gaussian bandwidth h, or None.
    #[getter]
    fn bandwidth(&self) -> Option<f64> {
        self.inner.options().averaging.bandwidth()
    }

    /// "nearest" (the average of the k nearest) or "value" (the one of lowest c_i(x)).
    #[getter]
    fn selection(&self) -> &'static str {
        self.inner.options().selection.name()
    }

    /// Whether each exemplar serves only once until reset().
    #[getter]
    fn single_use(&self) -> bool {
        self.inner.options().single_use
    }

    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        (
            PyMemory,
            &'static str,
            usize,
            &'static str,
            Option<f64>,
            bool,
            Vec<u32>,
            &'static str,
        ),
    )> {
        let c = slf.get();
        let args = (
            c.memory(),
            c.variant(),
            c.k(),
            c.kernel(),
            c.bandwidth(),
            c.single_use(),
            c.inner.used(),
            c.selection(),
        );
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self) -> String {
        format!(
            "Controller(variant={:?}, k={}, kernel={:?}, bandwidth={:?}, single_use={}, selection={:?})",
            self.variant(),
            self.k(),
            self.kernel(),
            self.bandwidth(),
            self.single_use(),
            self.selection()
        )
    }
}
