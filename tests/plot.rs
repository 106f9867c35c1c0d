//! Figures (`hybc::plot`) and the HTML pages (`hybc::html`) on small synthetic data: every
//! figure is written as SVG and PNG into a temporary directory, the SVG parsed as XML and
//! searched for the series labels, the PNG checked by its signature and header size; the BSFC
//! computation is checked against a value computed by hand from the fuel map file.

use hybc::cycles::Phase;
use hybc::html::{self, PageOptions};
use hybc::plot::{self, CompareRow, EnergyBar, EngineMap, OperatingPoints, PlotError, SpeedSoc};
use std::path::{Path, PathBuf};

/// A fresh, empty directory for one test, removed when the test passes (kept for a look when
/// it fails).
struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("hybc-plot-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    TempDir(dir)
}

fn engine_data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("library/Engine/data").join(file)
}

/// The text content of every `<text>` element of a valid SVG file (panics if it is not XML
/// with an `svg` root).
fn svg_texts(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: not XML: {e}", path.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg", "{}", path.display());
    doc.descendants().filter(|n| n.has_tag_name("text")).filter_map(|n| n.text().map(str::to_string)).collect()
}

fn assert_has_text(texts: &[String], wanted: &str, path: &Path) {
    assert!(texts.iter().any(|t| t.contains(wanted)), "`{wanted}` not among the texts of {}: {texts:?}", path.display());
}

/// Width and height from a PNG file's signature and IHDR chunk (panics if it is not a PNG).
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert!(bytes.len() > 33, "{} too short", path.display());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}: no PNG signature", path.display());
    assert_eq!(&bytes[12..16], b"IHDR", "{}", path.display());
    let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    (be(16), be(20))
}

/// A small NEDC-like run: two phases, a trapezoid speed trace, a vehicle slightly behind it,
/// SOC falling then rising.
fn speed_data() -> SpeedSoc {
    let time: Vec<f64> = (0..=60).map(|k| k as f64).collect();
    let v_cycle: Vec<f64> = time.iter().map(|&t| if t < 30.0 { t / 3.0 } else { (60.0 - t) / 3.0 }).collect();
    let v: Vec<f64> = v_cycle.iter().map(|x| 0.97 * x).collect();
    let soc: Vec<f64> = time.iter().map(|&t| 0.6 - 0.001 * (30.0 - (t - 30.0).abs())).collect();
    SpeedSoc {
        time,
        v_cycle: Some(v_cycle),
        v: Some(v),
        soc: Some(soc),
        phases: vec![Phase { name: "ECE".into(), start: 0.0, end: 30.0 }, Phase { name: "EUDC".into(), start: 30.0, end: 60.0 }],
        title: "toy run".into(),
    }
}

#[test]
fn speed_and_soc_svg_and_png() {
    let dir = temp_dir("speed");
    let data = speed_data();
    let svg = dir.join("speed.svg");
    plot::speed_and_soc(&data, &svg).unwrap();
    let texts = svg_texts(&svg);
    for wanted in [plot::LABEL_V_CYCLE, plot::LABEL_V, plot::LABEL_SOC, "ECE", "EUDC", "speed [km/h]", "SOC [%]"] {
        assert_has_text(&texts, wanted, &svg);
    }
    let png = dir.join("speed.png");
    plot::speed_and_soc(&data, &png).unwrap();
    // Two panels (speed, SOC): the taller size.
    assert_eq!(png_size(&png), (1000, 720));
    // No temporary file is left behind.
    let left: Vec<_> = std::fs::read_dir(&*dir).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left.len(), 2, "{left:?}");

    // Without SOC: one panel, no SOC label.
    let no_soc = SpeedSoc { soc: None, ..speed_data() };
    let svg = dir.join("speed_only.svg");
    plot::speed_and_soc(&no_soc, &svg).unwrap();
    let texts = svg_texts(&svg);
    assert!(!texts.iter().any(|t| t == plot::LABEL_SOC), "{texts:?}");
    plot::speed_and_soc(&no_soc, &dir.join("speed_only.png")).unwrap();
    assert_eq!(png_size(&dir.join("speed_only.png")), (1000, 480));
}

