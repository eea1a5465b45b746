//! `tca run`: one simulation, its averages as JSON.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, ValueEnum};
use tca_sim::{
    Averages, Config, ExtraParams, Given, Init, InitSpeed, LaneAverages, LaneChange,
    LaneChangeRules, Model, MultiLane, OpenRoad, Param, ParamError, Range, Ring, RingVisitor,
    RoadVisitor, RuleSet, Schedule, TrafficLight, Value, vehicles_for_density,
};

use crate::error::{CliError, CliResult, usage};
use crate::init_from::Start;
use crate::output;
use crate::summary::Summary;

/// `--model` and `--models` values: the catalogue's names and aliases,
/// each listed with its help line in `--help`.
#[derive(Debug, Clone, Copy)]
pub struct ModelParser;

/// The model called `s`, or a reason listing every name.
pub fn parse_model(s: &str) -> Result<Model, String> {
    Model::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Model::ALL.iter().map(|m| m.name()).collect();
        format!("unknown model '{s}' (expected one of {})", names.join(", "))
    })
}

impl clap::builder::TypedValueParser for ModelParser {
    type Value = Model;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<Model, clap::Error> {
        let parse: fn(&str) -> Result<Model, String> = parse_model;
        parse.parse_ref(cmd, arg, value)
    }

    fn possible_values(
        &self,
    ) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(tca_sim::CATALOGUE.iter().map(|m| {
            let help = match m.aliases {
                [] => m.help.to_string(),
                aliases => format!("{} (also: {})", m.help, aliases.join(", ")),
            };
            clap::builder::PossibleValue::new(m.name)
                .help(help)
                .aliases(m.aliases.iter().copied())
        })))
    }
}

/// Initial positions on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitArg {
    /// Spread as evenly as the ring allows.
    Homogeneous,
    /// One compact jam in cells 0..N.
    Jam,
    /// N distinct cells drawn uniformly.
    Random,
}

/// Lane-change rules on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LaneChangeArg {
    /// No lane changes: independent single lanes.
    None,
    /// Rickert et al.'s symmetric rules.
    Symmetric,
    /// Rickert et al.'s asymmetric (keep right) rules.
    Asymmetric,
}

/// Initial speeds on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitSpeedArg {
    /// Every vehicle stopped.
    Zero,
    /// Every vehicle at vmax.
    Max,
    /// Uniform in 0..=vmax.
    Random,
}

