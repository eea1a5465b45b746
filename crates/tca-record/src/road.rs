//! Recording a ring of several road lanes ([`MultiLane`]): each vehicle's
//! identity across lane changes, the configuration in identity order that
//! `tca.State` carries (schema version 6), the road's checkpoints, and the
//! run loop.
//!
//! The simulation keeps each road lane as a single-lane ring in its own
//! order; a vehicle that changes road lane moves from one ring to another
//! and has no number there. [`Identities`] follows it: the vehicles of step
//! 0 are numbered road lane by road lane (road lane 0 first), each road
//! lane's in its ring order, and after every step with lane changes each
//! vehicle is found again from where it was. A vehicle of a parallel
//! update moves `v` cells along its road lane, its new speed, so it stood
//! at `x - v` after the lane-change sub-step; that cell of its road lane
//! was either its own before (it stayed) or empty, and then it came from
//! the same cell of a neighbouring road lane. Of the vehicles in one cell
//! across the road lanes none passes another sideways (a change needs the
//! cell beside to be empty), so the i-th of them from road lane 0 up after
//! the sub-step is the i-th before it: who went where is exact.
//!
//! An open road of several road lanes (schema version 7) needs none of
//! this: entries and exits break the argument (a vehicle appears or
//! vanishes with nothing in the configurations to say which), but the
//! simulation numbers the vehicles of an open road itself ([`Ring::ids`],
//! road lane l's entrants from `l << ID_LANE_SHIFT`,
//! [`tca_sim::multilane::ID_LANE_SHIFT`]) and moves the
//! identities with them, so [`Identities`] lists the vehicles road lane by
//! road lane, each in driving order, with the simulation's identities, each
//! road lane's next identity and the leavers of the step
//! ([`Ring::exited_ids`]).
//!
//! [`Ring::ids`]: tca_sim::Ring::ids
//! [`Ring::exited_ids`]: tca_sim::Ring::exited_ids

use std::io::{Seek, Write};
use std::sync::atomic::{AtomicBool, Ordering};

use tca_sim::{Accumulator, Averages, LaneAccumulator, LaneAverages, MultiLane, RuleSet, View};

use crate::channels::Channel;
use crate::{LaneRoad, Outcome, RecordError, Recorder, log_time_of};

/// The identities of a multi-lane ring's vehicles and its configuration in
/// identity order (see the module documentation).
#[derive(Debug, Clone, Default)]
pub struct Identities {
    /// Per road lane: the identity of each vehicle, in the ring's order.
    ids: Vec<Vec<u32>>,
    /// Per road lane: the positions of the latest step, in the ring's order.
    before: Vec<Vec<u32>>,
    /// Per road lane: where each vehicle stood after the lane-change
    /// sub-step (scratch).
    after: Vec<Vec<u32>>,
    /// Per road lane: the new identities (scratch).
    next: Vec<Vec<u32>>,
    cells: u32,
    step: u64,
    length: u32,
    /// The configuration in identity order: positions, speeds, state bits
    /// (empty for a rule that records none) and road lanes.
    x: Vec<u32>,
    v: Vec<u8>,
    s: Vec<u8>,
    lane: Vec<u8>,
    /// An open road: the simulation's identities follow the vehicles, and
    /// `ids` holds each road lane's indices in the list.
    open: Option<OpenIds>,
}

/// What an open road of several road lanes records beyond a ring's
/// configuration (see [`LaneRoad`]).
#[derive(Debug, Clone, Default)]
struct OpenIds {
    id: Vec<u64>,
    next_id: Vec<u64>,
    exited: Vec<u8>,
    exit_lane: Vec<u8>,
    exit_id: Vec<u64>,
}

/// The index of `c` in `p`, positions increasing with at most one wrap.
fn find(p: &[u32], c: u32) -> Option<usize> {
    let first = *p.first()?;
    let wrap = p.partition_point(|&q| q >= first);
    let (from, part) = if c >= first {
        (0, &p[..wrap])
    } else {
        (wrap, &p[wrap..])
    };
    part.binary_search(&c).ok().map(|j| from + j)
}

