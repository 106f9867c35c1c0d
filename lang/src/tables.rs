//! Interpolation tables: 1-D and 2-D data read from CSV, evaluated with clamped extrapolation,
//! with derivatives for index reduction and Jacobians.
//!
//! # CSV layout
//! Cells are separated by commas and trimmed of whitespace; blank lines and lines starting with
//! `#` are skipped (they still count for line numbers in messages).
//! - 1-D ([`read_1d`]): column 1 holds the breakpoints, another column the values. The first row
//!   is a header when its first cell is not a number (a typo further right in the first data row
//!   is then still reported as an error rather than silently taken for a header).
//! - 2-D ([`read_2d`]): the first row holds a corner cell (any text, ignored) then the `u2`
//!   breakpoints; each further row holds a `u1` breakpoint then one value per `u2` breakpoint.
//!
//! # Evaluation
//! Piecewise-linear (bilinear in 2-D) between breakpoints; outside the breakpoints the value of
//! the nearest end (clamping), where the derivative is 0. At a breakpoint the derivative is the
//! slope of the segment to its right, so at the last breakpoint it is 0 (the clamped region is to
//! its right). 1-D tables also offer a smooth monotone cubic ([`Interpolation::MonotoneCubic`],
//! through [`Table1D::eval_with`] and [`Table1D::derivative_with`]; [`TableData`] is always linear,
//! so that the table data stays the plain breakpoints and values).
//! Evaluation allocates nothing; the interval is found by binary search.
//!
//! The fields are public so that tables are plain data; a table built without [`Table1D::new`] /
//! [`Table2D::new`] that breaks their invariants evaluates to NaN instead of panicking.

use serde::Serialize;
use std::path::{Path, PathBuf};

/// y(x) at sorted breakpoints `x` (strictly increasing).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Table1D {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// y(u1, u2) on a grid: `y[i * u2.len() + j]` is the value at `(u1[i], u2[j])`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Table2D {
    pub u1: Vec<f64>,
    pub u2: Vec<f64>,
    pub y: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum TableData {
    OneD(Table1D),
    TwoD(Table2D),
    /// A partial derivative of a 1-D or 2-D table (index reduction differentiates table calls):
    /// `d^n base / d arg[wrt[0]] ... d arg[wrt[n-1]]`, argument positions 0-based and sorted.
    /// Built by [`TableData::partial`], which never nests it.
    Partial { base: Box<TableData>, wrt: Vec<usize> },
}

/// How a 1-D table interpolates between breakpoints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub enum Interpolation {
    /// Straight lines between breakpoints: exact at breakpoints, derivative jumps there.
    #[default]
    Linear,
    /// Piecewise cubic Hermite with monotonicity-preserving slopes (Fritsch-Carlson family, the
    /// "PCHIP" tangents of Fritsch-Butland: weighted harmonic mean of the adjacent secants, zero at
    /// a local extremum; one-sided secant at the ends). Continuously differentiable, never
    /// overshoots the data, and each tangent depends only on its neighbours, so evaluation needs
    /// no precomputed slopes.
    MonotoneCubic,
}

/// Why a table could not be read. The flattener turns it into a diagnostic at the `file = ...`
/// modifier (`E0401` for [`TableError::Io`], `E0402` for [`TableError::Format`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
    #[error("cannot read table file `{path}`: {reason}")]
    Io { path: std::path::PathBuf, reason: String },
    /// `line` is 1-based (0 when the problem is not on one line, e.g. too few rows).
    #[error("malformed table file `{path}` at line {line}: {reason}")]
    Format { path: std::path::PathBuf, line: usize, reason: String },
}

/// A violated table invariant: `index` is the position of the offending breakpoint or value
/// (`None` when the problem is the whole vector, e.g. too short), so that the CSV reader can name
/// the line and [`Table1D::new`] can name the element.
struct Invalid {
    index: Option<usize>,
    reason: String,
}

