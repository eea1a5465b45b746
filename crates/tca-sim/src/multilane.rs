//! Multi-lane roads with the lane changing of Rickert, Nagel, Schreckenberg
//! and Latour, "Two lane traffic simulations using cellular automata",
//! Physica A 231 (1996) 534.
//!
//! A road of `R` road lanes (named so because "lanes" elsewhere in this
//! crate are the SIMD lanes of the random generators) is one single-lane
//! [`Ring`] per road lane, all of K cells, side by side: cell x of every
//! road lane lies at the same place along the road. Road lane 0 is the
//! rightmost one (the driving lane of the asymmetric rules), road lane
//! `R - 1` the leftmost (the passing lane). The road lanes are rings or
//! open roads ([`Ring::set_open`]: each road lane has its own entrance
//! with probability alpha and exit with probability beta, with its own
//! draws, exactly as the single-lane open road), their vehicles may be
//! L cells long ([`Ring::set_length`]) and a traffic light stands across
//! all of them at one cell.
//!
//! # The step
//!
//! 1. The lane-change sub-step. Every vehicle decides from the
//!    configuration at the start of the step (the pre-change
//!    configuration): nobody sees another's change of this step. In the
//!    paper's symbols, with `gap` the empty cells ahead in its own road
//!    lane, `gap_o` and `gap_o,back` the empty cells ahead of and behind
//!    it in the neighbouring road lane (whose cells beside its body must
//!    be empty), a vehicle of speed v changes to that road lane when
//!    - T1, the incentive: `gap < ℓ`, with `ℓ = v + 1` (it cannot
//!      accelerate where it is);
//!    - T2: `gap_o > ℓ_o`, with `ℓ_o = ℓ` (it could there);
//!    - S, the safety criterion: `gap_o,back > ℓ_o,back`, with the
//!      look-back `ℓ_o,back = vmax` (nobody behind it in the other road lane
//!      needs to brake for it);
//!    - and a draw below `p_change` (1 by default: the criteria alone).
//!
//!    Vehicles L cells long: `gap` and `gap_o` end at the rear of the
//!    vehicle ahead, `gap_o,back` runs back from the vehicle's own rear to
//!    the front of the one behind, and every cell its body would take in
//!    the other road lane must be free (no body there overlaps it). On an
//!    open road nothing lies beyond either end: the front vehicle's `gap`
//!    and the other road lane's `gap_o` end at the road's last cell,
//!    `gap_o,back` at cell 0, and a vehicle whose rear is not on the road
//!    yet does not change.
//!
//!    [`LaneChange::Asymmetric`] keeps right: a change to the left needs
//!    T1, T2 and S as above; a change to the right needs only T2 and S (a
//!    vehicle goes back to the right whenever it would not be hindered
//!    there, hindered or not where it is). Under [`LaneChange::Symmetric`]
//!    a vehicle that could change to either side takes the side with the
//!    larger `gap_o`, the left one on a tie; under the asymmetric rules the
//!    left one whenever its criteria hold. A draw is taken only for a
//!    vehicle that wants to change and only when `p_change < 1`, from one
//!    scalar stream of the run ([`LANE_CHANGE_STREAM`]), in a fixed order:
//!    road lane 0 first, in each road lane from the vehicle nearest cell 0
//!    upwards.
//!
//!    Conflicts: with three or more road lanes two vehicles may want the
//!    same empty cell, one from the left and one from the right (vehicles
//!    L cells long: cells their bodies would share, fronts less than L
//!    apart). Then neither changes (no side has priority, and the outcome
//!    is still a function of the pre-change configuration and the draws).
//!    Nothing else can collide: a vehicle only moves sideways, into cells
//!    that were empty, and a road lane holds one vehicle per cell.
//!
//! 2. The single-lane rules, each road lane on its own ([`Ring::step`]),
//!    with its own random streams: a road lane's draws are those of a
//!    single-lane ring of its seed holding its vehicles.
//!
//! A road lane that no vehicle left or entered keeps its vehicles in the
//! order they had; one that changed is rebuilt in order of position from
//! cell 0 up. With [`LaneChange::None`] (or one road lane) step 1 does
//! nothing and draws nothing, so every road lane is exactly the
//! single-lane road of its configuration and seed ([`road_lane_config`]);
//! on an open road only the identities of road lane l > 0 differ, by
//! `l << ID_LANE_SHIFT`.
//!
//! # Speed
//!
//! Right after each road lane's single-lane step (on the thread that
//! stepped it, while its vehicles are in cache) its vehicles are taken for
//! the next sub-step. A vehicle of speed v at cell h may change into a
//! neighbour exactly when that road lane has no front in cells `h - L -
//! ℓ_o,back ..= h + L + ℓ_o` (see `Window`), and the decisions test that
//! in one of two ways, with the same outcome:
//!
//! - the dense path, at a vehicle per 64 cells of the road or more (and
//!   windows of at most 63 cells): each road lane's fronts as bits, one a
//!   cell (`FrontBits`, at most 8 bytes a vehicle; AVX2 sets them sixteen
//!   fronts at a time where those lie in at most three words, storing four
//!   words at once, else one by one), and each vehicle's
//!   window read as one word of its neighbour's bits, in ring order where
//!   its vehicles lie (AVX2: eight vehicles at a time, their words
//!   shuffled out of 16 bytes of bits or, where they lie further apart,
//!   gathered); a mover's rank from the fronts counted per word;
//! - below that density, the window's path: each road lane's vehicles
//!   copied from cell 0 up (`SortedLane`, five bytes a vehicle), eight
//!   vehicles at a time counted against the next sixteen fronts of each
//!   neighbour (in AVX2 registers where the CPU has them), which gives
//!   each its rank there and the first front past its look-back, with no
//!   search and no branch per vehicle; a road lane is taken in four
//!   stretches in turns, so that their chains of loads overlap.
//!
//! Memory and work follow N, not K, on both. Where the window does not
//! fit (look-backs or look-aheads beyond 64 cells, rings below 256 cells,
//! roads near 2^31 cells) every vehicle goes through the criteria one by
//! one. A changed road lane is rebuilt from runs of stayers, each incomer
//! placed by the rank its decision counted; the incomers are copied out
//! of their road lanes first, so that each road lane is then rebuilt,
//! stepped and its vehicles sorted for the next sub-step in one go (the
//! road lanes side by side when parallel; on one thread the last one
//! decided first, each rebuilt into the arrays the one before was read
//! from, while those are in cache). The sub-step allocates nothing once
//! its buffers hold every vehicle of the road and its lists of incomers
//! the most vehicles that ever changed in one step.

use rand_core::RngCore;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ring::{Generators, Isa, Measurement, Ring, StateError};
use crate::rng::{Scalar, Threshold, splitmix64};
use crate::rule::RuleSet;

/// The stream id of the lane-change sub-step's draws (`p_change`).
pub const LANE_CHANGE_STREAM: u64 = u64::MAX - 2;

/// Most road lanes a road may have.
pub const MAX_ROAD_LANES: u32 = 8;

/// On a multi-lane open road, road lane l numbers its vehicles from
/// `l << ID_LANE_SHIFT` on ([`MultiLane::new`]): an identity tells the
/// road lane a vehicle entered by, and none repeats on the road.
pub const ID_LANE_SHIFT: u32 = 48;

/// One road lane as a checkpoint saves it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SavedLane {
    /// Positions in ring order.
    pub positions: Vec<u32>,
    /// Speeds, in the same order.
    pub speeds: Vec<u8>,
    /// State bits ([`Ring::states`]; empty for a rule that keeps none).
    pub states: Vec<u8>,
    /// Its generators ([`Ring::generators`]).
    pub generators: Generators,
}

impl SavedLane {
    /// What a checkpoint saves of `ring`.
    pub fn of<R: RuleSet>(ring: &Ring<R>) -> Self {
        let v = ring.view();
        Self {
            positions: v.positions.to_vec(),
            speeds: v.speeds.to_vec(),
            states: ring.states().to_vec(),
            generators: ring.generators(),
        }
    }
}

/// What a checkpoint saves of an open road lane beyond [`SavedLane`]: on
/// a multi-lane open road identities move with the vehicles across road
/// lanes, so a road lane's are not a range counting down from its next
/// identity as on a single lane.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SavedOpen {
    /// Each vehicle's identity, in ring order ([`Ring::ids`]).
    pub ids: Vec<u64>,
    /// The identity its next entrant gets ([`Ring::next_id`]).
    pub next_id: u64,
    /// Speeds of the vehicles that left it in the latest step
    /// ([`Ring::exited`]).
    pub exited: Vec<u8>,
}

impl SavedOpen {
    /// What a checkpoint saves of `ring` beyond [`SavedLane::of`]; `None`
    /// on a ring.
    pub fn of<R: RuleSet>(ring: &Ring<R>) -> Option<Self> {
        Some(Self {
            ids: ring.ids()?.to_vec(),
            next_id: ring.next_id(),
            exited: ring.exited().to_vec(),
        })
    }
}

/// Which lane-change rules a multi-lane road follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LaneChange {
    /// No lane changes: every road lane is an independent single lane.
    #[default]
    None,
    /// Rickert et al.'s symmetric rules: both directions under T1, T2, S.
    Symmetric,
    /// Rickert et al.'s asymmetric ("keep right") rules: to the left under
    /// T1, T2, S; back to the right under T2 and S alone.
    Asymmetric,
}

impl LaneChange {
    /// Every mode, in the order of [`LaneChange::name`]'s list.
    pub const ALL: [LaneChange; 3] = [Self::None, Self::Symmetric, Self::Asymmetric];

    /// The name on the command line and in configurations.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Symmetric => "symmetric",
            Self::Asymmetric => "asymmetric",
        }
    }
}

/// The lane-change rules and their parameters, in the paper's symbols.
/// The defaults are the paper's: `ℓ = v + 1`, `ℓ_o = ℓ`, `ℓ_o,back = vmax`,
/// `p_change = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LaneChangeRules {
    /// The rules.
    pub mode: LaneChange,
    /// `ℓ - v`: the look-ahead of the incentive T1, `ℓ = v + ell_plus`,
    /// which is also the look-ahead `ℓ_o = ℓ` of T2 in the other road lane.
    pub ell_plus: u32,
    /// The look-back `ℓ_o,back` of the safety criterion S; `None` is vmax.
    pub ell_o_back: Option<u32>,
    /// `p_change`, the probability that a vehicle meeting the criteria
    /// changes.
    pub p_change: f64,
}

impl Default for LaneChangeRules {
    fn default() -> Self {
        Self {
            mode: LaneChange::None,
            ell_plus: 1,
            ell_o_back: None,
            p_change: 1.0,
        }
    }
}

/// What a vehicle sees of a neighbouring road lane from the cell beside
/// it, which is empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Beside {
    /// `gap_o`: empty cells ahead of that cell in that road lane.
    pub gap_o: u32,
    /// `gap_o,back`: empty cells behind it in that road lane.
    pub gap_o_back: u32,
}

/// The lane-change criteria with their look-aheads resolved for one vmax.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criteria {
    /// The rules.
    pub mode: LaneChange,
    /// `ℓ - v`.
    pub ell_plus: u32,
    /// `ℓ_o,back`.
    pub ell_o_back: u32,
}

impl Criteria {
    /// The criteria of `rules` for a rule set of maximum speed `vmax`.
    pub fn new(rules: &LaneChangeRules, vmax: u32) -> Self {
        Self {
            mode: rules.mode,
            ell_plus: rules.ell_plus,
            ell_o_back: rules.ell_o_back.unwrap_or(vmax),
        }
    }

    /// T1, the incentive: `gap < ℓ` for a vehicle of speed `v`.
    pub fn incentive(&self, v: u32, gap: u32) -> bool {
        gap < v + self.ell_plus
    }

    /// T2: `gap_o > ℓ_o` (= ℓ) for a vehicle of speed `v`.
    pub fn better(&self, v: u32, beside: Beside) -> bool {
        beside.gap_o > v + self.ell_plus
    }

    /// S, the safety criterion: `gap_o,back > ℓ_o,back`.
    pub fn safe(&self, beside: Beside) -> bool {
        beside.gap_o_back > self.ell_o_back
    }

    /// The side a vehicle of speed `v` and gap `gap` wants to change to
    /// before `p_change`: +1 to the left, -1 to the right, 0 none.
    /// `right` and `left` are `None` where there is no road lane or the
    /// cell beside is taken.
    pub fn wish(&self, v: u32, gap: u32, right: Option<Beside>, left: Option<Beside>) -> i8 {
        let ok = |b: Option<Beside>| b.filter(|&b| self.better(v, b) && self.safe(b));
        match self.mode {
            LaneChange::None => 0,
            LaneChange::Symmetric => {
                if !self.incentive(v, gap) {
                    return 0;
                }
                match (ok(right), ok(left)) {
                    (Some(r), Some(l)) => {
                        if r.gap_o > l.gap_o {
                            -1
                        } else {
                            1
                        }
                    }
                    (Some(_), None) => -1,
                    (None, Some(_)) => 1,
                    (None, None) => 0,
                }
            }
            LaneChange::Asymmetric => {
                if self.incentive(v, gap) && ok(left).is_some() {
                    1
                } else if ok(right).is_some() {
                    -1
                } else {
                    0
                }
            }
        }
    }
}

/// The configuration of road lane `lane` of a multi-lane `config`: one
/// road lane, its share of the vehicles (N / R, the first N mod R road
/// lanes one more) and its own seed (the run's for road lane 0, a mix of
/// it and the road lane's number for the others). A road lane with no lane
/// changes is exactly the single-lane run of this configuration.
pub fn road_lane_config(config: &crate::Config, lane: u32) -> crate::Config {
    let lanes = u64::from(config.extra.road_lanes.max(1));
    let mut c = config.clone();
    c.vehicles = config.vehicles / lanes + u64::from(u64::from(lane) < config.vehicles % lanes);
    c.seed = if lane == 0 {
        config.seed
    } else {
        let mut s = config.seed ^ u64::from(lane).wrapping_mul(0xA076_1D64_78BD_642F);
        splitmix64(&mut s)
    };
    c.extra.road_lanes = 1;
    c.extra.lane_change = LaneChangeRules::default();
    c
}

