//! `mbilqr._core.ILQR`, `Solution` and `backward_pass`: control-limited iLQR over an
//! `AnalyticPendulum` or `AnalyticDoublePendulum` (run without the GIL) or a Python dynamics
//! object.

use mbilqr_core::backward::{BackwardPass, PassInputs, PassOptions};
use mbilqr_core::cost::{QuadraticCost, StageDerivatives, TerminalValue};
use mbilqr_core::double_pendulum::DoublePendulum;
use mbilqr_core::dynamics::Dynamics;
use mbilqr_core::ilqr::{Ilqr, IlqrOptions, Solution, SolveOptions};
use mbilqr_core::pendulum::Pendulum;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert::{Int, NdArray, Real, read, read_opt, to_numpy};
use crate::dynamics::{PyDoublePendulum, PyDynamics, PyPendulum};
use crate::error::{CoreResultExt, to_py};

/// Registers the classes and functions of this module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyIlqr>()?;
    m.add_class::<PySolution>()?;
    m.add_function(wrap_pyfunction!(backward_pass, m)?)?;
    Ok(())
}

/// Control-limited iLQR over an analytic model (run in Rust without the GIL) or a Python
/// object with batched `rollout` and `linearize`.
#[pyclass(name = "ILQR", module = "mbilqr._core", frozen)]
pub(crate) struct PyIlqr {
    problem: Ilqr,
    dynamics: Py<PyAny>,
    analytic: Option<Analytic>,
}

/// The core's analytic models, which iLQR runs without the GIL.
#[derive(Clone, Copy)]
enum Analytic {
    Pendulum(Pendulum),
    DoublePendulum(DoublePendulum),
}

impl Analytic {
    /// The analytic model behind `dynamics`, if it is one.
    fn of(dynamics: &Bound<'_, PyAny>) -> Option<Self> {
        if let Ok(p) = dynamics.cast::<PyPendulum>() {
            return Some(Self::Pendulum(p.get().inner));
        }
        dynamics
            .cast::<PyDoublePendulum>()
            .ok()
            .map(|p| Self::DoublePendulum(p.get().inner))
    }

    /// The model as the core's [`Dynamics`].
    fn dynamics(&mut self) -> &mut dyn Dynamics {
        match self {
            Self::Pendulum(p) => p,
            Self::DoublePendulum(p) => p,
        }
    }
}

