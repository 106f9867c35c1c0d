//! Consistent initialization: with the states `x` fixed, find `y` and `x'`
//! such that `F(t, [x; y], [x'; ·]) = 0`.

use crate::error::{FailureKind, StepError};
use crate::linalg::{LinearSystem, Matrix};
use crate::options::{wrms, wrms_norm, Options};
use crate::problem::DaeProblem;
use crate::solution::Stats;

/// Newton iterations before giving up.
const MAX_ITERATIONS: usize = 20;
/// Smallest damping factor of the line search.
const MIN_DAMPING: f64 = 1.0 / 1024.0;
/// Weighted norm of the last update at convergence; well below the
/// integrator's Newton tolerance so the first step starts consistent.
const TOLERANCE: f64 = 1e-3;

/// Estimated error (weighted norm) at which the held-matrix iteration stops:
/// a tenth of the integrator's Newton tolerance, so a restart is as consistent
/// as any step the integrator accepts (re-initializations after the sample
/// events of a controller took 3-5 iterations to reach [`TOLERANCE`]).
const ESTIMATED_TOLERANCE: f64 = 0.01;

/// Simplified-Newton iterations with a held matrix before a fresh one is made.
const MAX_HELD_ITERATIONS: usize = 10;
/// Largest contraction of the held-matrix corrections accepted per iteration.
const MAX_HELD_RATE: f64 = 0.5;
/// A held-matrix solve of this many iterations remakes the matrix at its
/// solution, once the matrix has served [`MIN_HELD_AGE`] solves: a matrix made
/// in another operating point converges, but at ~0.1-0.2 a step (8 iterations
/// per sample event in the pneumatic hybrid, where a fresh one takes 2).
const SLOW_HELD_ITERATIONS: usize = 3;
const MIN_HELD_AGE: usize = 10;

/// Newton iterations on the initial equations, and the smallest damping.
const MAX_INITIAL_ITERATIONS: usize = 30;
const MIN_INITIAL_DAMPING: f64 = 1.0 / 64.0;

/// First continuation step of the homotopy fallback, and the smallest.
const FIRST_HOMOTOPY_STEP: f64 = 0.125;
const MIN_HOMOTOPY_STEP: f64 = 1.0 / 4096.0;

/// Workspace of the damped Newton iteration on the unknowns `u = [x'; y]`,
/// and its own factored matrix: kept between calls, it serves the next
/// re-initialization (a sample event every 10 ms changes a few inputs, not
/// the matrix) and leaves the integrator's iteration matrix untouched.
pub(crate) struct Initializer {
    linear: LinearSystem,
    /// Whether `linear` holds a factorization from an earlier solve, and how
    /// many held-matrix solves it served.
    held: bool,
    held_age: usize,
    /// The problem's nominal magnitudes (empty until the first solve).
    nominal: Vec<f64>,
    res: Vec<f64>,
    delta: Vec<f64>,
    u: Vec<f64>,
    w: Vec<f64>,
    increment: Vec<f64>,
    z_trial: Vec<f64>,
    zp_trial: Vec<f64>,
    trial_delta: Vec<f64>,
    /// Homotopy: `G(u₀)`, and the last point on the path.
    g0: Vec<f64>,
    z_path: Vec<f64>,
    zp_path: Vec<f64>,
}

impl Initializer {
    pub(crate) fn new(n: usize) -> Self {
        let v = || vec![0.0; n];
        Self {
            linear: LinearSystem::new(n),
            held: false,
            held_age: 0,
            nominal: Vec::new(),
            res: v(),
            delta: v(),
            u: v(),
            w: v(),
            increment: v(),
            z_trial: v(),
            zp_trial: v(),
            trial_delta: v(),
            g0: v(),
            z_path: v(),
            zp_path: v(),
        }
    }

