//! A chain of tanks with a sparse iteration matrix and its pattern, shared
//! by the sparse-solver tests (`tests/ida_sparse.rs`) and the linear-solver
//! benchmark (`benches/ida_linear_solver.rs`), which include this file by path.
#![allow(dead_code)] // each includer uses a subset

use faer::MatMut;
use hyb_solver::{DaeProblem, Dims, HybridProblem};

/// How a test problem gives its iteration matrix.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Jacobian {
    /// As pattern entries (`jacobian_entries`), the way compiled models do.
    Entries,
    /// As a dense matrix only (`jacobian`).
    Dense,
    /// Not at all (IDA's difference quotients; dense only).
    None,
}

/// `n` tanks in a row, each draining into the next and the last out of the
/// chain: `h_i' = q_{i−1} − q_i`, `0 = q_i − k_i h_i` (`q_{−1} = 0`), all
/// water in the first tank at the start. `z = [h; q]` (2n unknowns, at most
/// 3 nonzeros per column).
///
/// For equal `k` the levels are Poisson probabilities,
/// `h_i(t) = (k t)^i / i! e^{−k t}` (the chain's closed form).
///
/// With `singular: Some((t_s, s))` the flow `q_s` drops out of the system
/// from `t_s` on: its equation becomes `0 = 0` and the tanks around it see
/// `k_s h_s` directly, so the solution continues unchanged but column
/// `n + s` of the iteration matrix is zero.
pub struct TankChain {
    pub k: Vec<f64>,
    pub jacobian: Jacobian,
    pub singular: Option<(f64, usize)>,
}

impl TankChain {
    pub fn new(k: Vec<f64>, jacobian: Jacobian) -> Self {
        Self { k, jacobian, singular: None }
    }

    pub fn n(&self) -> usize {
        self.k.len()
    }

    /// Whether `q_s` has dropped out at `t`.
    fn decoupled(&self, t: f64, s: usize) -> bool {
        self.singular.is_some_and(|(t_s, i)| i == s && t >= t_s)
    }

    /// The iteration matrix's entries column by column, handed to `put` as
    /// (row, column, value): the pattern, the entries and the dense matrix
    /// all come from here. A singular variant lists the entries of its
    /// decoupled form as well (zero before `t_s`), the diagonal twice.
    fn each_entry(&self, t: f64, cj: f64, mut put: impl FnMut(usize, usize, f64)) {
        let n = self.n();
        for j in 0..n {
            let (coupled, decoupled) = if self.decoupled(t, j) { (0.0, 1.0) } else { (1.0, 0.0) };
            put(j, j, cj);
            put(n + j, j, -self.k[j] * coupled);
            if self.singular.is_some_and(|(_, s)| s == j) {
                // The neighbours see k_s h_s in place of q_s.
                put(j, j, self.k[j] * decoupled);
                if j + 1 < n {
                    put(j + 1, j, -self.k[j] * decoupled);
                }
            }
        }
        for j in 0..n {
            let on = if self.decoupled(t, j) { 0.0 } else { 1.0 };
            put(n + j, n + j, on);
            put(j, n + j, on);
            if j + 1 < n {
                put(j + 1, n + j, -on);
            }
        }
    }
}

impl DaeProblem for TankChain {
    fn dims(&self) -> Dims {
        Dims { n_states: self.n(), n_algebraic: self.n(), n_roots: 0 }
    }

    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = 1.0;
    }

    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        let n = self.n();
        let (h, q) = z.split_at(n);
        // The flow out of tank i as the other equations see it.
        let out = |i: usize| if self.decoupled(t, i) { self.k[i] * h[i] } else { q[i] };
        for i in 0..n {
            let inflow = if i == 0 { 0.0 } else { out(i - 1) };
            res[i] = zp[i] - (inflow - out(i));
            res[n + i] = if self.decoupled(t, i) { 0.0 } else { q[i] - self.k[i] * h[i] };
        }
    }

    fn jacobian(&mut self, t: f64, _z: &[f64], _zp: &[f64], cj: f64, mut jac: MatMut<'_, f64>) -> bool {
        if self.jacobian == Jacobian::None {
            return false;
        }
        self.each_entry(t, cj, |i, j, v| jac[(i, j)] += v);
        true
    }

    fn jacobian_pattern(&self) -> Option<Vec<Vec<usize>>> {
        let mut rows = vec![Vec::new(); 2 * self.n()];
        self.each_entry(0.0, 1.0, |i, j, _| rows[j].push(i));
        Some(rows)
    }

    fn jacobian_entries(&mut self, t: f64, _z: &[f64], _zp: &[f64], cj: f64, init: bool, entries: &mut [f64]) -> bool {
        if init || self.jacobian != Jacobian::Entries {
            return false;
        }
        let mut k = 0;
        self.each_entry(t, cj, |_, _, v| {
            entries[k] = v;
            k += 1;
        });
        true
    }
}
impl HybridProblem for TankChain {}
