//! The outputs of a sweep: `fundamental.csv` (one typed [`SweepRow`] per
//! point, in point order), `pooled.csv` (with two or more seeds: each point
//! pooled over its seeds), `study.toml`, and the fundamental diagrams.
//! Every one of them is a function of the rows alone, so a local run and
//! the merge of its shards write the same bytes.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tca_analyse::fundamental::{
    Column, DiagramCurve, DiagramPoint, draw_fundamental, optional, push_row, write_csv,
};
use tca_analyse::plot::{LanePoint, Lines, lines_png_svg};
use tca_sim::{Averages, LaneAverages, TimeAverages};

use crate::grid::Study;
use crate::open::OpenRow;
use crate::points::{OpenMeasure, PointParams, PointResult};
use crate::{Result, failed};

/// The files a sweep writes into its folder that refuse an earlier sweep's
/// (a ring sweep's `fundamental.csv`, an open-road one's
/// `phase_diagram.csv`).
pub const OUTPUTS: [&str; 3] = ["fundamental.csv", "phase_diagram.csv", "study.toml"];

/// One row of `fundamental.csv`: a point and its measured averages.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// The point's parameters and start.
    pub params: PointParams,
    /// Global density N / K.
    pub density: f64,
    /// Its averages over the measured steps.
    pub averages: Averages,
    /// Each road lane's averages on a multi-lane road.
    pub lanes: Option<LaneAverages>,
}

impl SweepRow {
    /// The row of a point run with `warmup` steps of warm-up.
    pub fn new(r: &PointResult, warmup: u64) -> Self {
        let c = &r.point.config;
        Self {
            params: PointParams::new(c, warmup),
            // Per cell of the road: of every road lane.
            density: c.vehicles as f64 / (c.cells * u64::from(c.extra.road_lanes.max(1))) as f64,
            averages: r.averages,
            lanes: r.lanes.clone(),
        }
    }

    /// The legend of the row's parameter set apart from its initial
    /// condition and seed.
    fn label(&self) -> String {
        self.params.label("")
    }
}

/// The layout of a sweep's `fundamental.csv`, without the lane columns.
pub fn columns() -> Vec<Column<SweepRow>> {
    let mut columns = vec![
        col("model", |r: &SweepRow| r.params.model.to_string()),
        col("cells", |r: &SweepRow| r.params.cells.to_string()),
        col("vehicles", |r: &SweepRow| r.params.vehicles.to_string()),
        col("density", |r: &SweepRow| r.density.to_string()),
        col("vmax", |r: &SweepRow| r.params.vmax.to_string()),
        col("p0", |r: &SweepRow| r.params.p0.to_string()),
        col("p", |r: &SweepRow| r.params.p.to_string()),
    ];
    columns.extend(start_columns());
    columns.extend(measured_columns());
    columns.extend(own_columns());
    columns.push(col("length", |r: &SweepRow| r.params.length.to_string()));
    columns.extend(brake_light_columns());
    columns
}

/// The column `name` whose cells `cell` writes.
pub(crate) fn col<R>(name: &'static str, cell: fn(&R) -> String) -> Column<R> {
    Column { name, cell }
}

/// The columns of a point's start and length of run, as ring and open-road
/// layouts write them: initial condition, seed, warm-up and measured steps.
pub(crate) fn start_columns<R: StudyRow>() -> [Column<R>; 5] {
    [
        col("init", |r: &R| r.params().init.to_string()),
        col("init_speed", |r: &R| r.params().init_speed.to_string()),
        col("seed", |r: &R| r.params().seed.to_string()),
        col("warmup", |r: &R| r.params().warmup.to_string()),
        col("steps", |r: &R| r.averages().means.steps.to_string()),
    ]
}

/// The columns of the averages over the measured steps (apart from the
/// density, which ring and open-road layouts place differently).
pub(crate) fn measured_columns<R: StudyRow>() -> [Column<R>; 5] {
    [
        col("mean_speed", |r: &R| {
            r.averages().means.mean_speed.to_string()
        }),
        col("mean_speed_std", |r: &R| {
            r.averages().means.mean_speed_std.to_string()
        }),
        col("flow", |r: &R| r.averages().means.flow.to_string()),
        col("flow_std", |r: &R| r.averages().means.flow_std.to_string()),
        col("stopped_fraction", |r: &R| {
            r.averages().means.stopped_fraction.to_string()
        }),
    ]
}

