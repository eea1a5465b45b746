//! Distributions of v, g_s, g_t, h_s and h_t over a window, from one joint
//! (v, g_s) histogram.
//!
//! Every per-vehicle quantity of measurements.md is a function of the pair
//! (v, g_s): h_s = 1 + g_s, g_t = g_s / v and h_t = rho + g_t = (g_s + 1) / v
//! (rho = 1 / v, the time one cell is occupied). Counting pairs therefore
//! gives all five distributions exactly, including the exact median of the
//! time gap, which the paper uses because g_t is infinite for stopped
//! vehicles. The hot loop does one increment per vehicle.

use serde::{Deserialize, Serialize};

/// Gaps at or beyond this many cells share one overflow class per speed
/// (with exact sums, so means and standard deviations stay exact). It bounds
/// the memory on huge, sparse rings; below it everything is exact.
pub const GAP_CAP: u32 = 1 << 16;

/// Most classes of a time gap or time headway histogram: with `--time-class`
/// w and time values up to t, t / w classes must stay below this.
pub const MAX_TIME_CLASSES: usize = 1 << 20;

/// Counts of (v, g_s) pairs over a window.
///
/// It serializes sparsely (the non-zero classes only, overflow sums as
/// decimal strings since they are 128-bit), so shards of a batch can carry
/// it to the merge; deserializing checks every class against the cap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "HistogramParts", try_from = "HistogramParts")]
pub struct JointHistogram {
    /// Gap classes per speed row: `0..cap` exact, `cap` the overflow class.
    cap: u32,
    /// Row-major counts, `(cap + 1)` per speed.
    counts: Vec<u64>,
    /// Speed rows allocated (v in `0..rows`).
    rows: usize,
    /// Per speed: sum of the overflowed gaps.
    overflow_sum: Vec<u128>,
    /// Per speed: sum of the squared overflowed gaps.
    overflow_sq: Vec<u128>,
}

impl JointHistogram {
    /// An empty histogram for a ring of `cells` cells.
    pub fn new(cells: u32) -> Self {
        Self::with_cap(cells.clamp(1, GAP_CAP))
    }

    /// An empty histogram with an explicit gap cap (tests use small ones).
    pub fn with_cap(cap: u32) -> Self {
        Self {
            cap,
            counts: Vec::new(),
            rows: 0,
            overflow_sum: Vec::new(),
            overflow_sq: Vec::new(),
        }
    }

    /// Makes room for speeds up to `vmax`. Called once per frame with the
    /// frame's largest speed, so the per-vehicle loop needs no check.
    #[inline]
    pub fn reserve_speed(&mut self, vmax: u8) {
        let need = usize::from(vmax) + 1;
        if need > self.rows {
            self.rows = need;
            self.counts.resize(need * self.stride(), 0);
            self.overflow_sum.resize(need, 0);
            self.overflow_sq.resize(need, 0);
        }
    }

    #[inline]
    fn stride(&self) -> usize {
        self.cap as usize + 1
    }

    /// Counts one vehicle. `v` must be within the reserved speeds.
    #[inline(always)]
    pub fn add(&mut self, v: u8, g: u32) {
        let stride = self.stride();
        if g >= self.cap {
            self.add_overflow(v, g);
        } else {
            self.counts[usize::from(v) * stride + g as usize] += 1;
        }
    }

    #[cold]
    fn add_overflow(&mut self, v: u8, g: u32) {
        let stride = self.stride();
        let v = usize::from(v);
        self.counts[v * stride + self.cap as usize] += 1;
        self.overflow_sum[v] += u128::from(g);
        self.overflow_sq[v] += u128::from(g) * u128::from(g);
    }

    /// Counts `c` vehicles with speed `v` and gap `g` (speed reserved).
    pub fn add_many(&mut self, v: u8, g: u32, c: u64) {
        let stride = self.stride();
        if g >= self.cap {
            let vi = usize::from(v);
            self.counts[vi * stride + self.cap as usize] += c;
            self.overflow_sum[vi] += u128::from(g) * u128::from(c);
            self.overflow_sq[vi] += u128::from(g) * u128::from(g) * u128::from(c);
        } else {
            self.counts[usize::from(v) * stride + g as usize] += c;
        }
    }

