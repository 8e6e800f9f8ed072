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
//!
//! [`BackwardPass::run_with_unclamped`] also returns each step's unconstrained minimizer
//! `k̃ = -(Q_uu + μI)^-1 Q_u`, `K̃ = -(Q_uu + μI)^-1 Q_ux`, for laws used away from the
//! nominal (the memory's C-TI): `clip(ū + k̃ + K̃ δx)` minimizes the step's model over the
//! box exactly when m = 1, where the clamped-row gains answer no deviation at all.

use crate::boxqp::{BoxQp, BoxQpOptions, check_box};
use crate::cost::StageDerivatives;
use crate::dense::{
    Dim, Dynamic, Fixed, all_finite, chol_solve, chol_solve_rows, cholesky_in_place, dot, gemv_acc,
    mirror_lower_in_place, prefetch_l2, symmetric_part_lower,
};
use crate::error::{Error, Result, buffer_len, ensure_len};
use crate::products::{Block, Faer, HandWritten, Kernels, Products};

/// The output of a backward pass: feed-forward `k` (H x m), gains `K` (H x m x n), the
/// regularized control Hessians `Q_uu + μI` (H x m x m) they were solved with, and the
/// expected-reduction coefficients `ΔV = [Σ k'Q_u, Σ 1/2 k'Q_uu k]`.
///
/// One step of `x' = x + u` with `l_uu = 2`, `l_u = -8` and `V_xx = 2` has `Q_uu = 4`,
/// `Q_u = -8` and `Q_ux = 2`: the free step `k = 2` is clamped by `u <= 1` to `k = 1`, its
/// gain row is zero, and `ΔV = [k Q_u, k² Q_uu / 2] = [-8, 2]`:
///
/// ```
/// use mbilqr_core::{BackwardPass, Gains, PassInputs, StageDerivatives};
/// let mut d = StageDerivatives::zeros(1, 1, 1).unwrap();
/// (d.luu[0], d.lu[0]) = (2.0, -8.0);
/// let p = PassInputs { a: &[1.0], b: &[1.0], derivs: &d, vx_final: &[0.0], vxx_final: &[2.0],
///     us: &[0.0], lower: &[-1.0], upper: &[1.0] };
/// let mut out = Gains::zeros(1, 1, 1).unwrap();
/// BackwardPass::new(1, 1).unwrap().run(&p, 0.0, &mut out).unwrap();
/// assert_eq!((out.kff, out.gains, out.dv, out.quu), (vec![1.0], vec![0.0], [-8.0, 2.0], vec![4.0]));
/// ```
#[derive(Debug, Clone)]
pub struct Gains {
    /// Feed-forward terms `k_k`, row-major H x m.
    pub kff: Vec<f64>,
    /// Feedback gains `K_k`, row-major H x m x n.
    pub gains: Vec<f64>,
    /// `Q_uu,k + μI`, row-major H x m x m: the Hessian of step k's box-QP (the same in the
    /// unclamped law of [`BackwardPass::run_with_unclamped`]), what the memory's exact law
    /// for m >= 2 projects with.
    pub quu: Vec<f64>,
    /// `[Σ k'Q_u, Σ 1/2 k'Q_uu k]`: a step α changes the cost by about `α ΔV_0 + α² ΔV_1`.
    pub dv: [f64; 2],
}

impl Gains {
    /// Zeroed gains for `h` steps.
    ///
    /// Errors: sizes whose product overflows ([`Error::InvalidArgument`]).
    pub fn zeros(h: usize, n: usize, m: usize) -> Result<Self> {
        Ok(Self {
            kff: vec![0.0; buffer_len("k", &[h, m])?],
            gains: vec![0.0; buffer_len("K", &[h, m, n])?],
            quu: vec![0.0; buffer_len("Q_uu", &[h, m, m])?],
            dv: [0.0; 2],
        })
    }
}

/// The value derivatives of a backward pass at every step (flat, row-major): `V_x,k` (H x n)
/// and `V_xx,k` (H x n x n), the gradient and Hessian of the pass's quadratic model of the
/// cost-to-go from step k, `V_k(x̄_k + δx) ≈ V_k + V_x,k'δx + 1/2 δx'V_xx,k δx`, i.e. the
/// `V_x`, `V_xx` of the module docs after the update at step k (`V_x,H`, `V_xx,H` are the
/// terminal inputs and are not stored).
///
/// One step of `x' = x + u` with `l_xx = 2`, `l_uu = 2`, `V_xx,1 = 2` has `Q_xx = 4`,
/// `Q_uu = 4`, `Q_ux = 2`, `K = -1/2`, so `V_xx,0 = Q_xx - Q_ux²/Q_uu = 3`:
///
/// ```
/// use mbilqr_core::{BackwardPass, Gains, PassInputs, StageDerivatives, ValueDerivatives};
/// let mut d = StageDerivatives::zeros(1, 1, 1).unwrap();
/// (d.lxx[0], d.luu[0]) = (2.0, 2.0);
/// let p = PassInputs { a: &[1.0], b: &[1.0], derivs: &d, vx_final: &[0.0], vxx_final: &[2.0],
///     us: &[0.0], lower: &[f64::NEG_INFINITY], upper: &[f64::INFINITY] };
/// let (mut out, mut values) = (Gains::zeros(1, 1, 1).unwrap(), ValueDerivatives::zeros(1, 1).unwrap());
/// BackwardPass::new(1, 1).unwrap().run_with_values(&p, 0.0, &mut out, None, &mut values).unwrap();
/// assert_eq!((values.vx, values.vxx), (vec![0.0], vec![3.0]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ValueDerivatives {
    /// `V_x,k`, H x n.
    pub vx: Vec<f64>,
    /// `V_xx,k`, H x n x n (symmetric).
    pub vxx: Vec<f64>,
}

impl ValueDerivatives {
    /// Zeroed value derivatives for `h` steps of `n` states.
    ///
    /// Errors: sizes whose product overflows ([`Error::InvalidArgument`]).
    pub fn zeros(h: usize, n: usize) -> Result<Self> {
        Ok(Self {
            vx: vec![0.0; buffer_len("V_x", &[h, n])?],
            vxx: vec![0.0; buffer_len("V_xx", &[h, n, n])?],
        })
    }
}