/// Breakpoints must be finite, at least two, and strictly increasing.
fn check_breakpoints(name: &str, bp: &[f64]) -> Result<(), Invalid> {
    if bp.len() < 2 {
        return Err(Invalid { index: None, reason: format!("{name} needs at least 2 breakpoints, found {}", bp.len()) });
    }
    check_finite(name, bp)?;
    match bp.windows(2).position(|w| w[1] <= w[0]) {
        Some(i) => Err(Invalid {
            index: Some(i + 1),
            reason: format!("{name} breakpoints must be strictly increasing, but {} follows {}", bp[i + 1], bp[i]),
        }),
        None => Ok(()),
    }
}

fn check_finite(name: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Invalid { index: Some(i), reason: format!("{name} value {} is not a finite number", values[i]) }),
        None => Ok(()),
    }
}

/// For inline data: the element index is part of the message.
fn describe(invalid: Invalid) -> String {
    match invalid.index {
        Some(i) => format!("{} (element {})", invalid.reason, i + 1),
        None => invalid.reason,
    }
}

impl Table1D {
    /// A table from breakpoints `x` (at least 2, finite, strictly increasing) and as many finite
    /// values `y`.
    pub fn new(x: Vec<f64>, y: Vec<f64>) -> Result<Table1D, String> {
        check_breakpoints("x", &x).map_err(describe)?;
        if y.len() != x.len() {
            return Err(format!("{} breakpoints but {} values", x.len(), y.len()));
        }
        check_finite("y", &y).map_err(describe)?;
        Ok(Table1D { x, y })
    }

    /// Piecewise-linear value, clamped outside the breakpoints.
    pub fn eval(&self, x: f64) -> f64 {
        self.eval_with(x, Interpolation::Linear)
    }

    /// Slope of the segment containing `x` (the segment to the right at a breakpoint); 0 outside
    /// the breakpoints and at the last one.
    pub fn derivative(&self, x: f64) -> f64 {
        self.derivative_with(x, Interpolation::Linear)
    }

    pub fn eval_with(&self, x: f64, interpolation: Interpolation) -> f64 {
        let Some(seg) = self.segment(x) else { return f64::NAN };
        let (y0, y1) = (self.y[seg.i], self.y[seg.i + 1]);
        match interpolation {
            Interpolation::Linear => y0 + seg.t * (y1 - y0),
            Interpolation::MonotoneCubic => {
                let (m0, m1) = (self.tangent(seg.i), self.tangent(seg.i + 1));
                let h = seg.width;
                let t = seg.t;
                let (t2, t3) = (t * t, t * t * t);
                (2.0 * t3 - 3.0 * t2 + 1.0) * y0
                    + (t3 - 2.0 * t2 + t) * h * m0
                    + (-2.0 * t3 + 3.0 * t2) * y1
                    + (t3 - t2) * h * m1
            }
        }
    }

    pub fn derivative_with(&self, x: f64, interpolation: Interpolation) -> f64 {
        let Some(seg) = self.segment(x) else { return f64::NAN };
        if !seg.inside {
            return 0.0;
        }
        let (y0, y1) = (self.y[seg.i], self.y[seg.i + 1]);
        match interpolation {
            Interpolation::Linear => (y1 - y0) / seg.width,
            Interpolation::MonotoneCubic => {
                let (m0, m1) = (self.tangent(seg.i), self.tangent(seg.i + 1));
                let h = seg.width;
                let t = seg.t;
                let t2 = t * t;
                ((6.0 * t2 - 6.0 * t) * y0 + (6.0 * t - 6.0 * t2) * y1) / h
                    + (3.0 * t2 - 4.0 * t + 1.0) * m0
                    + (3.0 * t2 - 2.0 * t) * m1
            }
        }
    }

    /// The segment for `x`, or `None` for NaN or a table breaking the invariants.
    /// The slope of the linear interpolation, with interior breakpoints on `side`.
    fn slope_on(&self, x: f64, side: Side) -> f64 {
        if self.y.len() != self.x.len() {
            return f64::NAN;
        }
        match Segment::locate_on(&self.x, x, side) {
            Some(seg) if seg.inside => (self.y[seg.i + 1] - self.y[seg.i]) / seg.width,
            Some(_) => 0.0,
            None => f64::NAN,
        }
    }

