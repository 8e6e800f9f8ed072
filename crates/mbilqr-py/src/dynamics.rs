//! `mbilqr._core.AnalyticPendulum`, `AnalyticDoublePendulum` and the adapter that shows a Python dynamics object
//! (batched `rollout`, `linearize`, optionally `rollout_policy`) to the core as [`Dynamics`].

use mbilqr_core::Error;
use mbilqr_core::double_pendulum::{
    DelayPredictor, DoublePendulum, DoublePendulumParameters, advance_batch, step_batch,
};
use mbilqr_core::dynamics::{AffinePolicy, Dynamics};
use mbilqr_core::pendulum::{Pendulum, TORQUE_LIMIT, torque_bounds};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert::{Array, Int, NdArray, NdPair, Real, read, to_numpy};
use crate::error::{CoreResultExt, to_py};

/// The constructor arguments of `AnalyticPendulum`, for pickling.
type PendulumArgs = (f64, f64, f64, f64, f64, f64);

/// The paper's torque-limited pendulum (Table I), in the features [sin θ, cos θ, θ̇], with the
/// Euler / implicit-damping discretization of MuJoCo.
#[pyclass(name = "AnalyticPendulum", module = "mbilqr._core", frozen)]
#[derive(Clone, Copy)]
pub(crate) struct PyPendulum {
    pub(crate) inner: Pendulum,
    torque_limit: f64,
}

#[pymethods]
impl PyPendulum {
    #[new]
    #[pyo3(signature = (dt = None, mass = None, length = None, damping = None, gravity = None, torque_limit = None))]
    fn new(
        dt: Option<Real>,
        mass: Option<Real>,
        length: Option<Real>,
        damping: Option<Real>,
        gravity: Option<Real>,
        torque_limit: Option<Real>,
    ) -> PyResult<Self> {
        let d = Pendulum::default();
        let real = |v: Option<Real>, default: f64| v.map_or(default, |r| r.0);
        let inner = Pendulum::new(
            real(dt, d.dt),
            real(mass, d.mass),
            real(length, d.length),
            real(damping, d.damping),
            real(gravity, d.gravity),
        )
        .py()?;
        let torque_limit = real(torque_limit, TORQUE_LIMIT);
        torque_bounds(torque_limit).py()?;
        Ok(Self {
            inner,
            torque_limit,
        })
    }

    /// The time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt
    }

    /// The bob mass (kg).
    #[getter]
    fn mass(&self) -> f64 {
        self.inner.mass
    }

    /// The rod length (m).
    #[getter]
    fn length(&self) -> f64 {
        self.inner.length
    }

    /// The joint damping (N m s / rad).
    #[getter]
    fn damping(&self) -> f64 {
        self.inner.damping
    }

    /// Gravity (m / s²).
    #[getter]
    fn gravity(&self) -> f64 {
        self.inner.gravity
    }

    /// The torque bound |τ| <= torque_limit (N m).
    #[getter]
    fn torque_limit(&self) -> f64 {
        self.torque_limit
    }

    /// The lower control bound, shape (1,).
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, torque_bounds(self.torque_limit).py()?.0, &[1])
    }

    /// The upper control bound, shape (1,).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, torque_bounds(self.torque_limit).py()?.1, &[1])
    }

    /// n = 3.
    #[getter]
    fn state_dim(&self) -> usize {
        3
    }

    /// m = 1.
    #[getter]
    fn control_dim(&self) -> usize {
        1
    }

    /// X[0] = x0, X[k+1] = f(X[k], U[k]); x0 (3,), U (H, 1) -> X (H+1, 3).
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<NdArray<'py>> {
        rollout_of(self.inner, py, x0, u)
    }

    /// A[k] = df/dx, B[k] = df/du at (X[k], U[k]); X (H+1, 3), U (H, 1) -> A (H, 3, 3), B (H, 3, 1).
    fn linearize<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<NdPair<'py>> {
        linearize_of(self.inner, py, x, u)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, PendulumArgs)> {
        let p = slf.get();
        let i = p.inner;
        Ok((
            slf.get_type().into_any(),
            (i.dt, i.mass, i.length, i.damping, i.gravity, p.torque_limit),
        ))
    }

    fn __repr__(&self) -> String {
        let i = self.inner;
        format!(
            "AnalyticPendulum(dt={}, mass={}, length={}, damping={}, gravity={}, torque_limit={})",
            i.dt, i.mass, i.length, i.damping, i.gravity, self.torque_limit
        )
    }
}

