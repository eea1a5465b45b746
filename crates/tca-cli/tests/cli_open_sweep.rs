//! `tca sweep --alphas --betas`: open-road sweeps, their phase diagram,
//! profiles, shards and recordings, and their refusals.

mod common;

use std::path::Path;

use common::{args, csv_rows, ok, refused, tca};

/// Runs an open-road `tca sweep ARGS` into DIR (quiet, forced) and returns
/// its `phase_diagram.csv`.
fn open_sweep(dir: &Path, args: &[&str]) -> String {
    ok(tca()
        .arg("sweep")
        .args(args)
        .args(["--out", dir.to_str().unwrap(), "--quiet", "--force"]));
    std::fs::read_to_string(dir.join("phase_diagram.csv")).unwrap()
}

/// A coarse TASEP phase diagram: 3 x 3 points on a 40-cell road.
const TASEP: &str = "--models tasep --vmax 1 --cells 40 --alphas 0.1,0.5,1 --betas 0.1,0.5,1 \
                     --warmup 300 --steps 1500";

#[test]
fn a_tasep_grid_shows_its_three_phases() {
    let (dir, out) = common::temp("pd");
    let csv = open_sweep(
        &out,
        &[&args(TASEP)[..], &["--profiles", "0.1:1,1:0.1,1:1"]].concat(),
    );
    assert!(
        csv.starts_with(
            "model,cells,alpha,beta,vehicles,vmax,length,p0,p,init,init_speed,seed,warmup,\
             steps,inflow,outflow,density,mean_speed,"
        ),
        "{csv}"
    );
    let rows = csv_rows(&csv);
    assert_eq!(rows.len(), 9);
    let num = |r: &[&str], i: usize| r[i].parse::<f64>().unwrap();
    // Alpha slower, beta faster; every point starts on an empty road.
    let order: Vec<(&str, &str)> = rows.iter().map(|r| (r[2], r[3])).collect();
    assert_eq!(
        order[..4],
        [("0.1", "0.1"), ("0.1", "0.5"), ("0.1", "1"), ("0.5", "0.1")]
    );
    assert!(rows.iter().all(|r| r[4] == "0" && r[0] == "tasep"));
    for r in &rows {
        // N changes by at most K over the run: entries and exits per
        // step differ by at most K / T, plus their noise.
        let (inflow, outflow) = (num(r, 14), num(r, 15));
        assert!((inflow - outflow).abs() < 40.0 / 1500.0 + 0.02, "{r:?}");
        // At most one entry per step, with probability alpha.
        assert!(inflow <= num(r, 2) + 0.03, "{r:?}");
    }
    let at = |a: &str, b: &str| rows.iter().find(|r| r[2] == a && r[3] == b).unwrap();
    // Maximal current near 1/4 at half density (K = 40: within 0.03);
    // low density (alpha = 0.1) and high density (beta = 0.1) well below.
    let (mc, ld, hd) = (at("1", "1"), at("0.1", "1"), at("1", "0.1"));
    assert!((num(mc, 15) - 0.25).abs() < 0.03, "{mc:?}");
    assert!((num(mc, 16) - 0.5).abs() < 0.1, "{mc:?}");
    assert!(num(ld, 15) < 0.15 && num(ld, 16) < 0.3, "{ld:?}");
    assert!(num(hd, 15) < 0.15 && num(hd, 16) > 0.7, "{hd:?}");
    // The profiles: one line per cell of each chosen point, its row named.
    let profiles = std::fs::read_to_string(out.join("profiles.csv")).unwrap();
    let lines: Vec<&str> = profiles.lines().collect();
    assert_eq!(lines[0], "row,alpha,beta,seed,cell_from,cell_to,density");
    assert_eq!(lines.len(), 1 + 3 * 40);
    assert!(lines[1].starts_with("3,0.1,1,1,0,1,"), "{}", lines[1]);
    // The mean of a profile is the row's density.
    let mean_of = |row: &str| {
        let d: Vec<f64> = lines[1..]
            .iter()
            .filter(|l| l.starts_with(&format!("{row},")))
            .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    };
    assert!((mean_of("3") - num(ld, 16)).abs() < 1e-9);
    for f in ["phase_diagram.png", "profiles.png"] {
        let bytes = std::fs::read(out.join(f)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
    assert!(
        std::fs::read_to_string(out.join("phase_diagram.svg"))
            .unwrap()
            .contains("Entry probability alpha")
    );
    // The study written back reruns to the same rows (its road starts
    // empty: densities = "0" is written out).
    let study = out.join("study.toml");
    let text = std::fs::read_to_string(&study).unwrap();
    assert!(text.contains("densities = \"0\""), "{text}");
    let again = open_sweep(
        &dir.path().join("again"),
        &["--spec", study.to_str().unwrap()],
    );
    assert_eq!(again, csv);
}

#[test]
fn open_shards_and_recordings_give_the_local_result() {
    let dir = tempfile::tempdir().unwrap();
    let study = args(
        "--models stca --vmax 2 --p 0.2 --cells 30 --alphas 0.3,0.9 --betas 0.4:0.8:0.4 \
         --profiles 0.9:0.8 --warmup 20 --steps 200",
    );
    let local_dir = dir.path().join("local");
    let local = open_sweep(&local_dir, &study);
    assert_eq!(csv_rows(&local).len(), 4);
    let sharded = dir.path().join("sharded");
    let out = sharded.to_str().unwrap();
    for shard in ["1/2", "0/2"] {
        ok(tca()
            .arg("sweep")
            .args(&study)
            .args(["--out", out, "--quiet", "--shard", shard]));
    }
    ok(tca()
        .arg("sweep")
        .args(&study)
        .args(["--out", out, "--quiet", "--merge", "2"]));
    for f in ["phase_diagram.csv", "profiles.csv", "phase_diagram.png"] {
        assert_eq!(
            std::fs::read(sharded.join(f)).unwrap(),
            std::fs::read(local_dir.join(f)).unwrap(),
            "{f}"
        );
    }
    // Recorded points: one finished file per (alpha, beta), the same rows,
    // and a rerun keeps the files.
    let runs = dir.path().join("runs");
    let rec = [
        "--record",
        runs.to_str().unwrap(),
        "--ring-every",
        "0",
        "--spacetime-every",
        "0",
    ];
    let recorded = open_sweep(&dir.path().join("rec"), &[&study[..], &rec[..]].concat());
    assert_eq!(recorded, local);
    let mut names: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names.len(), 4);
    assert_eq!(
        names[0],
        "stca_K30_vmax2_p0-0.2_p-0.2_alpha-0.3_beta-0.4_random-zero_seed1_N00.mcap"
    );
    let again = open_sweep(&dir.path().join("rec2"), &[&study[..], &rec[..]].concat());
    assert_eq!(again, local);
    ok(tca().args(["check", runs.join(&names[3]).to_str().unwrap()]));
}

#[test]
fn bad_open_sweeps_are_refused_in_one_line() {
    let (dir, out) = common::temp("o");
    let out = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["--alphas", "", "--betas", "0.5"],
            "--alphas: the list is empty",
        ),
        (
            &["--alphas", "0.5", "--betas", ","],
            "--betas ',': '' is not a number",
        ),
        (
            &["--alphas", "0.5,1.5", "--betas", "0.5"],
            "alpha must be within [0, 1], got 1.5",
        ),
        (
            &["--alphas", "0.5", "--betas", "-0.1"],
            "beta must be within [0, 1], got -0.1",
        ),
        (&["--alphas", "0.9:0.1:0.1", "--betas", "0.5"], "inverted"),
        (&["--alphas", "0.5"], "--betas"),
        (&["--betas", "0.5"], "--alphas"),
        (
            &["--alphas", "0.5", "--betas", "0.5", "--profiles", "0.5:0.4"],
            "not a point of the grid",
        ),
        (
            &["--alphas", "0.5", "--betas", "0.5", "--profiles", "0.5"],
            "--profiles must be ALPHA:BETA",
        ),
    ];
    for (flags, reason) in cases {
        let argv = [&["sweep"][..], flags, &["--out", out]].concat();
        refused(&argv, reason);
    }
    // A spec with alphas but no betas.
    let spec = common::spec_file(dir.path(), "s.toml", "alphas = [0.5]\n");
    refused(
        &["sweep", "--spec", spec.to_str().unwrap(), "--out", out],
        "alphas without betas",
    );
    assert!(!Path::new(out).exists());
}