    /// Adds another histogram (same cap) into this one.
    pub fn merge(&mut self, other: &Self) {
        assert_eq!(self.cap, other.cap, "histograms of different gap caps");
        if other.rows > 0 {
            self.reserve_speed((other.rows - 1) as u8);
        }
        let stride = self.stride();
        for v in 0..other.rows {
            for g in 0..stride {
                self.counts[v * stride + g] += other.counts[v * stride + g];
            }
            self.overflow_sum[v] += other.overflow_sum[v];
            self.overflow_sq[v] += other.overflow_sq[v];
        }
    }

    /// The gap cap.
    pub fn cap(&self) -> u32 {
        self.cap
    }

    /// Count of vehicles with speed `v` and gap `g` (`g == cap` is the overflow class).
    pub fn count(&self, v: u8, g: u32) -> u64 {
        let v = usize::from(v);
        if v >= self.rows || g > self.cap {
            return 0;
        }
        self.counts[v * self.stride() + g as usize]
    }

    /// Vehicle-steps counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Largest speed row that holds a count (0 if empty).
    pub fn max_speed(&self) -> u8 {
        (0..self.rows)
            .rev()
            .find(|&v| self.row(v).iter().any(|&c| c > 0))
            .unwrap_or(0) as u8
    }

    fn row(&self, v: usize) -> &[u64] {
        let s = self.stride();
        &self.counts[v * s..(v + 1) * s]
    }

    /// Sum and sum of squares of the gaps in row `v` (overflow included, exactly).
    fn row_gap_sums(&self, v: usize) -> (u64, f64, f64) {
        let row = self.row(v);
        let (mut n, mut s, mut s2) = (0u64, 0u128, 0u128);
        for (g, &c) in row[..self.cap as usize].iter().enumerate() {
            n += c;
            s += g as u128 * u128::from(c);
            s2 += (g * g) as u128 * u128::from(c);
        }
        n += row[self.cap as usize];
        s += self.overflow_sum[v];
        s2 += self.overflow_sq[v];
        (n, s as f64, s2 as f64)
    }

    /// The speed distribution: counts per class v = 0..=vmax.
    pub fn speed_counts(&self) -> Vec<u64> {
        if self.rows == 0 {
            return Vec::new();
        }
        (0..=usize::from(self.max_speed()))
            .map(|v| self.row(v).iter().sum())
            .collect()
    }

    /// The space-gap distribution: counts per class g_s = 0.. (the last
    /// class is the overflow class if any gap reached the cap).
    pub fn gap_counts(&self) -> Vec<u64> {
        let mut out = vec![0u64; self.stride()];
        for v in 0..self.rows {
            for (o, &c) in out.iter_mut().zip(self.row(v)) {
                *o += c;
            }
        }
        let last = out.iter().rposition(|&c| c > 0).map_or(1, |i| i + 1);
        out.truncate(last);
        out
    }

    /// Whether any gap fell into the overflow class.
    pub fn overflowed(&self) -> bool {
        (0..self.rows).any(|v| self.row(v)[self.cap as usize] > 0)
    }

    /// Statistics of the speed v in cells/s.
    pub fn speed_stats(&self) -> Stats {
        let counts = self.speed_counts();
        let (mut n, mut s, mut s2) = (0u64, 0f64, 0f64);
        for (v, &c) in counts.iter().enumerate() {
            n += c;
            s += v as f64 * c as f64;
            s2 += (v * v) as f64 * c as f64;
        }
        Stats::from_sums(n, s, s2, 0, median_of_classes(&counts))
    }

    /// Statistics of the space gap g_s (`offset` 0) or the space headway
    /// h_s = 1 + g_s (`offset` 1), in cells.
    pub fn gap_stats(&self, offset: u32) -> Stats {
        let (mut n, mut s, mut s2) = (0u64, 0f64, 0f64);
        for v in 0..self.rows {
            let (rn, rs, rs2) = self.row_gap_sums(v);
            n += rn;
            s += rs;
            s2 += rs2;
        }
        // Shift the moments: sum(g + o) = s + o n, sum((g + o)^2) = s2 + 2 o s + o^2 n.
        let o = f64::from(offset);
        let nf = n as f64;
        let (s_o, s2_o) = (s + o * nf, s2 + 2.0 * o * s + o * o * nf);
        let counts = self.gap_counts();
        let median = median_of_classes(&counts).map(|m| (m as u64 + u64::from(offset)) as f64);
        Stats::from_sums(n, s_o, s2_o, 0, median)
    }

