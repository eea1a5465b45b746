//! `tca run --resume`: a recording cut short (truncated as a kill leaves
//! it, or really killed) or interrupted is continued into the file an
//! uninterrupted run writes: every message of every channel the same,
//! decoded and byte for byte, and the same summary, for the three update
//! schemes on rings and open roads, another thread count, and JSON.

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;

use common::{ok, refused, tca};
use tca_schema::{MessageEncoding, State, metadata, topic};

/// A message as compared: topic, sequence, log time and bytes.
type Message = (String, u32, u64, Vec<u8>);
/// A metadata record: name and entries.
type Meta = (String, std::collections::BTreeMap<String, String>);

/// Every message of a finished recording, in file order, and its metadata.
fn messages(path: &Path) -> (Vec<Message>, Vec<Meta>) {
    let bytes = std::fs::read(path).unwrap();
    let msgs = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.data.into_owned(),
            )
        })
        .collect();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let meta = summary
        .metadata_indexes
        .iter()
        .map(|i| {
            let m = mcap::read::metadata(&bytes, i).unwrap();
            (m.name, m.metadata)
        })
        .collect();
    (msgs, meta)
}

/// The decoded `/tca/state` messages.
fn states(msgs: &[Message], enc: MessageEncoding) -> Vec<State> {
    msgs.iter()
        .filter(|m| m.0 == topic::STATE)
        .map(|m| {
            let mut s = State::default();
            tca_schema::decode_state(enc, &m.3, &mut s).unwrap();
            s
        })
        .collect()
}

/// `tca run ARGS` uninterrupted into DIR/whole.mcap: that file and the
/// summary the run printed.
fn uninterrupted(dir: &Path, args: &[&str]) -> (PathBuf, Vec<u8>) {
    let whole = dir.join("whole.mcap");
    let said = ok(tca().arg("run").args(args).arg("--out").arg(&whole)).stdout;
    (whole, said)
}

/// [`resumes_exactly`] on the run of `base` with the flags of each stage
/// added to those before it: (flags, `keep`, `resume_args`).
fn resumes_exactly_in_stages(base: &str, stages: &[(&str, f64, &[&str])]) {
    let mut args = common::args(base);
    for &(more, keep, resume_args) in stages {
        args.extend(common::args(more));
        resumes_exactly(&args, keep, resume_args);
    }
}

/// Records `args` uninterrupted into DIR/whole.mcap, cuts a copy after
/// `keep` of its bytes into the partial file a killed run would leave
/// for DIR/cut.mcap, resumes that with `resume_args`, and checks the
/// two files' messages and summaries are the same.
fn resumes_exactly(args: &[&str], keep: f64, resume_args: &[&str]) {
    let (dir, whole) = common::temp("whole.mcap");
    let base = ["--quiet", "--chunk-size", "4K"];
    let want = ok(tca()
        .arg("run")
        .args(args)
        .args(base)
        .arg("--out")
        .arg(&whole))
    .stdout;
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.path().join("cut.mcap");
    // A process id above the kernel's largest: never alive.
    let partial = dir.path().join(".cut.mcap.partial-4194399");
    std::fs::write(&partial, &bytes[..(bytes.len() as f64 * keep) as usize]).unwrap();
    let out = ok(tca().args(["run", "--resume"]).arg(&cut).args(resume_args));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("resuming"), "{said}");
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&want),
        "{args:?}: the summary"
    );
    assert!(!partial.exists(), "the partial file is gone once resumed");
    compare(&whole, &cut, args);
    // Checkpoints included, the resumed file checks clean.
    ok(tca().arg("check").arg(&cut));
}

