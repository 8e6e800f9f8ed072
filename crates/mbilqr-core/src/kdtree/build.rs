//! Construction: median splits on the widest (scaled) dimension, leaves ordered by index,
//! and the cache-line layout of the nodes and the leaf blocks.
//!
//! The build works in place in the rows it is given, which end up as the leaf blocks: each
//! node's rows are split in place by a selection that swaps whole rows (on the unscaled
//! coordinate, whose order is that of the scaled one, `s_j >= 0`), the two children of a node
//! of at least [`PAR_ROWS`] rows are built in parallel (`rayon::join`, on disjoint rows, so
//! that the tree does not depend on the number of threads), and each leaf's rows are finally
//! turned into its block where they lie. Besides the tree itself, the build allocates nothing
//! that grows with the number of points.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};

use rayon::prelude::*;

use super::{Error, KdTree, LEAF_SIZE, Line, Node, Result, boundary, ensure_finite};
use crate::dense::{Dim, Dynamic, Fixed};
use crate::pages;

/// The fewest rows of a node whose two children are built in parallel.
const PAR_ROWS: usize = 1 << 15;

/// The most keys sampled to choose the pivots of one selection step.
const SAMPLE: usize = 512;

/// The fewest sampled keys for which a selection step takes two pivots around the target.
const SPREAD_MIN: usize = 16;

impl KdTree {
    /// Builds the tree over `points` (`len x dim`, row-major) with optional weights `w`
    /// (`dim` values, each finite and `>= 0`; the metric of the module docs), from a copy of
    /// the points (see [`KdTree::from_rows`], which builds in place).
    ///
    /// Errors: as [`KdTree::from_rows`].
    pub fn new(points: &[f64], dim: usize, weights: Option<&[f64]>) -> Result<Self> {
        Self::from_rows(pages::huge_copy_of(points), dim, weights)
    }

    /// Builds the tree over `points` (`len x dim`, row-major), which it keeps, reordered into
    /// its leaf blocks: no copy of the points is made ([`KdTree::points`] gives them back).
    ///
    /// Errors: `dim == 0` or a length mismatch ([`Error::Shape`]), non-finite points or
    /// weights ([`Error::NonFinite`]), a negative weight ([`Error::InvalidArgument`]), more
    /// than `u32::MAX` points or a `dim` whose leaf blocks cannot be allocated
    /// ([`Error::InvalidArgument`]), and points whose distances could overflow
    /// ([`Error::InvalidArgument`], see [`check_extent`]).
    pub fn from_rows(points: Vec<f64>, dim: usize, weights: Option<&[f64]>) -> Result<Self> {
        let (len, scale, factors) = check_points(&points, dim, weights)?;
        if len > 0 {
            check_extent(&points, &factors)?;
        }
        let depth = tree_depth(len);
        Ok(by_dim!(dim,
            const D => Self::from_checked(Fixed::<D>, points, depth, scale, factors),
            _ => Self::from_checked(Dynamic(dim), points, depth, scale, factors),
        ))
    }

    /// Builds the tree of depth `depth` over the validated rows `buf` (`len x dim`) with the
    /// factors `s_j`.
    fn from_checked<D: Dim + Send + Sync>(
        dim: D,
        mut buf: Vec<f64>,
        depth: u32,
        scale: Option<Vec<f64>>,
        factors: Vec<f64>,
    ) -> Self {
        let len = buf.len() / dim.get();
        let internal = (1usize << depth) - 1;
        let mut index: Vec<u32> = (0..len as u32).collect();
        let splits: Vec<Split> = (0..internal).map(|_| Split::default()).collect();
        let builder = Builder {
            dim,
            len,
            splits: &splits,
            factors: &factors,
        };
        builder.build(0, &mut buf, &mut index, 0);
        into_blocks(dim, &mut buf, &mut index, depth);
        let (values, dims) = splits
            .into_iter()
            .map(|s| (f64::from_bits(s.val.into_inner()), s.dim.into_inner()))
            .unzip();
        Self::assemble(
            dim.get(),
            depth,
            (scale, factors),
            buf,
            index,
            (values, dims),
        )
    }