/// The parameters of one run; shared by every command that simulates.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Traffic model.
    #[arg(long, value_parser = ModelParser, default_value = "vdr")]
    pub model: Model,
    /// Ring size K in cells (one cell is 7.5 m).
    #[arg(long, allow_negative_numbers = true, default_value_t = 300)]
    pub cells: u64,
    /// Global density k = N/K in [0, 1]; rounded to the nearest vehicle count.
    #[arg(long, allow_negative_numbers = true, conflicts_with = "vehicles")]
    pub density: Option<f64>,
    /// Vehicle count N (instead of --density) [default: 40, k = 0.1333 on 300 cells; per lane]
    #[arg(long, allow_negative_numbers = true)]
    pub vehicles: Option<u64>,
    /// Vehicle length L in cells, every model: the space gap is x_{i+1} - x_i - L, and N L <= K.
    /// With cells of 7.5 m / L, a vehicle stays 7.5 m long (L = 5: 1.5 m cells, as the brake-light
    /// model's) [default: 1; brake-light: 5]
    #[arg(long, allow_negative_numbers = true)]
    pub length: Option<u64>,
    /// Maximum speed vmax in cells/s (1..=255) [default: 5; brake-light: 20]
    #[arg(long, allow_negative_numbers = true)]
    pub vmax: Option<u64>,
    /// Slow-to-start probability p0 of stopped vehicles (vdr, vdr-cc, kkw; brake-light's p_0)
    /// [default: 0.5; kkw: 0.425]
    #[arg(long, allow_negative_numbers = true)]
    pub p0: Option<f64>,
    /// Slowdown probability p of moving vehicles (not for t2, toca, tasep; brake-light's p_d)
    /// [default: 0.01; hs: 0.001; kkw: 0.04; brake-light: 0.1]
    #[arg(long, allow_negative_numbers = true)]
    pub p: Option<f64>,
    /// Brake-light model: deceleration probability p_b behind a lit brake light within the
    /// horizon [default: 0.94]
    #[arg(long, allow_negative_numbers = true)]
    pub pb: Option<f64>,
    /// Brake-light model: interaction horizon h in steps (1..=255); a leader's brake light
    /// counts when the time headway g / v is below min(v, h) [default: 6]
    #[arg(long, allow_negative_numbers = true)]
    pub horizon: Option<u64>,
    /// Brake-light model: security gap in cells (1..=255); the gap gains the leader's
    /// anticipated speed minus it [default: 7]
    #[arg(long, allow_negative_numbers = true)]
    pub security_gap: Option<u64>,
    /// Slow-to-start probability p_s (t2-modified, bjh) [default: 0.5]
    #[arg(long, allow_negative_numbers = true)]
    pub ps: Option<f64>,
    /// TOCA's acceleration probability p_ac [default: 0.9]
    #[arg(long, allow_negative_numbers = true)]
    pub pac: Option<f64>,
    /// TOCA's deceleration probability p_dc [default: 0.9]
    #[arg(long, allow_negative_numbers = true)]
    pub pdc: Option<f64>,
    /// TOCA's time headway H in steps, within [0, 64] (resolved to 2^-16) [default: 1.12]
    #[arg(long, allow_negative_numbers = true)]
    pub h: Option<f64>,
    /// Ramp p linearly: FROM:TO over the whole run, or FROM:TO:START:END over steps START..END
    /// (p = FROM up to START, TO from END on). Instead of --p.
    #[arg(long, value_name = "FROM:TO[:START:END]")]
    pub p_ramp: Option<String>,
    /// Ramp p0 linearly, as --p-ramp. Instead of --p0.
    #[arg(long, value_name = "FROM:TO[:START:END]")]
    pub p0_ramp: Option<String>,
    /// Open road instead of a ring: vehicles enter cell 0 with probability ALPHA per step when
    /// it is free and may leave past the last cell with probability BETA (every model).
    #[arg(long, value_name = "ALPHA:BETA")]
    pub open: Option<String>,
    /// Traffic light at CELL: green for GREEN steps, then red for RED steps, starting green.
    #[arg(long, value_name = "CELL:GREEN:RED")]
    pub light: Option<String>,
    /// Road lanes side by side (1..=8; models with parallel update): on a ring, or with --open
    /// on an open road where each lane has its own entrance (ALPHA) and exit (BETA) as the
    /// single-lane road; with --length every lane's vehicles are L cells long, with --light the
    /// light stands across every lane. N counts the vehicles of all of them (N <= lanes K),
    /// shared out lane by lane, and density and flow are per road lane on average.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    pub lanes: u64,
    /// Lane changing of Rickert et al. (1996) on more than one lane: symmetric, or asymmetric
    /// (keep right: left only when hindered, under the same criteria; back to the right lane
    /// whenever its gaps ahead and behind allow, hindered or not), or none (independent lanes);
    /// like the other lane-change flags, refused with one road lane [default: symmetric]
    #[arg(long, value_enum)]
    pub lane_change: Option<LaneChangeArg>,
    /// The lane-change incentive's look-ahead: a vehicle of speed v changes when its gap is below
    /// l = v + ELL_PLUS and the other lane's gap ahead exceeds l_o = l (Rickert et al.: l = v + 1)
    /// [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub ell_plus: Option<u64>,
    /// The lane-change safety criterion's look-back l_o,back: the other lane's gap behind must
    /// exceed it [default: vmax, as Rickert et al.]
    #[arg(long, allow_negative_numbers = true)]
    pub ell_o_back: Option<u64>,
    /// p_change: the probability that a vehicle meeting the lane-change criteria changes
    /// [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub p_change: Option<f64>,
    /// Initial positions.
    #[arg(long, value_enum, default_value = "random")]
    pub init: InitArg,
    /// Initial speeds (the p0 = 0, p = 1 case depends on them).
    #[arg(long, value_enum, default_value = "zero")]
    pub init_speed: InitSpeedArg,
    /// Seed of every random stream; the same seed gives the same run, bit for bit.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    pub seed: u64,
    /// Warm-up steps W, simulated but not measured.
    #[arg(long, allow_negative_numbers = true, default_value_t = 500)]
    pub warmup: u64,
    /// Measured steps T.
    #[arg(long, allow_negative_numbers = true, default_value_t = 10_000)]
    pub steps: u64,
    /// Worker threads for large rings (0 = all cores, at most 1024). Results do not depend on it.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0)]
    pub threads: usize,
}

