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
    /// Most bytes all chunks of the file may declare uncompressed together:
    /// what bounds the work of a pass (a file of many small chunks, each
    /// declaring a large size, would otherwise take minutes).
    pub total_limit: u64,
}

impl ReadOptions {
    /// Smallest limits of [`ReadOptions::for_len`], so small files of
    /// large, repetitive rings still read.
    pub const MIN_RECORD_LIMIT: usize = 64 << 20;
    /// How much larger than the file its decompressed chunks may be,
    /// together. The recorder's files decompress to at most 93 times their
    /// size (a deterministic free flow, the most repetitive content; 5 to
    /// 35 times for ordinary runs); 256 leaves room for higher levels.
    pub const EXPANSION: u64 = 256;
    /// Largest record or decompressed chunk whatever the file's size: the
    /// recorder's chunks are at most 256 MiB (`--chunk-size`) plus one
    /// message, which is under 1 GiB for every ring the tool can run.
    pub const MAX_RECORD: u64 = 1 << 30;

    /// Limits for a file of `len` bytes: chunks together at most
    /// `EXPANSION` times its size (at least `MIN_RECORD_LIMIT`), one record
    /// or chunk at most that and `MAX_RECORD`.
    pub fn for_len(len: u64) -> Self {
        let total = len
            .saturating_mul(Self::EXPANSION)
            .max(Self::MIN_RECORD_LIMIT as u64);
        Self {
            record_limit: usize::try_from(total.min(Self::MAX_RECORD)).unwrap_or(usize::MAX),
            total_limit: total,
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
    let mut framer = Framer {
        limits: Some(*opts),
        ..Framer::default()
    };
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
                // Checked before the reader sees the chunk, so a bomb is
                // refused before it is decompressed.
                if let Some(why) = framer.refused.take() {
                    pass.ending = Ending::Broken(why);
                    return pass;
                }
                // Stopped here too, so the reader never tries to inflate a
                // chunk to its placeholder size.
                if framer.cut {
                    pass.ending = Ending::Truncated;
                    return pass;
                }
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                if !strings_fit(opcode, data) {
                    pass.ending = Ending::Broken(format!(
                        "record {} (opcode {opcode:#04x}) declares a string longer than the record",
                        pass.records
                    ));
                    return pass;
                }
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
    // The reader stops at the first footer and closing magic; bytes after
    // them (a second copy of the tail appended) are damage, not a file.
    if pass.ending == Ending::Complete {
        let mut probe = [0u8; 1];
        let more = loop {
            match src.read(&mut probe) {
                Ok(n) => break n > 0,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => break false,
            }
        };
        if more || framer.pos > framer.closed_at.unwrap_or(u64::MAX) {
            pass.ending = Ending::Broken(format!(
                "bytes follow the closing magic at offset {}",
                framer.closed_at.unwrap_or(pass.bytes)
            ));
        }
    }
    pass
}

/// Whether every string a record declares fits in the record. The mcap
/// crate reserves a string's declared length (up to 4 GiB) before reading
/// it, so a short hostile record could otherwise allocate gigabytes: every
/// reader calls this before `mcap::parse_record`.
///
/// An attachment must also hold its data and CRC (see
/// `Walk::attachment_data`).
///
/// The walk must land on the same bytes the mcap crate reads: it reads a
/// map's entries while fewer than the declared bytes are consumed, so a
/// map length that is not a whole number of entries shifts every later
/// field, and a string length is then read from the wrong place.
pub fn strings_fit(opcode: u8, body: &[u8]) -> bool {
    use Field::{AttachmentData, Fixed, IntMap, Str, StrMap};
    use mcap::records::op;
    let layout: &[Field] = match opcode {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[Fixed(2), Str, Str],
        op::CHANNEL => &[Fixed(4), Str, Str, StrMap],
        op::CHUNK_INDEX => &[Fixed(32), IntMap(2 + 8), Fixed(8), Str],
        op::ATTACHMENT => &[Fixed(16), Str, Str, AttachmentData],
        op::ATTACHMENT_INDEX => &[Fixed(40), Str, Str],
        op::METADATA => &[Str, StrMap],
        op::METADATA_INDEX => &[Fixed(16), Str],
        _ => &[],
    };
    let mut c = Walk(body);
    layout.iter().all(|&field| {
        match field {
            Fixed(n) => c.skip(n),
            Str => c.string(),
            StrMap => c.string_map(),
            IntMap(entry) => c.int_map(entry),
            AttachmentData => c.attachment_data(),
        }
        .is_some()
    })
}

/// The fields of a record body, in order, as far as their declared sizes
/// go (the fields after the last string need no check).
#[derive(Debug, Clone, Copy)]
enum Field {
    /// Fixed-size fields of this many bytes in all.
    Fixed(usize),
    /// A string ([`Walk::string`]).
    Str,
    /// A map of strings ([`Walk::string_map`]).
    StrMap,
    /// A map of entries of this many bytes ([`Walk::int_map`]).
    IntMap(usize),
    /// An attachment's data and CRC ([`Walk::attachment_data`]).
    AttachmentData,
}

/// A cursor over a record body that only checks declared sizes.
struct Walk<'a>(&'a [u8]);

impl Walk<'_> {
    fn skip(&mut self, n: usize) -> Option<()> {
        self.0 = self.0.get(n..)?;
        Some(())
    }

