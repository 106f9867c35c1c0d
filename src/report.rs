//! The run report: fuel economy per drive-cycle phase (uncorrected and corrected for the stored
//! energy), mean engine and hybrid efficiencies, the driver's speed error, and the energy
//! analysis at the primary AMT shaft with its closure (design document Fig. 4.4.1.4).
//!
//! The report reads the *report variables* of a model (models/README.md, "Report variables"):
//! top-level names such as `fuel_volume_l`, `distance`, `v_err`, `E_stored`, `E_direct_traction`.
//! A variable the model lacks makes its part of the report "not available" (`null` in the JSON),
//! never an error. Values are taken at every solver point of the run (not only the `--interval`
//! grid): phase boundaries by linear interpolation between the points around them, the speed
//! error's maximum over all points and its RMS by the trapezoid rule in time.
//!
//! # SOC correction by the stored-energy balance
//! UN ECE R101 Annex 8 (hybrids that are not externally chargeable) corrects the measured fuel
//! consumption to a zero balance of the storage; its reference method is the regression over
//! several tests of its Appendix 2 ([`regression`], `hybc simulate --r101`; the fit is accepted
//! when r^2 >= 0.64, the threshold the issue states: the R101 text itself was not found with the
//! search tools, so the paragraph is not checked). For a single run the report gives, in its place, the correction by the
//! stored-energy balance that the design document uses (eq. 3.1.7, the fuel equivalent of the
//! stored energy):
//!
//! `V_corr = V - s dE_stored / e_V`, with `e_V = E_fuel / fuel_volume_l` the fuel energy per litre
//! of the run (LHV times density, read from the model's own flows) and `s` the model's top-level
//! parameter `s_nom` (the ECMS nominal equivalence factor, as `models/hev_case1.hyb` corrects)
//! or, without one, `1 / eta_engine` of the run (the fuel the engine would have burnt to put that
//! energy into the storage at its mean efficiency, a lower bound of the equivalent).
//! A storage that ends fuller than it started (dE_stored > 0) lowers the corrected fuel.
//!
//! # JSON (`"report"` in `<model>.summary.json`)
//! Stable fields (every number in SI units unless named otherwise; `null` = not available):
//! - `cycle`: the drive cycle's name or `null` (no `--cycle`);
//! - `phases`: rows `{name, start_s, end_s, complete, distance_m, fuel_l, fuel_economy_l_100km,
//!   fuel_economy_corrected_l_100km, delta_E_stored_J, soc_start, soc_end, eta_engine,
//!   v_err_max_mps, v_err_rms_mps}`; the cycle's phases, then the whole run (name = the cycle's
//!   name, or `run`);
//! - `correction`: `{method, factor, fuel_energy_J_per_l}` of the energy-balance correction;
//! - `driver`: `{v_err_max_mps, v_err_rms_mps}` over the whole run;
//! - `eta_engine_mean`, `eta_hybrid_mean`: final values (eq. 4.4.1.1), or computed;
//! - `energy`: `{flows: [{name, position, value_J}], traction_J, closure_error_J,
//!   closure_error_rel, closure_ok}` (the flows of Fig. 4.4.1.4 at the end of the run);
//! - `missing`: the report variables the model does not have.

#![allow(non_snake_case)] // JSON field names carry their SI unit (`_J`), as the CSV headers do.

use crate::cycles::Phase;
use serde::Serialize;
use std::collections::BTreeMap;

/// Closure tolerance of the shaft energy balance, relative to the traction energy.
pub const CLOSURE_TOLERANCE: f64 = 0.005;

