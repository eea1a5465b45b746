//! `tca analyse` of multi-lane ring recordings: the whole road and each
//! road lane against independent computations (the run's own summary,
//! single-lane runs), and the batch's lane columns and diagrams.

mod common;

use std::path::Path;

use common::{analyse_batch, args, ok, tca};
use serde_json::Value;

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&read(path)).unwrap()
}

/// `tca run ARGS --out FILE --summary`, the summary it wrote.
fn record(dir: &Path, name: &str, line: &str) -> (std::path::PathBuf, Value) {
    let file = dir.join(format!("{name}.mcap"));
    let summary = dir.join(format!("{name}.json"));
    ok(tca()
        .arg("run")
        .args(args(line))
        .args(["--quiet", "--out"])
        .arg(&file)
        .arg("--summary")
        .arg(&summary));
    (file, json(&summary))
}

/// The whole road's averages, the road lanes' and the lane changes of an
/// analysis's summary `s` are those of the run's summary `run` (which
/// changed lanes), to the last bit.
fn agrees_with_the_run(s: &Value, run: &Value, name: &str) {
    for key in [
        "density",
        "flow",
        "mean_speed",
        "lane_densities",
        "lane_flows",
        "lane_mean_speeds",
        "lanes",
    ] {
        assert_eq!(s[key], run[key], "{name} {key}");
    }
    let changes = &s["lane_changes"];
    assert!(run["lane_changes"]["total"].as_u64().unwrap() > 0, "{run}");
    for key in ["total", "per_step", "per_vehicle"] {
        assert_eq!(changes[key], run["lane_changes"][key], "{name} {key}");
    }
}

/// Analyses a recording of several road lanes and a single-lane one with
/// the flags `extra` into DIR/a-road and DIR/a-single, checks that the
/// series, order parameters, detectors, histograms, space-time diagram and
/// `files` of road lane 0 are the single lane's byte for byte and returns
/// both summaries.
fn lane_0_as_single(
    dir: &Path,
    (road, single): (&Path, &Path),
    extra: &str,
    files: &[&str],
) -> (Value, Value) {
    let (a, b) = (dir.join("a-road"), dir.join("a-single"));
    analyse(road, &a, &args(extra));
    analyse(single, &b, &args(extra));
    let lane = a.join("lane-0");
    let common = [
        "series.csv",
        "order.csv",
        "detectors.csv",
        "hist_speed.csv",
        "hist_space_gap.csv",
        "hist_time_gap.csv",
        "spacetime.png",
    ];
    for f in common.iter().chain(files) {
        let read = |d: &Path| {
            let p = d.join(f);
            std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        };
        assert!(read(&lane) == read(&b), "{f} differs");
    }
    (
        json(&lane.join("summary.json")),
        json(&b.join("summary.json")),
    )
}

fn analyse(file: &Path, out: &Path, extra: &[&str]) {
    ok(tca()
        .arg("analyse")
        .arg(file)
        .arg("--out")
        .arg(out)
        .args(extra));
}

