//! The quadratic tracking cost of the paper's equation (1):
//!
//! ```text
//! J = sum_{k<H} (x_k - x_G)' Q (x_k - x_G) + (u_k - u_G)' R (u_k - u_G)  +  (x_H - x_G)' Qf (x_H - x_G)
//! ```
//!
//! generic over the state dimension `n` and the control dimension `m`. The paper's costs have
//! no factor 1/2 and `u_G = 0`. A solve may price the final state by a [`TerminalValue`]
//! instead of the `Qf` term: `V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c)`.

use nalgebra::{DMatrix, DVector};

use crate::dare::symmetric_psd;
use crate::error::{Error, Result, buffer_len, ensure_finite, ensure_len};

/// A quadratic cost towards the goal `x_G` (with reference control `u_G`).
///
/// For `n = m = 1`, `Q = 2`, `R = 3`, `Qf = 5`, `x_G = 1` and `u_G = 0` (the default), the trajectory
/// `x = (0, 2)`, `u = (1)` costs `2 (0 - 1)² + 3 (1)² + 5 (2 - 1)² = 10`:
///
/// ```
/// let cost = mbilqr_core::QuadraticCost::new(&[2.0], &[3.0], &[5.0], vec![1.0], None).unwrap();
/// assert_eq!(cost.total(&[0.0, 2.0], &[1.0]).unwrap(), 10.0);
/// ```
#[derive(Debug, Clone)]
pub struct QuadraticCost {
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    qf: DMatrix<f64>,
    goal: DVector<f64>,
    u_goal: DVector<f64>,
}

impl QuadraticCost {
    /// A cost with running weights `Q` (n x n, PSD), `R` (m x m, PD), terminal weight `Qf`
    /// (n x n, PSD), all row-major, goal state `x_G` (n) and reference control `u_G` (m;
    /// `None` means zeros, the paper's). `n = len(goal)`, and `m = len(u_goal)`, or
    /// `sqrt(len(R))` without `u_goal`.
    ///
    /// Errors: `n` or `m` zero, an `R` of no square length without `u_goal`, or a weight of the
    /// wrong length ([`Error::Shape`]), a non-finite value ([`Error::NonFinite`]), an
    /// asymmetric weight ([`Error::InvalidArgument`]), a weight that is not positive
    /// (semi)definite ([`Error::NotPositiveDefinite`]).
    pub fn new(
        q: &[f64],
        r: &[f64],
        qf: &[f64],
        goal: Vec<f64>,
        u_goal: Option<Vec<f64>>,
    ) -> Result<Self> {
        let u_goal = match u_goal {
            Some(u_goal) => u_goal,
            None => {
                let m = r.len().isqrt();
                if m * m != r.len() {
                    return Err(Error::Shape(format!(
                        "R has {} values, not those of an m x m matrix",
                        r.len()
                    )));
                }
                vec![0.0; m]
            }
        };
        let (n, m) = (goal.len(), u_goal.len());
        if n == 0 || m == 0 {
            return Err(Error::Shape(
                "a cost needs n = len(goal) >= 1 and m = len(u_goal) >= 1".into(),
            ));
        }
        ensure_len("Q", q, buffer_len("Q", &[n, n])?)?;
        ensure_len("R", r, buffer_len("R", &[m, m])?)?;
        ensure_len("Qf", qf, n * n)?;
        for (name, values) in [
            ("Q", q),
            ("R", r),
            ("Qf", qf),
            ("goal", &goal),
            ("u_goal", &u_goal),
        ] {
            ensure_finite(name, values)?;
        }
        let square = |v: &[f64], k: usize| DMatrix::from_row_slice(k, k, v);
        Ok(Self {
            q: symmetric_psd("Q", &square(q, n), false)?,
            r: symmetric_psd("R", &square(r, m), true)?,
            qf: symmetric_psd("Qf", &square(qf, n), false)?,
            goal: DVector::from_vec(goal),
            u_goal: DVector::from_vec(u_goal),
        })
    }

