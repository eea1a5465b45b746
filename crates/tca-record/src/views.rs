//! The two visual channels: the vehicles on a circle (`foxglove.PointCloud`)
//! and the space-time diagram (`foxglove.CompressedImage`, PNG). Both fill
//! buffers that live as long as the recorder.

use crate::png_image::PngWriter;

/// Bytes per point: x, y, z and speed as little-endian `f32`, the vehicle's
/// identity as `u32`, then red, green, blue and alpha bytes. Four-byte
/// fields come first and keep every value aligned for readers that view the
/// data as typed arrays; z is always 0 and costs almost nothing after
/// compression. rerun takes point colours only from fields named `red`,
/// `green`, `blue` (and `alpha`), so the colour is stored, not left to the
/// viewer's colormap.
pub(crate) const POINT_STRIDE: u32 = 24;
/// The fields of a point: name, offset and whether it is a float (else an
/// unsigned integer of the field's width).
pub(crate) const POINT_FIELDS: [(&str, u32, Field); 8] = [
    ("x", 0, Field::F32),
    ("y", 4, Field::F32),
    ("z", 8, Field::F32),
    ("speed", 12, Field::F32),
    ("id", 16, Field::U32),
    ("red", 20, Field::U8),
    ("green", 21, Field::U8),
    ("blue", 22, Field::U8),
];
/// Alpha follows blue; kept apart so that [`POINT_FIELDS`] reads as the
/// fields a user cares about.
pub(crate) const ALPHA_FIELD: (&str, u32, Field) = ("alpha", 23, Field::U8);
/// Radius of the drawn ring in scene units, whatever K: a fixed size lets
/// the viewers' cameras be framed once for every recording. An open road is
/// a line of the same diameter, centred on the origin.
pub const RING_RADIUS: f64 = 100.0;
/// On a ring of several road lanes, road lane l is drawn as the circle of
/// radius [`RING_RADIUS`] - l [`LANE_SPACING`]: road lane 0, the rightmost,
/// outermost (vehicles drive anticlockwise, cell x at angle 2 pi x / K, so
/// their right is outwards), the passing lanes inside it.
pub const LANE_SPACING: f64 = 8.0;
/// Rings up to this size get a precomputed table of cell coordinates.
const TABLE_CELLS: u32 = 1 << 20;
/// Colour of stopped vehicles: a saturated red that lies outside the
/// speed colormap, so that jams stand out against slow vehicles.
pub const STOPPED_RGB: [u8; 3] = [230, 25, 25];
/// Colour of a lit brake light (brake-light model), on the rear cell of
/// the vehicle: a magenta outside both the speed colormap and the stopped
/// red, so a braking wave reads apart from the jam it may become.
pub const BRAKE_RGB: [u8; 3] = [255, 0, 220];
/// Viridis sampled at 0, 1/8, ..., 1 (a perceptually uniform colormap
/// that stays readable in grey and for colour-blind readers); speeds in
/// between are interpolated linearly.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [71, 44, 122],
    [59, 82, 139],
    [44, 114, 142],
    [33, 145, 140],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
];

/// Numeric type of a point field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Field {
    F32,
    U32,
    U8,
}

/// The colour of a vehicle at speed `v` on a road with maximum speed
/// `vmax`: [`STOPPED_RGB`] when stopped, else viridis at v / vmax.
pub fn speed_rgb(v: u8, vmax: u8) -> [u8; 3] {
    if v == 0 {
        return STOPPED_RGB;
    }
    let f = (f64::from(v) / f64::from(vmax.max(1))).min(1.0) * 8.0;
    let i = (f as usize).min(7);
    let t = f - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    std::array::from_fn(|c| {
        (f64::from(a[c]) + t * (f64::from(b[c]) - f64::from(a[c]))).round() as u8
    })
}

