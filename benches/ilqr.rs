//! Criterion benches of iLQR on the analytic pendulum at H = 200: the backward pass alone, and
//! a whole solve forced to run 100 iterations (reported per iteration as throughput).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mbilqr_core::backward::{BackwardPass, Gains, PassInputs};
use mbilqr_core::cost::{QuadraticCost, StageDerivatives};
use mbilqr_core::dynamics::Dynamics;
use mbilqr_core::ilqr::{Ilqr, IlqrOptions};
use mbilqr_core::pendulum::Pendulum;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::hint::black_box;

const H: usize = 200;

fn paper_cost() -> QuadraticCost {
    QuadraticCost::new(
        &[10.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1.0],
        &[0.01],
        &[10.0, 0.0, 0.0, 0.0, 1000.0, 0.0, 0.0, 0.0, 1000.0],
        vec![0.0, -1.0, 0.0],
        None,
    )
    .unwrap()
}

/// A start state and random initial controls, as the paper samples them.
fn start(seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let th: f64 = rng.random_range(-1.5..1.5);
    let x0 = vec![th.sin(), th.cos(), rng.random_range(-3.0..3.0)];
    (x0, (0..H).map(|_| rng.random_range(-0.4..0.4)).collect())
}

fn bench_backward(c: &mut Criterion) {
    let (x0, us) = start(1);
    let mut pendulum = Pendulum::default();
    let mut xs = vec![0.0; 3 * (H + 1)];
    pendulum.rollout(&x0, &us, &mut xs).unwrap();
    let (mut a, mut b) = (vec![0.0; 9 * H], vec![0.0; 3 * H]);
    pendulum.linearize(&xs, &us, &mut a, &mut b).unwrap();
    let cost = paper_cost();
    let mut derivs = StageDerivatives::zeros(H, 3, 1).unwrap();
    cost.stage_derivatives(&xs, &us, &mut derivs).unwrap();
    let (vx, vxx) = cost.terminal(&xs[3 * H..]).unwrap();
    let inputs = PassInputs {
        a: &a,
        b: &b,
        derivs: &derivs,
        vx_final: &vx,
        vxx_final: &vxx,
        us: &us,
        lower: &[-0.4],
        upper: &[0.4],
    };
    let mut pass = BackwardPass::new(3, 1).unwrap();
    let mut gains = Gains::zeros(H, 3, 1).unwrap();
    c.bench_function("backward_pass/H200_n3_m1", |bench| {
        bench.iter(|| {
            gains.kff.fill(0.0);
            pass.run(black_box(&inputs), 1e-6, &mut gains).unwrap()
        })
    });
}

fn bench_solve(c: &mut Criterion) {
    let (x0, us) = start(3);
    let forced = IlqrOptions {
        tol: 0.0,
        grad_tol: 0.0,
        ..IlqrOptions::default()
    };
    let problem = Ilqr::new(paper_cost(), Some(vec![-0.4]), Some(vec![0.4]), forced).unwrap();
    let iterations = problem
        .solve(&mut Pendulum::default(), &x0, &us, false)
        .unwrap()
        .iterations;
    let mut group = c.benchmark_group("ilqr_pendulum_H200");
    group.throughput(Throughput::Elements(iterations as u64));
    group.bench_function(format!("solve_{iterations}_iterations"), |bench| {
        bench.iter(|| {
            problem
                .solve(&mut Pendulum::default(), black_box(&x0), &us, false)
                .unwrap()
        })
    });
    let paper = Ilqr::new(
        paper_cost(),
        Some(vec![-0.4]),
        Some(vec![0.4]),
        IlqrOptions::default(),
    )
    .unwrap();
    group.throughput(Throughput::Elements(1));
    group.bench_function("solve_default_tolerances_with_ti_gains", |bench| {
        bench.iter(|| {
            paper
                .solve(&mut Pendulum::default(), black_box(&x0), &us, true)
                .unwrap()
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_backward, bench_solve
}
criterion_main!(benches);
