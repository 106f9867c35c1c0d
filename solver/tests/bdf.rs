//! End-to-end tests of the diffsol BDF backend (feature `bdf`) on the
//! problems of the backward Euler and IDA tests (`tests/common`). BDF is
//! variable order, so its global error tracks the tolerance; each test
//! states where its expected value comes from and the bound; "measured"
//! values were observed when it was written.
#![cfg(feature = "bdf")]

mod common;

use common::{
    AlgebraicLoop, BlowUp, BouncingBall, Decay, NanAfter, Oscillator, SampledCounter, StuckClock,
    Toggle,
};
use hyb_solver::bdf::{simulate_bdf, BdfProblem};
use hyb_solver::{
    simulate, DaeProblem, Dims, Direction, EventKind, FailureKind, HybridProblem, Options,
    Solution, SolveError, StepControl, StepOutcome,
};

fn adaptive(t_stop: f64, rtol: f64, atol: f64) -> Options {
    Options {
        t_stop,
        rtol,
        atol,
        ..Options::default()
    }
}

/// The error of a run that must fail.
fn failure<P: HybridProblem>(problem: &mut P, options: &Options) -> SolveError {
    match simulate_bdf(problem, options) {
        Ok(sol) => panic!(
            "expected a failure, got {} points up to {:?}",
            sol.len(),
            sol.last().map(|l| l.0)
        ),
        Err(e) => e,
    }
}

/// Falling zero crossings of root 0, in order.
fn falling(sol: &Solution) -> Vec<f64> {
    let root = EventKind::Root {
        index: 0,
        direction: Direction::Falling,
    };
    sol.events
        .iter()
        .filter(|e| e.kind == root)
        .map(|e| e.t)
        .collect()
}

#[test]
fn decay_meets_a_tight_tolerance() {
    let mut p = Decay { k: 2.0, x0: 1.0 };
    let sol = simulate_bdf(&mut p, &adaptive(1.0, 1e-8, 1e-10)).unwrap();
    let (t, z) = sol.last().unwrap();
    assert_eq!(t, 1.0);
    // Closed form x(1) = e^{-2}. Measured 2.4e-8 relative (84 steps); bound 1e-6.
    let rel = (z[0] / (-2.0f64).exp() - 1.0).abs();
    eprintln!("decay: relative error {rel:e}, {:?}", sol.stats);
    assert!(rel < 1e-6, "relative error {rel}");
    // Every internal step is recorded: start + steps (the last lands on t_stop).
    assert_eq!(sol.len(), sol.stats.steps + 1, "{:?}", sol.stats);
    // No analytic Jacobian: forward differences cost residual evaluations
    // beyond one per Newton iteration.
    let s = sol.stats;
    assert!(
        s.jacobian_evals > 0 && s.residual_evals > s.newton_iterations,
        "{s:?}"
    );
}

#[test]
fn decay_order_is_above_one() {
    // BDF raises the order on a smooth problem, above backward Euler's 1.
    let mut p = Decay { k: 2.0, x0: 1.0 };
    let options = adaptive(1.0, 1e-8, 1e-10);
    let mut owner = BdfProblem::new(&mut p, &options).unwrap();
    let mut stepper = owner.stepper().unwrap();
    let mut max_order = 0;
    while let StepOutcome::InternalStep(_) = stepper.step().unwrap() {
        max_order = max_order.max(stepper.order());
    }
    eprintln!("decay: highest order {max_order}");
    assert!(max_order >= 3, "order {max_order}");
}

