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
