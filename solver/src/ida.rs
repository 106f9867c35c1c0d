//! SUNDIALS IDA backend (cargo feature `ida`): variable-order (1 to 5),
//! variable-step BDF for `F(t, z, z') = 0`, with IDA's own root finding.
//!
//! [`simulate_ida`] is [`simulate`](crate::simulate) with IDA in place of
//! backward Euler, and [`Ida`] the stepper, with the same methods as
//! [`BackwardEuler`](crate::BackwardEuler). Both take the same problem
//! traits and [`Options`] and return the same [`Solution`], [`StepOutcome`]
//! and errors, so a caller switches backends by switching one call.
//!
//! The mapping onto IDA (see [`DaeProblem`](crate::DaeProblem)):
//! `residual` is the `IDAResFn`, `jacobian` the `IDALsJacFn` (used when it
//! returns `true` at the start, otherwise IDA's difference quotients), the
//! dense `SUNMatrix`/`SUNLinearSolver` pair solves the linear systems, or
//! on large sparse problems (and by [`Options::linear_solver`]) a
//! `SUNSparseMatrix` with a custom solver around the crate's sparse LU
//! ([`sparse_linear_solver`]),
//! `IDASetId` marks `x` differential (1) and `y` algebraic (0), and
//! `IDACalcIC(IDA_YA_YDP_INIT)` makes `(z, z')` consistent at the start and
//! after every re-initialization (`IDAReInit`), after which the algebraic
//! unknowns' derivatives `y'`, which `IDACalcIC` leaves as given, are
//! computed from the differentiated equations (`AlgebraicSlopes`) and IDA
//! is restarted from them. The problem is evaluated at the right limit of a
//! restart time (`right_limit`); when `IDACalcIC` fails, backward Euler's
//! initializer (damped Newton, then homotopy) solves from the same values.
//! Every internal step is an
//! `IDASolve(IDA_ONE_STEP)` call, with `IDASetStopTime` at the next time
//! event or `t_stop`, which IDA then hits exactly. State events come from
//! `IDARootInit`/`IDAGetRootInfo`; event iteration (roots whose sign the
//! handler changed) and the chattering limit work as in backward Euler, and
//! IDA is restarted where such a change left its own signs stale.
//!
//! Options: `rtol` and `atol` times the nominal magnitudes go to `IDASVtolerances` (IDA's weights are those
//! of [`Options`]), `h_init` to `IDASetInitStep`, `h_max` to
//! `IDASetMaxStep`, `h_min` to `IDASetMinStep` but raised to at least
//! `100 ε max(|t_start|, |t_stop|)` (backward Euler's floor; without one
//! IDA creeps towards a singularity for ever instead of failing),
//! `max_newton_iterations` to `IDASetMaxNonlinIters` and `max_step_failures`
//! to both `IDASetMaxConvFails` and `IDASetMaxErrTestFails`. IDA has no
//! fixed-step mode: [`StepControl::Fixed`] is rejected as invalid input.
//!
//! Failures: a non-finite residual, Jacobian or root function, and a
//! singular matrix (a zero pivot in the dense LU) are diagnosed on the Rust
//! side and keep their kinds ([`FailureKind::NonFiniteResidual`],
//! [`FailureKind::SingularJacobian`], ...); any other failure flag of IDA is
//! [`FailureKind::Sundials`] with the flag and its name. A panic in a
//! callback is caught before it reaches C, IDA is stopped with a negative
//! flag, and the panic resumes once IDA has returned.
//!
//! Building: `sundials-sys` compiles SUNDIALS 7 from its vendored sources
//! with cmake and generates bindings with bindgen, so the feature needs
//! `cmake` and libclang (Debian: `apt-get install cmake libclang-dev`);
//! SUNDIALS is linked statically. The default build needs neither.
//!
//! This module (with its child [`sparse_linear_solver`]) holds all of the
//! crate's `unsafe` code.

use crate::error::{FailureKind, StepError};
use crate::euler::StepOutcome;
use crate::events::{next_time_event, Instant};
use crate::init::Initializer;
use crate::linalg::{LinearSystem, Matrix};
use crate::options::{LinearSolver, Options, StepControl};
use crate::problem::{DaeProblem, Dims, Direction, EventKind, EventOutcome, HybridProblem};
use crate::roots::RootFinder;
use crate::solution::{Recording, Solution, Stats};
use crate::SolveError;
use faer::MatMut;
use std::any::Any;
use std::ffi::{c_int, c_long, c_void};
use std::marker::PhantomData;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::ptr::{self, NonNull};
use sundials_sys as sun;

mod sparse_linear_solver;

/// Integrates `problem` over `[t_start, t_stop]` with [`Ida`]; the result
/// is stored exactly as by [`simulate`](crate::simulate) (every internal
/// step, both sides of an event that changes `z`, the partial solution
/// inside a [`SolveError`]).
pub fn simulate_ida<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
) -> Result<Solution, SolveError> {
    simulate_ida_recorded(problem, options, Recording::default())
}

/// [`simulate_ida`] with what [`Recording`] keeps and observes.
pub fn simulate_ida_recorded<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
    recording: Recording<'_, P>,
) -> Result<Solution, SolveError> {
    let n = problem.dims().len();
    crate::record(n, Ida::new(problem, options), recording)
}

/// SUNDIALS convention for callbacks: 0 success, > 0 recoverable (IDA
/// retries with a smaller step), < 0 fatal.
const RECOVERABLE: c_int = 1;
const FATAL: c_int = -1;

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Status {
    Running,
    Stopped,
    Terminated,
}

/// What the C callbacks reach through IDA's `user_data`. Allocated once by
/// [`Ida::new`] (boxed, so its address is fixed) and freed by `Drop`; Rust
/// code reaches it through the same raw pointer, never through a reference
/// that outlives a call into IDA.
struct UserData<'p, P: ?Sized> {
    problem: &'p mut P,
    n: usize,
    n_roots: usize,
    /// Why a callback failed since the last call into IDA: the kind and
    /// the component to report if IDA then gives up.
    cause: Option<(FailureKind, usize)>,
    /// A panic caught in a callback, resumed when IDA returns.
    panic: Option<Box<dyn Any + Send>>,
    /// The time of the last (re-)initialization, where the callbacks
    /// evaluate the problem one ulp later, at its right limit (see
    /// [`right_limit`]).
    restart: f64,
    /// How the sparse solver's Jacobian callback fills its matrix; `None`
    /// with the dense solver.
    sparse: Option<sparse_linear_solver::SparseJacobian>,
}

impl<P: ?Sized> UserData<'_, P> {
    /// The time at which to evaluate the problem for IDA's time `t`.
    fn time(&self, t: f64) -> f64 {
        if t == self.restart {
            right_limit(t)
        } else {
            t
        }
    }
}

