//! diffsol backend (cargo feature `bdf`): diffsol's variable-order (1 to 5),
//! variable-step BDF, pure Rust, on our problem traits.
//!
//! [`simulate_bdf`] is [`simulate`](crate::simulate) with diffsol's BDF in
//! place of backward Euler; [`BdfProblem`] and [`BdfStepper`] are the
//! stepper split in two (diffsol's solver borrows the problem it solves, so
//! the owner of that problem must outlive the stepper). Same problem
//! traits, [`Options`], [`Solution`], [`StepOutcome`] and errors as the
//! other backends.
//!
//! # The rewrite
//!
//! diffsol solves `M u' = f(t, u)` with a constant, possibly singular mass
//! matrix `M`. Our `F(t, z, z') = 0` (`z = [x; y]`) is fully implicit; it
//! becomes, exactly, with `v` the derivatives of the states,
//!
//! ```text
//!     u = [x; y; v],    x' = v,    0 = F(t, [x; y], [v; 0]),    M = diag(I, 0, 0)
//! ```
//!
//! (`n + n_states` unknowns). The algebraic part has the Jacobian
//! `[∂F/∂y | ∂F/∂x']` in `(y, v)`, which is the initialization matrix our
//! [`DaeProblem`](crate::DaeProblem) assumes regular: an index-1 problem
//! stays index 1. The Jacobian of `f` is assembled from ours:
//! `∂F/∂z = J(cj = 0)` and `∂F/∂x' = J(1) − J(0)` on the state columns
//! (linearity in `cj`, which the trait promises), or forward differences
//! when the problem has no analytic Jacobian.
//!
//! # Hybrid behaviour
//!
//! - Consistent values: our initializer (as backward Euler: initial
//!   equations, then `y` and `x'` for fixed `x`), at the start and after
//!   every re-initialization; diffsol's own is not used.
//! - Time events and `t_stop`: `set_stop_time`, which diffsol lands on
//!   exactly.
//! - State events: diffsol's root finding on its BDF interpolant (the
//!   root functions get `z` and `x' = v` from `u`); the state is moved back
//!   to the root (`state_mut_back`), the roots that crossed there are
//!   determined against our reference signs (as for IDA), the handler runs,
//!   event iteration and the chattering limit as in the other backends.
//! - Re-initialization: the new consistent `u` is written into diffsol's
//!   state (`state_mut`), which makes its next step restart at order 1
//!   with the current step size.
//!
//! # Options
//!
//! `rtol`/`atol` go to diffsol's tolerances (`atol` times each unknown's
//! [`nominal`](crate::DaeProblem::nominal), `x'` with its state's; on all of `u`, `v` included;
//! `suppress_algebraic_error` has no counterpart and is rejected when set),
//! `h_init` to the first step (otherwise diffsol's estimate), `h_min` to its
//! minimum step (at least `100 ε max(|t_start|, |t_stop|)`),
//! `max_newton_iterations` to its Newton iterations per solve,
//! `max_step_failures` to both its error-test and Newton failure limits.
//! diffsol has no maximum step: a finite `h_max` is invalid input, as is
//! [`StepControl::Fixed`].
//!
//! Failures: a non-finite residual or root function is diagnosed on our
//! side and keeps its kind; diffsol's step-size, error-test and Newton
//! failures map to [`FailureKind::StepSizeUnderflow`],
//! [`FailureKind::ErrorTestFailure`], [`FailureKind::ConvergenceFailure`];
//! anything else is [`FailureKind::Diffsol`] with diffsol's message.

use crate::error::{FailureKind, StepError};
use crate::euler::StepOutcome;
use crate::events::{next_time_event, Instant};
use crate::init::Initializer;
use crate::linalg::DenseLu;
use crate::options::{Options, StepControl};
use crate::problem::{Dims, Direction, EventKind, EventOutcome, FiniteDifferences, HybridProblem};
use crate::roots::RootFinder;
use crate::solution::{Recording, Solution, Stats};
use crate::SolveError;
use diffsol::error::{DiffsolError, OdeSolverError};
use diffsol::{
    ConstantOp, FaerContext, FaerLU, FaerMat, FaerVec, LinearOp, Matrix, MatrixCommon,
    NonLinearOp, NonLinearOpJacobian, OdeBuilder, OdeEquations, OdeEquationsRef,
    OdeSolverMethod, OdeSolverProblem, OdeSolverState, OdeSolverStopReason, Op, UnitCallable,
    Vector, VectorCommon,
};
use faer::Mat;
use std::cell::{Cell, RefCell};

type V = FaerVec<f64>;
type M = FaerMat<f64>;
type C = FaerContext;
type Solver<'s, 'p, P> = diffsol::Bdf<'s, DaeEquations<'p, P>, FaerLU<f64>>;

/// Integrates `problem` over `[t_start, t_stop]` with diffsol's BDF; the
/// result is stored exactly as by [`simulate`](crate::simulate).
pub fn simulate_bdf<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
) -> Result<Solution, SolveError> {
    simulate_bdf_recorded(problem, options, Recording::default())
}

