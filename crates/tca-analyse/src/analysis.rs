//! The measurements of one recording, fed one frame at a time: format- and
//! I/O-free, so the same code serves protobuf and JSON recordings and the
//! unit tests' hand-built frames.

use crate::detector::{DetectorRow, DetectorSpec, Detectors};
use crate::frame::{Frame, Positions};
use crate::hist::{HotCounts, JointHistogram};
use crate::jam::{JamOptions, JamResult, JamTracker};
use crate::order::{OrderOptions, OrderRow, OrderState};
use crate::spacetime::{Image, SpaceTime, SpaceTimeOptions};

use tca_sim::run::{BatchMeans, StandardErrors, TimeAverages};

/// Cells the order parameters accept whatever N (their bitmap is then at
/// most 8 MiB)...
pub const ORDER_CELLS_BASE: u64 = 1 << 26;
/// ...plus this many per vehicle, so their work per step stays O(N).
pub const ORDER_CELLS_PER_VEHICLE: u64 = 1024;

/// What to measure over which window.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisOptions {
    /// First step analysed (inclusive).
    pub from: u64,
    /// Last step analysed (inclusive); `None` for the end of the recording.
    pub to: Option<u64>,
    /// Cells `start .. start + len` (mod K) for the space-time diagram and
    /// the per-vehicle histograms; `None` for the whole ring. Global
    /// measurements always cover the whole ring.
    pub cells: Option<(u32, u32)>,
    /// Virtual loop detectors.
    pub detectors: Vec<DetectorSpec>,
    /// Detector aggregation period in steps (s).
    pub period: u64,
    /// The space-time diagram, if wanted.
    pub spacetime: Option<SpaceTimeOptions>,
    /// The order parameters, if wanted.
    pub order: Option<OrderOptions>,
    /// Maximum speed, for colour scales when the recording does not say.
    pub vmax: u8,
    /// Vehicle length L in cells: a recorded gap is the distance to the
    /// next position minus one, so the space gap is that minus L - 1.
    pub length: u32,
    /// Jam detection and tracking, if wanted.
    pub jams: Option<JamOptions>,
    /// Speeds as the flux, cells moved per vehicle and step between
    /// consecutive frames, instead of the recorded speeds: for
    /// random-sequential update (TASEP), where a vehicle may hop several
    /// times in a step and the recording keeps its last hop. Used on a ring
    /// when the frame before is the step before; needs the frame before the
    /// window, which [`Analysis::window_start`] includes.
    pub flux: bool,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            from: 0,
            to: None,
            cells: None,
            detectors: Vec::new(),
            period: 60,
            spacetime: Some(SpaceTimeOptions::default()),
            order: Some(OrderOptions::default()),
            vmax: 5,
            length: 1,
            jams: Some(JamOptions::default()),
            flux: false,
        }
    }
}

/// The global measurements of one step (whole ring): the simulator's own
/// [`tca_sim::Measurement`], so density, space-mean speed and flow of a
/// recorded step are computed by the same code as during the run (the
/// analyser reads steps as seconds: speeds in cells/s, flows in vehicles/s).
pub type StepRow = tca_sim::Measurement;

/// Receives the per-step and per-period rows as they are produced, so
/// time series go straight to their files and memory does not grow with
/// the number of steps.
pub trait Observer {
    /// The global measurements of a step.
    fn step(&mut self, row: &StepRow);
    /// The order parameters of a step.
    fn order(&mut self, row: &OrderRow);
    /// A detector period.
    fn detector(&mut self, row: &DetectorRow);
}

/// An observer that discards everything (batch mode, benchmarks).
#[derive(Debug, Clone, Copy, Default)]
pub struct Discard;

impl Observer for Discard {
    fn step(&mut self, _: &StepRow) {}
    fn order(&mut self, _: &OrderRow) {}
    fn detector(&mut self, _: &DetectorRow) {}
}

