//! The outputs of an open-road sweep: `phase_diagram.csv` (one typed
//! [`OpenRow`] per (alpha, beta) point, in point order), `profiles.csv`
//! (the density profile along the road of the points the study names), and
//! the diagrams: the outflow as a heat map over (alpha, beta), one per
//! parameter set, and the profiles as curves. Like a ring sweep's, every
//! one of them is a function of the rows alone, so a local run and the
//! merge of its shards write the same bytes.
//!
//! A multi-lane study's roads (`lanes` above 1) run through
//! `Config::with_road`, each road lane with its own entrance and exit:
//! `inflow`, `outflow`, `density` and `flow` are then per road lane on
//! average (so a road lane without lane changes obeys the single-lane
//! laws), the table adds each road lane's values after the single-lane
//! layout ([`crate::sweep::lane_columns`], with each road lane's entries and exits), `profiles.csv` gets a `lane` column (one
//! profile per road lane), and the diagrams add heat maps of each road
//! lane's share of the vehicles and of the lane changes.

use std::fmt::Write as _;
use std::path::Path;

use tca_analyse::fundamental::{Column, write_csv};
use tca_analyse::plot::{ColourGrid, Curve, Lines, colour_grid_png_svg, lines_png_svg};
use tca_sim::{Averages, LaneAverages};

use crate::grid::{Study, distinct};
use crate::points::{OpenMeasure, PointParams, PointResult};
use crate::sweep::{
    brake_light_columns, col, lane_columns, measured_columns, own_columns, per_lane, start_columns,
    study_row,
};
use crate::{Result, failed};

/// One row of `phase_diagram.csv`: an open-road point and what it measured.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenRow {
    /// The point's parameters and start (`vehicles`: on the road at step 0).
    pub params: PointParams,
    /// Entry probability.
    pub alpha: f64,
    /// Exit probability.
    pub beta: f64,
    /// Vehicle length L in cells.
    pub length: u32,
    /// Averages over the measured steps (density: the time average of N / K).
    pub averages: Averages,
    /// Entries, exits and the profile over the measured steps.
    pub measure: OpenMeasure,
    /// Each road lane's averages on a multi-lane road.
    pub lanes: Option<LaneAverages>,
}

impl OpenRow {
    /// The row of an open-road point run with `warmup` steps of warm-up;
    /// `None` for a ring point.
    pub fn new(r: &PointResult, warmup: u64) -> Option<Self> {
        let c = &r.point.config;
        let road = c.extra.open?;
        Some(Self {
            params: PointParams::new(c, warmup),
            alpha: road.alpha,
            beta: road.beta,
            length: c.extra.length,
            averages: r.averages,
            measure: r.open.clone().unwrap_or_default(),
            lanes: r.lanes.clone(),
        })
    }

    /// Road lanes side by side.
    fn road_lanes(&self) -> u32 {
        self.params.lanes.max(1)
    }

    /// Vehicles entering per step over the measured steps (per road lane
    /// on average on a multi-lane road).
    pub fn inflow(&self) -> f64 {
        self.per_lane(per_step(self.measure.entered, self.averages.means.steps))
    }

    /// Vehicles leaving per step over the measured steps: the current J
    /// (per road lane on average on a multi-lane road).
    pub fn outflow(&self) -> f64 {
        self.per_lane(per_step(self.measure.left, self.averages.means.steps))
    }

    /// A whole road's rate per road lane on average (one road lane: as it
    /// is, so single-lane rows keep their bytes).
    fn per_lane(&self, rate: f64) -> f64 {
        match self.road_lanes() {
            1 => rate,
            r => rate / f64::from(r),
        }
    }

    /// Each road lane's entries per step, rightmost first (empty on one
    /// road lane).
    pub fn lane_inflows(&self) -> Vec<f64> {
        let steps = self.averages.means.steps;
        let lanes = &self.measure.lanes;
        lanes.iter().map(|l| per_step(l.entered, steps)).collect()
    }

    /// Each road lane's exits per step, rightmost first (empty on one road
    /// lane).
    pub fn lane_outflows(&self) -> Vec<f64> {
        let steps = self.averages.means.steps;
        let lanes = &self.measure.lanes;
        lanes.iter().map(|l| per_step(l.left, steps)).collect()
    }

