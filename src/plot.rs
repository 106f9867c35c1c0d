//! Figures of a run, as SVG or PNG files (chosen by the file name's extension), drawn with
//! `plotters` using only pure-Rust backends: the SVG backend, the bitmap backend with its PNG
//! encoder, and text through `ab_glyph` with the DejaVu Sans font committed in
//! `assets/fonts/` (its licence beside it), so that building needs no system package.
//!
//! The figures follow the design document:
//! - [`speed_and_soc`]: trace and vehicle speed over time and, for a hybrid, the storage's state
//!   of charge in a second panel, phase boundaries marked (Fig. 4.4.1.1).
//! - [`engine_operating_points`]: the time the engine spends at each speed/torque point over the
//!   BSFC contours of the fuel map and the full-load curve (Fig. 2.4.3, 4.4.1.2).
//! - [`energy_bars`]: the energy flows at the primary AMT shaft in kJ (Fig. 2.4.4, 4.4.1.4).
//! - [`comparison_bars`]: fuel-economy change per model and phase (Fig. 8.3).
//!
//! Every function writes its file atomically (a temporary file in the same directory, then a
//! rename) and returns a [`PlotError`] naming the file; nothing here panics on bad data (NaN and
//! infinite samples are skipped).
//!
//! ```no_run
//! use hybc::plot;
//! let time = vec![0.0, 1.0, 2.0];
//! let data = plot::SpeedSoc {
//!     time: time.clone(),
//!     v_cycle: Some(vec![0.0, 1.0, 2.0]),
//!     v: Some(vec![0.0, 0.9, 2.1]),
//!     soc: None,
//!     phases: vec![],
//!     title: "Base, NEDC".into(),
//! };
//! plot::speed_and_soc(&data, std::path::Path::new("/tmp/speed.svg")).unwrap();
//! let map = plot::EngineMap::read(
//!     std::path::Path::new("library/Engine/data/fuel_map.csv"),
//!     Some(std::path::Path::new("library/Engine/data/full_load_torque.csv")),
//! ).unwrap();
//! let ops = plot::OperatingPoints { time, w: vec![150.0; 3], tau: vec![50.0; 3] };
//! plot::engine_operating_points(&map, &ops, "Base", std::path::Path::new("/tmp/bsfc.png")).unwrap();
//! ```

use crate::cycles::Phase;
use hyb_lang::tables::{Table1D, Table2D};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

/// Why a figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot write plot `{path}`: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("cannot draw plot `{path}`: {reason}")]
    Draw { path: PathBuf, reason: String },
    #[error("plot file `{path}` must end in .svg or .png")]
    Format { path: PathBuf },
    #[error("nothing to plot in `{path}`: {reason}")]
    NoData { path: PathBuf, reason: String },
    #[error("cannot read `{path}`: {reason}")]
    Input { path: PathBuf, reason: String },
}

/// The embedded font (DejaVu Sans, Bitstream Vera licence: `assets/fonts/LICENSE-DejaVu.txt`).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font for the family plotters asks for ("sans-serif") in every style,
/// once per process. `ab_glyph` has no system fonts: text in any other family would fail.
fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic, FontStyle::Oblique] {
            // The font is a valid TrueType file (checked by the tests); an error would only make
            // text fail later with a drawing error, never a panic.
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

const FONT_FAMILY: &str = "sans-serif";

/// The output format, from the file name's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    pub fn of(path: &Path) -> Result<Format, PlotError> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("svg") => Ok(Format::Svg),
            Some("png") => Ok(Format::Png),
            _ => Err(PlotError::Format { path: path.to_path_buf() }),
        }
    }
}

