//! Initial algorithms in the compiled problem: assigned states become initial equations, assigned
//! discrete variables start at the assigned value, and the conflicts are errors at their spans.

use hyb_lang::diagnostic::{Diagnostic, ErrorCode};
use hyb_lang::flatten::{flatten_source, FrontendOptions};
use hyb_lang::problem::CompiledProblem;
use hyb_lang::source::SourceMap;
use hyb_lang::structure::{analyze, diagnostic_summary};

/// Compiles `text`; the compiled problem, or the diagnostics with `line:col` of each label
/// (primary first) next to the sources.
fn compile(text: &str) -> (SourceMap, Result<CompiledProblem, Vec<Diagnostic>>) {
    let mut sources = SourceMap::new();
    let options = FrontendOptions { library_paths: Vec::new(), model: None };
    let model = flatten_source(&mut sources, "test.hyb", text, &options).unwrap_or_else(|d| panic!("{d:?}"));
    let structure = analyze(&model).unwrap_or_else(|d| panic!("{}", diagnostic_summary(&d[0])));
    let problem = CompiledProblem::new(&model, &structure, &[]);
    (sources, problem)
}

/// `(primary?, line:col)` of each label.
fn places(sources: &SourceMap, d: &Diagnostic) -> Vec<(bool, String)> {
    d.labels
        .iter()
        .map(|l| {
            let (line, col) = sources.get(l.span.file).line_col(l.span.start as usize);
            (l.primary, format!("{line}:{col}"))
        })
        .collect()
}

const LOOP: &str = "model M
  parameter N: Integer = 10;
  x: Real(start = 1);
  v: Real(start = 0, fixed = true);
  discrete n: Integer(start = 0);
equation
  der(x) = v;
  der(v) = -x;
  when sample(1, 1) then
    n = pre(n) + 1;
  end when;
initial algorithm
  x := 0;
  for k in 1:N loop
    x := x + k * k;
  end for;
  n := integer(x / 100);
end M;
";

/// The loop gives x(0) = N (N + 1) (2 N + 1) / 6 = 385 (closed form): the initial residual is
/// `x - 385`, zero at x = 385 and -384 at the start guess 1; n starts at integer(3.85) = 3.
#[test]
fn an_initial_algorithm_gives_initial_equations_and_discrete_values() {
    let (_, problem) = compile(LOOP);
    let mut p = problem.unwrap_or_else(|d| panic!("{}", diagnostic_summary(&d[0])));
    assert_eq!(p.n_initial_equations(), 1);
    let x = p.z_names().iter().position(|n| n == "x").unwrap();
    let mut z = p.start_values().to_vec();
    let zp = vec![0.0; z.len()];
    let mut res = [f64::NAN];
    assert!(p.initial_residual(0.0, &z, &zp, &mut res));
    assert_eq!(res[0], 1.0 - 385.0);
    z[x] = 385.0;
    assert!(p.initial_residual(0.0, &z, &zp, &mut res));
    assert_eq!(res[0], 0.0);
    let n: Vec<(String, f64)> = p.discrete_values().map(|(k, v)| (k.to_string(), v)).collect();
    assert_eq!(n, [("n".to_string(), 3.0)]);
}

/// A state with `fixed = true` that an initial algorithm assigns has two initial conditions:
/// E0505 at the assignment (line 6), with the declaration (line 2) as context.
#[test]
fn a_fixed_state_assigned_by_an_initial_algorithm_is_an_error_at_the_assignment() {
    let text = "model M
  x: Real(start = 1, fixed = true);
equation
  der(x) = -x;
initial algorithm
  x := 2;
end M;
";
    let (sources, problem) = compile(text);
    let errors = problem.err().expect("an error");
    assert_eq!(errors.len(), 1, "{}", diagnostic_summary(&errors[0]));
    assert_eq!(errors[0].code, ErrorCode::ConflictingStart);
    assert_eq!(errors[0].message, "`x` has `fixed = true` and is assigned by an initial algorithm: two initial conditions");
    assert_eq!(places(&sources, &errors[0]), [(true, "6:3".to_string()), (false, "2:3".to_string())]);
}

/// A state both alone on one side of an initial equation and assigned by an initial algorithm:
/// E0505 at the initial equation (line 6), with the assignment (line 8) as context.
#[test]
fn a_state_of_an_initial_equation_and_an_initial_algorithm_is_an_error_at_the_equation() {
    let text = "model M
  x: Real(start = 1);
equation
  der(x) = -x;
initial equation
  x = 3;
initial algorithm
  x := 2;
end M;
";
    let (sources, problem) = compile(text);
    let errors = problem.err().expect("an error");
    assert_eq!(errors.len(), 1, "{}", diagnostic_summary(&errors[0]));
    assert_eq!(errors[0].code, ErrorCode::ConflictingStart);
    assert_eq!(errors[0].message, "`x` is determined by an initial equation and assigned by an initial algorithm");
    assert_eq!(places(&sources, &errors[0]), [(true, "6:3".to_string()), (false, "8:3".to_string())]);
}

/// Reading an algebraic variable (solved by the initialization, after the algorithm ran) is
/// refused at the statement (line 8), with the declaration as context. (Assigning a parameter
/// is refused by the front end already.)
#[test]
fn reading_an_unknown_of_the_initialization_is_refused_at_the_statement() {
    let text = "model M
  x: Real(start = 1);
  y: Real;
equation
  der(x) = -x;
  y = 2 * x;
initial algorithm
  x := y;
end M;
";
    let (sources, problem) = compile(text);
    let errors = problem.err().expect("errors");
    assert_eq!(errors.len(), 1, "{}", diagnostic_summary(&errors[0]));
    assert_eq!(errors[0].code, ErrorCode::NotSupported);
    assert_eq!(errors[0].message, "this initial algorithm reads `y`, which the initialization solves for");
    assert_eq!(places(&sources, &errors[0]), [(true, "8:3".to_string()), (false, "3:3".to_string())]);
}

/// Assigning a variable that alias elimination removed (`y = -x`) sets its representative:
/// y := 4 means x = -4 (closed form), whichever of the two stays a state.
#[test]
fn assigning_an_eliminated_alias_sets_its_representative() {
    let text = "model M
  x: Real(start = 1);
  y: Real;
equation
  der(x) = -x;
  y = -x;
initial algorithm
  y := 4;
end M;
";
    let (_, problem) = compile(text);
    let mut p = problem.unwrap_or_else(|d| panic!("{}", diagnostic_summary(&d[0])));
    assert_eq!((p.n_states(), p.n_initial_equations()), (1, 1));
    let want = match p.z_names()[0].as_str() {
        "x" => -4.0,
        "y" => 4.0,
        other => panic!("state {other}"),
    };
    let mut z = p.start_values().to_vec();
    z[0] = want;
    let zp = vec![0.0; z.len()];
    let mut res = [f64::NAN];
    assert!(p.initial_residual(0.0, &z, &zp, &mut res));
    assert_eq!(res[0], 0.0, "state {} at {want}", p.z_names()[0]);
    z[0] = want + 1.0;
    assert!(p.initial_residual(0.0, &z, &zp, &mut res));
    assert_eq!(res[0].abs(), 1.0);
}