/// `rollout(x0, U) -> X` of an analytic model of n states and one control: x0 (n,),
/// U (H, 1) -> X (H+1, n).
fn rollout_of<'py>(
    mut model: impl Dynamics,
    py: Python<'py>,
    x0: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
) -> PyResult<NdArray<'py>> {
    let n = model.state_dim();
    let x0 = read(x0, "x0", &[Some(n)])?.data;
    let u = read(u, "U", &[None, Some(1)])?;
    let h = u.shape[0];
    let mut xs = vec![0.0; n * (h + 1)];
    model.rollout(&x0, &u.data, &mut xs).py()?;
    to_numpy(py, xs, &[h + 1, n])
}

/// `linearize(X, U) -> (A, B)` of an analytic model of n states and one control:
/// X (H+1, n), U (H, 1) -> A (H, n, n), B (H, n, 1).
fn linearize_of<'py>(
    mut model: impl Dynamics,
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
) -> PyResult<NdPair<'py>> {
    let n = model.state_dim();
    let u = read(u, "U", &[None, Some(1)])?;
    let h = u.shape[0];
    let x = read(x, "X", &[Some(h + 1), Some(n)])?;
    let (mut a, mut b) = (vec![0.0; n * n * h], vec![0.0; n * h]);
    model.linearize(&x.data, &u.data, &mut a, &mut b).py()?;
    Ok((to_numpy(py, a, &[h, n, n])?, to_numpy(py, b, &[h, n, 1])?))
}

/// The constructor arguments of `AnalyticDoublePendulum` after `driven` and `dt`, in order:
/// m1, m2, l1, r1, r2, I1, I2, g, b1, b2, cf1, cf2, Ir, gr.
type DoublePendulumArgs = (usize, f64, [f64; 14]);

/// The RealAIGym double pendulum in the features [sin q1, cos q1, sin q2, cos q2, q̇1, q̇2],
/// one torque on joint `driven`, stepped by RK4 of `dt` (the core's `DoublePendulum`).
#[pyclass(name = "AnalyticDoublePendulum", module = "mbilqr._core", frozen)]
#[derive(Clone, Copy)]
pub(crate) struct PyDoublePendulum {
    pub(crate) inner: DoublePendulum,
}

impl PyDoublePendulum {
    /// The constructor's arguments, for pickling.
    fn args(&self) -> DoublePendulumArgs {
        let p = self.inner.parameters();
        let values = [
            p.m1, p.m2, p.l1, p.r1, p.r2, p.i1, p.i2, p.g, p.b[0], p.b[1], p.cf[0], p.cf[1], p.ir,
            p.gr,
        ];
        (self.inner.driven(), self.inner.dt(), values)
    }
}

