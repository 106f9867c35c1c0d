//! `hybc simulate`: front end, structure, compiled problem, integrator, result files.
//!
//! Results go to `DIR/<model>.csv` (time and the chosen variables at every accepted step) and
//! `DIR/<model>.summary.json` (and with `--parquet` the table as `DIR/<model>.parquet`,
//! `src/results.rs`). All are written to a temporary file in `DIR` and renamed, so a
//! reader never sees half a file. When the solver fails, the points computed before the failure
//! are still written and the summary says `partial: true`.

use hyb_lang::problem::{CompiledProblem, EventCause, EventError, ParameterOverride};
use hyb_solver::{DaeProblem, Dims, EventKind, EventOutcome, HybridProblem, Options, Solution, SolveError, Stats, StepControl};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The integrator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverChoice {
    /// Backward Euler (hyb-solver), error-controlled unless `--step` fixes the step.
    Euler,
    /// SUNDIALS IDA (needs the cargo feature `ida`).
    Ida,
    /// diffsol's variable-order BDF, pure Rust (needs the cargo feature `bdf`).
    Bdf,
}

/// IDA's linear solver (`--linear-solver`; the other integrators choose their own).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LinearSolverChoice {
    /// faer's sparse LU from 40 unknowns when the Jacobian is sparse enough, else dense.
    Auto,
    /// SUNDIALS' dense LU.
    Dense,
    /// faer's sparse LU at any size.
    Sparse,
}

/// Settings of one simulation run (the command line's options).
#[derive(Clone, Debug, Serialize)]
pub struct RunSettings {
    pub solver: SolverChoice,
    pub stop: f64,
    pub rtol: f64,
    pub atol: f64,
    /// Fixed step size; `None` for error control.
    pub step: Option<f64>,
    /// IDA's linear solver.
    pub linear_solver: LinearSolverChoice,
    /// Glob over variable names (`car.*`); `None` for all.
    pub vars: Option<String>,
    /// Write the CSV on this time grid (interpolated) instead of at every solver point.
    pub interval: Option<f64>,
    /// Write the table as Parquet too (`<model>.parquet`).
    pub parquet: bool,
}

impl RunSettings {
    /// Checks the ranges the solvers need, so that a bad option is a usage error rather than
    /// a failed run.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, x: f64| if x.is_finite() && x > 0.0 { Ok(()) } else { Err(format!("`--{name}` must be a positive number, found {x}")) };
        positive("stop", self.stop)?;
        positive("atol", self.atol)?;
        if !(self.rtol.is_finite() && self.rtol >= 0.0) {
            return Err(format!("`--rtol` must be zero or positive, found {}", self.rtol));
        }
        if let Some(h) = self.step {
            positive("step", h)?;
        }
        if let Some(dt) = self.interval {
            positive("interval", dt)?;
        }
        Ok(())
    }
}

/// The output columns (indices into `names`) that `vars` selects (globs separated by commas:
/// `car.*,fuel*`); all without a pattern.
pub fn select_columns(names: &[String], vars: Option<&str>) -> Result<Vec<usize>, String> {
    let matches = |name: &str| vars.is_none_or(|p| p.split(',').any(|g| glob_match(g.trim(), name)));
    let columns: Vec<usize> = (0..names.len()).filter(|&k| matches(&names[k])).collect();
    if columns.is_empty() {
        return Err(format!("no variable matches `{}`", vars.unwrap_or("")));
    }
    Ok(columns)
}

/// The [`DaeProblem`] view of a compiled problem.
pub struct CompiledDae<'a> {
    problem: &'a mut CompiledProblem,
    /// The column-major Jacobian from the tape, copied into the solver's matrix.
    dense: Vec<f64>,
    /// The failure that made the event handler stop the simulation.
    event_error: Option<EventError>,
    progress: Option<Progress>,
}

/// A progress bar over simulated time on a terminal, shown once a run has taken a second.
struct Progress {
    bar: indicatif::ProgressBar,
    started: std::time::Instant,
    stop: f64,
    /// Simulated time last shown.
    shown: f64,
    visible: bool,
}

impl Progress {
    const STEPS: u64 = 1000;