/// The columns of the other models' parameters (empty where the model has
/// none) and the standard errors of the averages.
pub(crate) fn own_columns<R: StudyRow>() -> [Column<R>; 6] {
    [
        col("ps", |r: &R| optional(r.params().ps)),
        col("pac", |r: &R| optional(r.params().pac)),
        col("pdc", |r: &R| optional(r.params().pdc)),
        col("h", |r: &R| optional(r.params().h)),
        col("flow_se", |r: &R| optional(r.averages().flow_se)),
        col("mean_speed_se", |r: &R| {
            optional(r.averages().mean_speed_se)
        }),
    ]
}

/// The columns of the brake-light model's own parameters (empty for every
/// other model).
pub(crate) fn brake_light_columns<R: StudyRow>() -> [Column<R>; 3] {
    [
        col("pb", |r: &R| optional(r.params().pb)),
        col("horizon", |r: &R| {
            optional(r.params().horizon.map(f64::from))
        }),
        col("security_gap", |r: &R| {
            optional(r.params().security_gap.map(f64::from))
        }),
    ]
}

/// Values per road lane, rightmost first, as one CSV field: `a;b;c`.
pub(crate) fn per_lane(values: &[f64]) -> String {
    let cells: Vec<String> = values.iter().map(f64::to_string).collect();
    cells.join(";")
}

/// Each road lane's share of the vehicles, N_l / N (its density over the
/// road's), rightmost first; empty on an empty road.
pub fn lane_usage(lanes: &LaneAverages) -> Vec<f64> {
    let total: f64 = lanes.densities.iter().sum();
    if total == 0.0 {
        return vec![0.0; lanes.densities.len()];
    }
    lanes.densities.iter().map(|k| k / total).collect()
}

/// Lane changes per hour and kilometre of road (all its road lanes
/// together) on cells of 7.5 m (multi-lane roads carry one-cell vehicles).
pub fn lane_changes_per_km_h(row: &SweepRow) -> f64 {
    let per_step = row.lanes.as_ref().map_or(0.0, |l| l.lane_changes_per_step);
    changes_per_km_h(per_step, row.params.cells)
}

/// Lane changes per hour and kilometre from lane changes per step on a
/// road of `cells` cells of 7.5 m.
pub(crate) fn changes_per_km_h(per_step: f64, cells: u64) -> f64 {
    let km = cells as f64 * tca_analyse::report::CELL_METRES / 1000.0;
    per_step * 3600.0 / km
}

/// What the columns ring and open-road sweeps share read of a row: its
/// point's parameters, its averages over the measured steps and, on a
/// multi-lane road, each road lane's averages.
pub trait StudyRow {
    /// The point's parameters.
    fn params(&self) -> &PointParams;
    /// The averages over the measured steps.
    fn averages(&self) -> &Averages;
    /// Each road lane's averages (`None` on one road lane).
    fn lanes(&self) -> Option<&LaneAverages>;
}

/// Implements [`StudyRow`] for a row type from its fields `params`,
/// `averages` and `lanes`.
macro_rules! study_row {
    ($row:ty) => {
        impl $crate::sweep::StudyRow for $row {
            fn params(&self) -> &$crate::points::PointParams {
                &self.params
            }
            fn averages(&self) -> &tca_sim::Averages {
                &self.averages
            }
            fn lanes(&self) -> Option<&tca_sim::LaneAverages> {
                self.lanes.as_ref()
            }
        }
    };
}
pub(crate) use study_row;

study_row!(SweepRow);

