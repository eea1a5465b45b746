//! Invariants of every parallel-update rule of the VDR family, checked by
//! property testing over random parameters and seeds.

mod common;

use proptest::prelude::*;
use tca_sim::{Config, Init, InitSpeed, Isa, Model, Ring, Schedule, Vdr};

fn model() -> impl Strategy<Value = Model> {
    prop_oneof![
        Just(Model::Vdr),
        Just(Model::Stca),
        Just(Model::StcaCc),
        Just(Model::VdrCc)
    ]
}

prop_compose! {
    fn config()(ring in common::ring(400), model in model()) -> Config {
        Config { model, ..ring }
    }
}

/// Checks one step from `before` to the ring's current state.
fn check_step(ring: &Ring<Vdr>, before_x: &[u32], before_gaps: &[u32], vmax: u32) {
    let view = ring.view();
    let k = u64::from(view.cells);
    // N is conserved.
    assert_eq!(view.positions.len(), before_x.len());
    if view.positions.is_empty() {
        return;
    }
    // The gaps plus the vehicles fill the ring exactly once: no two vehicles
    // share a cell and the cyclic order is unchanged.
    let total: u64 = view.gaps().map(|g| u64::from(g) + 1).sum();
    assert_eq!(total, k, "vehicles overlap or overtook");
    for (i, &x) in view.positions.iter().enumerate() {
        assert!(u64::from(x) < k);
        let v = u32::from(view.speeds[i]);
        assert!(v <= vmax, "speed {v} above vmax {vmax}");
        // R4 moved each vehicle by exactly its new speed, never past its gap.
        let moved = ((u64::from(x) + k - u64::from(before_x[i])) % k) as u32;
        assert_eq!(moved, v);
        assert!(
            v <= before_gaps[i],
            "vehicle {i} moved {v} with gap {}",
            before_gaps[i]
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn rules_keep_every_invariant(config in config(), steps in 1usize..60) {
        let mut ring = config.build().unwrap();
        for _ in 0..steps {
            let before_x = ring.view().positions.to_vec();
            let before_gaps: Vec<u32> = ring.view().gaps().collect();
            let m = ring.step();
            check_step(&ring, &before_x, &before_gaps, config.vmax);
            prop_assert_eq!(m, ring.measure());
        }
    }

    #[test]
    fn same_seed_same_trajectory(config in config()) {
        let mut a = config.build().unwrap();
        let mut b = config.build().unwrap();
        for _ in 0..30 {
            a.step();
            b.step();
        }
        prop_assert_eq!(a.view().positions, b.view().positions);
        prop_assert_eq!(a.view().speeds, b.view().speeds);
    }
}

/// A ring of several segments, with a ragged last block.
fn big() -> Config {
    Config {
        model: Model::Vdr,
        cells: 250_007,
        vehicles: 3 * tca_sim::SEGMENT as u64 + 21,
        vmax: 5,
        p0: Schedule::constant(0.5),
        p: Schedule::constant(0.2),
        init: Init::Random,
        init_speed: InitSpeed::Random,
        seed: 11,
        extra: tca_sim::ExtraParams::default(),
    }
}

#[test]
fn threads_and_instruction_sets_do_not_change_the_trajectory() {
    let config = big();
    let mut reference = config.build().unwrap();
    reference.set_isa(Isa::Portable).unwrap();
    for _ in 0..40 {
        reference.step();
    }
    for isa in Isa::available() {
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut ring = config.build().unwrap();
            ring.set_isa(isa).unwrap();
            ring.set_parallel(threads > 1);
            pool.install(|| {
                for _ in 0..40 {
                    ring.step();
                }
            });
            assert_eq!(
                ring.view().positions,
                reference.view().positions,
                "{isa:?} x{threads}"
            );
            assert_eq!(
                ring.view().speeds,
                reference.view().speeds,
                "{isa:?} x{threads}"
            );
        }
    }
}

#[test]
fn invariants_hold_across_segment_boundaries() {
    let config = big();
    let mut ring = config.build().unwrap();
    ring.set_parallel(true);
    for _ in 0..20 {
        let before_x = ring.view().positions.to_vec();
        let before_gaps: Vec<u32> = ring.view().gaps().collect();
        ring.step();
        check_step(&ring, &before_x, &before_gaps, config.vmax);
    }
}

#[test]
fn a_different_seed_gives_a_different_trajectory() {
    let mut a = big().build().unwrap();
    let mut b = Config { seed: 12, ..big() }.build().unwrap();
    for _ in 0..5 {
        a.step();
        b.step();
    }
    assert_ne!(a.view().positions, b.view().positions);
}

/// The final positions, speeds, state bits and step sums of `steps` steps
/// on a pool of `threads` threads.
struct OnThreads {
    threads: usize,
    steps: usize,
}

impl tca_sim::RingVisitor for OnThreads {
    type Output = (Vec<u32>, Vec<u8>, Vec<u8>, Vec<(u64, u64)>);
    fn visit<R: tca_sim::RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        ring.set_parallel(self.threads > 1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .unwrap();
        let sums = pool.install(|| {
            (0..self.steps)
                .map(|_| {
                    let m = ring.step();
                    (m.sum_speed, m.stopped)
                })
                .collect()
        });
        let view = ring.view();
        (
            view.positions.to_vec(),
            view.speeds.to_vec(),
            view.states.to_vec(),
            sums,
        )
    }
}

/// The rules that read their leader (KKW, brake-light) decide their
/// segments side by side when parallel: on rings and open roads of several
/// segments, with a light cutting one segment, every thread count gives the
/// one-thread trajectory, brake lights included.
#[test]
fn leader_rules_give_one_trajectory_on_any_thread_count() {
    for model in [Model::Kkw, Model::BrakeLight] {
        for open in [false, true] {
            let mut config = Config {
                model,
                p0: Schedule::constant(0.4),
                p: Schedule::constant(0.2),
                ..big()
            };
            config.extra.light = Some(tca_sim::TrafficLight {
                cell: 2 * tca_sim::SEGMENT as u32 + 500,
                green: 9,
                red: 5,
            });
            if open {
                config.extra.open = Some(tca_sim::OpenRoad {
                    alpha: 0.8,
                    beta: 0.6,
                });
            }
            let run = |threads| config.with_ring(OnThreads { threads, steps: 30 }).unwrap();
            let one = run(1);
            assert!(
                one.0.len() > 2 * tca_sim::SEGMENT,
                "{model:?}: several segments"
            );
            if model == Model::BrakeLight {
                assert!(one.2.iter().any(|&s| s != 0), "some brake light is lit");
            }
            for threads in [2, 3] {
                assert!(run(threads) == one, "{model:?} open {open} x{threads}");
            }
        }
    }
}
