//! Property tests: random small well-posed linear DAEs (some equations wrapped in a power on
//! both sides) keep their solution through alias elimination, matching, index reduction, sorting
//! and tearing.

#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use hyb_lang::flat::{Expr, VarId};
use hyb_lang::structure::diff::Quantity;
use hyb_lang::structure::eval::eval;
use hyb_lang::structure::{describe, diagnostic_summary};
use proptest::prelude::*;

#[derive(Clone, Debug)]
struct LinearDae {
    /// Algebraic part: `a x + bs s = rhs`, `a` diagonally dominant (so nonsingular).
    a: Vec<Vec<f64>>,
    bs: Vec<Vec<f64>>,
    rhs: Vec<f64>,
    /// `der(s_k) = c_k . x - s_k`.
    c: Vec<Vec<f64>>,
    /// Aliases `y_l = sign x_j`, used in place of `x_j` where `use_alias` says so.
    aliases: Vec<(usize, f64)>,
    use_alias: Vec<Vec<bool>>,
    /// Equation order.
    order: Vec<usize>,
    /// Algebraic equations written as `w(lhs) = w(rhs)` with `w` a non-integer power: the same
    /// solution, found by inverting `w` (or by tearing through it).
    wrap: Vec<bool>,
    states: Vec<f64>,
}

