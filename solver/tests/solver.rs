//! End-to-end tests of the backward Euler integrator on hand-written
//! problems. Each test states where its expected value comes from and the
//! tolerance; "measured" values were observed when the test was written.

mod common;

use common::{
    AlgebraicLoop, BlowUp, BouncingBall, Decay, JumpingInput, SteepAlgebraic, LosesEquation, NanAfter, NoSolution, Oscillator,
    SampledCounter, StuckClock, Toggle,
};
use faer::Mat;
use hyb_solver::{
    consistent_initialization, simulate, BackwardEuler, DaeProblem, Dims, Direction, EventKind,
    FailureKind, FiniteDifferences, HybridProblem, Options, SolveError, StepControl, StepOutcome,
};

fn adaptive(t_stop: f64, rtol: f64, atol: f64) -> Options {
    Options {
        t_stop,
        rtol,
        atol,
        ..Options::default()
    }
}

fn fixed(t_stop: f64, h: f64) -> Options {
    Options {
        t_stop,
        step: StepControl::Fixed { h },
        ..Options::default()
    }
}

/// The error of a run that must fail (a solution is not printed: it is long).
fn failure<P: HybridProblem>(problem: &mut P, options: &Options) -> SolveError {
    match simulate(problem, options) {
        Ok(sol) => panic!(
            "expected a failure, got {} points up to {:?}",
            sol.len(),
            sol.last().map(|l| l.0)
        ),
        Err(e) => e,
    }
}

fn decay_error(options: &Options) -> f64 {
    let mut p = Decay { k: 2.0, x0: 1.0 };
    let sol = simulate(&mut p, options).unwrap();
    let (t, z) = sol.last().unwrap();
    assert_eq!(t, options.t_stop);
    // Closed form x(T) = x0 e^{−kT}.
    (z[0] - (-2.0 * t).exp()).abs()
}

#[test]
fn decay_fixed_step_is_first_order() {
    // Backward Euler's global error is C h + O(h²): halving h halves it.
    let errors: Vec<f64> = [0.01, 0.005, 0.0025]
        .iter()
        .map(|&h| decay_error(&fixed(1.0, h)))
        .collect();
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(
            (1.8..=2.2).contains(&ratio),
            "error ratio {ratio}, errors {errors:?}"
        );
    }
    // Leading term: x(1) k² T h / 2 = e^{-2}·2·h; at h = 0.01 ≈ 2.7e-3 (measured 2.7e-3).
    assert!(
        (errors[0] / (0.01 * 2.0 * (-2.0f64).exp()) - 1.0).abs() < 0.05,
        "{errors:?}"
    );
}

#[test]
fn decay_adaptive_meets_tolerance() {
    let options = adaptive(1.0, 1e-6, 1e-9);
    let err = decay_error(&options);
    // First-order local-error control: the global error is about the number
    // of steps (~1400) times the local tolerance. Measured 1.27e-3 relative
    // to x(1) = e^{-2}; bound 2e-3.
    let rel = err / (-2.0f64).exp();
    assert!(rel < 2e-3, "relative error {rel}");

    let mut p = Decay { k: 2.0, x0: 1.0 };
    let stats = simulate(&mut p, &options).unwrap().stats;
    // Jacobian reuse: far fewer factorizations than steps.
    assert!(stats.lu_factorizations * 5 < stats.steps, "{stats:?}");
    assert_eq!(stats.jacobian_evals, stats.lu_factorizations);
}

/// Global errors of `SteepAlgebraic` at `t = 3` (about 1.4 periods) at `rtol = tol`,
/// `atol = tol`, relative to the amplitudes `x0`, `x0 ω`, `e^{a x0}`; and the steps taken.
fn steep_algebraic_errors(tol: f64) -> ([f64; 3], usize) {
    let mut p = SteepAlgebraic { m: 2.0, k: 8.0, x0: 0.5, a: 20.0 };
    let sol = simulate(&mut p, &adaptive(3.0, tol, tol)).unwrap();
    let (t, z) = sol.last().unwrap();
    assert_eq!(t, 3.0);
    let exact = p.exact(t);
    let scale = [p.x0, p.x0 * p.omega(), (p.a * p.x0).exp()];
    let err = [0, 1, 2].map(|i| (z[i] - exact[i]).abs() / scale[i]);
    (err, sol.stats.steps)
}

