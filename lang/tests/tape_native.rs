//! Native code of tapes (`tape/native.rs`) against the interpreter, bit for bit (a NaN's sign
//! and payload aside, see [`same`]): every
//! operation and built-in (NaN, infinities and signed zeros included), branches both ways,
//! loops, the loop limit, failed assertions, `Select` out of range, tables, random expressions,
//! and the PHV model's equations; values and the `LANES` tangent pass. The interpreter is the reference: it is tested against Rust's
//! `f64` and Modelica's definitions in `tests/tape.rs`.
#![cfg(feature = "jit")]

#[path = "tape_support/mod.rs"]
mod support;

use hyb_lang::flat::{BinaryOp, Builtin, Expr, VarId};
use hyb_lang::flatten::{flatten_file, FrontendOptions};
use hyb_lang::source::SourceMap;
use hyb_lang::tape::{compile_algorithm, compile_residuals, EvalStatus, Op, SlotLayout, Tape, LANES, LOOP_LIMIT};
use proptest::prelude::*;
use std::path::Path;
use support::*;

/// The same number bit for bit, or NaN on both sides: the sign and payload of a NaN are not
/// specified (x86 passes on the first operand's NaN, and the two sides may order the operands
/// of a commutative operation differently), so they are no result.
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Evaluates `tape` at `inputs` interpreted and natively, asserts that the outputs are the
/// same ([`same`]) and the statuses are equal, and returns them.
fn check(tape: &Tape, inputs: &[f64]) -> (Vec<f64>, EvalStatus) {
    assert!(tape.compile_native(), "no native code for\n{tape}");
    let mut ws = tape.workspace();
    let mut interpreted = vec![f64::NAN; tape.n_outputs()];
    let mut native = vec![-1.5; tape.n_outputs()];
    let s1 = tape.eval_interpreted(inputs, &mut interpreted, &mut ws);
    let s2 = tape.eval(inputs, &mut native, &mut ws);
    for (k, (a, b)) in interpreted.iter().zip(&native).enumerate() {
        assert!(same(*a, *b), "output {k} at {inputs:?}: interpreted {a:?}, native {b:?}\n{tape}");
    }
    assert_eq!(s1, s2, "statuses at {inputs:?}");
    check_tangents(tape, inputs);
    (native, s2)
}

/// The same for the `LANES` tangent pass, with seeds mixing zero lanes (which skip derivative
/// calls), unit directions, all-zero inputs and a few odd values.
fn check_tangents(tape: &Tape, inputs: &[f64]) {
    assert!(tape.compile_native_tangents(), "no native tangent code for\n{tape}");
    let seeds: Vec<[f64; LANES]> = (0..tape.n_inputs())
        .map(|i| {
            std::array::from_fn(|l| match (i + 2 * l) % 5 {
                0 | 3 => 0.0,
                1 => 1.0,
                2 => -0.75 * (l as f64 + 1.0),
                _ => if l == 7 { f64::INFINITY } else { 1e-3 },
            })
        })
        .collect();
    let mut ws = tape.workspace();
    let n = tape.n_outputs();
    let (mut v1, mut v2) = (vec![f64::NAN; n], vec![-1.5; n]);
    let (mut t1, mut t2) = (vec![[f64::NAN; LANES]; n], vec![[-1.5; LANES]; n]);
    let s1 = tape.eval_with_tangents_interpreted(inputs, &seeds, &mut v1, &mut t1, &mut ws);
    let s2 = tape.eval_with_tangents(inputs, &seeds, &mut v2, &mut t2, &mut ws);
    assert_eq!(s1, s2, "tangent statuses at {inputs:?}");
    for k in 0..n {
        assert!(same(v1[k], v2[k]), "output {k} of the tangent pass at {inputs:?}: {} vs {}", v1[k], v2[k]);
        for l in 0..LANES {
            let (a, b) = (t1[k][l], t2[k][l]);
            assert!(same(a, b), "tangent {k} lane {l} at {inputs:?}: interpreted {a:?}, native {b:?}\n{tape}");
        }
    }
}

