//! iLQR on the analytic pendulum with the paper's costs, dt = 0.02 and H = 200: from random
//! starts and random initial controls, a good share of solutions swing up to within 0.2.

use mbilqr_core::cost::QuadraticCost;
use mbilqr_core::dynamics::Dynamics;
use mbilqr_core::ilqr::{ForwardPass, Ilqr, IlqrOptions};
use mbilqr_core::pendulum::Pendulum;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn paper_problem(forward: ForwardPass) -> Ilqr {
    let cost = QuadraticCost::new(
        &[10.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1.0],
        &[0.01],
        &[10.0, 0.0, 0.0, 0.0, 1000.0, 0.0, 0.0, 0.0, 1000.0],
        vec![0.0, -1.0, 0.0],
        None,
    )
    .unwrap();
    let options = IlqrOptions {
        forward,
        ..IlqrOptions::default()
    };
    Ilqr::new(cost, Some(vec![-0.4]), Some(vec![0.4]), options).unwrap()
}

/// Solves from `trials` random starts; returns the share within 0.2 of the goal.
fn success_share(forward: ForwardPass, trials: usize, seed: u64) -> f64 {
    let problem = paper_problem(forward);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut kept = 0;
    for _ in 0..trials {
        let th: f64 = rng.random_range(-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2);
        let thd: f64 = rng.random_range(-3.0..3.0);
        let u0: Vec<f64> = (0..200).map(|_| rng.random_range(-0.4..0.4)).collect();
        let mut pendulum = Pendulum::default();
        let sol = problem
            .solve(&mut pendulum, &[th.sin(), th.cos(), thd], &u0, true)
            .unwrap();
        assert!(
            sol.cost_history.windows(2).all(|w| w[1] <= w[0]),
            "the cost increased"
        );
        assert!(sol.us.iter().all(|u| u.abs() <= 0.4));
        let mut replay = vec![0.0; 3 * 201];
        pendulum
            .rollout(&sol.xs[..3], &sol.us, &mut replay)
            .unwrap();
        assert_eq!(
            replay, sol.xs,
            "the solution is not a rollout of its controls"
        );
        if sol.terminal_distance <= 0.2 {
            kept += 1;
        }
    }
    kept as f64 / trials as f64
}

#[test]
fn random_starts_swing_up_with_the_papers_costs() {
    let trials = 60;
    let closed = success_share(ForwardPass::Auto, trials, 7);
    let linear = success_share(ForwardPass::LinearModel, trials, 7);
    eprintln!(
        "swing-up share over {trials} random starts: closed-loop {closed:.2}, linear-model {linear:.2}"
    );
    assert!(closed >= 0.15, "closed-loop forward pass share {closed}");
    assert!(linear >= 0.10, "linear-model forward pass share {linear}");
}