/// The lane columns of a multi-lane sweep, after its single-lane columns:
/// the lane-change rules, then `between` (an open road's entries and exits
/// per road lane; nothing on a ring), each road lane's density, flow, mean
/// speed and share of the vehicles (`a;b;...`, rightmost first), and the
/// lane changes. Ring and open-road sweeps write them from this one list.
pub fn lane_columns<R: StudyRow>(between: Vec<Column<R>>) -> Vec<Column<R>> {
    fn of_lanes<R: StudyRow>(r: &R, cell: impl Fn(&LaneAverages) -> String) -> String {
        r.lanes().map(cell).unwrap_or_default()
    }
    let mut columns = vec![
        col("lanes", |r: &R| r.params().lanes.to_string()),
        col("lane_change", |r: &R| {
            let c = r.params().lane_change;
            c.map(|c| c.mode.name()).unwrap_or_default().to_string()
        }),
        col("ell_plus", |r: &R| {
            optional(r.params().lane_change.map(|c| f64::from(c.ell_plus)))
        }),
        col("ell_o_back", |r: &R| {
            let (c, vmax) = (r.params().lane_change, r.params().vmax);
            optional(c.map(|c| f64::from(c.ell_o_back.unwrap_or(vmax))))
        }),
        col("p_change", |r: &R| {
            optional(r.params().lane_change.map(|c| c.p_change))
        }),
    ];
    columns.extend(between);
    columns.extend([
        col("lane_densities", |r: &R| {
            of_lanes(r, |l| per_lane(&l.densities))
        }),
        col("lane_flows", |r: &R| of_lanes(r, |l| per_lane(&l.flows))),
        col("lane_mean_speeds", |r: &R| {
            of_lanes(r, |l| per_lane(&l.mean_speeds))
        }),
        col("lane_usage", |r: &R| {
            of_lanes(r, |l| per_lane(&lane_usage(l)))
        }),
        col("lane_changes", |r: &R| {
            of_lanes(r, |l| l.lane_changes.to_string())
        }),
        col("lane_changes_per_step", |r: &R| {
            optional(r.lanes().map(|l| l.lane_changes_per_step))
        }),
        col("lane_changes_per_vehicle", |r: &R| {
            optional(r.lanes().map(|l| l.lane_changes_per_vehicle))
        }),
        col("lane_changes_per_km_h", |r: &R| {
            let cells = r.params().cells;
            optional(
                r.lanes()
                    .map(|l| changes_per_km_h(l.lane_changes_per_step, cells)),
            )
        }),
    ]);
    columns
}

/// The layout of a study's `fundamental.csv`: [`columns`], and
/// [`lane_columns`] after them for a multi-lane study.
pub fn layout(study: &Study) -> Vec<Column<SweepRow>> {
    let mut columns = columns();
    if study.lanes > 1 {
        columns.extend(lane_columns(Vec::new()));
    }
    columns
}

/// The columns that name a point apart from its seed: a point of
/// `pooled.csv` is the rows that agree on all of them.
const POINT_COLUMNS: [&str; 24] = [
    "model",
    "cells",
    "vehicles",
    "density",
    "vmax",
    "p0",
    "p",
    "init",
    "init_speed",
    "warmup",
    "steps",
    "ps",
    "pac",
    "pdc",
    "h",
    "length",
    "pb",
    "horizon",
    "security_gap",
    "lanes",
    "lane_change",
    "ell_plus",
    "ell_o_back",
    "p_change",
];

/// The point columns of a layout, in its order.
fn point_columns(layout: &[Column<SweepRow>]) -> Vec<&Column<SweepRow>> {
    layout
        .iter()
        .filter(|c| POINT_COLUMNS.contains(&c.name))
        .collect()
}

/// The header of `pooled.csv` for a layout: the point's columns, then its
/// statistics.
pub fn pooled_header(layout: &[Column<SweepRow>]) -> String {
    let names: Vec<&str> = point_columns(layout).iter().map(|c| c.name).collect();
    format!(
        "{},seeds,flow_mean,flow_ci95,mean_speed_mean,mean_speed_ci95",
        names.join(",")
    )
}

/// One point pooled over seeds: its first row, flows and speeds per seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Pooled {
    /// The cells of its point columns, as in `fundamental.csv`.
    pub key: Vec<String>,
    /// Its first row (the others differ only in seed and averages).
    pub first: SweepRow,
    /// Flow of each seed, in row order.
    pub flows: Vec<f64>,
    /// Space-mean speed of each seed, in row order.
    pub speeds: Vec<f64>,
}