#[test]
fn steep_algebraic_and_roots_keep_first_order_tolerance_proportionality() {
    let (coarse, steps_coarse) = steep_algebraic_errors(1e-6);
    let (fine, steps_fine) = steep_algebraic_errors(1e-8);
    // First order with the local error per step bounded by tol: h ~ √tol, so 100 times
    // tighter tolerances take about 10 times the steps and give about a tenth of the error
    // (measured: 2607 and 25160 steps, error ratios 9.6, 9.6, 9.4 for x, v, y).
    let step_ratio = steps_fine as f64 / steps_coarse as f64;
    assert!((7.0..14.0).contains(&step_ratio), "steps {steps_coarse} -> {steps_fine}");
    for i in 0..3 {
        let ratio = coarse[i] / fine[i];
        assert!((6.0..16.0).contains(&ratio), "component {i}: errors {coarse:?} -> {fine:?}");
    }
    // The size: the states' errors a small multiple of √tol (measured 6.6 √tol for x and
    // 1.9 √tol for v at both tolerances); y = e^{a x} follows x, whose error it amplifies
    // by a x0 = 10 relative (measured 43 √tol, within 10 · 10 √tol).
    for (err, tol) in [(coarse, 1e-6f64), (fine, 1e-8)] {
        let bound = 10.0 * tol.sqrt();
        assert!(err[0] < bound && err[1] < bound, "tol {tol}: {err:?}");
        assert!(err[2] < 10.0 * bound, "tol {tol}: {err:?}");
    }
    // The y test is scaled by h, so y's curvature does not set the step (it took 14693
    // steps at 1e-6 with y unscaled): the states' error test does.
    assert!(steps_coarse < 5_000, "{steps_coarse} steps");
}

#[test]
fn oscillator_period_amplitude_and_energy() {
    let mut p = Oscillator {
        m: 2.0,
        k: 8.0,
        x0: 0.5,
    }; // ω = 2, period π
    let sol = simulate(&mut p, &adaptive(10.0, 1e-7, 1e-9)).unwrap();

    // Zeros of x are at (π/2 + jπ)/ω = π/4 + jπ/2; falling ones a period apart.
    let falling: Vec<f64> = sol
        .events
        .iter()
        .filter(|e| {
            matches!(
                e.kind,
                EventKind::Root {
                    direction: Direction::Falling,
                    ..
                }
            )
        })
        .map(|e| e.t)
        .collect();
    assert_eq!(falling.len(), 3, "{falling:?}");
    // Measured errors 6e-9, 4.7e-7, 9.3e-7 (period 4.6e-7); bound 1e-5.
    for (j, t) in falling.iter().enumerate() {
        let exact = std::f64::consts::FRAC_PI_4 + j as f64 * std::f64::consts::PI;
        assert!((t - exact).abs() < 1e-5, "zero {j} at {t}, exact {exact}");
    }
    let period = falling[2] - falling[1];
    assert!(
        (period - std::f64::consts::PI).abs() < 1e-5,
        "period {period}"
    );

    // Amplitude: exact x(t) = x0 cos(2t) at every stored point; measured
    // max deviation 2.5e-3 (0.5% of x0), bound 5e-3.
    let max_dev = (0..sol.len())
        .map(|k| (sol.z(k)[0] - 0.5 * (2.0 * sol.times()[k]).cos()).abs())
        .fold(0.0, f64::max);
    assert!(max_dev < 5e-3, "max deviation {max_dev}");

    // Backward Euler damps: energy never grows, and loses little at this
    // tolerance (measured: 1.06% over 10 s, about 3 periods; bound 2%).
    let e0 = p.energy(sol.z(0));
    let energies: Vec<f64> = (0..sol.len()).map(|k| p.energy(sol.z(k))).collect();
    assert!(energies.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-12)));
    let drift = 1.0 - energies.last().unwrap() / e0;
    assert!((0.0..0.02).contains(&drift), "energy drift {drift}");
}

