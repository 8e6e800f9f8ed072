//! The memory of exemplars (the paper's data set `D = {(x_i, y_i)}`, section II-C).
//!
//! Exemplar `i` holds the state `x_i` (`n`), the control `u_i` (`m`), the time-dependent
//! gain `K_i` (`m x n`), optionally the time-independent gain `K^TI_i` (`m x n`, section
//! II-D), the value terms `V_i`, `V_x,i`, `V_xx,i` of [`crate::value`], the TI pass's control
//! Hessian `Q^TI_uu,i` (`m x m`) that the exact box-QP law of [`crate::controller`] needs when
//! `m >= 2`, and its provenance: the solution id and the time
//! index within that solution. The
//! memory also holds the control bounds, the state weights of the metric, an optional goal
//! and a free-form JSON object (system name, `dt`, costs, ...), and a [`KdTree`] over the
//! states built with the weights.
//!
//! All arrays are row-major: `states` is `N x n`, `gains` is `N` blocks of `m x n`. A
//! [`Memory`] keeps the states in one place only, its [`KdTree`] (which stores them
//! unscaled, in its leaf blocks): [`Memory::state`] and [`Memory::states`] give them back
//! exactly, and the `states` of [`Memory::exemplars`] is empty.

use serde_json::{Map, Value};

use crate::boxqp::check_box;
use crate::dense::cholesky_in_place;
use crate::error::{Error, Result, buffer_len, ensure_finite, ensure_len};
use crate::kdtree::{KdTree, TreeParts};
use crate::pages;
use crate::value::ValueTerms;

/// The per-exemplar arrays of a memory (row-major, `N` rows each).
///
/// ```
/// let data = mbilqr_core::Exemplars::new(2, 1, vec![0.0, 0.0, 1.0, 1.0], vec![0.5, -0.5], vec![0.0; 4]);
/// assert_eq!((data.len(), data.steps.clone()), (2, vec![0, 1]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Exemplars {
    /// `n`, the state dimension.
    pub state_dim: usize,
    /// `m`, the control dimension.
    pub control_dim: usize,
    /// `x_i`, `N x n`.
    pub states: Vec<f64>,
    /// `u_i`, `N x m`.
    pub controls: Vec<f64>,
    /// `K_i`, `N x m x n`.
    pub gains: Vec<f64>,
    /// `K^TI_i`, `N x m x n`, if known.
    pub ti_gains: Option<Vec<f64>>,
    /// `u_i + k^TI_i`, `N x m`, if known (only with `ti_gains`): the nominal control of the TI
    /// backward pass's own law `u = clip(u_i + k^TI_i + K^TI_i (x - x_i))`, used by `C-TI-FF`;
    /// it may lie beyond the bounds (the feed-forward is unclamped, see [`crate::ilqr::Solution`]).
    pub ti_controls: Option<Vec<f64>>,
    /// The value terms `V_i` (`N`), `V_x,i` (`N x n`), `V_xx,i` (`N x n x n`) of
    /// [`crate::value`], if known: what [`crate::controller::Selection::Value`] needs.
    pub values: Option<ValueTerms>,
    /// `Q^TI_uu,i + μI`, `N x m x m` (symmetric positive definite), if known (only with
    /// `ti_gains`): the control Hessian of the TI pass, that of `K^TI_i` and `k^TI_i`, the
    /// metric of the C-TI and C-TI-FF laws for `m >= 2`.
    pub ti_quu: Option<Vec<f64>>,
    /// The id of the solution each exemplar came from (`N`).
    pub solution_ids: Vec<u32>,
    /// The time index of each exemplar within its solution (`N`).
    pub steps: Vec<u32>,
}

impl Exemplars {
    /// Exemplars of `n` states and `m` controls from the states (`N x n`), controls (`N x m`)
    /// and TD gains (`N x m x n`), without TI gains, all from one solution in time order:
    /// `solution_ids_i = 0`, `steps_i = i` (checked by [`Memory::new`]).
    ///
    /// It cannot fail: it allocates only `N = len(states) / n` ids and steps, fewer bytes than
    /// the states the caller already holds, whatever `n`; the fields are public, so the
    /// checks belong to [`Memory::new`].
    pub fn new(n: usize, m: usize, states: Vec<f64>, controls: Vec<f64>, gains: Vec<f64>) -> Self {
        let len = states.len() / n.max(1);
        Exemplars {
            state_dim: n,
            control_dim: m,
            states,
            controls,
            gains,
            ti_gains: None,
            ti_controls: None,
            values: None,
            ti_quu: None,
            solution_ids: vec![0; len],
            steps: (0..len).map(|i| i as u32).collect(),
        }
    }

