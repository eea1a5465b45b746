//! What `analyse` (report.rs) computes and writes, on recordings whose
//! every number is known by hand: deterministic free flow (every vehicle
//! at vmax with the same gap) and a full ring (every vehicle stopped).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tempfile::TempDir;

mod common;

use common::analyse_into;
use tca_analyse::{AnalyseError, DetectorSpec, RunOptions, analyse};
use tca_record::Options;
use tca_sim::{Config, Init, InitSpeed, Schedule};

/// A fresh temporary folder holding the recording NAME of `config` for
/// `warmup` + `steps` steps, and that recording's path.
fn recorded(name: &str, config: &Config, warmup: u64, steps: u64) -> (TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join(name);
    common::record(&mcap, config, warmup, steps, &Options::default());
    (dir, mcap)
}

/// Deterministic NaSch (p0 = p = 0) started homogeneously at vmax: on
/// K = 100 with N = 10 every vehicle keeps v = 5 with a gap of 9 cells.
fn free_flow() -> Config {
    Config {
        cells: 100,
        vehicles: 10,
        vmax: 5,
        p0: Schedule::constant(0.0),
        p: Schedule::constant(0.0),
        init: Init::Homogeneous,
        init_speed: InitSpeed::Max,
        seed: 4,
        ..Config::normal_conditions()
    }
}

/// Rows of a CSV file under its header: the header's columns and each
/// row's fields.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (head, rows)
}

/// A histogram CSV as class -> (count, probability).
fn hist(path: &Path) -> BTreeMap<String, (u64, f64)> {
    let (_, rows) = csv(path);
    rows.iter()
        .map(|r| {
            let n = r.len();
            (
                r[..n - 2].join(","),
                (r[n - 2].parse().unwrap(), r[n - 1].parse().unwrap()),
            )
        })
        .collect()
}

/// The classes of a histogram with a non-zero count.
fn nonzero(h: &BTreeMap<String, (u64, f64)>) -> Vec<(&str, u64, f64)> {
    h.iter()
        .filter(|(_, (c, _))| *c > 0)
        .map(|(k, (c, p))| (k.as_str(), *c, *p))
        .collect()
}

fn quiet() -> RunOptions {
    RunOptions {
        plots: false,
        ..RunOptions::default()
    }
}