#[pymethods]
impl PyDoublePendulum {
    #[new]
    #[pyo3(signature = (driven, dt, m1, m2, l1, r1, r2, I1, I2, g, b1, b2, cf1, cf2, Ir, gr))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        driven: Int,
        dt: Real,
        m1: Real,
        m2: Real,
        l1: Real,
        r1: Real,
        r2: Real,
        I1: Real,
        I2: Real,
        g: Real,
        b1: Real,
        b2: Real,
        cf1: Real,
        cf2: Real,
        Ir: Real,
        gr: Real,
    ) -> PyResult<Self> {
        let parameters = DoublePendulumParameters {
            m1: m1.0,
            m2: m2.0,
            l1: l1.0,
            r1: r1.0,
            r2: r2.0,
            i1: I1.0,
            i2: I2.0,
            g: g.0,
            b: [b1.0, b2.0],
            cf: [cf1.0, cf2.0],
            ir: Ir.0,
            gr: gr.0,
        };
        let driven = driven.at_least("driven", 0)?;
        let inner = DoublePendulum::new(parameters, driven, dt.0).py()?;
        Ok(Self { inner })
    }

    /// The driven joint: 0 (the shoulder) or 1 (the elbow).
    #[getter]
    fn driven(&self) -> usize {
        self.inner.driven()
    }

    /// The time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }

    /// n = 6.
    #[getter]
    fn state_dim(&self) -> usize {
        6
    }

    /// m = 1.
    #[getter]
    fn control_dim(&self) -> usize {
        1
    }

    /// X[0] = x0, X[k+1] = f(X[k], U[k]); x0 (6,), U (H, 1) -> X (H+1, 6).
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<NdArray<'py>> {
        rollout_of(self.inner, py, x0, u)
    }

    /// A[k] = df/dx, B[k] = df/du at (X[k], U[k]); X (H+1, 6), U (H, 1) -> A (H, 6, 6), B (H, 6, 1).
    fn linearize<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<NdPair<'py>> {
        linearize_of(self.inner, py, x, u)
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let (driven, dt, values) = slf.get().args();
        let mut items = vec![
            driven.into_pyobject(py)?.into_any(),
            dt.into_pyobject(py)?.into_any(),
        ];
        for v in values {
            items.push(v.into_pyobject(py)?.into_any());
        }
        Ok((slf.get_type().into_any(), PyTuple::new(py, items)?))
    }

    fn __repr__(&self) -> String {
        let (driven, dt, v) = self.args();
        format!(
            "AnalyticDoublePendulum(driven={driven}, dt={dt}, m1={}, m2={}, l1={}, r1={}, \
             r2={}, I1={}, I2={}, g={}, b1={}, b2={}, cf1={}, cf2={}, Ir={}, gr={})",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11], v[12], v[13]
        )
    }
}

/// Many double pendulums stepped at once (the benchmark's lockstep runs, one model a run).
#[pyclass(name = "DoublePendulumBatch", module = "mbilqr._core", frozen)]
pub(crate) struct PyDoublePendulumBatch {
    models: Vec<DoublePendulum>,
}

#[pymethods]
impl PyDoublePendulumBatch {
    #[new]
    fn new(models: Vec<PyRef<'_, PyDoublePendulum>>) -> PyResult<Self> {
        if models.is_empty() {
            return Err(to_py(Error::InvalidArgument(
                "a batch needs at least one model".into(),
            )));
        }
        Ok(Self {
            models: models.iter().map(|m| m.inner).collect(),
        })
    }

    fn __len__(&self) -> usize {
        self.models.len()
    }

