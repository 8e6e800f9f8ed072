//! The box-constrained quadratic program of control-limited DDP
//!
//! ```text
//! min_x  1/2 x'Hx + g'x      subject to  lower <= x <= upper
//! ```
//!
//! solved by the projected-Newton method of Tassa, Mansard & Todorov, "Control-Limited
//! Differential Dynamic Programming" (ICRA 2014), Algorithm 3. Each iteration splits the
//! variables into *clamped* ones (at a bound with the gradient pushing outwards) and *free*
//! ones, takes a Newton step on the free subspace with the Cholesky factor of `H_ff`, and
//! backtracks along the projected arc with an Armijo test. The factor of the final free block
//! is kept, so that the iLQR gains `K_f = -H_ff^-1 Q_ux,f` cost one more triangular solve.
//!
//! Matrices are flat, row-major `m x m` slices.

use crate::dense::{chol_solve, chol_solve_rows, cholesky_in_place};
use crate::error::{Error, Result, buffer_len, ensure_finite, ensure_len};

/// Tolerances of [`BoxQp::solve`].
///
/// Without iterations the solver only projects its start onto the box, which is an answer
/// only if that point already solves the QP; options under which the line search may not
/// end are refused:
///
/// ```
/// use mbilqr_core::{BoxQp, BoxQpOptions, BoxQpStatus, Error};
/// let mut qp = BoxQp::new(2, BoxQpOptions { max_iter: 0, ..Default::default() }).unwrap();
/// let (h, g, mut x) = ([1.0, 0.0, 0.0, 1.0], [-3.0, 0.0], [0.0; 2]);
/// let status = qp.solve(&h, &g, &[-1.0; 2], &[1.0; 2], Some(&[3.0, 0.0]), &mut x).unwrap();
/// assert_eq!((status, x), (BoxQpStatus::MaxIterations, [1.0, 0.0]));
/// let gave_up = qp.solve(&h, &g, &[-1.0; 2], &[1.0; 2], Some(&[-1.0, 0.5]), &mut x);
/// assert!(matches!(gave_up, Err(Error::NoConvergence(_))));
/// assert!(BoxQp::new(2, BoxQpOptions { step_dec: 1.0, ..Default::default() }).is_err());
/// ```
#[derive(Debug, Clone, Copy)]
pub struct BoxQpOptions {
    /// The most projected-Newton iterations.
    pub max_iter: usize,
    /// Stop when the free gradient norm falls below this.
    pub min_grad: f64,
    /// Stop when an iteration improves the objective by less than this, relatively.
    pub min_rel_improve: f64,
    /// The backtracking factor of the line search.
    pub step_dec: f64,
    /// Give up the line search below this step.
    pub min_step: f64,
    /// The Armijo constant: accept when the decrease is at least this share of the predicted.
    pub armijo: f64,
}

impl BoxQpOptions {
    /// Checks `0 < step_dec < 1`, `min_step > 0`, `0 <= armijo < 1` and non-negative
    /// tolerances ([`Error::InvalidArgument`] otherwise), so that the line search ends.
    fn validate(&self) -> Result<()> {
        let ok = self.step_dec > 0.0
            && self.step_dec < 1.0
            && self.min_step > 0.0
            && self.armijo >= 0.0
            && self.armijo < 1.0
            && self.min_grad >= 0.0
            && self.min_rel_improve >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(
                "box-QP options need 0 < step_dec < 1, min_step > 0, 0 <= armijo < 1 and tolerances >= 0".into(),
            ))
        }
    }
}

impl Default for BoxQpOptions {
    fn default() -> Self {
        Self {
            max_iter: 100,
            min_grad: 1e-8,
            min_rel_improve: 1e-8,
            step_dec: 0.6,
            min_step: 1e-22,
            armijo: 0.1,
        }
    }
}

