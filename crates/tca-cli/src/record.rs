//! `tca run --out FILE.mcap`: the run streamed into an MCAP recording
//! (library: `tca-record`), with a progress bar and a clean finish on
//! SIGINT/SIGTERM; with `--live`, served as well or instead (`live.rs`).

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Seek, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use clap::{ArgGroup, Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tca_record::{
    Compression, Encoding, Options, Outcome, Recorder, RoadOutcome, RunInfo, record_run,
};
use tca_sim::{
    Config, LaneAverages, MultiLane, ParamError, Ring, RingVisitor, RoadVisitor, RuleSet,
};

use crate::error::{CliError, CliResult, usage};
use crate::init_from::Start;
use crate::live::{Live, Pacer};
use crate::output;
use crate::summary::Summary;

/// Message encodings on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EncodingArg {
    /// Protobuf with embedded descriptors (Foxglove, rerun and `tca analyse`).
    Protobuf,
    /// JSON with JSON Schemas (Foxglove and `tca analyse`; rerun cannot read it).
    Json,
}

/// Chunk compressions on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CompressionArg {
    /// Zstandard: smallest files.
    Zstd,
    /// LZ4: faster, larger.
    Lz4,
    /// No compression.
    None,
}

/// Recording options of `tca run`.
#[derive(Debug, Clone, Args)]
#[command(group(ArgGroup::new("recording").args(["out", "dump_states"]).multiple(true)))]
#[command(group(ArgGroup::new("channels").args(["out", "dump_states", "live"]).multiple(true)))]
pub struct RecordArgs {
    /// Record every step into this MCAP file (refused if it exists, unless --force).
    #[arg(long, value_name = "FILE.mcap")]
    pub out: Option<PathBuf>,
    /// Serve the run live over Foxglove's WebSocket protocol on ADDR [default: 127.0.0.1:8765]
    /// (in Foxglove: Open connection, ws://ADDR): the channels, schemas and encoding of a
    /// recording. With --out, records and serves at once. A client that falls behind loses
    /// the oldest of its queued messages; the run never waits for it.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = crate::live::DEFAULT_ADDR,
        value_parser = crate::live::parse_addr
    )]
    pub live: Option<SocketAddr>,
    /// Pace a --live run at this many steps per second, watched or not [default: 60 while a
    /// client subscribes, as fast as it goes while none does]
    #[arg(long, value_name = "STEPS_PER_S", value_parser = crate::live::parse_rate, requires = "live")]
    pub rate: Option<f64>,
    /// Message encoding of the recording.
    #[arg(long, value_enum, default_value = "protobuf", requires = "channels")]
    pub encoding: EncodingArg,
    /// Chunk compression of the recording.
    #[arg(long, value_enum, default_value = "zstd", requires = "recording")]
    pub compression: CompressionArg,
    /// Compression level (0 = the compressor's default; zstd 1..=22, lz4 1..=16, none 0).
    #[arg(long, default_value_t = 0, requires = "recording")]
    pub compression_level: u32,
    /// Target uncompressed chunk size, e.g. 1M, 256K or 65536. A hard kill
    /// loses at most the chunk being written.
    #[arg(long, value_name = "BYTES", default_value = "4M", value_parser = parse_size, requires = "recording")]
    pub chunk_size: u64,
    /// Steps between two /tca/ring point clouds (0 = no /tca/ring channel).
    #[arg(long, value_name = "N", default_value_t = Options::default().ring_every, requires = "channels")]
    pub ring_every: u64,
    /// Steps between two /tca/spacetime images (0 = no /tca/spacetime channel).
    #[arg(long, value_name = "M", default_value_t = Options::default().spacetime_every, requires = "channels")]
    pub spacetime_every: u64,
    /// Rows (most recent steps) in each /tca/spacetime image. Equal to
    /// --spacetime-every, every step is drawn once; fewer skip steps, more
    /// repeat rows.
    #[arg(
        long,
        value_name = "ROWS",
        default_value_t = Options::default().spacetime_rows,
        requires = "channels"
    )]
    pub spacetime_rows: u32,
    /// Largest /tca/spacetime width in pixels; larger rings are binned.
    #[arg(
        long,
        value_name = "PIXELS",
        default_value_t = 1000,
        requires = "channels"
    )]
    pub spacetime_width: u32,
    /// Log time of step 0 in nanoseconds (step t is logged at OFFSET + t s).
    #[arg(long, value_name = "NS", default_value_t = 0, requires = "channels")]
    pub time_offset_ns: u64,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Write every step's positions and speeds, straight from the simulator,
    /// as JSON lines to this file (for checking recordings; small rings only).
    #[arg(long, value_name = "FILE", hide = true)]
    pub dump_states: Option<PathBuf>,
}

