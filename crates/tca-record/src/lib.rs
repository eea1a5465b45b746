//! Streams a tca simulation into an MCAP recording.
//!
//! A [`Recorder`] observes a ring step by step and writes, for every step
//! from step 0, one lossless `tca.State` and one `tca.Metrics` message, and
//! at configurable rates a `foxglove.PointCloud` of the vehicles on a circle
//! and a `foxglove.CompressedImage` (PNG) of the space-time diagram (see
//! [`tca_schema`] for the channels). Metadata `tca.run` (written first)
//! holds everything needed to reproduce the run; `tca.summary` (written by
//! [`Recorder::finish`]) the averages and whether the run was interrupted.
//!
//! Messages are encoded into buffers owned by the recorder, so the hot path
//! allocates nothing once they have grown to size, and memory stays flat
//! whatever the run length. With [`Options::background`] (the default) the
//! MCAP framing and the compression run on a writer thread, in parallel
//! with the simulation and the encoding. Chunks are bounded ([`Options::chunk_size`]):
//! a process killed outright leaves every chunk finished before the kill
//! readable.
//!
//! A [`Tap`] receives the same messages as they are encoded: the live view
//! (`live`, behind the `live` feature) serves them to Foxglove over its
//! WebSocket protocol. Both declare their channels from [`channel_specs`].

#![warn(missing_docs)]
// Every `unsafe` block says why it is sound (ARCHITECTURE.md, tested by
// tca-cli's tests/architecture.rs).
#![deny(clippy::undocumented_unsafe_blocks)]

mod channels;
#[cfg(feature = "live")]
pub mod live;
mod output;
mod png_image;
mod road;
mod run_meta;
mod state_pb;
mod views;

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::atomic::{AtomicBool, Ordering};

use foxglove::schemas::{
    CompressedImage, PackedElementField, PointCloud, Pose, Quaternion, Timestamp, Vector3,
    packed_element_field::NumericType,
};
use mcap::records::{MessageHeader, Metadata};
use prost::Message as _;
use tca_schema::{Checkpoint, Metrics, State, encoding, metadata};
use tca_sim::{Accumulator, Averages, Config, Measurement, Ring, RuleSet, View};

use channels::CHANNELS;
pub use channels::{Channel, ChannelSpec, Tap, channel_specs};
use output::{Batch, Output};
pub use road::{Identities, RoadOutcome, continue_road, record_road, record_road_from};
pub use run_meta::{message_encoding, model_names, run_config, run_metadata, sim_config};
use views::{ALPHA_FIELD, POINT_FIELDS, POINT_STRIDE, RingPoints, Spacetime};
pub use views::{LANE_SPACING, RING_RADIUS, STOPPED_RGB, speed_rgb};

/// Encoded bytes gathered before they go to the writer.
const HANDOVER_BYTES: usize = 256 << 10;

/// Steps an idle recorder without a file stays idle before it asks its
/// tap again ([`Recorder::idle`]).
pub const IDLE_STEPS: u32 = 64;

/// Nanoseconds per simulated step: one step is one second.
pub const STEP_NS: u64 = 1_000_000_000;

/// What an open road adds to a step's configuration: the identities and
/// the vehicles that left (see `tca.State` in `schemas/`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Road<'a> {
    /// The identity the next vehicle to enter will get ([`Ring::next_id`]).
    pub next_id: u64,
    /// Speeds of the vehicles that drove off the end in the step that led
    /// to this configuration ([`Ring::exited`]).
    pub exited: &'a [u8],
}

impl<'a> Road<'a> {
    /// The open-road fields of `ring`'s current configuration; `None` on a
    /// ring.
    pub fn of<R: RuleSet>(ring: &'a Ring<R>) -> Option<Self> {
        ring.is_open().then(|| Self {
            next_id: ring.next_id(),
            exited: ring.exited(),
        })
    }
}

/// What an open road of several road lanes adds to a step's configuration
/// (schema version 7; see `tca.State` in `schemas/`): its vehicles are
/// listed road lane by road lane, each in driving order, with these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LaneRoad<'a> {
    /// Each vehicle's identity, in the order of the list.
    pub ids: &'a [u64],
    /// Per road lane, the identity its next entrant gets.
    pub next_ids: &'a [u64],
    /// Speeds of the vehicles that left in the step that led here, road
    /// lane by road lane.
    pub exited: &'a [u8],
    /// The road lane each of them left.
    pub exit_lanes: &'a [u8],
    /// Their identities.
    pub exit_ids: &'a [u64],
}

/// Message encoding of every channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// Protobuf with FileDescriptorSet schemas (Foxglove, rerun, analyser).
    #[default]
    Protobuf,
    /// JSON with JSON Schemas (Foxglove and the analyser; rerun cannot
    /// decode it).
    Json,
}

impl Encoding {
    /// The name used on the command line and in metadata.
    pub fn name(self) -> &'static str {
        match self {
            Self::Protobuf => encoding::PROTOBUF,
            Self::Json => encoding::JSON,
        }
    }
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Zstandard (the default: smallest files).
    #[default]
    Zstd,
    /// LZ4 (faster, larger).
    Lz4,
    /// Uncompressed chunks.
    None,
}

impl Compression {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zstd => "zstd",
            Self::Lz4 => "lz4",
            Self::None => "none",
        }
    }
}

/// How and what to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Options {
    /// Message encoding.
    pub encoding: Encoding,
    /// Chunk compression.
    pub compression: Compression,
    /// Compression level (0: the compressor's default).
    pub compression_level: u32,
    /// Worker threads for zstd inside the MCAP writer (0: none).
    pub compression_threads: u32,
    /// Frame and compress on a writer thread, so the simulation and the
    /// encoding run in parallel with the compression.
    pub background: bool,
    /// Target uncompressed chunk size in bytes; a chunk is closed as soon as
    /// it exceeds this. It bounds what a hard kill can lose.
    pub chunk_size: u64,
    /// Log time of step 0 in nanoseconds.
    pub time_offset_ns: u64,
    /// Steps between two `/tca/ring` messages (0: no such channel).
    pub ring_every: u64,
    /// Steps between two `/tca/spacetime` messages (0: no such channel).
    pub spacetime_every: u64,
    /// Rows (steps) in the space-time window.
    pub spacetime_rows: u32,
    /// Largest width of the space-time image; larger rings are binned.
    pub spacetime_width: u32,
}