impl Identities {
    /// The identities of a road at its start: road lane by road lane, each
    /// road lane's vehicles in its ring order.
    pub fn new<R: RuleSet>(road: &MultiLane<R>) -> Self {
        if road.lanes().first().is_some_and(|r| r.is_open()) {
            let count = road.lanes().len();
            let mut me = Self {
                ids: vec![Vec::new(); count],
                cells: road.lanes()[0].cells(),
                open: Some(OpenIds::default()),
                ..Self::default()
            };
            me.fill_open(road);
            return me;
        }
        let mut next = 0u32;
        let ids = road
            .lanes()
            .iter()
            .map(|ring| {
                let n = ring.vehicles() as u32;
                let ids = (next..next + n).collect();
                next += n;
                ids
            })
            .collect();
        Self::with_ids(road, ids).expect("a numbering of every vehicle")
    }

    /// The identities of a restored road: `ids[l]` those of road lane l's
    /// vehicles in its ring order. `None` unless they number every vehicle
    /// once, from 0 up.
    pub fn with_ids<R: RuleSet>(road: &MultiLane<R>, ids: Vec<Vec<u32>>) -> Option<Self> {
        if road.lanes().first().is_some_and(|r| r.is_open()) {
            // The simulation's identities are the ones recorded.
            return Some(Self::new(road));
        }
        let n = road.vehicles();
        let lanes = road.lanes();
        if ids.len() != lanes.len() || ids.iter().zip(lanes).any(|(i, r)| i.len() != r.vehicles()) {
            return None;
        }
        let mut seen = vec![false; n];
        for &id in ids.iter().flatten() {
            let slot = seen.get_mut(id as usize)?;
            if *slot {
                return None;
            }
            *slot = true;
        }
        let count = lanes.len();
        let mut me = Self {
            ids,
            before: vec![Vec::new(); count],
            after: vec![Vec::new(); count],
            next: vec![Vec::new(); count],
            cells: lanes.first().map_or(1, |r| r.cells()),
            ..Self::default()
        };
        me.fill(road);
        Some(me)
    }

    /// Follows the vehicles through the step `road` just made (after
    /// [`MultiLane::step`]).
    pub fn update<R: RuleSet>(&mut self, road: &MultiLane<R>) {
        if self.open.is_some() {
            self.fill_open(road);
            return;
        }
        if road.lane_changes() > 0 {
            self.follow(road);
        }
        self.fill(road);
    }

    /// Per road lane, the identity of each vehicle in the ring's order (on
    /// an open road, its index in the list, [`Identities::view`]).
    pub fn ids(&self) -> &[Vec<u32>] {
        &self.ids
    }