impl PyIlqr {
    /// Runs `f` on the dynamics: an analytic model directly, a Python object through
    /// [`PyDynamics`], re-raising its own exception as the cause of a `DynamicsError`.
    fn with_dynamics<'py, T: Send>(
        &self,
        py: Python<'py>,
        f: impl FnOnce(&mut dyn Dynamics) -> mbilqr_core::Result<T> + Send,
    ) -> PyResult<T> {
        if let Some(mut model) = self.analytic {
            return py.detach(move || f(model.dynamics())).py();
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

/// Reads a control bound (m values): the argument, else `dynamics.<name>`, else `None` (the
/// core's default, unbounded).
fn bound(
    dynamics: &Bound<'_, PyAny>,
    arg: Option<&Bound<'_, PyAny>>,
    name: &str,
    m: usize,
) -> PyResult<Option<Vec<f64>>> {
    let shape = [Some(m)];
    if let Some(values) = read_opt(arg, name, &shape)? {
        return Ok(Some(values));
    }
    if dynamics.hasattr(name)? {
        return read_opt(Some(&dynamics.getattr(name)?), name, &shape);
    }
    Ok(None)
}

/// The `terminal=(v, g, H, c)` argument of `ILQR.solve`.
type Terminal<'py> = (
    Real,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
);

/// The core's `TerminalValue` of `(v, g, H, c)`: g and c read as (n,), H as (n, n); the core
/// checks the values.
fn terminal_value(terminal: &Terminal<'_>, n: usize) -> PyResult<TerminalValue> {
    let (v, g, h, c) = terminal;
    let g = read(g, "terminal g", &[Some(n)])?.data;
    let h = read(h, "terminal H", &[Some(n), Some(n)])?.data;
    let c = read(c, "terminal c", &[Some(n)])?.data;
    TerminalValue::new(v.0, g, &h, c).py()
}

#[pymethods]
impl PyIlqr {
    #[new]
    #[pyo3(signature = (dynamics, Q, R, Qf, goal, *, lower = None, upper = None, u_goal = None, max_iter = None, tol = None, grad_tol = None, mu_init = None, mu_min = None, mu_max = None, mu_factor = None, alphas = None, forward = None))]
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
        max_iter: Option<Int>,
        tol: Option<Real>,
        grad_tol: Option<Real>,
        mu_init: Option<Real>,
        mu_min: Option<Real>,
        mu_max: Option<Real>,
        mu_factor: Option<Real>,
        alphas: Option<&Bound<'_, PyAny>>,
        forward: Option<&str>,
    ) -> PyResult<Self> {
        let goal = read(goal, "goal", &[None])?.data;
        let n = goal.len();
        let m = read(R, "R", &[None, None])?.shape[0];
        let square = |obj: &Bound<'_, PyAny>, name: &str, k: usize| {
            Ok::<_, PyErr>(read(obj, name, &[Some(k), Some(k)])?.data)
        };
        let u_goal = read_opt(u_goal, "u_goal", &[Some(m)])?;
        let (q, r, qf) = (square(Q, "Q", n)?, square(R, "R", m)?, square(Qf, "Qf", n)?);
        let cost = QuadraticCost::new(&q, &r, &qf, goal, u_goal).py()?;
        let d = IlqrOptions::default();
        let real = |v: Option<Real>, default: f64| v.map_or(default, |r| r.0);
        let options = IlqrOptions {
            max_iter: max_iter
                .map(|v| v.at_least("max_iter", 0))
                .transpose()?
                .unwrap_or(d.max_iter),
            tol: real(tol, d.tol),
            grad_tol: real(grad_tol, d.grad_tol),
            mu_init: real(mu_init, d.mu_init),
            mu_min: real(mu_min, d.mu_min),
            mu_max: real(mu_max, d.mu_max),
            mu_factor: real(mu_factor, d.mu_factor),
            alphas: read_opt(alphas, "alphas", &[None])?.unwrap_or(d.alphas),
            forward: forward
                .map(str::parse)
                .transpose()
                .py()?
                .unwrap_or(d.forward),
        };
        let lower = bound(dynamics, lower, "lower", m)?;
        let upper = bound(dynamics, upper, "upper", m)?;
        let problem = Ilqr::new(cost, lower, upper, options).py()?;
        let mut analytic = Analytic::of(dynamics);
        match analytic.as_mut() {
            Some(model) => problem.check_dims(model.dynamics()).py()?,
            None => PyDynamics::new(dynamics, n, m).map(|_| (n, m))?,
        };
        Ok(Self {
            problem,
            dynamics: dynamics.clone().unbind(),
            analytic,
        })
    }

    /// Runs iLQR from x0 (n,) with initial controls U0 (H, m), clipped to the bounds. With
    /// `time_independent`, also returns the TI gains (terminal value V_H = P_G of the DARE at
    /// the goal). `final_gains=False` skips the last linearization and backward pass (K is
    /// then the last iteration's); `mu_init` overrides the solver's initial regularization for
    /// this solve (e.g. the previous solve's `Solution.mu`). `terminal=(v, g, H, c)` prices
    /// the final state by `V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c)` instead of the Qf
    /// term (g, c (n,), H (n, n) symmetric; the core's `TerminalValue`). None: the core's
    /// `SolveOptions::default()`.
    #[pyo3(signature = (x0, U0, *, time_independent = false, final_gains = None, mu_init = None, terminal = None))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn solve(
        &self,
        py: Python<'_>,
        x0: &Bound<'_, PyAny>,
        U0: &Bound<'_, PyAny>,
        time_independent: bool,
        final_gains: Option<bool>,
        mu_init: Option<Real>,
        terminal: Option<Terminal<'_>>,
    ) -> PyResult<PySolution> {
        let (n, m) = (
            self.problem.cost().state_dim(),
            self.problem.cost().control_dim(),
        );
        let x0 = read(x0, "x0", &[Some(n)])?.data;
        let u0 = read(U0, "U0", &[None, Some(m)])?.data;
        let terminal = terminal.map(|t| terminal_value(&t, n)).transpose()?;
        let problem = &self.problem;
        let options = SolveOptions {
            time_independent,
            final_gains: final_gains.unwrap_or(SolveOptions::default().final_gains),
            mu_init: mu_init.map(|m| m.0),
            terminal: terminal.as_ref(),
        };
        let sol = self.with_dynamics(py, |d| problem.solve_with(d, &x0, &u0, &options))?;
        PySolution::from_core(py, sol)
    }

    /// The DARE solution P_G (n, n) of the dynamics linearized at the goal, with Q and R.
    fn goal_riccati<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        let problem = &self.problem;
        let p = self.with_dynamics(py, |d| problem.goal_riccati(d))?;
        to_numpy(py, p, &[self.state_dim(), self.state_dim()])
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
        let k = self.state_dim();
        to_numpy(py, self.problem.cost().q().to_vec(), &[k, k])
    }

    /// The control weight R (m, m).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        let k = self.control_dim();
        to_numpy(py, self.problem.cost().r().to_vec(), &[k, k])
    }

    /// The terminal weight Qf (n, n).
    #[getter(Qf)]
    fn qf<'py>(&self, py: Python<'py>) -> PyResult<NdArray<'py>> {
        let k = self.state_dim();
        to_numpy(py, self.problem.cost().qf().to_vec(), &[k, k])
    }
}

