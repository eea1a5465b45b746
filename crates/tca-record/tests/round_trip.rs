//! Records runs into memory, reads them back with the mcap crate's own
//! reader and compares every step with an independent simulation.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::atomic::AtomicBool;

use foxglove::schemas::{CompressedImage, PointCloud};
use prost::Message;
use tca_record::{Compression, Encoding, Options, Recorder, RunInfo, record_run};
use tca_schema::{Metrics, State, metadata, topic};
use tca_sim::{Config, Init, InitSpeed, Model, Schedule};

fn config() -> Config {
    Config {
        model: Model::Vdr,
        cells: 500,
        vehicles: 120,
        vmax: 5,
        p0: Schedule::constant(0.5),
        p: Schedule::Ramp {
            from: 0.0,
            to: 0.3,
            start: 5,
            end: 40,
        },
        init: Init::Random,
        init_speed: InitSpeed::Random,
        seed: 42,
        extra: tca_sim::ExtraParams::default(),
    }
}

fn info(config: &Config, warmup: u64, steps: u64) -> RunInfo {
    RunInfo {
        config: config.clone(),
        warmup,
        steps,
        command_line: vec!["tca".into(), "run".into()],
        tool: "tca".into(),
        tool_version: "test".into(),
        init_from: None,
    }
}

fn record(opts: &Options, warmup: u64, steps: u64, stop: &AtomicBool) -> Vec<u8> {
    let config = config();
    let mut ring = config.build().unwrap();
    let mut rec =
        Recorder::new(Cursor::new(Vec::new()), opts, &info(&config, warmup, steps)).unwrap();
    let outcome = record_run(&mut rec, &mut ring, warmup, steps, stop, |_| {}).unwrap();
    rec.finish(&outcome.summary()).unwrap().into_inner()
}

/// Every step of the reference simulation: (positions, speeds).
fn reference(warmup: u64, steps: u64) -> Vec<(Vec<u32>, Vec<u8>)> {
    let mut ring = config().build().unwrap();
    let mut out = vec![(ring.view().positions.to_vec(), ring.view().speeds.to_vec())];
    for _ in 0..warmup + steps {
        ring.step();
        out.push((ring.view().positions.to_vec(), ring.view().speeds.to_vec()));
    }
    out
}

struct Read {
    states: Vec<(u64, State)>,
    metrics: Vec<Metrics>,
    ring: Vec<(u64, Vec<u8>)>,
    spacetime: Vec<(u64, Vec<u8>)>,
    /// Log times of the checkpoints.
    checkpoints: Vec<u64>,
    encodings: BTreeMap<String, (String, String)>,
}

fn read(bytes: &[u8]) -> Read {
    let mut r = Read {
        checkpoints: vec![],
        states: vec![],
        metrics: vec![],
        ring: vec![],
        spacetime: vec![],
        encodings: BTreeMap::new(),
    };
    for msg in mcap::MessageStream::new(bytes).unwrap() {
        let msg = msg.unwrap();
        assert_eq!(msg.log_time, msg.publish_time);
        let schema = msg.channel.schema.as_ref().unwrap();
        r.encodings.insert(
            msg.channel.topic.clone(),
            (msg.channel.message_encoding.clone(), schema.name.clone()),
        );
        let json = msg.channel.message_encoding == "json";
        let data = msg.data.to_vec();
        match msg.channel.topic.as_str() {
            topic::STATE => {
                let s = if json {
                    tca_schema::json::decode_state(&data).unwrap()
                } else {
                    State::decode(&data[..]).unwrap()
                };
                r.states.push((msg.log_time, s));
            }
            topic::METRICS => r.metrics.push(if json {
                tca_schema::json::decode_metrics(&data).unwrap()
            } else {
                Metrics::decode(&data[..]).unwrap()
            }),
            topic::RING => r.ring.push((msg.log_time, data)),
            topic::SPACETIME => r.spacetime.push((msg.log_time, data)),
            topic::CHECKPOINT => r.checkpoints.push(msg.log_time),
            t => panic!("unexpected topic {t}"),
        }
    }
    r
}

