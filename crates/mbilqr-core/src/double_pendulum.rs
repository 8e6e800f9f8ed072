//! The RealAIGym double pendulum (an acrobot or a pendubot) as analytic dynamics in the
//! feature state `x = [sin q1, cos q1, sin q2, cos q2, q̇1, q̇2]`, q1 from hanging down and q2
//! relative to link 1, one torque on the driven joint.
//!
//! The physics is the benchmark's manipulator equation
//!
//! ```text
//! M(q) q̈ + C(q, q̇) q̇ = G(q) + D τ - F(q̇),
//! M11 = I1 + I2 + m2 l1² + 2 m2 l1 r2 cos q2 + (gr² + 1) Ir,
//! M12 = M21 = I2 + m2 l1 r2 cos q2 - gr Ir,            M22 = I2 + gr² Ir,
//! C q̇ = (-m2 l1 r2 sin q2 (2 q̇1 q̇2 + q̇2²),  m2 l1 r2 sin q2 q̇1²),
//! G = (-(m1 r1 + m2 l1) g sin q1 - m2 r2 g sin(q1 + q2),  -m2 r2 g sin(q1 + q2)),
//! F_i = b_i q̇_i + cf_i atan(100 q̇_i),
//! ```
//!
//! with `I1, I2` the links' inertias about their joint axes and `D τ` the torque on the driven
//! joint alone; one step is classical RK4 of `dt` with the torque held, as MuJoCo's RK4
//! integrator and the benchmark's own simulator step it. The angles are read back from the
//! features as `q = atan2(sin q, cos q)`.

use crate::dynamics::{AffinePolicy, Dynamics, SingleControlStep};
use crate::error::{Error, Result, ensure_len};

/// The feature dimension n = 6.
const N: usize = 6;

/// The relative step of the central differences in [`DoublePendulum::jacobian`].
const FD_STEP: f64 = 1e-6;

/// The plant's parameters (SI units): masses, the first link's length, the centre-of-mass
/// distances, the inertias about the joint axes, gravity, viscous damping `b`, Coulomb
/// friction `cf` (either may be negative), the motor inertia `ir` and the gear ratio `gr`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoublePendulumParameters {
    /// Link 1's mass (kg).
    pub m1: f64,
    /// Link 2's mass (kg).
    pub m2: f64,
    /// Link 1's length (m).
    pub l1: f64,
    /// Link 1's centre-of-mass distance from the shoulder (m).
    pub r1: f64,
    /// Link 2's centre-of-mass distance from the elbow (m).
    pub r2: f64,
    /// Link 1's inertia about the shoulder axis (kg m²).
    pub i1: f64,
    /// Link 2's inertia about the elbow axis (kg m²).
    pub i2: f64,
    /// Gravity (m / s²).
    pub g: f64,
    /// Viscous damping of the shoulder and the elbow (N m s / rad).
    pub b: [f64; 2],
    /// Coulomb friction of the shoulder and the elbow (N m).
    pub cf: [f64; 2],
    /// The motor inertia (kg m²).
    pub ir: f64,
    /// The gear ratio.
    pub gr: f64,
}

/// The double pendulum with the torque on joint `driven` (0: the pendubot's shoulder, 1: the
/// acrobot's elbow), stepped by RK4 of `dt`; the torque bound is the iLQR problem's business.
///
/// Hanging at rest without torque it stays there:
///
/// ```
/// use mbilqr_core::double_pendulum::{DoublePendulum, DoublePendulumParameters};
/// let p = DoublePendulumParameters { m1: 0.5, m2: 0.6, l1: 0.2, r1: 0.2, r2: 0.25,
///     i1: 0.03, i2: 0.05, g: 9.81, b: [0.0; 2], cf: [0.0; 2], ir: 0.0, gr: 6.0 };
/// let model = DoublePendulum::new(p, 1, 0.01).unwrap();
/// let mut next = [0.0; 6];
/// model.step(&[0.0, 1.0, 0.0, 1.0, 0.0, 0.0], 0.0, &mut next);
/// assert_eq!(next, [0.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoublePendulum {
    parameters: DoublePendulumParameters,
    driven: usize,
    dt: f64,
    /// `m2 l1 r2`, the coupling of the two links.
    coupling: f64,
    /// The constant parts of `M11`, `M12` and `M22`.
    mass: [f64; 3],
    /// `(m1 r1 + m2 l1) g` and `m2 r2 g`.
    gravity: [f64; 2],
}