    /// The number of exemplars `N`, the length of `steps` (`states.len() / n` where the
    /// states are here: see [`Memory::exemplars`]).
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// True when there are no exemplars.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Checks `n, m >= 1`, every length against `N` and that every value is finite.
    fn validate(&self) -> Result<()> {
        let n = self.state_dim;
        if n > 0 && !self.states.len().is_multiple_of(n) {
            return Err(Error::Shape(format!(
                "{} state values are not rows of {n}",
                self.states.len()
            )));
        }
        self.validate_rows(self.states.len() / n.max(1))?;
        ensure_finite("states", &self.states)
    }

    /// The checks of [`Exemplars::validate`] but those of the states, for `len` exemplars.
    fn validate_rows(&self, len: usize) -> Result<()> {
        let (n, m) = (self.state_dim, self.control_dim);
        if n == 0 || m == 0 {
            return Err(Error::Shape(format!(
                "dimensions n = {n}, m = {m} must be >= 1"
            )));
        }
        if len > u32::MAX as usize {
            return Err(Error::InvalidArgument(format!(
                "{len} exemplars exceed u32::MAX"
            )));
        }
        let (per_u, per_k) = (
            buffer_len("controls", &[len, m])?,
            buffer_len("gains", &[len, m, n])?,
        );
        ensure_len("controls", &self.controls, per_u)?;
        ensure_len("gains", &self.gains, per_k)?;
        if let Some(ti) = &self.ti_gains {
            ensure_len("ti_gains", ti, per_k)?;
            ensure_finite("ti_gains", ti)?;
        }
        if let Some(tc) = &self.ti_controls {
            if self.ti_gains.is_none() {
                return Err(Error::InvalidArgument("ti_controls need ti_gains".into()));
            }
            ensure_len("ti_controls", tc, per_u)?;
            ensure_finite("ti_controls", tc)?;
        }
        if let Some(values) = &self.values {
            values.validate(len, n)?;
        }
        if self.ti_quu.is_some() && self.ti_gains.is_none() {
            return Err(Error::InvalidArgument("ti_quu needs ti_gains".into()));
        }
        if let Some(hessians) = &self.ti_quu {
            ensure_len("ti_quu", hessians, buffer_len("ti_quu", &[len, m, m])?)?;
            ensure_finite("ti_quu", hessians)?;
            check_spd("ti_quu", hessians, m)?;
        }
        for (what, v) in [("solution_ids", &self.solution_ids), ("steps", &self.steps)] {
            if v.len() != len {
                return Err(Error::Shape(format!(
                    "{what} has {} values, expected {len}",
                    v.len()
                )));
            }
        }
        ensure_finite("controls", &self.controls)?;
        ensure_finite("gains", &self.gains)
    }
}

/// The per-memory metadata.
///
/// ```
/// let meta = mbilqr_core::Metadata::unbounded(2, 1).unwrap().with_extra_json(r#"{"dt": 0.02}"#).unwrap();
/// assert!(mbilqr_core::Metadata::unbounded(usize::MAX, 1).is_err());
/// assert_eq!(meta.extra_json(), r#"{"dt":0.02}"#);
/// assert_eq!(meta.weights, vec![1.0, 1.0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    /// The lower control bound (`m`; `-inf` where unbounded).
    pub lower: Vec<f64>,
    /// The upper control bound (`m`; `+inf` where unbounded).
    pub upper: Vec<f64>,
    /// The state weights `w_j >= 0` of the metric (`n`; ones for the plain Euclidean one).
    pub weights: Vec<f64>,
    /// The goal state (`n`), if known.
    pub goal: Option<Vec<f64>>,
    /// Free-form JSON: system name, `dt`, costs, ...
    pub extra: Map<String, Value>,
}

