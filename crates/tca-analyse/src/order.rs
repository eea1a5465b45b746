//! The order parameters the authors tracked, per step: nearest-neighbour
//! fraction, inhomogeneity over fixed segments and the density correlation.

use crate::frame::Positions;

/// Which order parameters to compute and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderOptions {
    /// Compute them every this many steps of the window (1 = every step).
    pub every: u64,
    /// Segment length in cells for the inhomogeneity.
    pub segment: u32,
    /// Largest offset d of the density correlation (offsets 1..=d; the
    /// correlation is symmetric on a ring, C(-d) = C(d)).
    pub max_offset: u32,
}

impl Default for OrderOptions {
    fn default() -> Self {
        Self {
            every: 1,
            segment: 30,
            max_offset: 20,
        }
    }
}

/// Order parameters of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderRow {
    /// Step number t.
    pub step: u64,
    /// Fraction of adjacent cell pairs (c, c + 1) that are both occupied.
    pub nearest_neighbour: f64,
    /// Variance over segments of the segment density.
    pub inhomogeneity: f64,
    /// Density correlation G(d) = (1/K) sum_c n_c n_(c+d) - k^2, for d = 1..=max_offset
    /// (on an open road, the mean over the K - d pairs that exist).
    pub correlation: Vec<f64>,
}

/// Reusable buffers for the order parameters: an occupancy bitmap and
/// segment counts, so a step allocates nothing.
#[derive(Debug, Clone)]
pub struct OrderState {
    opts: OrderOptions,
    bits: Vec<u64>,
    segments: Vec<u32>,
    /// The row of the last computed step, reused.
    pub row: OrderRow,
}

impl OrderState {
    /// Buffers for the given options.
    pub fn new(opts: OrderOptions) -> Self {
        let row = OrderRow {
            step: 0,
            nearest_neighbour: 0.0,
            inhomogeneity: 0.0,
            correlation: vec![0.0; opts.max_offset as usize],
        };
        Self {
            opts,
            bits: Vec::new(),
            segments: Vec::new(),
            row,
        }
    }

    /// The options.
    pub fn options(&self) -> OrderOptions {
        self.opts
    }

    /// Computes the order parameters of one step into `self.row`.
    /// `adjacent` is the number of vehicles with g_s = 0 (counted by the
    /// caller's main loop).
    pub fn compute(&mut self, step: u64, pos: &Positions, adjacent: u64) {
        let k_cells = pos.cells as usize;
        let n = pos.unwrapped.len();
        let kf = k_cells as f64;
        let density = n as f64 / kf;
        self.row.step = step;
        // A vehicle with g_s = 0 occupies c with c + 1 occupied: the pairs
        // counted are exactly those vehicles (on a full ring, all K pairs).
        self.row.nearest_neighbour = adjacent as f64 / kf;

        // Inhomogeneity: whole segments only, so every segment has the same
        // length (the remainder of K mod segment is left out); a ring shorter
        // than one segment is one segment.
        let seg = self.opts.segment.clamp(1, pos.cells) as usize;
        let m = (k_cells / seg).max(1);
        self.segments.clear();
        self.segments.resize(m, 0);
        // Density correlation on an occupancy bitmap: bits 0..K are the
        // cells, bits K..K+D repeat cells 0..D so that c + d never needs a
        // wrap; then each offset is one AND and popcount per 64 cells.
        let dmax = (self.opts.max_offset as usize).min(63);
        let words = (k_cells + dmax).div_ceil(64) + 1;
        self.bits.clear();
        self.bits.resize(words, 0);
        // One pass over the cells in increasing order (the wrapped vehicles
        // first). Segments and bitmap words are visited in increasing order
        // and start at zero, so the running count or word of the current one
        // is simply stored each time: no load, no branch, nothing for
        // neighbouring vehicles to wait on. The segment index is a
        // multiply-shift (exact for 32-bit cells), not a division.
        self.segments.resize(m + 1, 0);
        let (wrapped, straight) = pos.split_at_wrap();
        let k = pos.cells;
        // ceil(2^64 / seg); seg = 1 (magic 2^64) is handled apart.
        let magic = if seg > 1 {
            u64::MAX / seg as u64 + 1
        } else {
            0
        };
        // Two plain loops rather than one chained iterator, so each is a
        // tight loop the compiler keeps in registers.
        let mut state = ((usize::MAX, 0u32), (usize::MAX, 0u64));
        for &u in wrapped {
            mark(
                u - k,
                seg,
                magic,
                m,
                &mut self.segments,
                &mut self.bits,
                &mut state,
            );
        }
        for &u in straight {
            mark(
                u,
                seg,
                magic,
                m,
                &mut self.segments,
                &mut self.bits,
                &mut state,
            );
        }
        self.segments.truncate(m);
        // An open road has nothing past its end: cells K.. stay empty.
        let wrap = if pos.open { 0 } else { dmax.min(k_cells) };
        for c in 0..wrap {
            if (self.bits[c >> 6] >> (c & 63)) & 1 == 1 {
                let e = c + k_cells;
                self.bits[e >> 6] |= 1 << (e & 63);
            }
        }
        let (mut s, mut s2) = (0f64, 0f64);
        for &c in &self.segments {
            let d = f64::from(c) / seg as f64;
            s += d;
            s2 += d * d;
        }
        let mf = m as f64;
        self.row.inhomogeneity = (s2 / mf - (s / mf).powi(2)).max(0.0);

        let full = k_cells / 64;
        let rest = k_cells % 64;
        for d in 1..=self.opts.max_offset as usize {
            let g = if d > dmax || d >= k_cells {
                // Offsets of a full turn or more (tiny rings) reduce mod K.
                self.correlation_slow(pos, d)
            } else {
                let mut pairs = count_pairs(&self.bits[..full + 1], d);
                if rest > 0 {
                    let shifted = (self.bits[full] >> d) | (self.bits[full + 1] << (64 - d));
                    let mask = (1u64 << rest) - 1;
                    pairs += u64::from((self.bits[full] & shifted & mask).count_ones());
                }
                if pos.open {
                    // Only K - d pairs (c, c + d) lie on an open road.
                    pairs as f64 / (k_cells - d) as f64
                } else {
                    pairs as f64 / kf
                }
            };
            self.row.correlation[d - 1] = g - density * density;
        }
    }

