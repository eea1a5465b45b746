//! The `tca.run` metadata record as a type: what a recording says about
//! the run that made it, written by the recorder from [`RunMetadata`] and
//! read back as one by every reader (`tca check`, `tca analyse`,
//! `--init-from`, the resume checks of `tca sweep --record`).
//!
//! An MCAP metadata record maps strings to strings: numbers are decimal,
//! `command_line`, `config` and `init_from` hold JSON. Its layout is the
//! JSON Schema `schemas/json/tca.run.json` ([`RUN_JSON_SCHEMA`]), whose
//! `$defs` describe the JSON-valued entries.
//!
//! Versions: every key of schema version 1 and 2 is still written with the
//! same meaning and form; version 3 adds `scheme`, the update scheme, so a
//! reader needs no table of models to know which invariants hold; version
//! 4 adds the optional `resumed`, the steps a resumed run continued from.
//! [`RunMetadata::scheme`] is `None` for older recordings, where
//! [`UpdateScheme::of_legacy_model`] gives it from the model name.
//! Version 4 adds the optional `length` to the config's `extra` (the
//! vehicle length, [`RunConfig::length`]; absent: 1). Version 5 adds the
//! brake-light model's `pb`, `horizon` and `security_gap` to `extra`,
//! written for that model only. Version 6 adds `road_lanes` and
//! `lane_change` to `extra`, written for more than one road lane only.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::metadata::key;
use crate::{MessageEncoding, OLDEST_READABLE_VERSION, SCHEMA_VERSION};

/// The JSON Schema of the `tca.run` record (`schemas/json/tca.run.json`).
pub const RUN_JSON_SCHEMA: &str = include_str!("../../../schemas/json/tca.run.json");

/// How a model moves its vehicles in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateScheme {
    /// Every vehicle's new speed from the previous configuration, then
    /// every vehicle moves.
    Parallel,
    /// One sweep upstream; each vehicle sees its leader's new position.
    Sequential,
    /// N random picks per step, each updated and moved at once.
    RandomSequential,
}

impl UpdateScheme {
    /// Every scheme.
    pub const ALL: [Self; 3] = [Self::Parallel, Self::Sequential, Self::RandomSequential];

    /// The name written in `tca.run` (`parallel`, `sequential`,
    /// `random-sequential`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Parallel => "parallel",
            Self::Sequential => "sequential",
            Self::RandomSequential => "random-sequential",
        }
    }

    /// The scheme of a name written by [`UpdateScheme::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The scheme of a model named in a recording of schema version 1 or 2,
    /// which does not name its scheme: the models of those versions, a set
    /// that no longer changes. `None` for a name they did not have.
    pub fn of_legacy_model(model: &str) -> Option<Self> {
        match model {
            "vdr" | "stca" | "stca-cc" | "vdr-cc" | "fi" | "t2" | "t2-modified" | "toca"
            | "bjh" => Some(Self::Parallel),
            "emmerich-rank" => Some(Self::Sequential),
            "tasep" => Some(Self::RandomSequential),
            _ => None,
        }
    }
}

/// A probability constant in time or ramped linearly between two steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Schedule {
    /// The same value at every step.
    Constant {
        /// The value.
        value: f64,
    },
    /// `from` up to step `start`, `to` from step `end`, linear between.
    Ramp {
        /// Value up to `start`.
        from: f64,
        /// Value from `end`.
        to: f64,
        /// First step of the ramp.
        start: u64,
        /// Last step of the ramp.
        end: u64,
    },
}

/// Initial positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitPositions {
    /// Evenly spaced.
    Homogeneous,
    /// One compact jam.
    Jam,
    /// Uniformly at random.
    Random,
}

/// Initial speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitSpeeds {
    /// All at rest.
    Zero,
    /// All at vmax.
    Max,
    /// Uniform in `0..=vmax`.
    Random,
}

/// Open boundaries: entry and exit probabilities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenRoad {
    /// Entry probability alpha.
    pub alpha: f64,
    /// Exit probability beta.
    pub beta: f64,
}

/// A fixed-cycle traffic light.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrafficLight {
    /// The cell it guards.
    pub cell: u32,
    /// Green steps per cycle.
    pub green: u64,
    /// Red steps per cycle.
    pub red: u64,
}

