//! The run report (`src/report.rs`), `hybc simulate --r101` and `hybc compare` end to end, on
//! the toy models of `tests/report/` whose report variables have closed forms, and on
//! `models/base.hyb` (the shaft energy balance of a real model).

use serde_json::Value;
use std::path::{Path, PathBuf};

mod support;
use support::{hybc, out_dir};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn model(name: &str) -> String {
    root().join("tests/report").join(name).display().to_string()
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

/// Runs `file` on the NEDC unless `extra` names a `--cycle` (error-controlled: the toy models' fixed-step runs fail at the first
/// table breakpoint, /work/requests/reports.md 1) and returns the summary's report and stdout.
fn run_nedc(file: &str, test: &str, extra: &[&str]) -> (Value, String, PathBuf) {
    let out = out_dir(test);
    let o = out.display().to_string();
    let mut args = vec!["simulate", file, "--out", &o];
    if !extra.contains(&"--cycle") {
        args.extend_from_slice(&["--cycle", "nedc"]);
    }
    args.extend_from_slice(extra);
    let (code, stdout, stderr) = hybc(&args);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let name = std::fs::read_dir(&out).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).find(|n| n.ends_with(".summary.json")).unwrap();
    (json(&out.join(name))["report"].clone(), stdout, out)
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn close(got: f64, want: f64, rtol: f64, what: &str) {
    assert!(((got - want) / want).abs() <= rtol, "{what}: got {got}, want {want} (rtol {rtol})");
}

fn phase<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["phases"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap_or_else(|| panic!("no phase {name} in {report}"))
}

/// Distances of the built NEDC trace (tests/cycles.rs): four ECE-15 of 1018.33 m, EUDC the rest
/// of 11028.19 m.
const ECE_M: f64 = 4073.33;
const NEDC_M: f64 = 11028.19;

/// tests/report/toy.hyb: fuel `a t + b s` (a = 1e-4 l/s, b = 5e-5 l/m), E_stored = 100 W t,
/// s_nom = 2, e_V = 32 MJ/l, v_err = 0.2 sin(2 pi t / 10 s), E_engine = 0.25 E_fuel.
#[test]
fn phases_fuel_correction_and_driver_error_match_the_closed_form() {
    let (r, stdout, out) = run_nedc(&model("toy.hyb"), "toy", &[]);
    assert_eq!(r["cycle"], "NEDC");
    let names: Vec<&str> = r["phases"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["ECE", "EUDC", "NEDC"]);
    for (name, t0, t1, dist) in [("ECE", 0.0, 780.0, ECE_M), ("EUDC", 780.0, 1180.0, NEDC_M - ECE_M), ("NEDC", 0.0, 1180.0, NEDC_M)] {
        let p = phase(&r, name);
        assert_eq!(p["complete"], true);
        // The distance is integrated by the error-controlled solver (rtol 1e-6): 1e-4 relative.
        let d = num(&p["distance_m"]);
        close(d, dist, 2e-4, &format!("{name} distance"));
        // Fuel: a (t1 - t0) + b (s1 - s0), with the run's own distance (interpolated at the
        // phase boundaries like the fuel, so exact to rounding).
        let fuel = 1e-4 * (t1 - t0) + 5e-5 * d;
        close(num(&p["fuel_l"]), fuel, 1e-9, &format!("{name} fuel"));
        close(num(&p["fuel_economy_l_100km"]), fuel / (d / 1e5), 1e-9, &format!("{name} l/100 km"));
        // Corrected: V - s_nom dE / e_V, dE = 100 W (t1 - t0).
        let de = 100.0 * (t1 - t0);
        close(num(&p["delta_E_stored_J"]), de, 1e-9, &format!("{name} dE_stored"));
        close(num(&p["fuel_economy_corrected_l_100km"]), (fuel - 2.0 * de / 32e6) / (d / 1e5), 1e-9, &format!("{name} corrected"));
        close(num(&p["eta_engine"]), 0.25, 1e-9, &format!("{name} engine efficiency"));
        // Whole periods of 10 s: RMS A / sqrt 2; max A (the solver's points come within
        // 1e-4 relative of the peaks: steps of at most 0.1 s, 1 - cos(pi 0.1 / 10) = 5e-4).
        close(num(&p["v_err_rms_mps"]), 0.2 / 2f64.sqrt(), 1e-3, &format!("{name} RMS error"));
        close(num(&p["v_err_max_mps"]), 0.2, 5e-4, &format!("{name} max error"));
        assert!(p["soc_start"].is_null(), "no soc in the toy model: {p}");
    }
    // With 100 kJ-scale balances, the ECE row: 4073 m, 0.078 + 0.20367 l.
    close(num(&phase(&r, "ECE")["fuel_economy_l_100km"]), (0.078 + 5e-5 * ECE_M) / (ECE_M / 1e5), 3e-4, "ECE l/100 km, trace distance");
    assert_eq!(r["correction"]["method"], "s_nom");
    close(num(&r["correction"]["fuel_energy_J_per_l"]), 32e6, 1e-9, "e_V");
    close(num(&r["eta_engine_mean"]), 0.25, 1e-9, "mean engine efficiency");
    close(num(&r["driver"]["v_err_max_mps"]), 0.2, 5e-4, "driver max");
    // Variables the toy lacks are listed, not errors.
    let missing: Vec<&str> = r["missing"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
    assert!(missing.contains(&"soc") && missing.contains(&"E_regen") && !missing.contains(&"E_aero"), "{missing:?}");
    // The phase CSV: a header and the three rows.
    let csv = std::fs::read_to_string(out.join("Toy.report.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.starts_with("phase,start_s,end_s,complete,distance_m,fuel_l,fuel_economy_l_100km,"), "{csv}");
    // The printed report.
    let printed: String = stdout.lines().skip_while(|l| !l.starts_with("report")).take_while(|l| !l.starts_with("wrote")).map(|l| format!("{l}\n")).collect();
    insta::assert_snapshot!("toy_report", printed);
}

/// FTP-75: bags 1-3 (0-505 s, 505-1369 s, 1369-1874 s: the UDDS of library/cycles/udds.csv,
/// 1369 s, and a repeat of its first
/// 505 s, src/cycles.rs) and the whole cycle; bag 3 drives bag 1's trace, so the same distance.
#[test]
fn ftp75_bags() {
    let (r, _, _) = run_nedc(&model("toy.hyb"), "ftp", &["--cycle", "ftp75"]);
    let names: Vec<&str> = r["phases"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["bag 1", "bag 2", "bag 3", "FTP-75"]);
    let (b1, b3) = (phase(&r, "bag 1"), phase(&r, "bag 3"));
    assert_eq!((num(&b1["end_s"]), num(&b3["start_s"]), num(&b3["end_s"])), (505.0, 1369.0, 1874.0));
    // (the error-controlled distance integral differs by 1.5e-4 between the two)
    close(num(&b3["distance_m"]), num(&b1["distance_m"]), 5e-4, "bag 3 = bag 1 distance");
    close(num(&b1["fuel_l"]), 1e-4 * 505.0 + 5e-5 * num(&b1["distance_m"]), 1e-9, "bag 1 fuel");
}

/// The shaft balance: exact in the toy model (closure 0), 2 % too much traction with
/// `--set imbalance=0.02`, i.e. a closure error of 0.02 / 1.02 of the traction energy.
#[test]
fn closure_of_a_balanced_and_an_unbalanced_model() {
    let (r, _, _) = run_nedc(&model("toy.hyb"), "closure0", &[]);
    let e = &r["energy"];
    assert!(num(&e["closure_error_rel"]).abs() < 1e-9, "{e}");
    assert_eq!(e["closure_ok"], true);
    let (r, stdout, _) = run_nedc(&model("toy.hyb"), "closure2", &["--set", "imbalance=0.02"]);
    let e = &r["energy"];
    close(num(&e["closure_error_rel"]), 0.02 / 1.02, 1e-9, "closure error");
    close(num(&e["closure_error_J"]), num(&e["traction_J"]) * 0.02 / 1.02, 1e-9, "closure error, J");
    assert_eq!(e["closure_ok"], false);
    assert!(stdout.contains("EXCEEDS 0.5 %"), "{stdout}");
}

/// A model without any report variable still runs; every part is "not available".
#[test]
fn a_model_without_report_variables_gets_an_empty_report() {
    let (r, stdout, _) = run_nedc(&root().join("tests/sim/cycle_distance.hyb").display().to_string(), "none", &["--rtol", "1e-7"]);
    assert!(r["driver"].is_null() && r["energy"].is_null() && r["correction"].is_null(), "{r}");
    assert!(phase(&r, "ECE")["fuel_l"].is_null());
    // Printed: one line, not a table of dashes.
    assert!(stdout.contains("report: none") && !stdout.contains("not in the model"), "{stdout}");
}

/// tests/report/r101.hyb: FE = 5 - 2 (soc_start - 0.6) l/100 km, dE = -1 MJ (soc_start - 0.6)
/// over the cycle; so FE = 5 + 2 l/100 km per MJ x dE (ECE: dE is 780/1180 of the cycle's),
/// r^2 = 1.
#[test]
fn r101_regression_recovers_a_known_linear_relation() {
    let out = out_dir("r101");
    let o = out.display().to_string();
    let (code, stdout, stderr) = hybc(&["simulate", &model("r101.hyb"), "--cycle", "nedc", "--out", &o, "--r101"]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let r = json(&out.join("R101Toy.r101.json"));
    let socs: Vec<f64> = r["runs"].as_array().unwrap().iter().map(|x| num(&x["soc_start"])).collect();
    let want = [0.5, 0.55, 0.65, 0.7];
    assert!(socs.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{socs:?}");
    for (name, share) in [("ECE", 780.0 / 1180.0), ("EUDC", 400.0 / 1180.0), ("NEDC", 1.0)] {
        let p = r["phases"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap();
        assert_eq!(num(&p["n"]), 4.0);
        close(num(&p["fuel_economy_at_zero_balance_l_100km"]), 5.0, 1e-9, &format!("{name} FE at zero balance"));
        close(num(&p["slope_l_100km_per_J"]), 2e-6 / share, 1e-6, &format!("{name} slope"));
        close(num(&p["r_squared"]), 1.0, 1e-9, &format!("{name} r^2"));
        assert_eq!(p["r_squared_ok"], true);
    }
    assert!(stdout.contains("UN ECE R101 Annex 8 regression"), "{stdout}");

    // Without `soc_start`: a clear usage error before any run.
    let (code, _, stderr) = hybc(&["simulate", &model("toy.hyb"), "--cycle", "nedc", "--out", &o, "--r101"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("soc_start"), "{stderr}");
}

/// The least-squares fit and its r^2 on hand-computed data: y = 1 + 2x exactly, and
/// (0,0), (1,1), (2,0), (3,1): slope 0.2, intercept 0.2, r^2 = 0.2 (sxy = 1, sxx = 5, syy = 1).
#[test]
fn linear_fit_by_hand() {
    let (a, b, r2) = hybc::report::linear_fit(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]).unwrap();
    assert!((a - 1.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12 && (r2 - 1.0).abs() < 1e-12);
    let (a, b, r2) = hybc::report::linear_fit(&[(0.0, 0.0), (1.0, 1.0), (2.0, 0.0), (3.0, 1.0)]).unwrap();
    assert!((a - 0.2).abs() < 1e-12 && (b - 0.2).abs() < 1e-12 && (r2 - 0.2).abs() < 1e-12, "{a} {b} {r2}");
    assert!(hybc::report::linear_fit(&[(1.0, 0.0), (1.0, 2.0)]).is_none());
}

/// `hybc compare` on the two toy models (the R101 toy as the base: 5.000 l/100 km in every
/// phase) and a model that cannot run on a drive cycle (no table `cycle`): the table's dFE is
/// (5 - FE) / 5 in % for the toy's corrected FE, the failing model is a row marked failed.
#[test]
fn compare_two_models_and_a_failing_one() {
    let out = out_dir("compare");
    let o = out.display().to_string();
    let blowup = root().join("tests/sim/blowup.hyb").display().to_string();
    let base = model("r101.hyb");
    let (code, stdout, stderr) = hybc(&["compare", &model("toy.hyb"), &blowup, "--base", &base, "--out", &o, "--adaptive"]);
    assert_eq!(code, 1, "a failed model exits with 1\n{stdout}\n{stderr}");
    let mut r = csv::Reader::from_path(out.join("compare.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows: Vec<Vec<String>> = r.records().map(|x| x.unwrap().iter().map(String::from).collect()).collect();
    let col = |h: &str| header.iter().position(|x| x == h).unwrap_or_else(|| panic!("no column {h} in {header:?}"));
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0][0], "r101");
    assert_eq!(rows[0][col("NEDC FE l/100km")], "5.000");
    assert_eq!(rows[0][col("NEDC dFE %")], "", "the base's dFE: empty in the CSV (\"x\" in the Markdown)");
    // The toy's corrected FE with the trace distances: (a t + b s - 2 p t / e_V) / (s / 1e5).
    for (name, t, s) in [("ECE", 780.0, ECE_M), ("EUDC", 400.0, NEDC_M - ECE_M), ("NEDC", 1180.0, NEDC_M)] {
        let fe = (1e-4 * t + 5e-5 * s - 2.0 * 100.0 * t / 32e6) / (s / 1e5);
        let got: f64 = rows[1][col(&format!("{name} FE l/100km"))].parse().unwrap();
        close(got, fe, 3e-4, &format!("{name} FE"));
        let dfe: f64 = rows[1][col(&format!("{name} dFE %"))].parse().unwrap();
        assert!((dfe - (5.0 - fe) / 5.0 * 100.0).abs() < 0.02, "{name} dFE {dfe}");
    }
    assert_eq!(rows[1][col("eta_engine %")], "25.0");
    assert!(rows[2][col("status")].starts_with("failed: ") && rows[2][col("status")].contains("cycle"), "{:?}", rows[2]);
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(md.contains("| toy |") && md.contains("| r101 | 5.000 | x |") && md.contains("Table 8.2"), "{md}");
}

/// `hybc compare --r101`: the offset toy's fuel economy is the regression's value at zero
/// balance, 5 l/100 km in every phase (r^2 = 1 by construction, tests/report/r101.hyb), where
/// without `--r101` it is 4.8 as run; the model without `soc_start` keeps its own.
#[test]
fn compare_with_the_r101_regression() {
    let fe_of = |extra: &[&str], test: &str| {
        let out = out_dir(test);
        let o = out.display().to_string();
        let (toy, offset) = (model("toy.hyb"), model("r101_offset.hyb"));
        let args = [&["compare", &toy, &offset, "--base", &toy, "--out", &o, "--adaptive", "--no-html"][..], extra].concat();
        let (code, stdout, stderr) = hybc(&args);
        assert_eq!(code, 0, "{stdout}\n{stderr}");
        let mut r = csv::Reader::from_path(out.join("compare.csv")).unwrap();
        let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        let rows: Vec<Vec<String>> = r.records().map(|x| x.unwrap().iter().map(String::from).collect()).collect();
        let col = |h: &str| header.iter().position(|x| x == h).unwrap();
        let offset = rows.iter().find(|r| r[0] == "r101_offset").expect("offset row");
        let phases: Vec<f64> = ["ECE", "EUDC", "NEDC"].iter().map(|p| offset[col(&format!("{p} FE l/100km"))].parse().unwrap()).collect();
        (phases, offset[col("status")].clone())
    };
    let (regressed, status) = fe_of(&["--r101"], "compare-r101");
    for fe in &regressed {
        close(*fe, 5.0, 2e-4, "FE at zero balance (3 decimals in the table)");
    }
    assert!(status.contains("R101 regression (3 of 3 phases)"), "{status}");
    let (single, status) = fe_of(&[], "compare-single");
    // The toy has no `s_nom`, so no single-run correction: its fuel economy as run, 4.8.
    assert_eq!(status, "ok, uncorrected");
    for fe in &single {
        close(*fe, 4.8, 2e-4, "FE as run");
    }
}

/// models/base.hyb on the NEDC: the report's phases reproduce models/README.md's figures and
/// the energy balance at the primary shaft closes within 0.5 % (Fig. 4.4.1.4 flows).
#[test]
fn base_vehicle_report_and_closure() {
    let file = root().join("models/base.hyb").display().to_string();
    let (r, _, _) = run_nedc(&file, "base", &["--step", "0.01", "--interval", "10"]);
    // models/README.md: ECE 6.673, EUDC 5.218, NEDC 5.755 l/100 km (Table 4.4.1.1: 6.68, 5.21,
    // 5.76); the report variables' extra unknowns move it by +0.04 % (requests/reports.md 2).
    close(num(&phase(&r, "ECE")["fuel_economy_l_100km"]), 6.68, 0.01, "ECE");
    close(num(&phase(&r, "EUDC")["fuel_economy_l_100km"]), 5.21, 0.01, "EUDC");
    close(num(&phase(&r, "NEDC")["fuel_economy_l_100km"]), 5.755, 1e-3, "NEDC");
    close(num(&phase(&r, "NEDC")["eta_engine"]), 0.245, 0.01, "NEDC mean engine efficiency (README: 24.5 %)");
    let e = &r["energy"];
    assert_eq!(e["closure_ok"], true, "{e}");
    assert!(num(&e["closure_error_rel"]).abs() < 0.005, "{e}");
    // No storage: no correction.
    assert!(r["correction"].is_null());
}

/// The report's arithmetic on a hand-made series: the speed-error RMS is weighted by time
/// (trapezoid between points), not averaged over points, and phase boundaries between two
/// points are interpolated linearly.
/// v_err = 1, 1, 0, 0 at t = 0, 1, 2, 10: integral of e^2 = 1 + 0.5 + 0 = 1.5 over 10 s, RMS
/// sqrt(0.15) = 0.3873 (the mean over points would give sqrt(0.5) = 0.707); phase [0, 4]:
/// distance 100 m/s t and fuel 1e-3 l/s t at t = 4: 400 m, 4e-3 l, 1 l/100 km.
#[test]
fn time_weighted_rms_and_interpolated_boundaries() {
    use hybc::cycles::Phase;
    let mut s = hybc::report::Series { times: vec![0.0, 1.0, 2.0, 10.0], ..Default::default() };
    s.values.insert("v_err".into(), vec![1.0, 1.0, 0.0, 0.0]);
    s.values.insert("distance".into(), vec![0.0, 100.0, 200.0, 1000.0]);
    s.values.insert("fuel_volume_l".into(), vec![0.0, 1e-3, 2e-3, 1e-2]);
    let phases = [Phase { name: "a".into(), start: 0.0, end: 4.0 }, Phase { name: "b".into(), start: 4.0, end: 10.0 }];
    let r = hybc::report::compute(&s, Some(("C", &phases)));
    let d = r.driver.as_ref().unwrap();
    assert!((d.v_err_rms_mps - 0.15f64.sqrt()).abs() < 1e-12, "{d:?}");
    assert_eq!(d.v_err_max_mps, 1.0);
    let a = &r.phases[0];
    assert_eq!((a.name.as_str(), a.distance_m, a.fuel_l), ("a", Some(400.0), Some(4e-3)));
    assert!((a.fuel_economy_l_100km.unwrap() - 1.0).abs() < 1e-12);
    // Phase a's error: e^2 integral 1.5 over 4 s.
    assert!((a.v_err_rms_mps.unwrap() - (1.5f64 / 4.0).sqrt()).abs() < 1e-12);
    assert_eq!(r.phases.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["a", "b", "C"]);
    // No energy flows, no storage: those parts are not available.
    assert!(r.energy.is_none() && r.correction.is_none() && r.eta_engine_mean.is_none());
}
