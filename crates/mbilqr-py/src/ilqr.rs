//! `mbilqr.AnalyticPendulum`, `mbilqr.ILQR`, `mbilqr.Solution`, `mbilqr.backward_pass` and
//! `mbilqr.box_qp`.

use mbilqr_core::Error;
use mbilqr_core::backward::{BackwardPass, Gains, PassInputs};
use mbilqr_core::boxqp::{BoxQp, BoxQpOptions};
use mbilqr_core::cost::{QuadraticCost, StageDerivatives};
use mbilqr_core::dynamics::{AffinePolicy, Dynamics};
use mbilqr_core::ilqr::{ForwardPass, Ilqr, IlqrOptions, Solution};
use mbilqr_core::pendulum::Pendulum;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert::{
    Array, NdArray, NdPair, matrix, matrix_to_numpy, read, read_vec_or, to_numpy,
};
use crate::error::{CoreResultExt, to_py};

/// Registers the classes and functions of this module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPendulum>()?;
    m.add_class::<PyIlqr>()?;
    m.add_class::<PySolution>()?;
    m.add_function(wrap_pyfunction!(backward_pass, m)?)?;
    m.add_function(wrap_pyfunction!(box_qp, m)?)?;
    Ok(())
}

/// The constructor arguments of `AnalyticPendulum`, for pickling.
type PendulumArgs = (f64, f64, f64, f64, f64, f64);

/// The paper's torque-limited pendulum (Table I), in the features [sin θ, cos θ, θ̇], with the
/// Euler / implicit-damping discretization of MuJoCo.
#[pyclass(name = "AnalyticPendulum", module = "mbilqr._core", frozen)]
#[derive(Clone, Copy)]
pub(crate) struct PyPendulum {
    inner: Pendulum,
    torque_limit: f64,
}

#[pymethods]
impl PyPendulum {
    #[new]
    #[pyo3(signature = (dt = 0.02, mass = 0.15, length = 0.61, damping = 0.05, gravity = 9.81, torque_limit = 0.4))]
    fn new(
        dt: f64,
        mass: f64,
        length: f64,
        damping: f64,
        gravity: f64,
        torque_limit: f64,
    ) -> PyResult<Self> {
        if !(torque_limit > 0.0) {
            return Err(to_py(Error::InvalidArgument(
                "torque_limit must be > 0 (use inf for none)".into(),
            )));
        }
        let inner = Pendulum::new(dt, mass, length, damping, gravity).py()?;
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
        to_numpy(py, vec![-self.torque_limit], &[1])
    }

    /// The upper control bound, shape (1,).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, vec![self.torque_limit], &[1])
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
        let x0 = read(x0, "x0", &[Some(3)])?.data;
        let u = read(u, "U", &[None, Some(1)])?;
        let h = u.shape[0];
        let mut xs = vec![0.0; 3 * (h + 1)];
        self.inner.clone().rollout(&x0, &u.data, &mut xs).py()?;
        to_numpy(py, xs, &[h + 1, 3])
    }

    /// A[k] = df/dx, B[k] = df/du at (X[k], U[k]); X (H+1, 3), U (H, 1) -> A (H, 3, 3), B (H, 3, 1).
    fn linearize<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<NdPair<'py>> {
        let u = read(u, "U", &[None, Some(1)])?;
        let h = u.shape[0];
        let x = read(x, "X", &[Some(h + 1), Some(3)])?;
        let (mut a, mut b) = (vec![0.0; 9 * h], vec![0.0; 3 * h]);
        self.inner
            .clone()
            .linearize(&x.data, &u.data, &mut a, &mut b)
            .py()?;
        Ok((to_numpy(py, a, &[h, 3, 3])?, to_numpy(py, b, &[h, 3, 1])?))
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

/// A Python object with batched `rollout(x0, U) -> X` and `linearize(X, U) -> (A, B)` (and
/// optionally `rollout_policy`), seen by the core as [`Dynamics`]. The first Python exception
/// it meets is kept, to be re-raised as the cause of the `DynamicsError`.
struct PyDynamics<'a, 'py> {
    obj: &'a Bound<'py, PyAny>,
    n: usize,
    m: usize,
    has_policy: bool,
    error: Option<PyErr>,
}

