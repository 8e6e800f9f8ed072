//! Criterion benches of the crossover between the hand-written dense kernels and `faer`'s:
//! the DARE and one backward pass (H = 200 steps) at n = 4, 8, 12, 16, 24, 32 and
//! m = 1, 2, 4, 8 (m <= n), each with [`Kernels::HandWritten`] and [`Kernels::Faer`] in the
//! same run, and the targets with the default [`Kernels::Auto`]: the DARE at n = 30,
//! m = 8 and the backward pass at n = 30, m = 8, H = 200.
//!
//! `MBILQR_CROSSOVER_N` and `MBILQR_CROSSOVER_M` (comma-separated) restrict the grid, e.g.
//! `MBILQR_CROSSOVER_N=12,16 cargo bench --bench crossover`. Everything is seeded.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use mbilqr_core::dare::{DareOptions, solve_dare_matrices};
use mbilqr_core::{BackwardPass, Gains, Kernels, PassInputs, StageDerivatives};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng, rngs::StdRng};

/// The horizon of the backward-pass benches.
const HORIZON: usize = 200;

/// The grid's values of one dimension: the environment variable `var` if set, else `default`.
fn grid(var: &str, default: &[usize]) -> Vec<usize> {
    match std::env::var(var) {
        Ok(list) => list
            .split(',')
            .map(|v| v.trim().parse().expect("a comma-separated list of sizes"))
            .collect(),
        Err(_) => default.to_vec(),
    }
}

/// The `(n, m)` pairs of the grid, `m <= n`.
fn pairs() -> Vec<(usize, usize)> {
    let ns = grid("MBILQR_CROSSOVER_N", &[4, 8, 12, 16, 24, 32]);
    let ms = grid("MBILQR_CROSSOVER_M", &[1, 2, 4, 8]);
    ns.iter()
        .flat_map(|&n| ms.iter().filter(move |&&m| m <= n).map(move |&m| (n, m)))
        .collect()
}

/// `count` uniform values in `[-1, 1)`.
fn uniform(rng: &mut StdRng, count: usize) -> Vec<f64> {
    (0..count).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// A random DARE with some unstable modes and positive definite weights (seeded by n, m).
fn dare_system(n: usize, m: usize) -> [DMatrix<f64>; 4] {
    let mut rng = StdRng::seed_from_u64(1000 * n as u64 + m as u64);
    let mut gauss = |r: usize, c: usize| DMatrix::from_row_slice(r, c, &uniform(&mut rng, r * c));
    let a = gauss(n, n) * (1.8 / (n as f64).sqrt());
    let b = gauss(n, m);
    let (lq, lr) = (gauss(n, n), gauss(m, m));
    let q = &lq * lq.transpose() + DMatrix::identity(n, n) * 0.1;
    let r = &lr * lr.transpose() + DMatrix::identity(m, m) * 0.1;
    [a, b, q, r]
}

/// The inputs of a random H-step backward pass: stable `A_k` (`0.5 I` plus a random part of
/// spectral radius about 0.4), `B_k`, diagonal `l_xx`, `l_uu`, and bounds `±1` around zero
/// nominal controls, so that some steps clamp.
struct PassProblem {
    a: Vec<f64>,
    b: Vec<f64>,
    d: StageDerivatives,
    vx: Vec<f64>,
    vxx: Vec<f64>,
    us: Vec<f64>,
    bounds: [Vec<f64>; 2],
}

impl PassProblem {
    fn new(n: usize, m: usize, h: usize) -> Self {
        let mut rng = StdRng::seed_from_u64(7000 * n as u64 + m as u64);
        let scale = 0.4 / (n as f64 / 3.0).sqrt();
        let mut a = uniform(&mut rng, h * n * n);
        a.iter_mut().enumerate().for_each(|(i, v)| {
            *v = scale * *v
                + if (i % (n * n)).is_multiple_of(n + 1) {
                    0.5
                } else {
                    0.0
                }
        });
        let b = uniform(&mut rng, h * n * m);
        let mut d = StageDerivatives::zeros(h, n, m).expect("small sizes");
        d.lx = uniform(&mut rng, h * n);
        d.lu = uniform(&mut rng, h * m);
        for k in 0..h {
            (0..n).for_each(|i| d.lxx[k * n * n + i * n + i] = 1.0);
            (0..m).for_each(|i| d.luu[k * m * m + i * m + i] = 0.1);
        }
        let vxx = (0..n * n)
            .map(|i| f64::from(u8::from(i.is_multiple_of(n + 1))))
            .collect();
        Self {
            a,
            b,
            d,
            vx: uniform(&mut rng, n),
            vxx,
            us: vec![0.0; h * m],
            bounds: [vec![-1.0; m], vec![1.0; m]],
        }
    }

    fn inputs(&self) -> PassInputs<'_> {
        PassInputs {
            a: &self.a,
            b: &self.b,
            derivs: &self.d,
            vx_final: &self.vx,
            vxx_final: &self.vxx,
            us: &self.us,
            lower: &self.bounds[0],
            upper: &self.bounds[1],
        }
    }
}

/// The kernels compared at every grid point.
const FAMILIES: [(&str, Kernels); 2] = [("hand", Kernels::HandWritten), ("faer", Kernels::Faer)];

/// The DARE over the grid, both kernel families, and the n = 30, m = 8 target with `Auto`.
fn dare(c: &mut Criterion) {
    let mut group = c.benchmark_group("crossover_dare");
    let mut cases: Vec<(String, usize, usize, Kernels)> = pairs()
        .into_iter()
        .flat_map(|(n, m)| FAMILIES.map(|(name, k)| (format!("{name}/n{n}_m{m}"), n, m, k)))
        .collect();
    cases.push(("auto/n30_m8".into(), 30, 8, Kernels::Auto));
    for (id, n, m, kernels) in cases {
        let [a, b, q, r] = dare_system(n, m);
        let options = DareOptions {
            kernels,
            ..DareOptions::default()
        };
        solve_dare_matrices(&a, &b, &q, &r, &options).expect("the bench system is stabilizable");
        group.bench_function(BenchmarkId::from_parameter(id), |bench| {
            bench.iter(|| solve_dare_matrices(black_box(&a), &b, &q, &r, &options).unwrap())
        });
    }
    group.finish();
}

/// One backward pass (H = 200) over the grid, both kernel families, and the n = 30, m = 8
/// target with `Auto`.
fn backward(c: &mut Criterion) {
    let mut group = c.benchmark_group("crossover_backward_h200");
    let mut cases: Vec<(String, usize, usize, Kernels)> = pairs()
        .into_iter()
        .flat_map(|(n, m)| FAMILIES.map(|(name, k)| (format!("{name}/n{n}_m{m}"), n, m, k)))
        .collect();
    cases.push(("auto/n30_m8".into(), 30, 8, Kernels::Auto));
    for (id, n, m, kernels) in cases {
        let problem = PassProblem::new(n, m, HORIZON);
        let inputs = problem.inputs();
        let mut pass = BackwardPass::with_kernels(n, m, kernels).expect("small sizes");
        let mut out = Gains::zeros(HORIZON, n, m).expect("small sizes");
        pass.run(&inputs, 1e-6, &mut out)
            .expect("a positive definite Q_uu");
        group.bench_function(BenchmarkId::from_parameter(id), |bench| {
            bench.iter(|| {
                out.kff.fill(0.0);
                pass.run(black_box(&inputs), 1e-6, &mut out).unwrap();
                black_box(out.dv)
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1200));
    targets = dare, backward
}
criterion_main!(benches);