    /// The state dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.goal.len()
    }

    /// The control dimension `m`.
    pub fn control_dim(&self) -> usize {
        self.u_goal.len()
    }

    /// The running state weight `Q`, row-major (symmetric).
    pub fn q(&self) -> &[f64] {
        self.q.as_slice()
    }

    /// The control weight `R`, row-major (symmetric).
    pub fn r(&self) -> &[f64] {
        self.r.as_slice()
    }

    /// The terminal weight `Qf`, row-major (symmetric).
    pub fn qf(&self) -> &[f64] {
        self.qf.as_slice()
    }

    /// The goal state `x_G`.
    pub fn goal(&self) -> &[f64] {
        self.goal.as_slice()
    }

    /// The reference control `u_G`.
    pub fn u_goal(&self) -> &[f64] {
        self.u_goal.as_slice()
    }

    /// `J` of equation (1) for a trajectory `xs` ((H+1) x n) under controls `us` (H x m).
    pub fn total(&self, xs: &[f64], us: &[f64]) -> Result<f64> {
        let (running, x_h) = self.running(xs, us)?;
        Ok(running + quad(self.qf(), x_h, self.goal()))
    }

    /// The stage costs `sum_{k<H} l(x_k, u_k)` of a trajectory and its final state `x_H`.
    ///
    /// Errors: `us` not `H x m` or `xs` not `(H+1) x n` ([`Error::Shape`]).
    fn running<'x>(&self, xs: &'x [f64], us: &[f64]) -> Result<(f64, &'x [f64])> {
        let (n, m) = (self.state_dim(), self.control_dim());
        let h = us.len() / m;
        ensure_len("U", us, h * m)?;
        ensure_len("X", xs, (h + 1) * n)?;
        let running: f64 = (0..h)
            .map(|k| {
                quad(self.q(), &xs[k * n..(k + 1) * n], self.goal())
                    + quad(self.r(), &us[k * m..(k + 1) * m], self.u_goal())
            })
            .sum();
        Ok((running, &xs[h * n..]))
    }

    /// The costs-to-go along a trajectory with the terminal weight `P` (n x n, symmetric,
    /// row-major; `Qf` gives the tails of [`QuadraticCost::total`]), for `i = 0..H-1`:
    ///
    /// ```text
    /// V_i = sum_{i<=k<H} (x_k - x_G)' Q (x_k - x_G) + (u_k - u_G)' R (u_k - u_G)  +  (x_H - x_G)' P (x_H - x_G)
    /// ```
    ///
    /// ```
    /// let cost = mbilqr_core::QuadraticCost::new(&[2.0], &[3.0], &[5.0], vec![1.0], None).unwrap();
    /// // x = (0, 2, 1), u = (1, 0), P = 7: V_1 = 2 + 0 + 0 = 2, V_0 = 2 + 3 + V_1 = 7.
    /// assert_eq!(cost.costs_to_go(&[0.0, 2.0, 1.0], &[1.0, 0.0], &[7.0]).unwrap(), vec![7.0, 2.0]);
    /// ```
    ///
    /// Errors: `us` not `H x m`, `xs` not `(H+1) x n` or `P` not `n x n` ([`Error::Shape`]).
    pub fn costs_to_go(&self, xs: &[f64], us: &[f64], p: &[f64]) -> Result<Vec<f64>> {
        let (n, m) = (self.state_dim(), self.control_dim());
        let h = us.len() / m;
        ensure_len("U", us, h * m)?;
        ensure_len("X", xs, buffer_len("X", &[h + 1, n])?)?;
        ensure_len("P", p, n * n)?;
        let mut tail = quad(p, &xs[h * n..], self.goal());
        let mut out = vec![0.0; h];
        for k in (0..h).rev() {
            tail += quad(self.q(), &xs[k * n..(k + 1) * n], self.goal())
                + quad(self.r(), &us[k * m..(k + 1) * m], self.u_goal());
            out[k] = tail;
        }
        Ok(out)
    }

    /// `J` of equation (1) with the final state priced by `terminal` instead of the `Qf` term
    /// when one is given: `sum_{k<H} l(x_k, u_k) + V_T(x_H)`.
    ///
    /// ```
    /// use mbilqr_core::cost::{QuadraticCost, TerminalValue};
    /// let cost = QuadraticCost::new(&[2.0], &[3.0], &[5.0], vec![1.0], None).unwrap();
    /// // V_T(x) = 1 + 4 (x - 3) + 1/2 6 (x - 3)^2 at x_H = 2: 1 - 4 + 3 = 0.
    /// let terminal = TerminalValue::new(1.0, vec![4.0], &[6.0], vec![3.0]).unwrap();
    /// assert_eq!(cost.total_with(&[0.0, 2.0], &[1.0], Some(&terminal)).unwrap(), 2.0 + 3.0);
    /// assert_eq!(cost.total_with(&[0.0, 2.0], &[1.0], None).unwrap(), 10.0);
    /// ```
    ///
    /// Errors: as [`QuadraticCost::total`], and a terminal of another dimension than `n`
    /// ([`Error::InvalidArgument`]).
    pub fn total_with(
        &self,
        xs: &[f64],
        us: &[f64],
        terminal: Option<&TerminalValue>,
    ) -> Result<f64> {
        let Some(terminal) = terminal else {
            return self.total(xs, us);
        };
        self.check_terminal(terminal)?;
        let (running, x_h) = self.running(xs, us)?;
        Ok(running + terminal.value(x_h)?)
    }

    /// [`Error::InvalidArgument`] unless `terminal` has this cost's state dimension `n`.
    pub fn check_terminal(&self, terminal: &TerminalValue) -> Result<()> {
        if terminal.state_dim() != self.state_dim() {
            return Err(Error::InvalidArgument(format!(
                "the terminal value has n = {} but the cost has n = {}",
                terminal.state_dim(),
                self.state_dim()
            )));
        }
        Ok(())
    }

    /// The terminal value derivatives `V_x = 2 Qf (x_H - x_G)` and `V_xx = 2 Qf` (row-major).
    ///
    /// Errors: `x_h` not of length `n` ([`Error::Shape`]).
    pub fn terminal(&self, x_h: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        ensure_len("x_H", x_h, self.state_dim())?;
        Ok(value_derivatives(self.qf(), x_h, self.goal()))
    }

    /// Writes the stage derivatives `l_x = 2Q(x - x_G)`, `l_u = 2R(u - u_G)`, `l_xx = 2Q`,
    /// `l_uu = 2R` and `l_ux = 0` along the trajectory into `d`.
    ///
    /// Errors: as [`QuadraticCost::stage_gradients`] and [`QuadraticCost::stage_hessians`].
    pub fn stage_derivatives(
        &self,
        xs: &[f64],
        us: &[f64],
        d: &mut StageDerivatives,
    ) -> Result<()> {
        self.stage_gradients(xs, us, d)?;
        self.stage_hessians(d)
    }

    /// Writes only the gradients `l_x = 2Q(x - x_G)` and `l_u = 2R(u - u_G)` into `d`.
    ///
    /// Errors: `us` not `H x m`, `xs` not `(H+1) x n` or `d` not sized for `H` steps
    /// ([`Error::Shape`]).
    pub fn stage_gradients(&self, xs: &[f64], us: &[f64], d: &mut StageDerivatives) -> Result<()> {
        let (n, m) = (self.state_dim(), self.control_dim());
        let h = us.len() / m;
        ensure_len("U", us, h * m)?;
        ensure_len("X", xs, buffer_len("X", &[h + 1, n])?)?;
        ensure_len("l_x", &d.lx, h * n)?;
        ensure_len("l_u", &d.lu, h * m)?;
        for k in 0..h {
            affine(
                self.q(),
                &xs[k * n..(k + 1) * n],
                self.goal(),
                &mut d.lx[k * n..(k + 1) * n],
            );
            affine(
                self.r(),
                &us[k * m..(k + 1) * m],
                self.u_goal(),
                &mut d.lu[k * m..(k + 1) * m],
            );
        }
        Ok(())
    }

    /// Writes only the constant Hessians `l_xx = 2Q`, `l_uu = 2R` and `l_ux = 0` into `d`.
    ///
    /// Errors: `d` not sized for one horizon of this cost's `n` and `m` ([`Error::Shape`]).
    pub fn stage_hessians(&self, d: &mut StageDerivatives) -> Result<()> {
        let (n, m) = (self.state_dim(), self.control_dim());
        let h = d.lx.len() / n;
        ensure_len("l_x", &d.lx, h * n)?;
        ensure_len("l_xx", &d.lxx, h * n * n)?;
        ensure_len("l_uu", &d.luu, buffer_len("l_uu", &[h, m, m])?)?;
        ensure_len("l_ux", &d.lux, buffer_len("l_ux", &[h, m, n])?)?;
        fill_repeated(&mut d.lxx, self.q());
        fill_repeated(&mut d.luu, self.r());
        d.lux.fill(0.0);
        Ok(())
    }
}

