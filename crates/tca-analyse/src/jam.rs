//! Jams: maximal clusters of consecutive stopped vehicles bumper to bumper,
//! tracked from step to step by overlap, with their sizes, lifetimes, the
//! speeds of their fronts and the rate at which vehicles leave their heads.
//!
//! A jam at a step is a run of vehicles i..=j in ring order, all with v = 0
//! and gap 0 to the next one, of at least `min_size` vehicles. Its upstream
//! front is the cell of its last vehicle (i, the tail), its downstream front
//! the cell of its first (j, the head). A jam of step t + 1 continues the jam
//! of step t whose cells it overlaps most (and that overlaps it most); the
//! others end there, and unmatched clusters start new jams. Front speeds are
//! the displacement of a front between the jam's first and last step over
//! that time, in cells/s, positive downstream (with the traffic), negative
//! upstream. The vehicles that leave a jam's head between two steps are
//! counted by identity: the head vehicle of step t, minus the head vehicle
//! of step t + 1, when the latter lies behind the former. On a road of
//! several road lanes, where vehicles enter and leave a road lane sideways,
//! the frames carry each vehicle's identity ([`JamTracker::push`]'s `ids`)
//! and the vehicles out of a jam are those of its step-t members that drive
//! on in the same road lane at step t + 1, or off its end; members that
//! changed road lane left it sideways and are not its outflow.

use std::collections::{BTreeMap, HashMap};

/// What counts as a jam and which jams enter the summary's averages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JamOptions {
    /// Fewest vehicles in a jam (`--jam-min`, default 2).
    pub min_size: u32,
    /// Fewest steps a jam must live for its front speeds and outflow to
    /// enter the summary (`--jam-min-lifetime`, default 20).
    pub min_lifetime: u64,
}

impl Default for JamOptions {
    fn default() -> Self {
        Self {
            min_size: 2,
            min_lifetime: 20,
        }
    }
}

/// One finished jam, a row of `jams.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct JamRow {
    /// Number in order of appearance, from 0.
    pub id: u64,
    /// First step it was seen.
    pub first_step: u64,
    /// Last step it was seen.
    pub last_step: u64,
    /// Largest size, vehicles.
    pub max_size: u64,
    /// Sum of its sizes over its steps.
    pub size_steps: u64,
    /// Net displacement of the upstream front (tail), cells.
    pub tail_moved: i64,
    /// Net displacement of the downstream front (head), cells.
    pub head_moved: i64,
    /// Vehicles that left its head.
    pub vehicles_out: u64,
}

impl JamRow {
    /// Steps seen: last - first + 1.
    pub fn lifetime(&self) -> u64 {
        self.last_step - self.first_step + 1
    }

    /// Mean size over its steps.
    pub fn mean_size(&self) -> f64 {
        self.size_steps as f64 / self.lifetime() as f64
    }

    /// Upstream front speed, cells/s (`None` for a jam of one step).
    pub fn upstream_front_speed(&self) -> Option<f64> {
        let dt = self.last_step - self.first_step;
        (dt > 0).then(|| self.tail_moved as f64 / dt as f64)
    }

    /// Downstream front speed, cells/s (`None` for a jam of one step).
    pub fn downstream_front_speed(&self) -> Option<f64> {
        let dt = self.last_step - self.first_step;
        (dt > 0).then(|| self.head_moved as f64 / dt as f64)
    }
}

/// A cluster of one step: tail cell (0..K), size, tail and head indices.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    tail: i64,
    size: u64,
    head_index: usize,
}

#[derive(Debug, Clone)]
struct Live {
    row: JamRow,
    now: Cluster,
}

/// Follows the jams of a sequence of frames.
#[derive(Debug, Clone, Default)]
pub struct JamTracker {
    opts: JamOptions,
    live: Vec<Live>,
    clusters: Vec<Cluster>,
    finished: Vec<JamRow>,
    /// Jam-steps by size.
    sizes: Vec<u64>,
    next_id: u64,
    last: Option<(u64, u64, usize)>,
    /// Identified frames: the identities of the frame before, in its
    /// driving order.
    ids_before: Vec<u64>,
    /// Identified frames: each identity's index in the frame now.
    index: HashMap<u64, usize>,
}

