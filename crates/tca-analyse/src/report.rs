//! One recording, end to end: window selection from the metadata, the
//! streaming pass, and the output files (`summary.json`, CSV, PNG).

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use tca_schema::metadata;

use crate::analysis::{Analysis, AnalysisOptions, AnalysisResult, Discard, Observer, StepRow};
use crate::detector::{DetectorRow, DetectorSpec};
use crate::frame::Frame;
use crate::hist::{JointHistogram, MAX_TIME_CLASSES, Stats};
use crate::order::{OrderOptions, OrderRow};
use crate::output::{AtomicFile, write_atomic, write_png};
use crate::plot::{self, Bars};
use crate::source::{self, Decoding, Flow, MetadataRecords, RunInfo, SourceError, StreamStats};
use crate::spacetime::SpaceTimeOptions;

/// Seconds per hour: flows in vehicles/s times this are the paper's vehicles/h.
pub const SECONDS_PER_HOUR: f64 = 3600.0;
/// Cell length in metres (the paper's Delta X) of one-cell vehicles;
/// vehicles of L cells ride on cells of `CELL_METRES / L`
/// ([`RunInfo::cell_metres`]).
pub const CELL_METRES: f64 = 7.5;

/// Any failure of an analysis, as one line.
#[derive(Debug, thiserror::Error)]
pub enum AnalyseError {
    /// Reading the recording.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A frame that does not fit.
    #[error("{path}: {cause}")]
    Frame {
        /// The recording.
        path: PathBuf,
        /// The problem.
        cause: crate::analysis::FrameError,
    },
    /// Writing an output.
    #[error("{path}: {cause}")]
    Output {
        /// The output file.
        path: PathBuf,
        /// The cause.
        cause: io::Error,
    },
    /// Options that make no sense for this recording.
    #[error("{0}")]
    Usage(String),
    /// A readable MCAP file with nothing to analyse: no `tca.State`
    /// message at all (another tool's file, or one cut before its first step).
    #[error("{path}: no tca.State messages on {topic} (not a tca recording, or cut before its first step)", topic = tca_schema::topic::STATE)]
    NoStates {
        /// The recording.
        path: PathBuf,
    },
    /// A run recorded with no measured step (T = 0) and no window asked
    /// for: its default window, the measured steps, is empty.
    #[error(
        "{path}: the run measured no steps (T = 0, warm-up {warmup}): nothing to analyse; --from and --to choose steps of the warm-up"
    )]
    NoMeasuredSteps {
        /// The recording.
        path: PathBuf,
        /// Its warm-up W.
        warmup: u64,
    },
    /// A batch none of whose recordings could be analysed.
    #[error("--batch: {0}")]
    NothingAnalysed(String),
    /// Every state of the recording lies before the window.
    #[error("{path}: the recording {ends} at step {last}, before the window {from}..{to} begins", ends = if *.truncated { "was cut short" } else { "ends" }, to = to.map(|t| format!("={t}")).unwrap_or_default())]
    WindowNotReached {
        /// The recording.
        path: PathBuf,
        /// First step of the window.
        from: u64,
        /// Last step of the window, if bounded.
        to: Option<u64>,
        /// Last step the recording holds.
        last: u64,
        /// Whether the file was cut short (a killed recorder).
        truncated: bool,
    },
}

/// What to analyse in one recording and what to write.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// First step (default: the first measured step after the warm-up).
    pub from: Option<u64>,
    /// Last step (default: the last measured step).
    pub to: Option<u64>,
    /// Cell range `start, len` for the diagram and histograms.
    pub cells: Option<(u32, u32)>,
    /// Detectors.
    pub detectors: Vec<DetectorSpec>,
    /// Detector period in steps.
    pub period: u64,
    /// Space-time diagram (`None`: not drawn).
    pub spacetime: Option<SpaceTimeOptions>,
    /// Order parameters (`None`: not computed).
    pub order: Option<OrderOptions>,
    /// Class width of the time gap and time headway histograms, in s.
    pub time_class: f64,
    /// Whether to draw PNG plots (CSV and JSON are always written).
    pub plots: bool,
    /// Decode on a second thread while analysing (off: one thread, as in
    /// batch mode where recordings run in parallel).
    pub pipeline: bool,
    /// Jam detection (`None`: not done).
    pub jams: Option<crate::jam::JamOptions>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            from: None,
            to: None,
            cells: None,
            detectors: Vec::new(),
            period: 60,
            spacetime: Some(SpaceTimeOptions::default()),
            order: Some(OrderOptions::default()),
            time_class: 0.5,
            plots: true,
            pipeline: true,
            jams: Some(crate::jam::JamOptions::default()),
        }
    }
}