/// Mean and half-width of the 95 % interval (Student's t, n - 1 degrees
/// of freedom) of per-seed values; NaN half-width for one value.
pub fn mean_ci(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    if x.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, t975(x.len() - 1) * (var / n).sqrt())
}

/// The 0.975 quantile of Student's t with `dof` degrees of freedom: exact
/// to 3 decimals from the table up to 30, then the Cornish-Fisher series
/// around the normal quantile (error below 1e-4 there).
fn t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if (1..=30).contains(&dof) {
        return T[dof - 1];
    }
    let (z, v) = (1.959_964f64, dof as f64);
    z + (z.powi(3) + z) / (4.0 * v)
        + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
}

/// Groups rows (point order) by point, in order of first appearance: a
/// function of the rows alone, so merged sweeps pool alike.
pub fn pool(layout: &[Column<SweepRow>], rows: &[SweepRow]) -> Vec<Pooled> {
    let key_columns = point_columns(layout);
    let mut out: Vec<Pooled> = Vec::new();
    let mut index: HashMap<Vec<String>, usize> = HashMap::new();
    for row in rows {
        let key: Vec<String> = key_columns.iter().map(|c| (c.cell)(row)).collect();
        let i = *index.entry(key.clone()).or_insert_with(|| {
            out.push(Pooled {
                key,
                first: row.clone(),
                flows: Vec::new(),
                speeds: Vec::new(),
            });
            out.len() - 1
        });
        out[i].flows.push(row.averages.means.flow);
        out[i].speeds.push(row.averages.means.mean_speed);
    }
    out
}

/// `pooled.csv`.
pub fn pooled_csv(layout: &[Column<SweepRow>], points: &[Pooled]) -> String {
    let mut csv = pooled_header(layout);
    csv.push('\n');
    for p in points {
        let (q, qci) = mean_ci(&p.flows);
        let (v, vci) = mean_ci(&p.speeds);
        let _ = writeln!(
            csv,
            "{},{},{q},{qci},{v},{vci}",
            p.key.join(","),
            p.flows.len()
        );
    }
    csv
}

/// `fundamental.csv` of rows in point order, in a layout.
pub fn fundamental_csv(layout: &[Column<SweepRow>], rows: &[SweepRow]) -> String {
    write_csv(layout, rows)
}

/// One row as a line of `fundamental.csv` (with its newline).
pub fn csv_line(row: &SweepRow) -> String {
    let mut line = String::new();
    push_row(&columns(), row, &mut line);
    line
}

/// Adds a point to the curve labelled `label`, made at its first point.
fn add_point(curves: &mut Vec<DiagramCurve>, label: String, point: DiagramPoint) {
    match curves.iter_mut().find(|c| c.label == label) {
        Some(c) => c.points.push(point),
        None => curves.push(DiagramCurve {
            label,
            points: vec![point],
        }),
    }
}

/// The curves of the fundamental diagrams, one per parameter set. With
/// replicates: through the means over seeds, with their 95 % intervals;
/// otherwise one curve per seed with 1.96 standard errors of each time
/// average.
pub fn diagram_curves(rows: &[SweepRow], pooled: Option<&[Pooled]>) -> Vec<DiagramCurve> {
    let mut curves = Vec::new();
    match pooled {
        Some(points) => {
            for p in points {
                let r = &p.first;
                let label = format!(
                    "{} {}/{}, mean of {} seeds",
                    r.label(),
                    r.params.init,
                    r.params.init_speed,
                    p.flows.len()
                );
                let (q, qci) = mean_ci(&p.flows);
                let (v, vci) = mean_ci(&p.speeds);
                let point = DiagramPoint {
                    density: r.density,
                    flow: q * 3600.0,
                    flow_error: qci * 3600.0,
                    speed: v,
                    speed_error: vci,
                };
                add_point(&mut curves, label, point);
            }
        }
        None => {
            for r in rows {
                let label = format!(
                    "{} {}/{} seed {}",
                    r.label(),
                    r.params.init,
                    r.params.init_speed,
                    r.params.seed
                );
                let a = &r.averages;
                let se = |x: Option<f64>| x.unwrap_or(f64::NAN);
                let point = DiagramPoint {
                    density: r.density,
                    flow: a.means.flow * 3600.0,
                    flow_error: 1.96 * se(a.flow_se) * 3600.0,
                    speed: a.means.mean_speed,
                    speed_error: 1.96 * se(a.mean_speed_se),
                };
                add_point(&mut curves, label, point);
            }
        }
    }
    curves
}

