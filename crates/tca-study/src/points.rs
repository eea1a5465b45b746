//! Running the points of a study, and recording them with `--record`: one
//! `.mcap` per point, named from its parameters, written by the rules of
//! `tca-output`; a sweep resumed over the same folder keeps the complete
//! recordings of its points.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tca_check::words::count;
use tca_output as output;
use tca_sim::{
    Averages, Config, ExtraParams, LaneAverages, LaneChangeRules, MultiLane, Param, Ring,
    RingVisitor, RoadVisitor, RuleSet,
};

use crate::grid::{Point, Study};
use crate::{Result, failed, usage};

/// The measured result of one point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointResult {
    /// The point.
    pub point: Point,
    /// Its averages over the measured steps.
    pub averages: Averages,
    /// What an open-road point measures beyond them (`None` on a ring).
    pub open: Option<OpenMeasure>,
    /// Each road lane's averages on a multi-lane road (`None` on one lane).
    pub lanes: Option<LaneAverages>,
}

/// What a row of either study table (`fundamental.csv` of a ring sweep,
/// `phase_diagram.csv` of an open-road one) says of its point's parameters
/// and start, as the catalogue applies them.
#[derive(Debug, Clone, PartialEq)]
pub struct PointParams {
    /// Model name.
    pub model: &'static str,
    /// Ring size or road length K.
    pub cells: u64,
    /// Vehicle count N (on an open road: at step 0).
    pub vehicles: u64,
    /// Maximum speed.
    pub vmax: u32,
    /// The p0 in force at the first step (p for models without p0).
    pub p0: f64,
    /// p at the first step.
    pub p: f64,
    /// Initial positions.
    pub init: &'static str,
    /// Initial speeds.
    pub init_speed: &'static str,
    /// Seed.
    pub seed: u64,
    /// Warm-up steps W.
    pub warmup: u64,
    /// p_s, for the models that have it.
    pub ps: Option<f64>,
    /// TOCA's p_ac, for the models that have it.
    pub pac: Option<f64>,
    /// TOCA's p_dc, for the models that have it.
    pub pdc: Option<f64>,
    /// TOCA's H, for the models that have it.
    pub h: Option<f64>,
    /// Vehicle length L in cells.
    pub length: u32,
    /// The brake-light model's p_b, for the models that have it.
    pub pb: Option<f64>,
    /// The brake-light model's interaction horizon h, likewise.
    pub horizon: Option<u32>,
    /// The brake-light model's security gap, likewise.
    pub security_gap: Option<u32>,
    /// Road lanes side by side.
    pub lanes: u32,
    /// The lane-change rules of a multi-lane road (`None` on one lane).
    pub lane_change: Option<LaneChangeRules>,
}

impl PointParams {
    /// The parameters of the point configured as `c`, run with `warmup`
    /// steps of warm-up.
    pub fn new(c: &Config, warmup: u64) -> Self {
        let own = |used: bool, value: f64| used.then_some(value);
        Self {
            model: c.model.name(),
            cells: c.cells,
            vehicles: c.vehicles,
            vmax: c.vmax,
            p0: c.effective_p0().initial(),
            p: c.p.initial(),
            init: c.init.name(),
            init_speed: c.init_speed.name(),
            seed: c.seed,
            warmup,
            ps: own(c.model.has_ps(), c.extra.ps),
            pac: own(c.model.has_headway(), c.extra.pac),
            pdc: own(c.model.has_headway(), c.extra.pdc),
            h: own(c.model.has_headway(), c.extra.h),
            length: c.extra.length,
            pb: own(c.model.takes(Param::Pb), c.extra.pb),
            horizon: c.model.takes(Param::Horizon).then_some(c.extra.horizon),
            security_gap: c
                .model
                .takes(Param::SecurityGap)
                .then_some(c.extra.security_gap),
            lanes: c.extra.road_lanes,
            lane_change: (c.extra.road_lanes > 1).then_some(c.extra.lane_change),
        }
    }

