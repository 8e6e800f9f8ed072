//! The value terms of a solution's steps or of a memory's exemplars, and the cost-to-go they
//! predict.
//!
//! For row `i` (step `i` of a solution, or exemplar `i` of a memory) with state `x_i`, the
//! terms come from the time-independent backward pass (the pass with terminal value
//! `V_H(x) = (x - x_G)' P_G (x - x_G)`, `P_G` the goal's DARE solution, see [`crate::ilqr`]):
//!
//! ```text
//! V_i    = sum_{i<=k<H} (x_k - x_G)' Q (x_k - x_G) + (u_k - u_G)' R (u_k - u_G)  +  (x_H - x_G)' P_G (x_H - x_G)
//! V_x,i  = the pass's V_x at step i          (n)
//! V_xx,i = the pass's V_xx at step i         (n x n)
//! ```
//!
//! `V_i` is the cost of following the solution from step `i` to the end, the final state
//! priced by `P_G` (no factor 1/2, as in the cost of [`crate::cost`], so that `V_xx,H = 2 P_G`):
//! it is comparable across solutions of different horizons and steps. The predicted
//! cost-to-go from a state `x` is the pass's quadratic model around `x_i`,
//!
//! ```text
//! c_i(x) = V_i + V_x,i' dx + 1/2 dx' V_xx,i dx,    dx = x - x_i,
//! ```
//!
//! which [`crate::controller::Selection::Value`] minimizes over the `k` nearest exemplars.
//! For a linear system with a quadratic cost and no active bound, and a nominal that is
//! optimal for the terminal weight `P_G`, `c_i` is the exact optimal cost-to-go.

use crate::error::{Error, Result, buffer_len, ensure_finite, ensure_len};

/// Per-row value terms (row-major, `N` rows): `V_i`, `V_x,i` and `V_xx,i` of the module docs.
///
/// One row of two states: `V = 1`, `V_x = (1, 0)`, `V_xx = 2 I` (a NaN or a missing value is
/// an error of [`ValueTerms::validate`], which [`crate::Memory::new`] runs):
///
/// ```
/// let mut terms = mbilqr_core::ValueTerms { values: vec![1.0], gradients: vec![1.0, 0.0],
///     hessians: vec![2.0, 0.0, 0.0, 2.0] };
/// assert!(terms.validate(1, 2).is_ok() && terms.validate(1, 3).is_err());
/// terms.hessians[1] = f64::NAN;
/// assert!(terms.validate(1, 2).is_err());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ValueTerms {
    /// `V_i`, `N`.
    pub values: Vec<f64>,
    /// `V_x,i`, `N x n`.
    pub gradients: Vec<f64>,
    /// `V_xx,i`, `N x n x n`.
    pub hessians: Vec<f64>,
}

impl ValueTerms {
    /// The number of rows `N`.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// `c_i(x) = V_i + V_x,i'(x - x_i) + 1/2 (x - x_i)' V_xx,i (x - x_i)` for row `i` at
    /// `x_i` (`n = len(x)`; the caller passes a row `i < N` of validated terms and `x`, `x_i`
    /// of length `n`). With `V = 1`, `V_x = (1, 0)` and `V_xx = 2 I` at `x_i = 0`, the
    /// prediction at `x = (1, 1)` is `1 + 1 + (1 + 1) = 4` (see the tests).
    #[inline]
    pub(crate) fn predicted(&self, i: usize, x: &[f64], xi: &[f64]) -> f64 {
        let n = x.len();
        let g = &self.gradients[i * n..(i + 1) * n];
        let h = &self.hessians[i * n * n..(i + 1) * n * n];
        let mut c = self.values[i];
        for r in 0..n {
            let dr = x[r] - xi[r];
            let hd: f64 = (0..n).map(|j| h[r * n + j] * (x[j] - xi[j])).sum();
            c += dr * (g[r] + 0.5 * hd);
        }
        c
    }

    /// Checks `N = len` rows of `n` states and that every value is finite.
    ///
    /// Errors: other lengths ([`Error::Shape`]), NaN or infinity ([`Error::NonFinite`]).
    pub fn validate(&self, len: usize, n: usize) -> Result<()> {
        if self.values.len() != len {
            return Err(Error::Shape(format!(
                "values has {} entries, expected {len}",
                self.values.len()
            )));
        }
        ensure_len(
            "value_gradients",
            &self.gradients,
            buffer_len("V_x", &[len, n])?,
        )?;
        ensure_len(
            "value_hessians",
            &self.hessians,
            buffer_len("V_xx", &[len, n, n])?,
        )?;
        ensure_finite("values", &self.values)?;
        ensure_finite("value_gradients", &self.gradients)?;
        ensure_finite("value_hessians", &self.hessians)
    }

    /// The rows `indices` in that order (each `< N`, checked by the caller), for `n` states.
    pub(crate) fn rows(&self, indices: &[usize], n: usize) -> Self {
        let pick = |v: &[f64], w: usize| -> Vec<f64> {
            indices
                .iter()
                .flat_map(|&i| v[i * w..i * w + w].iter().copied())
                .collect()
        };
        ValueTerms {
            values: pick(&self.values, 1),
            gradients: pick(&self.gradients, n),
            hessians: pick(&self.hessians, n * n),
        }
    }

    /// The rows of `parts` in order.
    pub(crate) fn concat<'a>(parts: impl Iterator<Item = &'a ValueTerms> + Clone) -> Self {
        let cat = |f: fn(&ValueTerms) -> &Vec<f64>| {
            parts.clone().flat_map(|p| f(p).iter().copied()).collect()
        };
        ValueTerms {
            values: cat(|p| &p.values),
            gradients: cat(|p| &p.gradients),
            hessians: cat(|p| &p.hessians),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predicted_is_the_quadratic_model() {
        let terms = ValueTerms {
            values: vec![1.0, 0.0],
            gradients: vec![1.0, 0.0, 0.5, -1.0],
            hessians: vec![2.0, 0.0, 0.0, 2.0, 1.0, 3.0, 3.0, 4.0],
        };
        assert_eq!(terms.predicted(0, &[1.0, 1.0], &[0.0, 0.0]), 4.0);
        // Row 1 at x_1 = (1, 2), x = (2, 0): dx = (1, -2), V_x'dx = 2.5,
        // dx'V_xx dx = 1 - 12 + 16 = 5.
        assert_eq!(terms.predicted(1, &[2.0, 0.0], &[1.0, 2.0]), 2.5 + 2.5);
        let picked = terms.rows(&[1, 1, 0], 2);
        assert_eq!(picked.values, vec![0.0, 0.0, 1.0]);
        assert_eq!(picked.hessians[8..], terms.hessians[..4]);
        let both = ValueTerms::concat([&terms, &picked].into_iter());
        assert_eq!((both.len(), both.gradients.len()), (5, 10));
    }
}