/// The report variables a model may declare (top level).
pub const REPORT_VARIABLES: [&str; 25] = [
    "v_cycle",
    "v_err",
    "distance",
    "fuel_volume_l",
    "fuel_economy",
    "soc",
    "E_stored",
    "E_fuel",
    "E_engine",
    "E_recharge",
    "E_direct_traction",
    "E_hybrid_traction",
    "E_regen",
    "E_mech_brake",
    "E_mech_brake_wheel",
    "E_engine_brake",
    "E_engine_brake_shaft",
    "E_aero",
    "E_rolling",
    "E_driveline_loss",
    "E_kinetic",
    "eta_engine_mean",
    "eta_hybrid_mean",
    "soc_start",
    "s_nom",
];

/// Report variables whose absence is not worth a mention (`missing` leaves them out).
const OPTIONAL_REPORT_VARIABLES: [&str; 4] = ["E_engine_brake_shaft", "E_mech_brake_wheel", "soc_start", "s_nom"];

/// Time series of the report variables at every solver point.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub times: Vec<f64>,
    pub values: BTreeMap<String, Vec<f64>>,
    /// Top-level parameters the report reads (`s_nom`, `eta_driveline`, `soc_start`).
    pub parameters: BTreeMap<String, f64>,
}

/// Collects a [`Series`] from the points of a run as they are computed.
pub struct SeriesBuilder {
    /// Output index of each column.
    wanted: Vec<usize>,
    names: Vec<String>,
    parameters: BTreeMap<String, f64>,
    times: Vec<f64>,
    columns: Vec<Vec<f64>>,
    out: Vec<f64>,
}

impl SeriesBuilder {
    /// For the report variables of `problem` (its top-level parameters among them are read now).
    pub fn new(problem: &hyb_lang::problem::CompiledProblem) -> SeriesBuilder {
        let mut parameters = BTreeMap::new();
        for (name, value) in problem.known_values() {
            if matches!(name.as_str(), "s_nom" | "eta_driveline" | "soc_start") {
                parameters.insert(name.clone(), *value);
            }
        }
        let (wanted, names): (Vec<usize>, Vec<String>) = problem
            .output_names()
            .iter()
            .enumerate()
            .filter(|(_, n)| REPORT_VARIABLES.contains(&n.as_str()) && !parameters.contains_key(*n))
            .map(|(i, n)| (i, n.clone()))
            .unzip();
        SeriesBuilder { columns: vec![Vec::new(); wanted.len()], wanted, names, parameters, times: Vec::new(), out: vec![0.0; problem.output_names().len()] }
    }

    /// The point `(t, z)` of a running solver (see [`hyb_solver::Observer`]).
    pub fn push(&mut self, problem: &mut hyb_lang::problem::CompiledProblem, t: f64, z: &[f64], before_events: bool) {
        problem.outputs_during_run(t, z, before_events, &mut self.out);
        self.times.push(t);
        for (c, &i) in self.columns.iter_mut().zip(&self.wanted) {
            c.push(self.out[i]);
        }
    }

    pub fn finish(self) -> Series {
        Series { times: self.times, values: self.names.into_iter().zip(self.columns).collect(), parameters: self.parameters }
    }
}

impl Series {
    fn get(&self, name: &str) -> Option<&[f64]> {
        self.values.get(name).map(Vec::as_slice)
    }

