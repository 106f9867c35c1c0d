//! Hyb solver layer: integrators for hybrid DAEs behind one problem
//! interface.
//!
//! A model implements [`DaeProblem`] (the residual `F(t, z, z') = 0`, optional
//! Jacobian and root functions) and [`HybridProblem`] (event handling and
//! time events). [`simulate`] integrates it with backward Euler from
//! `t_start` to `t_stop` and returns the sampled [`Solution`]; for control
//! over each step use [`BackwardEuler`] directly.
//!
//! With the cargo feature `ida`, [`ida::simulate_ida`] and [`ida::Ida`] do
//! the same with SUNDIALS IDA (variable-order BDF): same problem traits,
//! same [`Options`], same [`Solution`] and errors.
//!
//! With the cargo feature `bdf`, [`bdf::simulate_bdf`] does the same with
//! diffsol's variable-order BDF (pure Rust), through an exact rewrite of
//! `F(t, z, z') = 0` as `M u' = f(t, u)` (see [`bdf`]).
//!
//! ```
//! use hyb_solver::{simulate, DaeProblem, Dims, HybridProblem, Options};
//!
//! /// x' = −x, x(0) = 1.
//! struct Decay;
//! impl DaeProblem for Decay {
//!     fn dims(&self) -> Dims { Dims { n_states: 1, n_algebraic: 0, n_roots: 0 } }
//!     fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) { z[0] = 1.0; }
//!     fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
//!         res[0] = zp[0] + z[0];
//!     }
//! }
//! impl HybridProblem for Decay {}
//!
//! let sol = simulate(&mut Decay, &Options { rtol: 1e-4, atol: 1e-6, ..Options::default() }).unwrap();
//! let (t, z) = sol.last().unwrap();
//! assert_eq!(t, 1.0);
//! assert!((z[0] - (-1.0f64).exp()).abs() < 1e-2);
//! ```

#[cfg(feature = "bdf")]
pub mod bdf;
mod error;
mod euler;
mod events;
#[cfg(feature = "ida")]
pub mod ida;
mod init;
mod linalg;
mod options;
mod problem;
mod roots;
mod solution;
mod sparse;

pub use error::{FailureKind, SolveError, StepError};
pub use euler::{BackwardEuler, StepOutcome};
pub use options::{LinearSolver, Options, StepControl};
pub use problem::{
    DaeProblem, Dims, Direction, EventKind, EventOutcome, FiniteDifferences, HybridProblem,
};
pub use solution::{EventRecord, Observer, Recording, Solution, Stats};

/// Integrates `problem` over `[t_start, t_stop]` with [`BackwardEuler`],
/// storing every accepted point and, at every event that changes `z` or
/// discrete state, both the left limit and the state after the handler
/// (see [`Solution`]). A failure
/// returns what was computed up to the last accepted point inside the
/// [`SolveError`].
pub fn simulate<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
) -> Result<Solution, SolveError> {
    simulate_recorded(problem, options, Recording::default())
}

/// [`simulate`], keeping the points `recording` asks for and showing every
/// point to its observer.
pub fn simulate_recorded<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
    recording: Recording<'_, P>,
) -> Result<Solution, SolveError> {
    let n = problem.dims().len();
    record(n, BackwardEuler::new(problem, options), recording)
}

/// What [`record`] needs of a stepper; every backend's stepper has these
/// as inherent methods (documented there).
pub(crate) trait Stepper {
    type Problem: ?Sized;
    fn with_problem(&mut self, f: impl FnOnce(&mut Self::Problem));
    fn step(&mut self) -> Result<StepOutcome, StepError>;
    fn t(&self) -> f64;
    fn z(&self) -> &[f64];
    fn left_limit(&self) -> &[f64];
    fn events(&self) -> &[EventKind];
    fn reinitialized(&self) -> bool;
    fn stats(&self) -> &Stats;
}

