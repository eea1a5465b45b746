//! The message schemas of tca recordings, shared by the recorder and the
//! analyser.
//!
//! A recording is an MCAP file with these channels:
//!
//! | topic                | schema                | encodings        |
//! |----------------------|-----------------------|------------------|
//! | [`topic::STATE`]     | [`State`]             | protobuf, json   |
//! | [`topic::METRICS`]   | [`Metrics`]           | protobuf, json   |
//! | [`topic::RING`]      | `foxglove.PointCloud` | protobuf, json   |
//! | [`topic::SPACETIME`] | `foxglove.CompressedImage` (PNG) | protobuf, json |
//! | [`topic::CHECKPOINT`] | [`Checkpoint`]        | protobuf, json   |
//!
//! and the metadata records [`metadata::RUN`] and [`metadata::SUMMARY`].
//! The `.proto` sources live in `schemas/proto/tca/`, the JSON Schemas in
//! `schemas/json/`. Everything here is schema version [`SCHEMA_VERSION`].
//!
//! The API only grows: names are never renamed or removed.

#![warn(missing_docs)]
// Every `unsafe` block says why it is sound (ARCHITECTURE.md, tested by
// tca-cli's tests/architecture.rs).
#![deny(clippy::undocumented_unsafe_blocks)]

mod base64;
pub mod json;
pub mod run;

pub use base64::{Base64Error, decode_base64, encode_base64};

/// The prost-generated types of the `tca` protobuf package.
pub mod proto {
    #![allow(missing_docs)]
    include!(concat!(env!("OUT_DIR"), "/tca.rs"));
}

pub use proto::{Checkpoint, Metrics, State};

/// Version of the message layout and metadata keys. Bumped on any change a
/// reader of older files must know about.
///
/// - 1: rings only.
/// - 2: [`State`] gains `open`, `next_id` and `exit_speed` for open roads,
///   where N varies. A ring's messages are byte for byte those of version 1,
///   so every version 1 recording reads as version 2.
/// - 3: `tca.run` is a documented record ([`run::RunMetadata`],
///   `schemas/json/tca.run.json`) and gains `scheme`, the update scheme.
///   Every other key keeps its form and meaning, and messages are unchanged.
/// - 4: a new channel, [`topic::CHECKPOINT`] ([`Checkpoint`]: the random
///   streams' state at some steps, from which `tca run --resume` continues
///   a run exactly), and `tca.run` gains `compression`, `compression_level`
///   and `chunk_size` (how the chunks are written) and the optional
///   `resumed`, the steps a run was resumed from; its config may hold
///   `extra.length`, the vehicle length L in cells
///   ([`run::RunConfig::length`]; absent: 1). Other channels and keys are
///   unchanged. A [`State`]'s gap is still the distance to the next
///   position minus one, so positions decode as before; the space gap of a
///   vehicle of L cells is that gap minus L - 1.
/// - 5: [`State`] may hold `brake` (field 9): one byte per vehicle, the
///   brake lights of the brake-light model (`brake-light`), whose `tca.run`
///   config also holds `extra.pb`, `extra.horizon` and `extra.security_gap`.
///   Every other model's messages and keys are unchanged.
/// - 6: rings of several road lanes. [`State`] may hold `lane` (field 10):
///   each vehicle's road lane, one byte per vehicle, written only when
///   `tca.run`'s config holds `extra.road_lanes` (R > 1, with
///   `extra.lane_change`, the lane-change rules as used). Vehicles are then
///   listed in identity order (index i is one vehicle throughout, whichever
///   road lane it drives in), positions decode as before, and a gap is a
///   space gap only where the next vehicle listed leads in the same road
///   lane. [`Checkpoint`] gains `lane_change`, `road_lane_streams` and
///   `road_lane_first` for such roads. Single-lane messages and keys are
///   unchanged.
/// - 7: open roads of several road lanes. [`State`] of such a road (`open`
///   and `lane` both present) lists its vehicles road lane by road lane,
///   each in driving order, with each one's identity (`id`, field 11; road
///   lane l's entrants count from l 2^48, and a vehicle keeps its identity
///   across lane changes), each road lane's next identity (`lane_next_id`,
///   field 12, instead of `next_id`) and the leavers' road lanes and
///   identities (`exit_lane`, field 13, and `exit_id`, field 14, beside
///   `exit_speed`). Positions decode as in version 6. Every other road's
///   messages and keys are those of version 6.
pub const SCHEMA_VERSION: u32 = 7;

/// The oldest schema version readers of this crate still accept.
pub const OLDEST_READABLE_VERSION: u32 = 1;

/// Channel topics.
pub mod topic {
    /// Lossless configuration at every step ([`crate::State`]).
    pub const STATE: &str = "/tca/state";
    /// Global measurements at every step ([`crate::Metrics`]).
    pub const METRICS: &str = "/tca/metrics";
    /// The vehicles on a circle (`foxglove.PointCloud`).
    pub const RING: &str = "/tca/ring";
    /// Space-time diagram (`foxglove.CompressedImage`, a PNG; earlier
    /// releases: `foxglove.RawImage`).
    pub const SPACETIME: &str = "/tca/spacetime";
    /// The random streams' state at some steps, for resuming a run
    /// ([`crate::Checkpoint`]; schema version 4).
    pub const CHECKPOINT: &str = "/tca/checkpoint";
}