/// The parameters beyond the VDR family's, and the road.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraParams {
    /// Slow-to-start probability p_s (T2 modified, BJH).
    pub ps: f64,
    /// TOCA's acceleration probability p_ac.
    pub pac: f64,
    /// TOCA's deceleration probability p_dc.
    pub pdc: f64,
    /// TOCA's time headway H, in steps.
    pub h: f64,
    /// An open road instead of the ring (`null`: a ring).
    #[serde(default)]
    pub open: Option<OpenRoad>,
    /// A traffic light (`null`: none).
    #[serde(default)]
    pub light: Option<TrafficLight>,
    /// Vehicle length L in cells (schema version 4 on): a vehicle's position
    /// is its front cell, it covers the L - 1 cells behind it, and its space
    /// gap is the [`crate::State`] gap minus L - 1. Absent means 1, and is
    /// how one-cell vehicles are written, so their records keep the bytes of
    /// version 3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<u32>,
    /// The brake-light model's p_b (schema version 5 on; written for that
    /// model only, absent for every other).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pb: Option<f64>,
    /// The brake-light model's interaction horizon h, in steps (version 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<u32>,
    /// The brake-light model's security gap, in cells (version 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub security_gap: Option<u32>,
    /// Road lanes R side by side (schema version 6 on; absent: 1, and
    /// only written when R > 1). Each [`crate::State`] then carries each
    /// vehicle's road lane.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub road_lanes: Option<u32>,
    /// The lane-change rules of a road of several road lanes (version 6;
    /// written with `road_lanes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lane_change: Option<LaneChangeRules>,
}

/// Which lane-change rules a road of several road lanes follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LaneChangeMode {
    /// No lane changes: every road lane is an independent single lane.
    None,
    /// Rickert et al.'s symmetric rules.
    Symmetric,
    /// Rickert et al.'s asymmetric ("keep right") rules.
    Asymmetric,
}

/// The lane-change rules of Rickert, Nagel, Schreckenberg and Latour
/// (1996) with their parameters as a run used them (schema version 6).
/// A vehicle of speed v with gap g in its road lane changes to a
/// neighbouring one whose cell beside it is empty, with `gap_o` empty
/// cells ahead and `gap_o_back` behind there, when (symmetric)
/// `g < v + ell_plus`, `gap_o > v + ell_plus`, `gap_o_back > ell_o_back`
/// and a draw falls below `p_change`; under the asymmetric rules a change
/// to the right (down in road lane number) needs only the last three.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneChangeRules {
    /// The rules.
    pub mode: LaneChangeMode,
    /// `ℓ - v`, the look-ahead of the incentive and of the other road lane.
    pub ell_plus: u32,
    /// The look-back `ℓ_o,back` of the safety criterion (resolved: vmax
    /// unless the run gave another).
    pub ell_o_back: u32,
    /// The probability that a vehicle meeting the criteria changes.
    pub p_change: f64,
}

/// Everything that fixes the trajectory (the `config` entry, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The model's catalogue name (`vdr`, `stca`, ...).
    pub model: String,
    /// Road length K.
    pub cells: u64,
    /// Vehicle count N (at step 0 on an open road).
    pub vehicles: u64,
    /// Maximum speed.
    pub vmax: u32,
    /// Slow-to-start probability p0 as configured (models without their
    /// own p0 use p).
    pub p0: Schedule,
    /// Slowdown probability p.
    pub p: Schedule,
    /// Initial positions.
    pub init: InitPositions,
    /// Initial speeds.
    pub init_speed: InitSpeeds,
    /// Seed of every random stream.
    pub seed: u64,
    /// Absent only in configurations written before these parameters
    /// existed (the simulator's defaults of the time: p_s 0.5, p_ac = p_dc
    /// = 0.9, H = 1.12, a ring without light).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extra: Option<ExtraParams>,
}

impl RunConfig {
    /// Whether the configuration describes an open road.
    pub fn is_open(&self) -> bool {
        self.extra.is_some_and(|e| e.open.is_some())
    }

    /// Whether this is the configuration of the brake-light model (it holds
    /// `extra.pb`, schema version 5), whose states carry brake lights and
    /// whose vehicles anticipate their leader's move.
    pub fn has_brake_lights(&self) -> bool {
        self.extra.is_some_and(|e| e.pb.is_some())
    }