/// Forwards [`Stepper`] to the inherent methods of a stepper type.
macro_rules! impl_stepper {
    ($stepper:ident) => {
        impl<P: HybridProblem + ?Sized> Stepper for $stepper<'_, P> {
            type Problem = P;
            fn with_problem(&mut self, f: impl FnOnce(&mut P)) {
                f($stepper::problem(self))
            }
            fn step(&mut self) -> Result<StepOutcome, StepError> {
                $stepper::step(self)
            }
            fn t(&self) -> f64 {
                $stepper::t(self)
            }
            fn z(&self) -> &[f64] {
                $stepper::z(self)
            }
            fn left_limit(&self) -> &[f64] {
                $stepper::left_limit(self)
            }
            fn events(&self) -> &[EventKind] {
                $stepper::events(self)
            }
            fn reinitialized(&self) -> bool {
                $stepper::reinitialized(self)
            }
            fn stats(&self) -> &Stats {
                $stepper::stats(self)
            }
        }
    };
}
impl_stepper!(BackwardEuler);
#[cfg(feature = "ida")]
use ida::Ida;
#[cfg(feature = "ida")]
impl_stepper!(Ida);
#[cfg(feature = "bdf")]
impl<P: HybridProblem + ?Sized> Stepper for bdf::BdfStepper<'_, '_, P> {
    type Problem = P;
    fn with_problem(&mut self, f: impl FnOnce(&mut P)) {
        bdf::BdfStepper::with_problem(self, f)
    }
    fn step(&mut self) -> Result<StepOutcome, StepError> {
        bdf::BdfStepper::step(self)
    }
    fn t(&self) -> f64 {
        bdf::BdfStepper::t(self)
    }
    fn z(&self) -> &[f64] {
        bdf::BdfStepper::z(self)
    }
    fn left_limit(&self) -> &[f64] {
        bdf::BdfStepper::left_limit(self)
    }
    fn events(&self) -> &[EventKind] {
        bdf::BdfStepper::events(self)
    }
    fn reinitialized(&self) -> bool {
        bdf::BdfStepper::reinitialized(self)
    }
    fn stats(&self) -> &Stats {
        bdf::BdfStepper::stats(self)
    }
}

/// Runs a freshly created stepper (for `n` unknowns) to the end, storing
/// the points as described on [`simulate`] (those `recording` keeps) and
/// showing each to its observer. Shared by all backends.
pub(crate) fn record<S: Stepper>(
    n: usize,
    stepper: Result<S, StepError>,
    recording: Recording<'_, S::Problem>,
) -> Result<Solution, SolveError> {
    let Recording { grid, mut observer } = recording;
    let mut solution = Solution::new(n, grid);
    let fail = |error, mut partial: Solution| {
        partial.finish();
        SolveError {
            error,
            partial: Box::new(partial),
        }
    };
    let mut stepper = match stepper {
        Ok(stepper) => stepper,
        Err(error) => return Err(fail(error, solution)),
    };
    // The observer gets the problem from the stepper, so the point is copied out first.
    let mut point = vec![0.0; n];
    let mut keep = |stepper: &mut S, solution: &mut Solution, left_limit: bool| {
        let t = stepper.t();
        point.copy_from_slice(if left_limit { stepper.left_limit() } else { stepper.z() });
        if let Some(observer) = observer.as_deref_mut() {
            stepper.with_problem(|problem| observer.observe(problem, t, &point, left_limit));
        }
        solution.offer(t, &point);
    };
    keep(&mut stepper, &mut solution, false);
    loop {
        let step = stepper.step();
        solution.stats = *stepper.stats();
        let outcome = match step {
            Ok(outcome) => outcome,
            Err(error) => return Err(fail(error, solution)),
        };
        let t = stepper.t();
        if !stepper.events().is_empty() {
            // Both sides of an event that changed something, also when
            // only discrete state changed: a caller reconstructing that
            // state tells them apart by the repeated time.
            if stepper.reinitialized() || stepper.left_limit() != stepper.z() {
                keep(&mut stepper, &mut solution, true);
            }
            let events = stepper.events().iter();
            solution
                .events
                .extend(events.map(|&kind| EventRecord { t, kind }));
        }
        keep(&mut stepper, &mut solution, false);
        if let StepOutcome::StopReached(_) | StepOutcome::Terminated(_) = outcome {
            solution.finish();
            return Ok(solution);
        }
    }
}

/// Makes `(z, z')` consistent at `t`: keeps the states `x = z[..n_states]`
/// and solves `F(t, [x; y], [x'; ·]) = 0` for `y` and `x'` by damped Newton
/// (`[∂F/∂x' | ∂F/∂y] δ = −F`, step halved until `‖F‖₂` decreases), starting
/// from the values passed in. Algebraic entries of `z'` are set to zero.
/// Tolerances come from `options` (`rtol`, `atol`). Returns the work done.
pub fn consistent_initialization<P: DaeProblem + ?Sized>(
    problem: &mut P,
    t: f64,
    z: &mut [f64],
    zp: &mut [f64],
    options: &Options,
) -> Result<Stats, StepError> {
    let n = problem.dims().len();
    if z.len() != n || zp.len() != n {
        return Err(StepError {
            kind: FailureKind::InvalidInput("z and zp must have the problem's length"),
            t,
            h: 0.0,
            component: None,
        });
    }
    let mut stats = Stats::default();
    init::Initializer::new(n).solve(
        problem,
        t,
        z,
        zp,
        options,
        &mut stats,
    )?;
    Ok(stats)
}