/// Signs, zeros, integers, halves, and the IEEE specials.
const POINTS: [f64; 16] = [-2.5, -1.0, -0.5, -0.0, 0.0, 0.3, 0.5, 1.0, 1.7, 2.0, 3.25, 1e300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 5e-324];

#[test]
fn every_unary_builtin_matches_the_interpreter() {
    let (m, x, y, slots) = xy();
    use Builtin::*;
    let builtins = [Sqrt, Exp, Log, Log10, Sin, Cos, Tan, Asin, Acos, Atan, Sinh, Cosh, Tanh, Abs, Sign, Floor, Ceil, Integer, NoEvent];
    for b in builtins {
        let tape = compile(&[f1(b, v(x))], &slots, &m.model);
        for p in POINTS {
            let _ = check(&tape, &[p, 0.0]);
        }
    }
    // `neg` and `not`, and `not` of a comparison.
    let tape = compile(&[-v(x), v(x).not(), v(x).gt(v(y)).not()], &slots, &m.model);
    for p in POINTS {
        for q in [0.0, 1.0, f64::NAN] {
            let _ = check(&tape, &[p, q]);
        }
    }
}

#[test]
fn every_binary_operation_matches_the_interpreter() {
    let (m, x, y, slots) = xy();
    let cases = [
        v(x) + v(y),
        v(x) - v(y),
        v(x) * v(y),
        v(x) / v(y),
        v(x).pow(v(y)),
        v(x).lt(v(y)),
        v(x).le(v(y)),
        v(x).gt(v(y)),
        v(x).ge(v(y)),
        bin(BinaryOp::Eq, v(x), v(y)),
        bin(BinaryOp::Ne, v(x), v(y)),
        v(x).and(v(y)),
        v(x).or(v(y)),
        f2(Builtin::Atan2, v(x), v(y)),
        f2(Builtin::Min, v(x), v(y)),
        f2(Builtin::Max, v(x), v(y)),
        f2(Builtin::Mod, v(x), v(y)),
        f2(Builtin::Rem, v(x), v(y)),
        // The fused pairs: c - a * b, c - a / b, c - (a - b), (a - b) * c, a * b * c, a * b / c, a * b + c.
        (v(y) + 1.0) - v(x) * v(y),
        (v(y) + 1.0) - v(x) / v(y),
        (v(y) + 1.0) - (v(x) - v(y)),
        (v(x) - v(y)) * (v(y) + 1.0),
        v(x) * v(y) * (v(y) + 1.0),
        v(x) * v(y) / (v(y) + 1.0),
        v(x) * v(y) + (v(y) + 1.0),
    ];
    for e in cases {
        let tape = compile(std::slice::from_ref(&e), &slots, &m.model);
        for p in POINTS {
            for q in POINTS {
                let _ = check(&tape, &[p, q]);
            }
        }
    }
    // Integer powers (the inline products and the library loop) and real ones.
    for n in [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 0.5, 0.8] {
        let tape = compile(&[v(x).powf(n)], &slots, &m.model);
        for p in POINTS {
            let _ = check(&tape, &[p, 0.0]);
        }
    }
    let fused = compile(&[(v(y) + 1.0) - v(x) * v(y)], &slots, &m.model);
    assert!(fused.ops().iter().any(|op| op.fusion().is_some()), "{fused}");
    let powi = compile(&[v(x).powf(5.0)], &slots, &m.model);
    assert!(powi.ops().iter().any(|op| matches!(op, Op::PowI { n: 5, .. })), "{powi}");
}