/// The outcome of analysing one recording.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The recording.
    pub path: PathBuf,
    /// Its `tca.run` parameters.
    pub run: RunInfo,
    /// Its metadata records.
    pub metadata: MetadataRecords,
    /// The window analysed: first step and last step requested.
    pub window: (u64, Option<u64>),
    /// Counts of the streaming pass.
    pub stream: StreamStats,
    /// The measurements.
    pub result: AnalysisResult,
    /// The `summary.json` document.
    pub summary: Value,
    /// A road of several road lanes: each road lane's averages and the
    /// lane changes (`None` for a single lane).
    pub lanes: Option<crate::road::RoadLanes>,
}

/// Streams the per-step rows into CSV files as they come.
pub(crate) struct CsvObserver {
    series: AtomicFile,
    order: Option<AtomicFile>,
    detectors: Option<AtomicFile>,
    error: Option<io::Error>,
    series_path: PathBuf,
}

impl CsvObserver {
    /// The observer writing `series.csv`, and `order.csv` and
    /// `detectors.csv` when `opts` asks for them, into `dir`.
    pub(crate) fn create(dir: &Path, opts: &RunOptions) -> Result<Self, AnalyseError> {
        std::fs::create_dir_all(dir).map_err(out_err(dir))?;
        let series_path = dir.join("series.csv");
        let mut series = AtomicFile::create(&series_path).map_err(out_err(&series_path))?;
        writeln!(series, "step,density,mean_speed,flow,stopped").map_err(out_err(&series_path))?;
        let order = match opts.order {
            Some(o) => {
                let p = dir.join("order.csv");
                let mut f = AtomicFile::create(&p).map_err(out_err(&p))?;
                let mut head = String::from("step,nearest_neighbour,inhomogeneity");
                for d in 1..=o.max_offset {
                    head.push_str(&format!(",correlation_{d}"));
                }
                writeln!(f, "{head}").map_err(out_err(&p))?;
                Some(f)
            }
            None => None,
        };
        let detectors = if opts.detectors.is_empty() {
            None
        } else {
            let p = dir.join("detectors.csv");
            let mut f = AtomicFile::create(&p).map_err(out_err(&p))?;
            writeln!(
                f,
                "detector,kind,cell,width,start,end,steps,count,flow,flow_vph,density,occupancy,time_mean_speed,space_mean_speed"
            )
            .map_err(out_err(&p))?;
            Some(f)
        };
        Ok(Self {
            series,
            order,
            detectors,
            error: None,
            series_path,
        })
    }

    /// Puts the files in place, or gives the first write error.
    pub(crate) fn commit(self, dir: &Path) -> Result<(), AnalyseError> {
        if let Some(e) = self.error {
            return Err(AnalyseError::Output {
                path: self.series_path,
                cause: e,
            });
        }
        self.series
            .commit()
            .map_err(out_err(&dir.join("series.csv")))?;
        if let Some(f) = self.order {
            f.commit().map_err(out_err(&dir.join("order.csv")))?;
        }
        if let Some(f) = self.detectors {
            f.commit().map_err(out_err(&dir.join("detectors.csv")))?;
        }
        Ok(())
    }

    fn keep(&mut self, r: io::Result<()>) {
        if let Err(e) = r
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| v.to_string()).unwrap_or_default()
}