    /// The legend of the parameter set, `MODEL K=.. vmax=.. p0=.. p=..`,
    /// `L=..` for vehicles longer than one cell, then `more` (what the
    /// table tells sets apart by beyond these), then the model's own
    /// parameters.
    pub fn label(&self, more: &str) -> String {
        let mut label = format!(
            "{} K={} vmax={} p0={} p={}",
            self.model, self.cells, self.vmax, self.p0, self.p
        );
        if self.length > 1 {
            let _ = write!(label, " L={}", self.length);
        }
        if let Some(r) = &self.lane_change {
            let _ = write!(label, " lanes={} {}", self.lanes, r.mode.name());
            let base = LaneChangeRules::default();
            if r.ell_plus != base.ell_plus {
                let _ = write!(label, " l=v+{}", r.ell_plus);
            }
            if let Some(back) = r.ell_o_back {
                let _ = write!(label, " l_o,back={back}");
            }
            if r.p_change != base.p_change {
                let _ = write!(label, " p_change={}", r.p_change);
            }
        }
        label.push_str(more);
        let whole = |v: Option<u32>| v.map(f64::from);
        for (name, v) in [
            ("ps", self.ps),
            ("pac", self.pac),
            ("pdc", self.pdc),
            ("H", self.h),
            ("pb", self.pb),
            ("horizon", whole(self.horizon)),
            ("gap", whole(self.security_gap)),
        ] {
            if let Some(v) = v {
                let _ = write!(label, " {name}={v}");
            }
        }
        label
    }
}

/// Most bins of a density profile: a road of more cells is binned, so a
/// profile stays a few kilobytes whatever the road (and so do the
/// partials that carry it).
pub const PROFILE_BINS: u64 = 200;

/// The bins of the density profile of a road of `cells` cells: one per
/// cell up to [`PROFILE_BINS`]; cell x falls into bin `x * bins / cells`.
pub fn profile_bins(cells: u64) -> u64 {
    cells.min(PROFILE_BINS)
}

/// What an open-road point measures beyond its averages, over the
/// measured steps, as exact counts (so shards merge them exactly).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenMeasure {
    /// Vehicles that entered the road.
    pub entered: u64,
    /// Vehicles that drove off its end.
    pub left: u64,
    /// Vehicle fronts in each bin of cells ([`profile_bins`]), summed over
    /// the measured steps; empty unless the point's profile was asked for
    /// (and on a multi-lane road, whose profiles are its road lanes').
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub profile: Vec<u64>,
    /// On a multi-lane road, each road lane's own counts, rightmost first
    /// (`entered` and `left` above are their sums); empty on one road
    /// lane, whose partials read as before.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lanes: Vec<OpenMeasure>,
}

/// Counts entries, exits and the profile of an open road after each step
/// past the warm-up. Allocation-free per step.
struct OpenObserver {
    warmup: u64,
    /// `Ring::next_id` after the step seen last: an entrant takes the next.
    next_id: u64,
    measure: OpenMeasure,
}

impl OpenObserver {
    /// An observer of `ring` at step 0, for a point measured after `warmup`.
    fn new<R: RuleSet>(ring: &Ring<R>, warmup: u64, profile: bool) -> Option<Self> {
        ring.is_open().then(|| Self {
            warmup,
            next_id: ring.next_id(),
            measure: OpenMeasure {
                profile: if profile {
                    vec![0; profile_bins(u64::from(ring.cells())) as usize]
                } else {
                    Vec::new()
                },
                ..OpenMeasure::default()
            },
        })
    }

    /// Takes in the step the ring is at (step 0 only sets the start).
    fn observe<R: RuleSet>(&mut self, ring: &Ring<R>) {
        let id = ring.next_id();
        if ring.step_count() > self.warmup {
            let m = &mut self.measure;
            m.entered += id - self.next_id;
            m.left += ring.exited().len() as u64;
            if !m.profile.is_empty() {
                let (bins, cells) = (m.profile.len() as u64, u64::from(ring.cells()));
                for &x in ring.view().positions {
                    m.profile[(u64::from(x) * bins / cells) as usize] += 1;
                }
            }
        }
        self.next_id = id;
    }
}

/// Where and how a sweep records its points.
#[derive(Debug, Clone)]
pub struct RecordTo {
    /// Folder of the recordings.
    pub dir: PathBuf,
    /// Recorder options.
    pub options: tca_record::Options,
    /// Record again the points whose existing files do not match (--force).
    pub redo: bool,
    /// The `tca.run` metadata of a point's recording, from its
    /// configuration, warm-up and steps: the caller names the tool.
    pub run_info: fn(&Config, u64, u64) -> tca_record::RunInfo,
}

