//! Standard output without panics. `println!` panics when the write fails
//! (a reader that closed the pipe, `> /dev/full`); every command prints
//! through [`out!`] and [`outln!`] instead, which flush at once and turn a
//! failure into a [`CliError`]: a closed pipe ends the command quietly with
//! status 141 (as if killed by SIGPIPE, what a shell pipeline expects),
//! any other failure is a one-line error with status 1.

use std::fmt;
use std::io::{ErrorKind, Write};

use crate::error::{CliError, CliResult};

/// Writes `args` to standard output and flushes it.
pub fn write(args: fmt::Arguments<'_>) -> CliResult {
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.flush())
        .map_err(|e| match e.kind() {
            ErrorKind::BrokenPipe => CliError::ClosedPipe,
            _ => CliError::Runtime(anyhow::anyhow!("cannot write to standard output: {e}")),
        })
}

/// `print!` that returns a [`CliError`] instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!($($arg)*))
    };
}

/// `println!` that returns a [`CliError`] instead of panicking.
macro_rules! outln {
    () => {
        $crate::stdout::write(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!("{}\n", format_args!($($arg)*)))
    };
}

pub(crate) use {out, outln};
