//! The command line's surface is the same everywhere (README, the exit
//! status table): an output path of the wrong kind is bad usage refused
//! before any work, in every command that writes.

mod common;

use std::path::Path;

use common::{args, refused};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A folder output named as an existing regular file is refused with
/// status 2 and one line naming the flag and the path, and nothing is
/// written (no `partials/`, no recordings folder), in every mode of
/// `tca sweep` and `tca analyse`.
#[test]
fn a_file_where_an_output_folder_is_wanted_is_bad_usage() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let file = d("a-file");
    std::fs::write(&file, b"precious").unwrap();
    let rec = d("run.mcap");
    common::succeeds(
        &[
            &args("run --cells 50 --density 0.2 --warmup 0 --steps 5 --quiet --out")[..],
            &[s(&rec)],
        ]
        .concat(),
    );
    fn sweep<'a>(extra: &[&'a str]) -> Vec<&'a str> {
        let grid = args("sweep --cells 50 --densities 0.1 --warmup 0 --steps 5 --quiet");
        [&grid[..], extra].concat()
    }
    let other = d("sweep");
    let (f, r, other) = (s(&file), s(&rec), s(&other));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (sweep(&["--out", f]), "--out"),
        (sweep(&["--out", f, "--shard", "0/2"]), "--out"),
        (sweep(&["--out", f, "--merge", "1"]), "--out"),
        (
            sweep(&["--out", f, "--engine", "slurm", "--dry-run"]),
            "--out",
        ),
        (sweep(&["--out", other, "--record", f]), "--record"),
        (
            sweep(&["--out", other, "--record", f, "--shard", "0/2"]),
            "--record",
        ),
        (vec!["analyse", r, "--out", f], "--out"),
        (vec!["analyse", "--batch", r, "--out", f], "--out"),
        (
            vec!["analyse", "--batch", r, "--out", f, "--shard", "0/1"],
            "--out",
        ),
        (
            vec!["analyse", "--batch", r, "--out", f, "--merge", "1"],
            "--out",
        ),
    ];
    for (argv, flag) in &cases {
        let err = refused(argv, &format!("{flag} {f} is not a folder"));
        assert!(err.contains("name a folder"), "{argv:?}: {err}");
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"precious");
    let mut left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["a-file", "run.mcap"], "nothing else was written");
}

/// A flag typed in a mode where it does nothing is refused with status 2
/// and one line naming it, even when the value typed is its default; in
/// the mode where it acts, the same flag is taken.
#[test]
fn a_flag_typed_where_it_does_nothing_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let rec = d("run.mcap");
    common::succeeds(
        &[
            &args("run --cells 50 --density 0.2 --warmup 0 --steps 5 --quiet --out")[..],
            &[s(&rec)],
        ]
        .concat(),
    );
    let r = s(&rec);
    let out = d("out");
    let o = s(&out);
    let sweep = "sweep --cells 50 --densities 0.1 --warmup 0 --steps 5";
    let cases: Vec<(String, &str)> = vec![
        (
            format!("run --cells 50 --steps 5 --init-from {r} --init jam"),
            "--init is refused with --init-from",
        ),
        (
            format!("run --cells 50 --steps 5 --init-from {r} --init-speed random"),
            "--init-speed is refused with --init-from",
        ),
        (
            format!("analyse {r} --out {o} --gap-rows 11"),
            "--gap-rows is for --batch only",
        ),
        (
            format!("analyse {r} --out {o} --time-max 10"),
            "--time-max is for --batch only",
        ),
        (
            format!("analyse {r} --out {o} --shards 2"),
            "--shards is for --engine slurm only",
        ),
        (
            format!("analyse {r} --out {o} --dry-run"),
            "--dry-run is for --engine slurm only",
        ),
        (
            format!("analyse {r} --out {o} --partition short"),
            "--partition is for --engine slurm only",
        ),
        (
            format!("analyse --batch {r} --out {o} --partition short"),
            "--partition is for --engine slurm only",
        ),
        (
            format!("analyse --batch {r} --out {o} --colour stopped"),
            "--colour is for one recording",
        ),
        (
            format!("analyse --batch {r} --out {o} --no-plots"),
            "--no-plots is for one recording",
        ),
        (
            format!("analyse --batch {r} --out {o} --segment 30"),
            "--segment is for one recording",
        ),
        (
            format!("analyse --batch {r} --out {o} --engine slurm --shard 0/2"),
            "--shard is refused with --engine slurm",
        ),
        (
            format!("analyse {r} --out {o} --period 60"),
            "--period is for --detector only",
        ),
        (
            format!("analyse {r} --out {o} --repeat 3"),
            "--repeat is for --bench only",
        ),
        (
            format!("analyse {r} --bench --out {o}"),
            "--out is refused with --bench",
        ),
        (
            format!("analyse {r} --out {o} --no-order --segment 30"),
            "--segment is refused with --no-order",
        ),
        (
            format!("analyse {r} --out {o} --no-spacetime --colour speed"),
            "--colour is refused with --no-spacetime",
        ),
        (
            format!("analyse {r} --out {o} --no-jams --jam-min 3"),
            "--jam-min is refused with --no-jams",
        ),
        (
            format!("{sweep} --out {o} --shards 2"),
            "--shards is for --engine slurm only",
        ),
        (
            format!("{sweep} --out {o} --tca-bin tca"),
            "--tca-bin is for --engine slurm only",
        ),
        (
            format!("{sweep} --out {o} --engine slurm --dry-run --record {o}-runs"),
            "--record is for --engine local only",
        ),
        (
            format!("{sweep} --out {o} --engine slurm --dry-run --threads 2"),
            "--threads is for --engine local only",
        ),
        (
            format!("{sweep} --out {o} --engine slurm --dry-run --shard 0/2"),
            "--shard is for --engine local only",
        ),
        (
            format!("{sweep} --out {o} --merge 1 --record {o}-runs"),
            "--record is refused with --merge",
        ),
    ];
    for (line, reason) in &cases {
        refused(&args(line), reason);
    }
    assert!(!out.exists(), "a refused command wrote nothing");
    // The same flags where they act, and the flags left to their defaults.
    for line in [
        format!("run --cells 50 --steps 5 --init-from {r} --vehicles 12"),
        "run --cells 50 --steps 5 --init jam --init-speed random".to_string(),
        format!(
            "analyse {r} --out {o} --force --colour speed --segment 30 --detector 3 --period 60"
        ),
        format!("analyse --batch {r} --out {o} --force --gap-rows 11 --time-max 10 --no-order"),
        format!("analyse {r} --bench --repeat 1"),
        format!("{sweep} --out {o} --force --quiet --threads 2 --record {o}-runs"),
        format!("{sweep} --out {o} --force --engine slurm --dry-run --shards 1 --tca-bin tca"),
    ] {
        common::succeeds(&args(&line));
    }
}

