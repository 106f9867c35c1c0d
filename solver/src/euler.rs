//! Backward (implicit) Euler for `F(t, z, z') = 0` with events.
//!
//! See [`BackwardEuler`] for the method.

use crate::error::{FailureKind, StepError};
use crate::events::{next_time_event, Instant};
use crate::init::{residual_norm, Initializer};
use crate::linalg::{LinearSystem, Matrix};
use crate::options::{largest_weighted, wrms, wrms_norm, Options, StepControl};
use crate::problem::{Dims, EventKind, EventOutcome, HybridProblem};
use crate::roots::RootFinder;
use crate::solution::Stats;

/// Newton tolerance in the weighted norm: a third of the error test's.
const EPS_NEWTON: f64 = 0.33;
/// A fixed-step Newton solve that needs this many iterations marks the
/// iteration matrix as stale: it is remade before the next attempt, once it
/// has served [`MIN_MATRIX_AGE`] steps (with error control, step-size changes
/// remake it often enough, and an early remake upset the step-size sequence
/// of a shifting driveline into underflow). Without it a matrix made in one operating point
/// (a sample event every 10 ms moves the point a little each time) was kept
/// for thousands of steps at a contraction of ~0.2, five iterations a step.
const SLOW_NEWTON_ITERATIONS: usize = 3;
/// Steps a matrix serves before slow convergence may replace it: a bound on
/// the cost of remaking it where even a fresh matrix converges slowly.
const MIN_MATRIX_AGE: usize = 10;
/// Convergence-rate factor `ρ/(1−ρ)` assumed for a fresh matrix.
const UNKNOWN_RATE: f64 = 20.0;
/// Iterations of the damped Newton fallback of a fixed step, each with a fresh matrix.
const DAMPED_ITERATIONS: usize = 30;
/// Smallest damping factor of its line search before it gives up.
const MIN_DAMPING: f64 = 1.0 / 1024.0;

/// Why [`BackwardEuler::step`] returned.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum StepOutcome {
    /// An accepted step ended at this time.
    InternalStep(f64),
    /// A state event at `t`, root function `index` (the lowest-numbered of
    /// those that fired; see [`BackwardEuler::events`]). Already handled.
    RootFound(f64, usize),
    /// A time event at exactly this time. Already handled.
    TimeEvent(f64),
    /// `t_stop` reached; further calls return this again.
    StopReached(f64),
    /// The event handler asked to stop at this time.
    Terminated(f64),
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Status {
    Running,
    Stopped,
    Terminated,
}

