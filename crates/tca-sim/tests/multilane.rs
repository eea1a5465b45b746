//! Multi-lane rings: the lane-change criteria rule by rule, the sub-step on
//! hand-built configurations (exact outcomes, conflicts), one road lane
//! and lane-change none against single-lane rings, the invariants of
//! random runs, threads and instruction sets, and restore.

use tca_sim::multilane::{Beside, Criteria, SavedLane, SavedOpen, road_lane_config};
use tca_sim::{
    Config, ExtraParams, Isa, LaneChange, LaneChangeRules, Measurement, Model, MultiLane, Ring,
    RingVisitor, RoadVisitor, RuleSet, Schedule, Vdr,
};

fn rules(mode: LaneChange) -> LaneChangeRules {
    LaneChangeRules {
        mode,
        ..LaneChangeRules::default()
    }
}

/// Deterministic NaSch (p = p0 = 0), vmax 5.
fn nasch() -> Vdr {
    Vdr::new(5, Schedule::constant(0.0), Schedule::constant(0.0), false)
}

/// A road of K = 20 cells with the given (position, speed) vehicles per
/// road lane, rightmost first.
fn road(lanes: &[&[(u32, u8)]], mode: LaneChange) -> MultiLane<Vdr> {
    let rings = lanes
        .iter()
        .map(|l| {
            let (x, v) = l.iter().copied().unzip();
            Ring::new(20, x, v, nasch(), 7).expect("a valid lane")
        })
        .collect();
    MultiLane::new(rings, &rules(mode), 7)
}

/// Each road lane's (position, speed) vehicles in ring order.
fn lanes_of<R: RuleSet>(road: &MultiLane<R>) -> Vec<Vec<(u32, u8)>> {
    road.lanes()
        .iter()
        .map(|r| {
            let v = r.view();
            v.positions
                .iter()
                .copied()
                .zip(v.speeds.iter().copied())
                .collect()
        })
        .collect()
}

#[test]
fn the_criteria_one_by_one() {
    let c = Criteria::new(&rules(LaneChange::Symmetric), 5);
    assert_eq!(c.ell_o_back, 5, "the look-back defaults to vmax");
    // T1: gap < l = v + 1.
    assert!(c.incentive(2, 2));
    assert!(!c.incentive(2, 3));
    assert!(c.incentive(0, 0));
    assert!(!c.incentive(0, 1));
    // T2: gap_o > l_o = v + 1.
    let b = |gap_o, gap_o_back| Beside { gap_o, gap_o_back };
    assert!(c.better(2, b(4, 0)));
    assert!(!c.better(2, b(3, 0)));
    // S: gap_o,back > l_o,back = vmax.
    assert!(c.safe(b(0, 6)));
    assert!(!c.safe(b(0, 5)));
    // A look-back of 0 only needs the cell beside free (Beside exists).
    let c0 = Criteria::new(
        &LaneChangeRules {
            ell_o_back: Some(0),
            ell_plus: 2,
            ..rules(LaneChange::Symmetric)
        },
        5,
    );
    assert!(c0.safe(b(0, 1)) && !c0.safe(b(0, 0)));
    assert!(c0.incentive(2, 3) && !c0.incentive(2, 4));
}

#[test]
fn wishes_under_each_rule_set() {
    let b = |gap_o, gap_o_back| Some(Beside { gap_o, gap_o_back });
    let sym = Criteria::new(&rules(LaneChange::Symmetric), 5);
    let asym = Criteria::new(&rules(LaneChange::Asymmetric), 5);
    let none = Criteria::new(&rules(LaneChange::None), 5);
    // Hindered (gap 1 < 3), both sides good: the larger gap_o, the left on a tie.
    assert_eq!(sym.wish(2, 1, b(9, 9), b(8, 9)), -1);
    assert_eq!(sym.wish(2, 1, b(8, 9), b(9, 9)), 1);
    assert_eq!(sym.wish(2, 1, b(9, 9), b(9, 9)), 1);
    // One side unsafe or not better, or the cell beside taken.
    assert_eq!(sym.wish(2, 1, b(9, 5), b(9, 9)), 1);
    assert_eq!(sym.wish(2, 1, b(9, 9), b(3, 9)), -1);
    assert_eq!(sym.wish(2, 1, None, None), 0);
    // Not hindered: no symmetric change however free the other lane.
    assert_eq!(sym.wish(2, 3, b(19, 19), b(19, 19)), 0);
    // Keep right: back to the right without an incentive, to the left
    // only with one, and left first when hindered.
    assert_eq!(asym.wish(2, 3, b(9, 9), b(19, 19)), -1);
    assert_eq!(asym.wish(2, 3, None, b(19, 19)), 0);
    assert_eq!(asym.wish(2, 1, None, b(19, 19)), 1);
    assert_eq!(asym.wish(2, 1, b(19, 19), b(9, 9)), 1);
    assert_eq!(asym.wish(2, 1, b(19, 19), b(9, 5)), -1);
    assert_eq!(none.wish(2, 1, b(19, 19), b(19, 19)), 0);
}