    /// The tree of depth `depth` over the checked leaf blocks `points` (`len x dim`) with the
    /// original indices `index`, the split values and dimensions `splits` of its internal
    /// nodes, and the scales and factors `s_j`: the zero tail, the positions and the nodes'
    /// cache lines.
    pub(super) fn assemble(
        dim: usize,
        depth: u32,
        (scale, factors): (Option<Vec<f64>>, Vec<f64>),
        mut points: Vec<f64>,
        index: Vec<u32>,
        (values, dims): (Vec<f64>, Vec<u32>),
    ) -> Self {
        let (len, internal) = (index.len(), (1usize << depth) - 1);
        // The zero tail: the 1-NN pass reads LEAF_SIZE lanes of each coordinate of a leaf,
        // up to LEAF_SIZE - c values past the c rows of the last leaf.
        // `reserve_exact` first: a plain `resize` would double the capacity, and a large
        // buffer can then be copied whole.
        points.reserve_exact(LEAF_SIZE);
        points.resize(points.len() + LEAF_SIZE, 0.0);
        let mut position = vec![0u32; len];
        for (pos, &i) in index.iter().enumerate() {
            position[i as usize] = pos as u32;
        }
        let mut nodes = vec![Line::default(); (internal + 1).div_ceil(4)];
        for (i, (&val, &dim)) in values.iter().zip(&dims).enumerate() {
            nodes[(i + 1) / 4].0[(i + 1) % 4] = Node {
                val,
                dim,
                mid: split_row(len, i) as u32,
            };
        }
        KdTree {
            dim,
            depth,
            scale,
            factors,
            leaves_per_row: (1u64 << depth) as f64 / len.max(1) as f64,
            internal,
            nodes,
            points,
            index,
            position,
        }
    }
}

/// The checks of the points `p` (`len x dim`, row-major, in any order) and the weights `w`
/// shared by a build and a tree read back ([`KdTree::from_rows`] lists the errors): `len`,
/// the scales `s_j` (`None` without weights) and the factors (`s_j`, ones without weights,
/// none without points).
pub(super) fn check_points(
    p: &[f64],
    dim: usize,
    w: Option<&[f64]>,
) -> Result<(usize, Option<Vec<f64>>, Vec<f64>)> {
    if dim == 0 || !p.len().is_multiple_of(dim) {
        return Err(Error::Shape(format!(
            "{} point values do not form rows of dimension {dim}",
            p.len()
        )));
    }
    let len = p.len() / dim;
    if len > u32::MAX as usize {
        return Err(Error::InvalidArgument(format!(
            "{len} points exceed u32::MAX"
        )));
    }
    // A leaf's block must be allocatable; without points, no `dim`-sized buffer is made.
    crate::error::buffer_len("the leaf blocks", &[LEAF_SIZE, dim])?;
    ensure_finite("points", p)?;
    let scale = w.map(|w| scales(w, dim)).transpose()?;
    let factors = match (&scale, p.is_empty()) {
        (Some(s), _) => s.clone(),
        (None, true) => Vec::new(),
        (None, false) => vec![1.0; dim],
    };
    Ok((len, scale, factors))
}

/// Checks that every scaled value `s_j p_ij` and every squared distance between the scaled
/// points is finite: with `r_j` their spread in dimension `j`, `dim · max_j r_j²` must be
/// finite (it bounds every `d² = Σ_j (s_j p_aj - s_j p_bj)²`), so that no distance of the
/// memory overflows to `inf` and ties at `inf` cannot hand the query to the lowest index
/// ([`Error::InvalidArgument`]). One pass over the (finite) points.
fn check_extent(p: &[f64], factors: &[f64]) -> Result<()> {
    let dim = factors.len();
    let (mut min, mut max) = (vec![f64::INFINITY; dim], vec![f64::NEG_INFINITY; dim]);
    for row in p.chunks_exact(dim) {
        for (j, &v) in row.iter().enumerate() {
            min[j] = min[j].min(v);
            max[j] = max[j].max(v);
        }
    }
    check_spread(&min, &max, factors)
}