/// Starts a sweep into `out` that would take hours and returns it once its
/// staging folder is there (the set's lock is held from then on).
fn endless_sweep(out: &Path) -> (std::process::Child, std::path::PathBuf) {
    let child = std::process::Command::new(assert_cmd::cargo::cargo_bin!("tca"))
        .args(args(
            "sweep --cells 20000 --densities 0.5 --warmup 0 --steps 1000000000 --threads 1 --quiet --out",
        ))
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stage = out.join(format!(".tca-sweep.partial-{}", child.id()));
    while !stage.is_dir() {
        std::thread::yield_now();
    }
    (child, stage)
}

/// A sweep stopped by SIGTERM exits with status 1 and says so in one line.
/// It leaves its staging folder and its lock file;
/// neither stands in the way of the next sweep into that folder, which
/// needs no --force (the folder holds no outputs) and removes them. While
/// a sweep runs, a second one is refused with the first one's process
/// named.
#[test]
fn a_killed_sweep_leaves_nothing_in_the_way_of_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = s(&out);
    let small = format!("sweep --cells 50 --densities 0.1 --warmup 0 --steps 5 --quiet --out {o}");
    let (running, stage) = endless_sweep(&out);
    let err = common::fails_with(&args(&small), 1);
    let holder = format!("process {} holds", running.id());
    assert!(err.contains(o) && err.contains(&holder), "{err}");
    std::process::Command::new("kill")
        .args(["-TERM", &running.id().to_string()])
        .status()
        .unwrap();
    // Stopped as a run is: status 1 and one line saying so.
    let stopped = running.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&stopped.stderr);
    assert_eq!(stopped.status.code(), Some(1), "{said}");
    assert_eq!(
        said.trim_end(),
        "error: the sweep was stopped by a signal before its results were written"
    );
    let lock = out.join(".tca-sweep.lock");
    assert!(
        stage.is_dir() && lock.exists(),
        "what the killed sweep left"
    );
    common::succeeds(&args(&small));
    assert!(out.join("fundamental.csv").is_file());
    assert!(
        !stage.exists(),
        "the dead sweep's staging folder is removed"
    );
    assert!(
        !lock.exists(),
        "the lock file goes with the sweep that took it"
    );
}

/// A model parameter typed for a sweep none of whose models takes it, and
/// a lane-change parameter with `--lane-change none`, would be without
/// effect: refused (status 2), as `tca run` refuses them. Where one model
/// or one rule set of the sweep takes it, it is taken.
#[test]
fn a_parameter_nothing_takes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = s(&out);
    let sweep =
        format!("sweep --cells 50 --densities 0.1 --warmup 0 --steps 5 --quiet --force --out {o}");
    for (extra, said) in [
        (
            "--models vdr --ps 0.3",
            "--ps does not apply to any model of the sweep (vdr)",
        ),
        (
            "--models stca,fi --p0 0.3",
            "--p0 does not apply to any model of the sweep (stca, fi)",
        ),
        (
            "--models vdr --horizon 3",
            "--horizon does not apply to any model of the sweep (vdr)",
        ),
        (
            "--lanes 2 --lane-change none --p-change 0.5",
            "sweep: p_change does nothing with lane_change none (no vehicle changes lanes)",
        ),
    ] {
        let err = common::fails_with(&args(&format!("{sweep} {extra}")), 2);
        assert_eq!(err.trim_end(), format!("error: {said}"), "{extra}");
    }
    let err = common::fails_with(
        &args("run --cells 50 --steps 5 --lanes 2 --lane-change none --ell-plus 2"),
        2,
    );
    assert_eq!(
        err.trim_end(),
        "error: --ell-plus does nothing with --lane-change none (no vehicle changes lanes)"
    );
    for extra in [
        "--models vdr,bjh --ps 0.3",
        "--models stca --p 0.3",
        "--lanes 2 --lane-change none,symmetric --ell-plus 2",
        "--lanes 2 --lane-change none",
    ] {
        common::succeeds(&args(&format!("{sweep} {extra}")));
    }
}
