//! `tca run --init-from FILE[@STEP]`: the configuration recorded at a step
//! starts the next run exactly, with vehicles added or removed on request.

mod common;

use std::path::Path;

use common::{args, run_into, summary, tca};
use serde_json::Value;

/// The line of step `step` of a `--dump-states` file.
fn dumped_step(path: &Path, step: u64) -> Value {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .find(|l| l["step"] == step)
        .unwrap()
}

/// Step `step` of a `--dump-states` file: (positions, speeds).
fn dumped(path: &Path, step: u64) -> (Vec<u64>, Vec<u64>) {
    let line = dumped_step(path, step);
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

/// `tca run LINE`, recorded into MCAP with its states dumped into DUMP.
fn record_and_dump(line: &str, mcap: &Path, dump: &Path) {
    summary(
        &[
            &args(line)[..],
            &["--out", mcap.to_str().unwrap()],
            &["--dump-states", dump.to_str().unwrap()],
        ]
        .concat(),
    );
}

/// Records run A (K = 300, N = 60, 200 steps) into `dir`; its dump too.
fn record_a(dir: &Path) -> (String, std::path::PathBuf) {
    let mcap = dir.join("a.mcap");
    let dump = dir.join("a.jsonl");
    record_and_dump(
        "--cells 300 --vehicles 60 --warmup 0 --steps 200 --seed 4",
        &mcap,
        &dump,
    );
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
    run_into(
        &format!("--cells 300 --warmup 0 --steps 3 --init-from {at}"),
        &b_mcap,
    );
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

/// Step `step` of a multi-lane `--dump-states` file: positions, speeds
/// and road lanes in identity order.
fn dumped_lanes(path: &Path, step: u64) -> Vec<Vec<u64>> {
    let line = dumped_step(path, step);
    ["x", "v", "lane"]
        .iter()
        .map(|k| {
            line[*k]
                .as_array()
                .unwrap()
                .iter()
                .map(|n| n.as_u64().unwrap())
                .collect()
        })
        .collect()
}

/// A ring of two road lanes starts from a recorded step with its road
/// lanes and identities: vehicle i of the recording is vehicle i of the
/// new run, in its road lane, at its cell and speed; a recording and a
/// run that differ in road lanes, K or N are refused in one line.
#[test]
fn a_multi_lane_recording_starts_a_multi_lane_run() {
    let dir = tempfile::tempdir().unwrap();
    let (mcap, dump) = (dir.path().join("two.mcap"), dir.path().join("two.jsonl"));
    let base = ["--lanes", "2", "--cells", "200", "--warmup", "0"];
    record_and_dump(
        &format!("{} --seed 4 --vehicles 130 --steps 120", base.join(" ")),
        &mcap,
        &dump,
    );
    let at = format!("{}@80", mcap.to_str().unwrap());
    let recorded = dumped_lanes(&dump, 80);
    // Lanes did change by step 80, so identity order is not lane order.
    assert!(recorded[2].windows(2).any(|w| w[0] > w[1]));
    let next = dir.path().join("next.jsonl");
    let mut again = base.to_vec();
    again.extend([
        "--init-from",
        &at,
        "--steps",
        "3",
        "--seed",
        "8",
        "--dump-states",
        next.to_str().unwrap(),
    ]);
    let mut dump_run = vec!["run"];
    dump_run.extend_from_slice(&again);
    common::succeeds(&dump_run);
    assert_eq!(dumped_lanes(&next, 0), recorded);
    // Recorded too, from the same start, and it checks clean.
    let rec = dir.path().join("next.mcap");
    let mut recd = again.clone();
    recd.truncate(recd.len() - 2);
    recd.extend(["--out", rec.to_str().unwrap()]);
    let s = summary(&recd);
    assert_eq!(s["vehicles"], 130);
    assert_eq!(s["init_from"]["step"], 80);
    let check = tca().arg("check").arg(&rec).output().unwrap();
    assert!(check.status.success(), "{check:?}");
    let with = |extra: &[&str]| {
        let mut a = vec!["run", "--cells", "200", "--init-from", &at, "--steps", "1"];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    for (extra, reason) in [
        (
            &["--lanes", "3"][..],
            "--init-from: the recording is a ring of 2 road lanes, the run a ring of 3 road lanes (pass --lanes 2)",
        ),
        (
            &[][..],
            "--init-from: the recording is a ring of 2 road lanes, the run a single-lane ring (pass --lanes 2)",
        ),
        (
            &["--lanes", "2", "--vehicles", "100"][..],
            "--init-from: adding or removing vehicles on several road lanes is not supported; pass --vehicles 130",
        ),
    ] {
        let a = with(extra);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        common::refused(&a, reason);
    }
    common::refused(
        &[
            "run",
            "--lanes",
            "2",
            "--cells",
            "300",
            "--init-from",
            &at,
            "--steps",
            "1",
        ],
        "the recording's ring has K = 200 cells, the run 300",
    );
    // A single-lane recording does not start a run of two road lanes.
    let one = dir.path().join("one.mcap");
    run_into("--cells 200 --vehicles 50 --steps 5", &one);
    common::refused(
        &[
            "run",
            "--lanes",
            "2",
            "--cells",
            "200",
            "--init-from",
            one.to_str().unwrap(),
            "--steps",
            "1",
        ],
        "--init-from: the recording is a single-lane ring, the run a ring of 2 road lanes (pass --lanes 1)",
    );
}