impl Options {
    /// Checks the options against the run before anything is written.
    pub fn validate(&self, info: &RunInfo) -> Result<(), RecordError> {
        let opts = self;
        if opts.chunk_size == 0 {
            return Err(RecordError::Option(
                "--chunk-size must be at least 1 byte".into(),
            ));
        }
        if opts.spacetime_every > 0 && (opts.spacetime_rows == 0 || opts.spacetime_width == 0) {
            return Err(RecordError::Option(
                "--spacetime-rows and --spacetime-width must be at least 1".into(),
            ));
        }
        u32::try_from(info.config.cells)
            .map_err(|_| RecordError::Option(format!("{} cells do not fit", info.config.cells)))?;
        let last = info.warmup.saturating_add(info.steps);
        log_time_of(opts.time_offset_ns, last)?;
        Ok(())
    }
}

impl Default for Options {
    fn default() -> Self {
        Self {
            encoding: Encoding::Protobuf,
            compression: Compression::Zstd,
            compression_level: 0,
            compression_threads: 0,
            background: true,
            chunk_size: 4 << 20,
            time_offset_ns: 0,
            ring_every: 20,
            spacetime_every: 300,
            spacetime_rows: 300,
            spacetime_width: 1000,
        }
    }
}

/// What the run is, for the `tca.run` metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The complete configuration.
    pub config: Config,
    /// Warm-up steps W.
    pub warmup: u64,
    /// Measured steps T.
    pub steps: u64,
    /// The command line that started the run.
    pub command_line: Vec<String>,
    /// Name of the tool (`tca`).
    pub tool: String,
    /// Version of the tool.
    pub tool_version: String,
    /// The recorded configuration the run started from (`tca run
    /// --init-from`); written as the `init_from` entry when present.
    pub init_from: Option<tca_schema::run::InitFrom>,
}

impl RunInfo {
    /// A run of `config` as the tests of this workspace describe it:
    /// `warmup` and `steps` steps, started by the command line `tca` of a
    /// tool named `tca` of version `test`, from no recorded configuration.
    /// Not part of the interface: hidden, and its values may change.
    #[doc(hidden)]
    pub fn for_tests(config: Config, warmup: u64, steps: u64) -> Self {
        Self {
            config,
            warmup,
            steps,
            command_line: vec!["tca".into()],
            tool: "tca".into(),
            tool_version: "test".into(),
            init_from: None,
        }
    }
}

/// Files the recorder never writes, for the tests of the tools that read
/// recordings. Not part of the interface: hidden, and it may change.
#[doc(hidden)]
pub mod testing {
    use std::collections::BTreeMap;
    use std::io::Cursor;

    /// An MCAP file of one channel on `(topic, message encoding)` with the
    /// schema `(name, encoding, data)`, then the `metadata` record (name
    /// and entries) if any, then one message `data` logged at time 0.
    pub fn one_message_mcap(
        (schema_name, schema_encoding, schema): (&str, &str, &[u8]),
        (topic, message_encoding): (&str, &str),
        metadata: Option<(&str, BTreeMap<String, String>)>,
        data: &[u8],
    ) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .create(Cursor::new(Vec::new()))
            .expect("an MCAP header fits in memory");
        let write = |w: &mut mcap::Writer<Cursor<Vec<u8>>>| -> mcap::McapResult<()> {
            let s = w.add_schema(schema_name, schema_encoding, schema)?;
            let channel_id = w.add_channel(s, topic, message_encoding, &BTreeMap::new())?;
            if let Some((name, metadata)) = metadata {
                w.write_metadata(&mcap::records::Metadata {
                    name: name.into(),
                    metadata,
                })?;
            }
            let h = mcap::records::MessageHeader {
                channel_id,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            };
            w.write_to_known_channel(&h, data)?;
            w.finish().map(drop)
        };
        write(&mut w).expect("an MCAP file in memory writes");
        w.into_inner().into_inner()
    }
}

/// How the run ended, for the `tca.summary` metadata.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Averages over the measured steps done.
    pub averages: Averages,
    /// Whether the run stopped before its last step.
    pub interrupted: bool,
}

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Writing the MCAP stream failed.
    #[error("writing the recording failed: {}", with_causes(.0))]
    Mcap(#[from] mcap::McapError),
    /// The output file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// An option out of range.
    #[error("{0}")]
    Option(String),
    /// Timestamps would not fit: Foxglove timestamps hold seconds in 32 bits.
    #[error("step {step} with time offset {offset_ns} ns is beyond the largest timestamp (2^32 s)")]
    Time {
        /// The step.
        step: u64,
        /// The time offset.
        offset_ns: u64,
    },
}

/// An error and its causes on one line: the MCAP crate's I/O error says
/// only that I/O failed, its source says why.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

/// Appends `ring`'s random state to checkpoint `c`: every stream's four
/// words per lane, then the sequential schemes' scalar stream.
pub(crate) fn push_ring_state<R: RuleSet>(c: &mut Checkpoint, ring: &Ring<R>) {
    for stream in ring.stream_states() {
        for word in stream.iter().flatten() {
            c.streams.extend_from_slice(&word.to_le_bytes());
        }
    }
    for word in ring.sequential_state() {
        c.sequential.extend_from_slice(&word.to_le_bytes());
    }
}

/// Log time of `step`, if it fits Foxglove's 32-bit seconds.
fn log_time_of(offset_ns: u64, step: u64) -> Result<u64, RecordError> {
    step.checked_mul(STEP_NS)
        .and_then(|t| t.checked_add(offset_ns))
        .filter(|t| t / STEP_NS <= u64::from(u32::MAX))
        .ok_or(RecordError::Time { step, offset_ns })
}

