//! `tca analyse`: measurements, histograms, detectors and diagrams from
//! recordings, never re-simulating (library: `tca-analyse`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use tca_analyse::source;
use tca_analyse::{
    BatchOptions, Colouring, DetectorSpec, OrderOptions, RunOptions, SpaceTimeOptions,
};

use crate::analyse_batch::BATCH_OUTPUTS;
use crate::error::{CliResult, cli_error, staged_error, usage};
use crate::output::OutputSet;

/// Colourings of the space-time diagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ColourArg {
    /// Occupied cells black.
    Plain,
    /// Occupied cells black, stopped vehicles red.
    Stopped,
    /// Occupied cells coloured by speed (red stopped .. blue at vmax).
    Speed,
}

/// Arguments of `tca analyse`.
#[derive(Debug, Clone, Args)]
pub struct AnalyseArgs {
    /// The recording (.mcap) to analyse. A road of several road lanes (a
    /// ring or an open road) is analysed as a whole road (OUT/summary.json
    /// with each road lane's density, flow, speed and share of the vehicles,
    /// on an open road its entries and exits per step, and the lane changes;
    /// OUT/lane_changes.csv; the histograms of every road lane together)
    /// and per road lane in OUT/lane-L/ (L = 0 the rightmost: series,
    /// histograms, space-time diagram, order parameters, detectors, jams).
    #[arg(required_unless_present = "batch", conflicts_with = "batch")]
    pub input: Option<PathBuf>,
    /// Analyse many recordings (files or directories of .mcap files) into
    /// fundamental.csv, fundamental diagrams and density-resolved heat maps;
    /// multi-lane recordings add the lane columns of `tca sweep --lanes` and
    /// the lane_usage, lane_changes and lane_changes_km_h diagrams.
    #[arg(long, num_args = 1.., value_name = "DIR_OR_FILES")]
    pub batch: Option<Vec<PathBuf>>,
    /// Output directory.
    #[arg(long, value_name = "DIR", required_unless_present = "bench")]
    pub out: Option<PathBuf>,
    /// First step analysed (default: the first measured step after the warm-up).
    #[arg(long)]
    pub from: Option<u64>,
    /// Last step analysed, inclusive (default: the last measured step).
    #[arg(long)]
    pub to: Option<u64>,
    /// Cells START:LEN (mod K) for the space-time diagram and the histograms.
    #[arg(long, value_name = "START:LEN")]
    pub cells: Option<String>,
    /// Virtual loop detector: CELL (point detector at the boundary before
    /// CELL) or CELL:WIDTH (finite detector over WIDTH cells). Repeatable;
    /// one recording only (a batch analyses no detectors).
    #[arg(long = "detector", value_name = "CELL[:WIDTH]")]
    pub detectors: Vec<DetectorSpec>,
    /// With --detector: detector aggregation period in steps (s).
    #[arg(long, default_value_t = 60)]
    pub period: u64,
    /// Colouring of the space-time diagram (one recording, not --batch).
    #[arg(long, value_enum, default_value_t = ColourArg::Stopped)]
    pub colour: ColourArg,
    /// Largest space-time image width; more cells are binned (one recording).
    #[arg(long, default_value_t = 1200)]
    pub st_max_width: u32,
    /// Largest space-time image height; more steps are binned (one recording).
    #[arg(long, default_value_t = 2400)]
    pub st_max_height: u32,
    /// Skip the space-time diagram.
    #[arg(long)]
    pub no_spacetime: bool,
    /// Skip the order parameters.
    #[arg(long)]
    pub no_order: bool,
    /// Compute the order parameters every N steps (one recording).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub order_every: u64,
    /// Segment length in cells for the inhomogeneity order parameter.
    #[arg(long, default_value_t = 30)]
    pub segment: u32,
    /// Largest offset in cells of the density correlation.
    #[arg(long, default_value_t = 20)]
    pub max_offset: u32,
    /// Class width of the time gap and time headway histograms, in s.
    #[arg(long, default_value_t = 0.5)]
    pub time_class: f64,
    /// Write CSV and JSON only, no PNG plots (one recording; a batch always draws its diagrams).
    #[arg(long)]
    pub no_plots: bool,
    /// Fewest stopped vehicles bumper to bumper that make a jam (jams.csv; one recording).
    #[arg(long, default_value_t = 2)]
    pub jam_min: u32,
    /// Fewest steps a jam must live for its front speeds and outflow to enter summary.json.
    #[arg(long, default_value_t = 20)]
    pub jam_min_lifetime: u64,
    /// Skip jam detection (no jams.csv, jam-sizes.csv, jam-lifetimes.csv).
    #[arg(long)]
    pub no_jams: bool,
    /// Batch: space-gap classes in the heat map (the last one open, ">="), at most 4096.
    #[arg(long, default_value_t = 11)]
    pub gap_rows: u32,
    /// Batch: largest finite time gap in the heat map, in s.
    #[arg(long, default_value_t = 10.0)]
    pub time_max: f64,
    /// Measure throughput instead: decode only, then the full analysis
    /// (without writing files), in vehicle-steps/s, and peak memory.
    #[arg(long)]
    pub bench: bool,
    /// Benchmark: repetitions of each measurement; the fastest counts, so
    /// other work on the machine disturbs the figures less.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub repeat: u32,
    /// Benchmark: run only one part (for `perf stat` and the like).
    #[arg(long, value_enum, requires = "bench")]
    pub bench_part: Option<BenchPart>,
    /// Batch: analyse only shard I of N (recordings I, I+N, I+2N, ... of the
    /// expanded input list) into OUT/partials/.
    #[arg(long, value_name = "I/N", value_parser = crate::slurm::parse_shard,
          requires = "batch", conflicts_with = "merge")]
    pub shard: Option<(usize, usize)>,
    /// Batch: write the outputs from the partial results of N shards;
    /// refuses if any shard is missing.
    #[arg(long, value_name = "N", requires = "batch")]
    pub merge: Option<usize>,
    /// Batch: where to run: here, or as a Slurm job array of shards with a
    /// dependent merge job.
    #[arg(long, value_enum, default_value = "local")]
    pub engine: crate::slurm::Engine,
    /// Replace the outputs of an earlier analysis in --out (as a set: files
    /// the new analysis does not write are removed); with --shard: analyse
    /// the shard again even if it is complete.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub slurm: crate::slurm::SlurmArgs,
}