/// Why [`BoxQp::solve`] stopped (every status leaves a feasible `x`).
///
/// With `H = I`, the minimizer `-g = (5, -5)` lies outside the box `[-1, 1]²`, and both
/// variables end clamped; `-g = (0.5, 0.25)` lies inside, and one Newton step reaches it:
///
/// ```
/// use mbilqr_core::{BoxQp, BoxQpOptions, BoxQpStatus};
/// let mut qp = BoxQp::new(2, BoxQpOptions::default()).unwrap();
/// let (h, lower, upper, mut x) = ([1.0, 0.0, 0.0, 1.0], [-1.0; 2], [1.0; 2], [0.0; 2]);
/// let status = qp.solve(&h, &[-5.0, 5.0], &lower, &upper, None, &mut x).unwrap();
/// assert_eq!((status, x), (BoxQpStatus::AllClamped, [1.0, -1.0]));
/// let status = qp.solve(&h, &[-0.5, -0.25], &lower, &upper, None, &mut x).unwrap();
/// assert_eq!((status, x), (BoxQpStatus::SmallGradient, [0.5, 0.25]));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxQpStatus {
    /// The Newton direction was not a descent direction.
    NoDescent,
    /// The iteration limit was reached.
    MaxIterations,
    /// The line search step fell below `min_step`.
    StepTooSmall,
    /// The relative improvement fell below `min_rel_improve`.
    SmallImprovement,
    /// The free gradient norm fell below `min_grad`.
    SmallGradient,
    /// Every variable is clamped.
    AllClamped,
}

/// A reusable box-QP solver for `m` variables; it allocates only in [`BoxQp::new`].
///
/// In one dimension the minimizer of `1/2 h x² + g x` on `[l, u]` is `clip(-g/h, l, u)`:
///
/// ```
/// use mbilqr_core::{BoxQp, BoxQpOptions};
/// let mut qp = BoxQp::new(2, BoxQpOptions::default()).unwrap();
/// let mut x = [0.0, 0.0];
/// qp.solve(&[2.0, 0.0, 0.0, 1.0], &[-1.0, -3.0], &[-1.0, -1.0], &[1.0, 1.0], None, &mut x).unwrap();
/// assert!((x[0] - 0.5).abs() < 1e-12 && x[1] == 1.0);
/// assert_eq!(qp.free(), &[true, false]);
/// assert!(qp.solve(&[1.0; 4], &[0.0; 2], &[1.0, 1.0], &[0.0, 0.0], None, &mut x).is_err(), "lower > upper");
/// ```
#[derive(Debug, Clone)]
pub struct BoxQp {
    m: usize,
    options: BoxQpOptions,
    free: Vec<bool>,
    free_idx: Vec<usize>,
    chol: Vec<f64>,
    grad: Vec<f64>,
    search: Vec<f64>,
    trial: Vec<f64>,
    rhs: Vec<f64>,
}

impl BoxQp {
    /// A solver for QPs of dimension `m`.
    ///
    /// Errors: options under which the line search may not end, or an `m` too large for its
    /// `m x m` workspace ([`Error::InvalidArgument`]).
    pub fn new(m: usize, options: BoxQpOptions) -> Result<Self> {
        options.validate()?;
        buffer_len("the box-QP workspace", &[m, m])?;
        Ok(Self {
            m,
            options,
            free: vec![true; m],
            free_idx: Vec::with_capacity(m),
            chol: vec![0.0; m * m],
            grad: vec![0.0; m],
            search: vec![0.0; m],
            trial: vec![0.0; m],
            rhs: vec![0.0; m],
        })
    }

