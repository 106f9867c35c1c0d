//! Dense LU with partial pivoting on a matrix owned by the solver, with all
//! workspace allocated up front so factor and solve never allocate, and the
//! assembly of the two matrices the solver factors (by the sparse LU of
//! `sparse.rs` when the problem states a sparse pattern).

use crate::error::FailureKind;
use crate::problem::{DaeProblem, FiniteDifferences};
use crate::solution::Stats;
use crate::sparse::SparseLu;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Mat, MatMut, Par};

/// `A = Pᵀ L U`, factored in place.
pub(crate) struct DenseLu {
    a: Mat<f64>,
    col_max: Vec<f64>,
    /// The permuted right-hand side during [`solve`](Self::solve).
    x: Vec<f64>,
    /// The nonzeros of the factors by column (compressed after each factorization: the
    /// iteration matrices of vehicle models keep most of their sparsity in `L` and `U`, and
    /// the substitutions then skip the zeros): strictly lower `L`, strictly upper `U`, and the
    /// diagonal of `U`.
    lower: CompressedColumns,
    upper: CompressedColumns,
    diagonal: Vec<f64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    stack: MemBuffer,
}

impl DenseLu {
    pub(crate) fn new(n: usize) -> Self {
        let req = StackReq::any_of(&[
            factor::lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default()),
            solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
        ]);
        Self {
            a: Mat::zeros(n, n),
            col_max: vec![0.0; n],
            x: vec![0.0; n],
            lower: CompressedColumns::with_capacity(n),
            upper: CompressedColumns::with_capacity(n),
            diagonal: vec![0.0; n],
            perm: (0..n).collect(),
            perm_inv: (0..n).collect(),
            stack: MemBuffer::new(req),
        }
    }

    /// The matrix to be filled before [`factor`](Self::factor), zeroed.
    pub(crate) fn matrix_mut(&mut self) -> MatMut<'_, f64> {
        let mut a = self.a.as_mut();
        a.fill(0.0);
        a
    }

    /// Factors in place. A pivot `|U_jj| ≤ 16 n ε max_i |A_ij|` means column
    /// `j`, i.e. unknown `j`, is numerically dependent on the preceding ones.
    /// Scaling by the column maximum makes the test independent of the units
    /// of each unknown. Errors carry the failing component and
    /// `FailureKind::{NonFiniteResidual, SingularJacobian}`.
    pub(crate) fn factor(&mut self) -> Result<(), (FailureKind, usize)> {
        let n = self.a.nrows();
        for j in 0..n {
            let mut m = 0.0f64;
            for i in 0..n {
                let v = self.a[(i, j)];
                if !v.is_finite() {
                    return Err((FailureKind::NonFiniteResidual, j));
                }
                m = m.max(v.abs());
            }
            self.col_max[j] = m;
        }
        factor::lu_in_place(
            self.a.as_mut(),
            &mut self.perm,
            &mut self.perm_inv,
            Par::Seq,
            MemStack::new(&mut self.stack),
            Default::default(),
        );
        let threshold = 16.0 * n as f64 * f64::EPSILON;
        for j in 0..n {
            let u = self.a[(j, j)];
            if !u.is_finite() || u.abs() <= threshold * self.col_max[j] {
                return Err((FailureKind::SingularJacobian, j));
            }
        }
        self.lower.clear();
        self.upper.clear();
        for j in 0..n {
            let column = self.a.col_as_slice(j);
            self.upper.push_column(&column[..j], 0);
            self.diagonal[j] = column[j];
            self.lower.push_column(&column[j + 1..], j + 1);
        }
        Ok(())
    }

    /// Overwrites `rhs` with `A⁻¹ rhs` using the last successful factorization:
    /// `rhs ← P rhs`, then forward and back substitution by columns over the
    /// factors' nonzeros. For one right-hand side at the sizes of vehicle
    /// models (n ≈ 100, a few nonzeros per column) this is many times faster
    /// than faer's dense blocked triangular solves, and the solver calls it
    /// more than anything else.
    pub(crate) fn solve(&mut self, rhs: &mut [f64]) {
        let n = rhs.len();
        debug_assert_eq!(n, self.a.nrows());
        let x = &mut self.x[..n];
        for (xi, &p) in x.iter_mut().zip(&self.perm) {
            *xi = rhs[p];
        }
        for j in 0..n {
            let xj = x[j];
            if xj != 0.0 {
                for (&i, l) in self.lower.column(j) {
                    x[i as usize] -= l * xj;
                }
            }
        }
        for j in (0..n).rev() {
            x[j] /= self.diagonal[j];
            let xj = x[j];
            if xj != 0.0 {
                for (&i, u) in self.upper.column(j) {
                    x[i as usize] -= u * xj;
                }
            }
        }
        rhs.copy_from_slice(x);
    }

    /// [`solve`](Self::solve) by faer's triangular solves (the reference in tests).
    #[cfg(test)]
    fn solve_with_faer(&mut self, rhs: &mut [f64]) {
        use faer::perm::PermRef;
        let n = rhs.len();
        let perm = PermRef::new_checked(&self.perm, &self.perm_inv, n);
        solve::solve_in_place(
            self.a.as_ref(),
            self.a.as_ref(),
            perm,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            MemStack::new(&mut self.stack),
        );
    }
}