fn arb_dae() -> impl Strategy<Value = LinearDae> {
    (2usize..6, 0usize..3, 0usize..3).prop_flat_map(|(n, m, n_alias)| {
        let entry = prop_oneof![3 => Just(0.0), 2 => -2.0f64..2.0];
        (
            proptest::collection::vec(proptest::collection::vec(entry.clone(), n), n),
            proptest::collection::vec(proptest::collection::vec(-1.0f64..1.0, m), n),
            proptest::collection::vec(-5.0f64..5.0, n),
            proptest::collection::vec(proptest::collection::vec(entry, n), m),
            proptest::collection::vec((0..n, prop_oneof![Just(1.0), Just(-1.0)]), n_alias),
            proptest::collection::vec(proptest::collection::vec(any::<bool>(), n), n + m),
            Just((0..n + m + n_alias).collect::<Vec<usize>>()).prop_shuffle(),
            proptest::collection::vec(-2.0f64..2.0, m),
            proptest::collection::vec(any::<bool>(), n),
        )
            .prop_map(|(mut a, bs, rhs, c, aliases, use_alias, order, states, wrap)| {
                for (i, row) in a.iter_mut().enumerate() {
                    let off: f64 = row.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, v)| v.abs()).sum();
                    row[i] = off + 1.0 + (i as f64) * 0.1;
                }
                LinearDae { a, bs, rhs, c, aliases, use_alias, order, states, wrap }
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(150))]
    #[test]
    fn linear_daes_keep_their_solution(d in arb_dae()) {
        let n = d.a.len();
        let m = d.c.len();
        let mut b = ModelBuilder::new("Random");
        let x: Vec<Ex> = (0..n).map(|i| b.var(&format!("x{i}"))).collect();
        let s: Vec<Ex> = (0..m).map(|k| b.var(&format!("s{k}"))).collect();
        let y: Vec<Ex> = (0..d.aliases.len()).map(|l| b.var(&format!("c{l}.y"))).collect();
        // x_j as written in equation `row`: through an alias when one exists and is chosen.
        let x_in = |row: usize, j: usize| -> Ex {
            match d.aliases.iter().position(|(t, _)| *t == j) {
                Some(l) if d.use_alias[row][j] => d.aliases[l].1 * y[l].clone(),
                _ => x[j].clone(),
            }
        };
        let mut equations: Vec<(Ex, Ex)> = Vec::new();
        for i in 0..n {
            let mut lhs = c(0.0);
            for j in 0..n {
                if d.a[i][j] != 0.0 {
                    lhs = lhs + d.a[i][j] * x_in(i, j);
                }
            }
            for k in 0..m {
                lhs = lhs + d.bs[i][k] * s[k].clone();
            }
            if d.wrap[i] {
                // Both sides through u -> (1e-6 (u + 1e6))^1.5, one-to-one for u > -1e6 (the
                // values here are far from it) and nearly linear, so that Newton's method from
                // the start values needs no globalization beyond halving.
                let wrap = |e: Ex| ((e + 1.0e6) * 1.0e-6).pow(1.5);
                equations.push((wrap(lhs), wrap(c(d.rhs[i]))));
            } else {
                equations.push((lhs, c(d.rhs[i])));
            }
        }
        for k in 0..m {
            let mut rhs = -s[k].clone();
            for j in 0..n {
                if d.c[k][j] != 0.0 {
                    rhs = rhs + d.c[k][j] * x_in(n + k, j);
                }
            }
            equations.push((s[k].der(), rhs));
        }
        for (l, (j, sign)) in d.aliases.iter().enumerate() {
            equations.push((y[l].clone(), *sign * x[*j].clone()));
        }
        for &e in &d.order {
            let (lhs, rhs) = equations[e].clone();
            b.eq_in(&format!("c{e}"), lhs, rhs);
        }
        let model = b.build();
        let structure = analyze_checked(&model).map_err(|e| TestCaseError::fail(e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))?;
        prop_assert!(structure.verify().is_ok(), "{:?}", structure.verify());
        prop_assert!(structure.index <= 1, "index {}", structure.index);
        // Aliases of x (or x of an alias) make the states the only integrated quantities.
        prop_assert_eq!(structure.states.len(), m);
        let states: Vec<(Quantity, f64)> = (0..m).map(|k| (Quantity::new(s[k].id(), 0), d.states[k])).collect();
        // The reference solution of a x = rhs - bs s.
        let rhs: Vec<f64> = (0..n).map(|i| d.rhs[i] - (0..m).map(|k| d.bs[i][k] * d.states[k]).sum::<f64>()).collect();
        let expected = gauss(d.a.clone(), rhs).expect("diagonally dominant");

        // The ODE form at the same states: every unknown, and der(s_k) = c_k . x - s_k.
        let fail = |e: String| TestCaseError::fail(format!("{e}\n{}", describe(&structure, &model)));
        let mut p = hyb_lang::problem::CompiledProblem::new(&model, &structure, &[]).map_err(|e| fail(e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")))?;
        let state_k: Vec<usize> = p.z_quantities()[..p.n_states()].iter().map(|q| (0..m).find(|k| s[*k].id() == q.var).unwrap_or(0)).collect();
        let xs: Vec<f64> = state_k.iter().map(|&k| d.states[k]).collect();
        let mut xdot = vec![f64::NAN; xs.len()];
        let mut z = vec![f64::NAN; p.len()];
        p.ode().map_err(|e| fail(e.to_string()))?.unknowns(0.0, &xs, &mut z, &mut xdot).map_err(|e| fail(e.to_string()))?;
        for (i, &k) in state_k.iter().enumerate() {
            let expected_der = (0..n).map(|j| d.c[k][j] * expected[j]).sum::<f64>() - d.states[k];
            prop_assert!((xdot[i] - expected_der).abs() < 1e-6 * (1.0 + expected_der.abs()), "der(s{}) = {} expected {}\n{}", k, xdot[i], expected_der, describe(&structure, &model));
        }

        // The block solution of the test helper (finite-difference Newton, undamped) for the
        // linear models; the ODE form's unknowns (damped Newton) where the power makes the loops
        // nonlinear.
        let env = if d.wrap.iter().any(|w| *w) {
            let mut env = hyb_lang::structure::eval::Env::new(&model).with_symbols(&structure.symbols);
            for (q, v) in p.z_quantities().iter().zip(&z) {
                env.set(*q, *v);
            }
            for (q, v) in p.z_quantities().iter().zip(&xdot) {
                env.set(q.derivative(), *v);
            }
            env
        } else {
            solve_blocks(&structure, &model, &states, 0.0).map_err(fail)?
        };
        let value = |v: VarId| -> f64 {
            let e = structure.aliases.value_of(v).unwrap_or(Expr::Var(v));
            eval(&e, &env).unwrap_or(f64::NAN)
        };
        for j in 0..n {
            let got = value(x[j].id());
            prop_assert!((got - expected[j]).abs() < 1e-6 * (1.0 + expected[j].abs()), "x{} = {} expected {}\n{}", j, got, expected[j], describe(&structure, &model));
        }
        for (l, (j, sign)) in d.aliases.iter().enumerate() {
            let got = value(y[l].id());
            prop_assert!((got - sign * expected[*j]).abs() < 1e-6 * (1.0 + expected[*j].abs()));
        }
        // Every flat equation holds at the solution (eliminated variables through the map).
        for eq in &model.equations {
            let r = eval(&structure.aliases.substitute(&Expr::binary(hyb_lang::flat::BinaryOp::Sub, eq.lhs.clone(), eq.rhs.clone())), &env).unwrap();
            prop_assert!(r.abs() < 1e-6, "residual {}", r);
        }
    }
}

/// Random expressions over the variables 0..6 of [`random_model`], with derivatives.
fn arb_any_expr() -> impl Strategy<Value = Ex> {
    use hyb_lang::flat::Builtin;
    let leaf = prop_oneof![
        (0u32..6).prop_map(|i| Ex(Expr::Var(VarId(i)))),
        (0u32..6).prop_map(|i| Ex(Expr::Der(VarId(i)))),
        prop_oneof![Just(0.0), Just(1.0), Just(-2.0), Just(0.5)].prop_map(c),
        Just(time()),
    ];
    leaf.prop_recursive(3, 12, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a + b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a * b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a / b),
            inner.clone().prop_map(|a| -a),
            inner.clone().prop_map(|a| a.call(Builtin::Sin)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| if_(a.clone().lt(b.clone()), a, b)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a.call2(Builtin::Max, b)),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]
    /// Whatever the equations, the analysis returns a structure whose invariants hold or
    /// diagnostics, and never panics. Half of the models have one equation per unknown that
    /// mentions it (so that many are well posed, some of higher index).
    #[test]
    fn any_model_is_analyzed_or_refused(
        kinds in proptest::collection::vec(0u8..6, 6),
        eqs in proptest::collection::vec((any::<bool>(), arb_any_expr(), arb_any_expr()), 0..7),
        balanced in any::<bool>(),
    ) {
        let mut b = ModelBuilder::new("Any");
        let mut unknowns = Vec::new();
        for (i, k) in kinds.iter().enumerate() {
            let name = format!("c{}.v{i}", i % 2);
            match k {
                0..=2 => unknowns.push(b.var(&name)),
                3 => { b.param(&name, 1.5); }
                4 => unknowns.push(b.discrete(&name)),
                _ => { b.input(&name); }
            }
        }
        for (k, (der, l, r)) in eqs.into_iter().enumerate() {
            match unknowns.get(k) {
                Some(v) if balanced => b.eq_in("c0", if der { v.der() + l } else { v.clone() * l }, r),
                _ if balanced => continue,
                _ => b.eq_in("c0", l, r),
            };
        }
        let model = b.build();
        match analyze_checked(&model) {
            Ok(s) => {
                let _ = describe(&s, &model);
            }
            Err(errors) => prop_assert!(!errors.is_empty()),
        }
    }
}
