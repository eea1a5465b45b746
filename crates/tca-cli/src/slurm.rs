//! The Slurm job arrays of sharded sweeps (`crate::sweep`) and batch
//! analyses (`crate::analyse_batch`); the shards themselves, their partial
//! results and merges are `tca_study::shard`'s.
//!
//! With `--engine slurm`, tca writes two batch scripts and submits them: an
//! array job (one task per shard, `%` concurrency cap) and a merge job that
//! depends on it (`afterok`). Shards already complete are skipped, so a
//! rerun or a resubmitted task does only the missing work.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use clap::{Args, ValueEnum};

use crate::error::{CliResult, usage};
use crate::output;

/// Where a sweep runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Engine {
    /// On this machine, on all cores.
    Local,
    /// As a Slurm job array plus a dependent merge job.
    Slurm,
}

/// Options of `--engine slurm` (typed without it, each is refused).
#[derive(Debug, Clone, Args)]
pub struct SlurmArgs {
    /// With --engine slurm: number of array tasks (shards). Default: one per 8 points (or
    /// recordings), at most 64.
    #[arg(long, value_name = "N")]
    pub shards: Option<usize>,
    /// With --engine slurm: at most this many array tasks run at once (sbatch --array=...%K).
    #[arg(long, value_name = "K", default_value_t = 8)]
    pub array_limit: usize,
    /// With --engine slurm: the Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// With --engine slurm: time limit of each task (sbatch --time), e.g. 01:00:00.
    #[arg(long)]
    pub time: Option<String>,
    /// With --engine slurm: memory of each task (sbatch --mem), e.g. 2G.
    #[arg(long)]
    pub mem: Option<String>,
    /// With --engine slurm: account to charge (sbatch --account).
    #[arg(long)]
    pub account: Option<String>,
    /// With --engine slurm: extra sbatch argument, repeatable (e.g. --sbatch-arg=--qos=short).
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// With --engine slurm: print the generated scripts and the sbatch commands; submit nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// With --engine slurm: the tca binary the tasks run (must exist on the compute nodes).
    /// Default: this binary's absolute path.
    #[arg(long, value_name = "PATH")]
    pub tca_bin: Option<PathBuf>,
}

impl SlurmArgs {
    /// The sbatch options given, by name: each is both our flag (`--NAME`)
    /// and the `#SBATCH --NAME=` line it becomes.
    fn sbatch_options(&self) -> impl Iterator<Item = (&'static str, &String)> {
        [
            ("partition", &self.partition),
            ("time", &self.time),
            ("mem", &self.mem),
            ("account", &self.account),
        ]
        .into_iter()
        .filter_map(|(name, value)| Some((name, value.as_ref()?)))
    }
}

/// Parses `I/N` with I < N.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("expected I/N, got '{s}'"))?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| format!("'{i}' is not a shard number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("'{n}' is not a shard count"))?;
    if n == 0 || i >= n {
        return Err(format!("shard {i}/{n}: need 0 <= I < N"));
    }
    Ok((i, n))
}

/// Refuses a value with a control character before it reaches a generated
/// script: a newline would end an `#SBATCH` line (or the command) and the
/// rest would run as a command of its own; quoting cannot help there.
pub fn script_safe(what: &str, value: &str) -> CliResult {
    match value.chars().find(|c| c.is_control()) {
        Some(c) => Err(usage(format!(
            "{what} contains the control character {c:?}, which is refused in anything written into a Slurm script"
        ))),
        None => Ok(()),
    }
}

/// Every flag and path of `job` that reaches its scripts, checked by
/// [`script_safe`].
fn check_job(a: &SlurmArgs, job: &ArrayJob) -> CliResult {
    for (name, value) in a.sbatch_options() {
        script_safe(&format!("--{name}"), value)?;
    }
    for extra in &a.sbatch_args {
        script_safe("--sbatch-arg", extra)?;
    }
    script_safe("the scripts' folder", &job.dir.to_string_lossy())?;
    // The command's words were checked where they were built; this is the
    // guard for any word added later without a check.
    script_safe("the job's command line", &job.command)?;
    script_safe("the merge command", &job.merge_extra)
}