/// Summary statistics of the jams of a window.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JamSummary {
    /// Jams seen.
    pub count: u64,
    /// Mean size over jam-steps.
    pub mean_size: f64,
    /// Mean lifetime, steps.
    pub mean_lifetime: f64,
    /// Jams living at least `min_lifetime` steps.
    pub long_lived: u64,
    /// Median and mean upstream front speed of those, cells/s.
    pub upstream_front_speed: (Option<f64>, Option<f64>),
    /// Median and mean downstream front speed of those, cells/s.
    pub downstream_front_speed: (Option<f64>, Option<f64>),
    /// Jam outflow J_out: vehicles leaving heads per jam and step over the
    /// long-lived jams, vehicles/s.
    pub outflow: Option<f64>,
}

/// The finished analysis of the jams.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JamResult {
    /// The options used.
    pub min_size: u32,
    /// See [`JamOptions::min_lifetime`].
    pub min_lifetime: u64,
    /// Every jam, in order of appearance (jams alive at the window's end
    /// end there).
    pub jams: Vec<JamRow>,
    /// Jam-steps by size (index = size).
    pub sizes: Vec<u64>,
}

impl JamTracker {
    /// A tracker with these options.
    pub fn new(opts: JamOptions) -> Self {
        Self {
            opts,
            ..Self::default()
        }
    }

    /// Adds one frame: `gaps` and `speeds` in ring order, vehicle 0 at
    /// `first` on `cells` cells; `next_id` as in [`crate::Frame`] (it tells
    /// how vehicle indices shift on an open road). `touching` is the
    /// recorded gap of two vehicles bumper to bumper: L - 1 for vehicles of
    /// L cells, whose recorded gap is the distance to the next position
    /// minus one. `ids`, each vehicle's identity in the order of `speeds`
    /// and those of the road lane's leavers of the step, are for one road
    /// lane of several, where N varies and vehicles come and go sideways
    /// (`None`: one lane, whose indices follow the vehicles).
    pub fn push(
        &mut self,
        step: u64,
        (cells, first, open, next_id): (u32, u32, bool, u64),
        (gaps, touching): (&[u32], u32),
        speeds: &[u8],
        ids: Option<(&[u64], &[u64])>,
    ) {
        let n = speeds.len();
        let k = i64::from(cells);
        self.find_clusters(first, cells, open, (gaps, touching), speeds);
        let consecutive = matches!(self.last, Some((s, _, nn))
            if s + 1 == step && (open || ids.is_some() || nn == n));
        let shift = match self.last {
            Some((_, id, _)) if open => next_id.saturating_sub(id) as usize,
            _ => 0,
        };
        let mut old = std::mem::take(&mut self.live);
        if !consecutive {
            self.finished.extend(old.drain(..).map(|l| l.row));
        }
        // Old intervals on the line, with copies one ring before and after
        // so that wrapped jams overlap their successors; all disjoint, so
        // sorted by tail they are sorted by head too.
        let mut line: Vec<(i64, i64, usize)> = Vec::with_capacity(3 * old.len());
        for s in if open { vec![0] } else { vec![-k, 0, k] } {
            for (j, l) in old.iter().enumerate() {
                let t = l.now.tail + s;
                line.push((t, t + l.now.size as i64 - 1, j));
            }
        }
        line.sort_unstable();
        // Overlaps (new cluster, old jam, cells in common, shift).
        let mut pairs = Vec::new();
        for (c, cl) in self.clusters.iter().enumerate() {
            let (a, b) = (cl.tail, cl.tail + cl.size as i64 - 1);
            let mut j = line.partition_point(|x| x.1 < a);
            while j < line.len() && line[j].0 <= b {
                let (t, h, o) = line[j];
                pairs.push((c, o, b.min(h) - a.max(t) + 1, t - old[o].now.tail));
                j += 1;
            }
        }
        // Each side's best partner (most cells in common, then the lowest
        // index); a pair continues when both agree.
        let better = |p: &(usize, usize, i64, i64), q: Option<usize>, by_new: bool| match q {
            None => true,
            Some(q) => {
                let q: &(usize, usize, i64, i64) = &pairs[q];
                let (pi, qi) = if by_new { (p.1, q.1) } else { (p.0, q.0) };
                p.2 > q.2 || (p.2 == q.2 && pi < qi)
            }
        };
        let mut best_new: Vec<Option<usize>> = vec![None; self.clusters.len()];
        let mut best_old: Vec<Option<usize>> = vec![None; old.len()];
        for (i, p) in pairs.iter().enumerate() {
            if better(p, best_new[p.0], true) {
                best_new[p.0] = Some(i);
            }
            if better(p, best_old[p.1], false) {
                best_old[p.1] = Some(i);
            }
        }
        if let Some((ids, _)) = ids
            && !old.is_empty()
        {
            self.index.clear();
            self.index
                .extend(ids.iter().enumerate().map(|(i, &id)| (id, i)));
        }
        let mut taken = vec![false; old.len()];
        let mut next = Vec::with_capacity(self.clusters.len());
        for (c, cl) in self.clusters.clone().into_iter().enumerate() {
            self.count_size(cl.size);
            let matched = best_new[c]
                .filter(|&i| best_old[pairs[i].1] == Some(i))
                .map(|i| pairs[i]);
            match matched {
                Some((_, o, _, s)) => {
                    taken[o] = true;
                    let l = &old[o];
                    let mut row = l.row.clone();
                    row.last_step = step;
                    row.size_steps += cl.size;
                    row.max_size = row.max_size.max(cl.size);
                    row.tail_moved += cl.tail - (l.now.tail + s);
                    let head_before = l.now.tail + s + l.now.size as i64 - 1;
                    row.head_moved += cl.tail + cl.size as i64 - 1 - head_before;
                    if let Some((_, left)) = ids {
                        row.vehicles_out += self.driven_out(&l.now, speeds, left);
                    } else {
                        let h = l.now.head_index + shift;
                        let out = if open {
                            h.saturating_sub(cl.head_index)
                        } else {
                            (h + n - cl.head_index) % n.max(1)
                        };
                        if out as u64 <= l.now.size {
                            row.vehicles_out += out as u64;
                        }
                    }
                    next.push(Live { row, now: cl });
                }
                None => {
                    let row = JamRow {
                        id: self.next_id,
                        first_step: step,
                        last_step: step,
                        max_size: cl.size,
                        size_steps: cl.size,
                        tail_moved: 0,
                        head_moved: 0,
                        vehicles_out: 0,
                    };
                    self.next_id += 1;
                    next.push(Live { row, now: cl });
                }
            }
        }
        for (o, l) in old.into_iter().enumerate() {
            if !taken[o] {
                self.finished.push(l.row);
            }
        }
        self.live = next;
        self.last = Some((step, next_id, n));
        if let Some((ids, _)) = ids {
            self.ids_before.clear();
            self.ids_before.extend_from_slice(ids);
        }
    }

