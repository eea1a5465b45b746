//! Many recordings: one row each in `fundamental.csv`, the (k, q) and
//! (k, v_s) fundamental diagrams with one curve per parameter set, and the
//! paper's density-resolved histograms of v, g_s and g_t.
//!
//! Recordings are analysed in parallel (rayon); results are collected in
//! input order, so the outputs do not depend on scheduling.
//!
//! A recording that cannot be analysed (damaged, cut before the window,
//! not a tca recording) does not stop the batch: it becomes a
//! [`BatchItem::Skipped`] with its reason, the outputs cover the others and
//! `skipped.csv` lists it. A user with hundreds of stored runs learns of
//! every bad file in one pass instead of one per attempt.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::analysis::GlobalAverages;
use crate::fundamental::{
    Column, DiagramCurve, DiagramPoint, draw_fundamental, optional, quoted, write_csv,
};
use crate::hist::{JointHistogram, class_of};
use crate::output::AtomicFile;
use crate::plot::{self, HeatMap};
use crate::plot::{LanePoint, Lines};
use crate::report::{self, AnalyseError, CELL_METRES, RunOptions, RunReport, SECONDS_PER_HOUR};
use crate::road::{RoadLanes, per_lane};

/// Options of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchOptions {
    /// Window and class options applied to every recording (its space-time
    /// diagram, order parameters and detectors are not used in a batch).
    pub run: RunOptions,
    /// Space-gap classes shown in the heat map: `0..n - 1`, then `>= n - 1`
    /// (the paper shows 0..9 and ">= 10").
    pub gap_rows: u32,
    /// Largest finite time gap shown in the heat map, in s; larger finite
    /// values share one class, and +infinity has its own row on top.
    pub time_max: f64,
}

impl Default for BatchOptions {
    fn default() -> Self {
        Self {
            run: RunOptions::default(),
            gap_rows: 11,
            time_max: 10.0,
        }
    }
}

/// The recordings named: files as given, directories expanded to their
/// `.mcap` files in name order.
pub fn expand_inputs(inputs: &[PathBuf]) -> io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap") && f.is_file())
                .collect();
            found.sort();
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// A parameter set: everything in the configuration but N and the seed.
fn set_key(cfg: Option<&Value>) -> (String, String) {
    let Some(Value::Object(c)) = cfg else {
        return ("unknown".into(), "unknown parameters".into());
    };
    let mut key = c.clone();
    key.remove("vehicles");
    key.remove("seed");
    let text = |k: &str| c.get(k).map(value_label).unwrap_or_else(|| "?".into());
    let mut label = format!(
        "{} K={} vmax={}",
        text("model"),
        text("cells"),
        text("vmax")
    );
    // p0 is a parameter of its own only where the catalogue says so; a
    // configuration that names no model shows it, an unknown model not.
    if c.get("model")
        .and_then(Value::as_str)
        .is_none_or(|m| tca_sim::Model::from_name(m).is_some_and(tca_sim::Model::has_p0))
    {
        label.push_str(&format!(" p0={}", text("p0")));
    }
    label.push_str(&format!(" p={}", text("p")));
    // Several road lanes: their number and rules (one road lane's label
    // stays as it was).
    if let Some(Value::Object(e)) = c.get("extra")
        && let Some(r) = e.get("road_lanes")
    {
        let mode = e
            .get("lane_change")
            .and_then(|l| l.get("mode"))
            .map(value_label)
            .unwrap_or_else(|| "?".into());
        label.push_str(&format!(" lanes={} {mode}", value_label(r)));
    }
    (Value::Object(key).to_string(), label)
}

/// A short label for a parameter value: numbers and strings as they are,
/// schedules as their value or `from->to`.
fn value_label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Object(o) => match (o.get("value"), o.get("from"), o.get("to")) {
            (Some(x), _, _) => x.to_string(),
            (None, Some(a), Some(b)) => format!("{a}->{b}"),
            _ => v.to_string(),
        },
        other => other.to_string(),
    }
}

