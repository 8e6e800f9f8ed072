//! `mbilqr._core.Memory` and `mbilqr._core.Controller`: the exemplar memory and its
//! controllers (`mbilqr_core::memory`, `::controller`, `::format`). The user-facing
//! `mbilqr.Memory` is a thin Python class around `_core.Memory` (python/mbilqr/memory.py).

use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::Arc;

use mbilqr_core::Error;
use mbilqr_core::controller::{Averaging, Controller, ControllerOptions, Variant};
use mbilqr_core::format;
use mbilqr_core::kdtree::Scratch;
use mbilqr_core::memory::{Exemplars, Memory, Metadata};
use numpy::ndarray::{Array2, ArrayView, Dimension, Ix1, Ix2, Ix3};
use numpy::{
    AllowTypeChange, Element, IntoPyArray, PyArray, PyArray1, PyArrayLike1, PyArrayLikeDyn,
    PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::convert::{read, read_vec_or};
use crate::error::{CoreResultExt, to_py};

/// Registers `Memory` and `Controller`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMemory>()?;
    m.add_class::<PyController>()?;
    Ok(())
}

thread_local! {
    /// The query buffers of `Controller.__call__` on this thread.
    static SCRATCH: RefCell<Scratch> = RefCell::default();
}

/// A typed error as a `PyErr`.
fn err(e: Error) -> PyErr {
    to_py(e)
}

/// An `InvalidArgumentError`.
fn invalid(why: String) -> PyErr {
    err(Error::InvalidArgument(why))
}

/// Reads an optional integer vector of `len` values in `0..=u32::MAX`; `None` gives
/// `default(i)`.
fn read_u32s(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    len: usize,
    default: impl Fn(usize) -> u32,
) -> PyResult<Vec<u32>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok((0..len).map(default).collect());
    };
    let arr: PyArrayLike1<'_, i64, AllowTypeChange> = obj.extract().map_err(|_| {
        err(Error::Shape(format!(
            "{name} must be a 1-D array of integers"
        )))
    })?;
    if arr.len() != len {
        return Err(err(Error::Shape(format!(
            "{name} has {} values, expected {len}",
            arr.len()
        ))));
    }
    arr.as_array()
        .iter()
        .map(|&v| {
            u32::try_from(v).map_err(|_| invalid(format!("{name} value {v} is not in 0..2^32")))
        })
        .collect()
}

/// Reads one state (`n`) or a batch (`B x n`); returns the values, `B` and whether `obj` was
/// a single state.
fn read_states(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<(Vec<f64>, usize, bool)> {
    let ndim = obj
        .extract::<PyArrayLikeDyn<'_, f64, AllowTypeChange>>()
        .map(|a| a.ndim())
        .unwrap_or(0);
    if ndim == 1 {
        Ok((read(obj, "X", &[Some(n)])?.data, 1, true))
    } else {
        let a = read(obj, "X", &[None, Some(n)])?;
        Ok((a.data, a.shape[0], false))
    }
}

/// A read-only NumPy view of `values` with `shape`, kept alive by `owner`.
fn view<'py, T: Element, D: Dimension>(
    owner: &Bound<'py, PyMemory>,
    values: &[T],
    shape: D,
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    let v = ArrayView::from_shape(shape, values)
        .map_err(|e| err(Error::Shape(format!("internal view: {e}"))))?;
    // SAFETY: `values` lies in the `Arc<Memory>` of `owner`, which is immutable and lives at
    // least as long as the array, whose base object is `owner`.
    let arr = unsafe { PyArray::borrow_from_array(&v, owner.clone().into_any()) };
    arr.getattr("flags")?.setattr("writeable", false)?;
    Ok(arr)
}

/// Parses the kernel name and bandwidth of a controller.
fn averaging(kernel: &str, bandwidth: Option<f64>) -> PyResult<Averaging> {
    match (kernel, bandwidth) {
        ("mean", None) => Ok(Averaging::Mean),
        ("gaussian", Some(bandwidth)) => Ok(Averaging::Gaussian { bandwidth }),
        ("mean", Some(_)) => Err(invalid("kernel=\"mean\" takes no bandwidth".into())),
        ("gaussian", None) => Err(invalid("kernel=\"gaussian\" needs a bandwidth".into())),
        (other, _) => Err(invalid(format!(
            "unknown kernel {other:?} (expected \"mean\" or \"gaussian\")"
        ))),
    }
}

