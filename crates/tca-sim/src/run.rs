//! Warm-up and measurement: averages over the measured steps only.

use serde::{Deserialize, Serialize};

use crate::ring::{Measurement, Ring};
use crate::rule::RuleSet;

/// Running sums of the per-step global measurements.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Accumulator {
    steps: u64,
    // Exact integer totals give the averages, so they do not depend on the
    // order of summation and partial runs merge exactly.
    total_speed: u128,
    total_stopped: u128,
    // Vehicle-steps: N T on a ring, the sum of N over steps on an open road.
    total_vehicles: u128,
    vehicles: u64,
    cells: u64,
    v: Welford,
    q: Welford,
    density: f64,
    batches: BatchMeans,
}

/// The most complete batches kept; when full, neighbours merge in pairs and
/// the batch length doubles, so a run of any length ends with between
/// `MAX_BATCHES / 2` and `MAX_BATCHES - 1` batches in fixed memory.
pub const MAX_BATCHES: usize = 32;

/// Non-overlapping batch means of the flow and the space-mean speed, for the
/// standard error of their time averages. Per-step values near the critical
/// density are correlated over hundreds of steps, so std/sqrt(T) understates
/// the error tenfold; the spread of means over long batches does not.
/// Batches hold exact integer totals, so merging them is exact. The
/// analyser uses this same estimator on recordings, so the standard errors
/// of a recording and of the run that wrote it agree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchMeans {
    /// Steps per complete batch (a power of two).
    len: u64,
    /// Complete batches held.
    full: usize,
    /// Steps in the batch being filled.
    open_steps: u64,
    open_speed: u128,
    open_vehicles: u128,
    speed: [u128; MAX_BATCHES],
    vehicles: [u128; MAX_BATCHES],
}

impl Default for BatchMeans {
    fn default() -> Self {
        Self {
            len: 1,
            full: 0,
            open_steps: 0,
            open_speed: 0,
            open_vehicles: 0,
            speed: [0; MAX_BATCHES],
            vehicles: [0; MAX_BATCHES],
        }
    }
}

/// Standard errors of the mean flow and mean speed and how they were found.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StandardErrors {
    /// Standard error of the time-averaged flow (`None` with fewer than two
    /// complete batches).
    pub flow_se: Option<f64>,
    /// Standard error of the time-averaged space-mean speed.
    pub mean_speed_se: Option<f64>,
    /// Complete batches used.
    pub batches: u64,
    /// Steps per batch.
    pub batch_len: u64,
}

impl StandardErrors {
    /// The method and its parameters, e.g. "batch means: 20 non-overlapping
    /// batches of 512 steps".
    pub fn method(&self) -> String {
        if self.batches < 2 {
            "batch means: fewer than 2 complete batches, no standard error".into()
        } else {
            format!(
                "batch means: {} non-overlapping batches of {} steps",
                self.batches, self.batch_len
            )
        }
    }
}

impl BatchMeans {
    /// Adds one step's sum of speeds and vehicle count.
    pub fn push(&mut self, sum_speed: u64, vehicles: u64) {
        self.open_steps += 1;
        self.open_speed += u128::from(sum_speed);
        self.open_vehicles += u128::from(vehicles);
        if self.open_steps < self.len {
            return;
        }
        self.speed[self.full] = self.open_speed;
        self.vehicles[self.full] = self.open_vehicles;
        self.full += 1;
        (self.open_steps, self.open_speed, self.open_vehicles) = (0, 0, 0);
        if self.full == MAX_BATCHES {
            for i in 0..MAX_BATCHES / 2 {
                self.speed[i] = self.speed[2 * i] + self.speed[2 * i + 1];
                self.vehicles[i] = self.vehicles[2 * i] + self.vehicles[2 * i + 1];
            }
            self.full = MAX_BATCHES / 2;
            self.len *= 2;
        }
    }

    /// The standard errors on a ring of `cells` cells; the open batch (fewer
    /// than `len` steps) is left out.
    pub fn standard_errors(&self, cells: u64) -> StandardErrors {
        let n = self.full;
        let mut out = StandardErrors {
            batches: n as u64,
            batch_len: self.len,
            ..StandardErrors::default()
        };
        if n < 2 {
            return out;
        }
        let cell_steps = cells as f64 * self.len as f64;
        // Deviations from the first batch, so equal batches give exactly 0.
        let se = |mean_of: &dyn Fn(usize) -> f64| {
            let d = |i: usize| mean_of(i) - mean_of(0);
            let mean = (0..n).map(d).sum::<f64>() / n as f64;
            let ss: f64 = (0..n).map(|i| (d(i) - mean).powi(2)).sum();
            (ss / (n as f64 * (n as f64 - 1.0))).sqrt()
        };
        out.flow_se = Some(se(&|i| self.speed[i] as f64 / cell_steps));
        out.mean_speed_se = Some(se(&|i| {
            if self.vehicles[i] == 0 {
                0.0
            } else {
                self.speed[i] as f64 / self.vehicles[i] as f64
            }
        }));
        out
    }
}