impl RecordArgs {
    /// Whether `tca run` has to go through this module.
    pub fn active(&self) -> bool {
        self.out.is_some() || self.dump_states.is_some() || self.live.is_some()
    }

    /// Refuses a compression level the compressor does not have and
    /// buffers beyond the caps of [`crate::limits`].
    fn check_limits(&self, cells: u64) -> CliResult {
        let max_level = match self.compression {
            CompressionArg::Zstd => 22,
            CompressionArg::Lz4 => 16,
            CompressionArg::None => 0,
        };
        if self.compression_level > max_level {
            return Err(usage(format!(
                "--compression-level must be within 0..={max_level} for --compression {}, got {}",
                format!("{:?}", self.compression).to_lowercase(),
                self.compression_level
            )));
        }
        let max_chunk = crate::limits::MAX_CHUNK_SIZE;
        if self.chunk_size > max_chunk {
            return Err(usage(format!(
                "--chunk-size must be at most {} MiB, got {} bytes",
                max_chunk >> 20,
                self.chunk_size
            )));
        }
        if self.spacetime_every > 0 {
            let width = u64::from(self.spacetime_width).min(cells.max(1));
            let pixels = u64::from(self.spacetime_rows).saturating_mul(width);
            let max = crate::limits::MAX_SPACETIME_PIXELS;
            if pixels > max {
                return Err(usage(format!(
                    "--spacetime-rows {} times an image width of {width} is {pixels} pixels, more than the limit of {max}",
                    self.spacetime_rows
                )));
            }
        }
        Ok(())
    }

    fn options(&self) -> Options {
        Options {
            encoding: match self.encoding {
                EncodingArg::Protobuf => Encoding::Protobuf,
                EncodingArg::Json => Encoding::Json,
            },
            compression: match self.compression {
                CompressionArg::Zstd => Compression::Zstd,
                CompressionArg::Lz4 => Compression::Lz4,
                CompressionArg::None => Compression::None,
            },
            compression_level: self.compression_level,
            compression_threads: 0,
            background: true,
            chunk_size: self.chunk_size,
            time_offset_ns: self.time_offset_ns,
            ring_every: self.ring_every,
            spacetime_every: self.spacetime_every,
            spacetime_rows: self.spacetime_rows,
            spacetime_width: self.spacetime_width,
        }
    }
}

/// A byte count with an optional K, M or G suffix (powers of 1024).
/// The `tca.run` description of a run started by this process: its
/// configuration, its step counts, this command line and this tool.
pub fn run_info(config: &Config, warmup: u64, steps: u64) -> RunInfo {
    RunInfo {
        config: config.clone(),
        warmup,
        steps,
        command_line: std::env::args().collect(),
        tool: "tca".into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        init_from: None,
    }
}

fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let (digits, unit) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&t[..i], c.to_ascii_uppercase()),
        _ => (t, 'B'),
    };
    let shift = match unit {
        'B' => 0,
        'K' => 10,
        'M' => 20,
        'G' => 30,
        _ => return Err(format!("'{text}' is not a size (use e.g. 65536, 256K, 1M)")),
    };
    let n: u64 = digits
        .parse()
        .map_err(|_| format!("'{text}' is not a size (use e.g. 65536, 256K, 1M)"))?;
    n.checked_mul(1 << shift)
        .filter(|&n| n > 0)
        .ok_or_else(|| format!("size '{text}' must be between 1 byte and 16 EiB"))
}

/// Set by SIGINT or SIGTERM; the run stops after the current step.
static STOP: AtomicBool = AtomicBool::new(false);

fn install_signal_handlers() -> CliResult {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM] {
        // A second signal while the file is being finished ends the process
        // at once, as users expect from a second Ctrl-C.
        signal_hook::flag::register_conditional_shutdown(sig, 130, &STOP)
            .and_then(|_| signal_hook::flag::register(sig, &STOP))
            .map_err(|e| anyhow!("cannot install signal handlers: {e}"))?;
    }
    Ok(())
}

/// Shows a progress bar on stderr once a run has taken a second, unless
/// quiet or stderr is not a terminal.
struct Progress {
    enabled: bool,
    total: u64,
    started: Instant,
    bar: Option<ProgressBar>,
}

