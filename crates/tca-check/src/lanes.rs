//! The invariants of rings of several road lanes (schema version 6), whose
//! states list the vehicles in identity order with each one's road lane:
//! every road lane a single-lane ring by itself, and lane changes that
//! follow the rules of Rickert, Nagel, Schreckenberg and Latour as the run
//! recorded them.
//!
//! Open roads of several road lanes (schema version 7) list their vehicles
//! road lane by road lane with their identities; the verifier matches the
//! vehicles of two steps by identity and [`open_step`] checks the same
//! invariants with an open road's ends: nothing beyond either end, each
//! road lane's front vehicle free up to the road's last cell, no vehicle
//! whose rear is not on the road yet changing.

use tca_schema::run::{LaneChangeMode, LaneChangeRules};

/// One road lane's vehicles from cell 0 up: (position, identity).
type Lane = Vec<(u32, u32)>;

/// The road lanes of a configuration, each sorted by position: road lane
/// `lanes[i]` of vehicle i at `positions[i]`; vehicles of a road lane
/// beyond `count` are left out (the caller reports them).
pub(crate) fn sorted(positions: &[u32], lanes: &[u8], count: usize) -> Vec<Lane> {
    let mut out = vec![Vec::new(); count];
    for (i, (&x, &l)) in positions.iter().zip(lanes).enumerate() {
        if let Some(lane) = out.get_mut(usize::from(l)) {
            lane.push((x, i as u32));
        }
    }
    for lane in &mut out {
        lane.sort_unstable();
    }
    out
}

/// The first two vehicles of one road lane whose bodies of `len` cells
/// overlap (one-cell vehicles: share a cell), if any: (road lane, the
/// follower's front cell, the follower, the leader, the cells from the
/// follower's front to the leader's). On an open road (`open`) the front
/// vehicle of a road lane leads nobody.
pub(crate) fn overlap(
    lanes: &[Lane],
    cells: u32,
    len: u32,
    open: bool,
) -> Option<(usize, u32, u32, u32, u32)> {
    let k = u64::from(cells);
    lanes.iter().enumerate().find_map(|(l, lane)| {
        let m = lane.len();
        if m < 2 {
            return None;
        }
        (0..m - usize::from(open)).find_map(|j| {
            let ((x, a), (next, b)) = (lane[j], lane[(j + 1) % m]);
            let d = ((u64::from(next) + k - u64::from(x)) % k) as u32;
            (d < len).then_some((l, x, a, b, d))
        })
    })
}

/// Cells from `from` forward to `to` on a ring of `cells` cells, in
/// `1..=cells` (a vehicle's own front lies a whole ring ahead).
fn ahead_of(from: u32, to: u32, cells: u32) -> u32 {
    let k = u64::from(cells);
    let d = ((u64::from(to) + k - u64::from(from)) % k) as u32;
    if d == 0 { cells } else { d }
}

/// The empty cells ahead of a vehicle of `len` cells whose front is at
/// `x` in its own road lane `lane` (sorted fronts, holding it), up to the
/// rear of the vehicle ahead: K - L for a vehicle alone in its road lane,
/// as the simulation counts it.
fn own_gap(lane: &[(u32, u32)], x: u32, cells: u32, len: u32) -> u32 {
    let m = lane.len();
    if m == 0 {
        return cells.saturating_sub(len);
    }
    let p = lane.partition_point(|&(q, _)| q <= x);
    ahead_of(x, lane[p % m].0, cells).saturating_sub(len)
}