impl Observer for CsvObserver {
    fn step(&mut self, r: &StepRow) {
        let res = writeln!(
            self.series,
            "{},{},{},{},{}",
            r.step,
            r.density(),
            r.mean_speed(),
            r.flow(),
            r.stopped
        );
        self.keep(res);
    }

    fn order(&mut self, r: &OrderRow) {
        let Some(f) = &mut self.order else { return };
        let mut res = write!(f, "{},{},{}", r.step, r.nearest_neighbour, r.inhomogeneity);
        for c in &r.correlation {
            res = res.and_then(|()| write!(f, ",{c}"));
        }
        let res = res.and_then(|()| writeln!(f));
        self.keep(res);
    }

    fn detector(&mut self, r: &DetectorRow) {
        let Some(f) = &mut self.detectors else { return };
        let (kind, width) = match r.spec.width {
            Some(w) => ("finite", w.to_string()),
            None => ("point", String::new()),
        };
        let res = writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.detector,
            kind,
            r.spec.cell,
            width,
            r.start,
            r.end,
            r.steps,
            r.count,
            r.flow,
            r.flow * SECONDS_PER_HOUR,
            r.density,
            r.occupancy,
            opt(r.time_mean_speed),
            opt(r.space_mean_speed)
        );
        self.keep(res);
    }
}

pub(crate) fn out_err(path: &Path) -> impl Fn(io::Error) -> AnalyseError + '_ {
    move |source| AnalyseError::Output {
        path: path.to_path_buf(),
        cause: source,
    }
}

/// Analyses one recording; with `out` it writes every output file there.
/// A road of several road lanes (a ring or an open road) is analysed as a
/// whole and per road lane ([`crate::road`]).
pub fn analyse(
    path: &Path,
    opts: &RunOptions,
    out: Option<&Path>,
) -> Result<RunReport, AnalyseError> {
    let records = source::read_metadata(path)?;
    let run = RunInfo::from_metadata(&records, path)?;
    let (from, to) = window(path, &records, &run, opts)?;
    let aopts = analysis_options(&run, opts, (from, to));
    let road_lanes = run.meta.as_ref().map_or(1, |m| m.config.road_lanes());
    if road_lanes > tca_sim::multilane::MAX_ROAD_LANES {
        return Err(AnalyseError::Source(SourceError::RunMetadata {
            path: path.to_path_buf(),
            reason: format!(
                "{road_lanes} road lanes, more than the {} tca simulates",
                tca_sim::multilane::MAX_ROAD_LANES
            ),
        }));
    }
    if road_lanes > 1 {
        return crate::road::analyse_road(path, opts, out, (records, run), aopts, road_lanes);
    }
    let mut analysis = Analysis::new(aopts);

    let (stream, result) = match out {
        Some(dir) => {
            let mut obs = CsvObserver::create(dir, opts)?;
            let stream = run_stream(path, &mut analysis, &mut obs, opts.pipeline)?;
            let result = analysis.finish(&mut obs);
            obs.commit(dir)?;
            (stream, result)
        }
        None => {
            let stream = run_stream(path, &mut analysis, &mut Discard, opts.pipeline)?;
            (stream, analysis.finish(&mut Discard))
        }
    };

    let summary = summary_json(
        path,
        &records,
        &run,
        (from, to),
        &stream,
        &result,
        opts.time_class,
    );
    let report = RunReport {
        path: path.to_path_buf(),
        run,
        metadata: records,
        window: (from, to),
        stream,
        result,
        summary,
        lanes: None,
    };
    if let Some(dir) = out {
        write_outputs(dir, &report, opts)?;
    }
    Ok(report)
}

