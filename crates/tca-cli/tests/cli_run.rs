//! The `tca run` contract: flags, summary keys, errors and exit statuses.

mod common;

use common::{args, refused, summary, tca};

use serde_json::Value;

#[test]
fn default_run_prints_a_summary_with_every_contract_key() {
    let s = summary(&[]);
    for key in
        "model cells vehicles density vmax p seed warmup steps mean_speed flow version".split(' ')
    {
        assert!(s.get(key).is_some(), "missing {key}");
    }
    assert_eq!(s["model"], "vdr");
    assert_eq!(s["cells"], 300);
    assert_eq!(s["p0"], 0.5);
    assert_eq!(s["p"], 0.01);
    // 10^4 measured steps: 19 batches of 512 (the last 272 steps are in
    // no complete batch).
    assert_eq!(
        s["se_method"],
        "batch means: 19 non-overlapping batches of 512 steps"
    );
    let (se, std) = (
        s["flow_se"].as_f64().unwrap(),
        s["flow_std"].as_f64().unwrap(),
    );
    assert!(se > 0.0 && se < std, "flow_se {se}, flow_std {std}");
    assert!(s["mean_speed_se"].as_f64().unwrap() > 0.0);
    let short = summary(&["--warmup", "0", "--steps", "1"]);
    assert!(short["flow_se"].is_null() && short["mean_speed_se"].is_null());
}

