//! The batched discrete-time dynamics interface `x_{k+1} = f(x_k, u_k)` that iLQR runs on.
//!
//! Calls are per trajectory, not per step, so that a model behind a slow boundary (MuJoCo from
//! Python) pays the crossing once per rollout or linearization. Arrays are flat and row-major:
//! `xs` is (H+1) x n, `us` is H x m, `a` is H x n x n and `b` is H x n x m.

use crate::error::{Error, Result};

/// A discrete-time model `x_{k+1} = f(x_k, u_k)` with batched rollouts and linearizations.
///
/// The integrator `x' = x + u` from `x_0 = 1` over one step, with `Q = R = Qf = 1`: the cost
/// `1 + u² + (1 + u)²` is least at `u = -1/2`, where it is `3/2`:
///
/// ```
/// use mbilqr_core::{Dynamics, Ilqr, IlqrOptions, QuadraticCost, Result};
/// struct Integrator;
/// impl Dynamics for Integrator {
///     fn state_dim(&self) -> usize { 1 }
///     fn control_dim(&self) -> usize { 1 }
///     fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
///         xs[0] = x0[0];
///         for (k, u) in us.iter().enumerate() { xs[k + 1] = xs[k] + u; }
///         Ok(())
///     }
///     fn linearize(&mut self, _: &[f64], _: &[f64], a: &mut [f64], b: &mut [f64]) -> Result<()> {
///         a.fill(1.0);
///         b.fill(1.0);
///         Ok(())
///     }
/// }
/// let cost = QuadraticCost::new(&[1.0], &[1.0], &[1.0], vec![0.0], None).unwrap();
/// let ilqr = Ilqr::new(cost, None, None, IlqrOptions::default()).unwrap();
/// let sol = ilqr.solve(&mut Integrator, &[1.0], &[0.0], false).unwrap();
/// assert!(sol.converged && (sol.us[0] + 0.5).abs() < 1e-6 && (sol.cost - 1.5).abs() < 1e-9);
/// ```
pub trait Dynamics {
    /// The state dimension `n`.
    fn state_dim(&self) -> usize;

    /// The control dimension `m`.
    fn control_dim(&self) -> usize;

    /// Open-loop rollout: `xs[0] = x0` and `xs[k+1] = f(xs[k], us[k])` for `k < H`.
    fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()>;

    /// Jacobians along a trajectory: `a[k] = df/dx` and `b[k] = df/du` at `(xs[k], us[k])`.
    fn linearize(&mut self, xs: &[f64], us: &[f64], a: &mut [f64], b: &mut [f64]) -> Result<()>;

    /// Closed-loop rollout under `policy`: `us[k] = policy(k, xs[k])` and
    /// `xs[k+1] = f(xs[k], us[k])`.
    ///
    /// `None` (the default) means the model can only replay fixed control sequences; the solver
    /// then propagates the policy through the linearization and replays the result with
    /// [`Dynamics::rollout`].
    fn rollout_policy(
        &mut self,
        _x0: &[f64],
        _policy: &AffinePolicy<'_>,
        _xs: &mut [f64],
        _us: &mut [f64],
    ) -> Option<Result<()>> {
        None
    }
}

/// The iLQR update law `u_k = clip(ū_k + α k_k + K_k (x - x̄_k), lower, upper)` around a
/// nominal trajectory `(x̄, ū)`, with feed-forward `k` and gains `K` (row-major, H x m x n).
///
/// With `ū_0 = 0.1`, `k_0 = 0.2`, `K_0 = -0.5`, `x̄_0 = 1` and `α = 1/2`, the state 3 gets
/// `0.1 + 0.1 - 0.5 (3 - 1) = -0.8`, and the state 5 gets `-1.8`, clipped to -1:
///
/// ```
/// use mbilqr_core::AffinePolicy;
/// let policy = AffinePolicy { xs: &[1.0, 0.0], us: &[0.1], kff: &[0.2], gains: &[-0.5],
///     alpha: 0.5, lower: &[-1.0], upper: &[1.0] };
/// let mut u = [0.0];
/// policy.control(0, &[3.0], &mut u).unwrap();
/// assert!((u[0] + 0.8).abs() < 1e-15);
/// policy.control(0, &[5.0], &mut u).unwrap();
/// assert_eq!((u, policy.horizon()), ([-1.0], 1));
/// assert!(policy.control(1, &[5.0], &mut u).is_err(), "no step 1");
/// ```
#[derive(Debug, Clone, Copy)]
pub struct AffinePolicy<'a> {
    /// The nominal states x̄, (H+1) x n.
    pub xs: &'a [f64],
    /// The nominal controls ū, H x m.
    pub us: &'a [f64],
    /// The feed-forward terms k, H x m.
    pub kff: &'a [f64],
    /// The feedback gains K, H x m x n.
    pub gains: &'a [f64],
    /// The step size α.
    pub alpha: f64,
    /// The lower control bound (m).
    pub lower: &'a [f64],
    /// The upper control bound (m).
    pub upper: &'a [f64],
}