/// What the batch outputs need of one recording: its name, parameters,
/// global averages and joint histogram.
///
/// This is the unit a sharded batch carries from its shards to the merge
/// (as JSON). The outputs never average across recordings: each recording
/// is one row of `fundamental.csv` and one curve point, and the heat maps
/// add histogram counts. So a recording's own averages (exact f64 round
/// trips) and its integer counts let the merge write exactly the bytes a
/// local batch writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingResult {
    /// The recording's file name (the `recording` column).
    pub name: String,
    /// Its run configuration as recorded (`tca.run`), which decides its
    /// parameter set and the parameter columns.
    pub config: Option<Value>,
    /// Ring size K.
    pub cells: u32,
    /// Vehicle count N.
    pub vehicles: u64,
    /// Its time averages over the analysed window.
    pub global: GlobalAverages,
    /// Its joint (v, g_s) histogram over the window.
    pub hist: JointHistogram,
    /// A road of several road lanes: each road lane's averages and the
    /// lane changes (absent for one road lane, whose partials read as
    /// before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lanes: Option<RoadLanes>,
}

impl RecordingResult {
    /// The batch's part of one recording's analysis.
    pub fn from_report(rep: RunReport) -> Self {
        Self {
            name: rep
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            config: rep.run.config,
            cells: rep.result.cells,
            vehicles: rep.result.vehicles,
            global: rep.result.global,
            hist: rep.result.hist,
            lanes: rep.lanes,
        }
    }
}

/// A recording the batch could not analyse.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkippedRecording {
    /// The recording as the input list names it.
    pub path: String,
    /// Why, in one line.
    pub reason: String,
}

/// One recording's outcome in a batch: what a shard carries to the merge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BatchItem {
    /// Analysed.
    Analysed(Box<RecordingResult>),
    /// Not analysable; left out of the outputs.
    Skipped(SkippedRecording),
}

/// Outcome of a batch.
#[derive(Debug)]
pub struct BatchReport {
    /// The recordings analysed, in input order.
    pub recordings: Vec<RecordingResult>,
    /// The recordings left out, in input order.
    pub skipped: Vec<SkippedRecording>,
    /// Parameter set labels, in order of first appearance.
    pub sets: Vec<String>,
}

/// Analyses one recording for a batch (its space-time diagram, order
/// parameters, detectors and plots are skipped).
pub fn analyse_recording(
    path: &Path,
    opts: &BatchOptions,
) -> Result<RecordingResult, AnalyseError> {
    let run_opts = RunOptions {
        spacetime: None,
        order: None,
        jams: None,
        detectors: Vec::new(),
        plots: false,
        // Recordings already run in parallel.
        pipeline: false,
        ..opts.run.clone()
    };
    report::analyse(path, &run_opts, None).map(RecordingResult::from_report)
}