/// The file name of a point's recording: every parameter that varies in a
/// sweep, so names are unique within a study and sort by density (a
/// multi-lane road's road lanes and lane-change rules too). The
/// brake-light model's p_b, horizon and security gap are named only when
/// one of them is not its published value, so the names of its sweeps
/// that could not vary them are what they were.
pub fn recording_name(c: &Config) -> String {
    let mut own = String::new();
    if let Some(road) = c.extra.open {
        let _ = write!(own, "_alpha-{}_beta-{}", road.alpha, road.beta);
    }
    if c.model.has_ps() {
        let _ = write!(own, "_ps-{}", c.extra.ps);
    }
    if c.model.has_headway() {
        let _ = write!(
            own,
            "_pac-{}_pdc-{}_h-{}",
            c.extra.pac, c.extra.pdc, c.extra.h
        );
    }
    let published = ExtraParams::default();
    let (pb, horizon, gap) = (c.extra.pb, c.extra.horizon, c.extra.security_gap);
    if c.model.takes(Param::Pb)
        && (pb, horizon, gap) != (published.pb, published.horizon, published.security_gap)
    {
        let _ = write!(own, "_pb-{pb}_horizon-{horizon}_gap-{gap}");
    }
    if c.extra.road_lanes > 1 {
        let _ = write!(
            own,
            "_lanes-{}-{}",
            c.extra.road_lanes,
            c.extra.lane_change.mode.name()
        );
    }
    format!(
        "{}_K{}_vmax{}_p0-{}_p-{}{own}_{}-{}_seed{}_N{:0width$}.mcap",
        c.model.name(),
        c.cells,
        c.vmax,
        c.effective_p0().initial(),
        c.p.initial(),
        c.init.name(),
        c.init_speed.name(),
        c.seed,
        c.vehicles,
        // N is padded to the road's size in cells, so names sort by N.
        width = c
            .cells
            .saturating_mul(u64::from(c.extra.road_lanes.max(1)))
            .to_string()
            .len()
    )
}

/// Runs a freshly built ring of any model, recording it when given a
/// recorder; on an open road also counts entries and exits (and the
/// profile when `profile`).
struct Simulate<'a> {
    warmup: u64,
    steps: u64,
    profile: bool,
    recorder: Option<&'a mut Recorder>,
}

impl RingVisitor for Simulate<'_> {
    type Output = Result<(Averages, Option<OpenMeasure>), tca_record::RecordError>;

    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        let mut open = OpenObserver::new(&ring, self.warmup, self.profile);
        let Some(recorder) = self.recorder else {
            let averages = tca_sim::run(&mut ring, self.warmup, self.steps, |ring, _| {
                if let Some(o) = &mut open {
                    o.observe(ring);
                }
                true
            });
            return Ok((averages, open.map(|o| o.measure)));
        };
        let never = std::sync::atomic::AtomicBool::new(false);
        // The recorder asks for the probabilities in force once per step
        // (and at step 0), with the ring: the one place a recorded run lets
        // the open road be observed.
        let outcome = tca_record::record_run_with(
            recorder,
            &mut ring,
            self.warmup,
            self.steps,
            &never,
            |_| {},
            |ring| {
                if let Some(o) = &mut open {
                    o.observe(ring);
                }
                (ring.rule().current_p(), ring.rule().current_p0())
            },
        )?;
        Ok((outcome.averages, open.map(|o| o.measure)))
    }
}

/// Runs a freshly built multi-lane road of any model, recording it when
/// given a recorder: the whole road's averages and each road lane's; on
/// open roads also each road lane's entries, exits (and profile when
/// `profile`), counted as on one lane.
struct SimulateRoad<'a> {
    warmup: u64,
    steps: u64,
    profile: bool,
    recorder: Option<&'a mut Recorder>,
}

/// What a multi-lane point measures.
type RoadMeasured = (Averages, LaneAverages, Option<OpenMeasure>);