#[test]
fn free_flow_gives_every_number_exactly() {
    let (dir, mcap) = recorded("free.mcap", &free_flow(), 10, 40);
    let out = dir.path().join("out");
    let opts = RunOptions {
        detectors: vec![
            DetectorSpec {
                cell: 50,
                width: None,
            },
            DetectorSpec {
                cell: 20,
                width: Some(10),
            },
        ],
        period: 10,
        ..quiet()
    };
    let (rep, s) = analyse_into(&mcap, &opts, &out);
    // The default window is the measured part: steps W + 1 ..= W + T.
    assert_eq!(rep.window, (11, Some(50)));
    assert_eq!(s, rep.summary, "summary.json is the report's document");
    assert_eq!(s["window"]["first_step"], 11);
    assert_eq!(s["window"]["last_step"], 50);
    assert_eq!(s["steps"], 40);
    assert_eq!(s["vehicles"], 10);
    assert_eq!(s["cells"], 100);
    assert_eq!(s["density"], 0.1);
    assert_eq!(s["mean_speed"], 5.0);
    assert_eq!(s["flow"], 0.5);
    assert_eq!(s["flow_std"], 0.0);
    assert_eq!(s["stopped_fraction"], 0.0);
    assert_eq!(s["flow_vph"], 1800.0);
    assert_eq!(s["mean_speed_kmh"], 135.0);
    assert!((s["density_vpkm"].as_f64().unwrap() - 100.0 / 7.5).abs() < 1e-12);
    assert_eq!(s["vehicle_steps"], 400);
    assert_eq!(s["truncated"], false);
    for (key, median) in [
        ("speed", 5.0),
        ("space_gap", 9.0),
        ("space_headway", 10.0),
        ("time_gap", 1.8),
        ("time_headway", 2.0),
    ] {
        assert_eq!(s[key]["count"], 400, "{key}: {}", s[key]);
        assert_eq!(s[key]["infinite"], 0, "{key}");
        assert_eq!(s[key]["std"], 0.0, "{key}");
        assert_eq!(s[key]["median"], median, "{key}");
        assert!((s[key]["mean"].as_f64().unwrap() - median).abs() < 1e-12);
    }
    // No vehicle ever stops: no jam.
    assert_eq!(s["jams"]["count"], 0);
    // The run's parameters, flattened where no measurement has the key, and
    // every tca.run entry under "run", the config as JSON.
    assert_eq!(s["model"], "vdr");
    assert_eq!(s["vmax"], 5);
    assert_eq!(s["seed"], 4);
    assert_eq!(s["warmup"], 10);
    assert_eq!(s["steps_requested"], 40);
    assert!(s["run"]["config"].is_object(), "{}", s["run"]);
    assert_eq!(s["run"]["command_line"], serde_json::json!(["test"]));
    assert_eq!(s["recorded_summary"]["interrupted"], false);
    assert_eq!(s["time_class_width"], 0.5);

    // One series row per step of the window.
    let (head, rows) = csv(&out.join("series.csv"));
    assert_eq!(head, ["step", "density", "mean_speed", "flow", "stopped"]);
    assert_eq!(rows.len(), 40);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(
            r,
            &[
                (11 + i).to_string(),
                "0.1".into(),
                "5".into(),
                "0.5".into(),
                "0".into()
            ]
        );
    }

    // Histograms: everything in one class, probability 1.
    let speed = hist(&out.join("hist_speed.csv"));
    assert_eq!(nonzero(&speed), [("5", 400, 1.0)]);
    assert_eq!(speed.len(), 6, "classes 0..=vmax: {speed:?}");
    let gaps = hist(&out.join("hist_space_gap.csv"));
    assert_eq!(nonzero(&gaps), [("9", 400, 1.0)]);
    assert_eq!(gaps.len(), 10, "classes 0..=9, none past the largest gap");
    let headways = hist(&out.join("hist_space_headway.csv"));
    assert_eq!(nonzero(&headways), [("10", 400, 1.0)]);
    assert_eq!(headways.keys().next().unwrap(), "1", "headways start at 1");
    // g_t = 9 / 5 = 1.8 s and h_t = 10 / 5 = 2 s, classes of 0.5 s.
    let gt = hist(&out.join("hist_time_gap.csv"));
    assert_eq!(nonzero(&gt), [("1.5,2", 400, 1.0)]);
    assert_eq!(gt["+inf,+inf"], (0, 0.0));
    let ht = hist(&out.join("hist_time_headway.csv"));
    assert_eq!(nonzero(&ht), [("2,2.5", 400, 1.0)]);

    // Detectors, per period of 10 steps: q = 0.5 vehicles/s everywhere.
    let (head, rows) = csv(&out.join("detectors.csv"));
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    assert_eq!(rows.len(), 8, "2 detectors x 4 periods: {rows:?}");
    for r in &rows {
        assert_eq!(r[col("steps")], "10");
        assert_eq!(r[col("flow")], "0.5");
        assert_eq!(r[col("flow_vph")], "1800");
        assert_eq!(r[col("space_mean_speed")], "5");
        let place = (r[col("cell")].as_str(), r[col("width")].as_str());
        match r[col("kind")].as_str() {
            // 5 vehicles cross the boundary in 10 steps.
            "point" => {
                assert_eq!(place, ("50", ""));
                assert_eq!(r[col("count")], "5");
                assert_eq!(r[col("time_mean_speed")], "5");
            }
            // One vehicle in 10 cells at every step: k = 0.1, occupancy 0.1.
            "finite" => {
                assert_eq!(place, ("20", "10"));
                assert_eq!(r[col("density")], "0.1");
                assert_eq!(r[col("occupancy")], "0.1");
            }
            other => panic!("kind {other}"),
        }
    }

    // Order parameters: one row per step, correlations up to the offset.
    let (head, rows) = csv(&out.join("order.csv"));
    assert_eq!(&head[..3], ["step", "nearest_neighbour", "inhomogeneity"]);
    assert_eq!(head.last().unwrap(), "correlation_20");
    assert_eq!(rows.len(), 40);
    // Spread evenly, no vehicle has a neighbour in the next cell.
    assert!(rows.iter().all(|r| r[1] == "0"), "{rows:?}");

    // Jams: headers and no rows; the space-time image, no plots.
    let (head, rows) = csv(&out.join("jams.csv"));
    assert_eq!(head[0], "id");
    assert!(rows.is_empty());
    assert!(out.join("spacetime.png").is_file());
    assert!(!out.join("spacetime_axes.png").exists());
    assert!(!out.join("hist_speed.png").exists());
}

