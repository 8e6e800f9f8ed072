//! The exact box law of the memory's controllers for `m >= 2`: the projection of a proposal
//! onto the control box in the metric of a stored control Hessian.
//!
//! An exemplar's local model of the cost-to-go in the control, around its proposal
//! `u* = u_i + k_i + K_i (x - x_i)` (the unconstrained minimizer), is
//! `1/2 du' Q_uu du + du' (Q_u + Q_ux dx)` with `du = u - u_i`, which equals
//! `1/2 (u - u*)' Q_uu (u - u*)` up to a constant. Its minimizer over the box is therefore
//!
//! ```text
//! u = argmin_{lower <= u <= upper} 1/2 (u - u*)' Q_uu (u - u*),
//! ```
//!
//! the `Q_uu`-metric projection of `u*` onto the box: `u*` itself when it lies inside, and
//! `clip(u*)` when `m = 1` (or `Q_uu` is diagonal), but not in general. It is solved here as
//! the box-QP `min 1/2 d' Q_uu d` over `lower - u* <= d <= upper - u*` with [`BoxQp`],
//! warm-started from the clipped solution `d = clip(u*) - u*`, and accepted only at a KKT point
//! ([`KKT_TOL`]); a control at a bound is that bound exactly.
//!
//! The workspaces live in a thread-local, so a control step allocates nothing once a thread
//! has served its first projection for a given `m`.

use std::cell::RefCell;

use crate::boxqp::{BoxQp, BoxQpOptions, KKT_TOL, kkt_residual_with};
use crate::error::{Error, Result};

/// The buffers of one thread's projections for `m` controls.
#[derive(Debug)]
struct Workspace {
    qp: BoxQp,
    hessian: Vec<f64>,
    zeros: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    step: Vec<f64>,
    grad: Vec<f64>,
}

impl Workspace {
    /// Buffers for `m` controls.
    fn new(m: usize) -> Result<Self> {
        Ok(Workspace {
            qp: BoxQp::new(m, BoxQpOptions::default())?,
            hessian: vec![0.0; m * m],
            zeros: vec![0.0; m],
            lower: vec![0.0; m],
            upper: vec![0.0; m],
            step: vec![0.0; m],
            grad: vec![0.0; m],
        })
    }

    /// Overwrites `u` (the proposal `u*`) with its projection in the metric of `self.hessian`.
    fn project(&mut self, lower: &[f64], upper: &[f64], u: &mut [f64]) -> Result<()> {
        for i in 0..u.len() {
            self.lower[i] = lower[i] - u[i];
            self.upper[i] = upper[i] - u[i];
            self.step[i] = 0.0f64.clamp(self.lower[i], self.upper[i]);
        }
        let status = self.qp.solve_checked(
            &self.hessian,
            &self.zeros,
            &self.lower,
            &self.upper,
            &mut self.step,
        )?;
        let residual = kkt_residual_with(
            &self.hessian,
            &self.zeros,
            &self.lower,
            &self.upper,
            &self.step,
            &mut self.grad,
        );
        if !(residual <= KKT_TOL) {
            return Err(Error::NoConvergence(format!(
                "the box-QP of the exact law stopped ({status:?}) at a point that is not a \
                 solution (relative KKT residual {residual:e} > {KKT_TOL:e})"
            )));
        }
        for i in 0..u.len() {
            u[i] = if self.step[i] <= self.lower[i] {
                lower[i]
            } else if self.step[i] >= self.upper[i] {
                upper[i]
            } else {
                (u[i] + self.step[i]).clamp(lower[i], upper[i])
            };
        }
        Ok(())
    }
}

thread_local! {
    /// This thread's workspace, for the `m` of its last projection.
    static WORKSPACE: RefCell<Option<Workspace>> = const { RefCell::new(None) };
}

/// Whether `lower_i <= u_i <= upper_i` for every `i`: then `u` is its own projection.
#[inline(always)]
pub(crate) fn inside(u: &[f64], lower: &[f64], upper: &[f64]) -> bool {
    u.iter()
        .zip(lower.iter().zip(upper))
        .all(|(v, (lo, hi))| *lo <= *v && *v <= *hi)
}