/// The window of steps to analyse: as asked, else the measured window of
/// the run, else up to the last step the recorder wrote.
fn window(
    path: &Path,
    records: &MetadataRecords,
    run: &RunInfo,
    opts: &RunOptions,
) -> Result<(u64, Option<u64>), AnalyseError> {
    let measured = run.measured_window();
    let from = opts.from.or(measured.map(|m| m.0)).unwrap_or(0);
    // The last step: as asked, else the end of the measured window, else
    // the last step the recorder wrote (it also sizes the space-time image).
    let last_written = records
        .get(metadata::SUMMARY)
        .and_then(|s| s.get(metadata::key::LAST_STEP))
        .and_then(|v| v.parse::<u64>().ok());
    let to = opts
        .to
        .or(if opts.from.is_some() {
            None
        } else {
            measured.and_then(|m| m.1)
        })
        .or(last_written);
    if to.is_some_and(|to| to < from) {
        // Without --from and --to the window is the recording's own: the
        // file, not the request, has nothing in it.
        if let (None, None, Some(0), Some(warmup)) = (opts.from, opts.to, run.steps, run.warmup) {
            return Err(AnalyseError::NoMeasuredSteps {
                path: path.to_path_buf(),
                warmup,
            });
        }
        return Err(AnalyseError::Usage(format!(
            "{}: window --from {from} --to {} is empty",
            path.display(),
            to.unwrap_or(0)
        )));
    }
    Ok((from, to))
}

/// What the streaming analysis of `run` measures over the window.
fn analysis_options(
    run: &RunInfo,
    opts: &RunOptions,
    (from, to): (u64, Option<u64>),
) -> AnalysisOptions {
    AnalysisOptions {
        from,
        to,
        cells: opts.cells,
        detectors: opts.detectors.clone(),
        period: opts.period,
        spacetime: opts.spacetime,
        order: opts.order,
        vmax: run.vmax.unwrap_or(5),
        length: run.length(),
        jams: opts.jams,
        // TASEP moves a vehicle several hops in a step and records the
        // last: its speeds are the flux, as `tca run` counts them.
        flux: run.scheme() == Some(tca_schema::run::UpdateScheme::RandomSequential),
    }
}

/// Streams the states of PATH from step FROM (to TO) into CONSUME, naming
/// PATH in every error; a recording without a state is an error. The one
/// pass of single-lane and multi-lane analyses alike.
pub(crate) fn stream_window(
    path: &Path,
    from: u64,
    to: Option<u64>,
    pipeline: bool,
    consume: impl FnMut(&tca_schema::State) -> Result<Flow, crate::analysis::FrameError>,
) -> Result<StreamStats, AnalyseError> {
    let decoding = if pipeline {
        Decoding::Pipelined
    } else {
        Decoding::Inline
    };
    let outcome = source::stream_states(path, from, to, decoding, consume)?;
    let stats = outcome.map_err(|source| AnalyseError::Frame {
        path: path.to_path_buf(),
        cause: source,
    })?;
    if stats.decoded == 0 && stats.skipped == 0 {
        return Err(AnalyseError::NoStates {
            path: path.to_path_buf(),
        });
    }
    Ok(stats)
}

fn run_stream(
    path: &Path,
    analysis: &mut Analysis,
    obs: &mut impl Observer,
    pipeline: bool,
) -> Result<StreamStats, AnalyseError> {
    let (_, to) = analysis.window();
    let from = analysis.window_start();
    let consume = |state: &tca_schema::State| {
        if analysis.past_window(state.step) {
            return Ok(Flow::Stop);
        }
        analysis
            .push(&Frame::from_state(state), obs)
            .map(|()| Flow::Continue)
    };
    let stats = stream_window(path, from, to, pipeline, consume)?;
    if stats.decoded == 0 {
        return Err(AnalyseError::WindowNotReached {
            path: path.to_path_buf(),
            from,
            to,
            last: stats.last_step.unwrap_or(0),
            truncated: stats.truncated,
        });
    }
    Ok(stats)
}

fn stats_json(s: &Stats) -> Value {
    s.to_json()
}

