//! The checks of `tca check`, fed one MCAP record at a time.

use std::collections::BTreeMap;
use std::fmt;

use mcap::records::Record;
use tca_schema::run::{RunMetadata, UpdateScheme};
use tca_schema::{MessageEncoding, Metrics, State, encoding, metadata, schema_name, topic};

use crate::read::{Ending, Pass};

/// On an open road of several road lanes road lane l numbers its entrants
/// from `l << ID_LANE_SHIFT` (tca-sim's `multilane::ID_LANE_SHIFT`, which
/// schema version 7 fixes).
const ID_LANE_SHIFT: u32 = 48;
use crate::words::count;

/// What kind of problem; [`Report::counts`] is keyed by [`Kind::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    /// The MCAP framing: unreadable records, a truncated file.
    Format,
    /// Schemas and channels: missing, misnamed, wrongly encoded, unknown ids.
    Schema,
    /// `tca.run`, `tca.summary`, `tca.recovered`: missing or unparseable
    /// values, an unknown schema version, a summary that disagrees.
    Metadata,
    /// A message that does not decode.
    Decode,
    /// Steps not counting up by one from 0.
    Continuity,
    /// A vehicle count that changes or disagrees with `tca.run`; on an open
    /// road, one that entries and exits do not account for, identities
    /// that go back, an entrant not at the entry.
    Vehicles,
    /// A state that is not a ring: positions out of range, out of order or
    /// sharing cells, vehicles of L cells overlapping, gaps that do not
    /// close the ring, a ring size that changes.
    Ring,
    /// A speed above vmax.
    Speed,
    /// A vehicle that moved further than its gap at the previous step.
    Gap,
    /// A vehicle that passed its leader.
    Overtaking,
    /// A vehicle whose move is not its new speed (parallel and sequential
    /// updates move every vehicle by its speed), or that left an open road
    /// short of its end.
    Motion,
    /// `/tca/metrics` disagreeing with `/tca/state`.
    Metrics,
    /// Brake lights (brake-light model) missing, or inconsistent with the
    /// speeds: a light is on exactly when the vehicle braked by its rules
    /// (lit: slower than before; off: at most one cell/s slower).
    Lights,
    /// A ring of several road lanes (schema version 6): road lanes missing
    /// or out of range, a lane change of more than one road lane in a
    /// step, one under the rules `none`, into a taken cell or with fewer
    /// empty cells behind in the new road lane than the look-back
    /// ℓ_o,back allows (the safety criterion), one the incentive or the
    /// other road lane's room did not allow, or two vehicles changing
    /// into one cell.
    LaneChange,
}

impl Kind {
    /// The kind's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Format => "format",
            Self::Schema => "schema",
            Self::Metadata => "metadata",
            Self::Decode => "decode",
            Self::Continuity => "continuity",
            Self::Vehicles => "vehicles",
            Self::Ring => "ring",
            Self::Speed => "speed",
            Self::Gap => "gap",
            Self::Overtaking => "overtaking",
            Self::Motion => "motion",
            Self::Metrics => "metrics",
            Self::Lights => "lights",
            Self::LaneChange => "lane-change",
        }
    }
}

/// One problem found in a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// The step it concerns, when it concerns one.
    pub step: Option<u64>,
    /// Its kind.
    pub kind: Kind,
    /// What is wrong, in one line.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.step {
            Some(s) => write!(f, "step {s}: {}: {}", self.kind.name(), self.message),
            None => write!(f, "{}: {}", self.kind.name(), self.message),
        }
    }
}

/// How the model moves vehicles, which decides the invariants that hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// Every vehicle moves by its new speed, at most its old gap.
    Parallel,
    /// One sweep (Emmerich-Rank): every vehicle moves by its new speed,
    /// and may use the room its leader just made.
    Sequential,
    /// N random picks (TASEP): a vehicle may move several times a step.
    RandomSequential,
    /// A model this version does not know: only the model-independent
    /// invariants are checked.
    Unknown,
}

impl Scheme {
    /// The scheme a `tca.run` record names, or for recordings before
    /// schema version 3 that of its model
    /// ([`UpdateScheme::of_legacy_model`]).
    pub fn of(run: &RunMetadata) -> Self {
        run.update_scheme().map_or(Self::Unknown, Self::from)
    }
}

impl From<UpdateScheme> for Scheme {
    fn from(s: UpdateScheme) -> Self {
        match s {
            UpdateScheme::Parallel => Self::Parallel,
            UpdateScheme::Sequential => Self::Sequential,
            UpdateScheme::RandomSequential => Self::RandomSequential,
        }
    }
}

/// The result of a check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Report {
    /// The first problems found, in file order, at most the verifier's
    /// `max_listed`.
    pub problems: Vec<Problem>,
    /// Every problem found, by [`Kind::name`].
    pub counts: BTreeMap<&'static str, u64>,
    /// `/tca/state` messages read.
    pub states: u64,
    /// The last step on `/tca/state`.
    pub last_step: Option<u64>,
    /// Vehicle count N (from the first state).
    pub vehicles: Option<usize>,
    /// Whether the first state is of an open road (N then varies).
    pub open: bool,
    /// Ring size K (from the first state).
    pub cells: Option<u32>,
    /// The model named in `tca.run`.
    pub model: Option<String>,
    /// Whether the file is finished (footer and end magic read).
    pub complete: bool,
    /// `interrupted` from `tca.summary`, if there is one.
    pub interrupted: Option<bool>,
    /// Whether `tca.recovered` marks the file as written by `tca recover`.
    pub recovered: bool,
    /// Remarks that are not problems (what was not checked, and why).
    pub notes: Vec<String>,
    /// Messages on every topic, by topic (unknown channel ids as `#id`).
    pub messages: BTreeMap<String, u64>,
}

impl Report {
    /// Total number of problems.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// No problem at all.
    pub fn is_clean(&self) -> bool {
        self.total() == 0
    }
}

/// What a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    State,
    Metrics,
    Checkpoint,
    Other,
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    role: Role,
    json: bool,
    usable: bool,
}

/// The values of `tca.run` the checks use.
#[derive(Debug, Clone, Default)]
struct RunMeta {
    cells: Option<u32>,
    vehicles: Option<usize>,
    vmax: Option<u32>,
    model: Option<String>,
    /// Whether the config describes an open road.
    open: bool,
    /// Vehicle length L in cells (`None`: no record, so 1).
    length: Option<u32>,
    /// The brake-light model: states carry brake lights, and vehicles may
    /// move beyond their gap into the room their leader leaves.
    lights: bool,
    /// Road lanes R (schema version 6; 1 without the entry).
    road_lanes: u32,
    /// The lane-change rules of a road of several road lanes.
    lane_change: Option<tca_schema::run::LaneChangeRules>,
}