impl<'a, 'py> PyDynamics<'a, 'py> {
    fn new(obj: &'a Bound<'py, PyAny>, n: usize, m: usize) -> PyResult<Self> {
        for method in ["rollout", "linearize"] {
            if !obj.hasattr(method)? {
                return Err(to_py(Error::InvalidArgument(format!(
                    "dynamics must be an AnalyticPendulum or have a `{method}` method"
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

/// Control-limited iLQR over an `AnalyticPendulum` (run in Rust without the GIL) or a Python
/// object with batched `rollout` and `linearize`.
#[pyclass(name = "ILQR", module = "mbilqr._core", frozen)]
pub(crate) struct PyIlqr {
    problem: Ilqr,
    dynamics: Py<PyAny>,
    analytic: Option<Pendulum>,
}

impl PyIlqr {
    /// Runs `f` on the dynamics: the analytic pendulum directly, a Python object through
    /// [`PyDynamics`], re-raising its own exception as the cause of a `DynamicsError`.
    fn with_dynamics<'py, T: Send>(
        &self,
        py: Python<'py>,
        f: impl FnOnce(&mut dyn Dynamics) -> mbilqr_core::Result<T> + Send,
    ) -> PyResult<T> {
        if let Some(mut pendulum) = self.analytic {
            return py.detach(move || f(&mut pendulum)).py();
        }
        let obj = self.dynamics.bind(py);
        let (n, m) = (
            self.problem.cost().state_dim(),
            self.problem.cost().control_dim(),
        );
        let mut model = PyDynamics::new(obj, n, m)?;
        let result = f(&mut model);
        match (result, model.error.take()) {
            (Ok(v), _) => Ok(v),
            (Err(e), Some(cause)) => {
                let err = to_py(e);
                err.set_cause(py, Some(cause));
                Err(err)
            }
            (Err(e), None) => Err(to_py(e)),
        }
    }
}

/// Reads a control bound: the argument, else `dynamics.<name>`, else `default`.
fn bound(
    dynamics: &Bound<'_, PyAny>,
    arg: Option<&Bound<'_, PyAny>>,
    name: &str,
    m: usize,
    default: f64,
) -> PyResult<Vec<f64>> {
    match arg {
        Some(a) if !a.is_none() => read_vec_or(Some(a), name, m, default),
        _ if dynamics.hasattr(name)? => {
            read_vec_or(Some(&dynamics.getattr(name)?), name, m, default)
        }
        _ => Ok(vec![default; m]),
    }
}

#[pymethods]
impl PyIlqr {
    #[new]
    #[pyo3(signature = (dynamics, Q, R, Qf, goal, *, lower = None, upper = None, u_goal = None, max_iter = 100, tol = 1e-9, grad_tol = 1e-6, mu_init = 1.0, mu_min = 1e-6, mu_max = 1e10, mu_factor = 1.6, alphas = None, forward = "auto"))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        dynamics: &Bound<'_, PyAny>,
        Q: &Bound<'_, PyAny>,
        R: &Bound<'_, PyAny>,
        Qf: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        lower: Option<&Bound<'_, PyAny>>,
        upper: Option<&Bound<'_, PyAny>>,
        u_goal: Option<&Bound<'_, PyAny>>,
        max_iter: usize,
        tol: f64,
        grad_tol: f64,
        mu_init: f64,
        mu_min: f64,
        mu_max: f64,
        mu_factor: f64,
        alphas: Option<Vec<f64>>,
        forward: &str,
    ) -> PyResult<Self> {
        let goal = read(goal, "goal", &[None])?.data;
        let n = goal.len();
        let r = matrix(R, "R", None, None)?;
        let m = r.nrows();
        let cost = QuadraticCost::new(
            matrix(Q, "Q", Some(n), Some(n))?,
            r,
            matrix(Qf, "Qf", Some(n), Some(n))?,
            goal,
            read_vec_or(u_goal, "u_goal", m, 0.0)?,
        )
        .py()?;
        let forward = match forward {
            "auto" => ForwardPass::Auto,
            "linear" => ForwardPass::LinearModel,
            other => {
                return Err(to_py(Error::InvalidArgument(format!(
                    "forward must be 'auto' or 'linear', not {other:?}"
                ))));
            }
        };
        let defaults = IlqrOptions::default();
        let options = IlqrOptions {
            max_iter,
            tol,
            grad_tol,
            mu_init,
            mu_min,
            mu_max,
            mu_factor,
            alphas: alphas.unwrap_or(defaults.alphas),
            forward,
        };
        let lower = bound(dynamics, lower, "lower", m, f64::NEG_INFINITY)?;
        let upper = bound(dynamics, upper, "upper", m, f64::INFINITY)?;
        let problem = Ilqr::new(cost, lower, upper, options).py()?;
        let analytic = dynamics.cast::<PyPendulum>().ok().map(|p| p.get().inner);
        if analytic.is_none() {
            PyDynamics::new(dynamics, n, m)?;
        } else if (n, m) != (3, 1) {
            return Err(to_py(Error::Shape(format!(
                "the pendulum has n = 3, m = 1, but the cost has n = {n}, m = {m}"
            ))));
        }
        Ok(Self {
            problem,
            dynamics: dynamics.clone().unbind(),
            analytic,
        })
    }

    /// Runs iLQR from x0 (n,) with initial controls U0 (H, m), clipped to the bounds. With
    /// `time_independent`, also returns the TI gains (terminal value V_H = P_G of the DARE at
    /// the goal).
    #[pyo3(signature = (x0, U0, *, time_independent = false))]
    #[allow(non_snake_case)]
    fn solve(
        &self,
        py: Python<'_>,
        x0: &Bound<'_, PyAny>,
        U0: &Bound<'_, PyAny>,
        time_independent: bool,
    ) -> PyResult<PySolution> {
        let (n, m) = (
            self.problem.cost().state_dim(),
            self.problem.cost().control_dim(),
        );
        let x0 = read(x0, "x0", &[Some(n)])?.data;
        let u0 = read(U0, "U0", &[None, Some(m)])?.data;
        let problem = &self.problem;
        let sol = self.with_dynamics(py, |d| problem.solve(d, &x0, &u0, time_independent))?;
        PySolution::from_core(py, sol)
    }

    /// The DARE solution P_G (n, n) of the dynamics linearized at the goal, with Q and R.
    fn goal_riccati<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        let problem = &self.problem;
        let p = self.with_dynamics(py, |d| problem.goal_riccati(d))?;
        matrix_to_numpy(py, &p)
    }

    /// The dynamics object.
    #[getter]
    fn dynamics(&self, py: Python<'_>) -> Py<PyAny> {
        self.dynamics.clone_ref(py)
    }

    /// n.
    #[getter]
    fn state_dim(&self) -> usize {
        self.problem.cost().state_dim()
    }

    /// m.
    #[getter]
    fn control_dim(&self) -> usize {
        self.problem.cost().control_dim()
    }

    /// The lower control bound (m,).
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, self.problem.lower().to_vec(), &[self.control_dim()])
    }

    /// The upper control bound (m,).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, self.problem.upper().to_vec(), &[self.control_dim()])
    }

    /// The goal state x_G (n,).
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        to_numpy(py, self.problem.cost().goal().to_vec(), &[self.state_dim()])
    }

    /// The running state weight Q (n, n).
    #[getter(Q)]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        matrix_to_numpy(py, self.problem.cost().q())
    }

