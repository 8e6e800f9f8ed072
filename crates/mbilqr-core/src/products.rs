//! The dense products and solves of the DARE and the backward pass, by two families of
//! kernels: the hand-written ones of [`crate::dense`] (unrolled for small fixed sizes, no
//! dispatch cost) and `faer`'s (SIMD-blocked GEMM and LU, a fixed cost per call that pays off
//! once the matrices are large). [`Kernels`] chooses between them by dimension; the
//! thresholds come from the criterion bench `benches/crossover.rs` (docs/benchmarks.md).
//!
//! Every kernel works on flat, row-major `f64` slices, computing
//!
//! ```text
//! gemv_t_acc:  y += A' x         (A r x c)
//! gemm:        C  = A B          (A r x k, B k x c)
//! gemm_acc:    C += A B
//! gemm_tn_acc: C += A' B
//! lu_solve2:   W X = X0,  W Y = Y0   (W n x n, by LU with partial pivoting)
//! gemm_block:  C [+]= op(A) B   (blocks of larger matrices: rows `ld` values apart)
//! ```

use faer::linalg::solvers::Solve;
use faer::{Accum, MatMut, MatRef, Par};

use crate::dense;

/// Which kernels the DARE and the backward pass use for their dense products and solves.
///
/// [`Kernels::Auto`] (the default) takes `faer` where the crossover bench measured it
/// faster: the DARE from [`FAER_FROM_N`] states, the backward pass from [`FAER_FROM_N`]
/// states or, with m >= 2 controls, from `n m >=` [`FAER_PASS_FROM_NM`]; below that the
/// hand-written kernels (unrolled for m = 1 and n <= 8, so the built-in systems keep their
/// path). The other two force one family, for the crossover bench and the agreement tests:
///
/// ```
/// use mbilqr_core::Kernels;
/// assert!(!Kernels::Auto.faer_for_dare(8) && Kernels::Auto.faer_for_dare(30));
/// assert!(!Kernels::Auto.faer_for_pass(8, 1) && Kernels::Auto.faer_for_pass(8, 2));
/// assert!(!Kernels::Auto.faer_for_pass(4, 2) && Kernels::Auto.faer_for_pass(12, 1));
/// assert!(Kernels::Faer.faer_for_pass(2, 1) && !Kernels::HandWritten.faer_for_dare(64));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// `faer` where the crossover bench measured it faster (see above).
    #[default]
    Auto,
    /// Always the hand-written kernels of `dense.rs`.
    HandWritten,
    /// Always `faer`'s.
    Faer,
}

/// The fewest states from which [`Kernels::Auto`] takes `faer`, whatever m (the measured
/// crossover of the DARE and of the backward pass with one control; docs/benchmarks.md).
pub const FAER_FROM_N: usize = 12;

/// With m >= 2 controls, the smallest `n m` from which [`Kernels::Auto`] takes `faer` in the
/// backward pass (measured faster at n = 4, m = 4 and n = 8, m = 2; a tie at n = 4, m = 2).
pub const FAER_PASS_FROM_NM: usize = 16;

impl Kernels {
    /// True when these kernels mean `faer` in the DARE of `n` states (and any number of
    /// controls): `Auto` from `n >=` [`FAER_FROM_N`].
    pub fn faer_for_dare(self, n: usize) -> bool {
        self.choose(n >= FAER_FROM_N)
    }

    /// True when these kernels mean `faer` in the backward pass of `n` states and `m`
    /// controls: `Auto` from `n >=` [`FAER_FROM_N`], or `m >= 2` and
    /// `n m >=` [`FAER_PASS_FROM_NM`].
    pub fn faer_for_pass(self, n: usize, m: usize) -> bool {
        let big = n >= FAER_FROM_N || (m >= 2 && n.saturating_mul(m) >= FAER_PASS_FROM_NM);
        self.choose(big)
    }

    /// `faer` for `Faer`, hand-written for `HandWritten`, `auto_faer` for `Auto`.
    fn choose(self, auto_faer: bool) -> bool {
        match self {
            Kernels::Auto => auto_faer,
            Kernels::HandWritten => false,
            Kernels::Faer => true,
        }
    }
}