/// `t⁺`, the next float after `t`. IDA evaluates the problem at the time of
/// a restart only in `IDACalcIC` and for the root functions' start values,
/// and what it computes there starts the integration forward: the values
/// must be those of the right limit. They differ from those at `t` where the
/// problem is continuous but its derivatives jump, at a breakpoint of a table
/// of time (a time event): the tape gives a table's slope at an interior
/// breakpoint from the segment to its left (right for steps that end there),
/// so `IDACalcIC` at a breakpoint solved the dummy derivatives with the slope
/// before it, and the first step, with the slope after it, found them off by
/// the jump at any step size (`IDA_ERR_FAIL` at the 0.4 s breakpoint of
/// `examples/functions/tabulated_ratio.hyb`). One ulp changes nothing else.
fn right_limit(t: f64) -> f64 {
    t.next_up()
}

/// IDA stepper over a [`HybridProblem`]: the counterpart of
/// [`BackwardEuler`](crate::BackwardEuler) with the same methods and
/// outcomes. Created at `t_start` with consistent initial values from
/// `IDACalcIC`; [`step`](Self::step) takes one internal IDA step, stopping
/// at state events, time events and `t_stop`.
///
/// ```
/// use hyb_solver::ida::Ida;
/// use hyb_solver::{DaeProblem, Dims, HybridProblem, Options, StepOutcome};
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
/// let options = Options { rtol: 1e-8, atol: 1e-10, ..Options::default() };
/// let mut stepper = Ida::new(&mut problem, &options)?;
/// while let StepOutcome::InternalStep(_) = stepper.step()? {}
/// assert_eq!(stepper.t(), 1.0);
/// assert!((stepper.z()[0] - (-1.0f64).exp()).abs() < 1e-7);
/// # Ok::<(), hyb_solver::StepError>(())
/// ```
pub struct Ida<'p, P: HybridProblem + ?Sized> {
    data: NonNull<UserData<'p, P>>,
    ctx: sun::SUNContext,
    /// IDA's memory block.
    mem: *mut c_void,
    yy: sun::N_Vector,
    yp: sun::N_Vector,
    /// 1 for differential, 0 for algebraic components.
    id: sun::N_Vector,
    /// Absolute tolerances, `atol` times each component's nominal magnitude.
    abstol: sun::N_Vector,
    /// Scratch for error weights and local error estimates.
    weights: sun::N_Vector,
    local_errors: sun::N_Vector,
    matrix: sun::SUNMatrix,
    solver: sun::SUNLinearSolver,
    options: Options,
    dims: Dims,
    status: Status,
    t: f64,
    /// Step size of the last internal step.
    h: f64,
    z: Vec<f64>,
    zp: Vec<f64>,
    z_left: Vec<f64>,
    roots_found: Vec<c_int>,
    /// Sign reference for event iteration (roots the handler changed).
    roots: RootFinder,
    /// Events `roots` reports while only taking a reference; discarded.
    reference_events: Vec<EventKind>,
    next_time: Option<f64>,
    fired: Vec<EventKind>,
    /// The handler asked for a re-initialization during the last step.
    reinitialized: bool,
    instant: Instant,
    /// IDA's counters summed over runs before the last `IDAReInit` (which
    /// zeroes them).
    base: Stats,
    /// Counted on the Rust side: events, root evaluations for event
    /// iteration, the work of `slopes`.
    own: Stats,
    /// Computes `y'` after each `IDACalcIC`.
    slopes: AlgebraicSlopes,
    /// Backward Euler's consistent initialization, for when `IDACalcIC` fails.
    initializer: Initializer,
    stats: Stats,
    _problem: PhantomData<&'p mut P>,
}

impl<'p, P: HybridProblem + ?Sized> Ida<'p, P> {
    /// Validates `options`, creates the SUNDIALS objects, takes the
    /// problem's start values at `t_start` and makes them consistent with
    /// `IDACalcIC(IDA_YA_YDP_INIT)` (`x` kept, `y` and `x'` solved).
    pub fn new(problem: &'p mut P, options: &Options) -> Result<Self, StepError> {
        let t = options.t_start;
        let input = |kind| StepError {
            kind,
            t,
            h: 0.0,
            component: None,
        };
        options.validate().map_err(input)?;
        let StepControl::Adaptive {
            h_init,
            h_min,
            h_max,
        } = options.step
        else {
            return Err(input(FailureKind::InvalidInput(
                "IDA has no fixed-step mode: use StepControl::Adaptive",
            )));
        };
        let dims = problem.dims();
        if dims.is_empty() {
            return Err(input(FailureKind::InvalidInput(
                "the problem has no unknowns",
            )));
        }
        let (n, n_roots) = (dims.len(), dims.n_roots);
        // Boxed so that the address handed to C stays fixed; freed in `Drop`.
        let data = NonNull::from(Box::leak(Box::new(UserData {
            problem,
            n,
            n_roots,
            cause: None,
            panic: None,
            restart: t,
            sparse: None,
        })));
        let v = || vec![0.0; n];
        // Null handles until created: `Drop` frees whatever exists if
        // construction fails half-way.
        let mut s = Self {
            data,
            ctx: ptr::null_mut(),
            mem: ptr::null_mut(),
            yy: ptr::null_mut(),
            yp: ptr::null_mut(),
            id: ptr::null_mut(),
            abstol: ptr::null_mut(),
            weights: ptr::null_mut(),
            local_errors: ptr::null_mut(),
            matrix: ptr::null_mut(),
            solver: ptr::null_mut(),
            options: *options,
            dims,
            status: Status::Running,
            t,
            h: 0.0,
            z: v(),
            zp: v(),
            z_left: v(),
            roots_found: vec![0; n_roots],
            roots: RootFinder::new(n, n_roots),
            reference_events: Vec::with_capacity(n_roots),
            next_time: None,
            fired: Vec::with_capacity(n_roots + 1),
            reinitialized: false,
            instant: Instant::new(),
            base: Stats::default(),
            own: Stats::default(),
            slopes: AlgebraicSlopes::new(n),
            initializer: Initializer::new(n),
            stats: Stats::default(),
            _problem: PhantomData,
        };
        s.allocate()?;
        s.user().problem.initial_values(t, &mut s.z, &mut s.zp);
        if s.user().problem.n_initial_equations() > 0 {
            // IDACalcIC keeps the states as given: the initial equations that
            // determine some of them are solved first.
            let mut stats = Stats::default();
            crate::init::Initializer::new(s.z.len()).solve_with_initial_equations(
                &mut *s.user().problem,
                t,
                &mut s.z,
                &mut s.zp,
                &s.options,
                &mut stats,
            )?;
            s.own = sum(&s.own, &stats);
        }
        s.configure(h_init, h_min, h_max)?;
        s.next_time = next_time_event(&*s.user().problem, t)?;
        s.consistent_values()?;
        let mut z = std::mem::take(&mut s.z);
        let outcome = s.user().problem.handle_event(t, EventKind::Initial, &mut z);
        s.z = z;
        match outcome {
            EventOutcome::Continue => {}
            EventOutcome::Reinitialize => s.reinitialize()?,
            EventOutcome::Terminate => s.status = Status::Terminated,
        }
        Ok(s)
    }

    /// Current time.
    /// The problem being solved (for an observer of the points).
    pub(crate) fn problem(&mut self) -> &mut P {
        self.user().problem
    }