/// Places vehicles on a circle of radius [`RING_RADIUS`], cell x at angle
/// 2 pi x / K; on an open road, on a straight line along x from the entry
/// at -[`RING_RADIUS`] to the end at +[`RING_RADIUS`].
pub(crate) struct RingPoints {
    cells: u32,
    open: bool,
    table: Vec<[f32; 2]>,
    /// Colour of each speed 0..=vmax.
    colours: Vec<[u8; 3]>,
    /// Point data of the latest message.
    pub(crate) data: Vec<u8>,
}

impl RingPoints {
    pub(crate) fn new(cells: u32, open: bool, vmax: u8) -> Self {
        Self {
            cells,
            open,
            table: Vec::new(),
            colours: (0..=vmax).map(|v| speed_rgb(v, vmax)).collect(),
            data: Vec::new(),
        }
    }

    fn coords(&self, x: u32) -> [f32; 2] {
        let u = f64::from(x) / f64::from(self.cells);
        if self.open {
            return [(RING_RADIUS * (2.0 * u - 1.0)) as f32, 0.0];
        }
        let (s, c) = (std::f64::consts::TAU * u).sin_cos();
        [(RING_RADIUS * c) as f32, (RING_RADIUS * s) as f32]
    }

    /// Fills [`RingPoints::data`] from positions and speeds, one point per
    /// cell a vehicle covers (its front cell first, then the `length` - 1
    /// behind it; on an open road none before the entry), every point of a
    /// vehicle with its speed, identity and colour, but the rear one in
    /// [`BRAKE_RGB`] while its brake light (`lights`, one byte per vehicle,
    /// empty for models without them) is on (on an open road, the rearmost
    /// one on the road). `first_id` is the identity of
    /// vehicle 0, and identities count down along the vehicles when
    /// `descending` (an open road, whose front vehicle entered first) and
    /// up otherwise. Identities are stored modulo 2^32. On a ring of several
    /// road lanes, `lanes` holds each vehicle's road lane (else it is
    /// empty), and each road lane is drawn on its own circle
    /// ([`LANE_SPACING`]); on an open road of several road lanes each road
    /// lane is a line of its own, road lane l at y = l [`LANE_SPACING`]
    /// (the passing lanes to the left of the direction of travel, +x), and
    /// `ids` holds each vehicle's identity (else it is empty), stored as
    /// its entry road lane in the top four bits and its number within that
    /// road lane's entrants below (modulo 2^28).
    pub(crate) fn fill(
        &mut self,
        (positions, speeds): (&[u32], &[u8]),
        (length, lights): (u32, &[u8]),
        (first_id, descending): (u64, bool),
        (lanes, ids): (&[u8], &[u64]),
    ) {
        if self.table.is_empty() && !self.open && self.cells <= TABLE_CELLS {
            self.table = (0..self.cells).map(|x| self.coords(x)).collect();
        }
        let length = length.max(1);
        self.data.clear();
        self.data
            .reserve(positions.len() * length as usize * POINT_STRIDE as usize);
        let mut id = first_id as u32;
        for (i, (&x, &v)) in positions.iter().zip(speeds).enumerate() {
            let colour = self
                .colours
                .get(usize::from(v))
                .copied()
                .unwrap_or(VIRIDIS[8]);
            let lit = lights.get(i) == Some(&1);
            // The light is on the rearmost point drawn: an entrant's rear
            // still before the road is not, and its light must show.
            let rear = if self.open {
                (length - 1).min(x)
            } else {
                length - 1
            };
            for j in 0..length {
                let cell = if x >= j {
                    x - j
                } else if self.open {
                    // The rear of an entrant still before the road.
                    break;
                } else {
                    x + self.cells - j
                };
                let [mut px, mut py] = if self.table.is_empty() {
                    self.coords(cell)
                } else {
                    self.table[cell as usize]
                };
                if self.open
                    && let Some(&l) = lanes.get(i)
                {
                    py = (f64::from(l) * LANE_SPACING) as f32;
                } else if let Some(&l) = lanes.get(i) {
                    let scale = (1.0 - f64::from(l) * LANE_SPACING / RING_RADIUS) as f32;
                    px *= scale;
                    py *= scale;
                }
                let [r, g, b] = if lit && j == rear { BRAKE_RGB } else { colour };
                self.data.extend_from_slice(&px.to_le_bytes());
                self.data.extend_from_slice(&py.to_le_bytes());
                self.data.extend_from_slice(&0f32.to_le_bytes());
                self.data.extend_from_slice(&f32::from(v).to_le_bytes());
                let id = ids.get(i).map_or(id, |&id| {
                    let lane = (id >> tca_sim::multilane::ID_LANE_SHIFT) as u32;
                    lane << 28 | (id as u32 & 0x0FFF_FFFF)
                });
                self.data.extend_from_slice(&id.to_le_bytes());
                self.data.extend_from_slice(&[r, g, b, 255]);
            }
            id = if descending {
                id.wrapping_sub(1)
            } else {
                id.wrapping_add(1)
            };
        }
    }
}

