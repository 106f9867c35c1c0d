//! End-to-end tests of the diffsol BDF backend (feature `bdf`) on the
//! problems of the backward Euler and IDA tests (`tests/common`). BDF is
//! variable order, so its global error tracks the tolerance; each test
//! states where its expected value comes from and the bound; "measured"
//! values were observed when it was written.
#![cfg(feature = "bdf")]

mod common;
#[macro_use]
#[path = "common/higher_order.rs"]
mod higher_order;

higher_order_backend_tests!(simulate_bdf, "BDF", 3);

use common::BlowUp;
use hyb_solver::bdf::{simulate_bdf, BdfProblem};
use hyb_solver::{StepControl, StepOutcome};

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

