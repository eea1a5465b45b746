//! `tca sweep --lanes`: multi-lane rings, their lane columns and diagrams.

mod common;

use common::{args, ok, refused, sweep, tca};

/// The header's position of each column of a CSV.
fn col(csv: &str, name: &str) -> usize {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    header.iter().position(|h| *h == name).unwrap()
}

/// The values of column NAME, row by row.
fn values<'a>(csv: &'a str, name: &str) -> Vec<&'a str> {
    let i = col(csv, name);
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(i).unwrap())
        .collect()
}

#[test]
fn the_lane_change_rate_vanishes_on_an_empty_and_a_full_road_and_peaks_between() {
    let (dir, csv) = common::sweep_in(
        "--models stca --p 0.5 --lanes 2 --cells 200 --densities 0.0025,0.05,0.2,0.6,1 --warmup 100 --steps 400",
    );
    let rate: Vec<f64> = values(&csv, "lane_changes_per_vehicle")
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    // One vehicle on 400 cells never lacks room ahead (T1); a full road
    // has no free cell beside anyone.
    assert_eq!(values(&csv, "vehicles")[0], "1");
    assert_eq!((rate[0], rate[4]), (0.0, 0.0), "{csv}");
    // In between the symmetric rules change lanes, most at k = 0.2.
    assert!(
        rate[2] > rate[1] && rate[2] > rate[3] && rate[3] > 0.0,
        "{rate:?}"
    );
    // Per kilometre and hour: per step, over 200 cells of 7.5 m.
    let per_step: f64 = values(&csv, "lane_changes_per_step")[2].parse().unwrap();
    let per_km_h: f64 = values(&csv, "lane_changes_per_km_h")[2].parse().unwrap();
    assert!((per_km_h - per_step * 3600.0 / 1.5).abs() < 1e-9 * per_km_h);
    // Lane usage: the shares of the two road lanes add up to 1.
    for usage in values(&csv, "lane_usage").iter().skip(1) {
        let sum: f64 = usage.split(';').map(|u| u.parse::<f64>().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-12, "{usage}");
    }
    for stem in ["lane_usage", "lane_changes", "lane_changes_km_h"] {
        assert!(dir.path().join(format!("{stem}.png")).exists(), "{stem}");
    }
}

/// Without lane changes each road lane is the single-lane run of its
/// share of the vehicles (road lane 0 takes the run's seed).
#[test]
fn without_lane_changes_a_road_lane_is_a_single_lane_run() {
    let (_dir, csv) = common::sweep_in(
        "--models vdr --lanes 2 --lane-change none --cells 300 --densities 0.2 --warmup 50 --steps 200",
    );
    assert_eq!(values(&csv, "vehicles"), ["120"]);
    assert_eq!(values(&csv, "lane_changes"), ["0"]);
    let lane0: f64 = values(&csv, "lane_flows")[0]
        .split(';')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let s = common::summary(&args("--cells 300 --vehicles 60 --warmup 50 --steps 200"));
    assert_eq!(Some(lane0), s["flow"].as_f64(), "{csv}");
}

/// One road lane writes the single-lane layout and study as before;
/// symmetric and asymmetric rules are points of one sweep, in its spec;
/// shards merge into the local bytes.
#[test]
fn lane_sweeps_keep_single_lane_outputs_and_merge_their_shards() {
    let dir = tempfile::tempdir().unwrap();
    let one = sweep(
        &dir.path().join("one"),
        &args("--lanes 1 --cells 100 --densities 0.2 --steps 50"),
    );
    assert!(
        one.lines()
            .next()
            .unwrap()
            .ends_with(",length,pb,horizon,security_gap")
    );
    let study = std::fs::read_to_string(dir.path().join("one/study.toml")).unwrap();
    assert!(!study.contains("lanes"), "{study}");
    let line = "--models stca --lanes 2 --lane-change symmetric,asymmetric --cells 100 --densities 0.1,0.3 --steps 100";
    let local = sweep(&dir.path().join("local"), &args(line));
    assert_eq!(
        values(&local, "lane_change"),
        ["symmetric", "symmetric", "asymmetric", "asymmetric"]
    );
    let out = dir.path().join("sharded");
    let o = out.to_str().unwrap();
    for extra in ["--shard 0/2", "--shard 1/2", "--merge 2"] {
        let full = format!("sweep {line} --out {o} --quiet {extra}");
        ok(tca().args(args(&full)));
    }
    let merged = std::fs::read_to_string(out.join("fundamental.csv")).unwrap();
    assert_eq!(merged, local);
    let spec = std::fs::read_to_string(out.join("study.toml")).unwrap();
    assert!(
        spec.contains("lanes = 2") && spec.contains("\"asymmetric\""),
        "{spec}"
    );
    refused(
        &args("sweep --lane-change asymmetric --out x"),
        "lane_change needs more than one road lane",
    );
    refused(
        &args("sweep --lanes 2 --p-change 2 --out x"),
        "--p-change must be within [0, 1], got 2",
    );
}