/// Where a recorder's messages go besides its tap.
enum Destination<W: Write + Seek + Send + 'static> {
    /// An MCAP file (boxed: the writer is large, the placeholder empty).
    File(Box<Output<W>>),
    /// Nowhere ([`Recorder::unrecorded`]): `W` is handed back by
    /// [`Recorder::finish`].
    Nowhere(W),
}

/// Writes a simulation into an MCAP stream, one step at a time, and hands
/// every message to its [`Tap`], if it has one.
pub struct Recorder<W: Write + Seek + Send + 'static> {
    out: Destination<W>,
    tap: Option<Box<dyn Tap>>,
    opts: Options,
    warmup: u64,
    /// Channel ids by [`Channel::index`]; `None` for a channel this
    /// recording does not have.
    ids: [Option<u16>; CHANNELS],
    sequence: [u32; CHANNELS],
    /// Whether the space-time window got the previous step's row: a
    /// recorder without a file feeds it only while its tap wants images,
    /// and starts the window afresh when it wants them again.
    spacetime_fed: bool,
    /// Steps left before an idle recorder asks its tap again.
    idle_left: u32,
    state: State,
    checkpoint: Checkpoint,
    /// Message bytes encoded since the latest checkpoint.
    since_checkpoint: u64,
    /// Message bytes between two checkpoints: a quarter of a chunk, so
    /// every chunk holds some and a kill loses at most the chunk being
    /// written and a quarter of the one before.
    checkpoint_every: u64,
    metrics: Metrics,
    batch: Batch,
    scratch: Vec<u8>,
    ring: Option<(RingPoints, PointCloud)>,
    spacetime: Option<(Spacetime, CompressedImage)>,
    last_step: Option<u64>,
}

/// The space-time window of a recording made with `opts`, and the image
/// message it is sent in; `None` when it has no space-time channel.
fn spacetime_view(opts: &Options, info: &RunInfo) -> Option<(Spacetime, CompressedImage)> {
    (opts.spacetime_every > 0).then(|| {
        let st = Spacetime::of_lanes(
            info.config.cells as u32,
            opts.spacetime_width,
            opts.spacetime_rows,
            opts.spacetime_every,
            info.config.extra.road_lanes,
        );
        let img = CompressedImage {
            timestamp: None,
            frame_id: "spacetime".to_string(),
            data: Default::default(),
            format: "png".to_string(),
        };
        (st, img)
    })
}

