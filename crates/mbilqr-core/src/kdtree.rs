//! An exact, static k-d tree over the exemplar states.
//!
//! **Metric.** With per-dimension weights `w_j >= 0` and scales `s_j = sqrt(w_j)`, the squared
//! distance between a query `q` and a point `p` is
//! `d²(q, p) = Σ_j (s_j q_j - s_j p_j)²`, summed in index order `j = 0, 1, ...` in `f64`
//! (points are scaled once at build time, queries once per query). Without weights, `s_j = 1`.
//!
//! **Exactness.** [`KdTree::knn`] returns the `k` points that come first in the order
//! "smaller `d²` first, then smaller index", exactly as a brute-force scan that computes `d²` by
//! the formula above: pruning keeps a relative slack of `1e-12` over the rounding error of the
//! incremental box bound, and a subtree whose bound equals the current worst is still searched,
//! so that a tie with a lower index is never lost.
//!
//! **Layout.** A balanced tree of median splits on the widest dimension, stored implicitly
//! (node `i` has children `2i + 1`, `2i + 2`, every leaf at the same depth), with all leaves
//! holding at most [`LEAF_SIZE`] points. The scaled points are reordered by leaf, and the
//! original index of each tree row is kept beside it. Leaf `j` of the `2^depth` leaves holds
//! the tree rows `floor(j N / 2^depth)..floor((j + 1) N / 2^depth)` (see `boundary`), so the
//! 1-NN hot path computes a leaf's rows without a table. Within a leaf the rows are ordered by
//! original index, so that the first row of a leaf at a given `d²` is also the one of lowest
//! index. Each leaf's points are one block of
//! `LEAF_SIZE x dim` values stored by coordinate (the `LEAF_SIZE` values of coordinate 0, then
//! those of coordinate 1, ...; unused slots hold `+inf`), so that the 1-NN distance pass
//! computes the `d²` of all rows of a leaf with SIMD, each still summed over `j` in index
//! order, bit for bit the formula above. Internal
//! nodes (split value, split dimension and the first row of the right child) are stored four
//! to a cache line in the implicit order shifted by one, so that the four grandchildren of a
//! node share one line; the 1-NN search prefetches that line, and at the last internal level
//! the rows of both leaves, while it works on the node.
//!
//! **Batches.** [`KdTree::knn_batch`] with `k = 1`, and the controllers' batches, take the
//! leaf-ordered path for at least 512 rows and `dim <= 8`. A batch of more than
//! `max(65,536, 16 · 2^depth)` rows is cut into near-equal blocks of at most that many, taken
//! in turn, so that the buffers of a block stay in the caches while each leaf still gets
//! rows enough to share. In each block, first every row's leaf is found,
//! eight rows descending in lockstep. Then the rows are ordered by the subtree of that leaf (a
//! counting sort over at most `2^12` subtrees) and searched in that order, so that consecutive
//! rows read the same leaves and nodes. Each search starts at its known leaf and visits the
//! far children of the leaf's ancestors from the deepest up. That is exactly the order and the
//! pruning of the search from the root, because along the descent every box offset is zero.
//! The results go back to their rows, so a batch returns exactly what one query per row does.
//!
//! **Single use.** [`UsedMask`] marks exemplars as spent; [`KdTree::knn_unused`] then finds
//! the nearest *unused* points with the same exactness, skipping spent rows and whole spent
//! leaves.

use rayon::prelude::*;

use crate::dense::{Dim, Dynamic, Fixed};
use crate::error::{Error, Result, ensure_finite};
use crate::pages;

/// The most points in one leaf.
pub const LEAF_SIZE: usize = 16;

/// The fewest rows for which a batch is searched in leaf order (see the module docs), and
/// the rows of one of its parallel tasks.
const BATCH_MIN: usize = 512;

/// The most rows of a batch that are ordered and searched together, unless the tree has
/// more than `BATCH_BLOCK / BLOCK_ROWS_PER_LEAF` leaves.
const BATCH_BLOCK: usize = 65_536;

/// The rows per leaf that a block may always hold ([`KdTree::block_rows`]).
const BLOCK_ROWS_PER_LEAF: usize = 16;

/// The rows of a batch that descend the tree in lockstep ([`KdTree::descend_rows`]).
const DESCENT_LANES: usize = 8;

/// The depth of the subtrees by which a batch is ordered (at most `2^12` of them).
const ORDER_DEPTH: u32 = 12;

/// Relative slack on the pruning bound (see the module docs).
const PRUNE_SLACK: f64 = 1.0 + 1e-12;

/// One neighbour: its original index and its squared (weighted) distance `d²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor {
    /// The row of the point in the data the tree was built from.
    pub index: u32,
    /// `d²(q, p)` as defined in the module docs.
    pub dist2: f64,
}

impl Neighbor {
    /// The order of the result: smaller `dist2` first, ties by smaller `index`.
    #[inline(always)]
    fn before(&self, other: &Neighbor) -> bool {
        self.dist2 < other.dist2 || (self.dist2 == other.dist2 && self.index < other.index)
    }
}

/// Reusable per-thread buffers of a query (the scaled query, the box offsets, the results).
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    query: Vec<f64>,
    offsets: Vec<f64>,
    found: Vec<Neighbor>,
}

/// The static k-d tree (see the module docs for the metric, the exactness and the layout).
#[derive(Debug, Clone)]
pub struct KdTree {
    dim: usize,
    depth: u32,
    scale: Option<Vec<f64>>,
    internal: usize,
    nodes: Vec<Line>,
    points: Vec<f64>,
    index: Vec<u32>,
    position: Vec<u32>,
}

/// One internal node: the split value and dimension, and `mid`, the first row of its right
/// child (the [`boundary`] between its children).
#[derive(Debug, Clone, Copy, Default)]
struct Node {
    val: f64,
    dim: u32,
    mid: u32,
}