/// Quotes a word for a POSIX shell.
pub fn sh(word: &str) -> String {
    if !word.is_empty()
        && word
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"/._-:=%@+,".contains(&b))
    {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// The `#SBATCH` lines every generated script shares.
pub fn sbatch_header(a: &SlurmArgs, name: &str, log: &Path) -> String {
    let mut s = format!(
        "#!/bin/bash\n#SBATCH --job-name={name}\n#SBATCH --output={}\n",
        sh(&log.to_string_lossy())
    );
    for (name, value) in a.sbatch_options() {
        let _ = writeln!(s, "#SBATCH --{name}={}", sh(value));
    }
    for extra in &a.sbatch_args {
        let _ = writeln!(s, "#SBATCH {}", sh(extra));
    }
    s.push_str("set -euo pipefail\n");
    s
}

/// An array job and its dependent merge job, ready to write and submit.
#[derive(Debug, Clone)]
pub struct ArrayJob {
    /// What the job does, for job names and messages (`sweep`, `analyse`).
    pub kind: &'static str,
    /// Folder of the scripts (`OUT/slurm`), absolute.
    pub dir: PathBuf,
    /// Array tasks (shards).
    pub shards: usize,
    /// The tca command line both jobs run, without `--shard` or `--merge`.
    pub command: String,
    /// Extra words of the merge command (e.g. `--force`).
    pub merge_extra: String,
    /// What the shards share out, for the dry run (e.g. `40 points`).
    pub work: String,
    /// The merged result, for the message after submitting.
    pub result: PathBuf,
    /// Files the jobs read, written before submitting.
    pub files: Vec<(PathBuf, Vec<u8>)>,
}

/// Shards for `items` items: `--shards`, by default one per 8 items (at
/// most 64), never more than the items.
pub fn shard_count(a: &SlurmArgs, items: usize) -> CliResult<usize> {
    let shards = a
        .shards
        .unwrap_or_else(|| items.div_ceil(8).clamp(1, 64))
        .min(items);
    if shards == 0 || a.array_limit == 0 {
        return Err(usage("--shards and --array-limit must be at least 1"));
    }
    Ok(shards)
}

/// The tca binary the jobs run: `--tca-bin`, else this one.
pub fn tca_bin(a: &SlurmArgs) -> CliResult<PathBuf> {
    match &a.tca_bin {
        Some(b) => Ok(b.clone()),
        None => Ok(std::env::current_exe()
            .map_err(|e| anyhow::anyhow!("cannot locate the tca binary: {e}"))?),
    }
}

/// Writes the two scripts (and the job's files), then submits them, or
/// prints them with `--dry-run`.
pub fn submit_array(a: &SlurmArgs, job: &ArrayJob) -> CliResult {
    check_job(a, job)?;
    let (kind, shards) = (job.kind, job.shards);
    let logs = job.dir.join("logs");
    let array = format!(
        "{}{} --shard \"$SLURM_ARRAY_TASK_ID/{shards}\"\n",
        sbatch_header(a, &format!("tca-{kind}"), &logs.join("shard-%a.out")),
        job.command
    );
    let reduce = format!(
        "{}{} --merge {shards}{}\n",
        sbatch_header(a, &format!("tca-{kind}-merge"), &logs.join("merge.out")),
        job.command,
        job.merge_extra
    );
    let array_path = job.dir.join(format!("{kind}-array.sbatch"));
    let merge_path = job.dir.join(format!("{kind}-merge.sbatch"));
    let array_cmd = format!(
        "sbatch --parsable --array=0-{}%{} {}",
        shards - 1,
        a.array_limit,
        sh(&array_path.to_string_lossy())
    );
    let merge_cmd = format!(
        "sbatch --parsable --dependency=afterok:$ARRAY_JOB {}",
        sh(&merge_path.to_string_lossy())
    );
    if a.dry_run {
        crate::stdout::outln!(
            "# {} -- {} in {shards} shards",
            array_path.display(),
            job.work
        )?;
        crate::stdout::out!("{array}")?;
        crate::stdout::outln!("\n# {}", merge_path.display())?;
        crate::stdout::out!("{reduce}")?;
        crate::stdout::outln!("\n# submit with:\nARRAY_JOB=$({array_cmd})\n{merge_cmd}")?;
        return Ok(());
    }
    std::fs::create_dir_all(&logs)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", logs.display()))?;
    for (path, bytes) in &job.files {
        output::write_file(path, bytes, true)?;
    }
    output::write_file(&array_path, array.as_bytes(), true)?;
    output::write_file(&merge_path, reduce.as_bytes(), true)?;
    let array_job = sbatch(&[
        "--parsable".into(),
        format!("--array=0-{}%{}", shards - 1, a.array_limit),
        array_path.to_string_lossy().into_owned(),
    ])?;
    let merge_job = sbatch(&[
        "--parsable".into(),
        format!("--dependency=afterok:{array_job}"),
        merge_path.to_string_lossy().into_owned(),
    ])?;
    crate::stdout::outln!("{array_job} {merge_job}")?;
    eprintln!(
        "submitted array job {array_job} ({shards} tasks, at most {} at once) and merge job {merge_job}; results in {}",
        a.array_limit,
        job.result.display()
    );
    Ok(())
}

/// Runs sbatch and returns the job id it prints with `--parsable`.
fn sbatch(args: &[String]) -> CliResult<String> {
    let out = Command::new("sbatch")
        .args(args)
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run sbatch (is Slurm installed and on PATH?): {e}"))?;
    if !out.status.success() {
        return Err(crate::error::CliError::Runtime(anyhow::anyhow!(
            "sbatch {} failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // --parsable prints "jobid" or "jobid;cluster".
    Ok(text
        .trim()
        .split(';')
        .next()
        .unwrap_or_default()
        .to_string())
}