/// The check of [`check_extent`] from the smallest and largest unscaled value `min_j`,
/// `max_j` of every dimension (`min_j > max_j` for a dimension without points).
pub(super) fn check_spread(min: &[f64], max: &[f64], factors: &[f64]) -> Result<()> {
    let dim = factors.len();
    let mut widest = 0.0f64;
    for j in (0..dim).filter(|&j| max[j] >= min[j]) {
        let (lo, hi) = (factors[j] * min[j], factors[j] * max[j]);
        widest = widest.max(match lo.is_finite() && hi.is_finite() {
            true => hi - lo,
            false => f64::INFINITY,
        });
    }
    if widest.is_finite() && (widest * widest * dim as f64).is_finite() {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "the weighted states span {widest:e} in one dimension: their squared distances \
             (sqrt(w_j) x_j up to {dim} terms) overflow; scale the states or the weights"
        )))
    }
}

/// `s_j = sqrt(w_j)`, after checking the weights.
fn scales(w: &[f64], dim: usize) -> Result<Vec<f64>> {
    crate::error::ensure_len("weights", w, dim)?;
    ensure_finite("weights", w)?;
    if w.iter().any(|&v| v < 0.0) {
        return Err(Error::InvalidArgument("weights must be >= 0".into()));
    }
    Ok(w.iter().map(|v| v.sqrt()).collect())
}

/// The smallest depth whose leaves hold at most [`LEAF_SIZE`] of `len` points.
pub(super) fn tree_depth(len: usize) -> u32 {
    let mut depth = 0;
    while len.div_ceil(1 << depth) > LEAF_SIZE {
        depth += 1;
    }
    depth
}

/// `mid` of internal node `node` of a tree over `len` rows: the boundary between its
/// children, `boundary(len, 2 p + 1, level + 1)` for the node `p` of its level.
fn split_row(len: usize, node: usize) -> usize {
    let level = (node + 1).ilog2();
    boundary(len, 2 * (node + 1 - (1 << level)) + 1, level + 1)
}

/// The dimension with the largest spread `s_j max_i p_ij - s_j min_i p_ij` of the scaled
/// rows `rows` (`len x dim`, unscaled; the first on ties), and that spread (`-inf` without
/// rows); one pass per 8 dimensions. As `s_j >= 0`, it is the spread of the scaled values.
fn widest<D: Dim>(dim: D, rows: &[f64], factors: &[f64]) -> (usize, f64) {
    let d = dim.get();
    let mut best = (0, f64::NEG_INFINITY);
    for j0 in (0..d).step_by(8) {
        let w = (d - j0).min(8);
        let (mut min, mut max) = ([f64::INFINITY; 8], [f64::NEG_INFINITY; 8]);
        for row in rows.chunks_exact(d) {
            for (t, &v) in row[j0..j0 + w].iter().enumerate() {
                min[t] = if v < min[t] { v } else { min[t] };
                max[t] = if v > max[t] { v } else { max[t] };
            }
        }
        for t in 0..w {
            let s = factors[j0 + t];
            if max[t] >= min[t] && s * max[t] - s * min[t] > best.1 {
                best = (j0 + t, s * max[t] - s * min[t]);
            }
        }
    }
    best
}

/// The split of one internal node as it is found (written by the thread that builds it):
/// the bits of its value and its dimension.
#[derive(Default)]
struct Split {
    val: AtomicU64,
    dim: AtomicU32,
}

/// The state shared by the threads of a build: the dimension, the number of rows and the
/// splits being filled.
struct Builder<'a, D> {
    dim: D,
    len: usize,
    splits: &'a [Split],
    factors: &'a [f64],
}

