//! End-to-end tests of the SUNDIALS IDA backend on the problems of the
//! backward Euler tests (`tests/common`), at tighter tolerances: IDA is
//! variable-order BDF, so its global error tracks the tolerance instead of
//! its square root. Each test states where its expected value comes from
//! and the tolerance; "measured" values were observed when it was written.
#![cfg(feature = "ida")]

mod common;
#[macro_use]
#[path = "common/higher_order.rs"]
mod higher_order;

higher_order_backend_tests!(simulate_ida, "IDA", 1);

use common::{BlowUp, LosesEquation, NoSolution};
use hyb_solver::ida::{simulate_ida, Ida};
use faer::MatMut;
use hyb_solver::{DaeProblem, Dims, EventOutcome, StepControl, StepOutcome};

#[test]
fn decay_order_is_above_one() {
    // IDA raises the order on a smooth problem, far above backward Euler's 1.
    let mut p = Decay { k: 2.0, x0: 1.0 };
    let mut stepper = Ida::new(&mut p, &adaptive(1.0, 1e-8, 1e-10)).unwrap();
    let mut max_order = 0;
    while let StepOutcome::InternalStep(_) = stepper.step().unwrap() {
        max_order = max_order.max(stepper.order());
    }
    assert!(max_order >= 3, "max order {max_order}");
}

#[test]
fn algebraic_loop_initialized_by_calc_ic() {
    let mut p = AlgebraicLoop {
        x0: 2.0,
        y_guess: 0.0,
    };
    let mut stepper = Ida::new(&mut p, &adaptive(2.0, 1e-9, 1e-11)).unwrap();
    let (y0, xp0) = (stepper.z()[1], stepper.zp()[0]);
    // IDACalcIC: y0 + sin y0 = 2 and x'0 = −y0, x0 kept.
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
    let y_end = stepper.z()[1];
    let y_ref = AlgebraicLoop::reference_y(y0, 2.0);
    let rel = ((y_end - y_ref) / y_ref).abs();
    eprintln!("algebraic loop: constraint {worst_constraint:e}, y(2) relative error {rel:e}");
    // Measured constraint residual 6.7e-10, y(2) error 1.2e-10; bounds 1e-8, 1e-6.
    assert!(worst_constraint < 1e-8, "constraint {worst_constraint}");
    assert!(rel < 1e-6, "y(2) = {y_end}, reference {y_ref}");
}

#[test]
fn initialization_failure_names_the_flag_and_equation() {
    let err = failure(&mut NoSolution, &Options::default());
    eprintln!("no solution: {err}");
    assert!(
        matches!(err.error.kind, FailureKind::Sundials { flag, .. } if flag < 0),
        "{err}"
    );
    assert_eq!((err.error.t, err.error.component), (0.0, Some(1)));
    assert!(err.partial.is_empty());
}

#[test]
fn singular_from_the_start_is_a_typed_error() {
    let err = failure(&mut LosesEquation { t_singular: 0.0 }, &Options::default());
    eprintln!("singular at start: {err}");
    assert_eq!(err.error.kind, FailureKind::SingularJacobian, "{err}");
    assert_eq!((err.error.t, err.error.component), (0.0, Some(1)));
}

#[test]
fn singular_mid_run_returns_partial_solution() {
    let err = failure(
        &mut LosesEquation { t_singular: 0.5 },
        &adaptive(1.0, 1e-8, 1e-10),
    );
    eprintln!("singular mid-run: {err}");
    assert_eq!(err.error.kind, FailureKind::SingularJacobian, "{err}");
    assert_eq!(err.error.component, Some(1));
    assert!(
        err.error.t < 0.5 && err.error.t > 0.49 && err.error.h > 0.0,
        "{err}"
    );
    let (t, z) = err.partial.last().unwrap();
    assert_eq!(t, err.error.t);
    // The partial result is the valid solution x = y = e^{−t}.
    assert!(
        (z[0] - (-t).exp()).abs() < 1e-6 && (z[1] - z[0]).abs() < 1e-9,
        "{z:?}"
    );
    assert!(err.partial.stats.steps > 0);
}