    /// The control weight R (m, m).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        matrix_to_numpy(py, self.problem.cost().r())
    }

    /// The terminal weight Qf (n, n).
    #[getter(Qf)]
    fn qf<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        matrix_to_numpy(py, self.problem.cost().qf())
    }
}

/// An iLQR solution: X (H+1, n), U (H, m), K (H, m, n), K_ti (H, m, n) or None, and its
/// statistics. Picklable.
///
/// K is the final backward pass's box-QP gain (rows of clamped controls zero). K_ti and k_ti
/// (H, m) are the unclamped law `-(Q_uu)^-1 [Q_ux, Q_u]` of one more pass with V_H = P_G.
#[pyclass(name = "Solution", module = "mbilqr._core", frozen)]
pub(crate) struct PySolution {
    #[pyo3(get, name = "X")]
    x: Py<PyArrayDyn<f64>>,
    #[pyo3(get, name = "U")]
    u: Py<PyArrayDyn<f64>>,
    #[pyo3(get, name = "K")]
    k: Py<PyArrayDyn<f64>>,
    #[pyo3(get, name = "K_ti")]
    k_ti: Option<Py<PyArrayDyn<f64>>>,
    /// The unclamped feed-forward (H, m) of the TI backward pass, or None.
    #[pyo3(get, name = "k_ti")]
    kff_ti: Option<Py<PyArrayDyn<f64>>>,
    /// The final cost J.
    #[pyo3(get)]
    cost: f64,
    /// The cost after each accepted step, from the initial cost on (never increasing).
    #[pyo3(get)]
    cost_history: Vec<f64>,
    /// The iterations run.
    #[pyo3(get)]
    iterations: usize,
    /// Whether a convergence test passed before the iteration cap.
    #[pyo3(get)]
    converged: bool,
    /// ||x_H - x_G||.
    #[pyo3(get)]
    terminal_distance: f64,
}

