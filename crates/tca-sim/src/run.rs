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

/// Time averages over the measured steps, with their standard deviations
/// over steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Averages {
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

impl Accumulator {
    /// Adds one measured step.
    pub fn push(&mut self, m: &Measurement) {
        let (v, q) = (m.mean_speed(), m.flow());
        self.steps += 1;
        self.v.push(self.steps, v);
        self.q.push(self.steps, q);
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
                density: self.density,
                ..Averages::default()
            };
        }
        let n = self.steps;
        // Quotients of exact integer totals: with a constant N they equal
        // the per-step ratios exactly (IEEE division is correctly rounded).
        let per_vehicle_step = |total: u128| {
            if self.total_vehicles == 0 {
                0.0
            } else {
                total as f64 / self.total_vehicles as f64
            }
        };
        Averages {
            steps: n,
            density: self.total_vehicles as f64 / (self.cells as f64 * n as f64),
            mean_speed: per_vehicle_step(self.total_speed),
            mean_speed_std: self.v.std(n),
            flow: self.total_speed as f64 / (self.cells as f64 * n as f64),
            flow_std: self.q.std(n),
            stopped_fraction: per_vehicle_step(self.total_stopped),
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
    mut observe: impl FnMut(&Ring<R>, &Measurement) -> bool,
) -> Averages {
    let mut acc = Accumulator {
        density: ring.measure().density(),
        ..Accumulator::default()
    };
    for i in 0..warmup + steps {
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