/// `x' = 1` whose residual panics once `t > 0.5`.
struct Panics;
impl DaeProblem for Panics {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        assert!(t <= 0.5, "model panic at t = {t}");
        res[0] = zp[0] - 1.0;
    }
}
impl HybridProblem for Panics {}

#[test]
fn panic_in_a_callback_resumes_after_ida_returns() {
    // The panic must not unwind through C; it reaches the caller intact.
    let caught = std::panic::catch_unwind(|| simulate_ida(&mut Panics, &Options::default()));
    let payload = caught.expect_err("the model panics");
    let message = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .unwrap_or("");
    assert!(message.starts_with("model panic at t = "), "{message:?}");
}

#[test]
fn fixed_step_is_rejected() {
    let options = Options {
        step: StepControl::Fixed { h: 0.01 },
        ..Options::default()
    };
    let err = failure(&mut Decay { k: 1.0, x0: 1.0 }, &options);
    assert!(
        matches!(err.error.kind, FailureKind::InvalidInput(_)),
        "{err}"
    );
}

#[test]
fn blow_up_names_the_ida_flag_and_the_largest_local_error() {
    let err = failure(&mut BlowUp, &adaptive(2.0, 1e-6, 1e-9));
    eprintln!("blow-up: {err}");
    // Steps shrink like (1 − t) until IDA's floor 100 ε · 2; IDA then gives
    // up with its own flag, and the local error estimate names x.
    assert!(
        matches!(
            err.error.kind,
            FailureKind::Sundials {
                flag: -3,
                name: "IDA_ERR_FAIL"
            }
        ),
        "{err}"
    );
    assert_eq!(err.error.component, Some(0));
    assert!(err.error.t < 1.0 && 1.0 - err.error.t < 1e-9, "{err}");
    assert!(err.error.to_string().contains("IDA_ERR_FAIL"), "{err}");
    let x = err.partial.last().unwrap().1[0];
    assert!(x > 20.0, "x = {x}"); // −ln(1 − t) > 20 for 1 − t < 2e-9
}

#[test]
fn stepper_can_move_to_another_thread() {
    // Like backward Euler's, so simulations can run on worker threads.
    fn is_send<T: Send>(_: &T) {}
    let mut p = Decay { k: 1.0, x0: 1.0 };
    let stepper = Ida::new(&mut p, &Options::default()).unwrap();
    is_send(&stepper);
    let t = std::thread::scope(|s| {
        s.spawn(move || {
            let mut stepper = stepper;
            while let Ok(StepOutcome::InternalStep(_)) = stepper.step() {}
            stepper.t()
        })
        .join()
        .unwrap()
    });
    assert_eq!(t, 1.0);
}

/// An algebraic unknown that moves from the start while the state starts at
/// rest, `z = [x, y]`: `y = r t` drives the lag `x' = y − x`, `x(0) = 0` (the
/// filter of a PID on a ramp error, `library/Control/Tests/PIDRamp.hyb`), so
/// `x'(0) = 0` and `y' = r`. At the time event `t_switch` the rate jumps from
/// `rates[0]` to `rates[1]` and the handler asks for a re-initialization (`y`
/// jumps, `x` is continuous). Closed form: `x = r0 (t − 1 + e^{−t})` before
/// the switch, `x = r1 (t − 1) + (x(ts) − r1 (ts − 1)) e^{−(t − ts)}` after
/// it. Analytic Jacobian.
struct RampLag {
    rates: [f64; 2],
    t_switch: f64,
    /// Index into `rates`: 0 before the switch, 1 from it.
    phase: usize,
}

impl RampLag {
    fn rate(&self) -> f64 {
        self.rates[self.phase]
    }

