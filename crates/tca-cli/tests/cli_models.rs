//! `tca run --model` for the models beyond the VDR family: their flags,
//! summaries, errors, and `tca bench --models`.

mod common;

use common::{analysis, json_lines, ok, refused, run_into, succeeds, summary, tca};

use serde_json::Value;

#[test]
fn every_model_runs_and_reports_its_own_parameters() {
    let cases: &[(&str, &str, &[&str], &[&str])] = &[
        ("fi", "parallel", &["p"], &["p0", "ps", "h"]),
        ("t2", "parallel", &[], &["p", "p0", "ps"]),
        ("t2-modified", "parallel", &["p", "ps"], &["p0", "pac"]),
        ("toca", "parallel", &["pac", "pdc", "h"], &["p", "p0", "ps"]),
        ("bjh", "parallel", &["p", "ps"], &["p0", "h"]),
        ("tasep", "random-sequential", &[], &["p", "p0", "ps"]),
        ("emmerich-rank", "sequential", &["p"], &["p0", "ps"]),
        ("hs", "parallel", &["p"], &["p0", "ps", "h"]),
        ("kkw", "parallel", &["p", "p0"], &["ps", "h"]),
        (
            "brake-light",
            "parallel",
            &["p", "p0", "pb", "horizon", "security_gap"],
            &["ps", "h", "pac"],
        ),
    ];
    for &(model, update, present, absent) in cases {
        let s = summary(&["--model", model, "--steps", "50", "--warmup", "10"]);
        assert_eq!(s["model"], model);
        assert_eq!(s["update"], update, "{model}");
        for key in present {
            assert!(s.get(key).is_some(), "{model}: missing {key}");
        }
        for key in absent {
            assert!(s.get(key).is_none(), "{model}: {key} does not apply");
        }
        let v = s["mean_speed"].as_f64().unwrap();
        let vmax = s["vmax"].as_f64().unwrap();
        assert!(v > 0.0 && v <= vmax, "{model}: v_s = {v}");
    }
    // Helbing-Schreckenberg's own default noise.
    assert_eq!(summary(&["--model", "hs", "--steps", "5"])["p"], 0.001);
    // Kerner-Klenov-Wolf's published p and p0.
    let s = summary(&["--model", "kkw", "--steps", "5"]);
    assert_eq!(
        (s["p"].as_f64(), s["p0"].as_f64()),
        (Some(0.04), Some(0.425))
    );
    // The brake-light model's published parameters and lattice (vmax 20,
    // vehicles of 5 cells) when none are given; every other model keeps
    // vmax 5 and one-cell vehicles.
    let s = summary(&["--model", "brake-light", "--steps", "5"]);
    let got = ["p", "p0", "pb", "horizon", "security_gap", "vmax"].map(|k| s[k].as_f64());
    assert_eq!(got, [0.1, 0.5, 0.94, 6.0, 7.0, 20.0].map(Some));
    let at = |args: &[&str]| summary(&[&["--steps", "20", "--seed", "3"], args].concat());
    let bl = |more: &[&str]| at(&[&["--model", "brake-light"], more].concat())["flow"].clone();
    assert_eq!(bl(&[]), bl(&["--vmax", "20", "--length", "5"]));
    assert_ne!(bl(&[]), bl(&["--length", "1"]));
    let s = summary(&["--model", "vdr", "--steps", "5"]);
    assert_eq!(s["update"], "parallel");
    assert_eq!(s["p0"], 0.5);
    assert_eq!(s["vmax"], 5);
    assert_eq!(
        at(&["--model", "kkw"]),
        at(&["--model", "kkw", "--length", "1", "--vmax", "5"])
    );
    let s = summary(&common::args(
        "--model brake-light --pb 0.5 --horizon 3 --security-gap 1 --steps 5",
    ));
    let got = ["pb", "horizon", "security_gap"].map(|k| s[k].as_f64());
    assert_eq!(got, [0.5, 3.0, 1.0].map(Some));
}