impl DoublePendulum {
    /// The plant of `parameters` driven at joint `driven` (0 or 1), stepped by RK4 of `dt`.
    ///
    /// Errors ([`Error::InvalidArgument`]): a parameter that is not finite, `m1`, `m2`, `l1`,
    /// `i1`, `i2`, `gr` or `dt` not `> 0`, `ir < 0`, a mass matrix that is not positive
    /// definite at every `q2`, or `driven` not 0 or 1.
    pub fn new(parameters: DoublePendulumParameters, driven: usize, dt: f64) -> Result<Self> {
        let p = parameters;
        let values = [
            p.m1, p.m2, p.l1, p.r1, p.r2, p.i1, p.i2, p.g, p.b[0], p.b[1], p.cf[0], p.cf[1], p.ir,
            p.gr, dt,
        ];
        if !values.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidArgument(
                "double pendulum parameters and dt must be finite".into(),
            ));
        }
        let positive = [p.m1, p.m2, p.l1, p.i1, p.i2, p.gr, dt];
        if !positive.iter().all(|&v| v > 0.0) || !(p.ir >= 0.0) {
            return Err(Error::InvalidArgument(
                "m1, m2, l1, I1, I2, gr and dt must be > 0 and Ir >= 0".into(),
            ));
        }
        if driven > 1 {
            return Err(Error::InvalidArgument(format!(
                "driven must be 0 (the shoulder) or 1 (the elbow), got {driven}"
            )));
        }
        let coupling = p.m2 * p.l1 * p.r2;
        let mass = [
            p.i1 + p.i2 + p.m2 * p.l1 * p.l1 + (p.gr * p.gr + 1.0) * p.ir,
            p.i2 - p.gr * p.ir,
            p.i2 + p.gr * p.gr * p.ir,
        ];
        let model = Self {
            parameters,
            driven,
            dt,
            coupling,
            mass,
            gravity: [(p.m1 * p.r1 + p.m2 * p.l1) * p.g, p.m2 * p.r2 * p.g],
        };
        // det M(q2) = (M11 M22 - M12²)(cos q2) is concave in cos q2: least at cos q2 = ±1.
        let det = |c: f64| {
            let m11 = model.mass[0] + 2.0 * coupling * c;
            let m12 = model.mass[1] + coupling * c;
            m11 * model.mass[2] - m12 * m12
        };
        if !(det(-1.0) > 0.0 && det(1.0) > 0.0) {
            return Err(Error::InvalidArgument(
                "the parameters give a mass matrix that is not positive definite".into(),
            ));
        }
        Ok(model)
    }

    /// The parameters.
    pub fn parameters(&self) -> DoublePendulumParameters {
        self.parameters
    }

    /// The driven joint: 0 (the shoulder, a pendubot) or 1 (the elbow, an acrobot).
    pub fn driven(&self) -> usize {
        self.driven
    }

    /// The time step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// `q̈ = M⁻¹ (G + f - C q̇ - F)` at `s = (q1, q2, q̇1, q̇2)` under the generalized forces
    /// `f` on the two joints (the plant's actuation already applied).
    pub fn acceleration(&self, s: &[f64; 4], forces: [f64; 2]) -> [f64; 2] {
        let p = &self.parameters;
        let (v1, v2) = (s[2], s[3]);
        let (s2, c2) = s[1].sin_cos();
        let s12 = (s[0] + s[1]).sin();
        let hs = self.coupling * s2;
        let m11 = self.mass[0] + 2.0 * self.coupling * c2;
        let m12 = self.mass[1] + self.coupling * c2;
        let m22 = self.mass[2];
        let friction = |i: usize, v: f64| p.b[i] * v + p.cf[i] * (100.0 * v).atan();
        let f1 = -self.gravity[0] * s[0].sin() - self.gravity[1] * s12
            + hs * (2.0 * v1 * v2 + v2 * v2)
            - friction(0, v1)
            + forces[0];
        let f2 = -self.gravity[1] * s12 - hs * v1 * v1 - friction(1, v2) + forces[1];
        let det = m11 * m22 - m12 * m12;
        [(m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det]
    }

    /// `d/dt (q, q̇) = (q̇, q̈)` under the generalized forces `f`.
    fn derivative(&self, s: &[f64; 4], forces: [f64; 2]) -> [f64; 4] {
        let [a1, a2] = self.acceleration(s, forces);
        [s[2], s[3], a1, a2]
    }

    /// The generalized forces of the torque `τ` on the driven joint.
    fn forces(&self, tau: f64) -> [f64; 2] {
        if self.driven == 0 {
            [tau, 0.0]
        } else {
            [0.0, tau]
        }
    }

    /// One RK4 step of `dt` in the coordinates `s = (q1, q2, q̇1, q̇2)` with the forces `f`
    /// held: `s + dt/6 (k1 + 2 k2 + 2 k3 + k4)`, `k1 = F(s)`, `k2 = F(s + dt/2 k1)`,
    /// `k3 = F(s + dt/2 k2)`, `k4 = F(s + dt k3)`.
    pub fn step_forces(&self, s: &[f64; 4], forces: [f64; 2], dt: f64) -> [f64; 4] {
        let shifted = |k: &[f64; 4], c: f64| std::array::from_fn(|i| s[i] + c * k[i]);
        let k1 = self.derivative(s, forces);
        let k2 = self.derivative(&shifted(&k1, 0.5 * dt), forces);
        let k3 = self.derivative(&shifted(&k2, 0.5 * dt), forces);
        let k4 = self.derivative(&shifted(&k3, dt), forces);
        std::array::from_fn(|i| s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }

    /// One step of the model (RK4 of its `dt`) in the coordinates, the torque `τ` on the
    /// driven joint.
    pub fn step_coords(&self, s: &[f64; 4], tau: f64) -> [f64; 4] {
        self.step_forces(s, self.forces(tau), self.dt)
    }

    /// One step in the features: `x' = f(x, τ)`.
    pub fn step(&self, x: &[f64; N], tau: f64, next: &mut [f64; N]) {
        let s = coords(x);
        *next = features(&self.step_coords(&s, tau));
    }

    /// `A = df/dx` (6 x 6, row-major) and `B = df/dτ` (6) at `(x, τ)` by the chain rule
    /// `x -> (q, q̇) -> (q', q̇') -> x'`, with `dq/d(s, c) = (c, -s) / (s² + c²)`,
    /// `d(sin q', cos q')/dq' = (cos q', -sin q')` and the step's own Jacobian in the
    /// coordinates by central differences (relative step 1e-6).
    pub fn jacobian(&self, x: &[f64; N], tau: f64, a: &mut [f64; N * N], b: &mut [f64; N]) {
        let s = coords(x);
        let next = self.step_coords(&s, tau);
        // d(q', q̇')/d(q, q̇, τ): column j of the 4 x 5 Jacobian.
        let mut jac = [[0.0; 5]; 4];
        for j in 0..5 {
            let base = if j < 4 { s[j] } else { tau };
            let step = FD_STEP * base.abs().max(1.0);
            let shifted = |sign: f64| {
                let mut c = s;
                let mut u = tau;
                if j < 4 {
                    c[j] += sign * step;
                } else {
                    u += sign * step;
                }
                self.step_coords(&c, u)
            };
            let (hi, lo) = (shifted(1.0), shifted(-1.0));
            for i in 0..4 {
                jac[i][j] = (hi[i] - lo[i]) / (2.0 * step);
            }
        }
        // T = dx'/d(q', q̇') (6 x 4) and P = d(q, q̇)/dx (4 x 6), both sparse.
        let out = [
            (0, next[0].cos()),
            (0, -next[0].sin()),
            (1, next[1].cos()),
            (1, -next[1].sin()),
            (2, 1.0),
            (3, 1.0),
        ];
        let r1 = x[0] * x[0] + x[1] * x[1];
        let r2 = x[2] * x[2] + x[3] * x[3];
        // Row i of d(q', q̇')/dx = jac[i][..4] P.
        let mut inner = [[0.0; N]; 4];
        for (i, row) in inner.iter_mut().enumerate() {
            let j = &jac[i];
            *row = [
                j[0] * x[1] / r1,
                -j[0] * x[0] / r1,
                j[1] * x[3] / r2,
                -j[1] * x[2] / r2,
                j[2],
                j[3],
            ];
        }
        for (row, &(coord, scale)) in out.iter().enumerate() {
            for col in 0..N {
                a[N * row + col] = scale * inner[coord][col];
            }
            b[row] = scale * jac[coord][4];
        }
    }
}

/// One RK4 step of `dt` of many plants at once, the forces held: `out[b] =
/// models[b].step_forces(xs[b], forces[b], dt)` for row-major `xs`, `out` (B x 4) and
/// `forces` (B x 2), one model a row.
///
/// Errors: buffers that do not match `models` ([`Error::Shape`]); a `dt` that is not finite
/// and `> 0` ([`Error::InvalidArgument`]).
pub fn step_batch(
    models: &[DoublePendulum],
    xs: &[f64],
    forces: &[f64],
    dt: f64,
    out: &mut [f64],
) -> Result<()> {
    let b = models.len();
    ensure_len("X", xs, 4 * b)?;
    ensure_len("forces", forces, 2 * b)?;
    ensure_len("out", out, 4 * b)?;
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "dt must be finite and > 0, got {dt}"
        )));
    }
    let rows = xs.as_chunks::<4>().0.iter().zip(forces.as_chunks::<2>().0);
    for ((model, (x, f)), o) in models.iter().zip(rows).zip(out.as_chunks_mut::<4>().0) {
        *o = model.step_forces(x, *f, dt);
    }
    Ok(())
}