    /// Statistics of the time gap g_t = g_s / v (`offset` 0) or the time
    /// headway h_t = (g_s + 1) / v (`offset` 1), in s; infinite for v = 0.
    /// Mean and std are over the finite values, the median over all.
    pub fn time_stats(&self, offset: u32) -> Stats {
        let (mut n, mut s, mut s2) = (0u64, 0f64, 0f64);
        for v in 1..self.rows {
            let (rn, rs, rs2) = self.row_gap_sums(v);
            let (o, vf, rnf) = (f64::from(offset), v as f64, rn as f64);
            n += rn;
            s += (rs + o * rnf) / vf;
            s2 += (rs2 + 2.0 * o * rs + o * o * rnf) / (vf * vf);
        }
        let infinite = if self.rows > 0 {
            self.row(0).iter().sum()
        } else {
            0
        };
        Stats::from_sums(n, s, s2, infinite, self.time_median(offset))
    }

    /// Exact median of (g + offset) / v over all vehicles, infinite ones
    /// (v = 0) sorting last. Overflowed gaps count at the cap.
    fn time_median(&self, offset: u32) -> Option<f64> {
        // Every finite value is a fraction (g + offset) / v; collect the
        // non-empty ones and sort them exactly by cross-multiplication.
        let mut values: Vec<(u64, u64, u64)> = Vec::new();
        for v in 1..self.rows {
            for (g, &c) in self.row(v).iter().enumerate() {
                if c > 0 {
                    values.push((g as u64 + u64::from(offset), v as u64, c));
                }
            }
        }
        values.sort_by(|a, b| (a.0 * b.1).cmp(&(b.0 * a.1)));
        let infinite: u64 = if self.rows > 0 {
            self.row(0).iter().sum()
        } else {
            0
        };
        let finite: u64 = values.iter().map(|x| x.2).sum();
        let total = finite + infinite;
        if total == 0 {
            return None;
        }
        let at = |rank: u64| -> f64 {
            let mut seen = 0;
            for &(num, den, c) in &values {
                seen += c;
                if rank < seen {
                    return num as f64 / den as f64;
                }
            }
            f64::INFINITY
        };
        Some(median_from_ranks(total, at))
    }

    /// How many classes of width `width` the time gaps (`offset` 0) or
    /// time headways (`offset` 1) span: the class of the largest finite
    /// value plus one (saturating; 0 if there is none).
    pub fn time_classes_needed(&self, offset: u32, width: f64) -> usize {
        self.largest_time(offset)
            .map_or(0, |t| class_of(t, width).saturating_add(1))
    }

    /// The largest finite time gap (`offset` 0) or time headway (`offset`
    /// 1), in steps, if there is one.
    pub fn largest_time(&self, offset: u32) -> Option<f64> {
        (1..self.rows)
            .filter_map(|v| {
                let g = self.row(v).iter().rposition(|&c| c > 0)?;
                Some((g as f64 + f64::from(offset)) / v as f64)
            })
            .reduce(f64::max)
    }

    /// Counts of the time gap (`offset` 0) or time headway (`offset` 1) in
    /// classes `[j w, (j + 1) w)` for j = 0.., then the +infinity count.
    /// Classes from [`MAX_TIME_CLASSES`] on are summed into the last one;
    /// callers that must be exact check [`Self::time_classes_needed`] first.
    pub fn time_counts(&self, offset: u32, width: f64) -> (Vec<u64>, u64) {
        self.time_counts_upto(offset, width, MAX_TIME_CLASSES)
    }

    /// [`Self::time_counts`] with classes from `limit - 1` on summed into
    /// class `limit - 1`, so a tiny `width` cannot size the vector.
    pub fn time_counts_upto(&self, offset: u32, width: f64, limit: usize) -> (Vec<u64>, u64) {
        let last = limit.max(1) - 1;
        let mut classes: Vec<u64> = Vec::new();
        for v in 1..self.rows {
            for (g, &c) in self.row(v).iter().enumerate() {
                if c == 0 {
                    continue;
                }
                let t = (g as f64 + f64::from(offset)) / v as f64;
                let j = class_of(t, width).min(last);
                if j >= classes.len() {
                    classes.resize(j + 1, 0);
                }
                classes[j] += c;
            }
        }
        let infinite = if self.rows > 0 {
            self.row(0).iter().sum()
        } else {
            0
        };
        (classes, infinite)
    }
}