impl<D: Dim + Send + Sync> Builder<'_, D> {
    /// Splits `rows` (the tree rows `lo..`, with their original indices `index`) of node
    /// `node` at their median on the widest scaled dimension (split value `s_j p_mid,j`), then builds its children, in parallel
    /// for at least [`PAR_ROWS`] rows.
    fn build(&self, node: usize, rows: &mut [f64], index: &mut [u32], lo: usize) {
        if node >= self.splits.len() {
            return;
        }
        let (d, n) = (self.dim.get(), index.len());
        let mid = split_row(self.len, node);
        let sd = widest(self.dim, rows, self.factors).0;
        let mut part = Rows {
            dim: self.dim,
            v: rows,
            ix: index,
        };
        part.select(mid - lo, sd);
        let val = self.factors[sd] * part.key(mid - lo, sd);
        self.splits[node].val.store(val.to_bits(), Relaxed);
        self.splits[node].dim.store(sd as u32, Relaxed);
        let (left, right) = part.v.split_at_mut((mid - lo) * d);
        let (left_ix, right_ix) = part.ix.split_at_mut(mid - lo);
        let (l, r) = (2 * node + 1, 2 * node + 2);
        if n >= PAR_ROWS {
            rayon::join(
                || self.build(l, left, left_ix, lo),
                || self.build(r, right, right_ix, mid),
            );
        } else {
            self.build(l, left, left_ix, lo);
            self.build(r, right, right_ix, mid);
        }
    }
}

/// Rows being reordered: their values (`len x dim`, row-major) and original indices, which
/// move together.
struct Rows<'a, D> {
    dim: D,
    v: &'a mut [f64],
    ix: &'a mut [u32],
}

impl<D: Dim> Rows<'_, D> {
    /// Coordinate `sd` of row `r`.
    #[inline(always)]
    fn key(&self, r: usize, sd: usize) -> f64 {
        self.v[r * self.dim.get() + sd]
    }

    /// Swaps rows `a <= b`.
    #[inline(always)]
    fn swap(&mut self, a: usize, b: usize) {
        let d = self.dim.get();
        if a < b {
            let (head, tail) = self.v.split_at_mut(b * d);
            head[a * d..a * d + d].swap_with_slice(&mut tail[..d]);
            self.ix.swap(a, b);
        }
    }

    /// Reorders the rows so that coordinate `sd` of every row before `k` is `<=` that of row
    /// `k`, which is `<=` that of every row after it (`k < len`).
    ///
    /// Each step partitions the rows still in question into `< a`, `a..=b` and `> b` and
    /// keeps the part that holds rank `k`: `a` and `b` are sampled keys around rank `k`
    /// (Floyd-Rivest), or `a = b` once a step kept more than 3/4 of its rows, which removes
    /// at least the pivot's rows; it ends when the kept part is one row or all equal. After
    /// `2 log2(len) + 4` such poor steps it heap-sorts what is left, so that it takes
    /// `O(len log len)` at worst and no memory beyond the sample.
    fn select(&mut self, k: usize, sd: usize) {
        let (mut lo, mut hi) = (0, self.ix.len());
        let (mut spread, mut poor) = (true, 2 * hi.max(1).ilog2() + 4);
        while hi - lo > 1 {
            let (a, b) = self.pivots(lo, hi, k, sd, spread);
            let (lt, gt) = self.partition((lo, hi), k, sd, (a, b));
            let before = hi - lo;
            if k < lt {
                hi = lt;
            } else if k >= gt {
                lo = gt;
            } else if a == b {
                return;
            } else {
                (lo, hi) = (lt, gt);
            }
            spread = 4 * (hi - lo) <= 3 * before;
            if !spread {
                poor -= 1;
                if poor == 0 {
                    return self.heap_sort(lo, hi, sd);
                }
            }
        }
    }

    /// Two keys `a <= b` of rows `lo..hi` around the one of rank `k`: from a sorted sample
    /// of up to [`SAMPLE`] evenly spaced rows, the keys `δ = sqrt(s)` sampled ranks either
    /// side of `k`'s (about two standard deviations), or `a = b` at `k`'s rank without
    /// `spread` or with fewer than [`SPREAD_MIN`] samples.
    fn pivots(&self, lo: usize, hi: usize, k: usize, sd: usize, spread: bool) -> (f64, f64) {
        let n = (hi - lo) as u64;
        let s = (n.isqrt() as usize).clamp(1, SAMPLE);
        let mut sample = [0.0; SAMPLE];
        for (t, x) in sample[..s].iter_mut().enumerate() {
            *x = self.key(lo + ((2 * t as u64 + 1) * n / (2 * s as u64)) as usize, sd);
        }
        sample[..s].sort_unstable_by(f64::total_cmp);
        let q = ((k - lo) as u64 * s as u64 / n) as usize;
        let delta = if spread && s >= SPREAD_MIN {
            s.isqrt()
        } else {
            0
        };
        (
            sample[q.saturating_sub(delta)],
            sample[(q + delta).min(s - 1)],
        )
    }

    /// Partitions rows `lo..hi` by coordinate `sd` into `lo..lt` (`< a`), `lt..gt`
    /// (`a..=b`) and `gt..hi` (`> b`), and returns `(lt, gt)`; when `k < lt`, the rows from
    /// `lt` are left as they are and `gt = lt`.
    fn partition(
        &mut self,
        (lo, hi): (usize, usize),
        k: usize,
        sd: usize,
        (a, b): (f64, f64),
    ) -> (usize, usize) {
        let lt = self.split(lo, hi, |x| x < a, sd);
        match k < lt {
            true => (lt, lt),
            false => (lt, self.split(lt, hi, |x| x <= b, sd)),
        }
    }

    /// Moves the rows `lo..hi` whose coordinate `sd` satisfies `left` before the others
    /// (Hoare: the two ends scan inwards and swap the pairs out of place), and returns the
    /// first of the others.
    #[inline(always)]
    fn split(&mut self, lo: usize, hi: usize, left: impl Fn(f64) -> bool, sd: usize) -> usize {
        let (mut i, mut j) = (lo, hi);
        loop {
            while i < j && left(self.key(i, sd)) {
                i += 1;
            }
            while i < j && !left(self.key(j - 1, sd)) {
                j -= 1;
            }
            if i == j {
                return i;
            }
            self.swap(i, j - 1);
            (i, j) = (i + 1, j - 1);
        }
    }

    /// Sorts rows `lo..hi` by coordinate `sd` (heap sort: in place, `O(n log n)`).
    fn heap_sort(&mut self, lo: usize, hi: usize, sd: usize) {
        let n = hi - lo;
        for root in (0..n / 2).rev() {
            self.sift_down(lo, root, n, sd);
        }
        for end in (1..n).rev() {
            self.swap(lo, lo + end);
            self.sift_down(lo, 0, end, sd);
        }
    }

    /// Restores the max-heap of the first `n` rows from `lo` below heap node `root`.
    fn sift_down(&mut self, lo: usize, mut root: usize, n: usize, sd: usize) {
        loop {
            let mut child = 2 * root + 1;
            if child >= n {
                return;
            }
            if child + 1 < n && self.key(lo + child + 1, sd) > self.key(lo + child, sd) {
                child += 1;
            }
            if self.key(lo + child, sd) <= self.key(lo + root, sd) {
                return;
            }
            self.swap(lo + root, lo + child);
            root = child;
        }
    }
}

