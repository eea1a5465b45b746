//! End to end: record runs with the recorder, analyse the files, and
//! compare with what the recorder measured in-process.

use std::path::Path;

mod common;

use common::{analyse_into, read_json};
use tca_analyse::{BatchOptions, RunOptions, analyse, batch};
use tca_record::{Encoding, Options};
use tca_sim::{Averages, Config, Schedule};

/// Records `config` for `warmup` + `steps` steps into `path`; returns the
/// recorder's in-process averages.
fn record(path: &Path, config: &Config, warmup: u64, steps: u64, encoding: Encoding) -> Averages {
    // Small chunks, so that even a short recording spans several and a
    // cut one keeps whole chunks before the cut.
    let opts = Options {
        encoding,
        chunk_size: 64 << 10,
        ..Options::default()
    };
    common::record(path, config, warmup, steps, &opts)
}

fn normal(vehicles: u64, seed: u64) -> Config {
    Config {
        vehicles,
        seed,
        ..Config::normal_conditions()
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn summary_agrees_with_the_recorders_in_process_averages() {
    let dir = tempfile::tempdir().unwrap();
    for encoding in [Encoding::Protobuf, Encoding::Json] {
        let mcap = dir.path().join(format!("{}.mcap", encoding.name()));
        let avg = record(&mcap, &normal(40, 7), 100, 300, encoding);
        let out = dir.path().join(encoding.name());
        let opts = RunOptions {
            detectors: vec!["0".parse().unwrap(), "150:30".parse().unwrap()],
            ..Default::default()
        };
        let (rep, s) = analyse_into(&mcap, &opts, &out);
        assert_eq!(rep.window, (101, Some(400)));
        assert_eq!(s["steps"], 300);
        assert_eq!(s["vehicles"], 40);
        assert_eq!(s["cells"], 300);
        assert_eq!(s["model"], "vdr");
        assert_eq!(s["warmup"], 100);
        for (key, want) in [
            ("density", avg.means.density),
            ("mean_speed", avg.means.mean_speed),
            ("mean_speed_std", avg.means.mean_speed_std),
            ("flow", avg.means.flow),
            ("flow_std", avg.means.flow_std),
            ("stopped_fraction", avg.means.stopped_fraction),
            ("flow_se", avg.flow_se.unwrap()),
            ("mean_speed_se", avg.mean_speed_se.unwrap()),
        ] {
            let got = s[key].as_f64().unwrap();
            assert!(close(got, want), "{key}: analysed {got}, recorded {want}");
            // And the recorder's own tca.summary, as carried in the file.
            let rec = s["recorded_summary"]["averages"][key].as_f64().unwrap();
            assert!(close(got, rec), "{key}: analysed {got}, tca.summary {rec}");
        }
        // Two independent implementations of the same batch means: 300
        // steps are 18 batches of 16 and an open batch of 12.
        assert_eq!(s["se_method"], avg.se_method());
        assert_eq!(
            s["se_method"],
            "batch means: 18 non-overlapping batches of 16 steps"
        );
        // The histograms cover N x T vehicle-steps; speed mean equals v_s.
        assert_eq!(s["vehicle_steps"], 40 * 300);
        assert!(close(
            s["speed"]["mean"].as_f64().unwrap(),
            avg.means.mean_speed
        ));
        // sum g_s = K - N at every step.
        assert!(close(
            s["space_gap"]["mean"].as_f64().unwrap(),
            260.0 / 40.0
        ));
        // One series row per measured step, plus the header.
        let series = std::fs::read_to_string(out.join("series.csv")).unwrap();
        assert_eq!(series.lines().count(), 301);
        assert!(series.lines().nth(1).unwrap().starts_with("101,"));
        // The space-time diagram: one pixel per cell-step.
        let st = &s["spacetime"];
        assert_eq!(
            (st["width"].as_u64(), st["height"].as_u64()),
            (Some(300), Some(300))
        );
        // Detectors: 300 steps in 60-s periods, two detectors.
        let det = std::fs::read_to_string(out.join("detectors.csv")).unwrap();
        assert_eq!(det.lines().count(), 1 + 2 * 5);
        for f in [
            "hist_speed.png",
            "hist_time_gap.csv",
            "spacetime.png",
            "spacetime_axes.png",
            "order.csv",
        ] {
            assert!(out.join(f).is_file(), "{f}");
        }
    }
}

#[test]
fn windows_and_encodings_give_identical_measurements() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = normal(90, 3);
    let pb = dir.path().join("pb.mcap");
    let js = dir.path().join("js.mcap");
    record(&pb, &cfg, 20, 100, Encoding::Protobuf);
    record(&js, &cfg, 20, 100, Encoding::Json);
    let opts = RunOptions {
        from: Some(0),
        to: Some(50),
        spacetime: None,
        plots: false,
        ..Default::default()
    };
    let a = analyse(&pb, &opts, None).unwrap();
    let b = analyse(&js, &opts, None).unwrap();
    assert_eq!(a.result.global, b.result.global);
    assert_eq!(a.result.global.means.steps, 51);
    assert_eq!(a.result.hist.gap_counts(), b.result.hist.gap_counts());
    assert_eq!(a.summary["time_gap"], b.summary["time_gap"]);
    // Messages before the window are skipped without decoding (protobuf).
    let late = RunOptions {
        from: Some(100),
        ..opts.clone()
    };
    let c = analyse(&pb, &RunOptions { to: None, ..late }, None).unwrap();
    assert_eq!(c.stream.skipped, 100);
    assert_eq!(c.result.global.means.steps, 21);
}

#[test]
fn batch_writes_one_row_per_recording_in_input_order() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let mut expect = Vec::new();
    for (i, n) in [150u64, 30, 90, 60].into_iter().enumerate() {
        let avg = record(
            &runs.join(format!("r{i}.mcap")),
            &normal(n, 1),
            50,
            200,
            Encoding::Protobuf,
        );
        expect.push((n, avg.means.flow));
    }
    // A second parameter set.
    let stca = Config {
        p: Schedule::constant(0.3),
        ..normal(60, 2)
    };
    record(&runs.join("s.mcap"), &stca, 50, 200, Encoding::Protobuf);
    let out = dir.path().join("batch");
    let rep = batch(std::slice::from_ref(&runs), &out, &BatchOptions::default()).unwrap();
    assert_eq!(rep.sets.len(), 2);
    let mut csv = csv::Reader::from_path(out.join("fundamental.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = csv.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 5);
    let head = csv.headers().unwrap().clone();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    for (row, (n, flow)) in rows.iter().zip(&expect) {
        assert_eq!(row[col("vehicles")].parse::<u64>().unwrap(), *n);
        assert!(close(row[col("flow")].parse().unwrap(), *flow));
        assert_eq!(&row[col("set")], "1");
    }
    assert_eq!(&rows[4][col("recording")], "s.mcap");
    assert_eq!(&rows[4][col("set")], "2");
    for f in [
        "fundamental_kq.png",
        "fundamental_kq.svg",
        "fundamental_kv.svg",
        "heatmap_speed_set1.png",
        "heatmap_space_gap_set1.png",
        "heatmap_time_gap_set2.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // Deterministic: a second batch writes the same table.
    let out2 = dir.path().join("batch2");
    batch(&[runs], &out2, &BatchOptions::default()).unwrap();
    assert_eq!(
        std::fs::read(out.join("fundamental.csv")).unwrap(),
        std::fs::read(out2.join("fundamental.csv")).unwrap()
    );
}

#[test]
fn a_recording_cut_short_is_analysed_up_to_its_last_whole_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    record(&full, &normal(40, 5), 0, 2000, Encoding::Protobuf);
    let bytes = std::fs::read(&full).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let opts = RunOptions {
        plots: false,
        ..Default::default()
    };
    let rep = analyse(&cut, &opts, Some(&dir.path().join("out"))).unwrap();
    assert!(rep.stream.truncated);
    let steps = rep.result.global.means.steps;
    assert!(steps > 0 && steps < 2000, "{steps}");
    let s = read_json(dir.path().join("out/summary.json"));
    assert_eq!(s["truncated"], true);
    assert_eq!(s["steps"], steps);
}

/// Recordings written before schema version 2 (open roads) analyse to the
/// same bytes as they did then.
#[test]
fn schema_version_1_recordings_give_the_same_analysis() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/schema-v1");
    let expected = fixtures.join("expected");
    let then = read_json(expected.join("summary.json"));
    let dir = tempfile::tempdir().unwrap();
    for name in ["ring-protobuf", "ring-json"] {
        let out = dir.path().join(name);
        analyse(
            &fixtures.join(format!("{name}.mcap")),
            &RunOptions::default(),
            Some(&out),
        )
        .unwrap();
        for f in std::fs::read_dir(&expected).unwrap() {
            let f = f.unwrap().path();
            if f.extension().is_some_and(|e| e == "csv") {
                let file = f.file_name().unwrap();
                let now = std::fs::read(out.join(file)).unwrap();
                assert!(
                    now == std::fs::read(&f).unwrap(),
                    "{name}: {file:?} differs"
                );
            }
        }
        let now = read_json(out.join("summary.json"));
        for key in [
            "density",
            "mean_speed",
            "mean_speed_std",
            "flow",
            "flow_std",
            "stopped_fraction",
        ] {
            let (a, b) = (now[key].as_f64().unwrap(), then[key].as_f64().unwrap());
            assert!(close(a, b), "{name}: {key} is {a}, was {b}");
        }
        for key in ["speed", "space_gap", "time_gap", "vehicle_steps", "order"] {
            assert_eq!(now[key], then[key], "{name}: {key}");
        }
        assert!(now.get("open_road").is_none());
    }
}

/// An open road: N varies, the averages are over vehicle-steps and equal
/// the simulator's exactly, entries and exits are counted, and a point
/// detector counts the vehicles that drive off the end.
#[test]
fn open_road_analysis_averages_over_vehicle_steps() {
    let config = Config {
        vehicles: 20,
        seed: 3,
        extra: tca_sim::ExtraParams {
            open: Some(tca_sim::OpenRoad {
                alpha: 0.6,
                beta: 0.5,
            }),
            ..Default::default()
        },
        ..Config::normal_conditions()
    };
    let (warmup, steps, k) = (50, 600, 300u32);
    // The independent count: crossings of the boundary before cell c, with
    // vehicles matched by identity between steps.
    let detectors = [1u32, 150, 299];
    let mut ring = config.build().unwrap();
    let (mut crossings, mut entered, mut left, mut led) = ([0u64; 3], 0u64, 0u64, 0u64);
    for t in 1..=warmup + steps {
        let before: std::collections::HashMap<u64, u32> = ring.id_positions().unwrap().collect();
        let front = ring.view().positions.last().copied();
        let next = ring.next_id();
        ring.step();
        if t <= warmup {
            continue;
        }
        entered += ring.next_id() - next;
        left += ring.exited().len() as u64;
        led += (ring.vehicles() as u64).saturating_sub(1);
        for (d, &c) in detectors.iter().enumerate() {
            for (id, x) in ring.id_positions().unwrap() {
                if let Some(&from) = before.get(&id) {
                    crossings[d] += u64::from(from < c && x >= c);
                }
            }
            if !ring.exited().is_empty() {
                crossings[d] += u64::from(front.unwrap() < c);
            }
        }
    }
    assert!(entered > 50 && left > 50, "{entered} in, {left} out");

    let dir = tempfile::tempdir().unwrap();
    for encoding in [Encoding::Protobuf, Encoding::Json] {
        let mcap = dir.path().join(format!("open-{}.mcap", encoding.name()));
        let avg = record(&mcap, &config, warmup, steps, encoding);
        let out = dir.path().join(format!("open-{}", encoding.name()));
        let opts = RunOptions {
            detectors: detectors
                .iter()
                .map(|c| c.to_string().parse().unwrap())
                .collect(),
            period: 1000,
            ..Default::default()
        };
        let (_, s) = analyse_into(&mcap, &opts, &out);
        for (key, want) in [
            ("density", avg.means.density),
            ("mean_speed", avg.means.mean_speed),
            ("flow", avg.means.flow),
            ("stopped_fraction", avg.means.stopped_fraction),
        ] {
            assert_eq!(s[key].as_f64().unwrap(), want, "{key}");
        }
        assert_eq!(s["cells"], k);
        let road = &s["open_road"];
        assert_eq!(
            (road["entered"].as_u64(), road["left"].as_u64()),
            (Some(entered), Some(left))
        );
        assert!(road["vehicles_min"].as_u64() < road["vehicles_max"].as_u64());
        // The front vehicle has no leader and stays out of the histograms.
        assert_eq!(s["vehicle_steps"].as_u64(), Some(led));
        let det = std::fs::read_to_string(out.join("detectors.csv")).unwrap();
        let counts: Vec<u64> = det
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(7).unwrap().parse().unwrap())
            .collect();
        assert_eq!(counts, crossings, "{det}");
    }
}