/// A rolling window of space-time rows: one row per step, cells binned so
/// the width stays capped, occupied pixels dark on a white background.
pub(crate) struct Spacetime {
    png: PngWriter,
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
    /// Road lanes R whose vehicles a row counts together: a pixel's grey
    /// level is the share of its R bin cells taken (1: one ring in ring
    /// order).
    lanes: u32,
    /// Grey level of a full-size bin by its vehicle count.
    shade: Vec<u8>,
    /// Pixels of the latest image, oldest row first.
    pixels: Vec<u8>,
    /// The latest image as a PNG.
    pub(crate) image: Vec<u8>,
}

impl Spacetime {
    /// A window of `rows` rows at most `max_width` pixels wide, emitted every
    /// `every` steps.
    #[cfg(test)]
    pub(crate) fn new(cells: u32, max_width: u32, rows: u32, every: u64) -> Self {
        Self::of_lanes(cells, max_width, rows, every, 1)
    }

    /// A window of `rows` rows at most `max_width` pixels wide, emitted
    /// every `every` steps, of a ring of `lanes` road lanes. With one, the
    /// positions pushed come in ring order; with more, in any order, and
    /// the road lanes are counted together: a pixel is white when none of
    /// its cells is taken in any road lane, black when all are in all.
    pub(crate) fn of_lanes(cells: u32, max_width: u32, rows: u32, every: u64, lanes: u32) -> Self {
        let bin = cells.div_ceil(max_width.max(1));
        let width = cells.div_ceil(bin);
        let lanes = lanes.max(1);
        Self {
            png: PngWriter::default(),
            cells,
            bin,
            width,
            rows,
            every,
            window: vec![255; width as usize * rows as usize],
            head: 0,
            filled: 0,
            counts: vec![0; width as usize],
            lanes,
            // A bin holds at most `bin` vehicles. Huge bins (rings of
            // more than 2^16 cells a pixel) shade pixel by pixel instead.
            shade: if lanes == 1 && bin <= SHADE_TABLE_BIN {
                (0..=bin).map(|c| shade(c, bin)).collect()
            } else {
                Vec::new()
            },
            pixels: Vec::new(),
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

    /// Adds the row of step `t`. Runs on every step, so it does no
    /// division per vehicle: positions come in ring order (increasing,
    /// with at most one wrap), which lets one pass count each bin's
    /// vehicles in a register and move on when a position crosses the
    /// bin's end.
    pub(crate) fn push(&mut self, t: u64, positions: &[u32]) {
        if !self.needed(t) {
            return;
        }
        let w = self.width as usize;
        let row = &mut self.window[self.head as usize * w..][..w];
        if self.lanes > 1 {
            // Several road lanes, vehicles in identity order: one division
            // per vehicle (a recording of road lanes is not the hot path
            // of single-lane runs).
            self.counts.fill(0);
            for &x in positions {
                if let Some(c) = self.counts.get_mut((x / self.bin) as usize) {
                    *c += 1;
                }
            }
            let last = w - 1;
            for (j, px) in row.iter_mut().enumerate() {
                let size = if j == last {
                    self.cells - (self.width - 1) * self.bin
                } else {
                    self.bin
                };
                *px = shade(self.counts[j].min(size * self.lanes), size * self.lanes);
            }
        } else if self.bin == 1 {
            row.fill(255);
            for &x in positions {
                row[x as usize] = 0;
            }
        } else {
            self.counts.fill(0);
            // The vehicles past the wrap are all behind vehicle 0.
            let wrap = positions
                .first()
                .map_or(0, |&x0| positions.partition_point(|&x| x >= x0));
            let (ahead, behind) = positions.split_at(wrap);
            for run in [ahead, behind] {
                count_sorted(run, self.bin, &mut self.counts);
            }
            let last = w - 1;
            for (px, &c) in row[..last].iter_mut().zip(&self.counts) {
                *px = match self.shade.get(c as usize) {
                    Some(&g) => g,
                    None => shade(c, self.bin),
                };
            }
            let last_bin = self.cells - (self.width - 1) * self.bin;
            row[last] = shade(self.counts[last], last_bin);
        }
        self.head = (self.head + 1) % self.rows;
        self.filled = (self.filled + 1).min(self.rows);
    }

    /// Bits per pixel of the PNG: one when every pixel is a single cell
    /// (occupied or not), else eight.
    pub(crate) fn depth(&self) -> u8 {
        if self.bin == 1 && self.lanes == 1 {
            1
        } else {
            8
        }
    }

    /// Empties the window: the next image holds only rows pushed after
    /// this.
    pub(crate) fn clear(&mut self) {
        self.head = 0;
        self.filled = 0;
    }

    /// Writes the window into [`Spacetime::image`] as a PNG, oldest row
    /// first, and returns its height.
    pub(crate) fn render(&mut self) -> u32 {
        let w = self.width as usize;
        let oldest = (self.head + self.rows - self.filled) % self.rows;
        self.pixels.clear();
        for r in 0..self.filled {
            let slot = ((oldest + r) % self.rows) as usize;
            self.pixels.extend_from_slice(&self.window[slot * w..][..w]);
        }
        self.image.clear();
        let depth = self.depth();
        self.png
            .write(&mut self.image, self.width, depth, &self.pixels);
        self.filled
    }
}

/// The largest bin whose grey levels are tabled.
const SHADE_TABLE_BIN: u32 = 1 << 16;

/// Grey level of a pixel holding `c` vehicles in `size` cells: white
/// when empty, black when full.
fn shade(c: u32, size: u32) -> u8 {
    255 - (u64::from(c) * 255 / u64::from(size)) as u8
}

/// Adds to `counts[j]` the number of positions of the increasing `run`
/// that lie in bin j (cells `j * bin .. (j + 1) * bin`).
fn count_sorted(run: &[u32], bin: u32, counts: &mut [u32]) {
    let Some(&first) = run.first() else {
        return;
    };
    let bin = u64::from(bin);
    let mut j = (u64::from(first) / bin) as usize;
    let mut end = (j as u64 + 1) * bin;
    let mut c = 0u32;
    for &x in run {
        if u64::from(x) >= end {
            counts[j] += c;
            c = 0;
            // Empty bins are crossed one by one: at most `width` in all.
            while u64::from(x) >= end {
                j += 1;
                end += bin;
            }
        }
        c += 1;
    }
    counts[j] += c;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f32_at(data: &[u8], point: usize, offset: usize) -> f32 {
        let i = point * POINT_STRIDE as usize + offset;
        f32::from_le_bytes(data[i..i + 4].try_into().unwrap())
    }

    fn u32_at(data: &[u8], point: usize, offset: usize) -> u32 {
        let i = point * POINT_STRIDE as usize + offset;
        u32::from_le_bytes(data[i..i + 4].try_into().unwrap())
    }

    #[test]
    fn points_lie_on_the_circle_with_speeds_identities_and_colours() {
        let mut r = RingPoints::new(400, false, 5);
        r.fill((&[0, 100], &[3, 0]), (1, &[]), (0, false), (&[], &[]));
        assert_eq!(r.data.len(), 2 * POINT_STRIDE as usize);
        let radius = RING_RADIUS as f32;
        assert!((f32_at(&r.data, 0, 0) - radius).abs() < 1e-3);
        assert!(f32_at(&r.data, 0, 4).abs() < 1e-3);
        assert_eq!(f32_at(&r.data, 0, 12), 3.0);
        assert!(f32_at(&r.data, 1, 0).abs() < 1e-3);
        assert!((f32_at(&r.data, 1, 4) - radius).abs() < 1e-3);
        assert_eq!(f32_at(&r.data, 1, 12), 0.0);
        assert_eq!((u32_at(&r.data, 0, 16), u32_at(&r.data, 1, 16)), (0, 1));
        assert_eq!(r.data[20..24], [38, 167, 131, 255]);
        assert_eq!(r.data[44..48], [230, 25, 25, 255]);
    }

    /// A vehicle of L cells is L points, front first; a lit brake light
    /// colours the rear one; on an open road an entrant's rear before the
    /// entry is not drawn; a ring wraps.
    #[test]
    fn long_vehicles_are_drawn_cell_by_cell_with_their_brake_lights() {
        let mut r = RingPoints::new(400, false, 5);
        r.fill((&[1, 100], &[3, 0]), (3, &[0, 1]), (0, false), (&[], &[]));
        assert_eq!(r.data.len(), 6 * POINT_STRIDE as usize);
        let at = |r: &RingPoints, p: usize| {
            let o = p * POINT_STRIDE as usize;
            (
                f32_at(&r.data, p, 0),
                f32_at(&r.data, p, 4),
                u32_at(&r.data, p, 16),
                [r.data[o + 20], r.data[o + 21], r.data[o + 22]],
            )
        };
        let (speed3, stopped) = (speed_rgb(3, 5), STOPPED_RGB);
        // Vehicle 0 covers cells 1, 0 and 399 (the ring wraps).
        let cell = |c: u32| r.coords(c);
        for (p, c) in [(0, 1), (1, 0), (2, 399)] {
            let (x, y, id, rgb) = at(&r, p);
            assert_eq!(([x, y], id, rgb), (cell(c), 0, speed3), "point {p}");
        }
        // Vehicle 1 (lit) covers 100, 99, 98; the rear shows the light.
        assert_eq!(at(&r, 3).3, stopped);
        assert_eq!(at(&r, 4).3, stopped);
        assert_eq!((at(&r, 5).2, at(&r, 5).3), (1, BRAKE_RGB));
        assert_eq!([at(&r, 5).0, at(&r, 5).1], cell(98));
        let mut road = RingPoints::new(400, true, 5);
        road.fill((&[1, 50], &[0, 2]), (3, &[1, 0]), (9, true), (&[], &[]));
        // The entrant at cell 1 shows cells 1 and 0 only, its light on
        // the rearmost of them, cell 0.
        assert_eq!(road.data.len(), 5 * POINT_STRIDE as usize);
        assert_eq!(at(&road, 0).3, stopped);
        assert_eq!(
            (at(&road, 1).3, [at(&road, 1).0, at(&road, 1).1]),
            (BRAKE_RGB, road.coords(0))
        );
        assert_eq!((at(&road, 2).2, at(&road, 4).2), (8, 8));
        // One fully on the road shows its light on its rear cell as on a
        // ring, and a lit entrant of one cell on its one point.
        road.fill((&[2, 50], &[0, 2]), (3, &[1, 0]), (9, true), (&[], &[]));
        assert_eq!((at(&road, 1).3, at(&road, 2).3), (stopped, BRAKE_RGB));
        road.fill((&[0], &[0]), (1, &[1]), (9, true), (&[], &[]));
        assert_eq!(at(&road, 0).3, BRAKE_RGB);
    }

    /// Road lanes are concentric circles, road lane 0 outermost at
    /// [`RING_RADIUS`], each further one [`LANE_SPACING`] inside; a
    /// vehicle keeps its identity and speed colour whatever its road lane.
    #[test]
    fn road_lanes_are_concentric_circles_lane_0_outermost() {
        let mut r = RingPoints::new(400, false, 5);
        r.fill(
            (&[100, 100, 0], &[5, 0, 3]),
            (1, &[]),
            (0, false),
            (&[0, 2, 1], &[]),
        );
        assert_eq!(r.data.len(), 3 * POINT_STRIDE as usize);
        let radius = |p: usize| f32_at(&r.data, p, 0).hypot(f32_at(&r.data, p, 4));
        let spacing = LANE_SPACING as f32;
        assert!((radius(0) - RING_RADIUS as f32).abs() < 1e-3);
        assert!((radius(1) - (RING_RADIUS as f32 - 2.0 * spacing)).abs() < 1e-3);
        assert!((radius(2) - (RING_RADIUS as f32 - spacing)).abs() < 1e-3);
        // Same cell, same angle: straight above the centre for cell 100.
        assert!(f32_at(&r.data, 0, 0).abs() < 1e-3 && f32_at(&r.data, 1, 0).abs() < 1e-3);
        assert_eq!(
            (0..3).map(|p| u32_at(&r.data, p, 16)).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert_eq!(r.data[20..23], speed_rgb(5, 5));
        assert_eq!(r.data[44..47], STOPPED_RGB);
    }

    /// On an open road of several road lanes each road lane is a line
    /// parallel to the first, road lane l at y = l [`LANE_SPACING`]; a
    /// point's identity is its entry road lane and number; a long vehicle
    /// keeps its lit rear.
    #[test]
    fn open_road_lanes_are_parallel_lines() {
        let mut r = RingPoints::new(400, true, 5);
        let one = 1u64 << tca_sim::multilane::ID_LANE_SHIFT;
        r.fill(
            (&[200, 0, 200], &[5, 0, 2]),
            (2, &[0, 0, 1]),
            (0, false),
            (&[0, 1, 2], &[3, one + 7, 1]),
        );
        // The entrant at cell 0 shows its front only.
        assert_eq!(r.data.len(), 5 * POINT_STRIDE as usize);
        let spacing = LANE_SPACING as f32;
        let xy = |p: usize| (f32_at(&r.data, p, 0), f32_at(&r.data, p, 4));
        assert_eq!(xy(0), (0.0, 0.0));
        assert_eq!(xy(1), (-0.5, 0.0));
        assert_eq!(xy(2), (-100.0, spacing));
        assert_eq!(xy(3), (0.0, 2.0 * spacing));
        assert_eq!(xy(4), (-0.5, 2.0 * spacing));
        assert_eq!(
            (0..5).map(|p| u32_at(&r.data, p, 16)).collect::<Vec<_>>(),
            [3, 3, 1 << 28 | 7, 1, 1]
        );
        assert_eq!(r.data[20..23], speed_rgb(5, 5));
        let o = 4 * POINT_STRIDE as usize;
        assert_eq!(r.data[o + 20..o + 23], BRAKE_RGB);
    }

    #[test]
    fn open_road_points_lie_on_a_line_front_vehicle_first_in() {
        let mut r = RingPoints::new(400, true, 5);
        r.fill((&[0, 200], &[0, 5]), (1, &[]), (7, true), (&[], &[]));
        assert_eq!(
            (0..4)
                .map(|o| f32_at(&r.data, 0, o * 4))
                .collect::<Vec<_>>(),
            [-100.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(
            (0..4)
                .map(|o| f32_at(&r.data, 1, o * 4))
                .collect::<Vec<_>>(),
            [0.0, 0.0, 0.0, 5.0]
        );
        assert_eq!((u32_at(&r.data, 0, 16), u32_at(&r.data, 1, 16)), (7, 6));
        assert_eq!(r.data[44..47], [253, 231, 37]);
    }

    #[test]
    fn colours_follow_viridis_and_stopped_vehicles_stand_apart() {
        assert_eq!(speed_rgb(0, 5), STOPPED_RGB);
        assert_eq!(speed_rgb(5, 5), VIRIDIS[8]);
        assert_eq!(speed_rgb(1, 2), VIRIDIS[4]);
        assert_eq!(speed_rgb(1, 1), VIRIDIS[8]);
        // Brightness rises with speed, and red never occurs in the map.
        let lum = |c: [u8; 3]| 2 * u32::from(c[0]) + 7 * u32::from(c[1]) + u32::from(c[2]);
        for v in 1..5 {
            assert!(lum(speed_rgb(v, 5)) < lum(speed_rgb(v + 1, 5)));
            let c = speed_rgb(v, 5);
            assert!(c[0] < 200 || c[1] > 200);
        }
    }

    #[test]
    fn spacetime_bins_and_rolls() {
        // 10 cells in bins of 4: widths 4, 4, 2.
        let mut s = Spacetime::new(10, 3, 2, 1);
        assert_eq!((s.width(), s.bin()), (3, 4));
        s.push(0, &[0, 1, 9]);
        assert_eq!(s.render(), 1);
        assert_eq!(s.pixels, vec![255 - 127, 255, 255 - 127]);
        s.push(1, &[5]);
        s.push(2, &[8, 9]);
        assert_eq!(s.render(), 2);
        assert_eq!(s.pixels, vec![255, 255 - 63, 255, 255, 255, 0]);
    }

    /// The row of one step computed the plain way: a division per vehicle.
    fn plain_row(cells: u32, max_width: u32, positions: &[u32]) -> Vec<u8> {
        let bin = cells.div_ceil(max_width);
        let width = cells.div_ceil(bin);
        let mut counts = vec![0u32; width as usize];
        for &x in positions {
            counts[(x / bin) as usize] += 1;
        }
        let last_bin = cells - (width - 1) * bin;
        (0..width)
            .map(|j| {
                shade(
                    counts[j as usize],
                    if j + 1 == width { last_bin } else { bin },
                )
            })
            .collect()
    }

    #[test]
    fn sorted_counting_matches_division_on_wrapped_rings() {
        // Rings of several sizes and bins (the last bin smaller or not),
        // vehicles in ring order with the wrap at every possible place.
        let mut seed = 7u64;
        for &(cells, max_width) in &[(10u32, 10u32), (10, 3), (1000, 7), (997, 100), (64, 64)] {
            for n in [0usize, 1, 2, 5, cells as usize / 3, cells as usize] {
                // n distinct cells, increasing.
                let mut occupied: Vec<u32> = (0..cells).collect();
                for i in 0..cells as usize {
                    seed = next(seed);
                    occupied.swap(i, i + (seed % (cells as u64 - i as u64)) as usize);
                }
                let mut sorted = occupied[..n].to_vec();
                sorted.sort_unstable();
                for rot in 0..n.max(1) {
                    let mut ring = sorted.clone();
                    ring.rotate_left(rot);
                    let mut s = Spacetime::new(cells, max_width, 1, 1);
                    s.push(0, &ring);
                    s.render();
                    assert_eq!(
                        s.pixels,
                        plain_row(cells, max_width, &ring),
                        "K = {cells}, width {max_width}, {n} vehicles, rotated by {rot}"
                    );
                }
            }
        }
    }

    /// SplitMix-style step for the test's shuffles.
    fn next(s: u64) -> u64 {
        let z = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        (z ^ (z >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9)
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
        assert_eq!(s.pixels[4], 0);
        assert_eq!(s.pixels[10 + 5], 0);
    }
}