    fn segment(&self, x: f64) -> Option<Segment> {
        if self.y.len() != self.x.len() {
            return None;
        }
        Segment::locate(&self.x, x)
    }

    fn secant(&self, i: usize) -> f64 {
        (self.y[i + 1] - self.y[i]) / (self.x[i + 1] - self.x[i])
    }

    /// Monotone cubic tangent at breakpoint `k` (see [`Interpolation::MonotoneCubic`]).
    fn tangent(&self, k: usize) -> f64 {
        let n = self.x.len();
        if k == 0 {
            return self.secant(0);
        }
        if k == n - 1 {
            return self.secant(n - 2);
        }
        let (d0, d1) = (self.secant(k - 1), self.secant(k));
        if d0 * d1 <= 0.0 {
            return 0.0;
        }
        let (h0, h1) = (self.x[k] - self.x[k - 1], self.x[k + 1] - self.x[k]);
        let (w0, w1) = (2.0 * h1 + h0, h1 + 2.0 * h0);
        (w0 + w1) / (w0 / d0 + w1 / d1)
    }
}

impl Table2D {
    /// A table from breakpoints `u1`, `u2` (each at least 2, finite, strictly increasing) and
    /// `u1.len() * u2.len()` finite values, row-major (`y[i * u2.len() + j]` at `(u1[i], u2[j])`).
    pub fn new(u1: Vec<f64>, u2: Vec<f64>, y: Vec<f64>) -> Result<Table2D, String> {
        check_breakpoints("u1", &u1).map_err(describe)?;
        check_breakpoints("u2", &u2).map_err(describe)?;
        if y.len() != u1.len() * u2.len() {
            return Err(format!("{} x {} breakpoints need {} values, found {}", u1.len(), u2.len(), u1.len() * u2.len(), y.len()));
        }
        check_finite("y", &y).map_err(describe)?;
        Ok(Table2D { u1, u2, y })
    }

    /// Bilinear value, each input clamped to its breakpoints.
    pub fn eval(&self, u1: f64, u2: f64) -> f64 {
        match self.cell(u1, u2) {
            Some((s1, s2, c)) => {
                let lo = c.y00 + s2.t * (c.y01 - c.y00);
                let hi = c.y10 + s2.t * (c.y11 - c.y10);
                lo + s1.t * (hi - lo)
            }
            None => f64::NAN,
        }
    }

    /// `(dy/du1, dy/du2)`, with the same conventions as [`Table1D::derivative`] in each input.
    pub fn gradient(&self, u1: f64, u2: f64) -> (f64, f64) {
        self.gradient_on(u1, u2, Side::Right)
    }

    fn gradient_on(&self, u1: f64, u2: f64, side: Side) -> (f64, f64) {
        let Some((s1, s2, c)) = self.cell_on(u1, u2, side) else { return (f64::NAN, f64::NAN) };
        let d1 = if s1.inside {
            ((1.0 - s2.t) * (c.y10 - c.y00) + s2.t * (c.y11 - c.y01)) / s1.width
        } else {
            0.0
        };
        let d2 = if s2.inside {
            ((1.0 - s1.t) * (c.y01 - c.y00) + s1.t * (c.y11 - c.y10)) / s2.width
        } else {
            0.0
        };
        (d1, d2)
    }

    /// `d^2 y / du1 du2`: constant in each cell of the bilinear interpolation, 0 where either
    /// argument is clamped (cells taken as by [`Table2D::gradient`]).
    pub fn mixed_partial(&self, u1: f64, u2: f64) -> f64 {
        self.mixed_partial_on(u1, u2, Side::Right)
    }