    /// The dimension `m`.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// Minimises `1/2 x'Hx + g'x` over `lower <= x <= upper`, starting from `start` (zeros
    /// when `None`) clamped to the box, and writes the solution into `x`.
    ///
    /// It returns only a solution: whatever the status, `x` passes the optimality test
    /// [`kkt_residual`]` <= KKT_TOL` (the gradient `∇ = g + Hx` vanishes on the free
    /// variables and points outwards at the bounds, relative to `max(1, |g|_∞, n |H|_∞ |x|_∞)`);
    /// when the iteration gives
    /// up before that (too many iterations, a step that underflows, an objective that
    /// overflows for huge gradients, a near-singular `H`), the call fails with
    /// [`Error::NoConvergence`] rather than return its start point as if it were the answer.
    ///
    /// Errors: lengths other than `m x m` and `m` ([`Error::Shape`]), a non-finite `H`, `g`
    /// or `start` ([`Error::NonFinite`]), bounds rejected by [`check_box`]
    /// ([`Error::InvalidArgument`]), an `H` that is not symmetric up to `1e-10 |H|_max` or
    /// whose free block `H_ff` has no Cholesky factor ([`Error::NotPositiveDefinite`]), and
    /// [`Error::NoConvergence`] as above.
    pub fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lower: &[f64],
        upper: &[f64],
        start: Option<&[f64]>,
        x: &mut [f64],
    ) -> Result<BoxQpStatus> {
        let m = self.m;
        ensure_len("H", h, m * m)?;
        for (what, v) in [("g", g), ("lower", lower), ("upper", upper), ("x", &*x)] {
            ensure_len(what, v, m)?;
        }
        if let Some(start) = start {
            ensure_len("the start", start, m)?;
            ensure_finite("the start", start)?;
        }
        for (what, v) in [("H", h), ("g", g)] {
            ensure_finite(what, v)?;
        }
        check_box("the box-QP bounds", lower, upper)?;
        check_symmetric(h, m)?;
        match start {
            Some(start) => x.copy_from_slice(start),
            None => x.fill(0.0),
        }
        let status = self.solve_checked(h, g, lower, upper, x)?;
        let residual = kkt_residual(h, g, lower, upper, x);
        if residual <= KKT_TOL {
            Ok(status)
        } else {
            Err(Error::NoConvergence(format!(
                "the box QP stopped ({status:?}) at a point that is not a solution \
                 (relative KKT residual {residual:e} > {KKT_TOL:e})"
            )))
        }
    }

    /// [`BoxQp::solve`] on inputs of the right lengths with `lower <= upper` (the backward
    /// pass's own calls, which must keep reporting a NaN Hessian as not positive definite).
    pub(crate) fn solve_checked(
        &mut self,
        h: &[f64],
        g: &[f64],
        lower: &[f64],
        upper: &[f64],
        x: &mut [f64],
    ) -> Result<BoxQpStatus> {
        let m = self.m;
        if m == 1 {
            return self.solve_scalar(h[0], g[0], lower[0], upper[0], x);
        }
        for i in 0..m {
            x[i] = x[i].clamp(lower[i], upper[i]);
        }
        let mut value = objective(h, g, x);
        let mut old_value = value;
        let mut factored = false;
        for iter in 0..self.options.max_iter {
            if iter > 0 && old_value - value < self.options.min_rel_improve * old_value.abs() {
                return Ok(BoxQpStatus::SmallImprovement);
            }
            old_value = value;
            gradient(h, g, x, &mut self.grad);
            let changed = self.update_free_set(x, lower, upper);
            if self.free_idx.is_empty() {
                return Ok(BoxQpStatus::AllClamped);
            }
            if changed || !factored {
                self.factor(h)?;
                factored = true;
            }
            let gnorm = self
                .free_idx
                .iter()
                .map(|&i| self.grad[i] * self.grad[i])
                .sum::<f64>()
                .sqrt();
            if gnorm < self.options.min_grad {
                return Ok(BoxQpStatus::SmallGradient);
            }
            let sdotg = self.newton_direction(h, g, x);
            if sdotg >= 0.0 {
                return Ok(BoxQpStatus::NoDescent);
            }
            match self.line_search(h, g, lower, upper, x, value, sdotg) {
                Some(v) => value = v,
                None => return Ok(BoxQpStatus::StepTooSmall),
            }
        }
        Ok(BoxQpStatus::MaxIterations)
    }

    /// The one-variable case in closed form: `x = clip(-g/h, lower, upper)`, clamped when the
    /// clip is active (then the gradient `g + h x` points out of the box).
    fn solve_scalar(
        &mut self,
        h: f64,
        g: f64,
        lower: f64,
        upper: f64,
        x: &mut [f64],
    ) -> Result<BoxQpStatus> {
        if !(h > 0.0) {
            return Err(Error::NotPositiveDefinite("the box-QP Hessian".into()));
        }
        let newton = -g / h;
        x[0] = newton.clamp(lower, upper);
        let clamped = x[0] != newton;
        self.free[0] = !clamped;
        self.free_idx.clear();
        if clamped {
            return Ok(BoxQpStatus::AllClamped);
        }
        self.free_idx.push(0);
        self.chol[0] = h.sqrt();
        Ok(BoxQpStatus::SmallGradient)
    }

    /// `free[i]` is false for variables clamped at the solution of the last [`BoxQp::solve`].
    pub fn free(&self) -> &[bool] {
        &self.free
    }

    /// Overwrites `rhs` (one value per free variable, in index order) with `H_ff^-1 rhs`,
    /// using the factor of the last successful [`BoxQp::solve`].
    ///
    /// Errors: a length other than the number of free variables ([`Error::Shape`]).
    pub fn solve_free(&self, rhs: &mut [f64]) -> Result<()> {
        ensure_len("the free right-hand side", rhs, self.free_idx.len())?;
        self.solve_free_checked(rhs);
        Ok(())
    }

    /// [`BoxQp::solve_free`] for a `rhs` of the right length.
    pub(crate) fn solve_free_checked(&self, rhs: &mut [f64]) {
        chol_solve(&self.chol, self.free_idx.len(), rhs);
    }

    /// [`BoxQp::solve_free_checked`] for `cols` right-hand sides at once: `rhs` holds one row of
    /// `cols` values per free variable, in index order (row-major), overwritten with
    /// `H_ff^-1 rhs`.
    #[inline(always)]
    pub(crate) fn solve_free_rows_checked(&self, rhs: &mut [f64], cols: usize) {
        chol_solve_rows(&self.chol, self.free_idx.len(), rhs, cols);
    }

    /// Marks `i` clamped when `x_i` sits at a bound and the gradient points out of the box;
    /// returns whether the free set changed.
    fn update_free_set(&mut self, x: &[f64], lower: &[f64], upper: &[f64]) -> bool {
        let mut changed = false;
        self.free_idx.clear();
        for i in 0..self.m {
            let clamped = (x[i] == lower[i] && self.grad[i] > 0.0)
                || (x[i] == upper[i] && self.grad[i] < 0.0);
            changed |= self.free[i] == clamped;
            self.free[i] = !clamped;
            if !clamped {
                self.free_idx.push(i);
            }
        }
        changed
    }

    /// Cholesky-factors the free block `H_ff` into `self.chol`.
    fn factor(&mut self, h: &[f64]) -> Result<()> {
        let nf = self.free_idx.len();
        for (a, &i) in self.free_idx.iter().enumerate() {
            for (b, &j) in self.free_idx.iter().enumerate() {
                self.chol[a * nf + b] = h[i * self.m + j];
            }
        }
        if cholesky_in_place(&mut self.chol[..nf * nf], nf) {
            Ok(())
        } else {
            Err(Error::NotPositiveDefinite(
                "the free block of the box-QP Hessian".into(),
            ))
        }
    }

    /// The projected Newton direction `s_f = -H_ff^-1 (g + H x_c)_f - x_f`, `s_c = 0` (x_c is x
    /// with its free entries zeroed); returns `s' grad`.
    fn newton_direction(&mut self, h: &[f64], g: &[f64], x: &[f64]) -> f64 {
        let m = self.m;
        let nf = self.free_idx.len();
        for (a, &i) in self.free_idx.iter().enumerate() {
            let clamped_part: f64 = (0..m)
                .filter(|&j| !self.free[j])
                .map(|j| h[i * m + j] * x[j])
                .sum();
            self.rhs[a] = g[i] + clamped_part;
        }
        chol_solve(&self.chol, nf, &mut self.rhs[..nf]);
        self.search.fill(0.0);
        for (a, &i) in self.free_idx.iter().enumerate() {
            self.search[i] = -self.rhs[a] - x[i];
        }
        self.search
            .iter()
            .zip(&self.grad)
            .map(|(s, gr)| s * gr)
            .sum()
    }

    /// Backtracks `x + step * s`, projected on the box, until the Armijo test passes; updates
    /// `x` and returns the new objective, or `None` when the step underflows.
    #[allow(clippy::too_many_arguments)]
    fn line_search(
        &mut self,
        h: &[f64],
        g: &[f64],
        lower: &[f64],
        upper: &[f64],
        x: &mut [f64],
        value: f64,
        sdotg: f64,
    ) -> Option<f64> {
        let mut step = 1.0;
        loop {
            for i in 0..self.m {
                self.trial[i] = (x[i] + step * self.search[i]).clamp(lower[i], upper[i]);
            }
            let trial_value = objective(h, g, &self.trial);
            if (trial_value - value) / (step * sdotg) >= self.options.armijo {
                x.copy_from_slice(&self.trial);
                return Some(trial_value);
            }
            step *= self.options.step_dec;
            if step < self.options.min_step {
                return None;
            }
        }
    }
}