impl AffinePolicy<'_> {
    /// The horizon `H = len(us) / m` (0 without controls).
    pub fn horizon(&self) -> usize {
        self.us.len().checked_div(self.lower.len()).unwrap_or(0)
    }

    /// Writes `u = clip(ū_k + α k_k + K_k (x - x̄_k))` into `u` (m).
    ///
    /// Errors: `k >= H`, or `x`, `u` and the policy's arrays of lengths that do not fit
    /// `n = len(x)`, `m = len(u)` ([`Error::Shape`]); a bound pair with `lower > upper` or NaN
    /// ([`Error::InvalidArgument`]).
    pub fn control(&self, k: usize, x: &[f64], u: &mut [f64]) -> Result<()> {
        let (n, m) = (x.len(), u.len());
        let shape = || Error::Shape(format!("the policy has no step {k} for n = {n}, m = {m}"));
        let x_nom = self.xs.get(k * n..(k + 1) * n).ok_or_else(shape)?;
        let u_nom = self.us.get(k * m..(k + 1) * m).ok_or_else(shape)?;
        let kff = self.kff.get(k * m..(k + 1) * m).ok_or_else(shape)?;
        let gains = self
            .gains
            .get(k * m * n..(k + 1) * m * n)
            .ok_or_else(shape)?;
        if self.lower.len() != m || self.upper.len() != m || k >= self.horizon() {
            return Err(shape());
        }
        for (i, ui) in u.iter_mut().enumerate() {
            let (lo, hi) = (self.lower[i], self.upper[i]);
            if !(lo <= hi) {
                return Err(Error::InvalidArgument(format!(
                    "control bound {i}: need lower <= upper, without NaN"
                )));
            }
            let row = &gains[i * n..(i + 1) * n];
            let feedback: f64 = row
                .iter()
                .zip(x.iter().zip(x_nom))
                .map(|(g, (a, b))| g * (a - b))
                .sum();
            let raw = u_nom[i] + self.alpha * kff[i] + feedback;
            *ui = raw.clamp(lo, hi);
        }
        Ok(())
    }
}

/// A model of `N` states and one control whose step is `step(x, u, next)`: the loops of
/// [`Dynamics::rollout`], [`Dynamics::linearize`] and [`Dynamics::rollout_policy`] over a
/// trajectory, shared by the analytic models. `NN = N * N`.
pub(crate) trait SingleControlStep<const N: usize, const NN: usize> {
    /// One step `next = f(x, u)`.
    fn step_one(&self, x: &[f64; N], u: f64, next: &mut [f64; N]);

    /// `A = df/dx` (row-major) and `B = df/du` at `(x, u)`.
    fn jacobian_one(&self, x: &[f64; N], u: f64, a: &mut [f64; NN], b: &mut [f64; N]);

    /// [`Dynamics::rollout`]: `xs[0] = x0`, `xs[k+1] = f(xs[k], us[k])`.
    fn rollout_steps(&self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
        crate::error::ensure_len("x0", x0, N)?;
        crate::error::ensure_len("X", xs, N * (us.len() + 1))?;
        xs[..N].copy_from_slice(x0);
        let (states, _) = xs.as_chunks_mut::<N>();
        for (k, &u) in us.iter().enumerate() {
            let (cur, next) = states[k..k + 2].split_at_mut(1);
            self.step_one(&cur[0], u, &mut next[0]);
        }
        Ok(())
    }

    /// [`Dynamics::linearize`]: the Jacobians at every step of `(xs, us)`.
    fn linearize_steps(&self, xs: &[f64], us: &[f64], a: &mut [f64], b: &mut [f64]) -> Result<()> {
        let h = us.len();
        crate::error::ensure_len("X", xs, N * (h + 1))?;
        crate::error::ensure_len("A", a, NN * h)?;
        crate::error::ensure_len("B", b, N * h)?;
        let states = xs.as_chunks::<N>().0.iter();
        let jacobians = a.as_chunks_mut::<NN>().0.iter_mut();
        let inputs = b.as_chunks_mut::<N>().0.iter_mut();
        for (((x, &u), a), b) in states.zip(us).zip(jacobians).zip(inputs) {
            self.jacobian_one(x, u, a, b);
        }
        Ok(())
    }

    /// [`Dynamics::rollout_policy`]: `us[k] = policy(k, xs[k])`, `xs[k+1] = f(xs[k], us[k])`.
    fn rollout_policy_steps(
        &self,
        x0: &[f64],
        policy: &AffinePolicy<'_>,
        xs: &mut [f64],
        us: &mut [f64],
    ) -> Result<()> {
        let h = policy.horizon();
        if x0.len() != N || xs.len() != N * (h + 1) || us.len() != h {
            return Err(Error::Shape(
                "closed-loop rollout buffers do not match the policy".into(),
            ));
        }
        xs[..N].copy_from_slice(x0);
        let (states, _) = xs.as_chunks_mut::<N>();
        for k in 0..h {
            let (cur, next) = states[k..k + 2].split_at_mut(1);
            policy.control(k, &cur[0], &mut us[k..k + 1])?;
            self.step_one(&cur[0], us[k], &mut next[0]);
        }
        Ok(())
    }
}
