//! `--length L`: vehicles of several cells through run, record, check,
//! analyse and sweep, and the one-line refusal of a length that does not fit.

mod common;

use common::{analysis, args, csv_rows, refused, summary, tca};

/// Deterministic NaSch with vehicles of 5 cells: q = min(vmax k, 1 - L k);
/// the recording checks clean and the analysis sees space gaps of
/// (K - L N) / N cells, in metres on cells of 7.5 m / L.
#[test]
fn long_vehicles_run_record_check_and_analyse() {
    let (dir, mcap, s) = common::run_in(
        "long.mcap",
        "--model stca --p 0 --length 5 --cells 200 --vehicles 25 --warmup 400 --steps 50",
    );
    // k = 0.125: vmax k = 0.625, 1 - L k = 0.375.
    assert_eq!(s["flow"].as_f64(), Some(0.375), "{s}");
    let check = tca().arg("check").arg(&mcap).output().unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stdout)
    );
    let an = analysis(&mcap, &dir.path().join("a"), &["--from", "401"]);
    assert_eq!(an["flow"].as_f64(), Some(0.375), "{an}");
    assert_eq!(an["space_gap"]["mean"].as_f64(), Some(3.0), "{an}");
    assert_eq!(an["space_headway"]["mean"].as_f64(), Some(8.0), "{an}");
    let l = &an["vehicle_length"];
    assert_eq!(l["cells"], 5);
    assert_eq!(l["cell_metres"].as_f64(), Some(1.5));
    assert_eq!(l["space_gap_mean_m"].as_f64(), Some(4.5));
    // 0.125 vehicles per 1.5 m cell: 83.3 vehicles/km.
    let vpkm = an["density_vpkm"].as_f64().unwrap();
    assert!((vpkm - 0.125 * 1000.0 / 1.5).abs() < 1e-9, "{vpkm}");
}

#[test]
fn a_length_that_does_not_fit_is_refused_naming_the_flag() {
    let err = refused(
        &["run", "--cells", "100", "--vehicles", "30", "--length", "4"],
        "--length must be within [1, 3]",
    );
    assert!(err.contains("L N <= K"), "{err}");
    refused(
        &["run", "--length", "0"],
        "--length must be within [1, 1024]",
    );
    refused(
        &args("bench --cells 1000 --density 0.3 --length 4"),
        "--length must be within [1, 3]",
    );
}

/// A sweep point with `--length` is the same run as `tca run --length`.
#[test]
fn a_sweep_carries_the_length_to_every_point() {
    let (dir, csv) = common::sweep_in(
        "--models vdr --cells 120 --densities 0.1 --length 3 --warmup 20 --steps 40",
    );
    let out = dir.path();
    let s = summary(&args(
        "--cells 120 --vehicles 12 --length 3 --warmup 20 --steps 40",
    ));
    let flow: f64 = csv_rows(&csv)[0][14].parse().unwrap();
    assert_eq!(Some(flow), s["flow"].as_f64(), "{csv}");
    let study = std::fs::read_to_string(out.join("study.toml")).unwrap();
    assert!(study.contains("length = 3"), "{study}");
    let bad = dir.path().join("bad");
    let mut line = args("sweep --cells 120 --densities 0.5 --length 3 --out");
    line.push(bad.to_str().unwrap());
    refused(&line, "length must be within [1, 2]");
    // Without --densities the default range of a length longer than the
    // ring would be empty: the refusal names the length, not that range,
    // also the brake-light model's own L = 5 on a ring of 4 cells.
    for (flags, range) in [
        ("--cells 50 --length 51", "[1, 50]"),
        ("--cells 50 --length 51 --lanes 2", "[1, 50]"),
        ("--cells 4 --models brake-light", "[1, 4]"),
    ] {
        let mut line = args("sweep --warmup 0 --steps 5 --out");
        line.push(bad.to_str().unwrap());
        line.extend(args(flags));
        let err = refused(&line, &format!("length must be within {range}"));
        assert!(!err.contains("densities"), "{err}");
    }
}
