//! The tests that the variable-order backends (IDA, diffsol's BDF) share, as one macro over the
//! backend's `simulate` function: the same problems (`tests/common`), closed forms and bounds for
//! both. Measured values are given for both backends where they were observed.

/// Expands to the shared helpers and tests for the backend whose `simulate` function is
/// `$simulate` (`fn(&mut P, &Options) -> Result<Solution, SolveError>`) and whose display name is
/// `$name`. `$difference_evals` is the number of residual evaluations per Jacobian the
/// oscillator test allows beyond one per Newton iteration (the analytic Jacobian must be used:
/// differences would cost n = 3).
macro_rules! higher_order_backend_tests {
    ($simulate:path, $name:literal, $difference_evals:expr) => {
        use crate::common::{
            AlgebraicLoop, BadRoot, BouncingBall, Decay, NanAfter, Oscillator, SampledCounter,
            StuckClock, Toggle,
        };
        use hyb_solver::{Direction, EventKind, FailureKind, HybridProblem, Options, Solution, SolveError};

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
            match $simulate(problem, options) {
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
            let sol = $simulate(&mut p, &adaptive(1.0, 1e-8, 1e-10)).unwrap();
            let (t, z) = sol.last().unwrap();
            assert_eq!(t, 1.0);
            // Closed form x(1) = e^{-2}. Measured 4.3e-8 relative (IDA, 88 steps), 2.4e-8
            // (BDF, 84 steps); bound 1e-6.
            let rel = (z[0] / (-2.0f64).exp() - 1.0).abs();
            eprintln!("{} decay: relative error {rel:e}, {:?}", $name, sol.stats);
            assert!(rel < 1e-6, "relative error {rel}");
            // Every internal step is recorded: start + steps (the last lands on t_stop).
            assert_eq!(sol.len(), sol.stats.steps + 1, "{:?}", sol.stats);
            // No analytic Jacobian: difference quotients cost residual evaluations beyond
            // one per Newton iteration.
            let s = sol.stats;
            assert!(
                s.jacobian_evals > 0 && s.residual_evals > s.newton_iterations,
                "{s:?}"
            );
        }

        #[test]
        fn oscillator_roots_amplitude_and_energy() {
            let mut p = Oscillator {
                m: 2.0,
                k: 8.0,
                x0: 0.5,
            }; // ω = 2, period π
            let sol = $simulate(&mut p, &adaptive(10.0, 1e-8, 1e-10)).unwrap();
            // Falling zeros of x at π/4 + jπ (closed form x = x0 cos 2t).
            let zeros = falling(&sol);
            assert_eq!(zeros.len(), 3, "{zeros:?}");
            let worst_zero = zeros
                .iter()
                .enumerate()
                .map(|(j, t)| (t - (std::f64::consts::FRAC_PI_4 + j as f64 * std::f64::consts::PI)).abs())
                .fold(0.0, f64::max);
            // Amplitude: x(t) = x0 cos(2t) at every stored point.
            let max_dev = (0..sol.len())
                .map(|k| (sol.z(k)[0] - 0.5 * (2.0 * sol.times()[k]).cos()).abs())
                .fold(0.0, f64::max);
            // Energy drift over 10 s (3 periods); backward Euler loses 1% at rtol 1e-7.
            let e0 = p.energy(sol.z(0));
            let drift = (0..sol.len())
                .map(|k| (p.energy(sol.z(k)) / e0 - 1.0).abs())
                .fold(0.0, f64::max);
            eprintln!(
                "{} oscillator: zero error {worst_zero:e}, amplitude {max_dev:e}, energy drift {drift:e}, {:?}",
                $name, sol.stats
            );
            // Measured: zeros 2.8e-8 (IDA), 3.7e-8 (BDF); amplitude 1.8e-7, 5.6e-7 (backward
            // Euler 2.5e-3); energy drift 7.6e-7, 2.3e-6 (backward Euler 1.06e-2).
            assert!(worst_zero < 1e-6, "zeros {zeros:?}");
            assert!(max_dev < 5e-6, "max deviation {max_dev}");
            assert!(drift < 1e-5, "energy drift {drift}");
            // The analytic Jacobian is used: difference quotients would add n = 3 residual
            // evaluations per Jacobian (IDA measured 710 evaluations for 708 Newton iterations
            // and 37 Jacobians).
            let st = sol.stats;
            assert!(
                st.residual_evals < st.newton_iterations + $difference_evals * st.jacobian_evals,
                "{st:?}"
            );
        }

        #[test]
        fn bouncing_ball_impact_times() {
            let mut p = BouncingBall::new(0.8, 3);
            let sol = $simulate(&mut p, &adaptive(10.0, 1e-10, 1e-10)).unwrap();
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
                "{} bouncing ball: worst relative impact error {worst:e}, {:?}",
                $name, sol.stats
            );
            // Measured 3.8e-14 relative in 110 steps (IDA: free flight is quadratic, which
            // BDF of order ≥ 2 integrates exactly, and IDA locates the root to rounding),
            // 3.8e-10 in 145 (diffsol, on its interpolant); bound 1e-6, for which backward
            // Euler needs 7.7e6 steps.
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
            let sol = $simulate(&mut p, &adaptive(1.0, 1e-6, 1e-9)).unwrap();
            // Time events at k·0.1, bit for bit as the problem computes them.
            let expected: Vec<f64> = (1..=10).map(|k| k as f64 * 0.1).collect();
            assert_eq!(p.event_times, expected);
            let recorded: Vec<f64> = sol.events.iter().map(|e| e.t).collect();
            assert_eq!(recorded, expected);
            // x' piecewise constant: x(1) = 0.1 · 10·9/2 = 4.5; BDF is exact on it up to
            // rounding (bound 1e-12).
            let (t, z) = sol.last().unwrap();
            assert_eq!(t, 1.0);
            eprintln!("{} sampled counter: x(1) - 4.5 = {:e}", $name, z[0] - 4.5);
            assert!((z[0] - 4.5).abs() < 1e-12, "x(1) = {}", z[0]);
        }

        #[test]
        fn backends_agree_within_tolerance() {
            // Same tolerances for both; the variable-order backend is far more accurate, so
            // the difference is backward Euler's first-order global error, relative to the
            // largest |z| (measured against IDA: decay 1.1e-4, oscillator 1.4e-3, bouncing
            // ball 1.7e-4, sampled counter 2e-16, algebraic loop 5.7e-5; against BDF: 1.1e-4,
            // 1.3e-3, 1.9e-4, 6e-16, 4.9e-5).
            fn compare<P: HybridProblem>(name: &str, mut make: impl FnMut() -> P, t_stop: f64, bound: f64) {
                let be = hyb_solver::simulate(&mut make(), &adaptive(t_stop, 1e-8, 1e-10)).unwrap();
                let other = $simulate(&mut make(), &adaptive(t_stop, 1e-8, 1e-10)).unwrap();
                let (t_be, z_be) = be.last().unwrap();
                let (t_other, z_other) = other.last().unwrap();
                // t_stop, or the terminating event's time.
                assert!(
                    (t_be - t_other).abs() <= bound * t_stop,
                    "{name}: {t_be} vs {t_other}"
                );
                let scale = z_other.iter().fold(1e-3f64, |m, z| m.max(z.abs()));
                let diff = z_be
                    .iter()
                    .zip(z_other)
                    .map(|(a, b)| (a - b).abs() / scale)
                    .fold(0.0, f64::max);
                eprintln!(
                    "{name}: backward Euler/{} difference {diff:e} (BE {} steps, {} {})",
                    $name, be.stats.steps, $name, other.stats.steps
                );
                assert!(
                    diff < bound,
                    "{name}: difference {diff}, {z_be:?} vs {z_other:?}"
                );
                let events = |s: &Solution| s.events.iter().map(|e| e.kind).collect::<Vec<_>>();
                assert_eq!(events(&be), events(&other), "{name}");
                for (a, b) in be.events.iter().zip(&other.events) {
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
            eprintln!("{} NaN: {err}", $name);
            assert_eq!(err.error.kind, FailureKind::NonFiniteResidual, "{err}");
            assert_eq!(err.error.component, Some(0));
            // x' = −√(0.7 − t) is NaN past t = 0.7.
            assert!(err.error.t <= 0.7 && err.error.t > 0.69, "{err}");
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

        #[test]
        fn non_finite_root_function_is_a_typed_error() {
            let err = failure(&mut BadRoot, &Options::default());
            eprintln!("{} bad root: {err}", $name);
            assert_eq!(err.error.kind, FailureKind::NonFiniteRootFunction, "{err}");
            assert_eq!(err.error.component, Some(0));
            assert!(err.error.t < 1.0, "{err}");
        }
    };
}