/// [`simulate_bdf`] with what [`Recording`] keeps and observes.
pub fn simulate_bdf_recorded<P: HybridProblem + ?Sized>(
    problem: &mut P,
    options: &Options,
    recording: Recording<'_, P>,
) -> Result<Solution, SolveError> {
    let n = problem.dims().len();
    let mut owner = match BdfProblem::new(problem, options) {
        Ok(owner) => owner,
        Err(error) => {
            return Err(SolveError {
                error,
                partial: Box::new(Solution::new(n, None)),
            })
        }
    };
    crate::record(n, owner.stepper(), recording)
}

/// Work counted inside the callbacks diffsol calls.
#[derive(Copy, Clone, Debug, Default)]
struct Counters {
    residual_evals: usize,
    jacobian_evals: usize,
    root_evals: usize,
}

/// Scratch of the callbacks, allocated once.
struct Scratch {
    z: Vec<f64>,
    zp: Vec<f64>,
    res: Vec<f64>,
    increment: Vec<f64>,
    /// `∂F/∂z + cj ∂F/∂z'` at `cj = 0` and `cj = 1` (n × n).
    jac0: Mat<f64>,
    jac1: Mat<f64>,
    /// The full Jacobian of `f` (N × N), for Jacobian-vector products.
    jac_u: M,
    differences: FiniteDifferences,
    /// `[∂F/∂y | ∂F/∂x']` (n × n) for the derivatives of `(y, v)`.
    lu: DenseLu,
    /// `∂F/∂t` by a forward difference, then the right-hand side.
    res_t: Vec<f64>,
}

/// Our problem seen by diffsol: the equations `M u' = f(t, u)` of the
/// rewrite in the module documentation. The problem sits in a `RefCell`
/// because diffsol calls its operators through `&self`; every borrow ends
/// within one callback or one stepper method, so they never overlap.
pub struct DaeEquations<'p, P: ?Sized> {
    problem: RefCell<&'p mut P>,
    dims: Dims,
    /// Number of unknowns `u`: `n + n_states`.
    big_n: usize,
    ctx: C,
    has_jacobian: bool,
    rtol: f64,
    atol: f64,
    /// `u` at the start, for diffsol's initial-condition operator.
    u0: RefCell<Vec<f64>>,
    scratch: RefCell<Scratch>,
    /// The first failure a callback saw since the last stepper call.
    failure: RefCell<Option<(FailureKind, usize)>>,
    counters: Cell<Counters>,
}

impl<'p, P: HybridProblem + ?Sized> DaeEquations<'p, P> {
    /// `z = u[..n]`, `z' = [u[n..]; 0]` into the scratch.
    fn split(dims: Dims, u: &[f64], z: &mut [f64], zp: &mut [f64]) {
        let n = dims.len();
        z.copy_from_slice(&u[..n]);
        zp[..dims.n_states].copy_from_slice(&u[n..]);
        zp[dims.n_states..].fill(0.0);
    }

    fn note_failure(&self, kind: FailureKind, component: usize) {
        let mut failure = self.failure.borrow_mut();
        if failure.is_none() {
            *failure = Some((kind, component));
        }
    }

    fn count(&self, update: impl FnOnce(&mut Counters)) {
        let mut c = self.counters.get();
        update(&mut c);
        self.counters.set(c);
    }

    /// `f(t, u)` into `out`.
    fn rhs(&self, u: &[f64], t: f64, out: &mut [f64]) {
        let ns = self.dims.n_states;
        let n = self.dims.len();
        let mut s = self.scratch.borrow_mut();
        let s = &mut *s;
        Self::split(self.dims, u, &mut s.z, &mut s.zp);
        out[..ns].copy_from_slice(&u[n..]);
        self.problem
            .borrow_mut()
            .residual(t, &s.z, &s.zp, &mut out[ns..]);
        self.count(|c| c.residual_evals += 1);
        if let Some(i) = out[ns..].iter().position(|r| !r.is_finite()) {
            self.note_failure(FailureKind::NonFiniteResidual, i);
        }
    }

    /// `∂f/∂u` at `(t, u)` into `jac` (N × N, overwritten).
    fn jacobian(&self, u: &[f64], t: f64, mut jac: faer::MatMut<'_, f64>) {
        let ns = self.dims.n_states;
        let n = self.dims.len();
        let mut guard = self.scratch.borrow_mut();
        let s = &mut *guard;
        Self::split(self.dims, u, &mut s.z, &mut s.zp);
        s.jac0.fill(0.0);
        s.jac1.fill(0.0);
        let mut problem = self.problem.borrow_mut();
        if self.has_jacobian {
            problem.jacobian(t, &s.z, &s.zp, 0.0, s.jac0.as_mut());
            problem.jacobian(t, &s.z, &s.zp, 1.0, s.jac1.as_mut());
            self.count(|c| c.jacobian_evals += 2);
        } else {
            problem.residual(t, &s.z, &s.zp, &mut s.res);
            for j in 0..n {
                let a = if j < ns { s.zp[j].abs().max(s.z[j].abs()) } else { s.z[j].abs() };
                s.increment[j] = (f64::EPSILON.sqrt() * a).max(self.atol + self.rtol * a);
            }
            let (z, zp, res, inc) = (&s.z, &s.zp, &s.res, &s.increment);
            let k0 = s.differences.columns(
                &mut **problem,
                t,
                z,
                zp,
                res,
                inc,
                |_| (1.0, 0.0),
                s.jac0.as_mut(),
            );
            let k1 = s.differences.columns(
                &mut **problem,
                t,
                z,
                zp,
                res,
                inc,
                |_| (0.0, 1.0),
                s.jac1.as_mut(),
            );
            self.count(|c| {
                c.residual_evals += 1 + k0 + k1;
                c.jacobian_evals += 1;
            });
            // `jac1` holds ∂F/∂z' alone: make it J(1) like the analytic case.
            for j in 0..n {
                for i in 0..n {
                    s.jac1[(i, j)] += s.jac0[(i, j)];
                }
            }
        }
        jac.fill(0.0);
        for i in 0..ns {
            jac[(i, n + i)] = 1.0;
        }
        for j in 0..n {
            for i in 0..n {
                let a = s.jac0[(i, j)];
                jac[(ns + i, j)] = a;
                if !a.is_finite() {
                    self.note_failure(FailureKind::NonFiniteResidual, j);
                }
            }
        }
        for j in 0..ns {
            for i in 0..n {
                jac[(ns + i, n + j)] = s.jac1[(i, j)] - s.jac0[(i, j)];
            }
        }
    }