/// The shape of a product `C (r x c) = [C +] op(A) B` on blocks of row-major matrices whose
/// consecutive rows start `lda`, `ldb`, `ldc` values apart ([`Products::gemm_block`]):
/// `op(A) = A` (`r x k`), or with `a_t` the transpose of the stored `k x r` `A`; `B` is
/// `k x c`; with `accum` the product is added to `C`, else it replaces it; with `lower` (and
/// `r = c`) only the lower triangle `j <= i` of `C` is computed and written, the rest of `C`
/// left as it was: half the work of a product known to be symmetric.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Block {
    /// The rows of `C`.
    pub r: usize,
    /// The inner dimension.
    pub k: usize,
    /// The columns of `C`.
    pub c: usize,
    /// The row stride of `A` as stored.
    pub lda: usize,
    /// The row stride of `B`.
    pub ldb: usize,
    /// The row stride of `C`.
    pub ldc: usize,
    /// Whether `A` is stored `k x r` and used transposed.
    pub a_t: bool,
    /// Whether `C += op(A) B` (else `C = op(A) B`).
    pub accum: bool,
    /// Whether only `c_ij` with `j <= i` are computed (needs `r = c`).
    pub lower: bool,
}

impl Block {
    /// The fewest values a slice holding a matrix of `rows x cols` with row stride `ld` needs.
    fn extent(rows: usize, cols: usize, ld: usize) -> usize {
        if rows == 0 || cols == 0 {
            0
        } else {
            (rows - 1) * ld + cols
        }
    }

    /// The extents of `A`, `B` and `C` in their slices.
    fn extents(&self) -> [usize; 3] {
        let (a_rows, a_cols) = if self.a_t {
            (self.k, self.r)
        } else {
            (self.r, self.k)
        };
        [
            Self::extent(a_rows, a_cols, self.lda),
            Self::extent(self.k, self.c, self.ldb),
            Self::extent(self.r, self.c, self.ldc),
        ]
    }
}

/// The products and the LU solve of one kernel family, on row-major slices (module docs).
pub(crate) trait Products {
    /// Whether the backward pass fuses its products into fewer, larger calls (worth it
    /// where each call has a fixed cost, as `faer`'s).
    const FUSED: bool;
    /// `y += A' x` with `A` `r x c`.
    fn gemv_t_acc(a: &[f64], r: usize, c: usize, x: &[f64], y: &mut [f64]);
    /// `C = A B` with `A` `r x k`, `B` `k x c`.
    fn gemm(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]);
    /// `C += A B` with `A` `r x k`, `B` `k x c`.
    fn gemm_acc(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]);
    /// `C += A' B` with `A` `k x r`, `B` `k x c`.
    fn gemm_tn_acc(a: &[f64], k: usize, r: usize, b: &[f64], c: usize, out: &mut [f64]);
    /// Factors `W` (`n x n`, overwritten) and solves `W X = X0` and `W Y = Y0` in place
    /// (`n x n` each); false when `W` is numerically singular (a pivot
    /// `|u_ii| <= ε max|W|`). `piv` holds n pivots.
    fn lu_solve2(w: &mut [f64], n: usize, piv: &mut [usize], x: &mut [f64], y: &mut [f64]) -> bool;
    /// `C = [C +] op(A) B`, `c_ij = [c_ij +] Σ_p op(A)_ip b_pj` (for `j <= i` only, with
    /// `s.lower`), on the blocks that `s` describes (`a`, `b`, `out` start at the blocks'
    /// first values).
    fn gemm_block(s: Block, a: &[f64], b: &[f64], out: &mut [f64]);
}

/// The hand-written kernels of [`crate::dense`].
pub(crate) struct HandWritten;

impl Products for HandWritten {
    const FUSED: bool = false;

    #[inline(always)]
    fn gemv_t_acc(a: &[f64], r: usize, c: usize, x: &[f64], y: &mut [f64]) {
        dense::gemv_t_acc(a, r, c, x, y);
    }