    fn mixed_partial_on(&self, u1: f64, u2: f64, side: Side) -> f64 {
        let Some((s1, s2, c)) = self.cell_on(u1, u2, side) else { return f64::NAN };
        if s1.inside && s2.inside {
            (c.y11 - c.y10 - c.y01 + c.y00) / (s1.width * s2.width)
        } else {
            0.0
        }
    }

    fn cell(&self, u1: f64, u2: f64) -> Option<(Segment, Segment, Corners)> {
        self.cell_on(u1, u2, Side::Right)
    }

    fn cell_on(&self, u1: f64, u2: f64, side: Side) -> Option<(Segment, Segment, Corners)> {
        let n2 = self.u2.len();
        if self.y.len() != self.u1.len() * n2 {
            return None;
        }
        let s1 = Segment::locate_on(&self.u1, u1, side)?;
        let s2 = Segment::locate_on(&self.u2, u2, side)?;
        let at = |i: usize, j: usize| self.y[i * n2 + j];
        let corners = Corners {
            y00: at(s1.i, s2.i),
            y01: at(s1.i, s2.i + 1),
            y10: at(s1.i + 1, s2.i),
            y11: at(s1.i + 1, s2.i + 1),
        };
        Some((s1, s2, corners))
    }
}

/// Values at the corners of one grid cell: `y01` is at `(u1[i], u2[j + 1])`.
struct Corners {
    y00: f64,
    y01: f64,
    y10: f64,
    y11: f64,
}

/// Where an input lies: in segment `i` (between breakpoints `i` and `i + 1`, of length `width`)
/// at the fraction `t`; clamped inputs sit at an end with `t` 0 or 1 and `inside == false`.
struct Segment {
    i: usize,
    t: f64,
    width: f64,
    inside: bool,
}

/// Which segment an interior breakpoint belongs to, for derivatives (values are continuous).
#[derive(Clone, Copy, PartialEq)]
enum Side {
    /// The segment to its right: `[x_i, x_{i+1})`, so the last breakpoint is clamped (slope 0).
    Right,
    /// The segment to its left: `(x_i, x_{i+1}]`, and the first segment also holds `x_0`.
    Left,
}

impl Segment {
    /// `None` for NaN input or fewer than 2 breakpoints.
    fn locate(bp: &[f64], x: f64) -> Option<Segment> {
        Segment::locate_on(bp, x, Side::Right)
    }

    fn locate_on(bp: &[f64], x: f64, side: Side) -> Option<Segment> {
        let n = bp.len();
        if n < 2 || x.is_nan() {
            return None;
        }
        if side == Side::Left && x > bp[0] && x <= bp[n - 1] {
            // Number of breakpoints < x: 1..n-1 here.
            let i = count_below(bp, x, true) - 1;
            return Some(Segment { i, t: (x - bp[i]) / (bp[i + 1] - bp[i]), width: bp[i + 1] - bp[i], inside: true });
        }
        // Number of breakpoints <= x: 0 below the table, n at or beyond the last breakpoint.
        let k = count_below(bp, x, false);
        let (i, t, inside) = if k == 0 {
            (0, 0.0, false)
        } else if k == n {
            (n - 2, 1.0, false)
        } else {
            let i = k - 1;
            (i, (x - bp[i]) / (bp[i + 1] - bp[i]), true)
        };
        Some(Segment { i, t, width: bp[i + 1] - bp[i], inside })
    }
}

/// The number of breakpoints `b <= x` (`strict`: `b < x`) of the sorted `bp`, what
/// `partition_point` gives, found first at the place `x` has on an evenly spaced grid and checked
/// against its neighbours (a drive cycle, 1000+ breakpoints a second apart, is looked up several
/// times per residual; the binary search was 7 % of a run). The check makes it exact for any
/// grid; an uneven one falls back to the binary search.
fn count_below(bp: &[f64], x: f64, strict: bool) -> usize {
    let below = |b: f64| if strict { b < x } else { b <= x };
    let n = bp.len();
    let (Some(&first), Some(&last)) = (bp.first(), bp.last()) else { return 0 };
    if n >= 2 && x > first && x < last {
        let guess = (((x - first) / (last - first) * (n - 1) as f64) as usize).min(n - 2);
        for k in [guess + 1, guess, guess + 2] {
            if (1..n).contains(&k) && below(bp[k - 1]) && !below(bp[k]) {
                return k;
            }
        }
    }
    bp.partition_point(|&b| below(b))
}