/// Backward Euler stepper over a [`HybridProblem`]. Created at `t_start`
/// with consistent initial values; [`step`](Self::step) advances to the next
/// accepted step or event.
///
/// ```
/// use hyb_solver::{BackwardEuler, DaeProblem, Dims, HybridProblem, Options, StepOutcome};
/// # struct Decay;
/// # impl DaeProblem for Decay {
/// #     fn dims(&self) -> Dims { Dims { n_states: 1, n_algebraic: 0, n_roots: 0 } }
/// #     fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) { z[0] = 1.0; }
/// #     fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
/// #         res[0] = zp[0] + z[0];
/// #     }
/// # }
/// # impl HybridProblem for Decay {}
/// let mut problem = Decay; // x' = −x, x(0) = 1
/// let mut stepper = BackwardEuler::new(&mut problem, &Options::default())?;
/// let mut peak_step = 0.0f64;
/// while let StepOutcome::InternalStep(_) = stepper.step()? {
///     peak_step = peak_step.max(stepper.step_size());
/// }
/// assert_eq!(stepper.t(), 1.0);
/// assert!(peak_step > 1e-3);
/// # Ok::<(), hyb_solver::StepError>(())
/// ```
///
/// A step from `(t_n, z_n)` to `t_{n+1} = t_n + h` solves
///
/// ```text
///     F(t_{n+1}, z_{n+1}, (z_{n+1} − z_n) / h) = 0
/// ```
///
/// by Newton's method with the iteration matrix `J = ∂F/∂z + cj ∂F/∂z'`,
/// `cj = 1/h`. `J` is kept (LU-factored) across steps and re-evaluated only
/// when Newton fails with a stale `J`, or when `cj` left `[0.6, 1.67]·cj_J`;
/// with a stale `cj_J` the update is scaled by `2 / (1 + cj/cj_J)`, which
/// corrects the mismatch for the dominant `∂F/∂z'` part (as in IDA).
///
/// Newton stops when `ρ/(1 − ρ) ‖δ_m‖ ≤ 0.33`, with the convergence rate
/// `ρ = (‖δ_m‖/‖δ_0‖)^{1/m}` carried over from step to step, or directly when
/// `‖δ_0‖ ≤ 0.33·10⁻⁴`; it fails when `ρ > 0.9` or after
/// [`Options::max_newton_iterations`].
///
/// Local error: with the explicit predictor `z^P = z_n + h z'_n`,
/// `z_{n+1} − z^P = h (z'_{n+1} − z'_n) ≈ h² z''`, while backward Euler's
/// local truncation error is `−h²/2 z''`; hence
/// `est = ‖(z_{n+1} − z^P)/2‖`. A step is accepted when `est ≤ 1`; the next
/// step is `h · clamp(0.9/√est, 0.2, 5)` (not grown after a failure, kept
/// when the factor is in `[1, 1.5)` so `J` can be reused). Algebraic
/// components enter the predictor only once `y'` is known from a previous
/// step, i.e. not on the first step after (re-)initialization. The error
/// test weighs the states, and the algebraic components the problem marks
/// ([`DaeProblem::error_test_mask`](crate::DaeProblem::error_test_mask):
/// those computed from derivatives) with their estimate multiplied by
/// `min(h, 1)` (`h` in the problem's time unit), as RADAU5 weighs index-2
/// components: besides the `O(h²)` curvature, the predictor difference of
/// such a `y` holds offsets that do not shrink with the step, the
/// inconsistency of the linear interpolant at a located root and the Newton
/// error left in the previous point (measured: unscaled, they made the step
/// collapse on Andrews' multipliers, the pendulum's accelerations and the
/// CVT/HSF component tests; scaled, the offset's share goes to zero with
/// `h`). Algebraic components that
/// follow the states (`y = g(t, x)`) are as accurate as the states and stay
/// out of the test, as do all with [`Options::suppress_algebraic_error`].
///
/// The method is first order: the error test bounds the local error per
/// step, so the step is `O(√tol)` and the global error of the states
/// `O(√tol)` too (100 times tighter tolerances, 10 times smaller error;
/// `solver/tests/solver.rs` measures it on closed forms). Accurate results
/// need tight `rtol`/`atol` (or a higher-order backend).
///
/// Events. After each step the root functions are evaluated at its end; a
/// sign change (relative to the side each `g_i` was on) is located on the
/// step's linear interpolant by the Illinois method to within
/// `100 ε (|t| + h)`, and the step is cut back to the crossing side of that
/// bracket. Steps are shortened to land exactly on time events and
/// `t_stop`. The handler's answer may re-initialize (`x` kept, `y` and `x'`
/// solved again); roots whose sign the handler changed then fire again at
/// the same instant (event iteration). More than
/// [`Options::max_event_iterations`] rounds in a chain of events each within
/// `1000 ε (|t| + h)` of the previous one is [`FailureKind::EventChattering`].
/// After a re-initialization the step restarts at most at the initial-step
/// heuristic, so short motions after a `reinit` (a small hop) are not
/// stepped over.
pub struct BackwardEuler<'p, P: HybridProblem + ?Sized> {
    problem: &'p mut P,
    options: Options,
    dims: Dims,
    status: Status,
    t: f64,
    /// Step size to try next (adaptive) or the fixed step.
    h: f64,
    z: Vec<f64>,
    zp: Vec<f64>,
    /// `z(t⁻)` before the last event.
    z_left: Vec<f64>,
    /// `z`, `zp` kept while a failed fixed step is retried in substeps.
    z_save: Vec<f64>,
    zp_save: Vec<f64>,
    /// Trial point of the damped Newton fallback's line search.
    z_trial: Vec<f64>,
    zp_trial: Vec<f64>,
    /// Whether `zp` of algebraic components comes from a step.
    algebraic_rates: bool,
    linear: LinearSystem,
    /// The previous iteration matrix and its `cj`, kept when a step of another size needed a
    /// new one (fixed steps cut short at events alternate between two sizes).
    linear_spare: LinearSystem,
    cj_spare: Option<f64>,
    init: Initializer,
    /// `cj` of the factored matrix; `None` when no valid factorization.
    cj_matrix: Option<f64>,
    /// `stats.steps` when the matrix was made, and whether the last solve converged slowly.
    matrix_step: usize,
    slow_convergence: bool,
    /// `ρ/(1−ρ)` of the last Newton iteration.
    rate: f64,
    z_new: Vec<f64>,
    zp_new: Vec<f64>,
    z_pred: Vec<f64>,
    res: Vec<f64>,
    delta: Vec<f64>,
    w: Vec<f64>,
    increment: Vec<f64>,
    roots: RootFinder,
    next_time: Option<f64>,
    /// Events handled by the last `step` call.
    fired: Vec<EventKind>,
    /// The handler asked for a re-initialization during the last step.
    reinitialized: bool,
    /// Components in the local error test ([`DaeProblem::error_test_mask`]).
    tested: Vec<bool>,
    /// Nominal magnitudes that scale `atol` ([`DaeProblem::nominal`]).
    nominal: Vec<f64>,
    /// Root-event rounds at the current instant.
    instant: Instant,
    stats: Stats,
}

