//! Command-line interface (clap).

use crate::render;
use clap::{Args, Parser, Subcommand};
use hyb_lang::flatten::FrontendOptions;
use hyb_lang::source::SourceMap;
use crate::simulate::{LinearSolverChoice, SolverChoice};
use hyb_lang::problem::ParameterOverride;
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code for a model with errors (a usage error exits with 2, clap's default).
const EXIT_MODEL_ERROR: u8 = 1;
const EXIT_USAGE_ERROR: u8 = 2;

#[derive(Parser, Debug)]
#[command(
    name = "hybc",
    version,
    about = "Hyb: compile and simulate equation-based models of hybrid-vehicle powertrains",
    long_about = "Hyb compiles acausal component models written in `.hyb` files into DAE/ODE systems \
                  and simulates them.\n\nLibrary classes are found in the `--lib` directories, the \
                  directories of the HYB_PATH environment variable, and the nearest `library/` \
                  directory above the model file."
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Parse, resolve, flatten and unit-check a model; report every problem found.
    ///
    /// Exits with 0 when the model is valid, 1 when it has errors, 2 on a usage error.
    Check(ModelArgs),
    /// Print the flat model: scalar variables with kinds, units and start values, and equations
    /// with the place each came from.
    Flatten {
        #[command(flatten)]
        model: ModelArgs,
        /// Print the flat model as JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Also run the structural analysis and print the matching, BLT blocks, torn loops,
        /// differentiated equations, dummy derivatives, chosen states and the structural index.
        #[arg(long)]
        structure: bool,
    },
    /// Compile the model and integrate it; write `DIR/<model>.csv` and `DIR/<model>.summary.json`.
    ///
    /// Exits with 0 when the run reached the stop time, 1 when the model has errors or the solver
    /// failed (the points before the failure are written, the summary says `partial: true`),
    /// 2 on a usage error.
    Simulate(SimulateArgs),
    /// Run several models on a drive cycle (2 at a time) and compare them with the base vehicle:
    /// the design document's Table 8.2 (fuel economy per phase, SOC-corrected where the model has
    /// `E_stored`, and the improvement dFE over the base vehicle in %), the uncorrected fuel
    /// economy, mean engine and hybrid efficiencies, energy-balance closure, driver error.
    /// Writes `DIR/compare.csv` and `DIR/compare.md`. A model that fails is a row with its error.
    ///
    /// Exits with 0 when every model ran, 1 when one failed, 2 on a usage error.
    Compare(CompareArgs),
    /// Write Markdown documentation of a library: a page per package (file) with every class's
    /// documentation, base classes and elements (kind, type, unit, default, description), and an
    /// index.
    Doc {
        /// The library root (default: `library`).
        #[arg(default_value = "library")]
        root: PathBuf,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "out/doc")]
        out: PathBuf,
    },
    /// Run the test models under the given files or directories: every `.hyb` file with
    /// `// expect:` lines is simulated (options from its `// simulate:` line) and its expected
    /// values are checked.
    ///
    /// Exits with 0 when every check passed, 1 otherwise.
    Test {
        /// Test model files or directories to search (default: `library`).
        #[arg(default_value = "library")]
        paths: Vec<PathBuf>,
        /// Additional library directory (repeatable).
        #[arg(long = "lib", value_name = "DIR")]
        libs: Vec<PathBuf>,
    },
}

