//! The discrete algebraic Riccati equation (DARE)
//!
//! ```text
//! P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA,        K = (R + B'PB)^-1 B'PA
//! ```
//!
//! solved for its stabilizing solution (the closed loop `A - BK` has spectral radius < 1) by
//! the structure-preserving doubling algorithm (SDA) of Chu, Fan, Lin & Wang (2004). Every
//! solution is checked before it is returned: the relative residual must be small and the closed
//! loop must be stable. Otherwise the caller gets [`Error::Unstabilizable`] (diagnosed by the
//! Popov-Belevitch-Hautus test) or [`Error::NoConvergence`], never a wrong `P`.

use nalgebra::{Complex, DMatrix};

use crate::dense::{frobenius, frobenius_diff, symmetrize_in_place, symmetrize_into, transpose};
use crate::error::{Error, Result, ensure_finite};
use crate::products::{Faer, HandWritten, Kernels, Products};

/// The stabilizing DARE solution `P` and its gain `K = (R + B'PB)^-1 B'PA`, row-major.
///
/// For `x' = 2x + u`, `Q = R = 1`, `p = 1 + 4p - 4p² / (1 + p)`, i.e. `p² - 4p - 1 = 0`, so
/// `p = 2 + √5`, `K = 2p / (1 + p)`, and the closed loop `2 - K = 2 / (1 + p)` is stable:
///
/// ```
/// let dare = mbilqr_core::solve_dare(1, 1, &[2.0], &[1.0], &[1.0], &[1.0]).unwrap();
/// let p = 2.0 + 5f64.sqrt();
/// assert!((dare.p[0] - p).abs() < 1e-12 && (dare.k[0] - 2.0 * p / (1.0 + p)).abs() < 1e-12);
/// assert!((2.0 - dare.k[0]).abs() < 1.0 && dare.iterations >= 1);
/// ```
#[derive(Debug, Clone)]
pub struct Dare {
    /// The state dimension n.
    pub n: usize,
    /// The control dimension m.
    pub m: usize,
    /// The symmetric positive semidefinite solution `P` (n x n).
    pub p: Vec<f64>,
    /// The optimal state-feedback gain `K` (m x n), for the control law `u = -K x`.
    pub k: Vec<f64>,
    /// The number of doubling steps taken.
    pub iterations: usize,
}

/// Iteration limits and tolerances of [`solve_dare_with`].
///
/// ```
/// use mbilqr_core::{DareOptions, solve_dare_with};
/// let defaults = DareOptions::default();
/// assert_eq!((defaults.tol, defaults.max_iter, defaults.residual_tol), (1e-14, 64, 1e-8));
/// assert_eq!(defaults.kernels, mbilqr_core::Kernels::Auto);
/// // x' = 2x + u: one doubling step does not converge to the default tolerance.
/// let one_step = DareOptions { max_iter: 1, ..defaults };
/// assert!(solve_dare_with(1, 1, &[2.0], &[1.0], &[1.0], &[1.0], &one_step).is_err());
/// ```
#[derive(Debug, Clone, Copy)]
pub struct DareOptions {
    /// Stop when `||H_{j+1} - H_j||_F <= tol * max(1, ||H_{j+1}||_F)`.
    pub tol: f64,
    /// The most doubling steps; SDA converges quadratically, so a few dozen is plenty.
    pub max_iter: usize,
    /// The largest accepted residual relative to the size of the DARE's terms.
    pub residual_tol: f64,
    /// The kernels of the doubling iteration's products and LU solves (default
    /// [`Kernels::Auto`]: `faer`'s from [`crate::FAER_FROM_N`] states on).
    pub kernels: Kernels,
}

impl Default for DareOptions {
    fn default() -> Self {
        Self {
            tol: 1e-14,
            max_iter: 64,
            residual_tol: 1e-8,
            kernels: Kernels::Auto,
        }
    }
}

/// Solves the DARE with [`DareOptions::default`]; see [`solve_dare_with`].
///
/// ```
/// // x' = a x + b u: p solves b² p² + (r - a² r - q b²) p - q r = 0 (the positive root).
/// let (a, b, q, r) = (1.2, 0.5, 2.0, 0.3);
/// let dare = mbilqr_core::solve_dare(1, 1, &[a], &[b], &[q], &[r]).unwrap();
/// let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
/// let p = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
/// assert!((dare.p[0] - p).abs() < 1e-12 * p);
/// assert!((dare.k[0] - b * p * a / (r + b * b * p)).abs() < 1e-12);
/// ```
pub fn solve_dare(n: usize, m: usize, a: &[f64], b: &[f64], q: &[f64], r: &[f64]) -> Result<Dare> {
    solve_dare_with(n, m, a, b, q, r, &DareOptions::default())
}

