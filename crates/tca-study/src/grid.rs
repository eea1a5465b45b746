//! The grid of a study: the Cartesian product of models, vmax, p0, p, the
//! models' own parameters, initial conditions, seeds and densities. Points
//! are numbered in that order (density fastest); every output is written
//! in point order, so it is the same whatever the thread count or shards.

use serde::{Deserialize, Serialize};
use tca_sim::{
    Config, ExtraParams, Given, Init, InitSpeed, LaneChange, LaneChangeRules, Model, OpenRoad,
    Param, ParamError, Schedule,
};

use crate::{Result, failed, usage};

/// A study: the grid of a sweep. Also the format of `--spec` files (TOML or
/// JSON), where every field is optional and defaults as on the command line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Study {
    /// Models to run: any of `tca run --model`.
    pub models: Vec<Model>,
    /// Ring size K.
    pub cells: u64,
    /// Densities: `"FROM:TO:STEP"` (inclusive), a comma list, or `"all"` for
    /// every vehicle count 1..=K; left out, [`default_densities`] of each
    /// model's vehicle length (0.02 to 1 in steps of 0.02 for one cell).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub densities: Option<String>,
    /// Maximum speeds; left out, each model's own (as `tca run`'s: 5,
    /// brake-light 20).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vmax: Option<Vec<u32>>,
    /// Slow-to-start probabilities (the models with a p0); left out, each
    /// model's own (0.5, KKW 0.425).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p0: Option<Vec<f64>>,
    /// Slowdown probabilities; left out, each model's own (0.01, HS 0.001,
    /// KKW 0.04, brake-light's p_d 0.1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p: Option<Vec<f64>>,
    /// Initial positions.
    pub init: Vec<Init>,
    /// Initial speeds.
    pub init_speed: Vec<InitSpeed>,
    /// Slow-to-start probabilities p_s (t2-modified, bjh only).
    pub ps: Vec<f64>,
    /// TOCA's acceleration probabilities p_ac.
    pub pac: Vec<f64>,
    /// TOCA's deceleration probabilities p_dc.
    pub pdc: Vec<f64>,
    /// TOCA's time headways H, in steps.
    pub h: Vec<f64>,
    /// Seeds; each point of the grid runs once per seed.
    pub seeds: Vec<u64>,
    /// Warm-up steps W.
    pub warmup: u64,
    /// Measured steps T.
    pub steps: u64,
    /// Vehicle length L in cells, for every point (densities then count
    /// vehicles per cell, at most 1 / L); `None`, each model's own (1,
    /// brake-light 5). How it is written and read is [`Study::to_toml`]'s
    /// and [`Study::from_spec`]'s: left out when 1, as always.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<u32>,
    /// The brake-light model's p_b; left out, its own (0.94).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pb: Option<Vec<f64>>,
    /// The brake-light model's interaction horizons h, in steps; left out,
    /// its own (6).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<Vec<u32>>,
    /// The brake-light model's security gaps, in cells; left out, its own
    /// (7).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub security_gap: Option<Vec<u32>>,
    /// Road lanes side by side (as `tca run --lanes`): densities are then
    /// per cell of the road (N counts the vehicles of every road lane).
    /// Left out of the spec when 1, so single-lane studies keep their TOML
    /// and fingerprint.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub lanes: u32,
    /// The lane-change rules of a multi-lane study, each a set of points
    /// (empty: symmetric, as `tca run`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub lane_change: Vec<LaneChange>,
    /// `ℓ - v` of the lane-change incentive (left out: 1, Rickert et al.).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ell_plus: Option<u32>,
    /// `ℓ_o,back` of the lane-change safety criterion (left out: vmax).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ell_o_back: Option<u32>,
    /// `p_change` (left out: 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p_change: Option<f64>,
    /// Entry probabilities alpha of an open-road sweep (with `betas`): every
    /// point then runs on an open road of `cells` cells, and `densities`
    /// are the densities it starts with. Empty for ring sweeps, and left out
    /// of their spec, so ring studies keep their TOML and fingerprint.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub alphas: Vec<f64>,
    /// Exit probabilities beta of an open-road sweep.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub betas: Vec<f64>,
    /// The (alpha, beta) points of an open-road sweep whose density profile
    /// along the road is measured, written and drawn; each must be a point
    /// of the grid.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub profiles: Vec<[f64; 2]>,
}

