//! Open roads (entry alpha, exit beta, varying N, stable identities) and the
//! traffic light, on hand-built configurations with exact next states.

use tca_sim::{
    Config, EmmerichRank, ExtraParams, Init, InitSpeed, Isa, Model, OpenRoad, Ring, SEGMENT,
    Schedule, TrafficLight, Vdr,
};

/// Deterministic NaSch, vmax = 5.
fn nasch() -> Vdr {
    Vdr::new(5, Schedule::constant(0.0), Schedule::constant(0.0), false)
}

fn state(ring: &Ring<Vdr>) -> (Vec<u32>, Vec<u8>) {
    (ring.view().positions.to_vec(), ring.view().speeds.to_vec())
}

#[test]
fn a_red_light_stops_the_vehicle_in_front_of_it() {
    let mut ring = Ring::new(40, vec![0, 20], vec![0, 0], nasch(), 1).unwrap();
    ring.set_light(TrafficLight {
        cell: 4,
        green: 1,
        red: 10,
    });
    ring.step(); // green
    assert_eq!(state(&ring), (vec![1, 21], vec![1, 1]));
    ring.step(); // red: two free cells before the light
    assert_eq!(state(&ring), (vec![3, 23], vec![2, 2]));
    for _ in 3..=11 {
        ring.step();
        assert_eq!(ring.view().positions[0], 3, "step {}", ring.step_count());
        assert_eq!(ring.view().speeds[0], 0);
    }
    ring.step(); // step 12: green again
    assert_eq!(ring.view().positions[0], 4);
    assert!(
        TrafficLight {
            cell: 0,
            green: 2,
            red: 3
        }
        .is_red(3)
    );
    assert!(
        !TrafficLight {
            cell: 0,
            green: 2,
            red: 3
        }
        .is_red(6)
    );
}

#[test]
fn a_red_light_is_seen_across_the_end_of_the_ring_and_lets_its_cell_leave() {
    // Vehicle 1 at 28 is upstream of the light at cell 2 across the wrap;
    // vehicle 0 stands on the light's cell and may drive on.
    let mut ring = Ring::new(30, vec![2, 28], vec![0, 5], nasch(), 1).unwrap();
    ring.set_light(TrafficLight {
        cell: 2,
        green: 1,
        red: 5,
    });
    ring.step();
    ring.step();
    // Step 1 (green): 0 -> 3 (v 1), 1 -> min(5, gap 3) = 3 -> 1. Step 2
    // (red): vehicle 1 at 1 has no free cell before the light: stops.
    assert_eq!(state(&ring), (vec![5, 1], vec![2, 0]));
}

#[test]
fn sequential_update_respects_the_light_too() {
    let rule = EmmerichRank::new(5, Schedule::constant(0.0));
    let mut ring = Ring::new(50, vec![0, 30], vec![4, 0], rule, 1).unwrap();
    ring.set_light(TrafficLight {
        cell: 3,
        green: 1,
        red: 1,
    });
    ring.step(); // green: 4 + 1, the table is the identity at g >= 10
    assert_eq!(ring.view().positions, &[5, 31]);
    let mut ring = Ring::new(50, vec![0, 30], vec![4, 0], rule_er(), 1).unwrap();
    ring.set_light(TrafficLight {
        cell: 3,
        green: 0,
        red: 1,
    });
    ring.step(); // always red: two free cells before the light
    assert_eq!(ring.view().positions, &[2, 31]);
}

fn rule_er() -> EmmerichRank {
    EmmerichRank::new(5, Schedule::constant(0.0))
}

fn open(alpha: f64, beta: f64) -> OpenRoad {
    OpenRoad { alpha, beta }
}

#[test]
fn the_front_vehicle_leaves_only_through_an_open_exit() {
    let mut ring = Ring::new(10, vec![7, 9], vec![2, 2], nasch(), 1).unwrap();
    ring.set_open(open(0.0, 1.0)).unwrap();
    let m = ring.step();
    assert_eq!(state(&ring), (vec![8], vec![1]));
    // The front vehicle (identity 0) left; the one behind it was 1.
    assert_eq!(ring.ids(), Some(&[1][..]));
    assert_eq!(ring.next_id(), 2);
    assert_eq!(ring.exited(), &[3][..]);
    assert_eq!((m.vehicles, m.sum_speed, m.stopped), (1, 1, 0));
    assert_eq!(m, ring.measure());

    let mut ring = Ring::new(10, vec![7, 9], vec![2, 2], nasch(), 1).unwrap();
    ring.set_open(open(0.0, 0.0)).unwrap();
    ring.step();
    assert_eq!(state(&ring), (vec![8, 9], vec![1, 0]));
}

