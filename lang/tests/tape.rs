//! The tape compiler and interpreter: values of every operation against Rust's `f64`, control
//! flow, functions, algorithms, forward-mode derivatives against central finite differences,
//! and the sparsity pattern.

#[path = "tape_support/mod.rs"]
mod support;

use hyb_lang::flat::{Builtin, FlatModel, FunctionId};
use hyb_lang::tape::{compile_algorithm, compile_outputs, compile_residuals, EvalStatus, Op, SlotLayout, Tape, TapeError, LANES, LOOP_LIMIT};
use support::*;

/// Values of `exprs` at `inputs`, with the status.
fn run(tape: &Tape, inputs: &[f64]) -> (Vec<f64>, EvalStatus) {
    let mut ws = tape.workspace();
    let mut out = vec![f64::NAN; tape.n_outputs()];
    let status = tape.eval(inputs, &mut out, &mut ws);
    (out, status)
}

fn eval_one(e: E, slots: &SlotLayout, model: &FlatModel, inputs: &[f64]) -> f64 {
    let tape = compile(&[e], slots, model);
    let (out, status) = run(&tape, inputs);
    assert!(status.is_ok(), "{status:?}");
    out[0]
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Points covering signs, zero, integers and halves.
const POINTS: [f64; 11] = [-2.5, -1.0, -0.5, -0.0, 0.0, 0.3, 0.5, 1.0, 1.7, 2.0, 3.25];

#[test]
fn unary_builtins_match_rust_and_modelica() {
    let (m, x, _, slots) = xy();
    type Case = (Builtin, fn(f64) -> f64);
    let cases: [Case; 19] = [
        (Builtin::Sqrt, f64::sqrt),
        (Builtin::Exp, f64::exp),
        (Builtin::Log, f64::ln),
        (Builtin::Log10, f64::log10),
        (Builtin::Sin, f64::sin),
        (Builtin::Cos, f64::cos),
        (Builtin::Tan, f64::tan),
        (Builtin::Asin, f64::asin),
        (Builtin::Acos, f64::acos),
        (Builtin::Atan, f64::atan),
        (Builtin::Sinh, f64::sinh),
        (Builtin::Cosh, f64::cosh),
        (Builtin::Tanh, f64::tanh),
        (Builtin::Abs, f64::abs),
        (Builtin::Sign, |x| if x > 0.0 { 1.0 } else if x < 0.0 { -1.0 } else { 0.0 }),
        (Builtin::Floor, f64::floor),
        (Builtin::Ceil, f64::ceil),
        (Builtin::Integer, f64::floor),
        (Builtin::NoEvent, |x| x),
    ];
    for (b, f) in cases {
        let tape = compile(&[f1(b, v(x))], &slots, &m.model);
        for p in POINTS {
            let (out, status) = run(&tape, &[p, 0.0]);
            assert!(status.is_ok());
            assert!(same(out[0], f(p)), "{}({p}) = {} on the tape, {} in Rust", b.name(), out[0], f(p));
            // Folded at compile time with the same functions.
            let folded = eval_one(f1(b, c(p)), &slots, &m.model, &[0.0, 0.0]);
            assert!(same(folded, f(p)), "folded {}({p})", b.name());
        }
    }
    assert_eq!(eval_one(f1(Builtin::Sign, c(0.0)), &slots, &m.model, &[0.0, 0.0]), 0.0);
    assert_eq!(eval_one(f2(Builtin::Smooth, c(1.0), v(x) * 3.0), &slots, &m.model, &[2.0, 0.0]), 6.0);
    assert_eq!(eval_one(-v(x), &slots, &m.model, &[2.0, 0.0]), -2.0);
}

#[test]
fn binary_operations_match_rust_and_modelica() {
    let (m, x, y, slots) = xy();
    type B = fn(f64, f64) -> f64;
    let t = |b: bool| if b { 1.0 } else { 0.0 };
    let cases: Vec<(E, B)> = vec![
        (v(x) + v(y), |a, b| a + b),
        (v(x) - v(y), |a, b| a - b),
        (v(x) * v(y), |a, b| a * b),
        (v(x) / v(y), |a, b| a / b),
        (v(x).pow(v(y)), f64::powf),
        (v(x).lt(v(y)), |a, b| if a < b { 1.0 } else { 0.0 }),
        (v(x).le(v(y)), |a, b| if a <= b { 1.0 } else { 0.0 }),
        (v(x).gt(v(y)), |a, b| if a > b { 1.0 } else { 0.0 }),
        (v(x).ge(v(y)), |a, b| if a >= b { 1.0 } else { 0.0 }),
        (bin(hyb_lang::flat::BinaryOp::Eq, v(x), v(y)), |a, b| if a == b { 1.0 } else { 0.0 }),
        (bin(hyb_lang::flat::BinaryOp::Ne, v(x), v(y)), |a, b| if a != b { 1.0 } else { 0.0 }),
        (v(x).gt(c(0.0)).and(v(y).gt(c(0.0))), |a, b| if a > 0.0 && b > 0.0 { 1.0 } else { 0.0 }),
        (v(x).gt(c(0.0)).or(v(y).gt(c(0.0))), |a, b| if a > 0.0 || b > 0.0 { 1.0 } else { 0.0 }),
        (v(x).gt(v(y)).not(), |a, b| if a > b { 0.0 } else { 1.0 }),
        (f2(Builtin::Atan2, v(x), v(y)), f64::atan2),
        (f2(Builtin::Min, v(x), v(y)), f64::min),
        (f2(Builtin::Max, v(x), v(y)), f64::max),
        (f2(Builtin::Mod, v(x), v(y)), |a, b| a - (a / b).floor() * b),
        (f2(Builtin::Rem, v(x), v(y)), |a, b| a - (a / b).trunc() * b),
    ];
    for (e, f) in cases {
        let tape = compile(std::slice::from_ref(&e), &slots, &m.model);
        for p in POINTS {
            for q in POINTS {
                let (out, status) = run(&tape, &[p, q]);
                assert!(status.is_ok());
                assert!(same(out[0], f(p, q)), "{e:?} at ({p}, {q}): {} vs {}", out[0], f(p, q));
            }
        }
    }
    // Modelica's mod and rem on negative operands.
    let mod_ = |a: f64, b: f64| eval_one(f2(Builtin::Mod, v(x), v(y)), &slots, &m.model, &[a, b]);
    let rem = |a: f64, b: f64| eval_one(f2(Builtin::Rem, v(x), v(y)), &slots, &m.model, &[a, b]);
    assert_eq!((mod_(-7.0, 3.0), mod_(7.0, -3.0), rem(-7.0, 3.0), rem(7.0, -3.0)), (2.0, -2.0, -1.0, 1.0));
    assert_eq!(t(true), 1.0);
    // Integer and real powers: powi for integer constants agrees with powf.
    for n in [-3.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 7.0, 0.5, 0.8] {
        for p in [0.0, 0.7, 1.3, 2.9, -1.5] {
            let got = eval_one(v(x).powf(n), &slots, &m.model, &[p, 0.0]);
            let want = f64::powf(p, n);
            assert!(same(got, want) || (got - want).abs() <= 1e-15 * want.abs(), "{p}^{n}: {got} vs {want}");
        }
    }
}

#[test]
fn if_evaluates_only_the_taken_branch() {
    let (mut m, x, _, slots) = xy();
    // A function that fails an assertion and would loop forever when called with x <= 0.
    let guarded = m.function(
        "guarded",
        &["u"],
        &["r"],
        &[],
        vec![
            assert_stmt(local(0).gt(c(0.0)), "u must be positive"),
            while_stmt(local(0).le(c(0.0)), vec![]),
            set_local(1, sqrt(local(0))),
        ],
    );
    let e = if_(v(x).gt(c(0.0)), call(guarded, vec![v(x)]), c(0.0));
    let tape = compile(&[e], &slots, &m.model);
    let (out, status) = run(&tape, &[-4.0, 0.0]);
    assert_eq!((out[0], status.is_ok()), (0.0, true));
    let (out, status) = run(&tape, &[4.0, 0.0]);
    assert_eq!((out[0], status.is_ok()), (2.0, true));
    // Called unguarded, the assertion and the loop limit show in the status.
    let tape = compile(&[call(guarded, vec![v(x)])], &slots, &m.model);
    let (out, status) = run(&tape, &[-4.0, 0.0]);
    assert!(out[0].is_nan());
    assert_eq!(status.failed_assert().map(|k| tape.messages()[k].as_str()), Some("u must be positive"));
    assert!(status.loop_limit());
    // A constant condition compiles only the taken branch.
    let tape = compile(&[if_(c(1.0).lt(c(2.0)), v(x) * 2.0, sqrt(v(x)))], &slots, &m.model);
    assert!(!tape.ops().iter().any(|op| op.as_unary().is_some() || matches!(op, Op::JumpIfFalse { .. })), "{tape}");
}

#[test]
fn select_rounds_clamps_and_flags() {
    let (m, x, y, slots) = xy();
    let e = select(vec![c(10.0), c(20.0), v(y)], v(x));
    let tape = compile(&[e], &slots, &m.model);
    for (index, want, in_range) in
        [(1.0, 10.0, true), (2.0, 20.0, true), (2.4, 20.0, true), (2.6, 30.0, true), (3.0, 30.0, true), (0.0, 10.0, false), (-5.0, 10.0, false), (4.0, 30.0, false), (f64::NAN, 10.0, false)]
    {
        let (out, status) = run(&tape, &[index, 30.0]);
        assert_eq!(out[0], want, "index {index}");
        assert_eq!(status.select_out_of_range(), !in_range, "index {index}");
        assert_eq!(status.is_ok(), in_range);
    }
    // A constant index in range needs no instruction; out of range it still flags at run time.
    let tape = compile(&[select(vec![v(x), v(y)], c(2.0))], &slots, &m.model);
    assert_eq!(run(&tape, &[1.0, 2.0]).0[0], 2.0);
    assert!(!tape.ops().iter().any(|op| matches!(op, Op::Select { .. })));
    let (out, status) = run(&compile(&[select(vec![v(x), v(y)], c(7.0))], &slots, &m.model), &[1.0, 2.0]);
    assert_eq!((out[0], status.select_out_of_range()), (2.0, true));
}

#[test]
fn tables_evaluate_through_table_data() {
    let (mut m, x, y, slots) = xy();
    let t1 = m.table1d("eff", vec![0.0, 1.0, 3.0], vec![0.5, 0.9, 0.7]);
    let t2 = m.table2d("fuel", vec![0.0, 10.0], vec![0.0, 1.0, 2.0], vec![1.0, 2.0, 4.0, 3.0, 5.0, 9.0]);
    let tape = compile(&[table(t1, vec![v(x)]), table(t2, vec![v(x) * 4.0, v(y)])], &slots, &m.model);
    for (p, q) in [(-1.0, 0.5), (0.5, 1.5), (2.0, -3.0), (5.0, 2.5), (1.0, 1.0)] {
        let (out, status) = run(&tape, &[p, q]);
        assert!(status.is_ok());
        assert_eq!(out[0], m.model.tables[0].data.eval(&[p]));
        assert_eq!(out[1], m.model.tables[1].data.eval(&[p * 4.0, q]));
    }
    // Constant arguments fold; a wrong argument count is a compile error.
    assert_eq!(eval_one(table(t1, vec![c(2.0)]), &slots, &m.model, &[0.0, 0.0]), 0.8);
    let err = compile_outputs(&[table(t1, vec![v(x), v(y)]).0], &slots, &m.model).unwrap_err();
    assert!(matches!(err, TapeError::Arity { expected: 1, found: 2, .. }), "{err}");
}

/// `sum(n)`: 1 + 2 + ... + n with a `for` loop. Locals: n, s, k.
fn sum_function(m: &mut ModelBuilder) -> FunctionId {
    m.function("sum", &["n"], &["s"], &["k"], vec![set_local(1, c(0.0)), for_stmt(2, c(1.0), c(1.0), local(0), vec![set_local(1, local(1) + local(2))])])
}

/// `newtonSqrt(a)`: Newton iteration for sqrt(a) in a `while` loop. Locals: a, r, dx.
fn newton_sqrt(m: &mut ModelBuilder) -> FunctionId {
    m.function(
        "newtonSqrt",
        &["a"],
        &["r"],
        &["dx"],
        vec![
            set_local(1, f2(Builtin::Max, local(0), c(1.0))),
            set_local(2, c(1.0)),
            while_stmt(
                f1(Builtin::Abs, local(2)).gt(c(1e-14) * local(1)),
                vec![set_local(2, (local(1) * local(1) - local(0)) / (2.0 * local(1))), set_local(1, local(1) - local(2))],
            ),
        ],
    )
}

#[test]
fn functions_with_loops() {
    let (mut m, x, y, slots) = xy();
    let sum = sum_function(&mut m);
    let newton = newton_sqrt(&mut m);
    // Countdown with a negative step, `break` and `return`. Locals: n, r, k.
    let countdown = m.function(
        "countdown",
        &["n"],
        &["r"],
        &["k"],
        vec![
            for_stmt(2, local(0), c(-1.0), c(1.0), vec![if_stmt(vec![(local(2).lt(c(4.0)), vec![break_stmt()])], vec![set_local(1, local(1) + local(2))])]),
            if_stmt(vec![(local(1).gt(c(100.0)), vec![set_local(1, c(-1.0)), return_stmt()])], vec![]),
            set_local(1, local(1) * 10.0),
        ],
    );
    let tape = compile(&[call(sum, vec![v(x)]), call(newton, vec![v(y)]), call(countdown, vec![v(x)])], &slots, &m.model);
    for n in [0.0, 1.0, 5.0, 10.0, 100.0] {
        for a in [0.25, 2.0, 9.0, 12345.0] {
            let (out, status) = run(&tape, &[n, a]);
            assert!(status.is_ok(), "{status:?}");
            assert_eq!(out[0], n * (n + 1.0) / 2.0, "sum({n})");
            assert!((out[1] - a.sqrt()).abs() <= 1e-14 * a.sqrt(), "newtonSqrt({a}) = {}", out[1]);
            let down: f64 = (4..=n as i64).map(|k| k as f64).sum();
            assert_eq!(out[2], if down > 100.0 { -1.0 } else { down * 10.0 }, "countdown({n})");
        }
    }
    // Calls inside calls, and the same call twice is computed once.
    let tape = compile(&[call(sum, vec![call(sum, vec![v(x)])]) + call(sum, vec![call(sum, vec![v(x)])])], &slots, &m.model);
    assert_eq!(run(&tape, &[3.0, 0.0]).0[0], 2.0 * 21.0);
    assert_eq!(tape.ops().iter().filter(|op| matches!(op, Op::ForTest { .. })).count(), 2, "{tape}");
}

#[test]
fn loop_faults_are_flagged_not_fatal() {
    let (mut m, x, _, slots) = xy();
    // `for k in 1:step:3` with the step from the argument. Locals: step, r, k.
    let stepped = m.function("stepped", &["step"], &["r"], &["k"], vec![for_stmt(2, c(1.0), local(0), c(3.0), vec![set_local(1, local(1) + 1.0)])]);
    let spin = m.function("spin", &["u"], &["r"], &[], vec![while_stmt(c(1.0).gt(c(0.0)), vec![set_local(1, local(1) + 1.0)])]);
    let tape = compile(&[call(stepped, vec![v(x)])], &slots, &m.model);
    let (out, status) = run(&tape, &[1.0, 0.0]);
    assert_eq!((out[0], status.is_ok()), (3.0, true));
    assert_eq!(run(&tape, &[0.5, 0.0]).0[0], 5.0);
    assert_eq!(run(&tape, &[-1.0, 0.0]).0[0], 0.0);
    for bad in [0.0, f64::NAN, f64::INFINITY] {
        let (out, status) = run(&tape, &[bad, 0.0]);
        assert_eq!((out[0], status.zero_step(), status.is_ok()), (0.0, true, false), "step {bad}");
    }
    let tape = compile(&[call(spin, vec![v(x)])], &slots, &m.model);
    let (out, status) = run(&tape, &[0.0, 0.0]);
    assert_eq!((out[0], status.loop_limit()), (LOOP_LIMIT as f64, true));
}

#[test]
fn compile_errors() {
    let (mut m, x, _, slots) = xy();
    let z = m.var("z");
    let err = |e: E, m: &ModelBuilder| compile_outputs(&[e.0], &slots, &m.model).unwrap_err();
    assert_eq!(err(v(z), &m), TapeError::Unmapped("z".into()));
    assert_eq!(err(der(x), &m), TapeError::Unmapped("der(x)".into()));
    assert_eq!(err(time(), &m), TapeError::Unmapped("time".into()));
    assert!(matches!(err(f1(Builtin::Atan2, v(x)), &m), TapeError::Arity { .. }));
    // Recursion: f calls g calls f (ids are given in order of creation).
    let (f, g) = (FunctionId(0), FunctionId(1));
    assert_eq!(m.function("f", &["u"], &["r"], &[], vec![set_local(1, call(g, vec![local(0)]))]), f);
    assert_eq!(m.function("g", &["u"], &["r"], &[], vec![set_local(1, call(f, vec![local(0)]))]), g);
    assert!(matches!(err(call(f, vec![v(x)]), &m), TapeError::Recursive(_)));
    assert!(matches!(err(call(FunctionId(9), vec![v(x)]), &m), TapeError::Missing(_)));
    // A constant with a binding needs no slot; a cyclic one is an error.
    let k = m.variable("k", hyb_lang::flat::VarKind::Constant, Some((c(2.0) * c(3.0)).0));
    assert_eq!(eval_one(v(k) * v(x), &slots, &m.model, &[2.0, 0.0]), 12.0);
    let cyclic = m.variable("cyc", hyb_lang::flat::VarKind::Constant, None);
    m.model.variables[cyclic.index()].binding = Some((v(cyclic) + 1.0).0);
    assert!(matches!(err(v(cyclic), &m), TapeError::CyclicBinding(_)));
}

#[test]
fn event_leaves_read_their_slots() {
    let mut m = ModelBuilder::new();
    let b = m.var("b");
    let period = m.var("period");
    let sample = f2(Builtin::Sample, c(0.0), v(period));
    let slots = SlotLayout::new().with_vars(0, [b, period]).with_pres(2, [b]).with_time(3).with_initial(4).with_sample(c(0.0).0, v(period).0, 5);
    let tape = compile(&[f1(Builtin::Edge, v(b)), builtin(Builtin::Initial, vec![]), sample, pre(b) + time()], &slots, &m.model);
    //                      b    period pre(b) time initial sample
    let (out, _) = run(&tape, &[1.0, 0.1, 0.0, 2.5, 1.0, 0.0]);
    assert_eq!(out, [1.0, 1.0, 0.0, 2.5]);
    let (out, _) = run(&tape, &[1.0, 0.1, 1.0, 2.5, 0.0, 1.0]);
    assert_eq!(out, [0.0, 0.0, 1.0, 3.5]);
    // Edge of an expression reads every variable of it from `pre`.
    let tape = compile(&[f1(Builtin::Edge, v(b).gt(c(0.5)))], &slots, &m.model);
    assert_eq!(run(&tape, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).0[0], 1.0);
    assert_eq!(run(&tape, &[1.0, 0.0, 1.0, 0.0, 0.0, 0.0]).0[0], 0.0);
}

#[test]
fn residuals_and_common_subexpressions() {
    let (mut m, x, y, slots) = xy();
    m.equation(f1(Builtin::Sin, v(x)) * f1(Builtin::Sin, v(x)), v(y));
    m.equation(f1(Builtin::Sin, v(x)) + (c(2.0) * c(3.0)), v(y) * 2.0);
    let tape = compile_residuals(&m.model.equations, &slots, &m.model).unwrap();
    let (out, status) = run(&tape, &[0.7, 0.2]);
    assert!(status.is_ok());
    assert_eq!(out, [0.7f64.sin() * 0.7f64.sin() - 0.2, (0.7f64.sin() + 6.0) - 0.2 * 2.0]);
    let sines = tape.ops().iter().filter(|op| op.as_unary().is_some()).count();
    let loads = tape.describe().lines().filter(|l| l.trim_start().starts_with("input ")).count();
    assert_eq!((sines, loads), (1, 2), "{tape}");
    // Commutative operands are shared: x*y and y*x are one multiplication.
    let tape = compile(&[v(x) * v(y), v(y) * v(x)], &slots, &m.model);
    assert_eq!(tape.ops().iter().filter(|op| matches!(op, Op::Mul { .. })).count(), 1);
    // Display: a header then one instruction per line.
    let text = tape.describe();
    assert!(text.contains("= in[0]") && text.contains("out[1] = "), "{text}");
    let numbered = text.lines().filter(|l| l.split_once(':').is_some_and(|(pc, _)| pc.trim().parse::<usize>().is_ok())).count();
    assert_eq!(numbered, tape.ops().len(), "{text}");
}

#[test]
fn evaluation_never_panics_on_bad_slices() {
    let (m, x, y, slots) = xy();
    let tape = compile(&[v(x) * 3.0 + v(y), v(x)], &slots, &m.model);
    let mut ws = tape.workspace();
    let mut out = [0.0; 2];
    assert!(tape.eval(&[1.0], &mut out, &mut ws).bad_length());
    assert!(tape.eval(&[1.0, 2.0], &mut out[..1], &mut ws).bad_length());
    assert!(tape.eval_with_tangent(&[1.0, 2.0], &[1.0], &mut out, &mut [0.0; 2], &mut ws).bad_length());
    // A workspace made for a different tape of another size is refused ...
    let other = compile(&[v(x) * 3.0 + 1.0], &slots, &m.model);
    assert!(other.eval(&[1.0, 2.0], &mut out, &mut ws).bad_length());
    // ... and one of the same size gets the right constants.
    let twin = compile(&[v(x) * 5.0 + v(y), v(x)], &slots, &m.model);
    let mut ws = tape.workspace();
    assert_eq!(twin.n_registers(), tape.n_registers());
    assert!(twin.eval(&[1.0, 2.0], &mut out, &mut ws).is_ok());
    assert_eq!(out, [7.0, 1.0]);
}

/// The cheapest of 21 torque splits x 3 gears, as an ECMS supervisor would pick it:
/// cost(split, gear) = fuel(w * ratio[gear], T * split / 20) + s * elec(w * ratio[gear], T * (1 - split / 20)).
#[test]
fn algorithm_grid_search_picks_the_cheapest() {
    let mut m = ModelBuilder::new();
    let w = m.var("w");
    let torque = m.var("T");
    let s = m.var("s");
    let best_split = m.var("bestSplit");
    let best_gear = m.var("bestGear");
    let best_cost = m.var("bestCost");
    let fuel = m.table2d("fuel", vec![0.0, 100.0, 300.0, 600.0], vec![0.0, 50.0, 150.0], vec![0.1, 0.9, 3.0, 0.3, 1.2, 3.5, 0.6, 1.5, 3.8, 1.2, 2.4, 5.0]);
    let elec = m.table2d("elec", vec![0.0, 300.0, 900.0], vec![0.0, 50.0, 150.0], vec![0.0, 0.8, 2.6, 0.05, 0.95, 2.9, 0.2, 1.4, 3.9]);
    let ratios = [3.5, 2.1, 1.3];
    // Locals: best, k, g, u, wg, cost.
    let (best, k, g, u, wg, cost) = (0, 1, 2, 3, 4, 5);
    let body = vec![
        set_local(best, c(1e30)),
        for_stmt(
            k,
            c(0.0),
            c(1.0),
            c(20.0),
            vec![
                set_local(u, local(k) / 20.0),
                for_stmt(
                    g,
                    c(1.0),
                    c(1.0),
                    c(3.0),
                    vec![
                        set_local(wg, v(w) * select(ratios.iter().map(|&r| c(r)).collect(), local(g))),
                        set_local(cost, table(fuel, vec![local(wg), v(torque) * local(u)]) + v(s) * table(elec, vec![local(wg), v(torque) * (1.0 - local(u))])),
                        if_stmt(vec![(local(cost).lt(local(best)), vec![set_local(best, local(cost)), set_var(best_split, local(k)), set_var(best_gear, local(g))])], vec![]),
                    ],
                ),
            ],
        ),
        set_var(best_cost, local(best)),
    ];
    let alg = algorithm(&["best", "k", "g", "u", "wg", "cost"], body);
    let slots = SlotLayout::new().with_vars(0, [w, torque, s]);
    let compiled = compile_algorithm(&alg, &slots, &m.model).unwrap();
    assert_eq!(compiled.assigned, [best_split, best_gear, best_cost]);
    let tape = &compiled.tape;
    let mut ws = tape.workspace();
    let eval_table = |t: usize, a: f64, b: f64| m.model.tables[t].data.eval(&[a, b]);
    for (wv, tv, sv) in [(50.0, 40.0, 2.5), (120.0, 140.0, 1.0), (200.0, 10.0, 3.0), (10.0, 100.0, 0.2)] {
        let mut out = [0.0; 3];
        assert!(tape.eval(&[wv, tv, sv], &mut out, &mut ws).is_ok());
        let mut want = (f64::INFINITY, 0.0, 0.0);
        for kk in 0..=20 {
            let uu = kk as f64 / 20.0;
            for (gi, r) in ratios.iter().enumerate() {
                let cc = eval_table(0, wv * r, tv * uu) + sv * eval_table(1, wv * r, tv * (1.0 - uu));
                if cc < want.0 {
                    want = (cc, kk as f64, gi as f64 + 1.0);
                }
            }
        }
        assert_eq!(out, [want.1, want.2, want.0], "w = {wv}, T = {tv}, s = {sv}");
    }
}

#[test]
fn algorithm_when_and_reinit() {
    let mut m = ModelBuilder::new();
    let count = m.var("count");
    let x = m.var("x");
    let tick = f2(Builtin::Sample, c(0.0), c(0.5));
    let body = vec![when_stmt(vec![(tick.clone(), vec![set_var(count, pre(count) + 1.0)]), (v(x).gt(c(10.0)), vec![reinit_stmt(x, c(0.0)), set_var(count, c(0.0))])])];
    let slots = SlotLayout::new().with_vars(0, [count, x]).with_pres(2, [count]).with_sample(c(0.0).0, c(0.5).0, 3);
    let compiled = compile_algorithm(&algorithm(&[], body), &slots, &m.model).unwrap();
    assert_eq!((compiled.assigned.clone(), compiled.reinits.clone()), (vec![count], vec![x]));
    let (out, status) = run(&compiled.tape, &[7.0, 1.0, 4.0, 1.0]); // sample instant
    assert!(status.is_ok());
    assert_eq!(out, [5.0, 1.0]);
    let (out, _) = run(&compiled.tape, &[7.0, 1.0, 4.0, 0.0]); // nothing: count keeps pre(count)
    assert_eq!(out, [4.0, 1.0]);
    let (out, _) = run(&compiled.tape, &[7.0, 11.0, 4.0, 0.0]); // elsewhen branch
    assert_eq!(out, [0.0, 0.0]);
    let (out, _) = run(&compiled.tape, &[7.0, 11.0, 4.0, 1.0]); // first true branch only
    assert_eq!(out, [5.0, 11.0]);
}

// ---- Derivatives ----

/// Relative tolerance of forward-mode tangents against central finite differences.
const FD_TOLERANCE: f64 = 1e-6;

/// Checks the tangent of every output in every input direction at `inputs` against central
/// differences with step `1e-6 * max(1, |x|)`.
fn check_tangents(tape: &Tape, inputs: &[f64], what: &str) {
    let n_in = tape.n_inputs();
    let n_out = tape.n_outputs();
    let mut ws = tape.workspace();
    let mut jac = vec![0.0; n_in * n_out];
    let columns: Vec<u32> = (0..n_in as u32).collect();
    assert!(tape.jacobian(inputs, &columns, &mut jac, &mut ws).is_ok());
    for j in 0..n_in {
        let h = 1e-6 * inputs[j].abs().max(1.0);
        let mut at = |d: f64| {
            let mut p = inputs.to_vec();
            p[j] += d;
            let mut out = vec![0.0; n_out];
            let _ = tape.eval(&p, &mut out, &mut ws);
            out
        };
        let (plus, minus) = (at(h), at(-h));
        for k in 0..n_out {
            let fd = (plus[k] - minus[k]) / (2.0 * h);
            let ad = jac[j * n_out + k];
            let scale = fd.abs().max(ad.abs()).max(1.0);
            assert!((fd - ad).abs() <= FD_TOLERANCE * scale, "{what}: d out{k} / d in{j} at {inputs:?}: AD {ad}, FD {fd}");
        }
        // One tangent sweep with a unit seed gives the same column.
        let mut seeds = vec![0.0; n_in];
        seeds[j] = 1.0;
        let (mut out, mut tan) = (vec![0.0; n_out], vec![0.0; n_out]);
        assert!(tape.eval_with_tangent(inputs, &seeds, &mut out, &mut tan, &mut ws).is_ok());
        assert_eq!(tan, jac[j * n_out..(j + 1) * n_out]);
    }
    check_lanes(tape, inputs, what);
}

/// [`Tape::eval_with_tangents`] against [`Tape::eval_with_tangent`], lane by lane, bit for bit:
/// lane `l` seeds input `l mod n` with 1 and input `(l + 1) mod n` with -0.5 (mixed seeds, so
/// that the sums of the chain rule are exercised too).
fn check_lanes(tape: &Tape, inputs: &[f64], what: &str) {
    let (n_in, n_out) = (tape.n_inputs(), tape.n_outputs());
    if n_in == 0 {
        return;
    }
    let mut ws = tape.workspace();
    let mut seeds = vec![[0.0; LANES]; n_in];
    for l in 0..LANES {
        seeds[l % n_in][l] += 1.0;
        seeds[(l + 1) % n_in][l] -= 0.5;
    }
    let (mut values, mut lanes) = (vec![0.0; n_out], vec![[0.0; LANES]; n_out]);
    let status = tape.eval_with_tangents(inputs, &seeds, &mut values, &mut lanes, &mut ws);
    for l in 0..LANES {
        let one: Vec<f64> = seeds.iter().map(|s| s[l]).collect();
        let (mut out, mut tan) = (vec![0.0; n_out], vec![0.0; n_out]);
        assert_eq!(tape.eval_with_tangent(inputs, &one, &mut out, &mut tan, &mut ws), status, "{what}");
        for k in 0..n_out {
            assert_eq!(values[k].to_bits(), out[k].to_bits(), "{what}: value {k}");
            assert_eq!(lanes[k][l].to_bits(), tan[k].to_bits(), "{what}: lane {l} of output {k}: {} vs {}", lanes[k][l], tan[k]);
        }
    }
}

#[test]
fn tangents_of_every_operation_match_finite_differences() {
    let (mut m, x, y, slots) = xy();
    let t1 = m.table1d("eff", vec![0.0, 1.0, 3.0], vec![0.5, 0.9, 0.7]);
    let t2 = m.table2d("fuel", vec![0.0, 10.0], vec![0.0, 1.0, 2.0], vec![1.0, 2.0, 4.0, 3.0, 5.0, 9.0]);
    let unary = [
        Builtin::Sqrt,
        Builtin::Exp,
        Builtin::Log,
        Builtin::Log10,
        Builtin::Sin,
        Builtin::Cos,
        Builtin::Tan,
        Builtin::Asin,
        Builtin::Acos,
        Builtin::Atan,
        Builtin::Sinh,
        Builtin::Cosh,
        Builtin::Tanh,
        Builtin::Abs,
        Builtin::Sign,
        Builtin::Floor,
        Builtin::Ceil,
        Builtin::Integer,
        Builtin::NoEvent,
    ];
    let mut exprs: Vec<E> = unary.iter().map(|&b| f1(b, v(x))).collect();
    exprs.extend([
        v(x) + v(y),
        v(x) - v(y),
        v(x) * v(y),
        v(x) / v(y),
        v(x).pow(v(y)),
        v(x).powf(4.0),
        v(x).powf(-3.0),
        v(x).powf(0.8),
        -v(x),
        f2(Builtin::Atan2, v(x), v(y)),
        f2(Builtin::Min, v(x), v(y)),
        f2(Builtin::Max, v(x), v(y)),
        f2(Builtin::Mod, v(x), v(y)),
        f2(Builtin::Rem, v(x), v(y)),
        f2(Builtin::Smooth, c(1.0), v(x) * v(y)),
        v(x).lt(v(y)),
        if_(v(x).gt(v(y)), v(x) * v(x), v(y).powf(3.0)),
        select(vec![v(x), v(y) * 2.0, v(x) * v(y)], v(y) * 2.0 + 0.5),
        table(t1, vec![v(x) * 2.0]),
        table(t2, vec![v(x) * 5.0, v(y)]),
    ]);
    let tape = compile(&exprs, &slots, &m.model);
    // Points away from kinks (floor, abs, table breakpoints) and inside asin/acos's domain.
    for (p, q) in [(0.3, 0.7), (0.45, 1.3), (0.8, 0.55), (0.62, 0.35)] {
        check_tangents(&tape, &[p, q], "operations");
    }
    // One-sided conventions at the kinks: abs'(0) = 0, sign' = floor' = 0.
    let tape = compile(&[f1(Builtin::Abs, v(x)), f1(Builtin::Sign, v(x)), f1(Builtin::Floor, v(x)), v(x) * 0.0 + sqrt(v(y))], &slots, &m.model);
    let mut ws = tape.workspace();
    let mut jac = [0.0; 8];
    let _ = tape.jacobian(&[0.0, 0.0], &[0, 1], &mut jac, &mut ws);
    assert_eq!(jac[..3], [0.0, 0.0, 0.0]);
    assert!(jac[7].is_infinite(), "sqrt'(0) is infinite: {jac:?}");
}

#[test]
fn tangents_through_functions_and_loops() {
    let (mut m, x, y, slots) = xy();
    let newton = newton_sqrt(&mut m);
    let sum = sum_function(&mut m);
    // sum(n) is piecewise constant in n; newtonSqrt(x*y) differentiates through the iterations.
    let tape = compile(&[call(newton, vec![v(x) * v(y)]), call(sum, vec![v(x)]) * v(y)], &slots, &m.model);
    for (p, q) in [(2.5, 3.0), (7.2, 0.9)] {
        check_tangents(&tape, &[p, q], "functions");
        let mut ws = tape.workspace();
        let mut jac = [0.0; 4];
        assert!(tape.jacobian(&[p, q], &[0, 1], &mut jac, &mut ws).is_ok());
        let r = (p * q).sqrt();
        assert!((jac[0] - q / (2.0 * r)).abs() < 1e-12, "{jac:?}");
    }
}

#[test]
fn sparsity_pattern_from_the_tape() {
    let mut m = ModelBuilder::new();
    let xs = m.vars("x", 5);
    let slots = SlotLayout::new().with_vars(0, xs.iter().copied());
    let newton = newton_sqrt(&mut m);
    let t1 = m.table1d("eff", vec![0.0, 1.0, 3.0], vec![0.5, 0.9, 0.7]);
    let tape = compile(
        &[
            v(xs[0]) * v(xs[1]),
            if_(v(xs[4]).gt(c(0.0)), v(xs[2]), v(xs[3])),
            call(newton, vec![v(xs[3])]) + table(t1, vec![v(xs[1])]),
            select(vec![v(xs[0]), v(xs[2])], v(xs[4])),
            c(3.0),
        ],
        &slots,
        &m.model,
    );
    let deps: Vec<&[u32]> = (0..5).map(|k| tape.dependencies(k)).collect();
    // The `if` condition and the `Select` index choose, they do not flow into the value.
    assert_eq!(deps, [&[0, 1][..], &[2, 3], &[1, 3], &[0, 2], &[]]);
    assert!(tape.dependencies(99).is_empty());
    // The pattern covers every nonzero of the Jacobian.
    let mut ws = tape.workspace();
    let mut jac = [0.0; 25];
    let inputs = [0.4, 1.7, 2.2, 3.1, 0.5];
    assert!(tape.jacobian(&inputs, &[0, 1, 2, 3, 4], &mut jac, &mut ws).is_ok());
    for col in 0..5u32 {
        for out in 0..5u32 {
            if jac[(col * 5 + out) as usize] != 0.0 {
                assert!(tape.dependencies(out).contains(&col), "d out{out} / d in{col} is nonzero outside the pattern");
            }
        }
    }
}

#[test]
fn fused_arithmetic_keeps_values_and_tangents() {
    let mut m = ModelBuilder::new();
    let xs = m.vars("x", 3);
    let slots = SlotLayout::new().with_vars(0, xs.iter().copied());
    let (a, b, cc) = (|| v(xs[0]), || v(xs[1]), || v(xs[2]));
    // Each is a pair of adjacent arithmetic instructions with a single-use intermediate.
    let exprs = [cc() - a() * b(), cc() - a() / b(), cc() - (a() - b()), (a() - b()) * cc(), a() * b() * cc(), a() * b() / cc(), a() * b() + cc(), cc() + a() * b()];
    let (p, q, r) = (1.3, -0.7, 2.9);
    let want = [r - p * q, r - p / q, r - (p - q), (p - q) * r, p * q * r, p * q / r, p * q + r, r + p * q];
    for (e, want) in exprs.into_iter().zip(want) {
        let tape = compile(&[e], &slots, &m.model);
        assert_eq!(tape.ops().len(), 1, "the pair fuses:\n{tape}");
        assert_eq!(run(&tape, &[p, q, r]).0[0], want, "{tape}");
        check_tangents(&tape, &[p, q, r], "fused");
    }
    // A shared intermediate is not fused away.
    let tape = compile(&[v(xs[2]) - v(xs[0]) * v(xs[1]), v(xs[0]) * v(xs[1])], &slots, &m.model);
    assert_eq!(tape.ops().len(), 2);
}

#[test]
fn if_over_ready_registers_is_one_select_instruction() {
    let (m, x, y, slots) = xy();
    // `if x > 0 then y else x`: both branches are input registers; NaN compares false.
    let tape = compile(&[if_(v(x).gt(c(0.0)), v(y), v(x))], &slots, &m.model);
    assert_eq!(tape.ops().len(), 2, "a comparison and the select:\n{tape}");
    assert!(matches!(tape.ops()[1], Op::IfSelect { .. }), "{tape}");
    for (p, q, want) in [(1.0, 2.0, 2.0), (-1.0, 2.0, -1.0), (0.0, 2.0, 0.0), (f64::NAN, 2.0, f64::NAN)] {
        assert!(same(run(&tape, &[p, q]).0[0], want), "x = {p}");
    }
    // The tangent follows the branch taken: d/dx is 0 and d/dy 1 for x > 0, the reverse below.
    check_tangents(&tape, &[1.0, 2.0], "select, then");
    check_tangents(&tape, &[-1.0, 2.0], "select, else");
}

#[test]
fn branch_results_are_computed_in_place_and_dead_resets_dropped() {
    let (mut m, x, y, slots) = xy();
    // A branch computing its value writes the `if`'s register directly (no copy after it).
    let tape = compile(&[if_(v(x).gt(c(0.0)), v(x) * v(y), v(x) / v(y))], &slots, &m.model);
    assert!(!tape.ops().iter().any(|op| matches!(op, Op::Copy { .. })), "{tape}");
    assert_eq!(run(&tape, &[3.0, 2.0]).0[0], 6.0);
    assert_eq!(run(&tape, &[-3.0, 2.0]).0[0], -1.5);
    check_tangents(&tape, &[3.0, 2.0], "branch in place, then");
    check_tangents(&tape, &[-3.0, 2.0], "branch in place, else");
    // An inlined function resets its output to zero, then assigns it: the reset is dead and
    // the assignment lands in the computing instruction, so no copy is left.
    let f = m.function("square_plus", &["u", "w"], &["r"], &[], vec![set_local(2, local(0) * local(0) + local(1))]);
    let tape = compile(&[call(f, vec![v(x), v(y)])], &slots, &m.model);
    assert!(!tape.ops().iter().any(|op| matches!(op, Op::Copy { .. })), "{tape}");
    assert_eq!(run(&tape, &[3.0, 0.5]).0[0], 9.5);
    check_tangents(&tape, &[3.0, 0.5], "inlined function");
}