/// The point cloud header: everything but the data, which is appended as a
/// raw field so it never has to be moved into a `Bytes`.
fn point_cloud_header() -> PointCloud {
    let field = |&(name, offset, kind): &(&str, u32, views::Field)| PackedElementField {
        name: name.to_string(),
        offset,
        r#type: numeric_type(kind) as i32,
    };
    PointCloud {
        timestamp: None,
        frame_id: "ring".to_string(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: POINT_STRIDE,
        fields: POINT_FIELDS
            .iter()
            .chain([&ALPHA_FIELD])
            .map(field)
            .collect(),
        data: Default::default(),
    }
}

fn numeric_type(kind: views::Field) -> NumericType {
    match kind {
        views::Field::F32 => NumericType::Float32,
        views::Field::U32 => NumericType::Uint32,
        views::Field::U8 => NumericType::Uint8,
    }
}

/// Protobuf field number of `data` in `foxglove.PointCloud`.
const POINT_DATA_FIELD: u32 = 6;
/// Protobuf field number of `data` in `foxglove.CompressedImage`.
const IMAGE_DATA_FIELD: u32 = 2;

/// Appends a length-delimited protobuf field. Protobuf readers accept
/// fields in any order, so this may follow the encoded rest of a message.
fn append_bytes_field(buf: &mut Vec<u8>, tag: u32, data: &[u8]) {
    prost::encoding::encode_key(tag, prost::encoding::WireType::LengthDelimited, buf);
    prost::encoding::encode_varint(data.len() as u64, buf);
    buf.extend_from_slice(data);
}

fn json_timestamp(buf: &mut Vec<u8>, ts: &Timestamp) {
    let _ = write!(
        buf,
        r#""timestamp":{{"sec":{},"nsec":{}}}"#,
        ts.sec(),
        ts.nsec()
    );
}

fn json_point_cloud(buf: &mut Vec<u8>, ts: &Timestamp, data: &[u8]) {
    buf.push(b'{');
    json_timestamp(buf, ts);
    let _ = write!(
        buf,
        concat!(
            r#","frame_id":"ring","pose":{{"position":{{"x":0,"y":0,"z":0}},"#,
            r#""orientation":{{"x":0,"y":0,"z":0,"w":1}}}},"point_stride":{},"fields":["#
        ),
        POINT_STRIDE
    );
    for (i, &(name, offset, kind)) in POINT_FIELDS.iter().chain([&ALPHA_FIELD]).enumerate() {
        let sep = if i == 0 { "" } else { "," };
        let _ = write!(
            buf,
            r#"{sep}{{"name":"{name}","offset":{offset},"type":{}}}"#,
            numeric_type(kind) as i32
        );
    }
    buf.extend_from_slice(br#"],"data":""#);
    tca_schema::encode_base64(data, buf);
    buf.extend_from_slice(br#""}"#);
}

fn json_compressed_image(buf: &mut Vec<u8>, img: &CompressedImage, data: &[u8]) {
    buf.push(b'{');
    if let Some(ts) = &img.timestamp {
        json_timestamp(buf, ts);
    }
    let _ = write!(
        buf,
        r#","frame_id":"{}","format":"{}","data":""#,
        img.frame_id, img.format
    );
    tca_schema::encode_base64(data, buf);
    buf.extend_from_slice(br#""}"#);
}

/// Writes `tca.run`: everything needed to reproduce the recording.
fn write_run_metadata<W: Write + Seek>(
    mcap: &mut mcap::Writer<W>,
    opts: &Options,
    spacetime: Option<&Spacetime>,
    info: &RunInfo,
    resumed: &[u64],
) -> Result<(), RecordError> {
    let layout = spacetime.map(|st| tca_schema::run::SpacetimeLayout {
        rows: u64::from(opts.spacetime_rows),
        width: u64::from(st.width()),
        bin: u64::from(st.bin()),
    });
    let mut run = run_meta::run_metadata(opts, layout, info);
    run.resumed = resumed.to_vec();
    mcap.write_metadata(&Metadata {
        name: metadata::RUN.to_string(),
        metadata: run.to_metadata(),
    })?;
    Ok(())
}

impl<W: Write + Seek + Send + 'static> Recorder<W> {
    /// Starts a recording on `w`: schemas, channels and the `tca.run`
    /// metadata.
    pub fn new(w: W, opts: &Options, info: &RunInfo) -> Result<Self, RecordError> {
        Self::start(w, opts, info, &[])
    }

    /// [`Recorder::new`] for a run resumed from the steps `resumed` (its
    /// `tca.run` records them, see `tca_schema::run::RunMetadata::resumed`):
    /// copy the earlier recording's messages up to the last of them with
    /// [`Recorder::copy`] and [`Recorder::copy_row`], restore the ring to
    /// that step, then [`continue_run`].
    pub fn resuming(
        w: W,
        opts: &Options,
        info: &RunInfo,
        resumed: &[u64],
    ) -> Result<Self, RecordError> {
        Self::start(w, opts, info, resumed)
    }

    /// Attaches `tap`: from now on it receives every message as it is
    /// encoded.
    pub fn set_tap(&mut self, tap: Box<dyn Tap>) {
        self.tap = Some(tap);
    }

    fn start(w: W, opts: &Options, info: &RunInfo, resumed: &[u64]) -> Result<Self, RecordError> {
        opts.validate(info)?;
        let compression = match opts.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        };
        let mut mcap = mcap::WriteOptions::new()
            .compression(compression)
            .compression_level(opts.compression_level)
            .compression_threads(opts.compression_threads)
            .chunk_size(Some(opts.chunk_size))
            .profile("")
            .library(format!("{} {}", info.tool, info.tool_version))
            .create(w)?;

        let mut ids = [None; CHANNELS];
        for spec in channel_specs(opts) {
            let schema = mcap.add_schema(spec.schema_name, spec.schema_encoding, &spec.schema)?;
            let id = mcap.add_channel(
                schema,
                spec.topic(),
                spec.message_encoding,
                &BTreeMap::new(),
            )?;
            ids[spec.channel.index()] = Some(id);
        }
        // The metadata names the space-time window's layout.
        let spacetime = spacetime_view(opts, info);
        write_run_metadata(
            &mut mcap,
            opts,
            spacetime.as_ref().map(|(st, _)| st),
            info,
            resumed,
        )?;
        let out = Output::new(mcap, opts.background).map_err(|source| RecordError::Io {
            path: "writer thread".into(),
            source,
        })?;
        Ok(Self::unwritten(
            Destination::File(Box::new(out)),
            opts,
            info,
            ids,
            spacetime,
        ))
    }

    /// The recorder's state before anything is encoded, with `out` as its
    /// destination and `spacetime` its [`spacetime_view`].
    fn unwritten<V: Write + Seek + Send + 'static>(
        out: Destination<V>,
        opts: &Options,
        info: &RunInfo,
        ids: [Option<u16>; CHANNELS],
        spacetime: Option<(Spacetime, CompressedImage)>,
    ) -> Recorder<V> {
        let cells = info.config.cells as u32;
        let open = info.config.extra.open.is_some();
        let vmax = u8::try_from(info.config.vmax).unwrap_or(u8::MAX);
        let ring = (opts.ring_every > 0)
            .then(|| (RingPoints::new(cells, open, vmax), point_cloud_header()));
        let file = matches!(out, Destination::File(_));
        Recorder {
            out,
            tap: None,
            opts: opts.clone(),
            warmup: info.warmup,
            ids,
            sequence: [0; CHANNELS],
            spacetime_fed: file,
            idle_left: 0,
            state: State::default(),
            checkpoint: Checkpoint {
                lanes: tca_sim::rng::LANES as u32,
                ..Checkpoint::default()
            },
            since_checkpoint: 0,
            checkpoint_every: (opts.chunk_size / 4).max(1),
            metrics: Metrics::default(),
            batch: Batch::default(),
            scratch: Vec::new(),
            ring,
            spacetime,
            last_step: None,
        }
    }

    /// Which channels to encode now, by [`Channel::index`]: all of them
    /// into a file, else those the tap wants.
    fn wanted(&self) -> [bool; CHANNELS] {
        match (&self.out, &self.tap) {
            (Destination::File(_), _) => [true; CHANNELS],
            (Destination::Nowhere(_), Some(tap)) if tap.watched() => {
                Channel::ALL.map(|c| tap.wants(c))
            }
            (Destination::Nowhere(_), _) => [false; CHANNELS],
        }
    }

    /// Whether there is nothing to encode now: no file, and a tap that
    /// watches nothing. [`continue_run`] then skips the step's recording
    /// altogether. Once idle, the tap is asked again only every
    /// [`IDLE_STEPS`] steps: an unwatched live run pays a counter per step,
    /// and a new client waits that many (fast) steps at most.
    pub fn idle(&mut self) -> bool {
        if !matches!(self.out, Destination::Nowhere(_)) {
            return false;
        }
        if self.idle_left > 0 {
            self.idle_left -= 1;
            return true;
        }
        let idle = !self.tap.as_ref().is_some_and(|t| t.watched());
        if idle {
            self.idle_left = IDLE_STEPS - 1;
        }
        idle
    }

    /// Takes note of a step not recorded because the recorder was
    /// [`idle`](Recorder::idle).
    fn pass(&mut self, step: u64) {
        self.spacetime_fed = false;
        self.last_step = Some(step);
    }

    /// Ends the message just encoded into the batch and shows it to the
    /// tap.
    fn seal(&mut self, channel: Channel, time: u64) {
        let c = channel.index();
        if let Some(tap) = &mut self.tap
            && tap.wants(channel)
        {
            let start = self.batch.messages.last().map_or(0, |&(_, end)| end);
            tap.message(channel, time, &self.batch.data[start..]);
        }
        let header = MessageHeader {
            // Only a recording's own channels are sealed.
            channel_id: self.ids[c].unwrap_or(u16::MAX),
            sequence: self.sequence[c],
            log_time: time,
            publish_time: time,
        };
        self.sequence[c] = self.sequence[c].wrapping_add(1);
        self.batch.seal(header);
    }

    /// Encodes the `/tca/state` message of `view` (with each vehicle's
    /// road lane, `lanes`, on a ring of several) into the batch.
    fn encode_state(
        &mut self,
        view: View<'_>,
        (road, lane_road): (Option<Road<'_>>, Option<LaneRoad<'_>>),
        lanes: &[u8],
        json: bool,
    ) {
        let step = view.step;
        if json {
            match road {
                Some(r) => self.state.fill_open(
                    step,
                    view.cells,
                    view.positions,
                    view.speeds,
                    r.next_id,
                    r.exited,
                ),
                None => {
                    self.state
                        .fill_from_positions(step, view.cells, view.positions, view.speeds)
                }
            }
            self.state.brake.extend_from_slice(view.states);
            self.state.lane.extend_from_slice(lanes);
            if let Some(o) = lane_road {
                self.state.open = true;
                self.state.exit_speed.extend_from_slice(o.exited);
                self.state.id.extend_from_slice(o.ids);
                self.state.lane_next_id.extend_from_slice(o.next_ids);
                self.state.exit_lane.extend_from_slice(o.exit_lanes);
                self.state.exit_id.extend_from_slice(o.exit_ids);
            }
            tca_schema::json::encode_state(&self.state, &mut self.batch.data);
        } else {
            state_pb::encode(
                &view,
                (road, lane_road),
                lanes,
                &mut self.scratch,
                &mut self.batch.data,
            );
        }
    }

    /// Records one step: the configuration `view` (with `road` on an open
    /// road), its measurements `m` and the probabilities `p`, `p0` that
    /// produced it. Steps must come in increasing order; step 0 is the
    /// initial configuration.
    pub fn record(
        &mut self,
        view: View<'_>,
        road: Option<Road<'_>>,
        m: &Measurement,
        p: f64,
        p0: f64,
    ) -> Result<(), RecordError> {
        self.record_step(view, (road, None), &[], m, p, p0)
    }

    /// Records one step of a ring of several road lanes: `view` holds its
    /// vehicles in identity order (see [`Identities`]), `lanes` the
    /// road lane of each, `m` the whole road's measurements, as
    /// [`Recorder::record`] does for one ring.
    pub fn record_lanes(
        &mut self,
        view: View<'_>,
        lanes: &[u8],
        m: &Measurement,
        p: f64,
        p0: f64,
    ) -> Result<(), RecordError> {
        self.record_step(view, (None, None), lanes, m, p, p0)
    }

    /// Records one step of an open road of several road lanes (schema
    /// version 7): `view` holds its vehicles road lane by road lane, each
    /// in driving order, `lanes` the road lane of each, `open` their
    /// identities and the leavers (see [`Identities`]), `m` the whole
    /// road's measurements.
    pub fn record_open_lanes(
        &mut self,
        view: View<'_>,
        lanes: &[u8],
        open: LaneRoad<'_>,
        m: &Measurement,
        p: f64,
        p0: f64,
    ) -> Result<(), RecordError> {
        self.record_step(view, (None, Some(open)), lanes, m, p, p0)
    }

    fn record_step(
        &mut self,
        view: View<'_>,
        (road, lane_road): (Option<Road<'_>>, Option<LaneRoad<'_>>),
        lanes: &[u8],
        m: &Measurement,
        p: f64,
        p0: f64,
    ) -> Result<(), RecordError> {
        let step = view.step;
        let want = self.wanted();
        if want == [false; CHANNELS] {
            // An unwatched live run: nothing to encode.
            self.pass(step);
            return Ok(());
        }
        let time = log_time_of(self.opts.time_offset_ns, step)?;
        let json = self.opts.encoding == Encoding::Json;
        let before = self.batch.data.len();

        if want[Channel::State.index()] {
            self.encode_state(view, (road, lane_road), lanes, json);
            self.seal(Channel::State, time);
        }

        self.metrics = Metrics {
            step,
            density: m.density(),
            mean_speed: m.mean_speed(),
            flow: m.flow(),
            stopped: m.stopped as u32,
            p,
            p0,
            vehicles: m.vehicles as u32,
            warmup: step <= self.warmup,
        };
        if want[Channel::Metrics.index()] {
            if json {
                tca_schema::json::encode_metrics(&self.metrics, &mut self.batch.data);
            } else {
                self.metrics
                    .encode(&mut self.batch.data)
                    .expect("a Vec grows as needed");
            }
            self.seal(Channel::Metrics, time);
        }

        let ts = Timestamp::new((time / STEP_NS) as u32, (time % STEP_NS) as u32);
        if let Some((points, header)) = &mut self.ring
            && want[Channel::Ring.index()]
            && step.is_multiple_of(self.opts.ring_every)
        {
            // Ring order is identity order; on an open road the front
            // vehicle entered first and has the lowest identity.
            match (road, lane_road) {
                (Some(r), _) => points.fill(
                    (view.positions, view.speeds),
                    (view.length, view.states),
                    (r.next_id.wrapping_sub(1), true),
                    (&[], &[]),
                ),
                (None, Some(o)) => points.fill(
                    (view.positions, view.speeds),
                    (view.length, view.states),
                    (0, false),
                    (lanes, o.ids),
                ),
                (None, None) => points.fill(
                    (view.positions, view.speeds),
                    (view.length, view.states),
                    (0, false),
                    (lanes, &[]),
                ),
            }
            let buf = &mut self.batch.data;
            if json {
                json_point_cloud(buf, &ts, &points.data);
            } else {
                header.timestamp = Some(ts);
                prost::Message::encode(header, buf).expect("a Vec grows as needed");
                append_bytes_field(buf, POINT_DATA_FIELD, &points.data);
            }
            self.seal(Channel::Ring, time);
        }

        let feed = want[Channel::Spacetime.index()];
        if let Some((st, img)) = &mut self.spacetime
            && feed
        {
            if !self.spacetime_fed {
                st.clear();
            }
            st.push(step, view.positions);
            if st.emits(step) {
                st.render();
                img.timestamp = Some(ts);
                let buf = &mut self.batch.data;
                if json {
                    json_compressed_image(buf, img, &st.image);
                } else {
                    prost::Message::encode(img, buf).expect("a Vec grows as needed");
                    append_bytes_field(buf, IMAGE_DATA_FIELD, &st.image);
                }
                self.seal(Channel::Spacetime, time);
            }
        }
        self.spacetime_fed = feed;
        self.since_checkpoint += (self.batch.data.len() - before) as u64;
        self.hand_over()?;
        self.last_step = Some(step);
        Ok(())
    }

    /// Hands the batch to the writer once it is large enough: one
    /// hand-over costs about as much as encoding a few hundred vehicles,
    /// so small steps go in groups.
    fn hand_over(&mut self) -> Result<(), RecordError> {
        match &mut self.out {
            Destination::File(out) if self.batch.data.len() >= HANDOVER_BYTES => {
                out.submit(&mut self.batch)?;
            }
            Destination::File(_) => {}
            // The tap has seen every message.
            Destination::Nowhere(_) => self.batch.clear(),
        }
        Ok(())
    }

    /// Copies a message of an earlier recording of this run, encoded as
    /// this recorder encodes (the same options), onto the channel of
    /// `topic`, numbered as the next message of that channel. Messages
    /// must come in the order they were recorded. Returns whether this
    /// recording has that channel (a message of another is not copied).
    pub fn copy(&mut self, topic: &str, log_time: u64, data: &[u8]) -> Result<bool, RecordError> {
        let Some(channel) = Channel::of_topic(topic).filter(|c| self.ids[c.index()].is_some())
        else {
            return Ok(false);
        };
        self.batch.data.extend_from_slice(data);
        self.seal(channel, log_time);
        self.since_checkpoint = if channel == Channel::Checkpoint {
            0
        } else {
            self.since_checkpoint + data.len() as u64
        };
        self.hand_over()?;
        Ok(true)
    }

    /// Takes the positions of a copied step into the space-time window, so
    /// the images after a resume are those of the uninterrupted run. Every
    /// copied step's positions must come, in order.
    pub fn copy_row(&mut self, step: u64, positions: &[u32]) {
        if let Some((st, _)) = &mut self.spacetime {
            st.push(step, positions);
        }
        self.spacetime_fed = true;
        self.last_step = Some(step);
    }

    /// Whether enough has been recorded since the latest checkpoint that
    /// the step just recorded should get one ([`Recorder::record_checkpoint`]).
    pub fn checkpoint_due(&self) -> bool {
        self.since_checkpoint >= self.checkpoint_every
    }

    /// Writes a `/tca/checkpoint` message for the step just recorded: the
    /// random state of `ring`, which must be at that step.
    pub fn record_checkpoint<R: RuleSet>(&mut self, ring: &Ring<R>) -> Result<(), RecordError> {
        let step = ring.step_count();
        if !self.wanted()[Channel::Checkpoint.index()] {
            self.since_checkpoint = 0;
            return Ok(());
        }
        let time = log_time_of(self.opts.time_offset_ns, step)?;
        let c = &mut self.checkpoint;
        c.step = step;
        c.streams.clear();
        c.sequential.clear();
        push_ring_state(c, ring);
        self.write_checkpoint(time)
    }

    /// Encodes the checkpoint filled in for the step just recorded and
    /// hands it to the writer: one path for a ring and a multi-lane road.
    pub(crate) fn write_checkpoint(&mut self, time: u64) -> Result<(), RecordError> {
        let c = &self.checkpoint;
        if self.opts.encoding == Encoding::Json {
            tca_schema::json::encode_checkpoint(c, &mut self.batch.data);
        } else {
            c.encode(&mut self.batch.data)
                .expect("a Vec grows as needed");
        }
        self.seal(Channel::Checkpoint, time);
        self.since_checkpoint = 0;
        self.hand_over()
    }

    /// Records the current configuration of a ring of any model with its
    /// measurements (as returned by [`Ring::step`] or [`Ring::measure`])
    /// and the probabilities its rule set has in force
    /// ([`RuleSet::current_p`], [`RuleSet::current_p0`]).
    pub fn record_ring<R: RuleSet>(
        &mut self,
        ring: &Ring<R>,
        m: &Measurement,
    ) -> Result<(), RecordError> {
        let rule = ring.rule();
        self.record(
            ring.view(),
            Road::of(ring),
            m,
            rule.current_p(),
            rule.current_p0(),
        )
    }

    /// The last step recorded.
    pub fn last_step(&self) -> Option<u64> {
        self.last_step
    }

    /// Writes `tca.summary`, the summary section and the footer, and hands
    /// back the underlying writer (flush it yourself).
    /// A recorder without a file ([`Recorder::unrecorded`]) hands back its
    /// placeholder.
    pub fn finish(mut self, summary: &Summary) -> Result<W, RecordError> {
        let mut out = match self.out {
            Destination::File(out) => *out,
            Destination::Nowhere(w) => return Ok(w),
        };
        out.submit(&mut self.batch)?;
        let mut mcap = out.into_writer()?;
        use metadata::key;
        let mut m = BTreeMap::new();
        m.insert(
            key::SCHEMA_VERSION.to_string(),
            tca_schema::SCHEMA_VERSION.to_string(),
        );
        m.insert(
            key::INTERRUPTED.to_string(),
            summary.interrupted.to_string(),
        );
        m.insert(
            key::LAST_STEP.to_string(),
            self.last_step.map(|s| s.to_string()).unwrap_or_default(),
        );
        m.insert(
            key::STEPS_DONE.to_string(),
            summary.averages.means.steps.to_string(),
        );
        m.insert(
            key::AVERAGES.to_string(),
            serde_json::to_string(&summary.averages).unwrap_or_default(),
        );
        mcap.write_metadata(&Metadata {
            name: metadata::SUMMARY.to_string(),
            metadata: m,
        })?;
        mcap.finish()?;
        Ok(mcap.into_inner())
    }
}

impl Recorder<std::io::Empty> {
    /// A recorder without a file: its messages go to `tap` alone, and only
    /// those of the channels the tap wants at the time are encoded, so a
    /// run nobody watches costs a check per step. The channels are those
    /// of a recording made with `opts`.
    pub fn unrecorded(
        opts: &Options,
        info: &RunInfo,
        tap: Box<dyn Tap>,
    ) -> Result<Self, RecordError> {
        opts.validate(info)?;
        let mut ids = [None; CHANNELS];
        for (id, spec) in (0u16..).zip(channel_specs(opts)) {
            ids[spec.channel.index()] = Some(id);
        }
        let spacetime = spacetime_view(opts, info);
        let mut rec = Self::unwritten(
            Destination::Nowhere(std::io::empty()),
            opts,
            info,
            ids,
            spacetime,
        );
        rec.tap = Some(tap);
        Ok(rec)
    }
}

/// How [`record_run`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Averages over the measured steps done.
    pub averages: Averages,
    /// Whether `stop` ended the run early.
    pub interrupted: bool,
}

