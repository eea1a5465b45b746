//! `tca sweep`: a grid of runs over densities and parameter lists, in
//! parallel, straight into `fundamental.csv`.
//!
//! The grid is the Cartesian product of models, vmax, p0, p, initial
//! conditions, seeds and densities. Points are numbered in that order
//! (density fastest); results are written in point order, so the output is
//! the same whatever the thread count.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tca_sim::{
    Averages, Config, ExtraParams, Given, Init, InitSpeed, Model, Param, ParamError, Ring,
    RingVisitor, RuleSet, Schedule,
};

use crate::error::{CliResult, usage};
use crate::output;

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
    /// every vehicle count 1..=K.
    pub densities: String,
    /// Maximum speeds.
    pub vmax: Vec<u32>,
    /// Slow-to-start probabilities (vdr, vdr-cc; the other models ignore them).
    pub p0: Vec<f64>,
    /// Slowdown probabilities.
    pub p: Vec<f64>,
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
}

impl Default for Study {
    fn default() -> Self {
        Self {
            models: vec![Model::Vdr],
            cells: 300,
            densities: "0.02:1.0:0.02".into(),
            vmax: vec![5],
            p0: vec![0.5],
            p: vec![0.01],
            init: vec![Init::Random],
            init_speed: vec![InitSpeed::Zero],
            ps: vec![ExtraParams::default().ps],
            pac: vec![ExtraParams::default().pac],
            pdc: vec![ExtraParams::default().pdc],
            h: vec![ExtraParams::default().h],
            seeds: vec![1],
            warmup: 500,
            steps: 10_000,
        }
    }
}

/// `tca sweep` arguments. Flags override the spec file's fields.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// Study spec (TOML, or JSON if the name ends in .json); flags override its fields.
    #[arg(long, value_name = "FILE")]
    pub spec: Option<PathBuf>,
    /// Models, comma separated.
    #[arg(long, value_delimiter = ',', value_parser = crate::run::ModelParser)]
    pub models: Option<Vec<Model>>,
    /// Ring size K.
    #[arg(long)]
    pub cells: Option<u64>,
    /// Densities: FROM:TO:STEP (inclusive), a comma list, or "all" (every N from 1 to K).
    #[arg(long, allow_hyphen_values = true)]
    pub densities: Option<String>,
    /// Maximum speeds, comma separated.
    #[arg(long, value_delimiter = ',')]
    pub vmax: Option<Vec<u32>>,
    /// Slow-to-start probabilities, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub p0: Option<Vec<f64>>,
    /// Slowdown probabilities, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub p: Option<Vec<f64>>,
    /// Initial positions, comma separated (homogeneous, jam, random).
    #[arg(long, value_delimiter = ',', value_parser = parse_init)]
    pub init: Option<Vec<Init>>,
    /// Initial speeds, comma separated (zero, max, random).
    #[arg(long, value_delimiter = ',', value_parser = parse_init_speed)]
    pub init_speed: Option<Vec<InitSpeed>>,
    /// Slow-to-start probabilities p_s (t2-modified, bjh), comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub ps: Option<Vec<f64>>,
    /// TOCA acceleration probabilities p_ac, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub pac: Option<Vec<f64>>,
    /// TOCA deceleration probabilities p_dc, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub pdc: Option<Vec<f64>>,
    /// TOCA time headways H in steps, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub h: Option<Vec<f64>>,
    /// Seeds, comma separated; two or more also write pooled.csv (mean and 95 % interval over seeds).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Warm-up steps W.
    #[arg(long)]
    pub warmup: Option<u64>,
    /// Measured steps T.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Output folder for fundamental.csv and the study.
    #[arg(long, value_name = "DIR", default_value = "sweep")]
    pub out: PathBuf,
    /// Worker threads (0 = all cores). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Also record every point into DIR as one .mcap per point, named from its
    /// parameters (for `tca analyse --batch`). An existing recording is kept
    /// if it is complete and of the same point, steps, warm-up and options;
    /// others are refused, or recorded again with --force.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// With --record: steps between /tca/ring point clouds (0 = none); the
    /// same default as `tca run --out`.
    #[arg(long, default_value_t = tca_record::Options::default().ring_every, requires = "record")]
    pub ring_every: u64,
    /// With --record: steps between /tca/spacetime images (0 = none); the
    /// same default as `tca run --out`, so each row is sent once.
    #[arg(long, default_value_t = tca_record::Options::default().spacetime_every, requires = "record")]
    pub spacetime_every: u64,
    /// Run only shard I of N (points I, I+N, I+2N, ...) into DIR/partials/.
    #[arg(long, value_name = "I/N", value_parser = crate::slurm::parse_shard, conflicts_with = "merge")]
    pub shard: Option<(usize, usize)>,
    /// Merge the partial results of N shards into fundamental.csv; refuses if any is missing.
    #[arg(long, value_name = "N")]
    pub merge: Option<usize>,
    /// Where to run: here, or as a Slurm job array with a dependent merge job.
    #[arg(long, value_enum, default_value = "local")]
    pub engine: crate::slurm::Engine,
    #[command(flatten)]
    pub slurm: crate::slurm::SlurmArgs,
}