    #[inline(always)]
    fn gemm(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
        dense::gemm(a, r, k, b, c, out);
    }

    #[inline(always)]
    fn gemm_acc(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
        dense::gemm_acc(a, r, k, b, c, out);
    }

    #[inline(always)]
    fn gemm_tn_acc(a: &[f64], k: usize, r: usize, b: &[f64], c: usize, out: &mut [f64]) {
        dense::gemm_tn_acc(a, k, r, b, c, out);
    }

    fn lu_solve2(w: &mut [f64], n: usize, piv: &mut [usize], x: &mut [f64], y: &mut [f64]) -> bool {
        if !dense::lu_factor(w, n, piv) {
            return false;
        }
        dense::lu_solve(w, n, piv, x, n);
        dense::lu_solve(w, n, piv, y, n);
        true
    }

    /// Each entry summed in a register, over `p` in order.
    fn gemm_block(s: Block, a: &[f64], b: &[f64], out: &mut [f64]) {
        let a_at = |i: usize, p: usize| {
            if s.a_t {
                a[p * s.lda + i]
            } else {
                a[i * s.lda + p]
            }
        };
        for i in 0..s.r {
            for j in 0..if s.lower { i + 1 } else { s.c } {
                let sum = (0..s.k).map(|p| a_at(i, p) * b[p * s.ldb + j]).sum::<f64>();
                let o = &mut out[i * s.ldc + j];
                *o = if s.accum { *o + sum } else { sum };
            }
        }
    }
}

/// `faer`'s kernels, run sequentially (`Par::Seq`: the callers parallelize over
/// trajectories and starts, and a sequential product is the same for any executor).
pub(crate) struct Faer;

/// `out (r x c) = [out +] lhs rhs` by `faer::linalg::matmul`.
fn faer_matmul(
    out: &mut [f64],
    r: usize,
    c: usize,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
) {
    let dst = MatMut::from_row_major_slice_mut(&mut out[..r * c], r, c);
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, 1.0, Par::Seq);
}

impl Products for Faer {
    const FUSED: bool = true;

    /// By rows (`y += Σ_i x_i A_i`), which vectorizes at the sizes that take `faer`.
    #[inline(always)]
    fn gemv_t_acc(a: &[f64], r: usize, c: usize, x: &[f64], y: &mut [f64]) {
        dense::gemv_t_acc_rows(a, r, c, x, y);
    }

    fn gemm(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
        let (lhs, rhs) = (rows(a, r, k), rows(b, k, c));
        faer_matmul(out, r, c, Accum::Replace, lhs, rhs);
    }

    fn gemm_acc(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
        let (lhs, rhs) = (rows(a, r, k), rows(b, k, c));
        faer_matmul(out, r, c, Accum::Add, lhs, rhs);
    }

    fn gemm_tn_acc(a: &[f64], k: usize, r: usize, b: &[f64], c: usize, out: &mut [f64]) {
        let (lhs, rhs) = (rows(a, k, r).transpose(), rows(b, k, c));
        faer_matmul(out, r, c, Accum::Add, lhs, rhs);
    }

    fn lu_solve2(
        w: &mut [f64],
        n: usize,
        _piv: &mut [usize],
        x: &mut [f64],
        y: &mut [f64],
    ) -> bool {
        let scale = w.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        let lu = rows(w, n, n).partial_piv_lu();
        let u = lu.U();
        if !(0..n).all(|i| u[(i, i)].abs() > f64::EPSILON * scale) {
            return false;
        }
        for rhs in [x, y] {
            lu.solve_in_place(MatMut::from_row_major_slice_mut(&mut rhs[..n * n], n, n));
        }
        true
    }