/// Schema names, as written in MCAP schema records. Foxglove and rerun pick
/// their decoders by these exact names.
pub mod schema_name {
    /// [`crate::State`].
    pub const STATE: &str = "tca.State";
    /// [`crate::Metrics`].
    pub const METRICS: &str = "tca.Metrics";
    /// Foxglove's point cloud, used on [`crate::topic::RING`].
    pub const POINT_CLOUD: &str = "foxglove.PointCloud";
    /// Foxglove's raw image, used on [`crate::topic::SPACETIME`] by
    /// recordings of earlier releases.
    pub const RAW_IMAGE: &str = "foxglove.RawImage";
    /// Foxglove's compressed image (a PNG), used on
    /// [`crate::topic::SPACETIME`].
    pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";
    /// [`crate::Checkpoint`].
    pub const CHECKPOINT: &str = "tca.Checkpoint";
}

/// Message and schema encodings, as written in MCAP channel and schema
/// records.
pub mod encoding {
    /// Message encoding of protobuf channels.
    pub const PROTOBUF: &str = "protobuf";
    /// Message encoding of JSON channels.
    pub const JSON: &str = "json";
    /// Schema encoding of protobuf channels (data: a FileDescriptorSet).
    pub const PROTOBUF_SCHEMA: &str = "protobuf";
    /// Schema encoding of JSON channels (data: a JSON Schema).
    pub const JSON_SCHEMA: &str = "jsonschema";
}

/// Metadata record names and the keys inside them. Every value is a
/// string; structured values are JSON.
pub mod metadata {
    /// Written when the recording starts: everything needed to reproduce it.
    pub const RUN: &str = "tca.run";
    /// Written when the recording ends: averages and how the run ended.
    pub const SUMMARY: &str = "tca.summary";
    /// Written by `tca recover` into the copy it makes of a damaged or
    /// truncated recording: what was kept and why reading stopped.
    pub const RECOVERED: &str = "tca.recovered";

    /// Keys of [`RUN`] and [`SUMMARY`].
    pub mod key {
        /// [`crate::SCHEMA_VERSION`] in decimal.
        pub const SCHEMA_VERSION: &str = "schema_version";
        /// Name of the writing tool (`tca`).
        pub const TOOL: &str = "tool";
        /// Version of the writing tool.
        pub const TOOL_VERSION: &str = "tool_version";
        /// The command line, as a JSON array of strings.
        pub const COMMAND_LINE: &str = "command_line";
        /// The complete run configuration as JSON ([`crate::run::RunConfig`]).
        pub const CONFIG: &str = "config";
        /// The random-number algorithm (`tca_sim::RNG_ALGORITHM`).
        pub const RNG_ALGORITHM: &str = "rng_algorithm";
        /// The recorded configuration a run started from (`tca run
        /// --init-from`): JSON `{"file", "step", "vehicles"}`; absent otherwise.
        pub const INIT_FROM: &str = "init_from";
        /// JSON array of the steps a resumed run continued from (`tca run
        /// --resume`; schema version 4, absent for runs recorded in one go).
        pub const RESUMED: &str = "resumed";
        /// Chunk compression: `zstd`, `lz4` or `none` (schema version 4).
        pub const COMPRESSION: &str = "compression";
        /// The compressor's level, 0 for its default (schema version 4).
        pub const COMPRESSION_LEVEL: &str = "compression_level";
        /// Target uncompressed chunk size in bytes (schema version 4).
        pub const CHUNK_SIZE: &str = "chunk_size";
        /// Warm-up steps W in decimal.
        pub const WARMUP: &str = "warmup";
        /// Measured steps T in decimal (as requested).
        pub const STEPS: &str = "steps";
        /// Model name (`vdr`, `stca`, ...), repeated from the config for
        /// readers that do not parse JSON.
        pub const MODEL: &str = "model";
        /// The model's update scheme (`parallel`, `sequential`,
        /// `random-sequential`; schema version 3 on).
        pub const SCHEME: &str = "scheme";
        /// Ring size K in decimal.
        pub const CELLS: &str = "cells";
        /// Vehicle count N in decimal.
        pub const VEHICLES: &str = "vehicles";
        /// Maximum speed in decimal.
        pub const VMAX: &str = "vmax";
        /// Seed in decimal.
        pub const SEED: &str = "seed";
        /// Message encoding used for the tca channels (`protobuf` or `json`).
        pub const ENCODING: &str = "encoding";
        /// Log time of step 0 in nanoseconds, in decimal.
        pub const TIME_OFFSET_NS: &str = "time_offset_ns";
        /// Steps between two `/tca/ring` messages.
        pub const RING_EVERY: &str = "ring_every";
        /// The fields of each `/tca/ring` point, comma-separated, in order.
        pub const RING_FIELDS: &str = "ring_fields";
        /// Radius of the drawn ring (half the length of a drawn open road)
        /// in scene units, whatever K.
        pub const RING_RADIUS: &str = "ring_radius";
        /// Steps between two `/tca/spacetime` messages.
        pub const SPACETIME_EVERY: &str = "spacetime_every";
        /// Rows of the rolling space-time window.
        pub const SPACETIME_ROWS: &str = "spacetime_rows";
        /// Width of the space-time image in pixels.
        pub const SPACETIME_WIDTH: &str = "spacetime_width";
        /// Cells per space-time pixel.
        pub const SPACETIME_BIN: &str = "spacetime_bin";

