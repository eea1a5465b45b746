//! Roads of several road lanes (rings, schema version 6, and open roads,
//! version 7): the whole road and each road lane, and the lane changes,
//! from the recorded states alone.
//!
//! A multi-lane `tca.State` lists the vehicles in identity order on a ring,
//! road lane by road lane on an open road, each with its road lane. Every
//! frame is split into one single-lane frame per road lane: that road
//! lane's vehicles sorted by position (their driving order), gaps within
//! the road lane (on an open road the front vehicle's reaching the road's
//! end). Each road lane's frames feed an [`Analysis`] of their own
//! ([`Analysis::road_lane`]: N varies as vehicles change road lane), so a
//! road lane gets everything a single-lane road does. What a road lane's
//! frame cannot tell of itself comes beside it ([`LaneMoves`]): the
//! vehicles' identities (on a ring their index in the state), by which its
//! jams follow their members, and on an open road the entrants at its
//! entrance (its next identity's advance) and the cells its leavers left
//! from (by their identities in the state before). The whole road's
//! averages are those of `tca run --lanes`: the road's vehicles over its
//! R K cells (per road lane on average, as are an open road's entries and
//! exits per step), and its histograms are the road lanes' added (every
//! gap within its own road lane). A lane change is a vehicle whose road
//! lane differs between two consecutive states (a vehicle changes at most
//! one road lane a step; a leaver counts in the road lane it left from),
//! so the window's changes are counted against the state before each of
//! its steps, the state before the window included.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use std::collections::HashMap;

use crate::analysis::{
    Analysis, AnalysisOptions, AnalysisResult, Discard, FrameError, LaneMoves, Observer, StepRow,
    Sums,
};
use crate::frame::Frame;
use crate::hist::JointHistogram;
use crate::output::AtomicFile;
use crate::report::{
    self, AnalyseError, CsvObserver, RunOptions, RunReport, SECONDS_PER_HOUR, out_err,
    summary_json, write_outputs_of,
};
use crate::source::{Flow, MetadataRecords, RunInfo, StreamStats};

/// The folder of road lane `l`'s outputs inside an analysis's folder.
pub fn lane_dir(l: usize) -> String {
    format!("lane-{l}")
}

/// A multi-lane frame split into its road lanes' single-lane frames.
#[derive(Debug, Clone, Default)]
pub struct LaneSplit {
    lanes: usize,
    step: u64,
    cells: u32,
    open: bool,
    /// Positions in the order of the state (scratch).
    x: Vec<u32>,
    /// Per road lane: its vehicles (indices into the state) by position.
    members: Vec<Vec<u32>>,
    gaps: Vec<Vec<u32>>,
    speeds: Vec<Vec<u8>>,
    /// Per road lane: its vehicles' identities by position (on a ring, the
    /// index into the state, which names a vehicle in every state).
    ids: Vec<Vec<u64>>,
    /// Open road: per road lane, the speeds and identities of its leavers.
    exit_speeds: Vec<Vec<u8>>,
    exit_ids: Vec<Vec<u64>>,
}

impl LaneSplit {
    /// A split into `lanes` road lanes.
    pub fn new(lanes: u32) -> Self {
        let r = lanes as usize;
        Self {
            lanes: r,
            members: vec![Vec::new(); r],
            gaps: vec![Vec::new(); r],
            speeds: vec![Vec::new(); r],
            ids: vec![Vec::new(); r],
            exit_speeds: vec![Vec::new(); r],
            exit_ids: vec![Vec::new(); r],
            ..Self::default()
        }
    }