/// A memory of exemplars with an exact k-d tree over its states (immutable).
#[pyclass(name = "Memory", module = "mbilqr._core", frozen)]
pub(crate) struct PyMemory {
    inner: Arc<Memory>,
}

#[pymethods]
impl PyMemory {
    /// Builds a memory from states (N, n), controls (N, m), TD gains (N, m, n) and optional
    /// TI gains (N, m, n) and TI controls u_i + k^TI_i (N, m), provenance (N ints each), bounds (m), weights (n), goal (n) and a
    /// metadata JSON object (text).
    #[staticmethod]
    #[pyo3(signature = (states, controls, gains, *, ti_gains = None, ti_controls = None, solution_ids = None, steps = None, lower = None, upper = None, weights = None, goal = None, meta = None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        py: Python<'_>,
        states: &Bound<'_, PyAny>,
        controls: &Bound<'_, PyAny>,
        gains: &Bound<'_, PyAny>,
        ti_gains: Option<&Bound<'_, PyAny>>,
        ti_controls: Option<&Bound<'_, PyAny>>,
        solution_ids: Option<&Bound<'_, PyAny>>,
        steps: Option<&Bound<'_, PyAny>>,
        lower: Option<&Bound<'_, PyAny>>,
        upper: Option<&Bound<'_, PyAny>>,
        weights: Option<&Bound<'_, PyAny>>,
        goal: Option<&Bound<'_, PyAny>>,
        meta: Option<&str>,
    ) -> PyResult<Self> {
        let x = read(states, "states", &[None, None])?;
        let (len, n) = (x.shape[0], x.shape[1]);
        let u = read(controls, "controls", &[Some(len), None])?;
        let m = u.shape[1];
        let k_shape = [Some(len), Some(m), Some(n)];
        let ti_gains = match ti_gains.filter(|t| !t.is_none()) {
            Some(t) => Some(read(t, "ti_gains", &k_shape)?.data),
            None => None,
        };
        let ti_controls = match ti_controls.filter(|t| !t.is_none()) {
            Some(t) => Some(read(t, "ti_controls", &[Some(len), Some(m)])?.data),
            None => None,
        };
        let data = Exemplars {
            state_dim: n,
            control_dim: m,
            states: x.data,
            controls: u.data,
            gains: read(gains, "gains", &k_shape)?.data,
            ti_gains,
            ti_controls,
            solution_ids: read_u32s(solution_ids, "solution_ids", len, |_| 0)?,
            steps: read_u32s(steps, "steps", len, |i| i as u32)?,
        };
        let mut meta_data = Metadata {
            lower: read_vec_or(lower, "lower", m, f64::NEG_INFINITY)?,
            upper: read_vec_or(upper, "upper", m, f64::INFINITY)?,
            weights: read_vec_or(weights, "weights", n, 1.0)?,
            goal: match goal.filter(|g| !g.is_none()) {
                Some(g) => Some(read(g, "goal", &[Some(n)])?.data),
                None => None,
            },
            ..Metadata::unbounded(n, m)
        };
        if let Some(json) = meta {
            meta_data = meta_data.with_extra_json(json).py()?;
        }
        let memory = py.detach(|| Memory::new(data, meta_data)).py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// Parses the bytes of a memory file (`to_bytes`, `save`).
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let memory = py.detach(|| format::from_bytes(data)).py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// The memory in the versioned, checksummed file format.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &format::to_bytes(&self.inner))
    }

    /// Reads a memory file.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let memory = py.detach(|| format::load(&path)).py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// Writes the memory file atomically (temporary file, fsync, rename); an existing file
    /// is replaced only with `overwrite=True`.
    #[pyo3(signature = (path, overwrite = false))]
    fn save(&self, py: Python<'_>, path: PathBuf, overwrite: bool) -> PyResult<()> {
        py.detach(|| format::save(&self.inner, &path, overwrite))
            .py()
    }

    /// The memories in order, with the metadata of the first.
    #[staticmethod]
    fn concat(py: Python<'_>, memories: Vec<Bound<'_, PyMemory>>) -> PyResult<Self> {
        let parts: Vec<Arc<Memory>> = memories.iter().map(|m| m.get().inner.clone()).collect();
        let refs: Vec<&Memory> = parts.iter().map(|m| &**m).collect();
        let memory = py.detach(|| Memory::concat(&refs)).py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// The memory of the exemplars `indices`, in that order.
    fn select(&self, py: Python<'_>, indices: &Bound<'_, PyAny>) -> PyResult<Self> {
        let arr: PyArrayLike1<'_, i64, AllowTypeChange> = indices.extract().map_err(|_| {
            err(Error::Shape(
                "indices must be a 1-D array of integers".into(),
            ))
        })?;
        let idx = arr
            .as_array()
            .iter()
            .map(|&i| usize::try_from(i).map_err(|_| invalid(format!("index {i} is negative"))))
            .collect::<PyResult<Vec<usize>>>()?;
        let memory = py.detach(|| self.inner.select(&idx)).py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// The `k` nearest exemplars of one state (n) or of each row of X (B, n): indices and
    /// weighted Euclidean distances, shaped (k,) or (B, k), nearest first, ties to the
    /// lower index.
    #[pyo3(signature = (X, k = 1))]
    #[allow(non_snake_case)]
    fn nearest<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
        k: i64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let k = usize::try_from(k).map_err(|_| invalid(format!("k = {k} must be >= 1")))?;
        let (xs, rows, one) = read_states(X, self.inner.state_dim())?;
        let (mut ix, mut dx) = (vec![0u32; rows * k], vec![0.0; rows * k]);
        py.detach(|| self.inner.tree().knn_batch(&xs, k, &mut ix, &mut dx))
            .py()?;
        let ix: Vec<i64> = ix.into_iter().map(i64::from).collect();
        let shape = if one { vec![k] } else { vec![rows, k] };
        let ix = PyArray1::from_vec(py, ix).reshape(shape.clone())?;
        let dx = PyArray1::from_vec(py, dx).reshape(shape)?;
        Ok((ix.into_any(), dx.into_any()))
    }

    /// A controller over this memory (see `Controller`).
    #[pyo3(signature = (variant = "C-TI", k = 1, *, kernel = "mean", bandwidth = None, single_use = false))]
    fn controller(
        slf: &Bound<'_, Self>,
        variant: &str,
        k: i64,
        kernel: &str,
        bandwidth: Option<f64>,
        single_use: bool,
    ) -> PyResult<PyController> {
        PyController::new(slf, variant, k, kernel, bandwidth, single_use, None)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// n, the state dimension.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.state_dim()
    }

    /// m, the control dimension.
    #[getter]
    fn control_dim(&self) -> usize {
        self.inner.control_dim()
    }

    /// The states x_i, (N, n), read-only.
    #[getter]
    fn states<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix2>>> {
        let m = &slf.get().inner;
        view(slf, &m.exemplars().states, Ix2(m.len(), m.state_dim()))
    }

    /// The controls u_i, (N, m), read-only.
    #[getter]
    fn controls<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix2>>> {
        let m = &slf.get().inner;
        view(slf, &m.exemplars().controls, Ix2(m.len(), m.control_dim()))
    }

    /// The time-dependent gains K_i, (N, m, n), read-only.
    #[getter]
    fn gains<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix3>>> {
        let m = &slf.get().inner;
        let shape = Ix3(m.len(), m.control_dim(), m.state_dim());
        view(slf, &m.exemplars().gains, shape)
    }

    /// The time-independent gains, (N, m, n), read-only, or None.
    #[getter]
    fn ti_gains<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyArray<f64, Ix3>>>> {
        let m = &slf.get().inner;
        let shape = Ix3(m.len(), m.control_dim(), m.state_dim());
        m.exemplars()
            .ti_gains
            .as_ref()
            .map(|t| view(slf, t, shape))
            .transpose()
    }

    /// The TI controls u_i + k^TI_i, (N, m), read-only, or None.
    #[getter]
    fn ti_controls<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyArray<f64, Ix2>>>> {
        let m = &slf.get().inner;
        let shape = Ix2(m.len(), m.control_dim());
        m.exemplars()
            .ti_controls
            .as_ref()
            .map(|t| view(slf, t, shape))
            .transpose()
    }

    /// The solution id of each exemplar, (N,) uint32, read-only.
    #[getter]
    fn solution_ids<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<u32, Ix1>>> {
        let m = &slf.get().inner;
        view(slf, &m.exemplars().solution_ids, Ix1(m.len()))
    }

    /// The time index of each exemplar in its solution, (N,) uint32, read-only.
    #[getter]
    fn steps<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<u32, Ix1>>> {
        let m = &slf.get().inner;
        view(slf, &m.exemplars().steps, Ix1(m.len()))
    }

    /// The lower control bound, (m,), read-only (-inf where unbounded).
    #[getter]
    fn lower<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix1>>> {
        let m = &slf.get().inner;
        view(slf, &m.metadata().lower, Ix1(m.control_dim()))
    }

    /// The upper control bound, (m,), read-only (+inf where unbounded).
    #[getter]
    fn upper<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix1>>> {
        let m = &slf.get().inner;
        view(slf, &m.metadata().upper, Ix1(m.control_dim()))
    }

    /// The state weights w of the metric d² = Σ w_j (x_j - y_j)², (n,), read-only.
    #[getter]
    fn weights<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix1>>> {
        let m = &slf.get().inner;
        view(slf, &m.metadata().weights, Ix1(m.state_dim()))
    }

    /// The goal state, (n,), read-only, or None.
    #[getter]
    fn goal<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyArray<f64, Ix1>>>> {
        let m = &slf.get().inner;
        let n = m.state_dim();
        m.metadata()
            .goal
            .as_ref()
            .map(|g| view(slf, g, Ix1(n)))
            .transpose()
    }

    /// The free-form metadata as JSON text.
    #[getter]
    fn meta_json(&self) -> String {
        self.inner.metadata().extra_json()
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        Ok((from_bytes, (slf.get().to_bytes(slf.py()),)))
    }

    fn __repr__(&self) -> String {
        format!(
            "Memory(len={}, dim={}, control_dim={}, ti_gains={})",
            self.inner.len(),
            self.inner.state_dim(),
            self.inner.control_dim(),
            self.inner.exemplars().ti_gains.is_some()
        )
    }
}