#[test]
fn branches_are_taken_both_ways() {
    let (m, x, y, slots) = xy();
    // An `if` over computed branches (jumps) and one over ready registers (one select).
    let jumps = if_(v(x).gt(c(0.0)), exp(v(y)) * 2.0, sqrt(v(y)) - 1.0);
    let ready = if_(v(x).lt(v(y)), v(x), v(y));
    let nested = if_(v(x).gt(c(1.0)), if_(v(y).gt(c(1.0)), v(x) * v(y), v(x) / v(y)), if_(v(y).lt(c(0.0)), -v(y), v(y) + 3.0));
    let tape = compile(&[jumps, ready, nested], &slots, &m.model);
    assert!(tape.ops().iter().any(|op| matches!(op, Op::JumpIfFalse { .. })), "{tape}");
    assert!(tape.ops().iter().any(|op| matches!(op, Op::IfSelect { .. })), "{tape}");
    for p in POINTS {
        for q in POINTS {
            let _ = check(&tape, &[p, q]);
        }
    }
}

#[test]
fn select_in_and_out_of_range() {
    let (m, x, y, slots) = xy();
    let tape = compile(&[select(vec![c(10.0), c(20.0), v(y), v(y) * 2.0], v(x))], &slots, &m.model);
    assert!(tape.ops().iter().any(|op| matches!(op, Op::Select { .. })), "{tape}");
    for index in [1.0, 2.0, 2.4, 2.5, 2.6, 3.0, 4.0, 4.49, 0.0, 0.49, -5.0, 4.6, 1e300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let (out, status) = check(&tape, &[index, 30.0]);
        let in_range = (0.5..4.5).contains(&index);
        assert_eq!(status.select_out_of_range(), !in_range, "index {index}: {out:?}");
    }
}

#[test]
fn tables_match_the_interpreter() {
    let (mut m, x, y, slots) = xy();
    let t1 = m.table1d("eff", vec![0.0, 1.0, 3.0], vec![0.5, 0.9, 0.7]);
    let t2 = m.table2d("fuel", vec![0.0, 10.0], vec![0.0, 1.0, 2.0], vec![1.0, 2.0, 4.0, 3.0, 5.0, 9.0]);
    let tape = compile(&[table(t1, vec![v(x)]), table(t2, vec![v(x) * 4.0, v(y)]), table(t1, vec![v(y)]) + table(t2, vec![v(y), v(x)])], &slots, &m.model);
    for p in POINTS {
        for q in POINTS {
            let _ = check(&tape, &[p, q]);
        }
    }
}

#[test]
fn loops_loop_limit_and_zero_step() {
    let (mut m, x, y, slots) = xy();
    // sum(n) = 1 + ... + n by a `for` loop; Newton's square root by a `while` loop; a countdown
    // with a negative step, `break` and `return`.
    let sum = m.function("sum", &["n"], &["s"], &["k"], vec![set_local(1, c(0.0)), for_stmt(2, c(1.0), c(1.0), local(0), vec![set_local(1, local(1) + local(2))])]);
    let newton = m.function(
        "newtonSqrt",
        &["a"],
        &["r"],
        &["dx"],
        vec![
            set_local(1, f2(Builtin::Max, local(0), c(1.0))),
            set_local(2, c(1.0)),
            while_stmt(f1(Builtin::Abs, local(2)).gt(c(1e-14) * local(1)), vec![set_local(2, (local(1) * local(1) - local(0)) / (2.0 * local(1))), set_local(1, local(1) - local(2))]),
        ],
    );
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
    let stepped = m.function("stepped", &["step"], &["r"], &["k"], vec![for_stmt(2, c(1.0), local(0), c(3.0), vec![set_local(1, local(1) + 1.0)])]);
    let tape = compile(&[call(sum, vec![v(x)]), call(newton, vec![v(y)]), call(countdown, vec![v(x)]), call(stepped, vec![v(y)])], &slots, &m.model);
    for n in [0.0, 1.0, 5.0, 10.0, 100.0, -3.0, f64::NAN] {
        for a in [0.25, 2.0, 9.0, 12345.0, 0.5, -1.0, 0.0, f64::NAN, f64::INFINITY] {
            let (out, status) = check(&tape, &[n, a]);
            if n == 5.0 && a == 2.0 {
                // Closed forms: 1 + ... + 5 = 15; the for loop 1:2:3 runs twice.
                assert_eq!((out[0], out[3], status.is_ok()), (15.0, 2.0, true));
            }
            if a == 0.0 || a.is_nan() || a.is_infinite() {
                assert!(status.zero_step(), "step {a}");
            }
        }
    }
    // A loop that never ends is stopped after LOOP_LIMIT iterations, natively as interpreted.
    let spin = m.function("spin", &["u"], &["r"], &[], vec![while_stmt(c(1.0).gt(c(0.0)), vec![set_local(1, local(1) + 1.0)])]);
    let tape = compile(&[call(spin, vec![v(x)])], &slots, &m.model);
    let (out, status) = check(&tape, &[0.0, 0.0]);
    assert_eq!((out[0], status.loop_limit()), (LOOP_LIMIT as f64, true));
}