/// What a vehicle of `len` cells with its front at `x` sees of another
/// road lane `lane` (sorted fronts), as the simulation's lane-change
/// sub-step does: `None` if a body there overlaps one of the cells its own
/// would take (`x - len + 1` to `x`), else the empty cells ahead (up to the
/// rear of the vehicle ahead there) and behind (from its own rear back to
/// the front of the vehicle behind); K - L both ways on an empty road lane.
fn beside(lane: &[(u32, u32)], x: u32, cells: u32, len: u32) -> Option<(u32, u32)> {
    let n = lane.len();
    let (k, l, h) = (i64::from(cells), i64::from(len), i64::from(x));
    if n == 0 {
        let all = (k - l).max(0) as u32;
        return Some((all, all));
    }
    let at = |i: usize| i64::from(lane[i].0);
    let lo = h - l + 1;
    let wrap = if lo < 0 { k } else { 0 };
    let r = lane.partition_point(|&(q, _)| i64::from(q) < lo + wrap);
    let ahead = if r < n { at(r) } else { at(0) + k } - wrap;
    let behind = if r > 0 { at(r - 1) } else { at(n - 1) - k } - wrap;
    (ahead >= h + l).then(|| ((ahead - l - h) as u32, (h - l - behind) as u32))
}

/// What is wrong with one step of a road of several road lanes: for each
/// kind of fault, how many vehicles and the first (its identity and what
/// it did).
#[derive(Debug, Default)]
pub(crate) struct Faults {
    /// Changes of more than one road lane, or to a road lane that does not
    /// exist.
    pub far: Fault,
    /// Changes under `--lane-change none`.
    pub forbidden: Fault,
    /// Changes into a taken cell or with too short a look-back.
    pub unsafe_: Fault,
    /// Changes the incentive or the other road lane's room did not allow.
    pub unmotivated: Fault,
    /// Two vehicles that changed into the same cell.
    pub conflict: Fault,
    /// Moves further than the gap in the road lane after the change.
    pub gap: Fault,
    /// Moves past the leader in the road lane.
    pub overtake: Fault,
    /// Moves other than the new speed.
    pub motion: Fault,
}

/// Vehicles breaking one invariant: how many, and the first.
#[derive(Debug, Default)]
pub(crate) struct Fault {
    pub count: u64,
    pub first: Option<(u64, String)>,
}

impl Fault {
    fn add(&mut self, id: impl Into<u64>, what: impl FnOnce() -> String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((id.into(), what()));
        }
    }
}

/// What a vehicle of an open road of several road lanes sees of another
/// road lane `lane` (sorted fronts) from its front at `x`, as the
/// simulation's sub-step does there: `None` if its rear is not on the road
/// yet or a body there overlaps the cells its own would take, else the
/// empty cells ahead (up to the rear of the vehicle ahead, or to the road's
/// last cell) and behind (from its own rear back to the front of the
/// vehicle behind, or to cell 0).
fn beside_open(lane: &[(u32, u64)], x: u32, cells: u32, len: u32) -> Option<(u32, u32)> {
    let (k, l, h) = (i64::from(cells), i64::from(len), i64::from(x));
    let lo = h - l + 1;
    if lo < 0 {
        return None;
    }
    let r = lane.partition_point(|&(q, _)| i64::from(q) < lo);
    let ahead = lane.get(r).map_or(k - 1 + l, |&(q, _)| i64::from(q));
    let behind = if r > 0 { i64::from(lane[r - 1].0) } else { -1 };
    (ahead >= h + l).then(|| ((ahead - l - h) as u32, (h - l - behind) as u32))
}

/// The empty cells ahead of a vehicle of `len` cells with its front at `x`
/// in its own road lane of an open road (sorted fronts, holding it): up to
/// the rear of the vehicle ahead, or K - 1 - x for the front vehicle.
fn own_gap_open(lane: &[(u32, u64)], x: u32, cells: u32, len: u32) -> u32 {
    let p = lane.partition_point(|&(q, _)| q <= x);
    lane.get(p)
        .map_or(cells - 1 - x, |&(q, _)| (q - x).saturating_sub(len))
}

/// One vehicle of an open road of several road lanes across a step, matched
/// by identity: where it was and where it went (a leaver's front past the
/// road's end, at its old front plus its exit speed).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Moved {
    /// Its identity.
    pub id: u64,
    /// Front cell, speed and road lane at the step before.
    pub was: (u32, u8, u8),
    /// Front cell (K or more for a leaver), speed and road lane after the
    /// lane-change sub-step (a leaver's: the road lane it left).
    pub now: (u64, u8, u8),
}

