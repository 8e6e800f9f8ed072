//! No public entry point of the core panics on bad input: random shapes, lengths, bounds,
//! options, NaN and infinities go to every one of them, which must return `Ok` or `Err`
//! (proptest fails the case on a panic).
//!
//! mutation-checked: dropping BoxQp::solve's `H` length check or BackwardPass's `l_uu` one fails `box_qp` or `backward_pass` (each input is wrong alone, so it passes the other checks; the former random lengths missed the first).

use std::sync::Arc;

use mbilqr_core::backward::{BackwardPass, Gains, PassInputs, PassOptions, ValueDerivatives};
use mbilqr_core::boxqp::{BoxQp, BoxQpOptions};
use mbilqr_core::controller::{
    Averaging, Controller, ControllerOptions, Kernel, Selection, Variant,
};
use mbilqr_core::cost::{QuadraticCost, StageDerivatives};
use mbilqr_core::dare::{DareOptions, solve_dare_with};
use mbilqr_core::dynamics::{AffinePolicy, Dynamics};
use mbilqr_core::ilqr::{ForwardPass, Ilqr, IlqrOptions};
use mbilqr_core::kdtree::{KdTree, Scratch, UsedMask, squared_distance};
use mbilqr_core::memory::{Exemplars, Memory, Metadata};
use mbilqr_core::pendulum::Pendulum;
use mbilqr_core::value::ValueTerms;
use mbilqr_core::{Kernels, format, solve_dare};
use proptest::prelude::*;

/// A value that is usually finite, sometimes NaN, an infinity or zero.
fn val() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -3.0f64..3.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
    ]
}

/// A dimension, usually small, sometimes zero or absurd.
fn dim() -> impl Strategy<Value = usize> {
    prop_oneof![8 => 1usize..4, 1 => Just(0), 1 => Just(usize::MAX / 2)]
}

/// At most one wrong input of `inputs`: `None`, or which one and how its length is off (by
/// -1, usually, or +1). One wrong input at a time passes every other check, so that it reaches
/// whatever code sits behind its own.
fn one_bad(inputs: usize) -> impl Strategy<Value = Option<(usize, isize)>> {
    prop::option::weighted(
        0.75,
        (0..inputs, prop_oneof![2 => Just(-1isize), 1 => Just(1)]),
    )
}

/// At most one non-finite value: `None`, or the input, the position within it and the value.
fn poison(inputs: usize) -> impl Strategy<Value = Option<(usize, usize, f64)>> {
    let bad = prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)];
    prop::option::weighted(0.15, (0..inputs, any::<usize>(), bad))
}

/// Input `i` of a call: `len` finite values cycled from `v` (`len` off as `bad` says when it
/// names `i`), with `poison`'s value at one position when it names `i`.
fn input(
    v: &[f64],
    i: usize,
    len: usize,
    bad: Option<(usize, isize)>,
    poison: Option<(usize, usize, f64)>,
) -> Vec<f64> {
    let len = match bad {
        Some((j, d)) if j == i => len.saturating_add_signed(d),
        _ => len,
    };
    let mut out: Vec<f64> = v.iter().copied().cycle().skip(i).take(len).collect();
    if let Some((j, at, value)) = poison
        && j == i
        && !out.is_empty()
    {
        let at = at % out.len();
        out[at] = value;
    }
    out
}

/// Control bounds from `lower` and `width` (of equal lengths): `lower <= lower + |width|`
/// usually, else infinite, crossed or NaN.
fn bounds(mode: u8, lower: Vec<f64>, width: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let upper: Vec<f64> = lower
        .iter()
        .zip(width.iter().chain(std::iter::repeat(&1.0)))
        .map(|(l, w)| l + w.abs())
        .collect();
    match mode {
        0 => (
            vec![f64::NEG_INFINITY; lower.len()],
            vec![f64::INFINITY; upper.len()],
        ),
        1 => (upper, lower),
        2 => (lower.iter().map(|_| f64::NAN).collect(), upper),
        _ => (lower, upper),
    }
}

/// Either kernel family, or the choice by dimension.
fn kernels() -> impl Strategy<Value = Kernels> {
    prop_oneof![
        Just(Kernels::Auto),
        Just(Kernels::HandWritten),
        Just(Kernels::Faer)
    ]
}

/// A regularization: usually valid (`>= 0`), sometimes NaN, negative or infinite.
fn mu() -> impl Strategy<Value = f64> {
    prop_oneof![8 => 0.0f64..2.0, 1 => Just(f64::NAN), 1 => Just(-1.0), 1 => Just(f64::INFINITY)]
}

