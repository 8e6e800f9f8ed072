//! The leaf-ordered batch path (see the module docs of [`crate::kdtree`]).

use rayon::prelude::*;

use super::{
    BATCH_BLOCK, BATCH_MIN, BLOCK_ROWS_PER_LEAF, DESCENT_LANES, Error, KdTree, Neighbor,
    ORDER_DEPTH, Result, Scratch, ensure_finite,
};

impl KdTree {
    /// The `k` nearest points of every row of `queries` (`B x dim`), in parallel on the
    /// current rayon pool: row `b` of `index` and `dist` (`B x k`) holds the original indices
    /// and the distances `d = sqrt(d²)` in the order of [`KdTree::knn`].
    ///
    /// Errors: as [`KdTree::knn`] (every row is checked before any is searched, `k > len`
    /// included), and output lengths other than `B k` ([`Error::Shape`]).
    pub fn knn_batch(
        &self,
        queries: &[f64],
        k: usize,
        index: &mut [u32],
        dist: &mut [f64],
    ) -> Result<()> {
        self.check_query(&vec![0.0; self.dim], k)?;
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
                return check_distances(dist);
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
        check_distances(dist)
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
        by_dim!(self.dim,
            const D => self.nearest_blocks::<D, T, F>(queries, width, out, f),
            _ => return false,
        );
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
    pub(super) fn block_rows(&self) -> usize {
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

/// Checks the distances of a batch: one that overflowed to `inf` would be a tie won by the
/// lowest index ([`Error::NonFinite`]).
fn check_distances(dist: &[f64]) -> Result<()> {
    match dist.iter().position(|d| !d.is_finite()) {
        Some(i) => Err(Error::NonFinite(format!(
            "the distance of query neighbour {i} (it overflows)"
        ))),
        None => Ok(()),
    }
}
