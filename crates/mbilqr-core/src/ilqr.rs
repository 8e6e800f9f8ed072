//! Control-limited iLQR (Li & Todorov 2004; box-QP backward pass of Tassa et al. 2014).
//!
//! Each iteration linearizes the dynamics along the nominal trajectory, runs the
//! [`BackwardPass`] with Levenberg-Marquardt regularization `μ`
//! on `Q_uu`, and line-searches the update law
//! `u_k = clip(ū_k + α k_k + K_k (x_k - x̄_k))` over `α ∈ {1, ..., 10^-3}`. A step is accepted
//! only if it lowers the true cost, so the cost never increases. `μ` follows Tassa's schedule:
//! `δ ← max(f, δf), μ ← max(μ_min, μδ)` on failure, `δ ← min(1/f, δ/f), μ ← μδ` (or 0 below
//! `μ_min`) on success. An iteration whose feed-forward `k` is zero at every step has
//! converged without a line search: the nominal then solves every step's box-QP, whatever `μ`
//! (online MPC meets this whenever its whole plan is saturated).
//!
//! After the loop, one more backward pass at the final trajectory gives the gains `K_k` that
//! belong to it (unless [`SolveOptions::final_gains`] is off, as online MPC wants). [`Ilqr::solve`] can also return the paper's time-independent gains
//! (section II-D): the backward pass rerun with the terminal value `V_H = P_G`, the DARE
//! solution of the dynamics linearized at the goal.
//!
//! A solve may price its final state by a quadratic [`TerminalValue`] around any point instead
//! of the `Qf` term ([`SolveOptions::terminal`]): the backward pass then starts from
//! `V_x = g + H (x_H - c)`, `V_xx = H`, and the line search compares the stage costs plus
//! `V_T(x_H)`.

use std::fmt;
use std::str::FromStr;

use crate::backward::{BackwardPass, Gains, PassInputs, ValueDerivatives};
use crate::boxqp::check_box;
use crate::cost::{QuadraticCost, StageDerivatives, TerminalValue, value_derivatives};
use crate::dare::solve_dare;
use crate::dynamics::{AffinePolicy, Dynamics};
use crate::error::{Error, Result, ensure_finite, ensure_len};
use crate::value::ValueTerms;

/// How candidate trajectories are produced in the line search.
///
/// ```
/// use mbilqr_core::ForwardPass;
/// assert_eq!("linear".parse::<ForwardPass>().unwrap(), ForwardPass::LinearModel);
/// assert_eq!(ForwardPass::default().to_string(), "auto");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ForwardPass {
    /// Closed-loop through [`Dynamics::rollout_policy`] when the model offers it, else
    /// [`ForwardPass::LinearModel`].
    #[default]
    Auto,
    /// Propagate `δx_{k+1} = A_k δx_k + B_k δu_k` through the update law, then replay the
    /// resulting controls open-loop with [`Dynamics::rollout`] (one batched call per step size).
    LinearModel,
}

impl ForwardPass {
    /// Every mode, in the order of [`ForwardPass::NAMES`].
    pub const ALL: [ForwardPass; 2] = [ForwardPass::Auto, ForwardPass::LinearModel];

    /// The names of the modes, as [`FromStr`] reads and [`fmt::Display`] writes them.
    pub const NAMES: [&'static str; 2] = ["auto", "linear"];

    /// The name of the mode: `"auto"` or `"linear"`.
    pub const fn name(self) -> &'static str {
        match self {
            ForwardPass::Auto => Self::NAMES[0],
            ForwardPass::LinearModel => Self::NAMES[1],
        }
    }
}

impl fmt::Display for ForwardPass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ForwardPass {
    type Err = Error;

    /// Parses `"auto"` or `"linear"` ([`Error::InvalidArgument`] otherwise).
    fn from_str(name: &str) -> Result<Self> {
        crate::error::parse_name("forward", name, &Self::ALL, Self::name)
    }
}

/// Options of the iLQR loop.
///
/// Without regularization (`mu_init = 0`) the first iteration of a linear-quadratic problem
/// is its exact Newton step: for `x' = x + u` from `x_0 = 1` with `Q = R = Qf = 1` over one
/// step, `u = -1/2` and `J = 1 + 1/4 + 1/4`, after one iteration:
///
/// ```
/// use mbilqr_core::{Dynamics, Ilqr, IlqrOptions, QuadraticCost, Result};
/// struct Integrator;
/// impl Dynamics for Integrator {
///     fn state_dim(&self) -> usize { 1 }
///     fn control_dim(&self) -> usize { 1 }
///     fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
///         (xs[0], xs[1]) = (x0[0], x0[0] + us[0]);
///         Ok(())
///     }
///     fn linearize(&mut self, _: &[f64], _: &[f64], a: &mut [f64], b: &mut [f64]) -> Result<()> {
///         (a[0], b[0]) = (1.0, 1.0);
///         Ok(())
///     }
/// }
/// let cost = QuadraticCost::new(&[1.0], &[1.0], &[1.0], vec![0.0], None).unwrap();
/// let options = IlqrOptions { mu_init: 0.0, max_iter: 1, ..Default::default() };
/// let sol = Ilqr::new(cost, None, None, options).unwrap().solve(&mut Integrator, &[1.0], &[0.0], false).unwrap();
/// assert_eq!((sol.iterations, sol.us[0], sol.cost), (1, -0.5, 1.5));
/// let no_steps = IlqrOptions { alphas: vec![], ..Default::default() };
/// let cost = QuadraticCost::new(&[1.0], &[1.0], &[1.0], vec![0.0], None).unwrap();
/// assert!(Ilqr::new(cost, None, None, no_steps).is_err());
/// ```
#[derive(Debug, Clone)]
pub struct IlqrOptions {
    /// The iteration cap (the paper runs 100).
    pub max_iter: usize,
    /// Converged when an accepted step lowers the cost by less than `tol * |J|`.
    pub tol: f64,
    /// Converged when `mean_k max_i |k_ki| / (|u_ki| + 1) < grad_tol` (and `μ < 1e-5`), or
    /// is 0 (at any `μ`: the nominal is then the box-QP's optimum at every step).
    pub grad_tol: f64,
    /// The initial regularization `μ`.
    pub mu_init: f64,
    /// Below this, `μ` drops to zero.
    pub mu_min: f64,
    /// Above this, the solver gives up improving and returns the best trajectory.
    pub mu_max: f64,
    /// The regularization growth factor `f`.
    pub mu_factor: f64,
    /// The step sizes tried, in order.
    pub alphas: Vec<f64>,
    /// How line-search candidates are rolled out.
    pub forward: ForwardPass,
}

