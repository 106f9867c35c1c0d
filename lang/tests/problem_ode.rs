//! The ODE form `x' = f(t, x)` of the compiled problem: against closed forms, against the `x'`
//! that the full residual `F(t, z, z') = 0` gives at the same states, from a poor start, and
//! the error of a loop without a solution.

mod common;
use common::*;
use hyb_lang::flat::{Builtin, FlatModel};
use hyb_lang::flatten::{flatten_file, FrontendOptions};
use hyb_lang::problem::{CompiledProblem, EventCause};
use hyb_lang::source::SourceMap;
use hyb_lang::structure::diagnostic_summary;
use std::path::Path;

fn compiled(model: &FlatModel) -> CompiledProblem {
    let s = analyze_checked(model).unwrap_or_else(|e| panic!("{}", e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")));
    CompiledProblem::new(model, &s, &[]).unwrap_or_else(|e| panic!("{}", e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))
}

fn load(relative: &str) -> FlatModel {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let options = FrontendOptions { library_paths: vec![root.join("library"), root.join("models")], model: None };
    let mut sources = SourceMap::new();
    flatten_file(&mut sources, &root.join(relative), &options).unwrap_or_else(|e| panic!("{}", e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))
}

fn close(a: f64, b: f64, rtol: f64) -> bool {
    // Relative, with a floor for values that are zero up to rounding (1e-22 absolute at rtol 1e-10).
    (a - b).abs() <= rtol * a.abs().max(b.abs()).max(1e-12)
}

/// `x'` from the ODE form, and the `(z, x')` it gives.
fn ode_point(p: &mut CompiledProblem, t: f64, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut ode = p.ode().unwrap_or_else(|e| panic!("no ODE form: {e}"));
    let mut xdot = vec![f64::NAN; ode.n_states()];
    ode.rhs(t, x, &mut xdot).unwrap_or_else(|e| panic!("{e}"));
    let mut z = vec![f64::NAN; ode.len()];
    let mut xdot_all = vec![f64::NAN; ode.n_states()];
    ode.unknowns(t, x, &mut z, &mut xdot_all).unwrap_or_else(|e| panic!("{e}"));
    // The second call starts the loops' Newton iterations warm: equal to rounding.
    for (a, b) in xdot.iter().zip(&xdot_all) {
        assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "rhs and unknowns agree on x': {xdot:?} vs {xdot_all:?}");
    }
    (z, xdot)
}

/// The full residual solved for `(y, x')` at the states `x` (Newton's method on
/// `F(t, [x; y], [x'; 0]) = 0` with the problem's own Jacobian), from the guess `(z, xdot)`.
fn residual_solution(p: &mut CompiledProblem, t: f64, mut z: Vec<f64>, mut xdot: Vec<f64>) -> (Vec<f64>, Vec<f64>) {
    let (n, ns) = (p.len(), p.n_states());
    let mut res = vec![0.0; n];
    let mut dz = vec![0.0; n * n];
    let mut dzp1 = vec![0.0; n * n];
    for _ in 0..50 {
        let mut zp = vec![0.0; n];
        zp[..ns].copy_from_slice(&xdot);
        p.residual(t, &z, &zp, &mut res);
        assert!(res.iter().all(|r| r.is_finite()), "residual {res:?}");
        if res.iter().all(|r| r.abs() < 1e-14) {
            break;
        }
        // dF/dz (cj = 0) and dF/dz + dF/dz' (cj = 1): the columns of x' are the difference.
        assert!(p.jacobian(t, &z, &zp, 0.0, &mut dz));
        assert!(p.jacobian(t, &z, &zp, 1.0, &mut dzp1));
        let a: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if j < ns { dzp1[j * n + i] - dz[j * n + i] } else { dz[j * n + i] }).collect()).collect();
        let step = gauss(a, res.iter().map(|r| -r).collect()).expect("nonsingular DAE Jacobian");
        for j in 0..n {
            if j < ns {
                xdot[j] += step[j];
            } else {
                z[j] += step[j];
            }
        }
        if step.iter().zip(z.iter().chain(&xdot)).all(|(s, v)| s.abs() <= 1e-15 * (1.0 + v.abs())) {
            break;
        }
    }
    (z, xdot)
}

/// `x'` of the ODE form equals the `x'` the full residual gives, from a guess 1 % off.
fn check_against_residual(p: &mut CompiledProblem, t: f64, x: &[f64]) -> Vec<f64> {
    let (z, xdot) = ode_point(p, t, x);
    let guess_z: Vec<f64> = z.iter().enumerate().map(|(i, v)| if i < x.len() { *v } else { v * 1.01 + 1e-3 }).collect();
    let guess_xdot: Vec<f64> = xdot.iter().map(|v| v * 1.01 + 1e-3).collect();
    let (zr, xdot_r) = residual_solution(p, t, guess_z, guess_xdot);
    for (i, (a, b)) in xdot.iter().zip(&xdot_r).enumerate() {
        assert!(close(*a, *b, 1e-10), "x'[{i}] ({}): ODE form {a}, residual {b}", p.z_names()[i]);
    }
    for (i, (a, b)) in z.iter().zip(&zr).enumerate() {
        assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "z[{i}] ({}): ODE form {a}, residual {b}", p.z_names()[i]);
    }
    xdot
}

