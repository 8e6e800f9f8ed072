//! Which rows a search may return: every row ([`NoMask`]) or the unspent ones ([`UsedMask`]).

use super::{Error, KdTree, Result};

/// Which rows a search may return.
pub(super) trait Mask {
    /// True when every row of leaf `leaf` is excluded.
    fn leaf_spent(&self, leaf: usize) -> bool;
    /// True when the row at tree position `pos` is excluded.
    fn spent(&self, pos: usize) -> bool;
}

/// Every row may be returned.
pub(super) struct NoMask;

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
///
/// Once the point 1 is spent, the nearest unused point to 1.2 is 0 (`d² = 1.44`), not 5:
///
/// ```
/// use mbilqr_core::{KdTree, Scratch, UsedMask};
/// let tree = KdTree::new(&[0.0, 1.0, 5.0], 1, None).unwrap();
/// let (mut mask, mut scratch) = (UsedMask::new(&tree), Scratch::default());
/// assert_eq!(tree.knn_unused(&[1.2], 1, &mask, &mut scratch).unwrap()[0].index, 1);
/// mask.mark(&tree, 1).unwrap();
/// let found = tree.knn_unused(&[1.2], 1, &mask, &mut scratch).unwrap()[0];
/// assert_eq!((found.index, mask.is_used(&tree, 1).unwrap(), mask.n_used()), (0, true, 1));
/// assert!((found.dist2 - 1.44).abs() < 1e-15 && mask.mark(&tree, 3).is_err());
/// ```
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
            used: Vec::new(),
            leaf_left: Vec::new(),
            n_used: 0,
        };
        mask.reset(tree);
        mask
    }

    /// Clears every mark, `used_i = false` for all `i`, and makes this the mask of `tree`.
    pub fn reset(&mut self, tree: &KdTree) {
        self.used.clear();
        self.used.resize(tree.len(), false);
        self.n_used = 0;
        self.leaf_left = vec![0; 1 << tree.depth];
        tree.for_each_leaf(0, 0, tree.len(), &mut |leaf, lo, hi| {
            self.leaf_left[leaf] = (hi - lo) as u32;
        });
    }

    /// Marks the exemplar with original index `index` as spent (a no-op if it already is).
    ///
    /// Errors: as [`UsedMask::is_used`].
    pub fn mark(&mut self, tree: &KdTree, index: u32) -> Result<()> {
        let pos = self.position(tree, index)?;
        if !self.used[pos] {
            self.used[pos] = true;
            self.n_used += 1;
            self.leaf_left[tree.leaf_of(pos)] -= 1;
        }
        Ok(())
    }

    /// Whether the exemplar with original index `index` is spent.
    ///
    /// Errors: `index >= len` ([`Error::InvalidArgument`]), or a mask made for a tree of
    /// another size ([`Error::Shape`]).
    pub fn is_used(&self, tree: &KdTree, index: u32) -> Result<bool> {
        Ok(self.used[self.position(tree, index)?])
    }

    /// The number of spent exemplars.
    pub fn n_used(&self) -> usize {
        self.n_used
    }

    /// [`Error::Shape`] unless this mask was made for a tree of the size and depth of `tree`.
    pub(super) fn check_fits(&self, tree: &KdTree) -> Result<()> {
        if self.used.len() == tree.len() && self.leaf_left.len() == 1 << tree.depth {
            Ok(())
        } else {
            Err(Error::Shape(format!(
                "a mask of {} exemplars does not fit a tree of {}",
                self.used.len(),
                tree.len()
            )))
        }
    }

    /// The tree row of exemplar `index`, after checking it and the mask.
    fn position(&self, tree: &KdTree, index: u32) -> Result<usize> {
        self.check_fits(tree)?;
        match tree.position.get(index as usize) {
            Some(&pos) => Ok(pos as usize),
            None => Err(Error::InvalidArgument(format!(
                "index {index} out of range for {} exemplars",
                tree.len()
            ))),
        }
    }
}