    /// Splits `f`, checking it by the schema's rules (every gap below K,
    /// whole turns), every road lane below R and no two vehicles in one
    /// cell of a road lane. On an open road each road lane's front vehicle
    /// has the empty cells up to the road's end ahead of it.
    pub fn split(&mut self, f: &Frame) -> Result<(), FrameError> {
        f.validate_counts()?;
        let n = f.vehicles();
        if !f.has_lanes() && n > 0 {
            return Err(FrameError::MissingLanes {
                step: f.step,
                vehicles: n,
                lanes: self.lanes as u32,
            });
        }
        let sum = f.lane_positions_into(&mut self.x)?;
        f.validate_extent(sum)?;
        self.step = f.step;
        self.cells = f.cells;
        self.open = f.open;
        distribute(
            &mut self.exit_speeds,
            f.step,
            f.exit_lanes,
            f.exit_speeds.iter().copied(),
        )?;
        distribute(
            &mut self.exit_ids,
            f.step,
            f.exit_lanes,
            f.exit_ids.iter().copied(),
        )?;
        distribute(&mut self.members, f.step, f.lanes, 0u32..)?;
        let k = u64::from(f.cells);
        for (l, m) in self.members.iter_mut().enumerate() {
            let x = &self.x;
            // An open road lists each road lane in driving order already.
            m.sort_unstable_by_key(|&i| x[i as usize]);
            let (gaps, speeds) = (&mut self.gaps[l], &mut self.speeds[l]);
            let ids = &mut self.ids[l];
            gaps.clear();
            speeds.clear();
            ids.clear();
            for (j, &i) in m.iter().enumerate() {
                let here = u64::from(x[i as usize]);
                // The leader: the next one up, or the first one a turn on
                // (on an open road, the road's end, a cell past the last).
                let ahead = match m.get(j + 1) {
                    Some(&a) => u64::from(x[a as usize]),
                    None if f.open => k,
                    None => u64::from(x[m[0] as usize]) + k,
                };
                if ahead == here {
                    return Err(FrameError::SharedCell {
                        step: f.step,
                        lane: l,
                        cell: here as u32,
                        first: i as usize,
                        second: m[j + 1] as usize,
                    });
                }
                gaps.push((ahead - here - 1) as u32);
                speeds.push(f.speeds[i as usize]);
                ids.push(f.ids.get(i as usize).copied().unwrap_or(u64::from(i)));
            }
        }
        Ok(())
    }

    /// Road lane `l` of the frame split last: a single-lane frame (on an
    /// open road with its leavers' speeds, and a `next_id` that is no
    /// identity: a road lane's vehicles do not count down from one).
    pub fn lane(&self, l: usize) -> Frame<'_> {
        let first = self.members[l].first().map_or(0, |&i| self.x[i as usize]);
        Frame {
            step: self.step,
            cells: self.cells,
            first_position: first,
            gaps: &self.gaps[l],
            speeds: &self.speeds[l],
            open: self.open,
            exit_speeds: if self.open { &self.exit_speeds[l] } else { &[] },
            next_id: if self.open {
                self.gaps[l].len() as u64
            } else {
                0
            },
            ..Frame::default()
        }
    }

    /// The identities of road lane `l`'s vehicles of the frame split last,
    /// in its driving order.
    pub fn lane_ids(&self, l: usize) -> &[u64] {
        &self.ids[l]
    }

    /// The identities of road lane `l`'s leavers of the frame split last
    /// (open road), in the order they left.
    pub fn lane_exit_ids(&self, l: usize) -> &[u64] {
        &self.exit_ids[l]
    }
}

/// Clears `lists`, one a road lane, and pushes each of `values` to the list
/// of its road lane in `lanes`, refusing a road lane the road lacks.
fn distribute<T>(
    lists: &mut [Vec<T>],
    step: u64,
    lanes: &[u8],
    values: impl IntoIterator<Item = T>,
) -> Result<(), FrameError> {
    lists.iter_mut().for_each(Vec::clear);
    let r = lists.len() as u32;
    for (index, (&lane, v)) in lanes.iter().zip(values).enumerate() {
        lists
            .get_mut(usize::from(lane))
            .ok_or(FrameError::RoadLane {
                step,
                index,
                lane,
                lanes: r,
            })?
            .push(v);
    }
    Ok(())
}

/// The lane changes of a window.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneChangeCounts {
    /// Lane changes in all.
    pub total: u64,
    /// Those to a higher road lane (to the left; road lane 0 is rightmost).
    pub to_left: u64,
    /// Those to a lower road lane (to the right).
    pub to_right: u64,
    /// Steps of the window whose state before was read (those whose lane
    /// changes are counted).
    pub steps: u64,
    /// Vehicle-steps of those steps.
    pub vehicle_steps: u64,
}

/// The lane changes of one step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepChanges {
    /// Step.
    pub step: u64,
    /// Changes to the left.
    pub to_left: u64,
    /// Changes to the right.
    pub to_right: u64,
}

/// What a batch and `summary.json` keep of a multi-lane road: each road
/// lane's averages and the lane changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadLanes {
    /// Road lanes R.
    pub lanes: u32,
    /// Each road lane's density N_l / K over the window, rightmost first.
    pub densities: Vec<f64>,
    /// Each road lane's flow sum(v_l) / K, vehicles/s.
    pub flows: Vec<f64>,
    /// Each road lane's space-mean speed over its vehicle-steps, cells/s.
    pub mean_speeds: Vec<f64>,
    /// The lane changes.
    pub changes: LaneChangeCounts,
    /// Open road: each road lane's entrants per step (at its entrance, not
    /// sideways), vehicles/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inflows: Option<Vec<f64>>,
    /// Open road: each road lane's leavers per step, vehicles/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outflows: Option<Vec<f64>>,
}

