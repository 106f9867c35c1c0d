//! Differentiation against finite differences, the simplifier, and table partials.

mod common;
use common::*;
use hyb_lang::flat::{Builtin::*, Expr, FlatModel};
use hyb_lang::structure::diff::{partial_derivative, time_derivative, DerivedSymbols, Quantity};
use hyb_lang::structure::eval::{eval, Env};
use hyb_lang::structure::expr::simplify;
use proptest::prelude::*;

/// Smooth trajectories `x_i(t) = a + b sin(w t + phi)` with every derivative known exactly.
fn trajectory(i: usize, order: u32, t: f64) -> f64 {
    let (a, b, w, phi) = (0.6 + 0.1 * i as f64, 0.3, 1.1 + 0.4 * i as f64, 0.2 * i as f64);
    let k = order as f64;
    let s = b * w.powi(order as i32) * (w * t + phi + k * std::f64::consts::FRAC_PI_2).sin();
    if order == 0 {
        a + s
    } else {
        s
    }
}

struct Setup {
    model: FlatModel,
    vars: Vec<Ex>,
}

fn setup() -> Setup {
    let mut b = ModelBuilder::new("M");
    let x = b.var("x");
    let y = b.var("y");
    let z = b.var("z");
    let _p = b.param("p", 1.7);
    let d = b.discrete("d");
    b.table1d("tab", vec![0.0, 0.5, 1.0, 2.0], vec![1.0, 3.0, 2.0, 5.0]);
    b.table2d("map", vec![0.0, 1.0, 2.0], vec![0.0, 1.0], vec![0.0, 1.0, 2.0, 4.0, 3.0, 9.0]);
    let vars = vec![x, y, z, Ex(Expr::Var(hyb_lang::flat::VarId(3))), d];
    Setup { model: b.build(), vars }
}

/// An environment at time `t` with the continuous variables (0..3) on their trajectories up to
/// order 3 and `d` = 2.
fn env_at<'a>(model: &'a FlatModel, symbols: &'a DerivedSymbols, t: f64) -> Env<'a> {
    let mut env = Env::new(model).with_symbols(symbols);
    env.time = t;
    for i in 0..3 {
        for k in 0..4 {
            env.set(Quantity::new(hyb_lang::flat::VarId(i as u32), k), trajectory(i, k, t));
        }
    }
    env.set(Quantity::new(hyb_lang::flat::VarId(4), 0), 2.0);
    env
}

fn check_time_derivative(s: &Setup, e: &Expr, t: f64) -> Result<(), String> {
    check_time_derivative_with(s, &mut DerivedSymbols::new(&s.model), e, t)
}

/// Compares `d e / dt` with central differences; every expression used here is defined at the
/// points tried, so an evaluation error is a failure. The differences at `h` and `h/2` give
/// their own error estimate, added to the tolerance: a random expression such as
/// `sin((t^3)^3)` at t = 2.5 turns so fast (f''' ~ 1e12) that the difference at `h` is off by
/// more than 1e-5 relative, while a wrong derivative stays off by far more than the two
/// differences disagree.
fn check_time_derivative_with(s: &Setup, symbols: &mut DerivedSymbols, e: &Expr, t: f64) -> Result<(), String> {
    let de = time_derivative(e, &s.model, symbols).map_err(|e| e.to_string())?;
    let symbols = &*symbols;
    let f = |t: f64| eval(e, &env_at(&s.model, symbols, t)).map_err(|e| format!("{e:?}"));
    let central = |h: f64| -> Result<f64, String> { Ok((f(t + h)? - f(t - h)?) / (2.0 * h)) };
    let (coarse, fine) = (central(1e-6)?, central(5e-7)?);
    // Richardson: the h^2 terms cancel.
    let fd = (4.0 * fine - coarse) / 3.0;
    let exact = eval(&de, &env_at(&s.model, symbols, t)).map_err(|e| format!("{e:?}"))?;
    if !fd.is_finite() || !exact.is_finite() {
        return Ok(());
    }
    let tol = 1e-5 * (1.0 + fd.abs()) + (fine - coarse).abs();
    if (fd - exact).abs() > tol {
        return Err(format!(
            "d/dt {} = {} gives {exact}, finite differences {fd}",
            symbols.printing_model(&s.model).expr_to_string(e, &[]),
            symbols.printing_model(&s.model).expr_to_string(&de, &[])
        ));
    }
    Ok(())
}