    /// `u'` at a consistent `(t, u)`: `x' = v`, and `(y', v')` from the
    /// time derivative of the algebraic part,
    /// `[∂F/∂y | ∂F/∂x'] (y', v') = −(∂F/∂t + ∂F/∂x v)`, with `∂F/∂t` by a
    /// forward difference (the side the integration continues on). BDF
    /// restarts at order 1 from `u + h u'`: with `y' = v' = 0` instead, the
    /// first steps of a mechanical system (`v' ≠ 0`) shrink to the
    /// tolerance. A singular matrix leaves `(y', v')` zero.
    fn derivative(&self, t: f64, u: &[f64], du: &mut [f64]) {
        let ns = self.dims.n_states;
        let n = self.dims.len();
        let na = n - ns;
        let mut jac = std::mem::replace(&mut self.scratch.borrow_mut().jac_u, M::zeros(0, 0, self.ctx));
        self.jacobian(u, t, jac.inner_mut().as_mut());
        let mut guard = self.scratch.borrow_mut();
        let s = &mut *guard;
        Self::split(self.dims, u, &mut s.z, &mut s.zp);
        let dt = f64::EPSILON.sqrt() * t.abs().max(1.0);
        {
            let mut problem = self.problem.borrow_mut();
            problem.residual(t, &s.z, &s.zp, &mut s.res);
            problem.residual(t + dt, &s.z, &s.zp, &mut s.res_t);
        }
        self.count(|c| c.residual_evals += 2);
        let a = jac.inner();
        for i in 0..n {
            let f_x_v: f64 = (0..ns).map(|j| a[(ns + i, j)] * u[n + j]).sum();
            s.res_t[i] = -((s.res_t[i] - s.res[i]) / dt + f_x_v);
        }
        let mut m = s.lu.matrix_mut();
        for i in 0..n {
            for k in 0..na {
                m[(i, k)] = a[(ns + i, ns + k)];
            }
            for k in 0..ns {
                m[(i, na + k)] = a[(ns + i, n + k)];
            }
        }
        du[..ns].copy_from_slice(&u[n..]);
        let solved = s.lu.factor().is_ok() && {
            s.lu.solve(&mut s.res_t);
            s.res_t.iter().all(|d| d.is_finite())
        };
        if solved {
            du[ns..n].copy_from_slice(&s.res_t[..na]);
            du[n..].copy_from_slice(&s.res_t[na..]);
        } else {
            du[ns..].fill(0.0);
        }
        s.jac_u = jac;
    }
}

impl<P: ?Sized> Op for DaeEquations<'_, P> {
    type T = f64;
    type V = V;
    type M = M;
    type C = C;
    fn context(&self) -> &C {
        &self.ctx
    }
    fn nstates(&self) -> usize {
        self.big_n
    }
    fn nout(&self) -> usize {
        self.big_n
    }
    fn nparams(&self) -> usize {
        0
    }
}

/// `f(t, u)` and its Jacobian.
pub struct Rhs<'a, 'p, P: ?Sized>(&'a DaeEquations<'p, P>);
/// `M = diag(I, 0, 0)`.
pub struct Mass<'a, 'p, P: ?Sized>(&'a DaeEquations<'p, P>);
/// `g(t, z, z')` with `z' = [v; 0]`.
pub struct Roots<'a, 'p, P: ?Sized>(&'a DaeEquations<'p, P>);
/// `u` at the start.
pub struct Init<'a, 'p, P: ?Sized>(&'a DaeEquations<'p, P>);