    /// The closed form `[x, y]` at `t` (after the switch from `t_switch` on).
    fn exact(&self, t: f64) -> [f64; 2] {
        let [r0, r1] = self.rates;
        let ts = self.t_switch;
        if t < ts {
            [r0 * (t - 1.0 + (-t).exp()), r0 * t]
        } else {
            let x_switch = r0 * (ts - 1.0 + (-ts).exp());
            let x = r1 * (t - 1.0) + (x_switch - r1 * (ts - 1.0)) * (ts - t).exp();
            [x, r1 * t]
        }
    }
}

impl DaeProblem for RampLag {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - (z[1] - z[0]);
        res[1] = z[1] - self.rate() * t;
    }
    fn jacobian(&mut self, _t: f64, _z: &[f64], _zp: &[f64], cj: f64, mut jac: MatMut<'_, f64>) -> bool {
        jac[(0, 0)] = cj + 1.0;
        jac[(0, 1)] = -1.0;
        jac[(1, 1)] = 1.0;
        true
    }
}

impl HybridProblem for RampLag {
    fn next_time_event(&self, t: f64) -> Option<f64> {
        (t < self.t_switch).then_some(self.t_switch)
    }
    fn handle_event(&mut self, _t: f64, event: EventKind, _z: &mut [f64]) -> EventOutcome {
        if event != EventKind::Time {
            return EventOutcome::Continue;
        }
        self.phase = 1;
        EventOutcome::Reinitialize
    }
}

#[test]
fn moving_algebraic_unknown_starts_and_restarts_on_its_slope() {
    // Before IDA was given y' (left at 0 by IDACalcIC) this failed at t = 0 with IDA_ERR_FAIL
    // (checked by disabling the slopes): with x'(0) = 0 IDA's first step is 1e-3 of the
    // interval, the estimate of y is |y'| h against rtol |y| + atol, and ten failures shrink h
    // only to 1.9e-9 (measured), far above the atol / |y'| ~ 3e-12 it needs.
    let mut p = RampLag {
        rates: [3.0, -2.0],
        t_switch: 0.5,
        phase: 0,
    };
    let reference = RampLag { ..p };
    let mut stepper = Ida::new(&mut p, &adaptive(1.0, 1e-9, 1e-11)).unwrap();
    // y'(0) = r0 = 3, from one forward difference of step √ε: measured exact (F is linear in t
    // and x); the bound 1e-6 is that difference's error on a curved F.
    let slope_at_start = stepper.zp()[1];
    assert!((slope_at_start - 3.0).abs() < 1e-6, "y'(0) = {slope_at_start}");
    let mut slope_after_switch = f64::NAN;
    let mut worst = 0.0f64;
    loop {
        let outcome = stepper.step().unwrap();
        let (t, z) = (stepper.t(), stepper.z());
        let exact = reference.exact(t);
        worst = worst.max((z[0] - exact[0]).abs()).max((z[1] - exact[1]).abs());
        match outcome {
            StepOutcome::TimeEvent(_) => {
                assert!(stepper.reinitialized());
                slope_after_switch = stepper.zp()[1];
            }
            StepOutcome::StopReached(_) => break,
            _ => {}
        }
    }
    eprintln!(
        "ramp lag: y'(0) = {slope_at_start}, y'(0.5+) = {slope_after_switch} (exact -2), \
         worst error {worst:e}, {} steps",
        stepper.stats().steps
    );
    // After the re-initialization at t = 0.5: y' = r1 = -2. Measured exact, bound as above.
    assert!((slope_after_switch + 2.0).abs() < 1e-6, "y'(0.5+) = {slope_after_switch}");
    // x and y against the closed form at every step: measured 7.5e-10, bound 1e-7 (100 rtol).
    assert!(worst < 1e-7, "worst error {worst}");
    assert_eq!(stepper.t(), 1.0);
}
