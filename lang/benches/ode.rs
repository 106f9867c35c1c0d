//! The ODE form `x' = f(t, x)` against the full residual `F(t, z, z')` on the plug-in
//! pneumatic hybrid (`models/phv.hyb`, 27 states, 142 unknowns), at its start values after the
//! initial event.
//!
//! `ode_rhs` runs the blocks the state derivatives need (two of them Newton solves of a torn
//! loop, warm-started); `ode_unknowns` all blocks; `residual` one evaluation of the full
//! residual; `jacobian` one iteration matrix `dF/dz + cj dF/dz'` (what an implicit DAE step
//! needs besides residuals).

use criterion::{criterion_group, criterion_main, Criterion};
use hyb_lang::flatten::{flatten_file, FrontendOptions};
use hyb_lang::problem::{CompiledProblem, EventCause};
use hyb_lang::source::SourceMap;
use std::hint::black_box;
use std::path::Path;

fn phv() -> CompiledProblem {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let options = FrontendOptions { library_paths: vec![root.join("library"), root.join("models")], model: None };
    let mut sources = SourceMap::new();
    let model = flatten_file(&mut sources, &root.join("models/phv.hyb"), &options).expect("phv flattens");
    let structure = hyb_lang::structure::analyze(&model).expect("phv analyzes");
    CompiledProblem::new(&model, &structure, &[]).expect("phv compiles")
}

fn bench(c: &mut Criterion) {
    let mut p = phv();
    let n = p.len();
    let ns = p.n_states();
    let mut z = p.start_values().to_vec();
    let mut zp = vec![0.0; n];
    p.initialize_relations(0.0, &z, &zp);
    p.handle_event(0.0, EventCause::Initial, &mut z).expect("initial event");
    let x: Vec<f64> = z[..ns].to_vec();
    let mut xdot = vec![0.0; ns];
    p.ode().expect("ODE form").unknowns(0.0, &x, &mut z, &mut xdot).expect("ODE form evaluates");
    zp[..ns].copy_from_slice(&xdot);
    let mut res = vec![0.0; n];
    let mut jac = vec![0.0; n * n];

    let mut g = c.benchmark_group("phv");
    g.bench_function("ode_rhs", |b| b.iter(|| p.ode().unwrap().rhs(black_box(0.0), black_box(&x), &mut xdot).unwrap()));
    g.bench_function("ode_unknowns", |b| b.iter(|| p.ode().unwrap().unknowns(black_box(0.0), black_box(&x), &mut z, &mut xdot).unwrap()));
    g.bench_function("residual", |b| b.iter(|| p.residual(black_box(0.0), black_box(&z), black_box(&zp), &mut res)));
    g.bench_function("jacobian", |b| b.iter(|| p.jacobian(black_box(0.0), black_box(&z), black_box(&zp), 10.0, &mut jac)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