/// The largest relative KKT residual [`BoxQp::solve`] accepts.
pub const KKT_TOL: f64 = 1e-6;

/// The relative optimality residual of `x` for the box QP, in units of the gradient
/// `∇ = g + Hx`: `max_i r_i / max(1, |g|_∞, n |H|_∞ |x|_∞)` with `r_i = |∇_i|` where
/// `l_i < x_i < u_i`, `max(-∇_i, 0)` at `x_i = l_i` and `max(∇_i, 0)` at `x_i = u_i`; zero
/// exactly at a KKT point (a zero gradient on free variables, an outward one at a bound),
/// NaN when the gradient is.
///
/// ```
/// use mbilqr_core::boxqp::kkt_residual;
/// let (h, g) = ([1.0, 0.0, 0.0, 1.0], [-5.0, 0.5]);
/// assert_eq!(kkt_residual(&h, &g, &[-1.0; 2], &[1.0; 2], &[1.0, -0.5]), 0.0);
/// assert_eq!(kkt_residual(&h, &g, &[-1.0; 2], &[1.0; 2], &[0.0, 0.0]), 1.0);
/// ```
pub fn kkt_residual(h: &[f64], g: &[f64], lower: &[f64], upper: &[f64], x: &[f64]) -> f64 {
    kkt_residual_with(h, g, lower, upper, x, &mut vec![0.0; x.len()])
}