    fn u32(&mut self) -> Option<usize> {
        let (b, rest) = self.0.split_first_chunk::<4>()?;
        self.0 = rest;
        Some(u32::from_le_bytes(*b) as usize)
    }

    /// A u32 byte length and that many bytes.
    fn sized(&mut self) -> Option<()> {
        let n = self.u32()?;
        self.skip(n)
    }

    fn string(&mut self) -> Option<()> {
        self.sized()
    }

    /// An attachment's u64 data length, its data and its u32 CRC: the mcap
    /// crate slices the body up to its last four bytes before it checks
    /// the length, so a body without them would make it panic.
    fn attachment_data(&mut self) -> Option<()> {
        let (n, rest) = self.0.split_first_chunk::<8>()?;
        let n = usize::try_from(u64::from_le_bytes(*n)).ok()?;
        self.0 = rest.get(n.checked_add(4)?..)?;
        Some(())
    }

    /// A map of fixed-size entries: a u32 byte length that must be a whole
    /// number of `entry`-byte entries, then the entries.
    fn int_map(&mut self, entry: usize) -> Option<()> {
        let n = self.u32()?;
        if !n.is_multiple_of(entry) {
            return None;
        }
        self.skip(n)
    }

    /// A map of strings: a u32 byte length, then key and value strings.
    fn string_map(&mut self) -> Option<()> {
        let n = self.u32()?;
        let mut inner = Walk(self.0.get(..n)?);
        while !inner.0.is_empty() {
            inner.string()?;
            inner.string()?;
        }
        self.skip(n)
    }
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

#[cfg(test)]
mod tests {
    use super::strings_fit;
    use mcap::records::op;

    /// A chunk index whose offsets map declares `map_len` bytes, holding
    /// one (u16, u64) entry, then a compression string declaring `str_len`.
    fn chunk_index(map_len: u32, str_len: u32) -> Vec<u8> {
        let mut b = vec![0u8; 32];
        b.extend_from_slice(&map_len.to_le_bytes());
        b.extend_from_slice(&[1, 0]);
        b.extend_from_slice(&7u64.to_le_bytes());
        b.extend_from_slice(&[0; 8]);
        b.extend_from_slice(&str_len.to_le_bytes());
        b.extend_from_slice(&[b'x'; 4]);
        b.extend_from_slice(&[0; 16]);
        b
    }