impl Default for Study {
    fn default() -> Self {
        Self {
            models: vec![Model::Vdr],
            cells: 300,
            densities: None,
            vmax: None,
            p0: None,
            p: None,
            init: vec![Init::Random],
            init_speed: vec![InitSpeed::Zero],
            ps: vec![ExtraParams::default().ps],
            pac: vec![ExtraParams::default().pac],
            pdc: vec![ExtraParams::default().pdc],
            h: vec![ExtraParams::default().h],
            seeds: vec![1],
            warmup: 500,
            steps: 10_000,
            length: None,
            pb: None,
            horizon: None,
            security_gap: None,
            lanes: 1,
            lane_change: Vec::new(),
            ell_plus: None,
            ell_o_back: None,
            p_change: None,
            alphas: Vec::new(),
            betas: Vec::new(),
            profiles: Vec::new(),
        }
    }
}

/// Vehicle counts for a density expression on `cells` cells, ascending and
/// without repeats (two densities that round to the same N are one point);
/// more than `max` of them is an error.
pub fn vehicle_counts(expr: &str, cells: u64, max: u64) -> Result<Vec<u64>> {
    let bad = |why: String| usage(format!("densities '{expr}': {why}"));
    let density = |e: ParamError| bad(e.message("--density"));
    let expr = expr.trim();
    let too_many = |n: u64| {
        bad(format!(
            "{n} densities, more than the limit of {max} points"
        ))
    };
    let mut counts: Vec<u64> = if expr == "all" {
        if cells > max {
            return Err(too_many(cells));
        }
        (1..=cells).collect()
    } else if expr.contains(':') {
        let parts: Vec<f64> = expr
            .split(':')
            .map(|s| {
                s.trim()
                    .parse::<f64>()
                    .map_err(|_| bad(format!("'{s}' is not a number")))
            })
            .collect::<Result<_>>()?;
        let [from, to, step] = parts[..] else {
            return Err(bad("expected FROM:TO:STEP".into()));
        };
        if step.is_nan() || step <= 0.0 {
            return Err(bad(format!("the step must be positive, got {step}")));
        }
        if to < from {
            return Err(bad(format!("the range is inverted ({from} > {to})")));
        }
        let n = ((to - from) / step + 1e-9).floor() as u64;
        if n >= max {
            return Err(too_many(n.saturating_add(1)));
        }
        (0..=n)
            .map(|i| from + i as f64 * step)
            .map(|k| tca_sim::vehicles_for_density(k, cells).map_err(density))
            .collect::<Result<_>>()?
    } else {
        expr.split(',')
            .map(|s| {
                let k = s
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| bad(format!("'{s}' is not a number")))?;
                tca_sim::vehicles_for_density(k, cells).map_err(density)
            })
            .collect::<Result<_>>()?
    };
    counts.sort_unstable();
    counts.dedup();
    if counts.is_empty() {
        return Err(bad("no densities".into()));
    }
    Ok(counts)
}

/// The first line of every spec [`Study::to_toml`] writes, by which
/// [`Study::from_spec`] tells such a spec from one written by hand.
const WRITTEN_HEADER: &str = "# the study this sweep ran; `tca sweep --spec` reruns it";

/// The serde default of a count that is 1 unless given.
fn one() -> u32 {
    1
}

/// Whether a count is 1 (left out of specs then).
fn is_one(n: &u32) -> bool {
    *n == 1
}

/// The densities a study of vehicles `length` cells long on `cells` cells
/// runs when it names none: 0.02 / L up to the densest ring that fits
/// (1 / L, or just below it when L does not divide K) in steps of 0.02 / L,
/// so every length gets the 50 occupancies of one-cell vehicles. For L = 1
/// the expression every study has had, `0.02:1.0:0.02`.
pub fn default_densities(length: u32, cells: u64) -> String {
    if length <= 1 {
        return "0.02:1.0:0.02".into();
    }
    let l = f64::from(length);
    let top = (cells / u64::from(length)) as f64 / cells.max(1) as f64;
    format!("{}:{top}:{}", 0.02 / l, 0.02 / l)
}

/// The one value every item gives, if they all give the same (none for
/// no items).
fn agreed<T: PartialEq>(mut items: impl Iterator<Item = T>) -> Option<T> {
    let first = items.next()?;
    items.all(|x| x == first).then_some(first)
}