/// The `summary.json` document.
pub(crate) fn summary_json(
    path: &Path,
    records: &MetadataRecords,
    run: &RunInfo,
    window: (u64, Option<u64>),
    stream: &StreamStats,
    r: &AnalysisResult,
    time_class: f64,
) -> Value {
    let g = &r.global;
    let h = &r.hist;
    let (length, cell_m) = (run.length(), run.cell_metres());
    let mut doc = json!({
        "recording": path.file_name().map(|n| n.to_string_lossy().into_owned()),
        "window": {
            "from": window.0,
            "to": window.1,
            "first_step": r.steps_seen.map(|s| s.0),
            "last_step": r.steps_seen.map(|s| s.1),
        },
        "steps": g.means.steps,
        "vehicles": r.vehicles,
        "cells": r.cells,
        "density": g.means.density,
        "mean_speed": g.means.mean_speed,
        "mean_speed_std": g.means.mean_speed_std,
        "flow": g.means.flow,
        "flow_std": g.means.flow_std,
        "flow_se": g.se.flow_se,
        "mean_speed_se": g.se.mean_speed_se,
        "se_method": g.se.method(),
        "stopped_fraction": g.means.stopped_fraction,
        "flow_vph": g.means.flow * SECONDS_PER_HOUR,
        "density_vpkm": g.means.density * 1000.0 / cell_m,
        "mean_speed_kmh": g.means.mean_speed * cell_m * SECONDS_PER_HOUR / 1000.0,
        "speed": stats_json(&h.speed_stats()),
        "space_gap": stats_json(&h.gap_stats(0)),
        "space_headway": stats_json(&h.gap_stats(length)),
        "time_gap": stats_json(&h.time_stats(0)),
        "time_headway": stats_json(&h.time_stats(length)),
        "time_class_width": time_class,
        "vehicle_steps": h.total(),
        "truncated": stream.truncated,
        "messages_decoded": stream.decoded,
    });
    let obj = doc.as_object_mut().expect("an object");
    if length > 1 {
        // Only for long vehicles, so one-cell summaries keep their bytes.
        let gaps = h.gap_stats(0);
        let heads = h.gap_stats(length);
        obj.insert(
            "vehicle_length".into(),
            json!({
                "cells": length,
                "cell_metres": cell_m,
                "metres": cell_m * f64::from(length),
                "space_gap_mean_m": gaps.mean * cell_m,
                "space_headway_mean_m": heads.mean * cell_m,
            }),
        );
    }
    if r.open {
        let per_step = |n: u64| {
            if g.means.steps == 0 {
                0.0
            } else {
                n as f64 / g.means.steps as f64
            }
        };
        obj.insert(
            "open_road".into(),
            json!({
                "vehicles_min": r.vehicles_range.0,
                "vehicles_max": r.vehicles_range.1,
                "entered": r.entered,
                "left": r.left,
                "inflow": per_step(r.entered),
                "outflow": per_step(r.left),
            }),
        );
    }
    if let Some(j) = &r.jams {
        obj.insert("jams".into(), jams_json(j));
    }
    if let Some(o) = &r.order {
        obj.insert(
            "order".into(),
            json!({
                "steps": o.steps,
                "nearest_neighbour": o.nearest_neighbour,
                "inhomogeneity": o.inhomogeneity,
                "correlation": o.correlation,
            }),
        );
    }
    if let Some(img) = &r.spacetime {
        obj.insert(
            "spacetime".into(),
            json!({
                "width": img.width,
                "height": img.height,
                "cells_per_pixel": r.spacetime_bins.0,
                "steps_per_pixel": r.spacetime_bins.1,
            }),
        );
    }
    // The run's parameters as recorded: the configuration flattened to the
    // top level (model, vmax, p0, p, seed, ...) where it does not clash
    // with a measured key, and every tca.run entry under "run".
    if let Some(Value::Object(cfg)) = &run.config {
        for (k, v) in cfg {
            obj.entry(k.clone()).or_insert_with(|| v.clone());
        }
    }
    if let Some(w) = run.warmup {
        obj.insert("warmup".into(), json!(w));
    }
    if let Some(t) = run.steps {
        obj.insert("steps_requested".into(), json!(t));
    }
    let mut run_obj = serde_json::Map::new();
    for (k, v) in &run.raw {
        let parsed = if k == metadata::key::CONFIG || k == metadata::key::COMMAND_LINE {
            serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.clone()))
        } else {
            Value::String(v.clone())
        };
        run_obj.insert(k.clone(), parsed);
    }
    obj.insert("run".into(), Value::Object(run_obj));
    if let Some(s) = records.get(metadata::SUMMARY) {
        let mut rec = serde_json::Map::new();
        for (k, v) in s {
            let parsed = serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.clone()));
            rec.insert(k.clone(), parsed);
        }
        obj.insert("recorded_summary".into(), Value::Object(rec));
    }
    doc
}