    /// The vehicle length L in cells: 1 unless the record says otherwise.
    pub fn length(&self) -> u32 {
        self.extra.and_then(|e| e.length).unwrap_or(1)
    }

    /// Road lanes R: 1 unless the record says otherwise (schema version 6).
    pub fn road_lanes(&self) -> u32 {
        self.extra.and_then(|e| e.road_lanes).unwrap_or(1)
    }

    /// The lane-change rules of a road of several road lanes; `None` with
    /// one road lane.
    pub fn lane_change(&self) -> Option<LaneChangeRules> {
        self.extra.and_then(|e| e.lane_change)
    }
}

/// The recorded configuration a run started from (`tca run --init-from`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitFrom {
    /// The recording, as named on the command line.
    pub file: String,
    /// Its step whose configuration is the run's step 0.
    pub step: u64,
    /// Vehicles in that configuration, before adding or removing.
    pub vehicles: u64,
}

/// The layout of `/tca/ring` points (present when `ring_every` > 0).
#[derive(Debug, Clone, PartialEq)]
pub struct RingLayout {
    /// The fields of each point, in order (`ring_fields`, comma-separated).
    pub fields: Vec<String>,
    /// Radius of the drawn ring in scene units (`ring_radius`).
    pub radius: f64,
}

/// The shape of the `/tca/spacetime` images (present when the channel is).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpacetimeLayout {
    /// Rows of the rolling window (`spacetime_rows`).
    pub rows: u64,
    /// Image width in pixels (`spacetime_width`).
    pub width: u64,
    /// Cells per pixel (`spacetime_bin`).
    pub bin: u64,
}

/// The `tca.run` record: everything needed to reproduce the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetadata {
    /// Schema version of the recording.
    pub schema_version: u32,
    /// Name of the writing tool.
    pub tool: String,
    /// Its version.
    pub tool_version: String,
    /// The command line that started the run.
    pub command_line: Vec<String>,
    /// The configuration.
    pub config: RunConfig,
    /// The random-number algorithm.
    pub rng_algorithm: String,
    /// The recorded configuration the run started from, if any.
    pub init_from: Option<InitFrom>,
    /// Warm-up steps W.
    pub warmup: u64,
    /// Measured steps T requested.
    pub steps: u64,
    /// The update scheme (schema version 3 on; `None` before).
    pub scheme: Option<UpdateScheme>,
    /// Message encoding of the tca channels.
    pub encoding: MessageEncoding,
    /// Log time of step 0 in nanoseconds.
    pub time_offset_ns: u64,
    /// Steps between two `/tca/ring` messages (0: no such channel).
    pub ring_every: u64,
    /// The point layout of `/tca/ring`.
    pub ring: Option<RingLayout>,
    /// Steps between two `/tca/spacetime` messages (0: no such channel).
    pub spacetime_every: u64,
    /// The image shape of `/tca/spacetime`.
    pub spacetime: Option<SpacetimeLayout>,
    /// The steps from which the run was continued by `tca run --resume`
    /// (each a checkpoint of the recording it resumed), in order; empty for
    /// a run recorded in one go (schema version 4; absent before).
    pub resumed: Vec<u64>,
    /// How the file's chunks were written, which `tca run --resume` writes
    /// the same way (schema version 4; `None` before).
    pub chunks: Option<ChunkLayout>,
}

/// How a recording's chunks are written: `compression`, `compression_level`
/// and `chunk_size` in `tca.run` (schema version 4). They change no
/// message, but the checkpoints' spacing follows the chunk size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkLayout {
    /// `zstd`, `lz4` or `none`.
    pub compression: String,
    /// The compressor's level (0: its default).
    pub level: u32,
    /// Target uncompressed chunk size in bytes.
    pub size: u64,
}

/// Why a `tca.run` record cannot be read: one or more problems, each one
/// line, in the order of the record's layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunMetadataError {
    problems: Vec<String>,
    version: Option<u32>,
}

impl RunMetadataError {
    /// Every problem found.
    pub fn problems(&self) -> &[String] {
        &self.problems
    }

