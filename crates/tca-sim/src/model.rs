//! The models of the traffic CA family and a complete run configuration.

use serde::{Deserialize, Serialize};

pub use crate::catalogue::Model;
use crate::catalogue::{Param, ParamError, Range, Value};
use crate::init;
use crate::multilane::{LaneChange, LaneChangeRules, MultiLane, road_lane_config};
use crate::params::{Init, InitSpeed, OpenRoad, Schedule, TrafficLight};
use crate::ring::Ring;
use crate::rng::{INIT_STREAM, scalar_stream};
use crate::rule::{RuleSet, Vdr};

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
    /// Vehicle length L in cells (every model): a vehicle covers its
    /// position and the L - 1 cells behind it, and its space gap is
    /// `x_{i+1} - x_i - L`. Absent (and not written) when 1, so
    /// configurations of one-cell vehicles read and serialise as before.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub length: u32,
    /// Road lanes side by side ([`crate::multilane`]); N counts the
    /// vehicles of all of them. Absent (and not written) when 1, so
    /// single-lane configurations read and serialise as before.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub road_lanes: u32,
    /// The lane-change rules of a multi-lane road. Absent (and not
    /// written) when they are the defaults.
    #[serde(default, skip_serializing_if = "is_default_rules")]
    pub lane_change: LaneChangeRules,
    /// The brake-light model's deceleration probability p_b behind a lit
    /// leader. This and the next two are left out when at their default,
    /// so every other model's configuration serialises as before.
    #[serde(default = "default_pb", skip_serializing_if = "is_default_pb")]
    pub pb: f64,
    /// The brake-light model's interaction horizon h, in steps.
    #[serde(
        default = "default_horizon",
        skip_serializing_if = "is_default_horizon"
    )]
    pub horizon: u32,
    /// The brake-light model's security gap, in cells.
    #[serde(
        default = "default_security_gap",
        skip_serializing_if = "is_default_security_gap"
    )]
    pub security_gap: u32,
}

/// The published p_b of the brake-light model.
fn default_pb() -> f64 {
    0.94
}

fn is_default_pb(pb: &f64) -> bool {
    pb.to_bits() == default_pb().to_bits()
}

/// The published interaction horizon h of the brake-light model.
fn default_horizon() -> u32 {
    6
}

fn is_default_horizon(h: &u32) -> bool {
    *h == default_horizon()
}

/// The published security gap of the brake-light model.
fn default_security_gap() -> u32 {
    7
}

fn is_default_security_gap(gap: &u32) -> bool {
    *gap == default_security_gap()
}

/// Whether lane-change rules are the defaults (serde skips them then).
fn is_default_rules(rules: &LaneChangeRules) -> bool {
    *rules == LaneChangeRules::default()
}

/// The default vehicle length.
fn one() -> u32 {
    1
}

/// Whether a vehicle length is the default one (serde skips it then).
fn is_one(length: &u32) -> bool {
    *length == 1
}

impl Default for ExtraParams {
    /// p_s = 0.5; TOCA's typical p_ac = p_dc = 0.9, H = 1.12; the
    /// brake-light model's published p_b = 0.94, h = 6, security gap 7.
    fn default() -> Self {
        Self {
            ps: 0.5,
            pac: 0.9,
            pdc: 0.9,
            h: 1.12,
            open: None,
            light: None,
            length: 1,
            road_lanes: 1,
            lane_change: LaneChangeRules::default(),
            pb: default_pb(),
            horizon: default_horizon(),
            security_gap: default_security_gap(),
        }
    }
}