#[test]
fn failed_asserts_keep_the_first_message() {
    let mut m = ModelBuilder::new();
    let x = m.var("x");
    let y = m.var("y");
    let body = vec![assert_stmt(v(x).gt(c(0.0)), "x must be positive"), set_var(y, v(x) * 2.0), assert_stmt(v(x).lt(c(10.0)), "x must be below 10"), assert_stmt(v(x).gt(c(-5.0)), "x above -5")];
    let slots = SlotLayout::new().with_vars(0, [x, y]);
    let compiled = compile_algorithm(&algorithm(&[], body), &slots, &m.model).unwrap();
    let tape = &compiled.tape;
    let message = |s: EvalStatus| s.failed_assert().map(|k| tape.messages()[k].as_str());
    assert_eq!(message(check(tape, &[1.0, 0.0]).1), None);
    assert_eq!(message(check(tape, &[-1.0, 0.0]).1), Some("x must be positive"));
    assert_eq!(message(check(tape, &[-7.0, 0.0]).1), Some("x must be positive"));
    assert_eq!(message(check(tape, &[12.0, 0.0]).1), Some("x must be below 10"));
    assert_eq!(message(check(tape, &[f64::NAN, 0.0]).1), Some("x must be positive"));
}

/// Random expressions over `x`, `y`, `z` (slots 0 to 2) with every operation, defined or not
/// where they are evaluated (NaN and infinities are compared bit for bit too); in the manner of
/// `structure_diff.rs`'s `arb_expr`.
fn arb_expr() -> impl Strategy<Value = E> {
    let leaf = prop_oneof![(0u32..3).prop_map(|i| v(VarId(i))), (-3.0f64..3.0).prop_map(c), prop_oneof![Just(0.0), Just(1.0), Just(2.0), Just(-0.5)].prop_map(c)];
    leaf.prop_recursive(5, 48, 3, |inner| {
        let unary = prop_oneof![
            Just(Builtin::Sqrt),
            Just(Builtin::Exp),
            Just(Builtin::Log),
            Just(Builtin::Sin),
            Just(Builtin::Tanh),
            Just(Builtin::Abs),
            Just(Builtin::Sign),
            Just(Builtin::Floor),
            Just(Builtin::Ceil)
        ];
        let binary = prop_oneof![Just(Builtin::Min), Just(Builtin::Max), Just(Builtin::Atan2), Just(Builtin::Mod), Just(Builtin::Rem)];
        let op = prop_oneof![
            Just(BinaryOp::Add),
            Just(BinaryOp::Sub),
            Just(BinaryOp::Mul),
            Just(BinaryOp::Div),
            Just(BinaryOp::Pow),
            Just(BinaryOp::Lt),
            Just(BinaryOp::Ge),
            Just(BinaryOp::Eq),
            Just(BinaryOp::And),
            Just(BinaryOp::Or)
        ];
        prop_oneof![
            4 => (op, inner.clone(), inner.clone()).prop_map(|(o, a, b)| bin(o, a, b)),
            2 => (unary, inner.clone()).prop_map(|(f, a)| f1(f, a)),
            1 => (binary, inner.clone(), inner.clone()).prop_map(|(f, a, b)| f2(f, a, b)),
            1 => inner.clone().prop_map(|a| -a),
            1 => (inner.clone(), prop_oneof![Just(2.0), Just(3.0), Just(4.0), Just(-1.0), Just(-2.0), Just(5.0)]).prop_map(|(a, n)| a.powf(n)),
            2 => (inner.clone(), inner.clone(), inner.clone()).prop_map(|(a, b, d)| if_(a.gt(c(0.5)), b, d)),
            1 => (inner.clone(), inner.clone(), inner.clone()).prop_map(|(a, b, d)| select(vec![b, d, c(7.0)], a)),
        ]
    })
}

