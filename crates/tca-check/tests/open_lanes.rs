//! `tca_check` on open roads of several road lanes (schema version 7):
//! real recordings check clean (entries, exits and lane changes seen),
//! and a corrupted step (an entrant off the entrance or with another
//! identity, a vehicle that vanished or left short of the end, an unsafe
//! change, an overtake within a road lane, a leaver from a road lane that
//! does not exist, a list out of order, identities missing or repeated)
//! is named with its kind and step.

mod common;

use common::{clean_road_recording, crafted, run_meta_of, states};
use tca_check::Kind;
use tca_record::Encoding;
use tca_schema::State;
use tca_sim::{Config, LaneChange, OpenRoad};

/// Road lane 1's first identity.
const S: u64 = 1 << tca_sim::multilane::ID_LANE_SHIFT;

fn road(cells: u64, vehicles: u64, lanes: u32, mode: LaneChange, length: u32) -> Config {
    Config {
        cells,
        vehicles,
        vmax: 5,
        seed: 11,
        extra: tca_sim::ExtraParams {
            open: Some(OpenRoad {
                alpha: 0.7,
                beta: 0.8,
            }),
            length,
            ..tca_sim::ExtraParams::multi_lane(lanes, mode, 1.0)
        },
        ..Config::normal_conditions()
    }
}

#[test]
fn real_multi_lane_open_road_recordings_are_clean() {
    for (lanes, mode, length, encoding) in [
        (2, LaneChange::Symmetric, 1, Encoding::Protobuf),
        (3, LaneChange::Asymmetric, 2, Encoding::Json),
        (3, LaneChange::Symmetric, 3, Encoding::Protobuf),
    ] {
        let config = road(200, 30 * u64::from(lanes), lanes, mode, length);
        let bytes = clean_road_recording(config, encoding, 150);
        // The checks saw entries, exits and lane changes in every road lane.
        let all = states(&bytes, encoding);
        let (mut changes, mut entries, mut exits) = (0, vec![0; lanes as usize], 0);
        for w in all.windows(2) {
            let lane_of =
                |s: &State, id: u64| s.id.iter().position(|&i| i == id).map(|j| s.lane[j]);
            for (j, &id) in w[1].id.iter().enumerate() {
                match lane_of(&w[0], id) {
                    Some(l) => changes += usize::from(l != w[1].lane[j]),
                    None => entries[usize::from(w[1].lane[j])] += 1,
                }
            }
            exits += w[1].exit_id.len();
        }
        assert!(changes > 20, "{lanes} {mode:?}: {changes} lane changes");
        assert!(entries.iter().all(|&e| e > 5), "{entries:?}");
        assert!(exits > 10, "{exits} exits");
    }
}

#[test]
fn empty_multi_lane_open_roads_check_clean() {
    // One that starts empty fills up; one with no entrance drains: both
    // record steps with no vehicle on the road, still of several road lanes.
    let filling = road(100, 0, 2, LaneChange::Symmetric, 1);
    let mut draining = road(100, 40, 3, LaneChange::Asymmetric, 1);
    draining.extra.open = Some(OpenRoad {
        alpha: 0.0,
        beta: 1.0,
    });
    for (config, encoding) in [(filling, Encoding::Protobuf), (draining, Encoding::Json)] {
        let bytes = clean_road_recording(config.clone(), encoding, 120);
        let all = states(&bytes, encoding);
        let empty = all.iter().filter(|s| s.speed.is_empty()).count();
        assert!(empty > 0, "no empty step");
        assert!(
            all.iter()
                .all(|s| s.lane_next_id.len() == config.extra.road_lanes as usize),
            "every step names each road lane's next identity"
        );
        // The vehicles that came or went were seen coming or going.
        let (first, last) = (all[0].speed.len(), all[120].speed.len());
        assert!(first != last, "{first} vehicles at the start and the end");
    }
}

/// An open road of 2 road lanes of 20 cells, vmax 5, look-back 5.
fn meta() -> std::collections::BTreeMap<String, String> {
    run_meta_of(road(20, 3, 2, LaneChange::Symmetric, 1))
}

/// A state of the road: `x`, `v`, `lanes` and `ids` in the order listed,
/// each road lane's next identity, the leavers (speed, road lane, identity).
fn open_state(
    step: u64,
    (x, v, lanes, ids): (&[u32], &[u8], &[u8], &[u64]),
    next: [u64; 2],
    exits: &[(u8, u8, u64)],
) -> State {
    let mut s = State::default();
    s.fill_from_positions(step, 20, x, v);
    s.open = true;
    s.lane = lanes.to_vec();
    s.id = ids.to_vec();
    s.lane_next_id = next.to_vec();
    for &(v, l, id) in exits {
        s.exit_speed.push(v);
        s.exit_lane.push(l);
        s.exit_id.push(id);
    }
    s
}

/// Step 0: in road lane 0 vehicle 1 at cell 9 (speed 2) right behind
/// vehicle 0 (cell 10, standing), in road lane 1 vehicle S at cell 18
/// (speed 3). Step 1: vehicle 1 changed to road lane 1 (9 empty cells
/// behind it there, more than the look-back 5; 8 ahead) and drove 3 cells,
/// vehicle S left past the end, vehicle 0 moved one cell, and vehicle 2
/// entered road lane 0.
fn lawful() -> Vec<State> {
    vec![
        open_state(
            0,
            (&[9, 10, 18], &[2, 0, 3], &[0, 0, 1], &[1, 0, S]),
            [2, S + 1],
            &[],
        ),
        open_state(
            1,
            (&[0, 11, 12], &[0, 1, 3], &[0, 0, 1], &[2, 0, 1]),
            [3, S + 1],
            &[(3, 1, S)],
        ),
    ]
}