#[test]
fn oscillator_roots_amplitude_and_energy() {
    let mut p = Oscillator {
        m: 2.0,
        k: 8.0,
        x0: 0.5,
    }; // ω = 2, period π
    let sol = simulate_bdf(&mut p, &adaptive(10.0, 1e-8, 1e-10)).unwrap();
    // Falling zeros of x at π/4 + jπ (closed form x = x0 cos 2t).
    let zeros = falling(&sol);
    assert_eq!(zeros.len(), 3, "{zeros:?}");
    let worst_zero = zeros
        .iter()
        .enumerate()
        .map(|(j, t)| (t - (std::f64::consts::FRAC_PI_4 + j as f64 * std::f64::consts::PI)).abs())
        .fold(0.0, f64::max);
    let max_dev = (0..sol.len())
        .map(|k| (sol.z(k)[0] - 0.5 * (2.0 * sol.times()[k]).cos()).abs())
        .fold(0.0, f64::max);
    let e0 = p.energy(sol.z(0));
    let drift = (0..sol.len())
        .map(|k| (p.energy(sol.z(k)) / e0 - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "oscillator: zero error {worst_zero:e}, amplitude {max_dev:e}, energy drift {drift:e}, {:?}",
        sol.stats
    );
    // Measured: zeros 3.7e-8, amplitude 5.6e-7, energy drift 2.3e-6 (597
    // steps; IDA 2.8e-8, 1.8e-7, 7.6e-7); bounds as for IDA.
    assert!(worst_zero < 1e-6, "zeros {zeros:?}");
    assert!(max_dev < 5e-6, "max deviation {max_dev}");
    assert!(drift < 1e-5, "energy drift {drift}");
    // The analytic Jacobian is used: differences would add n = 3 residual
    // evaluations per Jacobian.
    let st = sol.stats;
    assert!(
        st.residual_evals < st.newton_iterations + 3 * st.jacobian_evals,
        "{st:?}"
    );
}

#[test]
fn bouncing_ball_impact_times() {
    let mut p = BouncingBall::new(0.8, 3);
    let sol = simulate_bdf(&mut p, &adaptive(10.0, 1e-10, 1e-10)).unwrap();
    // Closed form of free flight and v⁺ = −e v⁻ (`exact_impacts`).
    let exact = p.exact_impacts(3);
    assert_eq!(p.bounces.len(), 3);
    let worst = p
        .bounces
        .iter()
        .zip(&exact)
        .map(|(t, x)| ((t - x) / x).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "bouncing ball: worst relative impact error {worst:e}, {:?}",
        sol.stats
    );
    // Measured 3.8e-10 relative in 145 steps (IDA 3.8e-14: diffsol locates
    // the root on its interpolant, IDA to rounding); bound 1e-6 (as for IDA).
    assert!(worst < 1e-6, "impacts {:?}, exact {exact:?}", p.bounces);
    // Terminated by the handler at the third impact.
    assert_eq!(sol.last().unwrap().0, p.bounces[2]);
    // Both sides of the first impact are stored, the right one exactly
    // v(t1⁺) = −e v(t1⁻) (the handler's reinit, kept by the restart).
    let k = sol.times().iter().position(|&t| t == p.bounces[0]).unwrap();
    assert_eq!(sol.times()[k + 1], p.bounces[0]);
    assert_eq!(sol.z(k + 1)[1], -0.8 * sol.z(k)[1]);
}

#[test]
fn sampled_counter_hits_time_events_exactly() {
    let mut p = SampledCounter::new(0.1);
    let sol = simulate_bdf(&mut p, &adaptive(1.0, 1e-6, 1e-9)).unwrap();
    // Time events at k·0.1, bit for bit as the problem computes them.
    let expected: Vec<f64> = (1..=10).map(|k| k as f64 * 0.1).collect();
    assert_eq!(p.event_times, expected);
    let recorded: Vec<f64> = sol.events.iter().map(|e| e.t).collect();
    assert_eq!(recorded, expected);
    // x' piecewise constant: x(1) = 0.1 · 10·9/2 = 4.5; BDF is exact on it
    // up to rounding (bound 1e-12).
    let (t, z) = sol.last().unwrap();
    assert_eq!(t, 1.0);
    eprintln!("sampled counter: x(1) - 4.5 = {:e}", z[0] - 4.5);
    assert!((z[0] - 4.5).abs() < 1e-12, "x(1) = {}", z[0]);
}

#[test]
fn algebraic_loop_index_one_dae() {
    let mut p = AlgebraicLoop {
        x0: 2.0,
        y_guess: 0.0,
    };
    let options = adaptive(2.0, 1e-9, 1e-11);
    let mut owner = BdfProblem::new(&mut p, &options).unwrap();
    let mut stepper = owner.stepper().unwrap();
    let (y0, xp0) = (stepper.z()[1], stepper.zp()[0]);
    // Our initializer: y0 + sin y0 = 2 and x'0 = −y0, x0 kept.
    assert_eq!(stepper.z()[0], 2.0);
    assert!((y0 + y0.sin() - 2.0).abs() < 1e-9, "y0 = {y0}");
    assert!((xp0 + y0).abs() < 1e-9, "x'0 = {xp0}");
    let mut worst_constraint = 0.0f64;
    loop {
        let outcome = stepper.step().unwrap();
        let z = stepper.z();
        worst_constraint = worst_constraint.max((z[1] + z[1].sin() - z[0]).abs());
        if let StepOutcome::StopReached(_) = outcome {
            break;
        }
    }
    // Reference: y' = −y / (1 + cos y) integrated to 1e-12 (`reference_y`).
    let y_end = stepper.z()[1];
    let y_ref = AlgebraicLoop::reference_y(y0, 2.0);
    let rel = ((y_end - y_ref) / y_ref).abs();
    eprintln!("algebraic loop: constraint {worst_constraint:e}, y(2) relative error {rel:e}");
    // Measured constraint residual 2.2e-10, y(2) error 2.0e-9; bounds 1e-8,
    // 1e-6 (as for IDA).
    assert!(worst_constraint < 1e-8, "constraint {worst_constraint}");
    assert!(rel < 1e-6, "y(2) = {y_end}, reference {y_ref}");
}

#[test]
fn backends_agree_within_tolerance() {
    // Same tolerances for both; BDF is far more accurate, so the difference
    // is backward Euler's first-order global error, relative to the largest
    // |z|; the bounds are those of the IDA/backward Euler comparison
    // (measured: decay 1.1e-4, oscillator 1.3e-3, bouncing ball 1.9e-4,
    // sampled counter 6e-16, algebraic loop 4.9e-5).
    fn compare<P: HybridProblem>(name: &str, mut make: impl FnMut() -> P, t_stop: f64, bound: f64) {
        let be = simulate(&mut make(), &adaptive(t_stop, 1e-8, 1e-10)).unwrap();
        let bdf = simulate_bdf(&mut make(), &adaptive(t_stop, 1e-8, 1e-10)).unwrap();
        let (t_be, z_be) = be.last().unwrap();
        let (t_bdf, z_bdf) = bdf.last().unwrap();
        assert!(
            (t_be - t_bdf).abs() <= bound * t_stop,
            "{name}: {t_be} vs {t_bdf}"
        );
        let scale = z_bdf.iter().fold(1e-3f64, |m, z| m.max(z.abs()));
        let diff = z_be
            .iter()
            .zip(z_bdf)
            .map(|(a, b)| (a - b).abs() / scale)
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: BE/BDF difference {diff:e} (BE {} steps, BDF {})",
            be.stats.steps, bdf.stats.steps
        );
        assert!(
            diff < bound,
            "{name}: difference {diff}, {z_be:?} vs {z_bdf:?}"
        );
        let events = |s: &Solution| s.events.iter().map(|e| e.kind).collect::<Vec<_>>();
        assert_eq!(events(&be), events(&bdf), "{name}");
        for (a, b) in be.events.iter().zip(&bdf.events) {
            assert!(
                (a.t - b.t).abs() < bound * t_stop,
                "{name}: events {a:?} vs {b:?}"
            );
        }
    }
    compare("decay", || Decay { k: 2.0, x0: 1.0 }, 1.0, 3e-4);
    compare(
        "oscillator",
        || Oscillator {
            m: 2.0,
            k: 8.0,
            x0: 0.5,
        },
        10.0,
        5e-3,
    );
    compare("bouncing ball", || BouncingBall::new(0.8, 3), 10.0, 1e-3);
    compare("sampled counter", || SampledCounter::new(0.1), 1.0, 1e-10);
    compare(
        "algebraic loop",
        || AlgebraicLoop {
            x0: 2.0,
            y_guess: 0.0,
        },
        2.0,
        1e-4,
    );
}

