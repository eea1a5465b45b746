//! Hostile inputs and flags that once panicked, hung or sized memory
//! without bound: each must end with a one-line reason and a non-zero
//! status, quickly, before anything is allocated or written. The hostile
//! recordings are built here, record by record.

mod common;

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};

use common::tca;
use prost::Message;

/// Runs `tca ARGS` and returns its status code and stderr.
fn fails(args: &[&str]) -> (Option<i32>, String) {
    let out = tca().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    (out.status.code(), err)
}

/// The report `tca check FILE` prints, after checking it found problems.
fn check_report(path: &Path) -> String {
    let out = tca().args(["check", s(path)]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts `tca ARGS` fails with `code` and a one-line reason containing
/// every one of `words`.
fn refused(args: &[&str], code: i32, words: &[&str]) {
    let err = common::fails_with(args, code);
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: expected '{w}' in: {err}");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn record(args: &[&str], out: &Path) {
    let mut all = vec!["run", "--quiet", "--out", s(out)];
    all.extend_from_slice(args);
    common::succeeds(&all);
}

// --- MCAP records by hand -------------------------------------------------

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn put_record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

/// Magic and header record.
fn start() -> Vec<u8> {
    let mut f = MAGIC.to_vec();
    let mut h = Vec::new();
    put_str(&mut h, "");
    put_str(&mut h, "hand");
    put_record(&mut f, 0x01, &h);
    f
}

/// A zstd chunk of `payload` that declares `declared` bytes uncompressed.
fn put_chunk(f: &mut Vec<u8>, payload: &[u8], declared: u64) {
    let z = zstd::encode_all(payload, 1).unwrap();
    let mut c = Vec::new();
    c.extend_from_slice(&0u64.to_le_bytes());
    c.extend_from_slice(&0u64.to_le_bytes());
    c.extend_from_slice(&declared.to_le_bytes());
    c.extend_from_slice(&0u32.to_le_bytes()); // no CRC
    put_str(&mut c, "zstd");
    c.extend_from_slice(&(z.len() as u64).to_le_bytes());
    c.extend_from_slice(&z);
    put_record(f, 0x06, &c);
}

/// Data end, footer and closing magic.
fn finish(f: &mut Vec<u8>) {
    put_record(f, 0x0F, &0u32.to_le_bytes());
    let mut footer = Vec::new();
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u32.to_le_bytes());
    put_record(f, 0x02, &footer);
    f.extend_from_slice(MAGIC);
}

#[test]
fn a_chunk_declaring_gigabytes_is_refused_before_it_is_decompressed() {
    let (dir, path) = common::temp("bomb.mcap");
    let mut f = start();
    // 4.6 GB declared for 1 MiB of zeros: a decompression bomb's shape.
    put_chunk(&mut f, &vec![0u8; 1 << 20], 4_600_000_000);
    finish(&mut f);
    std::fs::write(&path, &f).unwrap();
    let report = check_report(&path);
    assert!(
        report.contains("declares 4600000000 bytes uncompressed, more than the limit"),
        "{report}"
    );
    let (code, err) = fails(&["recover", s(&path), "--out", s(&dir.path().join("r.mcap"))]);
    assert_eq!(code, Some(1), "{err}");
    refused(
        &["analyse", s(&path), "--out", s(&dir.path().join("a"))],
        1,
        &["declares 4600000000 bytes"],
    );
}

#[test]
fn many_chunks_may_not_declare_more_than_the_file_can_hold() {
    let (dir, path) = common::temp("many.mcap");
    let mut f = start();
    // 100 chunks of 60 MiB each, every one within the per-chunk limit and
    // readable (empty records of opcode 0, 9 bytes each).
    let size = 9 * ((60u64 << 20) / 9);
    let body = vec![0u8; size as usize];
    let z = zstd::encode_all(&body[..], 19).unwrap();
    for _ in 0..100 {
        let mut c = Vec::new();
        c.extend_from_slice(&[0u8; 16]);
        c.extend_from_slice(&size.to_le_bytes());
        c.extend_from_slice(&0u32.to_le_bytes());
        put_str(&mut c, "zstd");
        c.extend_from_slice(&(z.len() as u64).to_le_bytes());
        c.extend_from_slice(&z);
        put_record(&mut f, 0x06, &c);
    }
    finish(&mut f);
    std::fs::write(&path, &f).unwrap();
    let len = f.len() as u64;
    let limit = (len * 256).max(64 << 20);
    let report = check_report(&path);
    assert!(
        report.contains(&format!("more than the limit of {limit} for this file")),
        "{report}"
    );
    let (code, err) = fails(&["analyse", s(&path), "--out", s(&dir.path().join("a"))]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains(&format!("limit of {limit}")), "{err}");
}

/// A finished recording, written with the mcap crate, of `states` on a
/// ring declaring `cells` cells.
fn hand_recording(path: &Path, cells: u32, states: &[tca_schema::State]) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let schema = w
        .add_schema(
            tca_schema::schema_name::STATE,
            tca_schema::encoding::PROTOBUF_SCHEMA,
            &[],
        )
        .unwrap();
    let channel = w
        .add_channel(
            schema,
            tca_schema::topic::STATE,
            tca_schema::encoding::PROTOBUF,
            &BTreeMap::new(),
        )
        .unwrap();
    // The tca.run the recorder would write for such a ring.
    let config = tca_sim::Config {
        cells: u64::from(cells),
        vehicles: states.first().map_or(0, |s| s.speed.len() as u64),
        ..tca_sim::Config::normal_conditions()
    };
    let info = tca_record::RunInfo::for_tests(config, 0, states.len() as u64);
    let run = tca_record::run_metadata(&tca_record::Options::default(), None, &info).to_metadata();
    w.write_metadata(&mcap::records::Metadata {
        name: tca_schema::metadata::RUN.into(),
        metadata: run,
    })
    .unwrap();
    for (i, st) in states.iter().enumerate() {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            },
            &st.encode_to_vec(),
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_huge_declared_ring_with_few_vehicles_is_not_walked_cell_by_cell() {
    let (dir, path) = common::temp("huge.mcap");
    let cells: u32 = 4_000_000_000;
    let n = 60u32;
    let gap = cells / n - 1;
    let mut gaps = vec![gap; n as usize];
    gaps[0] += cells - n * (gap + 1);
    let states: Vec<tca_schema::State> = (0..3)
        .map(|t| tca_schema::State {
            step: t,
            cells,
            first_position: 0,
            gap: gaps.clone(),
            speed: vec![0; n as usize],
            ..Default::default()
        })
        .collect();
    hand_recording(&path, cells, &states);
    refused(
        &["analyse", s(&path), "--out", s(&dir.path().join("a"))],
        1,
        &["order parameters", "--no-order", "4000000000"],
    );
    // Without them the analysis is O(N) per step and succeeds.
    common::ok(
        tca()
            .args(["analyse", s(&path), "--no-order", "--no-plots", "--out"])
            .arg(dir.path().join("b")),
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("b/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["cells"], 4_000_000_000u64, "{summary}");
}

#[test]
fn windows_past_the_end_and_cut_warmups_say_so() {
    let (dir, rec) = common::temp("w.mcap");
    record(
        &["--warmup", "1000", "--steps", "100", "--chunk-size", "4K"],
        &rec,
    );
    refused(
        &[
            "analyse",
            s(&rec),
            "--from",
            "1500",
            "--to",
            "1600",
            "--out",
            s(&dir.path().join("a")),
        ],
        1,
        &["ends at step 1100, before the window 1500..=1600 begins"],
    );
    // Cut inside the warm-up: the measured window (1001..) is never reached.
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    refused(
        &["analyse", s(&cut), "--out", s(&dir.path().join("b"))],
        1,
        &[
            "was cut short at step",
            "before the window 1001..=1100 begins",
        ],
    );
    // The same as a batch's only recording: one line naming the file.
    let batch = ["analyse", "--batch", s(&cut), "--out"];
    refused(
        &[&batch[..], &[s(&dir.path().join("c"))]].concat(),
        1,
        &[
            "the only recording,",
            "cut.mcap could not be analysed: ",
            "was cut short",
        ],
    );
}

#[test]
fn a_tail_appended_twice_is_not_clean() {
    let (dir, rec) = common::temp("r.mcap");
    record(&["--steps", "20", "--warmup", "0"], &rec);
    tca().args(["check", s(&rec)]).assert().success();
    let mut bytes = std::fs::read(&rec).unwrap();
    // Summary, footer and magic: from the summary offset in the footer.
    let footer = bytes.len() - 8 - 20 - 9;
    let summary_start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
    let tail = bytes[summary_start as usize..].to_vec();
    bytes.extend_from_slice(&tail);
    let twice = dir.path().join("twice.mcap");
    std::fs::write(&twice, &bytes).unwrap();
    let text = check_report(&twice);
    assert!(text.contains("bytes follow the closing magic"), "{text}");
}

#[test]
fn fifos_and_devices_are_refused_not_waited_on() {
    let (dir, fifo) = common::temp("fifo");
    let ok = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(ok.success());
    refused(&["check", s(&fifo)], 2, &["not a regular file"]);
    refused(
        &["recover", s(&fifo), "--out", s(&dir.path().join("r.mcap"))],
        2,
        &["not a regular file"],
    );
    refused(
        &["analyse", s(&fifo), "--out", s(&dir.path().join("a"))],
        2,
        &["not a regular file"],
    );
    refused(
        &[
            "sweep",
            "--spec",
            "/dev/zero",
            "--out",
            s(&dir.path().join("s")),
        ],
        2,
        &["not a regular file"],
    );
}

#[test]
fn a_closed_or_full_standard_output_is_an_exit_not_a_panic() {
    // /dev/full: one line, status 1.
    for args in [
        &["run", "--steps", "5"][..],
        &["bench", "--cells", "1000", "--steps", "2", "--runs", "1"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_tca"))
            .args(args)
            .stdout(
                std::fs::OpenOptions::new()
                    .write(true)
                    .open("/dev/full")
                    .unwrap(),
            )
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(
            err.trim_end(),
            "error: cannot write to standard output: No space left on device (os error 28)"
        );
    }
    // A reader that closed the pipe: quiet, status 141.
    let mut child = Command::new(env!("CARGO_BIN_EXE_tca"))
        .args(["bench", "--cells", "1000", "--steps", "2", "--runs", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(141));
    assert_eq!(String::from_utf8_lossy(&out.stderr), Cow::Borrowed(""));
}

#[test]
fn flags_that_size_memory_or_work_have_limits() {
    let (dir, rec) = common::temp("w.mcap");
    record(&["--steps", "50", "--warmup", "0"], &rec);
    let out = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let big = out("big.mcap");
    refused(
        &[
            "run",
            "--cells",
            "2147483648",
            "--density",
            "0.5",
            "--out",
            &big,
        ],
        2,
        &["--cells 2147483648", "bytes per vehicle", "of memory"],
    );
    assert!(!Path::new(&big).exists());
    refused(
        &["run", "--threads", "100000"],
        2,
        &["--threads must be at most 1024"],
    );
    refused(
        &["sweep", "--threads", "100000", "--out", &out("s")],
        2,
        &["--threads"],
    );
    refused(&["bench", "--threads", "100000"], 2, &["--threads"]);
    refused(
        &[
            "run",
            "--spacetime-rows",
            "10000000",
            "--out",
            &out("st.mcap"),
        ],
        2,
        &["--spacetime-rows 10000000", "limit of 67108864"],
    );
    refused(
        &["run", "--chunk-size", "1G", "--out", &out("c.mcap")],
        2,
        &["--chunk-size must be at most 256 MiB"],
    );
    refused(
        &["sweep", "--densities", "0:1:1e-9", "--out", &out("s")],
        2,
        &["1000000000 densities", "limit of 1048576"],
    );
    refused(
        &[
            "sweep",
            "--cells",
            "2000000",
            "--densities",
            "all",
            "--out",
            &out("s"),
        ],
        2,
        &["limit of 1048576"],
    );
    refused(
        &[
            "analyse",
            "--batch",
            s(&rec),
            "--gap-rows",
            "100000000",
            "--out",
            &out("b"),
        ],
        2,
        &["--gap-rows must be at most 4096"],
    );
    refused(
        &[
            "analyse",
            s(&rec),
            "--st-max-width",
            "4000000000",
            "--st-max-height",
            "4000000000",
            "--out",
            &out("a"),
        ],
        2,
        &["--st-max-width times --st-max-height", "limit of 67108864"],
    );
    let many: Vec<String> = (0..1025).map(|c| format!("--detector={c}")).collect();
    let mut args = vec!["analyse", s(&rec), "--out"];
    let detector_out = out("d");
    args.push(&detector_out);
    args.extend(many.iter().map(String::as_str));
    refused(&args, 2, &["1025 --detector flags", "limit of 1024"]);
    refused(
        &[
            "analyse",
            s(&rec),
            "--time-class",
            "1e-300",
            "--out",
            &out("a"),
        ],
        2,
        &["--time-class 1e-300", "limit of 1048576"],
    );
    // The width the refusal suggests is taken; a tenth of it (below the
    // narrowest that fits, which it exceeds by less than a tenth) is not.
    let a = out("a");
    let err = common::fails_with(
        &["analyse", s(&rec), "--time-class", "1e-300", "--out", &a],
        2,
    );
    let least = err
        .trim_end()
        .strip_suffix(" or more")
        .and_then(|e| e.rsplit_once("use --time-class "))
        .map(|(_, w)| w.to_string())
        .unwrap_or_else(|| panic!("no width suggested: {err}"));
    common::succeeds(&["analyse", s(&rec), "--time-class", &least, "--out", &a]);
    let narrower = format!("{}", least.parse::<f64>().unwrap() / 10.0);
    refused(
        &[
            "analyse",
            s(&rec),
            "--time-class",
            &narrower,
            "--out",
            &out("a3"),
        ],
        2,
        &[
            "limit of 1048576",
            &format!("use --time-class {least} or more"),
        ],
    );
    refused(
        &[
            "analyse",
            s(&rec),
            "--time-class",
            "1e-7",
            "--out",
            &out("a2"),
        ],
        2,
        &["--time-class 1e-7"],
    );
    refused(
        &[
            "sweep",
            "--merge",
            "18446744073709551615",
            "--out",
            &out("s"),
        ],
        2,
        &["more shards than the study's"],
    );
    refused(
        &[
            "analyse",
            "--batch",
            s(&rec),
            "--merge",
            "18446744073709551615",
            "--out",
            &out("b"),
        ],
        2,
        &["more shards than the batch's 1 recordings"],
    );
    let spec = dir.path().join("big.toml");
    std::fs::write(&spec, vec![b'#'; (1 << 20) + 1]).unwrap();
    refused(
        &["sweep", "--spec", s(&spec), "--out", &out("s")],
        2,
        &["more than the limit of 1048576"],
    );
}

#[test]
fn bad_numbers_are_refused_not_wrapped() {
    refused(
        &["run", "--light", "10:18446744073709551615:1"],
        2,
        &["--light", "GREEN + RED < 2^64"],
    );
    refused(
        &["run", "--steps", "18446744073709551615", "--warmup", "1"],
        2,
        &["--warmup 1 plus --steps 18446744073709551615"],
    );
    // A sweep's points too, on rings and open roads, by flag or spec: each
    // would otherwise run for ever, its last step past 2^64 - 1.
    let (sweeps, spec) = common::temp("wrap.toml");
    std::fs::write(&spec, "warmup = 1\nsteps = 18446744073709551615\n").unwrap();
    let sweep_out = sweeps.path().join("s");
    for extra in [
        "--warmup 1 --steps 18446744073709551615",
        "--warmup 18446744073709551615 --steps 1 --alphas 0.5 --betas 0.5",
        "--spec SPEC",
    ] {
        let mut line = common::args("sweep --cells 50 --densities 0.1 --quiet --out");
        line.push(s(&sweep_out));
        line.extend(
            common::args(extra)
                .iter()
                .map(|a| if *a == "SPEC" { s(&spec) } else { a }),
        );
        refused(
            &line,
            2,
            &["sweep: warmup", "exceeds 18446744073709551615 steps"],
        );
        assert!(!sweep_out.exists(), "{extra}");
    }
    let (dir, out) = common::temp("c.mcap");
    refused(
        &["run", "--compression-level", "1000", "--out", s(&out)],
        2,
        &["--compression-level must be within 0..=22"],
    );
    refused(
        &[
            "run",
            "--compression",
            "lz4",
            "--compression-level",
            "17",
            "--out",
            s(&out),
        ],
        2,
        &["0..=16"],
    );
    assert!(!out.exists());
    let rec = dir.path().join("w.mcap");
    record(&["--steps", "20", "--warmup", "0"], &rec);
    for bad in ["NaN", "inf", "0"] {
        refused(
            &[
                "analyse",
                "--batch",
                s(&rec),
                "--time-max",
                bad,
                "--out",
                s(&dir.path().join("b")),
            ],
            2,
            &["--time-max must be a positive number"],
        );
    }
    refused(
        &[
            "sweep",
            "--engine",
            "slurm",
            "--dry-run",
            "--partition",
            "",
            "--out",
            s(&dir.path().join("s")),
        ],
        2,
        &["--partition must not be empty"],
    );
}