/// A frame that is not a valid ring configuration (by the schema's rules,
/// [`tca_schema::StateView::validate`]), or does not belong to the same
/// ring as the frames before it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Not a valid configuration of a ring or open road.
    #[error(transparent)]
    State(#[from] tca_schema::StateError),
    /// A ring frame among open-road frames, or the other way round.
    #[error("step {step}: {now} after earlier steps of {was}")]
    Boundary {
        /// Step.
        step: u64,
        /// What this frame is (`an open road` or `a ring`).
        now: &'static str,
        /// What the earlier frames were.
        was: &'static str,
    },
    /// K or N changed during the recording.
    #[error(
        "step {step}: ring of {cells} cells and {vehicles} vehicles, but earlier steps had {was_cells} and {was_vehicles}"
    )]
    Changed {
        /// Step.
        step: u64,
        /// K now.
        cells: u32,
        /// N now.
        vehicles: usize,
        /// K before.
        was_cells: u32,
        /// N before.
        was_vehicles: usize,
    },
    /// Steps out of order.
    #[error("step {step} after step {previous}: steps must increase")]
    Order {
        /// Step.
        step: u64,
        /// The previous step.
        previous: u64,
    },
    /// Options this recording cannot be analysed with (the order
    /// parameters of a ring too large for their bitmap).
    #[error("{0}")]
    Options(String),
    /// A `--cells` range or `--detector` the road does not hold: the
    /// request, not the recording, is at fault (bad usage).
    #[error("{0}")]
    OutOfRange(String),
    /// Road lanes in a state of a recording whose `tca.run` declares one
    /// road lane (or none).
    #[error(
        "step {step}: the state gives each vehicle a road lane, but the recording's tca.run declares a single lane"
    )]
    UnexpectedLanes {
        /// Step.
        step: u64,
    },
    /// A state without road lanes in a recording of several.
    #[error(
        "step {step}: a state of {vehicles} vehicles without road lanes, in a recording of {lanes} road lanes"
    )]
    MissingLanes {
        /// Step.
        step: u64,
        /// Vehicles of the state.
        vehicles: usize,
        /// Road lanes the recording declares.
        lanes: u32,
    },
    /// A vehicle in a road lane the recording does not have.
    #[error(
        "step {step}: vehicle {index} in road lane {lane}, but the recording has {lanes} road lanes"
    )]
    RoadLane {
        /// Step.
        step: u64,
        /// Vehicle (identity order).
        index: usize,
        /// Its road lane.
        lane: u8,
        /// Road lanes the recording declares.
        lanes: u32,
    },
    /// Two vehicles in one cell of a road lane.
    #[error("step {step}: vehicles {first} and {second} both in cell {cell} of road lane {lane}")]
    SharedCell {
        /// Step.
        step: u64,
        /// Road lane.
        lane: usize,
        /// Cell.
        cell: u32,
        /// One vehicle (identity order).
        first: usize,
        /// The other.
        second: usize,
    },
}

impl FrameError {
    /// [`FrameError::Order`] unless `step` comes after `previous`, the step
    /// of the frame before (`None`: there is none).
    pub(crate) fn check_order(step: u64, previous: Option<u64>) -> Result<(), FrameError> {
        match previous {
            Some(previous) if step <= previous => Err(FrameError::Order { step, previous }),
            _ => Ok(()),
        }
    }

    /// [`FrameError::Changed`]: the frame at `step` has K and N `now`, the
    /// frames before it `was`.
    pub(crate) fn changed(step: u64, now: (u32, usize), was: (u32, usize)) -> Self {
        FrameError::Changed {
            step,
            cells: now.0,
            vehicles: now.1,
            was_cells: was.0,
            was_vehicles: was.1,
        }
    }
}

/// Time averages of the global measurements over the window, computed the
/// same way as the simulator's in-process averages so the two agree:
/// quotients of exact integer totals, so that on an open road, where N
/// varies, speeds and the stopped fraction are averages over vehicle-steps.
///
/// The density is vehicle-steps / (K T) (constant on a closed ring), the
/// space-mean speed the sum of speeds / vehicle-steps in cells/s (on a
/// ring, the time average of the per-step v_s), the flow in vehicles/s,
/// the stopped fraction stopped vehicle-steps / vehicle-steps. Serialised
/// as one flat record, the [`TimeAverages`] (`means`) first.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GlobalAverages {
    /// The time averages and standard deviations.
    #[serde(flatten)]
    pub means: TimeAverages,
    /// Standard errors of `flow` and `mean_speed` from batch means.
    #[serde(default)]
    pub se: StandardErrors,
}

/// Exact totals of a window's global measurements, from which its
/// [`GlobalAverages`] follow.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Sums {
    steps: u64,
    v: f64,
    v2: f64,
    q2: f64,
    total_speed: u128,
    total_vehicles: u128,
    total_stopped: u128,
    cells: u64,
    density: f64,
    batches: BatchMeans,
}