macro_rules! op_for {
    ($op:ident, $nout:expr) => {
        impl<P: ?Sized> Op for $op<'_, '_, P> {
            type T = f64;
            type V = V;
            type M = M;
            type C = C;
            fn context(&self) -> &C {
                &self.0.ctx
            }
            fn nstates(&self) -> usize {
                self.0.big_n
            }
            fn nout(&self) -> usize {
                #[allow(clippy::redundant_closure_call)]
                ($nout)(self.0)
            }
            fn nparams(&self) -> usize {
                0
            }
        }
    };
}
op_for!(Rhs, |e: &DaeEquations<'_, P>| e.big_n);
op_for!(Mass, |e: &DaeEquations<'_, P>| e.big_n);
op_for!(Roots, |e: &DaeEquations<'_, P>| e.dims.n_roots);
op_for!(Init, |e: &DaeEquations<'_, P>| e.big_n);

/// The entries of a diffsol vector (never batched here).
fn slice(v: &V) -> &[f64] {
    v.inner().col_as_slice(0)
}

fn slice_mut(v: &mut V) -> &mut [f64] {
    v.inner_mut().col_as_slice_mut(0)
}

impl<P: HybridProblem + ?Sized> NonLinearOp for Rhs<'_, '_, P> {
    fn call_inplace(&self, x: &V, t: f64, y: &mut V) {
        self.0.rhs(slice(x), t, slice_mut(y));
    }
}

impl<P: HybridProblem + ?Sized> NonLinearOpJacobian for Rhs<'_, '_, P> {
    /// `J v` from the assembled Jacobian: diffsol's BDF uses the matrix;
    /// this product is only for its other callers.
    fn jac_mul_inplace(&self, x: &V, t: f64, v: &V, y: &mut V) {
        let mut guard = self.0.scratch.borrow_mut();
        let mut jac = std::mem::replace(&mut guard.jac_u, M::zeros(0, 0, self.0.ctx));
        drop(guard);
        self.0.jacobian(slice(x), t, jac.inner_mut().as_mut());
        let (v, y) = (slice(v), slice_mut(y));
        let a = jac.inner();
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = (0..v.len()).map(|j| a[(i, j)] * v[j]).sum();
        }
        self.0.scratch.borrow_mut().jac_u = jac;
    }

    fn jacobian_inplace(&self, x: &V, t: f64, y: &mut M) {
        self.0.jacobian(slice(x), t, y.inner_mut().as_mut());
    }
}

impl<P: HybridProblem + ?Sized> LinearOp for Mass<'_, '_, P> {
    fn gemv_inplace(&self, x: &V, _t: f64, beta: f64, y: &mut V) {
        let ns = self.0.dims.n_states;
        let (x, y) = (slice(x), slice_mut(y));
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = if i < ns { x[i] + beta * *yi } else { beta * *yi };
        }
    }

    fn matrix_inplace(&self, _t: f64, y: &mut M) {
        let mut m = y.inner_mut().as_mut();
        m.fill(0.0);
        for i in 0..self.0.dims.n_states {
            m[(i, i)] = 1.0;
        }
    }
}

impl<P: HybridProblem + ?Sized> NonLinearOp for Roots<'_, '_, P> {
    fn call_inplace(&self, x: &V, t: f64, y: &mut V) {
        let e = self.0;
        let mut s = e.scratch.borrow_mut();
        let s = &mut *s;
        DaeEquations::<P>::split(e.dims, slice(x), &mut s.z, &mut s.zp);
        let g = slice_mut(y);
        e.problem.borrow_mut().roots(t, &s.z, &s.zp, g);
        e.count(|c| c.root_evals += 1);
        if let Some(i) = g.iter().position(|g| !g.is_finite()) {
            e.note_failure(FailureKind::NonFiniteRootFunction, i);
        }
    }
}

impl<P: HybridProblem + ?Sized> ConstantOp for Init<'_, '_, P> {
    fn call_inplace(&self, _t: f64, y: &mut V) {
        slice_mut(y).copy_from_slice(&self.0.u0.borrow());
    }
}

impl<'a, 'p, P: HybridProblem + ?Sized> OdeEquationsRef<'a> for DaeEquations<'p, P> {
    type Mass = Mass<'a, 'p, P>;
    type Rhs = Rhs<'a, 'p, P>;
    type Root = Roots<'a, 'p, P>;
    type Init = Init<'a, 'p, P>;
    type Out = UnitCallable<M>;
    type Reset = UnitCallable<M>;
}

impl<P: HybridProblem + ?Sized> OdeEquations for DaeEquations<'_, P> {
    fn rhs(&self) -> <Self as OdeEquationsRef<'_>>::Rhs {
        Rhs(self)
    }
    fn mass(&self) -> Option<<Self as OdeEquationsRef<'_>>::Mass> {
        Some(Mass(self))
    }
    fn root(&self) -> Option<<Self as OdeEquationsRef<'_>>::Root> {
        (self.dims.n_roots > 0).then_some(Roots(self))
    }
    fn init(&self) -> <Self as OdeEquationsRef<'_>>::Init {
        Init(self)
    }
    fn set_params(&mut self, _p: &V) {}
    fn get_params(&self, _p: &mut V) {}
}

/// The owner of the diffsol problem the [`BdfStepper`] borrows: create it
/// with [`new`](Self::new), then take the stepper with
/// [`stepper`](Self::stepper).
///
/// ```
/// use hyb_solver::bdf::BdfProblem;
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
/// let mut owner = BdfProblem::new(&mut problem, &options)?;
/// let mut stepper = owner.stepper()?;
/// while let StepOutcome::InternalStep(_) = stepper.step()? {}
/// assert_eq!(stepper.t(), 1.0);
/// assert!((stepper.z()[0] - (-1.0f64).exp()).abs() < 1e-6);
/// # Ok::<(), hyb_solver::StepError>(())
/// ```
pub struct BdfProblem<'p, P: HybridProblem + ?Sized> {
    ode: OdeSolverProblem<DaeEquations<'p, P>>,
    options: Options,
    h_init: Option<f64>,
    /// Absolute tolerance of each component of `u`.
    atol: Vec<f64>,
}