/// A figure that can draw itself on any plotters backend.
trait Figure {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32) {
        (960, 600)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `figure` into `path` (format from the extension), atomically.
fn save(figure: &impl Figure, path: &Path) -> Result<(), PlotError> {
    register_font();
    let format = Format::of(path)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let draw_err = |reason: String| PlotError::Draw { path: path.to_path_buf(), reason };
    let io_err = |e: std::io::Error| PlotError::Io { path: path.to_path_buf(), reason: e.to_string() };
    let size = figure.size();
    match format {
        Format::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                figure.draw(&root).map_err(draw_err)?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            write_atomically(path, text.as_bytes()).map_err(io_err)
        }
        Format::Png => {
            // The bitmap backend encodes by the file's extension, so the temporary file keeps
            // `.png` at the end.
            let tmp = path.with_file_name(format!(".{name}.tmp.png"));
            let drawn = (|| {
                let root = BitMapBackend::new(&tmp, size).into_drawing_area();
                figure.draw(&root)?;
                root.present().map_err(|e| e.to_string())
            })();
            if let Err(reason) = drawn {
                let _ = std::fs::remove_file(&tmp);
                return Err(draw_err(reason));
            }
            std::fs::rename(&tmp, path).map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                io_err(e)
            })
        }
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it over `path`.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let result = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    let result = result.and_then(|_| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Tick labels without a fractional part (time, speed, rpm, torque, kJ).
fn int_label(x: &f64) -> String {
    format!("{x:.0}")
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// The series labels of a chart in its upper right corner, on a light box (every figure's legend).
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(chart: &mut ChartContext<'a, DB, CT>) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT_FAMILY, 14))
        .draw()
        .map_err(err)
}

/// Finite (min, max) of the values, or None.
fn finite_range<'a>(values: impl IntoIterator<Item = &'a f64>) -> Option<(f64, f64)> {
    values.into_iter().filter(|v| v.is_finite()).fold(None, |acc, &v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A range with some room, never empty.
fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    if hi > lo {
        let d = (hi - lo) * frac;
        (lo - d, hi + d)
    } else {
        (lo - 1.0, hi + 1.0)
    }
}

/// The colour of series `i` (a fixed, colour-blind-friendly cycle: Okabe-Ito).
pub fn series_color(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
        RGBColor(120, 120, 120),
        RGBColor(240, 228, 66),
    ];
    C[i % C.len()]
}

/// Most points a line is drawn with: a run written at every solver point (no `--interval`)
/// has 1e5 and more, which a figure cannot show and an SVG file should not hold.
pub const MAX_LINE_POINTS: usize = 4000;

/// Points (x, y) of two series with both finite, every k-th point so that at most
/// [`MAX_LINE_POINTS`] remain (the last point always kept).
fn xy(x: &[f64], y: &[f64], scale: f64) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    let stride = n.div_ceil(MAX_LINE_POINTS).max(1);
    (0..n)
        .filter(|k| k % stride == 0 || *k + 1 == n)
        .filter(|&k| x[k].is_finite() && y[k].is_finite())
        .map(|k| (x[k], y[k] * scale))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Speed and SOC (Fig. 4.4.1.1)

/// Data of [`speed_and_soc`]: time (s), speeds (m/s, drawn in km/h), state of charge (1, drawn
/// in %), the cycle's phases (their boundaries are marked and named).
#[derive(Clone, Debug, Default)]
pub struct SpeedSoc {
    pub time: Vec<f64>,
    pub v_cycle: Option<Vec<f64>>,
    pub v: Option<Vec<f64>>,
    pub soc: Option<Vec<f64>>,
    pub phases: Vec<Phase>,
    pub title: String,
}

/// Legend labels of [`speed_and_soc`].
pub const LABEL_V_CYCLE: &str = "v_cycle (trace)";
pub const LABEL_V: &str = "v (vehicle)";
pub const LABEL_SOC: &str = "soc";

/// Speed (km/h) of the trace and of the vehicle over time and, when the run has it, the state
/// of charge (%) in a second panel below, sharing the time axis; vertical lines at the phase
/// boundaries (Fig. 4.4.1.1).
pub fn speed_and_soc(data: &SpeedSoc, path: &Path) -> Result<(), PlotError> {
    if data.time.is_empty() || (data.v_cycle.is_none() && data.v.is_none() && data.soc.is_none()) {
        return Err(PlotError::NoData { path: path.to_path_buf(), reason: "no time series of v_cycle, v or soc".into() });
    }
    save(data, path)
}

impl SpeedSoc {
    fn draw_phases<DB: DrawingBackend>(
        &self,
        chart: &mut ChartContext<DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>,
        (y0, y1): (f64, f64),
        names: bool,
    ) -> Result<(), String> {
        let style = ShapeStyle::from(RGBColor(110, 110, 110)).stroke_width(1);
        for (k, p) in self.phases.iter().enumerate() {
            if k > 0 && p.start.is_finite() {
                chart.draw_series(DashedLineSeries::new(vec![(p.start, y0), (p.start, y1)], 6, 4, style)).map_err(err)?;
            }
            if names && p.start.is_finite() {
                let font = (FONT_FAMILY, 15).into_font().color(&RGBColor(80, 80, 80));
                chart
                    .draw_series(std::iter::once(Text::new(p.name.clone(), (p.start, y1), font)))
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

impl Figure for SpeedSoc {
    fn size(&self) -> (u32, u32) {
        if self.soc.is_some() {
            (1000, 720)
        } else {
            (1000, 480)
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(&self.title, (FONT_FAMILY, 22)).map_err(err)?;
        let (t0, t1) = finite_range(&self.time).unwrap_or((0.0, 1.0));
        let (t0, t1) = if t1 > t0 { (t0, t1) } else { (t0, t0 + 1.0) };
        let (top, bottom) = match self.soc {
            Some(_) => {
                let (a, b) = root.split_vertically(root.dim_in_pixel().1 as i32 * 6 / 10);
                (a, Some(b))
            }
            None => (root.clone(), None),
        };

        let speeds: Vec<(&str, &Vec<f64>, ShapeStyle)> = [
            (LABEL_V_CYCLE, self.v_cycle.as_ref(), ShapeStyle::from(RGBColor(0, 0, 0)).stroke_width(2)),
            (LABEL_V, self.v.as_ref(), ShapeStyle::from(series_color(1)).stroke_width(1)),
        ]
        .into_iter()
        .filter_map(|(l, v, s)| v.map(|v| (l, v, s)))
        .collect();
        if !speeds.is_empty() {
            let vmax = speeds.iter().filter_map(|(_, v, _)| finite_range(v.iter()).map(|r| r.1 * 3.6)).fold(0.0, f64::max);
            let y1 = if vmax > 0.0 { vmax * 1.12 } else { 10.0 };
            let mut chart = ChartBuilder::on(&top)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(t0..t1, 0.0..y1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .y_desc("speed [km/h]")
                .x_label_formatter(&int_label)
                .y_label_formatter(&int_label)
                .label_style((FONT_FAMILY, 14))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(err)?;
            for (label, v, style) in &speeds {
                let color = style.color;
                chart
                    .draw_series(LineSeries::new(xy(&self.time, v, 3.6), *style))
                    .map_err(err)?
                    .label(*label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            }
            self.draw_phases(&mut chart, (0.0, y1), true)?;
            draw_legend(&mut chart)?;
        }
        if let (Some(area), Some(soc)) = (bottom, &self.soc) {
            let (lo, hi) = finite_range(soc.iter()).map(|(a, b)| (a * 100.0, b * 100.0)).unwrap_or((0.0, 100.0));
            let (lo, hi) = padded(lo, hi, 0.1);
            let mut chart = ChartBuilder::on(&area)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(t0..t1, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .y_desc("SOC [%]")
                .x_label_formatter(&int_label)
                .label_style((FONT_FAMILY, 14))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(err)?;
            let color = series_color(0);
            chart
                .draw_series(LineSeries::new(xy(&self.time, soc, 100.0), color.stroke_width(2)))
                .map_err(err)?
                .label(LABEL_SOC)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            self.draw_phases(&mut chart, (lo, hi), false)?;
            draw_legend(&mut chart)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Engine operating points over BSFC contours (Fig. 2.4.3)

/// rad/s per rpm.
pub const RAD_S_PER_RPM: f64 = std::f64::consts::PI / 30.0;

/// Brake-specific fuel consumption, g/kWh, of a fuel flow `mdot` (g/s) at engine speed `w`
/// (rad/s) and brake torque `tau` (N.m): BSFC = 3.6e6 mdot / P with P = w tau in W (3.6e6 J per
/// kWh). None where the engine delivers no power (P <= 0: BSFC is not defined there).
pub fn bsfc_g_per_kwh(mdot_g_s: f64, w: f64, tau: f64) -> Option<f64> {
    let p = w * tau;
    (p > 0.0 && mdot_g_s.is_finite() && p.is_finite()).then(|| 3.6e6 * mdot_g_s / p)
}

/// The engine's fuel map (g/s over rad/s x N.m, `library/Engine/data/fuel_map.csv`) and its
/// full-load torque (N.m over rad/s, `library/Engine/data/full_load_torque.csv`).
#[derive(Clone, Debug)]
pub struct EngineMap {
    pub fuel: Table2D,
    pub full_load: Option<Table1D>,
}

impl EngineMap {
    /// Reads the maps with the table code of the language (`hyb_lang::tables`), so that the plot
    /// sees the same numbers as the model.
    pub fn read(fuel_map: &Path, full_load: Option<&Path>) -> Result<EngineMap, PlotError> {
        let input = |p: &Path, e: hyb_lang::tables::TableError| PlotError::Input { path: p.to_path_buf(), reason: e.to_string() };
        let fuel = hyb_lang::tables::read_2d(fuel_map).map_err(|e| input(fuel_map, e))?;
        let full_load = match full_load {
            Some(p) => Some(hyb_lang::tables::read_1d(p, 2).map_err(|e| input(p, e))?),
            None => None,
        };
        Ok(EngineMap { fuel, full_load })
    }

    /// BSFC (g/kWh) at `w` (rad/s), `tau` (N.m): the map's fuel flow (bilinear) through
    /// [`bsfc_g_per_kwh`]. None at no power or above the full-load curve.
    pub fn bsfc(&self, w: f64, tau: f64) -> Option<f64> {
        if let Some(fl) = &self.full_load {
            if tau > fl.eval(w) + 1e-9 {
                return None;
            }
        }
        bsfc_g_per_kwh(self.fuel.eval(w, tau), w, tau)
    }

    /// Speed range (rad/s) of the map where the engine runs (speeds above 0) and the torque
    /// range (N.m) above 0 up to the full-load maximum.
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let w_lo = self.full_load.as_ref().and_then(|f| f.x.first().copied()).unwrap_or_else(|| {
            self.fuel.u1.iter().copied().find(|&w| w > 0.0).unwrap_or(1.0)
        });
        let w_hi = self.full_load.as_ref().and_then(|f| f.x.last().copied()).unwrap_or(*self.fuel.u1.last().unwrap_or(&1.0));
        let t_hi = match &self.full_load {
            Some(f) => f.y.iter().copied().fold(0.0, f64::max),
            None => *self.fuel.u2.last().unwrap_or(&1.0),
        };
        ((w_lo, w_hi.max(w_lo + 1.0)), (0.0, t_hi.max(1.0)))
    }

    /// BSFC on a regular `n_w` x `n_tau` grid over the running range of the map (rpm, N.m);
    /// NaN where it is not defined.
    pub fn bsfc_grid(&self, n_w: usize, n_tau: usize) -> Grid {
        let ((w0, w1), (t0, t1)) = self.ranges();
        let n_w = n_w.max(2);
        let n_tau = n_tau.max(2);
        let x: Vec<f64> = (0..n_w).map(|i| (w0 + (w1 - w0) * i as f64 / (n_w - 1) as f64) / RAD_S_PER_RPM).collect();
        let y: Vec<f64> = (0..n_tau).map(|j| t0 + (t1 - t0) * j as f64 / (n_tau - 1) as f64).collect();
        let mut z = Vec::with_capacity(n_w * n_tau);
        for &rpm in &x {
            for &tau in &y {
                z.push(self.bsfc(rpm * RAD_S_PER_RPM, tau).unwrap_or(f64::NAN));
            }
        }
        Grid { x, y, z }
    }
}

/// Values `z[i * y.len() + j]` at `(x[i], y[j])`.
#[derive(Clone, Debug)]
pub struct Grid {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
}

/// One contour line of a [`Grid`]: straight segments at `level`.
#[derive(Clone, Debug)]
pub struct Contour {
    pub level: f64,
    pub segments: Vec<[(f64, f64); 2]>,
}

/// Contour lines by marching squares; cells with a corner that is not finite are skipped (so
/// that lines stop at the full-load curve and at zero torque).
pub fn contours(grid: &Grid, levels: &[f64]) -> Vec<Contour> {
    let ny = grid.y.len();
    let at = |i: usize, j: usize| grid.z.get(i * ny + j).copied().unwrap_or(f64::NAN);
    let mut out = Vec::new();
    for &level in levels {
        let mut segments = Vec::new();
        for i in 0..grid.x.len().saturating_sub(1) {
            for j in 0..ny.saturating_sub(1) {
                // Corners counter-clockwise from (i, j).
                let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
                let v = c.map(|(a, b)| at(a, b));
                if v.iter().any(|x| !x.is_finite()) {
                    continue;
                }
                let p = c.map(|(a, b)| (grid.x[a], grid.y[b]));
                // Crossings on the four edges (k, k+1).
                let mut cross = Vec::with_capacity(4);
                for k in 0..4 {
                    let (a, b) = (v[k], v[(k + 1) % 4]);
                    if (a < level) != (b < level) {
                        let s = (level - a) / (b - a);
                        let (pa, pb) = (p[k], p[(k + 1) % 4]);
                        cross.push((pa.0 + s * (pb.0 - pa.0), pa.1 + s * (pb.1 - pa.1)));
                    }
                }
                // Two crossings: one segment; four (a saddle): pair them in order around the
                // cell, which is one of the two consistent choices.
                if cross.len() == 2 {
                    segments.push([cross[0], cross[1]]);
                } else if cross.len() == 4 {
                    segments.push([cross[0], cross[1]]);
                    segments.push([cross[2], cross[3]]);
                }
            }
        }
        if !segments.is_empty() {
            out.push(Contour { level, segments });
        }
    }
    out
}

/// The BSFC levels drawn, g/kWh.
pub const BSFC_LEVELS: [f64; 16] =
    [220.0, 230.0, 240.0, 250.0, 260.0, 270.0, 280.0, 300.0, 325.0, 350.0, 400.0, 450.0, 500.0, 600.0, 800.0, 1000.0];

/// Engine speed (rad/s) and torque (N.m) over time (s) from a run.
#[derive(Clone, Debug, Default)]
pub struct OperatingPoints {
    pub time: Vec<f64>,
    pub w: Vec<f64>,
    pub tau: Vec<f64>,
}

/// A cell of the time distribution: centre speed (rpm), centre torque (N.m), seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub rpm: f64,
    pub tau: f64,
    pub seconds: f64,
}

/// The weight of each sample in seconds: half the intervals to its neighbours (the trapezoidal
/// rule), so that the weights add up to the duration.
pub fn time_weights(time: &[f64]) -> Vec<f64> {
    let n = time.len();
    (0..n)
        .map(|k| {
            let before = if k > 0 { time[k] - time[k - 1] } else { 0.0 };
            let after = if k + 1 < n { time[k + 1] - time[k] } else { 0.0 };
            let w = 0.5 * (before + after);
            if w.is_finite() && w > 0.0 {
                w
            } else {
                0.0
            }
        })
        .collect()
}

/// Minimum engine speed counted as running, rad/s (the engine is off or stalled below).
pub const W_RUNNING: f64 = 1.0;

/// The time the engine spends in each cell of `d_rpm` x `d_tau` while running (w above
/// [`W_RUNNING`]), the distribution of Fig. 2.4.3 ("operating points (sec)"); cells in
/// ascending order of speed, then torque.
pub fn time_distribution(ops: &OperatingPoints, d_rpm: f64, d_tau: f64) -> Vec<Cell> {
    let weights = time_weights(&ops.time);
    let mut cells: std::collections::BTreeMap<(i64, i64), f64> = std::collections::BTreeMap::new();
    for ((&w, &tau), &dt) in ops.w.iter().zip(&ops.tau).zip(&weights) {
        if !(w.is_finite() && tau.is_finite()) || w <= W_RUNNING || dt <= 0.0 {
            continue;
        }
        let key = ((w / RAD_S_PER_RPM / d_rpm).floor() as i64, (tau / d_tau).floor() as i64);
        *cells.entry(key).or_default() += dt;
    }
    cells
        .into_iter()
        .map(|((i, j), s)| Cell { rpm: (i as f64 + 0.5) * d_rpm, tau: (j as f64 + 0.5) * d_tau, seconds: s })
        .collect()
}

struct EngineFigure<'a> {
    map: &'a EngineMap,
    cells: Vec<Cell>,
    title: String,
}

/// Legend labels of [`engine_operating_points`].
pub const LABEL_FULL_LOAD: &str = "full load";
pub const LABEL_OPERATING: &str = "operating points (s)";
pub const LABEL_BSFC: &str = "BSFC [g/kWh]";

/// The engine's time distribution over speed (rpm) and torque (N.m) as circles of area
/// proportional to the seconds spent (cells of 100 rpm x 5 N.m), over the BSFC contours
/// (g/kWh) of the fuel map and the full-load curve (Fig. 2.4.3).
pub fn engine_operating_points(map: &EngineMap, ops: &OperatingPoints, title: &str, path: &Path) -> Result<(), PlotError> {
    let cells = time_distribution(ops, 100.0, 5.0);
    save(&EngineFigure { map, cells, title: title.to_string() }, path)
}

/// Blue (low) to red (high) for t in [0, 1].
fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, s: f64| (a + (b - a) * s).round() as u8;
    if t < 0.5 {
        let s = t / 0.5;
        RGBColor(lerp(30.0, 20.0, s), lerp(80.0, 150.0, s), lerp(200.0, 60.0, s))
    } else {
        let s = (t - 0.5) / 0.5;
        RGBColor(lerp(20.0, 200.0, s), lerp(150.0, 40.0, s), lerp(60.0, 30.0, s))
    }
}

impl Figure for EngineFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 680)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let ((w0, w1), (_, t1)) = self.map.ranges();
        let (r0, r1) = (w0 / RAD_S_PER_RPM, w1 / RAD_S_PER_RPM);
        // Operating points outside the map (e.g. motored, negative torque) widen the axes.
        let t_lo = self.cells.iter().map(|c| c.tau - 2.5).fold(0.0, f64::min);
        let t_hi = self.cells.iter().map(|c| c.tau + 2.5).fold(t1 * 1.08, f64::max);
        let r_hi = self.cells.iter().map(|c| c.rpm + 50.0).fold(r1, f64::max);
        let r_lo = self.cells.iter().map(|c| c.rpm - 50.0).fold(r0.min(r1), f64::min).max(0.0);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT_FAMILY, 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(r_lo..r_hi, t_lo..t_hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("engine speed [rpm]")
            .x_label_formatter(&int_label)
            .y_label_formatter(&int_label)
            .y_desc("engine torque [N.m]")
            .label_style((FONT_FAMILY, 14))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(err)?;

        let grid = self.map.bsfc_grid(140, 110);
        let lines = contours(&grid, &BSFC_LEVELS);
        let n = lines.len().max(2) - 1;
        for (k, c) in lines.iter().enumerate() {
            let color = ramp(k as f64 / n as f64);
            let style = ShapeStyle::from(color).stroke_width(1);
            let series = chart
                .draw_series(c.segments.iter().map(|s| PathElement::new(vec![s[0], s[1]], style)))
                .map_err(err)?;
            if k == 0 {
                series.label(LABEL_BSFC).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            // The level's value at the segment that reaches furthest right (lines end at the
            // right border or at the full-load curve, where there is room for a number).
            if let Some(s) = c.segments.iter().max_by(|a, b| (a[0].0 + a[1].0).total_cmp(&(b[0].0 + b[1].0))) {
                // Right-aligned at the segment, so that a label at the right border stays inside.
                let font = (FONT_FAMILY, 12).into_font().color(&color).pos(Pos::new(HPos::Right, VPos::Bottom));
                let at = ((s[0].0 + s[1].0) / 2.0, (s[0].1 + s[1].1) / 2.0);
                chart.draw_series(std::iter::once(Text::new(format!("{}", c.level), at, font))).map_err(err)?;
            }
        }
        if let Some(fl) = &self.map.full_load {
            let pts: Vec<(f64, f64)> = fl.x.iter().zip(&fl.y).map(|(&w, &t)| (w / RAD_S_PER_RPM, t)).collect();
            chart
                .draw_series(LineSeries::new(pts, BLACK.stroke_width(3)))
                .map_err(err)?
                .label(LABEL_FULL_LOAD)
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
        }
        let s_max = self.cells.iter().map(|c| c.seconds).fold(0.0, f64::max);
        if s_max > 0.0 {
            let fill = RGBAColor(0, 0, 0, 0.35);
            let r_max = 16.0;
            let radius = move |s: f64| ((s / s_max).sqrt() * r_max).max(1.5) as i32;
            chart
                .draw_series(self.cells.iter().map(|c| Circle::new((c.rpm, c.tau), radius(c.seconds), fill.filled())))
                .map_err(err)?
                .label(format!("{LABEL_OPERATING}, largest {s_max:.0} s"))
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, fill.filled()));
        }
        draw_legend(&mut chart)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Energy flows (Fig. 2.4.4)

/// One bar of [`energy_bars`]: a label and an energy in J (drawn in kJ).
#[derive(Clone, Debug, PartialEq)]
pub struct EnergyBar {
    pub label: String,
    pub joules: f64,
}

struct EnergyFigure<'a> {
    bars: &'a [EnergyBar],
    title: &'a str,
}

/// Horizontal bars of energy flows in kJ with their values, top to bottom in the given order
/// (Fig. 2.4.4: fuel energy, engine braking, traction, mechanical braking, aerodynamic and
/// rolling losses, all referred to the primary AMT shaft).
pub fn energy_bars(bars: &[EnergyBar], title: &str, path: &Path) -> Result<(), PlotError> {
    if !bars.iter().any(|b| b.joules.is_finite()) {
        return Err(PlotError::NoData { path: path.to_path_buf(), reason: "no finite energy".into() });
    }
    save(&EnergyFigure { bars, title }, path)
}

impl Figure for EnergyFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, (140 + 42 * self.bars.len() as u32).max(300))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let n = self.bars.len();
        let kj: Vec<f64> = self.bars.iter().map(|b| if b.joules.is_finite() { b.joules / 1e3 } else { 0.0 }).collect();
        let lo = kj.iter().copied().fold(0.0, f64::min);
        let hi = kj.iter().copied().fold(0.0, f64::max);
        let span = (hi - lo).max(1e-9);
        let (lo, hi) = (if lo < 0.0 { lo - 0.15 * span } else { 0.0 }, hi + 0.18 * span);
        let labels: Vec<String> = self.bars.iter().map(|b| b.label.clone()).collect();
        let label_width = labels.iter().map(|l| l.chars().count()).max().unwrap_or(4) as u32 * 8 + 20;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT_FAMILY, 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(label_width.min(420))
            .build_cartesian_2d(lo..hi, 0.0..n as f64)
            .map_err(err)?;
        // The names are drawn beside the bars (below), not as tick labels.
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .y_label_formatter(&|_| String::new())
            .x_desc("energy [kJ]")
            .x_label_formatter(&int_label)
            .label_style((FONT_FAMILY, 14))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(err)?;
        for (i, &e) in kj.iter().enumerate() {
            let y = (n - i - 1) as f64;
            let color = series_color(i);
            chart.draw_series(std::iter::once(Rectangle::new([(0.0, y + 0.18), (e, y + 0.82)], color.filled()))).map_err(err)?;
            let font = (FONT_FAMILY, 14).into_font();
            let x = if e >= 0.0 { e + 0.01 * span } else { 0.01 * span };
            let text = if self.bars[i].joules.is_finite() { format!("{e:.1} kJ") } else { "n/a".into() };
            chart.draw_series(std::iter::once(Text::new(text, (x, y + 0.62), font))).map_err(err)?;
            // Bar i is drawn from the top (y = n - i - 1 .. n - i); its name to the left of the
            // axis, right-aligned, in the label area.
            let (px, py) = chart.backend_coord(&(lo, y + 0.5));
            let style = (FONT_FAMILY, 14).into_font().into_text_style(root).pos(Pos::new(HPos::Right, VPos::Center));
            root.draw(&Text::new(labels[i].clone(), (px - 8, py), style)).map_err(err)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Comparison (Fig. 8.3)

/// One value of [`comparison_bars`]: a model, a phase and the value (e.g. fuel-economy change
/// against the base vehicle, %).
#[derive(Clone, Debug, PartialEq)]
pub struct CompareRow {
    pub model: String,
    pub phase: String,
    pub value: f64,
}

struct CompareFigure<'a> {
    rows: &'a [CompareRow],
    title: &'a str,
    y_desc: &'a str,
}

/// Grouped bars: one group per model (in order of first appearance), one bar per phase (colour,
/// legend) inside it, values labelled (Fig. 8.3, fuel-economy improvement per configuration for
/// ECE, EUDC and NEDC). Rows whose value is not finite leave a gap.
pub fn comparison_bars(rows: &[CompareRow], title: &str, y_desc: &str, path: &Path) -> Result<(), PlotError> {
    if !rows.iter().any(|r| r.value.is_finite()) {
        return Err(PlotError::NoData { path: path.to_path_buf(), reason: "no finite value".into() });
    }
    save(&CompareFigure { rows, title, y_desc }, path)
}

fn first_appearance<'a>(items: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for s in items {
        if !out.iter().any(|o| o == s) {
            out.push(s.to_string());
        }
    }
    out
}

impl Figure for CompareFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let models = first_appearance(self.rows.iter().map(|r| r.model.as_str())).len() as u32;
        ((200 + 130 * models).clamp(700, 1800), 600)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let models = first_appearance(self.rows.iter().map(|r| r.model.as_str()));
        let phases = first_appearance(self.rows.iter().map(|r| r.phase.as_str()));
        let (lo, hi) = finite_range(self.rows.iter().map(|r| &r.value)).unwrap_or((0.0, 1.0));
        let (lo, hi) = (lo.min(0.0), hi.max(0.0));
        let span = (hi - lo).max(1e-9);
        let (lo, hi) = (if lo < 0.0 { lo - 0.12 * span } else { 0.0 }, if hi > 0.0 { hi + 0.12 * span } else { 0.12 * span });
        let m = models.len();
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT_FAMILY, 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..m as f64, lo..hi)
            .map_err(err)?;
        // The model names are drawn under their groups (below), not as tick labels.
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .x_label_formatter(&|_| String::new())
            .y_desc(self.y_desc)
            .label_style((FONT_FAMILY, 14))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(err)?;
        chart.draw_series(LineSeries::new(vec![(0.0, 0.0), (m as f64, 0.0)], BLACK.stroke_width(1))).map_err(err)?;
        for (i, name) in models.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64 + 0.5, lo));
            let style = (FONT_FAMILY, 14).into_font().into_text_style(root).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw(&Text::new(name.clone(), (px, py + 8), style)).map_err(err)?;
        }
        let p = phases.len().max(1) as f64;
        let width = 0.8 / p;
        // Values to 0.1 on a wide axis (a change in %), to 0.01 on a narrow one (l/100 km).
        let decimals = if span < 20.0 { 2 } else { 1 };
        for (k, phase) in phases.iter().enumerate() {
            let color = series_color(k);
            let mut bars = Vec::new();
            let mut texts = Vec::new();
            for row in self.rows.iter().filter(|r| &r.phase == phase && r.value.is_finite()) {
                let Some(i) = models.iter().position(|mm| mm == &row.model) else { continue };
                let x0 = i as f64 + 0.1 + k as f64 * width;
                bars.push(Rectangle::new([(x0, 0.0), (x0 + width * 0.92, row.value)], color.filled()));
                let y = if row.value >= 0.0 { row.value + 0.035 * span } else { row.value - 0.01 * span };
                texts.push(Text::new(format!("{:.*}", decimals, row.value), (x0, y), (FONT_FAMILY, 12).into_font()));
            }
            chart
                .draw_series(bars)
                .map_err(err)?
                .label(phase.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], color.filled()));
            chart.draw_series(texts).map_err(err)?;
        }
        draw_legend(&mut chart)?;
        Ok(())
    }
}
