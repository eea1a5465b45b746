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
//!    same empty cell, one from the left and one from the right. Then
//!    neither changes (no side has priority, and the outcome is still a
//!    function of the pre-change configuration and the draws). Nothing
//!    else can collide: a vehicle only moves sideways, into cells that
//!    were empty, and a road lane holds one vehicle per cell.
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
//! The sub-step reads each road lane's vehicle fronts as bits
//! (`Occupancy`), filled right after the road lane's single-lane step
//! (on the thread that stepped it, while its positions are in cache), with
//! the rank of every 64-cell word. For 64 cells at a time a few shifts and
//! ors of the neighbour's bits give the vehicles beside which T2 and S can
//! hold at any speed, and of the own road lane's those that T1 can hold
//! for (a front within reach ahead); only those are looked at exactly, their `gap_o` and
//! `gap_o,back` from the rank of the cell in the neighbour's bits (no
//! search), and a changed road lane is rebuilt from runs of stayers, each
//! incomer placed by the rank of its cell. The sub-step allocates nothing
//! once its buffers hold every vehicle of the road.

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
    /// Each road lane's movers this step: the vehicle's place from cell 0
    /// up and its side (+1 left, -1 right, 0 a move cancelled by a
    /// conflict), in order of position (scratch).
    movers: Vec<Vec<(u32, i8)>>,
    /// Index of each road lane's vehicle nearest cell 0 (scratch).
    start: Vec<usize>,
    /// Each road lane's new vehicles (scratch, swapped with the ring's).
    new_x: Vec<Vec<u32>>,
    new_v: Vec<Vec<u8>>,
    new_s: Vec<Vec<u8>>,
    new_id: Vec<Vec<u64>>,
    /// Each road lane's vehicle fronts as bits with their ranks, of the
    /// configuration at the start of the next lane-change sub-step: filled
    /// right after each road lane's single-lane step, while its positions
    /// are still in cache (and on the same thread).
    occupancy: Vec<Occupancy>,
    /// The bit windows of the candidate filter: cells behind and ahead of
    /// a vehicle's front that must hold no front in the other road lane
    /// for T2 and S to hold at any speed; `None` when they do not fit a
    /// 64-bit shift (then every vehicle is looked at exactly).
    window: Option<(u32, u32)>,
    /// The reach of the incentive filter: T1 can hold at any speed only
    /// with a front within this many cells ahead in the vehicle's own road
    /// lane; `None` when it does not fit a 64-bit shift.
    reach: Option<u32>,
    /// Per road lane: whether a vehicle left or entered it this step.
    touched: Vec<bool>,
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
        // Capacity for every vehicle in every road lane: a lane change
        // never allocates.
        let buffers = |bytes: bool| -> Vec<Vec<u8>> {
            (0..count)
                .map(|_| Vec::with_capacity(if bytes { n } else { 0 }))
                .collect()
        };
        let criteria = Criteria::new(rules, vmax);
        let cells = lanes.first().map_or(1, Ring::cells);
        let back = u64::from(criteria.ell_o_back) + u64::from(len);
        let ahead = u64::from(criteria.ell_plus) + u64::from(len);
        let fits = back <= Occupancy::MAX_SHIFT && ahead <= Occupancy::MAX_SHIFT;
        // T1: the next front at most L + vmax + ell_plus - 1 cells ahead.
        let reach = u64::from(len) + u64::from(vmax) + u64::from(criteria.ell_plus) - 1;
        // Bits only where lanes change: K / 64 words and ranks per road lane.
        let changing = count > 1 && rules.mode != LaneChange::None;
        let mut road = Self {
            occupancy: (0..count)
                .map(|_| Occupancy::new(if changing { cells } else { 0 }))
                .collect(),
            window: fits.then_some((back as u32, ahead as u32)),
            reach: (fits && (1..=Occupancy::MAX_SHIFT).contains(&reach)).then_some(reach as u32),
            criteria,
            p_change: Threshold::new(rules.p_change),
            rng: Scalar::new(seed, LANE_CHANGE_STREAM),
            parallel: false,
            open,
            len,
            movers: (0..count).map(|_| Vec::with_capacity(n)).collect(),
            start: vec![0; count],
            new_x: (0..count).map(|_| Vec::with_capacity(n)).collect(),
            new_v: buffers(true),
            new_s: buffers(R::LEADER),
            new_id: (0..count)
                .map(|_| Vec::with_capacity(if open { n } else { 0 }))
                .collect(),
            touched: vec![false; count],
            measured,
            changes: 0,
            total_changes: 0,
            lanes,
        };
        road.fill_all();
        road
    }

    /// Whether lanes change at all on this road.
    fn changing(&self) -> bool {
        self.lanes.len() > 1 && self.criteria.mode != LaneChange::None
    }

    /// Fills every road lane's occupancy from its configuration now.
    fn fill_all(&mut self) {
        if !self.changing() {
            return;
        }
        for (o, lane) in self.occupancy.iter_mut().zip(&self.lanes) {
            o.fill_from(lane);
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
        let fill = self.changing();
        // Each road lane's step, then at once its occupancy for the next
        // lane-change sub-step.
        let one = |((lane, m), o): ((&mut Ring<R>, &mut Measurement), &mut Occupancy)| {
            *m = lane.step();
            if fill {
                o.fill_from(lane);
            }
        };
        if self.parallel && self.lanes.len() > 1 {
            self.lanes
                .par_iter_mut()
                .zip(self.measured.par_iter_mut())
                .zip(self.occupancy.par_iter_mut())
                .for_each(one);
        } else {
            self.lanes
                .iter_mut()
                .zip(&mut self.measured)
                .zip(&mut self.occupancy)
                .for_each(one);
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
            occupancy: &self.occupancy,
            start: &self.start,
            criteria: self.criteria,
            window: self.window,
            reach: self.reach,
            open: self.open,
            len: self.len,
        };
        if self.parallel {
            self.movers
                .par_iter_mut()
                .enumerate()
                .for_each(|(l, m)| near.decide(l, m));
        } else {
            for (l, m) in self.movers.iter_mut().enumerate() {
                near.decide(l, m);
            }
        }
        if !self.p_change.always {
            for m in &mut self.movers {
                m.retain(|_| self.p_change.hit(self.rng.next_u64() as u32) == 1);
            }
        }
        // Conflicts: one cell wanted from both sides; neither changes.
        for t in 1..count.saturating_sub(1) {
            let (from_right, from_left) = (t - 1, t + 1);
            let a = Sorted::of(&self.lanes[from_right], self.start[from_right]);
            let b = Sorted::of(&self.lanes[from_left], self.start[from_left]);
            let (ma, mb) = self.movers.split_at_mut(from_left);
            let (ma, mb) = (&mut ma[from_right], &mut mb[0]);
            let (mut ia, mut ib) = (0, 0);
            while ia < ma.len() && ib < mb.len() {
                if ma[ia].1 != 1 {
                    ia += 1;
                } else if mb[ib].1 != -1 {
                    ib += 1;
                } else {
                    let (xa, xb) = (a.at(ma[ia].0 as usize), b.at(mb[ib].0 as usize));
                    if xa < xb {
                        ia += 1;
                    } else if xb < xa {
                        ib += 1;
                    } else {
                        ma[ia].1 = 0;
                        mb[ib].1 = 0;
                        ia += 1;
                        ib += 1;
                    }
                }
            }
        }
        let changes: u64 = self
            .movers
            .iter()
            .map(|m| m.iter().filter(|&&(_, w)| w != 0).count() as u64)
            .sum();
        if changes == 0 {
            return 0;
        }
        let open = self.open;
        // The new road lanes: runs of stayers copied whole between the
        // vehicles that leave and those that come in from either side,
        // each incomer placed by the rank of its cell among the stayers'.
        let all: usize = self.lanes.iter().map(Ring::vehicles).sum();
        for t in 0..count {
            let lane = Sorted::of(&self.lanes[t], self.start[t]);
            let leaves = self.movers[t].iter().any(|&(_, w)| w != 0);
            let from_right = t
                .checked_sub(1)
                .is_some_and(|r| self.movers[r].iter().any(|&(_, w)| w == 1));
            let from_left = t + 1 < count && self.movers[t + 1].iter().any(|&(_, w)| w == -1);
            self.touched[t] = leaves || from_right || from_left;
            if !self.touched[t] {
                continue;
            }
            let ring = &self.lanes[t];
            let view = ring.view();
            let ids = ring.ids().unwrap_or(&[]);
            let (nx, nv) = (&mut self.new_x[t], &mut self.new_v[t]);
            let (ns, ni) = (&mut self.new_s[t], &mut self.new_id[t]);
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
            let mut incoming = Incoming::new(
                t.checked_sub(1).map(|r| {
                    (
                        Sorted::of(&self.lanes[r], self.start[r]),
                        &self.lanes[r],
                        &self.movers[r][..],
                    )
                }),
                (t + 1 < count).then(|| {
                    (
                        Sorted::of(&self.lanes[t + 1], self.start[t + 1]),
                        &self.lanes[t + 1],
                        &self.movers[t + 1][..],
                    )
                }),
            );
            let mut leavers = self.movers[t]
                .iter()
                .filter(|&&(_, w)| w != 0)
                .map(|&(k, _)| k as usize);
            let n = view.positions.len();
            let occupancy = &self.occupancy[t];
            let (mut cur, mut leaver) = (0, leavers.next());
            loop {
                let next_in = incoming.peek();
                // Where the next incomer goes: before the first stayer
                // beyond its cell (which no vehicle of this road lane
                // held), the count of this road lane's fronts below it.
                let k_in = next_in.map(|m| occupancy.rank(m.x) as usize);
                match (k_in, leaver) {
                    (Some(k_in), l) if l.is_none_or(|l| k_in <= l) => {
                        copy(cur, k_in, &mut out);
                        let m = next_in.expect("an incomer");
                        out.nx.push(m.x);
                        out.nv.push(m.v);
                        if R::LEADER {
                            out.ns.push(m.state);
                        }
                        if open {
                            out.ni.push(m.id);
                        }
                        incoming.advance();
                        cur = k_in;
                    }
                    (_, Some(l)) => {
                        copy(cur, l, &mut out);
                        cur = l + 1;
                        leaver = leavers.next();
                    }
                    (_, None) => {
                        copy(cur, n, &mut out);
                        break;
                    }
                }
            }
        }
        for t in 0..count {
            if self.touched[t] {
                self.lanes[t].swap_vehicles(
                    &mut self.new_x[t],
                    &mut self.new_v[t],
                    &mut self.new_s[t],
                    &mut self.new_id[t],
                );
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
        for b in &mut self.new_x {
            b.reserve(n);
        }
        for b in &mut self.new_v {
            b.reserve(n);
        }
        self.changes = 0;
        self.fill_all();
        Ok(())
    }
}

/// What the decisions of a lane-change sub-step read: the road lanes
/// before the change, their fronts as bits and the rules.
struct Near<'a, R: RuleSet> {
    lanes: &'a [Ring<R>],
    occupancy: &'a [Occupancy],
    start: &'a [usize],
    criteria: Criteria,
    window: Option<(u32, u32)>,
    reach: Option<u32>,
    open: bool,
    len: u32,
}

impl<R: RuleSet> Near<'_, R> {
    /// What a vehicle at `here` sees of road lane `o` beside it (`None`
    /// if a vehicle there overlaps the cells its body would take), from
    /// the rank of the cell its rear would take among that road lane's
    /// fronts. On an open road nothing lies beyond either end: the gap
    /// ahead of the front vehicle runs to the road's last cell, the gap
    /// behind the last vehicle to cell 0, and a vehicle whose rear is not
    /// on the road yet sees no room.
    #[inline]
    fn beside(&self, o: usize, here: u32) -> Option<Beside> {
        let lane = Sorted::of(&self.lanes[o], self.start[o]);
        let (n, cells, len) = (lane.x.len(), lane.cells, i64::from(self.len));
        let h = i64::from(here);
        let lo = h - len + 1;
        let (ahead, behind) = if self.open {
            if lo < 0 {
                return None;
            }
            let r = self.occupancy[o].rank(lo as u32) as usize;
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
            let r = self.occupancy[o].rank((lo + wrap) as u32) as usize;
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

    /// Road lane `l`'s wishes before `p_change`, in order of position,
    /// into `movers`.
    fn decide(&self, l: usize, movers: &mut Vec<(u32, i8)>) {
        movers.clear();
        let count = self.lanes.len();
        let symmetric = self.criteria.mode == LaneChange::Symmetric;
        let (open, len) = (self.open, self.len);
        let ring = &self.lanes[l];
        let view = ring.view();
        let (x, v, n) = (view.positions, view.speeds, view.positions.len());
        let (start, cells) = (self.start[l], ring.cells());
        let own = &self.occupancy[l];
        let (has_right, has_left) = (l > 0, l + 1 < count);
        // 64 cells at a time: the fronts of this road lane whose cells
        // beside are free enough in a neighbour for T2 and S at speed 0
        // (bit-parallel over the neighbour's fronts), then only those
        // vehicles exactly.
        for m in 0..(cells as usize).div_ceil(64) {
            let first = 64 * m as u32;
            let valid = if cells - first >= 64 {
                !0
            } else {
                (1u64 << (cells - first)) - 1
            };
            let fronts = own.word(m) & valid;
            if fronts == 0 {
                continue;
            }
            let (free_r, free_l) = match self.window {
                Some((back, ahead)) => (
                    if has_right {
                        !self.occupancy[l - 1].near(m, back, ahead)
                    } else {
                        0
                    },
                    if has_left {
                        !self.occupancy[l + 1].near(m, back, ahead)
                    } else {
                        0
                    },
                ),
                None => (
                    if has_right { !0 } else { 0 },
                    if has_left { !0 } else { 0 },
                ),
            };
            // Those that can be hindered at all: a front of their own road
            // lane within reach. (On an open road the front vehicle may be
            // hindered by the road's end alone, but then the neighbour's
            // gap ahead, which ends there too, is no larger: T2 fails.)
            let hindered = match self.reach {
                Some(reach) => own.ahead(m, reach),
                None => !0,
            };
            let free_l = if symmetric || !has_left {
                free_l
            } else {
                free_l & hindered
            };
            let mut candidates = if symmetric {
                fronts & hindered & (free_r | free_l)
            } else {
                fronts & (free_r | free_l)
            };
            let base = own.rank_of_word(m);
            while candidates != 0 {
                let b = candidates.trailing_zeros();
                candidates &= candidates - 1;
                let here = first + b;
                let k = base + (fronts & ((1u64 << b) - 1)).count_ones();
                let i = index(start, n, k as usize);
                let vi = u32::from(v[i]);
                let gap = if i + 1 < n {
                    gap_to(here, x[i + 1], cells, len)
                } else if open {
                    // No gap beyond the road's end.
                    cells - 1 - here
                } else {
                    gap_to(here, x[0], cells, len)
                };
                let t1 = self.criteria.incentive(vi, gap);
                if symmetric && !t1 {
                    continue;
                }
                let r = (free_r >> b & 1 == 1)
                    .then(|| self.beside(l - 1, here))
                    .flatten();
                // The asymmetric rules change left only under T1.
                let lf = (free_l >> b & 1 == 1 && t1)
                    .then(|| self.beside(l + 1, here))
                    .flatten();
                let w = self.criteria.wish(vi, gap, r, lf);
                if w != 0 {
                    movers.push((k, w));
                }
            }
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

/// The vehicle fronts of a road lane as bits, cell c at bit c + 64, with
/// the 64 cells beyond either end of a ring repeated there (an open
/// road's stay empty), so that a window across cell 0 reads as one; and
/// each word's rank, the fronts below its first cell.
#[derive(Debug, Clone)]
struct Occupancy {
    words: Vec<u64>,
    ranks: Vec<u32>,
}

impl Occupancy {
    /// Cells repeated beyond each end.
    const PAD: i64 = 64;
    /// The longest look-back or look-ahead [`Occupancy::near`] takes.
    const MAX_SHIFT: u64 = 63;

    fn new(cells: u32) -> Self {
        let words = (cells as usize + 2 * Self::PAD as usize) / 64 + 2;
        Self {
            words: vec![0; words],
            ranks: vec![0; words],
        }
    }

    /// The fronts of `ring`'s vehicles now.
    fn fill_from<R: RuleSet>(&mut self, ring: &Ring<R>) {
        let x = ring.view().positions;
        self.fill(x, rotation(x), ring.cells(), !ring.is_open());
    }

    /// The bits of the vehicles at `x` (ring order, `start` the one nearest
    /// cell 0) on a road of `cells` cells, a ring when `ring`.
    fn fill(&mut self, x: &[u32], start: usize, cells: u32, ring: bool) {
        self.words.iter_mut().for_each(|w| *w = 0);
        let pad = Self::PAD as usize;
        // In order of position each word's fronts come one after another:
        // the last store to a word holds all of them (no read-modify-write
        // chain through memory).
        let (mut acc, mut prev) = (0u64, usize::MAX);
        let words = &mut self.words[..];
        for part in [&x[start..], &x[..start]] {
            for &p in part {
                let b = p as usize + pad;
                let (w, bit) = (b / 64, 1u64 << (b % 64));
                acc = if w == prev { acc | bit } else { bit };
                prev = w;
                words[w] = acc;
            }
        }
        let mut rank = 0u32;
        for (w, r) in self.ranks.iter_mut().enumerate() {
            *r = rank;
            if w >= 1 {
                rank += self.words[w].count_ones();
            }
        }
        if !ring {
            return;
        }
        let k = i64::from(cells);
        if k >= Self::PAD {
            // The cells beyond either end, copied 64 at a time.
            let (first, last) = (self.read(pad), self.read(cells as usize));
            self.or(cells as usize + pad, first);
            self.or(0, last);
            return;
        }
        // A ring shorter than the padding repeats several times.
        let mut set = |c: i64| {
            let b = (c + Self::PAD) as usize;
            self.words[b / 64] |= 1 << (b % 64);
        };
        for &p in x {
            let p = i64::from(p);
            let mut c = p - k;
            while c >= -Self::PAD {
                set(c);
                c -= k;
            }
            let mut c = p + k;
            while c < k + Self::PAD {
                set(c);
                c += k;
            }
        }
    }

    /// The 64 bits from bit `b` on.
    fn read(&self, b: usize) -> u64 {
        let (w, o) = (b / 64, b % 64);
        let hi = if o == 0 {
            0
        } else {
            self.words[w + 1] << (64 - o)
        };
        (self.words[w] >> o) | hi
    }

    /// Sets the bits of `bits` from bit `b` on.
    fn or(&mut self, b: usize, bits: u64) {
        let (w, o) = (b / 64, b % 64);
        self.words[w] |= bits << o;
        if o != 0 {
            self.words[w + 1] |= bits >> (64 - o);
        }
    }

    /// The fronts in cells `64 m .. 64 m + 64` (bits beyond a ring's last
    /// cell repeat its first cells).
    #[inline(always)]
    fn word(&self, m: usize) -> u64 {
        self.words[m + 1]
    }

    /// The fronts below cell `64 m`.
    #[inline(always)]
    fn rank_of_word(&self, m: usize) -> u32 {
        self.ranks[m + 1]
    }

    /// The fronts in cells below `c` (`c` below K).
    #[inline(always)]
    fn rank(&self, c: u32) -> u32 {
        let b = c as usize + Self::PAD as usize;
        let (w, o) = (b / 64, b % 64);
        self.ranks[w] + (self.words[w] & ((1u64 << o) - 1)).count_ones()
    }

    /// Bit j: whether a front lies in cells `64 m + j + 1 ..= 64 m + j +
    /// reach` (`reach` in `1..=`[`Occupancy::MAX_SHIFT`]).
    #[inline(always)]
    fn ahead(&self, m: usize, reach: u32) -> u64 {
        let (mid, hi) = (self.words[m + 1], self.words[m + 2]);
        let w = (u128::from(mid) | u128::from(hi) << 64) >> 1;
        spread(w, reach - 1, |w, s| w >> (s & 63)) as u64
    }

    /// Bit j: whether a front lies in cells `64 m + j - back ..= 64 m + j +
    /// ahead` (each at most [`Occupancy::MAX_SHIFT`]), for the 64 cells of
    /// word m at once: shifted copies or-ed in log2 steps.
    #[inline(always)]
    fn near(&self, m: usize, back: u32, ahead: u32) -> u64 {
        let (lo, mid, hi) = (self.words[m], self.words[m + 1], self.words[m + 2]);
        // Every shift is below 64 (the mask tells the compiler so).
        let fwd = spread(u128::from(mid) | u128::from(hi) << 64, ahead, |w, s| {
            w >> (s & 63)
        });
        let bwd = spread(u128::from(lo) | u128::from(mid) << 64, back, |w, s| {
            w << (s & 63)
        });
        fwd as u64 | (bwd >> 64) as u64
    }
}

/// `w` or-ed with `shift(w, d)` for every d in `1..=by`, in log2(by)
/// shifts.
#[inline(always)]
fn spread(mut w: u128, by: u32, shift: impl Fn(u128, u32) -> u128) -> u128 {
    let mut span = 1;
    while 2 * span <= by + 1 {
        w |= shift(w, span);
        span *= 2;
    }
    if span < by + 1 {
        w |= shift(w, by + 1 - span);
    }
    w
}

/// Empty cells between a front at `x` and the rear of a leader of `len`
/// cells with its front at `next` on a ring of `cells` (`next == x`: the
/// vehicle is alone), as the engine counts them.
#[inline(always)]
fn gap_to(x: u32, next: u32, cells: u32, len: u32) -> u32 {
    let d = next.wrapping_sub(x).wrapping_sub(len);
    if next > x { d } else { d.wrapping_add(cells) }
}

/// Where a rebuilt road lane's vehicles go (scratch buffers).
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
    movers: &'a [(u32, i8)],
    /// The direction that brings a mover here.
    want: i8,
    next: usize,
}

impl<'a, R: RuleSet> Side<'a, R> {
    /// The next mover this way.
    fn peek(&mut self) -> Option<Mover> {
        while self.next < self.movers.len() {
            let (k, w) = self.movers[self.next];
            if w == self.want {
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
                });
            }
            self.next += 1;
        }
        None
    }
}

type SideOf<'a, R> = Option<(Sorted<'a>, &'a Ring<R>, &'a [(u32, i8)])>;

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

    /// The occupancy's windows and ranks are the brute-force answers,
    /// across cell 0 and on rings shorter than the padding alike, and on
    /// open roads, where nothing lies beyond either end.
    #[test]
    fn the_occupancy_is_the_brute_force_answer() {
        let mut seed = 12345u64;
        for cells in [9u32, 20, 63, 64, 65, 130, 200] {
            for fill in [2u64, 3, 5] {
                let x: Vec<u32> = (0..cells)
                    .filter(|_| {
                        seed = seed
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (seed >> 33).is_multiple_of(fill)
                    })
                    .collect();
                for ring in [true, false] {
                    // Ring order with a wrap: the vehicle nearest cell 0
                    // last but two.
                    let s = x.len().saturating_sub(2);
                    let rotated: Vec<u32> = x[s..].iter().chain(&x[..s]).copied().collect();
                    let (xs, start) = if ring {
                        (rotated, x.len() - s)
                    } else {
                        (x.clone(), 0)
                    };
                    let mut o = Occupancy::new(cells);
                    o.fill(&xs, start % xs.len().max(1), cells, ring);
                    let taken = |c: i64| {
                        if ring {
                            x.contains(&(c.rem_euclid(i64::from(cells)) as u32))
                        } else {
                            (0..i64::from(cells)).contains(&c) && x.contains(&(c as u32))
                        }
                    };
                    for here in 0..cells {
                        let below = x.iter().filter(|&&p| p < here).count() as u32;
                        assert_eq!(o.rank(here), below, "K {cells} x {x:?} rank {here}");
                    }
                    for m in 0..(cells as usize).div_ceil(64) {
                        for reach in [1u32, 2, 6, 63] {
                            let bits = o.ahead(m, reach);
                            for j in 0..64u32 {
                                let h = 64 * m as i64 + i64::from(j);
                                if h >= i64::from(cells) {
                                    break;
                                }
                                let brute = (h + 1..=h + i64::from(reach)).any(taken);
                                assert_eq!(bits >> j & 1 == 1, brute, "K {cells} at {h} {reach}");
                            }
                        }
                        for (back, ahead) in [(0, 0), (0, 1), (3, 2), (6, 7), (1, 1), (63, 63)] {
                            let bits = o.near(m, back, ahead);
                            for j in 0..64u32 {
                                let h = 64 * m as i64 + i64::from(j);
                                if h >= i64::from(cells) {
                                    break;
                                }
                                let brute = (h - i64::from(back)..=h + i64::from(ahead)).any(taken);
                                assert_eq!(
                                    bits >> j & 1 == 1,
                                    brute,
                                    "K {cells} ring {ring} x {x:?} at {h} ({back}, {ahead})"
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}
