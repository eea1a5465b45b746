//! The output discipline of every command (README, "Output files"): no
//! file is replaced without --force, or by an incomplete one; a killed run
//! leaves the old file and its own recoverable partial; symlinks are
//! replaced, never written through; two writers of one name cannot both
//! succeed; an analysis replaces its outputs as a set; a resumed sweep
//! keeps only recordings of the same study point; nothing with a control
//! character reaches a Slurm script.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command as StdCommand, Stdio};

use common::{ok, succeeded, tca};

const SMALL: [&str; 8] = [
    "--cells",
    "200",
    "--density",
    "0.2",
    "--warmup",
    "10",
    "--steps",
    "40",
];

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A small finished recording at `path`.
fn record(path: &Path, extra: &[&str]) {
    let mut args = vec!["run"];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(&["--quiet", "--out", s(path)]);
    args.extend_from_slice(extra);
    common::succeeds(&args);
}

/// The one-line error of a command expected to fail with `code`.
fn fails(cmd: &mut assert_cmd::Command, code: i32) -> String {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    err
}

/// Files in `dir` whose names start with `.` and contain `partial`.
fn partials(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && n.contains("partial"))
        .collect();
    v.sort();
    v
}

/// A run that would take hours, writing `out` with --force; returns once
/// its partial file holds data.
fn long_run(out: &Path) -> (Child, PathBuf) {
    common::endless_run(out, &["--force"], 256 << 10)
}

#[test]
fn a_failed_or_killed_forced_run_leaves_the_old_recording_untouched() {
    let (dir, good) = common::temp("good.mcap");
    record(&good, &[]);
    let before = std::fs::read(&good).unwrap();

    // A run refused at start (an invalid option) leaves no file at all.
    let err = fails(
        tca()
            .arg("run")
            .args(SMALL)
            .args(["--spacetime-rows", "0", "--force", "--out", s(&good)]),
        2,
    );
    assert!(!err.contains("partial"), "{err}");
    assert_eq!(std::fs::read(&good).unwrap(), before);
    assert_eq!(partials(dir.path()), Vec::<String>::new());

    // Killed part way: the old file is intact, the partial is recoverable.
    let (mut child, partial) = long_run(&good);
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(std::fs::read(&good).unwrap(), before);
    let fixed = dir.path().join("fixed.mcap");
    ok(tca().args(["recover", s(&partial), "--out", s(&fixed)]));
    tca().args(["check", s(&fixed)]).assert().success();

    // Interrupted (SIGTERM): finished and marked interrupted, but it does
    // not replace the complete recording.
    let (child, partial) = long_run(&good);
    let pid = child.id().to_string();
    StdCommand::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&good).unwrap(), before);
    let json = tca()
        .args(["check", "--json", s(&partial)])
        .output()
        .unwrap();
    let report: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(report["interrupted"], true, "{report}");
}

#[test]
fn two_writers_of_one_name_cannot_both_succeed() {
    let (_dir, same) = common::temp("same.mcap");
    let (mut first, _) = long_run(&same);
    // A second writer is refused for the summary as for the recording.
    for output in ["--out", "--summary"] {
        let err = fails(
            tca()
                .arg("run")
                .args(SMALL)
                .args(["--force", output, s(&same)]),
            1,
        );
        assert!(err.contains("another tca process"), "{output}: {err}");
    }
    first.kill().unwrap();
    first.wait().unwrap();
    // The lock dies with its holder: the next writer goes ahead.
    record(&same, &["--force"]);
    tca().args(["check", s(&same)]).assert().success();
}