impl Sums {
    pub(crate) fn push(&mut self, r: &StepRow) {
        let (v, q) = (r.mean_speed(), r.flow());
        self.steps += 1;
        self.v += v;
        self.v2 += v * v;
        self.q2 += q * q;
        self.total_speed += u128::from(r.sum_speed);
        self.total_vehicles += u128::from(r.vehicles);
        self.total_stopped += u128::from(r.stopped);
        self.batches.push(r.sum_speed, r.vehicles);
        self.cells = r.cells;
        self.density = r.density();
    }

    pub(crate) fn averages(&self) -> GlobalAverages {
        if self.steps == 0 {
            return GlobalAverages {
                means: TimeAverages::unmeasured(self.density),
                ..Default::default()
            };
        }
        let n = self.steps as f64;
        let std = |s: f64, s2: f64| ((s2 / n) - (s / n).powi(2)).max(0.0).sqrt();
        let totals = [self.total_speed, self.total_vehicles, self.total_stopped];
        let means = TimeAverages::of_totals(self.steps, self.cells, totals);
        GlobalAverages {
            means: TimeAverages {
                mean_speed_std: std(self.v, self.v2),
                flow_std: std(means.flow * n, self.q2),
                ..means
            },
            se: self.batches.standard_errors(self.cells),
        }
    }
}

/// Averages of the order parameters over the steps they were computed at.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OrderAverages {
    /// Steps averaged.
    pub steps: u64,
    /// Mean nearest-neighbour fraction.
    pub nearest_neighbour: f64,
    /// Mean inhomogeneity.
    pub inhomogeneity: f64,
    /// Mean density correlation G(d), d = 1..
    pub correlation: Vec<f64>,
}

/// Everything measured over the window of one recording.
#[derive(Debug, Clone)]
pub struct AnalysisResult {
    /// Ring size K.
    pub cells: u32,
    /// Vehicle count N (on an open road, the mean over the window, rounded).
    pub vehicles: u64,
    /// An open road rather than a ring.
    pub open: bool,
    /// Fewest and most vehicles in one step of the window (equal on a ring).
    pub vehicles_range: (u64, u64),
    /// Open road: vehicles that entered and that left in the steps of the
    /// window (entries are counted between consecutive frames).
    pub entered: u64,
    /// See [`AnalysisResult::entered`].
    pub left: u64,
    /// First and last step analysed (`None` if no frame fell in the window).
    pub steps_seen: Option<(u64, u64)>,
    /// Global averages.
    pub global: GlobalAverages,
    /// The joint (v, g_s) histogram over the window.
    pub hist: JointHistogram,
    /// Averages of the order parameters.
    pub order: Option<OrderAverages>,
    /// The space-time diagram.
    pub spacetime: Option<Image>,
    /// Cells per pixel column and steps per pixel row of the diagram.
    pub spacetime_bins: (u32, u64),
    /// The jams of the window.
    pub jams: Option<JamResult>,
}

/// What one road lane's frame of a road of several road lanes cannot tell
/// of itself ([`Analysis::push_lane`]): vehicles come into and go out of a
/// road lane sideways, so neither its order nor an identity counter follows
/// them.
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneMoves<'a> {
    /// Vehicles that entered the road lane at its entrance since the state
    /// before (0 when that state was not the step before).
    pub entered: u64,
    /// The road lane's leavers of the step: (cell before the step, speed),
    /// as the detectors count them.
    pub exits: &'a [(u32, u8)],
    /// Each vehicle's identity, in the frame's driving order (jams follow
    /// their members by it).
    pub ids: &'a [u64],
    /// The identities of the road lane's leavers of the step (open road):
    /// a jam's members that drove off the end are its outflow too.
    pub left: &'a [u64],
}

