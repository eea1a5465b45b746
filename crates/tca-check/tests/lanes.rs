//! `tca_check` on rings of several road lanes (schema version 6): real
//! recordings check clean under every lane-change mode, and a corrupted
//! step (a vehicle teleported two road lanes, an unsafe change, an
//! overtake within a road lane, a change under the rules none, an
//! unmotivated change, two vehicles into one cell, road lanes missing) is
//! named with its kind and step.

mod common;

use common::{clean_road_recording, crafted, run_meta_of, state, states};
use tca_check::{Kind, Report};
use tca_record::Encoding;
use tca_sim::{Config, LaneChange};

fn kinds(r: &Report) -> Vec<Kind> {
    let mut k: Vec<Kind> = r.problems.iter().map(|p| p.kind).collect();
    k.sort();
    k.dedup();
    k
}

fn road(cells: u64, vehicles: u64, lanes: u32, mode: LaneChange, p_change: f64) -> Config {
    Config {
        cells,
        vehicles,
        vmax: 5,
        seed: 3,
        extra: tca_sim::ExtraParams::multi_lane(lanes, mode, p_change),
        ..Config::normal_conditions()
    }
}

#[test]
fn real_multi_lane_recordings_are_clean() {
    for (lanes, mode, p_change, encoding) in [
        (2, LaneChange::Symmetric, 1.0, Encoding::Protobuf),
        (3, LaneChange::Symmetric, 0.6, Encoding::Json),
        (3, LaneChange::Asymmetric, 1.0, Encoding::Protobuf),
        (2, LaneChange::None, 1.0, Encoding::Protobuf),
    ] {
        let config = road(200, 70 * u64::from(lanes), lanes, mode, p_change);
        let bytes = clean_road_recording(config, encoding, 100);
        // The checks saw lane changes (none under the rules none).
        let changes: usize = states(&bytes, encoding)
            .windows(2)
            .map(|w| {
                w[0].lane
                    .iter()
                    .zip(&w[1].lane)
                    .filter(|(a, b)| a != b)
                    .count()
            })
            .sum();
        if mode == LaneChange::None {
            assert_eq!(changes, 0);
        } else {
            assert!(changes > 50, "{lanes} {mode:?}: {changes} lane changes");
        }
    }
}

/// `tca.run` of a 3-lane ring of 20 cells with 4 vehicles, vmax 5, under
/// `mode` (look-back 5).
fn meta(mode: LaneChange) -> std::collections::BTreeMap<String, String> {
    run_meta_of(road(20, 4, 3, mode, 1.0))
}

fn lanes_state(step: u64, x: &[u32], v: &[u8], lanes: &[u8]) -> tca_schema::State {
    let mut s = state(step, 20, x, v);
    s.lane = lanes.to_vec();
    s
}

/// Step 0: vehicle 0 at cell 3 (speed 2) right behind vehicle 1 (cell 4,
/// standing) in road lane 0, vehicle 3 at cell 6 there too, vehicle 2 at
/// cell 15 of road lane 1. Step 1: vehicle 0 changed to road lane 1 (7
/// empty cells behind it there, more than the look-back 5; 11 ahead) and
/// drove on 3 cells.
fn lawful() -> Vec<tca_schema::State> {
    vec![
        lanes_state(0, &[3, 4, 15, 6], &[2, 0, 0, 0], &[0, 0, 1, 0]),
        lanes_state(1, &[6, 4, 15, 6], &[3, 0, 0, 0], &[1, 0, 1, 0]),
    ]
}

#[test]
fn a_lawful_crafted_lane_change_is_clean() {
    let r = crafted(meta(LaneChange::Symmetric), lawful());
    assert!(r.is_clean(), "{:?}", r.problems);
}

