//! The engine: a periodic ring of K cells with N one-cell vehicles, updated
//! under a [`RuleSet`] in the [`Scheme`] it names: in parallel
//! (synchronously, vectorised and threaded), sequentially or
//! random-sequentially.
//!
//! State is a structure of arrays, vehicles in ring order: `x[i]` (position,
//! `u32`) and `v[i]` (speed, `u8`), five bytes per vehicle. Gaps are derived
//! from consecutive positions and never stored. A vehicle may be several
//! cells long ([`Ring::set_length`]): its position is its front cell, it
//! covers the L - 1 cells behind it too, and its space gap is
//! `x[i + 1] - x[i] - L`. The ring is cut into fixed
//! segments of [`SEGMENT`] vehicles; each has its own random stream, so a
//! step gives the same result whether segments run on one thread or many.

use rand_core::RngCore;
use rayon::prelude::*;

use crate::params::{OpenRoad, TrafficLight};
use crate::rng::{DRAWS_PER_ROUND, LANES, LaneRng, SEQUENTIAL_STREAM, Scalar, Threshold, below};
use crate::rule::{Follower, RuleSet, Scheme};

/// Vehicles per segment. Fixed, because it decides which random draw each
/// vehicle receives; changing it changes every trajectory.
pub const SEGMENT: usize = 1 << 14;
/// Vehicles per block of the inner loop: one round of the lane generators.
const BLOCK: usize = DRAWS_PER_ROUND;

/// A configuration the engine cannot start from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Positions and speeds of different lengths.
    #[error("{positions} positions but {speeds} speeds")]
    Length {
        /// Number of positions.
        positions: usize,
        /// Number of speeds.
        speeds: usize,
    },
    /// A position not in `0..K`.
    #[error("vehicle {index} at cell {x}, outside the ring of {cells} cells")]
    OutOfRing {
        /// Vehicle index.
        index: usize,
        /// Its position.
        x: u32,
        /// Ring size K.
        cells: u32,
    },
    /// Positions not in ring order (shared cell, or more than one wrap).
    #[error("vehicle {index} at cell {x} does not lie ahead of vehicle {prev} at cell {prev_x}")]
    Order {
        /// Vehicle index.
        index: usize,
        /// Its position.
        x: u32,
        /// The vehicle before it.
        prev: usize,
        /// That vehicle's position.
        prev_x: u32,
    },
    /// Per-vehicle state bits of a different count than the vehicles, or
    /// any for a rule that keeps none.
    #[error("{states} per-vehicle states for {vehicles} vehicles (the rule keeps {kept})")]
    States {
        /// Number of states given.
        states: usize,
        /// Number of vehicles.
        vehicles: usize,
        /// How many the rule keeps: the vehicle count, or 0.
        kept: usize,
    },
    /// Two vehicles closer than the vehicle length (they would overlap).
    #[error(
        "vehicle {index} at cell {x} overlaps vehicle {prev} at cell {prev_x} (vehicles are {length} cells long)"
    )]
    Overlap {
        /// Vehicle index.
        index: usize,
        /// Its position.
        x: u32,
        /// The vehicle behind it.
        prev: usize,
        /// That vehicle's position.
        prev_x: u32,
        /// The vehicle length L in cells.
        length: u32,
    },
    /// A vehicle length of 0, or vehicles that do not fit on the ring.
    #[error("vehicles of {length} cells: {vehicles} of them do not fit in {cells} cells")]
    VehicleLength {
        /// The vehicle length L.
        length: u32,
        /// Vehicle count N.
        vehicles: usize,
        /// Ring size K.
        cells: u32,
    },
    /// A speed above vmax.
    #[error("vehicle {index} has speed {v} above vmax = {vmax}")]
    Speed {
        /// Vehicle index.
        index: usize,
        /// Its speed.
        v: u8,
        /// The rule's maximum speed.
        vmax: u32,
    },
    /// A ring of zero cells or beyond the engine's limit.
    #[error("a ring must have between 1 and {max} cells, got {0}", max = crate::params::MAX_CELLS)]
    Cells(u64),
    /// Restored generators that do not fit the configuration: fewer
    /// segment streams than its segments (or, on a ring, more), or a
    /// generator in the all-zero state xoshiro never reaches.
    #[error("{streams} random streams do not fit {vehicles} vehicles (or a stream is all zero)")]
    Generators {
        /// Streams given.
        streams: usize,
        /// Vehicles of the configuration.
        vehicles: usize,
    },
    /// An open-road configuration that wraps, or whose identities do not
    /// fit (`next_id` below N).
    #[error(
        "not an open-road configuration: positions must increase without wrapping and next_id ({next_id}) be at least N ({vehicles})"
    )]
    Road {
        /// The identity of the next entrant given.
        next_id: u64,
        /// Vehicles of the configuration.
        vehicles: usize,
    },
}

/// The random state of a ring that its configuration does not show: with
/// the configuration of the same step (positions, speeds and, on an open
/// road, the next identity), all [`Ring::restore`] needs to continue a run
/// exactly. Everything else a step uses (p and p0 of a ramp, the light's
/// phase, whether the exit is open) follows from the step number and the
/// sequential stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Generators {
    /// The state of each segment's stream, in segment order
    /// ([`LaneRng::state`]). On an open road streams are only ever added,
    /// so there may be more than the current N needs.
    pub streams: Vec<[[u64; LANES]; 4]>,
    /// The state of the sequential stream ([`Scalar::state`]): the draws of
    /// the sequential schemes and of an open road's boundary.
    pub sequential: [u64; 4],
}

/// Which instruction set the inner loop is compiled for. The portable path
/// always exists; the others are chosen at run time when the CPU has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Baseline code for the build target.
    Portable,
    /// x86-64 with AVX2.
    Avx2,
    /// x86-64 with AVX-512 (F, BW, VL).
    Avx512,
}

impl Isa {
    /// The best instruction set this CPU supports.
    pub fn detect() -> Self {
        Self::available()
            .into_iter()
            .last()
            .unwrap_or(Self::Portable)
    }

    /// Every instruction set this CPU supports, from plainest to best.
    pub fn available() -> Vec<Self> {
        #[allow(unused_mut)]
        let mut isas = vec![Self::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                isas.push(Self::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512vl")
            {
                isas.push(Self::Avx512);
            }
        }
        isas
    }

    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2 => "avx2",
            Self::Avx512 => "avx512",
        }
    }
}

/// The global measurements of one step (the whole ring at one instant).
///
/// Under the random-sequential scheme a vehicle may move several times in a
/// step or not at all, so [`Ring::step`] reports there the cells moved during
/// the step as `sum_speed` and the vehicles that did not move as `stopped`:
/// the flow is then the true flux. [`Ring::measure`] always sums the stored
/// speeds.
///
/// On an open road a step's measurements cover the vehicles on the road at
/// its end: those that left are in [`Ring::exited`] instead, and an entrant
/// counts as stopped.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Step number t (0 is the initial configuration).
    pub step: u64,
    /// Vehicle count N.
    pub vehicles: u64,
    /// Ring size K.
    pub cells: u64,
    /// Sum of all speeds.
    pub sum_speed: u64,
    /// Vehicles with v = 0.
    pub stopped: u64,
}

impl Measurement {
    /// Global density k = N / K.
    pub fn density(&self) -> f64 {
        self.vehicles as f64 / self.cells as f64
    }

    /// Space-mean speed v_s = sum(v) / N in cells/step (0 on an empty ring).
    pub fn mean_speed(&self) -> f64 {
        if self.vehicles == 0 {
            0.0
        } else {
            self.sum_speed as f64 / self.vehicles as f64
        }
    }

    /// Flow q = k v_s = sum(v) / K in vehicles/step.
    pub fn flow(&self) -> f64 {
        self.sum_speed as f64 / self.cells as f64
    }
}

/// A borrowed view of the configuration at one step.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Ring size K.
    pub cells: u32,
    /// Step number t of this configuration.
    pub step: u64,
    /// Positions in ring order (strictly increasing).
    pub positions: &'a [u32],
    /// Speeds v(t), the distance each vehicle moved to get here.
    pub speeds: &'a [u8],
    /// Vehicle length L in cells: a vehicle covers its position and the
    /// L - 1 cells behind it.
    pub length: u32,
    /// Per-vehicle state bits in ring order for a rule whose state is part
    /// of the configuration ([`RuleSet::STATEFUL`]: the brake lights of the
    /// brake-light model); empty for every other rule.
    pub states: &'a [u8],
}