    fn new(stop: f64) -> Option<Progress> {
        use std::io::IsTerminal;
        if !std::io::stderr().is_terminal() {
            return None;
        }
        let bar = indicatif::ProgressBar::with_draw_target(Some(Self::STEPS), indicatif::ProgressDrawTarget::hidden());
        if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {msg} ({elapsed}, about {eta} left)") {
            bar.set_style(style);
        }
        Some(Progress { bar, started: std::time::Instant::now(), stop, shown: 0.0, visible: false })
    }

    /// Called with the time of every residual evaluation; cheap unless `t` advanced by 0.1 %.
    fn at(&mut self, t: f64) {
        if t < self.shown + 1e-3 * self.stop {
            return;
        }
        self.shown = t;
        if !self.visible && self.started.elapsed().as_secs_f64() > 1.0 {
            self.bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            self.visible = true;
        }
        self.bar.set_position(((t / self.stop).clamp(0.0, 1.0) * Self::STEPS as f64) as u64);
        self.bar.set_message(format!("t = {t:.3} of {} s", self.stop));
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

impl<'a> CompiledDae<'a> {
    pub fn new(problem: &'a mut CompiledProblem) -> CompiledDae<'a> {
        let n = problem.len();
        CompiledDae { problem, dense: vec![0.0; n * n], event_error: None, progress: None }
    }
}

impl CompiledDae<'_> {
    /// A model without unknowns (every variable known or discrete) gets one extra state with
    /// `x' = 0`, so that the solvers, which need a nonempty `z`, still step through its events.
    fn padded(&self) -> bool {
        self.problem.is_empty()
    }

    /// `jac ← dense` (column-major `n x n`); true, for chaining.
    fn copy_dense(&self, mut jac: faer::MatMut<'_, f64>) -> bool {
        let n = self.problem.len();
        for (j, column) in self.dense.chunks_exact(n).enumerate() {
            for (i, &x) in column.iter().enumerate() {
                jac[(i, j)] = x;
            }
        }
        true
    }
}

impl DaeProblem for CompiledDae<'_> {
    fn dims(&self) -> Dims {
        let pad = usize::from(self.padded());
        Dims { n_states: self.problem.n_states() + pad, n_algebraic: self.problem.n_algebraic(), n_roots: self.problem.n_roots() }
    }

    fn initial_values(&mut self, t: f64, z: &mut [f64], zp: &mut [f64]) {
        let n = self.problem.len();
        z[..n].copy_from_slice(self.problem.start_values());
        self.problem.initialize_relations(t, &z[..n], &zp[..n]);
        self.problem.sweep_explicit_equations(t, &mut z[..n], &mut zp[..n]);
    }

    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        if let Some(p) = &mut self.progress {
            p.at(t);
        }
        let n = self.problem.len();
        self.problem.residual(t, &z[..n], &zp[..n], &mut res[..n]);
        if self.padded() {
            res[n] = zp[n];
        }
    }

    fn jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, mut jac: faer::MatMut<'_, f64>) -> bool {
        if self.padded() {
            jac[(0, 0)] = cj;
            return true;
        }
        self.problem.jacobian(t, z, zp, cj, &mut self.dense) && self.copy_dense(jac)
    }

    fn initialization_jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], jac: faer::MatMut<'_, f64>) -> bool {
        !self.padded() && self.problem.initialization_jacobian(t, z, zp, &mut self.dense) && self.copy_dense(jac)
    }

    fn nominal(&self, nominal: &mut [f64]) {
        if !self.padded() {
            nominal.copy_from_slice(self.problem.nominal_values());
        }
    }

    fn jacobian_entries(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, init: bool, entries: &mut [f64]) -> bool {
        !self.padded() && self.problem.jacobian_entries(t, z, zp, cj, init, entries)
    }

    fn jacobian_pattern(&self) -> Option<Vec<Vec<usize>>> {
        (!self.padded()).then(|| self.problem.jacobian_pattern())
    }

    fn n_initial_equations(&self) -> usize {
        if self.padded() { 0 } else { self.problem.n_initial_equations() }
    }

    fn free_states(&self) -> &[usize] {
        self.problem.free_states()
    }

    fn initial_residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        let n = self.problem.len();
        self.problem.initial_residual(t, &z[..n], &zp[..n], res);
    }

    fn error_test_mask(&self, mask: &mut [bool]) {
        let n = self.problem.len();
        mask[..n].copy_from_slice(self.problem.error_test_mask());
    }

    fn roots(&mut self, t: f64, z: &[f64], zp: &[f64], g: &mut [f64]) {
        let n = self.problem.len();
        self.problem.roots(t, &z[..n], &zp[..n], g);
    }
}

