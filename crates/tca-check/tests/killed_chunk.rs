//! A recorder killed while it fills in a finished chunk's header: the mcap
//! writer starts a chunk with placeholder sizes of all ones and patches the
//! record length before the uncompressed size, so a kill in between leaves
//! a chunk with a real length and a placeholder size at the end of the file.
//! That file is cut short, not damaged, and what came before it still reads.

mod common;

use std::io::Cursor;
use std::ops::ControlFlow;

use tca_check::{Ending, ReadOptions, read_records};
use tca_record::Compression;

/// (offset, length) of every top-level chunk record.
fn chunks(file: &[u8]) -> Vec<(usize, usize)> {
    let mut at = 8;
    let mut found = Vec::new();
    while at + 9 <= file.len() {
        let len = u64::from_le_bytes(file[at + 1..at + 9].try_into().unwrap()) as usize;
        if file[at] == mcap::records::op::CHUNK {
            found.push((at, 9 + len));
        }
        if file[at] == mcap::records::op::FOOTER {
            break;
        }
        at += 9 + len;
    }
    found
}

fn pass(bytes: &[u8]) -> (tca_check::Pass, u64) {
    let mut messages = 0;
    let pass = read_records(
        Cursor::new(bytes),
        &ReadOptions::for_len(bytes.len() as u64),
        |r| {
            if matches!(r, mcap::records::Record::Message { .. }) {
                messages += 1;
            }
            ControlFlow::Continue(())
        },
    );
    (pass, messages)
}

#[test]
fn a_chunk_with_a_placeholder_size_ends_the_file_as_cut_short() {
    let file = common::recording(2000, 400, 300, Compression::Zstd, 4096);
    let found = chunks(&file);
    assert!(found.len() > 4, "{} chunks", found.len());
    let (at, len) = found[3];
    // The file as the kill left it: up to the end of that chunk, whose
    // uncompressed size (the third u64 of its body) is still all ones.
    let mut killed = file[..at + len].to_vec();
    killed[at + 9 + 16..at + 9 + 24].fill(0xff);
    let (whole, all) = pass(&file[..at]);
    assert_eq!(whole.ending, Ending::Truncated);
    let (cut, before) = pass(&killed);
    assert_eq!(cut.ending, Ending::Truncated, "{cut:?}");
    assert!(
        before > 0 && before == all,
        "{before} messages, {all} before the chunk"
    );
}

#[test]
fn a_placeholder_size_in_the_middle_still_stops_the_pass_without_inflating() {
    let file = common::recording(2000, 400, 300, Compression::Zstd, 4096);
    let (at, _) = chunks(&file)[2];
    let mut bad = file.clone();
    bad[at + 9 + 16..at + 9 + 24].fill(0xff);
    let (cut, _) = pass(&bad);
    assert_eq!(cut.ending, Ending::Truncated, "{cut:?}");
    assert!(
        cut.bytes < file.len() as u64,
        "read {} of {}",
        cut.bytes,
        file.len()
    );
}