impl Study {
    /// Parses a study spec: JSON if `json`, else TOML. Errors name the
    /// offending field (and its line, in TOML), but not the file.
    ///
    /// `length` is a number of cells, or 0 for each model's own; left out,
    /// each model's own (as `--length` not given), except in a spec that
    /// `tca sweep` wrote (its first line is [`Study::to_toml`]'s comment)
    /// and that lists `vmax`: there it is 1, because every spec written
    /// before studies took each model's own lattice lists `vmax` and leaves
    /// `length` out when 1, so an old spec reads as the study it was. A
    /// spec written by hand has no reason to follow that convention.
    pub fn from_spec(text: &str, json: bool) -> std::result::Result<Self, String> {
        let mut study: Self = if json {
            serde_json::from_str(text).map_err(|e| e.to_string())?
        } else {
            toml::from_str(text).map_err(|e| {
                let msg = e.message().trim().replace('\n', " ");
                // Name the field: the error's span points into its line.
                match e.span() {
                    Some(span) => {
                        let start = text[..span.start].rfind('\n').map_or(0, |i| i + 1);
                        let line_no = text[..span.start].matches('\n').count() + 1;
                        let line = text[start..].lines().next().unwrap_or_default();
                        let key = line.split('=').next().unwrap_or_default().trim();
                        format!("field `{key}` (line {line_no}): {msg}")
                    }
                    None => msg,
                }
            })?
        };
        let written = !json && text.lines().next().map(str::trim_end) == Some(WRITTEN_HEADER);
        study.length = match study.length {
            Some(0) => None,
            None if written && study.vmax.is_some() => Some(1),
            given => given,
        };
        Ok(study)
    }

    /// The study with what it leaves to each model resolved wherever its
    /// models agree: vmax, p, p0, L and the densities of a study of one
    /// model (or of models with the same defaults) become the values they
    /// run with, so `tca sweep` with no flags writes the spec it always has
    /// (`vmax = [5]`, `p0 = [0.5]`, `p = [0.01]`, the densities
    /// `0.02:1.0:0.02`) and a brake-light sweep writes its lattice. A
    /// parameter no model takes gets the value every spec had for it (p
    /// 0.01, p0 0.5). Where models disagree (a study of VDR and brake-light
    /// without `--vmax`) it stays left out: each point takes its model's.
    /// The brake-light model's pb, horizon and security gap stay as given:
    /// left out, they are its own, and specs without them read as before.
    pub fn resolved(&self) -> Self {
        let models = || self.models.iter().copied();
        let whole =
            |param: Param| agreed(models().map(|m| param.default_whole_for(m).unwrap_or(1) as u32));
        let real = |param: Param| {
            let mut takers = models().filter(|m| m.takes(param)).peekable();
            if takers.peek().is_none() {
                return param.default_for(Model::Vdr).map(|v| vec![v]);
            }
            agreed(takers.map(|m| param.default_for(m).unwrap_or(0.0).to_bits()))
                .map(|bits| vec![f64::from_bits(bits)])
        };
        let mut s = self.clone();
        if s.vmax.is_none() {
            s.vmax = whole(Param::Vmax).map(|v| vec![v]);
        }
        if s.p.is_none() {
            s.p = real(Param::P);
        }
        if s.p0.is_none() {
            s.p0 = real(Param::P0);
        }
        if s.length.is_none() {
            s.length = whole(Param::Length);
        }
        if s.densities.is_none() {
            s.densities = s.length.map(|l| default_densities(l, s.cells));
        }
        s
    }

    /// The study as its spec file writes it: [`Study::resolved`], with L
    /// left out when 1 where `vmax` is written (as every spec has had it),
    /// written as 0 when it is each model's own but `vmax` is written
    /// (so [`Study::from_spec`] does not read it as 1), and otherwise
    /// written when known. Resolving before writing keeps the bytes (and
    /// the fingerprint) of every study that could be written before
    /// studies took each model's own defaults: those lists were always
    /// written out in full, and are again.
    fn written(&self) -> Self {
        let mut s = self.resolved();
        s.length = match (s.length, s.vmax.is_some()) {
            (Some(1), true) => None,
            (None, true) => Some(0),
            (length, _) => length,
        };
        s
    }

    /// The study as TOML, with a comment saying how to rerun it.
    pub fn to_toml(&self) -> Result<String> {
        Ok(format!(
            "{WRITTEN_HEADER}\n{}",
            toml::to_string(&self.written()).map_err(|e| failed(e.to_string()))?
        ))
    }

    /// A fingerprint of the study (FNV-1a 64 of its TOML form): partial
    /// results of different studies never merge.
    pub fn fingerprint(&self) -> Result<String> {
        let text = toml::to_string(&self.written()).map_err(|e| failed(e.to_string()))?;
        Ok(crate::shard::fnv1a(&text))
    }
}