/// The options of [`BackwardPass::run_fresh`] (the binding's `backward_pass`).
///
/// With `Q_uu = 2` and `Q_u = -1` (one step of `x' = x + u`, `l_uu = 2`, `l_u = -1`, `V = 0`),
/// the step is `k = -Q_u / (Q_uu + μ)`: 1/2 by default, 1/3 with `μ = 1`:
///
/// ```
/// use mbilqr_core::{BackwardPass, PassInputs, PassOptions, StageDerivatives};
/// let mut d = StageDerivatives::zeros(1, 1, 1).unwrap();
/// (d.luu[0], d.lu[0]) = (2.0, -1.0);
/// let p = PassInputs { a: &[1.0], b: &[1.0], derivs: &d, vx_final: &[0.0], vxx_final: &[0.0],
///     us: &[0.0], lower: &[f64::NEG_INFINITY], upper: &[f64::INFINITY] };
/// let mut pass = BackwardPass::new(1, 1).unwrap();
/// let (plain, none) = pass.run_fresh(&p, PassOptions::default()).unwrap();
/// assert_eq!((plain.kff, none.is_none()), (vec![0.5], true));
/// let (_, free) = pass.run_fresh(&p, PassOptions { mu: 1.0, unclamped: true }).unwrap();
/// assert!((free.unwrap().kff[0] - 1.0 / 3.0).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PassOptions {
    /// The regularization `μ >= 0` on the diagonal of `Q_uu` (default 0: none).
    pub mu: f64,
    /// Whether to also compute the unclamped law of [`BackwardPass::run_with_unclamped`]
    /// (default false).
    pub unclamped: bool,
}

/// A reusable backward pass for n states and m controls; it allocates only in
/// [`BackwardPass::new`]. All workspaces are flat and row-major.
///
/// For `x' = a x + b u` with stage cost `q x² + r u²` and terminal value `p_2 x²`, around the
/// zero trajectory, the gains are LQR's, `K_k = -a b p_{k+1} / (r + b² p_{k+1})`, after the
/// Riccati step `p_1 = q + a² p_2 - (a b p_2)² / (r + b² p_2)`:
///
/// ```
/// use mbilqr_core::{BackwardPass, Gains, PassInputs, StageDerivatives};
/// let (a, b, q, r, p2) = (1.2, 0.5, 2.0, 0.3, 1.0);
/// let mut d = StageDerivatives::zeros(2, 1, 1).unwrap();
/// d.lxx.fill(2.0 * q);
/// d.luu.fill(2.0 * r);
/// let p = PassInputs { a: &[a, a], b: &[b, b], derivs: &d, vx_final: &[0.0], vxx_final: &[2.0 * p2],
///     us: &[0.0; 2], lower: &[f64::NEG_INFINITY], upper: &[f64::INFINITY] };
/// let mut out = Gains::zeros(2, 1, 1).unwrap();
/// BackwardPass::new(1, 1).unwrap().run(&p, 0.0, &mut out).unwrap();
/// let gain = |p: f64| -a * b * p / (r + b * b * p);
/// let p1 = q + a * a * p2 - (a * b * p2).powi(2) / (r + b * b * p2);
/// assert!((out.gains[1] - gain(p2)).abs() < 1e-12 && (out.gains[0] - gain(p1)).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct BackwardPass {
    n: usize,
    m: usize,
    kernels: Kernels,
    /// Whether the `faer` path runs its AVX2 build ([`BackwardPass::run_faer`]): where the
    /// CPU has AVX2.
    avx2: bool,
    qp: BoxQp,
    vx: Vec<f64>,
    vxx: Vec<f64>,
    qx: Vec<f64>,
    qu: Vec<f64>,
    qxx: Vec<f64>,
    quu: Vec<f64>,
    qux: Vec<f64>,
    vxx_a: Vec<f64>,
    vxx_b: Vec<f64>,
    /// `V_xx [A B]` (`n x (n + m)`), `B' V_xx [A B]` (`m x (n + m)`), and the stacks
    /// `[K; Q_ux]`, `[W; K]` (`2m x n`): the fused products of the `faer` path.
    vxx_ab: Vec<f64>,
    big: Vec<f64>,
    stack_l: Vec<f64>,
    stack_r: Vec<f64>,
    work_m: Vec<f64>,
    work_mn: Vec<f64>,
    quu_reg: Vec<f64>,
    du_lower: Vec<f64>,
    du_upper: Vec<f64>,
    rhs_rows: Vec<f64>,
    chol: Vec<f64>,
}

/// The outputs of one pass: the box-QP law, and optionally the unclamped law and the value
/// derivatives.
struct Outputs<'o> {
    out: &'o mut Gains,
    unclamped: Option<&'o mut Gains>,
    values: Option<&'o mut ValueDerivatives>,
}

