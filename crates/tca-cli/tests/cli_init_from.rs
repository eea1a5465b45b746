//! `tca run --init-from FILE[@STEP]`: the configuration recorded at a step
//! starts the next run exactly, with vehicles added or removed on request.

mod common;

use std::path::Path;

use common::{summary, tca};
use serde_json::Value;

/// Step `step` of a `--dump-states` file: (positions, speeds).
fn dumped(path: &Path, step: u64) -> (Vec<u64>, Vec<u64>) {
    let text = std::fs::read_to_string(path).unwrap();
    let line: Value = text
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .find(|l| l["step"] == step)
        .unwrap();
    let nums = |k: &str| {
        line[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_u64().unwrap())
            .collect()
    };
    (nums("x"), nums("v"))
}

/// Records run A (K = 300, N = 60, 200 steps) into `dir`; its dump too.
fn record_a(dir: &Path) -> (String, std::path::PathBuf) {
    let mcap = dir.join("a.mcap");
    let dump = dir.join("a.jsonl");
    summary(&[
        "--cells",
        "300",
        "--vehicles",
        "60",
        "--warmup",
        "0",
        "--steps",
        "200",
        "--seed",
        "4",
        "--out",
        mcap.to_str().unwrap(),
        "--dump-states",
        dump.to_str().unwrap(),
    ]);
    (mcap.to_str().unwrap().to_string(), dump)
}

/// Step 0 of a run B started with `args`, from its dump.
fn start_of(dir: &Path, name: &str, args: &[&str]) -> ((Vec<u64>, Vec<u64>), Value) {
    let dump = dir.join(format!("{name}.jsonl"));
    let mut all = vec![
        "--cells", "300", "--warmup", "0", "--steps", "5", "--seed", "9",
    ];
    all.extend_from_slice(args);
    let mcap = dir.join(format!("{name}.mcap"));
    all.extend_from_slice(&[
        "--dump-states",
        dump.to_str().unwrap(),
        "--out",
        mcap.to_str().unwrap(),
    ]);
    let s = summary(&all);
    (dumped(&dump, 0), s)
}

#[test]
fn a_recorded_step_restarts_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (a, a_dump) = record_a(dir.path());
    let at = format!("{a}@150");
    let (b, s) = start_of(dir.path(), "b", &["--init-from", &at]);
    assert_eq!(b, dumped(&a_dump, 150));
    assert_eq!(s["vehicles"], 60);
    assert_eq!(s["init_from"]["step"], 150);
    assert_eq!(s["init_from"]["file"], a);
    assert_eq!(s["init_from"]["vehicles"], 60);
    // The same without a recording, through the plain run.
    let plain = summary(&["--cells", "300", "--steps", "10", "--init-from", &at]);
    assert_eq!(
        (
            plain["vehicles"].as_u64(),
            plain["init_from"]["step"].as_u64()
        ),
        (Some(60), Some(150))
    );
    // Without a step: the last one.
    let (last, s) = start_of(dir.path(), "c", &["--init-from", &a]);
    assert_eq!(last, dumped(&a_dump, 200));
    assert_eq!(s["init_from"]["step"], 200);
    // The recording of a restarted run names its source in tca.run.
    let b_mcap = dir.path().join("d.mcap");
    summary(&[
        "--cells",
        "300",
        "--warmup",
        "0",
        "--steps",
        "3",
        "--init-from",
        &at,
        "--out",
        b_mcap.to_str().unwrap(),
    ]);
    let out = dir.path().join("b-analysis");
    tca()
        .args([
            "analyse",
            b_mcap.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--from",
            "0",
        ])
        .assert()
        .success();
    let analysed: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let from: Value = serde_json::from_str(analysed["run"]["init_from"].as_str().unwrap()).unwrap();
    assert_eq!(
        (from["step"].as_u64(), from["vehicles"].as_u64()),
        (Some(150), Some(60))
    );
}

#[test]
fn vehicles_are_added_at_rest_in_gaps_and_removed_evenly() {
    let dir = tempfile::tempdir().unwrap();
    let (a, a_dump) = record_a(dir.path());
    let at = format!("{a}@100");
    let (x0, v0) = dumped(&a_dump, 100);
    // Removing 6 of 60: vehicles (2 j + 1) 60 / 12 = 5, 15, ..., 55.
    let ((x, v), s) = start_of(
        dir.path(),
        "less",
        &["--init-from", &at, "--vehicles", "54"],
    );
    assert_eq!(s["vehicles"], 54);
    let keep = |i: &usize| i % 10 != 5;
    let want_x: Vec<u64> = (0..60).filter(keep).map(|i| x0[i]).collect();
    let want_v: Vec<u64> = (0..60).filter(keep).map(|i| v0[i]).collect();
    assert_eq!((x, v), (want_x, want_v));
    // Adding 10 (density 70 / 300): every old vehicle keeps its cell and
    // speed in the same order, the new ones are at rest in cells that were
    // free, each the middle cell of a gap at least as large as any left.
    let ((x, v), s) = start_of(
        dir.path(),
        "more",
        &["--init-from", &at, "--density", "0.2333333"],
    );
    assert_eq!(s["vehicles"], 70);
    let old: Vec<(u64, u64)> = x
        .iter()
        .copied()
        .zip(v.iter().copied())
        .filter(|p| x0.contains(&p.0))
        .collect();
    assert_eq!(
        old,
        x0.iter()
            .copied()
            .zip(v0.iter().copied())
            .collect::<Vec<_>>()
    );
    let new: Vec<u64> = x.iter().copied().filter(|c| !x0.contains(c)).collect();
    assert_eq!(new.len(), 10);
    for c in &new {
        let i = x.iter().position(|y| y == c).unwrap();
        assert_eq!(v[i], 0, "new vehicle at {c} starts at rest");
    }
    // Ring order with at most one wrap.
    let descents = (0..70).filter(|&i| x[(i + 1) % 70] <= x[i]).count();
    assert_eq!(descents, 1);
}

#[test]
fn bad_sources_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = record_a(dir.path());
    let missing = dir.path().join("none.mcap");
    for (args, want) in [
        (
            vec!["--init-from".to_string(), format!("{a}@999")],
            "has no step 999",
        ),
        (
            vec!["--init-from".into(), missing.to_str().unwrap().into()],
            "--init-from: cannot open",
        ),
        (
            vec![
                "--init-from".into(),
                a.clone(),
                "--cells".into(),
                "400".into(),
            ],
            "K = 300 cells",
        ),
        (
            vec!["--init-from".into(), a.clone(), "--vmax".into(), "1".into()],
            "exceeds --vmax 1",
        ),
        (
            vec![
                "--init-from".into(),
                a.clone(),
                "--open".into(),
                "0.5:0.5".into(),
            ],
            "does not combine with --open",
        ),
    ] {
        let mut all = vec!["run".to_string()];
        if !args.contains(&"--cells".to_string()) {
            all.extend(["--cells".to_string(), "300".to_string()]);
        }
        all.extend(args);
        let out = tca().args(&all).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{all:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(want) && err.trim().lines().count() == 1,
            "{all:?}: {err}"
        );
    }
}
