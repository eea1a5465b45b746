//! Checks shared by the simulator's tests.

#![allow(dead_code)]

use tca_sim::Averages;

/// Checks that a deterministic ring (no random braking, vmax = 5) at
/// density `k` settled into the exact fundamental diagram
/// q = min(5k, 1 - k) and stays there: every step has the same flow.
pub fn assert_deterministic_flow(a: &Averages, k: f64) {
    let expected = (5.0 * k).min(1.0 - k);
    assert!(
        (a.flow - expected).abs() < 1e-9,
        "k = {k}: q = {} vs {expected}",
        a.flow
    );
    assert!(a.flow_std < 1e-9, "k = {k}: the steady state is stationary");
}