/// Solves `P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA` for the stabilizing `P`, with the matrices
/// as row-major slices: `A` n x n, `B` n x m, `Q` n x n, `R` m x m; see
/// [`solve_dare_matrices`] for the method.
///
/// Errors: `n` or `m` zero or a length that does not fit them ([`Error::Shape`]), and those
/// of [`solve_dare_matrices`].
///
/// The double integrator `x' = [[1, 1], [0, 1]] x + [0, 1]' u` with `Q = I`, `R = 1`: its
/// `P` satisfies the DARE, checked here by the residual of the equation itself:
///
/// ```
/// use mbilqr_core::{DareOptions, solve_dare_with};
/// let (a, b, q, r) = ([1.0, 1.0, 0.0, 1.0], [0.0, 1.0], [1.0, 0.0, 0.0, 1.0], [1.0]);
/// let p = solve_dare_with(2, 1, &a, &b, &q, &r, &DareOptions::default()).unwrap().p;
/// let at = |i: usize, j: usize| p[2 * i + j];
/// // A'PA, B'PA (1 x 2) and B'PB for this A and B.
/// let apa = [at(0, 0), at(0, 0) + at(0, 1),
///     at(0, 0) + at(1, 0), at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)];
/// let bpa = [at(1, 0), at(1, 0) + at(1, 1)];
/// let s = r[0] + at(1, 1);
/// for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
///     let rhs = q[2 * i + j] + apa[2 * i + j] - bpa[i] * bpa[j] / s;
///     assert!((at(i, j) - rhs).abs() < 1e-10 * at(i, j).abs().max(1.0));
/// }
/// ```
pub fn solve_dare_with(
    n: usize,
    m: usize,
    a: &[f64],
    b: &[f64],
    q: &[f64],
    r: &[f64],
    options: &DareOptions,
) -> Result<Dare> {
    let fits = n > 0
        && m > 0
        && Some(a.len()) == n.checked_mul(n)
        && Some(b.len()) == n.checked_mul(m)
        && q.len() == a.len()
        && Some(r.len()) == m.checked_mul(m);
    if !fits {
        return Err(Error::Shape(format!(
            "DARE needs A n x n, B n x m, Q n x n, R m x m with n = {n}, m = {m} >= 1; got {}, {}, {} and {} values",
            a.len(),
            b.len(),
            q.len(),
            r.len()
        )));
    }
    let mat = |v: &[f64], rows: usize, cols: usize| DMatrix::from_row_slice(rows, cols, v);
    solve_dare_matrices(
        &mat(a, n, n),
        &mat(b, n, m),
        &mat(q, n, n),
        &mat(r, m, m),
        options,
    )
}

