//! The batched discrete-time dynamics interface `x_{k+1} = f(x_k, u_k)` that iLQR runs on.
//!
//! Calls are per trajectory, not per step, so that a model behind a slow boundary (MuJoCo from
//! Python) pays the crossing once per rollout or linearization. Arrays are flat and row-major:
//! `xs` is (H+1) x n, `us` is H x m, `a` is H x n x n and `b` is H x n x m.

use crate::error::{Error, Result};

/// A discrete-time model `x_{k+1} = f(x_k, u_k)` with batched rollouts and linearizations.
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
