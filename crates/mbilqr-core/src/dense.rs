//! Small dense kernels on flat, row-major `f64` slices, sized for the few-state, few-control
//! matrices of one iLQR step (where general BLAS-style routines cost more in dispatch than in
//! arithmetic).

/// A matrix dimension, known at compile time ([`Fixed`]) or only at run time ([`Dynamic`]).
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
            let expected = a.transpose() * nalgebra::DVector::from_vec(xr);
            prop_assert!(yt.iter().zip(expected.iter()).all(|(p, q)| (p - q).abs() < 1e-12));
        }
    }
}