/// Nonzero entries of a matrix by column: row indices and values.
struct CompressedColumns {
    start: Vec<usize>,
    rows: Vec<u32>,
    values: Vec<f64>,
}

impl CompressedColumns {
    /// Room for a dense strictly triangular `n x n` factor, so that compressing never
    /// allocates during a simulation.
    fn with_capacity(n: usize) -> Self {
        let entries = n * n.saturating_sub(1) / 2;
        CompressedColumns { start: Vec::with_capacity(n + 1), rows: Vec::with_capacity(entries), values: Vec::with_capacity(entries) }
    }

    fn clear(&mut self) {
        self.start.clear();
        self.start.push(0);
        self.rows.clear();
        self.values.clear();
    }

    /// Appends the nonzeros of a column from `entries`, whose first element is row `first_row`.
    fn push_column(&mut self, entries: &[f64], first_row: usize) {
        for (k, &v) in entries.iter().enumerate() {
            if v != 0.0 {
                self.rows.push((first_row + k) as u32);
                self.values.push(v);
            }
        }
        self.start.push(self.rows.len());
    }

    fn column(&self, j: usize) -> impl Iterator<Item = (&u32, &f64)> {
        let range = self.start[j]..self.start[j + 1];
        self.rows[range.clone()].iter().zip(&self.values[range])
    }
}

/// Which matrix [`LinearSystem::setup`] assembles and factors.
#[derive(Copy, Clone, Debug)]
pub(crate) enum Matrix {
    /// Backward Euler iteration matrix `∂F/∂z + cj ∂F/∂z'`, unknown `z`.
    Iteration { cj: f64 },
    /// Initialization matrix `[∂F/∂x' | ∂F/∂y]`, unknowns `[x'; y]` with
    /// `n_states` differential components.
    Initialization { n_states: usize },
}

/// The factored matrix of a Newton iteration and how to build it: from
/// [`DaeProblem::jacobian`] if the problem provides it, else by differences.
pub(crate) struct LinearSystem {
    lu: DenseLu,
    fd: FiniteDifferences,
    /// `None` until the problem has been asked once.
    analytic: Option<bool>,
    /// Whether [`DaeProblem::initialization_jacobian`] may provide the matrix (until it says no).
    analytic_initialization: bool,
    /// `∂F/∂z` for the analytic initialization matrix; allocated on first use.
    scratch: Option<Mat<f64>>,
    /// The sparse LU that factors the matrix assembled in `lu`, when the
    /// problem states a sparse pattern; asked for at the first setup.
    sparse: Option<SparseLu>,
    pattern_asked: bool,
}