/// A parsed `--open ALPHA:BETA`.
fn parse_open(text: &str) -> CliResult<OpenRoad> {
    let bad = || {
        usage(format!(
            "--open must be ALPHA:BETA (two probabilities), got '{text}'"
        ))
    };
    let parts: Vec<&str> = text.split(':').collect();
    let [alpha, beta] = parts.as_slice() else {
        return Err(bad());
    };
    let num = |s: &str| s.trim().parse::<f64>().map_err(|_| bad());
    Ok(OpenRoad {
        alpha: num(alpha)?,
        beta: num(beta)?,
    })
}

/// A parsed `--light CELL:GREEN:RED`.
fn parse_light(text: &str) -> CliResult<TrafficLight> {
    let bad = || {
        usage(format!(
            "--light must be CELL:GREEN:RED (three whole numbers), got '{text}'"
        ))
    };
    let parts: Vec<&str> = text.split(':').collect();
    let [cell, green, red] = parts.as_slice() else {
        return Err(bad());
    };
    Ok(TrafficLight {
        cell: cell.trim().parse().map_err(|_| bad())?,
        green: green.trim().parse().map_err(|_| bad())?,
        red: red.trim().parse().map_err(|_| bad())?,
    })
}

/// A parsed ramp: `FROM:TO` or `FROM:TO:START:END`.
fn parse_ramp(name: &str, text: &str, total_steps: u64) -> CliResult<Schedule> {
    let parts: Vec<&str> = text.split(':').collect();
    let num = |s: &str| {
        s.trim().parse::<f64>().map_err(|_| {
            usage(format!(
                "--{name}-ramp: '{s}' is not a number (expected FROM:TO[:START:END])"
            ))
        })
    };
    let step = |s: &str| {
        s.trim().parse::<u64>().map_err(|_| {
            usage(format!(
                "--{name}-ramp: '{s}' is not a step number (expected FROM:TO[:START:END])"
            ))
        })
    };
    match parts.as_slice() {
        [from, to] => Ok(Schedule::Ramp {
            from: num(from)?,
            to: num(to)?,
            start: 1,
            end: total_steps.max(2),
        }),
        [from, to, start, end] => Ok(Schedule::Ramp {
            from: num(from)?,
            to: num(to)?,
            start: step(start)?,
            end: step(end)?,
        }),
        _ => Err(usage(format!(
            "--{name}-ramp must be FROM:TO or FROM:TO:START:END, got '{text}'"
        ))),
    }
}