impl TableData {
    /// Number of inputs: 1 or 2.
    pub fn arity(&self) -> usize {
        match self {
            TableData::OneD(_) => 1,
            TableData::TwoD(_) => 2,
            TableData::Partial { base, .. } => base.arity(),
        }
    }

    /// The partial derivative of this table along argument `arg` (0-based), as a table: the
    /// base data is shared and the differentiation order recorded, so a derivative of a
    /// derivative is again one `Partial` over the base.
    pub fn partial(&self, arg: usize) -> TableData {
        let (base, mut wrt) = match self {
            TableData::Partial { base, wrt } => ((**base).clone(), wrt.clone()),
            other => (other.clone(), Vec::new()),
        };
        wrt.push(arg);
        wrt.sort_unstable();
        TableData::Partial { base: Box::new(base), wrt }
    }

    /// The value at `args` (linear / bilinear, or the partial derivative for `Partial`); NaN
    /// when `args` has the wrong length.
    pub fn eval(&self, args: &[f64]) -> f64 {
        match self {
            TableData::Partial { base, wrt } => base.partial_value(args, wrt, Side::Left),
            plain => plain.partial_value(args, &[], Side::Right),
        }
    }

    /// Writes the partial derivative for each input into `out` (as many as fit; NaN when `args`
    /// has the wrong length). For a plain table an interior breakpoint takes the slope to its
    /// right, for a `Partial` the one to its left (see [`TableData::eval_partial`]).
    pub fn gradient(&self, args: &[f64], out: &mut [f64]) {
        let (base, wrt, side): (&TableData, &[usize], Side) = match self {
            TableData::Partial { base, wrt } => (base, wrt, Side::Left),
            plain => (plain, &[], Side::Right),
        };
        let mut by = Vec::new();
        for (k, o) in out.iter_mut().enumerate().take(self.arity()) {
            if wrt.is_empty() {
                // The common case (Jacobians of plain tables) allocates nothing.
                *o = base.partial_value(args, &[k], side);
                continue;
            }
            by.clear();
            by.extend_from_slice(wrt);
            by.push(k);
            by.sort_unstable();
            *o = base.partial_value(args, &by, side);
        }
    }

    /// `d^n self / d arg[wrt[0]] ...` at `args` (`wrt`: argument positions, any order), as the
    /// simulator evaluates a [`TableData::Partial`]. The interpolation is linear in each
    /// argument, so a second derivative along the same argument is 0, and outside the
    /// breakpoints (clamped) every derivative along that argument is 0. At an interior breakpoint
    /// a derivative is the slope of the segment to its *left* (the first breakpoint belongs to
    /// the first segment): for a table of time, whose breakpoints are time events, the solver's
    /// step that ends on the breakpoint then sees the slope of the segment it integrated over,
    /// and the steps after the event see the next one.
    pub fn eval_partial(&self, args: &[f64], wrt: &[usize]) -> f64 {
        let (base, mut by) = match self {
            TableData::Partial { base, wrt: own } => (&**base, own.clone()),
            plain => (plain, Vec::new()),
        };
        by.extend_from_slice(wrt);
        by.sort_unstable();
        base.partial_value(args, &by, Side::Left)
    }