    /// The members of the jam `was` of the frame before (identified
    /// frames) that now move in the same road lane or have `left` it off
    /// its end: they drove out of its head, since a stopped vehicle bumper
    /// to bumper behind a stopped one cannot move. [`JamTracker::index`]
    /// holds the frame now.
    fn driven_out(&self, was: &Cluster, speeds: &[u8], left: &[u64]) -> u64 {
        let m = self.ids_before.len();
        let size = (was.size as usize).min(m);
        (0..size)
            .map(|d| self.ids_before[(was.head_index + m - d) % m.max(1)])
            .filter(|id| left.contains(id) || self.index.get(id).is_some_and(|&i| speeds[i] > 0))
            .count() as u64
    }

    fn count_size(&mut self, size: u64) {
        let s = size as usize;
        if self.sizes.len() <= s {
            self.sizes.resize(s + 1, 0);
        }
        self.sizes[s] += 1;
    }

    fn find_clusters(
        &mut self,
        first: u32,
        cells: u32,
        open: bool,
        (gaps, touching): (&[u32], u32),
        speeds: &[u8],
    ) {
        self.clusters.clear();
        let n = speeds.len();
        if n == 0 {
            return;
        }
        // Vehicle i is linked to its leader i + 1 when both are stopped and
        // touch; an open road's front vehicle has no leader.
        let link = |i: usize| {
            (!open || i + 1 < n)
                && speeds[i] == 0
                && gaps[i] == touching
                && speeds[(i + 1) % n] == 0
        };
        // Start after a broken link so no cluster is cut in two.
        let start = if open {
            0
        } else {
            match (0..n).find(|&i| !link(i)) {
                Some(i) => (i + 1) % n,
                None => {
                    // The whole ring is one standing jam.
                    if n as u64 >= u64::from(self.opts.min_size) {
                        self.clusters.push(Cluster {
                            tail: i64::from(first),
                            size: n as u64,
                            head_index: n - 1,
                        });
                    }
                    return;
                }
            }
        };
        // Cells of vehicles from the start, unwrapped.
        let mut cell = u64::from(first);
        for &g in &gaps[..start] {
            cell += u64::from(g) + 1;
        }
        let k = u64::from(cells);
        let mut i = 0;
        while i < n {
            let a = (start + i) % n;
            let tail_cell = cell % k;
            let mut size = 1;
            while i + size - 1 < n - 1 && link((start + i + size - 1) % n) {
                size += 1;
            }
            let mut c = 0u64;
            for j in 0..size {
                c += u64::from(gaps[(a + j) % n]) + 1;
            }
            if speeds[a] == 0 && size as u64 >= u64::from(self.opts.min_size) {
                self.clusters.push(Cluster {
                    tail: tail_cell as i64,
                    size: size as u64,
                    head_index: (a + size - 1) % n,
                });
            }
            cell += c;
            i += size;
        }
    }