/// The step of an open road of `cells` cells and `count` road lanes of
/// vehicles `len` cells long: `moved` holds every vehicle of the step
/// before (the survivors and the leavers), with the same rules and
/// arguments as [`step`].
pub(crate) fn open_step(
    (cells, count, len): (u32, usize, u32),
    moved: &[Moved],
    rules: Option<LaneChangeRules>,
    (vmax, gap_rule): (u32, bool),
) -> Faults {
    let mut f = Faults::default();
    let lanes_of = |now: bool| {
        let mut out: Vec<Vec<(u32, u64)>> = vec![Vec::new(); count];
        for (i, m) in moved.iter().enumerate() {
            let l = if now { m.now.2 } else { m.was.2 };
            if let Some(lane) = out.get_mut(usize::from(l)) {
                lane.push((m.was.0, i as u64));
            }
        }
        for lane in &mut out {
            lane.sort_unstable();
        }
        out
    };
    let before = lanes_of(false);
    // After the sub-step: every vehicle at its old cell, in its new lane.
    let mid = lanes_of(true);
    let road = (cells, count, len);
    let changes = Changes::new(
        &before,
        road,
        (rules, vmax),
        true,
        beside_open,
        own_gap_open,
    );
    for m in moved {
        let id = m.id;
        let ((x, v_was, a), (to, v, b)) = (m.was, m.now);
        let (a, b, v_was) = (usize::from(a), usize::from(b), u32::from(v_was));
        if a != b && !changes.check(&mut f, (id, x, v_was), (a, b)) {
            continue;
        }
        let d = to.checked_sub(u64::from(x));
        if d != Some(u64::from(v)) {
            f.motion.add(id, || match d {
                Some(d) => format!("moved {d} cells (from {x} to {to}) at speed {v}"),
                None => format!("went back from cell {x} to {to}"),
            });
        }
    }
    // Each road lane after the sub-step: bodies apart, every vehicle within
    // its gap and behind its leader's rear; a road lane's front vehicle
    // leads nobody.
    let dist = |i: u64| {
        let m = &moved[i as usize];
        m.now.0.saturating_sub(u64::from(m.was.0))
    };
    for lane in &mid {
        for pair in lane.windows(2) {
            let ((x, i), (next, j)) = (pair[0], pair[1]);
            let (id, leader) = (moved[i as usize].id, moved[j as usize].id);
            let ahead = u64::from(next - x);
            follow(
                &mut f,
                (id, x, leader),
                ahead,
                len,
                (dist(i), dist(j)),
                gap_rule,
            );
        }
    }
    f
}

/// The step from `prev` (positions, speeds, road lanes, in identity order)
/// to `cur` on a ring of `cells` cells and `count` road lanes of vehicles
/// `len` cells long (positions are front cells) under
/// `rules` (`None`: not recorded, so only the rules' safety is checked
/// with the look-back `vmax`). `gap_rule`: whether a vehicle's move is
/// bounded by its gap (not for a model that anticipates its leader).
pub(crate) fn step(
    (cells, count, len): (u32, usize, u32),
    prev: (&[u32], &[u8], &[u8]),
    cur: (&[u32], &[u8], &[u8]),
    rules: Option<LaneChangeRules>,
    (vmax, gap_rule): (u32, bool),
) -> Faults {
    let (px, pv, pl) = prev;
    let (cx, cv, cl) = cur;
    let mut f = Faults::default();
    let k = u64::from(cells);
    let before = sorted(px, pl, count);
    // The configuration after the lane-change sub-step: every vehicle at
    // its old cell, in its new road lane.
    let mid = sorted(px, cl, count);
    let road = (cells, count, len);
    let changes = Changes::new(&before, road, (rules, vmax), false, beside, own_gap);
    for i in 0..px.len().min(cx.len()) {
        let id = i as u32;
        let (a, b) = (usize::from(pl[i]), usize::from(cl[i]));
        let (x, v_was) = (px[i], u32::from(pv[i]));
        if a != b && !changes.check(&mut f, (u64::from(id), x, v_was), (a, b)) {
            continue;
        }
        let d = (u64::from(cx[i]) + k - u64::from(x)) % k;
        if d != u64::from(cv[i]) {
            f.motion.add(id, || {
                format!("moved {d} cells (from {x} to {}) at speed {}", cx[i], cv[i])
            });
        }
    }
    // Each road lane after the sub-step: bodies apart (one-cell vehicles:
    // one per cell), then every vehicle within its gap and behind its
    // leader's rear.
    let moved = |i: u32| {
        let i = i as usize;
        (u64::from(cx[i]) + k - u64::from(px[i])) % k
    };
    for lane in &mid {
        let m = lane.len();
        for (j, &(x, id)) in lane.iter().enumerate() {
            if m == 1 {
                break;
            }
            let (next, leader) = lane[(j + 1) % m];
            let ahead = (u64::from(next) + k - u64::from(x)) % k;
            follow(
                &mut f,
                (id.into(), x, leader.into()),
                ahead,
                len,
                (moved(id), moved(leader)),
                gap_rule,
            );
        }
    }
    f
}

