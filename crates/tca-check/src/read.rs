//! The linear pass over an MCAP stream: records in file order, chunks
//! opened and checked before their records are handed out, until the
//! footer or the first record that cannot be read.

use std::io::{ErrorKind, Read};
use std::ops::ControlFlow;

use mcap::McapError;
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// Largest read handed to the MCAP reader at once. The reader asks for a
/// whole record; feeding it in slices means a declared length larger than
/// the file is caught at the end of the file, not by allocating it.
const READ_SLICE: usize = 1 << 20;

/// Limits of a linear pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Largest record, and largest decompressed chunk, accepted in bytes.
    /// Records inside a compressed chunk are allocated at their declared
    /// length before they are decompressed, so this is what bounds memory
    /// on a hostile file.
    pub record_limit: usize,
}

impl ReadOptions {
    /// Smallest [`ReadOptions::record_limit`] of [`ReadOptions::for_len`].
    pub const MIN_RECORD_LIMIT: usize = 64 << 20;
    /// How much larger than the file a decompressed chunk may be: zstd
    /// shrinks the recorder's chunks (mostly space-time images and small
    /// gaps) by up to a few hundred times.
    pub const EXPANSION: u64 = 1024;

    /// Limits for a file of `len` bytes: `EXPANSION` times its size, and
    /// at least `MIN_RECORD_LIMIT`.
    pub fn for_len(len: u64) -> Self {
        let limit = len
            .saturating_mul(Self::EXPANSION)
            .max(Self::MIN_RECORD_LIMIT as u64);
        Self {
            record_limit: usize::try_from(limit).unwrap_or(usize::MAX),
        }
    }
}

/// How a linear pass ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// Footer and closing magic read: a finished file.
    Complete,
    /// The visitor asked to stop.
    Stopped,
    /// The file ends inside a record or before its footer: cut short, as a
    /// killed recorder leaves it.
    Truncated,
    /// A record that cannot be read: the reason.
    Broken(String),
    /// Reading the source failed: the reason.
    Io(String),
}

/// The result of [`read_records`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pass {
    /// Records handed to the visitor (records inside chunks included).
    pub records: u64,
    /// Bytes read from the source.
    pub bytes: u64,
    /// Why the pass ended.
    pub ending: Ending,
}

/// Reads `src` from its start and hands every record, in file order, to
/// `visit` until the footer, the first unreadable record, or `visit`
/// breaks. A chunk's records are handed out only once the whole chunk has
/// been decompressed and its CRC checked, so a chunk cut by a kill or
/// damaged on disk contributes nothing.
pub fn read_records<R: Read>(
    mut src: R,
    opts: &ReadOptions,
    mut visit: impl FnMut(Record<'_>) -> ControlFlow<()>,
) -> Pass {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(opts.record_limit),
    );
    let mut pass = Pass {
        records: 0,
        bytes: 0,
        ending: Ending::Complete,
    };
    let mut footer = false;
    let mut framer = Framer::default();
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(event) => event,
            Err(e) => {
                pass.ending = classify(&e, footer, &framer);
                return pass;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need.clamp(1, READ_SLICE));
                let n = loop {
                    match src.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) => {
                            pass.ending = Ending::Io(e.to_string());
                            return pass;
                        }
                    }
                };
                pass.bytes += n as u64;
                framer.feed(&buf[..n]);
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        pass.ending = Ending::Broken(format!(
                            "record {} (opcode {opcode:#04x}) does not parse: {}",
                            pass.records,
                            causes(&e)
                        ));
                        return pass;
                    }
                };
                footer |= matches!(record, Record::Footer(_));
                pass.records += 1;
                if visit(record).is_break() {
                    pass.ending = Ending::Stopped;
                    return pass;
                }
            }
        }
    }
    pass
}

fn classify(e: &McapError, footer: bool, framer: &Framer) -> Ending {
    match e {
        // The end magic missing after a footer is damage, not a cut.
        McapError::UnexpectedEof if !footer => Ending::Truncated,
        // The chunk a killed writer was filling: the reader trips over its
        // placeholder sizes.
        McapError::UnexpectedEoc
        | McapError::BadChunkLength { .. }
        | McapError::ChunkTooLarge(_)
            if framer.unfinished_chunk.is_some() =>
        {
            Ending::Truncated
        }
        _ => Ending::Broken(causes(e)),
    }
}

/// Follows the top-level record framing of the bytes fed to the reader
/// (opcode, u64 length, body), only to spot the chunk a killed writer left
/// unfinished: the mcap writer starts each chunk with placeholder lengths
/// of all ones and fills them in when the chunk is done.
#[derive(Debug, Default)]
struct Framer {
    pos: u64,
    /// Bytes of the current top-level record header gathered so far.
    header: Vec<u8>,
    /// Body bytes left to skip.
    skip: u64,
    /// Offset of an unfinished chunk, once seen.
    unfinished_chunk: Option<u64>,
}

impl Framer {
    const MAGIC: u64 = 8;

    fn feed(&mut self, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            if self.pos < Self::MAGIC {
                let n = (Self::MAGIC - self.pos).min(bytes.len() as u64) as usize;
                self.advance(&mut bytes, n);
            } else if self.skip > 0 {
                let n = self.skip.min(bytes.len() as u64) as usize;
                self.skip -= n as u64;
                self.advance(&mut bytes, n);
            } else {
                let n = (9 - self.header.len()).min(bytes.len());
                self.header.extend_from_slice(&bytes[..n]);
                self.advance(&mut bytes, n);
                if self.header.len() == 9 {
                    let mut len = [0u8; 8];
                    len.copy_from_slice(&self.header[1..]);
                    let len = u64::from_le_bytes(len);
                    if self.header[0] == mcap::records::op::CHUNK && len == u64::MAX {
                        self.unfinished_chunk.get_or_insert(self.pos - 9);
                    }
                    self.skip = len;
                    self.header.clear();
                }
            }
        }
    }

    fn advance(&mut self, bytes: &mut &[u8], n: usize) {
        self.pos += n as u64;
        *bytes = &bytes[n..];
    }
}

/// An error and its causes on one line.
pub(crate) fn causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}
