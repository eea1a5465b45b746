//! Standard errors of time averages from non-overlapping batch means.
//!
//! Per-step flows near the critical density are correlated over hundreds of
//! steps, so the standard deviation over steps divided by sqrt(T) understates
//! the error of the mean roughly tenfold; the spread of the means of long
//! batches does not. This is the same estimator as the simulator's, so the
//! standard errors of a recording and of the run that wrote it agree.

/// The most complete batches kept; when full, neighbours merge in pairs and
/// the batch length doubles, so a window of any length ends with between
/// `MAX_BATCHES / 2` and `MAX_BATCHES - 1` batches in fixed memory.
pub const MAX_BATCHES: usize = 32;

/// Running batch totals of the speed sum and the vehicle count per step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchMeans {
    len: u64,
    full: usize,
    open_steps: u64,
    open_speed: u128,
    open_vehicles: u128,
    // Exact integer totals, so pairs merge exactly.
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
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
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
