//! The control-limited iLQR backward pass over a whole trajectory.
//!
//! From `V_x`, `V_xx` at step k+1 (the terminal cost at k = H):
//!
//! ```text
//! Q_x  = l_x  + A'V_x          Q_u  = l_u  + B'V_x
//! Q_xx = l_xx + A'V_xx A       Q_uu = l_uu + B'V_xx B       Q_ux = l_ux + B'V_xx A
//! k    = argmin_{lower - ū <= δu <= upper - ū} 1/2 δu'(Q_uu + μI)δu + Q_u'δu   (box-QP)
//! K_f  = -(Q_uu + μI)_ff^-1 Q_ux,f,   K_c = 0   (rows of clamped controls are zero)
//! V_x  = Q_x  + K'Q_uu k + K'Q_u + Q_ux'k
//! V_xx = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K
//! ΔV  += [k'Q_u, 1/2 k'Q_uu k]
//! ```
//!
//! (Tassa, Mansard & Todorov 2014, with the regularization on `Q_uu`.)

use nalgebra::{DMatrix, DVector};

use crate::boxqp::{BoxQp, BoxQpOptions};
use crate::cost::StageDerivatives;
use crate::error::{Error, Result, ensure_len};

/// The output of a backward pass: feed-forward `k` (H x m), gains `K` (H x m x n), and the
/// expected-reduction coefficients `ΔV = [Σ k'Q_u, Σ 1/2 k'Q_uu k]`.
#[derive(Debug, Clone)]
pub struct Gains {
    /// Feed-forward terms `k_k`, row-major H x m.
    pub kff: Vec<f64>,
    /// Feedback gains `K_k`, row-major H x m x n.
    pub gains: Vec<f64>,
    /// `[Σ k'Q_u, Σ 1/2 k'Q_uu k]`: a step α changes the cost by about `α ΔV_0 + α² ΔV_1`.
    pub dv: [f64; 2],
}

impl Gains {
    /// Zeroed gains for `h` steps.
    pub fn zeros(h: usize, n: usize, m: usize) -> Self {
        Self {
            kff: vec![0.0; h * m],
            gains: vec![0.0; h * m * n],
            dv: [0.0; 2],
        }
    }
}

/// A reusable backward pass for n states and m controls; it allocates only in
/// [`BackwardPass::new`].
#[derive(Debug, Clone)]
pub struct BackwardPass {
    n: usize,
    m: usize,
    qp: BoxQp,
    vx: DVector<f64>,
    vxx: DMatrix<f64>,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    qx: DVector<f64>,
    qu: DVector<f64>,
    qxx: DMatrix<f64>,
    quu: DMatrix<f64>,
    qux: DMatrix<f64>,
    vxx_a: DMatrix<f64>,
    vxx_b: DMatrix<f64>,
    k: DVector<f64>,
    gain: DMatrix<f64>,
    work_m: DVector<f64>,
    work_mn: DMatrix<f64>,
    quu_reg: Vec<f64>,
    du_lower: Vec<f64>,
    du_upper: Vec<f64>,
    rhs: Vec<f64>,
}

/// The per-trajectory inputs of a backward pass (flat, row-major, H steps).
#[derive(Debug, Clone, Copy)]
pub struct PassInputs<'a> {
    /// `A_k`, H x n x n.
    pub a: &'a [f64],
    /// `B_k`, H x n x m.
    pub b: &'a [f64],
    /// The stage-cost derivatives.
    pub derivs: &'a StageDerivatives,
    /// The terminal `V_x` (n).
    pub vx_final: &'a [f64],
    /// The terminal `V_xx` (n x n).
    pub vxx_final: &'a [f64],
    /// The nominal controls `ū_k`, H x m.
    pub us: &'a [f64],
    /// The lower control bound (m).
    pub lower: &'a [f64],
    /// The upper control bound (m).
    pub upper: &'a [f64],
}