impl Metadata {
    /// Unbounded controls, unit weights, no goal and no extra fields for `n` states and
    /// `m` controls.
    ///
    /// Errors: an `n` or `m` too large to allocate ([`Error::InvalidArgument`]).
    pub fn unbounded(n: usize, m: usize) -> Result<Self> {
        Ok(Metadata {
            lower: vec![f64::NEG_INFINITY; buffer_len("lower", &[m])?],
            upper: vec![f64::INFINITY; m],
            weights: vec![1.0; buffer_len("weights", &[n])?],
            goal: None,
            extra: Map::new(),
        })
    }

    /// Replaces the free-form fields by the JSON object `json`
    /// ([`Error::InvalidArgument`] if it is not valid JSON or not an object).
    pub fn with_extra_json(mut self, json: &str) -> Result<Self> {
        match serde_json::from_str(json) {
            Ok(Value::Object(map)) => self.extra = map,
            Ok(_) => return Err(Error::InvalidArgument("meta must be a JSON object".into())),
            Err(e) => return Err(Error::InvalidArgument(format!("meta is not JSON: {e}"))),
        }
        Ok(self)
    }

    /// The free-form fields as compact JSON text.
    pub fn extra_json(&self) -> String {
        Value::Object(self.extra.clone()).to_string()
    }

    /// Checks the lengths, that no value is NaN, the bounds by [`check_box`] (`lower <= upper`,
    /// no `lower = +inf` or `upper = -inf`), finite weights `>= 0` and a finite goal.
    fn validate(&self, n: usize, m: usize) -> Result<()> {
        ensure_len("lower", &self.lower, m)?;
        ensure_len("upper", &self.upper, m)?;
        ensure_len("weights", &self.weights, n)?;
        if self.lower.iter().chain(&self.upper).any(|v| v.is_nan()) {
            return Err(Error::NonFinite("control bounds (NaN)".into()));
        }
        check_box("the control bounds", &self.lower, &self.upper)?;
        ensure_finite("weights", &self.weights)?;
        if self.weights.iter().any(|&w| w < 0.0) {
            return Err(Error::InvalidArgument("weights must be >= 0".into()));
        }
        if let Some(goal) = &self.goal {
            ensure_len("goal", goal, n)?;
            ensure_finite("goal", goal)?;
        }
        Ok(())
    }
}

/// A memory: exemplars, metadata and the k-d tree over the (weighted) states. Immutable;
/// growing or pruning makes a new memory ([`Memory::concat`], [`Memory::select`]).
///
/// ```
/// use mbilqr_core::{Exemplars, Memory, Metadata};
/// let data = Exemplars::new(1, 1, vec![0.0, 1.0, 3.0], vec![0.1, 0.2, 0.3], vec![0.0; 3]);
/// let memory = Memory::new(data, Metadata::unbounded(1, 1).unwrap()).unwrap();
/// let picked = memory.select(&[2, 0]).unwrap();
/// assert_eq!(picked.exemplars().controls, vec![0.3, 0.1]);
/// assert_eq!(Memory::concat(&[&memory, &picked]).unwrap().len(), 5);
/// ```
#[derive(Debug, Clone)]
pub struct Memory {
    data: Exemplars,
    meta: Metadata,
    tree: KdTree,
}

impl Memory {
    /// Validates the arrays and metadata and builds the tree.
    ///
    /// Errors: [`Error::Shape`] for a zero dimension or a length that does not match `N`,
    /// [`Error::NonFinite`] for NaN/Inf in states, controls, gains, value terms, weights or goal (or NaN
    /// in the bounds), [`Error::InvalidArgument`] for bounds that hold no control (`lower >
    /// upper`, `lower = +inf`, `upper = -inf`), a negative weight, or weighted states whose
    /// squared distances could overflow (`n · max_j w_j (max_i x_ij - min_i x_ij)²` not
    /// finite, see [`KdTree::new`]).
    /// An empty memory (`N = 0`) is valid; queries on it fail with [`Error::EmptyMemory`].
    pub fn new(data: Exemplars, meta: Metadata) -> Result<Self> {
        data.validate()?;
        meta.validate(data.state_dim, data.control_dim)?;
        // The controllers read these at random: keep large ones on huge pages. The states
        // go to the tree, which keeps them (the only copy) in its leaf blocks.
        let mut data = data;
        let states = pages::huge_copy(std::mem::take(&mut data.states));
        let data = on_huge_pages(data);
        let tree = KdTree::from_rows(states, data.state_dim, tree_weights(&meta))?;
        Ok(Memory { data, meta, tree })
    }

