//! `mbilqr._core.Memory`: the exemplar memory with its k-d tree and its file format
//! (`mbilqr_core::memory`, `::format`). The user-facing `mbilqr.Memory` is a thin Python class
//! around it.

use std::path::PathBuf;
use std::sync::Arc;

use mbilqr_core::Error;
use mbilqr_core::format;
use mbilqr_core::memory::{Exemplars, Memory, Metadata};
use mbilqr_core::value::ValueTerms;
use numpy::ndarray::{ArrayView, Dimension, Ix1, Ix2, Ix3};
use numpy::{Element, PyArray, PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::controller::PyController;
use crate::convert::{read, read_opt};
use crate::error::{CoreResultExt, to_py};
use crate::signals;

/// Registers `Memory`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMemory>()
}

/// A typed error as a `PyErr`.
fn err(e: Error) -> PyErr {
    to_py(e)
}

/// An `InvalidArgumentError`.
pub(crate) fn invalid(why: String) -> PyErr {
    err(Error::InvalidArgument(why))
}

/// Reads an optional integer vector of `len` values in `0..=u32::MAX` (`None` when absent);
/// floats and booleans are refused, not truncated.
fn read_u32s(obj: Option<&Bound<'_, PyAny>>, name: &str, len: usize) -> PyResult<Option<Vec<u32>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let values = crate::convert::read_integers(obj, name)?;
    if values.len() != len {
        return Err(err(Error::Shape(format!(
            "{name} has {} values, expected {len}",
            values.len()
        ))));
    }
    values
        .into_iter()
        .map(|v| {
            u32::try_from(v).map_err(|_| invalid(format!("{name} value {v} is not in 0..2^32")))
        })
        .collect::<PyResult<Vec<u32>>>()
        .map(Some)
}