/// Checks `got` holds `want`'s messages, and says it was resumed.
fn compare(want: &Path, got: &Path, args: &[&str]) -> u64 {
    let (a, meta_a) = messages(want);
    let (b, meta_b) = messages(got);
    let enc = if args.contains(&"json") {
        MessageEncoding::Json
    } else {
        MessageEncoding::Protobuf
    };
    let (sa, sb) = (states(&a, enc), states(&b, enc));
    assert_eq!(sa.len(), sb.len(), "{args:?}: state count");
    for (x, y) in sa.iter().zip(&sb) {
        assert_eq!(x, y, "{args:?}: step {}", x.step);
    }
    for topic in [
        topic::METRICS,
        topic::RING,
        topic::SPACETIME,
        topic::CHECKPOINT,
    ] {
        let pick = |m: &[Message]| -> Vec<Message> {
            m.iter().filter(|m| m.0 == topic).cloned().collect()
        };
        assert!(pick(&a) == pick(&b), "{args:?}: {topic} differs");
    }
    assert!(a == b, "{args:?}: message order");
    let run = |meta: &[Meta]| {
        meta.iter()
            .find(|m| m.0 == metadata::RUN)
            .unwrap()
            .1
            .clone()
    };
    let (mut ra, mut rb) = (run(&meta_a), run(&meta_b));
    // The two runs were given different --out names.
    for r in [&mut ra, &mut rb] {
        r.remove(metadata::key::COMMAND_LINE);
    }
    assert!(!ra.contains_key(metadata::key::RESUMED));
    let resumed: Vec<u64> = serde_json::from_str(&rb[metadata::key::RESUMED]).unwrap();
    ra.insert(
        metadata::key::RESUMED.into(),
        rb[metadata::key::RESUMED].clone(),
    );
    assert_eq!(ra, rb, "{args:?}: tca.run differs beyond resumed");
    assert!(resumed[0] > 0, "{args:?}: resumed from step 0");
    resumed[0]
}

#[test]
fn cut_recordings_resume_into_the_uninterrupted_file() {
    let ring = common::args("--cells 300 --vehicles 70 --warmup 30 --steps 400");
    for model in ["vdr", "emmerich-rank", "tasep", "toca"] {
        let mut args = ring.to_vec();
        args.extend(["--model", model, "--light", "150:9:5", "--ring-every", "7"]);
        args.extend(["--spacetime-every", "50", "--spacetime-rows", "80"]);
        resumes_exactly(&args, 0.6, &["--threads", "2"]);
        args.extend(["--open", "0.6:0.8"]);
        resumes_exactly(&args, 0.45, &[]);
    }
    let mut json = ring.to_vec();
    json.extend(["--encoding", "json", "--p-ramp", "0.1:0.5"]);
    resumes_exactly(&json, 0.7, &[]);
}

/// The brake-light model's lights are half its state: a resumed run must
/// restore them (its own parameters too) to give the uninterrupted file.
#[test]
fn brake_light_recordings_resume_with_their_lights() {
    resumes_exactly_in_stages(
        "--model brake-light --cells 400 --vehicles 45 --warmup 30 --steps 400 --pb 0.8 --horizon 5 --security-gap 6 --light 200:9:5 --ring-every 7",
        &[
            ("", 0.6, &[]),
            ("--open 0.6:0.8", 0.5, &[]),
            ("--encoding json", 0.55, &[]),
        ],
    );
}

/// A multi-lane ring: checkpoints hold every road lane's streams, the
/// lane-change stream and each road lane's ring order, so a run cut part
/// way and resumed is the uninterrupted file, states byte for byte, in
/// both encodings and on another thread count, with the same per-lane
/// summary (the lane averages rebuilt from the recorded states).
#[test]
fn multi_lane_recordings_resume_exactly() {
    resumes_exactly_in_stages(
        "--lanes 3 --p-change 0.7 --cells 300 --vehicles 250 --warmup 20 --steps 300 --ring-every 9",
        &[
            ("", 0.5, &["--threads", "2"]),
            (
                "--lane-change asymmetric --model brake-light --length 1",
                0.65,
                &[],
            ),
            ("--encoding json", 0.4, &[]),
        ],
    );
}