/// One part of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchPart {
    /// Decompress and decode only, one thread.
    Decode,
    /// The full analysis, decoding on a second thread.
    Analyse,
    /// The full analysis on one thread.
    Serial,
}

fn parse_cells(s: &str) -> CliResult<(u32, u32)> {
    let bad = || {
        usage(format!(
            "--cells `{s}`: expected START:LEN with whole numbers, LEN >= 1"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if b == 0 {
        return Err(bad());
    }
    Ok((a, b))
}

fn run_options(args: &AnalyseArgs) -> CliResult<RunOptions> {
    if !(args.time_class.is_finite() && args.time_class > 0.0) {
        return Err(usage("--time-class must be a positive number of seconds"));
    }
    if args.period == 0 {
        return Err(usage("--period must be at least 1 step"));
    }
    if args.jam_min == 0 {
        return Err(usage("--jam-min must be at least 1 vehicle"));
    }
    if args.st_max_width == 0 || args.st_max_height == 0 {
        return Err(usage(
            "--st-max-width and --st-max-height must be at least 1",
        ));
    }
    let pixels = u64::from(args.st_max_width) * u64::from(args.st_max_height);
    if pixels > crate::limits::MAX_ANALYSE_SPACETIME_PIXELS {
        return Err(usage(format!(
            "--st-max-width times --st-max-height is {pixels} pixels, more than the limit of {}",
            crate::limits::MAX_ANALYSE_SPACETIME_PIXELS
        )));
    }
    if args.detectors.len() > crate::limits::MAX_DETECTORS {
        return Err(usage(format!(
            "{} --detector flags, more than the limit of {}",
            args.detectors.len(),
            crate::limits::MAX_DETECTORS
        )));
    }
    if !(args.time_max.is_finite() && args.time_max > 0.0) {
        return Err(usage("--time-max must be a positive number of seconds"));
    }
    let max_rows = crate::limits::MAX_GAP_ROWS;
    if args.gap_rows > max_rows {
        return Err(usage(format!(
            "--gap-rows must be at most {max_rows}, got {}",
            args.gap_rows
        )));
    }
    if args.order_every == 0 || args.segment == 0 {
        return Err(usage("--order-every and --segment must be at least 1"));
    }
    if let (Some(f), Some(t)) = (args.from, args.to)
        && t < f
    {
        return Err(usage(format!("--to {t} is before --from {f}")));
    }
    let colouring = match args.colour {
        ColourArg::Plain => Colouring::Plain,
        ColourArg::Stopped => Colouring::Stopped,
        ColourArg::Speed => Colouring::Speed,
    };
    Ok(RunOptions {
        from: args.from,
        to: args.to,
        cells: args.cells.as_deref().map(parse_cells).transpose()?,
        detectors: args.detectors.clone(),
        period: args.period,
        spacetime: (!args.no_spacetime).then_some(SpaceTimeOptions {
            max_width: args.st_max_width,
            max_height: args.st_max_height,
            colouring,
        }),
        order: (!args.no_order).then_some(OrderOptions {
            every: args.order_every,
            segment: args.segment,
            max_offset: args.max_offset.min(63),
        }),
        time_class: args.time_class,
        plots: !args.no_plots,
        pipeline: true,
        jams: (!args.no_jams).then_some(tca_analyse::jam::JamOptions {
            min_size: args.jam_min,
            min_lifetime: args.jam_min_lifetime,
        }),
    })
}

/// The file every analysis of one recording writes.
pub const OUTPUTS: [&str; 1] = ["summary.json"];

/// Names every recording a batch skipped, one line each, and fails the
/// command when there was one: the outputs of the others are in place, but
/// a script must not take a partial batch for a whole one.
fn skipped_outcome(rep: &tca_analyse::BatchReport, out: &std::path::Path) -> CliResult {
    if rep.skipped.is_empty() {
        return Ok(());
    }
    for s in &rep.skipped {
        eprintln!("skipped {}: {}", s.path, s.reason);
    }
    let all = rep.skipped.len() + rep.recordings.len();
    Err(crate::error::CliError::Runtime(anyhow::anyhow!(
        "{} of {all} recordings could not be analysed (listed in {}); the outputs cover the other {}",
        rep.skipped.len(),
        out.join(tca_analyse::batch::SKIPPED).display(),
        rep.recordings.len()
    )))
}

/// Runs `tca analyse`.
pub fn run(args: &AnalyseArgs) -> CliResult {
    if args.max_offset > 63 {
        return Err(usage("--max-offset must be at most 63 cells"));
    }
    let opts = run_options(args)?;
    crate::limits::slurm_values(&args.slurm)?;
    if args.engine == crate::slurm::Engine::Slurm && args.batch.is_none() {
        return Err(usage("--engine slurm needs --batch"));
    }
    // A batch analyses no detectors: given, they would be ignored.
    if args.batch.is_some() && !args.detectors.is_empty() {
        return Err(usage(
            "--detector is for one recording; a batch analysis has no detectors",
        ));
    }
    // clap drops `requires = "batch"` once INPUT, which conflicts with
    // --batch, is given: one recording would be analysed whole, the shard
    // or merge asked for silently ignored.
    for (given, flag) in [
        (args.shard.is_some(), "--shard"),
        (args.merge.is_some(), "--merge"),
    ] {
        if given && args.batch.is_none() {
            return Err(usage(format!("{flag} needs --batch")));
        }
    }
    if let Some(input) = &args.input {
        crate::error::input_path(input, false)?;
    }
    for input in args.batch.iter().flatten() {
        crate::error::input_path(input, true)?;
    }
    if args.bench {
        let input = args
            .input
            .as_deref()
            .ok_or_else(|| usage("--bench needs one recording"))?;
        if let Some(part) = args.bench_part {
            return bench_part(input, &opts, part);
        }
        return bench(input, &opts, args.repeat.max(1));
    }
    let out = args
        .out
        .as_deref()
        .ok_or_else(|| usage("--out DIR is required"))?;
    crate::error::output_dir(out, "--out")?;
    crate::stop::exit_on_signal(
        "the analysis was stopped by a signal before its results were written".into(),
    )?;
    if let Some(inputs) = &args.batch {
        let bopts = BatchOptions {
            run: opts,
            gap_rows: args.gap_rows,
            time_max: args.time_max,
        };
        let sharded = args.engine == crate::slurm::Engine::Slurm
            || args.shard.is_some()
            || args.merge.is_some();
        if sharded {
            let b = crate::analyse_batch::Batch::new(inputs, out, bopts)?;
            if args.engine == crate::slurm::Engine::Slurm {
                return crate::analyse_batch::submit(&b, &args.slurm, args.force);
            }
            if let Some(shard) = args.shard {
                return crate::analyse_batch::run_shard(&b, shard, args.force);
            }
            let n = args.merge.unwrap_or_default();
            let rep = crate::analyse_batch::merge(&b, n, args.force)?;
            eprintln!(
                "merged {}: {} in {} into {}",
                crate::words::count(n as u64, "shard"),
                crate::words::count(rep.recordings.len() as u64, "recording"),
                crate::words::count(rep.sets.len() as u64, "parameter set"),
                out.display()
            );
            return skipped_outcome(&rep, out);
        }
        let set = OutputSet::begin(out, args.force, "analyse", &BATCH_OUTPUTS)?;
        let rep = tca_analyse::batch(inputs, set.stage(), &bopts)
            .map_err(|e| staged_error(e, &set, out))?;
        set.commit()?;
        eprintln!(
            "analysed {} in {} into {}",
            crate::words::count(rep.recordings.len() as u64, "recording"),
            crate::words::count(rep.sets.len() as u64, "parameter set"),
            out.display()
        );
        return skipped_outcome(&rep, out);
    }
    let input = args
        .input
        .as_deref()
        .ok_or_else(|| usage("a recording or --batch is required"))?;
    let set = OutputSet::begin(out, args.force, "analyse", &OUTPUTS)?;
    let rep = tca_analyse::analyse(input, &opts, Some(set.stage()))
        .map_err(|e| staged_error(e, &set, out))?;
    set.commit()?;
    let g = &rep.result.global;
    let r = &rep.result;
    let changes = |l: &tca_analyse::road::RoadLanes| {
        format!(
            ", {} road lanes, {}",
            l.lanes,
            crate::words::count(l.changes.total, "lane change")
        )
    };
    let vehicles = if r.open {
        format!(
            "open road, N = {}..{}, {} in, {} out{}",
            r.vehicles_range.0,
            r.vehicles_range.1,
            r.entered,
            r.left,
            rep.lanes.as_ref().map(changes).unwrap_or_default()
        )
    } else if let Some(l) = &rep.lanes {
        format!(
            "N = {} on {} road lanes, {}",
            r.vehicles,
            l.lanes,
            crate::words::count(l.changes.total, "lane change")
        )
    } else {
        format!("N = {}", r.vehicles)
    };
    eprintln!(
        "analysed steps {}..{} ({}, {vehicles}, K = {}): k = {:.4}, v_s = {:.4} cells/s, q = {:.4} vehicles/s{}",
        rep.window.0,
        rep.result.steps_seen.map_or(rep.window.0, |s| s.1),
        crate::words::count(g.means.steps, "step"),
        rep.result.cells,
        g.means.density,
        g.means.mean_speed,
        g.means.flow,
        if rep.stream.truncated {
            " (recording cut short)"
        } else {
            ""
        }
    );
    Ok(())
}

/// Peak resident memory of this process in KiB, where the system tells.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn bench_part(input: &Path, opts: &RunOptions, part: BenchPart) -> CliResult {
    let whole = RunOptions {
        from: Some(0),
        to: None,
        plots: false,
        ..opts.clone()
    };
    let t = Instant::now();
    let vehicle_steps = match part {
        BenchPart::Decode => {
            source::decode_only(input)
                .map_err(|e| cli_error(e.into()))?
                .vehicle_steps
        }
        BenchPart::Analyse | BenchPart::Serial => {
            let o = RunOptions {
                pipeline: part == BenchPart::Analyse,
                ..whole
            };
            tca_analyse::analyse(input, &o, None)
                .map_err(cli_error)?
                .result
                .hist
                .total()
        }
    };
    let s = t.elapsed().as_secs_f64();
    crate::stdout::outln!(
        "{part:?}: {vehicle_steps} vehicle-steps in {s:.3} s = {:.3e} vehicle-steps/s",
        vehicle_steps as f64 / s
    )?;
    Ok(())
}

fn bench(input: &Path, opts: &RunOptions, repeat: u32) -> CliResult {
    let mut decode_s = f64::INFINITY;
    let mut dec = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let d = source::decode_only(input).map_err(|e| cli_error(e.into()))?;
        decode_s = decode_s.min(t.elapsed().as_secs_f64());
        dec = Some(d);
    }
    let dec = dec.expect("at least one repetition");
    let rss_decode = peak_rss_kib();
    let whole = RunOptions {
        from: Some(0),
        to: None,
        plots: false,
        ..opts.clone()
    };
    let mut analyse_s = f64::INFINITY;
    let mut rep = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let r = tca_analyse::analyse(input, &whole, None).map_err(cli_error)?;
        analyse_s = analyse_s.min(t.elapsed().as_secs_f64());
        rep = Some(r);
    }
    let rep = rep.expect("at least one repetition");
    // The same analysis on one thread: decode time plus the measurements'
    // own cost, whatever the machine's other load.
    let serial = RunOptions {
        pipeline: false,
        ..whole.clone()
    };
    let mut serial_s = f64::INFINITY;
    for _ in 0..repeat {
        let t = Instant::now();
        tca_analyse::analyse(input, &serial, None).map_err(cli_error)?;
        serial_s = serial_s.min(t.elapsed().as_secs_f64());
    }
    let vs = rep.result.hist.total();
    let doc = serde_json::json!({
        "recording": input.display().to_string(),
        "repetitions": repeat,
        "messages": dec.decoded,
        "vehicle_steps": dec.vehicle_steps,
        "decode_seconds": decode_s,
        "decode_vehicle_steps_per_s": dec.vehicle_steps as f64 / decode_s,
        "analyse_seconds": analyse_s,
        "analyse_vehicle_steps_per_s": vs as f64 / analyse_s,
        "analyse_over_decode": analyse_s / decode_s,
        "single_thread_seconds": serial_s,
        "single_thread_vehicle_steps_per_s": vs as f64 / serial_s,
        "single_thread_over_decode": serial_s / decode_s,
        "peak_rss_kib_after_decode": rss_decode,
        "peak_rss_kib": peak_rss_kib(),
    });
    crate::stdout::outln!("{}", serde_json::to_string_pretty(&doc).expect("JSON"))?;
    Ok(())
}
