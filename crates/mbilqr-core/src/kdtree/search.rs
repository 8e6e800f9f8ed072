//! Single queries: the general k-NN search (any `k`, any mask) and the 1-NN hot path.

use super::mask::{Mask, NoMask};
use super::{KdTree, LEAF_SIZE, Neighbor, PRUNE_SLACK, Result, Scratch, UsedMask, scale_row};
use crate::dense::{Dim, Dynamic, Fixed};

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
        let (q, s) = (&self.query[..d], &self.tree.factors[..d]);
        let (block, c) = self.tree.block(leaf);
        for pos in lo..hi {
            if self.mask.spent(pos) {
                continue;
            }
            let r = pos - lo;
            let mut dist2 = 0.0;
            for (j, (x, s)) in q.iter().zip(s).enumerate() {
                let t = x - s * block[j * c + r];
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
    factors: [f64; D],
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
            let (lo, hi) = (tree.leaf_rows(leaf).0, tree.leaf_rows(leaf + 1).1);
            prefetch_lines(&tree.points[lo * D..hi * D]);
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

    /// Scans the rows of leaf `leaf` without a branch per row: every `d²` over
    /// [`LEAF_SIZE`] lanes (the lanes past the leaf's `c` rows read the values that follow,
    /// which the tree's zero tail keeps in bounds, and are then set to `+inf`), their minimum
    /// and (only when it can enter) the first row at that minimum, which has the lowest index
    /// of them because a leaf's rows are ordered by index.
    #[inline(always)]
    fn leaf(&mut self, leaf: usize) {
        let (lo, hi) = self.tree.leaf_rows(leaf);
        let c = hi - lo;
        let block = &self.tree.points[lo * D..lo * D + (D - 1) * c + LEAF_SIZE];
        let mut dist2 = [0.0; LEAF_SIZE];
        for j in 0..D {
            let column = &block[j * c..j * c + LEAF_SIZE];
            let (x, s) = (self.query[j], self.factors[j]);
            for (d, p) in dist2.iter_mut().zip(column) {
                let t = x - s * p;
                *d += t * t;
            }
        }
        let rows = c as f64;
        for (d, lane) in dist2.iter_mut().zip(LANES) {
            *d = if lane < rows { *d } else { f64::INFINITY };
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

/// The lane numbers `0, 1, ..., LEAF_SIZE - 1`, as `f64` so that the lane mask vectorizes.
const LANES: [f64; LEAF_SIZE] = {
    let mut lanes = [0.0; LEAF_SIZE];
    let mut r = 0;
    while r < LEAF_SIZE {
        lanes[r] = r as f64;
        r += 1;
    }
    lanes
};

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

impl KdTree {
    /// The `k` nearest points to `q` in the order of the module docs, written to (and
    /// borrowed from) `scratch`.
    ///
    /// Errors: a wrong query length ([`Error::Shape`](crate::Error::Shape)), a non-finite query
    /// or one whose nearest `d²` overflows ([`Error::NonFinite`](crate::Error::NonFinite)),
    /// `k == 0` or `k > len` ([`Error::InvalidArgument`](crate::Error::InvalidArgument), see
    /// [`KdTree::check_k`]), an empty tree ([`Error::EmptyMemory`](crate::Error::EmptyMemory)).
    pub fn knn<'s>(&self, q: &[f64], k: usize, scratch: &'s mut Scratch) -> Result<&'s [Neighbor]> {
        self.check_query(q, k)?;
        self.dispatch_unmasked(q, k, scratch);
        Self::check_found(&scratch.found)?;
        Ok(&scratch.found)
    }

    /// As [`KdTree::knn`], over the exemplars that `mask` has not marked: the
    /// `min(k, unused)` nearest unused points (none when every point is spent).
    ///
    /// Errors: as [`KdTree::knn`], and a mask made for a tree of another size
    /// ([`Error::Shape`](crate::Error::Shape)).
    pub fn knn_unused<'s>(
        &self,
        q: &[f64],
        k: usize,
        mask: &UsedMask,
        scratch: &'s mut Scratch,
    ) -> Result<&'s [Neighbor]> {
        self.check_query(q, k)?;
        mask.check_fits(self)?;
        if mask.n_used() == self.len() {
            scratch.found.clear();
        } else {
            self.dispatch(q, k, mask, scratch);
        }
        Self::check_found(&scratch.found)?;
        Ok(&scratch.found)
    }

    /// Runs an unmasked search: [`Nearest`] for `k = 1` and dimensions 1 to 8, otherwise
    /// [`KdTree::dispatch`].
    pub(super) fn dispatch_unmasked(&self, q: &[f64], k: usize, scratch: &mut Scratch) {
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
        Some(by_dim!(self.dim, const D => self.nearest::<D>(q, None), _ => return None))
    }

    /// `q` (`D` values, checked) scaled by the metric's `s_j`.
    #[inline(always)]
    pub(super) fn scaled<const D: usize>(&self, q: &[f64]) -> [f64; D] {
        let mut query: [f64; D] = q.try_into().expect("a checked query length");
        if let Some(scale) = &self.scale {
            scale_row(&mut query, scale);
        }
        query
    }

    /// The nearest point to `q` (`D` values, checked) by [`Nearest`], from the root or from
    /// `leaf`, the leaf `q` descends to; the tree is not empty.
    pub(super) fn nearest<const D: usize>(&self, q: &[f64], leaf: Option<u32>) -> Neighbor {
        let query = self.scaled::<D>(q);
        let mut run = Nearest {
            tree: self,
            query,
            factors: self.factors[..D].try_into().expect("D factors"),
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
        by_dim!(self.dim,
            const D => self.search(Fixed::<D>, q, k, mask, scratch),
            _ => self.search(Dynamic(self.dim), q, k, mask, scratch),
        )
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
}