/// Writes the outputs of a sweep into `dir` (the staging folder of its
/// output set): `fundamental.csv` from rows in point order, `study.toml`,
/// `pooled.csv` with two or more seeds, and the diagrams.
pub fn write_outputs(dir: &Path, study: &Study, rows: &[SweepRow]) -> Result {
    let write = |name: &str, bytes: &[u8]| tca_output::write_file(&dir.join(name), bytes, true);
    let layout = layout(study);
    write("fundamental.csv", fundamental_csv(&layout, rows).as_bytes())?;
    write("study.toml", study.to_toml()?.as_bytes())?;
    let pooled = (crate::grid::distinct(&study.seeds).len() >= 2).then(|| pool(&layout, rows));
    if let Some(p) = &pooled {
        write("pooled.csv", pooled_csv(&layout, p).as_bytes())?;
    }
    draw_fundamental(dir, &diagram_curves(rows, pooled.as_deref()))
        .map_err(|(stem, e)| failed(format!("cannot draw {}: {e}", dir.join(stem).display())))?;
    if study.lanes > 1 {
        for (stem, lines) in lane_diagrams(rows) {
            lines_png_svg(dir, stem, &lines)
                .map_err(|e| failed(format!("cannot draw {}: {e}", dir.join(stem).display())))?;
        }
    }
    Ok(())
}

/// The diagrams of a multi-lane sweep, by file stem: `lane_usage` (each
/// road lane's share of the vehicles against the density, one curve per
/// parameter set and road lane: Rickert et al.'s lane usage), and the lane
/// changes against the density, per vehicle and step (`lane_changes`) and
/// per kilometre of road and hour (`lane_changes_km_h`), one curve per
/// parameter set. Points of several seeds are drawn as they come (one
/// curve per set and seed).
pub fn lane_diagrams(rows: &[SweepRow]) -> Vec<(&'static str, Lines)> {
    tca_analyse::plot::lane_diagrams(rows.iter().filter_map(|r| {
        let lanes = r.lanes.as_ref()?;
        Some(LanePoint {
            set: format!("{} seed {}", r.label(), r.params.seed),
            density: r.density,
            usage: lane_usage(lanes),
            per_vehicle: lanes.lane_changes_per_vehicle,
            per_km_h: lane_changes_per_km_h(r),
        })
    }))
}

/// Writes the outputs of a sweep's results (point order) into `dir`: a ring
/// sweep's ([`write_outputs`]) or an open-road sweep's
/// ([`crate::open::write_outputs`]).
pub fn write_results(dir: &Path, study: &Study, results: &[PointResult]) -> Result {
    if study.is_open() {
        let rows: Vec<OpenRow> = results
            .iter()
            .filter_map(|r| OpenRow::new(r, study.warmup))
            .collect();
        return crate::open::write_outputs(dir, study, &rows);
    }
    let rows: Vec<SweepRow> = results
        .iter()
        .map(|r| SweepRow::new(r, study.warmup))
        .collect();
    write_outputs(dir, study, &rows)
}

/// The file a sweep's rows are in: `fundamental.csv`, or
/// `phase_diagram.csv` for an open-road sweep.
pub fn results_file(study: &Study) -> &'static str {
    if study.is_open() {
        "phase_diagram.csv"
    } else {
        "fundamental.csv"
    }
}

