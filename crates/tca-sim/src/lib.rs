//! Traffic cellular automata on a ring, exact and fast.
//!
//! `tca-sim` is the pure simulation layer of tca: no files, no formats, no
//! command line. It implements the velocity dependent randomization TCA
//! (VDR-TCA) of Maerivoet & De Moor and the members of its family that come
//! out of the same rules through parameters: STCA (Nagel-Schreckenberg,
//! `p0 = p`), deterministic NaSch (`p = p0 = 0`), Rule 184 (`vmax = 1`) and
//! the cruise-control variants.
//!
//! * [`Ring`] is the engine: state as a structure of arrays, a synchronous
//!   update, a borrowed [`View`] and per-step [`Measurement`]s.
//! * [`RuleSet`] is the boundary a model implements; [`Vdr`] is the VDR family.
//! * [`Config`] gathers everything that fixes a trajectory (model, K, N, vmax,
//!   p0, p and their [`Schedule`]s, initial condition, seed) and builds a ring.
//! * [`run()`] does W warm-up and T measured steps and returns [`Averages`].
//!
//! Runs are reproducible bit for bit: see [`rng`] for the generators and the
//! resolution of the probability comparison.

pub mod init;
pub mod model;
pub mod params;
pub mod ring;
pub mod rng;
pub mod rule;
pub mod run;

pub use model::{Config, Model};
pub use params::{Init, InitSpeed, ParamError, Schedule, vehicles_for_density};
pub use ring::{Isa, Measurement, Ring, SEGMENT, StateError, View};
pub use rule::{RuleSet, Vdr};
pub use run::{Accumulator, Averages, run};

/// The random-number algorithm, as recorded in run metadata.
pub const RNG_ALGORITHM: &str =
    "xoshiro256++ x8 lanes per 16384-vehicle segment, SplitMix64-seeded, 32-bit draws";