/// The serialized form of a [`JointHistogram`].
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HistogramParts {
    cap: u32,
    rows: usize,
    /// Non-zero classes as `[v, g, count]`, `g == cap` the overflow class.
    counts: Vec<(u8, u32, u64)>,
    /// Speeds with overflowed gaps as `[v, sum, sum of squares]`.
    overflow: Vec<(u8, String, String)>,
}

impl From<JointHistogram> for HistogramParts {
    fn from(h: JointHistogram) -> Self {
        let stride = h.stride();
        let mut counts = Vec::new();
        for (i, &c) in h.counts.iter().enumerate() {
            if c > 0 {
                counts.push(((i / stride) as u8, (i % stride) as u32, c));
            }
        }
        let overflow = (0..h.rows)
            .filter(|&v| h.overflow_sum[v] > 0 || h.overflow_sq[v] > 0)
            .map(|v| {
                (
                    v as u8,
                    h.overflow_sum[v].to_string(),
                    h.overflow_sq[v].to_string(),
                )
            })
            .collect();
        Self {
            cap: h.cap,
            rows: h.rows,
            counts,
            overflow,
        }
    }
}

impl TryFrom<HistogramParts> for JointHistogram {
    type Error = String;

    fn try_from(p: HistogramParts) -> Result<Self, String> {
        if p.cap == 0 || p.cap > GAP_CAP {
            return Err(format!("histogram gap cap {} out of 1..={GAP_CAP}", p.cap));
        }
        if p.rows > 256 {
            return Err(format!("histogram has {} speed rows, at most 256", p.rows));
        }
        let mut h = Self::with_cap(p.cap);
        if p.rows > 0 {
            h.reserve_speed((p.rows - 1) as u8);
        }
        let stride = h.stride();
        for (v, g, c) in p.counts {
            if usize::from(v) >= p.rows || g > p.cap {
                return Err(format!(
                    "histogram class (v {v}, g {g}) outside the histogram"
                ));
            }
            let cell = &mut h.counts[usize::from(v) * stride + g as usize];
            *cell = cell
                .checked_add(c)
                .ok_or_else(|| format!("histogram count of (v {v}, g {g}) overflows"))?;
        }
        for (v, sum, sq) in p.overflow {
            if usize::from(v) >= p.rows {
                return Err(format!("histogram overflow row {v} outside the histogram"));
            }
            let parse = |s: &str| {
                s.parse::<u128>()
                    .map_err(|_| format!("histogram overflow sum '{s}' is not a whole number"))
            };
            h.overflow_sum[usize::from(v)] = parse(&sum)?;
            h.overflow_sq[usize::from(v)] = parse(&sq)?;
        }
        Ok(h)
    }
}

/// Speeds and gaps below these go to the [`HotCounts`] table.
const HOT_SPEEDS: usize = 16;
const HOT_GAPS: usize = 64;
const LANES: usize = 4;

/// A small front table for the common (v, g_s) pairs, in four lanes taken
/// in turn by consecutive vehicles. Vehicles in a jam or a platoon share a
/// pair; counting them all in one memory cell would make each increment
/// wait for the previous one, while four lanes let them overlap. 16 KiB of
/// u32 counts stay in L1; they are moved into the [`JointHistogram`]
/// before they could overflow and at the end.
#[derive(Debug, Clone)]
pub struct HotCounts {
    counts: Vec<u32>,
    pending: u64,
}

impl Default for HotCounts {
    fn default() -> Self {
        Self {
            counts: vec![0; LANES * HOT_SPEEDS * HOT_GAPS],
            pending: 0,
        }
    }
}

impl HotCounts {
    /// Counts one frame's vehicles (speeds reserved in `cold` beforehand);
    /// `keep(i)` says whether vehicle i is counted.
    #[inline]
    pub fn add_frame(
        &mut self,
        gaps: &[u32],
        speeds: &[u8],
        cold: &mut JointHistogram,
        keep: impl Fn(usize) -> bool,
    ) {
        if self.pending + gaps.len() as u64 > u64::from(u32::MAX) {
            self.flush_into(cold);
        }
        self.pending += gaps.len() as u64;
        let hot = &mut self.counts[..];
        for (i, (&g, &v)) in gaps.iter().zip(speeds).enumerate() {
            if !keep(i) {
                continue;
            }
            if usize::from(v) < HOT_SPEEDS && (g as usize) < HOT_GAPS {
                let lane = i & (LANES - 1);
                hot[(lane * HOT_SPEEDS + usize::from(v)) * HOT_GAPS + g as usize] += 1;
            } else {
                cold.add(v, g);
            }
        }
    }