#[test]
fn corrupted_lane_changes_are_named() {
    let with = |f: &dyn Fn(&mut Vec<tca_schema::State>)| {
        let mut s = lawful();
        f(&mut s);
        s
    };
    let cases: Vec<(&str, LaneChange, Vec<tca_schema::State>, Kind, &str)> = vec![
        (
            "teleported two road lanes",
            LaneChange::Symmetric,
            with(&|s| s[1].lane[0] = 2),
            Kind::LaneChange,
            "changed from road lane 0 to 2 in one step",
        ),
        (
            "an unsafe change: 4 empty cells behind, look-back 5",
            LaneChange::Symmetric,
            with(&|s| {
                s[0] = lanes_state(0, &[3, 4, 18, 6], &[2, 0, 0, 0], &[0, 0, 1, 0]);
                s[1] = lanes_state(1, &[6, 4, 18, 6], &[3, 0, 0, 0], &[1, 0, 1, 0]);
            }),
            Kind::LaneChange,
            "4 empty cells behind it there, not more than the look-back 5",
        ),
        (
            "a change into a taken cell",
            LaneChange::Symmetric,
            with(&|s| {
                s[0] = lanes_state(0, &[3, 4, 3, 6], &[2, 0, 0, 0], &[0, 0, 1, 0]);
                s[1] = lanes_state(1, &[6, 4, 3, 6], &[3, 0, 0, 0], &[1, 0, 2, 0]);
            }),
            Kind::LaneChange,
            "into cell 3, which was taken",
        ),
        (
            "an overtake within road lane 0",
            LaneChange::Symmetric,
            with(&|s| s[1] = lanes_state(1, &[6, 9, 15, 6], &[3, 5, 0, 0], &[1, 0, 1, 0])),
            Kind::Overtaking,
            "past its leader in its road lane, vehicle 3",
        ),
        (
            "a change under the rules none",
            LaneChange::None,
            lawful(),
            Kind::LaneChange,
            "under lane-change rules none",
        ),
        (
            "an unmotivated change: vehicle 3 has 16 empty cells ahead",
            LaneChange::Symmetric,
            with(&|s| s[1] = lanes_state(1, &[3, 4, 15, 6], &[0, 0, 0, 0], &[0, 0, 1, 1])),
            Kind::LaneChange,
            "not hindered",
        ),
        (
            "road lanes missing",
            LaneChange::Symmetric,
            with(&|s| s[1].lane.clear()),
            Kind::LaneChange,
            "0 road lanes given for 4 vehicles",
        ),
        (
            "two vehicles of one road lane in one cell",
            LaneChange::Symmetric,
            with(&|s| s[1] = lanes_state(1, &[6, 4, 6, 6], &[3, 0, 0, 0], &[1, 0, 1, 0])),
            Kind::Ring,
            "share cell 6 of road lane 1",
        ),
    ];
    for (what, mode, states, kind, says) in cases {
        let r = crafted(meta(mode), states);
        assert!(kinds(&r).contains(&kind), "{what}: {:?}", r.problems);
        let p = r.problems.iter().find(|p| p.kind == kind).unwrap();
        assert_eq!(p.step, Some(1), "{what}: {p}");
        assert!(p.message.contains(says), "{what}: {p}");
    }
}

/// Two vehicles wanting one cell of the middle road lane from both sides
/// take it neither; a recording where both did is named.
#[test]
fn two_vehicles_changing_into_one_cell_are_named() {
    let states = vec![
        lanes_state(0, &[3, 4, 3, 4], &[2, 0, 2, 0], &[0, 0, 2, 2]),
        lanes_state(1, &[6, 4, 3, 4], &[3, 0, 0, 0], &[1, 0, 1, 2]),
    ];
    let r = crafted(meta(LaneChange::Symmetric), states);
    assert!(kinds(&r).contains(&Kind::LaneChange), "{:?}", r.problems);
    assert!(
        r.problems.iter().any(|p| p
            .message
            .contains("ended in cell 3 of its road lane together with")),
        "{:?}",
        r.problems
    );
}