/// The running analysis of one recording.
#[derive(Debug)]
pub struct Analysis {
    opts: AnalysisOptions,
    ring: Option<(u32, usize, bool)>,
    vehicles_range: (u64, u64),
    /// Step and positions of the front vehicles of the frame before, which
    /// tell where the vehicles that left an open road came from.
    before: Option<u64>,
    front_before: Vec<u32>,
    next_id_before: u64,
    entered: u64,
    left: u64,
    exits: Vec<(u32, u8)>,
    last_step: Option<u64>,
    first_step: Option<u64>,
    pos: Positions,
    hist: JointHistogram,
    hot: HotCounts,
    sums: Sums,
    order: Option<OrderState>,
    order_sums: OrderAverages,
    detectors: Detectors,
    spacetime: Option<SpaceTime>,
    spacetime_bins: (u32, u64),
    jams: Option<JamTracker>,
    /// Flux mode: the step and cells of the vehicles of the frame before.
    prev_cells: Option<(u64, Vec<u32>)>,
    /// Space gaps of the frame for vehicles longer than one cell (the
    /// recorded gaps minus L - 1); unused for one-cell vehicles.
    space_gaps: Vec<u32>,
    /// One road lane of a multi-lane road ([`Analysis::road_lane`]): N may
    /// change from step to step as vehicles change road lane.
    road_lane: bool,
}

impl Analysis {
    /// A new analysis.
    pub fn new(opts: AnalysisOptions) -> Self {
        let jams = opts.jams.map(JamTracker::new);
        let detectors = Detectors::new(opts.detectors.clone(), opts.period, opts.from);
        let order = opts.order.map(OrderState::new);
        Self {
            opts,
            ring: None,
            vehicles_range: (u64::MAX, 0),
            before: None,
            front_before: Vec::new(),
            next_id_before: 0,
            entered: 0,
            left: 0,
            exits: Vec::new(),
            last_step: None,
            first_step: None,
            pos: Positions::default(),
            hist: JointHistogram::new(1),
            hot: HotCounts::default(),
            sums: Sums::default(),
            order,
            order_sums: OrderAverages::default(),
            detectors,
            spacetime: None,
            spacetime_bins: (1, 1),
            jams,
            prev_cells: None,
            space_gaps: Vec::new(),
            road_lane: false,
        }
    }

    /// The analysis of one road lane of a road of several, fed the road
    /// lane's vehicles in driving order as a single-lane frame with
    /// [`Analysis::push_lane`]: its N may change from step to step as
    /// vehicles change road lane, and its vehicle count is the mean over
    /// the window, rounded.
    pub fn road_lane(opts: AnalysisOptions) -> Self {
        let mut a = Self::new(AnalysisOptions {
            flux: false,
            ..opts
        });
        a.road_lane = true;
        a
    }

    /// The first step to stream: the window's, or the one before it when
    /// speeds come from the flux.
    pub fn window_start(&self) -> u64 {
        if self.opts.flux {
            self.opts.from.saturating_sub(1)
        } else {
            self.opts.from
        }
    }

    /// Flux mode: remembers the cells of `f`'s vehicles and returns the
    /// cells moved and the vehicles that did not move since the frame
    /// before, if that is the step before on the same ring.
    fn flux(&mut self, f: &Frame) -> Option<(u64, u64)> {
        if !self.opts.flux || f.open || f.cells == 0 || f.gaps.len() != f.speeds.len() {
            self.prev_cells = None;
            return None;
        }
        let k = u64::from(f.cells);
        let (prev_step, mut prev) = self.prev_cells.take().unwrap_or((u64::MAX, Vec::new()));
        let consecutive = prev_step.checked_add(1) == Some(f.step) && prev.len() == f.gaps.len();
        let (mut moved, mut still) = (0u64, 0u64);
        let mut x = u64::from(f.first_position);
        for (i, &g) in f.gaps.iter().enumerate() {
            let c = (x % k) as u32;
            if consecutive {
                // A vehicle never laps its leader, so it moved less than K.
                let d = (u64::from(c) + k - u64::from(prev[i])) % k;
                moved += d;
                still += u64::from(d == 0);
                prev[i] = c;
            } else if i < prev.len() {
                prev[i] = c;
            } else {
                prev.push(c);
            }
            x += u64::from(g) + 1;
        }
        prev.truncate(f.gaps.len());
        self.prev_cells = Some((f.step, prev));
        consecutive.then_some((moved, still))
    }

    /// The window: first step and last step (inclusive, `None` = to the end).
    pub fn window(&self) -> (u64, Option<u64>) {
        (self.opts.from, self.opts.to)
    }

    /// Whether a step lies in the window.
    pub fn in_window(&self, step: u64) -> bool {
        step >= self.opts.from && self.opts.to.is_none_or(|to| step <= to)
    }