        /// Summary: `true` if the run was interrupted, else `false`.
        pub const INTERRUPTED: &str = "interrupted";
        /// Summary: the last step written to `/tca/state`, in decimal.
        pub const LAST_STEP: &str = "last_step";
        /// Summary: measured steps actually done, in decimal.
        pub const STEPS_DONE: &str = "steps_done";
        /// Summary: the in-process global averages (`tca_sim::Averages`) as
        /// JSON.
        pub const AVERAGES: &str = "averages";

        /// Recovered: complete steps kept (a step is complete when both its
        /// `/tca/state` and `/tca/metrics` messages survived), in decimal.
        /// [`LAST_STEP`] names the last of them.
        pub const RECOVERED_STEPS: &str = "recovered_steps";
        /// Recovered: messages of incomplete steps left out, in decimal.
        pub const DROPPED_MESSAGES: &str = "dropped_messages";
        /// Recovered: how reading the damaged file ended, in words.
        pub const SOURCE_ENDING: &str = "source_ending";
    }
}

/// One configuration of a ring or open road borrowed from a decoded
/// [`State`]: vehicles in driving order, positions carried as space gaps.
/// The rules of a valid configuration live here, once, for every reader.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StateView<'a> {
    /// Step number t (one step is 1 s).
    pub step: u64,
    /// Ring size K.
    pub cells: u32,
    /// Cell of vehicle 0.
    pub first_position: u32,
    /// Space gap g_s of each vehicle.
    pub gaps: &'a [u32],
    /// Speed v of each vehicle in cells/s.
    pub speeds: &'a [u8],
    /// An open road (schema version 2): nothing wraps, the last gap reaches
    /// the road's end and N may change from step to step.
    pub open: bool,
    /// Open road: speeds of the vehicles that drove off the end in the step
    /// that led here, in the order they left.
    pub exit_speeds: &'a [u8],
    /// Open road: the identity the next vehicle to enter will get; vehicle i
    /// has identity `next_id - 1 - i`.
    pub next_id: u64,
    /// The brake lights of the brake-light model (schema version 5), one
    /// byte per vehicle, 1 lit; empty for every other model.
    pub brake: &'a [u8],
    /// Each vehicle's road lane on a ring of several road lanes (schema
    /// version 6), one byte per vehicle; empty with one road lane. When
    /// present, vehicles are in identity order, not driving order (on an
    /// open road, version 7: road lane by road lane, each in driving order).
    pub lanes: &'a [u8],
    /// Open road of several road lanes (version 7): each vehicle's identity.
    pub ids: &'a [u64],
    /// Open road of several road lanes: each road lane's next identity.
    pub lane_next_ids: &'a [u64],
    /// Open road of several road lanes: the road lane each leaver of
    /// `exit_speeds` left.
    pub exit_lanes: &'a [u8],
    /// Open road of several road lanes: the identity of each leaver.
    pub exit_ids: &'a [u64],
}

impl<'a> StateView<'a> {
    /// Borrows a decoded [`State`].
    pub fn from_state(s: &'a State) -> Self {
        Self {
            step: s.step,
            cells: s.cells,
            first_position: s.first_position,
            gaps: &s.gap,
            speeds: &s.speed,
            open: s.open,
            exit_speeds: &s.exit_speed,
            next_id: s.next_id,
            brake: &s.brake,
            lanes: &s.lane,
            ids: &s.id,
            lane_next_ids: &s.lane_next_id,
            exit_lanes: &s.exit_lane,
            exit_ids: &s.exit_id,
        }
    }

    /// Vehicle count N.
    pub fn vehicles(&self) -> usize {
        self.speeds.len()
    }

    /// The whole check of [`State::validate`]: [`StateView::validate_counts`],
    /// then [`StateView::validate_extent`] with the sum of the gaps (with
    /// road lanes, each gap below K too).
    pub fn validate(&self) -> Result<(), StateError> {
        self.validate_counts()?;
        if self.has_lanes() && self.gaps.iter().any(|&g| g >= self.cells) {
            let index = self.gaps.iter().position(|&g| g >= self.cells).unwrap_or(0);
            return Err(StateError::LaneGap {
                step: self.step,
                index,
                gap: self.gaps[index],
                cells: self.cells,
            });
        }
        self.validate_extent(self.gaps.iter().map(|&g| u64::from(g)).sum())
    }