/// The choice among `choices` whose name is `s`, or a reason listing them all.
fn named<T: Copy>(
    s: &str,
    what: &str,
    choices: &[T],
    name: fn(T) -> &'static str,
) -> Result<T, String> {
    choices
        .iter()
        .copied()
        .find(|&c| name(c) == s)
        .ok_or_else(|| {
            let names: Vec<&str> = choices.iter().map(|&c| name(c)).collect();
            format!(
                "unknown {what} '{s}' (expected one of {})",
                names.join(", ")
            )
        })
}

fn parse_init(s: &str) -> Result<Init, String> {
    named(
        s,
        "init",
        &[Init::Homogeneous, Init::Jam, Init::Random],
        Init::name,
    )
}

fn parse_init_speed(s: &str) -> Result<InitSpeed, String> {
    named(
        s,
        "init speed",
        &[InitSpeed::Zero, InitSpeed::Max, InitSpeed::Random],
        InitSpeed::name,
    )
}

/// Vehicle counts for a density expression on `cells` cells, ascending and
/// without repeats (two densities that round to the same N are one point).
pub fn vehicle_counts(expr: &str, cells: u64) -> CliResult<Vec<u64>> {
    let bad = |why: String| usage(format!("densities '{expr}': {why}"));
    let density = |e: ParamError| bad(crate::run::param_message(&e, "--density", false));
    let expr = expr.trim();
    let max = crate::limits::MAX_GRID_POINTS;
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
            .collect::<CliResult<_>>()?;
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
            .collect::<CliResult<_>>()?
    } else {
        expr.split(',')
            .map(|s| {
                let k = s
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| bad(format!("'{s}' is not a number")))?;
                tca_sim::vehicles_for_density(k, cells).map_err(density)
            })
            .collect::<CliResult<_>>()?
    };
    counts.sort_unstable();
    counts.dedup();
    if counts.is_empty() {
        return Err(bad("no densities".into()));
    }
    Ok(counts)
}

impl SweepArgs {
    /// The study: the spec file (if any) with the flags on top.
    pub fn study(&self) -> CliResult<Study> {
        let mut s = match &self.spec {
            Some(path) => read_spec(path)?,
            None => Study::default(),
        };
        macro_rules! take {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { s.$f = v.clone(); } )* };
        }
        take!(
            models, cells, densities, vmax, p0, p, init, init_speed, ps, pac, pdc, h, seeds,
            warmup, steps
        );
        Ok(s)
    }
}

/// Adds to the help of every flag a spec file may also set its default,
/// `Study::default()`'s value: the flags are `Option`s (so that only flags
/// given override the spec), which clap cannot show a default for.
pub fn show_defaults(mut cmd: clap::Command) -> clap::Command {
    let Ok(toml::Value::Table(defaults)) = toml::Value::try_from(Study::default()) else {
        return cmd;
    };
    for (field, value) in defaults {
        if !cmd.get_arguments().any(|a| a.get_id() == field.as_str()) {
            continue;
        }
        let shown = match value {
            toml::Value::Array(items) => items
                .iter()
                .map(|v| match v {
                    toml::Value::String(s) => s.clone(),
                    other => other.to_string(),
                })
                .collect::<Vec<_>>()
                .join(","),
            toml::Value::String(s) => s,
            other => other.to_string(),
        };
        cmd = cmd.mut_arg(field, |a| {
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            a.help(format!("{help} [default: {shown}]"))
        });
    }
    cmd
}