/// Records `warmup` + `steps` steps with `opts` and reads the recording
/// back, after checking its states against an independent run's.
fn recorded(opts: &Options, warmup: u64, steps: u64) -> (Vec<u8>, Read) {
    let bytes = record(opts, warmup, steps, &AtomicBool::new(false));
    let r = read(&bytes);
    check_states(&r, &reference(warmup, steps), opts.time_offset_ns);
    (bytes, r)
}

impl Read {
    /// The message encoding and schema name of the channel of `topic`.
    fn encoding(&self, topic: &str) -> (&str, &str) {
        let (encoding, schema) = &self.encodings[topic];
        (encoding, schema)
    }
}

/// The fields of every point of `/tca/ring`, in order.
const POINT_FIELDS: [&str; 9] = [
    "x", "y", "z", "speed", "id", "red", "green", "blue", "alpha",
];

fn check_states(r: &Read, reference: &[(Vec<u32>, Vec<u8>)], offset: u64) {
    assert_eq!(r.states.len(), reference.len());
    for (t, ((time, s), (x, v))) in r.states.iter().zip(reference).enumerate() {
        assert_eq!(s.step, t as u64);
        assert_eq!(*time, offset + t as u64 * 1_000_000_000);
        assert_eq!(&s.positions().unwrap(), x, "positions at step {t}");
        assert_eq!(&s.speed, v, "speeds at step {t}");
    }
}

#[test]
fn protobuf_recording_is_lossless_and_complete() {
    let opts = Options {
        ring_every: 7,
        spacetime_every: 5,
        spacetime_rows: 8,
        ..Options::default()
    };
    let (bytes, r) = recorded(&opts, 10, 50);
    assert_eq!(r.encoding(topic::STATE), ("protobuf", "tca.State"));
    assert_eq!(r.encoding(topic::RING), ("protobuf", "foxglove.PointCloud"));
    assert_eq!(
        r.encoding(topic::SPACETIME),
        ("protobuf", "foxglove.CompressedImage")
    );

    // Metrics agree with the states and follow the p schedule.
    assert_eq!(r.metrics.len(), 61);
    for (m, (_, s)) in r.metrics.iter().zip(&r.states) {
        assert_eq!(m.step, s.step);
        assert_eq!(
            m.stopped as usize,
            s.speed.iter().filter(|&&v| v == 0).count()
        );
        let sum: u32 = s.speed.iter().map(|&v| u32::from(v)).sum();
        assert_eq!(m.flow, f64::from(sum) / 500.0);
        assert_eq!(m.warmup, m.step <= 10);
        assert_eq!(m.density, 120.0 / 500.0);
        assert!((m.p0 - 0.5).abs() < 1e-9);
    }
    assert!(r.metrics[3].p.abs() < 1e-9);
    assert!((r.metrics[60].p - 0.3).abs() < 1e-9);

    // The well-known messages parse with the foxglove crate's types and
    // carry the log time as their timestamp.
    assert_eq!(
        r.ring
            .iter()
            .map(|(t, _)| t / 1_000_000_000)
            .collect::<Vec<_>>(),
        [0, 7, 14, 21, 28, 35, 42, 49, 56]
    );
    for (time, data) in &r.ring {
        let pc = PointCloud::decode(&data[..]).unwrap();
        let ts = pc.timestamp.unwrap();
        assert_eq!(
            u64::from(ts.sec()) * 1_000_000_000 + u64::from(ts.nsec()),
            *time
        );
        assert_eq!(pc.point_stride, 24);
        assert_eq!(pc.data.len(), 120 * 24);
        let names: Vec<&str> = pc.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, POINT_FIELDS);
        let step = (*time / 1_000_000_000) as usize;
        let st = &r.states[step].1;
        for (i, p) in pc.data.chunks_exact(24).enumerate() {
            let speed = f32::from_le_bytes(p[12..16].try_into().unwrap());
            let id = u32::from_le_bytes(p[16..20].try_into().unwrap());
            assert_eq!(speed, f32::from(st.speed[i]));
            assert_eq!(id as usize, i);
            assert_eq!(p[20..23], tca_record::speed_rgb(st.speed[i], 5));
            assert_eq!(p[23], 255);
        }
    }
    assert_eq!(r.spacetime.len(), 13);
    for (i, (time, data)) in r.spacetime.iter().enumerate() {
        let img = CompressedImage::decode(&data[..]).unwrap();
        assert_eq!(img.timestamp.unwrap().sec() as u64 * 1_000_000_000, *time);
        assert_eq!(img.format, "png");
        let (width, height, pixels) = decode_png(&img.data);
        assert_eq!(width, 500);
        assert_eq!(height as u64, (i as u64 * 5 + 1).min(8));
        // Every row shows exactly the vehicles of its step, the newest last.
        let step = (*time / 1_000_000_000) as usize;
        for (r_, row) in pixels.chunks_exact(500).enumerate() {
            let t = step + 1 + r_ - height as usize;
            let dark: Vec<u32> = (0..500).filter(|&c| row[c as usize] == 0).collect();
            let mut x = r.states[t].1.positions().unwrap();
            x.sort_unstable();
            assert_eq!(dark, x, "row of step {t}");
            assert!(row.iter().all(|&p| p == 0 || p == 255));
        }
    }

    // Metadata and summary.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(
        summary.stats.as_ref().unwrap().message_count,
        61 + 61 + 9 + 13
    );
    let mut meta = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, idx).unwrap();
        meta.insert(m.name.clone(), m.metadata);
    }
    let run = &meta[metadata::RUN];
    // The schema's record reads back as written, and its configuration
    // keeps the JSON form of versions 1 and 2 (the simulator's reads it).
    let typed = tca_schema::run::RunMetadata::from_metadata(run).unwrap();
    assert_eq!(typed.config, tca_record::run_config(&config()));
    assert_eq!(typed.scheme, Some(tca_schema::run::UpdateScheme::Parallel));
    assert_eq!((typed.warmup, typed.steps), (10, 50));
    assert_eq!(&typed.to_metadata(), run);
    let back: Config = serde_json::from_str(&run[metadata::key::CONFIG]).unwrap();
    assert_eq!(back, config());
    assert_eq!(run[metadata::key::RNG_ALGORITHM], tca_sim::RNG_ALGORITHM);
    assert_eq!(run[metadata::key::SCHEMA_VERSION], "7");
    let end = &meta[metadata::SUMMARY];
    assert_eq!(end[metadata::key::INTERRUPTED], "false");
    assert_eq!(end[metadata::key::LAST_STEP], "60");
    assert_eq!(end[metadata::key::STEPS_DONE], "50");
}