impl<'p, P: HybridProblem + ?Sized> BackwardEuler<'p, P> {
    /// Validates `options`, takes the problem's start values at `t_start`,
    /// makes them consistent (see [`consistent_initialization`](crate::consistent_initialization))
    /// and evaluates the root functions (roots exactly zero there stay
    /// inactive until they leave zero).
    pub fn new(problem: &'p mut P, options: &Options) -> Result<Self, StepError> {
        let t = options.t_start;
        let input = |kind| StepError {
            kind,
            t,
            h: 0.0,
            component: None,
        };
        options.validate().map_err(input)?;
        let dims = problem.dims();
        if dims.is_empty() {
            return Err(input(FailureKind::InvalidInput(
                "the problem has no unknowns",
            )));
        }
        let n = dims.len();
        let nominal = crate::problem::nominal_of(&*problem);
        let v = || vec![0.0; n];
        let mut s = Self {
            problem,
            options: *options,
            dims,
            status: Status::Running,
            t,
            h: 0.0,
            z: v(),
            zp: v(),
            z_left: v(),
            z_save: v(),
            zp_save: v(),
            z_trial: v(),
            zp_trial: v(),
            algebraic_rates: false,
            linear: LinearSystem::new(n),
            linear_spare: LinearSystem::new(n),
            cj_spare: None,
            init: Initializer::new(n),
            cj_matrix: None,
            matrix_step: 0,
            slow_convergence: false,
            rate: UNKNOWN_RATE,
            z_new: v(),
            zp_new: v(),
            z_pred: v(),
            res: v(),
            delta: v(),
            w: v(),
            increment: v(),
            roots: RootFinder::new(n, dims.n_roots),
            next_time: None,
            // Room for one round of every root plus a time event, so that
            // handling events does not allocate either.
            fired: Vec::with_capacity(dims.n_roots + 1),
            reinitialized: false,
            tested: vec![true; n],
            nominal,
            instant: Instant::new(),
            stats: Stats::default(),
        };
        s.problem.error_test_mask(&mut s.tested);
        s.problem.initial_values(t, &mut s.z, &mut s.zp);
        s.init.solve_with_initial_equations(s.problem, t, &mut s.z, &mut s.zp, &s.options, &mut s.stats)?;
        match s.problem.handle_event(t, EventKind::Initial, &mut s.z) {
            EventOutcome::Continue => {}
            EventOutcome::Reinitialize => s.reinitialize()?,
            EventOutcome::Terminate => s.status = Status::Terminated,
        }
        s.roots
            .update(s.problem, t, &s.z, &s.zp, &mut s.stats, &mut s.fired)
            .map_err(|e| s.error(e, 0.0))?;
        s.next_time = s.query_time_event()?;
        s.h = match options.step {
            StepControl::Fixed { h }
            | StepControl::Adaptive {
                h_init: Some(h), ..
            } => h,
            StepControl::Adaptive { h_init: None, .. } => s.start_step(),
        };
        Ok(s)
    }

    /// Current time.
    /// The problem being solved (for an observer of the points).
    pub(crate) fn problem(&mut self) -> &mut P {
        self.problem
    }

    pub fn t(&self) -> f64 {
        self.t
    }

