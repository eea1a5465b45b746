//! Known results of the VDR family, from the paper and the literature.

mod common;

use tca_sim::{Averages, Config, Init, InitSpeed, Model, RuleSet, Schedule, run};

/// A VDR-family ring with vmax = 5 from a random start at rest.
fn ring(model: Model, cells: u64, vehicles: u64, (p0, p): (f64, f64), seed: u64) -> Config {
    // The paper's normal conditions are vmax = 5 from a random start at rest.
    Config {
        model,
        cells,
        vehicles,
        p0: Schedule::constant(p0),
        p: Schedule::constant(p),
        seed,
        ..Config::normal_conditions()
    }
}

fn average(config: Config, warmup: u64, steps: u64) -> Averages {
    let mut ring = config.build().unwrap();
    run(&mut ring, warmup, steps, |_, _| true)
}

#[test]
fn deterministic_nasch_flow_is_min_of_vmax_k_and_one_minus_k() {
    for n in [50, 100, 150, 166, 170, 200, 300, 500, 800] {
        let a = average(ring(Model::Stca, 1000, n, (0.0, 0.0), 3), 2000, 1000);
        common::assert_deterministic_flow(&a, n as f64 / 1000.0, "");
    }
}

#[test]
fn stca_free_flow_speed_is_vmax_minus_p() {
    // 20 vehicles on 10^4 cells barely interact; each speed is 5 or 4 with
    // probabilities 1 - p and p, so the statistical error of the mean over
    // 4 10^5 samples is sqrt(p (1 - p) / 4e5) = 7e-4.
    for (seed, p) in [(1, 0.25), (2, 0.5), (3, 0.1)] {
        let a = average(ring(Model::Stca, 10_000, 20, (p, p), seed), 100, 20_000);
        common::assert_near(a.means.mean_speed, 5.0 - p, 5e-3, &format!("p = {p}: v_s"));
    }
}

/// The paper's case p0 = 0, p = 1, vmax = 5, random start with zero speeds,
/// K = 1000, 1000 warm-up and 10^4 measured steps.
fn limiting_case(n: u64) -> Averages {
    average(ring(Model::Vdr, 1000, n, (0.0, 1.0), 7), 1000, 10_000)
}

/// Checks that the limiting case with each of `vehicles` runs at `speed`
/// within `tolerance`.
fn assert_limiting_speed(vehicles: &[u64], speed: f64, tolerance: f64) {
    for &n in vehicles {
        let a = limiting_case(n);
        common::assert_near(
            a.means.mean_speed,
            speed,
            tolerance,
            &format!("N = {n}: v_s"),
        );
    }
}

#[test]
fn limiting_case_region_i_runs_at_one_cell_per_second() {
    assert_limiting_speed(&[100, 200, 300, 333], 1.0, 1e-9);
}

#[test]
fn limiting_case_region_iii_runs_at_half_a_cell_per_second() {
    assert_limiting_speed(&[400, 450, 500, 600, 666], 0.5, 1e-6);
}

#[test]
fn limiting_case_transitions_sit_at_one_third_two_fifths_and_two_thirds() {
    // Region I ends at k = 1/3: one vehicle more and the speed drops.
    assert!(limiting_case(340).means.mean_speed < 0.99);
    // Region II, between 1/3 and 0.4: q = 1 - 2k, falling to 0.2 at k = 0.4.
    for n in [350, 380] {
        let k = n as f64 / 1000.0;
        let a = limiting_case(n);
        common::assert_near(a.means.flow, 1.0 - 2.0 * k, 1e-3, &format!("N = {n}: q"));
        assert!(a.means.mean_speed > 0.5 && a.means.mean_speed < 1.0);
    }
    // Region IV, beyond 2/3: the jammed branch q = 1 - k.
    for n in [680, 700, 800] {
        let k = n as f64 / 1000.0;
        let a = limiting_case(n);
        assert!(a.means.mean_speed < 0.5);
        common::assert_near(a.means.flow, 1.0 - k, 1e-3, &format!("N = {n}: q"));
    }
}

#[test]
fn homogeneous_start_runs_at_vmax_minus_one_in_the_limiting_case() {
    // The paper's "Effects of the initial conditions": a homogeneous start at
    // full speed settles at vmax - 1 = 4 cells/s at light density.
    let config = Config {
        model: Model::Vdr,
        cells: 1000,
        vehicles: 100,
        vmax: 5,
        p0: Schedule::constant(0.0),
        p: Schedule::constant(1.0),
        init: Init::Homogeneous,
        init_speed: InitSpeed::Max,
        seed: 1,
        extra: tca_sim::ExtraParams::default(),
    };
    let mut ring = config.build().unwrap();
    let a = run(&mut ring, 100, 1000, |_, _| true);
    assert_eq!(a.means.mean_speed, 4.0);
}

#[test]
fn measured_averages_skip_the_warm_up() {
    // A jam at rest has v_s = 0 at first; with no warm-up the early steps
    // pull the average down, with a long one they do not.
    let cold = average(ring(Model::Stca, 200, 20, (0.0, 0.0), 1), 0, 100);
    let warm = average(ring(Model::Stca, 200, 20, (0.0, 0.0), 1), 1000, 100);
    assert_eq!(warm.means.mean_speed, 5.0);
    assert!(cold.means.mean_speed < 5.0);
    assert_eq!(warm.means.steps, 100);
}

#[test]
fn a_ramp_of_p_changes_the_dynamics_over_the_run() {
    // p from 0 to 1 over the run (the paper's 580 s figure): at the end the
    // p0 = 0, p = 1 rules bound every moving vehicle's speed.
    let config = Config {
        model: Model::Vdr,
        cells: 300,
        vehicles: 50,
        vmax: 5,
        p0: Schedule::constant(0.0),
        p: Schedule::Ramp {
            from: 0.0,
            to: 1.0,
            start: 0,
            end: 580,
        },
        init: Init::Random,
        init_speed: InitSpeed::Zero,
        seed: 2,
        extra: tca_sim::ExtraParams::default(),
    };
    let mut ring = config.build().unwrap();
    let mut early = 0.0;
    let a = run(&mut ring, 0, 580, |ring, m| {
        if m.step == 100 {
            early = m.mean_speed();
            assert!((ring.rule().current_p() - 100.0 / 580.0).abs() < 1e-9);
        }
        true
    });
    assert_eq!(ring.rule().current_p(), 1.0);
    assert!(early > 3.0, "early v_s = {early}");
    assert!(ring.measure().mean_speed() <= 4.0);
    assert_eq!(a.means.steps, 580);
}