impl Progress {
    fn new(quiet: bool, total: u64) -> Self {
        let enabled = !quiet && std::io::stderr().is_terminal();
        Self {
            enabled,
            total,
            started: Instant::now(),
            bar: None,
        }
    }

    fn step(&mut self, step: u64) {
        if !self.enabled || !step.is_multiple_of(16) {
            return;
        }
        if self.bar.is_none() && self.started.elapsed() >= Duration::from_secs(1) {
            // Started late on purpose: carry over the time and steps so far.
            let bar = ProgressBar::with_draw_target(Some(self.total), ProgressDrawTarget::stderr())
                .with_elapsed(self.started.elapsed())
                .with_position(step);
            bar.reset_eta();
            if let Ok(style) =
                ProgressStyle::with_template("{elapsed_precise} [{bar:40}] step {pos}/{len} {msg}")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            self.bar = Some(bar);
        }
        if let Some(bar) = &self.bar {
            bar.set_position(step);
            // indicatif's own rate estimate is thrown off by the late start.
            let secs = self.started.elapsed().as_secs_f64();
            let rate = step as f64 / secs;
            let left = self.total.saturating_sub(step) as f64 / rate.max(1e-9);
            bar.set_message(format!("({rate:.0} steps/s, eta {left:.0} s)"));
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Writes `,"name":` and `value` in JSON.
fn field<W: Write, T: serde::Serialize + ?Sized>(
    w: &mut W,
    name: &str,
    value: &T,
) -> std::io::Result<()> {
    write!(w, ",\"{name}\":")?;
    serde_json::to_writer(&mut *w, value)?;
    Ok(())
}

/// Writes the dump line of state `v`: its step, positions and speeds,
/// what `more` writes (with [`field`]), and the brake lights for the model
/// that has them.
fn dump_line<W: Write>(
    w: &mut W,
    v: &tca_sim::View<'_>,
    more: impl FnOnce(&mut W) -> std::io::Result<()>,
) -> std::io::Result<()> {
    write!(w, "{{\"step\":{}", v.step)?;
    field(w, "x", v.positions)?;
    field(w, "v", v.speeds)?;
    more(w)?;
    if !v.states.is_empty() {
        field(w, "brake", v.states)?;
    }
    writeln!(w, "}}")
}

/// Writes every step of a ring or a multi-lane road as a JSON line (a
/// multi-lane road's vehicles in identity order, as recordings list them;
/// an open road's road lane by road lane, with their identities, and their
/// road lanes).
struct Dump<'a> {
    w: &'a mut BufWriter<File>,
    steps: u64,
    start: Option<(&'a Start, &'a Config)>,
}

impl RingVisitor for Dump<'_> {
    type Output = std::io::Result<()>;

    fn visit<R: RuleSet>(self, ring: Ring<R>) -> std::io::Result<()> {
        let mut ring = from_start(ring, self.start);
        let w = self.w;
        let mut line = |ring: &Ring<R>| {
            dump_line(w, &ring.view(), |w| {
                if let Some(ids) = ring.ids() {
                    field(w, "ids", ids)?;
                    field(w, "exited", ring.exited())?;
                }
                Ok(())
            })
        };
        line(&ring)?;
        for _ in 0..self.steps {
            ring.step();
            line(&ring)?;
        }
        Ok(())
    }
}

impl RoadVisitor for Dump<'_> {
    type Output = std::io::Result<()>;

    fn visit<R: RuleSet>(self, road: MultiLane<R>) -> std::io::Result<()> {
        let w = self.w;
        let (mut road, mut ids) = road_from_start(road, self.start);
        let mut line = |ids: &tca_record::Identities| {
            dump_line(w, &ids.view(), |w| {
                field(w, "lane", ids.lanes())?;
                // An open road: the simulation's identities, each road
                // lane's next one and the leavers, as version 7 records
                // them.
                if let Some(o) = ids.open_road() {
                    field(w, "ids", o.ids)?;
                    field(w, "next_ids", o.next_ids)?;
                    field(w, "exited", o.exited)?;
                    field(w, "exit_lanes", o.exit_lanes)?;
                    field(w, "exit_ids", o.exit_ids)?;
                }
                Ok(())
            })
        };
        line(&ids)?;
        for _ in 0..self.steps {
            road.step();
            ids.update(&road);
            line(&ids)?;
        }
        Ok(())
    }
}