    /// `z` at the current time (after the handler at an event).
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// `z'` at the current time (algebraic entries only meaningful after a step).
    pub fn zp(&self) -> &[f64] {
        &self.zp
    }

    /// `z(t⁻)`, the state before the handler of the last event.
    pub fn left_limit(&self) -> &[f64] {
        &self.z_left
    }

    /// Events handled by the last [`step`](Self::step) call, in order.
    pub fn events(&self) -> &[EventKind] {
        &self.fired
    }

    /// Whether the handler asked for a re-initialization in the last
    /// [`step`](Self::step) call (discrete state or `z` changed).
    pub fn reinitialized(&self) -> bool {
        self.reinitialized
    }

    /// Work counters so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Step size the next step will try.
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// Advances by one accepted step, stopping early at the first state
    /// event on it, exactly at time events and at `t_stop`. Events are
    /// handled (and `z` re-initialized) before returning.
    pub fn step(&mut self) -> Result<StepOutcome, StepError> {
        self.fired.clear();
        self.reinitialized = false;
        match self.status {
            Status::Stopped => return Ok(StepOutcome::StopReached(self.t)),
            Status::Terminated => return Ok(StepOutcome::Terminated(self.t)),
            Status::Running => {}
        }
        if self.next_time == Some(self.t) {
            return self.time_event();
        }
        if self.t >= self.options.t_stop {
            // Only after an event at t_stop itself.
            self.status = Status::Stopped;
            return Ok(StepOutcome::StopReached(self.t));
        }
        if self.stats.steps >= self.options.max_steps {
            return Err(StepError {
                kind: FailureKind::TooManySteps,
                t: self.t,
                h: self.h,
                component: None,
            });
        }
        let target = self
            .next_time
            .map_or(self.options.t_stop, |te| te.min(self.options.t_stop));
        let t_new = self.advance(target)?;
        self.stats.steps += 1;
        self.algebraic_rates = true;

        let t_lo = self.t;
        let root = self
            .roots
            .find(
                self.problem,
                t_lo,
                &self.z,
                t_new,
                &self.z_new,
                &self.zp_new,
                &mut self.stats,
                &mut self.fired,
            )
            .map_err(|e| self.error(e, t_new - t_lo))?;
        std::mem::swap(&mut self.zp, &mut self.zp_new);
        if let Some(t_root) = root {
            self.t = t_root;
            std::mem::swap(&mut self.z, &mut self.roots.z_root);
            return self.root_event();
        }
        self.t = t_new;
        std::mem::swap(&mut self.z, &mut self.z_new);
        if self.next_time == Some(self.t) {
            return self.time_event();
        }
        if self.t == self.options.t_stop {
            self.status = Status::Stopped;
            return Ok(StepOutcome::StopReached(self.t));
        }
        Ok(StepOutcome::InternalStep(self.t))
    }

    fn error(&self, (kind, component): (FailureKind, usize), h: f64) -> StepError {
        StepError {
            kind,
            t: self.t,
            h,
            component: Some(component),
        }
    }

    /// Step size for a (re)start from `(z, z')`: the fixed step, or
    /// `min(10⁻³ (t_stop − t_start), 0.5/‖x'‖)` (first order: `h ‖x'‖ ≈ 0.5`
    /// keeps the first error estimate moderate).
    fn start_step(&mut self) -> f64 {
        let StepControl::Adaptive { h_min, h_max, .. } = self.options.step else {
            return self.h;
        };
        self.options.weights(&self.z, &self.nominal, &mut self.w);
        let ns = self.dims.n_states;
        let (norm, _) = wrms(&self.zp[..ns], &self.w[..ns]);
        let h = 1e-3 * (self.options.t_stop - self.options.t_start);
        let h = if norm > 0.0 { h.min(0.5 / norm) } else { h };
        h.clamp(h_min, h_max)
    }

    /// The problem's next time event after `t`, which must be later.
    fn query_time_event(&self) -> Result<Option<f64>, StepError> {
        next_time_event(self.problem, self.t)
    }

    /// Consistent `y`, `x'` for the current `x`. The iteration matrix is
    /// kept: the Newton iteration refreshes it when it no longer converges.
    fn reinitialize(&mut self) -> Result<(), StepError> {
        self.algebraic_rates = false;
        self.init.solve(
            self.problem,
            self.t,
            &mut self.z,
            &mut self.zp,
            &self.options,
            &mut self.stats,
        )
    }

