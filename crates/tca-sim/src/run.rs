//! Warm-up and measurement: averages over the measured steps only.

use serde::{Deserialize, Serialize};

use crate::ring::{Measurement, Ring};
use crate::rule::RuleSet;

/// Running sums of the per-step global measurements.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Accumulator {
    steps: u64,
    sum_v: f64,
    sum_v2: f64,
    sum_q: f64,
    sum_q2: f64,
    sum_stopped: f64,
    density: f64,
}

/// Time averages over the measured steps, with their standard deviations
/// over steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Averages {
    /// Measured steps T.
    pub steps: u64,
    /// Global density k.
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
        self.sum_v += v;
        self.sum_v2 += v * v;
        self.sum_q += q;
        self.sum_q2 += q * q;
        self.sum_stopped +=
            if m.vehicles == 0 { 0.0 } else { m.stopped as f64 / m.vehicles as f64 };
        self.density = m.density();
    }

    /// The averages so far (zeros before any step).
    pub fn averages(&self) -> Averages {
        if self.steps == 0 {
            return Averages { density: self.density, ..Averages::default() };
        }
        let n = self.steps as f64;
        let std = |s: f64, s2: f64| ((s2 / n) - (s / n).powi(2)).max(0.0).sqrt();
        Averages {
            steps: self.steps,
            density: self.density,
            mean_speed: self.sum_v / n,
            mean_speed_std: std(self.sum_v, self.sum_v2),
            flow: self.sum_q / n,
            flow_std: std(self.sum_q, self.sum_q2),
            stopped_fraction: self.sum_stopped / n,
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
    let mut acc = Accumulator::default();
    acc.density = ring.measure().density();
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