/// A memory-based controller x -> u: variant "A" (u_i), "C-TD" (u_i + K_i (x - x_i)),
/// "C-TI" (TI gains) or "C-TI-FF" (u_i + k^TI_i + K^TI_i (x - x_i)), averaged over the k nearest exemplars ("mean", or "gaussian" with
/// weights exp(-(d_j² - d_1²) / 2h²)), clipped to the bounds; with single_use, each
/// exemplar serves once until reset().
#[pyclass(name = "Controller", module = "mbilqr._core", frozen)]
pub(crate) struct PyController {
    inner: Controller,
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (memory, variant = "C-TI", k = 1, kernel = "mean", bandwidth = None, single_use = false, used = None))]
    fn new(
        memory: &Bound<'_, PyMemory>,
        variant: &str,
        k: i64,
        kernel: &str,
        bandwidth: Option<f64>,
        single_use: bool,
        used: Option<Vec<u32>>,
    ) -> PyResult<Self> {
        let options = ControllerOptions {
            variant: Variant::parse(variant).py()?,
            k: usize::try_from(k).map_err(|_| invalid(format!("k = {k} must be >= 1")))?,
            averaging: averaging(kernel, bandwidth)?,
            single_use,
        };
        let inner = Controller::new(memory.get().inner.clone(), options).py()?;
        if let Some(used) = used.filter(|u| !u.is_empty()) {
            inner.mark_used(&used).py()?;
        }
        Ok(PyController { inner })
    }

    /// The control u (m,) for one state x (n,): a 1-D float array or a sequence of floats.
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.memory().control_dim();
        let fast = x.cast::<PyArray1<f64>>().ok();
        // SAFETY: the GIL is held and no Python code runs until the state has been read, so
        // nothing can write to the array meanwhile.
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
        py.detach(|| self.inner.batch(&x.data, &mut us)).py()?;
        let arr = Array2::from_shape_vec((rows, m), us)
            .map_err(|e| err(Error::Shape(format!("internal array: {e}"))))?;
        Ok(arr.into_pyarray(py).into_any())
    }

    /// Forgets the single-use marks (a new control run starts).
    fn reset(&self) {
        self.inner.reset();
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
        match self.inner.options().averaging {
            Averaging::Mean => "mean",
            Averaging::Gaussian { .. } => "gaussian",
        }
    }

    /// The Gaussian bandwidth h, or None.
    #[getter]
    fn bandwidth(&self) -> Option<f64> {
        match self.inner.options().averaging {
            Averaging::Mean => None,
            Averaging::Gaussian { bandwidth } => Some(bandwidth),
        }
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
        );
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self) -> String {
        format!(
            "Controller(variant={:?}, k={}, kernel={:?}, bandwidth={:?}, single_use={})",
            self.variant(),
            self.k(),
            self.kernel(),
            self.bandwidth(),
            self.single_use()
        )
    }
}