#[test]
fn a_full_ring_stops_every_vehicle_and_time_gaps_are_infinite() {
    let config = Config {
        cells: 20,
        vehicles: 20,
        init_speed: InitSpeed::Zero,
        ..free_flow()
    };
    let (dir, mcap) = recorded("full.mcap", &config, 0, 30);
    let out = dir.path().join("out");
    let opts = RunOptions {
        time_class: 1.0,
        ..quiet()
    };
    let (_, s) = analyse_into(&mcap, &opts, &out);
    assert_eq!(s["steps"], 30);
    assert_eq!(s["density"], 1.0);
    assert_eq!(s["flow"], 0.0);
    assert_eq!(s["stopped_fraction"], 1.0);
    for key in ["time_gap", "time_headway"] {
        assert_eq!(s[key]["infinite"], 600, "{key}");
        assert_eq!(s[key]["infinite_fraction"], 1.0, "{key}");
        assert_eq!(s[key]["median"], "+inf", "{key}");
    }
    assert_eq!(s["time_class_width"], 1.0);
    let gt = hist(&out.join("hist_time_gap.csv"));
    assert_eq!(nonzero(&gt), [("+inf,+inf", 600, 1.0)]);
    assert_eq!(
        nonzero(&hist(&out.join("hist_speed.csv"))),
        [("0", 600, 1.0)]
    );
    assert_eq!(
        nonzero(&hist(&out.join("hist_space_gap.csv"))),
        [("0", 600, 1.0)]
    );
    // Every vehicle has its neighbour in the next cell.
    let (_, rows) = csv(&out.join("order.csv"));
    assert!(rows.iter().all(|r| r[1] == "1"), "{rows:?}");
}

#[test]
fn a_time_class_regroups_the_time_histograms() {
    let (dir, mcap) = recorded("free.mcap", &free_flow(), 0, 10);
    let out = dir.path().join("out");
    let opts = RunOptions {
        time_class: 1.0,
        ..quiet()
    };
    analyse(&mcap, &opts, Some(&out)).unwrap();
    // g_t = 1.8 s in [1, 2), h_t = 2 s in [2, 3).
    let gt = hist(&out.join("hist_time_gap.csv"));
    assert_eq!(nonzero(&gt), [("1,2", 100, 1.0)]);
    assert_eq!(gt.len(), 3, "[0, 1), [1, 2), +inf: {gt:?}");
    let ht = hist(&out.join("hist_time_headway.csv"));
    assert_eq!(nonzero(&ht), [("2,3", 100, 1.0)]);
}

#[test]
fn a_window_and_a_cell_range_bound_what_is_measured() {
    let (dir, mcap) = recorded("free.mcap", &free_flow(), 10, 40);
    let out = dir.path().join("out");
    let opts = RunOptions {
        from: Some(3),
        to: Some(7),
        // 20 cells hold two vehicles at every step.
        cells: Some((0, 20)),
        ..quiet()
    };
    let (rep, s) = analyse_into(&mcap, &opts, &out);
    assert_eq!(rep.window, (3, Some(7)));
    assert_eq!(s["steps"], 5);
    // Global measurements cover the whole ring, the histograms the range.
    assert_eq!(s["vehicles"], 10);
    assert_eq!(s["vehicle_steps"], 10);
    assert_eq!(csv(&out.join("series.csv")).1.len(), 5);
    assert_eq!(
        nonzero(&hist(&out.join("hist_speed.csv"))),
        [("5", 10, 1.0)]
    );
    // The image is one pixel per cell of the range and step of the window.
    assert_eq!(s["spacetime"]["width"], 20);
    assert_eq!(s["spacetime"]["height"], 5);
    assert_eq!(s["spacetime"]["cells_per_pixel"], 1);
}

#[test]
fn without_an_output_folder_nothing_is_written_and_the_report_is_the_same() {
    let (dir, mcap) = recorded("free.mcap", &free_flow(), 0, 10);
    let out = dir.path().join("out");
    let written = analyse(&mcap, &quiet(), Some(&out)).unwrap();
    let alone = analyse(&mcap, &quiet(), None).unwrap();
    assert_eq!(written.summary, alone.summary);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

/// The message of the usage error that analysing `mcap` with `opts`
/// gives; any other outcome fails the test.
fn usage_error(mcap: &Path, opts: &RunOptions) -> String {
    match analyse(mcap, opts, None) {
        Err(AnalyseError::Usage(m)) => m,
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_windows_and_outputs_are_errors_of_their_kind() {
    let (dir, mcap) = recorded("free.mcap", &free_flow(), 0, 10);
    let empty = RunOptions {
        from: Some(8),
        to: Some(3),
        ..quiet()
    };
    let m = usage_error(&mcap, &empty);
    assert!(m.contains("is empty"), "{m}");
    // From alone, the window ends at the last step written: empty too.
    let late = RunOptions {
        from: Some(100),
        ..quiet()
    };
    let m = usage_error(&mcap, &late);
    assert!(m.contains("--from 100 --to 10 is empty"), "{m}");
    let beyond = RunOptions {
        from: Some(100),
        to: Some(200),
        ..quiet()
    };
    match analyse(&mcap, &beyond, None) {
        Err(AnalyseError::WindowNotReached {
            from,
            last,
            truncated,
            ..
        }) => assert_eq!((from, last, truncated), (100, 10, false)),
        other => panic!("{other:?}"),
    }
    // An output folder that is a file cannot be written into.
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    match analyse(&mcap, &quiet(), Some(&file)) {
        Err(AnalyseError::Output { path, .. }) => assert_eq!(path, file),
        other => panic!("{other:?}"),
    }
}