/// The values of a probability list: `FROM:TO:STEP` (inclusive) or a comma
/// list, in the order given; `what` names the list in errors. More than
/// `max` values is an error; the values themselves are checked where they
/// are used (`Study::points`), against the parameter's range.
pub fn probability_list(expr: &str, what: &str, max: u64) -> Result<Vec<f64>> {
    let bad = |why: String| usage(format!("{what} '{expr}': {why}"));
    let number = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|_| bad(format!("'{}' is not a number", s.trim())))
    };
    let expr_t = expr.trim();
    if expr_t.is_empty() {
        return Err(usage(format!("{what}: the list is empty")));
    }
    let values: Vec<f64> = if expr_t.contains(':') {
        let parts: Vec<f64> = expr_t.split(':').map(number).collect::<Result<_>>()?;
        let [from, to, step] = parts[..] else {
            return Err(bad("expected FROM:TO:STEP or a comma list".into()));
        };
        if step.is_nan() || step <= 0.0 {
            return Err(bad(format!("the step must be positive, got {step}")));
        }
        if to.is_nan() || from.is_nan() || to < from {
            return Err(bad(format!("the range is inverted ({from} > {to})")));
        }
        let n = ((to - from) / step + 1e-9).floor();
        if n >= max as f64 {
            return Err(bad(format!("more than the limit of {max} values")));
        }
        // Each value from its index, so that 0.1:0.9:0.1 ends at 0.9 and
        // not at an accumulated 0.8999999.
        (0..=n as u64)
            .map(|i| {
                let v = from + i as f64 * step;
                // Round away the last bits of binary steps (0.30000000000000004).
                (v * 1e12).round() / 1e12
            })
            .collect()
    } else {
        expr_t.split(',').map(number).collect::<Result<_>>()?
    };
    if values.len() as u64 > max {
        return Err(bad(format!("more than the limit of {max} values")));
    }
    Ok(values)
}

/// The values of a list in order, each once.
pub(crate) fn distinct<T: PartialEq + Copy>(list: &[T]) -> Vec<T> {
    let mut seen: Vec<T> = Vec::new();
    for &v in list {
        if !seen.contains(&v) {
            seen.push(v);
        }
    }
    seen
}

/// One point of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Position in the grid's order.
    pub index: usize,
    /// The run's configuration.
    pub config: Config,
    /// Whether the density profile along the road is measured (an
    /// open-road point listed in the study's `profiles`).
    pub profile: bool,
}

impl Study {
    /// Whether this is an open-road sweep (it has entry or exit
    /// probabilities).
    pub fn is_open(&self) -> bool {
        !self.alphas.is_empty() || !self.betas.is_empty()
    }

    /// The roads of every point: one ring for a ring sweep, else every
    /// (alpha, beta), alpha slower, in the order listed; checked.
    fn roads(&self) -> Result<Vec<Option<OpenRoad>>> {
        if !self.is_open() {
            if !self.profiles.is_empty() {
                return Err(usage(
                    "sweep: 'profiles' belong to an open-road sweep (give alphas and betas)",
                ));
            }
            return Ok(vec![None]);
        }
        match (self.alphas.is_empty(), self.betas.is_empty()) {
            (false, true) => {
                return Err(usage(
                    "sweep: alphas without betas; an open-road sweep needs both",
                ));
            }
            (true, false) => {
                return Err(usage(
                    "sweep: betas without alphas; an open-road sweep needs both",
                ));
            }
            _ => {}
        }
        let fail = |list: &str, e: ParamError| usage(format!("sweep: {list}: {e}"));
        for &a in &self.alphas {
            Param::Alpha.check_real(a).map_err(|e| fail("alphas", e))?;
        }
        for &b in &self.betas {
            Param::Beta.check_real(b).map_err(|e| fail("betas", e))?;
        }
        for &[a, b] in &self.profiles {
            if !self.alphas.contains(&a) || !self.betas.contains(&b) {
                return Err(usage(format!(
                    "sweep: profile {a}:{b} is not a point of the grid (alpha from alphas, beta from betas)"
                )));
            }
        }
        // A value listed twice is one point (as densities that round to the
        // same N are), so no two points share a recording's name.
        let mut roads = Vec::new();
        for alpha in distinct(&self.alphas) {
            for beta in distinct(&self.betas) {
                roads.push(Some(OpenRoad { alpha, beta }));
            }
        }
        Ok(roads)
    }

