//! IDA with the sparse linear solver (`LinearSolver::Sparse`, faer's sparse
//! LU in a custom SUNDIALS solver) against IDA with the dense one, on
//! problems that state their Jacobian pattern: a chain of tanks (closed form
//! for equal outflow constants, stiff with constants over four decades), the
//! pendulum in its index-1 form, and a system that turns singular. Each test
//! states where its expected values come from and the tolerance; "measured"
//! values were observed when it was written.
#![cfg(feature = "ida")]

#[path = "common/tank_chain.rs"]
mod tank_chain;

use faer::MatMut;
use hyb_solver::ida::{simulate_ida, Ida};
use hyb_solver::{DaeProblem, Dims, FailureKind, HybridProblem, LinearSolver, Options, Solution, SolveError};
use tank_chain::{Jacobian, TankChain};

/// The plane pendulum of length `l` in Cartesian coordinates, index-reduced
/// to index 1 (the constraint `x² + y² = l²` differentiated twice):
/// `z = [x, y, vx, vy, λ]`,
///
/// ```text
///     x' = vx,  y' = vy,  m vx' = −λ x,  m vy' = −λ y − m g,
///     0 = λ (x² + y²) − m (vx² + vy² − g y)
/// ```
///
/// released at rest from the angle `theta0`. Its Jacobian comes dense.
struct Pendulum {
    m: f64,
    l: f64,
    g: f64,
    theta0: f64,
}

impl Pendulum {
    fn energy(&self, z: &[f64]) -> f64 {
        0.5 * self.m * (z[2] * z[2] + z[3] * z[3]) + self.m * self.g * z[1]
    }
}

impl DaeProblem for Pendulum {
    fn dims(&self) -> Dims {
        Dims { n_states: 4, n_algebraic: 1, n_roots: 0 }
    }

    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.l * self.theta0.sin();
        z[1] = -self.l * self.theta0.cos();
    }

    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        let (m, g) = (self.m, self.g);
        let [x, y, vx, vy, lambda] = [z[0], z[1], z[2], z[3], z[4]];
        res[0] = zp[0] - vx;
        res[1] = zp[1] - vy;
        res[2] = m * zp[2] + lambda * x;
        res[3] = m * zp[3] + lambda * y + m * g;
        res[4] = lambda * (x * x + y * y) - m * (vx * vx + vy * vy - g * y);
    }

    fn jacobian(&mut self, _t: f64, z: &[f64], _zp: &[f64], cj: f64, mut jac: MatMut<'_, f64>) -> bool {
        let (m, g) = (self.m, self.g);
        let [x, y, vx, vy, lambda] = [z[0], z[1], z[2], z[3], z[4]];
        jac[(0, 0)] = cj;
        jac[(2, 0)] = lambda;
        jac[(4, 0)] = 2.0 * lambda * x;
        jac[(1, 1)] = cj;
        jac[(3, 1)] = lambda;
        jac[(4, 1)] = 2.0 * lambda * y + m * g;
        jac[(0, 2)] = -1.0;
        jac[(2, 2)] = m * cj;
        jac[(4, 2)] = -2.0 * m * vx;
        jac[(1, 3)] = -1.0;
        jac[(3, 3)] = m * cj;
        jac[(4, 3)] = -2.0 * m * vy;
        jac[(2, 4)] = x;
        jac[(3, 4)] = y;
        jac[(4, 4)] = x * x + y * y;
        true
    }

    fn jacobian_pattern(&self) -> Option<Vec<Vec<usize>>> {
        Some(vec![vec![0, 2, 4], vec![1, 3, 4], vec![0, 2, 4], vec![1, 3, 4], vec![2, 3, 4]])
    }
}
impl HybridProblem for Pendulum {}

fn options(t_stop: f64, tol: f64, linear_solver: LinearSolver) -> Options {
    Options { t_stop, rtol: tol, atol: tol, linear_solver, ..Options::default() }
}

