//! `tca sweep`: grids, spec files, determinism and errors.

mod common;

use common::{args, csv_rows, ok, sweep, tca};

#[test]
fn grid_rows_come_in_grid_order_and_match_single_runs() {
    let (_dir, csv) = common::sweep_in(
        "--cells 1000 --p0 0 --p 0,1 --densities 0.2:0.5:0.3 --warmup 1000 --steps 2000",
    );
    let rows = csv_rows(&csv);
    assert_eq!(rows.len(), 4);
    // p fastest after density: (p=0,k=.2) (p=0,k=.5) (p=1,k=.2) (p=1,k=.5).
    assert_eq!((rows[0][6], rows[0][2]), ("0", "200"));
    assert_eq!((rows[1][6], rows[1][2]), ("0", "500"));
    assert_eq!((rows[2][6], rows[2][2]), ("1", "200"));
    // The paper's plateaus for p0 = 0, p = 1: 1 cell/s at k = 0.2, 0.5 at k = 0.5.
    assert_eq!(rows[2][12], "1");
    assert_eq!(rows[3][12], "0.5");
    // A sweep point is the same run as `tca run` with the same parameters.
    let out = tca()
        .args(args(
            "run --cells 1000 --vehicles 500 --p0 0 --p 0 --warmup 1000 --steps 2000",
        ))
        .output()
        .unwrap();
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        rows[1][14].parse::<f64>().unwrap(),
        s["flow"].as_f64().unwrap()
    );
}

#[test]
fn thread_count_does_not_change_the_results() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let args = args("--densities 0.05:0.95:0.1 --seeds 1,2 --steps 300");
    let one = sweep(a.path(), &[&args[..], &["--threads", "1"]].concat());
    let two = sweep(b.path(), &[&args[..], &["--threads", "2"]].concat());
    assert_eq!(one, two);
    assert_eq!(one.lines().count(), 1 + 10 * 2);
}

#[test]
fn a_spec_file_runs_and_flags_override_it() {
    let (dir, spec) = common::spec_in(
        "study.toml",
        "models = [\"stca\"]\ncells = 200\ndensities = \"0.1,0.2\"\np = [0.25]\nsteps = 100\n",
    );
    let out = dir.path().join("out");
    let csv = sweep(&out, &["--spec", spec.to_str().unwrap(), "--seeds", "3"]);
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2);
    assert!(
        rows[0].starts_with("stca,200,20,0.1,5,0.25,0.25,random,zero,3,500,100,"),
        "{}",
        rows[0]
    );
    // The study is written back and reruns to the same result.
    let again = sweep(
        &dir.path().join("again"),
        &["--spec", out.join("study.toml").to_str().unwrap()],
    );
    assert_eq!(csv, again);
}