    /// The checks that take constant time: as many gaps as speeds, the
    /// first position inside the road, enough identities on an open road,
    /// no open-road fields on a ring.
    pub fn validate_counts(&self) -> Result<(), StateError> {
        let step = self.step;
        if self.gaps.len() != self.speeds.len() {
            return Err(StateError::Length {
                step,
                gaps: self.gaps.len(),
                speeds: self.speeds.len(),
            });
        }
        if self.cells == 0 || self.first_position >= self.cells {
            return Err(StateError::FirstPosition {
                step,
                first: self.first_position,
                cells: self.cells,
            });
        }
        let lane_road = self.is_open_lanes();
        if self.open && !lane_road {
            if self.next_id < self.gaps.len() as u64 {
                return Err(StateError::Identities {
                    step,
                    next_id: self.next_id,
                    vehicles: self.gaps.len(),
                });
            }
        } else if !self.open && (self.next_id != 0 || !self.exit_speeds.is_empty()) {
            return Err(StateError::RingWithRoadFields { step });
        }
        if !lane_road
            && (!self.ids.is_empty()
                || !self.lane_next_ids.is_empty()
                || !self.exit_lanes.is_empty()
                || !self.exit_ids.is_empty())
        {
            return Err(StateError::LaneRoadFields { step });
        }
        if !self.brake.is_empty() && self.brake.len() != self.speeds.len() {
            return Err(StateError::Brake {
                step,
                lights: self.brake.len(),
                vehicles: self.speeds.len(),
            });
        }
        if let Some(index) = self.brake.iter().position(|&b| b > 1) {
            return Err(StateError::BrakeValue {
                step,
                index,
                value: self.brake[index],
            });
        }
        if (lane_road || !self.lanes.is_empty()) && self.lanes.len() != self.speeds.len() {
            return Err(StateError::Lanes {
                step,
                lanes: self.lanes.len(),
                vehicles: self.speeds.len(),
            });
        }
        if lane_road {
            if self.ids.len() != self.speeds.len() {
                return Err(StateError::LaneIds {
                    step,
                    ids: self.ids.len(),
                    vehicles: self.speeds.len(),
                });
            }
            if self.next_id != 0
                || self.exit_lanes.len() != self.exit_speeds.len()
                || self.exit_ids.len() != self.exit_speeds.len()
            {
                return Err(StateError::LaneExits {
                    step,
                    speeds: self.exit_speeds.len(),
                    lanes: self.exit_lanes.len(),
                    ids: self.exit_ids.len(),
                });
            }
        }
        Ok(())
    }

    /// Whether this is an open road of several road lanes (schema version
    /// 7): its vehicles carry road lanes, and each road lane names its next
    /// identity, which tells it even with no vehicle on the road.
    pub fn is_open_lanes(&self) -> bool {
        self.open && (!self.lanes.is_empty() || self.lane_next_ids.len() > 1)
    }

    /// Whether the vehicles are those of a ring of several road lanes
    /// (schema version 6), in identity order with their road lanes.
    pub fn has_lanes(&self) -> bool {
        !self.lanes.is_empty()
    }

    /// Rebuilds the absolute positions of a ring of several road lanes
    /// (identity order) into `out`, checking on the way that every gap is
    /// below K, so each step of the decoding stays inside the ring; after
    /// [`StateView::validate_counts`]. Returns the sum of the gaps for
    /// [`StateView::validate_extent`].
    pub fn lane_positions_into(&self, out: &mut Vec<u32>) -> Result<u64, StateError> {
        out.clear();
        out.reserve(self.gaps.len());
        let cells = u64::from(self.cells);
        let mut x = u64::from(self.first_position);
        let mut sum = 0u64;
        for (index, &g) in self.gaps.iter().enumerate() {
            if u64::from(g) >= cells {
                return Err(StateError::LaneGap {
                    step: self.step,
                    index,
                    gap: g,
                    cells: self.cells,
                });
            }
            out.push(x as u32);
            sum += u64::from(g);
            x += u64::from(g) + 1;
            if x >= cells {
                x -= cells;
            }
        }
        Ok(sum)
    }

    /// Given the sum of the gaps (a reader that walks them anyway passes
    /// its own), whether vehicles and gaps fill the ring exactly, or reach
    /// exactly to the open road's end. After [`StateView::validate_counts`].
    pub fn validate_extent(&self, gap_sum: u64) -> Result<(), StateError> {
        let n = self.gaps.len();
        if n == 0 {
            return Ok(());
        }
        if !self.lanes.is_empty() {
            // Identity order: the list closes on itself after whole turns.
            if !(gap_sum + n as u64).is_multiple_of(u64::from(self.cells)) {
                return Err(StateError::NotClosed {
                    step: self.step,
                    vehicles: n,
                    gap_sum,
                    cells: self.cells,
                });
            }
        } else if self.open {
            let end = u64::from(self.first_position) + gap_sum + n as u64;
            if end != u64::from(self.cells) {
                return Err(StateError::NotEnded {
                    step: self.step,
                    first: self.first_position,
                    vehicles: n,
                    gap_sum,
                    cells: self.cells,
                    end,
                });
            }
        } else if gap_sum + n as u64 != u64::from(self.cells) {
            return Err(StateError::NotClosed {
                step: self.step,
                vehicles: n,
                gap_sum,
                cells: self.cells,
            });
        }
        Ok(())
    }
}

/// How the messages of a channel are encoded: the two message encodings
/// of the tca channels ([`encoding::PROTOBUF`], [`encoding::JSON`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageEncoding {
    /// Protobuf, the default.
    Protobuf,
    /// JSON as described by the JSON Schemas in `schemas/json/`.
    Json,
}

impl MessageEncoding {
    /// The encoding of a channel's `message_encoding` field, if tca reads it.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            encoding::PROTOBUF => Some(Self::Protobuf),
            encoding::JSON => Some(Self::Json),
            _ => None,
        }
    }

    /// The name written in channel records.
    pub fn name(self) -> &'static str {
        match self {
            Self::Protobuf => encoding::PROTOBUF,
            Self::Json => encoding::JSON,
        }
    }
}

