//! The abstract problem the integrators see.
//!
//! See [`DaeProblem`] for the mathematics.

use faer::MatMut;

/// Sizes of a problem. `z` has `n_states + n_algebraic` components, ordered
/// differential states first.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Number of differential states `x` (leading components of `z`).
    pub n_states: usize,
    /// Number of algebraic variables `y` (trailing components of `z`).
    pub n_algebraic: usize,
    /// Number of zero-crossing functions `g`.
    pub n_roots: usize,
}

impl Dims {
    /// Length `n` of `z`, `z'` and the residual.
    pub fn len(&self) -> usize {
        self.n_states + self.n_algebraic
    }

    /// True when `z` is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether component `i` of `z` is differential (`i < n_states`).
    pub fn is_differential(&self, i: usize) -> bool {
        i < self.n_states
    }
}

/// The problem's nominal magnitudes ([`DaeProblem::nominal`]), with any value
/// that is not positive and finite taken as 1.
pub(crate) fn nominal_of<P: DaeProblem + ?Sized>(problem: &P) -> Vec<f64> {
    let mut nominal = vec![1.0; problem.dims().len()];
    problem.nominal(&mut nominal);
    for x in &mut nominal {
        if !(x.is_finite() && *x > 0.0) {
            *x = 1.0;
        }
    }
    nominal
}

/// A model: the fully implicit differential-algebraic system
///
/// ```text
///     F(t, z, z') = 0,    z = [x; y],   F: R × R^n × R^n → R^n
/// ```
///
/// where the first `n_states` components `x` of `z` are differential states
/// (their derivatives `x'` appear in `F`) and the remaining `n_algebraic`
/// components `y` are algebraic variables (`F` does not depend on `y'`).
/// The system is assumed to be of index 1: the iteration matrix
/// `∂F/∂z + c ∂F/∂z'` is regular for step-size parameters `c = 1/h` and the
/// initialization matrix `[∂F/∂x' | ∂F/∂y]` is regular.
///
/// Hybrid behaviour enters through [`HybridProblem`]: zero-crossing functions
/// `g(t, z, z')` whose sign changes are state events, time events at known
/// instants (sampled blocks), and an event handler that updates discrete
/// state or re-initializes `z`. Between events the problem must be smooth.
///
/// Every callback writes into caller-provided slices so that a compiled model
/// (a bytecode tape) evaluates without allocating, and so that a SUNDIALS
/// backend can forward its `N_Vector` storage directly. The mapping onto IDA
/// is one to one: [`DaeProblem::residual`] is the `IDAResFn`,
/// [`DaeProblem::jacobian`] the `IDALsJacFn` (same `cj`), [`DaeProblem::roots`]
/// the `IDARootFn`, the state/algebraic split of [`Dims`] the `IDASetId`
/// vector, and the consistent initialization that of
/// `IDACalcIC(IDA_YA_YDP_INIT)`; events are handled between `IDASolve` calls.
///
/// Callbacks take `&mut self` so an implementation can keep scratch registers
/// (e.g. a tape's register file) without interior mutability. They must not
/// change the mathematical function: discrete state changes only in
/// [`HybridProblem::handle_event`].
pub trait DaeProblem {
    /// Problem sizes; must not change during a simulation.
    fn dims(&self) -> Dims;

    /// Start values at `t`: `z` holds the states `x` (kept fixed by the
    /// consistent initialization) and guesses for `y`; `zp` holds guesses for
    /// `x'`. Both slices are zeroed before the call.
    fn initial_values(&mut self, t: f64, z: &mut [f64], zp: &mut [f64]);