/// The whole road, the road lanes and the lane changes as `tca run`
/// counted them in the simulation, to the last bit: the analyser finds
/// them from the recorded states alone (identities' road lanes between
/// consecutive states, each road lane's vehicles sorted by position).
#[test]
fn lane_averages_and_lane_changes_equal_the_runs_own() {
    let dir = tempfile::tempdir().unwrap();
    for (name, line) in [
        (
            "sym",
            "--model stca --p 0.5 --lanes 2 --cells 200 --vehicles 90 --warmup 50 --steps 300 --seed 3",
        ),
        (
            "asym",
            "--lanes 3 --lane-change asymmetric --cells 150 --vehicles 100 --warmup 30 --steps 200 --seed 9 --encoding json",
        ),
    ] {
        let (file, run) = record(dir.path(), name, line);
        let out = dir.path().join(format!("{name}-out"));
        analyse(&file, &out, &[]);
        let s = json(&out.join("summary.json"));
        agrees_with_the_run(&s, &run, name);
        let changes = &s["lane_changes"];
        let total = changes["total"].as_u64().unwrap();
        assert_eq!(
            changes["to_left"].as_u64().unwrap() + changes["to_right"].as_u64().unwrap(),
            total
        );
        // Per kilometre (K cells of 7.5 m) and hour.
        let k = run["cells"].as_f64().unwrap();
        let per_km_h = changes["per_step"].as_f64().unwrap() * 3600.0 / (k * 0.0075);
        assert!((changes["per_km_h"].as_f64().unwrap() - per_km_h).abs() < 1e-9 * per_km_h);
        // lane_changes.csv: one row per measured step, adding up.
        let csv = read(&out.join("lane_changes.csv"));
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len() as u64, run["steps"].as_u64().unwrap());
        let sum: u64 = rows
            .iter()
            .map(|r| r.split(',').nth(1).unwrap().parse::<u64>().unwrap())
            .sum();
        assert_eq!(sum, total);
        // Each road lane's own summary, its share of the vehicles.
        let lanes = run["lanes"].as_u64().unwrap() as usize;
        let mut shares = 0.0;
        for l in 0..lanes {
            let ls = json(&out.join(format!("lane-{l}/summary.json")));
            assert_eq!(ls["road_lane"], l);
            assert_eq!(ls["density"], run["lane_densities"][l], "{name} lane {l}");
            assert_eq!(ls["flow"], run["lane_flows"][l], "{name} lane {l}");
            assert_eq!(ls["mean_speed"], run["lane_mean_speeds"][l]);
            shares += ls["lane_usage"].as_f64().unwrap();
            for f in [
                "spacetime.png",
                "spacetime_axes.png",
                "hist_space_gap.csv",
                "series.csv",
            ] {
                assert!(out.join(format!("lane-{l}/{f}")).is_file(), "{f}");
            }
        }
        assert!((shares - 1.0).abs() < 1e-12);
        // The whole road's histograms are the road lanes' added.
        let counts = |p: &Path| -> Vec<u64> {
            read(p)
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
                .collect()
        };
        let road = counts(&out.join("hist_space_gap.csv"));
        let mut added = vec![0u64; road.len()];
        for l in 0..lanes {
            for (a, c) in added
                .iter_mut()
                .zip(counts(&out.join(format!("lane-{l}/hist_space_gap.csv"))))
            {
                *a += c;
            }
        }
        assert_eq!(road, added, "{name}");
    }
}

/// Without lane changes each road lane is the single-lane run of its share
/// of the vehicles (road lane 0 takes the run's seed): its series,
/// histograms, order parameters, detectors and space-time diagram are
/// byte for byte those of the single-lane recording's analysis.
#[test]
fn without_lane_changes_a_road_lane_analyses_as_the_single_lane_run() {
    let dir = tempfile::tempdir().unwrap();
    let (road, run) = record(
        dir.path(),
        "road",
        "--lanes 2 --lane-change none --cells 300 --vehicles 121 --warmup 40 --steps 250 --seed 5",
    );
    assert_eq!(run["lane_changes"]["total"], 0);
    let (single, _) = record(
        dir.path(),
        "single",
        "--cells 300 --vehicles 61 --warmup 40 --steps 250 --seed 5",
    );
    let (lane, one) = lane_0_as_single(
        dir.path(),
        (&road, &single),
        "--detector 10 --detector 100:30 --period 50 --colour speed",
        &["hist_space_headway.csv", "hist_time_headway.csv"],
    );
    for key in [
        "vehicles",
        "density",
        "flow",
        "flow_se",
        "space_gap",
        "time_gap",
    ] {
        assert_eq!(lane[key], one[key], "{key}");
    }
    let s = json(&dir.path().join("a-road/summary.json"));
    assert_eq!(s["lane_changes"]["total"], 0);
    assert_eq!(s["lane_usage"][0].as_f64().unwrap(), 61.0 / 121.0);
}

