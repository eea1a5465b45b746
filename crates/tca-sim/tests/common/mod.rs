//! Checks shared by the simulator's tests.

#![allow(dead_code)]

use proptest::prelude::*;
use tca_sim::{Averages, Config, ExtraParams, Init, InitSpeed, Model, Schedule};

/// 0, 1 or anything between: rules break, if anywhere, at the edges.
pub fn probability() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1.0), 0.0f64..=1.0]
}

prop_compose! {
    /// A VDR ring of fewer than `max_cells` cells with any fill, vmax (small
    /// or the largest), p0 and p, initial condition and seed, for property
    /// tests to give their own model and parameters.
    pub fn ring(max_cells: u64)(
        cells in 1u64..max_cells,
        fill in 0.0f64..=1.0,
        vmax in prop_oneof![1u32..=8, Just(255u32)],
        p0 in probability(),
        p in probability(),
        init in prop_oneof![Just(Init::Homogeneous), Just(Init::Jam), Just(Init::Random)],
        init_speed in prop_oneof![Just(InitSpeed::Zero), Just(InitSpeed::Max), Just(InitSpeed::Random)],
        seed in any::<u64>(),
    ) -> Config {
        Config {
            model: Model::Vdr,
            cells,
            vehicles: (fill * cells as f64).round() as u64,
            vmax,
            p0: Schedule::constant(p0),
            p: Schedule::constant(p),
            init,
            init_speed,
            seed,
            extra: ExtraParams::default(),
        }
    }
}

/// Checks that a deterministic ring (no random braking, vmax = 5) at
/// density `k` settled into the exact fundamental diagram
/// q = min(5k, 1 - k) and stays there: every step has the same flow.
/// `case` names the parameters in a failure.
pub fn assert_deterministic_flow(a: &Averages, k: f64, case: &str) {
    let expected = (5.0 * k).min(1.0 - k);
    assert_near(a.means.flow, expected, 1e-9, &format!("{case}k = {k}: q"));
    assert!(
        a.means.flow_std < 1e-9,
        "{case}k = {k}: the steady state is stationary"
    );
}

/// Checks that the count of each outcome in `seen` lies in its range: the
/// sampling tolerance of a test of probabilities.
pub fn assert_counts_within(seen: &[u32], ranges: &[std::ops::Range<u32>]) {
    assert_eq!(seen.len(), ranges.len());
    for (count, range) in seen.iter().zip(ranges) {
        assert!(range.contains(count), "{seen:?}: {count} not in {range:?}");
    }
}

/// Checks that `got` lies within `tolerance` of `want`. `what` names the
/// case and the quantity in a failure, e.g. "N = 30: q".
#[track_caller]
pub fn assert_near(got: f64, want: f64, tolerance: f64, what: &str) {
    assert!(
        (got - want).abs() < tolerance,
        "{what} = {got} vs {want} (tolerance {tolerance})"
    );
}