/// Welford's running mean and variance: exact enough that a stationary
/// series reports a standard deviation of zero, unlike sums of squares.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Welford {
    mean: f64,
    m2: f64,
}

impl Welford {
    fn push(&mut self, n: u64, x: f64) {
        let d = x - self.mean;
        self.mean += d / n as f64;
        self.m2 += d * (x - self.mean);
    }

    fn std(&self, n: u64) -> f64 {
        (self.m2 / n as f64).max(0.0).sqrt()
    }
}

/// Time averages of the global measurements over the measured steps, with
/// their standard deviations over steps: what a run's [`Averages`] and an
/// analysed recording's share (the analyser reads steps as seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeAverages {
    /// Measured steps T.
    pub steps: u64,
    /// Global density k (its time average on an open road).
    pub density: f64,
    /// Time average of the space-mean speed, cells/step.
    pub mean_speed: f64,
    /// Standard deviation over steps of the space-mean speed.
    pub mean_speed_std: f64,
    /// Time average of the flow q, vehicles/step.
    pub flow: f64,
    /// Standard deviation over steps of the flow.
    pub flow_std: f64,
    /// Time average of the fraction of stopped vehicles.
    pub stopped_fraction: f64,
}

impl TimeAverages {
    /// Before any measured step, on a road at density `density`: what the
    /// averages report until a step is measured.
    pub fn unmeasured(density: f64) -> Self {
        Self {
            density,
            ..Self::default()
        }
    }

    /// The averages of `steps` measured steps (at least one) on `cells`
    /// cells from the exact totals over them of the speeds, the vehicles
    /// and the stopped vehicles, with standard deviations 0 (the caller
    /// sets its own). Quotients of exact integer totals: with a constant N
    /// they equal the per-step ratios exactly (IEEE division is correctly
    /// rounded); on an open road, where N varies, speeds and the stopped
    /// fraction are averages over vehicle-steps.
    pub fn of_totals(steps: u64, cells: u64, [speed, vehicles, stopped]: [u128; 3]) -> Self {
        let cell_steps = cells as f64 * steps as f64;
        let per_vehicle_step = |total: u128| {
            if vehicles == 0 {
                0.0
            } else {
                total as f64 / vehicles as f64
            }
        };
        Self {
            steps,
            density: vehicles as f64 / cell_steps,
            mean_speed: per_vehicle_step(speed),
            mean_speed_std: 0.0,
            flow: speed as f64 / cell_steps,
            flow_std: 0.0,
            stopped_fraction: per_vehicle_step(stopped),
        }
    }
}

/// Time averages over the measured steps, with their standard deviations
/// over steps and standard errors. Serialised as one flat record, the
/// [`TimeAverages`] (`means`) first.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Averages {
    /// The time averages and standard deviations.
    #[serde(flatten)]
    pub means: TimeAverages,
    /// Standard error of `flow` from non-overlapping batch means (`None`
    /// with fewer than two complete batches).
    pub flow_se: Option<f64>,
    /// Standard error of `mean_speed`, from the same batches.
    pub mean_speed_se: Option<f64>,
    /// Batches used for the standard errors.
    pub se_batches: u64,
    /// Steps per batch.
    pub se_batch_len: u64,
}

impl Averages {
    /// The standard errors' method and parameters, e.g. "batch means: 20
    /// non-overlapping batches of 512 steps".
    pub fn se_method(&self) -> String {
        StandardErrors {
            batches: self.se_batches,
            batch_len: self.se_batch_len,
            ..StandardErrors::default()
        }
        .method()
    }
}

impl Accumulator {
    /// No measured step yet, for a run whose step 0 measures `initial`
    /// (its density is what [`Accumulator::averages`] reports until a step
    /// is measured).
    pub fn starting_at(initial: &Measurement) -> Self {
        Self {
            density: initial.density(),
            ..Self::default()
        }
    }