fn all_forms(s: &Setup) -> Vec<Ex> {
    let [x, y, z, p, d] = [&s.vars[0], &s.vars[1], &s.vars[2], &s.vars[3], &s.vars[4]];
    let tab = hyb_lang::flat::TableId(0);
    let map = hyb_lang::flat::TableId(1);
    vec![
        x + y,
        x - 3.0 * y.clone(),
        x * y * z,
        x / (y + 2.0),
        -(x * p),
        x.clone().pow(3.0),
        x.clone().pow(y),
        p.clone().pow(x),
        x.der() * y,
        x.der().pow(2.0) + z.der() * x.der(),
        x * d,
        Ex(Expr::Pre(d.id())) * x,
        time() * x,
        if_(x.clone().lt(0.9), x * x, y * 3.0),
        x.clone().call(Sqrt),
        x.clone().call(Exp),
        x.clone().call(Log),
        x.clone().call(Log10),
        x.clone().call(Sin),
        x.clone().call(Cos),
        x.clone().call(Tan),
        (x * 0.5).call(Asin),
        (x * 0.5).call(Acos),
        x.clone().call(Atan),
        y.clone().call2(Atan2, x - 1.0),
        x.clone().call(Sinh),
        x.clone().call(Cosh),
        x.clone().call(Tanh),
        (x - 0.7).call(Abs),
        (x - 0.7).call(Sign) * y,
        (x * 3.0).call(Floor) + (x * 3.0).call(Ceil) + (x * 3.0).call(Integer),
        x.clone().call2(Min, y),
        x.clone().call2(Max, y),
        (x * 7.0).call2(Mod, y),
        (x * 7.0).call2(Rem, y + 0.1),
        (x * y).call(NoEvent),
        Ex(Expr::Builtin(Smooth, vec![Expr::Const(2.0), (x * y).0])),
        table(tab, vec![x * 1.0]),
        table(map, vec![x * 1.5, y * 1.0]) * z,
        Ex(Expr::Select { elements: vec![x.0.clone(), (y * y).0, z.0.clone()], index: Box::new(d.0.clone()) }),
    ]
}