    /// Moves the counts into `cold` and clears the table.
    pub fn flush_into(&mut self, cold: &mut JointHistogram) {
        for lane in 0..LANES {
            for v in 0..HOT_SPEEDS {
                for g in 0..HOT_GAPS {
                    let c = &mut self.counts[(lane * HOT_SPEEDS + v) * HOT_GAPS + g];
                    if *c > 0 {
                        cold.reserve_speed(v as u8);
                        cold.add_many(v as u8, g as u32, u64::from(*c));
                        *c = 0;
                    }
                }
            }
        }
        self.pending = 0;
    }
}

/// The class index of `t` for classes `[j w, (j + 1) w)`. A small tolerance
/// keeps exact boundaries such as 6 / 5 / 0.2 = 6 in their own class despite
/// rounding.
pub fn class_of(t: f64, width: f64) -> usize {
    ((t / width) + 1e-9).floor() as usize
}

/// The median of a distribution given by integer class counts (classes
/// 0, 1, ...): the middle value, or the mean of the two middle values.
pub fn median_of_classes(counts: &[u64]) -> Option<f64> {
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return None;
    }
    let at = |rank: u64| -> f64 {
        let mut seen = 0;
        for (i, &c) in counts.iter().enumerate() {
            seen += c;
            if rank < seen {
                return i as f64;
            }
        }
        unreachable!("rank below the total")
    };
    Some(median_from_ranks(total, at))
}

/// The median of `total` sorted values, `at(rank)` giving the value of a
/// zero-based rank: the middle one, or the mean of the two middle ones
/// (infinite if either is).
fn median_from_ranks(total: u64, at: impl Fn(u64) -> f64) -> f64 {
    if total % 2 == 1 {
        at(total / 2)
    } else {
        let (a, b) = (at(total / 2 - 1), at(total / 2));
        if a.is_infinite() || b.is_infinite() {
            f64::INFINITY
        } else {
            (a + b) / 2.0
        }
    }
}

/// Mean, standard deviation and median of one quantity over a window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stats {
    /// Finite samples counted.
    pub count: u64,
    /// Samples that are +infinity (time gaps and headways of stopped vehicles).
    pub infinite: u64,
    /// Mean of the finite samples.
    pub mean: f64,
    /// Population standard deviation of the finite samples.
    pub std: f64,
    /// Median of all samples (may be +infinity); `None` with no samples.
    pub median: Option<f64>,
}

impl Stats {
    fn from_sums(n: u64, s: f64, s2: f64, infinite: u64, median: Option<f64>) -> Self {
        if n == 0 {
            return Self {
                count: 0,
                infinite,
                mean: 0.0,
                std: 0.0,
                median,
            };
        }
        let nf = n as f64;
        let mean = s / nf;
        let std = (s2 / nf - mean * mean).max(0.0).sqrt();
        Self {
            count: n,
            infinite,
            mean,
            std,
            median,
        }
    }

    /// The fraction of samples that are infinite.
    pub fn infinite_fraction(&self) -> f64 {
        let all = self.count + self.infinite;
        if all == 0 {
            0.0
        } else {
            self.infinite as f64 / all as f64
        }
    }

    /// The statistics as JSON: infinity is written as the string `"+inf"`,
    /// since JSON has no number for it.
    pub fn to_json(&self) -> serde_json::Value {
        #[derive(Serialize)]
        struct J {
            count: u64,
            infinite: u64,
            infinite_fraction: f64,
            mean: f64,
            std: f64,
            median: serde_json::Value,
        }
        serde_json::to_value(J {
            count: self.count,
            infinite: self.infinite,
            infinite_fraction: self.infinite_fraction(),
            mean: self.mean,
            std: self.std,
            median: number_or_inf(self.median),
        })
        .expect("plain numbers serialise")
    }
}

