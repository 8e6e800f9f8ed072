//! The small dense kernels on flat, row-major `f64` slices (products, LU, Cholesky, norms,
//! symmetrization), sized for the few-state, few-control matrices of one iLQR step (where
//! general BLAS-style routines cost more in dispatch than in arithmetic).

/// A dimension known at compile time ([`Fixed`]) or only at run time ([`Dynamic`]), for the
/// small kernels here and the k-d tree's distance loops, which then unroll.
pub(crate) trait Dim: Copy {
    /// The dimension.
    fn get(self) -> usize;
}

/// A dimension fixed at compile time, so that loops over it unroll.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Fixed<const N: usize>;

impl<const N: usize> Dim for Fixed<N> {
    #[inline(always)]
    fn get(self) -> usize {
        N
    }
}

/// A dimension known only at run time.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dynamic(pub usize);

impl Dim for Dynamic {
    #[inline(always)]
    fn get(self) -> usize {
        self.0
    }
}

/// `y += A x` with `A` `rows x cols`.
#[inline(always)]
pub(crate) fn gemv_acc(a: &[f64], rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
    for i in 0..rows {
        y[i] += dot(&a[i * cols..(i + 1) * cols], x);
    }
}

/// `y += A' x` with `A` `rows x cols` (so `x` has `rows` entries, `y` has `cols`).
#[inline(always)]
pub(crate) fn gemv_t_acc(a: &[f64], rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
    for (j, yj) in y[..cols].iter_mut().enumerate() {
        *yj += (0..rows).map(|i| a[i * cols + j] * x[i]).sum::<f64>();
    }
}

/// `y += A' x` with `A` `rows x cols`, row by row: `y += Σ_i x_i A_i` (`A_i` the i-th row),
/// whose inner loop runs along contiguous memory and vectorizes; the same sums as
/// [`gemv_t_acc`] up to rounding, faster from a few dozen entries on.
#[inline(always)]
pub(crate) fn gemv_t_acc_rows(a: &[f64], rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
    let y = &mut y[..cols];
    for (row, xi) in a[..rows * cols].chunks_exact(cols).zip(x) {
        for (yj, aij) in y.iter_mut().zip(row) {
            *yj += aij * xi;
        }
    }
}

/// `C = A B` with `A` `r x k`, `B` `k x c`.
#[inline(always)]
pub(crate) fn gemm(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
    out[..r * c].fill(0.0);
    gemm_acc(a, r, k, b, c, out);
}

/// `C += A B` with `A` `r x k`, `B` `k x c`; each entry is summed in a register.
#[inline(always)]
pub(crate) fn gemm_acc(a: &[f64], r: usize, k: usize, b: &[f64], c: usize, out: &mut [f64]) {
    for i in 0..r {
        let a_row = &a[i * k..(i + 1) * k];
        for j in 0..c {
            out[i * c + j] += a_row
                .iter()
                .enumerate()
                .map(|(p, aip)| aip * b[p * c + j])
                .sum::<f64>();
        }
    }
}

/// `C += A' B` with `A` `k x r`, `B` `k x c` (so `C` is `r x c`); each entry is summed in a
/// register.
#[inline(always)]
pub(crate) fn gemm_tn_acc(a: &[f64], k: usize, r: usize, b: &[f64], c: usize, out: &mut [f64]) {
    for i in 0..r {
        for j in 0..c {
            out[i * c + j] += (0..k).map(|p| a[p * r + i] * b[p * c + j]).sum::<f64>();
        }
    }
}

/// `x · y`.
#[inline(always)]
pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// `out = M'` for a square `n x n` matrix.
pub(crate) fn transpose(m: &[f64], n: usize, out: &mut [f64]) {
    for i in 0..n {
        for j in 0..n {
            out[j * n + i] = m[i * n + j];
        }
    }
}

