//! Helpers shared by the command-line tests.

#![allow(dead_code)]

use assert_cmd::Command;
use serde_json::Value;

/// The `tca` binary under test.
pub fn tca() -> Command {
    Command::cargo_bin("tca").unwrap()
}

/// Runs `tca ARGS` and checks it succeeded, naming its stderr otherwise.
pub fn succeeds(args: &[&str]) -> std::process::Output {
    let out = tca().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The JSON summary `tca run ARGS` prints, after checking it succeeded.
pub fn summary(args: &[&str]) -> Value {
    let out = tca().arg("run").args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}