    /// [`TableData::eval_partial`] of a 1-D or 2-D table (`wrt` sorted), interior breakpoints
    /// on `side`.
    fn partial_value(&self, args: &[f64], wrt: &[usize], side: Side) -> f64 {
        let count = |k: usize| wrt.iter().filter(|w| **w == k).count();
        match (self, args) {
            (TableData::OneD(t), [x]) => match count(0) {
                0 => t.eval(*x),
                1 => t.slope_on(*x, side),
                _ if x.is_nan() => f64::NAN,
                _ => 0.0,
            },
            (TableData::TwoD(t), [u1, u2]) => match (count(0), count(1)) {
                (0, 0) => t.eval(*u1, *u2),
                (1, 0) => t.gradient_on(*u1, *u2, side).0,
                (0, 1) => t.gradient_on(*u1, *u2, side).1,
                (1, 1) => t.mixed_partial_on(*u1, *u2, side),
                _ if u1.is_nan() || u2.is_nan() => f64::NAN,
                _ => 0.0,
            },
            _ => f64::NAN,
        }
    }
}

/// One data row of a CSV file with the 1-based line it came from.
struct Row {
    line: usize,
    cells: Vec<String>,
}

/// All non-comment, non-blank rows of a CSV file.
fn read_rows(path: &Path) -> Result<Vec<Row>, TableError> {
    let io = |reason: String| TableError::Io { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| io(e.to_string()))?;
    // Comment lines are blanked rather than left to the csv crate's `comment` option; lines are
    // numbered from byte offsets because the crate's own line count skips blank lines.
    let text: String = String::from_utf8_lossy(&bytes)
        .lines()
        .map(|l| if l.trim_start().starts_with('#') { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let newlines: Vec<usize> = text.match_indices('\n').map(|(i, _)| i).collect();
    // A record's position is where the reader resumed, before any blank lines it skipped: the
    // record itself starts at the next non-whitespace byte.
    let line_of = |byte: usize| {
        let start = text.as_bytes().get(byte..).and_then(|rest| rest.iter().position(|b| !b.is_ascii_whitespace()));
        1 + newlines.partition_point(|&nl| nl < byte + start.unwrap_or(0))
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| line_of(p.byte() as usize));
            match e.kind() {
                csv::ErrorKind::Io(err) => io(err.to_string()),
                _ => TableError::Format { path: path.to_path_buf(), line, reason: e.to_string() },
            }
        })?;
        let line = record.position().map_or(0, |p| line_of(p.byte() as usize));
        // A line holding only whitespace trims to one empty cell: treat it as blank.
        if record.len() == 1 && record[0].is_empty() {
            continue;
        }
        rows.push(Row { line, cells: record.iter().map(str::to_owned).collect() });
    }
    Ok(rows)
}

fn format_error(path: &Path, line: usize, reason: impl Into<String>) -> TableError {
    TableError::Format { path: path.to_path_buf(), line, reason: reason.into() }
}

/// The number in cell `column` (1-based) of `row`; NaN and infinities are rejected too.
fn number(path: &Path, row: &Row, column: usize) -> Result<f64, TableError> {
    let cell = row.cells.get(column - 1).map_or("", String::as_str);
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format_error(path, row.line, format!("column {column}: `{cell}` is not a finite number"))),
        Err(_) if cell.is_empty() => Err(format_error(path, row.line, format!("column {column} is empty"))),
        Err(_) => Err(format_error(path, row.line, format!("column {column}: `{cell}` is not a number"))),
    }
}

/// Every row must have as many cells as the first one.
fn check_rectangular(path: &Path, rows: &[Row]) -> Result<(), TableError> {
    let Some(first) = rows.first() else { return Ok(()) };
    match rows.iter().find(|r| r.cells.len() != first.cells.len()) {
        Some(r) => Err(format_error(
            path,
            r.line,
            format!("row has {} columns but line {} has {}", r.cells.len(), first.line, first.cells.len()),
        )),
        None => Ok(()),
    }
}

/// Turns an invariant violation into a format error at the line of the offending row (`lines`
/// maps element index to line).
fn breakpoints_error(path: &Path, lines: &[usize], invalid: Invalid) -> TableError {
    let line = invalid.index.and_then(|i| lines.get(i).copied()).unwrap_or(0);
    format_error(path, line, invalid.reason)
}