#[derive(Args, Debug)]
struct CompareArgs {
    /// The `.hyb` files of the models (one model each).
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// The base vehicle (default: the file named `base.hyb` among FILES, else the first).
    #[arg(long, value_name = "FILE")]
    base: Option<PathBuf>,
    /// Additional library directory (repeatable).
    #[arg(long = "lib", value_name = "DIR")]
    libs: Vec<PathBuf>,
    /// Directory for `compare.csv` and `compare.md`.
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Error-controlled steps instead of the default fixed step 0.01 s.
    #[arg(long, conflicts_with = "step")]
    adaptive: bool,
    /// Do not write `DIR/compare.html` (the table and the Fig. 8.3-style bars).
    #[arg(long)]
    no_html: bool,
    /// Correct each hybrid's fuel economy by the UN ECE R101 Annex 8 regression (as
    /// `hybc simulate --r101`: 4 more runs at initial SOCs around its `soc_start`) instead of
    /// its single run's stored-energy balance; a phase whose fit has r^2 < 0.64 keeps the
    /// single-run correction. The status column says which.
    #[arg(long)]
    r101: bool,
    /// How each model is run; default cycle `nedc` and `--step 0.01` (the vehicle models'
    /// settings) unless given.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args, Debug)]
struct SimulateArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    run: RunArgs,
    /// Directory for the result files.
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Write only the variables matching these globs, separated by commas, e.g. `car.*,fuel*`
    /// (default: all).
    #[arg(long, value_name = "PATTERN")]
    vars: Option<String>,
    /// Write the CSV every DT seconds (values interpolated between solver points) instead of
    /// at every solver point.
    #[arg(long, value_name = "DT")]
    interval: Option<f64>,
    /// Write the table as Parquet too (`DIR/<model>.parquet`: `time` and the same columns as
    /// the CSV, all DOUBLE), for pandas and polars.
    #[arg(long)]
    parquet: bool,
    /// After the run, the UN ECE R101 Annex 8 regression: run the model at several initial SOCs
    /// (its top-level parameter `soc_start`; 2 runs at a time), fit the fuel economy against
    /// the stored-energy balance and report the value at zero balance and r^2; writes
    /// `DIR/<model>.r101.json`.
    #[arg(long)]
    r101: bool,
    /// The initial SOCs of `--r101`, separated by commas (default: the model's soc_start
    /// -0.1, -0.05, +0.05, +0.1).
    #[arg(long, value_name = "SOC,SOC,...", requires = "r101", value_delimiter = ',')]
    r101_levels: Option<Vec<f64>>,
    /// Do not write the HTML page of the run (`DIR/<model>.html`: the report's tables and the
    /// figures: speed and SOC, engine operating points over the BSFC map, energy flows).
    #[arg(long)]
    no_html: bool,
}

/// How to run a simulation: shared by `simulate` and the `// simulate:` line of test models.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// End time in seconds (the run starts at 0); default: the drive cycle's duration with
    /// `--cycle`/`--cycle-file`, else 1 s.
    #[arg(long)]
    pub stop: Option<f64>,
    /// Drive cycle to run: replaces the data of the model's top-level table `cycle`
    /// (nedc, ece, eudc, ftp75, udds, hwfet, wltc, artemis_urban, artemis_rural,
    /// artemis_motorway130, artemis_motorway150).
    #[arg(long, value_name = "NAME", conflicts_with = "cycle_file")]
    pub cycle: Option<String>,
    /// Drive cycle from a CSV file with the columns `time_s,speed_mps` (as `--cycle`).
    #[arg(long, value_name = "FILE")]
    pub cycle_file: Option<PathBuf>,
    /// The integrator.
    #[arg(long, value_enum, default_value_t = SolverChoice::Euler)]
    pub solver: SolverChoice,
    /// Relative tolerance.
    #[arg(long, default_value_t = 1e-6)]
    pub rtol: f64,
    /// Absolute tolerance.
    #[arg(long, default_value_t = 1e-8)]
    pub atol: f64,
    /// Fixed step size (backward Euler); without it the step is error-controlled.
    #[arg(long)]
    pub step: Option<f64>,
    /// IDA's linear solver: `auto` takes the sparse LU from 40 unknowns when the Jacobian is sparse.
    #[arg(long, value_enum, default_value_t = LinearSolverChoice::Auto)]
    pub linear_solver: LinearSolverChoice,
    /// Override a parameter, e.g. `--set R1.R=2000` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = crate::simulate::parse_override)]
    pub set: Vec<ParameterOverride>,
}