#[test]
fn a_hindered_vehicle_changes_then_drives() {
    // Lane 0: a vehicle at 0 (v 3) stuck behind one at 2 (v 0); lane 1 empty.
    let mut r = road(&[&[(0, 3), (2, 0)], &[]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 1);
    // It changed beside itself, then accelerated to 4; the other went 0 -> 1.
    assert_eq!(lanes_of(&r), vec![vec![(3, 1)], vec![(4, 4)]]);
    // With lane-change none it brakes behind instead.
    let mut r = road(&[&[(0, 3), (2, 0)], &[]], LaneChange::None);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    assert_eq!(lanes_of(&r), vec![vec![(1, 1), (3, 1)], vec![]]);
}

#[test]
fn the_look_back_and_the_cell_beside_keep_it_in_its_lane() {
    // A vehicle in lane 1 at 16: gap_o,back of the one at 0 is 3 <= vmax.
    let mut r = road(&[&[(0, 3), (2, 0)], &[(16, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    // At 14: gap_o,back = 5, still not > 5; at 13: 6, it changes.
    let mut r = road(&[&[(0, 3), (2, 0)], &[(14, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    let mut r = road(&[&[(0, 3), (2, 0)], &[(13, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 1);
    // The cell beside taken: no change, whatever else.
    let mut r = road(&[&[(0, 3), (2, 0)], &[(0, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    // T2: the other lane's gap ahead must exceed v + 1 = 4: a vehicle at 5
    // leaves gap_o = 4, not enough; at 6 it is 5.
    let mut r = road(&[&[(0, 3), (2, 0)], &[(5, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    let mut r = road(&[&[(0, 3), (2, 0)], &[(6, 0)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 1);
}

#[test]
fn two_vehicles_wanting_one_cell_both_stay() {
    // Lanes 0 and 2 each have a hindered vehicle at 0; lane 1 is empty.
    let blocked: &[(u32, u8)] = &[(0, 3), (2, 0)];
    let mut r = road(&[blocked, &[], blocked], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 0);
    assert_eq!(r.lanes()[1].vehicles(), 0);
    // Shifted by one cell they do not conflict: both change.
    let shifted: &[(u32, u8)] = &[(1, 3), (3, 0)];
    let mut r = road(&[blocked, &[], shifted], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 2);
    assert_eq!(r.lanes()[1].vehicles(), 2);
    // Alone, the one from the right changes.
    let mut r = road(&[blocked, &[], &[]], LaneChange::Symmetric);
    r.step();
    assert_eq!(r.lane_changes(), 1);
}

#[test]
fn keep_right_returns_a_free_vehicle() {
    // A free vehicle in lane 1 with lane 0 empty goes right only when
    // asymmetric.
    let mut r = road(&[&[], &[(4, 2)]], LaneChange::Asymmetric);
    r.step();
    assert_eq!(lanes_of(&r), vec![vec![(7, 3)], vec![]]);
    let mut r = road(&[&[], &[(4, 2)]], LaneChange::Symmetric);
    r.step();
    assert_eq!(lanes_of(&r), vec![vec![], vec![(7, 3)]]);
}

/// A road of K = 20 cells as [`road`], of vehicles `len` cells long, and
/// an open road (entrance and exit closed: alpha = beta = 0) when `open`.
fn road_of(lanes: &[&[(u32, u8)]], mode: LaneChange, len: u32, open: bool) -> MultiLane<Vdr> {
    let rings = lanes
        .iter()
        .map(|l| {
            let (x, v) = l.iter().copied().unzip();
            let mut ring = Ring::new(20, x, v, nasch(), 7).expect("a valid lane");
            if open {
                ring.set_open(tca_sim::OpenRoad::SHUT).unwrap();
            }
            ring.set_length(len).expect("vehicles that fit");
            ring
        })
        .collect();
    MultiLane::new(rings, &rules(mode), 7)
}

/// Lane changes of one symmetric step of `lanes`.
fn changes_of(lanes: &[&[(u32, u8)]], len: u32, open: bool) -> u64 {
    let mut r = road_of(lanes, LaneChange::Symmetric, len, open);
    r.step();
    r.lane_changes()
}

#[test]
fn long_vehicles_count_gaps_to_the_rear_and_need_their_whole_body_free() {
    // Vehicles 2 cells long. Lane 0: one at 5 (v 2, body 4..5) behind one
    // at 8 (body 7..8): gap 8 - 5 - 2 = 1 < l = 3, hindered.
    let hindered: &[(u32, u8)] = &[(5, 2), (8, 0)];
    // Lane 1, one vehicle: at 11 gap_o = 11 - 2 - 5 = 4 > 3, at 10 it is
    // 3, not enough (the gap ends at the leader's rear, cell 9).
    assert_eq!(changes_of(&[hindered, &[(11, 0)]], 2, false), 1);
    assert_eq!(changes_of(&[hindered, &[(10, 0)]], 2, false), 0);
    // Its body (3..4) covers cell 4, which the changer's rear would take;
    // a body in 5..6 covers its front's cell.
    assert_eq!(changes_of(&[hindered, &[(4, 0)]], 2, false), 0);
    assert_eq!(changes_of(&[hindered, &[(6, 0)]], 2, false), 0);
    // The look-back from the rear: a front at 17 (= -3) leaves cells -2..3
    // free, gap_o,back = 6 > vmax; at 18 only 5.
    assert_eq!(changes_of(&[hindered, &[(17, 0)]], 2, false), 1);
    assert_eq!(changes_of(&[hindered, &[(18, 0)]], 2, false), 0);
    // One-cell vehicles at the same places: the look-back from the front
    // (18 leaves 19..4 free, 6 cells) and the gap to the front.
    assert_eq!(changes_of(&[&[(5, 2), (7, 0)], &[(18, 0)]], 1, false), 1);
    assert_eq!(changes_of(&[&[(5, 2), (7, 0)], &[(10, 0)]], 1, false), 1);
    // Three cells long: gap_o = 12 - 3 - 5 = 4 > 3 but 11 - 3 - 5 = 3 is
    // not; the look-back from the rear at 3: a front at 16 (= -4) leaves
    // 6 cells, at 17 five; and the changer's body 3..5 must be free.
    let hindered3: &[(u32, u8)] = &[(5, 2), (9, 0)];
    assert_eq!(changes_of(&[hindered3, &[(12, 0)]], 3, false), 1);
    assert_eq!(changes_of(&[hindered3, &[(11, 0)]], 3, false), 0);
    assert_eq!(changes_of(&[hindered3, &[(16, 0)]], 3, false), 1);
    assert_eq!(changes_of(&[hindered3, &[(17, 0)]], 3, false), 0);
    assert_eq!(changes_of(&[hindered3, &[(4, 0)]], 3, false), 0);
    assert_eq!(changes_of(&[hindered3, &[(7, 0)]], 3, false), 0);
}

#[test]
fn open_roads_have_no_gap_beyond_their_ends() {
    // Hindered at 10 behind 12 with the other lane empty: gap_o = 9 to the
    // road's last cell, gap_o,back = 10 to cell 0: it changes.
    assert_eq!(changes_of(&[&[(10, 3), (12, 0)], &[]], 1, true), 1);
    // Near the end the other lane's gap ahead runs to cell 19 only: 4 at
    // 15, not above l = 4 (on a ring it would be 19).
    assert_eq!(changes_of(&[&[(15, 3), (17, 0)], &[]], 1, true), 0);
    assert_eq!(changes_of(&[&[(15, 3), (17, 0)], &[]], 1, false), 1);
    // Near the entrance the look-back ends at cell 0: 3 cells behind 3,
    // not above vmax; 6 behind 6.
    assert_eq!(changes_of(&[&[(3, 3), (5, 0)], &[]], 1, true), 0);
    assert_eq!(changes_of(&[&[(6, 3), (8, 0)], &[]], 1, true), 1);
    // The front vehicle's own gap ends at the road's last cell: at 17 with
    // v 3 it is 2 < 4, hindered; the other lane's gap ahead is 2 as well.
    assert_eq!(changes_of(&[&[(17, 3)], &[]], 1, true), 0);
    // Long vehicles: the look-back counts from the rear, 6 cells before
    // the rear at 6, only 5 before the one at 5.
    assert_eq!(changes_of(&[&[(7, 3), (10, 0)], &[]], 2, true), 1);
    assert_eq!(changes_of(&[&[(6, 3), (9, 0)], &[]], 2, true), 0);
}

#[test]
fn open_road_identities_follow_the_vehicles_across_lanes() {
    let mut r = road_of(
        &[&[(10, 3), (12, 0)], &[(2, 0)]],
        LaneChange::Symmetric,
        1,
        true,
    );
    let ids = |r: &MultiLane<Vdr>| -> Vec<Vec<u64>> {
        r.lanes()
            .iter()
            .map(|l| l.ids().unwrap().to_vec())
            .collect()
    };
    let shift = 1u64 << tca_sim::multilane::ID_LANE_SHIFT;
    // Each road lane numbers its vehicles in its own range.
    assert_eq!(ids(&r), vec![vec![1, 0], vec![shift]]);
    r.step();
    assert_eq!(r.lane_changes(), 1);
    // Vehicle 1 of lane 0 took its identity along into lane 1.
    assert_eq!(ids(&r), vec![vec![0], vec![shift, 1]]);
    assert_eq!(r.lanes()[1].view().positions, &[3, 14]);
}

/// A configuration on which every road lane has some traffic.
fn config(model: Model, lanes: u32, mode: LaneChange, p_change: f64) -> Config {
    Config {
        model,
        cells: 64,
        vehicles: 20 * u64::from(lanes) + 1,
        vmax: 5,
        p0: Schedule::constant(0.5),
        p: Schedule::constant(0.2),
        seed: 11,
        extra: ExtraParams::multi_lane(lanes, mode, p_change),
        ..Config::normal_conditions()
    }
}

type Trace = Vec<(Vec<Vec<(u32, u8)>>, Measurement, u64)>;

/// Steps a road and records every step.
struct Trajectory {
    steps: usize,
    threads: bool,
    isa: Option<Isa>,
}

impl RoadVisitor for Trajectory {
    type Output = Trace;
    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Trace {
        road.set_parallel(self.threads);
        if let Some(isa) = self.isa {
            road.set_isa(isa).expect("an available instruction set");
        }
        (0..self.steps)
            .map(|_| {
                let m = road.step();
                (lanes_of(&road), m, road.lane_changes())
            })
            .collect()
    }
}

impl RingVisitor for Trajectory {
    type Output = Trace;
    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Trace {
        (0..self.steps)
            .map(|_| {
                let m = ring.step();
                let v = ring.view();
                let lane = v
                    .positions
                    .iter()
                    .copied()
                    .zip(v.speeds.iter().copied())
                    .collect();
                (vec![lane], m, 0)
            })
            .collect()
    }
}

fn run_road(c: &Config, steps: usize) -> Trace {
    c.with_road(Trajectory {
        steps,
        threads: false,
        isa: None,
    })
    .expect("a valid configuration")
}

const PARALLEL_MODELS: [Model; 5] = [
    Model::Vdr,
    Model::Kkw,
    Model::Toca,
    Model::Bjh,
    Model::BrakeLight,
];

#[test]
fn one_road_lane_is_the_single_lane_ring() {
    for model in PARALLEL_MODELS {
        let c = config(model, 1, LaneChange::Symmetric, 1.0);
        let single = c
            .with_ring(Trajectory {
                steps: 30,
                threads: false,
                isa: None,
            })
            .unwrap();
        assert_eq!(run_road(&c, 30), single, "{model}");
    }
}

#[test]
fn without_lane_changes_each_road_lane_is_a_single_lane() {
    for model in PARALLEL_MODELS {
        let c = config(model, 3, LaneChange::None, 1.0);
        each_road_lane_is_its_single_lane(&c);
        let road = run_road(&c, 30);
        // 61 vehicles: 21, 20, 20, and the road lanes differ (own seeds).
        let sizes: Vec<usize> = road[0].0.iter().map(Vec::len).collect();
        assert_eq!(sizes, vec![21, 20, 20]);
        assert_ne!(road[29].0[1], road[29].0[2]);
    }
}

/// With `--lane-change none` every road lane of an open road (its own
/// entrance and exit), of long vehicles and of a road with a light is the
/// single-lane road of its configuration.
#[test]
fn without_lane_changes_open_roads_long_vehicles_and_lights_are_single_lanes() {
    for model in [Model::Vdr, Model::Stca, Model::Kkw, Model::BrakeLight] {
        let mut c = config(model, 2, LaneChange::None, 1.0);
        c.extra.open = Some(tca_sim::OpenRoad {
            alpha: 0.7,
            beta: 0.6,
        });
        each_road_lane_is_its_single_lane(&c);
        let mut c = config(model, 3, LaneChange::None, 1.0);
        c.extra.length = 2;
        each_road_lane_is_its_single_lane(&c);
        let mut c = config(model, 2, LaneChange::None, 1.0);
        c.extra.light = Some(tca_sim::TrafficLight {
            cell: 30,
            green: 7,
            red: 5,
        });
        each_road_lane_is_its_single_lane(&c);
    }
}

fn each_road_lane_is_its_single_lane(c: &Config) {
    let road = run_road(c, 30);
    for l in 0..c.extra.road_lanes {
        let single = road_lane_config(c, l)
            .with_ring(Trajectory {
                steps: 30,
                threads: false,
                isa: None,
            })
            .unwrap();
        for (t, (a, b)) in road.iter().zip(&single).enumerate() {
            assert_eq!(a.0[l as usize], b.0[0], "{c:?} lane {l} step {t}");
        }
    }
}

#[test]
fn random_runs_keep_the_invariants() {
    for (mode, p_change) in [(LaneChange::Symmetric, 1.0), (LaneChange::Asymmetric, 0.5)] {
        for model in PARALLEL_MODELS {
            let c = config(model, 3, mode, p_change);
            let road = run_road(&c, 40);
            let changes: u64 = road.iter().map(|s| s.2).sum();
            assert!(changes > 0, "{model} {mode:?} changed lanes");
            for (lanes, m, _) in &road {
                assert_eq!(lanes.iter().map(Vec::len).sum::<usize>(), 61);
                assert_eq!((m.vehicles, m.cells), (61, 192));
                for lane in lanes {
                    // One vehicle per cell, in ring order: a valid ring.
                    let (x, v): (Vec<u32>, Vec<u8>) = lane.iter().copied().unzip();
                    Ring::new(64, x, v, nasch(), 0).expect("a valid road lane");
                }
            }
        }
    }
}

#[test]
fn threads_and_instruction_sets_change_nothing() {
    let mut cases = vec![
        config(Model::Vdr, 2, LaneChange::Symmetric, 1.0),
        config(Model::Vdr, 4, LaneChange::Symmetric, 0.7),
    ];
    let mut c = config(Model::Stca, 2, LaneChange::Asymmetric, 1.0);
    c.extra.open = Some(tca_sim::OpenRoad {
        alpha: 0.6,
        beta: 0.8,
    });
    cases.push(c);
    let mut c = config(Model::Vdr, 3, LaneChange::Symmetric, 1.0);
    c.extra.length = 2;
    c.cells = 100;
    cases.push(c);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    for c in &cases {
        let plain = run_road(c, 40);
        for isa in Isa::available() {
            let other = pool.install(|| {
                c.with_road(Trajectory {
                    steps: 40,
                    threads: true,
                    isa: Some(isa),
                })
                .unwrap()
            });
            assert!(other == plain, "{} {c:?}", isa.name());
        }
    }
}

/// Runs to `cut`, saves, restores a fresh road, and compares the rest.
struct Restore {
    cut: usize,
    total: usize,
}

impl RoadVisitor for Restore {
    type Output = ();
    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) {
        let mut fresh = road.clone();
        for _ in 0..self.cut {
            road.step();
        }
        let saved = road.lanes().iter().map(SavedLane::of).collect();
        let open: Option<Vec<_>> = road.lanes().iter().map(SavedOpen::of).collect();
        let ids = |r: &MultiLane<R>| {
            r.lanes()
                .iter()
                .map(|l| l.ids().map(<[u64]>::to_vec))
                .collect::<Vec<_>>()
        };
        match open {
            Some(open) => {
                // Lane changes moved identities across road lanes.
                assert!(ids(&road).iter().flatten().flatten().any(|&id| {
                    let l = road
                        .lanes()
                        .iter()
                        .position(|r| r.ids().unwrap().contains(&id));
                    l != Some((id >> tca_sim::multilane::ID_LANE_SHIFT) as usize)
                }));
                // Not as a ring.
                assert!(
                    fresh
                        .clone()
                        .restore(
                            self.cut as u64,
                            road.lanes().iter().map(SavedLane::of).collect(),
                            road.lane_change_state()
                        )
                        .is_err()
                );
                fresh
                    .restore_open(self.cut as u64, saved, open, road.lane_change_state())
                    .expect("a configuration of the run restores");
            }
            None => fresh
                .restore(self.cut as u64, saved, road.lane_change_state())
                .expect("a configuration of the run restores"),
        }
        assert_eq!(ids(&road), ids(&fresh));
        for _ in self.cut..self.total {
            let (a, b) = (road.step(), fresh.step());
            assert_eq!(a, b);
            assert_eq!(lanes_of(&road), lanes_of(&fresh));
            assert_eq!(ids(&road), ids(&fresh));
            let exited = |r: &MultiLane<R>| {
                r.lanes()
                    .iter()
                    .map(|l| l.exited().to_vec())
                    .collect::<Vec<_>>()
            };
            assert_eq!(exited(&road), exited(&fresh));
            let states = |r: &MultiLane<R>| {
                r.lanes()
                    .iter()
                    .map(|l| l.states().to_vec())
                    .collect::<Vec<_>>()
            };
            assert_eq!(states(&road), states(&fresh));
            assert_eq!(road.lane_changes(), fresh.lane_changes());
        }
    }
}

#[test]
fn a_restored_road_steps_on_exactly() {
    for model in [Model::Vdr, Model::Kkw, Model::BrakeLight] {
        let c = config(model, 3, LaneChange::Asymmetric, 0.5);
        c.with_road(Restore { cut: 17, total: 40 }).unwrap();
    }
}

/// Open roads of long vehicles: identities, next identities and leavers
/// of every road lane come back too (`MultiLane::restore_open`), so the
/// restored road is the run's.
#[test]
fn a_restored_open_road_steps_on_exactly() {
    for (model, length) in [(Model::Vdr, 1), (Model::Vdr, 3), (Model::BrakeLight, 5)] {
        let mut c = config(model, 3, LaneChange::Symmetric, 0.8);
        c.cells = 200;
        c.vehicles = 30;
        c.extra.length = length;
        // A jam from the exit and a short look-back: lanes change often.
        c.extra.lane_change.ell_o_back = Some(2);
        c.extra.open = Some(tca_sim::OpenRoad {
            alpha: 0.9,
            beta: 0.4,
        });
        c.with_road(Restore {
            cut: 80,
            total: 140,
        })
        .unwrap();
    }
}

#[test]
fn what_is_not_supported_is_refused() {
    let c = config(Model::Tasep, 2, LaneChange::Symmetric, 1.0);
    let e = c.validate().unwrap_err();
    assert_eq!(
        e.to_string(),
        "road_lanes must be 1 for a model without parallel update (not supported yet), got 2"
    );
    let mut c = config(Model::Vdr, 2, LaneChange::Symmetric, 1.0);
    c.extra.open = Some(tca_sim::OpenRoad {
        alpha: 0.5,
        beta: 0.5,
    });
    c.extra.length = 2;
    c.extra.light = Some(tca_sim::TrafficLight {
        cell: 3,
        green: 2,
        red: 2,
    });
    assert_eq!(c.validate(), Ok(()));
    let mut c = config(Model::Vdr, 9, LaneChange::Symmetric, 1.0);
    assert_eq!(
        c.validate().unwrap_err().to_string(),
        "road_lanes must be within [1, 8], got 9"
    );
    c.extra.road_lanes = 2;
    c.vehicles = 129;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .starts_with("vehicles must be within [0, 128]")
    );
    c.vehicles = 10;
    c.extra.lane_change.p_change = 1.5;
    assert_eq!(
        c.validate().unwrap_err().to_string(),
        "p_change must be within [0, 1], got 1.5"
    );
}

/// Road lanes of exactly one segment each: every lane change makes one of
/// them grow a second segment (a new stream) or leave it idle. Threads,
/// and a restore in the middle, still change nothing.
#[test]
fn lanes_crossing_a_segment_boundary_stay_exact() {
    let mut c = config(Model::Vdr, 2, LaneChange::Symmetric, 1.0);
    c.cells = 40_000;
    c.vehicles = 2 * tca_sim::SEGMENT as u64;
    let plain = run_road(&c, 12);
    let sizes = |t: &Trace| t.iter().map(|s| s.0[0].len()).collect::<Vec<_>>();
    assert!(
        sizes(&plain).iter().any(|&n| n > tca_sim::SEGMENT),
        "{:?}",
        sizes(&plain)
    );
    assert!(
        sizes(&plain).iter().any(|&n| n < tca_sim::SEGMENT),
        "{:?}",
        sizes(&plain)
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let threaded = pool.install(|| {
        c.with_road(Trajectory {
            steps: 12,
            threads: true,
            isa: None,
        })
        .unwrap()
    });
    assert!(threaded == plain);
    c.with_road(Restore { cut: 5, total: 12 }).unwrap();
}

/// Long vehicles on three road lanes never overlap: two changing into
/// overlapping cells of the middle road lane from either side (fronts at
/// 8 and 9 here, two cells long) both stay, as two one-cell vehicles
/// wanting one cell do; and in random runs of long vehicles on rings and
/// open roads no two fronts of a road lane lie closer than L.
#[test]
fn long_vehicles_wanting_overlapping_cells_both_stay() {
    let lanes: [&[(u32, u8)]; 3] = [&[(9, 2), (11, 0)], &[], &[(8, 2), (10, 0)]];
    assert_eq!(changes_of(&lanes, 2, false), 0);
    // One of them alone changes.
    assert_eq!(changes_of(&[lanes[0], &[], &[]], 2, false), 1);
    assert_eq!(changes_of(&[&[], &[], lanes[2]], 2, false), 1);
    for (mode, open) in [
        (LaneChange::Asymmetric, true),
        (LaneChange::Symmetric, true),
        (LaneChange::Asymmetric, false),
    ] {
        let mut c = config(Model::Stca, 3, mode, 0.8);
        if open {
            c.extra.open = Some(tca_sim::OpenRoad {
                alpha: 0.7,
                beta: 0.9,
            });
        } else {
            c.vehicles = 60;
        }
        c.extra.length = 2;
        c.cells = 200;
        for (step, (lanes, _, _)) in run_road(&c, 200).iter().enumerate() {
            for lane in lanes {
                let mut x: Vec<u32> = lane.iter().map(|&(x, _)| x).collect();
                x.sort_unstable();
                let close = x.windows(2).any(|w| w[1] - w[0] < 2)
                    || (!open && x.len() > 1 && x[0] + 200 - x[x.len() - 1] < 2);
                assert!(!close, "{mode:?} open {open} step {step}: {x:?}");
            }
        }
    }
}

/// FNV-1a over a trace: every road lane's positions and speeds, the
/// measurements and the lane changes of every step.
fn fingerprint(trace: &Trace) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |b: u64| {
        for byte in b.to_le_bytes() {
            h ^= u64::from(byte);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for (lanes, m, changes) in trace {
        for lane in lanes {
            eat(lane.len() as u64);
            for &(x, v) in lane {
                eat(u64::from(x) << 8 | u64::from(v));
            }
        }
        eat(m.sum_speed);
        eat(m.stopped);
        eat(*changes);
    }
    h
}

/// The trajectories of a set of multi-lane runs, as fingerprints taken
/// before the lane-change sub-step was rewritten for speed: every rule
/// set and side, draws (p_change < 1), conflicts (3 and 4 road lanes), a
/// look-back too long for the occupancy windows, rings shorter than a
/// window, and a ring of several segments per road lane. A change of any
/// lane-change outcome changes one of them.
#[test]
fn lane_change_outcomes_are_those_of_before() {
    let cases: Vec<(Config, usize, u64)> = {
        let mut v = Vec::new();
        let mut add = |c: Config, steps: usize, want: u64| v.push((c, steps, want));
        for (model, lanes, mode, p_change, want) in [
            (
                Model::Vdr,
                2,
                LaneChange::Symmetric,
                1.0,
                0xdc1ac0df9304ef80,
            ),
            (
                Model::Stca,
                2,
                LaneChange::Asymmetric,
                1.0,
                0xcb3e50fe5af364a3,
            ),
            (
                Model::Vdr,
                3,
                LaneChange::Asymmetric,
                0.5,
                0xc02243f3e195f8cc,
            ),
            (
                Model::Kkw,
                4,
                LaneChange::Symmetric,
                0.7,
                0xad24fdc2f3a35d4d,
            ),
            (
                Model::BrakeLight,
                2,
                LaneChange::Symmetric,
                1.0,
                0x1f744ac06a8ce8a1,
            ),
            (
                Model::Toca,
                3,
                LaneChange::Symmetric,
                1.0,
                0xe335b1de4910d053,
            ),
        ] {
            add(config(model, lanes, mode, p_change), 60, want);
        }
        let mut c = config(Model::Stca, 3, LaneChange::Symmetric, 0.9);
        c.extra.lane_change.ell_o_back = Some(70);
        c.cells = 400;
        c.vehicles = 150;
        add(c, 60, 0x7508ddb3716cf0d4);
        let mut c = config(Model::Vdr, 2, LaneChange::Asymmetric, 1.0);
        c.extra.lane_change.ell_plus = 3;
        c.extra.lane_change.ell_o_back = Some(2);
        add(c, 60, 0xa43257e5ba4f286e);
        let mut c = config(Model::Vdr, 2, LaneChange::Symmetric, 1.0);
        c.cells = 9;
        c.vehicles = 7;
        c.extra.lane_change.ell_o_back = Some(1);
        add(c, 40, 0xa85c11490edfcfe5);
        let mut c = config(Model::Vdr, 3, LaneChange::Symmetric, 1.0);
        c.cells = 12;
        c.vehicles = 10;
        add(c, 40, 0xa646b0139e3dd779);
        // Open roads and long vehicles (fingerprints of the first version
        // that ran them, kept as the later speed-ups change nothing; the
        // asymmetric one's since two long vehicles changing into
        // overlapping cells of one road lane from either side conflict,
        // as two one-cell vehicles wanting one cell do: before, both
        // changed and overlapped).
        for (mode, want) in [
            (LaneChange::Symmetric, 0xacfbb97d9863c13c),
            (LaneChange::Asymmetric, 0xe4c83c73dc82d44f),
        ] {
            let mut c = config(Model::Stca, 3, mode, 0.8);
            c.extra.open = Some(tca_sim::OpenRoad {
                alpha: 0.7,
                beta: 0.9,
            });
            c.extra.length = 2;
            c.cells = 200;
            add(c, 80, want);
        }
        let mut c = config(Model::Stca, 2, LaneChange::Symmetric, 1.0);
        c.cells = 100_000;
        c.vehicles = 40_000;
        add(c, 8, 0x120c1239305bd1d5);
        v
    };
    let got: Vec<u64> = cases
        .iter()
        .map(|(c, steps, _)| fingerprint(&run_road(c, *steps)))
        .collect();
    let want: Vec<u64> = cases.iter().map(|&(_, _, w)| w).collect();
    assert_eq!(got, want, "{got:#x?}");
}