/// A point's averages in a partial result: every float as its bits, so the
/// merge gets back exactly the value the shard measured (NaN included); an
/// open-road point's counts as they are (left out for ring points, whose
/// partials read as before).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasuredBits {
    steps: u64,
    density: u64,
    mean_speed: u64,
    mean_speed_std: u64,
    flow: u64,
    flow_std: u64,
    stopped_fraction: u64,
    flow_se: Option<u64>,
    mean_speed_se: Option<u64>,
    se_batches: u64,
    se_batch_len: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    open: Option<OpenMeasure>,
    /// A multi-lane point's per-lane averages, floats as bits (left out
    /// for single-lane points, whose partials read as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    lanes: Option<LaneBits>,
}

/// [`LaneAverages`] with every float as its bits, for partials.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LaneBits {
    steps: u64,
    densities: Vec<u64>,
    flows: Vec<u64>,
    mean_speeds: Vec<u64>,
    lane_changes: u64,
    lane_changes_per_step: u64,
    lane_changes_per_vehicle: u64,
}

impl From<&LaneAverages> for LaneBits {
    fn from(l: &LaneAverages) -> Self {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect();
        Self {
            steps: l.steps,
            densities: bits(&l.densities),
            flows: bits(&l.flows),
            mean_speeds: bits(&l.mean_speeds),
            lane_changes: l.lane_changes,
            lane_changes_per_step: l.lane_changes_per_step.to_bits(),
            lane_changes_per_vehicle: l.lane_changes_per_vehicle.to_bits(),
        }
    }
}

impl From<LaneBits> for LaneAverages {
    fn from(l: LaneBits) -> Self {
        let float = |v: Vec<u64>| v.into_iter().map(f64::from_bits).collect();
        Self {
            steps: l.steps,
            densities: float(l.densities),
            flows: float(l.flows),
            mean_speeds: float(l.mean_speeds),
            lane_changes: l.lane_changes,
            lane_changes_per_step: f64::from_bits(l.lane_changes_per_step),
            lane_changes_per_vehicle: f64::from_bits(l.lane_changes_per_vehicle),
        }
    }
}

impl MeasuredBits {
    /// What a shard keeps of a point's result.
    pub fn of(r: &PointResult) -> Self {
        Self {
            open: r.open.clone(),
            lanes: r.lanes.as_ref().map(LaneBits::from),
            ..Self::from(&r.averages)
        }
    }

    /// The result of `point` these measurements are, as the shard had it.
    pub fn into_result(self, point: crate::grid::Point) -> PointResult {
        let open = self.open.clone();
        let lanes = self.lanes.clone().map(LaneAverages::from);
        PointResult {
            point,
            averages: self.into(),
            open,
            lanes,
        }
    }
}

impl From<&Averages> for MeasuredBits {
    fn from(a: &Averages) -> Self {
        Self {
            steps: a.means.steps,
            density: a.means.density.to_bits(),
            mean_speed: a.means.mean_speed.to_bits(),
            mean_speed_std: a.means.mean_speed_std.to_bits(),
            flow: a.means.flow.to_bits(),
            flow_std: a.means.flow_std.to_bits(),
            stopped_fraction: a.means.stopped_fraction.to_bits(),
            flow_se: a.flow_se.map(f64::to_bits),
            mean_speed_se: a.mean_speed_se.map(f64::to_bits),
            se_batches: a.se_batches,
            se_batch_len: a.se_batch_len,
            open: None,
            lanes: None,
        }
    }
}

