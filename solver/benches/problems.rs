//! Wall time of whole simulations of the test problems, on every backend
//! compiled in (backward Euler; IDA with the `ida` feature; diffsol's BDF
//! with the `bdf` feature). The steps each backend takes are printed once
//! per problem, next to the times.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{BouncingBall, Decay, Oscillator};
use criterion::{criterion_group, criterion_main, Criterion};
use hyb_solver::{simulate, HybridProblem, Options, Solution, StepControl};
use std::hint::black_box;

#[derive(Copy, Clone)]
enum Backend {
    BackwardEuler,
    #[cfg(feature = "ida")]
    Ida,
    #[cfg(feature = "bdf")]
    Bdf,
}

impl Backend {
    const ALL: &[Backend] = &[
        Backend::BackwardEuler,
        #[cfg(feature = "ida")]
        Backend::Ida,
        #[cfg(feature = "bdf")]
        Backend::Bdf,
    ];

    /// Prefix of the benchmark names; backward Euler keeps the bare names
    /// so its history stays comparable.
    fn prefix(self) -> &'static str {
        match self {
            Backend::BackwardEuler => "",
            #[cfg(feature = "ida")]
            Backend::Ida => "ida: ",
            #[cfg(feature = "bdf")]
            Backend::Bdf => "bdf: ",
        }
    }

    fn simulate<P: HybridProblem>(self, problem: &mut P, options: &Options) -> Solution {
        let result = match self {
            Backend::BackwardEuler => simulate(problem, options),
            #[cfg(feature = "ida")]
            Backend::Ida => hyb_solver::ida::simulate_ida(problem, options),
            #[cfg(feature = "bdf")]
            Backend::Bdf => hyb_solver::bdf::simulate_bdf(problem, options),
        };
        result.unwrap()
    }
}

fn benches(c: &mut Criterion) {
    let tol = |t_stop, tol| Options {
        t_stop,
        rtol: tol,
        atol: tol,
        ..Options::default()
    };
    for &backend in Backend::ALL {
        let name = |what: &str| format!("{}{what}", backend.prefix());
        let steps = |what: &str, sol: Solution| {
            eprintln!("{}: {} steps, {} residual evaluations", name(what), sol.stats.steps, sol.stats.residual_evals)
        };
        steps("decay", backend.simulate(&mut Decay { k: 2.0, x0: 1.0 }, &tol(1.0, 1e-6)));
        steps("oscillator", backend.simulate(&mut Oscillator { m: 2.0, k: 8.0, x0: 0.5 }, &tol(10.0, 1e-6)));
        steps("bouncing ball", backend.simulate(&mut BouncingBall::new(0.8, 3), &tol(10.0, 1e-8)));
        c.bench_function(&name("decay adaptive rtol 1e-6, 1 s"), |b| {
            b.iter(|| backend.simulate(&mut Decay { k: 2.0, x0: 1.0 }, black_box(&tol(1.0, 1e-6))))
        });
        c.bench_function(&name("oscillator DAE rtol 1e-6, 10 s"), |b| {
            b.iter(|| {
                backend.simulate(
                    &mut Oscillator {
                        m: 2.0,
                        k: 8.0,
                        x0: 0.5,
                    },
                    black_box(&tol(10.0, 1e-6)),
                )
            })
        });
        c.bench_function(&name("bouncing ball rtol 1e-8, 3 impacts"), |b| {
            b.iter(|| backend.simulate(&mut BouncingBall::new(0.8, 3), black_box(&tol(10.0, 1e-8))))
        });
    }
    // Backward Euler only: IDA has no fixed-step mode.
    let fixed = Options {
        step: StepControl::Fixed { h: 1e-3 },
        ..Options::default()
    };
    c.bench_function("decay fixed h 1e-3, 1000 steps", |b| {
        b.iter(|| simulate(&mut Decay { k: 2.0, x0: 1.0 }, black_box(&fixed)).unwrap())
    });
}

criterion_group!(solver, benches);
criterion_main!(solver);