/// Many plants carried forward over `P` held forces, the steps of each row in turn:
/// `s_b <- models[b].step_forces(s_b, forces[p][b], dts[p])` for `p = 0 .. P` from
/// `s_b = xs[b]`, for row-major `xs`, `out` (B x 4) and `forces` (P x B x 2). `P = 0`
/// copies `xs`.
///
/// Errors: buffers that do not match `models` and `dts` ([`Error::Shape`]); a `dt` that is
/// not finite and `> 0` ([`Error::InvalidArgument`]).
pub fn advance_batch(
    models: &[DoublePendulum],
    xs: &[f64],
    forces: &[f64],
    dts: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let b = models.len();
    ensure_len("X", xs, 4 * b)?;
    ensure_len("forces", forces, 2 * b * dts.len())?;
    ensure_len("out", out, 4 * b)?;
    if let Some(dt) = dts.iter().find(|dt| !(**dt > 0.0 && dt.is_finite())) {
        return Err(Error::InvalidArgument(format!(
            "every dt must be finite and > 0, got {dt}"
        )));
    }
    out.copy_from_slice(xs);
    for (layer, &dt) in forces.chunks_exact(2 * b.max(1)).zip(dts) {
        let rows = out
            .as_chunks_mut::<4>()
            .0
            .iter_mut()
            .zip(layer.as_chunks::<2>().0);
        for (model, (s, f)) in models.iter().zip(rows) {
            *s = model.step_forces(s, *f, dt);
        }
    }
    Ok(())
}