/// Records a ring of any model, with p and p0 taken from the schedules.
struct RecordAny<'a, W: Write + Seek + Send + 'static> {
    recorder: &'a mut Recorder<W>,
    config: &'a Config,
    warmup: u64,
    steps: u64,
    pool: &'a rayon::ThreadPool,
    progress: &'a mut Progress,
    /// Paces a live run.
    pacer: Option<Pacer>,
    start: Option<&'a Start>,
}

/// `road` moved to the recorded start of as many road lanes, if there is
/// one, with its identities (the recorded ones), else as it is with the
/// identities of a fresh road.
pub fn road_from_start<R: RuleSet>(
    road: MultiLane<R>,
    start: Option<(&Start, &Config)>,
) -> (MultiLane<R>, tca_record::Identities) {
    match start {
        Some((s, c)) => {
            let (road, ids) = s.apply_road(road, c);
            let ids = tca_record::Identities::with_ids(&road, ids)
                .expect("a recorded start numbers every vehicle once");
            (road, ids)
        }
        None => {
            let ids = tca_record::Identities::new(&road);
            (road, ids)
        }
    }
}

/// `ring` moved to the recorded start, if there is one.
pub fn from_start<R: RuleSet>(ring: Ring<R>, start: Option<(&Start, &Config)>) -> Ring<R> {
    match start {
        Some((s, c)) => s.apply(ring, c.seed, c.extra.light),
        None => ring,
    }
}

impl<W: Write + Seek + Send + 'static> RingVisitor for RecordAny<'_, W> {
    type Output = Result<Outcome, tca_record::RecordError>;

    fn visit<R: RuleSet>(self, ring: Ring<R>) -> Self::Output {
        let mut ring = from_start(ring, self.start.map(|s| (s, self.config)));
        ring.set_parallel(self.pool.current_num_threads() > 1);
        let progress = self.progress;
        let mut pacer = self.pacer;
        self.pool.install(|| {
            record_run(
                self.recorder,
                &mut ring,
                self.warmup,
                self.steps,
                &STOP,
                |s| {
                    progress.step(s);
                    if let Some(p) = &mut pacer {
                        p.step();
                    }
                },
            )
        })
    }
}

/// Records a multi-lane road of any model.
struct RecordRoad<'a, W: Write + Seek + Send + 'static> {
    recorder: &'a mut Recorder<W>,
    start: Option<(&'a Start, &'a Config)>,
    warmup: u64,
    steps: u64,
    pool: &'a rayon::ThreadPool,
    progress: &'a mut Progress,
    /// Paces a live run.
    pacer: Option<Pacer>,
}

impl<W: Write + Seek + Send + 'static> RoadVisitor for RecordRoad<'_, W> {
    type Output = Result<RoadOutcome, tca_record::RecordError>;

    fn visit<R: RuleSet>(self, road: MultiLane<R>) -> Self::Output {
        let (mut road, ids) = road_from_start(road, self.start);
        road.set_parallel(self.pool.current_num_threads() > 1);
        let progress = self.progress;
        let mut pacer = self.pacer;
        self.pool.install(|| {
            tca_record::record_road_from(
                self.recorder,
                &mut road,
                ids,
                (self.warmup, self.steps),
                &STOP,
                |road| {
                    progress.step(road.step_count());
                    if let Some(p) = &mut pacer {
                        p.step();
                    }
                },
            )
        })
    }
}

/// Writes the JSON-lines reference dump: one line per step, straight from
/// the simulator, with no recorder involved.
fn dump_states(
    path: &Path,
    job: &Job,
    config: &Config,
    start: Option<&Start>,
    (warmup, steps): (u64, u64),
) -> CliResult {
    let (out, file) = output::Output::create(path, job.force)?;
    let mut w = BufWriter::new(file);
    let dump = Dump {
        w: &mut w,
        steps: warmup + steps,
        start: start.map(|s| (s, config)),
    };
    if config.extra.road_lanes > 1 {
        config.with_road(dump)
    } else {
        config.with_ring(dump)
    }
    .map_err(job.param_error)?
    .map_err(|e| output::io_error("cannot write", path, &e))?;
    w.into_inner()
        .map_err(|e| e.into_error())
        .and_then(|f| f.sync_all())
        .map_err(|e| output::io_error("cannot write", path, &e))?;
    Ok(out.commit()?)
}

/// What `tca run` asks of a recorded run.
pub struct Job<'a> {
    /// The recording flags.
    pub rec: &'a RecordArgs,
    /// `--force`.
    pub force: bool,
    /// `--summary`, if given.
    pub summary: Option<&'a Path>,
    /// Warm-up steps W.
    pub warmup: u64,
    /// Measured steps T.
    pub steps: u64,
    /// The threads the simulation runs on.
    pub pool: rayon::ThreadPool,
    /// Names a bad model parameter by the flag that gave it.
    pub param_error: &'a dyn Fn(ParamError) -> CliError,
}

