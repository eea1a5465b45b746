//! The catalogue of models and parameters: the one place that says which
//! models exist, what they are called, which update scheme and rule set
//! each runs on, which parameters each takes, their ranges and defaults,
//! and how a value is checked.
//!
//! Everything else (the command line, spec files, the checker, the
//! analyser) reads this table instead of keeping its own list. Adding a
//! model means writing its rule set (a [`RuleSet`] that also implements
//! [`FromConfig`]) in a file of its own and adding one entry to the
//! `catalogue!` invocation below; the [`Model`] enum, its names, aliases
//! and serde form, [`Model::ALL`], the parameter table and the dispatch of
//! [`crate::Config::with_ring`] all come from that entry.
//!
//! Errors are structured ([`ParamError`]): they name a [`Param`] by its
//! catalogue name, never a command-line flag, so a front end can say which
//! of its own inputs gave the value.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::family::{
    Bjh, BrakeLight, EmmerichRank, Fi, Hs, Kkw, MAX_H, T2, T2Modified, Tasep, Toca,
};
use crate::model::{Config, ExtraParams};
use crate::multilane::MAX_ROAD_LANES;
use crate::params::{MAX_CELLS, MAX_VMAX, Schedule, TrafficLight};
use crate::rule::{RuleSet, Scheme, Vdr};

/// A rule set the catalogue can build from a configuration: the one thing
/// a model's file adds beyond its [`RuleSet`].
pub trait FromConfig: RuleSet {
    /// The rule set of a validated `config` whose model runs on it.
    fn from_config(config: &Config) -> Self;
}