/// A measure of one road lane (sorted fronts with their vehicles) at a
/// front cell, given the road's cells and the vehicles' length.
type LaneFn<T, R> = fn(&[(u32, T)], u32, u32, u32) -> R;

/// The road lanes of a road before a step (sorted fronts with their
/// vehicles, of identity type `T`) and what a lane change on it is checked
/// against.
struct Changes<'a, T> {
    before: &'a [Vec<(u32, T)>],
    /// Cells, road lanes, vehicle length.
    road: (u32, usize, u32),
    /// The lane-change rules (`None`: not recorded).
    rules: Option<LaneChangeRules>,
    /// The look-back a change must exceed.
    ell_o_back: u32,
    /// Whether the road is open (a rear not yet on the road is reported
    /// as such).
    open: bool,
    /// The empty cells ahead and behind a front cell in another road lane
    /// ([`beside`], [`beside_open`]).
    beside: LaneFn<T, Option<(u32, u32)>>,
    /// The empty cells ahead in the vehicle's own road lane ([`own_gap`],
    /// [`own_gap_open`]).
    own_gap: LaneFn<T, u32>,
}

impl<'a, T> Changes<'a, T> {
    /// The changes on the road lanes `before` of a road of `road` (cells,
    /// road lanes, vehicle length) under `rules` (`None`: not recorded, so
    /// only the rules' safety is checked with the look-back `vmax`), open
    /// or not, with its measures of gaps.
    fn new(
        before: &'a [Vec<(u32, T)>],
        road: (u32, usize, u32),
        (rules, vmax): (Option<LaneChangeRules>, u32),
        open: bool,
        beside: LaneFn<T, Option<(u32, u32)>>,
        own_gap: LaneFn<T, u32>,
    ) -> Self {
        Self {
            before,
            road,
            rules,
            ell_o_back: rules.map_or(vmax, |r| r.ell_o_back),
            open,
            beside,
            own_gap,
        }
    }

    /// The checks of a lane change of vehicle `id` from road lane `a` to
    /// `b` with its front at cell `x` and its speed `v_was` at the step
    /// before, as in [`step`]. Returns whether the vehicle's move is to be
    /// checked further (false when the change itself could not be made).
    fn check(
        &self,
        f: &mut Faults,
        (id, x, v_was): (u64, u32, u32),
        (a, b): (usize, usize),
    ) -> bool {
        let (cells, count, len) = self.road;
        let (rules, ell_o_back, open) = (self.rules, self.ell_o_back, self.open);
        if a.abs_diff(b) > 1 || b >= count {
            f.far.add(id, || {
                format!("changed from road lane {a} to {b} in one step")
            });
            return false;
        }
        if rules.is_some_and(|r| r.mode == LaneChangeMode::None) {
            f.forbidden.add(id, || {
                format!("changed from road lane {a} to {b} under lane-change rules none")
            });
        }
        let Some((gap_o, gap_o_back)) = (self.beside)(&self.before[b], x, cells, len) else {
            f.unsafe_.add(id, || {
            if open && x + 1 < len {
                format!(
                    "changed from road lane {a} to {b} with its front at cell {x}, its rear ({len} cells long) not yet on the road"
                )
            } else if len == 1 {
                format!("changed from road lane {a} to {b} into cell {x}, which was taken")
            } else {
                format!(
                    "changed from road lane {a} to {b} with its front at cell {x}, beside a vehicle there ({len} cells long)"
                )
            }
        });
            return false;
        };
        if gap_o_back <= ell_o_back {
            f.unsafe_.add(id, || {
            format!(
                "changed from road lane {a} to {b} at cell {x} with {} behind it there, not more than the look-back {ell_o_back}",
                crate::words::count(u64::from(gap_o_back), "empty cell")
            )
        });
        } else if let Some(r) = rules {
            let gap = (self.own_gap)(&self.before[a], x, cells, len);
            let look = v_was + r.ell_plus;
            let needs_incentive = b > a || r.mode == LaneChangeMode::Symmetric;
            if needs_incentive && gap >= look {
                f.unmotivated.add(id, || {
                format!(
                    "changed from road lane {a} to {b} at speed {v_was} with a gap of {gap}, not hindered (gap below {look})"
                )
            });
            } else if gap_o <= look {
                f.unmotivated.add(id, || {
                format!(
                    "changed from road lane {a} to {b} at speed {v_was} to a gap of {gap_o}, not more than {look}"
                )
            });
            }
        }
        true
    }
}

