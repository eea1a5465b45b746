//! `tca check FILE.mcap`: verifies a recording (library: `tca-check`) and
//! lists its problems, each with its step.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::anyhow;
use clap::Args;
use tca_check::Report;

use crate::error::{CliResult, usage};

/// Arguments of `tca check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The recording to verify.
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// List at most this many problems (all are counted).
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub max_problems: usize,
    /// Print the report as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Opens a recording for reading, with its size; a missing or unreadable
/// file is a usage error. Anything but a regular file is refused before it
/// is opened: opening a FIFO without a writer would block forever.
pub fn open(path: &Path) -> CliResult<(BufReader<File>, u64)> {
    let meta = std::fs::metadata(path)
        .map_err(|e| usage(format!("cannot open {}: {e}", path.display())))?;
    if !meta.is_file() {
        return Err(usage(format!("{} is not a regular file", path.display())));
    }
    let file =
        File::open(path).map_err(|e| usage(format!("cannot open {}: {e}", path.display())))?;
    let meta = file
        .metadata()
        .map_err(|e| usage(format!("cannot read {}: {e}", path.display())))?;
    if !meta.is_file() {
        return Err(usage(format!("{} is not a file", path.display())));
    }
    Ok((BufReader::with_capacity(1 << 16, file), meta.len()))
}

/// Runs `tca check`: exit status 0 if the recording is clean, 1 if not.
pub fn run(args: &CheckArgs) -> CliResult {
    let (src, len) = open(&args.file)?;
    let report = tca_check::check(src, len, args.max_problems);
    if args.json {
        crate::stdout::outln!("{}", json(&args.file, &report))?;
    } else {
        crate::stdout::out!("{}", text(&args.file, &report))?;
    }
    if report.is_clean() {
        Ok(())
    } else {
        Err(anyhow!(
            "{}: {} problem{} ({})",
            args.file.display(),
            report.total(),
            if report.total() == 1 { "" } else { "s" },
            counts(&report)
        )
        .into())
    }
}

fn counts(r: &Report) -> String {
    r.counts
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What the file holds, in one line.
pub fn describe(r: &Report) -> String {
    let steps = match r.last_step {
        Some(last) => format!(
            "{} (last step {last})",
            crate::words::count(r.states, "step")
        ),
        None => "no steps".to_string(),
    };
    let mut parts = vec![steps];
    if let Some(k) = r.cells {
        parts.push(crate::words::count(u64::from(k), "cell"));
    }
    match r.vehicles {
        Some(n) if r.open => parts.push(format!(
            "open road, {} at the first step",
            crate::words::count(n as u64, "vehicle")
        )),
        Some(n) => parts.push(crate::words::count(n as u64, "vehicle")),
        None => {}
    }
    if let Some(m) = &r.model {
        parts.push(format!("model {m}"));
    }
    parts.push(
        if r.recovered {
            "recovered"
        } else if !r.complete {
            "not finished"
        } else if r.interrupted == Some(true) {
            "finished, interrupted"
        } else {
            "finished"
        }
        .to_string(),
    );
    parts.join(", ")
}

fn text(path: &Path, r: &Report) -> String {
    let mut out = format!("{}: {}\n", path.display(), describe(r));
    for note in &r.notes {
        out.push_str(&format!("note: {note}\n"));
    }
    for p in &r.problems {
        out.push_str(&format!("{p}\n"));
    }
    let listed = r.problems.len() as u64;
    if r.total() > listed {
        out.push_str(&format!("... and {} more\n", r.total() - listed));
    }
    if r.is_clean() {
        out.push_str("ok: no problems\n");
    }
    out
}

fn json(path: &Path, r: &Report) -> serde_json::Value {
    let problems: Vec<_> = r
        .problems
        .iter()
        .map(|p| serde_json::json!({"step": p.step, "kind": p.kind.name(), "message": p.message}))
        .collect();
    serde_json::json!({
        "file": path.display().to_string(),
        "clean": r.is_clean(),
        "total": r.total(),
        "counts": r.counts,
        "problems": problems,
        "steps": r.states,
        "last_step": r.last_step,
        "cells": r.cells,
        "vehicles": r.vehicles,
        "open": r.open,
        "model": r.model,
        "complete": r.complete,
        "interrupted": r.interrupted,
        "recovered": r.recovered,
        "messages": r.messages,
        "notes": r.notes,
    })
}