/// [`kkt_residual`] with the gradient's buffer `grad` (`m`) given, allocating nothing.
pub(crate) fn kkt_residual_with(
    h: &[f64],
    g: &[f64],
    lower: &[f64],
    upper: &[f64],
    x: &[f64],
    grad: &mut [f64],
) -> f64 {
    gradient(h, g, x, grad);
    let amax = |v: &[f64]| v.iter().fold(0.0, |a: f64, b| a.max(b.abs()));
    let scale = amax(g).max(amax(h) * amax(x) * x.len() as f64).max(1.0);
    let violation = |i: usize| {
        let d = grad[i];
        if d.is_nan() {
            f64::NAN
        } else if x[i] <= lower[i] {
            (-d).max(0.0)
        } else if x[i] >= upper[i] {
            d.max(0.0)
        } else {
            d.abs()
        }
    };
    let worst = (0..x.len()).map(violation).fold(0.0, |a: f64, b| {
        if a.is_nan() || b.is_nan() {
            f64::NAN
        } else {
            a.max(b)
        }
    });
    worst / scale
}

/// Checks box bounds: `lower_i <= upper_i` with no NaN, no `lower_i = +inf` and no
/// `upper_i = -inf` (such a box holds no real number, `lower = upper = inf` included);
/// `lower_i = -inf` and `upper_i = +inf` mean unbounded ([`Error::InvalidArgument`] naming
/// `what` and the first bad index).
///
/// ```
/// use mbilqr_core::boxqp::check_box;
/// let inf = f64::INFINITY;
/// assert!(check_box("u", &[-inf, 0.0], &[inf, 0.0]).is_ok());
/// for (lo, hi) in [(1.0, 0.0), (f64::NAN, 1.0), (inf, inf), (-inf, -inf)] {
///     assert!(check_box("u", &[lo], &[hi]).is_err());
/// }
/// ```
pub fn check_box(what: &str, lower: &[f64], upper: &[f64]) -> Result<()> {
    let bad = lower
        .iter()
        .zip(upper)
        .position(|(&l, &u)| !(l <= u && l < f64::INFINITY && u > f64::NEG_INFINITY));
    match bad {
        None => Ok(()),
        Some(i) => Err(Error::InvalidArgument(format!(
            "{what} need lower <= upper, without NaN, lower < inf and upper > -inf \
             (index {i}: lower = {}, upper = {})",
            lower[i], upper[i]
        ))),
    }
}

/// Checks that the `m x m` Hessian `h` is symmetric up to `1e-10 max(1, |h|_max)`, the
/// tolerance of the DARE's weights ([`Error::NotPositiveDefinite`] "must be symmetric").
fn check_symmetric(h: &[f64], m: usize) -> Result<()> {
    let scale = h.iter().fold(1.0, |a: f64, b| a.max(b.abs()));
    let asym = (0..m)
        .flat_map(|i| (0..i).map(move |j| (i, j)))
        .map(|(i, j)| (h[i * m + j] - h[j * m + i]).abs())
        .fold(0.0, f64::max);
    if asym <= 1e-10 * scale {
        Ok(())
    } else {
        Err(Error::NotPositiveDefinite(format!(
            "the box-QP Hessian must be symmetric (|H - H'|_max = {asym:e})"
        )))
    }
}