    /// The memory of `data` (whose `states` must be empty) and `meta` with the states in the
    /// tree of `parts` (what a memory file of format version 5 stores), after the checks of
    /// [`Memory::new`] and of the tree's parts (`KdTree::from_parts`): no tree is built.
    pub(crate) fn with_tree(data: Exemplars, meta: Metadata, parts: TreeParts) -> Result<Self> {
        if !data.states.is_empty() {
            return Err(Error::InvalidArgument(
                "a memory with its tree takes its states from the tree".into(),
            ));
        }
        data.validate_rows(parts.index.len())?;
        meta.validate(data.state_dim, data.control_dim)?;
        let data = on_huge_pages(data);
        let tree = KdTree::from_parts(parts, data.state_dim, tree_weights(&meta))?;
        Ok(Memory { data, meta, tree })
    }

    /// The concatenation of `parts` in order (exemplar `i` of part `p` follows all of the
    /// parts before it), with the metadata of the first part.
    ///
    /// Errors: no parts ([`Error::InvalidArgument`]), different dimensions
    /// ([`Error::Shape`]), different bounds, weights or goal, or TI gains (TI controls, value
    /// terms) in some parts only ([`Error::InvalidArgument`]).
    pub fn concat(parts: &[&Memory]) -> Result<Self> {
        let first = parts
            .first()
            .ok_or_else(|| Error::InvalidArgument("concat needs at least one memory".into()))?;
        let with_ti = first.data.ti_gains.is_some();
        for p in parts {
            check_compatible(first, p, with_ti)?;
        }
        let cat = |f: fn(&Exemplars) -> &Vec<f64>| {
            parts
                .iter()
                .flat_map(|p| f(&p.data).iter().copied())
                .collect()
        };
        let cat_u32 = |f: fn(&Exemplars) -> &Vec<u32>| {
            parts
                .iter()
                .flat_map(|p| f(&p.data).iter().copied())
                .collect()
        };
        let data = Exemplars {
            state_dim: first.data.state_dim,
            control_dim: first.data.control_dim,
            states: parts.iter().flat_map(|p| p.states()).collect(),
            controls: cat(|d| &d.controls),
            gains: cat(|d| &d.gains),
            ti_gains: with_ti.then(|| {
                parts
                    .iter()
                    .flat_map(|p| p.data.ti_gains.iter().flatten().copied())
                    .collect()
            }),
            ti_controls: first.data.ti_controls.is_some().then(|| {
                parts
                    .iter()
                    .flat_map(|p| p.data.ti_controls.iter().flatten().copied())
                    .collect()
            }),
            values: first
                .data
                .values
                .is_some()
                .then(|| ValueTerms::concat(parts.iter().flat_map(|p| p.data.values.as_ref()))),
            ti_quu: first.data.ti_quu.is_some().then(|| {
                parts
                    .iter()
                    .flat_map(|p| p.data.ti_quu.iter().flatten().copied())
                    .collect()
            }),
            solution_ids: cat_u32(|d| &d.solution_ids),
            steps: cat_u32(|d| &d.steps),
        };
        Memory::new(data, first.meta.clone())
    }