/// Analyses recordings in parallel; outcomes in input order. A recording
/// that cannot be analysed is skipped with its reason; only a failure to
/// write (which no recording causes) ends the batch.
pub fn analyse_recordings(
    files: &[PathBuf],
    opts: &BatchOptions,
) -> Result<Vec<BatchItem>, AnalyseError> {
    files
        .par_iter()
        .map(|f| match analyse_recording(f, opts) {
            Ok(r) => Ok(BatchItem::Analysed(Box::new(r))),
            Err(e @ AnalyseError::Output { .. }) => Err(e),
            Err(e) => Ok(BatchItem::Skipped(SkippedRecording {
                path: f.display().to_string(),
                reason: skip_reason(&e, f),
            })),
        })
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// The error as one line, without the path the skipped list already names.
fn skip_reason(e: &AnalyseError, path: &Path) -> String {
    let text = e.to_string().replace('\n', " ");
    let named = format!("{}: ", path.display());
    text.strip_prefix(&named).unwrap_or(&text).to_string()
}

/// Analyses every recording and writes the batch outputs into `out`.
pub fn batch(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BatchOptions,
) -> Result<BatchReport, AnalyseError> {
    let files = expand_inputs(inputs).map_err(|e| AnalyseError::Usage(e.to_string()))?;
    if files.is_empty() {
        return Err(AnalyseError::Usage(
            "--batch: no .mcap recordings found".into(),
        ));
    }
    let items = analyse_recordings(&files, opts)?;
    let sets = write_batch(out, &items, opts)?;
    let (recordings, skipped) = split(items);
    Ok(BatchReport {
        recordings,
        skipped,
        sets,
    })
}

/// The analysed and the skipped recordings, each in input order.
pub fn split(items: Vec<BatchItem>) -> (Vec<RecordingResult>, Vec<SkippedRecording>) {
    let mut analysed = Vec::new();
    let mut skipped = Vec::new();
    for item in items {
        match item {
            BatchItem::Analysed(r) => analysed.push(*r),
            BatchItem::Skipped(s) => skipped.push(s),
        }
    }
    (analysed, skipped)
}

/// Writes the batch outputs (`fundamental.csv`, the fundamental diagrams
/// and the heat maps, and `skipped.csv` when recordings were skipped) of
/// the outcomes in input order into `out`; returns the parameter set
/// labels. A local batch and the merge of a sharded one both end here, so
/// they write the same bytes. Refused when no recording was analysed.
pub fn write_batch(
    out: &Path,
    items: &[BatchItem],
    opts: &BatchOptions,
) -> Result<Vec<String>, AnalyseError> {
    let runs: Vec<&RecordingResult> = items
        .iter()
        .filter_map(|i| match i {
            BatchItem::Analysed(r) => Some(&**r),
            BatchItem::Skipped(_) => None,
        })
        .collect();
    let skipped: Vec<&SkippedRecording> = items
        .iter()
        .filter_map(|i| match i {
            BatchItem::Skipped(s) => Some(s),
            BatchItem::Analysed(_) => None,
        })
        .collect();
    if let Some(first) = skipped.first().filter(|_| runs.is_empty()) {
        let what = match items.len() {
            1 => "the only recording,".to_string(),
            n => format!("none of the {n} recordings could be analysed; the first,"),
        };
        let tail = if items.len() == 1 {
            " could not be analysed"
        } else {
            ""
        };
        return Err(AnalyseError::NothingAnalysed(format!(
            "{what} {}{tail}: {}",
            first.path, first.reason
        )));
    }
    if runs.is_empty() {
        return Err(AnalyseError::Usage("--batch: no recordings".into()));
    }
    std::fs::create_dir_all(out).map_err(|source| AnalyseError::Output {
        path: out.to_path_buf(),
        cause: source,
    })?;
    if !skipped.is_empty() {
        let path = out.join(SKIPPED);
        write_skipped(&path, &skipped).map_err(|source| AnalyseError::Output {
            path: path.clone(),
            cause: source,
        })?;
    }

    // Parameter sets in order of first appearance.
    let mut set_of: BTreeMap<String, usize> = BTreeMap::new();
    let mut sets: Vec<String> = Vec::new();
    let mut run_set = Vec::new();
    for r in &runs {
        let (key, label) = set_key(r.config.as_ref());
        let next = sets.len();
        let i = *set_of.entry(key).or_insert(next);
        if i == next {
            sets.push(label);
        }
        run_set.push(i);
    }

    let fpath = out.join("fundamental.csv");
    let lanes = runs.iter().any(|r| r.lanes.is_some());
    write_fundamental(&fpath, &runs, &run_set, lanes).map_err(|source| AnalyseError::Output {
        path: fpath.clone(),
        cause: source,
    })?;

    // Error bars: 95 % intervals, 1.96 standard errors of the time average.
    let ci = |se: Option<f64>| se.map_or(f64::NAN, |e| 1.96 * e);
    let curves: Vec<DiagramCurve> = sets
        .iter()
        .enumerate()
        .map(|(s, label)| {
            let mut points: Vec<DiagramPoint> = runs
                .iter()
                .zip(&run_set)
                .filter(|(_, i)| **i == s)
                .map(|(r, _)| DiagramPoint {
                    density: r.global.means.density,
                    flow: r.global.means.flow * SECONDS_PER_HOUR,
                    flow_error: ci(r.global.se.flow_se.map(|e| e * SECONDS_PER_HOUR)),
                    speed: r.global.means.mean_speed,
                    speed_error: ci(r.global.se.mean_speed_se),
                })
                .collect();
            points.sort_by(|a, b| a.density.total_cmp(&b.density));
            DiagramCurve {
                label: label.clone(),
                points,
            }
        })
        .collect();
    let io_out = |name: &str| {
        let path = out.join(name);
        move |source| AnalyseError::Output {
            path,
            cause: source,
        }
    };
    draw_fundamental(out, &curves).map_err(|(stem, e)| io_out(&format!("{stem}.png"))(e))?;
    if lanes {
        for (stem, lines) in lane_diagrams(&runs, &run_set, &sets) {
            plot::lines_png_svg(out, stem, &lines).map_err(io_out(&format!("{stem}.png")))?;
        }
    }

    for (s, label) in sets.iter().enumerate() {
        let suffix = if sets.len() == 1 {
            String::new()
        } else {
            format!("_set{}", s + 1)
        };
        let members: Vec<&RecordingResult> = runs
            .iter()
            .zip(&run_set)
            .filter(|(_, i)| **i == s)
            .map(|(r, _)| *r)
            .collect();
        for (name, hm) in heatmaps(&members, label, opts) {
            let file = format!("heatmap_{name}{suffix}.png");
            plot::heatmap_png(&out.join(&file), &hm).map_err(io_out(&file))?;
        }
    }
    Ok(sets)
}

/// A row of a batch's `fundamental.csv`: a recording and its parameter set.
struct Row<'a> {
    run: &'a RecordingResult,
    /// Index of its parameter set.
    set: usize,
}

