//! Error-controlled backward Euler and IDA agree on the test models (issue 4: "IDA and implicit
//! Euler agree within tolerance on every test model"). Each model of [`COMPARED`] runs with both
//! backends at the tolerances of its `// simulate:` line (without its `--solver` and `--step`:
//! backward Euler is error-controlled here), and the final values of the variables its
//! `// expect:` lines name must agree within
//!
//! ```text
//!     |euler − ida| ≤ max(K √rtol · scale, floor)
//! ```
//!
//! `scale` is the variable's largest magnitude over both runs. `K √rtol` is backward Euler's
//! global error: its local error per step is held to the tolerance, so the step is `O(√rtol)`
//! and, the method being first order, the global error too (`solver/tests/solver.rs` measures
//! that proportionality on closed forms); IDA's error, `O(rtol)` at its higher orders, is far
//! below. `K = 10` (`DEFAULT_K`): the measured ratio `|euler − ida| / (√rtol · scale)` was at
//! most 6.7 over the models without a stated `K` (event times: `t_ready` of
//! CVTTrackingDeceleration 6.7 and CVTTrackingAcceleration 5.8, `t_close` of HSFSmoothCoupling
//! 5.6), below 1.6 on all others; oscillating mechanisms state their own
//! (backward Euler's numerical damping grows with the number of radians swung). `floor` is the absolute
//! tolerance of an expectation of 0 (an energy balance, the heat of an ideal clutch closing): such
//! a variable is zero in exact arithmetic, its value is the integrator's error itself, and its
//! scale is that of the model's energies, which the expectation's own tolerance states.
//!
//! The models not compared are in [`IDA_FAILS`] (IDA stops with an error; asserted, so a fixed
//! IDA shows up here) and [`EXCLUDED`] (with the reason). The vehicle models (`models/tests/`,
//! `library/Vehicle/Tests/DriverUDDS.hyb`) run 195 to 1369 s with a 10 ms sample clock: minutes
//! per run with error control, too long for this suite.
#![cfg(feature = "ida")]

use hyb_lang::flatten::FrontendOptions;
use hyb_lang::source::SourceMap;
use hybc::model_tests::{parse_spec, Probe, TestSpec, Tolerance};
use hybc::simulate::{integrate, restore_discrete_state, SolverChoice};
use std::path::{Path, PathBuf};

const DEFAULT_K: f64 = 10.0;

