//! The standard error reported with the time averages must match the spread
//! of the averages over independent seeds, where std/sqrt(T) does not.

use tca_sim::{Averages, Config, Init, InitSpeed, Model, Schedule, run};

/// Normal conditions near the critical density: K = 1000, k = 0.14.
fn near_critical(seed: u64) -> Averages {
    let config = Config {
        model: Model::Vdr,
        cells: 1000,
        vehicles: 140,
        vmax: 5,
        p0: Schedule::constant(0.5),
        p: Schedule::constant(0.01),
        init: Init::Random,
        init_speed: InitSpeed::Zero,
        seed,
        extra: tca_sim::ExtraParams::default(),
    };
    let mut ring = config.build().unwrap();
    run(&mut ring, 1000, 4000, |_, _| true)
}

fn spread(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

fn rms(x: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = x.collect();
    (v.iter().map(|s| s * s).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn batch_means_error_matches_the_spread_over_seeds() {
    let runs: Vec<Averages> = (1..=24).map(near_critical).collect();
    for a in &runs {
        // 4000 steps end in 31 batches of 128 (the last 32 steps left out).
        assert_eq!((a.se_batches, a.se_batch_len), (31, 128));
        assert_eq!(
            a.se_method(),
            "batch means: 31 non-overlapping batches of 128 steps"
        );
    }
    let flows: Vec<f64> = runs.iter().map(|a| a.means.flow).collect();
    let speeds: Vec<f64> = runs.iter().map(|a| a.means.mean_speed).collect();
    let cases = [
        (
            "flow",
            spread(&flows),
            rms(runs.iter().map(|a| a.flow_se.unwrap())),
            rms(runs.iter().map(|a| a.means.flow_std / 4000f64.sqrt())),
        ),
        (
            "speed",
            spread(&speeds),
            rms(runs.iter().map(|a| a.mean_speed_se.unwrap())),
            rms(runs.iter().map(|a| a.means.mean_speed_std / 4000f64.sqrt())),
        ),
    ];
    for (name, spread, se, naive) in cases {
        // With 24 seeds the sample spread itself is uncertain by about 15 %;
        // the naive error is about ten times too small here.
        let ratio = se / spread;
        assert!(
            (0.6..1.6).contains(&ratio),
            "{name}: se {se} vs spread {spread} (ratio {ratio})"
        );
        let naive_ratio = naive / spread;
        assert!(
            !(0.6..1.6).contains(&naive_ratio),
            "{name}: the naive error {naive} should fail the same test (spread {spread})"
        );
    }
}

#[test]
fn a_stationary_series_has_zero_standard_error() {
    // Deterministic NaSch in free flow: every step moves N vmax cells.
    let config = Config {
        model: Model::Stca,
        p0: Schedule::constant(0.0),
        p: Schedule::constant(0.0),
        ..Config::normal_conditions()
    };
    let mut ring = config.build().unwrap();
    let a = run(&mut ring, 500, 1000, |_, _| true);
    assert_eq!((a.flow_se, a.mean_speed_se), (Some(0.0), Some(0.0)));
    // 1000 = 31 * 32 + 8: the open batch of 8 steps is left out.
    assert_eq!((a.se_batches, a.se_batch_len), (31, 32));
    let short = run(&mut ring, 0, 1, |_, _| true);
    assert_eq!((short.flow_se, short.mean_speed_se), (None, None));
    assert_eq!(
        short.se_method(),
        "batch means: fewer than 2 complete batches, no standard error"
    );
}