/// Runs `tca run` with `--out`, `--live` and/or `--dump-states`.
pub fn run(
    job: &Job,
    config: Config,
    start: Option<&Start>,
    summary_out: Option<(output::Output, File)>,
) -> CliResult {
    let rec = job.rec;
    let (warmup, steps) = (job.warmup, job.steps);
    if let Some(path) = &rec.dump_states {
        dump_states(path, job, &config, start, (warmup, steps))?;
    }
    if rec.out.is_none() && rec.live.is_none() {
        return Ok(());
    }
    if let Some(out) = &rec.out {
        if rec.dump_states.as_deref() == Some(out.as_path()) {
            return Err(usage("--dump-states and --out must name different files"));
        }
        if job.summary == Some(out.as_path()) {
            return Err(usage("--summary and --out must name different files"));
        }
    }
    let mut info = run_info(&config, warmup, steps);
    info.init_from = start.map(|s| tca_schema::run::InitFrom {
        file: s.source.file.clone(),
        step: s.source.step,
        vehicles: s.source.vehicles,
    });
    let opts = rec.options();
    // Validates the model's parameters before any file is created.
    config.validate().map_err(job.param_error)?;

    let name = match &rec.out {
        Some(out) => out.display().to_string(),
        None => "--live".into(),
    };
    let start_error = |e: tca_record::RecordError| match e {
        tca_record::RecordError::Option(m) => usage(m),
        tca_record::RecordError::Time { .. } => usage(e.to_string()),
        // The message already holds its cause: a chain would repeat it.
        e => CliError::Runtime(anyhow!("{name}: {e}")),
    };
    rec.check_limits(config.cells)?;
    crate::limits::vehicles(
        config.cells,
        config.vehicles,
        crate::limits::RECORD_BYTES_PER_VEHICLE,
    )?;
    opts.validate(&info).map_err(start_error)?;
    let live = rec
        .live
        .map(|addr| Live::start(addr, &opts, config.vehicles))
        .transpose()?;
    let pacer = live
        .as_ref()
        .map(|l| Pacer::new(rec.rate, l.watched(), &STOP));
    let task = Task {
        job,
        config: &config,
        start,
        pacer,
    };
    match (&rec.out, live) {
        (Some(out), live) => {
            // Written under .NAME.partial-PID and renamed once finished; a
            // device given with --force (/dev/full, /dev/null) is written
            // in place.
            let (target, file) = output::Output::create(out, job.force)?;
            let file = BufWriter::with_capacity(1 << 16, file);
            // Nothing of the run is in the partial file yet: dropping
            // `target` on this error removes it.
            let mut recorder = Recorder::new(file, &opts, &info).map_err(start_error)?;
            if let Some(l) = &live {
                recorder.set_tap(l.tap());
            }
            let (outcome, recorder, started) = task.run(recorder)?;
            if let Some(l) = live {
                l.stop();
            }
            let outcome = outcome.map_err(|e| anyhow!("recording into {}: {e}", out.display()))?;
            let finished = Finished {
                recorder,
                target,
                out,
                config: &config,
                warmup,
                init_from: start.map(|s| s.source.clone()),
                started,
                replaces: None,
            };
            finished.conclude(outcome, summary_out, &mut None)
        }
        (None, Some(live)) => {
            let recorder = Recorder::unrecorded(&opts, &info, live.tap()).map_err(start_error)?;
            let (outcome, recorder, started) = task.run(recorder)?;
            let url = live.url();
            live.stop();
            let outcome = outcome.map_err(|e| anyhow!("serving {url}: {e}"))?;
            let last_step = recorder.last_step().unwrap_or(0);
            served(
                &config,
                (warmup, last_step, started),
                outcome,
                start,
                summary_out,
                &url,
            )
        }
        (None, None) => Ok(()),
    }
}

/// A recorded or served run about to start.
struct Task<'a> {
    job: &'a Job<'a>,
    config: &'a Config,
    start: Option<&'a Start>,
    pacer: Option<Pacer>,
}

