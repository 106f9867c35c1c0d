//! One HTML page per run (and one per comparison) with the run's tables and figures together:
//! plain HTML and CSS, the SVG figures inline, no JavaScript, nothing from the network. The page
//! reads only the files a run leaves in its output directory, so it can be made at any time
//! after the run:
//! - `<model>.summary.json` (required): run settings, solver statistics, final values, and the
//!   `report` object when the run wrote one; every JSON object and array in it is rendered
//!   generically as tables, so the page does not depend on the report's exact fields;
//! - `<model>.csv` (optional): the time series, for the figures;
//! - `<model>.report.csv` (optional): the per-phase report rows, as a table.
//!
//! The figures are written beside the page (`<model>.speed_soc.svg`, `.png`, ...) and shown
//! inline; the page links the files by relative paths, so the directory can be moved as a
//! whole. A figure whose data is missing (no `soc`, no engine speed, no fuel map) is skipped and
//! the page says why; only an unreadable or malformed summary, or an unwritable directory, is an
//! error.
//!
//! ```no_run
//! // After `hybc simulate models/base.hyb --cycle nedc --out /tmp/run`:
//! let page = hybc::html::write_run_page(std::path::Path::new("/tmp/run"), "Base").unwrap();
//! println!("open {}", page.html.display());
//! // After `hybc compare models/*.hyb --cycle nedc --out /tmp/cmp`:
//! hybc::html::write_compare_page(std::path::Path::new("/tmp/cmp")).unwrap();
//! ```

use crate::cycles::Phase;
use crate::plot::{self, CompareRow, EnergyBar, EngineMap, OperatingPoints, SpeedSoc};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a page could not be written.
#[derive(Debug, thiserror::Error)]
pub enum HtmlError {
    #[error("cannot read `{path}`: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("malformed `{path}`: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("cannot write `{path}`: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// Inputs of a page that are not in the run's directory.
#[derive(Clone, Debug, Default)]
pub struct PageOptions {
    /// The engine fuel map (g/s over rad/s x N.m) for the BSFC contours.
    pub fuel_map: Option<PathBuf>,
    /// The engine full-load torque curve (N.m over rad/s).
    pub full_load: Option<PathBuf>,
    /// The drive cycle's phases; when None, they are looked for in the report (an array of
    /// objects with a name and start/end times) and from the cycle name in the summary.
    pub phases: Option<Vec<Phase>>,
    /// The library's `cycles/` folder (for phases by cycle name).
    pub cycles_dir: Option<PathBuf>,
    /// Also write PNG copies of the figures.
    pub png: bool,
}

impl PageOptions {
    /// The project's engine maps and cycles: `library/Engine/data/` and `library/cycles/` in the
    /// nearest `library/` above the current directory, or under an entry of `HYB_PATH`; PNG
    /// copies on.
    pub fn discover() -> PageOptions {
        let mut roots: Vec<PathBuf> = Vec::new();
        if let Some(var) = std::env::var_os("HYB_PATH") {
            roots.extend(std::env::split_paths(&var).filter(|p| !p.as_os_str().is_empty()));
        }
        if let Ok(cwd) = std::env::current_dir() {
            roots.extend(cwd.ancestors().map(|d| d.join("library")));
        }
        let find = |rel: &str| roots.iter().map(|r| r.join(rel)).find(|p| p.exists());
        PageOptions {
            fuel_map: find("Engine/data/fuel_map.csv"),
            full_load: find("Engine/data/full_load_torque.csv"),
            phases: None,
            cycles_dir: find("cycles"),
            png: true,
        }
    }
}

/// What a page call wrote.
#[derive(Clone, Debug, Default)]
pub struct Page {
    pub html: PathBuf,
    /// The figure files written beside the page.
    pub figures: Vec<PathBuf>,
    /// Figures left out, with the reason.
    pub skipped: Vec<String>,
}

// ---------------------------------------------------------------------------------------------
// Reading the run's files

/// Columns of a CSV file: header names and, per column, the values (NaN where a cell is not a
/// number).
#[derive(Clone, Debug, Default)]
pub struct Columns {
    pub names: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Columns {
    /// Reads a CSV file with a header row.
    pub fn read(path: &Path) -> Result<Columns, HtmlError> {
        Columns::read_where(path, &|_| true)
    }

    /// Reads only the columns whose name `keep` accepts (a run's CSV without `--interval` can
    /// hold every solver point of every variable: the figures need a few columns of it).
    pub fn read_where(path: &Path, keep: &dyn Fn(&str) -> bool) -> Result<Columns, HtmlError> {
        let read = |e: String| HtmlError::Read { path: path.to_path_buf(), reason: e };
        let mut r = csv::ReaderBuilder::new().flexible(true).from_path(path).map_err(|e| read(e.to_string()))?;
        let header: Vec<String> = r.headers().map_err(|e| read(e.to_string()))?.iter().map(|s| s.trim().to_string()).collect();
        let kept: Vec<usize> = (0..header.len()).filter(|&k| keep(&header[k])).collect();
        let names = kept.iter().map(|&k| header[k].clone()).collect();
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| HtmlError::Format { path: path.to_path_buf(), reason: e.to_string() })?;
            rows.push(kept.iter().map(|&k| rec.get(k).unwrap_or("").trim().to_string()).collect());
        }
        Ok(Columns { names, rows })
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The column as numbers, or None when there is no such column.
    pub fn numbers(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.index(name)?;
        Some(self.rows.iter().map(|r| r.get(k).and_then(|c| c.parse::<f64>().ok()).unwrap_or(f64::NAN)).collect())
    }