impl RunArgs {
    /// The solver settings, checked; `vars` selects the written variables, `cycle_duration`
    /// is the stop time when `--stop` is not given.
    pub fn settings(&self, vars: Option<String>, cycle_duration: Option<f64>) -> Result<crate::simulate::RunSettings, String> {
        if self.solver == SolverChoice::Ida && !cfg!(feature = "ida") {
            return Err("`--solver ida` needs a hybc built with the cargo feature `ida` (cargo run --features ida -- ...)".into());
        }
        if self.solver == SolverChoice::Bdf && !cfg!(feature = "bdf") {
            return Err("`--solver bdf` needs a hybc built with the cargo feature `bdf` (cargo run --features bdf -- ...)".into());
        }
        if self.solver == SolverChoice::Bdf && self.step.is_some() {
            return Err("`--step` fixes backward Euler's step; `--solver bdf` chooses its own (leave `--step` out)".into());
        }
        let stop = self.stop.or(cycle_duration).unwrap_or(1.0);
        let settings =
            crate::simulate::RunSettings { solver: self.solver, stop, rtol: self.rtol, atol: self.atol, step: self.step, linear_solver: self.linear_solver, vars, interval: None, parquet: false };
        settings.validate()?;
        Ok(settings)
    }

    /// The chosen drive cycle (`--cycle`, `--cycle-file`), or `None`.
    pub fn load_cycle(&self, libraries: &[PathBuf]) -> Result<Option<crate::cycles::DriveCycle>, String> {
        Ok(Some(match (&self.cycle, &self.cycle_file) {
            (Some(name), _) => {
                let dir = libraries.iter().map(|l| l.join("cycles")).find(|d| d.is_dir()).ok_or("no `cycles/` folder in the library paths")?;
                crate::cycles::builtin(name, &dir).map_err(|e| e.to_string())?
            }
            (None, Some(file)) => crate::cycles::read_trace(file, &file.display().to_string()).map_err(|e| e.to_string())?,
            (None, None) => return Ok(None),
        }))
    }

    /// Puts the chosen drive cycle into the model's table `cycle`; returns its duration, or
    /// `None` without `--cycle`/`--cycle-file`.
    pub fn apply_cycle(&self, model: &mut hyb_lang::flat::FlatModel, libraries: &[PathBuf]) -> Result<Option<f64>, String> {
        Ok(self.apply_cycle_get(model, libraries)?.map(|c| c.duration()))
    }

    /// As [`RunArgs::apply_cycle`], returning the cycle.
    pub fn apply_cycle_get(&self, model: &mut hyb_lang::flat::FlatModel, libraries: &[PathBuf]) -> Result<Option<crate::cycles::DriveCycle>, String> {
        let Some(cycle) = self.load_cycle(libraries)? else { return Ok(None) };
        crate::simulate::replace_cycle_table(model, &cycle)?;
        Ok(Some(cycle))
    }
}

#[derive(Args, Debug)]
struct ModelArgs {
    /// The `.hyb` file holding the model.
    file: PathBuf,
    /// Which class of the file to compile (default: the file's only model, or the one named like
    /// the file).
    #[arg(long)]
    model: Option<String>,
    /// Additional library directory (repeatable); searched before HYB_PATH and `library/`.
    #[arg(long = "lib", value_name = "DIR")]
    libs: Vec<PathBuf>,
}

impl ModelArgs {
    fn options(&self) -> FrontendOptions {
        FrontendOptions { library_paths: crate::library_paths(&self.file, &self.libs), model: self.model.clone() }
    }
}

/// Runs `hybc` with these arguments (the first is the program name).
pub fn run<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { EXIT_USAGE_ERROR } else { 0 });
        }
    };
    match cli.command {
        Command::Check(model) => check(&model),
        Command::Flatten { model, json, structure } => flatten(&model, json, structure),
        Command::Simulate(args) => simulate(&args),
        Command::Compare(args) => compare(&args),
        Command::Doc { root, out } => match crate::doc::document(&root, &out) {
            Ok(report) => {
                for p in &report.problems {
                    eprint!("{p}");
                }
                println!("wrote {} pages ({} classes) to {}", report.pages.len(), report.classes, out.display());
                if report.problems.is_empty() {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::from(EXIT_MODEL_ERROR)
                }
            }
            Err(message) => {
                eprintln!("error: {message}");
                ExitCode::from(EXIT_MODEL_ERROR)
            }
        },
        Command::Test { paths, libs } => {
            let summary = crate::model_tests::run_paths(&paths, &libs);
            print!("{}", summary.report());
            if summary.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_MODEL_ERROR)
            }
        }
    }
}

