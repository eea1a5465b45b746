//! Caps on every flag that sizes memory or work, checked before anything
//! is allocated or opened, each error naming the flag and its limit. The
//! README's "Limits" section lists them.

use crate::error::{CliResult, usage};

/// Largest worker thread count (`--threads`): more threads than this only
/// cost memory (a stack each) and scheduling, never speed.
pub const MAX_THREADS: usize = 1024;
/// Largest `/tca/spacetime` image in pixels (`--spacetime-rows` times the
/// image width): the recorder keeps one such image in memory.
pub const MAX_SPACETIME_PIXELS: u64 = 1 << 26;
/// Largest `--chunk-size`: the recorder buffers a whole chunk, and readers
/// refuse larger ones (see `tca_check::ReadOptions::MAX_RECORD`).
pub const MAX_CHUNK_SIZE: u64 = 256 << 20;
/// Most points of a sweep grid (densities times every other list).
pub const MAX_GRID_POINTS: u64 = 1 << 20;
/// Largest study spec file (`--spec`) in bytes.
pub const MAX_SPEC_BYTES: u64 = 1 << 20;
/// Largest space-time diagram `tca analyse` draws, in pixels
/// (`--st-max-width` times `--st-max-height`): it is held in memory whole.
pub const MAX_ANALYSE_SPACETIME_PIXELS: u64 = 1 << 26;
/// Most virtual loop detectors of one analysis (`--detector`): each one
/// is visited for every vehicle of every step.
pub const MAX_DETECTORS: usize = 1024;
/// Most rows of the batch space-gap heat map (`--gap-rows`).
pub const MAX_GAP_ROWS: u32 = 4096;
/// Bytes of memory per vehicle a simulation needs at most: the ring's
/// state (position, speed, previous position, identity on an open road).
pub const SIM_BYTES_PER_VEHICLE: u64 = 16;
/// Bytes per vehicle of a recorded run: the simulation's, the `/tca/state`
/// message being built (gaps and speeds) and its encoding.
pub const RECORD_BYTES_PER_VEHICLE: u64 = 32;

/// Physical memory of this machine in bytes (`MemTotal`), or 16 GiB where
/// it cannot be read.
pub fn physical_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            let line = t.lines().find(|l| l.starts_with("MemTotal:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            kib.checked_mul(1024)
        })
        .unwrap_or(16 << 30)
}

/// Refuses a thread count above [`MAX_THREADS`].
pub fn threads(flag: &str, n: usize) -> CliResult {
    if n > MAX_THREADS {
        return Err(usage(format!(
            "{flag} must be at most {MAX_THREADS}, got {n}"
        )));
    }
    Ok(())
}

/// Refuses a run of `vehicles` vehicles, `per_vehicle` bytes each, whose
/// memory would exceed this machine's physical memory.
pub fn vehicles(cells: u64, vehicles: u64, per_vehicle: u64) -> CliResult {
    let need = vehicles.saturating_mul(per_vehicle);
    let have = physical_memory();
    if need > have {
        return Err(usage(format!(
            "--cells {cells} with {vehicles} vehicles needs about {} of memory ({per_vehicle} bytes per vehicle), more than this machine's {}; use fewer vehicles",
            gib(need),
            gib(have)
        )));
    }
    Ok(())
}

/// Bytes as GiB with two decimals.
pub fn gib(bytes: u64) -> String {
    format!("{:.2} GiB", bytes as f64 / f64::from(1u32 << 30))
}

/// Reads a small text file (`what`: what it is, for errors): a regular file (a FIFO or a
/// device would block or never end) of at most `max` bytes.
pub fn read_small_file(path: &std::path::Path, what: &str, max: u64) -> CliResult<String> {
    use std::io::Read;
    let cannot = |e: std::io::Error| usage(format!("cannot read {what} {}: {e}", path.display()));
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(usage(format!(
            "cannot read {what} {}: not a regular file",
            path.display()
        )));
    }
    if meta.len() > max {
        return Err(usage(format!(
            "{what} {} has {} bytes, more than the limit of {max}",
            path.display(),
            meta.len()
        )));
    }
    let mut text = String::new();
    // The file may grow after the check: read one byte past the limit.
    std::fs::File::open(path)
        .map_err(cannot)?
        .take(max + 1)
        .read_to_string(&mut text)
        .map_err(cannot)?;
    if text.len() as u64 > max {
        return Err(usage(format!(
            "{what} {} has more than the limit of {max} bytes",
            path.display()
        )));
    }
    Ok(text)
}

/// Refuses an empty Slurm value (`--partition ''`): sbatch would read the
/// empty option as a request for its default, silently.
pub fn slurm_values(a: &crate::slurm::SlurmArgs) -> CliResult {
    for (flag, value) in [
        ("--partition", &a.partition),
        ("--time", &a.time),
        ("--mem", &a.mem),
        ("--account", &a.account),
    ] {
        if value.as_deref().is_some_and(|v| v.trim().is_empty()) {
            return Err(usage(format!("{flag} must not be empty")));
        }
    }
    if a.sbatch_args.iter().any(|v| v.trim().is_empty()) {
        return Err(usage("--sbatch-arg must not be empty"));
    }
    Ok(())
}