    /// The value of `name` at time `t` (linear between the points around it; at an event time
    /// the value after the event); `None` outside the run or without the variable.
    fn at(&self, name: &str, t: f64) -> Option<f64> {
        let v = self.get(name)?;
        let times = &self.times;
        let last = *times.last()?;
        if t < times[0] - 1e-9 || t > last + 1e-9 {
            return None;
        }
        let j = times.partition_point(|&x| x <= t).clamp(1, times.len()) - 1;
        let k = (j + 1).min(times.len() - 1);
        let (t0, t1) = (times[j], times[k]);
        let a = if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 0.0 };
        Some(v[j] + a * (v[k] - v[j]))
    }

    fn end(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    fn delta(&self, name: &str, start: f64, end: f64) -> Option<f64> {
        Some(self.at(name, end)? - self.at(name, start)?)
    }

    /// Max |v_err| and the time-weighted RMS of v_err over [start, end] (trapezoid rule between
    /// the solver points; the two points at an event time span no time).
    fn speed_error(&self, start: f64, end: f64) -> Option<(f64, f64)> {
        let e = self.get("v_err")?;
        let (mut max, mut int, mut span) = (0.0f64, 0.0, 0.0);
        for k in 0..self.times.len() {
            let t = self.times[k];
            if t >= start - 1e-9 && t <= end + 1e-9 {
                max = max.max(e[k].abs());
            }
            if k > 0 {
                let (t0, t1) = (self.times[k - 1].max(start), t.min(end));
                if t1 > t0 {
                    int += 0.5 * (e[k - 1] * e[k - 1] + e[k] * e[k]) * (t1 - t0);
                    span += t1 - t0;
                }
            }
        }
        (span > 0.0).then(|| (max, (int / span).sqrt()))
    }
}

/// One row of the phase table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PhaseRow {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
    /// False when the run stopped (or failed) before the phase's end; the row then covers the
    /// part reached.
    pub complete: bool,
    pub distance_m: Option<f64>,
    pub fuel_l: Option<f64>,
    pub fuel_economy_l_100km: Option<f64>,
    pub fuel_economy_corrected_l_100km: Option<f64>,
    pub delta_E_stored_J: Option<f64>,
    pub soc_start: Option<f64>,
    pub soc_end: Option<f64>,
    pub eta_engine: Option<f64>,
    pub v_err_max_mps: Option<f64>,
    pub v_err_rms_mps: Option<f64>,
}

