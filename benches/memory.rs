//! Criterion benches of the exemplar memory: the control step (k-NN query, gain apply, clip)
//! per dimension and size, the two-control step with the exact box-QP law beside the clip on
//! the same memory, batch throughput on 1 and 2 threads, and building a memory.
//!
//! Data are trajectory-shaped (random smooth curves, like iLQR solutions: `S` solutions of
//! `H` steps) unless named `uniform`; queries are exemplars perturbed by up to ±0.05, as a
//! closed-loop state near the stored solutions would be. Everything is seeded.
//!
//! The group `knn_vs_kiddo` times the bare exact 1-NN query of our tree against the `kiddo`
//! crate's `ImmutableKdTree` on the same points and queries (kiddo is a dev-dependency, used
//! only here, as the peer the issue names).
//!
//! The group `kdtree_dims` times the exact 1-NN query and a batch of 512 at d = 6, 8, 12 on
//! 40,000 trajectory-shaped points with non-uniform metric weights (the growth study's
//! `diag(Q) / max(diag(Q))` for a Q of 10, 100, 1 repeated), against a brute-force scan of
//! the same weighted distances in the same run.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mbilqr_core::controller::{Controller, ControllerOptions, Variant};
use mbilqr_core::kdtree::{KdTree, Scratch, squared_distance};
use mbilqr_core::memory::{Exemplars, Memory, Metadata};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// `solutions x steps` states of dimension `n` on random smooth curves
/// `x_j(t) = c_j + a_j sin(w_j t + p_j)`, or uniform in `[-3, 3]^n`.
fn states(n: usize, solutions: usize, steps: usize, uniform: bool, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n * solutions * steps);
    for _ in 0..solutions {
        let curve: Vec<[f64; 4]> = (0..n)
            .map(|_| {
                let c = rng.random_range(-1.5..1.5);
                let a = rng.random_range(0.3..1.5);
                [
                    c,
                    a,
                    rng.random_range(0.005..0.05),
                    rng.random_range(0.0..6.3),
                ]
            })
            .collect();
        for t in 0..steps {
            for [c, a, w, p] in &curve {
                let v = if uniform {
                    rng.random_range(-3.0..3.0)
                } else {
                    c + a * (w * t as f64 + p).sin()
                };
                out.push(v);
            }
        }
    }
    out
}

/// A memory with `m = 1`, random gains and the pendulum's bounds ±0.4.
fn memory(n: usize, solutions: usize, steps: usize, uniform: bool) -> Memory {
    let len = solutions * steps;
    let mut rng = StdRng::seed_from_u64(7);
    let mut random =
        |count: usize| -> Vec<f64> { (0..count).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let data = Exemplars {
        state_dim: n,
        control_dim: 1,
        states: states(n, solutions, steps, uniform, 42),
        controls: random(len),
        gains: random(len * n),
        ti_gains: Some(random(len * n)),
        ti_controls: None,
        values: None,
        ti_quu: None,
        solution_ids: (0..len as u32).map(|i| i / steps as u32).collect(),
        steps: (0..len as u32).map(|i| i % steps as u32).collect(),
    };
    let mut meta = Metadata::unbounded(n, 1).expect("small dimensions");
    meta.lower = vec![-0.4];
    meta.upper = vec![0.4];
    Memory::new(data, meta).expect("valid memory")
}

/// `count` queries: random exemplars moved by up to ±0.05 per coordinate.
fn queries(memory: &Memory, count: usize) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(3);
    let (n, states) = (memory.state_dim(), &memory.exemplars().states);
    let mut out = Vec::with_capacity(count * n);
    for _ in 0..count {
        let i = rng.random_range(0..memory.len());
        for v in &states[i * n..i * n + n] {
            out.push(v + rng.random_range(-0.05..0.05));
        }
    }
    out
}

/// The C-TI controller with `k = 1`.
fn controller(memory: Memory) -> Controller {
    let opts = ControllerOptions {
        variant: Variant::CTi,
        ..Default::default()
    };
    Controller::new(Arc::new(memory), opts).expect("non-empty memory")
}

