//! `tca recover DAMAGED.mcap --out FIXED.mcap`: a finished, indexed copy
//! of the complete steps that survived a kill or damage (library:
//! `tca-check`).

use std::fs;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{Context, anyhow};
use clap::Args;
use tca_check::{ReadOptions, Recovery, read_records};

use crate::check::open;
use crate::error::CliResult;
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
    output::check_new(&args.out, args.force)?;
    // Written under a temporary name: a failure (a full disk) leaves no
    // file that looks finished. An existing device or pipe (`--force`) is
    // written in place: renaming over it would replace the device.
    let in_place = output::is_special(&args.out);
    let tmp = if in_place {
        args.out.clone()
    } else {
        output::temp_path(&args.out)
    };
    let result = (|| -> anyhow::Result<tca_check::RecoverReport> {
        let file = fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(!in_place)
            .open(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        let library = format!("tca {} (recover)", env!("CARGO_PKG_VERSION"));
        let mut rec = Recovery::new(
            BufWriter::with_capacity(1 << 16, file),
            CHUNK_SIZE,
            &library,
        )?;
        let pass = read_records(src, &ReadOptions::for_len(len), |r| {
            rec.record(&r);
            if rec.failed() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        let (mut w, report) = rec.finish(&pass)?;
        w.flush()
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        if !in_place {
            w.get_ref()
                .sync_all()
                .with_context(|| format!("cannot flush {}", tmp.display()))?;
        }
        if report.steps == 0 {
            return Err(anyhow!(
                "{}: no complete step to recover ({})",
                args.file.display(),
                report.source_ending
            ));
        }
        if !in_place {
            fs::rename(&tmp, &args.out).with_context(|| {
                format!("cannot move {} to {}", tmp.display(), args.out.display())
            })?;
        }
        Ok(report)
    })();
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            if !in_place {
                let _ = fs::remove_file(&tmp);
            }
            return Err(e.into());
        }
    };
    println!(
        "recovered {} complete steps (last step {}) of {} into {}; {} messages of incomplete steps left out; source: {}",
        report.steps,
        report.last_step.map(|s| s.to_string()).unwrap_or_default(),
        args.file.display(),
        args.out.display(),
        report.dropped,
        report.source_ending
    );
    Ok(())
}