/// `--record` with `--lanes`: one recording per point (rings and open
/// roads, named by their road lanes and rules), each clean under
/// `tca check`; the results are those of the sweep without recording, a
/// second sweep keeps the recordings untouched, and the analyser's lane
/// changes of each ring are the sweep's.
#[test]
fn lane_sweeps_record_every_point() {
    let dir = tempfile::tempdir().unwrap();
    for (line, table, names) in [
        (
            "--models stca --p 0.5 --lanes 2 --lane-change symmetric,asymmetric --cells 200 \
             --densities 0.1,0.3 --warmup 20 --steps 200",
            "fundamental.csv",
            &[
                "stca_K200_vmax5_p0-0.5_p-0.5_lanes-2-asymmetric_random-zero_seed1_N040.mcap",
                "stca_K200_vmax5_p0-0.5_p-0.5_lanes-2-asymmetric_random-zero_seed1_N120.mcap",
                "stca_K200_vmax5_p0-0.5_p-0.5_lanes-2-symmetric_random-zero_seed1_N040.mcap",
                "stca_K200_vmax5_p0-0.5_p-0.5_lanes-2-symmetric_random-zero_seed1_N120.mcap",
            ][..],
        ),
        (
            "--models stca --p 0.25 --lanes 3 --lane-change asymmetric --cells 60 \
             --alphas 0.3,0.9 --betas 0.6 --warmup 20 --steps 200",
            "phase_diagram.csv",
            &[
                "stca_K60_vmax5_p0-0.25_p-0.25_alpha-0.3_beta-0.6_lanes-3-asymmetric_random-zero_seed1_N000.mcap",
                "stca_K60_vmax5_p0-0.25_p-0.25_alpha-0.9_beta-0.6_lanes-3-asymmetric_random-zero_seed1_N000.mcap",
            ][..],
        ),
    ] {
        let runs = dir.path().join(format!("runs-{table}"));
        let run = |out: &str, record: bool| {
            let out = dir.path().join(format!("{out}-{table}"));
            let mut cmd = tca();
            cmd.arg("sweep")
                .args(args(line))
                .args(["--out", out.to_str().unwrap(), "--quiet"]);
            if record {
                cmd.args(["--record", runs.to_str().unwrap()]);
            }
            ok(&mut cmd);
            std::fs::read_to_string(out.join(table)).unwrap()
        };
        let recorded = run("recorded", true);
        assert_eq!(recorded, run("plain", false), "{line}");
        let mut found: Vec<String> = std::fs::read_dir(&runs)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        found.sort();
        assert_eq!(found, names, "{line}");
        let stamp = |name: &str| {
            std::fs::metadata(runs.join(name))
                .unwrap()
                .modified()
                .unwrap()
        };
        let before: Vec<_> = names.iter().map(|n| stamp(n)).collect();
        for name in names {
            let path = runs.join(name);
            let out = ok(tca().args(["check", path.to_str().unwrap()]));
            let out = String::from_utf8_lossy(&out.stdout);
            assert!(out.contains("ok: no problems"), "{name}: {out}");
        }
        assert_eq!(run("again", true), recorded, "{line}");
        let after: Vec<_> = names.iter().map(|n| stamp(n)).collect();
        assert_eq!(before, after, "{line}: recordings kept as they were");
    }
    // The analyser counts the lane changes of each recorded ring as the
    // sweep did.
    let rows = |csv: &str| {
        let mut rows: Vec<String> = ["lane_change", "density", "lane_changes"]
            .iter()
            .map(|c| values(csv, c))
            .fold(
                vec![String::new(); csv.lines().count() - 1],
                |mut rows, col| {
                    for (row, v) in rows.iter_mut().zip(col) {
                        row.push_str(v);
                        row.push(' ');
                    }
                    rows
                },
            );
        rows.sort();
        rows
    };
    let swept =
        std::fs::read_to_string(dir.path().join("recorded-fundamental.csv/fundamental.csv"))
            .unwrap();
    let batch = dir.path().join("batch");
    ok(tca().args([
        "analyse",
        "--batch",
        dir.path().join("runs-fundamental.csv").to_str().unwrap(),
        "--out",
        batch.to_str().unwrap(),
    ]));
    let analysed = std::fs::read_to_string(batch.join("fundamental.csv")).unwrap();
    assert_eq!(rows(&analysed), rows(&swept));
    assert_eq!(rows(&swept).len(), 4);
}