/// A JSON number, `"+inf"` for infinity, `null` for none.
pub fn number_or_inf(x: Option<f64>) -> serde_json::Value {
    match x {
        None => serde_json::Value::Null,
        Some(x) if x.is_infinite() => serde_json::Value::String("+inf".into()),
        Some(x) => serde_json::json!(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Vehicles (v, g): (0,0) (0,1) (1,2) (2,3) (5,10).
    fn sample() -> JointHistogram {
        let mut h = JointHistogram::new(100);
        h.reserve_speed(5);
        for (v, g) in [(0u8, 0u32), (0, 1), (1, 2), (2, 3), (5, 10)] {
            h.add(v, g);
        }
        h
    }

    #[test]
    fn speed_distribution_and_moments() {
        let h = sample();
        assert_eq!(h.speed_counts(), vec![2, 1, 1, 0, 0, 1]);
        let s = h.speed_stats();
        assert_eq!(s.count, 5);
        assert_eq!(s.mean, 8.0 / 5.0);
        // E[v^2] = (1 + 4 + 25) / 5 = 6, var = 6 - 2.56.
        assert!((s.std - (6.0f64 - 2.56).sqrt()).abs() < 1e-12);
        assert_eq!(s.median, Some(1.0));
    }

    #[test]
    fn gap_and_headway_distributions() {
        let h = sample();
        let c = h.gap_counts();
        assert_eq!(c.len(), 11);
        assert_eq!((c[0], c[1], c[2], c[3], c[10]), (1, 1, 1, 1, 1));
        let gs = h.gap_stats(0);
        assert_eq!(gs.mean, 16.0 / 5.0);
        assert_eq!(gs.median, Some(2.0));
        // E[g^2] = (0 + 1 + 4 + 9 + 100) / 5 = 22.8.
        assert!((gs.std - (22.8f64 - 3.2 * 3.2).sqrt()).abs() < 1e-12);
        let hs = h.gap_stats(1);
        assert_eq!(hs.mean, 21.0 / 5.0);
        assert_eq!(hs.median, Some(3.0));
        assert!((hs.std - gs.std).abs() < 1e-12);
    }

    #[test]
    fn time_gaps_have_an_infinite_class_and_an_exact_median() {
        let h = sample();
        // Finite g_t: 2/1 = 2, 3/2 = 1.5, 10/5 = 2; two infinite.
        let gt = h.time_stats(0);
        assert_eq!((gt.count, gt.infinite), (3, 2));
        assert!((gt.mean - 5.5 / 3.0).abs() < 1e-12);
        // Sorted: 1.5, 2, 2, inf, inf -> median 2.
        assert_eq!(gt.median, Some(2.0));
        assert!((gt.infinite_fraction() - 0.4).abs() < 1e-12);
        // h_t = (g + 1) / v: 3, 2, 2.2 and two infinite; median 3.
        let ht = h.time_stats(1);
        assert!((ht.mean - 7.2 / 3.0).abs() < 1e-12);
        assert_eq!(ht.median, Some(3.0));
        let (classes, inf) = h.time_counts(0, 0.5);
        assert_eq!(inf, 2);
        // 1.5 -> class 3, 2 -> class 4 (twice).
        assert_eq!(classes, vec![0, 0, 0, 1, 2]);
        // 6/5 is exactly on a class boundary of width 0.2.
        assert_eq!(class_of(6.0 / 5.0, 0.2), 6);
    }

    #[test]
    fn median_of_even_counts_averages_and_goes_infinite() {
        assert_eq!(median_of_classes(&[1, 0, 1]), Some(1.0));
        assert_eq!(median_of_classes(&[]), None);
        let mut h = JointHistogram::new(10);
        h.reserve_speed(1);
        h.add(1, 4);
        h.add(0, 4);
        // One finite (4) and one infinite: the mean of the middle pair is infinite.
        assert_eq!(h.time_stats(0).median, Some(f64::INFINITY));
        assert_eq!(
            number_or_inf(Some(f64::INFINITY)),
            serde_json::json!("+inf")
        );
    }

    #[test]
    fn overflowed_gaps_keep_exact_moments() {
        let mut h = JointHistogram::with_cap(4);
        h.reserve_speed(2);
        h.add(2, 1);
        h.add(2, 9);
        h.add(1, 4);
        assert!(h.overflowed());
        assert_eq!(h.gap_counts(), vec![0, 1, 0, 0, 2]);
        assert_eq!(h.gap_stats(0).mean, 14.0 / 3.0);
        // g_t: 0.5, 4.5, 4 -> mean 3.
        assert!((h.time_stats(0).mean - 3.0).abs() < 1e-12);
        let mut m = JointHistogram::with_cap(4);
        m.merge(&h);
        m.merge(&h);
        assert_eq!(m.total(), 6);
        assert_eq!(m.gap_stats(0).mean, 14.0 / 3.0);
    }
}
