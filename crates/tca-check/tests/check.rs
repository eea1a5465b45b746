//! `tca_check` on real recordings and on files that break one rule each.

mod common;

use std::borrow::Cow;
use std::io::Cursor;

use common::{Craft, craft, crafted, recording, report, run_meta, state};
use mcap::records::{MessageHeader, Record};
use tca_check::{Ending, Kind, Pass, Recovery, Report, Verifier, check};
use tca_record::Compression;

/// The kinds of problem found, each once.
fn kinds(r: &Report) -> Vec<Kind> {
    let mut k: Vec<Kind> = r.problems.iter().map(|p| p.kind).collect();
    k.dedup();
    k
}

fn clean(states: Vec<tca_schema::State>) -> Craft {
    Craft {
        run: Some(run_meta(10, 2)),
        states,
        summary: true,
    }
}

#[test]
fn real_recordings_are_clean() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let bytes = recording(400, 90, 120, compression, 8 << 10);
        let r = report(&bytes);
        assert!(r.is_clean(), "{compression:?}: {:?}", r.problems);
        assert_eq!(
            (r.states, r.last_step, r.vehicles, r.cells),
            (121, Some(120), Some(90), Some(400))
        );
        assert!(r.complete && r.interrupted == Some(false) && !r.recovered);
    }
}

#[test]
fn a_crafted_clean_file_is_clean() {
    // Two vehicles on 10 cells, vmax 2: 0 and 5 moving 0 then 2.
    let r = report(&craft(&clean(vec![
        state(0, 10, &[0, 5], &[0, 0]),
        state(1, 10, &[2, 7], &[2, 2]),
        state(2, 10, &[4, 9], &[2, 2]),
    ])));
    assert!(r.is_clean(), "{:?}", r.problems);
}

/// Two stopped vehicles on 10 cells at step 0, written field by field
/// (the first position and the gaps), so that they may break the ring's
/// rules.
fn raw(first_position: u32, gap: Vec<u32>) -> tca_schema::State {
    tca_schema::State {
        step: 0,
        cells: 10,
        first_position,
        gap,
        speed: vec![0, 0],
        ..Default::default()
    }
}

#[test]
fn every_rule_broken_is_named_with_its_step() {
    let cases: Vec<(&str, Vec<tca_schema::State>, Kind, u64)> = vec![
        (
            "speed above vmax",
            vec![state(0, 10, &[0, 5], &[0, 3])],
            Kind::Speed,
            0,
        ),
        (
            "a move longer than the gap",
            // Vehicle 0 has a gap of 2 and moves 4, behind its leader's move of 3.
            vec![
                state(0, 10, &[0, 3], &[0, 0]),
                state(1, 10, &[4, 6], &[4, 3]),
            ],
            Kind::Gap,
            1,
        ),
        (
            "overtaking",
            // Vehicle 0 jumps from 0 to 8, past vehicle 1 moving from 5 to 7.
            vec![
                state(0, 10, &[0, 5], &[0, 0]),
                state(1, 10, &[8, 7], &[2, 2]),
            ],
            Kind::Overtaking,
            1,
        ),
        (
            "a move that is not the speed",
            vec![
                state(0, 10, &[0, 5], &[0, 0]),
                state(1, 10, &[1, 5], &[2, 0]),
            ],
            Kind::Motion,
            1,
        ),
        (
            "a skipped step",
            vec![
                state(0, 10, &[0, 5], &[0, 0]),
                state(2, 10, &[0, 5], &[0, 0]),
            ],
            Kind::Continuity,
            2,
        ),
        (
            "a vehicle appearing",
            vec![
                state(0, 10, &[0, 5], &[0, 0]),
                state(1, 10, &[0, 3, 5], &[0, 0, 0]),
            ],
            Kind::Vehicles,
            1,
        ),
        (
            "a position out of range",
            vec![raw(12, vec![4, 4])],
            Kind::Ring,
            0,
        ),
        (
            "positions out of order (gaps that wrap twice)",
            vec![raw(0, vec![9, 9])],
            Kind::Ring,
            0,
        ),
        (
            "fewer positions than vehicles",
            vec![raw(0, vec![8])],
            Kind::Ring,
            0,
        ),
        (
            "a ring that changes size",
            vec![
                state(0, 10, &[0, 5], &[0, 0]),
                state(1, 12, &[0, 5], &[0, 0]),
            ],
            Kind::Ring,
            1,
        ),
    ];
    for (what, states, kind, step) in cases {
        let r = report(&craft(&clean(states)));
        let found = r.problems.iter().find(|p| p.kind == kind);
        let p = found.unwrap_or_else(|| panic!("{what}: no {kind:?} in {:?}", r.problems));
        assert_eq!(p.step, Some(step), "{what}: {p}");
        assert!(!p.to_string().is_empty());
    }
}