impl BackwardPass {
    /// A backward pass for n states and m controls.
    pub fn new(n: usize, m: usize) -> Self {
        Self {
            n,
            m,
            qp: BoxQp::new(m, BoxQpOptions::default()),
            vx: DVector::zeros(n),
            vxx: DMatrix::zeros(n, n),
            a: DMatrix::zeros(n, n),
            b: DMatrix::zeros(n, m),
            qx: DVector::zeros(n),
            qu: DVector::zeros(m),
            qxx: DMatrix::zeros(n, n),
            quu: DMatrix::zeros(m, m),
            qux: DMatrix::zeros(m, n),
            vxx_a: DMatrix::zeros(n, n),
            vxx_b: DMatrix::zeros(n, m),
            k: DVector::zeros(m),
            gain: DMatrix::zeros(m, n),
            work_m: DVector::zeros(m),
            work_mn: DMatrix::zeros(m, n),
            quu_reg: vec![0.0; m * m],
            du_lower: vec![0.0; m],
            du_upper: vec![0.0; m],
            rhs: vec![0.0; m],
        }
    }

    /// Runs the recursion from k = H-1 down to 0 with regularization `mu`, writing into `out`.
    ///
    /// `out.kff` holds the warm start of each box-QP on entry (zeros are fine). Returns
    /// [`Error::NotPositiveDefinite`] when some `Q_uu + μI` has a non-positive-definite free
    /// block, which tells the caller to raise `mu`.
    pub fn run(&mut self, p: &PassInputs<'_>, mu: f64, out: &mut Gains) -> Result<()> {
        let (n, m) = (self.n, self.m);
        let h = self.check(p, out)?;
        load_vec(&mut self.vx, p.vx_final);
        load_rm(&mut self.vxx, p.vxx_final);
        out.dv = [0.0; 2];
        for k in (0..h).rev() {
            load_rm(&mut self.a, &p.a[k * n * n..(k + 1) * n * n]);
            load_rm(&mut self.b, &p.b[k * n * m..(k + 1) * n * m]);
            self.q_terms(p.derivs, k);
            self.solve_controls(p, k, mu, &mut out.kff[k * m..(k + 1) * m])
                .map_err(|_| {
                    Error::NotPositiveDefinite(format!("Q_uu + mu I at step {k} (mu = {mu:e})"))
                })?;
            store_rm(&self.gain, &mut out.gains[k * m * n..(k + 1) * m * n]);
            out.dv[0] += self.k.dot(&self.qu);
            self.work_m.gemv(1.0, &self.quu, &self.k, 0.0);
            out.dv[1] += 0.5 * self.k.dot(&self.work_m);
            self.update_value();
        }
        Ok(())
    }

    /// Checks every input length; returns H.
    fn check(&self, p: &PassInputs<'_>, out: &Gains) -> Result<usize> {
        let (n, m) = (self.n, self.m);
        let h = p.us.len() / m;
        ensure_len("U", p.us, h * m)?;
        ensure_len("A", p.a, h * n * n)?;
        ensure_len("B", p.b, h * n * m)?;
        ensure_len("l_x", &p.derivs.lx, h * n)?;
        ensure_len("l_u", &p.derivs.lu, h * m)?;
        ensure_len("l_xx", &p.derivs.lxx, h * n * n)?;
        ensure_len("l_uu", &p.derivs.luu, h * m * m)?;
        ensure_len("l_ux", &p.derivs.lux, h * m * n)?;
        ensure_len("V_x", p.vx_final, n)?;
        ensure_len("V_xx", p.vxx_final, n * n)?;
        ensure_len("lower", p.lower, m)?;
        ensure_len("upper", p.upper, m)?;
        ensure_len("k (output)", &out.kff, h * m)?;
        ensure_len("K (output)", &out.gains, h * m * n)?;
        Ok(h)
    }