    /// The schema version the record names, when that is the problem (a
    /// version this crate does not read).
    pub fn unreadable_version(&self) -> Option<u32> {
        self.version
    }
}

impl fmt::Display for RunMetadataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.problems.join("; "))
    }
}

impl std::error::Error for RunMetadataError {}

/// A value from a hostile file, cut and flattened for a one-line message.
fn short(s: &str) -> String {
    const MAX: usize = 40;
    let mut t: String = s
        .chars()
        .take(MAX)
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if s.chars().count() > MAX {
        t.push_str("...");
    }
    t
}

/// Collects the problems of one record while its keys are read.
struct Reader<'a> {
    m: &'a BTreeMap<String, String>,
    problems: Vec<String>,
}

impl Reader<'_> {
    fn text(&mut self, k: &str) -> Option<&str> {
        let v = self.m.get(k).map(String::as_str);
        if v.is_none() {
            self.problems.push(format!("tca.run has no {k}"));
        }
        v
    }

    fn string(&mut self, k: &str) -> String {
        self.text(k).map(str::to_string).unwrap_or_default()
    }

    fn number<T: std::str::FromStr + Default>(&mut self, k: &str) -> T {
        let Some(v) = self.text(k) else {
            return T::default();
        };
        match v.parse() {
            Ok(x) => x,
            Err(_) => {
                let msg = format!("tca.run {k} `{}` is not a number in range", short(v));
                self.problems.push(msg);
                T::default()
            }
        }
    }

    fn optional_number<T: std::str::FromStr + Default>(&mut self, k: &str) -> Option<T> {
        self.m.contains_key(k).then(|| self.number(k))
    }

    /// The value of `k` as read by `from_name`, which knows it as `what`.
    fn named<T>(&mut self, k: &str, from_name: fn(&str) -> Option<T>, what: &str) -> Option<T> {
        let v = self.text(k)?;
        let x = from_name(v);
        if x.is_none() {
            let msg = format!("tca.run {k} `{}` is not {what}", short(v));
            self.problems.push(msg);
        }
        x
    }

    fn json<T: serde::de::DeserializeOwned>(&mut self, k: &str, v: &str) -> Option<T> {
        match serde_json::from_str(v) {
            Ok(x) => Some(x),
            Err(e) if e.is_data() => {
                let msg = format!("tca.run {k} does not match the schema: {e}");
                self.problems.push(msg);
                None
            }
            Err(e) => {
                self.problems.push(format!("tca.run {k} is not JSON: {e}"));
                None
            }
        }
    }
}