    /// Whether every later step lies past the window (the reader may stop).
    pub fn past_window(&self, step: u64) -> bool {
        self.opts.to.is_some_and(|to| step > to)
    }

    fn first_frame(&mut self, f: &Frame) -> Result<(), FrameError> {
        let k = f.cells;
        // The order parameters walk an occupancy bitmap of K cells each
        // step: on a huge ring of few vehicles (a declared K of 4e9 with 60
        // vehicles) that is gigabytes and seconds per step for nothing.
        let max_cells = ORDER_CELLS_BASE + ORDER_CELLS_PER_VEHICLE * f.vehicles() as u64;
        if self.order.is_some() && u64::from(k) > max_cells {
            return Err(FrameError::Options(format!(
                "a ring of {k} cells with {} vehicles: the order parameters need a {k}-cell bitmap per step, more than the limit of {ORDER_CELLS_BASE} + {ORDER_CELLS_PER_VEHICLE} N = {max_cells} cells; use --no-order",
                f.vehicles()
            )));
        }
        self.hist = JointHistogram::new(k);
        self.detectors
            .check(k, f.open)
            .map_err(FrameError::OutOfRange)?;
        let (c0, len) = self.opts.cells.unwrap_or((0, k));
        if c0 >= k || len == 0 || len > k {
            let road = if f.open { "open road" } else { "ring" };
            return Err(FrameError::OutOfRange(format!(
                "cell range {c0}+{len} does not fit the {road} of {k} cells"
            )));
        }
        if f.open && u64::from(c0) + u64::from(len) > u64::from(k) {
            return Err(FrameError::OutOfRange(format!(
                "cell range {c0}+{len} runs past the end of the open road of {k} cells"
            )));
        }
        if let Some(st) = self.opts.spacetime {
            let steps = self
                .opts
                .to
                .map(|to| to + 1 - self.opts.from.max(f.step).min(to + 1));
            let s = SpaceTime::new(st, c0, len, f.step, steps, self.opts.vmax);
            self.spacetime_bins = s.bins();
            self.spacetime = Some(s);
        }
        Ok(())
    }

    /// Adds one frame; frames outside the window are ignored. Frames must
    /// come in increasing step order, all of the same ring.
    pub fn push(&mut self, f: &Frame, obs: &mut impl Observer) -> Result<(), FrameError> {
        self.push_frame(f, obs, None)
    }

    /// Adds one road lane's frame of a road of several road lanes
    /// ([`Analysis::road_lane`]): as [`Analysis::push`], but what the frame
    /// cannot tell of itself, the entrants, the leavers' cells and the
    /// vehicles' identities, comes from `moves`. The frame's `next_id` is
    /// not read.
    pub fn push_lane(
        &mut self,
        f: &Frame,
        obs: &mut impl Observer,
        moves: &LaneMoves,
    ) -> Result<(), FrameError> {
        self.push_frame(f, obs, Some(moves))
    }

