//! Recordings for the tests: real runs recorded into memory, and
//! hand-made files that break one rule at a time.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::atomic::AtomicBool;

use mcap::records::{MessageHeader, Metadata};
use prost::Message as _;
use tca_check::{Report, check};
use tca_record::{Compression, Encoding, Options, Recorder, RoadOutcome, RunInfo, record_run};
use tca_schema::{MessageEncoding, Metrics, State, metadata, schema_name, topic};
use tca_sim::{Config, Model, MultiLane, RoadVisitor, RuleSet};

/// A finished recording of a small VDR run.
pub fn recording(
    cells: u64,
    vehicles: u64,
    steps: u64,
    compression: Compression,
    chunk: u64,
) -> Vec<u8> {
    recording_of(cells, vehicles, steps, compression, chunk, None)
}

/// The open road of [`recording_of`]'s open-road recordings.
pub const OPEN: tca_sim::OpenRoad = tca_sim::OpenRoad {
    alpha: 0.5,
    beta: 0.5,
};

/// A finished recording of a small VDR run, on `open` road if given.
pub fn recording_of(
    cells: u64,
    vehicles: u64,
    steps: u64,
    compression: Compression,
    chunk: u64,
    open: Option<tca_sim::OpenRoad>,
) -> Vec<u8> {
    let config = Config {
        model: Model::Vdr,
        cells,
        vehicles,
        seed: 9,
        extra: tca_sim::ExtraParams {
            open,
            ..tca_sim::ExtraParams::default()
        },
        ..Config::normal_conditions()
    };
    let info = RunInfo {
        command_line: vec!["tca".into(), "run".into()],
        ..run_info(config.clone(), steps)
    };
    let opts = Options {
        compression,
        chunk_size: chunk,
        ring_every: 5,
        spacetime_every: 7,
        spacetime_rows: 8,
        ..Options::default()
    };
    let mut ring = config.build().unwrap();
    let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts, &info).unwrap();
    let stop = AtomicBool::new(false);
    let outcome = record_run(&mut rec, &mut ring, 0, steps, &stop, |_| {}).unwrap();
    rec.finish(&outcome.summary()).unwrap().into_inner()
}

/// What a hand-made file contains.
pub struct Craft {
    pub run: Option<BTreeMap<String, String>>,
    pub states: Vec<State>,
    pub summary: bool,
}

/// `tca.run` of a ring of `cells` cells, `vehicles` vehicles, vmax 2, as
/// the recorder writes it.
pub fn run_meta(cells: u32, vehicles: usize) -> BTreeMap<String, String> {
    run_meta_of(Config {
        cells: u64::from(cells),
        vehicles: vehicles as u64,
        vmax: 2,
        ..Config::normal_conditions()
    })
}

/// What the recorder is told of a test run of `config`: `steps` steps
/// without warm-up, by a tool named `tca` of version `test`.
pub fn run_info(config: Config, steps: u64) -> RunInfo {
    RunInfo::for_tests(config, 0, steps)
}

/// `tca.run` of `config`, as the recorder writes it.
pub fn run_meta_of(config: Config) -> BTreeMap<String, String> {
    let info = run_info(config, 0);
    tca_record::run_metadata(&Options::default(), None, &info).to_metadata()
}

/// A state from positions and speeds.
pub fn state(step: u64, cells: u32, x: &[u32], v: &[u8]) -> State {
    let mut s = State::default();
    s.fill_from_positions(step, cells, x, v);
    s
}