    /// (1/K) sum_c n_c n_(c+d) by looking up cells one by one (on an open
    /// road, the mean over the K - d pairs that exist, 0 if none).
    fn correlation_slow(&self, pos: &Positions, d: usize) -> f64 {
        let k = pos.cells as usize;
        let occupied = |c: usize| (self.bits[c >> 6] >> (c & 63)) & 1 == 1;
        if pos.open {
            let pairs = (0..k.saturating_sub(d))
                .filter(|&c| occupied(c) && occupied(c + d))
                .count();
            return if d < k {
                pairs as f64 / (k - d) as f64
            } else {
                0.0
            };
        }
        let pairs = (0..k)
            .filter(|&c| occupied(c) && occupied((c + d) % k))
            .count();
        pairs as f64 / k as f64
    }
}

/// Counts cell `c` into its segment and sets its bit; `state` carries the
/// current segment and word with their running count and bits.
#[inline(always)]
fn mark(
    c: u32,
    seg: usize,
    magic: u64,
    m: usize,
    segments: &mut [u32],
    bits: &mut [u64],
    state: &mut ((usize, u32), (usize, u64)),
) {
    let ((j, count), (w, word)) = state;
    // Cells past the last whole segment go to the extra slot m.
    let q = if seg > 1 {
        ((u128::from(magic) * u128::from(c)) >> 64) as usize
    } else {
        c as usize
    };
    let cj = q.min(m);
    *count = if cj == *j { *count + 1 } else { 1 };
    segments[cj] = *count;
    *j = cj;
    let cw = (c >> 6) as usize;
    *word = if cw == *w { *word } else { 0 } | (1 << (c & 63));
    bits[cw] = *word;
    *w = cw;
}

/// Occupied pairs (c, c + d) over the first `bits.len() - 1` whole words.
/// Uses the POPCNT instruction where the processor has it: the baseline
/// x86-64 target has none, and the software fallback is several times slower.
fn count_pairs(bits: &[u64], d: usize) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the processor supports POPCNT (checked just above).
            return unsafe { count_pairs_popcnt(bits, d) };
        }
    }
    count_pairs_portable(bits, d)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
fn count_pairs_popcnt(bits: &[u64], d: usize) -> u64 {
    count_pairs_portable(bits, d)
}

