//! SIGINT and SIGTERM for the commands that do not stop between steps of
//! their own (sweeps, analyses): the process ends with status 1 and a
//! one-line error, as a stopped `tca run` does, instead of the signal's
//! default status. What they leave is of no harm to the next command: a
//! staging folder the next writer into that folder removes, a lock file
//! the next writer takes, a sweep's recordings that a rerun continues.

use std::sync::atomic::AtomicBool;

use anyhow::anyhow;

use crate::error::CliResult;

/// Set by the first SIGINT or SIGTERM.
static SIGNALLED: AtomicBool = AtomicBool::new(false);

/// From now on SIGINT and SIGTERM end the process with status 1 after
/// printing `error: {message}`; a second signal before that ends it at once
/// with status 130.
pub fn exit_on_signal(message: String) -> CliResult {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, &SIGNALLED)
            .and_then(|_| signal_hook::flag::register(sig, &SIGNALLED))
            .map_err(|e| anyhow!("cannot install signal handlers: {e}"))?;
    }
    // A handler may do next to nothing: a thread, woken by the signal,
    // says what happened and ends the process.
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .map_err(|e| anyhow!("cannot install signal handlers: {e}"))?;
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            if signals.forever().next().is_some() {
                eprintln!("error: {message}");
                std::process::exit(1);
            }
        })
        .map_err(|e| anyhow!("cannot start the signal thread: {e}"))?;
    Ok(())
}
