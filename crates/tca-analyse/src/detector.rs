//! Virtual loop detectors, as in the authors' tool: finite detectors over X
//! cells and point detectors at a cell boundary, aggregated per period.

use std::fmt;
use std::str::FromStr;

use crate::frame::Positions;

/// Where a detector sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectorSpec {
    /// First cell (finite) or the cell just downstream of the boundary (point).
    pub cell: u32,
    /// Cells covered; `None` for a point detector at the boundary between
    /// `cell - 1` and `cell`.
    pub width: Option<u32>,
}

impl FromStr for DetectorSpec {
    type Err = String;

    /// `CELL` (point detector) or `CELL:WIDTH` (finite detector).
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("detector `{s}`: expected CELL or CELL:WIDTH with whole numbers");
        let (cell, width) = match s.split_once(':') {
            None => (s, None),
            Some((c, w)) => (c, Some(w)),
        };
        let cell = cell.trim().parse().map_err(|_| bad())?;
        let width = match width {
            None => None,
            Some(w) => {
                let w: u32 = w.trim().parse().map_err(|_| bad())?;
                if w == 0 {
                    return Err(format!("detector `{s}`: WIDTH must be at least 1 cell"));
                }
                Some(w)
            }
        };
        Ok(Self { cell, width })
    }
}

impl fmt::Display for DetectorSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.width {
            None => write!(f, "{}", self.cell),
            Some(w) => write!(f, "{}:{}", self.cell, w),
        }
    }
}

/// One detector's aggregate over one period.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorRow {
    /// Index of the detector in the order given.
    pub detector: usize,
    /// The detector.
    pub spec: DetectorSpec,
    /// First step of the period.
    pub start: u64,
    /// Last step of the period (inclusive).
    pub end: u64,
    /// Steps T observed in the period.
    pub steps: u64,
    /// Vehicles counted: crossings (point) or vehicle-steps inside (finite).
    pub count: u64,
    /// Flow q in vehicles/s.
    pub flow: f64,
    /// Density k in vehicles/cell.
    pub density: f64,
    /// Occupancy: fraction of cell-steps occupied (point: of the cell just
    /// downstream of the boundary).
    pub occupancy: f64,
    /// Time-mean speed in cells/s (point detectors; `None` when nothing
    /// crossed or for finite detectors, where it is not defined).
    pub time_mean_speed: Option<f64>,
    /// Space-mean speed in cells/s (`None` when no vehicle was seen).
    pub space_mean_speed: Option<f64>,
}

#[derive(Debug, Clone, Default)]
struct Acc {
    steps: u64,
    occupied: u64,
    sum_v: u64,
    crossings: u64,
    sum_inv_v: f64,
}

/// All detectors of an analysis with their running period.
#[derive(Debug, Clone)]
pub struct Detectors {
    specs: Vec<DetectorSpec>,
    period: u64,
    origin: u64,
    current: Option<u64>,
    acc: Vec<Acc>,
}

impl Detectors {
    /// Detectors aggregated every `period` steps, periods counted from step `origin`.
    pub fn new(specs: Vec<DetectorSpec>, period: u64, origin: u64) -> Self {
        let acc = vec![Acc::default(); specs.len()];
        Self {
            specs,
            period: period.max(1),
            origin,
            current: None,
            acc,
        }
    }

    /// Whether there are any detectors.
    pub fn is_empty(&self) -> bool {
        self.specs.is_empty()
    }

    /// Checks the detectors against the ring size (on an open road a
    /// finite detector may not run past the end).
    pub fn check(&self, cells: u32, open: bool) -> Result<(), String> {
        let road = if open { "open road" } else { "ring" };
        for d in &self.specs {
            if d.cell >= cells {
                return Err(format!(
                    "detector {d}: cell outside the {road} of {cells} cells"
                ));
            }
            if d.width.is_some_and(|w| w > cells) {
                return Err(format!(
                    "detector {d}: wider than the {road} of {cells} cells"
                ));
            }
            if open
                && d.width
                    .is_some_and(|w| u64::from(d.cell) + u64::from(w) > u64::from(cells))
            {
                return Err(format!(
                    "detector {d}: runs past the end of the open road of {cells} cells"
                ));
            }
        }
        Ok(())
    }