/// Reads a 1-D table: column 1 holds the breakpoints, column `column` (1-based, >= 2) the values.
/// A first row that is not numeric is a header.
pub fn read_1d(path: &std::path::Path, column: usize) -> Result<Table1D, TableError> {
    if column < 2 {
        return Err(format_error(path, 0, format!("value column must be 2 or more (column 1 holds the breakpoints), got {column}")));
    }
    let mut rows = read_rows(path)?;
    check_rectangular(path, &rows)?;
    let has_header = rows.first().is_some_and(|r| r.cells.first().is_some_and(|c| c.parse::<f64>().is_err()));
    if let Some(first) = rows.first() {
        if first.cells.len() < column {
            return Err(format_error(path, first.line, format!("value column {column} requested but rows have {} columns", first.cells.len())));
        }
    }
    if has_header {
        rows.remove(0);
    }
    let mut x = Vec::with_capacity(rows.len());
    let mut y = Vec::with_capacity(rows.len());
    for row in &rows {
        x.push(number(path, row, 1)?);
        y.push(number(path, row, column)?);
    }
    let lines: Vec<usize> = rows.iter().map(|r| r.line).collect();
    check_breakpoints("x", &x).map_err(|e| breakpoints_error(path, &lines, e))?;
    Ok(Table1D { x, y })
}

/// Reads a 2-D table: the first row holds a corner cell (ignored) then the `u2` breakpoints; each
/// further row holds a `u1` breakpoint then the values.
pub fn read_2d(path: &std::path::Path) -> Result<Table2D, TableError> {
    let rows = read_rows(path)?;
    check_rectangular(path, &rows)?;
    let Some((head, body)) = rows.split_first() else {
        return Err(format_error(path, 0, "the file holds no rows"));
    };
    let u2 = (2..=head.cells.len()).map(|c| number(path, head, c)).collect::<Result<Vec<f64>, _>>()?;
    // All u2 breakpoints are on the first row.
    check_breakpoints("u2", &u2).map_err(|e| format_error(path, head.line, e.reason))?;
    let mut u1 = Vec::with_capacity(body.len());
    let mut y = Vec::with_capacity(body.len() * u2.len());
    for row in body {
        u1.push(number(path, row, 1)?);
        for c in 2..=row.cells.len() {
            y.push(number(path, row, c)?);
        }
    }
    let lines: Vec<usize> = body.iter().map(|r| r.line).collect();
    check_breakpoints("u1", &u1).map_err(|e| breakpoints_error(path, &lines, e))?;
    Ok(Table2D { u1, u2, y })
}

impl TableError {
    /// The file the error is about.
    pub fn path(&self) -> &PathBuf {
        match self {
            TableError::Io { path, .. } | TableError::Format { path, .. } => path,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::count_below;

    /// The guess on an even grid and the fallback on an uneven one give `partition_point`'s
    /// count exactly, at breakpoints, between them, outside the table and for NaN.
    #[test]
    fn count_below_is_the_partition_point() {
        let even: Vec<f64> = (0..=1180).map(f64::from).collect();
        let tenths: Vec<f64> = (0..=50).map(|i| i as f64 * 0.1).collect();
        let uneven: Vec<f64> = (0..40).map(|i| (i as f64).powi(3) * 1e-3 - 2.0).collect();
        let repeated = vec![0.0, 1.0, 1.0, 2.0, 3.0];
        for bp in [&even, &tenths, &uneven, &repeated, &vec![5.0], &vec![]] {
            let mut xs: Vec<f64> = bp.clone();
            xs.extend(bp.windows(2).map(|w| 0.5 * (w[0] + w[1])));
            xs.extend(bp.iter().map(|b| b + 1e-12));
            xs.extend([f64::NEG_INFINITY, -1e9, 1e9, f64::INFINITY, f64::NAN, 0.30000000000000004, 1179.9999999999998]);
            for x in xs {
                for strict in [false, true] {
                    let want = bp.partition_point(|&b| if strict { b < x } else { b <= x });
                    assert_eq!(count_below(bp, x, strict), want, "x = {x}, strict {strict}, {} breakpoints", bp.len());
                }
            }
        }
    }
}