impl RoadVisitor for SimulateRoad<'_> {
    type Output = Result<RoadMeasured, tca_record::RecordError>;

    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Self::Output {
        let mut open: Option<Vec<OpenObserver>> = road
            .lanes()
            .iter()
            .map(|ring| OpenObserver::new(ring, self.warmup, self.profile))
            .collect();
        let mut observe = |road: &MultiLane<R>| {
            if let Some(observers) = &mut open {
                for (o, ring) in observers.iter_mut().zip(road.lanes()) {
                    o.observe(ring);
                }
            }
        };
        let (averages, lanes) = match self.recorder {
            None => tca_sim::run_road(&mut road, self.warmup, self.steps, |road, _| {
                observe(road);
                true
            }),
            Some(recorder) => {
                let never = std::sync::atomic::AtomicBool::new(false);
                let outcome = tca_record::record_road(
                    recorder,
                    &mut road,
                    (self.warmup, self.steps),
                    &never,
                    observe,
                )?;
                (outcome.outcome.averages, outcome.lanes)
            }
        };
        let open = open.map(|observers| {
            let lanes: Vec<OpenMeasure> = observers.into_iter().map(|o| o.measure).collect();
            OpenMeasure {
                entered: lanes.iter().map(|l| l.entered).sum(),
                left: lanes.iter().map(|l| l.left).sum(),
                profile: Vec::new(),
                lanes,
            }
        });
        Ok((averages, lanes, open))
    }
}

/// Continues a killed multi-lane point's recording (see [`crate::resume`]).
struct ResumeRoad<'a> {
    partial: &'a crate::resume::Partial,
    recorder: &'a mut Recorder,
}

impl RoadVisitor for ResumeRoad<'_> {
    type Output = Result<(Averages, LaneAverages)>;

    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Self::Output {
        let never = std::sync::atomic::AtomicBool::new(false);
        let outcome = self
            .partial
            .resume_road(self.recorder, &mut road, &never, |_| {})?;
        Ok((outcome.outcome.averages, outcome.lanes))
    }
}

/// The recorder of a point's file.
type Recorder = tca_record::Recorder<std::io::BufWriter<std::fs::File>>;

/// Continues a killed point's recording (see [`crate::resume`]).
struct Resume<'a> {
    partial: &'a crate::resume::Partial,
    recorder: &'a mut Recorder,
}

impl RingVisitor for Resume<'_> {
    type Output = Result<Averages>;

    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        let never = std::sync::atomic::AtomicBool::new(false);
        let outcome = self
            .partial
            .resume(self.recorder, &mut ring, &never, |_| {})?;
        Ok(outcome.averages)
    }
}

/// The partial recording a killed sweep left for the point recorded at
/// `path`, if there is one this sweep can continue: of a process no longer
/// running, with the configuration, warm-up, steps and recorder options
/// this sweep would record.
fn resumable(
    path: &Path,
    config: &Config,
    (warmup, steps): (u64, u64),
    options: &tca_record::Options,
) -> Option<crate::resume::Partial> {
    // A continued recording rebuilds the averages from /tca/metrics, which
    // do not count entries and exits: an open-road point is recorded anew.
    if config.extra.open.is_some() {
        return None;
    }
    let source = crate::resume::find_source(path).ok()?;
    if source.file == source.out {
        return None;
    }
    let partial = crate::resume::Partial::read(&source.file).ok()?;
    let run = &partial.run;
    let chunks = tca_schema::run::ChunkLayout {
        compression: options.compression.name().to_string(),
        level: options.compression_level,
        size: options.chunk_size,
    };
    let same = run.config == tca_record::run_config(config)
        && (run.warmup, run.steps) == (warmup, steps)
        && run.encoding == tca_record::message_encoding(options.encoding)
        && run.time_offset_ns == options.time_offset_ns
        && run.ring_every == options.ring_every
        && run.spacetime_every == options.spacetime_every
        && run
            .spacetime
            .is_none_or(|st| st.rows == u64::from(options.spacetime_rows))
        && run.chunks.as_ref() == Some(&chunks);
    same.then_some(partial)
}