#[test]
fn metadata_problems_are_named() {
    let states = || vec![state(0, 10, &[0, 5], &[0, 0])];
    let r = report(&craft(&Craft {
        run: None,
        states: states(),
        summary: true,
    }));
    assert_eq!(kinds(&r), vec![Kind::Metadata]);
    assert!(
        r.problems[0].message.contains("no tca.run"),
        "{:?}",
        r.problems
    );

    let mut run = run_meta(10, 2);
    run.insert("schema_version".into(), "8".into());
    let r = crafted(run, states());
    assert!(
        r.problems
            .iter()
            .any(|p| p.message.contains("schema version 8")),
        "{:?}",
        r.problems
    );

    let mut run = run_meta(10, 2);
    run.insert("vmax".into(), "fast".into());
    run.insert("config".into(), "{".into());
    let r = crafted(run, states());
    let text: Vec<String> = r.problems.iter().map(|p| p.to_string()).collect();
    assert!(text.iter().any(|t| t.contains("vmax `fast`")), "{text:?}");
    assert!(
        text.iter().any(|t| t.contains("config is not JSON")),
        "{text:?}"
    );

    let r = crafted(run_meta(10, 3), states());
    assert_eq!(r.problems[0].kind, Kind::Vehicles, "{:?}", r.problems);

    let r = report(&craft(&Craft {
        run: Some(run_meta(10, 2)),
        states: states(),
        summary: false,
    }));
    assert!(
        r.problems
            .iter()
            .any(|p| p.message.contains("without tca.summary")),
        "{:?}",
        r.problems
    );
}

#[test]
fn a_file_from_another_tool_is_not_a_recording() {
    let bytes = tca_record::testing::one_message_mcap(
        ("demo.Pose", "jsonschema", b"{}"),
        ("/pose", "json"),
        None,
        b"{}",
    );
    let r = report(&bytes);
    assert!(
        r.problems
            .iter()
            .any(|p| p.message.contains("not a tca recording")),
        "{:?}",
        r.problems
    );
    assert!(r.problems.iter().any(|p| p.message.contains("no tca.run")));
    let r = report(b"this is not an MCAP file at all");
    assert_eq!(r.problems[0].kind, Kind::Format, "{:?}", r.problems);
}

