//! The sparse linear solver of the IDA backend ([`LinearSolver::Sparse`],
//! and [`LinearSolver::Automatic`] on large sparse problems).
//!
//! IDA's iteration matrix `∂F/∂z + cj ∂F/∂z'` is a SUNDIALS
//! compressed-sparse-column matrix (`SUNSparseMatrix`) over the problem's
//! structural pattern ([`DaeProblem::jacobian_pattern`]), filled by
//! [`jacobian`] (the `IDALsJacFn`) from the pattern's entries
//! ([`DaeProblem::jacobian_entries`]; from the problem's dense Jacobian when
//! it gives no entries), and factored by the crate's [`SparseLu`] (faer's
//! simplicial LU, the COLAMD column order fixed once with the pattern, one
//! numeric factorization per setup) inside a custom `SUNLinearSolver`.
//!
//! The solver is of SUNDIALS' direct (matrix-based) type, not
//! matrix-embedded: IDA never sets up a matrix-embedded solver (`ida_ls.c`
//! drops `lsetup` for that type and calls only `solve`), so such a solver
//! would have to evaluate and factor the matrix at every Newton iteration,
//! or guess when IDA wants a new one. As a direct solver it is set up
//! exactly when IDA's own strategy asks for a fresh matrix (a `cj` changed
//! beyond IDA's ratio, a convergence failure), and IDA scales the
//! corrections of a matrix made with an older `cj` as it does for the
//! dense solver; the two differ only in the LU.
//!
//! A zero pivot fails the setup with `SUNLS_LUFACT_FAIL` (recoverable: IDA
//! cuts the step), and `SUNLinSolLastFlag` is then the pivot's 1-based
//! column, the convention of SUNDIALS' dense solver, so that
//! [`Ida`](super::Ida) names the unknown the same way for both.

use super::{guard, vector, UserData, FATAL, RECOVERABLE};
use crate::error::FailureKind;
use crate::options::LinearSolver;
use crate::problem::{DaeProblem, HybridProblem};
use crate::sparse::SparseLu;
use faer::Mat;
use std::any::Any;
use std::ffi::{c_int, c_void};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr;
use sundials_sys as sun;

/// How [`jacobian`] fills the sparse iteration matrix: the compressed
/// columns of the pattern, and where each of the problem's pattern entries
/// goes in them. Lives in the callbacks' [`UserData`].
pub(super) struct SparseJacobian {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// For each entry in the problem's order, its place among the values.
    entry_slot: Vec<usize>,
    entries: Vec<f64>,
    /// The problem's dense matrix, for a problem that gives no pattern
    /// entries (only [`DaeProblem::jacobian`]).
    dense: Option<Mat<f64>>,
}

/// The sparse solver chosen for a problem: the matrix filler for the
/// callbacks and the LU for the linear solver.
pub(super) struct SparseChoice {
    pub(super) jacobian: SparseJacobian,
    pub(super) lu: SparseLu,
}