/// Overwrites the finite proposal `u` (`m`) with `argmin_{lower <= v <= upper} 1/2 (v - u)' H
/// (v - u)`, where `H = Σ_j c_j H_j / Σ_j c_j` averages the symmetric positive definite
/// `m x m` blocks `H_j` of `blocks` (`(c_j, H_j)` pairs, `c_j > 0`, `total = Σ_j c_j`).
///
/// Errors: a box-QP that stops short of a KKT point ([`Error::NoConvergence`]), or an `H`
/// whose free block is not positive definite ([`Error::NotPositiveDefinite`]); the memory
/// checks every stored block, so neither is expected.
pub(crate) fn project<'h>(
    blocks: impl Iterator<Item = (f64, &'h [f64])>,
    total: f64,
    lower: &[f64],
    upper: &[f64],
    u: &mut [f64],
) -> Result<()> {
    let m = u.len();
    WORKSPACE.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.as_ref().is_none_or(|w| w.zeros.len() != m) {
            *slot = Some(Workspace::new(m)?);
        }
        let ws = slot.as_mut().expect("the workspace was just made");
        ws.hessian.fill(0.0);
        for (c, h) in blocks {
            for (acc, v) in ws.hessian.iter_mut().zip(h) {
                *acc += c * v;
            }
        }
        ws.hessian.iter_mut().for_each(|v| *v /= total);
        ws.project(lower, upper, u)
    })
}

#[cfg(test)]
/// The box projection by exhaustive active-set enumeration for `m <= 3`, the tests' oracle.
/// Every candidate: each control free, at its lower or at its upper bound; the free ones solve `H_ff v_f = H_ff u*_f -
/// H_fc (v_c - u*_c)`. The projection is the feasible candidate of least objective.
pub(crate) fn enumerate(h: &[f64], ustar: &[f64], lower: &[f64], upper: &[f64]) -> Vec<f64> {
    use nalgebra::{DMatrix, DVector};
    let m = ustar.len();
    let objective = |v: &[f64]| -> f64 {
        let d: Vec<f64> = (0..m).map(|i| v[i] - ustar[i]).collect();
        (0..m)
            .map(|i| d[i] * (0..m).map(|j| h[i * m + j] * d[j]).sum::<f64>())
            .sum::<f64>()
            / 2.0
    };
    let mut best: Option<(f64, Vec<f64>)> = None;
    for code in 0..3usize.pow(m as u32) {
        let states: Vec<usize> = (0..m).map(|i| code / 3usize.pow(i as u32) % 3).collect();
        let mut v: Vec<f64> = (0..m)
            .map(|i| match states[i] {
                1 => lower[i],
                2 => upper[i],
                _ => 0.0,
            })
            .collect();
        let free: Vec<usize> = (0..m).filter(|&i| states[i] == 0).collect();
        if !free.is_empty() {
            let hff = DMatrix::from_fn(free.len(), free.len(), |a, b| h[free[a] * m + free[b]]);
            let rhs = DVector::from_fn(free.len(), |a, _| {
                let i = free[a];
                (0..m)
                    .map(|j| {
                        let dj = if states[j] == 0 { 0.0 } else { v[j] - ustar[j] };
                        -h[i * m + j] * dj
                    })
                    .sum::<f64>()
            });
            let d = hff.lu().solve(&rhs).unwrap();
            for (a, &i) in free.iter().enumerate() {
                v[i] = ustar[i] + d[a];
            }
        }
        let feasible = (0..m).all(|i| v[i] >= lower[i] - 1e-12 && v[i] <= upper[i] + 1e-12);
        if feasible && best.as_ref().is_none_or(|(b, _)| objective(&v) < *b) {
            best = Some((objective(&v), v));
        }
    }
    best.unwrap().1
}

