//! Conversions between Python objects and the core's flat, row-major `f64` slices, and the
//! scalar arguments of the binding.
//!
//! Every array argument goes through [`read`]: whatever layout NumPy gives it (C or Fortran
//! order, a transposed or strided view, negative strides, a non-native byte order, read-only,
//! an integer or float32 dtype), the core receives the values in C (row-major) order, as
//! `numpy.ascontiguousarray(obj, dtype=float64)` lays them out. A C-contiguous, aligned,
//! native float64 array is read in place; anything else is copied by NumPy first. Complex,
//! boolean, object, string and other non-real arrays are refused with the expected type named.

use mbilqr_core::Error;
use numpy::ndarray::{ArrayD, Dimension, IxDyn};
use numpy::{
    IntoPyArray, PyArray, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyString};

use crate::error::to_py;

/// A NumPy float64 array of any dimension.
pub(crate) type NdArray<'py> = Bound<'py, PyArrayDyn<f64>>;

/// A pair of NumPy arrays.
pub(crate) type NdPair<'py> = (NdArray<'py>, NdArray<'py>);

/// A float64 array copied out of any array-like in C (row-major) order, with its shape.
pub(crate) struct Array {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub data: Vec<f64>,
}

/// `numpy.asarray`, `numpy.require`, `numpy.float64`, `numbers.Real` and
/// `numbers.Integral`, looked up once.
struct Lookups {
    asarray: Py<PyAny>,
    require: Py<PyAny>,
    float64: Py<PyAny>,
    real: Py<PyAny>,
    integral: Py<PyAny>,
}

/// The [`Lookups`], resolved on first use.
static LOOKUPS: PyOnceLock<Lookups> = PyOnceLock::new();

/// The [`Lookups`] of this interpreter.
fn lookups(py: Python<'_>) -> PyResult<&Lookups> {
    LOOKUPS.get_or_try_init(py, || {
        let (np, numbers) = (py.import("numpy")?, py.import("numbers")?);
        Ok(Lookups {
            asarray: np.getattr("asarray")?.unbind(),
            require: np.getattr("require")?.unbind(),
            float64: np.getattr("float64")?.unbind(),
            real: numbers.getattr("Real")?.unbind(),
            integral: numbers.getattr("Integral")?.unbind(),
        })
    })
}

/// A [`Error::Shape`] as a `PyErr`.
fn shape_error(why: String) -> PyErr {
    to_py(Error::Shape(why))
}

/// An [`Error::InvalidArgument`] as a `PyErr`.
fn invalid(why: String) -> PyErr {
    to_py(Error::InvalidArgument(why))
}

/// `obj` as a NumPy array (`numpy.asarray(obj)`, no copy for an array); a ragged or
/// otherwise unconvertible object is a [`Error::Shape`] naming `expected`.
fn as_numpy<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    let py = obj.py();
    let fail = |why: String| shape_error(format!("{name} must be {expected}: {why}"));
    let arr = lookups(py)?
        .asarray
        .bind(py)
        .call1((obj,))
        .map_err(|e| fail(e.to_string()))?;
    arr.cast_into::<PyUntypedArray>()
        .map_err(|e| fail(e.to_string()))
}

/// The dtype of `arr` as text (`float64`, `complex128`, `<U3`, ...).
fn dtype_name(arr: &Bound<'_, PyUntypedArray>) -> String {
    arr.dtype().to_string()
}

/// True when the float64 array `arr` is C-contiguous, aligned and in native byte order, so
/// that its memory holds its values in C order ([`read`] and `Controller.__call__` read it in
/// place).
#[inline]
pub(crate) fn is_canonical<D: Dimension>(arr: &Bound<'_, PyArray<f64, D>>) -> bool {
    arr.is_c_contiguous()
        && arr.dtype().is_native_byteorder() != Some(false)
        && (arr.data() as usize).is_multiple_of(align_of::<f64>())
}