/// A road of several road lanes with lane changes (see the module
/// documentation for the step).
#[derive(Debug, Clone)]
pub struct MultiLane<R: RuleSet> {
    lanes: Vec<Ring<R>>,
    criteria: Criteria,
    p_change: Threshold,
    rng: Scalar,
    parallel: bool,
    /// Whether the road lanes are open roads (all or none are).
    open: bool,
    /// Vehicle length L in cells (one for every road lane).
    len: u32,
    /// Each road lane's movers this step, in order of position (scratch).
    movers: Vec<Vec<Wish>>,
    /// Each road lane's vehicles from cell 0 up for the next lane-change
    /// sub-step (scratch): filled right after its single-lane step.
    sorted: Vec<SortedLane>,
    /// Each road lane's movers found by each stream of the decisions
    /// (scratch, joined into `movers`).
    parts: Vec<[Vec<Wish>; STREAMS]>,
    /// The window of the decisions' fast path, when the road allows it.
    fast: Option<Window>,
    /// Whether the window also fits one word of a bitmap (`FrontBits`).
    bits_fit: bool,
    /// Whether the next sub-step decides by bitmaps (`FrontBits`, at
    /// densities of at least `1 / DENSE`) rather than the sorted arrays.
    dense: bool,
    /// Each road lane's fronts as bits (scratch, for the dense path):
    /// filled right after its single-lane step.
    bits: Vec<FrontBits>,
    /// The instruction set of the decisions (that of the road lanes).
    isa: Isa,
    /// Index of each road lane's vehicle nearest cell 0 (scratch).
    start: Vec<usize>,
    /// Each road lane's lane changes (scratch).
    edits: Vec<LaneEdit>,
    /// Arrays for rebuilt road lanes, one set per road lane (scratch):
    /// road lanes rebuilt on one thread take the first in turn.
    spare: Vec<Spare>,
    /// The latest step's measurements per road lane.
    measured: Vec<Measurement>,
    /// Lane changes in the latest step.
    changes: u64,
    /// Lane changes since step 0.
    total_changes: u64,
}

impl<R: RuleSet> MultiLane<R> {
    /// A road of the given road lanes (all of one K, one rule set, one
    /// vehicle length, at one step; rings or open roads, all alike) under
    /// `rules`, whose draws come from the run's `seed`. On open roads the
    /// vehicles of road lane l get identities from `l * 2^48` on
    /// ([`Ring::ids`]), so that none repeats on the road.
    pub fn new(mut lanes: Vec<Ring<R>>, rules: &LaneChangeRules, seed: u64) -> Self {
        let n: usize = lanes.iter().map(Ring::vehicles).sum();
        let count = lanes.len();
        let vmax = lanes.first().map_or(1, |r| r.rule().vmax());
        let measured = lanes.iter().map(Ring::measure).collect();
        let open = lanes.first().is_some_and(Ring::is_open);
        let len = lanes.first().map_or(1, Ring::length);
        for (l, ring) in lanes.iter_mut().enumerate() {
            ring.offset_ids((l as u64) << ID_LANE_SHIFT);
        }
        let criteria = Criteria::new(rules, vmax);
        let cells = lanes.first().map_or(1, Ring::cells);
        let isa = lanes.first().map_or_else(Isa::detect, Ring::isa);
        let fast = Window::new(&criteria, vmax, len, cells);
        let mut road = Self {
            sorted: (0..count).map(|_| SortedLane::default()).collect(),
            parts: (0..count).map(|_| Default::default()).collect(),
            fast,
            bits_fit: fast.is_some_and(|w| w.width(vmax) <= BITS_WIDTH),
            dense: false,
            bits: (0..count).map(|_| FrontBits::default()).collect(),
            isa,
            criteria,
            p_change: Threshold::new(rules.p_change),
            rng: Scalar::new(seed, LANE_CHANGE_STREAM),
            parallel: false,
            open,
            len,
            movers: (0..count).map(|_| Vec::with_capacity(n)).collect(),
            start: vec![0; count],
            edits: vec![LaneEdit::default(); count],
            spare: (0..count)
                .map(|_| Spare::with_room(n, open, R::LEADER))
                .collect(),
            measured,
            changes: 0,
            total_changes: 0,
            lanes,
        };
        road.sort_all();
        road
    }

    /// Whether lanes change at all on this road.
    fn changing(&self) -> bool {
        self.lanes.len() > 1 && self.criteria.mode != LaneChange::None
    }

    /// Whether the next sub-step takes the dense path: the window fits a
    /// bitmap's word and the road holds a vehicle per `DENSE` cells or
    /// more, so that the bitmaps (one bit a cell) take at most `DENSE / 8`
    /// bytes a vehicle.
    fn dense_now(&self) -> bool {
        let cells = self.lanes.first().map_or(0, |r| u64::from(r.cells()));
        self.bits_fit && cells * self.lanes.len() as u64 <= DENSE * self.vehicles() as u64
    }

    /// Sorts every road lane's vehicles for the next sub-step.
    fn sort_all(&mut self) {
        if !self.changing() {
            return;
        }
        self.dense = self.dense_now();
        let (fast, dense) = (self.fast, self.dense);
        for ((s, b), lane) in self.sorted.iter_mut().zip(&mut self.bits).zip(&self.lanes) {
            fill(s, b, lane, fast.is_some(), dense);
        }
    }

    /// The road lanes, rightmost first.
    pub fn lanes(&self) -> &[Ring<R>] {
        &self.lanes
    }

    /// Vehicle count N over all road lanes.
    pub fn vehicles(&self) -> usize {
        self.lanes.iter().map(Ring::vehicles).sum()
    }

    /// Steps done so far.
    pub fn step_count(&self) -> u64 {
        self.lanes.first().map_or(0, Ring::step_count)
    }

    /// Lane changes in the latest step.
    pub fn lane_changes(&self) -> u64 {
        self.changes
    }

    /// Lane changes since step 0 (or since the restored step).
    pub fn total_lane_changes(&self) -> u64 {
        self.total_changes
    }

    /// The latest step's measurements of each road lane.
    pub fn lane_measurements(&self) -> &[Measurement] {
        &self.measured
    }

    /// Steps the road lanes on the current rayon pool when `on`, and their
    /// segments too (same results, other speed).
    pub fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
        for lane in &mut self.lanes {
            lane.set_parallel(on);
        }
    }

    /// Forces an instruction set on every road lane; `None` if this CPU
    /// lacks it.
    pub fn set_isa(&mut self, isa: Isa) -> Option<()> {
        for lane in &mut self.lanes {
            lane.set_isa(isa)?;
        }
        self.isa = isa;
        Some(())
    }

    /// Measurements of the whole road now: N, R K cells, so that density
    /// and flow are per road lane on average.
    pub fn measure(&self) -> Measurement {
        combine(self.lanes.iter().map(Ring::measure))
    }

    /// One step: the lane-change sub-step, then the single-lane rules in
    /// every road lane. Returns the whole road's measurements
    /// ([`MultiLane::measure`]'s); each road lane's are in
    /// [`MultiLane::lane_measurements`].
    pub fn step(&mut self) -> Measurement {
        self.changes = self.change_lanes();
        self.total_changes += self.changes;
        let changing = self.changing();
        self.dense = changing && self.dense_now();
        let (fast, dense) = (self.fast.is_some(), self.dense);
        let (open, all) = (self.open, self.vehicles());
        // Each road lane rebuilt with its lane changes, its step, then its
        // vehicles for the next lane-change sub-step (as bits on the dense
        // path, else from cell 0 up), one after the other while they are
        // in cache, on one thread: the incomers were taken out of their
        // road lanes before any changed.
        type Job<'a, R> = (
            (
                ((&'a mut Ring<R>, &'a mut Measurement), &'a mut SortedLane),
                &'a mut FrontBits,
            ),
            (&'a LaneEdit, (&'a Vec<Wish>, &'a usize)),
        );
        let one = |job: Job<'_, R>, spare: &mut Spare| {
            let ((((lane, m), s), b), (edit, (movers, &start))) = job;
            if edit.touched {
                let change = Change {
                    start,
                    movers,
                    incoming: &edit.incoming,
                    open,
                    all,
                };
                spare.rebuild(lane, &change);
            }
            *m = lane.step();
            if changing {
                fill(s, b, lane, fast, dense);
            }
        };
        if self.parallel && self.lanes.len() > 1 {
            self.lanes
                .par_iter_mut()
                .zip(self.measured.par_iter_mut())
                .zip(self.sorted.par_iter_mut())
                .zip(self.bits.par_iter_mut())
                .zip(
                    self.edits
                        .par_iter()
                        .zip(self.movers.par_iter().zip(self.start.par_iter())),
                )
                .zip(self.spare.par_iter_mut())
                .for_each(|(job, spare)| one(job, spare));
        } else {
            let Some(spare) = self.spare.first_mut() else {
                return combine(std::iter::empty());
            };
            self.lanes
                .iter_mut()
                .zip(&mut self.measured)
                .zip(&mut self.sorted)
                .zip(&mut self.bits)
                .zip(
                    self.edits
                        .iter()
                        .zip(self.movers.iter().zip(self.start.iter())),
                )
                // Last road lane first: its arrays were the last the
                // decisions read.
                .rev()
                .for_each(|job| one(job, spare));
        }
        combine(self.measured.iter().copied())
    }

    /// The lane-change sub-step; returns the number of changes.
    fn change_lanes(&mut self) -> u64 {
        let count = self.lanes.len();
        if !self.changing() {
            return 0;
        }
        for (s, lane) in self.start.iter_mut().zip(&self.lanes) {
            *s = rotation(lane.view().positions);
        }
        // Decisions, all from the pre-change configuration: each road
        // lane's wishes, in order of position (k counts from cell 0 up),
        // road lanes side by side when parallel; then the draws, in the
        // fixed order (road lane 0 first, each from cell 0 up).
        let near = Near {
            lanes: &self.lanes,
            sorted: &self.sorted,
            start: &self.start,
            criteria: self.criteria,
            fast: self.fast,
            bits: self.dense.then_some(&self.bits[..]),
            isa: self.isa,
            open: self.open,
            len: self.len,
        };
        if self.parallel {
            self.movers
                .par_iter_mut()
                .zip(self.parts.par_iter_mut())
                .enumerate()
                .for_each(|(l, (m, parts))| near.decide(l, m, parts));
        } else {
            for (l, (m, parts)) in self.movers.iter_mut().zip(&mut self.parts).enumerate() {
                near.decide(l, m, parts);
            }
        }
        if !self.p_change.always {
            for m in &mut self.movers {
                m.retain(|_| self.p_change.hit(self.rng.next_u64() as u32) == 1);
            }
        }
        // Conflicts: two vehicles, one from either side, wanting cells of
        // one road lane that overlap (the same cell, for one-cell
        // vehicles); neither changes. Found ones are marked +-2 first,
        // since one vehicle may overlap two from the other side.
        let len = i64::from(self.len);
        for t in 1..count.saturating_sub(1) {
            let (from_right, from_left) = (t - 1, t + 1);
            let a = Sorted::of(&self.lanes[from_right], self.start[from_right]);
            let b = Sorted::of(&self.lanes[from_left], self.start[from_left]);
            let (ma, mb) = self.movers.split_at_mut(from_left);
            let (ma, mb) = (&mut ma[from_right], &mut mb[0]);
            let mut lo = 0;
            for wa in ma.iter_mut() {
                if wa.side <= 0 {
                    continue;
                }
                let xa = a.at(wa.k as usize);
                while lo < mb.len() && (mb[lo].side >= 0 || b.at(mb[lo].k as usize) <= xa - len) {
                    lo += 1;
                }
                for w in &mut mb[lo..] {
                    if w.side < 0 {
                        if b.at(w.k as usize) >= xa + len {
                            break;
                        }
                        wa.side = 2;
                        w.side = -2;
                    }
                }
            }
            for w in ma.iter_mut().chain(mb.iter_mut()) {
                if w.side.abs() == 2 {
                    w.side = 0;
                }
            }
        }
        let changes: u64 = self
            .movers
            .iter()
            .map(|m| m.iter().filter(|w| w.side != 0).count() as u64)
            .sum();
        // Which road lanes change, and their incomers from either side in
        // order of position, taken now: the road lanes are rebuilt (and
        // stepped) one by one, or side by side, after this.
        for t in 0..count {
            let r = &mut self.edits[t];
            r.incoming.clear();
            r.touched = false;
            if changes == 0 {
                continue;
            }
            let leaves = self.movers[t].iter().any(|w| w.side != 0);
            let from_right = t
                .checked_sub(1)
                .is_some_and(|r| self.movers[r].iter().any(|w| w.side == 1));
            let from_left = t + 1 < count && self.movers[t + 1].iter().any(|w| w.side == -1);
            r.touched = leaves || from_right || from_left;
            let side = |o: usize| {
                (
                    Sorted::of(&self.lanes[o], self.start[o]),
                    &self.lanes[o],
                    &self.movers[o][..],
                )
            };
            let mut incoming = Incoming::new(
                t.checked_sub(1).filter(|_| from_right).map(side),
                (t + 1 < count && from_left).then(|| side(t + 1)),
            );
            while let Some(m) = incoming.peek() {
                r.incoming.push(m);
                incoming.advance();
            }
        }
        changes
    }

    /// The random state beyond the road lanes' own: the lane-change
    /// stream's words.
    pub fn lane_change_state(&self) -> [u64; 4] {
        self.rng.state()
    }

    /// Moves this road (built from the run's configuration) to step `step`
    /// of the same run: each road lane's recorded configuration, state bits
    /// and generators ([`SavedLane::of`]), and the lane-change stream's
    /// state ([`MultiLane::lane_change_state`]).
    pub fn restore(
        &mut self,
        step: u64,
        lanes: Vec<SavedLane>,
        lane_change: [u64; 4],
    ) -> Result<(), StateError> {
        self.restore_lanes(step, lanes, None, lane_change)
    }

    /// [`MultiLane::restore`] of an open road: each road lane also gets
    /// its identities, next identity and latest leavers back
    /// ([`SavedOpen::of`]). Refused on a ring, as `restore` refuses an
    /// open road.
    pub fn restore_open(
        &mut self,
        step: u64,
        lanes: Vec<SavedLane>,
        open: Vec<SavedOpen>,
        lane_change: [u64; 4],
    ) -> Result<(), StateError> {
        self.restore_lanes(step, lanes, Some(open), lane_change)
    }

    fn restore_lanes(
        &mut self,
        step: u64,
        lanes: Vec<SavedLane>,
        open: Option<Vec<SavedOpen>>,
        lane_change: [u64; 4],
    ) -> Result<(), StateError> {
        let bad = |streams: usize, vehicles: usize| StateError::Generators { streams, vehicles };
        if lanes.len() != self.lanes.len() {
            return Err(bad(lanes.len(), self.lanes.len()));
        }
        let road = |next_id: u64, vehicles: usize| StateError::Road { next_id, vehicles };
        let mut open = match open {
            Some(o) if self.open && o.len() == lanes.len() => o.into_iter().map(Some).collect(),
            Some(o) => return Err(road(0, o.len())),
            None if self.open => return Err(road(0, lanes.len())),
            None => vec![None; lanes.len()],
        };
        let rng = Scalar::from_state(lane_change).ok_or_else(|| bad(0, 0))?;
        for ((ring, saved), open) in self.lanes.iter_mut().zip(lanes).zip(&mut open) {
            let (x, v, generators) = (saved.positions, saved.speeds, saved.generators);
            let n = x.len();
            // The configuration through the single-lane restore's checks,
            // with as many streams as it asks for; then every stream saved.
            let needed = n.div_ceil(crate::ring::SEGMENT);
            let mut first = generators.clone();
            first.streams.truncate(needed);
            if first.streams.len() < needed {
                return Err(bad(generators.streams.len(), n));
            }
            let ends = open.as_mut().map_or((0, Vec::new()), |o| {
                (o.next_id, std::mem::take(&mut o.exited))
            });
            ring.restore(step, (x, v), ends, &first)?;
            ring.set_streams(&generators)
                .ok_or_else(|| bad(generators.streams.len(), n))?;
            ring.restore_states(saved.states)?;
            if let Some(o) = open.take() {
                let next_id = o.next_id;
                ring.set_ids(o.ids).ok_or_else(|| road(next_id, n))?;
            }
        }
        self.rng = rng;
        self.measured = self.lanes.iter().map(Ring::measure).collect();
        let n = self.vehicles();
        for m in &mut self.movers {
            m.reserve(n);
        }
        for r in &mut self.spare {
            r.x.reserve(n);
            r.v.reserve(n);
        }
        self.changes = 0;
        self.sort_all();
        Ok(())
    }
}

