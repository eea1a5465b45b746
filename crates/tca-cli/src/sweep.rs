//! `tca sweep`: a grid of runs over densities and parameter lists, in
//! parallel, straight into `fundamental.csv`; the flags, the progress bar
//! and the choice of engine. The grid, the runs, the outputs and the shards
//! are `tca-study`'s.

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tca_sim::{Init, InitSpeed, Model};
use tca_study::sweep::{MeasuredBits, OUTPUTS};
use tca_study::{Point, PointResult, RecordTo, Shards, Study};

use crate::error::{CliResult, usage};
use crate::output;
use crate::slurm::{self, ArrayJob, sh};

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
    /// Densities: FROM:TO:STEP (inclusive), a comma list, or "all" (every N from 1 to K); left
    /// out, 0.02/L up to 1/L in steps of 0.02/L for vehicles L cells long [default:
    /// 0.02:1.0:0.02]
    #[arg(long, allow_hyphen_values = true)]
    pub densities: Option<String>,
    /// Maximum speeds, comma separated; left out, each model's own, as under tca run
    /// [default: 5; brake-light: 20]
    #[arg(long, value_delimiter = ',')]
    pub vmax: Option<Vec<u32>>,
    /// Slow-to-start probabilities p0 (vdr, vdr-cc, kkw; brake-light's p_0), comma separated;
    /// left out, each model's own [default: 0.5; kkw: 0.425]
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub p0: Option<Vec<f64>>,
    /// Slowdown probabilities p (brake-light's p_d), comma separated; left out, each model's own
    /// [default: 0.01; hs: 0.001; kkw: 0.04; brake-light: 0.1]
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
    /// Brake-light model: deceleration probabilities p_b, comma separated [default: 0.94]
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub pb: Option<Vec<f64>>,
    /// Brake-light model: interaction horizons h in steps, comma separated [default: 6]
    #[arg(long, value_delimiter = ',')]
    pub horizon: Option<Vec<u32>>,
    /// Brake-light model: security gaps in cells, comma separated [default: 7]
    #[arg(long, value_delimiter = ',')]
    pub security_gap: Option<Vec<u32>>,
    /// Seeds, comma separated (a seed listed twice is one); two or more also write pooled.csv (mean and 95 % interval over seeds).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Warm-up steps W.
    #[arg(long)]
    pub warmup: Option<u64>,
    /// Measured steps T.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Vehicle length L in cells for every point; densities must then stay within 1/L; left
    /// out, each model's own [default: 1; brake-light: 5]
    #[arg(long)]
    pub length: Option<u32>,
    /// Road lanes side by side on every ring or open road (as tca run --lanes; parallel-update
    /// models): densities are then per cell of the road, and fundamental.csv (phase_diagram.csv)
    /// gets the lane columns [default: 1]
    #[arg(long)]
    pub lanes: Option<u32>,
    /// Lane-change rules with --lanes 2 or more, comma separated, each a set of points (none,
    /// symmetric, asymmetric) [default: symmetric]
    #[arg(long, value_delimiter = ',', value_parser = parse_lane_change)]
    pub lane_change: Option<Vec<tca_sim::LaneChange>>,
    /// The lane-change incentive's look-ahead l = v + ELL_PLUS, as tca run's [default: 1]
    #[arg(long)]
    pub ell_plus: Option<u32>,
    /// The lane-change safety criterion's look-back l_o,back, as tca run's [default: vmax]
    #[arg(long)]
    pub ell_o_back: Option<u32>,
    /// p_change, the probability of a lane change that meets the criteria [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub p_change: Option<f64>,
    /// Open-road sweep: entry probabilities alpha, FROM:TO:STEP (inclusive) or a
    /// comma list; every point then runs on an open road of --cells cells (as
    /// `tca run --open`; with --lanes, every road lane its own entrance and exit),
    /// starting empty unless --densities is given.
    #[arg(
        long,
        value_name = "LIST",
        requires = "betas",
        allow_hyphen_values = true
    )]
    pub alphas: Option<String>,
    /// Open-road sweep: exit probabilities beta, FROM:TO:STEP or a comma list.
    #[arg(
        long,
        value_name = "LIST",
        requires = "alphas",
        allow_hyphen_values = true
    )]
    pub betas: Option<String>,
    /// Open-road sweep: the ALPHA:BETA points (comma separated) whose density
    /// profile along the road is measured into profiles.csv and drawn.
    #[arg(long, value_name = "ALPHA:BETA,...", requires = "alphas")]
    pub profiles: Option<String>,
    /// Output folder for fundamental.csv (phase_diagram.csv for an open-road sweep) and the study.
    #[arg(long, value_name = "DIR", default_value = "sweep")]
    pub out: PathBuf,
    /// Worker threads (0 = all cores; not with --engine slurm, whose tasks use all theirs).
    /// Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Also record every point into DIR as one .mcap per point (not with --engine slurm or
    /// --merge), named from its
    /// parameters (multi-lane roads with `_lanes-R-<rules>`; for `tca analyse
    /// --batch`). An existing recording is kept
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
    #[arg(long, value_name = "I/N", value_parser = slurm::parse_shard, conflicts_with = "merge")]
    pub shard: Option<(usize, usize)>,
    /// Merge the partial results of N shards into fundamental.csv; refuses if any is missing.
    #[arg(long, value_name = "N")]
    pub merge: Option<usize>,
    /// Where to run: here, or as a Slurm job array with a dependent merge job.
    #[arg(long, value_enum, default_value = "local")]
    pub engine: slurm::Engine,
    #[command(flatten)]
    pub slurm: slurm::SlurmArgs,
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