/// How the energy-balance correction was made.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Correction {
    /// `s_nom` (the model's equivalence factor) or `1/eta_engine` (the run's mean engine
    /// efficiency).
    pub method: String,
    /// The factor s of `V_corr = V - s dE_stored / e_V`.
    pub factor: f64,
    /// e_V = E_fuel / fuel_volume_l, J per litre.
    pub fuel_energy_J_per_l: f64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Driver {
    pub v_err_max_mps: f64,
    pub v_err_rms_mps: f64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Flow {
    pub name: String,
    /// Position in Fig. 4.4.1.4 (Fig. 2.4.4 for engine braking); empty for the others.
    pub position: String,
    pub value_J: f64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Energy {
    pub flows: Vec<Flow>,
    /// E_direct_traction + E_hybrid_traction.
    pub traction_J: f64,
    /// (E_direct + E_hybrid - E_regen - E_engine_brake) - (E_aero + E_rolling + brake work at
    /// the wheels + E_driveline_loss + change of E_kinetic).
    pub closure_error_J: f64,
    pub closure_error_rel: f64,
    pub closure_ok: bool,
}

/// The report of one run.
#[derive(Clone, Debug, Serialize, PartialEq, Default)]
pub struct Report {
    pub cycle: Option<String>,
    pub phases: Vec<PhaseRow>,
    pub correction: Option<Correction>,
    pub driver: Option<Driver>,
    pub eta_engine_mean: Option<f64>,
    pub eta_hybrid_mean: Option<f64>,
    pub energy: Option<Energy>,
    pub missing: Vec<String>,
}

/// Computes the report of a run from its series and the drive cycle's phases (`cycle`: its name
/// and phases; `None` for a run without `--cycle`: one row over the whole run).
pub fn compute(series: &Series, cycle: Option<(&str, &[Phase])>) -> Report {
    let end = series.end();
    let mut spans: Vec<(String, f64, f64)> = Vec::new();
    if let Some((_, phases)) = cycle {
        // A single-phase cycle's phase is the whole run: listed once.
        if phases.len() > 1 {
            spans.extend(phases.iter().map(|p| (p.name.clone(), p.start, p.end)));
        }
    }
    let total_end = match cycle {
        Some((_, phases)) => phases.last().map_or(end, |p| p.end),
        None => end,
    };
    spans.push((cycle.map_or("run".to_string(), |(n, _)| n.to_string()), 0.0, total_end));

    let correction = correction(series, end);
    let phases = spans
        .into_iter()
        .filter(|(_, start, _)| *start < end || end == 0.0)
        .map(|(name, start, stop)| phase_row(series, &name, start, stop, correction.as_ref()))
        .collect();
    let driver = series.speed_error(0.0, end).map(|(m, r)| Driver { v_err_max_mps: m, v_err_rms_mps: r });
    let final_of = |n: &str| series.get(n).and_then(|v| v.last().copied());
    let eta_engine_mean = final_of("eta_engine_mean").or_else(|| ratio(final_of("E_engine")?, final_of("E_fuel")?));
    let missing = REPORT_VARIABLES
        .iter()
        .filter(|n| !OPTIONAL_REPORT_VARIABLES.contains(n))
        .filter(|n| !series.values.contains_key(**n) && !series.parameters.contains_key(**n))
        .map(|n| n.to_string())
        .collect();
    Report {
        cycle: cycle.map(|(n, _)| n.to_string()),
        phases,
        correction,
        driver,
        eta_engine_mean,
        eta_hybrid_mean: final_of("eta_hybrid_mean"),
        energy: energy(series),
        missing,
    }
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b.abs() > 0.0 && a.is_finite() && b.is_finite()).then(|| a / b)
}

/// The energy-balance correction's factor and the fuel energy per litre (module doc).
fn correction(series: &Series, end: f64) -> Option<Correction> {
    series.get("E_stored")?;
    let e_fuel = series.delta("E_fuel", 0.0, end)?;
    let volume = series.delta("fuel_volume_l", 0.0, end)?;
    let e_v = ratio(e_fuel, volume)?;
    let (method, factor) = match series.parameters.get("s_nom") {
        Some(&s) => ("s_nom".to_string(), s),
        None => ("1/eta_engine".to_string(), 1.0 / ratio(series.delta("E_engine", 0.0, end)?, e_fuel)?),
    };
    (factor.is_finite() && factor > 0.0).then_some(Correction { method, factor, fuel_energy_J_per_l: e_v })
}

fn phase_row(series: &Series, name: &str, start: f64, stop: f64, correction: Option<&Correction>) -> PhaseRow {
    let end = stop.min(series.end());
    let complete = stop <= series.end() + 1e-9;
    let distance = series.delta("distance", start, end);
    let fuel = series.delta("fuel_volume_l", start, end);
    let per_100km = |litres: f64| distance.and_then(|d| (d > 0.0).then(|| litres / (d / 1e5)));
    let d_stored = series.delta("E_stored", start, end);
    let corrected = match (fuel, d_stored, correction) {
        (Some(v), Some(de), Some(c)) => per_100km(v - c.factor * de / c.fuel_energy_J_per_l),
        _ => None,
    };
    let eta = match (series.delta("E_engine", start, end), series.delta("E_fuel", start, end)) {
        (Some(w), Some(f)) if f > 0.0 => Some(w / f),
        _ => None,
    };
    let err = series.speed_error(start, end);
    PhaseRow {
        name: name.to_string(),
        start_s: start,
        end_s: stop,
        complete,
        distance_m: distance,
        fuel_l: fuel,
        fuel_economy_l_100km: fuel.and_then(per_100km),
        fuel_economy_corrected_l_100km: corrected,
        delta_E_stored_J: d_stored,
        soc_start: series.at("soc", start),
        soc_end: series.at("soc", end),
        eta_engine: eta,
        v_err_max_mps: err.map(|e| e.0),
        v_err_rms_mps: err.map(|e| e.1),
    }
}

/// The flows of Fig. 4.4.1.4 at the end of the run and the closure of the shaft balance
/// (models/README.md, "Report variables"). Needs at least E_direct_traction, E_aero, E_rolling
/// and E_kinetic; the others count as 0 when absent. The friction-brake work at the wheels is
/// `E_mech_brake_wheel` when the model has it, else `eta_driveline E_mech_brake`; engine braking
/// at the shaft is `E_engine_brake_shaft` when the model has it (a model whose `E_engine_brake`
/// is taken at the engine flange, upstream of an engine inertia), else `E_engine_brake`.
fn energy(series: &Series) -> Option<Energy> {
    let end = series.end();
    let d = |n: &str| series.delta(n, 0.0, end);
    let d0 = |n: &str| d(n).unwrap_or(0.0);
    let direct = d("E_direct_traction")?;
    let aero = d("E_aero")?;
    let rolling = d("E_rolling")?;
    let kinetic = d("E_kinetic")?;
    let hybrid = d0("E_hybrid_traction");
    let regen = d0("E_regen");
    let engine_brake = d("E_engine_brake_shaft").unwrap_or_else(|| d0("E_engine_brake"));
    let brake_wheel = match d("E_mech_brake_wheel") {
        Some(w) => w,
        None => match (d("E_mech_brake"), series.parameters.get("eta_driveline")) {
            (Some(b), Some(eta)) => eta * b,
            (None, _) => 0.0,
            (Some(_), None) => return None,
        },
    };
    let loss = d0("E_driveline_loss");
    let traction = direct + hybrid;
    let error = (direct + hybrid - regen - engine_brake) - (aero + rolling + brake_wheel + loss + kinetic);
    let rel = if traction > 0.0 { error / traction } else { 0.0 };
    let mut flows = Vec::new();
    for (name, position) in [
        ("E_fuel", "4"),
        ("E_engine", ""),
        ("E_recharge", "5"),
        ("E_direct_traction", "6"),
        ("E_hybrid_traction", "7"),
        ("E_regen", "8"),
        ("E_mech_brake", "9"),
        ("E_engine_brake", "2 (Fig. 2.4.4)"),
        ("E_engine_brake_shaft", "2, at the shaft"),
        ("E_aero", "10"),
        ("E_rolling", "11"),
        ("E_driveline_loss", ""),
        ("E_kinetic", "change"),
    ] {
        if let Some(v) = d(name) {
            flows.push(Flow { name: name.into(), position: position.into(), value_J: v });
        }
    }
    Some(Energy { flows, traction_J: traction, closure_error_J: error, closure_error_rel: rel, closure_ok: rel.abs() < CLOSURE_TOLERANCE })
}

fn opt(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "n/a".into(),
    }
}

fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{:.1} %", v * 100.0),
        _ => "n/a".into(),
    }
}

/// The printed report: the phase table, the correction, the driver, the efficiencies and the
/// energy analysis.
pub fn render(report: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    // A model with none of the report variables (a component test, a Test Set problem) has no
    // report to show: one line says so instead of a table of dashes.
    if report.missing.len() == REPORT_VARIABLES.len() - OPTIONAL_REPORT_VARIABLES.len() {
        s.push_str("report: none (the model has none of the report variables of models/README.md)\n");
        return s;
    }
    let _ = writeln!(s, "report{}:", report.cycle.as_ref().map_or(String::new(), |c| format!(" ({c})")));
    let _ = writeln!(
        s,
        "  {:<8} {:>9} {:>9} {:>9} {:>11} {:>11} {:>12} {:>7} {:>8} {:>8}",
        "phase", "time s", "dist km", "fuel l", "l/100km", "corrected", "dE_stored kJ", "eta_e %", "err max", "err rms"
    );
    for p in &report.phases {
        let _ = writeln!(
            s,
            "  {:<8} {:>9} {:>9} {:>9} {:>11} {:>11} {:>12} {:>7} {:>8} {:>8}{}",
            p.name,
            format!("{:.0}-{:.0}", p.start_s, p.end_s),
            opt(p.distance_m.map(|d| d / 1e3), 3),
            opt(p.fuel_l, 4),
            opt(p.fuel_economy_l_100km, 3),
            opt(p.fuel_economy_corrected_l_100km, 3),
            opt(p.delta_E_stored_J.map(|e| e / 1e3), 1),
            opt(p.eta_engine.map(|e| e * 100.0), 1),
            opt(p.v_err_max_mps, 3),
            opt(p.v_err_rms_mps, 3),
            if p.complete { "" } else { "  (incomplete)" }
        );
    }
    if let Some(c) = &report.correction {
        let _ = writeln!(
            s,
            "  corrected = fuel - s dE_stored / e_V, s = {:.3} ({}), e_V = {:.2} MJ/l (eq. 3.1.7)",
            c.factor,
            c.method,
            c.fuel_energy_J_per_l / 1e6
        );
    }
    let _ = writeln!(
        s,
        "  mean engine efficiency {}, mean hybrid efficiency (eq. 4.4.1.1) {}",
        pct(report.eta_engine_mean),
        pct(report.eta_hybrid_mean)
    );
    match &report.driver {
        Some(d) => {
            let _ = writeln!(s, "  driver: speed error max {:.3} m/s ({:.2} km/h), RMS {:.3} m/s", d.v_err_max_mps, d.v_err_max_mps * 3.6, d.v_err_rms_mps);
        }
        None => s.push_str("  driver: not available (no `v_err`)\n"),
    }
    match &report.energy {
        Some(e) => {
            s.push_str("  energy at the primary AMT shaft (Fig. 4.4.1.4), kJ:");
            for f in &e.flows {
                let _ = write!(s, " {} {:.1};", f.name.trim_start_matches("E_"), f.value_J / 1e3);
            }
            s.push('\n');
            let _ = writeln!(
                s,
                "  closure error {:.1} kJ = {:.3} % of the traction energy ({})",
                e.closure_error_J / 1e3,
                e.closure_error_rel * 100.0,
                if e.closure_ok { "ok, < 0.5 %" } else { "EXCEEDS 0.5 %" }
            );
        }
        None => s.push_str("  energy analysis: not available (needs E_direct_traction, E_aero, E_rolling, E_kinetic)\n"),
    }
    if !report.missing.is_empty() {
        let _ = writeln!(s, "  not in the model: {}", report.missing.join(", "));
    }
    s
}