impl SweepArgs {
    /// The recording target of `--record`, if any.
    pub fn record_to(&self) -> Option<RecordTo> {
        self.record.as_ref().map(|dir| RecordTo {
            dir: dir.clone(),
            options: tca_record::Options {
                ring_every: self.ring_every,
                spacetime_every: self.spacetime_every,
                ..tca_record::Options::default()
            },
            redo: self.force,
        })
    }
}

/// Reads a study spec; errors name the file and the offending field.
pub fn read_spec(path: &Path) -> CliResult<Study> {
    let text = crate::limits::read_small_file(path, "spec", crate::limits::MAX_SPEC_BYTES)?;
    let json = path.extension().is_some_and(|e| e == "json");
    let parsed = if json {
        serde_json::from_str(&text).map_err(|e| e.to_string())
    } else {
        toml::from_str(&text).map_err(|e| {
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
        })
    };
    parsed.map_err(|e| usage(format!("spec {}: {e}", path.display())))
}

/// One point of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Position in the grid's order.
    pub index: usize,
    /// The run's configuration.
    pub config: Config,
}

impl Study {
    /// Every point of the grid, validated, in grid order.
    pub fn points(&self) -> CliResult<Vec<Point>> {
        let lists: [(&str, usize); 11] = [
            ("models", self.models.len()),
            ("vmax", self.vmax.len()),
            ("p0", self.p0.len()),
            ("p", self.p.len()),
            ("init", self.init.len()),
            ("init_speed", self.init_speed.len()),
            ("ps", self.ps.len()),
            ("pac", self.pac.len()),
            ("pdc", self.pdc.len()),
            ("h", self.h.len()),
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
        let counts = vehicle_counts(&self.densities, self.cells)?;
        // Unused parameters collapse to one value per model, so this bounds
        // the grid from above.
        let grid = lists.iter().fold(counts.len() as u64, |n, (_, len)| {
            n.saturating_mul(*len as u64)
        });
        if grid > crate::limits::MAX_GRID_POINTS {
            return Err(usage(format!(
                "sweep: the grid has up to {grid} points, more than the limit of {}",
                crate::limits::MAX_GRID_POINTS
            )));
        }
        let fail = |e: ParamError| usage(format!("sweep: {e}"));
        // Every value is checked, also one of a parameter no model of the
        // study takes, so a bad value never goes unnoticed.
        for (param, list) in [
            (Param::P0, &self.p0),
            (Param::P, &self.p),
            (Param::Ps, &self.ps),
            (Param::Pac, &self.pac),
            (Param::Pdc, &self.pdc),
            (Param::H, &self.h),
        ] {
            for &v in list {
                param.check_real(v).map_err(fail)?;
            }
        }
        // A parameter a model does not take is not given (its default
        // applies), once, so the grid has no duplicate points.
        let given = |takes: bool, list: &[f64]| -> Vec<Option<f64>> {
            if takes {
                list.iter().copied().map(Some).collect()
            } else {
                vec![None]
            }
        };
        let mut points = Vec::new();
        for &model in &self.models {
            let ps_list = given(model.has_ps(), &self.ps);
            let pac_list = given(model.has_headway(), &self.pac);
            let pdc_list = given(model.has_headway(), &self.pdc);
            let h_list = given(model.has_headway(), &self.h);
            let p_list = given(model.has_p(), &self.p);
            let p0_list = given(model.has_p0(), &self.p0);
            let mut extras = Vec::new();
            for &ps in &ps_list {
                for &pac in &pac_list {
                    for &pdc in &pdc_list {
                        for &h in &h_list {
                            extras.push(Given {
                                ps,
                                pac,
                                pdc,
                                h,
                                ..Given::default()
                            });
                        }
                    }
                }
            }
            for &vmax in &self.vmax {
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
                            for &init in &self.init {
                                for &init_speed in &self.init_speed {
                                    for &seed in &self.seeds {
                                        for &vehicles in &counts {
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
                                                extra: own.extra,
                                            };
                                            config.validate().map_err(fail)?;
                                            points.push(Point {
                                                index: points.len(),
                                                config,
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
        Ok(points)
    }
}

/// The measured result of one point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointResult {
    /// The point.
    pub point: Point,
    /// Its averages over the measured steps.
    pub averages: Averages,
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
}

/// The file name of a point's recording: every parameter that varies in a
/// sweep, so names are unique within a study and sort by density.
pub fn recording_name(c: &Config) -> String {
    let mut own = String::new();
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
        width = c.cells.to_string().len()
    )
}

/// Runs a freshly built ring of any model, recording it when given a recorder.
struct Simulate<'a> {
    warmup: u64,
    steps: u64,
    recorder: Option<&'a mut tca_record::Recorder<std::io::BufWriter<std::fs::File>>>,
}

impl RingVisitor for Simulate<'_> {
    type Output = Result<Averages, tca_record::RecordError>;

    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        let Some(recorder) = self.recorder else {
            return Ok(tca_sim::run(&mut ring, self.warmup, self.steps, |_, _| {
                true
            }));
        };
        let never = std::sync::atomic::AtomicBool::new(false);
        let outcome =
            tca_record::record_run(recorder, &mut ring, self.warmup, self.steps, &never, |_| {})?;
        Ok(outcome.averages)
    }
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
) -> CliResult<PointResult> {
    let config = &point.config;
    let target = match record {
        Some(rec) if !keep => Some((rec, rec.dir.join(recording_name(config)))),
        _ => None,
    };
    let Some((rec, path)) = target else {
        let visit = Simulate {
            warmup,
            steps,
            recorder: None,
        };
        let averages = config
            .with_ring(visit)
            .map_err(|e| usage(format!("sweep: {e}")))?
            .map_err(anyhow::Error::from)?;
        return Ok(PointResult {
            point: point.clone(),
            averages,
        });
    };
    // Only a file verify_recordings found wrong is there, and only with --force.
    let (out, file) = output::Output::create(&path, rec.redo)?;
    let result = (|| -> anyhow::Result<Averages> {
        let file = std::io::BufWriter::with_capacity(1 << 16, file);
        let info = crate::record::run_info(config, warmup, steps);
        let mut recorder = tca_record::Recorder::new(file, &rec.options, &info)?;
        let visit = Simulate {
            warmup,
            steps,
            recorder: Some(&mut recorder),
        };
        let averages = config.with_ring(visit)??;
        let summary = tca_record::Summary {
            averages,
            interrupted: false,
        };
        let mut file = recorder.finish(&summary)?;
        std::io::Write::flush(&mut file)?;
        file.get_ref().sync_all()?;
        Ok(averages)
    })();
    match result {
        Ok(averages) => {
            out.commit()?;
            Ok(PointResult {
                point: point.clone(),
                averages,
            })
        }
        // Each error's message holds its cause: a chain would repeat it.
        Err(e) => Err(anyhow::anyhow!("recording {}: {e}", path.display()).into()),
    }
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
    let config_json = serde_json::to_string(config).map_err(|e| e.to_string())?;
    let expected = [
        (key::SCHEMA_VERSION, tca_schema::SCHEMA_VERSION.to_string()),
        (key::CONFIG, config_json),
        (key::RNG_ALGORITHM, tca_sim::RNG_ALGORITHM.to_string()),
        (key::WARMUP, warmup.to_string()),
        (key::STEPS, steps.to_string()),
        (key::ENCODING, options.encoding.name().to_string()),
        (key::TIME_OFFSET_NS, options.time_offset_ns.to_string()),
        (key::RING_EVERY, options.ring_every.to_string()),
        (key::SPACETIME_EVERY, options.spacetime_every.to_string()),
    ];
    for (k, want) in expected {
        let have = run.get(k).map(String::as_str).unwrap_or("(none)");
        if have != want {
            let shown = |v: &str| {
                if v.len() > 60 {
                    format!("{}...", &v[..v.floor_char_boundary(60)])
                } else {
                    v.to_string()
                }
            };
            return Err(format!(
                "made with {k} = {}, this sweep has {}",
                shown(have),
                shown(&want)
            ));
        }
    }
    Ok(())
}

/// Prepares `--record DIR` for a (resumed) sweep: removes partial files of
/// writers that are gone, and verifies every recording already under a
/// point's name. Returns, per point, whether its file is kept. A file that
/// does not match is refused, naming it and why, unless `rec.redo`; then it
/// is recorded again.
pub fn verify_recordings(points: &[Point], study: &Study, rec: &RecordTo) -> CliResult<Vec<bool>> {
    std::fs::create_dir_all(&rec.dir)
        .map_err(|e| output::io_error("cannot create folder", &rec.dir, &e))?;
    remove_dead_partials(&rec.dir, points);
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
                crate::words::count(bad.len() as u64, "recording"),
                rec.dir.display()
            )));
        }
        eprintln!(
            "recording again {} whose files in {} do not match: {list}{more}",
            crate::words::count(bad.len() as u64, "point"),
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
fn remove_dead_partials(dir: &Path, points: &[Point]) {
    let names: std::collections::HashSet<String> =
        points.iter().map(|p| recording_name(&p.config)).collect();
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
            && names.contains(name)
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
        if !names.contains(name) || pid == std::process::id() || output::pid_alive(pid) {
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

/// The header of `fundamental.csv`.
pub const CSV_HEADER: &str = "model,cells,vehicles,density,vmax,p0,p,init,init_speed,seed,warmup,steps,mean_speed,mean_speed_std,flow,flow_std,stopped_fraction,ps,pac,pdc,h,flow_se,mean_speed_se";

/// One row of `fundamental.csv`.
pub fn csv_row(r: &PointResult, warmup: u64, out: &mut String) {
    let c = &r.point.config;
    let a = &r.averages;
    let _ = writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        c.model.name(),
        c.cells,
        c.vehicles,
        c.vehicles as f64 / c.cells as f64,
        c.vmax,
        c.effective_p0().initial(),
        c.p.initial(),
        c.init.name(),
        c.init_speed.name(),
        c.seed,
        warmup,
        a.steps,
        a.mean_speed,
        a.mean_speed_std,
        a.flow,
        a.flow_std,
        a.stopped_fraction,
        own(c.model.has_ps(), c.extra.ps),
        own(c.model.has_headway(), c.extra.pac),
        own(c.model.has_headway(), c.extra.pdc),
        own(c.model.has_headway(), c.extra.h),
        a.flow_se.map(|x| x.to_string()).unwrap_or_default(),
        a.mean_speed_se.map(|x| x.to_string()).unwrap_or_default(),
    );
}

/// A model's own parameter for CSV: empty where the model has no such parameter.
fn own(used: bool, value: f64) -> String {
    if used {
        value.to_string()
    } else {
        String::new()
    }
}

/// A progress bar on stderr with an ETA, hidden when `quiet` or when stderr
/// is not a terminal.
pub fn progress(len: u64, quiet: bool, what: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(len),
        if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what}, ETA {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// The study as TOML, with a comment saying how to rerun it.
pub fn study_toml(study: &Study) -> CliResult<String> {
    Ok(format!(
        "# the study this sweep ran; `tca sweep --spec` reruns it\n{}",
        toml::to_string(study).map_err(anyhow::Error::from)?
    ))
}

/// Runs `points` on the pool with a progress bar; results in point order.
pub fn run_points(
    points: &[Point],
    study: &Study,
    threads: usize,
    quiet: bool,
    record: Option<&RecordTo>,
) -> CliResult<Vec<PointResult>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start threads: {e}"))?;
    let keep = match record {
        Some(r) => pool.install(|| verify_recordings(points, study, r))?,
        None => vec![false; points.len()],
    };
    let bar = progress(points.len() as u64, quiet, "points");
    let results = pool.install(|| {
        points
            .par_iter()
            .zip(&keep)
            .map(|(p, &keep)| {
                let r = run_point(p, study.warmup, study.steps, record, keep);
                bar.inc(1);
                r
            })
            .collect::<CliResult<Vec<_>>>()
    });
    bar.finish_and_clear();
    results
}

/// Writes the final outputs of a sweep as one set (see `output`):
/// `fundamental.csv` from rows already in point order, `study.toml` and
/// the diagrams.
pub fn write_outputs(set: output::OutputSet, study: &Study, rows: &[String]) -> CliResult {
    let mut csv = String::with_capacity(128 * (rows.len() + 1));
    csv.push_str(CSV_HEADER);
    csv.push('\n');
    for r in rows {
        csv.push_str(r);
    }
    let stage = set.stage();
    for (name, bytes) in [
        ("fundamental.csv", csv.into_bytes()),
        ("study.toml", study_toml(study)?.into_bytes()),
    ] {
        std::fs::write(stage.join(name), bytes)
            .map_err(|e| output::io_error("cannot write", &stage.join(name), &e))?;
    }
    let pooled = (study.seeds.len() >= 2).then(|| pool(rows));
    if let Some(p) = &pooled {
        let path = stage.join("pooled.csv");
        std::fs::write(&path, pooled_csv(p))
            .map_err(|e| output::io_error("cannot write", &path, &e))?;
    }
    plot_fundamental(stage, rows, pooled.as_deref())?;
    set.commit()
}

/// Columns of `fundamental.csv` that name a point apart from its seed.
const POINT_COLUMNS: [usize; 15] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 17, 18, 19, 20];

/// The header of `pooled.csv`.
pub const POOLED_HEADER: &str = "model,cells,vehicles,density,vmax,p0,p,init,init_speed,warmup,steps,ps,pac,pdc,h,seeds,flow_mean,flow_ci95,mean_speed_mean,mean_speed_ci95";

/// One point pooled over seeds: its columns, flows and speeds per seed.
pub struct Pooled {
    key: Vec<String>,
    flows: Vec<f64>,
    speeds: Vec<f64>,
}

impl Pooled {
    /// Mean and half-width of the 95 % interval (Student's t, n - 1
    /// degrees of freedom) of the per-seed values.
    fn mean_ci(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        if x.len() < 2 {
            return (mean, f64::NAN);
        }
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, t975(x.len() - 1) * (var / n).sqrt())
    }
}