impl<'p, P: HybridProblem + ?Sized> BdfProblem<'p, P> {
    /// Validates `options` and sets up diffsol's problem (nothing is
    /// evaluated yet).
    pub fn new(problem: &'p mut P, options: &Options) -> Result<Self, StepError> {
        let input = |kind| StepError {
            kind,
            t: options.t_start,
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
                "diffsol's BDF has no fixed-step mode: use StepControl::Adaptive",
            )));
        };
        if h_max.is_finite() {
            return Err(input(FailureKind::InvalidInput(
                "diffsol's BDF has no maximum step size: leave h_max infinite",
            )));
        }
        if options.suppress_algebraic_error {
            return Err(input(FailureKind::InvalidInput(
                "diffsol's BDF tests the error of every unknown: suppress_algebraic_error is not supported",
            )));
        }
        let dims = problem.dims();
        if dims.is_empty() {
            return Err(input(FailureKind::InvalidInput("the problem has no unknowns")));
        }
        let n = dims.len();
        let big_n = n + dims.n_states;
        let ctx = FaerContext::default();
        let has_jacobian = {
            let mut jac = Mat::<f64>::zeros(n, n);
            let (z, zp) = (vec![0.0; n], vec![0.0; n]);
            let mut z0 = z.clone();
            let mut zp0 = zp.clone();
            problem.initial_values(options.t_start, &mut z0, &mut zp0);
            problem.jacobian(options.t_start, &z0, &zp0, 1.0, jac.as_mut())
        };
        // The absolute tolerance of z_i is atol · nominal_i; x'_i takes x_i's.
        let nominal = crate::problem::nominal_of(&*problem);
        let eqn = DaeEquations {
            problem: RefCell::new(problem),
            dims,
            big_n,
            ctx,
            has_jacobian,
            rtol: options.rtol,
            atol: options.atol,
            u0: RefCell::new(vec![0.0; big_n]),
            scratch: RefCell::new(Scratch {
                z: vec![0.0; n],
                zp: vec![0.0; n],
                res: vec![0.0; n],
                increment: vec![0.0; n],
                jac0: Mat::zeros(n, n),
                jac1: Mat::zeros(n, n),
                jac_u: M::zeros(big_n, big_n, ctx),
                differences: FiniteDifferences::new(n),
                lu: DenseLu::new(n),
                res_t: vec![0.0; n],
            }),
            failure: RefCell::new(None),
            counters: Cell::new(Counters::default()),
        };
        let scale = options.t_start.abs().max(options.t_stop.abs());
        let atol: Vec<f64> = atol_of(&nominal, dims, options.atol);
        let mut builder = OdeBuilder::<M>::new()
            .t0(options.t_start)
            .rtol(options.rtol)
            .atol(atol.iter().copied());
        if let Some(h) = h_init {
            builder = builder.h0(h);
        }
        let mut ode = builder.build_from_eqn(eqn).map_err(|e| input(diffsol_failure(&e)))?;
        let o = &mut ode.ode_options;
        // Our own counter enforces max_steps (over restarts too).
        o.max_number_timesteps = usize::MAX;
        o.max_nonlinear_solver_iterations = options.max_newton_iterations;
        o.max_error_test_failures = options.max_step_failures;
        o.max_nonlinear_solver_failures = options.max_step_failures;
        o.min_timestep = h_min.max(100.0 * f64::EPSILON * scale).max(f64::EPSILON);
        Ok(Self {
            ode,
            options: *options,
            h_init,
            atol,
        })
    }

    /// The stepper at `t_start`, with consistent initial values and the
    /// initial event handled.
    pub fn stepper(&mut self) -> Result<BdfStepper<'_, 'p, P>, StepError> {
        BdfStepper::new(&self.ode, self.options, self.h_init, self.atol.clone())
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Status {
    Running,
    Stopped,
    Terminated,
}

/// diffsol's BDF over a [`HybridProblem`]: the counterpart of
/// [`BackwardEuler`](crate::BackwardEuler) with the same methods and
/// outcomes; [`step`](Self::step) takes one internal BDF step, stopping at
/// state events, time events and `t_stop`. Made by
/// [`BdfProblem::stepper`].
pub struct BdfStepper<'s, 'p, P: HybridProblem + ?Sized> {
    solver: Solver<'s, 'p, P>,
    eqn: &'s DaeEquations<'p, P>,
    options: Options,
    dims: Dims,
    status: Status,
    t: f64,
    /// Step size of the last internal step.
    h: f64,
    z: Vec<f64>,
    zp: Vec<f64>,
    z_left: Vec<f64>,
    /// `u` read from or written to diffsol's state, and `u'`.
    u: Vec<f64>,
    du: Vec<f64>,
    /// Scratch of [`restart_step`](Self::restart_step).
    u_trial: Vec<f64>,
    du_trial: Vec<f64>,
    /// diffsol's minimum step.
    eqn_h_min: f64,
    /// Absolute tolerance of each component of `u`.
    atol: Vec<f64>,
    /// `g` at the end of a step that diffsol found a root on.
    g_end: Vec<f64>,
    init: Initializer,
    roots: RootFinder,
    /// The stop time given to diffsol and not reached yet.
    stop_time: Option<f64>,
    next_time: Option<f64>,
    fired: Vec<EventKind>,
    reinitialized: bool,
    instant: Instant,
    /// Counted on our side: initialization, events, roots for events.
    own: Stats,
    stats: Stats,
}

impl<'s, 'p, P: HybridProblem + ?Sized> BdfStepper<'s, 'p, P> {
    fn new(
        ode: &'s OdeSolverProblem<DaeEquations<'p, P>>,
        options: Options,
        h_init: Option<f64>,
        atol: Vec<f64>,
    ) -> Result<Self, StepError> {
        let eqn = &ode.eqn;
        let dims = eqn.dims;
        let (n, t) = (dims.len(), options.t_start);
        let v = |k| vec![0.0; k];
        let mut z = v(n);
        let mut zp = v(n);
        let mut own = Stats::default();
        let mut init = Initializer::new(n);
        let mut status = Status::Running;
        {
            let mut problem = eqn.problem.borrow_mut();
            problem.initial_values(t, &mut z, &mut zp);
            init.solve_with_initial_equations(&mut **problem, t, &mut z, &mut zp, &options, &mut own)?;
            match problem.handle_event(t, EventKind::Initial, &mut z) {
                EventOutcome::Continue => {}
                EventOutcome::Reinitialize => {
                    init.solve(&mut **problem, t, &mut z, &mut zp, &options, &mut own)?
                }
                EventOutcome::Terminate => status = Status::Terminated,
            }
        }
        let mut u = v(dims.len() + dims.n_states);
        join(dims, &z, &zp, &mut u);
        eqn.u0.borrow_mut().copy_from_slice(&u);
        let failed = |e: &DiffsolError| StepError {
            kind: diffsol_failure(e),
            t,
            h: 0.0,
            component: None,
        };
        let mut state =
            diffsol::BdfState::new_without_initialise(ode).map_err(|e| failed(&e))?;
        let mut du = v(u.len());
        eqn.derivative(t, &u, &mut du);
        slice_mut(state.as_mut().dy).copy_from_slice(&du);
        let solver = ode.bdf_solver::<FaerLU<f64>>(state).map_err(|e| failed(&e))?;
        let mut s = Self {
            solver,
            eqn,
            options,
            dims,
            status,
            t,
            h: 0.0,
            z,
            zp,
            z_left: v(n),
            u_trial: v(u.len()),
            du_trial: v(u.len()),
            eqn_h_min: ode.ode_options.min_timestep,
            atol,
            u,
            du,
            g_end: v(dims.n_roots),
            init,
            roots: RootFinder::new(n, dims.n_roots),
            stop_time: None,
            next_time: None,
            fired: Vec::with_capacity(dims.n_roots + 1),
            reinitialized: false,
            instant: Instant::new(),
            own,
            stats: Stats::default(),
        };
        let h0 = match h_init {
            Some(h) => h,
            None => s.restart_step(options.t_stop - options.t_start),
        };
        *s.solver.state_mut().h = h0;
        s.root_signs()?;
        s.fired.clear();
        s.next_time = next_time_event(&**s.eqn.problem.borrow(), t)?;
        s.update_stats();
        Ok(s)
    }

    /// Current time.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// `z` at the current time (after the handler at an event).
    /// Calls `f` with the problem being solved (for an observer of the points).
    pub(crate) fn with_problem(&mut self, f: impl FnOnce(&mut P)) {
        f(&mut self.eqn.problem.borrow_mut())
    }

    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// `z'` at the current time: `x' = v` from diffsol's state, zero for the
    /// algebraic variables.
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
    /// [`step`](Self::step) call.
    pub fn reinitialized(&self) -> bool {
        self.reinitialized
    }

    /// Work counters so far. `steps` are diffsol's accepted steps,
    /// `rejected_steps` its error-test failures, `newton_failures` its
    /// Newton failures, `lu_factorizations` its linear-solver setups;
    /// `jacobian_evals` counts evaluations of our Jacobian (two per
    /// assembled matrix when analytic).
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Size of the last internal step (0 before the first).
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// The BDF order diffsol will use next (1 to 5).
    pub fn order(&self) -> usize {
        self.solver.order()
    }

    /// Takes one internal BDF step, stopping early at the first state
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
            return self.after_step(false);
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
        if self.stop_time != Some(target) {
            let set = self.solver.set_stop_time(target);
            set.map_err(|e| self.failure(&e))?;
            self.stop_time = Some(target);
        }
        let t_before = self.t;
        *self.eqn.failure.borrow_mut() = None;
        let step = self.solver.step();
        self.update_stats();
        let reason = step.map_err(|e| self.failure(&e))?;
        if let Some((kind @ FailureKind::NonFiniteRootFunction, i)) = self.eqn.failure.take() {
            return Err(self.error(kind, self.h, Some(i)));
        }
        match reason {
            OdeSolverStopReason::RootFound(t_root, index) => {
                self.load_state();
                self.h = self.t - t_before;
                // g at the step's end tells the direction of a root that
                // diffsol located where g is exactly zero.
                if self.dims.n_roots > 0 {
                    let mut g = std::mem::take(&mut self.g_end);
                    self.eqn.problem.borrow_mut().roots(self.t, &self.z, &self.zp, &mut g);
                    self.own.root_evals += 1;
                    self.g_end = g;
                }
                self.solver
                    .state_mut_back(t_root)
                    .map_err(|e| self.failure(&e))?;
                self.load_state();
                self.root_signs()?;
                if self.fired.is_empty() && self.g_end[index] != 0.0 {
                    let direction = if self.g_end[index] > 0.0 {
                        Direction::Rising
                    } else {
                        Direction::Falling
                    };
                    self.fired.push(EventKind::Root { index, direction });
                }
                self.roots.crossed_to(&self.fired);
                self.after_step(true)
            }
            OdeSolverStopReason::TstopReached => {
                self.stop_time = None;
                self.load_state();
                self.h = self.t - t_before;
                self.root_signs()?;
                self.after_step(false)
            }
            OdeSolverStopReason::InternalTimestep => {
                self.load_state();
                self.h = self.t - t_before;
                self.root_signs()?;
                self.after_step(false)
            }
        }
    }

    /// After an accepted step (or at a time event pending from the start):
    /// the roots in `fired`, then a time event due now, are handled.
    fn after_step(&mut self, at_root: bool) -> Result<StepOutcome, StepError> {
        let time_event = self.next_time == Some(self.t);
        let first_root = self.fired.iter().find_map(|e| match e {
            EventKind::Root { index, .. } => Some(*index),
            _ => None,
        });
        if let Some(root) = first_root {
            self.count_instant(root)?;
        }
        if time_event {
            self.fired.push(EventKind::Time);
        }
        if self.fired.is_empty() {
            if !at_root && self.t == self.options.t_stop {
                self.status = Status::Stopped;
                return Ok(StepOutcome::StopReached(self.t));
            }
            return Ok(StepOutcome::InternalStep(self.t));
        }
        let terminated = self.process_events()?;
        if time_event {
            self.next_time = next_time_event(&**self.eqn.problem.borrow(), self.t)?;
        }
        Ok(if terminated {
            StepOutcome::Terminated(self.t)
        } else if let Some(root) = first_root {
            StepOutcome::RootFound(self.t, root)
        } else {
            StepOutcome::TimeEvent(self.t)
        })
    }

    /// Calls the handler for the events in `fired`, re-initializes if
    /// asked, and repeats for roots whose sign the handler changed (event
    /// iteration). Returns whether the handler terminated the simulation.
    fn process_events(&mut self) -> Result<bool, StepError> {
        self.z_left.copy_from_slice(&self.z);
        let mut from = 0;
        loop {
            let mut outcome = EventOutcome::Continue;
            {
                let mut problem = self.eqn.problem.borrow_mut();
                for k in from..self.fired.len() {
                    let event = self.fired[k];
                    outcome = outcome.max(problem.handle_event(self.t, event, &mut self.z));
                    self.own.events += 1;
                }
            }
            match outcome {
                EventOutcome::Terminate => {
                    self.status = Status::Terminated;
                    self.update_stats();
                    return Ok(true);
                }
                EventOutcome::Reinitialize => {
                    self.reinitialized = true;
                    self.reinitialize()?
                }
                EventOutcome::Continue => {
                    if self.z != self.z_left {
                        // A handler that changes z must ask for a
                        // re-initialization; still, diffsol must see the z
                        // it continues from.
                        self.store_state();
                    }
                }
            }
            from = self.fired.len();
            if self.root_signs()? == 0 {
                self.update_stats();
                return Ok(false);
            }
            if let EventKind::Root { index, .. } = self.fired[from] {
                self.count_instant(index)?;
            }
        }
    }

    /// Consistent `y`, `x'` for the handler's `x`, written into diffsol's
    /// state (which restarts it at order 1).
    fn reinitialize(&mut self) -> Result<(), StepError> {
        let mut problem = self.eqn.problem.borrow_mut();
        self.init.solve(
            &mut **problem,
            self.t,
            &mut self.z,
            &mut self.zp,
            &self.options,
            &mut self.own,
        )?;
        drop(problem);
        self.store_state();
        Ok(())
    }

    /// `z`, `z'` into diffsol's state: `u = [z; x']` and its derivative
    /// (see [`DaeEquations::derivative`]).
    fn store_state(&mut self) {
        join(self.dims, &self.z, &self.zp, &mut self.u);
        self.eqn.derivative(self.t, &self.u, &mut self.du);
        let h = self.restart_step(self.solver.state().h);
        let state = self.solver.state_mut();
        slice_mut(state.y).copy_from_slice(&self.u);
        slice_mut(state.dy).copy_from_slice(&self.du);
        *state.h = h;
    }

    /// The first step after a (re)start at `(t, u, u')`: diffsol restarts at
    /// order 1, whose local error is about `h²/2 ‖u''‖`, so
    /// `h = 0.5 √(2 / ‖u''‖)` in the weighted RMS norm of the error test,
    /// with `u''` by a forward difference of [`DaeEquations::derivative`];
    /// at most `h_old` (the step before an event, which the error test had
    /// accepted), and at least the minimum step. Keeping `h_old` instead
    /// fails: after a jump (a bounce) the old step can be many halvings too
    /// long for order 1, more than the allowed error-test failures (measured:
    /// the bouncing ball, and `models/base.hyb` at t = 11 s, `phv.hyb` at
    /// 23 s of the NEDC).
    fn restart_step(&mut self, h_old: f64) -> f64 {
        let t = self.t;
        // Small against the dynamics (a millionth of the last step), large
        // against the rounding of t.
        let delta = (1e-6 * h_old).max(16.0 * f64::EPSILON * t.abs().max(1.0));
        for i in 0..self.u.len() {
            self.u_trial[i] = self.u[i] + delta * self.du[i];
        }
        self.eqn.derivative(t + delta, &self.u_trial, &mut self.du_trial);
        for i in 0..self.u.len() {
            self.du_trial[i] = (self.du_trial[i] - self.du[i]) / delta;
        }
        let curvature = wrms(&self.du_trial, &self.u, self.options.rtol, &self.atol);
        let h_min = self.eqn_h_min;
        let h = if curvature.is_finite() && curvature > 0.0 {
            0.5 * (2.0 / curvature).sqrt()
        } else {
            h_old
        };
        h.min(h_old).max(h_min)
    }

    /// diffsol's current `(t, u)` into `t`, `z`, `zp`.
    fn load_state(&mut self) {
        let state = self.solver.state();
        self.t = state.t;
        self.u.copy_from_slice(slice(state.y));
        DaeEquations::<P>::split(self.dims, &self.u, &mut self.z, &mut self.zp);
    }

    /// Evaluates the root functions at the current point against the sign
    /// reference; sign changes go to `fired`. Returns how many.
    fn root_signs(&mut self) -> Result<usize, StepError> {
        let mut problem = self.eqn.problem.borrow_mut();
        let result = self.roots.update(
            &mut **problem,
            self.t,
            &self.z,
            &self.zp,
            &mut self.own,
            &mut self.fired,
        );
        drop(problem);
        result.map_err(|(kind, i)| self.error(kind, 0.0, Some(i)))
    }

    fn count_instant(&mut self, root: usize) -> Result<(), StepError> {
        let max = self.options.max_event_iterations;
        self.instant.count(self.t, self.h, root, max)
    }

    /// Where the integration must stop next: the next time event or `t_stop`.
    fn horizon(&self) -> f64 {
        let t_stop = self.options.t_stop;
        self.next_time
            .filter(|&te| te > self.t)
            .map_or(t_stop, |te| te.min(t_stop))
    }

    /// diffsol's counters, ours and the callbacks'.
    fn update_stats(&mut self) {
        let d = self.solver.get_statistics();
        let c = self.eqn.counters.get();
        let o = &self.own;
        self.stats = Stats {
            steps: d.number_of_steps,
            rejected_steps: d.number_of_error_test_failures,
            newton_failures: d.number_of_nonlinear_solver_fails,
            newton_iterations: d.number_of_nonlinear_solver_iterations + o.newton_iterations,
            residual_evals: c.residual_evals + o.residual_evals,
            jacobian_evals: c.jacobian_evals + o.jacobian_evals,
            lu_factorizations: d.number_of_linear_solver_setups + o.lu_factorizations,
            root_evals: c.root_evals + o.root_evals,
            events: o.events,
            homotopy_solves: o.homotopy_solves,
            substepped: 0,
            damped: 0,
        };
    }

    fn error(&self, kind: FailureKind, h: f64, component: Option<usize>) -> StepError {
        StepError {
            kind,
            t: self.t,
            h,
            component,
        }
    }

    /// The error for a failed diffsol call: the cause a callback
    /// diagnosed, if any, else diffsol's.
    fn failure(&self, e: &DiffsolError) -> StepError {
        let h = self.solver.state().h;
        match self.eqn.failure.borrow_mut().take() {
            Some((kind, i)) => self.error(kind, h, Some(i)),
            None => self.error(diffsol_failure(e), h, None),
        }
    }
}

