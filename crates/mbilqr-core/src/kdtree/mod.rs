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
//! holding at most [`LEAF_SIZE`] points. Leaf `j` of the `2^depth` leaves holds the tree rows
//! `lo_j..lo_{j+1}` with `lo_j = floor(j N / 2^depth)` (see `boundary`), so the 1-NN hot path
//! computes a leaf's rows without a table, and the original index of each tree row is kept
//! beside it. The tree holds the points themselves, **unscaled**, so that a
//! [`crate::Memory`] keeps its states only here (one copy, [`KdTree::point`] and
//! [`KdTree::points`] give them back exactly, in the original order): leaf `j`'s `c_j` rows
//! take the `c_j x dim` values from `lo_j · dim`, stored by coordinate (the `c_j` values of
//! coordinate 0, then those of coordinate 1, ...; no padding), and within a leaf the rows are
//! ordered by original index, so that the first row of a leaf at a given `d²` is also the one
//! of lowest index; [`LEAF_SIZE`] zeros follow the last leaf. The searches scale each stored value as they read it (`s_j p_j`, the
//! product the formula above rounds), so the distances are bit for bit those of the formula;
//! the 1-NN distance pass computes the `d²` of [`LEAF_SIZE`] lanes at once with SIMD, each
//! still summed over `j` in index order, and discards the lanes past the leaf's rows. Internal
//! nodes (split value `s_j p_j`, split dimension and the first row of the right child) are
//! stored four to a cache line in the implicit order shifted by one, so that the four
//! grandchildren of a node share one line; the 1-NN search prefetches that line, and at the
//! last internal level the rows of both leaves, while it works on the node.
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

use crate::error::{Error, Result, ensure_finite};

pub use mask::UsedMask;
pub(crate) use parts::{TreeParts, internal_nodes};

/// Runs `$body` with the constant `$d` set to the run-time dimension `$dim` when it is 1 to 8,
/// so that the loops over a point's coordinates unroll; any other dimension runs `$other`.
/// The tree's one dimension dispatch.
macro_rules! by_dim {
    ($dim:expr, const $d:ident => $body:expr, _ => $other:expr $(,)?) => {
        match $dim {
            1 => {
                const $d: usize = 1;
                $body
            }
            2 => {
                const $d: usize = 2;
                $body
            }
            3 => {
                const $d: usize = 3;
                $body
            }
            4 => {
                const $d: usize = 4;
                $body
            }
            5 => {
                const $d: usize = 5;
                $body
            }
            6 => {
                const $d: usize = 6;
                $body
            }
            7 => {
                const $d: usize = 7;
                $body
            }
            8 => {
                const $d: usize = 8;
                $body
            }
            _ => $other,
        }
    };
}

mod batch;
mod build;
mod mask;
mod parts;
mod search;
#[cfg(test)]
mod tests;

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
///
/// From 2, the points 3 and 1 are both at `d² = 1`; the tie goes to the lower index:
///
/// ```
/// use mbilqr_core::{KdTree, Neighbor, Scratch};
/// let tree = KdTree::new(&[0.0, 3.0, 1.0], 1, None).unwrap();
/// let found = tree.knn(&[2.0], 2, &mut Scratch::default()).unwrap().to_vec();
/// assert_eq!(found, [Neighbor { index: 1, dist2: 1.0 }, Neighbor { index: 2, dist2: 1.0 }]);
/// ```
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
///
/// One `Scratch` serves any number of queries, each result borrowing it until the next:
///
/// ```
/// use mbilqr_core::{KdTree, Scratch};
/// let tree = KdTree::new(&[0.0, 10.0], 1, None).unwrap();
/// let mut scratch = Scratch::default();
/// let near_zero = tree.knn(&[4.0], 1, &mut scratch).unwrap()[0];
/// let near_ten = tree.knn(&[7.0], 1, &mut scratch).unwrap()[0];
/// assert_eq!((near_zero.index, near_zero.dist2, near_ten.index, near_ten.dist2), (0, 16.0, 1, 9.0));
/// ```
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    query: Vec<f64>,
    offsets: Vec<f64>,
    found: Vec<Neighbor>,
}

/// The static k-d tree (see the module docs for the metric, the exactness and the layout).
///
/// With weights `w = (1, 4)`, the query `(0, 0)` is at `d² = 4` from `(0, 1)` and at `d² = 1`
/// from `(1, 0)`:
///
/// ```
/// use mbilqr_core::{KdTree, Scratch};
/// let tree = KdTree::new(&[0.0, 1.0, 1.0, 0.0], 2, Some(&[1.0, 4.0])).unwrap();
/// let found = tree.knn(&[0.0, 0.0], 2, &mut Scratch::default()).unwrap().to_vec();
/// assert_eq!((found[0].index, found[0].dist2, found[1].index, found[1].dist2), (1, 1.0, 0, 4.0));
/// ```
#[derive(Debug, Clone)]
pub struct KdTree {
    dim: usize,
    depth: u32,
    scale: Option<Vec<f64>>,
    /// `s_j` of every coordinate (ones without weights; none for an empty tree): the factor
    /// of a stored value.
    factors: Vec<f64>,
    /// `2^depth / N`, for [`KdTree::leaf_of`].
    leaves_per_row: f64,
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
    /// The rows `lo..hi` of leaf `leaf` (see [`boundary`]).
    #[inline(always)]
    fn leaf_rows(&self, leaf: usize) -> (usize, usize) {
        let len = self.len();
        (
            boundary(len, leaf, self.depth),
            boundary(len, leaf + 1, self.depth),
        )
    }