/// Resolves `choice` for `problem` at its start values `(t, z, z')`:
/// `Some` for the sparse solver, `None` for the dense one.
/// [`LinearSolver::Automatic`] takes the sparse solver by the rule of
/// backward Euler's LU (`SparseLu::new`: a pattern, at least 40 unknowns, at
/// most 15 % structurally nonzero) and when the problem has an analytic
/// Jacobian (IDA's difference quotients exist for dense matrices only); an
/// explicit [`LinearSolver::Sparse`] that the problem cannot serve is
/// [`FailureKind::InvalidInput`].
pub(super) fn choose<P: DaeProblem + ?Sized>(
    problem: &mut P,
    choice: LinearSolver,
    t: f64,
    z: &[f64],
    zp: &[f64],
) -> Result<Option<SparseChoice>, FailureKind> {
    let n = z.len();
    let explicit = match choice {
        LinearSolver::Dense => return Ok(None),
        LinearSolver::Automatic => false,
        LinearSolver::Sparse => true,
    };
    let refuse = |why| if explicit { Err(FailureKind::InvalidInput(why)) } else { Ok(None) };
    let Some(rows) = problem.jacobian_pattern() else {
        return refuse("the sparse linear solver needs the problem's Jacobian pattern (DaeProblem::jacobian_pattern)");
    };
    let lu = if explicit { SparseLu::for_pattern(n, &rows) } else { SparseLu::new(n, &rows) };
    let Some(lu) = lu else {
        return refuse("the Jacobian pattern does not fit the problem's size");
    };
    let (col_ptr, row_idx) = lu.structure();
    let mut entries = vec![0.0; lu.entry_slots().len()];
    let dense = if problem.jacobian_entries(t, z, zp, 1.0, false, &mut entries) {
        None
    } else {
        let mut a = Mat::zeros(n, n);
        if !problem.jacobian(t, z, zp, 1.0, a.as_mut()) {
            return refuse("the sparse linear solver needs the problem's Jacobian (DaeProblem::jacobian_entries or jacobian)");
        }
        Some(a)
    };
    let jacobian = SparseJacobian {
        col_ptr: col_ptr.to_vec(),
        row_idx: row_idx.to_vec(),
        entry_slot: lu.entry_slots().to_vec(),
        entries,
        dense,
    };
    Ok(Some(SparseChoice { jacobian, lu }))
}

impl SparseJacobian {
    /// Structural nonzeros of the matrix.
    fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// A `SUNSparseMatrix` in compressed columns with the pattern's
    /// structure (values zero), or null when SUNDIALS cannot allocate it.
    ///
    /// # Safety
    /// `ctx` must be a live SUNDIALS context.
    pub(super) unsafe fn create_matrix(&self, ctx: sun::SUNContext) -> sun::SUNMatrix {
        let n = self.col_ptr.len() - 1;
        let nnz = self.nnz();
        let index = |k: usize| k as sun::sunindextype;
        // SAFETY: a constructor call; the arrays it allocates have n + 1
        // pointers and `max(nnz, 1)` indices and values.
        unsafe {
            let m = sun::SUNSparseMatrix(index(n), index(n), index(nnz.max(1)), sun::CSC_MAT as c_int, ctx);
            if m.is_null() {
                return m;
            }
            let pointers = std::slice::from_raw_parts_mut(sun::SUNSparseMatrix_IndexPointers(m), n + 1);
            for (p, &k) in pointers.iter_mut().zip(&self.col_ptr) {
                *p = index(k);
            }
            let rows = std::slice::from_raw_parts_mut(sun::SUNSparseMatrix_IndexValues(m), nnz);
            for (r, &i) in rows.iter_mut().zip(&self.row_idx) {
                *r = index(i);
            }
            m
        }
    }

    /// Writes the iteration matrix at `(t, z, z', cj)` into `values` (in
    /// the order of the compressed columns). A non-finite value names its
    /// column, as the dense path does.
    fn fill<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &[f64],
        zp: &[f64],
        cj: f64,
        values: &mut [f64],
    ) -> Result<(), (FailureKind, usize)> {
        let n = self.col_ptr.len() - 1;
        match &mut self.dense {
            None => {
                if !problem.jacobian_entries(t, z, zp, cj, false, &mut self.entries) {
                    return Err((FailureKind::InvalidInput("jacobian_entries() returned false after true"), 0));
                }
                // A row listed twice in a column: the two values add up.
                values.fill(0.0);
                for (&slot, &v) in self.entry_slot.iter().zip(&self.entries) {
                    values[slot] += v;
                }
            }
            Some(a) => {
                a.fill(0.0);
                if !problem.jacobian(t, z, zp, cj, a.as_mut()) {
                    return Err((FailureKind::InvalidInput("jacobian() returned false after true"), 0));
                }
                for j in 0..n {
                    for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                        values[k] = a[(self.row_idx[k], j)];
                    }
                }
            }
        }
        for j in 0..n {
            if values[self.col_ptr[j]..self.col_ptr[j + 1]].iter().any(|v| !v.is_finite()) {
                return Err((FailureKind::NonFiniteResidual, j));
            }
        }
        Ok(())
    }
}

