//! Swing up the paper's torque-limited pendulum with iLQR from random starts, using
//! `mbilqr-core` as a plain Rust library:
//!
//! ```sh
//! cargo run --release -p mbilqr-core --example swing_up -- 20
//! ```

use mbilqr_core::cost::QuadraticCost;
use mbilqr_core::ilqr::{Ilqr, IlqrOptions};
use mbilqr_core::pendulum::Pendulum;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::time::Instant;

fn main() -> mbilqr_core::Result<()> {
    let trials: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20);
    let cost = QuadraticCost::new(
        &[10.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1.0],
        &[0.01],
        &[10.0, 0.0, 0.0, 0.0, 1000.0, 0.0, 0.0, 0.0, 1000.0],
        vec![0.0, -1.0, 0.0],
        None,
    )?;
    let solver = Ilqr::new(
        cost,
        Some(vec![-0.4]),
        Some(vec![0.4]),
        IlqrOptions::default(),
    )?;
    let mut rng = StdRng::seed_from_u64(0);
    let (mut kept, mut iterations) = (0, 0);
    let start = Instant::now();
    for _ in 0..trials {
        let th: f64 = rng.random_range(-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2);
        let x0 = [th.sin(), th.cos(), rng.random_range(-3.0..3.0)];
        let u0: Vec<f64> = (0..200).map(|_| rng.random_range(-0.4..0.4)).collect();
        let sol = solver.solve(&mut Pendulum::default(), &x0, &u0, true)?;
        kept += usize::from(sol.terminal_distance <= 0.2);
        iterations += sol.iterations;
    }
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "{kept}/{trials} swing-ups within 0.2 of the goal; {:.2} ms per solve, {:.1} us per iteration",
        1e3 * seconds / trials as f64,
        1e6 * seconds / iterations as f64
    );
    Ok(())
}
