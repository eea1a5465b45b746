//! The summary of a run (`tca run`'s JSON, on standard output or in
//! `--summary`), recorded or not.

use serde::Serialize;
use tca_sim::{
    Averages, Config, Init, InitSpeed, LaneAverages, OpenRoad, Param, Schedule, TrafficLight,
};

/// The summary of a run, as written by `--summary`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Program that wrote it.
    pub tool: &'static str,
    /// Its version.
    pub version: &'static str,
    /// Model name.
    pub model: &'static str,
    /// Ring size K.
    pub cells: u64,
    /// Vehicle count N.
    pub vehicles: u64,
    /// Global density k = N/K actually simulated.
    pub density: f64,
    /// Update scheme: parallel, sequential or random-sequential.
    pub update: &'static str,
    /// Maximum speed.
    pub vmax: u32,
    /// p0 at the first step (VDR family only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p0: Option<f64>,
    /// p at the first step (models with p only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p: Option<f64>,
    /// Full p0 schedule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p0_schedule: Option<Schedule>,
    /// Full p schedule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p_schedule: Option<Schedule>,
    /// Slow-to-start probability p_s (t2-modified, bjh).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ps: Option<f64>,
    /// TOCA's p_ac.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pac: Option<f64>,
    /// TOCA's p_dc.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pdc: Option<f64>,
    /// TOCA's time headway H.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h: Option<f64>,
    /// The brake-light model's p_b.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pb: Option<f64>,
    /// The brake-light model's interaction horizon h, in steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<u32>,
    /// The brake-light model's security gap, in cells.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub security_gap: Option<u32>,
    /// The open road's entry and exit probabilities (absent on a ring).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open: Option<OpenRoad>,
    /// The traffic light.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub light: Option<TrafficLight>,
    /// Road lanes (absent for one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lanes: Option<u32>,
    /// The lane-change rules of a multi-lane road.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lane_change: Option<LaneChangeSummary>,
    /// Seed.
    pub seed: u64,
    /// Random-number algorithm.
    pub rng: &'static str,
    /// Initial positions.
    pub init: Init,
    /// Initial speeds.
    pub init_speed: InitSpeed,
    /// Warm-up steps W.
    pub warmup: u64,
    /// Measured steps T.
    pub steps: u64,
    /// Time-averaged space-mean speed over the measured steps, cells/s.
    pub mean_speed: f64,
    /// Its standard deviation over steps.
    pub mean_speed_std: f64,
    /// Time-averaged flow, vehicles/s.
    pub flow: f64,
    /// Its standard deviation over steps.
    pub flow_std: f64,
    /// Flow in vehicles/h.
    pub flow_per_hour: f64,
    /// Time-averaged fraction of stopped vehicles.
    pub stopped_fraction: f64,
    /// Each road lane's time-averaged density N_l / K, rightmost first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lane_densities: Option<Vec<f64>>,
    /// Each road lane's time-averaged flow, vehicles/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lane_flows: Option<Vec<f64>>,
    /// Each road lane's time-averaged space-mean speed, cells/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lane_mean_speeds: Option<Vec<f64>>,
    /// Lane changes in the measured steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lane_changes: Option<LaneChanges>,
    /// The recorded configuration the run started from (`--init-from`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_from: Option<crate::init_from::Source>,
    /// Standard error of `flow` (null with fewer than two batches).
    pub flow_se: Option<f64>,
    /// Standard error of `mean_speed`.
    pub mean_speed_se: Option<f64>,
    /// How the standard errors were estimated.
    pub se_method: String,
}

impl Summary {
    /// The summary of `config` run with `warmup` and `averages`.
    pub fn new(config: &Config, warmup: u64, averages: &Averages) -> Self {
        let (m, e) = (config.model, config.extra);
        let vdr = m.is_vdr_family();
        Self {
            tool: "tca",
            version: env!("CARGO_PKG_VERSION"),
            model: config.model.name(),
            cells: config.cells,
            vehicles: config.vehicles,
            // On an open road N varies: its time average over the measured steps.
            density: if e.open.is_some() {
                averages.means.density
            } else {
                config.vehicles as f64 / config.cells as f64
            },
            update: m.scheme().name(),
            vmax: config.vmax,
            p0: (vdr || m.has_p0()).then(|| config.effective_p0().initial()),
            p: m.has_p().then(|| config.p.initial()),
            p0_schedule: (vdr || m.has_p0()).then(|| config.effective_p0()),
            p_schedule: m.has_p().then_some(config.p),
            ps: m.has_ps().then_some(e.ps),
            pac: m.has_headway().then_some(e.pac),
            pdc: m.has_headway().then_some(e.pdc),
            h: m.has_headway().then_some(e.h),
            pb: m.takes(Param::Pb).then_some(e.pb),
            horizon: m.takes(Param::Horizon).then_some(e.horizon),
            security_gap: m.takes(Param::SecurityGap).then_some(e.security_gap),
            open: e.open,
            light: e.light,
            lanes: None,
            lane_change: None,
            seed: config.seed,
            rng: tca_sim::RNG_ALGORITHM,
            init: config.init,
            init_speed: config.init_speed,
            warmup,
            steps: averages.means.steps,
            mean_speed: averages.means.mean_speed,
            mean_speed_std: averages.means.mean_speed_std,
            flow: averages.means.flow,
            flow_std: averages.means.flow_std,
            flow_per_hour: averages.means.flow * 3600.0,
            stopped_fraction: averages.means.stopped_fraction,
            lane_densities: None,
            lane_flows: None,
            lane_mean_speeds: None,
            lane_changes: None,
            init_from: None,
            flow_se: averages.flow_se,
            mean_speed_se: averages.mean_speed_se,
            se_method: averages.se_method(),
        }
    }
}

/// The lane-change rules as a summary shows them, in the paper's symbols.
#[derive(Debug, Clone, Serialize)]
pub struct LaneChangeSummary {
    /// none, symmetric or asymmetric.
    pub mode: &'static str,
    /// l - v: the incentive's look-ahead l = v + ell_plus (and l_o = l).
    pub ell_plus: u32,
    /// l_o,back, the safety criterion's look-back (vmax unless given).
    pub ell_o_back: u32,
    /// p_change.
    pub p_change: f64,
}

/// The lane changes of the measured steps.
#[derive(Debug, Clone, Serialize)]
pub struct LaneChanges {
    /// All of them.
    pub total: u64,
    /// Per measured step.
    pub per_step: f64,
    /// Per measured step and vehicle.
    pub per_vehicle: f64,
}

impl Summary {
    /// Adds what a multi-lane run has beyond a single lane's: the road
    /// lanes, the rules, the per-lane averages and the lane changes; and
    /// the density per road lane on average.
    pub fn set_lanes(&mut self, config: &Config, averages: &Averages, lanes: LaneAverages) {
        let rules = config.extra.lane_change;
        self.density = averages.means.density;
        self.lanes = Some(config.extra.road_lanes);
        self.lane_change = Some(LaneChangeSummary {
            mode: rules.mode.name(),
            ell_plus: rules.ell_plus,
            ell_o_back: rules.ell_o_back.unwrap_or(config.vmax),
            p_change: rules.p_change,
        });
        self.lane_changes = Some(LaneChanges {
            total: lanes.lane_changes,
            per_step: lanes.lane_changes_per_step,
            per_vehicle: lanes.lane_changes_per_vehicle,
        });
        self.lane_densities = Some(lanes.densities);
        self.lane_flows = Some(lanes.flows);
        self.lane_mean_speeds = Some(lanes.mean_speeds);
    }
}
