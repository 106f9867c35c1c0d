//! Residual evaluation of a mid-size thermo-fluid model on the tape versus native Rust.
//!
//! The model: a gas volume with six heat zones (Reynolds number, Nusselt correlation
//! `Nu = 0.023 Re^0.8 Pr^0.4`, convection, radiation `T^4`, zone energy balances), ideal gas
//! `p V = m R T`, and two tanks with a BWR-like equation of state (`exp(-gamma rho^2)`) joined by
//! orifice flows `sqrt(2 rho |dp|)`: 51 residuals over 75 inputs (x, x', y, p in one slice).
//!
//! The equations are written once, generic over the scalar type: instantiated with `f64` they
//! are the hand-written reference (monomorphized and inlined, the code one would write by hand);
//! instantiated with the expression builder they give the flat expressions that are compiled to
//! the tape. So the two sides compute the same equations by construction, and the bench checks
//! that they agree before timing.

#[path = "../tests/tape_support/mod.rs"]
mod support;

use criterion::{criterion_group, criterion_main, Criterion};
use hyb_lang::flat::{Builtin, VarKind};
use hyb_lang::tape::{compile_residuals, SlotLayout, LANES};
use std::hint::black_box;
use std::ops::{Add, Div, Mul, Sub};
use support::*;

/// What the equations need of a number.
trait Scalar: Clone + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Mul<f64, Output = Self> + Add<f64, Output = Self> + Sub<f64, Output = Self> + Div<f64, Output = Self> {
    fn lit(c: f64) -> Self;
    fn exp(self) -> Self;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    fn sign(self) -> Self;
    fn powf(self, e: f64) -> Self;
    fn powi(self, n: i32) -> Self;
}

