//! Sparse LU of the solver's matrices, for problems that state their
//! structural sparsity ([`DaeProblem::jacobian_pattern`](crate::DaeProblem::jacobian_pattern)).
//!
//! The iteration matrix of a vehicle model (n ≈ 150) has a few nonzeros per
//! column; a dense LU costs `2n³/3` flops for it, and with a fresh matrix
//! every few steps (which Newton needs to converge in two iterations) that
//! was a third of a run. The fill-reducing column order is computed once by
//! COLAMD; each factorization is faer's left-looking simplicial LU with
//! partial pivoting (Gilbert-Peierls), whose cost follows the nonzeros.

use crate::error::FailureKind;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::perm::Perm;
use faer::sparse::linalg::colamd;
use faer::sparse::linalg::lu::simplicial::{self, SimplicialLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, MatRef, Par};

/// Use the sparse LU from this size on, when at most this share of the
/// entries is structurally nonzero; below, the dense LU is as fast.
const MIN_SIZE: usize = 40;
const MAX_DENSITY: f64 = 0.15;

/// `P A Q = L U` over a fixed structural pattern.
pub(crate) struct SparseLu {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    /// For each entry of the pattern as the problem lists it (duplicates
    /// included), its place in `values`; and the problem's values of them.
    entry_slot: Vec<usize>,
    entries: Vec<f64>,
    col_max: Vec<f64>,
    /// COLAMD's column order, fixed with the pattern.
    col_perm: Perm<usize>,
    /// The row order of the last factorization (partial pivoting): its
    /// workspace, and the checked permutation the solves use.
    row_perm: Vec<usize>,
    row_perm_inv: Vec<usize>,
    row_order: Option<Perm<usize>>,
    lu: SimplicialLu<usize, f64>,
    stack: MemBuffer,
}

impl SparseLu {
    /// For the pattern `rows[j]` (the rows of column `j` that can be
    /// nonzero), or `None` when the matrix is small or dense enough for the
    /// dense LU, or the pattern does not fit `n`.
    pub(crate) fn new(n: usize, rows: &[Vec<usize>]) -> Option<Self> {
        let nnz: usize = rows.iter().map(Vec::len).sum();
        if n < MIN_SIZE || nnz as f64 > MAX_DENSITY * (n * n) as f64 {
            return None;
        }
        Self::for_pattern(n, rows)
    }