impl LinearSystem {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            lu: DenseLu::new(n),
            fd: FiniteDifferences::new(n),
            analytic: None,
            analytic_initialization: true,
            scratch: None,
            sparse: None,
            pattern_asked: false,
        }
    }

    /// Assembles `which` at `(t, z, z')` and factors it. `res0 = F(t, z, z')`
    /// and `increment` serve the differences ([`FiniteDifferences::columns`]).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn setup<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        which: Matrix,
        t: f64,
        z: &[f64],
        zp: &[f64],
        res0: &[f64],
        increment: &[f64],
        stats: &mut Stats,
    ) -> Result<(), (FailureKind, usize)> {
        stats.jacobian_evals += 1;
        if !self.pattern_asked {
            self.pattern_asked = true;
            self.sparse = problem.jacobian_pattern().and_then(|rows| SparseLu::new(z.len(), &rows));
        }
        // The sparse LU takes the pattern's entries straight from the problem when it gives them.
        if let Some(sparse) = &mut self.sparse {
            let (cj, init) = match which {
                Matrix::Iteration { cj } => (cj, false),
                Matrix::Initialization { .. } => (1.0, true),
            };
            if (!init || self.analytic_initialization) && self.analytic != Some(false) && problem.jacobian_entries(t, z, zp, cj, init, sparse.entries_mut()) {
                stats.lu_factorizations += 1;
                return sparse.factor_entries();
            }
        }
        if let (Matrix::Initialization { .. }, true) = (which, self.analytic_initialization) {
            if problem.initialization_jacobian(t, z, zp, self.lu.matrix_mut()) {
                return self.factor(stats);
            }
            self.analytic_initialization = false;
        }
        // The iteration matrix is linear in cj: J(1) − J(0) = ∂F/∂z'.
        let cj = match which {
            Matrix::Iteration { cj } => cj,
            Matrix::Initialization { .. } => 1.0,
        };
        if self.analytic != Some(false) {
            let provided = problem.jacobian(t, z, zp, cj, self.lu.matrix_mut());
            self.analytic = Some(provided);
        }
        match (which, self.analytic == Some(true)) {
            (Matrix::Iteration { .. }, true) => {}
            (Matrix::Iteration { cj }, false) => {
                stats.residual_evals += self.fd.columns(
                    problem,
                    t,
                    z,
                    zp,
                    res0,
                    increment,
                    |_| (1.0, cj),
                    self.lu.matrix_mut(),
                );
            }
            (Matrix::Initialization { n_states }, true) => {
                let n = z.len();
                let d = self.scratch.get_or_insert_with(|| Mat::zeros(n, n));
                d.as_mut().fill(0.0);
                problem.jacobian(t, z, zp, 0.0, d.as_mut());
                let mut a = self.lu.a.as_mut();
                for j in 0..n {
                    for i in 0..n {
                        a[(i, j)] = if j < n_states {
                            a[(i, j)] - d[(i, j)]
                        } else {
                            d[(i, j)]
                        };
                    }
                }
            }
            (Matrix::Initialization { n_states }, false) => {
                let coef = |j| if j < n_states { (0.0, 1.0) } else { (1.0, 0.0) };
                stats.residual_evals += self.fd.columns(
                    problem,
                    t,
                    z,
                    zp,
                    res0,
                    increment,
                    coef,
                    self.lu.matrix_mut(),
                );
            }
        }
        self.factor(stats)
    }

    /// Factors the assembled matrix, sparse when the pattern allows.
    fn factor(&mut self, stats: &mut Stats) -> Result<(), (FailureKind, usize)> {
        stats.lu_factorizations += 1;
        match &mut self.sparse {
            Some(sparse) => sparse.factor(self.lu.a.as_ref()),
            None => self.lu.factor(),
        }
    }

    /// `rhs ← A⁻¹ rhs` with the last successful [`setup`](Self::setup).
    pub(crate) fn solve(&mut self, rhs: &mut [f64]) {
        match &mut self.sparse {
            Some(sparse) => sparse.solve(rhs),
            None => self.lu.solve(rhs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_and_detects_singularity() {
        let mut lu = DenseLu::new(2);
        {
            let mut a = lu.matrix_mut();
            a[(0, 0)] = 0.0;
            a[(0, 1)] = 2.0;
            a[(1, 0)] = 3.0;
            a[(1, 1)] = 1.0;
        }
        lu.factor().unwrap();
        let mut b = [4.0, 5.0];
        lu.solve(&mut b);
        // 2 x1 = 4, 3 x0 + x1 = 5 → x = (1, 2), up to rounding.
        assert!(
            (b[0] - 1.0).abs() < 1e-15 && (b[1] - 2.0).abs() < 1e-15,
            "{b:?}"
        );

        {
            let mut a = lu.matrix_mut();
            a[(0, 0)] = 1.0;
            a[(1, 0)] = 2.0;
            a[(0, 1)] = 1e-3;
            a[(1, 1)] = 2e-3;
        }
        assert_eq!(lu.factor(), Err((FailureKind::SingularJacobian, 1)));
    }

    #[test]
    fn substitution_agrees_with_faer_on_a_pivoting_matrix() {
        // A pseudo-random 37 x 37 matrix with small diagonal entries, so rows are swapped.
        let n = 37;
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut lu = DenseLu::new(n);
        {
            let mut a = lu.matrix_mut();
            for j in 0..n {
                for i in 0..n {
                    a[(i, j)] = if i == j { 1e-3 * next() } else { next() };
                }
            }
        }
        lu.factor().unwrap();
        let b: Vec<f64> = (0..n).map(|_| next()).collect();
        let (mut ours, mut faer) = (b.clone(), b.clone());
        lu.solve(&mut ours);
        lu.solve_with_faer(&mut faer);
        for (x, y) in ours.iter().zip(&faer) {
            assert!((x - y).abs() <= 1e-12 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }
}