/// No lane changes on a full road; the window and cell range apply to
/// every road lane; a second analysis replaces the road lane folders.
#[test]
fn a_full_road_windows_and_replacing_an_analysis() {
    let dir = tempfile::tempdir().unwrap();
    let (full, run) = record(
        dir.path(),
        "full",
        "--lanes 2 --cells 50 --vehicles 100 --warmup 5 --steps 20",
    );
    assert_eq!(run["lane_changes"]["total"], 0);
    let out = dir.path().join("out");
    analyse(&full, &out, &[]);
    let s = json(&out.join("summary.json"));
    assert_eq!(s["lane_changes"]["total"], 0);
    assert_eq!(s["flow"], 0.0);
    let (file, _) = record(
        dir.path(),
        "three",
        "--lanes 3 --cells 100 --vehicles 90 --warmup 10 --steps 60",
    );
    // Without --force an earlier analysis is refused; with it, the road
    // lanes the new one lacks go.
    let again = tca()
        .arg("analyse")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(2));
    analyse(
        &file,
        &out,
        &args("--force --from 20 --to 39 --cells 10:50 --no-order"),
    );
    assert!(out.join("lane-2/summary.json").is_file());
    let s = json(&out.join("summary.json"));
    assert_eq!(s["steps"], 20);
    assert_eq!(s["lane_changes"]["steps"], 20);
    let l1 = json(&out.join("lane-1/summary.json"));
    assert_eq!(l1["spacetime"]["width"], 50);
    assert_eq!(l1["spacetime"]["height"], 20);
    assert!(!out.join("lane-1/order.csv").exists());
    analyse(&full, &out, &["--force"]);
    assert!(!out.join("lane-2").exists());
}

/// The lane columns of `tca sweep --lanes`, which a batch writes too.
const LANE_COLUMNS: [&str; 13] = [
    "lanes",
    "lane_change",
    "ell_plus",
    "ell_o_back",
    "p_change",
    "lane_densities",
    "lane_flows",
    "lane_mean_speeds",
    "lane_usage",
    "lane_changes",
    "lane_changes_per_step",
    "lane_changes_per_vehicle",
    "lane_changes_per_km_h",
];

/// The values of column NAME of a CSV without quoted fields, row by row.
fn column<'a>(csv: &'a str, name: &str) -> Vec<&'a str> {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("{name}"));
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(i).unwrap())
        .collect()
}

/// A batch over `tca run --lanes` recordings writes the lane columns of
/// `tca sweep --lanes` for the same points, to the last digit, draws the
/// lane usage and lane-change diagrams, and its shards merge into the
/// local bytes; single-lane recordings alone keep the single-lane layout.
#[test]
fn a_batch_of_multi_lane_recordings_has_the_sweeps_lane_columns() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    for (name, n) in [("a", 10), ("b", 40), ("c", 120)] {
        record(
            &runs,
            name,
            &format!(
                "--model stca --p 0.5 --lanes 2 --lane-change asymmetric --cells 100 --vehicles {n} --warmup 50 --steps 200 --ring-every 0 --spacetime-every 0"
            ),
        );
    }
    let swept = common::sweep(
        &dir.path().join("sweep"),
        &args(
            "--models stca --p 0.5 --lanes 2 --lane-change asymmetric --cells 100 --densities 0.05,0.2,0.6 --warmup 50 --steps 200",
        ),
    );
    let out = dir.path().join("batch");
    analyse_batch(&runs, &out, &[]);
    let batch = read(&out.join("fundamental.csv"));
    for name in LANE_COLUMNS.iter().chain(&["flow", "mean_speed"]) {
        assert_eq!(column(&batch, name), column(&swept, name), "{name}");
    }
    assert!(
        batch
            .lines()
            .next()
            .unwrap()
            .ends_with(",lane_changes_per_km_h")
    );
    for stem in ["lane_usage", "lane_changes", "lane_changes_km_h"] {
        for ext in ["png", "svg"] {
            assert!(out.join(format!("{stem}.{ext}")).is_file(), "{stem}.{ext}");
        }
    }
    // Shards and their merge.
    let sharded = dir.path().join("sharded");
    for extra in ["--shard 0/2", "--shard 1/2", "--merge 2"] {
        analyse_batch(&runs, &sharded, &args(extra));
    }
    assert_eq!(read(&sharded.join("fundamental.csv")), batch);
    for f in ["lane_usage.png", "lane_changes_km_h.svg"] {
        assert!(
            std::fs::read(sharded.join(f)).unwrap() == std::fs::read(out.join(f)).unwrap(),
            "{f}"
        );
    }
    // A single-lane recording beside them: lanes 1, its lane cells empty.
    record(
        &runs,
        "d",
        "--cells 100 --vehicles 20 --warmup 10 --steps 50",
    );
    let mixed = dir.path().join("mixed");
    analyse_batch(&runs, &mixed, &[]);
    let csv = read(&mixed.join("fundamental.csv"));
    assert_eq!(column(&csv, "lanes"), ["2", "2", "2", "1"]);
    assert_eq!(column(&csv, "lane_usage")[3], "");
    let alone = dir.path().join("alone");
    analyse_batch(&runs.join("d.mcap"), &alone, &[]);
    let one = read(&alone.join("fundamental.csv"));
    assert!(
        one.lines().next().unwrap().ends_with(",security_gap"),
        "{one}"
    );
    assert!(!alone.join("lane_usage.png").exists());
}