impl RunMetadata {
    /// Reads a `tca.run` record of any schema version from
    /// [`OLDEST_READABLE_VERSION`] to [`SCHEMA_VERSION`]. A newer (or older)
    /// version is refused before anything else is read, so it is never
    /// misread; otherwise every problem is listed.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, RunMetadataError> {
        let version = match m.get(key::SCHEMA_VERSION) {
            None => None,
            Some(v) => match v.parse::<u32>() {
                Ok(v) if (OLDEST_READABLE_VERSION..=SCHEMA_VERSION).contains(&v) => Some(v),
                Ok(v) => {
                    let newer = if v > SCHEMA_VERSION {
                        "; use a newer tca"
                    } else {
                        ""
                    };
                    return Err(RunMetadataError {
                        problems: vec![format!(
                            "schema version {v} is not one this tca reads (it reads {OLDEST_READABLE_VERSION} to {SCHEMA_VERSION}){newer}"
                        )],
                        version: Some(v),
                    });
                }
                Err(_) => {
                    return Err(RunMetadataError {
                        problems: vec![format!(
                            "tca.run schema_version `{}` is not a number",
                            short(v)
                        )],
                        version: None,
                    });
                }
            },
        };
        let mut r = Reader {
            m,
            problems: Vec::new(),
        };
        if version.is_none() {
            r.problems
                .push(format!("tca.run has no {}", key::SCHEMA_VERSION));
        }
        let schema_version = version.unwrap_or(SCHEMA_VERSION);
        let tool = r.string(key::TOOL);
        let tool_version = r.string(key::TOOL_VERSION);
        let command_line = match r.text(key::COMMAND_LINE).map(str::to_string) {
            Some(v) => r.json(key::COMMAND_LINE, &v).unwrap_or_default(),
            None => Vec::new(),
        };
        let config = match r.text(key::CONFIG).map(str::to_string) {
            Some(v) => r.json::<RunConfig>(key::CONFIG, &v),
            None => None,
        };
        let rng_algorithm = r.string(key::RNG_ALGORITHM);
        let init_from = match m.get(key::INIT_FROM) {
            Some(v) => r.json(key::INIT_FROM, v),
            None => None,
        };
        let chunks = m.get(key::COMPRESSION).map(|c| ChunkLayout {
            compression: c.clone(),
            level: r.number(key::COMPRESSION_LEVEL),
            size: r.number(key::CHUNK_SIZE),
        });
        let resumed = match m.get(key::RESUMED) {
            Some(v) => r.json(key::RESUMED, v).unwrap_or_default(),
            None => Vec::new(),
        };
        let warmup = r.number(key::WARMUP);
        let steps = r.number(key::STEPS);
        let model = r.string(key::MODEL);
        let scheme = if schema_version >= 3 {
            r.named(key::SCHEME, UpdateScheme::from_name, "an update scheme")
        } else {
            None
        };
        let cells: u64 = r.number(key::CELLS);
        let vehicles: u64 = r.number(key::VEHICLES);
        let vmax: u32 = r.number(key::VMAX);
        let seed: u64 = r.number(key::SEED);
        let encoding = r.named(
            key::ENCODING,
            MessageEncoding::from_name,
            "protobuf or json",
        );
        let time_offset_ns = r.number(key::TIME_OFFSET_NS);
        let ring_every = r.number(key::RING_EVERY);
        let ring = match m.get(key::RING_FIELDS) {
            Some(fields) => {
                let fields = fields.split(',').map(str::to_string).collect();
                let radius = r.number(key::RING_RADIUS);
                Some(RingLayout { fields, radius })
            }
            None => None,
        };
        let spacetime_every = r.number(key::SPACETIME_EVERY);
        let spacetime = r
            .optional_number::<u64>(key::SPACETIME_ROWS)
            .map(|rows| SpacetimeLayout {
                rows,
                width: r.number(key::SPACETIME_WIDTH),
                bin: r.number(key::SPACETIME_BIN),
            });
        // The flat entries repeat the configuration for readers that do
        // not parse JSON: they must say the same.
        if let Some(c) = &config {
            let same = [
                (key::MODEL, c.model == model, c.model.clone()),
                (key::CELLS, c.cells == cells, c.cells.to_string()),
                (
                    key::VEHICLES,
                    c.vehicles == vehicles,
                    c.vehicles.to_string(),
                ),
                (key::VMAX, c.vmax == vmax, c.vmax.to_string()),
                (key::SEED, c.seed == seed, c.seed.to_string()),
            ];
            for (k, ok, want) in same {
                if !ok && m.contains_key(k) && r.problems.is_empty() {
                    let have = m.get(k).map_or("", String::as_str);
                    r.problems.push(format!(
                        "tca.run {k} `{}` disagrees with config's {}",
                        short(have),
                        short(&want)
                    ));
                }
            }
        }
        match (config, encoding, r.problems.is_empty()) {
            (Some(config), Some(encoding), true) => Ok(Self {
                schema_version,
                tool,
                tool_version,
                command_line,
                config,
                rng_algorithm,
                init_from,
                warmup,
                steps,
                scheme,
                encoding,
                time_offset_ns,
                ring_every,
                ring,
                spacetime_every,
                spacetime,
                resumed,
                chunks,
            }),
            _ => Err(RunMetadataError {
                problems: r.problems,
                version: None,
            }),
        }
    }

    /// The record's entries, as the recorder writes them.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let c = &self.config;
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_string(), v);
        };
        put(key::SCHEMA_VERSION, self.schema_version.to_string());
        put(key::TOOL, self.tool.clone());
        put(key::TOOL_VERSION, self.tool_version.clone());
        // Serialising strings, numbers and enums into JSON cannot fail.
        put(
            key::COMMAND_LINE,
            serde_json::to_string(&self.command_line).unwrap_or_default(),
        );
        put(key::CONFIG, serde_json::to_string(c).unwrap_or_default());
        put(key::RNG_ALGORITHM, self.rng_algorithm.clone());
        if let Some(from) = &self.init_from {
            put(
                key::INIT_FROM,
                serde_json::to_string(from).unwrap_or_default(),
            );
        }
        put(key::WARMUP, self.warmup.to_string());
        put(key::STEPS, self.steps.to_string());
        put(key::MODEL, c.model.clone());
        if let Some(s) = self.scheme {
            put(key::SCHEME, s.name().to_string());
        }
        put(key::CELLS, c.cells.to_string());
        put(key::VEHICLES, c.vehicles.to_string());
        put(key::VMAX, c.vmax.to_string());
        put(key::SEED, c.seed.to_string());
        put(key::ENCODING, self.encoding.name().to_string());
        put(key::TIME_OFFSET_NS, self.time_offset_ns.to_string());
        put(key::RING_EVERY, self.ring_every.to_string());
        if let Some(ring) = &self.ring {
            put(key::RING_FIELDS, ring.fields.join(","));
            put(key::RING_RADIUS, ring.radius.to_string());
        }
        put(key::SPACETIME_EVERY, self.spacetime_every.to_string());
        if let Some(st) = self.spacetime {
            put(key::SPACETIME_ROWS, st.rows.to_string());
            put(key::SPACETIME_WIDTH, st.width.to_string());
            put(key::SPACETIME_BIN, st.bin.to_string());
        }
        if let Some(c) = &self.chunks {
            put(key::COMPRESSION, c.compression.clone());
            put(key::COMPRESSION_LEVEL, c.level.to_string());
            put(key::CHUNK_SIZE, c.size.to_string());
        }
        if !self.resumed.is_empty() {
            put(
                key::RESUMED,
                serde_json::to_string(&self.resumed).unwrap_or_default(),
            );
        }
        m
    }

    /// The update scheme: the recorded one, or for recordings before
    /// version 3 the one of the model's name ([`UpdateScheme::of_legacy_model`]).
    pub fn update_scheme(&self) -> Option<UpdateScheme> {
        self.scheme
            .or_else(|| UpdateScheme::of_legacy_model(&self.config.model))
    }

    /// The model's name.
    pub fn model(&self) -> &str {
        &self.config.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RunMetadata {
        RunMetadata {
            schema_version: SCHEMA_VERSION,
            tool: "tca".into(),
            tool_version: "1.2.3".into(),
            command_line: vec![
                "tca".into(),
                "run".into(),
                "--open".into(),
                "0.5:0.6".into(),
            ],
            config: RunConfig {
                model: "toca".into(),
                cells: 600,
                vehicles: 40,
                vmax: 5,
                p0: Schedule::Constant { value: 0.5 },
                p: Schedule::Ramp {
                    from: 0.0,
                    to: 0.1 + 0.2,
                    start: 10,
                    end: 90,
                },
                init: InitPositions::Jam,
                init_speed: InitSpeeds::Max,
                seed: u64::MAX,
                extra: Some(ExtraParams {
                    ps: 0.5,
                    pac: 0.9,
                    pdc: 0.9,
                    h: 1.12,
                    open: Some(OpenRoad {
                        alpha: 0.5,
                        beta: 0.6,
                    }),
                    light: Some(TrafficLight {
                        cell: 300,
                        green: 20,
                        red: 10,
                    }),
                    length: Some(3),
                    pb: None,
                    horizon: None,
                    security_gap: None,
                    road_lanes: None,
                    lane_change: None,
                }),
            },
            rng_algorithm: "xoshiro256++".into(),
            init_from: Some(InitFrom {
                file: "a b.mcap".into(),
                step: 7,
                vehicles: 12,
            }),
            warmup: 10,
            steps: 400,
            scheme: Some(UpdateScheme::Parallel),
            encoding: MessageEncoding::Json,
            time_offset_ns: 1_700_000_000_000_000_000,
            ring_every: 7,
            ring: Some(RingLayout {
                fields: vec!["x".into(), "y".into()],
                radius: 100.0,
            }),
            spacetime_every: 13,
            spacetime: Some(SpacetimeLayout {
                rows: 200,
                width: 600,
                bin: 1,
            }),
            resumed: vec![120, 4000],
            chunks: Some(ChunkLayout {
                compression: "lz4".into(),
                level: 3,
                size: 65536,
            }),
        }
    }

    #[test]
    fn round_trips_exactly() {
        let run = sample();
        let m = run.to_metadata();
        assert_eq!(m[key::SCHEME], "parallel");
        assert_eq!(m[key::RING_RADIUS], "100");
        assert_eq!(RunMetadata::from_metadata(&m).unwrap(), run);
        assert_eq!(m[key::RESUMED], "[120,4000]");
        assert!(m[key::CONFIG].contains(r#""length":3"#));
        assert_eq!(run.config.length(), 3);
        let mut one = run.config.clone();
        one.extra.as_mut().unwrap().length = None;
        assert_eq!(one.length(), 1);
        assert!(!serde_json::to_string(&one).unwrap().contains("length"));
        let bare = RunMetadata {
            init_from: None,
            resumed: Vec::new(),
            chunks: None,
            ring: None,
            spacetime: None,
            ring_every: 0,
            spacetime_every: 0,
            config: RunConfig {
                extra: None,
                ..run.config.clone()
            },
            ..run
        };
        let m = bare.to_metadata();
        assert!(!m.contains_key(key::INIT_FROM) && !m.contains_key(key::SPACETIME_ROWS));
        assert!(!m.contains_key(key::RESUMED));
        assert!(!m[key::CONFIG].contains("extra"));
        assert_eq!(RunMetadata::from_metadata(&m).unwrap(), bare);
    }

    #[test]
    fn every_written_key_is_in_the_json_schema_and_every_required_one_is_written() {
        let schema: serde_json::Value = serde_json::from_str(RUN_JSON_SCHEMA).unwrap();
        let m = sample().to_metadata();
        for k in m.keys() {
            assert!(
                schema["properties"].get(k).is_some(),
                "{k} is not in the schema"
            );
        }
        for k in schema["required"].as_array().unwrap() {
            assert!(m.contains_key(k.as_str().unwrap()), "{k} is not written");
        }
    }

    #[test]
    fn version_2_records_read_without_a_scheme() {
        let mut m = sample().to_metadata();
        m.insert(key::SCHEMA_VERSION.into(), "2".into());
        m.remove(key::SCHEME);
        let run = RunMetadata::from_metadata(&m).unwrap();
        assert_eq!(run.scheme, None);
        assert_eq!(run.update_scheme(), Some(UpdateScheme::Parallel));
        // Version 3 needs it.
        m.insert(key::SCHEMA_VERSION.into(), "3".into());
        let e = RunMetadata::from_metadata(&m).unwrap_err();
        assert_eq!(e.to_string(), "tca.run has no scheme");
    }

    #[test]
    fn newer_versions_and_malformed_records_are_refused_in_one_line() {
        let mut m = sample().to_metadata();
        m.insert(key::SCHEMA_VERSION.into(), "8".into());
        let e = RunMetadata::from_metadata(&m).unwrap_err();
        assert_eq!(e.unreadable_version(), Some(8));
        assert_eq!(
            e.to_string(),
            "schema version 8 is not one this tca reads (it reads 1 to 7); use a newer tca"
        );
        let mut m = sample().to_metadata();
        m.insert(key::CELLS.into(), "many\nlines".into());
        m.insert(key::CONFIG.into(), r#"{"model":"vdr"}"#.into());
        m.insert(key::SCHEME.into(), "diagonal".into());
        m.remove(key::TOOL);
        let e = RunMetadata::from_metadata(&m).unwrap_err();
        assert_eq!(e.problems().len(), 4, "{e}");
        assert!(!e.to_string().contains('\n'), "{e}");
        assert!(
            e.to_string().contains("config does not match the schema"),
            "{e}"
        );
        // Flat entries that contradict the configuration.
        let mut m = sample().to_metadata();
        m.insert(key::VEHICLES.into(), "41".into());
        let e = RunMetadata::from_metadata(&m).unwrap_err();
        assert_eq!(
            e.to_string(),
            "tca.run vehicles `41` disagrees with config's 40"
        );
        let mut m = sample().to_metadata();
        m.insert(key::CONFIG.into(), "{".into());
        let e = RunMetadata::from_metadata(&m).unwrap_err();
        assert!(
            e.to_string().starts_with("tca.run config is not JSON"),
            "{e}"
        );
    }
}