#[inline(always)]
fn count_pairs_portable(bits: &[u64], d: usize) -> u64 {
    bits.windows(2)
        .map(|w| u64::from((w[0] & ((w[0] >> d) | (w[1] << (64 - d)))).count_ones()))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn positions(cells: u32, xs: &[u32]) -> Positions {
        // Unwrap a ring-ordered list of cells.
        let mut u = Vec::new();
        for &x in xs {
            let mut v = x;
            while let Some(&last) = u.last() {
                if v > last {
                    break;
                }
                v += cells;
            }
            u.push(v);
        }
        Positions {
            unwrapped: u,
            cells,
            first: xs.first().copied().unwrap_or(0),
            open: false,
        }
    }

    #[test]
    fn hand_built_ring() {
        // K = 10, cells 8 9 0 1 5 occupied (ring order starting at 8).
        let pos = positions(10, &[8, 9, 0, 1, 5]);
        let mut o = OrderState::new(OrderOptions {
            every: 1,
            segment: 5,
            max_offset: 3,
        });
        // Adjacent pairs: (8,9) (9,0) (0,1) -> 3 vehicles with g_s = 0.
        o.compute(7, &pos, 3);
        assert_eq!(o.row.step, 7);
        assert_eq!(o.row.nearest_neighbour, 0.3);
        // Segments 0..5: {0,1} -> 0.4; 5..10: {5,8,9} -> 0.6; variance 0.01.
        assert!((o.row.inhomogeneity - 0.01).abs() < 1e-12);
        let k2 = 0.25;
        // d = 1: pairs (8,9) (9,0) (0,1); d = 2: (8,0) (9,1); d = 3: (5,8) (8,1).
        let expect = [0.3 - k2, 0.2 - k2, 0.2 - k2];
        for (g, e) in o.row.correlation.iter().zip(expect) {
            assert!((g - e).abs() < 1e-12, "{:?}", o.row.correlation);
        }
    }

    #[test]
    fn bitmap_matches_direct_count_across_word_boundaries() {
        // 130 cells, so the ring spans three words with a partial last word.
        let cells = 130u32;
        let xs: Vec<u32> = (0..cells).filter(|c| c % 3 == 0 || c % 7 == 1).collect();
        let first = xs.iter().position(|&c| c == 63).unwrap();
        let ordered: Vec<u32> = xs[first..].iter().chain(&xs[..first]).copied().collect();
        let pos = positions(cells, &ordered);
        let mut o = OrderState::new(OrderOptions {
            every: 1,
            segment: 30,
            max_offset: 20,
        });
        o.compute(0, &pos, 0);
        let occ = |c: u32| c.is_multiple_of(3) || c % 7 == 1;
        let k = xs.len() as f64 / f64::from(cells);
        for d in 1..=20u32 {
            let pairs = (0..cells)
                .filter(|&c| occ(c) && occ((c + d) % cells))
                .count();
            let want = pairs as f64 / f64::from(cells) - k * k;
            assert!(
                (o.row.correlation[d as usize - 1] - want).abs() < 1e-12,
                "d = {d}"
            );
        }
    }

    #[test]
    fn segment_index_by_multiplication_is_exact() {
        for seg in [1u32, 2, 3, 7, 30, 1000, 65537] {
            let magic = if seg > 1 {
                u64::MAX / u64::from(seg) + 1
            } else {
                0
            };
            for c in [
                0u32,
                1,
                seg - 1,
                seg,
                2 * seg + 1,
                12345,
                u32::MAX >> 1,
                u32::MAX,
            ] {
                let q = if seg > 1 {
                    ((u128::from(magic) * u128::from(c)) >> 64) as u32
                } else {
                    c
                };
                assert_eq!(q, c / seg, "{c} / {seg}");
            }
        }
        // Segment length 1: the inhomogeneity is the variance of n_c, k (1 - k).
        let pos = positions(4, &[0, 1, 3]);
        let mut o = OrderState::new(OrderOptions {
            every: 1,
            segment: 1,
            max_offset: 1,
        });
        o.compute(0, &pos, 1);
        assert!((o.row.inhomogeneity - 0.75 * 0.25).abs() < 1e-12);
    }

    #[test]
    fn tiny_ring_reduces_offsets() {
        let pos = positions(3, &[0, 1]);
        let mut o = OrderState::new(OrderOptions {
            every: 1,
            segment: 30,
            max_offset: 4,
        });
        o.compute(0, &pos, 1);
        // d = 3 is a full turn: every occupied cell pairs with itself.
        let k2 = (2.0f64 / 3.0).powi(2);
        assert!((o.row.correlation[2] - (2.0 / 3.0 - k2)).abs() < 1e-12);
        // One segment of the whole ring: no variance.
        assert_eq!(o.row.inhomogeneity, 0.0);
    }
}