/// `1/2 x'Hx + g'x`.
fn objective(h: &[f64], g: &[f64], x: &[f64]) -> f64 {
    let m = x.len();
    (0..m)
        .map(|i| x[i] * (g[i] + 0.5 * (0..m).map(|j| h[i * m + j] * x[j]).sum::<f64>()))
        .sum()
}

/// `grad = g + Hx`.
fn gradient(h: &[f64], g: &[f64], x: &[f64], grad: &mut [f64]) {
    let m = x.len();
    for i in 0..m {
        grad[i] = g[i] + (0..m).map(|j| h[i * m + j] * x[j]).sum::<f64>();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random SPD `m x m` Hessian, a gradient and a box.
    fn arb_qp() -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> {
        (1usize..=6).prop_flat_map(|m| {
            (
                Just(m),
                proptest::collection::vec(-1.0f64..1.0, m * m),
                proptest::collection::vec(-5.0f64..5.0, m),
                proptest::collection::vec(0.05f64..2.0, m),
                proptest::collection::vec(0.05f64..2.0, m),
            )
                .prop_map(|(m, l, g, lo, hi)| {
                    let mut h = vec![0.0; m * m];
                    for i in 0..m {
                        for j in 0..m {
                            h[i * m + j] = (0..m).map(|k| l[i * m + k] * l[j * m + k]).sum::<f64>();
                        }
                        h[i * m + i] += 0.1;
                    }
                    (m, h, g, lo.iter().map(|v| -v).collect(), hi)
                })
        })
    }

    proptest! {
        /// The solution is feasible and satisfies the KKT conditions: zero gradient on free
        /// variables, an outward gradient on variables at a bound.
        #[test]
        fn solution_satisfies_kkt((m, h, g, lower, upper) in arb_qp()) {
            let mut qp = BoxQp::new(m, BoxQpOptions::default()).unwrap();
            let mut x = vec![0.0; m];
            qp.solve(&h, &g, &lower, &upper, None, &mut x).unwrap();
            let mut grad = vec![0.0; m];
            gradient(&h, &g, &x, &mut grad);
            let scale = 1e-6 * (1.0 + g.iter().map(|v| v.abs()).fold(0.0, f64::max));
            for i in 0..m {
                prop_assert!(lower[i] <= x[i] && x[i] <= upper[i]);
                if x[i] > lower[i] && x[i] < upper[i] {
                    prop_assert!(grad[i].abs() <= scale, "free grad {} at {}", grad[i], i);
                } else if x[i] == lower[i] {
                    prop_assert!(grad[i] >= -scale);
                } else {
                    prop_assert!(grad[i] <= scale);
                }
            }
        }

        /// Without active bounds, the result is the Newton point `-H^-1 g`.
        #[test]
        fn unconstrained_matches_newton((m, h, g, _lo, _hi) in arb_qp()) {
            let inf = vec![f64::INFINITY; m];
            let ninf = vec![f64::NEG_INFINITY; m];
            let mut qp = BoxQp::new(m, BoxQpOptions::default()).unwrap();
            let mut x = vec![0.0; m];
            qp.solve(&h, &g, &ninf, &inf, None, &mut x).unwrap();
            let mut l = h.clone();
            prop_assert!(cholesky_in_place(&mut l, m));
            let mut newton: Vec<f64> = g.iter().map(|v| -v).collect();
            chol_solve(&l, m, &mut newton);
            for i in 0..m {
                prop_assert!((x[i] - newton[i]).abs() <= 1e-8 * (1.0 + newton[i].abs()));
            }
        }
    }

    #[test]
    fn indefinite_free_block_is_reported() {
        let h = [1.0, 0.0, 0.0, -1.0];
        let mut qp = BoxQp::new(2, BoxQpOptions::default()).unwrap();
        let mut x = [0.0, 0.0];
        let err = qp
            .solve(&h, &[1.0, 1.0], &[-1.0, -1.0], &[1.0, 1.0], None, &mut x)
            .unwrap_err();
        assert!(matches!(err, Error::NotPositiveDefinite(_)));
    }
}
