//! The models of the VDR family and a complete run configuration.

use serde::{Deserialize, Serialize};

use crate::init;
use crate::params::{Init, InitSpeed, MAX_CELLS, MAX_VMAX, ParamError, Schedule};
use crate::ring::Ring;
use crate::rng::{INIT_STREAM, scalar_stream};
use crate::rule::Vdr;

/// The parallel-update models of the VDR family. All of them run on the
/// [`Vdr`] rule set; they differ only in parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// Velocity dependent randomization: p0 for stopped vehicles, p otherwise.
    Vdr,
    /// Nagel-Schreckenberg stochastic TCA: p0 = p.
    Stca,
    /// STCA with cruise control.
    StcaCc,
    /// VDR with cruise control.
    VdrCc,
}

impl Model {
    /// The name used on the command line and in recordings.
    pub fn name(self) -> &'static str {
        match self {
            Self::Vdr => "vdr",
            Self::Stca => "stca",
            Self::StcaCc => "stca-cc",
            Self::VdrCc => "vdr-cc",
        }
    }

    /// Whether the model has its own slow-to-start probability p0.
    pub fn has_p0(self) -> bool {
        matches!(self, Self::Vdr | Self::VdrCc)
    }

    /// Whether the model uses cruise control.
    pub fn cruise_control(self) -> bool {
        matches!(self, Self::StcaCc | Self::VdrCc)
    }
}

/// Everything that determines a run's trajectory, bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// The model.
    pub model: Model,
    /// Ring size K.
    pub cells: u64,
    /// Vehicle count N.
    pub vehicles: u64,
    /// Maximum speed vmax in cells/step.
    pub vmax: u32,
    /// Slow-to-start probability p0 (ignored, and forced to p, for STCA models).
    pub p0: Schedule,
    /// Slowdown probability p.
    pub p: Schedule,
    /// Initial positions.
    pub init: Init,
    /// Initial speeds.
    pub init_speed: InitSpeed,
    /// Seed of every random stream.
    pub seed: u64,
}

impl Config {
    /// The paper's "normal conditions": VDR, K = 300, vmax = 5, p0 = 0.5,
    /// p = 0.01, N = 40 (k = 0.1333, just below the critical density).
    pub fn normal_conditions() -> Self {
        Self {
            model: Model::Vdr,
            cells: 300,
            vehicles: 40,
            vmax: 5,
            p0: Schedule::constant(0.5),
            p: Schedule::constant(0.01),
            init: Init::Random,
            init_speed: InitSpeed::Zero,
            seed: 1,
        }
    }

    /// The p0 schedule the rules actually use (p for STCA models).
    pub fn effective_p0(&self) -> Schedule {
        if self.model.has_p0() { self.p0 } else { self.p }
    }

    /// Checks every parameter, with the first problem as a one-line reason.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.cells == 0 || self.cells > MAX_CELLS {
            return Err(ParamError::Cells(self.cells));
        }
        if self.vehicles > self.cells {
            return Err(ParamError::Vehicles {
                vehicles: self.vehicles,
                cells: self.cells,
            });
        }
        if self.vmax == 0 || self.vmax > MAX_VMAX {
            return Err(ParamError::Vmax(u64::from(self.vmax)));
        }
        self.p.validate("p")?;
        self.p0.validate("p0")?;
        Ok(())
    }

    /// The rule set of this configuration.
    pub fn rule(&self) -> Vdr {
        Vdr::new(
            self.vmax,
            self.effective_p0(),
            self.p,
            self.model.cruise_control(),
        )
    }

    /// A ring at step 0 in this configuration's initial condition.
    pub fn build(&self) -> Result<Ring<Vdr>, ParamError> {
        self.validate()?;
        let mut rng = scalar_stream(self.seed, INIT_STREAM);
        let (cells, n) = (self.cells as u32, self.vehicles as u32);
        let x = init::positions(self.init, cells, n, &mut rng);
        let v = init::speeds(self.init_speed, self.vmax, n, &mut rng);
        Ok(Ring::new(self.cells, x, v, self.rule(), self.seed)
            .expect("validated parameters give a valid initial state"))
    }
}
