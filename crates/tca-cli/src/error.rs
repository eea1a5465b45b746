//! Errors of the command line, with their exit status: 2 for bad usage
//! (the same status clap uses), 1 for failures while running.

use std::fmt;

/// A failure that ends the command.
#[derive(Debug)]
pub enum CliError {
    /// The arguments make no sense (exit status 2).
    Usage(String),
    /// Something went wrong while working (exit status 1).
    Runtime(anyhow::Error),
    /// Standard output was closed by its reader: end quietly with status
    /// 141, as a process killed by SIGPIPE would.
    ClosedPipe,
}

impl CliError {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) => 2,
            Self::Runtime(_) => 1,
            Self::ClosedPipe => 141,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Usage(m) => f.write_str(m),
            // One line: the chain of causes joined, outermost first.
            Self::Runtime(e) => write!(f, "{e:#}"),
            Self::ClosedPipe => f.write_str("standard output closed"),
        }
    }
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        Self::Runtime(e)
    }
}

impl From<std::io::Error> for CliError {
    fn from(e: std::io::Error) -> Self {
        Self::Runtime(e.into())
    }
}

impl From<tca_output::OutputError> for CliError {
    fn from(e: tca_output::OutputError) -> Self {
        if e.is_refusal() {
            Self::Usage(e.to_string())
        } else {
            Self::Runtime(anyhow::anyhow!("{e}"))
        }
    }
}

impl From<tca_study::StudyError> for CliError {
    fn from(e: tca_study::StudyError) -> Self {
        match e {
            tca_study::StudyError::Usage(m) => Self::Usage(m),
            tca_study::StudyError::Failed(m) => Self::Runtime(anyhow::anyhow!("{m}")),
        }
    }
}

impl From<CliError> for tca_study::StudyError {
    fn from(e: CliError) -> Self {
        match e {
            CliError::Usage(m) => Self::Usage(m),
            other => Self::Failed(other.to_string()),
        }
    }
}

/// An analysis error with its exit status: a bad request is a usage error,
/// also a `--cells` range or `--detector` the recording's road does not
/// hold (found from its first state, before anything is measured).
pub fn cli_error(e: tca_analyse::AnalyseError) -> CliError {
    match e {
        tca_analyse::AnalyseError::Usage(m) => usage(m),
        tca_analyse::AnalyseError::Frame {
            path,
            cause: tca_analyse::analysis::FrameError::OutOfRange(m),
        } => usage(format!("{}: {m}", path.display())),
        other => CliError::Runtime(anyhow::Error::new(other)),
    }
}

/// An analysis error, naming the final folder instead of the staging one.
pub fn staged_error(
    e: tca_analyse::AnalyseError,
    set: &tca_output::OutputSet,
    out: &std::path::Path,
) -> CliError {
    let stage = set.stage().display().to_string();
    let shown = out.display().to_string();
    match cli_error(e) {
        CliError::Usage(m) => usage(m.replace(&stage, &shown)),
        CliError::Runtime(e) => CliError::Runtime(anyhow::anyhow!(
            "{}",
            format!("{e:#}").replace(&stage, &shown)
        )),
        CliError::ClosedPipe => CliError::ClosedPipe,
    }
}

/// Shorthand for a usage error.
pub fn usage(msg: impl Into<String>) -> CliError {
    CliError::Usage(msg.into())
}

/// Result of a subcommand.
pub type CliResult<T = ()> = Result<T, CliError>;

/// Refuses, as bad usage, an input path that names nothing or, unless
/// `dirs`, anything but a regular file: the same status (2) in every
/// command, before any work starts. What a file holds is judged later,
/// while working (status 1).
pub fn input_path(path: &std::path::Path, dirs: bool) -> CliResult {
    let meta = std::fs::metadata(path)
        .map_err(|e| usage(format!("cannot open {}: {e}", path.display())))?;
    if meta.is_file() || (dirs && meta.is_dir()) {
        Ok(())
    } else {
        Err(usage(format!("{} is not a regular file", path.display())))
    }
}

/// Refuses, as bad usage, an output folder (`flag`'s value) that names
/// something other than a folder: the same status (2) as a folder named
/// where a file is wanted, before any work starts. A folder that does not
/// exist yet is made later.
pub fn output_dir(path: &std::path::Path, flag: &str) -> CliResult {
    match std::fs::metadata(path) {
        Ok(meta) if !meta.is_dir() => Err(usage(format!(
            "{flag} {} is not a folder; name a folder to write into (it is made if missing)",
            path.display()
        ))),
        _ => Ok(()),
    }
}
