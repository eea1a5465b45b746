//! `tca analyse --batch` sharded: shards then a merge write exactly the
//! bytes of a local batch; an incomplete merge is refused with the missing
//! shards named; complete shards are skipped; the Slurm scripts of a dry run.

mod common;

use common::tca;

use std::collections::BTreeMap;
use std::path::Path;

use assert_cmd::Command;

fn record(file: &Path, args: &[&str]) {
    tca()
        .args(["run", "--cells", "150", "--warmup", "30", "--steps", "150"])
        .args(args)
        .args(["--quiet", "--out"])
        .arg(file)
        .assert()
        .success();
}

/// DIR/runs holding one recording `nN.mcap` of N vehicles for each N.
fn runs_of(dir: &Path, vehicles: &[u32]) -> std::path::PathBuf {
    let runs = dir.join("runs");
    std::fs::create_dir(&runs).unwrap();
    for n in vehicles {
        record(
            &runs.join(format!("n{n}.mcap")),
            &["--vehicles", &n.to_string()],
        );
    }
    runs
}

/// Every file under `dir` but the partial results, by relative path.
fn outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            out.insert(
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            );
        }
    }
    out
}

fn batch(runs: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = tca();
    c.args(["analyse", "--batch"])
        .arg(runs)
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

#[test]
fn shards_merge_into_the_bytes_of_a_local_batch() {
    let (dir, runs) = common::temp("runs");
    std::fs::create_dir(&runs).unwrap();
    // Two parameter sets; N = 45 twice (two seeds), so a heat-map column
    // adds histograms that come from different shards.
    for (name, args) in [
        ("a15.mcap", &["--vehicles", "15"][..]),
        ("a30.mcap", &["--vehicles", "30"]),
        ("a45.mcap", &["--vehicles", "45"]),
        ("a45s2.mcap", &["--vehicles", "45", "--seed", "2"]),
        ("a60.mcap", &["--vehicles", "60"]),
        ("a90.mcap", &["--vehicles", "90"]),
        ("b30.mcap", &["--vehicles", "30", "--p", "0.3"]),
        ("b75.mcap", &["--vehicles", "75", "--p", "0.3"]),
    ] {
        record(&runs.join(name), args);
    }

    let local = dir.path().join("local");
    batch(&runs, &local, &["--time-class", "0.25"])
        .assert()
        .success();
    let expected = outputs(&local);
    for f in [
        "fundamental.csv",
        "fundamental_kq.png",
        "fundamental_kq.svg",
        "fundamental_kv.png",
        "fundamental_kv.svg",
        "heatmap_speed_set1.png",
        "heatmap_space_gap_set2.png",
        "heatmap_time_gap_set1.png",
    ] {
        assert!(expected.contains_key(f), "{f} missing from {expected:?}");
    }
    assert_eq!(
        String::from_utf8_lossy(&expected["fundamental.csv"])
            .lines()
            .count(),
        9
    );

    let sharded = dir.path().join("sharded");
    for i in [2, 0, 1] {
        batch(&runs, &sharded, &["--shard", &format!("{i}/3")])
            .assert()
            .success();
    }
    // The time class is an output option: the shards need not know it.
    batch(&runs, &sharded, &["--merge", "3", "--time-class", "0.25"])
        .assert()
        .success();
    let got = outputs(&sharded);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        expected.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &expected {
        assert!(got[name] == *bytes, "{name} differs from the local batch");
    }
    assert_eq!(
        std::fs::read_dir(sharded.join("partials")).unwrap().count(),
        3
    );

    // A complete shard is not analysed again.
    let rerun = batch(&runs, &sharded, &["--shard", "1/3"])
        .output()
        .unwrap();
    assert!(rerun.status.success());
    assert!(String::from_utf8_lossy(&rerun.stderr).contains("already complete"));

    // A re-recorded file is another batch: its old partials do not count.
    record(&runs.join("b75.mcap"), &["--vehicles", "75", "--force"]);
    let stale = batch(&runs, &sharded, &["--merge", "3"]).output().unwrap();
    assert_eq!(stale.status.code(), Some(1));
    let err = String::from_utf8_lossy(&stale.stderr);
    assert!(err.contains("3 of 3 shards missing"), "{err}");
    assert!(err.contains("another batch"), "{err}");
}

#[test]
fn an_incomplete_merge_is_refused_with_the_missing_shards_named() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs_of(dir.path(), &[20, 40, 60, 80, 100]);
    let out = dir.path().join("out");
    for i in [0, 2] {
        batch(&runs, &out, &["--shard", &format!("{i}/4")])
            .assert()
            .success();
    }
    let merged = batch(&runs, &out, &["--merge", "4"]).output().unwrap();
    assert_eq!(merged.status.code(), Some(1));
    let err = String::from_utf8(merged.stderr).unwrap();
    assert!(err.contains("2 of 4 shards missing (shards 1, 3)"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!out.join("fundamental.csv").exists());

    // The missing ones alone complete it.
    for i in [1, 3] {
        batch(&runs, &out, &["--shard", &format!("{i}/4")])
            .assert()
            .success();
    }
    batch(&runs, &out, &["--merge", "4"]).assert().success();
    let csv = std::fs::read_to_string(out.join("fundamental.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6);
}

#[test]
fn the_slurm_engine_prints_an_array_and_a_dependent_merge() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs_of(dir.path(), &[20, 40, 60]);
    let out = dir.path().join("out");
    let dry = batch(
        &runs,
        &out,
        &common::args("--from 40 --engine slurm --shards 2 --array-limit 1 --partition short --mem 1G --sbatch-arg=--qos=low --tca-bin tca --dry-run"),
    )
    .output()
    .unwrap();
    common::succeeded(&dry);
    let text = String::from_utf8(dry.stdout).unwrap();
    let runs_abs = std::path::absolute(&runs).unwrap();
    for want in [
        "#SBATCH --job-name=tca-analyse\n",
        "#SBATCH --job-name=tca-analyse-merge\n",
        "#SBATCH --partition=short\n",
        "#SBATCH --mem=1G\n",
        "#SBATCH --qos=low\n",
        &format!("tca analyse --batch {} ", runs_abs.display()),
        " --from 40 --time-class 0.5 --gap-rows 11 --time-max 10 --shard \"$SLURM_ARRAY_TASK_ID/2\"\n",
        " --merge 2\n",
        "--array=0-1%1 ",
        "--dependency=afterok:$ARRAY_JOB ",
        "3 recordings in 2 shards",
    ] {
        assert!(text.contains(want), "{want:?} not in\n{text}");
    }
    assert!(!out.exists(), "a dry run writes nothing");

    // Slurm options without --batch are refused.
    tca()
        .args(["analyse", "--engine", "slurm", "--out"])
        .arg(&out)
        .arg(runs.join("n20.mcap"))
        .assert()
        .code(2);
}

/// A damaged recording and a file that is no recording at all, among good
/// ones: the batch analyses the rest, lists both in `skipped.csv` with
/// their reasons, names them on stderr and exits 1. Sharded, the merge
/// writes the same bytes.
#[test]
fn unreadable_recordings_are_skipped_listed_and_fail_the_batch() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs_of(dir.path(), &[20, 40, 60]);
    let good = std::fs::read(runs.join("n40.mcap")).unwrap();
    std::fs::write(runs.join("n30-cut.mcap"), &good[..good.len() / 4]).unwrap();
    std::fs::write(runs.join("notes.mcap"), b"not a recording\n").unwrap();

    let local = dir.path().join("local");
    let run = batch(&runs, &local, &[]).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 4, "{err}");
    assert!(lines[0].starts_with("analysed 3 recordings"), "{err}");
    assert!(
        lines[1].starts_with("skipped ") && lines[1].contains("n30-cut.mcap: "),
        "{err}"
    );
    assert!(
        lines[2].contains("notes.mcap: not a readable MCAP recording"),
        "{err}"
    );
    assert!(
        lines[3].contains("2 of 5 recordings could not be analysed")
            && lines[3].contains("skipped.csv")
            && lines[3].contains("the other 3"),
        "{err}"
    );
    let expected = outputs(&local);
    let fd = String::from_utf8_lossy(&expected["fundamental.csv"]).into_owned();
    let names: Vec<&str> = fd
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(names, ["n20.mcap", "n40.mcap", "n60.mcap"]);
    let skipped = String::from_utf8_lossy(&expected["skipped.csv"]).into_owned();
    let rows: Vec<&str> = skipped.lines().collect();
    assert_eq!(rows.len(), 3, "{skipped}");
    assert_eq!(rows[0], "recording,reason");
    assert!(
        rows[1].contains("n30-cut.mcap") && rows[2].contains("notes.mcap"),
        "{skipped}"
    );

    let sharded = dir.path().join("sharded");
    for i in 0..2 {
        batch(&runs, &sharded, &["--shard", &format!("{i}/2")])
            .assert()
            .success();
    }
    let merged = batch(&runs, &sharded, &["--merge", "2"]).output().unwrap();
    assert_eq!(merged.status.code(), Some(1));
    let got = outputs(&sharded);
    assert_eq!(got, expected);

    // Once the bad files are gone, the next batch replaces the list.
    std::fs::remove_file(runs.join("n30-cut.mcap")).unwrap();
    std::fs::remove_file(runs.join("notes.mcap")).unwrap();
    batch(&runs, &local, &["--force"]).assert().success();
    assert!(!local.join("skipped.csv").exists());
}