    pub fn t(&self) -> f64 {
        self.t
    }

    /// `z` at the current time (after the handler at an event).
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// `z'` at the current time (IDA's derivative of its interpolating
    /// polynomial; consistent after a (re-)initialization).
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

    /// Work counters so far, summed over re-initializations. `steps` are
    /// IDA's internal steps, `rejected_steps` its error-test failures,
    /// `newton_failures` its nonlinear-solver convergence failures,
    /// `residual_evals` includes those for difference-quotient Jacobians,
    /// `lu_factorizations` counts linear-solver setups.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Size of the last internal step (0 before the first).
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// The order IDA used on the last internal step (1 to 5; 0 before the
    /// first).
    pub fn order(&self) -> usize {
        let mut order: c_int = 0;
        // SAFETY: valid IDA memory; IDA writes one int.
        unsafe { sun::IDAGetLastOrder(self.mem, &mut order) };
        order.max(0) as usize
    }

    /// Takes one internal IDA step, stopping early at the first state event
    /// on it, exactly at time events and at `t_stop`. Events are handled
    /// (and `z` re-initialized) before returning.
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
            return Err(self.error(FailureKind::TooManySteps, self.h, None));
        }
        let target = self.horizon();
        let mut t_ret = self.t;
        self.user().cause = None;
        // SAFETY: valid handles; IDA writes `t_ret` and the two vectors.
        let flag = unsafe {
            // Set before every step: IDA forgets the stop time once reached.
            self.check(sun::IDASetStopTime(self.mem, target))?;
            sun::IDASolve(
                self.mem,
                target,
                &mut t_ret,
                self.yy,
                self.yp,
                sun::IDA_ONE_STEP,
            )
        };
        self.resume_panic();
        self.update_stats();
        if flag < 0 {
            return Err(self.solve_failure(flag));
        }
        // SAFETY: valid IDA memory; IDA writes one double.
        unsafe { sun::IDAGetLastStep(self.mem, &mut self.h) };
        self.load_state();
        self.t = t_ret;
        if flag == sun::IDA_ROOT_RETURN {
            return self.root_event();
        }
        if self.next_time == Some(self.t) {
            return self.time_event();
        }
        if self.t == self.options.t_stop {
            self.status = Status::Stopped;
            return Ok(StepOutcome::StopReached(self.t));
        }
        Ok(StepOutcome::InternalStep(self.t))
    }

    /// The callbacks' data, as a reference not tied to `self` (so that it
    /// can be used next to fields of `self`); like the raw pointer it comes
    /// from, it must not be held across a call into IDA, which reaches the
    /// same data from the callbacks.
    #[allow(clippy::mut_from_ref)]
    fn user<'a>(&self) -> &'a mut UserData<'p, P> {
        // SAFETY: `data` is the live box created in `new`, freed only in
        // `Drop`; IDA touches it only during calls made by `Ida` methods,
        // none of which holds this reference across such a call.
        unsafe { &mut *self.data.as_ptr() }
    }

    /// Where the integration must stop next: the next time event or `t_stop`.
    fn horizon(&self) -> f64 {
        let t_stop = self.options.t_stop;
        self.next_time
            .filter(|&te| te > self.t)
            .map_or(t_stop, |te| te.min(t_stop))
    }

    /// Creates context, vectors and IDA memory and fills the
    /// differential/algebraic id (matrix and linear solver follow in
    /// [`attach_linear_solver`](Self::attach_linear_solver), which needs the
    /// start values). IDA's error messages are silenced: every flag reaches
    /// the caller as a [`StepError`] instead.
    fn allocate(&mut self) -> Result<(), StepError> {
        let n = self.dims.len();
        let len = n as sun::sunindextype;
        // SAFETY: constructor calls; each handle is checked for null before
        // use and owned by `self` (freed in `Drop`).
        unsafe {
            if sun::SUNContext_Create(sun::SUN_COMM_NULL, &mut self.ctx) != 0 {
                return Err(self.memory_failure());
            }
            sun::SUNContext_ClearErrHandlers(self.ctx);
            let ctx = self.ctx;
            for v in [
                &mut self.yy,
                &mut self.yp,
                &mut self.id,
                &mut self.abstol,
                &mut self.weights,
                &mut self.local_errors,
            ] {
                *v = sun::N_VNew_Serial(len, ctx);
            }
            self.mem = sun::IDACreate(ctx);
            let vectors = [self.yy, self.yp, self.id, self.abstol, self.weights, self.local_errors];
            if vectors.iter().any(|v| v.is_null()) || self.mem.is_null() {
                return Err(self.memory_failure());
            }
            let ns = self.dims.n_states;
            for (i, id) in vector(self.id, n).iter_mut().enumerate() {
                *id = if i < ns { 1.0 } else { 0.0 };
            }
            let nominal = crate::problem::nominal_of(&*self.user().problem);
            for (a, nominal) in vector(self.abstol, n).iter_mut().zip(nominal) {
                *a = self.options.atol * nominal;
            }
        }
        Ok(())
    }

    fn memory_failure(&self) -> StepError {
        let kind = sundials_failure(sun::IDA_MEM_FAIL);
        self.error(kind, 0.0, None)
    }

    /// `IDAInit` with the start values in `z`, `zp`, then the options, the
    /// linear solver, the Jacobian (analytic if the problem answers `true`
    /// at the start values) and the root functions.
    fn configure(&mut self, h_init: Option<f64>, h_min: f64, h_max: f64) -> Result<(), StepError> {
        let mem = self.mem;
        let o = self.options;
        let int = |k: usize| k.min(c_int::MAX as usize) as c_int;
        self.store_state();
        // SAFETY: valid handles owned by `self`; `data` outlives `mem`.
        unsafe {
            self.check(sun::IDAInit(
                mem,
                Some(residual::<P>),
                self.t,
                self.yy,
                self.yp,
            ))?;
            self.check(sun::IDASVtolerances(mem, o.rtol, self.abstol))?;
            self.check(sun::IDASetUserData(mem, self.data.as_ptr().cast()))?;
            self.check(sun::IDASetId(mem, self.id))?;
            self.check(sun::IDASetSuppressAlg(mem, int(o.suppress_algebraic_error as usize)))?;
            self.check(sun::IDASetMaxNonlinIters(mem, int(o.max_newton_iterations)))?;
            self.check(sun::IDASetMaxConvFails(mem, int(o.max_step_failures)))?;
            self.check(sun::IDASetMaxErrTestFails(mem, int(o.max_step_failures)))?;
            if let Some(h) = h_init {
                self.check(sun::IDASetInitStep(mem, h))?;
            }
            self.check(sun::IDASetMinStep(mem, min_step(&o, h_min)))?;
            if h_max.is_finite() {
                self.check(sun::IDASetMaxStep(mem, h_max))?;
            }
            self.attach_linear_solver()?;
            if self.dims.n_roots > 0 {
                let n_roots = int(self.dims.n_roots);
                self.check(sun::IDARootInit(mem, n_roots, Some(roots::<P>)))?;
            }
        }
        Ok(())
    }

    /// Chooses the linear solver at the start values by
    /// [`Options::linear_solver`], creates it with its matrix and attaches
    /// both to IDA with the Jacobian: the sparse solver with its
    /// [`sparse_linear_solver::jacobian`], the dense one with [`jacobian`]
    /// when the problem has an analytic Jacobian (else IDA's difference
    /// quotients).
    fn attach_linear_solver(&mut self) -> Result<(), StepError> {
        let n = self.dims.len();
        let len = n as sun::sunindextype;
        let problem = &mut *self.user().problem;
        let choice = sparse_linear_solver::choose(problem, self.options.linear_solver, self.t, &self.z, &self.zp)
            .map_err(|kind| self.error(kind, 0.0, None))?;
        // SAFETY: constructor calls on the live context; each handle is
        // checked for null and owned by `self` (freed in `Drop`). The panic
        // slot lives in the boxed user data, freed after the solver.
        unsafe {
            match choice {
                Some(sparse) => {
                    self.matrix = sparse.jacobian.create_matrix(self.ctx);
                    let panic = &raw mut (*self.data.as_ptr()).panic;
                    self.solver = sparse_linear_solver::create_solver(self.ctx, sparse.lu, n, panic);
                    self.user().sparse = Some(sparse.jacobian);
                }
                None => {
                    self.matrix = sun::SUNDenseMatrix(len, len, self.ctx);
                    if !self.matrix.is_null() {
                        self.solver = sun::SUNLinSol_Dense(self.yy, self.matrix, self.ctx);
                    }
                }
            }
            if self.matrix.is_null() || self.solver.is_null() {
                return Err(self.memory_failure());
            }
            self.check(sun::IDASetLinearSolver(self.mem, self.solver, self.matrix))?;
            if self.user().sparse.is_some() {
                self.check(sun::IDASetJacFn(self.mem, Some(sparse_linear_solver::jacobian::<P>)))?;
            } else if self.has_jacobian() {
                self.check(sun::IDASetJacFn(self.mem, Some(jacobian::<P>)))?;
            }
        }
        Ok(())
    }

    /// The linear solver in use: [`LinearSolver::Dense`] or
    /// [`LinearSolver::Sparse`] (what [`LinearSolver::Automatic`] chose).
    pub fn linear_solver(&self) -> LinearSolver {
        match self.user().sparse {
            Some(_) => LinearSolver::Sparse,
            None => LinearSolver::Dense,
        }
    }

    /// Whether the problem has an analytic Jacobian, asked once at the
    /// start values (the trait says the answer does not change).
    fn has_jacobian(&mut self) -> bool {
        let n = self.dims.len();
        // SAFETY: the matrix is n × n dense and owned by `self`; IDA is not
        // running.
        let entries = unsafe { dense_entries(self.matrix, n) };
        entries.fill(0.0);
        let jac = MatMut::from_column_major_slice_mut(entries, n, n);
        self.user()
            .problem
            .jacobian(self.t, &self.z, &self.zp, 1.0, jac)
    }

    /// `IDACalcIC(IDA_YA_YDP_INIT)` from `yy`, `yp` (IDA memory freshly
    /// (re-)initialized there), results into `z`, `zp`.
    fn consistent_values(&mut self) -> Result<(), StepError> {
        // IDA needs the direction and scale of the coming integration; at
        // t_stop itself (an event there) any later time serves.
        let horizon = self.horizon();
        let tout1 = if horizon > self.t {
            horizon
        } else {
            self.t + (self.options.t_stop - self.options.t_start)
        };
        self.user().cause = None;
        self.user().restart = self.t;
        // SAFETY: valid IDA memory after `IDAInit`/`IDAReInit`.
        let flag = unsafe { sun::IDACalcIC(self.mem, sun::IDA_YA_YDP_INIT, tout1) };
        self.resume_panic();
        self.update_stats();
        if flag < 0 {
            // IDACalcIC's Newton iteration with its line search gives up where the damped
            // Newton and homotopy of backward Euler's initializer converge (`hpl.v` of
            // HybridDischarge, IDA_CONV_FAIL; a NaN at `motor.T_stage_end` of
            // PmcAdiabaticEnergy): that one, from the same values (`z`, `zp` still hold them),
            // then IDA restarted there. IDACalcIC's error if it fails too.
            let error = self.initialization_failure(flag);
            let mut stats = Stats::default();
            let problem = &mut *self.user().problem;
            let solved = self.initializer.solve(problem, right_limit(self.t), &mut self.z, &mut self.zp, &self.options, &mut stats);
            self.own = sum(&self.own, &stats);
            if solved.is_err() {
                return Err(error);
            }
            self.seed_algebraic_slopes(tout1 - self.t);
            return self.restart_here();
        }
        // SAFETY: valid handles; IDA writes both vectors.
        let flag = unsafe { sun::IDAGetConsistentIC(self.mem, self.yy, self.yp) };
        self.check(flag)?;
        self.load_state();
        if self.seed_algebraic_slopes(tout1 - self.t) {
            self.restart_here()?;
        }
        Ok(())
    }

    /// Sets the algebraic unknowns' derivatives `y'` at the consistent point
    /// in `z`, `zp` ([`AlgebraicSlopes`]; `span` is the time to the next stop)
    /// and returns whether it did; the caller restarts IDA from them
    /// ([`restart_here`](Self::restart_here): `IDAReInit` keeps every setting
    /// and the root functions, and IDA's history starts from the vectors
    /// given, so its first step predicts `y` along its slope). When the
    /// slopes cannot be computed, `zp` keeps the values given (`y' = 0` from
    /// the start values, IDA's interpolated `y'` after an event).
    fn seed_algebraic_slopes(&mut self, span: f64) -> bool {
        if self.dims.n_algebraic == 0 {
            return false;
        }
        let mut stats = Stats::default();
        let problem = &mut *self.user().problem;
        let t = right_limit(self.t);
        let seeded = self
            .slopes
            .compute(problem, t, span, &self.z, &mut self.zp, &self.options, &mut stats);
        self.own = sum(&self.own, &stats);
        seeded
    }

    /// `IDAReInit` at the current `(t, z, z')` as they stand: IDA's history
    /// starts from them and it takes the root functions' signs there as its
    /// reference. Its counters (IDACalcIC's work among them) go to `base`.
    fn restart_here(&mut self) -> Result<(), StepError> {
        self.base = sum(&self.base, &self.ida_counters());
        self.store_state();
        // SAFETY: valid handles owned by `self`.
        let flag = unsafe { sun::IDAReInit(self.mem, self.t, self.yy, self.yp) };
        self.check(flag)?;
        self.update_stats();
        Ok(())
    }

    /// Restarts IDA from the handler's `z` (`IDAReInit` at order 1), then
    /// recomputes `y` and `x'` consistently.
    fn reinitialize(&mut self) -> Result<(), StepError> {
        // IDAReInit zeroes IDA's counters: keep what they counted so far.
        self.base = sum(&self.base, &self.ida_counters());
        self.store_state();
        // SAFETY: valid handles owned by `self`.
        let flag = unsafe { sun::IDAReInit(self.mem, self.t, self.yy, self.yp) };
        self.check(flag)?;
        self.consistent_values()
    }

    /// `z`, `zp` into IDA's vectors.
    fn store_state(&mut self) {
        let n = self.dims.len();
        // SAFETY: serial vectors of length n owned by `self`; IDA not running.
        unsafe {
            vector(self.yy, n).copy_from_slice(&self.z);
            vector(self.yp, n).copy_from_slice(&self.zp);
        }
    }

    /// IDA's vectors into `z`, `zp`.
    fn load_state(&mut self) {
        let n = self.dims.len();
        // SAFETY: as in `store_state`.
        unsafe {
            self.z.copy_from_slice(vector(self.yy, n));
            self.zp.copy_from_slice(vector(self.yp, n));
        }
    }

    /// `stats` = IDA's counters before the last re-initialization + its
    /// current ones + those of the Rust side.
    fn update_stats(&mut self) {
        self.stats = sum(&sum(&self.base, &self.ida_counters()), &self.own);
    }

    /// IDA's counters since the last (re-)initialization.
    fn ida_counters(&self) -> Stats {
        let mem = self.mem;
        let count = |get: unsafe extern "C" fn(*mut c_void, *mut c_long) -> c_int| {
            let mut k: c_long = 0;
            // SAFETY: valid IDA memory; the getter writes one long. A
            // failing getter leaves 0.
            unsafe { get(mem, &mut k) };
            k.max(0) as usize
        };
        Stats {
            steps: count(sun::IDAGetNumSteps),
            rejected_steps: count(sun::IDAGetNumErrTestFails),
            newton_failures: count(sun::IDAGetNumNonlinSolvConvFails),
            newton_iterations: count(sun::IDAGetNumNonlinSolvIters),
            residual_evals: count(sun::IDAGetNumResEvals) + count(sun::IDAGetNumLinResEvals),
            jacobian_evals: count(sun::IDAGetNumJacEvals),
            lu_factorizations: count(sun::IDAGetNumLinSolvSetups),
            root_evals: count(sun::IDAGetNumGEvals),
            events: 0,
            homotopy_solves: 0,
            substepped: 0,
            damped: 0,
        }
    }

    /// Resumes a panic caught in a callback, now that IDA has returned.
    fn resume_panic(&mut self) {
        if let Some(payload) = self.user().panic.take() {
            resume_unwind(payload);
        }
    }

    /// Turns a failure flag of a set-up call into an error.
    fn check(&self, flag: c_int) -> Result<(), StepError> {
        if flag < 0 {
            return Err(self.error(sundials_failure(flag), 0.0, None));
        }
        Ok(())
    }

    fn error(&self, kind: FailureKind, h: f64, component: Option<usize>) -> StepError {
        StepError {
            kind,
            t: self.t,
            h,
            component,
        }
    }

    /// The cause diagnosed on the Rust side, if any: a callback's
    /// non-finite value or a zero pivot in the last LU factorization.
    fn diagnosed_cause(&self) -> Option<(FailureKind, usize)> {
        if let Some(cause) = self.user().cause.take() {
            return Some(cause);
        }
        // SAFETY: valid linear solver. The last flag of the dense solver and
        // of the sparse one alike is the 1-based column of a zero pivot after
        // a failed factorization, and 0 after a successful setup (the dense
        // one: or solve).
        let pivot = unsafe { sun::SUNLinSolLastFlag(self.solver) };
        (pivot > 0).then(|| (FailureKind::SingularJacobian, pivot as usize - 1))
    }

    /// The error for a failed `IDASolve`, at IDA's current time and step.
    fn solve_failure(&mut self, flag: c_int) -> StepError {
        let (mut t, mut h) = (self.t, self.h);
        // SAFETY: valid IDA memory; each getter writes one double.
        unsafe {
            sun::IDAGetCurrentTime(self.mem, &mut t);
            sun::IDAGetCurrentStep(self.mem, &mut h);
        }
        let (kind, component) = match self.diagnosed_cause() {
            Some((kind, component)) => (kind, Some(component)),
            None => (sundials_failure(flag), self.largest_local_error()),
        };
        StepError {
            kind,
            t,
            h,
            component,
        }
    }

    /// The component with the largest weighted local error estimate of the
    /// last step attempt, `|w_i e_i|`; `None` before IDA's first step.
    fn largest_local_error(&self) -> Option<usize> {
        let n = self.dims.len();
        let mut steps: c_long = 0;
        // SAFETY: valid handles; the getters fill vectors of length n.
        unsafe {
            sun::IDAGetNumSteps(self.mem, &mut steps);
            if steps == 0
                || sun::IDAGetErrWeights(self.mem, self.weights) < 0
                || sun::IDAGetEstLocalErrors(self.mem, self.local_errors) < 0
            {
                return None;
            }
            let (w, e) = (vector(self.weights, n), vector(self.local_errors, n));
            argmax((0..n).map(|i| (w[i] * e[i]).abs()))
        }
    }

    /// The error for a failed `IDACalcIC`: a diagnosed cause, or the
    /// flag with the equation of largest residual at IDA's last iterate.
    fn initialization_failure(&mut self, flag: c_int) -> StepError {
        let (kind, component) = match self.diagnosed_cause() {
            Some((kind, component)) => (kind, Some(component)),
            None => (sundials_failure(flag), self.largest_residual()),
        };
        self.error(kind, 0.0, component)
    }

    /// `argmax |F_i|` at IDA's current initial values, if finite.
    fn largest_residual(&mut self) -> Option<usize> {
        let n = self.dims.len();
        // SAFETY: valid handles; IDA writes both vectors; `weights` serves
        // as scratch for the residual.
        unsafe {
            if sun::IDAGetConsistentIC(self.mem, self.yy, self.yp) < 0 {
                return None;
            }
            let (z, zp, res) = (
                vector(self.yy, n),
                vector(self.yp, n),
                vector(self.weights, n),
            );
            let user = self.user();
            user.problem.residual(user.time(self.t), z, zp, res);
            argmax(res.iter().map(|r| r.abs()))
        }
    }

    /// Handles the roots IDA reports at the current time, then event
    /// iterations.
    fn root_event(&mut self) -> Result<StepOutcome, StepError> {
        // SAFETY: valid IDA memory; IDA writes n_roots ints.
        let flag = unsafe { sun::IDAGetRootInfo(self.mem, self.roots_found.as_mut_ptr()) };
        self.check(flag)?;
        for (index, &found) in self.roots_found.iter().enumerate() {
            let direction = match found.signum() {
                1 => Direction::Rising,
                -1 => Direction::Falling,
                _ => continue,
            };
            self.fired.push(EventKind::Root { index, direction });
        }
        let first = match self.fired.first() {
            Some(EventKind::Root { index, .. }) => *index,
            _ => 0,
        };
        self.count_instant(first)?;
        Ok(match self.process_events()? {
            true => StepOutcome::Terminated(self.t),
            false => StepOutcome::RootFound(self.t, first),
        })
    }

    /// Handles the time event at the current time.
    fn time_event(&mut self) -> Result<StepOutcome, StepError> {
        self.fired.push(EventKind::Time);
        let terminated = self.process_events()?;
        self.next_time = next_time_event(&*self.user().problem, self.t)?;
        Ok(if terminated {
            StepOutcome::Terminated(self.t)
        } else {
            StepOutcome::TimeEvent(self.t)
        })
    }

    /// Calls the handler for the events in `fired`, re-initializes if
    /// asked, and repeats for roots whose sign the handler changed (event
    /// iteration; IDA itself does not see such jumps). Returns whether the
    /// handler terminated the simulation.
    fn process_events(&mut self) -> Result<bool, StepError> {
        self.z_left.copy_from_slice(&self.z);
        // The signs before the handler are the reference for the changes it
        // makes; what this first evaluation reports is IDA's business.
        self.reference_events.clear();
        self.root_signs(false)?;
        self.roots.crossed_to(&self.fired);
        let mut from = 0;
        // Whether root functions changed sign since IDA's report without IDA being restarted:
        // IDA still holds the signs it saw on its interpolant. This happens when a root IDA
        // reported is back on its old side at the event point and the handler changed
        // nothing: IDA locates a crossing on its interpolant, whose algebraic values are off
        // the consistent ones (which the handler computes) by about the tolerance, and a root
        // function of them (`|T_lock_step| − T_tol` in `CVTTrackingAcceleration`) can be on
        // either side there. Not restarted, IDA took the crossing as done and never reported
        // the real one 2e-8 s later (`ready_to_couple` never fired); restarted, it does.
        let mut signs_unknown_to_ida = false;
        loop {
            let mut outcome = EventOutcome::Continue;
            for k in from..self.fired.len() {
                let event = self.fired[k];
                let problem = &mut self.user().problem;
                outcome = outcome.max(problem.handle_event(self.t, event, &mut self.z));
                self.own.events += 1;
            }
            self.update_stats();
            match outcome {
                EventOutcome::Terminate => {
                    self.status = Status::Terminated;
                    return Ok(true);
                }
                EventOutcome::Reinitialize => {
                    self.reinitialized = true;
                    self.reinitialize()?;
                    signs_unknown_to_ida = false;
                }
                EventOutcome::Continue => {}
            }
            from = self.fired.len();
            if self.root_signs(true)? == 0 {
                if signs_unknown_to_ida {
                    self.restart_here()?;
                }
                return Ok(false);
            }
            signs_unknown_to_ida = true;
            if let EventKind::Root { index, .. } = self.fired[from] {
                self.count_instant(index)?;
            }
        }
    }

    /// Evaluates the root functions at the current point against the sign
    /// reference; sign changes go to `fired` (or, for `!handled`, to the
    /// discarded `reference_events`). Returns how many.
    fn root_signs(&mut self, handled: bool) -> Result<usize, StepError> {
        let problem = &mut *self.user().problem;
        let events = if handled {
            &mut self.fired
        } else {
            &mut self.reference_events
        };
        let result = self
            .roots
            .update(problem, self.t, &self.z, &self.zp, &mut self.own, events);
        self.update_stats();
        result.map_err(|(kind, i)| self.error(kind, 0.0, Some(i)))
    }

    /// Counts root-event rounds at one instant (see [`Instant`]).
    fn count_instant(&mut self, root: usize) -> Result<(), StepError> {
        let max = self.options.max_event_iterations;
        self.instant.count(self.t, self.h, root, max)
    }
}