/// Cells plus `BIAS` are the positions of the decisions' arrays, so that
/// the cells a ring repeats before its cell 0 stay positive.
const BIAS: i32 = 128;
/// Vehicles decided together, counted against one window of a
/// neighbour's fronts.
const BLOCK: usize = 8;
/// The neighbour's fronts a block is counted against.
const WINDOW: usize = 16;
/// Runs through a road lane, each over its own stretch of blocks, taken
/// in turns so that their chains of loads overlap.
const STREAMS: usize = 4;

/// The window of the decisions' fast path: a vehicle of speed v with its
/// front at cell h may change into a neighbouring road lane (T2, S and
/// the cells beside its body free) exactly when that road lane has no
/// front in cells `h - back ..= h + ahead + v`. With `gap_o` counted to
/// the first front at or past the vehicle's rear cell `h - L + 1` and
/// `gap_o,back` back from the front before it: T2 and no overlap need no
/// front in `h - L + 1 ..= h + L + ℓ_o`, S none in `h - L - ℓ_o,back ..=
/// h - L`; so `back = L + ℓ_o,back`, `ahead = L + ell_plus`.
#[derive(Debug, Clone, Copy)]
struct Window {
    back: i32,
    ahead: i32,
}

impl Window {
    /// The window of a road of `cells` cells, if its windows fit the
    /// arrays: at most 64 cells either way (so a ring repeats no more
    /// than `BIAS` cells beyond either end), a ring of at least `2 BIAS`
    /// cells, positions within `i32`.
    fn new(criteria: &Criteria, vmax: u32, len: u32, cells: u32) -> Option<Self> {
        let back = u64::from(len) + u64::from(criteria.ell_o_back);
        let ahead = u64::from(len) + u64::from(criteria.ell_plus);
        let bias = BIAS as u64;
        let fits = back <= 64
            && ahead + u64::from(vmax) <= 64
            && u64::from(cells) >= 2 * bias
            && u64::from(cells) + 4 * bias + u64::from(len) <= i32::MAX as u64;
        fits.then_some(Self {
            back: back as i32,
            ahead: ahead as i32,
        })
    }

    /// The cells a vehicle of speed `v` needs free beside it.
    fn width(&self, v: u32) -> u32 {
        (self.back + self.ahead) as u32 + v + 1
    }
}

/// The dense path of the decisions: at a vehicle per `DENSE` cells or more.
const DENSE: u64 = 64;
/// The widest window the dense path reads (one word of bits).
const BITS_WIDTH: u32 = 63;
/// Stretches of a road lane whose bits are set in turns.
const BITS_STREAMS: usize = 2;
/// The cells a road lane's bitmap holds before cell 0 (so beyond it).
const PAD: usize = 64;

/// A road lane's fronts as bits, for the decisions' dense path: bit
/// `c + PAD` is set when a vehicle has its front at cell c, for cells
/// `-PAD..K + PAD`; on a ring the fronts of its last and first `PAD`
/// cells repeat before cell 0 and past its end, on an open road one front
/// stands at cell -1 and one at `K - 1 + L`, as in [`SortedLane`].
#[derive(Debug, Clone, Default)]
struct FrontBits {
    words: Vec<u64>,
    /// Per word, the fronts of the road lane's own cells in the words
    /// before it (which gives a mover's rank without a search).
    below: Vec<u32>,
}

impl FrontBits {
    /// The fronts of `ring` now.
    fn fill<R: RuleSet>(&mut self, ring: &Ring<R>, avx2: bool) {
        let x = ring.view().positions;
        let (cells, len) = (ring.cells() as usize, ring.length() as usize);
        let words = (cells + 2 * PAD) / 64 + 3;
        self.words.clear();
        self.words.resize(words, 0);
        let start = rotation(x);
        let n = x.len();
        // In ring order, in BITS_STREAMS stretches taken in turns (so that
        // their chains overlap), each word written whole from a register
        // (no chain through memory): a stretch's last write of a word holds
        // all of its bits of that word. A word that two stretches share
        // (where one ends and the next begins, or where the ring order's
        // last vehicle lies in the word of its first) gets the bits of the
        // later stretch's first run again at the end: stretches of 512
        // vehicles or more write such a word last from the earlier one's
        // run, a word holding at most 64 vehicles. AVX2 sets each of the
        // ring order's two runs in one stretch and needs no such repair.
        let vectors = cfg!(target_arch = "x86_64") && avx2;
        let streams = if n >= 1024 && !vectors {
            BITS_STREAMS
        } else {
            1
        };
        let per = n / streams;
        let words = &mut self.words[..];
        let (mut c0, mut c1) = (usize::MAX, usize::MAX);
        let (mut a0, mut a1) = (0u64, 0u64);
        if vectors {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `avx2` only where the CPU has it.
            unsafe {
                simd::put_bits_avx2(words, x, start)
            };
        } else if streams == BITS_STREAMS {
            let (s0, s1) = x.split_at(per);
            for (&p0, &p1) in s0.iter().zip(s1) {
                put(words, &mut c0, &mut a0, p0);
                put(words, &mut c1, &mut a1, p1);
            }
            for &p in &s1[per..] {
                put(words, &mut c1, &mut a1, p);
            }
        } else {
            for &p in x {
                put(words, &mut c0, &mut a0, p);
            }
        }
        for s in (0..streams).filter(|_| !vectors) {
            let first = x.get(s * per).map(|&p| (p as usize + PAD) >> 6);
            for &p in x[s * per..].iter() {
                let b = p as usize + PAD;
                if Some(b >> 6) != first {
                    break;
                }
                self.words[b >> 6] |= 1 << (b & 63);
            }
        }
        if ring.is_open() {
            self.set(PAD - 1);
            self.set(cells - 1 + len + PAD);
        } else {
            for &p in x[..start].iter().rev().chain(x[start..].iter().rev()) {
                if (p as usize) < cells - PAD {
                    break;
                }
                self.set(p as usize + PAD - cells);
            }
            for &p in x[start..].iter().chain(&x[..start]) {
                if p as usize >= PAD {
                    break;
                }
                self.set(p as usize + PAD + cells);
            }
        }
        self.below.clear();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU has the instruction.
            unsafe { simd::counts_below_popcnt(&self.words, &mut self.below) };
            return;
        }
        counts_below(&self.words, &mut self.below);
    }

    /// The fronts in cells `0..c` (`c` below K).
    fn rank(&self, c: u32) -> u32 {
        let b = c as usize + PAD;
        let (w, s) = (b >> 6, b & 63);
        self.below[w] + (self.words[w] & ((1u64 << s) - 1)).count_ones()
    }

    fn set(&mut self, b: usize) {
        self.words[b >> 6] |= 1 << (b & 63);
    }
}

/// Sets the bit of front `p` in `words`, `cur` being the word of the
/// previous front set and `acc` its bits so far: each word is written whole
/// from a register (no chain through memory), so that of a run of fronts
/// in one word the last write holds all of its bits.
#[inline(always)]
fn put(words: &mut [u64], cur: &mut usize, acc: &mut u64, p: u32) {
    let b = p as usize + PAD;
    let w = b >> 6;
    let bit = 1u64 << (b & 63);
    *acc = if w == *cur { *acc | bit } else { bit };
    *cur = w;
    words[w] = *acc;
}

/// Per word of `words` (a road lane's bits), the fronts in the words
/// before it from cell 0 on (word 0 holds cells before cell 0 only, PAD
/// being one word), into `below`.
#[inline(always)]
fn counts_below(words: &[u64], below: &mut Vec<u32>) {
    let mut sum = 0u32.wrapping_sub(words[0].count_ones());
    below.extend(words.iter().map(|w| {
        let b = sum;
        sum = sum.wrapping_add(w.count_ones());
        b
    }));
}

/// What the dense path's vectors need of a road lane and the rules.
struct BitsScan {
    cells: u32,
    len: u32,
    ell: u32,
    asymmetric: bool,
    /// The lowest front that may change (an open road's `L - 1`).
    rear: u32,
    /// Bit of the first cell of a vehicle's window, less its front's.
    shift: u32,
    /// The window's width at speed 0.
    base: u32,
}

/// Fills a road lane's `sorted` (the window's path, when `fast`) or its
/// `bits` (the dense path, when `dense`) from `ring` for the next
/// sub-step.
fn fill<R: RuleSet>(
    sorted: &mut SortedLane,
    bits: &mut FrontBits,
    ring: &Ring<R>,
    fast: bool,
    dense: bool,
) {
    if dense {
        sorted.fill(ring, false);
        bits.fill(ring, matches!(ring.isa(), Isa::Avx2 | Isa::Avx512));
    } else {
        sorted.fill(ring, fast);
    }
}

/// A road lane's vehicles from cell 0 up, for the decisions' fast path.
#[derive(Debug, Clone, Default)]
struct SortedLane {
    /// Fronts plus `BIAS`, increasing: first `pre` fronts before cell 0
    /// (on a ring its fronts of the last `BIAS` cells less K; on an open
    /// road one at cell -1, since nothing lies behind its start), then the
    /// road lane's `n` own, then those beyond its last cell (on a ring its
    /// fronts of the first `BIAS` cells plus K; on an open road one at
    /// K - 1 + L, the rear of a leader just past its end), then `WINDOW`
    /// times `i32::MAX`, so that every window read stays inside.
    x: Vec<i32>,
    pre: usize,
    n: usize,
    /// The own vehicles' speeds, from cell 0 up, then `BLOCK` zeros.
    v: Vec<u8>,
}

impl SortedLane {
    /// The vehicles of `ring` now (nothing unless `fast`).
    fn fill<R: RuleSet>(&mut self, ring: &Ring<R>, fast: bool) {
        self.x.clear();
        self.v.clear();
        self.n = 0;
        self.pre = 0;
        if !fast {
            return;
        }
        let view = ring.view();
        let (x, v) = (view.positions, view.speeds);
        let (n, start) = (x.len(), rotation(x));
        let (cells, len) = (ring.cells() as i32, ring.length() as i32);
        let at = |k: usize| x[index(start, n, k)] as i32;
        if ring.is_open() {
            self.x.push(BIAS - 1);
        } else {
            let wrapped = (0..n).rev().take_while(|&k| at(k) >= cells - BIAS).count();
            self.x
                .extend((n - wrapped..n).map(|k| at(k) - cells + BIAS));
        }
        self.pre = self.x.len();
        self.n = n;
        for part in [&x[start..], &x[..start]] {
            self.x.extend(part.iter().map(|&p| p as i32 + BIAS));
        }
        for part in [&v[start..], &v[..start]] {
            self.v.extend_from_slice(part);
        }
        // A last block's missing vehicles read these.
        self.v.extend([0; BLOCK]);
        if ring.is_open() {
            self.x.push(cells - 1 + len + BIAS);
        } else {
            self.x.extend(
                (0..n)
                    .map(at)
                    .take_while(|&p| p < BIAS)
                    .map(|p| p + cells + BIAS),
            );
        }
        self.x.extend([i32::MAX; WINDOW]);
    }
}