/// The phase rows as CSV (`<model>.report.csv`).
pub fn phases_csv(report: &Report) -> String {
    let mut s = String::from(
        "phase,start_s,end_s,complete,distance_m,fuel_l,fuel_economy_l_100km,fuel_economy_corrected_l_100km,delta_E_stored_J,soc_start,soc_end,eta_engine,v_err_max_mps,v_err_rms_mps\n",
    );
    let f = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:e}"));
    for p in &report.phases {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            p.name,
            p.start_s,
            p.end_s,
            p.complete,
            f(p.distance_m),
            f(p.fuel_l),
            f(p.fuel_economy_l_100km),
            f(p.fuel_economy_corrected_l_100km),
            f(p.delta_E_stored_J),
            f(p.soc_start),
            f(p.soc_end),
            f(p.eta_engine),
            f(p.v_err_max_mps),
            f(p.v_err_rms_mps)
        ));
    }
    s
}

/// The UN ECE R101 Annex 8 regression: fuel consumption against the stored-energy balance over
/// runs at several initial SOCs, per phase.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Regression {
    /// Runs: `soc_start`, and per phase (same order as `phases`) the balance and fuel economy.
    pub runs: Vec<RegressionRun>,
    pub phases: Vec<PhaseRegression>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RegressionRun {
    pub soc_start: f64,
    pub error: Option<String>,
    /// Per phase: (the stored-energy balance over the phase in J, fuel economy in l/100 km).
    pub points: Vec<Option<(f64, f64)>>,
}