/// Open-road sweeps with lanes: without lane changes road lane 0 is the
/// single-lane open road of the run's seed (its entries, exits, density
/// and profile), the whole road's rates are the road lanes' means; with
/// them the lane columns and maps are written, and shares add up to 1.
#[test]
fn open_road_sweeps_take_lanes() {
    let dir = tempfile::tempdir().unwrap();
    let base = "--models stca --vmax 2 --p 0.2 --cells 40 --alphas 0.3,0.9 --betas 0.7 \
                --profiles 0.9:0.7 --warmup 20 --steps 300";
    let run = |name: &str, extra: &str| {
        let out = dir.path().join(name);
        ok(tca()
            .arg("sweep")
            .args(args(&format!("{base} {extra}")))
            .args(["--out", out.to_str().unwrap(), "--quiet"]));
        let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
        (read("phase_diagram.csv"), read("profiles.csv"), out)
    };
    let (one, one_profiles, _) = run("one", "");
    let (two, two_profiles, _) = run("two", "--lanes 2 --lane-change none");
    let num =
        |csv: &str, name: &str, row: usize| -> f64 { values(csv, name)[row].parse().unwrap() };
    let lane0 = |csv: &str, name: &str, row: usize| -> f64 {
        values(csv, name)[row]
            .split(';')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    for row in 0..2 {
        assert_eq!(lane0(&two, "lane_inflows", row), num(&one, "inflow", row));
        assert_eq!(lane0(&two, "lane_outflows", row), num(&one, "outflow", row));
        let d = lane0(&two, "lane_densities", row) - num(&one, "density", row);
        assert!(d.abs() < 1e-12, "{two}");
        let mean = |name: &str| -> f64 {
            let v: Vec<f64> = values(&two, name)[row]
                .split(';')
                .map(|x| x.parse().unwrap())
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        assert!((num(&two, "inflow", row) - mean("lane_inflows")).abs() < 1e-12);
        assert!((num(&two, "outflow", row) - mean("lane_outflows")).abs() < 1e-12);
    }
    assert_eq!(values(&two, "lane_changes"), ["0", "0"]);
    // The profile of road lane 0 is the single lane's, line for line.
    let lane0_profile: Vec<String> = two_profiles
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(4) == Some("0"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [&f[..4], &f[5..]].concat().join(",")
        })
        .collect();
    let single: Vec<&str> = one_profiles.lines().skip(1).collect();
    assert_eq!(lane0_profile, single);
    // With lane changes: the columns, the maps, shares adding up to 1.
    let (sym, _, out) = run("sym", "--lanes 2");
    assert!(
        values(&sym, "lane_changes").iter().any(|c| *c != "0"),
        "{sym}"
    );
    for usage in values(&sym, "lane_usage") {
        let sum: f64 = usage.split(';').map(|u| u.parse::<f64>().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-12, "{usage}");
    }
    for stem in [
        "phase_diagram",
        "lane_usage_0",
        "lane_usage_1",
        "lane_changes",
        "profiles",
    ] {
        let bytes = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{stem}");
    }
}