#[test]
fn json_recording_is_lossless_too() {
    let opts = Options {
        encoding: Encoding::Json,
        compression: Compression::Lz4,
        background: false,
        time_offset_ns: 5_000_000_123,
        ring_every: 3,
        spacetime_every: 4,
        spacetime_rows: 4,
        ..Options::default()
    };
    let (_, r) = recorded(&opts, 0, 30);
    assert_eq!(r.encoding(topic::METRICS), ("json", "tca.Metrics"));
    let (time, data) = &r.ring[1];
    let v: serde_json::Value = serde_json::from_slice(data).unwrap();
    assert_eq!(
        v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + v["timestamp"]["nsec"].as_u64().unwrap(),
        *time
    );
    let mut raw = Vec::new();
    tca_schema::decode_base64(v["data"].as_str().unwrap().as_bytes(), &mut raw).unwrap();
    assert_eq!(raw.len(), 120 * 24);
    let fields: Vec<&str> = v["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(fields, POINT_FIELDS);
    let v: serde_json::Value = serde_json::from_slice(&r.spacetime[1].1).unwrap();
    assert_eq!(v["format"], "png");
    let mut png = Vec::new();
    tca_schema::decode_base64(v["data"].as_str().unwrap().as_bytes(), &mut png).unwrap();
    let (width, height, pixels) = decode_png(&png);
    assert_eq!((width, height), (500, 4));
    let mut x = r.states[4].1.positions().unwrap();
    x.sort_unstable();
    let dark: Vec<u32> = (0..500)
        .filter(|&c| pixels[3 * 500 + c as usize] == 0)
        .collect();
    assert_eq!(dark, x);
}

/// Decodes a PNG with the `png` crate (not ours) into 8-bit grey pixels.
fn decode_png(data: &[u8]) -> (u32, u32, Vec<u8>) {
    let mut decoder = png::Decoder::new(Cursor::new(data));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let frame = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(frame.color_type, png::ColorType::Grayscale);
    assert_eq!(frame.bit_depth, png::BitDepth::Eight);
    pixels.truncate(frame.buffer_size());
    (frame.width, frame.height, pixels)
}

#[test]
fn a_stop_request_ends_the_run_marked_interrupted() {
    let stop = AtomicBool::new(true);
    let opts = Options {
        compression: Compression::None,
        ..Options::default()
    };
    let bytes = record(&opts, 5, 100, &stop);
    let r = read(&bytes);
    // Step 0 and the first step are written; then the run stops, with a
    // checkpoint of its last step to resume from.
    assert_eq!(r.states.len(), 2);
    assert_eq!(r.checkpoints, vec![tca_record::STEP_NS]);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let idx = summary
        .metadata_indexes
        .iter()
        .find(|i| i.name == metadata::SUMMARY)
        .unwrap();
    let m = mcap::read::metadata(&bytes, idx).unwrap().metadata;
    assert_eq!(m[metadata::key::INTERRUPTED], "true");
    assert_eq!(m[metadata::key::LAST_STEP], "1");
}

#[test]
fn a_truncated_file_keeps_its_complete_chunks() {
    // Small chunks, then cut the file as a hard kill would: no summary, no
    // footer, half a chunk at the end.
    let opts = Options {
        chunk_size: 4096,
        ring_every: 0,
        spacetime_every: 0,
        ..Options::default()
    };
    let bytes = record(&opts, 0, 400, &AtomicBool::new(false));
    let cut = &bytes[..bytes.len() * 2 / 3];
    let mut states = 0u64;
    let mut reader = mcap::MessageStream::new(cut).unwrap();
    for msg in &mut reader {
        let Ok(msg) = msg else { break };
        if msg.channel.topic == topic::STATE {
            let s = State::decode(&msg.data[..]).unwrap();
            assert_eq!(s.step, states);
            states += 1;
        }
    }
    assert!(states > 150, "only {states} states survived");
    assert!(states < 401);
}

/// Accepts `room` bytes, then fails like a full disk.
struct Full {
    room: usize,
    inner: Cursor<Vec<u8>>,
}

impl std::io::Write for Full {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.inner.get_ref().len() + buf.len() > self.room {
            return Err(std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                "disk full",
            ));
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Seek for Full {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(to)
    }
}

#[test]
fn a_failing_writer_is_an_error_not_a_panic() {
    for background in [false, true] {
        // Dense viewer channels, so the batches handed to the writer
        // during the run exceed what the writer has room for.
        let opts = Options {
            chunk_size: 1024,
            background,
            ring_every: 1,
            ..Options::default()
        };
        let config = config();
        let mut ring = config.build().unwrap();
        let w = Full {
            room: 20_000,
            inner: Cursor::new(Vec::new()),
        };
        let mut rec = Recorder::new(w, &opts, &info(&config, 0, 1000)).unwrap();
        let stop = AtomicBool::new(false);
        let err = record_run(&mut rec, &mut ring, 0, 1000, &stop, |_| {}).unwrap_err();
        assert!(
            err.to_string().contains("disk full"),
            "{err} (background {background})"
        );
    }
}

/// Records a ring of any model through `record_run_with`.
struct RecordAny<'a> {
    rec: &'a mut Recorder<Cursor<Vec<u8>>>,
    steps: u64,
}