    /// Consistent `y` and `x'` for the states in `z`: the roots of
    /// `G(u) = F(t, [x; y], [x'; 0])`, `u = [x'; y]`, starting from the
    /// values given. On success `z` and `zp` are consistent; algebraic
    /// entries of `zp` are set to zero.
    ///
    /// Three tries, each from where the last left off only if it succeeded:
    /// 1. simplified Newton with a matrix held from an earlier call
    ///    (corrections must shrink by [`MAX_HELD_RATE`] per iteration);
    /// 2. damped Newton ([`Initializer::damped_newton`]);
    /// 3. the Newton homotopy `G(u) − (1 − λ) G(u₀) = 0` from `λ = 0`, where
    ///    the start `u₀` solves it, to `λ = 1`, each point by damped Newton from
    ///    the last, halving the step in `λ` on failure. It finds roots that
    ///    damped Newton misses from a poor start, such as the algebraic jump
    ///    of a restart after an event that switches a machine's mode.
    ///
    /// The error names the equation with the largest residual at the start.
    pub(crate) fn solve<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &mut [f64],
        zp: &mut [f64],
        options: &Options,
        stats: &mut Stats,
    ) -> Result<(), StepError> {
        let ns = problem.dims().n_states;
        let fail = |kind, component| StepError {
            kind,
            t,
            h: 0.0,
            component: Some(component),
        };
        zp[ns..].fill(0.0);
        if self.nominal.is_empty() {
            self.nominal = crate::problem::nominal_of(problem);
        }
        if self.held {
            if let Some(iterations) = self.solve_with_held_matrix(problem, t, z, zp, options, stats) {
                self.held_age += 1;
                if iterations >= SLOW_HELD_ITERATIONS && self.held_age >= MIN_HELD_AGE {
                    // A singular matrix here only means the next solve starts by damped Newton.
                    let remade = residual_norm(problem, t, z, zp, &mut self.res, stats).is_ok()
                        && self.make_matrix(problem, t, z, zp, options, stats).is_ok();
                    self.held = remade;
                }
                return Ok(());
            }
        }
        self.held = false;
        self.z_path.copy_from_slice(z);
        self.zp_path.copy_from_slice(zp);
        match self.damped_newton(problem, t, z, zp, 0.0, options, stats) {
            Ok(()) => return Ok(()),
            // A singular matrix or a residual that cannot be evaluated is not a poor start.
            Err((kind @ (FailureKind::SingularJacobian | FailureKind::NonFiniteResidual), i)) => {
                return Err(fail(kind, i));
            }
            Err(_) => {}
        }
        z.copy_from_slice(&self.z_path);
        zp.copy_from_slice(&self.zp_path);
        residual_norm(problem, t, z, zp, &mut self.g0, stats)
            .map_err(|i| fail(FailureKind::NonFiniteResidual, i))?;
        let worst_at_start = argmax_abs(&self.g0);
        stats.homotopy_solves += 1;
        let (mut lambda, mut step) = (0.0, FIRST_HOMOTOPY_STEP);
        while lambda < 1.0 {
            let next = (lambda + step).min(1.0);
            if self
                .damped_newton(problem, t, z, zp, 1.0 - next, options, stats)
                .is_ok()
            {
                lambda = next;
                self.z_path.copy_from_slice(z);
                self.zp_path.copy_from_slice(zp);
                step *= 2.0;
            } else {
                z.copy_from_slice(&self.z_path);
                zp.copy_from_slice(&self.zp_path);
                step *= 0.5;
                if step < MIN_HOMOTOPY_STEP {
                    return Err(fail(FailureKind::InitializationFailure, worst_at_start));
                }
            }
        }
        Ok(())
    }

    /// Damped Newton on `H(u) = G(u) − shift · G(u₀)` (`G(u₀)` in `g0`):
    /// `u ← u + λ δ` with `M δ = −H(u)`, `M = [∂F/∂x' | ∂F/∂y]`, and `λ`
    /// halved until `‖H‖₂` decreases (Armijo, factor `1 − 10⁻⁴ λ`) or the
    /// natural monotonicity test holds. Converged when a full update has
    /// `‖δ‖ ≤ 10⁻³` in the weighted norm of [`Options`] (taken on the
    /// current `u`). On failure `z`, `zp` hold the last iterate.
    #[allow(clippy::too_many_arguments)]
    fn damped_newton<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &mut [f64],
        zp: &mut [f64],
        shift: f64,
        options: &Options,
        stats: &mut Stats,
    ) -> Result<(), (FailureKind, usize)> {
        let ns = problem.dims().n_states;
        // `res` keeps G itself (the finite differences of the matrix need it); the norm and
        // the corrections are those of H.
        let evaluate = |problem: &mut P, z: &[f64], zp: &[f64], res: &mut [f64], g0: &[f64], stats: &mut Stats| {
            residual_norm(problem, t, z, zp, res, stats).map_err(|i| (FailureKind::NonFiniteResidual, i))?;
            Ok(res.iter().zip(g0).map(|(r, g)| (r - shift * g).powi(2)).sum::<f64>().sqrt())
        };
        let correction = |res: &[f64], g0: &[f64], delta: &mut [f64]| {
            for ((d, r), g) in delta.iter_mut().zip(res).zip(g0) {
                *d = shift * g - r;
            }
        };
        let mut norm = evaluate(problem, z, zp, &mut self.res, &self.g0, stats)?;
        for _ in 0..MAX_ITERATIONS {
            if norm == 0.0 {
                return Ok(());
            }
            // The matrix of H is that of G: the shift is constant.
            self.make_matrix(problem, t, z, zp, options, stats)?;
            correction(&self.res, &self.g0, &mut self.delta);
            self.linear.solve(&mut self.delta);
            // Near the solution the line search cannot see a decrease below
            // rounding; a small enough update is taken in full.
            let natural = wrms(&self.delta, &self.w).0;
            if natural <= TOLERANCE {
                scatter(ns, &self.delta, 1.0, z, zp);
                return Ok(());
            }

            let mut lambda = 1.0;
            let accepted = loop {
                self.z_trial.copy_from_slice(z);
                self.zp_trial.copy_from_slice(zp);
                scatter(
                    ns,
                    &self.delta,
                    lambda,
                    &mut self.z_trial,
                    &mut self.zp_trial,
                );
                if let Ok(trial) = evaluate(problem, &self.z_trial, &self.zp_trial, &mut self.res, &self.g0, stats) {
                    if trial <= (1.0 - 1e-4 * lambda) * norm {
                        break Some(trial);
                    }
                    // Deuflhard's natural monotonicity test: the simplified Newton correction
                    // at the trial point, in the weighted norm, must shrink. Unlike ‖F‖₂ it does
                    // not depend on the scaling of the equations (pressures in Pa beside flows
                    // in m3/s), which made the test above reject good steps.
                    correction(&self.res, &self.g0, &mut self.trial_delta);
                    self.linear.solve(&mut self.trial_delta);
                    if wrms(&self.trial_delta, &self.w).0 <= (1.0 - 0.25 * lambda) * natural {
                        break Some(trial);
                    }
                }
                lambda *= 0.5;
                if lambda < MIN_DAMPING {
                    break None;
                }
            };
            let Some(trial) = accepted else {
                return Err((FailureKind::InitializationFailure, argmax_abs(&self.res)));
            };
            z.copy_from_slice(&self.z_trial);
            zp.copy_from_slice(&self.zp_trial);
            norm = trial;
        }
        Err((FailureKind::InitializationFailure, argmax_abs(&self.res)))
    }

    /// [`solve`](Self::solve), and the problem's initial equations
    /// ([`DaeProblem::n_initial_equations`]) on top: Newton on the free states
    /// they determine, each residual taken after `solve` made `y` and `x'`
    /// consistent with the states, the Jacobian by finite differences. Which
    /// `k` of the free states the `k` equations determine is chosen once, by
    /// column pivoting on the Jacobian scaled by the states' tolerances (the
    /// states the equations are most sensitive to); the others keep their start
    /// values. Steps are damped until the scaled residual decreases.
    pub(crate) fn solve_with_initial_equations<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &mut [f64],
        zp: &mut [f64],
        options: &Options,
        stats: &mut Stats,
    ) -> Result<(), StepError> {
        self.solve(problem, t, z, zp, options, stats)?;
        let k = problem.n_initial_equations();
        if k == 0 {
            return Ok(());
        }
        let free = problem.free_states().to_vec();
        let fail = |kind, component| StepError { kind, t, h: 0.0, component: Some(component) };
        if free.len() < k {
            return Err(StepError { kind: FailureKind::InvalidInput("more initial equations than free states"), t, h: 0.0, component: None });
        }
        let mut r = vec![0.0; k];
        let mut r_trial = vec![0.0; k];
        let initial_residual = |problem: &mut P, z: &[f64], zp: &[f64], r: &mut [f64]| {
            problem.initial_residual(t, z, zp, r);
            r.iter().all(|x| x.is_finite())
        };
        if !initial_residual(problem, z, zp, &mut r) {
            return Err(fail(FailureKind::NonFiniteResidual, free[0]));
        }
        // Rows scaled by their size at the start so that equations in different units weigh alike.
        let row_scale: Vec<f64> = r.iter().map(|x| 1.0 / x.abs().max(1.0)).collect();
        let scaled_norm = |r: &[f64]| r.iter().zip(&row_scale).map(|(x, s)| (x * s).powi(2)).sum::<f64>().sqrt();
        let (mut z_base, mut zp_base) = (z.to_vec(), zp.to_vec());
        let mut jacobian = vec![0.0; k * free.len()];
        let mut chosen: Vec<usize> = Vec::new();
        let mut lu = crate::linalg::DenseLu::new(k);
        let mut step = vec![0.0; k];
        let mut weights = vec![0.0; z.len()];
        for _ in 0..MAX_INITIAL_ITERATIONS {
            options.weights(z, &self.nominal, &mut weights);
            // Finite-difference columns, each after re-solving y and x'.
            for (c, &j) in free.iter().enumerate() {
                if !chosen.is_empty() && !chosen.contains(&c) {
                    continue;
                }
                let dx = (f64::EPSILON.sqrt() * z[j].abs()).max(1e-3 / weights[j]);
                z_base.copy_from_slice(z);
                zp_base.copy_from_slice(zp);
                z_base[j] += dx;
                self.solve(problem, t, &mut z_base, &mut zp_base, options, stats)?;
                if !initial_residual(problem, &z_base, &zp_base, &mut r_trial) {
                    return Err(fail(FailureKind::NonFiniteResidual, j));
                }
                for i in 0..k {
                    jacobian[c * k + i] = (r_trial[i] - r[i]) / dx;
                }
            }
            if chosen.is_empty() {
                chosen = select_columns(&jacobian, k, free.len(), &row_scale, &free, &weights)
                    .ok_or_else(|| fail(FailureKind::SingularJacobian, free[0]))?;
            }
            let mut a = lu.matrix_mut();
            for (col, &c) in chosen.iter().enumerate() {
                for i in 0..k {
                    a[(i, col)] = jacobian[c * k + i];
                }
            }
            lu.factor().map_err(|(kind, col)| fail(kind, free[chosen[col]]))?;
            for (d, x) in step.iter_mut().zip(&r) {
                *d = -x;
            }
            lu.solve(&mut step);
            let size = step
                .iter()
                .zip(&chosen)
                .map(|(d, &c)| (d * weights[free[c]]).powi(2))
                .sum::<f64>()
                .sqrt();
            let norm = scaled_norm(&r);
            let mut lambda = 1.0;
            loop {
                z_base.copy_from_slice(z);
                zp_base.copy_from_slice(zp);
                for (d, &c) in step.iter().zip(&chosen) {
                    z_base[free[c]] += lambda * d;
                }
                let solved = self.solve(problem, t, &mut z_base, &mut zp_base, options, stats).is_ok()
                    && initial_residual(problem, &z_base, &zp_base, &mut r_trial);
                if solved && (scaled_norm(&r_trial) <= (1.0 - 1e-4 * lambda) * norm || size * lambda <= TOLERANCE) {
                    break;
                }
                lambda *= 0.5;
                if lambda < MIN_INITIAL_DAMPING {
                    let worst = (0..k).max_by(|&a, &b| (step[a] * weights[free[chosen[a]]]).abs().total_cmp(&(step[b] * weights[free[chosen[b]]]).abs()));
                    return Err(fail(FailureKind::InitializationFailure, free[chosen[worst.unwrap_or(0)]]));
                }
            }
            z.copy_from_slice(&z_base);
            zp.copy_from_slice(&zp_base);
            r.copy_from_slice(&r_trial);
            if size <= TOLERANCE {
                return Ok(());
            }
        }
        Err(fail(FailureKind::InitializationFailure, free[chosen.first().copied().unwrap_or(0)]))
    }

    /// Simplified Newton with the held matrix. True with `z`, `zp`
    /// consistent; false with them as they came.
    /// Evaluates and factors `M = [∂F/∂x' | ∂F/∂y]` at `(z, z')`, where `res`
    /// holds the residual (for difference quotients), and holds it.
    fn make_matrix<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &[f64],
        zp: &[f64],
        options: &Options,
        stats: &mut Stats,
    ) -> Result<(), (FailureKind, usize)> {
        let ns = problem.dims().n_states;
        gather(ns, z, zp, &mut self.u);
        options.weights(&self.u, &self.nominal, &mut self.w);
        for ((inc, u), w) in self.increment.iter_mut().zip(&self.u).zip(&self.w) {
            *inc = (f64::EPSILON.sqrt() * u.abs()).max(1.0 / w);
        }
        self.held = false;
        self.linear.setup(
            problem,
            Matrix::Initialization { n_states: ns },
            t,
            z,
            zp,
            &self.res,
            &self.increment,
            stats,
        )?;
        self.held = true;
        self.held_age = 0;
        Ok(())
    }

    fn solve_with_held_matrix<P: DaeProblem + ?Sized>(
        &mut self,
        problem: &mut P,
        t: f64,
        z: &mut [f64],
        zp: &mut [f64],
        options: &Options,
        stats: &mut Stats,
    ) -> Option<usize> {
        let ns = problem.dims().n_states;
        self.z_trial.copy_from_slice(z);
        self.zp_trial.copy_from_slice(zp);
        let mut previous = f64::INFINITY;
        for iteration in 1..=MAX_HELD_ITERATIONS {
            if residual_norm(problem, t, &self.z_trial, &self.zp_trial, &mut self.res, stats).is_err() {
                return None;
            }
            for (d, r) in self.delta.iter_mut().zip(&self.res) {
                *d = -r;
            }
            self.linear.solve(&mut self.delta);
            gather(ns, &self.z_trial, &self.zp_trial, &mut self.u);
            options.weights(&self.u, &self.nominal, &mut self.w);
            let natural = wrms_norm(&self.delta, &self.w);
            if !natural.is_finite() || natural > MAX_HELD_RATE * previous {
                return None;
            }
            scatter(ns, &self.delta, 1.0, &mut self.z_trial, &mut self.zp_trial);
            // The error left after this correction is about `ρ/(1 − ρ)` of it, with the
            // contraction `ρ` measured on this solve.
            let rate = natural / previous;
            if natural <= TOLERANCE || (iteration > 1 && natural * rate / (1.0 - rate) <= ESTIMATED_TOLERANCE) {
                z.copy_from_slice(&self.z_trial);
                zp.copy_from_slice(&self.zp_trial);
                return Some(iteration);
            }
            previous = natural;
        }
        None
    }
}