impl RunMeta {
    /// The vehicle length L: the record's, else 1.
    fn length(&self) -> u32 {
        self.length.unwrap_or(1)
    }
}

/// One decoded configuration with its absolute positions.
#[derive(Debug, Default)]
struct Frame {
    state: State,
    positions: Vec<u32>,
}

/// Checks a recording fed to it record by record (see the crate docs).
#[derive(Debug)]
pub struct Verifier {
    max_listed: usize,
    problems: Vec<Problem>,
    counts: BTreeMap<&'static str, u64>,
    schemas: BTreeMap<u16, (String, String)>,
    channels: BTreeMap<u16, ChannelInfo>,
    unknown_channels: BTreeMap<u16, u64>,
    messages: BTreeMap<String, u64>,
    run: Option<RunMeta>,
    scheme: Scheme,
    summary: Option<BTreeMap<String, String>>,
    recovered: Option<BTreeMap<String, String>>,
    prev: Option<Frame>,
    cur: Frame,
    states: u64,
    last_step: Option<u64>,
    first_vehicles: Option<usize>,
    first_cells: Option<u32>,
    first_open: Option<bool>,
    /// Step and vehicle count of the latest usable state, for the metrics
    /// of an open road, whose N varies.
    state_n: Option<(u64, usize)>,
    last_metrics: Option<u64>,
    metrics: Metrics,
    notes: Vec<String>,
}

impl Verifier {
    /// A verifier that lists at most `max_listed` problems (all are
    /// counted).
    pub fn new(max_listed: usize) -> Self {
        Self {
            max_listed,
            problems: Vec::new(),
            counts: BTreeMap::new(),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            unknown_channels: BTreeMap::new(),
            messages: BTreeMap::new(),
            run: None,
            scheme: Scheme::Unknown,
            summary: None,
            recovered: None,
            prev: None,
            cur: Frame::default(),
            states: 0,
            last_step: None,
            first_vehicles: None,
            first_cells: None,
            first_open: None,
            state_n: None,
            last_metrics: None,
            metrics: Metrics::default(),
            notes: Vec::new(),
        }
    }

    fn problem(&mut self, step: Option<u64>, kind: Kind, message: impl Into<String>) {
        *self.counts.entry(kind.name()).or_default() += 1;
        if self.problems.len() < self.max_listed {
            self.problems.push(Problem {
                step,
                kind,
                message: message.into(),
            });
        }
    }

    /// Takes the next record of the file.
    pub fn record(&mut self, rec: &Record<'_>) {
        match rec {
            Record::Schema { header, .. } => {
                if header.id == 0 {
                    self.problem(None, Kind::Schema, "a schema record with id 0");
                } else if let Some((name, _)) = self.schemas.get(&header.id)
                    && *name != header.name
                {
                    let msg = format!(
                        "schema id {} declared twice, as `{name}` and `{}`",
                        header.id, header.name
                    );
                    self.problem(None, Kind::Schema, msg);
                } else {
                    self.schemas
                        .insert(header.id, (header.name.clone(), header.encoding.clone()));
                }
            }
            Record::Channel(c) => self.channel(c),
            Record::Message { header, data } => self.message(header.channel_id, data),
            Record::Metadata(m) => self.metadata(&m.name, &m.metadata),
            _ => {}
        }
    }