impl View<'_> {
    /// Space gap g_s of vehicle `i`: empty cells up to its leader's rear
    /// (K - L when it is alone).
    pub fn gap(&self, i: usize) -> u32 {
        let next = self.positions[(i + 1) % self.positions.len()];
        gap(self.positions[i], next, self.cells, self.length)
    }

    /// Space gaps of every vehicle, in ring order.
    pub fn gaps(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.positions.len()).map(|i| self.gap(i))
    }
}

/// Empty cells between a vehicle with its front at `x` and the rear of its
/// leader (of `len` cells) with its front at `next`; `next == x` means the
/// vehicle is alone. `next` may lie beyond the ring's last cell (an
/// unwrapped position); then `next > x` and no wrap is added. Branch-free so
/// it vectorises.
#[inline(always)]
fn gap(x: u32, next: u32, cells: u32, len: u32) -> u32 {
    let d = next.wrapping_sub(x).wrapping_sub(len);
    if next > x { d } else { d.wrapping_add(cells) }
}

/// The simulation: state, rule set and random streams.
#[derive(Clone, Debug)]
pub struct Ring<R: RuleSet> {
    cells: u32,
    x: Vec<u32>,
    v: Vec<u8>,
    rule: R,
    t: u64,
    seed: u64,
    rngs: Vec<LaneRng>,
    heads: Vec<u32>,
    parallel: bool,
    isa: Isa,
    /// The one stream of the sequential schemes, which cannot be split.
    seq_rng: Scalar,
    /// Positions at the start of a random-sequential step (empty otherwise).
    before: Vec<u32>,
    /// Entry and exit probabilities (alpha, beta) of an open road; `None` on
    /// a ring.
    open: Option<(Threshold, Threshold)>,
    /// Stable identities of the vehicles on an open road (empty on a ring,
    /// where vehicle i is always vehicle i).
    ids: Vec<u64>,
    /// Identity of the next vehicle to enter.
    next_id: u64,
    /// Speeds of the vehicles that drove off the end in the latest step
    /// (open road only; at most one under the parallel scheme).
    exits: Vec<u8>,
    /// Identities of those vehicles, in the same order.
    exit_ids: Vec<u64>,
    /// Where the front vehicle's leader is taken to be in this step (open
    /// road, parallel scheme): the end of the road, or beyond reach when the
    /// exit is open.
    front_leader: u32,
    /// Whether the exit is open in this step (open road only).
    exit_open: bool,
    /// The traffic light, if any.
    light: Option<TrafficLight>,
    /// The light's cell while it is red in this step.
    red_at: Option<u32>,
    /// Vehicle length L in cells (1 unless [`Ring::set_length`] says).
    len: u32,
    /// Per-vehicle state bits of a rule that looks at its leader
    /// ([`RuleSet::LEADER`]; empty otherwise), in ring order.
    state: Vec<u8>,
    /// New speeds and states of such a rule's step, before anyone moves
    /// (scratch, kept to avoid allocating per step).
    next: (Vec<u8>, Vec<u8>),
    /// Sends every vehicle of a leader rule's step through [`follower`],
    /// for the tests that hold the plain vehicles' path to it.
    #[cfg(test)]
    general_only: bool,
}

impl<R: RuleSet> Ring<R> {
    /// A ring of `cells` cells with vehicles at `positions` (ring order:
    /// strictly increasing, or increasing with one wrap past the last cell
    /// as in a running ring) and speeds `speeds` (their `v(t - 1)`), at
    /// step 0. Random streams derive from `seed`.
    pub fn new(
        cells: u64,
        positions: Vec<u32>,
        speeds: Vec<u8>,
        rule: R,
        seed: u64,
    ) -> Result<Self, StateError> {
        if cells == 0 || cells > crate::params::MAX_CELLS {
            return Err(StateError::Cells(cells));
        }
        let cells = cells as u32;
        if positions.len() != speeds.len() {
            return Err(StateError::Length {
                positions: positions.len(),
                speeds: speeds.len(),
            });
        }
        let mut wrapped = 0;
        for (i, &x) in positions.iter().enumerate() {
            if x >= cells {
                return Err(StateError::OutOfRing { index: i, x, cells });
            }
            // Ring order: increasing, with at most one wrap past cell K - 1
            // (where a running ring's vehicle 0 has passed the end), and the
            // last vehicle then behind the first.
            let wraps = i > 0 && x < positions[i - 1];
            if wraps {
                wrapped += 1;
            }
            if i > 0 && (x == positions[i - 1] || wrapped > 1 || (wraps && x >= positions[0])) {
                return Err(StateError::Order {
                    index: i,
                    x,
                    prev: i - 1,
                    prev_x: positions[i - 1],
                });
            }
        }
        for (i, &v) in speeds.iter().enumerate() {
            if u32::from(v) > rule.vmax() {
                return Err(StateError::Speed {
                    index: i,
                    v,
                    vmax: rule.vmax(),
                });
            }
        }
        let segments = positions.len().div_ceil(SEGMENT);
        let before = if R::SCHEME == Scheme::RandomSequential {
            vec![0; positions.len()]
        } else {
            Vec::new()
        };
        Ok(Self {
            seq_rng: Scalar::new(seed, SEQUENTIAL_STREAM),
            before,
            open: None,
            ids: Vec::new(),
            next_id: 0,
            exits: Vec::new(),
            exit_ids: Vec::new(),
            front_leader: 0,
            exit_open: false,
            light: None,
            red_at: None,
            len: 1,
            state: if R::LEADER {
                vec![0; positions.len()]
            } else {
                Vec::new()
            },
            next: (Vec::new(), Vec::new()),
            #[cfg(test)]
            general_only: false,
            cells,
            x: positions,
            v: speeds,
            rule,
            t: 0,
            seed,
            rngs: (0..segments as u64)
                .map(|s| LaneRng::new(seed, s))
                .collect(),
            heads: vec![0; segments],
            parallel: false,
            isa: Isa::detect(),
        })
    }

    /// Turns the ring into an open road of the same K cells, before the first
    /// step: vehicles no longer wrap around; each step the exit is open with
    /// probability `road.beta` (the front vehicle may drive off the end,
    /// otherwise the end of the road stops it), and after the move a vehicle
    /// enters cell 0 at speed 0 with probability `road.alpha` if that cell is
    /// free. Vehicles get identities `N - 1 - i` (the front vehicle is 0);
    /// entrants take the next ones, so vehicle i always has identity
    /// [`Ring::next_id`]` - 1 - i`.
    ///
    /// Every [`Scheme`] has the same boundary: the exit draw comes first in
    /// the step and holds for all of it, the entry draw comes last. Under the
    /// parallel scheme only the front vehicle can leave in a step. Under the
    /// sequential one the sweep starts at the front vehicle (a road has no
    /// cycle to cut, so no largest-gap rule is needed) and each vehicle sees
    /// its leader's new position even when that lies past the end: several
    /// vehicles may leave in one step, none overtaking another. Under the
    /// random-sequential one a step is as many sub-steps as vehicles at its
    /// start, each picking one of those uniformly; a vehicle that left is
    /// gone at once, its later picks are idle sub-steps, and whoever becomes
    /// the front vehicle may leave too while the exit is open.
    ///
    /// Always `Some`: the `Option` is kept for callers written when only the
    /// parallel scheme had open roads.
    pub fn set_open(&mut self, road: OpenRoad) -> Option<()> {
        self.open = Some((Threshold::new(road.alpha), Threshold::new(road.beta)));
        // Identities count in order of entry, taking the vehicles already on
        // the road to have entered front first: then the vehicles present
        // always carry next_id - 1 - i, whatever has entered or left.
        self.ids = (0..self.x.len() as u64).rev().collect();
        self.next_id = self.x.len() as u64;
        Some(())
    }

    /// Makes every vehicle `length` cells long, before the first step: a
    /// vehicle's position is its front cell and it covers the `length - 1`
    /// cells behind it (on an open road, an entrant's rear may still lie
    /// before cell 0, and a vehicle is on the road while its front is). The
    /// space gap becomes `x[i + 1] - x[i] - length`, every rule sees that
    /// gap, and an entrant needs the first vehicle's rear past cell 0. A
    /// red light stays a point: the vehicle behind it may bring its front
    /// up to the cell before the light. Refused if two vehicles would
    /// overlap or do not fit; length 1 is the one-cell engine unchanged.
    pub fn set_length(&mut self, length: u32) -> Result<(), StateError> {
        let n = self.x.len();
        if length == 0 || (n as u64).saturating_mul(u64::from(length)) > u64::from(self.cells) {
            return Err(StateError::VehicleLength {
                length,
                vehicles: n,
                cells: self.cells,
            });
        }
        for i in 0..n {
            let j = (i + 1) % n;
            let open_front = self.open.is_some() && j == 0;
            if n > 1 && !open_front {
                let d = gap(self.x[i], self.x[j], self.cells, 1);
                if d + 1 < length {
                    return Err(StateError::Overlap {
                        index: j,
                        x: self.x[j],
                        prev: i,
                        prev_x: self.x[i],
                        length,
                    });
                }
            }
        }
        self.len = length;
        Ok(())
    }