/// Lines of `csv` past the header but column `skip`, sorted: jams
/// born in one step may be numbered in another order when the road lane's
/// vehicles are counted from another one.
fn rows_but(csv: &str, skip: usize) -> Vec<String> {
    let mut rows: Vec<String> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [&f[..skip], &f[skip + 1..]].concat().join(",")
        })
        .collect();
    rows.sort();
    rows
}

/// Jams per road lane: without lane changes road lane 0 is the
/// single-lane ring of the run's seed, and its jams are that ring's, jam
/// for jam (their sizes, lifetimes, fronts and outflow); with lane changes
/// every road lane still tracks its jams and the whole road has none.
#[test]
fn a_road_lanes_jams_are_the_single_lane_rings() {
    let dir = tempfile::tempdir().unwrap();
    let base = "--cells 300 --warmup 40 --steps 400 --seed 8";
    let (road, _) = record(
        dir.path(),
        "road",
        &format!("{base} --lanes 2 --lane-change none --vehicles 181"),
    );
    let (single, _) = record(dir.path(), "single", &format!("{base} --vehicles 91"));
    analyse(&road, &dir.path().join("a-road"), &[]);
    analyse(&single, &dir.path().join("a-single"), &[]);
    let lane = dir.path().join("a-road/lane-0");
    let one = dir.path().join("a-single");
    let jams = json(&lane.join("summary.json"))["jams"].clone();
    assert!(jams["long_lived"].as_u64().unwrap() > 5, "{jams}");
    assert!(jams["outflow"].as_f64().unwrap() > 0.0, "{jams}");
    assert_eq!(jams, json(&one.join("summary.json"))["jams"]);
    for f in ["jam-sizes.csv", "jam-lifetimes.csv"] {
        assert_eq!(read(&lane.join(f)), read(&one.join(f)), "{f}");
    }
    assert_eq!(
        rows_but(&read(&lane.join("jams.csv")), 0),
        rows_but(&read(&one.join("jams.csv")), 0)
    );
    assert!(!dir.path().join("a-road/jams.csv").exists());
    // With lane changes: each road lane's jams, outflow within reason.
    let (changing, run) = record(
        dir.path(),
        "changing",
        &format!("{base} --lanes 2 --vehicles 181"),
    );
    assert!(run["lane_changes"]["total"].as_u64().unwrap() > 0);
    analyse(&changing, &dir.path().join("a-changing"), &[]);
    for l in 0..2 {
        let s = json(&dir.path().join(format!("a-changing/lane-{l}/summary.json")));
        let q = s["jams"]["outflow"].as_f64().unwrap();
        assert!(q > 0.0 && q <= 1.0, "{s}");
    }
}