fn probabilities(counts: &[u64], extra: u64) -> Vec<f64> {
    let total: u64 = counts.iter().sum::<u64>() + extra;
    counts
        .iter()
        .map(|&c| {
            if total == 0 {
                0.0
            } else {
                c as f64 / total as f64
            }
        })
        .collect()
}

/// Writes an integer-class histogram CSV.
/// The colour key of the space-time diagram: one swatch per colour used.
fn spacetime_key(
    colouring: Option<crate::spacetime::Colouring>,
    vmax: u64,
    binned: bool,
) -> Vec<(String, [u8; 3])> {
    use crate::spacetime::{Colouring, speed_colour};
    let mut key = match colouring.unwrap_or(Colouring::Stopped) {
        Colouring::Plain => vec![("vehicle".to_string(), [0, 0, 0])],
        Colouring::Stopped => vec![
            ("moving vehicle".to_string(), [0, 0, 0]),
            ("stopped (v = 0)".to_string(), [200, 0, 0]),
        ],
        Colouring::Speed => (0..=vmax.min(12))
            .map(|v| {
                let c = speed_colour(v as f64 / vmax.max(1) as f64);
                (
                    format!("v = {v} cells/s"),
                    [c[0].round() as u8, c[1].round() as u8, c[2].round() as u8],
                )
            })
            .collect(),
    };
    key.push(("empty cell".to_string(), [255, 255, 255]));
    if binned {
        key.push(("paler: part-filled pixel".to_string(), [200, 200, 200]));
    }
    key
}

/// Writes `jams.csv`, `jam-sizes.csv` and `jam-lifetimes.csv`.
fn write_jams(dir: &Path, jams: &crate::jam::JamResult) -> Result<(), AnalyseError> {
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    let path = dir.join("jams.csv");
    let write = || -> io::Result<()> {
        let mut f = AtomicFile::create(&path)?;
        writeln!(
            f,
            "id,first_step,last_step,lifetime,max_size,mean_size,upstream_front_speed,downstream_front_speed,vehicles_out"
        )?;
        for j in &jams.jams {
            writeln!(
                f,
                "{},{},{},{},{},{},{},{},{}",
                j.id,
                j.first_step,
                j.last_step,
                j.lifetime(),
                j.max_size,
                j.mean_size(),
                opt(j.upstream_front_speed()),
                opt(j.downstream_front_speed()),
                j.vehicles_out
            )?;
        }
        f.commit()
    };
    write().map_err(out_err(&path))?;
    let path = dir.join("jam-sizes.csv");
    let total: u64 = jams.sizes.iter().sum();
    let write = || -> io::Result<()> {
        let mut f = AtomicFile::create(&path)?;
        writeln!(f, "size,jam_steps,probability")?;
        for (size, &c) in jams.sizes.iter().enumerate().filter(|(_, c)| **c > 0) {
            writeln!(f, "{size},{c},{}", c as f64 / total as f64)?;
        }
        f.commit()
    };
    write().map_err(out_err(&path))?;
    let path = dir.join("jam-lifetimes.csv");
    let count = jams.jams.len() as f64;
    let write = || -> io::Result<()> {
        let mut f = AtomicFile::create(&path)?;
        writeln!(f, "lifetime,jams,probability")?;
        for (life, c) in jams.lifetimes() {
            writeln!(f, "{life},{c},{}", c as f64 / count)?;
        }
        f.commit()
    };
    write().map_err(out_err(&path))
}