/// `IDALsJacFn` of the sparse solver: the iteration matrix into IDA's
/// `SUNSparseMatrix` (IDA zeroes it first). A non-finite entry is
/// recoverable and names its column.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe extern "C" fn jacobian<P: HybridProblem + ?Sized>(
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
    // SAFETY: IDA passes its user data, live vectors and the sparse matrix
    // made by `create_matrix` from the same `SparseJacobian`, whose values
    // array holds its `nnz` entries.
    unsafe {
        guard::<P>(data, |user: &mut UserData<'_, P>| {
            let n = user.n;
            // At a restart time the problem's right limit, as in the other callbacks.
            let t = user.time(t);
            let Some(sparse) = user.sparse.as_mut() else {
                user.cause = Some((FailureKind::InvalidInput("sparse Jacobian without a sparse solver"), 0));
                return FATAL;
            };
            let values = std::slice::from_raw_parts_mut(sun::SUNSparseMatrix_Data(jac), sparse.nnz());
            match sparse.fill(&mut *user.problem, t, vector(yy, n), vector(yp, n), cj, values) {
                Ok(()) => 0,
                Err(cause @ (FailureKind::NonFiniteResidual, _)) => {
                    user.cause = Some(cause);
                    RECOVERABLE
                }
                Err(cause) => {
                    user.cause = Some(cause);
                    FATAL
                }
            }
        })
    }
}

/// Where a panic caught in the linear solver goes: the callbacks' panic
/// slot in [`UserData`], which [`Ida`](super::Ida) resumes once IDA has
/// returned.
pub(super) type PanicSlot = *mut Option<Box<dyn Any + Send>>;

/// The content of the custom `SUNLinearSolver`, owned by it (freed by its
/// `free` operation).
struct Content {
    lu: SparseLu,
    n: usize,
    /// The 1-based column of the zero pivot of the last failed setup, 0
    /// after a successful one (the dense solver's convention).
    last_flag: sun::sunindextype,
    /// Whether the last setup succeeded (a solve needs its factors).
    factored: bool,
    panic: PanicSlot,
}

/// A custom direct `SUNLinearSolver` factoring with `lu` (see the module
/// documentation), or null when SUNDIALS cannot allocate it.
///
/// # Safety
/// `ctx` must be a live SUNDIALS context, and `panic` must stay valid
/// until the solver is freed.
pub(super) unsafe fn create_solver(ctx: sun::SUNContext, lu: SparseLu, n: usize, panic: PanicSlot) -> sun::SUNLinearSolver {
    // SAFETY: a constructor call; a non-null solver comes with an ops table
    // of null entries, which we fill.
    unsafe {
        let s = sun::SUNLinSolNewEmpty(ctx);
        if s.is_null() {
            return s;
        }
        let ops = &mut *(*s).ops;
        ops.gettype = Some(get_type);
        ops.getid = Some(get_id);
        ops.setup = Some(setup);
        ops.solve = Some(solve);
        ops.lastflag = Some(last_flag);
        ops.free = Some(free);
        let content = Content {
            lu,
            n,
            last_flag: 0,
            factored: false,
            panic,
        };
        (*s).content = Box::into_raw(Box::new(content)).cast();
        s
    }
}

/// The solver's content.
///
/// # Safety
/// `s` must be a solver made by [`create_solver`] and not yet freed; no
/// other reference to its content may be live.
unsafe fn content<'a>(s: sun::SUNLinearSolver) -> &'a mut Content {
    // SAFETY: per the contract.
    unsafe { &mut *(*s).content.cast::<Content>() }
}