/// A two-control memory (d = 6, `solutions x steps` exemplars) with random TI gains of the
/// scale of the arm's, bounds ±1 and SPD TI control Hessians `[[a, b], [b, c]]` (`a, c` in
/// [0.5, 2], `|b| < 0.45 min(a, c)`), with or without those Hessians.
fn memory_m2(solutions: usize, steps: usize, hessians: bool) -> Memory {
    let (n, m, len) = (6, 2, solutions * steps);
    let mut rng = StdRng::seed_from_u64(11);
    let mut data = Exemplars::new(
        n,
        m,
        states(n, solutions, steps, false, 42),
        (0..len * m).map(|_| rng.random_range(-0.9..0.9)).collect(),
        vec![0.0; len * m * n],
    );
    data.ti_gains = Some(
        (0..len * m * n)
            .map(|_| rng.random_range(-8.0..8.0))
            .collect(),
    );
    let blocks = (0..len).flat_map(|_| {
        let (a, c) = (rng.random_range(0.5..2.0), rng.random_range(0.5..2.0));
        let b = rng.random_range(-0.45..0.45) * f64::min(a, c);
        [a, b, b, c]
    });
    data.ti_quu = hessians.then(|| blocks.collect());
    let mut meta = Metadata::unbounded(n, m).expect("small dimensions");
    (meta.lower, meta.upper) = (vec![-1.0; m], vec![1.0; m]);
    Memory::new(data, meta).expect("valid memory")
}

/// One C-TI step of m = 2 (d = 6, N = 40,000) per iteration, cycling through 4096 queries: the
/// exact law (a box-QP where the proposal leaves the box, about half the queries here) and the
/// clip on the same exemplars.
fn control_step_m2(c: &mut Criterion) {
    let mut group = c.benchmark_group("control_step_m2_d6_N40k");
    for (name, hessians) in [("exact", true), ("clip", false)] {
        let ctrl = controller(memory_m2(200, 200, hessians));
        assert_eq!(ctrl.is_exact(), hessians);
        let qs = queries(ctrl.memory(), 4096);
        let (mut scratch, mut u, mut at) = (Scratch::default(), [0.0; 2], 0);
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                let x = &qs[at * 6..at * 6 + 6];
                at = (at + 1) % 4096;
                ctrl.control(black_box(x), &mut u, &mut scratch)
                    .expect("valid query");
                black_box(u[0])
            })
        });
    }
    group.finish();
}

/// One control step per iteration, cycling through 4096 queries.
fn control_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("control_step");
    let cases = [
        ("d3_N40k", 3, 200, 200, false),
        ("d3_N40k_uniform", 3, 200, 200, true),
        ("d3_N1M", 3, 5000, 200, false),
        ("d6_N400k", 6, 2000, 200, false),
    ];
    for (name, n, solutions, steps, uniform) in cases {
        let ctrl = controller(memory(n, solutions, steps, uniform));
        let qs = queries(ctrl.memory(), 4096);
        let (mut scratch, mut u, mut at) = (Scratch::default(), [0.0], 0);
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                let x = &qs[at * n..at * n + n];
                at = (at + 1) % 4096;
                ctrl.control(black_box(x), &mut u, &mut scratch)
                    .expect("valid query");
                black_box(u[0])
            })
        });
    }
    group.finish();
}

/// `Controller::batch` over 65,536 states on rayon pools of 1 and 2 threads.
fn batch(c: &mut Criterion) {
    let mut group = c.benchmark_group("batch_d3_N40k");
    let ctrl = controller(memory(3, 200, 200, false));
    let qs = queries(ctrl.memory(), 65_536);
    let mut us = vec![0.0; 65_536];
    group.throughput(Throughput::Elements(65_536));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        group.bench_function(BenchmarkId::new("threads", threads), |b| {
            b.iter(|| {
                pool.install(|| ctrl.batch(black_box(&qs), &mut us))
                    .expect("valid batch")
            })
        });
    }
    group.finish();
}

/// The bare exact 1-NN query, ours against kiddo's `ImmutableKdTree`, d = 3.
fn knn_vs_kiddo(c: &mut Criterion) {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    let mut group = c.benchmark_group("knn_vs_kiddo_d3");
    for (name, solutions) in [("N40k", 200), ("N1M", 5000)] {
        let mem = memory(3, solutions, 200, false);
        let points: Vec<[f64; 3]> = mem
            .exemplars()
            .states
            .chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        let peer: ImmutableKdTree<f64, 3> =
            ImmutableKdTree::new_from_slice(&points).expect("kiddo tree");
        let qs: Vec<[f64; 3]> = queries(&mem, 4096)
            .chunks_exact(3)
            .map(|q| [q[0], q[1], q[2]])
            .collect();
        let (mut scratch, mut at) = (Scratch::default(), 0);
        group.bench_function(BenchmarkId::new("mbilqr", name), |b| {
            b.iter(|| {
                at = (at + 1) % 4096;
                black_box(
                    mem.tree()
                        .knn(black_box(&qs[at]), 1, &mut scratch)
                        .expect("query")[0]
                        .index,
                )
            })
        });
        group.bench_function(BenchmarkId::new("kiddo", name), |b| {
            b.iter(|| {
                at = (at + 1) % 4096;
                black_box(
                    peer.query(black_box(&qs[at]))
                        .nearest_one::<SquaredEuclidean<f64>>()
                        .execute()
                        .item,
                )
            })
        });
    }
    group.finish();
}