/// Declares [`Param`] from one list of its variants, each with its
/// catalogue name, and [`Param::ALL`] and [`Param::name`] from the same
/// list, so that the three cannot disagree.
macro_rules! params {
    ($($(#[doc = $doc:literal])* $variant:ident => $name:literal,)*) => {
        /// A parameter of a run, by its catalogue name ([`Param::name`]).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Param {
            $($(#[doc = $doc])* $variant,)*
        }

        impl Param {
            /// Every parameter.
            pub const ALL: [Param; [$($name),*].len()] = [$(Self::$variant),*];

            /// The catalogue name: the field name in [`Config`] and spec files.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)*
                }
            }
        }
    };
}

params! {
    /// The model itself.
    Model => "model",
    /// Ring (or road) size K in cells.
    Cells => "cells",
    /// Vehicle count N.
    Vehicles => "vehicles",
    /// Global density k = N / K.
    Density => "density",
    /// Maximum speed vmax in cells per step.
    Vmax => "vmax",
    /// Slowdown probability p.
    P => "p",
    /// Slow-to-start probability p0 of stopped vehicles (VDR).
    P0 => "p0",
    /// Slow-to-start probability p_s (T2 modified, BJH).
    Ps => "ps",
    /// TOCA's acceleration probability p_ac.
    Pac => "pac",
    /// TOCA's deceleration probability p_dc.
    Pdc => "pdc",
    /// TOCA's time headway H, in steps.
    H => "h",
    /// The open road's entry probability alpha.
    Alpha => "alpha",
    /// The open road's exit probability beta.
    Beta => "beta",
    /// The traffic light (cell, green and red steps).
    Light => "light",
    /// Vehicle length L in cells (every model).
    Length => "length",
    /// Road lanes side by side (every parallel-update model, on a ring).
    RoadLanes => "road_lanes",
    /// The lane-change rules (none, symmetric, asymmetric).
    LaneChange => "lane_change",
    /// `ℓ - v`, the look-ahead of the lane-change incentive (`ℓ = v + 1`).
    EllPlus => "ell_plus",
    /// `ℓ_o,back`, the look-back of the lane-change safety criterion.
    EllOBack => "ell_o_back",
    /// `p_change`, the probability of a lane change that meets the criteria.
    PChange => "p_change",
    /// The brake-light model's deceleration probability p_b behind a
    /// leader whose brake light is on.
    Pb => "pb",
    /// The brake-light model's interaction horizon h, in steps.
    Horizon => "horizon",
    /// The brake-light model's security gap, in cells.
    SecurityGap => "security_gap",
}

/// Longest vehicle, in cells: keeps every unwrapped position the engine
/// forms (a position plus a gap cap plus L) well within 32 bits.
pub const MAX_LENGTH: u64 = 1024;

/// Longest interaction horizon h of the brake-light model, in steps: keeps
/// its gap cap vmax min(vmax, h) + 1 within 17 bits.
pub const MAX_HORIZON: u64 = 255;

/// Largest security gap of the brake-light model, in cells: a gap beyond
/// any anticipated speed (at most vmax) takes away all anticipation, as
/// 255 does. The smallest is 1: a leader may still lose one cell/s to the
/// noise, so without a security gap its follower could run into it.
pub const MAX_SECURITY_GAP: u64 = 255;

impl Param {
    /// The model-specific parameters: those a model may or may not take
    /// ([`ModelInfo::params`]). The others apply to every model.
    pub const OWN: [Param; 9] = [
        Self::P,
        Self::P0,
        Self::Ps,
        Self::Pac,
        Self::Pdc,
        Self::H,
        Self::Pb,
        Self::Horizon,
        Self::SecurityGap,
    ];

    /// The range of a parameter whose range does not depend on others:
    /// every one but [`Param::Vehicles`] and [`Param::Light`] (bounded by
    /// K) and [`Param::Model`].
    pub fn range(self) -> Option<Range> {
        let unit = Range::Real { min: 0.0, max: 1.0 };
        let whole = |min, max| Range::Whole { min, max };
        Some(match self {
            Self::Cells => whole(1, MAX_CELLS),
            Self::Vmax => whole(1, u64::from(MAX_VMAX)),
            Self::Density | Self::P | Self::P0 | Self::Ps | Self::Pac | Self::Pdc | Self::Pb => {
                unit
            }
            Self::Alpha | Self::Beta => unit,
            Self::H => Range::Real {
                min: 0.0,
                max: MAX_H,
            },
            Self::Length => whole(1, MAX_LENGTH),
            Self::RoadLanes => whole(1, u64::from(MAX_ROAD_LANES)),
            Self::PChange => unit,
            // A look-ahead or look-back beyond any ring is the same as K.
            Self::EllPlus | Self::EllOBack => whole(0, MAX_CELLS),
            Self::Horizon => whole(1, MAX_HORIZON),
            Self::SecurityGap => whole(1, MAX_SECURITY_GAP),
            Self::Model | Self::Vehicles | Self::Light | Self::LaneChange => return None,
        })
    }

    /// The default of a real-valued parameter for `model`: what a run
    /// uses when the parameter is not given. A parameter the model does not
    /// take still has a value in [`Config`], the one listed here: p = 0,
    /// and p0 = p ([`Config::effective_p0`]), hence `None` for p0 then.
    pub fn default_for(self, model: Model) -> Option<f64> {
        let extra = ExtraParams::default();
        match self {
            // Helbing-Schreckenberg's published noise.
            Self::P if model == Model::Hs => Some(0.001),
            // Kerner-Klenov-Wolf's published probabilities of random
            // deceleration, moving and standing.
            Self::P if model == Model::Kkw => Some(0.04),
            Self::P0 if model == Model::Kkw => Some(0.425),
            // The brake-light model's published p_d (p) and p_0 (p0).
            Self::P if model == Model::BrakeLight => Some(0.1),
            Self::P0 if model == Model::BrakeLight => Some(0.5),
            Self::Pb => Some(extra.pb),
            Self::P if model.takes(Self::P) => Some(0.01),
            Self::P => Some(0.0),
            Self::P0 if model.takes(Self::P0) => Some(0.5),
            Self::P0 => None,
            Self::Ps => Some(extra.ps),
            Self::Pac => Some(extra.pac),
            Self::Pdc => Some(extra.pdc),
            Self::H => Some(extra.h),
            _ => None,
        }
    }

    /// The default of a whole-valued parameter for `model` when the user
    /// gives none: vmax and L are 5 and 1 for every model but the
    /// brake-light one, whose published lattice is vmax = 20 on cells of
    /// 1.5 m with vehicles 5 cells long; its h and security gap are 6 and 7.
    pub fn default_whole_for(self, model: Model) -> Option<u64> {
        let extra = ExtraParams::default();
        let brake_light = model == Model::BrakeLight;
        match self {
            Self::Vmax => Some(if brake_light { 20 } else { 5 }),
            Self::Length => Some(if brake_light { 5 } else { 1 }),
            Self::Horizon => Some(u64::from(extra.horizon)),
            Self::SecurityGap => Some(u64::from(extra.security_gap)),
            _ => None,
        }
    }

    /// `value` if it lies in this parameter's [`Param::range`] (NaN never
    /// does), else the error.
    pub fn check_real(self, value: f64) -> Result<f64, ParamError> {
        match self.range() {
            Some(range @ Range::Real { min, max }) if !(min..=max).contains(&value) => {
                Err(ParamError {
                    param: self,
                    value: Value::Real(value),
                    range,
                })
            }
            _ => Ok(value),
        }
    }

    /// `value` if it lies in this parameter's [`Param::range`], else the error.
    pub fn check_whole(self, value: u64) -> Result<u64, ParamError> {
        match self.range() {
            Some(range @ Range::Whole { min, max }) if !(min..=max).contains(&value) => {
                Err(ParamError {
                    param: self,
                    value: Value::Whole(value),
                    range,
                })
            }
            _ => Ok(value),
        }
    }

    /// A vehicle length `value` within its range such that `vehicles`
    /// vehicles of that length fit in `cells` cells (L N <= K), else the
    /// error, with the largest length that fits as the range's end.
    pub fn check_length(self, value: u64, cells: u64, vehicles: u64) -> Result<u64, ParamError> {
        self.check_whole(value)?;
        let fits = cells
            .checked_div(vehicles)
            .unwrap_or(MAX_LENGTH)
            .min(MAX_LENGTH);
        if value > fits {
            return Err(ParamError {
                param: self,
                value: Value::Whole(value),
                range: Range::Whole { min: 1, max: fits },
            });
        }
        Ok(value)
    }

    /// Checks every value of `schedule` against this parameter's range and
    /// that a ramp ends after it starts.
    pub fn check_schedule(self, schedule: Schedule) -> Result<Schedule, ParamError> {
        match schedule {
            Schedule::Constant { value } => {
                self.check_real(value)?;
            }
            Schedule::Ramp {
                from,
                to,
                start,
                end,
            } => {
                self.check_real(from)?;
                self.check_real(to)?;
                if end <= start {
                    return Err(ParamError {
                        param: self,
                        value: Value::Steps { start, end },
                        range: Range::RampOrder,
                    });
                }
            }
        }
        Ok(schedule)
    }
}

impl fmt::Display for Param {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a parameter's value must be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// A real number within `[min, max]`.
    Real {
        /// Smallest value.
        min: f64,
        /// Largest value.
        max: f64,
    },
    /// A whole number within `[min, max]`.
    Whole {
        /// Smallest value.
        min: u64,
        /// Largest value.
        max: u64,
    },
    /// A ramp that ends after it starts.
    RampOrder,
    /// A light on the road (cell below `cells`), with green and red phases
    /// of at least one step and a cycle that fits in 64 bits.
    Light {
        /// Ring size K.
        cells: u64,
    },
    /// A model of the VDR family (one that runs on the [`Vdr`] rule set).
    VdrFamily,
    /// Not given at all: the model does not take the parameter.
    NotTaken {
        /// The model.
        model: Model,
    },
    /// One road lane: what more need is not supported yet.
    OneRoadLane {
        /// What is given that needs a single road lane.
        with: &'static str,
    },
}

/// A rejected value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A real number (also one value of a schedule).
    Real(f64),
    /// A whole number.
    Whole(u64),
    /// The steps of a ramp.
    Steps {
        /// First step.
        start: u64,
        /// Last step.
        end: u64,
    },
    /// A traffic light.
    Light(TrafficLight),
    /// A model.
    Model(Model),
    /// A value given for a parameter the model does not take.
    Given,
}

