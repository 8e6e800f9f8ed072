//! The tree taken apart and put back: what a memory file stores of it (format version 5),
//! so that loading checks a tree in `O(N dim)` instead of building one.
//!
//! The parts are the leaf blocks (`N x dim` values in the layout of the module docs), the
//! original index of each tree row (`N`), and the split value and dimension of each of the
//! `2^depth - 1` internal nodes, in the implicit order; the depth and every boundary follow
//! from `N`. [`KdTree::from_parts`] accepts them only if they form a tree whose searches are
//! exact: the index is a permutation, each leaf's rows are in index order, and every scaled
//! value of a node's left child is `<=` its split value, which is `<=` every scaled value of
//! its right child. Bounds are checked, not points: with `s_j >= 0`, `s_j max p_j` is the
//! largest scaled value (rounding is monotone), so comparing a child's box with the split is
//! comparing every one of its points.

use super::build::{check_points, check_spread, tree_depth};
use super::{Error, KdTree, Result};

/// The fewest rows of a subtree whose two children are checked in parallel.
const PAR_ROWS: usize = 1 << 15;

/// The parts of a tree (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TreeParts {
    /// The leaf blocks, `N x dim` values.
    pub points: Vec<f64>,
    /// The original index of each tree row (`N`).
    pub index: Vec<u32>,
    /// The split value `s_j p_j` of each internal node (`2^depth - 1`).
    pub values: Vec<f64>,
    /// The split dimension of each internal node (`2^depth - 1`).
    pub dims: Vec<u32>,
}

/// The number of internal nodes of the tree over `len` points, `2^depth - 1`.
pub(crate) fn internal_nodes(len: usize) -> usize {
    (1usize << tree_depth(len)) - 1
}

/// The smallest and largest unscaled value of each dimension over some rows.
struct Bounds {
    min: Vec<f64>,
    max: Vec<f64>,
}

impl KdTree {
    /// The leaf blocks, `len x dim` values, without the zero tail.
    pub(crate) fn leaf_points(&self) -> &[f64] {
        &self.points[..self.len() * self.dim]
    }

    /// The original index of each tree row.
    pub(crate) fn tree_index(&self) -> &[u32] {
        &self.index
    }

    /// The split values and dimensions of the internal nodes, in the implicit order.
    pub(crate) fn splits(&self) -> (Vec<f64>, Vec<u32>) {
        (0..self.internal)
            .map(|i| self.split(i))
            .map(|n| (n.val, n.dim))
            .unzip()
    }

    /// The tree of `parts` over points of dimension `dim` with the weights `w` of
    /// [`KdTree::from_rows`], after the checks of the module docs.
    ///
    /// Errors: those of [`KdTree::from_rows`] for the points and weights; counts that do not
    /// match `N` ([`Error::Shape`]); an index that is not a permutation, a leaf out of index
    /// order, a split dimension `>= dim` or a non-finite split value, and a split that does
    /// not separate its children ([`Error::InvalidArgument`]).
    pub(crate) fn from_parts(parts: TreeParts, dim: usize, w: Option<&[f64]>) -> Result<Self> {
        let (len, scale, factors) = check_points(&parts.points, dim, w)?;
        let internal = internal_nodes(len);
        if parts.index.len() != len
            || parts.values.len() != internal
            || parts.dims.len() != internal
        {
            return Err(Error::Shape(format!(
                "a tree of {len} points has {len} indices and {internal} splits, not {} and {}/{}",
                parts.index.len(),
                parts.values.len(),
                parts.dims.len()
            )));
        }
        check_permutation(&parts.index)?;
        let tree = Self::assemble(
            dim,
            tree_depth(len),
            (scale, factors),
            parts.points,
            parts.index,
            (parts.values, parts.dims),
        );
        if len > 0 {
            let root = tree.check_subtree(0, 0, len)?;
            check_spread(&root.min, &root.max, &tree.factors)?;
        }
        Ok(tree)
    }

    /// The bounds of the subtree of `node` (tree rows `lo..hi`) after checking its splits
    /// and its leaves' index order, its children in parallel from [`PAR_ROWS`] rows.
    fn check_subtree(&self, node: usize, lo: usize, hi: usize) -> Result<Bounds> {
        if node >= self.internal {
            return self.check_leaf(lo, hi);
        }
        let split = self.split(node);
        let mid = split.mid as usize;
        let (left, right) = match hi - lo >= PAR_ROWS {
            true => rayon::join(
                || self.check_subtree(2 * node + 1, lo, mid),
                || self.check_subtree(2 * node + 2, mid, hi),
            ),
            false => (
                self.check_subtree(2 * node + 1, lo, mid),
                self.check_subtree(2 * node + 2, mid, hi),
            ),
        };
        let (mut left, right) = (left?, right?);
        let (sd, val) = (split.dim as usize, split.val);
        let separates = sd < self.dim
            && val.is_finite()
            && (left.max[sd] < left.min[sd] || self.factors[sd] * left.max[sd] <= val)
            && (right.max[sd] < right.min[sd] || val <= self.factors[sd] * right.min[sd]);
        if !separates {
            return Err(Error::InvalidArgument(format!(
                "split {node} (dimension {sd}, value {val:e}) does not separate its children"
            )));
        }
        for j in 0..self.dim {
            left.min[j] = left.min[j].min(right.min[j]);
            left.max[j] = left.max[j].max(right.max[j]);
        }
        Ok(left)
    }

    /// The bounds of the leaf of tree rows `lo..hi`, after checking that its rows are in
    /// index order.
    fn check_leaf(&self, lo: usize, hi: usize) -> Result<Bounds> {
        if !self.index[lo..hi].is_sorted_by(|a, b| a < b) {
            return Err(Error::InvalidArgument(format!(
                "the leaf of tree rows {lo}..{hi} is not in index order"
            )));
        }
        let (c, block) = (hi - lo, &self.points[lo * self.dim..hi * self.dim]);
        let mut bounds = Bounds {
            min: vec![f64::INFINITY; self.dim],
            max: vec![f64::NEG_INFINITY; self.dim],
        };
        for (j, column) in block.chunks_exact(c.max(1)).enumerate().take(self.dim) {
            for &v in column {
                bounds.min[j] = bounds.min[j].min(v);
                bounds.max[j] = bounds.max[j].max(v);
            }
        }
        Ok(bounds)
    }
}

/// Checks that `index` holds every one of `0..len` once ([`Error::InvalidArgument`]).
fn check_permutation(index: &[u32]) -> Result<()> {
    let mut seen = vec![false; index.len()];
    for &i in index {
        match seen.get_mut(i as usize) {
            Some(s) if !*s => *s = true,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "the tree's index of {} rows holds {i} twice or out of range",
                    index.len()
                )));
            }
        }
    }
    Ok(())
}