#[test]
fn model_parameters_reach_the_rules() {
    let s = summary(&[
        "--model", "toca", "--pac", "0.5", "--pdc", "0.25", "--h", "2", "--steps", "5",
    ]);
    assert_eq!(
        (s["pac"].as_f64(), s["pdc"].as_f64()),
        (Some(0.5), Some(0.25))
    );
    assert_eq!(s["h"], 2.0);
    let from_a_jam = |ps| {
        summary(&[
            "--model",
            "bjh",
            "--ps",
            ps,
            "--init",
            "jam",
            "--cells",
            "100",
            "--vehicles",
            "30",
            "--warmup",
            "0",
            "--steps",
            "20",
        ])
    };
    // BJH with p_s = 1 from a jam at rest: nobody ever starts.
    let s = from_a_jam("1");
    assert_eq!(s["mean_speed"], 0.0);
    assert_eq!(s["stopped_fraction"], 1.0);
    let s = from_a_jam("0");
    assert!(s["mean_speed"].as_f64().unwrap() > 0.5);
}

#[test]
fn deterministic_fi_flow_through_the_command_line() {
    for (vehicles, expected) in [("100", 0.5), ("500", 0.5), ("800", 0.2)] {
        let s = summary(&[
            "--model",
            "fi",
            "--p",
            "0",
            "--cells",
            "1000",
            "--vehicles",
            vehicles,
            "--warmup",
            "2000",
            "--steps",
            "200",
        ]);
        assert!(
            (s["flow"].as_f64().unwrap() - expected).abs() < 1e-9,
            "N = {vehicles}: {s}"
        );
    }
}

#[test]
fn flags_of_other_models_are_refused_with_one_line_and_status_2() {
    // Each case: the arguments of `tca run`, split at spaces, and the reason.
    let cases: &[(&str, &str)] = &[
        ("--model toca --p 0.1", "--p does not apply to --model toca"),
        (
            "--model tasep --p-ramp 0:1",
            "--p-ramp does not apply to --model tasep",
        ),
        ("--model fi --ps 0.1", "--ps does not apply to --model fi"),
        ("--model vdr --h 1", "--h does not apply to --model vdr"),
        (
            "--model bjh --pac 0.5",
            "--pac does not apply to --model bjh",
        ),
        ("--model fi --p0 0.1", "--p0 does not apply to --model fi"),
        (
            "--model bjh --ps 1.5",
            "--ps must be within [0, 1], got 1.5",
        ),
        (
            "--model toca --pdc -1",
            "--pdc must be within [0, 1], got -1",
        ),
        ("--model toca --h 65", "--h must be within [0, 64], got 65"),
        ("--model vdr --pb 0.5", "--pb does not apply to --model vdr"),
        (
            "--model kkw --horizon 3",
            "--horizon does not apply to --model kkw",
        ),
        (
            "--model brake-light --horizon 0",
            "--horizon must be within [1, 255], got 0",
        ),
        (
            "--model brake-light --security-gap 256",
            "--security-gap must be within [1, 255], got 256",
        ),
        (
            "--model brake-light --pb 1.5",
            "--pb must be within [0, 1], got 1.5",
        ),
        ("--open 0.5", "--open must be ALPHA:BETA"),
        (
            "--open 0.5:1.5",
            "--open: beta must be within [0, 1], got 1.5",
        ),
        (
            "--light 300:5:5",
            "--light must be CELL:GREEN:RED with CELL < 300",
        ),
        ("--light 10:5:0", "GREEN, RED >= 1"),
        ("--light 10:x:5", "three whole numbers"),
        (
            "--open 0.5:0.5 --out never-written.mcap --cells 0",
            "--cells",
        ),
    ];
    for (args, reason) in cases {
        let mut all = vec!["run"];
        all.extend(args.split_whitespace());
        refused(&all, reason);
    }
    assert!(!std::path::Path::new("never-written.mcap").exists());
}