impl Default for IlqrOptions {
    fn default() -> Self {
        Self {
            max_iter: 100,
            tol: 1e-9,
            grad_tol: 1e-6,
            mu_init: 1.0,
            mu_min: 1e-6,
            mu_max: 1e10,
            mu_factor: 1.6,
            alphas: (0..11).map(|i| 10f64.powf(-0.3 * i as f64)).collect(),
            forward: ForwardPass::Auto,
        }
    }
}

/// The choices of one [`Ilqr::solve_with`] call; [`Ilqr::solve`] is `solve_with` with the
/// defaults and its `time_independent`.
///
/// With `final_gains` off, the loop's last linearization and backward pass are the last ones:
/// `max_iter = k` linearizes k times, not k + 1, and the returned gains are those of the last
/// iteration's backward pass, computed at the trajectory before that iteration's accepted step
/// (the same trajectory when the iteration converged or its line search failed). Receding-horizon
/// control solves every step with `k = 1` and carries `mu_init = Solution::mu` from one step
/// to the next.
///
/// ```
/// use mbilqr_core::{Ilqr, IlqrOptions, Pendulum, QuadraticCost, SolveOptions};
/// let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
/// let cost = QuadraticCost::new(&eye, &[0.1], &eye, vec![0.0, -1.0, 0.0], None).unwrap();
/// let ilqr = Ilqr::new(cost, Some(vec![-0.4]), Some(vec![0.4]), IlqrOptions { max_iter: 1, ..Default::default() }).unwrap();
/// let quick = SolveOptions { final_gains: false, mu_init: Some(0.5), ..Default::default() };
/// let sol = ilqr.solve_with(&mut Pendulum::default(), &[0.0, 1.0, 0.0], &[0.1; 50], &quick).unwrap();
/// assert_eq!((sol.iterations, sol.gains.len()), (1, 150));
/// assert!(sol.mu >= 0.0 && sol.mu.is_finite());
/// ```
///
/// A [`TerminalValue`] replaces the `Qf` term of this solve's cost, in the backward pass and in
/// the costs the line search compares (the returned [`Solution::cost`] is that cost):
///
/// ```
/// use mbilqr_core::{Ilqr, IlqrOptions, Pendulum, QuadraticCost, SolveOptions};
/// use mbilqr_core::cost::TerminalValue;
/// let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
/// let cost = QuadraticCost::new(&eye, &[0.1], &eye, vec![0.0, -1.0, 0.0], None).unwrap();
/// let ilqr = Ilqr::new(cost, Some(vec![-0.4]), Some(vec![0.4]), IlqrOptions::default()).unwrap();
/// let h = [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0];
/// let terminal = TerminalValue::new(0.0, vec![0.0; 3], &h, vec![0.0, -1.0, 0.0]).unwrap();
/// let with = SolveOptions { terminal: Some(&terminal), ..Default::default() };
/// let (x0, u0) = ([0.3, 0.95, 0.0], [0.0; 20]);
/// let a = ilqr.solve_with(&mut Pendulum::default(), &x0, &u0, &with).unwrap();
/// let b = ilqr.solve(&mut Pendulum::default(), &x0, &u0, false).unwrap();
/// assert_eq!((a.us, a.cost), (b.us, b.cost)); // H = 2 Qf around the goal: the Qf term itself
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions<'t> {
    /// Also compute the paper's time-independent gains (needs `final_gains`).
    pub time_independent: bool,
    /// Re-linearize at the final trajectory and run one more backward pass there, so that the
    /// gains belong to the returned trajectory (default); off: see the type's docs.
    pub final_gains: bool,
    /// The initial regularization `μ` of this solve instead of [`IlqrOptions::mu_init`]
    /// (finite, `>= 0`), e.g. the previous solve's [`Solution::mu`].
    pub mu_init: Option<f64>,
    /// The terminal value of this solve instead of the `Qf` term (of the cost's `n`; the
    /// time-independent pass keeps its `V_H = P_G`).
    pub terminal: Option<&'t TerminalValue>,
}

impl Default for SolveOptions<'_> {
    fn default() -> Self {
        Self {
            time_independent: false,
            final_gains: true,
            mu_init: None,
            terminal: None,
        }
    }
}

/// A solved trajectory with its feedback gains (all arrays flat, row-major).
///
/// Its cost is the cost of its trajectory, which is the rollout of its controls, and its
/// terminal distance that of the last state from the goal:
///
/// ```
/// use mbilqr_core::{Dynamics, Ilqr, IlqrOptions, Pendulum, QuadraticCost};
/// let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
/// let cost = QuadraticCost::new(&eye, &[0.1], &eye, vec![0.0, -1.0, 0.0], None).unwrap();
/// let options = IlqrOptions { max_iter: 5, ..Default::default() };
/// let ilqr = Ilqr::new(cost, Some(vec![-0.4]), Some(vec![0.4]), options).unwrap();
/// let x0 = [0.0, 1.0, 0.0];
/// let sol = ilqr.solve(&mut Pendulum::default(), &x0, &[0.1; 50], true).unwrap();
/// assert_eq!((sol.horizon(), sol.gains.len(), sol.ti_gains.map(|k| k.len())), (50, 150, Some(150)));
/// let mut xs = vec![0.0; 51 * 3];
/// Pendulum::default().rollout(&x0, &sol.us, &mut xs).unwrap();
/// assert_eq!(xs, sol.xs);
/// let total = ilqr.cost().total(&xs, &sol.us).unwrap();
/// assert!((sol.cost - total).abs() <= 1e-12 * total && sol.cost_history.last() == Some(&sol.cost));
/// let (s, c, w) = (xs[150], xs[151], xs[152]);
/// assert!((sol.terminal_distance - (s * s + (c + 1.0).powi(2) + w * w).sqrt()).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct Solution {
    /// The state dimension n.
    pub n: usize,
    /// The control dimension m.
    pub m: usize,
    /// States x_k, (H+1) x n.
    pub xs: Vec<f64>,
    /// Controls u_k, H x m.
    pub us: Vec<f64>,
    /// Time-dependent gains K_k of the final trajectory, H x m x n.
    pub gains: Vec<f64>,
    /// Time-independent gains `K̃^TI_k = -(Q_uu + μI)^-1 Q_ux` of one more backward pass with
    /// terminal value `V_H = P_G`, H x m x n, when requested. They are the unclamped gains of
    /// that pass (see [`crate::backward`]): a control saturated on the nominal still answers
    /// deviations, where the box-QP gain row is zero.
    pub ti_gains: Option<Vec<f64>>,
    /// The unclamped feed-forward `k̃_k = -(Q_uu + μI)^-1 Q_u` of that same pass (H x m): zero
    /// for unsaturated steps of a converged solution ending at the goal, but not when `x_H`
    /// ends off the goal or `u_k` is saturated (then `u_k + k̃_k` lies beyond the bound). The
    /// pass's own law is `u = clip(u_k + k̃_k + K̃^TI_k (x - x_k))`, its model's box minimizer
    /// when m = 1.
    pub ti_feedforward: Option<Vec<f64>>,
    /// The value terms of that same pass at each step `i = 0..H-1` (H rows, see
    /// [`crate::value`]): `V_i`, the cost of the solution from step `i` with the final state
    /// priced by `P_G`, and the pass's `V_x,i`, `V_xx,i`.
    pub ti_value: Option<ValueTerms>,
    /// `Q_uu,k + μI` of the TI pass (H x m x m), that of `ti_gains` and `ti_feedforward`,
    /// when requested.
    pub ti_quu: Option<Vec<f64>>,
    /// The final cost J.
    pub cost: f64,
    /// The cost after each accepted step, starting with the initial cost (never increasing).
    pub cost_history: Vec<f64>,
    /// The iterations run.
    pub iterations: usize,
    /// Whether a convergence test passed before the iteration cap.
    pub converged: bool,
    /// `||x_H - x_G||_2`.
    pub terminal_distance: f64,
    /// The regularization `μ` at the end of the iterations (what the next solve of a receding
    /// horizon may start from, [`SolveOptions::mu_init`]).
    pub mu: f64,
}

