//! Derivative functions: index reduction differentiates calls of user functions whose bodies
//! have `if`, `for` and `while` through generated functions (`f.der`, `f.der.der`). Each
//! generated derivative is checked against central finite differences of the function it
//! differentiates, evaluated by the tape, at points on every branch.

use hyb_lang::diagnostic::ErrorCode;
use hyb_lang::flat::{Expr, FlatModel, FunctionId, VarId};
use hyb_lang::flatten::{flatten_source, FrontendOptions};
use hyb_lang::source::SourceMap;
use hyb_lang::structure::{analyze, diagnostic_summary, diff::DerivedSymbols, Structure};
use hyb_lang::tape::{compile_outputs, SlotLayout};

fn flatten(text: &str, top: &str) -> FlatModel {
    let mut sources = SourceMap::new();
    let options = FrontendOptions { library_paths: Vec::new(), model: Some(top.to_string()) };
    match flatten_source(&mut sources, "test.hyb", text, &options) {
        Ok(m) => m,
        Err(d) => panic!("{d:?}"),
    }
}

/// Values of the calls `f(x, rest..)` for each `x`, by the tape over the model extended by the
/// structure's generated functions.
fn call_values(model: &FlatModel, symbols: &DerivedSymbols, f: FunctionId, xs: &[f64], rest: &[f64]) -> Vec<f64> {
    let compiled = symbols.compilation_model(model).unwrap_or_else(|| model.clone());
    // The first model variable's slot carries x; the other arguments are constants.
    let x = VarId(0);
    let args: Vec<Expr> = std::iter::once(Expr::Var(x)).chain(rest.iter().map(|r| Expr::Const(*r))).collect();
    let slots = SlotLayout::new().with_vars(0, [x]);
    let tape = compile_outputs(&[Expr::Call(f, args)], &slots, &compiled).expect("tape");
    let mut ws = tape.workspace();
    xs.iter()
        .map(|&value| {
            let mut out = [0.0];
            let status = tape.eval(&[value], &mut out, &mut ws);
            assert!(status.is_ok(), "evaluation at {value}: {status:?}");
            out[0]
        })
        .collect()
}

/// `d/dx f(x, rest)` by central differences with step `h` (error O(h^2) on each smooth piece).
fn central_differences(model: &FlatModel, symbols: &DerivedSymbols, f: FunctionId, xs: &[f64], rest: &[f64], h: f64) -> Vec<f64> {
    let plus: Vec<f64> = xs.iter().map(|x| x + h).collect();
    let minus: Vec<f64> = xs.iter().map(|x| x - h).collect();
    let (p, m) = (call_values(model, symbols, f, &plus, rest), call_values(model, symbols, f, &minus, rest));
    p.iter().zip(&m).map(|(p, m)| (p - m) / (2.0 * h)).collect()
}

fn derivative_named(structure: &Structure, model: &FlatModel, name: &str) -> FunctionId {
    (0..model.functions.len() + structure.symbols.derivative_functions.len())
        .map(|i| FunctionId(i as u32))
        .find(|f| structure.symbols.function(model, *f).is_some_and(|x| x.name == name))
        .unwrap_or_else(|| panic!("no function `{name}`"))
}

fn assert_close(what: &str, xs: &[f64], got: &[f64], want: &[f64], rtol: f64) {
    for ((x, g), w) in xs.iter().zip(got).zip(want) {
        assert!((g - w).abs() <= rtol * w.abs().max(1.0), "{what} at x = {x}: {g} vs {w}");
    }
}

const BRANCHES: &str = r#"
function shape
  input x: Real;
  input a: Real;
  output y: Real;
algorithm
  if x < 0 then
    y := a * sin(x);
  elseif x < 1 then
    local t: Real := x * x;
    y := a * t * exp(x);
  else
    y := a * exp(1) + log(x) * x;
  end if;
end shape;

model Branches
  s: Real(start = -1, fixed = true);
  y: Real;
  v: Real;
equation
  der(s) = 1;
  der(y) = v;
  y = shape(s, 2);
end Branches;
"#;

