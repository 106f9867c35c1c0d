//! IDA's sparse linear solver on compiled models: the test models of the library with 40 or
//! more unknowns that IDA runs, simulated with `--linear-solver dense` and `sparse` at their
//! `// simulate:` settings. The sparse path takes the Jacobian as the compiled problem's
//! pattern entries (`CompiledProblem::jacobian_entries`), the dense one as its dense matrix;
//! the two runs must end at the same time with the same state, to a bound in units of the
//! run's tolerances stated per model from the measured difference (the runs differ only by
//! rounding in the LU, which can change IDA's step sequence).
#![cfg(feature = "ida")]

mod support;

use hyb_lang::flatten::FrontendOptions;
use hyb_lang::source::SourceMap;
use hybc::model_tests::parse_spec;
use hybc::simulate::{integrate, LinearSolverChoice, SolverChoice};
use std::path::Path;

/// One run's end: its time, state, each state component's largest magnitude over the run,
/// and the run's `(rtol, atol)`.
struct End {
    t: f64,
    z: Vec<f64>,
    max_abs: Vec<f64>,
    tolerances: (f64, f64),
}

/// The end of `file` with IDA and `linear_solver`.
fn run(file: &str, linear_solver: LinearSolverChoice) -> End {
    let path = Path::new(file);
    let text = std::fs::read_to_string(path).unwrap();
    let spec = parse_spec(&text).expect("a test model").expect("a valid spec");
    let mut args = spec.run.clone();
    args.solver = SolverChoice::Ida;
    args.linear_solver = linear_solver;
    args.step = None;
    let mut sources = SourceMap::new();
    let options = FrontendOptions { library_paths: hybc::library_paths(path, &[]), model: None };
    let mut flat = hyb_lang::check_file(&mut sources, path, &options).expect("the model checks");
    let duration = args.apply_cycle(&mut flat, &options.library_paths).unwrap();
    let settings = args.settings(None, duration).unwrap();
    let structure = hyb_lang::structure::analyze(&flat).expect("the model is well-posed");
    let mut problem = hyb_lang::problem::CompiledProblem::new(&flat, &structure, &args.set).expect("the model compiles");
    assert!(problem.len() >= 40, "{file}: {} unknowns, below the sparse size", problem.len());
    let integration = integrate(&mut problem, &settings, false).unwrap();
    assert_eq!(integration.failure, None, "{file} with {linear_solver:?}");
    let solution = integration.solution;
    let (t, z) = solution.last().unwrap();
    let mut max_abs = vec![0.0f64; z.len()];
    for k in 0..solution.len() {
        for (m, v) in max_abs.iter_mut().zip(solution.z(k)) {
            *m = m.max(v.abs());
        }
    }
    End { t, z: z.to_vec(), max_abs, tolerances: (settings.rtol, settings.atol) }
}

/// `max_i |z_dense − z_sparse| / (rtol scale_i + atol)` at the end, `scale_i` the component's
/// largest magnitude over both runs: the difference in units of the tolerances.
fn sparse_against_dense(file: &str) -> f64 {
    let (dense, sparse) = (run(file, LinearSolverChoice::Dense), run(file, LinearSolverChoice::Sparse));
    assert_eq!(dense.t, sparse.t, "{file}");
    let (rtol, atol) = dense.tolerances;
    let worst = (0..dense.z.len())
        .map(|i| (dense.z[i] - sparse.z[i]).abs() / (rtol * dense.max_abs[i].max(sparse.max_abs[i]) + atol))
        .fold(0.0, f64::max);
    eprintln!("{file}: {} unknowns, largest difference {worst:.3e} tolerances", dense.z.len());
    worst
}

/// Bounds in tolerances, about 10x the measured differences.
#[test]
fn sparse_and_dense_ida_agree_on_compiled_models() {
    let cases = [
        // measured 1.6e-9: both take the same 135 steps, only rounding differs
        ("library/Pneumatic/Tests/ChargingThroughLine.hyb", 1e-6),
        // measured 3.1 (a component of 11.6 differing by 3.7e-5): 704 and 690 steps
        ("library/Pneumatic/Tests/ChargingQuasiStatic.hyb", 30.0),
        // measured 0.03: 608 steps each, 14 and 16 rejected
        ("library/Hydraulic/Tests/AccumulatorHeat.hyb", 1.0),
    ];
    let mut bad = Vec::new();
    for (file, bound) in cases {
        let worst = sparse_against_dense(file);
        if !(worst <= bound) {
            bad.push(format!("{file}: {worst:e} > {bound:e}"));
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
}

/// `hybc simulate --linear-solver sparse` reaches IDA and is recorded in the summary; a value
/// outside `auto|dense|sparse` is a usage error (clap's exit code 2).
#[test]
fn the_command_line_passes_the_linear_solver() {
    let out = support::out_dir("linear-solver");
    let file = "library/Pneumatic/Tests/ChargingThroughLine.hyb";
    let args = ["simulate", file, "--stop", "30", "--atol", "1", "--solver", "ida", "--no-html", "--out", out.to_str().unwrap()];
    let (code, stdout, stderr) = support::hybc(&[&args[..], &["--linear-solver", "sparse"]].concat());
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let text = std::fs::read_to_string(out.join("ChargingThroughLine.summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(summary["options"]["linear_solver"], "sparse", "{text}");
    assert_eq!(summary["final_time"], 30.0, "{text}");
    let (code, _, stderr) = support::hybc(&[&args[..], &["--linear-solver", "banded"]].concat());
    assert_eq!(code, 2, "{stderr}");
    let _ = std::fs::remove_dir_all(&out);
}