/// The derivatives `y'` of the algebraic unknowns at a consistent point,
/// which `IDACalcIC(IDA_YA_YDP_INIT)` does not compute (it solves for `y`
/// and `x'` and leaves `y'` as given, here 0).
///
/// Why IDA needs them: its history starts as `(z, h z')`, so its first step
/// predicts `y_pred = y₀ + h y'₀` and the local error estimate is about
/// `‖y₁ − y_pred‖`. With `y'₀ = 0` an algebraic unknown that moves, `u = r t`,
/// has an estimate `r h` against a tolerance `rtol r h + atol`: the test
/// cannot pass until `h ≲ atol / r`, and IDA gave up (`IDA_ERR_FAIL`
/// at `t = 0`, `h ≈ 4e-9`) on 24 of the test models, at the start and after
/// re-initializations at events. Suppressing the algebraic unknowns in the
/// error test (`IDASetSuppressAlg`, OpenModelica's default in its DAE mode)
/// also gets past the first step, but changes the error control of every
/// step of every model; exact slopes change only the start.
///
/// How: differentiating `F(t, x, x', y) = 0` along the solution gives
///
/// ```text
///     F_t + F_x x' + F_x' x'' + F_y y' = 0   ⇒   [F_x' | F_y] [x''; y'] = −(F_t + F_x x')
/// ```
///
/// whose matrix is the initialization matrix `IDACalcIC` and
/// [`Initializer`](crate::init::Initializer) factor, regular for the index-1
/// systems IDA accepts; it is assembled by [`LinearSystem`] (the problem's
/// analytic matrix, sparse when it states a pattern). The right-hand side is
/// the derivative of `F` along `(t, x) + δ (1, x')` with `y`, `x'` held, one
/// forward difference: forward because the integration goes forward and a
/// table breakpoint or a time event at `t` leaves `F` smooth only on that
/// side; `δ = √ε max(|t|, span)`, at most half the time to the next stop, so
/// it never reaches the next time event. Its `O(δ)` error is far below what
/// the predictor needs. This is option (a) of issue 4; a second `IDACalcIC`
/// at `t + δ` and a difference quotient of `y` (option (b)) would cost a
/// Newton solve instead of one factorization and two residuals. `x''` comes
/// out of the same solve and is dropped: IDA's history has no place for it.
struct AlgebraicSlopes {
    linear: LinearSystem,
    /// The problem's nominal magnitudes (empty until the first call).
    nominal: Vec<f64>,
    res0: Vec<f64>,
    rhs: Vec<f64>,
    z_ahead: Vec<f64>,
    /// `[x'; y]`, its error weights and the increments of a difference Jacobian.
    u: Vec<f64>,
    w: Vec<f64>,
    increment: Vec<f64>,
}