/// What the decisions of a lane-change sub-step read: the road lanes
/// before the change, their vehicles from cell 0 up and the rules.
struct Near<'a, R: RuleSet> {
    lanes: &'a [Ring<R>],
    sorted: &'a [SortedLane],
    start: &'a [usize],
    criteria: Criteria,
    fast: Option<Window>,
    /// Every road lane's fronts as bits, on the dense path.
    bits: Option<&'a [FrontBits]>,
    isa: Isa,
    open: bool,
    len: u32,
}

impl<R: RuleSet> Near<'_, R> {
    /// The fronts of road lane `o` in cells below `c`.
    fn rank(&self, o: usize, c: u32) -> u32 {
        let (x, s) = (self.lanes[o].view().positions, self.start[o]);
        // From cell 0 up: x[s..] first, then x[..s].
        (x[s..].partition_point(|&p| p < c) + x[..s].partition_point(|&p| p < c)) as u32
    }

    /// What a vehicle at `here` sees of road lane `o` beside it (`None`
    /// if a vehicle there overlaps the cells its body would take), from
    /// the rank of the cell its rear would take among that road lane's
    /// fronts. On an open road nothing lies beyond either end: the gap
    /// ahead of the front vehicle runs to the road's last cell, the gap
    /// behind the last vehicle to cell 0, and a vehicle whose rear is not
    /// on the road yet sees no room.
    fn beside(&self, o: usize, here: u32) -> Option<Beside> {
        let lane = Sorted::of(&self.lanes[o], self.start[o]);
        let (n, cells, len) = (lane.x.len(), lane.cells, i64::from(self.len));
        let h = i64::from(here);
        let lo = h - len + 1;
        let (ahead, behind) = if self.open {
            if lo < 0 {
                return None;
            }
            let r = self.rank(o, lo as u32) as usize;
            let ahead = if r < n { lane.at(r) } else { cells - 1 + len };
            let behind = if r > 0 { lane.at(r - 1) } else { -1 };
            (ahead, behind)
        } else if n == 0 {
            let all = (cells - len) as u32;
            return Some(Beside {
                gap_o: all,
                gap_o_back: all,
            });
        } else {
            // The first front at or past the rear's cell, cyclically.
            let wrap = if lo < 0 { cells } else { 0 };
            let r = self.rank(o, (lo + wrap) as u32) as usize;
            let ahead = if r < n {
                lane.at(r)
            } else {
                lane.at(0) + cells
            } - wrap;
            let behind = if r > 0 {
                lane.at(r - 1)
            } else {
                lane.at(n - 1) - cells
            } - wrap;
            (ahead, behind)
        };
        (ahead >= h + len).then(|| Beside {
            gap_o: (ahead - len - h) as u32,
            gap_o_back: (h - len - behind) as u32,
        })
    }

    /// The wish of road lane `l`'s `k`-th vehicle from cell 0 up, before
    /// `p_change`, by the criteria one by one (no window): the rule that
    /// the fast path must give, and its answer where that path cannot.
    fn exact(&self, l: usize, k: usize) -> Option<Wish> {
        let symmetric = self.criteria.mode == LaneChange::Symmetric;
        let ring = &self.lanes[l];
        let view = ring.view();
        let (x, v, n) = (view.positions, view.speeds, view.positions.len());
        let (cells, len) = (ring.cells(), self.len);
        let i = index(self.start[l], n, k);
        let (here, vi) = (x[i], u32::from(v[i]));
        let gap = if i + 1 < n {
            gap_to(here, x[i + 1], cells, len)
        } else if self.open {
            // No gap beyond the road's end.
            cells - 1 - here
        } else {
            gap_to(here, x[0], cells, len)
        };
        let t1 = self.criteria.incentive(vi, gap);
        if symmetric && !t1 {
            return None;
        }
        let r = (l > 0).then(|| self.beside(l - 1, here)).flatten();
        // The asymmetric rules change left only under T1.
        let lf = (l + 1 < self.lanes.len() && t1)
            .then(|| self.beside(l + 1, here))
            .flatten();
        let side = self.criteria.wish(vi, gap, r, lf);
        let to = if side > 0 { l + 1 } else { l.wrapping_sub(1) };
        (side != 0).then(|| Wish {
            k: k as u32,
            side,
            rank: self.rank(to, here),
        })
    }

    /// Road lane `l`'s wishes before `p_change`, in order of position,
    /// into `movers` (`parts`: scratch of the fast path's streams).
    fn decide(&self, l: usize, movers: &mut Vec<Wish>, parts: &mut [Vec<Wish>; STREAMS]) {
        movers.clear();
        let Some(window) = self.fast else {
            for k in 0..self.lanes[l].vehicles() {
                movers.extend(self.exact(l, k));
            }
            return;
        };
        if let Some(bits) = self.bits {
            self.decide_bits(l, window, bits, movers);
            return;
        }
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `MultiLane::set_isa` and `Isa::detect` only select
            // instruction sets the running CPU reports.
            Isa::Avx2 | Isa::Avx512 => unsafe { simd::decide_avx2(self, l, window, movers, parts) },
            _ => self.decide_fast::<false>(l, window, movers, parts),
        }
    }

    /// [`Near::decide`] by bitmaps: each of road lane `l`'s vehicles from
    /// cell 0 up (read where they are, in the ring's order) changes to a
    /// side whose cells of its window hold no front (one word read), under
    /// T1 where the rules ask for it. A symmetric choice between two free
    /// sides goes through [`Near::exact`]; a mover's rank is searched.
    fn decide_bits(&self, l: usize, window: Window, bits: &[FrontBits], movers: &mut Vec<Wish>) {
        let count = self.lanes.len();
        let none: &[u64] = &[];
        let right = if l > 0 { &bits[l - 1].words[..] } else { none };
        let left = if l + 1 < count {
            &bits[l + 1].words[..]
        } else {
            none
        };
        let sides = [right, left];
        #[cfg(target_arch = "x86_64")]
        if matches!(self.isa, Isa::Avx2 | Isa::Avx512) {
            // SAFETY: `MultiLane::set_isa` and `Isa::detect` only select
            // instruction sets the running CPU reports.
            unsafe { simd::decide_bits_avx2(self, l, window, sides, movers) };
            return;
        }
        self.decide_bits_with::<false>(l, window, sides, movers);
    }

    /// [`Near::decide_bits`] with AVX2 when `AVX2` (only where the CPU has
    /// it).
    #[inline(always)]
    fn decide_bits_with<const AVX2: bool>(
        &self,
        l: usize,
        window: Window,
        sides: [&[u64]; 2],
        movers: &mut Vec<Wish>,
    ) {
        let count = self.lanes.len();
        match (l > 0, l + 1 < count) {
            (true, true) => self.scan_bits::<true, true, AVX2>(l, window, sides, movers),
            (true, false) => self.scan_bits::<true, false, AVX2>(l, window, sides, movers),
            (false, true) => self.scan_bits::<false, true, AVX2>(l, window, sides, movers),
            (false, false) => {}
        }
    }

    /// [`Near::decide_bits`] with a right neighbour when `RIGHT`, a left
    /// one when `LEFT` (`sides`: their bitmaps' words).
    #[inline(always)]
    fn scan_bits<const RIGHT: bool, const LEFT: bool, const AVX2: bool>(
        &self,
        l: usize,
        window: Window,
        sides: [&[u64]; 2],
        movers: &mut Vec<Wish>,
    ) {
        let ring = &self.lanes[l];
        let view = ring.view();
        let (x, v, n) = (view.positions, view.speeds, view.positions.len());
        if n == 0 {
            return;
        }
        let (cells, len, ell) = (ring.cells(), self.len, self.criteria.ell_plus);
        let asymmetric = self.criteria.mode != LaneChange::Symmetric;
        // A vehicle whose rear is not on an open road yet does not change.
        let rear = if self.open { len - 1 } else { 0 };
        // Bit of the first cell of a vehicle's window, less its front's.
        let shift = PAD as u32 - window.back as u32;
        let base = window.width(0);
        let start = self.start[l];
        // Whether no front of `words` lies in the `width` cells from bit b.
        let free = |words: &[u64], b: usize, width: u32| {
            let (w, s) = (b >> 6, (b & 63) as u32);
            let word = (words[w] >> s) | ((words[w + 1] << 1) << (63 - s));
            word & (u64::MAX >> (64 - width)) == 0
        };
        let one = |i: usize, k: usize, leader: u32, movers: &mut Vec<Wish>| {
            let (h, vi) = (x[i], u32::from(v[i]));
            let t1 = gap_to(h, leader, cells, len) < vi + ell;
            let on = h >= rear;
            let (b, width) = ((h + shift) as usize, base + vi);
            let r = RIGHT && (on & (t1 | asymmetric)) & free(sides[0], b, width);
            let lf = LEFT && (on & t1) & free(sides[1], b, width);
            if r | lf {
                self.mover(l, k, h, r, lf, movers);
            }
        };
        // From cell 0 up: x[start..] then x[..start]; every vehicle but the
        // last in ring order has its leader next to it.
        let last = n - 1;
        let scan = BitsScan {
            cells,
            len,
            ell,
            asymmetric,
            rear,
            shift,
            base,
        };
        for (i0, i1, k0) in [(start, n, 0), (0, start, n - start)] {
            let end = i1.min(last);
            let mut from = i0;
            #[cfg(target_arch = "x86_64")]
            if AVX2 && scan.base + ring.rule().vmax() <= 25 {
                // SAFETY: `AVX2` only where `Near::decide` found the CPU has
                // it; the widths fit the gathered words.
                from = unsafe {
                    simd::scan_bits_avx2::<RIGHT, LEFT>(&scan, x, v, i0, end, sides, |i, r, lf| {
                        self.mover(l, k0 + i - i0, x[i], r, lf, movers)
                    })
                };
            }
            for i in from..end {
                one(i, k0 + i - i0, x[i + 1], movers);
            }
            if (i0..i1).contains(&last) {
                // On an open road nothing lies beyond the end: a leader
                // whose rear is just past it gives the gap K - 1 - x.
                let leader = if self.open { cells - 1 + len } else { x[0] };
                one(last, k0 + last - i0, leader, movers);
            }
        }
    }

    /// The wish of road lane `l`'s `k`-th vehicle from cell 0 up, at cell
    /// `h`, free to change right when `right`, left when `left`.
    #[cold]
    #[inline(never)]
    fn mover(&self, l: usize, k: usize, h: u32, right: bool, left: bool, movers: &mut Vec<Wish>) {
        if right && left && self.criteria.mode == LaneChange::Symmetric {
            // Free on both sides: the larger gap_o decides.
            movers.extend(self.exact(l, k));
            return;
        }
        // Under the asymmetric rules left wins.
        let to = if left { l + 1 } else { l - 1 };
        movers.push(Wish {
            k: k as u32,
            side: if left { 1 } else { -1 },
            rank: self
                .bits
                .map_or_else(|| self.rank(to, h), |b| b[to].rank(h)),
        });
    }

    /// [`Near::decide`] through the window: road lane `l`'s vehicles from
    /// cell 0 up in blocks of `BLOCK`, in `STREAMS` stretches taken in
    /// turns (then the blocks left over); each block's vehicles counted at
    /// once against `WINDOW` fronts of each neighbour from where the
    /// stretch's previous block ended (no search, no branch per vehicle).
    /// A symmetric choice between two free sides goes through
    /// [`Near::exact`]. `AVX2`: count with AVX2 (only where the CPU has
    /// it).
    #[inline(always)]
    fn decide_fast<const AVX2: bool>(
        &self,
        l: usize,
        window: Window,
        movers: &mut Vec<Wish>,
        parts: &mut [Vec<Wish>; STREAMS],
    ) {
        let own = &self.sorted[l];
        let n = own.n;
        if n == 0 {
            return;
        }
        let count = self.lanes.len();
        let sides = [
            (l > 0).then(|| &self.sorted[l - 1]),
            (l + 1 < count).then(|| &self.sorted[l + 1]),
        ];
        // Where the counts of the block starting at vehicle k begin.
        let from = |k: usize| {
            let q = own.x[own.pre + k] - window.back;
            sides.map(|side| side.map_or(0, |o| o.x.partition_point(|&e| e < q)))
        };
        let blocks = n.div_ceil(BLOCK);
        let per = blocks / STREAMS;
        let mut at = [[0usize; 2]; STREAMS];
        for (s, (at, part)) in at.iter_mut().zip(parts.iter_mut()).enumerate() {
            part.clear();
            if per > 0 {
                *at = from(s * per * BLOCK);
            }
        }
        for b in 0..per {
            for (s, (at, part)) in at.iter_mut().zip(parts.iter_mut()).enumerate() {
                self.block::<AVX2>(l, window, &sides, (s * per + b) * BLOCK, at, part);
            }
        }
        for part in parts.iter() {
            movers.extend_from_slice(part);
        }
        let rest = STREAMS * per;
        if rest < blocks {
            let mut at = from(rest * BLOCK);
            for b in rest..blocks {
                self.block::<AVX2>(l, window, &sides, b * BLOCK, &mut at, movers);
            }
        }
    }

    /// The wishes of road lane `l`'s vehicles `k0..k0 + BLOCK` from cell
    /// 0 up (fewer in its last block) into `movers`, each neighbour's
    /// fronts read from `at` on (moved on past the block).
    #[inline(always)]
    fn block<const AVX2: bool>(
        &self,
        l: usize,
        window: Window,
        sides: &[Option<&SortedLane>; 2],
        k0: usize,
        at: &mut [usize; 2],
        movers: &mut Vec<Wish>,
    ) {
        let own = &self.sorted[l];
        let base = own.pre + k0;
        let mut h: [i32; BLOCK] = own.x[base..base + BLOCK].try_into().expect("a block");
        let mut next: [i32; BLOCK] = own.x[base + 1..base + 1 + BLOCK]
            .try_into()
            .expect("a block");
        let mut v: [u8; BLOCK] = own.v[k0..k0 + BLOCK].try_into().expect("a block");
        let valid = (own.n - k0).min(BLOCK);
        if valid < BLOCK {
            // The last block: its last vehicle stands in for the missing.
            for u in valid..BLOCK {
                (h[u], next[u], v[u]) = (h[valid - 1], next[valid - 1], v[valid - 1]);
            }
        }
        let (len, ell) = (self.len as i32, self.criteria.ell_plus as i32);
        // Everything per vehicle as 0 or 1 in lanes of i32, so that the
        // block stays one vector. The last vehicle's leader lies beyond
        // the road lane's last cell: on a ring the front repeated there
        // (or, with none in the first BIAS cells, i32::MAX: then its gap
        // exceeds any look-ahead, as the true one does), on an open road
        // the leader just past its end.
        let (mut q, mut t, mut t1) = ([0i32; BLOCK], [0i32; BLOCK], [0i32; BLOCK]);
        for u in 0..BLOCK {
            let vu = i32::from(v[u]);
            t1[u] = i32::from(next[u] - h[u] - len < vu + ell);
            q[u] = h[u] - window.back;
            t[u] = h[u] + window.ahead + vu + 1;
        }
        // Per side: the neighbour's fronts below q from `at` on, and
        // whether the first at or past q lies at or past t (cells q..t
        // free): counted in its window, or, where the window runs out
        // below q (more fronts than it holds), one vehicle after the other.
        let (mut below, mut free) = ([[0i32; BLOCK]; 2], [[0i32; BLOCK]; 2]);
        let start = *at;
        for d in 0..2 {
            let Some(o) = sides[d] else { continue };
            let w: &[i32; WINDOW] = o.x[at[d]..at[d] + WINDOW].try_into().expect("a window");
            (below[d], free[d]) = counts::<AVX2>(w, &q, &t);
            if below[d][BLOCK - 1] as usize == WINDOW {
                let mut j = at[d];
                for u in 0..BLOCK {
                    // The fronts end with i32::MAX, above every q.
                    while o.x[j] < q[u] {
                        j += 1;
                    }
                    below[d][u] = (j - at[d]) as i32;
                    free[d][u] = i32::from(o.x[j] >= t[u]);
                }
            }
            at[d] += below[d][BLOCK - 1] as usize;
        }
        let symmetric = i32::from(self.criteria.mode == LaneChange::Symmetric);
        let (open, rear) = (i32::from(self.open), BIAS + len - 1);
        let (mut right, mut left) = ([0i32; BLOCK], [0i32; BLOCK]);
        let mut any = 0;
        for u in 0..BLOCK {
            // On an open road a vehicle whose rear is not on the road yet
            // does not change.
            let on = (open ^ 1) | i32::from(h[u] >= rear);
            right[u] = free[0][u] & on & (t1[u] | (symmetric ^ 1));
            left[u] = free[1][u] & on & t1[u];
            any |= right[u] | left[u];
        }
        if any == 0 {
            return;
        }
        for u in 0..valid {
            if right[u] | left[u] == 0 {
                continue;
            }
            if symmetric & right[u] & left[u] == 1 {
                // Free on both sides: the larger gap_o decides.
                movers.extend(self.exact(l, k0 + u));
                continue;
            }
            // Under the asymmetric rules left wins.
            let d = left[u] as usize;
            let o = sides[d].expect("a neighbour where it is free");
            // The neighbour's fronts below q, so below the vehicle's own
            // cell (none lies between).
            movers.push(Wish {
                k: (k0 + u) as u32,
                side: if d == 1 { 1 } else { -1 },
                rank: (start[d] + below[d][u] as usize - o.pre) as u32,
            });
        }
    }
}