/// LU factorisation with partial pivoting in place, `P M = L U` (unit lower `L` below the
/// diagonal, `U` on and above it); step `i` swapped rows `i` and `piv[i]`. False if `M` is
/// numerically singular.
pub(crate) fn lu_factor(m: &mut [f64], n: usize, piv: &mut [usize]) -> bool {
    let scale = m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    for col in 0..n {
        let best = (col..n)
            .max_by(|&x, &y| m[x * n + col].abs().total_cmp(&m[y * n + col].abs()))
            .unwrap_or(col);
        if !(m[best * n + col].abs() > f64::EPSILON * scale) {
            return false;
        }
        piv[col] = best;
        swap_rows(m, n, col, best);
        let pivot = m[col * n + col];
        for i in col + 1..n {
            let factor = m[i * n + col] / pivot;
            m[i * n + col] = factor;
            for j in col + 1..n {
                m[i * n + j] -= factor * m[col * n + j];
            }
        }
    }
    true
}

/// Swaps rows `i` and `j` of a row-major matrix with `cols` columns.
fn swap_rows(m: &mut [f64], cols: usize, i: usize, j: usize) {
    if i != j {
        for c in 0..cols {
            m.swap(i * cols + c, j * cols + c);
        }
    }
}

/// Solves `M X = B` in place for `B` (`n x cols`, row-major), with the factors of
/// [`lu_factor`].
pub(crate) fn lu_solve(lu: &[f64], n: usize, piv: &[usize], b: &mut [f64], cols: usize) {
    for (i, &p) in piv.iter().enumerate() {
        swap_rows(b, cols, i, p);
    }
    for i in 0..n {
        for k in 0..i {
            let l = lu[i * n + k];
            for j in 0..cols {
                b[i * cols + j] -= l * b[k * cols + j];
            }
        }
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let u = lu[i * n + k];
            for j in 0..cols {
                b[i * cols + j] -= u * b[k * cols + j];
            }
        }
        let d = lu[i * n + i];
        for j in 0..cols {
            b[i * cols + j] /= d;
        }
    }
}

/// Overwrites the lower triangle of the row-major `n x n` matrix `a` with its Cholesky factor
/// `L` (`a = L L'`); false if `a` is not numerically positive definite.
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L L' y = b` in place, with `L` the factor written by [`cholesky_in_place`].
pub(crate) fn chol_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * b[k]).sum();
        b[i] = (b[i] - s) / l[i * n + i];
    }
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k * n + i] * b[k]).sum();
        b[i] = (b[i] - s) / l[i * n + i];
    }
}

/// Solves `L L' X = B` in place for the `n x cols` row-major `B` (`cols` right-hand sides at
/// once), with `L` the factor written by [`cholesky_in_place`]: forward
/// `Y_i = (B_i - Σ_{k<i} L_ik Y_k) / L_ii`, then backward `X_i = (Y_i - Σ_{k>i} L_ki X_k) / L_ii`,
/// on whole rows (`B_i` the i-th row), so that the inner loops vectorize over the columns (the
/// division as a product with `1 / L_ii`).
#[inline(always)]
pub(crate) fn chol_solve_rows(l: &[f64], n: usize, b: &mut [f64], cols: usize) {
    let b = &mut b[..n * cols];
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i * cols);
        let row = &mut rest[..cols];
        for (k, yk) in done.chunks_exact(cols).enumerate() {
            axpy(-l[i * n + k], yk, row);
        }
        scale(row, 1.0 / l[i * n + i]);
    }
    for i in (0..n).rev() {
        let (head, tail) = b.split_at_mut((i + 1) * cols);
        let row = &mut head[i * cols..];
        for (k, xk) in tail.chunks_exact(cols).enumerate() {
            axpy(-l[(i + 1 + k) * n + i], xk, row);
        }
        scale(row, 1.0 / l[i * n + i]);
    }
}

/// `y += alpha x`.
#[inline(always)]
fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yj, xj) in y.iter_mut().zip(x) {
        *yj += alpha * xj;
    }
}

/// `y <- s y`.
#[inline(always)]
fn scale(y: &mut [f64], s: f64) {
    for yj in y.iter_mut() {
        *yj *= s;
    }
}