#[test]
fn symlinks_are_replaced_never_written_through() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let src = d("src.mcap");
    record(&src, &[]);
    let cases: Vec<(&str, Vec<String>)> = vec![
        ("run --out", vec!["run".into()]),
        ("run --summary", vec!["run".into()]),
        ("run --dump-states", vec!["run".into()]),
        ("recover --out", vec!["recover".into(), s(&src).into()]),
    ];
    for (i, (what, head)) in cases.iter().enumerate() {
        let target = d(&format!("target{i}"));
        let link = d(&format!("link{i}"));
        std::fs::write(&target, b"precious").unwrap();
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let flag = what.split(' ').nth(1).unwrap();
        let mut args: Vec<String> = head.clone();
        if head[0] == "run" {
            args.extend(SMALL.iter().map(|a| a.to_string()));
            if flag != "--out" {
                // --summary and --dump-states alone, or beside a recording.
                args.extend(["--quiet".into()]);
            }
        }
        args.extend([flag.to_string(), s(&link).to_string()]);
        let err = fails(tca().args(&args), 2);
        assert!(err.contains("already exists"), "{what}: {err}");
        args.push("--force".into());
        let out = tca().args(&args).output().unwrap();
        assert!(
            out.status.success(),
            "{what}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(std::fs::read(&target).unwrap(), b"precious", "{what}");
        let meta = std::fs::symlink_metadata(&link).unwrap();
        assert!(meta.file_type().is_file(), "{what}: the link is replaced");
    }
    // A dangling link counts as existing too.
    std::os::unix::fs::symlink(d("nowhere"), d("dangling")).unwrap();
    fails(
        tca()
            .arg("run")
            .args(SMALL)
            .args(["--out", s(&d("dangling"))]),
        2,
    );
    assert!(!d("nowhere").exists());
    // Inside an analysis folder: the link is replaced, its target kept.
    let out_dir = d("ana");
    std::fs::create_dir(&out_dir).unwrap();
    std::fs::write(d("target-json"), b"precious").unwrap();
    std::os::unix::fs::symlink(d("target-json"), out_dir.join("summary.json")).unwrap();
    fails(tca().args(["analyse", s(&src), "--out", s(&out_dir)]), 2);
    tca()
        .args(["analyse", s(&src), "--force", "--out", s(&out_dir)])
        .assert()
        .success();
    assert_eq!(std::fs::read(d("target-json")).unwrap(), b"precious");
    assert!(
        std::fs::symlink_metadata(out_dir.join("summary.json"))
            .unwrap()
            .file_type()
            .is_file()
    );
}

#[test]
fn an_analysis_replaces_its_outputs_as_a_set() {
    let (dir, run) = common::temp("run.mcap");
    record(&run, &[]);
    let out = dir.path().join("out");
    tca()
        .args(["analyse", s(&run), "--detector", "50", "--out", s(&out)])
        .assert()
        .success();
    assert!(out.join("detectors.csv").exists());
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    let summary = std::fs::read(out.join("summary.json")).unwrap();

    let err = fails(tca().args(["analyse", s(&run), "--out", s(&out)]), 2);
    assert!(err.contains("--force"), "{err}");
    // A failing analysis (not a recording) leaves the old set whole.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not a recording").unwrap();
    fails(
        tca().args(["analyse", s(&bad), "--force", "--out", s(&out)]),
        1,
    );
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), summary);
    assert!(out.join("detectors.csv").exists());
    // ... and a failing first analysis leaves no folder.
    let never = dir.path().join("never");
    fails(tca().args(["analyse", s(&bad), "--out", s(&never)]), 1);
    assert!(!never.exists());
    // Replaced: the earlier analysis's detectors.csv goes, the user's file stays.
    tca()
        .args(["analyse", s(&run), "--force", "--out", s(&out)])
        .assert()
        .success();
    assert!(!out.join("detectors.csv").exists());
    assert!(out.join("summary.json").exists());
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
    let left: Vec<String> = partials(&out);
    assert!(left.is_empty(), "{left:?}");

    // The batch analysis and the sweep outputs follow the same rule.
    let fd = dir.path().join("fd");
    tca()
        .args(["analyse", "--batch", s(&run), "--out", s(&fd)])
        .assert()
        .success();
    fails(
        tca().args(["analyse", "--batch", s(&run), "--out", s(&fd)]),
        2,
    );
    let sw = dir.path().join("sw");
    let sweep = |extra: &[&str]| {
        tca()
            .args(["sweep", "--cells", "100", "--densities", "0.1:0.2:0.1"])
            .args(["--warmup", "5", "--steps", "10", "--quiet", "--out", s(&sw)])
            .args(extra)
            .output()
            .unwrap()
    };
    assert!(sweep(&[]).status.success());
    assert_eq!(sweep(&[]).status.code(), Some(2));
    assert!(sweep(&["--force"]).status.success());
}