/// [`solve_dare_with`] on nalgebra matrices.
///
/// `A` is n x n, `B` n x m, `Q` n x n symmetric positive semidefinite and `R` m x m symmetric
/// positive definite. The doubling iteration, with `A_0 = A`, `G_0 = B R^-1 B'`, `H_0 = Q` and
/// `W_j = I + G_j H_j`, is
///
/// ```text
/// A_{j+1} = A_j W_j^-1 A_j
/// G_{j+1} = G_j + A_j W_j^-1 G_j A_j'
/// H_{j+1} = H_j + A_j' H_j W_j^-1 A_j            (H_j -> P)
/// ```
///
/// Errors: shapes that do not fit ([`Error::Shape`]), a non-finite entry
/// ([`Error::NonFinite`]), an asymmetric weight ([`Error::InvalidArgument`]), `Q` not positive
/// semidefinite or `R` not positive definite ([`Error::NotPositiveDefinite`]), no stabilizing
/// solution ([`Error::Unstabilizable`]) or no verified one ([`Error::NoConvergence`]).
pub fn solve_dare_matrices(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    options: &DareOptions,
) -> Result<Dare> {
    let (n, m) = check_shapes(a, b, q, r)?;
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        ensure_finite(name, mat.as_slice())?;
    }
    let q = symmetric_psd("Q", q, false)?;
    let r = symmetric_psd("R", r, true)?;
    let r_chol = r
        .clone()
        .cholesky()
        .ok_or_else(|| Error::NotPositiveDefinite("R".into()))?;
    let g = b * r_chol.solve(&b.transpose());
    let faer = options.kernels.faer_for_dare(n);
    let doubled = if faer {
        doubling::<Faer>(a, g, q.clone(), options)
    } else {
        doubling::<HandWritten>(a, g, q.clone(), options)
    };
    let (mut p, iterations) = doubled.ok_or_else(|| diagnose(a, b, &q))?;
    let mut residual = relative_residual(a, b, &q, &r, &p);
    for _ in 0..MAX_REFINEMENTS {
        if residual <= REFINE_BELOW {
            break;
        }
        match newton_step(a, b, &q, &r, &p) {
            Some(next) => p = next,
            None => break,
        }
        residual = relative_residual(a, b, &q, &r, &p);
    }
    let k = gain(a, b, &r, &p)?;
    verify(residual, a, b, &p, &k, options, faer)?;
    debug_assert_eq!(k.shape(), (m, n));
    Ok(Dare {
        n,
        m,
        p: row_major(&p),
        k: row_major(&k),
        iterations,
    })
}

/// The entries of `m` in row-major order.
fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

/// At most this many Newton refinements follow the doubling iteration.
const MAX_REFINEMENTS: usize = 3;

/// Refine only while the relative residual exceeds this.
const REFINE_BELOW: f64 = 1e-12;

/// One Newton (Hewer) step `P + X` for `F(P) = ric(P) - P`, where `X` solves the Stein
/// equation `X - Acl' X Acl = F(P)` with `Acl = A - BK(P)`, by Smith's doubling
/// `X <- X + M'XM, M <- M^2` from `X = F(P), M = Acl`. `None` unless `Acl` is Schur stable
/// (the doubling then converges).
fn newton_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let k = gain(a, b, r, p).ok()?;
    let mut m = a - b * &k;
    let at_p_a = a.transpose() * p * a;
    let correction = a.transpose() * p * b * &k;
    let mut x = q + at_p_a - correction - p;
    for _ in 0..64 {
        let step = m.transpose() * &x * &m;
        x += &step;
        m = &m * &m;
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        if step.norm() <= 1e-17 * x.norm().max(f64::MIN_POSITIVE) + 1e-300 {
            let next = p + &x;
            return Some((&next + next.transpose()) * 0.5);
        }
    }
    None
}