/// Writes `c` as a protobuf recording with the tca schemas, one metrics
/// message per state.
pub fn craft(c: &Craft) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let s = w
        .add_schema(schema_name::STATE, "protobuf", tca_schema::STATE_DESCRIPTOR)
        .unwrap();
    let m = w
        .add_schema(
            schema_name::METRICS,
            "protobuf",
            tca_schema::METRICS_DESCRIPTOR,
        )
        .unwrap();
    let sc = w
        .add_channel(s, topic::STATE, "protobuf", &BTreeMap::new())
        .unwrap();
    let mc = w
        .add_channel(m, topic::METRICS, "protobuf", &BTreeMap::new())
        .unwrap();
    if let Some(run) = &c.run {
        w.write_metadata(&Metadata {
            name: metadata::RUN.into(),
            metadata: run.clone(),
        })
        .unwrap();
    }
    for (i, st) in c.states.iter().enumerate() {
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: i as u32,
            log_time: st.step * 1_000_000_000,
            publish_time: st.step * 1_000_000_000,
        };
        w.write_to_known_channel(&header(sc), &st.encode_to_vec())
            .unwrap();
        let metrics = Metrics {
            step: st.step,
            vehicles: st.speed.len() as u32,
            ..Metrics::default()
        };
        w.write_to_known_channel(&header(mc), &metrics.encode_to_vec())
            .unwrap();
    }
    if c.summary {
        let last = c
            .states
            .last()
            .map(|s| s.step.to_string())
            .unwrap_or_default();
        w.write_metadata(&Metadata {
            name: metadata::SUMMARY.into(),
            metadata: BTreeMap::from([
                (metadata::key::INTERRUPTED.into(), "false".into()),
                (metadata::key::LAST_STEP.into(), last),
            ]),
        })
        .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// The check of a whole file in memory, listing up to 100 problems.
pub fn report(bytes: &[u8]) -> Report {
    check(bytes, bytes.len() as u64, 100)
}

/// The check of a hand-made file with `run` as its `tca.run`, `states`
/// and a summary.
pub fn crafted(run: BTreeMap<String, String>, states: Vec<State>) -> Report {
    report(&craft(&Craft {
        run: Some(run),
        states,
        summary: true,
    }))
}

/// A finished recording of `steps` steps of the road of several road
/// lanes that `config` describes, with states in `encoding`.
pub fn road_recording(config: Config, encoding: Encoding, steps: u64) -> Vec<u8> {
    struct Rec {
        config: Config,
        encoding: Encoding,
        steps: u64,
    }
    impl RoadVisitor for Rec {
        type Output = Vec<u8>;
        fn visit<R: RuleSet>(self, mut road: MultiLane<R>) -> Vec<u8> {
            let opts = Options {
                encoding: self.encoding,
                chunk_size: 8 << 10,
                ring_every: 4,
                ..Options::default()
            };
            let info = run_info(self.config, self.steps);
            let mut rec = Recorder::new(Cursor::new(Vec::new()), &opts, &info).unwrap();
            let stop = AtomicBool::new(false);
            let out: RoadOutcome =
                tca_record::record_road(&mut rec, &mut road, (0, self.steps), &stop, |_| {})
                    .unwrap();
            rec.finish(&out.outcome.summary()).unwrap().into_inner()
        }
    }
    config
        .clone()
        .with_road(Rec {
            config,
            encoding,
            steps,
        })
        .unwrap()
}

/// [`road_recording`], after asserting that it checks clean with every
/// step's state, the first included.
pub fn clean_road_recording(config: Config, encoding: Encoding, steps: u64) -> Vec<u8> {
    let bytes = road_recording(config.clone(), encoding, steps);
    let r = report(&bytes);
    assert!(r.is_clean(), "{config:?}: {:?}", r.problems);
    assert_eq!(r.states, steps + 1, "{config:?}");
    bytes
}

/// The states of a recording written with `encoding`, in the file's order.
pub fn states(bytes: &[u8], encoding: Encoding) -> Vec<State> {
    let enc = match encoding {
        Encoding::Protobuf => MessageEncoding::Protobuf,
        Encoding::Json => MessageEncoding::Json,
    };
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic::STATE)
        .map(|m| {
            let mut s = State::default();
            tca_schema::decode_state(enc, &m.data, &mut s).unwrap();
            s
        })
        .collect()
}