    /// The lane-change rules of every point, in the order listed (the
    /// default rules for a single-lane study, which refuses lane-change
    /// fields as `tca run` refuses their flags).
    fn lane_rules(&self) -> Result<Vec<LaneChangeRules>> {
        let fields = [
            (!self.lane_change.is_empty(), "lane_change"),
            (self.ell_plus.is_some(), "ell_plus"),
            (self.ell_o_back.is_some(), "ell_o_back"),
            (self.p_change.is_some(), "p_change"),
        ];
        let given = |from: usize| fields[from..].iter().find(|(set, _)| *set).map(|f| f.1);
        if self.lanes <= 1 {
            if let Some(what) = given(0) {
                return Err(usage(format!(
                    "sweep: {what} needs more than one road lane (lanes 2 or more)"
                )));
            }
            return Ok(vec![LaneChangeRules::default()]);
        }
        // With no lane changes at all the rules' parameters do nothing.
        let none =
            !self.lane_change.is_empty() && self.lane_change.iter().all(|&m| m == LaneChange::None);
        if let Some(what) = given(1).filter(|_| none) {
            return Err(usage(format!(
                "sweep: {what} does nothing with lane_change none (no vehicle changes lanes)"
            )));
        }
        let modes = if self.lane_change.is_empty() {
            vec![LaneChange::Symmetric]
        } else {
            let mut modes = Vec::new();
            for &m in &self.lane_change {
                if !modes.contains(&m) {
                    modes.push(m);
                }
            }
            modes
        };
        let base = LaneChangeRules::default();
        Ok(modes
            .into_iter()
            .map(|mode| LaneChangeRules {
                mode,
                ell_plus: self.ell_plus.unwrap_or(base.ell_plus),
                ell_o_back: self.ell_o_back.or(base.ell_o_back),
                p_change: self.p_change.unwrap_or(base.p_change),
            })
            .collect())
    }

    /// Whether the point on `road` has its density profile measured.
    fn wants_profile(&self, road: Option<OpenRoad>) -> bool {
        road.is_some_and(|r| self.profiles.contains(&[r.alpha, r.beta]))
    }
}