/// A small memory (n = 2, m = 1) over `len` exemplars with TI gains and value terms (cycled
/// from `v`, which may hold huge values), or an error.
fn memory(states: Vec<f64>, bounds: (f64, f64), v: &[f64]) -> Option<Arc<Memory>> {
    let len = states.len() / 2;
    let mut data = Exemplars::new(2, 1, states, vec![0.1; len], vec![0.5; 2 * len]);
    data.ti_gains = Some(vec![-0.5; 2 * len]);
    data.ti_controls = Some(vec![0.2; len]);
    let cycled =
        |skip: usize, count: usize| v.iter().copied().cycle().skip(skip).take(count).collect();
    data.values = (!v.is_empty()).then(|| ValueTerms {
        values: cycled(0, len),
        gradients: cycled(1, 2 * len),
        hessians: cycled(2, 4 * len),
    });
    let mut meta = Metadata::unbounded(2, 1).unwrap();
    (meta.lower, meta.upper) = (vec![bounds.0], vec![bounds.1]);
    Memory::new(data, meta).ok().map(Arc::new)
}

proptest! {
    // More cases: a mutation behind one length check shows only when that input alone is wrong.
    #![proptest_config(ProptestConfig::with_cases(1024))]

    #[test]
    fn box_qp(m in 0usize..5, step_dec in val(), min_step in val(), v in prop::collection::vec(-3.0f64..3.0, 1..40),
              bad in one_bad(7), poison in poison(7), mode in 0u8..6, start in any::<bool>()) {
        let options = BoxQpOptions { step_dec, min_step, ..BoxQpOptions::default() };
        let _ = BoxQp::new(usize::MAX, BoxQpOptions::default());
        let Ok(mut qp) = BoxQp::new(m, options).or_else(|_| BoxQp::new(m, BoxQpOptions::default())) else { return Ok(()) };
        let input = |i: usize, len: usize| input(&v, i, len, bad, poison);
        let (lo, hi) = bounds(mode, input(2, m), &input(3, m));
        let x0 = input(4, m);
        let mut x = input(5, m);
        let _ = qp.solve(&input(0, m * m), &input(1, m), &lo, &hi, start.then_some(&x0[..]), &mut x);
        let free = qp.free().iter().filter(|&&f| f).count();
        let _ = qp.solve_free(&mut input(6, free));
    }

    #[test]
    fn backward_pass(n in dim(), m in dim(), h in 1usize..4, mu in mu(), v in prop::collection::vec(-3.0f64..3.0, 1..40),
                     bad in one_bad(20), poison in poison(20), mode in 0u8..6, unclamped in any::<bool>(), values in any::<bool>(),
                     kernels in kernels()) {
        let _ = ValueDerivatives::zeros(h, n);
        let _ = Gains::zeros(h, n, m);
        let _ = StageDerivatives::zeros(h, n, m);
        let _ = BackwardPass::new(n, m);
        let Ok(mut pass) = BackwardPass::with_kernels(n, m, kernels) else { return Ok(()) };
        let input = |i: usize, len: usize| input(&v, i, len, bad, poison);
        let d = StageDerivatives {
            lx: input(0, h * n), lu: input(1, h * m), lxx: input(2, h * n * n), luu: input(3, h * m * m), lux: input(4, h * m * n),
        };
        let (a, b, vx, vxx, us) = (input(5, h * n * n), input(6, h * n * m), input(7, n), input(8, n * n), input(9, h * m));
        let (lo, hi) = bounds(mode, input(10, m), &input(11, m));
        let p = PassInputs { a: &a, b: &b, derivs: &d, vx_final: &vx, vxx_final: &vxx, us: &us, lower: &lo, upper: &hi };
        let mut out = Gains { kff: input(12, h * m), gains: input(13, h * m * n), quu: input(18, h * m * m), dv: [0.0; 2] };
        let mut free = Gains { kff: input(14, h * m), gains: input(15, h * m * n), quu: input(19, h * m * m), dv: [0.0; 2] };
        if values {
            let mut v = ValueDerivatives { vx: input(16, h * n), vxx: input(17, h * n * n) };
            let _ = pass.run_with_values(&p, mu, &mut out, unclamped.then_some(&mut free), &mut v);
        } else if unclamped {
            let _ = pass.run_with_unclamped(&p, mu, &mut out, &mut free);
        } else {
            let _ = pass.run(&p, mu, &mut out);
        }
        let _ = pass.run_fresh(&p, PassOptions { mu, unclamped });
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn cost_and_ilqr(n in 1usize..4, weights in prop::collection::vec(val(), 0..12), goal in prop::collection::vec(val(), 0..4),
                     u_goal in prop::option::of(prop::collection::vec(val(), 0..2)), xs in prop::collection::vec(val(), 0..14), us in prop::collection::vec(val(), 0..5),
                     lo in prop::option::of(val()), hi in prop::option::of(val()), max_iter in 0usize..3, alpha in val(), forward in prop::bool::ANY) {
        let q: Vec<f64> = weights.iter().copied().take(n * n).collect();
        let cost = QuadraticCost::new(&q, &weights[..weights.len().min(1)], &q, goal.clone(), u_goal.clone())
            .or_else(|_| QuadraticCost::new(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], &[0.1], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], vec![0.0, -1.0, 0.0], None));
        let cost = cost.unwrap();
        let _ = cost.total(&xs, &us);
        let _ = cost.terminal(&xs);
        let _ = cost.costs_to_go(&xs, &us, &weights);
        if let Ok(mut d) = StageDerivatives::zeros(us.len(), goal.len(), 1) {
            let _ = cost.stage_derivatives(&xs, &us, &mut d);
        }
        let options = IlqrOptions {
            max_iter,
            alphas: vec![alpha, 0.5],
            forward: if forward { ForwardPass::Auto } else { ForwardPass::LinearModel },
            ..IlqrOptions::default()
        };
        let x0: Vec<f64> = xs.iter().copied().take(3).collect();
        if let Ok(ilqr) = Ilqr::new(cost, lo.map(|v| vec![v]), hi.map(|v| vec![v]), options) {
            let _ = ilqr.solve(&mut Pendulum::default(), &x0, &us, true);
            let _ = ilqr.goal_riccati(&mut Pendulum::default());
        }
    }

    #[test]
    fn dare(n in dim(), m in dim(), v in prop::collection::vec(val(), 0..40), cut in prop::collection::vec(0usize..12, 4),
            kernels in kernels()) {
        let part = |i: usize| -> Vec<f64> { v.iter().copied().skip(i).take(cut[i]).collect() };
        let _ = solve_dare(n, m, &part(0), &part(1), &part(2), &part(3));
        if n < 4 && m < 3 && v.len() > 4 {
            let exact = |len: usize, at: usize| -> Vec<f64> { v.iter().copied().cycle().skip(at).take(len).collect() };
            let options = DareOptions { kernels, ..DareOptions::default() };
            let _ = solve_dare_with(n, m, &exact(n * n, 0), &exact(n * m, 1), &exact(n * n, 2), &exact(m * m, 3), &options);
        }
    }

    #[test]
    fn kdtree_and_masks(dim in 0usize..4, points in prop::collection::vec(val(), 0..60), weights in prop::collection::vec(val(), 0..4),
                        q in prop::collection::vec(val(), 0..5), k in 0usize..5, index in 0u32..40, slots in 0usize..8) {
        let _ = squared_distance(&points, &q);
        let finite: Vec<f64> = points.iter().map(|v| if v.is_finite() { *v } else { 0.5 }).collect();
        let _ = KdTree::new(&points, dim, Some(&weights));
        let Ok(tree) = KdTree::new(&finite[..finite.len() - finite.len() % dim.max(1)], dim, None) else { return Ok(()) };
        let mut scratch = Scratch::default();
        let _ = tree.knn(&q, k, &mut scratch);
        let (mut ix, mut dx) = (vec![0; slots], vec![0.0; slots]);
        let _ = tree.knn_batch(&q, k, &mut ix, &mut dx);
        let batch: Vec<f64> = finite.iter().copied().cycle().take(600 * dim).collect();
        let (mut ix, mut dx) = (vec![0; 600], vec![0.0; 600 + slots]);
        let _ = tree.knn_batch(&batch, 1, &mut ix, &mut dx);
        let other = KdTree::new(&[0.0; 3], 1, None).unwrap();
        let mut mask = UsedMask::new(&other);
        let _ = tree.knn_unused(&q, k, &mask, &mut scratch);
        let _ = mask.mark(&tree, index);
        let _ = mask.is_used(&tree, index);
        mask.reset(&tree);
        let _ = mask.mark(&tree, index);
        let _ = mask.is_used(&other, index);
        let _ = tree.knn_unused(&q, k, &mask, &mut scratch);
    }

    #[test]
    fn memory_and_controller(states in prop::collection::vec(val(), 0..40), lo in val(), hi in val(), k in 0usize..4,
                             variant in 0usize..4, bandwidth in prop::option::of(val()), kernel in 0usize..2, single_use in prop::bool::ANY,
                             x in prop::collection::vec(val(), 0..4), ulen in 0usize..3, indices in prop::collection::vec(0usize..30, 0..5),
                             rows in 0usize..700, terms in prop::collection::vec(prop_oneof![4 => val(), 1 => Just(1e300)], 0..6),
                             selection in 0usize..2, bad_terms in 0usize..4) {
        let mut data = Exemplars::new(2, 1, states.clone(), vec![0.0; states.len() / 2], vec![0.0; states.len()]);
        data.ti_controls = Some(vec![0.0; 1]);
        let _ = Memory::new(data.clone(), Metadata::unbounded(2, 1).unwrap());
        let len = data.len();
        let wrong = |i: usize, count: usize| -> Vec<f64> { terms.iter().copied().cycle().take(count + usize::from(i == bad_terms)).collect() };
        (data.ti_controls, data.values) = (None, Some(ValueTerms { values: wrong(0, len), gradients: wrong(1, 2 * len), hessians: wrong(2, 4 * len) }));
        let _ = Memory::new(data, Metadata::unbounded(2, 1).unwrap());
        let _ = Metadata::unbounded(usize::MAX / 2, usize::MAX);
        let _ = Exemplars::new(usize::MAX, usize::MAX, states.clone(), Vec::new(), Vec::new());
        let _ = Exemplars::new(0, 0, states.clone(), Vec::new(), Vec::new());
        let _ = Metadata::unbounded(2, 1).unwrap().with_extra_json("[1, 2");
        let finite: Vec<f64> = states.iter().map(|v| if v.is_finite() { *v } else { 1.0 }).collect();
        let terms: Vec<f64> = terms.iter().map(|v| if v.is_finite() { *v } else { -1e300 }).collect();
        let Some(mem) = memory(finite[..finite.len() & !1].to_vec(), (lo, hi), &terms).or_else(|| memory(finite[..finite.len() & !1].to_vec(), (-1.0, 1.0), &terms)) else { return Ok(()) };
        let _ = mem.select(&indices);
        let _ = Memory::concat(&[]);
        let other = memory(vec![0.0, 1.0], (-2.0, 2.0), &[]).unwrap();
        let _ = Memory::concat(&[&mem, &other]);
        let averaging = Averaging::new(Kernel::ALL[kernel], bandwidth).unwrap_or(Averaging::Gaussian { bandwidth: bandwidth.unwrap_or(f64::NAN) });
        let options = ControllerOptions { variant: Variant::ALL[variant], k, averaging, selection: Selection::ALL[selection], single_use };
        let Ok(c) = Controller::new(mem.clone(), options) else { return Ok(()) };
        let mut u = vec![0.0; ulen];
        let _ = c.control(&x, &mut u, &mut Scratch::default());
        let xs: Vec<f64> = finite.iter().copied().cycle().take(rows * 2 + x.len() % 2).collect();
        let mut us = vec![0.0; rows + ulen % 2];
        let _ = c.batch(&xs, &mut us);
        let marks: Vec<u32> = indices.iter().map(|&i| i as u32).collect();
        let _ = c.mark_used(&marks);
        let _ = c.fresh().control(&x, &mut u, &mut Scratch::default());
        c.reset();
        let _ = c.used();
    }

    #[test]
    fn files(bytes in prop::collection::vec(any::<u8>(), 0..200), at in 0usize..64, value in any::<u64>()) {
        let _ = format::from_bytes(&bytes);
        let mem = memory(vec![0.0, 1.0, 2.0, 3.0], (-1.0, 1.0), &[0.5, 1.0]).unwrap();
        let mut file = format::to_bytes(&mem);
        let at = 16 + at % 32;
        file[at..at + 8].copy_from_slice(&value.to_le_bytes());
        let body = file.len() - 4;
        let crc = crc32fast_hash(&file[..body]);
        file[body..].copy_from_slice(&crc.to_le_bytes());
        let _ = format::from_bytes(&file);
    }

    #[test]
    fn names_policies_and_pendulum(text in "[A-Za-z-]{0,8}", params in prop::collection::vec(val(), 5), k in 0usize..6,
                                   v in prop::collection::vec(val(), 0..30), lens in prop::collection::vec(0usize..8, 8)) {
        let _ = text.parse::<Variant>();
        let _ = text.parse::<Kernel>();
        let _ = text.parse::<Selection>();
        let _ = text.parse::<ForwardPass>();
        let _ = Pendulum::new(params[0], params[1], params[2], params[3], params[4]);
        let part = |i: usize| -> Vec<f64> { v.iter().copied().cycle().skip(i).take(lens[i]).collect() };
        let (xs, us, kff, gains, lower, upper) = (part(0), part(1), part(2), part(3), part(4), part(5));
        let policy = AffinePolicy { xs: &xs, us: &us, kff: &kff, gains: &gains, alpha: 0.5, lower: &lower, upper: &upper };
        let _ = policy.horizon();
        let (x, mut u) = (part(6), part(7));
        let _ = policy.control(k, &x, &mut u);
        let mut p = Pendulum::default();
        let (mut a, mut b) = (part(2), part(3));
        let mut out = part(0);
        let _ = p.rollout(&x, &us, &mut out);
        let _ = p.linearize(&xs, &us, &mut a, &mut b);
        let mut trial_us = part(1);
        let _ = p.rollout_policy(&x, &policy, &mut out, &mut trial_us);
    }
}

/// The CRC-32 of the file format (IEEE), bit by bit.
fn crc32fast_hash(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in bytes {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}