    fn push_frame(
        &mut self,
        f: &Frame,
        obs: &mut impl Observer,
        moves: Option<&LaneMoves>,
    ) -> Result<(), FrameError> {
        if !self.in_window(f.step) {
            self.remember_front(f);
            self.flux(f);
            return Ok(());
        }
        let (step, k, n) = (f.step, f.cells, f.vehicles());
        // The constant-time checks now; the extent once the loop below has
        // summed the gaps.
        f.validate_counts()?;
        if f.has_lanes() {
            return Err(FrameError::UnexpectedLanes { step });
        }
        FrameError::check_order(step, self.last_step)?;
        let what = |open: bool| if open { "an open road" } else { "a ring" };
        match self.ring {
            None => {
                self.first_frame(f)?;
                self.ring = Some((k, n, f.open));
                self.first_step = Some(step);
            }
            Some((_, _, was_open)) if was_open != f.open => {
                return Err(FrameError::Boundary {
                    step,
                    now: what(f.open),
                    was: what(was_open),
                });
            }
            // N varies on an open road, K never.
            Some((was_cells, was_vehicles, open))
                if was_cells != k || (!open && !self.road_lane && was_vehicles != n) =>
            {
                return Err(FrameError::changed(step, (k, n), (was_cells, was_vehicles)));
            }
            Some(_) => {}
        }
        self.last_step = Some(step);
        let range = &mut self.vehicles_range;
        *range = (range.0.min(n as u64), range.1.max(n as u64));
        // Where the leavers came from: the front of the frame just before.
        self.exits.clear();
        self.left += f.exit_speeds.len() as u64;
        if let Some(m) = moves {
            self.entered += m.entered;
            self.exits.extend_from_slice(m.exits);
        } else if self.before == Some(step.wrapping_sub(1)) {
            self.entered += f.next_id.saturating_sub(self.next_id_before);
            let tail = &self.front_before;
            for (j, &v) in f.exit_speeds.iter().enumerate().take(tail.len()) {
                self.exits.push((tail[tail.len() - 1 - j], v));
            }
        }
        self.remember_front(f);

        // A separate pass for the largest speed is one vectorised byte scan;
        // it lets the main loop index the histogram without a check.
        let max_speed = f.speeds.iter().copied().max().unwrap_or(0);
        self.hist.reserve_speed(max_speed);
        self.pos.cells = k;
        self.pos.first = f.first_position;
        self.pos.open = f.open;
        self.pos.unwrapped.resize(n, 0);

        let (mut sum_v, mut stopped, mut adjacent) = (0u64, 0u64, 0u64);
        // Bumper to bumper: no empty cell to the leader's rear.
        let touching = self.opts.length.max(1) - 1;
        let mut x = u64::from(f.first_position);
        // Positions and global sums in one pass; the histogram in a second
        // one, whose increments would otherwise stall this loop.
        for ((o, &g), &v) in self.pos.unwrapped.iter_mut().zip(f.gaps).zip(f.speeds) {
            *o = x as u32;
            x += u64::from(g) + 1;
            sum_v += u64::from(v);
            stopped += u64::from(v == 0);
            adjacent += u64::from(g == touching);
        }
        let space: &[u32] = if touching == 0 {
            f.gaps
        } else {
            self.space_gaps.clear();
            self.space_gaps
                .extend(f.gaps.iter().map(|&g| g.saturating_sub(touching)));
            &self.space_gaps
        };
        // The front vehicle of an open road has no leader: its gap only
        // reaches the road's end, so it stays out of the (v, g_s) table.
        let led = if f.open { n.saturating_sub(1) } else { n };
        let (gaps, speeds) = (&space[..led], &f.speeds[..led]);
        match self.opts.cells {
            None => self.hot.add_frame(gaps, speeds, &mut self.hist, |_| true),
            Some((c0, len)) => {
                let (kk, unwrapped) = (u64::from(k), &self.pos.unwrapped);
                let inside = |i: usize| {
                    let u = u64::from(unwrapped[i]);
                    let c = if u >= kk { u - kk } else { u };
                    (c + kk - u64::from(c0)) % kk < u64::from(len)
                };
                self.hot.add_frame(gaps, speeds, &mut self.hist, inside);
            }
        }
        // x = first + sum(g) + n.
        f.validate_extent(x - u64::from(f.first_position) - n as u64)?;
        if f.open {
            // A front vehicle at the last cell has no neighbour pair.
            adjacent -= u64::from(f.gaps.last() == Some(&touching));
        }

        if let Some(jams) = &mut self.jams {
            jams.push(
                step,
                (k, f.first_position, f.open, f.next_id),
                (f.gaps, touching),
                f.speeds,
                moves.map(|m| (m.ids, m.left)),
            );
        }
        if let Some((moved, still)) = self.flux(f) {
            sum_v = moved;
            stopped = still;
        }
        let row = StepRow {
            step,
            vehicles: n as u64,
            cells: u64::from(k),
            sum_speed: sum_v,
            stopped,
        };
        self.sums.push(&row);
        obs.step(&row);

        if let Some(order) = &mut self.order {
            let every = order.options().every.max(1);
            if (step - self.first_step.unwrap_or(step)).is_multiple_of(every) {
                order.compute(step, &self.pos, adjacent);
                let r = &order.row;
                let s = &mut self.order_sums;
                s.steps += 1;
                s.nearest_neighbour += r.nearest_neighbour;
                s.inhomogeneity += r.inhomogeneity;
                s.correlation.resize(r.correlation.len(), 0.0);
                for (a, b) in s.correlation.iter_mut().zip(&r.correlation) {
                    *a += b;
                }
                obs.order(r);
            }
        }
        if !self.detectors.is_empty() {
            self.detectors
                .observe(step, &self.pos, f.speeds, max_speed, &self.exits, |r| {
                    obs.detector(r)
                });
        }
        if let Some(st) = &mut self.spacetime {
            st.observe(step, &self.pos, f.speeds);
        }
        Ok(())
    }