/// Reads one state (`n`) or a batch (`B x n`); returns the values, `B` and whether `obj` was
/// a single state.
pub(crate) fn read_states(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<(Vec<f64>, usize, bool)> {
    if crate::convert::canonical(obj, "X")?.ndim() == 1 {
        Ok((read(obj, "X", &[Some(n)])?.data, 1, true))
    } else {
        let a = read(obj, "X", &[None, Some(n)])?;
        Ok((a.data, a.shape[0], false))
    }
}

/// The value terms from `values` (N), `gradients` (N, n) and `hessians` (N, n, n): all three
/// or none (`InvalidArgumentError` for some only; the core checks finiteness).
fn read_value_terms(
    values: Option<&Bound<'_, PyAny>>,
    gradients: Option<&Bound<'_, PyAny>>,
    hessians: Option<&Bound<'_, PyAny>>,
    len: usize,
    n: usize,
) -> PyResult<Option<ValueTerms>> {
    let v = read_opt(values, "values", &[Some(len)])?;
    let g = read_opt(gradients, "value_gradients", &[Some(len), Some(n)])?;
    let h = read_opt(hessians, "value_hessians", &[Some(len), Some(n), Some(n)])?;
    match (v, g, h) {
        (Some(values), Some(gradients), Some(hessians)) => Ok(Some(ValueTerms {
            values,
            gradients,
            hessians,
        })),
        (None, None, None) => Ok(None),
        _ => Err(invalid(
            "values, value_gradients and value_hessians go together: give all three or none".into(),
        )),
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

/// A memory of exemplars with an exact k-d tree over its states (immutable).
#[pyclass(name = "Memory", module = "mbilqr._core", frozen)]
pub(crate) struct PyMemory {
    pub(crate) inner: Arc<Memory>,
}

#[pymethods]
impl PyMemory {
    /// Builds a memory from states (N, n), controls (N, m), TD gains (N, m, n) and optional
    /// TI gains (N, m, n) and TI controls u_i + k^TI_i (N, m), value terms V_i (N), V_x,i
    /// (N, n) and V_xx,i (N, n, n) (all three or none), provenance (N ints each), bounds (m),
    /// weights (n), goal (n) and a metadata JSON object (text).
    #[staticmethod]
    #[pyo3(signature = (states, controls, gains, *, ti_gains = None, ti_controls = None, values = None, value_gradients = None, value_hessians = None, ti_quu = None, solution_ids = None, steps = None, lower = None, upper = None, weights = None, goal = None, meta = None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        py: Python<'_>,
        states: &Bound<'_, PyAny>,
        controls: &Bound<'_, PyAny>,
        gains: &Bound<'_, PyAny>,
        ti_gains: Option<&Bound<'_, PyAny>>,
        ti_controls: Option<&Bound<'_, PyAny>>,
        values: Option<&Bound<'_, PyAny>>,
        value_gradients: Option<&Bound<'_, PyAny>>,
        value_hessians: Option<&Bound<'_, PyAny>>,
        ti_quu: Option<&Bound<'_, PyAny>>,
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
        let mut data = Exemplars::new(n, m, x.data, u.data, read(gains, "gains", &k_shape)?.data);
        (data.ti_gains, data.ti_controls) = (ti_gains, ti_controls);
        data.values = read_value_terms(values, value_gradients, value_hessians, len, n)?;
        data.ti_quu = read_opt(ti_quu, "ti_quu", &[Some(len), Some(m), Some(m)])?;
        if let Some(ids) = read_u32s(solution_ids, "solution_ids", len)? {
            data.solution_ids = ids;
        }
        if let Some(steps) = read_u32s(steps, "steps", len)? {
            data.steps = steps;
        }
        let mut meta_data = Metadata::unbounded(n, m).py()?;
        let fields = [
            (&mut meta_data.lower, lower, "lower", m),
            (&mut meta_data.upper, upper, "upper", m),
            (&mut meta_data.weights, weights, "weights", n),
        ];
        for (field, obj, name, len) in fields {
            if let Some(values) = read_opt(obj, name, &[Some(len)])? {
                *field = values;
            }
        }
        meta_data.goal = read_opt(goal, "goal", &[Some(n)])?;
        if let Some(json) = meta {
            meta_data = meta_data.with_extra_json(json).py()?;
        }
        let memory = signals::detached(py, move || Memory::new(data, meta_data))?.py()?;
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
        let memory = signals::detached(py, move || format::load(&path))?.py()?;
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
        let memory = signals::detached(py, move || {
            let refs: Vec<&Memory> = parts.iter().map(|m| &**m).collect();
            Memory::concat(&refs)
        })?
        .py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// The memory of the exemplars `indices`, in that order.
    fn select(&self, py: Python<'_>, indices: &Bound<'_, PyAny>) -> PyResult<Self> {
        let idx = crate::convert::read_indices(indices, "indices", self.inner.len())?;
        let inner = self.inner.clone();
        let memory = signals::detached(py, move || inner.select(&idx))?.py()?;
        Ok(PyMemory {
            inner: Arc::new(memory),
        })
    }

    /// The `k` nearest exemplars of one state (n) or of each row of X (B, n): indices and
    /// weighted Euclidean distances, shaped (k,) or (B, k), nearest first, ties to the
    /// lower index.
    #[pyo3(signature = (X, k = crate::convert::Int(1)), text_signature = "(self, /, X, k=1)")]
    #[allow(non_snake_case)]
    fn nearest<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
        k: crate::convert::Int,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let k = usize::try_from(k.0).map_err(|_| invalid(format!("k = {} must be >= 1", k.0)))?;
        let xs_n = self.inner.state_dim();
        let (xs, rows, one) = read_states(X, xs_n)?;
        let (mut ix, mut dx) = (vec![0u32; rows * k], vec![0.0; rows * k]);
        let tree = self.inner.tree();
        signals::chunked(py, rows, |r| {
            let (at, to) = (r.start * k, r.end * k);
            let queries = &xs[r.start * xs_n..r.end * xs_n];
            tree.knn_batch(queries, k, &mut ix[at..to], &mut dx[at..to])
        })?;
        let ix: Vec<i64> = ix.into_iter().map(i64::from).collect();
        let shape = if one { vec![k] } else { vec![rows, k] };
        let ix = PyArray1::from_vec(py, ix).reshape(shape.clone())?;
        let dx = PyArray1::from_vec(py, dx).reshape(shape)?;
        Ok((ix.into_any(), dx.into_any()))
    }

    /// A controller over this memory (see `Controller`).
    #[pyo3(signature = (variant = None, k = None, *, kernel = None, bandwidth = None, single_use = None, selection = None))]
    fn controller(
        slf: &Bound<'_, Self>,
        variant: Option<&str>,
        k: Option<crate::convert::Int>,
        kernel: Option<&str>,
        bandwidth: Option<crate::convert::Real>,
        single_use: Option<bool>,
        selection: Option<&str>,
    ) -> PyResult<PyController> {
        let settings = crate::controller::Settings {
            variant,
            k: k.map(|k| k.0),
            kernel,
            bandwidth: bandwidth.map(|b| b.0),
            single_use,
            selection,
        };
        PyController::new(slf, settings, None)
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

    /// The states x_i, (N, n), read-only: a new copy at each access, since the memory keeps
    /// its states only in the k-d tree's leaf blocks.
    #[getter]
    fn states<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, Ix2>>> {
        let m = Arc::clone(&slf.get().inner);
        let shape = [m.len(), m.state_dim()];
        let states = signals::detached(slf.py(), move || m.states())?;
        let arr = PyArray::from_vec(slf.py(), states).reshape(shape)?;
        arr.getattr("flags")?.setattr("writeable", false)?;
        Ok(arr)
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

    /// The TI pass's control Hessians Q^TI_uu,i + mu I, (N, m, m), read-only, or None.
    #[getter]
    fn ti_quu<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyArray<f64, Ix3>>>> {
        let m = &slf.get().inner;
        let shape = Ix3(m.len(), m.control_dim(), m.control_dim());
        m.exemplars()
            .ti_quu
            .as_ref()
            .map(|q| view(slf, q, shape))
            .transpose()
    }

    /// The costs-to-go V_i, (N,), read-only, or None.
    #[getter]
    fn values<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyArray<f64, Ix1>>>> {
        let m = &slf.get().inner;
        let shape = Ix1(m.len());
        m.exemplars()
            .values
            .as_ref()
            .map(|v| view(slf, &v.values, shape))
            .transpose()
    }

    /// The value gradients V_x,i, (N, n), read-only, or None.
    #[getter]
    fn value_gradients<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Option<Bound<'py, PyArray<f64, Ix2>>>> {
        let m = &slf.get().inner;
        let shape = Ix2(m.len(), m.state_dim());
        m.exemplars()
            .values
            .as_ref()
            .map(|v| view(slf, &v.gradients, shape))
            .transpose()
    }

    /// The value Hessians V_xx,i, (N, n, n), read-only, or None.
    #[getter]
    fn value_hessians<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Option<Bound<'py, PyArray<f64, Ix3>>>> {
        let m = &slf.get().inner;
        let shape = Ix3(m.len(), m.state_dim(), m.state_dim());
        m.exemplars()
            .values
            .as_ref()
            .map(|v| view(slf, &v.hessians, shape))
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