/// Runs one point on the current thread, recording it when asked. A
/// recording is written under its partial name and renamed once finished
/// (see `output`), so a file under its final name is complete; one that
/// [`verify_recordings`] found to match is kept (`keep`), and the point
/// only re-simulated (it is deterministic) for its averages.
pub fn run_point(
    point: &Point,
    warmup: u64,
    steps: u64,
    record: Option<&RecordTo>,
    keep: bool,
) -> Result<PointResult> {
    let config = &point.config;
    let result = |(averages, open, lanes): Measured| PointResult {
        point: point.clone(),
        averages,
        open,
        lanes,
    };
    let target = match record {
        Some(rec) if !keep => Some((rec, rec.dir.join(recording_name(config)))),
        _ => None,
    };
    let Some((rec, path)) = target else {
        return Ok(result(simulate(point, (warmup, steps), None)?));
    };
    // A killed sweep's partial recording of the point is continued.
    let partial = resumable(&path, config, (warmup, steps), &rec.options);
    // Only a file verify_recordings found wrong is there, and only with --force.
    let (out, file) = output::Output::create(&path, rec.redo)?;
    type Failure = Box<dyn std::error::Error + Send + Sync>;
    let measured = (|| -> std::result::Result<Measured, Failure> {
        let file = std::io::BufWriter::with_capacity(1 << 16, file);
        let info = (rec.run_info)(config, warmup, steps);
        let (recorder, measured) = match &partial {
            Some(partial) => {
                let mut recorder =
                    tca_record::Recorder::resuming(file, &rec.options, &info, &partial.resumed())?;
                let measured = if config.extra.road_lanes > 1 {
                    let visit = ResumeRoad {
                        partial,
                        recorder: &mut recorder,
                    };
                    let (averages, lanes) = config.with_road(visit)??;
                    (averages, None, Some(lanes))
                } else {
                    let visit = Resume {
                        partial,
                        recorder: &mut recorder,
                    };
                    (config.with_ring(visit)??, None, None)
                };
                (recorder, measured)
            }
            None => {
                let mut recorder = tca_record::Recorder::new(file, &rec.options, &info)?;
                let measured = simulate(point, (warmup, steps), Some(&mut recorder))?;
                (recorder, measured)
            }
        };
        finish(recorder, measured.0)?;
        Ok(measured)
    })();
    match measured {
        Ok(measured) => {
            out.commit()?;
            if let Some(p) = &partial {
                // Everything it held is in the finished file now.
                let _ = std::fs::remove_file(&p.file);
            }
            Ok(result(measured))
        }
        // Each error's message holds its cause: a chain would repeat it.
        Err(e) => Err(failed(format!("recording {}: {e}", path.display()))),
    }
}

/// What a point measures: its averages, an open road's counts, and a
/// multi-lane road's averages per road lane.
type Measured = (Averages, Option<OpenMeasure>, Option<LaneAverages>);

/// Simulates a point from step 0, into `recorder` when given one.
fn simulate(
    point: &Point,
    (warmup, steps): (u64, u64),
    recorder: Option<&mut Recorder>,
) -> Result<Measured> {
    let config = &point.config;
    let refused = |e: tca_sim::ParamError| usage(format!("sweep: {e}"));
    let recording = |e: tca_record::RecordError| failed(e.to_string());
    if config.extra.road_lanes > 1 {
        let visit = SimulateRoad {
            warmup,
            steps,
            profile: point.profile,
            recorder,
        };
        let (averages, lanes, open) = config
            .with_road(visit)
            .map_err(refused)?
            .map_err(recording)?;
        return Ok((averages, open, Some(lanes)));
    }
    let visit = Simulate {
        warmup,
        steps,
        profile: point.profile,
        recorder,
    };
    let (averages, open) = config
        .with_ring(visit)
        .map_err(refused)?
        .map_err(recording)?;
    Ok((averages, open, None))
}

/// Writes a point's summary section and syncs its file.
fn finish(
    recorder: Recorder,
    averages: Averages,
) -> std::result::Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let summary = tca_record::Summary {
        averages,
        interrupted: false,
    };
    let mut file = recorder.finish(&summary)?;
    std::io::Write::flush(&mut file)?;
    file.get_ref().sync_all()?;
    Ok(())
}