/// `‖v‖` with the weights of the error test at `u`.
fn wrms(v: &[f64], u: &[f64], rtol: f64, atol: &[f64]) -> f64 {
    let sum: f64 = v
        .iter()
        .zip(u)
        .zip(atol)
        .map(|((v, u), atol)| (v / (rtol * u.abs() + atol)).powi(2))
        .sum();
    (sum / v.len() as f64).sqrt()
}

/// `atol · nominal` for `u = [z; x']`, the states' nominal for `x'`.
fn atol_of(nominal: &[f64], dims: Dims, atol: f64) -> Vec<f64> {
    let states = &nominal[..dims.n_states];
    nominal.iter().chain(states).map(|m| atol * m).collect()
}

/// `u = [z; x']`.
fn join(dims: Dims, z: &[f64], zp: &[f64], u: &mut [f64]) {
    let n = dims.len();
    u[..n].copy_from_slice(z);
    u[n..].copy_from_slice(&zp[..dims.n_states]);
}

/// Our kind for a diffsol error.
fn diffsol_failure(e: &DiffsolError) -> FailureKind {
    match e {
        DiffsolError::OdeSolverError(OdeSolverError::StepSizeTooSmall { .. }) => {
            FailureKind::StepSizeUnderflow
        }
        DiffsolError::OdeSolverError(OdeSolverError::TooManyErrorTestFailures { .. }) => {
            FailureKind::ErrorTestFailure
        }
        DiffsolError::OdeSolverError(OdeSolverError::TooManyNonlinearSolverFailures {
            ..
        }) => FailureKind::ConvergenceFailure,
        DiffsolError::OdeSolverError(OdeSolverError::TooManyTimesteps { .. }) => {
            FailureKind::TooManySteps
        }
        other => FailureKind::Diffsol(other.to_string()),
    }
}
