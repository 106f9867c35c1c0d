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

/// Trajectory `z(t_k)` at every accepted point (or at those a
/// [`Recording`] grid needs). At an event that changes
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
    /// Points the run computed, stored or not.
    computed: usize,
    grid: Option<f64>,
    /// With a grid: the latest point, stored or not yet.
    pending: Option<Pending>,
}

#[derive(Clone, Debug, PartialEq)]
struct Pending {
    t: f64,
    z: Vec<f64>,
    stored: bool,
}

/// What a run keeps of its points, and who sees them all (for
/// [`simulate_recorded`](crate::simulate_recorded) and the other backends'
/// `*_recorded` functions). The default keeps every point and has no observer.
pub struct Recording<'o, P: ?Sized> {
    /// Keep only the points a linear interpolation at the times `k dt`
    /// (`k = 0, 1, ...`) reads, and the last: for each such time the last
    /// point at or before it (after the events there) and the next one. A
    /// result table on a grid then costs the memory of the grid, not of
    /// every step.
    pub grid: Option<f64>,
    /// Sees every point, kept or not, as it is computed.
    pub observer: Option<&'o mut dyn Observer<P>>,
}

impl<P: ?Sized> Default for Recording<'_, P> {
    fn default() -> Self {
        Recording { grid: None, observer: None }
    }
}

/// Sees every point of a run as it is computed (see [`Recording`]).
pub trait Observer<P: ?Sized> {
    /// The point `(t, z)`. With `left_limit` it is the value before the
    /// events at `t`, while `problem` already holds the discrete state
    /// after them.
    fn observe(&mut self, problem: &mut P, t: f64, z: &[f64], left_limit: bool);
}

impl Solution {
    pub(crate) fn new(n: usize, grid: Option<f64>) -> Self {
        Self {
            n,
            grid: grid.filter(|dt| *dt > 0.0 && dt.is_finite()),
            ..Self::default()
        }
    }

    fn push(&mut self, t: f64, z: &[f64]) {
        self.t.push(t);
        self.z.extend_from_slice(z);
    }

    /// A computed point: stored at once without a grid; with one, held
    /// until the next point shows whether a grid time lies between them.
    pub(crate) fn offer(&mut self, t: f64, z: &[f64]) {
        self.computed += 1;
        let Some(dt) = self.grid else {
            return self.push(t, z);
        };
        match self.pending.take() {
            None => self.pending = Some(Pending { t, z: z.to_vec(), stored: false }),
            Some(mut last) => {
                let crossed = grid_time_in(dt, last.t, t);
                if crossed && !last.stored {
                    self.push(last.t, &last.z);
                }
                if crossed {
                    self.push(t, z);
                }
                last.t = t;
                last.z.copy_from_slice(z);
                last.stored = crossed;
                self.pending = Some(last);
            }
        }
    }

    /// Stores the last point if the grid held it back.
    pub(crate) fn finish(&mut self) {
        if let Some(last) = self.pending.take() {
            if !last.stored {
                self.push(last.t, &last.z);
            }
        }
    }

    /// Number of points the run computed, including those a grid did not keep.
    pub fn computed(&self) -> usize {
        self.computed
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

/// Whether a time `k dt` (computed as `k as f64 * dt`, as a grid's user
/// does) lies in `[from, to)`.
fn grid_time_in(dt: f64, from: f64, to: f64) -> bool {
    if !(to > from) {
        return false;
    }
    let mut k = (from / dt).ceil().max(0.0);
    while k > 0.0 && (k - 1.0) * dt >= from {
        k -= 1.0;
    }
    while k * dt < from {
        k += 1.0;
    }
    k * dt < to
}