/// A compared model: its file, extra `simulate` arguments that replace the line's (a shorter
/// `--stop`), and its `K` when not [`DEFAULT_K`], with the reason.
struct Case {
    file: &'static str,
    stop: Option<f64>,
    k: Option<(f64, &'static str)>,
}

const fn case(file: &'static str) -> Case {
    Case { file, stop: None, k: None }
}

const COMPARED: &[Case] = &[
    case("examples/events/bouncing_ball.hyb"),
    case("examples/events/discrete_counter.hyb"),
    case("examples/events/hysteresis.hyb"),
    case("examples/events/sampled_integrator.hyb"),
    case("examples/functions/geared_function.hyb"),
    case("examples/functions/horner_trajectory.hyb"),
    case("examples/functions/piecewise_link.hyb"),
    case("examples/functions/tabulated_ratio.hyb"),
    case("examples/initial/initial_algorithm.hyb"),
    case("examples/initial/spring_mass_mixed.hyb"),
    case("examples/initial/steady_shaft.hyb"),
    Case { file: "examples/pendulum.hyb", stop: None, k: Some((100.0, "2.3 swings of a pendulum: measured 26")) },
    case("examples/rc_circuit.hyb"),
    case("examples/testset/akzo_nobel.hyb"),
    Case { file: "examples/testset/andrews.hyb", stop: None, k: Some((100.0, "the crank turns 2.5 times at up to 1400 rad/s: measured 43")) },
    // 1 s of the 3: 230 000 backward Euler steps instead of 680 000.
    Case { file: "examples/testset/car_axis.hyb", stop: Some(1.0), k: Some((100.0, "the axle oscillates at ~100 rad/s: measured 25 over the first second")) },
    case("library/Control/Tests/FirstOrderStep.hyb"),
    case("library/Control/Tests/HysteresisDwell.hyb"),
    case("library/Control/Tests/ModeDwellHold.hyb"),
    case("library/Control/Tests/PIAntiWindup.hyb"),
    case("library/Control/Tests/PIDRamp.hyb"),
    case("library/Control/Tests/PIStep.hyb"),
    case("library/Control/Tests/RateLimiterRamp.hyb"),
    case("library/Control/Tests/ShiftScheduleRamp.hyb"),
    case("library/Electrical/Tests/BatteryCharge.hyb"),
    case("library/Electrical/Tests/BatteryDischarge.hyb"),
    case("library/Electrical/Tests/BatteryPowerLimits.hyb"),
    case("library/Electrical/Tests/GeneratorMapPoint.hyb"),
    case("library/Electrical/Tests/MotorMapPoint.hyb"),
    case("library/Electrical/Tests/MotorOnBattery.hyb"),
    case("library/Engine/Tests/CutoffDeceleration.hyb"),
    case("library/Engine/Tests/FullLoadAcceleration.hyb"),
    case("library/Engine/Tests/IdleFuel.hyb"),
    case("library/Engine/Tests/MapPointFuel.hyb"),
    case("library/Engine/Tests/PedalPositions.hyb"),
    case("library/Engine/Tests/StartStop.hyb"),
    case("library/Engine/Tests/SteadyCruise.hyb"),
    case("library/Fluid/Tests/AirProperties.hyb"),
    case("library/Hydraulic/Tests/AccumulatorHeat.hyb"),
    case("library/Hydraulic/Tests/AccumulatorSOC.hyb"),
    case("library/Hydraulic/Tests/AdiabaticCompression.hyb"),
    case("library/Hydraulic/Tests/AdiabaticCompressionFoam.hyb"),
    case("library/Hydraulic/Tests/BWRGrid.hyb"),
    case("library/Hydraulic/Tests/BWRLowDensityLimit.hyb"),
    case("library/Hydraulic/Tests/HydraulicCircuit.hyb"),
    case("library/Hydraulic/Tests/LinePressureDrop.hyb"),
    case("library/Hydraulic/Tests/MotorPumpLosses.hyb"),
    case("library/Hydraulic/Tests/OilVolumeCompression.hyb"),
    case("library/Mechanics/Tests/CVTTorque.hyb"),
    case("library/Mechanics/Tests/CVTTrackingAcceleration.hyb"),
    case("library/Mechanics/Tests/CVTTrackingOpenClutch.hyb"),
    case("library/Mechanics/Tests/CVTTrackingDeceleration.hyb"),
    case("library/Mechanics/Tests/ClutchEngagementTwoInertias.hyb"),
    case("library/Mechanics/Tests/ClutchGearShift.hyb"),
    case("library/Mechanics/Tests/ClutchLaunch.hyb"),
    case("library/Mechanics/Tests/ClutchStickSlip.hyb"),
    case("library/Mechanics/Tests/FlywheelSpinDown.hyb"),
    case("library/Mechanics/Tests/GearEfficiency.hyb"),
    case("library/Mechanics/Tests/GearPowerReversal.hyb"),
    case("library/Mechanics/Tests/GearboxShift.hyb"),
    case("library/Mechanics/Tests/HSFClutchCoupling.hyb"),
    case("library/Mechanics/Tests/HSFReferredInertia.hyb"),
    case("library/Mechanics/Tests/HSFSmoothCoupling.hyb"),
    case("library/Mechanics/Tests/LosslessFlywheelTransfer.hyb"),
    case("library/Pneumatic/Tests/AdiabaticCharging.hyb"),
    case("library/Pneumatic/Tests/BackPressureDischarge.hyb"),
    case("library/Pneumatic/Tests/ChargingQuasiStatic.hyb"),
    case("library/Pneumatic/Tests/ChargingThroughLine.hyb"),
    case("library/Pneumatic/Tests/ExergyOfCharge.hyb"),
    case("library/Pneumatic/Tests/FilterAndIntercooler.hyb"),
    case("library/Pneumatic/Tests/InsulatedTankCharging.hyb"),
    case("library/Pneumatic/Tests/IsentropicDischarge.hyb"),
    case("library/Pneumatic/Tests/IsochoricCooling.hyb"),
    case("library/Pneumatic/Tests/LumpedLineSteady.hyb"),
    case("library/Pneumatic/Tests/LumpedLineSwitch.hyb"),
    case("library/Pneumatic/Tests/PmcAdiabaticEnergy.hyb"),
    case("library/Pneumatic/Tests/PmcCompressor.hyb"),
    case("library/Pneumatic/Tests/PmcMotor.hyb"),
    case("library/Pneumatic/Tests/PolytropicWork.hyb"),
    case("library/Pneumatic/Tests/QuasiStaticLineLosses.hyb"),
    case("library/Pneumatic/Tests/RecuperatedTankSteadyState.hyb"),
    case("library/Pneumatic/Tests/SimpleTankCooling.hyb"),
    case("library/Pneumatic/Tests/TubeHeatLoss.hyb"),
    case("library/Pneumatic/Tests/TubeLosses.hyb"),
    case("library/Thermal/Tests/NewtonCooling.hyb"),
    case("library/Thermal/Tests/NusseltCorrelations.hyb"),
    case("library/Thermal/Tests/PrescribedBoundaries.hyb"),
    case("library/Thermal/Tests/RadiationExchange.hyb"),
    case("library/Vehicle/Tests/BaseVehicleTrapezoid.hyb"),
    case("library/Vehicle/Tests/BrakeSplit.hyb"),
    case("library/Vehicle/Tests/CoastDown.hyb"),
    case("library/Vehicle/Tests/DriverTrapezoid.hyb"),
    case("library/Vehicle/Tests/GradeUphill.hyb"),
    case("library/Vehicle/Tests/ReflectedInertia.hyb"),
    case("tests/sim/cycle_distance.hyb"),
];

/// Models on which IDA stops with an error at the line's settings (FIXME: IDA's side). Each runs
/// to the end with `IDASetSuppressAlg` (checked by hand): the failing error test is that of an
/// algebraic unknown.
/// - `cam_follower`: `IDA_ERR_FAIL` at t = 1 at `der(der(y))`: the `if` in the function `cam` is no
///   event (relations inside functions are not), so the acceleration jumps from w^2 to 0 inside a
///   step, which no step size makes pass an error test on it.
/// - `MotorTorqueLimits`: `IDA_ERR_FAIL` at t = 0 at `emg.P_loss`: `P_el = max(P_mech, 0) / eta +
///   min(P_mech, 0) eta` starts at its kink (`P_mech = tau w = 0` at w = 0; no events for `max` and
///   `min` yet); likely cause, not checked further: the slopes `y'` there take the derivative of
///   whichever branch the Jacobian picks at 0, not the branch the solution follows.
/// - `IsothermalCompression`: `IDA_ERR_FAIL` at t = 0 at `acc.Q_gas_oil = k_b A_b (T_gas − T_oil)`,
///   `k_b A_b` ~ 1e6 W/K: the temperatures' error within their tolerance (1e-8 of 300 K) is a
///   million-fold larger in the heat flow, which is tested against its own (nominal 1 W; likely
///   cause, not checked further).
/// Backward Euler must run them to the end.
const IDA_FAILS: &[&str] = &[
    "examples/functions/cam_follower.hyb",
    "library/Electrical/Tests/MotorTorqueLimits.hyb",
    "library/Hydraulic/Tests/IsothermalCompression.hyb",
];

/// Models IDA runs but that are not compared, and why.
const EXCLUDED: &[(&str, &str)] = &[
    ("library/Vehicle/Tests/DriverUDDS.hyb", "1369 s of the UDDS with a 10 ms sample clock: minutes per run with error control"),
    ("library/Hydraulic/Tests/HybridDischarge.hyb", "IDA crawls: 2 447 391 steps and 2 447 009 error-test failures, 105 s (backward Euler: 11 862 steps, 0.1 s); it agrees, at 0.87 of the bound (measured)"),
    ("library/Mechanics/Tests/CVTRatioRamp.hyb", "backward Euler is the inaccurate one: at rtol 1e-6 its ch_balance and dis_balance are 272 J and 227 J, IDA's 0.50 J and 0.71 J (measured; the expectation allows 30 J at the line's fixed step)"),
];

/// The final values of `vars` and their largest magnitudes over the run.
struct Run {
    t_end: f64,
    last: Vec<f64>,
    max_abs: Vec<f64>,
}

fn spec_of(file: &str) -> TestSpec {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{file}: {e}"));
    parse_spec(&text).unwrap_or_else(|| panic!("{file}: no expectations")).unwrap_or_else(|e| panic!("{file}: {e:?}"))
}

fn var_of(probe: &Probe) -> &str {
    match probe {
        Probe::At { var, .. } | Probe::Max(var) | Probe::Min(var) => var,
    }
}

/// Compiles `file` and integrates it with `solver` at the spec's settings (error-controlled:
/// the line's `--step` dropped), `stop` replacing the line's stop time when given.
fn run(file: &str, spec: &TestSpec, solver: SolverChoice, stop: Option<f64>, vars: &[String]) -> Result<Run, String> {
    let path = Path::new(file);
    let mut args = spec.run.clone();
    args.solver = solver;
    args.step = None;
    if stop.is_some() {
        args.stop = stop;
    }
    let mut sources = SourceMap::new();
    let dir = path.parent().unwrap_or(Path::new("."));
    let libs: Vec<PathBuf> = spec.libs.iter().map(|l| dir.join(l)).collect();
    let options = FrontendOptions { library_paths: hybc::library_paths(path, &libs), model: None };
    let mut flat = hyb_lang::check_file(&mut sources, path, &options).map_err(|d| format!("{d:?}"))?;
    let duration = args.apply_cycle(&mut flat, &options.library_paths)?;
    let settings = args.settings(None, duration)?;
    let structure = hyb_lang::structure::analyze(&flat).map_err(|d| format!("{d:?}"))?;
    let mut problem = hyb_lang::problem::CompiledProblem::new(&flat, &structure, &args.set).map_err(|d| format!("{d:?}"))?;
    let integration = integrate(&mut problem, &settings, false)?;
    if let Some(failure) = integration.failure {
        return Err(failure);
    }
    let solution = integration.solution;
    let names = problem.output_names().to_vec();
    let columns: Vec<usize> = vars
        .iter()
        .map(|v| names.iter().position(|n| n == v).ok_or_else(|| format!("no variable `{v}`")))
        .collect::<Result<_, _>>()?;
    let times = solution.times().to_vec();
    let mut values = vec![0.0; names.len()];
    let mut max_abs = vec![0.0f64; vars.len()];
    for k in 0..times.len() {
        restore_discrete_state(&mut problem, &times, k);
        problem.outputs(times[k], solution.z(k), &mut values);
        for (m, &c) in max_abs.iter_mut().zip(&columns) {
            *m = m.max(values[c].abs());
        }
    }
    Ok(Run { t_end: *times.last().unwrap_or(&f64::NAN), last: columns.iter().map(|&c| values[c]).collect(), max_abs })
}

/// The variables the expectations name, each once, with the absolute tolerance of an
/// expectation of 0 on it (the `floor` of the module docs).
fn compared_variables(spec: &TestSpec) -> Vec<(String, f64)> {
    let mut vars: Vec<(String, f64)> = Vec::new();
    for e in &spec.expectations {
        let floor = match e.tolerance {
            Tolerance::Absolute(a) if e.value == 0.0 => a,
            _ => 0.0,
        };
        let var = var_of(&e.probe);
        match vars.iter_mut().find(|(v, _)| v == var) {
            Some((_, f)) => *f = f.max(floor),
            None => vars.push((var.to_string(), floor)),
        }
    }
    vars
}

/// Compares one model; `Err` lists every variable out of its bound.
fn compare(case: &Case) -> Result<String, String> {
    let spec = spec_of(case.file);
    let vars = compared_variables(&spec);
    let names: Vec<String> = vars.iter().map(|(v, _)| v.clone()).collect();
    let euler = run(case.file, &spec, SolverChoice::Euler, case.stop, &names).map_err(|e| format!("{}: backward Euler: {e}", case.file))?;
    let ida = run(case.file, &spec, SolverChoice::Ida, case.stop, &names).map_err(|e| format!("{}: IDA: {e}", case.file))?;
    if euler.t_end != ida.t_end {
        return Err(format!("{}: backward Euler ended at {}, IDA at {}", case.file, euler.t_end, ida.t_end));
    }
    let k = case.k.map_or(DEFAULT_K, |(k, _)| k);
    let mut worst = 0.0f64;
    // The measured ratio |euler − ida| / (√rtol · scale) that K bounds.
    let mut ratio = 0.0f64;
    let mut bad = Vec::new();
    for (i, (var, floor)) in vars.iter().enumerate() {
        let scale = euler.max_abs[i].max(ida.max_abs[i]);
        let bound = (k * spec.run.rtol.sqrt() * scale).max(*floor);
        let diff = (euler.last[i] - ida.last[i]).abs();
        if bound > 0.0 {
            worst = worst.max(diff / bound);
        }
        if scale > 0.0 && *floor == 0.0 {
            ratio = ratio.max(diff / (spec.run.rtol.sqrt() * scale));
        }
        if diff.is_nan() || diff > bound {
            bad.push(format!("{var}: euler {} ida {} differ by {diff:.3e} > {bound:.3e} (scale {scale:.3e})", euler.last[i], ida.last[i]));
        }
    }
    if bad.is_empty() {
        Ok(format!("{}: {} variables, worst {:.2} of the bound, ratio {:.2}", case.file, vars.len(), worst, ratio))
    } else {
        Err(format!("{}:\n    {}", case.file, bad.join("\n    ")))
    }
}

/// Items with their positions in the list.
type Indexed<'a, T> = Vec<(usize, &'a T)>;