    /// The first of `names` that exists, as numbers.
    fn first_of(&self, names: &[&str]) -> Option<(String, Vec<f64>)> {
        names.iter().find_map(|n| self.numbers(n).map(|v| (n.to_string(), v)))
    }
}

fn read_json(path: &Path) -> Result<Value, HtmlError> {
    let text = std::fs::read_to_string(path).map_err(|e| HtmlError::Read { path: path.to_path_buf(), reason: e.to_string() })?;
    serde_json::from_str(&text).map_err(|e| HtmlError::Format { path: path.to_path_buf(), reason: e.to_string() })
}

/// The final values of the summary by name.
fn final_values(summary: &Value) -> Vec<(String, f64)> {
    summary
        .get("final_values")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|v| Some((v.get("name")?.as_str()?.to_string(), v.get("value")?.as_f64().unwrap_or(f64::NAN))))
                .collect()
        })
        .unwrap_or_default()
}

// ---------------------------------------------------------------------------------------------
// HTML building blocks

/// Escapes text for HTML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A number for a table: integers as such, otherwise 6 significant digits (exponent form
/// outside 1e-3 .. 1e7).
pub fn format_number(x: f64) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    if x == x.trunc() && x.abs() < 1e7 {
        return format!("{}", x as i64);
    }
    let a = x.abs();
    if !(1e-3..1e7).contains(&a) {
        let s = format!("{x:.5e}");
        return match s.split_once('e') {
            Some((m, e)) if m.contains('.') => format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.')),
            _ => s,
        };
    }
    let digits = (5 - a.log10().floor() as i32).clamp(0, 9) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn scalar_text(v: &Value) -> Option<String> {
    match v {
        Value::Null => Some("—".into()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.as_f64().map(format_number).unwrap_or_else(|| n.to_string())),
        Value::String(s) => Some(s.clone()),
        _ => None,
    }
}

/// A cell: scalars as text (numbers right-aligned), nested values as compact JSON.
fn cell(v: &Value) -> String {
    match scalar_text(v) {
        Some(t) if v.is_number() => format!("<td class=\"num\">{}</td>", escape(&t)),
        Some(t) => format!("<td>{}</td>", escape(&t)),
        None => format!("<td><code>{}</code></td>", escape(&v.to_string())),
    }
}