/// For each vehicle u of a block: the fronts of `w` (a neighbour's,
/// increasing) below `q[u]`, and 1 if the first front at or past `q[u]`
/// lies at or past `t[u]` (0 if before). `AVX2`: with AVX2 instructions,
/// only inside [`simd::decide_avx2`].
#[inline(always)]
fn counts<const AVX2: bool>(
    w: &[i32; WINDOW],
    q: &[i32; BLOCK],
    t: &[i32; BLOCK],
) -> ([i32; BLOCK], [i32; BLOCK]) {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: `AVX2` is true only in the instantiation that
        // `simd::decide_avx2` compiles, which runs only where AVX2 is.
        return unsafe { simd::counts_avx2(w, q, t) };
    }
    let mut below = [0i32; BLOCK];
    for &e in w {
        for u in 0..BLOCK {
            below[u] += i32::from(e < q[u]);
        }
    }
    let mut free = [0i32; BLOCK];
    for u in 0..BLOCK {
        // Past the window when all of it lies below q: the caller then
        // counts one vehicle after the other.
        free[u] = i32::from(w[below[u] as usize & (WINDOW - 1)] >= t[u]);
    }
    (below, free)
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use super::*;
    use core::arch::x86_64::*;

    /// [`Near::decide_fast`] compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) fn decide_avx2<R: RuleSet>(
        near: &Near<'_, R>,
        l: usize,
        window: Window,
        movers: &mut Vec<Wish>,
        parts: &mut [Vec<Wish>; STREAMS],
    ) {
        near.decide_fast::<true>(l, window, movers, parts);
    }

    /// The fronts `x` (in ring order, vehicle `start` nearest cell 0) into
    /// `words`, which are zero, as [`put`] sets them one by one: each of
    /// the two increasing runs of the ring order, the lower first, sixteen
    /// fronts at a time where they lie in at most three neighbouring words,
    /// else one by one.
    #[target_feature(enable = "avx2")]
    pub(super) fn put_bits_avx2(words: &mut [u64], x: &[u32], start: usize) {
        // A block stores four words from that of its first front on, those
        // past its last front as zeros: the lower run, set first, stores
        // such zeros only into words the higher run has not set yet.
        put_run_avx2(words, &x[start..]);
        put_run_avx2(words, &x[..start]);
    }

    /// [`put_bits_avx2`] for fronts `x` that increase, into `words` that
    /// hold nothing past the word of the first of them.
    #[target_feature(enable = "avx2")]
    fn put_run_avx2(words: &mut [u64], x: &[u32]) {
        let (Some(&first), Some(&last)) = (x.first(), x.last()) else {
            return;
        };
        let word = |p: u32| (p as usize + PAD) >> 6;
        // Every four words stored or loaded below start at the word of a
        // front of `x`.
        assert!(word(last) + 4 <= words.len(), "bitmap too short");
        let n = x.len();
        // The four words last stored, from word `at` on, kept in a
        // register: the next block's first word takes their bits of it (a
        // load would wait for the store it overlaps).
        let mut at = word(first);
        // SAFETY: four words from the word of a front (the assert).
        let mut prev = unsafe { _mm256_loadu_si256(words.as_ptr().add(at).cast()) };
        let mut i = 0;
        while i + 16 <= n {
            // SAFETY: i + 15 < n.
            let (x0, x15) = unsafe { (*x.get_unchecked(i), *x.get_unchecked(i + 15)) };
            let (w0, w15) = (word(x0), word(x15));
            if w15 - w0 > 2 {
                for &p in &x[i..i + 16] {
                    set_front(words, p);
                }
                at = w15;
                // SAFETY: as above.
                prev = unsafe { _mm256_loadu_si256(words.as_ptr().add(at).cast()) };
                i += 16;
                continue;
            }
            // Word w0 of those stored from `at` (none when four or more on:
            // beyond its block's last front a block stores zeros).
            let d = (w0 - at).min(4);
            // SAFETY: loads of x[i..i + 16] with i + 16 <= n, of the tables'
            // rows (d <= 4); a store of four words from the word of a front.
            unsafe {
                let bits = block_words(x.as_ptr().add(i), w0);
                let take = _mm256_loadu_si256(CARRY_INDEX[d].as_ptr().cast());
                let keep = _mm256_loadu_si256(CARRY_KEEP[d].as_ptr().cast());
                let carry = _mm256_and_si256(_mm256_permutevar8x32_epi32(prev, take), keep);
                prev = _mm256_or_si256(bits, carry);
                _mm256_storeu_si256(words.as_mut_ptr().add(w0).cast(), prev);
            }
            at = w0;
            i += 16;
        }
        for &p in &x[i..] {
            set_front(words, p);
        }
    }

    /// Sets the bit of front `p` in `words`, whatever they hold.
    fn set_front(words: &mut [u64], p: u32) {
        let b = p as usize + PAD;
        words[b >> 6] |= 1 << (b & 63);
    }

    /// Per distance d of a block's first word from the words last stored,
    /// the indices of the 32-bit lanes that bring word d of those into the
    /// first 64-bit lane.
    const CARRY_INDEX: [[i32; 8]; 5] = {
        let mut t = [[0; 8]; 5];
        let mut d = 0;
        while d < 4 {
            t[d][0] = 2 * d as i32;
            t[d][1] = 2 * d as i32 + 1;
            d += 1;
        }
        t
    };

    /// Per distance d as in [`CARRY_INDEX`], the mask that keeps that word
    /// (nothing at four words or more).
    const CARRY_KEEP: [[i32; 8]; 5] = {
        let mut t = [[0; 8]; 5];
        let mut d = 0;
        while d < 4 {
            t[d][0] = -1;
            t[d][1] = -1;
            d += 1;
        }
        t
    };

    /// The bits of the sixteen increasing fronts from `x` in the words
    /// `w0`, `w0 + 1` and `w0 + 2`, all of which lie there, as the first
    /// three 64-bit lanes (the fourth zero): each front's bit shifted out
    /// of a 64-bit lane once per word (a shift of 64 or more gives zero, so
    /// each bit lands in exactly one word), the lanes of each word joined.
    ///
    /// # Safety
    /// `x` points to sixteen values; AVX2 is enabled.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn block_words(x: *const u32, w0: usize) -> __m256i {
        // SAFETY: two loads of eight values from x.
        unsafe {
            let one = _mm256_set1_epi64x(1);
            let low = _mm256_set1_epi64x(0xFFFF_FFFF);
            let word = _mm256_set1_epi64x(64);
            let two_words = _mm256_set1_epi64x(128);
            // Each front's bit counted from word w0's first (0..192).
            let base = _mm256_set1_epi32((w0 * 64 - PAD) as i32);
            let mut w = [_mm256_setzero_si256(); 3];
            for e in 0..2 {
                let r = _mm256_sub_epi32(_mm256_loadu_si256(x.add(8 * e).cast()), base);
                // The even fronts' counts, then the odd ones', as 64-bit
                // lanes.
                for q in [_mm256_and_si256(r, low), _mm256_srli_epi64::<32>(r)] {
                    w[0] = _mm256_or_si256(w[0], shift_left(one, q));
                    w[1] = _mm256_or_si256(w[1], shift_left(one, _mm256_sub_epi64(q, word)));
                    w[2] = _mm256_or_si256(w[2], shift_left(one, _mm256_sub_epi64(q, two_words)));
                }
            }
            // Each word's four lanes joined, the three side by side: first
            // within the 128-bit halves, then the halves.
            let zero = _mm256_setzero_si256();
            let pair = _mm256_or_si256(
                _mm256_unpacklo_epi64(w[0], w[1]),
                _mm256_unpackhi_epi64(w[0], w[1]),
            );
            let third = _mm256_or_si256(
                _mm256_unpacklo_epi64(w[2], zero),
                _mm256_unpackhi_epi64(w[2], zero),
            );
            _mm256_or_si256(
                _mm256_permute2x128_si256::<0x20>(pair, third),
                _mm256_permute2x128_si256::<0x31>(pair, third),
            )
        }
    }

    /// `vpsllvq`: each 64-bit lane of `a` shifted left by that of
    /// `count`, zero for counts of 64 or more. Written out because the
    /// compiler, given the intrinsic, also masks the lanes whose counts it
    /// cannot bound, which the instruction does itself.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn shift_left(a: __m256i, count: __m256i) -> __m256i {
        let out;
        // SAFETY: a register-only instruction of AVX2, which the callers
        // enable.
        unsafe {
            std::arch::asm!(
                "vpsllvq {out}, {a}, {count}",
                out = lateout(ymm_reg) out,
                a = in(ymm_reg) a,
                count = in(ymm_reg) count,
                options(pure, nomem, nostack, preserves_flags),
            )
        };
        out
    }

    /// [`counts_below`] with the popcnt instruction.
    #[target_feature(enable = "popcnt")]
    pub(super) fn counts_below_popcnt(words: &[u64], below: &mut Vec<u32>) {
        counts_below(words, below);
    }

    /// [`Near::decide_bits`] compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) fn decide_bits_avx2<R: RuleSet>(
        near: &Near<'_, R>,
        l: usize,
        window: Window,
        sides: [&[u64]; 2],
        movers: &mut Vec<Wish>,
    ) {
        near.decide_bits_with::<true>(l, window, sides, movers);
    }

    /// The dense path's test for the vehicles `i0..end` of a road lane in
    /// ring order (each with its leader at the next index), eight at a
    /// time: each vehicle's window of the neighbours' bits gathered as a
    /// 32-bit word from its byte (windows of at most 25 cells). Calls
    /// `mover(i, right, left)` for every vehicle free to change, in order;
    /// returns where the vehicles left for one by one begin.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn scan_bits_avx2<const RIGHT: bool, const LEFT: bool>(
        scan: &BitsScan,
        x: &[u32],
        v: &[u8],
        i0: usize,
        end: usize,
        sides: [&[u64]; 2],
        mut mover: impl FnMut(usize, bool, bool),
    ) -> usize {
        let mut i = i0;
        // SAFETY: loads of x[i..i + 9] and v[i..i + 8] with i + 8 <= end < x.len()
        // (v as long); the gathers read 4 bytes from byte (front + shift) / 8,
        // the shuffles' loads 16 bytes from the first vehicle's, of bitmaps
        // of (K + 2 PAD) / 64 + 3 words, with fronts below K and shift at
        // most PAD.
        unsafe {
            let cells = _mm256_set1_epi32(scan.cells as i32);
            let len = _mm256_set1_epi32(scan.len as i32);
            let ell = _mm256_set1_epi32(scan.ell as i32);
            let rear = _mm256_set1_epi32(scan.rear as i32 - 1);
            let shift = _mm256_set1_epi32(scan.shift as i32);
            let top = _mm256_set1_epi32(32 - scan.base as i32);
            let seven = _mm256_set1_epi32(7);
            let ones = _mm256_set1_epi32(-1);
            let asym = _mm256_set1_epi32(-i32::from(scan.asymmetric));
            let zero = _mm256_setzero_si256();
            let twelve = _mm256_set1_epi32(12);
            // Each dword's low byte into all four of its bytes, then + 0..3.
            let spread = _mm256_set_epi8(
                12, 12, 12, 12, 8, 8, 8, 8, 4, 4, 4, 4, 0, 0, 0, 0, 12, 12, 12, 12, 8, 8, 8, 8, 4,
                4, 4, 4, 0, 0, 0, 0,
            );
            let steps = _mm256_set1_epi32(0x0302_0100);
            let bytes = |d: usize| sides[d].as_ptr().cast::<i32>();
            while i + 8 <= end {
                let h = _mm256_loadu_si256(x.as_ptr().add(i).cast());
                let next = _mm256_loadu_si256(x.as_ptr().add(i + 1).cast());
                let vv = _mm256_cvtepu8_epi32(_mm_loadl_epi64(v.as_ptr().add(i).cast()));
                // gap = next - h - L, plus K where the leader wrapped.
                let wrapped = _mm256_andnot_si256(_mm256_cmpgt_epi32(next, h), cells);
                let gap =
                    _mm256_add_epi32(_mm256_sub_epi32(_mm256_sub_epi32(next, h), len), wrapped);
                let t1 = _mm256_cmpgt_epi32(_mm256_add_epi32(vv, ell), gap);
                let on = _mm256_cmpgt_epi32(h, rear);
                let b = _mm256_add_epi32(h, shift);
                let byte = _mm256_srli_epi32::<3>(b);
                let sh = _mm256_and_si256(b, seven);
                // The window's mask: its width's low bits.
                let mask = _mm256_srlv_epi32(ones, _mm256_sub_epi32(top, vv));
                // Where every window's word lies in the 16 bytes from the
                // first one's, its bytes are shuffled out of them, else
                // gathered.
                let first = (*x.get_unchecked(i) + scan.shift) as usize >> 3;
                let rel = _mm256_sub_epi32(byte, _mm256_set1_epi32(first as i32));
                let out = _mm256_or_si256(
                    _mm256_cmpgt_epi32(rel, twelve),
                    _mm256_cmpgt_epi32(zero, rel),
                );
                let near = _mm256_testz_si256(out, out) == 1;
                let pick = _mm256_add_epi32(_mm256_shuffle_epi8(rel, spread), steps);
                let free = |d: usize| {
                    let w = if near {
                        let src = _mm_loadu_si128(bytes(d).cast::<u8>().add(first).cast());
                        _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(src), pick)
                    } else {
                        _mm256_i32gather_epi32::<1>(bytes(d), byte)
                    };
                    let w = _mm256_and_si256(_mm256_srlv_epi32(w, sh), mask);
                    _mm256_cmpeq_epi32(w, zero)
                };
                let (mut right, mut left) = (zero, zero);
                if RIGHT {
                    right =
                        _mm256_and_si256(_mm256_and_si256(on, _mm256_or_si256(t1, asym)), free(0));
                }
                if LEFT {
                    left = _mm256_and_si256(_mm256_and_si256(on, t1), free(1));
                }
                let r = _mm256_movemask_ps(_mm256_castsi256_ps(right)) as u32;
                let lf = _mm256_movemask_ps(_mm256_castsi256_ps(left)) as u32;
                let mut any = r | lf;
                while any != 0 {
                    let u = any.trailing_zeros();
                    mover(i + u as usize, r >> u & 1 == 1, lf >> u & 1 == 1);
                    any &= any - 1;
                }
                i += 8;
            }
        }
        i
    }

    /// [`counts`] in AVX2 registers: the eight vehicles in one vector,
    /// each front broadcast and compared with all of them, the first
    /// front at or past q picked by its count from the two halves of the
    /// window.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn counts_avx2(
        w: &[i32; WINDOW],
        q: &[i32; BLOCK],
        t: &[i32; BLOCK],
    ) -> ([i32; BLOCK], [i32; BLOCK]) {
        const { assert!(BLOCK == 8 && WINDOW == 16) };
        // SAFETY: every load and store is of 8 i32s inside the arrays
        // given (lengths fixed by their types); AVX2 is enabled here.
        unsafe {
            let qv = _mm256_loadu_si256(q.as_ptr().cast());
            let tv = _mm256_loadu_si256(t.as_ptr().cast());
            // q > e: -1, so subtracting counts it; four sums side by side,
            // so that no chain runs through all sixteen.
            let mut sums = [_mm256_setzero_si256(); 4];
            for (j, &e) in w.iter().enumerate() {
                let c = _mm256_cmpgt_epi32(qv, _mm256_set1_epi32(e));
                sums[j % 4] = _mm256_add_epi32(sums[j % 4], c);
            }
            let below = _mm256_sub_epi32(
                _mm256_setzero_si256(),
                _mm256_add_epi32(
                    _mm256_add_epi32(sums[0], sums[1]),
                    _mm256_add_epi32(sums[2], sums[3]),
                ),
            );
            let lo = _mm256_loadu_si256(w.as_ptr().cast());
            let hi = _mm256_loadu_si256(w.as_ptr().add(8).cast());
            let from_hi = _mm256_cmpgt_epi32(below, _mm256_set1_epi32(7));
            let first = _mm256_blendv_epi8(
                _mm256_permutevar8x32_epi32(lo, below),
                _mm256_permutevar8x32_epi32(hi, below),
                from_hi,
            );
            // first >= t: not t > first.
            let before = _mm256_cmpgt_epi32(tv, first);
            let free = _mm256_andnot_si256(before, _mm256_set1_epi32(1));
            let (mut b, mut f) = ([0i32; BLOCK], [0i32; BLOCK]);
            _mm256_storeu_si256(b.as_mut_ptr().cast(), below);
            _mm256_storeu_si256(f.as_mut_ptr().cast(), free);
            (b, f)
        }
    }
}