    /// The configuration in identity order, as `tca.State` records it.
    pub fn view(&self) -> View<'_> {
        View {
            cells: self.cells,
            step: self.step,
            positions: &self.x,
            speeds: &self.v,
            length: self.length,
            states: &self.s,
        }
    }

    /// Each vehicle's road lane, in identity order.
    pub fn lanes(&self) -> &[u8] {
        &self.lane
    }

    /// On an open road, what `tca.State` carries beyond the configuration
    /// (schema version 7): identities, next identities and leavers; `None`
    /// on a ring.
    pub fn open_road(&self) -> Option<LaneRoad<'_>> {
        self.open.as_ref().map(|o| LaneRoad {
            ids: &o.id,
            next_ids: &o.next_id,
            exited: &o.exited,
            exit_lanes: &o.exit_lane,
            exit_ids: &o.exit_id,
        })
    }

    /// The list of an open road: road lane by road lane, each in its ring
    /// order (driving order from the entrance), with the simulation's
    /// identities.
    fn fill_open<R: RuleSet>(&mut self, road: &MultiLane<R>) {
        let Some(o) = self.open.as_mut() else {
            return;
        };
        self.x.clear();
        self.v.clear();
        self.s.clear();
        self.lane.clear();
        o.id.clear();
        o.next_id.clear();
        o.exited.clear();
        o.exit_lane.clear();
        o.exit_id.clear();
        for (t, (ring, list)) in road.lanes().iter().zip(&mut self.ids).enumerate() {
            let view = ring.view();
            self.step = view.step;
            self.length = view.length;
            let from = self.x.len() as u32;
            list.clear();
            list.extend(from..from + view.positions.len() as u32);
            self.x.extend_from_slice(view.positions);
            self.v.extend_from_slice(view.speeds);
            if R::STATEFUL {
                self.s.extend_from_slice(view.states);
            }
            self.lane.resize(self.x.len(), t as u8);
            o.id.extend_from_slice(ring.ids().unwrap_or(&[]));
            o.next_id.push(ring.next_id());
            o.exited.extend_from_slice(ring.exited());
            o.exit_lane.resize(o.exited.len(), t as u8);
            o.exit_id.extend_from_slice(ring.exited_ids());
        }
    }

    /// Finds every vehicle again after a step with lane changes.
    fn follow<R: RuleSet>(&mut self, road: &MultiLane<R>) {
        let lanes = road.lanes();
        let k = u64::from(self.cells);
        for (after, ring) in self.after.iter_mut().zip(lanes) {
            let view = ring.view();
            after.clear();
            after.extend(
                view.positions
                    .iter()
                    .zip(view.speeds)
                    .map(|(&x, &v)| ((u64::from(x) + k - u64::from(v)) % k) as u32),
            );
        }
        for t in 0..lanes.len() {
            let next = &mut self.next[t];
            next.clear();
            for &c in &self.after[t] {
                if let Some(j) = find(&self.before[t], c) {
                    // Its cell was its own: it stayed.
                    next.push(self.ids[t][j]);
                    continue;
                }
                // The rank of this road lane among those holding cell c
                // after the sub-step is the rank of the road lane it came
                // from among those holding c before.
                let rank = (0..t)
                    .filter(|&u| find(&self.after[u], c).is_some())
                    .count();
                let id = (0..lanes.len())
                    .filter_map(|u| find(&self.before[u], c).map(|j| self.ids[u][j]))
                    .nth(rank)
                    .unwrap_or(u32::MAX);
                next.push(id);
            }
        }
        std::mem::swap(&mut self.ids, &mut self.next);
    }

    /// The configuration in identity order from the road's lanes.
    fn fill<R: RuleSet>(&mut self, road: &MultiLane<R>) {
        let n = road.vehicles();
        self.x.resize(n, 0);
        self.v.resize(n, 0);
        self.lane.resize(n, 0);
        self.s.clear();
        if R::STATEFUL {
            self.s.resize(n, 0);
        }
        for (t, ring) in road.lanes().iter().enumerate() {
            let view = ring.view();
            self.step = view.step;
            self.length = view.length;
            for (j, &id) in self.ids[t].iter().enumerate() {
                let i = id as usize;
                if i >= n {
                    // Not found again: cannot happen for a road that
                    // follows its rules; left where it was.
                    continue;
                }
                self.x[i] = view.positions[j];
                self.v[i] = view.speeds[j];
                if R::STATEFUL {
                    self.s[i] = view.states[j];
                }
                self.lane[i] = t as u8;
            }
            self.before[t].clear();
            self.before[t].extend_from_slice(view.positions);
        }
    }
}

/// How [`record_road`] ended: the whole road's outcome and each road
/// lane's averages.
#[derive(Debug, Clone, PartialEq)]
pub struct RoadOutcome {
    /// The whole road's averages (density and flow per road lane on
    /// average) and whether the run was interrupted.
    pub outcome: Outcome,
    /// Each road lane's averages.
    pub lanes: LaneAverages,
}