impl Task<'_> {
    /// Runs the simulation into `recorder` with a progress bar, stopping
    /// cleanly on SIGINT or SIGTERM; returns how it ended, the recorder
    /// and when it started.
    #[allow(clippy::type_complexity)]
    fn run<W: Write + Seek + Send + 'static>(
        self,
        mut recorder: Recorder<W>,
    ) -> CliResult<(
        Result<(Outcome, Option<LaneAverages>), tca_record::RecordError>,
        Recorder<W>,
        Instant,
    )> {
        install_signal_handlers()?;
        let (warmup, steps) = (self.job.warmup, self.job.steps);
        let started = Instant::now();
        let mut progress = Progress::new(self.job.rec.quiet, warmup + steps);
        let outcome = if self.config.extra.road_lanes > 1 {
            self.config
                .with_road(RecordRoad {
                    recorder: &mut recorder,
                    start: self.start.map(|s| (s, self.config)),
                    warmup,
                    steps,
                    pool: &self.job.pool,
                    progress: &mut progress,
                    pacer: self.pacer,
                })
                .map_err(self.job.param_error)?
                .map(|r| (r.outcome, Some(r.lanes)))
        } else {
            self.config
                .with_ring(RecordAny {
                    recorder: &mut recorder,
                    config: self.config,
                    warmup,
                    steps,
                    pool: &self.job.pool,
                    progress: &mut progress,
                    pacer: self.pacer,
                    start: self.start,
                })
                .map_err(self.job.param_error)?
                .map(|o| (o, None))
        };
        progress.finish();
        Ok((outcome, recorder, started))
    }
}

/// Ends a run served live without a file: prints (or writes) the summary
/// JSON and a one-line report; an interrupted run ends in an error.
fn served(
    config: &Config,
    (warmup, last_step, started): (u64, u64, Instant),
    (outcome, lanes): (Outcome, Option<LaneAverages>),
    start: Option<&Start>,
    summary_out: Option<(output::Output, File)>,
    url: &str,
) -> CliResult {
    let mut summary = Summary::new(config, warmup, &outcome.averages);
    if let Some(lanes) = lanes {
        summary.set_lanes(config, &outcome.averages, lanes);
    }
    summary.init_from = start.map(|s| s.source.clone());
    let mut json = serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)?;
    json.push('\n');
    match summary_out {
        Some((target, file)) => target.write_and_commit(file, json.as_bytes())?,
        None => crate::stdout::out!("{json}")?,
    }
    eprintln!(
        "served steps 0..={last_step} of {} on {url} ({:.2} s)",
        crate::words::count(config.vehicles, "vehicle"),
        started.elapsed().as_secs_f64()
    );
    if outcome.interrupted {
        return Err(CliError::Runtime(anyhow!(
            "interrupted at step {last_step}"
        )));
    }
    Ok(())
}

/// A recording whose run has ended, to be finished, named and summarised.
struct Finished<'a> {
    recorder: Recorder<BufWriter<File>>,
    target: output::Output,
    out: &'a Path,
    config: &'a Config,
    warmup: u64,
    init_from: Option<crate::init_from::Source>,
    started: Instant,
    /// The final name holds an earlier, interrupted attempt at this same
    /// run, complete up to this step: an interrupted file that reaches at
    /// least as far replaces it instead of taking another name.
    replaces: Option<u64>,
}

impl Finished<'_> {
    /// Writes the summary section, moves the file to its name (an
    /// interrupted one only to a free name), prints the summary JSON and
    /// the one-line report; an interrupted run ends in an error. `landed`
    /// gets the recording's path once it is under a name of its own.
    fn conclude(
        self,
        (outcome, lanes): (Outcome, Option<LaneAverages>),
        summary_out: Option<(output::Output, File)>,
        landed: &mut Option<PathBuf>,
    ) -> CliResult {
        let Self {
            recorder,
            target,
            out,
            config,
            warmup,
            init_from,
            started,
            replaces,
        } = self;
        let last_step = recorder.last_step().unwrap_or(0);
        let file = recorder
            .finish(&outcome.summary())
            .map_err(|e| anyhow!("finishing {}: {e}", out.display()))?;
        file.into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .map_err(|e| output::io_error("cannot write", out, &e))?;
        let bytes = std::fs::metadata(target.partial())
            .map(|m| m.len())
            .unwrap_or(0);
        // A finished file marked interrupted takes a free name, but never
        // replaces a complete recording.
        let interrupted_at = if outcome.interrupted {
            if replaces.is_some_and(|old| last_step >= old) {
                target.commit()?;
                Some(out.to_path_buf())
            } else {
                Some(target.commit_if_free())
            }
        } else {
            target.commit()?;
            None
        };
        *landed = Some(interrupted_at.clone().unwrap_or_else(|| out.to_path_buf()));

        let mut summary = Summary::new(config, warmup, &outcome.averages);
        if let Some(lanes) = lanes {
            summary.set_lanes(config, &outcome.averages, lanes);
        }
        summary.init_from = init_from;
        let mut json = serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)?;
        json.push('\n');
        match summary_out {
            Some((target, file)) => target.write_and_commit(file, json.as_bytes())?,
            None => crate::stdout::out!("{json}")?,
        }
        let vehicles = if config.extra.open.is_some() {
            format!(
                "an open road starting with {}",
                crate::words::count(config.vehicles, "vehicle")
            )
        } else {
            crate::words::count(config.vehicles, "vehicle")
        };
        eprintln!(
            "recorded steps 0..={last_step} of {vehicles} into {} ({:.1} MB, {:.2} s)",
            interrupted_at.as_deref().unwrap_or(out).display(),
            bytes as f64 / 1e6,
            started.elapsed().as_secs_f64()
        );
        if let Some(at) = interrupted_at {
            return Err(CliError::Runtime(anyhow!(
                "interrupted at step {last_step}; {} is complete up to there and marked interrupted{}",
                at.display(),
                if at == *out {
                    String::new()
                } else {
                    format!(" ({} is left as it was)", out.display())
                }
            )));
        }
        Ok(())
    }
}