/// True when every value is finite (no NaN, no infinity): `Σ_i 0·v_i == 0`, since `0·v` is
/// `±0` for a finite `v` and NaN for an infinite or NaN one, and a sum of zeros is exactly
/// zero (no rounding, no overflow). It reads every value, without an early exit, summing into
/// 8 lanes, so that the test vectorizes; fewer than [`LANE_CHECK_FROM`] values (the small
/// systems' steps) take a plain `is_finite` fold, which has no lanes to add up.
#[inline(always)]
pub(crate) fn all_finite(values: &[f64]) -> bool {
    if values.len() < LANE_CHECK_FROM {
        return values.iter().fold(true, |ok, v| ok & v.is_finite());
    }
    let mut lanes = [0.0f64; 8];
    let mut chunks = values.chunks_exact(8);
    for chunk in &mut chunks {
        for (lane, v) in lanes.iter_mut().zip(chunk) {
            *lane += 0.0 * v;
        }
    }
    let tail = chunks.remainder().iter().fold(0.0, |s, v| s + 0.0 * v);
    lanes.iter().sum::<f64>() + tail == 0.0
}

/// The fewest values [`all_finite`] sums in lanes.
const LANE_CHECK_FROM: usize = 32;

/// Asks the CPU to start loading every cache line of `data` into its second-level cache: a
/// hint, which reads nothing into the program (so it changes no result) and cannot fault.
#[inline(always)]
pub(crate) fn prefetch_l2(data: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T1, _mm_prefetch};
        let lines = data.iter().step_by(8).chain(data.last());
        for v in lines {
            // SAFETY: `_mm_prefetch` needs SSE, which every x86-64 CPU has (it is in the
            // target's baseline features); a prefetch is only a hint, it reads nothing into
            // the program and cannot fault, and the address is that of a live value anyway.
            unsafe { _mm_prefetch::<_MM_HINT_T1>(std::ptr::from_ref(v).cast::<i8>()) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

/// `||M||_F`.
pub(crate) fn frobenius(m: &[f64]) -> f64 {
    m.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// `||M - N||_F`.
pub(crate) fn frobenius_diff(m: &[f64], other: &[f64]) -> f64 {
    m.iter()
        .zip(other)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// `out = (M + M') / 2`.
pub(crate) fn symmetrize_into(m: &[f64], n: usize, out: &mut [f64]) {
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = 0.5 * (m[i * n + j] + m[j * n + i]);
        }
    }
}

/// `f(&mut m_ij, &mut m_ji)` for every `i < j`: row i's upper part against column i of the
/// rows below it, by slices (no index arithmetic to bounds-check).
#[inline(always)]
fn for_each_mirrored_pair(m: &mut [f64], n: usize, mut f: impl FnMut(&mut f64, &mut f64)) {
    let m = &mut m[..n * n];
    for i in 0..n {
        let (top, below) = m.split_at_mut((i + 1) * n);
        let upper = &mut top[i * n + i + 1..];
        for (mij, row_j) in upper.iter_mut().zip(below.chunks_exact_mut(n)) {
            f(mij, &mut row_j[i]);
        }
    }
}

/// `M <- (M + M') / 2`: `m_ij = m_ji = (m_ij + m_ji) / 2` for `i < j`.
#[inline(always)]
pub(crate) fn symmetrize_in_place(m: &mut [f64], n: usize) {
    for_each_mirrored_pair(m, n, |upper, lower| {
        let s = 0.5 * (*upper + *lower);
        (*upper, *lower) = (s, s);
    });
}

/// The lower triangle of `(L + L') / 2` into `out`: `out_ij = (l_ij + l_ji) / 2` for `j < i`,
/// `out_ii = l_ii`; `out`'s upper triangle is left as it was.
#[inline(always)]
pub(crate) fn symmetric_part_lower(out: &mut [f64], l: &[f64], n: usize) {
    let (out, l) = (&mut out[..n * n], &l[..n * n]);
    for (i, row) in out.chunks_exact_mut(n).enumerate() {
        for (j, o) in row[..i].iter_mut().enumerate() {
            *o = 0.5 * (l[i * n + j] + l[j * n + i]);
        }
        row[i] = l[i * n + i];
    }
}

/// `m_ij <- m_ji` for `i < j`: the upper triangle becomes the transpose of the lower one.
#[inline(always)]
pub(crate) fn mirror_lower_in_place(m: &mut [f64], n: usize) {
    for_each_mirrored_pair(m, n, |upper, lower| *upper = *lower);
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    fn rm(m: &DMatrix<f64>) -> Vec<f64> {
        m.transpose().as_slice().to_vec()
    }

    proptest! {
        /// Every kernel agrees with nalgebra's products.
        #[test]
        fn kernels_match_nalgebra(r in 1usize..5, k in 1usize..5, c in 1usize..5, seed in 0u64..1000) {
            let f = |i: usize, j: usize, s: u64| ((i * 7 + j * 13) as f64 + s as f64 * 0.37).sin();
            let a = DMatrix::from_fn(r, k, |i, j| f(i, j, seed));
            let b = DMatrix::from_fn(k, c, |i, j| f(i, j, seed + 1));
            let at = DMatrix::from_fn(k, r, |i, j| f(i, j, seed + 2));
            let mut out = vec![0.0; r * c];
            gemm(&rm(&a), r, k, &rm(&b), c, &mut out);
            prop_assert!(out.iter().zip(rm(&(&a * &b))).all(|(x, y)| (x - y).abs() < 1e-12));
            let mut out = vec![0.0; r * c];
            gemm_tn_acc(&rm(&at), k, r, &rm(&b), c, &mut out);
            prop_assert!(out.iter().zip(rm(&(at.transpose() * &b))).all(|(x, y)| (x - y).abs() < 1e-12));
            let x: Vec<f64> = (0..k).map(|i| f(i, 0, seed + 3)).collect();
            let mut y = vec![0.0; r];
            gemv_acc(&rm(&a), r, k, &x, &mut y);
            let expected = &a * nalgebra::DVector::from_vec(x.clone());
            prop_assert!(y.iter().zip(expected.iter()).all(|(p, q)| (p - q).abs() < 1e-12));
            let xr: Vec<f64> = (0..r).map(|i| f(i, 1, seed + 4)).collect();
            let mut yt = vec![0.0; k];
            gemv_t_acc(&rm(&a), r, k, &xr, &mut yt);
            let expected = a.transpose() * nalgebra::DVector::from_vec(xr.clone());
            prop_assert!(yt.iter().zip(expected.iter()).all(|(p, q)| (p - q).abs() < 1e-12));
            let mut yr = vec![0.0; k];
            gemv_t_acc_rows(&rm(&a), r, k, &xr, &mut yr);
            prop_assert!(yr.iter().zip(expected.iter()).all(|(p, q)| (p - q).abs() < 1e-12));
        }

        /// `chol_solve_rows` solves `S X = B` for several right-hand sides as nalgebra's
        /// Cholesky does, and each column as `chol_solve` does, on a random SPD `S`.
        #[test]
        fn row_cholesky_solves_like_nalgebra(n in 1usize..10, cols in 1usize..12, seed in 0u64..1000) {
            let f = |i: usize, j: usize, s: u64| ((i * 5 + j * 11) as f64 + s as f64 * 0.61).sin();
            let g = DMatrix::from_fn(n, n, |i, j| f(i, j, seed));
            let s = &g * g.transpose() + DMatrix::identity(n, n) * 0.5;
            let b = DMatrix::from_fn(n, cols, |i, j| f(i, j, seed + 3));
            let expected = s.clone().cholesky().unwrap().solve(&b);
            let mut l = rm(&s);
            prop_assert!(cholesky_in_place(&mut l, n));
            let mut x = rm(&b);
            chol_solve_rows(&l, n, &mut x, cols);
            for j in 0..cols {
                let mut col: Vec<f64> = (0..n).map(|i| b[(i, j)]).collect();
                chol_solve(&l, n, &mut col);
                for i in 0..n {
                    let want = expected[(i, j)];
                    prop_assert!((x[i * cols + j] - want).abs() < 1e-10 * (1.0 + want.abs()));
                    prop_assert!((col[i] - want).abs() < 1e-10 * (1.0 + want.abs()));
                }
            }
        }

        /// `symmetrize_in_place` gives nalgebra's `(M + M') / 2` bit for bit (the same sum,
        /// `m_ij + m_ji` for `i < j`, halved), and leaves the diagonal as it was.
        #[test]
        fn symmetrize_matches_nalgebra(n in 1usize..20, seed in 0u64..1000) {
            let f = |i: usize, j: usize| ((i * 7 + j * 3) as f64 + seed as f64 * 0.13).sin();
            let m = DMatrix::from_fn(n, n, f);
            let upper_first = DMatrix::from_fn(n, n, |i, j| {
                let (a, b) = if i <= j { (i, j) } else { (j, i) };
                0.5 * (m[(a, b)] + m[(b, a)])
            });
            let mut got = rm(&m);
            symmetrize_in_place(&mut got, n);
            prop_assert_eq!(got, rm(&upper_first));
            prop_assert!(((&m + m.transpose()) * 0.5 - &upper_first).abs().max() <= 1e-15);
        }

        /// `symmetric_part_lower` writes nalgebra's `(M + M') / 2` bit for bit below and on
        /// the diagonal and nothing above it; `mirror_lower_in_place` then gives the whole
        /// `(M + M') / 2`, bit for bit.
        #[test]
        fn the_lower_symmetric_part_and_its_mirror_match_nalgebra(n in 1usize..20, seed in 0u64..1000) {
            let f = |i: usize, j: usize| ((i * 5 + j * 11) as f64 + seed as f64 * 0.29).cos();
            let m = DMatrix::from_fn(n, n, f);
            let half = (&m + m.transpose()) * 0.5;
            let before: Vec<f64> = (0..n * n).map(|e| -(e as f64)).collect();
            let mut got = before.clone();
            symmetric_part_lower(&mut got, &rm(&m), n);
            let want = rm(&half);
            for (e, (g, b)) in got.iter().zip(&before).enumerate() {
                let expected = if e % n <= e / n { want[e] } else { *b };
                prop_assert_eq!(g.to_bits(), expected.to_bits(), "at {}", e);
            }
            mirror_lower_in_place(&mut got, n);
            prop_assert_eq!(got, want);
        }

        /// `all_finite` is false exactly when some entry is NaN or infinite, wherever it is.
        #[test]
        fn all_finite_finds_any_bad_entry(len in 1usize..100, at in 0usize..100, kind in 0usize..3) {
            let mut v: Vec<f64> = (0..len).map(|i| (i as f64).sin() * 1e300).collect();
            prop_assert!(all_finite(&v));
            v[at % len] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind];
            prop_assert!(!all_finite(&v));
        }

        /// `lu_factor` + `lu_solve` solve `M X = B` as nalgebra's LU does, to a tolerance scaled
        /// by the condition number of `M` (some of these matrices are nearly singular), and
        /// with a backward error `||M X - B|| <= 1e-12 ||M|| ||X||` (a backward-stable solve).
        #[test]
        fn lu_solves_like_nalgebra(n in 1usize..7, cols in 1usize..4, seed in 0u64..1000) {
            let f = |i: usize, j: usize, s: u64| ((i * 5 + j * 11) as f64 + s as f64 * 0.61).sin();
            let m = DMatrix::from_fn(n, n, |i, j| f(i, j, seed) + if i == j { 2.0 } else { 0.0 });
            let b = DMatrix::from_fn(n, cols, |i, j| f(i, j, seed + 7));
            let expected = m.clone().lu().solve(&b).unwrap();
            let (mut lu, mut x, mut piv) = (rm(&m), rm(&b), vec![0; n]);
            prop_assert!(lu_factor(&mut lu, n, &mut piv));
            lu_solve(&lu, n, &piv, &mut x, cols);
            let got = DMatrix::from_row_slice(n, cols, &x);
            let sv = m.singular_values();
            let cond = sv.max() / sv.min();
            prop_assert!((&got - &expected).norm() <= 1e-13 * cond * expected.norm().max(1.0));
            prop_assert!((&m * &got - &b).norm() <= 1e-12 * m.norm() * got.norm().max(1.0));
        }
    }
}