/// The largest difference between two solutions' final states.
fn final_difference(a: &Solution, b: &Solution) -> f64 {
    let ((ta, za), (tb, zb)) = (a.last().unwrap(), b.last().unwrap());
    assert_eq!(ta, tb);
    za.iter().zip(zb).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn failure<P: HybridProblem>(problem: &mut P, options: &Options) -> SolveError {
    match simulate_ida(problem, options) {
        Ok(_) => panic!("expected a failure"),
        Err(e) => e,
    }
}

/// Which solver `Automatic` takes: sparse for 120 unknowns with a pattern
/// and entries (or a dense Jacobian), dense below 40 unknowns or without an
/// analytic Jacobian (IDA's difference quotients need the dense matrix).
#[test]
fn automatic_takes_sparse_for_large_sparse_problems() {
    let automatic = options(1.0, 1e-6, LinearSolver::Automatic);
    let chosen = |k: usize, jacobian| {
        let mut p = TankChain::new(vec![1.0; k], jacobian);
        let stepper = Ida::new(&mut p, &automatic).unwrap();
        stepper.linear_solver()
    };
    assert_eq!(chosen(60, Jacobian::Entries), LinearSolver::Sparse);
    assert_eq!(chosen(60, Jacobian::Dense), LinearSolver::Sparse);
    assert_eq!(chosen(60, Jacobian::None), LinearSolver::Dense);
    assert_eq!(chosen(10, Jacobian::Entries), LinearSolver::Dense, "20 unknowns");
    let mut p = Pendulum { m: 1.0, l: 1.0, g: 9.81, theta0: 0.5 };
    assert_eq!(Ida::new(&mut p, &automatic).unwrap().linear_solver(), LinearSolver::Dense);
    let mut p = Pendulum { m: 1.0, l: 1.0, g: 9.81, theta0: 0.5 };
    let sparse = options(1.0, 1e-6, LinearSolver::Sparse);
    assert_eq!(Ida::new(&mut p, &sparse).unwrap().linear_solver(), LinearSolver::Sparse, "explicit: any size");
}

/// 60 tanks (120 unknowns) with `k = 1` over 10 s at tolerances 1e-8: both
/// solvers follow the Poisson closed form within 1e-6 (measured: dense
/// 9.8e-8, sparse 1.1e-8) and so agree with each other within 1e-6
/// (measured 9.3e-8: rounding in the two LUs leads IDA to different step
/// sequences, 210 and 269 steps).
#[test]
fn tank_chain_matches_the_closed_form_with_both_solvers() {
    let (n, k, t_stop) = (60, 1.0, 10.0);
    let solve = |linear_solver| simulate_ida(&mut TankChain::new(vec![k; n], Jacobian::Entries), &options(t_stop, 1e-8, linear_solver)).unwrap();
    let (dense, sparse) = (solve(LinearSolver::Dense), solve(LinearSolver::Sparse));
    let closed_form_error = |sol: &Solution| {
        let (t, z) = sol.last().unwrap();
        assert_eq!(t, t_stop);
        let mut poisson = (-k * t).exp();
        let mut worst = 0.0f64;
        for (i, h) in z[..n].iter().enumerate() {
            if i > 0 {
                poisson *= k * t / i as f64;
            }
            worst = worst.max((h - poisson).abs());
        }
        worst
    };
    let (e_dense, e_sparse, between) = (closed_form_error(&dense), closed_form_error(&sparse), final_difference(&dense, &sparse));
    eprintln!(
        "tank chain: closed-form error dense {e_dense:e}, sparse {e_sparse:e}, between {between:e}; steps {} / {}, setups {} / {}",
        dense.stats.steps, sparse.stats.steps, dense.stats.lu_factorizations, sparse.stats.lu_factorizations
    );
    assert!(e_dense < 1e-6 && e_sparse < 1e-6, "{e_dense:e} {e_sparse:e}");
    assert!(between < 1e-6, "{between:e}");
    assert!(sparse.stats.lu_factorizations > 0 && sparse.stats.jacobian_evals > 0, "{:?}", sparse.stats);
}

/// A stiff chain: 50 tanks with `k_i = 10^(i mod 5)` (1 to 10⁴ per second)
/// over 5 s. No closed form (repeated constants); the sparse solver agrees
/// with the dense one within 1e-7 (tolerances 1e-8; measured 3e-16), and
/// the two Jacobian sources of the sparse solver (pattern entries, dense
/// matrix gathered) give the same values and so the same run bit for bit.
#[test]
fn stiff_tank_chain_sparse_agrees_with_dense() {
    let k: Vec<f64> = (0..50).map(|i| 10f64.powi(i % 5)).collect();
    let solve = |linear_solver, jacobian| simulate_ida(&mut TankChain::new(k.clone(), jacobian), &options(5.0, 1e-8, linear_solver)).unwrap();
    let dense = solve(LinearSolver::Dense, Jacobian::Entries);
    let sparse = solve(LinearSolver::Sparse, Jacobian::Entries);
    let gathered = solve(LinearSolver::Sparse, Jacobian::Dense);
    let between = final_difference(&dense, &sparse);
    eprintln!("stiff chain: dense vs sparse {between:e}; steps {} / {}", dense.stats.steps, sparse.stats.steps);
    assert!(between < 1e-7, "{between:e}");
    assert!(dense.stats.steps > 50, "a stiff problem still takes steps: {:?}", dense.stats);
    assert_eq!(sparse.times(), gathered.times());
    for i in 0..sparse.len() {
        assert!(sparse.z(i).iter().zip(gathered.z(i)).all(|(a, b)| a.to_bits() == b.to_bits()), "point {i}");
    }
}

/// The index-1 pendulum (5 unknowns, sparse taken explicitly) over 5 s:
/// dense and sparse agree within 1e-6 (tolerances 1e-9; measured 1e-13),
/// and along both runs the position constraint and the energy, which the
/// index-1 form only keeps through accuracy, drift by less than 1e-5
/// (measured 1.4e-8 and 3e-8).
#[test]
fn pendulum_sparse_agrees_with_dense() {
    let pendulum = || Pendulum { m: 0.5, l: 1.2, g: 9.81, theta0: 0.8 };
    let solve = |linear_solver| simulate_ida(&mut pendulum(), &options(5.0, 1e-9, linear_solver)).unwrap();
    let (dense, sparse) = (solve(LinearSolver::Dense), solve(LinearSolver::Sparse));
    let p = pendulum();
    let e0 = p.energy(dense.z(0));
    for (name, sol) in [("dense", &dense), ("sparse", &sparse)] {
        let (mut constraint, mut energy) = (0.0f64, 0.0f64);
        for i in 0..sol.len() {
            let z = sol.z(i);
            constraint = constraint.max((z[0] * z[0] + z[1] * z[1] - p.l * p.l).abs());
            energy = energy.max((p.energy(z) - e0).abs());
        }
        eprintln!("pendulum {name}: constraint drift {constraint:e}, energy drift {energy:e}, {} steps", sol.stats.steps);
        assert!(constraint < 1e-5 && energy < 1e-5, "{name}: {constraint:e} {energy:e}");
    }
    // λ at the release: m g cos θ0 / l² (the tension at rest is m g cos θ0 = λ l).
    let lambda0 = p.m * p.g * p.theta0.cos() / p.l;
    assert!((sparse.z(0)[4] - lambda0).abs() < 1e-8, "λ(0) = {} vs {lambda0}", sparse.z(0)[4]);
    let between = final_difference(&dense, &sparse);
    assert!(between < 1e-6, "{between:e}");
}

/// 30 tanks whose flow `q_7` drops out at t = 0.5: both solvers fail with a
/// singular matrix named at the same unknown, `q_7` (component 37). The
/// system stays consistent, so IDA steps on past 0.5 with the matrix it
/// has and fails at its next setup (measured: both at t = 0.6604, h =
/// 1.1e-7, after cutting the step).
#[test]
fn singular_matrix_names_the_same_unknown() {
    let run = |linear_solver| {
        let mut p = TankChain::new(vec![2.0; 30], Jacobian::Entries);
        p.singular = Some((0.5, 7));
        failure(&mut p, &options(1.0, 1e-8, linear_solver))
    };
    let (dense, sparse) = (run(LinearSolver::Dense), run(LinearSolver::Sparse));
    eprintln!("singular: dense {dense}; sparse {sparse}");
    for err in [&dense, &sparse] {
        assert_eq!(err.error.kind, FailureKind::SingularJacobian, "{err}");
        assert_eq!(err.error.component, Some(37), "{err}");
        assert!(err.error.t >= 0.5 && err.error.t < 1.0, "{err}");
        // The partial solution is the valid one: h_0 = e^{−2t}.
        let (t, z) = err.partial.last().unwrap();
        assert!((z[0] - (-2.0 * t).exp()).abs() < 1e-6, "{t} {}", z[0]);
    }
}

/// An explicit sparse choice the problem cannot serve is invalid input at
/// the start, not a silent fallback.
#[test]
fn sparse_without_pattern_or_jacobian_is_invalid_input() {
    /// `x' = −x` with no pattern.
    struct Decay;
    impl DaeProblem for Decay {
        fn dims(&self) -> Dims {
            Dims { n_states: 1, n_algebraic: 0, n_roots: 0 }
        }
        fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
            z[0] = 1.0;
        }
        fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
            res[0] = zp[0] + z[0];
        }
    }
    impl HybridProblem for Decay {}
    let sparse = options(1.0, 1e-6, LinearSolver::Sparse);
    for err in [failure(&mut Decay, &sparse), failure(&mut TankChain::new(vec![1.0; 5], Jacobian::None), &sparse)] {
        eprintln!("{err}");
        assert!(matches!(err.error.kind, FailureKind::InvalidInput(_)), "{err}");
        assert_eq!(err.error.t, 0.0);
    }
    // Automatic runs such a problem with the dense solver and difference quotients.
    let sol = simulate_ida(&mut TankChain::new(vec![1.0; 30], Jacobian::None), &options(1.0, 1e-8, LinearSolver::Automatic)).unwrap();
    let (_, z) = sol.last().unwrap();
    assert!((z[0] - (-1.0f64).exp()).abs() < 1e-6, "{}", z[0]);
}