#[test]
fn chattering_root_is_named() {
    let err = failure(&mut Toggle { a: 0.5 }, &Options::default());
    let limit = Options::default().max_event_iterations;
    assert_eq!(
        err.error.kind,
        FailureKind::EventChattering {
            root: 0,
            events: limit + 1
        },
        "{err}"
    );
    assert_eq!(err.error.component, Some(0));
    // x = t crosses 1/2 at t = 1/2.
    assert!((err.error.t - 0.5).abs() < 1e-9, "{err}");
}

#[test]
fn nan_residual_is_a_typed_error() {
    let err = failure(&mut NanAfter, &Options::default());
    eprintln!("NaN: {err}");
    assert_eq!(err.error.kind, FailureKind::NonFiniteResidual, "{err}");
    assert_eq!(err.error.component, Some(0));
    // x' = −√(0.7 − t) is NaN past t = 0.7.
    assert!(err.error.t <= 0.7 && err.error.t > 0.69, "{err}");
}

#[test]
fn blow_up_is_a_typed_error_with_the_partial_solution() {
    let err = failure(&mut BlowUp, &adaptive(2.0, 1e-6, 1e-9));
    eprintln!("blow-up: {err}");
    // x = −ln(1 − t): the steps shrink towards t = 1 until diffsol gives up.
    assert!(
        matches!(
            err.error.kind,
            FailureKind::StepSizeUnderflow
                | FailureKind::ErrorTestFailure
                | FailureKind::ConvergenceFailure
        ),
        "{err}"
    );
    assert!(err.error.t < 1.0 && 1.0 - err.error.t < 1e-3, "{err}");
    let x = err.partial.last().unwrap().1[0];
    assert!(x > 6.0, "x = {x}"); // −ln(1 − t) > 6.9 for 1 − t < 1e-3
}