impl tca_sim::RingVisitor for RecordAny<'_> {
    type Output = tca_record::Outcome;

    fn visit<R: tca_sim::RuleSet>(self, mut ring: tca_sim::Ring<R>) -> Self::Output {
        let stop = AtomicBool::new(false);
        tca_record::record_run_with(
            self.rec,
            &mut ring,
            0,
            self.steps,
            &stop,
            |_| {},
            |_| (0.25, 0.75),
        )
        .unwrap()
    }
}

#[test]
fn other_models_record_losslessly_too() {
    struct Reference(u64);
    impl tca_sim::RingVisitor for Reference {
        type Output = Vec<(Vec<u32>, Vec<u8>)>;
        fn visit<R: tca_sim::RuleSet>(self, mut ring: tca_sim::Ring<R>) -> Self::Output {
            let mut out = vec![(ring.view().positions.to_vec(), ring.view().speeds.to_vec())];
            for _ in 0..self.0 {
                ring.step();
                out.push((ring.view().positions.to_vec(), ring.view().speeds.to_vec()));
            }
            out
        }
    }
    for model in [Model::Fi, Model::Tasep, Model::EmmerichRank] {
        let config = Config { model, ..config() };
        let mut rec = Recorder::new(
            Cursor::new(Vec::new()),
            &Options::default(),
            &info(&config, 0, 30),
        )
        .unwrap();
        let outcome = config
            .with_ring(RecordAny {
                rec: &mut rec,
                steps: 30,
            })
            .unwrap();
        let bytes = rec.finish(&outcome.summary()).unwrap().into_inner();
        let r = read(&bytes);
        check_states(&r, &config.with_ring(Reference(30)).unwrap(), 0);
        assert!(r.metrics.iter().all(|m| m.p == 0.25 && m.p0 == 0.75));
    }
}