impl Study {
    /// Every point of the grid, validated, in grid order; a grid of more
    /// than `max` points is an error. A list left out is each model's own
    /// value (as `tca run` without the flag), and so are the densities
    /// (of each model's vehicle length).
    pub fn points(&self, max: u64) -> Result<Vec<Point>> {
        let len = |list: Option<usize>| list.unwrap_or(1);
        let lists: [(&str, usize); 14] = [
            ("models", self.models.len()),
            ("vmax", len(self.vmax.as_ref().map(Vec::len))),
            ("p0", len(self.p0.as_ref().map(Vec::len))),
            ("p", len(self.p.as_ref().map(Vec::len))),
            ("init", self.init.len()),
            ("init_speed", self.init_speed.len()),
            ("ps", self.ps.len()),
            ("pac", self.pac.len()),
            ("pdc", self.pdc.len()),
            ("h", self.h.len()),
            ("pb", len(self.pb.as_ref().map(Vec::len))),
            ("horizon", len(self.horizon.as_ref().map(Vec::len))),
            (
                "security_gap",
                len(self.security_gap.as_ref().map(Vec::len)),
            ),
            ("seeds", self.seeds.len()),
        ];
        if let Some((name, _)) = lists.iter().find(|(_, n)| *n == 0) {
            return Err(usage(format!("sweep: '{name}' lists no values")));
        }
        if self.cells == 0 || self.cells > tca_sim::params::MAX_CELLS {
            return Err(usage(format!(
                "sweep: cells must be within [1, {}], got {}",
                tca_sim::params::MAX_CELLS,
                self.cells
            )));
        }
        // Step W + T is the last a point runs to: as `tca run` refuses
        // it, it may not wrap past 2^64 - 1 (a point would never end).
        if self.warmup.checked_add(self.steps).is_none() {
            return Err(usage(format!(
                "sweep: warmup {} plus steps {} exceeds {} steps",
                self.warmup,
                self.steps,
                u64::MAX
            )));
        }
        let fail = |e: ParamError| usage(format!("sweep: {e}"));
        let rules = self.lane_rules()?;
        // Densities are per cell of the road: of every road lane.
        let road_cells = self.cells.saturating_mul(u64::from(self.lanes.max(1)));
        // The densities of each model's vehicle length: one list when
        // given, else one per length the models run with.
        let length_of = |model: Model| {
            self.length
                .unwrap_or_else(|| Param::Length.default_whole_for(model).unwrap_or(1) as u32)
        };
        let mut counts_of: Vec<(u32, Vec<u64>)> = Vec::new();
        for &model in &self.models {
            let length = length_of(model);
            if counts_of.iter().all(|(l, _)| *l != length) {
                let expr = match &self.densities {
                    Some(d) => d.clone(),
                    None => {
                        // Not one vehicle fits: the default range would be
                        // empty, so the length is what to name.
                        Param::Length
                            .check_length(u64::from(length), self.cells, 1)
                            .map_err(fail)?;
                        default_densities(length, self.cells)
                    }
                };
                counts_of.push((length, vehicle_counts(&expr, road_cells, max)?));
            }
        }
        let roads = self.roads()?;
        // Unused parameters collapse to one value per model, so this bounds
        // the grid from above.
        let most_counts = counts_of.iter().map(|(_, c)| c.len()).max().unwrap_or(0);
        let ways = most_counts as u64 * roads.len() as u64 * rules.len() as u64;
        let grid = lists
            .iter()
            .fold(ways, |n, (_, len)| n.saturating_mul(*len as u64));
        if grid > max {
            return Err(usage(format!(
                "sweep: the grid has up to {grid} points, more than the limit of {max}"
            )));
        }
        // Every value is checked, also one of a parameter no model of the
        // study takes, so a bad value never goes unnoticed.
        let none: &[f64] = &[];
        for (param, list) in [
            (Param::P0, self.p0.as_deref().unwrap_or(none)),
            (Param::P, self.p.as_deref().unwrap_or(none)),
            (Param::Ps, &self.ps),
            (Param::Pac, &self.pac),
            (Param::Pdc, &self.pdc),
            (Param::H, &self.h),
            (Param::Pb, self.pb.as_deref().unwrap_or(none)),
        ] {
            for &v in list {
                param.check_real(v).map_err(fail)?;
            }
        }
        for (param, list) in [
            (Param::Horizon, &self.horizon),
            (Param::SecurityGap, &self.security_gap),
        ] {
            for &v in list.as_deref().unwrap_or_default() {
                param.check_whole(u64::from(v)).map_err(fail)?;
            }
        }
        // A parameter a model does not take, or that the study leaves to
        // the model, is not given (its default applies), once, so the grid
        // has no duplicate points.
        // A value listed twice is one point, in every list: two runs of
        // one point would share a recording's name and count as two seeds
        // in pooled.csv.
        fn given<T: Copy + PartialEq>(takes: bool, list: Option<&[T]>) -> Vec<Option<T>> {
            match list {
                Some(list) if takes => distinct(list).into_iter().map(Some).collect(),
                _ => vec![None],
            }
        }
        let mut points = Vec::new();
        let (inits, init_speeds, seeds) = (
            distinct(&self.init),
            distinct(&self.init_speed),
            distinct(&self.seeds),
        );
        for &model in &distinct(&self.models) {
            let length = length_of(model);
            let counts = counts_of
                .iter()
                .find(|(l, _)| *l == length)
                .map(|(_, c)| c.as_slice())
                .unwrap_or_default();
            let ps_list = given(model.has_ps(), Some(&self.ps));
            let pac_list = given(model.has_headway(), Some(&self.pac));
            let pdc_list = given(model.has_headway(), Some(&self.pdc));
            let h_list = given(model.has_headway(), Some(&self.h));
            let pb_list = given(model.takes(Param::Pb), self.pb.as_deref());
            let horizon_list = given(model.takes(Param::Horizon), self.horizon.as_deref());
            let gap_list = given(
                model.takes(Param::SecurityGap),
                self.security_gap.as_deref(),
            );
            let p_list = given(model.has_p(), self.p.as_deref());
            let p0_list = given(model.has_p0(), self.p0.as_deref());
            let vmax_list = match &self.vmax {
                Some(list) => distinct(list),
                None => vec![Param::Vmax.default_whole_for(model).unwrap_or(5) as u32],
            };
            let mut extras = Vec::new();
            for &ps in &ps_list {
                for &pac in &pac_list {
                    for &pdc in &pdc_list {
                        for &h in &h_list {
                            for &pb in &pb_list {
                                for &horizon in &horizon_list {
                                    for &security_gap in &gap_list {
                                        extras.push(Given {
                                            ps,
                                            pac,
                                            pdc,
                                            h,
                                            pb,
                                            horizon: horizon.map(u64::from),
                                            security_gap: security_gap.map(u64::from),
                                            ..Given::default()
                                        });
                                    }
                                }
                            }
                        }
                    }
                }
            }
            for &vmax in &vmax_list {
                for &p0 in &p0_list {
                    for &p in &p_list {
                        for extra in &extras {
                            let own = model
                                .resolve(&Given {
                                    p: p.map(Schedule::constant),
                                    p0: p0.map(Schedule::constant),
                                    ..*extra
                                })
                                .map_err(fail)?;
                            for &init in &inits {
                                for &init_speed in &init_speeds {
                                    for &seed in &seeds {
                                        for (&lane_change, &vehicles) in rules
                                            .iter()
                                            .flat_map(|r| counts.iter().map(move |n| (r, n)))
                                        {
                                            for &open in &roads {
                                                let config = Config {
                                                    model,
                                                    cells: self.cells,
                                                    vehicles,
                                                    vmax,
                                                    p0: own.p0,
                                                    p: own.p,
                                                    init,
                                                    init_speed,
                                                    seed,
                                                    extra: ExtraParams {
                                                        length,
                                                        open,
                                                        road_lanes: self.lanes,
                                                        lane_change,
                                                        ..own.extra
                                                    },
                                                };
                                                config.validate().map_err(fail)?;
                                                points.push(Point {
                                                    index: points.len(),
                                                    config,
                                                    profile: self.wants_profile(open),
                                                });
                                            }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spec of `study` read back.
    fn reread(study: &Study) -> Study {
        let text = study.to_toml().unwrap();
        Study::from_spec(&text, false).unwrap()
    }

    /// (model, vmax, L, p, p0, N) of every point.
    fn lattice(study: &Study) -> Vec<(Model, u32, u32, f64, f64, u64)> {
        study
            .points(10_000)
            .unwrap()
            .iter()
            .map(|p| {
                let c = &p.config;
                let (p, p0) = (c.p.initial(), c.effective_p0().initial());
                (c.model, c.vmax, c.extra.length, p, p0, c.vehicles)
            })
            .collect()
    }

    /// Specs as `tca sweep` wrote them before studies took each model's
    /// own defaults: the default study, the brake-light model on those
    /// defaults (vmax 5, L 1, p 0.01), a study of long vehicles and an
    /// open-road one. Each reads back as the study it was and writes the
    /// same bytes, so its fingerprint (which shards and merges compare)
    /// is unchanged.
    const OLD_SPECS: [&str; 4] = [
        include_str!("../../../tests/fixtures/old-specs/default.toml"),
        include_str!("../../../tests/fixtures/old-specs/brake-light.toml"),
        include_str!("../../../tests/fixtures/old-specs/long-vehicles.toml"),
        include_str!("../../../tests/fixtures/old-specs/open-road.toml"),
    ];

    #[test]
    fn old_specs_read_as_they_were_and_write_the_same_bytes() {
        for text in OLD_SPECS {
            let study = Study::from_spec(text, false).unwrap();
            assert_eq!(study.to_toml().unwrap(), text);
            let body = text.split_once('\n').unwrap().1;
            assert_eq!(study.fingerprint().unwrap(), crate::shard::fnv1a(body));
        }
        // The brake-light study of the old defaults stays on them: L = 1,
        // vmax 5, p 0.01, not its published lattice.
        let old = Study::from_spec(OLD_SPECS[1], false).unwrap();
        assert_eq!(lattice(&old), [(Model::BrakeLight, 5, 1, 0.01, 0.5, 20)]);
        // No flags write the spec they always have.
        assert_eq!(Study::default().to_toml().unwrap(), OLD_SPECS[0]);
    }

    #[test]
    fn a_hand_written_spec_leaves_what_it_does_not_give_to_each_model() {
        // vmax given, L, p and p0 left out: each model's own, as the flags.
        let toml = "models = [\"brake-light\", \"kkw\"]\nvmax = [20]\ndensities = \"0.1\"\n";
        let json = r#"{"models": ["brake-light", "kkw"], "vmax": [20], "densities": "0.1"}"#;
        let own = [
            (Model::BrakeLight, 20, 5, 0.1, 0.5, 30),
            (Model::Kkw, 20, 1, 0.04, 0.425, 30),
        ];
        assert_eq!(lattice(&Study::from_spec(toml, false).unwrap()), own);
        assert_eq!(lattice(&Study::from_spec(json, true).unwrap()), own);
        let crlf = toml.replace('\n', "\r\n");
        assert_eq!(lattice(&Study::from_spec(&crlf, false).unwrap()), own);
        // The same lists in a spec `tca sweep` wrote keep its convention:
        // `length` left out beside `vmax` is 1.
        let written = format!("{WRITTEN_HEADER}\r\n{crlf}");
        let study = Study::from_spec(&written, false).unwrap();
        assert_eq!(study.length, Some(1));
    }

    #[test]
    fn a_study_left_to_its_models_runs_each_on_its_own_lattice() {
        let of = |models: Vec<Model>| Study {
            models,
            densities: Some("0.1".into()),
            ..Study::default()
        };
        // As `tca run` without --vmax, --length, --p, --p0.
        assert_eq!(
            lattice(&of(vec![Model::BrakeLight])),
            [(Model::BrakeLight, 20, 5, 0.1, 0.5, 30)]
        );
        assert_eq!(
            lattice(&of(vec![Model::Kkw, Model::Hs, Model::Stca])),
            [
                (Model::Kkw, 5, 1, 0.04, 0.425, 30),
                (Model::Hs, 5, 1, 0.001, 0.001, 30),
                (Model::Stca, 5, 1, 0.01, 0.01, 30),
            ]
        );
        // Given lists apply to every model.
        let given = Study {
            vmax: Some(vec![7]),
            p: Some(vec![0.2]),
            ..of(vec![Model::Vdr, Model::BrakeLight])
        };
        assert_eq!(
            lattice(&given),
            [
                (Model::Vdr, 7, 1, 0.2, 0.5, 30),
                (Model::BrakeLight, 7, 5, 0.2, 0.5, 30),
            ]
        );
        // The default densities are the 50 occupancies of each length,
        // up to the densest ring of its vehicles.
        let both = Study {
            densities: None,
            ..of(vec![Model::Vdr, Model::BrakeLight])
        };
        let points = lattice(&both);
        let counts =
            |m: Model| -> Vec<u64> { points.iter().filter(|p| p.0 == m).map(|p| p.5).collect() };
        assert_eq!(
            counts(Model::Vdr),
            (1..=50).map(|i| 6 * i).collect::<Vec<_>>()
        );
        let brake = counts(Model::BrakeLight);
        assert_eq!((brake.len(), brake[0], brake[49]), (50, 1, 60));
        assert_eq!(default_densities(5, 303), "0.004:0.19801980198019803:0.004");
        let odd = Study { cells: 303, ..both };
        assert!(lattice(&odd).iter().all(|p| u64::from(p.2) * p.5 <= 303));
    }

    #[test]
    fn what_is_left_to_the_models_is_written_where_they_agree_and_reads_back() {
        let brake = |more: Study| Study {
            models: vec![Model::BrakeLight],
            densities: Some("0.1".into()),
            ..more
        };
        let mixed = |more: Study| Study {
            models: vec![Model::Vdr, Model::BrakeLight],
            densities: Some("0.1".into()),
            ..more
        };
        let cases = [
            // One model: its lattice, written out.
            (
                brake(Study::default()),
                &["vmax = [20]", "p = [0.1]", "length = 5"][..],
                &[][..],
            ),
            // L = 1 given for the brake-light model: left out beside vmax,
            // as every spec had it, and read back as 1 (the points agree).
            (
                brake(Study {
                    length: Some(1),
                    ..Study::default()
                }),
                &["vmax = [20]"][..],
                &["length"][..],
            ),
            // ... and written where vmax is not.
            (
                mixed(Study {
                    length: Some(1),
                    ..Study::default()
                }),
                &["length = 1"][..],
                &["vmax"][..],
            ),
            // Models that disagree: each its own, left out...
            (
                mixed(Study::default()),
                &["p0 = [0.5]"][..],
                &["vmax", "length", "\np = "][..],
            ),
            // ... or, with vmax given, L written as 0 (each model's own).
            (
                mixed(Study {
                    vmax: Some(vec![10]),
                    ..Study::default()
                }),
                &["vmax = [10]", "length = 0"][..],
                &[][..],
            ),
            (
                brake(Study {
                    pb: Some(vec![0.5, 0.94]),
                    horizon: Some(vec![3]),
                    security_gap: Some(vec![1]),
                    ..Study::default()
                }),
                &["pb = [0.5, 0.94]", "horizon = [3]", "security_gap = [1]"][..],
                &[][..],
            ),
        ];
        for (study, has, lacks) in cases {
            let text = study.to_toml().unwrap();
            for want in has {
                assert!(text.contains(want), "{want}:\n{text}");
            }
            for not in lacks {
                assert!(!text.contains(not), "{not}:\n{text}");
            }
            let back = reread(&study);
            assert_eq!(back.to_toml().unwrap(), text);
            assert_eq!(back.fingerprint().unwrap(), study.fingerprint().unwrap());
            assert_eq!(back.points(1000).unwrap(), study.points(1000).unwrap());
        }
    }

    #[test]
    fn the_brake_light_lists_make_points_of_that_model_alone() {
        let study = Study {
            models: vec![Model::Vdr, Model::BrakeLight],
            densities: Some("0.1".into()),
            pb: Some(vec![0.5, 0.94]),
            security_gap: Some(vec![1, 7]),
            ..Study::default()
        };
        let points = study.points(100).unwrap();
        let extra: Vec<(Model, f64, u32)> = points
            .iter()
            .map(|p| {
                (
                    p.config.model,
                    p.config.extra.pb,
                    p.config.extra.security_gap,
                )
            })
            .collect();
        assert_eq!(
            extra,
            [
                (Model::Vdr, 0.94, 7),
                (Model::BrakeLight, 0.5, 1),
                (Model::BrakeLight, 0.5, 7),
                (Model::BrakeLight, 0.94, 1),
                (Model::BrakeLight, 0.94, 7),
            ]
        );
        let bad = Study {
            horizon: Some(vec![0]),
            ..study.clone()
        };
        let e = bad.points(100).unwrap_err().to_string();
        assert!(e.contains("horizon must be within [1, 255], got 0"), "{e}");
        let empty = Study {
            vmax: Some(Vec::new()),
            ..study
        };
        let e = empty.points(100).unwrap_err().to_string();
        assert!(e.contains("'vmax' lists no values"), "{e}");
    }
}