/// The tank chain whose pattern entries go bad from `after` on: NaN in the
/// first entry of column `column`, or a panic.
struct FaultyEntries {
    chain: TankChain,
    after: f64,
    nan_column: Option<usize>,
}

impl DaeProblem for FaultyEntries {
    fn dims(&self) -> Dims {
        self.chain.dims()
    }
    fn initial_values(&mut self, t: f64, z: &mut [f64], zp: &mut [f64]) {
        self.chain.initial_values(t, z, zp)
    }
    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        self.chain.residual(t, z, zp, res)
    }
    fn jacobian_pattern(&self) -> Option<Vec<Vec<usize>>> {
        self.chain.jacobian_pattern()
    }
    fn jacobian_entries(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, init: bool, entries: &mut [f64]) -> bool {
        let given = self.chain.jacobian_entries(t, z, zp, cj, init, entries);
        if t >= self.after {
            // Columns h_j come first, two entries each.
            match self.nan_column {
                Some(j) => entries[2 * j] = f64::NAN,
                None => panic!("entries fail at t = {t}"),
            }
        }
        given
    }
}
impl HybridProblem for FaultyEntries {}

/// A NaN in the sparse matrix fails as a non-finite value named by its
/// column (h_3, component 3), as with the dense solver. IDA meets it at its
/// first setup after 0.01, while its steps still grow (with consistent
/// start slopes IDA made no setup between 0.3 and 1).
#[test]
fn non_finite_sparse_entry_names_its_column() {
    let mut p = FaultyEntries { chain: TankChain::new(vec![1.0; 25], Jacobian::Entries), after: 0.01, nan_column: Some(3) };
    let err = failure(&mut p, &options(1.0, 1e-8, LinearSolver::Sparse));
    eprintln!("NaN entry: {err}");
    assert_eq!((err.error.kind.clone(), err.error.component), (FailureKind::NonFiniteResidual, Some(3)), "{err}");
    assert!(err.error.t >= 0.0099 && err.error.t < 1.0, "{err}");
}

/// A panic in the sparse Jacobian callback does not unwind into SUNDIALS:
/// IDA is stopped and the panic resumes, with its message, once IDA has
/// returned.
#[test]
fn panic_in_sparse_jacobian_resumes_after_ida_returns() {
    let mut p = FaultyEntries { chain: TankChain::new(vec![1.0; 25], Jacobian::Entries), after: 0.01, nan_column: None };
    let options = options(1.0, 1e-8, LinearSolver::Sparse);
    let payload = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| simulate_ida(&mut p, &options))).expect_err("the panic resumes");
    let message = payload.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(message.starts_with("entries fail at t = "), "{message}");
}