/// An iLQR solution: X (H+1, n), U (H, m), K (H, m, n), K_ti (H, m, n) or None, and its
/// statistics. Picklable.
///
/// K is the final backward pass's box-QP gain (rows of clamped controls zero). K_ti and k_ti
/// (H, m) are the unclamped law `-(Q_uu)^-1 [Q_ux, Q_u]` of one more pass with V_H = P_G;
/// V_ti (H,), Vx_ti (H, n) and Vxx_ti (H, n, n) are that pass's value terms (see
/// `mbilqr_core::value`): V_i the cost from step i with x_H priced by P_G, and V_x, V_xx.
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
    /// The TI pass's costs-to-go V_i (H,), or None.
    #[pyo3(get, name = "V_ti")]
    v_ti: Option<Py<PyArrayDyn<f64>>>,
    /// The TI pass's value gradients V_x,i (H, n), or None.
    #[pyo3(get, name = "Vx_ti")]
    vx_ti: Option<Py<PyArrayDyn<f64>>>,
    /// The TI pass's value Hessians V_xx,i (H, n, n), or None.
    #[pyo3(get, name = "Vxx_ti")]
    vxx_ti: Option<Py<PyArrayDyn<f64>>>,
    /// The TI pass's control Hessians Q_uu,k + mu I (H, m, m), or None.
    #[pyo3(get, name = "Quu_ti")]
    quu_ti: Option<Py<PyArrayDyn<f64>>>,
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
    /// The regularization mu at the end of the iterations (a receding horizon's next
    /// `solve(mu_init=...)`).
    #[pyo3(get)]
    mu: f64,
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
        let (v_ti, vx_ti, vxx_ti) = match s.ti_value {
            Some(v) => (
                Some(to_numpy(py, v.values, &[h])?.unbind()),
                Some(to_numpy(py, v.gradients, &[h, n])?.unbind()),
                Some(to_numpy(py, v.hessians, &[h, n, n])?.unbind()),
            ),
            None => (None, None, None),
        };
        let quu_ti = match s.ti_quu {
            Some(q) => Some(to_numpy(py, q, &[h, m, m])?.unbind()),
            None => None,
        };
        Ok(Self {
            quu_ti,
            x: to_numpy(py, s.xs, &[h + 1, n])?.unbind(),
            u: to_numpy(py, s.us, &[h, m])?.unbind(),
            k: to_numpy(py, s.gains, &[h, m, n])?.unbind(),
            k_ti,
            kff_ti,
            v_ti,
            vx_ti,
            vxx_ti,
            cost: s.cost,
            cost_history: s.cost_history,
            iterations: s.iterations,
            converged: s.converged,
            terminal_distance: s.terminal_distance,
            mu: s.mu,
        })
    }
}