impl Outcome {
    /// The summary to write for this outcome.
    pub fn summary(&self) -> Summary {
        Summary {
            averages: self.averages,
            interrupted: self.interrupted,
        }
    }
}

/// Records step 0 of `ring`, then runs `warmup` + `steps` steps recording
/// each with the probabilities its rule set has in force. Stops early, as
/// interrupted, once `stop` is set; `progress` gets the step number after
/// each step.
pub fn record_run<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    ring: &mut Ring<R>,
    warmup: u64,
    steps: u64,
    stop: &AtomicBool,
    progress: impl FnMut(u64),
) -> Result<Outcome, RecordError> {
    record_run_with(rec, ring, warmup, steps, stop, progress, |ring| {
        (ring.rule().current_p(), ring.rule().current_p0())
    })
}

/// [`record_run`] with the (p, p0) recorded in `/tca/metrics` for the
/// ring's current step given by `probabilities` instead of the rule set.
pub fn record_run_with<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    ring: &mut Ring<R>,
    warmup: u64,
    steps: u64,
    stop: &AtomicBool,
    progress: impl FnMut(u64),
    mut probabilities: impl FnMut(&Ring<R>) -> (f64, f64),
) -> Result<Outcome, RecordError> {
    let (p, p0) = probabilities(ring);
    rec.record(ring.view(), Road::of(ring), &ring.measure(), p, p0)?;
    let acc = Accumulator::starting_at(&ring.measure());
    continue_run(
        rec,
        ring,
        acc,
        (warmup, steps),
        stop,
        progress,
        probabilities,
    )
}