/// The 0.975 quantile of Student's t with `dof` degrees of freedom: exact
/// to 3 decimals from the table up to 30, then the Cornish-Fisher series
/// around the normal quantile (error below 1e-4 there).
fn t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if (1..=30).contains(&dof) {
        return T[dof - 1];
    }
    let (z, v) = (1.959_964f64, dof as f64);
    z + (z.powi(3) + z) / (4.0 * v)
        + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
}

/// Groups `fundamental.csv` rows (point order) by point, in order of first
/// appearance: a function of the rows alone, so merged sweeps pool alike.
pub fn pool(rows: &[String]) -> Vec<Pooled> {
    let mut out: Vec<Pooled> = Vec::new();
    let mut index: std::collections::HashMap<Vec<String>, usize> = Default::default();
    for row in rows {
        let f: Vec<&str> = row.trim_end().split(',').collect();
        let key: Vec<String> = POINT_COLUMNS
            .iter()
            .map(|&i| f.get(i).copied().unwrap_or("").to_string())
            .collect();
        let num = |i: usize| {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let i = *index.entry(key.clone()).or_insert_with(|| {
            out.push(Pooled {
                key,
                flows: Vec::new(),
                speeds: Vec::new(),
            });
            out.len() - 1
        });
        out[i].flows.push(num(14));
        out[i].speeds.push(num(12));
    }
    out
}

fn pooled_csv(points: &[Pooled]) -> String {
    let mut csv = format!("{POOLED_HEADER}\n");
    for p in points {
        let (q, qci) = Pooled::mean_ci(&p.flows);
        let (v, vci) = Pooled::mean_ci(&p.speeds);
        let _ = writeln!(
            csv,
            "{},{},{q},{qci},{v},{vci}",
            p.key.join(","),
            p.flows.len()
        );
    }
    csv
}

/// The files every sweep writes into --out.
pub const OUTPUTS: [&str; 2] = ["fundamental.csv", "study.toml"];

/// The (k, q) and (k, v_s) fundamental diagrams of `fundamental.csv` rows,
/// one curve per parameter set (everything but N), as PNG and SVG. Built
/// from the rows alone, so a merged sweep draws exactly the local plots.
fn plot_fundamental(out: &Path, rows: &[String], pooled: Option<&[Pooled]>) -> CliResult {
    use tca_analyse::plot::{Curve, Lines, lines_png_svg};
    let mut kq: Vec<Curve> = Vec::new();
    let mut kv: Vec<Curve> = Vec::new();
    // With replicates: one curve per parameter set through the means over
    // seeds, with their 95 % intervals; otherwise one curve per seed with
    // 1.96 standard errors of each time average.
    if let Some(points) = pooled {
        for p in points {
            let k = &p.key;
            let mut label = format!("{} K={} vmax={} p0={} p={}", k[0], k[1], k[4], k[5], k[6]);
            for (name, i) in [("ps", 11), ("pac", 12), ("pdc", 13), ("H", 14)] {
                if !k[i].is_empty() {
                    label.push_str(&format!(" {name}={}", k[i]));
                }
            }
            label.push_str(&format!(
                " {}/{}, mean of {} seeds",
                k[7],
                k[8],
                p.flows.len()
            ));
            let i = match kq.iter().position(|c| c.label == label) {
                Some(i) => i,
                None => {
                    for c in [&mut kq, &mut kv] {
                        c.push(Curve {
                            label: label.clone(),
                            points: Vec::new(),
                            errors: Vec::new(),
                        });
                    }
                    kq.len() - 1
                }
            };
            let density = k[3].parse::<f64>().unwrap_or(f64::NAN);
            let (q, qci) = Pooled::mean_ci(&p.flows);
            let (v, vci) = Pooled::mean_ci(&p.speeds);
            kq[i].points.push((density, q * 3600.0));
            kq[i].errors.push(qci * 3600.0);
            kv[i].points.push((density, v));
            kv[i].errors.push(vci);
        }
    }
    for row in rows.iter().filter(|_| pooled.is_none()) {
        let f: Vec<&str> = row.trim_end().split(',').collect();
        let num = |i: usize| {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let mut label = format!("{} K={} vmax={} p0={} p={}", f[0], f[1], f[4], f[5], f[6]);
        for (name, i) in [("ps", 17), ("pac", 18), ("pdc", 19), ("H", 20)] {
            if let Some(v) = f.get(i).filter(|v| !v.is_empty()) {
                label.push_str(&format!(" {name}={v}"));
            }
        }
        label.push_str(&format!(" {}/{} seed {}", f[7], f[8], f[9]));
        let i = match kq.iter().position(|c| c.label == label) {
            Some(i) => i,
            None => {
                kq.push(Curve {
                    label: label.clone(),
                    points: Vec::new(),
                    errors: Vec::new(),
                });
                kv.push(Curve {
                    label,
                    points: Vec::new(),
                    errors: Vec::new(),
                });
                kq.len() - 1
            }
        };
        kq[i].points.push((num(3), num(14) * 3600.0));
        kq[i].errors.push(1.96 * num(21) * 3600.0);
        kv[i].points.push((num(3), num(12)));
        kv[i].errors.push(1.96 * num(22));
    }
    let chart = |title: &str, y_label: &str, curves: Vec<Curve>| Lines {
        title: title.into(),
        x_label: "Global density k [vehicles/cell]".into(),
        y_label: y_label.into(),
        curves,
    };
    let draw = |stem: &str, lines: &Lines| {
        lines_png_svg(out, stem, lines)
            .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.join(stem).display()))
    };
    draw(
        "fundamental_kq",
        &chart("Fundamental diagram (k, q)", "Flow q [vehicles/h]", kq),
    )?;
    draw(
        "fundamental_kv",
        &chart(
            "Fundamental diagram (k, v_s)",
            "Space-mean speed v_s [cells/s]",
            kv,
        ),
    )?;
    Ok(())
}