    /// Takes one accepted step towards `target` (landing on it exactly when
    /// within reach), retrying with smaller steps after failures. On success
    /// `z_new`, `zp_new` hold the solution at the returned time.
    fn advance(&mut self, target: f64) -> Result<f64, StepError> {
        let adaptive = match self.options.step {
            StepControl::Fixed { .. } => None,
            StepControl::Adaptive { h_min, h_max, .. } => Some((h_min, h_max)),
        };
        // Below this a step no longer advances t reliably.
        let floor = adaptive.map_or(0.0, |(h_min, _)| {
            h_min
                .max(100.0 * f64::EPSILON * self.t.abs())
                .max(f64::MIN_POSITIVE)
        });
        let mut h = self.h.max(floor);
        let mut failures = 0;
        loop {
            let rest = target - self.t;
            let (h_try, t_new) = if h * (1.0 + 1e-8) >= rest {
                (rest, target)
            } else if adaptive.is_some() && 2.0 * h > rest {
                // Two even steps instead of a full one and a sliver.
                (0.5 * rest, self.t + 0.5 * rest)
            } else {
                (h, self.t + h)
            };
            let result = self.attempt(t_new, h_try);
            if result.is_err() {
                self.stats.newton_failures += 1;
            }
            let Some((_, h_max)) = adaptive else {
                if let Err(e) = result {
                    if self.substeps(t_new).is_err() {
                        self.damped_newton(t_new, h_try).map_err(|_| self.error(e, h_try))?;
                        self.stats.damped += 1;
                    }
                }
                return Ok(t_new);
            };
            let failure = match result {
                Ok((est, _)) if est <= 1.0 => {
                    let grow = if est > 0.0 {
                        (0.9 / est.sqrt()).min(5.0)
                    } else {
                        5.0
                    };
                    let grow = if failures > 0 { grow.min(1.0) } else { grow };
                    let grow = if (1.0..1.5).contains(&grow) {
                        1.0
                    } else {
                        grow.max(0.2)
                    };
                    // A step shortened to land on `target` says nothing against `h`.
                    self.h = if h_try < h && grow >= 1.0 {
                        h
                    } else {
                        (h_try * grow).min(h_max)
                    };
                    return Ok(t_new);
                }
                Ok((est, component)) => {
                    self.stats.rejected_steps += 1;
                    h = h_try
                        * if est.is_finite() {
                            (0.9 / est.sqrt()).clamp(0.1, 0.9)
                        } else {
                            0.1
                        };
                    (FailureKind::ErrorTestFailure, component)
                }
                Err(failure) => {
                    h = 0.25 * h_try;
                    failure
                }
            };
            failures += 1;
            if failures >= self.options.max_step_failures {
                return Err(self.error(failure, h_try));
            }
            if h < floor {
                // A structural cause says more than "underflow".
                let kind = match failure.0 {
                    FailureKind::NonFiniteResidual | FailureKind::SingularJacobian => failure.0,
                    _ => FailureKind::StepSizeUnderflow,
                };
                return Err(self.error((kind, failure.1), h_try));
            }
        }
    }

    /// After a failed fixed step: the same interval in 2, 4, 8 and 16 equal
    /// substeps, so the grid is kept (a mode switch inside the step, such as
    /// a torque clamp becoming active, can need a shorter step). `t`, `z`,
    /// `zp` are left as they were; `z_new`, `zp_new` hold the end.
    fn substeps(&mut self, t_new: f64) -> Result<(), (FailureKind, usize)> {
        let t0 = self.t;
        self.z_save.copy_from_slice(&self.z);
        self.zp_save.copy_from_slice(&self.zp);
        let mut result = Err((FailureKind::ConvergenceFailure, 0));
        for level in 1..=4 {
            let m = 1usize << level;
            result = Ok(());
            for i in 1..=m {
                let t_i = if i == m { t_new } else { t0 + (t_new - t0) * i as f64 / m as f64 };
                if let Err(e) = self.attempt(t_i, t_i - self.t) {
                    result = Err(e);
                    break;
                }
                self.t = t_i;
                self.z.copy_from_slice(&self.z_new);
                self.zp.copy_from_slice(&self.zp_new);
            }
            self.t = t0;
            self.z.copy_from_slice(&self.z_save);
            self.zp.copy_from_slice(&self.zp_save);
            if result.is_ok() {
                self.stats.substepped += 1;
                break;
            }
        }
        result
    }