/// Turns the leaf-ordered rows `buf` (`len x dim`, `len = index.len()`) into the leaf
/// blocks of the module docs where they lie, each leaf's rows ordered by original index (and
/// `index` with them): leaf `j`'s rows `lo..hi` become, in `buf[lo dim..hi dim]`, the values
/// of coordinate 0 of its rows, then those of coordinate 1, ...; in parallel by subtree.
fn into_blocks<D: Dim + Send + Sync>(dim: D, buf: &mut [f64], index: &mut [u32], depth: u32) {
    let len = index.len();
    let leaves = 1usize << depth;
    // At most 64 parallel tasks, each a run of whole leaves.
    let tasks = leaves.min(64);
    let mut bounds: Vec<usize> = (0..=tasks)
        .map(|t| boundary(len, t * leaves / tasks, depth))
        .collect();
    bounds.dedup();
    let mut parts = Vec::with_capacity(tasks);
    let (mut rest_v, mut rest_i) = (buf, index);
    for w in bounds.windows(2) {
        let (v, tail_v) = rest_v.split_at_mut((w[1] - w[0]) * dim.get());
        let (i, tail_i) = rest_i.split_at_mut(w[1] - w[0]);
        parts.push((w[0], v, i));
        (rest_v, rest_i) = (tail_v, tail_i);
    }
    parts.into_par_iter().for_each(|(first, v, ix)| {
        let mut leaf = ((((first as u64 + 1) << depth) - 1) / len as u64) as usize;
        let (mut at, end) = (first, first + ix.len());
        let (mut rows, mut block) = ([(0u32, 0usize); LEAF_SIZE], [0.0; LEAF_SIZE * 64]);
        while at < end {
            let hi = boundary(len, leaf + 1, depth);
            let (c, d) = (hi - at, dim.get());
            let base = at - first;
            let rows = &mut rows[..c];
            for (r, slot) in rows.iter_mut().enumerate() {
                *slot = (ix[base + r], base + r);
            }
            rows.sort_unstable();
            transpose_leaf(d, c, rows, v, &mut block);
            for (r, &(i, _)) in rows.iter().enumerate() {
                ix[base + r] = i;
            }
            (at, leaf) = (hi, leaf + 1);
        }
    });
}