/// A message that does not decode in its channel's encoding.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not a protobuf message of the type.
    #[error("{0}")]
    Protobuf(#[from] prost::DecodeError),
    /// Not a JSON message of the schema.
    #[error("{0}")]
    Json(#[from] json::JsonError),
}

/// Decodes a `tca.State` message in `encoding` into `out`, reusing its
/// buffers: once they have grown to the largest message, decoding a
/// protobuf state allocates nothing. Every reader of recordings (check,
/// recover, analyse) decodes through here. On an error `out` holds no
/// meaningful state.
pub fn decode_state(
    encoding: MessageEncoding,
    bytes: &[u8],
    out: &mut State,
) -> Result<(), DecodeError> {
    match encoding {
        MessageEncoding::Protobuf => {
            use prost::Message as _;
            out.clear();
            out.merge(bytes)?;
        }
        MessageEncoding::Json => json::decode_state_into(bytes, out)?,
    }
    Ok(())
}

/// Decodes a `tca.Metrics` message in `encoding` into `out`.
pub fn decode_metrics(
    encoding: MessageEncoding,
    bytes: &[u8],
    out: &mut Metrics,
) -> Result<(), DecodeError> {
    match encoding {
        MessageEncoding::Protobuf => {
            use prost::Message as _;
            out.clear();
            out.merge(bytes)?;
        }
        MessageEncoding::Json => *out = json::decode_metrics(bytes)?,
    }
    Ok(())
}

/// Decodes a `tca.Checkpoint` message in `encoding`.
pub fn decode_checkpoint(
    encoding: MessageEncoding,
    bytes: &[u8],
) -> Result<Checkpoint, DecodeError> {
    Ok(match encoding {
        MessageEncoding::Protobuf => {
            use prost::Message as _;
            Checkpoint::decode(bytes)?
        }
        MessageEncoding::Json => json::decode_checkpoint(bytes)?,
    })
}

/// A FileDescriptorSet (protobuf-encoded) describing [`State`]: the schema
/// data of [`topic::STATE`] in protobuf recordings.
pub const STATE_DESCRIPTOR: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/tca_state.fds"));
/// A FileDescriptorSet (protobuf-encoded) describing [`Metrics`].
pub const METRICS_DESCRIPTOR: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/tca_metrics.fds"));
/// A FileDescriptorSet (protobuf-encoded) describing [`Checkpoint`].
pub const CHECKPOINT_DESCRIPTOR: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/tca_checkpoint.fds"));
/// The JSON Schema of [`Checkpoint`] (`schemas/json/tca.Checkpoint.json`).
pub const CHECKPOINT_JSON_SCHEMA: &str = include_str!("../../../schemas/json/tca.Checkpoint.json");
/// The JSON Schema of [`State`] (`schemas/json/tca.State.json`).
pub const STATE_JSON_SCHEMA: &str = include_str!("../../../schemas/json/tca.State.json");
/// The JSON Schema of [`Metrics`] (`schemas/json/tca.Metrics.json`).
pub const METRICS_JSON_SCHEMA: &str = include_str!("../../../schemas/json/tca.Metrics.json");

/// The JSON Schema tca writes for `foxglove.PointCloud` channels in JSON
/// recordings (`schemas/json/foxglove.PointCloud.json`, the fields tca uses).
pub const POINT_CLOUD_JSON_SCHEMA: &str =
    include_str!("../../../schemas/json/foxglove.PointCloud.json");
/// The JSON Schema earlier releases wrote for `foxglove.RawImage` channels
/// in JSON recordings (`schemas/json/foxglove.RawImage.json`).
pub const RAW_IMAGE_JSON_SCHEMA: &str =
    include_str!("../../../schemas/json/foxglove.RawImage.json");
/// The JSON Schema tca writes for `foxglove.CompressedImage` channels in
/// JSON recordings (`schemas/json/foxglove.CompressedImage.json`).
pub const COMPRESSED_IMAGE_JSON_SCHEMA: &str =
    include_str!("../../../schemas/json/foxglove.CompressedImage.json");

/// A [`State`] message that does not describe a valid ring.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Brake lights (version 5) present, but not one per vehicle.
    #[error("step {step}: {lights} brake lights but {vehicles} vehicles")]
    Brake {
        /// Step of the message.
        step: u64,
        /// Number of brake lights.
        lights: usize,
        /// Number of vehicles.
        vehicles: usize,
    },
    /// A brake light neither 0 (off) nor 1 (lit).
    #[error("step {step}: vehicle {index}'s brake light is {value}, not 0 or 1")]
    BrakeValue {
        /// Step of the message.
        step: u64,
        /// The vehicle.
        index: usize,
        /// Its value.
        value: u8,
    },
    /// `gap` and `speed` of different lengths.
    #[error("step {step}: {gaps} gaps but {speeds} speeds")]
    Length {
        /// Step of the message.
        step: u64,
        /// Number of gaps.
        gaps: usize,
        /// Number of speeds.
        speeds: usize,
    },
    /// `first_position` outside the ring, or a ring of zero cells.
    #[error("step {step}: first position {first} outside a ring of {cells} cells")]
    FirstPosition {
        /// Step of the message.
        step: u64,
        /// The first position.
        first: u32,
        /// Ring size.
        cells: u32,
    },
    /// Gaps and vehicles do not add up to the ring size.
    #[error(
        "step {step}: {vehicles} vehicles and gaps summing to {gap_sum} do not fill {cells} cells"
    )]
    NotClosed {
        /// Step of the message.
        step: u64,
        /// Vehicle count.
        vehicles: usize,
        /// Sum of the gaps.
        gap_sum: u64,
        /// Ring size.
        cells: u32,
    },
    /// On an open road, the first position, the gaps and the vehicles do not
    /// reach exactly to the road's end.
    #[error(
        "step {step}: open road of {cells} cells, but the first position {first}, {vehicles} vehicles and gaps summing to {gap_sum} end at cell {end}"
    )]
    NotEnded {
        /// Step of the message.
        step: u64,
        /// The first position.
        first: u32,
        /// Vehicle count.
        vehicles: usize,
        /// Sum of the gaps.
        gap_sum: u64,
        /// Road length.
        cells: u32,
        /// The cell one past the last vehicle's gap (should be K).
        end: u64,
    },
    /// Fewer identities handed out than vehicles on the road.
    #[error("step {step}: next identity {next_id} but {vehicles} vehicles on the road")]
    Identities {
        /// Step of the message.
        step: u64,
        /// `next_id`.
        next_id: u64,
        /// Vehicle count.
        vehicles: usize,
    },
    /// Vehicles that left a ring, or fields of open roads on a ring.
    #[error("step {step}: a ring with open-road fields (next_id or exit_speed)")]
    RingWithRoadFields {
        /// Step of the message.
        step: u64,
    },
    /// Road lanes (version 6) present, but not one per vehicle.
    #[error("step {step}: {lanes} road lanes given but {vehicles} vehicles")]
    Lanes {
        /// Step of the message.
        step: u64,
        /// Number of road lane bytes.
        lanes: usize,
        /// Number of vehicles.
        vehicles: usize,
    },
    /// Road lanes on an open road, which has one (schema version 6; no
    /// longer reported from version 7 on, where open roads may have
    /// several).
    #[error("step {step}: an open road with road lanes")]
    LanesOnOpenRoad {
        /// Step of the message.
        step: u64,
    },
    /// Identities, next identities or leavers' road lanes (version 7)
    /// anywhere but on an open road of several road lanes.
    #[error(
        "step {step}: fields of open roads of several road lanes (id, lane_next_id, exit_lane, exit_id) on another road"
    )]
    LaneRoadFields {
        /// Step of the message.
        step: u64,
    },
    /// An open road of several road lanes without one identity per vehicle.
    #[error("step {step}: {ids} identities given but {vehicles} vehicles")]
    LaneIds {
        /// Step of the message.
        step: u64,
        /// Number of identities.
        ids: usize,
        /// Number of vehicles.
        vehicles: usize,
    },
    /// An open road of several road lanes whose leavers lack their road
    /// lanes or identities, or with a `next_id` of its own.
    #[error(
        "step {step}: {speeds} leavers' speeds but {lanes} road lanes and {ids} identities of leavers (and no next_id)"
    )]
    LaneExits {
        /// Step of the message.
        step: u64,
        /// Leavers' speeds.
        speeds: usize,
        /// Leavers' road lanes.
        lanes: usize,
        /// Leavers' identities.
        ids: usize,
    },
    /// A gap of a road of several road lanes that leaves the ring.
    #[error("step {step}: vehicle {index}'s gap {gap} is not below the {cells} cells of the ring")]
    LaneGap {
        /// Step of the message.
        step: u64,
        /// The vehicle.
        index: usize,
        /// Its gap.
        gap: u32,
        /// Ring size.
        cells: u32,
    },
}