/// Continues a recorded run (see `tca_study::resume`) on any model's ring
/// or multi-lane road: one job, visited as whichever the run is.
struct Resume<'a> {
    recorder: &'a mut Recorder<BufWriter<File>>,
    partial: &'a tca_study::resume::Partial,
    pool: &'a rayon::ThreadPool,
    progress: &'a mut Progress,
}

impl RingVisitor for Resume<'_> {
    type Output = tca_study::Result<Outcome>;

    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        ring.set_parallel(self.pool.current_num_threads() > 1);
        let progress = self.progress;
        self.pool.install(|| {
            self.partial
                .resume(self.recorder, &mut ring, &STOP, |s| progress.step(s))
        })
    }
}

impl RoadVisitor for Resume<'_> {
    type Output = tca_study::Result<RoadOutcome>;

    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Self::Output {
        road.set_parallel(self.pool.current_num_threads() > 1);
        let progress = self.progress;
        self.pool.install(|| {
            self.partial
                .resume_road(self.recorder, &mut road, &STOP, |s| progress.step(s))
        })
    }
}

/// The recorder options of a recording being resumed: what its `tca.run`
/// records; a recording of a version that does not record its chunks gets
/// the default ones.
fn resumed_options(rec: &RecordArgs, run: &tca_schema::run::RunMetadata) -> CliResult<Options> {
    let mut opts = rec.options();
    opts.encoding = match run.encoding {
        tca_schema::MessageEncoding::Protobuf => Encoding::Protobuf,
        tca_schema::MessageEncoding::Json => Encoding::Json,
    };
    opts.time_offset_ns = run.time_offset_ns;
    opts.ring_every = run.ring_every;
    opts.spacetime_every = run.spacetime_every;
    if let Some(c) = &run.chunks {
        opts.compression = match c.compression.as_str() {
            "lz4" => Compression::Lz4,
            "none" => Compression::None,
            _ => Compression::Zstd,
        };
        opts.compression_level = c.level;
        opts.chunk_size = c.size;
    }
    if let Some(st) = run.spacetime {
        // The recorder bins K cells into at most the width given; the
        // recorded width gives the same binning back, checked here.
        let cells = run.config.cells;
        let bin = cells.div_ceil(st.width.max(1));
        if st.bin != bin || cells.div_ceil(bin.max(1)) != st.width {
            return Err(usage(format!(
                "--resume: the recording's space-time layout ({} pixels, {} cells each) is not one this tca writes",
                st.width, st.bin
            )));
        }
        opts.spacetime_rows =
            u32::try_from(st.rows).map_err(|_| usage("--resume: spacetime_rows out of range"))?;
        opts.spacetime_width =
            u32::try_from(st.width).map_err(|_| usage("--resume: spacetime_width out of range"))?;
    }
    Ok(opts)
}

/// What `tca run --resume` takes from the command line besides the file.
pub struct ResumeJob<'a> {
    /// The recording flags (all refused but `--quiet`).
    pub rec: &'a RecordArgs,
    /// `--threads`.
    pub threads: usize,
    /// The threads the simulation runs on.
    pub pool: rayon::ThreadPool,
    /// `--summary`, if given.
    pub summary: Option<&'a Path>,
    /// `--force`.
    pub force: bool,
}