/// Runs an operation, turning a panic into an unrecoverable failure (kept
/// for [`Ida`](super::Ida) to resume) so that it does not unwind into C;
/// after a panic every operation fails at once.
///
/// # Safety
/// As for [`content`].
unsafe fn run(s: sun::SUNLinearSolver, body: impl FnOnce(&mut Content) -> c_int) -> c_int {
    // SAFETY: per the contract; the panic slot outlives the solver.
    unsafe {
        let content = content(s);
        let slot = &mut *content.panic;
        if slot.is_some() {
            return sun::SUN_ERR_EXT_FAIL;
        }
        match catch_unwind(AssertUnwindSafe(|| body(&mut *content))) {
            Ok(flag) => flag,
            Err(payload) => {
                *slot = Some(payload);
                // An unrecoverable code that `idaLsSolve` passes on as one
                // (it treats codes it does not list as success).
                sun::SUN_ERR_EXT_FAIL
            }
        }
    }
}

unsafe extern "C" fn get_type(_s: sun::SUNLinearSolver) -> sun::SUNLinearSolver_Type {
    sun::SUNLinearSolver_Type_SUNLINEARSOLVER_DIRECT
}

unsafe extern "C" fn get_id(_s: sun::SUNLinearSolver) -> sun::SUNLinearSolver_ID {
    sun::SUNLinearSolver_ID_SUNLINEARSOLVER_CUSTOM
}

/// Factors `a` (the sparse matrix [`jacobian`] filled). A zero pivot is
/// `SUNLS_LUFACT_FAIL` with its column in the last flag; non-finite values
/// never reach here ([`jacobian`] fails on them first).
unsafe extern "C" fn setup(s: sun::SUNLinearSolver, a: sun::SUNMatrix) -> c_int {
    // SAFETY: IDA passes the solver and the matrix attached with it, made
    // by `create_matrix` for the same pattern as the LU's.
    unsafe {
        run(s, |c| {
            let nnz = c.lu.structure().1.len();
            let values = std::slice::from_raw_parts(sun::SUNSparseMatrix_Data(a), nnz);
            match c.lu.factor_compressed(values) {
                Ok(()) => {
                    c.last_flag = 0;
                    c.factored = true;
                    0
                }
                Err((_, column)) => {
                    c.last_flag = column as sun::sunindextype + 1;
                    c.factored = false;
                    sun::SUNLS_LUFACT_FAIL as c_int
                }
            }
        })
    }
}

/// `x ← A⁻¹ b` with the last factorization (`tol` is for iterative
/// solvers). Without one it fails recoverably.
unsafe extern "C" fn solve(
    s: sun::SUNLinearSolver,
    _a: sun::SUNMatrix,
    x: sun::N_Vector,
    b: sun::N_Vector,
    _tol: f64,
) -> c_int {
    // SAFETY: IDA passes two live serial vectors of length n (possibly the
    // same one: the copy allows overlap, and only `x` is then borrowed).
    unsafe {
        run(s, |c| {
            if !c.factored {
                return sun::SUNLS_PACKAGE_FAIL_REC as c_int;
            }
            let (x, b) = (sun::N_VGetArrayPointer(x), sun::N_VGetArrayPointer(b));
            ptr::copy(b, x, c.n);
            c.lu.solve(std::slice::from_raw_parts_mut(x, c.n));
            0
        })
    }
}

unsafe extern "C" fn last_flag(s: sun::SUNLinearSolver) -> sun::sunindextype {
    // SAFETY: IDA passes the live solver.
    unsafe { content(s).last_flag }
}

/// Frees the content, then the solver and its ops table.
unsafe extern "C" fn free(s: sun::SUNLinearSolver) -> sun::SUNErrCode {
    if s.is_null() {
        return 0;
    }
    // SAFETY: the content was boxed by `create_solver` and is dropped once
    // (the pointer is cleared).
    unsafe {
        let content = (*s).content.cast::<Content>();
        if !content.is_null() {
            drop(Box::from_raw(content));
            (*s).content = ptr::null_mut();
        }
        sun::SUNLinSolFreeEmpty(s);
    }
    0
}
