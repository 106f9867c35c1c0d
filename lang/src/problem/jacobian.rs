//! The iteration matrix `dF/dz + cj dF/dz'` by compressed forward-mode sweeps.
//!
//! One tangent sweep per unknown costs `n` evaluations of the whole residual; a vehicle model
//! with a hundred unknowns spent most of its run there. Columns whose rows do not overlap are
//! seeded together and separated afterwards by the sparsity pattern (Curtis, Powell and Reid,
//! "On the estimation of sparse Jacobian matrices", 1974), with the columns grouped by greedy
//! distance-2 colouring. Seeding `z_j` with 1 and `z'_j` with `cj` gives the column of the
//! iteration matrix in the same sweep, so a matrix costs one sweep per group. The sweeps run
//! [`LANES`] groups at a time ([`Tape::eval_with_tangents`]: one pass over the tape computes the
//! values once and a tangent per group), which gives the same matrix bit for bit as one pass
//! per group.

use crate::tape::{EvalStatus, Slot, Tape, Workspace, LANES};

#[derive(Clone, Debug)]
pub(super) struct ColoredJacobian {
    /// Columns seeded together, per sweep.
    groups: Vec<Vec<usize>>,
    /// The rows each column can reach (the structural pattern, from the tape's dependencies).
    rows: Vec<Vec<usize>>,
    z_start: usize,
    zp_start: usize,
    n_states: usize,
    /// Lane `l` of a pass seeds the columns of group `pass * LANES + l`.
    seeds: Vec<[f64; LANES]>,
    values: Vec<f64>,
    tangents: Vec<[f64; LANES]>,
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
            seeds: vec![[0.0; LANES]; tape.n_inputs()],
            values: vec![0.0; tape.n_outputs()],
            tangents: vec![[0.0; LANES]; tape.n_outputs()],
        }
    }

    /// The rows each column can reach.
    pub(super) fn pattern(&self) -> &[Vec<usize>] {
        &self.rows
    }

    /// Number of tangent sweeps per matrix (column groups; [`LANES`] of them share a pass).
    pub(super) fn sweeps(&self) -> usize {
        self.groups.len()
    }

    /// The matrix of [`matrix`](Self::matrix) as the entries of the pattern ([`pattern`]
    /// (Self::pattern), column by column): entry `k` of column `j` at `entries[start[j] + k]`.
    /// The same values bit for bit; nothing else of `entries` is written.
    pub(super) fn entries(&mut self, tape: &Tape, inputs: &[f64], seed: impl Fn(usize) -> (f64, f64), start: &[usize], entries: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        self.sweep(tape, inputs, seed, ws, |j, k, _, value| {
            if let Some(entry) = start.get(j).and_then(|s| entries.get_mut(s + k)) {
                *entry = value;
            }
        })
    }

    /// Writes the matrix whose column `j` is `a_j dF/dz_j + b_j dF/dz'_j`, `(a_j, b_j) =
    /// seed(j)` (`z'_j` only for states), of the tape's outputs, column-major `n x n`, into
    /// `jac`: `(1, cj)` for every column gives the iteration matrix `dF/dz + cj dF/dz'`, `(0, 1)`
    /// for states and `(1, 0)` for the others the initialization matrix `[dF/dx' | dF/dy]`.
    /// Allocates nothing; the statuses of the sweeps are combined.
    pub(super) fn matrix(&mut self, tape: &Tape, inputs: &[f64], seed: impl Fn(usize) -> (f64, f64), jac: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        let n = self.rows.len();
        jac[..n * n].iter_mut().for_each(|x| *x = 0.0);
        self.sweep(tape, inputs, seed, ws, |j, _, i, value| jac[j * n + i] = value)
    }

    /// The seeded passes: `put(j, k, i, value)` for entry `k` (row `i`) of every column `j`.
    fn sweep(&mut self, tape: &Tape, inputs: &[f64], seed: impl Fn(usize) -> (f64, f64), ws: &mut Workspace, mut put: impl FnMut(usize, usize, usize, f64)) -> EvalStatus {
        let mut status = EvalStatus::default();
        let (z, zp, n_states) = (self.z_start, self.zp_start, self.n_states);
        let Self { groups, rows, seeds, values, tangents, .. } = self;
        for pass in groups.chunks(LANES) {
            set_seeds(seeds, pass, z, zp, n_states, &seed);
            let s = tape.eval_with_tangents(inputs, seeds, values, tangents, ws);
            status = status.combine(s);
            set_seeds(seeds, pass, z, zp, n_states, &|_| (0.0, 0.0));
            for (lane, group) in pass.iter().enumerate() {
                for &j in group {
                    for (k, &i) in rows[j].iter().enumerate() {
                        put(j, k, i, tangents[i][lane]);
                    }
                }
            }
        }
        status
    }
}