impl Solution {
    /// The horizon H.
    pub fn horizon(&self) -> usize {
        self.us.len().checked_div(self.m).unwrap_or(0)
    }
}

/// A control-limited iLQR problem: a quadratic cost and box bounds on the controls.
///
/// The paper's pendulum from hanging down: the cost never increases and the torque stays
/// within its bound.
///
/// ```
/// use mbilqr_core::{Ilqr, IlqrOptions, Pendulum, QuadraticCost};
/// let diag = |a: f64, b: f64, c: f64| [a, 0.0, 0.0, 0.0, b, 0.0, 0.0, 0.0, c];
/// let cost = QuadraticCost::new(&diag(10.0, 100.0, 1.0), &[0.01], &diag(10.0, 1000.0, 1000.0),
///     vec![0.0, -1.0, 0.0], None).unwrap();
/// let options = IlqrOptions { max_iter: 20, ..Default::default() };
/// let ilqr = Ilqr::new(cost, Some(vec![-0.4]), Some(vec![0.4]), options).unwrap();
/// let sol = ilqr.solve(&mut Pendulum::default(), &[0.0, 1.0, 0.0], &[0.0; 100], false).unwrap();
/// assert!(sol.cost_history.windows(2).all(|w| w[1] <= w[0]));
/// assert!(sol.us.iter().all(|u| u.abs() <= 0.4) && sol.horizon() == 100);
/// ```
#[derive(Debug, Clone)]
pub struct Ilqr {
    cost: QuadraticCost,
    lower: Vec<f64>,
    upper: Vec<f64>,
    options: IlqrOptions,
}

impl Ilqr {
    /// A solver for `cost` with `lower <= u <= upper` (m values each, infinite ones allowed);
    /// a bound left `None` is `-inf` (lower) or `+inf` (upper) for every control.
    ///
    /// Errors: bounds of other lengths than m ([`Error::Shape`]), bounds rejected by
    /// [`check_box`] (`lower > upper`, NaN, `lower = +inf`, `upper = -inf`) or invalid options
    /// (finite `mu_init >= 0` and `mu_factor > 1` among them) ([`Error::InvalidArgument`]).
    pub fn new(
        cost: QuadraticCost,
        lower: Option<Vec<f64>>,
        upper: Option<Vec<f64>>,
        options: IlqrOptions,
    ) -> Result<Self> {
        let m = cost.control_dim();
        let lower = lower.unwrap_or_else(|| vec![f64::NEG_INFINITY; m]);
        let upper = upper.unwrap_or_else(|| vec![f64::INFINITY; m]);
        ensure_len("lower", &lower, m)?;
        ensure_len("upper", &upper, m)?;
        check_box("the control bounds", &lower, &upper)?;
        let bad_options = options.max_iter == 0
            || options.alphas.is_empty()
            || options.alphas.iter().any(|a| !(*a > 0.0 && *a <= 1.0))
            || !(options.mu_factor > 1.0 && options.mu_factor.is_finite())
            || !(options.mu_min > 0.0 && options.mu_min <= options.mu_max)
            || !(options.mu_init >= 0.0 && options.mu_init.is_finite())
            || !(options.tol >= 0.0 && options.grad_tol >= 0.0);
        if bad_options {
            return Err(Error::InvalidArgument(
                "iLQR options need max_iter >= 1, step sizes in (0, 1], a finite mu_factor > 1, 0 < mu_min <= mu_max, a finite mu_init >= 0 and tolerances >= 0".into(),
            ));
        }
        Ok(Self {
            cost,
            lower,
            upper,
            options,
        })
    }

    /// The cost.
    pub fn cost(&self) -> &QuadraticCost {
        &self.cost
    }

    /// The lower control bound.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// The upper control bound.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// The options.
    pub fn options(&self) -> &IlqrOptions {
        &self.options
    }

    /// Runs iLQR from `x0` (n) with the initial controls `u_init` (H x m, clipped to the
    /// bounds); with `time_independent`, also computes the paper's TI gains.
    pub fn solve<D: Dynamics + ?Sized>(
        &self,
        dynamics: &mut D,
        x0: &[f64],
        u_init: &[f64],
        time_independent: bool,
    ) -> Result<Solution> {
        let options = SolveOptions {
            time_independent,
            ..Default::default()
        };
        self.solve_with(dynamics, x0, u_init, &options)
    }