impl Scalar for f64 {
    fn lit(c: f64) -> f64 {
        c
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    fn abs(self) -> f64 {
        f64::abs(self)
    }
    fn sign(self) -> f64 {
        if self > 0.0 { 1.0 } else if self < 0.0 { -1.0 } else { 0.0 }
    }
    fn powf(self, e: f64) -> f64 {
        f64::powf(self, e)
    }
    fn powi(self, n: i32) -> f64 {
        f64::powi(self, n)
    }
}

impl Scalar for E {
    fn lit(x: f64) -> E {
        c(x)
    }
    fn exp(self) -> E {
        exp(self)
    }
    fn sqrt(self) -> E {
        sqrt(self)
    }
    fn abs(self) -> E {
        f1(Builtin::Abs, self)
    }
    fn sign(self) -> E {
        f1(Builtin::Sign, self)
    }
    fn powf(self, e: f64) -> E {
        E::powf(self, e)
    }
    fn powi(self, n: i32) -> E {
        E::powf(self, n as f64)
    }
}

const ZONES: usize = 6;
// Input slots.
const T: usize = 0; // zone temperatures
const T_WALL: usize = T + ZONES;
const U: usize = T_WALL + ZONES; // gas velocities
const RE: usize = U + ZONES;
const NU: usize = RE + ZONES;
const H: usize = NU + ZONES;
const Q_CONV: usize = H + ZONES;
const Q_RAD: usize = Q_CONV + ZONES;
const M: usize = Q_RAD + ZONES;
const P: usize = M + 1;
const RHO: usize = M + 2;
const MDOT_IN: usize = M + 3;
const MDOT_OUT: usize = M + 4;
const T_MEAN: usize = M + 5;
/// Tank `k` has mass, temperature, density, pressure, outflow at `TANK + 5 k ..`.
const TANK: usize = M + 6;
const N_VARS: usize = TANK + 10;
const DER_T: usize = N_VARS;
const DER_M: usize = DER_T + ZONES;
const DER_TANK: usize = DER_M + 1; // der(m_k), der(T_k) at DER_TANK + 2 k
const N_INPUTS: usize = DER_TANK + 4;
const N_RESIDUALS: usize = 6 * ZONES + 5 + 2 * 5;

/// The residuals `lhs - rhs` of the model, in order, given how to read input slot `i`.
fn residuals<S: Scalar>(x: impl Fn(usize) -> S, mut out: impl FnMut(usize, S)) {
    let (r_gas, cv, cp) = (287.0, 718.0, 1005.0);
    let (volume, diameter, mu, k_gas, prandtl) = (0.05, 0.02, 1.8e-5, 0.026, 0.71);
    let sigma_eps = 5.67e-8 * 0.8;
    let cd_a = 1e-4;
    let (t_in, t_amb, p_amb, h_a_tank) = (300.0, 293.0, 1e5, 5.0);
    let tank_volume = [0.2, 0.3];
    let (a0, b0, c0, a, b, cc, alpha, gamma) = (0.1, 1e-3, 1e2, 1e-4, 1e-6, 1e-2, 1e-9, 5e-3);
    let mut k = 0;
    let mut eq = |lhs: S, rhs: S| {
        out(k, lhs - rhs);
        k += 1;
    };
    let rho = x(RHO);
    let mdot_out = x(MDOT_OUT);
    for i in 0..ZONES {
        let t = x(T + i);
        let t_prev = if i == 0 { S::lit(t_in) } else { x(T + i - 1) };
        let area = 0.01 * (i as f64 + 1.0);
        eq(x(RE + i), rho.clone() * x(U + i) * diameter / mu);
        eq(x(NU + i), x(RE + i).powf(0.8) * (S::lit(prandtl).powf(0.4) * 0.023));
        eq(x(H + i), x(NU + i) * k_gas / diameter);
        eq(x(Q_CONV + i), x(H + i) * area * (x(T_WALL + i) - t.clone()));
        eq(x(Q_RAD + i), (x(T_WALL + i).powi(4) - t.clone().powi(4)) * (sigma_eps * area));
        eq(x(M) / ZONES as f64 * cv * x(DER_T + i), x(Q_CONV + i) + x(Q_RAD + i) - mdot_out.clone() * cp * (t - t_prev));
    }
    let orifice = |rho: S, dp: S| dp.clone().sign() * (rho * 2.0 * dp.abs()).sqrt() * cd_a;
    eq(x(P) * volume, x(M) * r_gas * x(T_MEAN));
    let mut sum = x(T);
    for i in 1..ZONES {
        sum = sum + x(T + i);
    }
    eq(x(T_MEAN), sum / ZONES as f64);
    eq(rho.clone(), x(M) / volume);
    eq(x(DER_M), x(MDOT_IN) - mdot_out.clone());
    eq(mdot_out.clone(), orifice(rho, x(P) - x(TANK + 3)));
    for (tank, tank_volume) in tank_volume.into_iter().enumerate() {
        let base = TANK + 5 * tank;
        let (m, t, rho, p, outflow) = (x(base), x(base + 1), x(base + 2), x(base + 3), x(base + 4));
        let (inflow, t_inflow) = if tank == 0 { (mdot_out.clone(), x(T + ZONES - 1)) } else { (x(TANK + 4), x(TANK + 1)) };
        let p_next = if tank == 0 { x(TANK + 5 + 3) } else { S::lit(p_amb) };
        eq(rho.clone(), m.clone() / tank_volume);
        let rho2 = rho.clone() * rho.clone();
        let rho3 = rho2.clone() * rho.clone();
        let bwr = rho.clone() * r_gas * t.clone()
            + (t.clone() * (b0 * r_gas) - a0 - S::lit(c0) / t.clone().powi(2)) * rho2.clone()
            + (t.clone() * (b * r_gas) - a) * rho3.clone()
            + rho3.clone() * rho3.clone() * (a * alpha)
            + rho3 * cc / t.clone().powi(2) * (rho2.clone() * gamma + 1.0) * (rho2 * (-gamma)).exp();
        eq(p.clone(), bwr);
        eq(x(DER_TANK + 2 * tank), inflow.clone() - outflow.clone());
        eq(m * cv * x(DER_TANK + 2 * tank + 1), inflow * cp * (t_inflow - t.clone()) + (S::lit(t_amb) - t) * h_a_tank);
        eq(outflow, orifice(rho, p - p_next));
    }
}

/// The hand-written reference.
fn native_residuals(inputs: &[f64], out: &mut [f64]) {
    residuals(|i| inputs[i], |k, r| out[k] = r);
}

/// The model as flat residual expressions over variables whose ids are their input slots.
fn model() -> (ModelBuilder, SlotLayout) {
    let mut m = ModelBuilder::new();
    let vars: Vec<_> = (0..N_VARS).map(|i| m.variable(&format!("v{i}"), VarKind::Continuous, None)).collect();
    let states: Vec<_> = (0..ZONES).map(|i| vars[T + i]).chain([vars[M], vars[TANK], vars[TANK + 1], vars[TANK + 5], vars[TANK + 6]]).collect();
    let slots = SlotLayout::new().with_vars(0, vars.iter().copied()).with_ders(N_VARS as u32, states.iter().copied());
    let mut exprs = Vec::new();
    let read = |i: usize| if i < N_VARS { v(vars[i]) } else { der(states[i - N_VARS]) };
    residuals(read, |_, r: E| exprs.push(r));
    for r in exprs {
        m.equation(r, c(0.0));
    }
    (m, slots)
}

/// A plausible operating point.
fn operating_point() -> Vec<f64> {
    let mut x = vec![0.0; N_INPUTS];
    for i in 0..ZONES {
        x[T + i] = 320.0 + 15.0 * i as f64;
        x[T_WALL + i] = 450.0 - 10.0 * i as f64;
        x[U + i] = 3.0 + 0.2 * i as f64;
        x[RE + i] = 5000.0 + 100.0 * i as f64;
        x[NU + i] = 30.0;
        x[H + i] = 40.0;
        x[Q_CONV + i] = 50.0;
        x[Q_RAD + i] = 10.0;
        x[DER_T + i] = 0.1 * i as f64;
    }
    x[M] = 0.06;
    x[P] = 1.2e5;
    x[RHO] = 1.2;
    x[MDOT_IN] = 0.01;
    x[MDOT_OUT] = 0.009;
    x[T_MEAN] = 350.0;
    for tank in 0..2 {
        let base = TANK + 5 * tank;
        x[base..base + 5].copy_from_slice(&[0.25 + 0.1 * tank as f64, 310.0, 1.1, 1.1e5 - 5e3 * tank as f64, 0.008]);
    }
    x[DER_TANK..DER_TANK + 4].copy_from_slice(&[0.001, 0.2, -0.001, 0.1]);
    x
}

fn bench(c: &mut Criterion) {
    let (m, slots) = model();
    assert_eq!(m.model.equations.len(), N_RESIDUALS);
    let started = std::time::Instant::now();
    let tape = compile_residuals(&m.model.equations, &slots, &m.model).expect("the model compiles");
    let compile_time = started.elapsed();
    let ops = tape.ops().len();
    if std::env::var_os("TAPE_DUMP").is_some() {
        println!("{tape}");
    }
    println!("tape: {N_RESIDUALS} residuals, {ops} instructions, {} registers, compiled in {compile_time:?}", tape.n_registers());
    let x = operating_point();
    let mut ws = tape.workspace();
    let (mut on_tape, mut native) = (vec![0.0; N_RESIDUALS], vec![0.0; N_RESIDUALS]);
    assert!(tape.eval_interpreted(&x, &mut on_tape, &mut ws).is_ok());
    native_residuals(&x, &mut native);
    for (k, (a, b)) in on_tape.iter().zip(&native).enumerate() {
        assert!((a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0), "residual {k}: tape {a}, native {b}");
    }

    // The tape's own native code (`tape/native.rs`), made now rather than on the first calls.
    let started = std::time::Instant::now();
    let jit = tape.compile_native();
    let jit_time = started.elapsed();
    println!("native code of the tape: {jit} (HYB_JIT=0 turns it off), compiled in {jit_time:?}");
    let mut jitted = vec![0.0; N_RESIDUALS];
    assert!(tape.eval(&x, &mut jitted, &mut ws).is_ok());
    assert!(jitted.iter().zip(&on_tape).all(|(a, b)| a.to_bits() == b.to_bits()), "native code differs from the interpreter");

    let (native_min, tape_min, jit_min) = (
        min_time(|| native_residuals(black_box(&x), black_box(&mut native))),
        min_time(|| {
            let _ = tape.eval_interpreted(black_box(&x), black_box(&mut on_tape), &mut ws);
        }),
        min_time(|| {
            let _ = tape.eval(black_box(&x), black_box(&mut jitted), &mut ws);
        }),
    );
    println!(
        "min over {ROUNDS} rounds of {BATCH} calls: hand-written {native_min:.1} ns, interpreted tape {tape_min:.1} ns ({:.2}x), tape native code {jit_min:.1} ns ({:.2}x)",
        tape_min / native_min,
        jit_min / native_min
    );

    c.bench_function("residuals/native", |bench| bench.iter(|| native_residuals(black_box(&x), black_box(&mut native))));
    c.bench_function("residuals/tape", |bench| bench.iter(|| tape.eval_interpreted(black_box(&x), black_box(&mut on_tape), &mut ws)));
    c.bench_function("residuals/tape_jit", |bench| bench.iter(|| tape.eval(black_box(&x), black_box(&mut jitted), &mut ws)));
    let seeds: Vec<f64> = (0..N_INPUTS).map(|i| if i == T { 1.0 } else { 0.0 }).collect();
    let mut tangents = vec![0.0; N_RESIDUALS];
    c.bench_function("residuals/tape_with_tangent", |bench| {
        bench.iter(|| tape.eval_with_tangent(black_box(&x), black_box(&seeds), &mut on_tape, &mut tangents, &mut ws))
    });
    // LANES directions in one pass (the Jacobian's colour groups), against as many single sweeps.
    let lane_seeds: Vec<[f64; LANES]> = (0..N_INPUTS).map(|i| std::array::from_fn(|l| if i == T + l { 1.0 } else { 0.0 })).collect();
    let mut lane_tangents = vec![[0.0; LANES]; N_RESIDUALS];
    let native_tangents = if tape.compile_native_tangents() { "compiled" } else { "not compiled" };
    c.bench_function("residuals/tape_with_tangents_8_lanes", |bench| {
        bench.iter(|| tape.eval_with_tangents(black_box(&x), black_box(&lane_seeds), &mut on_tape, &mut lane_tangents, &mut ws))
    });
    let single_seeds: Vec<Vec<f64>> = (0..LANES).map(|l| lane_seeds.iter().map(|s| s[l]).collect()).collect();
    c.bench_function("residuals/tape_with_tangent_8_times", |bench| {
        bench.iter(|| {
            for seeds in &single_seeds {
                let _ = tape.eval_with_tangent(black_box(&x), black_box(seeds), &mut on_tape, &mut tangents, &mut ws);
            }
        })
    });
    let one = min_time(|| {
        let _ = tape.eval_with_tangent(black_box(&x), black_box(&single_seeds[0]), &mut on_tape, &mut tangents, &mut ws);
    });
    let eight = min_time(|| {
        let _ = tape.eval_with_tangents(black_box(&x), black_box(&lane_seeds), &mut on_tape, &mut lane_tangents, &mut ws);
    });
    let eight_interpreted = min_time(|| {
        let _ = tape.eval_with_tangents_interpreted(black_box(&x), black_box(&lane_seeds), &mut on_tape, &mut lane_tangents, &mut ws);
    });
    println!(
        "min over {ROUNDS} rounds of {BATCH} calls: one tangent {one:.1} ns ({:.2}x the interpreted values), {LANES} lanes interpreted {eight_interpreted:.1} ns ({:.2}x), native {eight:.1} ns ({:.2}x the native values, {native_tangents})",
        one / tape_min,
        eight_interpreted / tape_min,
        eight / jit_min
    );
    let equations = m.model.equations.clone();
    c.bench_function("compile", |bench| bench.iter(|| compile_residuals(black_box(&equations), &slots, &m.model)));
}

const ROUNDS: u32 = 300;
const BATCH: u32 = 1000;

/// The least mean time per call over `ROUNDS` batches of `BATCH` calls, in ns: on a machine
/// shared with other jobs the minimum is far steadier than criterion's mean (which the other
/// jobs inflate), so the ratios are read from it.
fn min_time(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..ROUNDS {
        let started = std::time::Instant::now();
        for _ in 0..BATCH {
            f();
        }
        best = best.min(started.elapsed().as_secs_f64() / BATCH as f64);
    }
    best * 1e9
}

criterion_group!(benches, bench);
criterion_main!(benches);
