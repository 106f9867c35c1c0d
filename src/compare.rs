//! Runs without result files, in parallel: the UN ECE R101 regression over initial SOCs
//! (`hybc simulate --r101`) and `hybc compare`, the Table 8.2-style table of several models.
//!
//! `hybc compare` (design document Table 8.2): per model and drive-cycle phase the fuel economy
//! FE in l/100 km (SOC-corrected by the stored-energy balance where the model has `E_stored`,
//! see `src/report.rs`; uncorrected otherwise) and the improvement over the base vehicle
//! `dFE = (FE_base - FE) / FE_base` in % (Table 8.2's sign: positive = less fuel), the
//! uncorrected FE, the mean engine and hybrid efficiencies, the closure of the energy balance
//! and the driver's largest speed error. A model that fails is a row with its error.

use crate::cli::RunArgs;
use crate::report::{Report, SeriesBuilder};
use hyb_lang::problem::{CompiledProblem, ParameterOverride};
use hyb_lang::source::SourceMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A model compiled up to the structure, with its run settings and drive cycle.
pub struct Prepared {
    pub flat: hyb_lang::flat::FlatModel,
    pub structure: hyb_lang::structure::Structure,
    pub cycle: Option<crate::cycles::DriveCycle>,
    pub settings: crate::simulate::RunSettings,
}

/// Front end, drive cycle and structure of `file`; errors as rendered text.
pub fn prepare(file: &Path, model: Option<String>, libs: &[PathBuf], run: &RunArgs) -> Result<Prepared, String> {
    let mut sources = SourceMap::new();
    let options = hyb_lang::flatten::FrontendOptions { library_paths: crate::library_paths(file, libs), model };
    let render = |sources: &SourceMap, d: &[hyb_lang::diagnostic::Diagnostic]| crate::render::render_to_string(sources, d);
    let mut flat = hyb_lang::check_file(&mut sources, file, &options).map_err(|d| render(&sources, &d))?;
    let cycle = run.load_cycle(&options.library_paths)?;
    if let Some(c) = &cycle {
        crate::simulate::replace_cycle_table(&mut flat, c)?;
    }
    let settings = run.settings(Some("time".into()), cycle.as_ref().map(|c| c.duration()))?;
    let settings = crate::simulate::RunSettings { vars: None, ..settings };
    let structure = hyb_lang::structure::analyze(&flat).map_err(|d| render(&sources, &d))?;
    Ok(Prepared { flat, structure, cycle, settings })
}

/// The outcome of one run without files: the report, the solver's failure if it stopped early,
/// the wall time.
pub struct Outcome {
    pub report: Report,
    pub failure: Option<String>,
    pub seconds: f64,
    /// The model's parameter `soc_start`, if it has one (the centre of the R101 levels).
    pub soc_start: Option<f64>,
}

impl Prepared {
    pub fn compile(&self, overrides: &[ParameterOverride]) -> Result<CompiledProblem, String> {
        CompiledProblem::new(&self.flat, &self.structure, overrides).map_err(|d| {
            // The sources are gone: the messages without their snippets.
            d.iter().map(|x| x.message.clone()).collect::<Vec<_>>().join("; ")
        })
    }

    /// Compiles with `overrides`, integrates and computes the report.
    pub fn run(&self, overrides: &[ParameterOverride]) -> Result<Outcome, String> {
        let started = Instant::now();
        let mut problem = self.compile(overrides)?;
        let mut series = SeriesBuilder::new(&problem);
        let mut observe = |problem: &mut CompiledProblem, t: f64, z: &[f64], before_events: bool| series.push(problem, t, z, before_events);
        // The report is all a comparison reads: of the points, only the first and last are kept.
        let integration = crate::simulate::integrate_observed(&mut problem, &self.settings, false, Some(self.settings.stop), Some(&mut observe))?;
        let series = series.finish();
        let report = crate::report::compute(&series, self.cycle.as_ref().map(|c| (c.name.as_str(), c.phases.as_slice())));
        let soc_start = problem.known_values().iter().find(|(n, _)| n == "soc_start").map(|(_, v)| *v);
        Ok(Outcome { report, failure: integration.failure, seconds: started.elapsed().as_secs_f64(), soc_start })
    }
}

/// `f` over `items` on `workers` threads, results in the order of `items`.
pub fn parallel_map<T: Sync, R: Send>(items: &[T], workers: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers.clamp(1, items.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                if let Ok(mut all) = results.lock() {
                    all[i] = Some(r);
                }
            });
        }
    });
    results.into_inner().unwrap_or_default().into_iter().map(|r| r.expect("every item is computed")).collect()
}

