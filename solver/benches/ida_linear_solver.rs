//! IDA's dense against its sparse linear solver (`LinearSolver`), by wall
//! time of whole simulations of the stiff tank chain (`tests/common/tank_chain.rs`:
//! outflow constants 1 to 10⁴ per second, 5 s, tolerances 1e-6) at sizes
//! from 10 to 1000 unknowns. The steps, Newton iterations and setups of each
//! run are printed once per size, next to the times: both solvers take the
//! same IDA steps up to rounding, so the times compare the linear algebra.
//! Run: `cargo bench -p hyb-solver --features ida --bench ida_linear_solver`.

#[path = "../tests/common/tank_chain.rs"]
mod tank_chain;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hyb_solver::ida::simulate_ida;
use hyb_solver::{LinearSolver, Options, Solution};
use std::hint::black_box;
use std::time::Duration;
use tank_chain::{Jacobian, TankChain};

/// The stiff chain with `unknowns / 2` tanks.
fn chain(unknowns: usize) -> TankChain {
    TankChain::new((0..unknowns / 2).map(|i| 10f64.powi(i as i32 % 5)).collect(), Jacobian::Entries)
}

fn run(unknowns: usize, linear_solver: LinearSolver) -> Solution {
    let options = Options { t_stop: 5.0, rtol: 1e-6, atol: 1e-6, linear_solver, ..Options::default() };
    simulate_ida(&mut chain(unknowns), &options).expect("the chain integrates")
}

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("ida linear solver, stiff tank chain");
    group.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for unknowns in [10, 20, 30, 40, 50, 80, 200, 1000] {
        for (name, solver) in [("dense", LinearSolver::Dense), ("sparse", LinearSolver::Sparse)] {
            let s = run(unknowns, solver).stats;
            eprintln!(
                "{unknowns} unknowns, {name}: {} steps, {} Newton iterations, {} setups",
                s.steps, s.newton_iterations, s.lu_factorizations
            );
            group.bench_with_input(BenchmarkId::new(name, unknowns), &unknowns, |b, &n| b.iter(|| run(black_box(n), solver)));
        }
    }
    group.finish();
}

criterion_group!(ida_linear_solver, benches);
criterion_main!(ida_linear_solver);