impl RoadLanes {
    /// Each road lane's share of the vehicles, N_l / N (zeros on an empty
    /// road).
    pub fn usage(&self) -> Vec<f64> {
        let total: f64 = self.densities.iter().sum();
        self.densities
            .iter()
            .map(|k| if total == 0.0 { 0.0 } else { k / total })
            .collect()
    }

    /// Lane changes per step.
    pub fn per_step(&self) -> f64 {
        ratio(self.changes.total, self.changes.steps)
    }

    /// Lane changes per vehicle and step.
    pub fn per_vehicle(&self) -> f64 {
        ratio(self.changes.total, self.changes.vehicle_steps)
    }

    /// Lane changes per kilometre of road (all road lanes together) and
    /// hour, on a ring of `cells` cells of `cell_metres`.
    pub fn per_km_h(&self, cells: u32, cell_metres: f64) -> f64 {
        let km = f64::from(cells) * cell_metres / 1000.0;
        self.per_step() * SECONDS_PER_HOUR / km
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// Values per road lane, rightmost first, as one CSV field: `a;b;c`.
pub fn per_lane(values: &[f64]) -> String {
    let cells: Vec<String> = values.iter().map(f64::to_string).collect();
    cells.join(";")
}

/// Everything measured over the window of a multi-lane recording.
#[derive(Debug, Clone)]
pub struct RoadResult {
    /// The whole road: averages over its R K cells, the road lanes'
    /// histograms added; no order parameters, diagram or jams.
    pub road: AnalysisResult,
    /// Each road lane, rightmost first.
    pub lanes: Vec<AnalysisResult>,
    /// The lane changes.
    pub changes: LaneChangeCounts,
}

impl RoadResult {
    /// The road lanes' averages and the lane changes.
    pub fn road_lanes(&self) -> RoadLanes {
        let of = |f: fn(&AnalysisResult) -> f64| self.lanes.iter().map(f).collect::<Vec<_>>();
        let open = self.road.open;
        RoadLanes {
            lanes: self.lanes.len() as u32,
            densities: of(|l| l.global.means.density),
            flows: of(|l| l.global.means.flow),
            mean_speeds: of(|l| l.global.means.mean_speed),
            changes: self.changes,
            inflows: open.then(|| of(|l| ratio(l.entered, l.global.means.steps))),
            outflows: open.then(|| of(|l| ratio(l.left, l.global.means.steps))),
        }
    }
}

/// Each vehicle's road lane and cell in the state read last, by identity:
/// on a ring, whose identities are the indices into the state, a list in
/// that order (no hashing: a ring's every vehicle is looked up every
/// step), else a map.
#[derive(Debug, Default)]
struct Was {
    /// `Some` when the identities were the indices.
    by_index: Option<Vec<(u8, u32)>>,
    by_id: HashMap<u64, (u8, u32)>,
}

impl Was {
    /// The road lane and cell of the vehicle `id`, if it was there.
    fn get(&self, id: u64) -> Option<(u8, u32)> {
        match &self.by_index {
            Some(list) => usize::try_from(id).ok().and_then(|i| list.get(i).copied()),
            None => self.by_id.get(&id).copied(),
        }
    }
}

/// The running analysis of a multi-lane recording.
#[derive(Debug)]
pub struct RoadAnalysis {
    from: u64,
    to: Option<u64>,
    lanes: Vec<Analysis>,
    split: LaneSplit,
    sums: Sums,
    /// The step of the state read last, and each of its vehicles' road
    /// lane and cell by identity (on a ring, the index into the state).
    before: Option<u64>,
    was: Was,
    /// Open road: each road lane's next identity in the state read last.
    next_ids_before: Vec<u64>,
    /// Scratch: positions of an unsplit state, one road lane's leavers.
    x: Vec<u32>,
    exits: Vec<(u32, u8)>,
    changes: LaneChangeCounts,
    /// K and N of the first state of the window, and whether the road is
    /// open (N then varies).
    ring: Option<(u32, usize, bool)>,
    vehicles_range: (u64, u64),
    first_step: Option<u64>,
    last_step: Option<u64>,
}

impl RoadAnalysis {
    /// The analysis of a road (a ring or an open road) of `lanes` road
    /// lanes, each road lane measured as `opts` says (but the flux, which
    /// does not apply).
    pub fn new(opts: AnalysisOptions, lanes: u32) -> Self {
        Self {
            from: opts.from,
            to: opts.to,
            lanes: (0..lanes)
                .map(|_| Analysis::road_lane(opts.clone()))
                .collect(),
            split: LaneSplit::new(lanes),
            sums: Sums::default(),
            before: None,
            was: Was::default(),
            next_ids_before: Vec::new(),
            x: Vec::new(),
            exits: Vec::new(),
            changes: LaneChangeCounts::default(),
            ring: None,
            vehicles_range: (u64::MAX, 0),
            first_step: None,
            last_step: None,
        }
    }

    /// The first step to read: the one before the window, whose road lanes
    /// tell the lane changes of the window's first step.
    pub fn window_start(&self) -> u64 {
        self.from.saturating_sub(1)
    }

    /// Whether every later step lies past the window.
    pub fn past_window(&self, step: u64) -> bool {
        self.to.is_some_and(|to| step > to)
    }

    fn in_window(&self, step: u64) -> bool {
        step >= self.from && self.to.is_none_or(|to| step <= to)
    }

    /// Adds one state: the whole road's step row goes to `road`, each road
    /// lane's rows to its observer in `lanes`. Returns the lane changes of
    /// the step when the state before it was read.
    pub fn push<O: Observer>(
        &mut self,
        f: &Frame,
        road: &mut impl Observer,
        lanes: &mut [O],
    ) -> Result<Option<StepChanges>, FrameError> {
        if !self.in_window(f.step) {
            f.validate_counts()?;
            self.remember(f, false)?;
            return Ok(None);
        }
        let (step, k, n) = (f.step, f.cells, f.vehicles());
        FrameError::check_order(step, self.last_step)?;
        match self.ring {
            None => self.ring = Some((k, n, f.open)),
            // N varies on an open road, K never.
            Some((was_k, was_n, open)) if was_k != k || (!open && was_n != n) => {
                return Err(FrameError::changed(step, (k, n), (was_k, was_n)));
            }
            Some((_, _, open)) if open != f.open => {
                return Err(FrameError::Boundary {
                    step,
                    now: if f.open { "an open road" } else { "a ring" },
                    was: if open { "an open road" } else { "a ring" },
                });
            }
            Some(_) => {}
        }
        self.split.split(f)?;
        let range = &mut self.vehicles_range;
        *range = (range.0.min(n as u64), range.1.max(n as u64));
        // The leavers' cells only between consecutive states of the
        // window, as the single-lane analysis counts them (so the detectors
        // agree); the entrants of every step of the window, against the
        // state before it too, as `tca run` and `tca sweep` count them.
        let follows = self
            .last_step
            .is_some_and(|s| s.checked_add(1) == Some(step));
        let after = self.before.and_then(|s| s.checked_add(1)) == Some(step);
        let mut row = StepRow {
            step,
            ..StepRow::default()
        };
        for (l, a) in self.lanes.iter_mut().enumerate() {
            let frame = self.split.lane(l);
            let sum_speed: u64 = frame.speeds.iter().map(|&v| u64::from(v)).sum();
            let stopped = frame.speeds.iter().filter(|&&v| v == 0).count() as u64;
            row.vehicles += frame.speeds.len() as u64;
            row.cells += u64::from(k);
            row.sum_speed += sum_speed;
            row.stopped += stopped;
            self.exits.clear();
            let mut entered = 0;
            if f.open && after {
                entered = f.lane_next_ids.get(l).map_or(0, |&now| {
                    now.saturating_sub(self.next_ids_before.get(l).copied().unwrap_or(now))
                });
            }
            if f.open && follows {
                for ((&id, &lane), &v) in f.exit_ids.iter().zip(f.exit_lanes).zip(f.exit_speeds) {
                    if usize::from(lane) == l
                        && let Some((_, x)) = self.was.get(id)
                    {
                        self.exits.push((x, v));
                    }
                }
            }
            let moves = LaneMoves {
                entered,
                exits: &self.exits,
                ids: self.split.lane_ids(l),
                left: self.split.lane_exit_ids(l),
            };
            match lanes.get_mut(l) {
                Some(obs) => a.push_lane(&frame, obs, &moves)?,
                None => a.push_lane(&frame, &mut Discard, &moves)?,
            }
        }
        self.sums.push(&row);
        road.step(&row);
        self.first_step.get_or_insert(step);
        self.last_step = Some(step);
        let changes = if after {
            let (mut left, mut right) = (0u64, 0u64);
            // A vehicle keeps its identity across a lane change; entrants
            // have none before, and a leaver counts in the road lane it
            // left from (the run changes lanes before it moves).
            let now = (0..n).map(|i| (self.split_id(f, i), f.lanes[i]));
            let gone = f.exit_ids.iter().copied().zip(f.exit_lanes.iter().copied());
            for (id, b) in now.chain(gone) {
                if let Some((a, _)) = self.was.get(id) {
                    left += u64::from(b > a);
                    right += u64::from(b < a);
                }
            }
            let c = &mut self.changes;
            c.total += left + right;
            c.to_left += left;
            c.to_right += right;
            c.steps += 1;
            c.vehicle_steps += n as u64;
            Some(StepChanges {
                step,
                to_left: left,
                to_right: right,
            })
        } else {
            None
        };
        self.remember(f, true)?;
        Ok(changes)
    }

    /// The identity of vehicle `i` of `f`: carried on an open road, its
    /// index on a ring.
    fn split_id(&self, f: &Frame, i: usize) -> u64 {
        f.ids.get(i).copied().unwrap_or(i as u64)
    }

    /// Keeps the step, each vehicle's road lane and cell by identity and
    /// each road lane's next identity of `f`, for the state after it;
    /// `split` when `f` is the state [`LaneSplit::split`] took last, whose
    /// positions it holds.
    fn remember(&mut self, f: &Frame, split: bool) -> Result<(), FrameError> {
        self.before = Some(f.step);
        let x: &[u32] = if split && f.vehicles() == self.split.x.len() {
            &self.split.x
        } else if f.has_lanes() {
            f.lane_positions_into(&mut self.x)?;
            &self.x
        } else {
            // No vehicles, or a state without road lanes: all in road lane 0.
            self.x.clear();
            self.x.resize(f.vehicles(), 0);
            &self.x
        };
        let lane = |i: usize| f.lanes.get(i).copied().unwrap_or(0);
        if f.ids.is_empty() {
            // A ring: identities are the indices 0..N.
            let list = self.was.by_index.get_or_insert_with(Vec::new);
            list.clear();
            list.extend(x.iter().enumerate().map(|(i, &x)| (lane(i), x)));
        } else {
            self.was.by_index = None;
            self.was.by_id.clear();
            for (i, &x) in x.iter().enumerate() {
                let id = f.ids.get(i).copied().unwrap_or(i as u64);
                self.was.by_id.insert(id, (lane(i), x));
            }
        }
        self.next_ids_before.clear();
        self.next_ids_before.extend_from_slice(f.lane_next_ids);
        Ok(())
    }

    /// Ends the analysis.
    pub fn finish<O: Observer>(self, lanes: &mut [O]) -> RoadResult {
        let results: Vec<AnalysisResult> = self
            .lanes
            .into_iter()
            .enumerate()
            .map(|(l, a)| match lanes.get_mut(l) {
                Some(obs) => a.finish(obs),
                None => a.finish(&mut Discard),
            })
            .collect();
        let (cells, vehicles, open) = self
            .ring
            .map_or((0, 0, false), |(k, n, open)| (k, n as u64, open));
        let mut hist = JointHistogram::new(cells.max(1));
        for r in &results {
            if r.hist.cap() == hist.cap() {
                hist.merge(&r.hist);
            }
        }
        let global = self.sums.averages();
        let road_cells = f64::from(cells) * results.len() as f64;
        let (vehicles, vehicles_range) = if open {
            let range = if self.vehicles_range.0 > self.vehicles_range.1 {
                (0, 0)
            } else {
                self.vehicles_range
            };
            ((global.means.density * road_cells).round() as u64, range)
        } else {
            (vehicles, (vehicles, vehicles))
        };
        let road = AnalysisResult {
            cells,
            vehicles,
            open,
            vehicles_range,
            entered: results.iter().map(|r| r.entered).sum(),
            left: results.iter().map(|r| r.left).sum(),
            steps_seen: self.first_step.zip(self.last_step),
            global,
            hist,
            order: None,
            spacetime: None,
            spacetime_bins: (1, 1),
            jams: None,
        };
        RoadResult {
            road,
            lanes: results,
            changes: self.changes,
        }
    }
}

/// The lane-change object of `summary.json`.
fn changes_json(lanes: &RoadLanes, cells: u32, cell_metres: f64) -> Value {
    let c = &lanes.changes;
    json!({
        "total": c.total,
        "per_step": lanes.per_step(),
        "per_vehicle": lanes.per_vehicle(),
        "per_km_h": lanes.per_km_h(cells, cell_metres),
        "to_left": c.to_left,
        "to_right": c.to_right,
        "steps": c.steps,
    })
}

/// Analyses a recording of `road_lanes` road lanes (called by
/// [`crate::report::analyse`]): with `out`, the whole road's files in
/// `out` (`summary.json`, `series.csv`, `lane_changes.csv`, the
/// histograms) and each road lane's in `out/lane-L/` (as a single-lane
/// recording's, but jams).
pub(crate) fn analyse_road(
    path: &Path,
    opts: &RunOptions,
    out: Option<&Path>,
    (records, run): (MetadataRecords, RunInfo),
    aopts: AnalysisOptions,
    road_lanes: u32,
) -> Result<RunReport, AnalyseError> {
    let window = (aopts.from, aopts.to);
    let r = road_lanes as usize;
    let mut analysis = RoadAnalysis::new(aopts, road_lanes);
    let lane_opts = opts.clone();
    let road_opts = RunOptions {
        order: None,
        detectors: Vec::new(),
        spacetime: None,
        jams: None,
        ..opts.clone()
    };
    let (stream, result) = match out {
        Some(dir) => {
            let mut road = CsvObserver::create(dir, &road_opts)?;
            let mut lanes = (0..r)
                .map(|l| CsvObserver::create(&dir.join(lane_dir(l)), &lane_opts))
                .collect::<Result<Vec<_>, _>>()?;
            let changes_path = dir.join("lane_changes.csv");
            let mut changes = AtomicFile::create(&changes_path).map_err(out_err(&changes_path))?;
            writeln!(changes, "step,lane_changes,to_left,to_right")
                .map_err(out_err(&changes_path))?;
            let mut failed = None;
            let stream = run_road(path, &mut analysis, &mut road, &mut lanes, opts, |c| {
                if failed.is_none()
                    && let Err(e) = writeln!(
                        changes,
                        "{},{},{},{}",
                        c.step,
                        c.to_left + c.to_right,
                        c.to_left,
                        c.to_right
                    )
                {
                    failed = Some(e);
                }
            })?;
            if let Some(e) = failed {
                return Err(out_err(&changes_path)(e));
            }
            let result = analysis.finish(&mut lanes);
            road.commit(dir)?;
            for (l, obs) in lanes.into_iter().enumerate() {
                obs.commit(&dir.join(lane_dir(l)))?;
            }
            changes.commit().map_err(out_err(&changes_path))?;
            (stream, result)
        }
        None => {
            let mut none: [Discard; 0] = [];
            let stream = run_road(path, &mut analysis, &mut Discard, &mut none, opts, |_| {})?;
            (stream, analysis.finish(&mut none))
        }
    };
    let lanes = result.road_lanes();
    let cell_m = run.cell_metres();
    let mut summary = summary_json(
        path,
        &records,
        &run,
        window,
        &stream,
        &result.road,
        opts.time_class,
    );
    let obj = summary.as_object_mut().expect("an object");
    // The keys of `tca run --lanes`'s summary, and the lane usage.
    obj.insert("lanes".into(), json!(road_lanes));
    obj.insert(
        "road_cells".into(),
        json!(u64::from(result.road.cells) * u64::from(road_lanes)),
    );
    obj.insert("lane_densities".into(), json!(lanes.densities));
    obj.insert("lane_flows".into(), json!(lanes.flows));
    obj.insert("lane_mean_speeds".into(), json!(lanes.mean_speeds));
    obj.insert("lane_usage".into(), json!(lanes.usage()));
    obj.insert(
        "lane_flows_vph".into(),
        json!(
            lanes
                .flows
                .iter()
                .map(|q| q * SECONDS_PER_HOUR)
                .collect::<Vec<_>>()
        ),
    );
    obj.insert(
        "lane_changes".into(),
        changes_json(&lanes, result.road.cells, cell_m),
    );
    if let (Some(inflows), Some(outflows)) = (&lanes.inflows, &lanes.outflows) {
        // The whole road's rates per road lane on average, as its density
        // and as `tca sweep --lanes` gives them.
        let (road, r) = (&result.road, f64::from(road_lanes));
        let mean = |n: u64| ratio(n, road.global.means.steps) / r;
        if let Some(o) = obj.get_mut("open_road").and_then(Value::as_object_mut) {
            o.insert("inflow".into(), json!(mean(road.entered)));
            o.insert("outflow".into(), json!(mean(road.left)));
        }
        obj.insert("lane_inflows".into(), json!(inflows));
        obj.insert("lane_outflows".into(), json!(outflows));
    }
    let usage = lanes.usage();
    let mut lane_reports = Vec::with_capacity(r);
    for (l, lr) in result.lanes.iter().enumerate() {
        let mut s = summary_json(path, &records, &run, window, &stream, lr, opts.time_class);
        let o = s.as_object_mut().expect("an object");
        o.insert("road_lane".into(), json!(l));
        o.insert("lanes".into(), json!(road_lanes));
        o.insert("vehicles_min".into(), json!(lr.vehicles_range.0));
        o.insert("vehicles_max".into(), json!(lr.vehicles_range.1));
        o.insert("lane_usage".into(), json!(usage[l]));
        lane_reports.push(RunReport {
            path: path.to_path_buf(),
            run: run.clone(),
            metadata: records.clone(),
            window,
            stream,
            result: lr.clone(),
            summary: s,
            lanes: None,
        });
    }
    let report = RunReport {
        path: path.to_path_buf(),
        run,
        metadata: records,
        window,
        stream,
        result: result.road,
        summary,
        lanes: Some(lanes),
    };
    if let Some(dir) = out {
        write_outputs_of(dir, &report, &road_opts, " of the road")?;
        for (l, rep) in lane_reports.iter().enumerate() {
            let of = format!(" of road lane {l}");
            write_outputs_of(&dir.join(lane_dir(l)), rep, &lane_opts, &of)?;
        }
    }
    Ok(report)
}

/// The streaming pass of a multi-lane recording.
fn run_road<O: Observer>(
    path: &Path,
    analysis: &mut RoadAnalysis,
    road: &mut impl Observer,
    lanes: &mut [O],
    opts: &RunOptions,
    mut changes: impl FnMut(&StepChanges),
) -> Result<StreamStats, AnalyseError> {
    let to = analysis.to;
    let from = analysis.window_start();
    let consume = |state: &tca_schema::State| {
        if analysis.past_window(state.step) {
            return Ok(Flow::Stop);
        }
        if let Some(c) = analysis.push(&Frame::from_state(state), road, lanes)? {
            changes(&c);
        }
        Ok(Flow::Continue)
    };
    let stats = report::stream_window(path, from, to, opts.pipeline, consume)?;
    if analysis.first_step.is_none() {
        return Err(AnalyseError::WindowNotReached {
            path: path.to_path_buf(),
            from: analysis.from,
            to,
            last: stats.last_step.unwrap_or(0),
            truncated: stats.truncated,
        });
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state<'a>(
        step: u64,
        first: u32,
        gaps: &'a [u32],
        speeds: &'a [u8],
        lanes: &'a [u8],
    ) -> Frame<'a> {
        Frame {
            step,
            cells: 10,
            first_position: first,
            gaps,
            speeds,
            lanes,
            ..Frame::default()
        }
    }

    /// Vehicles 0..4 at cells 2, 7, 3, 9, 2 in road lanes 0, 0, 1, 1, 1
    /// (identity order): gaps 4, 5, 5, 2 (the last closes after two turns).
    #[test]
    fn a_state_splits_into_its_road_lanes_in_driving_order() {
        let mut s = LaneSplit::new(2);
        let f = state(3, 2, &[4, 5, 5, 2, 9], &[1, 2, 3, 4, 5], &[0, 0, 1, 1, 1]);
        let mut x = Vec::new();
        let sum = f.lane_positions_into(&mut x).unwrap();
        assert_eq!(x, [2, 7, 3, 9, 2]);
        assert_eq!((sum + 5) % 10, 0);
        s.split(&f).unwrap();
        let l0 = s.lane(0);
        assert_eq!(
            (l0.first_position, l0.gaps, l0.speeds),
            (2, &[4u32, 4][..], &[1u8, 2][..])
        );
        l0.validate().unwrap();
        // Road lane 1 from cell 0 up: 2 (v 5), 3 (v 3), 9 (v 4).
        let l1 = s.lane(1);
        assert_eq!(
            (l1.first_position, l1.gaps, l1.speeds),
            (2, &[0u32, 5, 2][..], &[5u8, 3, 4][..])
        );
        l1.validate().unwrap();
        // A road lane the recording lacks, and two vehicles in one cell.
        let mut s1 = LaneSplit::new(1);
        assert!(matches!(
            s1.split(&f),
            Err(FrameError::RoadLane {
                index: 2,
                lane: 1,
                ..
            })
        ));
        let g = state(3, 2, &[4, 5, 5, 2, 9], &[1, 2, 3, 4, 5], &[0, 0, 1, 1, 0]);
        assert!(matches!(
            s.split(&g),
            Err(FrameError::SharedCell {
                lane: 0,
                cell: 2,
                ..
            })
        ));
        let h = state(3, 2, &[4, 5, 5, 2, 9], &[1, 2, 3, 4, 5], &[]);
        assert!(matches!(s.split(&h), Err(FrameError::MissingLanes { .. })));
    }

    /// Lane changes are counted against the state before, the one before
    /// the window included; the whole road's averages are over R K cells.
    #[test]
    fn lane_changes_and_the_whole_road() {
        let opts = AnalysisOptions {
            from: 1,
            to: Some(2),
            spacetime: None,
            order: None,
            ..AnalysisOptions::default()
        };
        let mut a = RoadAnalysis::new(opts, 2);
        assert_eq!(a.window_start(), 0);
        let mut none: [Discard; 0] = [];
        // Two vehicles at cells 0 and 5, then 1 and 5, then 2 and 6.
        let s0 = state(0, 0, &[4, 4], &[0, 0], &[0, 0]);
        let s1 = state(1, 1, &[3, 5], &[1, 0], &[1, 0]);
        let s2 = state(2, 2, &[3, 5], &[1, 1], &[1, 1]);
        assert_eq!(a.push(&s0, &mut Discard, &mut none).unwrap(), None);
        let c1 = a.push(&s1, &mut Discard, &mut none).unwrap().unwrap();
        assert_eq!((c1.to_left, c1.to_right), (1, 0));
        let c2 = a.push(&s2, &mut Discard, &mut none).unwrap().unwrap();
        assert_eq!((c2.to_left, c2.to_right), (1, 0));
        assert!(a.past_window(3));
        let r = a.finish(&mut none);
        let lanes = r.road_lanes();
        assert_eq!(lanes.changes.total, 2);
        assert_eq!(lanes.per_step(), 1.0);
        assert_eq!(lanes.per_vehicle(), 0.5);
        // Whole road: 2 vehicles on 20 cells, speeds 1 then 2 in all.
        assert_eq!(r.road.global.means.density, 0.1);
        assert_eq!(r.road.global.means.flow, 3.0 / 40.0);
        // Road lane 0: 1 vehicle then none; road lane 1: 1 then 2.
        assert_eq!(lanes.densities, [0.05, 0.15]);
        let usage = lanes.usage();
        assert!((usage[0] - 0.25).abs() < 1e-15 && (usage[1] - 0.75).abs() < 1e-15);
        assert_eq!(lanes.flows, [0.0, 0.15]);
        assert_eq!(r.road.hist.total(), 4);
        assert_eq!(r.lanes[0].vehicles_range, (0, 1));
    }

    /// An open road of two road lanes on 10 cells: at step 0 road lane 0
    /// holds vehicles 1 and 0 at cells 3 and 6, road lane 1 vehicle 2^48 at
    /// cell 4; at step 1 vehicle 0 has left road lane 0 from cell 6,
    /// vehicle 2 entered it, vehicle 1 is at 5 and vehicle 2^48 at 5 beside
    /// it. Each road lane's front vehicle has the cells up to the end ahead.
    #[test]
    fn an_open_road_splits_with_its_entrants_and_leavers() {
        const L1: u64 = 1 << 48;
        let s0 = Frame {
            step: 0,
            cells: 10,
            first_position: 3,
            gaps: &[2, 7, 8],
            speeds: &[1, 2, 1],
            open: true,
            lanes: &[0, 0, 1],
            ids: &[1, 0, L1],
            lane_next_ids: &[2, L1 + 1],
            ..Frame::default()
        };
        let s1 = Frame {
            step: 1,
            first_position: 0,
            gaps: &[4, 9, 4],
            speeds: &[1, 2, 1],
            ids: &[2, 1, L1],
            lane_next_ids: &[3, L1 + 1],
            exit_speeds: &[4],
            exit_lanes: &[0],
            exit_ids: &[0],
            ..s0
        };
        s0.validate().unwrap();
        s1.validate().unwrap();
        let mut split = LaneSplit::new(2);
        split.split(&s1).unwrap();
        let l0 = split.lane(0);
        assert_eq!(
            (l0.first_position, l0.gaps, l0.speeds, l0.exit_speeds),
            (0, &[4u32, 4][..], &[1u8, 2][..], &[4u8][..])
        );
        l0.validate().unwrap();
        assert_eq!(split.lane_ids(0), [2, 1]);
        let l1 = split.lane(1);
        assert_eq!((l1.first_position, l1.gaps), (5, &[4u32][..]));
        assert!(l1.exit_speeds.is_empty());
        let opts = AnalysisOptions {
            spacetime: None,
            order: None,
            ..AnalysisOptions::default()
        };
        let mut a = RoadAnalysis::new(opts, 2);
        let mut none: [Discard; 0] = [];
        assert_eq!(a.push(&s0, &mut Discard, &mut none).unwrap(), None);
        let c = a.push(&s1, &mut Discard, &mut none).unwrap().unwrap();
        assert_eq!((c.to_left, c.to_right), (0, 0));
        let r = a.finish(&mut none);
        assert!(r.road.open);
        assert_eq!((r.lanes[0].entered, r.lanes[0].left), (1, 1));
        assert_eq!((r.lanes[1].entered, r.lanes[1].left), (0, 0));
        assert_eq!(
            (r.road.entered, r.road.left, r.road.vehicles_range),
            (1, 1, (3, 3))
        );
        let lanes = r.road_lanes();
        assert_eq!(lanes.inflows, Some(vec![0.5, 0.0]));
        assert_eq!(lanes.outflows, Some(vec![0.5, 0.0]));
        assert_eq!(lanes.densities, [0.2, 0.1]);
    }
}