    /// Adds one measured step.
    pub fn push(&mut self, m: &Measurement) {
        let (v, q) = (m.mean_speed(), m.flow());
        self.steps += 1;
        self.v.push(self.steps, v);
        self.q.push(self.steps, q);
        self.batches.push(m.sum_speed, m.vehicles);
        self.total_speed += u128::from(m.sum_speed);
        self.total_stopped += u128::from(m.stopped);
        self.total_vehicles += u128::from(m.vehicles);
        self.vehicles = m.vehicles;
        self.cells = m.cells;
        self.density = m.density();
    }

    /// The averages so far (zeros before any step).
    pub fn averages(&self) -> Averages {
        if self.steps == 0 {
            return Averages {
                means: TimeAverages::unmeasured(self.density),
                ..Averages::default()
            };
        }
        let n = self.steps;
        let totals = [self.total_speed, self.total_vehicles, self.total_stopped];
        let se = self.batches.standard_errors(self.cells);
        Averages {
            means: TimeAverages {
                mean_speed_std: self.v.std(n),
                flow_std: self.q.std(n),
                ..TimeAverages::of_totals(n, self.cells, totals)
            },
            flow_se: se.flow_se,
            mean_speed_se: se.mean_speed_se,
            se_batches: se.batches,
            se_batch_len: se.batch_len,
        }
    }
}

/// Runs `warmup` unmeasured then `steps` measured steps, calling `observe`
/// after every step (warm-up included) with the ring and its measurements.
/// `observe` may return `false` to stop early; the averages then cover the
/// measured steps done.
pub fn run<R: RuleSet>(
    ring: &mut Ring<R>,
    warmup: u64,
    steps: u64,
    observe: impl FnMut(&Ring<R>, &Measurement) -> bool,
) -> Averages {
    let acc = Accumulator::starting_at(&ring.measure());
    drive(ring, acc, 0, warmup, steps, observe)
}

/// [`run`] continued: `ring` is at step `ring.step_count()` of a run of
/// `warmup` + `steps` steps (restored with [`Ring::restore`]) and `acc`
/// holds that run's measured steps up to there (pushed in order, as
/// [`run`] pushed them). Runs the remaining steps; the averages are those
/// the uninterrupted run gives.
pub fn run_from<R: RuleSet>(
    ring: &mut Ring<R>,
    acc: Accumulator,
    warmup: u64,
    steps: u64,
    observe: impl FnMut(&Ring<R>, &Measurement) -> bool,
) -> Averages {
    let done = ring.step_count();
    drive(ring, acc, done, warmup, steps, observe)
}

/// Steps `done + 1 ..= warmup + steps`, measuring those after the warm-up.
fn drive<R: RuleSet>(
    ring: &mut Ring<R>,
    mut acc: Accumulator,
    done: u64,
    warmup: u64,
    steps: u64,
    mut observe: impl FnMut(&Ring<R>, &Measurement) -> bool,
) -> Averages {
    for i in done..warmup.saturating_add(steps) {
        let m = ring.step();
        if i >= warmup {
            acc.push(&m);
        }
        if !observe(ring, &m) {
            break;
        }
    }
    acc.averages()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_double_and_the_open_batch_is_left_out() {
        let mut b = BatchMeans::default();
        // Flows alternate 1 and 3 on 10 cells with 5 vehicles, 100 steps:
        // 100 = 25 * 4 complete batches of 4 steps, each of mean flow 0.2.
        for t in 0..100 {
            b.push(if t % 2 == 0 { 10 } else { 30 }, 5);
        }
        let s = b.standard_errors(10);
        assert_eq!((s.batches, s.batch_len), (25, 4));
        assert_eq!((s.flow_se, s.mean_speed_se), (Some(0.0), Some(0.0)));
        assert_eq!(
            s.method(),
            "batch means: 25 non-overlapping batches of 4 steps"
        );
    }

    #[test]
    fn standard_error_of_known_batches() {
        // Batches of one step (fewer than 32 steps): the plain standard
        // error of the mean of 1, 2, 3, 4 = sqrt(var / n) = sqrt(5/3 / 4).
        let mut b = BatchMeans::default();
        for s in [1, 2, 3, 4] {
            b.push(s, 1);
        }
        let s = b.standard_errors(1);
        let expected = (5.0f64 / 12.0).sqrt();
        assert!((s.flow_se.unwrap() - expected).abs() < 1e-15);
        assert!((s.mean_speed_se.unwrap() - expected).abs() < 1e-15);
        let mut one = BatchMeans::default();
        one.push(3, 1);
        assert_eq!(one.standard_errors(1).flow_se, None);
    }
}
