//! Construction: median splits on the widest dimension, leaves ordered by index, and the
//! cache-line layout of the nodes and the leaf blocks.

use super::{Error, KdTree, LEAF_SIZE, Line, Node, Result, boundary, ensure_finite, scale_row};
use crate::pages;

impl KdTree {
    /// Builds the tree over `points` (`len x dim`, row-major) with optional weights `w`
    /// (`dim` values, each finite and `>= 0`; the metric of the module docs).
    ///
    /// Errors: `dim == 0` or a length mismatch ([`Error::Shape`]), non-finite points or
    /// weights ([`Error::NonFinite`]), a negative weight ([`Error::InvalidArgument`]), more
    /// than `u32::MAX` points ([`Error::InvalidArgument`]), and points whose distances could
    /// overflow ([`Error::InvalidArgument`], see [`check_extent`]).
    pub fn new(points: &[f64], dim: usize, weights: Option<&[f64]>) -> Result<Self> {
        if dim == 0 || !points.len().is_multiple_of(dim) {
            return Err(Error::Shape(format!(
                "{} point values do not form rows of dimension {dim}",
                points.len()
            )));
        }
        let len = points.len() / dim;
        if len > u32::MAX as usize {
            return Err(Error::InvalidArgument(format!(
                "{len} points exceed u32::MAX"
            )));
        }
        ensure_finite("points", points)?;
        let scale = weights.map(|w| scales(w, dim)).transpose()?;
        let mut scaled = points.to_vec();
        if let Some(s) = &scale {
            scaled
                .chunks_exact_mut(dim)
                .for_each(|row| scale_row(row, s));
        }
        check_extent(&scaled, dim)?;
        Ok(Self::from_scaled(scaled, dim, scale))
    }

    /// Builds the tree over already scaled, validated rows.
    fn from_scaled(mut points: Vec<f64>, dim: usize, scale: Option<Vec<f64>>) -> Self {
        let len = points.len() / dim;
        let depth = tree_depth(len);
        let internal = (1usize << depth) - 1;
        let mut index: Vec<u32> = (0..len as u32).collect();
        let mut flat = vec![Node::default(); internal];
        let mut builder = Builder {
            dim,
            points: &mut points,
            index: &mut index,
            nodes: &mut flat,
            keys: Vec::new(),
            rows: Vec::new(),
            ids: Vec::new(),
        };
        builder.build(0, 0, len);
        sort_leaves(&mut points, &mut index, dim, depth);
        let mut position = vec![0u32; len];
        for (pos, &i) in index.iter().enumerate() {
            position[i as usize] = pos as u32;
        }
        let mut blocks = pages::huge_vec((internal + 1) * LEAF_SIZE * dim, f64::INFINITY);
        for (leaf, block) in blocks.chunks_exact_mut(LEAF_SIZE * dim).enumerate() {
            let lo = boundary(len, leaf, depth);
            for (r, pos) in (lo..boundary(len, leaf + 1, depth)).enumerate() {
                for (j, &v) in points[pos * dim..pos * dim + dim].iter().enumerate() {
                    block[j * LEAF_SIZE + r] = v;
                }
            }
        }
        let points = blocks;
        let mut nodes = vec![Line::default(); (internal + 1).div_ceil(4)];
        for (i, node) in flat.into_iter().enumerate() {
            nodes[(i + 1) / 4].0[(i + 1) % 4] = node;
        }
        KdTree {
            dim,
            depth,
            scale,
            internal,
            nodes,
            points,
            index,
            position,
        }
    }
}