impl AlgebraicSlopes {
    fn new(n: usize) -> Self {
        let v = || vec![0.0; n];
        Self {
            linear: LinearSystem::new(n),
            nominal: Vec::new(),
            res0: v(),
            rhs: v(),
            z_ahead: v(),
            u: v(),
            w: v(),
            increment: v(),
        }
    }

    /// Writes `y'` into the algebraic part of `zp` for the consistent point
    /// `(t, z, zp)` and returns `true`; returns `false` with `zp` unchanged
    /// when the initialization matrix is singular or a value is not finite.
    #[allow(clippy::too_many_arguments)]
    fn compute<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        span: f64,
        z: &[f64],
        zp: &mut [f64],
        options: &Options,
        stats: &mut Stats,
    ) -> bool {
        let ns = problem.dims().n_states;
        if self.nominal.is_empty() {
            self.nominal = crate::problem::nominal_of(problem);
        }
        stats.residual_evals += 1;
        problem.residual(t, z, zp, &mut self.res0);
        if self.res0.iter().any(|r| !r.is_finite()) {
            return false;
        }
        self.u[..ns].copy_from_slice(&zp[..ns]);
        self.u[ns..].copy_from_slice(&z[ns..]);
        options.weights(&self.u, &self.nominal, &mut self.w);
        for ((inc, u), w) in self.increment.iter_mut().zip(&self.u).zip(&self.w) {
            *inc = (f64::EPSILON.sqrt() * u.abs()).max(1.0 / w);
        }
        let which = Matrix::Initialization { n_states: ns };
        if self
            .linear
            .setup(problem, which, t, z, zp, &self.res0, &self.increment, stats)
            .is_err()
        {
            return false;
        }
        let span = if span > 0.0 { span } else { 1.0 };
        let t_ahead = t + (f64::EPSILON.sqrt() * t.abs().max(span)).min(0.5 * span);
        // The step actually taken, exact in floating point.
        let delta = t_ahead - t;
        if !(delta > 0.0) {
            return false;
        }
        self.z_ahead.copy_from_slice(z);
        for (x, xp) in self.z_ahead[..ns].iter_mut().zip(&zp[..ns]) {
            *x += delta * xp;
        }
        stats.residual_evals += 1;
        problem.residual(t_ahead, &self.z_ahead, zp, &mut self.rhs);
        for (r, r0) in self.rhs.iter_mut().zip(&self.res0) {
            *r = -(*r - r0) / delta;
        }
        if self.rhs.iter().any(|r| !r.is_finite()) {
            return false;
        }
        self.linear.solve(&mut self.rhs);
        if self.rhs[ns..].iter().any(|r| !r.is_finite()) {
            return false;
        }
        zp[ns..].copy_from_slice(&self.rhs[ns..]);
        true
    }
}