    /// The memory of exemplars `indices` (in that order, repeats allowed), same metadata.
    ///
    /// Errors: an index `>= N` ([`Error::InvalidArgument`]).
    pub fn select(&self, indices: &[usize]) -> Result<Self> {
        let len = self.len();
        if let Some(bad) = indices.iter().find(|&&i| i >= len) {
            return Err(Error::InvalidArgument(format!(
                "index {bad} out of range for {len} exemplars"
            )));
        }
        let (n, m) = (self.state_dim(), self.control_dim());
        let rows = |v: &[f64], w: usize| -> Vec<f64> {
            indices
                .iter()
                .flat_map(|&i| v[i * w..i * w + w].iter().copied())
                .collect()
        };
        let data = Exemplars {
            state_dim: n,
            control_dim: m,
            states: {
                let mut states = vec![0.0; indices.len() * n];
                for (row, &i) in states.chunks_exact_mut(n).zip(indices) {
                    self.tree.point_into(i, row);
                }
                states
            },
            controls: rows(&self.data.controls, m),
            gains: rows(&self.data.gains, m * n),
            ti_gains: self.data.ti_gains.as_deref().map(|t| rows(t, m * n)),
            ti_controls: self.data.ti_controls.as_deref().map(|t| rows(t, m)),
            values: self.data.values.as_ref().map(|v| v.rows(indices, n)),
            ti_quu: self.data.ti_quu.as_deref().map(|q| rows(q, m * m)),
            solution_ids: indices.iter().map(|&i| self.data.solution_ids[i]).collect(),
            steps: indices.iter().map(|&i| self.data.steps[i]).collect(),
        };
        Memory::new(data, self.meta.clone())
    }

    /// The number of exemplars `N`.
    pub fn len(&self) -> usize {
        self.tree.len()
    }

    /// True when the memory holds no exemplars.
    pub fn is_empty(&self) -> bool {
        self.tree.is_empty()
    }

    /// `n`, the state dimension.
    pub fn state_dim(&self) -> usize {
        self.data.state_dim
    }

    /// `m`, the control dimension.
    pub fn control_dim(&self) -> usize {
        self.data.control_dim
    }

    /// The exemplar arrays but the states, which the tree keeps: here `states` is empty
    /// (see [`Memory::state`], [`Memory::states`]).
    pub fn exemplars(&self) -> &Exemplars {
        &self.data
    }

    /// The state `x_i` of exemplar `i` into `out` (`n` values), exactly as it was given.
    ///
    /// Errors: `i >= N` or `out.len() != n` ([`Error::InvalidArgument`]).
    pub fn state(&self, i: usize, out: &mut [f64]) -> Result<()> {
        self.tree.point(i, out)
    }

    /// Every state, `N x n` row-major in exemplar order: a copy, exactly as given.
    pub fn states(&self) -> Vec<f64> {
        self.tree.points()
    }

    /// `f(x_i)` for the state `x_i` of exemplar `i < N`, read into a stack buffer where `n <=
    /// 16` (the heap beyond): what the controllers use at every step.
    #[inline(always)]
    pub(crate) fn with_state<R>(&self, i: usize, f: impl FnOnce(&[f64]) -> R) -> R {
        let n = self.state_dim();
        let mut stack = [0.0; 16];
        let mut heap = Vec::new();
        let x = if n <= stack.len() {
            &mut stack[..n]
        } else {
            heap.resize(n, 0.0);
            &mut heap[..]
        };
        self.tree.point_into(i, x);
        f(x)
    }

    /// The metadata.
    pub fn metadata(&self) -> &Metadata {
        &self.meta
    }

    /// The k-d tree over the weighted states.
    pub fn tree(&self) -> &KdTree {
        &self.tree
    }

    /// Takes the memory apart into its arrays and metadata.
    pub fn into_parts(self) -> (Exemplars, Metadata) {
        let states = self.states();
        (
            Exemplars {
                states,
                ..self.data
            },
            self.meta,
        )
    }
}

/// `data` with its large arrays on huge pages (the controllers read them at random).
fn on_huge_pages(data: Exemplars) -> Exemplars {
    Exemplars {
        controls: pages::huge_copy(data.controls),
        gains: pages::huge_copy(data.gains),
        ti_gains: data.ti_gains.map(pages::huge_copy),
        ti_controls: data.ti_controls.map(pages::huge_copy),
        ti_quu: data.ti_quu.map(pages::huge_copy),
        ..data
    }
}

/// The weights the tree of a memory with `meta` takes: none for the plain Euclidean metric.
fn tree_weights(meta: &Metadata) -> Option<&[f64]> {
    (!meta.weights.iter().all(|&w| w == 1.0)).then_some(&meta.weights[..])
}