/// Writes the rows `rows` (`(index, row)` in index order, `c` of them, rows of `d` values in
/// `v`) as one block by coordinate over their own span of `v`, through `scratch` (a stack
/// buffer for `c d <= 1024` values, the heap beyond).
fn transpose_leaf(d: usize, c: usize, rows: &[(u32, usize)], v: &mut [f64], scratch: &mut [f64]) {
    let mut heap = Vec::new();
    let block: &mut [f64] = if c * d <= scratch.len() {
        &mut scratch[..c * d]
    } else {
        heap.resize(c * d, 0.0);
        &mut heap
    };
    for (r, &(_, row)) in rows.iter().enumerate() {
        for j in 0..d {
            block[j * c + r] = v[row * d + j];
        }
    }
    let start = rows.iter().map(|&(_, row)| row).min().unwrap_or(0);
    v[start * d..start * d + c * d].copy_from_slice(block);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks `select(k)` on the rows `keys` (dimension 2: the key and its row): the order
    /// around `k`, and that every row and its index survive.
    fn check_select(keys: &[f64], k: usize, heap: bool) {
        let mut v: Vec<f64> = keys
            .iter()
            .enumerate()
            .flat_map(|(i, &x)| [x, i as f64])
            .collect();
        let mut ix: Vec<u32> = (0..keys.len() as u32).collect();
        let mut rows = Rows {
            dim: Dynamic(2),
            v: &mut v,
            ix: &mut ix,
        };
        match heap {
            true => rows.heap_sort(0, keys.len(), 0),
            false => rows.select(k, 0),
        }
        let kth = rows.key(k, 0);
        assert!((0..k).all(|r| rows.key(r, 0) <= kth));
        assert!((k..keys.len()).all(|r| rows.key(r, 0) >= kth));
        if heap {
            assert!((1..keys.len()).all(|r| rows.key(r - 1, 0) <= rows.key(r, 0)));
        }
        let mut seen = vec![false; keys.len()];
        for r in 0..keys.len() {
            let i = rows.ix[r] as usize;
            assert!(!seen[i] && rows.key(r, 1) == i as f64 && rows.key(r, 0) == keys[i]);
            seen[i] = true;
        }
    }

    #[test]
    fn select_orders_around_any_rank() {
        let patterns: [fn(usize) -> f64; 6] = [
            |i| ((i * 7919) % 1009) as f64,
            |i| i as f64,
            |i| -(i as f64),
            |_| 1.5,
            |i| (i % 2) as f64,
            |i| (i.min(5000 - i.min(5000))) as f64,
        ];
        for len in [1, 2, 3, 17, 255, 256, 1000, 5001] {
            for f in patterns {
                let keys: Vec<f64> = (0..len).map(f).collect();
                for k in [0, len / 3, len / 2, len - 1] {
                    check_select(&keys, k, false);
                }
                check_select(&keys, len / 2, true);
            }
        }
    }

    #[test]
    fn signed_zeros_count_as_equal() {
        let keys: Vec<f64> = (0..600)
            .map(|i| if i % 3 == 0 { -0.0 } else { 0.0 })
            .collect();
        check_select(&keys, 300, false);
    }
}