/// `k` of the `m` columns of the `k x m` matrix `jacobian` (column-major)
/// by Gram-Schmidt with column pivoting on the scaled matrix (rows by
/// `row_scale`, column `c` by the tolerance `1 / weights[free[c]]` of its
/// state): the most independent, most sensitive columns first. `None` when
/// the equations do not determine `k` of the states.
fn select_columns(jacobian: &[f64], k: usize, m: usize, row_scale: &[f64], free: &[usize], weights: &[f64]) -> Option<Vec<usize>> {
    let mut columns: Vec<Vec<f64>> = (0..m)
        .map(|c| (0..k).map(|i| jacobian[c * k + i] * row_scale[i] / weights[free[c]]).collect())
        .collect();
    let largest = columns.iter().flatten().fold(0.0f64, |a, x| a.max(x.abs()));
    let mut chosen = Vec::with_capacity(k);
    for _ in 0..k {
        let norm = |v: &Vec<f64>| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let best = (0..m).filter(|c| !chosen.contains(c)).max_by(|&a, &b| norm(&columns[a]).total_cmp(&norm(&columns[b])))?;
        let size = norm(&columns[best]);
        if !(size > 1e-10 * largest * (k as f64).sqrt()) {
            return None;
        }
        let q: Vec<f64> = columns[best].iter().map(|x| x / size).collect();
        for c in 0..m {
            let dot: f64 = columns[c].iter().zip(&q).map(|(a, b)| a * b).sum();
            for (x, qi) in columns[c].iter_mut().zip(&q) {
                *x -= dot * qi;
            }
        }
        chosen.push(best);
    }
    Some(chosen)
}