fn simulate(args: &SimulateArgs) -> ExitCode {
    let usage = |message: String| {
        eprintln!("error: {message}");
        ExitCode::from(EXIT_USAGE_ERROR)
    };
    // Options are checked before the (slower) compilation; the cycle may set the stop time.
    if let Err(message) = args.run.settings(args.vars.clone(), Some(1.0)) {
        return usage(message);
    }
    let mut sources = SourceMap::new();
    let options = args.model.options();
    let mut flat = match hyb_lang::check_file(&mut sources, &args.model.file, &options) {
        Ok(flat) => flat,
        Err(diagnostics) => return report(&sources, &diagnostics),
    };
    let cycle = match args.run.apply_cycle_get(&mut flat, &options.library_paths) {
        Ok(c) => c,
        Err(message) => return usage(message),
    };
    // --r101 needs the top-level parameter `soc_start`: checked before the (long) runs.
    if args.r101 && !flat.variables.iter().any(|v| v.name == "soc_start") {
        return usage(format!(
            "`--r101` runs the model at several initial SOCs through its top-level parameter `soc_start`, which `{}` does not have",
            flat.name
        ));
    }
    let settings = args.run.settings(args.vars.clone(), cycle.as_ref().map(|c| c.duration()));
    let settings = match settings.and_then(|s| {
        let s = crate::simulate::RunSettings { interval: args.interval, parquet: args.parquet, ..s };
        s.validate().map(|_| s)
    }) {
        Ok(s) => s,
        Err(message) => return usage(message),
    };
    let structure = match hyb_lang::structure::analyze(&flat) {
        Ok(s) => s,
        Err(diagnostics) => return report(&sources, &diagnostics),
    };
    let mut problem = match hyb_lang::problem::CompiledProblem::new(&flat, &structure, &args.run.set) {
        Ok(p) => p,
        Err(diagnostics) => return report(&sources, &diagnostics),
    };
    if let Err(message) = crate::simulate::select_columns(problem.output_names(), settings.vars.as_deref()) {
        eprintln!("error: {message}");
        return ExitCode::from(EXIT_USAGE_ERROR);
    }
    let report = match crate::simulate::run(&mut problem, &settings, &args.out, cycle.as_ref()) {
        Ok(r) => r,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::from(EXIT_MODEL_ERROR);
        }
    };
    let s = &report.summary_data;
    println!(
        "{}: {} steps ({} rejected), {} points, final time {}",
        s.model,
        s.stats.steps,
        s.stats.rejected_steps,
        s.points,
        s.final_time.map_or("-".into(), |t| format!("{t}"))
    );
    // The model's own variables first (top-level names), parameters left out: these are the
    // results a model states for its user (fuel economy, energies).
    // All of them when the model has top-level variables, else the first few of its components.
    let known: std::collections::HashSet<&str> = problem.known_values().iter().map(|(n, _)| n.as_str()).collect();
    let unknown: Vec<&crate::simulate::FinalValue> = s.final_values.iter().filter(|v| !known.contains(v.name.as_str())).collect();
    let top: Vec<&crate::simulate::FinalValue> = unknown.iter().copied().filter(|v| !v.name.contains('.')).collect();
    let shown = if top.is_empty() { unknown.into_iter().take(16).collect() } else { top };
    for v in &shown {
        println!("  {} = {:.6e}", v.name, v.value);
    }
    if s.final_values.len() > shown.len() {
        println!("  ... ({} more in {})", s.final_values.len() - shown.len(), report.csv.display());
    }
    print!("{}", crate::report::render(&s.report));
    let parquet = report.parquet.as_ref().map(|p| format!("{}, ", p.display())).unwrap_or_default();
    println!("wrote {}, {parquet}{} and {}", report.csv.display(), report.summary.display(), report.report_csv.display());
    if !args.no_html {
        let opts = page_options(cycle.as_ref(), &options.library_paths);
        match crate::html::write_run_page_with(&args.out, &s.model, &opts) {
            Ok(page) => println!("wrote {} ({} figures)", page.html.display(), page.figures.len()),
            // The results are written; a page that cannot be drawn is a warning, not a failure.
            Err(e) => eprintln!("warning: no HTML page: {e}"),
        }
    }
    if args.r101 {
        let default = problem.known_values().iter().find(|(n, _)| n == "soc_start").map(|(_, v)| *v).unwrap_or(0.5);
        let levels = args.r101_levels.clone().unwrap_or_else(|| crate::compare::r101_levels(default));
        let started = std::time::Instant::now();
        let prepared = crate::compare::Prepared { flat, structure, cycle, settings: crate::simulate::RunSettings { vars: None, ..settings } };
        let regression = crate::compare::r101(&prepared, &args.run.set, &levels);
        print!("{}", crate::report::render_regression(&regression));
        let path = args.out.join(format!("{}.r101.json", s.model));
        let written = serde_json::to_string_pretty(&regression)
            .map_err(|e| e.to_string())
            .and_then(|text| crate::simulate::write_atomically(&path, |f| std::io::Write::write_all(f, text.as_bytes())));
        match written {
            Ok(()) => println!("wrote {} ({} runs, {:.1} s)", path.display(), levels.len(), started.elapsed().as_secs_f64()),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(EXIT_MODEL_ERROR);
            }
        }
        if regression.runs.iter().any(|r| r.error.is_some()) {
            eprintln!("error: a run of the R101 regression failed (see above)");
            return ExitCode::from(EXIT_MODEL_ERROR);
        }
    }
    match &s.error {
        Some(e) => {
            eprintln!("error: the solver failed: {e}; the results up to the failure are written (partial)");
            ExitCode::from(EXIT_MODEL_ERROR)
        }
        None => ExitCode::SUCCESS,
    }
}

