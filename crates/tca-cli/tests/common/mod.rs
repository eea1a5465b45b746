//! Helpers shared by the command-line tests.

#![allow(dead_code)]

use assert_cmd::Command;
use serde_json::Value;
use std::process::Output;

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

/// Runs `tca ARGS` and checks it was refused with status 2 and one line
/// of stderr that contains REASON; returns that stderr.
pub fn refused(args: &[&str], reason: &str) -> String {
    let out = tca().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(reason), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    err
}

/// One JSON value a line of STDOUT, as `--json` commands print them.
pub fn json_lines(stdout: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}