/// The checks of vehicle `id`, with its front at cell `x` after the
/// lane-change sub-step, against its `leader` in its road lane, whose front
/// is `ahead` cells further: their bodies (`len` cells) apart, and its move
/// `d` within its gap (when `gap_rule`) and not past the leader's rear
/// after the leader's move `d_leader`.
fn follow(
    f: &mut Faults,
    (id, x, leader): (u64, u32, u64),
    ahead: u64,
    len: u32,
    (d, d_leader): (u64, u64),
    gap_rule: bool,
) {
    if ahead < u64::from(len) {
        f.conflict.add(id, || {
            if ahead == 0 {
                format!("ended in cell {x} of its road lane together with vehicle {leader}")
            } else {
                format!(
                    "ended with its front at cell {x}, {ahead} behind the front of vehicle {leader} in its road lane, their bodies ({len} cells) overlapping"
                )
            }
        });
        return;
    }
    let g = ahead - u64::from(len);
    if gap_rule && d > g {
        f.gap.add(id, || {
            format!("moved {d} with a gap of {g} in its road lane")
        });
    }
    if d > g + d_leader {
        f.overtake.add(id, || {
            format!(
                "moved {d} past its leader in its road lane, vehicle {leader}, {} ahead",
                crate::words::count(g + d_leader, "cell")
            )
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beside_and_ahead_count_the_empty_cells_as_the_simulation() {
        let lane = vec![(2, 0), (5, 1), (9, 2)];
        assert_eq!(beside(&lane, 3, 10, 1), Some((1, 0)));
        assert_eq!(beside(&lane, 5, 10, 1), None);
        assert_eq!(beside(&lane, 0, 10, 1), Some((1, 0)));
        assert_eq!(beside(&[], 4, 10, 1), Some((9, 9)));
        assert_eq!(beside(&[(4, 0)], 6, 10, 1), Some((7, 1)));
        assert_eq!(own_gap(&lane, 5, 10, 1), 3);
        assert_eq!(own_gap(&lane, 9, 10, 1), 2);
        assert_eq!(own_gap(&[(4, 0)], 4, 10, 1), 9);
        // Vehicles of 3 cells on 20: fronts at 4 (body 2..4) and 12
        // (10..12). A front at 8 takes 6..8: 1 empty cell ahead (to 10), 1
        // behind (5); at 10 or 6 a body would overlap one of theirs.
        let long = vec![(4, 0), (12, 1)];
        assert_eq!(beside(&long, 8, 20, 3), Some((1, 1)));
        assert_eq!(beside(&long, 9, 20, 3), Some((0, 2)));
        assert_eq!(beside(&long, 10, 20, 3), None);
        assert_eq!(beside(&long, 6, 20, 3), None);
        assert_eq!(beside(&long, 7, 20, 3), Some((2, 0)));
        // Across cell 0: a front at 1 takes 19, 0, 1; the front at 12 is
        // 6 empty cells behind its rear, the body at 2..4 none ahead.
        assert_eq!(beside(&long, 1, 20, 3), Some((0, 6)));
        assert_eq!(beside(&long, 2, 20, 3), None);
        assert_eq!(beside(&[(12, 1)], 1, 20, 3), Some((8, 6)));
        assert_eq!(beside(&[], 1, 20, 3), Some((17, 17)));
        assert_eq!(own_gap(&long, 4, 20, 3), 5);
        assert_eq!(own_gap(&long, 12, 20, 3), 9);
        assert_eq!(own_gap(&[(12, 1)], 12, 20, 3), 17);
        // Overlaps within a road lane, across cell 0 too.
        assert_eq!(overlap(std::slice::from_ref(&long), 20, 3, false), None);
        assert_eq!(
            overlap(&[vec![(4, 0), (6, 1)]], 20, 3, false),
            Some((0, 4, 0, 1, 2))
        );
        assert_eq!(
            overlap(&[vec![(1, 0), (19, 1)]], 20, 3, false),
            Some((0, 19, 1, 0, 2))
        );
        assert_eq!(
            overlap(&[vec![(3, 0), (3, 1)]], 20, 1, false),
            Some((0, 3, 0, 1, 0))
        );
    }

    const RULES: LaneChangeRules = LaneChangeRules {
        mode: LaneChangeMode::Symmetric,
        ell_plus: 1,
        ell_o_back: 5,
        p_change: 1.0,
    };

    /// Two road lanes of 20 cells: vehicle 0 hindered by vehicle 1 in road
    /// lane 0 changes to the empty road lane 1 and drives on.
    #[test]
    fn a_lawful_change_passes_and_corruptions_are_named() {
        let prev = (&[3, 4, 15][..], &[2, 0, 0][..], &[0, 0, 0][..]);
        let cur = (&[6, 4, 15][..], &[3, 0, 0][..], &[1, 0, 0][..]);
        let check = |cur: (&[u32], &[u8], &[u8]), rules| {
            step((20, 3, 1), prev, cur, Some(rules), (5, true))
        };
        let f = check(cur, RULES);
        assert_eq!(
            [
                f.far.count,
                f.unsafe_.count,
                f.unmotivated.count,
                f.gap.count,
                f.overtake.count
            ],
            [0; 5],
            "{f:?}"
        );
        // Teleported two road lanes.
        let f = check((&[6, 4, 15], &[3, 0, 0], &[2, 0, 0]), RULES);
        assert_eq!(f.far.count, 1);
        // Under none.
        let none = LaneChangeRules {
            mode: LaneChangeMode::None,
            ..RULES
        };
        assert_eq!(check(cur, none).forbidden.count, 1);
        // A look-back longer than the room behind: vehicle 2 sits 8 cells
        // behind cell 3 in road lane 1, look-back 10.
        let prev_busy = (&[3, 4, 15][..], &[2, 0, 0][..], &[0, 0, 1][..]);
        let cur_busy = (&[6, 4, 17][..], &[3, 0, 2][..], &[1, 0, 1][..]);
        let f = step(
            (20, 3, 1),
            prev_busy,
            cur_busy,
            Some(LaneChangeRules {
                ell_o_back: 10,
                ..RULES
            }),
            (5, true),
        );
        assert_eq!(f.unsafe_.count, 1, "{f:?}");
        // An overtake within road lane 0: vehicle 1 jumps past vehicle 2.
        let f = check((&[6, 17, 15], &[3, 3, 0], &[1, 0, 0]), RULES);
        assert_eq!((f.overtake.count, f.gap.count), (1, 1), "{f:?}");
        // A vehicle that was not hindered (gap 10, speed 0).
        let prev_free = (&[3, 14, 15][..], &[0, 0, 0][..], &[0, 0, 0][..]);
        let f = step(
            (20, 3, 1),
            prev_free,
            (&[3, 14, 15], &[0, 0, 0], &[1, 0, 0]),
            Some(RULES),
            (5, true),
        );
        assert_eq!(f.unmotivated.count, 1, "{f:?}");
    }
}