/// The flag of the simulation flags that gives `param` as a constant, and
/// whether it carries more than this one value (ALPHA:BETA).
fn flag_of(param: Param) -> (&'static str, bool) {
    match param {
        Param::Model => ("--model", false),
        Param::Cells => ("--cells", false),
        Param::Vehicles => ("--vehicles", false),
        Param::Density => ("--density", false),
        Param::Vmax => ("--vmax", false),
        Param::P => ("--p", false),
        Param::P0 => ("--p0", false),
        Param::Ps => ("--ps", false),
        Param::Pac => ("--pac", false),
        Param::Pdc => ("--pdc", false),
        Param::H => ("--h", false),
        Param::Alpha | Param::Beta => ("--open", true),
        Param::Light => ("--light", false),
        Param::Length => ("--length", false),
        Param::RoadLanes => ("--lanes", false),
        Param::LaneChange => ("--lane-change", false),
        Param::EllPlus => ("--ell-plus", false),
        Param::EllOBack => ("--ell-o-back", false),
        Param::PChange => ("--p-change", false),
        Param::Pb => ("--pb", false),
        Param::Horizon => ("--horizon", false),
        Param::SecurityGap => ("--security-gap", false),
    }
}

/// A catalogue error as a usage error naming the simulation flag of its
/// parameter, for commands whose values come from those flags alone.
pub fn param_usage(e: ParamError) -> CliError {
    let (flag, part) = flag_of(e.param);
    usage(param_message(&e, flag, part))
}

/// The one-line message of a catalogue error for the value given by
/// `flag`; with `part`, the flag carries several values and the message
/// names which (`--open: alpha must be ...`).
pub fn param_message(e: &ParamError, flag: &str, part: bool) -> String {
    match e.range {
        Range::NotTaken { model } if e.param == Param::P0 && model.is_vdr_family() => {
            format!("{flag} does not apply to --model {model} (its p0 equals p); use --model vdr")
        }
        Range::NotTaken { model } => format!("{flag} does not apply to --model {model}"),
        Range::Light { cells } => {
            let got = match e.value {
                Value::Light(l) => format!("{}:{}:{}", l.cell, l.green, l.red),
                _ => String::new(),
            };
            format!(
                "{flag} must be CELL:GREEN:RED with CELL < {cells}, GREEN, RED >= 1 and GREEN + RED < 2^64, got {got}"
            )
        }
        Range::VdrFamily => format!(
            "{flag} {} is not supported here yet (only the VDR family: {})",
            match e.value {
                Value::Model(m) => m.name(),
                _ => "?",
            },
            tca_sim::catalogue::vdr_family_names().join(", ")
        ),
        Range::RampOrder => e.message(flag),
        _ if part => e.message(&format!("{flag}: {}", e.param)),
        _ => e.message(flag),
    }
}

impl SimArgs {
    /// The flag that gave `param`, and whether that flag carries more than
    /// this one value (a ramp, ALPHA:BETA), so a message names the part.
    fn flag_of(&self, param: Param) -> (&'static str, bool) {
        match param {
            Param::P if self.p_ramp.is_some() => ("--p-ramp", true),
            Param::P0 if self.p0_ramp.is_some() => ("--p0-ramp", true),
            _ => flag_of(param),
        }
    }

    /// A catalogue error as a usage error that names the flag given.
    pub fn param_error(&self, e: ParamError) -> CliError {
        let (flag, part) = self.flag_of(e.param);
        usage(param_message(&e, flag, part))
    }

