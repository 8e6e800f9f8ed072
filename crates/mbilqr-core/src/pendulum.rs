//! The paper's torque-limited pendulum (Table I) as analytic dynamics in the feature state
//! `x = [sin θ, cos θ, θ̇]`, with θ = 0 hanging down.
//!
//! The physics is `I θ̈ = -m g L sin θ - b θ̇ + τ` with `I = m L²`, discretized exactly as
//! MuJoCo's Euler integrator does it (joint damping implicit):
//!
//! ```text
//! θ̇' = (θ̇ + dt (τ - m g L sin θ) / I) / (1 + dt b / I)
//! θ'  = θ + dt θ̇'
//! ```
//!
//! so that it matches a MuJoCo model of the same pendulum step for step. The angle is read
//! back from the features as `θ = atan2(sin θ, cos θ)`.

use crate::dynamics::{AffinePolicy, Dynamics, SingleControlStep};
use crate::error::{Error, Result};

/// The paper's torque bound `|τ| <= 0.4` N m (Table I).
pub const TORQUE_LIMIT: f64 = 0.4;

/// The control bounds `([-limit], [limit])` of the torque bound `|τ| <= limit`.
///
/// Errors: a `limit` that is not `> 0` ([`Error::InvalidArgument`]; `inf` means none).
pub fn torque_bounds(limit: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    if !(limit > 0.0) {
        return Err(Error::InvalidArgument(
            "torque_limit must be > 0 (use inf for none)".into(),
        ));
    }
    Ok((vec![-limit], vec![limit]))
}

/// The torque-limited pendulum; the torque bound itself is the iLQR problem's business.
///
/// At rest hanging down (`θ = 0`) without torque it stays there:
///
/// ```
/// let mut next = [0.0; 3];
/// mbilqr_core::Pendulum::default().step(&[0.0, 1.0, 0.0], 0.0, &mut next);
/// assert_eq!(next, [0.0, 1.0, 0.0]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// The time step dt (s).
    pub dt: f64,
    /// The bob mass m (kg), a point mass.
    pub mass: f64,
    /// The rod length L (m).
    pub length: f64,
    /// The viscous joint damping b (N m s / rad).
    pub damping: f64,
    /// The gravitational acceleration g (m / s²).
    pub gravity: f64,
}

impl Default for Pendulum {
    /// Table I of the paper (L = 0.61 m, m = 0.15 kg, b = 0.05) at dt = 0.02 s, g = 9.81.
    fn default() -> Self {
        Self {
            dt: 0.02,
            mass: 0.15,
            length: 0.61,
            damping: 0.05,
            gravity: 9.81,
        }
    }
}

/// The partial derivatives of one step in the angle coordinates `(θ, θ̇)`.
struct StepJacobian {
    th_th: f64,
    th_thd: f64,
    th_u: f64,
    thd_th: f64,
    thd_thd: f64,
    thd_u: f64,
}

impl Pendulum {
    /// A pendulum with the given parameters; all must be finite, dt, m, L > 0 and b >= 0.
    pub fn new(dt: f64, mass: f64, length: f64, damping: f64, gravity: f64) -> Result<Self> {
        let ok = [dt, mass, length, damping, gravity]
            .iter()
            .all(|v| v.is_finite())
            && dt > 0.0
            && mass > 0.0
            && length > 0.0
            && damping >= 0.0;
        if !ok {
            return Err(Error::InvalidArgument(
                "pendulum parameters must be finite with dt, mass, length > 0 and damping >= 0"
                    .into(),
            ));
        }
        Ok(Self {
            dt,
            mass,
            length,
            damping,
            gravity,
        })
    }

    /// The moment of inertia `I = m L²` about the pivot.
    pub fn inertia(&self) -> f64 {
        self.mass * self.length * self.length
    }

    /// One step `(θ, θ̇, τ) -> (θ', θ̇')`.
    pub fn step_angle(&self, th: f64, thd: f64, tau: f64) -> (f64, f64) {
        let thd_next = self.next_velocity(th.sin(), thd, tau);
        (th + self.dt * thd_next, thd_next)
    }

    /// One step in the features: `x' = f(x, τ)`. With `(sin θ, cos θ) = (s, c) / |(s, c)|`
    /// and `δ = dt θ̇'`, the new angle's features follow by rotation, without recovering θ:
    /// `sin θ' = sin θ cos δ + cos θ sin δ`, `cos θ' = cos θ cos δ - sin θ sin δ`.
    pub fn step(&self, x: &[f64; 3], tau: f64, next: &mut [f64; 3]) {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        let (s, c) = (x[0] / r, x[1] / r);
        let thd = self.next_velocity(s, x[2], tau);
        let (sd, cd) = (self.dt * thd).sin_cos();
        next[0] = s * cd + c * sd;
        next[1] = c * cd - s * sd;
        next[2] = thd;
    }

    /// `θ̇' = (θ̇ + dt (τ - m g L sin θ) / I) / (1 + dt b / I)`.
    fn next_velocity(&self, sin_th: f64, thd: f64, tau: f64) -> f64 {
        let i = self.inertia();
        let mgl = self.mass * self.gravity * self.length;
        (thd + self.dt * (tau - mgl * sin_th) / i) / (1.0 + self.dt * self.damping / i)
    }