    /// As [`new`](Self::new) at any size and density, for a caller that chose
    /// the sparse LU itself (IDA's `LinearSolver::Sparse`); `None` when the
    /// pattern does not fit `n`.
    pub(crate) fn for_pattern(n: usize, rows: &[Vec<usize>]) -> Option<Self> {
        let nnz: usize = rows.iter().map(Vec::len).sum();
        if rows.len() != n {
            return None;
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(nnz);
        let mut entry_slot = Vec::with_capacity(nnz);
        col_ptr.push(0);
        for listed in rows {
            let mut column = listed.clone();
            column.sort_unstable();
            column.dedup();
            if column.last().is_some_and(|&i| i >= n) {
                return None;
            }
            let start = row_idx.len();
            entry_slot.extend(listed.iter().map(|i| start + column.partition_point(|r| r < i)));
            row_idx.extend(column);
            col_ptr.push(row_idx.len());
        }
        let symbolic = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let (mut col_perm, mut col_perm_inv) = (vec![0usize; n], vec![0usize; n]);
        let mut order_stack = MemBuffer::try_new(colamd::order_scratch::<usize>(n, n, row_idx.len())).ok()?;
        colamd::order(&mut col_perm, &mut col_perm_inv, symbolic, Default::default(), MemStack::new(&mut order_stack)).ok()?;
        let req = StackReq::any_of(&[
            simplicial::factorize_simplicial_numeric_lu_scratch::<usize, f64>(n, n),
            // The permutations of the solve need a column of scratch.
            StackReq::new::<f64>(n),
            faer::perm::permute_rows_in_place_scratch::<usize, f64>(n, 1),
        ]);
        Some(SparseLu {
            n,
            values: vec![0.0; row_idx.len()],
            entries: vec![0.0; entry_slot.len()],
            entry_slot,
            col_ptr,
            row_idx,
            col_max: vec![0.0; n],
            col_perm: Perm::new_checked(col_perm.into_boxed_slice(), col_perm_inv.into_boxed_slice(), n),
            row_perm: vec![0; n],
            row_perm_inv: vec![0; n],
            row_order: None,
            lu: SimplicialLu::new(),
            stack: MemBuffer::try_new(req).ok()?,
        })
    }

    /// Factors the pattern's entries of the dense `a`. The tests and the
    /// errors are those of the dense LU: a non-finite entry, or a pivot
    /// `|U_jj| ≤ 16 n ε` times its column's largest entry (singular), name
    /// the unknown (column) concerned.
    pub(crate) fn factor(&mut self, a: MatRef<'_, f64>) -> Result<(), (FailureKind, usize)> {
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                self.values[k] = a[(self.row_idx[k], j)];
            }
        }
        self.factor_values()
    }

    /// The compressed columns of the pattern (each column's rows sorted,
    /// duplicates merged): column pointers and row indices. The values of
    /// [`factor_compressed`](Self::factor_compressed) follow this order.
    #[cfg_attr(not(feature = "ida"), allow(dead_code))]
    pub(crate) fn structure(&self) -> (&[usize], &[usize]) {
        (&self.col_ptr, &self.row_idx)
    }

    /// For each entry of the pattern as the problem lists it, its place in
    /// the order of [`structure`](Self::structure).
    #[cfg_attr(not(feature = "ida"), allow(dead_code))]
    pub(crate) fn entry_slots(&self) -> &[usize] {
        &self.entry_slot
    }

    /// Factors the matrix whose values, in the order of
    /// [`structure`](Self::structure), are `values` (as many as row indices).
    #[cfg_attr(not(feature = "ida"), allow(dead_code))]
    pub(crate) fn factor_compressed(&mut self, values: &[f64]) -> Result<(), (FailureKind, usize)> {
        self.values.copy_from_slice(values);
        self.factor_values()
    }

    /// The buffer for the problem's entries ([`DaeProblem::jacobian_entries`](crate::DaeProblem::jacobian_entries)).
    pub(crate) fn entries_mut(&mut self) -> &mut [f64] {
        &mut self.entries
    }

    /// Factors the matrix of the entries written into [`entries_mut`](Self::entries_mut).
    pub(crate) fn factor_entries(&mut self) -> Result<(), (FailureKind, usize)> {
        self.values.fill(0.0);
        for (&slot, &v) in self.entry_slot.iter().zip(&self.entries) {
            self.values[slot] += v;
        }
        self.factor_values()
    }

    fn factor_values(&mut self) -> Result<(), (FailureKind, usize)> {
        for j in 0..self.n {
            let mut m = 0.0f64;
            for &v in &self.values[self.col_ptr[j]..self.col_ptr[j + 1]] {
                if !v.is_finite() {
                    return Err((FailureKind::NonFiniteResidual, j));
                }
                m = m.max(v.abs());
            }
            self.col_max[j] = m;
        }
        let matrix = SparseColMatRef::new(SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx), &self.values);
        self.row_order = None;
        let col_perm = self.col_perm.as_ref();
        let column = |j: usize| col_perm.arrays().0[j];
        simplicial::factorize_simplicial_numeric_lu(&mut self.row_perm, &mut self.row_perm_inv, &mut self.lu, matrix, col_perm, MemStack::new(&mut self.stack))
            .map_err(|e| match e {
                faer::sparse::linalg::LuError::SymbolicSingular { index } => (FailureKind::SingularJacobian, column(index)),
                faer::sparse::linalg::LuError::Generic(_) => (FailureKind::SingularJacobian, 0),
            })?;
        // The pivot is the last entry of each column of U.
        let u = self.lu.u_factor_unsorted();
        let threshold = 16.0 * self.n as f64 * f64::EPSILON;
        for j in 0..self.n {
            let pivot = u.val_of_col(j).last().copied().unwrap_or(0.0);
            let original = column(j);
            if !pivot.is_finite() || pivot.abs() <= threshold * self.col_max[original] {
                return Err((FailureKind::SingularJacobian, original));
            }
        }
        let (fwd, inv) = (self.row_perm.clone().into_boxed_slice(), self.row_perm_inv.clone().into_boxed_slice());
        self.row_order = Some(Perm::new_checked(fwd, inv, self.n));
        Ok(())
    }

    /// `rhs ← A⁻¹ rhs` with the last successful factorization (none: `rhs` is kept).
    pub(crate) fn solve(&mut self, rhs: &mut [f64]) {
        let Some(row_order) = &self.row_order else { return };
        self.lu.solve_in_place_with_conj(
            row_order.as_ref(),
            self.col_perm.as_ref(),
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, self.n, 1),
            Par::Seq,
            MemStack::new(&mut self.stack),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// A 60 x 60 tridiagonal-plus-corner matrix whose first pivot needs a row
    /// exchange: the solve matches the product it inverts to 1e-12.
    #[test]
    fn solves_a_pivoting_sparse_system() {
        let n = 60;
        let mut a = Mat::<f64>::zeros(n, n);
        let mut rows = vec![Vec::new(); n];
        for j in 0..n {
            for i in [j.wrapping_sub(1), j, j + 1] {
                if i < n {
                    a[(i, j)] = if i == j { if j == 0 { 1e-3 } else { 4.0 } } else { 1.0 + (i + 2 * j) as f64 * 0.01 };
                    rows[j].push(i);
                }
            }
        }
        a[(n - 1, 0)] = 2.0;
        rows[0].push(n - 1);
        let mut lu = SparseLu::new(n, &rows).expect("sparse enough");
        lu.factor(a.as_ref()).unwrap();
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| a[(i, j)] * x[j]).sum()).collect();
        lu.solve(&mut b);
        let err = b.iter().zip(&x).map(|(u, v)| (u - v).abs()).fold(0.0, f64::max);
        assert!(err < 1e-12, "max error {err:e}");
    }

    /// The problem's entries, in its own order with a row listed twice in a
    /// column, give the factorization of the matrix they add up to: the same
    /// solution bit for bit as factoring the dense matrix.
    #[test]
    fn entries_with_duplicates_factor_their_sum() {
        let n = 45;
        let mut a = Mat::<f64>::zeros(n, n);
        // Column j lists rows j + 1 (if any), j, and j again: two entries on the diagonal.
        let mut rows = vec![Vec::new(); n];
        let mut entries = Vec::new();
        for j in 0..n {
            if j + 1 < n {
                rows[j].push(j + 1);
                entries.push(0.5 + j as f64 * 0.01);
                a[(j + 1, j)] = 0.5 + j as f64 * 0.01;
            }
            for part in [3.0, 1.0 + j as f64 * 0.02] {
                rows[j].push(j);
                entries.push(part);
                a[(j, j)] += part;
            }
        }
        let mut from_matrix = SparseLu::new(n, &rows).expect("sparse enough");
        from_matrix.factor(a.as_ref()).unwrap();
        let mut from_entries = SparseLu::new(n, &rows).expect("sparse enough");
        from_entries.entries_mut().copy_from_slice(&entries);
        from_entries.factor_entries().unwrap();
        let (mut x, mut y): (Vec<f64>, Vec<f64>) = ((0..n).map(|i| (i as f64).cos()).collect(), vec![0.0; n]);
        y.copy_from_slice(&x);
        from_matrix.solve(&mut x);
        from_entries.solve(&mut y);
        assert!(x.iter().zip(&y).all(|(a, b)| a.to_bits() == b.to_bits()), "{x:?} vs {y:?}");
    }

    /// A structurally present but numerically dependent column is singular,
    /// named by its index, like the dense LU does.
    #[test]
    fn names_a_dependent_column() {
        let n = 50;
        let mut a = Mat::<f64>::zeros(n, n);
        let mut rows = vec![Vec::new(); n];
        for j in 0..n {
            a[(j, j)] = 2.0;
            rows[j].push(j);
        }
        // Column 7 = 3 x column 3 on rows 3 and 7; column 3 also has row 7.
        a[(7, 3)] = 1.0;
        rows[3].push(7);
        a[(3, 7)] = 6.0;
        a[(7, 7)] = 3.0;
        rows[7].push(3);
        let mut lu = SparseLu::new(n, &rows).unwrap();
        assert!(matches!(lu.factor(a.as_ref()), Err((FailureKind::SingularJacobian, 3 | 7))));
    }

    #[test]
    fn small_or_dense_patterns_stay_dense() {
        assert!(SparseLu::new(10, &vec![vec![0]; 10]).is_none());
        assert!(SparseLu::new(50, &vec![(0..50).collect(); 50]).is_none());
    }
}