    /// The last resort of a failed fixed step, after [`substeps`](Self::substeps) (which keep
    /// the results of steps they solve, and resolve a mode switch inside the step better;
    /// tried first, this fallback took 73 instead of 128 residual evaluations on
    /// `JumpingInput` of the tests, while no fixed step of the test models needs either): the same
    /// step by Newton's method with a fresh matrix at every iterate and a backtracking line
    /// search on `‖F‖₂` (the full correction, halved until the residual decreases by the
    /// Armijo factor `1 − 10⁻⁴ λ`). A jump of an input without an event or a kink of `max()`
    /// can put the predictor where the undamped iteration overshoots and diverges. Converged
    /// when a full correction is within the Newton tolerance. `z_new`, `zp_new` hold the end.
    fn damped_newton(&mut self, t_new: f64, h: f64) -> Result<(), (FailureKind, usize)> {
        let cj = 1.0 / h;
        self.predict(h);
        self.z_new.copy_from_slice(&self.z_pred);
        self.set_rates(cj);
        let mut norm = residual_norm(self.problem, t_new, &self.z_new, &self.zp_new, &mut self.res, &mut self.stats)
            .map_err(|i| (FailureKind::NonFiniteResidual, i))?;
        for _ in 0..DAMPED_ITERATIONS {
            self.stats.newton_iterations += 1;
            self.factor_at_iterate(t_new, cj)?;
            for (d, r) in self.delta.iter_mut().zip(&self.res) {
                *d = -r;
            }
            self.linear.solve(&mut self.delta);
            let (step, imax) = wrms(&self.delta, &self.w);
            if !step.is_finite() {
                return Err((FailureKind::ConvergenceFailure, imax));
            }
            let mut lambda = 1.0;
            loop {
                for i in 0..self.z.len() {
                    self.z_trial[i] = self.z_new[i] + lambda * self.delta[i];
                    self.zp_trial[i] = cj * (self.z_trial[i] - self.z[i]);
                }
                let trial = residual_norm(self.problem, t_new, &self.z_trial, &self.zp_trial, &mut self.res, &mut self.stats);
                if let Ok(trial) = trial {
                    if trial <= (1.0 - 1e-4 * lambda) * norm {
                        norm = trial;
                        break;
                    }
                }
                lambda *= 0.5;
                if lambda < MIN_DAMPING {
                    return Err((FailureKind::ConvergenceFailure, imax));
                }
            }
            std::mem::swap(&mut self.z_new, &mut self.z_trial);
            std::mem::swap(&mut self.zp_new, &mut self.zp_trial);
            if lambda == 1.0 && step <= EPS_NEWTON {
                return Ok(());
            }
        }
        Err((FailureKind::ConvergenceFailure, 0))
    }

    /// Evaluates and factors `J` at the current iterate `z_new`, `zp_new` (whose residual is
    /// in `res`); the matrix then serves the following steps as usual.
    fn factor_at_iterate(&mut self, t_new: f64, cj: f64) -> Result<(), (FailureKind, usize)> {
        self.cj_matrix = None;
        self.rate = UNKNOWN_RATE;
        for i in 0..self.z.len() {
            let size = self.z_new[i].abs().max((self.zp_new[i] / cj).abs());
            self.increment[i] = (f64::EPSILON.sqrt() * size).max(1.0 / self.w[i]);
        }
        self.linear.setup(
            self.problem,
            Matrix::Iteration { cj },
            t_new,
            &self.z_new,
            &self.zp_new,
            &self.res,
            &self.increment,
            &mut self.stats,
        )?;
        self.cj_matrix = Some(cj);
        self.matrix_step = self.stats.steps;
        self.slow_convergence = false;
        Ok(())
    }

    /// The predictor `z^P = z + h z'` (algebraic rates only once known from a step) and the
    /// error weights at `z`.
    fn predict(&mut self, h: f64) {
        let ns = self.dims.n_states;
        for i in 0..self.z.len() {
            let rate = if i < ns || self.algebraic_rates {
                self.zp[i]
            } else {
                0.0
            };
            self.z_pred[i] = self.z[i] + h * rate;
        }
        self.options.weights(&self.z, &self.nominal, &mut self.w);
    }

