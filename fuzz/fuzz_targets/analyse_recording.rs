//! Any bytes, read as a recording by `tca analyse`: its metadata scan, its
//! streaming decoder and every measurement must end with a result or an
//! error, never a panic or a hang, and without allocating beyond the limits derived
//! from the input's size (libFuzzer's -malloc_limit_mb catches one
//! allocation beyond them). The analyser reads files, so each input is
//! written to one file of this process first.

#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use tca_analyse::{RunOptions, analyse};

fn input_path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        std::env::temp_dir().join(format!("tca-fuzz-analyse-{}.mcap", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    let path = input_path();
    std::fs::write(path, data).expect("the fuzzer's own temporary file");
    // Plots cost time and test nothing of the reader; both the pipelined
    // (two threads) and the inline decoder are exercised.
    for pipeline in [true, false] {
        let opts = RunOptions {
            plots: false,
            pipeline,
            ..RunOptions::default()
        };
        let _ = analyse(path, &opts, None);
    }
});
