//! Conversions between NumPy arrays and the core's flat, row-major `f64` slices.

use mbilqr_core::Error;
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayDyn, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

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

/// Reads `obj` as a float64 array of `expected.len()` dimensions; `Some(d)` fixes a dimension.
pub(crate) fn read(
    obj: &Bound<'_, PyAny>,
    name: &str,
    expected: &[Option<usize>],
) -> PyResult<Array> {
    let arr: PyArrayLikeDyn<'_, f64, AllowTypeChange> = obj
        .extract()
        .map_err(|_| to_py(Error::Shape(format!("{name} must be an array of floats"))))?;
    let shape = arr.shape().to_vec();
    let fits = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(s, e)| e.is_none_or(|e| e == *s));
    if !fits {
        let want: Vec<String> = expected
            .iter()
            .map(|e| e.map_or("*".to_owned(), |d| d.to_string()))
            .collect();
        return Err(to_py(Error::Shape(format!(
            "{name} has shape {shape:?}, expected ({})",
            want.join(", ")
        ))));
    }
    let data = match arr.as_slice() {
        Ok(slice) => slice.to_vec(),
        Err(_) => arr.as_array().iter().copied().collect(),
    };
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