#[test]
fn a_resumed_sweep_keeps_only_recordings_of_the_same_point() {
    let (dir, runs) = common::temp("runs");
    // A sweep into OUT recording into `runs`; `sweep` forces its outputs.
    let sweep_to = |out: &str, steps: &str, extra: &[&str]| {
        tca()
            .args(["sweep", "--cells", "100", "--densities", "0.1:0.2:0.1"])
            .args(["--warmup", "5", "--steps", steps, "--quiet"])
            .args(["--out", s(&dir.path().join(out)), "--record", s(&runs)])
            .args(extra)
            .output()
            .unwrap()
    };
    let sweep =
        |steps: &str, extra: &[&str]| sweep_to("out", steps, &[&["--force"], extra].concat());
    succeeded(&sweep("10", &[]));
    let names: Vec<String> = {
        let mut v: Vec<String> = std::fs::read_dir(&runs)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names.len(), 2, "{names:?}");

    // The same study: both kept.
    let again = sweep("10", &[]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("keeping 2 complete recordings"));

    // Other steps: refused without --force-ing the recordings ... the sweep
    // already passes --force for its outputs, so the check names the files.
    let other = sweep_to("out2", "12", &[]);
    assert_eq!(other.status.code(), Some(2));
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(
        err.contains("made with steps = 10, this sweep has 12"),
        "{err}"
    );
    assert!(err.contains(&names[0]), "{err}");

    // A truncated file at a final name is not a finished recording.
    let first_run = runs.join(&names[0]);
    let bytes = std::fs::read(&first_run).unwrap();
    std::fs::write(&first_run, &bytes[..bytes.len() / 2]).unwrap();
    let other = sweep_to("out3", "10", &[]);
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("cut short"));

    // A partial of a dead process is removed on resume; --force records
    // the mismatching points again, and they then match.
    let dead = runs.join(format!(".{}.partial-4294967294", names[1]));
    std::fs::write(&dead, b"half").unwrap();
    let stale_lock = runs.join(format!(".{}.lock", names[0]));
    std::fs::write(&stale_lock, b"").unwrap();
    let redo = sweep("12", &[]);
    succeeded(&redo);
    let err = String::from_utf8_lossy(&redo.stderr);
    assert!(err.contains("recording again 2 points"), "{err}");
    assert!(err.contains("removed 1 partial"), "{err}");
    assert!(!dead.exists());
    let again = sweep("12", &[]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("keeping 2 complete recordings"));
    assert!(!stale_lock.exists());
    let hidden: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}

#[test]
fn control_characters_never_reach_a_slurm_script() {
    let (dir, out) = common::temp("out");
    let payload = "x\ntouch pwned";
    let flags = [
        "--partition",
        "--time",
        "--mem",
        "--account",
        "--sbatch-arg",
    ];
    let rec = dir.path().join("r.mcap");
    record(&rec, &[]);
    for flag in flags {
        for kind in ["sweep", "analyse"] {
            let mut cmd = tca();
            if kind == "sweep" {
                cmd.args(["sweep", "--densities", "0.1:0.2:0.1"]);
            } else {
                cmd.args(["analyse", "--batch", s(&rec)]);
            }
            cmd.args(["--engine", "slurm", "--dry-run", "--tca-bin", "tca"])
                .args(["--out", s(&out)])
                .arg(format!("{flag}={payload}"));
            let err = fails(&mut cmd, 2);
            assert!(
                err.contains(flag) && err.contains("control character"),
                "{err}"
            );
        }
    }
    // In paths: --out, the recordings, --tca-bin.
    let bad_out = dir.path().join("o\nut");
    let err = fails(
        tca()
            .args(["sweep", "--densities", "0.1:0.2:0.1", "--engine", "slurm"])
            .args(["--dry-run", "--tca-bin", "tca", "--out", s(&bad_out)]),
        2,
    );
    assert!(err.contains("--out"), "{err}");
    let err = fails(
        tca()
            .args(["analyse", "--batch", s(&rec), "--engine", "slurm"])
            .args(["--dry-run", "--tca-bin", "tca", "--out", s(&bad_out)]),
        2,
    );
    assert!(err.contains("--out"), "{err}");
    let bad_rec = dir.path().join("r\n.mcap");
    std::fs::copy(&rec, &bad_rec).unwrap();
    let err = fails(
        tca()
            .args(["analyse", "--batch", s(&bad_rec), "--engine", "slurm"])
            .args(["--dry-run", "--tca-bin", "tca", "--out", s(&out)]),
        2,
    );
    assert!(err.contains("recording path"), "{err}");
    let err = fails(
        tca()
            .args(["sweep", "--densities", "0.1:0.2:0.1", "--engine", "slurm"])
            .args(["--dry-run", "--tca-bin", "t\rca", "--out", s(&out)]),
        2,
    );
    assert!(err.contains("--tca-bin"), "{err}");
    assert!(!dir.path().join("pwned").exists());
    assert!(!bad_out.exists());
}