    fn channel(&mut self, c: &mcap::records::Channel) {
        let (role, want_schema) = match c.topic.as_str() {
            topic::STATE => (Role::State, Some(schema_name::STATE)),
            topic::METRICS => (Role::Metrics, Some(schema_name::METRICS)),
            topic::CHECKPOINT => (Role::Checkpoint, Some(schema_name::CHECKPOINT)),
            _ => (Role::Other, None),
        };
        if let Some(old) = self.channels.get(&c.id) {
            if old.topic != c.topic {
                let msg = format!(
                    "channel id {} declared twice, for {} and {}",
                    c.id, old.topic, c.topic
                );
                self.problem(None, Kind::Schema, msg);
            }
            return;
        }
        if role != Role::Other
            && let Some(other) = self.channels.values().find(|o| o.topic == c.topic)
        {
            let _ = other;
            let msg = format!("a second channel for {} (id {})", c.topic, c.id);
            self.problem(None, Kind::Schema, msg);
            return;
        }
        let mut usable = true;
        let json = c.message_encoding == encoding::JSON;
        if let Some(want) = want_schema {
            if c.message_encoding != encoding::PROTOBUF && !json {
                let msg = format!(
                    "channel {} has message encoding `{}` (expected protobuf or json)",
                    c.topic, c.message_encoding
                );
                self.problem(None, Kind::Schema, msg);
                usable = false;
            }
            match self.schemas.get(&c.schema_id).cloned() {
                None => {
                    let msg = format!(
                        "channel {} refers to schema id {}, which no schema record declares",
                        c.topic, c.schema_id
                    );
                    self.problem(None, Kind::Schema, msg);
                    usable = false;
                }
                Some((name, enc)) => {
                    if name != want {
                        let msg =
                            format!("channel {} has schema `{name}` (expected {want})", c.topic);
                        self.problem(None, Kind::Schema, msg);
                        usable = false;
                    }
                    let want_enc = if json {
                        encoding::JSON_SCHEMA
                    } else {
                        encoding::PROTOBUF_SCHEMA
                    };
                    if usable && enc != want_enc {
                        let msg = format!(
                            "channel {} has schema encoding `{enc}` for message encoding `{}` (expected {want_enc})",
                            c.topic, c.message_encoding
                        );
                        self.problem(None, Kind::Schema, msg);
                    }
                }
            }
        } else if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
            let msg = format!(
                "channel {} refers to schema id {}, which no schema record declares",
                c.topic, c.schema_id
            );
            self.problem(None, Kind::Schema, msg);
        }
        self.channels.insert(
            c.id,
            ChannelInfo {
                topic: c.topic.clone(),
                role,
                json,
                usable,
            },
        );
    }

    fn metadata(&mut self, name: &str, m: &BTreeMap<String, String>) {
        match name {
            metadata::RUN => {
                if self.run.is_some() {
                    self.problem(None, Kind::Metadata, "a second tca.run record");
                    return;
                }
                let meta = match RunMetadata::from_metadata(m) {
                    Ok(meta) => meta,
                    Err(e) => {
                        for p in e.problems() {
                            self.problem(None, Kind::Metadata, p.clone());
                        }
                        // Checked without it: an unreadable record must not
                        // stop the checks of the messages.
                        self.run = Some(RunMeta::default());
                        return;
                    }
                };
                let c = &meta.config;
                let run = RunMeta {
                    cells: u32::try_from(c.cells).ok(),
                    vehicles: usize::try_from(c.vehicles).ok(),
                    vmax: Some(c.vmax),
                    model: Some(c.model.clone()),
                    open: c.is_open(),
                    length: Some(c.length()),
                    lights: c.has_brake_lights(),
                    road_lanes: c.road_lanes(),
                    lane_change: c.lane_change(),
                };
                self.scheme = Scheme::of(&meta);
                if self.scheme == Scheme::Unknown {
                    let note = format!(
                        "model `{}` is unknown here: only the model-independent invariants were checked",
                        short(meta.model())
                    );
                    self.notes.push(note);
                }
                self.run = Some(run);
            }
            metadata::SUMMARY => {
                if self.summary.is_some() {
                    self.problem(None, Kind::Metadata, "a second tca.summary record");
                }
                self.summary = Some(m.clone());
            }
            metadata::RECOVERED => self.recovered = Some(m.clone()),
            _ => {}
        }
    }

    fn message(&mut self, channel_id: u16, data: &[u8]) {
        let Some(info) = self.channels.get(&channel_id) else {
            let seen = self.unknown_channels.entry(channel_id).or_default();
            *seen += 1;
            *self.messages.entry(format!("#{channel_id}")).or_default() += 1;
            if *seen == 1 {
                let msg = format!(
                    "a message on channel id {channel_id}, which no channel record declares"
                );
                self.problem(self.last_step, Kind::Schema, msg);
            }
            return;
        };
        *self.messages.entry(info.topic.clone()).or_default() += 1;
        let (role, json, usable) = (info.role, info.json, info.usable);
        if !usable {
            return;
        }
        match role {
            Role::State => self.state(data, json),
            Role::Metrics => self.metric(data, json),
            Role::Checkpoint => self.checkpoint(data, json),
            Role::Other => {}
        }
    }

    /// A checkpoint follows the state of its step and holds whole
    /// generator states: one 32-byte state per lane of each stream, and
    /// the sequential stream's 32 bytes (a road of several road lanes:
    /// each road lane's, and the lane-change stream's).
    fn checkpoint(&mut self, data: &[u8], json: bool) {
        let c = match tca_schema::decode_checkpoint(encoding_of(json), data) {
            Ok(c) => c,
            Err(e) => {
                let msg = format!("a {} message does not decode: {e}", topic::CHECKPOINT);
                self.problem(self.last_step, Kind::Decode, msg);
                return;
            }
        };
        let stream = 32 * c.lanes as usize;
        // A road of R road lanes holds R sequential streams and the
        // lane-change stream (schema version 6).
        let road_lanes = self.road_lanes() as usize;
        if road_lanes > 1 {
            let streams: u64 = c.road_lane_streams.iter().map(|&n| u64::from(n)).sum();
            let fits = c.road_lane_streams.len() == road_lanes
                && c.road_lane_first.len() == road_lanes
                && c.lane_change.len() == 32
                && stream > 0
                && c.streams.len() as u64 == streams * stream as u64;
            if !fits {
                let msg = format!(
                    "{} of step {} does not hold the streams of {road_lanes} road lanes ({} stream counts, {} ring starts, {} lane-change bytes, {} stream bytes)",
                    topic::CHECKPOINT,
                    c.step,
                    c.road_lane_streams.len(),
                    c.road_lane_first.len(),
                    c.lane_change.len(),
                    c.streams.len()
                );
                self.problem(Some(c.step), Kind::Decode, msg);
            }
        }
        if c.lanes == 0
            || !c.streams.len().is_multiple_of(stream)
            || c.sequential.len() != 32 * road_lanes
        {
            let msg = format!(
                "{} of step {} holds {} stream bytes for {} lanes and {} sequential bytes (expected whole 32-byte states)",
                topic::CHECKPOINT,
                c.step,
                c.streams.len(),
                c.lanes,
                c.sequential.len()
            );
            self.problem(Some(c.step), Kind::Decode, msg);
        }
        if self.last_step != Some(c.step) {
            let msg = format!(
                "{} of step {} does not follow the state of its step (last state: {})",
                topic::CHECKPOINT,
                c.step,
                self.last_step
                    .map_or_else(|| "none".to_string(), |s| s.to_string())
            );
            self.problem(Some(c.step), Kind::Continuity, msg);
        }
    }

    fn metric(&mut self, data: &[u8], json: bool) {
        let after = self.last_metrics;
        let mut m = std::mem::take(&mut self.metrics);
        let decoded = tca_schema::decode_metrics(encoding_of(json), data, &mut m);
        let m = match decoded {
            Ok(()) => m,
            Err(e) => {
                let step = after.map(|s| s + 1);
                self.problem(
                    step,
                    Kind::Decode,
                    format!("a {} message does not decode: {e}", topic::METRICS),
                );
                return;
            }
        };
        let expected = after.map_or(0, |s| s.saturating_add(1));
        if m.step != expected {
            let msg = format!(
                "{} jumps to step {} (expected {expected})",
                topic::METRICS,
                m.step
            );
            self.problem(Some(m.step), Kind::Continuity, msg);
        }
        // An open road's N is that of the state of the same step.
        let n = if self.first_open == Some(true) {
            self.state_n.filter(|&(s, _)| s == m.step).map(|(_, n)| n)
        } else {
            self.run
                .as_ref()
                .and_then(|r| r.vehicles)
                .or(self.first_vehicles)
        };
        if let Some(n) = n
            && m.vehicles as usize != n
        {
            let msg = format!(
                "{} counts {}, the recording {n}",
                topic::METRICS,
                count(m.vehicles.into(), "vehicle")
            );
            self.problem(Some(m.step), Kind::Metrics, msg);
        }
        self.last_metrics = Some(m.step);
        self.metrics = m;
    }

    fn state(&mut self, data: &[u8], json: bool) {
        let mut frame = std::mem::take(&mut self.cur);
        let decoded = tca_schema::decode_state(encoding_of(json), data, &mut frame.state);
        let expected = self.last_step.map_or(0, |s| s.saturating_add(1));
        if let Err(e) = decoded {
            let msg = format!("a {} message does not decode: {e}", topic::STATE);
            self.problem(Some(expected), Kind::Decode, msg);
            self.cur = frame;
            self.forget();
            return;
        }
        self.states += 1;
        let step = frame.state.step;
        if step != expected {
            let msg = format!(
                "{} jumps to step {step} (expected {expected})",
                topic::STATE
            );
            self.problem(Some(step), Kind::Continuity, msg);
        }
        let consecutive = self
            .last_step
            .is_some_and(|s| s.checked_add(1) == Some(step));
        self.last_step = Some(step);
        let ok = self.shape(step, &mut frame);
        self.state_n = Some((step, frame.state.speed.len()));
        if !ok {
            self.cur = frame;
            self.forget();
            return;
        }
        self.speeds(step, &frame.state);
        self.lights_present(step, &frame.state);
        if consecutive && let Some(prev) = self.prev.take() {
            if !frame.state.view().has_lanes() && !frame.state.view().is_open_lanes() {
                self.moves(step, &prev, &frame);
            } else if frame.state.open {
                self.open_lane_moves(step, &prev, &frame);
            } else if prev.state.lane.len() == prev.state.speed.len() {
                self.lane_moves(step, &prev, &frame);
            }
            self.cur = prev;
        }
        self.prev = Some(frame);
    }

    /// Drops the previous frame, so the next state is not compared with a
    /// state that was unusable or missing.
    fn forget(&mut self) {
        if let Some(prev) = self.prev.take() {
            self.cur = prev;
        }
    }

    /// Vehicle count, ring size and ring shape; false if the state cannot
    /// be used for further checks.
    fn shape(&mut self, step: u64, frame: &mut Frame) -> bool {
        let s = &frame.state;
        let n = s.speed.len();
        let first_n = *self.first_vehicles.get_or_insert(n);
        let first_k = *self.first_cells.get_or_insert(s.cells);
        let first_open = *self.first_open.get_or_insert(s.open);
        let (meta_n, meta_k, meta_open) = self
            .run
            .as_ref()
            .map_or((None, None, None), |r| (r.vehicles, r.cells, Some(r.open)));
        let mut ok = true;
        let what = |open: bool| if open { "an open road" } else { "a ring" };
        if let Some(want) = meta_open.filter(|&o| o != s.open) {
            let msg = format!("{}, tca.run describes {}", what(s.open), what(want));
            self.problem(Some(step), Kind::Ring, msg);
            ok = false;
        } else if s.open != first_open {
            let msg = format!("{}, the first state was {}", what(s.open), what(first_open));
            self.problem(Some(step), Kind::Ring, msg);
            ok = false;
        }
        if s.gap.len() != n {
            let msg = format!(
                "{} gaps but {n} speeds: positions and vehicles differ in number",
                s.gap.len()
            );
            self.problem(Some(step), Kind::Ring, msg);
            return false;
        }
        if s.open {
            // N varies: the step-to-step checks account for it, and step 0
            // must hold the vehicles tca.run starts with.
            if let Some(want) = meta_n.filter(|&w| step == 0 && w != n) {
                let msg = format!(
                    "{} at step 0, tca.run says {want}",
                    count(n as u64, "vehicle")
                );
                self.problem(Some(step), Kind::Vehicles, msg);
            }
        } else if let Some(want) = meta_n.filter(|&w| w != n) {
            let msg = format!("{}, tca.run says {want}", count(n as u64, "vehicle"));
            self.problem(Some(step), Kind::Vehicles, msg);
            ok = false;
        } else if n != first_n {
            let msg = format!("{}, step 0 had {first_n}", count(n as u64, "vehicle"));
            self.problem(Some(step), Kind::Vehicles, msg);
            ok = false;
        }
        if let Some(want) = meta_k.filter(|&w| w != s.cells) {
            let msg = format!(
                "a ring of {}, tca.run says {want}",
                count(s.cells.into(), "cell")
            );
            self.problem(Some(step), Kind::Ring, msg);
            ok = false;
        } else if s.cells != first_k {
            let msg = format!(
                "a ring of {}, the first state had {first_k}",
                count(s.cells.into(), "cell")
            );
            self.problem(Some(step), Kind::Ring, msg);
            ok = false;
        }
        let road_lanes = self.road_lanes();
        if n as u64 > u64::from(s.cells) * u64::from(road_lanes) {
            let msg = format!(
                "{} on {}",
                count(n as u64, "vehicle"),
                count(u64::from(s.cells) * u64::from(road_lanes), "cell")
            );
            self.problem(Some(step), Kind::Ring, msg);
            return false;
        }
        if (road_lanes > 1 || !s.lane.is_empty()) && !self.lanes_shape(step, road_lanes, s) {
            return false;
        }
        // Vehicles of L cells: every gap but an open road's last (which
        // reaches the road's end) must leave room for the leader's body
        // (on several road lanes, whose states list vehicles in identity
        // order, within each road lane below).
        let length = self.length();
        if length > 1 && road_lanes == 1 {
            let led = if s.open { n.saturating_sub(1) } else { n };
            let mut short = s.gap[..led]
                .iter()
                .enumerate()
                .filter(|(_, g)| **g < length - 1);
            if let Some((i, g)) = short.next() {
                let count = 1 + short.count();
                let msg = format!(
                    "{count} vehicles overlap their leader, vehicles being {length} cells long (first: vehicle {i}, {g} cells to its leader's front minus one)"
                );
                self.problem(Some(step), Kind::Ring, msg);
                return false;
            }
        }
        if let Err(e) = frame.state.positions_into(&mut frame.positions) {
            let kind = match e {
                tca_schema::StateError::Brake { .. }
                | tca_schema::StateError::BrakeValue { .. } => Kind::Lights,
                _ => Kind::Ring,
            };
            let msg = match e {
                tca_schema::StateError::FirstPosition { first, cells, .. } => {
                    format!(
                        "position {first} of vehicle 0 is outside the ring of {}",
                        count(cells.into(), "cell")
                    )
                }
                tca_schema::StateError::NotClosed {
                    gap_sum,
                    vehicles,
                    cells,
                    ..
                } => format!(
                    "gaps summing to {gap_sum} and {vehicles} vehicles do not fill {cells} cells: positions out of range, out of ring order or sharing cells"
                ),
                tca_schema::StateError::NotEnded {
                    gap_sum,
                    vehicles,
                    cells,
                    first,
                    ..
                } => format!(
                    "first position {first}, gaps summing to {gap_sum} and {vehicles} vehicles do not end at the end of the open road of {cells} cells: positions out of range, out of order or sharing cells"
                ),
                e => e
                    .to_string()
                    .split_once(": ")
                    .map_or_else(|| e.to_string(), |(_, m)| m.to_string()),
            };
            self.problem(Some(step), kind, msg);
            return false;
        }
        if road_lanes > 1 && s.open && !self.open_lanes_listed(step, frame) {
            return false;
        }
        let s = &frame.state;
        if road_lanes > 1 {
            let lanes =
                crate::lanes::sorted(&frame.positions, &frame.state.lane, road_lanes as usize);
            if let Some((l, x, a, b, d)) = crate::lanes::overlap(&lanes, s.cells, length, s.open) {
                let (a, b) = (s.identity(a as usize), s.identity(b as usize));
                let msg = if d == 0 {
                    format!("vehicles {a} and {b} share cell {x} of road lane {l}")
                } else {
                    format!(
                        "vehicles {a} and {b} overlap in road lane {l}, fronts {d} apart (cells {x} and on), vehicles being {length} cells long"
                    )
                };
                self.problem(Some(step), Kind::Ring, msg);
                return false;
            }
        }
        ok
    }

    /// Road lanes R of the recording (1 without a usable record).
    fn road_lanes(&self) -> u32 {
        self.run.as_ref().map_or(1, |r| r.road_lanes).max(1)
    }

    /// A state of a ring of several road lanes carries one road lane per
    /// vehicle, each below R; a single-lane one carries none.
    fn lanes_shape(&mut self, step: u64, road_lanes: u32, s: &State) -> bool {
        let n = s.speed.len();
        let msg = if road_lanes == 1 {
            Some(format!(
                "{} road lanes given in a recording of one road lane",
                s.lane.len()
            ))
        } else if s.lane.len() != n {
            Some(format!(
                "{} road lanes given for {}",
                s.lane.len(),
                count(n as u64, "vehicle")
            ))
        } else if s.open && s.lane_next_id.len() != road_lanes as usize {
            Some(format!(
                "an open road of {road_lanes} road lanes with {} next identities",
                s.lane_next_id.len()
            ))
        } else if let Some(j) = s.exit_lane.iter().position(|&l| u32::from(l) >= road_lanes) {
            Some(format!(
                "a vehicle left from road lane {}, beyond the {road_lanes} road lanes",
                s.exit_lane[j]
            ))
        } else {
            s.lane
                .iter()
                .position(|&l| u32::from(l) >= road_lanes)
                .map(|i| {
                    format!(
                        "vehicle {i} in road lane {}, beyond the {road_lanes} road lanes",
                        s.lane[i]
                    )
                })
        };
        match msg {
            Some(msg) => {
                self.problem(Some(step), Kind::LaneChange, msg);
                false
            }
            None => true,
        }
    }

    /// An open road of several road lanes (schema version 7) lists its
    /// vehicles road lane by road lane, each in driving order, each
    /// identity once and from the range of a road lane there is; false if
    /// not.
    fn open_lanes_listed(&mut self, step: u64, frame: &Frame) -> bool {
        let s = &frame.state;
        let road_lanes = u64::from(self.road_lanes());
        let x = &frame.positions;
        let msg = if let Some(i) =
            (1..s.lane.len()).find(|&i| (s.lane[i - 1], x[i - 1]) >= (s.lane[i], x[i]))
        {
            Some(format!(
                "vehicle {} (road lane {}, cell {}) listed after vehicle {} (road lane {}, cell {}): not road lane by road lane in driving order",
                s.id[i],
                s.lane[i],
                x[i],
                s.id[i - 1],
                s.lane[i - 1],
                x[i - 1]
            ))
        } else if let Some(&id) = s.id.iter().find(|&&id| id >> ID_LANE_SHIFT >= road_lanes) {
            Some(format!(
                "identity {id} from road lane {}, beyond the {road_lanes} road lanes",
                id >> ID_LANE_SHIFT
            ))
        } else {
            let mut ids = s.id.clone();
            ids.sort_unstable();
            ids.windows(2)
                .find(|w| w[0] == w[1])
                .map(|w| format!("identity {} given to two vehicles", w[0]))
        };
        match msg {
            Some(msg) => {
                self.problem(Some(step), Kind::Vehicles, msg);
                false
            }
            None => true,
        }
    }

    /// The invariants between two consecutive states of an open road of
    /// several road lanes, vehicles matched by identity: every vehicle of
    /// the step before is on the road or among the leavers, a leaver left
    /// past the end of its road lane, an entrant stands at cell 0 of the
    /// road lane whose next identity it took, one a road lane at most; then
    /// the lane changes and moves as on a ring ([`crate::lanes::open_step`]).
    fn open_lane_moves(&mut self, step: u64, prev: &Frame, cur: &Frame) {
        let (ps, cs) = (&prev.state, &cur.state);
        if ps.cells != cs.cells || !ps.view().is_open_lanes() || self.scheme == Scheme::Unknown {
            return;
        }
        let k = u64::from(cs.cells);
        let index = |ids: &[u64]| {
            let mut v: Vec<(u64, usize)> = ids.iter().copied().zip(0..).collect();
            v.sort_unstable();
            v
        };
        let find = |v: &[(u64, usize)], id: u64| {
            v.binary_search_by_key(&id, |&(i, _)| i)
                .ok()
                .map(|j| v[j].1)
        };
        let (now, gone) = (index(&cs.id), index(&cs.exit_id));
        let was = index(&ps.id);
        let mut vehicles = Vec::new();
        let mut moved = Vec::with_capacity(ps.id.len());
        for (i, &id) in ps.id.iter().enumerate() {
            let w = (prev.positions[i], ps.speed[i], ps.lane[i]);
            match (find(&now, id), find(&gone, id)) {
                (Some(j), None) => moved.push(crate::lanes::Moved {
                    id,
                    was: w,
                    now: (u64::from(cur.positions[j]), cs.speed[j], cs.lane[j]),
                }),
                (None, Some(e)) => {
                    let v = cs.exit_speed[e];
                    let to = u64::from(w.0) + u64::from(v);
                    if to < k {
                        self.problem(
                            Some(step),
                            Kind::Motion,
                            format!(
                                "vehicle {id} left the road from cell {} at speed {v}, short of the end at cell {k}",
                                w.0
                            ),
                        );
                    }
                    moved.push(crate::lanes::Moved {
                        id,
                        was: w,
                        now: (to, v, cs.exit_lane[e]),
                    });
                }
                (Some(_), Some(_)) => {
                    vehicles.push(format!("vehicle {id} left the road but is still on it"))
                }
                (None, None) => vehicles.push(format!(
                    "vehicle {id} vanished from road lane {} without leaving",
                    w.2
                )),
            }
        }
        if let Some(&id) = cs.exit_id.iter().find(|&&id| find(&was, id).is_none()) {
            vehicles.push(format!("vehicle {id} left the road without being on it"));
        }
        // Entrants: at cell 0 standing, each with its road lane's next
        // identity, which then counts on by one.
        let mut entered = vec![0u64; ps.lane_next_id.len().min(cs.lane_next_id.len())];
        for (j, &id) in cs.id.iter().enumerate() {
            if find(&was, id).is_some() {
                continue;
            }
            let l = usize::from(cs.lane[j]);
            let want = ps
                .lane_next_id
                .get(l)
                .and_then(|&n| n.checked_add(entered.get(l).copied().unwrap_or(0)));
            if want != Some(id) {
                vehicles.push(format!(
                    "entrant {id} in road lane {l}, whose next identity was {}",
                    want.map_or_else(|| "none".to_string(), |n| n.to_string())
                ));
            }
            if (cur.positions[j], cs.speed[j]) != (0, 0) {
                vehicles.push(format!(
                    "entrant {id} at cell {} of road lane {l} with speed {}, not at cell 0 standing",
                    cur.positions[j], cs.speed[j]
                ));
            }
            if let Some(e) = entered.get_mut(l) {
                *e += 1;
                if *e > 1 {
                    vehicles.push(format!(
                        "{e} vehicles entered road lane {l} in one step through one entry cell"
                    ));
                }
            }
        }
        for (l, (&a, &b)) in ps.lane_next_id.iter().zip(&cs.lane_next_id).enumerate() {
            if a.checked_add(entered[l]) != Some(b) {
                vehicles.push(format!(
                    "road lane {l}'s next identity {b} after {a}, but {} entered",
                    entered[l]
                ));
            }
        }
        if let Some(first) = vehicles.first() {
            let msg = if vehicles.len() == 1 {
                first.clone()
            } else {
                format!("{} (and {} more)", first, vehicles.len() - 1)
            };
            self.problem(Some(step), Kind::Vehicles, msg);
        }
        let run = self.run.as_ref();
        let rules = run.and_then(|r| r.lane_change);
        let vmax = run.and_then(|r| r.vmax).unwrap_or(u32::MAX);
        let gap_rule = self.scheme == Scheme::Parallel && !self.has_lights();
        let f = crate::lanes::open_step(
            (cs.cells, self.road_lanes() as usize, self.length()),
            &moved,
            rules,
            (vmax, gap_rule),
        );
        self.lane_faults(step, f);
        if self.has_lights() && cs.brake.len() == cs.speed.len() && ps.brake.len() == ps.speed.len()
        {
            let mut light = Tally::default();
            for (j, &id) in cs.id.iter().enumerate() {
                let Some(i) = find(&was, id) else { continue };
                let (was, v, lit) = (ps.speed[i], cs.speed[j], cs.brake[j] == 1);
                if lit && v >= was {
                    light.add(id, || format!("lit at {v} after {was}"));
                } else if !lit && u32::from(v) + 1 < u32::from(was) {
                    light.add(id, || format!("off at {v} after {was}"));
                }
            }
            if let Some((i, first)) = light.first {
                let msg = format!(
                    "{} have brake lights their speeds contradict (first: vehicle {i} {first})",
                    count(light.count, "vehicle")
                );
                self.problem(Some(step), Kind::Lights, msg);
            }
        }
    }

    /// Reports the faults of a step of a road of several road lanes.
    fn lane_faults(&mut self, step: u64, f: crate::lanes::Faults) {
        for (kind, what, t) in [
            (
                Kind::LaneChange,
                "changed road lane by more than one",
                f.far,
            ),
            (
                Kind::LaneChange,
                "changed road lane with the rules none",
                f.forbidden,
            ),
            (Kind::LaneChange, "changed road lane unsafely", f.unsafe_),
            (
                Kind::LaneChange,
                "changed road lane against the incentive rules",
                f.unmotivated,
            ),
            (
                Kind::LaneChange,
                "changed into an occupied cell",
                f.conflict,
            ),
            (Kind::Gap, "moved further than their gap", f.gap),
            (Kind::Overtaking, "overtook their leader", f.overtake),
            (Kind::Motion, "did not move by their speed", f.motion),
        ] {
            if let Some((i, first)) = t.first {
                let msg = format!(
                    "{} {what} (first: vehicle {i} {first})",
                    count(t.count, "vehicle")
                );
                self.problem(Some(step), kind, msg);
            }
        }
    }

    /// The invariants between two consecutive states of a ring of several
    /// road lanes (see [`crate::lanes`]), vehicles matched by identity.
    fn lane_moves(&mut self, step: u64, prev: &Frame, cur: &Frame) {
        let (ps, cs) = (&prev.state, &cur.state);
        if ps.cells != cs.cells || prev.positions.len() != cur.positions.len() {
            return;
        }
        let run = self.run.as_ref();
        let rules = run.and_then(|r| r.lane_change);
        let vmax = run.and_then(|r| r.vmax).unwrap_or(u32::MAX);
        let gap_rule = self.scheme == Scheme::Parallel && !self.has_lights();
        if self.scheme == Scheme::Unknown {
            return;
        }
        let f = crate::lanes::step(
            (cs.cells, self.road_lanes() as usize, self.length()),
            (&prev.positions, &ps.speed, &ps.lane),
            (&cur.positions, &cs.speed, &cs.lane),
            rules,
            (vmax, gap_rule),
        );
        self.lane_faults(step, f);
        if self.has_lights() && cs.brake.len() == cs.speed.len() && ps.brake.len() == ps.speed.len()
        {
            let mut light = Tally::default();
            for i in 0..cs.speed.len() {
                let (was, v, lit) = (ps.speed[i], cs.speed[i], cs.brake[i] == 1);
                if lit && v >= was {
                    light.add(i as u64, || format!("lit at {v} after {was}"));
                } else if !lit && u32::from(v) + 1 < u32::from(was) {
                    light.add(i as u64, || format!("off at {v} after {was}"));
                }
            }
            if let Some((i, first)) = light.first {
                let msg = format!(
                    "{} have brake lights their speeds contradict (first: vehicle {i} {first})",
                    count(light.count, "vehicle")
                );
                self.problem(Some(step), Kind::Lights, msg);
            }
        }
    }

    /// The vehicle length L of the recording (1 without a usable record).
    fn length(&self) -> u32 {
        self.run.as_ref().map_or(1, RunMeta::length).max(1)
    }

    fn speeds(&mut self, step: u64, s: &State) {
        let Some(vmax) = self.run.as_ref().and_then(|r| r.vmax) else {
            return;
        };
        let mut bad = s
            .speed
            .iter()
            .enumerate()
            .filter(|(_, v)| u32::from(**v) > vmax);
        if let Some((i, v)) = bad.next() {
            let count = 1 + bad.count();
            let msg =
                format!("{count} vehicles faster than vmax {vmax} (first: vehicle {i} at {v})");
            self.problem(Some(step), Kind::Speed, msg);
        }
        if let Some(v) = s.exit_speed.iter().find(|&&v| u32::from(v) > vmax) {
            let msg = format!("a vehicle left the road at {v}, faster than vmax {vmax}");
            self.problem(Some(step), Kind::Speed, msg);
        }
    }

    /// Whether the recording is of the brake-light model.
    fn has_lights(&self) -> bool {
        self.run.as_ref().is_some_and(|r| r.lights)
    }

    /// The brake-light model's states carry one light per vehicle, 0 or 1;
    /// every other model's carry none.
    fn lights_present(&mut self, step: u64, s: &State) {
        let n = s.speed.len();
        let msg = if self.has_lights() {
            if s.brake.len() != n {
                Some(format!(
                    "{} brake lights for {}",
                    s.brake.len(),
                    count(n as u64, "vehicle")
                ))
            } else {
                s.brake
                    .iter()
                    .position(|&b| b > 1)
                    .map(|i| format!("vehicle {i}'s brake light is {}, not 0 or 1", s.brake[i]))
            }
        } else if !s.brake.is_empty() {
            Some(format!(
                "{} brake lights in a recording of a model without them",
                s.brake.len()
            ))
        } else {
            None
        };
        if let Some(msg) = msg {
            self.problem(Some(step), Kind::Lights, msg);
        }
    }

    /// The invariants between two consecutive states. On an open road the
    /// vehicles are matched by identity: the survivors of the step before
    /// sit behind the entrants and ahead of nobody who left.
    fn moves(&mut self, step: u64, prev: &Frame, cur: &Frame) {
        let (ps, cs) = (&prev.state, &cur.state);
        let k = u64::from(cs.cells);
        if k != u64::from(ps.cells) || ps.open != cs.open {
            return;
        }
        let (np, nc) = (prev.positions.len(), cur.positions.len());
        let open = cs.open;
        let (entered, left) = if open {
            if cs.next_id < ps.next_id {
                let msg = format!(
                    "identities go back: next_id {} after {}",
                    cs.next_id, ps.next_id
                );
                self.problem(Some(step), Kind::Vehicles, msg);
                return;
            }
            (cs.next_id - ps.next_id, cs.exit_speed.len())
        } else {
            (0, 0)
        };
        if open {
            // A hostile next_id may be anything: compare in u64, unchecked
            // sums could overflow.
            let expected = (np as u64)
                .checked_sub(left as u64)
                .map(|s| s.checked_add(entered));
            if expected.flatten() != Some(nc as u64) {
                let msg =
                    format!("{nc} vehicles after {np}, but {entered} entered and {left} left");
                self.problem(Some(step), Kind::Vehicles, msg);
                return;
            }
            // One entry cell: at most one entrant, at cell 0 and standing.
            if entered > 1 {
                let msg = format!("{entered} vehicles entered in one step through one entry cell");
                self.problem(Some(step), Kind::Vehicles, msg);
            }
            if entered > 0 && (cur.positions[0], cs.speed[0]) != (0, 0) {
                let msg = format!(
                    "entrant {} at cell {} with speed {}, not at cell 0 standing",
                    cs.identity(0),
                    cur.positions[0],
                    cs.speed[0]
                );
                self.problem(Some(step), Kind::Vehicles, msg);
            }
            if matches!(self.scheme, Scheme::Parallel | Scheme::Sequential) {
                for (j, &v) in cs.exit_speed.iter().enumerate() {
                    let i = np - 1 - j;
                    let x = u64::from(prev.positions[i]);
                    if x + u64::from(v) < k {
                        let msg = format!(
                            "vehicle {} left the road from cell {x} at speed {v}, short of the end at cell {k}",
                            ps.identity(i)
                        );
                        self.problem(Some(step), Kind::Motion, msg);
                    }
                }
            }
        } else if np != nc {
            return;
        }
        // Checked above: the entrants are among the nc vehicles.
        let entered = entered as usize;
        let survivors = np - left;
        if survivors == 0 {
            return;
        }
        // Vehicle i of the step before is vehicle i + entered now.
        let moved = |i: usize| {
            let (a, b) = (
                u64::from(prev.positions[i]),
                u64::from(cur.positions[i + entered]),
            );
            if b >= a {
                Some(b - a)
            } else if open {
                None
            } else {
                Some(b + k - a)
            }
        };
        let name = |i: usize| if open { ps.identity(i) } else { i as u64 };
        let length = self.length();
        // The brake-light model anticipates its leader's move, so its gap
        // does not bound its move (overtaking still does), and its lights
        // follow its speeds.
        let lights = self.has_lights()
            && cs.brake.len() == cs.speed.len()
            && ps.speed.len() == ps.brake.len();
        let (mut gap, mut overtake, mut motion, mut light) = (
            Tally::default(),
            Tally::default(),
            Tally::default(),
            Tally::default(),
        );
        for i in 0..survivors {
            let Some(d) = moved(i) else {
                motion.add(name(i), || {
                    format!(
                        "went back from cell {} to {}",
                        prev.positions[i],
                        cur.positions[i + entered]
                    )
                });
                continue;
            };
            // The space gap: the leader's body takes L - 1 of the cells,
            // but the front vehicle of an open road has the road's end
            // ahead, with no body in it.
            let body = if open && i + 1 == np { 0 } else { length - 1 };
            let g = u64::from(ps.gap[i]).saturating_sub(u64::from(body));
            let v = u64::from(cs.speed[i + entered]);
            if self.scheme == Scheme::Parallel && d > g && !self.has_lights() {
                gap.add(name(i), || format!("moved {d} with a gap of {g}"));
            }
            if lights {
                // Lit by rule 2 (v' < v) or by rule 3 under p_b (only for a
                // moving vehicle, from v' <= v): slower than before either
                // way. Off: no braking to the gap and at most the noise's
                // one cell/s.
                let (was, lit) = (u64::from(ps.speed[i]), cs.brake[i + entered] == 1);
                if lit && v >= was {
                    light.add(name(i), || format!("lit at {v} after {was}"));
                } else if !lit && v + 1 < was {
                    light.add(name(i), || format!("off at {v} after {was}"));
                }
            }
            if matches!(self.scheme, Scheme::Parallel | Scheme::Sequential) && d != v {
                motion.add(name(i), || format!("moved {d} at speed {v}"));
            }
            // On an open road a vehicle whose leader left has nobody to pass.
            let leader = match (i + 1 < survivors, open) {
                (true, _) => Some(i + 1),
                (false, false) if np > 1 => Some(0),
                _ => None,
            };
            if let Some(room) = leader.and_then(moved).map(|m| g + m)
                && d > room
            {
                overtake.add(name(i), || {
                    format!("moved {d} past its leader, {} ahead", count(room, "cell"))
                });
            }
        }
        for (kind, what, t) in [
            (Kind::Gap, "moved further than their gap", gap),
            (Kind::Overtaking, "overtook their leader", overtake),
            (Kind::Motion, "did not move by their speed", motion),
            (
                Kind::Lights,
                "have brake lights their speeds contradict",
                light,
            ),
        ] {
            if let Some((i, first)) = t.first {
                let msg = format!(
                    "{} {what} (first: vehicle {i} {first})",
                    count(t.count, "vehicle")
                );
                self.problem(Some(step), kind, msg);
            }
        }
    }

    /// The report, given how the pass over the file ended.
    pub fn finish(mut self, pass: &Pass) -> Report {
        let at = self.last_step;
        match &pass.ending {
            Ending::Complete | Ending::Stopped => {}
            Ending::Truncated => self.problem(
                at,
                Kind::Format,
                format!(
                    "the file ends after {} bytes, inside a record or before its footer: cut short (`tca recover` writes a finished copy)",
                    pass.bytes
                ),
            ),
            Ending::Broken(why) => {
                let msg = format!("unreadable after {} records: {why}", pass.records);
                self.problem(at, Kind::Format, msg);
            }
            Ending::Io(why) => {
                let msg = format!("reading failed after {} bytes: {why}", pass.bytes);
                self.problem(at, Kind::Format, msg);
            }
        }
        let has_state = self.channels.values().any(|c| c.role == Role::State);
        if !has_state {
            self.problem(
                None,
                Kind::Schema,
                format!("no {} channel: not a tca recording", topic::STATE),
            );
        } else if self.states == 0 {
            self.problem(None, Kind::Schema, format!("no {} message", topic::STATE));
        }
        if !self.channels.values().any(|c| c.role == Role::Metrics) && has_state {
            self.problem(None, Kind::Schema, format!("no {} channel", topic::METRICS));
        }
        if self.run.is_none() {
            self.problem(None, Kind::Metadata, "no tca.run metadata");
        }
        if self.last_metrics != self.last_step && self.states > 0 && self.last_metrics.is_some() {
            let msg = format!(
                "{} ends at step {}, {} at step {}",
                topic::METRICS,
                self.last_metrics.unwrap_or(0),
                topic::STATE,
                self.last_step.unwrap_or(0)
            );
            self.problem(at, Kind::Metrics, msg);
        }
        let mut interrupted = None;
        if let Some(summary) = self.summary.clone() {
            match summary.get(metadata::key::INTERRUPTED).map(String::as_str) {
                Some("true") => interrupted = Some(true),
                Some("false") => interrupted = Some(false),
                _ => self.problem(
                    None,
                    Kind::Metadata,
                    "tca.summary has no interrupted = true|false",
                ),
            }
            self.last_step_matches("tca.summary", &summary);
        } else if self.recovered.is_none() && pass.ending == Ending::Complete {
            self.problem(at, Kind::Metadata, "a finished file without tca.summary");
        }
        if let Some(rec) = self.recovered.clone() {
            self.last_step_matches("tca.recovered", &rec);
        }
        Report {
            problems: self.problems,
            counts: self.counts,
            states: self.states,
            last_step: self.last_step,
            vehicles: self.first_vehicles,
            open: self.first_open == Some(true),
            cells: self.first_cells,
            model: self.run.and_then(|r| r.model),
            complete: pass.ending == Ending::Complete,
            interrupted,
            recovered: self.recovered.is_some(),
            notes: self.notes,
            messages: self.messages,
        }
    }

    fn last_step_matches(&mut self, name: &str, m: &BTreeMap<String, String>) {
        let said = m.get(metadata::key::LAST_STEP).map(String::as_str);
        let want = self.last_step.map(|s| s.to_string()).unwrap_or_default();
        if said != Some(want.as_str()) {
            let msg = format!(
                "{name} says the last step is `{}`, {} ends at `{want}`",
                short(said.unwrap_or("")),
                topic::STATE
            );
            self.problem(self.last_step, Kind::Metadata, msg);
        }
    }
}

/// Vehicles breaking one invariant in one step: how many, and the first.
#[derive(Default)]
struct Tally {
    count: u64,
    first: Option<(u64, String)>,
}

impl Tally {
    /// Counts vehicle `i` (its identity on an open road).
    fn add(&mut self, i: u64, what: impl FnOnce() -> String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((i, what()));
        }
    }
}

/// The encoding of a tca channel that passed the checks of [`Verifier::channel`].
fn encoding_of(json: bool) -> MessageEncoding {
    if json {
        MessageEncoding::Json
    } else {
        MessageEncoding::Protobuf
    }
}

/// A value from a hostile file, cut for a one-line message.
fn short(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(MAX).collect();
        t.push_str("...");
        t
    }
}