/// A parameter whose value is outside its range: which parameter, the
/// value, and what it must be. Its message names the parameter by its
/// catalogue name; [`ParamError::message`] puts another subject (a flag,
/// a field of a file) in its place.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{}", self.message(self.param.name()))]
pub struct ParamError {
    /// The parameter.
    pub param: Param,
    /// The rejected value.
    pub value: Value,
    /// What the value must be.
    pub range: Range,
}

impl ParamError {
    /// The one-line reason with `subject` naming the parameter, e.g.
    /// `"p must be within [0, 1], got 2"` for the subject `p`.
    pub fn message(&self, subject: &str) -> String {
        let value = match self.value {
            Value::Real(v) => v.to_string(),
            Value::Whole(v) => v.to_string(),
            Value::Steps { start, end } => format!("steps {start}..{end}"),
            Value::Light(l) => format!("{}:{}:{}", l.cell, l.green, l.red),
            Value::Model(m) => m.name().to_string(),
            Value::Given => String::new(),
        };
        match self.range {
            Range::Real { min, max } => {
                format!("{subject} must be within [{min}, {max}], got {value}")
            }
            Range::Whole { min, max } if self.param == Param::Vehicles => format!(
                "{subject} must be within [{min}, {max}] (one vehicle per cell at most), got {value}"
            ),
            Range::Whole { min, max } if self.param == Param::Length => format!(
                "{subject} must be within [{min}, {max}] (N vehicles of L cells need L N <= K cells), got {value}"
            ),
            Range::Whole { min, max } => {
                format!("{subject} must be within [{min}, {max}], got {value}")
            }
            Range::RampOrder => {
                format!("{subject}: the ramp must end after it starts, got {value}")
            }
            Range::Light { cells } => format!(
                "{subject} must have its cell below {cells}, green and red phases of at least one step and a cycle below 2^64, got cell:green:red {value}"
            ),
            Range::VdrFamily => format!(
                "{subject} {value} does not run on the VDR rule set (only the VDR family: {})",
                vdr_family_names().join(", ")
            ),
            Range::NotTaken { model } => {
                format!("{subject} does not apply to model {}", model.name())
            }
            Range::OneRoadLane { with } => {
                format!("{subject} must be 1 {with} (not supported yet), got {value}")
            }
        }
    }
}

/// The names of the VDR family, in catalogue order.
pub fn vdr_family_names() -> Vec<&'static str> {
    CATALOGUE
        .iter()
        .filter(|m| m.vdr_family)
        .map(|m| m.name)
        .collect()
}

/// One model of the catalogue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelInfo {
    /// The model.
    pub model: Model,
    /// Its name on the command line, in spec files and recordings.
    pub name: &'static str,
    /// Other names accepted for it (never written).
    pub aliases: &'static [&'static str],
    /// One line on the rules, for help texts.
    pub help: &'static str,
    /// The update scheme, from its rule set ([`RuleSet::SCHEME`]).
    pub scheme: Scheme,
    /// The model-specific parameters it takes (a subset of [`Param::OWN`]);
    /// K, N, vmax, the road and the light apply to every model.
    pub params: &'static [Param],
    /// Whether the rule set skips the noise at vmax with a free road.
    pub cruise_control: bool,
    /// Whether it runs on the [`Vdr`] rule set (and so has a p0, its own
    /// or p).
    pub vdr_family: bool,
}