    /// The validated configuration, or a one-line reason.
    pub fn config(&self) -> CliResult<Config> {
        let model = self.model;
        for (one, ramp, name) in [
            (self.p.is_some(), self.p_ramp.is_some(), "p"),
            (self.p0.is_some(), self.p0_ramp.is_some(), "p0"),
        ] {
            if one && ramp {
                return Err(usage(format!(
                    "--{name} and --{name}-ramp both set {name}: give one of them"
                )));
            }
        }
        let fail = |e: ParamError| self.param_error(e);
        // The model's own lattice when not given (brake-light: vmax 20,
        // L 5), everyone else's 5 and 1 otherwise.
        let whole = |given: Option<u64>, param: Param| {
            given.unwrap_or_else(|| param.default_whole_for(model).unwrap_or(1))
        };
        let (vmax, length) = (
            whole(self.vmax, Param::Vmax),
            whole(self.length, Param::Length),
        );
        // Checked before it is narrowed to u32.
        Param::Vmax.check_whole(vmax).map_err(fail)?;
        // The cells of every road lane: a density is per cell of the road.
        let road_cells = self.cells.saturating_mul(self.lanes.max(1));
        let vehicles = match (self.density, self.vehicles) {
            (Some(k), _) => vehicles_for_density(k, road_cells).map_err(fail)?,
            (None, Some(n)) => n,
            (None, None) => ((40.0 / 300.0) * road_cells as f64).round() as u64,
        };
        let total = self.warmup.checked_add(self.steps).ok_or_else(|| {
            usage(format!(
                "--warmup {} plus --steps {} exceeds {} steps",
                self.warmup,
                self.steps,
                u64::MAX
            ))
        })?;
        crate::limits::threads("--threads", self.threads)?;
        let schedule = |name: &str, ramp: &Option<String>, value: Option<f64>| match ramp {
            Some(r) => parse_ramp(name, r, total).map(Some),
            None => Ok(value.map(Schedule::constant)),
        };
        let given = Given {
            p: schedule("p", &self.p_ramp, self.p)?,
            p0: schedule("p0", &self.p0_ramp, self.p0)?,
            ps: self.ps,
            pac: self.pac,
            pdc: self.pdc,
            h: self.h,
            pb: self.pb,
            horizon: self.horizon,
            security_gap: self.security_gap,
        };
        let own = model.resolve(&given).map_err(fail)?;
        // A value beyond u32 is reported as given, not as the u32 it would
        // saturate to: the catalogue's range check on the u64 says so.
        let narrow = |value: u64, param: Param| -> CliResult<u32> {
            u32::try_from(value).or_else(|_| {
                param.check_whole(value).map_err(fail)?;
                Ok(u32::MAX)
            })
        };
        let extra = ExtraParams {
            open: self.open.as_deref().map(parse_open).transpose()?,
            light: self.light.as_deref().map(parse_light).transpose()?,
            length: narrow(length, Param::Length)?,
            road_lanes: narrow(self.lanes, Param::RoadLanes)?,
            ..own.extra
        };
        // The lane-change flags typed: without effect on one road lane (the
        // configuration is then the single-lane one, byte for byte), and
        // but for the rule itself with `--lane-change none`; refused there,
        // as a model's unused parameter is.
        let lane_flags = [
            (self.lane_change.is_some(), "--lane-change"),
            (self.ell_plus.is_some(), "--ell-plus"),
            (self.ell_o_back.is_some(), "--ell-o-back"),
            (self.p_change.is_some(), "--p-change"),
        ];
        let typed = |from: usize| lane_flags[from..].iter().find(|(set, _)| *set).map(|f| f.1);
        let extra = if extra.road_lanes == 1 {
            if let Some(flag) = typed(0) {
                return Err(usage(format!(
                    "{flag} needs more than one road lane (--lanes 2 or more)"
                )));
            }
            extra
        } else {
            if let Some(flag) = typed(1).filter(|_| self.lane_change == Some(LaneChangeArg::None)) {
                return Err(usage(format!(
                    "{flag} does nothing with --lane-change none (no vehicle changes lanes)"
                )));
            }
            ExtraParams {
                lane_change: LaneChangeRules {
                    mode: match self.lane_change.unwrap_or(LaneChangeArg::Symmetric) {
                        LaneChangeArg::None => LaneChange::None,
                        LaneChangeArg::Symmetric => LaneChange::Symmetric,
                        LaneChangeArg::Asymmetric => LaneChange::Asymmetric,
                    },
                    ell_plus: narrow(self.ell_plus.unwrap_or(1), Param::EllPlus)?,
                    ell_o_back: self
                        .ell_o_back
                        .map(|back| narrow(back, Param::EllOBack))
                        .transpose()?,
                    p_change: self.p_change.unwrap_or(1.0),
                },
                ..extra
            }
        };
        let config = Config {
            model,
            cells: self.cells,
            vehicles,
            vmax: vmax as u32,
            p0: own.p0,
            p: own.p,
            init: match self.init {
                InitArg::Homogeneous => Init::Homogeneous,
                InitArg::Jam => Init::Jam,
                InitArg::Random => Init::Random,
            },
            init_speed: match self.init_speed {
                InitSpeedArg::Zero => InitSpeed::Zero,
                InitSpeedArg::Max => InitSpeed::Max,
                InitSpeedArg::Random => InitSpeed::Random,
            },
            seed: self.seed,
            extra,
        };
        config.validate().map_err(fail)?;
        crate::limits::vehicles(
            config.cells,
            config.vehicles,
            crate::limits::SIM_BYTES_PER_VEHICLE,
        )?;
        if let Some(k) = self.density {
            let used = vehicles as f64 / road_cells as f64;
            if (used - k).abs() > 1e-12 {
                eprintln!(
                    "note: density {k} on {} rounds to {} (k = {used:.6})",
                    crate::words::count(road_cells, "cell"),
                    crate::words::count(vehicles, "vehicle")
                );
            }
        }
        Ok(config)
    }

