//! Tearing and the symbolic solution of equations: which equations become explicit, how many
//! tearing variables the loops of the reference models keep, and that the torn loops still
//! solve the equations.

mod common;
use common::*;
use hyb_lang::flat::{Builtin, FlatModel};
use hyb_lang::flatten::{flatten_file, FrontendOptions};
use hyb_lang::source::SourceMap;
use hyb_lang::structure::blt::BlockKind;
use hyb_lang::structure::diff::Quantity;
use hyb_lang::structure::eval::eval;
use hyb_lang::structure::{describe, diagnostic_summary, Structure};
use std::path::Path;

fn load(relative: &str) -> FlatModel {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let options = FrontendOptions { library_paths: vec![root.join("library"), root.join("models")], model: None };
    let mut sources = SourceMap::new();
    flatten_file(&mut sources, &root.join(relative), &options).unwrap_or_else(|e| panic!("{}", e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))
}

fn analyzed(m: &FlatModel) -> Structure {
    analyze_checked(m).unwrap_or_else(|e| panic!("{}", e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))
}

/// `(equations of the loop, tearing variables)` of every torn loop.
fn loops(s: &Structure) -> Vec<(usize, usize)> {
    s.blocks.iter().filter_map(|b| if let BlockKind::Torn(t) = &b.kind { Some((b.equations.len(), t.tearing_vars.len())) } else { None }).collect()
}

fn implicit(s: &Structure) -> usize {
    s.blocks.iter().filter(|b| matches!(b.kind, BlockKind::Implicit { .. })).count()
}

#[test]
fn equations_under_invertible_functions_become_explicit() {
    // One unknown per equation, each occurring once: exp, log, sqrt, a non-integer power, a
    // division of a known value by it, an `if` with the unknown in both branches.
    let mut b = ModelBuilder::new("Invertible");
    let x = b.var("x");
    let names = ["e", "l", "r", "p", "d", "i", "square", "sine"];
    let v: Vec<Ex> = names.iter().map(|n| b.var(n)).collect();
    b.start(&x, 0.7, true);
    b.eq(x.der(), -x.clone());
    b.eq(v[0].clone().call(Builtin::Exp) * 2.0, &x + 3.0);
    b.eq(v[1].clone().call(Builtin::Log) * 3.0, x.clone());
    b.eq((v[2].clone() + 1.0).call(Builtin::Sqrt), &x + 2.0);
    b.eq(v[3].clone().pow(1.5), &x + 1.0);
    b.eq(c(4.0) / (v[4].clone() - 1.0), &x + 1.0);
    b.eq(if_(x.clone().lt(0.5), v[5].clone() * 2.0, v[5].clone() + 7.0), x.clone());
    // Not unique (two roots), or not invertible: these stay iterative.
    b.eq(v[6].clone().pow(2.0), &x + 1.0);
    b.eq(v[7].clone().call(Builtin::Sin), &x * 0.5);
    let m = b.build();
    let s = analyzed(&m);
    let kind = |name: &str| {
        let q = Quantity::new(m.var_by_name(name).unwrap(), 0);
        let block = s.blocks.iter().find(|b| b.unknowns.contains(&q)).unwrap();
        matches!(block.kind, BlockKind::Explicit(_))
    };
    for n in &names[..6] {
        assert!(kind(n), "{n} should be explicit\n{}", describe(&s, &m));
    }
    for n in &names[6..] {
        assert!(!kind(n), "{n} should stay iterative\n{}", describe(&s, &m));
    }
    // The explicit solutions satisfy their equations (evaluated at x = 0.7 and, for the `if`,
    // in both branches); the iterative ones by Newton's method in `solve_blocks`.
    for x0 in [0.7, 0.2] {
        let env = solve_blocks(&s, &m, &[(Quantity::new(x.id(), 0), x0)], 0.0).unwrap_or_else(|e| panic!("{e}\n{}", describe(&s, &m)));
        for eq in &s.equations {
            let r = eval(&eq.residual(), &env).unwrap();
            assert!(r.abs() < 1e-9, "residual {r} of {:?} at x = {x0}", eq);
        }
    }
}