// SAFETY: the SUNDIALS objects are used by one thread at a time (every
// call goes through `&mut self` or `&self` of a `!Sync` type) and have no
// affinity to the thread that created them; the user data holds
// `&mut P` and a `Send` panic payload. So `Ida` may move between threads
// like the `&mut P` it holds.
unsafe impl<P: HybridProblem + ?Sized + Send> Send for Ida<'_, P> {}

impl<P: HybridProblem + ?Sized> Drop for Ida<'_, P> {
    fn drop(&mut self) {
        // SAFETY: every non-null handle was created in `allocate` and is
        // freed exactly once, IDA's memory first (it refers to the others),
        // the context last; then the callbacks' data, which IDA no longer
        // reaches.
        unsafe {
            if !self.mem.is_null() {
                sun::IDAFree(&mut self.mem);
            }
            if !self.solver.is_null() {
                sun::SUNLinSolFree(self.solver);
            }
            if !self.matrix.is_null() {
                sun::SUNMatDestroy(self.matrix);
            }
            for v in [self.yy, self.yp, self.id, self.abstol, self.weights, self.local_errors] {
                if !v.is_null() {
                    sun::N_VDestroy(v);
                }
            }
            if !self.ctx.is_null() {
                sun::SUNContext_Free(&mut self.ctx);
            }
            drop(Box::from_raw(self.data.as_ptr()));
        }
    }
}