#[test]
fn unknown_channel_ids_and_undecodable_messages() {
    let bytes = craft(&clean(vec![state(0, 10, &[0, 5], &[0, 0])]));
    let mut v = Verifier::new(10);
    let pass = tca_check::read_records(&bytes[..], &tca_check::ReadOptions::for_len(0), |rec| {
        v.record(&rec);
        std::ops::ControlFlow::Continue(())
    });
    assert_eq!(pass.ending, Ending::Complete);
    let header = |channel_id| MessageHeader {
        channel_id,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    v.record(&Record::Message {
        header: header(99),
        data: Cow::Borrowed(b"x"),
    });
    v.record(&Record::Message {
        header: header(99),
        data: Cow::Borrowed(b"x"),
    });
    // Channel 1 is /tca/state: a truncated varint does not decode.
    v.record(&Record::Message {
        header: header(1),
        data: Cow::Borrowed(&[0x08, 0xff]),
    });
    let r = v.finish(&pass);
    assert_eq!(r.counts.get("schema"), Some(&1), "{:?}", r.problems);
    assert!(
        r.problems
            .iter()
            .any(|p| p.message.contains("channel id 99"))
    );
    assert_eq!(r.counts.get("decode"), Some(&1), "{:?}", r.problems);
    assert_eq!(r.messages.get("#99"), Some(&2));
}

#[test]
fn problems_are_listed_up_to_the_cap_and_all_counted() {
    let states: Vec<_> = (0..30).map(|t| state(t, 10, &[0, 5], &[3, 3])).collect();
    let r = check(&craft(&clean(states))[..], 0, 5);
    assert_eq!(r.problems.len(), 5);
    // Every step: speeds above vmax 2; from step 1 on: moves of 0 at speed 3.
    assert_eq!(r.counts.get("speed"), Some(&30));
    assert_eq!(r.counts.get("motion"), Some(&29));
}

/// Recovers `bytes` into memory.
fn recover(bytes: &[u8]) -> (Vec<u8>, tca_check::RecoverReport, Pass) {
    let mut rec = Recovery::new(Cursor::new(Vec::new()), 4 << 10, "test").unwrap();
    let pass = tca_check::read_records(
        bytes,
        &tca_check::ReadOptions::for_len(bytes.len() as u64),
        |r| {
            rec.record(&r);
            std::ops::ControlFlow::Continue(())
        },
    );
    let (w, report) = rec.finish(&pass).unwrap();
    (w.into_inner(), report, pass)
}

#[test]
fn truncation_at_every_byte_is_reported_and_recovered() {
    let bytes = recording(120, 30, 60, Compression::Zstd, 1 << 10);
    let full = report(&bytes);
    assert!(full.is_clean());
    let mut recovered_steps = Vec::new();
    for cut in 0..bytes.len() {
        let part = &bytes[..cut];
        let r = report(part);
        assert!(!r.is_clean(), "cut at {cut} looks clean");
        assert!(
            r.problems.iter().any(|p| p.kind == Kind::Format),
            "cut at {cut}: {:?}",
            r.problems
        );
        if cut % 16 != 0 {
            continue;
        }
        let (fixed, rep, _) = recover(part);
        let again = report(&fixed);
        if rep.steps > 0 {
            assert!(
                again.is_clean(),
                "cut at {cut}: recovered copy: {:?}",
                again.problems
            );
            assert!(again.recovered && again.complete);
            assert_eq!(again.last_step, rep.last_step);
            assert_eq!(again.states, rep.steps);
        }
        recovered_steps.push(rep.steps);
    }
    // More of the file never gives fewer steps, and the end gives them all
    // once the data section is complete.
    assert!(
        recovered_steps.windows(2).all(|w| w[0] <= w[1]),
        "{recovered_steps:?}"
    );
    assert_eq!(recover(&bytes).1.steps, 61);
    assert!(recovered_steps.iter().any(|&s| s > 0 && s < 61));
}

#[test]
fn recovering_a_finished_file_keeps_everything() {
    let bytes = recording(200, 50, 40, Compression::Lz4, 2 << 10);
    let (fixed, rep, pass) = recover(&bytes);
    assert_eq!(pass.ending, Ending::Complete);
    assert!(rep.source_complete);
    assert_eq!((rep.steps, rep.last_step, rep.dropped), (41, Some(40), 0));
    let r = report(&fixed);
    assert!(r.is_clean(), "{:?}", r.problems);
    assert_eq!(r.messages, report(&bytes).messages);
    assert_eq!(r.interrupted, Some(false));
}

/// A `tca.run` of a newer schema version, or one that does not read as
/// the schema's record: `tca check` names it in one line and checks the
/// messages all the same; `tca recover` copies it as it is and says why.
#[test]
fn unreadable_run_records_are_named_by_check_and_recover() {
    let states = || vec![state(0, 10, &[0, 5], &[0, 0])];
    let cases = [
        (
            "schema_version",
            "8",
            "schema version 8 is not one this tca reads",
        ),
        (
            "scheme",
            "diagonal",
            "tca.run scheme `diagonal` is not an update scheme",
        ),
        (
            "config",
            r#"{"model":"vdr"}"#,
            "tca.run config does not match the schema",
        ),
    ];
    for (key, value, want) in cases {
        let mut run = run_meta(10, 2);
        run.insert(key.into(), value.into());
        let bytes = craft(&Craft {
            run: Some(run),
            states: states(),
            summary: true,
        });
        let r = report(&bytes);
        assert_eq!(kinds(&r), vec![Kind::Metadata], "{key}: {:?}", r.problems);
        assert_eq!(r.problems.len(), 1, "{key}: {:?}", r.problems);
        assert!(r.problems[0].message.starts_with(want), "{:?}", r.problems);
        assert_eq!(r.states, 1);

        let (copy, rep, _) = recover(&bytes);
        assert!(
            rep.run_problem.as_deref().unwrap().starts_with(want),
            "{rep:?}"
        );
        assert_eq!(rep.steps, 1);
        assert!(report(&copy).problems[0].message.starts_with(want));
    }
    // A clean record leaves nothing to say.
    let bytes = craft(&clean(states()));
    assert_eq!(recover(&bytes).1.run_problem, None);
}

/// Vehicles of L cells (tca.run's `length`): fronts closer than L overlap,
/// and a move must stay within the space gap, the recorded gap minus L - 1.
#[test]
fn long_vehicles_must_not_overlap_nor_move_past_their_space_gap() {
    let long = |states: Vec<tca_schema::State>| Craft {
        run: Some(common::run_meta_of(tca_sim::Config {
            cells: 12,
            vehicles: 2,
            vmax: 2,
            extra: tca_sim::ExtraParams {
                length: 3,
                ..tca_sim::ExtraParams::default()
            },
            ..tca_sim::Config::normal_conditions()
        })),
        states,
        summary: true,
    };
    // Fronts 0 and 5: a space gap of 2; both move 2.
    let ok = report(&craft(&long(vec![
        state(0, 12, &[0, 5], &[0, 0]),
        state(1, 12, &[2, 7], &[2, 2]),
    ])));
    assert!(ok.is_clean(), "{:?}", ok.problems);
    // Fronts 0 and 2 overlap vehicles 3 cells long.
    let r = report(&craft(&long(vec![state(0, 12, &[0, 2], &[0, 0])])));
    assert_eq!(kinds(&r), vec![Kind::Ring], "{:?}", r.problems);
    assert!(
        r.problems[0].message.contains("overlap"),
        "{:?}",
        r.problems
    );
    // Fronts 0 and 4: a space gap of 1, but vehicle 0 moves 2 (its leader 2,
    // so the fronts stay 4 apart and nobody overtakes).
    let r = report(&craft(&long(vec![
        state(0, 12, &[0, 4], &[0, 0]),
        state(1, 12, &[2, 6], &[2, 2]),
    ])));
    assert_eq!(kinds(&r), vec![Kind::Gap], "{:?}", r.problems);
}

/// The brake-light model: its states carry one light per vehicle, a light
/// is on exactly when the vehicle braked (slower than before) and off only
/// if it lost at most the noise's one cell/s; and a move beyond the gap
/// into the room the leader leaves is its anticipation, not a problem.
#[test]
fn brake_light_recordings_are_held_to_their_own_rules() {
    let run = common::run_meta_of(tca_sim::Config {
        model: tca_sim::Model::BrakeLight,
        cells: 30,
        vehicles: 2,
        vmax: 5,
        ..tca_sim::Config::normal_conditions()
    });
    let lit = |step, x: &[u32], v: &[u8], brake: &[u8]| {
        let mut s = state(step, 30, x, v);
        s.brake = brake.to_vec();
        s
    };
    let bl = |states| Craft {
        run: Some(run.clone()),
        states,
        summary: true,
    };
    // Vehicle 0 (gap 3) anticipates and moves 4 while its leader moves 5;
    // vehicle 1 then brakes from 5 to 3 with its light on.
    let fine = vec![
        lit(0, &[0, 4], &[4, 5], &[0, 0]),
        lit(1, &[4, 9], &[4, 5], &[0, 0]),
        lit(2, &[7, 12], &[3, 3], &[0, 1]),
    ];
    let r = report(&craft(&bl(fine.clone())));
    assert!(r.is_clean(), "{:?}", r.problems);
    // Lit without braking, off after braking by two, missing, not 0/1.
    let cases = [
        (1, 0, vec![1, 0], "lit at 4 after 4"),
        (2, 0, vec![0, 0], "off at 3 after 5"),
        (1, 0, vec![], "0 brake lights for 2 vehicles"),
        (1, 0, vec![0, 2], "not 0 or 1"),
    ];
    for (step, _, brake, want) in cases {
        let mut states = fine.clone();
        states[step].brake = brake;
        let r = report(&craft(&bl(states)));
        assert_eq!(kinds(&r), vec![Kind::Lights], "{want}: {:?}", r.problems);
        assert!(r.problems[0].message.contains(want), "{:?}", r.problems);
    }
    // Lights in a recording of a model without them.
    let mut states = fine;
    states.iter_mut().for_each(|s| s.brake.clear());
    states[1].brake = vec![0, 0];
    let r = report(&craft(&clean_of(states)));
    // And for such a model the anticipating move breaks the gap rule.
    assert_eq!(kinds(&r), vec![Kind::Lights, Kind::Gap], "{:?}", r.problems);
}

fn clean_of(states: Vec<tca_schema::State>) -> Craft {
    Craft {
        run: Some(common::run_meta_of(tca_sim::Config {
            cells: 30,
            vehicles: 2,
            vmax: 5,
            ..tca_sim::Config::normal_conditions()
        })),
        states,
        summary: true,
    }
}