impl ExtraParams {
    /// The defaults on a road of `road_lanes` road lanes side by side whose
    /// vehicles change lane under `mode` with probability `p_change` (the
    /// look-ahead and look-back at their defaults).
    pub fn multi_lane(road_lanes: u32, mode: LaneChange, p_change: f64) -> Self {
        Self {
            road_lanes,
            lane_change: LaneChangeRules {
                mode,
                p_change,
                ..LaneChangeRules::default()
            },
            ..Self::default()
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

/// Something done with a multi-lane road of whichever rule set a
/// [`Config`] selects ([`Config::with_road`]).
pub trait RoadVisitor {
    /// What the visit returns.
    type Output;
    /// Called once with the freshly built road at step 0.
    fn visit<R: RuleSet>(self, road: MultiLane<R>) -> Self::Output;
}

/// The ring visitor behind [`Config::with_road`]: road lane 0's ring
/// brings the rule set, the other road lanes are built with it.
struct Lanes<'a, V> {
    config: &'a Config,
    visitor: V,
}

impl<V: RoadVisitor> RingVisitor for Lanes<'_, V> {
    type Output = V::Output;
    fn visit<R: RuleSet>(self, first: Ring<R>) -> V::Output {
        let rule = first.rule().clone();
        let mut lanes = vec![first];
        for l in 1..self.config.extra.road_lanes.max(1) {
            lanes.push(road_lane_config(self.config, l).ring(rule.clone()));
        }
        self.visitor.visit(MultiLane::new(
            lanes,
            &self.config.extra.lane_change,
            self.config.seed,
        ))
    }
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

    /// Checks every parameter against the catalogue, with the first
    /// problem as a structured error. Parameters the model does not take
    /// are checked too: they are part of the configuration all the same.
    pub fn validate(&self) -> Result<(), ParamError> {
        Param::Cells.check_whole(self.cells)?;
        Param::RoadLanes.check_whole(u64::from(self.extra.road_lanes))?;
        let capacity = self.cells * u64::from(self.extra.road_lanes);
        if self.vehicles > capacity {
            return Err(ParamError {
                param: Param::Vehicles,
                value: Value::Whole(self.vehicles),
                range: Range::Whole {
                    min: 0,
                    max: capacity,
                },
            });
        }
        self.validate_road_lanes()?;
        // The most vehicles one road lane holds (all of them on one).
        let per_lane = self.vehicles.div_ceil(u64::from(self.extra.road_lanes));
        Param::Length.check_length(u64::from(self.extra.length), self.cells, per_lane)?;
        Param::Vmax.check_whole(u64::from(self.vmax))?;
        Param::P.check_schedule(self.p)?;
        Param::P0.check_schedule(self.p0)?;
        let e = &self.extra;
        Param::Ps.check_real(e.ps)?;
        Param::Pac.check_real(e.pac)?;
        Param::Pdc.check_real(e.pdc)?;
        Param::H.check_real(e.h)?;
        Param::Pb.check_real(e.pb)?;
        Param::Horizon.check_whole(u64::from(e.horizon))?;
        Param::SecurityGap.check_whole(u64::from(e.security_gap))?;
        if let Some(road) = e.open {
            Param::Alpha.check_real(road.alpha)?;
            Param::Beta.check_real(road.beta)?;
        }
        if let Some(l) = e.light
            && (u64::from(l.cell) >= self.cells
                || l.green == 0
                || l.red == 0
                // The cycle length must be a u64, or `is_red` divides by
                // a wrapped sum.
                || l.green.checked_add(l.red).is_none())
        {
            return Err(ParamError {
                param: Param::Light,
                value: Value::Light(l),
                range: Range::Light { cells: self.cells },
            });
        }
        Ok(())
    }

    /// The checks of a multi-lane road: its parameters' ranges, and that
    /// nothing it does not support yet comes with more than one road lane.
    fn validate_road_lanes(&self) -> Result<(), ParamError> {
        let rules = &self.extra.lane_change;
        Param::PChange.check_real(rules.p_change)?;
        Param::EllPlus.check_whole(u64::from(rules.ell_plus))?;
        if let Some(back) = rules.ell_o_back {
            Param::EllOBack.check_whole(u64::from(back))?;
        }
        let lanes = self.extra.road_lanes;
        let refuse = |with: &'static str| {
            Err(ParamError {
                param: Param::RoadLanes,
                value: Value::Whole(u64::from(lanes)),
                range: Range::OneRoadLane { with },
            })
        };
        if lanes <= 1 {
            return Ok(());
        }
        if self.model.scheme() != crate::rule::Scheme::Parallel {
            return refuse("for a model without parallel update");
        }
        Ok(())
    }

    /// Builds the road of any model, one ring per road lane
    /// ([`road_lane_config`]), and hands it to `visitor`. A single road
    /// lane gives the ring [`Config::with_ring`] gives.
    pub fn with_road<V: RoadVisitor>(&self, visitor: V) -> Result<V::Output, ParamError> {
        self.validate()?;
        road_lane_config(self, 0).with_ring(Lanes {
            config: self,
            visitor,
        })
    }

    /// Whether lanes change at all: more than one road lane and rules
    /// other than none.
    pub fn changes_lanes(&self) -> bool {
        self.extra.road_lanes > 1 && self.extra.lane_change.mode != LaneChange::None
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
            return Err(ParamError {
                param: Param::Model,
                value: Value::Model(self.model),
                range: Range::VdrFamily,
            });
        }
        self.validate()?;
        Ok(self.ring(self.rule()))
    }

    /// Builds the ring of any model and hands it to `visitor`.
    pub fn with_ring<V: RingVisitor>(&self, visitor: V) -> Result<V::Output, ParamError> {
        self.validate()?;
        Ok(crate::catalogue::visit_ring(self, visitor))
    }

    /// The ring at step 0 with `rule`; the configuration is validated.
    pub(crate) fn ring<R: RuleSet>(&self, rule: R) -> Ring<R> {
        let mut rng = scalar_stream(self.seed, INIT_STREAM);
        let (cells, n) = (self.cells as u32, self.vehicles as u32);
        let x = init::positions_of_length(self.init, cells, n, self.extra.length, &mut rng);
        let v = init::speeds(self.init_speed, self.vmax, n, &mut rng);
        let mut ring = Ring::new(self.cells, x, v, rule, self.seed)
            .expect("validated parameters give a valid initial state");
        if let Some(road) = self.extra.open {
            ring.set_open(road).expect("set_open accepts every scheme");
        }
        ring.set_length(self.extra.length)
            .expect("validated lengths fit, and the initial positions leave room for them");
        if let Some(light) = self.extra.light {
            ring.set_light(light);
        }
        ring
    }
}
