//! The tree against brute force, and its typed errors.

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

/// Checks `knn` against brute force; a `k` beyond the points must be refused, and is then
/// checked as `k = len`.
fn check(points: &[f64], dim: usize, w: Option<&[f64]>, queries: &[f64], k: usize) {
    let tree = KdTree::new(points, dim, w).unwrap();
    let mut scratch = Scratch::default();
    let none = vec![false; tree.len()];
    if k > tree.len() {
        let refused = tree.knn(&queries[..dim], k, &mut scratch);
        assert!(matches!(refused, Err(Error::InvalidArgument(_))));
    }
    let k = k.min(tree.len());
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
        let k = k.min(tree.len());
        let mut mask = UsedMask::new(&tree);
        let mut spent = vec![false; tree.len()];
        let mut scratch = Scratch::default();
        for q in queries.chunks_exact(dim) {
            let got = tree.knn_unused(q, k, &mask, &mut scratch).unwrap().to_vec();
            prop_assert_eq!(&got, &brute(&pts, dim, None, q, k, &spent));
            for n in got {
                mask.mark(&tree, n.index).unwrap();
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
    assert!(matches!(
        KdTree::new(&[], usize::MAX / 4, None),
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
    for len in [1, 16, 17, 100, 1000, 4097, 65_537, 200_003] {
        let pts: Vec<f64> = (0..len).map(|i| ((i * 7919) % 1009) as f64).collect();
        let tree = KdTree::new(&pts, 1, None).unwrap();
        let mut next = 0;
        tree.for_each_leaf(0, 0, len, &mut |leaf, lo, hi| {
            assert_eq!((leaf, lo), (next, boundary(len, leaf, tree.depth)));
            assert_eq!(hi, boundary(len, leaf + 1, tree.depth));
            assert!(hi > lo && hi - lo <= LEAF_SIZE);
            (lo..hi).for_each(|pos| assert_eq!(tree.leaf_span(pos), (leaf, lo, hi)));
            next += 1;
        });
        assert_eq!(next, 1 << tree.depth);
    }
}

#[test]
fn all_spent_returns_nothing() {
    let tree = KdTree::new(&[0.0, 1.0, 2.0], 1, None).unwrap();
    let mut mask = UsedMask::new(&tree);
    (0..3).for_each(|i| mask.mark(&tree, i).unwrap());
    let mut s = Scratch::default();
    assert!(
        tree.knn_unused(&[0.0], 1, &mask, &mut s)
            .unwrap()
            .is_empty()
    );
    assert!(mask.is_used(&tree, 1).unwrap());
}

/// Whether two trees are the same bit for bit: dimension, depth, nodes, blocks, index and
/// positions.
fn same_tree(a: &KdTree, b: &KdTree) -> bool {
    let bits = |t: &KdTree| -> Vec<u64> { t.points.iter().map(|v| v.to_bits()).collect() };
    let nodes = |t: &KdTree| -> Vec<(u64, u32, u32)> {
        (0..t.internal)
            .map(|i| t.split(i))
            .map(|n| (n.val.to_bits(), n.dim, n.mid))
            .collect()
    };
    (a.dim, a.depth, &a.index, &a.position) == (b.dim, b.depth, &b.index, &b.position)
        && bits(a) == bits(b)
        && nodes(a) == nodes(b)
}

/// Every row of a node's left child is `<=` its split value on its split dimension (scaled),
/// and every row of its right child `>=` it; every leaf's rows are in index order, each tree
/// row lies in the leaf `leaf_of` names, `position` inverts `index`, and the tree gives back
/// the points it was built from, bit for bit (`points`, every `point`).
fn check_layout(tree: &KdTree, given: &[f64]) {
    let (dim, len) = (tree.dim, tree.len());
    let row = |pos: usize, j: usize| {
        let leaf = tree.leaf_of(pos);
        let (block, c) = tree.block(leaf);
        tree.factors[j] * block[j * c + pos - boundary(len, leaf, tree.depth)]
    };
    for node in 0..tree.internal {
        let (split, (mut lo, mut hi)) = (tree.split(node), (node, node));
        while lo < tree.internal {
            (lo, hi) = (2 * lo + 1, 2 * hi + 2);
        }
        let first = boundary(len, lo - tree.internal, tree.depth);
        let last = boundary(len, hi - tree.internal + 1, tree.depth);
        let (sd, mid) = (split.dim as usize, split.mid as usize);
        assert!(
            (first..mid).all(|pos| row(pos, sd) <= split.val),
            "node {node}"
        );
        assert!(
            (mid..last).all(|pos| row(pos, sd) >= split.val),
            "node {node}"
        );
    }
    tree.for_each_leaf(0, 0, len, &mut |leaf, lo, hi| {
        assert!(tree.index[lo..hi].is_sorted());
        assert!((lo..hi).all(|pos| tree.leaf_of(pos) == leaf));
    });
    for (pos, &i) in tree.index.iter().enumerate() {
        assert_eq!(tree.position[i as usize] as usize, pos);
    }
    let bits = |v: &[f64]| -> Vec<u64> { v.iter().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&tree.points()), bits(given));
    let mut x = vec![0.0; dim];
    for i in (0..len).step_by(len / 97 + 1) {
        tree.point(i, &mut x).unwrap();
        assert_eq!(bits(&x), bits(&given[i * dim..i * dim + dim]));
    }
    assert!(tree.point(len, &mut x).is_err());
}

/// Builds the tree on a rayon pool of `threads` threads.
fn build_on(threads: usize, pts: &[f64], dim: usize, w: Option<&[f64]>) -> KdTree {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| KdTree::new(pts, dim, w).unwrap())
}

#[test]
fn parallel_builds_equal_the_serial_one_bit_for_bit() {
    // Sizes past the parallel threshold, odd and round; grid values give many ties.
    for (len, dim) in [(100_003, 3), (131_072, 2), (70_001, 7), (40_000, 9)] {
        let pts: Vec<f64> = (0..len * dim)
            .map(|i| ((i * 7919 + i / 3) % 4001) as f64 / 8.0 - 250.0)
            .collect();
        let w: Vec<f64> = (0..dim).map(|j| 0.5 + j as f64).collect();
        let serial = build_on(1, &pts, dim, Some(&w));
        check_layout(&serial, &pts);
        for threads in [2, 3, 8] {
            assert!(
                same_tree(&serial, &build_on(threads, &pts, dim, Some(&w))),
                "{len} x {dim}"
            );
        }
        let q: Vec<f64> = pts
            .iter()
            .step_by(997)
            .take(5 * dim)
            .map(|v| v + 0.1)
            .collect();
        check(&pts, dim, Some(&w), &q, 3);
    }
}

#[test]
fn large_trees_of_duplicates_and_few_values_keep_their_layout() {
    for (len, values) in [(50_000, 1), (50_001, 2), (65_537, 3), (33_333, 40)] {
        let pts: Vec<f64> = (0..len * 2).map(|i| ((i * 31) % values) as f64).collect();
        let tree = KdTree::new(&pts, 2, None).unwrap();
        check_layout(&tree, &pts);
        check(&pts, 2, None, &[0.0, 0.0, 0.5, 1.5, 7.0, -1.0], 4);
    }
    let sorted: Vec<f64> = (0..40_000).map(f64::from).collect();
    let reversed: Vec<f64> = sorted.iter().rev().copied().collect();
    for pts in [sorted, reversed] {
        let tree = KdTree::new(&pts, 1, None).unwrap();
        check_layout(&tree, &pts);
        check(&pts, 1, None, &[-3.0, 17.5, 39_999.0, 5e4], 2);
    }
}

/// The parts of `tree`, as a memory file stores them.
fn parts_of(tree: &KdTree) -> TreeParts {
    let (values, dims) = tree.splits();
    TreeParts {
        points: tree.leaf_points().to_vec(),
        index: tree.tree_index().to_vec(),
        values,
        dims,
    }
}

#[test]
fn trees_put_back_from_their_parts_are_the_same_tree() {
    // Empty, one leaf, past the parallel check threshold, weighted with a zero weight, wide.
    let cases: [(usize, usize, Option<Vec<f64>>); 6] = [
        (0, 3, None),
        (5, 2, None),
        (1_000, 3, Some(vec![1.0, 4.0, 0.25])),
        (70_001, 2, Some(vec![0.0, 2.0])),
        (333, 11, None),
        (4_096, 1, Some(vec![9.0])),
    ];
    for (len, dim, w) in cases {
        let pts: Vec<f64> = (0..len * dim)
            .map(|i| ((i * 7919 + i / 3) % 4001) as f64 / 8.0 - 250.0)
            .collect();
        let tree = KdTree::new(&pts, dim, w.as_deref()).unwrap();
        let back = KdTree::from_parts(parts_of(&tree), dim, w.as_deref()).unwrap();
        assert!(same_tree(&tree, &back), "{len} x {dim}");
        check_layout(&back, &pts);
    }
}

/// Parts that do not form an exact tree are refused, each with its reason; the untouched
/// parts are accepted (so that each refusal is the change's).
#[test]
fn parts_that_break_the_tree_are_refused() {
    let (len, dim) = (500, 2);
    let pts: Vec<f64> = (0..len * dim).map(|i| ((i * 37) % 101) as f64).collect();
    let tree = KdTree::new(&pts, dim, None).unwrap();
    let good = parts_of(&tree);
    assert!(KdTree::from_parts(good.clone(), dim, None).is_ok());
    let refused = |change: &dyn Fn(&mut TreeParts), why: &str| {
        let mut bad = good.clone();
        change(&mut bad);
        match KdTree::from_parts(bad, dim, None) {
            Err(e) => assert!(e.to_string().contains(why), "{why}: {e}"),
            Ok(_) => panic!("accepted: {why}"),
        }
    };
    refused(&|p| p.values[0] = 1e9, "does not separate");
    refused(&|p| p.values[0] = -1e9, "does not separate");
    refused(&|p| p.values[5] = f64::NAN, "does not separate");
    refused(&|p| p.dims[2] = dim as u32, "does not separate");
    refused(&|p| p.index.swap(0, 1), "not in index order");
    refused(&|p| p.index[0] = p.index[1], "twice or out of range");
    refused(&|p| p.index[3] = len as u32, "twice or out of range");
    refused(
        &|p| {
            p.values.pop();
        },
        "splits",
    );
    refused(&|p| p.points[7] = f64::INFINITY, "points");
    refused(&|p| p.points.truncate(len), "splits");
    // A point moved across its leaf's split: the bounds see it.
    let far = good.points.iter().fold(0.0f64, |a, &b| a.max(b)) + 1.0;
    refused(&|p| p.points[0] = far, "does not separate");
}