/// Recordings of vehicles longer than one cell on two road lanes (VDR's
/// of 2 cells; of 3 under a traffic light, asymmetric rules) check clean,
/// lane changes included; the brake-light model's own L = 5 is checked
/// end to end by the CLI's resume tests.
#[test]
fn real_recordings_of_long_vehicles_are_clean() {
    for (lanes, mode, length, light) in [
        (2, LaneChange::Symmetric, 2, false),
        (2, LaneChange::Asymmetric, 3, true),
    ] {
        let mut config = road(300, 50 * u64::from(lanes), lanes, mode, 1.0);
        config.extra.length = length;
        if light {
            config.extra.light = Some(tca_sim::TrafficLight {
                cell: 150,
                green: 9,
                red: 5,
            });
        }
        clean_road_recording(config, Encoding::Protobuf, 100);
    }
}

/// `tca.run` of a 3-lane ring of 20 cells with 4 vehicles 3 cells long.
fn long_meta() -> std::collections::BTreeMap<String, String> {
    let mut c = road(20, 4, 3, LaneChange::Symmetric, 1.0);
    c.extra.length = 3;
    run_meta_of(c)
}

/// Vehicles of 3 cells (fronts given): step 0, vehicle 0 at 6 (speed 2)
/// right behind vehicle 1 (9, standing) in road lane 0, vehicle 3 at 13
/// there too, vehicle 2 at 17 of road lane 1. Step 1: vehicle 0 changed to
/// road lane 1 (its body 4..6 free there, 6 empty cells behind its rear,
/// 8 ahead of its front) and drove on 3 cells.
fn long_lawful() -> Vec<tca_schema::State> {
    vec![
        lanes_state(0, &[6, 9, 17, 13], &[2, 0, 0, 0], &[0, 0, 1, 0]),
        lanes_state(1, &[9, 9, 17, 13], &[3, 0, 0, 0], &[1, 0, 1, 0]),
    ]
}

#[test]
fn long_vehicles_are_held_to_their_bodies() {
    let long = |states| crafted(long_meta(), states);
    let r = long(long_lawful());
    assert!(r.is_clean(), "{:?}", r.problems);
    let cases: Vec<(&str, Vec<tca_schema::State>, Kind, &str)> = vec![
        (
            "a change beside a body: vehicle 2's 6..8 overlaps cell 6",
            vec![
                lanes_state(0, &[6, 9, 8, 13], &[2, 0, 0, 0], &[0, 0, 1, 0]),
                lanes_state(1, &[6, 9, 13, 13], &[0, 0, 5, 0], &[1, 0, 1, 0]),
            ],
            Kind::LaneChange,
            "with its front at cell 6, beside a vehicle there (3 cells long)",
        ),
        (
            "a change with 5 empty cells behind its rear (look-back 5)",
            vec![
                lanes_state(0, &[6, 9, 18, 13], &[2, 0, 0, 0], &[0, 0, 1, 0]),
                lanes_state(1, &[9, 9, 18, 13], &[3, 0, 0, 0], &[1, 0, 1, 0]),
            ],
            Kind::LaneChange,
            "5 empty cells behind it there, not more than the look-back 5",
        ),
        (
            "bodies overlapping in road lane 0: fronts 9 and 11",
            vec![
                lanes_state(0, &[6, 9, 17, 13], &[2, 0, 0, 0], &[0, 0, 1, 0]),
                lanes_state(1, &[9, 9, 17, 11], &[3, 0, 0, 0], &[1, 0, 1, 0]),
            ],
            Kind::Ring,
            "vehicles 1 and 3 overlap in road lane 0, fronts 2 apart",
        ),
        (
            "a move past the leader's rear: vehicle 1 drives 3 with 2 empty cells to 12..14",
            vec![
                lanes_state(0, &[6, 9, 17, 14], &[2, 0, 0, 0], &[0, 0, 1, 0]),
                lanes_state(1, &[9, 12, 17, 15], &[3, 3, 0, 1], &[1, 0, 1, 0]),
            ],
            Kind::Gap,
            "moved 3 with a gap of 2 in its road lane",
        ),
    ];
    for (what, states, kind, says) in cases {
        let r = long(states);
        assert!(kinds(&r).contains(&kind), "{what}: {:?}", r.problems);
        let p = r.problems.iter().find(|p| p.kind == kind).unwrap();
        assert!(p.message.contains(says), "{what}: {p}");
    }
}
