//! Parameters through the model catalogue: errors name the flag the user
//! typed, absent values are never stand-ins, conflicting flags are refused,
//! and every catalogue name and alias is accepted where models are named.

mod common;

use common::{succeeds, summary, tca};

/// Runs `tca ARGS`, expects status 2 and a one-line error containing
/// `reason` and none of `not`.
fn refused(line: &str, reason: &str, not: &[&str]) {
    let args = common::args(line);
    let err = common::refused(&args, reason);
    for n in not {
        assert!(!err.contains(n), "{args:?} names {n}: {err}");
    }
}

#[test]
fn range_errors_name_the_flag_that_gave_the_value() {
    refused(
        "run --open 1.5:0.5",
        "--open: alpha must be within [0, 1], got 1.5",
        &["--alpha"],
    );
    refused(
        "run --open 0.5:-1",
        "--open: beta must be within [0, 1], got -1",
        &["--beta"],
    );
    refused(
        "run --p-ramp 0:2",
        "--p-ramp: p must be within [0, 1], got 2",
        &["--p must"],
    );
    refused(
        "run --p0-ramp=-1:0.5",
        "--p0-ramp: p0 must be within [0, 1], got -1",
        &["--p0 must"],
    );
    refused(
        "run --p-ramp 0:1:50:10",
        "--p-ramp: the ramp must end after it starts, got steps 50..10",
        &[],
    );
    refused("run --p 1.5", "--p must be within [0, 1], got 1.5", &[]);
    refused(
        "run --model toca --h 65",
        "--h must be within [0, 64], got 65",
        &[],
    );
    refused(
        "run --out never.mcap --open 2:0.5",
        "--open: alpha must be within [0, 1], got 2",
        &["--alpha"],
    );
    assert!(!std::path::Path::new("never.mcap").exists());
}

#[test]
fn not_a_number_is_refused_by_run_and_sweep_alike() {
    let (dir, out) = common::temp("s");
    let out = out.to_str().unwrap();
    refused("run --p0 NaN", "--p0 must be within [0, 1], got NaN", &[]);
    refused(
        &format!("sweep --p0 NaN --p 0.2 --out {out}"),
        "p0 must be within [0, 1], got NaN",
        &[],
    );
    // Also when no model of the study takes the parameter.
    refused(
        &format!("sweep --models stca --p0 NaN --out {out}"),
        "p0 must be within [0, 1], got NaN",
        &[],
    );
    refused(
        &format!("sweep --models toca --p nan --out {out}"),
        "p must be within [0, 1], got NaN",
        &[],
    );
    assert!(!dir.path().join("s").exists());
}

#[test]
fn a_value_and_a_ramp_of_the_same_probability_are_refused() {
    refused(
        "run --p-ramp 0:1 --p 0.3",
        "--p and --p-ramp both set p: give one of them",
        &[],
    );
    refused(
        "run --p0 0.3 --p0-ramp 0:1",
        "--p0 and --p0-ramp both set p0: give one of them",
        &[],
    );
}

#[test]
fn every_catalogue_name_and_alias_runs_the_same_model() {
    for (alias, name) in [
        ("nagel-schreckenberg", "stca"),
        ("fukui-ishibashi", "fi"),
        ("time-oriented", "toca"),
        ("benjamin-johnson-hui", "bjh"),
        ("emmerich", "emmerich-rank"),
    ] {
        let args = ["--cells", "100", "--steps", "50", "--warmup", "0"];
        let a = summary(&[&["--model", alias][..], &args].concat());
        let b = summary(&[&["--model", name][..], &args].concat());
        assert_eq!(a, b, "{alias}");
        assert_eq!(a["model"], name, "the catalogue name is written");
    }
    let help = String::from_utf8_lossy(&succeeds(&["run", "--help"]).stdout).into_owned();
    for m in ["vdr", "stca", "emmerich-rank", "also: nagel-schreckenberg"] {
        assert!(help.contains(m), "run --help lacks {m}");
    }
    let help = String::from_utf8_lossy(&succeeds(&["sweep", "--help"]).stdout).into_owned();
    assert!(
        help.contains("t2-modified"),
        "sweep --help lacks the models"
    );
    // A clap error (its layout is clap's), with the catalogue's names.
    let out = tca().args(["run", "--model", "bogus"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown model 'bogus' (expected one of vdr, stca,"),
        "{err}"
    );
}

#[test]
fn sweep_and_spec_files_take_aliases() {
    let (dir, spec) = common::spec_in(
        "s.toml",
        "models = [\"nagel-schreckenberg\"]\ncells = 50\ndensities = \"0.2\"\nsteps = 20\nwarmup = 0\n",
    );
    let csv = common::sweep(&dir.path().join("out"), &["--spec", spec.to_str().unwrap()]);
    assert!(csv.lines().nth(1).unwrap().starts_with("stca,"), "{csv}");
}
