//! One configuration of the ring or open road, as carried by a `tca.State`
//! message.

/// A configuration borrowed from a decoded `tca.State`: vehicles in
/// driving order, positions carried as space gaps. It is the schema's
/// [`tca_schema::StateView`], so the analysis checks a frame by the same
/// rules as every other reader of recordings.
pub type Frame<'a> = tca_schema::StateView<'a>;

/// Cells of the vehicles in ring order, unwrapped: `u[0] = first_position`,
/// `u[i + 1] = u[i] + g_s[i] + 1`, so they increase strictly and lie in
/// `first_position .. first_position + K` (below 2^32 since K <= 2^31).
/// The cell of vehicle i is `u[i] mod K`. Keeping them unwrapped makes every
/// range lookup a binary search on a sorted slice. On an open road nothing
/// wraps: every `u[i]` is below K, and cell ranges must not wrap either.
#[derive(Debug, Clone, Default)]
pub struct Positions {
    /// Unwrapped cells, one per vehicle.
    pub unwrapped: Vec<u32>,
    /// Ring size K.
    pub cells: u32,
    /// `unwrapped[0]`, or 0 on an empty ring.
    pub first: u32,
    /// An open road rather than a ring.
    pub open: bool,
}

#[cfg(test)]
impl Positions {
    /// The unwrapped positions of vehicles at cells `xs` (ring order, at
    /// least one) on a ring of `cells` cells: each one ahead of the last.
    pub(crate) fn from_cells(cells: u32, xs: &[u32]) -> Self {
        let mut unwrapped: Vec<u32> = Vec::new();
        for &x in xs {
            let mut v = x;
            while unwrapped.last().is_some_and(|&l| v <= l) {
                v += cells;
            }
            unwrapped.push(v);
        }
        Self {
            unwrapped,
            cells,
            first: xs[0],
            open: false,
        }
    }
}

impl Positions {
    /// Index of the first vehicle whose unwrapped cell is `>= u`.
    #[inline]
    fn lower_bound(&self, u: u64) -> usize {
        self.unwrapped.partition_point(|&x| u64::from(x) < u)
    }

    /// The vehicles whose cell lies in `start .. start + len` (mod K,
    /// `len <= K`), as at most two index ranges, each with the amount to
    /// subtract from a vehicle's unwrapped cell to get its offset from
    /// `start`. Costs up to three binary searches.
    #[inline]
    pub fn ranges(&self, start: u32, len: u32) -> [(std::ops::Range<usize>, u64); 2] {
        if self.unwrapped.is_empty() || len == 0 {
            return [(0..0, 0), (0..0, 0)];
        }
        let (k, x0) = (u64::from(self.cells), u64::from(self.first));
        let s = if u64::from(start) >= x0 {
            u64::from(start)
        } else {
            u64::from(start) + k
        };
        let end = s + u64::from(len.min(self.cells));
        let hi = end.min(x0 + k);
        let first = (self.lower_bound(s)..self.lower_bound(hi), s);
        // The rest of the range may wrap past the last vehicle's cell back
        // to the first ones: their offsets are u + K - s.
        let second = if end > x0 + k {
            (0..self.lower_bound(end - k), s.wrapping_sub(k))
        } else {
            (0..0, 0)
        };
        [first, second]
    }

    /// Calls `f(index, offset)` for every vehicle whose cell lies in
    /// `start .. start + len` (mod K, `len <= K`), in increasing offset order.
    #[inline]
    pub fn for_range(&self, start: u32, len: u32, mut f: impl FnMut(usize, u32)) {
        for (r, sub) in self.ranges(start, len) {
            for i in r {
                f(i, u64::from(self.unwrapped[i]).wrapping_sub(sub) as u32);
            }
        }
    }

    /// The vehicles in increasing cell order `0..K`: those that wrapped
    /// past cell K - 1 (cells `u - K`) come first.
    #[inline]
    pub fn split_at_wrap(&self) -> (&[u32], &[u32]) {
        let k = self.cells;
        let w = self.unwrapped.partition_point(|&x| x < k);
        let (before, after) = self.unwrapped.split_at(w);
        (after, before)
    }
}
