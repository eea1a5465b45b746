//! The four cases of the paper's section "Qualitative effects of the rule
//! set" for p0 = 0, p = 1, vmax = 5, each on a hand-built ring with the
//! exact next state. With these probabilities the rules are deterministic,
//! so the random draws cannot matter.

use tca_sim::{Ring, Schedule, Vdr};

fn vdr_p0_0_p_1() -> Vdr {
    Vdr::new(5, Schedule::constant(0.0), Schedule::constant(1.0), false)
}

/// One step from (x, v) on `cells` cells; returns the new (x, v).
fn step(cells: u64, x: &[u32], v: &[u8]) -> (Vec<u32>, Vec<u8>) {
    let mut ring = Ring::new(cells, x.to_vec(), v.to_vec(), vdr_p0_0_p_1(), 99).unwrap();
    ring.step();
    let view = ring.view();
    (view.positions.to_vec(), view.speeds.to_vec())
}

#[test]
fn case_1_stopped_inside_a_jam_stays_stopped() {
    // Vehicle 0 stands right behind vehicle 1 (g = 0); vehicle 1 has 8
    // empty cells ahead and is the jam's front (case 2).
    assert_eq!(step(10, &[3, 4], &[0, 0]), (vec![3, 5], vec![0, 1]));
}

#[test]
fn case_2_stopped_with_room_always_starts_at_speed_one() {
    assert_eq!(step(10, &[0, 5], &[0, 0]), (vec![1, 6], vec![1, 1]));
    // Even with plenty of room, no more than one cell.
    assert_eq!(step(100, &[0], &[0]), (vec![1], vec![1]));
}

#[test]
fn case_3_moving_with_no_room_stops() {
    assert_eq!(step(10, &[2, 3], &[3, 0]), (vec![2, 4], vec![0, 1]));
}

#[test]
fn case_4a_moving_with_more_room_than_speed_keeps_speed_below_vmax() {
    // The paper's table: vmax -> vmax - 1, and every lower speed is kept.
    for v in 1..=5u8 {
        let expected = v.min(4);
        let (x, speeds) = step(40, &[0, 20], &[v, v]);
        assert_eq!(speeds, vec![expected, expected], "v(t-1) = {v}");
        assert_eq!(x, vec![u32::from(expected), 20 + u32::from(expected)]);
    }
}

#[test]
fn case_4b_moving_with_no_more_room_than_speed_slows_too_much() {
    // g = 2 <= v = 4: R2 gives 2, R3 always takes one more off.
    assert_eq!(step(10, &[0, 3], &[4, 0]), (vec![1, 4], vec![1, 1]));
    // g = v = 3: the same, 3 - 1 = 2.
    assert_eq!(step(20, &[0, 4], &[3, 0]), (vec![2, 5], vec![2, 1]));
}

#[test]
fn a_moving_vehicle_never_speeds_up_when_p0_is_0_and_p_is_1() {
    // The paper's conclusion, over many steps of a crowded random ring.
    let config = tca_sim::Config {
        model: tca_sim::Model::Vdr,
        cells: 500,
        vehicles: 150,
        vmax: 5,
        p0: Schedule::constant(0.0),
        p: Schedule::constant(1.0),
        init: tca_sim::Init::Random,
        init_speed: tca_sim::InitSpeed::Random,
        seed: 4,
        extra: tca_sim::ExtraParams::default(),
    };
    let mut ring = config.build().unwrap();
    for _ in 0..500 {
        let before = ring.view().speeds.to_vec();
        ring.step();
        for (i, (&b, &a)) in before.iter().zip(ring.view().speeds).enumerate() {
            assert!(b == 0 || a <= b, "vehicle {i} went from {b} to {a}");
        }
    }
}