    /// Ends every jam still alive and returns them all.
    pub fn finish(mut self) -> JamResult {
        self.finished.extend(self.live.drain(..).map(|l| l.row));
        self.finished.sort_by_key(|r| r.id);
        JamResult {
            min_size: self.opts.min_size,
            min_lifetime: self.opts.min_lifetime,
            jams: self.finished,
            sizes: self.sizes,
        }
    }
}

fn median_mean(mut x: Vec<f64>) -> (Option<f64>, Option<f64>) {
    if x.is_empty() {
        return (None, None);
    }
    x.sort_by(f64::total_cmp);
    let n = x.len();
    let median = if n % 2 == 1 {
        x[n / 2]
    } else {
        (x[n / 2 - 1] + x[n / 2]) / 2.0
    };
    (Some(median), Some(x.iter().sum::<f64>() / n as f64))
}

impl JamResult {
    /// The summary statistics.
    pub fn summary(&self) -> JamSummary {
        let count = self.jams.len() as u64;
        let steps: u64 = self.jams.iter().map(JamRow::lifetime).sum();
        let size_steps: u64 = self.jams.iter().map(|r| r.size_steps).sum();
        let long: Vec<&JamRow> = self
            .jams
            .iter()
            .filter(|r| r.lifetime() >= self.min_lifetime.max(2))
            .collect();
        let out: u64 = long.iter().map(|r| r.vehicles_out).sum();
        let dt: u64 = long.iter().map(|r| r.last_step - r.first_step).sum();
        JamSummary {
            count,
            mean_size: if steps == 0 {
                0.0
            } else {
                size_steps as f64 / steps as f64
            },
            mean_lifetime: if count == 0 {
                0.0
            } else {
                steps as f64 / count as f64
            },
            long_lived: long.len() as u64,
            upstream_front_speed: median_mean(
                long.iter()
                    .filter_map(|r| r.upstream_front_speed())
                    .collect(),
            ),
            downstream_front_speed: median_mean(
                long.iter()
                    .filter_map(|r| r.downstream_front_speed())
                    .collect(),
            ),
            outflow: (dt > 0).then(|| out as f64 / dt as f64),
        }
    }