/// Four nodes on one 64-byte cache line. Node `i` sits at slot `i + 1` of the lines (slot
/// 0 is unused), so the four grandchildren `4i + 3 ..= 4i + 6` of node `i` share line
/// `i + 1`, which the 1-NN search prefetches while it works on node `i`.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(64))]
struct Line([Node; 4]);

/// Which rows a search may return.
trait Mask {
    /// True when every row of leaf `leaf` is excluded.
    fn leaf_spent(&self, leaf: usize) -> bool;
    /// True when the row at tree position `pos` is excluded.
    fn spent(&self, pos: usize) -> bool;
}

/// Every row may be returned.
struct NoMask;

impl Mask for NoMask {
    #[inline(always)]
    fn leaf_spent(&self, _leaf: usize) -> bool {
        false
    }
    #[inline(always)]
    fn spent(&self, _pos: usize) -> bool {
        false
    }
}

/// Exemplars spent by a single-use control run (the paper's "each reference point is chosen
/// only a single time during a single control run"), with a count of unspent rows per leaf.
#[derive(Debug, Clone)]
pub struct UsedMask {
    used: Vec<bool>,
    leaf_left: Vec<u32>,
    n_used: usize,
}

impl Mask for UsedMask {
    #[inline(always)]
    fn leaf_spent(&self, leaf: usize) -> bool {
        self.leaf_left[leaf] == 0
    }
    #[inline(always)]
    fn spent(&self, pos: usize) -> bool {
        self.used[pos]
    }
}

impl UsedMask {
    /// An empty mask (nothing spent) for `tree`.
    pub fn new(tree: &KdTree) -> Self {
        let mut mask = UsedMask {
            used: vec![false; tree.len()],
            leaf_left: Vec::new(),
            n_used: 0,
        };
        mask.reset(tree);
        mask
    }

    /// Clears every mark: `used_i = false` for all `i`.
    pub fn reset(&mut self, tree: &KdTree) {
        self.used.fill(false);
        self.n_used = 0;
        self.leaf_left = vec![0; 1 << tree.depth];
        tree.for_each_leaf(0, 0, tree.len(), &mut |leaf, lo, hi| {
            self.leaf_left[leaf] = (hi - lo) as u32;
        });
    }

    /// Marks the exemplar with original index `index` as spent (a no-op if it already is).
    pub fn mark(&mut self, tree: &KdTree, index: u32) {
        let pos = tree.position[index as usize] as usize;
        if !self.used[pos] {
            self.used[pos] = true;
            self.n_used += 1;
            self.leaf_left[tree.leaf_of(pos)] -= 1;
        }
    }

    /// Whether the exemplar with original index `index` is spent.
    pub fn is_used(&self, tree: &KdTree, index: u32) -> bool {
        self.used[tree.position[index as usize] as usize]
    }

    /// The number of spent exemplars.
    pub fn n_used(&self) -> usize {
        self.n_used
    }
}

/// The best `k` candidates so far, sorted by [`Neighbor::before`].
trait Collector {
    /// The `d²` a candidate must not exceed to enter (infinite while fewer than `k` are held).
    fn worst(&self) -> f64;
    /// Offers a candidate with `dist2 <= worst()`.
    fn offer(&mut self, n: Neighbor);
}

/// The `k = 1` collector.
struct One(Neighbor);

impl Collector for One {
    #[inline(always)]
    fn worst(&self) -> f64 {
        self.0.dist2
    }
    #[inline(always)]
    fn offer(&mut self, n: Neighbor) {
        if n.before(&self.0) {
            self.0 = n;
        }
    }
}

/// The `k > 1` collector: a sorted list of at most `k` candidates.
struct Many<'a> {
    k: usize,
    items: &'a mut Vec<Neighbor>,
}

impl Collector for Many<'_> {
    #[inline(always)]
    fn worst(&self) -> f64 {
        if self.items.len() < self.k {
            f64::INFINITY
        } else {
            self.items[self.k - 1].dist2
        }
    }
    fn offer(&mut self, n: Neighbor) {
        if self.items.len() == self.k {
            if !n.before(&self.items[self.k - 1]) {
                return;
            }
            self.items.pop();
        }
        let at = self.items.partition_point(|e| e.before(&n));
        self.items.insert(at, n);
    }
}

/// One running search: the tree, the (scaled) query, the box offsets and the collector.
struct Search<'a, D: Dim, M: Mask, C: Collector> {
    tree: &'a KdTree,
    dim: D,
    mask: &'a M,
    query: &'a [f64],
    offsets: &'a mut [f64],
    best: C,
}

impl<D: Dim, M: Mask, C: Collector> Search<'_, D, M, C> {
    /// Visits `node` (covering tree rows `lo..hi`) whose box is at squared distance `rd`.
    fn node(&mut self, node: usize, lo: usize, hi: usize, rd: f64) {
        let tree = self.tree;
        if node >= tree.internal {
            return self.leaf(node - tree.internal, lo, hi);
        }
        let split = tree.split(node);
        let (sd, mid) = (split.dim as usize, split.mid as usize);
        let diff = self.query[sd] - split.val;
        let (left, right) = (2 * node + 1, 2 * node + 2);
        let (near, far) = if diff < 0.0 {
            ((left, lo, mid), (right, mid, hi))
        } else {
            ((right, mid, hi), (left, lo, mid))
        };
        self.node(near.0, near.1, near.2, rd);
        let old = self.offsets[sd];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= self.best.worst() * PRUNE_SLACK {
            self.offsets[sd] = diff;
            self.node(far.0, far.1, far.2, far_rd);
            self.offsets[sd] = old;
        }
    }

    /// Scans the rows `lo..hi` of leaf `leaf`.
    fn leaf(&mut self, leaf: usize, lo: usize, hi: usize) {
        if self.mask.leaf_spent(leaf) {
            return;
        }
        let d = self.dim.get();
        let q = &self.query[..d];
        let block = self.tree.block(leaf);
        for pos in lo..hi {
            if self.mask.spent(pos) {
                continue;
            }
            let r = pos - lo;
            let mut dist2 = 0.0;
            for (j, x) in q.iter().enumerate() {
                let t = x - block[j * LEAF_SIZE + r];
                dist2 += t * t;
            }
            if dist2 <= self.best.worst() {
                let index = self.tree.index[pos];
                self.best.offer(Neighbor { index, dist2 });
            }
        }
    }
}