#[cfg(test)]
/// A small deterministic generator in [-1, 1).
pub(crate) fn stream(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

#[cfg(test)]
/// A random symmetric positive definite `m x m` matrix `L L' + 0.05 I` from `next`.
pub(crate) fn spd(m: usize, next: &mut impl FnMut() -> f64) -> Vec<f64> {
    let l: Vec<f64> = (0..m * m).map(|_| next()).collect();
    let mut h = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            h[i * m + j] = (0..m).map(|k| l[i * m + k] * l[j * m + k]).sum::<f64>();
        }
        h[i * m + i] += 0.05;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On random SPD Hessians, proposals and boxes for m = 1, 2, 3, the projection equals the
    /// exhaustive active-set enumeration, respects the bounds exactly, and for m = 1 is the clip.
    #[test]
    fn projection_equals_the_enumerated_box_qp() {
        let mut next = stream(17);
        for trial in 0..3000 {
            let m = 1 + trial % 3;
            let h = spd(m, &mut next);
            let lower: Vec<f64> = (0..m).map(|_| -0.2 - next().abs()).collect();
            let upper: Vec<f64> = (0..m).map(|_| 0.2 + next().abs()).collect();
            let ustar: Vec<f64> = (0..m).map(|_| 3.0 * next()).collect();
            let mut u = ustar.clone();
            project([(1.0, &h[..])].into_iter(), 1.0, &lower, &upper, &mut u).unwrap();
            let want = enumerate(&h, &ustar, &lower, &upper);
            for i in 0..m {
                assert!(lower[i] <= u[i] && u[i] <= upper[i], "trial {trial}: {u:?}");
                assert!(
                    (u[i] - want[i]).abs() <= 1e-8 * (1.0 + want[i].abs()),
                    "trial {trial}: {u:?} != {want:?}"
                );
                let clipped = ustar[i].clamp(lower[i], upper[i]);
                if m == 1 {
                    assert_eq!(u[i], clipped, "m = 1 is the clip");
                }
                if want[i] == lower[i] || want[i] == upper[i] {
                    assert_eq!(u[i], want[i], "a control at a bound is the bound exactly");
                }
            }
        }
    }

    /// A box-QP that stops short of a KKT point is an error, never a control: with no
    /// iterations the solver returns its warm start, the clip, which is not the projection
    /// here, and `u` is left as the proposal.
    #[test]
    fn a_qp_that_stops_short_is_an_error() {
        let mut ws = Workspace::new(2).unwrap();
        let stopped = BoxQpOptions {
            max_iter: 0,
            ..Default::default()
        };
        ws.qp = BoxQp::new(2, stopped).unwrap();
        ws.hessian.copy_from_slice(&[2.0, 0.9, 0.9, 1.0]);
        let mut u = [2.0, 0.5];
        let err = ws.project(&[-1.0, -1.0], &[1.0, 1.0], &mut u).unwrap_err();
        assert!(matches!(err, Error::NoConvergence(_)), "{err:?}");
        assert_eq!(u, [2.0, 0.5]);
    }

    /// The average of two blocks is the metric: projecting with `(H_1 + 3 H_2) / 4` directly
    /// gives the same control.
    #[test]
    fn blocks_are_averaged_with_their_weights() {
        let (h1, h2) = ([2.0, 0.9, 0.9, 1.0], [1.0, -0.3, -0.3, 3.0]);
        let mean: Vec<f64> = (0..4).map(|i| (h1[i] + 3.0 * h2[i]) / 4.0).collect();
        let (lower, upper) = ([-1.0, -1.0], [1.0, 1.0]);
        let (mut a, mut b) = ([2.0, 0.5], [2.0, 0.5]);
        project(
            [(1.0, &h1[..]), (3.0, &h2[..])].into_iter(),
            4.0,
            &lower,
            &upper,
            &mut a,
        )
        .unwrap();
        project([(1.0, &mean[..])].into_iter(), 1.0, &lower, &upper, &mut b).unwrap();
        assert!((a[0] - b[0]).abs() < 1e-14 && (a[1] - b[1]).abs() < 1e-14);
        assert_eq!(a[0], 1.0);
        assert!(inside(&a, &lower, &upper));
    }
}