impl State {
    /// Overwrites `self` with a configuration, reusing its buffers. `gaps`
    /// yields the space gap of each vehicle in ring order.
    pub fn fill(
        &mut self,
        step: u64,
        cells: u32,
        first_position: u32,
        gaps: impl IntoIterator<Item = u32>,
        speeds: &[u8],
    ) {
        self.step = step;
        self.cells = cells;
        self.first_position = first_position;
        self.gap.clear();
        self.gap.extend(gaps);
        self.speed.clear();
        self.speed.extend_from_slice(speeds);
        self.open = false;
        self.next_id = 0;
        self.exit_speed.clear();
        self.brake.clear();
        self.lane.clear();
        self.id.clear();
        self.lane_next_id.clear();
        self.exit_lane.clear();
        self.exit_id.clear();
    }

    /// Overwrites `self` with the configuration of an open road from
    /// absolute positions (driving order, strictly increasing in
    /// `0..cells`), speeds, the next identity and the speeds of the vehicles
    /// that left in the latest step, reusing its buffers.
    pub fn fill_open(
        &mut self,
        step: u64,
        cells: u32,
        positions: &[u32],
        speeds: &[u8],
        next_id: u64,
        exit_speed: &[u8],
    ) {
        let first = positions.first().copied().unwrap_or(0);
        let inner = positions.windows(2).map(|w| w[1] - w[0] - 1);
        let to_end = positions.last().map(|&x| cells - 1 - x);
        self.fill(step, cells, first, inner.chain(to_end), speeds);
        self.open = true;
        self.next_id = next_id;
        self.exit_speed.extend_from_slice(exit_speed);
    }

    /// Identity of vehicle `i`: stable over the whole recording (on a ring
    /// it is `i` itself). Meaningful after [`State::validate`]; a state that
    /// fails it gets wrapped numbers, never a panic.
    pub fn identity(&self, i: usize) -> u64 {
        if self.open && !self.lane.is_empty() {
            self.id.get(i).copied().unwrap_or(u64::MAX)
        } else if self.open {
            self.next_id.wrapping_sub(1).wrapping_sub(i as u64)
        } else {
            i as u64
        }
    }

