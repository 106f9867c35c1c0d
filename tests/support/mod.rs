//! Helpers of the end-to-end tests: running `hybc`, fresh output directories, result CSVs.
#![allow(dead_code)] // each test file uses a subset

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn hybc(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hybc")).args(args).output().expect("run hybc");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A fresh output directory per test (tests run in parallel).
pub fn out_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hybc-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The CSV as named columns.
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    pub fn read(path: &Path) -> Table {
        let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let header = r.headers().expect("header").iter().map(String::from).collect();
        let rows = r.records().map(|rec| rec.expect("record").iter().map(|x| x.parse::<f64>().expect("number")).collect()).collect();
        Table { header, rows }
    }

    pub fn column(&self, name: &str) -> usize {
        self.header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// The value of `name` at the first output point at or after `t`, and that point's time.
    pub fn at(&self, name: &str, t: f64) -> (f64, f64) {
        let c = self.column(name);
        let row = self.rows.iter().find(|r| r[0] >= t - 1e-12).unwrap_or_else(|| panic!("no point at t = {t}"));
        (row[0], row[c])
    }

    pub fn last(&self, name: &str) -> f64 {
        self.rows.last().expect("rows")[self.column(name)]
    }
}