impl PySolution {
    fn from_core(py: Python<'_>, s: Solution) -> PyResult<Self> {
        let (n, m, h) = (s.n, s.m, s.horizon());
        let k_ti = match s.ti_gains {
            Some(g) => Some(to_numpy(py, g, &[h, m, n])?.unbind()),
            None => None,
        };
        let kff_ti = match s.ti_feedforward {
            Some(k) => Some(to_numpy(py, k, &[h, m])?.unbind()),
            None => None,
        };
        Ok(Self {
            x: to_numpy(py, s.xs, &[h + 1, n])?.unbind(),
            u: to_numpy(py, s.us, &[h, m])?.unbind(),
            k: to_numpy(py, s.gains, &[h, m, n])?.unbind(),
            k_ti,
            kff_ti,
            cost: s.cost,
            cost_history: s.cost_history,
            iterations: s.iterations,
            converged: s.converged,
            terminal_distance: s.terminal_distance,
        })
    }
}

#[pymethods]
impl PySolution {
    #[new]
    #[pyo3(signature = (X, U, K, K_ti, cost, cost_history, iterations, converged, terminal_distance, k_ti = None))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        X: &Bound<'_, PyAny>,
        U: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        K_ti: Option<&Bound<'_, PyAny>>,
        cost: f64,
        cost_history: Vec<f64>,
        iterations: usize,
        converged: bool,
        terminal_distance: f64,
        k_ti: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let u = read(U, "U", &[None, None])?;
        let (h, m) = (u.shape[0], u.shape[1]);
        let x = read(X, "X", &[Some(h + 1), None])?;
        let n = x.shape[1];
        let gains = |obj: &Bound<'_, PyAny>, name: &str| -> PyResult<Py<PyArrayDyn<f64>>> {
            Ok(to_numpy(
                py,
                read(obj, name, &[Some(h), Some(m), Some(n)])?.data,
                &[h, m, n],
            )?
            .unbind())
        };
        let gains_ti = match K_ti {
            Some(obj) if !obj.is_none() => Some(gains(obj, "K_ti")?),
            _ => None,
        };
        let kff_ti = match k_ti {
            Some(obj) if !obj.is_none() => {
                Some(to_numpy(py, read(obj, "k_ti", &[Some(h), Some(m)])?.data, &[h, m])?.unbind())
            }
            _ => None,
        };
        Ok(Self {
            x: to_numpy(py, x.data, &[h + 1, n])?.unbind(),
            u: to_numpy(py, u.data, &[h, m])?.unbind(),
            k: gains(K, "K")?,
            k_ti: gains_ti,
            kff_ti,
            cost,
            cost_history,
            iterations,
            converged,
            terminal_distance,
        })
    }

    /// The horizon H.
    #[getter]
    fn horizon(&self, py: Python<'_>) -> usize {
        self.u.bind(py).shape()[0]
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let s = slf.get();
        let args = (
            s.x.clone_ref(py),
            s.u.clone_ref(py),
            s.k.clone_ref(py),
            s.k_ti.as_ref().map(|k| k.clone_ref(py)),
            s.cost,
            s.cost_history.clone(),
            s.iterations,
            s.converged,
            s.terminal_distance,
            s.kff_ti.as_ref().map(|k| k.clone_ref(py)),
        )
            .into_pyobject(py)?;
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "Solution(H={}, cost={:.6}, iterations={}, converged={}, terminal_distance={:.4})",
            self.horizon(py),
            self.cost,
            self.iterations,
            self.converged,
            self.terminal_distance
        )
    }
}

