//! The models of the traffic CA family and a complete run configuration.

use serde::{Deserialize, Serialize};

use crate::family::{Bjh, EmmerichRank, Fi, MAX_H, T2, T2Modified, Tasep, Toca};
use crate::init;
use crate::params::{
    Init, InitSpeed, MAX_CELLS, MAX_VMAX, OpenRoad, ParamError, Schedule, TrafficLight,
};
use crate::ring::Ring;
use crate::rng::{INIT_STREAM, scalar_stream};
use crate::rule::{RuleSet, Scheme, Vdr};

/// The models. The VDR family (`Vdr`, `Stca`, `StcaCc`, `VdrCc`) runs on
/// the [`Vdr`] rule set and differs only in parameters; every other model
/// has its own rule set in [`crate::family`].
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
    /// Fukui-Ishibashi ([`Fi`]); p = 0 is deterministic FI.
    Fi,
    /// Takayasu-Takayasu, original ([`T2`]).
    T2,
    /// Takayasu-Takayasu, modified ([`T2Modified`]).
    T2Modified,
    /// The time-oriented CA ([`Toca`]).
    Toca,
    /// Benjamin-Johnson-Hui slow-to-start ([`Bjh`]).
    Bjh,
    /// TASEP, random-sequential update ([`Tasep`]).
    Tasep,
    /// Emmerich-Rank, sequential update ([`EmmerichRank`]).
    EmmerichRank,
}

impl Model {
    /// The name used on the command line and in recordings.
    pub fn name(self) -> &'static str {
        match self {
            Self::Vdr => "vdr",
            Self::Stca => "stca",
            Self::StcaCc => "stca-cc",
            Self::VdrCc => "vdr-cc",
            Self::Fi => "fi",
            Self::T2 => "t2",
            Self::T2Modified => "t2-modified",
            Self::Toca => "toca",
            Self::Bjh => "bjh",
            Self::Tasep => "tasep",
            Self::EmmerichRank => "emmerich-rank",
        }
    }

    /// Every model, VDR family first.
    pub const ALL: [Model; 11] = [
        Self::Vdr,
        Self::Stca,
        Self::StcaCc,
        Self::VdrCc,
        Self::Fi,
        Self::T2,
        Self::T2Modified,
        Self::Toca,
        Self::Bjh,
        Self::Tasep,
        Self::EmmerichRank,
    ];

    /// Whether the model runs on the [`Vdr`] rule set (and so through
    /// [`Config::build`]).
    pub fn is_vdr_family(self) -> bool {
        matches!(self, Self::Vdr | Self::Stca | Self::StcaCc | Self::VdrCc)
    }

    /// Whether the model uses the slowdown probability p.
    pub fn has_p(self) -> bool {
        !matches!(self, Self::T2 | Self::Toca | Self::Tasep)
    }

    /// Whether the model uses the slow-to-start probability p_s.
    pub fn has_ps(self) -> bool {
        matches!(self, Self::T2Modified | Self::Bjh)
    }

    /// Whether the model uses TOCA's p_ac, p_dc and H.
    pub fn has_headway(self) -> bool {
        matches!(self, Self::Toca)
    }

    /// The update scheme the model runs under.
    pub fn scheme(self) -> Scheme {
        match self {
            Self::Tasep => Scheme::RandomSequential,
            Self::EmmerichRank => Scheme::Sequential,
            _ => Scheme::Parallel,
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
    /// Parameters beyond the VDR family's (p_s, p_ac, p_dc, H). Absent in
    /// configurations written before they existed, hence the default, which
    /// leaves every VDR-family trajectory unchanged.
    #[serde(default)]
    pub extra: ExtraParams,
}

/// The parameters beyond the VDR family's: those of the other models, and
/// the road (open boundaries, traffic light). A model reads only its own
/// ([`Model::has_ps`], [`Model::has_headway`]); new fields get defaults, so
/// `..ExtraParams::default()` keeps struct literals valid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExtraParams {
    /// Slow-to-start probability p_s (T2 modified, BJH).
    pub ps: f64,
    /// TOCA's acceleration probability p_ac.
    pub pac: f64,
    /// TOCA's deceleration probability p_dc.
    pub pdc: f64,
    /// TOCA's time headway H, in steps.
    pub h: f64,
    /// An open road instead of the ring.
    pub open: Option<OpenRoad>,
    /// A traffic light.
    pub light: Option<TrafficLight>,
}