/// Checks that `A` is n x n, `B` n x m, `Q` n x n and `R` m x m with n, m >= 1.
fn check_shapes(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(usize, usize)> {
    let (n, m) = (a.nrows(), b.ncols());
    let ok = n > 0
        && m > 0
        && a.shape() == (n, n)
        && b.nrows() == n
        && q.shape() == (n, n)
        && r.shape() == (m, m);
    if ok {
        Ok((n, m))
    } else {
        Err(Error::Shape(format!(
            "DARE needs A n x n, B n x m, Q n x n, R m x m with n, m >= 1; got A {:?}, B {:?}, Q {:?}, R {:?}",
            a.shape(),
            b.shape(),
            q.shape(),
            r.shape()
        )))
    }
}

/// Returns `(M + M')/2` after checking that `M` is symmetric and positive semidefinite
/// (`definite = false`) or positive definite (`definite = true`), up to round-off.
pub(crate) fn symmetric_psd(
    name: &str,
    mat: &DMatrix<f64>,
    definite: bool,
) -> Result<DMatrix<f64>> {
    let scale = mat.amax().max(f64::MIN_POSITIVE);
    if (mat - mat.transpose()).amax() > 1e-10 * scale.max(1.0) {
        return Err(Error::InvalidArgument(format!("{name} is not symmetric")));
    }
    let sym = (mat + mat.transpose()) * 0.5;
    // A Cholesky factor of `sym - cI` proves every eigenvalue above c: with c at the
    // threshold of the test below, that settles it without the eigenvalues.
    let threshold = if definite { 1e-14 } else { -1e-12 } * scale;
    let shifted = &sym - DMatrix::<f64>::identity(sym.nrows(), sym.ncols()) * threshold;
    if shifted.cholesky().is_some() {
        return Ok(sym);
    }
    let lowest = sym.symmetric_eigenvalues().min();
    let bad = if definite {
        lowest <= 1e-14 * scale || sym.clone().cholesky().is_none()
    } else {
        lowest < -1e-12 * scale
    };
    if bad {
        let kind = if definite { "definite" } else { "semidefinite" };
        return Err(Error::NotPositiveDefinite(format!(
            "{name} is not positive {kind} (smallest eigenvalue {lowest:e})"
        )));
    }
    Ok(sym)
}

/// Runs the doubling iteration on flat row-major buffers, allocated once, with the products
/// and solves of `P`; `None` if it diverges, meets a singular `W_j`, or does not converge in
/// time.
fn doubling<P: Products>(
    a: &DMatrix<f64>,
    g: DMatrix<f64>,
    h: DMatrix<f64>,
    options: &DareOptions,
) -> Option<(DMatrix<f64>, usize)> {
    let n = a.nrows();
    let nn = n * n;
    // G and H are symmetric: their column-major storage is also row-major.
    let (mut g, mut h) = (g.as_slice().to_vec(), h.as_slice().to_vec());
    let mut a = a.transpose().as_slice().to_vec();
    let mut buf = vec![0.0; 6 * nn];
    let (w, rest) = buf.split_at_mut(nn);
    let (at, rest) = rest.split_at_mut(nn);
    let (x1, rest) = rest.split_at_mut(nn);
    let (y, rest) = rest.split_at_mut(nn);
    let (tmp, next) = rest.split_at_mut(nn);
    let mut piv = vec![0; n];
    let tol = options.tol.max(rounding_floor(n));
    let mut last_step = f64::INFINITY;
    for iter in 1..=options.max_iter {
        P::gemm(&g, n, n, &h, n, w);
        (0..n).for_each(|i| w[i * n + i] += 1.0);
        transpose(&a, n, at);
        x1.copy_from_slice(&a);
        P::gemm(&g, n, n, at, n, y);
        // X_1 = W^-1 A, Y = W^-1 G A'.
        if !P::lu_solve2(w, n, &mut piv, x1, y) {
            return None;
        }
        P::gemm(&h, n, n, x1, n, tmp);
        next.copy_from_slice(&h);
        P::gemm_tn_acc(&a, n, n, tmp, n, next);
        P::gemm_acc(&a, n, n, y, n, &mut g);
        P::gemm(&a, n, n, x1, n, tmp);
        a.copy_from_slice(tmp);
        let step = frobenius_diff(next, &h);
        symmetrize_into(next, n, &mut h);
        symmetrize_in_place(&mut g, n);
        let size = frobenius(&h).max(1.0);
        if !size.is_finite() {
            return None;
        }
        // Converged, or stalled at the rounding level after the quadratic phase: the
        // refinement and `verify` then decide.
        let stalled = step >= last_step && step <= STALL_BELOW * size;
        if step <= tol * size || stalled {
            return Some((DMatrix::from_row_slice(n, n, &h), iter));
        }
        last_step = step;
    }
    None
}

/// A doubling step that no longer shrinks and is below this share of `||H||_F` has reached
/// the rounding level (the iteration converges quadratically before that).
const STALL_BELOW: f64 = 1e-8;

/// The smallest relative step `||H_{j+1} - H_j||_F / ||H_j||_F` that rounding lets the
/// doubling reach for `n` states, `8 n ε`: each of the `n²` entries of the step carries an
/// error of about `n ε |H|`, so a fixed `1e-14` cannot be met from `n ≈ 50` on.
fn rounding_floor(n: usize) -> f64 {
    8.0 * n as f64 * f64::EPSILON
}

/// `K = (R + B'PB)^-1 B'PA` by a Cholesky solve.
fn gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let bt_p = b.transpose() * p;
    let s = r + &bt_p * b;
    let chol = s
        .cholesky()
        .ok_or_else(|| Error::NotPositiveDefinite("R + B'PB".into()))?;
    Ok(chol.solve(&(bt_p * a)))
}