#[test]
fn bad_sweeps_name_the_problem() {
    let (dir, spec) = common::temp("bad.toml");
    std::fs::write(&spec, "cells = 100\nstepz = 5\n").unwrap();
    let typed = dir.path().join("typed.toml");
    std::fs::write(&typed, "cells = \"many\"\n").unwrap();
    let (spec, typed) = (spec.to_str().unwrap(), typed.to_str().unwrap());
    let cases: &[(&[&str], &str)] = &[
        (&["--densities", "0.5:0.1:0.1"], "inverted"),
        (&["--densities", "0.1:0.5:0"], "step must be positive"),
        (&["--densities", "0.1:x:0.1"], "'x' is not a number"),
        (&["--densities", "1.5"], "--density must be within [0, 1]"),
        (&["--p", "2"], "p must be within [0, 1], got 2"),
        (&["--vmax", "0"], "vmax must be within [1, 255], got 0"),
        (&["--models", "vdr,nope"], "unknown model 'nope'"),
        (&["--spec", spec], "unknown field `stepz`"),
        (&["--spec", typed], "field `cells` (line 1)"),
        (&["--spec", "/nonexistent.toml"], "cannot read spec"),
    ];
    for (args, reason) in cases {
        let out = tca()
            .arg("sweep")
            .args(*args)
            .args(["--out", dir.path().join("o").to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        // The reason is on the first line (clap may add a hint below it).
        let first = err.lines().next().unwrap_or_default();
        assert!(first.contains(reason), "{args:?}: {err}");
    }
}

#[test]
fn shards_merge_into_exactly_the_local_result() {
    let dir = tempfile::tempdir().unwrap();
    let study = args("--cells 150 --densities 0.1:0.9:0.1 --p 0.1,0.6 --steps 200");
    let local = sweep(&dir.path().join("local"), &study);
    let sharded = dir.path().join("sharded");
    let out = sharded.to_str().unwrap();
    let run = |extra: &[&str]| {
        tca()
            .arg("sweep")
            .args(&study)
            .args(["--out", out, "--quiet"])
            .args(extra)
            .output()
            .unwrap()
    };
    // Merging before every shard is done is refused, naming the missing ones.
    assert!(run(&["--shard", "0/3"]).status.success());
    let early = run(&["--merge", "3"]);
    assert_eq!(early.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&early.stderr).contains("2 of 3 shards missing (shards 1, 2)"));
    assert!(run(&["--shard", "2/3"]).status.success());
    assert!(run(&["--shard", "1/3"]).status.success());
    // A rerun shard is skipped.
    let again = run(&["--shard", "1/3"]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("already complete"));
    assert!(run(&["--merge", "3"]).status.success());
    assert_eq!(
        std::fs::read_to_string(sharded.join("fundamental.csv")).unwrap(),
        local
    );
    // Partials of another study never mix in: a different study sees none.
    let other = tca()
        .arg("sweep")
        .args(&study)
        .args(["--seeds", "9", "--out", out, "--merge", "3", "--force"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&other.stderr).contains("3 of 3 shards missing"));
}

#[test]
fn slurm_dry_run_prints_the_array_and_the_dependent_merge() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(tca()
        .args(args(
            "sweep --densities 0.1:0.5:0.1 --engine slurm --shards 3 --array-limit 2",
        ))
        .args(args(
            "--partition short --time 00:10:00 --mem 1G --account traffic",
        ))
        .args(["--sbatch-arg=--qos=low", "--dry-run", "--tca-bin", "tca"])
        .args(["--out", dir.path().to_str().unwrap()]));
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "#SBATCH --partition=short",
        "#SBATCH --time=00:10:00",
        "#SBATCH --mem=1G",
        "#SBATCH --account=traffic",
        "#SBATCH --qos=low",
        "--shard \"$SLURM_ARRAY_TASK_ID/3\"",
        "--merge 3",
        "sbatch --parsable --array=0-2%2",
        "--dependency=afterok:$ARRAY_JOB",
        "5 points in 3 shards",
    ] {
        assert!(text.contains(needle), "missing {needle} in\n{text}");
    }
    // A dry run submits and writes nothing.
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
}

#[test]
fn record_mode_writes_one_finished_recording_per_point_and_keeps_them() {
    let (dir, runs) = common::temp("runs");
    let args = args("--cells 100 --densities 0.1,0.5 --steps 50 --warmup 10");
    let rec = ["--record", runs.to_str().unwrap()];
    let first = sweep(&dir.path().join("a"), &[&args[..], &rec[..]].concat());
    let mut names: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "vdr_K100_vmax5_p0-0.5_p-0.01_random-zero_seed1_N010.mcap",
            "vdr_K100_vmax5_p0-0.5_p-0.01_random-zero_seed1_N050.mcap"
        ]
    );
    let bytes = std::fs::read(runs.join(&names[0])).unwrap();
    // A finished MCAP file ends with the magic after its footer.
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    assert_eq!(&bytes[bytes.len() - 8..], b"\x89MCAP0\r\n");
    // A rerun keeps existing recordings and gives the same results.
    let before = std::fs::metadata(runs.join(&names[0]))
        .unwrap()
        .modified()
        .unwrap();
    let second = sweep(&dir.path().join("b"), &[&args[..], &rec[..]].concat());
    assert_eq!(first, second);
    assert_eq!(
        std::fs::metadata(runs.join(&names[0]))
            .unwrap()
            .modified()
            .unwrap(),
        before
    );
    // Results do not depend on whether points are recorded.
    assert_eq!(first, sweep(&dir.path().join("c"), &args));
}

#[test]
fn every_model_sweeps_and_unused_parameters_do_not_multiply_points() {
    let (_dir, csv) = common::sweep_in(
        "--models vdr,fi,toca,bjh,tasep,emmerich-rank,t2,t2-modified --cells 200 --densities 0.1,0.5 --p 0 --p0 0 --ps 0.2,0.4 --pac 0.9 --steps 100",
    );
    let rows = csv_rows(&csv);
    let count = |m: &str| rows.iter().filter(|r| r[0] == m).count();
    // Two p_s values multiply only the models that have p_s.
    for (model, n) in [
        ("vdr", 2),
        ("fi", 2),
        ("toca", 2),
        ("bjh", 4),
        ("t2-modified", 4),
        ("tasep", 2),
    ] {
        assert_eq!(count(model), n, "{model}");
    }
    // Deterministic Fukui-Ishibashi: q = min(vmax k, 1 - k).
    let fi: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == "fi").collect();
    assert_eq!(fi[0][14], "0.5");
    assert_eq!(fi[1][14], "0.5");
    // A model's own parameters are in their columns, empty elsewhere.
    let bjh = rows.iter().find(|r| r[0] == "bjh").unwrap();
    assert_eq!(bjh[17], "0.2");
    let toca = rows.iter().find(|r| r[0] == "toca").unwrap();
    assert_eq!((toca[17], toca[18], toca[20]), ("", "0.9", "1.12"));
}