impl Default for ExtraParams {
    /// p_s = 0.5; TOCA's typical p_ac = p_dc = 0.9, H = 1.12.
    fn default() -> Self {
        Self {
            ps: 0.5,
            pac: 0.9,
            pdc: 0.9,
            h: 1.12,
            open: None,
            light: None,
        }
    }
}

/// Something done with a ring of whichever rule set a [`Config`] selects:
/// the way to run every model through one generic function, since each
/// model has its own `Ring<R>` type.
pub trait RingVisitor {
    /// What the visit returns.
    type Output;
    /// Called once with the freshly built ring at step 0.
    fn visit<R: RuleSet>(self, ring: Ring<R>) -> Self::Output;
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
            extra: ExtraParams::default(),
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
        let e = &self.extra;
        Schedule::constant(e.ps).validate("ps")?;
        Schedule::constant(e.pac).validate("pac")?;
        Schedule::constant(e.pdc).validate("pdc")?;
        if !(0.0..=MAX_H).contains(&e.h) {
            return Err(ParamError::Headway(e.h));
        }
        if let Some(road) = e.open {
            Schedule::constant(road.alpha).validate("alpha")?;
            Schedule::constant(road.beta).validate("beta")?;
        }
        if let Some(l) = e.light
            && (u64::from(l.cell) >= self.cells
                || l.green == 0
                || l.red == 0
                // The cycle length must be a u64, or `is_red` divides by
                // a wrapped sum.
                || l.green.checked_add(l.red).is_none())
        {
            return Err(ParamError::Light {
                light: format!("{}:{}:{}", l.cell, l.green, l.red),
                cells: self.cells,
            });
        }
        Ok(())
    }

    /// The rule set of a VDR-family configuration.
    pub fn rule(&self) -> Vdr {
        Vdr::new(
            self.vmax,
            self.effective_p0(),
            self.p,
            self.model.cruise_control(),
        )
    }

    /// A ring (or open road) of a VDR-family model at step 0 in this
    /// configuration's initial condition; other models go through
    /// [`Config::with_ring`].
    pub fn build(&self) -> Result<Ring<Vdr>, ParamError> {
        if !self.model.is_vdr_family() {
            return Err(ParamError::NotVdr(self.model.name()));
        }
        self.validate()?;
        Ok(self.ring(self.rule()))
    }

    /// Builds the ring of any model and hands it to `visitor`.
    pub fn with_ring<V: RingVisitor>(&self, visitor: V) -> Result<V::Output, ParamError> {
        self.validate()?;
        let (vmax, p, e) = (self.vmax, self.p, self.extra);
        Ok(match self.model {
            Model::Vdr | Model::Stca | Model::StcaCc | Model::VdrCc => {
                visitor.visit(self.ring(self.rule()))
            }
            Model::Fi => visitor.visit(self.ring(Fi::new(vmax, p))),
            Model::T2 => visitor.visit(self.ring(T2::new(vmax))),
            Model::T2Modified => visitor.visit(self.ring(T2Modified::new(vmax, e.ps, p))),
            Model::Toca => visitor.visit(self.ring(Toca::new(vmax, e.h, e.pac, e.pdc))),
            Model::Bjh => visitor.visit(self.ring(Bjh::new(vmax, e.ps, p))),
            Model::Tasep => visitor.visit(self.ring(Tasep::new(vmax))),
            Model::EmmerichRank => visitor.visit(self.ring(EmmerichRank::new(vmax, p))),
        })
    }

    /// The ring at step 0 with `rule`; the configuration is validated.
    fn ring<R: RuleSet>(&self, rule: R) -> Ring<R> {
        let mut rng = scalar_stream(self.seed, INIT_STREAM);
        let (cells, n) = (self.cells as u32, self.vehicles as u32);
        let x = init::positions(self.init, cells, n, &mut rng);
        let v = init::speeds(self.init_speed, self.vmax, n, &mut rng);
        let mut ring = Ring::new(self.cells, x, v, rule, self.seed)
            .expect("validated parameters give a valid initial state");
        if let Some(road) = self.extra.open {
            ring.set_open(road).expect("set_open accepts every scheme");
        }
        if let Some(light) = self.extra.light {
            ring.set_light(light);
        }
        ring
    }
}