    /// [`Ilqr::solve`] with the per-solve choices of [`SolveOptions`].
    ///
    /// Errors: those of `solve`, and `time_independent` without `final_gains`, a `mu_init`
    /// that is negative or not finite, or a `terminal` of another `n` than the cost's
    /// ([`Error::InvalidArgument`]).
    pub fn solve_with<D: Dynamics + ?Sized>(
        &self,
        dynamics: &mut D,
        x0: &[f64],
        u_init: &[f64],
        options: &SolveOptions,
    ) -> Result<Solution> {
        check_solve_options(options)?;
        if let Some(terminal) = options.terminal {
            self.cost.check_terminal(terminal)?;
        }
        let (n, m) = self.check_problem(dynamics, x0, u_init)?;
        let mut run = Run::new(self, dynamics, x0, u_init, options.terminal)?;
        run.mu = options.mu_init.unwrap_or(self.options.mu_init);
        let mut converged = false;
        let mut iterations = 0;
        let mut last_pass_ok = false;
        while iterations < self.options.max_iter && !converged {
            iterations += 1;
            let step = run.iterate()?;
            last_pass_ok = !matches!(step, Step::PassFailed);
            match step {
                Step::Continue => {}
                Step::Converged => converged = true,
                Step::Stalled | Step::PassFailed => break,
            }
        }
        let mu = run.mu;
        let gains = if options.final_gains || !last_pass_ok {
            run.linearize()?;
            run.final_pass(None, None, None)?.gains
        } else {
            run.gains.gains.clone()
        };
        let (ti_gains, ti_feedforward, ti_value, ti_quu) = if options.time_independent {
            let (ti, value) = run.ti_pass()?;
            (Some(ti.gains), Some(ti.kff), Some(value), Some(ti.quu))
        } else {
            (None, None, None, None)
        };
        let terminal_distance = distance(&run.xs[run.h * n..], self.cost.goal());
        debug_assert_eq!(run.us.len(), run.h * m);
        Ok(Solution {
            n,
            m,
            terminal_distance,
            cost: run.cost,
            cost_history: run.history,
            xs: run.xs,
            us: run.us,
            gains,
            ti_gains,
            ti_feedforward,
            ti_value,
            ti_quu,
            iterations,
            converged,
            mu,
        })
    }

    /// The DARE solution `P_G` (n x n, row-major) of the dynamics linearized at `(x_G, u_G)`
    /// (with `u_G` clipped to the bounds), with the running weights `Q` and `R`.
    ///
    /// Errors: dynamics of other dimensions than the cost ([`Error::Shape`]), a failed or
    /// non-finite linearization, and those of [`solve_dare`].
    pub fn goal_riccati<D: Dynamics + ?Sized>(&self, dynamics: &mut D) -> Result<Vec<f64>> {
        let (n, m) = self.check_dims(dynamics)?;
        let goal = self.cost.goal();
        let xs: Vec<f64> = goal.iter().chain(goal).copied().collect();
        let us: Vec<f64> = (0..m)
            .map(|i| self.cost.u_goal()[i].clamp(self.lower[i], self.upper[i]))
            .collect();
        let (mut a, mut b) = (vec![0.0; n * n], vec![0.0; n * m]);
        dynamics.linearize(&xs, &us, &mut a, &mut b)?;
        ensure_finite("the goal linearization", &a)?;
        ensure_finite("the goal linearization", &b)?;
        Ok(solve_dare(n, m, &a, &b, self.cost.q(), self.cost.r())?.p)
    }

    /// Checks that `dynamics` have the cost's dimensions; returns (n, m).
    ///
    /// Errors: other dimensions ([`Error::Shape`]).
    pub fn check_dims<D: Dynamics + ?Sized>(&self, dynamics: &D) -> Result<(usize, usize)> {
        let (n, m) = (self.cost.state_dim(), self.cost.control_dim());
        if dynamics.state_dim() != n || dynamics.control_dim() != m {
            return Err(Error::Shape(format!(
                "the dynamics have n = {}, m = {} but the cost has n = {n}, m = {m}",
                dynamics.state_dim(),
                dynamics.control_dim()
            )));
        }
        Ok((n, m))
    }

    /// Checks dimensions and finiteness of the problem data; returns (n, m).
    fn check_problem<D: Dynamics + ?Sized>(
        &self,
        dynamics: &D,
        x0: &[f64],
        u_init: &[f64],
    ) -> Result<(usize, usize)> {
        let (n, m) = self.check_dims(dynamics)?;
        ensure_len("x0", x0, n)?;
        if u_init.is_empty() || !u_init.len().is_multiple_of(m) {
            return Err(Error::Shape(format!(
                "U has {} values, expected H x {m} with H >= 1",
                u_init.len()
            )));
        }
        ensure_finite("x0", x0)?;
        ensure_finite("U", u_init)?;
        Ok((n, m))
    }
}

/// `||x - y||_2`.
fn distance(x: &[f64], y: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

/// What one iteration achieved.
enum Step {
    Continue,
    Converged,
    /// The line search failed with `μ` at its cap: the gains are the current trajectory's.
    Stalled,
    /// The backward pass failed even at `μ_max`: no gains of this iteration.
    PassFailed,
}

/// The checks of [`Ilqr::solve_with`] on its [`SolveOptions`].
fn check_solve_options(options: &SolveOptions) -> Result<()> {
    if options.time_independent && !options.final_gains {
        return Err(Error::InvalidArgument(
            "the time-independent pass needs final_gains: it runs at the final trajectory's linearization".into(),
        ));
    }
    match options.mu_init {
        Some(mu) if !(mu >= 0.0 && mu.is_finite()) => Err(Error::InvalidArgument(format!(
            "mu_init must be a finite number >= 0, got {mu}"
        ))),
        _ => Ok(()),
    }
}

/// The state of one solve: the nominal trajectory, its derivatives and the workspaces.
struct Run<'p, D: ?Sized> {
    problem: &'p Ilqr,
    dynamics: &'p mut D,
    terminal: Option<&'p TerminalValue>,
    x0: Vec<f64>,
    h: usize,
    xs: Vec<f64>,
    us: Vec<f64>,
    cost: f64,
    history: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    derivs: StageDerivatives,
    pass: BackwardPass,
    gains: Gains,
    trial_xs: Vec<f64>,
    trial_us: Vec<f64>,
    dx: Vec<f64>,
    dx_next: Vec<f64>,
    mu: f64,
    dmu: f64,
}

