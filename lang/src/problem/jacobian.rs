//! The iteration matrix `dF/dz + cj dF/dz'` by compressed forward-mode sweeps.
//!
//! One tangent sweep per unknown costs `n` evaluations of the whole residual; a vehicle model
//! with a hundred unknowns spent most of its run there. Columns whose rows do not overlap are
//! seeded together and separated afterwards by the sparsity pattern (Curtis, Powell and Reid,
//! "On the estimation of sparse Jacobian matrices", 1974), with the columns grouped by greedy
//! distance-2 colouring. Seeding `z_j` with 1 and `z'_j` with `cj` gives the column of the
//! iteration matrix in the same sweep, so a matrix costs one sweep per group.

use crate::tape::{EvalStatus, Slot, Tape, Workspace};

#[derive(Clone, Debug)]
pub(super) struct ColoredJacobian {
    /// Columns seeded together, per sweep.
    groups: Vec<Vec<usize>>,
    /// The rows each column can reach (the structural pattern, from the tape's dependencies).
    rows: Vec<Vec<usize>>,
    z_start: usize,
    zp_start: usize,
    n_states: usize,
    seeds: Vec<f64>,
    values: Vec<f64>,
    tangents: Vec<f64>,
}

impl ColoredJacobian {
    /// Groups the `n` columns of `tape`'s residual; `z_j` is input slot `z_start + j`, `z'_j`
    /// (read for the first `n_states` only) `zp_start + j`.
    pub(super) fn new(tape: &Tape, n: usize, n_states: usize, z_start: usize, zp_start: usize) -> Self {
        let column_of = |slot: usize| {
            if (z_start..z_start + n).contains(&slot) {
                Some(slot - z_start)
            } else if (zp_start..zp_start + n_states).contains(&slot) {
                Some(slot - zp_start)
            } else {
                None
            }
        };
        let mut rows = vec![Vec::new(); n];
        let mut columns_of_row = vec![Vec::new(); n];
        for (i, row_columns) in columns_of_row.iter_mut().enumerate() {
            for &slot in tape.dependencies(i as Slot) {
                if let Some(j) = column_of(slot as usize) {
                    if rows[j].last() != Some(&i) {
                        rows[j].push(i);
                    }
                    row_columns.push(j);
                }
            }
        }
        let mut color = vec![usize::MAX; n];
        let mut groups: Vec<Vec<usize>> = Vec::new();
        let mut taken = Vec::new();
        for j in 0..n {
            taken.clear();
            taken.resize(groups.len(), false);
            for &i in &rows[j] {
                for &k in &columns_of_row[i] {
                    if color[k] != usize::MAX {
                        taken[color[k]] = true;
                    }
                }
            }
            let c = taken.iter().position(|t| !t).unwrap_or(groups.len());
            if c == groups.len() {
                groups.push(Vec::new());
            }
            groups[c].push(j);
            color[j] = c;
        }
        ColoredJacobian {
            groups,
            rows,
            z_start,
            zp_start,
            n_states,
            seeds: vec![0.0; tape.n_inputs()],
            values: vec![0.0; tape.n_outputs()],
            tangents: vec![0.0; tape.n_outputs()],
        }
    }

    /// The rows each column can reach.
    pub(super) fn pattern(&self) -> &[Vec<usize>] {
        &self.rows
    }

    /// Number of tangent sweeps per matrix.
    pub(super) fn sweeps(&self) -> usize {
        self.groups.len()
    }

    /// Writes the matrix whose column `j` is `a_j dF/dz_j + b_j dF/dz'_j`, `(a_j, b_j) =
    /// seed(j)` (`z'_j` only for states), of the tape's outputs, column-major `n x n`, into
    /// `jac`: `(1, cj)` for every column gives the iteration matrix `dF/dz + cj dF/dz'`, `(0, 1)`
    /// for states and `(1, 0)` for the others the initialization matrix `[dF/dx' | dF/dy]`.
    /// Allocates nothing; the statuses of the sweeps are combined.
    pub(super) fn matrix(&mut self, tape: &Tape, inputs: &[f64], seed: impl Fn(usize) -> (f64, f64), jac: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        let n = self.rows.len();
        jac[..n * n].iter_mut().for_each(|x| *x = 0.0);
        let mut status = EvalStatus::default();
        for group in &self.groups {
            for &j in group {
                let (a, b) = seed(j);
                self.seeds[self.z_start + j] = a;
                if j < self.n_states {
                    self.seeds[self.zp_start + j] = b;
                }
            }
            let s = tape.eval_with_tangent(inputs, &self.seeds, &mut self.values, &mut self.tangents, ws);
            status = status.combine(s);
            for &j in group {
                self.seeds[self.z_start + j] = 0.0;
                if j < self.n_states {
                    self.seeds[self.zp_start + j] = 0.0;
                }
                for &i in &self.rows[j] {
                    jac[j * n + i] = self.tangents[i];
                }
            }
        }
        status
    }
}
