//! Rings of several road lanes (schema version 6): the identities the
//! recorder gives the vehicles follow them through their lane changes,
//! and a recording read back holds every step of an independent run in
//! identity order, with each vehicle's road lane, in both encodings.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::atomic::AtomicBool;

use tca_record::{Encoding, Identities, Options, Recorder, RoadOutcome, RunInfo, record_road};
use tca_schema::{MessageEncoding, State, metadata, topic};
use tca_sim::{Config, LaneChange, Model, MultiLane, RoadVisitor, RuleSet, Schedule};

fn config(lanes: u32, mode: LaneChange, p_change: f64) -> Config {
    Config {
        model: Model::Vdr,
        cells: 300,
        vehicles: 170,
        vmax: 5,
        p0: Schedule::constant(0.5),
        p: Schedule::constant(0.2),
        seed: 5,
        extra: tca_sim::ExtraParams::multi_lane(lanes, mode, p_change),
        ..Config::normal_conditions()
    }
}

/// Each step's configuration by identity: (position, speed, road lane).
type Steps = Vec<Vec<(u32, u8, u8)>>;

/// Runs `steps` steps, following identities, and checks on the way that
/// every vehicle moved by its speed along one road lane after changing at
/// most one road lane, into a cell that was empty in that road lane, and
/// that the changes counted are the road's.
struct Follow {
    steps: u64,
}

impl RoadVisitor for Follow {
    type Output = (Steps, u64);
    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> (Steps, u64) {
        let mut ids = Identities::new(&road);
        let snap = |ids: &Identities| -> Vec<(u32, u8, u8)> {
            let v = ids.view();
            (0..v.positions.len())
                .map(|i| (v.positions[i], v.speeds[i], ids.lanes()[i]))
                .collect()
        };
        let cells = road.lanes()[0].cells();
        let mut out = vec![snap(&ids)];
        let mut total = 0;
        for _ in 0..self.steps {
            road.step();
            ids.update(&road);
            let (before, now) = (out.last().unwrap().clone(), snap(&ids));
            let mut changes = 0;
            for (i, (&(x, _, a), &(y, v, b))) in before.iter().zip(&now).enumerate() {
                assert!(a.abs_diff(b) <= 1, "vehicle {i}: road lane {a} to {b}");
                assert_eq!((x + u32::from(v)) % cells, y, "vehicle {i}");
                if a != b {
                    changes += 1;
                    // The cell beside was empty before the change.
                    assert!(
                        !before.iter().any(|&(p, _, l)| p == x && l == b),
                        "vehicle {i} changed into a taken cell"
                    );
                }
            }
            assert_eq!(changes, road.lane_changes());
            total += changes;
            // One vehicle per cell of each road lane.
            let mut cells_taken: Vec<(u8, u32)> = now.iter().map(|&(x, _, l)| (l, x)).collect();
            cells_taken.sort_unstable();
            assert!(cells_taken.windows(2).all(|w| w[0] != w[1]));
            out.push(now);
        }
        (out, total)
    }
}

#[test]
fn identities_follow_the_vehicles_through_their_lane_changes() {
    for (lanes, mode, p_change) in [
        (2, LaneChange::Symmetric, 1.0),
        (3, LaneChange::Symmetric, 0.7),
        (4, LaneChange::Asymmetric, 1.0),
        (3, LaneChange::Asymmetric, 0.3),
    ] {
        let (_, changes) = config(lanes, mode, p_change)
            .with_road(Follow { steps: 150 })
            .unwrap();
        assert!(changes > 50, "{lanes} {mode:?}: only {changes} changes");
    }
}

/// A recording of the road: its bytes and how it ended.
struct Record {
    opts: Options,
    steps: u64,
}

impl RoadVisitor for Record {
    type Output = (Vec<u8>, RoadOutcome);
    fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Self::Output {
        let config = config(3, LaneChange::Symmetric, 0.7);
        let info = RunInfo::for_tests(config, 10, self.steps - 10);
        let mut rec = Recorder::new(Cursor::new(Vec::new()), &self.opts, &info).unwrap();
        let stop = AtomicBool::new(false);
        let out = record_road(&mut rec, &mut road, (10, self.steps - 10), &stop, |_| {}).unwrap();
        let bytes = rec.finish(&out.outcome.summary()).unwrap().into_inner();
        (bytes, out)
    }
}

#[test]
fn a_recording_holds_every_step_by_identity_with_its_road_lanes() {
    let c = config(3, LaneChange::Symmetric, 0.7);
    let (want, _) = c.with_road(Follow { steps: 60 }).unwrap();
    for (encoding, enc) in [
        (Encoding::Protobuf, MessageEncoding::Protobuf),
        (Encoding::Json, MessageEncoding::Json),
    ] {
        let opts = Options {
            encoding,
            ring_every: 3,
            chunk_size: 16 << 10,
            ..Options::default()
        };
        let (bytes, out) = c.with_road(Record { opts, steps: 60 }).unwrap();
        assert!(!out.outcome.interrupted);
        assert_eq!(out.lanes.densities.len(), 3);
        let mut states = Vec::new();
        let mut checkpoints = 0;
        let mut points = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            match m.channel.topic.as_str() {
                topic::STATE => {
                    let mut s = State::default();
                    tca_schema::decode_state(enc, &m.data, &mut s).unwrap();
                    states.push(s);
                }
                topic::CHECKPOINT => {
                    let c = tca_schema::decode_checkpoint(enc, &m.data).unwrap();
                    assert_eq!(c.road_lane_streams, vec![1, 1, 1]);
                    assert_eq!((c.sequential.len(), c.lane_change.len()), (96, 32));
                    checkpoints += 1;
                }
                topic::RING => points += 1,
                _ => {}
            }
        }
        assert!(checkpoints > 0 && points == 21, "{checkpoints} {points}");
        assert_eq!(states.len(), want.len());
        for (s, w) in states.iter().zip(&want) {
            s.validate().unwrap();
            let x = s.positions().unwrap();
            let got: Vec<(u32, u8, u8)> = (0..x.len())
                .map(|i| (x[i], s.speed[i], s.lane[i]))
                .collect();
            assert_eq!(&got, w, "step {}", s.step);
        }
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let run = summary
            .metadata_indexes
            .iter()
            .map(|i| mcap::read::metadata(&bytes, i).unwrap())
            .find(|m| m.name == metadata::RUN)
            .unwrap();
        let meta: BTreeMap<String, String> = run.metadata;
        let parsed = tca_schema::run::RunMetadata::from_metadata(&meta).unwrap();
        assert_eq!(parsed.config.road_lanes(), 3);
        let rules = parsed.config.lane_change().unwrap();
        assert_eq!(
            (rules.ell_plus, rules.ell_o_back, rules.p_change),
            (1, 5, 0.7)
        );
        assert_eq!(tca_record::sim_config(&parsed.config), Some(c.clone()));
    }
}