impl<'p, D: Dynamics + ?Sized> Run<'p, D> {
    /// Clips `u_init`, rolls it out and evaluates its cost (with `terminal` for the final
    /// state when given).
    fn new(
        problem: &'p Ilqr,
        dynamics: &'p mut D,
        x0: &[f64],
        u_init: &[f64],
        terminal: Option<&'p TerminalValue>,
    ) -> Result<Self> {
        let (n, m) = (problem.cost.state_dim(), problem.cost.control_dim());
        let h = u_init.len() / m;
        let us: Vec<f64> = u_init
            .iter()
            .enumerate()
            .map(|(i, u)| u.clamp(problem.lower[i % m], problem.upper[i % m]))
            .collect();
        let mut xs = vec![0.0; (h + 1) * n];
        dynamics.rollout(x0, &us, &mut xs)?;
        ensure_finite("the initial rollout", &xs)?;
        let cost = problem.cost.total_with(&xs, &us, terminal)?;
        let mut derivs = StageDerivatives::zeros(h, n, m)?;
        problem.cost.stage_hessians(&mut derivs)?;
        Ok(Self {
            problem,
            dynamics,
            terminal,
            x0: x0.to_vec(),
            h,
            trial_xs: xs.clone(),
            trial_us: us.clone(),
            xs,
            us,
            cost,
            history: vec![cost],
            a: vec![0.0; h * n * n],
            b: vec![0.0; h * n * m],
            derivs,
            pass: BackwardPass::new(n, m)?,
            gains: Gains::zeros(h, n, m)?,
            dx: vec![0.0; n],
            dx_next: vec![0.0; n],
            mu: problem.options.mu_init,
            dmu: 1.0,
        })
    }

    /// One iLQR iteration: linearize, backward pass (raising `μ` until it succeeds), line search.
    fn iterate(&mut self) -> Result<Step> {
        self.linearize()?;
        if !self.backward(None, None, None)? {
            return Ok(Step::PassFailed);
        }
        let opts = &self.problem.options;
        let norm = self.feedforward_norm();
        // `k = 0` solves the box-QP for every μ (its KKT conditions, `Q_u,i = 0` or `u_i` at a
        // bound that `Q_u,i` pushes against, do not involve the Hessian): the line search
        // could only roll out the nominal again, and a larger μ would change nothing.
        if norm == 0.0 || (norm < opts.grad_tol && self.mu < 1e-5) {
            self.decrease_mu();
            return Ok(Step::Converged);
        }
        match self.line_search()? {
            Some(improvement) => {
                self.decrease_mu();
                std::mem::swap(&mut self.xs, &mut self.trial_xs);
                std::mem::swap(&mut self.us, &mut self.trial_us);
                self.cost -= improvement;
                self.history.push(self.cost);
                let tol = self.problem.options.tol;
                Ok(if improvement < tol * self.cost.abs() {
                    Step::Converged
                } else {
                    Step::Continue
                })
            }
            None => Ok(if self.increase_mu() {
                Step::Continue
            } else {
                Step::Stalled
            }),
        }
    }

    /// `A_k, B_k` and the cost derivatives along the nominal trajectory.
    fn linearize(&mut self) -> Result<()> {
        self.dynamics
            .linearize(&self.xs, &self.us, &mut self.a, &mut self.b)?;
        ensure_finite("the linearization A", &self.a)?;
        ensure_finite("the linearization B", &self.b)?;
        self.problem
            .cost
            .stage_gradients(&self.xs, &self.us, &mut self.derivs)
    }