    /// The points of leaf `leaf` and their count `c`: coordinate `j` of its row `r` (tree row
    /// `lo + r`) is `block[j * c + r]`, unscaled.
    #[inline(always)]
    fn block(&self, leaf: usize) -> (&[f64], usize) {
        let (lo, hi) = self.leaf_rows(leaf);
        (&self.points[lo * self.dim..hi * self.dim], hi - lo)
    }

    /// The leaf holding tree row `pos < len`: the `j` with `lo_j <= pos < lo_{j+1}` (the
    /// inverse of [`boundary`]).
    #[inline(always)]
    fn leaf_of(&self, pos: usize) -> usize {
        self.leaf_span(pos).0
    }

    /// The leaf `j` holding tree row `pos < len` and its rows `lo_j..lo_{j+1}`, from the
    /// estimate `floor(pos 2^depth / N)`, which rounding leaves at most one off, corrected by
    /// comparing `pos` with the leaf's bounds, which it returns: no integer division on the
    /// controllers' path, and two bounds computed where the estimate is right. The loops end:
    /// `lo_0 = 0 <= pos` and `lo_{2^depth} = N > pos`.
    #[inline(always)]
    fn leaf_span(&self, pos: usize) -> (usize, usize, usize) {
        let (len, depth) = (self.len(), self.depth);
        let guess = (pos as f64 * self.leaves_per_row) as usize;
        let mut leaf = guess.min((1usize << depth) - 1);
        let mut lo = boundary(len, leaf, depth);
        while lo > pos {
            leaf -= 1;
            lo = boundary(len, leaf, depth);
        }
        let mut hi = boundary(len, leaf + 1, depth);
        while hi <= pos {
            (leaf, lo) = (leaf + 1, hi);
            hi = boundary(len, leaf + 1, depth);
        }
        (leaf, lo, hi)
    }

    /// Point `i` (its original row), unscaled, exactly as it was given, into `out` (`dim`
    /// values).
    ///
    /// Errors: `i >= len` or `out.len() != dim` ([`Error::InvalidArgument`]).
    ///
    /// ```
    /// let tree = mbilqr_core::KdTree::new(&[3.0, 1.0, 0.1, 2.0], 2, Some(&[2.0, 0.5])).unwrap();
    /// let mut x = [0.0; 2];
    /// tree.point(1, &mut x).unwrap();
    /// assert_eq!(x, [0.1, 2.0]);
    /// ```
    pub fn point(&self, i: usize, out: &mut [f64]) -> Result<()> {
        if i >= self.len() || out.len() != self.dim {
            return Err(Error::InvalidArgument(format!(
                "point {i} into {} values: the tree holds {} points of dimension {}",
                out.len(),
                self.len(),
                self.dim
            )));
        }
        self.point_into(i, out);
        Ok(())
    }

    /// Point `i < len` into `out` (`dim` values), unchecked but for the slice bounds.
    #[inline(always)]
    pub(crate) fn point_into(&self, i: usize, out: &mut [f64]) {
        let pos = self.position[i] as usize;
        let (_, lo, hi) = self.leaf_span(pos);
        let (block, c) = (&self.points[lo * self.dim..hi * self.dim], hi - lo);
        for (j, x) in out.iter_mut().enumerate() {
            *x = block[j * c + pos - lo];
        }
    }

    /// Every point in its original order (`len x dim`, row-major), unscaled: the array the
    /// tree was built from, bit for bit.
    pub fn points(&self) -> Vec<f64> {
        let d = self.dim;
        let mut out = vec![0.0; self.len() * d];
        out.par_chunks_mut(d.max(1) * 4096)
            .enumerate()
            .for_each(|(chunk, rows)| {
                for (r, row) in rows.chunks_exact_mut(d).enumerate() {
                    self.point_into(chunk * 4096 + r, row);
                }
            });
        out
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

    /// The checks shared by the queries.
    fn check_query(&self, q: &[f64], k: usize) -> Result<()> {
        crate::error::ensure_len("query", q, self.dim)?;
        ensure_finite("query", q)?;
        self.check_k(k)
    }

    /// Checks a neighbour count: `1 <= k <= len`, the one rule of every k-NN query and
    /// controller ([`Error::InvalidArgument`] naming `k` and `len`; [`Error::EmptyMemory`] for
    /// an empty tree).
    ///
    /// ```
    /// let tree = mbilqr_core::KdTree::new(&[0.0, 1.0], 1, None).unwrap();
    /// assert!(tree.check_k(2).is_ok() && tree.check_k(0).is_err());
    /// assert!(tree.check_k(3).unwrap_err().to_string().contains("k = 3 exceeds the 2"));
    /// ```
    pub fn check_k(&self, k: usize) -> Result<()> {
        if k == 0 {
            return Err(Error::InvalidArgument("k must be at least 1".into()));
        }
        if self.is_empty() {
            return Err(Error::EmptyMemory);
        }
        if k > self.len() {
            return Err(Error::InvalidArgument(format!(
                "k = {k} exceeds the {} exemplars of the memory",
                self.len()
            )));
        }
        Ok(())
    }

    /// Checks the nearest squared distance `d²` of a query: an overflow to `inf` would make
    /// every point tie and the lowest index win ([`Error::NonFinite`]).
    fn check_found(found: &[Neighbor]) -> Result<()> {
        match found.first() {
            Some(nb) if !nb.dist2.is_finite() => Err(Error::NonFinite(
                "the distance from the query to its nearest exemplar (it overflows)".into(),
            )),
            _ => Ok(()),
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