#[test]
fn rc_circuit_matches_its_closed_form() {
    // examples/rc_circuit.hyb: C v' = (V - v) / R with V = 12 V, R = 1 kOhm, C = 1 mF.
    let m = load("examples/rc_circuit.hyb");
    let mut p = compiled(&m);
    assert_eq!(p.n_states(), 1);
    for v in [0.0, 3.5, 11.0] {
        let xdot = check_against_residual(&mut p, 0.0, &[v]);
        assert!(close(xdot[0], (12.0 - v) / 1.0, 1e-12), "v' = {} at v = {v}", xdot[0]);
    }
}


#[test]
fn ideal_gear_matches_its_closed_form() {
    // Eliminating tau2 and w2: (J1 + r^2 J2) w1' = 10 sin t - 0.1 r^2 w1.
    let m = gear();
    let mut p = compiled(&m);
    let (r, j1, j2) = (3.5f64, 0.2, 1.5);
    for (t, w1) in [(0.3, 2.0), (1.7, -4.0)] {
        let xdot = check_against_residual(&mut p, t, &[w1]);
        let expected = (10.0 * f64::sin(t) - 0.1 * r * r * w1) / (j1 + r * r * j2);
        assert!(close(xdot[0], expected, 1e-12), "{} vs {expected}", xdot[0]);
    }
}

#[test]
fn locked_clutch_matches_its_closed_form() {
    // Two inertias locked together, w1 = -w2: 0.3 w1' = 50 - tau, 2 w2' = tau - 0.05 w2, so
    // tau = -2 w1' - 0.05 w1 and (0.3 - 2) w1' = 50 + 0.05 w1.
    let mut b = ModelBuilder::new("Locked");
    let w1 = b.var("engine.w");
    let w2 = b.var("gearbox.w");
    let tau = b.var("clutch.tau");
    b.start(&w1, 100.0, true);
    b.eq_in("engine", c(0.3) * w1.der(), c(50.0) - &tau);
    b.eq_in("gearbox", c(2.0) * w2.der(), &tau - &w2 * 0.05);
    b.eq_in("clutch", w1.clone(), -w2.clone());
    let m = b.build();
    let mut p = compiled(&m);
    assert_eq!(p.n_states(), 1);
    let xdot = check_against_residual(&mut p, 0.0, &[100.0]);
    assert!(close(xdot[0], -(50.0 + 0.05 * 100.0) / 1.7, 1e-12), "{}", xdot[0]);
}

#[test]
fn pendulum_after_index_reduction_matches_its_closed_form() {
    // x'' = -lambda x / m, y'' = -lambda y / m - g, x^2 + y^2 = L^2. Differentiating the
    // constraint twice: lambda = m (vx^2 + vy^2 - g y) / L^2 with vy = -x vx / y; the branch
    // y < 0 (hanging) from the start value of y.
    let mut b = ModelBuilder::new("Pendulum");
    let x = b.var("x");
    let y = b.var("y");
    let vx = b.var("vx");
    let vy = b.var("vy");
    let lambda = b.var("lambda");
    let (m, g, l) = (b.param("m", 1.0), b.param("g", 9.81), b.param("L", 1.0));
    b.start(&y, -0.9, false);
    b.eq(x.der(), vx.clone());
    b.eq(y.der(), vy.clone());
    b.eq(&m * vx.der(), -(&lambda * &x));
    b.eq(&m * vy.der(), -(&lambda * &y) - &m * &g);
    b.eq(x.clone().pow(2.0) + y.clone().pow(2.0), l.pow(2.0));
    let model = b.build();
    let mut p = compiled(&model);
    assert_eq!(&p.z_names()[..2], ["x", "vx"]);
    let (x0, vx0) = (0.6, 0.3);
    let xdot = check_against_residual(&mut p, 0.0, &[x0, vx0]);
    let y0 = -(1.0f64 - x0 * x0).sqrt();
    let vy0 = -x0 * vx0 / y0;
    let lambda0 = (vx0 * vx0 + vy0 * vy0 - 9.81 * y0) / 1.0;
    assert!(close(xdot[0], vx0, 1e-12), "x' = {}", xdot[0]);
    assert!(close(xdot[1], -lambda0 * x0, 1e-10), "vx' = {} vs {}", xdot[1], -lambda0 * x0);
}