#[test]
fn fixed_step_and_maximum_step_are_rejected() {
    for step in [
        StepControl::Fixed { h: 0.01 },
        StepControl::Adaptive {
            h_init: None,
            h_min: 0.0,
            h_max: 0.1,
        },
    ] {
        let options = Options {
            step,
            ..Options::default()
        };
        let err = failure(&mut Decay { k: 1.0, x0: 1.0 }, &options);
        assert!(
            matches!(err.error.kind, FailureKind::InvalidInput(_)),
            "{err}"
        );
    }
}

#[test]
fn time_event_not_in_the_future_is_rejected() {
    let err = failure(&mut StuckClock, &Options::default());
    assert_eq!(
        err.error.kind,
        FailureKind::InvalidTimeEvent { time: 0.0 },
        "{err}"
    );
}

/// `x' = 1` with root function `g = ln(0.5 − x)`: NaN once x > 0.5.
struct BadRoot;
impl DaeProblem for BadRoot {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0;
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = (0.5 - z[0]).ln();
    }
}
impl HybridProblem for BadRoot {}

#[test]
fn non_finite_root_function_is_a_typed_error() {
    let err = failure(&mut BadRoot, &Options::default());
    eprintln!("bad root: {err}");
    assert_eq!(err.error.kind, FailureKind::NonFiniteRootFunction, "{err}");
    assert_eq!(err.error.component, Some(0));
    assert!(err.error.t < 1.0, "{err}");
}
