//! `hybc`, the Hyb command-line program. It parses arguments, runs the compiler phases of
//! `hyb-lang` and the solvers of `hyb-solver`, and is the only place that renders diagnostics
//! and writes files.

pub mod cli;
pub mod compare;
pub mod cycles;
pub mod doc;
pub mod html;
pub mod model_tests;
pub mod plot;
pub mod render;
pub mod report;
pub mod results;
pub mod simulate;

use std::path::{Path, PathBuf};

/// The library roots for a model: the `--lib` directories, then the entries of the `HYB_PATH`
/// environment variable, then the nearest `library/` directory above the model file (so that
/// `models/phv.hyb` finds the project's `library/`), then the model's own directory.
pub fn library_paths(model: &Path, extra: &[PathBuf]) -> Vec<PathBuf> {
    let mut paths: Vec<PathBuf> = extra.to_vec();
    if let Some(var) = std::env::var_os("HYB_PATH") {
        paths.extend(std::env::split_paths(&var).filter(|p| !p.as_os_str().is_empty()));
    }
    let start = model.canonicalize().unwrap_or_else(|_| model.to_path_buf());
    if let Some(found) = start.ancestors().skip(1).map(|d| d.join("library")).find(|d| d.is_dir()) {
        if !paths.contains(&found) {
            paths.push(found);
        }
    }
    // Last, the model's own directory: models beside each other share classes
    // (`import base.AmtShiftSchedule;` in models/hev_case1.hyb) without shadowing the library.
    if let Some(dir) = start.parent().map(Path::to_path_buf) {
        if !paths.contains(&dir) {
            paths.push(dir);
        }
    }
    paths
}

/// The `.hyb` files under `dir`, recursively, sorted; directories for which `skip_dir` holds
/// (given the directory's name) are left out.
pub fn hyb_files(dir: &Path, skip_dir: &dyn Fn(&std::ffi::OsStr) -> bool) -> Vec<PathBuf> {
    fn walk(dir: &Path, skip_dir: &dyn Fn(&std::ffi::OsStr) -> bool, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        let mut entries: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        entries.sort();
        for path in entries {
            if path.is_dir() {
                if !path.file_name().is_some_and(skip_dir) {
                    walk(&path, skip_dir, out);
                }
            } else if path.extension().is_some_and(|e| e == "hyb") {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, skip_dir, &mut out);
    out
}
