//! Criterion benches of the DARE: the paper's pendulum at the goal (n = 3, m = 1, rank-2 A)
//! and a random system with n = 12, m = 4.

use criterion::{Criterion, criterion_group, criterion_main};
use mbilqr_core::dare::{Dare, DareOptions, solve_dare_matrices};
use mbilqr_core::dynamics::Dynamics;
use mbilqr_core::pendulum::Pendulum;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::hint::black_box;

/// The pendulum linearized at the upright goal [0, -1, 0], with the paper's Q and R.
fn pendulum_goal() -> [DMatrix<f64>; 4] {
    let (mut a, mut b) = (vec![0.0; 9], vec![0.0; 3]);
    let goal = [0.0, -1.0, 0.0, 0.0, -1.0, 0.0];
    Pendulum::default()
        .linearize(&goal, &[0.0], &mut a, &mut b)
        .unwrap();
    [
        DMatrix::from_row_slice(3, 3, &a),
        DMatrix::from_row_slice(3, 1, &b),
        DMatrix::from_diagonal(&DVector::from_vec(vec![10.0, 100.0, 1.0])),
        DMatrix::from_element(1, 1, 0.01),
    ]
}

/// A random system with some unstable modes and positive definite weights.
fn random_system(n: usize, m: usize) -> [DMatrix<f64>; 4] {
    let mut rng = StdRng::seed_from_u64(12);
    let mut gauss = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
    let a = gauss(n, n) * (1.8 / (n as f64).sqrt());
    let b = gauss(n, m);
    let lq = gauss(n, n);
    let lr = gauss(m, m);
    let q = &lq * lq.transpose() + DMatrix::identity(n, n) * 0.1;
    let r = &lr * lr.transpose() + DMatrix::identity(m, m) * 0.1;
    [a, b, q, r]
}

/// The DARE of nalgebra matrices with the default options.
fn solve_dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> mbilqr_core::Result<Dare> {
    solve_dare_matrices(a, b, q, r, &DareOptions::default())
}

fn bench_dare(c: &mut Criterion) {
    let mut group = c.benchmark_group("dare");
    for (name, [a, b, q, r]) in [
        ("pendulum_n3_m1", pendulum_goal()),
        ("random_n12_m4", random_system(12, 4)),
    ] {
        solve_dare(&a, &b, &q, &r).expect("the bench system is stabilizable");
        group.bench_function(name, |bench| {
            bench.iter(|| solve_dare(black_box(&a), black_box(&b), &q, &r).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_dare);
criterion_main!(benches);