    /// One RK4 step of `dt` of every row, the generalized forces held: X (B, 4) rows
    /// [q1, q2, q̇1, q̇2], forces (B, 2) -> (B, 4).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
        dt: Real,
    ) -> PyResult<NdArray<'py>> {
        let b = self.models.len();
        let x = read(x, "X", &[Some(b), Some(4)])?.data;
        let forces = read(forces, "forces", &[Some(b), Some(2)])?.data;
        let mut out = vec![0.0; 4 * b];
        step_batch(&self.models, &x, &forces, dt.0, &mut out).py()?;
        to_numpy(py, out, &[b, 4])
    }

    /// Every row carried forward over P held generalized forces (P, B, 2), the p-th for
    /// `dts[p]` seconds: X (B, 4) -> (B, 4); P = 0 returns a copy of X.
    fn advance<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
        dts: &Bound<'py, PyAny>,
    ) -> PyResult<NdArray<'py>> {
        let b = self.models.len();
        let x = read(x, "X", &[Some(b), Some(4)])?.data;
        let dts = read(dts, "dts", &[None])?.data;
        let forces = read(forces, "forces", &[Some(dts.len()), Some(b), Some(2)])?.data;
        let mut out = vec![0.0; 4 * b];
        advance_batch(&self.models, &x, &forces, &dts, &mut out).py()?;
        to_numpy(py, out, &[b, 4])
    }

    /// q̈ (B, 2) of every row under the generalized forces (B, 2).
    fn acceleration<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
    ) -> PyResult<NdArray<'py>> {
        let b = self.models.len();
        let x = read(x, "X", &[Some(b), Some(4)])?.data;
        let forces = read(forces, "forces", &[Some(b), Some(2)])?.data;
        let (states, _) = x.as_chunks::<4>();
        let (rows, _) = forces.as_chunks::<2>();
        let out: Vec<f64> = self
            .models
            .iter()
            .zip(states.iter().zip(rows))
            .flat_map(|(m, (s, f))| m.acceleration(s, *f))
            .collect();
        to_numpy(py, out, &[b, 2])
    }
}

/// One run's delay prediction (the core's [`DelayPredictor`]): the measured state carried
/// forward over the generalized forces recorded after the last `calls` predictions.
#[pyclass(name = "DelayPredictor", module = "mbilqr._core")]
pub(crate) struct PyDelayPredictor {
    inner: DelayPredictor,
}

#[pymethods]
impl PyDelayPredictor {
    #[new]
    fn new(model: PyRef<'_, PyDoublePendulum>, calls: Int, max_gap: Real) -> PyResult<Self> {
        let calls = calls.at_least("calls", 0)?;
        Ok(Self {
            inner: DelayPredictor::new(model.inner, calls, max_gap.0).py()?,
        })
    }

    /// The prediction (q1, q2, q̇1, q̇2) for the state measured at time `t` (None: no clock).
    fn predict(&mut self, x: (f64, f64, f64, f64), t: Option<f64>) -> (f64, f64, f64, f64) {
        let s = self.inner.predict([x.0, x.1, x.2, x.3], t);
        (s[0], s[1], s[2], s[3])
    }

    /// The generalized forces applied from the call last predicted for.
    fn record(&mut self, f1: f64, f2: f64) {
        self.inner.record([f1, f2]);
    }

    /// Forgets the calls before.
    fn clear(&mut self) {
        self.inner.clear();
    }
}

/// A Python object with batched `rollout(x0, U) -> X` and `linearize(X, U) -> (A, B)` (and
/// optionally `rollout_policy`), seen by the core as [`Dynamics`]. The first Python exception
/// it meets is kept, to be re-raised as the cause of the `DynamicsError`.
pub(crate) struct PyDynamics<'a, 'py> {
    obj: &'a Bound<'py, PyAny>,
    n: usize,
    m: usize,
    has_policy: bool,
    pub(crate) error: Option<PyErr>,
}

impl<'a, 'py> PyDynamics<'a, 'py> {
    /// Wraps `obj` for `n` states and `m` controls, after checking that it has the methods.
    pub(crate) fn new(obj: &'a Bound<'py, PyAny>, n: usize, m: usize) -> PyResult<Self> {
        for method in ["rollout", "linearize"] {
            if !obj.hasattr(method)? {
                return Err(to_py(Error::InvalidArgument(format!(
                    "dynamics must be an analytic model or have a `{method}` method"
                ))));
            }
        }
        let has_policy = obj.hasattr("rollout_policy")?;
        Ok(Self {
            obj,
            n,
            m,
            has_policy,
            error: None,
        })
    }

