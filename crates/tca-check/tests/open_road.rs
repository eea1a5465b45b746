//! `tca_check` on open roads, where N varies and vehicles are matched by
//! identity, and on recordings of schema version 1.

mod common;

use std::io::Cursor;
use std::sync::atomic::AtomicBool;

use common::{crafted, report, run_meta};
use tca_check::Kind;
use tca_record::{Encoding, Options, Recorder, record_run};
use tca_schema::State;
use tca_sim::{Config, ExtraParams, Model, OpenRoad};

fn open_run(encoding: Encoding) -> Vec<u8> {
    open_run_of(encoding, 5, 1)
}

/// A recorded VDR open road of vehicles `length` cells long.
fn open_run_of(encoding: Encoding, vmax: u32, length: u32) -> Vec<u8> {
    let config = Config {
        model: Model::Vdr,
        cells: 300,
        vehicles: 30,
        vmax,
        seed: 4,
        extra: ExtraParams {
            open: Some(OpenRoad {
                alpha: 0.7,
                beta: 0.6,
            }),
            length,
            ..ExtraParams::default()
        },
        ..Config::normal_conditions()
    };
    let info = common::run_info(config.clone(), 500);
    let opts = Options {
        encoding,
        background: false,
        ..Options::default()
    };
    let mut ring = config.build().unwrap();
    let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts, &info).unwrap();
    let outcome = record_run(&mut rec, &mut ring, 0, 500, &AtomicBool::new(false), |_| {}).unwrap();
    rec.finish(&outcome.summary()).unwrap().into_inner()
}

#[test]
fn recorded_open_roads_are_clean() {
    for encoding in [Encoding::Protobuf, Encoding::Json] {
        let r = report(&open_run(encoding));
        assert!(r.is_clean(), "{encoding:?}: {:?}", r.problems);
        assert!(r.open);
        assert_eq!((r.states, r.vehicles), (501, Some(30)));
    }
}

#[test]
fn recorded_open_roads_of_long_vehicles_are_clean() {
    // The front vehicle's gap reaches the road's end, where no leader's
    // body takes L - 1 of the cells: it may use all of it.
    let r = report(&open_run_of(Encoding::Protobuf, 20, 5));
    assert!(r.is_clean(), "{:?}", r.problems);
    assert_eq!(r.states, 501);
}

#[test]
fn schema_version_1_recordings_are_still_clean() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/schema-v1"
    );
    for name in ["ring-protobuf.mcap", "ring-json.mcap"] {
        let bytes = std::fs::read(format!("{dir}/{name}")).unwrap();
        let r = report(&bytes);
        assert!(r.is_clean(), "{name}: {:?}", r.problems);
        assert!(!r.open);
        assert_eq!((r.states, r.vehicles, r.cells), (101, Some(30), Some(200)));
    }
}

/// `tca.run` of an open road of 10 cells, starting with `vehicles`, vmax 2.
fn open_meta(vehicles: usize) -> std::collections::BTreeMap<String, String> {
    open_meta_of(Model::Vdr, vehicles)
}

/// `tca.run` of `model` on an open road of 10 cells, starting with
/// `vehicles`, vmax 2.
fn open_meta_of(model: Model, vehicles: usize) -> std::collections::BTreeMap<String, String> {
    common::run_meta_of(Config {
        model,
        cells: 10,
        vehicles: vehicles as u64,
        vmax: 2,
        extra: ExtraParams {
            open: Some(OpenRoad {
                alpha: 0.5,
                beta: 0.5,
            }),
            ..ExtraParams::default()
        },
        ..Config::normal_conditions()
    })
}

fn road(step: u64, x: &[u32], v: &[u8], next_id: u64, exits: &[u8]) -> State {
    let mut s = State::default();
    s.fill_open(step, 10, x, v, next_id, exits);
    s
}

/// Step 0: identities 1 at cell 3 and 0 at cell 8. Step 1: both move 1.
/// Step 2: 0 leaves from cell 9 at speed 2, 1 moves 2, 2 enters.
fn clean_road() -> Vec<State> {
    vec![
        road(0, &[3, 8], &[0, 0], 2, &[]),
        road(1, &[4, 9], &[1, 1], 2, &[]),
        road(2, &[0, 6], &[0, 2], 3, &[2]),
    ]
}