#[test]
fn a_lawful_crafted_open_road_step_is_clean() {
    let r = crafted(meta(), lawful());
    assert!(r.is_clean(), "{:?}", r.problems);
}

#[test]
fn corrupted_open_road_steps_are_named() {
    let with = |f: &dyn Fn(&mut Vec<State>)| {
        let mut s = lawful();
        f(&mut s);
        s
    };
    // Steps 0 and 1 of `lawful` with other vehicles (the same next
    // identities and leaver).
    let step0 = |x: &[u32], v: &[u8], lanes: &[u8], ids: &[u64]| {
        open_state(0, (x, v, lanes, ids), [2, S + 1], &[])
    };
    let step1 = |x: &[u32], v: &[u8], lanes: &[u8], ids: &[u64]| {
        open_state(1, (x, v, lanes, ids), [3, S + 1], &[(3, 1, S)])
    };
    let cases: Vec<(&str, Vec<State>, Kind, &str)> = vec![
        (
            "an entrant off the entrance",
            with(&|s| s[1] = step1(&[1, 11, 12], &[0, 1, 3], &[0, 0, 1], &[2, 0, 1])),
            Kind::Vehicles,
            "entrant 2 at cell 1 of road lane 0 with speed 0, not at cell 0 standing",
        ),
        (
            "an entrant with another identity",
            with(&|s| s[1] = step1(&[0, 11, 12], &[0, 1, 3], &[0, 0, 1], &[5, 0, 1])),
            Kind::Vehicles,
            "entrant 5 in road lane 0, whose next identity was 2",
        ),
        (
            "an entrant in road lane 1 with road lane 0's identity",
            with(&|s| s[1] = step1(&[11, 0, 12], &[1, 0, 3], &[0, 1, 1], &[0, 2, 1])),
            Kind::Vehicles,
            "entrant 2 in road lane 1, whose next identity was 281474976710657",
        ),
        (
            "a next identity that does not count the entrant",
            with(&|s| s[1].lane_next_id[0] = 2),
            Kind::Vehicles,
            "road lane 0's next identity 2 after 2, but 1 entered",
        ),
        (
            "a next identity at the end of the range",
            with(&|s| s[0].lane_next_id[0] = u64::MAX),
            Kind::Vehicles,
            "entrant 2 in road lane 0, whose next identity was 18446744073709551615",
        ),
        (
            "a vehicle that vanished without leaving",
            with(&|s| {
                s[1].exit_speed.clear();
                s[1].exit_lane.clear();
                s[1].exit_id.clear();
            }),
            Kind::Vehicles,
            "vehicle 281474976710656 vanished from road lane 1 without leaving",
        ),
        (
            "a vehicle that left short of the end",
            with(&|s| s[0] = step0(&[9, 10, 14], &[2, 0, 3], &[0, 0, 1], &[1, 0, S])),
            Kind::Motion,
            "vehicle 281474976710656 left the road from cell 14 at speed 3, short of the end at cell 20",
        ),
        (
            "a leaver from a road lane that does not exist",
            with(&|s| s[1].exit_lane[0] = 2),
            Kind::LaneChange,
            "a vehicle left from road lane 2, beyond the 2 road lanes",
        ),
        (
            "an unsafe change: 4 empty cells behind, look-back 5",
            with(&|s| {
                s[0] = step0(&[4, 5, 18], &[2, 0, 3], &[0, 0, 1], &[1, 0, S]);
                s[1] = step1(&[0, 6, 7], &[0, 1, 3], &[0, 0, 1], &[2, 0, 1]);
            }),
            Kind::LaneChange,
            "changed from road lane 0 to 1 at cell 4 with 4 empty cells behind it there, not more than the look-back 5",
        ),
        (
            "a list out of order",
            with(&|s| s[1] = step1(&[11, 0, 12], &[1, 0, 3], &[0, 0, 1], &[0, 2, 1])),
            Kind::Vehicles,
            "not road lane by road lane in driving order",
        ),
        (
            "identities missing",
            with(&|s| s[1].id.clear()),
            Kind::Ring,
            "0 identities given but 3 vehicles",
        ),
        (
            "an identity given twice",
            with(&|s| s[1].id[2] = 0),
            Kind::Vehicles,
            "identity 0 given to two vehicles",
        ),
    ];
    for (what, states, kind, says) in cases {
        let r = crafted(meta(), states);
        let p = r.problems.iter().find(|p| p.kind == kind);
        let p = p.unwrap_or_else(|| panic!("{what}: {:?}", r.problems));
        assert_eq!(p.step, Some(1), "{what}: {p}");
        assert!(p.message.contains(says), "{what}: {p}");
    }
}

/// An overtake within a road lane: vehicle 1 at cell 5 jumps from behind
/// vehicle 0 (cell 7) to cell 9 while vehicle 0 moves one cell.
#[test]
fn an_overtake_within_a_road_lane_is_named() {
    let states = vec![
        open_state(0, (&[5, 7], &[1, 0], &[0, 0], &[1, 0]), [2, S], &[]),
        open_state(1, (&[8, 9], &[1, 4], &[0, 0], &[0, 1]), [2, S], &[]),
    ];
    let r = crafted(meta(), states);
    for (kind, says) in [
        (
            Kind::Overtaking,
            "vehicle 1 moved 4 past its leader in its road lane, vehicle 0, 2 cells ahead",
        ),
        (Kind::Gap, "vehicle 1 moved 4 with a gap of 1"),
    ] {
        let p = r.problems.iter().find(|p| p.kind == kind);
        let p = p.unwrap_or_else(|| panic!("{kind:?}: {:?}", r.problems));
        assert_eq!(p.step, Some(1), "{p}");
        assert!(p.message.contains(says), "{p}");
    }
}