    fn gemm_block(s: Block, a: &[f64], b: &[f64], out: &mut [f64]) {
        let [a_len, b_len, c_len] = s.extents();
        let lhs = if s.a_t {
            MatRef::from_row_major_slice_with_stride(&a[..a_len], s.k, s.r, s.lda).transpose()
        } else {
            MatRef::from_row_major_slice_with_stride(&a[..a_len], s.r, s.k, s.lda)
        };
        let rhs = MatRef::from_row_major_slice_with_stride(&b[..b_len], s.k, s.c, s.ldb);
        // `C'` as a column-major view, transposed: faer 0.24's
        // `from_row_major_slice_with_stride_mut` builds a column-major view of the slice (row
        // stride 1), which reaches past it (found by `block_products_match_the_triple_loop`).
        let dst =
            MatMut::from_column_major_slice_with_stride_mut(&mut out[..c_len], s.c, s.r, s.ldc)
                .transpose_mut();
        let accum = if s.accum { Accum::Add } else { Accum::Replace };
        if s.lower {
            use faer::linalg::matmul::triangular::{BlockStructure, matmul};
            let full = BlockStructure::Rectangular;
            let dst_lower = BlockStructure::TriangularLower;
            return matmul(dst, dst_lower, accum, lhs, full, rhs, full, 1.0, Par::Seq);
        }
        faer::linalg::matmul::matmul(dst, accum, lhs, rhs, 1.0, Par::Seq);
    }
}