/// Runs `tca run --resume FILE`.
pub fn resume(job: ResumeJob<'_>, given: &Path) -> CliResult {
    let rec = job.rec;
    let source = tca_study::resume::find_source(given)?;
    let partial = tca_study::resume::Partial::read(&source.file)?;
    let run = &partial.run;
    let config = partial.config.clone();
    let out = source.out.as_path();
    if job.summary == Some(out) || job.summary == Some(&source.file) {
        return Err(usage("--summary must name another file than the recording"));
    }
    crate::limits::threads("--threads", job.threads)?;
    let opts = resumed_options(rec, run)?;
    let info = RunInfo {
        config: config.clone(),
        warmup: run.warmup,
        steps: run.steps,
        command_line: run.command_line.clone(),
        tool: "tca".into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        init_from: run.init_from.clone(),
    };
    rec.check_limits(config.cells)?;
    let refused = |e: tca_record::RecordError| usage(format!("--resume: {e}"));
    opts.validate(&info).map_err(refused)?;
    let pool = job.pool;
    let summary_out = match job.summary {
        Some(path) => Some(output::Output::create(path, job.force)?),
        None => None,
    };
    // The final name may hold the interrupted recording being continued,
    // or an earlier interrupted attempt at this same run (a resumed run
    // interrupted again leaves its file under a partial name beside it):
    // replacing either is the point. Anything else there is refused.
    let earlier = if source.file == source.out {
        Some(partial.last_step.unwrap_or(0))
    } else if std::fs::symlink_metadata(out).is_ok() {
        tca_study::resume::Partial::read(out)
            .ok()
            .filter(|p| {
                p.config == partial.config && p.run.warmup == run.warmup && p.run.steps == run.steps
            })
            .map(|p| p.last_step.unwrap_or(0))
    } else {
        None
    };
    let force = job.force || earlier.is_some();
    let (target, file) = output::Output::create(out, force)?;
    let file = BufWriter::with_capacity(1 << 16, file);
    let mut recorder =
        Recorder::resuming(file, &opts, &info, &partial.resumed()).map_err(refused)?;
    install_signal_handlers()?;
    let started = Instant::now();
    eprintln!(
        "resuming {} from step {} of {}",
        source.file.display(),
        partial.step(),
        run.warmup + run.steps
    );
    let mut progress = Progress::new(rec.quiet, run.warmup + run.steps);
    let refused = |e: ParamError| {
        usage(format!(
            "--resume: {}: {}",
            source.file.display(),
            e.message("the recorded configuration's parameter")
        ))
    };
    let job = Resume {
        recorder: &mut recorder,
        partial: &partial,
        pool: &pool,
        progress: &mut progress,
    };
    let outcome = if config.extra.road_lanes > 1 {
        config
            .with_road(job)
            .map_err(refused)?
            .map(|r| (r.outcome, Some(r.lanes)))?
    } else {
        (config.with_ring(job).map_err(refused)??, None)
    };
    progress.finish();
    let reached = recorder.last_step().unwrap_or(0);
    let finished = Finished {
        recorder,
        target,
        out,
        config: &config,
        warmup: run.warmup,
        init_from: run.init_from.as_ref().map(|f| crate::init_from::Source {
            file: f.file.clone(),
            step: f.step,
            vehicles: f.vehicles,
        }),
        started,
        replaces: earlier,
    };
    let mut landed = None;
    let result = finished.conclude(outcome, summary_out, &mut landed);
    // A partial left by the killed run is no longer needed once the new
    // file, wherever it landed, holds every step the partial did (an
    // interrupted source under the final name was replaced, or kept when
    // the new file could not replace it).
    if source.file != source.out
        && landed.is_some_and(|at| at != source.file)
        && reached >= partial.last_step.unwrap_or(0)
    {
        let _ = std::fs::remove_file(&source.file);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::parse_size;

    #[test]
    fn sizes_take_binary_suffixes() {
        assert_eq!(parse_size("65536"), Ok(65536));
        assert_eq!(parse_size("256K"), Ok(256 << 10));
        assert_eq!(parse_size("1m"), Ok(1 << 20));
        assert_eq!(parse_size("2G"), Ok(2 << 30));
        assert!(parse_size("0").is_err());
        assert!(parse_size("1X").is_err());
        assert!(parse_size("-1").is_err());
        assert!(parse_size("").is_err());
    }
}