/// The steps after `ring.step_count()` of a recorded run: [`record_run_with`]
/// once its step 0 is recorded, or a resumed run ([`resume`]) once the
/// recording it continues is copied; `acc` holds the measured steps so far.
/// A checkpoint follows every step that [`Recorder::checkpoint_due`]
/// says needs one, and the last step of an interrupted run.
pub fn continue_run<W: Write + Seek + Send + 'static, R: RuleSet>(
    rec: &mut Recorder<W>,
    ring: &mut Ring<R>,
    acc: Accumulator,
    (warmup, steps): (u64, u64),
    stop: &AtomicBool,
    mut progress: impl FnMut(u64),
    mut probabilities: impl FnMut(&Ring<R>) -> (f64, f64),
) -> Result<Outcome, RecordError> {
    let mut failure = None;
    let mut interrupted = false;
    let last = warmup.saturating_add(steps);
    let averages = tca_sim::run_from(ring, acc, warmup, steps, |ring, m| {
        // Read once: an interrupted run's last step gets its checkpoint.
        let stopping = stop.load(Ordering::Relaxed) && m.step < last;
        if rec.idle() {
            rec.pass(m.step);
            progress(m.step);
            interrupted = stopping;
            return !stopping;
        }
        let (p, p0) = probabilities(ring);
        let recorded = rec
            .record(ring.view(), Road::of(ring), m, p, p0)
            .and_then(|()| {
                if stopping || rec.checkpoint_due() {
                    rec.record_checkpoint(ring)
                } else {
                    Ok(())
                }
            });
        if let Err(e) = recorded {
            failure = Some(e);
            return false;
        }
        progress(m.step);
        if stopping {
            interrupted = true;
            return false;
        }
        true
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(Outcome {
            averages,
            interrupted,
        }),
    }
}

#[cfg(test)]
mod tap_tests {
    use std::io::Cursor;
    use std::sync::{Arc, Mutex};

    use super::*;

    /// A message as a tap saw it.
    type Seen = (Channel, u64, Vec<u8>);

    /// A tap that wants the channels in `wants` from step `from` on (the
    /// step is read off the log time) and keeps what it is given.
    struct Fake {
        wants: Vec<Channel>,
        from: Arc<std::sync::atomic::AtomicU64>,
        step: Arc<std::sync::atomic::AtomicU64>,
        seen: Arc<Mutex<Vec<Seen>>>,
    }

    impl Tap for Fake {
        fn watched(&self) -> bool {
            self.step.load(Ordering::Relaxed) >= self.from.load(Ordering::Relaxed)
        }
        fn wants(&self, channel: Channel) -> bool {
            self.watched() && self.wants.contains(&channel)
        }
        fn message(&mut self, channel: Channel, log_time: u64, data: &[u8]) {
            self.seen
                .lock()
                .unwrap()
                .push((channel, log_time, data.to_vec()));
        }
    }

    fn info(steps: u64) -> RunInfo {
        RunInfo::for_tests(
            Config {
                model: tca_sim::Model::Vdr,
                cells: 400,
                vehicles: 90,
                vmax: 5,
                p0: tca_sim::Schedule::constant(0.5),
                p: tca_sim::Schedule::constant(0.1),
                init: tca_sim::Init::Random,
                init_speed: tca_sim::InitSpeed::Zero,
                seed: 9,
                extra: tca_sim::ExtraParams::default(),
            },
            0,
            steps,
        )
    }

    fn opts() -> Options {
        Options {
            ring_every: 7,
            spacetime_every: 100,
            spacetime_rows: 100,
            chunk_size: 4096,
            ..Options::default()
        }
    }

    /// Runs `steps` steps into `rec`, telling the tap which step is next.
    fn run<W: Write + Seek + Send + 'static>(
        rec: &mut Recorder<W>,
        step: &std::sync::atomic::AtomicU64,
        steps: u64,
    ) -> Outcome {
        let info = info(steps);
        let mut ring = info.config.build().unwrap();
        let stop = AtomicBool::new(false);
        record_run(rec, &mut ring, 0, steps, &stop, |s| {
            step.store(s + 1, Ordering::Relaxed)
        })
        .unwrap()
    }

    fn fake(wants: &[Channel], from: u64) -> (Fake, Arc<Mutex<Vec<Seen>>>) {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let fake = Fake {
            wants: wants.to_vec(),
            from: Arc::new(from.into()),
            step: Arc::new(0.into()),
            seen: seen.clone(),
        };
        (fake, seen)
    }

    /// Every message of a recording: channel, log time, bytes.
    fn messages(file: &[u8]) -> Vec<Seen> {
        mcap::MessageStream::new(file)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let c = Channel::of_topic(&m.channel.topic).unwrap();
                (c, m.log_time, m.data.into_owned())
            })
            .collect()
    }

    #[test]
    fn a_tap_beside_a_file_sees_every_message_of_the_file() {
        let (tap, seen) = fake(&Channel::ALL, 0);
        let step = tap.step.clone();
        let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts(), &info(300)).unwrap();
        rec.set_tap(Box::new(tap));
        let outcome = run(&mut rec, &step, 300);
        let file = rec.finish(&outcome.summary()).unwrap().into_inner();
        let in_file = messages(&file);
        assert!(in_file.iter().any(|m| m.0 == Channel::Checkpoint));
        assert!(in_file.iter().any(|m| m.0 == Channel::Spacetime));
        assert_eq!(*seen.lock().unwrap(), in_file);
    }

    #[test]
    fn a_tap_slows_nothing_it_does_not_watch_and_changes_no_file() {
        let plain = {
            let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts(), &info(300)).unwrap();
            let outcome = run(&mut rec, &Default::default(), 300);
            rec.finish(&outcome.summary()).unwrap().into_inner()
        };
        let (tap, seen) = fake(&[], u64::MAX);
        let step = tap.step.clone();
        let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts(), &info(300)).unwrap();
        rec.set_tap(Box::new(tap));
        let outcome = run(&mut rec, &step, 300);
        let tapped = rec.finish(&outcome.summary()).unwrap().into_inner();
        assert!(seen.lock().unwrap().is_empty());
        assert_eq!(messages(&tapped), messages(&plain));
    }

    #[test]
    fn without_a_file_only_the_wanted_channels_are_encoded_from_when_they_are_wanted() {
        let file = {
            let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts(), &info(300)).unwrap();
            let outcome = run(&mut rec, &Default::default(), 300);
            messages(&rec.finish(&outcome.summary()).unwrap().into_inner())
        };
        // An idle recorder asks its tap at step 1 and every IDLE_STEPS
        // steps after: this tap starts to watch at one of those steps.
        let from = 1 + 2 * u64::from(IDLE_STEPS);
        let (tap, seen) = fake(&[Channel::State, Channel::Spacetime], from);
        let step = tap.step.clone();
        let mut rec = Recorder::unrecorded(&opts(), &info(300), Box::new(tap)).unwrap();
        let outcome = run(&mut rec, &step, 300);
        assert!(!outcome.interrupted);
        assert_eq!(rec.last_step(), Some(300));
        let seen = seen.lock().unwrap();
        // The states from that step on, byte for byte the file's.
        let states: Vec<_> = seen
            .iter()
            .filter(|m| m.0 == Channel::State)
            .cloned()
            .collect();
        let expected: Vec<_> = file
            .iter()
            .filter(|m| m.0 == Channel::State && m.1 >= from * STEP_NS)
            .cloned()
            .collect();
        assert_eq!(states.len() as u64, 301 - from);
        assert_eq!(states, expected);
        // Images at steps 200 and 300: the first has only the rows since
        // the tap began to watch, the second is the file's.
        let images: Vec<_> = seen.iter().filter(|m| m.0 == Channel::Spacetime).collect();
        assert_eq!(
            images.iter().map(|m| m.1 / STEP_NS).collect::<Vec<_>>(),
            [200, 300]
        );
        let image = |m: &Seen| {
            CompressedImage::decode(m.2.as_slice())
                .unwrap()
                .data
                .to_vec()
        };
        let png_height = |png: &[u8]| u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!(u64::from(png_height(&image(images[0]))), 201 - from);
        let file_image = file
            .iter()
            .find(|m| m.0 == Channel::Spacetime && m.1 == 300 * STEP_NS)
            .unwrap();
        assert_eq!(image(images[1]), image(file_image));
        assert!(
            seen.iter()
                .all(|m| matches!(m.0, Channel::State | Channel::Spacetime))
        );
    }
}