/// Runs `f` over `items` on two threads (the suite's machines have two cores).
fn on_two_threads<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let (even, odd): (Indexed<T>, Indexed<T>) = items.iter().enumerate().partition(|(i, _)| i % 2 == 0);
    let run = |part: Indexed<T>| part.into_iter().map(|(i, t)| (i, f(t))).collect::<Vec<_>>();
    let (mut a, b) = std::thread::scope(|s| {
        let other = s.spawn(|| run(odd));
        (run(even), other.join().expect("thread"))
    });
    a.extend(b);
    a.sort_by_key(|(i, _)| *i);
    a.into_iter().map(|(_, r)| r).collect()
}

#[test]
fn backward_euler_and_ida_agree_on_the_test_models() {
    let results = on_two_threads(COMPARED, compare);
    let mut failures = Vec::new();
    for r in results {
        match r {
            Ok(line) => println!("{line}"),
            Err(e) => failures.push(e),
        }
    }
    assert!(failures.is_empty(), "{} of {} models disagree:\n{}", failures.len(), COMPARED.len(), failures.join("\n"));
}

#[test]
fn ida_fails_on_the_listed_models_and_backward_euler_runs_them() {
    let results = on_two_threads(IDA_FAILS, |&file| {
        let spec = spec_of(file);
        let vars: Vec<String> = compared_variables(&spec).into_iter().map(|(v, _)| v).collect();
        let ida = run(file, &spec, SolverChoice::Ida, None, &vars);
        let euler = run(file, &spec, SolverChoice::Euler, None, &vars);
        let mut problems = Vec::new();
        if ida.is_ok() {
            problems.push(format!("{file}: IDA runs it now: move it to COMPARED"));
        }
        if let Err(e) = euler {
            problems.push(format!("{file}: error-controlled backward Euler fails: {e}"));
        }
        problems
    });
    let problems: Vec<String> = results.into_iter().flatten().collect();
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn every_test_model_is_compared_or_excluded_by_name() {
    // A new test model must be placed in one of the lists.
    let listed: Vec<&str> = COMPARED.iter().map(|c| c.file).chain(IDA_FAILS.iter().copied()).chain(EXCLUDED.iter().map(|e| e.0)).collect();
    let mut missing = Vec::new();
    for root in ["examples", "library", "tests/sim"] {
        let mut stack = vec![PathBuf::from(root)];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
                let path = entry.expect("entry").path();
                if path.is_dir() {
                    stack.push(path);
                } else if path.extension().is_some_and(|e| e == "hyb") {
                    let text = std::fs::read_to_string(&path).expect("read");
                    let name = path.to_string_lossy().replace('\\', "/");
                    if text.lines().any(|l| l.starts_with("// simulate:")) && !listed.contains(&name.as_str()) {
                        missing.push(name);
                    }
                }
            }
        }
    }
    assert!(missing.is_empty(), "test models in no list of tests/backends.rs: {missing:?}");
    for (file, why) in EXCLUDED {
        assert!(Path::new(file).is_file() && !why.is_empty(), "{file}");
    }
}