    /// Runs `f`, stashing a Python error and reporting it to the core as [`Error::Dynamics`].
    fn guard<T>(
        &mut self,
        what: &str,
        f: impl FnOnce(&Self) -> PyResult<T>,
    ) -> mbilqr_core::Result<T> {
        f(self).map_err(|e| {
            let msg = format!("{what}: {e}");
            self.error.get_or_insert(e);
            Error::Dynamics(msg)
        })
    }

    /// Copies an array returned by Python into `dst` after checking its shape.
    fn copy_out(
        result: &Bound<'py, PyAny>,
        name: &str,
        shape: &[usize],
        dst: &mut [f64],
    ) -> PyResult<()> {
        let want: Vec<Option<usize>> = shape.iter().map(|&d| Some(d)).collect();
        let Array { data, .. } = read(result, name, &want)?;
        dst.copy_from_slice(&data);
        Ok(())
    }
}

impl Dynamics for PyDynamics<'_, '_> {
    fn state_dim(&self) -> usize {
        self.n
    }

    fn control_dim(&self) -> usize {
        self.m
    }

    fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> mbilqr_core::Result<()> {
        let (n, m, h) = (self.n, self.m, us.len() / self.m);
        self.guard("rollout", |s| {
            let py = s.obj.py();
            let out = s.obj.call_method1(
                "rollout",
                (
                    to_numpy(py, x0.to_vec(), &[n])?,
                    to_numpy(py, us.to_vec(), &[h, m])?,
                ),
            )?;
            Self::copy_out(&out, "rollout(x0, U)", &[h + 1, n], xs)
        })
    }

    fn linearize(
        &mut self,
        xs: &[f64],
        us: &[f64],
        a: &mut [f64],
        b: &mut [f64],
    ) -> mbilqr_core::Result<()> {
        let (n, m, h) = (self.n, self.m, us.len() / self.m);
        self.guard("linearize", |s| {
            let py = s.obj.py();
            let out = s.obj.call_method1(
                "linearize",
                (
                    to_numpy(py, xs.to_vec(), &[h + 1, n])?,
                    to_numpy(py, us.to_vec(), &[h, m])?,
                ),
            )?;
            let pair = out
                .cast::<PyTuple>()
                .map_err(|_| to_py(Error::Shape("linearize must return a tuple (A, B)".into())))?;
            if pair.len() != 2 {
                return Err(to_py(Error::Shape(
                    "linearize must return a tuple (A, B)".into(),
                )));
            }
            Self::copy_out(&pair.get_item(0)?, "A", &[h, n, n], a)?;
            Self::copy_out(&pair.get_item(1)?, "B", &[h, n, m], b)
        })
    }

    fn rollout_policy(
        &mut self,
        x0: &[f64],
        p: &AffinePolicy<'_>,
        xs: &mut [f64],
        us: &mut [f64],
    ) -> Option<mbilqr_core::Result<()>> {
        if !self.has_policy {
            return None;
        }
        let (n, m, h) = (self.n, self.m, p.horizon());
        Some(self.guard("rollout_policy", |s| {
            let py = s.obj.py();
            let args = (
                to_numpy(py, x0.to_vec(), &[n])?,
                to_numpy(py, p.xs.to_vec(), &[h + 1, n])?,
                to_numpy(py, p.us.to_vec(), &[h, m])?,
                to_numpy(py, p.kff.to_vec(), &[h, m])?,
                to_numpy(py, p.gains.to_vec(), &[h, m, n])?,
                p.alpha,
                to_numpy(py, p.lower.to_vec(), &[m])?,
                to_numpy(py, p.upper.to_vec(), &[m])?,
            );
            let out = s.obj.call_method1("rollout_policy", args)?;
            let pair = out
                .cast::<PyTuple>()
                .map_err(|_| to_py(Error::Shape("rollout_policy must return (X, U)".into())))?;
            Self::copy_out(&pair.get_item(0)?, "X", &[h + 1, n], xs)?;
            Self::copy_out(&pair.get_item(1)?, "U", &[h, m], us)
        }))
    }
}