/// `‖F(t, z, z')‖₂`, leaving `F` in `res`; `Err(i)` for the first
/// non-finite equation `i`.
pub(crate) fn residual_norm<P: DaeProblem + ?Sized>(
    problem: &mut P,
    t: f64,
    z: &[f64],
    zp: &[f64],
    res: &mut [f64],
    stats: &mut Stats,
) -> Result<f64, usize> {
    stats.residual_evals += 1;
    problem.residual(t, z, zp, res);
    if let Some(i) = res.iter().position(|r| !r.is_finite()) {
        return Err(i);
    }
    Ok(res.iter().map(|r| r * r).sum::<f64>().sqrt())
}

/// `u = [x'; y]` from `z = [x; y]` and `zp = [x'; ·]`.
fn gather(ns: usize, z: &[f64], zp: &[f64], u: &mut [f64]) {
    u[..ns].copy_from_slice(&zp[..ns]);
    u[ns..].copy_from_slice(&z[ns..]);
}

/// `[x'; y] += λ δ` inside `zp` and `z`.
fn scatter(ns: usize, delta: &[f64], lambda: f64, z: &mut [f64], zp: &mut [f64]) {
    for (i, d) in delta.iter().enumerate() {
        let target = if i < ns { &mut zp[i] } else { &mut z[i] };
        *target += lambda * d;
    }
}

fn argmax_abs(v: &[f64]) -> usize {
    (0..v.len())
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap_or(0)
}
