//! Run parameters, their validation and time-varying schedules.

use serde::{Deserialize, Serialize};

/// Largest ring the engine accepts: positions are `u32` and `x + v` must not
/// overflow before it is wrapped.
pub const MAX_CELLS: u64 = 1 << 31;
/// Largest supported maximum speed (speeds are stored in one byte).
pub const MAX_VMAX: u32 = 255;

pub use crate::catalogue::ParamError;

/// The vehicle count N for a density k on K cells: `round(k K)`.
pub fn vehicles_for_density(k: f64, cells: u64) -> Result<u64, ParamError> {
    let k = crate::catalogue::Param::Density.check_real(k)?;
    Ok((k * cells as f64).round() as u64)
}

/// How a parameter evolves over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Schedule {
    /// The same value at every step.
    Constant {
        /// The value.
        value: f64,
    },
    /// `from` up to step `start`, then linear up to `to` at step `end`, then `to`.
    Ramp {
        /// Value before and at `start`.
        from: f64,
        /// Value at and after `end`.
        to: f64,
        /// Step where the ramp begins.
        start: u64,
        /// Step where the ramp ends.
        end: u64,
    },
}

impl Schedule {
    /// A constant schedule.
    pub fn constant(value: f64) -> Self {
        Self::Constant { value }
    }

    /// The value used by the update that produces step `t` (t >= 1).
    pub fn at(&self, t: u64) -> f64 {
        match *self {
            Self::Constant { value } => value,
            Self::Ramp {
                from,
                to,
                start,
                end,
            } => {
                if t <= start {
                    from
                } else if t >= end {
                    to
                } else {
                    from + (to - from) * ((t - start) as f64 / (end - start) as f64)
                }
            }
        }
    }

    /// The value at the first step, as reported in summaries.
    pub fn initial(&self) -> f64 {
        match *self {
            Self::Constant { value } => value,
            Self::Ramp { from, .. } => from,
        }
    }
}

/// An open road instead of a ring: vehicles enter at cell 0 and leave past
/// cell K - 1, so N varies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpenRoad {
    /// Entry probability per step, when cell 0 is free after the move.
    pub alpha: f64,
    /// Probability per step that the exit is open, so the front vehicle may
    /// drive off the end; otherwise the end of the road stops it.
    pub beta: f64,
}

impl OpenRoad {
    /// Entrance and exit both shut (alpha = beta = 0): the vehicles on the
    /// road stay on it, bounded by its two ends instead of wrapping.
    pub const SHUT: Self = Self {
        alpha: 0.0,
        beta: 0.0,
    };
}

/// A traffic light with a fixed cycle: green for `green` steps, then red
/// for `red` steps, starting green at step 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrafficLight {
    /// The cell no vehicle may enter while the light is red.
    pub cell: u32,
    /// Green steps per cycle.
    pub green: u64,
    /// Red steps per cycle.
    pub red: u64,
}

impl TrafficLight {
    /// Whether the light is red for the update that produces step `t`.
    pub fn is_red(&self, t: u64) -> bool {
        (t - 1) % (self.green + self.red) >= self.green
    }
}

/// Where the vehicles start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// Spread as evenly as the ring allows: vehicle i at `floor(i K / N)`.
    Homogeneous,
    /// A compact jam (megajam): vehicles in cells `0..N`.
    Jam,
    /// N distinct cells drawn uniformly at random.
    Random,
}

impl Init {
    /// The lower-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Homogeneous => "homogeneous",
            Self::Jam => "jam",
            Self::Random => "random",
        }
    }
}

/// The speed every vehicle starts with (its `v(t - 1)` for the first update).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitSpeed {
    /// All stopped.
    Zero,
    /// All at vmax.
    Max,
    /// Uniform in `0..=vmax`, independently per vehicle.
    Random,
}

impl InitSpeed {
    /// The lower-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zero => "zero",
            Self::Max => "max",
            Self::Random => "random",
        }
    }
}