fn parse_lane_change(s: &str) -> Result<tca_sim::LaneChange, String> {
    named(
        s,
        "lane change",
        &tca_sim::LaneChange::ALL,
        tca_sim::LaneChange::name,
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

impl SweepArgs {
    /// The study: the spec file (if any) with the flags on top.
    pub fn study(&self) -> CliResult<Study> {
        let (mut s, spec_densities) = match &self.spec {
            Some(path) => read_spec(path)?,
            None => (Study::default(), false),
        };
        macro_rules! take {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { s.$f = v.clone(); } )* };
        }
        // The fields a spec may leave to each model.
        macro_rules! take_some {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { s.$f = Some(v.clone()); } )* };
        }
        take!(
            models,
            cells,
            init,
            init_speed,
            ps,
            pac,
            pdc,
            h,
            seeds,
            warmup,
            steps,
            lanes,
            lane_change
        );
        take_some!(
            densities,
            vmax,
            p0,
            p,
            length,
            pb,
            horizon,
            security_gap,
            ell_plus,
            ell_o_back,
            p_change
        );
        if let Some(p) = s.p_change {
            tca_sim::Param::PChange
                .check_real(p)
                .map_err(|e| usage(e.message("--p-change")))?;
        }
        let max = crate::limits::MAX_GRID_POINTS;
        if let Some(list) = &self.alphas {
            s.alphas = tca_study::probability_list(list, "--alphas", max)?;
        }
        if let Some(list) = &self.betas {
            s.betas = tca_study::probability_list(list, "--betas", max)?;
        }
        if let Some(list) = &self.profiles {
            s.profiles = parse_profiles(list)?;
        }
        // An open road starts empty unless told otherwise: the ring's
        // default densities would multiply every (alpha, beta).
        if s.is_open() && self.densities.is_none() && !spec_densities {
            s.densities = Some("0".into());
        }
        Ok(s)
    }
}