/// Jams of a real recording: at p0 = 0, p = 1 and k = 0.8 (the paper's
/// region IV) the ring holds compact blocks of stopped vehicles that move
/// upstream at 1 cell/s, each losing one vehicle per step at its head.
#[test]
fn region_iv_jams_move_upstream_at_one_cell_per_second() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("region-iv.mcap");
    let config = Config {
        cells: 1000,
        vehicles: 800,
        p0: Schedule::constant(0.0),
        p: Schedule::constant(1.0),
        seed: 3,
        ..Config::normal_conditions()
    };
    record(&mcap, &config, 500, 300, Encoding::Protobuf);
    let opts = RunOptions {
        plots: false,
        spacetime: None,
        order: None,
        ..Default::default()
    };
    let out = dir.path().join("out");
    let (_, s) = analyse_into(&mcap, &opts, &out);
    let j = &s["jams"];
    assert!(j["count"].as_u64().unwrap() > 10, "{j}");
    for front in ["upstream_front_speed", "downstream_front_speed"] {
        assert_eq!(j[front]["median"], -1.0, "{front}: {j}");
    }
    assert_eq!(j["outflow"], 1.0, "{j}");
    let jams = std::fs::read_to_string(out.join("jams.csv")).unwrap();
    assert!(jams.starts_with(
        "id,first_step,last_step,lifetime,max_size,mean_size,upstream_front_speed,downstream_front_speed,vehicles_out\n"
    ));
    assert!(out.join("jam-sizes.csv").exists() && out.join("jam-lifetimes.csv").exists());
}