    /// One backward Euler attempt to `t_new = t + h`. Returns the weighted
    /// local error estimate and its largest component.
    fn attempt(&mut self, t_new: f64, h: f64) -> Result<(f64, usize), (FailureKind, usize)> {
        let cj = 1.0 / h;
        let ns = self.dims.n_states;
        self.predict(h);
        let stale = |cj_matrix: f64| !(0.6..=1.67).contains(&(cj / cj_matrix));
        let mut fresh = false;
        let fixed = matches!(self.options.step, StepControl::Fixed { .. });
        if fixed && self.slow_convergence && self.stats.steps >= self.matrix_step + MIN_MATRIX_AGE {
            self.refresh(t_new, cj)?;
            fresh = true;
        } else if self.cj_matrix.is_none_or(stale) {
            // The matrix of the step size before a short step (to an event) serves again after it.
            std::mem::swap(&mut self.linear, &mut self.linear_spare);
            std::mem::swap(&mut self.cj_matrix, &mut self.cj_spare);
            if self.cj_matrix.is_none_or(stale) {
                self.refresh(t_new, cj)?;
                fresh = true;
            }
        }
        loop {
            match self.newton(t_new, cj) {
                Ok(()) => break,
                Err(_) if !fresh => {
                    self.refresh(t_new, cj)?;
                    fresh = true;
                }
                Err(e) => return Err(e),
            }
        }
        for i in 0..ns {
            self.delta[i] = 0.5 * (self.z_new[i] - self.z_pred[i]);
        }
        // The predictor difference of an algebraic unknown also holds offsets independent of
        // `h` (an interpolated, inconsistent point after a root; the Newton error left in
        // `y_n`): unscaled, it stayed above 1 after every rejection and the step collapsed
        // (Andrews' multipliers at h = 2.5e-10, a flywheel's acceleration after a root).
        // Scaled by `h`, as RADAU5 weighs index-2 components (Hairer and Wanner, Solving
        // ODEs II, section IV.8), the estimate goes to zero with the step.
        let algebraic_scale = h.min(1.0);
        let test_algebraic = self.algebraic_rates && !self.options.suppress_algebraic_error;
        for i in ns..self.z.len() {
            self.delta[i] = if test_algebraic && self.tested[i] {
                algebraic_scale * 0.5 * (self.z_new[i] - self.z_pred[i])
            } else {
                0.0
            };
        }
        Ok(wrms(&self.delta, &self.w))
    }

    /// Re-evaluates and factors `J` at the predictor.
    fn refresh(&mut self, t_new: f64, cj: f64) -> Result<(), (FailureKind, usize)> {
        self.cj_matrix = None;
        self.rate = UNKNOWN_RATE;
        self.z_new.copy_from_slice(&self.z_pred);
        self.set_rates(cj);
        residual_norm(
            self.problem,
            t_new,
            &self.z_new,
            &self.zp_new,
            &mut self.res,
            &mut self.stats,
        )
        .map_err(|i| (FailureKind::NonFiniteResidual, i))?;
        self.factor_at_iterate(t_new, cj)
    }

    /// `z'_new = cj (z_new − z)`.
    fn set_rates(&mut self, cj: f64) {
        for ((zp, zn), z) in self.zp_new.iter_mut().zip(&self.z_new).zip(&self.z) {
            *zp = cj * (zn - z);
        }
    }