impl SweepArgs {
    /// Refuses a model parameter typed for a sweep none of whose models
    /// takes it, as `tca run` refuses it for its model: it would be without
    /// effect. (A spec file may name every parameter: a sweep writes them
    /// all.) After the values themselves are checked, so that a bad value
    /// is named as such.
    fn refuse_unused_params(&self, study: &Study) -> CliResult {
        use tca_sim::Param;
        for (given, param, flag) in [
            (self.p0.is_some(), Param::P0, "--p0"),
            (self.p.is_some(), Param::P, "--p"),
            (self.ps.is_some(), Param::Ps, "--ps"),
            (self.pac.is_some(), Param::Pac, "--pac"),
            (self.pdc.is_some(), Param::Pdc, "--pdc"),
            (self.h.is_some(), Param::H, "--h"),
            (self.pb.is_some(), Param::Pb, "--pb"),
            (self.horizon.is_some(), Param::Horizon, "--horizon"),
            (
                self.security_gap.is_some(),
                Param::SecurityGap,
                "--security-gap",
            ),
        ] {
            if given && !study.models.iter().any(|m| m.takes(param)) {
                let names: Vec<&str> = study.models.iter().map(|m| m.name()).collect();
                return Err(usage(format!(
                    "{flag} does not apply to any model of the sweep ({})",
                    names.join(", ")
                )));
            }
        }
        Ok(())
    }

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
            run_info: crate::record::run_info,
        })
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

/// `--profiles ALPHA:BETA,...`.
fn parse_profiles(list: &str) -> CliResult<Vec<[f64; 2]>> {
    let bad = || {
        usage(format!(
            "--profiles must be ALPHA:BETA points, comma separated, got '{list}'"
        ))
    };
    if list.trim().is_empty() {
        return Err(usage("--profiles: the list is empty"));
    }
    list.split(',')
        .map(|point| {
            let (a, b) = point.split_once(':').ok_or_else(bad)?;
            let a: f64 = a.trim().parse().map_err(|_| bad())?;
            let b: f64 = b.trim().parse().map_err(|_| bad())?;
            Ok([a, b])
        })
        .collect()
}

/// Reads a study spec, and whether it sets the densities; errors name the
/// file and the offending field.
pub fn read_spec(path: &Path) -> CliResult<(Study, bool)> {
    let text = crate::limits::read_small_file(path, "spec", crate::limits::MAX_SPEC_BYTES)?;
    let json = path.extension().is_some_and(|e| e == "json");
    let study = Study::from_spec(&text, json)
        .map_err(|e| usage(format!("spec {}: {e}", path.display())))?;
    // The text parsed as a study, so it parses as a table too.
    let densities = if json {
        serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| v.get("densities").is_some())
    } else {
        toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.contains_key("densities"))
    };
    Ok((study, densities))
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