/// Accepts `P` only if its relative `residual` (of [`relative_residual`]) is small and
/// `A - BK` is Schur stable: proved by [`lyapunov_certificate`] when it holds, else by the
/// eigenvalues (by `faer` when `faer`, else by nalgebra).
fn verify(
    residual: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    p: &DMatrix<f64>,
    k: &DMatrix<f64>,
    options: &DareOptions,
    faer: bool,
) -> Result<()> {
    if !(residual <= options.residual_tol) {
        return Err(Error::NoConvergence(format!(
            "DARE residual {residual:e} exceeds {:e}",
            options.residual_tol
        )));
    }
    let closed_loop = a - b * k;
    if lyapunov_certificate(&closed_loop, p) {
        return Ok(());
    }
    let rho = if faer {
        faer_spectral_radius(&closed_loop).unwrap_or_else(|| spectral_radius(&closed_loop))
    } else {
        spectral_radius(&closed_loop)
    };
    if !(rho < 1.0) {
        return Err(Error::Unstabilizable(format!(
            "no stabilizing solution: the closed loop A - BK has spectral radius {rho}"
        )));
    }
    Ok(())
}

/// True when `P - ηI` and `P - Acl'P Acl - ηI` both have Cholesky factors, with the margin
/// `η = 64 n ε ||P||_F (1 + ||Acl||_F²)` above the rounding error of `Acl'P Acl`: then `Acl` is
/// Schur stable, since an eigenpair `Acl v = λv` gives `(1 - |λ|²) v*Pv = v*(P - Acl'P Acl)v > 0`
/// with `v*Pv > 0`. It needs `P` positive definite (with `Q` singular it may not hold; the
/// caller then falls back to the eigenvalues), and is far cheaper than them.
fn lyapunov_certificate(acl: &DMatrix<f64>, p: &DMatrix<f64>) -> bool {
    let n = p.nrows();
    let eta = 64.0 * n as f64 * f64::EPSILON * p.norm() * (1.0 + acl.norm_squared());
    if !eta.is_finite() {
        return false;
    }
    let shift = DMatrix::<f64>::identity(n, n) * eta;
    let decrease = p - acl.transpose() * p * acl - &shift;
    (p - shift).cholesky().is_some() && decrease.cholesky().is_some()
}

/// The residual of the DARE relative to the size of its terms,
/// `||Q + A'PA - C - P||_F / (||Q||_F + ||A'PA||_F + ||C||_F + ||P||_F)` with
/// `C = A'PB (R + B'PB)^-1 B'PA`, so that rounding errors score about machine epsilon however
/// ill-conditioned the data are. NaN if `R + B'PB` is not positive definite.
pub(crate) fn relative_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let at_p = a.transpose() * p;
    let s = r + b.transpose() * p * b;
    let at_p_b = &at_p * b;
    let Some(chol) = s.cholesky() else {
        return f64::NAN;
    };
    let correction = &at_p_b * chol.solve(&at_p_b.transpose());
    let at_p_a = at_p * a;
    let residual = (q + &at_p_a - &correction - p).norm();
    residual / (q.norm() + at_p_a.norm() + correction.norm() + p.norm()).max(f64::MIN_POSITIVE)
}