    /// Keeps the step and the front positions of `f` (a few vehicles: on a
    /// single lane at most one leaves per step), for the leavers of the
    /// next frame.
    fn remember_front(&mut self, f: &Frame) {
        const KEPT: usize = 8;
        self.before = None;
        self.front_before.clear();
        if !f.open || f.gaps.len() != f.speeds.len() {
            return;
        }
        let n = f.gaps.len();
        let skip = n.saturating_sub(KEPT);
        let mut x = u64::from(f.first_position);
        // Only the tail is kept, but positions need the gaps before it.
        for (i, &g) in f.gaps.iter().enumerate() {
            if i >= skip {
                self.front_before.push(x.min(u64::from(u32::MAX)) as u32);
            }
            x += u64::from(g) + 1;
        }
        self.before = Some(f.step);
        self.next_id_before = f.next_id;
    }

    /// Ends the analysis: flushes the last detector period and returns the results.
    pub fn finish(mut self, obs: &mut impl Observer) -> AnalysisResult {
        self.hot.flush_into(&mut self.hist);
        self.detectors.finish(|r| obs.detector(r));
        let (cells, mut vehicles, open) = self
            .ring
            .map_or((0, 0, false), |(k, n, open)| (k, n as u64, open));
        let global = self.sums.averages();
        if open || self.road_lane {
            vehicles = (global.means.density * f64::from(cells)).round() as u64;
        }
        let vehicles_range = if self.vehicles_range.0 > self.vehicles_range.1 {
            (0, 0)
        } else {
            self.vehicles_range
        };
        let order = self.order.as_ref().map(|_| {
            let mut o = self.order_sums.clone();
            if o.steps > 0 {
                let n = o.steps as f64;
                o.nearest_neighbour /= n;
                o.inhomogeneity /= n;
                o.correlation.iter_mut().for_each(|c| *c /= n);
            }
            o
        });
        AnalysisResult {
            cells,
            vehicles,
            open,
            vehicles_range,
            entered: self.entered,
            left: self.left,
            steps_seen: self.first_step.zip(self.last_step),
            global,
            hist: self.hist,
            order,
            spacetime: self.spacetime.map(SpaceTime::finish),
            spacetime_bins: self.spacetime_bins,
            jams: self.jams.map(JamTracker::finish),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Collect {
        steps: Vec<StepRow>,
        order: Vec<OrderRow>,
        detectors: Vec<DetectorRow>,
    }

    impl Observer for Collect {
        fn step(&mut self, r: &StepRow) {
            self.steps.push(*r);
        }
        fn order(&mut self, r: &OrderRow) {
            self.order.push(r.clone());
        }
        fn detector(&mut self, r: &DetectorRow) {
            self.detectors.push(r.clone());
        }
    }

    fn frame<'a>(
        step: u64,
        cells: u32,
        first: u32,
        gaps: &'a [u32],
        speeds: &'a [u8],
    ) -> Frame<'a> {
        Frame {
            step,
            cells,
            first_position: first,
            gaps,
            speeds,
            ..Frame::default()
        }
    }