/// The row-major `r x c` matrix in `v` as a `faer` view.
fn rows(v: &[f64], r: usize, c: usize) -> MatRef<'_, f64> {
    MatRef::from_row_major_slice(&v[..r * c], r, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// `max |x - y| / (1 + max |y|)`.
    fn rel_gap(x: &[f64], y: &[f64]) -> f64 {
        let size = y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        x.iter()
            .zip(y)
            .fold(0.0f64, |a, (p, q)| a.max((p - q).abs()))
            / (1.0 + size)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// The two families agree to rounding on random products over the crossover range
        /// (up to 32 x 32), and each against a plain triple loop summed in a fixed order.
        #[test]
        fn products_agree_to_rounding(
            r in 1usize..33, k in 1usize..33, c in 1usize..33,
            v in proptest::collection::vec(-1.0f64..1.0, 64)
        ) {
            let at = |i: usize| v[i % 64] + 0.01 * (i / 64) as f64;
            let a: Vec<f64> = (0..r * k).map(at).collect();
            let b: Vec<f64> = (0..k * c).map(|i| at(i + 17)).collect();
            let start: Vec<f64> = (0..r * c).map(|i| at(i + 5)).collect();
            let mut naive = start.clone();
            for i in 0..r {
                for j in 0..c {
                    naive[i * c + j] += (0..k).map(|p| a[i * k + p] * b[p * c + j]).sum::<f64>();
                }
            }
            let tol = 4.0 * k as f64 * f64::EPSILON;
            let (mut hand, mut fast) = (start.clone(), start.clone());
            HandWritten::gemm_acc(&a, r, k, &b, c, &mut hand);
            Faer::gemm_acc(&a, r, k, &b, c, &mut fast);
            prop_assert!(rel_gap(&fast, &hand) <= tol && rel_gap(&hand, &naive) <= tol);
            // A' B with A stored k x r: the transpose of `a` read as r x k.
            let mut a_t = vec![0.0; k * r];
            for i in 0..r {
                for p in 0..k {
                    a_t[p * r + i] = a[i * k + p];
                }
            }
            let (mut hand, mut fast) = (start.clone(), start.clone());
            HandWritten::gemm_tn_acc(&a_t, k, r, &b, c, &mut hand);
            Faer::gemm_tn_acc(&a_t, k, r, &b, c, &mut fast);
            prop_assert!(rel_gap(&fast, &hand) <= tol && rel_gap(&hand, &naive) <= tol);
            let (mut hand, mut fast) = (start.clone(), start);
            HandWritten::gemm(&a, r, k, &b, c, &mut hand);
            Faer::gemm(&a, r, k, &b, c, &mut fast);
            prop_assert!(rel_gap(&fast, &hand) <= tol);
        }

        /// `gemm_block` of both families, on blocks inside larger matrices (row strides up to
        /// 5 values wider than the blocks), `A` plain or transposed, added or replacing, whole
        /// or its lower triangle, gives the plain triple loop's `C` to rounding where it writes
        /// and leaves every other value (outside the block, or above its diagonal) as it was.
        #[test]
        fn block_products_match_the_triple_loop(
            r in 1usize..34, k in 1usize..34, c in 1usize..34, pad in 0usize..6,
            a_t in any::<bool>(), accum in any::<bool>(), lower in any::<bool>(),
            v in proptest::collection::vec(-1.0f64..1.0, 64)
        ) {
            let c = if lower { r } else { c };
            let at = |i: usize| v[i % 64] + 0.01 * (i / 64) as f64;
            let (a_rows, a_cols) = if a_t { (k, r) } else { (r, k) };
            let (lda, ldb, ldc) = (a_cols + pad, c + 2 * pad, c + pad);
            let s = Block { r, k, c, lda, ldb, ldc, a_t, accum, lower };
            let a: Vec<f64> = (0..a_rows * s.lda).map(at).collect();
            let b: Vec<f64> = (0..k * s.ldb).map(|i| at(i + 17)).collect();
            let start: Vec<f64> = (0..r * s.ldc).map(|i| at(i + 5)).collect();
            let op_a = |i: usize, p: usize| if a_t { a[p * s.lda + i] } else { a[i * s.lda + p] };
            let mut naive = start.clone();
            let written = |i: usize, j: usize| j < c && (!lower || j <= i);
            for i in 0..r {
                for j in (0..c).filter(|&j| written(i, j)) {
                    let sum = (0..k).map(|p| op_a(i, p) * b[p * s.ldb + j]).sum::<f64>();
                    let o = &mut naive[i * s.ldc + j];
                    *o = if accum { *o + sum } else { sum };
                }
            }
            let tol = 4.0 * k as f64 * f64::EPSILON;
            let (mut hand, mut fast) = (start.clone(), start.clone());
            HandWritten::gemm_block(s, &a, &b, &mut hand);
            Faer::gemm_block(s, &a, &b, &mut fast);
            prop_assert!(rel_gap(&hand, &naive) <= tol && rel_gap(&fast, &naive) <= tol);
            let kept = start.iter().enumerate().filter(|(e, _)| !written(e / s.ldc, e % s.ldc));
            for (e, x) in kept {
                prop_assert!(hand[e] == *x && fast[e] == *x, "written outside at {}", e);
            }
        }

        /// Both LU solves return the same `X`, `Y` to rounding on a random,
        /// diagonally dominant `W`, and both refuse a singular one.
        #[test]
        fn lu_solves_agree_to_rounding(
            n in 1usize..33, v in proptest::collection::vec(-1.0f64..1.0, 64)
        ) {
            // Strictly diagonally dominant, so well conditioned at every n.
            let at = |i: usize| v[(7 * i + i / 64) % 64];
            let w: Vec<f64> = (0..n * n)
                .map(|i| at(i) + if i.is_multiple_of(n + 1) { n as f64 } else { 0.0 })
                .collect();
            let x0: Vec<f64> = (0..n * n).map(|i| at(i + 3)).collect();
            let y0: Vec<f64> = (0..n * n).map(|i| at(i + 11)).collect();
            let mut piv = vec![0; n];
            let (mut wh, mut xh, mut yh) = (w.clone(), x0.clone(), y0.clone());
            prop_assert!(HandWritten::lu_solve2(&mut wh, n, &mut piv, &mut xh, &mut yh));
            let (mut wf, mut xf, mut yf) = (w.clone(), x0, y0);
            prop_assert!(Faer::lu_solve2(&mut wf, n, &mut piv, &mut xf, &mut yf));
            let tol = 1e-12 * n as f64;
            prop_assert!(rel_gap(&xf, &xh) <= tol && rel_gap(&yf, &yh) <= tol);
            let mut singular = vec![0.0; n * n];
            singular[0] = 1.0;
            let (mut x, mut y) = (vec![1.0; n * n], vec![1.0; n * n]);
            if n > 1 {
                prop_assert!(!Faer::lu_solve2(&mut singular.clone(), n, &mut piv, &mut x, &mut y));
                prop_assert!(!HandWritten::lu_solve2(&mut singular, n, &mut piv, &mut x, &mut y));
            }
        }
    }
}