/// IDA's minimum step: `h_min`, but at least `100 ε max(|t_start|, |t_stop|)`
/// (backward Euler's floor `100 ε |t|` over the whole interval). Without a
/// floor IDA creeps towards a point where every longer step fails (a
/// singular matrix or NaN beyond it), shrinking the step without end
/// instead of reporting the failure.
fn min_step(o: &Options, h_min: f64) -> f64 {
    let scale = o.t_start.abs().max(o.t_stop.abs());
    h_min
        .max(100.0 * f64::EPSILON * scale)
        .max(f64::MIN_POSITIVE)
}

/// Field-wise sum of two sets of counters.
fn sum(a: &Stats, b: &Stats) -> Stats {
    Stats {
        steps: a.steps + b.steps,
        rejected_steps: a.rejected_steps + b.rejected_steps,
        newton_failures: a.newton_failures + b.newton_failures,
        newton_iterations: a.newton_iterations + b.newton_iterations,
        residual_evals: a.residual_evals + b.residual_evals,
        jacobian_evals: a.jacobian_evals + b.jacobian_evals,
        lu_factorizations: a.lu_factorizations + b.lu_factorizations,
        root_evals: a.root_evals + b.root_evals,
        events: a.events + b.events,
        homotopy_solves: a.homotopy_solves + b.homotopy_solves,
        substepped: a.substepped + b.substepped,
        damped: a.damped + b.damped,
    }
}