    /// Newton iteration from the predictor (see the type's docs).
    fn newton(&mut self, t_new: f64, cj: f64) -> Result<(), (FailureKind, usize)> {
        let cj_matrix = self.cj_matrix.unwrap_or(cj);
        let correction = 2.0 / (1.0 + cj / cj_matrix);
        // With a fixed step no error test follows to catch an inaccurate iterate, so the
        // convergence rate is measured afresh in every solve (at least two iterations) rather
        // than carried over from the last step.
        if matches!(self.options.step, StepControl::Fixed { .. }) {
            self.rate = UNKNOWN_RATE;
        }
        self.z_new.copy_from_slice(&self.z_pred);
        let mut first = 0.0;
        for m in 0..self.options.max_newton_iterations {
            self.stats.newton_iterations += 1;
            self.set_rates(cj);
            residual_norm(
                self.problem,
                t_new,
                &self.z_new,
                &self.zp_new,
                &mut self.res,
                &mut self.stats,
            )
            .map_err(|i| (FailureKind::NonFiniteResidual, i))?;
            for (d, r) in self.delta.iter_mut().zip(&self.res) {
                *d = -r;
            }
            self.linear.solve(&mut self.delta);
            for (z, d) in self.z_new.iter_mut().zip(&mut self.delta) {
                *d *= correction;
                *z += *d;
            }
            let norm = wrms_norm(&self.delta, &self.w);
            let worst = |s: &Self| largest_weighted(&s.delta, &s.w);
            if !norm.is_finite() {
                return Err((FailureKind::ConvergenceFailure, worst(self)));
            }
            if m == 0 {
                first = norm;
                if norm <= 1e-4 * EPS_NEWTON {
                    self.set_rates(cj);
                    return Ok(());
                }
                // A correction scaled for a matrix made at another `cj` is not the Newton
                // step of the algebraic components: its size says nothing about their error,
                // so the rate is measured on this solve (the first step after a restart, where
                // the error test does not see the algebraic variables, took 0.87 of the step
                // for converged).
                if correction != 1.0 {
                    continue;
                }
            } else {
                let rho = (norm / first).powf(1.0 / m as f64);
                if rho > 0.9 {
                    return Err((FailureKind::ConvergenceFailure, worst(self)));
                }
                self.rate = rho / (1.0 - rho);
            }
            if self.rate * norm <= EPS_NEWTON {
                self.slow_convergence = m + 1 >= SLOW_NEWTON_ITERATIONS;
                self.set_rates(cj);
                return Ok(());
            }
        }
        Err((FailureKind::ConvergenceFailure, largest_weighted(&self.delta, &self.w)))
    }

    /// Handles the roots located by the last step, then event iterations.
    fn root_event(&mut self) -> Result<StepOutcome, StepError> {
        let first = match self.fired.first() {
            Some(EventKind::Root { index, .. }) => *index,
            _ => 0,
        };
        self.z_left.copy_from_slice(&self.z);
        self.count_instant(first)?;
        Ok(match self.process_events(0)? {
            true => StepOutcome::Terminated(self.t),
            false => StepOutcome::RootFound(self.t, first),
        })
    }

    /// Handles the time event at the current time.
    fn time_event(&mut self) -> Result<StepOutcome, StepError> {
        self.z_left.copy_from_slice(&self.z);
        self.fired.push(EventKind::Time);
        let terminated = self.process_events(0)?;
        self.next_time = self.query_time_event()?;
        Ok(if terminated {
            StepOutcome::Terminated(self.t)
        } else {
            StepOutcome::TimeEvent(self.t)
        })
    }

    /// Calls the handler for `fired[from..]`, re-initializes if asked, and
    /// repeats for roots whose sign the handler changed (event iteration).
    /// Returns whether the handler terminated the simulation.
    fn process_events(&mut self, mut from: usize) -> Result<bool, StepError> {
        loop {
            let mut outcome = EventOutcome::Continue;
            for k in from..self.fired.len() {
                let event = self.fired[k];
                outcome = outcome.max(self.problem.handle_event(self.t, event, &mut self.z));
                self.stats.events += 1;
            }
            match outcome {
                EventOutcome::Terminate => {
                    self.status = Status::Terminated;
                    return Ok(true);
                }
                EventOutcome::Reinitialize => {
                    self.reinitialized = true;
                    self.reinitialize()?;
                    // Restart small: the new motion may be short (a small hop),
                    // and a long first step would step over its events.
                    self.h = self.h.min(self.start_step());
                }
                EventOutcome::Continue => {}
            }
            from = self.fired.len();
            let new = self
                .roots
                .update(
                    self.problem,
                    self.t,
                    &self.z,
                    &self.zp,
                    &mut self.stats,
                    &mut self.fired,
                )
                .map_err(|e| self.error(e, 0.0))?;
            if new == 0 {
                return Ok(false);
            }
            if let EventKind::Root { index, .. } = self.fired[from] {
                self.count_instant(index)?;
            }
        }
    }

    /// Counts root-event rounds at one instant (see [`Instant`]).
    fn count_instant(&mut self, root: usize) -> Result<(), StepError> {
        let max = self.options.max_event_iterations;
        self.instant.count(self.t, self.h, root, max)
    }
}