/// The `jams` object of `summary.json`.
fn jams_json(jams: &crate::jam::JamResult) -> Value {
    let s = jams.summary();
    json!({
        "jam_min": jams.min_size,
        "min_lifetime": jams.min_lifetime,
        "count": s.count,
        "mean_size": s.mean_size,
        "mean_lifetime": s.mean_lifetime,
        "long_lived": s.long_lived,
        "upstream_front_speed": {"median": s.upstream_front_speed.0, "mean": s.upstream_front_speed.1},
        "downstream_front_speed": {"median": s.downstream_front_speed.0, "mean": s.downstream_front_speed.1},
        "outflow": s.outflow,
        "outflow_vph": s.outflow.map(|q| q * SECONDS_PER_HOUR),
    })
}

fn int_hist_csv(
    path: &Path,
    head: &str,
    counts: &[u64],
    offset: u64,
    open_last: bool,
) -> io::Result<()> {
    let probs = probabilities(counts, 0);
    let mut f = AtomicFile::create(path)?;
    writeln!(f, "{head},count,probability")?;
    for (j, (&c, p)) in counts.iter().zip(&probs).enumerate() {
        let class = j as u64 + offset;
        if open_last && j + 1 == counts.len() {
            writeln!(f, ">={class},{c},{p}")?;
        } else {
            writeln!(f, "{class},{c},{p}")?;
        }
    }
    f.commit()
}

/// Writes a time histogram CSV with its +infinity class last.
fn time_hist_csv(path: &Path, classes: &[u64], infinite: u64, width: f64) -> io::Result<()> {
    let total = classes.iter().sum::<u64>() + infinite;
    let p = |c: u64| {
        if total == 0 {
            0.0
        } else {
            c as f64 / total as f64
        }
    };
    let mut f = AtomicFile::create(path)?;
    writeln!(f, "from_s,to_s,count,probability")?;
    for (j, &c) in classes.iter().enumerate() {
        writeln!(
            f,
            "{},{},{c},{}",
            j as f64 * width,
            (j + 1) as f64 * width,
            p(c)
        )?;
    }
    writeln!(f, "+inf,+inf,{infinite},{}", p(infinite))?;
    f.commit()
}

fn write_outputs(dir: &Path, rep: &RunReport, opts: &RunOptions) -> Result<(), AnalyseError> {
    write_outputs_of(dir, rep, opts, "")
}