    /// Everything that tells the row's parameter set apart but alpha, beta
    /// and the seed: the rows of one heat map agree on it.
    fn set_label(&self) -> String {
        let mut label = self.params.label("");
        let p = &self.params;
        let _ = write!(
            label,
            " N0={} {}/{} W={} T={}",
            p.vehicles, p.init, p.init_speed, p.warmup, self.averages.means.steps
        );
        label
    }
}

/// A count per measured step (0 with no measured step).
fn per_step(count: u64, steps: u64) -> f64 {
    if steps == 0 {
        0.0
    } else {
        count as f64 / steps as f64
    }
}

/// The layout of `phase_diagram.csv`, without the lane columns.
pub fn columns() -> Vec<Column<OpenRow>> {
    let mut columns = vec![
        col("model", |r: &OpenRow| r.params.model.to_string()),
        col("cells", |r: &OpenRow| r.params.cells.to_string()),
        col("alpha", |r: &OpenRow| r.alpha.to_string()),
        col("beta", |r: &OpenRow| r.beta.to_string()),
        col("vehicles", |r: &OpenRow| r.params.vehicles.to_string()),
        col("vmax", |r: &OpenRow| r.params.vmax.to_string()),
        col("length", |r: &OpenRow| r.length.to_string()),
        col("p0", |r: &OpenRow| r.params.p0.to_string()),
        col("p", |r: &OpenRow| r.params.p.to_string()),
    ];
    columns.extend(start_columns());
    columns.extend([
        col("inflow", |r: &OpenRow| r.inflow().to_string()),
        col("outflow", |r: &OpenRow| r.outflow().to_string()),
        col("density", |r: &OpenRow| {
            r.averages.means.density.to_string()
        }),
    ]);
    columns.extend(measured_columns());
    columns.extend(own_columns());
    columns.extend(brake_light_columns());
    columns
}

study_row!(OpenRow);

/// The layout of a study's `phase_diagram.csv`: [`columns`], and
/// [`lane_columns`] after them for a multi-lane study.
pub fn layout(study: &Study) -> Vec<Column<OpenRow>> {
    let mut columns = columns();
    // The lane columns of a ring sweep, with each road lane's entries and exits
    // per step after the rules.
    if study.lanes > 1 {
        columns.extend(lane_columns(vec![
            col("lane_inflows", |r: &OpenRow| per_lane(&r.lane_inflows())),
            col("lane_outflows", |r: &OpenRow| per_lane(&r.lane_outflows())),
        ]));
    }
    columns
}

/// `phase_diagram.csv` of rows in point order, in a layout.
pub fn phase_diagram_csv(layout: &[Column<OpenRow>], rows: &[OpenRow]) -> String {
    write_csv(layout, rows)
}

/// The density in each bin of a row's profile: vehicle fronts per cell and
/// step, with the cells `[from, to)` of the bin. Empty without a profile.
pub fn profile_of(row: &OpenRow) -> Vec<(u64, u64, f64)> {
    binned(row, &row.measure.profile)
}

/// One bin of a profile: its cells `[from, to)` and density.
type Bin = (u64, u64, f64);

/// The profiles of a row, each with its road lane (`None` on one road
/// lane): the road's own, or each road lane's on a multi-lane road.
fn profiles_of(row: &OpenRow) -> Vec<(Option<usize>, Vec<Bin>)> {
    if row.measure.lanes.is_empty() {
        let p = profile_of(row);
        return if p.is_empty() {
            vec![]
        } else {
            vec![(None, p)]
        };
    }
    row.measure
        .lanes
        .iter()
        .enumerate()
        .filter(|(_, l)| !l.profile.is_empty())
        .map(|(l, m)| (Some(l), binned(row, &m.profile)))
        .collect()
}

/// Whether a row has a profile (of its road or of its road lanes).
fn has_profile(row: &OpenRow) -> bool {
    !row.measure.profile.is_empty() || row.measure.lanes.iter().any(|l| !l.profile.is_empty())
}

/// Bins of fronts per cell and step from a profile's counts.
fn binned(row: &OpenRow, counts: &[u64]) -> Vec<(u64, u64, f64)> {
    let bins = counts.len() as u64;
    let steps = row.averages.means.steps;
    counts
        .iter()
        .enumerate()
        .map(|(b, &n)| {
            let b = b as u64;
            // The cells x with x * bins / cells == b.
            let from = (b * row.params.cells).div_ceil(bins);
            let to = ((b + 1) * row.params.cells).div_ceil(bins);
            let cell_steps = (to - from) * steps;
            let density = if cell_steps == 0 {
                0.0
            } else {
                n as f64 / cell_steps as f64
            };
            (from, to, density)
        })
        .collect()
}