    /// Observes one step. `max_speed` is the frame's largest speed, which
    /// bounds how far upstream of a boundary a crossing vehicle can be.
    /// `exits` are the vehicles that drove off an open road in the step, as
    /// (cell before the step, speed): they crossed every boundary past that
    /// cell. Completed periods are passed to `emit`.
    pub fn observe(
        &mut self,
        step: u64,
        pos: &Positions,
        speeds: &[u8],
        max_speed: u8,
        exits: &[(u32, u8)],
        mut emit: impl FnMut(&DetectorRow),
    ) {
        let period = step.saturating_sub(self.origin) / self.period;
        if self.current.is_some_and(|p| p != period) {
            self.flush(&mut emit);
        }
        self.current = Some(period);
        let cells = pos.cells;
        for (spec, acc) in self.specs.iter().zip(&mut self.acc) {
            acc.steps += 1;
            match spec.width {
                Some(w) => pos.for_range(spec.cell, w, |i, _| {
                    acc.occupied += 1;
                    acc.sum_v += u64::from(speeds[i]);
                }),
                None => {
                    // A vehicle now in cell c with speed v came from c - v; it
                    // crossed the boundary before `cell` iff 0 <= c - cell < v.
                    let mut reach = u32::from(max_speed).clamp(1, cells);
                    if pos.open {
                        // Nothing upstream of the entry, nothing wraps.
                        reach = reach.min(cells - spec.cell);
                    }
                    for &(from, v) in exits {
                        if from < spec.cell && v > 0 {
                            acc.crossings += 1;
                            acc.sum_v += u64::from(v);
                            acc.sum_inv_v += 1.0 / f64::from(v);
                        }
                    }
                    pos.for_range(spec.cell, reach, |i, offset| {
                        let v = speeds[i];
                        if offset == 0 {
                            acc.occupied += 1;
                        }
                        if offset < u32::from(v) {
                            acc.crossings += 1;
                            acc.sum_v += u64::from(v);
                            acc.sum_inv_v += 1.0 / f64::from(v);
                        }
                    });
                }
            }
        }
    }

    /// Emits the period in progress (at the end of the window).
    pub fn finish(&mut self, mut emit: impl FnMut(&DetectorRow)) {
        if self.current.is_some() {
            self.flush(&mut emit);
        }
        self.current = None;
    }