/// Renders any JSON value as HTML tables: an object's scalar members as a two-column table and
/// each nested member under its own heading; an array of objects as one table (columns: the
/// union of their keys in order of first appearance); an array of scalars as one row.
pub fn json_tables(v: &Value, depth: usize) -> String {
    let mut out = String::new();
    let h = (depth + 3).min(6);
    match v {
        Value::Object(map) => {
            let scalars: Vec<_> = map.iter().filter(|(_, v)| scalar_text(v).is_some() || is_scalar_array(v)).collect();
            if !scalars.is_empty() {
                out.push_str("<table class=\"kv\">\n");
                for (k, v) in scalars {
                    let value = match v {
                        Value::Array(a) => {
                            escape(&a.iter().map(|x| scalar_text(x).unwrap_or_default()).collect::<Vec<_>>().join(", "))
                        }
                        _ => escape(&scalar_text(v).unwrap_or_default()),
                    };
                    let class = if v.is_number() { " class=\"num\"" } else { "" };
                    let _ = writeln!(out, "<tr><th>{}</th><td{class}>{value}</td></tr>", escape(k));
                }
                out.push_str("</table>\n");
            }
            for (k, v) in map.iter().filter(|(_, v)| scalar_text(v).is_none() && !is_scalar_array(v)) {
                let _ = writeln!(out, "<h{h}>{}</h{h}>", escape(k));
                if depth >= 6 {
                    let _ = writeln!(out, "<pre>{}</pre>", escape(&v.to_string()));
                } else {
                    out.push_str(&json_tables(v, depth + 1));
                }
            }
        }
        Value::Array(items) if items.iter().all(Value::is_object) && !items.is_empty() => {
            let mut keys: Vec<String> = Vec::new();
            for it in items {
                for k in it.as_object().into_iter().flat_map(|m| m.keys()) {
                    if !keys.contains(k) {
                        keys.push(k.clone());
                    }
                }
            }
            // The row's name first (JSON objects come with sorted keys).
            for name in ["phase", "name", "model"] {
                if let Some(k) = keys.iter().position(|k| k == name) {
                    let key = keys.remove(k);
                    keys.insert(0, key);
                }
            }
            out.push_str("<table>\n<tr>");
            for k in &keys {
                let _ = write!(out, "<th>{}</th>", escape(k));
            }
            out.push_str("</tr>\n");
            for it in items {
                out.push_str("<tr>");
                for k in &keys {
                    out.push_str(&it.get(k).map(cell).unwrap_or_else(|| "<td></td>".into()));
                }
                out.push_str("</tr>\n");
            }
            out.push_str("</table>\n");
        }
        Value::Array(items) => {
            out.push_str("<table>\n<tr>");
            for it in items {
                out.push_str(&cell(it));
            }
            out.push_str("</tr>\n</table>\n");
        }
        other => {
            let _ = writeln!(out, "<p>{}</p>", escape(&scalar_text(other).unwrap_or_default()));
        }
    }
    out
}

fn is_scalar_array(v: &Value) -> bool {
    v.as_array().is_some_and(|a| a.iter().all(|x| scalar_text(x).is_some()))
}