    /// An attachment of `data` bytes, cut `short` bytes before its end.
    fn attachment(data: &[u8], short: usize) -> Vec<u8> {
        let mut b = vec![0u8; 16];
        b.extend_from_slice(&1u32.to_le_bytes());
        b.push(b'a');
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&(data.len() as u64).to_le_bytes());
        b.extend_from_slice(data);
        b.extend_from_slice(&0u32.to_le_bytes());
        b.truncate(b.len() - short);
        b
    }

    #[test]
    fn an_attachment_needs_room_for_its_data_and_crc() {
        assert!(strings_fit(op::ATTACHMENT, &attachment(b"xyz", 0)));
        assert!(mcap::parse_record(op::ATTACHMENT, &attachment(b"xyz", 0)).is_ok());
        // With fewer than four bytes after the data length the mcap crate
        // slices out of bounds and panics: refused before it.
        for short in 1..=7 {
            assert!(
                !strings_fit(op::ATTACHMENT, &attachment(b"xyz", short)),
                "{short}"
            );
        }
        assert!(!strings_fit(op::ATTACHMENT, &attachment(b"", 1)));
    }

    #[test]
    fn a_chunk_index_is_walked_as_the_mcap_crate_reads_it() {
        assert!(strings_fit(op::CHUNK_INDEX, &chunk_index(10, 4)));
        let good = chunk_index(10, 4);
        assert!(mcap::parse_record(op::CHUNK_INDEX, &good).is_ok());
        // A map length of 5 makes the crate read the whole 10-byte entry,
        // then its string length 5 bytes late: refused, not allocated.
        assert!(!strings_fit(op::CHUNK_INDEX, &chunk_index(5, 4)));
        assert!(!strings_fit(op::CHUNK_INDEX, &chunk_index(10, 1 << 30)));
    }

    #[test]
    fn binrw_backtraces_become_one_line() {
        let text = "Record parse failed: \n \u{2578}\u{2501}\u{2501} Backtrace \u{2501}\u{2578}\n\n 0: \u{1b}[1m\u{1b}[1mError: failed to fill whole buffer\u{1b}[22m\n           \u{1b}[1mWhile parsing field 'log_time' in MessageIndexEntry\u{1b}[22m\u{1b}[22m\n     at /src/records.rs:371\n 1: \u{1b}[1mWhile parsing field 'records' in MessageIndex\u{1b}[22m\n     at /src/records.rs:382\n\n \u{2578}\u{2501}\u{2501}\u{2578}\n\n";
        assert_eq!(
            super::one_line(text),
            "Record parse failed: failed to fill whole buffer: While parsing field 'log_time' in MessageIndexEntry: While parsing field 'records' in MessageIndex"
        );
    }
}

/// Follows the top-level record framing of the bytes fed to the reader
/// (opcode, u64 length, body), to spot the chunk a killed writer left
/// unfinished: the mcap writer starts each chunk with placeholder lengths
/// of all ones and fills them in when the chunk is done.
///
/// It also reads each chunk's declared uncompressed size (the third u64 of
/// its body) and refuses one above the record limit or one that would take
/// the file's chunks together beyond the total limit, and remembers where
/// the closing magic after the footer ends.
#[derive(Debug, Default)]
pub struct Framer {
    pos: u64,
    /// Bytes of the current top-level record header gathered so far.
    header: Vec<u8>,
    /// Body bytes left to skip.
    skip: u64,
    /// Offset of an unfinished chunk, once seen.
    unfinished_chunk: Option<u64>,
    /// The limits to enforce on chunks (`None`: none).
    limits: Option<ReadOptions>,
    /// Start of the chunk whose head is being gathered, and the bytes so far.
    chunk_head: Option<(u64, Vec<u8>)>,
    /// Uncompressed bytes the chunks so far declare.
    declared: u64,
    /// Why the input is refused, once it is.
    refused: Option<String>,
    /// A chunk whose uncompressed size is still the placeholder: the writer
    /// was killed after it filled in the chunk's length but before its size,
    /// so the file is cut short there, not damaged.
    cut: bool,
    /// Offset just past the magic that follows the footer.
    closed_at: Option<u64>,
}