    fn flush(&mut self, emit: &mut impl FnMut(&DetectorRow)) {
        let Some(p) = self.current else { return };
        let start = self.origin + p * self.period;
        for (detector, (spec, acc)) in self.specs.iter().zip(&mut self.acc).enumerate() {
            if acc.steps == 0 {
                continue;
            }
            let t = acc.steps as f64;
            let (count, flow, density, occupancy, time_mean_speed, space_mean_speed) =
                match spec.width {
                    Some(w) => {
                        let cell_steps = t * f64::from(w);
                        let k = acc.occupied as f64 / cell_steps;
                        let vs = (acc.occupied > 0).then(|| acc.sum_v as f64 / acc.occupied as f64);
                        (acc.occupied, acc.sum_v as f64 / cell_steps, k, k, None, vs)
                    }
                    None => {
                        let n = acc.crossings as f64;
                        let q = n / t;
                        let (vt, vs) = if acc.crossings > 0 {
                            (Some(acc.sum_v as f64 / n), Some(n / acc.sum_inv_v))
                        } else {
                            (None, None)
                        };
                        let k = vs.map_or(0.0, |vs| q / vs);
                        (acc.crossings, q, k, acc.occupied as f64 / t, vt, vs)
                    }
                };
            let row = DetectorRow {
                detector,
                spec: *spec,
                start,
                end: start + self.period - 1,
                steps: acc.steps,
                count,
                flow,
                density,
                occupancy,
                time_mean_speed,
                space_mean_speed,
            };
            emit(&row);
            *acc = Acc::default();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows of `d` over `steps` on a ring of 10 cells, each step's
    /// vehicles as (step, cells, speeds, fastest speed), then its last period.
    fn rows_of(d: &mut Detectors, steps: &[(u64, &[u32], &[u8], u8)]) -> Vec<DetectorRow> {
        let mut rows = Vec::new();
        for &(step, cells, speeds, fastest) in steps {
            let pos = Positions::from_cells(10, cells);
            d.observe(step, &pos, speeds, fastest, &[], |r| rows.push(r.clone()));
        }
        d.finish(|r| rows.push(r.clone()));
        rows
    }

    #[test]
    fn parses_specs() {
        assert_eq!(
            "12".parse::<DetectorSpec>(),
            Ok(DetectorSpec {
                cell: 12,
                width: None
            })
        );
        assert_eq!(
            "3:4".parse::<DetectorSpec>(),
            Ok(DetectorSpec {
                cell: 3,
                width: Some(4)
            })
        );
        assert!("3:0".parse::<DetectorSpec>().is_err());
        assert!("x".parse::<DetectorSpec>().is_err());
    }

    #[test]
    fn finite_detector_over_two_steps() {
        let mut d = Detectors::new(
            vec![DetectorSpec {
                cell: 8,
                width: Some(4),
            }],
            60,
            0,
        );
        // K = 10; the detector covers cells 8 9 0 1 (across the wrap).
        let rows = rows_of(
            &mut d,
            &[
                // Vehicles at 9 (v 2), 0 (v 1), 5 (v 3).
                (1, &[5, 9, 0], &[3, 2, 1], 3),
                // Vehicles at 1 (v 1), 4 (v 4), 7 (v 2).
                (2, &[1, 4, 7], &[1, 4, 2], 4),
            ],
        );
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!((r.start, r.end, r.steps, r.count), (0, 59, 2, 3));
        // k = 3 / (2 * 4), q = (2 + 1 + 1) / 8, v_s = q / k = 4 / 3.
        assert_eq!(r.density, 3.0 / 8.0);
        assert_eq!(r.flow, 0.5);
        assert_eq!(r.space_mean_speed, Some(4.0 / 3.0));
        assert_eq!(r.time_mean_speed, None);
    }

    #[test]
    fn point_detector_counts_crossings_only() {
        let mut d = Detectors::new(
            vec![DetectorSpec {
                cell: 0,
                width: None,
            }],
            2,
            0,
        );
        // K = 10, boundary between cells 9 and 0.
        let rows = rows_of(
            &mut d,
            &[
                // At 1 with v 2 (from 9: crossed), at 0 with v 0 (stopped:
                // not crossed), at 3 with v 3 (from 0: not crossed, it
                // started there).
                (0, &[0, 1, 3], &[0, 2, 3], 3),
                // At 2 with v 4 (from 8: crossed); at 0 with v 1 (from 9:
                // crossed).
                (1, &[0, 2, 6], &[1, 4, 0], 4),
                // Step 2 starts a new period: nothing crosses.
                (2, &[5, 6], &[0, 0], 0),
            ],
        );
        assert_eq!(rows.len(), 2);
        let r = &rows[0];
        assert_eq!((r.start, r.end, r.steps, r.count), (0, 1, 2, 3));
        assert_eq!(r.flow, 1.5);
        // Crossing speeds 2, 4, 1: time mean 7/3, harmonic mean 3 / (1/2 + 1/4 + 1).
        assert_eq!(r.time_mean_speed, Some(7.0 / 3.0));
        let vs = 3.0 / 1.75;
        assert_eq!(r.space_mean_speed, Some(vs));
        assert_eq!(r.density, 1.5 / vs);
        // Cell 0 occupied at both steps.
        assert_eq!(r.occupancy, 1.0);
        let r = &rows[1];
        assert_eq!((r.start, r.steps, r.count, r.flow), (2, 1, 0, 0.0));
        assert_eq!((r.time_mean_speed, r.occupancy), (None, 0.0));
    }
}