/// The default initial SOCs of the regression: 4 levels around the model's `soc_start`,
/// -0.1, -0.05, +0.05, +0.1, kept inside [0.05, 0.95].
pub fn r101_levels(default: f64) -> Vec<f64> {
    [-0.1, -0.05, 0.05, 0.1].iter().map(|d| (default + d).clamp(0.05, 0.95)).collect()
}

/// Runs `prepared` at each initial SOC (`soc_start`; the other `--set` overrides kept) on 2
/// threads and fits the R101 regression.
pub fn r101(prepared: &Prepared, overrides: &[ParameterOverride], levels: &[f64]) -> crate::report::Regression {
    let runs = parallel_map(levels, 2, |&soc| {
        let mut set: Vec<ParameterOverride> = overrides.iter().filter(|o| o.name != "soc_start").cloned().collect();
        set.push(ParameterOverride { name: "soc_start".into(), value: soc });
        let result = prepared.run(&set).and_then(|o| match o.failure {
            Some(f) => Err(format!("the simulation failed: {f}")),
            None => Ok(o.report),
        });
        (soc, result)
    });
    crate::report::regression(&runs)
}

/// One row of the comparison.
pub struct Row {
    pub model: String,
    pub file: PathBuf,
    pub result: Result<Outcome, String>,
    /// With `--r101`, for a model with `E_stored` and `soc_start`: the regression over initial
    /// SOCs, whose value at zero balance replaces the single-run correction where r^2 >= 0.64.
    pub regression: Option<crate::report::Regression>,
}

/// Whether a failure says the file's class is partial (a base class such as
/// `models/phv_common.hyb`, not a model): `hybc compare` leaves those out with a note.
pub fn is_partial_class(error: &str) -> bool {
    error.contains("is a partial class and cannot be simulated")
}

/// Runs every file (2 workers); with `r101`, the R101 regression too for each model that has
/// `soc_start` and `E_stored` (4 more runs each, [`r101_levels`]).
pub fn run_all(files: &[PathBuf], libs: &[PathBuf], run: &RunArgs, r101: bool) -> Vec<Row> {
    parallel_map(files, 2, |file| {
        let model = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let prepared = prepare(file, None, libs, run);
        let result = prepared.as_ref().map_err(Clone::clone).and_then(|p| p.run(&run.set));
        let result = result.and_then(|o| match &o.failure {
            Some(f) => Err(format!("the simulation failed: {f}")),
            None => Ok(o),
        });
        let regression = match (&prepared, &result) {
            (Ok(p), Ok(o)) if r101 && o.report.phases.iter().any(|p| p.delta_E_stored_J.is_some()) => o.soc_start.map(|soc| self::r101(p, &run.set, &r101_levels(soc))),
            _ => None,
        };
        Row { model, file: file.clone(), result, regression }
    })
}

/// The fuel economy a comparison uses for a phase: the R101 regression's value at zero balance
/// where there is one with r^2 >= 0.64, else corrected by the stored-energy balance where
/// available, else uncorrected.
fn fe(report: &Report, regression: Option<&crate::report::Regression>, phase: &str) -> Option<f64> {
    let regressed = regression
        .and_then(|r| r.phases.iter().find(|p| p.name == phase))
        .filter(|p| p.r_squared_ok == Some(true))
        .and_then(|p| p.fuel_economy_at_zero_balance_l_100km);
    let p = report.phases.iter().find(|p| p.name == phase)?;
    regressed.or(p.fuel_economy_corrected_l_100km).or(p.fuel_economy_l_100km)
}

fn fe_uncorrected(report: &Report, phase: &str) -> Option<f64> {
    report.phases.iter().find(|p| p.name == phase)?.fuel_economy_l_100km
}