impl<W: Write + Seek + Send + 'static> Recorder<W> {
    /// Records the current configuration of a multi-lane road (`ids`
    /// updated to it) with its measurements.
    pub fn record_road<R: RuleSet>(
        &mut self,
        road: &MultiLane<R>,
        ids: &Identities,
        m: &tca_sim::Measurement,
    ) -> Result<(), RecordError> {
        let rule = road.lanes()[0].rule();
        let (p, p0) = (rule.current_p(), rule.current_p0());
        match ids.open_road() {
            Some(open) => self.record_open_lanes(ids.view(), ids.lanes(), open, m, p, p0),
            None => self.record_lanes(ids.view(), ids.lanes(), m, p, p0),
        }
    }

    /// Writes a `/tca/checkpoint` message of a multi-lane road for the
    /// step just recorded: every road lane's streams, the lane-change
    /// stream, and where each road lane's ring order starts.
    pub fn record_road_checkpoint<R: RuleSet>(
        &mut self,
        road: &MultiLane<R>,
        ids: &Identities,
    ) -> Result<(), RecordError> {
        let step = road.step_count();
        if !self.wanted()[Channel::Checkpoint.index()] {
            self.since_checkpoint = 0;
            return Ok(());
        }
        let time = log_time_of(self.opts.time_offset_ns, step)?;
        let n = road.vehicles() as u32;
        let c = &mut self.checkpoint;
        c.step = step;
        c.streams.clear();
        c.sequential.clear();
        c.road_lane_streams.clear();
        c.road_lane_first.clear();
        for (ring, lane_ids) in road.lanes().iter().zip(ids.ids()) {
            c.road_lane_streams.push(ring.stream_states().len() as u32);
            crate::push_ring_state(c, ring);
            c.road_lane_first
                .push(lane_ids.first().copied().unwrap_or(n));
        }
        c.lane_change.clear();
        for word in road.lane_change_state() {
            c.lane_change.extend_from_slice(&word.to_le_bytes());
        }
        self.write_checkpoint(time)
    }
}

/// Records step 0 of a multi-lane `road`, then runs `warmup` + `steps`
/// steps recording each, as [`crate::record_run`] does for one ring.
/// `each` is shown the road after every step: its step count is the
/// progress, and a sweep counts an open road's entries and exits there.
pub fn record_road<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    road: &mut MultiLane<R>,
    (warmup, steps): (u64, u64),
    stop: &AtomicBool,
    each: impl FnMut(&MultiLane<R>),
) -> Result<RoadOutcome, RecordError> {
    let ids = Identities::new(road);
    record_road_from(rec, road, ids, (warmup, steps), stop, each)
}

/// [`record_road`] of a road at step 0 whose vehicles already have
/// identities (`ids`, of `road`: a run started from a recorded
/// configuration keeps the recording's).
pub fn record_road_from<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    road: &mut MultiLane<R>,
    ids: Identities,
    (warmup, steps): (u64, u64),
    stop: &AtomicBool,
    each: impl FnMut(&MultiLane<R>),
) -> Result<RoadOutcome, RecordError> {
    let m = road.measure();
    rec.record_road(road, &ids, &m)?;
    let acc = Accumulator::starting_at(&m);
    continue_road(
        rec,
        road,
        ids,
        (acc, LaneAccumulator::default()),
        (warmup, steps),
        stop,
        each,
    )
}

/// The steps after `road.step_count()` of a recorded multi-lane run (a
/// fresh one once step 0 is recorded, or a resumed one once the recording
/// it continues is copied); `acc` holds the measured steps so far, for
/// the whole road and per road lane; `each` as in [`record_road`].
pub fn continue_road<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    road: &mut MultiLane<R>,
    mut ids: Identities,
    (mut acc, mut lanes): (Accumulator, LaneAccumulator),
    (warmup, steps): (u64, u64),
    stop: &AtomicBool,
    mut each: impl FnMut(&MultiLane<R>),
) -> Result<RoadOutcome, RecordError> {
    let mut interrupted = false;
    let last = warmup.saturating_add(steps);
    for i in road.step_count()..last {
        let m = road.step();
        if i >= warmup {
            acc.push(&m);
            lanes.push(road);
        }
        ids.update(road);
        let stopping = stop.load(Ordering::Relaxed) && m.step < last;
        if rec.idle() {
            rec.pass(m.step);
        } else {
            rec.record_road(road, &ids, &m)?;
            if stopping || rec.checkpoint_due() {
                rec.record_road_checkpoint(road, &ids)?;
            }
        }
        each(road);
        if stopping {
            interrupted = true;
            break;
        }
    }
    let averages: Averages = acc.averages();
    Ok(RoadOutcome {
        outcome: Outcome {
            averages,
            interrupted,
        },
        lanes: lanes.averages(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_looks_in_both_runs_of_a_wrapped_ring() {
        let p = [7, 9, 12, 1, 3];
        for (i, &c) in p.iter().enumerate() {
            assert_eq!(find(&p, c), Some(i));
        }
        for c in [0, 2, 4, 8, 13] {
            assert_eq!(find(&p, c), None);
        }
        assert_eq!(find(&[], 3), None);
        assert_eq!(find(&[0, 1, 2], 2), Some(2));
    }
}