#[test]
fn io_errors_name_the_final_file_once() {
    let (dir, nodir) = common::temp("nodir");
    for (flag, name) in [
        ("--out", "x.mcap"),
        ("--summary", "s.json"),
        ("--dump-states", "d.jsonl"),
    ] {
        let target = nodir.join(name);
        let err = fails(tca().arg("run").args(SMALL).args([flag, s(&target)]), 1);
        assert!(err.contains("does not exist"), "{flag}: {err}");
        assert!(
            err.contains(name) && !err.contains("partial"),
            "{flag}: {err}"
        );
        assert_eq!(err.matches("os error").count(), 0, "{flag}: {err}");
    }
    let src = dir.path().join("src.mcap");
    record(&src, &[]);
    let err = fails(
        tca().args(["recover", s(&src), "--out", s(&nodir.join("f.mcap"))]),
        1,
    );
    assert!(err.contains("does not exist"), "{err}");
    // A full disk: the file and the reason, once.
    for flag in ["--out", "--summary"] {
        let err = fails(
            tca()
                .arg("run")
                .args(SMALL)
                .args(["--quiet", "--force", flag, "/dev/full"]),
            1,
        );
        assert!(err.contains("/dev/full"), "{flag}: {err}");
        assert_eq!(err.matches("No space left").count(), 1, "{flag}: {err}");
    }
    let err = fails(
        tca().args(["recover", s(&src), "--force", "--out", "/dev/full"]),
        1,
    );
    assert_eq!(err.matches("No space left").count(), 1, "{err}");
    // A pipe nobody reads: an error, not a wait for ever.
    let fifo = dir.path().join("fifo");
    assert!(
        StdCommand::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    for flag in ["--out", "--summary"] {
        let err = fails(
            tca()
                .arg("run")
                .args(SMALL)
                .args(["--quiet", "--force", flag, s(&fifo)]),
            1,
        );
        assert!(err.contains("a pipe with no reader"), "{flag}: {err}");
    }
    // Two outputs of one run under one name.
    let one = dir.path().join("one");
    let err = fails(
        tca()
            .arg("run")
            .args(SMALL)
            .args(["--summary", s(&one), "--dump-states", s(&one)]),
        2,
    );
    assert!(err.contains("different files"), "{err}");
    // A folder where a file is wanted.
    let err = fails(
        tca()
            .arg("run")
            .args(SMALL)
            .args(["--force", "--out", s(dir.path())]),
        2,
    );
    assert!(err.contains("is a folder"), "{err}");
}

#[test]
fn a_run_that_dies_of_memory_leaves_the_old_file_and_no_final_name() {
    let (dir, big) = common::temp("big.mcap");
    std::fs::write(&big, b"precious").unwrap();
    // 2^31 cells need more memory than the cap allows, however the run
    // fails (an abort or an error); the old file is kept either way.
    let starved = |force: &str, out: &Path| {
        StdCommand::new("sh")
            .arg("-c")
            .arg(r#"ulimit -v 1000000; exec "$0" run --cells 2147483648 --density 0.5 --quiet $1 --out "$2""#)
            .arg(assert_cmd::cargo::cargo_bin!("tca"))
            .arg(force)
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .unwrap()
    };
    assert!(!starved("--force", &big).success());
    assert_eq!(std::fs::read(&big).unwrap(), b"precious");
    let fresh = dir.path().join("fresh.mcap");
    assert!(!starved("", &fresh).success());
    assert!(!fresh.exists(), "nothing under the final name");
}