/// The comparison table: a header and rows of cells (strings), shared by the CSV, the Markdown
/// and the printed table. `base` is the index of the base vehicle's row.
pub fn table(rows: &[Row], base: usize) -> (Vec<String>, Vec<Vec<String>>) {
    let phases: Vec<String> = rows
        .get(base)
        .and_then(|r| r.result.as_ref().ok())
        .or_else(|| rows.iter().find_map(|r| r.result.as_ref().ok()))
        .map(|o| o.report.phases.iter().map(|p| p.name.clone()).collect())
        .unwrap_or_default();
    let mut header = vec!["model".to_string()];
    for p in &phases {
        header.push(format!("{p} FE l/100km"));
        header.push(format!("{p} dFE %"));
    }
    for p in &phases {
        header.push(format!("{p} uncorrected l/100km"));
    }
    for h in ["eta_engine %", "eta_hybrid %", "closure %", "v_err max m/s", "run s", "status"] {
        header.push(h.into());
    }
    let base_fe = |p: &str| rows.get(base).and_then(|r| fe(&r.result.as_ref().ok()?.report, r.regression.as_ref(), p));
    let f = |x: Option<f64>, d: usize| x.filter(|v| v.is_finite()).map_or(String::new(), |v| format!("{v:.d$}"));
    let mut cells = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let mut c = vec![row.model.clone()];
        match &row.result {
            Ok(o) => {
                let r = &o.report;
                for p in &phases {
                    let value = fe(r, row.regression.as_ref(), p);
                    c.push(f(value, 3));
                    let delta = if i == base {
                        None
                    } else {
                        match (value, base_fe(p)) {
                            (Some(v), Some(b)) if b > 0.0 => Some((b - v) / b * 100.0),
                            _ => None,
                        }
                    };
                    c.push(if i == base { "x".into() } else { f(delta, 2) });
                }
                for p in &phases {
                    c.push(f(fe_uncorrected(r, p), 3));
                }
                c.push(f(r.eta_engine_mean.map(|e| e * 100.0), 1));
                c.push(f(r.eta_hybrid_mean.map(|e| e * 100.0), 1));
                c.push(f(r.energy.as_ref().map(|e| e.closure_error_rel * 100.0), 3));
                c.push(f(r.driver.as_ref().map(|d| d.v_err_max_mps), 3));
                c.push(format!("{:.1}", o.seconds));
                let corrected = r.phases.iter().any(|p| p.fuel_economy_corrected_l_100km.is_some());
                let regressed = row.regression.as_ref().map(|g| g.phases.iter().filter(|p| p.r_squared_ok == Some(true)).count());
                let what = match regressed {
                    Some(n) if n > 0 => format!("R101 regression ({n} of {} phases)", row.regression.as_ref().map_or(0, |g| g.phases.len())),
                    Some(_) => "SOC-corrected (R101 regression r^2 < 0.64)".to_string(),
                    None if corrected => "SOC-corrected".to_string(),
                    None => "uncorrected".to_string(),
                };
                c.push(if i == base { format!("ok, {what} (base)") } else { format!("ok, {what}") });
            }
            Err(e) => {
                c.extend(std::iter::repeat_n(String::new(), header.len() - 2));
                c.push(format!("failed: {}", e.lines().next().unwrap_or("").trim()));
            }
        }
        cells.push(c);
    }
    (header, cells)
}

/// `compare.csv`: the table's cells, numbers without units (the header names them); an empty
/// cell is "not available", and the base row's dFE (Table 8.2's "x") is empty too, so that every
/// column but `model` and `status` parses as numbers.
pub fn to_csv(header: &[String], rows: &[Vec<String>]) -> Result<String, String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header).map_err(|e| e.to_string())?;
    for r in rows {
        w.write_record(r.iter().map(|c| if c == "x" { "" } else { c.as_str() })).map_err(|e| e.to_string())?;
    }
    String::from_utf8(w.into_inner().map_err(|e| e.to_string())?).map_err(|e| e.to_string())
}

pub fn to_markdown(title: &str, header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = format!("{title}\n\n| {} |\n|{}|\n", header.join(" | "), header.iter().map(|_| "---").collect::<Vec<_>>().join("|"));
    for r in rows {
        s.push_str(&format!("| {} |\n", r.iter().map(|c| c.replace('|', "\\|")).collect::<Vec<_>>().join(" | ")));
    }
    s
}

/// The printed table: the FE and dFE columns, the efficiencies and the status (a subset of the
/// CSV's columns, aligned).
pub fn to_text(header: &[String], rows: &[Vec<String>]) -> String {
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !header[i].contains("uncorrected") && header[i] != "eta_hybrid %").collect();
    let width: Vec<usize> = keep.iter().map(|&i| rows.iter().map(|r| r[i].len()).chain([header[i].len()]).max().unwrap_or(0)).collect();
    let line = |cells: &dyn Fn(usize) -> String| {
        keep.iter()
            .zip(&width)
            .map(|(&i, &w)| match i {
                0 => format!("{:<w$}", cells(i)),
                // The status (long for a failed model) is last and not padded.
                _ if i + 1 == header.len() => cells(i),
                _ => format!("{:>w$}", cells(i)),
            })
            .collect::<Vec<_>>()
            .join("  ")
    };
    let mut s = line(&|i| header[i].clone());
    s.push('\n');
    for r in rows {
        s.push_str(line(&|i| r[i].clone()).trim_end());
        s.push('\n');
    }
    s
}