/// One control-limited backward pass over a whole trajectory (see `mbilqr_core::backward`).
///
/// Shapes: A (H, n, n), B (H, n, m), lx (H, n), lu (H, m), lxx (H, n, n), luu (H, m, m),
/// lux (H, m, n), Vx (n,), Vxx (n, n), U (H, m), lower/upper (m,). Returns (k (H, m),
/// K (H, m, n), dV (2,)), and with `unclamped=True` also each step's unconstrained minimizer
/// (k~ = -(Q_uu + mu I)^-1 Q_u (H, m), K~ = -(Q_uu + mu I)^-1 Q_ux (H, m, n)); raises
/// NotPositiveDefiniteError when Q_uu + mu I is not positive definite.
#[pyfunction]
#[pyo3(signature = (A, B, lx, lu, lxx, luu, lux, Vx, Vxx, U, lower, upper, *, mu = 0.0, unclamped = false))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn backward_pass<'py>(
    py: Python<'py>,
    A: &Bound<'py, PyAny>,
    B: &Bound<'py, PyAny>,
    lx: &Bound<'py, PyAny>,
    lu: &Bound<'py, PyAny>,
    lxx: &Bound<'py, PyAny>,
    luu: &Bound<'py, PyAny>,
    lux: &Bound<'py, PyAny>,
    Vx: &Bound<'py, PyAny>,
    Vxx: &Bound<'py, PyAny>,
    U: &Bound<'py, PyAny>,
    lower: &Bound<'py, PyAny>,
    upper: &Bound<'py, PyAny>,
    mu: f64,
    unclamped: bool,
) -> PyResult<Bound<'py, PyTuple>> {
    let b = read(B, "B", &[None, None, None])?;
    let (h, n, m) = (b.shape[0], b.shape[1], b.shape[2]);
    let (sh, sn, sm) = (Some(h), Some(n), Some(m));
    let derivs = StageDerivatives {
        lx: read(lx, "lx", &[sh, sn])?.data,
        lu: read(lu, "lu", &[sh, sm])?.data,
        lxx: read(lxx, "lxx", &[sh, sn, sn])?.data,
        luu: read(luu, "luu", &[sh, sm, sm])?.data,
        lux: read(lux, "lux", &[sh, sm, sn])?.data,
    };
    let a = read(A, "A", &[sh, sn, sn])?.data;
    let vx = read(Vx, "Vx", &[sn])?.data;
    let vxx = read(Vxx, "Vxx", &[sn, sn])?.data;
    let us = read(U, "U", &[sh, sm])?.data;
    let lower = read(lower, "lower", &[sm])?.data;
    let upper = read(upper, "upper", &[sm])?.data;
    let all = [
        &a,
        &b.data,
        &derivs.lx,
        &derivs.lu,
        &derivs.lxx,
        &derivs.luu,
        &derivs.lux,
        &vx,
        &vxx,
        &us,
    ];
    for values in all {
        mbilqr_core::error::ensure_finite("backward_pass input", values).py()?;
    }
    if !(mu >= 0.0 && mu.is_finite()) || lower.iter().zip(&upper).any(|(l, u)| !(l <= u)) {
        return Err(to_py(Error::InvalidArgument(
            "need a finite mu >= 0 and lower <= upper".into(),
        )));
    }
    let mut gains = Gains::zeros(h, n, m);
    let inputs = PassInputs {
        a: &a,
        b: &b.data,
        derivs: &derivs,
        vx_final: &vx,
        vxx_final: &vxx,
        us: &us,
        lower: &lower,
        upper: &upper,
    };
    let mut pass = BackwardPass::new(n, m);
    let free = if unclamped {
        let mut free = Gains::zeros(h, n, m);
        pass.run_with_unclamped(&inputs, mu, &mut gains, &mut free)
            .py()?;
        Some(free)
    } else {
        pass.run(&inputs, mu, &mut gains).py()?;
        None
    };
    let mut all = vec![
        to_numpy(py, gains.kff, &[h, m])?,
        to_numpy(py, gains.gains, &[h, m, n])?,
        to_numpy(py, gains.dv.to_vec(), &[2])?,
    ];
    if let Some(free) = free {
        all.push(to_numpy(py, free.kff, &[h, m])?);
        all.push(to_numpy(py, free.gains, &[h, m, n])?);
    }
    PyTuple::new(py, all)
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
    let mut x = read_vec_or(x0, "x0", m, 0.0)?;
    for (name, values) in [("H", &h), ("g", &g), ("x0", &x)] {
        mbilqr_core::error::ensure_finite(name, values).py()?;
    }
    if lower.iter().zip(&upper).any(|(l, u)| !(l <= u)) {
        return Err(to_py(Error::InvalidArgument("need lower <= upper".into())));
    }
    let mut qp = BoxQp::new(m, BoxQpOptions::default());
    qp.solve(&h, &g, &lower, &upper, &mut x).py()?;
    let free = qp.free().to_vec();
    Ok((to_numpy(py, x, &[m])?, free))
}