    /// A rayon pool with the requested number of threads.
    pub fn pool(&self) -> CliResult<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .map_err(|e| {
                crate::error::CliError::Runtime(anyhow::anyhow!("cannot start threads: {e}"))
            })
    }
}

/// `tca run` arguments.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Write the summary JSON here instead of standard output.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// Start from the configuration (positions and speeds) recorded at STEP of FILE (default:
    /// its last step). With --vehicles/--density different from its N, vehicles are added at
    /// rest in the middle of the largest gaps or removed evenly; without them N is the
    /// recording's. --cells must match its ring; every other parameter comes from the flags
    /// (--init and --init-speed are refused).
    /// A recording of several road lanes starts a run of as many (--lanes), each vehicle in
    /// its recorded road lane and keeping its identity, with its N.
    #[arg(long, value_name = "FILE[@STEP]")]
    pub init_from: Option<String>,
    /// Continue a killed or interrupted recording to the steps first asked for, from its last
    /// checkpoint: FILE is the name the run was given with --out (its partial file
    /// .FILE.partial-PID is found) or that partial file. Every parameter comes from the
    /// recording; only --threads, --summary, --quiet and --force may be given. The finished
    /// file holds the messages an uninterrupted run writes.
    #[arg(long, value_name = "FILE", conflicts_with_all = RESUME_CONFLICTS)]
    pub resume: Option<PathBuf>,
    #[command(flatten)]
    pub record: crate::record::RecordArgs,
}

/// The flags `--resume` refuses: the recording fixes what they set.
const RESUME_CONFLICTS: [&str; 43] = [
    "model",
    "cells",
    "density",
    "vehicles",
    "vmax",
    "p0",
    "p",
    "ps",
    "pac",
    "pdc",
    "h",
    "pb",
    "horizon",
    "security_gap",
    "length",
    "p_ramp",
    "p0_ramp",
    "open",
    "light",
    "lanes",
    "lane_change",
    "ell_plus",
    "ell_o_back",
    "p_change",
    "init",
    "init_speed",
    "seed",
    "warmup",
    "steps",
    "init_from",
    "out",
    "encoding",
    "ring_every",
    "spacetime_every",
    "spacetime_rows",
    "spacetime_width",
    "time_offset_ns",
    "dump_states",
    "compression",
    "compression_level",
    "chunk_size",
    "live",
    "rate",
];

/// Runs a ring or a multi-lane road of any model on a pool: W warm-up and
/// T measured steps, from a start state if given.
#[derive(Clone, Copy)]
struct Simulate<'a> {
    pool: &'a rayon::ThreadPool,
    warmup: u64,
    steps: u64,
    start: Option<(&'a Start, &'a Config)>,
}

impl RingVisitor for Simulate<'_> {
    type Output = Averages;

    fn visit<R: RuleSet>(self, ring: Ring<R>) -> Averages {
        let mut ring = crate::record::from_start(ring, self.start);
        ring.set_parallel(self.pool.current_num_threads() > 1);
        self.pool
            .install(|| tca_sim::run(&mut ring, self.warmup, self.steps, |_, _| true))
    }
}