/// `max |lambda_i(M)|` over the (complex) eigenvalues of a square matrix by `faer`'s
/// Hessenberg-Schur method; `None` if it does not converge.
fn faer_spectral_radius(m: &DMatrix<f64>) -> Option<f64> {
    let view = faer::MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols());
    let values = view.eigenvalues().ok()?;
    Some(values.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// `max |lambda_i(M)|` over the (complex) eigenvalues of a square matrix.
fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Explains a failed doubling iteration: [`Error::Unstabilizable`] when some eigenvalue
/// `|lambda| >= 1` of `A` fails the PBH rank test `rank [A - lambda I, B] = n`, otherwise
/// [`Error::NoConvergence`], blaming an unobservable unit-circle mode of `(A, Q)` only when
/// the PBH test `rank [A' - lambda I, Q] = n` on `|lambda| = 1` finds one.
fn diagnose(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>) -> Error {
    if let Some(lambda) = uncontrollable_unstable_mode(a, b) {
        return Error::Unstabilizable(format!(
            "(A, B) is not stabilizable: the mode lambda = {lambda} (|lambda| >= 1) is uncontrollable"
        ));
    }
    let on_circle = uncontrollable_unstable_mode(&a.transpose(), q)
        .filter(|lambda| (lambda.norm() - 1.0).abs() <= 1e-6);
    Error::NoConvergence(match on_circle {
        Some(lambda) => format!(
            "the doubling iteration did not converge: (A, Q) has the unobservable mode lambda = {lambda} on the unit circle"
        ),
        None => "the doubling iteration did not converge (the DARE is too ill-conditioned)".into(),
    })
}

/// An eigenvalue `lambda` of `A` with `|lambda| >= 1` for which `[A - lambda I, B]` loses rank.
pub(crate) fn uncontrollable_unstable_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Option<Complex<f64>> {
    let n = a.nrows();
    let scale = a.norm().max(b.norm()).max(1.0);
    a.complex_eigenvalues()
        .iter()
        .copied()
        .filter(|lambda| lambda.norm() >= 1.0 - 1e-9)
        .find(|&lambda| {
            let pbh = DMatrix::from_fn(n, n + b.ncols(), |i, j| {
                if j < n {
                    let diag = if i == j {
                        lambda
                    } else {
                        Complex::new(0.0, 0.0)
                    };
                    Complex::new(a[(i, j)], 0.0) - diag
                } else {
                    Complex::new(b[(i, j - n)], 0.0)
                }
            });
            pbh.singular_values().min() <= 1e-9 * scale
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn solve_dare(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> Result<Dare> {
        solve_dare_matrices(a, b, q, r, &DareOptions::default())
    }

    #[test]
    fn scalar_case_matches_closed_form() {
        // x' = a x + b u, q, r: p = q + a^2 p - a^2 b^2 p^2 / (r + b^2 p).
        let (a, b, q, r) = (1.2, 0.5, 2.0, 0.3);
        let sol = solve_dare(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        // Quadratic b^2 p^2 + (r - a^2 r - q b^2) p - q r = 0, positive root.
        let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
        let exact = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        assert!((sol.p[0] - exact).abs() < 1e-12 * exact);
    }

    #[test]
    fn unstabilizable_pair_is_an_error() {
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err =
            solve_dare(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap_err();
        assert!(matches!(err, Error::Unstabilizable(_)), "{err}");
    }

    #[test]
    fn unstable_mode_hidden_from_q_is_still_an_error() {
        // The unstable mode is uncontrollable and unweighted: a P exists but does not stabilize.
        let a = DMatrix::from_row_slice(2, 2, &[1.5, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let err = solve_dare(&a, &b, &q, &DMatrix::identity(1, 1)).unwrap_err();
        assert!(matches!(err, Error::Unstabilizable(_)), "{err}");
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let i2 = DMatrix::<f64>::identity(2, 2);
        let b = DMatrix::from_element(2, 1, 1.0);
        let r = DMatrix::identity(1, 1);
        let mut nan = i2.clone();
        nan[(0, 1)] = f64::NAN;
        assert!(matches!(
            solve_dare(&nan, &b, &i2, &r),
            Err(Error::NonFinite(_))
        ));
        assert!(matches!(
            solve_dare(&i2, &b, &i2, &i2),
            Err(Error::Shape(_))
        ));
        let neg = -DMatrix::<f64>::identity(1, 1);
        assert!(matches!(
            solve_dare(&i2, &b, &i2, &neg),
            Err(Error::NotPositiveDefinite(_))
        ));
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            solve_dare(&i2, &b, &asym, &r),
            Err(Error::InvalidArgument(_))
        ));
    }

    /// Over the crossover grid (n = 4 ... 32, m = 1 ... 8), the doubling with `faer`'s
    /// kernels and with the hand-written ones return the same verified `P` and `K` to
    /// rounding, on random stabilizable systems with unstable modes.
    #[test]
    fn faer_and_hand_written_kernels_agree() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let mut rng = StdRng::seed_from_u64(16);
        for n in [4, 8, 12, 16, 24, 32] {
            for m in [1, 2, 4, 8].into_iter().filter(|&m| m <= n) {
                let mut gauss = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
                let a = gauss(n, n) * (1.8 / (n as f64).sqrt());
                let (b, lq, lr) = (gauss(n, m), gauss(n, n), gauss(m, m));
                let q = &lq * lq.transpose() + DMatrix::identity(n, n) * 0.1;
                let r = &lr * lr.transpose() + DMatrix::identity(m, m) * 0.1;
                let [hand, fast] = [Kernels::HandWritten, Kernels::Faer].map(|kernels| {
                    let options = DareOptions {
                        kernels,
                        ..DareOptions::default()
                    };
                    solve_dare_matrices(&a, &b, &q, &r, &options).unwrap()
                });
                let rel = |x: &[f64], y: &[f64]| {
                    let gap: f64 = x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum();
                    (gap / y.iter().map(|v| v * v).sum::<f64>()).sqrt()
                };
                assert!(rel(&fast.p, &hand.p) <= 1e-10, "n = {n}, m = {m}: P");
                let cl = &a - &b * DMatrix::from_row_slice(m, n, &hand.k);
                let (rho, rho_faer) = (spectral_radius(&cl), faer_spectral_radius(&cl).unwrap());
                assert!(
                    (rho - rho_faer).abs() <= 1e-8,
                    "n = {n}, m = {m}: {rho} vs {rho_faer}"
                );
                assert!(rel(&fast.k, &hand.k) <= 1e-9, "n = {n}, m = {m}: K");
            }
        }
    }

    /// The Lyapunov certificate agrees with the eigenvalues: it holds for the Stein solution
    /// `P = Σ_j (A')^j A^j` of every stable closed loop drawn here, and whenever it holds, for
    /// that `P` or for a random positive definite one, the spectral radius is below one.
    #[test]
    fn lyapunov_certificate_proves_stability() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let mut rng = StdRng::seed_from_u64(1916);
        let mut stable = 0;
        for trial in 0..60 {
            let n = 1 + trial % 12;
            let mut gauss = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let raw = gauss(n, n);
            let l = gauss(n, n);
            let rho_raw = spectral_radius(&raw).max(1e-3);
            let acl = &raw * ((0.3 + 0.03 * (trial % 30) as f64) / rho_raw);
            let rho = spectral_radius(&acl);
            let random_p = &l * l.transpose() + DMatrix::identity(n, n) * 0.1;
            if lyapunov_certificate(&acl, &random_p) {
                assert!(rho < 1.0, "trial {trial}: certified with rho = {rho}");
            }
            if rho < 0.97 {
                let (mut p, mut power) = (DMatrix::identity(n, n), acl.clone());
                for _ in 0..4000 {
                    p += power.transpose() * &power;
                    power = &power * &acl;
                }
                assert!(lyapunov_certificate(&acl, &p), "trial {trial}: rho = {rho}");
                stable += 1;
            } else if rho >= 1.0 {
                assert!(!lyapunov_certificate(&acl, &DMatrix::identity(n, n)));
            }
        }
        assert!(stable >= 20, "only {stable} stable closed loops drawn");
    }

    fn arb_system()
    -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
        (1usize..=6, 1usize..=3).prop_flat_map(|(n, m)| {
            (
                proptest::collection::vec(-1.5f64..1.5, n * n),
                proptest::collection::vec(-1.0f64..1.0, n * m),
                proptest::collection::vec(-1.0f64..1.0, n * n),
                proptest::collection::vec(-1.0f64..1.0, m * m),
            )
                .prop_map(move |(a, b, q, r)| {
                    let lq = DMatrix::from_row_slice(n, n, &q);
                    let lr = DMatrix::from_row_slice(m, m, &r);
                    (
                        DMatrix::from_row_slice(n, n, &a),
                        DMatrix::from_row_slice(n, m, &b),
                        &lq * lq.transpose() + DMatrix::identity(n, n) * 0.1,
                        &lr * lr.transpose() + DMatrix::identity(m, m) * 0.1,
                    )
                })
        })
    }

    proptest! {
        /// Whatever it returns is a verified stabilizing solution; when (A, B) is stabilizable,
        /// it returns one.
        #[test]
        fn solutions_are_stabilizing_with_small_residual((a, b, q, r) in arb_system()) {
            match solve_dare(&a, &b, &q, &r) {
                Ok(sol) => {
                    let p = DMatrix::from_row_slice(sol.n, sol.n, &sol.p);
                    let k = DMatrix::from_row_slice(sol.m, sol.n, &sol.k);
                    let res = relative_residual(&a, &b, &q, &r, &p);
                    prop_assert!(res < 1e-9, "residual {res:e}");
                    prop_assert!(spectral_radius(&(&a - &b * &k)) < 1.0);
                    prop_assert!(p.symmetric_eigenvalues().min() > -1e-9 * p.norm());
                }
                Err(Error::Unstabilizable(_)) => {
                    prop_assert!(uncontrollable_unstable_mode(&a, &b).is_some());
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }
    }
}