impl HybridProblem for CompiledDae<'_> {
    fn handle_event(&mut self, t: f64, event: EventKind, z: &mut [f64]) -> EventOutcome {
        let cause = match event {
            EventKind::Initial => EventCause::Initial,
            EventKind::Time => EventCause::Time,
            EventKind::Root { index, direction } => EventCause::Root { index, rising: direction == hyb_solver::Direction::Rising },
        };
        match self.problem.handle_event(t, cause, z) {
            Ok(true) => EventOutcome::Reinitialize,
            Ok(false) => EventOutcome::Continue,
            Err(e) => {
                self.event_error = Some(e);
                EventOutcome::Terminate
            }
        }
    }

    fn next_time_event(&self, t: f64) -> Option<f64> {
        self.problem.next_time_event(t)
    }
}

/// The outcome of [`run`]: what was written and whether the solver finished.
#[derive(Debug)]
pub struct RunReport {
    pub csv: PathBuf,
    /// `<model>.parquet` with `--parquet`: the CSV's table.
    pub parquet: Option<PathBuf>,
    pub summary: PathBuf,
    /// `<model>.report.csv`: the report's phase rows.
    pub report_csv: PathBuf,
    pub summary_data: Summary,
}

/// The content of `<model>.summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub model: String,
    pub solver: SolverChoice,
    pub options: RunSettings,
    pub stats: StatsSummary,
    pub points: usize,
    pub final_time: Option<f64>,
    /// Final values of the written variables, in CSV column order.
    pub final_values: Vec<FinalValue>,
    /// True when the solver failed: the CSV holds the points before the failure.
    pub partial: bool,
    pub error: Option<String>,
    /// The run report (`crate::report::Report`: phases, SOC correction, driver, energy
    /// analysis); its fields are documented in `src/report.rs`.
    pub report: crate::report::Report,
}

/// One variable's value at the final time.
#[derive(Clone, Debug, Serialize)]
pub struct FinalValue {
    pub name: String,
    pub value: f64,
}

/// The solver's counters, serializable.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StatsSummary {
    pub steps: usize,
    pub rejected_steps: usize,
    pub newton_iterations: usize,
    pub residual_evals: usize,
    pub jacobian_evals: usize,
}

impl From<&Stats> for StatsSummary {
    fn from(s: &Stats) -> Self {
        StatsSummary {
            steps: s.steps,
            rejected_steps: s.rejected_steps,
            newton_iterations: s.newton_iterations,
            residual_evals: s.residual_evals,
            jacobian_evals: s.jacobian_evals,
        }
    }
}

/// Parses `name=value`.
pub fn parse_override(text: &str) -> Result<ParameterOverride, String> {
    let (name, value) = text.split_once('=').ok_or_else(|| format!("`{text}`: expected name=value"))?;
    let value: f64 = match value.trim() {
        "true" => 1.0,
        "false" => 0.0,
        v => v.parse().map_err(|_| format!("`{text}`: `{v}` is not a number, `true` or `false`"))?,
    };
    Ok(ParameterOverride { name: name.trim().to_string(), value })
}

/// Whether `name` matches the glob `pattern` (`*` any run of characters, `?` one character).
pub fn glob_match(pattern: &str, name: &str) -> bool {
    wildmatch::WildMatch::new(pattern).matches(name)
}

/// A finished or failed integration: the points computed, and why it stopped early if it did.
pub struct Integration {
    pub solution: Solution,
    /// The solver's failure (with time, step and the offending variable) or the event
    /// handler's; the solution then holds the points before it.
    pub failure: Option<String>,
}

/// Integrates `problem` with `settings`, keeping every point; `Err` when the run could not start
/// (a missing backend). With `progress`, a bar on a terminal shows the simulated time of runs
/// longer than a second.
pub fn integrate(problem: &mut CompiledProblem, settings: &RunSettings, progress: bool) -> Result<Integration, String> {
    integrate_observed(problem, settings, progress, None, None)
}

/// Sees every point of a run with the compiled problem: `(problem, t, z, before_events)` (see
/// [`hyb_solver::Observer`]).
pub type PointObserver<'f> = &'f mut dyn FnMut(&mut CompiledProblem, f64, &[f64], bool);

/// Shows the points of a run of [`CompiledDae`] to a [`PointObserver`].
struct ObserveCompiled<'f>(PointObserver<'f>);