/// The weights `diag(Q) / max(diag(Q))` of `Q = diag(10, 100, 1, 10, 100, 1, ...)`.
fn q_weights(d: usize) -> Vec<f64> {
    (0..d).map(|j| [0.1, 1.0, 0.01][j % 3]).collect()
}

/// The nearest row of the scaled `points` to the scaled query `q` by a full scan (ties to
/// the lower index, as the tree's).
fn brute_nearest(points: &[f64], d: usize, q: &[f64]) -> (u32, f64) {
    let mut best = (0, f64::INFINITY);
    for (i, p) in points.chunks_exact(d).enumerate() {
        let d2 = squared_distance(q, p);
        if d2 < best.1 {
            best = (i as u32, d2);
        }
    }
    best
}

/// Exact 1-NN at d = 6, 8, 12 with weights: the tree against a brute-force scan, one query
/// and a batch of 512 (one thread).
fn kdtree_dims(c: &mut Criterion) {
    let mut group = c.benchmark_group("kdtree_dims_N40k");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for d in [6, 8, 12] {
        let points = states(d, 200, 200, false, 42);
        let w = q_weights(d);
        let tree = KdTree::new(&points, d, Some(&w)).expect("finite points");
        let s: Vec<f64> = w.iter().map(|v| v.sqrt()).collect();
        let scale = |x: &[f64]| -> Vec<f64> {
            x.iter().zip(s.iter().cycle()).map(|(v, s)| v * s).collect()
        };
        let scaled = scale(&points);
        let mut rng = StdRng::seed_from_u64(3);
        let qs: Vec<f64> = (0..4096)
            .flat_map(|_| {
                let i = rng.random_range(0..points.len() / d);
                (0..d)
                    .map(|j| points[i * d + j] + rng.random_range(-0.05..0.05))
                    .collect::<Vec<_>>()
            })
            .collect();
        let scaled_qs = scale(&qs);
        let mut scratch = Scratch::default();
        for (i, q) in qs.chunks_exact(d).take(64).enumerate() {
            let found = tree.knn(q, 1, &mut scratch).expect("query")[0];
            let brute = brute_nearest(&scaled, d, &scaled_qs[i * d..(i + 1) * d]);
            assert_eq!(found.index, brute.0, "the tree is exact");
        }
        let mut at = 0;
        group.bench_function(BenchmarkId::new("step_tree", d), |b| {
            b.iter(|| {
                at = (at + 1) % 4096;
                black_box(
                    tree.knn(black_box(&qs[at * d..(at + 1) * d]), 1, &mut scratch)
                        .expect("query")[0]
                        .index,
                )
            })
        });
        group.bench_function(BenchmarkId::new("step_brute", d), |b| {
            b.iter(|| {
                at = (at + 1) % 4096;
                black_box(brute_nearest(
                    &scaled,
                    d,
                    black_box(&scaled_qs[at * d..(at + 1) * d]),
                ))
            })
        });
        let rows = 512;
        let (mut index, mut dist) = (vec![0u32; rows], vec![0.0; rows]);
        group.bench_function(BenchmarkId::new("batch512_tree", d), |b| {
            b.iter(|| {
                pool.install(|| {
                    tree.knn_batch(black_box(&qs[..rows * d]), 1, &mut index, &mut dist)
                })
                .expect("valid batch")
            })
        });
        group.bench_function(BenchmarkId::new("batch512_brute", d), |b| {
            b.iter(|| {
                for (slot, q) in index.iter_mut().zip(scaled_qs[..rows * d].chunks_exact(d)) {
                    *slot = brute_nearest(&scaled, d, q).0;
                }
                black_box(index[rows - 1])
            })
        });
    }
    group.finish();
}

/// `Memory::new` (validation and k-d tree) for 1,000,000 exemplars, d = 3.
fn build(c: &mut Criterion) {
    let mut group = c.benchmark_group("build");
    group.sample_size(10);
    let (data, meta) = memory(3, 5000, 200, false).into_parts();
    group.bench_function("d3_N1M", |b| {
        b.iter_batched(
            || (data.clone(), meta.clone()),
            |(d, m)| Memory::new(d, m).expect("valid memory"),
            criterion::BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = control_step, control_step_m2, batch, knn_vs_kiddo, build, kdtree_dims
}
criterion_main!(benches);