/// The exact 1-NN search without a mask for a dimension `D` fixed at compile time: the hot
/// path of the controllers. It visits the nodes in the order of [`Search`], with the same
/// pruning, but computes each leaf's rows by [`boundary`], prefetches the grandchildren of
/// every node it visits (and the rows of the two leaves below a node of the last internal
/// level) and keeps the query and the box offsets in registers-sized arrays.
struct Nearest<'a, const D: usize> {
    tree: &'a KdTree,
    query: [f64; D],
    offsets: [f64; D],
    best: Neighbor,
}

impl<const D: usize> Nearest<'_, D> {
    /// Visits `node` whose box is at squared distance `rd`.
    fn node(&mut self, node: usize, rd: f64) {
        let tree = self.tree;
        if node >= tree.internal {
            return self.leaf(node - tree.internal);
        }
        prefetch(&tree.nodes, node + 1);
        if 2 * node + 1 >= tree.internal {
            // The children are leaves: start loading the rows of both.
            let leaf = 2 * node + 1 - tree.internal;
            prefetch_lines(&tree.points[leaf * LEAF_SIZE * D..(leaf + 2) * LEAF_SIZE * D]);
        }
        let split = tree.split(node);
        let sd = split.dim as usize;
        let diff = self.query[sd] - split.val;
        let near = 2 * node + 1 + usize::from(diff >= 0.0);
        self.node(near, rd);
        let old = self.offsets[sd];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= self.best.dist2 * PRUNE_SLACK {
            self.offsets[sd] = diff;
            self.node(4 * node + 3 - near, far_rd);
            self.offsets[sd] = old;
        }
    }

    /// The search from leaf `leaf`, the one the query descends to: scans it, then visits the
    /// far child of each of its ancestors from the deepest up, with the pruning of
    /// [`Nearest::node`]. Along the descent every box offset is zero, so the far child of an
    /// ancestor split at `diff` is at `diff²`: the same visits in the same order as
    /// `node(0, 0.0)`, without the descent.
    fn upward(&mut self, leaf: usize) {
        self.leaf(leaf);
        let mut node = leaf + self.tree.internal;
        while node > 0 {
            let parent = (node - 1) / 2;
            let split = self.tree.split(parent);
            let sd = split.dim as usize;
            let diff = self.query[sd] - split.val;
            if diff * diff <= self.best.dist2 * PRUNE_SLACK {
                self.offsets[sd] = diff;
                self.node(4 * parent + 3 - node, diff * diff);
                self.offsets[sd] = 0.0;
            }
            node = parent;
        }
    }

    /// Scans the rows of leaf `leaf` without a branch per row: every `d²`, their minimum and
    /// (only when it can enter) the first row at that minimum, which has the lowest index of
    /// them because a leaf's rows are ordered by index.
    #[inline(always)]
    fn leaf(&mut self, leaf: usize) {
        let lo = boundary(self.tree.len(), leaf, self.tree.depth);
        let block = &self.tree.points[leaf * LEAF_SIZE * D..(leaf + 1) * LEAF_SIZE * D];
        let mut dist2 = [0.0; LEAF_SIZE];
        for (x, column) in self.query.iter().zip(block.chunks_exact(LEAF_SIZE)) {
            for (d, p) in dist2.iter_mut().zip(column) {
                let t = x - p;
                *d += t * t;
            }
        }
        let min = lane_min(dist2);
        if min > self.best.dist2 {
            return;
        }
        let at = lane_mask(&dist2, min).trailing_zeros() as usize;
        let found = Neighbor {
            index: self.tree.index[lo + at],
            dist2: min,
        };
        if found.before(&self.best) {
            self.best = found;
        }
    }
}

/// Asks the CPU to start loading the cache line of `data[i]` (a hint: no effect on the
/// result, and nothing at all off x86-64 or when `i` is out of range).
#[inline(always)]
fn prefetch<T>(data: &[T], i: usize) {
    if let Some(v) = data.get(i) {
        prefetch_at(v);
    }
}

/// Asks the CPU to start loading every cache line of `data` (a hint, as [`prefetch`]).
#[inline(always)]
fn prefetch_lines(data: &[f64]) {
    data.chunks(8).for_each(|line| prefetch_at(&line[0]));
    if let Some(last) = data.last() {
        prefetch_at(last);
    }
}

/// The prefetch hint for the cache line of `v`.
#[inline(always)]
fn prefetch_at<T>(v: &T) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: `_mm_prefetch` needs SSE, which every x86-64 CPU has (it is in the
        // target's baseline features); a prefetch is only a hint, it reads nothing into the
        // program and cannot fault, and the address is that of a live value anyway.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(std::ptr::from_ref(v).cast::<i8>()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = v;
}

/// The smallest of 16 values (none NaN), by a tree of pairwise minima that vectorizes.
#[inline(always)]
fn lane_min(v: [f64; LEAF_SIZE]) -> f64 {
    let mut half = LEAF_SIZE / 2;
    let mut v = v;
    while half > 0 {
        for i in 0..half {
            v[i] = if v[i + half] < v[i] {
                v[i + half]
            } else {
                v[i]
            };
        }
        half /= 2;
    }
    v[0]
}

/// The lanes `i` with `v_i == x`, as bits `1 << i`.
#[inline(always)]
fn lane_mask(v: &[f64; LEAF_SIZE], x: f64) -> u32 {
    v.iter()
        .enumerate()
        .fold(0, |mask, (i, &v)| mask | (u32::from(v == x) << i))
}