fn compare(args: &CompareArgs) -> ExitCode {
    let mut run = args.run.clone();
    if run.cycle.is_none() && run.cycle_file.is_none() {
        run.cycle = Some("nedc".into());
    }
    if run.step.is_none() && !args.adaptive {
        run.step = Some(0.01);
    }
    if let Err(message) = run.settings(None, Some(1.0)) {
        eprintln!("error: {message}");
        return ExitCode::from(EXIT_USAGE_ERROR);
    }
    let mut files = args.files.clone();
    let base = match &args.base {
        Some(b) => match files.iter().position(|f| f == b) {
            Some(i) => i,
            None => {
                files.insert(0, b.clone());
                0
            }
        },
        None => files.iter().position(|f| f.file_name().is_some_and(|n| n == "base.hyb")).unwrap_or(0),
    };
    let started = std::time::Instant::now();
    let mut rows = crate::compare::run_all(&files, &args.libs, &run, args.r101);
    // Files of base classes (`partial model`, e.g. models/phv_common.hyb) are not models: left
    // out of the table, with a note (the base row is never left out).
    let base_file = files[base].clone();
    rows.retain(|r| match &r.result {
        Err(e) if crate::compare::is_partial_class(e) && r.file != base_file => {
            eprintln!("note: {} is a partial class (a base for other models), not compared", r.file.display());
            false
        }
        _ => true,
    });
    let base = rows.iter().position(|r| r.file == base_file).unwrap_or(0);
    let (header, cells) = crate::compare::table(&rows, base);
    let cycle = run.cycle.clone().or_else(|| run.cycle_file.as_ref().map(|f| f.display().to_string())).unwrap_or_default();
    print!("{}", crate::compare::to_text(&header, &cells));
    let title = format!(
        "Fuel economy on {cycle} (l/100 km; SOC-corrected {} where the model has `E_stored`), dFE = improvement over {} in % (design document Table 8.2)",
        if args.r101 { "by the UN ECE R101 regression over initial SOCs (see the status column)" } else { "by the stored-energy balance" },
        rows[base].model
    );
    let write = || -> Result<(), String> {
        std::fs::create_dir_all(&args.out).map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
        let text = crate::compare::to_csv(&header, &cells)?;
        crate::simulate::write_atomically(&args.out.join("compare.csv"), |f| std::io::Write::write_all(f, text.as_bytes()))?;
        let md = crate::compare::to_markdown(&title, &header, &cells);
        crate::simulate::write_atomically(&args.out.join("compare.md"), |f| std::io::Write::write_all(f, md.as_bytes()))
    };
    if let Err(e) = write() {
        eprintln!("error: {e}");
        return ExitCode::from(EXIT_MODEL_ERROR);
    }
    if !args.no_html {
        let libraries = files.first().map(|f| crate::library_paths(f, &args.libs)).unwrap_or_default();
        match crate::html::write_compare_page_with(&args.out, &page_options(None, &libraries)) {
            Ok(page) => println!("wrote {}", page.html.display()),
            Err(e) => eprintln!("warning: no HTML page: {e}"),
        }
    }
    println!(
        "wrote {} and {} ({} models, {:.1} s)",
        args.out.join("compare.csv").display(),
        args.out.join("compare.md").display(),
        rows.len(),
        started.elapsed().as_secs_f64()
    );
    if rows.iter().any(|r| r.result.is_err()) {
        for r in rows.iter().filter(|r| r.result.is_err()) {
            if let Err(e) = &r.result {
                eprintln!("error: {} ({}): {}", r.model, r.file.display(), e.trim_end());
            }
        }
        return ExitCode::from(EXIT_MODEL_ERROR);
    }
    ExitCode::SUCCESS
}