/// `obj` as a C-contiguous, aligned, native float64 array: `obj` itself when it already is
/// one, otherwise `numpy.require(obj, float64, "CA")` (a C-contiguous, aligned copy) of a
/// real (integer or floating) array; complex and boolean arrays are an [`Error::InvalidArgument`], any other
/// dtype an [`Error::Shape`], each naming the dtype.
pub(crate) fn canonical<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(arr) = obj.cast::<PyArrayDyn<f64>>()
        && is_canonical(arr)
    {
        return Ok(arr.clone());
    }
    let expected = "an array of real numbers (float64)";
    let arr = as_numpy(obj, name, expected)?;
    match arr.dtype().kind() {
        b'f' | b'i' | b'u' => {}
        b'c' | b'b' => {
            return Err(invalid(format!(
                "{name} must be {expected}, got dtype {} (convert it explicitly)",
                dtype_name(&arr)
            )));
        }
        _ => {
            return Err(shape_error(format!(
                "{name} must be {expected}, got dtype {}",
                dtype_name(&arr)
            )));
        }
    }
    let py = obj.py();
    let l = lookups(py)?;
    let copy = l.require.bind(py).call1((arr, l.float64.bind(py), "CA"))?;
    Ok(copy.cast_into::<PyArrayDyn<f64>>()?)
}

/// Checks `shape` against `expected` (`Some(d)` fixes a dimension, `None` takes any).
fn check_shape(name: &str, shape: &[usize], expected: &[Option<usize>]) -> PyResult<()> {
    let fits = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(s, e)| e.is_none_or(|e| e == *s));
    if fits {
        return Ok(());
    }
    let want: Vec<String> = expected
        .iter()
        .map(|e| e.map_or("*".to_owned(), |d| d.to_string()))
        .collect();
    Err(shape_error(format!(
        "{name} has shape {shape:?}, expected ({})",
        want.join(", ")
    )))
}

/// Reads `obj` as a float64 array of `expected.len()` dimensions in C order (see the module
/// docs); `Some(d)` fixes a dimension. The values are copied by
/// [`mbilqr_core::huge_copy_of`] (in parallel, onto huge pages, for large arrays).
pub(crate) fn read(
    obj: &Bound<'_, PyAny>,
    name: &str,
    expected: &[Option<usize>],
) -> PyResult<Array> {
    let arr = canonical(obj, name)?;
    let shape = arr.shape().to_vec();
    check_shape(name, &shape, expected)?;
    let view = arr
        .try_readonly()
        .map_err(|e| invalid(format!("{name} cannot be read: {e}")))?;
    let data = mbilqr_core::huge_copy_of(
        view.as_slice()
            .map_err(|e| shape_error(format!("{name}: {e}")))?,
    );
    Ok(Array { shape, data })
}

/// Reads `obj` as [`read`] does, unless it is absent or `None`.
pub(crate) fn read_opt(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    expected: &[Option<usize>],
) -> PyResult<Option<Vec<f64>>> {
    match obj.filter(|o| !o.is_none()) {
        Some(o) => Ok(Some(read(o, name, expected)?.data)),
        None => Ok(None),
    }
}

/// Reads `obj` as indices into `len` items: a 1-D boolean mask of length `len` selects the
/// positions where it is True; a 1-D integer array gives the indices themselves, each in
/// `0..len`. An empty sequence selects nothing.
///
/// Errors: a mask of another length or an array that is not 1-D ([`Error::Shape`]), a float
/// or other non-integer dtype, or an index `< 0` or `>= len` ([`Error::InvalidArgument`]).
pub(crate) fn read_indices(obj: &Bound<'_, PyAny>, name: &str, len: usize) -> PyResult<Vec<usize>> {
    let arr = one_d(obj, name, "a 1-D array of integers or a boolean mask")?;
    if arr.dtype().kind() == b'b' {
        return mask_positions(&arr, name, len);
    }
    integers(&arr, name)?
        .into_iter()
        .map(|i| {
            usize::try_from(i)
                .ok()
                .filter(|&i| i < len)
                .ok_or_else(|| invalid(format!("{name}: index {i} is out of range 0..{len}")))
        })
        .collect()
}

