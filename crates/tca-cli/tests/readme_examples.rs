//! Every `tca` command line of README.md's `sh` code blocks runs, in README
//! order, in one temporary folder, and exits with status 0: the README's
//! examples are runnable as written. What the test changes or provides:
//!
//! - A block right after `<!-- not run by tests: REASON -->` is skipped
//!   (a Slurm cluster, job scripts, a very large recording).
//! - Only lines that start with `tca` (or a shell `for` loop over `tca`)
//!   run, through `sh -c`, with this build's `tca` first on PATH; `cargo`,
//!   `bash`, `rerun` and `tools/` lines are not ours to run here.
//! - `tca sweep` runs at most 100 measured and 10 warm-up steps (its
//!   examples are fundamental diagrams of up to 600 points).
//! - `study.toml` is the README's spec file (its `toml` block), and
//!   `killed.mcap` a recording cut in half, as a hard kill leaves it.

use std::path::{Path, PathBuf};
use std::process::Command;

const MAX_SWEEP_STEPS: u64 = 100;
const MAX_SWEEP_WARMUP: u64 = 10;

/// A command line of the README: where it is and what it says.
struct Example {
    line: usize,
    text: String,
}

/// The `tca` command lines of the README's `sh` blocks (continuation lines
/// joined, comments dropped), and its `toml` spec.
fn examples(readme: &str) -> (Vec<Example>, String) {
    let mut out = Vec::new();
    let mut toml = String::new();
    let mut skip_next = false;
    let mut block: Option<&str> = None;
    let mut pending: Option<Example> = None;
    let mut toml_done = false;
    for (i, line) in readme.lines().enumerate() {
        let trimmed = line.trim();
        if let Some(kind) = block {
            if trimmed == "```" {
                toml_done |= kind == "toml";
                block = None;
                continue;
            }
            match kind {
                "sh" => {
                    let (text, more) = match line.trim_end().strip_suffix('\\') {
                        Some(t) => (t, true),
                        None => (line, false),
                    };
                    let text = strip_comment(text);
                    match &mut pending {
                        Some(p) => {
                            p.text.push(' ');
                            p.text.push_str(text.trim());
                        }
                        None => {
                            pending = Some(Example {
                                line: i + 1,
                                text: text.trim().to_string(),
                            })
                        }
                    }
                    if !more {
                        let e = pending.take().unwrap();
                        if e.text.starts_with("tca ")
                            || e.text == "tca"
                            || (e.text.starts_with("for ") && e.text.contains("do tca "))
                        {
                            out.push(e);
                        }
                    }
                }
                "toml" if !toml_done => {
                    toml.push_str(line);
                    toml.push('\n');
                }
                _ => {}
            }
            continue;
        }
        if let Some(kind) = trimmed.strip_prefix("```") {
            if skip_next {
                block = Some("skipped");
                skip_next = false;
            } else {
                block = Some(match kind {
                    "sh" => "sh",
                    "toml" => "toml",
                    _ => "other",
                });
            }
        } else if let Some(rest) = trimmed.strip_prefix("<!-- not run by tests:") {
            assert!(
                rest.trim_end_matches("-->").trim().len() > 3,
                "README.md:{}: a skipped block says why",
                i + 1
            );
            skip_next = true;
        } else if !trimmed.is_empty() {
            skip_next = false;
        }
    }
    (out, toml)
}

/// A shell line without its trailing `# comment` (a `#` after a space).
fn strip_comment(line: &str) -> &str {
    match line.find(" #") {
        Some(i) => &line[..i],
        None => line,
    }
}

/// `tca sweep` with its steps and warm-up capped.
fn small(text: &str) -> String {
    if !text.starts_with("tca sweep") {
        return text.to_string();
    }
    let mut words: Vec<String> = text.split_whitespace().map(String::from).collect();
    for (flag, cap) in [("--steps", MAX_SWEEP_STEPS), ("--warmup", MAX_SWEEP_WARMUP)] {
        match words.iter().position(|w| w == flag) {
            Some(i) => {
                let given: u64 = words[i + 1].parse().unwrap();
                words[i + 1] = given.min(cap).to_string();
            }
            None => words.extend([flag.to_string(), cap.to_string()]),
        }
    }
    words.join(" ")
}

fn bin_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_tca"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A recording cut in half, as a hard kill leaves it: small chunks, so
/// complete ones come before the cut.
fn cut_recording(path: &Path) {
    let whole = path.with_extension("whole.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_tca"))
        .args([
            "run",
            "--cells",
            "1000",
            "--density",
            "0.2",
            "--steps",
            "2000",
        ])
        .args(["--chunk-size", "64K", "--quiet", "--out"])
        .arg(&whole)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&whole).unwrap();
    std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(whole).unwrap();
}

#[test]
fn the_readme_lists_its_examples() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).unwrap();
    let (found, toml) = examples(&readme);
    // The parser finds what it should: joined lines, loops, the spec.
    assert!(found.len() >= 20, "{} examples", found.len());
    assert!(
        found
            .iter()
            .any(|e| e.text.starts_with("tca run --model vdr --cells 1000")
                && e.text.contains("--summary out.json"))
    );
    assert!(found.iter().any(|e| e.text.starts_with("for i in")));
    assert!(
        !found.iter().any(|e| e.text.contains("/shared/")),
        "Slurm blocks skipped"
    );
    assert!(
        !found.iter().any(|e| e.text.contains("#")),
        "comments dropped"
    );
    assert!(
        toml.contains("models = ") && toml.contains("steps = "),
        "{toml}"
    );
    assert_eq!(
        small("tca sweep --steps 10000 --out x"),
        "tca sweep --steps 100 --out x --warmup 10"
    );
    assert_eq!(small("tca run --steps 10000"), "tca run --steps 10000");
}

#[test]
fn every_readme_example_runs() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).unwrap();
    let (found, toml) = examples(&readme);
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("study.toml"), &toml).unwrap();
    let path = format!(
        "{}:{}",
        bin_dir().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut failures = Vec::new();
    for e in &found {
        let killed = dir.path().join("killed.mcap");
        if e.text.contains("killed.mcap") && !killed.exists() {
            cut_recording(&killed);
        }
        let text = small(&e.text);
        let o = Command::new("sh")
            .arg("-c")
            .arg(&text)
            .current_dir(dir.path())
            .env("PATH", &path)
            .output()
            .unwrap();
        if !o.status.success() {
            failures.push(format!(
                "README.md:{}: `{text}`: status {:?}: {}",
                e.line,
                o.status.code(),
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} README examples failed:\n{}",
        failures.len(),
        found.len(),
        failures.join("\n")
    );
}
