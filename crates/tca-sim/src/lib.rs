//! Traffic cellular automata on a ring, exact and fast.
//!
//! `tca-sim` is the pure simulation layer of tca: no files, no formats, no
//! command line. It implements the velocity dependent randomization TCA
//! (VDR-TCA) of Maerivoet & De Moor and the members of its family that come
//! out of the same rules through parameters: STCA (Nagel-Schreckenberg,
//! `p0 = p`), deterministic NaSch (`p = p0 = 0`), Rule 184 (`vmax = 1`) and
//! the cruise-control variants; and, each with its own rule set in
//! [`family`], Fukui-Ishibashi, Takayasu-Takayasu (original and modified),
//! TOCA, BJH slow-to-start, TASEP (random-sequential update),
//! Emmerich-Rank (sequential update), Helbing-Schreckenberg and
//! Kerner-Klenov-Wolf (which reads its leader's speed).
//!
//! * [`Ring`] is the engine: state as a structure of arrays, a synchronous
//!   update, a borrowed [`View`] and per-step [`Measurement`]s.
//! * [`RuleSet`] is the boundary a model implements; [`Vdr`] is the VDR family.
//! * [`catalogue`] is the table of models and parameters: names, aliases,
//!   schemes, which parameters each model takes, ranges, defaults, and the
//!   structured [`ParamError`].
//! * [`Config`] gathers everything that fixes a trajectory (model, K, N, vmax,
//!   p0, p and their [`Schedule`]s, the other models' [`ExtraParams`],
//!   initial condition, seed) and builds a ring: [`Config::build`] for the
//!   VDR family, [`Config::with_ring`] with a [`RingVisitor`] for any model.
//! * [`run()`] does W warm-up and T measured steps and returns [`Averages`].
//!
//! Runs are reproducible bit for bit: see [`rng`] for the generators and the
//! resolution of the probability comparison.

// Every `unsafe` block says why it is sound (ARCHITECTURE.md, tested by
// tca-cli's tests/architecture.rs).
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod catalogue;
pub mod family;
pub mod init;
pub mod model;
pub mod multilane;
pub mod params;
pub mod ring;
pub mod rng;
pub mod rule;
pub mod run;

pub use catalogue::{
    CATALOGUE, FromConfig, Given, ModelInfo, Param, ParamError, Range, Resolved, Value,
};
pub use family::{Bjh, BrakeLight, EmmerichRank, Fi, Hs, Kkw, T2, T2Modified, Tasep, Toca};
pub use model::{Config, ExtraParams, Model, RingVisitor, RoadVisitor};
pub use multilane::{
    LaneAccumulator, LaneAverages, LaneChange, LaneChangeRules, MultiLane, SavedLane, SavedOpen,
    run_road,
};
pub use params::{Init, InitSpeed, OpenRoad, Schedule, TrafficLight, vehicles_for_density};
pub use ring::{Generators, Isa, Measurement, Ring, SEGMENT, StateError, View};
pub use rule::{Follower, RuleSet, Scheduled, Scheme, Vdr};
pub use run::{Accumulator, Averages, TimeAverages, run, run_from};

/// The random-number algorithm, as recorded in run metadata.
pub const RNG_ALGORITHM: &str =
    "xoshiro256++ x8 lanes per 16384-vehicle segment, SplitMix64-seeded, 32-bit draws";