#[test]
fn phv_compressor_loop_is_torn_with_one_variable() {
    // The two-stage motor-compressor of library/Pneumatic (13 equations): torn with 8
    // variables by the greedy tearing before, where user functions kept `dp_filter = f(...)`
    // from being solved; the low-pressure `p_low` alone suffices. The car-engine loop keeps 1.
    let m = load("models/phv.hyb");
    let s = analyzed(&m);
    assert_eq!(loops(&s), [(13, 1), (8, 1)], "{}", describe(&s, &m));
    assert_eq!(implicit(&s), 0, "{}", describe(&s, &m));
    let report = describe(&s, &m);
    assert!(report.contains("tearing pmc.p_low\n"), "{report}");
    assert!(report.contains("ODE form x' = f(t, x): available"), "{report}");
}

#[test]
fn pneumatic_tests_keep_small_tear_sets() {
    // Before/after counts from `hybc flatten --structure` (the report in the branch's commit).
    for (file, expected) in [
        ("library/Pneumatic/Tests/ChargingQuasiStatic.hyb", vec![(22, 2)]),
        ("library/Pneumatic/Tests/FilterAndIntercooler.hyb", vec![(4, 1), (4, 1), (4, 1)]),
        ("examples/testset/andrews.hyb", vec![(2, 2), (2, 1), (2, 2), (2, 1), (2, 2), (2, 1), (20, 7)]),
    ] {
        let m = load(file);
        let s = analyzed(&m);
        assert_eq!(loops(&s), expected, "{file}\n{}", describe(&s, &m));
    }
}

#[test]
fn a_chain_loop_needs_one_tearing_variable() {
    // x_i = 0.3 cos(x_{i+1}) + 0.1 s around a ring: each equation solves for x_i only (cos is
    // not invertible), so the ring is one cycle that one guess opens.
    let n = 9;
    let mut b = ModelBuilder::new("Ring");
    let s0 = b.var("s");
    b.start(&s0, 1.0, true);
    let xs: Vec<Ex> = (0..n).map(|i| b.var(&format!("x{i}"))).collect();
    b.eq(s0.der(), -xs[0].clone());
    for i in 0..n {
        let next = &xs[(i + 1) % n];
        b.eq(xs[i].clone(), next.clone().call(Builtin::Cos) * 0.3 + &s0 * 0.1);
    }
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(loops(&s), [(n, 1)], "{}", describe(&s, &m));
    let env = solve_blocks(&s, &m, &[(Quantity::new(s0.id(), 0), 1.0)], 0.0).unwrap();
    for eq in &s.equations {
        assert!(eval(&eq.residual(), &env).unwrap().abs() < 1e-9);
    }
}

#[test]
fn a_power_balance_is_not_solved_by_dividing_by_a_loop_unknown() {
    // P = v i with v = E - R i (a battery on a bus, models/hev_case1.hyb): `i := P / v` or
    // `v := P / i` inside the loop would be 0 / 0 where the current passes through zero. The
    // loop is torn through the linear equation instead.
    let mut b = ModelBuilder::new("Bus");
    let s = b.var("s");
    let v = b.var("v");
    let i = b.var("i");
    let (e, r) = (b.param("E", 300.0), b.param("R", 0.1));
    b.start(&s, 0.0, true);
    b.eq(s.der(), i.clone());
    let power = b.eq(time().call(Builtin::Sin) * 1000.0, &v * &i);
    b.eq(v.clone(), &e - &r * &i);
    let m = b.build();
    let st = analyzed(&m);
    let torn: Vec<_> = st.blocks.iter().filter_map(|b| if let BlockKind::Torn(t) = &b.kind { Some(t) } else { None }).collect();
    assert_eq!(torn.len(), 1, "{}", describe(&st, &m));
    let power_eq = st.equations.iter().position(|x| x.flat == power).unwrap();
    assert_eq!(torn[0].residual_equations, [power_eq], "{}", describe(&st, &m));
    // At t = 0 (P = 0) the blocks evaluate to finite values that solve the equations (one of
    // the two roots i = 0, v = E or v = 0, i = E / R, depending on the guess).
    let env = solve_blocks(&st, &m, &[(Quantity::new(s.id(), 0), 0.0)], 0.0).unwrap_or_else(|e| panic!("{e}"));
    let (iv, vv) = (env.values[&Quantity::new(i.id(), 0)], env.values[&Quantity::new(v.id(), 0)]);
    assert!(iv.is_finite() && vv.is_finite() && (iv * vv).abs() < 1e-9 && (vv - (300.0 - 0.1 * iv)).abs() < 1e-9, "i = {iv}, v = {vv}");
}