    /// Vehicle length L in cells.
    pub fn length(&self) -> u32 {
        self.len
    }

    /// Per-vehicle state bits in ring order (the brake lights of the
    /// brake-light model) of a rule that reads its leader
    /// ([`RuleSet::LEADER`]); empty for every other rule.
    pub fn states(&self) -> &[u8] {
        &self.state
    }

    /// Sets the per-vehicle state bits ([`Ring::states`]) of a restored
    /// ring to those recorded with its configuration (the brake lights),
    /// after [`Ring::restore`]: one per vehicle for a rule that keeps them
    /// ([`RuleSet::LEADER`]), none for any other.
    pub fn restore_states(&mut self, states: Vec<u8>) -> Result<(), StateError> {
        if states.len() != self.state.len() {
            return Err(StateError::States {
                states: states.len(),
                vehicles: self.x.len(),
                kept: self.state.len(),
            });
        }
        self.state = states;
        Ok(())
    }

    /// Puts a traffic light at `light.cell`: while red, no vehicle enters
    /// that cell (a vehicle already in it may leave).
    pub fn set_light(&mut self, light: TrafficLight) {
        self.light = Some(light);
    }

    /// Whether the road is open (see [`Ring::set_open`]).
    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// Stable identities of the vehicles, in road order, on an open road;
    /// `None` on a ring, where vehicle i is always vehicle i.
    pub fn ids(&self) -> Option<&[u64]> {
        self.open.is_some().then_some(&self.ids[..])
    }