impl hyb_solver::Observer<CompiledDae<'_>> for ObserveCompiled<'_> {
    fn observe(&mut self, dae: &mut CompiledDae<'_>, t: f64, z: &[f64], left_limit: bool) {
        (self.0)(dae.problem, t, z, left_limit)
    }
}

/// [`integrate`], keeping only the points a table on `grid` needs (see
/// [`hyb_solver::Recording::grid`]) and showing all of them to `observer`.
pub fn integrate_observed(problem: &mut CompiledProblem, settings: &RunSettings, progress: bool, grid: Option<f64>, observer: Option<PointObserver<'_>>) -> Result<Integration, String> {
    let options = Options {
        t_stop: settings.stop,
        rtol: settings.rtol,
        atol: settings.atol,
        step: match settings.step {
            Some(h) => StepControl::Fixed { h },
            None => Options::default().step,
        },
        // Algebraic variables stay in the error test: those computed from derivatives
        // (accelerations, torques of inertias) are only as accurate as the backward
        // differences, which the test on the states alone does not control.
        suppress_algebraic_error: false,
        // A fixed step cannot be shortened when Newton converges slowly: give it more room.
        max_newton_iterations: if settings.step.is_some() { 12 } else { Options::default().max_newton_iterations },
        linear_solver: match settings.linear_solver {
            LinearSolverChoice::Auto => hyb_solver::LinearSolver::Automatic,
            LinearSolverChoice::Dense => hyb_solver::LinearSolver::Dense,
            LinearSolverChoice::Sparse => hyb_solver::LinearSolver::Sparse,
        },
        ..Options::default()
    };
    let mut dae = CompiledDae::new(problem);
    if progress {
        dae.progress = Progress::new(settings.stop);
    }
    let mut observer = observer.map(ObserveCompiled);
    let recording = hyb_solver::Recording { grid, observer: observer.as_mut().map(|o| o as &mut dyn hyb_solver::Observer<CompiledDae<'_>>) };
    let outcome = match settings.solver {
        SolverChoice::Euler => hyb_solver::simulate_recorded(&mut dae, &options, recording),
        #[cfg(feature = "ida")]
        SolverChoice::Ida => hyb_solver::ida::simulate_ida_recorded(&mut dae, &options, recording),
        #[cfg(not(feature = "ida"))]
        SolverChoice::Ida => return Err("the IDA solver is not built in: rebuild with `--features ida`".into()),
        #[cfg(feature = "bdf")]
        SolverChoice::Bdf => hyb_solver::bdf::simulate_bdf_recorded(&mut dae, &options, recording),
        #[cfg(not(feature = "bdf"))]
        SolverChoice::Bdf => return Err("the diffsol BDF solver is not built in: rebuild with `--features bdf`".into()),
    };
    dae.progress = None;
    let event_error = dae.event_error.take();
    Ok(match (outcome, event_error) {
        (Ok(solution), None) => Integration { solution, failure: None },
        (Ok(solution), Some(e)) => Integration { solution, failure: Some(format!("event handler: {e}")) },
        (Err(e), _) => Integration { failure: Some(describe_failure(problem, &e)), solution: *e.partial },
    })
}

/// Describes a solver failure with the name of the offending component.
pub fn describe_failure(problem: &CompiledProblem, e: &SolveError) -> String {
    let step = &e.error;
    let mut s = format!("{} at t = {:e} (h = {:e})", step.kind, step.t, step.h);
    if let Some(c) = step.component {
        // Row i of the residual is the equation matched to component i, so the name fits
        // both meanings of `component` (an unknown or an equation).
        match problem.z_names().get(c) {
            Some(name) => s.push_str(&format!(", at `{name}`")),
            None => s.push_str(&format!(", component {c}")),
        }
    }
    s
}

/// The name of the table a drive cycle replaces (`--cycle`): a top-level `Table1D` component.
pub const CYCLE_TABLE: &str = "cycle";

/// Replaces the data of the model's table [`CYCLE_TABLE`] by the trace of `cycle`.
pub fn replace_cycle_table(model: &mut hyb_lang::flat::FlatModel, cycle: &crate::cycles::DriveCycle) -> Result<(), String> {
    let table = model.tables.iter_mut().find(|t| t.name == CYCLE_TABLE).ok_or_else(|| {
        format!("`--cycle` needs a top-level table `{CYCLE_TABLE}` in the model (e.g. `parameter {CYCLE_TABLE}: Table1D(file = \"...\", xUnit = \"s\", unit = \"m/s\");`)")
    })?;
    if !matches!(table.data, hyb_lang::tables::TableData::OneD(_)) {
        return Err(format!("the model's `{CYCLE_TABLE}` is a 2-D table; a drive cycle needs a Table1D"));
    }
    let data = hyb_lang::tables::Table1D::new(cycle.time.clone(), cycle.speed.clone()).map_err(|e| format!("drive cycle {}: {e}", cycle.name))?;
    table.data = hyb_lang::tables::TableData::OneD(data);
    Ok(())
}

/// Puts the discrete state valid at point `k` of a solution into `problem`: at an event time
/// the first of the two points is before the event, the second after it.
pub fn restore_discrete_state(problem: &mut CompiledProblem, times: &[f64], k: usize) {
    let after_events = k == 0 || times[k - 1] == times[k];
    problem.restore_discrete_state(times[k], after_events);
}

/// Writes `path` through a temporary file in the same directory and a rename.
pub fn write_atomically(path: &Path, write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>) -> Result<(), String> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let result = std::fs::File::create(&tmp).and_then(|mut f| {
        write(&mut f)?;
        f.sync_all()
    });
    let result = result.and_then(|_| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(format!("cannot write {}: {e}", path.display()));
    }
    Ok(())
}

/// Runs the solver on a compiled problem and writes the result files into `out`: the CSV, the
/// summary with the run report, and the report's phase table `<model>.report.csv`. `cycle` (the
/// drive cycle put into the model, `--cycle`) gives the report its phases.
pub fn run(problem: &mut CompiledProblem, settings: &RunSettings, out: &Path, cycle: Option<&crate::cycles::DriveCycle>) -> Result<RunReport, String> {
    settings.validate()?;
    select_columns(problem.output_names(), settings.vars.as_deref())?;
    // The report reads every point as it is computed; the table keeps only what its rows need.
    let mut series = crate::report::SeriesBuilder::new(problem);
    let mut observe = |problem: &mut CompiledProblem, t: f64, z: &[f64], before_events: bool| series.push(problem, t, z, before_events);
    let Integration { solution, failure: error } = integrate_observed(problem, settings, true, settings.interval, Some(&mut observe))?;
    let series = series.finish();
    let names = problem.output_names().to_vec();
    let columns = select_columns(&names, settings.vars.as_deref())?;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let model = problem.model_name().to_string();
    let csv_path = out.join(format!("{model}.csv"));
    let summary_path = out.join(format!("{model}.summary.json"));
    let report_path = out.join(format!("{model}.report.csv"));
    let report = crate::report::compute(&series, cycle.map(|c| (c.name.as_str(), c.phases.as_slice())));
    drop(series);

    let header: Vec<&str> = std::iter::once("time").chain(columns.iter().map(|&k| names[k].as_str())).collect();
    write_atomically(&csv_path, |file| {
        let mut table = crate::results::CsvTable::new(file, &header)?;
        crate::results::for_each_row(problem, &solution, settings.interval, &columns, |t, row| table.push(t, row))?;
        table.finish()
    })?;
    let parquet_path = settings.parquet.then(|| out.join(format!("{model}.parquet")));
    if let Some(path) = &parquet_path {
        write_atomically(path, |file| {
            let mut table = crate::results::ParquetTable::new(file, &header)?;
            crate::results::for_each_row(problem, &solution, settings.interval, &columns, |t, row| table.push(t, row))?;
            table.finish()
        })?;
    }
    let mut values = vec![0.0; names.len()];
    let mut final_values = Vec::new();
    if let Some((t, z)) = solution.last() {
        problem.outputs(t, z, &mut values);
        final_values = columns.iter().map(|&c| FinalValue { name: names[c].clone(), value: values[c] }).collect();
    }
    let summary = Summary {
        model,
        solver: settings.solver,
        options: settings.clone(),
        stats: StatsSummary::from(&solution.stats),
        points: solution.computed(),
        final_time: solution.last().map(|(t, _)| t),
        final_values,
        partial: error.is_some(),
        error,
        report,
    };
    write_atomically(&report_path, |f| f.write_all(crate::report::phases_csv(&summary.report).as_bytes()))?;
    let text = serde_json::to_string_pretty(&summary).map_err(|e| format!("cannot write the summary: {e}"))?;
    write_atomically(&summary_path, |f| f.write_all(text.as_bytes()))?;
    Ok(RunReport { csv: csv_path, parquet: parquet_path, summary: summary_path, report_csv: report_path, summary_data: summary })
}