/// Runs `tca sweep`.
pub fn run(args: &SweepArgs) -> CliResult {
    crate::limits::threads("--threads", args.threads)?;
    crate::limits::slurm_values(&args.slurm)?;
    let study = args.study()?;
    let points = study.points()?;
    if args.engine == crate::slurm::Engine::Slurm {
        return crate::slurm::submit(args, &study, points.len());
    }
    if let Some(shard) = args.shard {
        return crate::slurm::run_shard(args, &study, &points, shard);
    }
    if let Some(shards) = args.merge {
        return crate::slurm::merge(args, &study, points.len(), shards);
    }
    let csv_path = args.out.join("fundamental.csv");
    let set = output::OutputSet::begin(&args.out, args.force, "sweep", &OUTPUTS)?;
    let results = run_points(
        &points,
        &study,
        args.threads,
        args.quiet,
        args.record_to().as_ref(),
    )?;
    let rows: Vec<String> = results
        .iter()
        .map(|r| {
            let mut row = String::new();
            csv_row(r, study.warmup, &mut row);
            row
        })
        .collect();
    write_outputs(set, &study, &rows)?;
    eprintln!(
        "{}; results in {}",
        crate::words::count(results.len() as u64, "point"),
        csv_path.display()
    );
    Ok(())
}