/// Reads `obj` as a 1-D array of integers of any integer dtype (an empty sequence is none).
///
/// Errors: not 1-D ([`Error::Shape`]); a float, boolean or other dtype
/// ([`Error::InvalidArgument`]).
pub(crate) fn read_integers(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<i128>> {
    integers(&one_d(obj, name, "a 1-D array of integers")?, name)
}

/// `obj` as a 1-D NumPy array (ShapeError otherwise).
fn one_d<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    let arr = as_numpy(obj, name, expected)?;
    if arr.ndim() != 1 {
        return Err(shape_error(format!(
            "{name} must be 1-D, got shape {:?}",
            arr.shape()
        )));
    }
    Ok(arr)
}

/// The values of the 1-D array `arr` when its dtype is an integer one (or it is empty).
fn integers(arr: &Bound<'_, PyUntypedArray>, name: &str) -> PyResult<Vec<i128>> {
    match arr.dtype().kind() {
        b'i' | b'u' => arr.call_method0("tolist")?.extract(),
        _ if arr.len() == 0 => Ok(Vec::new()),
        _ => Err(invalid(format!(
            "{name} must be integers, got dtype {}",
            dtype_name(arr)
        ))),
    }
}

/// The positions where the boolean mask `arr` (1-D) is True; its length must be `len`.
fn mask_positions(arr: &Bound<'_, PyUntypedArray>, name: &str, len: usize) -> PyResult<Vec<usize>> {
    if arr.len() != len {
        return Err(shape_error(format!(
            "the boolean mask {name} has {} values, expected {len}",
            arr.len()
        )));
    }
    let mask: Vec<bool> = arr.call_method0("tolist")?.extract()?;
    Ok(mask
        .iter()
        .enumerate()
        .filter_map(|(i, &m)| m.then_some(i))
        .collect())
}

/// Moves `data` into a new NumPy array of `shape` without copying.
pub(crate) fn to_numpy<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let arr = ArrayD::from_shape_vec(IxDyn(shape), data).map_err(|e| {
        to_py(Error::Shape(format!(
            "internal array of shape {shape:?}: {e}"
        )))
    })?;
    Ok(arr.into_pyarray(py))
}

/// The name of the type of `obj`, for error messages.
pub(crate) fn type_name(obj: &Borrowed<'_, '_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".into(), |n| n.to_string())
}

/// A `TypeError` unless `obj` is an instance of the ABC `abc` (`numbers.Real` or
/// `numbers.Integral`) other than a bool: NumPy's integer and floating scalars are, bools
/// (Python's or NumPy's), complex numbers, strings and arrays are not.
fn ensure_number(obj: &Borrowed<'_, '_, PyAny>, abc: &Py<PyAny>, what: &str) -> PyResult<()> {
    let ok = !obj.is_instance_of::<PyBool>()
        && !obj.is_instance_of::<PyString>()
        && obj.is_instance(abc.bind(obj.py()))?;
    if ok {
        Ok(())
    } else {
        Err(PyTypeError::new_err(format!(
            "must be {what}, got {}",
            type_name(obj)
        )))
    }
}

/// A real-number argument `x`: a Python `int` or `float`, or a NumPy integer or floating
/// scalar, as `f64` (not a bool, complex number, string or array).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Real(pub f64);

impl<'a, 'py> FromPyObject<'a, 'py> for Real {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        ensure_number(&obj, &lookups(obj.py())?.real, "a real number")?;
        Ok(Real(obj.extract::<f64>()?))
    }
}

/// An integer argument `n`: a Python `int` or a NumPy integer scalar (not a bool, a float or
/// a string).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Int(pub i64);

impl<'a, 'py> FromPyObject<'a, 'py> for Int {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        ensure_number(&obj, &lookups(obj.py())?.integral, "an integer")?;
        Ok(Int(obj.extract::<i64>()?))
    }
}

impl Int {
    /// The value as a count `>= min` ([`Error::InvalidArgument`] naming `name` otherwise).
    pub(crate) fn at_least(self, name: &str, min: usize) -> PyResult<usize> {
        usize::try_from(self.0)
            .ok()
            .filter(|&v| v >= min)
            .ok_or_else(|| invalid(format!("{name} = {} must be >= {min}", self.0)))
    }
}
