//! The result table of a run: time and the chosen output variables, at every solver point or
//! on a time grid, written as CSV (always) and as Parquet (`--parquet`, for pandas and polars).
//!
//! Both files get the same rows from [`for_each_row`]. The Parquet file has one required
//! `DOUBLE` column per CSV column, in the same order and with the same names (`time` first),
//! in row groups of [`ROW_GROUP_ROWS`] rows, so that a run at every solver point (10^5 rows of
//! 10^3 columns) is never held in memory at once.

use hyb_lang::problem::CompiledProblem;
use hyb_solver::Solution;
use parquet::basic::{Repetition, Type as PhysicalType};
use parquet::data_type::DoubleType;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use std::io::{self, Write};
use std::sync::Arc;

/// Rows per Parquet row group.
pub const ROW_GROUP_ROWS: usize = 16_384;

/// Calls `row(t, values)` for each row of the table: the outputs `columns` (indices into the
/// problem's output names) at every solver point, or with `interval` on the grid `k dt` up to
/// the last solver point and at that point itself, with `z` interpolated linearly between the
/// solver points around each and the discrete state as it is after the events at that time.
pub fn for_each_row(
    problem: &mut CompiledProblem,
    solution: &Solution,
    interval: Option<f64>,
    columns: &[usize],
    mut row: impl FnMut(f64, &[f64]) -> io::Result<()>,
) -> io::Result<()> {
    let mut values = vec![0.0; problem.output_names().len()];
    let mut selected = vec![0.0; columns.len()];
    let mut emit = |problem: &mut CompiledProblem, t: f64, z: &[f64]| {
        problem.outputs(t, z, &mut values);
        for (s, &c) in selected.iter_mut().zip(columns) {
            *s = values[c];
        }
        row(t, &selected)
    };
    let times = solution.times();
    match interval {
        None => {
            for (k, &t) in times.iter().enumerate() {
                crate::simulate::restore_discrete_state(problem, times, k);
                emit(problem, t, solution.z(k))?;
            }
        }
        Some(dt) => {
            let mut z = vec![0.0; problem.len()];
            let last = times.last().copied().unwrap_or(0.0);
            let grid = (0..).map(|k| k as f64 * dt).take_while(|&t| t < last).chain(std::iter::once(last));
            for t in grid.take_while(|_| !times.is_empty()) {
                let j = times.partition_point(|&x| x <= t).clamp(1, times.len()) - 1;
                let k = (j + 1).min(times.len() - 1);
                let (t0, t1) = (times[j], times[k]);
                let a = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
                for (i, zi) in z.iter_mut().enumerate() {
                    *zi = solution.z(j)[i] + a * (solution.z(k)[i] - solution.z(j)[i]);
                }
                problem.restore_discrete_state(t, true);
                emit(problem, t, &z)?;
            }
        }
    }
    Ok(())
}

/// A CSV table with the header `header` (`time` and the column names); values in `{:e}`
/// (shortest round-trip form).
pub struct CsvTable<W: Write> {
    writer: csv::Writer<W>,
}

impl<W: Write> CsvTable<W> {
    pub fn new(out: W, header: &[&str]) -> io::Result<Self> {
        let mut writer = csv::Writer::from_writer(out);
        writer.write_record(header)?;
        Ok(CsvTable { writer })
    }

    pub fn push(&mut self, t: f64, values: &[f64]) -> io::Result<()> {
        let row = std::iter::once(t).chain(values.iter().copied());
        Ok(self.writer.write_record(row.map(|x| format!("{x:e}")))?)
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.writer.flush()
    }
}

/// A Parquet table of required `DOUBLE` columns named by `header`, buffered by row group.
pub struct ParquetTable<W: Write + Send> {
    writer: SerializedFileWriter<W>,
    /// The buffered row group, column by column (`time` first).
    columns: Vec<Vec<f64>>,
}

impl<W: Write + Send> ParquetTable<W> {
    pub fn new(out: W, header: &[&str]) -> io::Result<Self> {
        let fields = header
            .iter()
            .map(|name| Type::primitive_type_builder(name, PhysicalType::DOUBLE).with_repetition(Repetition::REQUIRED).build().map(Arc::new))
            .collect::<Result<Vec<_>, _>>()
            .map_err(io::Error::other)?;
        let schema = Type::group_type_builder("hyb_results").with_fields(fields).build().map_err(io::Error::other)?;
        let properties = WriterProperties::builder().set_created_by(format!("hybc {}", env!("CARGO_PKG_VERSION"))).build();
        let writer = SerializedFileWriter::new(out, Arc::new(schema), Arc::new(properties)).map_err(io::Error::other)?;
        let columns = header.iter().map(|_| Vec::with_capacity(ROW_GROUP_ROWS)).collect();
        Ok(ParquetTable { writer, columns })
    }

    pub fn push(&mut self, t: f64, values: &[f64]) -> io::Result<()> {
        let row = std::iter::once(t).chain(values.iter().copied());
        for (column, x) in self.columns.iter_mut().zip(row) {
            column.push(x);
        }
        if self.columns[0].len() >= ROW_GROUP_ROWS {
            self.write_row_group()?;
        }
        Ok(())
    }

    fn write_row_group(&mut self) -> io::Result<()> {
        let mut group = self.writer.next_row_group().map_err(io::Error::other)?;
        for column in &mut self.columns {
            let Some(mut writer) = group.next_column().map_err(io::Error::other)? else {
                return Err(io::Error::other("the Parquet schema has fewer columns than the table"));
            };
            writer.typed::<DoubleType>().write_batch(column, None, None).map_err(io::Error::other)?;
            writer.close().map_err(io::Error::other)?;
            column.clear();
        }
        group.close().map_err(io::Error::other)?;
        Ok(())
    }

    pub fn finish(mut self) -> io::Result<()> {
        if !self.columns[0].is_empty() {
            self.write_row_group()?;
        }
        self.writer.close().map_err(io::Error::other)?;
        Ok(())
    }
}