#[test]
fn a_crafted_open_road_is_clean() {
    let r = crafted(open_meta(2), clean_road());
    assert!(r.is_clean(), "{:?}", r.problems);
}

#[test]
fn every_open_road_rule_broken_is_named_with_its_step() {
    let with = |last: State| {
        let mut s = clean_road();
        s[2] = last;
        s
    };
    let cases: Vec<(&str, Vec<State>, Kind, &str)> = vec![
        (
            "a vehicle that appears without entering",
            with(road(2, &[0, 6], &[0, 2], 2, &[2])),
            Kind::Vehicles,
            "2 vehicles after 2, but 0 entered and 1 left",
        ),
        (
            "a vehicle that vanishes without leaving",
            with(road(2, &[0, 6], &[0, 2], 3, &[])),
            Kind::Vehicles,
            "2 vehicles after 2, but 1 entered and 0 left",
        ),
        (
            "identities that go back",
            with(road(2, &[6], &[2], 1, &[2])),
            Kind::Vehicles,
            "identities go back",
        ),
        (
            "an entrant away from the entry",
            with(road(2, &[1, 6], &[1, 2], 3, &[2])),
            Kind::Vehicles,
            "entrant 2 at cell 1 with speed 1",
        ),
        (
            "a leaver short of the end",
            with(road(2, &[0, 6], &[0, 2], 3, &[0])),
            Kind::Motion,
            "vehicle 0 left the road from cell 9 at speed 0",
        ),
        (
            "a leaver faster than vmax",
            with(road(2, &[0, 6], &[0, 2], 3, &[3])),
            Kind::Speed,
            "left the road at 3",
        ),
        (
            "a survivor that does not move by its speed",
            with(road(2, &[0, 5], &[0, 2], 3, &[2])),
            Kind::Motion,
            "vehicle 1 moved 1 at speed 2",
        ),
        (
            "a survivor that goes back",
            with(road(2, &[0, 2], &[0, 0], 3, &[2])),
            Kind::Motion,
            "vehicle 1 went back from cell 4 to 2",
        ),
        (
            "gaps that stop short of the road's end",
            with(State {
                step: 2,
                cells: 10,
                first_position: 0,
                gap: vec![5, 2],
                speed: vec![0, 2],
                open: true,
                next_id: 3,
                exit_speed: vec![2],
                ..State::default()
            }),
            Kind::Ring,
            "do not end at the end of the open road",
        ),
        (
            "a ring among open-road states",
            with(common::state(2, 10, &[0, 6], &[0, 2])),
            Kind::Ring,
            "a ring, tca.run describes an open road",
        ),
    ];
    for (what, states, kind, text) in cases {
        let r = crafted(open_meta(2), states);
        let p = r
            .problems
            .iter()
            .find(|p| p.kind == kind)
            .unwrap_or_else(|| panic!("{what}: no {kind:?} in {:?}", r.problems));
        assert_eq!(p.step, Some(2), "{what}: {p}");
        assert!(p.message.contains(text), "{what}: {p}");
    }
}

#[test]
fn an_open_road_under_a_ring_config_is_named() {
    let r = crafted(run_meta(10, 2), clean_road());
    let p = r.problems.iter().find(|p| p.kind == Kind::Ring).unwrap();
    assert!(
        p.message.contains("an open road, tca.run describes a ring"),
        "{p}"
    );
}

/// Under sequential update several vehicles may leave in one step: they
/// are matched front first with the vehicles of the step before.
#[test]
fn several_leavers_in_a_step_are_matched_front_first() {
    let meta = || open_meta_of(Model::EmmerichRank, 2);
    let run = |exits: &[u8]| {
        crafted(
            meta(),
            vec![
                road(0, &[8, 9], &[2, 2], 2, &[]),
                road(1, &[], &[], 2, exits),
            ],
        )
    };
    let r = run(&[2, 2]);
    assert!(r.is_clean(), "{:?}", r.problems);
    // The second leaver (identity 1, at cell 8) cannot leave at speed 1.
    let r = run(&[2, 1]);
    let p = r.problems.iter().find(|p| p.kind == Kind::Motion).unwrap();
    assert!(
        p.message
            .contains("vehicle 1 left the road from cell 8 at speed 1"),
        "{p}"
    );
}