#[test]
fn contract_command_line_reproduces_the_paper_plateau() {
    let (_dir, path) = common::temp("out.json");
    let p = path.to_str().unwrap();
    tca()
        .args([
            "run",
            "--model",
            "vdr",
            "--cells",
            "1000",
            "--density",
            "0.5",
            "--vmax",
            "5",
            "--p0",
            "0",
            "--p",
            "1",
            "--warmup",
            "1000",
            "--steps",
            "10000",
            "--seed",
            "7",
            "--init",
            "random",
            "--init-speed",
            "zero",
            "--summary",
            p,
        ])
        .assert()
        .success();
    let s: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(s["vehicles"], 500);
    assert!((s["mean_speed"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    assert!((s["flow"].as_f64().unwrap() - 0.25).abs() < 1e-6);
    // The summary is never overwritten silently.
    tca()
        .args(["run", "--steps", "10", "--summary", p])
        .assert()
        .code(2);
    tca()
        .args(["run", "--steps", "10", "--summary", p, "--force"])
        .assert()
        .success();
}

#[test]
fn same_seed_same_summary_and_thread_count_does_not_matter() {
    let base = args("--cells 200000 --density 0.2 --warmup 5 --steps 20");
    let one = summary(&[&base[..], &["--threads", "1"]].concat());
    let two = summary(&[&base[..], &["--threads", "2"]].concat());
    assert_eq!(one, two);
    let other = summary(&[&base[..], &["--seed", "2"]].concat());
    assert_ne!(one["mean_speed"], other["mean_speed"]);
}

#[test]
fn stca_takes_only_p() {
    let s = summary(&["--model", "stca", "--p", "0.3", "--steps", "10"]);
    assert_eq!(s["p0"], 0.3);
    tca()
        .args(["run", "--model", "stca", "--p0", "0.2"])
        .assert()
        .code(2);
}

#[test]
fn density_is_rounded_to_a_vehicle_count_and_reported() {
    let out = tca()
        .args(["run", "--cells", "333", "--density", "0.1", "--steps", "5"])
        .output()
        .unwrap();
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["vehicles"], 33);
    assert!(String::from_utf8_lossy(&out.stderr).contains("rounds to 33 vehicles"));
}

#[test]
fn a_ramp_is_reported_in_the_summary() {
    let s = summary(&[
        "--p0", "0", "--p-ramp", "0:1", "--warmup", "0", "--steps", "580",
    ]);
    assert_eq!(s["p_schedule"]["kind"], "ramp");
    assert_eq!(s["p_schedule"]["to"], 1.0);
}

#[test]
fn bad_arguments_give_one_line_and_status_2() {
    // Each case: the arguments of `tca run`, split at spaces, and the reason.
    let cases: &[(&str, &str)] = &[
        ("--p 1.5", "--p must be within [0, 1], got 1.5"),
        ("--p0 -0.1", "--p0 must be within [0, 1], got -0.1"),
        ("--vehicles 301", "--vehicles must be within [0, 300]"),
        ("--density 1.2", "--density must be within [0, 1], got 1.2"),
        ("--vmax 0", "--vmax must be within [1, 255], got 0"),
        ("--vmax 256", "--vmax must be within [1, 255], got 256"),
        ("--cells 0", "--cells must be within"),
        ("--p-ramp 0:x", "'x' is not a number"),
        ("--p-ramp 0:1:50:10", "ramp must end after it starts"),
        ("--p-ramp 0:2", "--p-ramp: p must be within [0, 1], got 2"),
        ("--model bogus", "invalid value 'bogus'"),
        ("--cells -5", "invalid value '-5'"),
        ("--steps ten", "invalid value 'ten'"),
    ];
    for (args, reason) in cases {
        let out = tca()
            .arg("run")
            .args(args.split_whitespace())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(reason), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn an_unwritable_summary_path_fails_with_status_1() {
    let out = tca()
        .args([
            "run",
            "--steps",
            "5",
            "--summary",
            "/nonexistent-dir/x/summary.json",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    // The final name, not the temporary one, and the reason once.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "cannot write /nonexistent-dir/x/summary.json: folder /nonexistent-dir/x does not exist"
        ),
        "{err}"
    );
}

#[test]
fn bench_prints_one_json_object_per_case() {
    let out = tca()
        .args(args(
            "bench --json --cells 20000 --steps 5 --runs 1 --threads 1 --lanes 1,2",
        ))
        .output()
        .unwrap();
    assert!(out.status.success());
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    // Each model on one lane (no lanes key, as before lanes existed),
    // then on two lanes of the same cells and density per cell.
    let cases = [("vdr", None, 4000), ("vdr", Some(2), 8000)];
    let cases = cases
        .iter()
        .chain(&[("stca", None, 4000), ("stca", Some(2), 8000)]);
    for (line, &(model, lanes, vehicles)) in lines.iter().zip(cases) {
        assert_eq!(line["model"], model);
        assert_eq!(line["threads"], 1);
        assert_eq!(line["lanes"].as_u64(), lanes, "{line}");
        assert_eq!(line["vehicles"], vehicles);
        assert!(line["vehicle_updates_per_s"].as_f64().unwrap() > 0.0);
    }
}

/// The summaries of `tca run BASE` with N vehicles on two road lanes
/// without lane changes and of the single-lane run of road lane 0's share
/// of them (the first half, rounded up), after checking that road lane 0
/// has that run's flow and mean speed and that no vehicle changed lanes.
fn lane_zero_is_the_single_lane_run(base: &str, vehicles: u64) -> (Value, Value) {
    let two = summary(&args(&format!(
        "{base} --vehicles {vehicles} --lanes 2 --lane-change none"
    )));
    let single = summary(&args(&format!(
        "{base} --vehicles {}",
        vehicles.div_ceil(2)
    )));
    assert_eq!(two["lane_flows"][0], single["flow"], "{two}");
    assert_eq!(two["lane_mean_speeds"][0], single["mean_speed"], "{two}");
    assert_eq!(two["lane_changes"]["total"], 0);
    (two, single)
}

/// `--lanes --open`: each road lane has its own entrance and exit, so
/// without lane changes road lane 0 is the single-lane open road of its
/// share of the vehicles and the run's seed, to the bit; with them the
/// per-lane averages still add up to the road's.
#[test]
fn multi_lane_open_roads() {
    let base = "--model stca --p 0.25 --cells 200 --seed 5 --warmup 50 --steps 300 --open 0.4:0.9";
    let (two, single) = lane_zero_is_the_single_lane_run(base, 41);
    assert_eq!(two["lane_densities"][0], single["density"], "{two}");
    for extra in ["", "--lane-change asymmetric --length 2"] {
        let sym = summary(&args(&format!("{base} --vehicles 41 --lanes 2 {extra}")));
        assert!(sym["lane_changes"]["total"].as_u64().unwrap() > 0, "{sym}");
        let mean = |key: &str| (0..2).map(|l| sym[key][l].as_f64().unwrap()).sum::<f64>() / 2.0;
        assert!((sym["flow"].as_f64().unwrap() - mean("lane_flows")).abs() < 1e-12);
        assert!((sym["density"].as_f64().unwrap() - mean("lane_densities")).abs() < 1e-12);
    }
}

/// `--lanes`: road lane 0 without lane changes is the single-lane run of
/// its share of the vehicles and the run's seed, to the bit; one road lane
/// is today's summary byte for byte; the per-lane keys add up; what is not
/// supported yet is refused in one line.
#[test]
fn multi_lane_runs_and_their_per_lane_summary() {
    let base = "--model stca --p 0.25 --cells 100 --seed 3 --warmup 50 --steps 200";
    let (two, _) = lane_zero_is_the_single_lane_run(base, 61);
    assert_eq!(two["lane_densities"][0].as_f64(), Some(0.31));
    // Density and flow per road lane on average.
    assert_eq!(two["density"].as_f64(), Some(0.305));
    let flows: Vec<f64> = (0..2)
        .map(|l| two["lane_flows"][l].as_f64().unwrap())
        .collect();
    let mean = (flows[0] + flows[1]) / 2.0;
    assert!(
        (two["flow"].as_f64().unwrap() - mean).abs() < 1e-12,
        "{two}"
    );
    // Lane changes under the symmetric rules, with the paper's defaults.
    let sym = summary(&args(&format!("{base} --vehicles 61 --lanes 2")));
    assert!(
        sym["lane_changes"]["per_step"].as_f64().unwrap() > 0.0,
        "{sym}"
    );
    assert_eq!(sym["lane_change"]["ell_o_back"], 5);
    assert_eq!(sym["lane_change"]["mode"], "symmetric");
    // One road lane: not a key more, not a bit different; a lane-change
    // flag there would do nothing, so it is refused.
    let out = |extra: &str| {
        tca()
            .arg("run")
            .args(args(&format!("{base} --vehicles 31 {extra}")))
            .output()
            .unwrap()
            .stdout
    };
    assert_eq!(out("--lanes 1"), out(""));
    for flag in [
        "--lane-change asymmetric",
        "--ell-plus 2",
        "--ell-o-back 3",
        "--p-change 0.5",
    ] {
        refused(
            &args(&format!("run --lanes 1 {flag} --steps 1")),
            &format!(
                "{} needs more than one road lane (--lanes 2 or more)",
                flag.split(' ').next().unwrap()
            ),
        );
    }
    refused(
        &args("run --lanes 2 --model tasep --steps 1"),
        "--lanes must be 1 for a model without parallel update",
    );
    refused(
        &args("run --lanes 2 --p-change 1.5 --steps 1"),
        "--p-change must be within [0, 1]",
    );
    // An open road of several road lanes records (schema version 7): the
    // recorded run's summary is the plain run's, and the dump lists the
    // road lanes one after another with the simulation's identities.
    let (dir, out) = common::temp("two.mcap");
    let dump = dir.path().join("two.jsonl");
    let open = format!("{base} --vehicles 41 --lanes 2 --open 0.4:0.9");
    let plain = tca().arg("run").args(args(&open)).output().unwrap();
    let recorded = tca()
        .arg("run")
        .args(args(&open))
        .arg("--quiet")
        .arg("--out")
        .arg(&out)
        .arg("--dump-states")
        .arg(&dump)
        .output()
        .unwrap();
    assert!(recorded.status.success(), "{recorded:?}");
    assert_eq!(recorded.stdout, plain.stdout);
    let text = std::fs::read_to_string(&dump).unwrap();
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let lanes: Vec<u64> = serde_json::from_value(first["lane"].clone()).unwrap();
    let ids: Vec<u64> = serde_json::from_value(first["ids"].clone()).unwrap();
    assert_eq!(lanes.len(), 41);
    assert!(lanes.windows(2).all(|w| w[0] <= w[1]), "{lanes:?}");
    // Road lane 1's vehicles number from 2^48, front first.
    assert_eq!((ids[0], ids[20]), (20, 0));
    assert_eq!((ids[21], ids[40]), ((1 << 48) + 19, 1 << 48));
    assert_eq!(
        first["next_ids"],
        serde_json::json!([21, (1u64 << 48) + 20])
    );
    // The recording checks clean and analyses road lane by road lane.
    let check = tca().arg("check").arg(&out).output().unwrap();
    assert!(check.status.success(), "{check:?}");
    let analysis = common::analysis(&out, &dir.path().join("analysis"), &[]);
    assert_eq!(analysis["lanes"], 2, "{analysis}");
    assert_eq!(analysis["lane_densities"].as_array().map(Vec::len), Some(2));
}