/// Seeds lane `l` with the columns of `pass[l]`: `z_j` (slot `z + j`) with `seed(j).0` and, for
/// the states, `z'_j` (slot `zp + j`) with `seed(j).1`.
fn set_seeds(seeds: &mut [[f64; LANES]], pass: &[Vec<usize>], z: usize, zp: usize, n_states: usize, seed: &dyn Fn(usize) -> (f64, f64)) {
    for (lane, group) in pass.iter().enumerate() {
        for &j in group {
            let (a, b) = seed(j);
            seeds[z + j][lane] = a;
            if j < n_states {
                seeds[zp + j][lane] = b;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flat::{BinaryOp, Expr, FlatModel, VarId};
    use crate::tape::{compile_outputs, SlotLayout};

    /// `F_i = sum_j (i + j + 1) z_j^2 + (i + 1) z'_i`: every row reads every `z_j`, so each
    /// column is a group of its own and the `LANES + 3` groups take two passes, the second
    /// one partly filled.
    #[test]
    fn passes_of_lanes_match_one_sweep_per_group_and_the_closed_form() {
        let n = LANES + 3;
        let z: Vec<VarId> = (0..n as u32).map(VarId).collect();
        let (z_start, zp_start) = (1, 1 + n);
        let slots = SlotLayout::new().with_vars(z_start as u32, z.iter().copied()).with_ders(zp_start as u32, z.iter().copied());
        let mul = |a: Expr, b: Expr| Expr::binary(BinaryOp::Mul, a, b);
        let residuals: Vec<Expr> = (0..n)
            .map(|i| {
                let der = mul(Expr::Const((i + 1) as f64), Expr::Der(z[i]));
                (0..n).fold(der, |sum, j| Expr::binary(BinaryOp::Add, sum, mul(Expr::Const((i + j + 1) as f64), mul(Expr::Var(z[j]), Expr::Var(z[j])))))
            })
            .collect();
        let tape = compile_outputs(&residuals, &slots, &FlatModel::default()).expect("compiles");
        let mut colored = ColoredJacobian::new(&tape, n, n, z_start, zp_start);
        assert_eq!(colored.sweeps(), n);
        let mut inputs = vec![0.0; tape.n_inputs()];
        for j in 0..n {
            inputs[z_start + j] = 0.3 + 0.1 * j as f64;
            inputs[zp_start + j] = -0.2 * j as f64;
        }
        let cj = 37.5;
        let mut ws = tape.workspace();
        let mut jac = vec![f64::NAN; n * n];
        assert!(colored.matrix(&tape, &inputs, |_| (1.0, cj), &mut jac, &mut ws).is_ok());
        // Reference 1, the closed form: dF_i/dz_j = 2 (i + j + 1) z_j, plus cj (i + 1) on the diagonal.
        // Reference 2, what one tangent sweep per column gives (the colouring without lanes), bit for bit.
        let (mut values, mut tangents) = (vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            let mut seeds = vec![0.0; tape.n_inputs()];
            seeds[z_start + j] = 1.0;
            seeds[zp_start + j] = cj;
            assert!(tape.eval_with_tangent(&inputs, &seeds, &mut values, &mut tangents, &mut ws).is_ok());
            for i in 0..n {
                let exact = 2.0 * (i + j + 1) as f64 * inputs[z_start + j] + if i == j { cj * (i + 1) as f64 } else { 0.0 };
                let got = jac[j * n + i];
                assert!((got - exact).abs() <= 1e-12 * exact.abs(), "({i}, {j}): {got} vs {exact}");
                assert_eq!(got.to_bits(), tangents[i].to_bits(), "({i}, {j})");
            }
        }
    }
}