/// Checks that every squared distance between the scaled points `p` (`len x dim`) is finite:
/// with `r_j = max_i p_ij - min_i p_ij`, `dim · max_j r_j²` must be finite (it bounds every
/// `d² = Σ_j (p_aj - p_bj)²`), so that no distance of the memory overflows to `inf` and ties
/// at `inf` cannot hand the query to the lowest index ([`Error::InvalidArgument`]).
fn check_extent(p: &[f64], dim: usize) -> Result<()> {
    let mut lo = vec![f64::INFINITY; dim];
    let mut hi = vec![f64::NEG_INFINITY; dim];
    for row in p.chunks_exact(dim) {
        for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(row) {
            (*l, *h) = (l.min(v), h.max(v));
        }
    }
    let widest = lo.iter().zip(&hi).map(|(l, h)| h - l).fold(0.0, f64::max);
    if p.iter().all(|v| v.is_finite()) && (widest * widest * dim as f64).is_finite() {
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

/// Orders the rows of every leaf by original index, so that the first of a leaf's rows at
/// a distance is also the one of lowest index.
fn sort_leaves(points: &mut [f64], index: &mut [u32], dim: usize, depth: u32) {
    let len = index.len();
    let mut rows: Vec<(u32, usize)> = Vec::with_capacity(LEAF_SIZE);
    let mut copy: Vec<f64> = Vec::with_capacity(LEAF_SIZE * dim);
    for leaf in 0..1usize << depth {
        let (lo, hi) = (boundary(len, leaf, depth), boundary(len, leaf + 1, depth));
        rows.clear();
        rows.extend((lo..hi).map(|pos| (index[pos], pos)));
        rows.sort_unstable();
        copy.clear();
        for &(_, pos) in &rows {
            copy.extend_from_slice(&points[pos * dim..pos * dim + dim]);
        }
        points[lo * dim..hi * dim].copy_from_slice(&copy);
        for (pos, &(i, _)) in (lo..hi).zip(&rows) {
            index[pos] = i;
        }
    }
}

/// The smallest depth whose leaves hold at most [`LEAF_SIZE`] of `len` points.
fn tree_depth(len: usize) -> u32 {
    let mut depth = 0;
    while len.div_ceil(1 << depth) > LEAF_SIZE {
        depth += 1;
    }
    depth
}

/// The state of a build: the rows being reordered and the split arrays being filled.
struct Builder<'a> {
    dim: usize,
    points: &'a mut [f64],
    index: &'a mut [u32],
    nodes: &'a mut [Node],
    keys: Vec<(f64, u32)>,
    rows: Vec<f64>,
    ids: Vec<u32>,
}

impl Builder<'_> {
    /// Splits rows `lo..hi` at their median on the widest dimension, then recurses.
    fn build(&mut self, node: usize, lo: usize, hi: usize) {
        if node >= self.nodes.len() {
            return;
        }
        let level = (node + 1).ilog2();
        let mid = boundary(
            self.index.len(),
            2 * (node + 1 - (1 << level)) + 1,
            level + 1,
        );
        let sd = self.widest(lo, hi);
        self.partition(lo, hi, mid, sd);
        self.nodes[node] = Node {
            val: self.points[mid * self.dim + sd],
            dim: sd as u32,
            mid: mid as u32,
        };
        self.build(2 * node + 1, lo, mid);
        self.build(2 * node + 2, mid, hi);
    }

    /// The dimension with the largest `max - min` over rows `lo..hi` (the first on ties).
    fn widest(&self, lo: usize, hi: usize) -> usize {
        let d = self.dim;
        let rows = &self.points[lo * d..hi * d];
        let mut best = (0, f64::NEG_INFINITY);
        for j in 0..d {
            let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in rows.iter().skip(j).step_by(d) {
                min = min.min(*v);
                max = max.max(*v);
            }
            if max - min > best.1 {
                best = (j, max - min);
            }
        }
        best.0
    }

    /// Reorders rows `lo..hi` so that coordinate `sd` of every row before `mid` is `<=` that
    /// of row `mid`, which is `<=` that of every row after it.
    fn partition(&mut self, lo: usize, hi: usize, mid: usize, sd: usize) {
        let d = self.dim;
        self.keys.clear();
        self.keys
            .extend((lo..hi).map(|r| (self.points[r * d + sd], r as u32)));
        self.keys
            .select_nth_unstable_by(mid - lo, |a, b| a.0.total_cmp(&b.0));
        self.rows.clear();
        self.ids.clear();
        for &(_, r) in &self.keys {
            let r = r as usize;
            self.rows.extend_from_slice(&self.points[r * d..r * d + d]);
            self.ids.push(self.index[r]);
        }
        self.points[lo * d..hi * d].copy_from_slice(&self.rows);
        self.index[lo..hi].copy_from_slice(&self.ids);
    }
}