    /// Runs the backward pass with terminal value `2 P (x_H - x_G)` when `p_terminal` is
    /// given, else the solve's [`TerminalValue`] `g + H (x_H - c)` or, without one,
    /// `2 Qf (x_H - x_G)`, raising `μ` on failure, also writing the unclamped law into
    /// `unclamped` and the value derivatives into `values` when given. False once
    /// `μ > μ_max`.
    fn backward(
        &mut self,
        p_terminal: Option<&[f64]>,
        mut unclamped: Option<&mut Gains>,
        mut values: Option<&mut ValueDerivatives>,
    ) -> Result<bool> {
        let n = self.problem.cost.state_dim();
        let x_h = &self.xs[self.h * n..];
        let (vx, vxx) = match (p_terminal, self.terminal) {
            (Some(p), _) => value_derivatives(p, x_h, self.problem.cost.goal()),
            (None, Some(terminal)) => terminal.derivatives(x_h)?,
            (None, None) => {
                value_derivatives(self.problem.cost.qf(), x_h, self.problem.cost.goal())
            }
        };
        loop {
            let inputs = PassInputs {
                a: &self.a,
                b: &self.b,
                derivs: &self.derivs,
                vx_final: &vx,
                vxx_final: &vxx,
                us: &self.us,
                lower: &self.problem.lower,
                upper: &self.problem.upper,
            };
            let result = match (unclamped.as_deref_mut(), values.as_deref_mut()) {
                (free, Some(v)) => {
                    self.pass
                        .run_with_values(&inputs, self.mu, &mut self.gains, free, v)
                }
                (Some(free), None) => {
                    self.pass
                        .run_with_unclamped(&inputs, self.mu, &mut self.gains, free)
                }
                (None, None) => self.pass.run(&inputs, self.mu, &mut self.gains),
            };
            match result {
                Ok(()) => return Ok(true),
                Err(Error::NotPositiveDefinite(_)) => {
                    if !self.increase_mu() {
                        return Ok(false);
                    }
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// `mean_k max_i |k_ki| / (|u_ki| + 1)`, Tassa's gradient-norm convergence measure.
    fn feedforward_norm(&self) -> f64 {
        let m = self.problem.cost.control_dim();
        let total: f64 = (0..self.h)
            .map(|k| {
                (0..m)
                    .map(|i| self.gains.kff[k * m + i].abs() / (self.us[k * m + i].abs() + 1.0))
                    .fold(0.0, f64::max)
            })
            .sum();
        total / self.h as f64
    }

    /// Tries each step size until the true cost drops; the candidate is left in `trial_*`.
    /// Returns the cost reduction of the accepted step.
    fn line_search(&mut self) -> Result<Option<f64>> {
        for i in 0..self.problem.options.alphas.len() {
            let alpha = self.problem.options.alphas[i];
            if !self.candidate(alpha)? || !self.trial_xs.iter().all(|v| v.is_finite()) {
                continue;
            }
            let trial_cost =
                self.problem
                    .cost
                    .total_with(&self.trial_xs, &self.trial_us, self.terminal)?;
            let improvement = self.cost - trial_cost;
            if improvement > 0.0 {
                return Ok(Some(improvement));
            }
        }
        Ok(None)
    }

    /// Rolls out the update law with step `alpha` into `trial_*`; false if the model failed
    /// on this candidate (it is then skipped like a diverging one).
    fn candidate(&mut self, alpha: f64) -> Result<bool> {
        let policy = AffinePolicy {
            xs: &self.xs,
            us: &self.us,
            kff: &self.gains.kff,
            gains: &self.gains.gains,
            alpha,
            lower: &self.problem.lower,
            upper: &self.problem.upper,
        };
        if self.problem.options.forward == ForwardPass::Auto
            && let Some(result) = self.dynamics.rollout_policy(
                &self.x0,
                &policy,
                &mut self.trial_xs,
                &mut self.trial_us,
            )
        {
            return result.map(|()| true);
        }
        linear_model_controls(
            &policy,
            &self.a,
            &self.b,
            &mut self.dx,
            &mut self.dx_next,
            &mut self.trial_us,
        )?;
        self.dynamics
            .rollout(&self.x0, &self.trial_us, &mut self.trial_xs)?;
        Ok(true)
    }

    /// One more backward pass at the final (already linearized) trajectory, unregularized
    /// where possible; returns its feed-forward and gains (with `unclamped`, also that law).
    fn final_pass(
        &mut self,
        p_terminal: Option<&[f64]>,
        unclamped: Option<&mut Gains>,
        values: Option<&mut ValueDerivatives>,
    ) -> Result<Gains> {
        self.gains.kff.fill(0.0);
        self.mu = 0.0;
        self.dmu = 1.0;
        if !self.backward(p_terminal, unclamped, values)? {
            return Err(Error::NotPositiveDefinite(
                "Q_uu stays indefinite at the final trajectory even with mu = mu_max".into(),
            ));
        }
        Ok(self.gains.clone())
    }

    /// The time-independent pass (terminal value `V_H = P_G`) at the final trajectory: its
    /// unclamped law and the value terms of [`crate::value`].
    fn ti_pass(&mut self) -> Result<(Gains, ValueTerms)> {
        let n = self.problem.cost.state_dim();
        let p_goal = self.problem.goal_riccati(self.dynamics)?;
        let mut ti = Gains::zeros(self.h, n, self.problem.cost.control_dim())?;
        let mut derivs = ValueDerivatives::zeros(self.h, n)?;
        self.final_pass(Some(&p_goal), Some(&mut ti), Some(&mut derivs))?;
        let values = self.problem.cost.costs_to_go(&self.xs, &self.us, &p_goal)?;
        let terms = ValueTerms {
            values,
            gradients: derivs.vx,
            hessians: derivs.vxx,
        };
        Ok((ti, terms))
    }

    /// `δ ← max(f, δf)`, `μ ← max(μ_min, μδ)`; false once `μ > μ_max`.
    fn increase_mu(&mut self) -> bool {
        let o = &self.problem.options;
        self.dmu = o.mu_factor.max(self.dmu * o.mu_factor);
        self.mu = o.mu_min.max(self.mu * self.dmu);
        self.mu <= o.mu_max
    }

    /// `δ ← min(1/f, δ/f)`, `μ ← μδ`, or 0 below `μ_min`.
    fn decrease_mu(&mut self) {
        let o = &self.problem.options;
        self.dmu = (1.0 / o.mu_factor).min(self.dmu / o.mu_factor);
        self.mu *= self.dmu;
        if self.mu < o.mu_min {
            self.mu = 0.0;
        }
    }
}

/// Controls of the update law along the linearized model: `δx_0 = 0`,
/// `u_k = policy(k, x̄_k + δx_k)`, `δx_{k+1} = A_k δx_k + B_k (u_k - ū_k)`. `next` holds
/// `x̄_k + δx_k` until it is overwritten by `δx_{k+1}`.
fn linear_model_controls(
    policy: &AffinePolicy<'_>,
    a: &[f64],
    b: &[f64],
    dx: &mut [f64],
    next: &mut [f64],
    us: &mut [f64],
) -> Result<()> {
    let (n, m) = (dx.len(), policy.lower.len());
    dx.fill(0.0);
    for k in 0..policy.horizon() {
        for i in 0..n {
            next[i] = policy.xs[k * n + i] + dx[i];
        }
        policy.control(k, next, &mut us[k * m..(k + 1) * m])?;
        let (ak, bk) = (
            &a[k * n * n..(k + 1) * n * n],
            &b[k * n * m..(k + 1) * n * m],
        );
        for i in 0..n {
            let ax: f64 = (0..n).map(|j| ak[i * n + j] * dx[j]).sum();
            let bu: f64 = (0..m)
                .map(|j| bk[i * m + j] * (us[k * m + j] - policy.us[k * m + j]))
                .sum();
            next[i] = ax + bu;
        }
        dx.copy_from_slice(next);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A double integrator `x' = x + dt v, v' = v + dt u`.
    struct DoubleIntegrator;

    impl Dynamics for DoubleIntegrator {
        fn state_dim(&self) -> usize {
            2
        }
        fn control_dim(&self) -> usize {
            1
        }
        fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
            xs[..2].copy_from_slice(x0);
            for (k, u) in us.iter().enumerate() {
                xs[2 * k + 2] = xs[2 * k] + 0.1 * xs[2 * k + 1];
                xs[2 * k + 3] = xs[2 * k + 1] + 0.1 * u;
            }
            Ok(())
        }
        fn linearize(
            &mut self,
            _xs: &[f64],
            us: &[f64],
            a: &mut [f64],
            b: &mut [f64],
        ) -> Result<()> {
            for k in 0..us.len() {
                a[4 * k..4 * k + 4].copy_from_slice(&[1.0, 0.1, 0.0, 1.0]);
                b[2 * k..2 * k + 2].copy_from_slice(&[0.0, 0.1]);
            }
            Ok(())
        }
    }

    fn problem(bound: f64) -> Ilqr {
        let cost = QuadraticCost::new(
            &[1.0, 0.0, 0.0, 1.0],
            &[0.1],
            &[100.0, 0.0, 0.0, 100.0],
            vec![0.0, 0.0],
            None,
        )
        .unwrap();
        Ilqr::new(
            cost,
            Some(vec![-bound]),
            Some(vec![bound]),
            IlqrOptions::default(),
        )
        .unwrap()
    }

    #[test]
    fn linear_problem_converges_and_respects_bounds() {
        let sol = problem(1.0)
            .solve(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 50], false)
            .unwrap();
        assert!(sol.converged);
        assert!(sol.us.iter().all(|u| u.abs() <= 1.0));
        assert!(sol.cost_history.windows(2).all(|w| w[1] <= w[0]));
        assert!(sol.terminal_distance < 0.1, "{}", sol.terminal_distance);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let p = problem(1.0);
        assert!(matches!(
            p.solve(&mut DoubleIntegrator, &[1.0], &[0.0; 5], false),
            Err(Error::Shape(_))
        ));
        assert!(matches!(
            p.solve(&mut DoubleIntegrator, &[1.0, 0.0], &[], false),
            Err(Error::Shape(_))
        ));
        assert!(matches!(
            p.solve(&mut DoubleIntegrator, &[f64::NAN, 0.0], &[0.0; 5], false),
            Err(Error::NonFinite(_))
        ));
        let cost = p.cost().clone();
        assert!(matches!(
            Ilqr::new(
                cost,
                Some(vec![1.0]),
                Some(vec![-1.0]),
                IlqrOptions::default()
            ),
            Err(Error::InvalidArgument(_))
        ));
    }

    /// [`DoubleIntegrator`] counting its linearizations and its rollouts.
    #[derive(Default)]
    struct Counting {
        linearizations: usize,
        rollouts: usize,
    }

    impl Dynamics for Counting {
        fn state_dim(&self) -> usize {
            2
        }
        fn control_dim(&self) -> usize {
            1
        }
        fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
            self.rollouts += 1;
            DoubleIntegrator.rollout(x0, us, xs)
        }
        fn linearize(
            &mut self,
            xs: &[f64],
            us: &[f64],
            a: &mut [f64],
            b: &mut [f64],
        ) -> Result<()> {
            self.linearizations += 1;
            DoubleIntegrator.linearize(xs, us, a, b)
        }
    }

    #[test]
    fn a_saturated_plan_that_solves_every_box_qp_converges_without_a_line_search() {
        // Far from a goal of position 0 and velocity -10 with |u| <= 0.1, every control of the
        // optimum is at the lower bound, which the cost pushes against; from there k = 0,
        // whatever mu (mu_init 1 is not below 1e-5).
        let (x0, h) = ([10.0, 0.0], 10);
        let eye = [1.0, 0.0, 0.0, 1.0];
        let cost = QuadraticCost::new(
            &eye,
            &[0.1],
            &[100.0, 0.0, 0.0, 100.0],
            vec![0.0, -10.0],
            None,
        )
        .unwrap();
        let p = Ilqr::new(
            cost,
            Some(vec![-0.1]),
            Some(vec![0.1]),
            IlqrOptions::default(),
        )
        .unwrap();
        let plan = vec![-0.1; h];
        let mut dynamics = Counting::default();
        let sol = p.solve(&mut dynamics, &x0, &plan, false).unwrap();
        assert!(sol.converged && sol.iterations == 1 && sol.mu < 1.0);
        assert_eq!((sol.us, dynamics.rollouts), (plan.clone(), 1));
        // The oracle: the KKT conditions by central differences of the simulated cost, dJ/du_k
        // > 0 at the lower bound for every k (the cost rises into the box).
        let cost = |us: &[f64]| {
            let mut xs = vec![0.0; 2 * (h + 1)];
            DoubleIntegrator.rollout(&x0, us, &mut xs).unwrap();
            p.cost().total(&xs, us).unwrap()
        };
        for k in 0..h {
            let (mut up, mut down) = (plan.clone(), plan.clone());
            (up[k], down[k]) = (plan[k] + 1e-4, plan[k] - 1e-4);
            assert!(cost(&up) - cost(&down) > 0.0, "step {k}");
        }
    }

    #[test]
    fn without_final_gains_k_iterations_linearize_k_times() {
        let p = problem(1.0);
        let quick = SolveOptions {
            final_gains: false,
            ..Default::default()
        };
        for k in 1..4 {
            let options = IlqrOptions {
                max_iter: k,
                tol: 0.0,
                grad_tol: 0.0,
                ..Default::default()
            };
            let p =
                Ilqr::new(p.cost().clone(), Some(vec![-1.0]), Some(vec![1.0]), options).unwrap();
            let (mut full, mut short) = (Counting::default(), Counting::default());
            let a = p.solve(&mut full, &[1.0, 0.0], &[0.0; 30], false).unwrap();
            let b = p
                .solve_with(&mut short, &[1.0, 0.0], &[0.0; 30], &quick)
                .unwrap();
            assert_eq!((full.linearizations, short.linearizations), (k + 1, k));
            assert_eq!((a.us, a.xs, a.cost_history), (b.us, b.xs, b.cost_history));
        }
    }

    #[test]
    fn without_final_gains_a_converged_solve_returns_its_trajectorys_gains() {
        // An unbounded LQ problem without regularization: iteration 1 steps to the optimum,
        // iteration 2 finds no feed-forward there, so its pass is the final pass.
        let options = IlqrOptions {
            mu_init: 0.0,
            max_iter: 2,
            ..Default::default()
        };
        let p = Ilqr::new(problem(1.0).cost().clone(), None, None, options).unwrap();
        let quick = SolveOptions {
            final_gains: false,
            ..Default::default()
        };
        let a = p
            .solve(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 30], false)
            .unwrap();
        let b = p
            .solve_with(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 30], &quick)
            .unwrap();
        assert!(b.converged && b.iterations == 2);
        assert_eq!((b.us, b.gains), (a.us, a.gains));
    }