#[test]
fn bouncing_ball_impact_times() {
    let e = 0.8;
    let mut p = BouncingBall::new(e, 3);
    // Backward Euler's error in the impact times is first order in h, so
    // reaching 1e-6 takes a tight tolerance: 7.7e6 steps, hence the stepper
    // rather than `simulate`, which would store them all. Measured relative
    // errors 3.3e-7, 5.2e-7, 7.8e-7.
    let options = Options {
        t_stop: 10.0,
        rtol: 2e-13,
        atol: 2e-13,
        ..Options::default()
    };
    let mut stepper = BackwardEuler::new(&mut p, &options).unwrap();
    let t_end = loop {
        match stepper.step().unwrap() {
            StepOutcome::Terminated(t) => break t,
            StepOutcome::StopReached(t) => panic!("no third impact by {t}"),
            _ => {}
        }
    };
    let exact = p.exact_impacts(3);
    assert_eq!(p.bounces.len(), 3);
    for (t, x) in p.bounces.iter().zip(&exact) {
        assert!(((t - x) / x).abs() < 1e-6, "impact at {t}, exact {x}");
    }
    // Terminated by the handler at the third impact.
    assert_eq!(t_end, p.bounces[2]);
}

#[test]
fn bouncing_ball_solution_stores_both_sides_of_a_jump() {
    let e = 0.8;
    let mut p = BouncingBall::new(e, 2);
    let sol = simulate(&mut p, &adaptive(10.0, 1e-8, 1e-8)).unwrap();
    // The first impact appears twice: v(t1⁻) ≈ −v1 (as accurate as the
    // impact time: measured 6.2e-5 relative, bound 2e-4), then exactly
    // v(t1⁺) = −e v(t1⁻).
    let v1 = (2.0 * p.g * p.h0).sqrt();
    let k = sol.times().iter().position(|&t| t == p.bounces[0]).unwrap();
    assert_eq!(sol.times()[k + 1], p.bounces[0]);
    let (v_left, v_right) = (sol.z(k)[1], sol.z(k + 1)[1]);
    assert!(((v_left + v1) / v1).abs() < 2e-4, "v(t1⁻) = {v_left}");
    assert_eq!(v_right, -e * v_left);
    // The rising crossing right after the impact changes nothing: no
    // second copy of that point.
    let kinds: Vec<_> = sol.events.iter().map(|e| e.kind).collect();
    let root = |direction| EventKind::Root {
        index: 0,
        direction,
    };
    assert_eq!(
        kinds,
        [
            root(Direction::Falling),
            root(Direction::Rising),
            root(Direction::Falling)
        ]
    );
    assert_eq!(
        sol.times()
            .iter()
            .filter(|&&t| t == sol.events[1].t)
            .count(),
        1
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
    // x = t crosses 1/2 at t = 1/2 (location to ~1e-14; Newton exact here).
    assert!((err.error.t - 0.5).abs() < 1e-12, "{err}");
    assert!(err.partial.last().unwrap().0 <= 0.5 + 1e-12);
}

#[test]
fn sampled_counter_hits_time_events_exactly() {
    // Adaptive, and fixed with a step that does not divide the period.
    for options in [adaptive(1.0, 1e-6, 1e-9), fixed(1.0, 0.03)] {
        let mut p = SampledCounter::new(0.1);
        let sol = simulate(&mut p, &options).unwrap();
        // Time events at k·0.1 for k = 1..=10, bit for bit as the problem computes them.
        let expected: Vec<f64> = (1..=10).map(|k| k as f64 * 0.1).collect();
        assert_eq!(p.event_times, expected, "{options:?}");
        let recorded: Vec<f64> = sol.events.iter().map(|e| e.t).collect();
        assert_eq!(recorded, expected);
        // x' is piecewise constant, which backward Euler integrates exactly:
        // x(1) = 0.1 · 10·9/2 = 4.5 up to rounding.
        let (t, z) = sol.last().unwrap();
        assert_eq!(t, 1.0);
        assert!((z[0] - 4.5).abs() < 1e-12, "x(1) = {}", z[0]);
    }
}

#[test]
fn finite_differences_match_the_analytic_jacobian() {
    let mut p = Oscillator {
        m: 2.0,
        k: 8.0,
        x0: 0.5,
    };
    let (t, z, zp, cj) = (0.3, [0.4, -0.7, 1.1], [0.2, 0.5, 0.0], 50.0);
    let mut res0 = [0.0; 3];
    p.residual(t, &z, &zp, &mut res0);
    let mut exact = Mat::<f64>::zeros(3, 3);
    assert!(p.jacobian(t, &z, &zp, cj, exact.as_mut()));
    let mut fd = Mat::<f64>::zeros(3, 3);
    let increment = z.map(|z: f64| f64::EPSILON.sqrt() * z.abs().max(1.0));
    let evals = FiniteDifferences::new(3).columns(
        &mut p,
        t,
        &z,
        &zp,
        &res0,
        &increment,
        |_| (1.0, cj),
        fd.as_mut(),
    );
    assert_eq!(evals, 3);
    // The residual is linear: only rounding, ≈ ε |F| / δ ≈ 1e-8 · cj.
    for i in 0..3 {
        for j in 0..3 {
            assert!(
                (fd[(i, j)] - exact[(i, j)]).abs() < 1e-6 * cj,
                "({i}, {j}): {} vs {}",
                fd[(i, j)],
                exact[(i, j)]
            );
        }
    }
}

#[test]
fn algebraic_loop_initialization_and_solution() {
    let mut p = AlgebraicLoop {
        x0: 2.0,
        y_guess: 0.0,
    };
    let mut stepper = BackwardEuler::new(&mut p, &adaptive(2.0, 1e-7, 1e-9)).unwrap();
    let (y0, xp0) = (stepper.z()[1], stepper.zp()[0]);
    // Consistency: y0 + sin y0 = 2 and x'0 = −y0 (to Newton accuracy).
    assert!((y0 + y0.sin() - 2.0).abs() < 1e-10, "y0 = {y0}");
    assert!((xp0 + y0).abs() < 1e-10);

    let mut worst_constraint = 0.0f64;
    loop {
        let outcome = stepper.step().unwrap();
        let z = stepper.z();
        worst_constraint = worst_constraint.max((z[1] + z[1].sin() - z[0]).abs());
        if let StepOutcome::StopReached(_) = outcome {
            break;
        }
    }
    // The constraint holds at every step to the Newton tolerance,
    // 0.33 (rtol |y| + atol) ≈ 1e-7 (measured 5.9e-8).
    assert!(
        worst_constraint < 1e-7,
        "constraint residual {worst_constraint}"
    );

    let y = AlgebraicLoop::reference_y(y0, 2.0);
    let y_end = stepper.z()[1];
    // First-order global error, measured 1.6e-4 relative; bound 3e-4.
    assert!(
        ((y_end - y) / y).abs() < 3e-4,
        "y(2) = {y_end}, reference {y}"
    );
}

#[test]
fn damped_newton_initialization_from_a_poor_guess() {
    // From y = 3, 1 + cos y ≈ 0.01: the full Newton step overshoots to ≈ −110.
    let mut p = AlgebraicLoop {
        x0: 2.0,
        y_guess: 3.0,
    };
    let (mut z, mut zp) = ([2.0, 3.0], [0.0, 0.0]);
    let stats =
        consistent_initialization(&mut p, 0.0, &mut z, &mut zp, &Options::default()).unwrap();
    assert!((z[1] + z[1].sin() - 2.0).abs() < 1e-10, "y = {}", z[1]);
    assert_eq!(z[0], 2.0); // the state is kept
    assert!((zp[0] + z[1]).abs() < 1e-10);
    assert!(stats.lu_factorizations > 1);
}

#[test]
fn initialization_failure_names_the_equation() {
    let err = failure(&mut NoSolution, &Options::default());
    assert_eq!(err.error.kind, FailureKind::InitializationFailure, "{err}");
    assert_eq!((err.error.t, err.error.component), (0.0, Some(1)));
    assert!(err.partial.is_empty());
}

#[test]
fn singular_from_the_start_is_a_typed_error() {
    let err = failure(&mut LosesEquation { t_singular: 0.0 }, &Options::default());
    assert_eq!(err.error.kind, FailureKind::SingularJacobian, "{err}");
    assert_eq!((err.error.t, err.error.component), (0.0, Some(1)));
}

#[test]
fn singular_mid_run_returns_partial_solution() {
    let err = failure(
        &mut LosesEquation { t_singular: 0.5 },
        &adaptive(1.0, 1e-6, 1e-9),
    );
    assert_eq!(err.error.kind, FailureKind::SingularJacobian, "{err}");
    assert_eq!(err.error.component, Some(1));
    assert!(
        err.error.t < 0.5 && err.error.t > 0.49 && err.error.h > 0.0,
        "{err}"
    );
    let (t, z) = err.partial.last().unwrap();
    assert_eq!(t, err.error.t);
    // The partial result is the valid solution x = y = e^{−t} (tolerance as
    // for the adaptive decay).
    assert!(
        (z[0] - (-t).exp()).abs() < 1e-3 && (z[1] - z[0]).abs() < 1e-12,
        "{z:?}"
    );
    assert!(err.partial.stats.steps > 0);
}

#[test]
fn nan_residual_is_a_typed_error() {
    let err = failure(&mut NanAfter, &Options::default());
    assert_eq!(err.error.kind, FailureKind::NonFiniteResidual, "{err}");
    assert_eq!(err.error.component, Some(0));
    assert!(err.error.t <= 0.7 && err.error.t > 0.69, "{err}");

    let err = failure(&mut NanAfter, &fixed(1.0, 0.1));
    assert_eq!(err.error.kind, FailureKind::NonFiniteResidual, "{err}");
    assert!(
        (err.error.t - 0.7).abs() < 1e-9 && err.error.h == 0.1,
        "{err}"
    );
}

#[test]
fn invalid_options_are_rejected() {
    let mut p = Decay { k: 1.0, x0: 1.0 };
    for options in [
        Options {
            t_stop: -1.0,
            ..Options::default()
        },
        Options {
            atol: 0.0,
            ..Options::default()
        },
        Options {
            rtol: f64::NAN,
            ..Options::default()
        },
        fixed(1.0, 0.0),
        Options {
            step: StepControl::Adaptive {
                h_init: None,
                h_min: 1.0,
                h_max: 0.5,
            },
            ..Options::default()
        },
    ] {
        let err = failure(&mut p, &options);
        assert!(
            matches!(err.error.kind, FailureKind::InvalidInput(_)),
            "{options:?}: {err}"
        );
    }
}

/// `x' = 1` (integrated exactly by backward Euler: x = t) with root functions
/// `g0 = x² − 0.3` (nonlinear, root √0.3), `g1 = 2 (x − 0.3)` and
/// `g2 = x − 0.3` (one root), `g3 = x − 0.7`.
struct Thresholds;
impl DaeProblem for Thresholds {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 4,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0;
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = z[0] * z[0] - 0.3;
        g[1] = 2.0 * (z[0] - 0.3);
        g[2] = z[0] - 0.3;
        g[3] = z[0] - 0.7;
    }
}
impl HybridProblem for Thresholds {}