    /// Each vehicle's identity and position, in road order, on an open
    /// road; `None` on a ring (see [`Ring::ids`]). What a check that
    /// follows vehicles across steps keeps of a step.
    pub fn id_positions(&self) -> Option<impl Iterator<Item = (u64, u32)> + '_> {
        let ids = self.ids()?;
        Some(ids.iter().copied().zip(self.x.iter().copied()))
    }

    /// Speeds of the vehicles that drove off the end of an open road in the
    /// latest step, in the order they left, the front vehicle first (they are
    /// no longer among [`Ring::view`]'s vehicles); empty on a ring. At most
    /// one under the parallel scheme, possibly several under the sequential
    /// ones (see [`Ring::set_open`]). Under the random-sequential scheme the
    /// speed is that of the hop that took the vehicle off the road, as stored
    /// speeds are there, not the cells it moved in the whole step.
    pub fn exited(&self) -> &[u8] {
        &self.exits
    }

    /// Identities of the vehicles of [`Ring::exited`], in the same order
    /// ([`Ring::ids`] held them before the step); empty on a ring, and
    /// after [`Ring::restore`] until the next step.
    pub fn exited_ids(&self) -> &[u64] {
        &self.exit_ids
    }

    /// Identity the next vehicle to enter an open road will get (on a ring,
    /// N).
    pub fn next_id(&self) -> u64 {
        if self.open.is_some() {
            self.next_id
        } else {
            self.x.len() as u64
        }
    }

    /// The random state a checkpoint saves (see [`Generators`]). O(streams),
    /// a few hundred bytes per 16384 vehicles.
    pub fn generators(&self) -> Generators {
        Generators {
            streams: self.rngs.iter().map(LaneRng::state).collect(),
            sequential: self.seq_rng.state(),
        }
    }

    /// The states of the segment streams, in segment order (what
    /// [`Generators::streams`] holds), without collecting them.
    pub fn stream_states(&self) -> impl ExactSizeIterator<Item = [[u64; LANES]; 4]> + '_ {
        self.rngs.iter().map(LaneRng::state)
    }

    /// The state of the sequential stream ([`Generators::sequential`]).
    pub fn sequential_state(&self) -> [u64; 4] {
        self.seq_rng.state()
    }

    /// Moves this ring (built from the run's configuration, with its rule,
    /// seed, road and light) to step `step` of the same run: the recorded
    /// configuration of that step (`positions`, `speeds`; on an open road
    /// `next_id` and the speeds `exited` in that step) and the generators
    /// saved then. Stepping on gives exactly the steps the run gave.
    pub fn restore(
        &mut self,
        step: u64,
        (positions, speeds): (Vec<u32>, Vec<u8>),
        (next_id, exited): (u64, Vec<u8>),
        generators: &Generators,
    ) -> Result<(), StateError> {
        let n = positions.len();
        let open = self.open.is_some();
        if open && (positions.windows(2).any(|w| w[0] >= w[1]) || next_id < n as u64) {
            return Err(StateError::Road {
                next_id,
                vehicles: n,
            });
        }
        // The checks of a new ring (lengths, cells, order, speeds), and that
        // vehicles of this ring's length do not overlap.
        let mut checked = Ring::new(
            u64::from(self.cells),
            positions,
            speeds,
            self.rule.clone(),
            self.seed,
        )?;
        checked.open = self.open;
        checked.set_length(self.len)?;
        let needed = n.div_ceil(SEGMENT);
        let fits = if open {
            generators.streams.len() >= needed
        } else {
            generators.streams.len() == needed
        };
        let bad = || StateError::Generators {
            streams: generators.streams.len(),
            vehicles: n,
        };
        let rngs = generators
            .streams
            .iter()
            .map(|&s| LaneRng::from_state(s))
            .collect::<Option<Vec<_>>>()
            .filter(|_| fits)
            .ok_or_else(bad)?;
        self.seq_rng = Scalar::from_state(generators.sequential).ok_or_else(bad)?;
        self.heads = vec![0; rngs.len()];
        self.rngs = rngs;
        self.x = checked.x;
        self.v = checked.v;
        self.before = checked.before;
        self.state = checked.state;
        self.t = step;
        if open {
            self.next_id = next_id;
            self.ids = (0..n as u64).map(|i| next_id - 1 - i).collect();
            self.exits = exited;
            self.exit_ids.clear();
        }
        if step > 0 {
            // The probabilities in force at `step`, as stepping there left them.
            self.rule.prepare(step);
        }
        Ok(())
    }

    /// Exchanges this ring's vehicles (positions, speeds and, for a rule
    /// that reads its leader, state bits) with the buffers given, for a
    /// multi-lane road's lane-change sub-step, which hands in the lane's
    /// new configuration in ring order and gets the old one back to reuse.
    /// Nothing is checked or allocated here: the caller builds a valid
    /// configuration. A lane that grew past a segment boundary gets the
    /// next segment's stream of this ring's seed; streams are never
    /// dropped when it shrinks (as on an open road), so a segment's draws
    /// continue where they stopped when the lane grows again.
    pub(crate) fn swap_vehicles(
        &mut self,
        x: &mut Vec<u32>,
        v: &mut Vec<u8>,
        state: &mut Vec<u8>,
        ids: &mut Vec<u64>,
    ) {
        std::mem::swap(&mut self.x, x);
        std::mem::swap(&mut self.v, v);
        if R::LEADER {
            std::mem::swap(&mut self.state, state);
        }
        if self.open.is_some() {
            std::mem::swap(&mut self.ids, ids);
        }
        self.vehicles_changed();
    }

    /// The per-vehicle arrays (positions, speeds, state bits, identities;
    /// the last two empty where the rule keeps no state or the road is a
    /// ring) for a multi-lane road's lane-change sub-step to rebuild in
    /// place, in ring order, as [`Ring::swap_vehicles`] hands them in; then
    /// [`Ring::vehicles_changed`].
    pub(crate) fn vehicles_mut(
        &mut self,
    ) -> (&mut Vec<u32>, &mut Vec<u8>, &mut Vec<u8>, &mut Vec<u64>) {
        (&mut self.x, &mut self.v, &mut self.state, &mut self.ids)
    }

    /// After the vehicles were replaced: streams for every segment.
    pub(crate) fn vehicles_changed(&mut self) {
        let segments = self.x.len().div_ceil(SEGMENT);
        while self.rngs.len() < segments {
            let s = self.rngs.len() as u64;
            self.rngs.push(LaneRng::new(self.seed, s));
            self.heads.push(0);
        }
    }

    /// Adds `base` to the identity of every vehicle of an open road and of
    /// every later entrant (before the first step): a multi-lane road
    /// numbers each road lane's vehicles in its own range, so identities
    /// stay unique when vehicles change lanes. Nothing on a ring.
    pub(crate) fn offset_ids(&mut self, base: u64) {
        if self.open.is_some() {
            for id in &mut self.ids {
                *id += base;
            }
            self.next_id += base;
        }
    }

    /// Puts back the identities of an open road lane of a multi-lane road
    /// after [`Ring::restore`] (which numbers them down from the next
    /// identity, as on a single lane): one per vehicle, none twice (a road
    /// lane holds identities of every road lane's range). `None`
    /// otherwise, or on a ring.
    pub(crate) fn set_ids(&mut self, ids: Vec<u64>) -> Option<()> {
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        let fits = self.open.is_some()
            && ids.len() == self.x.len()
            && sorted.windows(2).all(|w| w[0] < w[1]);
        fits.then(|| self.ids = ids)
    }

    /// Puts back streams saved by [`Ring::generators`] for a lane of a
    /// multi-lane road, whose lane may hold fewer vehicles now than its
    /// streams once served (see [`Ring::swap_vehicles`]); the checks of
    /// [`Ring::restore`] on the configuration are the caller's.
    pub(crate) fn set_streams(&mut self, generators: &Generators) -> Option<()> {
        if generators.streams.len() < self.x.len().div_ceil(SEGMENT) {
            return None;
        }
        let rngs = generators
            .streams
            .iter()
            .map(|&s| LaneRng::from_state(s))
            .collect::<Option<Vec<_>>>()?;
        self.seq_rng = Scalar::from_state(generators.sequential)?;
        self.heads = vec![0; rngs.len()];
        self.rngs = rngs;
        Some(())
    }

    /// Updates segments on the current rayon pool when `on` (same results,
    /// other speed).
    pub fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
    }

    /// Forces an instruction set; `None` if this CPU lacks it.
    pub fn set_isa(&mut self, isa: Isa) -> Option<()> {
        Isa::available().contains(&isa).then(|| self.isa = isa)
    }

    /// The instruction set in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The rule set (with the parameters of the latest step).
    pub fn rule(&self) -> &R {
        &self.rule
    }

    /// Steps done so far.
    pub fn step_count(&self) -> u64 {
        self.t
    }

    /// Vehicle count N.
    pub fn vehicles(&self) -> usize {
        self.x.len()
    }

    /// Ring size K.
    pub fn cells(&self) -> u32 {
        self.cells
    }

    /// The current configuration.
    pub fn view(&self) -> View<'_> {
        View {
            cells: self.cells,
            step: self.t,
            positions: &self.x,
            speeds: &self.v,
            length: self.len,
            states: if R::STATEFUL { &self.state } else { &[] },
        }
    }

    /// Measurements of the current configuration (O(N); [`Ring::step`]
    /// returns them for free).
    pub fn measure(&self) -> Measurement {
        Measurement {
            step: self.t,
            vehicles: self.x.len() as u64,
            cells: u64::from(self.cells),
            sum_speed: self.v.iter().map(|&v| u64::from(v)).sum(),
            stopped: self.v.iter().filter(|&&v| v == 0).count() as u64,
        }
    }

    /// One update of every vehicle in the rule set's [`Scheme`]; returns the
    /// measurements of the new configuration.
    pub fn step(&mut self) -> Measurement {
        self.t += 1;
        self.rule.prepare(self.t);
        self.red_at = self.light.filter(|l| l.is_red(self.t)).map(|l| l.cell);
        let mut front_before = None;
        self.exits.clear();
        self.exit_ids.clear();
        if let Some((_, beta)) = self.open {
            // The exit draw comes first in the step, the entry draw last.
            let exit_open = beta.hit(self.seq_rng.next_u64() as u32) == 1;
            self.exit_open = exit_open;
            if let Some(&last) = self.x.last() {
                front_before = Some(last);
                // A leader L cells long whose rear is just past the end, or
                // beyond reach: the front vehicle's gap is K - 1 - x or the cap.
                self.front_leader = if exit_open {
                    last + self.rule.gap_cap() + self.len
                } else {
                    self.cells - 1 + self.len
                };
            }
        }
        let (mut sum_speed, mut stopped) = match R::SCHEME {
            Scheme::Parallel => self.step_parallel(),
            Scheme::Sequential => self.step_sequential(),
            Scheme::RandomSequential => self.step_random_sequential(),
        };
        if let Some((alpha, _)) = self.open {
            // Under the parallel scheme only the front vehicle can pass the
            // end (the kernel wrapped its position; its speed tells how far
            // it went). The sequential schemes removed their leavers already.
            if R::SCHEME == Scheme::Parallel
                && let (Some(before), Some(&v)) = (front_before, self.v.last())
                && u64::from(before) + u64::from(v) >= u64::from(self.cells)
            {
                let v = self.v.pop().expect("a front vehicle");
                self.x.pop();
                self.exit_ids.extend(self.ids.pop());
                self.state.pop();
                self.exits.push(v);
                sum_speed -= u64::from(v);
            }
            let enters = alpha.hit(self.seq_rng.next_u64() as u32) == 1;
            // The entrant's front takes cell 0: the first vehicle's rear must
            // lie beyond it (for one-cell vehicles, cell 0 must be free).
            if enters && self.x.first().is_none_or(|&x0| x0 >= self.len) {
                self.x.insert(0, 0);
                self.v.insert(0, 0);
                if R::LEADER {
                    self.state.insert(0, 0);
                }
                self.ids.insert(0, self.next_id);
                self.next_id += 1;
                stopped += 1;
                let segments = self.x.len().div_ceil(SEGMENT);
                while self.rngs.len() < segments {
                    let s = self.rngs.len() as u64;
                    self.rngs.push(LaneRng::new(self.seed, s));
                    self.heads.push(0);
                }
            }
        }
        Measurement {
            step: self.t,
            vehicles: self.x.len() as u64,
            cells: u64::from(self.cells),
            sum_speed,
            stopped,
        }
    }

    /// The synchronous update (rules R1-R4 for VDR), segment by segment.
    fn step_parallel(&mut self) -> (u64, u64) {
        if R::LEADER {
            return self.step_leader();
        }
        let n = self.x.len();
        let (mut sum_speed, mut stopped) = (0, 0);
        if n > 0 {
            // Each segment's last vehicle needs its leader's old position,
            // which another segment may already have moved.
            let segments = n.div_ceil(SEGMENT);
            for (h, chunk) in self.heads.iter_mut().zip(self.x.chunks(SEGMENT)) {
                *h = chunk[0];
            }
            if self.open.is_some() {
                // heads[0] is read only as the last segment's leader.
                self.heads[0] = self.front_leader;
            }
            // While the light is red, the vehicle just upstream of it sees
            // the light's cell as its leader's; no other vehicle can reach it.
            let stop = match self.red_at {
                Some(c) => self.upstream_of(c),
                None => usize::MAX,
            };
            // What that vehicle is told its leader is: a leader placed so that
            // its gap is the smaller of the light's and the real leader's (a
            // long leader may still cover the light's cell). For one-cell
            // vehicles the light is never the farther, and this leader gives
            // exactly the gap of one at the light's cell.
            let red = self.red_at.filter(|_| stop != usize::MAX).map(|c| {
                let here = self.x[stop];
                let lead = if stop + 1 < n {
                    self.x[stop + 1]
                } else if self.open.is_some() {
                    self.front_leader
                } else {
                    self.x[0]
                };
                let to_light = gap(here, c, self.cells, 1);
                if to_light < gap(here, lead, self.cells, self.len) {
                    here + to_light + self.len
                } else {
                    lead
                }
            });
            let heads = &self.heads[..segments];
            let road = Road {
                rule: &self.rule,
                cells: self.cells,
                len: self.len,
            };
            let isa = self.isa;
            let work = |(s, ((x, v), rng)): SegmentJob<'_>| {
                let x_after = heads[(s + 1) % segments];
                let seg = Segment {
                    road,
                    x,
                    v,
                    x_after,
                    rng,
                };
                match red {
                    Some(at) if stop / SEGMENT == s => {
                        segment_with_stop(isa, seg, (stop % SEGMENT, at))
                    }
                    _ => segment(isa, seg),
                }
            };
            // The same chain of segments, by rayon's iterators or the plain ones.
            macro_rules! jobs {
                ($chunks:ident, $iter:ident) => {
                    self.x
                        .$chunks(SEGMENT)
                        .zip(self.v.$chunks(SEGMENT))
                        .zip(self.rngs[..segments].$iter())
                        .enumerate()
                        .map(work)
                };
            }
            let add = |a: (u64, u64), b: (u64, u64)| (a.0 + b.0, a.1 + b.1);
            (sum_speed, stopped) = if self.parallel && segments > 1 {
                jobs!(par_chunks_mut, par_iter_mut).reduce(|| (0, 0), add)
            } else {
                jobs!(chunks_mut, iter_mut).fold((0, 0), add)
            };
        }
        (sum_speed, stopped)
    }

    /// The synchronous update of a rule that looks at its leader
    /// ([`RuleSet::LEADER`]): every new speed and state from the old
    /// configuration, then every move. Its draws are those the kernel
    /// would hand out (one round of the segment's stream per block of
    /// [`BLOCK`] vehicles, made as the kernel makes them on each
    /// instruction set, every way giving the portable round's draws), and
    /// its arithmetic is exact integer arithmetic, so the trajectory
    /// depends on neither threads nor instruction set. The speeds, the
    /// costly part, go segment by segment on the rayon pool when parallel;
    /// within a segment the vehicles that see a plain leader go block by
    /// block in one pass (see [`follow_plain`]), the few others (the
    /// light's, the road's end, a lone vehicle) by [`follower`].
    fn step_leader(&mut self) -> (u64, u64) {
        const {
            assert!(
                !R::LEADER || R::DRAWS == 1,
                "a leader-reading rule takes one draw"
            )
        };
        let n = self.x.len();
        if n == 0 {
            return (0, 0);
        }
        // While the light is red, the vehicle just upstream of it may see
        // the light's cell as a standing leader.
        let stop = match self.red_at {
            Some(c) => self.upstream_of(c),
            None => usize::MAX,
        };
        // Taken out for the loop, which reads the rest of the ring.
        let mut rngs = std::mem::take(&mut self.rngs);
        let (mut speeds, mut states) = std::mem::take(&mut self.next);
        speeds.resize(n, 0);
        states.resize(n, 0);
        // Every new speed and state from the old configuration, segment by
        // segment, each from its own stream: the segments may go side by
        // side, and the draws stay those of one thread.
        let (ring, isa): (&Self, Isa) = (self, self.isa);
        let each = |job: LeaderJob<'_>| decide(isa, ring, stop, job);
        let segments = n.div_ceil(SEGMENT);
        if self.parallel && segments > 1 {
            speeds
                .par_chunks_mut(SEGMENT)
                .zip(states.par_chunks_mut(SEGMENT))
                .zip(rngs[..segments].par_iter_mut())
                .enumerate()
                .for_each(each);
        } else {
            speeds
                .chunks_mut(SEGMENT)
                .zip(states.chunks_mut(SEGMENT))
                .zip(rngs[..segments].iter_mut())
                .enumerate()
                .for_each(each);
        }
        self.rngs = rngs;
        // The new speeds and states replace the old, which become the
        // scratch of the next step.
        std::mem::swap(&mut self.v, &mut speeds);
        std::mem::swap(&mut self.state, &mut states);
        self.next = (speeds, states);
        let (isa, cells) = (self.isa, self.cells);
        self.x
            .chunks_mut(SEGMENT)
            .zip(self.v.chunks(SEGMENT))
            .map(|(x, v)| advance(isa, x, v, cells))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// Gap of vehicle `i` in the current (possibly partly updated) state,
    /// capped for the rule. On an open road the front vehicle's gap runs to
    /// the end of the road, or is beyond reach while the exit is open; a
    /// leader already past the end (sequential sweep) still counts at its
    /// new position; a red light behind a vehicle does not concern it.
    #[inline(always)]
    fn capped_gap(&self, i: usize) -> u32 {
        let (x, cap) = (self.x[i], self.rule.gap_cap());
        let open = self.open.is_some();
        let mut g = if i + 1 < self.x.len() {
            gap(x, self.x[i + 1], self.cells, self.len)
        } else if !open {
            gap(x, self.x[0], self.cells, self.len)
        } else if self.exit_open {
            cap
        } else {
            self.cells - 1 - x
        };
        if let Some(c) = self.red_at
            && c != x
            && (!open || c > x)
        {
            g = g.min(gap(x, c, self.cells, 1));
        }
        g.min(cap)
    }

    /// The vehicle whose next cell-crossing would be into cell `c`: the
    /// last one strictly before `c` in driving order. On an open road with
    /// every vehicle at or past `c`, none (`usize::MAX`).
    fn upstream_of(&self, c: u32) -> usize {
        let (x, n) = (&self.x, self.x.len());
        if n == 0 {
            return usize::MAX;
        }
        // Positions increase along the ring with at most one wrap: find it,
        // then search the rotated order.
        let r = x.partition_point(|&p| p >= x[0]) % n;
        let (mut lo, mut hi) = (0, n);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if x[(r + mid) % n] < c {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        if lo == 0 && self.open.is_some() {
            return usize::MAX;
        }
        (r + lo + n - 1) % n
    }

    /// New speed and move of vehicle `i` from the current state, with one
    /// draw `xi`; returns the new speed. On an open road a vehicle that
    /// passes the end keeps its position beyond it, for the caller to remove.
    #[inline(always)]
    fn update_one(&mut self, i: usize, xi: u32) -> u32 {
        let g = self.capped_gap(i);
        let vn = self.rule.next_speed(u32::from(self.v[i]), g, xi);
        let moved = self.x[i] + vn;
        self.x[i] = if moved >= self.cells && self.open.is_none() {
            moved - self.cells
        } else {
            moved
        };
        self.v[i] = vn as u8;
        vn
    }

    /// One draw for a sequential update, if the rule wants one: the low 32
    /// bits of the next output of the sequential stream.
    #[inline(always)]
    fn sequential_draw(&mut self) -> u32 {
        if R::DRAWS > 0 {
            self.seq_rng.next_u64() as u32
        } else {
            0
        }
    }

    /// The sequential update: upstream from the vehicle with the largest gap.
    /// That vehicle sees its leader's old position (the leader comes last);
    /// every other one sees its leader's new position. On an open road the
    /// sweep starts at the front vehicle, whose leader is the road's end or
    /// the open exit; the vehicles that passed the end are removed after the
    /// sweep, so that their followers saw them where they went.
    fn step_sequential(&mut self) -> (u64, u64) {
        let n = self.x.len();
        if n == 0 {
            return (0, 0);
        }
        let (mut first, mut largest) = (n - 1, 0);
        if self.open.is_none() {
            for i in 0..n {
                let next = if i + 1 < n { self.x[i + 1] } else { self.x[0] };
                let g = gap(self.x[i], next, self.cells, self.len);
                if i == 0 || g > largest {
                    (first, largest) = (i, g);
                }
            }
        }
        let (mut sum, mut stopped) = (0u64, 0u64);
        let mut i = first;
        for _ in 0..n {
            let xi = self.sequential_draw();
            let vn = self.update_one(i, xi);
            sum += u64::from(vn);
            stopped += u64::from(vn == 0);
            i = if i == 0 { n - 1 } else { i - 1 };
        }
        // Leavers are the vehicles beyond the end, front first; each moved
        // at least one cell, so none was counted as stopped.
        while self.x.last().is_some_and(|&x| x >= self.cells) {
            self.x.pop();
            self.exit_ids.extend(self.ids.pop());
            let v = self.v.pop().expect("one speed per position");
            self.exits.push(v);
            sum -= u64::from(v);
        }
        (sum, stopped)
    }

    /// The random-sequential update: N sub-steps, each on a vehicle drawn
    /// uniformly (Lemire's method on the sequential stream), then its draw.
    /// Returns the cells moved and the vehicles that never moved, over the
    /// vehicles still on the road at the end of the step.
    ///
    /// On an open road N is the count at the start of the step and each
    /// sub-step picks one of those N vehicles, so a vehicle on the road is
    /// picked with probability 1/N at every sub-step, once per step on
    /// average as on a ring, whether or not others leave. Only the front
    /// vehicle can pass the end; it is removed at once, and since leavers
    /// are always the highest indices, a later pick of one is an index past
    /// the vehicles left and an idle sub-step. Picking among the vehicles
    /// left instead would speed up everyone else in a step where one leaves.
    fn step_random_sequential(&mut self) -> (u64, u64) {
        let n = self.x.len();
        if n == 0 {
            return (0, 0);
        }
        self.before.clear();
        self.before.extend_from_slice(&self.x);
        let mut sum = 0u64;
        for _ in 0..n {
            let i = below(&mut self.seq_rng, n as u64) as usize;
            if i >= self.x.len() {
                continue;
            }
            let xi = self.sequential_draw();
            let vn = self.update_one(i, xi);
            sum += u64::from(vn);
            if self.x[i] >= self.cells {
                // The sum covers the vehicles on the road at the end of the
                // step, so every cell this one moved in it leaves the sum;
                // its exit records the speed of the hop that took it off, a
                // stored speed like any other (at most vmax, 1 for TASEP).
                sum -= u64::from(self.x[i] - self.before[i]);
                self.x.pop();
                self.v.pop();
                self.exit_ids.extend(self.ids.pop());
                self.exits.push(vn as u8);
            }
        }
        // A vehicle cannot come back to its cell within a step: it would
        // have to pass its leader.
        let stopped = self
            .x
            .iter()
            .zip(&self.before)
            .filter(|(a, b)| a == b)
            .count() as u64;
        (sum, stopped)
    }
}

/// Where the plain vehicles of the block `base..end` of a leader rule's
/// step end: those before it neither are the light's vehicle `stop` nor
/// follow it, and neither are the last vehicle of the ring or road nor
/// follow it, so [`follower`] would see the next vehicle as leader and the
/// one after it as the leader's leader, without a light or a road's end.
/// The vehicles left are always the block's last (`stop` ends its part of
/// the segment, the last vehicle the ring) and go by [`follower`].
#[inline(always)]
fn plain_end(base: usize, end: usize, n: usize, stop: usize) -> usize {
    let mut plain = end;
    for e in [stop.wrapping_sub(1), stop, n.wrapping_sub(2), n - 1] {
        if (base..plain).contains(&e) {
            plain = e;
        }
    }
    plain
}

/// One segment's new speeds and states in a leader rule's step (see
/// [`Ring::step_leader`]), with the instruction set `isa`: the draws and
/// results are the same on every one.
fn decide<R: RuleSet>(isa: Isa, ring: &Ring<R>, stop: usize, job: LeaderJob<'_>) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Ring::set_isa` and `Isa::detect` only select instruction
        // sets the running CPU reports.
        Isa::Avx512 => unsafe { simd::decide_avx512(ring, stop, job) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Isa::Avx2 => unsafe { simd::decide_avx2(ring, stop, job) },
        _ => decide_segment::<R, SSE2_ROUND>(ring, stop, job),
    }
}

/// Moves the vehicles at `x` (at most a segment) by their new speeds `v`
/// with the instruction set `isa`; returns the sum of the speeds and the
/// number of vehicles that stand.
fn advance(isa: Isa, x: &mut [u32], v: &[u8], cells: u32) -> (u64, u64) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Ring::set_isa` and `Isa::detect` only select instruction
        // sets the running CPU reports.
        Isa::Avx512 => unsafe { simd::advance_avx512(x, v, cells) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Isa::Avx2 => unsafe { simd::advance_avx2(x, v, cells) },
        _ => advance_body(x, v, cells),
    }
}

/// The body of [`advance`], compiled once per instruction set. As the
/// kernel, totals go per lane of a block and are reduced once: a segment
/// has at most SEGMENT / BLOCK blocks of speeds <= 255, far below
/// u32::MAX.
#[inline(always)]
fn advance_body(x: &mut [u32], v: &[u8], cells: u32) -> (u64, u64) {
    debug_assert!(x.len() <= SEGMENT && v.len() == x.len());
    let mut lane_sum = [0u32; BLOCK];
    let mut lane_stopped = [0u32; BLOCK];
    // As the kernel: past the last cell wraps, also on an open road, where
    // the step then removes the front vehicle.
    let one = |x: &mut u32, vn: u32| {
        let moved = *x + vn;
        *x = if moved >= cells { moved - cells } else { moved };
    };
    let mut xs = x.chunks_exact_mut(BLOCK);
    let mut vs = v.chunks_exact(BLOCK);
    for (xs, vs) in (&mut xs).zip(&mut vs) {
        for j in 0..BLOCK {
            let vn = u32::from(vs[j]);
            one(&mut xs[j], vn);
            lane_sum[j] += vn;
            lane_stopped[j] += u32::from(vn == 0);
        }
    }
    for (x, &vn) in xs.into_remainder().iter_mut().zip(vs.remainder()) {
        let vn = u32::from(vn);
        one(x, vn);
        lane_sum[0] += vn;
        lane_stopped[0] += u32::from(vn == 0);
    }
    let sum = lane_sum.iter().map(|&s| u64::from(s)).sum();
    let stopped = lane_stopped.iter().map(|&s| u64::from(s)).sum();
    (sum, stopped)
}

/// The body of [`decide`], compiled once per instruction set: segment
/// `s`'s new speeds and states from the old configuration, block by block,
/// one round of its stream `rng` per block, made as `ROUND` says (see
/// [`round`]). The plain vehicles of a block (see [`plain_end`]) go by
/// [`follow_plain`], the rest by [`follower`].
#[inline(always)]
fn decide_segment<R: RuleSet, const ROUND: u8>(
    ring: &Ring<R>,
    stop: usize,
    (s, ((speeds, states), rng)): LeaderJob<'_>,
) {
    let n = ring.x.len();
    let lo = s * SEGMENT;
    let hi = lo + speeds.len();
    // As the kernel, a segment with the light's vehicle is cut after it,
    // and the second part starts a fresh round of draws.
    let cut = if (lo..hi).contains(&stop) {
        stop + 1
    } else {
        hi
    };
    for (from, to) in [(lo, cut), (cut, hi)] {
        for base in (from..to).step_by(BLOCK) {
            let xi = round::<ROUND>(rng);
            let end = (base + BLOCK).min(to);
            let plain = plain_end(base, end, n, stop);
            #[cfg(test)]
            let plain = if ring.general_only { base } else { plain };
            follow_plain(
                ring,
                base,
                &xi,
                &mut speeds[base - lo..plain - lo],
                &mut states[base - lo..plain - lo],
            );
            for i in plain..end {
                let me = follower(ring, i, stop);
                let (vn, st) = ring.rule.follow(me, xi[i - base]);
                speeds[i - lo] = vn as u8;
                states[i - lo] = st;
            }
        }
    }
}

/// The new speeds and states of the plain vehicles `base..base +
/// speeds.len()` (see [`plain_end`]) with the block's draws `xi`, as
/// [`follower`] and [`RuleSet::follow`] give them, in one pass: each gap
/// is computed once, as the vehicle's own and then as its follower's
/// `leader_g`, and no vehicle asks after the light or the road's end.
#[inline(always)]
fn follow_plain<R: RuleSet>(
    ring: &Ring<R>,
    base: usize,
    xi: &[u32; BLOCK],
    speeds: &mut [u8],
    states: &mut [u8],
) {
    let m = speeds.len();
    if m == 0 {
        return;
    }
    let (rule, cells, len, cap) = (&ring.rule, ring.cells, ring.len, ring.rule.gap_cap());
    // The plain vehicles, their leaders and the last leader's leader.
    let x = &ring.x[base..base + m + 2];
    let v = &ring.v[base..base + m + 1];
    let state = &ring.state[base..base + m + 1];
    // Vehicle j of the block, its leader j + 1, their gaps, its draw.
    let one = |v: [u8; 2], state: [u8; 2], g: [u32; 2], xi: u32| {
        let me = Follower {
            v: u32::from(v[0]),
            g: g[0],
            state: state[0],
            leader_v: u32::from(v[1]),
            leader_g: g[1],
            leader_state: state[1],
        };
        rule.follow(me, xi)
    };
    if m == BLOCK {
        // A whole block: loops of fixed length over arrays, no bounds to
        // check, which the compiler turns into vector code.
        let x: &[u32; BLOCK + 2] = x.try_into().unwrap();
        let v: &[u8; BLOCK + 1] = v.try_into().unwrap();
        let state: &[u8; BLOCK + 1] = state.try_into().unwrap();
        let speeds: &mut [u8; BLOCK] = speeds.try_into().unwrap();
        let states: &mut [u8; BLOCK] = states.try_into().unwrap();
        let mut g = [0u32; BLOCK + 1];
        for (j, g) in g.iter_mut().enumerate() {
            *g = gap(x[j], x[j + 1], cells, len).min(cap);
        }
        for j in 0..BLOCK {
            let pair = |a: &[u8; BLOCK + 1]| [a[j], a[j + 1]];
            let (vn, st) = one(pair(v), pair(state), [g[j], g[j + 1]], xi[j]);
            speeds[j] = vn as u8;
            states[j] = st;
        }
        return;
    }
    let mut g = gap(x[0], x[1], cells, len).min(cap);
    for j in 0..m {
        let leader_g = gap(x[j + 1], x[j + 2], cells, len).min(cap);
        let (vn, st) = one(
            [v[j], v[j + 1]],
            [state[j], state[j + 1]],
            [g, leader_g],
            xi[j],
        );
        speeds[j] = vn as u8;
        states[j] = st;
        g = leader_g;
    }
}

/// What vehicle `i` of `ring` sees before a parallel step of a rule that
/// looks at its leader: its own speed, gap and state, and its leader's
/// ([`Follower`]). The leader of the last vehicle is vehicle 0 on a ring
/// and the road's end or the open exit on an open road; vehicle `stop`
/// sees the red light instead of its leader where the light is nearer.
#[inline(always)]
fn follower<R: RuleSet>(ring: &Ring<R>, i: usize, stop: usize) -> Follower {
    let (n, cap) = (ring.x.len(), ring.rule.gap_cap());
    let vehicle_gap = |j: usize| -> (u32, Option<usize>) {
        let x = ring.x[j];
        if j + 1 < n {
            (gap(x, ring.x[j + 1], ring.cells, ring.len), Some(j + 1))
        } else if ring.open.is_none() {
            (gap(x, ring.x[0], ring.cells, ring.len), Some(0))
        } else {
            (gap(x, ring.front_leader, ring.cells, ring.len), None)
        }
    };
    // The gap j sees and the vehicle it sees, if it is one.
    let sees = |j: usize| -> (u32, Option<usize>) {
        let (g, lead) = vehicle_gap(j);
        match ring.red_at {
            Some(c) if j == stop => {
                let to_light = gap(ring.x[j], c, ring.cells, 1);
                if to_light < g {
                    (to_light, None)
                } else {
                    (g, lead)
                }
            }
            _ => (g, lead),
        }
    };
    let (g, lead) = sees(i);
    let mut me = Follower {
        v: u32::from(ring.v[i]),
        g: g.min(cap),
        state: ring.state[i],
        ..Follower::default()
    };
    if let Some(l) = lead {
        me.leader_v = u32::from(ring.v[l]);
        // Alone on a ring, the leader's gap and state are its own: read
        // as 0 (see `Follower`).
        if l != i {
            let mut leader_g = sees(l).0;
            // On an open road the front vehicle's room ends at the road's
            // end even past an open exit, so a follower that anticipates
            // its move never passes the end with it (the step removes only
            // the front vehicle).
            if ring.open.is_some() && l + 1 == n {
                leader_g = leader_g.min(ring.cells - 1 - ring.x[l]);
            }
            me.leader_g = leader_g.min(cap);
            me.leader_state = ring.state[l];
        }
    }
    me
}

/// A segment's index, positions, speeds and random stream.
type SegmentJob<'a> = (usize, ((&'a mut [u32], &'a mut [u8]), &'a mut LaneRng));