/// A quadratic terminal value around a centre `c`, which a solve may use in place of the
/// `Qf` term of equation (1) ([`crate::SolveOptions::terminal`]):
///
/// ```text
/// V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c),   V_x = g + H (x - c),   V_xx = H
/// ```
///
/// with `g` an n-vector and `H` a symmetric n x n matrix (row-major; positive semidefinite for
/// a cost bounded below, which is not checked: an indefinite `H` is met by the backward pass's
/// regularization like any indefinite `Q_uu`). With `c = x_G`, `g = 0`, `v = 0` and `H = 2 Qf`
/// it is the `Qf` term itself:
///
/// ```
/// use mbilqr_core::cost::TerminalValue;
/// let qf = [2.0, 1.0, 1.0, 3.0];
/// let h: Vec<f64> = qf.iter().map(|w| 2.0 * w).collect();
/// let terminal = TerminalValue::new(0.0, vec![0.0, 0.0], &h, vec![1.0, -1.0]).unwrap();
/// // x - c = (1, 2): (x - c)' Qf (x - c) = 2 + 2 * 2 + 12 = 18.
/// assert_eq!(terminal.value(&[2.0, 1.0]).unwrap(), 18.0);
/// let (vx, vxx) = terminal.derivatives(&[2.0, 1.0]).unwrap();
/// assert_eq!((vx, vxx), (vec![8.0, 14.0], h));
/// assert!(TerminalValue::new(0.0, vec![0.0, 0.0], &[1.0, 2.0, 0.0, 1.0], vec![0.0, 0.0]).is_err());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct TerminalValue {
    value: f64,
    gradient: Vec<f64>,
    hessian: Vec<f64>,
    centre: Vec<f64>,
}