#[test]
fn vehicles_enter_a_free_first_cell_with_new_identities() {
    let mut ring = Ring::new(5, vec![], vec![], nasch(), 1).unwrap();
    ring.set_open(open(1.0, 1.0)).unwrap();
    let m = ring.step();
    assert_eq!(state(&ring), (vec![0], vec![0]));
    assert_eq!((m.vehicles, m.stopped), (1, 1));
    ring.step();
    assert_eq!(state(&ring), (vec![0, 1], vec![0, 1]));
    assert_eq!(ring.ids(), Some(&[1, 0][..]));
    // A ring has no identities to report: vehicle i is vehicle i.
    assert_eq!(
        Ring::new(5, vec![0], vec![0], nasch(), 1).unwrap().ids(),
        None
    );
}

#[test]
fn only_parallel_rules_run_on_an_open_road() {
    let mut ring = Ring::new(5, vec![0], vec![0], rule_er(), 1).unwrap();
    assert_eq!(ring.set_open(open(0.5, 0.5)), None);
}

/// An open road that grows past one segment: the trajectory is still the
/// same on every thread count and instruction set.
#[test]
fn a_growing_open_road_is_independent_of_threads_and_isa() {
    let config = Config {
        model: Model::Stca,
        cells: 3 * SEGMENT as u64,
        vehicles: SEGMENT as u64 - 3,
        vmax: 5,
        p0: Schedule::constant(0.2),
        p: Schedule::constant(0.2),
        init: Init::Random,
        init_speed: InitSpeed::Random,
        seed: 9,
        extra: ExtraParams {
            open: Some(open(0.9, 0.3)),
            light: Some(TrafficLight {
                cell: 1000,
                green: 7,
                red: 4,
            }),
            ..ExtraParams::default()
        },
    };
    struct Final(Isa, usize);
    impl tca_sim::RingVisitor for Final {
        type Output = (Vec<u32>, Vec<u8>, Vec<u64>, u64);
        fn visit<R: tca_sim::RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
            ring.set_isa(self.0).unwrap();
            ring.set_parallel(self.1 > 1);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(self.1)
                .build()
                .unwrap();
            let mut max_n = 0;
            pool.install(|| {
                for _ in 0..60 {
                    let before: Vec<(u64, u32)> = ring
                        .ids()
                        .unwrap()
                        .iter()
                        .copied()
                        .zip(ring.view().positions.iter().copied())
                        .collect();
                    let m = ring.step();
                    assert_eq!(m, ring.measure());
                    max_n = max_n.max(m.vehicles);
                    let view = ring.view();
                    assert!(view.positions.windows(2).all(|w| w[0] < w[1]));
                    assert!(view.positions.iter().all(|&x| x < view.cells));
                    // Every vehicle still on the road moved forward by its speed.
                    // Entrants come in at the back, leavers go at the front,
                    // so the survivors keep their order.
                    let ids = ring.ids().unwrap();
                    let next = ring.next_id();
                    assert!(
                        ids.iter()
                            .enumerate()
                            .all(|(i, &id)| id == next - 1 - i as u64)
                    );
                    let entered = usize::from(ids.first() != before.first().map(|b| &b.0));
                    for (i, &id) in ids.iter().enumerate().skip(entered) {
                        let (old_id, x) = before[i - entered];
                        assert_eq!(id, old_id);
                        assert_eq!(view.positions[i], x + u32::from(view.speeds[i]));
                    }
                    if entered == 1 {
                        assert_eq!((view.positions[0], view.speeds[0]), (0, 0));
                    }
                }
            });
            let ids = ring.ids().unwrap().to_vec();
            (
                ring.view().positions.to_vec(),
                ring.view().speeds.to_vec(),
                ids,
                max_n,
            )
        }
    }
    let reference = config.with_ring(Final(Isa::Portable, 1)).unwrap();
    assert!(
        reference.3 > SEGMENT as u64,
        "the road must outgrow one segment"
    );
    for isa in Isa::available() {
        for threads in [1, 3] {
            assert!(
                config.with_ring(Final(isa, threads)).unwrap() == reference,
                "{isa:?} x{threads}"
            );
        }
    }
    // build() gives the same road as with_ring for VDR-family models.
    let mut built = config.build().unwrap();
    for _ in 0..60 {
        built.step();
    }
    assert_eq!(built.view().positions, &reference.0[..]);
    assert_eq!(built.ids().unwrap(), &reference.2[..]);
}