/// Writes the histograms, plots, space-time diagram, jams and
/// `summary.json` of `rep` into `dir`; `of` follows the plots' titles
/// (` of road lane 1`; empty for a whole recording).
pub(crate) fn write_outputs_of(
    dir: &Path,
    rep: &RunReport,
    opts: &RunOptions,
    of: &str,
) -> Result<(), AnalyseError> {
    let h: &JointHistogram = &rep.result.hist;
    let w = opts.time_class;
    let p = |name: &str| dir.join(name);
    let speed = h.speed_counts();
    let gaps = h.gap_counts();
    let over = h.overflowed();
    let length = rep.run.length();
    let need = h.time_classes_needed(length, w);
    if need > MAX_TIME_CLASSES {
        // The saturated count says nothing: name the largest headway and
        // the narrowest class that fits it, rounded up to two digits.
        let t = h.largest_time(length).unwrap_or(0.0);
        let least = t / (MAX_TIME_CLASSES - 1) as f64;
        let digit = 10f64.powi(least.log10().floor() as i32 - 1);
        let least = (least / digit * (1.0 + 1e-12)).ceil() * digit;
        return Err(AnalyseError::Usage(format!(
            "--time-class {w:?}: the time headways of {} reach {t} s, more than the limit of {MAX_TIME_CLASSES} classes of that width; use --time-class {least:.1e} or more",
            rep.path.display()
        )));
    }
    let (gt, gt_inf) = h.time_counts(0, w);
    let (ht, ht_inf) = h.time_counts(length, w);
    let files: [(&str, io::Result<()>); 5] = [
        (
            "hist_speed.csv",
            int_hist_csv(&p("hist_speed.csv"), "v", &speed, 0, false),
        ),
        (
            "hist_space_gap.csv",
            int_hist_csv(&p("hist_space_gap.csv"), "g_s", &gaps, 0, over),
        ),
        (
            "hist_space_headway.csv",
            int_hist_csv(
                &p("hist_space_headway.csv"),
                "h_s",
                &gaps,
                u64::from(length),
                over,
            ),
        ),
        (
            "hist_time_gap.csv",
            time_hist_csv(&p("hist_time_gap.csv"), &gt, gt_inf, w),
        ),
        (
            "hist_time_headway.csv",
            time_hist_csv(&p("hist_time_headway.csv"), &ht, ht_inf, w),
        ),
    ];
    for (name, r) in files {
        r.map_err(out_err(&p(name)))?;
    }
    if opts.plots {
        // Integer classes of width 1 from `origin`.
        let int_bars = |title: &str, x_label: &str, origin: f64, counts: &[u64], open_last| Bars {
            title: title.into(),
            x_label: x_label.into(),
            origin,
            width: 1.0,
            probabilities: probabilities(counts, 0),
            infinite: None,
            open_last,
        };
        // Classes of width `w` s, and the +infinity class of stopped vehicles.
        let time_bars = |title: &str, x_label: &str, counts: &[u64], inf: u64| Bars {
            title: title.into(),
            x_label: x_label.into(),
            origin: 0.0,
            width: w,
            probabilities: probabilities(counts, inf),
            infinite: Some(inf as f64 / (counts.iter().sum::<u64>() + inf).max(1) as f64),
            open_last: false,
        };
        let charts = [
            (
                "hist_speed.png",
                int_bars(
                    &format!("Distribution of the speeds{of}"),
                    "Speed v [cells/s]",
                    0.0,
                    &speed,
                    false,
                ),
            ),
            (
                "hist_space_gap.png",
                int_bars(
                    &format!("Distribution of the space gaps{of}"),
                    "Space gap g_s [cells]",
                    0.0,
                    &gaps,
                    over,
                ),
            ),
            (
                "hist_space_headway.png",
                int_bars(
                    &format!("Distribution of the space headways{of}"),
                    "Space headway h_s [cells]",
                    1.0,
                    &gaps,
                    over,
                ),
            ),
            (
                "hist_time_gap.png",
                time_bars(
                    &format!("Distribution of the time gaps{of}"),
                    "Time gap g_t [s]",
                    &gt,
                    gt_inf,
                ),
            ),
            (
                "hist_time_headway.png",
                time_bars(
                    &format!("Distribution of the time headways{of}"),
                    "Time headway h_t [s]",
                    &ht,
                    ht_inf,
                ),
            ),
        ];
        for (name, bars) in &charts {
            plot::histogram_png(&p(name), bars).map_err(out_err(&p(name)))?;
        }
    }
    if let Some(img) = &rep.result.spacetime {
        write_png(&p("spacetime.png"), img.width, img.height, &img.rgb)
            .map_err(out_err(&p("spacetime.png")))?;
        if opts.plots
            && let Some((first, last)) = rep.result.steps_seen
        {
            let (c0, len) = opts.cells.unwrap_or((0, rep.result.cells));
            let title = format!(
                "Space-time diagram{of}: K = {} cells, k = {:.4}, steps {first}..{last}",
                rep.result.cells, rep.result.global.means.density
            );
            let key = spacetime_key(
                opts.spacetime.map(|o| o.colouring),
                rep.summary.get("vmax").and_then(Value::as_u64).unwrap_or(5),
                rep.result.spacetime_bins != (1, 1),
            );
            plot::spacetime_png(
                &p("spacetime_axes.png"),
                img,
                (c0, len),
                (first, last),
                &title,
                &key,
            )
            .map_err(out_err(&p("spacetime_axes.png")))?;
        }
    }
    if let Some(jams) = &rep.result.jams {
        write_jams(dir, jams)?;
    }
    let text = serde_json::to_string_pretty(&rep.summary).expect("JSON values serialise");
    write_atomic(&p("summary.json"), format!("{text}\n").as_bytes())
        .map_err(out_err(&p("summary.json")))?;
    Ok(())
}