/// What the leader rules' step hands each segment: its index, its new
/// speeds and states to fill, and its stream.
type LeaderJob<'a> = (usize, ((&'a mut [u8], &'a mut [u8]), &'a mut LaneRng));

/// What every segment of a ring's step shares: the rule set, K and L.
struct Road<'r, R> {
    rule: &'r R,
    cells: u32,
    len: u32,
}

// Not derived: a derive would ask `R: Copy` of the rule set.
impl<R> Clone for Road<'_, R> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<R> Copy for Road<'_, R> {}

/// One segment's road, vehicles, stream and `x_after`, the old position
/// of the vehicle ahead of its last.
struct Segment<'a, R> {
    road: Road<'a, R>,
    x: &'a mut [u32],
    v: &'a mut [u8],
    x_after: u32,
    rng: &'a mut LaneRng,
}

/// Updates one segment with the chosen instruction set.
fn segment<R: RuleSet>(isa: Isa, seg: Segment<'_, R>) -> (u64, u64) {
    let Segment {
        road,
        x,
        v,
        x_after,
        rng,
    } = seg;
    let Road { rule, cells, len } = road;
    // One-cell vehicles get a kernel of their own with L the constant 1:
    // the loop they have always run, not one subtracting a register.
    match (isa, len == 1) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Ring::set_isa` and `Isa::detect` only select instruction
        // sets the running CPU reports.
        (Isa::Avx512, true) => unsafe {
            simd::avx512::<R, false>(rule, cells, 1, x, v, x_after, rng)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx512, false) => unsafe {
            simd::avx512::<R, true>(rule, cells, len, x, v, x_after, rng)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, true) => unsafe { simd::avx2::<R, false>(rule, cells, 1, x, v, x_after, rng) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, false) => unsafe {
            simd::avx2::<R, true>(rule, cells, len, x, v, x_after, rng)
        },
        (_, true) => kernel::<R, SSE2_ROUND, false>(Road { len: 1, ..road }, x, v, x_after, rng),
        (_, false) => kernel::<R, SSE2_ROUND, true>(road, x, v, x_after, rng),
    }
}

/// Updates one segment in which vehicle `stop` sees a leader at `at` (one
/// standing for a red light) instead of its own: the segment is cut after
/// that vehicle, so the kernel
/// itself never tests for a light. The second part starts a fresh round of
/// draws, which changes the draws only while a light is red.
fn segment_with_stop<R: RuleSet>(
    isa: Isa,
    seg: Segment<'_, R>,
    (stop, at): (usize, u32),
) -> (u64, u64) {
    let Segment {
        road,
        x,
        v,
        x_after,
        rng,
    } = seg;
    let (x1, x2) = x.split_at_mut(stop + 1);
    let (v1, v2) = v.split_at_mut(stop + 1);
    let first = Segment {
        road,
        x: x1,
        v: v1,
        x_after: at,
        rng: &mut *rng,
    };
    let a = segment(isa, first);
    if x2.is_empty() {
        return a;
    }
    let second = Segment {
        road,
        x: x2,
        v: v2,
        x_after,
        rng,
    };
    let b = segment(isa, second);
    (a.0 + b.0, a.1 + b.1)
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use super::*;

    /// A [`kernel`] compiled for the instruction sets `$features`, drawing
    /// by `$round`.
    macro_rules! compiled_kernel {
        ($name:ident, $features:literal, $round:ident) => {
            #[target_feature(enable = $features)]
            pub(super) fn $name<R: RuleSet, const LONG: bool>(
                rule: &R,
                cells: u32,
                len: u32,
                x: &mut [u32],
                v: &mut [u8],
                x_after: u32,
                rng: &mut LaneRng,
            ) -> (u64, u64) {
                kernel::<R, $round, LONG>(Road { rule, cells, len }, x, v, x_after, rng)
            }
        };
    }

    compiled_kernel!(avx2, "avx2", AVX2_ROUND);
    compiled_kernel!(avx512, "avx2,avx512f,avx512bw,avx512vl", PLAIN_ROUND);

    /// A [`decide_segment`] compiled for the instruction sets `$features`.
    macro_rules! compiled_decide {
        ($name:ident, $features:literal, $round:ident) => {
            #[target_feature(enable = $features)]
            pub(super) fn $name<R: RuleSet>(ring: &Ring<R>, stop: usize, job: LeaderJob<'_>) {
                decide_segment::<R, $round>(ring, stop, job)
            }
        };
    }

    compiled_decide!(decide_avx2, "avx2", AVX2_ROUND);
    compiled_decide!(decide_avx512, "avx2,avx512f,avx512bw,avx512vl", PLAIN_ROUND);

    /// An [`advance_body`] compiled for the instruction sets `$features`.
    macro_rules! compiled_advance {
        ($name:ident, $features:literal) => {
            #[target_feature(enable = $features)]
            pub(super) fn $name(x: &mut [u32], v: &[u8], cells: u32) -> (u64, u64) {
                advance_body(x, v, cells)
            }
        };
    }

    compiled_advance!(advance_avx2, "avx2");
    compiled_advance!(advance_avx512, "avx2,avx512f,avx512bw,avx512vl");
}

/// The inner loop over one segment: gaps from the old positions, new speeds
/// (R1-R3 via the rule set), then movement (R4), block by block.
/// Returns the sum of new speeds and the number of stopped vehicles.
/// `ROUND` picks how the draws are made (see [`round`]); `LONG` whether
/// vehicles are longer than one cell (`len` is used only then).
#[inline(always)]
fn kernel<R: RuleSet, const ROUND: u8, const LONG: bool>(
    Road { rule, cells, len }: Road<'_, R>,
    x: &mut [u32],
    v: &mut [u8],
    x_after: u32,
    rng: &mut LaneRng,
) -> (u64, u64) {
    // Without LONG the length is the constant 1, folded into the gap.
    let len = if LONG { len } else { 1 };
    let n = x.len();
    let cap = rule.gap_cap();
    // Per-lane totals, reduced once per segment: a horizontal sum per block
    // would cost as much as the update itself. A segment has at most
    // SEGMENT / BLOCK blocks of speeds <= 255, far below u32::MAX.
    let mut lane_sum = [0u32; BLOCK];
    let mut lane_stopped = [0u32; BLOCK];
    let blocks = n / BLOCK;
    for b in 0..blocks {
        let base = b * BLOCK;
        let (xi, xi2) = draws::<R, ROUND>(rng);
        // The leaders' old positions: one unaligned load, except in the
        // segment's last block, whose last leader lies in the next segment.
        let mut lead = [x_after; BLOCK];
        if base + BLOCK < n {
            lead.copy_from_slice(&x[base + 1..base + 1 + BLOCK]);
        } else {
            lead[..BLOCK - 1].copy_from_slice(&x[base + 1..base + BLOCK]);
        }

        let xs: &mut [u32; BLOCK] = (&mut x[base..base + BLOCK]).try_into().unwrap();
        let vs: &mut [u8; BLOCK] = (&mut v[base..base + BLOCK]).try_into().unwrap();
        for j in 0..BLOCK {
            let g = gap(xs[j], lead[j], cells, len).min(cap);
            let vn = speed(rule, u32::from(vs[j]), g, xi[j], xi2[j]);
            let moved = xs[j] + vn;
            xs[j] = if moved >= cells { moved - cells } else { moved };
            vs[j] = vn as u8;
            lane_sum[j] += vn;
            lane_stopped[j] += u32::from(vn == 0);
        }
    }
    let mut sum: u64 = lane_sum.iter().map(|&s| u64::from(s)).sum();
    let mut stopped: u64 = lane_stopped.iter().map(|&s| u64::from(s)).sum();
    let base = blocks * BLOCK;
    if base < n {
        let (xi, xi2) = draws::<R, ROUND>(rng);
        for j in base..n {
            let next = if j + 1 < n { x[j + 1] } else { x_after };
            let g = gap(x[j], next, cells, len).min(cap);
            let vn = speed(rule, u32::from(v[j]), g, xi[j - base], xi2[j - base]);
            let moved = x[j] + vn;
            x[j] = if moved >= cells { moved - cells } else { moved };
            v[j] = vn as u8;
            sum += u64::from(vn);
            stopped += u64::from(vn == 0);
        }
    }
    (sum, stopped)
}

/// The draws of one block: as many rounds of the lane generators as the rule
/// wants draws per vehicle, so vehicle `j` of a block gets draw `j` of the
/// first round and, for two-draw rules, draw `j` of the second. `R::DRAWS`
/// is a constant, so the unused rounds compile away.
#[inline(always)]
fn draws<R: RuleSet, const ROUND: u8>(rng: &mut LaneRng) -> ([u32; BLOCK], [u32; BLOCK]) {
    let xi = if R::DRAWS >= 1 {
        round::<ROUND>(rng)
    } else {
        [0; BLOCK]
    };
    let xi2 = if R::DRAWS >= 2 {
        round::<ROUND>(rng)
    } else {
        [0; BLOCK]
    };
    (xi, xi2)
}

/// [`round`] as the portable loop, left to the compiler: with AVX-512 it
/// vectorises the rotations itself.
const PLAIN_ROUND: u8 = 0;
/// [`round`] in SSE2 registers: the portable build on x86-64.
const SSE2_ROUND: u8 = 1;
/// [`round`] in AVX2 registers: only inside the AVX2 build of the kernel.
const AVX2_ROUND: u8 = 2;

/// One round of the lane generators, made as `ROUND` says: without a
/// vector rotation (SSE2, AVX2) the compiler would run the lanes one by one
/// in general registers, so those builds use the explicit versions. All
/// give the same draws.
#[inline(always)]
fn round<const ROUND: u8>(rng: &mut LaneRng) -> [u32; BLOCK] {
    #[cfg(target_arch = "x86_64")]
    match ROUND {
        // SAFETY: AVX2_ROUND is used only by `simd::avx2` and
        // `simd::decide_avx2`, which run only where `Isa::available` found
        // AVX2.
        AVX2_ROUND => return unsafe { rng.round_avx2() },
        SSE2_ROUND => return rng.round_sse2(),
        _ => {}
    }
    rng.round()
}

/// The rule's new speed with as many draws as it declared.
#[inline(always)]
fn speed<R: RuleSet>(rule: &R, v: u32, g: u32, xi: u32, xi2: u32) -> u32 {
    if R::DRAWS >= 2 {
        rule.next_speed2(v, g, xi, xi2)
    } else {
        rule.next_speed(v, g, xi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::family::{BrakeLight, Kkw};
    use crate::params::Schedule;

    /// Steps `ring` and a copy that sends every vehicle through
    /// [`follower`] side by side, asserting that they never part: the
    /// plain vehicles' own path gives exactly the general path's step.
    /// Returns whether any state bit was ever set.
    fn steps_as_the_general_path<R: RuleSet>(mut ring: Ring<R>, steps: u64, what: &str) -> bool {
        let mut general = ring.clone();
        general.general_only = true;
        let mut lit = false;
        for t in 1..=steps {
            assert_eq!(ring.step(), general.step(), "{what}: step {t}");
            assert_eq!(ring.x, general.x, "{what}: positions of step {t}");
            assert_eq!(ring.v, general.v, "{what}: speeds of step {t}");
            assert_eq!(ring.state, general.state, "{what}: states of step {t}");
            lit |= ring.state.iter().any(|&s| s != 0);
        }
        assert_eq!(ring.generators(), general.generators(), "{what}");
        lit
    }

    /// Rings and open roads of the leader rules, of one cell and long
    /// vehicles, with `n` vehicles close enough to brake, and red lights
    /// that put the light's vehicle at the start of a segment, inside a
    /// block, at the front and (on a ring) at the end; on every
    /// instruction set. Returns whether any state bit was ever set.
    fn leader_cases<R: RuleSet>(rule: R, name: &str, n: usize, steps: u64) -> bool {
        let mut lit = false;
        for len in [1u32, 5] {
            // Gaps from 0 to 22 and speeds from 0 to 20 in no order: some
            // vehicles stand, some brake, some leaders' gaps and speeds
            // exceed the brake-light model's security gap.
            let gaps = (0..n as u32).map(|i| i * 7919 % 23);
            let x: Vec<u32> = gaps
                .scan(0, |front, g| {
                    let x = *front;
                    *front += len + g;
                    Some(x)
                })
                .collect();
            let v: Vec<u8> = (0..n).map(|i| (i * 13 % 21) as u8).collect();
            let cells = u64::from(x[n - 1] + len) + 60;
            let at = |i: usize| x[i.min(n - 1)] + 1;
            let lights = [
                None,
                Some(at(SEGMENT)),
                Some(at(100)),
                Some(at(n - 1)),
                Some(x[0]),
            ];
            for open in [false, true] {
                for light in lights {
                    let mut ring = Ring::new(cells, x.clone(), v.clone(), rule.clone(), 7).unwrap();
                    if open {
                        ring.set_open(OpenRoad {
                            alpha: 0.7,
                            beta: 0.5,
                        });
                    }
                    ring.set_length(len).unwrap();
                    if let Some(cell) = light {
                        ring.set_light(TrafficLight {
                            cell,
                            green: 2,
                            red: 9,
                        });
                    }
                    for isa in Isa::available() {
                        ring.set_isa(isa);
                        let what =
                            format!("{name} n {n} L {len} open {open} light {light:?} {isa:?}");
                        lit |= steps_as_the_general_path(ring.clone(), steps, &what);
                    }
                }
            }
        }
        lit
    }

    #[test]
    fn leader_rules_step_their_plain_vehicles_as_the_general_path() {
        let kkw = Kkw::new(60, Schedule::constant(0.425), Schedule::constant(0.04));
        // A security gap of 2, so that the leader's gap matters often.
        let brake_light = BrakeLight::new(20, 6, 2, (0.94, 0.5, 0.1));
        // Over a segment with a ragged last block, and rings of one, two,
        // three and a block and one vehicles.
        for (n, steps) in [
            (SEGMENT + 37, 12),
            (1, 30),
            (2, 30),
            (3, 30),
            (BLOCK + 1, 30),
        ] {
            leader_cases(kkw.clone(), "kkw", n, steps);
            let lit = leader_cases(brake_light.clone(), "brake-light", n, steps);
            assert!(lit || n < BLOCK, "some brake light lit among {n} vehicles");
        }
    }
}