/// The measured state of one run carried forward over its controller's last outputs, for a
/// plant whose measurements arrive late. With the generalized forces `f_j` applied from the
/// call at `t_j` to the next (at most `calls` of them, the last to the present call at `t`),
/// `predict(y, t) = step(.. step(y, f_{n-P}, t_{n-P+1} - t_{n-P}) .., f_{n-1}, t - t_{n-1})`,
/// each [`DoublePendulum::step_forces`]. The history starts again at a call more than
/// `max_gap` after the one before, at a clock that goes back and at a call without a clock.
#[derive(Clone, Debug)]
pub struct DelayPredictor {
    model: DoublePendulum,
    calls: usize,
    max_gap: f64,
    history: std::collections::VecDeque<(f64, [f64; 2])>,
    pending: Option<f64>,
}

impl DelayPredictor {
    /// A predictor over the last `calls` outputs on `model`.
    ///
    /// Errors: `calls` 0 or a `max_gap` that is not finite and `> 0`
    /// ([`Error::InvalidArgument`]).
    pub fn new(model: DoublePendulum, calls: usize, max_gap: f64) -> Result<Self> {
        if calls == 0 || !(max_gap > 0.0 && max_gap.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "a delay predictor needs calls >= 1 and a finite max_gap > 0, got {calls} and \
                 {max_gap}"
            )));
        }
        Ok(Self {
            model,
            calls,
            max_gap,
            history: std::collections::VecDeque::with_capacity(calls + 1),
            pending: None,
        })
    }

    /// Forgets the calls before.
    pub fn clear(&mut self) {
        self.history.clear();
        self.pending = None;
    }

    /// The prediction for the state `y` measured at time `t` (`None`: no clock, `y`
    /// itself); the call is recorded by the next [`DelayPredictor::record`].
    pub fn predict(&mut self, y: [f64; 4], t: Option<f64>) -> [f64; 4] {
        let Some(now) = t.filter(|t| t.is_finite()) else {
            self.clear();
            return y;
        };
        if let Some(&(last, _)) = self.history.back()
            && !(now - last > 0.0 && now - last <= self.max_gap)
        {
            self.history.clear();
        }
        self.pending = Some(now);
        let mut s = y;
        let mut steps = self.history.iter().peekable();
        while let Some(&(at, forces)) = steps.next() {
            let until = steps.peek().map_or(now, |next| next.0);
            s = self.model.step_forces(&s, forces, until - at);
        }
        s
    }

    /// The generalized forces applied from the call last predicted for; nothing when that
    /// call had no clock.
    pub fn record(&mut self, forces: [f64; 2]) {
        if let Some(at) = self.pending.take() {
            self.history.push_back((at, forces));
            if self.history.len() > self.calls {
                self.history.pop_front();
            }
        }
    }
}

