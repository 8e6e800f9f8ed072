//! The quadratic tracking cost of the paper's equation (1):
//!
//! ```text
//! J = sum_{k<H} (x_k - x_G)' Q (x_k - x_G) + (u_k - u_G)' R (u_k - u_G)  +  (x_H - x_G)' Qf (x_H - x_G)
//! ```
//!
//! generic over the state dimension `n` and the control dimension `m`. The paper's costs have
//! no factor 1/2 and `u_G = 0`.

use nalgebra::{DMatrix, DVector};

use crate::dare::symmetric_psd;
use crate::error::{Error, Result, ensure_finite, ensure_len};

/// A quadratic cost towards the goal `x_G` (with reference control `u_G`).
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
    /// (n x n, PSD), goal state `x_G` (n) and reference control `u_G` (m).
    pub fn new(
        q: DMatrix<f64>,
        r: DMatrix<f64>,
        qf: DMatrix<f64>,
        goal: Vec<f64>,
        u_goal: Vec<f64>,
    ) -> Result<Self> {
        let (n, m) = (goal.len(), u_goal.len());
        if n == 0 || m == 0 || q.shape() != (n, n) || qf.shape() != (n, n) || r.shape() != (m, m) {
            return Err(Error::Shape(format!(
                "cost needs Q, Qf {n} x {n} and R {m} x {m} (n = len(goal), m = len(u_goal) >= 1); got Q {:?}, R {:?}, Qf {:?}",
                q.shape(),
                r.shape(),
                qf.shape()
            )));
        }
        for (name, values) in [
            ("Q", q.as_slice()),
            ("R", r.as_slice()),
            ("Qf", qf.as_slice()),
            ("goal", &goal),
            ("u_goal", &u_goal),
        ] {
            ensure_finite(name, values)?;
        }
        Ok(Self {
            q: symmetric_psd("Q", &q, false)?,
            r: symmetric_psd("R", &r, true)?,
            qf: symmetric_psd("Qf", &qf, false)?,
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

    /// The running state weight `Q`.
    pub fn q(&self) -> &DMatrix<f64> {
        &self.q
    }

    /// The control weight `R`.
    pub fn r(&self) -> &DMatrix<f64> {
        &self.r
    }

    /// The terminal weight `Qf`.
    pub fn qf(&self) -> &DMatrix<f64> {
        &self.qf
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
        let (n, m) = (self.state_dim(), self.control_dim());
        let h = us.len() / m;
        ensure_len("U", us, h * m)?;
        ensure_len("X", xs, (h + 1) * n)?;
        let running: f64 = (0..h)
            .map(|k| {
                quad(&self.q, &xs[k * n..(k + 1) * n], self.goal.as_slice())
                    + quad(&self.r, &us[k * m..(k + 1) * m], self.u_goal.as_slice())
            })
            .sum();
        Ok(running + quad(&self.qf, &xs[h * n..], self.goal.as_slice()))
    }

    /// The terminal value derivatives `V_x = 2 Qf (x_H - x_G)` and `V_xx = 2 Qf` (row-major).
    pub fn terminal(&self, x_h: &[f64]) -> (Vec<f64>, Vec<f64>) {
        value_derivatives(&self.qf, x_h, self.goal.as_slice())
    }

    /// Writes the stage derivatives `l_x = 2Q(x - x_G)`, `l_u = 2R(u - u_G)`, `l_xx = 2Q`,
    /// `l_uu = 2R` and `l_ux = 0` along the trajectory into `d`.
    pub fn stage_derivatives(&self, xs: &[f64], us: &[f64], d: &mut StageDerivatives) {
        self.stage_gradients(xs, us, d);
        self.stage_hessians(d);
    }

    /// Writes only the gradients `l_x = 2Q(x - x_G)` and `l_u = 2R(u - u_G)` into `d`.
    pub fn stage_gradients(&self, xs: &[f64], us: &[f64], d: &mut StageDerivatives) {
        let (n, m) = (self.state_dim(), self.control_dim());
        for k in 0..us.len() / m {
            affine(
                &self.q,
                &xs[k * n..(k + 1) * n],
                self.goal.as_slice(),
                &mut d.lx[k * n..(k + 1) * n],
            );
            affine(
                &self.r,
                &us[k * m..(k + 1) * m],
                self.u_goal.as_slice(),
                &mut d.lu[k * m..(k + 1) * m],
            );
        }
    }

    /// Writes only the constant Hessians `l_xx = 2Q`, `l_uu = 2R` and `l_ux = 0` into `d`.
    pub fn stage_hessians(&self, d: &mut StageDerivatives) {
        fill_repeated(&mut d.lxx, &self.q);
        fill_repeated(&mut d.luu, &self.r);
        d.lux.fill(0.0);
    }
}

/// Cost derivatives along a trajectory of H steps, each array flat and row-major:
/// `lx` (H x n), `lu` (H x m), `lxx` (H x n x n), `luu` (H x m x m), `lux` (H x m x n).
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
    pub fn zeros(h: usize, n: usize, m: usize) -> Self {
        Self {
            lx: vec![0.0; h * n],
            lu: vec![0.0; h * m],
            lxx: vec![0.0; h * n * n],
            luu: vec![0.0; h * m * m],
            lux: vec![0.0; h * m * n],
        }
    }
}

// The weights are symmetric, so their column-major storage reads as row-major too.

/// `(x - c)' W (x - c)`.
fn quad(w: &DMatrix<f64>, x: &[f64], c: &[f64]) -> f64 {
    let n = x.len();
    let w = w.as_slice();
    (0..n)
        .map(|i| (x[i] - c[i]) * (0..n).map(|j| w[i * n + j] * (x[j] - c[j])).sum::<f64>())
        .sum()
}

/// `out = 2 W (x - c)`.
fn affine(w: &DMatrix<f64>, x: &[f64], c: &[f64], out: &mut [f64]) {
    let n = x.len();
    let w = w.as_slice();
    for (i, o) in out.iter_mut().enumerate() {
        *o = 2.0 * (0..n).map(|j| w[i * n + j] * (x[j] - c[j])).sum::<f64>();
    }
}

/// `(2 W (x - c), 2 W)`, the gradient and Hessian of `(x - c)' W (x - c)` for a symmetric `W`
/// (row-major).
pub(crate) fn value_derivatives(w: &DMatrix<f64>, x: &[f64], c: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut vx = vec![0.0; x.len()];
    affine(w, x, c, &mut vx);
    (vx, w.as_slice().iter().map(|v| 2.0 * v).collect())
}

/// Writes `2 W` (row-major, `W` symmetric) into every block of `dst`.
fn fill_repeated(dst: &mut [f64], w: &DMatrix<f64>) {
    let w = w.as_slice();
    for chunk in dst.chunks_exact_mut(w.len()) {
        for (d, v) in chunk.iter_mut().zip(w) {
            *d = 2.0 * v;
        }
    }
}