    /// Writes `F(t, z, z')` into `res`. Components of `zp` belonging to
    /// algebraic variables carry no meaning and must be ignored.
    /// A non-finite value signals an evaluation failure (e.g. `sqrt` of a
    /// negative number); the integrator then retries with a smaller step.
    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]);

    /// Writes the iteration matrix `∂F/∂z + cj ∂F/∂z'` into `jac` (n × n,
    /// zeroed before the call) and returns `true`, or returns `false` when no
    /// analytic Jacobian is available; the integrator then uses
    /// [`FiniteDifferences`]. The integrator relies on linearity in `cj`.
    fn jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, jac: MatMut<'_, f64>) -> bool {
        let _ = (t, z, zp, cj, jac);
        false
    }

    /// Writes the consistent-initialization matrix `[∂F/∂x' | ∂F/∂y]` (columns
    /// of the states: `∂F/∂x'`; of the others: `∂F/∂y`) into `jac` (zeroed
    /// before the call) and returns `true`, or returns `false` when the problem
    /// does not provide it; the integrator then combines two
    /// [`jacobian`](Self::jacobian) calls (or differences).
    fn initialization_jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], jac: MatMut<'_, f64>) -> bool {
        let _ = (t, z, zp, jac);
        false
    }

    /// Nominal magnitudes of the components of `z` (all 1 on entry, the
    /// default): the absolute tolerance of component `i` is `atol *
    /// nominal[i]` (Modelica's `nominal` attribute). Values must be positive
    /// and finite.
    fn nominal(&self, nominal: &mut [f64]) {
        let _ = nominal;
    }

    /// The structural pattern of the matrices above: for each column `j`, the
    /// rows whose residual can depend on `z_j` or `z'_j`. Entries outside it
    /// must be zero. With a pattern, large sparse matrices are factored by a
    /// sparse LU; `None` (the default) keeps the dense LU.
    fn jacobian_pattern(&self) -> Option<Vec<Vec<usize>>> {
        None
    }

    /// The matrix of [`jacobian`](Self::jacobian) (`init: false`) or of
    /// [`initialization_jacobian`](Self::initialization_jacobian) (`init: true`)
    /// as its pattern's entries: `entries` holds one value per entry of
    /// [`jacobian_pattern`](Self::jacobian_pattern), column by column in its
    /// order (a row listed twice in a column: the two values are added).
    /// Returns `false` (the default) to have the dense matrix assembled
    /// instead. Spares a sparse factorization the `n × n` matrix.
    fn jacobian_entries(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, init: bool, entries: &mut [f64]) -> bool {
        let _ = (t, z, zp, cj, init, entries);
        false
    }

    /// Which components of `z` the local error test weighs (`mask`, all true on
    /// entry; the states are always tested). A problem may leave out algebraic
    /// variables that follow the states without derivatives (`y = g(x)`),
    /// whose differences of Newton-converged values only add noise to the
    /// test, and keep those computed from derivatives (accelerations), which
    /// are only as accurate as the steps. Backward Euler uses the mask (the
    /// estimate of a marked algebraic component scaled by `min(h, 1)`, see
    /// [`BackwardEuler`](crate::BackwardEuler)); IDA tests every component (its
    /// `IDASetSuppressAlg` is all or nothing).
    fn error_test_mask(&self, mask: &mut [bool]) {
        let _ = mask;
    }

    /// Number of initial equations (Modelica's `initial equation`): conditions
    /// at the start that replace the start values of as many states from
    /// [`free_states`](Self::free_states). Zero by default.
    fn n_initial_equations(&self) -> usize {
        0
    }

    /// The states (indices into `z`) whose start values are guesses, from
    /// which the initial equations determine as many as they number.
    fn free_states(&self) -> &[usize] {
        &[]
    }

    /// Writes the residuals of the initial equations at `(t, z, z')` into
    /// `res` (`n_initial_equations` components); non-finite on failure.
    fn initial_residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        let _ = (t, z, zp);
        res.fill(f64::NAN);
    }

    /// Writes the zero-crossing functions `g(t, z, z')` into `g`
    /// (`n_roots` components). A sign change of `g_i` is a state event.
    fn roots(&mut self, t: f64, z: &[f64], zp: &[f64], g: &mut [f64]) {
        let _ = (t, z, zp, g);
    }
}

/// Direction of a zero crossing of `g_i`.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Direction {
    /// `g_i` went from negative to positive.
    Rising,
    /// `g_i` went from positive to negative.
    Falling,
}