/// Inputs of the HTML pages from the model's libraries: the engine maps of `Engine/data/` and
/// the `cycles/` folder of the first library that has them, and the run's drive-cycle phases.
fn page_options(cycle: Option<&crate::cycles::DriveCycle>, libraries: &[PathBuf]) -> crate::html::PageOptions {
    let find = |relative: &str| libraries.iter().map(|l| l.join(relative)).find(|p| p.exists());
    crate::html::PageOptions {
        fuel_map: find("Engine/data/fuel_map.csv"),
        full_load: find("Engine/data/full_load_torque.csv"),
        phases: cycle.map(|c| c.phases.clone()),
        cycles_dir: find("cycles"),
        png: true,
    }
}

fn check(args: &ModelArgs) -> ExitCode {
    let mut sources = SourceMap::new();
    match hyb_lang::check_file(&mut sources, &args.file, &args.options()) {
        Ok(flat) => {
            println!(
                "{}: model `{}` is valid: {} variables, {} equations",
                args.file.display(),
                flat.name,
                flat.variables.len(),
                flat.equations.len()
            );
            ExitCode::SUCCESS
        }
        Err(diagnostics) => report(&sources, &diagnostics),
    }
}

fn flatten(args: &ModelArgs, json: bool, structure: bool) -> ExitCode {
    let mut sources = SourceMap::new();
    match hyb_lang::check_file(&mut sources, &args.file, &args.options()) {
        Ok(flat) if structure => match hyb_lang::structure::analyze(&flat) {
            Ok(analysis) => {
                print!("{}", hyb_lang::structure::describe(&analysis, &flat));
                ExitCode::SUCCESS
            }
            Err(diagnostics) => report(&sources, &diagnostics),
        },
        Ok(flat) => {
            if json {
                match serde_json::to_string_pretty(&flat) {
                    Ok(text) => println!("{text}"),
                    Err(e) => {
                        eprintln!("error: cannot write the flat model as JSON: {e}");
                        return ExitCode::from(EXIT_MODEL_ERROR);
                    }
                }
            } else {
                print!("{}", flat.dump_with_sources(&sources));
            }
            ExitCode::SUCCESS
        }
        Err(diagnostics) => report(&sources, &diagnostics),
    }
}

fn report(sources: &SourceMap, diagnostics: &[hyb_lang::diagnostic::Diagnostic]) -> ExitCode {
    render::emit_to_stderr(sources, diagnostics);
    let n = diagnostics.len();
    eprintln!("error: {n} problem{} found", if n == 1 { "" } else { "s" });
    ExitCode::from(EXIT_MODEL_ERROR)
}
