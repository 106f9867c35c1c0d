//! Results: sampled trajectory, events and counters.

use crate::problem::EventKind;

/// Work counters of an integration.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Accepted steps.
    pub steps: usize,
    /// Attempts rejected by the local error test.
    pub rejected_steps: usize,
    /// Attempts abandoned because Newton failed (or the matrix was singular).
    pub newton_failures: usize,
    /// Newton iterations, over all attempts.
    pub newton_iterations: usize,
    /// Residual evaluations, including those for finite differences.
    pub residual_evals: usize,
    /// Jacobian (iteration matrix) evaluations, analytic or by differences.
    pub jacobian_evals: usize,
    /// LU factorizations.
    pub lu_factorizations: usize,
    /// Root function evaluations.
    pub root_evals: usize,
    /// Events handled (state and time events, including event iterations).
    pub events: usize,
    /// Consistent initializations that needed the homotopy fallback.
    pub homotopy_solves: usize,
    /// Fixed steps that failed and were taken in substeps.
    pub substepped: usize,
    /// Fixed steps solved by the damped Newton fallback (after substeps failed too).
    pub damped: usize,
}

/// An event handled during the simulation.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct EventRecord {
    /// Event time.
    pub t: f64,
    /// What fired.
    pub kind: EventKind,
}

/// Trajectory `z(t_k)` at every accepted point. At an event that changes
/// `z` or asks for a re-initialization the time appears twice: first with the left limit `z(t⁻)`, then with the state
/// after the handler and re-initialization (the same `z` when only discrete
/// state changed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Solution {
    n: usize,
    t: Vec<f64>,
    z: Vec<f64>,
    /// Events in the order handled.
    pub events: Vec<EventRecord>,
    /// Work counters.
    pub stats: Stats,
}

impl Solution {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            n,
            ..Self::default()
        }
    }

    pub(crate) fn push(&mut self, t: f64, z: &[f64]) {
        self.t.push(t);
        self.z.extend_from_slice(z);
    }

    /// Number of stored points.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when no point was stored.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Output times, non-decreasing.
    pub fn times(&self) -> &[f64] {
        &self.t
    }

    /// `z` at output point `k`. Panics if `k >= len()`.
    pub fn z(&self, k: usize) -> &[f64] {
        &self.z[k * self.n..(k + 1) * self.n]
    }

    /// Time series of component `i` of `z`.
    pub fn component(&self, i: usize) -> impl Iterator<Item = f64> + '_ {
        self.z.iter().skip(i).step_by(self.n.max(1)).copied()
    }

    /// Last point, if any.
    pub fn last(&self) -> Option<(f64, &[f64])> {
        let k = self.len().checked_sub(1)?;
        Some((self.t[k], self.z(k)))
    }
}