/// `profiles.csv`: `row` numbers the row of `phase_diagram.csv` (1 for
/// the first after the header), one line per bin of cells `[cell_from,
/// cell_to)`; `density` is vehicles per cell. Rows of a multi-lane road
/// have one profile per road lane, named in a `lane` column after `seed`
/// (0 the rightmost), which a single-lane sweep does not write.
pub fn profiles_csv(rows: &[OpenRow]) -> String {
    let lanes = rows.iter().any(|r| !r.measure.lanes.is_empty());
    let mut csv = String::from(if lanes {
        "row,alpha,beta,seed,lane,cell_from,cell_to,density\n"
    } else {
        "row,alpha,beta,seed,cell_from,cell_to,density\n"
    });
    for (i, r) in rows.iter().enumerate() {
        for (lane, bins) in profiles_of(r) {
            for (from, to, density) in bins {
                let _ = write!(csv, "{},{},{},{},", i + 1, r.alpha, r.beta, r.params.seed);
                if let Some(l) = lane {
                    let _ = write!(csv, "{l},");
                }
                let _ = writeln!(csv, "{from},{to},{density}");
            }
        }
    }
    csv
}

/// The heat maps: per parameter set (in order of first appearance) the
/// outflow over (alpha, beta), the mean over seeds where a point has
/// several.
pub fn heat_maps(study: &Study, rows: &[OpenRow]) -> Vec<ColourGrid> {
    let (title, key) = if study.lanes > 1 {
        ("Outflow J per road lane", "J [vehicles/s per road lane]")
    } else {
        ("Outflow J", "J [vehicles/s]")
    };
    grids(study, rows, |r| Some(r.outflow()), title, key)
}

/// The heat maps of a multi-lane study, by file stem (before a set's
/// suffix): each road lane's share of the vehicles (`lane_usage_L`, L = 0
/// the rightmost) and the lane changes per vehicle and step
/// (`lane_changes`) over (alpha, beta), one map per parameter set; none
/// for a single-lane study.
pub fn lane_maps(study: &Study, rows: &[OpenRow]) -> Vec<(String, Vec<ColourGrid>)> {
    if study.lanes <= 1 {
        return Vec::new();
    }
    let mut maps = Vec::new();
    for l in 0..study.lanes as usize {
        let name = match l {
            0 => "the right lane".to_string(),
            l if l + 1 == study.lanes as usize => "the left lane".to_string(),
            l => format!("lane {}", l + 1),
        };
        let share = move |r: &OpenRow| {
            r.lanes
                .as_ref()
                .and_then(|lanes| crate::sweep::lane_usage(lanes).get(l).copied())
        };
        let title = format!("Share in {name} (road lane {l})");
        maps.push((
            format!("lane_usage_{l}"),
            grids(study, rows, share, &title, "N_l / N"),
        ));
    }
    let changes = |r: &OpenRow| r.lanes.as_ref().map(|l| l.lane_changes_per_vehicle);
    maps.push((
        "lane_changes".to_string(),
        grids(
            study,
            rows,
            changes,
            "Lane changes per vehicle and step",
            "lane changes [1/(vehicle s)]",
        ),
    ));
    maps
}