#[pymethods]
impl PySolution {
    #[new]
    #[pyo3(signature = (X, U, K, K_ti, cost, cost_history, iterations, converged, terminal_distance, k_ti = None, V_ti = None, Vx_ti = None, Vxx_ti = None, Quu_ti = None, mu = 0.0))]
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
        V_ti: Option<&Bound<'_, PyAny>>,
        Vx_ti: Option<&Bound<'_, PyAny>>,
        Vxx_ti: Option<&Bound<'_, PyAny>>,
        Quu_ti: Option<&Bound<'_, PyAny>>,
        mu: f64,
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
        let optional = |obj: Option<&Bound<'_, PyAny>>, name: &str, dims: &[usize]| {
            let shape: Vec<Option<usize>> = dims.iter().copied().map(Some).collect();
            read_opt(obj, name, &shape)?
                .map(|v| to_numpy(py, v, dims).map(Bound::unbind))
                .transpose()
        };
        Ok(Self {
            v_ti: optional(V_ti, "V_ti", &[h])?,
            vx_ti: optional(Vx_ti, "Vx_ti", &[h, n])?,
            vxx_ti: optional(Vxx_ti, "Vxx_ti", &[h, n, n])?,
            quu_ti: optional(Quu_ti, "Quu_ti", &[h, m, m])?,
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
            mu,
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
        let first = (
            s.x.clone_ref(py),
            s.u.clone_ref(py),
            s.k.clone_ref(py),
            s.k_ti.as_ref().map(|k| k.clone_ref(py)),
            s.cost,
            s.cost_history.clone(),
            s.iterations,
            s.converged,
            s.terminal_distance,
        )
            .into_pyobject(py)?;
        // Beyond the 12 fields a Rust tuple converts: the optional TI arrays, in order.
        let mut args: Vec<Bound<'py, PyAny>> = first.iter().collect();
        for array in [&s.kff_ti, &s.v_ti, &s.vx_ti, &s.vxx_ti, &s.quu_ti] {
            let array = array.as_ref().map(|a| a.clone_ref(py));
            args.push(array.into_pyobject(py)?.into_any());
        }
        args.push(s.mu.into_pyobject(py)?.into_any());
        Ok((slf.get_type().into_any(), PyTuple::new(py, args)?))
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
/// NotPositiveDefiniteError when Q_uu + mu I is not positive definite. `mu` and `unclamped`
/// default (None) to the core's `PassOptions::default()`: 0 and False.
#[pyfunction]
#[pyo3(signature = (A, B, lx, lu, lxx, luu, lux, Vx, Vxx, U, lower, upper, *, mu = None, unclamped = None))]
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
    mu: Option<Real>,
    unclamped: Option<bool>,
) -> PyResult<Bound<'py, PyTuple>> {
    let defaults = PassOptions::default();
    let options = PassOptions {
        mu: mu.map_or(defaults.mu, |r| r.0),
        unclamped: unclamped.unwrap_or(defaults.unclamped),
    };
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
    let (gains, free) = BackwardPass::new(n, m)
        .py()?
        .run_fresh(&inputs, options)
        .py()?;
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