/// The per-trajectory inputs of a backward pass (flat, row-major, H steps).
///
/// The bounds hold for the new control `ū + k`: from `ū = 0.75`, the pull of `l = (u - 2)²`
/// (`l_u = 2 (ū - 2) = -2.5`, `l_uu = 2`) towards `u = 2` stops at `u <= 1`, so `k = 0.25`:
///
/// ```
/// use mbilqr_core::{BackwardPass, Gains, PassInputs, StageDerivatives};
/// let mut d = StageDerivatives::zeros(1, 1, 1).unwrap();
/// (d.luu[0], d.lu[0]) = (2.0, -2.5);
/// let p = PassInputs { a: &[1.0], b: &[1.0], derivs: &d, vx_final: &[0.0], vxx_final: &[0.0],
///     us: &[0.75], lower: &[-1.0], upper: &[1.0] };
/// let mut out = Gains::zeros(1, 1, 1).unwrap();
/// BackwardPass::new(1, 1).unwrap().run(&p, 0.0, &mut out).unwrap();
/// assert_eq!(out.kff, [0.25]);
/// let short = PassInputs { us: &[0.75, 0.0], ..p }; // two steps, but A and B of one
/// assert!(BackwardPass::new(1, 1).unwrap().run(&short, 0.0, &mut out).is_err());
/// ```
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
    ///
    /// Errors: `n` or `m` zero ([`Error::Shape`]), or too large for the `n x n` workspaces
    /// ([`Error::InvalidArgument`]).
    pub fn new(n: usize, m: usize) -> Result<Self> {
        Self::with_kernels(n, m, Kernels::Auto)
    }

    /// [`BackwardPass::new`] with the products of each step (`A'V_xx A`, `B'V_xx A`, ...)
    /// by the given [`Kernels`] (`Auto` in [`BackwardPass::new`]).
    ///
    /// Errors: as [`BackwardPass::new`].
    pub fn with_kernels(n: usize, m: usize, kernels: Kernels) -> Result<Self> {
        if n == 0 || m == 0 {
            return Err(Error::Shape(format!(
                "a backward pass needs n, m >= 1, not n = {n}, m = {m}"
            )));
        }
        buffer_len("the backward-pass workspaces", &[n.max(m), n.max(m)])?;
        Ok(Self {
            n,
            m,
            kernels,
            avx2: has_avx2(),
            qp: BoxQp::new(m, BoxQpOptions::default())?,
            vx: vec![0.0; n],
            vxx: vec![0.0; n * n],
            qx: vec![0.0; n],
            qu: vec![0.0; m],
            qxx: vec![0.0; n * n],
            quu: vec![0.0; m * m],
            qux: vec![0.0; m * n],
            vxx_a: vec![0.0; n * n],
            vxx_b: vec![0.0; n * m],
            vxx_ab: vec![0.0; n * (n + m)],
            big: vec![0.0; m * (n + m)],
            stack_l: vec![0.0; 2 * m * n],
            stack_r: vec![0.0; 2 * m * n],
            work_m: vec![0.0; m],
            work_mn: vec![0.0; m * n],
            quu_reg: vec![0.0; m * m],
            du_lower: vec![0.0; m],
            du_upper: vec![0.0; m],
            rhs_rows: vec![0.0; m * n],
            chol: vec![0.0; m * m],
        })
    }

    /// Runs the recursion from k = H-1 down to 0 with regularization `mu`, writing into `out`.
    ///
    /// `out.kff` holds the warm start of each box-QP on entry (zeros are fine). Returns
    /// [`Error::NotPositiveDefinite`] when some `Q_uu + μI` has a non-positive-definite free
    /// block, which tells the caller to raise `mu`.
    ///
    /// Errors on bad input: lengths that do not fit `n`, `m` and `H = len(us) / m`
    /// ([`Error::Shape`]), a non-finite input or warm start ([`Error::NonFinite`]; a step's
    /// inputs are checked when the recursion reaches that step, so the later steps' outputs
    /// are then already written), and a `mu` that is not finite and `>= 0` or bounds rejected
    /// by [`check_box`] ([`Error::InvalidArgument`]).
    pub fn run(&mut self, p: &PassInputs<'_>, mu: f64, out: &mut Gains) -> Result<()> {
        self.run_opt(p, mu, out, None, None)
    }

    /// [`BackwardPass::run`], and also each step's unconstrained minimizer of
    /// `1/2 δu'(Q_uu + μI)δu + δu'(Q_u + Q_ux δx)` into `unclamped`: `k̃ = -(Q_uu + μI)^-1 Q_u`,
    /// `K̃ = -(Q_uu + μI)^-1 Q_ux` (its `dv` is left zero). The value recursion still uses the
    /// box-QP's `k` and `K`. Needs the whole `Q_uu + μI` positive definite.
    pub fn run_with_unclamped(
        &mut self,
        p: &PassInputs<'_>,
        mu: f64,
        out: &mut Gains,
        unclamped: &mut Gains,
    ) -> Result<()> {
        self.check_lengths(p, unclamped)?;
        unclamped.dv = [0.0; 2];
        self.run_opt(p, mu, out, Some(unclamped), None)
    }

    /// [`BackwardPass::run`] (with the unclamped law of [`BackwardPass::run_with_unclamped`]
    /// when `unclamped` is given), and also each step's value derivatives into `values`.
    ///
    /// Errors: as [`BackwardPass::run`], and `values` not of `H x n` and `H x n x n` values
    /// ([`Error::Shape`]).
    pub fn run_with_values(
        &mut self,
        p: &PassInputs<'_>,
        mu: f64,
        out: &mut Gains,
        unclamped: Option<&mut Gains>,
        values: &mut ValueDerivatives,
    ) -> Result<()> {
        let h = self.check_lengths(p, out)?;
        let n = self.n;
        ensure_len("V_x (output)", &values.vx, h * n)?;
        ensure_len("V_xx (output)", &values.vxx, h * n * n)?;
        if let Some(free) = unclamped {
            self.check_lengths(p, free)?;
            free.dv = [0.0; 2];
            return self.run_opt(p, mu, out, Some(free), Some(values));
        }
        self.run_opt(p, mu, out, None, Some(values))
    }

    /// One pass under `options` from zero warm starts, into new [`Gains`]: the box-QP law,
    /// and the unclamped one when `options.unclamped` (see [`BackwardPass::run_with_unclamped`]).
    ///
    /// Errors: as [`BackwardPass::run`], and an `H x m x n` too large to allocate
    /// ([`Error::InvalidArgument`]).
    pub fn run_fresh(
        &mut self,
        p: &PassInputs<'_>,
        options: PassOptions,
    ) -> Result<(Gains, Option<Gains>)> {
        let h = p.us.len() / self.m;
        let mut out = Gains::zeros(h, self.n, self.m)?;
        if options.unclamped {
            let mut free = Gains::zeros(h, self.n, self.m)?;
            self.run_with_unclamped(p, options.mu, &mut out, &mut free)?;
            Ok((out, Some(free)))
        } else {
            self.run(p, options.mu, &mut out)?;
            Ok((out, None))
        }
    }

    /// [`BackwardPass::run`] with optional unclamped and value outputs.
    fn run_opt(
        &mut self,
        p: &PassInputs<'_>,
        mu: f64,
        out: &mut Gains,
        unclamped: Option<&mut Gains>,
        values: Option<&mut ValueDerivatives>,
    ) -> Result<()> {
        let h = self.check(p, mu, out)?;
        let o = Outputs {
            out,
            unclamped,
            values,
        };
        // Monomorphized for single-control systems with up to 8 states, so that the small
        // kernels unroll; any other size takes the same code with run-time dimensions, and
        // with `faer`'s products where `Kernels::faer_for_pass` says so.
        if self.kernels.faer_for_pass(self.n, self.m) {
            return self.run_faer(h, p, mu, o);
        }
        match (self.n, self.m) {
            (1, 1) => self.run_dims::<HandWritten>(Fixed::<1>, Fixed::<1>, h, p, mu, o),
            (2, 1) => self.run_dims::<HandWritten>(Fixed::<2>, Fixed::<1>, h, p, mu, o),
            (3, 1) => self.run_dims::<HandWritten>(Fixed::<3>, Fixed::<1>, h, p, mu, o),
            (4, 1) => self.run_dims::<HandWritten>(Fixed::<4>, Fixed::<1>, h, p, mu, o),
            (5, 1) => self.run_dims::<HandWritten>(Fixed::<5>, Fixed::<1>, h, p, mu, o),
            (6, 1) => self.run_dims::<HandWritten>(Fixed::<6>, Fixed::<1>, h, p, mu, o),
            (7, 1) => self.run_dims::<HandWritten>(Fixed::<7>, Fixed::<1>, h, p, mu, o),
            (8, 1) => self.run_dims::<HandWritten>(Fixed::<8>, Fixed::<1>, h, p, mu, o),
            (n, m) => self.run_dims::<HandWritten>(Dynamic(n), Dynamic(m), h, p, mu, o),
        }
    }

    /// The recursion with `faer`'s products, in its AVX2 build where the CPU has AVX2: the
    /// pass's own loops between the products (the copies, sums and finiteness checks, the
    /// symmetrization, the Cholesky solves of the gains) then run four lanes wide instead of
    /// the x86-64 baseline's two. Rust contracts no product into an FMA and reorders no sum,
    /// so both builds give the same bits (tested).
    fn run_faer(&mut self, h: usize, p: &PassInputs<'_>, mu: f64, o: Outputs<'_>) -> Result<()> {
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU has AVX2 (`has_avx2`), the one feature
            // `run_faer_avx2` is compiled for.
            #[cfg(target_arch = "x86_64")]
            return unsafe { self.run_faer_avx2(h, p, mu, o) };
        }
        self.run_dims::<Faer>(Dynamic(self.n), Dynamic(self.m), h, p, mu, o)
    }

    /// [`BackwardPass::run_faer`]'s recursion compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_faer_avx2(
        &mut self,
        h: usize,
        p: &PassInputs<'_>,
        mu: f64,
        o: Outputs<'_>,
    ) -> Result<()> {
        self.run_dims::<Faer>(Dynamic(self.n), Dynamic(self.m), h, p, mu, o)
    }

    /// The recursion of [`BackwardPass::run`] with the dimensions as `Dim`s.
    #[inline(always)]
    fn run_dims<P: Products>(
        &mut self,
        nd: impl Dim,
        md: impl Dim,
        h: usize,
        p: &PassInputs<'_>,
        mu: f64,
        o: Outputs<'_>,
    ) -> Result<()> {
        let (n, m) = (nd.get(), md.get());
        let Outputs {
            out,
            mut unclamped,
            mut values,
        } = o;
        self.vx.copy_from_slice(p.vx_final);
        self.vxx.copy_from_slice(p.vxx_final);
        out.dv = [0.0; 2];
        for k in (0..h).rev() {
            self.check_step(p, k)?;
            if P::FUSED && k > 0 {
                // Step k-1's inputs (19 kB at n = 30, m = 8) stream in while step k computes.
                self.prefetch_step(p, k - 1);
            }
            let a = &p.a[k * n * n..(k + 1) * n * n];
            let b = &p.b[k * n * m..(k + 1) * n * m];
            self.q_terms::<P>(n, m, a, b, p.derivs, k);
            let kff = &mut out.kff[k * m..(k + 1) * m];
            let gain = &mut out.gains[k * m * n..(k + 1) * m * n];
            self.solve_controls(n, m, p, k, mu, kff, gain)
                .map_err(|_| {
                    Error::NotPositiveDefinite(format!("Q_uu + mu I at step {k} (mu = {mu:e})"))
                })?;
            out.quu[k * m * m..(k + 1) * m * m].copy_from_slice(&self.quu_reg);
            if let Some(free) = unclamped.as_deref_mut() {
                self.unclamped_law(n, m, k, free).map_err(|_| {
                    Error::NotPositiveDefinite(format!(
                        "the whole Q_uu + mu I at step {k} (mu = {mu:e})"
                    ))
                })?;
            }
            self.work_m.fill(0.0);
            gemv_acc(&self.quu, m, m, kff, &mut self.work_m);
            out.dv[0] += dot(kff, &self.qu);
            out.dv[1] += 0.5 * dot(kff, &self.work_m);
            self.update_value::<P>(n, m, kff, gain);
            if let Some(v) = values.as_deref_mut() {
                v.vx[k * n..(k + 1) * n].copy_from_slice(&self.vx);
                v.vxx[k * n * n..(k + 1) * n * n].copy_from_slice(&self.vxx);
            }
        }
        Ok(())
    }

    /// Checks every input (see [`BackwardPass::run`]); returns H.
    fn check(&self, p: &PassInputs<'_>, mu: f64, out: &Gains) -> Result<usize> {
        let h = self.check_lengths(p, out)?;
        let inputs = [
            ("V_x", p.vx_final),
            ("V_xx", p.vxx_final),
            ("k (warm start)", &out.kff[..]),
        ];
        ensure_all_finite(&inputs)?;
        if !(mu >= 0.0 && mu.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "mu = {mu} must be finite and >= 0"
            )));
        }
        check_box("the control bounds", p.lower, p.upper)?;
        Ok(h)
    }

    /// Checks that step k's inputs are finite, as the recursion reaches them (each step's data
    /// is then read once, while it is in cache, rather than once more up front).
    #[inline(always)]
    fn check_step(&self, p: &PassInputs<'_>, k: usize) -> Result<()> {
        let (n, m, d) = (self.n, self.m, p.derivs);
        fn step(v: &[f64], k: usize, len: usize) -> &[f64] {
            &v[k * len..(k + 1) * len]
        }
        ensure_all_finite(&[
            ("A", step(p.a, k, n * n)),
            ("B", step(p.b, k, n * m)),
            ("l_x", step(&d.lx, k, n)),
            ("l_u", step(&d.lu, k, m)),
            ("l_xx", step(&d.lxx, k, n * n)),
            ("l_uu", step(&d.luu, k, m * m)),
            ("l_ux", step(&d.lux, k, m * n)),
            ("U", step(p.us, k, m)),
        ])
    }

    /// Prefetches step k's inputs into the second-level cache (a hint; see
    /// [`prefetch_l2`]), for the large steps of the `faer` path.
    #[inline(always)]
    fn prefetch_step(&self, p: &PassInputs<'_>, k: usize) {
        let (n, m, d) = (self.n, self.m, p.derivs);
        prefetch_l2(&p.a[k * n * n..(k + 1) * n * n]);
        prefetch_l2(&p.b[k * n * m..(k + 1) * n * m]);
        prefetch_l2(&d.lxx[k * n * n..(k + 1) * n * n]);
        prefetch_l2(&d.lux[k * m * n..(k + 1) * m * n]);
        prefetch_l2(&d.luu[k * m * m..(k + 1) * m * m]);
        prefetch_l2(&d.lx[k * n..(k + 1) * n]);
        prefetch_l2(&d.lu[k * m..(k + 1) * m]);
        prefetch_l2(&p.us[k * m..(k + 1) * m]);
    }

    /// Checks every input length against `n`, `m` and `H = len(us) / m`; returns H.
    fn check_lengths(&self, p: &PassInputs<'_>, out: &Gains) -> Result<usize> {
        let (n, m) = (self.n, self.m);
        let h = p.us.len() / m;
        let len = |dims: &[usize]| buffer_len("a trajectory input", dims);
        ensure_len("U", p.us, h * m)?;
        ensure_len("A", p.a, len(&[h, n, n])?)?;
        ensure_len("B", p.b, len(&[h, n, m])?)?;
        ensure_len("l_x", &p.derivs.lx, len(&[h, n])?)?;
        ensure_len("l_u", &p.derivs.lu, h * m)?;
        ensure_len("l_xx", &p.derivs.lxx, len(&[h, n, n])?)?;
        ensure_len("l_uu", &p.derivs.luu, len(&[h, m, m])?)?;
        ensure_len("l_ux", &p.derivs.lux, len(&[h, m, n])?)?;
        ensure_len("V_x", p.vx_final, n)?;
        ensure_len("V_xx", p.vxx_final, n * n)?;
        ensure_len("lower", p.lower, m)?;
        ensure_len("upper", p.upper, m)?;
        ensure_len("k (output)", &out.kff, h * m)?;
        ensure_len("K (output)", &out.gains, len(&[h, m, n])?)?;
        ensure_len("Q_uu (output)", &out.quu, len(&[h, m, m])?)?;
        Ok(h)
    }

    /// Forms `Q_x, Q_u, Q_xx, Q_uu, Q_ux` at step k from `A, B, V_x, V_xx` and `l`.
    #[inline(always)]
    fn q_terms<P: Products>(
        &mut self,
        n: usize,
        m: usize,
        a: &[f64],
        b: &[f64],
        d: &StageDerivatives,
        k: usize,
    ) {
        self.qx.copy_from_slice(&d.lx[k * n..(k + 1) * n]);
        P::gemv_t_acc(a, n, n, &self.vx, &mut self.qx);
        self.qu.copy_from_slice(&d.lu[k * m..(k + 1) * m]);
        P::gemv_t_acc(b, n, m, &self.vx, &mut self.qu);
        if P::FUSED {
            return self.q_second_order_fused::<P>(n, m, a, b, d, k);
        }
        P::gemm(&self.vxx, n, n, a, n, &mut self.vxx_a);
        P::gemm(&self.vxx, n, n, b, m, &mut self.vxx_b);
        self.qxx.copy_from_slice(&d.lxx[k * n * n..(k + 1) * n * n]);
        P::gemm_tn_acc(a, n, n, &self.vxx_a, n, &mut self.qxx);
        self.quu.copy_from_slice(&d.luu[k * m * m..(k + 1) * m * m]);
        P::gemm_tn_acc(b, n, m, &self.vxx_b, m, &mut self.quu);
        self.qux.copy_from_slice(&d.lux[k * m * n..(k + 1) * m * n]);
        P::gemm_tn_acc(b, n, m, &self.vxx_a, n, &mut self.qux);
    }

    /// `Q_xx = l_xx + A'V_xx A` and `[Q_ux Q_uu] = [l_ux l_uu] + B'V_xx [A B]` at step k in
    /// four products: `V_xx A` and `V_xx B` into the column blocks of `V_xx [A B]` (so that
    /// `[A B]` is never assembled), then `A'(V_xx A)` added to `l_xx` and `B'(V_xx [A B])`.
    /// `Q_xx` is symmetric, so only its lower triangle is formed, from `(l_xx + l_xx')/2` and
    /// half of `A'(V_xx A)`'s entries; it is written over `V_xx` (read no more at this step),
    /// where the value update starts from it. `A'V_xx B`, the transpose of `Q_ux`'s product,
    /// is not formed.
    #[inline(always)]
    fn q_second_order_fused<P: Products>(
        &mut self,
        n: usize,
        m: usize,
        a: &[f64],
        b: &[f64],
        d: &StageDerivatives,
        k: usize,
    ) {
        let w = n + m;
        let plain = |r, k, c, lda, ldb, ldc| Block {
            r,
            k,
            c,
            lda,
            ldb,
            ldc,
            a_t: false,
            accum: false,
            lower: false,
        };
        P::gemm_block(plain(n, n, n, n, n, w), &self.vxx, a, &mut self.vxx_ab);
        P::gemm_block(plain(n, n, m, n, m, w), &self.vxx, b, &mut self.vxx_ab[n..]);
        symmetric_part_lower(&mut self.vxx, &d.lxx[k * n * n..(k + 1) * n * n], n);
        let a_vxx_a = Block {
            a_t: true,
            accum: true,
            lower: true,
            ..plain(n, n, n, n, w, n)
        };
        P::gemm_block(a_vxx_a, a, &self.vxx_ab, &mut self.vxx);
        let b_vxx_ab = Block {
            a_t: true,
            ..plain(m, n, w, m, w, w)
        };
        P::gemm_block(b_vxx_ab, b, &self.vxx_ab, &mut self.big);
        let (lux, luu) = (
            &d.lux[k * m * n..(k + 1) * m * n],
            &d.luu[k * m * m..(k + 1) * m * m],
        );
        let blocks = self
            .qux
            .chunks_exact_mut(n)
            .zip(self.quu.chunks_exact_mut(m));
        let l_rows = lux.chunks_exact(n).zip(luu.chunks_exact(m));
        for (((qux, quu), (lux, luu)), big) in blocks.zip(l_rows).zip(self.big.chunks_exact(w)) {
            add_into(qux, lux, &big[..n]);
            add_into(quu, luu, &big[n..]);
        }
    }

    /// Solves the box-QP for `k` (warm-started from `kff`) and the gains `K` of the free rows;
    /// the rows of clamped controls are zero.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn solve_controls(
        &mut self,
        n: usize,
        m: usize,
        p: &PassInputs<'_>,
        k: usize,
        mu: f64,
        kff: &mut [f64],
        gain: &mut [f64],
    ) -> Result<()> {
        self.quu_reg.copy_from_slice(&self.quu);
        for i in 0..m {
            self.quu_reg[i * m + i] += mu;
            self.du_lower[i] = p.lower[i] - p.us[k * m + i];
            self.du_upper[i] = p.upper[i] - p.us[k * m + i];
        }
        self.qp
            .solve_checked(&self.quu_reg, &self.qu, &self.du_lower, &self.du_upper, kff)?;
        gain.fill(0.0);
        let free = self.qp.free();
        // The rows -Q_ux,i of the free controls, solved together: K_f = -(Q_uu + μI)_ff^-1 Q_ux,f.
        let mut rows = self.rhs_rows.chunks_exact_mut(n);
        for (i, _) in free.iter().enumerate().filter(|(_, f)| **f) {
            let row = rows.next().expect("one row per control");
            for (r, q) in row.iter_mut().zip(&self.qux[i * n..(i + 1) * n]) {
                *r = -q;
            }
        }
        let nf = free.iter().filter(|&&f| f).count();
        self.qp
            .solve_free_rows_checked(&mut self.rhs_rows[..nf * n], n);
        let mut solved = self.rhs_rows.chunks_exact(n);
        for (i, _) in free.iter().enumerate().filter(|(_, f)| **f) {
            let row = solved.next().expect("one row per free control");
            gain[i * n..(i + 1) * n].copy_from_slice(row);
        }
        Ok(())
    }

    /// `k̃ = -(Q_uu + μI)^-1 Q_u` and `K̃ = -(Q_uu + μI)^-1 Q_ux` at step k into `free` (after
    /// [`BackwardPass::solve_controls`], which forms `Q_uu + μI`).
    #[inline(always)]
    fn unclamped_law(&mut self, n: usize, m: usize, k: usize, free: &mut Gains) -> Result<()> {
        self.chol.copy_from_slice(&self.quu_reg);
        if !cholesky_in_place(&mut self.chol, m) {
            return Err(Error::NotPositiveDefinite("Q_uu + mu I".into()));
        }
        free.quu[k * m * m..(k + 1) * m * m].copy_from_slice(&self.quu_reg);
        let kff = &mut free.kff[k * m..(k + 1) * m];
        for (r, q) in kff.iter_mut().zip(&self.qu) {
            *r = -q;
        }
        chol_solve(&self.chol, m, kff);
        let gain = &mut free.gains[k * m * n..(k + 1) * m * n];
        for (g, q) in gain.iter_mut().zip(&self.qux) {
            *g = -q;
        }
        chol_solve_rows(&self.chol, m, gain, n);
        Ok(())
    }

    /// `V_x = Q_x + K'(Q_uu k + Q_u) + Q_ux'k`, `V_xx = Q_xx + K'(Q_uu K + Q_ux) + Q_ux'K`,
    /// symmetrized (with `faer`'s products, its lower triangle mirrored; else averaged).
    #[inline(always)]
    fn update_value<P: Products>(&mut self, n: usize, m: usize, kff: &[f64], gain: &[f64]) {
        for (w, q) in self.work_m.iter_mut().zip(&self.qu) {
            *w += q;
        }
        self.vx.copy_from_slice(&self.qx);
        P::gemv_t_acc(gain, m, n, &self.work_m, &mut self.vx);
        P::gemv_t_acc(&self.qux, m, n, kff, &mut self.vx);
        if P::FUSED {
            // `V_xx`'s lower triangle holds `Q_xx` (`q_second_order_fused`);
            // K'W + Q_ux'K = [K; Q_ux]' [W; K], one product, with W = Q_ux + Q_uu K formed in
            // its place in the stack. The sum is symmetric, so only its lower triangle is
            // added, and then mirrored.
            let mn = m * n;
            self.stack_r[..mn].copy_from_slice(&self.qux);
            P::gemm_acc(&self.quu, m, m, gain, n, &mut self.stack_r[..mn]);
            self.stack_r[mn..].copy_from_slice(gain);
            self.stack_l[..mn].copy_from_slice(gain);
            self.stack_l[mn..].copy_from_slice(&self.qux);
            let update = Block {
                r: n,
                k: 2 * m,
                c: n,
                lda: n,
                ldb: n,
                ldc: n,
                a_t: true,
                accum: true,
                lower: true,
            };
            P::gemm_block(update, &self.stack_l, &self.stack_r, &mut self.vxx);
            return mirror_lower_in_place(&mut self.vxx, n);
        }
        self.work_mn.copy_from_slice(&self.qux);
        P::gemm_acc(&self.quu, m, m, gain, n, &mut self.work_mn);
        self.vxx.copy_from_slice(&self.qxx);
        P::gemm_tn_acc(gain, m, n, &self.work_mn, n, &mut self.vxx);
        P::gemm_tn_acc(&self.qux, m, n, gain, n, &mut self.vxx);
        for i in 0..n {
            for j in i + 1..n {
                let s = 0.5 * (self.vxx[i * n + j] + self.vxx[j * n + i]);
                self.vxx[i * n + j] = s;
                self.vxx[j * n + i] = s;
            }
        }
    }
}