/// `Σ_j (a_j - b_j)²` in index order: the distance formula of the tree (which evaluates it
/// over a leaf's coordinate columns, in the same order) and of its tests.
#[inline(always)]
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let t = x - y;
        s += t * t;
    }
    s
}

impl KdTree {
    /// Builds the tree over `points` (`len x dim`, row-major) with optional weights `w`
    /// (`dim` values, each finite and `>= 0`; the metric of the module docs).
    ///
    /// Errors: `dim == 0` or a length mismatch ([`Error::Shape`]), non-finite points or
    /// weights ([`Error::NonFinite`]), a negative weight ([`Error::InvalidArgument`]), more
    /// than `u32::MAX` points ([`Error::InvalidArgument`]).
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

    /// The points of leaf `leaf`: coordinate `j` of its row `r` (tree row `lo + r`) is
    /// `block[j * LEAF_SIZE + r]`; unused slots hold `+inf`.
    #[inline(always)]
    fn block(&self, leaf: usize) -> &[f64] {
        &self.points[leaf * LEAF_SIZE * self.dim..(leaf + 1) * LEAF_SIZE * self.dim]
    }

    /// Internal node `node` (`< internal`).
    #[inline(always)]
    fn split(&self, node: usize) -> Node {
        self.nodes[(node + 1) / 4].0[(node + 1) % 4]
    }

