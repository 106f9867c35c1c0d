//! `hybc simulate` end to end: the example models against closed-form solutions, parameter
//! overrides, failures with partial results, and the atomic result files.

use std::path::Path;

mod support;
use support::{hybc, out_dir, Table};

fn summary(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("summary JSON")
}

fn no_temporaries(dir: &Path) {
    for entry in std::fs::read_dir(dir).expect("out dir") {
        let name = entry.expect("entry").file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "temporary file left behind: {name}");
    }
}

fn relative_error(got: f64, want: f64) -> f64 {
    ((got - want) / want).abs()
}

/// v(t) = 12 (1 - exp(-t / RC)); the value is read at the first output point at or after t,
/// so the closed form is taken at that point's time.
fn check_rc(table: &Table, rc: f64, tolerance: f64) {
    for t in [1.0, 2.0, 5.0] {
        let (tp, v) = table.at("C1.v", t);
        let want = 12.0 * (1.0 - (-tp / rc).exp());
        let e = relative_error(v, want);
        assert!(e < tolerance, "C1.v({tp}) = {v}, closed form {want}, relative error {e:e}");
    }
}

/// Backward Euler at rtol 1e-7 reaches about 7e-5 relative at t = 1, 4e-5 at t = 2 and 5e-6 at
/// t = 5 (measured); the test allows 1e-3.
#[test]
fn rc_circuit_matches_the_closed_form() {
    let out = out_dir("rc");
    let (code, stdout, stderr) =
        hybc(&["simulate", "examples/rc_circuit.hyb", "--stop", "5", "--rtol", "1e-7", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let table = Table::read(&out.join("RCCircuit.csv"));
    check_rc(&table, 1.0, 1e-3);
    let s = summary(&out.join("RCCircuit.summary.json"));
    assert_eq!(s["partial"], false);
    assert_eq!(s["final_time"], 5.0);
    let final_v = s["final_values"].as_array().expect("final values").iter().find(|v| v["name"] == "C1.v").expect("C1.v");
    assert!(relative_error(final_v["value"].as_f64().expect("number"), 12.0 * (1.0 - (-5.0f64).exp())) < 1e-3);
    no_temporaries(&out);
}

#[test]
fn set_overrides_a_parameter() {
    // R1.R = 2000 Ohm doubles the time constant to 2 s.
    let out = out_dir("set");
    let args = ["simulate", "examples/rc_circuit.hyb", "--stop", "5", "--rtol", "1e-7", "--set", "R1.R=2000"];
    let (code, stdout, stderr) = hybc(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let table = Table::read(&out.join("RCCircuit.csv"));
    check_rc(&table, 2.0, 1e-3);
    let (_, r) = table.at("R1.R", 0.0);
    assert_eq!(r, 2000.0);
}

#[test]
fn set_of_an_unknown_name_suggests_the_parameter() {
    let out = out_dir("set-unknown");
    let (code, _, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--set", "R1.RR=3", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("no parameter `R1.RR`") && stderr.contains("did you mean `R1.R`?"), "{stderr}");
}

/// Air (m c_v dTa/dt = hAi (Tw - Ta)) and wall (C dTw/dt = hAi (Ta - Tw) + hAo (Tamb - Tw)):
/// with u = (Ta - Tamb, Tw - Tamb), u' = A u, solved by the 2x2 matrix exponential
/// exp(At) = (e^{l1 t} (A - l2 I) - e^{l2 t} (A - l1 I)) / (l1 - l2).
/// Backward Euler at rtol 1e-8 reaches 1.1e-4 relative (of the difference from the ambient) at
/// t = 10 s and 3.4e-4 at t = 2000 s (measured; its error test weighs the two states only); the
/// test allows 1e-3.
#[test]
fn gas_wall_matches_the_two_capacitance_closed_form() {
    let out = out_dir("gas");
    let (code, stdout, stderr) =
        hybc(&["simulate", "examples/gas_wall.hyb", "--stop", "2000", "--rtol", "1e-8", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let table = Table::read(&out.join("GasWall.csv"));
    let p = |name: &str| table.at(name, 0.0).1;
    let (m, cv, hai, hao, c, tamb) = (p("air.m"), p("air.c_v"), p("inner.h") * p("inner.A"), p("outer.h") * p("outer.A"), p("wall.C"), p("ambient.T"));
    let a = [[-hai / (m * cv), hai / (m * cv)], [hai / c, -(hai + hao) / c]];
    let (tr, det) = (a[0][0] + a[1][1], a[0][0] * a[1][1] - a[0][1] * a[1][0]);
    let disc = (tr * tr / 4.0 - det).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, tr / 2.0 - disc);
    let u0 = [400.0 - tamb, 300.0 - tamb];
    for t in [10.0, 100.0, 1000.0, 2000.0] {
        let (tp, ta) = table.at("air.T", t);
        let (_, tw) = table.at("wall.T", t);
        let (e1, e2) = ((l1 * tp).exp(), (l2 * tp).exp());
        let expm = |i: usize, j: usize| {
            let id = if i == j { 1.0 } else { 0.0 };
            (e1 * (a[i][j] - l2 * id) - e2 * (a[i][j] - l1 * id)) / (l1 - l2)
        };
        let want_a = tamb + expm(0, 0) * u0[0] + expm(0, 1) * u0[1];
        let want_w = tamb + expm(1, 0) * u0[0] + expm(1, 1) * u0[1];
        // Relative to the temperature difference from the ambient, which is what decays.
        for (name, got, want) in [("air.T", ta, want_a), ("wall.T", tw, want_w)] {
            let e = ((got - want) / (want - tamb)).abs();
            assert!(e < 1e-3, "{name}({tp}) = {got}, closed form {want}, relative error {e:e}");
        }
    }
}

#[test]
fn drivetrain_runs_with_the_clutch_engaged() {
    let out = out_dir("drive");
    let (code, stdout, stderr) = hybc(&["simulate", "examples/drivetrain.hyb", "--stop", "5", "--vars", "car.*", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let table = Table::read(&out.join("Drivetrain.csv"));
    assert!(table.header.iter().skip(1).all(|h| h.starts_with("car.")), "{:?}", table.header);
    let v = table.column("car.v");
    let last = table.rows.last().expect("rows");
    assert_eq!(last[0], 5.0);
    assert!(table.rows.iter().all(|r| r[v].is_finite()));
    assert!(last[v] > 0.0, "car.v(5) = {}", last[v]);
    // The car only accelerates while the clutch transmits the engine torque.
    assert!(table.rows.windows(2).skip(1).all(|w| w[1][v] >= w[0][v] - 1e-9));
}

#[test]
fn a_failing_run_keeps_partial_results() {
    // x' = x^2, x(0) = 1 blows up at t = 1.
    let out = out_dir("blowup");
    let (code, stdout, stderr) = hybc(&["simulate", "tests/sim/blowup.hyb", "--stop", "2", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1, "{stdout}\n{stderr}");
    assert!(stderr.contains("the solver failed") && stderr.contains("`x`"), "{stderr}");
    let table = Table::read(&out.join("Blowup.csv"));
    let (t_last, x_last) = {
        let r = table.rows.last().expect("rows");
        (r[0], r[table.column("x")])
    };
    assert!(t_last < 1.0 && t_last > 0.9, "stopped at {t_last}");
    assert!(x_last > 100.0);
    let s = summary(&out.join("Blowup.summary.json"));
    assert_eq!(s["partial"], true);
    assert!(s["error"].as_str().is_some_and(|e| e.contains("at t =")), "{s}");
    no_temporaries(&out);
}

#[test]
fn continuous_time_algorithms_are_refused_clearly() {
    let out = out_dir("continuous_algorithm");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/continuous_algorithm.hyb", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("reads a continuous variable outside a `when` statement"), "{stderr}");
    assert!(stderr.contains("continuous_algorithm.hyb:7:3"), "{stderr}");
    assert!(!out.exists(), "no result files for a refused model");
}

#[test]
fn a_failed_assertion_at_an_event_stops_with_partial_results() {
    let out = out_dir("failed_assert");
    let (code, stdout, stderr) = hybc(&["simulate", "tests/sim/failed_assert.hyb", "--stop", "2", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1, "{stdout}\n{stderr}");
    assert!(stderr.contains("the tank level fell below 0.5 m") && stderr.contains("t = 0.6"), "{stderr}");
    let table = Table::read(&out.join("FailedAssert.csv"));
    let t_last = table.rows.last().expect("rows")[0];
    // The sample at 0.6 s is the first with level 1 - 0.9 t below 0.5 m.
    assert!((t_last - 0.6).abs() < 1e-12, "stopped at {t_last}");
    let s = summary(&out.join("FailedAssert.summary.json"));
    assert_eq!(s["partial"], true);
    no_temporaries(&out);
}

#[cfg(not(feature = "ida"))]
#[test]
fn ida_without_the_feature_is_a_usage_error() {
    let (code, _, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--solver", "ida"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--features ida"), "{stderr}");
}

#[cfg(feature = "ida")]
#[test]
fn rc_circuit_with_ida() {
    let out = out_dir("rc-ida");
    let (code, stdout, stderr) = hybc(&[
        "simulate", "examples/rc_circuit.hyb", "--solver", "ida", "--stop", "5", "--rtol", "1e-7", "--atol", "1e-9", "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    check_rc(&Table::read(&out.join("RCCircuit.csv")), 1.0, 1e-3);
}

#[test]
fn bad_options_are_usage_errors() {
    let out = out_dir("usage");
    for bad in [&["--stop", "0"][..], &["--atol", "0"], &["--step", "-1e-3"], &["--vars", "nothing.*"]] {
        let args = [&["simulate", "examples/rc_circuit.hyb", "--out", out.to_str().unwrap()][..], bad].concat();
        let (code, _, stderr) = hybc(&args);
        assert_eq!(code, 2, "{bad:?}: {stderr}");
    }
    assert!(!out.exists(), "no result files for a usage error");
}

#[test]
fn glob_selects_names() {
    use hybc::simulate::glob_match;
    assert!(glob_match("car.*", "car.v"));
    assert!(glob_match("*.v", "car.v"));
    assert!(glob_match("c?r.*v", "car.flange_a.v"));
    assert!(!glob_match("car.*", "scar.v"));
    assert!(!glob_match("car.v", "car.vx"));
}

#[test]
fn a_drive_cycle_replaces_the_table_cycle_and_sets_the_stop_time() {
    // tests/sim/cycle_distance.hyb: x' = v_cycle(t) with `--cycle nedc` on its `// simulate:`
    // line; the expectations compare x with the trace's exact integral.
    let (code, stdout, stderr) = hybc(&["test", "tests/sim/cycle_distance.hyb", "--lib", "library"]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let out = out_dir("cycle_file");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/cycle_distance.hyb", "--cycle-file", "library/cycles/ece.csv", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let s = summary(&out.join("CycleDistance.summary.json"));
    assert_eq!(s["final_time"], 195.0, "the ECE-15 trace lasts 195 s: {s}");
}

#[test]
fn drive_cycle_mistakes_are_usage_errors() {
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/cycle_distance.hyb", "--cycle", "nedcc"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("unknown drive cycle `nedcc`") && stderr.contains("nedc, ece"), "{stderr}");
    let (code, _, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--cycle", "nedc"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("needs a top-level table `cycle`"), "{stderr}");
}

#[test]
fn more_initial_equations_than_free_states_is_an_error_at_the_equation() {
    let out = out_dir("too_many_initial_equations");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/too_many_initial_equations.hyb", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("2 initial equations, but only 1 states"), "{stderr}");
    assert!(stderr.contains("too_many_initial_equations.hyb:11:3"), "{stderr}");
    assert!(stderr.contains("states without `fixed = true`: `x`"), "{stderr}");
    assert!(!out.exists(), "no result files for a refused model");
}

#[test]
fn an_initial_equation_no_free_state_affects_names_the_state() {
    let out = out_dir("undetermining_initial_equation");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/undetermining_initial_equation.hyb", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("singular iteration matrix at t = 0e0"), "{stderr}");
    assert!(stderr.contains("at `x`"), "{stderr}");
}

#[test]
fn set_takes_true_and_false_for_boolean_parameters_and_checks_the_type() {
    let out = out_dir("boolean_parameter");
    let o = out.to_str().unwrap();
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/boolean_parameter.hyb", "--stop", "0.1", "--set", "fast=true", "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    // Closed form x(0.1) = exp(-10 * 0.1) = 0.367879; backward Euler at rtol 1e-6 within 1e-3.
    let x = summary(&out.join("BooleanParameter.summary.json"))["final_values"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["name"] == "x")
        .unwrap()["value"]
        .as_f64()
        .unwrap();
    assert!(relative_error(x, (-1.0f64).exp()) < 1e-3, "x(0.1) = {x}");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/boolean_parameter.hyb", "--set", "fast=2", "--out", o]);
    assert_eq!(code, 1);
    assert!(stderr.contains("`fast` takes true or false (1 or 0), not 2"), "{stderr}");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/boolean_parameter.hyb", "--set", "n=1.5", "--out", o]);
    assert_eq!(code, 1);
    assert!(stderr.contains("`n` takes a whole number, not 1.5"), "{stderr}");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/boolean_parameter.hyb", "--set", "fast=yes", "--out", o]);
    assert_eq!(code, 2);
    assert!(stderr.contains("is not a number, `true` or `false`"), "{stderr}");
}

#[test]
fn nominal_scales_the_absolute_tolerance() {
    let run = |file: &str, name: &str| {
        let out = out_dir(name);
        let (code, _, stderr) = hybc(&["simulate", file, "--stop", "1", "--out", out.to_str().unwrap()]);
        assert_eq!(code, 0, "{stderr}");
        let s = summary(&out.join("NominalScaling.summary.json"));
        let x = s["final_values"].as_array().unwrap().iter().find(|v| v["name"] == "x").unwrap()["value"].as_f64().unwrap();
        (x, s["stats"]["steps"].as_u64().unwrap())
    };
    // Closed form x(1) = 2e-6 e^{-2}. With nominal = 1e-6 the error is that of rtol 1e-6 with
    // first-order control (measured 1.3e-3 relative, like the unit-scale decay in the solver
    // tests, 1572 steps); without it atol 1e-8 = 0.5 % of x(0) governs (measured 10.9 %, 20 steps).
    let exact = 2e-6 * (-2.0f64).exp();
    let (scaled, steps_scaled) = run("tests/sim/nominal_scaling.hyb", "nominal_scaling");
    assert!(relative_error(scaled, exact) < 2e-3, "x(1) = {scaled:e}, exact {exact:e}");
    let src = std::fs::read_to_string("tests/sim/nominal_scaling.hyb").unwrap().replace(", nominal = scale", "");
    let plain = out_dir("nominal_scaling_plain").with_extension("hyb");
    std::fs::write(&plain, src).unwrap();
    let (unscaled, steps_unscaled) = run(plain.to_str().unwrap(), "nominal_scaling_unscaled");
    assert!(relative_error(unscaled, exact) > 10.0 * relative_error(scaled, exact), "{unscaled:e} vs {scaled:e}");
    assert!(steps_scaled > 10 * steps_unscaled, "{steps_scaled} vs {steps_unscaled} steps");
}

#[test]
fn a_zero_nominal_is_an_error_at_the_variable() {
    let out = out_dir("bad_nominal");
    let (code, _, stderr) = hybc(&["simulate", "tests/sim/bad_nominal.hyb", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("the nominal value of `x` is 0; it must be finite and nonzero"), "{stderr}");
    assert!(stderr.contains("bad_nominal.hyb:4:3"), "{stderr}");
}

/// The Parquet table read back with the parquet crate's own reader: its column names and every
/// value equal the CSV's (the CSV prints the shortest form that reads back to the same f64, so
/// the comparison is exact); rows split over row groups (`ROW_GROUP_ROWS`) read back in order.
fn parquet_equals_csv(parquet: &Path, csv: &Path) -> usize {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::RowAccessor;
    let table = Table::read(csv);
    let file = std::fs::File::open(parquet).unwrap_or_else(|e| panic!("{}: {e}", parquet.display()));
    let reader = SerializedFileReader::new(file).expect("a Parquet file");
    let schema = reader.metadata().file_metadata().schema_descr();
    let names: Vec<String> = schema.columns().iter().map(|c| c.name().to_string()).collect();
    assert_eq!(names, table.header);
    let mut n = 0;
    for (k, row) in reader.get_row_iter(None).expect("rows").enumerate() {
        let row = row.expect("row");
        for (c, want) in table.rows[k].iter().enumerate() {
            assert_eq!(row.get_double(c).expect("a DOUBLE"), *want, "row {k}, column {}", table.header[c]);
        }
        n += 1;
    }
    assert_eq!(n, table.rows.len());
    n
}

#[test]
fn parquet_output_holds_the_csv_table() {
    let out = out_dir("parquet");
    let dir = out.to_str().unwrap();
    // Every solver point: more rows than one row group.
    let (code, stdout, stderr) = hybc(&["simulate", "examples/rc_circuit.hyb", "--stop", "5", "--rtol", "1e-9", "--parquet", "--out", dir]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(stdout.contains("RCCircuit.parquet"), "{stdout}");
    let rows = parquet_equals_csv(&out.join("RCCircuit.parquet"), &out.join("RCCircuit.csv"));
    assert!(rows > hybc::results::ROW_GROUP_ROWS, "{rows} rows fit one row group: the test should span two");
    // A grid and a variable selection.
    let (code, stdout, stderr) =
        hybc(&["simulate", "examples/rc_circuit.hyb", "--stop", "5", "--interval", "0.5", "--vars", "C1.*", "--parquet", "--out", dir]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert_eq!(parquet_equals_csv(&out.join("RCCircuit.parquet"), &out.join("RCCircuit.csv")), 11);
    no_temporaries(&out);
}

#[test]
fn a_failing_run_keeps_partial_results_in_parquet_too() {
    let out = out_dir("blowup-parquet");
    let (code, stdout, stderr) = hybc(&["simulate", "tests/sim/blowup.hyb", "--stop", "2", "--parquet", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1, "{stdout}\n{stderr}");
    assert!(parquet_equals_csv(&out.join("Blowup.parquet"), &out.join("Blowup.csv")) > 10);
    no_temporaries(&out);
}