impl Row<'_> {
    /// A field of the recorded configuration, as labelled in the sets.
    fn field(&self, k: &str) -> String {
        self.run
            .config
            .as_ref()
            .and_then(|c| c.get(k))
            .map(value_label)
            .unwrap_or_default()
    }

    /// A field of the recorded configuration's `extra`, empty when the
    /// recording has none (the brake-light model's pb, horizon and security
    /// gap are recorded for it alone).
    fn extra(&self, k: &str) -> String {
        self.run
            .config
            .as_ref()
            .and_then(|c| c.get("extra"))
            .and_then(|e| e.get(k))
            .map(value_label)
            .unwrap_or_default()
    }

    /// The vehicle length L in cells: recorded from version 4 on when
    /// above 1.
    fn length(&self) -> u32 {
        self.extra("length").parse().unwrap_or(1)
    }

    /// A field of the recorded lane-change rules, empty with one road lane.
    fn lane_rule(&self, k: &str) -> String {
        self.run
            .config
            .as_ref()
            .and_then(|c| c.get("extra"))
            .and_then(|e| e.get("lane_change"))
            .and_then(|l| l.get(k))
            .map(value_label)
            .unwrap_or_default()
    }

    /// A value of a multi-lane recording, empty for a single-lane one.
    fn lanes(&self, f: impl Fn(&RoadLanes) -> String) -> String {
        self.run.lanes.as_ref().map(f).unwrap_or_default()
    }

    /// The length of a cell in metres (7.5 m / L).
    fn cell_metres(&self) -> f64 {
        CELL_METRES / f64::from(self.length().max(1))
    }
}

macro_rules! columns {
    ($($name:literal => |$r:ident| $cell:expr),* $(,)?) => {
        [$(Column { name: $name, cell: |$r: &Row| $cell }),*]
    };
}

/// The layout of a batch's `fundamental.csv`.
fn columns<'a>() -> [Column<Row<'a>>; 26] {
    columns![
        "recording" => |r| quoted(&r.run.name),
        "set" => |r| (r.set + 1).to_string(),
        "model" => |r| r.field("model"),
        "cells" => |r| r.run.cells.to_string(),
        "vehicles" => |r| r.run.vehicles.to_string(),
        "vmax" => |r| r.field("vmax"),
        "p0" => |r| quoted(&r.field("p0")),
        "p" => |r| quoted(&r.field("p")),
        "seed" => |r| r.field("seed"),
        "steps" => |r| r.run.global.means.steps.to_string(),
        "density" => |r| r.run.global.means.density.to_string(),
        "flow" => |r| r.run.global.means.flow.to_string(),
        "flow_std" => |r| r.run.global.means.flow_std.to_string(),
        "mean_speed" => |r| r.run.global.means.mean_speed.to_string(),
        "mean_speed_std" => |r| r.run.global.means.mean_speed_std.to_string(),
        "flow_vph" => |r| (r.run.global.means.flow * SECONDS_PER_HOUR).to_string(),
        // A cell is 7.5 m / L: vehicles stay 7.5 m long.
        "density_vpkm" => |r| {
            (r.run.global.means.density * 1000.0 * f64::from(r.length()) / CELL_METRES).to_string()
        },
        "stopped_fraction" => |r| r.run.global.means.stopped_fraction.to_string(),
        "mean_space_gap" => |r| r.run.hist.gap_stats(0).mean.to_string(),
        "median_time_gap" => |r| match r.run.hist.time_stats(0).median {
            None => String::new(),
            Some(m) if m.is_infinite() => "+inf".into(),
            Some(m) => m.to_string(),
        },
        "flow_se" => |r| optional(r.run.global.se.flow_se),
        "mean_speed_se" => |r| optional(r.run.global.se.mean_speed_se),
        "length" => |r| r.length().to_string(),
        "pb" => |r| r.extra("pb"),
        "horizon" => |r| r.extra("horizon"),
        "security_gap" => |r| r.extra("security_gap"),
    ]
}

