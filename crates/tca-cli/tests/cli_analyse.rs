//! `tca analyse` end to end through the binary: outputs, and one-line
//! errors with the right exit status.

mod common;

use common::tca;

#[test]
fn records_then_analyses_one_run_and_a_batch() {
    let (dir, runs) = common::temp("runs");
    std::fs::create_dir(&runs).unwrap();
    for n in [30, 60] {
        let file = runs.join(format!("n{n}.mcap"));
        tca()
            .args([
                "run",
                "--cells",
                "300",
                "--vehicles",
                &n.to_string(),
                "--warmup",
                "50",
            ])
            .args(["--steps", "120", "--quiet", "--out"])
            .arg(&file)
            .assert()
            .success();
    }
    let out = dir.path().join("one");
    tca()
        .arg("analyse")
        .arg(runs.join("n30.mcap"))
        .args(common::args(
            "--detector 10 --detector 100:20 --period 30 --out",
        ))
        .arg(&out)
        .assert()
        .success();
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["steps"], 120);
    assert_eq!(s["vehicles"], 30);
    // 120 steps in 30-s periods for two detectors, plus the header.
    let det = std::fs::read_to_string(out.join("detectors.csv")).unwrap();
    assert_eq!(det.lines().count(), 1 + 2 * 4);
    let batch = dir.path().join("batch");
    common::analyse_batch(&runs, &batch, &[]);
    let fd = std::fs::read_to_string(batch.join("fundamental.csv")).unwrap();
    assert_eq!(fd.lines().count(), 3);
    assert!(batch.join("heatmap_time_gap.png").is_file());
}

fn one_line_failure(args: &[&str], code: i32) {
    let out = tca().args(args).output().unwrap();
    assert_eq!(out.status.code(), Some(code), "{args:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // clap's usage errors too.
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

#[test]
fn errors_are_one_line_with_a_status() {
    let (dir, bad) = common::temp("bad.mcap");
    std::fs::write(&bad, b"not a recording").unwrap();
    let out = dir.path().join("o");
    let (bad, out) = (bad.to_str().unwrap(), out.to_str().unwrap());
    one_line_failure(&["analyse", bad, "--out", out], 1);
    one_line_failure(&["analyse", "/nonexistent/x.mcap", "--out", out], 2);
    one_line_failure(
        &["analyse", bad, "--out", out, "--from", "9", "--to", "3"],
        2,
    );
    one_line_failure(&["analyse", bad, "--out", out, "--cells", "5"], 2);
    one_line_failure(&["analyse", bad, "--out", out, "--detector", "3:0"], 2);
    one_line_failure(&["analyse", "--batch", "/nonexistent-dir", "--out", out], 2);
}

/// A recording of `tca run ARGS` in a fresh folder, and an output folder
/// beside it (not made): the folder (removed when dropped) and both paths.
fn recorded(args: &str) -> (tempfile::TempDir, String, String) {
    let (dir, rec, _) = common::run_in("r.mcap", args);
    let out = dir.path().join("o");
    let (rec, out) = (
        rec.to_str().unwrap().to_owned(),
        out.to_str().unwrap().to_owned(),
    );
    (dir, rec, out)
}

/// `--shard` and `--merge` split a batch: given with one recording they are
/// refused, not ignored (the recording would be analysed whole); and
/// `--detector`, which a batch does not use, is refused with `--batch`.
#[test]
fn shard_and_merge_without_batch_are_refused() {
    let (_dir, rec, out) = recorded("--cells 100 --vehicles 20 --warmup 0 --steps 10");
    let (rec, out) = (rec.as_str(), out.as_str());
    common::refused(
        &["analyse", rec, "--shard", "0/2", "--out", out],
        "--shard needs --batch",
    );
    common::refused(
        &["analyse", rec, "--merge", "2", "--out", out],
        "--merge needs --batch",
    );
    assert!(!std::path::Path::new(out).exists());
    // A batch has no detectors: one asked for is refused, not ignored.
    let runs = std::path::Path::new(rec)
        .parent()
        .unwrap()
        .to_str()
        .unwrap();
    common::refused(
        &["analyse", "--batch", runs, "--detector", "5", "--out", out],
        "--detector is for one recording",
    );
    assert!(!std::path::Path::new(out).exists());
}

/// A `--cells` range or `--detector` the recording's road does not hold is
/// a value out of range: bad usage (status 2), found from the first state
/// before anything is measured, and named for the road it does not fit.
#[test]
fn cell_ranges_and_detectors_off_the_road_are_bad_usage() {
    let (dir, open) = common::temp("open.mcap");
    let ring = dir.path().join("ring.mcap");
    let lanes = dir.path().join("lanes.mcap");
    let base = "--cells 30 --vehicles 5 --warmup 5 --steps 20 --quiet";
    common::run_into(&format!("{base} --open 0.3:0.8"), &open);
    common::run_into(base, &ring);
    common::run_into(&format!("{base} --lanes 2"), &lanes);
    let out = dir.path().join("o");
    let (out, open, ring, lanes) = (
        out.to_str().unwrap(),
        open.to_str().unwrap(),
        ring.to_str().unwrap(),
        lanes.to_str().unwrap(),
    );
    for (rec, flag, value, reason) in [
        (
            open,
            "--cells",
            "29:10",
            "runs past the end of the open road of 30 cells",
        ),
        (
            open,
            "--cells",
            "30:1",
            "does not fit the open road of 30 cells",
        ),
        (ring, "--cells", "30:1", "does not fit the ring of 30 cells"),
        (ring, "--cells", "0:31", "does not fit the ring of 30 cells"),
        (
            lanes,
            "--cells",
            "0:31",
            "does not fit the ring of 30 cells",
        ),
        (
            ring,
            "--detector",
            "30",
            "cell outside the ring of 30 cells",
        ),
        (
            ring,
            "--detector",
            "0:31",
            "wider than the ring of 30 cells",
        ),
        (
            open,
            "--detector",
            "30",
            "cell outside the open road of 30 cells",
        ),
        (
            open,
            "--detector",
            "25:10",
            "runs past the end of the open road",
        ),
        (
            lanes,
            "--detector",
            "30",
            "cell outside the ring of 30 cells",
        ),
    ] {
        common::refused(&["analyse", rec, "--out", out, flag, value], reason);
        assert!(!std::path::Path::new(out).exists(), "{flag} {value}");
    }
}

/// A run of no measured steps (`--steps 0`) gives an empty default window:
/// the recording holds nothing to analyse (status 1), not a window the user
/// asked for; an empty window asked for stays bad usage.
#[test]
fn a_run_of_no_measured_steps_is_not_bad_usage() {
    let (_dir, rec, out) = recorded("--cells 100 --vehicles 20 --warmup 5 --steps 0");
    let (rec, out) = (rec.as_str(), out.as_str());
    let err = common::fails_with(&["analyse", rec, "--out", out], 1);
    assert!(
        err.contains("measured no steps (T = 0, warm-up 5)"),
        "{err}"
    );
    assert!(!err.contains("--from 6"), "{err}");
    common::refused(
        &["analyse", rec, "--from", "4", "--to", "2", "--out", out],
        "--to 2 is before --from 4",
    );
    common::refused(
        &["analyse", rec, "--from", "9", "--out", out],
        "window --from 9 --to 5 is empty",
    );
    // The warm-up itself can still be analysed.
    let s = common::analysis(rec.as_ref(), out.as_ref(), &["--from", "0"]);
    assert_eq!(s["steps"], 6);
}