impl RoadVisitor for Simulate<'_> {
    type Output = (Averages, LaneAverages);

    fn visit<R: RuleSet>(self, road: MultiLane<R>) -> Self::Output {
        let (mut road, _) = crate::record::road_from_start(road, self.start);
        road.set_parallel(self.pool.current_num_threads() > 1);
        self.pool
            .install(|| tca_sim::run_road(&mut road, self.warmup, self.steps, |_, _| true))
    }
}

/// Runs `tca run`.
pub fn run(args: &RunArgs) -> CliResult {
    if let Some(file) = &args.resume {
        crate::limits::threads("--threads", args.sim.threads)?;
        let job = crate::record::ResumeJob {
            rec: &args.record,
            threads: args.sim.threads,
            pool: args.sim.pool()?,
            summary: args.summary.as_deref(),
            force: args.force,
        };
        return crate::record::resume(job, file);
    }
    let mut config = args.sim.config()?;
    if let Some(path) = &args.summary {
        if args.record.out.as_ref() == Some(path) {
            return Err(usage("--summary and --out must name different files"));
        }
        if args.record.dump_states.as_ref() == Some(path) {
            return Err(usage(
                "--summary and --dump-states must name different files",
            ));
        }
    }
    let start = match &args.init_from {
        None => None,
        Some(text) => {
            if config.extra.open.is_some() {
                return Err(usage(
                    "--init-from starts a ring; it does not combine with --open",
                ));
            }
            let start = crate::init_from::load(text)?;
            if args.sim.vehicles.is_none() && args.sim.density.is_none() {
                config.vehicles = start.x.len() as u64;
            }
            Some(start.fit(
                (
                    config.cells,
                    config.vmax,
                    config.vehicles,
                    config.extra.length,
                ),
                config.extra.road_lanes.max(1),
            )?)
        }
    };
    // Claimed (locked, partial file open) before the run, so a second
    // writer of the name fails at once rather than after the work.
    let summary_out = match &args.summary {
        Some(path) => Some(output::Output::create(path, args.force)?),
        None => None,
    };
    if args.record.active() {
        let job = crate::record::Job {
            rec: &args.record,
            force: args.force,
            summary: args.summary.as_deref(),
            warmup: args.sim.warmup,
            steps: args.sim.steps,
            pool: args.sim.pool()?,
            param_error: &|e| args.sim.param_error(e),
        };
        return crate::record::run(&job, config, start.as_ref(), summary_out);
    }
    let pool = args.sim.pool()?;
    let started = Instant::now();
    let simulate = Simulate {
        pool: &pool,
        warmup: args.sim.warmup,
        steps: args.sim.steps,
        start: start.as_ref().map(|s| (s, &config)),
    };
    let (averages, lanes) = if config.extra.road_lanes > 1 {
        let (averages, lanes) = config
            .with_road(simulate)
            .map_err(|e| args.sim.param_error(e))?;
        (averages, Some(lanes))
    } else {
        let averages = config
            .with_ring(simulate)
            .map_err(|e| args.sim.param_error(e))?;
        (averages, None)
    };
    let mut summary = Summary::new(&config, args.sim.warmup, &averages);
    if let Some(lanes) = lanes {
        summary.set_lanes(&config, &averages, lanes);
    }
    summary.init_from = start.map(|s| s.source);
    let mut json = serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)?;
    json.push('\n');
    match (&args.summary, summary_out) {
        (Some(path), Some((out, file))) => {
            out.write_and_commit(file, json.as_bytes())?;
            eprintln!(
                "{} of {} in {:.2} s; summary in {}",
                crate::words::count(args.sim.warmup + args.sim.steps, "step"),
                crate::words::count(config.vehicles, "vehicle"),
                started.elapsed().as_secs_f64(),
                path.display()
            );
        }
        _ => crate::stdout::out!("{json}")?,
    }
    Ok(())
}