/// Per parameter set (in order of first appearance) a heat map of
/// `value` over (alpha, beta), the mean over seeds where a point has
/// several, titled `title: SET`.
fn grids(
    study: &Study,
    rows: &[OpenRow],
    value: impl Fn(&OpenRow) -> Option<f64>,
    title: &str,
    key: &str,
) -> Vec<ColourGrid> {
    // Per set: its label and, per (alpha, beta), the sum of outflows and
    // how many seeds gave one.
    type Sums = Vec<Vec<(f64, u32)>>;
    let mut sets: Vec<(String, Sums)> = Vec::new();
    let (alphas, betas) = (distinct(&study.alphas), distinct(&study.betas));
    let (na, nb) = (alphas.len(), betas.len());
    for r in rows {
        let label = r.set_label();
        let i = match sets.iter().position(|(l, _)| *l == label) {
            Some(i) => i,
            None => {
                sets.push((label, vec![vec![(0.0, 0); nb]; na]));
                sets.len() - 1
            }
        };
        let a = alphas.iter().position(|&a| a == r.alpha);
        let b = betas.iter().position(|&b| b == r.beta);
        if let (Some(a), Some(b), Some(v)) = (a, b, value(r)) {
            let cell = &mut sets[i].1[a][b];
            cell.0 += v;
            cell.1 += 1;
        }
    }
    let seeds = distinct(&study.seeds).len();
    sets.into_iter()
        .map(|(label, cells)| ColourGrid {
            title: format!("{title} over (alpha, beta): {label}"),
            x_label: "Entry probability alpha".into(),
            y_label: "Exit probability beta".into(),
            xs: alphas.clone(),
            ys: betas.clone(),
            values: cells
                .iter()
                .map(|col| {
                    col.iter()
                        .map(|&(sum, n)| if n == 0 { f64::NAN } else { sum / f64::from(n) })
                        .collect()
                })
                .collect(),
            key_label: if seeds > 1 {
                format!("{key}, mean of {seeds} seeds")
            } else {
                key.into()
            },
        })
        .collect()
}

/// The profile chart: one curve per row with a profile, density against
/// the middle of each bin of cells.
pub fn profile_lines(rows: &[OpenRow]) -> Lines {
    let sets: Vec<String> = {
        let mut s: Vec<String> = Vec::new();
        for r in rows {
            let l = r.set_label();
            if !s.contains(&l) {
                s.push(l);
            }
        }
        s
    };
    let curves = rows
        .iter()
        .flat_map(|r| profiles_of(r).into_iter().map(move |p| (r, p)))
        .map(|(r, (lane, bins))| {
            let mut label = format!("alpha={} beta={} seed {}", r.alpha, r.beta, r.params.seed);
            if let Some(l) = lane {
                let _ = write!(label, " road lane {l}");
            }
            if sets.len() > 1 {
                let set = sets.iter().position(|s| *s == r.set_label()).unwrap_or(0);
                let _ = write!(label, " (set {})", set + 1);
            }
            Curve {
                label,
                points: bins
                    .into_iter()
                    .map(|(from, to, d)| ((from + to) as f64 / 2.0, d))
                    .collect(),
                errors: Vec::new(),
            }
        })
        .collect();
    Lines {
        title: "Density profile along the road".into(),
        x_label: "Cell (entry at 0)".into(),
        y_label: "Density [vehicles/cell]".into(),
        curves,
    }
}

