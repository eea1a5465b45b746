//! The two visual channels: the vehicles on a circle (`foxglove.PointCloud`)
//! and the rolling space-time diagram (`foxglove.RawImage`). Both fill
//! buffers that live as long as the recorder.

use std::f64::consts::TAU;

/// Bytes per point: x, y, z and speed as little-endian `f32`. Four-byte
/// fields keep every value aligned for readers that view the data as typed
/// arrays; z is always 0 and costs almost nothing after compression.
pub(crate) const POINT_STRIDE: u32 = 16;
/// Rings up to this size get a precomputed table of cell coordinates.
const TABLE_CELLS: u32 = 1 << 20;

/// Places vehicles on a circle whose circumference is K units, so that
/// neighbouring cells are one unit apart; on an open road, on a straight
/// line from the entry at the origin along x.
pub(crate) struct RingPoints {
    cells: u32,
    open: bool,
    radius: f64,
    table: Vec<[f32; 2]>,
    /// Point data of the latest message.
    pub(crate) data: Vec<u8>,
}

impl RingPoints {
    pub(crate) fn new(cells: u32, open: bool) -> Self {
        Self {
            cells,
            open,
            radius: f64::from(cells) / TAU,
            table: Vec::new(),
            data: Vec::new(),
        }
    }

    fn coords(&self, x: u32) -> [f32; 2] {
        if self.open {
            return [x as f32, 0.0];
        }
        let (s, c) = (TAU * f64::from(x) / f64::from(self.cells)).sin_cos();
        [(self.radius * c) as f32, (self.radius * s) as f32]
    }

    /// Fills [`RingPoints::data`] from positions and speeds.
    pub(crate) fn fill(&mut self, positions: &[u32], speeds: &[u8]) {
        if self.table.is_empty() && !self.open && self.cells <= TABLE_CELLS {
            self.table = (0..self.cells).map(|x| self.coords(x)).collect();
        }
        self.data.clear();
        self.data.reserve(positions.len() * POINT_STRIDE as usize);
        for (&x, &v) in positions.iter().zip(speeds) {
            let [px, py] = if self.table.is_empty() {
                self.coords(x)
            } else {
                self.table[x as usize]
            };
            self.data.extend_from_slice(&px.to_le_bytes());
            self.data.extend_from_slice(&py.to_le_bytes());
            self.data.extend_from_slice(&0f32.to_le_bytes());
            self.data.extend_from_slice(&f32::from(v).to_le_bytes());
        }
    }
}

/// A rolling window of space-time rows: one row per step, cells binned so
/// the width stays capped, occupied pixels dark on a white background.
pub(crate) struct Spacetime {
    cells: u32,
    bin: u32,
    width: u32,
    rows: u32,
    every: u64,
    /// Ring buffer of `rows` rows; `head` is the slot the next row goes to.
    window: Vec<u8>,
    head: u32,
    filled: u32,
    counts: Vec<u32>,
    /// Pixels of the latest image, oldest row first.
    pub(crate) image: Vec<u8>,
}

impl Spacetime {
    /// A window of `rows` rows at most `max_width` pixels wide, emitted every
    /// `every` steps.
    pub(crate) fn new(cells: u32, max_width: u32, rows: u32, every: u64) -> Self {
        let bin = cells.div_ceil(max_width.max(1));
        let width = cells.div_ceil(bin);
        Self {
            cells,
            bin,
            width,
            rows,
            every,
            window: vec![255; width as usize * rows as usize],
            head: 0,
            filled: 0,
            counts: vec![0; width as usize],
            image: Vec::new(),
        }
    }

    pub(crate) fn width(&self) -> u32 {
        self.width
    }

    pub(crate) fn bin(&self) -> u32 {
        self.bin
    }

    /// Whether step `t` produces an image.
    pub(crate) fn emits(&self, t: u64) -> bool {
        t.is_multiple_of(self.every)
    }

    /// Whether the row of step `t` will appear in some image: rows older
    /// than the window at the next emission are never drawn, so they are
    /// not computed.
    fn needed(&self, t: u64) -> bool {
        let to_next = (self.every - t % self.every) % self.every;
        to_next < u64::from(self.rows)
    }

    /// Adds the row of step `t`.
    pub(crate) fn push(&mut self, t: u64, positions: &[u32]) {
        if !self.needed(t) {
            return;
        }
        self.counts.fill(0);
        for &x in positions {
            self.counts[(x / self.bin) as usize] += 1;
        }
        let w = self.width as usize;
        let row = &mut self.window[self.head as usize * w..][..w];
        let last_bin = self.cells - (self.width - 1) * self.bin;
        for (j, (px, &c)) in row.iter_mut().zip(&self.counts).enumerate() {
            let size = if j + 1 == w { last_bin } else { self.bin };
            *px = 255 - (u64::from(c) * 255 / u64::from(size)) as u8;
        }
        self.head = (self.head + 1) % self.rows;
        self.filled = (self.filled + 1).min(self.rows);
    }

    /// Copies the window into [`Spacetime::image`], oldest row first, and
    /// returns its height.
    pub(crate) fn render(&mut self) -> u32 {
        let w = self.width as usize;
        let oldest = (self.head + self.rows - self.filled) % self.rows;
        self.image.clear();
        for r in 0..self.filled {
            let slot = ((oldest + r) % self.rows) as usize;
            self.image.extend_from_slice(&self.window[slot * w..][..w]);
        }
        self.filled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_lie_on_the_circle_with_speeds() {
        let mut r = RingPoints::new(400, false);
        r.fill(&[0, 100], &[3, 0]);
        let f = |i: usize| f32::from_le_bytes(r.data[i * 4..i * 4 + 4].try_into().unwrap());
        let radius = (400.0 / TAU) as f32;
        assert!((f(0) - radius).abs() < 1e-3 && f(1).abs() < 1e-3);
        assert_eq!(f(3), 3.0);
        assert!(f(4).abs() < 1e-3 && (f(5) - radius).abs() < 1e-3);
        assert_eq!(f(7), 0.0);
    }

    #[test]
    fn open_road_points_lie_on_a_line() {
        let mut r = RingPoints::new(400, true);
        r.fill(&[0, 399], &[0, 5]);
        let f = |i: usize| f32::from_le_bytes(r.data[i * 4..i * 4 + 4].try_into().unwrap());
        assert_eq!(
            (0..8).map(f).collect::<Vec<_>>(),
            [0.0, 0.0, 0.0, 0.0, 399.0, 0.0, 0.0, 5.0]
        );
    }

    #[test]
    fn spacetime_bins_and_rolls() {
        // 10 cells in bins of 4: widths 4, 4, 2.
        let mut s = Spacetime::new(10, 3, 2, 1);
        assert_eq!((s.width(), s.bin()), (3, 4));
        s.push(0, &[0, 1, 9]);
        assert_eq!(s.render(), 1);
        assert_eq!(s.image, vec![255 - 127, 255, 255 - 127]);
        s.push(1, &[5]);
        s.push(2, &[8, 9]);
        assert_eq!(s.render(), 2);
        assert_eq!(s.image, vec![255, 255 - 63, 255, 255, 255, 0]);
    }

    #[test]
    fn rows_outside_every_window_are_skipped() {
        let mut s = Spacetime::new(10, 10, 2, 5);
        for t in 0..=5 {
            s.push(t, &[t as u32]);
        }
        assert!(s.emits(5) && !s.emits(4));
        assert_eq!(s.render(), 2);
        // Rows of steps 4 and 5 only.
        assert_eq!(s.image[4], 0);
        assert_eq!(s.image[10 + 5], 0);
    }
}
