//! Helpers of the analyser's integration tests: recordings made by the
//! real recorder, and reading what the analyser wrote.

#![allow(dead_code)]

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use serde_json::Value;
use tca_analyse::{RunOptions, RunReport, analyse};
use tca_record::{Options, Recorder, RunInfo, record_run};
use tca_sim::{Averages, Config};

/// Records `config` for `warmup` + `steps` steps into `path` with `opts`;
/// returns the recorder's in-process averages.
pub fn record(path: &Path, config: &Config, warmup: u64, steps: u64, opts: &Options) -> Averages {
    let info = RunInfo {
        config: config.clone(),
        warmup,
        steps,
        command_line: vec!["test".into()],
        tool: "tca".into(),
        tool_version: "test".into(),
        init_from: None,
    };
    let w = BufWriter::new(File::create(path).unwrap());
    let mut rec = Recorder::new(w, opts, &info).unwrap();
    let mut ring = config.build().unwrap();
    let outcome = record_run(
        &mut rec,
        &mut ring,
        warmup,
        steps,
        &AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    let mut w = rec.finish(&outcome.summary()).unwrap();
    std::io::Write::flush(&mut w).unwrap();
    outcome.averages
}

/// Analyses `mcap` with `opts` into the folder `out`; returns the report
/// and the `summary.json` written there.
pub fn analyse_into(mcap: &Path, opts: &RunOptions, out: &Path) -> (RunReport, Value) {
    let rep = analyse(mcap, opts, Some(out)).unwrap();
    (rep, read_json(out.join("summary.json")))
}

/// A JSON file the analyser wrote.
pub fn read_json(p: impl AsRef<Path>) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}