fn arb_point() -> impl Strategy<Value = f64> {
    prop_oneof![4 => -4.0f64..4.0, 1 => proptest::sample::select(POINTS.to_vec())]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn random_expressions_native_equals_interpreted(exprs in proptest::collection::vec(arb_expr(), 1..4), points in proptest::collection::vec((arb_point(), arb_point(), arb_point()), 1..5)) {
        let mut m = ModelBuilder::new();
        let vars = m.vars("x", 3);
        let slots = SlotLayout::new().with_vars(0, vars);
        let tape = compile(&exprs, &slots, &m.model);
        for (x, y, z) in points {
            let _ = check(&tape, &[x, y, z]);
        }
    }
}

/// The flat equations of the PHV model (`models/phv.hyb`, the main study) as one residual tape
/// over every variable, derivative and `pre` value, with the time: native and interpreted agree
/// at the start values and at perturbed points.
#[test]
fn phv_residual_tape_native_equals_interpreted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let options = FrontendOptions { library_paths: vec![root.join("library"), root.join("models")], model: None };
    let mut sources = SourceMap::new();
    let model = flatten_file(&mut sources, &root.join("models/phv.hyb"), &options).unwrap_or_else(|_| panic!("phv flattens"));
    let n = model.variables.len() as u32;
    let ids = || (0..n).map(VarId);
    let slots = SlotLayout::new().with_vars(0, ids()).with_ders(n, ids()).with_pres(2 * n, ids()).with_time(3 * n).with_initial(3 * n + 1);
    let tape = compile_residuals(&model.equations, &slots, &model).unwrap_or_else(|e| panic!("phv equations compile: {e}"));
    assert!(tape.ops().len() > 500, "a large tape: {} instructions", tape.ops().len());
    let starts: Vec<f64> = model.variables.iter().map(|v| v.start.as_ref().and_then(|s| if let Expr::Const(c) = s { Some(*c) } else { None }).unwrap_or(1.0)).collect();
    let mut inputs = vec![0.0; tape.n_inputs().max(3 * n as usize + 2)];
    for k in 0..4 {
        for (i, s) in starts.iter().enumerate() {
            let wobble = 1.0 + 0.1 * ((i * 7 + k * 13) % 11) as f64 - 0.5;
            inputs[i] = s * wobble;
            inputs[n as usize + i] = 0.01 * (i % 5) as f64 - 0.02 * k as f64;
            inputs[2 * n as usize + i] = *s;
        }
        inputs[3 * n as usize] = 10.0 * k as f64;
        inputs[3 * n as usize + 1] = if k == 0 { 1.0 } else { 0.0 };
        let _ = check(&tape, &inputs);
    }
}

/// Clones share the native code and may run it from several threads at once.
#[test]
fn clones_run_native_code_from_threads() {
    let (m, x, y, slots) = xy();
    let tape = compile(&[exp(v(x)) * v(y) - sqrt(v(y)), f2(Builtin::Min, v(x), v(y))], &slots, &m.model);
    assert!(tape.compile_native());
    std::thread::scope(|s| {
        for k in 0..4 {
            let tape = tape.clone();
            s.spawn(move || {
                for i in 0..200 {
                    let p = (k * 200 + i) as f64 * 0.01;
                    let (out, _) = check(&tape, &[p, 2.0 - p]);
                    assert_eq!(out[1], f64::min(p, 2.0 - p));
                }
            });
        }
    });
}