/// Whether this CPU has AVX2 (false off x86-64).
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// `out = a + b`, entry by entry.
#[inline(always)]
fn add_into(out: &mut [f64], a: &[f64], b: &[f64]) {
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = x + y;
    }
}

/// [`Error::NonFinite`] naming the first of `inputs` with a NaN or infinite value.
#[inline(always)]
fn ensure_all_finite(inputs: &[(&str, &[f64])]) -> Result<()> {
    match inputs.iter().find(|(_, values)| !all_finite(values)) {
        Some((what, _)) => Err(Error::NonFinite((*what).to_owned())),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random H-step problem: `A`, `B`, the derivatives (SPD `l_uu`, `l_xx`), `V_x`, `V_xx`
    /// and the nominal controls, with bounds tight enough that some controls saturate.
    struct Problem {
        a: Vec<f64>,
        b: Vec<f64>,
        d: StageDerivatives,
        vx: Vec<f64>,
        vxx: Vec<f64>,
        us: Vec<f64>,
    }

    fn problem(n: usize, m: usize, h: usize, v: &[f64]) -> Problem {
        let mut it = v.iter().copied().cycle();
        let mut next = |s: f64| s * it.next().unwrap();
        let eye = |i: usize| f64::from(u8::from((i % (n * n)).is_multiple_of(n + 1)));
        let a = (0..h * n * n).map(|i| next(0.4) + eye(i)).collect();
        let b = (0..h * n * m).map(|_| next(1.0)).collect();
        let mut d = StageDerivatives::zeros(h, n, m).unwrap();
        d.lx.iter_mut().for_each(|x| *x = next(3.0));
        d.lu.iter_mut().for_each(|x| *x = next(3.0));
        for k in 0..h {
            for i in 0..n {
                d.lxx[k * n * n + i * n + i] = 1.0;
            }
            for i in 0..m {
                d.luu[k * m * m + i * m + i] = 0.5;
            }
        }
        let vx = (0..n).map(|_| next(2.0)).collect();
        let vxx = (0..n * n).map(|i| 2.0 * eye(i)).collect();
        let us = (0..h * m).map(|_| next(0.3)).collect();
        Problem {
            a,
            b,
            d,
            vx,
            vxx,
            us,
        }
    }

    proptest! {
        /// The unclamped law leaves the box-QP pass unchanged; where the box-QP keeps every
        /// control free it is that pass's law; and for m = 1 its clipped minimizer is the
        /// box-QP step (the 1-D box minimizer of a convex quadratic is the clipped unconstrained
        /// one), whatever the clamping.
        #[test]
        fn unclamped_law_agrees_with_the_box_qp(
            n in 1usize..5, m in 1usize..3, v in proptest::collection::vec(-1.0f64..1.0, 37)
        ) {
            let h = 6;
            let Problem { a, b, d, vx, vxx, us } = problem(n, m, h, &v);
            let (lower, upper) = (vec![-0.5; m], vec![0.5; m]);
            let p = PassInputs {
                a: &a, b: &b, derivs: &d, vx_final: &vx, vxx_final: &vxx, us: &us,
                lower: &lower, upper: &upper,
            };
            let mut pass = BackwardPass::new(n, m).unwrap();
            let mut plain = Gains::zeros(h, n, m).unwrap();
            pass.run(&p, 0.0, &mut plain).unwrap();
            let mut out = Gains::zeros(h, n, m).unwrap();
            let mut free = Gains::zeros(h, n, m).unwrap();
            pass.run_with_unclamped(&p, 0.0, &mut out, &mut free).unwrap();
            prop_assert_eq!(&out.kff, &plain.kff);
            prop_assert_eq!(&out.gains, &plain.gains);
            for k in 0..h {
                let ks = k * m..(k + 1) * m;
                let inside = ks.clone().all(|i| {
                    let u = us[i] + free.kff[i];
                    u > lower[i % m] && u < upper[i % m]
                });
                if inside {
                    for i in ks.clone() {
                        prop_assert!((free.kff[i] - out.kff[i]).abs() < 1e-9);
                    }
                    for i in k * m * n..(k + 1) * m * n {
                        prop_assert!((free.gains[i] - out.gains[i]).abs() < 1e-9);
                    }
                }
                if m == 1 {
                    let clipped = (us[k] + free.kff[k]).clamp(lower[0], upper[0]);
                    prop_assert!((clipped - (us[k] + out.kff[k])).abs() < 1e-9);
                }
            }
        }
    }

    proptest! {
        /// Without bounds the value derivatives are the Riccati recursion's, written here in
        /// closed form with nalgebra: `V_xx ← Q_xx - Q_ux'Q_uu^-1 Q_ux`,
        /// `V_x ← Q_x - Q_ux'Q_uu^-1 Q_u`; the law is that of `run`, and the stored `Q_uu` is
        /// `l_uu + B'V_xx B`.
        #[test]
        fn value_derivatives_follow_the_riccati_recursion(
            n in 1usize..5, m in 1usize..3, v in proptest::collection::vec(-1.0f64..1.0, 37)
        ) {
            use nalgebra::{DMatrix, DVector};
            let h = 5;
            let Problem { a, b, d, vx, vxx, us } = problem(n, m, h, &v);
            let (lower, upper) = (vec![f64::NEG_INFINITY; m], vec![f64::INFINITY; m]);
            let p = PassInputs {
                a: &a, b: &b, derivs: &d, vx_final: &vx, vxx_final: &vxx, us: &us,
                lower: &lower, upper: &upper,
            };
            let mut pass = BackwardPass::new(n, m).unwrap();
            let mut plain = Gains::zeros(h, n, m).unwrap();
            pass.run(&p, 0.0, &mut plain).unwrap();
            let (mut out, mut values) = (Gains::zeros(h, n, m).unwrap(), ValueDerivatives::zeros(h, n).unwrap());
            pass.run_with_values(&p, 0.0, &mut out, None, &mut values).unwrap();
            prop_assert_eq!(&out.gains, &plain.gains);
            let mat = |s: &[f64], r: usize, c: usize| DMatrix::from_row_slice(r, c, s);
            let (mut big_v, mut small_v) = (mat(&vxx, n, n), DVector::from_column_slice(&vx));
            for k in (0..h).rev() {
                let ak = mat(&a[k * n * n..(k + 1) * n * n], n, n);
                let bk = mat(&b[k * n * m..(k + 1) * n * m], n, m);
                let quu = mat(&d.luu[k * m * m..(k + 1) * m * m], m, m) + bk.transpose() * &big_v * &bk;
                let qux = bk.transpose() * &big_v * &ak;
                let qu = DVector::from_column_slice(&d.lu[k * m..(k + 1) * m]) + bk.transpose() * &small_v;
                let qx = DVector::from_column_slice(&d.lx[k * n..(k + 1) * n]) + ak.transpose() * &small_v;
                for i in 0..m * m {
                    let want = quu[(i / m, i % m)];
                    prop_assert!((out.quu[k * m * m + i] - want).abs() < 1e-9 * (1.0 + want.abs()), "Q_uu at {}", k);
                }
                let inv = quu.try_inverse().unwrap();
                big_v = mat(&d.lxx[k * n * n..(k + 1) * n * n], n, n) + ak.transpose() * &big_v * &ak
                    - qux.transpose() * &inv * &qux;
                small_v = qx - qux.transpose() * &inv * qu;
                for i in 0..n {
                    prop_assert!((values.vx[k * n + i] - small_v[i]).abs() < 1e-9 * (1.0 + small_v[i].abs()));
                    for j in 0..n {
                        let want = big_v[(i, j)];
                        prop_assert!((values.vxx[(k * n + i) * n + j] - want).abs() < 1e-9 * (1.0 + want.abs()));
                    }
                }
            }
            let mut short = ValueDerivatives::zeros(h - 1, n).unwrap();
            prop_assert!(matches!(pass.run_with_values(&p, 0.0, &mut out, None, &mut short), Err(Error::Shape(_))));
        }
    }

    /// Runs `pass` over `p` (H = `h`) at `mu = 1e-3` with the unclamped law and the value
    /// derivatives; returns `[k, K, Q_uu, k̃, K̃, V_x, V_xx]` (`Q_uu` at [`QUU`]).
    fn every_output(pass: &mut BackwardPass, p: &PassInputs<'_>, h: usize) -> [Vec<f64>; 7] {
        let (n, m) = (pass.n, pass.m);
        let (mut out, mut free) = (
            Gains::zeros(h, n, m).unwrap(),
            Gains::zeros(h, n, m).unwrap(),
        );
        let mut values = ValueDerivatives::zeros(h, n).unwrap();
        pass.run_with_values(p, 1e-3, &mut out, Some(&mut free), &mut values)
            .unwrap();
        [
            out.kff, out.gains, out.quu, free.kff, free.gains, values.vx, values.vxx,
        ]
    }

    /// The index of `Q_uu` among [`every_output`]'s outputs.
    const QUU: usize = 2;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// Over the crossover range (n up to 32, m up to 8), the pass with `faer`'s products
        /// gives the hand-written kernels' law, unclamped law and value derivatives to
        /// rounding (unbounded, so that no clamping decision can flip on a last bit).
        #[test]
        fn faer_and_hand_written_kernels_agree(
            n in 1usize..33, m in 1usize..9, v in proptest::collection::vec(-1.0f64..1.0, 37)
        ) {
            let h = 4;
            let Problem { a, b, d, vx, vxx, us } = problem(n, m, h, &v);
            let (lower, upper) = (vec![f64::NEG_INFINITY; m], vec![f64::INFINITY; m]);
            let p = PassInputs {
                a: &a, b: &b, derivs: &d, vx_final: &vx, vxx_final: &vxx, us: &us,
                lower: &lower, upper: &upper,
            };
            let runs = [Kernels::HandWritten, Kernels::Faer]
                .map(|kernels| every_output(&mut BackwardPass::with_kernels(n, m, kernels).unwrap(), &p, h));
            let [hand, fast] = &runs;
            let laws = fast.iter().zip(hand).enumerate().filter(|(i, _)| *i != QUU);
            for (_, (x, y)) in laws {
                let size = y.iter().fold(1.0f64, |s, v| s.max(v.abs()));
                let gap = x.iter().zip(y).fold(0.0f64, |g, (p, q)| g.max((p - q).abs()));
                prop_assert!(gap <= 1e-9 * size, "gap {gap:e} at size {size:e}");
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// The AVX2 build of the `faer` path gives the baseline build's law, unclamped law
        /// and value derivatives bit for bit, with bounds tight enough that controls clamp
        /// (on a CPU without AVX2 both runs take the baseline build).
        #[test]
        fn the_avx2_build_gives_the_baseline_bits(
            n in 1usize..33, m in 1usize..9, v in proptest::collection::vec(-1.0f64..1.0, 37)
        ) {
            let h = 4;
            let Problem { a, b, d, vx, vxx, us } = problem(n, m, h, &v);
            let (lower, upper) = (vec![-0.5; m], vec![0.5; m]);
            let p = PassInputs {
                a: &a, b: &b, derivs: &d, vx_final: &vx, vxx_final: &vxx, us: &us,
                lower: &lower, upper: &upper,
            };
            let runs = [false, true].map(|avx2| {
                let mut pass = BackwardPass::with_kernels(n, m, Kernels::Faer).unwrap();
                pass.avx2 = avx2 && has_avx2();
                every_output(&mut pass, &p, h).map(|x| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            });
            prop_assert_eq!(&runs[0], &runs[1]);
        }
    }

    #[test]
    fn unclamped_law_answers_deviations_where_the_box_qp_gain_is_zero() {
        let (n, m, h) = (2, 1, 1);
        let (a, b) = (vec![1.0, 0.1, 0.0, 1.0], vec![0.0, 0.1]);
        let mut d = StageDerivatives::zeros(h, n, m).unwrap();
        d.luu[0] = 0.02;
        d.lu[0] = -1.0; // the model wants u far above the bound
        let (vx, vxx) = (vec![0.0; n], vec![10.0, 0.0, 0.0, 10.0]);
        let (us, lower, upper) = (vec![0.4], vec![-0.4], vec![0.4]);
        let p = PassInputs {
            a: &a,
            b: &b,
            derivs: &d,
            vx_final: &vx,
            vxx_final: &vxx,
            us: &us,
            lower: &lower,
            upper: &upper,
        };
        let mut pass = BackwardPass::new(n, m).unwrap();
        let (mut out, mut free) = (
            Gains::zeros(h, n, m).unwrap(),
            Gains::zeros(h, n, m).unwrap(),
        );
        pass.run_with_unclamped(&p, 0.0, &mut out, &mut free)
            .unwrap();
        assert_eq!(out.gains, vec![0.0, 0.0], "clamped: the box-QP row is zero");
        // Q_uu = 0.02 + 0.1 = 0.12, Q_u = -1, Q_ux = B'V_xx A = [0, 1].
        assert!((free.kff[0] - 1.0 / 0.12).abs() < 1e-12);
        assert!((free.gains[0] - 0.0).abs() < 1e-12);
        assert!((free.gains[1] + 1.0 / 0.12).abs() < 1e-12);
    }
}