#[test]
fn roots_are_located_in_order_on_long_steps() {
    // One fixed step of 1 spans all crossings; they must come out earliest
    // first, g1 and g2 (the same root) together, each at its exact time
    // (x = t exactly), to the location tolerance 100 ε (|t| + h) ≈ 2e-14.
    let mut p = Thresholds;
    let mut stepper = BackwardEuler::new(&mut p, &fixed(1.0, 1.0)).unwrap();
    let mut found = Vec::new();
    loop {
        match stepper.step().unwrap() {
            StepOutcome::RootFound(t, _) => found.push((t, stepper.events().to_vec())),
            StepOutcome::StopReached(t) => {
                assert_eq!(t, 1.0);
                break;
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    let rising = |index| EventKind::Root {
        index,
        direction: Direction::Rising,
    };
    let expected = [
        (0.3, vec![rising(1), rising(2)]),
        (0.3f64.sqrt(), vec![rising(0)]),
        (0.7, vec![rising(3)]),
    ];
    assert_eq!(found.len(), 3, "{found:?}");
    for ((t, events), (t_exact, events_exact)) in found.iter().zip(&expected) {
        assert!(
            (t - t_exact).abs() < 2.5e-14,
            "root at {t}, exact {t_exact}"
        );
        assert_eq!(events, events_exact);
    }
}

#[test]
fn blow_up_is_a_step_size_underflow() {
    let err = failure(&mut BlowUp, &adaptive(2.0, 1e-6, 1e-9));
    assert_eq!(err.error.kind, FailureKind::StepSizeUnderflow, "{err}");
    assert_eq!(err.error.component, Some(0));
    // Steps shrink like (1 − t) until they reach 100 ε |t| near t = 1.
    assert!(err.error.t < 1.0 && 1.0 - err.error.t < 1e-10, "{err}");
    assert!(err.error.h < 1e-12, "{err}");
    let x = err.partial.last().unwrap().1[0];
    assert!(x > 20.0, "x = {x}"); // −ln(1 − t) > 23 for 1 − t < 1e-10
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

/// `x' = −x`, `0 = eʸ − c`: from `y = 0` with `c = 10⁶` the Newton step is
/// `c − 1`, and every damped step down to 1/1024 of it overflows `eʸ`.
struct ExponentialAlgebraic {
    c: f64,
}
impl DaeProblem for ExponentialAlgebraic {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = 1.0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + z[0];
        res[1] = z[1].exp() - self.c;
    }
}

#[test]
fn homotopy_finds_the_root_damped_newton_overflows_on() {
    let mut p = ExponentialAlgebraic { c: 1e6 };
    let (mut z, mut zp) = ([1.0, 0.0], [0.0, 0.0]);
    let stats =
        consistent_initialization(&mut p, 0.0, &mut z, &mut zp, &Options::default()).unwrap();
    assert_eq!(stats.homotopy_solves, 1);
    // Closed form y = ln c; the last Newton update is ≤ 1e-3 in the weighted norm
    // (rtol |y| + atol ≈ 1.4e-5), and quadratic convergence leaves far less.
    assert!((z[1] - 1e6f64.ln()).abs() < 1e-9, "y = {}", z[1]);
    assert!((zp[0] + 1.0).abs() < 1e-12);
    // A start near the root needs no homotopy.
    let (mut z, mut zp) = ([1.0, 13.0], [0.0, 0.0]);
    let stats =
        consistent_initialization(&mut p, 0.0, &mut z, &mut zp, &Options::default()).unwrap();
    assert_eq!(stats.homotopy_solves, 0);
}

/// `x' = −k x³`: from `x = 1` with `k h = 2` the predictor `x + h x'` lands at −1, and
/// Newton on the cubic `y + 2 y³ = 1` needs more than the 4 iterations allowed from there
/// (at rtol 1e-6); shorter steps start nearer and converge.
struct CubicDecay {
    k: f64,
}
impl DaeProblem for CubicDecay {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = 1.0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + self.k * z[0].powi(3);
    }
}
impl HybridProblem for CubicDecay {}

#[test]
fn a_failed_fixed_step_is_retried_in_substeps_on_the_same_grid() {
    let mut p = CubicDecay { k: 20.0 };
    let sol = simulate(&mut p, &fixed(1.0, 0.1)).expect("substeps rescue the first step");
    assert!(sol.stats.substepped >= 1, "{:?}", sol.stats);
    // The output grid is the fixed one.
    assert_eq!(sol.len(), 11);
    // Closed form x = 1 / sqrt(1 + 2 k t) = 0.15617 at t = 1; first-order backward Euler with
    // h = 0.1 on this decay: measured 0.16513 (+5.7 %), bound 10 %.
    let x_end = sol.last().unwrap().1[0];
    let exact = 1.0 / 41f64.sqrt();
    assert!(((x_end - exact) / exact).abs() < 0.1, "x(1) = {x_end}");
}

#[test]
fn a_fixed_step_newton_diverges_on_is_solved_by_the_damped_fallback() {
    // y must jump from 0 to 2 inside the step (0.5, 0.6]: from y = 0 the fresh-matrix
    // Newton correction is atan(20) (1 + 20²) / 10 ≈ 61 and diverges; the substeps meet the
    // same jump (see `JumpingInput`). Tolerances set the Newton test (rtol 1e-6, atol 1e-8).
    let mut p = JumpingInput { k: 10.0, s1: 2.0, t_jump: 0.55 };
    let h = 0.1;
    let sol = simulate(&mut p, &fixed(1.0, h)).unwrap();
    let (t, z) = sol.last().unwrap();
    assert_eq!(t, 1.0);
    // Backward Euler on x' = −x, closed form: x_n = (1 + h)^{−n}, n = 10.
    let x_be = (1.0 + h).powi(-10);
    assert!((z[0] - x_be).abs() < 1e-9, "x = {}, backward Euler {x_be}", z[0]);
    // y = s(t) at every point after the jump, to Newton's tolerance (2e-6 weighted 0.33).
    for k in 0..sol.len() {
        let (t, y) = (sol.times()[k], sol.z(k)[1]);
        let expected = if t < 0.55 { 0.0 } else { 2.0 };
        assert!((y - expected).abs() < 1e-6, "y({t}) = {y}");
    }
    // The damped iteration took the step across the jump (and the next, whose predictor
    // extrapolates the jump's rate 20 to y = 4); substeps could not.
    assert!(sol.stats.damped >= 1, "{:?}", sol.stats);
}

/// `z` at `t` interpolated linearly between the stored points around it, as a result table on
/// a grid reads a solution (`hybc simulate --interval`): the last point at or before `t`
/// (after the events there) and the next one.
fn interpolate(sol: &hyb_solver::Solution, t: f64) -> Vec<f64> {
    let times = sol.times();
    let j = times.partition_point(|&x| x <= t).clamp(1, times.len()) - 1;
    let k = (j + 1).min(times.len() - 1);
    let a = if times[k] > times[j] { (t - times[j]) / (times[k] - times[j]) } else { 0.0 };
    sol.z(j).iter().zip(sol.z(k)).map(|(x, y)| x + a * (y - x)).collect()
}

/// Every point with its time, and whether it was a left limit.
struct AllPoints(Vec<(f64, Vec<f64>, bool)>);

impl<P: ?Sized> hyb_solver::Observer<P> for AllPoints {
    fn observe(&mut self, _problem: &mut P, t: f64, z: &[f64], left_limit: bool) {
        self.0.push((t, z.to_vec(), left_limit));
    }
}

/// A recording on a grid keeps only the points that interpolation on the grid reads: the values
/// there are those of the full solution bit for bit, with events on the grid (a sampled counter,
/// time events at every grid time) and off it (a bouncing ball's impacts). The observer sees
/// every point of the full solution, in order, the left limits marked.
#[test]
fn grid_recording_keeps_what_the_grid_reads() {
    let cases: [(&str, Box<dyn Fn() -> Box<dyn HybridProblem>>, Options, f64); 2] = [
        ("sampled counter", Box::new(|| Box::new(SampledCounter::new(0.1))), fixed(2.0, 0.01), 0.1),
        ("bouncing ball", Box::new(|| Box::new(BouncingBall::new(0.8, 4))), adaptive(3.0, 1e-6, 1e-8), 0.25),
    ];
    for (name, make, options, dt) in cases {
        let full = simulate(&mut *make(), &options).unwrap();
        let mut seen = AllPoints(Vec::new());
        let recording = hyb_solver::Recording { grid: Some(dt), observer: Some(&mut seen) };
        let thin = hyb_solver::simulate_recorded(&mut *make(), &options, recording).unwrap();
        let end = full.last().unwrap().0;
        let grid: Vec<f64> = (0..).map(|k| k as f64 * dt).take_while(|&t| t < end).chain([end]).collect();
        assert!(thin.len() <= 2 * grid.len() + 1 && thin.len() < full.len() / 2, "{name}: kept {} of {}", thin.len(), full.len());
        for &t in &grid {
            let (a, b) = (interpolate(&full, t), interpolate(&thin, t));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{name} at t = {t}: {a:?} vs {b:?}");
        }
        assert_eq!(thin.last(), full.last(), "{name}: the last point");
        assert_eq!((thin.computed(), full.computed()), (full.len(), full.len()), "{name}");
        assert_eq!(seen.0.len(), full.len(), "{name}");
        for (k, (t, z, left)) in seen.0.iter().enumerate() {
            assert_eq!((*t, z.as_slice()), (full.times()[k], full.z(k)), "{name}: point {k}");
            // The first of the points at an event time (a stop on one adds a third).
            let first_of_pair = k > 0 && full.times()[k - 1] != *t && full.times().get(k + 1) == Some(t);
            assert_eq!(*left, first_of_pair, "{name}: point {k} at {t} is a left limit");
        }
    }
}