/// Why the recording at `path` cannot stand for this point, if it cannot:
/// it must be finished, not interrupted, and carry in `tca.run` the same
/// configuration (model, K, N, seed, every parameter), warm-up, steps,
/// recorder options, generator and schema version a new one would.
pub fn verify_recording(
    path: &Path,
    config: &Config,
    warmup: u64,
    steps: u64,
    options: &tca_record::Options,
) -> Result<(), String> {
    use tca_schema::metadata::{self, key};
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let (mut run, mut summary) = (None, None);
    let pass = tca_check::read_records(
        std::io::BufReader::new(file),
        &tca_check::ReadOptions::for_len(meta.len()),
        |r| {
            if let mcap::records::Record::Metadata(m) = r {
                if m.name == metadata::RUN {
                    run = Some(m.metadata);
                } else if m.name == metadata::SUMMARY {
                    summary = Some(m.metadata);
                }
            }
            std::ops::ControlFlow::Continue(())
        },
    );
    match pass.ending {
        tca_check::Ending::Complete => {}
        tca_check::Ending::Truncated => return Err("cut short (not a finished recording)".into()),
        tca_check::Ending::Broken(why) | tca_check::Ending::Io(why) => {
            return Err(format!("unreadable ({why})"));
        }
        tca_check::Ending::Stopped => return Err("unreadable".into()),
    }
    let run = run.ok_or("no tca.run metadata")?;
    let summary = summary.ok_or("no tca.summary metadata")?;
    if summary.get(key::INTERRUPTED).map(String::as_str) != Some("false") {
        return Err("marked interrupted".into());
    }
    let run = tca_schema::run::RunMetadata::from_metadata(&run).map_err(|e| e.to_string())?;
    // What a new recording of this point would say, compared as the
    // schema's values: the configuration as the recorder writes it.
    let config_want = tca_record::run_config(config);
    let json = |c: &tca_schema::run::RunConfig| serde_json::to_string(c).unwrap_or_default();
    let scheme = |s: Option<tca_schema::run::UpdateScheme>| s.map_or("(none)", |s| s.name());
    let checks = [
        same(
            key::SCHEMA_VERSION,
            run.schema_version,
            tca_schema::SCHEMA_VERSION,
        ),
        (
            key::CONFIG,
            run.config == config_want,
            json(&run.config),
            json(&config_want),
        ),
        (
            key::SCHEME,
            run.scheme == Some(tca_record::model_names(config.model).1),
            scheme(run.scheme).to_string(),
            scheme(Some(tca_record::model_names(config.model).1)).to_string(),
        ),
        same(
            key::RNG_ALGORITHM,
            run.rng_algorithm.as_str(),
            tca_sim::RNG_ALGORITHM,
        ),
        same(key::WARMUP, run.warmup, warmup),
        same(key::STEPS, run.steps, steps),
        (
            key::ENCODING,
            run.encoding == tca_record::message_encoding(options.encoding),
            run.encoding.name().to_string(),
            options.encoding.name().to_string(),
        ),
        same(
            key::TIME_OFFSET_NS,
            run.time_offset_ns,
            options.time_offset_ns,
        ),
        same(key::RING_EVERY, run.ring_every, options.ring_every),
        same(
            key::SPACETIME_EVERY,
            run.spacetime_every,
            options.spacetime_every,
        ),
    ];
    for (k, same, have, want) in checks {
        if !same {
            let shown = |v: &str| {
                if v.len() > 60 {
                    format!("{}...", &v[..v.floor_char_boundary(60)])
                } else {
                    v.to_string()
                }
            };
            return Err(format!(
                "made with {k} = {}, this sweep has {}",
                shown(&have),
                shown(&want)
            ));
        }
    }
    Ok(())
}

/// One check of [`verify_recording`]'s: `key` with the value a recording
/// has and the one this sweep wants, compared as values and shown as
/// they are written.
fn same<T: PartialEq + std::fmt::Display>(
    key: &str,
    have: T,
    want: T,
) -> (&str, bool, String, String) {
    (key, have == want, have.to_string(), want.to_string())
}