/// `--seeds` with two or more seeds pools each point over them into
/// `pooled.csv`: mean and Student's t 95 % interval of the per-seed values.
#[test]
fn replicates_pool_into_means_and_intervals() {
    let (dir, csv) =
        common::sweep_in("--cells 200 --densities 0.1,0.3 --seeds 1,2,3 --warmup 100 --steps 400");
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let pooled = std::fs::read_to_string(dir.path().join("pooled.csv")).unwrap();
    let mut lines = pooled.lines();
    assert_eq!(
        lines.next().unwrap(),
        "model,cells,vehicles,density,vmax,p0,p,init,init_speed,warmup,steps,ps,pac,pdc,h,length,pb,horizon,security_gap,seeds,flow_mean,flow_ci95,mean_speed_mean,mean_speed_ci95"
    );
    let pooled: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(pooled.len(), 2);
    for (p, n) in pooled.iter().zip(["20", "60"]) {
        assert_eq!(p[2], n);
        assert_eq!((p[15].as_str(), p[19].as_str()), ("1", "3"));
        for (col, mean_at) in [(14, 20), (12, 22)] {
            let x: Vec<f64> = rows
                .iter()
                .filter(|r| r[2] == n)
                .map(|r| r[col].parse().unwrap())
                .collect();
            assert_eq!(x.len(), 3);
            let m = x.iter().sum::<f64>() / 3.0;
            let sd = (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / 2.0).sqrt();
            // t(0.975, 2 degrees of freedom) = 4.303.
            let ci = 4.303 * sd / 3f64.sqrt();
            let (got_m, got_ci): (f64, f64) =
                (p[mean_at].parse().unwrap(), p[mean_at + 1].parse().unwrap());
            assert!(
                (got_m - m).abs() < 1e-12 && (got_ci - ci).abs() < 1e-9 * ci.max(1.0),
                "{p:?}"
            );
            assert!(ci > 0.0);
        }
    }
    // One seed: no pooled.csv.
    let single = tempfile::tempdir().unwrap();
    sweep(
        single.path(),
        &["--cells", "200", "--densities", "0.1", "--steps", "100"],
    );
    assert!(!single.path().join("pooled.csv").exists());
}

/// A value listed twice in any list is one point, as in --alphas: the same
/// seed twice would pool one run as two replicates (an interval of zero),
/// and two points of one name cannot both be recorded.
#[test]
fn a_value_listed_twice_is_one_point() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let out = dir.path().join("out");
    let csv = sweep(
        &out,
        &[
            &args("--cells 50 --densities 0.1 --warmup 0 --steps 20 --seeds 1,2,1 --p 0.1,0.1")[..],
            &args("--models vdr,vdr --vmax 5,5 --init random,random --record")[..],
            &[rec.to_str().unwrap()],
        ]
        .concat(),
    );
    let seeds: Vec<&str> = csv_rows(&csv).iter().map(|r| r[9]).collect();
    assert_eq!(seeds, ["1", "2"], "{csv}");
    let pooled = std::fs::read_to_string(out.join("pooled.csv")).unwrap();
    let rows = csv_rows(&pooled);
    assert_eq!(rows.len(), 1, "{pooled}");
    assert_eq!(rows[0][19], "2", "{pooled}");
    assert_eq!(std::fs::read_dir(&rec).unwrap().count(), 2);
    // One seed listed twice is one seed: no pooled.csv.
    let again = dir.path().join("again");
    sweep(
        &again,
        &args("--cells 50 --densities 0.1 --warmup 0 --steps 20 --seeds 3,3"),
    );
    assert!(!again.join("pooled.csv").exists());
}