#[test]
fn a_sweep_point_of_another_model_is_the_same_run_as_tca_run() {
    let dir = tempfile::tempdir().unwrap();
    ok(tca()
        .args(["sweep", "--models", "toca", "--cells", "200"])
        .args(["--densities", "0.3", "--steps", "300", "--quiet", "--out"])
        .arg(dir.path().join("s")));
    let csv = std::fs::read_to_string(dir.path().join("s").join("fundamental.csv")).unwrap();
    let row: Vec<String> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(String::from)
        .collect();
    let s = summary(&common::args(
        "--model toca --cells 200 --vehicles 60 --steps 300",
    ));
    assert_eq!(row[0], "toca");
    assert_eq!(row[14].parse::<f64>().unwrap(), s["flow"].as_f64().unwrap());
}

#[test]
fn bench_times_the_chosen_models() {
    let out = succeeds(&common::args(
        "bench --json --cells 20000 --steps 3 --runs 1 --threads 1 --models toca,tasep,emmerich-rank",
    ));
    let lines = json_lines(&out.stdout);
    let models: Vec<&str> = lines.iter().map(|l| l["model"].as_str().unwrap()).collect();
    assert_eq!(models, ["toca", "tasep", "emmerich-rank"]);
    assert_eq!(lines[1]["update"], "random-sequential");
    let out = tca().args(["bench", "--models", "nasch"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown model 'nasch'"));
}

/// An open road recorded, checked and analysed end to end, under all three
/// update schemes and the engine's path for rules that read their leader
/// (kkw), with a traffic light on the road.
#[test]
fn an_open_road_records_checks_and_analyses() {
    let dir = tempfile::tempdir().unwrap();
    for model in ["vdr", "toca", "emmerich-rank", "tasep", "hs", "kkw"] {
        let mcap = dir.path().join(format!("{model}.mcap"));
        let s = run_into(
            &format!(
                "--model {model} --cells 400 --vehicles 30 --open 0.4:0.6 --light 200:20:10 --warmup 100 --steps 500"
            ),
            &mcap,
        );
        let check = tca().arg("check").arg(&mcap).output().unwrap();
        let text = String::from_utf8_lossy(&check.stdout);
        assert!(check.status.success(), "{model}: {text}");
        assert!(
            text.contains("open road, 30 vehicles at the first step"),
            "{text}"
        );
        let out = dir.path().join(model);
        let a = tca()
            .args(["analyse", "--detector", "399", "--out"])
            .arg(&out)
            .arg(&mcap)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&a.stderr);
        assert!(a.status.success(), "{model}: {err}");
        assert!(err.contains("open road, N = "), "{err}");
        let an: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        // TASEP's in-process flow counts the cells moved during a step,
        // which the stored states cannot tell; its density still agrees.
        let keys: &[&str] = if model == "tasep" {
            &["density"]
        } else {
            &["density", "mean_speed", "flow", "stopped_fraction"]
        };
        for key in keys {
            assert_eq!(an[key], s[key], "{model}: {key}");
        }
        assert!(an["open_road"]["left"].as_u64().unwrap() > 0, "{an}");
    }
}

/// TASEP on a ring: the analysis takes the speeds as the flux (cells moved
/// per vehicle and step between frames), as `tca run` counts them, so the
/// two agree to the last bit although a vehicle may hop several times in a
/// step and the recording keeps only its last hop.
#[test]
fn tasep_speeds_are_the_flux_in_run_and_analysis() {
    let (dir, mcap, s) = common::run_in(
        "tasep.mcap",
        "--model tasep --cells 300 --vehicles 90 --vmax 3 --warmup 50 --steps 400",
    );
    let an = analysis(&mcap, &dir.path().join("a"), &["--no-plots"]);
    for key in [
        "density",
        "mean_speed",
        "flow",
        "stopped_fraction",
        "flow_se",
    ] {
        assert_eq!(an[key], s[key], "{key}");
    }
    // The recorded speeds (last hops) differ: their mean is the histogram's.
    assert_ne!(an["speed"]["mean"], s["mean_speed"]);
}