/// An open road of several road lanes (schema version 7): the states carry
/// the simulation's identities, each road lane's next identity and the
/// leavers, which the restart puts back, so a cut run resumes into the
/// uninterrupted file in both encodings, at two threads, with long
/// vehicles, a light and brake lights too.
#[test]
fn multi_lane_open_roads_resume_exactly() {
    resumes_exactly_in_stages(
        "--lanes 3 --open 0.6:0.8 --p-change 0.7 --cells 300 --vehicles 60 --warmup 20 --steps 300 --ring-every 9",
        &[
            ("", 0.5, &["--threads", "2"]),
            (
                "--length 2 --light 150:9:5 --lane-change asymmetric",
                0.6,
                &[],
            ),
            ("--encoding json", 0.45, &[]),
        ],
    );
    let brake = common::args(
        "--lanes 2 --open 0.5:0.9 --model brake-light --cells 400 --vehicles 30 --warmup 10 --steps 250 --ring-every 5",
    );
    resumes_exactly(&brake, 0.55, &["--threads", "2"]);
}

/// Vehicles longer than one cell on a ring of two road lanes: the
/// brake-light model's own L = 5 with its lights, and VDR's vehicles of 3
/// cells under a traffic light and the asymmetric rules, resume exactly
/// too.
#[test]
fn long_vehicles_on_several_road_lanes_resume_exactly() {
    let mut args = vec![
        "--lanes",
        "2",
        "--model",
        "brake-light",
        "--cells",
        "400",
        "--vehicles",
        "90",
        "--warmup",
        "10",
        "--steps",
        "250",
        "--ring-every",
        "5",
    ];
    resumes_exactly(&args, 0.5, &[]);
    args.splice(2..4, ["--length", "3", "--light", "200:9:5"]);
    args.extend(["--lane-change", "asymmetric"]);
    resumes_exactly(&args, 0.6, &["--threads", "2"]);
}

/// A run of a few seconds killed with SIGKILL part way, resumed.
#[test]
fn a_killed_run_resumes_into_the_uninterrupted_file() {
    let dir = tempfile::tempdir().unwrap();
    let args =
        common::args("--cells 400 --vehicles 90 --warmup 0 --steps 60000 --quiet --chunk-size 16K");
    let (whole, want) = uninterrupted(dir.path(), &args);
    let out = dir.path().join("killed.mcap");
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin!("tca"))
        .arg("run")
        .args(&args)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let partial: PathBuf = dir
        .path()
        .join(format!(".killed.mcap.partial-{}", child.id()));
    let killed = loop {
        if child.try_wait().unwrap().is_some() {
            break false;
        }
        if std::fs::metadata(&partial).is_ok_and(|m| m.len() > 200_000) {
            child.kill().unwrap();
            child.wait().unwrap();
            break true;
        }
        std::thread::yield_now();
    };
    if !killed {
        // The machine outran the watcher: nothing was cut, nothing to test.
        return;
    }
    let got = ok(tca().args(["run", "--resume"]).arg(&out)).stdout;
    assert_eq!(
        String::from_utf8_lossy(&got),
        String::from_utf8_lossy(&want)
    );
    assert!(compare(&whole, &out, &args) > 0);
}

/// A resumed run interrupted again leaves its file under a partial name
/// beside the earlier attempt under the final name. Resuming once more
/// continues the newer one and replaces the earlier attempt; a recording
/// of another run under that name is refused, not replaced.
#[test]
fn a_run_resumed_twice_replaces_its_earlier_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let args =
        common::args("--cells 300 --vehicles 70 --warmup 20 --steps 500 --quiet --chunk-size 4K");
    let (whole, want) = uninterrupted(dir.path(), &args);
    let bytes = std::fs::read(&whole).unwrap();
    let out = dir.path().join("run.mcap");
    let partial = dir.path().join(".run.mcap.partial-4194399");
    let earlier = &bytes[..bytes.len() * 3 / 10];
    let newer = &bytes[..bytes.len() * 6 / 10];

    // Another run's recording under the final name is not replaced.
    let other = dir.path().join("other.mcap");
    ok(tca()
        .arg("run")
        .args(&args)
        .args(["--seed", "9"])
        .arg("--out")
        .arg(&other));
    let other_bytes = std::fs::read(&other).unwrap();
    let other_cut = &other_bytes[..other_bytes.len() / 2];
    std::fs::write(&out, other_cut).unwrap();
    std::fs::write(&partial, newer).unwrap();
    refused(
        &["run", "--resume", out.to_str().unwrap()],
        "already exists",
    );
    assert_eq!(std::fs::read(&out).unwrap(), other_cut);
    assert_eq!(std::fs::read(&partial).unwrap(), newer);

    std::fs::write(&out, earlier).unwrap();
    let got = ok(tca().args(["run", "--resume"]).arg(&out)).stdout;
    assert_eq!(
        String::from_utf8_lossy(&got),
        String::from_utf8_lossy(&want)
    );
    assert!(!partial.exists(), "the partial file is gone once resumed");
    let from = compare(&whole, &out, &args);
    assert!(
        from as f64 > 0.45 * 520.0,
        "continued the newer attempt, not the earlier: from step {from}"
    );
}