    /// The Jacobian of [`Pendulum::step_angle`] at an angle with cosine `cos_th`.
    fn angle_jacobian(&self, cos_th: f64) -> StepJacobian {
        let i = self.inertia();
        let c = 1.0 / (1.0 + self.dt * self.damping / i);
        let thd_th = -c * self.dt * self.mass * self.gravity * self.length * cos_th / i;
        let thd_u = c * self.dt / i;
        StepJacobian {
            th_th: 1.0 + self.dt * thd_th,
            th_thd: self.dt * c,
            th_u: self.dt * thd_u,
            thd_th,
            thd_thd: c,
            thd_u,
        }
    }

    /// `A = df/dx` (3 x 3, row-major) and `B = df/dτ` (3) at `(x, τ)` by the chain rule
    /// `x -> (θ, θ̇) -> (θ', θ̇') -> x'`, with `dθ/d(s, c) = (c, -s) / (s² + c²)` and
    /// `d(sin θ', cos θ')/dθ' = (cos θ', -sin θ')`.
    pub fn jacobian(&self, x: &[f64; 3], tau: f64, a: &mut [f64; 9], b: &mut [f64; 3]) {
        let (s, c) = (x[0], x[1]);
        let r2 = s * s + c * c;
        let j = self.angle_jacobian(c / r2.sqrt());
        let mut next = [0.0; 3];
        self.step(x, tau, &mut next);
        let (ds, dc) = (next[1], -next[0]);
        // Rows of d(θ', θ̇') / d(s, c, θ̇).
        let dth_dx = [j.th_th * c / r2, -j.th_th * s / r2, j.th_thd];
        let dthd_dx = [j.thd_th * c / r2, -j.thd_th * s / r2, j.thd_thd];
        for col in 0..3 {
            a[col] = ds * dth_dx[col];
            a[3 + col] = dc * dth_dx[col];
            a[6 + col] = dthd_dx[col];
        }
        b[0] = ds * j.th_u;
        b[1] = dc * j.th_u;
        b[2] = j.thd_u;
    }
}

impl SingleControlStep<3, 9> for Pendulum {
    fn step_one(&self, x: &[f64; 3], u: f64, next: &mut [f64; 3]) {
        self.step(x, u, next);
    }

    fn jacobian_one(&self, x: &[f64; 3], u: f64, a: &mut [f64; 9], b: &mut [f64; 3]) {
        self.jacobian(x, u, a, b);
    }
}

impl Dynamics for Pendulum {
    fn state_dim(&self) -> usize {
        3
    }

    fn control_dim(&self) -> usize {
        1
    }

    fn rollout(&mut self, x0: &[f64], us: &[f64], xs: &mut [f64]) -> Result<()> {
        self.rollout_steps(x0, us, xs)
    }

    fn linearize(&mut self, xs: &[f64], us: &[f64], a: &mut [f64], b: &mut [f64]) -> Result<()> {
        self.linearize_steps(xs, us, a, b)
    }

    fn rollout_policy(
        &mut self,
        x0: &[f64],
        policy: &AffinePolicy<'_>,
        xs: &mut [f64],
        us: &mut [f64],
    ) -> Option<Result<()>> {
        Some(self.rollout_policy_steps(x0, policy, xs, us))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The analytic Jacobian matches central finite differences of the step.
        #[test]
        fn jacobian_matches_finite_differences(th in -3.1f64..3.1, thd in -8.0f64..8.0, tau in -0.4f64..0.4) {
            let p = Pendulum::default();
            let x = [th.sin(), th.cos(), thd];
            let (mut a, mut b) = ([0.0; 9], [0.0; 3]);
            p.jacobian(&x, tau, &mut a, &mut b);
            let eps = 1e-6;
            let mut hi = [0.0; 3];
            let mut lo = [0.0; 3];
            for col in 0..3 {
                let (mut xp, mut xm) = (x, x);
                xp[col] += eps;
                xm[col] -= eps;
                p.step(&xp, tau, &mut hi);
                p.step(&xm, tau, &mut lo);
                for row in 0..3 {
                    let fd = (hi[row] - lo[row]) / (2.0 * eps);
                    prop_assert!((a[3 * row + col] - fd).abs() < 1e-6, "A[{row},{col}] {} vs {fd}", a[3 * row + col]);
                }
            }
            p.step(&x, tau + eps, &mut hi);
            p.step(&x, tau - eps, &mut lo);
            for row in 0..3 {
                prop_assert!((b[row] - (hi[row] - lo[row]) / (2.0 * eps)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn torque_gain_is_the_implicit_damping_value() {
        // The Euler integrator treats the damping implicitly, so
        // dθ̇'/dτ = dt / (I + dt b) = 0.352 at dt = 0.02, not dt / I = 0.358.
        let p = Pendulum::default();
        let expected = p.dt / (p.inertia() + p.dt * p.damping);
        let (mut a, mut b) = ([0.0; 9], [0.0; 3]);
        p.jacobian(&[0.0, 1.0, 0.0], 0.0, &mut a, &mut b);
        assert!((b[2] - expected).abs() < 1e-14);
        assert!((expected - 0.352).abs() < 1e-3);
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(Pendulum::new(0.0, 0.15, 0.61, 0.05, 9.81).is_err());
        assert!(Pendulum::new(0.02, f64::NAN, 0.61, 0.05, 9.81).is_err());
    }
}