    /// Forms `Q_x, Q_u, Q_xx, Q_uu, Q_ux` at step k from `A, B, V_x, V_xx` and `l`.
    fn q_terms(&mut self, d: &StageDerivatives, k: usize) {
        let (n, m) = (self.n, self.m);
        load_vec(&mut self.qx, &d.lx[k * n..(k + 1) * n]);
        self.qx.gemv_tr(1.0, &self.a, &self.vx, 1.0);
        load_vec(&mut self.qu, &d.lu[k * m..(k + 1) * m]);
        self.qu.gemv_tr(1.0, &self.b, &self.vx, 1.0);
        self.vxx_a.gemm(1.0, &self.vxx, &self.a, 0.0);
        self.vxx_b.gemm(1.0, &self.vxx, &self.b, 0.0);
        load_rm(&mut self.qxx, &d.lxx[k * n * n..(k + 1) * n * n]);
        self.qxx.gemm_tr(1.0, &self.a, &self.vxx_a, 1.0);
        load_rm(&mut self.quu, &d.luu[k * m * m..(k + 1) * m * m]);
        self.quu.gemm_tr(1.0, &self.b, &self.vxx_b, 1.0);
        load_rm(&mut self.qux, &d.lux[k * m * n..(k + 1) * m * n]);
        self.qux.gemm_tr(1.0, &self.b, &self.vxx_a, 1.0);
    }

    /// Solves the box-QP for `k` (warm-started from `kff`) and the gains `K` of the free rows.
    fn solve_controls(
        &mut self,
        p: &PassInputs<'_>,
        k: usize,
        mu: f64,
        kff: &mut [f64],
    ) -> Result<()> {
        let (n, m) = (self.n, self.m);
        for i in 0..m {
            for j in 0..m {
                self.quu_reg[i * m + j] = self.quu[(i, j)] + if i == j { mu } else { 0.0 };
            }
            self.du_lower[i] = p.lower[i] - p.us[k * m + i];
            self.du_upper[i] = p.upper[i] - p.us[k * m + i];
        }
        self.qp.solve(
            &self.quu_reg,
            self.qu.as_slice(),
            &self.du_lower,
            &self.du_upper,
            kff,
        )?;
        load_vec(&mut self.k, kff);
        self.gain.fill(0.0);
        let free = self.qp.free();
        let nf = free.iter().filter(|&&f| f).count();
        for j in 0..n {
            for (a, i) in (0..m).filter(|&i| free[i]).enumerate() {
                self.rhs[a] = -self.qux[(i, j)];
            }
            self.qp.solve_free(&mut self.rhs[..nf]);
            for (a, i) in (0..m).filter(|&i| free[i]).enumerate() {
                self.gain[(i, j)] = self.rhs[a];
            }
        }
        Ok(())
    }

    /// `V_x = Q_x + K'(Q_uu k + Q_u) + Q_ux'k`, `V_xx = Q_xx + K'(Q_uu K + Q_ux) + Q_ux'K`,
    /// symmetrized.
    fn update_value(&mut self) {
        self.work_m.gemv(1.0, &self.quu, &self.k, 0.0);
        self.work_m += &self.qu;
        self.vx.copy_from(&self.qx);
        self.vx.gemv_tr(1.0, &self.gain, &self.work_m, 1.0);
        self.vx.gemv_tr(1.0, &self.qux, &self.k, 1.0);
        self.work_mn.copy_from(&self.qux);
        self.work_mn.gemm(1.0, &self.quu, &self.gain, 1.0);
        self.vxx.copy_from(&self.qxx);
        self.vxx.gemm_tr(1.0, &self.gain, &self.work_mn, 1.0);
        self.vxx.gemm_tr(1.0, &self.qux, &self.gain, 1.0);
        let n = self.n;
        for i in 0..n {
            for j in i + 1..n {
                let s = 0.5 * (self.vxx[(i, j)] + self.vxx[(j, i)]);
                self.vxx[(i, j)] = s;
                self.vxx[(j, i)] = s;
            }
        }
    }
}

/// Copies a row-major slice into a column-major nalgebra matrix of the same shape.
fn load_rm(dst: &mut DMatrix<f64>, src: &[f64]) {
    let (r, c) = dst.shape();
    for i in 0..r {
        for j in 0..c {
            dst[(i, j)] = src[i * c + j];
        }
    }
}

/// Copies a nalgebra matrix into a row-major slice.
fn store_rm(src: &DMatrix<f64>, dst: &mut [f64]) {
    let c = src.ncols();
    for i in 0..src.nrows() {
        for j in 0..c {
            dst[i * c + j] = src[(i, j)];
        }
    }
}

/// Copies a slice into a vector of the same length.
fn load_vec(dst: &mut DVector<f64>, src: &[f64]) {
    dst.as_mut_slice().copy_from_slice(src);
}
