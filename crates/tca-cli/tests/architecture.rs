//! The checkable parts of ARCHITECTURE.md: which crate may depend on which,
//! and that every crate refuses `unsafe` blocks without a SAFETY comment.
//! Read from the crates' own manifests and sources, so a new crate is
//! covered as soon as it exists under `crates/`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn crates_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("crates/")
        .to_path_buf()
}

/// Every workspace crate with the workspace crates it depends on (normal
/// and build dependencies; dev-dependencies may reach further, e.g. a
/// test that records in order to analyse).
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut crates = BTreeMap::new();
    for entry in std::fs::read_dir(crates_dir()).unwrap() {
        let manifest = entry.unwrap().path().join("Cargo.toml");
        let Ok(text) = std::fs::read_to_string(&manifest) else {
            continue;
        };
        let doc: toml::Table = text.parse().unwrap();
        let name = doc["package"]["name"].as_str().unwrap().to_string();
        let mut deps = BTreeSet::new();
        for section in ["dependencies", "build-dependencies"] {
            if let Some(t) = doc.get(section).and_then(|s| s.as_table()) {
                deps.extend(t.keys().filter(|k| k.starts_with("tca-")).cloned());
            }
        }
        crates.insert(name, deps);
    }
    crates
}

/// The workspace crates `name` depends on, directly or not.
fn reach(g: &BTreeMap<String, BTreeSet<String>>, name: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![name.to_string()];
    while let Some(c) = todo.pop() {
        for d in &g[&c] {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn the_workspace_is_the_crates_the_architecture_names() {
    let g = graph();
    for name in [
        "tca-sim",
        "tca-schema",
        "tca-record",
        "tca-check",
        "tca-analyse",
        "tca-cli",
    ] {
        assert!(g.contains_key(name), "{name} missing from crates/: {g:?}");
    }
}

#[test]
fn the_simulation_and_the_format_depend_on_no_other_tca_crate() {
    let g = graph();
    assert_eq!(g["tca-sim"], BTreeSet::new(), "tca-sim is pure computation");
    assert_eq!(
        g["tca-schema"],
        BTreeSet::new(),
        "tca-schema is the format alone"
    );
}

#[test]
fn the_output_writer_depends_on_no_other_tca_crate_and_the_study_layer_not_on_the_cli() {
    let g = graph();
    assert_eq!(
        g["tca-output"],
        BTreeSet::new(),
        "tca-output is file rules alone"
    );
    assert!(g["tca-analyse"].contains("tca-output"));
    assert!(g["tca-study"].contains("tca-output"));
    assert!(g["tca-cli"].contains("tca-study"));
}

#[test]
fn recorder_and_analyser_do_not_depend_on_each_other() {
    let g = graph();
    assert!(!reach(&g, "tca-record").contains("tca-analyse"));
    assert!(!reach(&g, "tca-analyse").contains("tca-record"));
    // Both read and write the same format crate.
    assert!(g["tca-record"].contains("tca-schema"));
    assert!(reach(&g, "tca-analyse").contains("tca-schema"));
}

#[test]
fn only_the_cli_depends_on_every_crate_and_nothing_depends_on_it() {
    let g = graph();
    let libraries: BTreeSet<String> = g.keys().filter(|c| *c != "tca-cli").cloned().collect();
    assert_eq!(
        reach(&g, "tca-cli"),
        libraries,
        "tca-cli reaches every library"
    );
    for (name, deps) in &g {
        assert!(!deps.contains("tca-cli"), "{name} depends on the CLI");
        if name != "tca-cli" {
            assert_ne!(reach(&g, name), libraries, "{name} depends on everything");
        }
    }
}

#[test]
fn the_simulation_crate_touches_no_files_and_no_formats() {
    let src = crates_dir().join("tca-sim/src");
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        for word in ["std::fs", "File::", "mcap", "clap", "serde_json"] {
            assert!(
                !text.contains(word),
                "{} mentions {word}: tca-sim is pure computation",
                path.display()
            );
        }
    }
}

/// Every crate root denies `unsafe` blocks without a `// SAFETY:` comment,
/// so clippy (run with `-D warnings` in CI) fails on one.
#[test]
fn every_crate_denies_undocumented_unsafe_blocks() {
    for name in graph().keys() {
        let dir = crates_dir().join(name).join("src");
        let roots: Vec<PathBuf> = ["lib.rs", "main.rs"]
            .iter()
            .map(|f| dir.join(f))
            .filter(|p| p.exists())
            .collect();
        assert!(!roots.is_empty(), "{name} has no crate root");
        for root in roots {
            let text = std::fs::read_to_string(&root).unwrap();
            assert!(
                text.lines()
                    .any(|l| l.trim() == "#![deny(clippy::undocumented_unsafe_blocks)]"),
                "{} lacks #![deny(clippy::undocumented_unsafe_blocks)]",
                root.display()
            );
        }
    }
}