/// `x' = -a`, with the loop `a = x - b^3`, `b = a + 0.5 sin(b)`: `b` occurs twice in the
/// second equation, so `b` is torn and the loop's residual is `g(b) = b + b^3 - 0.5 sin(b) - x`,
/// increasing (`g' >= 0.5`), with one root.
fn cubic_loop(b_start: f64) -> FlatModel {
    let mut bld = ModelBuilder::new("CubicLoop");
    let x = bld.var("x");
    let a = bld.var("a");
    let b = bld.var("b");
    bld.start(&x, 2.0, true);
    bld.start(&b, b_start, false);
    bld.eq(x.der(), -a.clone());
    bld.eq(a.clone(), &x - b.clone().pow(3.0));
    bld.eq(b.clone(), &a + b.clone().call(Builtin::Sin) * 0.5);
    bld.build()
}

#[test]
fn torn_loop_converges_from_a_poor_start() {
    let m = cubic_loop(1000.0);
    let s = analyze_checked(&m).unwrap();
    let torn = s.blocks.iter().filter_map(|b| if let hyb_lang::structure::blt::BlockKind::Torn(t) = &b.kind { Some(t) } else { None }).collect::<Vec<_>>();
    assert_eq!(torn.len(), 1);
    assert_eq!(torn[0].tearing_vars.iter().map(|q| s.name(&m, *q)).collect::<Vec<_>>(), ["b"]);
    let mut p = compiled(&m);
    for x in [2.0, -7.5, 40.0] {
        // Reference: the root of g by bisection (g increasing; g(-|x|-1) < 0 < g(|x|+1)).
        let g = |b: f64| b + b * b * b - 0.5 * b.sin() - x;
        let (mut lo, mut hi) = (-x.abs() - 1.0, x.abs() + 1.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if g(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let b_root = 0.5 * (lo + hi);
        let mut xdot = [0.0];
        p.ode().unwrap().rhs(0.0, &[x], &mut xdot).unwrap_or_else(|e| panic!("{e}"));
        let expected = -(x - b_root.powi(3));
        assert!((xdot[0] - expected).abs() <= 1e-9 * (1.0 + expected.abs()), "x = {x}: x' = {} vs {expected}", xdot[0]);
    }
    check_against_residual(&mut p, 0.0, &[3.0]);
}

#[test]
fn a_loop_without_solution_is_an_error_naming_the_block() {
    // a = b^2 + 1 and a = -cos(b): b^2 + 1 + cos(b) >= 1 + cos(b) ... > 0 for every b (it is 2
    // at b = 0 and b^2 + 1 - 1 > 0 elsewhere), so Newton's method cannot converge.
    let mut bld = ModelBuilder::new("NoRoot");
    let x = bld.var("x");
    let a = bld.var("a");
    let b = bld.var("b");
    bld.start(&x, 1.0, true);
    bld.start(&b, 0.5, false);
    bld.eq(x.der(), a.clone());
    bld.eq(a.clone(), b.clone().pow(2.0) + 1.0);
    bld.eq(a.clone(), -b.clone().call(Builtin::Cos));
    let m = bld.build();
    let mut p = compiled(&m);
    let mut xdot = [0.0];
    let err = p.ode().unwrap().rhs(0.25, &[1.0], &mut xdot).expect_err("no solution");
    assert_eq!(err.time, 0.25);
    let block = err.block.expect("names the block");
    assert!(err.message.contains(&format!("block {}", block + 1)), "{err}");
    assert!(err.message.contains("tearing b") || err.message.contains("solved for b"), "{err}");
    assert!(err.message.contains("did not converge"), "{err}");
}

#[test]
fn phv_ode_form_agrees_with_the_residual() {
    // The plug-in pneumatic hybrid at its start values: the full residual at the ODE form's
    // point vanishes, and Newton on the residual (from 1 % off) returns the same x'.
    let m = load("models/phv.hyb");
    let mut p = compiled(&m);
    let form = p.ode_form().unwrap_or_else(|e| panic!("{e}"));
    // The compressor loop is torn with one variable and the engine-car loop with one.
    let (newton, iterated) = form.newton_blocks();
    assert_eq!((newton, iterated), (2, 2), "Newton blocks and iteration variables");
    let mut z = p.start_values().to_vec();
    let zp = vec![0.0; z.len()];
    p.initialize_relations(0.0, &z, &zp);
    p.handle_event(0.0, EventCause::Initial, &mut z).unwrap_or_else(|e| panic!("{e}"));
    let ns = p.n_states();
    let x: Vec<f64> = z[..ns].to_vec();
    let (zo, xdot) = ode_point(&mut p, 0.0, &x);
    let mut zp = vec![0.0; p.len()];
    zp[..ns].copy_from_slice(&xdot);
    let mut res = vec![f64::NAN; p.len()];
    p.residual(0.0, &zo, &zp, &mut res);
    for (i, r) in res.iter().enumerate() {
        let scale = 1.0 + zo[i].abs();
        assert!(r.abs() <= 1e-8 * scale, "row {i} ({}): residual {r}", p.z_names()[i]);
    }
    check_against_residual(&mut p, 0.0, &x);
}
