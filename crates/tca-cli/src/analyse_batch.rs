//! Sharded batch analyses and their Slurm job arrays.
//!
//! A batch of R recordings (the expanded input list, in the order a local
//! batch reads it) splits into N shards: shard I analyses recordings I,
//! I + N, I + 2N, ... and writes their results, each tagged with its index,
//! to `OUT/partials/` as one JSON file. The merge puts them back in input
//! order and hands them to the same output code as a local batch
//! (`tca_analyse::write_batch`), so the outputs are byte-identical.
//!
//! Partial files are named after a fingerprint of what decides their
//! content: every recording (absolute path, size, modification time) and
//! the analysis window and cell range. Partials of another input list, of
//! re-recorded files or of another window never mix in. The output-only
//! options (`--time-class`, `--gap-rows`, `--time-max`) are not part of it:
//! the merge may draw the heat maps differently without analysing again.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::{Deserialize, Serialize};
use tca_analyse::{BatchOptions, RecordingResult};

use crate::error::{CliError, CliResult, usage};
use crate::output;
use crate::slurm::{self, ArrayJob, SlurmArgs, sh};

/// What every partial file says it is.
const FORMAT: &str = "tca analyse batch partial 1";

/// One shard's results.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Partial {
    format: String,
    fingerprint: String,
    shard: usize,
    shards: usize,
    /// Recordings in the whole batch.
    recordings: usize,
    results: Vec<Indexed>,
}

/// A recording's result and its place in the input list.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Indexed {
    index: usize,
    result: RecordingResult,
}

/// A batch: its recordings and options.
#[derive(Debug, Clone)]
pub struct Batch {
    /// The inputs as given (files and folders).
    pub inputs: Vec<PathBuf>,
    /// The recordings, expanded, in input order.
    pub files: Vec<PathBuf>,
    /// Analysis and output options.
    pub opts: BatchOptions,
    /// Output folder.
    pub out: PathBuf,
}

impl Batch {
    /// Expands the inputs; an empty batch is an error.
    pub fn new(inputs: &[PathBuf], out: &Path, opts: BatchOptions) -> CliResult<Self> {
        let files = tca_analyse::batch::expand_inputs(inputs).map_err(|e| usage(e.to_string()))?;
        if files.is_empty() {
            return Err(usage("--batch: no .mcap recordings found"));
        }
        Ok(Self {
            inputs: inputs.to_vec(),
            files,
            opts,
            out: out.to_path_buf(),
        })
    }

    /// The fingerprint of the recordings and of the options that change
    /// their results.
    pub fn fingerprint(&self) -> CliResult<String> {
        let mut text = format!("{FORMAT}\n");
        for f in &self.files {
            let abs =
                std::path::absolute(f).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
            let meta = std::fs::metadata(f)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", f.display()))?;
            let modified = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                .map(|d| d.as_nanos());
            let _ = writeln!(text, "{}\t{}\t{modified:?}", abs.display(), meta.len());
        }
        let r = &self.opts.run;
        let _ = writeln!(text, "from={:?} to={:?} cells={:?}", r.from, r.to, r.cells);
        Ok(slurm::fnv1a(&text))
    }

    fn partial_path(&self, fp: &str, i: usize, n: usize) -> PathBuf {
        self.out
            .join("partials")
            .join(format!("{fp}-shard-{i}-of-{n}.json"))
    }
}

/// Analyses shard I of N; a shard whose partial file exists is complete
/// and skipped unless `force`.
pub fn run_shard(batch: &Batch, (i, n): (usize, usize), force: bool) -> CliResult {
    let fp = batch.fingerprint()?;
    let path = batch.partial_path(&fp, i, n);
    if path.exists() && !force {
        eprintln!(
            "shard {i}/{n} already complete ({}); skipping",
            path.display()
        );
        return Ok(());
    }
    let partials = path.parent().expect("partials folder");
    std::fs::create_dir_all(partials)
        .map_err(|e| output::io_error("cannot create folder", partials, &e))?;
    // Claimed before the work: a second run of this shard fails at once.
    let (target, file) = output::Output::create(&path, true)?;
    let mine: Vec<usize> = (i..batch.files.len()).step_by(n).collect();
    let files: Vec<PathBuf> = mine.iter().map(|&k| batch.files[k].clone()).collect();
    let results =
        tca_analyse::analyse_recordings(&files, &batch.opts).map_err(crate::analyse::cli_error)?;
    let partial = Partial {
        format: FORMAT.into(),
        fingerprint: fp,
        shard: i,
        shards: n,
        recordings: batch.files.len(),
        results: mine
            .into_iter()
            .zip(results)
            .map(|(index, result)| Indexed { index, result })
            .collect(),
    };
    let text = serde_json::to_vec(&partial).map_err(anyhow::Error::from)?;
    target.write_and_commit(file, &text)?;
    eprintln!(
        "shard {i}/{n}: {} into {}",
        crate::words::count(partial.results.len() as u64, "recording"),
        path.display()
    );
    Ok(())
}