    /// Overwrites `self` from absolute positions (ring order, each in
    /// `0..cells`) and speeds, reusing its buffers.
    pub fn fill_from_positions(&mut self, step: u64, cells: u32, positions: &[u32], speeds: &[u8]) {
        // A lone vehicle (next == x) sees the whole ring but its own cell.
        let gap = |x: u32, next: u32| {
            let d = next.wrapping_sub(x).wrapping_sub(1);
            if next > x { d } else { d.wrapping_add(cells) }
        };
        let first = positions.first().copied().unwrap_or(0);
        let closing = positions.last().map(|&x| gap(x, first));
        let inner = positions.windows(2).map(|w| gap(w[0], w[1]));
        self.fill(step, cells, first, inner.chain(closing), speeds);
    }

    /// Vehicle count N.
    pub fn vehicles(&self) -> usize {
        self.speed.len()
    }

    /// Checks that the message describes a ring or an open road: as many
    /// gaps as speeds, the first position inside the road, gaps and vehicles
    /// filling a ring or reaching exactly to an open road's end, enough
    /// identities for the vehicles ([`StateView::validate`]).
    pub fn validate(&self) -> Result<(), StateError> {
        self.view().validate()
    }

    /// The message as a borrowed [`StateView`].
    pub fn view(&self) -> StateView<'_> {
        StateView::from_state(self)
    }

    /// Rebuilds the absolute positions into `out` (cleared first), after
    /// [`State::validate`].
    pub fn positions_into(&self, out: &mut Vec<u32>) -> Result<(), StateError> {
        self.validate()?;
        out.clear();
        out.reserve(self.gap.len());
        let cells = u64::from(self.cells);
        let mut x = u64::from(self.first_position);
        for &g in &self.gap {
            out.push(x as u32);
            x += u64::from(g) + 1;
            if x >= cells {
                x -= cells;
            }
        }
        Ok(())
    }

    /// The absolute positions, in driving order.
    pub fn positions(&self) -> Result<Vec<u32>, StateError> {
        let mut out = Vec::new();
        self.positions_into(&mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn positions_round_trip_through_gaps_including_wrap() {
        let mut s = State::default();
        // Ring order with a wrap after the third vehicle.
        let x = [5u32, 7, 9, 0, 2];
        s.fill_from_positions(3, 10, &x, &[1, 0, 2, 3, 0]);
        assert_eq!(s.gap, vec![1, 1, 0, 1, 2]);
        assert_eq!(s.positions().unwrap(), x);
        let bytes = s.encode_to_vec();
        assert_eq!(State::decode(&bytes[..]).unwrap(), s);
    }

    #[test]
    fn lone_vehicle_and_empty_ring() {
        let mut s = State::default();
        s.fill_from_positions(0, 7, &[4], &[0]);
        assert_eq!(s.gap, vec![6]);
        assert_eq!(s.positions().unwrap(), vec![4]);
        s.fill_from_positions(0, 7, &[], &[]);
        assert_eq!(s.positions().unwrap(), Vec::<u32>::new());
    }

    #[test]
    fn inconsistent_states_are_rejected() {
        let s = State {
            step: 1,
            cells: 10,
            first_position: 0,
            gap: vec![1, 1],
            speed: vec![0],
            ..State::default()
        };
        assert!(matches!(s.validate(), Err(StateError::Length { .. })));
        let s = State {
            step: 1,
            cells: 10,
            first_position: 10,
            gap: vec![9],
            speed: vec![0],
            ..State::default()
        };
        assert!(matches!(
            s.validate(),
            Err(StateError::FirstPosition { .. })
        ));
        let s = State {
            step: 1,
            cells: 10,
            first_position: 0,
            gap: vec![1, 1],
            speed: vec![0, 0],
            ..State::default()
        };
        assert!(matches!(s.validate(), Err(StateError::NotClosed { .. })));
        // An open road must reach exactly to its end, and hand out at least
        // one identity per vehicle.
        let mut road = State::default();
        road.fill_open(1, 10, &[2, 5], &[1, 1], 2, &[]);
        assert_eq!(road.validate(), Ok(()));
        assert_eq!(road.positions().unwrap(), vec![2, 5]);
        road.gap[1] += 1;
        assert!(matches!(
            road.validate(),
            Err(StateError::NotEnded { end: 11, .. })
        ));
        road.gap[1] -= 1;
        road.next_id = 1;
        assert!(matches!(
            road.validate(),
            Err(StateError::Identities { .. })
        ));
        // An empty road has no gaps to check.
        road.fill_open(1, 10, &[], &[], 0, &[]);
        assert_eq!(road.validate(), Ok(()));
        // A ring may not carry open-road fields.
        let mut ring = State::default();
        ring.fill_from_positions(1, 10, &[2], &[1]);
        ring.exit_speed = vec![1];
        assert!(matches!(
            ring.validate(),
            Err(StateError::RingWithRoadFields { .. })
        ));
    }

    /// Version 6: vehicles of several road lanes in identity order decode
    /// to their positions whatever their order; the road lanes must be one
    /// per vehicle, on a ring, and every gap below K.
    #[test]
    fn road_lane_states_decode_and_are_checked() {
        let mut s = State::default();
        let x = [7u32, 3, 3, 0, 9];
        s.fill_from_positions(4, 10, &x, &[1, 2, 0, 5, 0]);
        s.lane = vec![0, 0, 1, 1, 0];
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(s.positions().unwrap(), x);
        let mut got = Vec::new();
        let sum = s.view().lane_positions_into(&mut got).unwrap();
        assert_eq!(got, x);
        assert_eq!((sum + 5) % 10, 0);
        s.lane.pop();
        assert!(matches!(
            s.validate(),
            Err(StateError::Lanes {
                lanes: 4,
                vehicles: 5,
                ..
            })
        ));
        s.lane.push(0);
        // A gap of K or more would step past the ring's end.
        s.gap[0] += 10;
        s.gap[1] -= 10 - 1;
        assert!(matches!(
            s.validate(),
            Err(StateError::LaneGap { index: 0, .. })
        ));
        s.fill_from_positions(4, 10, &x, &[1, 2, 0, 5, 0]);
        s.lane = vec![0; 5];
        s.gap[4] += 1;
        assert!(matches!(s.validate(), Err(StateError::NotClosed { .. })));
        s.gap[4] -= 1;
        // Version 7: an open road of several road lanes carries one
        // identity per vehicle, its leavers' road lanes and identities, and
        // no next_id of its own.
        s.open = true;
        assert!(matches!(
            s.validate(),
            Err(StateError::LaneIds {
                ids: 0,
                vehicles: 5,
                ..
            })
        ));
        s.id = vec![3, 2, 1 << 48, (1 << 48) + 1, 0];
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(s.identity(2), 1 << 48);
        s.exit_speed = vec![4];
        assert!(matches!(
            s.validate(),
            Err(StateError::LaneExits {
                speeds: 1,
                lanes: 0,
                ids: 0,
                ..
            })
        ));
        s.exit_lane = vec![1];
        s.exit_id = vec![(1 << 48) + 2];
        assert_eq!(s.validate(), Ok(()));
        s.next_id = 5;
        assert!(matches!(s.validate(), Err(StateError::LaneExits { .. })));
        s.next_id = 0;
        // None of these fields on a ring, nor on an open road of one lane.
        s.open = false;
        s.exit_speed.clear();
        s.exit_lane.clear();
        s.exit_id.clear();
        assert!(matches!(
            s.validate(),
            Err(StateError::LaneRoadFields { .. })
        ));
        let mut road = State::default();
        road.fill_open(1, 10, &[2, 5], &[1, 1], 2, &[]);
        road.lane_next_id = vec![2];
        assert!(matches!(
            road.validate(),
            Err(StateError::LaneRoadFields { .. })
        ));
        // An empty open road of several road lanes is still one: its
        // road lanes' next identities say so, and it takes leavers.
        let mut empty = State::default();
        empty.fill_open(3, 10, &[], &[], 0, &[4]);
        empty.lane_next_id = vec![7, (1 << 48) + 2];
        empty.exit_lane = vec![1];
        empty.exit_id = vec![(1 << 48) + 1];
        assert_eq!(empty.validate(), Ok(()));
        // Then vehicles without their road lanes are refused.
        empty.fill_from_positions(3, 10, &[2], &[1]);
        empty.open = true;
        empty.exit_speed = vec![4];
        empty.lane_next_id = vec![7, (1 << 48) + 2];
        empty.exit_lane = vec![1];
        empty.exit_id = vec![(1 << 48) + 1];
        empty.id = vec![6];
        assert!(matches!(
            empty.validate(),
            Err(StateError::Lanes {
                lanes: 0,
                vehicles: 1,
                ..
            })
        ));
        empty.lane = vec![0];
        assert_eq!(empty.validate(), Ok(()));
    }

    #[test]
    fn descriptors_declare_the_messages() {
        let fds = prost_types_lite::names(STATE_DESCRIPTOR);
        assert_eq!(fds, vec![("tca".to_string(), "State".to_string())]);
        let fds = prost_types_lite::names(METRICS_DESCRIPTOR);
        assert_eq!(fds, vec![("tca".to_string(), "Metrics".to_string())]);
    }

    #[test]
    fn json_schemas_are_json_with_the_right_titles() {
        for (schema, title) in [
            (STATE_JSON_SCHEMA, schema_name::STATE),
            (METRICS_JSON_SCHEMA, schema_name::METRICS),
            (POINT_CLOUD_JSON_SCHEMA, schema_name::POINT_CLOUD),
            (RAW_IMAGE_JSON_SCHEMA, schema_name::RAW_IMAGE),
            (COMPRESSED_IMAGE_JSON_SCHEMA, schema_name::COMPRESSED_IMAGE),
        ] {
            let v: serde_json::Value = serde_json::from_str(schema).unwrap();
            assert_eq!(v["title"], title);
        }
    }

    /// Just enough of descriptor.proto to read package and message names,
    /// so the test checks the bytes without trusting the build script.
    mod prost_types_lite {
        use prost::Message;

        #[derive(Clone, PartialEq, Message)]
        struct Set {
            #[prost(message, repeated, tag = "1")]
            file: Vec<File>,
        }
        #[derive(Clone, PartialEq, Message)]
        struct File {
            #[prost(string, optional, tag = "2")]
            package: Option<String>,
            #[prost(message, repeated, tag = "4")]
            message_type: Vec<Msg>,
        }
        #[derive(Clone, PartialEq, Message)]
        struct Msg {
            #[prost(string, optional, tag = "1")]
            name: Option<String>,
        }

        pub fn names(bytes: &[u8]) -> Vec<(String, String)> {
            let set = Set::decode(bytes).unwrap();
            set.file
                .iter()
                .flat_map(|f| {
                    f.message_type.iter().map(move |m| {
                        (
                            f.package.clone().unwrap_or_default(),
                            m.name.clone().unwrap_or_default(),
                        )
                    })
                })
                .collect()
        }
    }
}