/// The measurements of a road from its road lanes': N and K summed, so
/// density and flow are per road lane on average.
fn combine(lanes: impl Iterator<Item = Measurement>) -> Measurement {
    lanes.fold(Measurement::default(), |a, m| Measurement {
        step: m.step,
        vehicles: a.vehicles + m.vehicles,
        cells: a.cells + m.cells,
        sum_speed: a.sum_speed + m.sum_speed,
        stopped: a.stopped + m.stopped,
    })
}

/// The index of the vehicle nearest cell 0 of a road lane in ring order
/// (increasing with at most one wrap).
fn rotation(x: &[u32]) -> usize {
    if x.is_empty() {
        0
    } else {
        x.partition_point(|&p| p >= x[0]) % x.len()
    }
}

/// The ring index of the `k`-th vehicle from cell 0 up of a road lane of
/// `n` vehicles whose vehicle nearest cell 0 is `start` (`start`, `k` below
/// `n`): `(start + k) mod n` without a division.
#[inline(always)]
fn index(start: usize, n: usize, k: usize) -> usize {
    let j = start + k;
    if j >= n { j - n } else { j }
}

/// Empty cells between a front at `x` and the rear of a leader of `len`
/// cells with its front at `next` on a ring of `cells` (`next == x`: the
/// vehicle is alone), as the engine counts them.
#[inline(always)]
fn gap_to(x: u32, next: u32, cells: u32, len: u32) -> u32 {
    let d = next.wrapping_sub(x).wrapping_sub(len);
    if next > x { d } else { d.wrapping_add(cells) }
}

/// A road lane's lane changes this step (scratch).
#[derive(Debug, Clone, Default)]
struct LaneEdit {
    /// Whether a vehicle leaves or enters the road lane.
    touched: bool,
    /// The vehicles entering it, in order of position.
    incoming: Vec<Mover>,
}

/// Where a rebuilt road lane's vehicles go (scratch, swapped with the
/// ring's, so that the next road lane rebuilt on this thread writes to
/// the arrays this one was read from, still in cache).
#[derive(Debug, Clone, Default)]
struct Spare {
    x: Vec<u32>,
    v: Vec<u8>,
    s: Vec<u8>,
    id: Vec<u64>,
    /// A rebuild in place's runs of stayers and incomers' places.
    runs: Vec<Run>,
    places: Vec<usize>,
}

impl Spare {
    /// Room for `n` vehicles (states only for a rule that keeps them,
    /// identities only on open roads), so that lane changes do not
    /// allocate.
    fn with_room(n: usize, open: bool, states: bool) -> Self {
        Self {
            x: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
            s: Vec::with_capacity(if states { n } else { 0 }),
            id: Vec::with_capacity(if open { n } else { 0 }),
            runs: Vec::new(),
            places: Vec::new(),
        }
    }

    /// Rebuilds `ring` (its vehicle nearest cell 0 at `start`, `movers`
    /// its vehicles' wishes) from runs of stayers copied whole between the
    /// vehicles that leave and those that come in (`incoming`), each
    /// incomer placed by the rank of its cell among the stayers'; `all` is
    /// the road's vehicles.
    fn rebuild<R: RuleSet>(&mut self, ring: &mut Ring<R>, change: &Change<'_>) {
        if !self.rebuild_in_place(ring, change) {
            self.rebuild_by_copy(ring, change);
        }
    }

    /// [`Spare::rebuild`] into these arrays, then swapped with the ring's.
    fn rebuild_by_copy<R: RuleSet>(&mut self, ring: &mut Ring<R>, change: &Change<'_>) {
        let Change {
            start,
            movers,
            incoming,
            open,
            all,
        } = *change;
        {
            let lane = Sorted::of(ring, start);
            let view = ring.view();
            let ids = ring.ids().unwrap_or(&[]);
            let (nx, nv) = (&mut self.x, &mut self.v);
            let (ns, ni) = (&mut self.s, &mut self.id);
            // At most one allocation per buffer in a run: then each holds
            // room for every vehicle of the road.
            nx.clear();
            nx.reserve(all);
            nv.clear();
            nv.reserve(all);
            ns.clear();
            if R::LEADER {
                ns.reserve(all);
            }
            ni.clear();
            if open {
                ni.reserve(all);
            }
            let mut out = Out { nx, nv, ns, ni };
            let copy = |k0: usize, k1: usize, out: &mut Out<'_>| {
                lane.copy(view.positions, k0, k1, out.nx);
                lane.copy(view.speeds, k0, k1, out.nv);
                if R::LEADER {
                    lane.copy(ring.states(), k0, k1, out.ns);
                }
                if open {
                    lane.copy(ids, k0, k1, out.ni);
                }
            };
            let n = view.positions.len();
            new_order(n, movers, incoming, |piece| match piece {
                Piece::Stayers(k0, k1) => copy(k0, k1, &mut out),
                Piece::Incomer(m) => {
                    let m = &incoming[m];
                    out.nx.push(m.x);
                    out.nv.push(m.v);
                    if R::LEADER {
                        out.ns.push(m.state);
                    }
                    if open {
                        out.ni.push(m.id);
                    }
                }
            });
        }
        ring.swap_vehicles(&mut self.x, &mut self.v, &mut self.s, &mut self.id);
    }
}

impl Spare {
    /// [`Spare::rebuild`] in the road lane's own arrays, where the part of
    /// them that the order from cell 0 up moves to the other end (the
    /// vehicles that wrapped past cell 0 since the road lane was last in
    /// that order, or those before them) is at most `IN_PLACE` vehicles:
    /// that part is set aside, the runs of the rest move within the arrays
    /// (those moving down in increasing order, then those moving up in
    /// decreasing order, so that none overwrites one still to move), then
    /// the part set aside and the incomers go to their places. Returns
    /// whether it did (else nothing changed).
    fn rebuild_in_place<R: RuleSet>(&mut self, ring: &mut Ring<R>, change: &Change<'_>) -> bool {
        let (n, start, incoming) = (ring.vehicles(), change.start, change.incoming);
        // From cell 0 up, vehicles 0..w are those at start..n, w..n those
        // at 0..start.
        let w = n - start;
        if w.min(start) > IN_PLACE {
            return false;
        }
        // The runs of stayers (each within one of the two parts) and each
        // incomer's new place.
        let (runs, places) = (&mut self.runs, &mut self.places);
        runs.clear();
        places.clear();
        let mut j = 0;
        let mut run = |k0: usize, k1: usize, j: &mut usize| {
            for (a, b) in [(k0, k1.min(w)), (k0.max(w), k1)] {
                if a < b {
                    runs.push(Run {
                        k0: a,
                        k1: b,
                        j0: *j,
                    });
                    *j += b - a;
                }
            }
        };
        new_order(n, change.movers, incoming, |piece| match piece {
            Piece::Stayers(k0, k1) => run(k0, k1, &mut j),
            Piece::Incomer(_) => {
                places.push(j);
                j += 1;
            }
        });
        let plan = Plan {
            n,
            n_new: j,
            start,
            all: change.all,
            runs,
            places,
        };
        let (x, v, s, id) = ring.vehicles_mut();
        plan.apply(x, &mut self.x, |m| incoming[m].x);
        plan.apply(v, &mut self.v, |m| incoming[m].v);
        if R::LEADER {
            plan.apply(s, &mut self.s, |m| incoming[m].state);
        }
        if change.open {
            plan.apply(id, &mut self.id, |m| incoming[m].id);
        }
        ring.vehicles_changed();
        true
    }
}