#[test]
fn complete_recordings_missing_ones_and_conflicting_flags_are_refused() {
    let (dir, whole) = common::temp("whole.mcap");
    let args = common::args("--cells 200 --vehicles 50 --warmup 10 --steps 300 --quiet");
    ok(tca().arg("run").args(&args).arg("--out").arg(&whole));
    let w = whole.to_str().unwrap();
    refused(&["run", "--resume", w], "is a complete recording");
    refused(&["run", "--resume", w, "--cells", "10"], "--cells");
    refused(&["run", "--resume", w, "--seed", "3"], "--seed");
    refused(&["run", "--resume", w, "--out", "x.mcap"], "--out");
    refused(
        &["run", "--resume", w, "--chunk-size", "1M"],
        "--chunk-size",
    );
    let missing = dir.path().join("none.mcap");
    refused(
        &["run", "--resume", missing.to_str().unwrap()],
        "nor a partial file",
    );
    // A folder is there, but is no recording to continue.
    let err = refused(
        &["run", "--resume", dir.path().to_str().unwrap()],
        "is not a regular file",
    );
    assert!(!err.contains("neither"), "{err}");
}

/// `tca sweep --record` over a folder where a killed sweep left a point's
/// partial recording continues that recording instead of starting it
/// again, into the file the uninterrupted sweep wrote: one road lane, and
/// a ring of two road lanes (whose continuation restores the lane-change
/// stream and the per-lane averages of the summary).
#[test]
fn a_sweep_resumes_its_killed_points() {
    for (line, name) in [
        (
            "--cells 1000 --densities 0.1,0.5 --steps 4000 --warmup 10",
            "vdr_K1000_vmax5_p0-0.5_p-0.01_random-zero_seed1_N0500.mcap",
        ),
        (
            "--models stca --p 0.5 --lanes 2 --cells 500 --densities 0.1,0.5 --steps 4000 --warmup 10",
            "stca_K500_vmax5_p0-0.5_p-0.5_lanes-2-symmetric_random-zero_seed1_N0500.mcap",
        ),
    ] {
        let (dir, runs) = common::temp("runs");
        let grid = common::args(line);
        let rec = ["--record", runs.to_str().unwrap()];
        let sweep = |out: &str| {
            ok(tca().arg("sweep").args(&grid).args(rec).args([
                "--out",
                dir.path().join(out).to_str().unwrap(),
                "--quiet",
                "--force",
            ]));
            std::fs::read_to_string(dir.path().join(out).join("fundamental.csv")).unwrap()
        };
        let first = sweep("a");
        let whole = dir.path().join("whole.mcap");
        std::fs::rename(runs.join(name), &whole).unwrap();
        let bytes = std::fs::read(&whole).unwrap();
        let partial = runs.join(format!(".{name}.partial-4194399"));
        std::fs::write(&partial, &bytes[..bytes.len() * 6 / 10]).unwrap();
        assert_eq!(sweep("b"), first, "{line}");
        assert!(
            !partial.exists(),
            "{line}: the partial recording is gone once resumed"
        );
        assert!(compare(&whole, &runs.join(name), &grid) > 0);
    }
}