    /// The dimension of the points.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// True when the tree holds no points.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The `min(k, len)` nearest points to `q` in the order of the module docs, written to
    /// (and borrowed from) `scratch`.
    ///
    /// Errors: a wrong query length ([`Error::Shape`]), a non-finite query
    /// ([`Error::NonFinite`]), `k == 0` ([`Error::InvalidArgument`]), an empty tree
    /// ([`Error::EmptyMemory`]).
    pub fn knn<'s>(&self, q: &[f64], k: usize, scratch: &'s mut Scratch) -> Result<&'s [Neighbor]> {
        self.check_query(q, k)?;
        self.dispatch_unmasked(q, k, scratch);
        Ok(&scratch.found)
    }

    /// As [`KdTree::knn`], over the exemplars that `mask` has not marked: the
    /// `min(k, unused)` nearest unused points (none when every point is spent).
    pub fn knn_unused<'s>(
        &self,
        q: &[f64],
        k: usize,
        mask: &UsedMask,
        scratch: &'s mut Scratch,
    ) -> Result<&'s [Neighbor]> {
        self.check_query(q, k)?;
        if mask.n_used == self.len() {
            scratch.found.clear();
        } else {
            self.dispatch(q, k, mask, scratch);
        }
        Ok(&scratch.found)
    }

    /// The `k` nearest points of every row of `queries` (`B x dim`), in parallel on the
    /// current rayon pool: row `b` of `index` and `dist` (`B x k`) holds the original indices
    /// and the distances `d = sqrt(d²)` in the order of [`KdTree::knn`].
    ///
    /// Errors: as [`KdTree::knn`] (every row is checked before any is searched), plus
    /// `k > len` ([`Error::InvalidArgument`]) and output lengths other than `B k`
    /// ([`Error::Shape`]).
    pub fn knn_batch(
        &self,
        queries: &[f64],
        k: usize,
        index: &mut [u32],
        dist: &mut [f64],
    ) -> Result<()> {
        self.check_query(&vec![0.0; self.dim], k)?;
        if k > self.len() {
            return Err(Error::InvalidArgument(format!(
                "k = {k} exceeds the {} points",
                self.len()
            )));
        }
        let rows = queries.len() / self.dim;
        if !queries.len().is_multiple_of(self.dim)
            || index.len() != rows * k
            || dist.len() != rows * k
        {
            return Err(Error::Shape(format!(
                "{} query values, {} index and {} distance slots do not fit dim = {}, k = {k}",
                queries.len(),
                index.len(),
                dist.len(),
                self.dim
            )));
        }
        ensure_finite("queries", queries)?;
        if k == 1 {
            let mut found = vec![(0, 0.0); rows];
            if self.nearest_each(queries, 1, &mut found, |_, nb, out| {
                out[0] = (nb.index, nb.dist2.sqrt());
            }) {
                index
                    .par_iter_mut()
                    .zip(dist.par_iter_mut())
                    .zip(&found)
                    .for_each(|((i, d), f)| (*i, *d) = *f);
                return Ok(());
            }
        }
        queries
            .par_chunks(self.dim)
            .zip(index.par_chunks_mut(k).zip(dist.par_chunks_mut(k)))
            .for_each_init(Scratch::default, |scratch, (q, (ix, dx))| {
                self.dispatch_unmasked(q, k, scratch);
                for ((i, d), nb) in ix.iter_mut().zip(dx.iter_mut()).zip(&scratch.found) {
                    (*i, *d) = (nb.index, nb.dist2.sqrt());
                }
            });
        Ok(())
    }

    /// Calls `f(q, nearest, out_row)` for every row `q` (row `b`) of the checked `queries`
    /// (`B x dim`, finite), where `out_row` is row `b` of `out` (`B x width`), in parallel on
    /// the current rayon pool, by the batch search of the module docs. False, with nothing
    /// done, where it does not apply (`dim > 8`, or fewer than [`BATCH_MIN`] rows).
    pub(crate) fn nearest_each<T, F>(
        &self,
        queries: &[f64],
        width: usize,
        out: &mut [T],
        f: F,
    ) -> bool
    where
        T: Copy + Default + Send + Sync,
        F: Fn(&[f64], Neighbor, &mut [T]) + Sync,
    {
        if queries.len() < BATCH_MIN * self.dim {
            return false;
        }
        match self.dim {
            1 => self.nearest_blocks::<1, T, F>(queries, width, out, f),
            2 => self.nearest_blocks::<2, T, F>(queries, width, out, f),
            3 => self.nearest_blocks::<3, T, F>(queries, width, out, f),
            4 => self.nearest_blocks::<4, T, F>(queries, width, out, f),
            5 => self.nearest_blocks::<5, T, F>(queries, width, out, f),
            6 => self.nearest_blocks::<6, T, F>(queries, width, out, f),
            7 => self.nearest_blocks::<7, T, F>(queries, width, out, f),
            8 => self.nearest_blocks::<8, T, F>(queries, width, out, f),
            _ => return false,
        }
        true
    }

    /// [`KdTree::nearest_each_in`] over `ceil(B / block_rows)` blocks of near-equal size in
    /// turn (see [`KdTree::block_rows`]).
    fn nearest_blocks<const D: usize, T, F>(
        &self,
        queries: &[f64],
        width: usize,
        out: &mut [T],
        f: F,
    ) where
        T: Copy + Default + Send + Sync,
        F: Fn(&[f64], Neighbor, &mut [T]) + Sync,
    {
        let rows = queries.len() / D;
        let blocks = rows.div_ceil(self.block_rows());
        let block = rows.div_ceil(blocks);
        for (q, o) in queries.chunks(block * D).zip(out.chunks_mut(block * width)) {
            self.nearest_each_in::<D, T, F>(q, width, o, &f);
        }
    }

    /// The most rows of a batch searched as one block: `max(BATCH_BLOCK, 16 · 2^depth)`. A
    /// smaller block keeps its buffers and gathered rows in the caches, which pays on a small
    /// tree; a larger one gives each leaf more consecutive rows, which pays on a large tree
    /// (docs/benchmarks.md has the figures).
    fn block_rows(&self) -> usize {
        BATCH_BLOCK.max(BLOCK_ROWS_PER_LEAF << self.depth)
    }

    /// [`KdTree::nearest_each`] for a dimension `D` fixed at compile time, so that the
    /// gathers, the copies back and the searches of a row are inline code.
    fn nearest_each_in<const D: usize, T, F>(
        &self,
        queries: &[f64],
        width: usize,
        out: &mut [T],
        f: &F,
    ) where
        T: Copy + Default + Send + Sync,
        F: Fn(&[f64], Neighbor, &mut [T]) + Sync,
    {
        let rows = queries.len() / D;
        let mut leaves = vec![0u32; rows];
        leaves
            .par_chunks_mut(BATCH_MIN)
            .zip(queries.par_chunks(BATCH_MIN * D))
            .for_each(|(l, q)| self.descend_rows::<D>(q, l));
        let (order, position) = leaf_order(&leaves, self.depth);
        let mut sorted = vec![T::default(); rows * width];
        order
            .par_chunks(BATCH_MIN)
            .zip(sorted.par_chunks_mut(BATCH_MIN * width))
            .for_each_init(Vec::new, |task: &mut Vec<[f64; D]>, (rows, chunk)| {
                // The task's rows first, so that the searches read them in sequence.
                task.clear();
                task.extend(rows.iter().map(|&(r, _)| {
                    let r = r as usize * D;
                    <[f64; D]>::try_from(&queries[r..r + D]).expect("D values")
                }));
                for ((q, &(_, leaf)), o) in task.iter().zip(rows).zip(chunk.chunks_exact_mut(width))
                {
                    f(q, self.nearest::<D>(q, Some(leaf)), o);
                }
            });
        out.par_chunks_mut(width)
            .zip(&position)
            .for_each(|(o, &at)| {
                let at = at as usize * width;
                match o {
                    [one] => *one = sorted[at],
                    _ => o.copy_from_slice(&sorted[at..at + width]),
                }
            });
    }

    /// The checks shared by the queries.
    fn check_query(&self, q: &[f64], k: usize) -> Result<()> {
        crate::error::ensure_len("query", q, self.dim)?;
        ensure_finite("query", q)?;
        if k == 0 {
            return Err(Error::InvalidArgument("k must be at least 1".into()));
        }
        if self.is_empty() {
            return Err(Error::EmptyMemory);
        }
        Ok(())
    }

    /// Runs an unmasked search: [`Nearest`] for `k = 1` and dimensions 1 to 8, otherwise
    /// [`KdTree::dispatch`].
    fn dispatch_unmasked(&self, q: &[f64], k: usize, scratch: &mut Scratch) {
        match self.nearest_checked(q) {
            Some(best) if k == 1 => {
                scratch.found.clear();
                scratch.found.push(best);
            }
            _ => self.dispatch(q, k, &NoMask, scratch),
        }
    }

    /// The nearest point to a checked `q` (`dim` finite values, non-empty tree), as
    /// [`KdTree::knn`] with `k = 1` returns it, for dimensions 1 to 8; `None` above.
    #[inline]
    pub(crate) fn nearest_checked(&self, q: &[f64]) -> Option<Neighbor> {
        Some(match self.dim {
            1 => self.nearest::<1>(q, None),
            2 => self.nearest::<2>(q, None),
            3 => self.nearest::<3>(q, None),
            4 => self.nearest::<4>(q, None),
            5 => self.nearest::<5>(q, None),
            6 => self.nearest::<6>(q, None),
            7 => self.nearest::<7>(q, None),
            8 => self.nearest::<8>(q, None),
            _ => return None,
        })
    }

    /// The leaf each row descends to, taking the near child (`q_j >= split`: the right one)
    /// at every split as [`Nearest::node`] does, for [`DESCENT_LANES`] rows at a time in
    /// lockstep (every leaf is at the same depth) so that their chains of dependent loads
    /// overlap; a last short group repeats its final row in the unused lanes.
    fn descend_rows<const D: usize>(&self, queries: &[f64], leaves: &mut [u32]) {
        for (qs, out) in queries
            .chunks(D * DESCENT_LANES)
            .zip(leaves.chunks_mut(DESCENT_LANES))
        {
            let last = out.len() - 1;
            let lanes: [[f64; D]; DESCENT_LANES] =
                std::array::from_fn(|k| self.scaled(&qs[D * k.min(last)..D * k.min(last) + D]));
            let mut node = [0usize; DESCENT_LANES];
            for _ in 0..self.depth {
                for (node, q) in node.iter_mut().zip(&lanes) {
                    let split = self.split(*node);
                    *node = 2 * *node + 1 + usize::from(q[split.dim as usize] >= split.val);
                }
            }
            for (o, node) in out.iter_mut().zip(node) {
                *o = (node - self.internal) as u32;
            }
        }
    }

    /// `q` (`D` values, checked) scaled by the metric's `s_j`.
    #[inline(always)]
    fn scaled<const D: usize>(&self, q: &[f64]) -> [f64; D] {
        let mut query: [f64; D] = q.try_into().expect("a checked query length");
        if let Some(scale) = &self.scale {
            scale_row(&mut query, scale);
        }
        query
    }

    /// The nearest point to `q` (`D` values, checked) by [`Nearest`], from the root or from
    /// `leaf`, the leaf `q` descends to; the tree is not empty.
    fn nearest<const D: usize>(&self, q: &[f64], leaf: Option<u32>) -> Neighbor {
        let query = self.scaled::<D>(q);
        let mut run = Nearest {
            tree: self,
            query,
            offsets: [0.0; D],
            best: Neighbor {
                index: u32::MAX,
                dist2: f64::INFINITY,
            },
        };
        match leaf {
            Some(leaf) => run.upward(leaf as usize),
            None => run.node(0, 0.0),
        }
        run.best
    }

    /// Runs the search with the distance loop unrolled for dimensions 1 to 8.
    fn dispatch<M: Mask>(&self, q: &[f64], k: usize, mask: &M, scratch: &mut Scratch) {
        match self.dim {
            1 => self.search(Fixed::<1>, q, k, mask, scratch),
            2 => self.search(Fixed::<2>, q, k, mask, scratch),
            3 => self.search(Fixed::<3>, q, k, mask, scratch),
            4 => self.search(Fixed::<4>, q, k, mask, scratch),
            5 => self.search(Fixed::<5>, q, k, mask, scratch),
            6 => self.search(Fixed::<6>, q, k, mask, scratch),
            7 => self.search(Fixed::<7>, q, k, mask, scratch),
            8 => self.search(Fixed::<8>, q, k, mask, scratch),
            d => self.search(Dynamic(d), q, k, mask, scratch),
        }
    }

    /// Scales the query into `scratch` and searches from the root.
    fn search<D: Dim, M: Mask>(&self, dim: D, q: &[f64], k: usize, m: &M, s: &mut Scratch) {
        s.query.clear();
        s.query.extend_from_slice(q);
        if let Some(scale) = &self.scale {
            scale_row(&mut s.query, scale);
        }
        s.offsets.clear();
        s.offsets.resize(self.dim, 0.0);
        s.found.clear();
        if k == 1 {
            let none = Neighbor {
                index: u32::MAX,
                dist2: f64::INFINITY,
            };
            let mut run = self.start(dim, m, &s.query, &mut s.offsets, One(none));
            run.node(0, 0, self.len(), 0.0);
            if run.best.0.index != u32::MAX {
                s.found.push(run.best.0);
            }
        } else {
            let many = Many {
                k,
                items: &mut s.found,
            };
            self.start(dim, m, &s.query, &mut s.offsets, many)
                .node(0, 0, self.len(), 0.0);
        }
    }

    /// A search over this tree.
    fn start<'a, D: Dim, M: Mask, C: Collector>(
        &'a self,
        dim: D,
        mask: &'a M,
        query: &'a [f64],
        offsets: &'a mut [f64],
        best: C,
    ) -> Search<'a, D, M, C> {
        Search {
            tree: self,
            dim,
            mask,
            query,
            offsets,
            best,
        }
    }

    /// Calls `f(leaf, lo, hi)` for every leaf below `node` (covering rows `lo..hi`).
    fn for_each_leaf(
        &self,
        node: usize,
        lo: usize,
        hi: usize,
        f: &mut impl FnMut(usize, usize, usize),
    ) {
        let internal = self.internal;
        if node >= internal {
            return f(node - internal, lo, hi);
        }
        let mid = self.split(node).mid as usize;
        self.for_each_leaf(2 * node + 1, lo, mid, f);
        self.for_each_leaf(2 * node + 2, mid, hi, f);
    }

    /// The leaf holding tree row `pos`.
    fn leaf_of(&self, pos: usize) -> usize {
        let mut node = 0;
        while node < self.internal {
            node = 2 * node + 1 + usize::from(pos >= self.split(node).mid as usize);
        }
        node - self.internal
    }
}