/// The columns a batch's `fundamental.csv` adds after [`columns`] when
/// it holds a multi-lane recording (as `tca sweep --lanes` writes them;
/// empty, and `lanes` 1, for single-lane recordings).
fn lane_columns<'a>() -> [Column<Row<'a>>; 13] {
    columns![
        "lanes" => |r| r.run.lanes.as_ref().map_or(1, |l| l.lanes).to_string(),
        "lane_change" => |r| r.lane_rule("mode"),
        "ell_plus" => |r| r.lane_rule("ell_plus"),
        "ell_o_back" => |r| r.lane_rule("ell_o_back"),
        "p_change" => |r| {
            let p = r.run.config.as_ref().and_then(|c| c["extra"]["lane_change"]["p_change"].as_f64());
            optional(p)
        },
        "lane_densities" => |r| r.lanes(|l| per_lane(&l.densities)),
        "lane_flows" => |r| r.lanes(|l| per_lane(&l.flows)),
        "lane_mean_speeds" => |r| r.lanes(|l| per_lane(&l.mean_speeds)),
        "lane_usage" => |r| r.lanes(|l| per_lane(&l.usage())),
        "lane_changes" => |r| r.lanes(|l| l.changes.total.to_string()),
        "lane_changes_per_step" => |r| r.lanes(|l| l.per_step().to_string()),
        "lane_changes_per_vehicle" => |r| r.lanes(|l| l.per_vehicle().to_string()),
        "lane_changes_per_km_h" => |r| r.lanes(|l| l.per_km_h(r.run.cells, r.cell_metres()).to_string()),
    ]
}

/// The rule columns that open [`lane_columns`] (`lanes` to `p_change`).
const RULE_COLUMNS: usize = 5;

/// The columns a batch with open multi-lane roads adds after the rule
/// columns of [`lane_columns`]: each road lane's entries and exits per
/// step (empty for rings).
fn open_lane_columns<'a>() -> [Column<Row<'a>>; 2] {
    columns![
        "lane_inflows" => |r| r.lanes(|l| l.inflows.as_deref().map(per_lane).unwrap_or_default()),
        "lane_outflows" => |r| r.lanes(|l| l.outflows.as_deref().map(per_lane).unwrap_or_default()),
    ]
}

/// The diagrams of a batch with multi-lane recordings, by file stem:
/// `lane_usage` (each road lane's share of the vehicles against the
/// density, one curve per parameter set and road lane), `lane_changes`
/// (per vehicle and step) and `lane_changes_km_h` (per kilometre of road
/// and hour), one curve per parameter set, points in order of density.
fn lane_diagrams(
    runs: &[&RecordingResult],
    run_set: &[usize],
    sets: &[String],
) -> Vec<(&'static str, Lines)> {
    let points = runs.iter().zip(run_set).filter_map(|(r, &set)| {
        let lanes = r.lanes.as_ref()?;
        let km_h = lanes.per_km_h(r.cells, Row { run: r, set }.cell_metres());
        Some(LanePoint {
            set: sets[set].clone(),
            density: r.global.means.density,
            usage: lanes.usage(),
            per_vehicle: lanes.per_vehicle(),
            per_km_h: km_h,
        })
    });
    plot::lane_diagrams(points)
}

/// The file listing the recordings a batch skipped, and why.
pub const SKIPPED: &str = "skipped.csv";

fn write_skipped(path: &Path, skipped: &[&SkippedRecording]) -> io::Result<()> {
    let mut text = String::from("recording,reason\n");
    for s in skipped {
        text.push_str(&quoted(&s.path));
        text.push(',');
        text.push_str(&quoted(&s.reason));
        text.push('\n');
    }
    let mut f = AtomicFile::create(path)?;
    f.write_all(text.as_bytes())?;
    f.commit()
}