/// What triggered a call to [`HybridProblem::handle_event`].
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum EventKind {
    /// Zero crossing of root function `index`.
    Root {
        /// Index into `g`.
        index: usize,
        /// Sign change of `g_index`.
        direction: Direction,
    },
    /// A time announced by [`HybridProblem::next_time_event`] was reached.
    Time,
    /// The start of the integration, once, right after the consistent
    /// initialization (`initial()` in Modelica): discrete state may be set
    /// from the consistent values.
    Initial,
}

/// The handler's answer to an event, ordered by how much it asks for (the
/// strongest answer wins when several events are handled at once).
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum EventOutcome {
    /// Nothing changed; integration continues from the event point.
    Continue,
    /// Discrete state or `z` changed: the integrator recomputes `y` and `x'`
    /// consistently (keeping `x` as left by the handler) and restarts.
    Reinitialize,
    /// Stop the simulation at the event.
    Terminate,
}

/// A DAE with discrete behaviour: state events, time events and an event
/// handler. All methods have defaults, so a purely continuous problem just
/// writes `impl HybridProblem for MyDae {}`.
pub trait HybridProblem: DaeProblem {
    /// Reacts to an event at time `t`. `z` is the state at the event (the
    /// crossing side of a root) and may be changed (`reinit`); return
    /// [`EventOutcome::Reinitialize`] when `z` or discrete state changed.
    /// For several roots crossing at the same instant it is called once per
    /// root, in index order.
    fn handle_event(&mut self, t: f64, event: EventKind, z: &mut [f64]) -> EventOutcome {
        let _ = (t, event, z);
        EventOutcome::Continue
    }

    /// The first time event strictly after `t`, if any. The integrator lands
    /// exactly on it (the returned `f64` is the event time, bit for bit).
    fn next_time_event(&self, t: f64) -> Option<f64> {
        let _ = t;
        None
    }
}

/// Forward-difference Jacobian columns, with scratch allocated once.
///
/// For column `j` with coefficients `(a_j, b_j)` and increment `δ_j`:
///
/// ```text
///     J[:, j] = (F(t, z + a_j δ_j e_j, z' + b_j δ_j e_j) − F(t, z, z')) / δ_j
/// ```
///
/// `(a_j, b_j) = (1, cj)` gives the iteration matrix `∂F/∂z + cj ∂F/∂z'`;
/// `(0, 1)` gives `∂F/∂z'_j`. Truncation and rounding errors balance at
/// about `√ε` relative for `δ_j ≈ √ε |u_j|` (`u_j` the perturbed unknown);
/// the integrators use `δ_j = max(√ε |u_j|, atol + rtol |u_j|)`, so that a
/// zero unknown still gets an increment on the scale of its tolerance.
#[derive(Clone, Debug)]
pub struct FiniteDifferences {
    z: Vec<f64>,
    zp: Vec<f64>,
    res: Vec<f64>,
}

impl FiniteDifferences {
    /// Scratch for problems of size `n`.
    pub fn new(n: usize) -> Self {
        Self {
            z: vec![0.0; n],
            zp: vec![0.0; n],
            res: vec![0.0; n],
        }
    }

    /// Fills every column of `jac` as described on the type; `res0` must be
    /// `F(t, z, z')`, `increment[j] = δ_j > 0`. Returns the number of
    /// residual evaluations (n).
    #[allow(clippy::too_many_arguments)]
    pub fn columns<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &[f64],
        zp: &[f64],
        res0: &[f64],
        increment: &[f64],
        coef: impl Fn(usize) -> (f64, f64),
        mut jac: MatMut<'_, f64>,
    ) -> usize {
        let n = z.len();
        self.z.copy_from_slice(z);
        self.zp.copy_from_slice(zp);
        for j in 0..n {
            let (a, b) = coef(j);
            let delta = increment[j];
            self.z[j] = z[j] + a * delta;
            self.zp[j] = zp[j] + b * delta;
            problem.residual(t, &self.z, &self.zp, &mut self.res);
            for i in 0..n {
                jac[(i, j)] = (self.res[i] - res0[i]) / delta;
            }
            self.z[j] = z[j];
            self.zp[j] = zp[j];
        }
        n
    }
}
