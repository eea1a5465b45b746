//! Any bytes, read as a recording: `tca check`'s verifier and `tca
//! recover`'s copy must end without a panic, and without allocating beyond
//! a bound proportional to the input (libFuzzer's -malloc_limit_mb catches
//! a single allocation beyond it).

#![no_main]

use std::io::Cursor;
use std::ops::ControlFlow;

use libfuzzer_sys::fuzz_target;
use tca_check::{ReadOptions, Recovery, Verifier, read_records};

fuzz_target!(|data: &[u8]| {
    // Far below the command line's limit, so the bound is tight here.
    let opts = ReadOptions {
        record_limit: 16 * data.len() + (64 << 10),
        total_limit: 16 * data.len() as u64 + (64 << 10),
    };
    let mut v = Verifier::new(8);
    let pass = read_records(data, &opts, |r| {
        v.record(&r);
        ControlFlow::Continue(())
    });
    let report = v.finish(&pass);
    for p in &report.problems {
        assert!(!p.message.contains('\n'), "{p}");
    }
    let mut rec = Recovery::new(Cursor::new(Vec::new()), 4 << 10, "fuzz").expect("memory");
    let pass = read_records(data, &opts, |r| {
        rec.record(&r);
        ControlFlow::Continue(())
    });
    let (copy, _) = rec.finish(&pass).expect("writing into memory cannot fail");
    // What recover writes is always a finished file.
    let copy = copy.into_inner();
    let pass = read_records(&copy[..], &ReadOptions::for_len(copy.len() as u64), |_| {
        ControlFlow::Continue(())
    });
    assert_eq!(pass.ending, tca_check::Ending::Complete, "{pass:?}");
});