fn write_fundamental(
    path: &Path,
    runs: &[&RecordingResult],
    run_set: &[usize],
    lanes: bool,
) -> io::Result<()> {
    let rows: Vec<Row> = runs
        .iter()
        .zip(run_set)
        .map(|(&run, &set)| Row { run, set })
        .collect();
    let text = if lanes {
        let mut lane: Vec<Column<Row>> = lane_columns().into_iter().collect();
        // Open roads' entries and exits per road lane after the rules, where
        // `tca sweep --lanes` puts them in its phase diagram.
        let open = |r: &&RecordingResult| r.lanes.as_ref().is_some_and(|l| l.inflows.is_some());
        if runs.iter().any(open) {
            lane.splice(RULE_COLUMNS..RULE_COLUMNS, open_lane_columns());
        }
        let layout: Vec<Column<Row>> = columns().into_iter().chain(lane).collect();
        write_csv(&layout, &rows)
    } else {
        write_csv(&columns(), &rows)
    };
    let mut f = AtomicFile::create(path)?;
    f.write_all(text.as_bytes())?;
    f.commit()
}

/// The three density-resolved histograms of one parameter set. Recordings
/// of the same N are merged into one column.
fn heatmaps(
    members: &[&RecordingResult],
    label: &str,
    opts: &BatchOptions,
) -> Vec<(&'static str, HeatMap)> {
    let mut by_n: BTreeMap<u64, (f64, JointHistogram)> = BTreeMap::new();
    for r in members {
        let e = by_n.entry(r.vehicles).or_insert_with(|| {
            (
                r.global.means.density,
                JointHistogram::with_cap(r.hist.cap()),
            )
        });
        e.1.merge(&r.hist);
    }
    let cols: Vec<(f64, &JointHistogram)> = by_n.values().map(|(k, h)| (*k, h)).collect();

    // Speed: rows 0..=vmax.
    let vmax = cols.iter().map(|c| c.1.max_speed()).max().unwrap_or(0) as usize;
    let speed = HeatMap {
        title: format!("Speed distribution vs density ({label})"),
        y_label: "Speed v [cells/s]".into(),
        rows: vmax + 1,
        row_labels: (0..=vmax).map(|v| v.to_string()).collect(),
        columns: cols
            .iter()
            .map(|(k, h)| {
                let c = h.speed_counts();
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols.iter().map(|c| c.1.speed_stats().mean).collect(),
        centre_label: "space-mean speed".into(),
        spread: Some(cols.iter().map(|c| c.1.speed_stats().std).collect()),
        edge_labels: false,
    };

    // Space gap: rows 0..n-1 and ">= n-1".
    let n = opts.gap_rows.max(2) as usize;
    let gap = HeatMap {
        title: format!("Space gap distribution vs density ({label})"),
        y_label: "Space gap g_s [cells]".into(),
        rows: n,
        row_labels: (0..n)
            .map(|g| {
                if g + 1 == n {
                    format!(">={g}")
                } else {
                    g.to_string()
                }
            })
            .collect(),
        columns: cols
            .iter()
            .map(|(k, h)| {
                let mut c = h.gap_counts();
                if c.len() > n {
                    let tail: u64 = c[n - 1..].iter().sum();
                    c.truncate(n);
                    c[n - 1] = tail;
                }
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols.iter().map(|c| c.1.gap_stats(0).mean).collect(),
        centre_label: "mean space gap".into(),
        spread: Some(cols.iter().map(|c| c.1.gap_stats(0).std).collect()),
        edge_labels: false,
    };

    // Time gap: classes of `--time-class` up to time_max, one ">= max"
    // class, then +infinity on top. Row j covers [j w, (j + 1) w) and spans
    // y in [j - 0.5, j + 0.5), so a value t sits at t / w - 0.5, where the
    // label of t (a lower edge) is drawn. At most MAX_TIME_ROWS finite rows
    // bound the image; the PNG grows with the rows so each stays visible.
    const MAX_TIME_ROWS: f64 = 400.0;
    let w = opts.run.time_class.max(opts.time_max / MAX_TIME_ROWS);
    let finite_rows = class_of(opts.time_max, w).max(1);
    let rows = finite_rows + 2;
    let mut labels: Vec<String> = (0..finite_rows).map(|j| short(j as f64 * w)).collect();
    labels.push(format!(">={}", short(finite_rows as f64 * w)));
    labels.push("+inf".into());
    let time = HeatMap {
        title: format!("Time gap distribution vs density ({label})"),
        y_label: "Time gap g_t [s]".into(),
        rows,
        row_labels: labels,
        columns: cols
            .iter()
            .map(|(k, h)| {
                let (classes, inf) = h.time_counts_upto(0, w, finite_rows + 1);
                let mut c = vec![0u64; rows];
                for (j, &x) in classes.iter().enumerate() {
                    c[j.min(finite_rows)] += x;
                }
                c[rows - 1] = inf;
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols
            .iter()
            .map(|c| match c.1.time_stats(0).median {
                Some(m) if m.is_finite() => (m / w - 0.5).min(finite_rows as f64),
                Some(_) => (rows - 1) as f64,
                None => 0.0,
            })
            .collect(),
        centre_label: "median time gap".into(),
        spread: None,
        edge_labels: true,
    };
    vec![("speed", speed), ("space_gap", gap), ("time_gap", time)]
}

fn short(x: f64) -> String {
    let s = format!("{x:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn normalise(c: &[u64], extra: u64) -> Vec<f64> {
    let t = c.iter().sum::<u64>() + extra;
    c.iter()
        .map(|&x| if t == 0 { 0.0 } else { x as f64 / t as f64 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn parameter_sets_ignore_n_and_seed() {
        let a = json!({"model":"vdr","cells":300,"vehicles":40,"vmax":5,
            "p0":{"kind":"constant","value":0.5},"p":{"kind":"constant","value":0.01},"seed":1});
        let mut b = a.clone();
        b["vehicles"] = json!(80);
        b["seed"] = json!(9);
        let (ka, la) = set_key(Some(&a));
        assert_eq!(ka, set_key(Some(&b)).0);
        assert_eq!(la, "vdr K=300 vmax=5 p0=0.5 p=0.01");
        b["p"] = json!({"kind":"ramp","from":0.0,"to":1.0,"start":0,"end":580});
        assert_ne!(ka, set_key(Some(&b)).0);
        assert_eq!(set_key(Some(&b)).1, "vdr K=300 vmax=5 p0=0.5 p=0.0->1.0");
    }

    #[test]
    fn a_recording_result_round_trips_through_json_exactly() {
        let mut hist = JointHistogram::with_cap(8);
        hist.reserve_speed(5);
        hist.add_many(0, 0, 7);
        hist.add_many(5, 3, u64::MAX / 4);
        // Overflowed gaps keep their exact sums.
        hist.add_many(2, 1_000_000, 3);
        let r = RecordingResult {
            name: "a,b.mcap".into(),
            config: Some(json!({"model":"vdr","cells":300,"p":{"kind":"constant","value":0.1}})),
            cells: 300,
            vehicles: 42,
            global: GlobalAverages {
                means: tca_sim::TimeAverages {
                    steps: 1000,
                    density: 42.0 / 300.0,
                    // Values whose shortest decimal forms parse back only
                    // with correctly rounded parsing.
                    mean_speed: 0.1 + 0.2,
                    mean_speed_std: f64::MIN_POSITIVE,
                    flow: 2.225_073_858_507_201e-308,
                    flow_std: 1.0 / 3.0,
                    stopped_fraction: 0.999_999_999_999_999_9,
                },
                se: tca_sim::run::StandardErrors {
                    flow_se: Some(0.1 + 0.7),
                    mean_speed_se: None,
                    batches: 31,
                    batch_len: 32,
                },
            },
            hist,
            lanes: None,
        };
        let text = serde_json::to_string(&r).unwrap();
        let back: RecordingResult = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        assert_eq!(back.hist.gap_stats(0), r.hist.gap_stats(0));
        for bad in [
            r#"{"cap":8,"rows":6,"counts":[[6,0,1]],"overflow":[]}"#,
            r#"{"cap":8,"rows":6,"counts":[[0,9,1]],"overflow":[]}"#,
            r#"{"cap":0,"rows":0,"counts":[],"overflow":[]}"#,
            r#"{"cap":8,"rows":6,"counts":[],"overflow":[[1,"x","1"]]}"#,
        ] {
            assert!(
                serde_json::from_str::<JointHistogram>(bad).is_err(),
                "{bad}"
            );
        }
    }
}