#[test]
fn long_runs_are_thinned() {
    // 50 000 samples (a run written at every solver point): each line keeps at most
    // MAX_LINE_POINTS + 1 points.
    let dir = temp_dir("long");
    let time: Vec<f64> = (0..50_000).map(|k| k as f64 * 0.01).collect();
    let v: Vec<f64> = time.iter().map(|t| (t / 50.0).sin().abs() * 20.0).collect();
    let data = SpeedSoc { time, v_cycle: Some(v.clone()), v: Some(v), ..SpeedSoc::default() };
    let svg = dir.join("long.svg");
    plot::speed_and_soc(&data, &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let lines: Vec<usize> =
        doc.descendants().filter(|n| n.has_tag_name("polyline")).map(|n| n.attribute("points").unwrap_or("").split_whitespace().count()).collect();
    let longest = lines.iter().copied().max().unwrap_or(0);
    assert!(longest > 1000 && longest <= plot::MAX_LINE_POINTS + 1, "{lines:?}");
}

#[test]
fn errors_name_the_file() {
    let dir = temp_dir("errors");
    let bad = dir.join("speed.pdf");
    match plot::speed_and_soc(&speed_data(), &bad) {
        Err(e @ PlotError::Format { .. }) => assert!(e.to_string().contains("speed.pdf"), "{e}"),
        other => panic!("{other:?}"),
    }
    let empty = SpeedSoc::default();
    assert!(matches!(plot::speed_and_soc(&empty, &dir.join("e.svg")), Err(PlotError::NoData { .. })));
    let missing = dir.join("no_such_map.csv");
    match EngineMap::read(&missing, None) {
        Err(e @ PlotError::Input { .. }) => assert!(e.to_string().contains("no_such_map.csv"), "{e}"),
        other => panic!("{other:?}"),
    }
    // A directory that does not exist: an I/O error naming the file, no panic.
    let nowhere = dir.join("missing_dir").join("speed.svg");
    match plot::speed_and_soc(&speed_data(), &nowhere) {
        Err(e @ PlotError::Io { .. }) => assert!(e.to_string().contains("speed.svg"), "{e}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn bsfc_from_the_fuel_map_by_hand() {
    // BSFC = 3.6e6 J/kWh * mdot / P.
    assert_eq!(plot::bsfc_g_per_kwh(1.0, 100.0, 100.0), Some(360.0));
    assert_eq!(plot::bsfc_g_per_kwh(1.0, 100.0, 0.0), None);
    assert_eq!(plot::bsfc_g_per_kwh(1.0, 100.0, -10.0), None);

    let map = EngineMap::read(&engine_data("fuel_map.csv"), Some(&engine_data("full_load_torque.csv"))).unwrap();
    // Map point w = 209.4395 rad/s (2000 rpm), tau = 120 N.m: library/Engine/data/fuel_map.csv
    // holds mdot = 1.735099 g/s there, so P = 209.4395 * 120 = 25132.74 W and
    // BSFC = 3.6e6 * 1.735099 / 25132.74 = 248.535 g/kWh (by hand).
    let b = map.bsfc(209.4395, 120.0).unwrap();
    assert!((b - 248.535).abs() < 0.01, "{b}");
    // Above the full-load curve (200 N.m at 2000 rpm) and at zero torque: not defined.
    assert_eq!(map.bsfc(209.4395, 210.0), None);
    assert_eq!(map.bsfc(209.4395, 0.0), None);

    // The grid the contours are drawn from holds the same values: its minimum lies in the
    // 220..260 g/kWh band of a 1.4 l turbo gasoline engine (the map's Willans line gives its
    // best point near full load at mid speed).
    let grid = map.bsfc_grid(60, 50);
    let min = grid.z.iter().copied().filter(|z| z.is_finite()).fold(f64::INFINITY, f64::min);
    assert!((220.0..260.0).contains(&min), "{min}");
}

#[test]
fn contours_of_a_plane() {
    // z = x on the unit square: the 0.25 contour is the vertical line x = 0.25.
    let n = 11;
    let x: Vec<f64> = (0..n).map(|i| i as f64 / 10.0).collect();
    let y = x.clone();
    let z: Vec<f64> = x.iter().flat_map(|&xi| y.iter().map(move |_| xi)).collect();
    let grid = plot::Grid { x, y, z };
    let c = plot::contours(&grid, &[0.25, 5.0]);
    assert_eq!(c.len(), 1, "the level 5 is outside the data");
    assert_eq!(c[0].segments.len(), 10);
    for s in &c[0].segments {
        assert!((s[0].0 - 0.25).abs() < 1e-12 && (s[1].0 - 0.25).abs() < 1e-12, "{s:?}");
    }
    // A NaN corner removes the cells around it.
    let mut holed = grid.clone();
    holed.z[2 * 11 + 5] = f64::NAN;
    assert_eq!(plot::contours(&holed, &[0.25])[0].segments.len(), 8);
}

#[test]
fn time_distribution_counts_running_seconds() {
    // 11 samples 1 s apart: 0..4 s off (w = 0), then 6 samples at 2020 rpm / 50 N.m.
    let time: Vec<f64> = (0..=10).map(|k| k as f64).collect();
    let w: Vec<f64> = time.iter().map(|&t| if t < 4.5 { 0.0 } else { 2000.0 * plot::RAD_S_PER_RPM }).collect();
    let ops = OperatingPoints { time, w, tau: vec![50.0; 11] };
    let cells = plot::time_distribution(&ops, 100.0, 5.0);
    assert_eq!(cells.len(), 1);
    // Trapezoidal weights: samples 5..9 count 1 s, the last 0.5 s.
    assert!((cells[0].seconds - 5.5).abs() < 1e-12, "{cells:?}");
    assert!((cells[0].rpm - 2050.0).abs() < 1e-9 && (cells[0].tau - 52.5).abs() < 1e-9, "{cells:?}");
}

#[test]
fn engine_operating_points_figure() {
    let dir = temp_dir("engine");
    let map = EngineMap::read(&engine_data("fuel_map.csv"), Some(&engine_data("full_load_torque.csv"))).unwrap();
    let time: Vec<f64> = (0..40).map(|k| k as f64).collect();
    let w: Vec<f64> = time.iter().map(|t| (1200.0 + 50.0 * t) * plot::RAD_S_PER_RPM).collect();
    let tau: Vec<f64> = time.iter().map(|t| 20.0 + 3.0 * t).collect();
    let ops = OperatingPoints { time, w, tau };
    let svg = dir.join("engine.svg");
    plot::engine_operating_points(&map, &ops, "toy engine", &svg).unwrap();
    let texts = svg_texts(&svg);
    for wanted in [plot::LABEL_FULL_LOAD, plot::LABEL_BSFC, plot::LABEL_OPERATING, "250", "300", "engine speed [rpm]"] {
        assert_has_text(&texts, wanted, &svg);
    }
    let png = dir.join("engine.png");
    plot::engine_operating_points(&map, &ops, "toy engine", &png).unwrap();
    assert_eq!(png_size(&png), (1000, 680));
}

#[test]
fn energy_and_comparison_bars() {
    let dir = temp_dir("bars");
    // Fig. 2.4.4 of the design document: 1191 kJ mechanical braking, 435.7 kJ engine braking.
    let bars = vec![
        EnergyBar { label: "fuel energy (E_fuel)".into(), joules: 20.4e6 },
        EnergyBar { label: "engine braking (E_engine_brake)".into(), joules: 435.7e3 },
        EnergyBar { label: "mechanical braking (E_mech_brake)".into(), joules: 1191e3 },
    ];
    let svg = dir.join("energy.svg");
    plot::energy_bars(&bars, "energy", &svg).unwrap();
    let texts = svg_texts(&svg);
    for wanted in ["fuel energy (E_fuel)", "engine braking (E_engine_brake)", "1191.0 kJ", "435.7 kJ", "energy [kJ]"] {
        assert_has_text(&texts, wanted, &svg);
    }
    plot::energy_bars(&bars, "energy", &dir.join("energy.png")).unwrap();
    assert_eq!(png_size(&dir.join("energy.png")).0, 1000);

    let row = |m: &str, p: &str, v: f64| CompareRow { model: m.into(), phase: p.into(), value: v };
    let rows = vec![
        row("HEV case 1", "ECE", -32.0),
        row("HEV case 1", "EUDC", -8.5),
        row("HEV case 1", "NEDC", -19.2),
        row("PHV", "ECE", -20.1),
        row("PHV", "NEDC", f64::NAN),
    ];
    let svg = dir.join("compare.svg");
    plot::comparison_bars(&rows, "delta FE", "delta FE [%]", &svg).unwrap();
    let texts = svg_texts(&svg);
    for wanted in ["HEV case 1", "PHV", "ECE", "EUDC", "NEDC", "-32.0", "-20.1", "delta FE [%]"] {
        assert_has_text(&texts, wanted, &svg);
    }
    plot::comparison_bars(&rows, "delta FE", "delta FE [%]", &dir.join("compare.png")).unwrap();
    assert!(png_size(&dir.join("compare.png")).0 >= 700);
}

/// Writes the files of a small run (`Toy.csv`, `Toy.summary.json`, `Toy.report.csv`).
fn write_run(dir: &Path, with_csv: bool) {
    if with_csv {
        let mut csv = String::from("time,v_cycle,car.v,soc,rpm,powertrain.tau_e\n");
        for k in 0..=20 {
            let t = k as f64;
            let _ = std::fmt::Write::write_fmt(&mut csv, format_args!("{t},{},{},{},{},{}\n", t / 2.0, t / 2.1, 0.6 + 0.001 * t, 1500.0 + 50.0 * t, 40.0 + t));
        }
        std::fs::write(dir.join("Toy.csv"), csv).unwrap();
    }
    let summary = serde_json::json!({
        "model": "Toy", "solver": "euler", "options": {"step": 0.01, "interval": 1.0},
        "stats": {"steps": 2000, "rejected_steps": 0}, "points": 2001, "final_time": 20.0,
        "final_values": [
            {"name": "fuel_economy", "value": 5.75},
            {"name": "E_fuel", "value": 2.0e6},
            {"name": "E_mech_brake", "value": 1.5e5},
            {"name": "driver.k", "value": 1.0}
        ],
        "partial": false, "error": null,
        "report": {
            "closure_percent": 0.12,
            "phases": [
                {"name": "first", "start": 0.0, "end": 10.0, "fe_l_per_100km": 6.1},
                {"name": "second", "start": 10.0, "end": 20.0, "fe_l_per_100km": 5.2},
                {"name": "whole", "start": 0.0, "end": 20.0, "fe_l_per_100km": 5.6}
            ],
            "driver": {"v_err_max": 0.4, "v_err_rms": 0.08}
        }
    });
    std::fs::write(dir.join("Toy.summary.json"), serde_json::to_string_pretty(&summary).unwrap()).unwrap();
    std::fs::write(dir.join("Toy.report.csv"), "phase,distance_m,fe_l_per_100km\nfirst,50.5,6.1\nsecond,51.5,5.2\n").unwrap();
}

#[test]
fn run_page_has_tables_and_figures() {
    let dir = temp_dir("run_page");
    write_run(&dir, true);
    let opts = PageOptions {
        fuel_map: Some(engine_data("fuel_map.csv")),
        full_load: Some(engine_data("full_load_torque.csv")),
        png: true,
        ..PageOptions::default()
    };
    let page = html::write_run_page_with(&dir, "Toy", &opts).unwrap();
    assert_eq!(page.html, dir.join("Toy.html"));
    let text = std::fs::read_to_string(&page.html).unwrap();
    assert!(text.starts_with("<!DOCTYPE html>"));
    assert!(!text.contains("<script"), "no JavaScript");
    // Tables: run info, key results, the report object (nested, generically), the report CSV.
    for wanted in ["<table", "euler", "fuel_economy", "5.75", "closure_percent", "<th>fe_l_per_100km</th>", "second", "v_err_rms", "distance_m", "51.5"] {
        assert!(text.contains(wanted), "`{wanted}` missing from the page");
    }
    // Figures: inline SVG and links to the files beside the page, which exist.
    for stem in ["Toy.speed_soc", "Toy.engine_points", "Toy.energy"] {
        for ext in ["svg", "png"] {
            let name = format!("{stem}.{ext}");
            assert!(text.contains(&format!("href=\"{name}\"")), "no link to {name}");
            assert!(dir.join(&name).is_file(), "{name} not written");
        }
    }
    assert!(text.matches("<svg").count() >= 3);
    assert!(page.skipped.is_empty(), "{:?}", page.skipped);
    // The phases came from the report: the speed figure names them.
    let texts = svg_texts(&dir.join("Toy.speed_soc.svg"));
    assert_has_text(&texts, "second", &dir.join("Toy.speed_soc.svg"));
    // The total row (it covers the others) marks no boundary.
    assert!(!texts.iter().any(|t| t == "whole"), "{texts:?}");
    assert!(text.contains("whole"), "but it is in the report table");
}

#[test]
fn run_page_without_optional_inputs() {
    let dir = temp_dir("run_page_min");
    write_run(&dir, false);
    std::fs::remove_file(dir.join("Toy.report.csv")).unwrap();
    let opts = PageOptions::default();
    let page = html::write_run_page_with(&dir, "Toy", &opts).unwrap();
    let text = std::fs::read_to_string(&page.html).unwrap();
    // No time series: no speed or engine figure, the energy bars still drawn, the reason shown.
    assert!(!dir.join("Toy.speed_soc.svg").exists());
    assert!(dir.join("Toy.energy.svg").exists());
    assert!(!page.skipped.is_empty());
    assert!(text.contains("Not shown") && text.contains("Toy.csv"), "the page says what is missing");

    // A malformed summary is an error naming the file.
    std::fs::write(dir.join("Bad.summary.json"), "{ not json").unwrap();
    let e = html::write_run_page_with(&dir, "Bad", &opts).unwrap_err();
    assert!(matches!(e, html::HtmlError::Format { .. }) && e.to_string().contains("Bad.summary.json"), "{e}");
    let e = html::write_run_page_with(&dir, "Missing", &opts).unwrap_err();
    assert!(matches!(e, html::HtmlError::Read { .. }) && e.to_string().contains("Missing.summary.json"), "{e}");
}

#[test]
fn compare_page() {
    let dir = temp_dir("compare");
    // Extra columns and a failed model (no numbers) must not disturb the page.
    std::fs::write(
        dir.join("compare.csv"),
        "model,phase,fe_l_per_100km,delta_fe_percent,eta_engine_mean,status\n\
         Base,ECE,7.2,0,0.21,ok\nBase,NEDC,5.75,0,0.245,ok\n\
         HEV,ECE,4.9,-31.9,0.31,ok\nHEV,NEDC,4.4,-23.5,0.32,ok\n\
         Broken,NEDC,,,,failed: singular\n",
    )
    .unwrap();
    let page = html::write_compare_page_with(&dir, &PageOptions { png: false, ..PageOptions::default() }).unwrap();
    let text = std::fs::read_to_string(&page.html).unwrap();
    for wanted in ["<table", "delta_fe_percent", "-31.9", "failed: singular", "href=\"compare.delta_fe.svg\"", "href=\"compare.fe.svg\""] {
        assert!(text.contains(wanted), "`{wanted}` missing");
    }
    let texts = svg_texts(&dir.join("compare.delta_fe.svg"));
    for wanted in ["HEV", "Base", "ECE", "NEDC", "-31.9"] {
        assert_has_text(&texts, wanted, &dir.join("compare.delta_fe.svg"));
    }
    assert!(!texts.iter().any(|t| t.contains("Broken")), "a failed model has no bars: {texts:?}");

    // The wide layout `hybc compare` writes: one column per phase, the base marked `x`.
    let wide = temp_dir("compare_wide");
    std::fs::write(
        wide.join("compare.csv"),
        "model,ECE FE l/100km,ECE dFE %,NEDC FE l/100km,NEDC dFE %,ECE uncorrected l/100km,status\n\
         Base,7.2,x,5.75,x,7.2,ok\nHEV,4.9,31.94,4.4,23.48,5.0,ok\nBroken,,,,,,failed\n",
    )
    .unwrap();
    let cols = html::Columns::read(&wide.join("compare.csv")).unwrap();
    let some = html::Columns::read_where(&wide.join("compare.csv"), &|n| n == "model" || n == "status").unwrap();
    assert_eq!(some.names, ["model", "status"]);
    assert_eq!(some.rows[2], ["Broken", "failed"]);
    let delta = html::compare_rows(&cols, "delta_fe_percent", " dFE %");
    let row = |m: &str, p: &str, v: f64| CompareRow { model: m.into(), phase: p.into(), value: v };
    assert_eq!(delta, vec![row("HEV", "ECE", 31.94), row("HEV", "NEDC", 23.48)]);
    let fe = html::compare_rows(&cols, "fe_l_per_100km", " FE l/100km");
    assert_eq!(fe.len(), 4, "{fe:?}");
    html::write_compare_page_with(&wide, &PageOptions::default()).unwrap();
    assert_has_text(&svg_texts(&wide.join("compare.delta_fe.svg")), "31.9", &wide.join("compare.delta_fe.svg"));

    let e = html::write_compare_page_with(&temp_dir("compare_none"), &PageOptions::default()).unwrap_err();
    assert!(e.to_string().contains("compare.csv"), "{e}");
}

#[test]
fn html_helpers() {
    assert_eq!(html::escape("<a & \"b\">"), "&lt;a &amp; &quot;b&quot;&gt;");
    assert_eq!(html::format_number(5.0), "5");
    assert_eq!(html::format_number(5.754372), "5.75437");
    assert_eq!(html::format_number(2.042539e7), "2.04254e7");
    assert_eq!(html::format_number(1e-8), "1e-8");
    let v = serde_json::json!({"a": 1.5, "rows": [{"x": 1, "y": "p"}, {"x": 2, "z": true}], "named": [{"a": 1, "name": "ECE"}]});
    let t = html::json_tables(&v, 0);
    assert!(t.contains("<th>a</th>") && t.contains("<th>x</th><th>y</th><th>z</th>") && t.contains("<td>true</td>"), "{t}");
    assert!(t.contains("<th>name</th><th>a</th>"), "the name column first: {t}");
}
