//! Typed failures. Every failure names the time, the step size and, where
//! one can be singled out, the offending component.

use crate::solution::Solution;
use std::fmt;
use thiserror::Error;

/// What went wrong. The meaning of [`StepError::component`] depends on it.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum FailureKind {
    /// Inconsistent [`Options`](crate::Options) or problem sizes.
    #[error("invalid input: {0}")]
    InvalidInput(&'static str),
    /// The iteration (or initialization) matrix is numerically singular;
    /// `component` is the unknown (column) whose pivot vanished.
    #[error("singular iteration matrix")]
    SingularJacobian,
    /// The residual or the Jacobian was NaN or infinite; `component` is the
    /// first non-finite residual equation, or the Jacobian column.
    #[error("non-finite residual")]
    NonFiniteResidual,
    /// A root function was NaN or infinite; `component` is its index.
    #[error("non-finite root function")]
    NonFiniteRootFunction,
    /// Newton did not converge; `component` has the largest weighted update.
    #[error("Newton iteration did not converge")]
    ConvergenceFailure,
    /// The local error test failed repeatedly; `component` has the largest
    /// weighted local error.
    #[error("error test failed repeatedly")]
    ErrorTestFailure,
    /// The step size fell below the minimum; `component` as for the failure
    /// that forced the reduction.
    #[error("step size underflow")]
    StepSizeUnderflow,
    /// The damped Newton iteration for consistent initial values stalled;
    /// `component` is the residual equation with the largest magnitude.
    #[error("consistent initialization failed")]
    InitializationFailure,
    /// More than the allowed number of events at one instant; `component`
    /// is the root function that kept firing.
    #[error("event chattering: root function {root} fired {events} times at one instant")]
    EventChattering {
        /// Index into `g`.
        root: usize,
        /// Events counted at this instant.
        events: usize,
    },
    /// [`next_time_event`](crate::HybridProblem::next_time_event) returned a
    /// time not after the current one.
    #[error("time event at {time} is not after the current time")]
    InvalidTimeEvent {
        /// The returned event time.
        time: f64,
    },
    /// [`Options::max_steps`](crate::Options::max_steps) was reached.
    #[error("maximum number of steps reached")]
    TooManySteps,
    /// SUNDIALS (the [`ida`](crate::ida) backend) returned the failure
    /// flag `flag`, named `name` as in its headers (`IDA_CONV_FAIL`,
    /// `IDA_ERR_FAIL`, ...), for a cause the Rust side did not diagnose
    /// itself (a non-finite residual or a singular matrix keep their own
    /// kinds). `component` has the largest weighted local error estimate
    /// when IDA has one, or for a failed initialization the largest
    /// residual.
    #[error("SUNDIALS returned {name} ({flag})")]
    Sundials {
        /// The return flag, negative.
        flag: i32,
        /// Its name in the SUNDIALS headers.
        name: &'static str,
    },
    /// diffsol (the [`bdf`](crate::bdf) backend) failed for a reason
    /// without a kind of its own here; its message.
    #[error("diffsol: {0}")]
    Diffsol(String),
}

/// A failure of one integrator call, where it happened.
#[derive(Clone, Debug, PartialEq)]
pub struct StepError {
    /// What went wrong.
    pub kind: FailureKind,
    /// Time of the last accepted point (or of the failed initialization).
    pub t: f64,
    /// Step size of the failed attempt (0 when not stepping).
    pub h: f64,
    /// Offending component, see [`FailureKind`].
    pub component: Option<usize>,
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at t = {:e} (h = {:e})", self.kind, self.t, self.h)?;
        if let Some(c) = self.component {
            write!(f, ", component {c}")?;
        }
        Ok(())
    }
}

impl std::error::Error for StepError {}

/// A failed [`simulate`](crate::simulate): the failure and everything
/// computed before it.
#[derive(Clone, Debug, Error)]
#[error("{error}")]
pub struct SolveError {
    /// The failure.
    pub error: StepError,
    /// The solution up to the last accepted point (boxed: it is large).
    pub partial: Box<Solution>,
}