/// An open road of several road lanes: the whole road's and each road
/// lane's averages and the lane changes are the run's own; without lane
/// changes road lane 0 is the single-lane open road of the run's seed,
/// its exits, detectors, histograms, diagram and jams byte for byte.
#[test]
fn an_open_road_of_road_lanes_analyses_as_the_run_and_its_single_lane() {
    let dir = tempfile::tempdir().unwrap();
    let base = "--model stca --p 0.3 --cells 200 --open 0.6:0.4 --warmup 100 --steps 300 --seed 4";
    let (file, run) = record(dir.path(), "sym", &format!("{base} --lanes 2"));
    let out = dir.path().join("sym-out");
    analyse(&file, &out, &[]);
    let s = json(&out.join("summary.json"));
    agrees_with_the_run(&s, &run, "open");
    // Entries and exits: the road lanes' add up to the whole road's, whose
    // rates are per road lane on average.
    let open = &s["open_road"];
    let steps = s["steps"].as_f64().unwrap();
    let (mut entered, mut left) = (0, 0);
    for l in 0..2 {
        let ls = json(&out.join(format!("lane-{l}/summary.json")));
        let o = &ls["open_road"];
        entered += o["entered"].as_u64().unwrap();
        left += o["left"].as_u64().unwrap();
        assert_eq!(s["lane_inflows"][l], o["inflow"]);
        assert_eq!(s["lane_outflows"][l], o["outflow"]);
        assert!(ls["jams"]["count"].as_u64().is_some(), "{ls}");
    }
    assert!(entered > 0 && left > 0);
    assert_eq!(
        (open["entered"].as_u64(), open["left"].as_u64()),
        (Some(entered), Some(left))
    );
    assert_eq!(
        open["inflow"].as_f64().unwrap(),
        entered as f64 / steps / 2.0
    );
    assert_eq!(open["outflow"].as_f64().unwrap(), left as f64 / steps / 2.0);

    let (road, run) = record(
        dir.path(),
        "none",
        &format!("{base} --lanes 2 --lane-change none"),
    );
    assert_eq!(run["lane_changes"]["total"], 0);
    let (single, one_run) = record(dir.path(), "single", base);
    let (lane, one) = lane_0_as_single(
        dir.path(),
        (&road, &single),
        "--detector 10 --detector 199 --detector 100:30 --period 50 --colour speed",
        &["jams.csv", "jam-sizes.csv", "jam-lifetimes.csv"],
    );
    for key in ["density", "flow", "mean_speed", "jams", "space_gap"] {
        assert_eq!(lane[key], one[key], "{key}");
    }
    // The leavers alike; the entrants of the window's first step too,
    // which the road lane counts against the state before the window.
    let (lo, so) = (&lane["open_road"], &one["open_road"]);
    for key in ["left", "outflow", "vehicles_min", "vehicles_max"] {
        assert_eq!(lo[key], so[key], "{key}");
    }
    let (le, se) = (lo["entered"].as_u64(), so["entered"].as_u64());
    assert!(le == se || le == se.map(|e| e + 1), "{lo} {so}");
    assert_eq!(lane["flow"], one_run["flow"]);
    assert!(one["open_road"]["left"].as_u64().unwrap() > 0);
}

/// A batch over recordings of open roads of several road lanes writes the
/// lane columns of the open-road sweep's `phase_diagram.csv` for the same
/// points (each road lane's entries and exits among them), to the last
/// digit.
#[test]
fn a_batch_of_open_multi_lane_recordings_has_the_open_sweeps_lane_columns() {
    let dir = tempfile::tempdir().unwrap();
    let base = "--p 0.3 --lanes 2 --cells 100 --warmup 50 --steps 200";
    let out = dir.path().join("sweep");
    ok(tca()
        .arg("sweep")
        .args(args(&format!(
            "--models stca {base} --alphas 0.3,0.8 --betas 0.6"
        )))
        .args(["--out", out.to_str().unwrap(), "--quiet"]));
    let swept = read(&out.join("phase_diagram.csv"));
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let points = column(&swept, "alpha")
        .into_iter()
        .zip(column(&swept, "seed"))
        .zip(column(&swept, "vehicles"));
    for (row, ((alpha, seed), n)) in points.enumerate() {
        record(
            &runs,
            &format!("r{row}"),
            &format!("--model stca {base} --open {alpha}:0.6 --vehicles {n} --seed {seed}"),
        );
    }
    let batch = dir.path().join("batch");
    analyse_batch(&runs, &batch, &[]);
    let csv = read(&batch.join("fundamental.csv"));
    assert!(
        csv.contains(",p_change,lane_inflows,lane_outflows,lane_densities,"),
        "{csv}"
    );
    for name in LANE_COLUMNS
        .iter()
        .chain(&["lane_inflows", "lane_outflows"])
    {
        assert_eq!(column(&csv, name), column(&swept, name), "{name}");
    }
    assert!(column(&csv, "lane_inflows").iter().all(|q| q.contains(';')));
}