/// Prepares `--record DIR` for a (resumed) sweep: removes partial files of
/// writers that are gone, and verifies every recording already under a
/// point's name. Returns, per point, whether its file is kept. A file that
/// does not match is refused, naming it and why, unless `rec.redo`; then it
/// is recorded again.
pub fn verify_recordings(points: &[Point], study: &Study, rec: &RecordTo) -> Result<Vec<bool>> {
    std::fs::create_dir_all(&rec.dir)
        .map_err(|e| output::io_error("cannot create folder", &rec.dir, &e))?;
    remove_dead_partials(&rec.dir, points, study, rec);
    let checks: Vec<Option<Result<(), String>>> = points
        .par_iter()
        .map(|p| {
            let path = rec.dir.join(recording_name(&p.config));
            std::fs::symlink_metadata(&path).ok().map(|_| {
                verify_recording(&path, &p.config, study.warmup, study.steps, &rec.options)
            })
        })
        .collect();
    let bad: Vec<String> = points
        .iter()
        .zip(&checks)
        .filter_map(|(p, c)| match c {
            Some(Err(why)) => Some(format!("{}: {why}", recording_name(&p.config))),
            _ => None,
        })
        .collect();
    if !bad.is_empty() {
        let list = bad[..bad.len().min(5)].join("; ");
        let more = if bad.len() > 5 {
            format!("; and {} more", bad.len() - 5)
        } else {
            String::new()
        };
        if !rec.redo {
            return Err(usage(format!(
                "{} in {} cannot be resumed from: {list}{more}; pass --force to record them again",
                count(bad.len() as u64, "recording"),
                rec.dir.display()
            )));
        }
        eprintln!(
            "recording again {} whose files in {} do not match: {list}{more}",
            count(bad.len() as u64, "point"),
            rec.dir.display()
        );
    }
    let kept = checks.iter().filter(|c| matches!(c, Some(Ok(())))).count();
    if kept > 0 {
        eprintln!(
            "keeping {kept} complete recordings of this sweep in {}",
            rec.dir.display()
        );
    }
    Ok(checks.iter().map(|c| matches!(c, Some(Ok(())))).collect())
}

/// Removes `.NAME.partial-PID` files of the points' names whose writer is
/// gone: its process is not running here and nobody holds the name's lock
/// (a writer on another machine sharing the folder holds it); and the
/// `.NAME.lock` files such writers left.
fn remove_dead_partials(dir: &Path, points: &[Point], study: &Study, rec: &RecordTo) {
    let by_name: std::collections::HashMap<String, &Point> = points
        .iter()
        .map(|p| (recording_name(&p.config), p))
        .collect();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let file_name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = file_name.strip_prefix('.') else {
            continue;
        };
        // A lock file a killed writer left: taking and releasing the lock
        // removes it (a live writer's lock cannot be taken).
        if let Some(name) = rest.strip_suffix(".lock")
            && by_name.contains_key(name)
        {
            drop(output::Lock::take(&dir.join(name)));
            continue;
        }
        let Some((name, pid)) = rest.rsplit_once(".partial-") else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if !by_name.contains_key(name) || pid == std::process::id() || output::pid_alive(pid) {
            continue;
        }
        // Kept for the point to continue (see `resumable`) if this sweep
        // can resume it.
        let steps = (study.warmup, study.steps);
        if resumable(&dir.join(name), &by_name[name].config, steps, &rec.options).is_some() {
            continue;
        }
        let Ok(_lock) = output::Lock::take(&dir.join(name)) else {
            continue;
        };
        if std::fs::remove_file(entry.path()).is_ok() {
            removed += 1;
        }
    }
    if removed > 0 {
        eprintln!(
            "removed {removed} partial recordings left in {} by sweeps that were killed",
            dir.display()
        );
    }
}

/// Runs `points` on `threads` threads (0: all cores), calling `done` after
/// each point (a progress bar); results in point order. With `record`,
/// complete recordings of the same points are verified first and kept.
pub fn run_points(
    points: &[Point],
    study: &Study,
    threads: usize,
    record: Option<&RecordTo>,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<PointResult>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| failed(format!("cannot start threads: {e}")))?;
    let keep = match record {
        Some(r) => pool.install(|| verify_recordings(points, study, r))?,
        None => vec![false; points.len()],
    };
    pool.install(|| {
        points
            .par_iter()
            .zip(&keep)
            .map(|(p, &keep)| {
                let r = run_point(p, study.warmup, study.steps, record, keep);
                done();
                r
            })
            .collect::<Result<Vec<_>>>()
    })
}
