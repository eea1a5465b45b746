//! Analysis of tca recordings, straight from their MCAP files.
//!
//! The analyser never re-simulates: everything comes from the `/tca/state`
//! channel (one `tca.State` per step, protobuf or JSON) and the `tca.run` /
//! `tca.summary` metadata. Frames are streamed, so memory does not depend on
//! the number of steps (the space-time image aside, which is bounded by its
//! requested size).
//!
//! * [`Analysis`] is the format-free core: feed it [`Frame`]s, get the
//!   global averages, the joint (v, g_s) histogram from which the
//!   distributions of v, g_s, g_t, h_s and h_t follow, the order
//!   parameters, virtual loop detectors and the space-time diagram.
//! * [`source`] reads recordings: metadata from the summary section, frames
//!   by a bounded streaming pass in which decoding runs on its own thread.
//! * [`report`] writes one recording's outputs (CSV, PNG, `summary.json`),
//!   [`road`] those of a ring or an open road of several road lanes (the whole road and
//!   each road lane, and the lane changes),
//!   [`batch`] the many-recording ones (`fundamental.csv`, fundamental
//!   diagrams, density-resolved heat maps).
//!
//! Definitions follow the paper's symbols: K cells, N vehicles, density
//! k = N / K, space-mean speed v_s, flow q = k v_s, space gap g_s, time gap
//! g_t = g_s / v, headways h_s = 1 + g_s and h_t = (g_s + 1) / v.

#![warn(missing_docs)]
// Every `unsafe` block says why it is sound (ARCHITECTURE.md, tested by
// tca-cli's tests/architecture.rs).
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod analysis;
pub mod batch;
pub mod detector;
pub mod frame;
pub mod fundamental;
pub mod hist;
pub mod jam;
pub mod order;
pub mod output;
pub mod plot;
pub mod report;
pub mod road;
pub mod source;
pub mod spacetime;

pub use analysis::{
    Analysis, AnalysisOptions, AnalysisResult, Discard, FrameError, GlobalAverages, Observer,
    StepRow,
};
pub use batch::{
    BatchItem, BatchOptions, BatchReport, RecordingResult, SkippedRecording, analyse_recording,
    analyse_recordings, batch, write_batch,
};
pub use detector::{DetectorRow, DetectorSpec};
pub use frame::{Frame, Positions};
pub use hist::{JointHistogram, Stats};
pub use order::{OrderOptions, OrderRow};
pub use report::{AnalyseError, RunOptions, RunReport, analyse};
pub use road::{LaneChangeCounts, LaneSplit, RoadAnalysis, RoadLanes, RoadResult};
pub use spacetime::{Colouring, Image, SpaceTimeOptions};
pub use tca_sim::run::{BatchMeans, StandardErrors};