/// Writes the outputs of an open-road sweep into `dir` (the staging folder
/// of its output set): `phase_diagram.csv`, `study.toml`, the heat maps
/// (`phase_diagram.png/.svg`, suffixed `_set1`, `_set2`, ... with several
/// parameter sets) and, when the study names profile points,
/// `profiles.csv` and `profiles.png/.svg`; a multi-lane study also the
/// maps of [`lane_maps`], suffixed alike.
pub fn write_outputs(dir: &Path, study: &Study, rows: &[OpenRow]) -> Result {
    let write = |name: &str, bytes: &[u8]| tca_output::write_file(&dir.join(name), bytes, true);
    let layout = layout(study);
    write(
        "phase_diagram.csv",
        phase_diagram_csv(&layout, rows).as_bytes(),
    )?;
    write("study.toml", study.to_toml()?.as_bytes())?;
    let cannot = |stem: &str, e: std::io::Error| {
        failed(format!("cannot draw {}: {e}", dir.join(stem).display()))
    };
    let maps = heat_maps(study, rows);
    for (i, map) in maps.iter().enumerate() {
        let stem = if maps.len() == 1 {
            "phase_diagram".to_string()
        } else {
            format!("phase_diagram_set{}", i + 1)
        };
        colour_grid_png_svg(dir, &stem, map).map_err(|e| cannot(&stem, e))?;
    }
    for (name, maps) in lane_maps(study, rows) {
        for (i, map) in maps.iter().enumerate() {
            let stem = if maps.len() == 1 {
                name.clone()
            } else {
                format!("{name}_set{}", i + 1)
            };
            colour_grid_png_svg(dir, &stem, map).map_err(|e| cannot(&stem, e))?;
        }
    }
    if rows.iter().any(has_profile) {
        write("profiles.csv", profiles_csv(rows).as_bytes())?;
        lines_png_svg(dir, "profiles", &profile_lines(rows)).map_err(|e| cannot("profiles", e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study() -> Study {
        Study {
            models: vec![tca_sim::Model::Tasep],
            cells: 450,
            densities: Some("0".into()),
            vmax: Some(vec![1]),
            alphas: vec![0.1, 0.3],
            betas: vec![0.2, 1.0],
            profiles: vec![[0.3, 0.2]],
            ..Study::default()
        }
    }

    #[test]
    fn open_points_come_alpha_slower_and_only_named_ones_get_profiles() {
        let points = study().points(100).unwrap();
        let roads: Vec<(f64, f64, bool)> = points
            .iter()
            .map(|p| {
                let r = p.config.extra.open.unwrap();
                (r.alpha, r.beta, p.profile)
            })
            .collect();
        assert_eq!(
            roads,
            [
                (0.1, 0.2, false),
                (0.1, 1.0, false),
                (0.3, 0.2, true),
                (0.3, 1.0, false)
            ]
        );
        assert!(points.iter().all(|p| p.config.vehicles == 0));
        // A value listed twice is one point.
        let twice = Study {
            alphas: vec![0.1, 0.3, 0.1],
            betas: vec![1.0, 1.0],
            profiles: vec![],
            ..study()
        };
        assert_eq!(twice.points(100).unwrap().len(), 2);
        // A ring study is unchanged: no road, no profile.
        let ring = Study::default().points(1000).unwrap();
        assert!(
            ring.iter()
                .all(|p| p.config.extra.open.is_none() && !p.profile)
        );
    }

    #[test]
    fn bad_open_grids_are_refused() {
        let msg = |s: Study| s.points(100).unwrap_err().to_string();
        let no_betas = Study {
            betas: vec![],
            profiles: vec![],
            ..study()
        };
        assert!(msg(no_betas).contains("alphas without betas"));
        let off_grid = Study {
            profiles: vec![[0.2, 0.2]],
            ..study()
        };
        assert!(msg(off_grid).contains("profile 0.2:0.2 is not a point of the grid"));
        let out_of_range = Study {
            alphas: vec![1.5],
            profiles: vec![],
            ..study()
        };
        assert!(msg(out_of_range).contains("alphas: alpha must be within [0, 1], got 1.5"));
        let ring_profiles = Study {
            profiles: vec![[0.5, 0.5]],
            ..Study::default()
        };
        assert!(msg(ring_profiles).contains("open-road sweep"));
    }

    #[test]
    fn probability_lists_end_where_they_say() {
        let list = |e: &str| crate::grid::probability_list(e, "--alphas", 100);
        assert_eq!(
            list("0.1:1:0.1").unwrap(),
            [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
        );
        assert_eq!(list("0.5, 1").unwrap(), [0.5, 1.0]);
        assert!(list(" ").unwrap_err().to_string().contains("empty"));
        assert!(
            list("0:1:0.001")
                .unwrap_err()
                .to_string()
                .contains("limit of 100")
        );
    }

    /// Without lane changes each road lane of a multi-lane open road is
    /// the single-lane open road of its configuration (same alpha, beta
    /// and seed streams): its entries, exits and profile to the vehicle,
    /// its density and flow; and the row's whole-road rates are the means
    /// of the road lanes'.
    #[test]
    fn without_lane_changes_each_road_lane_is_a_single_lane_open_road() {
        let study = Study {
            models: vec![tca_sim::Model::Stca],
            cells: 80,
            densities: Some("0".into()),
            vmax: Some(vec![3]),
            p: Some(vec![0.2]),
            alphas: vec![0.3, 0.9],
            betas: vec![0.6],
            profiles: vec![[0.9, 0.6]],
            lanes: 3,
            lane_change: vec![tca_sim::LaneChange::None],
            warmup: 30,
            steps: 400,
            ..Study::default()
        };
        let points = study.points(100).unwrap();
        assert_eq!(points.len(), 2);
        for p in &points {
            let road = crate::points::run_point(p, study.warmup, study.steps, None, false).unwrap();
            let m = road.open.clone().unwrap();
            let lanes = road.lanes.clone().unwrap();
            assert_eq!(m.lanes.len(), 3);
            assert_eq!(lanes.lane_changes, 0);
            for (l, lane) in m.lanes.iter().enumerate() {
                let single = crate::grid::Point {
                    index: 0,
                    config: tca_sim::multilane::road_lane_config(&p.config, l as u32),
                    profile: p.profile,
                };
                let one = crate::points::run_point(&single, study.warmup, study.steps, None, false)
                    .unwrap();
                let o = one.open.unwrap();
                assert_eq!((lane.entered, lane.left), (o.entered, o.left), "lane {l}");
                assert_eq!(lane.profile, o.profile, "lane {l}");
                assert!(lane.entered > 0 && lane.left > 0);
                assert!((lanes.densities[l] - one.averages.means.density).abs() < 1e-12);
                assert!((lanes.flows[l] - one.averages.means.flow).abs() < 1e-12);
            }
            assert_eq!(m.entered, m.lanes.iter().map(|l| l.entered).sum::<u64>());
            let row = OpenRow::new(&road, study.warmup).unwrap();
            let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
            assert!((row.inflow() - mean(row.lane_inflows())).abs() < 1e-12);
            assert!((row.outflow() - mean(row.lane_outflows())).abs() < 1e-12);
            assert_eq!(profiles_of(&row).len(), if p.profile { 3 } else { 0 });
        }
        // The table: the single-lane layout, then the lane columns; the
        // profiles with their road lane.
        let results: Vec<PointResult> = points
            .iter()
            .map(|p| crate::points::run_point(p, study.warmup, study.steps, None, false).unwrap())
            .collect();
        let rows: Vec<OpenRow> = results
            .iter()
            .filter_map(|r| OpenRow::new(r, study.warmup))
            .collect();
        let csv = phase_diagram_csv(&layout(&study), &rows);
        let header = csv.lines().next().unwrap();
        assert!(
            header.ends_with(
                ",security_gap,lanes,lane_change,ell_plus,ell_o_back,p_change,lane_inflows,\
                 lane_outflows,lane_densities,lane_flows,lane_mean_speeds,lane_usage,\
                 lane_changes,lane_changes_per_step,lane_changes_per_vehicle,\
                 lane_changes_per_km_h"
            ),
            "{header}"
        );
        let profiles = profiles_csv(&rows);
        assert!(profiles.starts_with("row,alpha,beta,seed,lane,cell_from,cell_to,density\n"));
        assert_eq!(profiles.lines().count(), 1 + 3 * 80);
        assert!(
            profiles
                .lines()
                .nth(81)
                .unwrap()
                .starts_with("2,0.9,0.6,1,1,0,1,")
        );
        // Lane maps: one per road lane's share, and the lane changes.
        let maps = lane_maps(&study, &rows);
        let names: Vec<&str> = maps.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "lane_usage_0",
                "lane_usage_1",
                "lane_usage_2",
                "lane_changes"
            ]
        );
        assert!(lane_maps(&Study::default(), &rows).is_empty());
    }

    #[test]
    fn a_binned_profile_covers_every_cell_once() {
        // 450 cells in 200 bins of 2 or 3 cells; bin b holds x * 200 / 450 == b.
        let mut row = OpenRow::new(
            &PointResult {
                point: study().points(100).unwrap().remove(2),
                averages: Averages {
                    means: tca_sim::TimeAverages {
                        steps: 10,
                        ..Default::default()
                    },
                    ..Averages::default()
                },
                lanes: None,
                open: Some(OpenMeasure {
                    entered: 3,
                    left: 2,
                    profile: vec![0; 200],
                    lanes: Vec::new(),
                }),
            },
            5,
        )
        .unwrap();
        row.measure.profile[0] = 30;
        let bins = profile_of(&row);
        assert_eq!(bins.len(), 200);
        assert_eq!(bins[0], (0, 3, 1.0));
        assert_eq!(bins[199].1, 450);
        assert!(bins.windows(2).all(|w| w[0].1 == w[1].0));
        for (b, &(from, to, _)) in bins.iter().enumerate() {
            assert!((from..to).all(|x| (x * 200 / 450) as usize == b));
        }
        assert_eq!((row.inflow(), row.outflow()), (0.3, 0.2));
        let csv = profiles_csv(&[row]);
        assert!(csv.lines().nth(1).unwrap() == "1,0.3,0.2,1,0,3,1", "{csv}");
    }
}