#[test]
fn time_derivatives_of_every_form_match_finite_differences() {
    let s = setup();
    let mut failures = Vec::new();
    for e in all_forms(&s) {
        for t in [0.3, 1.7, 4.1] {
            if let Err(msg) = check_time_derivative(&s, &e.0, t) {
                failures.push(msg);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn second_derivatives_use_derivative_variables() {
    let s = setup();
    let x = &s.vars[0];
    let mut symbols = DerivedSymbols::new(&s.model);
    let d1 = time_derivative(&(x * x).0, &s.model, &mut symbols).unwrap();
    let d2 = time_derivative(&d1, &s.model, &mut symbols).unwrap();
    let pm = symbols.printing_model(&s.model);
    assert_eq!(pm.expr_to_string(&d1, &[]), "der(x) * x + x * der(x)");
    assert_eq!(pm.expr_to_string(&d2, &[]), "der(der(x)) * x + der(x) * der(x) + (der(x) * der(x) + x * der(der(x)))");
    assert_eq!(symbols.derivative_vars.len(), 1);
    assert_eq!(symbols.leaf_quantity(&Expr::Der(hyb_lang::flat::VarId(5))), Some(Quantity::new(x.id(), 2)));
    check_time_derivative_with(&s, &mut symbols, &d1, 0.9).unwrap();
    check_time_derivative_with(&s, &mut symbols, &d2, 0.9).unwrap();
}

#[test]
fn parameters_constants_and_discrete_values_have_zero_derivative() {
    let s = setup();
    let mut symbols = DerivedSymbols::new(&s.model);
    for e in [&s.vars[3] * 2.0, s.vars[4].clone() + 1.0, Ex(Expr::Pre(s.vars[4].id())), c(3.0)] {
        assert_eq!(time_derivative(&e.0, &s.model, &mut symbols).unwrap(), Expr::Const(0.0));
    }
}

#[test]
fn partial_derivatives_match_finite_differences() {
    let s = setup();
    let qs = [Quantity::new(s.vars[0].id(), 0), Quantity::new(s.vars[1].id(), 0), Quantity::new(s.vars[0].id(), 1)];
    let mut failures = Vec::new();
    for e in all_forms(&s) {
        for q in qs {
            let mut symbols = DerivedSymbols::new(&s.model);
            let Ok(de) = partial_derivative(&e.0, q, &mut symbols) else { continue };
            let t = 1.3;
            let at = |dv: f64| {
                let mut env = env_at(&s.model, &symbols, t);
                let v = env.values[&q];
                env.set(q, v + dv);
                eval(&e.0, &env)
            };
            let h = 1e-6;
            let (Ok(a), Ok(b)) = (at(h), at(-h)) else { continue };
            let fd = (a - b) / (2.0 * h);
            let exact = eval(&de, &env_at(&s.model, &symbols, t)).unwrap();
            if fd.is_finite() && (fd - exact).abs() > 1e-5 * (1.0 + fd.abs()) {
                failures.push(format!("d/d{q:?} {}: {exact} vs {fd}", s.model.expr_to_string(&e.0, &[])));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn user_function_calls_are_reported_not_differentiated() {
    let s = setup();
    let mut symbols = DerivedSymbols::new(&s.model);
    let call = Expr::Call(hyb_lang::flat::FunctionId(0), vec![s.vars[0].0.clone()]);
    let err = time_derivative(&call, &s.model, &mut symbols).unwrap_err();
    assert!(err.to_string().contains("user function"));
}

#[test]
fn table_partials_are_named_and_shared() {
    let s = setup();
    let mut symbols = DerivedSymbols::new(&s.model);
    let e = table(hyb_lang::flat::TableId(1), vec![s.vars[0].clone(), s.vars[1].clone()]);
    let d1 = time_derivative(&e.0, &s.model, &mut symbols).unwrap();
    let _ = time_derivative(&e.0, &s.model, &mut symbols).unwrap();
    assert_eq!(symbols.table_partials.len(), 2);
    let pm = symbols.printing_model(&s.model);
    assert_eq!(pm.expr_to_string(&d1, &[]), "d(map)/du1(x, y) * der(x) + d(map)/du2(x, y) * der(y)");
}

#[test]
fn simplifier_folds_and_removes_neutral_elements() {
    let s = setup();
    let [x, y] = [&s.vars[0], &s.vars[1]];
    let cases: Vec<(Ex, &str)> = vec![
        (x * 0.0 + y * 1.0, "y"),
        (c(2.0) * 3.0 + x - 0.0, "6 + x"),
        (-(-(x * 1.0)), "x"),
        (x.clone().pow(1.0) / 1.0, "x"),
        (x.clone().pow(0.0), "1"),
        (c(0.0) - x, "-x"),
        (x - x, "0"),
        (c(2.0) * (c(3.0) * x), "6 * x"),
        (if_(Ex(Expr::Bool(true)), x.clone(), y.clone()), "x"),
        (if_(x.clone().lt(1.0), y.clone(), y.clone()), "y"),
        (c(4.0).call(Sqrt) + c(1.0) / 0.0, "2 + 1 / 0"),
        (-(x * 2.0), "(-2) * x"),
    ];
    for (e, want) in cases {
        assert_eq!(s.model.expr_to_string(&simplify(&e.0), &[]), want);
    }
}

/// Random expressions built from safe operations (arguments kept where functions are defined).
fn arb_expr() -> impl Strategy<Value = Ex> {
    let leaf = prop_oneof![
        (0usize..3).prop_map(|i| Ex(Expr::Var(hyb_lang::flat::VarId(i as u32)))),
        (0usize..3).prop_map(|i| Ex(Expr::Der(hyb_lang::flat::VarId(i as u32)))),
        (-3.0f64..3.0).prop_map(c),
        Just(time()),
        Just(Ex(Expr::Var(hyb_lang::flat::VarId(3)))),
    ];
    leaf.prop_recursive(4, 24, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a + b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a - b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a * b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a / (b.clone() * b + 1.0)),
            inner.clone().prop_map(|a| -a),
            inner.clone().prop_map(|a| a.call(Sin)),
            inner.clone().prop_map(|a| a.call(Tanh)),
            inner.clone().prop_map(|a| (a.clone() * a + 1.0).call(Sqrt)),
            inner.clone().prop_map(|a| (a.clone() * a + 0.5).call(Log)),
            inner.clone().prop_map(|a| (a * 0.3).call(Exp)),
            inner.clone().prop_map(|a| a.pow(3.0)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| if_(a.clone().lt(0.5), a, b)),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn random_expressions_differentiate_correctly(e in arb_expr(), t in 0.0f64..5.0) {
        let s = setup();
        prop_assert!(check_time_derivative(&s, &e.0, t).is_ok(), "{:?}", check_time_derivative(&s, &e.0, t));
        // The simplifier keeps the value.
        let symbols = DerivedSymbols::new(&s.model);
        let env = env_at(&s.model, &symbols, t);
        let (a, b) = (eval(&e.0, &env).unwrap(), eval(&simplify(&e.0), &env).unwrap());
        // Overflowing values (exp of a large power) compare equal when both are the same infinity.
        prop_assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()) || a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
    }
}

/// Expressions rich in signs, constants and divisions, for the simplifier alone.
fn arb_signed_expr() -> impl Strategy<Value = Ex> {
    let leaf = prop_oneof![
        (0usize..3).prop_map(|i| Ex(Expr::Var(hyb_lang::flat::VarId(i as u32)))),
        prop_oneof![Just(0.0), Just(1.0), Just(-1.0), Just(2.0), Just(-2.5)].prop_map(c),
    ];
    leaf.prop_recursive(5, 40, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a + b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a - b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a * b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a / b),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a.pow(b)),
            inner.clone().prop_map(|a| -a),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]
    #[test]
    fn simplifier_terminates_and_keeps_values(e in arb_signed_expr(), t in 0.0f64..5.0) {
        let s = setup();
        let symbols = DerivedSymbols::new(&s.model);
        let env = env_at(&s.model, &symbols, t);
        let simplified = simplify(&e.0);
        // Simplifying again changes nothing.
        prop_assert_eq!(simplify(&simplified), simplified.clone());
        let (a, b) = (eval(&e.0, &env).unwrap(), eval(&simplified, &env).unwrap());
        // The rules are those of algebra, not of IEEE arithmetic (`e * 0 -> 0` drops the sign of
        // a zero and any infinity in `e`): where a part of the original is not finite (here
        // (-1)/x * 0 = -0 then divided by), the values may differ.
        let mut degenerate = false;
        e.0.visit(&mut |x| degenerate |= eval(x, &env).is_ok_and(|v| !v.is_finite()));
        let same = (a - b).abs() <= 1e-9 * (1.0 + a.abs()) || degenerate || a == b;
        prop_assert!(same, "{} = {} but {} = {}", s.model.expr_to_string(&e.0, &[]), a, s.model.expr_to_string(&simplified, &[]), b);
    }
}
