//! The `tca run --out` contract: what is written, what is refused, and the
//! exit statuses. (Reading recordings back is tested in tca-record and, with
//! independent readers, by tools/ci-interop.sh.)

mod common;

use common::tca;

use serde_json::Value;

const SMALL: &[&str] = &[
    "run",
    "--cells",
    "200",
    "--density",
    "0.3",
    "--warmup",
    "5",
    "--steps",
    "40",
    "--quiet",
];

#[test]
fn a_recording_is_an_mcap_file_and_the_summary_is_still_printed() {
    let (_dir, out) = common::temp("run.mcap");
    let o = tca().args(SMALL).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["steps"], 40);
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    assert_eq!(&bytes[bytes.len() - 8..], b"\x89MCAP0\r\n");
    // Same run, same averages, with or without the recorder.
    let plain: Value = serde_json::from_slice(&tca().args(SMALL).output().unwrap().stdout).unwrap();
    assert_eq!(plain["flow"], s["flow"]);
    assert_eq!(plain["mean_speed"], s["mean_speed"]);
}

#[test]
fn an_existing_file_is_kept_unless_forced() {
    let (_dir, out) = common::temp("run.mcap");
    std::fs::write(&out, b"precious").unwrap();
    let o = tca().args(SMALL).arg("--out").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert_eq!(std::fs::read(&out).unwrap(), b"precious");

    tca()
        .args(SMALL)
        .arg("--out")
        .arg(&out)
        .arg("--force")
        .assert()
        .success();
    assert_eq!(&std::fs::read(&out).unwrap()[..8], b"\x89MCAP0\r\n");
}

#[test]
fn bad_recording_flags_are_usage_errors() {
    let (_dir, out) = common::temp("run.mcap");
    let out = out.to_str().unwrap();
    for args in [
        &["--out", out, "--chunk-size", "0"][..],
        &["--out", out, "--chunk-size", "12Q"],
        &["--out", out, "--encoding", "xml"],
        &["--out", out, "--compression", "gzip"],
        &["--out", out, "--spacetime-rows", "0"],
        &["--ring-every", "3"],
        &["--out", out, "--summary", out],
    ] {
        let o = tca().args(SMALL).args(args).output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            !std::path::Path::new(out).exists(),
            "{args:?} left a file behind"
        );
    }
}

#[test]
fn an_unwritable_output_is_a_runtime_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = tca()
        .args(SMALL)
        .arg("--out")
        .arg(dir.path().join("missing/run.mcap"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: ") && err.contains("run.mcap"),
        "{err}"
    );
}

#[test]
fn dump_states_writes_one_line_per_step_from_step_zero() {
    let (_dir, dump) = common::temp("states.jsonl");
    tca()
        .args(SMALL)
        .arg("--dump-states")
        .arg(&dump)
        .assert()
        .success();
    let text = std::fs::read_to_string(&dump).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 46);
    for (t, l) in lines.iter().enumerate() {
        assert_eq!(l["step"], t);
        assert_eq!(l["x"].as_array().unwrap().len(), 60);
        assert_eq!(l["v"].as_array().unwrap().len(), 60);
    }
}
