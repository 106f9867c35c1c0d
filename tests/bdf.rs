//! `hybc simulate --solver bdf` (diffsol's BDF, feature `bdf`) end to end: the Test Set for IVP
//! Solvers problems of `examples/testset/` against the test set's reference values (the
//! `// expect:` lines of each model, read here), the example models of `tests/simulate.rs`
//! against their closed forms and against backward Euler, and the usage errors (also without
//! the feature).
#![cfg_attr(not(feature = "bdf"), allow(dead_code))]


mod support;
use support::{hybc, out_dir, Table};

/// Runs `model` with `args` and the BDF solver; the CSV of model class `class`.
fn run_bdf(test: &str, model: &str, class: &str, args: &[&str]) -> Table {
    let out = out_dir(test);
    let all = [&["simulate", model, "--solver", "bdf", "--no-html", "--out", out.to_str().unwrap()][..], args].concat();
    let (code, stdout, stderr) = hybc(&all);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    Table::read(&out.join(format!("{class}.csv")))
}

/// `// expect: NAME at end = VALUE rtol|atol TOL -- source` lines of a model: the test set's
/// reference values with the model's own tolerances.
fn end_expectations(model: &str) -> Vec<(String, f64, bool, f64)> {
    let text = std::fs::read_to_string(model).expect("model file");
    text.lines()
        .filter_map(|l| l.strip_prefix("// expect: "))
        .filter_map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            (words.len() >= 6 && words[1] == "at" && words[2] == "end" && words[3] == "=").then(|| {
                (words[0].to_string(), words[4].parse().expect("value"), words[5] == "rtol", words[6].parse().expect("tolerance"))
            })
        })
        .collect()
}

/// Checks the end values of a test-set model run with BDF against its reference values, with
/// the model's tolerances scaled by `slack`; returns the worst error relative to its tolerance.
fn check_testset(test: &str, model: &str, class: &str, args: &[&str], slack: f64) -> f64 {
    let table = run_bdf(test, model, class, args);
    let expectations = end_expectations(model);
    assert!(expectations.len() >= 6, "{model}: {expectations:?}");
    let mut worst = 0.0f64;
    for (name, want, relative, tol) in expectations {
        let got = table.last(&name);
        let err = if relative { ((got - want) / want).abs() } else { (got - want).abs() };
        worst = worst.max(err / tol);
        assert!(err <= slack * tol, "{model}: {name} = {got}, reference {want}, error {err:e} > {slack} x {tol:e}");
    }
    eprintln!("{model}: worst error {worst:.2} of the tolerance");
    worst
}

#[cfg(feature = "bdf")]
#[test]
fn akzo_nobel_matches_the_test_set_reference() {
    // Same options as the model's IDA run (rtol 1e-10, atol 1e-12); its tolerances are 1e-8
    // relative (measured with BDF: at most 1.1e-9, y6).
    check_testset("akzo", "examples/testset/akzo_nobel.hyb", "AkzoNobel", &["--stop", "180", "--rtol", "1e-10", "--atol", "1e-12"], 1.0);
}

#[cfg(feature = "bdf")]
#[test]
fn car_axis_after_index_reduction_matches_the_test_set_reference() {
    // Index 3, reduced to index 1 by the compiler. At the model's IDA options (rtol 1e-8) BDF
    // misses vr by 4.0e-7 against atol 1e-7; at rtol 1e-9, atol 1e-11 every value is within
    // the model's tolerances.
    check_testset("caraxis", "examples/testset/car_axis.hyb", "CarAxis", &["--stop", "3", "--rtol", "1e-9", "--atol", "1e-11"], 1.0);
}

#[cfg(feature = "bdf")]
#[test]
fn andrews_squeezer_matches_the_test_set_reference() {
    // Index 3 as well. At rtol 1e-8 the velocities miss by 1.1e-5 against 1e-5 relative; at
    // rtol 1e-9, atol 1e-11 every value is within the model's tolerances.
    check_testset("andrews", "examples/testset/andrews.hyb", "Andrews", &["--stop", "0.03", "--rtol", "1e-9", "--atol", "1e-11"], 1.0);
}

#[cfg(feature = "bdf")]
#[test]
fn rc_circuit_matches_the_closed_form() {
    // v(t) = 12 (1 − exp(−t / RC)), RC = 1 s, taken at each output point's time; BDF at rtol
    // 1e-7 stays within 1e-5 relative (backward Euler reaches 7e-5 at t = 1 with 1e-3 allowed).
    let table = run_bdf("rc", "examples/rc_circuit.hyb", "RCCircuit", &["--stop", "5", "--rtol", "1e-7", "--atol", "1e-9"]);
    for t in [1.0, 2.0, 5.0] {
        let (tp, v) = table.at("C1.v", t);
        let want = 12.0 * (1.0 - (-tp / 1.0f64).exp());
        let e = ((v - want) / want).abs();
        assert!(e < 1e-5, "C1.v({tp}) = {v}, closed form {want}, relative error {e:e}");
    }
}

/// Runs `model` with backward Euler (rtol 1e-8) and BDF (rtol 1e-8) and compares every column
/// at the end, relative to the column's largest magnitude over the run; returns the worst.
fn bdf_agrees_with_euler(test: &str, model: &str, class: &str, stop: &str, bound: f64) -> f64 {
    let args = ["--stop", stop, "--rtol", "1e-8", "--atol", "1e-10"];
    let bdf = run_bdf(test, model, class, &args);
    let out = out_dir(&format!("{test}-euler"));
    let all = [&["simulate", model, "--no-html", "--out", out.to_str().unwrap()][..], &args].concat();
    let (code, stdout, stderr) = hybc(&all);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let euler = Table::read(&out.join(format!("{class}.csv")));
    assert_eq!(bdf.header, euler.header);
    let mut worst = (0.0f64, String::new());
    for (c, name) in bdf.header.iter().enumerate().skip(1) {
        let scale = euler.rows.iter().map(|r| r[c].abs()).fold(1e-6, f64::max);
        let d = (bdf.rows.last().unwrap()[c] - euler.rows.last().unwrap()[c]).abs() / scale;
        if d > worst.0 {
            worst = (d, name.clone());
        }
    }
    eprintln!("{model}: BDF/Euler worst end difference {:e} ({})", worst.0, worst.1);
    assert!(worst.0 < bound, "{model}: {} differs by {:e} of its scale", worst.1, worst.0);
    worst.0
}

#[cfg(feature = "bdf")]
#[test]
fn bdf_and_backward_euler_agree_on_the_examples() {
    // Backward Euler's first-order global error at rtol 1e-8 dominates the difference (its
    // rc_circuit error at rtol 1e-7 is 7e-5); 1e-3 of each column's scale.
    bdf_agrees_with_euler("rc-agree", "examples/rc_circuit.hyb", "RCCircuit", "5", 1e-3);
    bdf_agrees_with_euler("gas-agree", "examples/gas_wall.hyb", "GasWall", "2000", 1e-3);
    bdf_agrees_with_euler("drive-agree", "examples/drivetrain.hyb", "Drivetrain", "5", 1e-3);
}

#[cfg(feature = "bdf")]
#[test]
fn step_with_bdf_is_a_usage_error() {
    let out = out_dir("bdf-step");
    let (code, _, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--solver", "bdf", "--step", "0.01", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--step"), "{stderr}");
    assert!(!out.exists(), "no result files for a usage error");
}

#[cfg(not(feature = "bdf"))]
#[test]
fn bdf_without_the_feature_is_a_usage_error() {
    let (code, _, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--solver", "bdf"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--features bdf"), "{stderr}");
}