    #[test]
    fn mu_init_of_a_solve_equals_the_option_and_mu_is_reported() {
        let p = problem(0.5);
        for mu in [0.0, 1e-3, 10.0] {
            let options = IlqrOptions {
                mu_init: mu,
                max_iter: 3,
                ..Default::default()
            };
            let q =
                Ilqr::new(p.cost().clone(), Some(vec![-0.5]), Some(vec![0.5]), options).unwrap();
            let a = q
                .solve(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 40], false)
                .unwrap();
            let carried = SolveOptions {
                mu_init: Some(mu),
                ..Default::default()
            };
            let short = IlqrOptions {
                max_iter: 3,
                ..Default::default()
            };
            let r = Ilqr::new(p.cost().clone(), Some(vec![-0.5]), Some(vec![0.5]), short).unwrap();
            let b = r
                .solve_with(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 40], &carried)
                .unwrap();
            assert_eq!(
                (a.us, a.gains, a.mu.to_bits()),
                (b.us, b.gains, b.mu.to_bits())
            );
            assert!(b.mu >= 0.0 && b.mu.is_finite());
        }
    }

    #[test]
    fn bad_solve_options_are_invalid_arguments() {
        let p = problem(1.0);
        let bad = [
            SolveOptions {
                time_independent: true,
                final_gains: false,
                mu_init: None,
                terminal: None,
            },
            SolveOptions {
                mu_init: Some(-1.0),
                ..Default::default()
            },
            SolveOptions {
                mu_init: Some(f64::NAN),
                ..Default::default()
            },
            SolveOptions {
                mu_init: Some(f64::INFINITY),
                ..Default::default()
            },
        ];
        for options in bad {
            let result = p.solve_with(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 5], &options);
            assert!(
                matches!(result, Err(Error::InvalidArgument(_))),
                "{options:?}"
            );
        }
    }

    /// The `Qf` term as a [`TerminalValue`] around `c`: `H = 2 Qf`, `g = 2 Qf (c - x_G)`,
    /// `v = (c - x_G)' Qf (c - x_G)`.
    fn qf_terminal(cost: &QuadraticCost, c: &[f64]) -> TerminalValue {
        let (n, qf, goal) = (cost.state_dim(), cost.qf(), cost.goal());
        let d: Vec<f64> = c.iter().zip(goal).map(|(a, b)| a - b).collect();
        let g: Vec<f64> = (0..n)
            .map(|i| 2.0 * (0..n).map(|j| qf[i * n + j] * d[j]).sum::<f64>())
            .collect();
        let v = 0.5 * d.iter().zip(&g).map(|(a, b)| a * b).sum::<f64>();
        let h: Vec<f64> = qf.iter().map(|w| 2.0 * w).collect();
        TerminalValue::new(v, g, &h, c.to_vec()).unwrap()
    }

    #[test]
    fn the_qf_term_as_a_terminal_value_gives_the_default_solve() {
        let p = problem(0.5);
        let (x0, u0) = ([1.0, -0.3], [0.1; 40]);
        let plain = p.solve(&mut DoubleIntegrator, &x0, &u0, false).unwrap();
        let at_goal = qf_terminal(p.cost(), p.cost().goal());
        let with = SolveOptions {
            terminal: Some(&at_goal),
            ..Default::default()
        };
        let same = p
            .solve_with(&mut DoubleIntegrator, &x0, &u0, &with)
            .unwrap();
        assert_eq!(
            (&same.us, &same.xs, &same.gains, &same.cost_history),
            (&plain.us, &plain.xs, &plain.gains, &plain.cost_history)
        );
        let off = qf_terminal(p.cost(), &[0.7, -1.2]);
        let with = SolveOptions {
            terminal: Some(&off),
            ..Default::default()
        };
        let near = p
            .solve_with(&mut DoubleIntegrator, &x0, &u0, &with)
            .unwrap();
        for (a, b) in near.us.iter().zip(&plain.us) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        assert!((near.cost - plain.cost).abs() < 1e-9 * plain.cost);
    }

    #[test]
    fn the_total_costs_terminal_term_has_the_values_derivatives() {
        let cost = problem(1.0).cost().clone();
        let h = [3.0, 0.5, 0.5, 1.5];
        let terminal = TerminalValue::new(0.25, vec![-1.0, 2.0], &h, vec![0.4, -0.2]).unwrap();
        let (mut xs, us) = (vec![1.0, 0.5, 0.3, -0.7, -0.2, 0.9], [0.2, -0.1]);
        let x_h = xs[4..].to_vec();
        let (vx, vxx) = terminal.derivatives(&x_h).unwrap();
        let step = 1e-4;
        let mut at = |i: usize, delta: f64| {
            xs[4 + i] = x_h[i] + delta;
            let j = cost.total_with(&xs, &us, Some(&terminal)).unwrap();
            xs[4 + i] = x_h[i];
            j
        };
        for i in 0..2 {
            let (up, down, mid) = (at(i, step), at(i, -step), at(i, 0.0));
            let slope = (up - down) / (2.0 * step);
            let curvature = (up - 2.0 * mid + down) / (step * step);
            assert!(
                (slope - vx[i]).abs() < 1e-7,
                "V_x[{i}]: {slope} vs {}",
                vx[i]
            );
            assert!(
                (curvature - vxx[3 * i]).abs() < 1e-4,
                "V_xx[{i}{i}]: {curvature}"
            );
        }
        let running = cost.total(&xs, &us).unwrap() - 100.0 * (x_h[0].powi(2) + x_h[1].powi(2));
        let d = [x_h[0] - 0.4, x_h[1] + 0.2];
        let quadratic = h[0] * d[0] * d[0] + 2.0 * h[1] * d[0] * d[1] + h[3] * d[1] * d[1];
        let expected = running + 0.25 - d[0] + 2.0 * d[1] + 0.5 * quadratic;
        let total = cost.total_with(&xs, &us, Some(&terminal)).unwrap();
        assert!((total - expected).abs() < 1e-12 * expected.abs().max(1.0));
    }

    #[test]
    fn bad_terminal_values_are_invalid_arguments() {
        let eye = [1.0, 0.0, 0.0, 1.0];
        let bad = [
            TerminalValue::new(0.0, vec![0.0, 0.0], &eye, vec![]),
            TerminalValue::new(0.0, vec![0.0], &eye, vec![0.0, 0.0]),
            TerminalValue::new(0.0, vec![0.0, 0.0], &eye[..3], vec![0.0, 0.0]),
            TerminalValue::new(f64::NAN, vec![0.0, 0.0], &eye, vec![0.0, 0.0]),
            TerminalValue::new(0.0, vec![f64::INFINITY, 0.0], &eye, vec![0.0, 0.0]),
            TerminalValue::new(
                0.0,
                vec![0.0, 0.0],
                &[1.0, f64::NAN, 0.0, 1.0],
                vec![0.0, 0.0],
            ),
            TerminalValue::new(0.0, vec![0.0, 0.0], &eye, vec![0.0, f64::NAN]),
            TerminalValue::new(0.0, vec![0.0, 0.0], &[1.0, 1e-3, 0.0, 1.0], vec![0.0, 0.0]),
        ];
        for result in bad {
            assert!(
                matches!(result, Err(Error::InvalidArgument(_))),
                "{result:?}"
            );
        }
        let three = TerminalValue::new(0.0, vec![0.0; 3], &[0.0; 9], vec![0.0; 3]).unwrap();
        let options = SolveOptions {
            terminal: Some(&three),
            ..Default::default()
        };
        let result =
            problem(1.0).solve_with(&mut DoubleIntegrator, &[1.0, 0.0], &[0.0; 5], &options);
        assert!(
            matches!(result, Err(Error::InvalidArgument(_))),
            "{result:?}"
        );
        assert!(matches!(three.value(&[0.0, 0.0]), Err(Error::Shape(_))));
    }
}