    #[test]
    fn global_measurements_and_window() {
        let mut a = Analysis::new(AnalysisOptions {
            from: 1,
            to: Some(2),
            ..Default::default()
        });
        let mut obs = Collect::default();
        // K = 10, N = 3. Step 0 is outside the window.
        a.push(&frame(0, 10, 0, &[2, 2, 3], &[5, 5, 5]), &mut obs)
            .unwrap();
        a.push(&frame(1, 10, 1, &[0, 4, 3], &[0, 2, 4]), &mut obs)
            .unwrap();
        a.push(&frame(2, 10, 9, &[1, 2, 4], &[1, 1, 1]), &mut obs)
            .unwrap();
        assert!(a.past_window(3));
        let r = a.finish(&mut obs);
        assert_eq!(obs.steps.len(), 2);
        assert_eq!(obs.steps[0].sum_speed, 6);
        assert_eq!(obs.steps[0].stopped, 1);
        assert_eq!(r.steps_seen, Some((1, 2)));
        let g = r.global;
        assert_eq!(g.means.steps, 2);
        assert_eq!(g.means.density, 0.3);
        // v_s: 2 then 1; q: 0.6 then 0.3.
        assert_eq!(g.means.mean_speed, 1.5);
        assert_eq!(g.means.mean_speed_std, 0.5);
        assert!((g.means.flow - 0.45).abs() < 1e-15);
        assert!((g.means.flow_std - 0.15).abs() < 1e-12);
        assert!((g.means.stopped_fraction - 1.0 / 6.0).abs() < 1e-15);
        // Histograms over the window only: speeds 0 2 4 1 1 1.
        assert_eq!(r.hist.speed_counts(), vec![1, 3, 1, 0, 1]);
        assert_eq!(r.hist.gap_counts(), vec![1, 1, 1, 1, 2]);
        // Order parameters: step 1 has one vehicle with g_s = 0.
        assert_eq!(obs.order[0].nearest_neighbour, 0.1);
        assert_eq!(r.order.unwrap().steps, 2);
        // Space-time diagram: two rows, one pixel per cell.
        let img = r.spacetime.unwrap();
        assert_eq!((img.width, img.height), (10, 2));
        // Step 2: vehicles at 9, 1, 4 (first at 9, gaps 1 and 2).
        let row2 = &img.rgb[30..];
        let dark: Vec<usize> = (0..10).filter(|&c| row2[3 * c] != 255).collect();
        assert_eq!(dark, vec![1, 4, 9]);
    }

    #[test]
    fn cell_range_limits_histograms_not_globals() {
        let opts = AnalysisOptions {
            cells: Some((8, 4)),
            spacetime: None,
            ..Default::default()
        };
        let mut a = Analysis::new(opts);
        let mut obs = Collect::default();
        // Vehicles at 9 (v 1, g 0), 0 (v 2, g 4), 5 (v 3, g 3).
        a.push(&frame(0, 10, 9, &[0, 4, 3], &[1, 2, 3]), &mut obs)
            .unwrap();
        let r = a.finish(&mut obs);
        assert_eq!(r.hist.speed_counts(), vec![0, 1, 1]);
        assert_eq!(r.global.means.mean_speed, 2.0);
    }

    #[test]
    fn invalid_frames_are_errors() {
        let mut a = Analysis::new(AnalysisOptions::default());
        let mut obs = Discard;
        assert!(matches!(
            a.push(&frame(0, 10, 0, &[1], &[1, 2]), &mut obs),
            Err(FrameError::State(tca_schema::StateError::Length { .. }))
        ));
        assert!(matches!(
            a.push(&frame(0, 10, 10, &[9], &[1]), &mut obs),
            Err(FrameError::State(
                tca_schema::StateError::FirstPosition { .. }
            ))
        ));
        assert!(matches!(
            a.push(&frame(0, 10, 0, &[1, 1], &[1, 2]), &mut obs),
            Err(FrameError::State(tca_schema::StateError::NotClosed { .. }))
        ));
        a.push(&frame(3, 10, 0, &[4, 4], &[1, 2]), &mut obs)
            .unwrap();
        assert!(matches!(
            a.push(&frame(3, 10, 0, &[4, 4], &[1, 2]), &mut obs),
            Err(FrameError::Order { .. })
        ));
        assert!(matches!(
            a.push(&frame(4, 12, 0, &[5, 5], &[1, 2]), &mut obs),
            Err(FrameError::Changed { .. })
        ));
    }

    #[test]
    fn detectors_are_fed_and_flushed() {
        let opts = AnalysisOptions {
            detectors: vec!["0".parse().unwrap(), "0:5".parse().unwrap()],
            period: 2,
            spacetime: None,
            order: None,
            ..Default::default()
        };
        let mut a = Analysis::new(opts);
        let mut obs = Collect::default();
        for t in 0..3 {
            // One vehicle at cell 1 with v 2 (crossed the boundary before 0... no: from 9).
            a.push(&frame(t, 10, 1, &[9], &[2]), &mut obs).unwrap();
        }
        a.finish(&mut obs);
        // Two periods per detector: steps 0-1 and 2.
        assert_eq!(obs.detectors.len(), 4);
        assert_eq!(obs.detectors[0].count, 2);
        assert_eq!(obs.detectors[0].flow, 1.0);
        assert_eq!(obs.detectors[1].density, 0.2);
        assert_eq!(obs.detectors[3].steps, 1);
    }
}
