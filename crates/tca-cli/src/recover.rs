//! `tca recover DAMAGED.mcap --out FIXED.mcap`: a finished, indexed copy
//! of the complete steps that survived a kill or damage (library:
//! `tca-check`).

use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::anyhow;
use clap::Args;
use tca_check::{ReadOptions, Recovery, read_records};

use crate::check::open;
use crate::error::{CliResult, usage};
use crate::output;

/// Chunk size of the copy: the recorder's default.
const CHUNK_SIZE: u64 = 4 << 20;

/// Arguments of `tca recover`.
#[derive(Debug, Clone, Args)]
pub struct RecoverArgs {
    /// The damaged or truncated recording.
    #[arg(value_name = "DAMAGED.mcap")]
    pub file: PathBuf,
    /// Where to write the finished copy (refused if it exists, unless --force).
    #[arg(long, value_name = "FIXED.mcap")]
    pub out: PathBuf,
    /// Overwrite --out if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Runs `tca recover`.
pub fn run(args: &RecoverArgs) -> CliResult {
    let (src, len) = open(&args.file)?;
    if std::path::absolute(&args.file).ok() == std::path::absolute(&args.out).ok() {
        return Err(usage("--out must name another file than the damaged one"));
    }
    let (target, file) = output::Output::create(&args.out, args.force)?;
    let library = format!("tca {} (recover)", env!("CARGO_PKG_VERSION"));
    let mut rec = Recovery::new(
        BufWriter::with_capacity(1 << 16, file),
        CHUNK_SIZE,
        &library,
    )
    .map_err(|e| anyhow!("{e}"))?;
    let pass = read_records(src, &ReadOptions::for_len(len), |r| {
        rec.record(&r);
        if rec.failed() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    let (mut w, report) = rec.finish(&pass).map_err(|e| anyhow!("{e}"))?;
    let write_err = |e: std::io::Error| output::io_error("cannot write", &args.out, &e);
    w.flush().map_err(write_err)?;
    if !output::is_special(&args.out) {
        w.get_ref().sync_all().map_err(write_err)?;
    }
    drop(w);
    if report.steps == 0 {
        return Err(anyhow!(
            "{}: no complete step to recover ({})",
            args.file.display(),
            report.source_ending
        )
        .into());
    }
    target.commit()?;
    crate::stdout::outln!(
        "recovered {} (last step {}) of {} into {}; {} of incomplete steps left out; source: {}",
        crate::words::count(report.steps, "complete step"),
        report.last_step.map(|s| s.to_string()).unwrap_or_default(),
        args.file.display(),
        args.out.display(),
        crate::words::count(report.dropped, "message"),
        report.source_ending
    )?;
    if let Some(why) = &report.run_problem {
        eprintln!(
            "warning: {}: {why}; tca.run copied as it is (`tca check` will name it)",
            args.file.display()
        );
    }
    Ok(())
}