/// Index of the largest value (NaN counts as largest), `None` if empty.
fn argmax(values: impl Iterator<Item = f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.enumerate() {
        if best.is_none_or(|(_, b)| v > b || v.is_nan()) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// The data of a serial `N_Vector` of length `n`.
///
/// # Safety
/// `v` must be a live serial vector of length `n`, and no other reference
/// to its data may be used while the slice lives.
unsafe fn vector<'a>(v: sun::N_Vector, n: usize) -> &'a mut [f64] {
    // SAFETY: per the contract; a serial vector's data is contiguous.
    unsafe { std::slice::from_raw_parts_mut(sun::N_VGetArrayPointer(v), n) }
}

/// The n × n entries of a dense `SUNMatrix`, column-major.
///
/// # Safety
/// As for [`vector`], for a live n × n dense matrix.
unsafe fn dense_entries<'a>(m: sun::SUNMatrix, n: usize) -> &'a mut [f64] {
    // SAFETY: per the contract; dense matrices store columns contiguously.
    unsafe { std::slice::from_raw_parts_mut(sun::SUNDenseMatrix_Data(m), n * n) }
}

/// Runs a callback body on the user data, catching a panic (stored for
/// [`Ida::resume_panic`]) so that it does not unwind into C. After a panic
/// every callback fails at once until IDA has returned.
///
/// # Safety
/// `data` must be the `user_data` set in [`Ida::configure`].
unsafe fn guard<P: ?Sized>(
    data: *mut c_void,
    body: impl FnOnce(&mut UserData<'_, P>) -> c_int,
) -> c_int {
    // SAFETY: per the contract; IDA calls back only from inside calls made
    // by `Ida`, which holds no reference to the data meanwhile.
    let data = unsafe { &mut *data.cast::<UserData<'_, P>>() };
    if data.panic.is_some() {
        return FATAL;
    }
    match catch_unwind(AssertUnwindSafe(|| body(&mut *data))) {
        Ok(flag) => flag,
        Err(payload) => {
            data.panic = Some(payload);
            FATAL
        }
    }
}

/// `IDAResFn`: `F(t, z, z')`. A non-finite value is recoverable (IDA
/// retries with a smaller step), as for backward Euler. A non-finite
/// argument is not the model's failure: IDA's iterates are finite sums of
/// finite corrections unless a linear solve divided by a zero pivot. So it is
/// reported as a singular matrix in the column of the first infinite
/// component (the unknown of the zero pivot; the others become NaN from it).
/// Seen where the matrix turns singular (`LosesEquation` in the tests): after
/// setups that failed on the zero column, an iterate came back `[NaN, −inf]`
/// with `SUNLinSolLastFlag` reading 0, and IDA ended with `IDA_REP_RES_ERR`.
unsafe extern "C" fn residual<P: HybridProblem + ?Sized>(
    t: f64,
    yy: sun::N_Vector,
    yp: sun::N_Vector,
    rr: sun::N_Vector,
    data: *mut c_void,
) -> c_int {
    // SAFETY: IDA passes its user data and three distinct live vectors of
    // the problem's length.
    unsafe {
        guard::<P>(data, |user| {
            let n = user.n;
            let (z, zp, res) = (vector(yy, n), vector(yp, n), vector(rr, n));
            if let Some(i) = non_finite_iterate(z).or_else(|| non_finite_iterate(zp)) {
                user.cause = Some((FailureKind::SingularJacobian, i));
                return RECOVERABLE;
            }
            user.problem.residual(user.time(t), z, zp, res);
            match res.iter().position(|r| !r.is_finite()) {
                Some(i) => {
                    user.cause = Some((FailureKind::NonFiniteResidual, i));
                    RECOVERABLE
                }
                None => 0,
            }
        })
    }
}

/// The first infinite component of `v`, else the first NaN, else `None`.
fn non_finite_iterate(v: &[f64]) -> Option<usize> {
    v.iter()
        .position(|x| x.is_infinite())
        .or_else(|| v.iter().position(|x| x.is_nan()))
}

/// `IDALsJacFn`: the iteration matrix `∂F/∂z + cj ∂F/∂z'` (IDA zeroes it
/// first). A non-finite entry is recoverable and names its column.
#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn jacobian<P: HybridProblem + ?Sized>(
    t: f64,
    cj: f64,
    yy: sun::N_Vector,
    yp: sun::N_Vector,
    _rr: sun::N_Vector,
    jac: sun::SUNMatrix,
    data: *mut c_void,
    _tmp1: sun::N_Vector,
    _tmp2: sun::N_Vector,
    _tmp3: sun::N_Vector,
) -> c_int {
    // SAFETY: IDA passes its user data, live vectors and its n × n dense
    // matrix.
    unsafe {
        guard::<P>(data, |user| {
            let n = user.n;
            let (z, zp, entries) = (vector(yy, n), vector(yp, n), dense_entries(jac, n));
            let matrix = MatMut::from_column_major_slice_mut(&mut *entries, n, n);
            if !user.problem.jacobian(user.time(t), z, zp, cj, matrix) {
                user.cause = Some((
                    FailureKind::InvalidInput("jacobian() returned false after true"),
                    0,
                ));
                return FATAL;
            }
            match entries.iter().position(|a| !a.is_finite()) {
                Some(k) => {
                    user.cause = Some((FailureKind::NonFiniteResidual, k / n));
                    RECOVERABLE
                }
                None => 0,
            }
        })
    }
}

/// `IDARootFn`: `g(t, z, z')`. A non-finite value is fatal (IDA knows no
/// recoverable root-function failure).
unsafe extern "C" fn roots<P: HybridProblem + ?Sized>(
    t: f64,
    yy: sun::N_Vector,
    yp: sun::N_Vector,
    gout: *mut f64,
    data: *mut c_void,
) -> c_int {
    // SAFETY: IDA passes its user data, live vectors and room for n_roots
    // values.
    unsafe {
        guard::<P>(data, |user| {
            let n = user.n;
            let (z, zp) = (vector(yy, n), vector(yp, n));
            let g = std::slice::from_raw_parts_mut(gout, user.n_roots);
            user.problem.roots(user.time(t), z, zp, g);
            match g.iter().position(|g| !g.is_finite()) {
                Some(i) => {
                    user.cause = Some((FailureKind::NonFiniteRootFunction, i));
                    FATAL
                }
                None => 0,
            }
        })
    }
}

/// [`FailureKind::Sundials`] for an IDA return flag.
fn sundials_failure(flag: c_int) -> FailureKind {
    FailureKind::Sundials {
        flag,
        name: flag_name(flag),
    }
}

/// The name of an IDA return flag, as in `ida.h`.
fn flag_name(flag: c_int) -> &'static str {
    match flag {
        sun::IDA_SUCCESS => "IDA_SUCCESS",
        sun::IDA_TSTOP_RETURN => "IDA_TSTOP_RETURN",
        sun::IDA_ROOT_RETURN => "IDA_ROOT_RETURN",
        sun::IDA_WARNING => "IDA_WARNING",
        sun::IDA_TOO_MUCH_WORK => "IDA_TOO_MUCH_WORK",
        sun::IDA_TOO_MUCH_ACC => "IDA_TOO_MUCH_ACC",
        sun::IDA_ERR_FAIL => "IDA_ERR_FAIL",
        sun::IDA_CONV_FAIL => "IDA_CONV_FAIL",
        sun::IDA_LINIT_FAIL => "IDA_LINIT_FAIL",
        sun::IDA_LSETUP_FAIL => "IDA_LSETUP_FAIL",
        sun::IDA_LSOLVE_FAIL => "IDA_LSOLVE_FAIL",
        sun::IDA_RES_FAIL => "IDA_RES_FAIL",
        sun::IDA_REP_RES_ERR => "IDA_REP_RES_ERR",
        sun::IDA_RTFUNC_FAIL => "IDA_RTFUNC_FAIL",
        sun::IDA_CONSTR_FAIL => "IDA_CONSTR_FAIL",
        sun::IDA_FIRST_RES_FAIL => "IDA_FIRST_RES_FAIL",
        sun::IDA_LINESEARCH_FAIL => "IDA_LINESEARCH_FAIL",
        sun::IDA_NO_RECOVERY => "IDA_NO_RECOVERY",
        sun::IDA_NLS_INIT_FAIL => "IDA_NLS_INIT_FAIL",
        sun::IDA_NLS_SETUP_FAIL => "IDA_NLS_SETUP_FAIL",
        sun::IDA_NLS_FAIL => "IDA_NLS_FAIL",
        sun::IDA_MEM_NULL => "IDA_MEM_NULL",
        sun::IDA_MEM_FAIL => "IDA_MEM_FAIL",
        sun::IDA_ILL_INPUT => "IDA_ILL_INPUT",
        sun::IDA_NO_MALLOC => "IDA_NO_MALLOC",
        sun::IDA_BAD_EWT => "IDA_BAD_EWT",
        sun::IDA_BAD_K => "IDA_BAD_K",
        sun::IDA_BAD_T => "IDA_BAD_T",
        sun::IDA_BAD_DKY => "IDA_BAD_DKY",
        sun::IDA_VECTOROP_ERR => "IDA_VECTOROP_ERR",
        sun::IDA_CONTEXT_ERR => "IDA_CONTEXT_ERR",
        sun::IDA_UNRECOGNIZED_ERROR => "IDA_UNRECOGNIZED_ERROR",
        _ => "unknown IDA flag",
    }
}