impl TerminalValue {
    /// The terminal value `v + g'(x - c) + 1/2 (x - c)' H (x - c)` with `n = len(c)`; `H` is
    /// stored as `(H + H') / 2`.
    ///
    /// Errors, each an [`Error::InvalidArgument`] naming the fault: `n = 0`, `g` not of length
    /// `n` or `H` not of `n x n` values, a non-finite `v`, `g`, `H` or `c`, an `H` that is not
    /// symmetric (`|H - H'| > 1e-10 max(1, |H|)`, the DARE's test).
    pub fn new(value: f64, gradient: Vec<f64>, hessian: &[f64], centre: Vec<f64>) -> Result<Self> {
        let n = centre.len();
        let invalid = |why: String| Err(Error::InvalidArgument(format!("terminal value: {why}")));
        if n == 0 || gradient.len() != n || Some(hessian.len()) != n.checked_mul(n) {
            return invalid(format!(
                "needs c of n >= 1 values, g of n and H of n x n; got {n}, {} and {} values",
                gradient.len(),
                hessian.len()
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(value.is_finite() && finite(&gradient) && finite(hessian) && finite(&centre)) {
            return invalid("v, g, H and c must be finite".into());
        }
        let scale = hessian.iter().fold(1.0f64, |a, h| a.max(h.abs()));
        let at = |i: usize, j: usize| hessian[i * n + j];
        let asymmetric =
            (0..n).any(|i| (0..i).any(|j| (at(i, j) - at(j, i)).abs() > 1e-10 * scale));
        if asymmetric {
            return invalid("H is not symmetric".into());
        }
        let hessian = (0..n * n)
            .map(|k| 0.5 * (at(k / n, k % n) + at(k % n, k / n)))
            .collect();
        Ok(Self {
            value,
            gradient,
            hessian,
            centre,
        })
    }

    /// The state dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.centre.len()
    }

    /// `V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c)`.
    ///
    /// Errors: `x` not of length `n` ([`Error::Shape`]).
    pub fn value(&self, x: &[f64]) -> Result<f64> {
        ensure_len("x_H", x, self.state_dim())?;
        let linear: f64 = (0..x.len())
            .map(|i| self.gradient[i] * (x[i] - self.centre[i]))
            .sum();
        Ok(self.value + linear + 0.5 * quad(&self.hessian, x, &self.centre))
    }

    /// `(V_x, V_xx) = (g + H (x - c), H)`, the backward pass's terminal derivatives at `x`.
    ///
    /// Errors: `x` not of length `n` ([`Error::Shape`]).
    pub fn derivatives(&self, x: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let n = self.state_dim();
        ensure_len("x_H", x, n)?;
        let vx = (0..n)
            .map(|i| {
                let row = &self.hessian[i * n..(i + 1) * n];
                let hx: f64 = (0..n).map(|j| row[j] * (x[j] - self.centre[j])).sum();
                self.gradient[i] + hx
            })
            .collect();
        Ok((vx, self.hessian.clone()))
    }
}

/// Cost derivatives along a trajectory of H steps, each array flat and row-major:
/// `lx` (H x n), `lu` (H x m), `lxx` (H x n x n), `luu` (H x m x m), `lux` (H x m x n).
///
/// For `l = 2 (x - 1)² + 3 u²` at `x = 0`, `u = 1`: `l_x = 4 (x - 1) = -4`, `l_u = 6 u = 6`,
/// `l_xx = 4`, `l_uu = 6`, `l_ux = 0`:
///
/// ```
/// use mbilqr_core::{QuadraticCost, StageDerivatives};
/// let cost = QuadraticCost::new(&[2.0], &[3.0], &[5.0], vec![1.0], None).unwrap();
/// let mut d = StageDerivatives::zeros(1, 1, 1).unwrap();
/// cost.stage_derivatives(&[0.0, 2.0], &[1.0], &mut d).unwrap();
/// let all = [d.lx, d.lu, d.lxx, d.luu, d.lux];
/// assert_eq!(all, [[-4.0], [6.0], [4.0], [6.0], [0.0]]);
/// ```
#[derive(Debug, Clone)]
pub struct StageDerivatives {
    /// `dl/dx` per step.
    pub lx: Vec<f64>,
    /// `dl/du` per step.
    pub lu: Vec<f64>,
    /// `d2l/dx2` per step.
    pub lxx: Vec<f64>,
    /// `d2l/du2` per step.
    pub luu: Vec<f64>,
    /// `d2l/du dx` per step.
    pub lux: Vec<f64>,
}

impl StageDerivatives {
    /// Zeroed derivatives for `h` steps of an n-state, m-control problem.
    ///
    /// Errors: sizes whose product overflows ([`Error::InvalidArgument`]).
    pub fn zeros(h: usize, n: usize, m: usize) -> Result<Self> {
        let zeros = |what: &str, dims: &[usize]| Ok::<_, Error>(vec![0.0; buffer_len(what, dims)?]);
        Ok(Self {
            lx: zeros("l_x", &[h, n])?,
            lu: zeros("l_u", &[h, m])?,
            lxx: zeros("l_xx", &[h, n, n])?,
            luu: zeros("l_uu", &[h, m, m])?,
            lux: zeros("l_ux", &[h, m, n])?,
        })
    }
}

// The weights are symmetric, so their column-major storage reads as row-major too.

/// `(x - c)' W (x - c)`.
fn quad(w: &[f64], x: &[f64], c: &[f64]) -> f64 {
    let n = x.len();
    (0..n)
        .map(|i| (x[i] - c[i]) * (0..n).map(|j| w[i * n + j] * (x[j] - c[j])).sum::<f64>())
        .sum()
}

/// `out = 2 W (x - c)`.
fn affine(w: &[f64], x: &[f64], c: &[f64], out: &mut [f64]) {
    let n = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = 2.0 * (0..n).map(|j| w[i * n + j] * (x[j] - c[j])).sum::<f64>();
    }
}

/// `(2 W (x - c), 2 W)`, the gradient and Hessian of `(x - c)' W (x - c)` for a symmetric `W`
/// (row-major).
pub(crate) fn value_derivatives(w: &[f64], x: &[f64], c: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut vx = vec![0.0; x.len()];
    affine(w, x, c, &mut vx);
    (vx, w.iter().map(|v| 2.0 * v).collect())
}

/// Writes `2 W` (row-major, `W` symmetric) into every block of `dst`.
fn fill_repeated(dst: &mut [f64], w: &[f64]) {
    for chunk in dst.chunks_exact_mut(w.len()) {
        for (d, v) in chunk.iter_mut().zip(w) {
            *d = 2.0 * v;
        }
    }
}