    /// Jams by lifetime: (lifetime, jams).
    pub fn lifetimes(&self) -> BTreeMap<u64, u64> {
        let mut m = BTreeMap::new();
        for r in &self.jams {
            *m.entry(r.lifetime()).or_insert(0) += 1;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaps of vehicles at `x` (ring order) on `k` cells.
    fn gaps(x: &[u32], k: u32) -> Vec<u32> {
        (0..x.len())
            .map(|i| {
                let next = x[(i + 1) % x.len()];
                (next + k - x[i] - 1) % k
            })
            .collect()
    }

    fn track(k: u32, frames: &[(Vec<u32>, Vec<u8>)], opts: JamOptions) -> JamResult {
        let mut t = JamTracker::new(opts);
        for (step, (x, v)) in frames.iter().enumerate() {
            t.push(step as u64, (k, x[0], false, 0), (&gaps(x, k), 0), v, None);
        }
        t.finish()
    }

    #[test]
    fn a_dissolving_jam_loses_one_vehicle_per_step_at_its_head() {
        // Five vehicles stopped in cells 50..=54; at step t the t front ones
        // have left (moving, far ahead), the tail stays.
        let frames: Vec<(Vec<u32>, Vec<u8>)> = (0..5u32)
            .map(|t| {
                let x: Vec<u32> = (0..5)
                    .map(|m| {
                        if m + t < 5 {
                            50 + m
                        } else {
                            60 + 2 * m + 10 * t
                        }
                    })
                    .collect();
                let v = (0..5).map(|m| u8::from(m + t >= 5)).collect();
                (x, v)
            })
            .collect();
        let r = track(
            100,
            &frames,
            JamOptions {
                min_size: 2,
                min_lifetime: 2,
            },
        );
        assert_eq!(r.jams.len(), 1);
        let j = &r.jams[0];
        assert_eq!(
            (j.first_step, j.last_step, j.lifetime(), j.max_size),
            (0, 3, 4, 5)
        );
        assert_eq!(j.mean_size(), 3.5);
        assert_eq!(j.upstream_front_speed(), Some(0.0));
        assert_eq!(j.downstream_front_speed(), Some(-1.0));
        assert_eq!(j.vehicles_out, 3);
        let s = r.summary();
        assert_eq!(s.outflow, Some(1.0));
        assert_eq!(r.sizes, vec![0, 0, 1, 1, 1, 1]);
    }

    #[test]
    fn a_jam_moving_upstream_across_the_wrap_keeps_its_identity() {
        // A block of 3 stopped vehicles on 10 cells, with 2 moving ones:
        // each step the head vehicle leaves and one joins at the tail, so
        // both fronts move upstream at 1 cell/s, through cell 0.
        let k = 10u32;
        let frames: Vec<(Vec<u32>, Vec<u8>)> = (0..6u32)
            .map(|t| {
                let tail = (2 + k - t) % k;
                // Ring order from the tail: 3 stopped, then 2 movers spread
                // in the 7 cells ahead.
                let x: Vec<u32> = [0, 1, 2, 4, 7].iter().map(|d| (tail + d) % k).collect();
                // Rotate so vehicle indices follow one vehicle: index of the
                // head vehicle drops by one each step (the one behind takes over).
                let mut xv: Vec<(u32, u8)> = x
                    .iter()
                    .zip([0u8, 0, 0, 1, 1])
                    .map(|(&c, v)| (c, v))
                    .collect();
                xv.rotate_left((t % 5) as usize);
                xv.into_iter().unzip()
            })
            .collect();
        let r = track(
            k,
            &frames,
            JamOptions {
                min_size: 2,
                min_lifetime: 2,
            },
        );
        assert_eq!(r.jams.len(), 1, "{:?}", r.jams);
        let j = &r.jams[0];
        assert_eq!((j.lifetime(), j.max_size, j.size_steps), (6, 3, 18));
        assert_eq!(j.upstream_front_speed(), Some(-1.0));
        assert_eq!(j.downstream_front_speed(), Some(-1.0));
        assert_eq!(j.vehicles_out, 5);
    }

    #[test]
    fn single_stopped_vehicles_and_moving_touching_ones_are_no_jams() {
        let x = vec![0, 1, 5, 6, 7];
        let v = vec![0, 1, 0, 0, 3];
        let r = track(20, &[(x, v)], JamOptions::default());
        // Only 5, 6 (both stopped, touching); 7 moves.
        assert_eq!(r.jams.len(), 1);
        assert_eq!(r.jams[0].max_size, 2);
        let r = track(
            20,
            &[(vec![3, 4, 5], vec![0, 0, 0])],
            JamOptions {
                min_size: 4,
                min_lifetime: 1,
            },
        );
        assert!(r.jams.is_empty());
    }

    /// A road lane of several: frames with identities, N varying.
    fn track_ids(k: u32, frames: &[(Vec<u32>, Vec<u8>, Vec<u64>)]) -> JamResult {
        let mut t = JamTracker::new(JamOptions {
            min_size: 2,
            min_lifetime: 2,
        });
        for (step, (x, v, ids)) in frames.iter().enumerate() {
            let g = gaps(x, k);
            t.push(
                step as u64,
                (k, x[0], false, 0),
                (&g, 0),
                v,
                Some((ids, &[])),
            );
        }
        t.finish()
    }

    /// A jam's head that changes road lane leaves it sideways: only the
    /// member that then drives on in the road lane is its outflow (by
    /// indices, the head's going would count as one more).
    #[test]
    fn a_member_that_changes_road_lane_is_no_outflow() {
        let frames = [
            // Vehicles 0..=3 stopped in cells 2..=5, vehicle 4 moving.
            (
                vec![2, 3, 4, 5, 8],
                vec![0, 0, 0, 0, 1],
                vec![0, 1, 2, 3, 4],
            ),
            // Vehicle 3, the head, changed road lane.
            (vec![2, 3, 4, 9], vec![0, 0, 0, 1], vec![0, 1, 2, 4]),
            // Vehicle 2 drives on.
            (vec![2, 3, 5, 0], vec![0, 0, 1, 1], vec![0, 1, 2, 4]),
        ];
        let r = track_ids(10, &frames);
        assert_eq!(r.jams.len(), 1, "{:?}", r.jams);
        let j = &r.jams[0];
        assert_eq!((j.lifetime(), j.max_size, j.size_steps), (3, 4, 9));
        assert_eq!(j.vehicles_out, 1);
        assert_eq!(j.downstream_front_speed(), Some(-1.0));
    }
}