/// What a road lane's rebuild is given.
#[derive(Debug, Clone, Copy)]
struct Change<'a> {
    /// The index of its vehicle nearest cell 0.
    start: usize,
    /// Its vehicles' wishes (those with a side leave).
    movers: &'a [Wish],
    /// Its incomers, in order of position.
    incoming: &'a [Mover],
    /// Whether it is an open road (its vehicles have identities).
    open: bool,
    /// The road's vehicles, room for which each array gets once.
    all: usize,
}

/// A piece of a changed road lane's new order from cell 0 up.
#[derive(Debug, Clone, Copy)]
enum Piece {
    /// Its stayers `k0..k1` (from cell 0 up, of the old order).
    Stayers(usize, usize),
    /// Incomer `m` (its index among the incomers).
    Incomer(usize),
}

/// The new order of a changed road lane of `n` vehicles, `movers` its
/// vehicles' wishes, `incoming` its incomers in order of position: runs of
/// stayers between the vehicles that leave, each incomer before the first
/// stayer beyond its cell (which no vehicle of this road lane held), the
/// count of this road lane's fronts below it.
fn new_order(n: usize, movers: &[Wish], incoming: &[Mover], mut piece: impl FnMut(Piece)) {
    let mut leavers = movers.iter().filter(|w| w.side != 0).map(|w| w.k as usize);
    let (mut cur, mut leaver, mut m) = (0, leavers.next(), 0);
    loop {
        match (incoming.get(m).map(|i| i.rank as usize), leaver) {
            (Some(k_in), l) if l.is_none_or(|l| k_in <= l) => {
                piece(Piece::Stayers(cur, k_in));
                piece(Piece::Incomer(m));
                m += 1;
                cur = k_in;
            }
            (_, Some(l)) => {
                piece(Piece::Stayers(cur, l));
                cur = l + 1;
                leaver = leavers.next();
            }
            (_, None) => {
                piece(Piece::Stayers(cur, n));
                return;
            }
        }
    }
}

/// The most vehicles a rebuild in place sets aside.
const IN_PLACE: usize = 4096;

/// A run of stayers of a rebuild in place: vehicles `k0..k1` from cell 0
/// up, all in one of the two parts of the arrays, to places `j0..`.
#[derive(Debug, Clone, Copy)]
struct Run {
    k0: usize,
    k1: usize,
    j0: usize,
}

/// Where a rebuild in place moves what.
struct Plan<'a> {
    n: usize,
    n_new: usize,
    start: usize,
    /// The road's vehicles, room for which each array gets once.
    all: usize,
    runs: &'a [Run],
    places: &'a [usize],
}

impl Plan<'_> {
    /// Rebuilds one per-vehicle array `a` (ring order, its vehicle nearest
    /// cell 0 at `start`) with `aside` as room for the part set aside and
    /// `incomer(m)` the value of incomer m.
    fn apply<T: Copy + Default>(
        &self,
        a: &mut Vec<T>,
        aside: &mut Vec<T>,
        incomer: impl Fn(usize) -> T,
    ) {
        let (n, start) = (self.n, self.start);
        let w = n - start;
        // Set aside the smaller part: the vehicles from cell 0 up before w
        // (at start..n), or from w on (at 0..start).
        let first_aside = w <= start;
        aside.clear();
        aside.extend_from_slice(if first_aside {
            &a[start..n]
        } else {
            &a[..start]
        });
        a.reserve(self.all.saturating_sub(a.len()));
        if self.n_new > n {
            a.resize(self.n_new, T::default());
        }
        let old = |k: usize| if k < w { start + k } else { k - w };
        let moving = |r: &&Run| (r.k0 < w) != first_aside;
        for r in self.runs.iter().filter(moving) {
            let o = old(r.k0);
            if r.j0 < o {
                a.copy_within(o..o + r.k1 - r.k0, r.j0);
            }
        }
        for r in self.runs.iter().rev().filter(moving) {
            let o = old(r.k0);
            if r.j0 > o {
                a.copy_within(o..o + r.k1 - r.k0, r.j0);
            }
        }
        for r in self.runs.iter().filter(|r| !moving(r)) {
            let t = if first_aside { r.k0 } else { r.k0 - w };
            a[r.j0..r.j0 + r.k1 - r.k0].copy_from_slice(&aside[t..t + r.k1 - r.k0]);
        }
        for (m, &j) in self.places.iter().enumerate() {
            a[j] = incomer(m);
        }
        a.truncate(self.n_new);
    }
}

/// The arrays a rebuild appends to.
struct Out<'a> {
    nx: &'a mut Vec<u32>,
    nv: &'a mut Vec<u8>,
    ns: &'a mut Vec<u8>,
    ni: &'a mut Vec<u64>,
}

/// A road lane's positions in order from cell 0 up.
struct Sorted<'a> {
    x: &'a [u32],
    start: usize,
    cells: i64,
}

impl<'a> Sorted<'a> {
    fn of<R: RuleSet>(ring: &'a Ring<R>, start: usize) -> Self {
        Self {
            x: ring.view().positions,
            start,
            cells: i64::from(ring.cells()),
        }
    }

    #[inline(always)]
    fn at(&self, k: usize) -> i64 {
        i64::from(self.x[index(self.start, self.x.len(), k)])
    }

    /// Appends the values of the vehicles `k0..k1` (from cell 0 up) of
    /// `of`, one of this road lane's per-vehicle arrays, to `to`: at most
    /// two slices, since the order from cell 0 up wraps once.
    fn copy<T: Copy>(&self, of: &[T], k0: usize, k1: usize, to: &mut Vec<T>) {
        let (n, s) = (self.x.len(), self.start);
        if k0 >= k1 {
            return;
        }
        if s + k1 <= n {
            to.extend_from_slice(&of[s + k0..s + k1]);
        } else if s + k0 >= n {
            to.extend_from_slice(&of[s + k0 - n..s + k1 - n]);
        } else {
            to.extend_from_slice(&of[s + k0..]);
            to.extend_from_slice(&of[..s + k1 - n]);
        }
    }
}

/// A vehicle changing into a road lane.
#[derive(Debug, Clone, Copy)]
struct Mover {
    x: u32,
    v: u8,
    state: u8,
    id: u64,
    /// The fronts of the road lane it changes into below its cell.
    rank: u32,
}

/// A vehicle that wants to change lanes: its place from cell 0 up in its
/// road lane, its side (+1 left, -1 right, 0 a move cancelled by a
/// conflict) and the fronts below its cell in the road lane of that side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Wish {
    k: u32,
    side: i8,
    rank: u32,
}

/// The vehicles coming into a road lane from its right and its left
/// neighbour, merged in order of position.
struct Incoming<'a, R: RuleSet> {
    sides: [Option<Side<'a, R>>; 2],
}

/// The movers of one neighbouring road lane towards the one rebuilt.
struct Side<'a, R: RuleSet> {
    lane: Sorted<'a>,
    ring: &'a Ring<R>,
    movers: &'a [Wish],
    /// The direction that brings a mover here.
    want: i8,
    next: usize,
}

impl<'a, R: RuleSet> Side<'a, R> {
    /// The next mover this way.
    fn peek(&mut self) -> Option<Mover> {
        while self.next < self.movers.len() {
            let Wish { k, side, rank } = self.movers[self.next];
            if side == self.want {
                let n = self.lane.x.len();
                let i = index(self.lane.start, n, k as usize);
                let view = self.ring.view();
                return Some(Mover {
                    x: view.positions[i],
                    v: view.speeds[i],
                    state: self.ring.states().get(i).copied().unwrap_or(0),
                    id: self
                        .ring
                        .ids()
                        .and_then(|ids| ids.get(i).copied())
                        .unwrap_or(0),
                    rank,
                });
            }
            self.next += 1;
        }
        None
    }
}

type SideOf<'a, R> = Option<(Sorted<'a>, &'a Ring<R>, &'a [Wish])>;

impl<'a, R: RuleSet> Incoming<'a, R> {
    /// From the right neighbour (moving left, +1) and the left one (-1).
    fn new(right: SideOf<'a, R>, left: SideOf<'a, R>) -> Self {
        let side = |s: SideOf<'a, R>, want| {
            s.map(|(lane, ring, movers)| Side {
                lane,
                ring,
                movers,
                want,
                next: 0,
            })
        };
        Self {
            sides: [side(right, 1), side(left, -1)],
        }
    }

    /// Which side's mover comes first, and it.
    fn first(&mut self) -> Option<(usize, Mover)> {
        let a = self.sides[0].as_mut().and_then(Side::peek);
        let b = self.sides[1].as_mut().and_then(Side::peek);
        match (a, b) {
            (Some(a), Some(b)) => Some(if a.x < b.x { (0, a) } else { (1, b) }),
            (Some(a), None) => Some((0, a)),
            (None, Some(b)) => Some((1, b)),
            (None, None) => None,
        }
    }

    /// The next incomer in order of position.
    fn peek(&mut self) -> Option<Mover> {
        self.first().map(|(_, m)| m)
    }

    /// Past the incomer [`Incoming::peek`] gave.
    fn advance(&mut self) {
        if let Some((s, _)) = self.first()
            && let Some(side) = self.sides[s].as_mut()
        {
            side.next += 1;
        }
    }
}

/// Time averages per road lane over the measured steps, from exact
/// integer totals (as [`crate::Averages`]).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LaneAverages {
    /// Measured steps T.
    pub steps: u64,
    /// Each road lane's density N_l / K, rightmost first.
    pub densities: Vec<f64>,
    /// Each road lane's flow sum(v_l) / K.
    pub flows: Vec<f64>,
    /// Each road lane's space-mean speed sum(v_l) / N_l over its vehicle
    /// steps (0 for a road lane that stayed empty).
    pub mean_speeds: Vec<f64>,
    /// Lane changes in the measured steps.
    pub lane_changes: u64,
    /// Lane changes per measured step.
    pub lane_changes_per_step: f64,
    /// Lane changes per measured step and vehicle.
    pub lane_changes_per_vehicle: f64,
}

/// Accumulates a multi-lane road's measured steps per road lane.
#[derive(Debug, Clone, Default)]
pub struct LaneAccumulator {
    steps: u64,
    cells: u64,
    vehicles: Vec<u128>,
    speed: Vec<u128>,
    changes: u64,
    vehicle_steps: u128,
}

impl LaneAccumulator {
    /// Adds the road's latest step.
    pub fn push<R: RuleSet>(&mut self, road: &MultiLane<R>) {
        self.push_measured(road.lane_measurements(), road.lane_changes());
    }

    /// Adds a step given by each road lane's measurements and the lane
    /// changes that led to it (a recorded step, when a resumed run
    /// rebuilds its averages).
    pub fn push_measured(&mut self, lanes: &[Measurement], changes: u64) {
        self.vehicles.resize(lanes.len(), 0);
        self.speed.resize(lanes.len(), 0);
        for (l, m) in lanes.iter().enumerate() {
            self.vehicles[l] += u128::from(m.vehicles);
            self.speed[l] += u128::from(m.sum_speed);
            self.vehicle_steps += u128::from(m.vehicles);
            self.cells = m.cells;
        }
        self.changes += changes;
        self.steps += 1;
    }

    /// The averages so far (empty lists before any step).
    pub fn averages(&self) -> LaneAverages {
        let per = |total: u128, by: u128| {
            if by == 0 {
                0.0
            } else {
                total as f64 / by as f64
            }
        };
        let cell_steps = u128::from(self.cells) * u128::from(self.steps);
        LaneAverages {
            steps: self.steps,
            densities: self.vehicles.iter().map(|&n| per(n, cell_steps)).collect(),
            flows: self.speed.iter().map(|&s| per(s, cell_steps)).collect(),
            mean_speeds: self
                .speed
                .iter()
                .zip(&self.vehicles)
                .map(|(&s, &n)| per(s, n))
                .collect(),
            lane_changes: self.changes,
            lane_changes_per_step: per(u128::from(self.changes), u128::from(self.steps)),
            lane_changes_per_vehicle: per(u128::from(self.changes), self.vehicle_steps),
        }
    }
}