/// The rows `0..leaves.len()`, each with its leaf (of the `2^depth`), ordered by the subtree
/// of that leaf at depth `min(depth, ORDER_DEPTH)`, stably (a counting sort), and the
/// inverse: row `r` is at `position[r]` of `order`.
fn leaf_order(leaves: &[u32], depth: u32) -> (Vec<(u32, u32)>, Vec<u32>) {
    let shift = depth.saturating_sub(ORDER_DEPTH);
    let mut start = vec![0u32; (1 << (depth - shift)) + 1];
    leaves
        .iter()
        .for_each(|&l| start[(l >> shift) as usize + 1] += 1);
    for i in 1..start.len() {
        start[i] += start[i - 1];
    }
    let mut order = vec![(0u32, 0u32); leaves.len()];
    let mut position = vec![0u32; leaves.len()];
    for (r, &l) in leaves.iter().enumerate() {
        let at = &mut start[(l >> shift) as usize];
        (order[*at as usize], position[r]) = ((r as u32, l), *at);
        *at += 1;
    }
    (order, position)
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

/// `row_j <- s_j row_j`.
#[inline(always)]
fn scale_row(row: &mut [f64], s: &[f64]) {
    row.iter_mut().zip(s).for_each(|(x, s)| *x *= s);
}

/// `floor(k len / 2^shift)`: the first row of the `k`-th of the `2^shift` nodes at depth
/// `shift`, so that leaf `j` holds the rows `boundary(len, j, depth)..boundary(len, j + 1,
/// depth)` and a node's children split its rows at the boundary between them.
#[inline(always)]
fn boundary(len: usize, k: usize, shift: u32) -> usize {
    ((k as u64 * len as u64) >> shift) as usize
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The brute-force reference: every point, `d²` by [`squared_distance`] on scaled rows,
    /// sorted by `(d², index)`.
    fn brute(
        points: &[f64],
        dim: usize,
        w: Option<&[f64]>,
        q: &[f64],
        k: usize,
        skip: &[bool],
    ) -> Vec<Neighbor> {
        let s: Vec<f64> = w.map_or(vec![1.0; dim], |w| w.iter().map(|v| v.sqrt()).collect());
        let sq: Vec<f64> = q.iter().zip(&s).map(|(a, b)| a * b).collect();
        let mut all: Vec<Neighbor> = points
            .chunks_exact(dim)
            .enumerate()
            .filter(|(i, _)| !skip[*i])
            .map(|(i, p)| {
                let sp: Vec<f64> = p.iter().zip(&s).map(|(a, b)| a * b).collect();
                Neighbor {
                    index: i as u32,
                    dist2: squared_distance(&sq, &sp),
                }
            })
            .collect();
        all.sort_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
        all.truncate(k);
        all
    }

    /// Points on a few random smooth curves, like the states of iLQR solutions; values are
    /// rounded to a grid of 1/8 so that duplicates and distance ties occur often.
    fn trajectories(dim: usize, curves: usize, steps: usize, seed: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(dim * curves * steps);
        for c in 0..curves {
            for t in 0..steps {
                for j in 0..dim {
                    let a = seed[(c * dim + j) % seed.len()];
                    let v = (a * 3.0 + (t as f64) * 0.05 * (1.0 + a)).sin() * 4.0;
                    out.push((v * 8.0).round() / 8.0);
                }
            }
        }
        out
    }

    fn check(points: &[f64], dim: usize, w: Option<&[f64]>, queries: &[f64], k: usize) {
        let tree = KdTree::new(points, dim, w).unwrap();
        let mut scratch = Scratch::default();
        let none = vec![false; tree.len()];
        for q in queries.chunks_exact(dim) {
            let got = tree.knn(q, k, &mut scratch).unwrap().to_vec();
            assert_eq!(got, brute(points, dim, w, q, k, &none));
        }
    }

    fn grid_values(len: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec((-16i32..16).prop_map(|v| f64::from(v) / 4.0), len)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn knn_matches_brute_force_random(
            dim in 1usize..11,
            n in 0usize..300,
            k in 1usize..12,
            seed in prop::collection::vec(-3.0f64..3.0, 3000),
            grid in prop::bool::ANY,
            weighted in prop::bool::ANY,
            w in prop::collection::vec(0.0f64..5.0, 10),
        ) {
            let n = n.max(1);
            let mut pts: Vec<f64> = seed.iter().cycle().take(n * dim).copied().collect();
            if grid {
                pts.iter_mut().for_each(|v| *v = (*v * 2.0).round() / 2.0);
            }
            let queries: Vec<f64> = seed.iter().rev().take(20 * dim).map(|v| (v * 2.0).round() / 2.0).collect();
            let w = weighted.then(|| w[..dim].to_vec());
            check(&pts, dim, w.as_deref(), &queries, k);
        }

        #[test]
        fn knn_matches_brute_force_trajectories(
            dim in 2usize..7,
            curves in 1usize..12,
            steps in 1usize..80,
            k in 1usize..6,
            seed in prop::collection::vec(-1.0f64..1.0, 64),
            queries in grid_values(60),
            weighted in prop::bool::ANY,
        ) {
            let pts = trajectories(dim, curves, steps, &seed);
            let q: Vec<f64> = queries.iter().take(10 * dim).copied().collect();
            let w: Vec<f64> = (0..dim).map(|j| 1.0 + j as f64).collect();
            check(&pts, dim, weighted.then_some(&w[..]), &q, k);
        }

        #[test]
        fn duplicates_tie_to_lowest_index(dim in 1usize..5, copies in 1usize..40, k in 1usize..50) {
            let mut pts = vec![0.5; dim * copies];
            pts.extend(vec![1.5; dim * copies]);
            check(&pts, dim, None, &vec![1.0; dim], k);
            check(&pts, dim, None, &vec![0.5; dim], k);
        }

        #[test]
        fn single_use_matches_brute_force(
            dim in 1usize..6,
            curves in 1usize..6,
            steps in 1usize..60,
            k in 1usize..4,
            seed in prop::collection::vec(-1.0f64..1.0, 32),
            queries in grid_values(400),
        ) {
            let pts = trajectories(dim, curves, steps, &seed);
            let tree = KdTree::new(&pts, dim, None).unwrap();
            let mut mask = UsedMask::new(&tree);
            let mut spent = vec![false; tree.len()];
            let mut scratch = Scratch::default();
            for q in queries.chunks_exact(dim) {
                let got = tree.knn_unused(q, k, &mask, &mut scratch).unwrap().to_vec();
                prop_assert_eq!(&got, &brute(&pts, dim, None, q, k, &spent));
                for n in got {
                    mask.mark(&tree, n.index);
                    spent[n.index as usize] = true;
                }
                prop_assert_eq!(mask.n_used(), spent.iter().filter(|s| **s).count());
            }
            mask.reset(&tree);
            prop_assert_eq!(mask.n_used(), 0);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Batches large enough for the leaf-ordered search (and, at `dim = 9`, the fallback),
        /// over trees up to depth 9, against brute force row by row.
        #[test]
        fn batch_in_leaf_order_matches_brute_force(
            dim in 1usize..10,
            curves in 1usize..40,
            seed in prop::collection::vec(-1.0f64..1.0, 64),
            queries in grid_values(600 * 9),
            weighted in prop::bool::ANY,
        ) {
            let queries = &queries[..600 * dim];
            let pts = trajectories(dim, curves, 200, &seed);
            let w: Vec<f64> = (0..dim).map(|j| 0.5 + j as f64).collect();
            let w = weighted.then_some(&w[..]);
            let tree = KdTree::new(&pts, dim, w).unwrap();
            let (mut ix, mut dx) = (vec![0; 600], vec![0.0; 600]);
            tree.knn_batch(queries, 1, &mut ix, &mut dx).unwrap();
            let none = vec![false; tree.len()];
            for (b, q) in queries.chunks_exact(dim).enumerate() {
                let want = brute(&pts, dim, w, q, 1, &none)[0];
                prop_assert_eq!((ix[b], dx[b]), (want.index, want.dist2.sqrt()));
            }
        }
    }

    #[test]
    fn bad_input_is_typed() {
        assert!(matches!(
            KdTree::new(&[1.0, 2.0, 3.0], 2, None),
            Err(Error::Shape(_))
        ));
        assert!(matches!(
            KdTree::new(&[1.0, f64::NAN], 2, None),
            Err(Error::NonFinite(_))
        ));
        assert!(matches!(
            KdTree::new(&[1.0, 2.0], 2, Some(&[1.0, -1.0])),
            Err(Error::InvalidArgument(_))
        ));
        let empty = KdTree::new(&[], 2, None).unwrap();
        let mut s = Scratch::default();
        assert!(matches!(
            empty.knn(&[0.0, 0.0], 1, &mut s),
            Err(Error::EmptyMemory)
        ));
        let tree = KdTree::new(&[1.0, 2.0], 2, None).unwrap();
        assert!(matches!(tree.knn(&[0.0], 1, &mut s), Err(Error::Shape(_))));
        assert!(matches!(
            tree.knn(&[0.0, f64::INFINITY], 1, &mut s),
            Err(Error::NonFinite(_))
        ));
        assert!(matches!(
            tree.knn(&[0.0, 0.0], 0, &mut s),
            Err(Error::InvalidArgument(_))
        ));
    }

    #[test]
    fn batch_matches_single_queries() {
        let pts: Vec<f64> = (0..600).map(|i| ((i * 37) % 101) as f64 * 0.1).collect();
        let tree = KdTree::new(&pts, 3, Some(&[1.0, 2.0, 0.5])).unwrap();
        let qs: Vec<f64> = (0..90).map(|i| ((i * 13) % 29) as f64 * 0.3).collect();
        let (mut ix, mut dx) = (vec![0; 60], vec![0.0; 60]);
        tree.knn_batch(&qs, 2, &mut ix, &mut dx).unwrap();
        let mut s = Scratch::default();
        for (b, q) in qs.chunks(3).enumerate() {
            let one = tree.knn(q, 2, &mut s).unwrap();
            assert_eq!(ix[2 * b..2 * b + 2], [one[0].index, one[1].index]);
            assert_eq!(dx[2 * b], one[0].dist2.sqrt());
        }
        assert!(matches!(
            tree.knn_batch(&qs, 201, &mut [], &mut []),
            Err(Error::InvalidArgument(_))
        ));
    }

    #[test]
    fn batches_of_several_blocks_match_brute_force() {
        // 2 BATCH_BLOCK + 1 rows: three blocks, each ordered on its own.
        let pts: Vec<f64> = (0..3000).map(|i| ((i * 37) % 1009) as f64 * 0.01).collect();
        let tree = KdTree::new(&pts, 2, None).unwrap();
        assert_eq!(tree.block_rows(), BATCH_BLOCK);
        let rows = 2 * BATCH_BLOCK + 1;
        let qs: Vec<f64> = (0..2 * rows)
            .map(|i| ((i * 7919) % 10_007) as f64 * 0.001)
            .collect();
        let (mut ix, mut dx) = (vec![0; rows], vec![0.0; rows]);
        tree.knn_batch(&qs, 1, &mut ix, &mut dx).unwrap();
        let mut s = Scratch::default();
        for (b, q) in qs.chunks(2).enumerate() {
            let want = match b % 97 {
                0 => brute(&pts, 2, None, q, 1, &[false; 1500])[0],
                _ => tree.knn(q, 1, &mut s).unwrap()[0],
            };
            assert_eq!((ix[b], dx[b]), (want.index, want.dist2.sqrt()), "row {b}");
        }
    }

    #[test]
    fn leaf_rows_follow_the_boundary_formula() {
        for len in [17, 100, 1000, 4097, 65_537, 200_003] {
            let pts: Vec<f64> = (0..len).map(|i| ((i * 7919) % 1009) as f64).collect();
            let tree = KdTree::new(&pts, 1, None).unwrap();
            let mut next = 0;
            tree.for_each_leaf(0, 0, len, &mut |leaf, lo, hi| {
                assert_eq!((leaf, lo), (next, boundary(len, leaf, tree.depth)));
                assert_eq!(hi, boundary(len, leaf + 1, tree.depth));
                assert!(hi > lo && hi - lo <= LEAF_SIZE);
                (lo..hi).for_each(|pos| assert_eq!(tree.leaf_of(pos), leaf));
                next += 1;
            });
            assert_eq!(next, 1 << tree.depth);
        }
    }

    #[test]
    fn all_spent_returns_nothing() {
        let tree = KdTree::new(&[0.0, 1.0, 2.0], 1, None).unwrap();
        let mut mask = UsedMask::new(&tree);
        (0..3).for_each(|i| mask.mark(&tree, i));
        let mut s = Scratch::default();
        assert!(
            tree.knn_unused(&[0.0], 1, &mask, &mut s)
                .unwrap()
                .is_empty()
        );
        assert!(mask.is_used(&tree, 1));
    }
}