/// `y = shape(s, 2)` ties the state y to the state s (index 2): the differentiated constraint
/// calls the generated `shape.der(s, 2, der(s), 0)`. Its values at points of the three
/// branches agree with central differences of `shape` (h = 1e-6: truncation ~1e-12 times the
/// third derivative, rounding ~1e-10), and so does `shape.der.der` with those of `shape.der`.
#[test]
fn derivative_function_of_an_if_body_matches_finite_differences() {
    let model = flatten(BRANCHES, "Branches");
    let structure = analyze(&model).unwrap_or_else(|e| panic!("{}", diagnostic_summary(&e[0])));
    structure.verify().unwrap();
    assert_eq!(structure.index, 2);
    let shape = FunctionId(0);
    let der = derivative_named(&structure, &model, "shape.der");
    let xs = [-2.0, -0.5, 0.25, 0.75, 1.5, 3.0];
    // d/dx shape(x, 2): the tangent of x is 1, that of a is 0.
    let got = call_values(&model, &structure.symbols, der, &xs, &[2.0, 1.0, 0.0]);
    let fd = central_differences(&model, &structure.symbols, shape, &xs, &[2.0], 1e-6);
    assert_close("shape.der", &xs, &got, &fd, 1e-7);
    // Closed form on each branch, to rule out an error shared by both evaluations.
    let exact: Vec<f64> = xs
        .iter()
        .map(|&x: &f64| if x < 0.0 { 2.0 * x.cos() } else if x < 1.0 { 2.0 * (2.0 * x + x * x) * x.exp() } else { x.ln() + 1.0 })
        .collect();
    assert_close("shape.der", &xs, &got, &exact, 1e-12);
    // Along the second input: d/da shape(x, a) is shape(x, 1) minus the a-free term.
    let by_a = call_values(&model, &structure.symbols, der, &xs, &[2.0, 0.0, 1.0]);
    let want_a: Vec<f64> = xs.iter().map(|&x: &f64| if x < 0.0 { x.sin() } else if x < 1.0 { x * x * x.exp() } else { 1f64.exp() }).collect();
    assert_close("shape.der along a", &xs, &by_a, &want_a, 1e-12);

    // The second derivative: shape.der.der(x, a, dx, da, ddx, dda) with dx = 1 and ddx = 0 is
    // d2/dx2 shape; compare with central differences of shape.der(x, 2, 1, 0).
    let mut symbols = structure.symbols.clone();
    let der2 = symbols.derivative_function(&model, der).unwrap();
    assert_eq!(symbols.function(&model, der2).unwrap().name, "shape.der.der");
    let got2 = call_values(&model, &symbols, der2, &xs, &[2.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    let fd2 = central_differences(&model, &symbols, der, &xs, &[2.0, 1.0, 0.0], 1e-6);
    assert_close("shape.der.der", &xs, &got2, &fd2, 1e-7);
}

const LOOPS: &str = r#"
function powerSum
  input x: Real;
  input n: Integer;
  output y: Real;
algorithm
  y := 0;
  local k: Integer := 1;
  local p: Real := 1;
  while k <= n loop
    p := p * x;
    y := y + p / k;
    k := k + 1;
  end while;
end powerSum;

function horner
  input x: Real;
  output y: Real;
algorithm
  y := powerSum(x, 3);
  for k in 1:4 loop
    y := y * x + k;
  end for;
end horner;

model Loops
  s: Real(start = 0, fixed = true);
  y: Real;
  v: Real;
equation
  der(s) = 1;
  der(y) = v;
  y = horner(s);
end Loops;
"#;

/// A `for` loop around a call of a function with a `while` loop: `horner.der` calls
/// `powerSum.der`. powerSum(x, 3) = x + x^2/2 + x^3/3 has the derivative 1 + x + x^2
/// (closed form); horner's derivative is checked against central differences.
#[test]
fn derivative_functions_of_loops_match_finite_differences() {
    let model = flatten(LOOPS, "Loops");
    let structure = analyze(&model).unwrap_or_else(|e| panic!("{}", diagnostic_summary(&e[0])));
    structure.verify().unwrap();
    let horner = derivative_named(&structure, &model, "horner");
    let der = derivative_named(&structure, &model, "horner.der");
    let power_der = derivative_named(&structure, &model, "powerSum.der");
    let xs = [-1.5, -0.3, 0.0, 0.6, 2.0];
    let got = call_values(&model, &structure.symbols, power_der, &xs, &[3.0, 1.0, 0.0]);
    let exact: Vec<f64> = xs.iter().map(|x| 1.0 + x + x * x).collect();
    assert_close("powerSum.der", &xs, &got, &exact, 1e-13);
    let got = call_values(&model, &structure.symbols, der, &xs, &[1.0]);
    let fd = central_differences(&model, &structure.symbols, horner, &xs, &[], 1e-6);
    assert_close("horner.der", &xs, &got, &fd, 1e-7);
}

/// A statement without a derivative (`when` in a function body, which the front end does not
/// produce but a flat model may hold) is E0507 naming the function, with a label at the
/// statement as well as the one at the differentiated equation.
#[test]
fn a_statement_without_derivative_is_an_error_at_its_span() {
    use hyb_lang::flat::{Function, LocalId, Statement, Target};
    use hyb_lang::source::{FileId, Span};
    let mut model = flatten(BRANCHES, "Branches");
    let when_span = Span::new(FileId(0), 40, 60);
    let f: &mut Function = &mut model.functions[0];
    f.body = vec![Statement::When {
        branches: vec![(Expr::Bool(true), vec![Statement::Assign { target: Target::Local(LocalId(2)), value: Expr::Local(LocalId(0)), span: when_span }])],
        span: when_span,
    }];
    f.locals.truncate(3);
    let errors = analyze(&model).unwrap_err();
    assert_eq!(errors[0].code, ErrorCode::NotDifferentiable);
    let text = diagnostic_summary(&errors[0]);
    assert!(errors[0].message.contains("user function `shape` cannot be differentiated: a `when` statement has no derivative"), "{text}");
    let label = errors[0].labels.iter().find(|l| !l.primary).expect("a label at the statement");
    assert_eq!((label.span.start, label.span.end), (40, 60), "{text}");
    assert!(errors[0].labels[0].primary && errors[0].labels[0].message.contains("higher-index"), "{text}");
}