/// Builds the catalogue from one entry per model: the [`Model`] enum (its
/// serde names are the catalogue names, aliases included), [`CATALOGUE`],
/// [`Model::ALL`] and the dispatch from a configuration to its rule set.
macro_rules! catalogue {
    ($(
        $(#[$doc:meta])*
        $variant:ident {
            name: $name:literal,
            aliases: [$($alias:literal),* $(,)?],
            help: $help:literal,
            params: [$($param:ident),* $(,)?],
            cruise_control: $cc:literal,
            rule: $rule:ident $(,)?
        }
    ),* $(,)?) => {
        /// The models, one per [`CATALOGUE`] entry, in its order (VDR
        /// family first).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum Model {
            $(
                $(#[$doc])*
                #[serde(rename = $name $(, alias = $alias)*)]
                $variant,
            )*
        }

        /// Every model, one entry each, in [`Model`] order.
        pub static CATALOGUE: [ModelInfo; Model::COUNT] = [$(
            ModelInfo {
                model: Model::$variant,
                name: $name,
                aliases: &[$($alias),*],
                help: $help,
                scheme: <$rule as RuleSet>::SCHEME,
                params: &[$(Param::$param),*],
                cruise_control: $cc,
                vdr_family: rule_is_vdr(stringify!($rule)),
            },
        )*];

        impl Model {
            /// How many models there are.
            pub const COUNT: usize = [$(stringify!($variant)),*].len();

            /// Every model, VDR family first.
            pub const ALL: [Model; Model::COUNT] = [$(Model::$variant),*];
        }

        /// Hands `visitor` the ring of `config`'s model at step 0.
        pub(crate) fn visit_ring<V: crate::model::RingVisitor>(
            config: &Config,
            visitor: V,
        ) -> V::Output {
            match config.model {
                $(Model::$variant => visitor.visit(config.ring(<$rule as FromConfig>::from_config(config))),)*
            }
        }
    };
}

/// Whether a catalogue entry's rule set is the VDR one (a `const fn`, so
/// the table stays a static).
const fn rule_is_vdr(rule: &str) -> bool {
    let (a, b) = (rule.as_bytes(), b"Vdr");
    a.len() == b.len() && a[0] == b[0] && a[1] == b[1] && a[2] == b[2]
}

catalogue! {
    /// Velocity dependent randomization: p0 for stopped vehicles, p otherwise.
    Vdr {
        name: "vdr",
        aliases: [],
        help: "Velocity dependent randomization (the paper's VDR-TCA): p0 when stopped, p otherwise",
        params: [P, P0],
        cruise_control: false,
        rule: Vdr,
    },
    /// Nagel-Schreckenberg stochastic TCA: p0 = p.
    Stca {
        name: "stca",
        aliases: ["nagel-schreckenberg"],
        help: "Nagel-Schreckenberg stochastic TCA: one slowdown probability p",
        params: [P],
        cruise_control: false,
        rule: Vdr,
    },
    /// STCA with cruise control.
    StcaCc {
        name: "stca-cc",
        aliases: [],
        help: "STCA with cruise control: at vmax with a gap of at least vmax, no noise",
        params: [P],
        cruise_control: true,
        rule: Vdr,
    },
    /// VDR with cruise control.
    VdrCc {
        name: "vdr-cc",
        aliases: [],
        help: "VDR with cruise control",
        params: [P, P0],
        cruise_control: true,
        rule: Vdr,
    },
    /// Fukui-Ishibashi ([`Fi`]); p = 0 is deterministic FI.
    Fi {
        name: "fi",
        aliases: ["fukui-ishibashi"],
        help: "Fukui-Ishibashi: v = min(vmax, g); at vmax, slow by one with probability p (--p 0: deterministic)",
        params: [P],
        cruise_control: false,
        rule: Fi,
    },
    /// Takayasu-Takayasu, original ([`T2`]).
    T2 {
        name: "t2",
        aliases: [],
        help: "Takayasu-Takayasu, original: v = min(v, g); a stopped vehicle starts only with g >= 2. No noise",
        params: [],
        cruise_control: false,
        rule: T2,
    },
    /// Takayasu-Takayasu, modified ([`T2Modified`]).
    T2Modified {
        name: "t2-modified",
        aliases: [],
        help: "Takayasu-Takayasu, modified: stopped with g = 1 starts with probability 1 - ps; otherwise STCA",
        params: [P, Ps],
        cruise_control: false,
        rule: T2Modified,
    },
    /// The time-oriented CA ([`Toca`]).
    Toca {
        name: "toca",
        aliases: ["time-oriented"],
        help: "Time-oriented CA: speed up with pac if g > v H, slow down with pdc if g < v H",
        params: [Pac, Pdc, H],
        cruise_control: false,
        rule: Toca,
    },
    /// Benjamin-Johnson-Hui slow-to-start ([`Bjh`]).
    Bjh {
        name: "bjh",
        aliases: ["benjamin-johnson-hui"],
        help: "Benjamin-Johnson-Hui: a stopped vehicle that could start waits with probability ps; then STCA",
        params: [P, Ps],
        cruise_control: false,
        rule: Bjh,
    },
    /// TASEP, random-sequential update ([`Tasep`]).
    Tasep {
        name: "tasep",
        aliases: [],
        help: "TASEP, random-sequential update: N random picks per step, each v = min(v + 1, g, vmax) and moves",
        params: [],
        cruise_control: false,
        rule: Tasep,
    },
    /// Emmerich-Rank, sequential update ([`EmmerichRank`]).
    EmmerichRank {
        name: "emmerich-rank",
        aliases: ["emmerich"],
        help: "Emmerich-Rank, sequential update from the largest gap upstream, speed table for g <= 10, noise p",
        params: [P],
        cruise_control: false,
        rule: EmmerichRank,
    },
    /// Helbing-Schreckenberg, optimal-velocity relaxation ([`Hs`]).
    Hs {
        name: "hs",
        aliases: ["helbing-schreckenberg"],
        help: "Helbing-Schreckenberg: v += floor((V(g) - v) / 1.3) with the published V table (up to 15), v <= g, noise p [default: 0.001]; the paper's lattice: --vmax 15 --length 2 (2.5 m cells)",
        params: [P],
        cruise_control: false,
        rule: Hs,
    },
    /// Kerner-Klenov-Wolf, with a synchronization distance ([`Kkw`]).
    Kkw {
        name: "kkw",
        aliases: ["kerner-klenov-wolf"],
        help: "Kerner-Klenov-Wolf, linear synchronization distance: within g <= 2.55 v adapt to the leader's speed (v + sgn(v_l - v)), else v + 1; v <= min(vmax, g); then one draw: -1 with p (p0 when stopped), +1 with 0.2 below v = 28 (0.052 from 28 on). Published: --vmax 60 --length 15 (0.5 m cells), p 0.04, p0 0.425",
        params: [P, P0],
        cruise_control: false,
        rule: Kkw,
    },
    /// The brake-light model of Knospe et al. ([`BrakeLight`]).
    BrakeLight {
        name: "brake-light",
        aliases: ["knospe"],
        help: "Brake-light model (Knospe et al. 2000): brake lights, anticipation of the leader's speed, time-headway horizon; p = p_d, p0 = p_0, pb = p_b. Published: vmax 20, --length 5 (1.5 m cells), p_b 0.94, p_0 0.5, p_d 0.1, h 6, security gap 7 (the defaults)",
        params: [P, P0, Pb, Horizon, SecurityGap],
        cruise_control: false,
        rule: BrakeLight,
    },
}

impl Model {
    /// Its catalogue entry.
    pub fn info(self) -> &'static ModelInfo {
        &CATALOGUE[self as usize]
    }

    /// The model called `name` (its name or an alias).
    pub fn from_name(name: &str) -> Option<Model> {
        CATALOGUE
            .iter()
            .find(|m| m.name == name || m.aliases.contains(&name))
            .map(|m| m.model)
    }

    /// The name used on the command line and in recordings.
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// Whether the model takes the model-specific parameter `param`;
    /// every model takes the others.
    pub fn takes(self, param: Param) -> bool {
        !Param::OWN.contains(&param) || self.info().params.contains(&param)
    }

    /// Whether the model runs on the [`Vdr`] rule set (and so through
    /// [`Config::build`]).
    pub fn is_vdr_family(self) -> bool {
        self.info().vdr_family
    }

    /// Whether the model uses the slowdown probability p.
    pub fn has_p(self) -> bool {
        self.takes(Param::P)
    }

    /// Whether the model uses the slow-to-start probability p_s.
    pub fn has_ps(self) -> bool {
        self.takes(Param::Ps)
    }

    /// Whether the model uses TOCA's p_ac, p_dc and H.
    pub fn has_headway(self) -> bool {
        self.takes(Param::H)
    }

    /// The update scheme the model runs under.
    pub fn scheme(self) -> Scheme {
        self.info().scheme
    }

    /// Whether the model has its own slow-to-start probability p0.
    pub fn has_p0(self) -> bool {
        self.takes(Param::P0)
    }

    /// Whether the model uses cruise control.
    pub fn cruise_control(self) -> bool {
        self.info().cruise_control
    }

    /// The model's own parameters from those given, checked: each given
    /// one must be taken by the model ([`Range::NotTaken`] otherwise) and
    /// lie in its range; the others take their defaults
    /// ([`Param::default_for`]). The result is what [`Config`] holds.
    pub fn resolve(self, given: &Given) -> Result<Resolved, ParamError> {
        let taken = |param: Param, is_given: bool| {
            if is_given && !self.takes(param) {
                Err(ParamError {
                    param,
                    value: Value::Given,
                    range: Range::NotTaken { model: self },
                })
            } else {
                Ok(())
            }
        };
        taken(Param::P0, given.p0.is_some())?;
        taken(Param::P, given.p.is_some())?;
        taken(Param::Ps, given.ps.is_some())?;
        taken(Param::Pac, given.pac.is_some())?;
        taken(Param::Pdc, given.pdc.is_some())?;
        taken(Param::H, given.h.is_some())?;
        taken(Param::Pb, given.pb.is_some())?;
        taken(Param::Horizon, given.horizon.is_some())?;
        taken(Param::SecurityGap, given.security_gap.is_some())?;
        let default = |param: Param| param.default_for(self).unwrap_or(0.0);
        let real = |param: Param, value: Option<f64>| match value {
            Some(v) => param.check_real(v),
            None => Ok(default(param)),
        };
        let p = match given.p {
            Some(s) => Param::P.check_schedule(s)?,
            None => Schedule::constant(default(Param::P)),
        };
        let ps = real(Param::Ps, given.ps)?;
        let pac = real(Param::Pac, given.pac)?;
        let pdc = real(Param::Pdc, given.pdc)?;
        let h = real(Param::H, given.h)?;
        let pb = real(Param::Pb, given.pb)?;
        let whole = |param: Param, value: Option<u64>| match value {
            // Within the range, which is within u32.
            Some(v) => param.check_whole(v).map(|v| v as u32),
            None => Ok(param.default_whole_for(self).unwrap_or(0) as u32),
        };
        let horizon = whole(Param::Horizon, given.horizon)?;
        let security_gap = whole(Param::SecurityGap, given.security_gap)?;
        let p0 = match given.p0 {
            Some(s) => Param::P0.check_schedule(s)?,
            None => match Param::P0.default_for(self) {
                Some(v) => Schedule::constant(v),
                None => p,
            },
        };
        Ok(Resolved {
            p0,
            p,
            extra: ExtraParams {
                ps,
                pac,
                pdc,
                h,
                pb,
                horizon,
                security_gap,
                ..ExtraParams::default()
            },
        })
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A model's own parameters as given by the user; `None` means not given,
/// so the default applies. Absent is never a value in disguise (no NaN).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Given {
    /// Slowdown probability p.
    pub p: Option<Schedule>,
    /// Slow-to-start probability p0.
    pub p0: Option<Schedule>,
    /// p_s.
    pub ps: Option<f64>,
    /// p_ac.
    pub pac: Option<f64>,
    /// p_dc.
    pub pdc: Option<f64>,
    /// H.
    pub h: Option<f64>,
    /// The brake-light model's p_b.
    pub pb: Option<f64>,
    /// The brake-light model's interaction horizon h, in steps.
    pub horizon: Option<u64>,
    /// The brake-light model's security gap, in cells.
    pub security_gap: Option<u64>,
}

/// A model's own parameters, checked and defaulted by [`Model::resolve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolved {
    /// The p0 schedule (p's for models without their own p0).
    pub p0: Schedule,
    /// The p schedule (constant 0 for models without p).
    pub p: Schedule,
    /// p_s, p_ac, p_dc, H, p_b, h, the security gap; no open road, no
    /// light.
    pub extra: ExtraParams,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{Init, InitSpeed, OpenRoad};

    #[test]
    fn every_name_and_alias_resolves_to_its_model_and_none_is_shared() {
        let mut seen = std::collections::BTreeSet::new();
        for (i, info) in CATALOGUE.iter().enumerate() {
            assert_eq!(info.model as usize, i, "table order is enum order");
            assert_eq!(Model::ALL[i], info.model);
            assert_eq!(info.model.info(), info);
            for name in std::iter::once(&info.name).chain(info.aliases) {
                assert!(seen.insert(*name), "{name} names two models");
                assert_eq!(Model::from_name(name), Some(info.model), "{name}");
            }
        }
        assert_eq!(Model::from_name("VDR"), None);
        assert_eq!(Model::from_name("nope"), None);
    }

    /// The table as it was written out by hand before the catalogue, so
    /// a slip in an entry changes no model.
    #[test]
    fn applicability_schemes_and_names_are_those_of_the_models() {
        use Model::*;
        let names = [
            "vdr",
            "stca",
            "stca-cc",
            "vdr-cc",
            "fi",
            "t2",
            "t2-modified",
            "toca",
            "bjh",
            "tasep",
            "emmerich-rank",
            "hs",
            "kkw",
            "brake-light",
        ];
        for (m, name) in Model::ALL.into_iter().zip(names) {
            assert_eq!(m.name(), name);
            assert_eq!(m.has_p(), !matches!(m, T2 | Toca | Tasep), "{m}");
            assert_eq!(
                m.has_p0(),
                matches!(m, Vdr | VdrCc | Kkw | BrakeLight),
                "{m}"
            );
            for own in [Param::Pb, Param::Horizon, Param::SecurityGap] {
                assert_eq!(m.takes(own), m == BrakeLight, "{m} {own}");
            }
            assert_eq!(m.has_ps(), matches!(m, T2Modified | Bjh), "{m}");
            assert_eq!(m.has_headway(), matches!(m, Toca), "{m}");
            assert_eq!(m.takes(Param::Pac), m.has_headway(), "{m}");
            assert_eq!(m.takes(Param::Pdc), m.has_headway(), "{m}");
            assert_eq!(m.cruise_control(), matches!(m, StcaCc | VdrCc), "{m}");
            assert_eq!(
                m.is_vdr_family(),
                matches!(m, Vdr | Stca | StcaCc | VdrCc),
                "{m}"
            );
            let scheme = match m {
                Tasep => Scheme::RandomSequential,
                EmmerichRank => Scheme::Sequential,
                _ => Scheme::Parallel,
            };
            assert_eq!(m.scheme(), scheme, "{m}");
            for p in [Param::Cells, Param::Vehicles, Param::Vmax, Param::Alpha] {
                assert!(m.takes(p), "{m} {p}");
            }
        }
        assert_eq!(vdr_family_names(), ["vdr", "stca", "stca-cc", "vdr-cc"]);
    }

    #[test]
    fn defaults_are_those_runs_have_always_had() {
        for m in Model::ALL {
            let r = m.resolve(&Given::default()).unwrap();
            let p = match m {
                Model::Hs => 0.001,
                Model::Kkw => 0.04,
                Model::BrakeLight => 0.1,
                _ if m.has_p() => 0.01,
                _ => 0.0,
            };
            assert_eq!(r.p, Schedule::constant(p), "{m}");
            let p0 = match m {
                Model::Kkw => 0.425,
                _ if m.has_p0() => 0.5,
                _ => p,
            };
            assert_eq!(r.p0, Schedule::constant(p0), "{m}");
            let e = r.extra;
            assert_eq!((e.ps, e.pac, e.pdc, e.h), (0.5, 0.9, 0.9, 1.12), "{m}");
            assert_eq!((e.pb, e.horizon, e.security_gap), (0.94, 6, 7), "{m}");
            let lattice = (
                Param::Vmax.default_whole_for(m),
                Param::Length.default_whole_for(m),
            );
            let published = if m == Model::BrakeLight {
                (20, 5)
            } else {
                (5, 1)
            };
            assert_eq!(lattice, (Some(published.0), Some(published.1)), "{m}");
            assert_eq!((e.open, e.light), (None, None));
        }
        let c = Config::normal_conditions();
        assert_eq!(c.model, Model::Vdr);
        assert_eq!((c.cells, c.vehicles, c.vmax), (300, 40, 5));
        assert_eq!(
            (c.p0, c.p),
            (Schedule::constant(0.5), Schedule::constant(0.01))
        );
        assert_eq!(
            (c.init, c.init_speed, c.seed),
            (Init::Random, InitSpeed::Zero, 1)
        );
    }

    #[test]
    fn every_range_is_enforced_with_its_parameter_value_and_range() {
        for param in Param::ALL {
            match param.range() {
                Some(range @ Range::Real { min, max }) => {
                    assert_eq!(param.check_real(min), Ok(min));
                    assert_eq!(param.check_real(max), Ok(max));
                    for bad in [min - 0.5, max + 0.5, f64::NAN, f64::INFINITY] {
                        let e = param.check_real(bad).unwrap_err();
                        assert_eq!((e.param, e.range), (param, range), "{param} {bad}");
                        assert!(matches!(e.value, Value::Real(v) if v.to_bits() == bad.to_bits()));
                    }
                    // Whole-number checks do not apply to a real range.
                    assert_eq!(param.check_whole(u64::MAX), Ok(u64::MAX));
                }
                Some(range @ Range::Whole { min, max }) => {
                    assert_eq!(param.check_whole(min), Ok(min));
                    assert_eq!(param.check_whole(max), Ok(max));
                    // A range from 0 has nothing below it.
                    for bad in min.checked_sub(1).into_iter().chain([max + 1]) {
                        let e = param.check_whole(bad).unwrap_err();
                        let want = ParamError {
                            param,
                            value: Value::Whole(bad),
                            range,
                        };
                        assert_eq!(e, want);
                    }
                }
                Some(other) => panic!("{param}: unexpected range {other:?}"),
                None => assert!(matches!(
                    param,
                    Param::Model | Param::Vehicles | Param::Light | Param::LaneChange
                )),
            }
        }
        let prob = Range::Real { min: 0.0, max: 1.0 };
        for p in [
            Param::P,
            Param::P0,
            Param::Ps,
            Param::Pac,
            Param::Pdc,
            Param::Pb,
        ] {
            assert_eq!(p.range(), Some(prob), "{p}");
        }
        assert_eq!(
            Param::Horizon.range(),
            Some(Range::Whole { min: 1, max: 255 })
        );
        assert_eq!(
            Param::SecurityGap.range(),
            Some(Range::Whole { min: 1, max: 255 })
        );
        assert_eq!(
            Param::H.range(),
            Some(Range::Real {
                min: 0.0,
                max: 64.0
            })
        );
        assert_eq!(Param::Vmax.range(), Some(Range::Whole { min: 1, max: 255 }));
        assert_eq!(
            Param::Cells.range(),
            Some(Range::Whole {
                min: 1,
                max: 1 << 31
            })
        );
    }

    #[test]
    fn a_ramp_must_end_after_it_starts() {
        let ramp = |start, end| Schedule::Ramp {
            from: 0.0,
            to: 1.0,
            start,
            end,
        };
        assert!(Param::P.check_schedule(ramp(1, 2)).is_ok());
        let e = Param::P0.check_schedule(ramp(5, 5)).unwrap_err();
        assert_eq!(e.param, Param::P0);
        assert_eq!(e.range, Range::RampOrder);
        assert_eq!(e.value, Value::Steps { start: 5, end: 5 });
        let e = Param::P.check_schedule(Schedule::Ramp {
            from: 0.0,
            to: 2.0,
            start: 1,
            end: 2,
        });
        assert_eq!(e.unwrap_err().value, Value::Real(2.0));
    }

    #[test]
    fn a_parameter_the_model_does_not_take_is_refused_by_name() {
        // Only `param` given, as `value`.
        let only = |param: Param, value: f64| {
            let mut g = Given::default();
            match param {
                Param::P => g.p = Some(Schedule::constant(value)),
                Param::P0 => g.p0 = Some(Schedule::constant(value)),
                Param::Ps => g.ps = Some(value),
                Param::Pac => g.pac = Some(value),
                Param::Pdc => g.pdc = Some(value),
                Param::H => g.h = Some(value),
                Param::Pb => g.pb = Some(value),
                _ => unreachable!("{param:?} is not a model's own parameter"),
            }
            g
        };
        let cases = [
            (Model::Toca, Param::P, 0.1),
            (Model::Stca, Param::P0, 0.1),
            (Model::Fi, Param::Ps, 0.1),
            (Model::Vdr, Param::H, 1.0),
            (Model::Bjh, Param::Pac, 0.5),
            (Model::T2, Param::Pdc, 0.5),
            (Model::Kkw, Param::Pb, 0.5),
        ];
        for (model, param, value) in cases {
            let e = model.resolve(&only(param, value)).unwrap_err();
            assert_eq!(e.param, param, "{model:?}");
            assert_eq!(e.range, Range::NotTaken { model });
        }
        // Given and taken: checked, then used.
        let g = Given {
            ps: Some(0.3),
            p: Some(Schedule::constant(0.2)),
            ..Given::default()
        };
        let r = Model::Bjh.resolve(&g).unwrap();
        assert_eq!((r.extra.ps, r.p0), (0.3, Schedule::constant(0.2)));
        let g = Given {
            ps: Some(1.5),
            ..Given::default()
        };
        let e = Model::Bjh.resolve(&g).unwrap_err();
        assert_eq!((e.param, e.value), (Param::Ps, Value::Real(1.5)));
        let g = Given {
            p0: Some(Schedule::constant(f64::NAN)),
            ..Given::default()
        };
        assert_eq!(Model::Vdr.resolve(&g).unwrap_err().param, Param::P0);
        // The brake-light model's own whole-numbered parameters: given,
        // checked, used; and refused by the others.
        let g = Given {
            horizon: Some(3),
            security_gap: Some(1),
            pb: Some(0.5),
            ..Given::default()
        };
        let r = Model::BrakeLight.resolve(&g).unwrap();
        assert_eq!(
            (r.extra.horizon, r.extra.security_gap, r.extra.pb),
            (3, 1, 0.5)
        );
        let e = Model::Stca.resolve(&g).unwrap_err();
        assert_eq!(
            (e.param, e.range),
            (Param::Pb, Range::NotTaken { model: Model::Stca })
        );
        for (given, param, value) in [
            (
                Given {
                    horizon: Some(0),
                    ..Given::default()
                },
                Param::Horizon,
                0,
            ),
            (
                Given {
                    security_gap: Some(256),
                    ..Given::default()
                },
                Param::SecurityGap,
                256,
            ),
            (
                Given {
                    security_gap: Some(0),
                    ..Given::default()
                },
                Param::SecurityGap,
                0,
            ),
        ] {
            let e = Model::BrakeLight.resolve(&given).unwrap_err();
            assert_eq!((e.param, e.value), (param, Value::Whole(value)));
        }
    }

    #[test]
    fn config_validation_reports_the_catalogue_parameter() {
        let base = Config::normal_conditions();
        let check = |c: Config| c.validate().unwrap_err();
        let e = check(Config {
            cells: 0,
            ..base.clone()
        });
        assert_eq!(e.param, Param::Cells);
        let e = check(Config {
            vehicles: 301,
            ..base.clone()
        });
        assert_eq!(e.range, Range::Whole { min: 0, max: 300 });
        assert_eq!(e.param, Param::Vehicles);
        let e = check(Config {
            vmax: 256,
            ..base.clone()
        });
        assert_eq!(e.param, Param::Vmax);
        let mut c = base.clone();
        c.extra.open = Some(OpenRoad {
            alpha: 1.5,
            beta: 0.5,
        });
        assert_eq!(check(c.clone()).param, Param::Alpha);
        c.extra.open = Some(OpenRoad {
            alpha: 0.5,
            beta: -1.0,
        });
        assert_eq!(check(c).param, Param::Beta);
        let mut c = base.clone();
        c.extra.h = 65.0;
        assert_eq!(check(c).param, Param::H);
        let mut c = base.clone();
        let light = TrafficLight {
            cell: 300,
            green: 5,
            red: 5,
        };
        c.extra.light = Some(light);
        let e = check(c);
        assert_eq!(
            (e.value, e.range),
            (Value::Light(light), Range::Light { cells: 300 })
        );
        let e = Config {
            model: Model::Fi,
            ..base
        }
        .build()
        .unwrap_err();
        assert_eq!((e.param, e.range), (Param::Model, Range::VdrFamily));
    }

    #[test]
    fn messages_name_catalogue_parameters_not_flags() {
        let e = Param::Alpha.check_real(1.5).unwrap_err();
        assert_eq!(e.to_string(), "alpha must be within [0, 1], got 1.5");
        assert_eq!(
            e.message("--open: alpha"),
            "--open: alpha must be within [0, 1], got 1.5"
        );
        let mut errors = vec![e];
        for p in Param::ALL {
            errors.extend(p.check_real(f64::NAN).err());
            errors.extend(p.check_whole(0).err());
        }
        errors.push(
            Config {
                model: Model::Tasep,
                ..Config::normal_conditions()
            }
            .build()
            .unwrap_err(),
        );
        errors.push(
            Model::T2
                .resolve(&Given {
                    ps: Some(0.5),
                    ..Given::default()
                })
                .unwrap_err(),
        );
        for e in errors {
            let m = e.to_string();
            assert!(!m.contains("--") && !m.contains('\n'), "{m}");
            assert!(m.starts_with(e.param.name()), "{m}");
        }
    }
}
