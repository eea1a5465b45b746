//! Every command fed bad input: each case must end with a one-line reason
//! on stderr and the expected exit status (2 for usage, 1 at run time),
//! never a panic.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use tca_record::testing::one_message_mcap;

fn tca() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin!("tca"))
}

/// Records a short run to `out`, checking that it succeeded.
fn small_recording(out: &Path) {
    let o = tca()
        .args(["run", "--cells", "100", "--density", "0.2", "--warmup", "0"])
        .args(["--steps", "20", "--quiet", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success());
}

/// An MCAP file written by "another tool": no tca channels, no metadata.
fn foreign_mcap(path: &Path) {
    let bytes = one_message_mcap(
        ("demo.Pose", "jsonschema", b"{}"),
        ("/pose", "json"),
        None,
        br#"{"x":1}"#,
    );
    std::fs::write(path, bytes).unwrap();
}

/// A tca-shaped recording whose `tca.run` names schema version 99.
fn future_version(path: &Path) {
    odd_run(
        path,
        BTreeMap::from([("schema_version".to_string(), "99".to_string())]),
    );
}

/// A tca-shaped recording whose `tca.run` is `meta`.
fn odd_run(path: &Path, meta: BTreeMap<String, String>) {
    let bytes = one_message_mcap(
        ("tca.State", "protobuf", b""),
        ("/tca/state", "protobuf"),
        Some(("tca.run", meta)),
        // step 0, cells 10, first position 0, no vehicles.
        &[0x10, 10],
    );
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bad_inputs_give_one_line_reasons_and_the_right_status() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).display().to_string();
    std::fs::write(d("exists.json"), "{}").unwrap();
    std::fs::write(d("exists.mcap"), "x").unwrap();
    std::fs::write(d("empty.mcap"), "").unwrap();
    std::fs::write(
        d("garbage.mcap"),
        "not an mcap file, just text\n".repeat(50),
    )
    .unwrap();
    std::fs::write(d("bad.toml"), "cells = 100\ncolour = \"red\"\n").unwrap();
    foreign_mcap(&dir.path().join("foreign.mcap"));
    future_version(&dir.path().join("future.mcap"));
    // Of this version, but its configuration is not the schema's.
    odd_run(
        &dir.path().join("malformed.mcap"),
        BTreeMap::from([
            ("schema_version".to_string(), "3".to_string()),
            (
                "config".to_string(),
                r#"{"model":"vdr","cells":"ten"}"#.to_string(),
            ),
        ]),
    );
    let good = d("good.mcap");
    small_recording(good.as_ref());
    let cut = d("cut.mcap");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let missing_dir = d("no/such/dir/out.mcap");

    let small = common::args("--cells 100 --density 0.2 --warmup 0 --steps 5");
    let run = |extra: &[&str]| -> Vec<String> {
        let mut v = vec!["run".to_string()];
        v.extend(small.iter().map(|s| s.to_string()));
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let sweep = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "sweep", "--cells", "50", "--warmup", "0", "--steps", "5", "--quiet",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let args = |a: &[&str]| -> Vec<String> { a.iter().map(|s| s.to_string()).collect() };
    let sweep_out = d("sweep-out");
    let cases: Vec<(&str, Vec<String>, i32)> = vec![
        // tca run: parameters
        ("non-numeric cells", run(&["--cells", "abc"]), 2),
        ("negative cells", run(&["--cells", "-5"]), 2),
        ("zero cells", run(&["--cells", "0"]), 2),
        ("density above 1", run(&["--density", "1.5"]), 2),
        ("negative density", run(&["--density", "-0.1"]), 2),
        (
            "N > K",
            args(&["run", "--cells", "10", "--vehicles", "11", "--steps", "5"]),
            2,
        ),
        ("p above 1", run(&["--p", "1.5"]), 2),
        ("negative p0", run(&["--p0", "-0.5"]), 2),
        ("NaN p", run(&["--p", "NaN"]), 2),
        ("vmax 0", run(&["--vmax", "0"]), 2),
        ("non-numeric vmax", run(&["--vmax", "fast"]), 2),
        ("negative steps", run(&["--steps", "-1"]), 2),
        ("non-numeric seed", run(&["--seed", "x"]), 2),
        ("unknown model", run(&["--model", "nope"]), 2),
        ("unknown init", run(&["--init", "bogus"]), 2),
        ("bad ramp", run(&["--p-ramp", "0:x"]), 2),
        ("ramp outside [0, 1]", run(&["--p-ramp", "0:2"]), 2),
        (
            "a flag the model does not use",
            run(&["--model", "fi", "--p0", "0.3"]),
            2,
        ),
        // tca run: outputs
        (
            "existing summary",
            run(&["--summary", &d("exists.json")]),
            2,
        ),
        ("existing recording", run(&["--out", &d("exists.mcap")]), 2),
        (
            "recording in a missing directory",
            run(&["--out", &missing_dir]),
            1,
        ),
        (
            "summary in a missing directory",
            run(&["--summary", &missing_dir]),
            1,
        ),
        (
            "recording on a full disk",
            run(&["--out", "/dev/full", "--force"]),
            1,
        ),
        (
            "summary on a full disk",
            run(&["--summary", "/dev/full", "--force"]),
            1,
        ),
        (
            "zero chunk size",
            run(&["--out", &d("c0.mcap"), "--chunk-size", "0"]),
            2,
        ),
        (
            "bad chunk size",
            run(&["--out", &d("c1.mcap"), "--chunk-size", "12Q"]),
            2,
        ),
        // tca sweep
        (
            "inverted density range",
            sweep(&["--densities", "0.5:0.1:0.1", "--out", &sweep_out]),
            2,
        ),
        (
            "zero density step",
            sweep(&["--densities", "0.1:0.5:0", "--out", &sweep_out]),
            2,
        ),
        (
            "empty density list",
            sweep(&["--densities", "", "--out", &sweep_out]),
            2,
        ),
        (
            "non-numeric densities",
            sweep(&["--densities", "a:b:c", "--out", &sweep_out]),
            2,
        ),
        (
            "density range beyond 1",
            sweep(&["--densities", "0.5:1.5:0.5", "--out", &sweep_out]),
            2,
        ),
        (
            "empty p list",
            sweep(&["--densities", "0.1", "--p", "", "--out", &sweep_out]),
            2,
        ),
        (
            "p list above 1",
            sweep(&["--densities", "0.1", "--p", "0.1,2", "--out", &sweep_out]),
            2,
        ),
        (
            "unknown sweep model",
            sweep(&[
                "--densities",
                "0.1",
                "--models",
                "nope",
                "--out",
                &sweep_out,
            ]),
            2,
        ),
        (
            "missing spec",
            sweep(&["--spec", &d("missing.toml"), "--out", &sweep_out]),
            2,
        ),
        (
            "spec with an unknown field",
            sweep(&["--spec", &d("bad.toml"), "--out", &sweep_out]),
            2,
        ),
        (
            "shard beyond the count",
            sweep(&["--densities", "0.1", "--shard", "3/2", "--out", &sweep_out]),
            2,
        ),
        (
            "non-numeric shard",
            sweep(&["--densities", "0.1", "--shard", "x", "--out", &sweep_out]),
            2,
        ),
        (
            "sweep into a file",
            sweep(&["--densities", "0.1", "--out", &d("exists.json")]),
            2,
        ),
        // tca bench
        (
            "bench: unknown model",
            args(&["bench", "--models", "nope"]),
            2,
        ),
        (
            "bench: non-numeric cells",
            args(&["bench", "--cells", "many"]),
            2,
        ),
        (
            "bench: zero cells",
            args(&["bench", "--cells", "0", "--runs", "1", "--steps", "1"]),
            2,
        ),
        (
            "bench: density above 1",
            args(&["bench", "--density", "2", "--runs", "1"]),
            2,
        ),
        // tca check
        (
            "check: missing file",
            args(&["check", &d("missing.mcap")]),
            2,
        ),
        (
            "check: a directory",
            args(&["check", dir.path().to_str().unwrap()]),
            2,
        ),
        ("check: empty file", args(&["check", &d("empty.mcap")]), 1),
        ("check: not MCAP", args(&["check", &d("garbage.mcap")]), 1),
        (
            "check: another tool's MCAP",
            args(&["check", &d("foreign.mcap")]),
            1,
        ),
        (
            "check: unknown schema version",
            args(&["check", &d("future.mcap")]),
            1,
        ),
        ("check: truncated", args(&["check", &cut]), 1),
        (
            "check: non-numeric cap",
            args(&["check", &good, "--max-problems", "all"]),
            2,
        ),
        // tca recover
        (
            "recover: missing file",
            args(&["recover", &d("missing.mcap"), "--out", &d("r0.mcap")]),
            2,
        ),
        (
            "recover: existing output",
            args(&["recover", &cut, "--out", &d("exists.mcap")]),
            2,
        ),
        (
            "recover: not MCAP",
            args(&["recover", &d("garbage.mcap"), "--out", &d("r1.mcap")]),
            1,
        ),
        (
            "recover: another tool's MCAP",
            args(&["recover", &d("foreign.mcap"), "--out", &d("r2.mcap")]),
            1,
        ),
        (
            "recover: output in a missing directory",
            args(&["recover", &cut, "--out", &missing_dir]),
            1,
        ),
        ("recover: no --out", args(&["recover", &cut]), 2),
        // tca analyse
        (
            "analyse: missing file",
            args(&["analyse", &d("missing.mcap"), "--out", &d("a0")]),
            2,
        ),
        (
            "analyse: not MCAP",
            args(&["analyse", &d("garbage.mcap"), "--out", &d("a1")]),
            1,
        ),
        (
            "analyse: another tool's MCAP",
            args(&["analyse", &d("foreign.mcap"), "--out", &d("a2")]),
            1,
        ),
        (
            "analyse: unknown schema version",
            args(&["analyse", &d("future.mcap"), "--out", &d("a3")]),
            1,
        ),
        (
            "analyse: malformed tca.run",
            args(&["analyse", &d("malformed.mcap"), "--out", &d("a4")]),
            1,
        ),
        (
            "check: malformed tca.run",
            args(&["check", &d("malformed.mcap")]),
            1,
        ),
        (
            "run: --init-from a recording of an unknown schema version",
            run(&["--init-from", &d("future.mcap")]),
            1,
        ),
        (
            "run: --init-from a recording with a malformed tca.run",
            run(&["--init-from", &d("malformed.mcap")]),
            1,
        ),
        (
            "run: --resume a file that is not MCAP",
            args(&["run", "--resume", &d("garbage.mcap")]),
            1,
        ),
        (
            "run: --resume an empty file",
            args(&["run", "--resume", &d("empty.mcap")]),
            1,
        ),
        (
            "run: --resume another tool's MCAP",
            args(&["run", "--resume", &d("foreign.mcap")]),
            1,
        ),
        (
            "run: --resume a recording with a malformed tca.run",
            args(&["run", "--resume", &d("malformed.mcap")]),
            1,
        ),
    ];
    let mut failures = Vec::new();
    for (what, argv, want) in &cases {
        let o = tca().args(argv).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let first = err.lines().next().unwrap_or("");
        let ok = o.status.code() == Some(*want)
            && err.trim_end().lines().count() == 1
            && first.starts_with("error: ")
            && first.len() > "error: ".len()
            && !err.contains("panicked");
        if !ok {
            failures.push(format!(
                "{what}: status {:?} (want {want}), stderr: {err}",
                o.status.code()
            ));
        }
    }
    // Nothing half-written is left behind by the failed recover and run.
    for name in ["r1.mcap", "r2.mcap"] {
        assert!(!dir.path().join(name).exists(), "{name} was left behind");
    }
    assert!(
        failures.is_empty(),
        "{} of {} bad inputs mishandled:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    println!("{} bad inputs tried", cases.len());
}

#[test]
fn recover_on_a_full_disk_fails_cleanly() {
    let (_dir, good) = common::temp("good.mcap");
    small_recording(&good);
    // The copy is written under a temporary name next to --out, then
    // renamed: /dev cannot hold it, so the write or the rename fails.
    let o = tca()
        .arg("recover")
        .arg(&good)
        .args(["--out", "/dev/full", "--force"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    // Written in place: the device is still a device.
    assert!(!std::fs::metadata("/dev/full").unwrap().is_file());
}

#[test]
fn whole_values_beyond_32_bits_are_reported_as_given() {
    // These flags are narrowed to 32 bits after parsing; the error must
    // still quote what the user typed, not the saturated 4294967295.
    let huge = "99999999999";
    let run = ["run", "--steps", "1", "--quiet"];
    for (flag, before) in [
        ("--length", &run[..]),
        ("--lanes", &run[..]),
        ("--ell-plus", &["run", "--steps", "1", "--lanes", "2"][..]),
        ("--ell-o-back", &["run", "--steps", "1", "--lanes", "2"][..]),
        ("--length", &["bench", "--runs", "1"][..]),
    ] {
        let o = tca().args(before).args([flag, huge]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert_eq!(err.lines().count(), 1, "{flag}: {err}");
        assert!(
            err.starts_with(&format!("error: {flag} must be within"))
                && err.trim_end().ends_with(&format!("got {huge}")),
            "{flag}: {err}"
        );
    }
}