/// A CSV file as an HTML table (numbers formatted, right-aligned).
pub fn csv_table(cols: &Columns) -> String {
    let mut out = String::from("<table>\n<tr>");
    for n in &cols.names {
        let _ = write!(out, "<th>{}</th>", escape(n));
    }
    out.push_str("</tr>\n");
    for row in &cols.rows {
        out.push_str("<tr>");
        for c in row {
            match c.parse::<f64>() {
                Ok(x) => {
                    let _ = write!(out, "<td class=\"num\">{}</td>", escape(&format_number(x)));
                }
                Err(_) => {
                    let _ = write!(out, "<td>{}</td>", escape(c));
                }
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
    out
}

const STYLE: &str = "body{font-family:'DejaVu Sans',Verdana,sans-serif;margin:1.5em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em;border-bottom:2px solid #0072b2}h2{font-size:1.25em;margin-top:1.6em;color:#0072b2}
table{border-collapse:collapse;margin:0.5em 0 1em;font-size:0.9em;display:block;overflow-x:auto;max-width:100%}th,td{border:1px solid #ccc;padding:2px 8px;text-align:left}
th{background:#f0f4f8}td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1em 0}figure svg{max-width:100%;height:auto}figcaption{font-size:0.85em;color:#555}
.note{color:#a33}details{margin:0.5em 0}";

fn document(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{t}</title>\n<style>\n{STYLE}\n</style>\n</head>\n<body>\n<h1>{t}</h1>\n{body}</body>\n</html>\n",
        t = escape(title)
    )
}

fn write_page(path: &Path, text: &str) -> Result<(), HtmlError> {
    plot::write_atomically(path, text.as_bytes()).map_err(|e| HtmlError::Write { path: path.to_path_buf(), reason: e.to_string() })
}

/// Draws one figure as `<stem>.svg` (and `.png`), and returns its HTML: the SVG inline with
/// links to the files. A failure is recorded in `page.skipped` and gives no HTML.
fn figure(
    dir: &Path,
    stem: &str,
    caption: &str,
    png: bool,
    page: &mut Page,
    draw: &dyn Fn(&Path) -> Result<(), plot::PlotError>,
) -> String {
    let svg = dir.join(format!("{stem}.svg"));
    if let Err(e) = draw(&svg) {
        page.skipped.push(format!("{caption}: {e}"));
        return String::new();
    }
    page.figures.push(svg.clone());
    let mut links = format!("<a href=\"{0}\">{0}</a>", escape(&format!("{stem}.svg")));
    if png {
        let png_path = dir.join(format!("{stem}.png"));
        match draw(&png_path) {
            Ok(()) => {
                page.figures.push(png_path);
                let _ = write!(links, " · <a href=\"{0}\">{0}</a>", escape(&format!("{stem}.png")));
            }
            Err(e) => page.skipped.push(format!("{caption} (PNG): {e}")),
        }
    }
    let inline = std::fs::read_to_string(&svg).unwrap_or_default();
    let inline = match inline.find("<svg") {
        Some(k) => &inline[k..],
        None => "",
    };
    if inline.is_empty() {
        format!("<figure><img src=\"{}\" alt=\"{}\"><figcaption>{} ({links})</figcaption></figure>\n", escape(&format!("{stem}.svg")), escape(caption), escape(caption))
    } else {
        format!("<figure>\n{inline}\n<figcaption>{} ({links})</figcaption></figure>\n", escape(caption))
    }
}

// ---------------------------------------------------------------------------------------------
// The run page

/// The time-series columns the figures use (see [`write_run_page_with`] for the fallbacks).
const SERIES_COLUMNS: [&str; 10] =
    ["time", "v_cycle", "v", "car.v", "soc", "w_engine", "rpm", "powertrain.w_e", "tau_engine", "powertrain.tau_e"];

/// The report variables of the convention (models/README.md, "Report variables"), shown first.
pub const REPORT_VARIABLES: [&str; 26] = [
    "distance", "fuel_volume_l", "fuel_economy", "soc", "E_stored", "soc_start", "s_nom", "eta_engine_mean",
    "eta_hybrid_mean", "E_fuel", "E_engine", "E_recharge", "E_direct_traction", "E_hybrid_traction", "E_regen",
    "E_mech_brake", "E_engine_brake", "E_aero", "E_rolling", "E_driveline_loss", "E_kinetic", "v_err_max",
    "v_err_rms", "v_cycle", "v_err", "E_mech_brake_primary",
];

/// The bars of Fig. 2.4.4 / 4.4.1.4 from the final values: label (position, what, variable)
/// and the variable names tried in order.
pub const ENERGY_FLOWS: [(&str, &[&str]); 12] = [
    ("4 fuel energy (E_fuel)", &["E_fuel"]),
    ("engine work (E_engine)", &["E_engine"]),
    ("5 recharging (E_recharge)", &["E_recharge"]),
    ("6 direct traction (E_direct_traction)", &["E_direct_traction"]),
    ("7 hybrid traction (E_hybrid_traction)", &["E_hybrid_traction"]),
    ("8 regenerative braking (E_regen)", &["E_regen"]),
    ("9 mechanical braking (E_mech_brake)", &["E_mech_brake", "E_mech_brake_primary"]),
    ("engine braking (E_engine_brake)", &["E_engine_brake"]),
    ("10 aerodynamic (E_aero)", &["E_aero"]),
    ("11 rolling (E_rolling)", &["E_rolling"]),
    ("driveline loss (E_driveline_loss)", &["E_driveline_loss"]),
    ("kinetic energy at the end (E_kinetic)", &["E_kinetic"]),
];

/// The energy bars a run's final values allow.
pub fn energy_flows(values: &[(String, f64)]) -> Vec<EnergyBar> {
    let get = |n: &str| values.iter().find(|(k, _)| k == n).map(|(_, v)| *v);
    ENERGY_FLOWS
        .iter()
        .filter_map(|(label, names)| names.iter().find_map(|n| get(n)).map(|j| EnergyBar { label: label.to_string(), joules: j }))
        .collect()
}

/// Phases from a JSON value: the first array (depth first) of objects each with a name
/// (`name` or `phase`) and numeric start and end times (`start`/`t_start`/`start_s`/`t0`,
/// `end`/`t_end`/`end_s`/`t1`).
pub fn phases_from_json(v: &Value) -> Option<Vec<Phase>> {
    const NAME: [&str; 2] = ["name", "phase"];
    const START: [&str; 4] = ["start", "t_start", "start_s", "t0"];
    const END: [&str; 4] = ["end", "t_end", "end_s", "t1"];
    let field = |o: &Value, keys: &[&str]| keys.iter().find_map(|k| o.get(*k).and_then(Value::as_f64));
    match v {
        Value::Array(items) if !items.is_empty() => {
            let phases: Option<Vec<Phase>> = items
                .iter()
                .map(|o| {
                    Some(Phase {
                        name: NAME.iter().find_map(|k| o.get(*k).and_then(Value::as_str))?.to_string(),
                        start: field(o, &START)?,
                        end: field(o, &END)?,
                    })
                })
                .collect();
            phases.or_else(|| items.iter().find_map(phases_from_json))
        }
        Value::Object(map) => map.values().find_map(phases_from_json),
        _ => None,
    }
}

/// The phases without the rows that cover other phases (a report's total row, e.g. "NEDC" over
/// 0-1180 s after ECE and EUDC), so that only the boundaries between phases are marked.
pub fn without_totals(phases: Vec<Phase>) -> Vec<Phase> {
    let covers = |p: &Phase, q: &Phase| q.start >= p.start && q.end <= p.end && (q.end - q.start) < (p.end - p.start);
    phases.iter().filter(|p| !phases.iter().any(|q| covers(p, q))).cloned().collect()
}

/// Phases from the columns of a report CSV (the same names as [`phases_from_json`]).
fn phases_from_csv(cols: &Columns) -> Option<Vec<Phase>> {
    let col = |keys: &[&str]| keys.iter().find_map(|k| cols.index(k));
    let (n, s, e) = (col(&["phase", "name"])?, col(&["start", "t_start", "start_s", "t0"])?, col(&["end", "t_end", "end_s", "t1"])?);
    cols.rows
        .iter()
        .map(|r| Some(Phase { name: r.get(n)?.clone(), start: r.get(s)?.parse().ok()?, end: r.get(e)?.parse().ok()? }))
        .collect::<Option<Vec<_>>>()
        .filter(|p| !p.is_empty())
}

/// The figures section of a page and the list of figures left out.
fn push_figures(body: &mut String, figs: &str, skipped: &[String]) {
    if !figs.is_empty() {
        body.push_str("<h2>Figures</h2>\n");
        body.push_str(figs);
    }
    if !skipped.is_empty() {
        body.push_str("<h2>Not shown</h2>\n<ul>\n");
        for s in skipped {
            let _ = writeln!(body, "<li>{}</li>", escape(s));
        }
        body.push_str("</ul>\n");
    }
}

/// The page of one run: reads `out_dir/<model>.summary.json` (and the CSV files when present),
/// draws the figures the data allow and writes `out_dir/<model>.html`. Engine maps and cycles
/// from [`PageOptions::discover`].
pub fn write_run_page(out_dir: &Path, model: &str) -> Result<Page, HtmlError> {
    write_run_page_with(out_dir, model, &PageOptions::discover())
}

/// [`write_run_page`] with explicit inputs.
pub fn write_run_page_with(out_dir: &Path, model: &str, opts: &PageOptions) -> Result<Page, HtmlError> {
    let summary_path = out_dir.join(format!("{model}.summary.json"));
    let summary = read_json(&summary_path)?;
    let mut page = Page { html: out_dir.join(format!("{model}.html")), ..Page::default() };
    let series = match Columns::read_where(&out_dir.join(format!("{model}.csv")), &|n| SERIES_COLUMNS.contains(&n)) {
        Ok(c) => Some(c),
        Err(e) => {
            page.skipped.push(format!("time-series figures: {e}"));
            None
        }
    };
    let report_csv_path = out_dir.join(format!("{model}.report.csv"));
    let report_csv = if report_csv_path.exists() {
        match Columns::read(&report_csv_path) {
            Ok(c) => Some(c),
            Err(e) => {
                page.skipped.push(format!("report table: {e}"));
                None
            }
        }
    } else {
        None
    };
    let report = summary.get("report").filter(|r| !r.is_null());
    let values = final_values(&summary);

    // Phases: given, else from the report, else from the cycle's name.
    let phases = opts
        .phases
        .clone()
        .or_else(|| report.and_then(phases_from_json).map(without_totals))
        .or_else(|| report_csv.as_ref().and_then(phases_from_csv).map(without_totals))
        .or_else(|| {
            let name = summary.pointer("/options/cycle").or_else(|| summary.get("cycle")).and_then(Value::as_str)?;
            let dir = opts.cycles_dir.as_ref()?;
            crate::cycles::builtin(&name.to_ascii_lowercase(), dir).ok().map(|c| c.phases)
        })
        .unwrap_or_default();

    let mut body = String::new();
    let partial = summary.get("partial").and_then(Value::as_bool).unwrap_or(false);
    if partial {
        let err = summary.get("error").and_then(Value::as_str).unwrap_or("the solver stopped early");
        let _ = writeln!(body, "<p class=\"note\">Partial run: {}</p>", escape(err));
    }

    // Run information: the summary's scalar members and its small objects (options, stats).
    body.push_str("<h2>Run</h2>\n");
    if let Value::Object(map) = &summary {
        let info: serde_json::Map<String, Value> =
            map.iter().filter(|(k, _)| !matches!(k.as_str(), "final_values" | "report")).map(|(k, v)| (k.clone(), v.clone())).collect();
        body.push_str(&json_tables(&Value::Object(info), 0));
    }

    // Key results: the report variables the run has.
    let key: Vec<&(String, f64)> = REPORT_VARIABLES.iter().filter_map(|n| values.iter().find(|(k, _)| k == n)).collect();
    if !key.is_empty() {
        body.push_str("<h2>Results at the end of the run</h2>\n<table class=\"kv\">\n");
        for (k, v) in key {
            let _ = writeln!(body, "<tr><th>{}</th><td class=\"num\">{}</td></tr>", escape(k), escape(&format_number(*v)));
        }
        body.push_str("</table>\n");
    }
    if let Some(r) = report {
        body.push_str("<h2>Report</h2>\n");
        body.push_str(&json_tables(r, 0));
    }
    if let Some(c) = &report_csv {
        let _ = writeln!(body, "<h2>Report per phase (<a href=\"{0}\">{0}</a>)</h2>", escape(&format!("{model}.report.csv")));
        body.push_str(&csv_table(c));
    }

    // Figures.
    let mut figs = String::new();
    if let Some(cols) = &series {
        if let Some(time) = cols.numbers("time") {
            let v = cols.first_of(&["v", "car.v"]).map(|(_, v)| v);
            let data = SpeedSoc {
                time: time.clone(),
                v_cycle: cols.numbers("v_cycle"),
                v,
                soc: cols.numbers("soc"),
                phases: phases.clone(),
                title: format!("{model}: speed{}", if cols.index("soc").is_some() { " and state of charge" } else { "" }),
            };
            figs.push_str(&figure(out_dir, &format!("{model}.speed_soc"), "Speed and SOC over time (Fig. 4.4.1.1)", opts.png, &mut page, &|p| plot::speed_and_soc(&data, p)));

            // Engine speed: `w_engine` (rad/s), else `rpm` (rpm), else the base car's
            // `powertrain.w_e` (rad/s); torque: `tau_engine`, else `powertrain.tau_e`.
            let w = cols
                .numbers("w_engine")
                .or_else(|| cols.numbers("rpm").map(|r| r.iter().map(|x| x * plot::RAD_S_PER_RPM).collect()))
                .or_else(|| cols.numbers("powertrain.w_e"));
            let tau = cols.first_of(&["tau_engine", "powertrain.tau_e"]).map(|(_, t)| t);
            match (w, tau, &opts.fuel_map) {
                (Some(w), Some(tau), Some(map_path)) => match EngineMap::read(map_path, opts.full_load.as_deref()) {
                    Ok(map) => {
                        let ops = OperatingPoints { time: time.clone(), w, tau };
                        let title = format!("{model}: engine operating points over BSFC [g/kWh]");
                        figs.push_str(&figure(out_dir, &format!("{model}.engine_points"), "Engine operating points (s) over the BSFC contours (Fig. 2.4.3)", opts.png, &mut page, &|p| plot::engine_operating_points(&map, &ops, &title, p)));
                    }
                    Err(e) => page.skipped.push(format!("engine operating points: {e}")),
                },
                (None, _, _) | (_, None, _) => page.skipped.push("engine operating points: the run has no w_engine/rpm and tau_engine".into()),
                (_, _, None) => page.skipped.push("engine operating points: no fuel map (library/Engine/data/fuel_map.csv) found".into()),
            }
        } else {
            page.skipped.push("time-series figures: the CSV has no `time` column".into());
        }
    }
    let bars = energy_flows(&values);
    if bars.is_empty() {
        page.skipped.push("energy flows: the run has none of the E_* report variables".into());
    } else {
        let title = format!("{model}: energy flows at the primary AMT shaft [kJ]");
        figs.push_str(&figure(out_dir, &format!("{model}.energy"), "Energy flows at the primary AMT shaft (Fig. 2.4.4, 4.4.1.4 positions)", opts.png, &mut page, &|p| plot::energy_bars(&bars, &title, p)));
    }
    push_figures(&mut body, &figs, &page.skipped);
    if !values.is_empty() {
        let _ = writeln!(body, "<h2>All final values</h2>\n<details><summary>{} variables</summary>\n<table>", values.len());
        for (k, v) in &values {
            let _ = writeln!(body, "<tr><th>{}</th><td class=\"num\">{}</td></tr>", escape(k), escape(&format_number(*v)));
        }
        body.push_str("</table>\n</details>\n");
    }
    let mut files = format!("<a href=\"{0}\">{0}</a>", escape(&format!("{model}.summary.json")));
    if series.is_some() {
        let _ = write!(files, " · <a href=\"{0}\">{0}</a>", escape(&format!("{model}.csv")));
    }
    let _ = writeln!(body, "<h2>Files</h2>\n<p>{files}</p>");

    write_page(&page.html, &document(&format!("Hyb run: {model}"), &body))?;
    Ok(page)
}

// ---------------------------------------------------------------------------------------------
// The comparison page

/// The rows of Fig. 8.3 from `compare.csv`, in either layout:
/// - long: columns `model`, `phase` and `long_column` (e.g. `delta_fe_percent`), one row per
///   model and phase;
/// - wide (as `hybc compare` writes it): a `model` column and one column per phase named
///   `<phase><wide_suffix>` (e.g. `ECE dFE %`).
///
/// Cells that are not numbers (a failed model, the base's own `x`) are left out.
pub fn compare_rows(cols: &Columns, long_column: &str, wide_suffix: &str) -> Vec<CompareRow> {
    let Some(m) = cols.index("model") else { return Vec::new() };
    let number = |r: &Vec<String>, k: usize| r.get(k).and_then(|c| c.parse::<f64>().ok()).filter(|x| x.is_finite());
    if let (Some(p), Some(v)) = (cols.index("phase"), cols.index(long_column)) {
        return cols
            .rows
            .iter()
            .filter_map(|r| Some(CompareRow { model: r.get(m)?.clone(), phase: r.get(p)?.clone(), value: number(r, v)? }))
            .collect();
    }
    let phase_columns: Vec<(usize, String)> = cols
        .names
        .iter()
        .enumerate()
        .filter_map(|(k, n)| n.strip_suffix(wide_suffix).map(|p| (k, p.trim().to_string())))
        .filter(|(_, p)| !p.is_empty())
        .collect();
    let mut out = Vec::new();
    for r in &cols.rows {
        let Some(model) = r.get(m) else { continue };
        for (k, phase) in &phase_columns {
            if let Some(value) = number(r, *k) {
                out.push(CompareRow { model: model.clone(), phase: phase.clone(), value });
            }
        }
    }
    out
}

/// The comparison page `out_dir/compare.html` from `out_dir/compare.csv` (long layout: columns
/// `model`, `phase`, `fe_l_per_100km`, `delta_fe_percent`; or the wide layout of `hybc compare`:
/// `model`, `<phase> FE l/100km`, `<phase> dFE %`; any other columns shown as they are): the
/// table and the Fig. 8.3 bars of the fuel-economy change per model and phase (and of the fuel
/// economy itself).
pub fn write_compare_page(out_dir: &Path) -> Result<Page, HtmlError> {
    write_compare_page_with(out_dir, &PageOptions::discover())
}

/// [`write_compare_page`] with explicit options (only `png` is used).
pub fn write_compare_page_with(out_dir: &Path, opts: &PageOptions) -> Result<Page, HtmlError> {
    let csv_path = out_dir.join("compare.csv");
    let cols = Columns::read(&csv_path)?;
    let mut page = Page { html: out_dir.join("compare.html"), ..Page::default() };
    let mut body = String::new();
    let _ = writeln!(body, "<h2>Fuel economy per model and phase (<a href=\"compare.csv\">compare.csv</a>)</h2>");
    body.push_str(&csv_table(&cols));
    let mut figs = String::new();
    // The change is drawn with the sign compare.csv gives it. `hybc compare` (wide layout)
    // writes the improvement (FE_base - FE) / FE_base, positive when the model uses less fuel,
    // as Fig. 8.3 plots it; the long layout's sign is whatever its writer chose.
    let delta = compare_rows(&cols, "delta_fe_percent", " dFE %");
    let long = cols.index("phase").is_some() && cols.index("delta_fe_percent").is_some();
    let y_desc = if long { "delta_fe_percent [%]" } else { "FE improvement against the base [%]" };
    if delta.is_empty() {
        page.skipped.push("fuel-economy change: compare.csv has no numeric delta_fe_percent or `<phase> dFE %` column".into());
    } else {
        figs.push_str(&figure(out_dir, "compare.delta_fe", "Fuel-economy change against the base vehicle per model and phase (Fig. 8.3)", opts.png, &mut page, &|p| {
            plot::comparison_bars(&delta, "Fuel-economy change against the base vehicle", y_desc, p)
        }));
    }
    let fe = compare_rows(&cols, "fe_l_per_100km", " FE l/100km");
    if !fe.is_empty() {
        figs.push_str(&figure(out_dir, "compare.fe", "Fuel economy per model and phase (Table 8.2)", opts.png, &mut page, &|p| {
            plot::comparison_bars(&fe, "Fuel economy", "fuel economy [l/100 km]", p)
        }));
    }
    push_figures(&mut body, &figs, &page.skipped);
    write_page(&page.html, &document("Hyb comparison", &body))?;
    Ok(page)
}