/// A sweep that names no vmax, L, p or p0 runs each model as `tca run`
/// does without them: the brake-light model on its published lattice, KKW
/// and HS with their own noise; and `study.toml` says so.
#[test]
fn a_sweep_runs_each_model_with_its_own_defaults() {
    let (dir, csv) = common::sweep_in(
        "--models brake-light,kkw,hs --cells 200 --densities 0.1 --warmup 30 --steps 60",
    );
    let out = dir.path();
    let rows = csv_rows(&csv);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let runs = [
        ("brake-light", "20", "0.5", "0.1", "5"),
        ("kkw", "5", "0.425", "0.04", "1"),
        ("hs", "5", "0.001", "0.001", "1"),
    ];
    for (row, (model, vmax, p0, p, length)) in rows.iter().zip(runs) {
        let got = (
            row[0],
            row[col("vmax")],
            row[col("p0")],
            row[col("p")],
            row[col("length")],
        );
        assert_eq!(got, (model, vmax, p0, p, length), "{csv}");
        // The same run as `tca run --model M` with N = 20 and no more.
        let line = format!("--model {model} --cells 200 --vehicles 20 --warmup 30 --steps 60");
        let s = common::summary(&args(&line));
        assert_eq!(
            row[col("flow")].parse::<f64>().ok(),
            s["flow"].as_f64(),
            "{model}"
        );
    }
    // The brake-light model's own parameters, empty for the others.
    let own: Vec<_> = rows
        .iter()
        .map(|r| (r[col("pb")], r[col("horizon")], r[col("security_gap")]))
        .collect();
    assert_eq!(own, [("0.94", "6", "7"), ("", "", ""), ("", "", "")]);
    // The models disagree on vmax, p and L: the spec leaves them to each.
    let study = std::fs::read_to_string(out.join("study.toml")).unwrap();
    assert!(
        !study.contains("vmax") && !study.contains("length"),
        "{study}"
    );
    let again = sweep(
        &dir.path().join("again"),
        &["--spec", out.join("study.toml").to_str().unwrap()],
    );
    assert_eq!(csv, again);
    // Swept lists of the brake-light model's own parameters.
    let swept = sweep(
        &dir.path().join("pb"),
        &args(
            "--models brake-light --cells 200 --densities 0.1 --pb 0.5,0.94 --horizon 3 --security-gap 1 --warmup 5 --steps 10",
        ),
    );
    let own: Vec<_> = csv_rows(&swept)
        .iter()
        .map(|r| (r[col("pb")], r[col("horizon")], r[col("security_gap")]))
        .collect();
    assert_eq!(own, [("0.5", "3", "1"), ("0.94", "3", "1")]);
    common::refused(
        &args("sweep --models brake-light --horizon 0 --out x"),
        "horizon must be within [1, 255], got 0",
    );
}

/// Specs written before sweeps took each model's own defaults run the
/// study they were: the same fingerprint (the shard names below are those
/// the previous release wrote for these specs), so their partials still
/// merge, and a brake-light study of the old defaults stays on vmax 5 and
/// L = 1.
#[test]
fn a_spec_of_the_old_defaults_keeps_its_fingerprint_and_its_points() {
    let dir = tempfile::tempdir().unwrap();
    let spec = common::spec_file(
        dir.path(),
        "old.toml",
        include_str!("../../../tests/fixtures/old-specs/brake-light.toml"),
    );
    let out = dir.path().join("old");
    let o = out.to_str().unwrap();
    let spec = spec.to_str().unwrap();
    ok(tca().args([
        "sweep", "--spec", spec, "--out", o, "--quiet", "--shard", "0/1",
    ]));
    let partial = out.join("partials/697c2a8387562d7c-shard-0-of-1.json");
    assert!(
        partial.exists(),
        "{:?}",
        std::fs::read_dir(out.join("partials"))
    );
    ok(tca().args([
        "sweep", "--spec", spec, "--out", o, "--quiet", "--merge", "1",
    ]));
    let csv = std::fs::read_to_string(out.join("fundamental.csv")).unwrap();
    let row = &csv_rows(&csv)[0];
    assert_eq!((row[4], row[6], row[23]), ("5", "0.01", "1"), "{csv}");
    assert_eq!(
        std::fs::read_to_string(out.join("study.toml")).unwrap(),
        std::fs::read_to_string(spec).unwrap()
    );
    // No flags: the study every sweep without flags has had.
    let plain = dir.path().join("plain");
    let p = plain.to_str().unwrap();
    let line = format!("sweep --steps 10 --warmup 1 --densities 0.5 --out {p} --quiet --shard 0/1");
    ok(tca().args(args(&line)));
    assert!(
        plain
            .join("partials/39e36df08e97d14c-shard-0-of-1.json")
            .exists()
    );
}