/// An open road, where N varies: every step's positions, speeds,
/// identities and leavers come back exactly, in both encodings.
#[test]
fn open_road_recordings_carry_identities_and_leavers() {
    let config = Config {
        vehicles: 40,
        p: Schedule::constant(0.2),
        extra: tca_sim::ExtraParams {
            open: Some(tca_sim::OpenRoad {
                alpha: 0.6,
                beta: 0.7,
            }),
            ..tca_sim::ExtraParams::default()
        },
        ..config()
    };
    let steps = 400;
    // The reference: (positions, speeds, identities, leavers) per step.
    let mut ring = config.build().unwrap();
    let snapshot = |ring: &tca_sim::Ring<tca_sim::Vdr>| {
        (
            ring.view().positions.to_vec(),
            ring.view().speeds.to_vec(),
            ring.ids().unwrap().to_vec(),
            ring.exited().to_vec(),
        )
    };
    let mut want = vec![snapshot(&ring)];
    for _ in 0..steps {
        ring.step();
        want.push(snapshot(&ring));
    }
    let counts: Vec<usize> = want.iter().map(|w| w.0.len()).collect();
    assert!(counts.iter().min() != counts.iter().max(), "N must vary");
    assert!(want.iter().any(|w| !w.3.is_empty()), "someone must leave");

    for encoding in [Encoding::Protobuf, Encoding::Json] {
        let opts = Options {
            encoding,
            background: false,
            ..Options::default()
        };
        let mut ring = config.build().unwrap();
        let mut rec =
            Recorder::new(Cursor::new(Vec::new()), &opts, &info(&config, 0, steps)).unwrap();
        let outcome = record_run(
            &mut rec,
            &mut ring,
            0,
            steps,
            &AtomicBool::new(false),
            |_| {},
        )
        .unwrap();
        let bytes = rec.finish(&outcome.summary()).unwrap().into_inner();
        let r = read(&bytes);
        assert_eq!(r.states.len(), want.len());
        for (t, ((_, s), (x, v, ids, exits))) in r.states.iter().zip(&want).enumerate() {
            s.validate().unwrap();
            assert!(s.open, "step {t}");
            assert_eq!(&s.positions().unwrap(), x, "positions at step {t}");
            assert_eq!(&s.speed, v, "speeds at step {t}");
            let got: Vec<u64> = (0..s.vehicles()).map(|i| s.identity(i)).collect();
            assert_eq!(&got, ids, "identities at step {t}");
            assert_eq!(&s.exit_speed, exits, "leavers at step {t}");
        }
        for (m, w) in r.metrics.iter().zip(&want) {
            assert_eq!(m.vehicles as usize, w.0.len());
        }
    }
}