impl From<MeasuredBits> for Averages {
    fn from(m: MeasuredBits) -> Self {
        Self {
            means: TimeAverages {
                steps: m.steps,
                density: f64::from_bits(m.density),
                mean_speed: f64::from_bits(m.mean_speed),
                mean_speed_std: f64::from_bits(m.mean_speed_std),
                flow: f64::from_bits(m.flow),
                flow_std: f64::from_bits(m.flow_std),
                stopped_fraction: f64::from_bits(m.stopped_fraction),
            },
            flow_se: m.flow_se.map(f64::from_bits),
            mean_speed_se: m.mean_speed_se.map(f64::from_bits),
            se_batches: m.se_batches,
            se_batch_len: m.se_batch_len,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Point;

    fn row(seed: u64, flow: f64) -> SweepRow {
        let study = Study {
            densities: Some("0.1".into()),
            seeds: vec![seed],
            ..Study::default()
        };
        let point: Point = study.points(10).unwrap().remove(0);
        let averages = Averages {
            means: TimeAverages {
                steps: 100,
                flow,
                mean_speed: flow * 10.0,
                ..TimeAverages::default()
            },
            flow_se: Some(0.01),
            ..Averages::default()
        };
        SweepRow::new(
            &PointResult {
                point,
                averages,
                open: None,
                lanes: None,
            },
            7,
        )
    }

    #[test]
    fn the_layouts_keep_their_columns() {
        // The headers readers of earlier sweeps rely on.
        assert_eq!(
            tca_analyse::fundamental::header(&columns()),
            "model,cells,vehicles,density,vmax,p0,p,init,init_speed,seed,warmup,steps,mean_speed,mean_speed_std,flow,flow_std,stopped_fraction,ps,pac,pdc,h,flow_se,mean_speed_se,length,pb,horizon,security_gap"
        );
        assert_eq!(
            pooled_header(&columns()),
            "model,cells,vehicles,density,vmax,p0,p,init,init_speed,warmup,steps,ps,pac,pdc,h,length,pb,horizon,security_gap,seeds,flow_mean,flow_ci95,mean_speed_mean,mean_speed_ci95"
        );
        assert_eq!(
            csv_line(&row(3, 0.25)),
            "vdr,300,30,0.1,5,0.5,0.01,random,zero,3,7,100,2.5,0,0.25,0,0,,,,,0.01,,1,,,\n"
        );
        // The brake-light model's lattice and its own parameters.
        let study = Study {
            models: vec![tca_sim::Model::BrakeLight],
            densities: Some("0.1".into()),
            ..Study::default()
        };
        let point = study.points(10).unwrap().remove(0);
        let result = PointResult {
            point,
            averages: Averages::default(),
            open: None,
            lanes: None,
        };
        let line = csv_line(&SweepRow::new(&result, 7));
        assert!(
            line.starts_with("brake-light,300,30,0.1,20,0.5,0.1,random,zero,1,7,"),
            "{line}"
        );
        assert!(line.ends_with(",,,,,,5,0.94,6,7\n"), "{line}");
    }

    #[test]
    fn seeds_of_one_point_pool_into_one_row() {
        let rows = [row(1, 0.2), row(2, 0.4)];
        let pooled = pool(&columns(), &rows);
        assert_eq!(pooled.len(), 1);
        assert_eq!(pooled[0].flows, vec![0.2, 0.4]);
        let csv = pooled_csv(&columns(), &pooled);
        let line = csv.lines().nth(1).unwrap();
        // Mean 0.3, half-width t(1) * s / sqrt(2) = 12.706 * 0.1.
        assert!(
            line.starts_with("vdr,300,30,0.1,5,0.5,0.01,random,zero,7,100,,,,,1,,,,2,0.3"),
            "{line}"
        );
        let curves = diagram_curves(&rows, Some(&pooled));
        assert_eq!(curves.len(), 1);
        assert!(
            curves[0].label.ends_with("mean of 2 seeds"),
            "{}",
            curves[0].label
        );
        // Without pooling, one curve per seed.
        assert_eq!(diagram_curves(&rows, None).len(), 2);
    }

    #[test]
    fn measured_averages_survive_a_partial_exactly() {
        let a = Averages {
            means: TimeAverages {
                steps: 3,
                flow: 0.1 + 0.2,
                mean_speed: f64::NAN,
                flow_std: f64::MIN_POSITIVE,
                ..TimeAverages::default()
            },
            flow_se: None,
            mean_speed_se: Some(1.0 / 3.0),
            ..Averages::default()
        };
        let text = serde_json::to_string(&MeasuredBits::from(&a)).unwrap();
        let back: Averages = serde_json::from_str::<MeasuredBits>(&text).unwrap().into();
        assert_eq!(back.means.flow, a.means.flow);
        assert!(back.means.mean_speed.is_nan());
        assert_eq!(back.mean_speed_se, a.mean_speed_se);
        assert_eq!(MeasuredBits::from(&back), MeasuredBits::from(&a));
    }
}
