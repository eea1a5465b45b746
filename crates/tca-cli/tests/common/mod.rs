//! Helpers shared by the command-line tests.

#![allow(dead_code)]

use assert_cmd::Command;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

/// The `tca` binary under test.
pub fn tca() -> Command {
    Command::cargo_bin("tca").unwrap()
}

/// Runs CMD and checks it succeeded, naming the command and its stderr
/// otherwise.
pub fn ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Checks that the finished run OUT succeeded, naming its stderr otherwise.
pub fn succeeded(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `tca ARGS` and checks it succeeded, naming its stderr otherwise.
pub fn succeeds(args: &[&str]) -> Output {
    ok(tca().args(args))
}

/// The JSON summary `tca run ARGS` prints, after checking it succeeded.
pub fn summary(args: &[&str]) -> Value {
    serde_json::from_slice(&ok(tca().arg("run").args(args)).stdout).unwrap()
}

/// The JSON summary of `tca run LINE --out OUT` (the flags as one
/// string, see [`args`]), after checking it succeeded.
pub fn run_into(line: &str, out: &Path) -> Value {
    summary(&[&args(line)[..], &["--out", out.to_str().unwrap()]].concat())
}

/// Runs `tca run LINE` (see [`run_into`]) into the recording NAME of a
/// fresh temporary folder: the folder (removed when dropped), the
/// recording's path and the run's JSON summary.
pub fn run_in(name: &str, line: &str) -> (tempfile::TempDir, PathBuf, Value) {
    let (dir, recording) = temp(name);
    let summary = run_into(line, &recording);
    (dir, recording, summary)
}

/// Runs `tca analyse EXTRA --out OUT RECORDING`, checks it succeeded and
/// returns the `summary.json` it wrote.
pub fn analysis(recording: &Path, out: &Path, extra: &[&str]) -> Value {
    ok(tca()
        .arg("analyse")
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg(recording));
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// Runs `tca ARGS` and checks it failed with status CODE, one line of
/// stderr and nothing on stdout; returns that stderr.
pub fn fails_with(args: &[&str], code: i32) -> String {
    let out = tca().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(out.stdout.is_empty(), "{args:?} printed to stdout");
    err
}

/// Runs `tca ARGS` and checks it was refused with status 2 and one line
/// of stderr that contains REASON; returns that stderr.
pub fn refused(args: &[&str], reason: &str) -> String {
    let err = fails_with(args, 2);
    assert!(err.contains(reason), "{args:?}: {err}");
    err
}

/// Runs `tca sweep ARGS` into the folder DIR (quiet, forced), checks it
/// succeeded and returns its `fundamental.csv`.
pub fn sweep(dir: &Path, args: &[&str]) -> String {
    ok(tca()
        .arg("sweep")
        .args(args)
        .args(["--out", dir.to_str().unwrap(), "--quiet", "--force"]));
    std::fs::read_to_string(dir.join("fundamental.csv")).unwrap()
}

/// Runs `tca analyse --batch INPUT --out OUT EXTRA` and checks it
/// succeeded.
pub fn analyse_batch(input: &Path, out: &Path, extra: &[&str]) {
    ok(tca()
        .args(["analyse", "--batch"])
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(extra));
}

/// The rows of CSV below its header, each split into its fields.
pub fn csv_rows(csv: &str) -> Vec<Vec<&str>> {
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect()
}

/// The words of a command line written as one string (no word has a
/// space), so a test's flags read as a user types them.
pub fn args(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// Writes TEXT as the spec file NAME in DIR and returns its path.
pub fn spec_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let spec = dir.join(name);
    std::fs::write(&spec, text).unwrap();
    spec
}

/// One JSON value a line of STDOUT, as `--json` commands print them.
pub fn json_lines(stdout: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Starts a `tca run --out OUT EXTRA` that would take hours to end, and
/// returns it with the partial file it writes (`.NAME.partial-PID`) once
/// that holds more than MIN_BYTES: the tests watch the file grow, not the
/// clock.
pub fn endless_run(out: &Path, extra: &[&str], min_bytes: u64) -> (Child, PathBuf) {
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin!("tca"))
        .args([
            "run",
            "--cells",
            "20000",
            "--density",
            "0.2",
            "--warmup",
            "0",
        ])
        .args(["--steps", "100000000", "--quiet", "--chunk-size", "64K"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let name = out.file_name().unwrap().to_str().unwrap();
    let partial = out.with_file_name(format!(".{name}.partial-{}", child.id()));
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended by itself: {status}");
        }
        if std::fs::metadata(&partial).is_ok_and(|m| m.len() > min_bytes) {
            return (child, partial);
        }
        std::thread::yield_now();
    }
}

/// A fresh temporary folder and the path NAME inside it; the folder is
/// removed when the returned guard is dropped.
pub fn temp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    (dir, path)
}

/// Runs `tca sweep LINE` (the flags as one string, see [`args`]) into a
/// fresh temporary folder and returns that folder with its
/// `fundamental.csv`.
pub fn sweep_in(line: &str) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let csv = sweep(dir.path(), &args(line));
    (dir, csv)
}

/// Writes TEXT as the spec file NAME in a fresh temporary folder and
/// returns that folder with the file's path.
pub fn spec_in(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec_file(dir.path(), name, text);
    (dir, spec)
}