/// Runs `warmup` unmeasured then `steps` measured steps of a multi-lane
/// road, calling `observe` after every step (it may return `false` to stop
/// early), as [`crate::run()`] does for one ring: the whole road's averages
/// (density and flow per road lane on average) and each road lane's.
pub fn run_road<R: RuleSet>(
    road: &mut MultiLane<R>,
    warmup: u64,
    steps: u64,
    mut observe: impl FnMut(&MultiLane<R>, &Measurement) -> bool,
) -> (crate::Averages, LaneAverages) {
    let mut acc = crate::Accumulator::starting_at(&road.measure());
    let mut lanes = LaneAccumulator::default();
    for i in road.step_count()..warmup.saturating_add(steps) {
        let m = road.step();
        if i >= warmup {
            acc.push(&m);
            lanes.push(road);
        }
        if !observe(road, &m) {
            break;
        }
    }
    (acc.averages(), lanes.averages())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Schedule, Vdr};

    /// Draws below `m` of a linear congruential generator from `seed`, for
    /// the random cases.
    fn draws(mut seed: u64) -> impl FnMut(u64) -> u64 {
        move |m| {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) % m
        }
    }

    /// The wishes of every road lane by the fast path and by the criteria
    /// one by one ([`Near::exact`]) on random roads: rings (their ring
    /// order wrapping) and open roads, one- and three-cell vehicles, both
    /// rule sets, look-aheads and look-backs of several lengths, road
    /// lanes far denser than their neighbours (the window's overflow),
    /// empty ones, and every instruction set.
    #[test]
    fn the_fast_path_decides_as_the_criteria_one_by_one() {
        let mut draw = draws(99);
        let (mut fast_paths, mut dense_paths) = (0, 0);
        for case in 0..160 {
            let cells = [256u32, 300, 1000, 4099][case % 4];
            let lanes = 2 + case % 3;
            let len = [1u32, 1, 3][case / 4 % 3];
            let open = case / 12 % 2 == 1;
            let mode = [LaneChange::Symmetric, LaneChange::Asymmetric][case / 24 % 2];
            let rules = LaneChangeRules {
                mode,
                ell_plus: [1, 0, 3][case / 48 % 3],
                ell_o_back: [None, Some(0), Some(20)][case % 3],
                p_change: 1.0,
            };
            let rings: Vec<Ring<Vdr>> = (0..lanes)
                .map(|l| {
                    // Fill from 0 (empty) to every cell a vehicle can take.
                    let fill = [0u64, 2, 10, 40, 100][(case + 3 * l) % 5];
                    let mut x = Vec::new();
                    let mut c = draw(u64::from(len)) as u32;
                    while c + len <= cells {
                        if draw(100) < fill {
                            x.push(c + len - 1);
                            c += len;
                        } else {
                            c += 1;
                        }
                    }
                    let v: Vec<u8> = x.iter().map(|_| draw(6) as u8).collect();
                    let (mut x, mut v) = (x, v);
                    if !open && !x.is_empty() {
                        let s = draw(x.len() as u64) as usize;
                        x.rotate_left(s);
                        v.rotate_left(s);
                    }
                    let rule = Vdr::new(5, Schedule::constant(0.0), Schedule::constant(0.0), false);
                    let mut ring = Ring::new(u64::from(cells), x, v, rule, 1).expect("a lane");
                    if open {
                        ring.set_open(crate::OpenRoad::SHUT).unwrap();
                    }
                    ring.set_length(len).expect("vehicles that fit");
                    ring
                })
                .collect();
            let road = MultiLane::new(rings, &rules, 5);
            let start: Vec<usize> = road
                .lanes
                .iter()
                .map(|r| rotation(r.view().positions))
                .collect();
            fast_paths += usize::from(road.fast.is_some());
            dense_paths += usize::from(road.bits_fit);
            // Both paths' arrays, whichever the road took.
            let (mut sorted, mut bits) = (Vec::new(), Vec::new());
            for r in &road.lanes {
                let (mut s, mut b) = (SortedLane::default(), FrontBits::default());
                s.fill(r, road.fast.is_some());
                b.fill(r, false);
                if Isa::available().contains(&Isa::Avx2) {
                    let mut by_vectors = FrontBits::default();
                    by_vectors.fill(r, true);
                    assert_eq!(by_vectors.words, b.words, "case {case}");
                    assert_eq!(by_vectors.below, b.below, "case {case}");
                }
                sorted.push(s);
                bits.push(b);
            }
            let paths = Isa::available().into_iter().flat_map(|isa| {
                let dense = road.bits_fit.then_some((isa, Some(&bits[..])));
                [(isa, None)].into_iter().chain(dense)
            });
            for (isa, bits) in paths {
                let near = Near {
                    lanes: &road.lanes,
                    sorted: &sorted,
                    start: &start,
                    criteria: road.criteria,
                    fast: road.fast,
                    bits,
                    isa,
                    open: road.open,
                    len: road.len,
                };
                for l in 0..lanes {
                    let (mut got, mut parts) = (Vec::new(), Default::default());
                    near.decide(l, &mut got, &mut parts);
                    let want: Vec<Wish> = (0..road.lanes[l].vehicles())
                        .filter_map(|k| near.exact(l, k))
                        .collect();
                    assert_eq!(
                        got,
                        want,
                        "case {case}: K {cells}, road lane {l} of {lanes}, L {len}, open {open}, {rules:?}, {isa:?}, bits {}",
                        bits.is_some()
                    );
                }
            }
        }
        assert!(fast_paths >= 150, "{fast_paths}");
        assert!(dense_paths >= 150, "{dense_paths}");
    }

    /// A rebuild in place gives the arrays of the rebuild by copy: random
    /// road lanes of 0 to 9000 vehicles, their ring order starting at
    /// cell 0, near either end or in the middle (where a large part would
    /// wrap, and the rebuild in place declines), rings and open roads, with
    /// random leavers and incomers.
    #[test]
    fn a_rebuild_in_place_gives_the_rebuild_by_copy() {
        let mut draw = draws(7);
        let mut in_place = 0;
        for case in 0..300 {
            let n = [0usize, 1, 5, 40, 9000][case % 5];
            let cells = 8 * n as u32 + 64;
            // Fronts from cell 0 up, then rotated: `start` is where the
            // lowest lands, near either end or in the middle.
            let mut x: Vec<u32> = Vec::new();
            let mut c = draw(4) as u32;
            while x.len() < n {
                x.push(c);
                c += 1 + draw(7) as u32;
            }
            let start = match (n, case / 5 % 4) {
                (0, _) => 0,
                (_, 0) => 0,
                (_, 1) => n - 1 - draw(n.min(3) as u64) as usize,
                (_, 2) => draw(n.min(3) as u64) as usize,
                _ => n / 2,
            };
            let open = case % 2 == 1 && start == 0;
            x.rotate_right(start);
            let v: Vec<u8> = x.iter().map(|_| draw(6) as u8).collect();
            let rule = Vdr::new(5, Schedule::constant(0.0), Schedule::constant(0.0), false);
            let mut ring = Ring::new(u64::from(cells), x, v, rule, 3).expect("a lane");
            if open {
                ring.set_open(crate::OpenRoad::SHUT).unwrap();
            }
            // Leavers and incomers at random, incomers in the empty cells.
            let movers: Vec<Wish> = (0..n)
                .filter(|_| draw(10) == 0)
                .map(|k| Wish {
                    k: k as u32,
                    side: 1,
                    rank: 0,
                })
                .collect();
            let at = ring.view().positions;
            let sorted: Vec<u32> = (0..n).map(|k| at[index(start, n, k)]).collect();
            let mut incoming = Vec::new();
            for cell in 0..cells {
                if sorted.binary_search(&cell).is_err() && draw(12) == 0 {
                    let rank = sorted.partition_point(|&p| p < cell) as u32;
                    let id = 1000 + u64::from(cell);
                    incoming.push(Mover {
                        x: cell,
                        v: draw(6) as u8,
                        state: 0,
                        id,
                        rank,
                    });
                }
            }
            let all = n + incoming.len();
            let (mut a, mut b) = (ring.clone(), ring);
            let mut spare = Spare::with_room(all, open, false);
            let change = Change {
                start,
                movers: &movers,
                incoming: &incoming,
                open,
                all,
            };
            let done = spare.rebuild_in_place(&mut a, &change);
            in_place += usize::from(done);
            if !done {
                assert!(start.min(n - start) > IN_PLACE, "case {case}");
                continue;
            }
            let mut spare = Spare::with_room(all, open, false);
            spare.rebuild_by_copy(&mut b, &change);
            assert_eq!(a.view().positions, b.view().positions, "case {case}");
            assert_eq!(a.view().speeds, b.view().speeds, "case {case}");
            assert_eq!(a.ids(), b.ids(), "case {case}");
        }
        assert!(in_place > 200, "{in_place}");
    }

    /// The fronts' bits set with AVX2 are those set one by one: rings
    /// and open roads of 0 to 3000 vehicles of one and two cells, gaps
    /// from none to past four words (so blocks of sixteen lie in one to
    /// three words or further apart), the ring order rotated so that the
    /// wrap falls at either end, in the middle or inside a block, and
    /// fronts at the road's first and last cells.
    #[test]
    fn the_avx2_bits_are_the_bits_set_one_by_one() {
        if !Isa::available().contains(&Isa::Avx2) {
            return;
        }
        let mut draw = draws(11);
        let mut blocks = [0usize; 3];
        for case in 0..400 {
            let len = 1 + (case % 2) as u32;
            let n = [0usize, 1, 15, 16, 17, 33, 700, 3000][case / 2 % 8];
            // The widest gap: none, within a word, a few words, past four.
            let spread = [1u64, 4, 12, 40, 300][case / 16 % 5];
            let mut x: Vec<u32> = Vec::new();
            let mut c = if case % 3 == 0 {
                len - 1
            } else {
                len - 1 + draw(9) as u32
            };
            while x.len() < n {
                x.push(c);
                c += len + draw(spread) as u32;
            }
            // Sometimes a front at the road's last cell; the dense path
            // takes roads of 2 BIAS cells or more (`Window::new`).
            let end = x.last().map_or(0, |&p| p + 1);
            let cells = if case % 5 == 0 {
                end
            } else {
                end + draw(200) as u32
            }
            .max(2 * BIAS as u32);
            let start = match (n, case / 80) {
                (0, _) | (_, 0) => 0,
                (_, 1) => n - 1,
                (_, 2) => n / 2,
                (_, 3) => 1 + draw(n as u64) as usize % n,
                _ => 7 % n,
            };
            let open = case % 7 == 3 && start == 0;
            x.rotate_right(start);
            for h in (0..n.saturating_sub(15)).step_by(16) {
                let (w0, w15) = ((x[h] as usize + PAD) >> 6, (x[h + 15] as usize + PAD) >> 6);
                if x[h + 15] > x[h] {
                    blocks[(w15 - w0).min(2)] += 1;
                }
            }
            let v = vec![0u8; n];
            let rule = Vdr::new(5, Schedule::constant(0.0), Schedule::constant(0.0), false);
            let mut ring = Ring::new(u64::from(cells), x, v, rule, 3).expect("a lane");
            ring.set_length(len).expect("vehicles that fit");
            if open {
                ring.set_open(crate::OpenRoad::SHUT).unwrap();
            }
            let (mut avx2, mut plain) = (FrontBits::default(), FrontBits::default());
            avx2.fill(&ring, true);
            plain.fill(&ring, false);
            assert_eq!(avx2.words, plain.words, "case {case}");
            assert_eq!(avx2.below, plain.below, "case {case}");
            let ones: u32 = plain.words.iter().map(|w| w.count_ones()).sum();
            assert!(ones as usize >= n, "case {case}");
        }
        // Blocks of sixteen in one word, two and three or more.
        assert!(blocks.iter().all(|&b| b > 100), "{blocks:?}");
    }

    /// Whole runs by the dense path (bitmaps) and by the window's path
    /// (sorted arrays) are the same trajectory: rings and open roads of
    /// two and three road lanes, one- and two-cell vehicles, both rule
    /// sets, with `p_change` below 1 (so the draws follow the wishes too),
    /// on every instruction set.
    #[test]
    fn the_dense_path_runs_as_the_window_path() {
        for case in 0..8 {
            let lanes = 2 + case % 2;
            let len = 1 + (case / 2 % 2) as u32;
            let open = case / 4 == 1;
            let cells = 600u32;
            let rules = LaneChangeRules {
                mode: [LaneChange::Symmetric, LaneChange::Asymmetric][case % 2],
                p_change: 0.7,
                ..LaneChangeRules::default()
            };
            let rings: Vec<Ring<Vdr>> = (0..lanes)
                .map(|l| {
                    let n = [90u32, 40, 130][l] / len;
                    let x: Vec<u32> = (0..n).map(|i| i * (cells / n) + len - 1).collect();
                    let v = vec![0u8; x.len()];
                    let rule = Vdr::new(5, Schedule::constant(0.3), Schedule::constant(0.2), false);
                    let mut ring =
                        Ring::new(u64::from(cells), x, v, rule, 7 + l as u64).expect("a lane");
                    if open {
                        ring.set_open(crate::OpenRoad {
                            alpha: 0.4,
                            beta: 0.6,
                        })
                        .unwrap();
                    }
                    ring.set_length(len).expect("vehicles that fit");
                    ring
                })
                .collect();
            let dense = MultiLane::new(rings, &rules, 11);
            assert!(dense.dense_now(), "case {case}");
            let mut window = dense.clone();
            window.bits_fit = false;
            for isa in Isa::available() {
                let (mut a, mut b) = (dense.clone(), window.clone());
                a.set_isa(isa).unwrap();
                b.set_isa(isa).unwrap();
                let mut changes = 0;
                for step in 0..300 {
                    a.step();
                    b.step();
                    assert!(a.dense && !b.dense, "case {case}");
                    changes += a.lane_changes();
                    assert_eq!(
                        a.lane_changes(),
                        b.lane_changes(),
                        "case {case} step {step}"
                    );
                    for (ra, rb) in a.lanes().iter().zip(b.lanes()) {
                        let (va, vb) = (ra.view(), rb.view());
                        assert_eq!(va.positions, vb.positions, "case {case} step {step}");
                        assert_eq!(va.speeds, vb.speeds, "case {case} step {step}");
                        assert_eq!(ra.ids(), rb.ids(), "case {case} step {step}");
                    }
                }
                assert!(changes > 10, "case {case}: {changes} lane changes");
            }
        }
    }
}