/// Merges N shards into the outputs of a local batch, or lists what is
/// missing.
pub fn merge(batch: &Batch, n: usize, force: bool) -> CliResult<Vec<String>> {
    if n == 0 {
        return Err(usage("--merge needs at least 1 shard"));
    }
    if n > batch.files.len() {
        return Err(usage(format!(
            "--merge {n}: more shards than the batch's {} recordings",
            batch.files.len()
        )));
    }
    let fp = batch.fingerprint()?;
    let missing: Vec<usize> = (0..n)
        .filter(|&i| !batch.partial_path(&fp, i, n).exists())
        .collect();
    if !missing.is_empty() {
        return Err(slurm::missing_shards(
            &missing,
            n,
            &other_partials(batch, &fp),
        ));
    }
    let total = batch.files.len();
    let mut slots: Vec<Option<RecordingResult>> = vec![None; total];
    for i in 0..n {
        let path = batch.partial_path(&fp, i, n);
        let bad = |why: String| CliError::Runtime(anyhow::anyhow!("{}: {why}", path.display()));
        let text = std::fs::read(&path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let p: Partial = serde_json::from_slice(&text)
            .map_err(|e| bad(format!("not a partial result of tca analyse: {e}")))?;
        if p.format != FORMAT
            || p.fingerprint != fp
            || (p.shard, p.shards, p.recordings) != (i, n, total)
        {
            return Err(bad(format!(
                "belongs to another batch (shard {}/{} of {} recordings, fingerprint {})",
                p.shard, p.shards, p.recordings, p.fingerprint
            )));
        }
        for r in p.results {
            if r.index >= total || r.index % n != i || slots[r.index].is_some() {
                return Err(bad(format!("unexpected recording index {}", r.index)));
            }
            slots[r.index] = Some(r.result);
        }
    }
    let absent: Vec<String> = slots
        .iter()
        .enumerate()
        .filter(|(_, r)| r.is_none())
        .map(|(k, _)| batch.files[k].display().to_string())
        .collect();
    if !absent.is_empty() {
        return Err(CliError::Runtime(anyhow::anyhow!(
            "cannot merge: {} recordings have no result (first: {})",
            absent.len(),
            absent[..absent.len().min(5)].join(", ")
        )));
    }
    let results: Vec<RecordingResult> = slots.into_iter().flatten().collect();
    let set =
        output::OutputSet::begin(&batch.out, force, "analyse", &crate::analyse::BATCH_OUTPUTS)?;
    let sets = tca_analyse::write_batch(set.stage(), &results, &batch.opts)
        .map_err(|e| crate::analyse::staged_error(e, &set, &batch.out))?;
    set.commit()?;
    Ok(sets)
}

/// A hint when partials of another fingerprint lie in the folder: the
/// likely reason the wanted ones are missing.
fn other_partials(batch: &Batch, fp: &str) -> String {
    let Ok(dir) = std::fs::read_dir(batch.out.join("partials")) else {
        return String::new();
    };
    let others = dir
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".json") && name.contains("-shard-") && !name.starts_with(fp))
        .count();
    if others == 0 {
        String::new()
    } else {
        format!(
            " ({others} partial files of another batch are there: the recordings, --from, --to or --cells differ)"
        )
    }
}

/// Submits the batch as a Slurm array of shards and a dependent merge.
pub fn submit(batch: &Batch, a: &SlurmArgs, force: bool) -> CliResult {
    let shards = slurm::shard_count(a, batch.files.len())?;
    let abs = |p: &Path| {
        let a = std::path::absolute(p)
            .map_err(|e| CliError::Runtime(anyhow::anyhow!("{}: {e}", p.display())))?;
        slurm::script_safe(&format!("the recording path {p:?}"), &a.to_string_lossy())?;
        Ok::<_, CliError>(sh(&a.to_string_lossy()))
    };
    let out = std::path::absolute(&batch.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", batch.out.display()))?;
    slurm::script_safe("--out", &out.to_string_lossy())?;
    let bin = slurm::tca_bin(a)?;
    slurm::script_safe("--tca-bin", &bin.to_string_lossy())?;
    let mut command = format!("{} analyse --batch", sh(&bin.to_string_lossy()));
    for input in &batch.inputs {
        let _ = write!(command, " {}", abs(input)?);
    }
    let _ = write!(command, " --out {}", sh(&out.to_string_lossy()));
    let r = &batch.opts.run;
    if let Some(from) = r.from {
        let _ = write!(command, " --from {from}");
    }
    if let Some(to) = r.to {
        let _ = write!(command, " --to {to}");
    }
    if let Some((start, len)) = r.cells {
        let _ = write!(command, " --cells {start}:{len}");
    }
    // Rust prints the shortest decimal that parses back to the same f64.
    let _ = write!(
        command,
        " --time-class {} --gap-rows {} --time-max {}",
        r.time_class, batch.opts.gap_rows, batch.opts.time_max
    );
    if !a.dry_run {
        // Refused now, not by the merge job hours later.
        drop(output::OutputSet::begin(
            &batch.out,
            force,
            "analyse",
            &crate::analyse::BATCH_OUTPUTS,
        )?);
    }
    slurm::submit_array(
        a,
        &ArrayJob {
            kind: "analyse",
            dir: out.join("slurm"),
            shards,
            command,
            merge_extra: if force {
                " --force".into()
            } else {
                String::new()
            },
            work: format!("{} recordings", batch.files.len()),
            result: out.join("fundamental.csv"),
            files: Vec::new(),
        },
    )
}