/// Checks that `p` can be concatenated after `first`.
fn check_compatible(first: &Memory, p: &Memory, with_ti: bool) -> Result<()> {
    if (p.state_dim(), p.control_dim()) != (first.state_dim(), first.control_dim()) {
        return Err(Error::Shape(format!(
            "cannot concatenate memories of dimensions (n, m) = ({}, {}) and ({}, {})",
            first.state_dim(),
            first.control_dim(),
            p.state_dim(),
            p.control_dim()
        )));
    }
    let (a, b) = (&first.meta, &p.meta);
    if a.lower != b.lower || a.upper != b.upper || a.weights != b.weights || a.goal != b.goal {
        return Err(Error::InvalidArgument(
            "memories with different bounds, weights or goal cannot be concatenated".into(),
        ));
    }
    if p.data.ti_gains.is_some() != with_ti
        || p.data.ti_controls.is_some() != first.data.ti_controls.is_some()
        || p.data.values.is_some() != first.data.values.is_some()
        || p.data.ti_quu.is_some() != first.data.ti_quu.is_some()
    {
        return Err(Error::InvalidArgument(
            "either every memory or none must hold time-independent gains (TI controls, value terms, Q_uu)"
                .into(),
        ));
    }
    Ok(())
}

/// Checks that each of the `N` blocks `m x m` of `hessians` is symmetric (to `1e-10` of its
/// largest entry) and positive definite (its Cholesky factor exists), so that the box-QP of
/// the exact law is strictly convex ([`Error::InvalidArgument`] naming `what` and the exemplar).
fn check_spd(what: &str, hessians: &[f64], m: usize) -> Result<()> {
    let mut factor = vec![0.0; m * m];
    for (i, h) in hessians.chunks_exact(m * m).enumerate() {
        let scale = h.iter().fold(1.0, |a: f64, b| a.max(b.abs()));
        let symmetric =
            (0..m).all(|r| (0..r).all(|c| (h[r * m + c] - h[c * m + r]).abs() <= 1e-10 * scale));
        factor.copy_from_slice(h);
        if !symmetric || !cholesky_in_place(&mut factor, m) {
            return Err(Error::InvalidArgument(format!(
                "{what} of exemplar {i} is not symmetric positive definite"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(ids: u32) -> Memory {
        let data = Exemplars {
            state_dim: 2,
            control_dim: 1,
            states: vec![0.0, 0.0, 1.0, 1.0],
            controls: vec![0.5, -0.5],
            gains: vec![1.0, 2.0, 3.0, 4.0],
            ti_gains: None,
            ti_controls: None,
            values: None,
            ti_quu: None,
            solution_ids: vec![ids; 2],
            steps: vec![0, 1],
        };
        Memory::new(data, Metadata::unbounded(2, 1).unwrap()).unwrap()
    }

    #[test]
    fn concat_and_select_keep_rows_in_order() {
        let (a, b) = (small(0), small(1));
        let ab = Memory::concat(&[&a, &b]).unwrap();
        assert_eq!(ab.len(), 4);
        assert_eq!(ab.exemplars().solution_ids, vec![0, 0, 1, 1]);
        let s = ab.select(&[3, 0]).unwrap();
        assert_eq!(s.states(), vec![1.0, 1.0, 0.0, 0.0]);
        assert_eq!(s.exemplars().gains, vec![3.0, 4.0, 1.0, 2.0]);
        assert!(matches!(ab.select(&[4]), Err(Error::InvalidArgument(_))));
        assert!(matches!(
            Memory::concat(&[]),
            Err(Error::InvalidArgument(_))
        ));
    }

    #[test]
    fn bad_arrays_are_typed() {
        let (mut data, meta) = small(0).into_parts();
        data.controls.push(1.0);
        assert!(matches!(
            Memory::new(data.clone(), meta.clone()),
            Err(Error::Shape(_))
        ));
        data.controls.pop();
        data.states[1] = f64::NAN;
        assert!(matches!(
            Memory::new(data.clone(), meta.clone()),
            Err(Error::NonFinite(_))
        ));
        data.states[1] = 0.0;
        let mut bad = meta.clone();
        bad.lower = vec![1.0];
        bad.upper = vec![0.0];
        assert!(matches!(
            Memory::new(data, bad),
            Err(Error::InvalidArgument(_))
        ));
    }
}