/// Runs `points` with a progress bar (unless `quiet`); results in point order.
fn run_points(points: &[Point], study: &Study, args: &SweepArgs) -> CliResult<Vec<PointResult>> {
    let bar = progress(points.len() as u64, args.quiet, "points");
    let results = tca_study::run_points(
        points,
        study,
        args.threads,
        args.record_to().as_ref(),
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    Ok(results?)
}

/// What every partial file of a sweep says it is.
const PARTIAL_FORMAT: &str = "tca sweep partial 2";

/// The shards of a study of `points` points.
fn shards(args: &SweepArgs, study: &Study, points: usize) -> CliResult<Shards> {
    Ok(Shards {
        out: args.out.clone(),
        format: PARTIAL_FORMAT,
        fingerprint: study.fingerprint()?,
        items: points,
        names: ("study", "points"),
    })
}

/// Runs one shard; a shard whose partial file exists is already complete.
fn run_shard(
    args: &SweepArgs,
    study: &Study,
    points: &[Point],
    (i, n): (usize, usize),
) -> CliResult {
    let job = shards(args, study, points.len())?;
    let outcome = job.run((i, n), args.force, |indices| {
        let mine: Vec<Point> = indices.iter().map(|&k| points[k].clone()).collect();
        let results = run_points(&mine, study, args)?;
        Ok(results.iter().map(MeasuredBits::of).collect())
    })?;
    eprintln!("{}", crate::words::shard_outcome(&outcome, (i, n), "point"));
    Ok(())
}

/// Merges N shards into the outputs of a local run, or lists what is missing.
fn merge(args: &SweepArgs, study: &Study, points: Vec<Point>, n: usize) -> CliResult {
    let job = shards(args, study, points.len())?;
    job.check_merge(n)?;
    let set = output::OutputSet::begin(&args.out, args.force, "sweep", &OUTPUTS)?;
    let measured: Vec<MeasuredBits> = job.merge(n, "", |i| i.to_string())?;
    let results: Vec<PointResult> = points
        .into_iter()
        .zip(measured)
        .map(|(point, m)| m.into_result(point))
        .collect();
    tca_study::sweep::write_results(set.stage(), study, &results)?;
    set.commit()?;
    eprintln!(
        "merged {}, {} into {}",
        crate::words::count(n as u64, "shard"),
        crate::words::count(results.len() as u64, "point"),
        args.out
            .join(tca_study::sweep::results_file(study))
            .display()
    );
    Ok(())
}

/// Runs `tca sweep`.
pub fn run(args: &SweepArgs) -> CliResult {
    crate::limits::threads("--threads", args.threads)?;
    crate::limits::slurm_values(&args.slurm)?;
    let study = args.study()?;
    let points = study.points(crate::limits::MAX_GRID_POINTS)?;
    args.refuse_unused_params(&study)?;
    crate::error::output_dir(&args.out, "--out")?;
    if let Some(dir) = &args.record {
        crate::error::output_dir(dir, "--record")?;
    }
    if args.engine == slurm::Engine::Slurm {
        return submit(args, &study, points.len());
    }
    let kept = if args.record.is_some() {
        " (its recordings are kept; a rerun continues them)"
    } else {
        ""
    };
    if let Some(shard) = args.shard {
        crate::stop::exit_on_signal(format!(
            "the sweep's shard {}/{} was stopped by a signal before its partial file was written{kept}",
            shard.0, shard.1
        ))?;
        return run_shard(args, &study, &points, shard);
    }
    if let Some(shards) = args.merge {
        crate::stop::exit_on_signal(
            "the merge was stopped by a signal before its results were written".into(),
        )?;
        return merge(args, &study, points, shards);
    }
    crate::stop::exit_on_signal(format!(
        "the sweep was stopped by a signal before its results were written{kept}"
    ))?;
    let csv_path = args.out.join(tca_study::sweep::results_file(&study));
    let set = output::OutputSet::begin(&args.out, args.force, "sweep", &OUTPUTS)?;
    let results = run_points(&points, &study, args)?;
    tca_study::sweep::write_results(set.stage(), &study, &results)?;
    set.commit()?;
    eprintln!(
        "{}; results in {}",
        crate::words::count(results.len() as u64, "point"),
        csv_path.display()
    );
    Ok(())
}

/// Submits a sweep: its study file, then the array and merge jobs.
fn submit(args: &SweepArgs, study: &Study, points: usize) -> CliResult {
    let a = &args.slurm;
    let shards = slurm::shard_count(a, points)?;
    let out = std::path::absolute(&args.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let bin = slurm::tca_bin(a)?;
    slurm::script_safe("--out", &out.to_string_lossy())?;
    slurm::script_safe("--tca-bin", &bin.to_string_lossy())?;
    let spec = out.join("slurm").join("study.toml");
    let command = format!(
        "{} sweep --spec {} --out {} --threads 0 --quiet",
        sh(&bin.to_string_lossy()),
        sh(&spec.to_string_lossy()),
        sh(&out.to_string_lossy())
    );
    if !a.dry_run {
        // Refused now, not by the merge job hours later.
        drop(output::OutputSet::begin(
            &args.out, args.force, "sweep", &OUTPUTS,
        )?);
    }
    slurm::submit_array(
        a,
        &ArrayJob {
            kind: "sweep",
            dir: out.join("slurm"),
            shards,
            command,
            merge_extra: " --force".into(),
            work: format!("{points} points"),
            result: out.join(tca_study::sweep::results_file(study)),
            files: vec![(spec, study.to_toml()?.into_bytes())],
        },
    )
}