impl Framer {
    const MAGIC: u64 = 8;
    /// Bytes of a chunk body up to and including its uncompressed size.
    const CHUNK_HEAD: usize = 24;

    /// A framer that refuses chunks beyond `limits`.
    pub fn new(limits: ReadOptions) -> Self {
        Self {
            limits: Some(limits),
            ..Self::default()
        }
    }

    /// Why the bytes fed so far are refused, if they are: a chunk that
    /// declares more than the limits allow.
    pub fn refusal(&self) -> Option<&str> {
        self.refused.as_deref()
    }

    /// Follows `bytes`, the next bytes of the file.
    pub fn feed(&mut self, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            if self.pos < Self::MAGIC {
                let n = (Self::MAGIC - self.pos).min(bytes.len() as u64) as usize;
                self.advance(&mut bytes, n);
            } else if self.skip > 0 {
                let n = self.skip.min(bytes.len() as u64) as usize;
                if let Some((start, head)) = &mut self.chunk_head {
                    let take = (Self::CHUNK_HEAD - head.len()).min(n);
                    head.extend_from_slice(&bytes[..take]);
                    if head.len() == Self::CHUNK_HEAD {
                        let mut size = [0u8; 8];
                        size.copy_from_slice(&head[16..24]);
                        let start = *start;
                        self.chunk_head = None;
                        self.check_chunk(start, u64::from_le_bytes(size));
                    }
                }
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
                    let opcode = self.header[0];
                    if opcode == mcap::records::op::CHUNK && len == u64::MAX {
                        self.unfinished_chunk.get_or_insert(self.pos - 9);
                    } else if opcode == mcap::records::op::CHUNK && self.limits.is_some() {
                        self.chunk_head = Some((self.pos - 9, Vec::new()));
                    }
                    if opcode == mcap::records::op::FOOTER {
                        self.closed_at = Some(self.pos.saturating_add(len).saturating_add(8));
                    }
                    self.skip = len;
                    self.header.clear();
                }
            }
        }
    }

    fn check_chunk(&mut self, start: u64, size: u64) {
        let Some(limits) = self.limits else { return };
        if self.refused.is_some() || self.cut {
            return;
        }
        if size == u64::MAX {
            self.unfinished_chunk.get_or_insert(start);
            self.cut = true;
            return;
        }
        self.declared = self.declared.saturating_add(size);
        if size > limits.record_limit as u64 {
            self.refused = Some(format!(
                "the chunk at offset {start} declares {size} bytes uncompressed, more than the limit of {} for this file",
                limits.record_limit
            ));
        } else if self.declared > limits.total_limit {
            self.refused = Some(format!(
                "the chunks up to offset {start} declare {} bytes uncompressed, more than the limit of {} for this file ({} times its size, at least {})",
                self.declared,
                limits.total_limit,
                ReadOptions::EXPANSION,
                ReadOptions::MIN_RECORD_LIMIT
            ));
        }
    }

    fn advance(&mut self, bytes: &mut &[u8], n: usize) {
        self.pos += n as u64;
        *bytes = &bytes[n..];
    }
}

/// An error and its causes on one line.
pub(crate) fn causes(e: &dyn std::error::Error) -> String {
    let mut text = one_line(&e.to_string());
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&one_line(&c.to_string()));
        cause = c.source();
    }
    text
}

/// The mcap crate's parse errors come from binrw as a framed, coloured,
/// multi-line backtrace with source paths; a report wants the words only.
fn one_line(text: &str) -> String {
    let mut plain = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // An ANSI escape: ESC [ ... letter.
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            plain.push(c);
        }
    }
    let parts: Vec<&str> = plain
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("at ") && !l.contains('\u{2501}'))
        .map(|l| match l.split_once(": ") {
            Some((n, rest)) if n.chars().all(|c| c.is_ascii_digit()) => rest,
            _ => l,
        })
        .map(|l| l.strip_prefix("Error: ").unwrap_or(l).trim_end_matches(':'))
        .collect();
    parts.join(": ")
}