/// Least-squares line `fe = fe_0 + slope dE` over the runs for one phase.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PhaseRegression {
    pub name: String,
    pub n: usize,
    /// Fuel economy at zero energy balance, l/100 km.
    pub fuel_economy_at_zero_balance_l_100km: Option<f64>,
    /// l/100 km per J.
    pub slope_l_100km_per_J: Option<f64>,
    pub r_squared: Option<f64>,
    /// R101 Annex 8 Appendix 2 requires r^2 >= 0.64 for the regression to be used.
    pub r_squared_ok: Option<bool>,
}

/// The least-squares line through `(x, y)`: `(intercept, slope, r^2)`; `None` with fewer than
/// two distinct x.
pub fn linear_fit(points: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let r2 = if syy > 0.0 { sxy * sxy / (sxx * syy) } else { 1.0 };
    Some((my - slope * mx, slope, r2))
}

/// Regression over runs: `runs[i] = (soc_start, Ok(report) | Err(message))`.
pub fn regression(runs: &[(f64, Result<Report, String>)]) -> Regression {
    let names: Vec<String> = runs.iter().find_map(|(_, r)| r.as_ref().ok()).map(|r| r.phases.iter().map(|p| p.name.clone()).collect()).unwrap_or_default();
    let runs_out: Vec<RegressionRun> = runs
        .iter()
        .map(|(soc, r)| match r {
            Ok(rep) => RegressionRun {
                soc_start: *soc,
                error: None,
                points: names
                    .iter()
                    .map(|n| {
                        let p = rep.phases.iter().find(|p| &p.name == n)?;
                        Some((p.delta_E_stored_J?, p.fuel_economy_l_100km?))
                    })
                    .collect(),
            },
            Err(e) => RegressionRun { soc_start: *soc, error: Some(e.clone()), points: vec![None; names.len()] },
        })
        .collect();
    let phases = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let pts: Vec<(f64, f64)> = runs_out.iter().filter_map(|r| r.points[i]).collect();
            let fit = linear_fit(&pts);
            PhaseRegression {
                name: name.clone(),
                n: pts.len(),
                fuel_economy_at_zero_balance_l_100km: fit.map(|f| f.0),
                slope_l_100km_per_J: fit.map(|f| f.1),
                r_squared: fit.map(|f| f.2),
                r_squared_ok: fit.map(|f| f.2 >= 0.64),
            }
        })
        .collect();
    Regression { runs: runs_out, phases }
}

/// The printed regression.
pub fn render_regression(r: &Regression) -> String {
    use std::fmt::Write;
    let mut s = String::from("UN ECE R101 Annex 8 regression (fuel consumption vs stored-energy balance):\n");
    for run in &r.runs {
        let _ = write!(s, "  soc_start {:.3}:", run.soc_start);
        match &run.error {
            Some(e) => {
                let _ = write!(s, " failed: {e}");
            }
            None => {
                for (name, p) in r.phases.iter().zip(&run.points) {
                    match p {
                        Some((de, fe)) => {
                            let _ = write!(s, "  {} {:.3} l/100km at {:.1} kJ", name.name, fe, de / 1e3);
                        }
                        None => {
                            let _ = write!(s, "  {} n/a", name.name);
                        }
                    }
                }
            }
        }
        s.push('\n');
    }
    for p in &r.phases {
        let _ = writeln!(
            s,
            "  {:<8} at zero balance {} l/100km, slope {} l/100km per MJ, r^2 {}{} ({} runs)",
            p.name,
            opt(p.fuel_economy_at_zero_balance_l_100km, 3),
            opt(p.slope_l_100km_per_J.map(|k| k * 1e6), 4),
            opt(p.r_squared, 4),
            match p.r_squared_ok {
                Some(true) => " >= 0.64 ok",
                Some(false) => " < 0.64: R101 does not accept this regression",
                None => "",
            },
            p.n
        );
    }
    s
}