/// `(q1, q2, q̇1, q̇2)` of features, `q = atan2(sin q, cos q)`.
fn coords(x: &[f64; N]) -> [f64; 4] {
    [x[0].atan2(x[1]), x[2].atan2(x[3]), x[4], x[5]]
}

/// The features of `(q1, q2, q̇1, q̇2)`.
fn features(s: &[f64; 4]) -> [f64; N] {
    let (s1, c1) = s[0].sin_cos();
    let (s2, c2) = s[1].sin_cos();
    [s1, c1, s2, c2, s[2], s[3]]
}

impl SingleControlStep<N, { N * N }> for DoublePendulum {
    fn step_one(&self, x: &[f64; N], u: f64, next: &mut [f64; N]) {
        self.step(x, u, next);
    }

    fn jacobian_one(&self, x: &[f64; N], u: f64, a: &mut [f64; N * N], b: &mut [f64; N]) {
        self.jacobian(x, u, a, b);
    }
}

impl Dynamics for DoublePendulum {
    fn state_dim(&self) -> usize {
        N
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

    fn nominal() -> DoublePendulumParameters {
        DoublePendulumParameters {
            m1: 0.5234602302310271,
            m2: 0.6255677234174437,
            l1: 0.2,
            r1: 0.2,
            r2: 0.25569305436052964,
            i1: 0.031887199591513114,
            i2: 0.05086984812807257,
            g: 9.81,
            b: [0.0; 2],
            cf: [0.0; 2],
            ir: 0.0,
            gr: 6.0,
        }
    }

    proptest! {
        /// The chained Jacobian matches central differences of the feature step taken along
        /// the circle (an angle's features moved together), with friction and motor inertia.
        #[test]
        fn jacobian_matches_differences_of_the_step(
            q1 in -3.1f64..3.1, q2 in -3.1f64..3.1, v1 in -10.0f64..10.0, v2 in -10.0f64..10.0,
            tau in -6.0f64..6.0, driven in 0usize..2,
        ) {
            let p = DoublePendulumParameters { b: [0.05, -0.03], cf: [0.1, 0.2], ir: 5e-5, ..nominal() };
            let model = DoublePendulum::new(p, driven, 0.01).unwrap();
            let x = features(&[q1, q2, v1, v2]);
            let (mut a, mut b) = ([0.0; 36], [0.0; 6]);
            model.jacobian(&x, tau, &mut a, &mut b);
            let eps = 1e-5;
            let (mut hi, mut lo) = ([0.0; 6], [0.0; 6]);
            for k in 0..5 {
                // A direction in (q, q̇, τ) and its image in the features' tangent space.
                let mut d = [0.0; 5];
                d[k] = 1.0;
                let shift = |sign: f64| {
                    features(&std::array::from_fn(|i| [q1, q2, v1, v2][i] + sign * eps * d[i]))
                };
                let u = |sign: f64| tau + sign * eps * d[4];
                model.step(&shift(1.0), u(1.0), &mut hi);
                model.step(&shift(-1.0), u(-1.0), &mut lo);
                let tangent = [x[1] * d[0], -x[0] * d[0], x[3] * d[1], -x[2] * d[1], d[2], d[3]];
                for row in 0..6 {
                    let fd = (hi[row] - lo[row]) / (2.0 * eps);
                    let linear: f64 = (0..6).map(|c| a[6 * row + c] * tangent[c]).sum::<f64>()
                        + b[row] * d[4];
                    prop_assert!((linear - fd).abs() < 1e-5 * fd.abs().max(1.0), "row {row} dir {k}: {linear} vs {fd}");
                }
            }
        }
    }

    #[test]
    fn energy_is_conserved_without_torque_or_friction() {
        // E = T + V with T = 1/2 q̇'M q̇, V = -(m1 r1 + m2 l1) g cos q1 - m2 r2 g cos(q1 + q2).
        let p = nominal();
        let model = DoublePendulum::new(p, 0, 0.002).unwrap();
        let energy = |s: &[f64; 4]| {
            let c2 = s[1].cos();
            let m11 = model.mass[0] + 2.0 * model.coupling * c2;
            let m12 = model.mass[1] + model.coupling * c2;
            let t =
                0.5 * (m11 * s[2] * s[2] + 2.0 * m12 * s[2] * s[3] + model.mass[2] * s[3] * s[3]);
            t - model.gravity[0] * s[0].cos() - model.gravity[1] * (s[0] + s[1]).cos()
        };
        let mut s = [2.0, -1.0, 3.0, -4.0];
        let start = energy(&s);
        for _ in 0..500 {
            s = model.step_coords(&s, 0.0);
        }
        assert!((energy(&s) - start).abs() < 1e-6 * start.abs().max(1.0));
    }

    #[test]
    fn the_torque_reaches_only_the_driven_joint_at_rest() {
        // At rest hanging down, q̈ = M⁻¹ D τ: the passive joint's row of M q̈ is zero.
        for driven in 0..2 {
            let model = DoublePendulum::new(nominal(), driven, 0.01).unwrap();
            let acc = model.derivative(&[0.0, 0.0, 0.0, 0.0], model.forces(1.0));
            let m11 = model.mass[0] + 2.0 * model.coupling;
            let m12 = model.mass[1] + model.coupling;
            let row = [
                m11 * acc[2] + m12 * acc[3],
                m12 * acc[2] + model.mass[2] * acc[3],
            ];
            assert!((row[driven] - 1.0).abs() < 1e-12 && row[1 - driven].abs() < 1e-12);
        }
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let p = nominal();
        assert!(DoublePendulum::new(p, 2, 0.01).is_err());
        assert!(DoublePendulum::new(p, 0, 0.0).is_err());
        assert!(
            DoublePendulum::new(DoublePendulumParameters { m1: f64::NAN, ..p }, 0, 0.01).is_err()
        );
        assert!(DoublePendulum::new(DoublePendulumParameters { ir: -1.0, ..p }, 0, 0.01).is_err());
        // I2 far below m2 l1 r2: M is singular near q2 = 0.
        assert!(
            DoublePendulum::new(
                DoublePendulumParameters {
                    i1: 1e-4,
                    i2: 1e-4,
                    ..p
                },
                0,
                0.01
            )
            .is_err()
        );
    }

    #[test]
    fn a_batch_step_is_each_models_own_step() {
        let heavy = DoublePendulumParameters {
            m2: 0.8,
            cf: [0.1, -0.1],
            ..nominal()
        };
        let models = [
            DoublePendulum::new(nominal(), 0, 0.01).unwrap(),
            DoublePendulum::new(heavy, 1, 0.01).unwrap(),
        ];
        let xs = [0.1, 0.2, 0.3, 0.4, -1.0, 2.0, -3.0, 4.0];
        let forces = [1.0, -2.0, 0.5, 3.0];
        let mut out = [0.0; 8];
        step_batch(&models, &xs, &forces, 0.002, &mut out).unwrap();
        assert_eq!(
            out[..4],
            models[0].step_forces(&[0.1, 0.2, 0.3, 0.4], [1.0, -2.0], 0.002)
        );
        assert_eq!(
            out[4..],
            models[1].step_forces(&[-1.0, 2.0, -3.0, 4.0], [0.5, 3.0], 0.002)
        );
        assert!(step_batch(&models, &xs, &forces, 0.0, &mut out).is_err());
        assert!(step_batch(&models, &xs[..4], &forces, 0.002, &mut out).is_err());
    }

    /// Advancing over P held forces is P single steps of each row, in order.
    #[test]
    fn advance_is_the_steps_in_turn() {
        let heavy = DoublePendulumParameters {
            m2: 0.8,
            b: [0.02, -0.05],
            ..nominal()
        };
        let models = [
            DoublePendulum::new(nominal(), 0, 0.01).unwrap(),
            DoublePendulum::new(heavy, 1, 0.01).unwrap(),
        ];
        let xs = [0.1, 0.2, 0.3, 0.4, -1.0, 2.0, -3.0, 4.0];
        let forces = [
            1.0, -2.0, 0.5, 3.0, -1.5, 0.0, 2.0, -0.5, 0.25, 0.75, -4.0, 1.0,
        ];
        let dts = [0.002, 0.003, 0.001];
        let mut out = [0.0; 8];
        advance_batch(&models, &xs, &forces, &dts, &mut out).unwrap();
        for (row, model) in models.iter().enumerate() {
            let mut s: [f64; 4] = std::array::from_fn(|i| xs[4 * row + i]);
            for (p, dt) in dts.iter().enumerate() {
                let f = [forces[4 * p + 2 * row], forces[4 * p + 2 * row + 1]];
                s = model.step_forces(&s, f, *dt);
            }
            assert_eq!(out[4 * row..4 * row + 4], s);
        }
        advance_batch(&models, &xs, &[], &[], &mut out).unwrap();
        assert_eq!(out, xs);
        assert!(advance_batch(&models, &xs, &forces, &[0.002, f64::NAN, 0.001], &mut out).is_err());
        assert!(advance_batch(&models, &xs, &forces[..8], &dts, &mut out).is_err());
        assert!(advance_batch(&models, &xs[..4], &forces, &dts, &mut out).is_err());
    }

    /// The predictor replays the recorded forces over their intervals, keeps the last
    /// `calls`, and starts again after a gap, a clock that goes back or none.
    #[test]
    fn the_predictor_replays_the_last_forces() {
        let model = DoublePendulum::new(nominal(), 0, 0.01).unwrap();
        let mut p = DelayPredictor::new(model, 2, 0.005).unwrap();
        let y = [3.0, 0.1, 0.5, -0.5];
        assert_eq!(p.predict(y, Some(0.0)), y);
        p.record([1.0, 0.0]);
        p.predict(y, Some(0.002));
        p.record([2.0, 0.0]);
        let got = p.predict(y, Some(0.005));
        p.record([3.0, 0.0]);
        let s = model.step_forces(&y, [1.0, 0.0], 0.002);
        assert_eq!(got, model.step_forces(&s, [2.0, 0.0], 0.003));
        // only the last two forces are kept
        let got = p.predict(y, Some(0.007));
        let s = model.step_forces(&y, [2.0, 0.0], 0.003);
        assert_eq!(got, model.step_forces(&s, [3.0, 0.0], 0.002));
        p.record([4.0, 0.0]);
        assert_eq!(p.predict(y, Some(0.1)), y); // a gap
        p.record([4.0, 0.0]);
        assert_eq!(p.predict(y, Some(0.05)), y); // the clock went back
        assert_eq!(p.predict(y, None), y);
        p.record([5.0, 0.0]); // not recorded: no clock
        assert_eq!(p.predict(y, Some(0.052)), y);
        assert!(DelayPredictor::new(model, 0, 0.005).is_err());
        assert!(DelayPredictor::new(model, 2, f64::NAN).is_err());
    }

    #[test]
    fn short_buffers_are_errors() {
        let mut model = DoublePendulum::new(nominal(), 0, 0.01).unwrap();
        let mut xs = [0.0; 6];
        assert!(model.rollout(&[0.0; 6], &[0.0], &mut xs).is_err());
    }
}
